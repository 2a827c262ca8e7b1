//! Seeded training loops: episodic for the few-shot detector, plain for the baseline.
use candle_core::{Tensor, Var};
use odip_env::image::RgbImage;
use rand::seq::IndexedRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use super::config::DetectorConfig;
use super::data::{color_jitter, crop_support, crop_support_margin, flip_horizontal, greyscale, hue_rotate, images_to_tensor, ImageSet};
use super::head::{build_targets, center_loss, compete_loss, LossParts, TargetBox};
use super::infer::SupportSet;
use super::model::{ConventionalModel, FewShotModel};
use super::optim::{AdamW, AdamWParams, AdamWState};
use crate::error::{AgentError, Result};

/// Training settings shared by both detectors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub model: DetectorConfig,
    /// Optimiser steps. `2000` by default.
    pub steps: usize,
    /// Peak AdamW learning rate (linear warm-up over `warmup` steps, then cosine). `1e-3`.
    pub lr: f64,
    pub warmup: usize,
    /// Weight decay on conv/linear weights only (not on norms or biases). `1e-4`.
    pub weight_decay: f64,
    /// Support shots per episode. `3` (paper).
    pub shots: usize,
    /// Images per step of the conventional detector. `2`.
    pub batch_size: usize,
    pub seed: u64,
    /// Random horizontal flips of queries and supports. `true`.
    pub flip: bool,
    /// Colour-jitter strength (brightness, contrast, saturation factors in `1 ± jitter`). `0.2`.
    pub jitter: f32,
    /// Add the 2-way negative episode (a support of another category, usually with no
    /// boxes) to every step. `true`.
    pub negative_episodes: bool,
    /// Positive episodes a step: up to this many of the query's categories (each with
    /// supports of its own) share one query forward pass, so a query with several
    /// categories teaches them all at once. `1` is DAnA's one category a step.
    #[serde(default = "one")]
    pub positive_episodes: usize,
    /// Probability that a step's query is two images side by side: the left half of the
    /// drawn image and the right half of another of the same size with other categories
    /// (their boxes clipped at the seam; a box that keeps less than 60 % of its width is
    /// ignored there). Images of one category each (ODIP's UDO and MOA images) then
    /// teach the detector to tell categories apart inside one query. `0` by default.
    #[serde(default)]
    pub mix_halves: f32,
    /// Support crops come only from non-ignored GT boxes at least this many pixels on
    /// their short side. `6`.
    pub min_support_px: f64,
    /// Cosine decay after the warm-up (to 5 % of `lr` at `steps`); `false` keeps `lr`
    /// constant (the paper's `L` MOA steps at `η`). `true`.
    #[serde(default = "yes")]
    pub cosine: bool,
    /// Negative episodes a step when `negative_episodes` is on: each a support set of
    /// another category on the same query pass (many-way episodes). `1`.
    #[serde(default = "one")]
    pub negatives: usize,
    /// Probability that a negative is drawn from the shape family (COCO supercategory)
    /// of one of the step's positives, where one exists: a hard negative. `0`.
    #[serde(default)]
    pub hard_negatives: f32,
    /// Weight of the competition loss: at each object centre, the episodes' logits
    /// compete in a softmax and the category of the object must win. `0` (off).
    #[serde(default)]
    pub compete: f32,
    /// Largest hue rotation, in turns, drawn for the query and for every support crop
    /// apart. `0` (off).
    #[serde(default)]
    pub hue: f32,
    /// Probability of turning the query, and apart each support crop, grey. `0`.
    #[serde(default)]
    pub grey: f32,
    /// Support crop scale jitter: the crop's side is `1.2·max(w, h)` times a factor
    /// drawn from `1 ± support_scale` (crops from annotated boxes only). `0` (off).
    #[serde(default)]
    pub support_scale: f32,
}

fn yes() -> bool {
    true
}

fn one() -> usize {
    1
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            model: DetectorConfig::default(),
            steps: 2000,
            lr: 1e-3,
            warmup: 50,
            weight_decay: 1e-4,
            shots: 3,
            batch_size: 2,
            seed: 0,
            flip: true,
            jitter: 0.2,
            negative_episodes: true,
            positive_episodes: 1,
            mix_halves: 0.0,
            min_support_px: 6.0,
            cosine: true,
            negatives: 1,
            hard_negatives: 0.0,
            compete: 0.0,
            hue: 0.0,
            grey: 0.0,
            support_scale: 0.0,
        }
    }
}

impl TrainConfig {
    /// A few steps of the tiny model, for smoke tests.
    pub fn smoke() -> Self {
        TrainConfig { model: DetectorConfig::tiny(), steps: 5, warmup: 1, ..Default::default() }
    }
}

