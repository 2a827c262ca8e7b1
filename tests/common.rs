//! Shared helpers of the integration tests.
#![allow(dead_code)]

use odip_agent::{GraspPolicy, TopDownPolicy};
use odip_env::{Cell, CellConfig, GorAction, Observation};

/// A small, quick cell: 96 px images, 2 support views, piles of 5–6, no B-table clutter beyond 3.
pub fn small_config() -> CellConfig {
    CellConfig { image_size: 96, support_views: 2, support_size: 48, pile_size: Some((5, 6)), base_objects: (2, 3), ..Default::default() }
}

/// The top-down policy's best action, trying the `misses`-th candidate after misses.
pub fn policy_action(cell: &Cell, obs: &Observation, misses: usize) -> Option<GorAction> {
    let c = TopDownPolicy::default().propose(obs, cell.envelope()).ok()?;
    c.get(misses % c.len().max(1)).map(|c| c.action.clone())
}
