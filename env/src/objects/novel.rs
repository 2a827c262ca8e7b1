//! The four novel categories, shaped and proportioned after their YCB models
//! (dimensions in cm; [`super::model::build_model`] converts to metres):
//!
//! - cube: a YCB painted wooden toy block, 2.9 cm side, chamfered edges;
//!   red, green, blue and yellow variants with wood grain.
//! - can: the YCB tomato soup can (6.6 cm across, 10.1 cm tall) scaled to r 2.4,
//!   h 6.6; two-tone label, grey metallic rims, a recessed lid.
//! - box: the YCB gelatin / pudding box, 3 × 6 × 8 cm, with a label stripe on
//!   the front and differently coloured end flaps so orientation is visible.
//! - bottle: the YCB mustard bottle: body r 2.3 h 6.5, a tapered shoulder, a
//!   neck r 0.9, and a cap of another colour, 10.5 cm tall.

use super::model::Built;
use super::shapes::{convex_face, slab_points, Paint, Profile, SPECKLE, WOOD};
use nalgebra::Point3;

/// Raw beech, for the cube's chamfers.
const RAW_WOOD: [f32; 3] = [0.62, 0.45, 0.27];
const STEEL: Paint = Paint::with([0.55, 0.56, 0.58], SPECKLE);
const STEEL_DARK: Paint = Paint::with([0.40, 0.41, 0.43], SPECKLE);

/// Segments around the can and bottle.
const SEGMENTS: usize = 24;

pub fn cube() -> Built {
    let colours = [[0.70, 0.06, 0.05], [0.06, 0.45, 0.10], [0.05, 0.16, 0.60], [0.90, 0.68, 0.04]];
    let variants: Vec<_> = colours.iter().map(|&c| cube_mesh(Paint::with(c, WOOD))).collect();
    let parts = vec![variants[0].points()];
    Built { variants, parts, density: 650.0 }
}

/// A 2.9 cm cube with 0.15 cm chamfers: 6 faces, 12 edge strips, 8 corner triangles.
fn cube_mesh(face: Paint) -> super::mesh::Mesh {
    let (a, b) = (1.45f32, 1.30f32);
    let edge = face.mix(RAW_WOOD, 0.35);
    let corner_pt = |s: [f32; 3], k: usize| {
        let mut q = [s[0] * b, s[1] * b, s[2] * b];
        q[k] = s[k] * a;
        Point3::from(q)
    };
    let sg = [-1.0f32, 1.0];
    let corners: Vec<[f32; 3]> = (0..8).map(|i| [0, 1, 2].map(|k| sg[(i >> k) & 1])).collect();
    let o = Point3::origin();
    let mut m = super::mesh::Mesh::default();
    for k in 0..3 {
        for sk in sg {
            let pts: Vec<_> = corners.iter().filter(|s| s[k] == sk).map(|&s| corner_pt(s, k)).collect();
            convex_face(&mut m, &pts, &o, face);
        }
        let (i, j) = ((k + 1) % 3, (k + 2) % 3);
        for si in sg {
            for sj in sg {
                let pts: Vec<_> = corners.iter().filter(|s| s[i] == si && s[j] == sj).flat_map(|&s| [corner_pt(s, i), corner_pt(s, j)]).collect();
                convex_face(&mut m, &pts, &o, edge);
            }
        }
    }
    for &s in &corners {
        convex_face(&mut m, &[corner_pt(s, 0), corner_pt(s, 1), corner_pt(s, 2)], &o, edge);
    }
    m
}

/// The can's profile: r 2.4, h 6.6; `top` / `bottom` are the label halves.
fn can_profile(top: Paint, bottom: Paint) -> Profile {
    let (r, h) = (2.4f32, 6.6f32);
    Profile::new(0.0, 0.12)
        .line(r - 0.3, 0.12, STEEL_DARK)
        .line(r - 0.15, 0.0, STEEL_DARK)
        .line(r, 0.2, STEEL)
        .line(r, 0.5, STEEL)
        .line(r, h / 2.0, bottom)
        .line(r, h - 0.5, top)
        .line(r, h - 0.2, STEEL)
        .line(r - 0.15, h, STEEL)
        .line(r - 0.3, h - 0.12, STEEL)
        .line(0.0, h - 0.12, STEEL_DARK)
}

pub fn can() -> Built {
    let labels = [
        ([0.62, 0.03, 0.03], [0.85, 0.84, 0.80]), // tomato soup: red over white
        ([0.05, 0.22, 0.55], [0.88, 0.80, 0.55]), // blue over cream
        ([0.10, 0.38, 0.12], [0.92, 0.78, 0.10]), // green over yellow
    ];
    let variants: Vec<_> = labels.iter().map(|&(t, b)| can_profile(Paint::plain(t), Paint::plain(b)).lathe(SEGMENTS)).collect();
    let parts = vec![slab_points(&can_profile(STEEL, STEEL), -1.0, 10.0, SEGMENTS)];
    // A full 350 g soup can is ~0.9 g/cm^3; the cell's cans are treated as
    // partly filled (the brief's hollow-container range).
    Built { variants, parts, density: 550.0 }
}

/// Box palette: main faces, label stripe, top flap, bottom flap.
struct BoxPaint {
    body: Paint,
    stripe: Paint,
    top: Paint,
    bottom: Paint,
}