/// What a training run measured.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// Total loss of every step.
    pub losses: Vec<f32>,
    /// Loss terms of the last step.
    pub last: LossPartsSer,
    pub seconds: f64,
    /// Query images per second (each few-shot step sees one query in two episodes).
    pub images_per_second: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LossPartsSer {
    pub heat: f32,
    pub offset: f32,
    pub size: f32,
    /// The competition term (unweighted), when `TrainConfig::compete` is on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compete: Option<f32>,
}

impl From<LossParts> for LossPartsSer {
    fn from(p: LossParts) -> Self {
        LossPartsSer { heat: p.heat, offset: p.offset, size: p.size, compete: None }
    }
}

/// The variables of `map` in name order (a `VarMap` iterates in hash order, which
/// differs between processes; a saved optimiser state is matched by position).
fn named_vars(map: &candle_nn::VarMap) -> Result<Vec<Var>> {
    let data = map.data().lock().map_err(|_| AgentError::Detector("poisoned variable map".into()))?;
    let mut v: Vec<(&String, &Var)> = data.iter().collect();
    v.sort_by(|a, b| a.0.cmp(b.0));
    Ok(v.into_iter().map(|(_, var)| var.clone()).collect())
}

/// Two AdamW optimisers: one with decay for weights (rank ≥ 2), one without.
struct Opt {
    decay: AdamW,
    plain: AdamW,
    cfg: TrainConfig,
}

impl Opt {
    fn new(vars: Vec<Var>, cfg: &TrainConfig) -> Result<Self> {
        let (d, p): (Vec<Var>, Vec<Var>) = vars.into_iter().partition(|v| v.rank() >= 2);
        let pa = |wd| AdamWParams { lr: cfg.lr, weight_decay: wd, ..Default::default() };
        Ok(Opt { decay: AdamW::new(d, pa(cfg.weight_decay))?, plain: AdamW::new(p, pa(0.0))?, cfg: cfg.clone() })
    }
    fn step(&mut self, step: usize, loss: &Tensor) -> Result<()> {
        let c = &self.cfg;
        let lr = if step < c.warmup {
            c.lr * (step + 1) as f64 / c.warmup as f64
        } else if !c.cosine {
            c.lr
        } else {
            let t = (step - c.warmup) as f64 / (c.steps - c.warmup).max(1) as f64;
            c.lr * (0.05 + 0.95 * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
        };
        self.decay.set_learning_rate(lr);
        self.plain.set_learning_rate(lr);
        let grads = loss.backward()?;
        self.decay.step(&grads)?;
        self.plain.step(&grads)?;
        Ok(())
    }
}

/// Where an episodic training stands after a step: enough to go on from there with
/// the same bits as a run that never stopped ([`fine_tune_fsod_resumable`]).
#[derive(Clone, Debug)]
pub struct TrainState {
    /// Steps done.
    pub step: usize,
    /// The sampling RNG's position (`ChaCha8Rng::get_word_pos`).
    pub rng_word_pos: u128,
    pub losses: Vec<f32>,
    pub decay: AdamWState,
    pub plain: AdamWState,
    /// The configuration of the run, which a resume must repeat exactly.
    pub config: TrainConfig,
}

#[derive(Serialize, Deserialize)]
struct TrainStateMeta {
    step: usize,
    rng_word_pos: String,
    losses: Vec<f32>,
    decay_step: usize,
    plain_step: usize,
    moments: [usize; 2],
    config: TrainConfig,
}

impl TrainState {
    /// Writes `PATH.state.safetensors` (the model's weights, the optimiser's moments and
    /// the step) and then `PATH.state.json`, each through a temporary file renamed into
    /// place, so a kill leaves the previous checkpoint or a pair that [`TrainState::load`]
    /// refuses by name, never a silent mix.
    pub fn save(&self, path: &Path, model: &FewShotModel) -> Result<()> {
        let (js, st) = (path.with_extension("state.json"), path.with_extension("state.safetensors"));
        let mut tensors: std::collections::HashMap<String, Tensor> = std::collections::HashMap::new();
        for (group, s) in [("decay", &self.decay), ("plain", &self.plain)] {
            for (k, (m, v)) in s.first.iter().zip(&s.second).enumerate() {
                tensors.insert(format!("adamw.{group}.{k}.m"), m.clone());
                tensors.insert(format!("adamw.{group}.{k}.v"), v.clone());
            }
        }
        for (name, var) in model.varmap.data().lock().map_err(|_| AgentError::Detector("poisoned variable map".into()))?.iter() {
            tensors.insert(format!("model.{name}"), var.as_tensor().copy()?);
        }
        tensors.insert("meta.step".into(), Tensor::new(&[self.step as u32], &candle_core::Device::Cpu)?);
        let io = |p: &Path, e: String| AgentError::Io(format!("{}: {e}", p.display()));
        let tmp = st.with_extension("safetensors.tmp");
        candle_core::safetensors::save(&tensors, &tmp).map_err(|e| io(&tmp, e.to_string()))?;
        std::fs::rename(&tmp, &st).map_err(|e| io(&st, e.to_string()))?;
        let meta = TrainStateMeta {
            step: self.step,
            rng_word_pos: self.rng_word_pos.to_string(),
            losses: self.losses.clone(),
            decay_step: self.decay.step_t,
            plain_step: self.plain.step_t,
            moments: [self.decay.first.len(), self.plain.first.len()],
            config: self.config.clone(),
        };
        let tmp = js.with_extension("json.tmp");
        crate::eval::format::write_json(&tmp, &meta)?;
        std::fs::rename(&tmp, &js).map_err(|e| io(&js, e.to_string()))
    }

