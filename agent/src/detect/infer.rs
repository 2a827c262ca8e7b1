//! Inference over datasets: support sets, COCO evaluation of either detector, drawing.
use odip_env::image::{PixelBox, RgbImage};
use rand::seq::IndexedRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

use super::boxes::{xyxy_to_xywh, Detection};
use super::data::read_png;
use super::data::{crop_support, images_to_tensor, ImageSet};
use super::model::{AnyModel, ConventionalModel, FewShotModel};
use crate::error::{AgentError, Result};
use crate::eval::{evaluate_detections, CocoDetection, CocoSummary};

/// `k` support crops per category, as the robot's close-ups or as GT crops.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SupportSet {
    pub by_category: BTreeMap<u32, Vec<RgbImage>>,
}

impl SupportSet {
    /// `k` crops of non-ignored GT boxes (short side ≥ `min_px`) per category of `set`,
    /// drawn with `seed`; categories without such boxes are left out.
    pub fn sample(set: &ImageSet, k: usize, size: usize, min_px: f64, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut all: BTreeMap<u32, Vec<(usize, [f64; 4])>> = BTreeMap::new();
        for i in 0..set.images.len() {
            for a in set.annotations(i) {
                if !a.is_ignored() && a.bbox[2].min(a.bbox[3]) >= min_px {
                    all.entry(a.category_id).or_default().push((i, a.bbox));
                }
            }
        }
        let by_category = all
            .into_iter()
            .map(|(c, v)| (c, v.choose_multiple(&mut rng, k.min(v.len())).map(|(i, b)| crop_support(&set.images[*i], *b, size)).collect()))
            .collect();
        SupportSet { by_category }
    }

    /// The support set a command-line or Python argument names: `None` → 3 GT crops a
    /// category of `test`; `"k"` (a number) → `k` crops of `test`; a dataset folder (with
    /// `annotations.json`) → 3 crops a category of that dataset; any other folder →
    /// [`Self::from_dir`]. Draws use `seed`; crops are `size`² pixels. Errors when no
    /// category has a usable crop.
    pub fn from_spec(spec: Option<&str>, test: &ImageSet, size: usize, seed: u64) -> Result<Self> {
        const MIN_PX: f64 = 6.0;
        let set = match spec {
            None => Self::sample(test, 3, size, MIN_PX, seed),
            Some(s) if s.parse::<usize>().is_ok() => Self::sample(test, s.parse().unwrap_or(3), size, MIN_PX, seed),
            Some(dir) if Path::new(dir).join("annotations.json").is_file() => Self::sample(&ImageSet::load(dir)?, 3, size, MIN_PX, seed),
            Some(dir) => Self::from_dir(dir, size)?,
        };
        if set.by_category.values().all(|v| v.is_empty()) {
            return Err(AgentError::Data("the support set is empty: no category has a usable crop".into()));
        }
        Ok(set)
    }

    /// Support crops from a folder with one sub-folder per category, named by its id
    /// (`DIR/3/*.png`, or `DIR/3_bleach/*.png`: the digits before the first `_`), each
    /// PNG resized to `size`² (the robot's close-ups, or crops saved by hand). Files are
    /// read in name order; other entries are skipped.
    pub fn from_dir(dir: impl AsRef<Path>, size: usize) -> Result<Self> {
        let dir = dir.as_ref();
        let io = |e: std::io::Error| AgentError::Io(format!("{}: {e}", dir.display()));
        let mut by_category = BTreeMap::new();
        for entry in std::fs::read_dir(dir).map_err(io)? {
            let entry = entry.map_err(io)?;
            let name = entry.file_name().to_string_lossy().into_owned();
            let Ok(id) = name.split('_').next().unwrap_or("").parse::<u32>() else { continue };
            if !entry.path().is_dir() {
                continue;
            }
            let mut files: Vec<_> = std::fs::read_dir(entry.path())
                .map_err(io)?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
                .collect();
            files.sort();
            let crops = files.iter().map(|p| read_png(p).map(|im| im.resized(size as u32, size as u32))).collect::<Result<Vec<_>>>()?;
            if !crops.is_empty() {
                by_category.insert(id, crops);
            }
        }
        if by_category.is_empty() {
            return Err(AgentError::Data(format!("{}: no category sub-folder (named by id) with PNG support crops", dir.display())));
        }
        Ok(SupportSet { by_category })
    }
}

