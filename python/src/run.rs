//! `odip._core.run`: the main job (`odip run`) from Python, with a built-in or a Python
//! grasp policy. The GIL is released while Rust works; it is taken back only to call the
//! policy, to print progress and to check for Ctrl-C.
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use odip_agent::selftrain::{report, Observer, Preset, RunLog, SelfTrainer};
use odip_agent::{AgentError, GraspPolicy};
use odip_env::CellConfig;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::PyString;

use crate::errors::{BindError, OdipError};
use crate::executor::PyExecutor;
use crate::policy::{self, Pending, PyGraspPolicy};

/// How often at most the observer takes the GIL between phases (Ctrl-C checks, progress).
const VISIT_EVERY: Duration = Duration::from_millis(200);

/// The grasp policy a run was asked for.
enum PolicySpec {
    Builtin(String),
    Python(Py<PyAny>, String),
}

/// The payload of the unwind that stops a run when a Ctrl-C is seen between GORs.
struct Interrupted;

/// Why a run did not return its results.
enum Failure {
    Bind(BindError),
    /// A Python exception (from the policy, or a `KeyboardInterrupt`).
    Python(PyErr),
    /// A Rust panic; its message.
    Panic(String),
}

/// Runs the self-training protocol `preset` in the folder `out` and writes its report
/// (`results.md`, `results.json`, `plot.png`, `sheets/`, `log.jsonl`); returns the text
/// of `results.json`. Resumable: the same call on the same folder continues the run.
///
/// `grasp_policy`: `None` (top-down), a built-in name (`random`, `top-down`, `antipodal`,
/// `learned` or `c2f` with the C2F checkpoint `grasp_model`), or a callable `policy(obs)` returning
/// one action or a sequence / 2-D array of actions, best first.
#[pyfunction]
#[pyo3(signature = (preset, out, grasp_policy=None, seed=None, threads=2, progress=false, record_truth=true, grasp_model=None, pretrained=None, mix_halves=None, eval_draws=None, pick_boxes=None, train_boxes=None, steps_per_image=None, max_steps=None, early_stop=None, report_only=false, executor=None))]
#[allow(clippy::too_many_arguments)]
pub fn run(
    py: Python<'_>,
    preset: &str,
    out: PathBuf,
    grasp_policy: Option<Bound<'_, PyAny>>,
    seed: Option<u64>,
    threads: usize,
    progress: bool,
    record_truth: bool,
    grasp_model: Option<PathBuf>,
    pretrained: Option<PathBuf>,
    mix_halves: Option<f32>,
    eval_draws: Option<usize>,
    pick_boxes: Option<String>,
    train_boxes: Option<bool>,
    steps_per_image: Option<f64>,
    max_steps: Option<usize>,
    early_stop: Option<bool>,
    report_only: bool,
    executor: Option<Bound<'_, PyAny>>,
) -> PyResult<String> {
    let mut p = Preset::named(preset).map_err(|_| BindError::Argument("preset", format!("unknown preset {preset:?}; known: {}", Preset::NAMES.join(", "))))?;
    if let Some(s) = seed {
        p.seed = s;
    }
    if let Some(m) = mix_halves {
        if !(0.0..=1.0).contains(&m) {
            return Err(BindError::Argument("mix_halves", format!("mix_halves = {m} must be a probability, 0 to 1")).into());
        }
        p.mix_halves = m;
    }
    if let Some(d) = eval_draws {
        if d == 0 {
            return Err(BindError::Argument("eval_draws", "eval_draws = 0: score with one support draw or more".into()).into());
        }
        p.eval_draws = d;
    }
    if let Some(b) = pick_boxes {
        p.pseudo.pick_boxes = b.parse().map_err(|e: odip_agent::AgentError| BindError::Argument("pick_boxes", e.to_string()))?;
    }
    if let Some(b) = train_boxes {
        p.pseudo.train_boxes = b;
    }
    if let Some(f) = steps_per_image {
        if !(f >= 0.0 && f.is_finite()) {
            return Err(BindError::Argument("steps_per_image", format!("steps_per_image = {f}: must be 0 or more")).into());
        }
        p.convergence.steps_per_image = f;
    }
    if let Some(n) = max_steps {
        if n < p.convergence.min_steps {
            return Err(BindError::Argument("max_steps", format!("max_steps = {n}: below the preset's min_steps {}", p.convergence.min_steps)).into());
        }
        p.convergence.max_steps = n;
    }
    if let Some(e) = early_stop {
        p.convergence.early_stop = e;
    }
    if let Some(path) = &pretrained {
        // as `odip run --pretrained`: a checkpoint with the prototype-match logit brings it into every model
        let f0 = py
            .allow_threads(|| odip_agent::detect::FewShotModel::load(path))
            .map_err(|e| BindError::Argument("pretrained", format!("pretrained {}: {e}", path.display())))?;
        p.detector.prototype_logit = f0.net.config().prototype_logit;
        p.pretrained = odip_agent::selftrain::Pretrained::Checkpoint(path.clone());
    }
    if report_only && !out.join(odip_agent::selftrain::DB_FILE).is_file() {
        return Err(BindError::Argument("report_only", format!("report_only: {} holds no run database to report on", out.display())).into());
    }
    let spec = policy_spec(grasp_policy)?;
    let name = match &spec {
        PolicySpec::Builtin(n) | PolicySpec::Python(_, n) => n.clone(),
    };
    let command = format!("odip.run --preset {preset}{} --grasp-policy {name}", seed.map(|s| format!(" --seed {s}")).unwrap_or_default());
    let executor = match executor.filter(|e| !e.is_none()) {
        Some(e) if !e.is_callable() => {
            return Err(BindError::Argument("executor", "executor must be None or a callable execute(name, header, inputs) -> bytes".into()).into())
        }
        Some(e) => {
            // the executor's cells collect the GORs when it offers to and the policy is a
            // built-in one that needs no file (a Python callable stays in this process)
            let offers = e.getattr("collects_gors").and_then(|v| v.is_truthy()).unwrap_or(false);
            Some((Arc::new(PyExecutor::new(e.unbind())) as Arc<dyn odip_agent::selftrain::Executor>, offers))
        }
        None => None,
    };
    let executor = executor.map(|(e, offers)| (e, offers && matches!(spec, PolicySpec::Builtin(_)) && grasp_model.is_none()));
    let opts = Options { threads, progress, record_truth, grasp_model, command, report_only, executor };
    // with the GIL held: no Python thread changes the environment while this does
    odip_agent::selftrain::single_threaded_kernels();
    odip_agent::keep_freed_memory();
    let result = py.allow_threads(move || guarded(p, &out, spec, opts));
    if result.is_err() {
        say(progress, "\n"); // end the progress line before the traceback
    }
    match result {
        Ok(json) => Ok(json),
        Err(Failure::Bind(e)) => Err(e.into()),
        Err(Failure::Panic(msg)) => {
            Err(OdipError::new_err(format!("odip.run: internal error (Rust panic): {msg}; the run database keeps what was committed before")))
        }
        Err(Failure::Python(err)) if !err.is_instance_of::<PyException>(py) => Err(err), // KeyboardInterrupt, SystemExit
        Err(Failure::Python(err)) => {
            let e = OdipError::new_err(format!(
                "grasp policy {name:?} raised {}; the run database keeps every GOR committed before it (call odip.run again on the same folder to resume)",
                policy::describe(py, &err)
            ));
            e.set_cause(py, Some(err));
            Err(e)
        }
    }
}

