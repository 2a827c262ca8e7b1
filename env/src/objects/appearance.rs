//! The appearance bank of the procedural universe: one distribution of paints,
//! patterns and layouts shared by every generated category. By default it is drawn
//! anew for each instance, so that appearance says nothing about category; with
//! [`Looks::Owned`] a share of the categories own a few looks drawn once from the
//! bank, as the named categories own their palettes.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::mesh::Mesh;
use super::shapes::{Paint, CHECKER, DOTS, NOISE, PLAIN, SPECKLE, STRIPES, WOOD};

/// How the paints of an appearance are laid over an object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Layout {
    /// One paint all over.
    Single,
    /// Two halves across the object's local `axis` (0 x, 1 y, 2 z).
    Split { axis: usize },
    /// A band (a label) across `axis`, from `lo` to `hi` in `[-1, 1]` of the half extent.
    Band { axis: usize, lo: f32, hi: f32 },
}

/// One instance's look.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Appearance {
    pub primary: Paint,
    pub secondary: Paint,
    pub layout: Layout,
}

/// Every pattern the bank draws from.
pub const PATTERNS: [u32; 7] = [PLAIN, CHECKER, WOOD, SPECKLE, STRIPES, DOTS, NOISE];

/// A colour from HSV (`h` in turns, `s`, `v` in `[0, 1]`).
pub fn hsv(h: f32, s: f32, v: f32) -> [f32; 3] {
    let h6 = (h.rem_euclid(1.0)) * 6.0;
    let c = v * s;
    let x = c * (1.0 - ((h6 % 2.0) - 1.0).abs());
    let (r, g, b) = match h6 as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}

fn paint<R: Rng>(rng: &mut R) -> Paint {
    let color = hsv(rng.random::<f32>(), rng.random_range(0.0..0.95), rng.random_range(0.2..0.95));
    // half the surfaces plain, the other half one of the six patterns
    let pattern = if rng.random_bool(0.5) { PLAIN } else { PATTERNS[rng.random_range(1..PATTERNS.len())] };
    Paint { color, pattern }
}

/// How the instances of universe categories get their looks.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Looks {
    /// Every instance draws a fresh appearance from the bank: only shape tells
    /// categories apart.
    #[default]
    PerInstance,
    /// Each category owns its looks with probability `share` (a frozen draw per
    /// category, so the owning categories at a smaller share are a subset of those at
    /// a larger one): 1 to 3 appearances drawn once from the same bank, of which each
    /// instance takes one, every colour channel tinted within ±[`OWNED_TINT`]. That is
    /// how the named categories look (a few palettes each, tinted ±8 %), so supports
    /// and query then share appearance as well as shape. The other categories draw
    /// per instance.
    Owned { share: f32 },
}

/// The tint range of an owned look's instances (as the named categories' ±8 %).
pub const OWNED_TINT: f32 = 0.08;

/// The looks universe category `index` owns at `share`, or none (draw per instance).
/// Frozen: a function of `index` and `share` alone.
pub fn owned_looks(index: u16, share: f32) -> Option<Vec<Appearance>> {
    let mut rng = ChaCha8Rng::seed_from_u64(0x0DD1_100C_u64 ^ ((index as u64) << 20));
    if rng.random::<f32>() >= share {
        return None;
    }
    let n = rng.random_range(1..=3);
    Some((0..n).map(|_| Appearance::sample(&mut rng)).collect())
}

impl Looks {
    /// The appearance of a new instance of universe category `index`.
    pub fn draw<R: Rng>(self, index: u16, rng: &mut R) -> Appearance {
        let owned = match self {
            Looks::PerInstance => None,
            Looks::Owned { share } => owned_looks(index, share),
        };
        let Some(looks) = owned else { return Appearance::sample(rng) };
        let mut a = looks[rng.random_range(0..looks.len())];
        let tint = [(); 3].map(|_| 1.0 + rng.random_range(-OWNED_TINT..OWNED_TINT));
        for p in [&mut a.primary, &mut a.secondary] {
            p.color = [0, 1, 2].map(|k| (p.color[k] * tint[k]).clamp(0.0, 1.0));
        }
        a
    }
}

