//! [`SelfTrainer`]: Algorithm 1 of the paper, with its baselines and ablation.
use odip_env::cell::InstanceTruth;
use odip_env::dataset::DatasetKind;
use odip_env::image::RgbImage;
use odip_env::{Category, Cell, CellConfig};
use rand::seq::IndexedRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::collections::BTreeSet;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use super::db::{Database, GorEntry, NewGor};
use super::gor::{collect_gor, mix};
use super::preset::Cutoff;
use super::preset::{PickBoxes, Preset, Pretrained, Round, PICK_BOX_OVERLAP};
use super::pseudo::{one_shot_score, pseudo_label, relative_cutoff, with_pick_box, PseudoQuality};
use super::testsets::{dataset, first, restrict, score, TestScore};
use crate::detect::{
    continue_fsod_with, fine_tune_conventional, fine_tune_fsod, ConventionalModel, Detection, FewShotModel, ImageSet, SupportSet, TrainConfig,
};
use crate::error::{AgentError, Result};
use crate::eval::{CocoAnnotation, CocoCategory, CocoDataset, CocoImage};
use crate::grasp::{GraspPolicy, RetryRule};

/// Which training data a chain of rounds uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Variant {
    /// ODIP: pseudo-UDO ⊕ MOA, then `L` steps on MOA.
    Joint,
    /// Ablation: pseudo-labelled UDO images only (no MOA, no MOA steps).
    UdoOnly,
    /// Ablation: MOA images with their one-shot boxes only.
    MoaOnly,
}

impl Variant {
    pub fn name(self) -> &'static str {
        match self {
            Variant::Joint => "odip",
            Variant::UdoOnly => "udo-only",
            Variant::MoaOnly => "moa-only",
        }
    }
}

/// How a run reports progress: phases with a known amount of work, and structured log
/// records (the CLI draws progress bars and writes `log.jsonl`).
pub trait Observer {
    /// A phase of `total` units starts (`"gor 2"`, `"train odip/2"`, ...).
    fn begin(&mut self, _phase: &str, _total: u64) {}
    /// `done` units of the current phase are done; `msg` says e.g. the loss.
    fn advance(&mut self, _done: u64, _msg: &str) {}
    fn end(&mut self) {}
    /// A structured record (one JSON object).
    fn log(&mut self, _record: &serde_json::Value) {}
}

/// An [`Observer`] that ignores everything.
pub struct Quiet;
impl Observer for Quiet {}

/// The observer of a training lane: it passes the step count of its training phases
/// (and the last loss) to the scheduler, which draws them with the caller's observer,
/// and it unwinds the lane at its next step once `stop` is set (the caller's observer
/// stopped the run, or another job failed).
struct Lane<'s> {
    stop: &'s AtomicBool,
    progress: Arc<Progress>,
    training: bool,
}

/// How far a job on a lane is: steps done and the last message (`"loss 1.234"`).
#[derive(Default)]
struct Progress {
    done: AtomicU64,
    msg: Mutex<String>,
}

impl Observer for Lane<'_> {
    fn begin(&mut self, phase: &str, _total: u64) {
        self.training = phase.starts_with("train");
    }
    fn advance(&mut self, done: u64, msg: &str) {
        if self.stop.load(Ordering::Relaxed) {
            resume_unwind(Box::new("stopped"));
        }
        if self.training {
            self.progress.done.store(done, Ordering::Relaxed);
            if let Ok(mut m) = self.progress.msg.lock() {
                m.clear();
                m.push_str(msg);
            }
        }
    }
}

/// What the joint fine-tuning did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    pub steps: usize,
    /// Stopped by the convergence rule (not by `max_steps`).
    pub converged: bool,
    pub first_loss: f32,
    pub last_window_loss: f32,
    pub moa_steps: usize,
    pub seconds: f64,
}

/// One finished round of one variant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoundResult {
    pub variant: Variant,
    /// `"3"`, or `"1.2"` within a sequential stage 1.
    pub label: String,
    pub stage: usize,
    pub categories: Vec<Category>,
    pub udo_images: usize,
    pub moa_images: usize,
    /// The score a pseudo-label of this round needed ([`Cutoff`]; 0 for MOA-only, which
    /// has none).
    pub pseudo_cutoff: f32,
    /// Pseudo-label quality against the evaluation-only truth.
    pub pseudo: PseudoQuality,
    pub pseudo_precision: f64,
    pub pseudo_recall: f64,
    pub train: TrainSummary,
    pub ycb2d: TestScore,
    pub dense: TestScore,
    pub seconds: f64,
}

/// One baseline: a detector fine-tuned on `images` fully annotated images.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BaselineResult {
    /// `"conventional"` or `"fsod"`.
    pub kind: String,
    pub images: usize,
    pub steps: usize,
    pub seconds: f64,
    pub ycb2d: TestScore,
    pub dense: TestScore,
}

