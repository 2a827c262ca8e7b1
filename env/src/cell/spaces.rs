//! Shapes, dtypes and ranges of what the cell takes and returns, so that
//! bindings (the Python gymnasium env) mirror them instead of restating them.

use serde::{Deserialize, Serialize};

use super::config::CellConfig;
use super::layout::{ReachEnvelope, B_TABLE, CAMERA_HEIGHT, CLOUD_FLOOR_MARGIN, N_TABLE, TABLE_CAMERA_FAR};

/// Element type of a space.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Dtype {
    Uint8,
    Float32,
}

/// A box-shaped space: every element within `[low, high]` (per element).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoxSpec {
    pub name: String,
    pub shape: Vec<usize>,
    pub dtype: Dtype,
    /// Bounds: one value for all elements, or one for each element of the
    /// last axis (repeated over the others), or every element's, flattened in
    /// row-major order.
    pub low: Vec<f32>,
    pub high: Vec<f32>,
    /// What the elements mean.
    pub doc: String,
}

impl BoxSpec {
    fn uniform(name: &str, shape: Vec<usize>, dtype: Dtype, low: f32, high: f32, doc: &str) -> Self {
        BoxSpec { name: name.into(), shape, dtype, low: vec![low], high: vec![high], doc: doc.into() }
    }
}

/// Every observation component, in a fixed order.
pub fn observation_specs(config: &CellConfig) -> Vec<BoxSpec> {
    let s = config.image_size as usize;
    let k = config.support_views;
    let ss = config.support_size as usize;
    let far = TABLE_CAMERA_FAR;
    // the cloud keeps the points above the tray floor within the envelope's
    // footprint (`Cell::observe`), all below the (jittered) camera
    let h = ReachEnvelope::default().xy_half;
    let top = N_TABLE.z + CAMERA_HEIGHT + config.randomization.camera_jitter_m.max(0.0);
    let cloud = BoxSpec {
        name: "cloud".into(),
        shape: vec![config.cloud_points, 3],
        dtype: Dtype::Float32,
        low: vec![N_TABLE.x - h, N_TABLE.y - h, N_TABLE.z - CLOUD_FLOOR_MARGIN],
        high: vec![N_TABLE.x + h, N_TABLE.y + h, top],
        doc: "seeded fixed-size N-table point cloud, world frame, metres".into(),
    };
    vec![
        BoxSpec::uniform("udo_rgb", vec![s, s, 3], Dtype::Uint8, 0.0, 255.0, "N-table RGB (the current dense scene)"),
        BoxSpec::uniform("udo_depth", vec![s, s], Dtype::Float32, 0.0, far, "N-table metric depth, metres (0 = no hit)"),
        cloud,
        BoxSpec::uniform("moa_rgb", vec![s, s, 3], Dtype::Uint8, 0.0, 255.0, "B-table RGB (after the last release)"),
        BoxSpec::uniform(
            "supports",
            vec![k, ss, ss, 3],
            Dtype::Uint8,
            0.0,
            255.0,
            "support crops of the last grasped object (zeros when the step produced no label)",
        ),
        BoxSpec::uniform("one_shot_box", vec![4], Dtype::Float32, 0.0, s as f32, "one-shot box x0, y0, x1, y1 in MOA pixels (zeros when no label)"),
        BoxSpec::uniform("has_label", vec![1], Dtype::Uint8, 0.0, 1.0, "1 when this step produced a one-shot label"),
    ]
}

/// The smallest finger opening the action specs offer, metres. The cell takes
/// any positive opening ([`GorAction::validate`](super::GorAction::validate));
/// a space that reaches down to 0 would offer the one value it rejects.
pub const MIN_WIDTH: f32 = 0.005;

/// The release point `[release_x, release_y]` that both action specs end
/// with (a binding may leave it out and let the cell choose).
fn release_bounds(envelope: &ReachEnvelope) -> ([f32; 2], [f32; 2]) {
    let r = envelope.release_half;
    ([B_TABLE.x - r, B_TABLE.y - r], [B_TABLE.x + r, B_TABLE.y + r])
}

/// The `pose` control mode: `[x, y, z, tilt, azimuth, yaw, width, release_x,
/// release_y]`, made into a grasp by [`GorAction::tilted`](super::GorAction::tilted).
/// Every vector within the bounds is a valid action: the position within the
/// reach envelope, the tilt within its `max_tilt_deg`, any azimuth and yaw,
/// the width within `[MIN_WIDTH, max_opening]`.
pub fn pose_spec(envelope: &ReachEnvelope, max_opening: f32) -> BoxSpec {
    let h = envelope.xy_half;
    let pi = std::f32::consts::PI;
    let (rlo, rhi) = release_bounds(envelope);
    BoxSpec {
        name: "pose".into(),
        shape: vec![9],
        dtype: Dtype::Float32,
        low: vec![N_TABLE.x - h, N_TABLE.y - h, N_TABLE.z + envelope.z_min, 0.0, -pi, -pi, MIN_WIDTH, rlo[0], rlo[1]],
        high: vec![N_TABLE.x + h, N_TABLE.y + h, N_TABLE.z + envelope.z_max, envelope.max_tilt_deg.to_radians(), pi, pi, max_opening, rhi[0], rhi[1]],
        doc: format!(
            "TCP position (m, world); approach tilt from straight down (rad, at most {} deg), the direction it leans towards (rad from world x) and the closing axis' yaw about it (rad); finger width (m); release point on the B-table (m, world)",
            envelope.max_tilt_deg
        ),
    }
}

/// The `top_down` control mode: `[x, y, yaw, width, release_x, release_y]`
/// (z chosen by the cell from its depth image); every vector within the
/// bounds is a valid action.
pub fn top_down_spec(envelope: &ReachEnvelope, max_opening: f32) -> BoxSpec {
    let h = envelope.xy_half;
    let pi = std::f32::consts::PI;
    let (rlo, rhi) = release_bounds(envelope);
    BoxSpec {
        name: "top_down".into(),
        shape: vec![6],
        dtype: Dtype::Float32,
        low: vec![N_TABLE.x - h, N_TABLE.y - h, -pi, MIN_WIDTH, rlo[0], rlo[1]],
        high: vec![N_TABLE.x + h, N_TABLE.y + h, pi, max_opening, rhi[0], rhi[1]],
        doc: "grasp point x, y (m, world), closing-axis yaw (rad), finger width (m), release point on the B-table (m, world); approach straight down".into(),
    }
}
