//! [`GripperShape`]: the gripper's volume as parry cuboids, for checking a
//! grasp pose against the point cloud before the robot tries it.
//!
//! The shape is the two fingers at the pre-grasp opening and the palm
//! (geometry of [`GripperParameters`]), each box stretched back along the
//! approach axis by the approach stroke (the cell approaches from 10 cm
//! back), so a pose is rejected when anything lies in the path of the hand,
//! not only where it stops.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use odip_env::physics::GripperParameters;
use parry3d::query::PointQuery;
use parry3d::shape::Cuboid;

/// The boxes of the swept gripper in the TCP frame.
pub struct GripperShape {
    params: GripperParameters,
    /// Approach stroke the boxes are stretched by, metres. `0.10` by default (the cell's).
    pub stroke: f32,
    /// Points closer than this to a box count as a collision, metres. `0.003` by default
    /// (about the depth noise and the cloud's sampling).
    pub margin: f32,
}

impl GripperShape {
    pub fn new(params: GripperParameters) -> Self {
        GripperShape { params, stroke: 0.10, margin: 0.003 }
    }

    pub fn params(&self) -> &GripperParameters {
        &self.params
    }

    /// The boxes (pose in the TCP frame, cuboid) for a pad gap `opening`:
    /// two fingers then the palm.
    pub fn boxes(&self, opening: f32) -> [(Isometry3<f32>, Cuboid); 3] {
        let p = &self.params;
        let s = self.stroke / 2.0;
        let fh = p.finger_half();
        let ph = p.palm_half;
        let swept = |c: Point3<f32>, h: Vector3<f32>| {
            (Isometry3::from_parts(Translation3::new(c.x, c.y, c.z - s), UnitQuaternion::identity()), Cuboid::new(Vector3::new(h.x, h.y, h.z + s)))
        };
        [swept(p.finger_center(0, opening), fh), swept(p.finger_center(1, opening), fh), swept(p.palm_center(), Vector3::new(ph[0], ph[1], ph[2]))]
    }

    /// A ball (centre in the TCP frame, radius) holding the swept hand at every
    /// opening up to the largest, grown by `pad`: no point outside it is within
    /// `pad` of the hand, so a collision check needs only the points inside.
    pub fn bounding_ball(&self, pad: f32) -> (Point3<f32>, f32) {
        // the corners are affine in the opening, so its two ends bound every opening
        let corners: Vec<Point3<f32>> =
            [0.0, self.params.max_opening].into_iter().flat_map(|o| self.boxes(o)).flat_map(|(pose, c)| box_corners(&pose, &c.half_extents)).collect();
        let (lo, hi) = corners.iter().fold((Vector3::repeat(f32::MAX), Vector3::repeat(f32::MIN)), |(lo, hi), p| (lo.inf(&p.coords), hi.sup(&p.coords)));
        let centre = Point3::from((lo + hi) / 2.0);
        let r = corners.iter().map(|p| (p - centre).norm()).fold(0.0f32, f32::max);
        (centre, r + pad)
    }

    /// The world axis-aligned box (lowest, highest corner) holding the swept hand at
    /// `tcp` at each of `openings`, grown by `pad`: no point outside it is within
    /// `pad` of the hand at those openings. Tighter than [`Self::bounding_ball`] for one
    /// pose (a top-down hand's box is a tenth of the ball's columns).
    pub fn world_aabb(&self, tcp: &Isometry3<f32>, openings: &[f32], pad: f32) -> (Point3<f32>, Point3<f32>) {
        let (mut lo, mut hi) = (Vector3::repeat(f32::MAX), Vector3::repeat(f32::MIN));
        for &o in openings {
            for (pose, c) in self.boxes(o) {
                for q in box_corners(&pose, &c.half_extents) {
                    let p = tcp * q;
                    (lo, hi) = (lo.inf(&p.coords), hi.sup(&p.coords));
                }
            }
        }
        (Point3::from(lo - Vector3::repeat(pad)), Point3::from(hi + Vector3::repeat(pad)))
    }

