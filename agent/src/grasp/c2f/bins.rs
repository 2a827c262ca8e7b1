//! The coarse grid of grasp orientations and the grasp ⇄ (bin, fine) encoding.
//!
//! A grasp orientation has three degrees of freedom. The coarse bins hold the
//! two that decide most outcomes in the cell — the **tilt** θ of the approach
//! `a` from straight down, and the **closing-axis direction** ψ, the angle of
//! the closing axis `x` in the horizontal plane (modulo a half turn: the
//! gripper is symmetric) — so that a score tells apart a grasp across a box
//! from one along it. The third, the **azimuth** φ of the tilt, is regressed
//! as `(cos φ, sin φ)`, and θ's place inside its bin as a residual:
//! `a = (sin θ cos φ, sin θ sin φ, −cos θ)`, and `x` is the unit vector
//! perpendicular to `a` whose horizontal part points along ψ.
//!
//! (The first grid binned the approach direction, `(θ, φ)`, and regressed the
//! roll about it: near vertical, where almost every grasp is, φ means little
//! and the roll everything, so a score could not separate a good grasp from
//! the same grasp turned by 90° — held-out AUC 0.54.)

use nalgebra::Vector3;

/// Tilt bins over [0°, 80°] (the reach envelope's limit).
pub const TILT_BINS: usize = 4;
/// Closing-axis bins over [0°, 180°), 15° each.
pub const AXIS_BINS: usize = 12;
/// All bins (tilt-major).
pub const BINS: usize = TILT_BINS * AXIS_BINS;
const TILT_MAX_DEG: f32 = 80.0;

/// A grasp orientation's coarse bin and its fine part.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Encoded {
    pub bin: usize,
    /// `(cos φ, sin φ)` of the tilt's azimuth (`(1, 0)` for a vertical approach).
    pub azimuth: [f32; 2],
    /// θ's place inside its tilt bin, in bin widths from the centre (−0.5 … 0.5).
    pub tilt_residual: f32,
}

fn tilt_width() -> f32 {
    (TILT_MAX_DEG / TILT_BINS as f32).to_radians()
}

/// Encodes approach `a` and closing axis `x` (unit, perpendicular).
pub fn encode(a: &Vector3<f32>, x: &Vector3<f32>) -> Encoded {
    let theta = (-a.z).clamp(-1.0, 1.0).acos();
    let tf = theta / tilt_width();
    let ti = (tf as usize).min(TILT_BINS - 1);
    let horizontal = (a.x * a.x + a.y * a.y).sqrt();
    let azimuth = if horizontal > 1e-6 { [a.x / horizontal, a.y / horizontal] } else { [1.0, 0.0] };
    let psi = x.y.atan2(x.x).rem_euclid(std::f32::consts::PI);
    let ai = ((psi / std::f32::consts::PI * AXIS_BINS as f32) as usize).min(AXIS_BINS - 1);
    Encoded { bin: ti * AXIS_BINS + ai, azimuth, tilt_residual: (tf - ti as f32 - 0.5).clamp(-0.5, 0.5) }
}

/// Approach and closing axis of bin `bin` with its fine part `(cos φ, sin φ)`
/// (need not be normalised) and tilt residual (clamped to its bin, and the tilt to
/// 79.75°).
pub fn decode(bin: usize, azimuth: [f32; 2], tilt_residual: f32) -> (Vector3<f32>, Vector3<f32>) {
    let (ti, ai) = (bin / AXIS_BINS, bin % AXIS_BINS);
    // a quarter degree short of the envelope's limit, so that rounding in the
    // quaternion of the action (or a turn about the approach) cannot cross it
    let theta = ((ti as f32 + 0.5 + tilt_residual.clamp(-0.5, 0.5)) * tilt_width()).clamp(0.0, (TILT_MAX_DEG - 0.25).to_radians());
    let phi = azimuth[1].atan2(azimuth[0]);
    let a = Vector3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), -theta.cos());
    let psi = (ai as f32 + 0.5) * std::f32::consts::PI / AXIS_BINS as f32;
    // the unit vector perpendicular to `a` whose horizontal part points along ψ
    // (`a.z` ≤ −cos 80°, so the vertical part is bounded)
    let (c, s) = (psi.cos(), psi.sin());
    let x = Vector3::new(c, s, -(a.x * c + a.y * s) / a.z).normalize();
    (a, x)
}

/// The bins beside `bin` in closing-axis direction (±15°, wrapping at 180°).
pub fn axis_neighbours(bin: usize) -> [usize; 2] {
    let (ti, ai) = (bin / AXIS_BINS, bin % AXIS_BINS);
    [ti * AXIS_BINS + (ai + 1) % AXIS_BINS, ti * AXIS_BINS + (ai + AXIS_BINS - 1) % AXIS_BINS]
}
