//! Shapes, dtypes and ranges of what the cell takes and returns, so that
//! bindings (the Python gymnasium env) mirror them instead of restating them.

use serde::{Deserialize, Serialize};

use super::config::CellConfig;
use super::layout::{ReachEnvelope, B_TABLE, N_TABLE};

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
    /// Per-element bounds, flattened in row-major order, or one value for all.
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
    let f = f32::INFINITY;
    vec![
        BoxSpec::uniform("udo_rgb", vec![s, s, 3], Dtype::Uint8, 0.0, 255.0, "N-table RGB (the current dense scene)"),
        BoxSpec::uniform("udo_depth", vec![s, s], Dtype::Float32, 0.0, f, "N-table metric depth, metres (0 = no hit)"),
        BoxSpec::uniform("cloud", vec![config.cloud_points, 3], Dtype::Float32, -f, f, "seeded fixed-size N-table point cloud, world frame, metres"),
        BoxSpec::uniform("moa_rgb", vec![s, s, 3], Dtype::Uint8, 0.0, 255.0, "B-table RGB (after the last release)"),
        BoxSpec::uniform("supports", vec![k, ss, ss, 3], Dtype::Uint8, 0.0, 255.0, "support crops of the last grasped object (zeros when the step produced no label)"),
        BoxSpec::uniform("one_shot_box", vec![4], Dtype::Float32, 0.0, s as f32, "one-shot box x0, y0, x1, y1 in MOA pixels (zeros when no label)"),
        BoxSpec::uniform("has_label", vec![1], Dtype::Uint8, 0.0, 1.0, "1 when this step produced a one-shot label"),
    ]
}

/// The full GOR action as one vector:
/// `[x, y, z, qw, qx, qy, qz, width, release_x, release_y]`, bounded by the
/// reach envelope. (A binding decides how "no release point" is spelled.)
pub fn action_spec(envelope: &ReachEnvelope, max_opening: f32) -> BoxSpec {
    let (h, r) = (envelope.xy_half, envelope.release_half);
    BoxSpec {
        name: "gor".into(),
        shape: vec![10],
        dtype: Dtype::Float32,
        low: vec![N_TABLE.x - h, N_TABLE.y - h, N_TABLE.z + envelope.z_min, -1.0, -1.0, -1.0, -1.0, 0.0, B_TABLE.x - r, B_TABLE.y - r],
        high: vec![N_TABLE.x + h, N_TABLE.y + h, N_TABLE.z + envelope.z_max, 1.0, 1.0, 1.0, 1.0, max_opening, B_TABLE.x + r, B_TABLE.y + r],
        doc: format!(
            "TCP position (m, world), orientation quaternion w,x,y,z (normalised; approach within {} deg of straight down), finger width (0, {max_opening}] m, release point on the B-table (m, world)",
            envelope.max_tilt_deg
        ),
    }
}

/// The top-down action mode: `[x, y, yaw, width]` (z chosen by the binding or policy).
pub fn top_down_spec(envelope: &ReachEnvelope, max_opening: f32) -> BoxSpec {
    let h = envelope.xy_half;
    BoxSpec {
        name: "top_down".into(),
        shape: vec![4],
        dtype: Dtype::Float32,
        low: vec![N_TABLE.x - h, N_TABLE.y - h, -std::f32::consts::PI, 0.0],
        high: vec![N_TABLE.x + h, N_TABLE.y + h, std::f32::consts::PI, max_opening],
        doc: "grasp point x, y (m, world), closing-axis yaw (rad), finger width (m); approach straight down".into(),
    }
}
