//! The eight extra shapes, seen only in pretraining (`odip dataset pretrain`):
//! with them `f_0` is pretrained on 16 categories instead of 8, so that it
//! has to follow its supports rather than learn a short list by heart. They
//! never appear in the cell or the test sets, and none is a cube, a can, a
//! box or a bottle (the nearest is the spool: a flanged 5.2 cm reel, seen from
//! above a disc like the can's top). Dimensions in cm:
//!
//! egg r 2.2, 5.8 tall (pastel two-tone halves / speckled brown); spinning top
//! r 2.8, 5 tall with a stem; dome (half ball) r 3; tri prism side 4.5, 7 long;
//! gem (octahedron) 5.2 across; spool r 2.6 flanges on an r 1.2 core, 6 tall;
//! arch (half cylinder) r 2.5, 5 long; star (five points) r 3.2 / 1.3, 1.8 thick.

use super::base::lathe_model;
use super::mesh::Mesh;
use super::model::Built;
use super::shapes::{convex_face, prism, slab_points, Paint, Profile, CHECKER, SPECKLE, WOOD};
use nalgebra::Point3;
use std::f32::consts::PI;

const SEGMENTS: usize = 24;
const WHITE: [f32; 3] = [0.9, 0.9, 0.88];

pub fn egg() -> Built {
    let tones = [
        (Paint::plain([0.95, 0.60, 0.70]), Paint::plain([0.98, 0.95, 0.80])),
        (Paint::with([0.55, 0.35, 0.20], SPECKLE), Paint::with([0.62, 0.42, 0.26], SPECKLE)),
        (Paint::plain([0.45, 0.70, 0.95]), Paint::plain([0.95, 0.85, 0.25])),
    ];
    let profiles = tones
        .iter()
        .map(|&(lo, hi)| Profile::new(0.0, 0.0).ellipse([0.0, 2.4], 2.2, 2.4, -90.0, 0.0, 8, lo).ellipse([0.0, 2.4], 2.2, 3.4, 0.0, 90.0, 8, hi))
        .collect();
    // Painted wood.
    lathe_model(profiles, 650.0)
}

/// The spinning top's profile: a point, a wide rim, a shoulder, a stem.
fn top_profile(body: Paint, rim: Paint, stem: Paint) -> Profile {
    Profile::new(0.0, 0.0).line(2.8, 2.2, body).line(2.8, 2.8, rim).line(0.5, 3.6, body).line(0.5, 5.0, stem).line(0.0, 5.0, stem)
}

pub fn top() -> Built {
    let tones = [
        ([0.85, 0.10, 0.10], [0.95, 0.85, 0.10], [0.20, 0.20, 0.20]),
        ([0.10, 0.35, 0.80], WHITE, [0.70, 0.10, 0.10]),
        ([0.95, 0.55, 0.05], [0.20, 0.55, 0.20], [0.95, 0.95, 0.95]),
    ];
    let profiles: Vec<Profile> = tones.iter().map(|&(b, r, s)| top_profile(Paint::plain(b), Paint::with(r, CHECKER), Paint::plain(s))).collect();
    let variants = profiles.iter().map(|p| p.lathe(SEGMENTS)).collect();
    let parts = vec![slab_points(&profiles[0], -1.0, 3.6, SEGMENTS), slab_points(&profiles[0], 3.6, 5.0, SEGMENTS)];
    // Turned wood.
    Built { variants, parts, density: 700.0 }
}

pub fn dome() -> Built {
    let tones = [([0.95, 0.25, 0.35], [0.60, 0.10, 0.15]), ([0.30, 0.85, 0.55], [0.10, 0.45, 0.25]), ([0.85, 0.80, 0.95], [0.45, 0.35, 0.60])];
    let profiles = tones
        .iter()
        .map(|&(top, bottom)| Profile::new(0.0, 0.0).line(3.0, 0.0, Paint::plain(bottom)).arc([0.0, 0.0], 3.0, 0.0, 90.0, 8, Paint::with(top, SPECKLE)))
        .collect();
    // A jelly-mould-like rubber half ball.
    lathe_model(profiles, 900.0)
}

pub fn tri_prism() -> Built {
    let s = 4.5f32;
    let tri = [[-s / 2.0, -s * 3f32.sqrt() / 6.0], [s / 2.0, -s * 3f32.sqrt() / 6.0], [0.0, s * 3f32.sqrt() / 3.0]];
    let tones = [([0.95, 0.80, 0.15], [0.55, 0.30, 0.10]), ([0.75, 0.20, 0.55], WHITE), ([0.20, 0.65, 0.85], [0.15, 0.15, 0.35])];
    let variants: Vec<Mesh> = tones
        .iter()
        .map(|&(side, cap)| {
            let mut m = Mesh::default();
            prism(&mut m, &tri, 3.5, |i| Paint::plain(side).mix([0.0; 3], 0.1 * i as f32), Paint::plain(cap));
            m
        })
        .collect();
    let parts = vec![variants[0].points()];
    // Plastic.
    Built { variants, parts, density: 600.0 }
}

pub fn gem() -> Built {
    let r = 2.6f32;
    let axes = [Point3::new(r, 0.0, 0.0), Point3::new(0.0, r, 0.0), Point3::new(-r, 0.0, 0.0), Point3::new(0.0, -r, 0.0)];
    let (up, down, o) = (Point3::new(0.0, 0.0, r), Point3::new(0.0, 0.0, -r), Point3::origin());
    let tones = [[0.10, 0.75, 0.70], [0.85, 0.15, 0.25], [0.55, 0.30, 0.85]];
    let variants: Vec<Mesh> = tones
        .iter()
        .map(|&c| {
            let mut m = Mesh::default();
            for i in 0..4 {
                let shade = if i % 2 == 0 { 0.0 } else { 0.25 };
                convex_face(&mut m, &[axes[i], axes[(i + 1) % 4], up], &o, Paint::plain(c).mix([1.0; 3], shade));
                convex_face(&mut m, &[axes[i], axes[(i + 1) % 4], down], &o, Paint::plain(c).mix([0.0; 3], shade));
            }
            m
        })
        .collect();
    let parts = vec![variants[0].points()];
    // Acrylic.
    Built { variants, parts, density: 1200.0 }
}

