//! Point clouds by back-projection of a depth image.

use nalgebra::{Isometry3, Point3};
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;

use crate::image::DepthImage;
use crate::render::Camera;

/// Which frame cloud points are expressed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CloudFrame {
    Camera,
    World,
}

/// Every pixel with depth, back-projected (row-major order).
pub fn back_project(depth: &DepthImage, camera: &Camera, frame: CloudFrame) -> Vec<Point3<f32>> {
    let to_world = match frame {
        CloudFrame::Camera => Isometry3::identity(),
        CloudFrame::World => camera.world_from_camera,
    };
    let mut out = Vec::with_capacity(depth.data.len());
    for y in 0..depth.height {
        for x in 0..depth.width {
            let z = depth.get(x, y);
            if z > 0.0 {
                out.push(to_world * camera.unproject_camera(x as f32, y as f32, z));
            }
        }
    }
    out
}

/// A fixed-size sample of `points`: `n` distinct points drawn by `rng` when
/// there are enough, otherwise every point then repeats drawn by `rng`.
/// Empty input gives an empty cloud.
pub fn sample_fixed(points: &[Point3<f32>], n: usize, rng: &mut ChaCha8Rng) -> Vec<Point3<f32>> {
    if points.is_empty() {
        return Vec::new();
    }
    if points.len() >= n {
        let mut idx = sample(rng, points.len(), n).into_vec();
        idx.sort_unstable();
        idx.into_iter().map(|i| points[i]).collect()
    } else {
        let mut out = points.to_vec();
        while out.len() < n {
            let i = rand::Rng::random_range(rng, 0..points.len());
            out.push(points[i]);
        }
        out
    }
}
