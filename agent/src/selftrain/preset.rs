//! Named configurations of the self-training run: `smoke`, `quick` and `paper`.
//!
//! A [`Preset`] is the whole protocol: Algorithm 1's `T`, `N`, `k`, `L`, `η`, how the
//! joint fine-tuning decides it has converged, the pseudo-label filter, the detector,
//! where `f_0` comes from, the held-out test sets, the baselines and the ablation. It
//! is stored in the run's database, so a resumed run checks it is the same protocol.
use odip_env::Category;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

use super::supports::SupportChoice;
use crate::detect::DetectorConfig;
use crate::error::{AgentError, Result};

/// The peak learning rate (AdamW, warm-up then cosine) of the baselines of the `quick`
/// and `paper` presets: detectors fine-tuned from `f_0` on fully annotated images.
///
/// Chosen on validation sets (48 `ycb2d` and 48 `dense-ycb2d` images, seeds 555000 and
/// 556000, disjoint from the test and training seeds) with the few-shot baseline's own
/// protocol: `f_0` fine-tuned on 40 annotated `finetune` images (`odip train-detector
/// fsod --init models/detect/fsod_base --seed 0`, 2026-12-17). AP / Dense AP, %:
///
/// | steps | 5e-4 | 1e-3 | 2e-3 | 4e-3 |
/// |---|---|---|---|---|
/// | 100 | 8.6 / 5.6 | | 10.6 / 6.2 | |
/// | 200 | 11.6 / 6.9 | 12.3 / 7.9 | **14.2 / 9.1** | 11.4 / 7.4 |
/// | 400 | 16.0 / 9.1 | | 17.3 / 10.4 | |
///
/// The presets had used 5e-4. In a `quick` run with 2e-3 the conventional baseline (256
/// images, 128 steps) rose from 8.4 / 6.2 to 17.6 / 14.5 test AP; its rate was not
/// validated on its own (the CLI's conventional training had no `f_0` trunk to start
/// from then; `odip train-detector conventional --init` gives it one now). The few-shot baseline (40 images, 100 steps) moved from 8.5 / 7.1 to
/// 8.9 / 6.0, within the noise of 24 test images. The table also shows how far 200
/// steps are from converged: at 5e-4, the rounds' rate, 400 steps gave 16.0 / 9.1
/// against 11.6 / 6.9 at 200 and 8.6 / 5.6 at 100.
pub const BASELINE_LR: f64 = 2e-3;

/// Positive episodes a step in every few-shot training of the `quick` and `paper`
/// presets: up to four of a query's categories, each with its own supports, share one
/// query pass ([`crate::detect::TrainConfig::positive_episodes`]).
///
/// Measured 2026-12-17 (Intel Xeon, 2 cores, two trainings side by side on one thread
/// each): `f_0` fine-tuned on 800 annotated `finetune` images (seed 800000), 1,600 steps
/// at 2e-3 — the `paper` preset's few-shot baseline — scored 20.1 / 12.8 YCB2D / Dense
/// AP with one positive episode a step (338 s) and **35.3 / 23.6** with up to four
/// (510 s); 100-image test sets of seeds 300 / 310, supports drawn from the fine-tune
/// images, mean of three draws. One category a step wastes most of a fine-tune
/// image's boxes: its 4–7 objects are of up to four categories.
pub const POSITIVE_EPISODES: usize = 4;

/// The support choice of the `quick` and `paper` presets: the 3 best of 40 candidate
/// close-ups a category, each scored on 8 one-shot boxes of other GORs. Chosen on the
/// validation sets (`examples/score_rounds.rs`, docs/selftraining.md, "Which supports"):
/// the four round models of a `quick` run scored 21.1 / 18.6 validation AP (YCB2D /
/// Dense, mean of the rounds) with it, against 16.3 / 15.4 with random draws.
pub const VALIDATED_SUPPORTS: SupportChoice = SupportChoice::Validated { candidates: 40, references: 8 };

