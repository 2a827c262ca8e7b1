//! COCO bounding-box evaluation, a line-by-line port of pycocotools' `COCOeval`
//! (`evaluateImg`, `accumulate`, `summarize`) for `iouType = "bbox"`.
//!
//! Faithful details that move numbers: detections are sorted by score with a stable sort
//! (numpy `mergesort`), at most `maxDets[-1] = 100` per image and category are kept,
//! ground truths flagged `iscrowd` (or `ignore`, which we treat the same way) are matched
//! with IoU = intersection / detection area, may absorb several detections, and detections
//! matched to them are ignored; unmatched detections outside an area range are ignored;
//! precision is made monotone and sampled at 101 recall points with `searchsorted(left)`;
//! cells without any non-ignored ground truth stay at -1 and are left out of the means.
//!
//! One deliberate divergence: pycocotools overwrites a GT's `ignore` flag with `iscrowd`,
//! so `ignore = 1, iscrowd = 0` counts as a normal GT there. Here it counts as crowd; feed
//! pycocotools `iscrowd = iscrowd | ignore` to compare.
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use super::format::{CocoAnnotation, CocoDataset, CocoDetection};

/// Evaluation parameters (pycocotools' `Params` for bbox).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CocoParams {
    pub iou_thrs: Vec<f64>,
    pub rec_thrs: Vec<f64>,
    /// Sorted ascending; the last one is the per-image cap.
    pub max_dets: Vec<usize>,
    /// `(label, lo, hi)` in square pixels, inclusive.
    pub area_rngs: Vec<(String, f64, f64)>,
}

/// numpy's `linspace(start, stop, num)`.
fn linspace(start: f64, stop: f64, num: usize) -> Vec<f64> {
    let step = (stop - start) / (num - 1) as f64;
    let mut v: Vec<f64> = (0..num).map(|i| i as f64 * step + start).collect();
    v[num - 1] = stop;
    v
}

impl Default for CocoParams {
    fn default() -> Self {
        CocoParams {
            iou_thrs: linspace(0.5, 0.95, 10),
            rec_thrs: linspace(0.0, 1.0, 101),
            max_dets: vec![1, 10, 100],
            area_rngs: vec![
                ("all".into(), 0.0, 1e10),
                ("small".into(), 0.0, 32.0 * 32.0),
                ("medium".into(), 32.0 * 32.0, 96.0 * 96.0),
                ("large".into(), 96.0 * 96.0, 1e10),
            ],
        }
    }
}

/// Per-category line of a [`CocoSummary`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CategoryAp {
    pub category_id: u32,
    pub name: String,
    /// AP over IoU .50:.95, area all, 100 detections; -1 when the category has no GT.
    pub ap: f64,
    pub ap50: f64,
    pub ap75: f64,
    /// Number of non-ignored ground-truth instances.
    pub num_gt: usize,
}

/// The twelve COCO numbers (as fractions, pycocotools' `stats` order) plus per category.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CocoSummary {
    pub ap: f64,
    pub ap50: f64,
    pub ap75: f64,
    pub ap_small: f64,
    pub ap_medium: f64,
    pub ap_large: f64,
    pub ar1: f64,
    pub ar10: f64,
    pub ar100: f64,
    pub ar_small: f64,
    pub ar_medium: f64,
    pub ar_large: f64,
    pub per_category: Vec<CategoryAp>,
}

