//! Training jobs that run in another process or on another machine (`odip.run(...,
//! executor="ray")`). The scheduler ([`super::SelfTrainer`]) stays where the database
//! is; each job it would run on a lane goes to an [`Executor`] instead, as a JSON
//! header and named inputs, and comes back as bytes. [`run_job`] is what the other side
//! runs: the same [`super::jobs`] functions on the same inputs, so a run gives the same
//! bits wherever its jobs ran (on the same CPU type).
//!
//! Inputs are named by what they hold (`f0`, `tests`, `gors/STAGE/KNOWN`,
//! `model/NAME`, `finetune/N`): a name holds the same bytes for every job of a run, so
//! an executor ships each once ([`Remote`] passes the bytes only until a call that
//! had them returned).
use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};

use super::db::GorRow;
use super::jobs::{compute_baseline, compute_round, Baseline, Computed};
use super::observer::Quiet;
use super::preset::{Preset, Round};
use super::results::{BaselineResult, TrainSummary, Variant};
use super::testsets::TestScore;
use super::wire::{decode_gors, decode_image_set, Reader, Writer};
use crate::detect::FewShotModel;
use crate::error::{AgentError, Result};

/// The version of the header and output encoding; [`run_job`] refuses any other.
pub const WIRE_VERSION: u32 = 1;

/// Where a run's training jobs execute when not on its own lanes.
pub trait Executor: Send + Sync {
    /// Runs job `name` and returns the bytes [`run_job`] returns for `header` and the
    /// inputs. `inputs` names every input the job reads; the bytes of a name are given
    /// (`Some`) until a call that had them has returned, `None` after: the executor keeps
    /// what it was given. Called from several threads at once.
    fn execute(&self, name: &str, header: &str, inputs: &[(String, Option<Arc<Vec<u8>>>)]) -> Result<Vec<u8>>;

    /// Collects one GOR per header, each what a [`GorWorker`] returns for it, in order.
    /// Used only when the run was told to collect remotely
    /// ([`super::SelfTrainer::set_executor`]); the default refuses.
    fn collect(&self, headers: &[String]) -> Result<Vec<Vec<u8>>> {
        Err(AgentError::Data(format!("this executor collects no GORs ({} asked)", headers.len())))
    }
}

/// An [`Executor`] with the names it already holds.
pub(super) struct Remote {
    exec: Arc<dyn Executor>,
    held: Mutex<BTreeSet<String>>,
}

impl Remote {
    pub(super) fn new(exec: Arc<dyn Executor>) -> Self {
        Remote { exec, held: Mutex::new(BTreeSet::new()) }
    }

    /// Collects GORs remotely, one a header, checking that each came back.
    pub(super) fn collect(&self, headers: &[String]) -> Result<Vec<Vec<u8>>> {
        let out = self.exec.collect(headers)?;
        if out.len() != headers.len() {
            return Err(AgentError::Data(format!("the executor returned {} GORs for {} asked", out.len(), headers.len())));
        }
        Ok(out)
    }

    /// Runs one job remotely, shipping the inputs the executor does not hold yet.
    pub(super) fn call(&self, name: &str, header: &str, inputs: &[(String, Arc<Vec<u8>>)]) -> Result<Vec<u8>> {
        let held = self.held.lock().map(|h| h.clone()).unwrap_or_default();
        let list: Vec<(String, Option<Arc<Vec<u8>>>)> = inputs.iter().map(|(k, v)| (k.clone(), (!held.contains(k)).then(|| v.clone()))).collect();
        let out = self.exec.execute(name, header, &list)?;
        if let Ok(mut h) = self.held.lock() {
            h.extend(inputs.iter().map(|(k, _)| k.clone()));
        }
        Ok(out)
    }
}

/// The header of a round job; `prev`: the input holding the model it continues.
pub(super) fn round_header(p: &Preset, variant: Variant, round: &Round, name: &str, prev: Option<&str>) -> Result<String> {
    let job = serde_json::json!({"round": {"variant": variant, "stage": round.stage, "known": round.known, "new": round.new, "prev": prev}});
    header(p, name, job)
}

