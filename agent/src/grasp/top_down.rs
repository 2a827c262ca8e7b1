//! [`TopDownPolicy`]: grasp the top face of the highest things, straight down.
//!
//! Works from the robot's own N-table depth image and camera calibration:
//! back-projects every pixel to a height map, takes the highest pixels
//! (at least 3.5 cm apart) as seeds, grows each seed over its smooth surface
//! (neighbours whose height differs by less than 3 mm, within 2 cm below the
//! seed and 5 cm around it), and closes the fingers across the direction in
//! which that face is narrowest (its principal axes), at its centroid. The TCP
//! goes [`TopDownPolicy::grasp_depth`] below the top, never lower than 1.4 cm above the table.
//! Simple, fast (a few milliseconds), and blind to ground truth.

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
    /// Largest height step between neighbouring pixels of one face, metres. `0.003` by default.
    pub smooth_step: f32,
    /// How far below the top the TCP goes, metres. `0.025` by default: about
    /// the centre of a can or bottle lying down, where the fingers hold best.
    pub grasp_depth: f32,
}

impl Default for TopDownPolicy {
    fn default() -> Self {
        TopDownPolicy { table_z: 0.0, candidates: 8, max_width: 0.085, smooth_step: 0.003, grasp_depth: 0.025 }
    }
}

impl GraspPolicy for TopDownPolicy {
    fn name(&self) -> &str {
        "top-down"
    }

    fn propose(&mut self, obs: &Observation, envelope: &ReachEnvelope) -> Result<Vec<GraspCandidate>> {
        validate_cloud(&obs.cloud)?;
        let depth = &obs.udo_depth;
        let cam = &obs.n_camera;
        let (w, h) = (depth.width as usize, depth.height as usize);
        if w * h == 0 || depth.data.len() != w * h {
            return Err(AgentError::InvalidCloud(format!("depth image {}x{} holds {} values", w, h, depth.data.len())));
        }
        // world points of every pixel (NaN where there is no depth or it is outside the envelope)
        let lim = envelope.xy_half;
        let pts: Vec<[f32; 3]> = (0..w * h)
            .map(|i| {
                let z = depth.data[i];
                if z <= 0.0 {
                    return [f32::NAN; 3];
                }
                let p = cam.unproject_world((i % w) as f32, (i / w) as f32, z);
                if p.x.abs() > lim - 0.005 || p.y.abs() > lim - 0.005 {
                    [f32::NAN; 3]
                } else {
                    [p.x, p.y, p.z]
                }
            })
            .collect();
        let mut order: Vec<usize> = (0..w * h).filter(|&i| pts[i][2] > self.table_z + 0.008).collect();
        order.sort_by(|&a, &b| pts[b][2].total_cmp(&pts[a][2]).then(a.cmp(&b)));
        let mut seeds: Vec<usize> = Vec::new();
        let mut used = vec![false; w * h];
        let mut out = Vec::new();
        let mut stack = Vec::new();
        for &s in &order {
            if out.len() == self.candidates {
                break;
            }
            if used[s] || seeds.iter().any(|&t| (pts[t][0] - pts[s][0]).hypot(pts[t][1] - pts[s][1]) < 0.035) {
                continue;
            }
            seeds.push(s);
            let top = pts[s];
            let mut face: Vec<Vector2<f32>> = Vec::new();
            stack.clear();
            stack.push(s);
            used[s] = true;
            while let Some(p) = stack.pop() {
                face.push(Vector2::new(pts[p][0], pts[p][1]));
                let (x, y) = (p % w, p / w);
                let nbrs = [(x > 0).then(|| p - 1), (x + 1 < w).then(|| p + 1), (y > 0).then(|| p - w), (y + 1 < h).then(|| p + w)];
                for q in nbrs.into_iter().flatten() {
                    let (a, b) = (pts[p], pts[q]);
                    if !used[q]
                        && b[2].is_finite()
                        && (a[2] - b[2]).abs() < self.smooth_step
                        && b[2] > top[2] - 0.02
                        && (b[0] - top[0]).hypot(b[1] - top[1]) < 0.05
                    {
                        used[q] = true;
                        stack.push(q);
                    }
                }
            }
            if face.len() < 6 {
                continue;
            }
            let n = face.len() as f32;
            let mean = face.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
            let cov = face.iter().fold(Matrix2::zeros(), |a, p| {
                let d = p - mean;
                a + d * d.transpose()
            }) / n;
            let eig = cov.symmetric_eigen();
            let minor = if eig.eigenvalues[0] < eig.eigenvalues[1] { 0 } else { 1 };
            let axis: Vector2<f32> = eig.eigenvectors.column(minor).into_owned();
            let yaw = axis.y.atan2(axis.x);
            let extent = face.iter().map(|p| (p - mean).dot(&axis).abs()).fold(0.0f32, f32::max) * 2.0;
            let width = (extent + 0.03).clamp(0.03, self.max_width);
            let (x, y) = (mean.x.clamp(-lim, lim), mean.y.clamp(-lim, lim));
            let z = (top[2] - self.grasp_depth).max(self.table_z + 0.014).min(self.table_z + envelope.z_max);
            out.push(GraspCandidate { action: GorAction::top_down(x, y, z, yaw, width), score: top[2] });
        }
        Ok(out)
    }
}

/// Fewer points than this and no policy can estimate normals or find a surface.
pub const MIN_CLOUD_POINTS: usize = 32;

/// Rejects clouds a policy cannot work from: empty, with fewer than
/// [`MIN_CLOUD_POINTS`] points, or holding a non-finite value.
pub fn validate_cloud(cloud: &[[f32; 3]]) -> Result<()> {
    if cloud.is_empty() {
        return Err(AgentError::InvalidCloud("the point cloud is empty".into()));
    }
    if cloud.len() < MIN_CLOUD_POINTS {
        return Err(AgentError::InvalidCloud(format!("the point cloud has {} points; at least {MIN_CLOUD_POINTS} are needed", cloud.len())));
    }
    if let Some((i, p)) = cloud.iter().enumerate().find(|(_, p)| !p.iter().all(|v| v.is_finite())) {
        return Err(AgentError::InvalidCloud(format!("point {i} = {p:?} is not finite")));
    }
    Ok(())
}
