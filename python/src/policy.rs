//! Grasp policies for `odip.run`: the built-in ones by name, and [`PyGraspPolicy`],
//! a Python callable `policy(obs) -> action(s)` behind the Rust [`GraspPolicy`] trait.
use std::cell::RefCell;
use std::path::Path;
use std::rc::Rc;

use odip_agent::{AgentError, GraspCandidate, GraspPolicy};
use odip_env::cell::{top_down_height, ReachEnvelope};
use odip_env::{CellConfig, EnvError, GorAction, Observation};
use pyo3::prelude::*;

use crate::convert::ObsParts;
use crate::errors::BindError;

/// The names [`builtin`] accepts.
pub use odip_agent::grasp::BUILTIN;

/// A Python exception raised inside a run (by the policy, or a Ctrl-C seen by a check),
/// kept until the run has unwound so it can be re-raised with its traceback.
pub type Pending = Rc<RefCell<Option<PyErr>>>;

/// The built-in policy called `name`, as `odip run --grasp-policy NAME` makes it;
/// `model` is the checkpoint of `learned` (`None`: the shipped one, compiled in).
/// Errors name the argument at fault: `grasp_policy` (unknown name) or `grasp_model`.
pub fn builtin(name: &str, model: Option<&Path>, cfg: &CellConfig, seed: u64) -> Result<Box<dyn GraspPolicy>, BindError> {
    odip_agent::grasp::builtin(name, model, &cfg.gripper, seed).map_err(|e| match (&e, model) {
        (AgentError::UnknownPolicy(_), _) => BindError::Argument("grasp_policy", e.to_string()),
        (_, Some(_)) => BindError::Argument("grasp_model", e.to_string()),
        (_, None) => BindError::Run(e.to_string()),
    })
}

/// A Python callable as a [`GraspPolicy`]. Each proposal takes the GIL, checks for
/// Ctrl-C, calls `policy(obs)` with the gymnasium observation dict and converts the
/// answer: `None`, one action, or a sequence / 2-D array of actions, best first.
/// A row is `x y yaw width` (top-down, z from the depth image) or
/// `x y z qw qx qy qz width` (full pose), either optionally followed by `release_x release_y`.
pub struct PyGraspPolicy {
    callable: Py<PyAny>,
    name: String,
    cfg: CellConfig,
    pending: Pending,
    /// Calls so far (for error messages).
    calls: usize,
}

impl PyGraspPolicy {
    /// Wraps `callable`, called `name` (see [`callable_name`]); Python exceptions it raises
    /// are kept in `pending`.
    pub fn new(callable: Py<PyAny>, name: String, cfg: CellConfig, pending: Pending) -> PyGraspPolicy {
        PyGraspPolicy { callable, name, cfg, pending, calls: 0 }
    }

    /// Keeps `err` for the caller and returns the error that stops the run.
    fn fail(&self, py: Python<'_>, err: PyErr) -> AgentError {
        let msg = format!("grasp policy {:?} raised {}", self.name, describe(py, &err));
        *self.pending.borrow_mut() = Some(err);
        AgentError::Data(msg)
    }

    /// An [`EnvError::InvalidValue`] on `field` of candidate `i`, naming the policy.
    fn invalid(&self, field: &str, i: usize, value: impl std::fmt::Display, reason: &str) -> AgentError {
        AgentError::Env(EnvError::invalid(field, value, format!("{reason} (grasp policy {:?}, candidate {i} of call {})", self.name, self.calls)))
    }

