//! The learned C2F grasp detector: checkpoints round-trip exactly, the
//! orientation bins encode and decode grasps, and training runs and lowers
//! the loss on a toy set.

use nalgebra::{Point3, Vector3};
use odip_agent::grasp::c2f_testing::{axis_from_roll, bin_direction, bin_of, roll_of, BINS};
use odip_agent::grasp::{action_from, rotation_from_axes, train_c2f, C2fConfig, C2fModel, CloudIndex, GraspSample, TrainGraspConfig};

/// A tray floor of 1,600 points with a 3 × 3 × 3 cm block at (0.05, 0.02).
fn toy_cloud(shift: f32) -> Vec<[f32; 3]> {
    let mut c = Vec::new();
    for i in 0..40 {
        for j in 0..40 {
            c.push([-0.16 + 0.008 * i as f32, -0.16 + 0.008 * j as f32, 0.0]);
        }
    }
    for i in 0..12 {
        for j in 0..12 {
            c.push([0.035 + shift + 0.0027 * i as f32, 0.005 + 0.0027 * j as f32, 0.03]);
        }
    }
    c
}

#[test]
fn checkpoints_round_trip_exactly() {
    let cfg = C2fConfig { edge: [8, 16], point: 16, head: 16, ..Default::default() };
    let model = C2fModel::new(&cfg, 7).unwrap();
    let index = CloudIndex::new(&toy_cloud(0.0), 12, Point3::new(0.0, 0.0, 0.45));
    let before = model.predict(&index).unwrap();
    let dir = std::env::temp_dir().join(format!("odip_c2f_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    model.save(dir.join("m")).unwrap();
    let loaded = C2fModel::load(dir.join("m")).unwrap();
    assert_eq!(loaded.config(), &cfg);
    assert_eq!(loaded.predict(&index).unwrap(), before, "a loaded model predicts bit-identically");
    // the same seed gives the same weights, another seed others
    assert_eq!(C2fModel::new(&cfg, 7).unwrap().predict(&index).unwrap(), before);
    assert_ne!(C2fModel::new(&cfg, 8).unwrap().predict(&index).unwrap().0, before.0);
    std::fs::remove_dir_all(&dir).ok();
}

/// The C2F checkpoint compiled into the library is the one in `models/grasp/`.
#[test]
fn shipped_checkpoint_is_the_one_in_models() {
    let shipped = C2fModel::shipped().unwrap();
    let file = C2fModel::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/grasp/c2f")).unwrap();
    assert_eq!(shipped.config(), file.config());
    let index = CloudIndex::new(&toy_cloud(0.0), shipped.config().k, Point3::new(0.0, 0.0, 0.45));
    assert_eq!(shipped.predict(&index).unwrap(), file.predict(&index).unwrap());
}

#[test]
fn bins_and_roll_encode_and_decode() {
    for b in 0..BINS {
        assert_eq!(bin_of(&bin_direction(b)), b);
    }
    let a = Vector3::new(0.3, -0.2, -0.9).normalize();
    let x = a.cross(&Vector3::new(1.0, 2.0, 0.5)).normalize();
    let [c, s] = roll_of(&a, &x);
    let back = axis_from_roll(&a, c, s);
    assert!(back.dot(&x).abs() > 0.9999, "closing axis decoded up to the half-turn symmetry");
    let r = rotation_from_axes(&a, &x);
    assert!((r * Vector3::z() - a).norm() < 1e-5);
}

#[test]
fn training_lowers_the_loss_on_a_toy_set() {
    let rot = rotation_from_axes(&-Vector3::z(), &Vector3::x());
    let samples: Vec<GraspSample> = (0..6)
        .map(|i| {
            let good = i % 2 == 0;
            let pos = if good { Point3::new(0.05, 0.02, 0.015) } else { Point3::new(-0.1, -0.1, 0.014) };
            GraspSample { cloud: toy_cloud(0.0), action: action_from(pos, &rot, 0.06), success: good, category: 0 }
        })
        .collect();
    let cfg = TrainGraspConfig { model: C2fConfig { edge: [8, 16], point: 16, head: 16, ..Default::default() }, steps: 100, batch: 1, val_fraction: 0.0, lr: 3e-3, ..Default::default() };
    let (_, report) = train_c2f(&cfg, &samples, |_| {}).unwrap();
    assert_eq!(report.steps, 100);
    let (first, last) = (report.losses[0].1, report.losses[1].1);
    assert!(first.is_finite() && last < first, "focal loss {first} -> {last}");
}