impl CocoSummary {
    /// pycocotools' `stats` array.
    pub fn stats(&self) -> [f64; 12] {
        [
            self.ap,
            self.ap50,
            self.ap75,
            self.ap_small,
            self.ap_medium,
            self.ap_large,
            self.ar1,
            self.ar10,
            self.ar100,
            self.ar_small,
            self.ar_medium,
            self.ar_large,
        ]
    }
    /// The field-wise mean of `all` (scores of one model on one test set with different
    /// support draws). A value that is -1 (no ground truth) in every summary stays -1;
    /// otherwise the -1s are left out of the mean. `None` when `all` is empty or the
    /// summaries list different categories.
    pub fn mean(all: &[CocoSummary]) -> Option<CocoSummary> {
        let first = all.first()?;
        if all.iter().any(|s| {
            s.per_category.len() != first.per_category.len() || s.per_category.iter().zip(&first.per_category).any(|(a, b)| a.category_id != b.category_id)
        }) {
            return None;
        }
        let mean = |f: &dyn Fn(&CocoSummary) -> f64| {
            let v: Vec<f64> = all.iter().map(f).filter(|v| *v >= 0.0).collect();
            if v.is_empty() {
                -1.0
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        let per_category = (0..first.per_category.len())
            .map(|k| CategoryAp {
                category_id: first.per_category[k].category_id,
                name: first.per_category[k].name.clone(),
                ap: mean(&|s| s.per_category[k].ap),
                ap50: mean(&|s| s.per_category[k].ap50),
                ap75: mean(&|s| s.per_category[k].ap75),
                num_gt: first.per_category[k].num_gt,
            })
            .collect();
        Some(CocoSummary {
            ap: mean(&|s| s.ap),
            ap50: mean(&|s| s.ap50),
            ap75: mean(&|s| s.ap75),
            ap_small: mean(&|s| s.ap_small),
            ap_medium: mean(&|s| s.ap_medium),
            ap_large: mean(&|s| s.ap_large),
            ar1: mean(&|s| s.ar1),
            ar10: mean(&|s| s.ar10),
            ar100: mean(&|s| s.ar100),
            ar_small: mean(&|s| s.ar_small),
            ar_medium: mean(&|s| s.ar_medium),
            ar_large: mean(&|s| s.ar_large),
            per_category,
        })
    }
    /// A plain-text table (AP in percent) of the overall and per-category numbers; categories
    /// without ground truth are listed on one line below it.
    pub fn table(&self) -> String {
        let pct = |v: f64| if v < 0.0 { "   -".to_string() } else { format!("{:5.1}", 100.0 * v) };
        let mut s = format!("{:<12} {:>5} {:>5} {:>5} {:>6}\n", "category", "AP", "AP50", "AP75", "#gt");
        // Categories without ground truth have no AP (-1): one line names them all.
        for c in self.per_category.iter().filter(|c| c.num_gt > 0) {
            s += &format!("{:<12} {} {} {} {:>6}\n", c.name, pct(c.ap), pct(c.ap50), pct(c.ap75), c.num_gt);
        }
        let n: usize = self.per_category.iter().map(|c| c.num_gt).sum();
        s += &format!("{:<12} {} {} {} {:>6}\n", "all", pct(self.ap), pct(self.ap50), pct(self.ap75), n);
        let empty: Vec<&str> = self.per_category.iter().filter(|c| c.num_gt == 0).map(|c| c.name.as_str()).collect();
        if !empty.is_empty() {
            s += &format!("(no ground truth, no AP: {})\n", empty.join(", "));
        }
        s
    }
}

/// pycocotools' `bbIou` on `[x, y, w, h]` boxes.
pub fn coco_iou(d: &[f64; 4], g: &[f64; 4], crowd: bool) -> f64 {
    let w = (d[0] + d[2]).min(g[0] + g[2]) - d[0].max(g[0]);
    if w <= 0.0 {
        return 0.0;
    }
    let h = (d[1] + d[3]).min(g[1] + g[3]) - d[1].max(g[1]);
    if h <= 0.0 {
        return 0.0;
    }
    let i = w * h;
    let u = if crowd { d[2] * d[3] } else { d[2] * d[3] + g[2] * g[3] - i };
    i / u
}

/// Result of one (image, category, area range) evaluation.
struct ImgEval {
    /// Scores of the kept detections, best first.
    dt_scores: Vec<f64>,
    /// `[t][d]`: matched to some GT.
    dt_matched: Vec<Vec<bool>>,
    /// `[t][d]`: ignored.
    dt_ignore: Vec<Vec<bool>>,
    /// Per GT (sorted, non-ignored first): ignored.
    gt_ignore: Vec<bool>,
}

/// Stable descending sort by score (numpy `argsort(-s, kind="mergesort")`).
fn argsort_desc(scores: &[f64]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| scores[b].partial_cmp(&scores[a]).unwrap_or(std::cmp::Ordering::Equal));
    idx
}

fn evaluate_img(p: &CocoParams, gts: &[&CocoAnnotation], dts: &[&CocoDetection], rng: (f64, f64)) -> Option<ImgEval> {
    if gts.is_empty() && dts.is_empty() {
        return None;
    }
    let max_det = *p.max_dets.last().unwrap();
    let g_ign: Vec<bool> = gts.iter().map(|g| g.is_ignored() || g.eval_area() < rng.0 || g.eval_area() > rng.1).collect();
    // Stable argsort of the ignore flags: non-ignored first.
    let mut gind: Vec<usize> = (0..gts.len()).collect();
    gind.sort_by_key(|&i| g_ign[i]);
    let gt: Vec<&CocoAnnotation> = gind.iter().map(|&i| gts[i]).collect();
    let gt_ignore: Vec<bool> = gind.iter().map(|&i| g_ign[i]).collect();
    let crowd: Vec<bool> = gt.iter().map(|g| g.is_ignored()).collect();
    let scores: Vec<f64> = dts.iter().map(|d| d.score).collect();
    let dt: Vec<&CocoDetection> = argsort_desc(&scores).into_iter().take(max_det).map(|i| dts[i]).collect();
    let ious: Vec<Vec<f64>> = dt.iter().map(|d| gt.iter().zip(&crowd).map(|(g, &c)| coco_iou(&d.bbox, &g.bbox, c)).collect()).collect();
    let t_n = p.iou_thrs.len();
    let mut dt_matched = vec![vec![false; dt.len()]; t_n];
    let mut dt_ignore = vec![vec![false; dt.len()]; t_n];
    if !gt.is_empty() {
        for (ti, &t) in p.iou_thrs.iter().enumerate() {
            let mut gt_matched = vec![false; gt.len()];
            for di in 0..dt.len() {
                let mut iou = t.min(1.0 - 1e-10);
                let mut m: Option<usize> = None;
                for gi in 0..gt.len() {
                    if gt_matched[gi] && !crowd[gi] {
                        continue;
                    }
                    if let Some(mm) = m {
                        if !gt_ignore[mm] && gt_ignore[gi] {
                            break;
                        }
                    }
                    if ious[di][gi] < iou {
                        continue;
                    }
                    iou = ious[di][gi];
                    m = Some(gi);
                }
                if let Some(mm) = m {
                    dt_ignore[ti][di] = gt_ignore[mm];
                    dt_matched[ti][di] = true;
                    gt_matched[mm] = true;
                }
            }
        }
    }
    for (di, d) in dt.iter().enumerate() {
        let a = d.bbox[2] * d.bbox[3];
        if a < rng.0 || a > rng.1 {
            for ti in 0..t_n {
                if !dt_matched[ti][di] {
                    dt_ignore[ti][di] = true;
                }
            }
        }
    }
    Some(ImgEval { dt_scores: dt.iter().map(|d| d.score).collect(), dt_matched, dt_ignore, gt_ignore })
}

/// The accumulated arrays of one evaluation, for callers that want more than the summary.
pub struct CocoEval {
    pub params: CocoParams,
    pub cat_ids: Vec<u32>,
    /// `precision[t][r][k][a][m]`, -1 where undefined.
    pub precision: Vec<Vec<Vec<Vec<Vec<f64>>>>>,
    /// `recall[t][k][a][m]`, -1 where undefined.
    pub recall: Vec<Vec<Vec<Vec<f64>>>>,
    num_gt: Vec<usize>,
    names: Vec<String>,
}

impl CocoEval {
    /// Evaluates `dets` against `gt` with the default parameters.
    ///
    /// Detections of images or categories absent from `gt` are dropped (pycocotools
    /// refuses unknown images; unknown categories it ignores).
    pub fn run(gt: &CocoDataset, dets: &[CocoDetection]) -> CocoEval {
        Self::run_with(gt, dets, CocoParams::default())
    }

