//! A top-down grasp at the centre of the highest object of a pile, closing
//! across its narrowest horizontal axis (ground truth: allowed in tests
//! only), succeeds at least 80% of the time for each novel category
//! (measured over 12 seeded piles × 3 grasps: cube 0.86, can 0.86, box 0.94, bottle 0.92).

use nalgebra::Vector3;
use odip_env::{Category, Cell, CellConfig, GorAction, ResetOptions, Table};

/// A grasp computed from the privileged pose of the highest N-table object.
fn truth_grasp(cell: &Cell) -> Option<GorAction> {
    let scene = cell.scene();
    let best = scene
        .on_table(Table::N)
        .into_iter()
        .filter_map(|i| scene.world.pose(scene.objects[i].body).map(|p| (i, p)))
        .max_by(|a, b| a.1.translation.z.total_cmp(&b.1.translation.z))?;
    let (i, pose) = best;
    let o = &scene.objects[i];
    let half = scene.model(o.category).half_extents.component_mul(&o.style.scale);
    // the local axis that is most horizontal among the two narrowest
    let mut axes: Vec<(f32, Vector3<f32>)> = (0..3).map(|k| (half[k], pose.rotation * Vector3::ith(k, 1.0))).collect();
    axes.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (h, axis) = axes.iter().take(2).max_by(|a, b| (1.0 - a.1.z.abs()).total_cmp(&(1.0 - b.1.z.abs())))?;
    let yaw = axis.y.atan2(axis.x);
    let c = pose.translation.vector;
    let z = c.z.max(0.014);
    let width = (2.0 * h + 0.03).min(0.085);
    Some(GorAction::top_down(c.x.clamp(-0.16, 0.16), c.y.clamp(-0.16, 0.16), z, yaw, width))
}

#[test]
fn grasp_at_truth_centre_succeeds_per_category() {
    let mut cell = Cell::new(CellConfig::default()).unwrap();
    for &cat in &Category::NOVEL {
        let (mut ok, mut n) = (0, 0);
        for seed in 0..12u64 {
            cell.reset(seed, &ResetOptions { category: Some(cat), pile_size: None }).unwrap();
            for _ in 0..3 {
                let Some(a) = truth_grasp(&cell) else { break };
                let out = cell.step(&a).unwrap();
                n += 1;
                ok += out.info.grasp_success as u32;
                if !out.info.grasp_success {
                    eprintln!("{cat} seed {seed}: miss at {:?} gap {:.4}", a.position, out.info.finger_gap);
                }
            }
        }
        let rate = ok as f32 / n as f32;
        eprintln!("{cat}: {ok}/{n} = {rate:.2}");
        assert!(rate >= 0.8, "{cat}: grasp success {rate:.2} < 0.8");
    }
}