/// Runs the ODIP protocol of a [`Preset`] in a folder holding its database.
///
/// `run` is resumable: every GOR, round and baseline is committed as it finishes, and
/// on a restart with the same preset, whatever the database holds is skipped.
pub struct SelfTrainer<'a> {
    preset: Preset,
    out: PathBuf,
    db: Database,
    policy: Box<dyn GraspPolicy + 'a>,
    observer: Box<dyn Observer + 'a>,
    cell: Option<Cell>,
    f0: Option<Arc<FewShotModel>>,
    tests: Option<Arc<(ImageSet, ImageSet)>>,
    threads: usize,
    /// Store the evaluation-only truth of UDO images (for pseudo-label precision/recall).
    /// Pinned in the database by the first GOR collected: a resume must keep it.
    pub record_truth: bool,
    /// This invocation collected, trained or scored something (for the run's wall time).
    did_work: bool,
}

/// The database file inside a run folder.
pub const DB_FILE: &str = "odip.db";

impl<'a> SelfTrainer<'a> {
    /// Opens (or creates) the run in `out` (`out/odip.db`, test sets under `out/data/`).
    pub fn new(preset: Preset, out: impl AsRef<Path>, policy: Box<dyn GraspPolicy + 'a>, observer: Box<dyn Observer + 'a>) -> Result<Self> {
        preset.validate()?;
        let out = out.as_ref().to_path_buf();
        std::fs::create_dir_all(&out).map_err(|e| AgentError::Io(format!("{}: {e}", out.display())))?;
        let json = serde_json::to_string(&preset).map_err(|e| AgentError::Data(e.to_string()))?;
        let mut db = Database::open(out.join(DB_FILE), &json)?;
        db.pin_meta("grasp_policy", policy.name())?;
        // the rule for the next grasp after a miss decides which GORs a run collects
        db.pin_gor_meta("retry_radius", &RetryRule::default().radius().to_string())?;
        // how the cell frames its support views (the GORs' supports depend on it)
        db.pin_gor_meta("support_view", odip_env::cell::SUPPORT_VIEW)?;
        Ok(SelfTrainer { preset, out, db, policy, observer, cell: None, f0: None, tests: None, threads: 2, record_truth: true, did_work: false })
    }

    pub fn preset(&self) -> &Preset {
        &self.preset
    }
    pub fn database(&self) -> &Database {
        &self.db
    }
    pub fn out(&self) -> &Path {
        &self.out
    }
    /// Worker threads (`2` by default): training lanes, each running one job (a round
    /// or a baseline) on one candle thread, and dataset generation.
    pub fn set_threads(&mut self, n: usize) {
        self.threads = n.max(1);
    }

    fn log(&mut self, v: serde_json::Value) {
        self.observer.log(&v);
    }

    /// The whole protocol: `f_0`, test sets, every round of ODIP, the ablation, the
    /// baselines. Returns the ODIP rounds' results.
    ///
    /// The training jobs run on [`Self::set_threads`] lanes (one candle thread each):
    /// the ODIP chain first, and beside it the ablation chains and the baselines, which
    /// do not depend on it. Each job depends only on its inputs, so the results are those
    /// of a run on one lane.
    pub fn run(&mut self) -> Result<Vec<RoundResult>> {
        let t0 = Instant::now();
        self.pretrained()?;
        self.test_sets()?;
        self.train_all()?;
        // wall seconds of the invocations that did work (a killed one's time is lost)
        let before: f64 = self.db.result("run/seconds")?.unwrap_or(0.0);
        let spent = t0.elapsed().as_secs_f64();
        if self.did_work {
            self.db.put_result("run/seconds", &(before + spent))?;
        }
        self.log(serde_json::json!({"event": "run_done", "seconds": spent}));
        self.round_results(Variant::Joint)
    }

    /// `f_0`: loaded from the database, or from the preset's checkpoint, or trained.
    pub fn pretrained(&mut self) -> Result<&FewShotModel> {
        if self.f0.is_none() {
            let cfg = self.preset.detector.clone();
            let m = match self.db.model("f0")? {
                Some(bytes) => FewShotModel::from_safetensors(&cfg, &bytes)?,
                None => {
                    let m = match self.preset.pretrained.clone() {
                        loaded @ (Pretrained::Shipped | Pretrained::Checkpoint(_)) => {
                            let (m, what) = match loaded {
                                Pretrained::Checkpoint(p) => (
                                    FewShotModel::load(&p).map_err(|e| AgentError::Data(format!("pretrained f_0 {}: {e}", p.display())))?,
                                    format!("pretrained f_0 {}", p.display()),
                                ),
                                _ => (FewShotModel::shipped_base()?, "the shipped f_0".to_string()),
                            };
                            if m.net.config() != &cfg {
                                return Err(AgentError::Data(format!("{what}: its detector config {:?} is not the preset's {:?}", m.net.config(), cfg)));
                            }
                            m
                        }
                        Pretrained::Train { images, steps, seed } => {
                            let dir = self.out.join("data").join("base");
                            self.observer.begin("base images", images as u64);
                            let set = dataset(&dir, DatasetKind::Base, images, seed, self.threads, &|_| {})?;
                            self.observer.end();
                            let tc = TrainConfig {
                                model: cfg.clone(),
                                steps,
                                seed,
                                shots: self.preset.shots,
                                warmup: 1,
                                positive_episodes: self.preset.positive_episodes,
                                ..Default::default()
                            };
                            let m = FewShotModel::new(&cfg, seed)?;
                            self.observer.begin("pretrain f0", steps as u64);
                            let obs = &mut self.observer;
                            continue_fsod_with(&m, &tc, &set, &mut |s, l| obs.advance(s as u64 + 1, &format!("loss {l:.3}")))?;
                            self.observer.end();
                            m
                        }
                    };
                    self.db.put_model("f0", &m.to_safetensors()?)?;
                    m
                }
            };
            self.f0 = Some(Arc::new(m));
        }
        Ok(self.f0.as_deref().expect("set above"))
    }

