//! `odip._core`: the pyo3 bindings of the ODIP cell.
//!
//! This crate converts and nothing else: Python values to [`odip_env`] types
//! and back. The gymnasium environments live in the pure-Python package
//! `odip` beside this crate; everything they need from Rust is here, and the
//! main job (`odip.run`, with a Python grasp policy plugged in).
use pyo3::prelude::*;

mod cell;
mod convert;
mod detector;
mod errors;
mod executor;
mod grasp_eval;
mod policy;
mod run;
mod slot;
mod spaces;
mod vec;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<cell::PyCell>()?;
    m.add_class::<vec::PyCellVec>()?;
    m.add_class::<detector::PyDetector>()?;
    m.add_class::<executor::PyGorWorker>()?;
    m.add_function(wrap_pyfunction!(spaces::default_config_json, m)?)?;
    m.add_function(wrap_pyfunction!(spaces::observation_specs, m)?)?;
    m.add_function(wrap_pyfunction!(spaces::action_specs, m)?)?;
    m.add_function(wrap_pyfunction!(spaces::category_names, m)?)?;
    m.add_function(wrap_pyfunction!(run::run, m)?)?;
    m.add_function(wrap_pyfunction!(executor::run_job, m)?)?;
    m.add_function(wrap_pyfunction!(grasp_eval::grasp_eval, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