    /// Reads what [`TrainState::save`] wrote and puts the saved weights into `model`
    /// (built with the run's architecture).
    pub fn load(path: &Path, model: &FewShotModel) -> Result<TrainState> {
        let (js, st) = (path.with_extension("state.json"), path.with_extension("state.safetensors"));
        let text = std::fs::read_to_string(&js).map_err(|e| AgentError::Io(format!("{}: {e}", js.display())))?;
        let meta: TrainStateMeta = serde_json::from_str(&text).map_err(|e| AgentError::Data(format!("{}: {e}", js.display())))?;
        let file = candle_core::safetensors::load(&st, &candle_core::Device::Cpu).map_err(|e| AgentError::Io(format!("{}: {e}", st.display())))?;
        let get = |name: &str| file.get(name).cloned().ok_or_else(|| AgentError::Data(format!("{} lacks {name}", st.display())));
        let step = get("meta.step")?.to_vec1::<u32>()?.first().copied().unwrap_or(u32::MAX) as usize;
        if step != meta.step {
            return Err(AgentError::Data(format!(
                "{} is at step {step} but {} at step {}: a checkpoint was cut short; the pair cannot be resumed",
                st.display(),
                js.display(),
                meta.step
            )));
        }
        let group = |name: &str, n: usize, step_t: usize| -> Result<AdamWState> {
            Ok(AdamWState {
                step_t,
                first: (0..n).map(|k| get(&format!("adamw.{name}.{k}.m"))).collect::<Result<_>>()?,
                second: (0..n).map(|k| get(&format!("adamw.{name}.{k}.v"))).collect::<Result<_>>()?,
            })
        };
        let state = TrainState {
            step: meta.step,
            rng_word_pos: meta
                .rng_word_pos
                .parse()
                .map_err(|_| AgentError::Data(format!("{}: rng_word_pos {:?} is not a number", js.display(), meta.rng_word_pos)))?,
            losses: meta.losses,
            decay: group("decay", meta.moments[0], meta.decay_step)?,
            plain: group("plain", meta.moments[1], meta.plain_step)?,
            config: meta.config,
        };
        for (name, var) in model.varmap.data().lock().map_err(|_| AgentError::Detector("poisoned variable map".into()))?.iter() {
            let t = get(&format!("model.{name}"))?;
            if t.dims() != var.dims() {
                return Err(AgentError::Data(format!(
                    "{}: model.{name} has shape {:?}, the model {:?} (another architecture)",
                    st.display(),
                    t.dims(),
                    var.dims()
                )));
            }
            var.set(&t)?;
        }
        Ok(state)
    }
}

/// A query image after augmentation, with its boxes (xyxy, query-input pixels).
struct Query {
    image: RgbImage,
    /// `(category_id, bbox, ignored, position only)`.
    boxes: Vec<(u32, [f32; 4], bool, bool)>,
}

fn augment_query(set: &ImageSet, i: usize, cfg: &TrainConfig, rng: &mut ChaCha8Rng) -> Query {
    let img = &set.images[i];
    let flip = cfg.flip && rng.random::<bool>();
    let mut image = if flip { flip_horizontal(img) } else { img.clone() };
    if cfg.jitter > 0.0 {
        image = color_jitter(&image, cfg.jitter, rng);
    }
    image = hue_and_grey(image, cfg, rng);
    let s = cfg.model.query_size as f32;
    let (sx, sy) = (s / img.width as f32, s / img.height as f32);
    let boxes = set
        .annotations(i)
        .into_iter()
        .map(|a| {
            let [x, y, w, h] = a.bbox.map(|v| v as f32);
            let (x0, x1) = if flip { (img.width as f32 - x - w, img.width as f32 - x) } else { (x, x + w) };
            (a.category_id, [x0 * sx, y * sy, x1 * sx, (y + h) * sy], a.is_ignored(), a.position_only)
        })
        .collect();
    Query { image, boxes }
}

/// The hue rotation and greyscale of `cfg`, drawn for one image (no draw when off).
fn hue_and_grey(mut image: RgbImage, cfg: &TrainConfig, rng: &mut ChaCha8Rng) -> RgbImage {
    if cfg.hue > 0.0 {
        image = hue_rotate(&image, rng.random_range(-cfg.hue..=cfg.hue));
    }
    if cfg.grey > 0.0 && rng.random::<f32>() < cfg.grey {
        image = greyscale(&image);
    }
    image
}

/// One support source: the image it came from (`usize::MAX` for a robot close-up), the
/// crop, and the annotated box it was cropped from (for scale jitter).
type Source = (usize, RgbImage, Option<[f64; 4]>);

/// Support crops of every category.
fn support_pool(set: &ImageSet, cfg: &TrainConfig) -> BTreeMap<u32, Vec<Source>> {
    let mut pool: BTreeMap<u32, Vec<Source>> = BTreeMap::new();
    for i in 0..set.images.len() {
        for a in set.annotations(i) {
            if !a.is_ignored() && a.bbox[2].min(a.bbox[3]) >= cfg.min_support_px {
                pool.entry(a.category_id).or_default().push((i, crop_support(&set.images[i], a.bbox, cfg.model.support_size), Some(a.bbox)));
            }
        }
    }
    pool
}

fn sample_supports(set: &ImageSet, pool: &[Source], query: &[usize], cfg: &TrainConfig, rng: &mut ChaCha8Rng) -> Vec<RgbImage> {
    let others: Vec<&Source> = pool.iter().filter(|(i, _, _)| !query.contains(i)).collect();
    (0..cfg.shots)
        .map(|_| {
            let (i, crop, bbox) = others.choose(rng).expect("non-empty pool");
            let rescaled = match bbox {
                Some(b) if cfg.support_scale > 0.0 => {
                    let f = 1.0 + rng.random_range(-cfg.support_scale..=cfg.support_scale) as f64;
                    Some(crop_support_margin(&set.images[*i], *b, 1.2 * f, cfg.model.support_size))
                }
                _ => None,
            };
            let crop = rescaled.as_ref().unwrap_or(crop);
            let crop = if cfg.flip && rng.random::<bool>() { flip_horizontal(crop) } else { crop.clone() };
            let crop = if cfg.jitter > 0.0 { color_jitter(&crop, cfg.jitter, rng) } else { crop };
            hue_and_grey(crop, cfg, rng)
        })
        .collect()
}

fn targets_for(q: &Query, category: u32) -> Vec<TargetBox> {
    q.boxes.iter().filter(|b| b.0 == category).map(|b| TargetBox { bbox: b.1, class: 0, ignore: b.2, regress: !b.3 }).collect()
}

/// Smallest share of a box's width that keeps it a target when a half-mix cuts it.
const MIX_KEEP: f32 = 0.6;

/// `left`'s left half beside `right`'s right half (same size), with their boxes clipped
/// at the seam: a box keeping at least [`MIX_KEEP`] of its width stays as it was marked,
/// a smaller remainder is ignored, and a box wholly on the other side is dropped.
fn mix_halves(left: &Query, right: &Query, query_size: usize) -> Query {
    let w = left.image.width as usize;
    let half = w / 2;
    let mut image = left.image.clone();
    for y in 0..image.height as usize {
        let row = y * w * 3;
        image.data[row + half * 3..row + w * 3].copy_from_slice(&right.image.data[row + half * 3..row + w * 3]);
    }
    let seam = (half as f32) * query_size as f32 / w as f32;
    let clip = |b: (u32, [f32; 4], bool, bool), keep_left: bool| -> Option<(u32, [f32; 4], bool, bool)> {
        let [x0, y0, x1, y1] = b.1;
        let (c0, c1) = if keep_left { (x0, x1.min(seam)) } else { (x0.max(seam), x1) };
        if c1 <= c0 {
            return None;
        }
        let kept = (c1 - c0) / (x1 - x0).max(1e-6);
        Some((b.0, [c0, y0, c1, y1], b.2 || kept < MIX_KEEP, b.3))
    };
    let mut boxes: Vec<_> = left.boxes.iter().filter_map(|&b| clip(b, true)).collect();
    boxes.extend(right.boxes.iter().filter_map(|&b| clip(b, false)));
    Query { image, boxes }
}

/// Episodic training of a [`FewShotModel`] on an in-memory set; see [`train_fsod`].
pub fn train_fsod_on(cfg: &TrainConfig, set: &ImageSet) -> Result<(FewShotModel, TrainReport)> {
    let model = FewShotModel::new(&cfg.model, cfg.seed)?;
    let report = continue_fsod(&model, cfg, set)?;
    Ok((model, report))
}

/// Runs `cfg.steps` episodic steps on an existing model (fine-tuning).
///
/// Each step draws a query image and a category present in it (non-ignored) — up to
/// `positive_episodes` distinct ones, each an episode of its own on the same query pass —
/// `shots` supports per episode cropped from GT boxes of its category in *other* images
/// (DAnA), and — with `negative_episodes` — one more episode on the same query with
/// supports of another category (preferably absent from the query, so with no boxes).
/// Targets are the query's instances of the support category; ignored instances mask
/// the loss.
pub fn continue_fsod(model: &FewShotModel, cfg: &TrainConfig, set: &ImageSet) -> Result<TrainReport> {
    continue_fsod_with(model, cfg, set, &mut |_, _| {})
}

/// A training progress callback: `(step, loss)` after every optimiser step (0-based).
pub type Progress<'a> = &'a mut dyn FnMut(usize, f32);

/// [`continue_fsod`] calling `progress(step, loss)` after every step (for progress bars).
pub fn continue_fsod_with(model: &FewShotModel, cfg: &TrainConfig, set: &ImageSet, progress: Progress<'_>) -> Result<TrainReport> {
    fine_tune_fsod(model, cfg, set, None, &mut |s, l| {
        progress(s, l);
        true
    })
}

/// The general episodic fine-tuning loop behind [`continue_fsod`].
///
/// `supports`: where the episodes' support crops come from. `None` crops them from the
/// GT boxes of *other* images of `set` (DAnA's episodes); `Some` uses these crops (the
/// robot's close-ups in ODIP's self-training), so a category needs no box in a second
/// image. `keep_going(step, loss)` runs after every step; returning `false` stops the
/// run early (convergence tests), and the report holds the steps actually taken.
pub fn fine_tune_fsod(
    model: &FewShotModel,
    cfg: &TrainConfig,
    set: &ImageSet,
    supports: Option<&SupportSet>,
    keep_going: &mut dyn FnMut(usize, f32) -> bool,
) -> Result<TrainReport> {
    fine_tune_fsod_resumable(model, cfg, set, supports, None, &mut Checkpoints::none(), keep_going)
}

/// When a resumable training hands out its state: every `every` steps, at the last
/// step and at an early stop, to `save` (`None`: never).
pub struct Checkpoints<'a> {
    pub every: usize,
    pub save: Option<&'a mut SaveState<'a>>,
}

