//! Grasp policies: [`RandomPolicy`], [`TopDownPolicy`], [`AntipodalPolicy`] and the
//! learned coarse-to-fine [`C2fPolicy`], all behind the [`GraspPolicy`] trait.
mod antipodal;
mod builtin;
mod c2f;
mod cloud_index;
pub mod evaluate;
mod gripper_shape;
mod policy;
mod pose;
mod random;
mod retry;
mod top_down;

pub use antipodal::AntipodalPolicy;
pub use builtin::{builtin, BUILTIN};
pub use c2f::quality;
pub use c2f::{
    load_samples, save_samples, train_c2f, train_c2f_from, C2fConfig, C2fHidden, C2fModel, C2fPolicy, GraspSample, TrainGraspConfig, TrainGraspReport,
    ANALYTIC_PAIRS, ANALYTIC_SEEDS, INDEX_K, PAIR_BONUS,
};
pub use cloud_index::CloudIndex;
pub use gripper_shape::{box_corners, GripperShape};
pub use policy::{GraspCandidate, GraspPolicy};
pub use pose::{action_from, action_pose, grasp_angle, grasp_nms, rotation_from_axes, GraspNms};
pub use random::RandomPolicy;
pub use retry::RetryRule;
pub use top_down::{validate_cloud, TopDownPolicy, MIN_CLOUD_POINTS};

/// The orientation-bin encoding, exposed for tests only.
#[doc(hidden)]
pub mod c2f_testing {
    pub use super::c2f::bins::*;
    pub use super::c2f::FINE;
}