/// The header of a baseline job.
pub(super) fn baseline_header(p: &Preset, kind: Baseline, images: usize, name: &str) -> Result<String> {
    header(p, name, serde_json::json!({"baseline": {"kind": kind.name(), "images": images}}))
}

fn header(p: &Preset, name: &str, job: serde_json::Value) -> Result<String> {
    serde_json::to_string(&serde_json::json!({"version": WIRE_VERSION, "name": name, "preset": p, "job": job})).map_err(|e| AgentError::Data(e.to_string()))
}

/// The input names of a job (see the module docs).
pub(super) fn gors_key(round: &Round) -> String {
    format!("gors/{}/{}", round.stage, round.known)
}
pub(super) fn model_key(name: &str) -> String {
    format!("model/{name}")
}
pub(super) fn finetune_key(images: usize) -> String {
    format!("finetune/{images}")
}

/// Runs the job of `header` on `inputs` (the executor's side) and returns its output
/// bytes, which the scheduler decodes. Runs candle on the calling thread's pool.
pub fn run_job(header: &str, inputs: &BTreeMap<String, Vec<u8>>) -> Result<Vec<u8>> {
    let bad = |what: String| AgentError::Data(format!("remote job: {what}"));
    let h: serde_json::Value = serde_json::from_str(header).map_err(|e| bad(format!("header: {e}")))?;
    let version = h["version"].as_u64().unwrap_or(0);
    if version != WIRE_VERSION as u64 {
        return Err(bad(format!("header version {version}, this odip reads {WIRE_VERSION}")));
    }
    let p: Preset = serde_json::from_value(h["preset"].clone()).map_err(|e| bad(format!("preset: {e}")))?;
    let name = h["name"].as_str().unwrap_or("job").to_string();
    let input = |k: &str| inputs.get(k).ok_or_else(|| bad(format!("{name}: input {k:?} missing (have {:?})", inputs.keys().collect::<Vec<_>>())));
    let f0 = FewShotModel::from_safetensors(&p.detector, input("f0")?)?;
    let tests = {
        let mut r = Reader::new(input("tests")?, "test-set bytes");
        let y = decode_image_set(r.bytes()?)?;
        let d = decode_image_set(r.bytes()?)?;
        r.finish()?;
        (y, d)
    };
    let mut quiet = Quiet;
    let job = &h["job"];
    if let Some(j) = job.get("round") {
        let variant: Variant = serde_json::from_value(j["variant"].clone()).map_err(|e| bad(format!("variant: {e}")))?;
        let new: Vec<usize> = serde_json::from_value(j["new"].clone()).map_err(|e| bad(format!("new: {e}")))?;
        let round = Round { stage: j["stage"].as_u64().unwrap_or(0) as usize, known: j["known"].as_u64().unwrap_or(0) as usize, new };
        if round.known == 0 || round.known > p.categories.len() {
            return Err(bad(format!("{name}: known = {} categories of {}", round.known, p.categories.len())));
        }
        let gors = decode_gors(input(&gors_key(&round))?)?;
        let prev = j["prev"].as_str().map(|k| input(k).and_then(|b| FewShotModel::from_safetensors(&p.detector, b))).transpose()?;
        let c = compute_round(&p, variant, &round, &name, &gors, prev.as_ref().unwrap_or(&f0), &f0, &tests, &mut quiet)?;
        encode_round(&c)
    } else if let Some(j) = job.get("baseline") {
        let kind = match j["kind"].as_str() {
            Some("fsod") => Baseline::FewShot,
            Some("conventional") => Baseline::Conventional,
            other => return Err(bad(format!("{name}: baseline kind {other:?}"))),
        };
        let n = j["images"].as_u64().unwrap_or(0) as usize;
        let set = decode_image_set(input(&finetune_key(n))?)?;
        let r = compute_baseline(&p, kind, n, &name, &set, &f0, &tests, &mut quiet)?;
        let mut w = Writer::default();
        w.u8(2);
        w.str(&serde_json::to_string(&r).map_err(|e| AgentError::Data(e.to_string()))?);
        Ok(w.buf)
    } else {
        Err(bad(format!("{name}: neither a round nor a baseline")))
    }
}

