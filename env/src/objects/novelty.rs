//! The novelty rule: which generated shapes are too close to a novel category
//! (cube, can, box, bottle) to be pretrained on.
//!
//! It is fixed here, before any novel-category score of a universe-pretrained
//! detector is looked at. A universe specification is **rejected** when any of:
//!
//! 1. **Voxel nearness.** Each shape is voxelised on a 20³ grid in its own
//!    normalised frame: centred on its bounding box, axes sorted by extent
//!    (longest first), scaled so that the longest side spans the grid (aspect
//!    ratios kept). Its intersection-over-union with a novel shape (the best of
//!    the 8 axis flips) must not exceed the IoU of the *closest base category*
//!    to that novel shape: a generated category may be no nearer to a cube, can,
//!    box or bottle than one of today's eight base shapes already is.
//! 2. **Bottle profiles.** A surface of revolution with a near-constant body over
//!    at least 30 % of its height, then a neck of near-constant radius over at
//!    least 12 % of its height at one end, at most 0.6 of the body's radius.
//!
//! The **strict** rule ([`NoveltyRule::Strict`]) also rejects every cuboid and
//! every cylinder, whatever its proportions: a shape whose voxels fill its own
//! bounding box with IoU ≥ 0.8 against the box, or the inscribed cylinder along
//! one of its axes with IoU ≥ 0.8.

use nalgebra::{Point3, Vector3};
use std::sync::OnceLock;

use super::category::Category;
use super::model::{build_model, Built};
use super::universe::{lathe_radius, Shape, UniverseSpec};

/// Which rule a universe is drawn under.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoveltyRule {
    /// Rules 1 and 2 of the module doc (the default).
    Near,
    /// [`NoveltyRule::Near`], and no cuboids or cylinders at all.
    Strict,
}

/// Voxels a side.
pub const GRID: usize = 20;
/// IoU at or above which the strict rule calls a shape a cuboid or a cylinder.
pub const STRICT_IOU: f32 = 0.8;

/// A convex hull as the planes of its faces (outward normals). Built from parry's
/// `convex_hull` rather than `ConvexPolyhedron::from_convex_hull`, which gives `None` for
/// point sets with repeated points (the cube's and the torus's parts have them).
struct Hull(Vec<(Vector3<f32>, f32)>);

impl Hull {
    fn of(points: &[Point3<f32>]) -> Hull {
        let (verts, faces) = parry3d::transformation::convex_hull(points);
        let centre = verts.iter().map(|p| p.coords).sum::<Vector3<f32>>() / verts.len().max(1) as f32;
        let planes = faces
            .iter()
            .filter_map(|f| {
                let [a, b, c] = f.map(|i| verts[i as usize]);
                let n = (b - a).cross(&(c - a));
                let n = n.try_normalize(1e-12)?;
                let n = if n.dot(&(a.coords - centre)) < 0.0 { -n } else { n };
                Some((n, n.dot(&a.coords)))
            })
            .collect();
        Hull(planes)
    }

    fn contains(&self, p: &Point3<f32>) -> bool {
        !self.0.is_empty() && self.0.iter().all(|(n, d)| n.dot(&p.coords) <= *d + 1e-7)
    }
}

/// A shape's occupancy on the [`GRID`]³ grid of its normalised frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Voxels(pub Vec<bool>);

