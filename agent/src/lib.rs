//! # odip-agent: the ODIP agent
//!
//! The robot's side of the cell: [`grasp`] policies that turn an observation
//! into ranked GOR actions without reading ground truth; [`eval`], COCO box evaluation
//! that agrees with pycocotools; [`detect`], the few-shot (DAnA-style) and conventional
//! detectors with their training, evaluation and checkpoints; [`selftrain`], the staged
//! self-training of the paper's Algorithm 1 with its database, baselines and report.
pub mod detect;
pub mod error;
pub mod eval;
pub mod grasp;
mod malloc;
mod parallel;
pub mod plot;
pub mod selftrain;

pub use error::{AgentError, Result};
pub use grasp::{AntipodalPolicy, C2fPolicy, GraspCandidate, GraspPolicy, RandomPolicy, RetryRule, TopDownPolicy};
pub use malloc::keep_freed_memory;
pub use parallel::{drive_global_pool, short_candle_spin, CANDLE_SPIN_LIMIT};
