//! Plugging in your own grasp policy: anything that implements
//! `GraspPolicy` (observation in, ranked GOR actions out) drives the cell.
//! This one grasps the point of the cloud nearest the tray centre, top-down.
//!
//! `cargo run --release --example custom_policy`

use odip_agent::{GraspCandidate, GraspPolicy};
use odip_env::cell::ReachEnvelope;
use odip_env::{Cell, CellConfig, GorAction, Observation, ResetOptions};

/// Grasps the highest point within 6 cm of the tray centre.
struct CentreFirst;

impl GraspPolicy for CentreFirst {
    fn name(&self) -> &str {
        "centre-first"
    }

    fn propose(&mut self, obs: &Observation, _envelope: &ReachEnvelope) -> odip_agent::Result<Vec<GraspCandidate>> {
        let best = obs.cloud.iter().filter(|p| p[0].hypot(p[1]) < 0.06 && p[2] > 0.01).max_by(|a, b| a[2].total_cmp(&b[2]));
        Ok(best.map(|p| GraspCandidate { action: GorAction::top_down(p[0], p[1], (p[2] - 0.02).max(0.014), 0.0, 0.085), score: p[2] }).into_iter().collect())
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut cell = Cell::new(CellConfig { image_size: 128, support_views: 3, ..Default::default() })?;
    let (mut obs, _) = cell.reset(7, &ResetOptions::default())?;
    let mut policy = CentreFirst;
    let mut grasped = 0;
    for _ in 0..10 {
        let Some(c) = policy.propose(&obs, cell.envelope())?.into_iter().next() else { break };
        let out = cell.step(&c.action)?;
        grasped += out.info.grasp_success as usize;
        obs = out.observation;
    }
    println!("{}: {grasped} successful grasps in 10 attempts", policy.name());
    assert!(grasped >= 1, "a centre-first policy should pick something from a dense pile");
    Ok(())
}