/// `grasp_policy` as a [`PolicySpec`]; bad names and types are [`BindError::Argument`]s.
fn policy_spec(grasp_policy: Option<Bound<'_, PyAny>>) -> Result<PolicySpec, BindError> {
    let Some(g) = grasp_policy.filter(|g| !g.is_none()) else { return Ok(PolicySpec::Builtin("top-down".into())) };
    if let Ok(s) = g.downcast::<PyString>() {
        let s = s.to_string();
        if !policy::BUILTIN.contains(&s.as_str()) {
            return Err(BindError::Argument("grasp_policy", odip_agent::AgentError::UnknownPolicy(s).to_string()));
        }
        return Ok(PolicySpec::Builtin(s));
    }
    if !g.is_callable() {
        let ty = g.get_type().name().map(|n| n.to_string()).unwrap_or_default();
        return Err(BindError::Argument("grasp_policy", format!("grasp_policy must be None, a built-in policy name or a callable policy(obs), got a {ty}")));
    }
    let name = policy::callable_name(&g);
    Ok(PolicySpec::Python(g.unbind(), name))
}

/// The rest of [`run`]'s arguments.
struct Options {
    threads: usize,
    progress: bool,
    record_truth: bool,
    grasp_model: Option<PathBuf>,
    /// The command recorded in the report.
    command: String,
    /// Only (re)write the report from the database (`odip run --report-only`).
    report_only: bool,
    /// Where the training jobs run (`odip.ray`); `None`: on this process's lanes.
    executor: Option<(Arc<dyn odip_agent::selftrain::Executor>, bool)>,
}

/// [`execute`] without the GIL, with panics and Python exceptions sorted out.
fn guarded(preset: Preset, out: &Path, spec: PolicySpec, opts: Options) -> Result<String, Failure> {
    let pending = Pending::default();
    let result = catch_unwind(AssertUnwindSafe(|| execute(preset, out, spec, &opts, &pending)));
    if let Some(err) = pending.borrow_mut().take() {
        return Err(Failure::Python(err));
    }
    match result {
        Ok(r) => r.map_err(Failure::Bind),
        Err(payload) if payload.is::<Interrupted>() => Err(Failure::Panic("interrupted without an exception".into())),
        Err(payload) => Err(Failure::Panic(
            payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into()),
        )),
    }
}

fn run_error(e: AgentError) -> BindError {
    match e {
        AgentError::Env(e) => BindError::Env(e),
        e => BindError::Run(format!("odip.run: {e}")),
    }
}