/// The peak learning rate of ODIP's joint rounds (and the ablation's) in the `quick` and
/// `paper` presets. Not [`BASELINE_LR`]: in the same `quick` run, rounds at 2e-3 did
/// worse than at 5e-4 (stage 4 3.6 / 4.1 against 6.2 / 6.2 test AP, MOA-only stage 1
/// 3.0 / 3.1 against 5.5 / 5.3). A round trains on the MOA images so far (16–64 in
/// `quick`, up to 256 in `paper`), one box each, and noisy pseudo-labels, with the
/// robot's supports. 5e-4 is the value the presets always had. It has not been tuned on
/// validation data, and keeping it rests on those test-set figures: the baselines' rate
/// was chosen on validation data, the rounds' was not.
///
/// One check on validation data since (`examples/round_labels.rs`, the stage-4 round of a
/// `quick` run, three training seeds, docs/selftraining.md, "What limits a round"): 600 steps at 2e-3
/// gave 5.1 / 4.1 validation AP against 5.9 / 4.2 for the preset's 200 steps at 5e-4
/// with the round's pseudo-labels, and 11.1 / 8.9 against 7.4 / 5.5 with every true
/// box. There, 600 steps at 2e-3 paid off only with true boxes.
pub const ROUND_LR: f64 = 5e-4;

/// When the joint fine-tuning on pseudo-UDO ⊕ MOA counts as converged.
///
/// The loss is averaged over consecutive windows of `window` steps; with `early_stop`,
/// training stops at the first window (after `min_steps`) whose mean is less than `min_rel_drop` below
/// the previous window's mean, or at the round's step budget ([`Self::budget`]:
/// `max_steps`, or with `steps_per_image` a number that grows with the round's
/// training images). The learning rate follows a warm-up and a cosine over the
/// budget, so an early stop ends at a higher rate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Convergence {
    pub lr: f64,
    pub warmup: usize,
    pub min_steps: usize,
    pub max_steps: usize,
    pub window: usize,
    pub min_rel_drop: f64,
    /// Steps a training image (UDO and MOA images together); 0: every round's budget
    /// is `max_steps`. Absent in runs stored before it existed: 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub steps_per_image: f64,
    /// Whether the window rule may end a round before its budget; `false` trains every
    /// round its whole budget. Absent in runs stored before it existed: `true`.
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub early_stop: bool,
}

impl Convergence {
    /// The step budget of a round that trains on `images` images: `max_steps`, or with
    /// `steps_per_image` > 0, `ceil(steps_per_image · images)` within `[min_steps,
    /// max_steps]`, so that a later stage with more images gets more steps.
    pub fn budget(&self, images: usize) -> usize {
        if self.steps_per_image > 0.0 {
            ((self.steps_per_image * images as f64).ceil() as usize).clamp(self.min_steps, self.max_steps)
        } else {
            self.max_steps
        }
    }
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// The filter of pseudo-labels (the original: one detection pass per support shot,
/// results concatenated, NMS at IoU 0.3, score cutoff about 0.5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PseudoLabelConfig {
    pub nms_iou: f32,
    /// The score a pseudo-label needs.
    pub cutoff: Cutoff,
    /// At most this many boxes an image (the densest piles hold 22 objects).
    pub max_per_image: usize,
    /// What the robot's pick boxes ([`odip_env::cell::pick_box`]: where the N-table's
    /// depth sank when the grasped object left it) do among the UDO images' labels.
    /// Absent in runs stored before they existed: off.
    #[serde(default)]
    pub pick_boxes: PickBoxes,
    /// Whether the UDO images' labels train the detector's box offset and size as well
    /// as where objects are (`true`: Algorithm 1 as published). With `false` they train
    /// the heat map only, and box extents are learnt from the one-shot boxes and kept
    /// from `f_0` (pseudo-labels filter by score, which says little of a box's fit; as
    /// Unbiased Teacher, Liu et al. 2021, applies pseudo-labels to classification only).
    /// Left out of a stored preset when `true`, as runs stored before it existed trained.
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub train_boxes: bool,
}

fn yes() -> bool {
    true
}

fn is_true(b: &bool) -> bool {
    *b
}

