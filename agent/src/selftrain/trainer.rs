//! [`SelfTrainer`]: Algorithm 1 of the paper, with its baselines and ablation — the
//! scheduler. It collects each stage's GORs in the cell, queues the jobs
//! ([`super::jobs`]: rounds of each variant, baselines) on training lanes side by side,
//! draws their summed progress, and stores each job's result as it finishes. It is one
//! file over 500 lines because the run's state machine (collect, queue, start, store,
//! resume) reads best in one place; the jobs themselves are elsewhere.
use odip_env::cell::InstanceTruth;
use odip_env::dataset::DatasetKind;
use odip_env::{Category, Cell, CellConfig};
use std::collections::BTreeMap;
use std::collections::BTreeSet;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use super::db::{Database, GorEntry, GorRow};
use super::gor::collect_keyed;
use super::jobs::{compute_baseline, compute_round, det_rows, Baseline, Computed};
use super::observer::Observer;
use super::preset::{Preset, Pretrained, Round};
use super::pseudo::PseudoQuality;
use super::remote::{self, Executor, Remote};
use super::results::{BaselineResult, RoundResult, Variant};
use super::testsets::{dataset, first, restrict};
use crate::detect::{continue_fsod_with, FewShotModel, ImageSet, TrainConfig};
use crate::error::{AgentError, Result};
use crate::grasp::{GraspPolicy, RetryRule};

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
    fn begin(&mut self, _phase: &str, _total: u64) {
        self.training = false;
    }
    fn begin_training(&mut self, _phase: &str, _steps: u64) {
        self.training = true;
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
    /// Where the training jobs run when not on this process's lanes.
    remote: Option<Arc<Remote>>,
    /// The executor collects the GORs too.
    remote_gors: bool,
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
        Ok(SelfTrainer {
            preset,
            out,
            db,
            policy,
            observer,
            cell: None,
            f0: None,
            tests: None,
            threads: 2,
            record_truth: true,
            did_work: false,
            remote: None,
            remote_gors: false,
        })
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

    /// Runs every training job (rounds, baselines) on `executor` instead of this
    /// process's lanes; `threads` is then how many run at once. Results are stored here.
    /// The results are the same bits (on the same CPU type).
    /// With `gors`, the GORs too are collected by the executor ([`Executor::collect`],
    /// cells of its own running the same built-in policy; stored here in key order):
    /// only for a built-in policy that needs no file (`learned` with the shipped model).
    pub fn set_executor(&mut self, executor: Arc<dyn Executor>, gors: bool) {
        self.remote = Some(Arc::new(Remote::new(executor)));
        self.remote_gors = gors;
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
                            self.observer.begin_training("pretrain f0", steps as u64);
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
        let phase = format!("gor stage {}", round.stage);
        self.observer.begin(&phase, missing as u64);
        let keys: Vec<(usize, Category, usize)> = todo.iter().flat_map(|&(ci, c, have)| (have..n).map(move |idx| (ci, c, idx))).collect();
        match self.remote.clone().filter(|_| self.remote_gors) {
            // on the executor's cells, all at once; stored in key order, as below
            Some(rem) => {
                let headers =
                    keys.iter().map(|&(ci, _, idx)| remote::gor_header(&self.preset, self.policy.name(), round.stage, ci, idx)).collect::<Result<Vec<_>>>()?;
                let gors = rem.collect(&headers)?;
                for (done, (&(_, category, idx), bytes)) in keys.iter().zip(gors).enumerate() {
                    let mut row = remote::decode_gor(&bytes)?;
                    if !self.record_truth {
                        row.truth_json = None;
                    }
                    self.store_gor(round.stage, category, idx, row, done as u64 + 1)?;
                }
            }
            None => {
                if self.cell.is_none() {
                    self.cell = Some(Cell::new(CellConfig::default())?);
                }
                for (done, &(ci, category, idx)) in keys.iter().enumerate() {
                    let cell = self.cell.as_mut().expect("opened above");
                    let g = collect_keyed(cell, self.policy.as_mut(), &self.preset, round.stage, ci, idx)?;
                    let row = GorRow::new(g, self.record_truth)?;
                    self.store_gor(round.stage, category, idx, row, done as u64 + 1)?;
                }
            }
        }
        self.observer.end();
        Ok(())
    }

    /// Stores one GOR (one transaction) and logs it; `done` GORs of the phase so far.
    fn store_gor(&mut self, stage: usize, category: Category, idx: usize, row: GorRow, done: u64) -> Result<()> {
        let id = self.db.insert_gor(stage, category, idx, &row)?;
        self.observer.advance(done, category.name());
        let rec = serde_json::json!({"event": "gor", "id": id, "stage": stage, "category": category.name(), "idx": idx,
            "seed": row.seed, "attempts": row.attempts, "resets": row.resets, "policy": self.policy.name(), "one_shot_iou": row.one_shot_iou, "pick_iou": row.pick_iou});
        self.log(rec);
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
        // a remote executor's inputs shared by many jobs, encoded once
        let mut shared: Option<Shared> = None;
        let mut gors_bytes: Option<((usize, usize), Bytes)> = None;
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
                        // (its stored bytes: decoded here for a lane, shipped as they are to an executor)
                        let prev = match (&q.after, variant) {
                            (Some(pn), Variant::Joint | Variant::UdoOnly) => {
                                let bytes =
                                    self.db.model(pn)?.ok_or_else(|| AgentError::Data(format!("round {name}: the database lacks the model of {pn}")))?;
                                Some((pn.clone(), bytes))
                            }
                            _ => None,
                        };
                        let name = name.clone();
                        match self.remote.clone() {
                            None => {
                                let prev = prev.map(|(_, bytes)| FewShotModel::from_safetensors(&p.detector, &bytes)).transpose()?;
                                Box::new(move |lane: &mut Lane| {
                                    compute_round(&p, variant, &round, &name, &g, prev.as_ref().unwrap_or(&f0), &f0, &tests, lane).map(Output::Round)
                                })
                            }
                            Some(rem) => {
                                let (f0b, testsb) = shared_inputs(&mut shared, &f0, &tests)?;
                                let gb = match &gors_bytes {
                                    Some((key, b)) if *key == (round.stage, round.known) => b.clone(),
                                    _ => Arc::new(super::wire::encode_gors(&g)),
                                };
                                gors_bytes = Some(((round.stage, round.known), gb.clone()));
                                let mut inputs = vec![("f0".to_string(), f0b), ("tests".to_string(), testsb), (remote::gors_key(&round), gb)];
                                let prev_key = prev.map(|(pn, bytes)| {
                                    inputs.push((remote::model_key(&pn), Arc::new(bytes)));
                                    remote::model_key(&pn)
                                });
                                let header = remote::round_header(&p, variant, &round, &name, prev_key.as_deref())?;
                                Box::new(move |_: &mut Lane| {
                                    rem.call(&name, &header, &inputs).and_then(|out| remote::decode_round(&out, &p)).map(Output::Round)
                                })
                            }
                        }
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
                        match self.remote.clone() {
                            None => Box::new(move |lane: &mut Lane| compute_baseline(&p, kind, n, &name, &set, &f0, &tests, lane).map(Output::Baseline)),
                            Some(rem) => {
                                let (f0b, testsb) = shared_inputs(&mut shared, &f0, &tests)?;
                                let inputs = vec![
                                    ("f0".to_string(), f0b),
                                    ("tests".to_string(), testsb),
                                    (remote::finetune_key(n), Arc::new(super::wire::encode_image_set(&set)?)),
                                ];
                                let header = remote::baseline_header(&p, kind, n, &name)?;
                                Box::new(move |_: &mut Lane| {
                                    rem.call(&name, &header, &inputs).and_then(|out| remote::decode_baseline(&out)).map(Output::Baseline)
                                })
                            }
                        }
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
                self.observer.begin_training(&format!("train {}", names.join(" + ")), total);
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
            // the round's training images: its GORs' UDO and/or MOA images (for the progress total)
            let parts = if variant == Variant::Joint { 2 } else { 1 };
            let images = self.preset.gors_per_category * round.known * round.stage * parts;
            let total = self.preset.convergence.budget(images) as u64;
            queue.push(Queued { job: Job::Round(variant, round.clone()), name, after, total });
        }
        Ok(())
    }

    /// The preset's baselines (conventional and few-shot detectors fine-tuned on fully
    /// annotated images) not yet stored.
    fn enqueue_baselines(&mut self, queue: &mut Vec<Queued>, done: &mut BTreeSet<String>) -> Result<()> {
        let b = self.preset.baselines.clone();
        let jobs = b.conventional.iter().map(|&n| (Baseline::Conventional, n)).chain(b.fsod.iter().map(|&n| (Baseline::FewShot, n)));
        for (kind, n) in jobs.filter(|&(_, n)| n > 0) {
            let name = format!("baseline/{}/{n:05}", kind.name());
            if self.db.result::<BaselineResult>(&name)?.is_some() {
                done.insert(name);
                continue;
            }
            let total = b.steps_for(n, kind.batch()) as u64;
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
            "ycb2d_ap50": result.ycb2d.summary.ap50, "dense_ap50": result.dense.summary.ap50, "ycb2d_draw_ap": result.ycb2d.draw_ap, "dense_draw_ap": result.dense.draw_ap, "pseudo_cutoff": result.pseudo_cutoff, "pseudo_precision": result.pseudo_precision,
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

/// A training job of the run.
#[derive(Clone, Debug)]
enum Job {
    /// One round of one variant.
    Round(Variant, Round),
    /// A baseline fine-tuned on this many annotated images.
    Baseline(Baseline, usize),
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

/// A remote job's input bytes.
type Bytes = Arc<Vec<u8>>;
/// `f_0` and the test sets, encoded for a remote executor.
type Shared = (Bytes, Bytes);

/// `f_0` and the test sets encoded for a remote executor (once a run).
fn shared_inputs(shared: &mut Option<Shared>, f0: &FewShotModel, tests: &(ImageSet, ImageSet)) -> Result<Shared> {
    if shared.is_none() {
        *shared = Some((Arc::new(f0.to_safetensors()?), Arc::new(remote::encode_tests(tests)?)));
    }
    Ok(shared.clone().expect("set above"))
}

/// A job's work, run on a lane.
type Work = Box<dyn FnOnce(&mut Lane) -> Result<Output> + Send>;
/// The last GOR list read and its key, reused while consecutive jobs ask for the same one.
type GorCache = ((usize, usize), Arc<Vec<GorEntry>>);
