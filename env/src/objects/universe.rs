//! The procedural universe: thousands of generated object categories for
//! pretraining a few-shot detector on many categories (`odip dataset universe`).
//!
//! Universe category `i` ([`Category::Universe`]) is a frozen parameter vector
//! ([`UniverseSpec`]) drawn from a seed of `i` alone, in one of five shape
//! families ([`Family`]): superquadrics with random exponents, lathe profiles
//! from random splines, extrusions of random star-shaped polygons, rings and
//! handles (torus sections, a body with a handle), and unions of 2–4 convex
//! parts. Each instance then gets a small scale jitter ([`super::sample_style`])
//! and an appearance of its own from one bank shared by every category
//! ([`super::appearance`]), so that only shape tells categories apart.
//!
//! A drawn specification that the novelty rule ([`super::novelty`]) finds too
//! close to a novel category (cube, can, box, bottle) is drawn again from the
//! next attempt's seed, so every registered id passes the rule.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f32::consts::{PI, TAU};

use super::category::Category;
use super::mesh::{Mesh, Vertex};
use super::model::{finish, Built, ObjectModel};
use super::novelty::{self, NoveltyRule};
use super::shapes::{slab_points, torus_section, tube_ring, Paint, Profile};

/// The shape family of a universe category.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Family {
    Superquadric,
    Lathe,
    Extrusion,
    Ring,
    Union,
}

impl Family {
    pub const ALL: [Family; 5] = [Family::Superquadric, Family::Lathe, Family::Extrusion, Family::Ring, Family::Union];

    pub fn name(self) -> &'static str {
        match self {
            Family::Superquadric => "superquadric",
            Family::Lathe => "lathe",
            Family::Extrusion => "extrusion",
            Family::Ring => "ring",
            Family::Union => "union",
        }
    }
}

/// A convex primitive of a union (centimetres, in the union's frame).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Primitive {
    /// A superquadric with half axes `radii` and exponents `(e1, e2)`.
    Superquadric { radii: [f32; 3], e: [f32; 2], pose: [f32; 6] },
    /// A cylinder of `radius` and half height `half`, axis z in its own frame.
    Cylinder { radius: f32, half: f32, pose: [f32; 6] },
    /// A box of half extents `half`.
    Cuboid { half: [f32; 3], pose: [f32; 6] },
}

/// The frozen shape of one universe category (centimetres).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Shape {
    Superquadric {
        radii: [f32; 3],
        e: [f32; 2],
    },
    /// Radii at evenly spaced heights from 0 to `height` (a Catmull-Rom spline through them).
    Lathe {
        radii: Vec<f32>,
        height: f32,
    },
    /// A star-shaped polygon (radius at evenly spaced angles, each jittered by `phase`) extruded `thickness`.
    Extrusion {
        radii: Vec<f32>,
        phase: Vec<f32>,
        thickness: f32,
    },
    /// A torus section of `major` and `minor` radii spanning `span` radians, squashed along y by `squash`.
    Ring {
        major: f32,
        minor: f32,
        span: f32,
        squash: f32,
    },
    /// A lathe body with a half-ring handle on its side.
    Handled {
        radii: Vec<f32>,
        height: f32,
        major: f32,
        minor: f32,
    },
    Union {
        parts: Vec<Primitive>,
    },
}

/// A universe category's specification: everything its model is built from.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UniverseSpec {
    pub id: u16,
    pub family: Family,
    pub shape: Shape,
    /// kg/m³.
    pub density: f32,
    /// Which draw of the id's seed passed the novelty rule (0 for the first).
    pub attempt: u32,
}

/// The most draws tried for one id before giving up (none has needed more than a few).
const MAX_ATTEMPTS: u32 = 64;
/// The largest AABB side of a generated category, cm (a scale is applied to fit).
const MAX_SIDE: f32 = 10.0;
/// The smallest AABB side, cm.
const MIN_SIDE: f32 = 1.2;

