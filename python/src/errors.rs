//! Every conversion of a Rust error into a Python exception.
//!
//! The exception classes are defined in Python (`odip/errors.py`) so that they
//! can have two bases (`InvalidActionError(OdipError, ValueError)`); this file
//! only picks the class and fills in `field`.
use odip_agent::AgentError;
use odip_env::EnvError;
use pyo3::prelude::*;

pyo3::import_exception!(odip.errors, OdipError);
pyo3::import_exception!(odip.errors, InvalidActionError);
pyo3::import_exception!(odip.errors, InvalidConfigError);
pyo3::import_exception!(odip.errors, StateError);
pyo3::import_exception!(odip.errors, RenderError);
pyo3::import_exception!(odip.errors, DetectorError);

/// What a binding call can fail with.
#[derive(Debug)]
pub enum BindError {
    Env(EnvError),
    Agent(AgentError),
    /// A Rust panic caught at the boundary; the message of the panic.
    Panic(String),
    /// The cell panicked earlier and is no longer usable.
    Poisoned,
    /// A bad config JSON document.
    Config(String),
    /// A detector checkpoint, dataset or input that cannot be used (`odip.detect`); the
    /// message and the name of the bad argument.
    Detector(String, Option<&'static str>),
    /// An error of sub-environment `index` of a vector env.
    InEnv(usize, Box<BindError>),
    /// A bad argument of a function (`odip.run`): its name and the message naming the value.
    Argument(&'static str, String),
    /// A self-training run (`odip.run`) that failed; the message.
    Run(String),
}

impl From<EnvError> for BindError {
    fn from(e: EnvError) -> Self {
        BindError::Env(e)
    }
}

impl From<AgentError> for BindError {
    fn from(e: AgentError) -> Self {
        match e {
            AgentError::Env(e) => BindError::Env(e),
            e => BindError::Agent(e),
        }
    }
}

impl From<BindError> for PyErr {
    fn from(e: BindError) -> PyErr {
        Python::with_gil(|py| to_pyerr(py, e, None))
    }
}

fn with_field(py: Python<'_>, err: PyErr, field: Option<&str>, env_index: Option<usize>) -> PyErr {
    let v = err.value(py);
    let _ = v.setattr("field", field);
    let _ = v.setattr("env_index", env_index);
    err
}

fn to_pyerr(py: Python<'_>, e: BindError, env_index: Option<usize>) -> PyErr {
    let prefix = env_index.map(|i| format!("sub-environment {i}: ")).unwrap_or_default();
    match e {
        BindError::InEnv(i, inner) => to_pyerr(py, *inner, Some(i)),
        BindError::Env(EnvError::InvalidValue { field, value, reason }) => {
            let msg = format!("{prefix}invalid {field} = {value}: {reason}");
            let err = if field.starts_with("action") { InvalidActionError::new_err(msg) } else { InvalidConfigError::new_err(msg) };
            with_field(py, err, Some(&field), env_index)
        }
        BindError::Env(e @ EnvError::UnknownCategory { .. }) => {
            with_field(py, InvalidConfigError::new_err(format!("{prefix}{e}")), Some("categories"), env_index)
        }
        BindError::Env(e @ EnvError::State(_)) => with_field(py, StateError::new_err(format!("{prefix}{e}")), None, env_index),
        BindError::Env(e @ EnvError::Render(_)) => with_field(py, RenderError::new_err(format!("{prefix}{e}")), None, env_index),
        BindError::Env(e) => with_field(py, OdipError::new_err(format!("{prefix}{e}")), None, env_index),
        BindError::Agent(e) => with_field(py, OdipError::new_err(format!("{prefix}grasp proposer: {e}")), None, env_index),
        BindError::Detector(msg, field) => with_field(py, DetectorError::new_err(format!("{prefix}{msg}")), field, env_index),
        BindError::Argument(field, msg) => with_field(py, InvalidConfigError::new_err(format!("{prefix}{msg}")), Some(field), env_index),
        BindError::Run(msg) => with_field(py, OdipError::new_err(format!("{prefix}{msg}")), None, env_index),
        BindError::Config(msg) => with_field(py, InvalidConfigError::new_err(format!("{prefix}invalid config: {msg}")), Some("config"), env_index),
        BindError::Panic(msg) => with_field(
            py,
            OdipError::new_err(format!("{prefix}internal error (Rust panic): {msg}; this cell is now unusable, create a new environment")),
            None,
            env_index,
        ),
        BindError::Poisoned => with_field(
            py,
            OdipError::new_err(format!("{prefix}this cell hit an internal error earlier and is unusable; create a new environment")),
            None,
            env_index,
        ),
    }
}

/// Runs `f`, turning a panic into [`BindError::Panic`].
pub fn catch<T>(f: impl FnOnce() -> Result<T, BindError>) -> Result<T, BindError> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(BindError::Panic(msg))
        }
    }
}
