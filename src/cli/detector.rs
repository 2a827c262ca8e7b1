//! `odip train-detector` and `odip eval`: train either detector on a dataset folder,
//! score a checkpoint with COCO AP, write its detections and drawings.

use std::path::PathBuf;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use odip_agent::detect::{
    draw_report, evaluate_on, fine_tune_conventional, fine_tune_fsod_resumable, train_conventional_with, AnyModel, Checkpoints, ConventionalModel,
    DetectorConfig, FewShotModel, ImageSet, SupportSet, TrainConfig, TrainReport, TrainState,
};

/// Which detector `odip train-detector` trains.
#[derive(clap::ValueEnum, Clone, Copy, PartialEq, Eq, Debug)]
pub enum Kind {
    /// The few-shot, support-conditioned detector (episodic training).
    Fsod,
    /// The conventional baseline: one heat channel a category, fully annotated images.
    Conventional,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Fsod => "fsod",
            Kind::Conventional => "conventional",
        }
    }
}

#[derive(clap::Args)]
pub struct TrainArgs {
    #[arg(value_enum)]
    pub kind: Kind,
    /// Dataset folder (annotations.json + images/), as `odip dataset` writes it.
    #[arg(long)]
    pub data: PathBuf,
    /// Checkpoint path: writes CKPT.safetensors, CKPT.json and CKPT.train.json (losses).
    #[arg(long)]
    pub out: PathBuf,
    /// Optimiser steps.
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Query side in pixels (a multiple of 8; 256 is the datasets' native size, 128 is ~4x faster).
    #[arg(long, default_value_t = 256)]
    pub size: usize,
    /// Peak learning rate (AdamW, warm-up then cosine).
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Support shots per episode (fsod).
    #[arg(long, default_value_t = 3)]
    pub shots: usize,
    /// Images per step (conventional).
    #[arg(long, default_value_t = 2)]
    pub batch_size: usize,
    /// The tiny model of the tests (widths 8/16/32, 32 px supports), for smoke runs.
    #[arg(long)]
    pub tiny: bool,
    /// Start from this few-shot checkpoint instead of a fresh model. fsod: continue it
    /// whole. conventional: copy its trunk (`trunk.*`, the pretrained features, as the
    /// baselines of `odip run` do) and its architecture; the class head starts fresh.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Few-shot model with the prototype-match logit (`DetectorConfig::prototype_logit`).
    #[arg(long)]
    pub prototype_logit: bool,
    /// Positive episodes a step (fsod): up to this many of the query's categories share
    /// one query pass (`TrainConfig::positive_episodes`; 1 is DAnA's one a step).
    #[arg(long, default_value_t = 1)]
    pub positive_episodes: usize,
    /// Negative episodes a step (fsod; `TrainConfig::negatives`).
    #[arg(long, default_value_t = 1)]
    pub negatives: usize,
    /// Probability that a negative comes from a positive's shape family (fsod).
    #[arg(long, default_value_t = 0.0)]
    pub hard_negatives: f32,
    /// Weight of the loss in which the episodes' categories compete at each object (fsod).
    #[arg(long, default_value_t = 0.0)]
    pub compete: f32,
    /// Largest hue rotation in turns, drawn for the query and each support apart (fsod).
    #[arg(long, default_value_t = 0.0)]
    pub hue: f32,
    /// Probability of greyscale, for the query and each support apart (fsod).
    #[arg(long, default_value_t = 0.0)]
    pub grey: f32,
    /// Support crop scale jitter, `1 ± s` times the usual margin (fsod).
    #[arg(long, default_value_t = 0.0)]
    pub support_scale: f32,
    /// Every N steps write the model (OUT.safetensors, OUT.json) and the training state
    /// (OUT.state.json, OUT.state.safetensors), so that `--resume` can go on (fsod).
    #[arg(long, default_value_t = 0)]
    pub checkpoint_every: usize,
    /// Go on from the last checkpoint at OUT (same command otherwise): the result is
    /// bit-identical to a run that never stopped (fsod).
    #[arg(long)]
    pub resume: bool,
    /// Write the model to resolve each place to one category at inference
    /// (`DetectorConfig::resolve_categories`; fsod).
    #[arg(long)]
    pub resolve_categories: bool,
}

fn bar(steps: usize, kind: &str) -> anyhow::Result<ProgressBar> {
    let bar = ProgressBar::new(steps as u64);
    bar.set_style(ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} {msg} {per_sec} ETA {eta}")?.progress_chars("=> "));
    bar.set_prefix(kind.to_string());
    Ok(bar)
}

pub fn train(a: TrainArgs) -> anyhow::Result<()> {
    let base = if a.tiny { DetectorConfig::tiny() } else { DetectorConfig::default() };
    let model = DetectorConfig { query_size: a.size, prototype_logit: a.prototype_logit, resolve_categories: a.resolve_categories, ..base };
    if a.positive_episodes == 0 {
        bail!("--positive-episodes 0: a step needs at least one positive episode");
    }
    let mut cfg = TrainConfig {
        model,
        steps: a.steps,
        seed: a.seed,
        lr: a.lr,
        shots: a.shots,
        batch_size: a.batch_size,
        positive_episodes: a.positive_episodes,
        negatives: a.negatives,
        hard_negatives: a.hard_negatives,
        compete: a.compete,
        hue: a.hue,
        grey: a.grey,
        support_scale: a.support_scale,
        ..Default::default()
    };
    let fsod_only = a.negatives != 1
        || a.hard_negatives != 0.0
        || a.compete != 0.0
        || a.hue != 0.0
        || a.grey != 0.0
        || a.support_scale != 0.0
        || a.checkpoint_every != 0
        || a.resume
        || a.resolve_categories;
    if a.kind == Kind::Conventional && fsod_only {
        bail!("--negatives, --hard-negatives, --compete, --hue, --grey, --support-scale, --checkpoint-every, --resume and --resolve-categories are few-shot (fsod) options");
    }
    let state_file = a.out.with_extension("state.json");
    if a.resume && !state_file.is_file() {
        bail!("--resume: no training state at {} (a run with --checkpoint-every writes it)", state_file.display());
    }
    if !a.resume && state_file.exists() {
        bail!("{} holds the state of an unfinished training: go on with --resume, or choose another --out", state_file.display());
    }
    let set = ImageSet::load(&a.data).with_context(|| format!("loading {}", a.data.display()))?;
    let bar = bar(a.steps, a.kind.name())?;
    // Mean loss of the last 20 steps: single steps are too noisy to read.
    let mut recent: Vec<f32> = Vec::new();
    let mut progress = |step: usize, loss: f32| {
        recent.push(loss);
        if recent.len() > 20 {
            recent.remove(0);
        }
        bar.set_position(step as u64 + 1);
        bar.set_message(format!("loss {:.3}", recent.iter().sum::<f32>() / recent.len() as f32));
    };
    let report: TrainReport = match a.kind {
        Kind::Fsod => {
            let m = match &a.init {
                Some(p) => FewShotModel::load(p).with_context(|| format!("loading {}", p.display()))?,
                None => FewShotModel::new(&cfg.model, cfg.seed)?,
            };
            // the saved weights replace the start's; the state must be of this very schedule
            let resume =
                if a.resume { Some(TrainState::load(&a.out, &m).with_context(|| format!("loading the training state of {}", a.out.display()))?) } else { None };
            if let Some(r) = &resume {
                bar.set_position(r.step as u64);
            }
            if m.net.config().prototype_logit != a.prototype_logit {
                bail!(
                    "--prototype-logit is {} but the --init checkpoint has prototype_logit = {}: a checkpoint keeps its architecture",
                    a.prototype_logit,
                    m.net.config().prototype_logit
                );
            }
            let out = a.out.clone();
            let mut save = |s: &TrainState| -> odip_agent::Result<()> {
                m.save(&out)?;
                s.save(&out, &m)
            };
            let mut ck = Checkpoints {
                every: a.checkpoint_every,
                save: (a.checkpoint_every > 0).then_some(&mut save as &mut dyn FnMut(&TrainState) -> odip_agent::Result<()>),
            };
            let r = fine_tune_fsod_resumable(&m, &cfg, &set, None, resume.as_ref(), &mut ck, &mut |s, l| {
                progress(s, l);
                true
            })?;
            m.save(&a.out)?;
            if a.checkpoint_every > 0 {
                // finished: the state is no longer needed, and would refuse a new run here
                for ext in ["state.json", "state.safetensors"] {
                    let _ = std::fs::remove_file(a.out.with_extension(ext));
                }
            }
            r
        }
        Kind::Conventional => {
            if a.prototype_logit {
                bail!("--prototype-logit is a few-shot detector option; the conventional detector has no supports");
            }
            if a.positive_episodes != 1 {
                bail!(
                    "--positive-episodes {} is a few-shot detector option; the conventional detector sees every category of an image at once",
                    a.positive_episodes
                );
            }
            let (m, r) = match &a.init {
                Some(p) => {
                    let f = FewShotModel::load(p).with_context(|| format!("loading {}", p.display()))?;
                    let arch = f.net.config();
                    if a.tiny && arch.widths != DetectorConfig::tiny().widths {
                        bail!("--tiny but the --init checkpoint {} has widths {:?}: the trunk keeps its architecture", p.display(), arch.widths);
                    }
                    cfg.model = DetectorConfig { query_size: a.size, ..arch.clone() };
                    let m = ConventionalModel::new(&cfg.model, &set.category_ids(), cfg.seed)?;
                    let copied = m.init_trunk_from(&f)?;
                    if copied == 0 {
                        bail!("--init {}: no trunk tensor to copy", p.display());
                    }
                    let r = fine_tune_conventional(&m, &cfg, &set, &mut progress)?;
                    (m, r)
                }
                None => train_conventional_with(&cfg, &set, &mut progress)?,
            };
            m.save(&a.out)?;
            r
        }
    };
    bar.finish();
    let log = a.out.with_extension("train.json");
    std::fs::write(&log, serde_json::to_string(&serde_json::json!({ "config": cfg, "init": a.init, "report": report }))?)?;
    let first = report.losses.first().copied().unwrap_or(f32::NAN);
    let last = report.losses.last().copied().unwrap_or(f32::NAN);
    println!(
        "{}: {} steps in {:.1} s ({:.2} images/s), loss {:.3} -> {:.3} -> {} (+ .json, losses in {})",
        a.kind.name(),
        a.steps,
        report.seconds,
        report.images_per_second,
        first,
        last,
        a.out.with_extension("safetensors").display(),
        log.display()
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct EvalArgs {
    /// Checkpoint written by `odip train-detector` (CKPT.safetensors + CKPT.json; either kind).
    #[arg(long)]
    pub model: PathBuf,
    /// Test dataset folder (annotations.json + images/).
    #[arg(long)]
    pub data: PathBuf,
    /// Few-shot supports: a number k (k GT crops a category, drawn from --data with --seed),
    /// a dataset folder (k = 3 crops a category drawn from it) or a folder of crops with one
    /// sub-folder per category id (`DIR/3/*.png`). Default: 3 crops from --data.
    #[arg(long)]
    pub supports: Option<String>,
    /// Seed of the support draw.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write the raw detections in COCO results format (image_id, category_id, bbox x,y,w,h, score).
    #[arg(long)]
    pub detections: Option<PathBuf>,
    /// Write the COCO summary (twelve numbers, per-category table, images/s) as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write each image with its predicted boxes to DIR/<file name>.png.
    #[arg(long)]
    pub draw: Option<PathBuf>,
    /// Smallest score drawn by --draw.
    #[arg(long, default_value_t = 0.3)]
    pub min_score: f32,
}

pub fn eval(a: EvalArgs) -> anyhow::Result<()> {
    let model = AnyModel::load(&a.model).with_context(|| format!("loading {}", a.model.display()))?;
    let test = ImageSet::load(&a.data).with_context(|| format!("loading {}", a.data.display()))?;
    let sup = if model.needs_supports() {
        Some(SupportSet::from_spec(a.supports.as_deref(), &test, model.config().support_size, a.seed)?)
    } else {
        if a.supports.is_some() {
            eprintln!("note: --supports is ignored by a conventional detector");
        }
        None
    };
    let report = evaluate_on(&model, &test, sup.as_ref())?;
    let s = &report.summary;
    print!("{}", s.table());
    println!(
        "{} model, {} images ({:.2} images/s): AP {:.1}, AP50 {:.1}, AP75 {:.1}, AR100 {:.1}, {} detections",
        model.kind(),
        test.images.len(),
        report.images_per_second,
        100.0 * s.ap,
        100.0 * s.ap50,
        100.0 * s.ap75,
        100.0 * s.ar100,
        report.detections.len()
    );
    if let Some(p) = &a.json {
        let doc = serde_json::json!({
            "model": a.model, "data": a.data, "kind": model.kind(),
            "images": test.images.len(), "images_per_second": report.images_per_second,
            "stats": s.stats(), "summary": s,
        });
        std::fs::write(p, serde_json::to_string_pretty(&doc)?).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &a.detections {
        std::fs::write(p, serde_json::to_string(&report.detections)?).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(d) = &a.draw {
        draw_report(&test, &report, a.min_score, d)?;
        println!("drawings (score >= {}) -> {}", a.min_score, d.display());
    }
    Ok(())
}
