//! The eight base (pretraining) categories, each with a palette family of its
//! own, unlike the novel ones (dimensions in cm):
//!
//! sphere r 2.5 (orange / violet / teal balls); torus R 3.0 r 1.0 (iced rings);
//! cone r 2.5 h 5.5 (magenta / lime / slate, striped); pyramid base 5, h 4.5
//! (sandstone / turquoise / plum); capsule r 1.6, 7 long (two-tone pills);
//! mug r 3.5 h 7.5, hollow with a handle (navy / cream / mint ceramic);
//! bowl r 5.5 h 4 (wood / sky / sage); hex prism circumradius 2.6 h 4
//! (brass / olive / indigo).

use super::mesh::Mesh;
use super::model::Built;
use super::shapes::{convex_face, prism, ring, slab_points, torus_section, tube_ring, Paint, Profile, SPECKLE, WOOD};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

const SEGMENTS: usize = 24;
const WHITE: [f32; 3] = [0.88, 0.88, 0.86];

pub(super) fn lathe_model(variants: Vec<Profile>, density: f32) -> Built {
    let parts = vec![slab_points(&variants[0], -100.0, 100.0, SEGMENTS)];
    Built { variants: variants.iter().map(|p| p.lathe(SEGMENTS)).collect(), parts, density }
}

pub fn sphere() -> Built {
    let tones = [([0.95, 0.40, 0.03], [0.70, 0.22, 0.02]), ([0.40, 0.10, 0.60], [0.85, 0.60, 0.90]), ([0.0, 0.50, 0.50], WHITE)];
    let profiles = tones
        .iter()
        .map(|&(a, b)| {
            Profile::new(0.0, -2.5).arc([0.0, 0.0], 2.5, -90.0, 0.0, 6, Paint::with(a, SPECKLE)).arc([0.0, 0.0], 2.5, 0.0, 90.0, 6, Paint::with(b, SPECKLE))
        })
        .collect();
    // A hollow rubber / plastic toy ball.
    lathe_model(profiles, 450.0)
}

pub fn torus() -> Built {
    let (big, small, nu, nv) = (3.0f32, 1.0f32, 24usize, 12usize);
    let dough = Paint::plain([0.78, 0.52, 0.25]);
    let icings = [[0.95, 0.45, 0.65], [0.20, 0.75, 0.85], [0.92, 0.92, 0.90]];
    let variants = icings
        .iter()
        .map(|&c| torus_section(big, small, 0.0, std::f32::consts::TAU, nu, nv, |j| if j < nv / 2 { Paint::with(c, SPECKLE) } else { dough }))
        .collect();
    let parts = (0..8).map(|k| (0..=3).flat_map(|s| tube_ring(big, small, ((k * 3 + s) as f32 * 15.0).to_radians(), nv)).collect()).collect();
    // A solid plastic toy ring.
    Built { variants, parts, density: 600.0 }
}

pub fn cone() -> Built {
    let (r, h) = (2.5f32, 5.5f32);
    let tones = [([0.80, 0.05, 0.55], WHITE), ([0.45, 0.80, 0.10], [0.10, 0.12, 0.12]), ([0.30, 0.35, 0.45], [0.95, 0.85, 0.20])];
    let at = |f: f32| r * (1.0 - f);
    let profiles = tones
        .iter()
        .map(|&(a, b)| {
            let (a, b) = (Paint::plain(a), Paint::plain(b));
            Profile::new(0.0, 0.0).line(r, 0.0, a.mix([0.0; 3], 0.3)).line(at(0.3), 0.3 * h, a).line(at(0.5), 0.5 * h, b).line(0.0, h, a)
        })
        .collect();
    lathe_model(profiles, 500.0)
}