/// The two test sets as one input.
pub(super) fn encode_tests(tests: &(crate::detect::ImageSet, crate::detect::ImageSet)) -> Result<Vec<u8>> {
    let mut w = Writer::default();
    w.bytes(&super::wire::encode_image_set(&tests.0)?);
    w.bytes(&super::wire::encode_image_set(&tests.1)?);
    Ok(w.buf)
}

fn encode_round(c: &Computed) -> Result<Vec<u8>> {
    let mut w = Writer::default();
    w.u8(1);
    w.u64(c.pseudo.len() as u64);
    for (id, d) in &c.pseudo {
        w.i64(*id);
        w.detections(d);
    }
    w.f32(c.cutoff);
    w.bytes(&c.model.to_safetensors()?);
    let t = &c.train;
    w.u64(t.steps as u64);
    w.u8(t.converged as u8);
    w.f32(t.first_loss);
    w.f32(t.last_window_loss);
    w.u64(t.moa_steps as u64);
    w.f64(t.seconds);
    for s in [&c.ycb2d, &c.dense] {
        w.str(&serde_json::to_string(s).map_err(|e| AgentError::Data(e.to_string()))?);
    }
    w.u8(c.no_data as u8);
    Ok(w.buf)
}

/// A round job's output, as [`compute_round`] returned it.
pub(super) fn decode_round(bytes: &[u8], p: &Preset) -> Result<Computed> {
    let mut r = Reader::new(bytes, "round output");
    if r.u8()? != 1 {
        return Err(AgentError::Data("round output: not a round's".into()));
    }
    let n = r.count()?;
    let pseudo = (0..n).map(|_| Ok((r.i64()?, r.detections()?))).collect::<Result<Vec<_>>>()?;
    let cutoff = r.f32()?;
    let model = FewShotModel::from_safetensors(&p.detector, r.bytes()?)?;
    let train =
        TrainSummary { steps: r.count()?, converged: r.u8()? == 1, first_loss: r.f32()?, last_window_loss: r.f32()?, moa_steps: r.count()?, seconds: r.f64()? };
    let mut score = || -> Result<TestScore> { serde_json::from_str(r.str()?).map_err(|e| AgentError::Data(format!("round output: {e}"))) };
    let (ycb2d, dense) = (score()?, score()?);
    let no_data = r.u8()? == 1;
    r.finish()?;
    Ok(Computed { pseudo, cutoff, model, train, ycb2d, dense, no_data })
}

/// A baseline job's output.
pub(super) fn decode_baseline(bytes: &[u8]) -> Result<BaselineResult> {
    let mut r = Reader::new(bytes, "baseline output");
    if r.u8()? != 2 {
        return Err(AgentError::Data("baseline output: not a baseline's".into()));
    }
    let b = serde_json::from_str(r.str()?).map_err(|e| AgentError::Data(format!("baseline output: {e}")))?;
    r.finish()?;
    Ok(b)
}

/// The header of one GOR to collect remotely: the preset (its seed and retry limits),
/// the built-in grasp policy's name, and the GOR's key.
pub(super) fn gor_header(p: &Preset, policy: &str, stage: usize, category_index: usize, idx: usize) -> Result<String> {
    header(
        p,
        &format!("gor/{stage}/{}/{idx}", p.categories[category_index].name()),
        serde_json::json!({"gor": {"policy": policy, "stage": stage, "category": category_index, "idx": idx}}),
    )
}

/// A cell and a built-in grasp policy that collect GORs for remote runs (a Ray actor
/// holds one): [`Self::collect`] gives what the run's own cell gives for the same key.
pub struct GorWorker {
    cell: odip_env::Cell,
    policy: Box<dyn crate::grasp::GraspPolicy>,
    policy_name: String,
    seed: u64,
}

impl GorWorker {
    /// A worker with the default cell and the built-in policy `policy` (the shipped
    /// checkpoint for `learned` / `c2f`), seeded as a run of `seed` seeds it.
    pub fn new(policy: &str, seed: u64) -> Result<Self> {
        let cfg = odip_env::CellConfig::default();
        let p = crate::grasp::builtin(policy, None, &cfg.gripper, seed)?;
        Ok(GorWorker { cell: odip_env::Cell::new(cfg)?, policy: p, policy_name: policy.into(), seed })
    }

