//! Mesh primitives the object models are built from: lathes (surfaces of
//! revolution swept from a 2D `(r, z)` profile), flat convex faces, and torus
//! sections. All builders emit closed, counter-clockwise-outward geometry when
//! used as documented; units are whatever the caller uses (the models use cm).

use super::mesh::{Mesh, Vertex};
use nalgebra::{Point3, Vector3};
use std::f32::consts::TAU;

/// Surface pattern codes of [`Vertex::pattern`].
pub const PLAIN: u32 = 0;
pub const CHECKER: u32 = 1;
pub const WOOD: u32 = 2;
pub const SPECKLE: u32 = 3;
/// Stripes 1 cm apart across the local z axis (the universe's appearance bank).
pub const STRIPES: u32 = 4;
/// Dots on a 1.5 cm lattice.
pub const DOTS: u32 = 5;
/// Large soft blotches of value noise.
pub const NOISE: u32 = 6;

/// A surface colour (linear RGB) and pattern.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Paint {
    pub color: [f32; 3],
    pub pattern: u32,
}

impl Paint {
    /// A plain surface.
    pub const fn plain(color: [f32; 3]) -> Paint {
        Paint { color, pattern: PLAIN }
    }

    /// A patterned surface.
    pub const fn with(color: [f32; 3], pattern: u32) -> Paint {
        Paint { color, pattern }
    }

    /// This paint with its colour mixed towards `other` by `t` in `[0, 1]`.
    pub fn mix(self, other: [f32; 3], t: f32) -> Paint {
        let c = self.color;
        Paint { color: [0, 1, 2].map(|k| c[k] + (other[k] - c[k]) * t), pattern: self.pattern }
    }
}

/// One profile segment from `a` to `b` in `(r, z)`, with profile normals `(n_r, n_z)`.
#[derive(Clone, Copy, Debug)]
struct Seg {
    a: [f32; 2],
    b: [f32; 2],
    na: [f32; 2],
    nb: [f32; 2],
    paint: Paint,
}

/// A lathe profile: a polyline in the `(r, z)` half plane that starts and ends
/// on the axis (`r = 0`) and runs counter-clockwise around the solid (bottom
/// centre outwards, up the side, back in at the top). Straight segments get
/// flat profile normals (sharp creases), arcs get smooth ones.
#[derive(Clone, Debug)]
pub struct Profile {
    segs: Vec<Seg>,
    cur: [f32; 2],
}

/// Snaps a radius that rounding left next to the axis onto it.
fn snap(r: f32) -> f32 {
    if r.abs() < 1e-5 {
        0.0
    } else {
        r
    }
}

fn norm2(v: [f32; 2]) -> [f32; 2] {
    let l = (v[0] * v[0] + v[1] * v[1]).sqrt().max(1e-12);
    [v[0] / l, v[1] / l]
}

impl Profile {
    /// Starts a profile at `(r, z)` (normally `r = 0`).
    pub fn new(r: f32, z: f32) -> Profile {
        Profile { segs: Vec::new(), cur: [snap(r), z] }
    }

    /// A straight segment to `(r, z)`.
    pub fn line(mut self, r: f32, z: f32, paint: Paint) -> Profile {
        let a = self.cur;
        let b = [snap(r), z];
        let n = norm2([b[1] - a[1], -(b[0] - a[0])]);
        self.segs.push(Seg { a, b, na: n, nb: n, paint });
        self.cur = b;
        self
    }

    /// An elliptical arc `centre + (ar cos φ, az sin φ)` from `deg0` to `deg1`
    /// (degrees) in `steps` segments, smooth normals. It starts from the current
    /// point, which should be the arc's point at `deg0`.
    #[allow(clippy::too_many_arguments)]
    pub fn ellipse(mut self, c: [f32; 2], ar: f32, az: f32, deg0: f32, deg1: f32, steps: usize, paint: Paint) -> Profile {
        let sign = if deg1 > deg0 { 1.0 } else { -1.0 };
        let at = |deg: f32| {
            let (s, co) = deg.to_radians().sin_cos();
            ([snap(c[0] + ar * co), c[1] + az * s], norm2([sign * co / ar, sign * s / az]))
        };
        let mut a = self.cur;
        let mut na = at(deg0).1;
        for k in 1..=steps {
            let (b, nb) = at(deg0 + (deg1 - deg0) * k as f32 / steps as f32);
            self.segs.push(Seg { a, b, na, nb, paint });
            a = b;
            na = nb;
        }
        self.cur = a;
        self
    }