/// The use of the pick boxes: one box a GOR, of the grasped object in its UDO image,
/// which the robot knows from its own grasp as it knows the one-shot box on the
/// B-table. Not in the original, whose robot kept no N-table image after the grasp:
/// [`PickBoxes::Off`] is Algorithm 1 as published.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PickBoxes {
    /// The UDO labels are the model's pseudo-labels only.
    #[default]
    Off,
    /// The pick box replaces the pseudo-labels overlapping it at IoU ≥
    /// [`PICK_BOX_OVERLAP`]; the other pseudo-labels stay.
    Add,
    /// The pick box is a UDO image's only label (no model pseudo-labels, so no cutoff:
    /// the round's `pseudo_cutoff` is 0); the image's other objects of its category
    /// are negatives.
    Only,
    /// The pick box is a UDO image's only label, and the rest of the image is ignored
    /// for its category (neither positive nor negative): the UDO images add exact
    /// positives in dense piles and no false negatives. Their other categories' episodes
    /// (the negative supports) still see the whole image as background.
    Positive,
}

impl std::str::FromStr for PickBoxes {
    type Err = AgentError;
    fn from_str(s: &str) -> Result<PickBoxes> {
        match s {
            "off" => Ok(PickBoxes::Off),
            "add" => Ok(PickBoxes::Add),
            "only" => Ok(PickBoxes::Only),
            "positive" => Ok(PickBoxes::Positive),
            other => Err(AgentError::Data(format!("unknown pick-box use {other:?} (expected off, add, only or positive)"))),
        }
    }
}

/// A pseudo-label overlapping the pick box at this IoU or more is the same object: the
/// pick box replaces it ([`PickBoxes::Add`]).
pub const PICK_BOX_OVERLAP: f32 = 0.3;

/// How a round decides the score a pseudo-label needs.
///
/// The original's 0.5 is a Faster R-CNN softmax probability, about half the score a
/// confident detection of a training positive gets. Ours are CenterNet heat-map peaks,
/// which sit far lower, and lower still in dense piles where the peaks of touching
/// objects crowd each other. Measured offline on the database of a `quick` run
/// (2026-12-17, before this cutoff and before supports were framed on the object), each
/// model over all 64 UDO images, with the evaluation-only truth: the true detections of
/// `f_0` and of the stage-1 to stage-3 models scored a median 0.13–0.14 (99th percentile
/// 0.29–0.30). A fixed 0.3 kept 7–12 boxes of the 64 images (recall ≤ 0.5 %); in the
/// run itself, where a round labels the UDO images so far, it kept 4–7 a round (recall
/// ≤ 1 %), and ODIP degenerated into MOA-only training. [`Cutoff::OneShotRelative`]
/// puts the cutoff on the labelling model's own scale, read without ground truth from
/// the robot's one-shot boxes (a MOA image holds one novel object, the one released).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Cutoff {
    /// A fixed score.
    Fixed(f32),
    /// `fraction` × the median score the labelling model gives the robot's one-shot
    /// boxes on the round's MOA images
    /// ([`one_shot_score`](crate::selftrain::pseudo::one_shot_score)), at least
    /// `floor`. The UDO-only ablation is calibrated this way too, so it reads the MOA
    /// images' one-shot boxes (for the cutoff only; it does not train on them).
    ///
    /// The fraction mirrors the original's 0.5 (half a confident score). It was not
    /// chosen on held-out runs: the offline analysis above, on the same GORs as the
    /// runs the README reports, informed it. There, over all 64 MOA images, half the
    /// median gave 0.10 for `f_0` (its median was 0.20) and 0.15 for the stage models
    /// (0.30), where a pass over the 64 UDO images kept 300–800 boxes at precision 0.42
    /// (`f_0`) and 0.72–0.76 (stages 1–3) against the truth, recall 0.30 and 0.19–0.22.
    /// In the runs a round's median is over its own MOA images (16 at stage 1), so the
    /// cutoffs differ (`RoundResult::pseudo_cutoff`).
    OneShotRelative { fraction: f32, floor: f32 },
}

/// Where the pretrained `f_0` comes from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Pretrained {
    /// The checkpoint shipped in `models/detect/fsod_base`, compiled into the library
    /// ([`crate::detect::FewShotModel::shipped_base`]): the `quick` and `paper` presets.
    Shipped,
    /// A checkpoint written by `odip train-detector fsod` (path without extension,
    /// relative to the working directory): `odip run --pretrained CKPT`.
    Checkpoint(PathBuf),
    /// Episodic training on a freshly generated `base` dataset (`images` images of the
    /// base categories only, seed `seed`), `steps` steps: for the `smoke` preset.
    Train { images: usize, steps: usize, seed: u64 },
}

