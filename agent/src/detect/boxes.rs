//! Box utilities: `[x0, y0, x1, y1]` (xyxy) and `[x, y, w, h]` (xywh, COCO) boxes in
//! pixels, IoU, greedy non-maximum suppression and top-k. Plain Rust, no tensors.
use serde::{Deserialize, Serialize};

/// One predicted box: xyxy pixels in the query image, a score in `[0, 1]`, a category.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    pub bbox: [f32; 4],
    pub score: f32,
    pub category_id: u32,
}

/// `[x, y, w, h]` → `[x0, y0, x1, y1]`.
pub fn xywh_to_xyxy(b: [f32; 4]) -> [f32; 4] {
    [b[0], b[1], b[0] + b[2], b[1] + b[3]]
}

/// `[x0, y0, x1, y1]` → `[x, y, w, h]`.
pub fn xyxy_to_xywh(b: [f32; 4]) -> [f32; 4] {
    [b[0], b[1], b[2] - b[0], b[3] - b[1]]
}

/// Area of an xyxy box (0 for inverted boxes).
pub fn area(b: &[f32; 4]) -> f32 {
    (b[2] - b[0]).max(0.0) * (b[3] - b[1]).max(0.0)
}

/// Intersection over union of two xyxy boxes; 0 when the union is empty.
pub fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let union = area(a) + area(b) - inter;
    if union <= 0.0 {
        0.0
    } else {
        inter / union
    }
}

/// Indices of the `k` largest scores, best first; ties keep the lower index first.
/// NaN scores sort last.
pub fn top_k(scores: &[f32], k: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| {
        let (sa, sb) = (scores[a], scores[b]);
        match (sa.is_nan(), sb.is_nan()) {
            (true, true) => std::cmp::Ordering::Equal,
            (true, false) => std::cmp::Ordering::Greater,
            (false, true) => std::cmp::Ordering::Less,
            _ => sb.partial_cmp(&sa).unwrap(),
        }
    });
    idx.truncate(k);
    idx
}

/// Greedy NMS: visits boxes by descending score and keeps one unless it overlaps an
/// already kept box with IoU strictly greater than `iou_threshold`. Returns kept indices,
/// best first.
pub fn nms(boxes: &[[f32; 4]], scores: &[f32], iou_threshold: f32) -> Vec<usize> {
    assert_eq!(boxes.len(), scores.len(), "nms: {} boxes but {} scores", boxes.len(), scores.len());
    let mut keep: Vec<usize> = Vec::new();
    for i in top_k(scores, scores.len()) {
        if keep.iter().all(|&j| iou(&boxes[i], &boxes[j]) <= iou_threshold) {
            keep.push(i);
        }
    }
    keep
}

/// NMS over detections, separately per category; the result is sorted by score.
pub fn nms_detections(dets: &[Detection], iou_threshold: f32) -> Vec<Detection> {
    let mut cats: Vec<u32> = dets.iter().map(|d| d.category_id).collect();
    cats.sort();
    cats.dedup();
    let mut out = Vec::new();
    for c in cats {
        let sub: Vec<Detection> = dets.iter().filter(|d| d.category_id == c).copied().collect();
        let boxes: Vec<[f32; 4]> = sub.iter().map(|d| d.bbox).collect();
        let scores: Vec<f32> = sub.iter().map(|d| d.score).collect();
        out.extend(nms(&boxes, &scores, iou_threshold).into_iter().map(|i| sub[i]));
    }
    let scores: Vec<f32> = out.iter().map(|d| d.score).collect();
    top_k(&scores, out.len()).into_iter().map(|i| out[i]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_known_boxes() {
        // 10x10 boxes shifted by 5: intersection 50, union 150.
        assert_eq!(iou(&[0., 0., 10., 10.], &[5., 0., 15., 10.]), 50.0 / 150.0);
        assert_eq!(iou(&[0., 0., 10., 10.], &[0., 0., 10., 10.]), 1.0);
        assert_eq!(iou(&[0., 0., 10., 10.], &[10., 0., 20., 10.]), 0.0);
        assert_eq!(iou(&[0., 0., 0., 0.], &[0., 0., 0., 0.]), 0.0);
    }

    #[test]
    fn xywh_round_trip() {
        let b = [3.5, 4.0, 10.25, 7.0];
        assert_eq!(xyxy_to_xywh(xywh_to_xyxy(b)), b);
        assert_eq!(xywh_to_xyxy(b), [3.5, 4.0, 13.75, 11.0]);
    }

    #[test]
    fn top_k_is_stable_and_puts_nan_last() {
        assert_eq!(top_k(&[0.1, 0.9, f32::NAN, 0.9, 0.5], 4), vec![1, 3, 4, 0]);
        assert_eq!(top_k(&[1.0], 5), vec![0]);
    }

    #[test]
    fn nms_suppresses_overlaps_only_above_threshold() {
        let boxes = [[0., 0., 10., 10.], [1., 0., 11., 10.], [5., 0., 15., 10.], [50., 50., 60., 60.]];
        let scores = [0.9, 0.8, 0.7, 0.6];
        // IoU(0,1) = 90/110 = 0.818 > 0.5 → suppressed; IoU(0,2) = 1/3 → kept.
        assert_eq!(nms(&boxes, &scores, 0.5), vec![0, 2, 3]);
        // At 1/3 exactly: kept (only strictly greater suppresses).
        assert_eq!(nms(&boxes, &scores, 1.0 / 3.0), vec![0, 2, 3]);
        assert_eq!(nms(&boxes, &scores, 0.3), vec![0, 3]);
    }

    #[test]
    fn nms_detections_is_per_category() {
        let d = |c, s| Detection { bbox: [0., 0., 10., 10.], score: s, category_id: c };
        let out = nms_detections(&[d(1, 0.5), d(2, 0.9), d(1, 0.7)], 0.5);
        assert_eq!(out, vec![d(2, 0.9), d(1, 0.7)]);
    }
}
