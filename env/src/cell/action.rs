//! [`GorAction`]: one Grasp–Observe–Release command.

use nalgebra::{Point2, Point3, Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::layout::{ReachEnvelope, B_TABLE, N_TABLE};
use crate::error::{ensure_finite, EnvError, Result};

/// How far past `max_tilt_deg` an approach may be and still count as within
/// it: the f32 rounding of [`GorAction::tilted`] at the limit, with a margin.
const TILT_TOLERANCE_DEG: f32 = 1e-3;

/// One GOR: a 6-DoF grasp pose of the TCP (see [`crate::physics::Gripper`]
/// for the frame), the finger opening to approach with, and an optional
/// release point on the B-table (`None`: the robot picks a free spot from its
/// own B-table depth image).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GorAction {
    /// TCP position, world frame, metres.
    pub position: [f32; 3],
    /// TCP orientation as a quaternion `[w, x, y, z]` (normalised by the cell; must not be zero).
    pub orientation: [f32; 4],
    /// Finger opening during the approach, metres, in `(0, 0.085]`.
    pub width: f32,
    /// Release point `(x, y)` on the B-table, world frame.
    pub release: Option<[f32; 2]>,
}

impl GorAction {
    /// A top-down grasp: approach straight down, closing axis at `yaw` radians from world x.
    pub fn top_down(x: f32, y: f32, z: f32, yaw: f32, width: f32) -> Self {
        let q = top_down_rotation(yaw);
        GorAction { position: [x, y, z], orientation: [q.w, q.i, q.j, q.k], width, release: None }
    }

    /// A grasp whose approach axis leans `tilt` radians from straight down
    /// towards the world direction `azimuth` (radians from world x towards y),
    /// its closing axis turned by `yaw` about that approach axis; `tilt = 0`
    /// is [`GorAction::top_down`] with the same `yaw`. The parameterisation of
    /// the `pose` control mode: every `tilt` within the envelope's
    /// `max_tilt_deg` is a valid orientation, whatever `azimuth` and `yaw`.
    pub fn tilted(position: [f32; 3], tilt: f32, azimuth: f32, yaw: f32, width: f32) -> Self {
        // rotating -z about (sin az, -cos az, 0) by `tilt` leans it towards (cos az, sin az, 0)
        let axis = nalgebra::Unit::new_normalize(Vector3::new(azimuth.sin(), -azimuth.cos(), 0.0));
        let q = UnitQuaternion::from_axis_angle(&axis, tilt) * top_down_rotation(yaw);
        GorAction { position, orientation: [q.w, q.i, q.j, q.k], width, release: None }
    }

    /// The same action with a release point.
    pub fn with_release(mut self, x: f32, y: f32) -> Self {
        self.release = Some([x, y]);
        self
    }

    /// Checks the action against the reach envelope and the gripper's opening,
    /// naming the first bad field, and returns the unit rotation.
    pub fn validate(&self, envelope: &ReachEnvelope, max_opening: f32) -> Result<UnitQuaternion<f32>> {
        for (i, v) in self.position.iter().enumerate() {
            ensure_finite(&format!("action.position[{i}]"), *v)?;
        }
        for (i, v) in self.orientation.iter().enumerate() {
            ensure_finite(&format!("action.orientation[{i}]"), *v)?;
        }
        ensure_finite("action.width", self.width)?;
        let [x, y, z] = self.position;
        let (dx, dy, dz) = (x - N_TABLE.x, y - N_TABLE.y, z - N_TABLE.z);
        if dx.abs() > envelope.xy_half {
            return Err(EnvError::invalid("action.position[0]", x, format!("outside the reach envelope: |x - {}| must be <= {}", N_TABLE.x, envelope.xy_half)));
        }
        if dy.abs() > envelope.xy_half {
            return Err(EnvError::invalid("action.position[1]", y, format!("outside the reach envelope: |y - {}| must be <= {}", N_TABLE.y, envelope.xy_half)));
        }
        if dz < envelope.z_min || dz > envelope.z_max {
            return Err(EnvError::invalid(
                "action.position[2]",
                z,
                format!("outside the reach envelope: z must be within [{}, {}]", envelope.z_min, envelope.z_max),
            ));
        }
        let [w, qx, qy, qz] = self.orientation;
        let q = Quaternion::new(w, qx, qy, qz);
        if q.norm() < 1e-6 {
            return Err(EnvError::invalid("action.orientation", format!("{:?}", self.orientation), "the zero quaternion is no rotation"));
        }
        let rot = UnitQuaternion::from_quaternion(q);
        let approach = rot * Vector3::z();
        let tilt = approach.angle(&-Vector3::z()).to_degrees();
        // the tolerance absorbs f32 rounding of a pose built at the limit (`tilted`)
        if tilt > envelope.max_tilt_deg + TILT_TOLERANCE_DEG {
            return Err(EnvError::invalid(
                "action.orientation",
                format!("{:?}", self.orientation),
                format!("approach axis is {tilt:.1} deg from straight down; at most {} deg", envelope.max_tilt_deg),
            ));
        }
        if !(self.width > 0.0 && self.width <= max_opening + 1e-6) {
            return Err(EnvError::invalid("action.width", self.width, format!("must be within (0, {max_opening}] m")));
        }
        if let Some([rx, ry]) = self.release {
            ensure_finite("action.release[0]", rx)?;
            ensure_finite("action.release[1]", ry)?;
            if (rx - B_TABLE.x).abs() > envelope.release_half {
                return Err(EnvError::invalid(
                    "action.release[0]",
                    rx,
                    format!("must be within {} of the B-table centre x = {}", envelope.release_half, B_TABLE.x),
                ));
            }
            if (ry - B_TABLE.y).abs() > envelope.release_half {
                return Err(EnvError::invalid(
                    "action.release[1]",
                    ry,
                    format!("must be within {} of the B-table centre y = {}", envelope.release_half, B_TABLE.y),
                ));
            }
        }
        Ok(rot)
    }

    /// TCP position as a point.
    pub fn point(&self) -> Point3<f32> {
        Point3::from(self.position)
    }

    /// Release point as a point.
    pub fn release_point(&self) -> Option<Point2<f32>> {
        self.release.map(Point2::from)
    }
}

/// Rotation of a TCP that approaches straight down with its closing axis at `yaw` from world x.
pub fn top_down_rotation(yaw: f32) -> UnitQuaternion<f32> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI)
}
