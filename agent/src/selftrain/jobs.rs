//! The jobs of a run, each a pure computation the scheduler ([`super::SelfTrainer`]) runs
//! on a lane: a round of Algorithm 1 ([`compute_round`]) and a baseline
//! ([`compute_baseline`]). They read no database and no ground truth; the scheduler
//! hands them their inputs and stores what they return.

use odip_env::image::RgbImage;
use odip_env::Category;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::time::Instant;

use super::db::GorEntry;
use super::observer::Observer;
use super::preset::Cutoff;
use super::preset::{PickBoxes, Preset, Round, PICK_BOX_OVERLAP};
use super::pseudo::{one_shot_score, pseudo_label, relative_cutoff, with_pick_box};
use super::results::{BaselineResult, TrainSummary, Variant};
use super::seeds::{mix, salt};
use super::supports::{choose_crops, choose_supports, SupportChooser};
use super::testsets::{score_draws, TestScore};
use crate::detect::{
    continue_fsod_with, fine_tune_conventional, fine_tune_fsod, ConventionalModel, Detection, FewShotModel, ImageSet, SupportSet, TrainConfig,
};
use crate::error::{AgentError, Result};
use crate::eval::{CocoAnnotation, CocoCategory, CocoDataset, CocoImage};

/// What one variant's round computed, before it is scored against the truth and stored.
pub(super) struct Computed {
    pub(super) pseudo: Vec<(i64, Vec<Detection>)>,
    pub(super) cutoff: f32,
    pub(super) model: FewShotModel,
    pub(super) train: TrainSummary,
    pub(super) ycb2d: TestScore,
    pub(super) dense: TestScore,
    pub(super) no_data: bool,
}

/// A baseline of the run: a detector fine-tuned from `f_0` on fully annotated images.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Baseline {
    /// `f_0`'s trunk with a conventional (one channel a category) head.
    Conventional,
    /// `f_0` itself, the few-shot detector.
    FewShot,
}

impl Baseline {
    /// The name in results (`BaselineResult::kind`) and database keys.
    pub fn name(self) -> &'static str {
        match self {
            Baseline::Conventional => "conventional",
            Baseline::FewShot => "fsod",
        }
    }
    /// Images a step: one episode (few-shot) or two images (conventional).
    pub fn batch(self) -> usize {
        match self {
            Baseline::FewShot => 1,
            Baseline::Conventional => 2,
        }
    }
}

/// One baseline: `f_0`'s trunk (conventional head) or `f_0` itself (few-shot) fine-tuned
/// on `set`, scored on both test sets. Reads no database.
#[allow(clippy::too_many_arguments)]
pub(super) fn compute_baseline(
    p: &Preset,
    kind: Baseline,
    n: usize,
    name: &str,
    set: &ImageSet,
    f0: &FewShotModel,
    tests: &(ImageSet, ImageSet),
    obs: &mut dyn Observer,
) -> Result<BaselineResult> {
    let t0 = Instant::now();
    let b = &p.baselines;
    let seed = mix(&[p.seed, salt::BASELINE, n as u64, (kind == Baseline::FewShot) as u64]);
    let steps = b.steps_for(n, kind.batch());
    let tc = TrainConfig { model: p.detector.clone(), steps, lr: b.lr, shots: p.shots, seed, positive_episodes: p.positive_episodes, ..Default::default() };
    obs.begin_training(&format!("train {name}"), steps as u64);
    let mut prog = |s: usize, l: f32| obs.advance(s as u64 + 1, &format!("loss {l:.3}"));
    let (ty, td) = tests;
    let (ycb2d, dense) = if kind == Baseline::Conventional {
        let ids: Vec<u32> = p.categories.iter().map(|c| c.coco_id()).collect();
        let m = ConventionalModel::new(&p.detector, &ids, seed)?;
        m.init_trunk_from(f0)?;
        fine_tune_conventional(&m, &tc, set, &mut prog)?;
        score_both(&m, ty, td, &p.categories, &[], p.sheet_images)?
    } else {
        let m = f0.try_clone()?;
        continue_fsod_with(&m, &tc, set, &mut prog)?;
        // supports from the fine-tune set's own boxes: draw 0 from the baseline's seed
        let draw_seed = |d: usize| if d == 0 { seed } else { mix(&[seed, salt::EVAL, d as u64]) };
        let draws: Vec<SupportSet> = if p.support_choice.is_random() {
            (0..p.eval_draws).map(|d| SupportSet::sample(set, p.shots, p.detector.support_size, tc.min_support_px, draw_seed(d))).collect()
        } else {
            // the same rule as the rounds': the crops that best find the other images' boxes
            let mut v = Vec::with_capacity(p.eval_draws);
            for d in 0..p.eval_draws {
                let mut rng = ChaCha8Rng::seed_from_u64(draw_seed(d));
                let mut by_category = BTreeMap::new();
                for c in set.category_ids() {
                    if let Some(crops) = choose_crops(&m, set, c, p.shots, tc.min_support_px, p.support_choice, &mut rng)? {
                        by_category.insert(c, crops);
                    }
                }
                v.push(SupportSet { by_category });
            }
            v
        };
        score_both(&m, ty, td, &p.categories, &draws, p.sheet_images)?
    };
    obs.end();
    Ok(BaselineResult { kind: kind.name().into(), images: n, steps, seconds: t0.elapsed().as_secs_f64(), ycb2d, dense })
}

