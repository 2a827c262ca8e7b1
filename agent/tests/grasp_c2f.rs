//! The learned C2F grasp detector: checkpoints round-trip exactly, the
//! orientation bins encode and decode grasps, and training runs and lowers
//! the loss on a toy set (the network's and the quality head's).

use nalgebra::{Point3, Vector3};
use odip_agent::grasp::c2f_testing::{axis_neighbours, decode, encode, AXIS_BINS, BINS};
use odip_agent::grasp::{
    action_from, action_pose, rotation_from_axes, train_c2f, train_c2f_from, C2fConfig, C2fModel, CloudIndex, GraspSample, TrainGraspConfig,
};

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
    // the policy's path: the head on some points only, then the fine outputs of fewer
    // (the same function; a matrix product of a few rows may round differently)
    let close = |a: &[f32], b: &[f32]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-5 * (1.0 + y.abs()));
    let rows = [3u32, 700, 1650, 1700];
    let (scores, hidden) = model.scores(&index, &rows).unwrap();
    let fine = model.fine_at(&hidden, &[1, 3]).unwrap();
    let per_point = BINS * odip_agent::grasp::c2f_testing::FINE;
    for (r, &i) in rows.iter().enumerate() {
        let i = i as usize;
        assert!(close(&scores[r * BINS..(r + 1) * BINS], &before.0[i * BINS..(i + 1) * BINS]), "scores of point {i}");
    }
    for (k, &r) in [1usize, 3].iter().enumerate() {
        let i = rows[r] as usize;
        assert!(close(&fine[k * per_point..(k + 1) * per_point], &before.1[i * per_point..(i + 1) * per_point]), "fine outputs of point {i}");
    }
    assert!(model.scores(&index, &[5000]).is_err() && model.fine_at(&hidden, &[4]).is_err(), "rows out of range are errors");
    std::fs::remove_dir_all(&dir).ok();
}

/// The C2F checkpoint compiled into the library is the one in `models/grasp/`.
#[test]
fn shipped_checkpoint_is_the_one_in_models() {
    let shipped = C2fModel::shipped().unwrap();
    let file = C2fModel::load(concat!(env!("CARGO_MANIFEST_DIR"), "/models/grasp/c2f")).unwrap();
    assert_eq!(shipped.config(), file.config());
    let index = CloudIndex::new(&toy_cloud(0.0), shipped.config().k, Point3::new(0.0, 0.0, 0.45));
    assert_eq!(shipped.predict(&index).unwrap(), file.predict(&index).unwrap());
}