pub fn pyramid() -> Built {
    let (a, h) = (2.5f32, 4.5f32);
    let tones = [[0.80, 0.68, 0.45], [0.10, 0.70, 0.65], [0.45, 0.15, 0.35]];
    let base = [(-a, -a), (a, -a), (a, a), (-a, a)].map(|(x, y)| Point3::new(x, y, 0.0));
    let apex = Point3::new(0.0, 0.0, h);
    let inside = Point3::new(0.0, 0.0, h / 4.0);
    let variants = tones
        .iter()
        .map(|&c| {
            let mut m = Mesh::default();
            convex_face(&mut m, &base, &inside, Paint::plain(c).mix([0.0; 3], 0.4));
            for i in 0..4 {
                let p = Paint::with(c, SPECKLE).mix([0.0; 3], if i % 2 == 0 { 0.0 } else { 0.2 });
                convex_face(&mut m, &[base[i], base[(i + 1) % 4], apex], &inside, p);
            }
            m
        })
        .collect::<Vec<_>>();
    let parts = vec![variants[0].points()];
    // Wood.
    Built { variants, parts, density: 650.0 }
}

pub fn capsule() -> Built {
    let (r, l) = (1.6f32, 7.0f32);
    let tones = [([0.50, 0.15, 0.70], WHITE), ([0.10, 0.55, 0.30], [0.95, 0.80, 0.20]), ([0.90, 0.30, 0.05], [0.15, 0.25, 0.55])];
    let profiles = tones
        .iter()
        .map(|&(a, b)| {
            let (a, b) = (Paint::plain(a), Paint::plain(b));
            Profile::new(0.0, 0.0).arc([0.0, r], r, -90.0, 0.0, 6, b).line(r, l / 2.0, b).line(r, l - r, a).arc([0.0, l - r], r, 0.0, 90.0, 6, a)
        })
        .collect();
    lathe_model(profiles, 500.0)
}

/// Mug dimensions (cm): outer radius, inner radius, height, bottom thickness.
const MUG: (f32, f32, f32, f32) = (3.5, 3.15, 7.5, 0.6);

/// Where the mug's handle (a torus section in the xz plane) sits.
fn handle_pose() -> Isometry3<f32> {
    let rot = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::FRAC_PI_2);
    Isometry3::from_parts(Translation3::new(3.3, 0.0, MUG.2 / 2.0 + 0.3), rot)
}

/// The handle: torus R 1.8, r 0.45, over ±95° so its capped ends sink into the wall.
const HANDLE: (f32, f32, f32) = (1.8, 0.45, 95.0);

pub fn mug() -> Built {
    let (ro, ri, h, t) = MUG;
    let tones = [([0.05, 0.10, 0.35], [0.90, 0.88, 0.82]), ([0.90, 0.85, 0.70], [0.95, 0.93, 0.88]), ([0.45, 0.80, 0.65], WHITE)];
    let (hr, hm, hdeg) = HANDLE;
    let u = hdeg.to_radians();
    let variants = tones
        .iter()
        .map(|&(o, i)| {
            let (o, i) = (Paint::plain(o), Paint::plain(i));
            let mut m = Profile::new(0.0, 0.0)
                .line(ro - 0.3, 0.0, o.mix([0.0; 3], 0.3))
                .arc([ro - 0.3, 0.3], 0.3, -90.0, 0.0, 3, o)
                .line(ro, h, o)
                .line(ri, h, i)
                .line(ri, t, i)
                .line(0.0, t, i.mix([0.0; 3], 0.15))
                .lathe(SEGMENTS);
            m.append(&torus_section(hr, hm, -u, u, 10, 8, |_| o).transformed(&handle_pose()));
            m
        })
        .collect();
    let mut parts: Vec<Vec<Point3<f32>>> = (0..8)
        .map(|k| {
            (0..=3)
                .flat_map(|s| {
                    let th = ((k * 3 + s) as f32 * 15.0f32).to_radians();
                    let (c, sn) = (th.cos(), th.sin());
                    [(ro, t), (ro, h), (ri, t), (ri, h)].map(|(r, z)| Point3::new(r * c, r * sn, z))
                })
                .collect()
        })
        .collect();
    parts.push([ring(ro, 0.0, SEGMENTS), ring(ro, t, SEGMENTS)].concat());
    for p in 0..3 {
        let stations = (0..=2).map(|s| -u + 2.0 * u * (p * 2 + s) as f32 / 6.0);
        parts.push(stations.flat_map(|su| tube_ring(hr, hm, su, 8)).map(|q| handle_pose() * q).collect());
    }
    // Ceramic: the collision parts are the walls themselves.
    Built { variants, parts, density: 2000.0 }
}

