//! Issue 35, item 2: RL libraries clip actions to the action space's bounds and
//! sample inside them, so every vector within a spec's bounds must be an action
//! the cell accepts. The top-down width reached down to 0 (rejected:
//! `(0, 0.085]`), and the pose mode's quaternion box mostly held orientations
//! beyond the 80° tilt limit. Checked here on every corner of the bounds (where
//! f32 rounding bites) and on 20,000 uniform samples of each spec.

use odip_env::cell::{spaces, GorAction, ReachEnvelope};
use odip_env::physics::GripperParameters;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The action of a `pose_spec` vector (`[x, y, z, tilt, azimuth, yaw, width, rx, ry]`).
fn pose_action(v: &[f32]) -> GorAction {
    GorAction::tilted([v[0], v[1], v[2]], v[3], v[4], v[5], v[6]).with_release(v[7], v[8])
}

/// The action of a `top_down_spec` vector (`[x, y, yaw, width, rx, ry]`) at height `z`.
fn top_down_action(v: &[f32], z: f32) -> GorAction {
    GorAction::top_down(v[0], v[1], z, v[2], v[3]).with_release(v[4], v[5])
}

/// Every corner of `[low, high]`, then `n` uniform samples inside.
fn vectors(spec: &spaces::BoxSpec, n: usize) -> Vec<Vec<f32>> {
    let d = spec.low.len();
    let mut out: Vec<Vec<f32>> = (0..1usize << d).map(|m| (0..d).map(|j| if m >> j & 1 == 1 { spec.high[j] } else { spec.low[j] }).collect()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(35);
    out.extend((0..n).map(|_| (0..d).map(|j| rng.random_range(spec.low[j]..=spec.high[j])).collect()));
    out
}

#[test]
fn every_pose_and_top_down_vector_within_the_bounds_is_valid() {
    let envelope = ReachEnvelope::default();
    let max_opening = GripperParameters::default().max_opening;
    let pose = spaces::pose_spec(&envelope, max_opening);
    assert_eq!(pose.low.len(), 9);
    for v in vectors(&pose, 20_000) {
        if let Err(e) = pose_action(&v).validate(&envelope, max_opening) {
            panic!("pose vector {v:?} is within the bounds but invalid: {e}");
        }
    }
    let top = spaces::top_down_spec(&envelope, max_opening);
    assert_eq!(top.low.len(), 6);
    for v in vectors(&top, 20_000) {
        for z in [envelope.z_min, envelope.z_max] {
            if let Err(e) = top_down_action(&v, z).validate(&envelope, max_opening) {
                panic!("top-down vector {v:?} at z = {z} is within the bounds but invalid: {e}");
            }
        }
    }
}

#[test]
fn tilt_is_the_approach_angle_and_zero_tilt_is_top_down() {
    let envelope = ReachEnvelope::default();
    for (tilt, azimuth, yaw) in [(0.0f32, 0.0f32, 0.4f32), (0.5, 1.0, -2.0), (1.2, -3.0, 3.1), (80f32.to_radians(), 2.0, 0.0)] {
        let a = GorAction::tilted([0.0, 0.0, 0.1], tilt, azimuth, yaw, 0.05);
        let rot = a.validate(&envelope, 0.085).expect("valid");
        let approach = rot * nalgebra::Vector3::z();
        assert!((approach.angle(&-nalgebra::Vector3::z()) - tilt).abs() < 1e-5, "tilt {tilt}: approach {approach:?}");
        if tilt > 0.0 {
            // the approach leans towards the azimuth's horizontal direction
            let lean = nalgebra::Vector2::new(approach.x, approach.y).normalize();
            assert!((lean.x - azimuth.cos()).abs() < 1e-4 && (lean.y - azimuth.sin()).abs() < 1e-4, "azimuth {azimuth}: lean {lean:?}");
        } else {
            let t = GorAction::top_down(0.0, 0.0, 0.1, yaw, 0.05);
            for (q, r) in a.orientation.iter().zip(t.orientation) {
                assert!((q - r).abs() < 1e-6, "zero tilt {:?} is not top-down {:?}", a.orientation, t.orientation);
            }
        }
    }
    // just past the limit is still rejected, naming the orientation
    let beyond = GorAction::tilted([0.0, 0.0, 0.1], 80.1f32.to_radians(), 0.3, 0.0, 0.05);
    let err = beyond.validate(&envelope, 0.085).unwrap_err().to_string();
    assert!(err.contains("action.orientation") && err.contains("deg from straight down"), "{err}");
}