#[test]
fn bins_encode_and_decode() {
    // every bin's decoded orientation falls back into it, at any azimuth and residual
    for b in 0..BINS {
        for (az, res) in [([1.0, 0.0], 0.0), ([0.2, -0.9], 0.3), ([-0.7, 0.7], -0.4)] {
            let (a, x) = decode(b, az, res);
            assert!((a.norm() - 1.0).abs() < 1e-5 && (x.norm() - 1.0).abs() < 1e-5 && a.dot(&x).abs() < 1e-5);
            let e = encode(&a, &x);
            assert_eq!(e.bin, b, "bin {b} azimuth {az:?} residual {res}");
            assert!((e.tilt_residual - res).abs() < 1e-3, "bin {b}: residual {res} -> {}", e.tilt_residual);
        }
    }
    // a tilted grasp round-trips its tilt and azimuth; its closing axis up to the bin width
    let a = Vector3::new(0.3, -0.2, -0.9).normalize();
    let x = a.cross(&Vector3::new(1.0, 2.0, 0.5)).normalize();
    let e = encode(&a, &x);
    let (a2, x2) = decode(e.bin, e.azimuth, e.tilt_residual);
    assert!((a2 - a).norm() < 1e-4, "approach {a:?} -> {a2:?}");
    assert!(x2.dot(&x).abs() > (10f32).to_radians().cos(), "closing axis within a bin's width, up to the half turn");
    let r = rotation_from_axes(&a, &x);
    assert!((r * Vector3::z() - a).norm() < 1e-5);
    // the same grasp turned by 90° about its approach is another bin: the score can tell them apart
    let down = -Vector3::z();
    let (b0, b90) = (encode(&down, &Vector3::x()).bin, encode(&down, &Vector3::y()).bin);
    assert_eq!((b0 as isize - b90 as isize).unsigned_abs(), AXIS_BINS / 2);
    // the steepest decodable grasp stays inside the 80° envelope after the round trip
    // through an action's quaternion and every turn about its approach (the policy's sweep)
    let (a, x) = decode(BINS - 1, [0.6, -0.8], 0.5);
    for t in 0..AXIS_BINS {
        let turn = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), t as f32 * std::f32::consts::PI / AXIS_BINS as f32);
        let action = action_from(Point3::new(0.0, 0.0, 0.05), &(rotation_from_axes(&a, &x) * turn), 0.05);
        let tilt = (-(action_pose(&action).rotation * Vector3::z()).z).acos().to_degrees();
        assert!(tilt < 80.0, "turn {t}: tilt {tilt}");
    }
    // the half-turn symmetry: x and −x are one bin; neighbours wrap
    assert_eq!(encode(&down, &-Vector3::y()).bin, b90);
    assert_eq!(axis_neighbours(0), [1, AXIS_BINS - 1]);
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
    let cfg = TrainGraspConfig {
        model: C2fConfig { edge: [8, 16], point: 16, head: 16, ..Default::default() },
        steps: 100,
        batch: 1,
        val_fraction: 0.0,
        lr: 3e-3,
        quality_steps: 1000,
        quality_batch: 32,
        ..Default::default()
    };
    let (model, report) = train_c2f(&cfg, &samples, |_| {}).unwrap();
    assert_eq!(report.steps, 100);
    let (first, last) = (report.losses[0].1, report.losses[1].1);
    assert!(first.is_finite() && last < first, "focal loss {first} -> {last}");
    // the quality head learns the toy set too: the block's grasp above the floor's
    let (qf, ql) = (report.quality_losses[0].1, report.quality_losses[1].1);
    assert!(qf.is_finite() && ql < qf, "quality loss {qf} -> {ql}");
    let q = model.quality(&[samples[0].quality_features(), samples[1].quality_features()]).unwrap();
    assert!(q[0] > 0.5 && q[1] < 0.5, "quality of the good and the bad grasp: {q:?}");

    // from a checkpoint with no network steps, the network stays bit for bit and the quality head goes on
    let index = CloudIndex::new(&toy_cloud(0.0), 12, Point3::new(0.0, 0.0, 0.45));
    let before = model.predict(&index).unwrap();
    let flipped: Vec<GraspSample> = samples.iter().map(|s| GraspSample { success: !s.success, ..s.clone() }).collect();
    let (again, report) = train_c2f_from(model, &TrainGraspConfig { steps: 0, ..cfg.clone() }, &flipped, |_| {}).unwrap();
    assert_eq!(report.steps, 0);
    assert_eq!(again.predict(&index).unwrap(), before, "no network steps: the same network");
    let q = again.quality(&[samples[0].quality_features(), samples[1].quality_features()]).unwrap();
    assert!(q[0] < 0.5 && q[1] > 0.5, "the quality head learned the flipped labels: {q:?}");

    // an ensemble: two fresh heads beside the trained one, all trained on the first labels
    assert!(C2fModel::new(&C2fConfig { quality_heads: 0, ..cfg.model.clone() }, 0).is_err(), "no quality head is an error");
    let grown = again.with_quality_heads(3, 1).unwrap();
    assert_eq!(grown.config().quality_heads, 3);
    let (ens, report) = train_c2f_from(grown, &TrainGraspConfig { steps: 0, ..cfg }, &samples, |_| {}).unwrap();
    assert_eq!(ens.predict(&index).unwrap(), before, "adding heads leaves the network as it was");
    let feats = [samples[0].quality_features(), samples[1].quality_features()];
    let heads = ens.quality_per_head(&feats).unwrap();
    assert_eq!(heads.len(), 3);
    assert_eq!(report.quality_head_val_aucs.len(), 3);
    for (h, q) in heads.iter().enumerate() {
        assert!(q[0] > 0.5 && q[1] < 0.5, "head {h} learned the labels: {q:?}");
    }
    assert_ne!(heads[1], heads[2], "fresh heads start from their own weights");
    // the ensemble's probability lies between its heads' (the sigmoid of the mean logit)
    let q = ens.quality(&feats).unwrap();
    for r in 0..2 {
        let (lo, hi) = heads.iter().map(|h| h[r]).fold((1.0f32, 0.0f32), |(a, b), v| (a.min(v), b.max(v)));
        assert!(lo <= q[r] && q[r] <= hi, "row {r}: {} outside its heads' {lo}..{hi}", q[r]);
    }
    let dir = std::env::temp_dir().join(format!("odip_c2f_ens_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    ens.save(dir.join("m")).unwrap();
    let loaded = C2fModel::load(dir.join("m")).unwrap();
    assert_eq!(loaded.quality(&feats).unwrap(), q, "a loaded ensemble scores bit-identically");
    assert!(loaded.with_quality_heads(2, 0).is_err(), "heads are not dropped");
    // a checkpoint written before there could be several heads (no `quality_heads`) has one
    let json = std::fs::read_to_string(dir.join("m.json")).unwrap();
    let old_json = json.replace(",\n    \"quality_heads\": 3", "");
    assert!(!old_json.contains("quality_heads"), "{old_json}");
    std::fs::write(dir.join("m.json"), old_json).unwrap();
    let one = C2fModel::load(dir.join("m")).unwrap();
    assert_eq!(one.config().quality_heads, 1);
    assert_eq!(one.quality(&feats).unwrap(), ens.quality_per_head(&feats).unwrap()[0], "its head is the first of the file");
    std::fs::remove_dir_all(&dir).ok();
}
