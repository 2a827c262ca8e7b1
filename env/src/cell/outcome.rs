//! What `reset` and `step` return.

use serde::{Deserialize, Serialize};

use crate::image::{DepthImage, PixelBox, RgbImage};
use crate::objects::Category;
use crate::render::Camera;

/// What the robot senses after a reset or a step. Holds no ground truth.
#[derive(Clone, Debug)]
pub struct Observation {
    /// N-table RGB: the current unlabeled dense-object (UDO) view.
    pub udo_rgb: RgbImage,
    /// N-table metric depth.
    pub udo_depth: DepthImage,
    /// Fixed-size, seeded sample of the N-table cloud in the world frame
    /// (points within the reach envelope's footprint), `config.cloud_points` long.
    pub cloud: Vec<[f32; 3]>,
    /// B-table RGB as it stands now.
    pub moa_rgb: RgbImage,
    /// B-table metric depth.
    pub moa_depth: DepthImage,
    /// The N-table camera (calibration the robot knows).
    pub n_camera: Camera,
    /// The B-table camera.
    pub b_camera: Camera,
}

/// The data one completed GOR yields (Algorithm 1's `x̃, s, x, z`).
#[derive(Clone, Debug)]
pub struct GorRecord {
    /// The category the N-table was set up with (the robot's task, not a detection).
    pub category: Category,
    /// UDO: the N-table image the object was picked from.
    pub udo_rgb: RgbImage,
    pub udo_depth: DepthImage,
    /// `k` close-up views of the held object, each framed on it (found by depth against
    /// the robot's model of its own hand).
    pub supports: Vec<RgbImage>,
    /// MOA: the B-table image right after the release.
    pub moa_rgb: RgbImage,
    pub moa_depth: DepthImage,
    /// The one-shot box of the released object in the MOA image, from the
    /// release pose and the before/after depth images.
    pub one_shot_box: PixelBox,
    /// Where the object was released (table top), world frame.
    pub release_point: [f32; 3],
    /// The grasped object's box in the UDO image, from the N-table depth before the
    /// grasp and after the GOR ([`crate::cell::pick_box`]); `None` when nothing sank
    /// near the grasp point.
    pub pick_box: Option<PixelBox>,
}

/// Reward terms of a step; the reward is their product.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardTerms {
    /// 1 when the object was still between the fingers after the lift.
    pub grasp: f32,
    /// 1 when the object came to rest on the B-table.
    pub release: f32,
    /// 1 when the one-shot box was found.
    pub label: f32,
}

/// Diagnostics of a step. Evaluation-only figures are marked.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepInfo {
    pub reward_terms: RewardTerms,
    pub grasp_success: bool,
    /// Finger gap after the lift, metres.
    pub finger_gap: f32,
    /// Objects still in the N-table's tray; the episode ends when none is.
    pub objects_left: usize,
    /// Objects on the N-table but outside its tray (thrown over a wall by a grasp
    /// that lost them): out of reach and mostly out of view, so not in `objects_left`.
    pub objects_out_of_tray: usize,
    /// Objects that left a table's edge this step (removed from the scene).
    pub fell_off: usize,
    /// Objects found below a table top within its footprint (a physics failure; expected 0).
    pub fell_through: usize,
    /// Simulated seconds this step took.
    pub sim_time_s: f32,
    /// GOR steps so far in the episode.
    pub step: u32,
    /// Evaluation only: IoU of the one-shot box against the released object's
    /// ground-truth tight box.
    pub one_shot_iou: Option<f32>,
    /// Evaluation only: IoU of the pick box against the grasped object's ground-truth
    /// tight box in the UDO image.
    pub pick_box_iou: Option<f32>,
    /// Evaluation only: the grasped object's category.
    pub grasped_category: Option<Category>,
}

/// Diagnostics of a reset.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ResetInfo {
    pub seed: u64,
    pub category: Option<Category>,
    pub pile_size: usize,
    pub base_objects: usize,
    /// Simulated seconds the pile took to settle, and whether it did.
    pub settle_time_s: f32,
    pub settled: bool,
    pub fell_off: usize,
    pub fell_through: usize,
}

/// The result of [`crate::Cell::step`], gymnasium-shaped.
#[derive(Clone, Debug)]
pub struct StepOutcome {
    pub observation: Observation,
    /// 1 for a completed GOR (grasped, released, labelled), 0 otherwise.
    pub reward: f32,
    /// The N-table's tray is empty.
    pub terminated: bool,
    /// `config.max_steps` was reached.
    pub truncated: bool,
    /// The GOR data, when the step produced a label.
    pub record: Option<GorRecord>,
    pub info: StepInfo,
}