    fn test_sets(&mut self) -> Result<()> {
        if self.tests.is_none() {
            let t = self.preset.test.clone();
            let d = self.out.join("data");
            self.observer.begin("test sets", (t.ycb2d + t.dense_ycb2d) as u64);
            let y = dataset(&d.join("test-ycb2d"), DatasetKind::Ycb2d, t.ycb2d, t.seed, self.threads, &|_| {})?;
            let n = dataset(&d.join("test-dense-ycb2d"), DatasetKind::DenseYcb2d, t.dense_ycb2d, t.seed + 1, self.threads, &|_| {})?;
            self.observer.end();
            self.tests = Some(Arc::new((y, n)));
        }
        Ok(())
    }

    /// The GORs of `round`'s new categories at its stage, `N` each (those the
    /// database already holds are kept, the rest collected; one transaction a GOR).
    pub fn collect(&mut self, round: &Round) -> Result<()> {
        let n = self.preset.gors_per_category;
        let todo: Vec<(usize, Category, usize)> = round
            .new
            .iter()
            .map(|&ci| (ci, self.preset.categories[ci]))
            .map(|(ci, c)| Ok((ci, c, self.db.gor_count(round.stage, c)?)))
            .collect::<Result<Vec<_>>>()?;
        let missing: usize = todo.iter().map(|(_, _, have)| n.saturating_sub(*have)).sum();
        if missing == 0 {
            return Ok(());
        }
        self.did_work = true;
        // every GOR of a run has its truth stored, or none has (a resume may not switch)
        self.db.pin_meta("record_truth", if self.record_truth { "yes" } else { "no" })?;
        if self.cell.is_none() {
            self.cell = Some(Cell::new(CellConfig::default())?);
        }
        let phase = format!("gor stage {}", round.stage);
        self.observer.begin(&phase, missing as u64);
        let mut done = 0;
        for (ci, category, have) in todo {
            for idx in have..n {
                let parts = [self.preset.seed, 0x60e, round.stage as u64, ci as u64, idx as u64];
                let cell = self.cell.as_mut().expect("opened above");
                self.policy.reseed(mix(&parts));
                let g = collect_gor(cell, self.policy.as_mut(), category, &parts, self.preset.max_attempts, self.preset.max_resets)?;
                let truth_json =
                    if self.record_truth { Some(serde_json::to_string(&g.udo_truth.instances).map_err(|e| AgentError::Data(e.to_string()))?) } else { None };
                let r = &g.record;
                let id = self.db.insert_gor(&NewGor {
                    stage: round.stage,
                    category,
                    idx,
                    seed: g.seed,
                    attempts: g.attempts,
                    resets: g.resets,
                    udo: &r.udo_rgb,
                    moa: &r.moa_rgb,
                    one_shot: r.one_shot_box,
                    pick: r.pick_box,
                    supports: &r.supports,
                    truth_json,
                    one_shot_iou: g.one_shot_iou,
                    pick_iou: g.pick_iou,
                })?;
                done += 1;
                self.observer.advance(done, category.name());
                let rec = serde_json::json!({"event": "gor", "id": id, "stage": round.stage, "category": category.name(), "idx": idx,
                    "seed": g.seed, "attempts": g.attempts, "resets": g.resets, "policy": self.policy.name(), "one_shot_iou": g.one_shot_iou, "pick_iou": g.pick_iou});
                self.log(rec);
            }
        }
        self.observer.end();
        Ok(())
    }

    /// The database name of a round's model and result: `"odip/2"`, `"moa-only/1.3"`.
    pub fn round_name(&self, variant: Variant, round: &Round) -> String {
        format!("{}/{}", variant.name(), round.label(&self.preset))
    }

    fn previous_round(&self, round: &Round) -> Option<Round> {
        let rounds = self.preset.rounds();
        let i = rounds.iter().position(|r| r == round)?;
        i.checked_sub(1).map(|j| rounds[j].clone())
    }

    /// Every training job of the run (the rounds of each variant, the baselines), on
    /// `threads` lanes. GORs are collected on this thread when the ODIP chain needs the
    /// next round (the lanes keep training meanwhile); a job starts once the round it
    /// continues is stored (ODIP and UDO-only rounds start from the previous round's
    /// pseudo-labeller; MOA-only rounds and baselines need nothing but `f_0`); results
    /// are stored here, one transaction each, so a kill loses at most the jobs running.
    fn train_all(&mut self) -> Result<()> {
        let stop = AtomicBool::new(false);
        let (tx, rx) = mpsc::channel::<(usize, Result<Output>)>();
        let outcome = std::thread::scope(|s| {
            let r = catch_unwind(AssertUnwindSafe(|| self.schedule(s, &stop, &tx, &rx)));
            if !matches!(r, Ok(Ok(()))) {
                // the running jobs stop at their next step; the scope joins them
                stop.store(true, Ordering::Relaxed);
            }
            r
        });
        self.observer.end();
        match outcome {
            Ok(r) => r,
            Err(payload) => resume_unwind(payload),
        }
    }

