//! The coarse grid of approach directions and the grasp ⇄ (bin, roll) encoding.
//!
//! An approach direction is `(pitch θ, yaw φ)`: `a = (sin θ cos φ, sin θ sin φ, −cos θ)`.
//! Its reference closing axis is world x carried along by the smallest
//! rotation from straight down to `a`; the roll `r` turns the closing axis
//! about `a` from that reference.

use nalgebra::{Unit, UnitQuaternion, Vector3};

/// Pitch bins over [0°, 80°].
pub const PITCH_BINS: usize = 4;
/// Yaw bins over [0°, 360°).
pub const YAW_BINS: usize = 12;
/// All bins.
pub const BINS: usize = PITCH_BINS * YAW_BINS;
const PITCH_MAX_DEG: f32 = 80.0;

/// Approach direction at the centre of bin `b` (pitch-major).
pub fn bin_direction(b: usize) -> Vector3<f32> {
    let (pi, yi) = (b / YAW_BINS, b % YAW_BINS);
    let theta = ((pi as f32 + 0.5) * PITCH_MAX_DEG / PITCH_BINS as f32).to_radians();
    let phi = (yi as f32 + 0.5) * std::f32::consts::TAU / YAW_BINS as f32;
    Vector3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), -theta.cos())
}

/// The bin of approach direction `a` (unit).
pub fn bin_of(a: &Vector3<f32>) -> usize {
    let theta = (-a.z).clamp(-1.0, 1.0).acos().to_degrees();
    let pi = ((theta / (PITCH_MAX_DEG / PITCH_BINS as f32)) as usize).min(PITCH_BINS - 1);
    let phi = a.y.atan2(a.x).rem_euclid(std::f32::consts::TAU);
    let yi = ((phi / std::f32::consts::TAU * YAW_BINS as f32) as usize).min(YAW_BINS - 1);
    pi * YAW_BINS + yi
}

/// Reference closing axis for approach `a`.
pub fn reference_axis(a: &Vector3<f32>) -> Vector3<f32> {
    let down = -Vector3::z();
    let r = UnitQuaternion::rotation_between(&down, a).unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI));
    r * Vector3::x()
}

/// Roll of closing axis `x` about approach `a`, as `(cos 2r, sin 2r)`.
pub fn roll_of(a: &Vector3<f32>, x: &Vector3<f32>) -> [f32; 2] {
    let x0 = reference_axis(a);
    let y0 = a.cross(&x0);
    let r = x.dot(&y0).atan2(x.dot(&x0));
    [(2.0 * r).cos(), (2.0 * r).sin()]
}

/// Closing axis from approach `a` and a predicted `(cos 2r, sin 2r)`.
pub fn axis_from_roll(a: &Vector3<f32>, c2: f32, s2: f32) -> Vector3<f32> {
    let r = 0.5 * s2.atan2(c2);
    let rot = UnitQuaternion::from_axis_angle(&Unit::new_normalize(*a), r);
    rot * reference_axis(a)
}