/// Held-out test sets, generated from seeds disjoint from every training seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TestSets {
    pub ycb2d: usize,
    pub dense_ycb2d: usize,
    pub seed: u64,
}

/// Baselines fine-tuned on fully annotated `finetune` images (4–7 multi-class objects,
/// ground-truth boxes from the simulator).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Baselines {
    /// Fine-tune set sizes of the conventional detector (paper: 256/512/1024/2048).
    pub conventional: Vec<usize>,
    /// Fine-tune set sizes of the few-shot detector trained conventionally (40/200/400/800).
    pub fsod: Vec<usize>,
    /// Training steps: `max(min_steps, epochs · images / batch)` (capped at `max_steps`).
    pub epochs: f64,
    pub min_steps: usize,
    pub max_steps: usize,
    pub lr: f64,
    /// Seed of the fine-tune images (disjoint from the test and GOR seeds).
    pub seed: u64,
}

impl Baselines {
    /// Steps for a set of `images` images at `batch` images a step.
    pub fn steps_for(&self, images: usize, batch: usize) -> usize {
        ((self.epochs * images as f64 / batch.max(1) as f64).ceil() as usize).clamp(self.min_steps, self.max_steps)
    }
}

/// A complete protocol of the ODIP run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Preset {
    pub name: String,
    /// Root of every seed of the run (GOR piles, supports, training).
    pub seed: u64,
    /// `T`: stages.
    pub stages: usize,
    /// `N`: GORs per category per stage.
    pub gors_per_category: usize,
    /// `k`: support shots at pseudo-labelling, training and evaluation.
    pub shots: usize,
    /// `L`: extra fine-tuning steps on MOA only, at learning rate `moa_lr` (`η`).
    pub moa_steps: usize,
    pub moa_lr: f64,
    /// Categories in the order they are presented to the robot.
    pub categories: Vec<Category>,
    /// In stage 1, train and evaluate after each category's GORs (the paper's
    /// sequential-introduction table); later stages collect all categories first.
    pub sequential_first_stage: bool,
    pub convergence: Convergence,
    pub pseudo: PseudoLabelConfig,
    pub detector: DetectorConfig,
    pub pretrained: Pretrained,
    pub test: TestSets,
    pub baselines: Baselines,
    /// Stages of the UDO-only and MOA-only ablation runs (0: no ablation).
    pub ablation_stages: usize,
    /// Grasp attempts on one pile before it is reset with the next seed.
    pub max_attempts: usize,
    /// Pile resets before a GOR is given up (an error: the policy cannot grasp).
    pub max_resets: usize,
    /// Images of each kind drawn into the contact sheets.
    pub sheet_images: usize,
    /// [`crate::detect::TrainConfig::positive_episodes`] of every few-shot training of
    /// the run. It changes only images with boxes of several categories: the smoke
    /// preset's base images and the few-shot baselines' fine-tune images (UDO and MOA
    /// images hold one category each). Absent in runs stored before it existed: 1.
    #[serde(default = "one")]
    pub positive_episodes: usize,
    /// [`crate::detect::TrainConfig::mix_halves`] of the rounds' joint fine-tuning: the
    /// share of steps whose query is two images of other categories side by side (UDO
    /// and MOA images hold one category each). Absent in runs stored before it: 0.
    #[serde(default)]
    pub mix_halves: f32,
    /// Support draws each round and each few-shot baseline is scored with: every draw
    /// is `k` supports a category, the reported COCO numbers are the draws' mean and
    /// `draw_ap` keeps each draw's AP. One draw of three supports swings a round's Dense
    /// AP by ±4 points (`docs/selftraining.md`). Absent in runs stored before it: 1.
    #[serde(default = "one")]
    pub eval_draws: usize,
    /// How the `k` supports of a category are picked for pseudo-labelling and scoring
    /// ([`SupportChoice`]). Left out of a stored preset when random, as runs stored
    /// before it existed drew.
    #[serde(default, skip_serializing_if = "SupportChoice::is_random")]
    pub support_choice: SupportChoice,
}

fn one() -> usize {
    1
}