fn seed_of(id: u16, attempt: u32) -> u64 {
    0x0d1b_5eed_u64 ^ ((id as u64) << 20) ^ (attempt as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// The specification of universe category `id` (`< Category::UNIVERSE_SIZE`): the
/// first draw from the id's seed that passes the default novelty rule.
pub fn spec(id: u16) -> UniverseSpec {
    spec_with(id, NoveltyRule::Near)
}

/// [`spec`] under another novelty rule (the strict rule also rejects every cuboid and
/// cylinder).
pub fn spec_with(id: u16, rule: NoveltyRule) -> UniverseSpec {
    first_passing(id, rule).0
}

/// The first draw of `id` that passes `rule`, with the shape built for the check.
fn first_passing(id: u16, rule: NoveltyRule) -> (UniverseSpec, Built) {
    let mut last = None;
    for attempt in 0..MAX_ATTEMPTS {
        let s = draw_spec(id, attempt);
        let built = build_spec(&s);
        if novelty::check(&s, &built, rule).is_ok() {
            return (s, built);
        }
        last = Some((s, built));
    }
    // Unreachable in practice (a test draws every id); keep the last draw rather than panic.
    last.expect("MAX_ATTEMPTS > 0")
}

/// The model of universe category `id` under the default rule (the shape the rule
/// checked, not built a second time).
pub fn universe_model(id: u16) -> ObjectModel {
    finish(Category::Universe(id), first_passing(id, NoveltyRule::Near).1)
}

/// Draw `attempt` of `id`'s specification, before any novelty check.
pub fn draw_spec(id: u16, attempt: u32) -> UniverseSpec {
    let mut rng = ChaCha8Rng::seed_from_u64(seed_of(id, attempt));
    let family = Family::ALL[rng.random_range(0..Family::ALL.len())];
    let shape = match family {
        Family::Superquadric => Shape::Superquadric { radii: radii3(&mut rng, 1.0, 4.5), e: [rng.random_range(0.25..1.9), rng.random_range(0.25..1.9)] },
        Family::Lathe => lathe_params(&mut rng),
        Family::Extrusion => {
            let n = rng.random_range(3..=9);
            let r = rng.random_range(1.8..4.5f32);
            let spiky = rng.random_range(0.0..0.7f32);
            let radii = (0..n).map(|k| r * if k % 2 == 1 { 1.0 - spiky * rng.random_range(0.3..1.0) } else { rng.random_range(0.8..1.0) }).collect();
            let phase = (0..n).map(|_| rng.random_range(-0.3..0.3f32)).collect();
            Shape::Extrusion { radii, phase, thickness: rng.random_range(0.8..6.0) }
        }
        Family::Ring => {
            if rng.random_bool(0.6) {
                let major = rng.random_range(1.5..3.8f32);
                Shape::Ring { major, minor: major * rng.random_range(0.15..0.55), span: rng.random_range(1.1 * PI..TAU), squash: rng.random_range(0.55..1.0) }
            } else {
                let Shape::Lathe { radii, height } = lathe_params(&mut rng) else { unreachable!() };
                let h = height;
                Shape::Handled { radii, height, major: h * rng.random_range(0.2..0.35), minor: rng.random_range(0.3..0.7) }
            }
        }
        Family::Union => {
            let n = rng.random_range(2..=4);
            let mut parts: Vec<Primitive> = Vec::new();
            let mut anchors: Vec<(Vector3<f32>, f32)> = Vec::new();
            for k in 0..n {
                let kind = rng.random_range(0..3);
                let size = if k == 0 { rng.random_range(1.5..3.0f32) } else { rng.random_range(0.7..2.2f32) };
                let (centre, rot) = if k == 0 {
                    (Vector3::zeros(), [0.0; 3])
                } else {
                    let (ac, ar) = anchors[rng.random_range(0..anchors.len())];
                    let dir = unit_vector(&mut rng);
                    (ac + dir * (ar + size) * 0.75, [rng.random_range(-PI..PI), rng.random_range(-PI..PI), rng.random_range(-PI..PI)])
                };
                let pose = [centre.x, centre.y, centre.z, rot[0], rot[1], rot[2]];
                parts.push(match kind {
                    0 => {
                        Primitive::Superquadric { radii: radii3(&mut rng, 0.5 * size, size), e: [rng.random_range(0.3..1.6), rng.random_range(0.3..1.6)], pose }
                    }
                    1 => Primitive::Cylinder { radius: size * rng.random_range(0.4..0.9), half: size * rng.random_range(0.4..1.3), pose },
                    _ => Primitive::Cuboid { half: radii3(&mut rng, 0.4 * size, size), pose },
                });
                anchors.push((centre, size));
            }
            Shape::Union { parts }
        }
    };
    UniverseSpec { id, family, shape, density: rng.random_range(250.0..1300.0), attempt }
}

fn radii3(rng: &mut ChaCha8Rng, lo: f32, hi: f32) -> [f32; 3] {
    [rng.random_range(lo..hi), rng.random_range(lo..hi), rng.random_range(lo..hi)]
}

fn unit_vector(rng: &mut ChaCha8Rng) -> Vector3<f32> {
    loop {
        let v = Vector3::new(rng.random_range(-1.0..1.0f32), rng.random_range(-1.0..1.0f32), rng.random_range(-1.0..1.0f32));
        let n = v.norm();
        if n > 0.2 && n <= 1.0 {
            return v / n;
        }
    }
}

fn lathe_params(rng: &mut ChaCha8Rng) -> Shape {
    let k = rng.random_range(3..=6);
    let r = rng.random_range(1.0..3.8f32);
    let radii = (0..k).map(|_| r * rng.random_range(0.25..1.0f32)).collect();
    Shape::Lathe { radii, height: rng.random_range(2.0..10.0) }
}

/// The radius of a lathe profile at `t` in `[0, 1]` of its height: a Catmull-Rom spline
/// through `radii`, at least 0.3 cm.
pub fn lathe_radius(radii: &[f32], t: f32) -> f32 {
    let n = radii.len();
    if n == 1 {
        return radii[0].max(0.3);
    }
    let x = t.clamp(0.0, 1.0) * (n - 1) as f32;
    let i = (x.floor() as usize).min(n - 2);
    let u = x - i as f32;
    let p = |j: isize| radii[j.clamp(0, n as isize - 1) as usize];
    let (p0, p1, p2, p3) = (p(i as isize - 1), p(i as isize), p(i as isize + 1), p(i as isize + 2));
    let r = 0.5 * (2.0 * p1 + (-p0 + p2) * u + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * u * u + (-p0 + 3.0 * p1 - 3.0 * p2 + p3) * u * u * u);
    r.max(0.3)
}

/// Profile samples along a lathe's height.
const LATHE_ROWS: usize = 14;
const SEGMENTS: usize = 24;
/// The geometry's own paint; each instance is repainted from the appearance bank.
const GREY: Paint = Paint::plain([0.6, 0.6, 0.6]);

fn lathe_profile(radii: &[f32], height: f32) -> Profile {
    let mut p = Profile::new(0.0, 0.0).line(lathe_radius(radii, 0.0), 0.0, GREY);
    for k in 1..=LATHE_ROWS {
        let t = k as f32 / LATHE_ROWS as f32;
        p = p.line(lathe_radius(radii, t), t * height, GREY);
    }
    p.line(0.0, height, GREY)
}

/// A closed latitude-longitude surface: `at(η, ω)` gives a point and its normal for
/// η in `[-π/2, π/2]` (poles at the ends) and ω in `[-π, π)`.
fn lat_long(nu: usize, nv: usize, at: impl Fn(f32, f32) -> (Vector3<f32>, Vector3<f32>)) -> Mesh {
    let mut m = Mesh::default();
    let vertex = |(p, n): (Vector3<f32>, Vector3<f32>)| Vertex { position: p.into(), normal: n.normalize().into(), color: GREY.color, pattern: GREY.pattern };
    m.vertices.push(vertex(at(-PI / 2.0, 0.0)));
    for i in 1..nu {
        let eta = -PI / 2.0 + PI * i as f32 / nu as f32;
        for j in 0..nv {
            m.vertices.push(vertex(at(eta, -PI + TAU * j as f32 / nv as f32)));
        }
    }
    m.vertices.push(vertex(at(PI / 2.0, 0.0)));
    let top = m.vertices.len() as u32 - 1;
    let ring = |i: usize, j: usize| 1 + ((i - 1) * nv + j % nv) as u32;
    for j in 0..nv {
        m.indices.extend([0, ring(1, j + 1), ring(1, j)]);
        m.indices.extend([ring(nu - 1, j), ring(nu - 1, j + 1), top]);
    }
    for i in 1..nu - 1 {
        for j in 0..nv {
            let (a00, a01, a10, a11) = (ring(i, j), ring(i, j + 1), ring(i + 1, j), ring(i + 1, j + 1));
            m.indices.extend([a00, a01, a11, a00, a11, a10]);
        }
    }
    m
}

fn spow(x: f32, e: f32) -> f32 {
    x.signum() * x.abs().powf(e)
}

fn superquadric_mesh(r: [f32; 3], e: [f32; 2]) -> Mesh {
    lat_long(12, 24, |eta, om| {
        let (ce, se) = (eta.cos(), eta.sin());
        let (co, so) = (om.cos(), om.sin());
        let p = Vector3::new(r[0] * spow(ce, e[0]) * spow(co, e[1]), r[1] * spow(ce, e[0]) * spow(so, e[1]), r[2] * spow(se, e[0]));
        let mut n =
            Vector3::new(spow(ce, 2.0 - e[0]) * spow(co, 2.0 - e[1]) / r[0], spow(ce, 2.0 - e[0]) * spow(so, 2.0 - e[1]) / r[1], spow(se, 2.0 - e[0]) / r[2]);
        if n.norm() < 1e-9 {
            n = p;
        }
        (p, n)
    })
}

fn prism_mesh(outline: &[[f32; 2]], hh: f32) -> Mesh {
    // Side quads with flat normals, and caps fanned from the centre (the outline is
    // star-shaped around it, so every fan triangle faces the same way).
    let n = outline.len();
    let mut m = Mesh::default();
    let v = |p: [f32; 3], nrm: Vector3<f32>| Vertex { position: p, normal: nrm.normalize().into(), color: GREY.color, pattern: GREY.pattern };
    for i in 0..n {
        let (a, b) = (outline[i], outline[(i + 1) % n]);
        let nrm = Vector3::new(b[1] - a[1], -(b[0] - a[0]), 0.0);
        let base = m.vertices.len() as u32;
        m.vertices.extend([v([a[0], a[1], -hh], nrm), v([b[0], b[1], -hh], nrm), v([b[0], b[1], hh], nrm), v([a[0], a[1], hh], nrm)]);
        m.indices.extend([base, base + 1, base + 2, base, base + 2, base + 3]);
    }
    for (z, up) in [(-hh, -1.0f32), (hh, 1.0)] {
        let nrm = Vector3::new(0.0, 0.0, up);
        let c = m.vertices.len() as u32;
        m.vertices.push(v([0.0, 0.0, z], nrm));
        for p in outline {
            m.vertices.push(v([p[0], p[1], z], nrm));
        }
        for i in 0..n as u32 {
            let (a, b) = (c + 1 + i, c + 1 + (i + 1) % n as u32);
            if up > 0.0 {
                m.indices.extend([c, a, b]);
            } else {
                m.indices.extend([c, b, a]);
            }
        }
    }
    m
}

fn pose_of(p: &[f32; 6]) -> Isometry3<f32> {
    Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), UnitQuaternion::from_euler_angles(p[3], p[4], p[5]))
}

