//! The fine stage's grasp-quality head: the chance that one decoded grasp holds,
//! from the heights of the cloud where its fingers go.
//!
//! The backbone sees about 3 cm around a point (two EdgeConv layers over 12
//! neighbours), less than the hand: whether a finger lands on a neighbour 4 cm
//! away, or whether the object is narrower than the opening along the closing
//! axis, is outside its view. So each decoded grasp (its TCP, closing axis,
//! tilt and opening, after the fine offsets) is scored again by a small MLP
//! over [`QUALITY_FEATURES`] numbers read from the cloud's [`HeightField`]:
//! the TCP's height, tilt and opening, how far the pile's top is above the
//! TCP, and the highest point within 8 mm of 25 spots on a cross along the
//! closing axis and across it (0 to 6 cm out, both ways), of the two finger
//! spots and of four spots around each finger's footprint (its two edges, just
//! outside and just inside its pad), each relative to the TCP. It is trained on
//! executed trials (each trial's own grasp and outcome, mirrored both ways, since
//! the gripper is symmetric): first the network's, then trials of the policy's own
//! proposals. The policy ranks by it. A checkpoint may hold several heads
//! ([`C2fConfig::quality_heads`](super::C2fConfig::quality_heads)), each with its own
//! initial weights and minibatches; the ensemble's score is the sigmoid of their mean
//! logit (single heads trained alike differ a lot in the success they give).
//!
//! Measured on held-out trials of the hand-written proposers (10 %): the network's
//! score at a trial's points and bin has an AUC of 0.686 against the outcome, the
//! TCP's height alone 0.687, the quality head 0.906. On the shipped checkpoint's
//! held-out trials, on-policy ones and harder to tell apart, its four heads have
//! 0.834–0.844 and their ensemble 0.853 (see `models/grasp/README.md`).

use candle_core::{Device, Tensor};
use candle_nn::{linear, Linear, Module, VarBuilder};
use nalgebra::{Isometry3, Point3, Vector2, Vector3};

use crate::error::Result;

/// Offsets of the profile spots from the TCP along each half-axis, metres.
const OFFSETS: [f32; 6] = [0.01, 0.02, 0.03, 0.04, 0.05, 0.06];
/// Radius of the disc whose highest point a spot reads, metres.
const SPOT_RADIUS: f32 = 0.008;
/// Heights are given in units of this many metres.
const HEIGHT_UNIT: f32 = 0.05;
/// Numbers per grasp: TCP height, tilt, opening, pile top, 25 cross spots, 2 finger
/// spots and 4 around each finger's footprint.
pub const QUALITY_FEATURES: usize = 4 + 1 + 4 * OFFSETS.len() + 2 + 8;
/// Half the finger's width across the closing axis, and how far inside and outside
/// its pad the footprint spots are, metres.
const FINGER_HALF_WIDTH: f32 = 0.011;
const FINGER_REACH: f32 = 0.008;
const HIDDEN: usize = 64;

/// Points farther than this from the cloud's median in x or y are left out of a
/// [`HeightField`] (stray points; the cell's tray is 0.35 m across), metres.
const FIELD_HALF_SPAN: f32 = 2.0;

/// The cloud's points in 8 mm columns, for the highest point within a disc.
pub struct HeightField {
    origin: Vector2<f32>,
    nx: usize,
    ny: usize,
    /// Per column, the heights and xy of its points.
    cells: Vec<Vec<[f32; 3]>>,
    /// The table top: the height where there are no points.
    floor: f32,
    top: f32,
}

impl HeightField {
    /// The field of `points` over a table at height `floor`. Non-finite points, and
    /// those more than 2 m from the median in x or y, are left out.
    pub fn new(points: &[Point3<f32>], floor: f32) -> Self {
        let finite: Vec<&Point3<f32>> = points.iter().filter(|p| p.x.is_finite() && p.y.is_finite() && p.z.is_finite()).collect();
        let empty = HeightField { origin: Vector2::zeros(), nx: 0, ny: 0, cells: Vec::new(), floor, top: floor };
        if finite.is_empty() {
            return empty;
        }
        let median = |f: fn(&Point3<f32>) -> f32| {
            let mut v: Vec<f32> = finite.iter().map(|p| f(p)).collect();
            let m = v.len() / 2;
            *v.select_nth_unstable_by(m, f32::total_cmp).1
        };
        let centre = Vector2::new(median(|p| p.x), median(|p| p.y));
        let kept: Vec<&Point3<f32>> =
            finite.into_iter().filter(|p| (p.x - centre.x).abs() <= FIELD_HALF_SPAN && (p.y - centre.y).abs() <= FIELD_HALF_SPAN).collect();
        let (mut lo, mut hi) = (Vector2::repeat(f32::MAX), Vector2::repeat(f32::MIN));
        let mut top = floor;
        for p in &kept {
            lo = lo.inf(&p.xy().coords);
            hi = hi.sup(&p.xy().coords);
            top = top.max(p.z);
        }
        if kept.is_empty() {
            return empty;
        }
        // at most 4 m / 8 mm + 1 = 501 columns a side
        let nx = ((hi.x - lo.x) / SPOT_RADIUS) as usize + 1;
        let ny = ((hi.y - lo.y) / SPOT_RADIUS) as usize + 1;
        let mut cells = vec![Vec::new(); nx * ny];
        let mut hf = HeightField { origin: lo, nx, ny, cells: Vec::new(), floor, top };
        for p in kept {
            let (i, j) = hf.cell(p.x, p.y);
            cells[j * nx + i].push([p.x, p.y, p.z]);
        }
        hf.cells = cells;
        hf
    }

