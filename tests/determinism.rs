//! The same seed gives bit-identical images, clouds, labels and rewards —
//! across two cells, and after other episodes ran on the same cell.

mod common;
use odip_env::{Cell, ResetOptions};

/// Per step: UDO and MOA pixels, the cloud, the released box and the reward.
type Trace = Vec<(Vec<u8>, Vec<u8>, Vec<[f32; 3]>, Option<[f32; 4]>, f32)>;

fn run(cell: &mut Cell, seed: u64) -> Trace {
    let (mut obs, _) = cell.reset(seed, &ResetOptions::default()).unwrap();
    let mut out = vec![(obs.udo_rgb.data.clone(), obs.moa_rgb.data.clone(), obs.cloud.clone(), None, 0.0)];
    let mut misses = 0;
    for _ in 0..3 {
        let a = common::policy_action(cell, &obs, misses).unwrap();
        let s = cell.step(&a).unwrap();
        misses = if s.info.grasp_success { 0 } else { misses + 1 };
        let label = s.record.as_ref().map(|r| r.one_shot_box.to_xyxy());
        let sup = s.record.as_ref().map(|r| r.supports.iter().flat_map(|i| i.data.clone()).collect::<Vec<u8>>()).unwrap_or_default();
        out.push((s.observation.udo_rgb.data.clone(), [s.observation.moa_rgb.data.clone(), sup].concat(), s.observation.cloud.clone(), label, s.reward));
        obs = s.observation;
    }
    out
}

#[test]
fn same_seed_same_images_labels_and_rewards() {
    let mut a = Cell::new(common::small_config()).unwrap();
    let mut b = Cell::new(common::small_config()).unwrap();
    let first = run(&mut a, 11);
    run(&mut b, 5); // another episode first: no state may leak into the next
    let second = run(&mut b, 11);
    assert_eq!(first.len(), second.len());
    for (i, (x, y)) in first.iter().zip(&second).enumerate() {
        assert!(x.0 == y.0, "UDO image of step {i} differs");
        assert!(x.1 == y.1, "MOA image or supports of step {i} differ");
        assert_eq!(x.2, y.2, "cloud of step {i} differs");
        assert_eq!(x.3, y.3, "one-shot box of step {i} differs");
        assert_eq!(x.4, y.4, "reward of step {i} differs");
    }
    // and a different seed gives a different scene
    let other = run(&mut a, 12);
    assert!(other[0].0 != first[0].0);
}
