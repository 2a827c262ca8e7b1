//! `odip._core.grasp_eval`: the grasp-evaluation protocol of `odip grasp-eval`
//! ([`odip_agent::grasp::evaluate`]), with the GIL released while it runs.
use std::path::PathBuf;

use odip_agent::grasp::evaluate::{evaluate_grasping, GraspEvalConfig};
use odip_agent::grasp::BUILTIN;
use pyo3::prelude::*;

use crate::errors::{catch, BindError};

/// Runs every policy of `policies` on the same dense piles and writes the results into
/// `out`; returns `{"rows", "comparisons", "attempts", "results"}` as JSON text.
#[pyfunction]
#[pyo3(signature = (policies, out, piles=1, seed=0, attempt_cap=2.0, retry_radius=0.04, model=None))]
#[allow(clippy::too_many_arguments)]
pub fn grasp_eval(
    py: Python<'_>,
    policies: Vec<String>,
    out: PathBuf,
    piles: usize,
    seed: u64,
    attempt_cap: f32,
    retry_radius: f32,
    model: Option<PathBuf>,
) -> PyResult<String> {
    if policies.is_empty() {
        return Err(BindError::Argument("policies", "policies is empty: name at least one grasp policy".into()).into());
    }
    if let Some(p) = policies.iter().find(|p| !BUILTIN.contains(&p.as_str())) {
        return Err(BindError::Argument("policies", format!("unknown grasp policy {p:?}; known: {}", BUILTIN.join(", "))).into());
    }
    if piles == 0 {
        return Err(BindError::Argument("piles", "piles = 0: at least one pile a category is needed".into()).into());
    }
    if !(attempt_cap.is_finite() && attempt_cap > 0.0) {
        return Err(BindError::Argument("attempt_cap", format!("attempt_cap = {attempt_cap} must be a positive number")).into());
    }
    if !(retry_radius.is_finite() && retry_radius >= 0.0) {
        return Err(BindError::Argument("retry_radius", format!("retry_radius = {retry_radius} must be a non-negative number of metres")).into());
    }
    let cfg = GraspEvalConfig { policies, model, piles, seed, attempt_cap, retry_radius };
    let text = py.allow_threads(|| {
        catch(|| {
            let r = evaluate_grasping(&cfg, &out, &mut |_| {}).map_err(|e| BindError::Run(e.to_string()))?;
            let v = serde_json::json!({"rows": r.rows, "comparisons": r.comparisons, "attempts": r.attempts, "results": r.results});
            Ok(v.to_string())
        })
    })?;
    Ok(text)
}