    fn cell(&self, x: f32, y: f32) -> (usize, usize) {
        let i = ((x - self.origin.x) / SPOT_RADIUS).floor().clamp(0.0, (self.nx - 1) as f32) as usize;
        let j = ((y - self.origin.y) / SPOT_RADIUS).floor().clamp(0.0, (self.ny - 1) as f32) as usize;
        (i, j)
    }

    /// The highest point of the cloud (at least the table's height).
    pub fn top(&self) -> f32 {
        self.top
    }

    /// The height of the table the field was built over.
    pub fn floor(&self) -> f32 {
        self.floor
    }

    /// The highest z of the points less than 8 mm from `(x, y)` in the plane, or the
    /// table's height where there are none or all are lower.
    pub fn max_near(&self, x: f32, y: f32) -> f32 {
        let mut best = self.floor;
        if self.nx == 0 {
            return best;
        }
        let cx = (x - self.origin.x) / SPOT_RADIUS;
        let cy = (y - self.origin.y) / SPOT_RADIUS;
        // columns touching the disc; none when the disc misses the grid
        let (i0, i1) = ((cx - 1.0).floor(), (cx + 1.0).floor());
        let (j0, j1) = ((cy - 1.0).floor(), (cy + 1.0).floor());
        if i1 < 0.0 || j1 < 0.0 || i0 >= self.nx as f32 || j0 >= self.ny as f32 {
            return best;
        }
        let r2 = SPOT_RADIUS * SPOT_RADIUS;
        for j in (j0.max(0.0) as usize)..=(j1.min((self.ny - 1) as f32) as usize) {
            for i in (i0.max(0.0) as usize)..=(i1.min((self.nx - 1) as f32) as usize) {
                for p in &self.cells[j * self.nx + i] {
                    let (dx, dy) = (p[0] - x, p[1] - y);
                    if dx * dx + dy * dy < r2 && p[2] > best {
                        best = p[2];
                    }
                }
            }
        }
        best
    }
}

/// The [`QUALITY_FEATURES`] numbers of a grasp at `pose` (TCP frame: x the closing
/// axis, z the approach) opened to `width`. Heights are relative to the TCP, and the
/// TCP's own to the field's table.
pub fn grasp_features(hf: &HeightField, pose: &Isometry3<f32>, width: f32) -> [f32; QUALITY_FEATURES] {
    let tcp = pose.translation.vector;
    let x = pose.rotation * Vector3::x();
    let a = pose.rotation * Vector3::z();
    let along = Vector2::new(x.x, x.y);
    let along = if along.norm() > 1e-6 { along.normalize() } else { Vector2::x() };
    let across = Vector2::new(-along.y, along.x);
    let rel = |dx: Vector2<f32>| (hf.max_near(tcp.x + dx.x, tcp.y + dx.y) - tcp.z) / HEIGHT_UNIT;
    let mut f = [0.0f32; QUALITY_FEATURES];
    f[0] = (tcp.z - hf.floor()) / HEIGHT_UNIT;
    f[1] = (-a.z).clamp(-1.0, 1.0).acos();
    f[2] = width / 0.085;
    f[3] = (hf.top() - tcp.z) / HEIGHT_UNIT;
    f[4] = rel(Vector2::zeros());
    let n = OFFSETS.len();
    for (k, &d) in OFFSETS.iter().enumerate() {
        f[5 + k] = rel(along * d);
        f[5 + n + k] = rel(-along * d);
        f[5 + 2 * n + k] = rel(across * d);
        f[5 + 3 * n + k] = rel(-across * d);
    }
    f[5 + 4 * n] = rel(along * (width / 2.0));
    f[6 + 4 * n] = rel(-along * (width / 2.0));
    // each finger's footprint: its two edges across the axis, just outside and just inside its pad
    for (side, s) in [(0, 1.0f32), (1, -1.0)] {
        let pad = along * (s * width / 2.0);
        let o = 7 + 4 * n + 4 * side;
        f[o] = rel(pad + across * FINGER_HALF_WIDTH);
        f[o + 1] = rel(pad - across * FINGER_HALF_WIDTH);
        f[o + 2] = rel(pad + along * (s * FINGER_REACH));
        f[o + 3] = rel(pad - along * (s * FINGER_REACH));
    }
    f
}