/// What [`Checkpoints::save`] is called with: the state after the step.
pub type SaveState<'a> = dyn FnMut(&TrainState) -> Result<()> + 'a;

impl Checkpoints<'_> {
    /// No checkpoints.
    pub fn none() -> Self {
        Checkpoints { every: 0, save: None }
    }
}

/// [`fine_tune_fsod`] that can stop and go on: `resume` continues a run from the
/// [`TrainState`] a previous run of the same configuration handed to its `checkpoints`
/// (the model must hold the weights saved with that state). The steps, losses and
/// weights are then bit-identical to one uninterrupted run. A state of another
/// configuration, or of more steps than the schedule has, is an error naming both.
pub fn fine_tune_fsod_resumable(
    model: &FewShotModel,
    cfg: &TrainConfig,
    set: &ImageSet,
    supports: Option<&SupportSet>,
    resume: Option<&TrainState>,
    checkpoints: &mut Checkpoints<'_>,
    keep_going: &mut dyn FnMut(usize, f32) -> bool,
) -> Result<TrainReport> {
    if cfg.positive_episodes == 0 {
        return Err(AgentError::Data("TrainConfig.positive_episodes = 0: a step needs at least one positive episode".into()));
    }
    if !(0.0..=1.0).contains(&cfg.mix_halves) {
        return Err(AgentError::Data(format!("TrainConfig.mix_halves = {}: a probability, 0 to 1", cfg.mix_halves)));
    }
    for (name, v) in [("hard_negatives", cfg.hard_negatives), ("grey", cfg.grey)] {
        if !(0.0..=1.0).contains(&v) {
            return Err(AgentError::Data(format!("TrainConfig.{name} = {v}: a probability, 0 to 1")));
        }
    }
    if !(0.0..=0.5).contains(&cfg.hue) || !(0.0..0.9).contains(&cfg.support_scale) || cfg.compete < 0.0 || !cfg.compete.is_finite() {
        return Err(AgentError::Data(format!(
            "TrainConfig: hue = {} must be 0 to 0.5 turns, support_scale = {} 0 to 0.9, compete = {} finite and >= 0",
            cfg.hue, cfg.support_scale, cfg.compete
        )));
    }
    if let Some(r) = resume {
        if r.config != *cfg {
            let (a, b) = (serde_json::to_string(&r.config).unwrap_or_default(), serde_json::to_string(cfg).unwrap_or_default());
            return Err(AgentError::Data(format!("cannot resume: the saved state is of another schedule ({a}), this run is {b}")));
        }
        if r.step > cfg.steps || r.losses.len() != r.step {
            return Err(AgentError::Data(format!(
                "cannot resume: the saved state is at step {} ({} losses) of a {}-step schedule",
                r.step,
                r.losses.len(),
                cfg.steps
            )));
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5eed_f50d);
    let pool: BTreeMap<u32, Vec<Source>> = match supports {
        None => support_pool(set, cfg),
        // usize::MAX: no image of `set` is the source of a robot close-up
        Some(s) => s
            .by_category
            .iter()
            .filter(|(_, v)| !v.is_empty())
            .map(|(&c, v)| (c, v.iter().map(|im| (usize::MAX, im.resized(cfg.model.support_size as u32, cfg.model.support_size as u32), None)).collect()))
            .collect(),
    };
    let family: BTreeMap<u32, &str> = set.coco.categories.iter().map(|c| (c.id, c.supercategory.as_str())).collect();
    // whether category `c` has a support crop from an image outside `sources`
    let has_other = |c: u32, sources: &[usize]| pool.get(&c).is_some_and(|p| p.iter().any(|(j, _, _)| !sources.contains(j)));
    let usable: Vec<(usize, Vec<u32>)> = (0..set.images.len())
        .filter_map(|i| {
            let mut cats: Vec<u32> = set.annotations(i).iter().filter(|a| !a.is_ignored()).map(|a| a.category_id).collect();
            cats.sort();
            cats.dedup();
            cats.retain(|&c| has_other(c, &[i]));
            (!cats.is_empty()).then_some((i, cats))
        })
        .collect();
    if usable.is_empty() {
        return Err(AgentError::Data("no image has a category with support crops in another image".into()));
    }
    let mut opt = Opt::new(named_vars(&model.varmap)?, cfg)?;
    let mut report = TrainReport::default();
    let mut first_step = 0;
    if let Some(r) = resume {
        opt.decay.restore(&r.decay)?;
        opt.plain.restore(&r.plain)?;
        rng.set_word_pos(r.rng_word_pos);
        report.losses = r.losses.clone();
        first_step = r.step;
    }
    let t0 = Instant::now();
    let pick = |cats: &[u32], rng: &mut ChaCha8Rng| -> Vec<u32> {
        if cfg.positive_episodes == 1 {
            // DAnA's one category a step, drawn as before this option existed
            vec![*cats.choose(rng).unwrap()]
        } else {
            cats.choose_multiple(rng, cfg.positive_episodes).copied().collect()
        }
    };
    for step in first_step..cfg.steps {
        let (qi, cats) = usable.choose(&mut rng).unwrap();
        let mut positives = pick(cats, &mut rng);
        let mut q = augment_query(set, *qi, cfg, &mut rng);
        let mut sources = vec![*qi];
        if cfg.mix_halves > 0.0 && rng.random::<f32>() < cfg.mix_halves {
            let size = (set.images[*qi].width, set.images[*qi].height);
            let partners: Vec<usize> = usable
                .iter()
                .filter(|(j, c)| *j != *qi && (set.images[*j].width, set.images[*j].height) == size && c.iter().any(|k| !cats.contains(k)))
                .map(|(j, _)| *j)
                .collect();
            if let Some(&j) = partners.choose(&mut rng) {
                let mixed = mix_halves(&q, &augment_query(set, j, cfg, &mut rng), cfg.model.query_size);
                let mut mc: Vec<u32> = mixed.boxes.iter().filter(|b| !b.2).map(|b| b.0).collect();
                mc.sort();
                mc.dedup();
                mc.retain(|&c| has_other(c, &[*qi, j]));
                if !mc.is_empty() {
                    (q, positives) = (mixed, pick(&mc, &mut rng));
                    sources.push(j);
                }
            }
        }
        let mut supports = Vec::new();
        let mut targets = Vec::new();
        for &p in &positives {
            supports.extend(sample_supports(set, &pool[&p], &sources, cfg, &mut rng));
            targets.push(targets_for(&q, p));
        }
        if cfg.negative_episodes {
            let present: Vec<u32> = q.boxes.iter().map(|b| b.0).collect();
            let mut chosen: Vec<u32> = Vec::new();
            for _ in 0..cfg.negatives {
                let negs: Vec<u32> = pool.keys().copied().filter(|&n| !positives.contains(&n) && !chosen.contains(&n) && has_other(n, &sources)).collect();
                let absent: Vec<u32> = negs.iter().copied().filter(|n| !present.contains(n)).collect();
                let (negs, absent) = if cfg.hard_negatives > 0.0 && rng.random::<f32>() < cfg.hard_negatives {
                    let kin = |n: &u32| positives.iter().any(|p| family.get(p).is_some_and(|f| !f.is_empty() && family.get(n) == Some(f)));
                    let (hn, ha): (Vec<u32>, Vec<u32>) = (negs.iter().copied().filter(kin).collect(), absent.iter().copied().filter(kin).collect());
                    if hn.is_empty() {
                        (negs, absent)
                    } else {
                        (hn, ha)
                    }
                } else {
                    (negs, absent)
                };
                let Some(&n) = (if absent.is_empty() { negs.choose(&mut rng) } else { absent.choose(&mut rng) }) else { break };
                supports.extend(sample_supports(set, &pool[&n], &sources, cfg, &mut rng));
                targets.push(targets_for(&q, n));
                chosen.push(n);
            }
        }
        let b = targets.len();
        let qf = model.net.query_features(&images_to_tensor(&[&q.image], cfg.model.query_size)?)?;
        let qf = if b == 1 { qf } else { Tensor::cat(&vec![&qf; b], 0)? };
        let sf = model.net.support_features(&images_to_tensor(&supports.iter().collect::<Vec<_>>(), cfg.model.support_size)?)?;
        let out = model.net.head(&qf, &sf, cfg.shots)?;
        let (_, _, h, w) = out.dims4()?;
        let t = build_targets(&targets, 1, h, w, DetectorConfig::STRIDE)?;
        let (mut loss, parts) = center_loss(&out, &t, 1)?;
        let mut compete = None;
        if cfg.compete > 0.0 && b > 1 {
            let c = compete_loss(&out, &t)?;
            compete = Some(c.to_scalar::<f32>()?);
            loss = (loss + (c * cfg.compete as f64)?)?;
        }
        opt.step(step, &loss)?;
        let l: f32 = loss.to_scalar()?;
        report.losses.push(l);
        report.last = parts.into();
        report.last.compete = compete;
        let done = step + 1;
        let go_on = keep_going(step, l);
        if let Some(save) = checkpoints.save.as_mut().filter(|_| checkpoints.every > 0 && (done % checkpoints.every == 0 || done == cfg.steps || !go_on)) {
            let state = TrainState {
                step: done,
                rng_word_pos: rng.get_word_pos(),
                losses: report.losses.clone(),
                decay: opt.decay.state()?,
                plain: opt.plain.state()?,
                config: cfg.clone(),
            };
            save(&state)?;
        }
        if !go_on {
            break;
        }
    }
    report.seconds = t0.elapsed().as_secs_f64();
    report.images_per_second = (report.losses.len() - first_step) as f64 / report.seconds.max(1e-9);
    Ok(report)
}

/// Trains a few-shot detector from scratch on `data_dir` (`annotations.json` + `images/`).
pub fn train_fsod(cfg: &TrainConfig, data_dir: impl AsRef<Path>) -> Result<(FewShotModel, TrainReport)> {
    train_fsod_on(cfg, &ImageSet::load(data_dir)?)
}

/// Trains the conventional [`super::Detector`] on an in-memory set, one heat channel per
/// entry of the set's `categories` list (sorted by id).
pub fn train_conventional_on(cfg: &TrainConfig, set: &ImageSet) -> Result<(ConventionalModel, TrainReport)> {
    train_conventional_with(cfg, set, &mut |_, _| {})
}

/// [`train_conventional_on`] calling `progress(step, loss)` after every step.
pub fn train_conventional_with(cfg: &TrainConfig, set: &ImageSet, progress: Progress<'_>) -> Result<(ConventionalModel, TrainReport)> {
    let model = ConventionalModel::new(&cfg.model, &set.category_ids(), cfg.seed)?;
    let report = fine_tune_conventional(&model, cfg, set, progress)?;
    Ok((model, report))
}

/// Trains an existing conventional model (e.g. with a pretrained trunk) on `set`; boxes
/// of categories the model has no channel for are left out.
pub fn fine_tune_conventional(model: &ConventionalModel, cfg: &TrainConfig, set: &ImageSet, progress: Progress<'_>) -> Result<TrainReport> {
    let cats = model.net.category_ids().to_vec();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xc0_17e7);
    let mut opt = Opt::new(model.varmap.all_vars(), cfg)?;
    let mut report = TrainReport::default();
    let t0 = Instant::now();
    let n = set.images.len();
    if n == 0 {
        return Err(AgentError::Data("no training images".into()));
    }
    for step in 0..cfg.steps {
        let qs: Vec<Query> = (0..cfg.batch_size).map(|_| augment_query(set, rng.random_range(0..n), cfg, &mut rng)).collect();
        let x = images_to_tensor(&qs.iter().map(|q| &q.image).collect::<Vec<_>>(), cfg.model.query_size)?;
        let out = model.net.forward(&x)?;
        let (_, _, h, w) = out.dims4()?;
        let targets: Vec<Vec<TargetBox>> = qs
            .iter()
            .map(|q| {
                q.boxes
                    .iter()
                    .filter_map(|b| cats.iter().position(|&c| c == b.0).map(|class| TargetBox { bbox: b.1, class, ignore: b.2, regress: !b.3 }))
                    .collect()
            })
            .collect();
        let t = build_targets(&targets, cats.len(), h, w, DetectorConfig::STRIDE)?;
        let (loss, parts) = center_loss(&out, &t, cats.len())?;
        opt.step(step, &loss)?;
        let l: f32 = loss.to_scalar()?;
        report.losses.push(l);
        report.last = parts.into();
        progress(step, l);
    }
    report.seconds = t0.elapsed().as_secs_f64();
    report.images_per_second = (cfg.steps * cfg.batch_size) as f64 / report.seconds.max(1e-9);
    Ok(report)
}