impl Preset {
    /// The preset called `name` (`smoke`, `quick` or `paper`).
    pub fn named(name: &str) -> Result<Preset> {
        match name {
            "smoke" => Ok(Self::smoke()),
            "quick" => Ok(Self::quick()),
            "paper" => Ok(Self::paper()),
            other => Err(AgentError::Data(format!("unknown preset {other:?} (expected smoke, quick or paper)"))),
        }
    }

    /// The names [`Self::named`] accepts.
    pub const NAMES: [&'static str; 3] = ["smoke", "quick", "paper"];

    /// The paper's protocol: T = 16, N = 16, k = 3, L = 16, η = 1e-4, 2,048 images by
    /// stage 16, the four baselines of each kind and the ablation to stage 8.
    pub fn paper() -> Preset {
        Preset {
            name: "paper".into(),
            seed: 0,
            stages: 16,
            gors_per_category: 16,
            shots: 3,
            moa_steps: 16,
            moa_lr: 1e-4,
            categories: Category::NOVEL.to_vec(),
            sequential_first_stage: true,
            convergence: Convergence {
                lr: ROUND_LR,
                warmup: 20,
                min_steps: 300,
                max_steps: 1500,
                window: 100,
                min_rel_drop: 0.02,
                steps_per_image: 0.0,
                early_stop: true,
            },
            pseudo: PseudoLabelConfig {
                nms_iou: 0.3,
                cutoff: Cutoff::OneShotRelative { fraction: 0.5, floor: 0.05 },
                max_per_image: 30,
                pick_boxes: PickBoxes::Off,
                // position-only pseudo-labels, chosen on the validation sets
                // (docs/selftraining.md, "Position-only pseudo-labels")
                train_boxes: false,
            },
            detector: DetectorConfig::default(),
            pretrained: Pretrained::Shipped,
            test: TestSets { ycb2d: 200, dense_ycb2d: 200, seed: 900_000 },
            baselines: Baselines {
                conventional: vec![256, 512, 1024, 2048],
                fsod: vec![40, 200, 400, 800],
                epochs: 2.0,
                min_steps: 300,
                max_steps: 3000,
                lr: BASELINE_LR,
                seed: 800_000,
            },
            ablation_stages: 8,
            max_attempts: 4,
            max_resets: 5,
            sheet_images: 6,
            positive_episodes: POSITIVE_EPISODES,
            mix_halves: 0.0,
            // three, as f_0 is scored (models/detect/README.md); the quick preset's test
            // sets are 8x smaller and take four
            eval_draws: 3,
            support_choice: VALIDATED_SUPPORTS,
        }
    }

    /// The README's main job: a reduced protocol (4 stages of 4 GORs a category, small
    /// test sets, one baseline of each kind, the ablation to stage 2) that finishes in
    /// minutes on a 2-core CPU and still shows the claims' direction.
    pub fn quick() -> Preset {
        Preset {
            name: "quick".into(),
            stages: 4,
            gors_per_category: 4,
            sequential_first_stage: false,
            // each round trains 5 steps a training image, whole (at most 800): later stages,
            // with more images, train longer (docs/selftraining.md, "… with a step budget by images")
            convergence: Convergence {
                lr: ROUND_LR,
                warmup: 10,
                min_steps: 80,
                max_steps: 800,
                window: 40,
                min_rel_drop: 0.02,
                steps_per_image: 5.0,
                early_stop: false,
            },
            test: TestSets { ycb2d: 24, dense_ycb2d: 24, seed: 900_000 },
            baselines: Baselines { conventional: vec![256], fsod: vec![40], epochs: 1.0, min_steps: 100, max_steps: 200, lr: BASELINE_LR, seed: 800_000 },
            ablation_stages: 2,
            sheet_images: 4,
            eval_draws: 4,
            ..Self::paper()
        }
    }

    /// Seconds, for tests: the tiny detector pretrained in the run, 2 stages of 1 GOR
    /// for two categories (sequential first stage), tiny test sets and baselines.
    pub fn smoke() -> Preset {
        Preset {
            name: "smoke".into(),
            stages: 2,
            gors_per_category: 1,
            moa_steps: 2,
            categories: vec![Category::Cube, Category::Can],
            sequential_first_stage: true,
            convergence: Convergence { lr: 1e-3, warmup: 1, min_steps: 4, max_steps: 8, window: 2, min_rel_drop: 0.02, steps_per_image: 0.0, early_stop: true },
            detector: DetectorConfig { query_size: 128, ..DetectorConfig::tiny() },
            pretrained: Pretrained::Train { images: 6, steps: 6, seed: 700_000 },
            test: TestSets { ycb2d: 3, dense_ycb2d: 3, seed: 900_000 },
            baselines: Baselines { conventional: vec![4], fsod: vec![4], epochs: 1.0, min_steps: 3, max_steps: 3, lr: 1e-3, seed: 800_000 },
            ablation_stages: 1,
            sheet_images: 2,
            eval_draws: 2,
            support_choice: SupportChoice::Random,
            pseudo: PseudoLabelConfig { train_boxes: true, ..Self::paper().pseudo },
            ..Self::paper()
        }
    }

    /// Checks the numbers make a protocol; the error names the bad field and value.
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, v: String| Err(AgentError::Data(format!("preset {:?}: {f} = {v} is invalid", self.name)));
        if self.stages == 0 {
            return bad("stages", self.stages.to_string());
        }
        if self.gors_per_category == 0 {
            return bad("gors_per_category", self.gors_per_category.to_string());
        }
        if self.shots == 0 {
            return bad("shots", self.shots.to_string());
        }
        if self.eval_draws == 0 {
            return bad("eval_draws", "0 (score with one support draw or more)".into());
        }
        self.support_choice.validate(self.shots)?;
        if self.positive_episodes == 0 {
            return bad("positive_episodes", self.positive_episodes.to_string());
        }
        if !(0.0..=1.0).contains(&self.mix_halves) {
            return bad("mix_halves", format!("{} (a probability, 0 to 1)", self.mix_halves));
        }
        if self.categories.is_empty() || self.categories.iter().any(|c| !c.is_novel()) {
            return bad("categories", format!("{:?} (need one or more novel categories)", self.categories));
        }
        if !(self.moa_lr > 0.0 && self.convergence.lr > 0.0) {
            return bad("learning rate", format!("{} / {}", self.moa_lr, self.convergence.lr));
        }
        let c = &self.convergence;
        if c.window == 0 || c.min_steps > c.max_steps || c.max_steps == 0 || !(c.steps_per_image >= 0.0 && c.steps_per_image.is_finite()) {
            return bad("convergence", format!("{c:?}"));
        }
        if self.ablation_stages > self.stages {
            return bad("ablation_stages", format!("{} > stages {}", self.ablation_stages, self.stages));
        }
        if self.max_attempts == 0 || self.max_resets == 0 {
            return bad("max_attempts/max_resets", format!("{}/{}", self.max_attempts, self.max_resets));
        }
        Ok(())
    }

