//! Per-instance appearance: a small random scale, a palette variant and a
//! colour tint, so the objects of one pile are alike but not identical.

use super::mesh::Mesh;
use super::model::ObjectModel;
use nalgebra::{Point3, Vector3};

/// Largest uniform scale deviation (±10 %).
pub const SCALE_JITTER: f32 = 0.10;
/// Largest extra per-axis scale deviation (±3 %).
pub const AXIS_JITTER: f32 = 0.03;
/// Largest tint deviation per colour channel (±8 %).
pub const TINT_JITTER: f32 = 0.08;

/// How one instance of a model looks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InstanceStyle {
    /// Per-axis scale of the model's local frame.
    pub scale: Vector3<f32>,
    /// Index into [`ObjectModel::variants`].
    pub variant: usize,
    /// Per-channel colour multiplier (around 1).
    pub tint: [f32; 3],
}

impl InstanceStyle {
    /// The identity style of `variant`.
    pub fn plain(variant: usize) -> InstanceStyle {
        InstanceStyle { scale: Vector3::repeat(1.0), variant, tint: [1.0; 3] }
    }

    /// The instance's mesh: the variant scaled (normals corrected) and tinted.
    pub fn mesh(&self, model: &ObjectModel) -> Mesh {
        let mut m = model.variants[self.variant % model.variants.len()].clone();
        for v in &mut m.vertices {
            v.position = Vector3::from(v.position).component_mul(&self.scale).into();
            v.normal = Vector3::from(v.normal).component_div(&self.scale).normalize().into();
            v.color = [0, 1, 2].map(|k| (v.color[k] * self.tint[k]).clamp(0.0, 1.0));
        }
        m
    }

    /// The instance's collision parts (scaled).
    pub fn collision_parts(&self, model: &ObjectModel) -> Vec<Vec<Point3<f32>>> {
        model.collision_parts.iter().map(|part| part.iter().map(|p| Point3::from(p.coords.component_mul(&self.scale))).collect()).collect()
    }

    /// The instance's AABB half extents.
    pub fn half_extents(&self, model: &ObjectModel) -> Vector3<f32> {
        model.half_extents.component_mul(&self.scale)
    }
}

/// Draws an instance style: a uniform scale within ±10 % times a per-axis
/// factor within ±3 %, a uniformly chosen variant, and a tint within ±8 % per
/// channel. Deterministic for a seeded `rng`.
pub fn sample_style<R: rand::Rng>(model: &ObjectModel, rng: &mut R) -> InstanceStyle {
    let uniform = 1.0 + rng.random_range(-SCALE_JITTER..SCALE_JITTER);
    let scale = Vector3::from_fn(|_, _| uniform * (1.0 + rng.random_range(-AXIS_JITTER..AXIS_JITTER)));
    let variant = rng.random_range(0..model.variants.len());
    let tint = [(); 3].map(|_| 1.0 + rng.random_range(-TINT_JITTER..TINT_JITTER));
    InstanceStyle { scale, variant, tint }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::objects::{build_model, Category};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn deterministic_and_bounded() {
        let model = build_model(Category::Can);
        let draw = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            (0..200).map(|_| sample_style(&model, &mut rng)).collect::<Vec<_>>()
        };
        let (a, b) = (draw(7), draw(7));
        assert_eq!(a, b);
        assert_ne!(a, draw(8));
        let lo = (1.0 - SCALE_JITTER) * (1.0 - AXIS_JITTER);
        let hi = (1.0 + SCALE_JITTER) * (1.0 + AXIS_JITTER);
        let mut seen = vec![false; model.variants.len()];
        for s in &a {
            assert!(s.scale.iter().all(|&k| k >= lo && k <= hi), "{:?}", s.scale);
            assert!(s.scale.max() / s.scale.min() <= (1.0 + AXIS_JITTER) / (1.0 - AXIS_JITTER) + 1e-6);
            assert!(s.tint.iter().all(|&t| (t - 1.0).abs() <= TINT_JITTER));
            seen[s.variant] = true;
        }
        assert!(seen.iter().all(|&x| x), "every variant drawn");
    }

    #[test]
    fn styled_mesh_scales_and_tints() {
        let model = build_model(Category::Box);
        let style = InstanceStyle { scale: Vector3::new(1.1, 0.9, 1.0), variant: 1, tint: [1.05, 1.0, 0.95] };
        let m = style.mesh(&model);
        let (lo, hi) = m.bounds();
        assert!(((hi - lo) / 2.0 - style.half_extents(&model)).norm() < 1e-6);
        assert_eq!(m.indices, model.variants[1].indices);
        let parts = style.collision_parts(&model);
        assert!((parts[0].iter().map(|p| p.x).fold(f32::MIN, f32::max) - hi.x).abs() < 1e-6);
        assert_eq!(InstanceStyle::plain(0).mesh(&model).vertices, model.variants[0].vertices);
    }
}