impl Appearance {
    /// Draws an appearance from the shared bank.
    pub fn sample<R: Rng>(rng: &mut R) -> Appearance {
        let (primary, secondary) = (paint(rng), paint(rng));
        let layout = match rng.random_range(0..3) {
            0 => Layout::Single,
            1 => Layout::Split { axis: rng.random_range(0..3) },
            _ => {
                let c = rng.random_range(-0.6..0.6f32);
                let w = rng.random_range(0.15..0.45f32);
                Layout::Band { axis: rng.random_range(0..3), lo: c - w, hi: c + w }
            }
        };
        Appearance { primary, secondary, layout }
    }

    /// Paints `mesh` (in its local frame, half extents `half`): each vertex takes the
    /// paint of its place in the layout.
    pub fn paint(&self, mesh: &mut Mesh, half: Vector3<f32>) {
        for v in &mut mesh.vertices {
            let u = |a: usize| v.position[a] / half[a].max(1e-6);
            let second = match self.layout {
                Layout::Single => false,
                Layout::Split { axis } => u(axis) > 0.0,
                Layout::Band { axis, lo, hi } => (lo..hi).contains(&u(axis)),
            };
            let p = if second { self.secondary } else { self.primary };
            v.color = p.color;
            v.pattern = p.pattern;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_bank_spans_colours_patterns_and_layouts() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let draws: Vec<Appearance> = (0..500).map(|_| Appearance::sample(&mut rng)).collect();
        let patterns: std::collections::HashSet<u32> = draws.iter().map(|a| a.primary.pattern).collect();
        assert_eq!(patterns.len(), PATTERNS.len());
        assert!(draws.iter().any(|a| a.layout == Layout::Single));
        assert!(draws.iter().any(|a| matches!(a.layout, Layout::Band { .. })));
        assert!(draws.iter().all(|a| a.primary.color.iter().all(|c| (0.0..=1.0).contains(c))));
        let reds = draws.iter().filter(|a| a.primary.color[0] > a.primary.color[1] + 0.2 && a.primary.color[0] > a.primary.color[2] + 0.2).count();
        assert!(reds > 20 && reds < 200, "{reds} of 500 reddish");
        let near = |a: [f32; 3], b: [f32; 3]| (0..3).all(|k| (a[k] - b[k]).abs() < 1e-5);
        assert!(near(hsv(0.0, 1.0, 1.0), [1.0, 0.0, 0.0]));
        assert!(near(hsv(0.5, 1.0, 0.5), [0.0, 0.5, 0.5]));
        assert!(near(hsv(0.25, 0.0, 0.7), [0.7, 0.7, 0.7]));
    }

    #[test]
    fn owned_looks_are_frozen_nested_and_tinted_within_range() {
        let owners = |share| (0..400u16).filter(|&i| owned_looks(i, share).is_some()).collect::<Vec<_>>();
        let (half, most) = (owners(0.5), owners(0.8));
        assert!(half.len() > 150 && half.len() < 250, "{} of 400 own looks at 0.5", half.len());
        assert!(half.iter().all(|i| most.contains(i)), "owners at 0.5 own at 0.8 too");
        assert!(owners(0.0).is_empty() && owners(1.0).len() == 400);
        let looks = owned_looks(half[0], 0.5).unwrap();
        assert!((1..=3).contains(&looks.len()));
        assert_eq!(Some(looks.clone()), owned_looks(half[0], 0.9));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..50 {
            let a = Looks::Owned { share: 0.5 }.draw(half[0], &mut rng);
            let same = |l: &&Appearance| l.layout == a.layout && l.primary.pattern == a.primary.pattern && l.secondary.pattern == a.secondary.pattern;
            let base = looks.iter().find(same).expect("an instance wears one of its category's looks");
            for k in 0..3 {
                let (c, b) = (a.primary.color[k], base.primary.color[k]);
                assert!(c >= (b * (1.0 - OWNED_TINT)).min(1.0) - 1e-6 && c <= (b * (1.0 + OWNED_TINT)).min(1.0) + 1e-6, "{c} from {b}");
            }
        }
        // per instance, and for a category without looks of its own, the bank itself
        let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(5), ChaCha8Rng::seed_from_u64(5));
        let lone = (0..400u16).find(|i| !half.contains(i)).unwrap();
        assert_eq!(Looks::PerInstance.draw(half[0], &mut r1), Appearance::sample(&mut r2));
        assert_eq!(Looks::Owned { share: 0.5 }.draw(lone, &mut r1), Appearance::sample(&mut r2));
    }
}