    /// The training rounds in order: `(stage, categories introduced so far)`.
    pub fn rounds(&self) -> Vec<Round> {
        let mut r = Vec::new();
        let n = self.categories.len();
        for stage in 1..=self.stages {
            if stage == 1 && self.sequential_first_stage {
                for j in 1..=n {
                    r.push(Round { stage, known: j, new: vec![j - 1] });
                }
            } else {
                r.push(Round { stage, known: n, new: (0..n).collect() });
            }
        }
        r
    }
}

/// One pass of Algorithm 1's loop body: collect the GORs of `new` categories for
/// `stage`, then pseudo-label, re-train and evaluate on the first `known` categories.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Round {
    pub stage: usize,
    /// How many of the preset's categories (in order) are known after this round.
    pub known: usize,
    /// Indices into the preset's categories whose GORs this round collects.
    pub new: Vec<usize>,
}

impl Round {
    /// `"3"` for a whole stage, `"1.2"` for the second category of a sequential stage 1.
    pub fn label(&self, preset: &Preset) -> String {
        if self.stage == 1 && preset.sequential_first_stage {
            format!("1.{}", self.known)
        } else {
            self.stage.to_string()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_preset_has_the_papers_numbers() {
        let p = Preset::paper();
        assert_eq!((p.stages, p.gors_per_category, p.shots, p.moa_steps), (16, 16, 3, 16));
        assert_eq!(p.moa_lr, 1e-4);
        assert_eq!(p.categories, Category::NOVEL.to_vec());
        // 2 images a GOR (UDO + MOA): 2,048 images by stage 16
        assert_eq!(2 * p.stages * p.gors_per_category * p.categories.len(), 2048);
        for name in Preset::NAMES {
            Preset::named(name).unwrap().validate().unwrap();
        }
    }

    #[test]
    fn rounds_introduce_categories_one_after_another() {
        let p = Preset::smoke();
        let r = p.rounds();
        assert_eq!(r.iter().map(|r| r.label(&p)).collect::<Vec<_>>(), ["1.1", "1.2", "2"]);
        assert_eq!(r[1].new, vec![1]);
        assert_eq!(r[2].new, vec![0, 1]);
        assert_eq!(Preset::quick().rounds().len(), 4);
    }

    #[test]
    fn bad_presets_name_the_field() {
        let e = Preset::named("fast").unwrap_err().to_string();
        assert!(e.contains("\"fast\""), "{e}");
        let p = Preset { stages: 0, ..Preset::smoke() };
        assert!(p.validate().unwrap_err().to_string().contains("stages = 0"));
        let p = Preset { categories: vec![Category::Sphere], ..Preset::smoke() };
        assert!(p.validate().unwrap_err().to_string().contains("Sphere"));
        let p = Preset { positive_episodes: 0, ..Preset::smoke() };
        assert!(p.validate().unwrap_err().to_string().contains("positive_episodes = 0"));
        let p = Preset { mix_halves: 1.5, ..Preset::smoke() };
        assert!(p.validate().unwrap_err().to_string().contains("mix_halves = 1.5"));
        let p = Preset { eval_draws: 0, ..Preset::smoke() };
        assert!(p.validate().unwrap_err().to_string().contains("eval_draws = 0"));
    }

    #[test]
    fn presets_stored_before_positive_episodes_read_as_one() {
        let mut v = serde_json::to_value(Preset::quick()).unwrap();
        assert_eq!(v["positive_episodes"], POSITIVE_EPISODES);
        v.as_object_mut().unwrap().remove("positive_episodes");
        v.as_object_mut().unwrap().remove("mix_halves");
        v.as_object_mut().unwrap().remove("eval_draws");
        v["pseudo"].as_object_mut().unwrap().remove("pick_boxes");
        let old: Preset = serde_json::from_value(v).unwrap();
        let q = Preset::quick();
        assert_eq!(old, Preset { positive_episodes: 1, eval_draws: 1, pseudo: PseudoLabelConfig { pick_boxes: PickBoxes::Off, ..q.pseudo.clone() }, ..q });
    }

    #[test]
    fn a_rounds_step_budget_grows_with_its_images_within_the_bounds() {
        let c = Convergence { lr: 5e-4, warmup: 10, min_steps: 80, max_steps: 800, window: 40, min_rel_drop: 0.02, steps_per_image: 5.0, early_stop: false };
        assert_eq!([4, 32, 64, 128, 1000].map(|n| c.budget(n)), [80, 160, 320, 640, 800]);
        let fixed = Convergence { steps_per_image: 0.0, ..c.clone() };
        assert_eq!(fixed.budget(32), 800);
        // stored runs without the field read as fixed budgets, and the field is left out when 0
        let mut v = serde_json::to_value(&fixed).unwrap();
        assert!(v.get("steps_per_image").is_none(), "{v}");
        assert_eq!(v["early_stop"], false);
        v.as_object_mut().unwrap().remove("early_stop");
        assert_eq!(serde_json::from_value::<Convergence>(v).unwrap(), Convergence { early_stop: true, ..fixed });
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let p = Preset { convergence: Convergence { steps_per_image: bad, ..Preset::smoke().convergence }, ..Preset::smoke() };
            assert!(p.validate().unwrap_err().to_string().contains("convergence"), "{bad}");
        }
    }

    #[test]
    fn pick_box_uses_parse_by_name_and_serialise_in_snake_case() {
        for (name, v) in [("off", PickBoxes::Off), ("add", PickBoxes::Add), ("only", PickBoxes::Only), ("positive", PickBoxes::Positive)] {
            assert_eq!(name.parse::<PickBoxes>().unwrap(), v);
            assert_eq!(serde_json::to_value(v).unwrap(), name);
        }
        let e = "all".parse::<PickBoxes>().unwrap_err().to_string();
        assert!(e.contains("\"all\"") && e.contains("off, add, only or positive"), "{e}");
    }
}
