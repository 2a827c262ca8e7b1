//! [`TopDownPolicy`]: grasp the highest thing in the cloud, straight down.
//!
//! Finds local tops of the N-table cloud (points above the table), takes the
//! points within 1.5 cm below each top and 3 cm around it, and closes the
//! fingers across the direction in which that patch is narrowest (principal
//! axes of its footprint). The TCP goes 1.5 cm below the top, never lower
//! than 1.4 cm above the table. Simple, fast, and blind to ground truth.

use nalgebra::{Matrix2, Vector2};
use odip_env::cell::ReachEnvelope;
use odip_env::{GorAction, Observation};

use super::policy::{GraspCandidate, GraspPolicy};
use crate::error::{AgentError, Result};

/// Tunables of [`TopDownPolicy`].
#[derive(Clone, Debug, PartialEq)]
pub struct TopDownPolicy {
    /// Height of the table top, metres. `0.0` by default.
    pub table_z: f32,
    /// Candidates returned. `8` by default.
    pub candidates: usize,
    /// Largest finger opening, metres. `0.085` by default.
    pub max_width: f32,
}

impl Default for TopDownPolicy {
    fn default() -> Self {
        TopDownPolicy { table_z: 0.0, candidates: 8, max_width: 0.085 }
    }
}

impl GraspPolicy for TopDownPolicy {
    fn name(&self) -> &str {
        "top-down"
    }

    fn propose(&mut self, obs: &Observation, envelope: &ReachEnvelope) -> Result<Vec<GraspCandidate>> {
        validate_cloud(&obs.cloud)?;
        let above: Vec<[f32; 3]> = obs.cloud.iter().copied().filter(|p| p[2] > self.table_z + 0.006).collect();
        let mut order: Vec<usize> = (0..above.len()).collect();
        order.sort_by(|&a, &b| above[b][2].total_cmp(&above[a][2]));
        let mut tops: Vec<[f32; 3]> = Vec::new();
        for &i in &order {
            let p = above[i];
            if tops.iter().all(|t| (t[0] - p[0]).hypot(t[1] - p[1]) > 0.035) {
                tops.push(p);
                if tops.len() == self.candidates {
                    break;
                }
            }
        }
        let mut out = Vec::new();
        for top in tops {
            let patch: Vec<Vector2<f32>> = above
                .iter()
                .filter(|p| p[2] > top[2] - 0.015 && (p[0] - top[0]).hypot(p[1] - top[1]) < 0.03)
                .map(|p| Vector2::new(p[0], p[1]))
                .collect();
            let n = patch.len().max(1) as f32;
            let mean = patch.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
            let cov = patch.iter().fold(Matrix2::zeros(), |a, p| {
                let d = p - mean;
                a + d * d.transpose()
            }) / n;
            let eig = cov.symmetric_eigen();
            let minor = if eig.eigenvalues[0] < eig.eigenvalues[1] { 0 } else { 1 };
            let axis = eig.eigenvectors.column(minor);
            let yaw = axis[1].atan2(axis[0]);
            let extent = patch.iter().map(|p| (p - mean).dot(&axis.into_owned()).abs()).fold(0.0f32, f32::max) * 2.0;
            let width = (extent + 0.035).clamp(0.03, self.max_width);
            let lim = envelope.xy_half;
            let (x, y) = (mean.x.clamp(-lim, lim), mean.y.clamp(-lim, lim));
            let z = (top[2] - 0.015).max(self.table_z + 0.014).min(self.table_z + envelope.z_max);
            out.push(GraspCandidate { action: GorAction::top_down(x, y, z, yaw, width), score: top[2] });
        }
        Ok(out)
    }
}

/// Rejects clouds a policy cannot work from.
pub fn validate_cloud(cloud: &[[f32; 3]]) -> Result<()> {
    if cloud.is_empty() {
        return Err(AgentError::InvalidCloud("the point cloud is empty".into()));
    }
    if let Some((i, p)) = cloud.iter().enumerate().find(|(_, p)| !p.iter().all(|v| v.is_finite())) {
        return Err(AgentError::InvalidCloud(format!("point {i} = {p:?} is not finite")));
    }
    Ok(())
}