/// Trains the conventional detector on `data_dir`.
pub fn train_conventional(cfg: &TrainConfig, data_dir: impl AsRef<Path>) -> Result<(ConventionalModel, TrainReport)> {
    train_conventional_on(cfg, &ImageSet::load(data_dir)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Boxes `(category, xyxy, ignored)`; the second category's are position-only.
    fn query(colour: u8, boxes: Vec<(u32, [f32; 4], bool)>) -> Query {
        Query { image: RgbImage::filled(8, 4, [colour; 3]), boxes: boxes.into_iter().map(|b| (b.0, b.1, b.2, b.0 == 2)).collect() }
    }

    fn marks(q: &Query) -> Vec<(u32, [f32; 4], bool)> {
        assert!(q.boxes.iter().all(|b| b.3 == (b.0 == 2)), "a box's position-only mark survives the mix");
        q.boxes.iter().map(|b| (b.0, b.1, b.2)).collect()
    }

    #[test]
    fn mix_halves_takes_each_half_and_clips_boxes_at_the_seam() {
        // 8 px wide images scaled to a 16 px query: the seam is at x = 8 in query pixels.
        let left = query(
            10,
            vec![(1, [0.0, 0.0, 6.0, 4.0], false), (1, [4.0, 0.0, 12.0, 4.0], false), (1, [6.0, 0.0, 16.0, 4.0], false), (1, [9.0, 0.0, 12.0, 4.0], false)],
        );
        let right = query(200, vec![(2, [10.0, 1.0, 14.0, 3.0], false), (2, [6.0, 0.0, 10.0, 4.0], true), (2, [0.0, 0.0, 7.0, 4.0], false)]);
        let m = mix_halves(&left, &right, 16);
        for y in 0..4 {
            for x in 0..8 {
                assert_eq!(m.image.get(x, y)[0], if x < 4 { 10 } else { 200 }, "pixel ({x}, {y})");
            }
        }
        assert_eq!(
            marks(&m),
            vec![
                (1, [0.0, 0.0, 6.0, 4.0], false), // wholly left: kept
                (1, [4.0, 0.0, 8.0, 4.0], true),  // half its width left: ignored
                (1, [6.0, 0.0, 8.0, 4.0], true),  // a fifth left: ignored
                // wholly right of the seam: dropped
                (2, [10.0, 1.0, 14.0, 3.0], false),
                (2, [8.0, 0.0, 10.0, 4.0], true), // ignored stays ignored
                                                  // wholly left of the seam: dropped
            ]
        );
        let keep = mix_halves(&query(0, vec![(1, [1.0, 0.0, 9.0, 4.0], false)]), &query(0, vec![]), 16);
        assert_eq!(marks(&keep), vec![(1, [1.0, 0.0, 8.0, 4.0], false)], "7 of 8 px kept: still a target");
    }
}