    fn schedule<'scope, 'env>(
        &mut self,
        s: &'scope std::thread::Scope<'scope, 'env>,
        stop: &'env AtomicBool,
        tx: &mpsc::Sender<(usize, Result<Output>)>,
        rx: &mpsc::Receiver<(usize, Result<Output>)>,
    ) -> Result<()> {
        let p = Arc::new(self.preset.clone());
        self.pretrained()?;
        self.test_sets()?;
        let f0 = self.f0.clone().expect("loaded above");
        let tests = self.tests.clone().expect("loaded above");
        let rounds = p.rounds();
        let lanes = self.threads.max(1);
        let mut next_round = 0;
        let mut queue: Vec<Queued> = Vec::new();
        let mut running: BTreeMap<usize, Running> = BTreeMap::new();
        let mut done: BTreeSet<String> = BTreeSet::new();
        let mut finetune: Option<ImageSet> = None;
        let mut gors_cache: Option<GorCache> = None;
        let mut next_id = 0;
        let mut shown: Vec<usize> = Vec::new();
        let chain = |q: &Queued| matches!(q.job, Job::Round(Variant::Joint, _));
        loop {
            // the next round's GORs, when the ODIP chain has nothing left to train
            if next_round < rounds.len() && !queue.iter().chain(running.values().map(|r| &r.q)).any(chain) {
                let round = rounds[next_round].clone();
                next_round += 1;
                self.collect(&round)?;
                self.enqueue_round(&round, &mut queue, &mut done)?;
                if next_round == rounds.len() {
                    self.enqueue_baselines(&mut queue, &mut done)?;
                }
                shown.clear();
                continue;
            }
            // free lanes take the first ready job, the chain's before the others
            while running.len() < lanes {
                let ready = |q: &Queued| q.after.as_ref().is_none_or(|a| done.contains(a));
                let Some(i) = queue.iter().position(|q| ready(q) && chain(q)).or_else(|| queue.iter().position(ready)) else {
                    break;
                };
                let q = queue.remove(i);
                let progress = Arc::new(Progress::default());
                let (p, f0, tests, tx) = (p.clone(), f0.clone(), tests.clone(), tx.clone());
                let lane = Lane { stop, progress: progress.clone(), training: false };
                let name = q.name.clone();
                let mut gors = None;
                let work: Work = match &q.job {
                    Job::Round(variant, round) => {
                        let (variant, round) = (*variant, round.clone());
                        let known = &p.categories[..round.known];
                        let g = match &gors_cache {
                            Some((key, g)) if *key == (round.stage, round.known) => g.clone(),
                            _ => Arc::new(self.db.gors(round.stage, known)?),
                        };
                        gors_cache = Some(((round.stage, round.known), g.clone()));
                        if g.is_empty() {
                            return Err(AgentError::Data(format!("round {name}: no GOR in the database (collect first)")));
                        }
                        gors = Some(g.clone());
                        // f_{t-1} of this chain (a MOA-only round pseudo-labels nothing)
                        let prev = match (&q.after, variant) {
                            (Some(pn), Variant::Joint | Variant::UdoOnly) => {
                                let bytes =
                                    self.db.model(pn)?.ok_or_else(|| AgentError::Data(format!("round {name}: the database lacks the model of {pn}")))?;
                                Some(FewShotModel::from_safetensors(&p.detector, &bytes)?)
                            }
                            _ => None,
                        };
                        let name = name.clone();
                        Box::new(move |lane: &mut Lane| {
                            compute_round(&p, variant, &round, &name, &g, prev.as_ref().unwrap_or(&f0), &f0, &tests, lane).map(Output::Round)
                        })
                    }
                    Job::Baseline(kind, n) => {
                        if finetune.is_none() {
                            let b = &p.baselines;
                            let largest = b.conventional.iter().chain(&b.fsod).copied().max().unwrap_or(0);
                            self.observer.begin("fine-tune images", largest as u64);
                            let dir = self.out.join("data").join("finetune");
                            let set = dataset(&dir, DatasetKind::Finetune, largest, b.seed, self.threads, &|_| {})?;
                            self.observer.end();
                            finetune = Some(restrict(&set, &p.categories));
                            shown.clear();
                        }
                        let set = first(finetune.as_ref().expect("generated above"), *n);
                        let (kind, n, name) = (*kind, *n, name.clone());
                        Box::new(move |lane: &mut Lane| compute_baseline(&p, kind, n, &name, &set, &f0, &tests, lane).map(Output::Baseline))
                    }
                };
                self.did_work = true;
                let id = next_id;
                next_id += 1;
                s.spawn(move || {
                    let mut lane = lane;
                    let out = catch_unwind(AssertUnwindSafe(|| work(&mut lane))).unwrap_or_else(|payload| {
                        let why = payload.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| payload.downcast_ref::<String>().cloned());
                        Err(AgentError::Detector(format!("{name}: the training lane {}", why.map_or("panicked".into(), |w| format!("panicked: {w}")))))
                    });
                    let _ = tx.send((id, out));
                });
                running.insert(id, Running { q, progress, gors, t0: Instant::now() });
            }
            if running.is_empty() {
                if queue.is_empty() && next_round == rounds.len() {
                    return Ok(());
                }
                // nothing runs and nothing could start: only collecting can unblock
                if next_round == rounds.len() || queue.iter().any(chain) {
                    let names: Vec<&str> = queue.iter().map(|q| q.name.as_str()).collect();
                    return Err(AgentError::Data(format!("jobs {names:?} wait for rounds that are not in the database")));
                }
                continue;
            }
            // one phase for the jobs running side by side: their steps summed
            let ids: Vec<usize> = running.keys().copied().collect();
            if ids != shown {
                let names: Vec<&str> = running.values().map(|r| r.q.name.as_str()).collect();
                let total = running.values().map(|r| r.q.total).sum();
                self.observer.begin(&format!("train {}", names.join(" + ")), total);
                shown = ids;
            }
            let steps = running.values().map(|r| r.progress.done.load(Ordering::Relaxed).min(r.q.total)).sum();
            let msg: Vec<String> = running.values().map(|r| r.progress.msg.lock().map(|m| m.clone()).unwrap_or_default()).collect();
            self.observer.advance(steps, &msg.join(" · "));
            match rx.recv_timeout(Duration::from_millis(100)) {
                Ok((id, out)) => {
                    let r = running.remove(&id).expect("a job that was started");
                    match out? {
                        Output::Round(c) => self.store_round(&r, c)?,
                        Output::Baseline(b) => self.store_baseline(&r.q.name, b)?,
                    }
                    done.insert(r.q.name);
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => unreachable!("this thread holds a sender"),
            }
        }
    }