    /// Collects the GOR of `header` ([`gor_header`]) and returns it as bytes.
    pub fn collect(&mut self, header: &str) -> Result<Vec<u8>> {
        let bad = |what: String| AgentError::Data(format!("remote GOR: {what}"));
        let h: serde_json::Value = serde_json::from_str(header).map_err(|e| bad(format!("header: {e}")))?;
        if h["version"].as_u64() != Some(WIRE_VERSION as u64) {
            return Err(bad(format!("header version {}, this odip reads {WIRE_VERSION}", h["version"])));
        }
        let p: Preset = serde_json::from_value(h["preset"].clone()).map_err(|e| bad(format!("preset: {e}")))?;
        let j = &h["job"]["gor"];
        let policy = j["policy"].as_str().unwrap_or("");
        if policy != self.policy_name || p.seed != self.seed {
            return Err(bad(format!("this worker runs policy {:?} of seed {}, the GOR asks for {policy:?} of seed {}", self.policy_name, self.seed, p.seed)));
        }
        let key = |k: &str| j[k].as_u64().map(|v| v as usize).ok_or_else(|| bad(format!("header: no {k}")));
        let g = super::gor::collect_keyed(&mut self.cell, self.policy.as_mut(), &p, key("stage")?, key("category")?, key("idx")?)?;
        let truth = truth_json(&g)?;
        Ok(encode_gor(&g, &truth))
    }
}

/// A GOR's UDO truth as the database's evaluation-only table stores it.
fn truth_json(g: &super::gor::CollectedGor) -> Result<String> {
    serde_json::to_string(&g.udo_truth.instances).map_err(|e| AgentError::Data(e.to_string()))
}

fn encode_gor(g: &super::gor::CollectedGor, truth_json: &str) -> Vec<u8> {
    let mut w = Writer::default();
    w.u8(3);
    let r = &g.record;
    w.image(&r.udo_rgb);
    w.image(&r.moa_rgb);
    w.u64(r.supports.len() as u64);
    for s in &r.supports {
        w.image(s);
    }
    w.pixel_box(&r.one_shot_box);
    w.opt_pixel_box(r.pick_box.as_ref());
    w.u64(g.seed);
    w.u64(g.attempts as u64);
    w.u64(g.resets as u64);
    w.str(truth_json);
    w.opt_f32(g.one_shot_iou);
    w.opt_f32(g.pick_iou);
    w.buf
}

// The constructor lives beside `truth_json`, which the worker's bytes share.
impl GorRow {
    /// The row of a GOR the run's cell collected; the truth kept when `record_truth`.
    pub(super) fn new(g: super::gor::CollectedGor, record_truth: bool) -> Result<Self> {
        let truth_json = if record_truth { Some(truth_json(&g)?) } else { None };
        let r = g.record;
        Ok(GorRow {
            udo: r.udo_rgb,
            moa: r.moa_rgb,
            supports: r.supports,
            one_shot: r.one_shot_box,
            pick: r.pick_box,
            seed: g.seed,
            attempts: g.attempts,
            resets: g.resets,
            truth_json,
            one_shot_iou: g.one_shot_iou,
            pick_iou: g.pick_iou,
        })
    }
}

/// A GOR row from an executor's bytes (the worker's [`encode_gor`]).
pub(super) fn decode_gor(bytes: &[u8]) -> Result<GorRow> {
    let mut r = Reader::new(bytes, "GOR output");
    if r.u8()? != 3 {
        return Err(AgentError::Data("GOR output: not a GOR's".into()));
    }
    let (udo, moa) = (r.image()?, r.image()?);
    let k = r.count()?;
    let supports = (0..k).map(|_| r.image()).collect::<Result<Vec<_>>>()?;
    let one_shot = r.pixel_box()?;
    let pick = r.opt_pixel_box()?;
    let (seed, attempts, resets) = (r.u64()?, r.count()?, r.count()?);
    let truth_json = Some(r.str()?.to_string());
    let (one_shot_iou, pick_iou) = (r.opt_f32()?, r.opt_f32()?);
    r.finish()?;
    Ok(GorRow { udo, moa, supports, one_shot, pick, seed, attempts, resets, truth_json, one_shot_iou, pick_iou })
}