/// Anything that turns an image into detections; implemented by both models.
pub trait BoxPredictor {
    /// Boxes in `image`'s pixels. Few-shot models run once per category of `supports`.
    fn predict(&self, image: &RgbImage, supports: Option<&SupportSet>) -> Result<Vec<Detection>>;
}

impl BoxPredictor for FewShotModel {
    fn predict(&self, image: &RgbImage, supports: Option<&SupportSet>) -> Result<Vec<Detection>> {
        let s = supports.ok_or_else(|| AgentError::Detector("a few-shot detector needs a support set".into()))?;
        let cfg = self.net.config();
        let qf = self.net.query_features(&images_to_tensor(&[image], cfg.query_size)?)?;
        let mut out = Vec::new();
        for (&c, crops) in &s.by_category {
            if crops.is_empty() {
                continue;
            }
            let sf = self.net.support_features(&images_to_tensor(&crops.iter().collect::<Vec<_>>(), cfg.support_size)?)?;
            out.extend(self.net.detect_features(&qf, &sf, crops.len(), c, image.width, image.height)?);
        }
        if cfg.resolve_categories {
            resolve_categories(&mut out);
        }
        Ok(out)
    }
}

/// [`DetectorConfig::resolve_categories`](super::DetectorConfig::resolve_categories):
/// in order of score, a box whose place a higher-scoring box of another category has
/// already taken (IoU ≥ `RESOLVE_IOU`) keeps `RESOLVE_FACTOR` of its score. The boxes
/// keep their order; only scores change.
pub fn resolve_categories(dets: &mut [Detection]) {
    use super::config::{RESOLVE_FACTOR, RESOLVE_IOU};
    let mut order: Vec<usize> = (0..dets.len()).collect();
    order.sort_by(|&a, &b| dets[b].score.total_cmp(&dets[a].score).then(a.cmp(&b)));
    let mut winners: Vec<usize> = Vec::new();
    for &i in &order {
        let lost = winners.iter().any(|&w| dets[w].category_id != dets[i].category_id && super::boxes::iou(&dets[w].bbox, &dets[i].bbox) >= RESOLVE_IOU);
        if lost {
            dets[i].score *= RESOLVE_FACTOR;
        } else {
            winners.push(i);
        }
    }
}

#[cfg(test)]
mod resolve_tests {
    use super::*;

    #[test]
    fn resolving_categories_lowers_the_loser_of_a_place_only() {
        let d = |x: f32, score: f32, c: u32| Detection { bbox: [x, 0.0, x + 10.0, 10.0], score, category_id: c };
        let mut v = vec![d(0.0, 0.5, 1), d(1.0, 0.9, 2), d(0.0, 0.4, 1), d(40.0, 0.3, 1), d(41.0, 0.2, 3)];
        resolve_categories(&mut v);
        let s: Vec<f32> = v.iter().map(|x| x.score).collect();
        // category 2 wins the place at x ~ 0; both category-1 boxes there lose; the box at
        // x = 40 wins its own place, and category 3's overlapping box loses to it
        assert_eq!(s, vec![0.5 * 0.3, 0.9, 0.4 * 0.3, 0.3, 0.2 * 0.3]);
    }
}

impl BoxPredictor for ConventionalModel {
    fn predict(&self, image: &RgbImage, _supports: Option<&SupportSet>) -> Result<Vec<Detection>> {
        self.net.detect(image)
    }
}