/// The body of a round (Algorithm 1's loop after the GORs): pseudo-labels of every UDO
/// image by `prev` with `k` supports of its category, `f_0` copied, joint fine-tuning
/// until convergence, `L` MOA steps at `η`, evaluation with the robot's supports. Reads
/// no database and no ground truth.
#[allow(clippy::too_many_arguments)]
pub(super) fn compute_round(
    p: &Preset,
    variant: Variant,
    round: &Round,
    name: &str,
    gors: &[GorEntry],
    prev: &FewShotModel,
    f0: &FewShotModel,
    tests: &(ImageSet, ImageSet),
    obs: &mut dyn Observer,
) -> Result<Computed> {
    let known: Vec<Category> = p.categories[..round.known].to_vec();
    let mut rng = ChaCha8Rng::seed_from_u64(mix(&[p.seed, salt::PSEUDO, round.stage as u64, round.known as u64, variant as u64]));
    let mut pseudo: Vec<(i64, Vec<Detection>)> = Vec::new();
    let mut cutoff = 0.0;
    if variant != Variant::MoaOnly {
        obs.begin(&format!("pseudo-label {name}"), gors.len() as u64);
        // supports drawn in order (deterministic), detection on two threads
        let jobs = round_supports(prev, gors, p, &mut rng)?;
        // no model pseudo-labels when the pick box is a UDO image's only label: no cutoff
        let model_labels = !matches!(p.pseudo.pick_boxes, PickBoxes::Only | PickBoxes::Positive);
        cutoff = match p.pseudo.cutoff {
            _ if !model_labels => 0.0,
            Cutoff::Fixed(s) => s,
            Cutoff::OneShotRelative { fraction, floor } => {
                // the MOA images' supports: a stream of their own, so the UDO passes keep theirs
                let mut mrng = ChaCha8Rng::seed_from_u64(mix(&[p.seed, salt::CUTOFF, round.stage as u64, round.known as u64, variant as u64]));
                // a validated choice is the labeller's once a category: the same for both
                let moa = if p.support_choice.is_random() { round_supports(prev, gors, p, &mut mrng)? } else { jobs.clone() };
                let scores = par_map(&moa, |(i, shots)| {
                    let g = &gors[*i];
                    one_shot_score(prev, &g.moa, shots, g.category.coco_id(), &g.one_shot.to_xyxy(), p.pseudo.nms_iou)
                })?;
                relative_cutoff(&scores, fraction, floor)
            }
        };
        let labels = par_map(&jobs, |(i, shots)| {
            let g = &gors[*i];
            let cat = g.category.coco_id();
            let labels = if model_labels { pseudo_label(prev, &g.udo, shots, cat, &p.pseudo, cutoff)? } else { Vec::new() };
            Ok(match g.pick {
                Some(b) if p.pseudo.pick_boxes != PickBoxes::Off => with_pick_box(labels, &b.to_xyxy(), cat, PICK_BOX_OVERLAP),
                _ => labels,
            })
        })?;
        pseudo = gors.iter().map(|g| g.id).zip(labels).collect();
        obs.advance(gors.len() as u64, "");
        obs.end();
    }
    // D_All = D_Pseudo ⊕ D_MOA (by variant); D_Support for the episodes
    let with_udo = variant != Variant::MoaOnly;
    let with_moa = variant != Variant::UdoOnly;
    let set = training_set(gors, &pseudo, with_udo, with_moa, p.pseudo.pick_boxes == PickBoxes::Positive, !p.pseudo.train_boxes);
    let support_pool = SupportSet {
        by_category: known.iter().map(|c| (c.coco_id(), gors.iter().filter(|g| g.category == *c).flat_map(|g| g.supports.clone()).collect())).collect(),
    };
    let model = f0.try_clone()?;
    let c = p.convergence.clone();
    let mut train = TrainSummary::default();
    let t_train = Instant::now();
    let no_data = set.coco.annotations.is_empty();
    let budget = c.budget(set.coco.images.len());
    if !no_data {
        let tc = TrainConfig {
            model: p.detector.clone(),
            steps: budget,
            lr: c.lr,
            warmup: c.warmup,
            shots: p.shots,
            seed: mix(&[p.seed, salt::TRAIN, round.stage as u64, round.known as u64, variant as u64]),
            positive_episodes: p.positive_episodes,
            mix_halves: p.mix_halves,
            ..Default::default()
        };
        let (mut sum, mut n, mut prev_mean) = (0f64, 0usize, f64::INFINITY);
        let mut converged = false;
        obs.begin_training(&format!("train {name}"), budget as u64);
        let mut last_window = f32::NAN;
        let r = fine_tune_fsod(&model, &tc, &set, Some(&support_pool), &mut |s, l| {
            obs.advance(s as u64 + 1, &format!("loss {l:.3}"));
            sum += l as f64;
            n += 1;
            if n == c.window {
                let mean = sum / n as f64;
                last_window = mean as f32;
                let stop = c.early_stop && s + 1 >= c.min_steps && mean > prev_mean * (1.0 - c.min_rel_drop);
                prev_mean = mean;
                (sum, n) = (0.0, 0);
                if stop {
                    converged = true;
                    return false;
                }
            }
            true
        })?;
        obs.end();
        train.steps = r.losses.len();
        train.converged = converged;
        train.first_loss = r.losses.first().copied().unwrap_or(f32::NAN);
        train.last_window_loss = last_window;
        if with_moa && p.moa_steps > 0 {
            let moa = training_set(gors, &[], false, true, false, false);
            let tm = TrainConfig {
                model: p.detector.clone(),
                steps: p.moa_steps,
                lr: p.moa_lr,
                warmup: 0,
                cosine: false,
                shots: p.shots,
                seed: tc.seed ^ salt::MOA_STEPS,
                positive_episodes: p.positive_episodes,
                ..Default::default()
            };
            let rm = fine_tune_fsod(&model, &tm, &moa, Some(&support_pool), &mut |_, _| true)?;
            train.moa_steps = rm.losses.len();
        }
    }
    train.seconds = t_train.elapsed().as_secs_f64();
    // evaluation with k of the robot's supports a category, `eval_draws` times, the
    // draws one after another from a stream of the round alone: every variant of a round
    // is scored with the same supports (when they hold the same GORs)
    let mut erng = ChaCha8Rng::seed_from_u64(mix(&[p.seed, salt::EVAL, round.stage as u64, round.known as u64]));
    // one chooser for all draws: a pair of close-up and one-shot box is scored once
    let mut chooser = SupportChooser::new(&model, gors);
    let mut draws: Vec<SupportSet> = Vec::with_capacity(p.eval_draws);
    for _ in 0..p.eval_draws {
        let by_category = known.iter().map(|&c| Ok((c.coco_id(), chooser.choose(c, p.shots, p.support_choice, &mut erng)?))).collect::<Result<_>>()?;
        draws.push(SupportSet { by_category });
    }
    obs.begin(&format!("evaluate {name}"), 1);
    let (ycb2d, dense) = score_both(&model, &tests.0, &tests.1, &known, &draws, p.sheet_images)?;
    obs.end();
    Ok(Computed { pseudo, cutoff, model, train, ycb2d, dense, no_data })
}

