//! `odip._core.Detector`: a detector checkpoint, converted. Use it through
//! `odip.detect`; this class only converts arrays and results.
use numpy::{PyReadonlyArray3, PyUntypedArrayMethods};
use odip_agent::detect::{evaluate_on, xyxy_to_xywh, AnyModel, BoxPredictor, Detection, ImageSet, SupportSet};
use odip_agent::AgentError;
use odip_env::image::RgbImage;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert;
use crate::errors::{catch, BindError};

/// A [`BindError::Detector`] naming `field`.
fn err(field: &'static str) -> impl Fn(AgentError) -> BindError {
    move |e| BindError::Detector(e.to_string(), Some(field))
}

/// Runs `f` with panics caught; a panic cannot leave the (read-only) model half-changed,
/// so it is reported as a plain detector error.
fn guarded<T>(f: impl FnOnce() -> Result<T, BindError>) -> Result<T, BindError> {
    catch(f).map_err(|e| match e {
        BindError::Panic(m) => BindError::Detector(format!("internal error (Rust panic): {m}"), None),
        e => e,
    })
}

/// `(H, W, 3)` uint8 → an RGB image (any strides).
fn to_image(a: &PyReadonlyArray3<'_, u8>, field: &'static str) -> Result<RgbImage, BindError> {
    let s = a.shape();
    if s[2] != 3 || s[0] == 0 || s[1] == 0 {
        return Err(BindError::Detector(format!("{field} must be an (H, W, 3) uint8 array, got shape {s:?}"), Some(field)));
    }
    let v = a.as_array();
    Ok(RgbImage { width: s[1] as u32, height: s[0] as u32, data: v.iter().copied().collect() })
}

fn detections_to_py<'py>(py: Python<'py>, dets: &[Detection]) -> PyResult<Vec<Bound<'py, PyDict>>> {
    dets.iter()
        .map(|d| {
            let o = PyDict::new(py);
            o.set_item("bbox", xyxy_to_xywh(d.bbox).map(|v| v as f64).to_vec())?;
            o.set_item("score", d.score as f64)?;
            o.set_item("category_id", d.category_id)?;
            Ok(o)
        })
        .collect()
}

fn load(path: &str) -> Result<AnyModel, BindError> {
    odip_agent::keep_freed_memory();
    guarded(|| AnyModel::load(path).map_err(err("model")))
}

/// COCO evaluation of `model` on `data_dir` as a dict (see `odip.detect.evaluate`).
fn evaluate_impl<'py>(py: Python<'py>, model: &AnyModel, data_dir: &str, supports: Option<String>, seed: u64, detections: bool) -> PyResult<Bound<'py, PyAny>> {
    let report = py.allow_threads(|| {
        guarded(|| {
            let test = ImageSet::load(data_dir).map_err(err("data_dir"))?;
            let sup = if model.needs_supports() {
                Some(SupportSet::from_spec(supports.as_deref(), &test, model.config().support_size, seed).map_err(err("supports"))?)
            } else {
                None
            };
            evaluate_on(model, &test, sup.as_ref()).map_err(err("model"))
        })
    })?;
    let out = convert::to_py(py, &report.summary)?;
    out.set_item("stats", report.summary.stats().to_vec())?;
    out.set_item("images_per_second", report.images_per_second)?;
    out.set_item("num_detections", report.detections.len())?;
    out.set_item("kind", model.kind())?;
    if detections {
        out.set_item("detections", convert::to_py(py, &report.detections)?)?;
    }
    Ok(out)
}

/// A loaded detector checkpoint of either kind.
#[pyclass(name = "Detector", module = "odip._core", frozen)]
pub struct PyDetector {
    model: AnyModel,
}

#[pymethods]
impl PyDetector {
    /// Loads `path.safetensors` + `path.json`.
    #[new]
    fn new(py: Python<'_>, path: &str) -> PyResult<Self> {
        Ok(PyDetector { model: py.allow_threads(|| load(path))? })
    }

    /// A detector from a checkpoint's two files' contents: `meta_json` (`NAME.json`) and
    /// `safetensors` (`NAME.safetensors`); nothing is written to disk.
    #[staticmethod]
    fn from_bytes(py: Python<'_>, meta_json: &str, safetensors: &[u8]) -> PyResult<Self> {
        let model = py.allow_threads(|| {
            odip_agent::keep_freed_memory();
            guarded(|| AnyModel::from_bytes(meta_json, safetensors).map_err(err("checkpoint")))
        })?;
        Ok(PyDetector { model })
    }

    /// `"fsod"` or `"conventional"`.
    #[getter]
    fn kind(&self) -> &'static str {
        self.model.kind()
    }

    /// The model's `DetectorConfig` as JSON.
    fn config_json(&self) -> PyResult<String> {
        serde_json::to_string(self.model.config()).map_err(|e| BindError::Detector(e.to_string(), None).into())
    }

    /// Boxes in `image`'s pixels. A few-shot model needs `supports` (crops of one
    /// category) and labels its boxes `category` (0 when `None`); a conventional model
    /// ignores `supports` and keeps only `category`'s boxes when it is given.
    #[pyo3(signature = (image, supports=None, category=None))]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        image: PyReadonlyArray3<'py, u8>,
        supports: Option<Vec<PyReadonlyArray3<'py, u8>>>,
        category: Option<u32>,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let img = to_image(&image, "image")?;
        let crops = supports.map(|v| v.iter().map(|a| to_image(a, "supports")).collect::<Result<Vec<_>, _>>()).transpose()?;
        let model = &self.model;
        let dets = py.allow_threads(|| {
            guarded(|| match model {
                AnyModel::FewShot(m) => {
                    let crops = crops.filter(|c| !c.is_empty()).ok_or_else(|| {
                        BindError::Detector("a few-shot detector needs supports: a non-empty list of (h, w, 3) uint8 crops".into(), Some("supports"))
                    })?;
                    m.net.detect(&img, &crops, category.unwrap_or(0)).map_err(err("image"))
                }
                AnyModel::Conventional(m) => {
                    let mut d = m.predict(&img, None).map_err(err("image"))?;
                    if let Some(c) = category {
                        if !m.net.category_ids().contains(&c) {
                            return Err(BindError::Detector(format!("category {c} is not one of the model's {:?}", m.net.category_ids()), Some("category")));
                        }
                        d.retain(|d| d.category_id == c);
                    }
                    Ok(d)
                }
            })
        })?;
        detections_to_py(py, &dets)
    }

    /// COCO evaluation on a dataset folder; see `odip.detect.evaluate`.
    #[pyo3(signature = (data_dir, supports=None, seed=0, detections=false))]
    fn evaluate<'py>(&self, py: Python<'py>, data_dir: &str, supports: Option<String>, seed: u64, detections: bool) -> PyResult<Bound<'py, PyAny>> {
        evaluate_impl(py, &self.model, data_dir, supports, seed, detections)
    }
}