    /// The jobs of `round` (ODIP, and the ablation's up to its stage) not yet stored.
    fn enqueue_round(&mut self, round: &Round, queue: &mut Vec<Queued>, done: &mut BTreeSet<String>) -> Result<()> {
        let mut variants = vec![Variant::Joint];
        if round.stage <= self.preset.ablation_stages {
            variants.extend([Variant::UdoOnly, Variant::MoaOnly]);
        }
        for variant in variants {
            let name = self.round_name(variant, round);
            if self.db.result::<RoundResult>(&name)?.is_some() {
                done.insert(name);
                continue;
            }
            let after = self.previous_round(round).map(|pr| self.round_name(variant, &pr)).filter(|_| variant != Variant::MoaOnly);
            queue.push(Queued { job: Job::Round(variant, round.clone()), name, after, total: self.preset.convergence.max_steps as u64 });
        }
        Ok(())
    }

    /// The preset's baselines (conventional and few-shot detectors fine-tuned on fully
    /// annotated images) not yet stored.
    fn enqueue_baselines(&mut self, queue: &mut Vec<Queued>, done: &mut BTreeSet<String>) -> Result<()> {
        let b = self.preset.baselines.clone();
        let jobs = b.conventional.iter().map(|&n| ("conventional", n)).chain(b.fsod.iter().map(|&n| ("fsod", n)));
        for (kind, n) in jobs.filter(|&(_, n)| n > 0) {
            let name = format!("baseline/{kind}/{n:05}");
            if self.db.result::<BaselineResult>(&name)?.is_some() {
                done.insert(name);
                continue;
            }
            let total = b.steps_for(n, baseline_batch(kind)) as u64;
            queue.push(Queued { job: Job::Baseline(kind, n), name, after: None, total });
        }
        Ok(())
    }

