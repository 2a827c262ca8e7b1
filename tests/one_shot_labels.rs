//! The one-shot box, derived only from the release pose and the robot's own
//! before/after B-table depth images, matches the released object's
//! ground-truth box: median IoU at least 0.5 (measured here: about 0.97). So does the
//! pick box, from the grasp point and the N-table depth before and after the GOR
//! (measured here: about 0.88, 128² images of 4–5-object piles).

mod common;
use odip_env::{Category, Cell, CellConfig, ResetOptions};

#[test]
fn one_shot_box_median_iou_is_at_least_half() {
    let mut cell = Cell::new(CellConfig { image_size: 128, support_views: 2, support_size: 48, pile_size: Some((4, 5)), ..Default::default() }).unwrap();
    let (mut ious, mut picks) = (Vec::new(), Vec::new());
    for (k, &cat) in Category::NOVEL.iter().enumerate() {
        let (mut obs, _) = cell.reset(100 + k as u64, &ResetOptions { category: Some(cat), pile_size: None }).unwrap();
        let mut misses = 0;
        for _ in 0..5 {
            let a = common::policy_action(&cell, &obs, misses).unwrap();
            let s = cell.step(&a).unwrap();
            misses = if s.info.grasp_success { 0 } else { misses + 1 };
            if let Some(rec) = &s.record {
                let iou = s.info.one_shot_iou.expect("a labelled step reports its IoU");
                ious.push(iou);
                // the box lies inside the MOA image
                let b = rec.one_shot_box;
                assert!(b.x0 >= 0.0 && b.y0 >= 0.0 && b.x1 <= 128.0 && b.y1 <= 128.0 && b.area() > 0.0);
                // a pick box comes with its evaluation-only IoU, and lies inside the UDO image
                assert_eq!(rec.pick_box.is_some(), s.info.pick_box_iou.is_some());
                if let (Some(p), Some(iou)) = (rec.pick_box, s.info.pick_box_iou) {
                    assert!(p.x0 >= 0.0 && p.y0 >= 0.0 && p.x1 <= 128.0 && p.y1 <= 128.0 && p.area() > 0.0);
                    picks.push(iou);
                }
            }
            obs = s.observation;
            if s.terminated {
                break;
            }
        }
    }
    assert!(ious.len() >= 4, "too few labels to judge: {}", ious.len());
    ious.sort_by(f32::total_cmp);
    let median = ious[ious.len() / 2];
    eprintln!("one-shot IoU over {} labels: median {median:.3}, min {:.3}", ious.len(), ious[0]);
    assert!(median >= 0.5, "median one-shot IoU {median}");
    assert!(picks.len() * 4 >= ious.len() * 3, "pick boxes on {} of {} GORs", picks.len(), ious.len());
    picks.sort_by(f32::total_cmp);
    let pick_median = picks[picks.len() / 2];
    eprintln!("pick box IoU over {} GORs: median {pick_median:.3}, min {:.3}", picks.len(), picks[0]);
    assert!(pick_median >= 0.5, "median pick box IoU {pick_median}");
}
