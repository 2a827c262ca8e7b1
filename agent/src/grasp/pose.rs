//! Grasp poses from axes, and grasp non-maximum suppression.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use odip_env::GorAction;

use super::policy::GraspCandidate;

/// The TCP rotation whose `z` is `approach` and whose `x` is `closing`
/// (re-orthogonalised against `approach`). Both need not be unit length.
pub fn rotation_from_axes(approach: &Vector3<f32>, closing: &Vector3<f32>) -> UnitQuaternion<f32> {
    let z = approach.normalize();
    let x = (closing - z * closing.dot(&z)).normalize();
    let y = z.cross(&x);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z])))
}

/// The action of a TCP at `position` with `rot`, opened to `width`.
pub fn action_from(position: Point3<f32>, rot: &UnitQuaternion<f32>, width: f32) -> GorAction {
    let q = rot.quaternion();
    GorAction { position: [position.x, position.y, position.z], orientation: [q.w, q.i, q.j, q.k], width, release: None }
}

/// The TCP pose of an action (unit rotation; zero quaternions give the identity).
pub fn action_pose(a: &GorAction) -> Isometry3<f32> {
    let [w, x, y, z] = a.orientation;
    let q = nalgebra::Quaternion::new(w, x, y, z);
    let rot = if q.norm() > 1e-6 { UnitQuaternion::from_quaternion(q) } else { UnitQuaternion::identity() };
    Isometry3::from_parts(Translation3::from(Vector3::from(a.position)), rot)
}

/// Rotation angle between two grasps, radians, counting the gripper's
/// symmetry (a half turn about the approach axis gives the same grasp).
pub fn grasp_angle(a: &UnitQuaternion<f32>, b: &UnitQuaternion<f32>) -> f32 {
    let flip = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f32::consts::PI);
    a.angle_to(b).min(a.angle_to(&(b * flip)))
}

/// Grasp NMS: candidates sorted best first; one is dropped when a kept one
/// lies within `dist` metres *and* `angle` radians of it. Keeps at most `max`.
pub fn grasp_nms(mut cands: Vec<GraspCandidate>, dist: f32, angle: f32, max: usize) -> Vec<GraspCandidate> {
    cands.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut nms = GraspNms::new(dist, angle, max);
    for c in cands {
        if nms.is_full() {
            break;
        }
        if !nms.suppresses(&action_pose(&c.action)) {
            nms.keep(c);
        }
    }
    nms.into_kept()
}

/// [`grasp_nms`] one candidate at a time, for a caller that produces candidates best
/// first and can skip the work of those a kept one suppresses (or stop once full).
pub struct GraspNms {
    kept: Vec<(GraspCandidate, Isometry3<f32>)>,
    dist: f32,
    angle: f32,
    max: usize,
}

impl GraspNms {
    pub fn new(dist: f32, angle: f32, max: usize) -> Self {
        GraspNms { kept: Vec::new(), dist, angle, max }
    }
    /// `max` candidates are kept.
    pub fn is_full(&self) -> bool {
        self.kept.len() >= self.max
    }
    /// A kept candidate lies within `dist` and `angle` of `pose`.
    pub fn suppresses(&self, pose: &Isometry3<f32>) -> bool {
        self.kept
            .iter()
            .any(|(_, k)| (k.translation.vector - pose.translation.vector).norm() < self.dist && grasp_angle(&k.rotation, &pose.rotation) < self.angle)
    }
    /// Keeps `c` (the caller checked [`Self::suppresses`] and [`Self::is_full`]).
    pub fn keep(&mut self, c: GraspCandidate) {
        let pose = action_pose(&c.action);
        self.kept.push((c, pose));
    }
    /// No candidate is kept yet.
    pub fn is_empty(&self) -> bool {
        self.kept.is_empty()
    }
    pub fn into_kept(self) -> Vec<GraspCandidate> {
        self.kept.into_iter().map(|(c, _)| c).collect()
    }
}
