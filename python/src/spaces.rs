//! Specs of the observation and action spaces, from `odip_env::cell::spaces`.
use odip_env::cell::{spaces, ReachEnvelope};
use odip_env::{Category, CellConfig};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert;
use crate::errors::BindError;

/// The default `CellConfig` as JSON.
#[pyfunction]
pub fn default_config_json() -> PyResult<String> {
    Ok(serde_json::to_string(&CellConfig::default()).map_err(|e| BindError::Config(e.to_string()))?)
}

/// The observation components of `config_json`: a list of dicts
/// `name, shape, dtype, low, high, doc`.
#[pyfunction]
pub fn observation_specs<'py>(py: Python<'py>, config_json: &str) -> PyResult<Bound<'py, PyAny>> {
    let cfg = convert::config(config_json)?;
    convert::to_py(py, &spaces::observation_specs(&cfg))
}

/// The action specs `{"pose": .., "top_down": ..}` and the reach envelope of `config_json`.
#[pyfunction]
pub fn action_specs<'py>(py: Python<'py>, config_json: &str) -> PyResult<Bound<'py, PyDict>> {
    let cfg = convert::config(config_json)?;
    let env = ReachEnvelope::default();
    let d = PyDict::new(py);
    d.set_item("pose", convert::to_py(py, &spaces::pose_spec(&env, cfg.gripper.max_opening))?)?;
    d.set_item("top_down", convert::to_py(py, &spaces::top_down_spec(&env, cfg.gripper.max_opening))?)?;
    d.set_item("envelope", convert::to_py(py, &env)?)?;
    Ok(d)
}

/// `{"novel": [...], "base": [...]}` category names.
#[pyfunction]
pub fn category_names<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("novel", Category::NOVEL.map(Category::name).to_vec())?;
    d.set_item("base", Category::BASE.map(Category::name).to_vec())?;
    Ok(d)
}