impl Voxels {
    /// Voxelises the union of convex `parts` (any units, any frame).
    pub fn of_parts(parts: &[Vec<Point3<f32>>]) -> Voxels {
        let hulls: Vec<Hull> = parts.iter().filter(|p| p.len() >= 4).map(|p| Hull::of(p)).collect();
        let (mut lo, mut hi) = (Point3::new(f32::MAX, f32::MAX, f32::MAX), Point3::new(f32::MIN, f32::MIN, f32::MIN));
        for p in parts.iter().flatten() {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let ext = hi - lo;
        let centre = nalgebra::center(&lo, &hi);
        let mut axes = [0usize, 1, 2];
        axes.sort_by(|&a, &b| ext[b].total_cmp(&ext[a]));
        let half = ext.max() / 2.0;
        let mut v = vec![false; GRID * GRID * GRID];
        for (k, cell) in v.iter_mut().enumerate() {
            let g = [k % GRID, (k / GRID) % GRID, k / (GRID * GRID)];
            let u = g.map(|i| -1.0 + (2 * i + 1) as f32 / GRID as f32);
            let mut p = centre;
            for (d, &a) in axes.iter().enumerate() {
                p[a] += u[d] * half;
            }
            *cell = hulls.iter().any(|h| h.contains(&p));
        }
        Voxels(v)
    }

    /// Occupied voxels.
    pub fn count(&self) -> usize {
        self.0.iter().filter(|&&b| b).count()
    }

    /// IoU with `other`, the best over the eight axis flips of `other`.
    pub fn iou(&self, other: &Voxels) -> f32 {
        let mut best = 0.0f32;
        for flip in 0..8u32 {
            let (mut inter, mut union) = (0usize, 0usize);
            for (k, &a) in self.0.iter().enumerate() {
                let g = [k % GRID, (k / GRID) % GRID, k / (GRID * GRID)];
                let f = |d: usize| if flip >> d & 1 == 1 { GRID - 1 - g[d] } else { g[d] };
                let b = other.0[f(0) + GRID * f(1) + GRID * GRID * f(2)];
                inter += (a && b) as usize;
                union += (a || b) as usize;
            }
            best = best.max(inter as f32 / union.max(1) as f32);
        }
        best
    }

    /// The occupancy of this shape's own bounding box (a solid cuboid of the same
    /// proportions), and of the cylinders inscribed in it along each axis.
    fn box_and_cylinders(&self) -> (Voxels, [Voxels; 3]) {
        let (mut lo, mut hi) = ([GRID; 3], [0usize; 3]);
        for (k, _) in self.0.iter().enumerate().filter(|(_, &b)| b) {
            let g = [k % GRID, (k / GRID) % GRID, k / (GRID * GRID)];
            for d in 0..3 {
                lo[d] = lo[d].min(g[d]);
                hi[d] = hi[d].max(g[d]);
            }
        }
        let inside = |k: usize, axis: Option<usize>| {
            let g = [k % GRID, (k / GRID) % GRID, k / (GRID * GRID)];
            if (0..3).any(|d| g[d] < lo[d] || g[d] > hi[d]) {
                return false;
            }
            let Some(a) = axis else { return true };
            let q: Vec<f32> = (0..3)
                .filter(|&d| d != a)
                .map(|d| {
                    let c = (lo[d] + hi[d]) as f32 / 2.0;
                    let r = (hi[d] - lo[d] + 1) as f32 / 2.0;
                    (g[d] as f32 - c) / r
                })
                .collect();
            q[0] * q[0] + q[1] * q[1] <= 1.0
        };
        let n = GRID * GRID * GRID;
        let cuboid = Voxels((0..n).map(|k| inside(k, None)).collect());
        let cyl = [0, 1, 2].map(|a| Voxels((0..n).map(|k| inside(k, Some(a))).collect()));
        (cuboid, cyl)
    }
}

/// Why a shape was rejected.
#[derive(Clone, Debug, PartialEq)]
pub enum Rejection {
    /// Its voxel IoU with `novel` is `iou`, above the closest base shape's `limit`.
    Near { novel: Category, iou: f32, limit: f32 },
    /// A bottle's body–shoulder–neck profile.
    NeckProfile,
    /// (Strict rule) a cuboid or cylinder, with this IoU.
    CuboidOrCylinder { iou: f32 },
}

/// The novel categories' voxels and, for each, the highest IoU any base category reaches.
pub fn novel_limits() -> &'static [(Category, Voxels, f32)] {
    static LIMITS: OnceLock<Vec<(Category, Voxels, f32)>> = OnceLock::new();
    LIMITS.get_or_init(|| {
        let base: Vec<Voxels> = Category::BASE.iter().map(|&b| Voxels::of_parts(&build_model(b).collision_parts)).collect();
        Category::NOVEL
            .iter()
            .map(|&n| {
                let v = Voxels::of_parts(&build_model(n).collision_parts);
                let limit = base.iter().map(|b| b.iou(&v)).fold(0.0f32, f32::max);
                (n, v, limit)
            })
            .collect()
    })
}

/// Checks a shape's voxels against rule 1 and, under `Strict`, the cuboid/cylinder rule.
pub fn check_voxels(v: &Voxels, rule: NoveltyRule) -> Result<(), Rejection> {
    for (novel, nv, limit) in novel_limits() {
        let iou = v.iou(nv);
        if iou > *limit {
            return Err(Rejection::Near { novel: *novel, iou, limit: *limit });
        }
    }
    if rule == NoveltyRule::Strict {
        let (cuboid, cyl) = v.box_and_cylinders();
        let iou = std::iter::once(&cuboid).chain(cyl.iter()).map(|s| v.iou(s)).fold(0.0f32, f32::max);
        if iou >= STRICT_IOU {
            return Err(Rejection::CuboidOrCylinder { iou });
        }
    }
    Ok(())
}