    /// A finished round: pseudo-label quality against the evaluation-only truth, then
    /// its model, pseudo-labels and result in one transaction.
    fn store_round(&mut self, r: &Running, c: Computed) -> Result<()> {
        let (Job::Round(variant, round), Some(gors)) = (&r.q.job, &r.gors) else {
            return Err(AgentError::Data(format!("{}: not a round", r.q.name)));
        };
        let (variant, name) = (*variant, &r.q.name);
        let mut quality = PseudoQuality::default();
        for (id, labels) in &c.pseudo {
            let g = gors.iter().find(|g| g.id == *id).expect("pseudo-labels are of these GORs");
            if let Some(t) = self.db.udo_truth(*id)? {
                let truth: Vec<InstanceTruth> = serde_json::from_str(&t).map_err(|e| AgentError::Data(format!("truth of GOR {id}: {e}")))?;
                quality.add(PseudoQuality::of(labels, &truth, g.category));
            }
        }
        if c.no_data {
            self.log(serde_json::json!({"event": "no_training_data", "round": name}));
        }
        let result = RoundResult {
            variant,
            label: round.label(&self.preset),
            stage: round.stage,
            categories: self.preset.categories[..round.known].to_vec(),
            udo_images: if variant != Variant::MoaOnly { gors.len() } else { 0 },
            moa_images: if variant != Variant::UdoOnly { gors.len() } else { 0 },
            pseudo_cutoff: c.cutoff,
            pseudo: quality,
            pseudo_precision: quality.precision(),
            pseudo_recall: quality.recall(),
            train: c.train,
            ycb2d: c.ycb2d,
            dense: c.dense,
            seconds: r.t0.elapsed().as_secs_f64(),
        };
        let pseudo_json: Vec<(i64, String)> = c.pseudo.iter().map(|(id, d)| (*id, serde_json::to_string(&det_rows(d)).unwrap_or_default())).collect();
        self.db.finish_round(name, &c.model.to_safetensors()?, &pseudo_json, &result)?;
        self.log(serde_json::json!({"event": "round", "name": name, "ycb2d_ap": result.ycb2d.summary.ap, "dense_ap": result.dense.summary.ap,
            "ycb2d_ap50": result.ycb2d.summary.ap50, "dense_ap50": result.dense.summary.ap50, "pseudo_cutoff": result.pseudo_cutoff, "pseudo_precision": result.pseudo_precision,
            "pseudo_recall": result.pseudo_recall, "train_steps": result.train.steps, "converged": result.train.converged, "seconds": result.seconds}));
        Ok(())
    }

    fn store_baseline(&mut self, name: &str, r: BaselineResult) -> Result<()> {
        self.db.put_result(name, &r)?;
        self.log(serde_json::json!({"event": "baseline", "name": name, "ycb2d_ap": r.ycb2d.summary.ap, "dense_ap": r.dense.summary.ap, "seconds": r.seconds}));
        Ok(())
    }

    /// Every stored round result of `variant`, in round order.
    pub fn round_results(&self, variant: Variant) -> Result<Vec<RoundResult>> {
        let mut v = Vec::new();
        for r in self.preset.rounds() {
            if let Some(x) = self.db.result::<RoundResult>(&self.round_name(variant, &r))? {
                v.push(x);
            }
        }
        Ok(v)
    }

    /// Wall seconds the finished invocations of `run` spent, summed (`None` before one finished).
    pub fn run_seconds(&self) -> Result<Option<f64>> {
        self.db.result("run/seconds")
    }

    /// Every stored baseline result.
    pub fn baseline_results(&self) -> Result<Vec<BaselineResult>> {
        self.db
            .results_with_prefix("baseline/")?
            .into_iter()
            .map(|(n, v)| serde_json::from_value(v).map_err(|e| AgentError::Data(format!("{n}: {e}"))))
            .collect()
    }

    /// The held-out test sets `(ycb2d, dense-ycb2d)` (generated on first use).
    pub fn tests(&mut self) -> Result<(&ImageSet, &ImageSet)> {
        self.test_sets()?;
        let t = self.tests.as_deref().expect("loaded above");
        Ok((&t.0, &t.1))
    }
}

/// What one variant's round computed, before it is scored against the truth and stored.
struct Computed {
    pseudo: Vec<(i64, Vec<Detection>)>,
    cutoff: f32,
    model: FewShotModel,
    train: TrainSummary,
    ycb2d: TestScore,
    dense: TestScore,
    no_data: bool,
}