impl BoxPredictor for AnyModel {
    fn predict(&self, image: &RgbImage, supports: Option<&SupportSet>) -> Result<Vec<Detection>> {
        match self {
            AnyModel::FewShot(m) => m.predict(image, supports),
            AnyModel::Conventional(m) => m.predict(image, supports),
        }
    }
}

/// COCO numbers plus every detection in COCO results format.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub summary: CocoSummary,
    pub detections: Vec<CocoDetection>,
    /// Images per second of inference (all categories of an image count as one).
    pub images_per_second: f64,
}

/// Runs `model` on every image of `set` and scores it with COCO AP.
pub fn evaluate_on(model: &dyn BoxPredictor, set: &ImageSet, supports: Option<&SupportSet>) -> Result<EvalReport> {
    let t0 = std::time::Instant::now();
    let mut detections = Vec::new();
    for (im, px) in set.coco.images.iter().zip(&set.images) {
        for d in model.predict(px, supports)? {
            let b = xyxy_to_xywh(d.bbox);
            detections.push(CocoDetection { image_id: im.id, category_id: d.category_id, bbox: b.map(|v| v as f64), score: d.score as f64 });
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    Ok(EvalReport { summary: evaluate_detections(&set.coco, &detections), detections, images_per_second: set.images.len() as f64 / secs.max(1e-9) })
}

/// [`evaluate_on`] for a dataset directory.
pub fn evaluate(model: &dyn BoxPredictor, data_dir: impl AsRef<Path>, supports: Option<&SupportSet>) -> Result<EvalReport> {
    evaluate_on(model, &ImageSet::load(data_dir)?, supports)
}

/// A fixed colour per category id, distinct for all twenty (cell and pretraining-only).
fn colour(c: u32) -> [u8; 3] {
    const P: [[u8; 3]; 20] = [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [210, 245, 60],
        [250, 190, 212],
        [0, 128, 128],
        [170, 110, 40],
        [230, 190, 255],
        [255, 250, 200],
        [128, 0, 0],
        [170, 255, 195],
        [128, 128, 0],
        [255, 215, 180],
        [0, 0, 128],
        [128, 128, 128],
    ];
    P[(c as usize + P.len() - 1) % P.len()]
}

/// A copy of `image` with the detections scoring at least `min_score` outlined in their
/// category's colour (2 px; 1 px below score 0.5).
pub fn draw_detections(image: &RgbImage, dets: &[Detection], min_score: f32) -> RgbImage {
    let mut out = image.clone();
    for d in dets.iter().filter(|d| d.score >= min_score) {
        let b = PixelBox { x0: d.bbox[0], y0: d.bbox[1], x1: d.bbox[2], y1: d.bbox[3] };
        out.draw_box(&b, colour(d.category_id), if d.score >= 0.5 { 2 } else { 1 });
    }
    out
}

/// Draws each image's detections from `report` into `out_dir/<file name>.png`.
pub fn draw_report(set: &ImageSet, report: &EvalReport, min_score: f32, out_dir: impl AsRef<Path>) -> Result<()> {
    let out_dir = out_dir.as_ref();
    std::fs::create_dir_all(out_dir).map_err(|e| AgentError::Io(format!("{}: {e}", out_dir.display())))?;
    for (im, px) in set.coco.images.iter().zip(&set.images) {
        let dets: Vec<Detection> = report
            .detections
            .iter()
            .filter(|d| d.image_id == im.id)
            .map(|d| Detection { bbox: super::boxes::xywh_to_xyxy(d.bbox.map(|v| v as f32)), score: d.score as f32, category_id: d.category_id })
            .collect();
        let name = Path::new(&im.file_name).file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or(format!("{}.png", im.id));
        draw_detections(px, &dets, min_score).save_png(out_dir.join(name))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_category_id_has_its_own_colour() {
        let ids = odip_env::objects::Category::EVERY.map(|c| c.coco_id());
        let colours: std::collections::HashSet<[u8; 3]> = ids.iter().map(|&i| super::colour(i)).collect();
        assert_eq!(colours.len(), ids.len());
    }
}