/// The `k` supports each GOR's images are labelled with, by the preset's
/// [`SupportChoice`](super::SupportChoice) judged by the labeller `model`: a random
/// choice draws anew for every GOR (in order, from `rng`); a validated one is made once
/// a category, in the order the categories first appear, and shared by its GORs.
pub fn round_supports(model: &FewShotModel, gors: &[GorEntry], p: &Preset, rng: &mut ChaCha8Rng) -> Result<Vec<(usize, Vec<RgbImage>)>> {
    if p.support_choice.is_random() {
        return (0..gors.len()).map(|i| Ok((i, choose_supports(model, gors, gors[i].category, p.shots, p.support_choice, rng)?))).collect();
    }
    let mut by_category: BTreeMap<Category, Vec<RgbImage>> = BTreeMap::new();
    let mut out = Vec::with_capacity(gors.len());
    for (i, g) in gors.iter().enumerate() {
        let chosen = match by_category.entry(g.category) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => e.insert(choose_supports(model, gors, g.category, p.shots, p.support_choice, rng)?),
        };
        out.push((i, chosen.clone()));
    }
    Ok(out)
}

/// `f` over `items` on two threads (the halves), results in order. Training and
/// inference run candle on one thread each (see `odip run`): two such jobs side by
/// side use both cores of a 2-core machine better than one job on two threads.
fn par_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> Result<R> + Sync) -> Result<Vec<R>> {
    let mid = items.len().div_ceil(2);
    let (a, b) = items.split_at(mid);
    let (ra, rb) = std::thread::scope(|s| {
        let h = s.spawn(|| b.iter().map(&f).collect::<Result<Vec<R>>>());
        let ra = a.iter().map(&f).collect::<Result<Vec<R>>>();
        (ra, h.join().unwrap_or_else(|_| Err(AgentError::Detector("a worker thread panicked".into()))))
    });
    let mut out = ra?;
    out.extend(rb?);
    Ok(out)
}