/// Bowl outer and inner wall ellipses: centre, semi-axes (r, z).
const BOWL_OUT: ([f32; 2], f32, f32) = ([2.5, 4.0], 3.0, 4.0);
const BOWL_IN: ([f32; 2], f32, f32) = ([2.5, 4.0], 2.6, 3.6);

pub fn bowl() -> Built {
    let tones = [
        (Paint::with([0.55, 0.33, 0.15], WOOD), Paint::with([0.65, 0.42, 0.22], WOOD)),
        (Paint::plain([0.35, 0.60, 0.90]), Paint::plain(WHITE)),
        (Paint::plain([0.50, 0.62, 0.45]), Paint::plain([0.85, 0.88, 0.78])),
    ];
    let (co, aro, azo) = BOWL_OUT;
    let (ci, ari, azi) = BOWL_IN;
    let variants = tones
        .iter()
        .map(|&(o, i)| {
            Profile::new(0.0, 0.0)
                .line(2.5, 0.0, o.mix([0.0; 3], 0.2))
                .ellipse(co, aro, azo, -90.0, 0.0, 8, o)
                .line(co[0] + ari, ci[1], i)
                .ellipse(ci, ari, azi, 0.0, -90.0, 8, i)
                .line(0.0, ci[1] - azi, i)
                .lathe(SEGMENTS)
        })
        .collect();
    let mut parts: Vec<Vec<Point3<f32>>> = Vec::new();
    for level in 0..2 {
        for k in 0..8 {
            let mut pts = Vec::new();
            for s in 0..=3 {
                let th = ((k * 3 + s) as f32 * 15.0f32).to_radians();
                for q in 0..=4 {
                    let phi = (-90.0 + 45.0 * level as f32 + 11.25 * q as f32).to_radians();
                    for (c, ar, az) in [BOWL_OUT, BOWL_IN] {
                        let (r, z) = (c[0] + ar * phi.cos(), c[1] + az * phi.sin());
                        pts.push(Point3::new(r * th.cos(), r * th.sin(), z));
                    }
                }
            }
            parts.push(pts);
        }
    }
    parts.push([ring(2.5, 0.0, SEGMENTS), ring(2.5, ci[1] - azi, SEGMENTS)].concat());
    // Plastic / wood walls (the parts are the walls).
    Built { variants, parts, density: 1000.0 }
}

pub fn hex_prism() -> Built {
    let (rc, hh) = (2.6f32, 2.0f32);
    let tones = [[0.80, 0.60, 0.15], [0.40, 0.45, 0.12], [0.20, 0.15, 0.55]];
    let outline: Vec<[f32; 2]> = (0..6).map(|i| (60.0 * i as f32).to_radians()).map(|a| [rc * a.cos(), rc * a.sin()]).collect();
    let variants = tones
        .iter()
        .map(|&c| {
            let mut m = Mesh::default();
            let side = |i: usize| Paint::plain(c).mix([1.0; 3], if i.is_multiple_of(2) { 0.0 } else { 0.15 });
            prism(&mut m, &outline, hh, side, Paint::with(c, WOOD).mix([0.0; 3], 0.25));
            m
        })
        .collect::<Vec<_>>();
    let parts = vec![variants[0].points()];
    // Wood.
    Built { variants, parts, density: 650.0 }
}