/// A 3 × 6 × 8 cm box (x thin, z long). The side faces are cut into three
/// bands along z; the middle band is the label stripe on +x, +y and -y.
fn box_mesh(p: &BoxPaint) -> super::mesh::Mesh {
    let (hx, hy, hz) = (1.5f32, 3.0f32, 4.0f32);
    let zs = [-hz, -1.0, 1.6, hz];
    let o = Point3::origin();
    let mut m = super::mesh::Mesh::default();
    for band in 0..3 {
        let (z0, z1) = (zs[band], zs[band + 1]);
        for (face, (ax, s)) in [(0usize, 1.0f32), (0, -1.0), (1, 1.0), (1, -1.0)].into_iter().enumerate() {
            let pts: Vec<Point3<f32>> = [(-1.0, z0), (1.0, z0), (1.0, z1), (-1.0, z1)]
                .iter()
                .map(|&(t, z)| if ax == 0 { Point3::new(s * hx, t * hy, z) } else { Point3::new(t * hx, s * hy, z) })
                .collect();
            let paint = if band == 1 && face != 1 {
                p.stripe
            } else if ax == 1 {
                p.body.mix([0.0; 3], 0.15)
            } else {
                p.body
            };
            convex_face(&mut m, &pts, &o, paint);
        }
    }
    for (z, paint) in [(hz, p.top), (-hz, p.bottom)] {
        let pts = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].map(|(x, y)| Point3::new(x * hx, y * hy, z));
        convex_face(&mut m, &pts, &o, paint);
    }
    m
}

pub fn cardboard_box() -> Built {
    let palettes = [
        // chocolate pudding: brown with a cream stripe
        BoxPaint {
            body: Paint::plain([0.30, 0.13, 0.05]),
            stripe: Paint::plain([0.85, 0.75, 0.55]),
            top: Paint::plain([0.80, 0.78, 0.72]),
            bottom: Paint::plain([0.15, 0.06, 0.02]),
        },
        // strawberry gelatin: red with a yellow stripe
        BoxPaint {
            body: Paint::plain([0.60, 0.05, 0.12]),
            stripe: Paint::plain([0.95, 0.80, 0.10]),
            top: Paint::plain([0.85, 0.85, 0.85]),
            bottom: Paint::plain([0.30, 0.02, 0.06]),
        },
        // blue box with an orange stripe
        BoxPaint {
            body: Paint::plain([0.06, 0.20, 0.55]),
            stripe: Paint::plain([0.95, 0.45, 0.05]),
            top: Paint::plain([0.90, 0.90, 0.88]),
            bottom: Paint::plain([0.03, 0.08, 0.25]),
        },
    ];
    let variants: Vec<_> = palettes.iter().map(box_mesh).collect();
    let parts = vec![variants[0].points()];
    // Cardboard with contents: YCB pudding 187 g / 343 cm^3, gelatin 97 g / 271 cm^3.
    Built { variants, parts, density: 450.0 }
}

/// Heights of the bottle's sections (cm): body top, shoulder top, neck top, total.
const BODY_TOP: f32 = 6.5;
const SHOULDER_TOP: f32 = 8.0;
const NECK_TOP: f32 = 9.5;
const BOTTLE_H: f32 = 10.5;

fn bottle_profile(body: Paint, label: Paint, cap: Paint) -> Profile {
    let (r, rn, rc) = (2.3f32, 0.9f32, 1.1f32);
    Profile::new(0.0, 0.0)
        .line(r - 0.3, 0.0, body)
        .arc([r - 0.3, 0.3], 0.3, -90.0, 0.0, 3, body)
        .line(r, 1.4, body)
        .line(r, 5.2, label)
        .line(r, BODY_TOP, body)
        .arc([r - 0.6, BODY_TOP], 0.6, 0.0, 45.0, 2, body)
        .line(rn + 0.25, SHOULDER_TOP - 0.15, body)
        .line(rn, SHOULDER_TOP, body)
        .line(rn, NECK_TOP, body)
        .line(rc, NECK_TOP, cap)
        .line(rc, BOTTLE_H - 0.35, cap)
        .line(0.4, BOTTLE_H, cap)
        .line(0.0, BOTTLE_H, cap)
}

pub fn bottle() -> Built {
    let palettes = [
        ([0.90, 0.62, 0.02], [0.75, 0.05, 0.04], [0.92, 0.70, 0.03]), // mustard yellow, red label, yellow cap
        ([0.85, 0.85, 0.82], [0.90, 0.40, 0.05], [0.05, 0.20, 0.60]), // white, orange label, blue cap
        ([0.15, 0.45, 0.20], [0.95, 0.85, 0.30], [0.88, 0.88, 0.86]), // green, yellow label, white cap
    ];
    let variants: Vec<_> = palettes.iter().map(|&(b, l, c)| bottle_profile(Paint::plain(b), Paint::plain(l), Paint::plain(c)).lathe(SEGMENTS)).collect();
    let p = bottle_profile(STEEL, STEEL, STEEL);
    let parts =
        vec![slab_points(&p, 0.0, BODY_TOP, SEGMENTS), slab_points(&p, BODY_TOP, SHOULDER_TOP, SEGMENTS), slab_points(&p, SHOULDER_TOP, BOTTLE_H, SEGMENTS)];
    // Squeezable plastic bottle, partly filled (YCB mustard: 603 g full).
    Built { variants, parts, density: 450.0 }
}