/// A training job of the run.
#[derive(Clone, Debug)]
enum Job {
    /// One round of one variant.
    Round(Variant, Round),
    /// A baseline: `"conventional"` or `"fsod"` fine-tuned on this many annotated images.
    Baseline(&'static str, usize),
}

/// A job waiting for a lane: its database name, the stored job it continues, and its
/// training steps at most (for the progress bar).
struct Queued {
    job: Job,
    name: String,
    after: Option<String>,
    total: u64,
}

/// A job on a lane, with the GORs it trains on (its pseudo-labels are scored against them).
struct Running {
    q: Queued,
    progress: Arc<Progress>,
    gors: Option<Arc<Vec<GorEntry>>>,
    t0: Instant,
}

/// What a job hands back to the scheduler. A round's result is much larger than a
/// baseline's; both are moved once, so boxing one would only add an allocation.
#[allow(clippy::large_enum_variant)]
enum Output {
    Round(Computed),
    Baseline(BaselineResult),
}

/// A job's work, run on a lane.
type Work = Box<dyn FnOnce(&mut Lane) -> Result<Output> + Send>;
/// The last GOR list read and its key, reused while consecutive jobs ask for the same one.
type GorCache = ((usize, usize), Arc<Vec<GorEntry>>);

/// Images a step of a baseline: one episode (few-shot) or two images (conventional).
fn baseline_batch(kind: &str) -> usize {
    if kind == "fsod" {
        1
    } else {
        2
    }
}

/// One baseline: `f_0`'s trunk (conventional head) or `f_0` itself (few-shot) fine-tuned
/// on `set`, scored on both test sets. Reads no database.
#[allow(clippy::too_many_arguments)]
fn compute_baseline(
    p: &Preset,
    kind: &'static str,
    n: usize,
    name: &str,
    set: &ImageSet,
    f0: &FewShotModel,
    tests: &(ImageSet, ImageSet),
    obs: &mut dyn Observer,
) -> Result<BaselineResult> {
    let t0 = Instant::now();
    let b = &p.baselines;
    let seed = mix(&[p.seed, 0xba5e, n as u64, (kind == "fsod") as u64]);
    let steps = b.steps_for(n, baseline_batch(kind));
    let tc = TrainConfig { model: p.detector.clone(), steps, lr: b.lr, shots: p.shots, seed, positive_episodes: p.positive_episodes, ..Default::default() };
    obs.begin(&format!("train {name}"), steps as u64);
    let mut prog = |s: usize, l: f32| obs.advance(s as u64 + 1, &format!("loss {l:.3}"));
    let (ty, td) = tests;
    let (ycb2d, dense) = if kind == "conventional" {
        let ids: Vec<u32> = p.categories.iter().map(|c| c.coco_id()).collect();
        let m = ConventionalModel::new(&p.detector, &ids, seed)?;
        m.init_trunk_from(f0)?;
        fine_tune_conventional(&m, &tc, set, &mut prog)?;
        score_both(&m, ty, td, &p.categories, None, p.sheet_images)?
    } else {
        let m = f0.try_clone()?;
        continue_fsod_with(&m, &tc, set, &mut prog)?;
        let sup = SupportSet::sample(set, p.shots, p.detector.support_size, tc.min_support_px, seed);
        score_both(&m, ty, td, &p.categories, Some(&sup), p.sheet_images)?
    };
    obs.end();
    Ok(BaselineResult { kind: kind.into(), images: n, steps, seconds: t0.elapsed().as_secs_f64(), ycb2d, dense })
}

/// The body of a round (Algorithm 1's loop after the GORs): pseudo-labels of every UDO
/// image by `prev` with `k` supports of its category, `f_0` copied, joint fine-tuning
/// until convergence, `L` MOA steps at `η`, evaluation with the robot's supports. Reads
/// no database and no ground truth.
#[allow(clippy::too_many_arguments)]
fn compute_round(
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
    let mut rng = ChaCha8Rng::seed_from_u64(mix(&[p.seed, 0x5a, round.stage as u64, round.known as u64, variant as u64]));
    let mut pseudo: Vec<(i64, Vec<Detection>)> = Vec::new();
    let mut cutoff = 0.0;
    if variant != Variant::MoaOnly {
        obs.begin(&format!("pseudo-label {name}"), gors.len() as u64);
        // supports drawn in order (deterministic), detection on two threads
        let jobs: Vec<(usize, Vec<RgbImage>)> = (0..gors.len()).map(|i| (i, sample_supports(gors, gors[i].category, p.shots, &mut rng))).collect();
        // no model pseudo-labels when the pick box is a UDO image's only label: no cutoff
        let model_labels = !matches!(p.pseudo.pick_boxes, PickBoxes::Only | PickBoxes::Positive);
        cutoff = match p.pseudo.cutoff {
            _ if !model_labels => 0.0,
            Cutoff::Fixed(s) => s,
            Cutoff::OneShotRelative { fraction, floor } => {
                // the MOA images' supports: a stream of their own, so the UDO passes keep theirs
                let mut mrng = ChaCha8Rng::seed_from_u64(mix(&[p.seed, 0x0a5, round.stage as u64, round.known as u64, variant as u64]));
                let moa: Vec<(usize, Vec<RgbImage>)> = (0..gors.len()).map(|i| (i, sample_supports(gors, gors[i].category, p.shots, &mut mrng))).collect();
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
    let set = training_set(gors, &pseudo, with_udo, with_moa, p.pseudo.pick_boxes == PickBoxes::Positive);
    let support_pool = SupportSet {
        by_category: known.iter().map(|c| (c.coco_id(), gors.iter().filter(|g| g.category == *c).flat_map(|g| g.supports.clone()).collect())).collect(),
    };
    let model = f0.try_clone()?;
    let c = p.convergence.clone();
    let mut train = TrainSummary::default();
    let t_train = Instant::now();
    let no_data = set.coco.annotations.is_empty();
    if !no_data {
        let tc = TrainConfig {
            model: p.detector.clone(),
            steps: c.max_steps,
            lr: c.lr,
            warmup: c.warmup,
            shots: p.shots,
            seed: mix(&[p.seed, 0x7a, round.stage as u64, round.known as u64, variant as u64]),
            positive_episodes: p.positive_episodes,
            mix_halves: p.mix_halves,
            ..Default::default()
        };
        let (mut sum, mut n, mut prev_mean) = (0f64, 0usize, f64::INFINITY);
        let mut converged = false;
        obs.begin(&format!("train {name}"), c.max_steps as u64);
        let mut last_window = f32::NAN;
        let r = fine_tune_fsod(&model, &tc, &set, Some(&support_pool), &mut |s, l| {
            obs.advance(s as u64 + 1, &format!("loss {l:.3}"));
            sum += l as f64;
            n += 1;
            if n == c.window {
                let mean = sum / n as f64;
                last_window = mean as f32;
                let stop = s + 1 >= c.min_steps && mean > prev_mean * (1.0 - c.min_rel_drop);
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
            let moa = training_set(gors, &[], false, true, false);
            let tm = TrainConfig {
                model: p.detector.clone(),
                steps: p.moa_steps,
                lr: p.moa_lr,
                warmup: 0,
                cosine: false,
                shots: p.shots,
                seed: tc.seed ^ 0x30a,
                positive_episodes: p.positive_episodes,
                ..Default::default()
            };
            let rm = fine_tune_fsod(&model, &tm, &moa, Some(&support_pool), &mut |_, _| true)?;
            train.moa_steps = rm.losses.len();
        }
    }
    train.seconds = t_train.elapsed().as_secs_f64();
    // evaluation with k of the robot's supports a category
    // drawn from a stream of the round alone: every variant of a round is scored with the
    // same supports (when they hold the same GORs)
    let mut erng = ChaCha8Rng::seed_from_u64(mix(&[p.seed, 0xe7a1, round.stage as u64, round.known as u64]));
    let eval_supports = SupportSet { by_category: known.iter().map(|&c| (c.coco_id(), sample_supports(gors, c, p.shots, &mut erng))).collect() };
    obs.begin(&format!("evaluate {name}"), 1);
    let (ycb2d, dense) = score_both(&model, &tests.0, &tests.1, &known, Some(&eval_supports), p.sheet_images)?;
    obs.end();
    Ok(Computed { pseudo, cutoff, model, train, ycb2d, dense, no_data })
}

/// `k` supports of `category` drawn from the robot's close-ups in `gors`.
fn sample_supports(gors: &[GorEntry], category: Category, k: usize, rng: &mut ChaCha8Rng) -> Vec<RgbImage> {
    let views: Vec<&RgbImage> = gors.iter().filter(|g| g.category == category).flat_map(|g| g.supports.iter()).collect();
    views.choose_multiple(rng, k.min(views.len())).map(|v| (*v).clone()).collect()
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

/// Scores on both test sets at once (one thread each).
fn score_both(
    model: &(dyn crate::detect::BoxPredictor + Sync),
    ycb2d: &ImageSet,
    dense: &ImageSet,
    categories: &[Category],
    supports: Option<&SupportSet>,
    sample: usize,
) -> Result<(TestScore, TestScore)> {
    let (a, b) = std::thread::scope(|s| {
        let h = s.spawn(|| score(model, dense, categories, supports, sample));
        let a = score(model, ycb2d, categories, supports, sample);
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
/// negative of its category ([`PickBoxes::Positive`]).
pub fn training_set(gors: &[GorEntry], pseudo: &[(i64, Vec<Detection>)], with_udo: bool, with_moa: bool, ignore_rest_of_udo: bool) -> ImageSet {
    let by_id: BTreeMap<i64, &Vec<Detection>> = pseudo.iter().map(|(i, d)| (*i, d)).collect();
    let mut coco = CocoDataset::default();
    let mut images = Vec::new();
    let mut cats: Vec<Category> = gors.iter().map(|g| g.category).collect();
    cats.sort();
    cats.dedup();
    coco.categories = cats.iter().map(|c| CocoCategory { id: c.coco_id(), name: c.name().into(), supercategory: "novel".into() }).collect();
    let ann = |coco: &mut CocoDataset, image_id: u64, category_id: u32, b: [f32; 4], ignore: u8| {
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
        });
    };
    for g in gors {
        if with_udo {
            let id = 2 * g.id as u64;
            coco.images.push(CocoImage { id, file_name: format!("udo/{}.png", g.id), width: g.udo.width, height: g.udo.height });
            images.push(g.udo.clone());
            let labels = by_id.get(&g.id).map(|v| v.as_slice()).unwrap_or(&[]);
            if ignore_rest_of_udo && !labels.is_empty() {
                ann(&mut coco, id, g.category.coco_id(), [0.0, 0.0, g.udo.width as f32, g.udo.height as f32], 1);
            }
            for d in labels {
                ann(&mut coco, id, g.category.coco_id(), d.bbox, 0);
            }
        }
        if with_moa {
            let id = 2 * g.id as u64 + 1;
            coco.images.push(CocoImage { id, file_name: format!("moa/{}.png", g.id), width: g.moa.width, height: g.moa.height });
            images.push(g.moa.clone());
            ann(&mut coco, id, g.category.coco_id(), g.one_shot.to_xyxy(), 0);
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
        let plain = training_set(&gors, &pseudo, true, true, false);
        let anns = |s: &ImageSet, image: u64| s.coco.annotations.iter().filter(|a| a.image_id == image).map(|a| (a.bbox, a.ignore)).collect::<Vec<_>>();
        assert_eq!(anns(&plain, 2), vec![([1.0, 2.0, 10.0, 10.0], 0)]);
        let ignoring = training_set(&gors, &pseudo, true, true, true);
        assert_eq!(anns(&ignoring, 2), vec![([0.0, 0.0, 40.0, 30.0], 1), ([1.0, 2.0, 10.0, 10.0], 0)]);
        assert!(anns(&ignoring, 4).is_empty());
        // MOA images keep their one-shot box alone
        assert_eq!(anns(&ignoring, 3), vec![([1.0, 2.0, 10.0, 10.0], 0)]);
    }
}