    /// A circular arc; see [`Profile::ellipse`].
    pub fn arc(self, c: [f32; 2], radius: f32, deg0: f32, deg1: f32, steps: usize, paint: Paint) -> Profile {
        self.ellipse(c, radius, radius, deg0, deg1, steps, paint)
    }

    /// The profile's vertices `(r, z)`, in order.
    pub fn points(&self) -> Vec<[f32; 2]> {
        let mut pts: Vec<[f32; 2]> = self.segs.first().map(|s| vec![s.a]).unwrap_or_default();
        pts.extend(self.segs.iter().map(|s| s.b));
        pts
    }

    /// Sweeps the profile around the z axis in `n` segments. Each segment gets
    /// its own rings of vertices so colour and crease boundaries stay sharp.
    pub fn lathe(&self, n: usize) -> Mesh {
        let dirs: Vec<(f32, f32)> = (0..n).map(|j| (TAU * j as f32 / n as f32).sin_cos()).map(|(s, c)| (c, s)).collect();
        let mut m = Mesh::default();
        for s in &self.segs {
            if s.a[0] == 0.0 && s.b[0] == 0.0 {
                continue;
            }
            let base = m.vertices.len() as u32;
            for (p, nn) in [(s.a, s.na), (s.b, s.nb)] {
                for &(c, sn) in &dirs {
                    m.vertices.push(Vertex {
                        position: [p[0] * c, p[0] * sn, p[1]],
                        normal: [nn[0] * c, nn[0] * sn, nn[1]],
                        color: s.paint.color,
                        pattern: s.paint.pattern,
                    });
                }
            }
            let n32 = n as u32;
            for j in 0..n32 {
                let k = (j + 1) % n32;
                let (a0, a1, b0, b1) = (base + j, base + k, base + n32 + j, base + n32 + k);
                if s.a[0] == 0.0 {
                    m.indices.extend([a0, b1, b0]);
                } else if s.b[0] == 0.0 {
                    m.indices.extend([a0, a1, b0]);
                } else {
                    m.indices.extend([a0, a1, b1, a0, b1, b0]);
                }
            }
        }
        m
    }
}

/// `n` points on the circle of radius `r` at height `z` (the lathe's ring angles).
pub fn ring(r: f32, z: f32, n: usize) -> Vec<Point3<f32>> {
    (0..n)
        .map(|j| {
            let t = TAU * j as f32 / n as f32;
            Point3::new(r * t.cos(), r * t.sin(), z)
        })
        .collect()
}

/// Ring points of every profile vertex with `zlo <= z <= zhi`: the convex
/// hull of a lathe slab, for collision parts.
pub fn slab_points(profile: &Profile, zlo: f32, zhi: f32, n: usize) -> Vec<Point3<f32>> {
    profile
        .points()
        .into_iter()
        .filter(|p| p[1] >= zlo - 1e-6 && p[1] <= zhi + 1e-6)
        .flat_map(|p| if p[0] == 0.0 { vec![Point3::new(0.0, 0.0, p[1])] } else { ring(p[0], p[1], n) })
        .collect()
}

/// Appends one flat convex polygon (flat normal), whatever order `pts` come
/// in, oriented to face away from `inside` (a point inside the solid).
pub fn convex_face(m: &mut Mesh, pts: &[Point3<f32>], inside: &Point3<f32>, paint: Paint) {
    let c = Point3::from(pts.iter().map(|p| p.coords).sum::<Vector3<f32>>() / pts.len() as f32);
    let mut nrm = Vector3::zeros();
    for i in 1..pts.len() {
        for j in i + 1..pts.len() {
            let v = (pts[i] - pts[0]).cross(&(pts[j] - pts[0]));
            if v.norm() > nrm.norm() {
                nrm = v;
            }
        }
    }
    nrm = nrm.normalize();
    if nrm.dot(&(c - inside)) < 0.0 {
        nrm = -nrm;
    }
    let u = (pts[0] - c).normalize();
    let v = nrm.cross(&u);
    let mut order: Vec<(f32, Point3<f32>)> = pts.iter().map(|p| ((p - c).dot(&v).atan2((p - c).dot(&u)), *p)).collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0));
    let base = m.vertices.len() as u32;
    for (_, p) in &order {
        m.vertices.push(Vertex { position: p.coords.into(), normal: nrm.into(), color: paint.color, pattern: paint.pattern });
    }
    for i in 1..order.len() as u32 - 1 {
        m.indices.extend([base, base + i, base + i + 1]);
    }
}

