//! The GOR cell: configuration, actions, the scene, and `reset`/`step`.
mod action;
#[allow(clippy::module_inception)]
mod cell;
mod cloud;
mod config;
mod labels;
pub mod layout;
mod motion;
mod outcome;
mod props;
mod scene;
pub mod spaces;
mod truth;

pub use action::{top_down_rotation, GorAction};
pub use cell::{top_down_height, Cell, ResetOptions, SUPPORT_VIEW};
pub use cloud::{back_project, sample_fixed, CloudFrame};
pub use config::{CellConfig, Randomization};
pub use labels::{free_spot, one_shot_box, pick_box};
pub use layout::{ReachEnvelope, Table};
pub use motion::{Motion, Settle};
pub use outcome::{GorRecord, Observation, ResetInfo, RewardTerms, StepInfo, StepOutcome};
pub use props::cuboid_mesh;
pub use scene::{Scene, SceneObject, FIXTURE_ID};
pub use truth::{GroundTruth, InstanceTruth, HEAVY_OCCLUSION};
