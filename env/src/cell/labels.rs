//! What the robot works out from its own sensors: the one-shot box of a
//! released object (change detection between its B-table depth images before
//! and after the release, seeded at the projected release point), the pick box
//! of the grasped object in the UDO image (the same on the N-table, before the
//! grasp and after the GOR, seeded at the grasp point) and a free spot to release
//! on. None of them reads simulator ground truth.

use nalgebra::{Point2, Point3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::image::{DepthImage, PixelBox};
use crate::render::Camera;

/// A pixel counts as changed when the surface rose by more than this (metres).
pub const RISE_THRESHOLD: f32 = 0.004;
/// Smallest changed region accepted as the released object, pixels.
pub const MIN_REGION: usize = 12;
/// Largest depth step between neighbouring pixels of one surface in the pick box's
/// region growing (metres). Chosen on 61 GORs of `odip demo` (seeds 0 and 1, each
/// category, 10 steps; rendered by wgpu's GL backend, lavapipe not installed) against
/// the evaluation-only truth: the pick boxes' median IoU was 0.91 (79 % at IoU ≥ 0.7)
/// at 3 mm, 0.91 (74 %) at 4 mm, 0.94 (72 %) at 5 mm, 0.95 (67 %) at 7 mm; the
/// connected sunk region alone gave medians of 0.54–0.64 on three 12-step episodes.
/// With lavapipe (the renderer of the tests and the README), 3 mm: 60 GORs, median
/// 0.89, 77 % at IoU ≥ 0.7.
pub const SURFACE_STEP: f32 = 0.003;

/// The one-shot box: the connected region of risen depth that contains, or is
/// nearest to, the projection of the release point `release` (on the table top).
/// `None` when nothing rose (the object rolled out of view, say).
pub fn one_shot_box(before: &DepthImage, after: &DepthImage, camera: &Camera, release: Point3<f32>) -> Option<PixelBox> {
    let risen: Vec<bool> = before.data.iter().zip(&after.data).map(|(&b, &a)| a > 0.0 && (b == 0.0 || b - a > RISE_THRESHOLD)).collect();
    region_near(&risen, after.width as usize, after.height as usize, camera.project(&release)?.0)
}

/// The pick box: the grasped object's box in the UDO image, from the N-table depth
/// images before the grasp (`before`, the UDO depth) and after the GOR (`after`).
/// Where the object lay, the surface sank (what was beneath it shows); neighbours the
/// grasp pushed sank too where they were, often touching that region. So the box is of
/// the pixels grown from the projection of the grasp point `grasp` (or the sunk pixel
/// nearest it) over sunk pixels whose UDO depth steps by less than
/// [`SURFACE_STEP`] from a grown neighbour: one surface, the grasped object's, cut
/// from its neighbours at their depth edges. The robot's counterpart of the one-shot
/// box on the N-table: one box a GOR in the dense image. `None` when nothing sank
/// near the grasp or the grown region is smaller than [`MIN_REGION`].
pub fn pick_box(before: &DepthImage, after: &DepthImage, camera: &Camera, grasp: Point3<f32>) -> Option<PixelBox> {
    let (w, h) = (before.width as usize, before.height as usize);
    let sunk: Vec<bool> = before.data.iter().zip(&after.data).map(|(&b, &a)| b > 0.0 && (a == 0.0 || a - b > RISE_THRESHOLD)).collect();
    let (seed, _) = camera.project(&grasp)?;
    // the sunk pixel nearest the seed, within 15 % of the width
    let start = (0..w * h)
        .filter(|&p| sunk[p])
        .map(|p| (p, ((p % w) as f32 + 0.5 - seed.x).hypot((p / w) as f32 + 0.5 - seed.y)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .filter(|&(_, d)| d < w as f32 * 0.15)?
        .0;
    let d = &before.data;
    let mut seen = vec![false; w * h];
    let (n, b) = flood(w, h, start, &mut seen, |p, q| sunk[q] && (d[q] - d[p]).abs() < SURFACE_STEP, |_| {});
    (n >= MIN_REGION).then_some(b)
}

/// Fills the 4-connected region from `start` (a pixel of a `w × h` image), stepping
/// from a pixel `p` of it to an unseen neighbour `q` where `joins(p, q)`; marks the
/// region in `seen` and calls `visit` on each of its pixels. Returns its size and box.
fn flood(w: usize, h: usize, start: usize, seen: &mut [bool], joins: impl Fn(usize, usize) -> bool, mut visit: impl FnMut(usize)) -> (usize, PixelBox) {
    let (mut n, mut x0, mut y0, mut x1, mut y1) = (0usize, usize::MAX, usize::MAX, 0, 0);
    let mut stack = vec![start];
    seen[start] = true;
    while let Some(p) = stack.pop() {
        let (x, y) = (p % w, p / w);
        n += 1;
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        visit(p);
        let neighbours = [(x > 0).then(|| p - 1), (x + 1 < w).then(|| p + 1), (y > 0).then(|| p - w), (y + 1 < h).then(|| p + w)];
        for q in neighbours.into_iter().flatten() {
            if !seen[q] && joins(p, q) {
                seen[q] = true;
                stack.push(q);
            }
        }
    }
    (n, PixelBox { x0: x0 as f32, y0: y0 as f32, x1: x1 as f32 + 1.0, y1: y1 as f32 + 1.0 })
}

/// The box of the 4-connected region of `changed` (a `w × h` mask) of at least
/// [`MIN_REGION`] pixels nearest to `seed` (pixel coordinates), or `None` when the
/// nearest is farther than 15 % of the width.
fn region_near(changed: &[bool], w: usize, h: usize, seed: Point2<f32>) -> Option<PixelBox> {
    let mut seen = vec![false; w * h];
    let mut best: Option<(f32, PixelBox)> = None;
    for start in 0..w * h {
        if !changed[start] || seen[start] {
            continue;
        }
        let mut dmin = f32::MAX;
        let (n, b) = flood(
            w,
            h,
            start,
            &mut seen,
            |_, q| changed[q],
            |p| {
                dmin = dmin.min(((p % w) as f32 + 0.5 - seed.x).hypot((p / w) as f32 + 0.5 - seed.y));
            },
        );
        if n >= MIN_REGION && best.as_ref().is_none_or(|(d, _)| dmin < *d) {
            best = Some((dmin, b));
        }
    }
    // a region far from where the robot acted is not it
    best.filter(|(d, _)| *d < w as f32 * 0.15).map(|(_, b)| b)
}

/// A release spot on the table top (`table_z`) within `±half` of `centre`,
/// as far as possible from anything the robot's depth image shows standing on
/// the table. Candidates are drawn from `rng`.
pub fn free_spot(depth: &DepthImage, camera: &Camera, centre: Point2<f32>, half: f32, table_z: f32, rng: &mut ChaCha8Rng) -> Point2<f32> {
    let (w, h) = (depth.width, depth.height);
    // occupied: back-projected points standing more than 5 mm above the top
    let step = (w / 64).max(1);
    let mut occupied = Vec::new();
    for y in (0..h).step_by(step as usize) {
        for x in (0..w).step_by(step as usize) {
            let z = depth.get(x, y);
            if z > 0.0 {
                let p = camera.unproject_world(x as f32, y as f32, z);
                if p.z > table_z + 0.005 {
                    occupied.push(Point2::new(p.x, p.y));
                }
            }
        }
    }
    let mut best = (f32::MIN, centre);
    for _ in 0..96 {
        let c = Point2::new(centre.x + rng.random_range(-half..half), centre.y + rng.random_range(-half..half));
        let clearance = occupied.iter().map(|o| (o - c).norm()).fold(f32::MAX, f32::min);
        if clearance > best.0 {
            best = (clearance, c);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::Intrinsics;
    use nalgebra::Vector3;

    /// A 40² depth image of the table (1 m below the camera) with boxes of given depth.
    fn depth(rects: &[([usize; 4], f32)]) -> DepthImage {
        let mut data = vec![1.0; 40 * 40];
        for &([x0, y0, x1, y1], d) in rects {
            for y in y0..y1 {
                for x in x0..x1 {
                    data[y * 40 + x] = d;
                }
            }
        }
        DepthImage { width: 40, height: 40, data }
    }

    fn camera() -> Camera {
        let k = Intrinsics { width: 40, height: 40, fx: 40.0, fy: 40.0, cx: 20.0, cy: 20.0, near: 0.05, far: 10.0 };
        Camera::look_at(k, Point3::new(0.0, 0.0, 1.0), Point3::origin(), Vector3::y())
    }

    #[test]
    fn the_pick_box_is_the_grasped_surface_not_the_pushed_neighbour() {
        // the grasped object (top 5 cm up, under the grasp point on the optical axis)
        // touches a lower neighbour, which the grasp pushed 3 px to the right
        let before = depth(&[([12, 15, 22, 25], 0.95), ([22, 14, 30, 26], 0.96)]);
        let after = depth(&[([25, 14, 33, 26], 0.96)]);
        let grasp = Point3::new(0.0, 0.0, 0.05);
        let b = pick_box(&before, &after, &camera(), grasp).unwrap();
        assert_eq!((b.x0, b.y0, b.x1, b.y1), (12.0, 15.0, 22.0, 25.0));
        // the sunk region alone would have taken the neighbour's old pixels too
        let sunk: Vec<bool> = before.data.iter().zip(&after.data).map(|(&b, &a)| a - b > RISE_THRESHOLD).collect();
        let merged = region_near(&sunk, 40, 40, Point2::new(20.0, 20.0)).unwrap();
        assert_eq!((merged.x0, merged.x1), (12.0, 25.0));
        // nothing sank (a grasp that moved nothing): no box
        assert!(pick_box(&before, &before, &camera(), grasp).is_none());
        // something sank, but far from the grasp point: no box
        let far = depth(&[([0, 0, 4, 4], 0.95)]);
        assert!(pick_box(&far, &depth(&[]), &camera(), grasp).is_none());
    }
}