/// Scores on both test sets at once (one thread each), once per support draw (once
/// without supports when `draws` is empty), the mean reported.
fn score_both(
    model: &(dyn crate::detect::BoxPredictor + Sync),
    ycb2d: &ImageSet,
    dense: &ImageSet,
    categories: &[Category],
    draws: &[SupportSet],
    sample: usize,
) -> Result<(TestScore, TestScore)> {
    let (a, b) = std::thread::scope(|s| {
        let h = s.spawn(|| score_draws(model, dense, categories, draws, sample));
        let a = score_draws(model, ycb2d, categories, draws, sample);
        (a, h.join().unwrap_or_else(|_| Err(AgentError::Detector("an evaluation thread panicked".into()))))
    });
    Ok((a?, b?))
}

/// A pseudo-label row as stored: `[x0, y0, x1, y1, score]`.
pub fn det_rows(d: &[Detection]) -> Vec<[f32; 5]> {
    d.iter().map(|d| [d.bbox[0], d.bbox[1], d.bbox[2], d.bbox[3], d.score]).collect()
}

/// `D_All` as an image set: UDO images with their pseudo-labels (`with_udo`) and MOA
/// images with their one-shot boxes (`with_moa`). Image ids: `2·gor` (UDO), `2·gor + 1`
/// (MOA). UDO images without a pseudo-label carry no annotation (and are not sampled).
/// With `ignore_rest_of_udo`, a UDO image with labels also carries an ignored box of its
/// category over the whole image: its labels are positives, and nothing else in it is a
/// negative of its category ([`PickBoxes::Positive`]). With `udo_position_only`, the UDO
/// images' labels train where objects are, not their boxes' offset and size
/// ([`PseudoLabelConfig::train_boxes`](super::PseudoLabelConfig::train_boxes)).
pub fn training_set(
    gors: &[GorEntry],
    pseudo: &[(i64, Vec<Detection>)],
    with_udo: bool,
    with_moa: bool,
    ignore_rest_of_udo: bool,
    udo_position_only: bool,
) -> ImageSet {
    let by_id: BTreeMap<i64, &Vec<Detection>> = pseudo.iter().map(|(i, d)| (*i, d)).collect();
    let mut coco = CocoDataset::default();
    let mut images = Vec::new();
    let mut cats: Vec<Category> = gors.iter().map(|g| g.category).collect();
    cats.sort();
    cats.dedup();
    coco.categories = cats.iter().map(|c| CocoCategory { id: c.coco_id(), name: c.name().into(), supercategory: "novel".into() }).collect();
    let ann = |coco: &mut CocoDataset, image_id: u64, category_id: u32, b: [f32; 4], ignore: u8, position_only: bool| {
        let id = coco.annotations.len() as u64 + 1;
        let bbox = [b[0] as f64, b[1] as f64, (b[2] - b[0]) as f64, (b[3] - b[1]) as f64];
        coco.annotations.push(CocoAnnotation {
            id,
            image_id,
            category_id,
            bbox,
            area: Some(bbox[2] * bbox[3]),
            iscrowd: 0,
            ignore,
            visibility: None,
            amodal_bbox: None,
            position_only,
        });
    };
    for g in gors {
        if with_udo {
            let id = 2 * g.id as u64;
            coco.images.push(CocoImage { id, file_name: format!("udo/{}.png", g.id), width: g.udo.width, height: g.udo.height });
            images.push(g.udo.clone());
            let labels = by_id.get(&g.id).map(|v| v.as_slice()).unwrap_or(&[]);
            if ignore_rest_of_udo && !labels.is_empty() {
                ann(&mut coco, id, g.category.coco_id(), [0.0, 0.0, g.udo.width as f32, g.udo.height as f32], 1, false);
            }
            for d in labels {
                ann(&mut coco, id, g.category.coco_id(), d.bbox, 0, udo_position_only);
            }
        }
        if with_moa {
            let id = 2 * g.id as u64 + 1;
            coco.images.push(CocoImage { id, file_name: format!("moa/{}.png", g.id), width: g.moa.width, height: g.moa.height });
            images.push(g.moa.clone());
            ann(&mut coco, id, g.category.coco_id(), g.one_shot.to_xyxy(), 0, false);
        }
    }
    ImageSet::from_parts(coco, images)
}