/// A prism of the convex polygon `outline` (in the xy plane, centred) from
/// `z = -hh` to `hh`: one flat face a side and the two caps.
pub fn prism(m: &mut Mesh, outline: &[[f32; 2]], hh: f32, side: impl Fn(usize) -> Paint, cap: Paint) {
    let inside =
        Point3::new(outline.iter().map(|p| p[0]).sum::<f32>() / outline.len() as f32, outline.iter().map(|p| p[1]).sum::<f32>() / outline.len() as f32, 0.0);
    let n = outline.len();
    let at = |i: usize, z: f32| Point3::new(outline[i % n][0], outline[i % n][1], z);
    for i in 0..n {
        convex_face(m, &[at(i, -hh), at(i + 1, -hh), at(i + 1, hh), at(i, hh)], &inside, side(i));
    }
    for z in [-hh, hh] {
        let pts: Vec<_> = (0..n).map(|i| at(i, z)).collect();
        convex_face(m, &pts, &inside, cap);
    }
}

/// The tube's cross-section circle of a torus section at sweep angle `u` (radians):
/// `nv` points, tube angle 0 pointing away from the z axis, increasing towards +z.
pub fn tube_ring(major: f32, minor: f32, u: f32, nv: usize) -> Vec<Point3<f32>> {
    (0..nv)
        .map(|j| {
            let v = TAU * j as f32 / nv as f32;
            let rr = major + minor * v.cos();
            Point3::new(rr * u.cos(), rr * u.sin(), minor * v.sin())
        })
        .collect()
}

/// A tube of radius `minor` swept along the circle of radius `major` about z,
/// from angle `u0` to `u1` (radians) in `nu` steps, `nv` around the tube.
/// `u1 - u0 = 2π` gives a closed torus; otherwise the ends get flat caps.
/// `paint(j)` paints the band between tube angles `j` and `j + 1`.
pub fn torus_section(major: f32, minor: f32, u0: f32, u1: f32, nu: usize, nv: usize, paint: impl Fn(usize) -> Paint) -> Mesh {
    let full = ((u1 - u0).abs() - TAU).abs() < 1e-4;
    let u_at = |i: usize| u0 + (u1 - u0) * (if full { i % nu } else { i }) as f32 / nu as f32;
    let at = |i: usize, j: usize| {
        let (u, v) = (u_at(i), TAU * (j % nv) as f32 / nv as f32);
        let (rr, n) = (major + minor * v.cos(), Vector3::new(v.cos() * u.cos(), v.cos() * u.sin(), v.sin()));
        (Point3::new(rr * u.cos(), rr * u.sin(), minor * v.sin()), n)
    };
    let mut m = Mesh::default();
    for j in 0..nv {
        let p = paint(j);
        let base = m.vertices.len() as u32;
        for i in 0..=nu {
            for jj in [j, j + 1] {
                let (pos, n) = at(i, jj);
                m.vertices.push(Vertex { position: pos.coords.into(), normal: n.into(), color: p.color, pattern: p.pattern });
            }
        }
        for i in 0..nu as u32 {
            let (a0, a1, b0, b1) = (base + 2 * i, base + 2 * i + 1, base + 2 * i + 2, base + 2 * i + 3);
            // a0 = (i, j), a1 = (i, j+1), b0 = (i+1, j), b1 = (i+1, j+1)
            m.indices.extend([a0, b0, b1, a0, b1, a1]);
        }
    }
    if !full {
        for (u, into) in [(u0, 1.0f32), (u1, -1.0)] {
            let centre = Point3::new(major * u.cos(), major * u.sin(), 0.0);
            let tangent = Vector3::new(-u.sin(), u.cos(), 0.0) * (u1 - u0).signum() * into;
            let pts: Vec<Point3<f32>> = (0..nv).map(|j| at(if into > 0.0 { 0 } else { nu }, j).0).collect();
            convex_face(&mut m, &pts, &(centre + tangent * minor), paint(0));
        }
    }
    m
}