    pub fn run_with(gt: &CocoDataset, dets: &[CocoDetection], params: CocoParams) -> CocoEval {
        let p = params;
        let mut img_ids: Vec<u64> = gt.images.iter().map(|i| i.id).collect();
        img_ids.sort();
        img_ids.dedup();
        let mut cat_ids: Vec<u32> = gt.categories.iter().map(|c| c.id).collect();
        cat_ids.sort();
        cat_ids.dedup();
        let mut g_by: BTreeMap<(u64, u32), Vec<&CocoAnnotation>> = BTreeMap::new();
        for a in &gt.annotations {
            g_by.entry((a.image_id, a.category_id)).or_default().push(a);
        }
        let mut d_by: BTreeMap<(u64, u32), Vec<&CocoDetection>> = BTreeMap::new();
        for d in dets {
            d_by.entry((d.image_id, d.category_id)).or_default().push(d);
        }
        let (t_n, r_n, k_n, a_n, m_n) = (p.iou_thrs.len(), p.rec_thrs.len(), cat_ids.len(), p.area_rngs.len(), p.max_dets.len());
        let mut precision = vec![vec![vec![vec![vec![-1.0; m_n]; a_n]; k_n]; r_n]; t_n];
        let mut recall = vec![vec![vec![vec![-1.0; m_n]; a_n]; k_n]; t_n];
        let empty_g: Vec<&CocoAnnotation> = Vec::new();
        let empty_d: Vec<&CocoDetection> = Vec::new();
        let mut num_gt = vec![0; k_n];
        for (k, &cat) in cat_ids.iter().enumerate() {
            num_gt[k] = gt.annotations.iter().filter(|a| a.category_id == cat && !a.is_ignored()).count();
            for (a, (_, lo, hi)) in p.area_rngs.iter().enumerate() {
                let evals: Vec<ImgEval> = img_ids
                    .iter()
                    .filter_map(|&img| {
                        let g = g_by.get(&(img, cat)).unwrap_or(&empty_g);
                        let d = d_by.get(&(img, cat)).unwrap_or(&empty_d);
                        evaluate_img(&p, g, d, (*lo, *hi))
                    })
                    .collect();
                if evals.is_empty() {
                    continue;
                }
                let npig = evals.iter().flat_map(|e| &e.gt_ignore).filter(|&&i| !i).count();
                if npig == 0 {
                    continue;
                }
                for (m, &max_det) in p.max_dets.iter().enumerate() {
                    let mut scores = Vec::new();
                    let mut owner = Vec::new(); // (eval index, detection index)
                    for (ei, e) in evals.iter().enumerate() {
                        for di in 0..e.dt_scores.len().min(max_det) {
                            scores.push(e.dt_scores[di]);
                            owner.push((ei, di));
                        }
                    }
                    let order = argsort_desc(&scores);
                    for t in 0..t_n {
                        let (mut tp, mut fp) = (0.0f64, 0.0f64);
                        let mut rc = Vec::with_capacity(order.len());
                        let mut pr = Vec::with_capacity(order.len());
                        for &o in &order {
                            let (ei, di) = owner[o];
                            let (mt, ig) = (evals[ei].dt_matched[t][di], evals[ei].dt_ignore[t][di]);
                            if !ig {
                                if mt {
                                    tp += 1.0;
                                } else {
                                    fp += 1.0;
                                }
                            }
                            rc.push(tp / npig as f64);
                            pr.push(tp / (fp + tp + f64::EPSILON));
                        }
                        recall[t][k][a][m] = rc.last().copied().unwrap_or(0.0);
                        for i in (1..pr.len()).rev() {
                            if pr[i] > pr[i - 1] {
                                pr[i - 1] = pr[i];
                            }
                        }
                        for (ri, &r) in p.rec_thrs.iter().enumerate() {
                            let pi = rc.partition_point(|&x| x < r);
                            precision[t][ri][k][a][m] = if pi < pr.len() { pr[pi] } else { 0.0 };
                        }
                    }
                }
            }
        }
        let names = cat_ids.iter().map(|&c| gt.category_name(c)).collect();
        CocoEval { params: p, cat_ids, precision, recall, num_gt, names }
    }