fn primitive(p: &Primitive) -> (Mesh, Vec<Point3<f32>>) {
    let (mesh, pose) = match p {
        Primitive::Superquadric { radii, e, pose } => (superquadric_mesh(*radii, *e), pose),
        Primitive::Cylinder { radius, half, pose } => {
            let (r, h) = (*radius, *half);
            let prof = Profile::new(0.0, -h).line(r, -h, GREY).line(r, h, GREY).line(0.0, h, GREY);
            (prof.lathe(20), pose)
        }
        Primitive::Cuboid { half, pose } => {
            let o = [[-half[0], -half[1]], [half[0], -half[1]], [half[0], half[1]], [-half[0], half[1]]];
            (prism_mesh(&o, half[2]), pose)
        }
    };
    let mesh = mesh.transformed(&pose_of(pose));
    let hull = mesh.vertices.iter().map(|v| Point3::from(v.position)).collect();
    (mesh, hull)
}

fn star_outline(radii: &[f32], phase: &[f32]) -> Vec<[f32; 2]> {
    let n = radii.len();
    (0..n)
        .map(|k| {
            let a = TAU * (k as f32 + phase[k]) / n as f32;
            [radii[k] * a.cos(), radii[k] * a.sin()]
        })
        .collect()
}

/// Builds a specification's geometry (one grey variant; centimetres) and convex parts.
pub(crate) fn build_spec(s: &UniverseSpec) -> Built {
    let (mesh, parts): (Mesh, Vec<Vec<Point3<f32>>>) = match &s.shape {
        Shape::Superquadric { radii, e } => {
            let m = superquadric_mesh(*radii, *e);
            let hull = m.vertices.iter().map(|v| Point3::from(v.position)).collect();
            (m, vec![hull])
        }
        Shape::Lathe { radii, height } => {
            let p = lathe_profile(radii, *height);
            (p.lathe(SEGMENTS), lathe_parts(&p, *height))
        }
        Shape::Extrusion { radii, phase, thickness } => {
            let o = star_outline(radii, phase);
            let hh = thickness / 2.0;
            let n = o.len();
            let parts = (0..n)
                .map(|i| {
                    let (a, b) = (o[i], o[(i + 1) % n]);
                    [-hh, hh].iter().flat_map(|&z| [Point3::new(0.0, 0.0, z), Point3::new(a[0], a[1], z), Point3::new(b[0], b[1], z)]).collect()
                })
                .collect();
            (prism_mesh(&o, hh), parts)
        }
        Shape::Ring { major, minor, span, squash } => {
            let nv = 10;
            let nu = ((span / TAU) * 24.0).ceil().max(8.0) as usize;
            let mut m = torus_section(*major, *minor, 0.0, *span, nu, nv, |_| GREY);
            let k = 8;
            let mut parts: Vec<Vec<Point3<f32>>> =
                (0..k).map(|i| (0..=2).flat_map(|s| tube_ring(*major, *minor, span * (i * 2 + s) as f32 / (2 * k) as f32, nv)).collect()).collect();
            for v in &mut m.vertices {
                v.position[1] *= squash;
                v.normal = Vector3::new(v.normal[0], v.normal[1] / squash, v.normal[2]).normalize().into();
            }
            for part in &mut parts {
                for p in part.iter_mut() {
                    p.y *= squash;
                }
            }
            (m, parts)
        }
        Shape::Handled { radii, height, major, minor } => {
            let p = lathe_profile(radii, *height);
            let mut m = p.lathe(SEGMENTS);
            let mut parts = lathe_parts(&p, *height);
            // the handle: a half ring in the xz plane on the +x side, at mid height
            let r_mid = lathe_radius(radii, 0.5);
            let pose =
                Isometry3::from_parts(Translation3::new(r_mid - minor * 0.5, 0.0, height / 2.0), UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI / 2.0));
            let handle = torus_section(*major, *minor, -PI / 2.0, PI / 2.0, 12, 8, |_| GREY).transformed(&pose);
            m.append(&handle);
            for i in 0..3 {
                let pts = (0..=2).flat_map(|k| tube_ring(*major, *minor, -PI / 2.0 + PI * (i * 2 + k) as f32 / 6.0, 8)).map(|q| pose * q).collect();
                parts.push(pts);
            }
            (m, parts)
        }
        Shape::Union { parts } => {
            let mut m = Mesh::default();
            let mut hulls = Vec::new();
            for p in parts {
                let (pm, hull) = primitive(p);
                m.append(&pm);
                hulls.push(hull);
            }
            (m, hulls)
        }
    };
    fit(mesh, parts, s.density)
}

