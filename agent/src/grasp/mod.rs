//! Grasp policies.
mod policy;
mod top_down;

pub use policy::{GraspCandidate, GraspPolicy};
pub use top_down::{validate_cloud, TopDownPolicy};
