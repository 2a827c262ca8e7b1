//! Pinhole cameras: intrinsics, pose, projection and back-projection.
//!
//! Convention (OpenCV): the camera frame has x to the right of the image, y
//! down, z forward along the optical axis. Pixel `(u, v)` has its centre at
//! `(u + 0.5, v + 0.5)`. Depth images hold metric z in the camera frame; 0 marks
//! pixels that see nothing (background beyond the far plane).

use nalgebra::{Isometry3, Matrix3, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    /// Near and far clip distances along z, metres.
    pub near: f32,
    pub far: f32,
}

impl Intrinsics {
    /// Square pixels, principal point at the image centre.
    pub fn centered(width: u32, height: u32, focal: f32, near: f32, far: f32) -> Self {
        Intrinsics { width, height, fx: focal, fy: focal, cx: width as f32 / 2.0, cy: height as f32 / 2.0, near, far }
    }

    /// From a vertical field of view in degrees.
    pub fn from_vfov(width: u32, height: u32, vfov_deg: f32, near: f32, far: f32) -> Self {
        let f = height as f32 / 2.0 / (vfov_deg.to_radians() / 2.0).tan();
        Self::centered(width, height, f, near, far)
    }

    /// The same camera at another resolution (focal lengths scale with width).
    pub fn resized(&self, width: u32, height: u32) -> Self {
        let sx = width as f32 / self.width as f32;
        let sy = height as f32 / self.height as f32;
        Intrinsics { width, height, fx: self.fx * sx, fy: self.fy * sy, cx: self.cx * sx, cy: self.cy * sy, ..*self }
    }

    /// The 3×3 matrix K.
    pub fn matrix(&self) -> Matrix3<f32> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }
}

/// A camera: intrinsics plus its pose in the world (`world_from_camera`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub intrinsics: Intrinsics,
    pub world_from_camera: Isometry3<f32>,
}

impl Camera {
    /// A camera at `eye` looking at `target`; `up` is the world direction that
    /// appears upwards in the image.
    pub fn look_at(intrinsics: Intrinsics, eye: Point3<f32>, target: Point3<f32>, up: Vector3<f32>) -> Self {
        let z = (target - eye).normalize();
        let mut x = z.cross(&up);
        if x.norm() < 1e-6 {
            x = z.cross(&Vector3::x());
        }
        let x = x.normalize();
        let y = z.cross(&x);
        let rot = Matrix3::from_columns(&[x, y, z]);
        let rotation = UnitQuaternion::from_matrix(&rot);
        Camera { intrinsics, world_from_camera: Isometry3::from_parts(Translation3::from(eye.coords), rotation) }
    }

    /// Camera position in the world.
    pub fn eye(&self) -> Point3<f32> {
        Point3::from(self.world_from_camera.translation.vector)
    }

    /// `camera_from_world`.
    pub fn view(&self) -> Isometry3<f32> {
        self.world_from_camera.inverse()
    }

    /// Projects a world point to continuous pixel coordinates and its depth (z).
    /// Returns `None` for points behind the camera.
    pub fn project(&self, p_world: &Point3<f32>) -> Option<(Point2<f32>, f32)> {
        let p = self.view() * p_world;
        if p.z <= 1e-6 {
            return None;
        }
        let k = &self.intrinsics;
        Some((Point2::new(k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy), p.z))
    }

    /// Back-projects pixel centre `(u, v)` with depth `z` to the camera frame.
    pub fn unproject_camera(&self, u: f32, v: f32, z: f32) -> Point3<f32> {
        let k = &self.intrinsics;
        Point3::new((u + 0.5 - k.cx) * z / k.fx, (v + 0.5 - k.cy) * z / k.fy, z)
    }

    /// Back-projects pixel centre `(u, v)` with depth `z` to the world frame.
    pub fn unproject_world(&self, u: f32, v: f32, z: f32) -> Point3<f32> {
        self.world_from_camera * self.unproject_camera(u, v, z)
    }
}
