//! # odip-agent: the ODIP agent
//!
//! The robot's side of the cell: [`grasp`] policies that turn an observation
//! into ranked GOR actions without reading ground truth.
pub mod error;
pub mod grasp;

pub use error::{AgentError, Result};
pub use grasp::{GraspCandidate, GraspPolicy, TopDownPolicy};
