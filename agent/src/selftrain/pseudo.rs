//! Pseudo-labels of UDO images, and (evaluation only) their precision and recall.
//!
//! [`pseudo_label`] sees the previous stage's model, one UDO image, the robot's support
//! crops of that image's category and the filter settings: its signature gives it no
//! path to the simulator's ground truth. [`PseudoQuality`] is computed afterwards, for
//! the report, from the ground truth stored in the database's evaluation-only table.
use odip_env::cell::InstanceTruth;
use odip_env::image::RgbImage;
use odip_env::Category;
use serde::{Deserialize, Serialize};

use super::preset::PseudoLabelConfig;
use crate::detect::data::images_to_tensor;
use crate::detect::{iou, nms_detections, Detection, FewShotModel};
use crate::error::Result;

/// Pseudo-labels of one UDO image: [`candidates`] (NMS at `cfg.nms_iou`), then the
/// boxes scoring at least `cutoff`, best first, at most `cfg.max_per_image`. `cutoff` is
/// the round's score, already resolved from `cfg.cutoff` (which this does not read).
pub fn pseudo_label(
    model: &FewShotModel,
    udo: &RgbImage,
    shots: &[RgbImage],
    category_id: u32,
    cfg: &PseudoLabelConfig,
    cutoff: f32,
) -> Result<Vec<Detection>> {
    let mut kept: Vec<Detection> = candidates(model, udo, shots, category_id, cfg.nms_iou)?.into_iter().filter(|d| d.score >= cutoff).collect();
    kept.sort_by(|a, b| b.score.total_cmp(&a.score));
    kept.truncate(cfg.max_per_image);
    Ok(kept)
}

/// `labels` with the robot's pick box in place of those overlapping it at IoU ≥
/// `overlap` (the same object, boxed by the model): the pick box first, at score 1.
pub fn with_pick_box(labels: Vec<Detection>, pick: &[f32; 4], category_id: u32, overlap: f32) -> Vec<Detection> {
    let mut out = vec![Detection { bbox: *pick, score: 1.0, category_id }];
    out.extend(labels.into_iter().filter(|d| iou(&d.bbox, pick) < overlap));
    out
}

/// Every detection of one image: one detection pass per support shot (1-shot each, as
/// the original), the results concatenated, NMS at `nms_iou`.
pub fn candidates(model: &FewShotModel, image: &RgbImage, shots: &[RgbImage], category_id: u32, nms_iou: f32) -> Result<Vec<Detection>> {
    let mc = model.net.config();
    let qf = model.net.query_features(&images_to_tensor(&[image], mc.query_size)?)?;
    let mut all = Vec::new();
    for shot in shots {
        let sf = model.net.support_features(&images_to_tensor(&[shot], mc.support_size)?)?;
        all.extend(model.net.detect_features(&qf, &sf, 1, category_id, image.width, image.height)?);
    }
    Ok(nms_detections(&all, nms_iou))
}

/// The score the labelling model gives the robot's own one-shot box on a MOA image:
/// the best of its [`candidates`] overlapping `one_shot` (xyxy) at IoU ≥ 0.5, or 0 when
/// none does. The one-shot box is the robot's label, not ground truth.
pub fn one_shot_score(model: &FewShotModel, moa: &RgbImage, shots: &[RgbImage], category_id: u32, one_shot: &[f32; 4], nms_iou: f32) -> Result<f32> {
    let dets = candidates(model, moa, shots, category_id, nms_iou)?;
    Ok(dets.iter().filter(|d| iou(&d.bbox, one_shot) >= 0.5).map(|d| d.score).fold(0.0, f32::max))
}

/// The score cutoff of a round from the [`one_shot_score`]s of its MOA images:
/// `max(fraction × median, floor)` (the median of an even count is the mean of the
/// middle two; with no scores, `floor`).
pub fn relative_cutoff(scores: &[f32], fraction: f32, floor: f32) -> f32 {
    let mut v: Vec<f32> = scores.iter().copied().filter(|s| s.is_finite()).collect();
    if v.is_empty() {
        return floor;
    }
    v.sort_by(f32::total_cmp);
    let n = v.len();
    let median = if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) };
    (fraction * median).max(floor)
}

/// Matches of pseudo-labels against the ground truth at IoU ≥ 0.5 (greedy by score).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PseudoQuality {
    pub labels: usize,
    /// Visible (not heavily occluded) instances of the pile's category.
    pub instances: usize,
    pub matched: usize,
}