    /// Mean of the defined precision cells (`ap`) or recall cells for the given selection;
    /// `k = None` means all categories. -1 when nothing is defined.
    pub fn mean(&self, ap: bool, iou: Option<usize>, area: usize, max_det: usize, k: Option<usize>) -> f64 {
        let m = self.params.max_dets.iter().position(|&d| d == max_det).expect("max_det among params");
        let ts: Vec<usize> = iou.map(|t| vec![t]).unwrap_or_else(|| (0..self.params.iou_thrs.len()).collect());
        let ks: Vec<usize> = k.map(|k| vec![k]).unwrap_or_else(|| (0..self.cat_ids.len()).collect());
        let (mut sum, mut n) = (0.0, 0usize);
        for &t in &ts {
            for &kk in &ks {
                if ap {
                    for r in 0..self.params.rec_thrs.len() {
                        let v = self.precision[t][r][kk][area][m];
                        if v > -1.0 {
                            sum += v;
                            n += 1;
                        }
                    }
                } else {
                    let v = self.recall[t][kk][area][m];
                    if v > -1.0 {
                        sum += v;
                        n += 1;
                    }
                }
            }
        }
        if n == 0 {
            -1.0
        } else {
            sum / n as f64
        }
    }

    /// pycocotools' `summarize()` plus the per-category AP table.
    pub fn summary(&self) -> CocoSummary {
        let md = *self.params.max_dets.last().unwrap();
        let t50 = self.params.iou_thrs.iter().position(|&t| (t - 0.5).abs() < 1e-9);
        let t75 = self.params.iou_thrs.iter().position(|&t| (t - 0.75).abs() < 1e-9);
        let per_category = (0..self.cat_ids.len())
            .map(|k| CategoryAp {
                category_id: self.cat_ids[k],
                name: self.names[k].clone(),
                ap: self.mean(true, None, 0, md, Some(k)),
                ap50: t50.map_or(-1.0, |t| self.mean(true, Some(t), 0, md, Some(k))),
                ap75: t75.map_or(-1.0, |t| self.mean(true, Some(t), 0, md, Some(k))),
                num_gt: self.num_gt[k],
            })
            .collect();
        let m0 = self.params.max_dets[0];
        let m1 = self.params.max_dets.get(1).copied().unwrap_or(md);
        CocoSummary {
            ap: self.mean(true, None, 0, md, None),
            ap50: t50.map_or(-1.0, |t| self.mean(true, Some(t), 0, md, None)),
            ap75: t75.map_or(-1.0, |t| self.mean(true, Some(t), 0, md, None)),
            ap_small: self.mean(true, None, 1, md, None),
            ap_medium: self.mean(true, None, 2, md, None),
            ap_large: self.mean(true, None, 3, md, None),
            ar1: self.mean(false, None, 0, m0, None),
            ar10: self.mean(false, None, 0, m1, None),
            ar100: self.mean(false, None, 0, md, None),
            ar_small: self.mean(false, None, 1, md, None),
            ar_medium: self.mean(false, None, 2, md, None),
            ar_large: self.mean(false, None, 3, md, None),
            per_category,
        }
    }
}

/// Evaluates and summarises in one call.
pub fn evaluate_detections(gt: &CocoDataset, dets: &[CocoDetection]) -> CocoSummary {
    CocoEval::run(gt, dets).summary()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::format::{CocoCategory, CocoImage};

    fn gt_ann(id: u64, bbox: [f64; 4], iscrowd: u8) -> CocoAnnotation {
        CocoAnnotation { id, image_id: 1, category_id: 1, bbox, area: None, iscrowd, ignore: 0, visibility: None, amodal_bbox: None, position_only: false }
    }
    fn det(bbox: [f64; 4], score: f64) -> CocoDetection {
        CocoDetection { image_id: 1, category_id: 1, bbox, score }
    }
    fn dataset(anns: Vec<CocoAnnotation>) -> CocoDataset {
        CocoDataset {
            images: vec![CocoImage { id: 1, file_name: "a.png".into(), width: 256, height: 256 }],
            annotations: anns,
            categories: vec![CocoCategory { id: 1, name: "cube".into(), supercategory: "novel".into() }],
            info: None,
        }
    }

    /// One exact hit (0.9), one false positive (0.8), one GT missed: recall reaches 0.5
    /// with precision 1, so 51 of the 101 recall points score 1 → AP = 51/101 at every
    /// IoU threshold (hand-computed, and what pycocotools prints).
    #[test]
    fn half_recall_gives_51_of_101() {
        let gt = dataset(vec![gt_ann(1, [10., 10., 40., 40.], 0), gt_ann(2, [100., 100., 40., 40.], 0)]);
        let s = evaluate_detections(&gt, &[det([10., 10., 40., 40.], 0.9), det([200., 200., 20., 20.], 0.8)]);
        assert!((s.ap - 51.0 / 101.0).abs() < 1e-12, "{}", s.ap);
        assert!((s.ap50 - 51.0 / 101.0).abs() < 1e-12);
        assert_eq!(s.ar100, 0.5);
        assert_eq!(s.ap_small, -1.0); // no small GT
        assert!((s.ap_medium - 51.0 / 101.0).abs() < 1e-12);
    }

    /// Detections inside a crowd GT are ignored, not false positives: AP stays 1.
    #[test]
    fn crowd_absorbs_detections() {
        let gt = dataset(vec![gt_ann(1, [10., 10., 40., 40.], 0), gt_ann(2, [100., 100., 80., 80.], 1)]);
        let s = evaluate_detections(&gt, &[det([10., 10., 40., 40.], 0.5), det([110., 110., 20., 20.], 0.9), det([120., 120., 30., 30.], 0.8)]);
        // Precision is tp / (tp + fp + eps), as in pycocotools: 1 - 1e-16, not 1.
        assert!((s.ap - 1.0).abs() < 1e-12, "{}", s.ap);
        assert_eq!(coco_iou(&[110., 110., 20., 20.], &[100., 100., 80., 80.], true), 1.0);
    }

    /// The mean of two draws' summaries: field by field, -1 (no ground truth) kept out.
    #[test]
    fn mean_of_draws_is_field_wise_and_skips_missing_values() {
        let gt = dataset(vec![gt_ann(1, [10., 10., 40., 40.], 0), gt_ann(2, [100., 100., 40., 40.], 0)]);
        let a = evaluate_detections(&gt, &[det([10., 10., 40., 40.], 0.9), det([100., 100., 40., 40.], 0.8)]);
        let b = evaluate_detections(&gt, &[det([10., 10., 40., 40.], 0.9), det([200., 200., 20., 20.], 0.8)]);
        let m = CocoSummary::mean(&[a.clone(), b.clone()]).unwrap();
        assert!((m.ap - (a.ap + b.ap) / 2.0).abs() < 1e-12 && a.ap > b.ap);
        assert!((m.per_category[0].ap - (a.per_category[0].ap + b.per_category[0].ap) / 2.0).abs() < 1e-12);
        assert_eq!(m.ap_small, -1.0);
        assert_eq!(CocoSummary::mean(std::slice::from_ref(&a)), Some(a.clone()));
        assert_eq!(CocoSummary::mean(&[]), None);
        let mut other = b;
        other.per_category[0].category_id = 7;
        assert_eq!(CocoSummary::mean(&[a, other]), None);
    }
}
