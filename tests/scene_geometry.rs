//! Geometry pins: a cube at a known pose renders with its box within 1 px of
//! the analytic projection of its corners; piles settle and nothing falls
//! through a table over many seeded resets.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use odip_env::cell::{GroundTruth, Randomization, Scene};
use odip_env::{Category, Cell, CellConfig, ResetOptions, Table};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn cube_box_matches_analytic_projection_within_one_pixel() {
    let cfg = CellConfig::default();
    let mut scene = Scene::new(cfg.physics.clone(), cfg.gripper.clone(), 256, cfg.focal_256).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    scene.clear(256, cfg.focal_256, &Randomization::none(), &mut rng);
    let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4);
    let pose = Isometry3::from_parts(Translation3::new(0.03, -0.02, 0.0145), rot);
    let i = scene.spawn(Category::Cube, pose, Table::N, &mut rng).unwrap();
    let frame = scene.render_table(Table::N).unwrap();
    let truth = GroundTruth::from_frame(&scene, Table::N, &frame, &scene.cameras[0]);
    let tight = truth.instances[0].tight_box.unwrap();
    // analytic: every vertex of the styled cube mesh (a 2.9 cm cube with 1.5 mm chamfers) projected by the camera
    let o = &scene.objects[i];
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for v in &scene.model(Category::Cube).variants[0].vertices {
        let p = pose * Point3::from(Vector3::from(v.position).component_mul(&o.style.scale));
        let (q, _) = scene.cameras[0].project(&p).unwrap();
        lo = [lo[0].min(q.x), lo[1].min(q.y)];
        hi = [hi[0].max(q.x), hi[1].max(q.y)];
    }
    let err = [(tight.x0 - lo[0]).abs(), (tight.y0 - lo[1]).abs(), (tight.x1 - hi[0]).abs(), (tight.y1 - hi[1]).abs()];
    assert!(err.iter().all(|e| *e <= 1.0), "tight {tight:?} vs analytic {lo:?}..{hi:?}: errors {err:?}");
    assert!((truth.instances[0].visibility - 1.0).abs() < 0.1, "an unoccluded cube is fully visible: {}", truth.instances[0].visibility);
}

#[test]
fn piles_settle_and_nothing_falls_through_a_table() {
    let mut cell = Cell::new(CellConfig { image_size: 64, ..Default::default() }).unwrap();
    for seed in 0..12u64 {
        let cat = Category::NOVEL[seed as usize % 4];
        let (_, info) = cell.reset(seed, &ResetOptions { category: Some(cat), pile_size: None }).unwrap();
        assert!(info.settled, "seed {seed} ({cat}): pile still moving after {} s", info.settle_time_s);
        assert_eq!(info.fell_through, 0, "seed {seed}: an object fell through a table");
        let (lo, _) = cat.dense_pile_range();
        assert!(info.pile_size + 3 >= lo, "seed {seed}: {} of at least {lo} objects stayed in the tray", info.pile_size);
        let scene = cell.scene();
        for i in scene.on_table(Table::N) {
            let z = scene.world.pose(scene.objects[i].body).unwrap().translation.z;
            assert!(z > 0.0, "seed {seed}: object {i} rests below the table top (z = {z})");
        }
    }
}