fn execute(preset: Preset, out: &Path, spec: PolicySpec, opts: &Options, pending: &Pending) -> Result<String, BindError> {
    let cfg = CellConfig::default();
    let policy: Box<dyn GraspPolicy> = match spec {
        PolicySpec::Builtin(name) => policy::builtin(&name, opts.grasp_model.as_deref(), &cfg, preset.seed)?,
        PolicySpec::Python(callable, name) => Box::new(PyGraspPolicy::new(callable, name, cfg, pending.clone())),
    };
    let policy_name = policy.name().to_string();
    let io = |p: &Path, e: std::io::Error| BindError::Run(format!("odip.run: {}: {e}", p.display()));
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    let log = RunLog::open(&out.join("log.jsonl")).map_err(run_error)?;
    let observer = PyObserver::new(log, opts.progress, pending.clone());
    let preset_name = preset.name.clone();
    let mut trainer = SelfTrainer::new(preset, out, policy, Box::new(observer)).map_err(run_error)?;
    trainer.set_threads(opts.threads);
    trainer.record_truth = opts.record_truth;
    if let Some((e, gors)) = &opts.executor {
        trainer.set_executor(e.clone(), *gors);
    }
    let t0 = Instant::now();
    if !opts.report_only {
        say(
            opts.progress,
            &format!("odip.run preset {preset_name}, folder {} (grasp policy {policy_name}); stop any time, the same call resumes\n", out.display()),
        );
        trainer.run().map_err(run_error)?;
    }
    let meta = report::RunMeta::here(&opts.command, t0.elapsed().as_secs_f64());
    let files = report::write(&mut trainer, &meta).map_err(run_error)?;
    say(opts.progress, &format!("{}report: {}\n", files.summary, files.markdown.display()));
    std::fs::read_to_string(&files.json).map_err(|e| io(&files.json, e))
}

/// Writes `text` to Python's `sys.stderr` (so notebooks show it) when `progress`.
fn say(progress: bool, text: &str) {
    if progress {
        Python::with_gil(|py| write_stderr(py, text));
    }
}

fn write_stderr(py: Python<'_>, text: &str) {
    if let Ok(err) = py.import("sys").and_then(|s| s.getattr("stderr")) {
        let _ = err.call_method1("write", (text,));
        let _ = err.call_method0("flush");
    }
}

/// Progress on `sys.stderr` (one bar a phase, a line a round) and one JSON object a line
/// in `log.jsonl`, like `odip run`'s; every visit checks for Ctrl-C.
struct PyObserver {
    log: RunLog,
    progress: bool,
    pending: Pending,
    phase: String,
    total: u64,
    phase_t0: Instant,
    last_visit: Instant,
}

impl PyObserver {
    fn new(log: RunLog, progress: bool, pending: Pending) -> PyObserver {
        let now = Instant::now();
        PyObserver { log, progress, pending, phase: String::new(), total: 0, phase_t0: now, last_visit: now }
    }

    /// Takes the GIL (always when `force`, else at most every [`VISIT_EVERY`]): on a
    /// pending Ctrl-C keeps the `KeyboardInterrupt` and stops the run by unwinding
    /// (caught in [`guarded`]; the database keeps what was committed); else prints `text`.
    fn visit(&mut self, force: bool, text: impl FnOnce(&Self) -> Option<String>) {
        if !force && self.last_visit.elapsed() < VISIT_EVERY {
            return;
        }
        self.last_visit = Instant::now();
        let interrupted = Python::with_gil(|py| match py.check_signals() {
            Err(e) => {
                *self.pending.borrow_mut() = Some(e);
                true
            }
            Ok(()) => {
                if let Some(t) = text(self).filter(|_| self.progress) {
                    write_stderr(py, &t);
                }
                false
            }
        });
        if interrupted {
            resume_unwind(Box::new(Interrupted));
        }
    }

    fn bar(&self, done: u64, msg: &str) -> String {
        let width = 30;
        let filled = (done.min(self.total) * width).checked_div(self.total).unwrap_or(0) as usize;
        let line = format!("{:>24} [{}{}] {done}/{} {msg}", self.phase, "=".repeat(filled), " ".repeat(width as usize - filled), self.total);
        format!("\r{line:<100}")
    }
}

impl Observer for PyObserver {
    fn begin(&mut self, phase: &str, total: u64) {
        self.phase = phase.to_string();
        self.total = total;
        self.phase_t0 = Instant::now();
        self.visit(true, |o| Some(o.bar(0, "")));
        let rec = serde_json::json!({"event": "phase", "phase": phase, "total": total});
        self.log(&rec);
    }

    fn advance(&mut self, done: u64, msg: &str) {
        self.visit(false, |o| Some(o.bar(done, msg)));
    }

    fn end(&mut self) {
        self.visit(true, |o| Some(format!("\r{:<100}\n", format!("{:>24} {} done in {:.1} s", o.phase, o.total, o.phase_t0.elapsed().as_secs_f64()))));
    }

    fn log(&mut self, record: &serde_json::Value) {
        self.log.write(record);
        let line = RunLog::summary(record).map(|l| format!("\r{l:<100}\n"));
        let force = line.is_some() || record["event"].as_str() == Some("gor");
        self.visit(force, |_| line);
    }
}