    /// Clearance of the gripper at `tcp` (world) opened to `opening`: the
    /// smallest distance from a point of `points` to the hand, capped at
    /// `cap`; `None` when some point is within [`GripperShape::margin`] of it.
    pub fn clearance<'a>(&self, tcp: &Isometry3<f32>, opening: f32, points: impl Iterator<Item = &'a Point3<f32>>, cap: f32) -> Option<f32> {
        // the boxes are axis-aligned in the TCP frame (`boxes` places them with the
        // identity rotation), so a point's coordinates in a box's frame are a subtraction:
        // the values `inverse_transform_point` gives, without its quaternion rotation
        let boxes = self.boxes(opening).map(|(pose, cuboid)| {
            debug_assert!(pose.rotation == UnitQuaternion::identity(), "the hand's boxes are axis-aligned");
            (pose.translation.vector, cuboid)
        });
        let inv = tcp.inverse();
        let mut best = cap;
        for p in points {
            let local = inv * p;
            for (centre, cuboid) in &boxes {
                let q = Point3::from(local.coords - centre);
                // cheap reject before the exact query
                let h = cuboid.half_extents;
                if q.x.abs() > h.x + cap || q.y.abs() > h.y + cap || q.z.abs() > h.z + cap {
                    continue;
                }
                let d = cuboid.distance_to_local_point(&q, true);
                if d <= self.margin {
                    return None;
                }
                best = best.min(d);
            }
        }
        Some(best)
    }

    /// Whether the swept fingers at `tcp` (world), opened to `opening`, stay clear of the
    /// tray's walls: no part of the finger boxes (stretched back along the approach by
    /// the stroke, as in [`Self::collides`]) lower than `wall_top` (world z) lies beyond
    /// the square `|x|, |y| <= xy_half`, the reach envelope's footprint and the inside of
    /// the tray. The cloud (points within the footprint) shows a wall only as a thin
    /// sheet of points on its inner face, so a grasp *across a wall* would otherwise look
    /// clear. Exact for the boxes: the lowest point of a box beyond a wall's plane is a
    /// corner beyond it or where an edge crosses it. The palm is left out: in the cell it
    /// is kinematic and passes through the fixed walls, where the dynamic fingers are
    /// stopped by them (with the palm in, `grasp-eval` cleared fewer piles, 2026-12-20).
    pub fn clear_of_walls(&self, tcp: &Isometry3<f32>, opening: f32, xy_half: f32, wall_top: f32) -> bool {
        self.boxes(opening)[..2].iter().all(|(pose, cuboid)| {
            let corners = box_corners(pose, &cuboid.half_extents).map(|q| tcp * q);
            // how far each corner is beyond each wall's inner plane (x > h, x < -h, y > h, y < -h)
            (0..4).all(|wall| {
                let beyond = |q: &Point3<f32>| match wall {
                    0 => q.x - xy_half,
                    1 => -q.x - xy_half,
                    2 => q.y - xy_half,
                    _ => -q.y - xy_half,
                };
                let d: [f32; 8] = std::array::from_fn(|i| beyond(&corners[i]));
                let low_corner = (0..8).any(|i| d[i] > 0.0 && corners[i].z < wall_top);
                // the 12 edges join corners that differ in one bit (see `box_corners`)
                let low_crossing = (0..8).flat_map(|i| [1, 2, 4].map(move |b| (i, i | b))).filter(|&(i, j)| i != j).any(|(i, j)| {
                    if (d[i] > 0.0) == (d[j] > 0.0) {
                        return false;
                    }
                    let t = d[i] / (d[i] - d[j]);
                    corners[i].z + t * (corners[j].z - corners[i].z) < wall_top
                });
                !low_corner && !low_crossing
            })
        })
    }

    /// Whether any point is inside (or within the margin of) the hand.
    pub fn collides<'a>(&self, tcp: &Isometry3<f32>, opening: f32, points: impl Iterator<Item = &'a Point3<f32>>) -> bool {
        self.clearance(tcp, opening, points, self.margin * 2.0).is_none()
    }
}

/// The eight corners of a box of half extents `h` placed at `pose`. Corner `i` takes
/// `+h` along x, y, z where bit 0, 1, 2 of `i` is set, so the box's 12 edges join the
/// corners whose indices differ in one bit.
pub fn box_corners(pose: &Isometry3<f32>, h: &Vector3<f32>) -> [Point3<f32>; 8] {
    std::array::from_fn(|i| pose * Point3::new(if i & 1 == 0 { -h.x } else { h.x }, if i & 2 == 0 { -h.y } else { h.y }, if i & 4 == 0 { -h.z } else { h.z }))
}
