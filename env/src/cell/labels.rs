//! What the robot works out from its own sensors: the one-shot box of a
//! released object (change detection between its B-table depth images before
//! and after the release, seeded at the projected release point) and a free
//! spot to release on. Neither reads simulator ground truth.

use nalgebra::{Point2, Point3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::image::{DepthImage, PixelBox};
use crate::render::Camera;

/// A pixel counts as changed when the surface rose by more than this (metres).
pub const RISE_THRESHOLD: f32 = 0.004;
/// Smallest changed region accepted as the released object, pixels.
pub const MIN_REGION: usize = 12;

/// The one-shot box: the connected region of risen depth that contains, or is
/// nearest to, the projection of the release point `release` (on the table top).
/// `None` when nothing rose (the object rolled out of view, say).
pub fn one_shot_box(before: &DepthImage, after: &DepthImage, camera: &Camera, release: Point3<f32>) -> Option<PixelBox> {
    let (w, h) = (after.width as usize, after.height as usize);
    let risen: Vec<bool> = (0..w * h)
        .map(|i| {
            let (b, a) = (before.data[i], after.data[i]);
            a > 0.0 && (b == 0.0 || b - a > RISE_THRESHOLD)
        })
        .collect();
    let (seed, _) = camera.project(&release)?;
    // label connected components (4-neighbour), pick the one nearest the seed
    let mut label = vec![0u32; w * h];
    let mut best: Option<(f32, PixelBox)> = None;
    let mut next = 1;
    let mut stack = Vec::new();
    for start in 0..w * h {
        if !risen[start] || label[start] != 0 {
            continue;
        }
        let (mut n, mut x0, mut y0, mut x1, mut y1, mut dmin) = (0usize, usize::MAX, usize::MAX, 0, 0, f32::MAX);
        label[start] = next;
        stack.push(start);
        while let Some(p) = stack.pop() {
            let (x, y) = (p % w, p / w);
            n += 1;
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
            let d = (x as f32 + 0.5 - seed.x).hypot(y as f32 + 0.5 - seed.y);
            dmin = dmin.min(d);
            let mut push = |q: usize| {
                if risen[q] && label[q] == 0 {
                    label[q] = next;
                    stack.push(q);
                }
            };
            if x > 0 { push(p - 1); }
            if x + 1 < w { push(p + 1); }
            if y > 0 { push(p - w); }
            if y + 1 < h { push(p + w); }
        }
        next += 1;
        if n >= MIN_REGION && best.as_ref().is_none_or(|(d, _)| dmin < *d) {
            best = Some((dmin, PixelBox { x0: x0 as f32, y0: y0 as f32, x1: x1 as f32 + 1.0, y1: y1 as f32 + 1.0 }));
        }
    }
    // a region far from where the robot put the object is not it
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