impl PseudoQuality {
    /// Scores `labels` of an image against its truth (instances of `category` only).
    pub fn of(labels: &[Detection], truth: &[InstanceTruth], category: Category) -> PseudoQuality {
        let gts: Vec<[f32; 4]> =
            truth.iter().filter(|t| t.category == category && !t.heavily_occluded).filter_map(|t| t.tight_box.map(|b| b.to_xyxy())).collect();
        let mut used = vec![false; gts.len()];
        let mut matched = 0;
        let mut order: Vec<&Detection> = labels.iter().collect();
        order.sort_by(|a, b| b.score.total_cmp(&a.score));
        for d in order {
            let best = gts.iter().enumerate().filter(|(j, _)| !used[*j]).map(|(j, g)| (j, iou(&d.bbox, g))).max_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((j, v)) = best {
                if v >= 0.5 {
                    used[j] = true;
                    matched += 1;
                }
            }
        }
        PseudoQuality { labels: labels.len(), instances: gts.len(), matched }
    }
    pub fn add(&mut self, o: PseudoQuality) {
        self.labels += o.labels;
        self.instances += o.instances;
        self.matched += o.matched;
    }
    /// Matched / labels (1 when there are no labels).
    pub fn precision(&self) -> f64 {
        if self.labels == 0 {
            1.0
        } else {
            self.matched as f64 / self.labels as f64
        }
    }
    /// Matched / instances.
    pub fn recall(&self) -> f64 {
        if self.instances == 0 {
            0.0
        } else {
            self.matched as f64 / self.instances as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use odip_env::image::PixelBox;

    fn inst(b: [f32; 4], category: Category, occluded: bool) -> InstanceTruth {
        InstanceTruth {
            instance_id: 1,
            category,
            tight_box: Some(PixelBox { x0: b[0], y0: b[1], x1: b[2], y1: b[3] }),
            amodal_box: PixelBox { x0: b[0], y0: b[1], x1: b[2], y1: b[3] },
            visibility: 1.0,
            visible_pixels: 100,
            heavily_occluded: occluded,
        }
    }

    #[test]
    fn relative_cutoff_is_a_fraction_of_the_median_with_a_floor() {
        assert_eq!(relative_cutoff(&[0.1, 0.3, 0.2], 0.5, 0.05), 0.1);
        assert_eq!(relative_cutoff(&[0.4, 0.0, 0.2, 0.3], 0.5, 0.05), 0.125);
        // f_0 finding few of the boxes: the median is 0, the floor holds
        assert_eq!(relative_cutoff(&[0.0, 0.0, 0.3], 0.5, 0.05), 0.05);
        assert_eq!(relative_cutoff(&[], 0.5, 0.05), 0.05);
        assert_eq!(relative_cutoff(&[f32::NAN, 0.6], 0.5, 0.05), 0.3);
    }

    #[test]
    fn the_pick_box_replaces_the_labels_of_its_object() {
        let d = |b: [f32; 4], s: f32| Detection { bbox: b, score: s, category_id: 3 };
        let labels = vec![d([0.0, 0.0, 12.0, 12.0], 0.4), d([20.0, 20.0, 30.0, 30.0], 0.3), d([2.0, 2.0, 8.0, 8.0], 0.2)];
        let out = with_pick_box(labels, &[0.0, 0.0, 10.0, 10.0], 3, 0.3);
        // the loose box of the picked object (IoU 0.69) and the one inside it (0.36) go
        assert_eq!(out, vec![d([0.0, 0.0, 10.0, 10.0], 1.0), d([20.0, 20.0, 30.0, 30.0], 0.3)]);
        assert_eq!(with_pick_box(Vec::new(), &[1.0, 1.0, 2.0, 2.0], 3, 0.3).len(), 1);
    }

    #[test]
    fn quality_counts_greedy_matches_of_the_pile_category() {
        let truth = vec![
            inst([0.0, 0.0, 10.0, 10.0], Category::Cube, false),
            inst([20.0, 20.0, 30.0, 30.0], Category::Cube, false),
            inst([40.0, 40.0, 50.0, 50.0], Category::Cube, true),
            inst([60.0, 60.0, 70.0, 70.0], Category::Can, false),
        ];
        let d = |b: [f32; 4], s: f32| Detection { bbox: b, score: s, category_id: 1 };
        // two boxes on the first cube (one is a duplicate), one on the can, one on nothing
        let labels = vec![d([0.0, 0.0, 10.0, 10.0], 0.9), d([1.0, 0.0, 10.0, 10.0], 0.8), d([60.0, 60.0, 70.0, 70.0], 0.7), d([90.0; 4], 0.6)];
        let q = PseudoQuality::of(&labels, &truth, Category::Cube);
        assert_eq!(q, PseudoQuality { labels: 4, instances: 2, matched: 1 });
        assert_eq!((q.precision(), q.recall()), (0.25, 0.5));
        assert_eq!(PseudoQuality::default().precision(), 1.0);
    }
}