/// The same grasp seen from its mirror images: the closing axis reversed (`flip_x`)
/// and/or the cross axis reversed (`flip_y`). The gripper is symmetric, so all four
/// hold or fail alike.
pub fn mirrored(f: &[f32; QUALITY_FEATURES], flip_x: bool, flip_y: bool) -> [f32; QUALITY_FEATURES] {
    let n = OFFSETS.len();
    let mut g = *f;
    if flip_x {
        for k in 0..n {
            g.swap(5 + k, 5 + n + k);
        }
        g.swap(5 + 4 * n, 6 + 4 * n);
        for k in 0..4 {
            g.swap(7 + 4 * n + k, 11 + 4 * n + k);
        }
    }
    if flip_y {
        for k in 0..n {
            g.swap(5 + 2 * n + k, 5 + 3 * n + k);
        }
        for side in 0..2 {
            g.swap(7 + 4 * n + 4 * side, 8 + 4 * n + 4 * side);
        }
    }
    g
}

/// The MLP: features → 64 → 64 → logit.
pub(crate) struct QualityHead {
    l1: Linear,
    l2: Linear,
    out: Linear,
}

impl QualityHead {
    pub(crate) fn new(vb: VarBuilder) -> Result<Self> {
        Ok(QualityHead { l1: linear(QUALITY_FEATURES, HIDDEN, vb.pp("l1"))?, l2: linear(HIDDEN, HIDDEN, vb.pp("l2"))?, out: linear(HIDDEN, 1, vb.pp("out"))? })
    }

    /// `[M, QUALITY_FEATURES]` → logits `[M]`.
    pub(crate) fn forward(&self, f: &Tensor) -> Result<Tensor> {
        let h = self.l2.forward(&self.l1.forward(f)?.relu()?)?.relu()?;
        Ok(self.out.forward(&h)?.squeeze(1)?)
    }

    /// Logits of rows of features.
    pub(crate) fn logits(&self, rows: &[[f32; QUALITY_FEATURES]]) -> Result<Vec<f32>> {
        if rows.is_empty() {
            return Ok(Vec::new());
        }
        let flat: Vec<f32> = rows.iter().flatten().copied().collect();
        let t = Tensor::from_vec(flat, (rows.len(), QUALITY_FEATURES), &Device::Cpu)?;
        Ok(self.forward(&t)?.to_vec1()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_near_is_the_brute_force_disc() {
        let mut pts = Vec::new();
        let mut s = 7u32;
        let mut r = || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f32 / (1u32 << 24) as f32
        };
        for _ in 0..3000 {
            pts.push(Point3::new(r() * 0.3 - 0.15, r() * 0.3 - 0.15, r() * 0.1 - 0.01));
        }
        let hf = HeightField::new(&pts, 0.0);
        for _ in 0..500 {
            let (x, y) = (r() * 0.4 - 0.2, r() * 0.4 - 0.2);
            let brute = pts.iter().filter(|p| (p.x - x).powi(2) + (p.y - y).powi(2) < SPOT_RADIUS * SPOT_RADIUS).map(|p| p.z).fold(0.0f32, f32::max);
            assert_eq!(hf.max_near(x, y), brute, "at ({x}, {y})");
        }
        assert_eq!(hf.top(), pts.iter().map(|p| p.z).fold(0.0f32, f32::max));
        // stray points far off, huge or not finite, change nothing near the pile
        let mut stray = pts.clone();
        stray.extend([Point3::new(-1000.0, 3.0, 5.0), Point3::new(1e30, -1e30, 0.0), Point3::new(f32::NAN, 0.0, 0.0), Point3::new(0.0, f32::INFINITY, 0.0)]);
        let hs = HeightField::new(&stray, 0.0);
        for (x, y) in [(0.0, 0.0), (0.1, -0.05), (-0.12, 0.13)] {
            assert_eq!(hs.max_near(x, y), hf.max_near(x, y));
        }
        // a raised table: the floor where there are no points, and at least the top
        let raised = HeightField::new(&pts, 0.5);
        assert_eq!((raised.max_near(5.0, 5.0), raised.top()), (0.5, 0.5));
        assert_eq!(HeightField::new(&[], 0.1).max_near(0.0, 0.0), 0.1);
    }

    #[test]
    fn mirroring_twice_is_the_identity_and_swaps_the_fingers() {
        let pts: Vec<Point3<f32>> = (0..400).map(|i| Point3::new((i % 20) as f32 * 0.005, (i / 20) as f32 * 0.005, (i % 7) as f32 * 0.004)).collect();
        let hf = HeightField::new(&pts, 0.0);
        let pose = Isometry3::translation(0.04, 0.05, 0.01);
        let f = grasp_features(&hf, &pose, 0.06);
        assert_eq!(mirrored(&mirrored(&f, true, true), true, true), f);
        let g = mirrored(&f, true, false);
        let fingers = 5 + 4 * OFFSETS.len();
        assert_eq!((g[fingers], g[fingers + 1]), (f[fingers + 1], f[fingers]));
        // the mirrored grasp (closing axis reversed: a half turn about the approach) reads the mirrored features
        let turned = pose * nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f32::consts::PI);
        let h = grasp_features(&hf, &turned, 0.06);
        for (a, b) in h.iter().zip(mirrored(&f, true, true)) {
            assert!((a - b).abs() < 1e-5, "{h:?} vs {f:?}");
        }
    }
}
