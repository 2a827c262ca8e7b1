//! Privileged ground truth, for evaluation only.
//!
//! Nothing here is part of an observation: a policy or a learner that reads
//! [`GroundTruth`] is cheating. The cell exposes it through
//! [`crate::Cell::privileged_ground_truth`], whose name says so, and the
//! dataset generators use it to write annotations.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

use super::layout::Table;
use super::scene::{Scene, FIXTURE_ID};
use crate::image::PixelBox;
use crate::objects::Category;
use crate::render::{Camera, Frame};

/// Instances whose visible fraction is below this are marked `heavily_occluded`.
pub const HEAVY_OCCLUSION: f32 = 0.2;

/// Ground truth of one instance in one image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InstanceTruth {
    pub instance_id: u32,
    pub category: Category,
    /// Tight box of the visible mask; `None` when no pixel is visible.
    pub tight_box: Option<PixelBox>,
    /// Box of the projected 3D hull (occlusion ignored), clipped to the image.
    pub amodal_box: PixelBox,
    /// Visible pixels / pixels of the projected hull's silhouette, in `[0, 1]`.
    pub visibility: f32,
    /// Visible pixels.
    pub visible_pixels: u32,
    /// `visibility < HEAVY_OCCLUSION`: evaluation ignores these instances.
    pub heavily_occluded: bool,
}

/// Ground truth of one table image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    pub table: Table,
    pub width: u32,
    pub height: u32,
    pub instances: Vec<InstanceTruth>,
    /// Per-pixel instance id (0 background, fixtures zeroed).
    pub mask: Vec<u32>,
}

impl GroundTruth {
    /// Truth of the objects on `table` as seen in `frame` from `camera`.
    pub fn from_frame(scene: &Scene, table: Table, frame: &Frame, camera: &Camera) -> GroundTruth {
        let (w, h) = (frame.width, frame.height);
        let mut stats: HashMap<u32, (u32, u32, u32, u32, u32)> = HashMap::new();
        let mut mask = frame.ids.clone();
        for (p, id) in mask.iter_mut().enumerate() {
            if *id >= FIXTURE_ID {
                *id = 0;
                continue;
            }
            if *id == 0 {
                continue;
            }
            let (x, y) = ((p as u32) % w, (p as u32) / w);
            let e = stats.entry(*id).or_insert((0, u32::MAX, u32::MAX, 0, 0));
            e.0 += 1;
            e.1 = e.1.min(x);
            e.2 = e.2.min(y);
            e.3 = e.3.max(x);
            e.4 = e.4.max(y);
        }
        let mut instances = Vec::new();
        for i in scene.on_table(table) {
            let o = &scene.objects[i];
            let pts: Vec<Point2<f32>> = scene.hull_points_world(i).iter().filter_map(|p| camera.project(p).map(|(q, _)| q)).collect();
            if pts.len() < 3 {
                continue;
            }
            let (mut lo, mut hi) = (Point2::new(f32::MAX, f32::MAX), Point2::new(f32::MIN, f32::MIN));
            for q in &pts {
                lo = lo.inf(q);
                hi = hi.sup(q);
            }
            let amodal = PixelBox { x0: lo.x, y0: lo.y, x1: hi.x, y1: hi.y }.clipped(w, h);
            if amodal.area() <= 0.0 {
                continue;
            }
            let silhouette = convex_hull_area(&pts).max(1.0);
            let (n, tight) = match stats.get(&o.instance_id) {
                Some(&(n, x0, y0, x1, y1)) => (n, Some(PixelBox { x0: x0 as f32, y0: y0 as f32, x1: x1 as f32 + 1.0, y1: y1 as f32 + 1.0 })),
                None => (0, None),
            };
            let visibility = (n as f32 / silhouette).min(1.0);
            instances.push(InstanceTruth {
                instance_id: o.instance_id,
                category: o.category,
                tight_box: tight,
                amodal_box: amodal,
                visibility,
                visible_pixels: n,
                heavily_occluded: visibility < HEAVY_OCCLUSION,
            });
        }
        GroundTruth { table, width: w, height: h, instances, mask }
    }

    /// The truth of one instance.
    pub fn instance(&self, id: u32) -> Option<&InstanceTruth> {
        self.instances.iter().find(|t| t.instance_id == id)
    }
}

/// Area of the convex hull of 2D points (monotone chain).
pub fn convex_hull_area(points: &[Point2<f32>]) -> f32 {
    let mut p: Vec<(f32, f32)> = points.iter().map(|q| (q.x, q.y)).collect();
    p.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    if p.len() < 3 {
        return 0.0;
    }
    let cross = |o: (f32, f32), a: (f32, f32), b: (f32, f32)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
    let mut hull: Vec<(f32, f32)> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(f32, f32)>> = if pass == 0 { Box::new(p.iter()) } else { Box::new(p.iter().rev()) };
        for &q in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    let mut a = 0.0;
    for i in 0..hull.len() {
        let (x0, y0) = hull[i];
        let (x1, y1) = hull[(i + 1) % hull.len()];
        a += x0 * y1 - x1 * y0;
    }
    a.abs() / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit square (with an interior point) has hull area 1.
    #[test]
    fn hull_area_of_square() {
        let pts = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.5, 0.5)].map(|(x, y)| Point2::new(x, y));
        assert!((convex_hull_area(&pts) - 1.0).abs() < 1e-6);
    }
}
