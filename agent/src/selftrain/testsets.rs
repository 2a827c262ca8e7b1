//! The held-out test sets (`ycb2d`, `dense-ycb2d`) and the fine-tune sets of the
//! baselines: generated once into the run folder from seeds disjoint from training.
use odip_env::dataset::{generate, DatasetKind};
use odip_env::Category;
use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::detect::{evaluate_on, BoxPredictor, ImageSet, SupportSet};
use crate::error::{AgentError, Result};
use crate::eval::{CocoDetection, CocoSummary};

/// `dir/annotations.json` + images of `n` images of `kind` from `seed`: loaded when the
/// folder already holds exactly that set, generated (on `threads` threads) otherwise.
pub fn dataset(dir: &Path, kind: DatasetKind, n: usize, seed: u64, threads: usize, progress: &(dyn Fn(usize) + Sync)) -> Result<ImageSet> {
    if dir.join("annotations.json").is_file() {
        // a set cut short (a kill while it was written) fails to load: make it again
        if let Ok(set) = ImageSet::load(dir) {
            let same = set.coco.info.as_ref().is_some_and(|i| i.seed == seed && i.kind == kind.name());
            if same && set.images.len() == n {
                return Ok(set);
            }
        }
        std::fs::remove_dir_all(dir).map_err(|e| AgentError::Io(format!("{}: {e}", dir.display())))?;
    }
    generate(kind, n, seed, 256, threads, dir, progress)?;
    ImageSet::load(dir)
}

/// A copy of `set` that knows only `categories`: other annotations and categories are
/// dropped (their objects become background), images are kept.
pub fn restrict(set: &ImageSet, categories: &[Category]) -> ImageSet {
    let ids: Vec<u32> = categories.iter().map(|c| c.coco_id()).collect();
    let mut coco = set.coco.clone();
    coco.categories.retain(|c| ids.contains(&c.id));
    coco.annotations.retain(|a| ids.contains(&a.category_id));
    ImageSet { coco, images: set.images.clone(), dir: set.dir.clone() }
}

/// The first `n` images of `set` with their annotations.
pub fn first(set: &ImageSet, n: usize) -> ImageSet {
    let mut coco = set.coco.clone();
    coco.images.truncate(n);
    let keep: std::collections::BTreeSet<u64> = coco.images.iter().map(|i| i.id).collect();
    coco.annotations.retain(|a| keep.contains(&a.image_id));
    ImageSet { coco, images: set.images[..n.min(set.images.len())].to_vec(), dir: set.dir.clone() }
}

/// A model's score on one test set, with the detections of the first images (for the
/// contact sheets).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TestScore {
    /// The COCO numbers; with several support draws, their field-wise mean.
    pub summary: CocoSummary,
    /// AP of each support draw, in draw order (one entry for a single draw, none for a
    /// detector without supports and in runs stored before draws were kept).
    #[serde(default)]
    pub draw_ap: Vec<f64>,
    pub images: usize,
    pub images_per_second: f64,
    /// Detections of the first images with the first draw's supports.
    pub sample_detections: Vec<CocoDetection>,
}

impl TestScore {
    /// The lowest and highest AP over the support draws, when there were several.
    pub fn draw_range(&self) -> Option<(f64, f64)> {
        (self.draw_ap.len() > 1)
            .then(|| (self.draw_ap.iter().copied().fold(f64::INFINITY, f64::min), self.draw_ap.iter().copied().fold(f64::NEG_INFINITY, f64::max)))
    }
}

/// Evaluates on `set` restricted to `categories`; keeps the detections (score ≥ 0.3)
/// of the first `sample_images` images.
pub fn score(model: &dyn BoxPredictor, set: &ImageSet, categories: &[Category], supports: Option<&SupportSet>, sample_images: usize) -> Result<TestScore> {
    let set = restrict(set, categories);
    let supports = supports.map(|s| SupportSet {
        by_category: s.by_category.iter().filter(|(c, _)| categories.iter().any(|k| k.coco_id() == **c)).map(|(c, v)| (*c, v.clone())).collect(),
    });
    let r = evaluate_on(model, &set, supports.as_ref())?;
    let first: std::collections::BTreeSet<u64> = set.coco.images.iter().take(sample_images).map(|i| i.id).collect();
    let sample_detections = r.detections.iter().filter(|d| first.contains(&d.image_id) && d.score >= 0.3).cloned().collect();
    let draw_ap = if supports.is_some() { vec![r.summary.ap] } else { vec![] };
    Ok(TestScore { summary: r.summary, draw_ap, images: set.images.len(), images_per_second: r.images_per_second, sample_detections })
}

/// [`score`] once per support draw in `draws` (once without supports when `draws` is
/// empty), the summary their mean ([`CocoSummary::mean`]), the sample detections the
/// first draw's.
pub fn score_draws(model: &dyn BoxPredictor, set: &ImageSet, categories: &[Category], draws: &[SupportSet], sample_images: usize) -> Result<TestScore> {
    let Some((d0, rest)) = draws.split_first() else { return score(model, set, categories, None, sample_images) };
    let mut s = score(model, set, categories, Some(d0), sample_images)?;
    if rest.is_empty() {
        return Ok(s);
    }
    let mut all = vec![s.summary.clone()];
    // images a second of the draws scored (a repeated draw is not scored again)
    let mut rates = vec![s.images_per_second];
    for (i, d) in rest.iter().enumerate() {
        // a draw equal to an earlier one (a validated choice from a pool within its
        // limits) scores what that one scored: the same inputs, the same numbers
        let summary = match draws[..=i].iter().position(|e| e == d) {
            Some(j) => all[j].clone(),
            None => {
                let t = score(model, set, categories, Some(d), 0)?;
                rates.push(t.images_per_second);
                t.summary
            }
        };
        s.draw_ap.push(summary.ap);
        all.push(summary);
    }
    s.summary = CocoSummary::mean(&all).ok_or_else(|| AgentError::Data("support draws scored different categories".into()))?;
    s.images_per_second = rates.iter().sum::<f64>() / rates.len() as f64;
    Ok(s)
}