#[cfg(test)]
mod tests {
    use super::*;
    use odip_env::image::PixelBox;

    fn gor(id: i64, category: Category) -> GorEntry {
        let img = RgbImage::filled(40, 30, [9, 9, 9]);
        let b = PixelBox { x0: 1.0, y0: 2.0, x1: 11.0, y1: 12.0 };
        GorEntry { id, stage: 1, category, idx: 0, seed: 0, attempts: 1, resets: 0, udo: img.clone(), moa: img, one_shot: b, pick: Some(b), supports: vec![] }
    }

    #[test]
    fn the_rest_of_a_labelled_udo_image_is_ignored_only_when_asked() {
        let gors = [gor(1, Category::Cube), gor(2, Category::Can)];
        let d = |b: [f32; 4], c: u32| Detection { bbox: b, score: 1.0, category_id: c };
        // GOR 1 has a label, GOR 2 none: its UDO image gets no ignored box either
        let pseudo = vec![(1, vec![d([1.0, 2.0, 11.0, 12.0], 1)]), (2, vec![])];
        let plain = training_set(&gors, &pseudo, true, true, false, false);
        let anns = |s: &ImageSet, image: u64| s.coco.annotations.iter().filter(|a| a.image_id == image).map(|a| (a.bbox, a.ignore)).collect::<Vec<_>>();
        assert_eq!(anns(&plain, 2), vec![([1.0, 2.0, 10.0, 10.0], 0)]);
        let ignoring = training_set(&gors, &pseudo, true, true, true, false);
        assert_eq!(anns(&ignoring, 2), vec![([0.0, 0.0, 40.0, 30.0], 1), ([1.0, 2.0, 10.0, 10.0], 0)]);
        assert!(anns(&ignoring, 4).is_empty());
        // MOA images keep their one-shot box alone
        assert_eq!(anns(&ignoring, 3), vec![([1.0, 2.0, 10.0, 10.0], 0)]);
        // position-only: the UDO labels train where objects are; the one-shot boxes all of it
        let marks = |s: &ImageSet| s.coco.annotations.iter().map(|a| (a.image_id, a.position_only)).collect::<Vec<_>>();
        assert!(marks(&plain).iter().all(|m| !m.1));
        assert_eq!(marks(&training_set(&gors, &pseudo, true, true, false, true)), vec![(2, true), (3, false), (5, false)]);
    }
}
