//! Rust values to Python ones: observations to dicts of numpy arrays (the
//! image buffers are moved into numpy, not copied), infos and specs to dicts.
use numpy::{PyArray1, PyArrayMethods};
use odip_env::{CellConfig, GorAction, GorRecord, Observation};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::BindError;
use crate::slot::Command;

/// The components of one observation (or of a batch, stacked), flat.
pub struct ObsParts {
    udo_rgb: Vec<u8>,
    udo_depth: Vec<f32>,
    cloud: Vec<f32>,
    moa_rgb: Vec<u8>,
    supports: Vec<u8>,
    one_shot_box: Vec<f32>,
    has_label: Vec<u8>,
}

impl ObsParts {
    /// Moves the buffers out of `obs` and `record` (zeros where no label was
    /// produced). With a record, `moa_rgb` is the record's MOA image (the one
    /// its one-shot box refers to), taken before `clear_released` removed the object.
    pub fn new(obs: Observation, record: Option<GorRecord>, cfg: &CellConfig) -> ObsParts {
        let (k, ss) = (cfg.support_views, cfg.support_size as usize);
        let (supports, one_shot_box, has_label, moa_rgb) = match record {
            Some(r) => {
                let mut s = Vec::with_capacity(k * ss * ss * 3);
                for img in &r.supports {
                    s.extend_from_slice(&img.data);
                }
                s.resize(k * ss * ss * 3, 0);
                (s, r.one_shot_box.to_xyxy().to_vec(), vec![1], r.moa_rgb.data)
            }
            None => (vec![0; k * ss * ss * 3], vec![0.0; 4], vec![0], obs.moa_rgb.data),
        };
        ObsParts {
            udo_rgb: obs.udo_rgb.data,
            udo_depth: obs.udo_depth.data,
            cloud: obs.cloud.into_iter().flatten().collect(),
            moa_rgb,
            supports,
            one_shot_box,
            has_label,
        }
    }

    /// Concatenates the parts of a batch, in order (one copy of each buffer).
    pub fn stack(parts: Vec<ObsParts>) -> ObsParts {
        fn cat<T: Clone>(parts: &[ObsParts], f: impl Fn(&ObsParts) -> &Vec<T>) -> Vec<T> {
            let mut out = Vec::with_capacity(parts.iter().map(|p| f(p).len()).sum());
            for p in parts {
                out.extend_from_slice(f(p));
            }
            out
        }
        ObsParts {
            udo_rgb: cat(&parts, |p| &p.udo_rgb),
            udo_depth: cat(&parts, |p| &p.udo_depth),
            cloud: cat(&parts, |p| &p.cloud),
            moa_rgb: cat(&parts, |p| &p.moa_rgb),
            supports: cat(&parts, |p| &p.supports),
            one_shot_box: cat(&parts, |p| &p.one_shot_box),
            has_label: cat(&parts, |p| &p.has_label),
        }
    }

    /// A dict of numpy arrays shaped as `spaces.rs` declares, with a leading
    /// batch axis of `batch` when given.
    pub fn into_dict<'py>(self, py: Python<'py>, cfg: &CellConfig, batch: Option<usize>) -> PyResult<Bound<'py, PyDict>> {
        let s = cfg.image_size as usize;
        let (k, ss) = (cfg.support_views, cfg.support_size as usize);
        let shape = |dims: &[usize]| -> Vec<usize> { batch.into_iter().chain(dims.iter().copied()).collect() };
        let d = PyDict::new(py);
        d.set_item("udo_rgb", PyArray1::from_vec(py, self.udo_rgb).reshape(shape(&[s, s, 3]))?)?;
        d.set_item("udo_depth", PyArray1::from_vec(py, self.udo_depth).reshape(shape(&[s, s]))?)?;
        d.set_item("cloud", PyArray1::from_vec(py, self.cloud).reshape(shape(&[cfg.cloud_points, 3]))?)?;
        d.set_item("moa_rgb", PyArray1::from_vec(py, self.moa_rgb).reshape(shape(&[s, s, 3]))?)?;
        d.set_item("supports", PyArray1::from_vec(py, self.supports).reshape(shape(&[k, ss, ss, 3]))?)?;
        d.set_item("one_shot_box", PyArray1::from_vec(py, self.one_shot_box).reshape(shape(&[4]))?)?;
        d.set_item("has_label", PyArray1::from_vec(py, self.has_label).reshape(shape(&[1]))?)?;
        Ok(d)
    }
}

/// A serde value as a Python object, through JSON.
pub fn to_py<'py>(py: Python<'py>, value: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(|e| BindError::Config(format!("serialising: {e}")))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// Parses a full [`CellConfig`] from JSON and validates it.
pub fn config(json: &str) -> Result<CellConfig, BindError> {
    let cfg: CellConfig = serde_json::from_str(json).map_err(|e| BindError::Config(e.to_string()))?;
    cfg.validate()?;
    Ok(cfg)
}

/// One row of an action in control mode `mode`:
/// `pose`: `x y z tilt azimuth yaw width [release_x release_y]` (`GorAction::tilted`);
/// `top_down`: `x y yaw width [release_x release_y]`; `proposer`: `index`.
pub fn command(mode: &str, row: &[f64]) -> Result<Command, BindError> {
    let v: Vec<f32> = row.iter().map(|&x| x as f32).collect();
    let release = |n: usize| -> Result<Option<[f32; 2]>, BindError> {
        match v.len() {
            l if l == n => Ok(None),
            l if l == n + 2 => Ok(Some([v[n], v[n + 1]])),
            l => Err(odip_env::EnvError::invalid("action", format!("<{l} values>"), format!("control mode {mode} takes {n} or {} values", n + 2)).into()),
        }
    };
    Ok(match mode {
        "pose" => {
            let release = release(7)?;
            for (f, x) in [("action.tilt", v[3]), ("action.azimuth", v[4]), ("action.yaw", v[5])] {
                odip_env::error::ensure_finite(f, x)?;
            }
            Command::Pose(GorAction { release, ..GorAction::tilted([v[0], v[1], v[2]], v[3], v[4], v[5], v[6]) })
        }
        "top_down" => {
            let release = release(4)?;
            Command::TopDown { x: v[0], y: v[1], yaw: v[2], width: v[3], release }
        }
        "proposer" => {
            release(1)?;
            let i = row[0];
            if !(i.is_finite() && i >= 0.0 && i.fract() == 0.0) {
                return Err(odip_env::EnvError::invalid("action", i, "a proposer index must be a non-negative integer").into());
            }
            Command::Proposer { index: i as usize, release: None }
        }
        other => return Err(BindError::Config(format!("unknown control mode {other:?}; known: pose, top_down, proposer"))),
    })
}
