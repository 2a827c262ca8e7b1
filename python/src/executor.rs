//! Training jobs of `odip.run` on a Python executor (`odip.ray`): the scheduler's
//! [`Executor`] as a Python callable, and `_core.run_job`, what the executor's workers
//! call.
use std::collections::BTreeMap;
use std::sync::Arc;

use odip_agent::selftrain::Executor;
use odip_agent::AgentError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyList, PyTuple};

use crate::errors::{catch, BindError};
use crate::policy::describe;

/// A Python callable `execute(name, header, inputs) -> bytes`, `inputs` a list of
/// `(key, bytes or None)` ([`Executor::execute`]).
pub struct PyExecutor {
    callable: Py<PyAny>,
}

impl PyExecutor {
    pub fn new(callable: Py<PyAny>) -> Self {
        PyExecutor { callable }
    }
}

impl Executor for PyExecutor {
    fn execute(&self, name: &str, header: &str, inputs: &[(String, Option<Arc<Vec<u8>>>)]) -> odip_agent::Result<Vec<u8>> {
        Python::with_gil(|py| {
            let items = inputs
                .iter()
                .map(|(k, v)| {
                    PyTuple::new(py, [k.into_pyobject(py)?.into_any(), v.as_ref().map_or_else(|| py.None().into_bound(py), |b| PyBytes::new(py, b).into_any())])
                })
                .collect::<PyResult<Vec<_>>>()
                .map_err(|e| AgentError::Detector(format!("executor: {name}: {}", describe(py, &e))))?;
            let list = PyList::new(py, items).map_err(|e| AgentError::Detector(format!("executor: {name}: {}", describe(py, &e))))?;
            let out = self
                .callable
                .call1(py, (name, header, list))
                .map_err(|e| AgentError::Detector(format!("executor: job {name} failed: {}", describe(py, &e))))?;
            let bytes = out.downcast_bound::<PyBytes>(py).map_err(|_| AgentError::Detector(format!("executor: job {name} returned no bytes")))?;
            Ok(bytes.as_bytes().to_vec())
        })
    }

    fn collect(&self, headers: &[String]) -> odip_agent::Result<Vec<Vec<u8>>> {
        Python::with_gil(|py| {
            let fail = |e: PyErr| AgentError::Detector(format!("executor: collecting {} GORs failed: {}", headers.len(), describe(py, &e)));
            let out = self.callable.call_method1(py, "collect", (headers.to_vec(),)).map_err(fail)?;
            out.extract::<Vec<Vec<u8>>>(py).map_err(fail)
        })
    }
}

/// `odip._core.GorWorker(policy, seed)`: a cell and a built-in grasp policy collecting
/// GORs for a run's executor (`odip.ray` keeps one in each cell actor).
#[pyclass(name = "GorWorker", module = "odip._core", unsendable)]
pub struct PyGorWorker {
    inner: odip_agent::selftrain::GorWorker,
}

#[pymethods]
impl PyGorWorker {
    #[new]
    fn new(policy: &str, seed: u64) -> PyResult<Self> {
        let inner = catch(|| odip_agent::selftrain::GorWorker::new(policy, seed).map_err(|e| BindError::Run(e.to_string())))?;
        Ok(PyGorWorker { inner })
    }

    /// The GOR of `header` as bytes (what the run's own cell would collect for its key).
    fn collect<'py>(&mut self, py: Python<'py>, header: &str) -> PyResult<Bound<'py, PyBytes>> {
        let out = catch(|| self.inner.collect(header).map_err(|e| BindError::Run(e.to_string())))?;
        Ok(PyBytes::new(py, &out))
    }
}

/// Runs one training job of a run whose executor sent it (`header`, `inputs`) and
/// returns its output bytes. Candle runs on one thread unless `RAYON_NUM_THREADS` says
/// otherwise (as in `odip.run`). The GIL is released meanwhile.
#[pyfunction]
pub fn run_job<'py>(py: Python<'py>, header: &str, inputs: BTreeMap<String, Vec<u8>>) -> PyResult<Bound<'py, PyBytes>> {
    odip_agent::selftrain::single_threaded_kernels();
    odip_agent::keep_freed_memory();
    let out = py.allow_threads(|| catch(|| odip_agent::selftrain::run_job(header, &inputs).map_err(|e| BindError::Run(e.to_string()))))?;
    Ok(PyBytes::new(py, &out))
}
