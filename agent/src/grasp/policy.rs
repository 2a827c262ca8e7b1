//! The [`GraspPolicy`] trait: from what the robot senses to ranked grasps.

use odip_env::cell::ReachEnvelope;
use odip_env::{GorAction, Observation};

use crate::error::Result;

/// One proposed grasp with the policy's score (higher is better).
#[derive(Clone, Debug, PartialEq)]
pub struct GraspCandidate {
    pub action: GorAction,
    pub score: f32,
}

/// A grasp policy. It sees only an [`Observation`] (images, depth, point
/// cloud, camera calibration) and the reach envelope — the types give it no
/// path to simulator ground truth.
pub trait GraspPolicy {
    /// A short name for logs and command lines.
    fn name(&self) -> &str;
    /// Restarts the policy's own random stream (if it has one) from `seed`. The
    /// self-trainer calls it before every GOR with that GOR's seed, so a resumed run
    /// draws exactly what an uninterrupted one would. Deterministic policies ignore it.
    fn reseed(&mut self, _seed: u64) {}
    /// Grasp candidates, best first. An empty list means "nothing to grasp".
    fn propose(&mut self, obs: &Observation, envelope: &ReachEnvelope) -> Result<Vec<GraspCandidate>>;
}
