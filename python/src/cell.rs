//! `odip._core.Cell`: one cell, converted.
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1};
use odip_env::{Category, ResetOptions, Table};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::convert::{self, ObsParts};
use crate::errors::{catch, BindError};
use crate::slot::{Job, Output, Slot};

/// One ODIP cell. Use it through `odip.envs.GorCellEnv`; this class only converts.
#[pyclass(name = "Cell", module = "odip._core")]
pub struct PyCell {
    slot: Slot,
}

/// Builds the reset job of `seed` with the optional category name and pile size.
pub fn reset_job(seed: u64, category: Option<&str>, pile_size: Option<usize>) -> Result<Job, BindError> {
    let category = category.map(Category::from_name).transpose()?;
    Ok(Job::Reset { seed, options: ResetOptions { category, pile_size } })
}

/// `(obs, reward, terminated, truncated, info)` as returned to Python.
pub type StepTuple<'py> = (Bound<'py, PyDict>, f32, bool, bool, Bound<'py, PyAny>);

/// The observation parts, reward, flags and info dict of `out` (a reset
/// gives reward 0 and no flags).
pub fn output_parts<'py>(py: Python<'py>, out: Output, cfg: &odip_env::CellConfig) -> PyResult<(ObsParts, f32, bool, bool, Bound<'py, PyAny>)> {
    Ok(match out {
        Output::Reset(obs, info) => (ObsParts::new(*obs, None, cfg), 0.0, false, false, convert::to_py(py, &info)?),
        Output::Step(s) => {
            let mut s = *s;
            let info = convert::to_py(py, &s.info)?;
            if let Some(r) = &s.record {
                info.set_item("release_point", r.release_point.to_vec())?;
                info.set_item("pick_box", r.pick_box.map(|b| b.to_xyxy().to_vec()))?;
            }
            (ObsParts::new(s.observation, s.record.take(), cfg), s.reward, s.terminated, s.truncated, info)
        }
    })
}

/// `(obs, reward, terminated, truncated, info)` of `out`, `extra` merged into the info.
fn output_to_py<'py>(py: Python<'py>, out: Output, cfg: &odip_env::CellConfig, extra: Option<&Bound<'py, PyDict>>) -> PyResult<StepTuple<'py>> {
    let (parts, reward, term, trunc, info) = output_parts(py, out, cfg)?;
    if let Some(e) = extra {
        info.call_method1("update", (e,))?;
    }
    Ok((parts.into_dict(py, cfg, None)?, reward, term, trunc, info))
}

fn table(name: &str) -> Result<Table, BindError> {
    match name.trim().to_ascii_lowercase().as_str() {
        "n" => Ok(Table::N),
        "b" => Ok(Table::B),
        other => Err(odip_env::EnvError::invalid("table", format!("{other:?}"), "must be \"n\" (the pile) or \"b\" (the release table)").into()),
    }
}

fn truth_to_py<'py>(py: Python<'py>, t: &odip_env::cell::GroundTruth) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item(
        "table",
        match t.table {
            Table::N => "n",
            Table::B => "b",
        },
    )?;
    d.set_item("width", t.width)?;
    d.set_item("height", t.height)?;
    d.set_item("instances", convert::to_py(py, &t.instances)?)?;
    d.set_item("mask", PyArray1::from_vec(py, t.mask.clone()).reshape([t.height as usize, t.width as usize])?)?;
    Ok(d)
}

#[pymethods]
impl PyCell {
    /// `config_json`: a full `CellConfig` as JSON; `proposer`: number of
    /// top-down grasp candidates to keep for the `proposer` control mode.
    #[new]
    #[pyo3(signature = (config_json, proposer=None))]
    fn new(py: Python<'_>, config_json: &str, proposer: Option<usize>) -> PyResult<Self> {
        let cfg = convert::config(config_json)?;
        let slot = py.allow_threads(|| Slot::new(cfg, proposer))?;
        Ok(PyCell { slot })
    }

    /// The validated config as JSON.
    fn config_json(&self) -> PyResult<String> {
        let cfg = self.slot.cell()?.config();
        Ok(serde_json::to_string(cfg).map_err(|e| BindError::Config(e.to_string()))?)
    }

    /// Starts an episode; returns `(obs, info)`.
    #[pyo3(signature = (seed, category=None, pile_size=None))]
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64, category: Option<&str>, pile_size: Option<usize>) -> PyResult<Bound<'py, PyTuple>> {
        let job = reset_job(seed, category, pile_size)?;
        let slot = &mut self.slot;
        let out = py.allow_threads(|| slot.run(job))?;
        let (obs, _, _, _, info) = output_to_py(py, out, self.slot.cell()?.config(), None)?;
        PyTuple::new(py, [obs.into_any(), info])
    }

    /// One GOR step with the action row `row` in control mode `mode`; returns
    /// `(obs, reward, terminated, truncated, info)`. Changes nothing on error.
    fn step<'py>(&mut self, py: Python<'py>, mode: &str, row: PyReadonlyArray1<'py, f64>) -> PyResult<StepTuple<'py>> {
        let command = convert::command(mode, row.as_slice()?)?;
        let action = self.slot.prepare(command)?;
        let extra = PyDict::new(py);
        extra.set_item("action", action.position.iter().chain(&action.orientation).chain([&action.width]).copied().collect::<Vec<f32>>())?;
        let slot = &mut self.slot;
        let out = py.allow_threads(|| slot.run(Job::Step(action)))?;
        output_to_py(py, out, self.slot.cell()?.config(), Some(&extra))
    }

    /// The proposer's candidates for the current observation:
    /// `(actions (m, 8) float32 [x y z qw qx qy qz width], scores (m,) float32)`.
    fn candidates<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let c = self.slot.candidates();
        let flat: Vec<f32> =
            c.iter().flat_map(|c| c.action.position.iter().chain(&c.action.orientation).chain([&c.action.width]).copied().collect::<Vec<_>>()).collect();
        let actions = PyArray1::from_vec(py, flat).reshape([c.len(), 8])?.into_any();
        let scores = PyArray1::from_vec(py, c.iter().map(|c| c.score).collect()).into_any();
        Ok((actions, scores))
    }

    /// N-table | B-table side by side, `(H, W, 3)` uint8; `None` before the first reset.
    fn render_composite<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let cell = self.slot.cell()?;
        let Some(img) = catch(|| Ok(cell.render_composite()))? else { return Ok(None) };
        let (h, w) = (img.height as usize, img.width as usize);
        Ok(Some(PyArray1::from_vec(py, img.data).reshape([h, w, 3])?.into_any()))
    }

    /// Privileged ground truth of the current image of table `"n"` or `"b"`.
    fn privileged_ground_truth<'py>(&self, py: Python<'py>, table_name: &str) -> PyResult<Bound<'py, PyDict>> {
        let t = table(table_name)?;
        let cell = self.slot.cell()?;
        let truth = catch(|| Ok(cell.privileged_ground_truth(t)?))?;
        truth_to_py(py, &truth)
    }

    /// Privileged ground truth of the last MOA image, `None` before the first release.
    fn privileged_moa_truth<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        match self.slot.cell()?.privileged_moa_truth() {
            Some(t) => Ok(Some(truth_to_py(py, t)?)),
            None => Ok(None),
        }
    }
}