fn spool_profile(flange: Paint, thread: Paint) -> Profile {
    Profile::new(0.0, 0.0)
        .line(2.6, 0.0, flange.mix([0.0; 3], 0.2))
        .line(2.6, 0.8, flange)
        .line(1.2, 1.2, flange)
        .line(1.2, 4.8, thread)
        .line(2.6, 5.2, flange)
        .line(2.6, 6.0, flange)
        .line(0.0, 6.0, flange.mix([0.0; 3], 0.2))
}

pub fn spool() -> Built {
    let threads = [[0.80, 0.05, 0.10], [0.10, 0.30, 0.75], [0.15, 0.60, 0.20]];
    let wood = Paint::with([0.70, 0.52, 0.32], WOOD);
    let profiles: Vec<Profile> = threads.iter().map(|&c| spool_profile(wood, Paint::with(c, SPECKLE))).collect();
    let variants = profiles.iter().map(|p| p.lathe(SEGMENTS)).collect();
    let p = &profiles[0];
    let parts = vec![slab_points(p, 0.0, 1.2, SEGMENTS), slab_points(p, 1.2, 4.8, SEGMENTS), slab_points(p, 4.8, 6.0, SEGMENTS)];
    // Wood and thread.
    Built { variants, parts, density: 600.0 }
}

pub fn arch() -> Built {
    let (r, hl, n) = (2.5f32, 2.5f32, 12usize);
    let rim = |k: usize, y: f32| {
        let a = PI * k as f32 / n as f32;
        Point3::new(r * a.cos(), y, r * a.sin())
    };
    let inside = Point3::new(0.0, 0.0, r / 3.0);
    let tones = [([0.90, 0.45, 0.10], [0.95, 0.90, 0.80]), ([0.25, 0.25, 0.75], [0.95, 0.80, 0.20]), ([0.60, 0.75, 0.20], [0.35, 0.20, 0.10])];
    let variants: Vec<Mesh> = tones
        .iter()
        .map(|&(body, ends)| {
            let mut m = Mesh::default();
            for k in 0..n {
                let p = Paint::plain(body).mix([1.0; 3], if k % 2 == 0 { 0.0 } else { 0.12 });
                convex_face(&mut m, &[rim(k, -hl), rim(k + 1, -hl), rim(k + 1, hl), rim(k, hl)], &inside, p);
            }
            convex_face(&mut m, &[rim(0, -hl), rim(n, -hl), rim(n, hl), rim(0, hl)], &inside, Paint::plain(body).mix([0.0; 3], 0.3));
            for y in [-hl, hl] {
                let pts: Vec<_> = (0..=n).map(|k| rim(k, y)).collect();
                convex_face(&mut m, &pts, &inside, Paint::plain(ends));
            }
            m
        })
        .collect();
    let parts = vec![variants[0].points()];
    // Wood.
    Built { variants, parts, density: 650.0 }
}

/// The star's outline: tip `i` at 90° + 72° i, radius 3.2; notches at 1.3 between.
fn star_point(k: usize) -> [f32; 2] {
    let a = (90.0 + 36.0 * k as f32).to_radians();
    let r = if k.is_multiple_of(2) { 3.2 } else { 1.3 };
    [r * a.cos(), r * a.sin()]
}

pub fn star() -> Built {
    let hh = 0.9f32;
    let tones = [[0.95, 0.80, 0.05], [0.85, 0.10, 0.45], [0.20, 0.70, 0.90]];
    let at = |k: usize, z: f32| {
        let p = star_point(k % 10);
        Point3::new(p[0], p[1], z)
    };
    let variants: Vec<Mesh> = tones
        .iter()
        .map(|&c| {
            let mut m = Mesh::default();
            for k in 0..10 {
                // Side face k runs from outline point k to k + 1; it bounds the kite of
                // whichever of the two is a tip, so that kite's centre is inside.
                let tip = if k % 2 == 0 { k } else { k + 1 };
                let inside = Point3::from((at(tip + 9, 0.0).coords + at(tip, 0.0).coords + at(tip + 1, 0.0).coords) / 4.0);
                let shade = if k % 2 == 0 { 0.0 } else { 0.2 };
                convex_face(&mut m, &[at(k, -hh), at(k + 1, -hh), at(k + 1, hh), at(k, hh)], &inside, Paint::plain(c).mix([0.0; 3], shade));
            }
            for tip in (0..10).step_by(2) {
                for z in [-hh, hh] {
                    let kite = [Point3::new(0.0, 0.0, z), at(tip + 9, z), at(tip, z), at(tip + 1, z)];
                    let inside = Point3::new(0.0, 0.0, -z);
                    convex_face(&mut m, &kite, &inside, Paint::plain(c).mix([1.0; 3], 0.15));
                }
            }
            m
        })
        .collect();
    let parts = (0..10)
        .step_by(2)
        .map(|tip| [-hh, hh].iter().flat_map(|&z| [Point3::new(0.0, 0.0, z), at(tip + 9, z), at(tip, z), at(tip + 1, z)]).collect())
        .collect();
    // Foam-filled plastic.
    Built { variants, parts, density: 500.0 }
}
