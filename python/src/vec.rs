//! `odip._core.CellVec`: `n` cells stepped on Rust threads, GIL released.
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2};
use odip_env::CellConfig;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::{self, ObsParts};
use crate::errors::BindError;
use crate::slot::Slot;
use crate::slot::{Job, Output};

type ResetRequest = (u64, Option<String>, Option<usize>);
/// Batched `(obs, rewards, terminated, truncated, infos)`.
type BatchTuple<'py> = (Bound<'py, PyDict>, Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyList>);

/// `n` cells with one config. Use it through `odip.envs.GorCellVectorEnv`.
#[pyclass(name = "CellVec", module = "odip._core")]
pub struct PyCellVec {
    slots: Vec<Slot>,
    config: CellConfig,
}

#[pymethods]
impl PyCellVec {
    #[new]
    #[pyo3(signature = (num_envs, config_json, proposer=None))]
    fn new(py: Python<'_>, num_envs: usize, config_json: &str, proposer: Option<usize>) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(BindError::Config("num_envs must be at least 1".into()).into());
        }
        let config = convert::config(config_json)?;
        let slots = py.allow_threads(|| (0..num_envs).map(|_| Slot::new(config.clone(), proposer)).collect::<Result<Vec<_>, _>>())?;
        Ok(PyCellVec { slots, config })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.slots.len()
    }

    /// Resets the cells whose `resets[i]` is `(seed, category, pile_size)` and
    /// steps the others with row `i` of `actions` in control mode `mode`, all
    /// in parallel. Returns batched `(obs, rewards, terminated, truncated,
    /// infos)`, `infos` a list of per-cell dicts. Every action is validated
    /// before any cell moves: an invalid one changes nothing.
    fn run<'py>(&mut self, py: Python<'py>, resets: Vec<Option<ResetRequest>>, mode: &str, actions: PyReadonlyArray2<'py, f64>) -> PyResult<BatchTuple<'py>> {
        let n = self.slots.len();
        let a = actions.as_array();
        if resets.len() != n || a.nrows() != n {
            return Err(BindError::Config(format!("expected {n} resets and {n} action rows, got {} and {}", resets.len(), a.nrows())).into());
        }
        let mut jobs = Vec::with_capacity(n);
        for (i, reset) in resets.into_iter().enumerate() {
            let job = match reset {
                Some((seed, category, pile)) => crate::cell::reset_job(seed, category.as_deref(), pile),
                None => {
                    let row: Vec<f64> = a.row(i).to_vec();
                    convert::command(mode, &row).and_then(|c| self.slots[i].prepare(c)).map(Job::Step)
                }
            };
            jobs.push(job.map_err(|e| BindError::InEnv(i, Box::new(e)))?);
        }
        let slots = &mut self.slots;
        let results: Vec<Result<Output, BindError>> = py.allow_threads(|| {
            if slots.len() == 1 {
                return vec![slots[0].run(jobs.pop().expect("one job"))];
            }
            std::thread::scope(|s| {
                let handles: Vec<_> = slots.iter_mut().zip(jobs).map(|(slot, job)| s.spawn(move || slot.run(job))).collect();
                handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(BindError::Panic("worker thread".into())))).collect()
            })
        });
        let mut parts = Vec::with_capacity(n);
        let (mut rewards, mut terms, mut truncs) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
        let infos = PyList::empty(py);
        for (i, r) in results.into_iter().enumerate() {
            let out = r.map_err(|e| BindError::InEnv(i, Box::new(e)))?;
            let (p, reward, term, trunc, info) = crate::cell::output_parts(py, out, &self.config)?;
            parts.push(p);
            rewards.push(reward);
            terms.push(term);
            truncs.push(trunc);
            infos.append(info)?;
        }
        let obs = ObsParts::stack(parts).into_dict(py, &self.config, Some(n))?;
        Ok((obs, PyArray1::from_vec(py, rewards).into_any(), PyArray1::from_vec(py, terms).into_any(), PyArray1::from_vec(py, truncs).into_any(), infos))
    }

    /// Cell `index`'s composite view, `(H, W, 3)` uint8, `None` before its first reset.
    fn render_composite<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Option<Bound<'py, PyAny>>> {
        let slot = self.slots.get(index).ok_or_else(|| BindError::Config(format!("no sub-environment {index}")))?;
        let Some(img) = crate::errors::catch(|| Ok(slot.cell()?.render_composite()))? else { return Ok(None) };
        let (h, w) = (img.height as usize, img.width as usize);
        Ok(Some(PyArray1::from_vec(py, img.data).reshape([h, w, 3])?.into_any()))
    }
}