/// Whether a radius profile (samples bottom to top) has a bottle's body, shoulder and
/// neck, read from either end.
pub fn has_neck(radii: &[f32]) -> bool {
    let n = radii.len();
    let flat = |s: &[f32]| {
        let (lo, hi) = s.iter().fold((f32::MAX, f32::MIN), |(a, b), &r| (a.min(r), b.max(r)));
        hi <= lo * 1.15
    };
    let from = |r: &[f32]| {
        let neck_len = (0.12 * n as f32).ceil() as usize;
        let body_len = (0.30 * n as f32).ceil() as usize;
        (neck_len..n).any(|k| {
            let neck = &r[n - k..];
            let neck_r = neck.iter().cloned().fold(f32::MIN, f32::max);
            flat(neck) && r[..n - k].windows(body_len).any(|w| flat(w) && neck_r <= 0.6 * w.iter().cloned().fold(f32::MAX, f32::min))
        })
    };
    let rev: Vec<f32> = radii.iter().rev().copied().collect();
    from(radii) || from(&rev)
}

/// Profile samples the neck rule reads a lathe at.
const NECK_SAMPLES: usize = 41;

/// The whole rule on a universe specification and its built shape.
pub fn check(spec: &UniverseSpec, built: &Built, rule: NoveltyRule) -> Result<(), Rejection> {
    if let Shape::Lathe { radii, .. } | Shape::Handled { radii, .. } = &spec.shape {
        let samples: Vec<f32> = (0..NECK_SAMPLES).map(|k| lathe_radius(radii, k as f32 / (NECK_SAMPLES - 1) as f32)).collect();
        if has_neck(&samples) {
            return Err(Rejection::NeckProfile);
        }
    }
    check_voxels(&Voxels::of_parts(&built.parts), rule)
}

/// The voxels of any category's model (for reports and tests).
pub fn voxels_of(c: Category) -> Voxels {
    Voxels::of_parts(&build_model(c).collision_parts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::objects::universe::{build_spec, spec, spec_with};

    #[test]
    fn the_novel_shapes_themselves_are_rejected_and_the_base_ones_pass() {
        for n in Category::NOVEL {
            assert!(check_voxels(&voxels_of(n), NoveltyRule::Near).is_err(), "{n} passes the rule");
        }
        for b in Category::BASE {
            assert!(check_voxels(&voxels_of(b), NoveltyRule::Near).is_ok(), "{b} fails the rule");
        }
        for (n, _, limit) in novel_limits() {
            assert!(*limit > 0.3 && *limit < 0.99, "{n}: limit {limit}");
        }
    }

    #[test]
    fn strict_rule_rejects_the_cube_the_box_and_the_can() {
        for n in [Category::Cube, Category::Box, Category::Can] {
            let r = check_voxels(&voxels_of(n), NoveltyRule::Strict);
            assert!(r.is_err(), "{n}: {r:?}");
        }
        assert!(check_voxels(&voxels_of(Category::Sphere), NoveltyRule::Strict).is_ok());
    }

    #[test]
    fn bottle_profiles_have_a_neck_and_cones_do_not() {
        let bottle: Vec<f32> = (0..41)
            .map(|k| {
                if k < 25 {
                    2.3
                } else if k < 31 {
                    2.3 - (k - 24) as f32 * 0.23
                } else {
                    0.9
                }
            })
            .collect();
        assert!(has_neck(&bottle));
        let upside_down: Vec<f32> = bottle.iter().rev().copied().collect();
        assert!(has_neck(&upside_down));
        let cone: Vec<f32> = (0..41).map(|k| 2.5 * (1.0 - k as f32 / 41.0)).collect();
        assert!(!has_neck(&cone));
        assert!(!has_neck(&[2.0; 41]));
    }

    /// No registered universe category falls within the rule (the first 256 ids here;
    /// `odip dataset universe` checks every id it draws from).
    #[test]
    fn no_universe_category_falls_within_the_rule() {
        for id in 0..256u16 {
            let s = spec(id);
            let r = check(&s, &build_spec(&s), NoveltyRule::Near);
            assert!(r.is_ok(), "u{id:04} ({:?}): {r:?}", s.family);
        }
        for id in 0..32u16 {
            let s = spec_with(id, NoveltyRule::Strict);
            assert!(check(&s, &build_spec(&s), NoveltyRule::Strict).is_ok(), "u{id:04} strict");
        }
    }
}