/// Lathe slabs: the convex hull of every few profile rows.
fn lathe_parts(p: &Profile, height: f32) -> Vec<Vec<Point3<f32>>> {
    let slabs = 4;
    (0..slabs)
        .map(|k| {
            let (lo, hi) = (height * k as f32 / slabs as f32, height * (k + 1) as f32 / slabs as f32);
            slab_points(p, lo - 1e-4, hi + 1e-4, SEGMENTS)
        })
        .collect()
}

/// Scales a built shape so that its largest side is at most [`MAX_SIDE`] and its
/// smallest at least [`MIN_SIDE`] where possible (uniformly).
fn fit(mut mesh: Mesh, mut parts: Vec<Vec<Point3<f32>>>, density: f32) -> Built {
    let (lo, hi) = mesh.bounds();
    let ext = hi - lo;
    let (big, small) = (ext.max(), ext.min());
    let mut k = 1.0f32;
    if big > MAX_SIDE {
        k = MAX_SIDE / big;
    } else if small < MIN_SIDE {
        k = (MIN_SIDE / small).min(MAX_SIDE / big);
    }
    if k != 1.0 {
        for v in &mut mesh.vertices {
            v.position = v.position.map(|x| x * k);
        }
        for part in &mut parts {
            for p in part.iter_mut() {
                *p = Point3::from(p.coords * k);
            }
        }
    }
    Built { variants: vec![mesh], parts, density }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_are_deterministic_and_span_every_family() {
        let mut seen = std::collections::HashSet::new();
        for id in 0..60u16 {
            let (a, b) = (spec(id), spec(id));
            assert_eq!(a, b, "u{id:04}");
            seen.insert(a.family);
        }
        assert_eq!(seen.len(), Family::ALL.len(), "{seen:?}");
        assert_ne!(spec(0), spec(1));
    }

    #[test]
    fn universe_models_are_sized_and_have_parts() {
        for id in 0..60u16 {
            let m = universe_model(id);
            let e = m.extents() * 100.0;
            assert!(e.max() <= MAX_SIDE + 1e-3, "u{id:04}: extents {e}");
            assert!(e.min() > 0.2, "u{id:04}: extents {e}");
            assert!(m.triangle_count() <= 1500, "u{id:04}: {} triangles", m.triangle_count());
            assert!(!m.collision_parts.is_empty() && m.collision_parts.iter().all(|p| p.len() >= 4), "u{id:04}");
            assert!(m.variants[0].vertices.iter().all(|v| v.position.iter().chain(&v.normal).all(|x| x.is_finite())), "u{id:04}");
            assert!(crate::objects::model::tests::signed_volume(&m.variants[0]) > 0.0, "u{id:04}: inside-out");
        }
    }
}
