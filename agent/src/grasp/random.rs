//! [`RandomPolicy`]: the floor every other policy must beat.
//!
//! Top-down grasps at uniform `(x, y)` within the reach envelope (2 cm in
//! from its edge), uniform yaw, fully open; the TCP 1.5 cm below the highest
//! cloud point within 1.5 cm of `(x, y)` and at least 1.4 cm above the table
//! (the cell's own rule for top-down actions). Seeded: the sequence of
//! proposals depends only on [`RandomPolicy::new`]'s seed.

use odip_env::cell::ReachEnvelope;
use odip_env::{GorAction, Observation};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::policy::{GraspCandidate, GraspPolicy};
use super::top_down::validate_cloud;
use crate::error::Result;

pub struct RandomPolicy {
    rng: ChaCha8Rng,
    /// Candidates returned. `8` by default.
    pub candidates: usize,
    /// Finger opening, metres. `0.085` by default.
    pub width: f32,
}

impl RandomPolicy {
    pub fn new(seed: u64) -> Self {
        RandomPolicy { rng: ChaCha8Rng::seed_from_u64(seed), candidates: 8, width: 0.085 }
    }
}

impl GraspPolicy for RandomPolicy {
    fn name(&self) -> &str {
        "random"
    }

    fn reseed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    fn propose(&mut self, obs: &Observation, envelope: &ReachEnvelope) -> Result<Vec<GraspCandidate>> {
        validate_cloud(&obs.cloud)?;
        let lim = envelope.xy_half - 0.02;
        let mut out = Vec::with_capacity(self.candidates);
        for _ in 0..self.candidates {
            let (x, y) = (self.rng.random_range(-lim..lim), self.rng.random_range(-lim..lim));
            let yaw = self.rng.random_range(0.0..std::f32::consts::PI);
            let top = obs.cloud.iter().filter(|p| (p[0] - x).hypot(p[1] - y) <= 0.015).map(|p| p[2]).fold(0.0f32, f32::max);
            let z = (top - 0.015).max(0.014).min(envelope.z_max);
            out.push(GraspCandidate { action: GorAction::top_down(x, y, z, yaw, self.width), score: self.rng.random() });
        }
        out.sort_by(|a, b| b.score.total_cmp(&a.score));
        Ok(out)
    }
}