    /// The rows of the policy's answer, or a description of why it is not one.
    fn rows<'py>(answer: &Bound<'py, PyAny>) -> Result<Vec<Vec<f64>>, String> {
        if answer.is_none() {
            return Ok(Vec::new());
        }
        let np = answer.py().import("numpy").map_err(|e| e.to_string())?;
        fn f64_array<'py>(np: &Bound<'py, PyModule>, v: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
            np.call_method1("asarray", (v, "float64"))
        }
        let as_f64 = |v: &Bound<'py, PyAny>| f64_array(&np, v);
        match as_f64(answer) {
            Ok(a) => {
                let ndim: usize = a.getattr("ndim").and_then(|n| n.extract()).map_err(|e| e.to_string())?;
                let list = a.call_method0("tolist").map_err(|e| e.to_string())?;
                match ndim {
                    1 => {
                        let row: Vec<f64> = list.extract().map_err(|e| e.to_string())?;
                        Ok(if row.is_empty() { Vec::new() } else { vec![row] })
                    }
                    2 => list.extract().map_err(|e| e.to_string()),
                    n => Err(format!("an array of {n} dimensions (shape {}); expected one action or a 2-D array of actions", shape(&a))),
                }
            }
            // a ragged sequence: rows of different lengths (e.g. some with a release point)
            Err(e) => {
                let items: Vec<Bound<'py, PyAny>> = answer.try_iter().and_then(|it| it.collect()).map_err(|_| format!("{} ({e})", type_name(answer)))?;
                items
                    .iter()
                    .map(|item| {
                        let a = as_f64(item).map_err(|e| format!("a sequence holding {} ({e})", type_name(item)))?;
                        a.call_method0("tolist")
                            .and_then(|l| l.extract::<Vec<f64>>())
                            .map_err(|_| format!("a sequence holding an array of shape {}", shape(&a)))
                    })
                    .collect()
            }
        }
    }

    /// One row as a GOR action.
    fn action(&self, row: &[f64], i: usize, obs: &Observation, envelope: &ReachEnvelope) -> odip_agent::Result<GorAction> {
        let v: Vec<f32> = row.iter().map(|&x| x as f32).collect();
        let (n, names): (usize, &[&str]) = match v.len() {
            4 | 6 => (4, &["x", "y", "yaw", "width"]),
            8 | 10 => (8, &["x", "y", "z", "qw", "qx", "qy", "qz", "width"]),
            l => {
                return Err(self.invalid(
                    "action",
                    i,
                    format!("<{l} values>"),
                    "an action is 4 values (x, y, yaw, width: top-down) or 8 (x, y, z, qw, qx, qy, qz, width: full pose), optionally followed by 2 (release_x, release_y)",
                ))
            }
        };
        for (j, x) in v.iter().enumerate() {
            if !x.is_finite() {
                let field = names.get(j).map(|f| format!("action.{f}")).unwrap_or_else(|| format!("action.release[{}]", j - n));
                return Err(self.invalid(&field, i, x, "must be a finite number"));
            }
        }
        let mut a = if n == 4 {
            let z = top_down_height(&obs.udo_depth, &obs.n_camera, envelope, v[0], v[1]);
            GorAction::top_down(v[0], v[1], z, v[2], v[3])
        } else {
            GorAction { position: [v[0], v[1], v[2]], orientation: [v[3], v[4], v[5], v[6]], width: v[7], release: None }
        };
        if v.len() == n + 2 {
            a.release = Some([v[n], v[n + 1]]);
        }
        a.validate(envelope, self.cfg.gripper.max_opening).map_err(|e| match e {
            EnvError::InvalidValue { field, value, reason } => self.invalid(&field, i, value, &reason),
            e => AgentError::Env(e),
        })?;
        Ok(a)
    }
}

impl GraspPolicy for PyGraspPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    fn propose(&mut self, obs: &Observation, envelope: &ReachEnvelope) -> odip_agent::Result<Vec<GraspCandidate>> {
        self.calls += 1;
        let rows = Python::with_gil(|py| {
            py.check_signals().map_err(|e| self.fail(py, e))?;
            let dict = ObsParts::new(obs.clone(), None, &self.cfg).into_dict(py, &self.cfg, None).map_err(|e| self.fail(py, e))?;
            let answer = self.callable.bind(py).call1((dict,)).map_err(|e| self.fail(py, e))?;
            Self::rows(&answer).map_err(|what| {
                let reason = format!(
                    "the policy must return None, one action, or a sequence / 2-D array of actions (grasp policy {:?}, call {})",
                    self.name, self.calls
                );
                AgentError::Env(EnvError::invalid("action", format!("<{what}>"), reason))
            })
        })?;
        let n = rows.len();
        rows.iter().enumerate().map(|(i, row)| Ok(GraspCandidate { action: self.action(row, i, obs, envelope)?, score: (n - i) as f32 })).collect()
    }
}

/// The name of a policy callable: its `__name__` or, failing that, its class name.
pub fn callable_name(callable: &Bound<'_, PyAny>) -> String {
    callable.getattr("__name__").and_then(|n| n.extract::<String>()).unwrap_or_else(|_| type_name(callable))
}

/// `Type: message` of a Python exception.
pub fn describe(py: Python<'_>, err: &PyErr) -> String {
    let ty = err.get_type(py).name().map(|n| n.to_string()).unwrap_or_else(|_| "Exception".into());
    let msg = err.value(py).to_string();
    if msg.is_empty() {
        ty
    } else {
        format!("{ty}: {msg}")
    }
}

fn type_name(v: &Bound<'_, PyAny>) -> String {
    v.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "an object".into())
}

fn shape(a: &Bound<'_, PyAny>) -> String {
    a.getattr("shape").map(|s| s.to_string()).unwrap_or_else(|_| "?".into())
}
