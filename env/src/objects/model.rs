//! [`ObjectModel`]: the canonical geometry, palette variants, convex collision
//! parts and density of one category, in metres, centred on its bounding box.

use super::category::Category;
use super::mesh::Mesh;
use super::{base, extra, novel};
use nalgebra::{Point3, Vector3};

/// What a category builder returns, in centimetres, in any frame.
pub(crate) struct Built {
    pub variants: Vec<Mesh>,
    pub parts: Vec<Vec<Point3<f32>>>,
    pub density: f32,
}

/// The model of one category.
#[derive(Clone, Debug)]
pub struct ObjectModel {
    pub category: Category,
    /// At least three palette / label variants with the same geometry (same
    /// vertex positions, normals and indices; only colours and patterns differ),
    /// in the local frame: metres, origin at the AABB centre.
    pub variants: Vec<Mesh>,
    /// Convex pieces, as point sets whose convex hulls approximate the shape
    /// (one for convex shapes, several for the torus, mug, bowl and the
    /// bottle), in the same frame as `variants`.
    pub collision_parts: Vec<Vec<Point3<f32>>>,
    /// Density of the collision parts in kg/m³: an effective one for closed
    /// containers (can, bottle, box), the material's for the mug and bowl,
    /// whose parts are their walls.
    pub density: f32,
    /// Half size of the local AABB, metres.
    pub half_extents: Vector3<f32>,
}

impl ObjectModel {
    /// Full AABB size, metres.
    pub fn extents(&self) -> Vector3<f32> {
        self.half_extents * 2.0
    }

    /// Triangle count of one variant.
    pub fn triangle_count(&self) -> usize {
        self.variants[0].triangle_count()
    }
}

/// Builds the canonical model of `category` (deterministic; cheap enough to
/// call once per category and cache).
pub fn build_model(category: Category) -> ObjectModel {
    let built = match category {
        Category::Cube => novel::cube(),
        Category::Can => novel::can(),
        Category::Box => novel::cardboard_box(),
        Category::Bottle => novel::bottle(),
        Category::Sphere => base::sphere(),
        Category::Torus => base::torus(),
        Category::Cone => base::cone(),
        Category::Pyramid => base::pyramid(),
        Category::Capsule => base::capsule(),
        Category::Mug => base::mug(),
        Category::Bowl => base::bowl(),
        Category::HexPrism => base::hex_prism(),
        Category::Egg => extra::egg(),
        Category::Top => extra::top(),
        Category::Dome => extra::dome(),
        Category::TriPrism => extra::tri_prism(),
        Category::Gem => extra::gem(),
        Category::Spool => extra::spool(),
        Category::Arch => extra::arch(),
        Category::Star => extra::star(),
        Category::Universe(id) => return super::universe::universe_model(id),
    };
    finish(category, built)
}

/// Centres a built model on its AABB and converts it to metres.
pub(crate) fn finish(category: Category, built: Built) -> ObjectModel {
    let (lo, hi) = built.variants[0].bounds();
    let centre = nalgebra::center(&lo, &hi).coords;
    const CM: f32 = 0.01;
    let to_m = |p: [f32; 3]| -> [f32; 3] { ((Vector3::from(p) - centre) * CM).into() };
    let variants = built
        .variants
        .into_iter()
        .map(|mut m| {
            for v in &mut m.vertices {
                v.position = to_m(v.position);
            }
            m
        })
        .collect();
    let collision_parts = built.parts.into_iter().map(|part| part.into_iter().map(|p| Point3::from(to_m(p.coords.into()))).collect()).collect();
    ObjectModel { category, variants, collision_parts, density: built.density, half_extents: (hi - lo) * (CM / 2.0) }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::collections::HashMap;
    use std::f32::consts::PI;

    /// Signed volume by the divergence theorem, in the mesh's units cubed.
    pub(crate) fn signed_volume(m: &Mesh) -> f32 {
        m.indices
            .chunks(3)
            .map(|t| {
                let [a, b, c] = [0, 1, 2].map(|k| Vector3::from(m.vertices[t[k] as usize].position));
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    /// Every directed edge (vertices welded by position) is matched by its reverse.
    pub(crate) fn assert_closed(m: &Mesh, what: &str) {
        let key = |i: u32| m.vertices[i as usize].position.map(|x| (x * 1e6).round() as i64);
        let mut edges: HashMap<([i64; 3], [i64; 3]), i32> = HashMap::new();
        for t in m.indices.chunks(3) {
            for k in 0..3 {
                let (a, b) = (key(t[k]), key(t[(k + 1) % 3]));
                assert_ne!(a, b, "{what}: degenerate triangle");
                *edges.entry((a, b)).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &edges {
            assert_eq!(edges.get(&(b, a)).copied().unwrap_or(0), n, "{what}: open or misoriented edge {a:?} -> {b:?}");
        }
    }

    /// Analytic volumes (cm³) of the shapes that have a simple one.
    fn analytic_cm3(c: Category) -> Option<f32> {
        let frustum = |h: f32, r0: f32, r1: f32| PI * h / 3.0 * (r0 * r0 + r0 * r1 + r1 * r1);
        Some(match c {
            Category::Cube => 2.9f32.powi(3),
            Category::Can => PI * 2.4 * 2.4 * 6.6,
            Category::Box => 3.0 * 6.0 * 8.0,
            Category::Bottle => PI * 2.3 * 2.3 * 6.5 + frustum(1.5, 2.3, 0.9) + PI * 0.81 * 1.5 + PI * 1.21 * 0.65 + frustum(0.35, 1.1, 0.4),
            Category::Sphere => 4.0 / 3.0 * PI * 2.5f32.powi(3),
            Category::Torus => 2.0 * PI * PI * 3.0 * 1.0,
            Category::Cone => frustum(5.5, 2.5, 0.0),
            Category::Pyramid => 25.0 * 4.5 / 3.0,
            Category::Capsule => PI * 1.6 * 1.6 * 3.8 + 4.0 / 3.0 * PI * 1.6f32.powi(3),
            Category::HexPrism => 1.5 * 3f32.sqrt() * 2.6 * 2.6 * 4.0,
            Category::Mug => PI * (3.5 * 3.5 * 7.5 - 3.15 * 3.15 * 6.9),
            Category::Bowl | Category::Universe(_) => return None,
            Category::Egg => 2.0 / 3.0 * PI * 2.2 * 2.2 * (2.4 + 3.4),
            Category::Top => frustum(2.2, 0.0, 2.8) + PI * 2.8 * 2.8 * 0.6 + frustum(0.8, 2.8, 0.5) + PI * 0.25 * 1.4,
            Category::Dome => 2.0 / 3.0 * PI * 27.0,
            Category::TriPrism => 3f32.sqrt() / 4.0 * 4.5 * 4.5 * 7.0,
            Category::Gem => 4.0 / 3.0 * 2.6f32.powi(3),
            Category::Spool => 2.0 * (PI * 2.6 * 2.6 * 0.8 + frustum(0.4, 2.6, 1.2)) + PI * 1.2 * 1.2 * 3.6,
            Category::Arch => PI * 2.5 * 2.5 / 2.0 * 5.0,
            Category::Star => 5.0 * 1.3 * 3.2 * 36f32.to_radians().sin() * 1.8,
        })
    }

    fn is_convex(c: Category) -> bool {
        !matches!(c, Category::Torus | Category::Mug | Category::Bowl | Category::Bottle | Category::Can | Category::Top | Category::Spool | Category::Star)
    }

    #[test]
    fn meshes_closed_outward_and_in_budget() {
        for c in Category::EVERY {
            let m = build_model(c);
            assert!(m.variants.len() >= 3, "{c}: {} variants", m.variants.len());
            assert!(m.triangle_count() <= 1500, "{c}: {} triangles", m.triangle_count());
            for (i, v) in m.variants.iter().enumerate() {
                assert_closed(v, &format!("{c} variant {i}"));
                assert_eq!(v.indices, m.variants[0].indices, "{c}: variant {i} indices differ");
                for (a, b) in v.vertices.iter().zip(&m.variants[0].vertices) {
                    assert_eq!((a.position, a.normal), (b.position, b.normal), "{c}: variant {i} geometry differs");
                }
                assert!(v.vertices.iter().all(|x| (Vector3::from(x.normal).norm() - 1.0).abs() < 1e-3), "{c}: normal length");
            }
            let colours: std::collections::HashSet<_> =
                m.variants.iter().map(|v| v.vertices.iter().map(|x| x.color.map(f32::to_bits)).collect::<Vec<_>>()).collect();
            assert_eq!(colours.len(), m.variants.len(), "{c}: variants must differ in colour");
            let vol = signed_volume(&m.variants[0]) * 1e6;
            assert!(vol > 0.0, "{c}: volume {vol}");
            if let Some(want) = analytic_cm3(c) {
                let tol = if is_convex(c) { 0.15 } else { 0.25 };
                assert!((vol - want).abs() <= tol * want, "{c}: volume {vol} cm3, analytic {want}");
            }
            let outward = m.variants[0].vertices.iter().filter(|v| Vector3::from(v.normal).dot(&Vector3::from(v.position)) > -1e-6).count() as f32
                / m.variants[0].vertices.len() as f32;
            let want = if is_convex(c) {
                1.0
            } else if matches!(c, Category::Mug | Category::Bowl | Category::Torus | Category::Spool) {
                0.5
            } else {
                0.9
            };
            assert!(outward >= want, "{c}: only {outward} of normals point outward");
        }
    }

    #[test]
    fn frame_centred_and_extents() {
        for c in Category::EVERY {
            let m = build_model(c);
            let (lo, hi) = m.variants[0].bounds();
            assert!(nalgebra::center(&lo, &hi).coords.norm() < 1e-5, "{c}: not centred");
            assert!(((hi - lo) / 2.0 - m.half_extents).norm() < 1e-6, "{c}");
            assert!(m.density > 100.0 && m.density < 3000.0, "{c}: density {}", m.density);
        }
        let ext = |c| build_model(c).extents() * 100.0;
        let near = |a: Vector3<f32>, b: [f32; 3]| (a - Vector3::from(b)).abs().max() < 0.05;
        assert!(near(ext(Category::Cube), [2.9, 2.9, 2.9]), "{}", ext(Category::Cube));
        assert!(near(ext(Category::Can), [4.8, 4.8, 6.6]), "{}", ext(Category::Can));
        assert!(near(ext(Category::Box), [3.0, 6.0, 8.0]), "{}", ext(Category::Box));
        assert!(near(ext(Category::Bottle), [4.6, 4.6, 10.5]), "{}", ext(Category::Bottle));
        assert!(near(ext(Category::Sphere), [5.0, 5.0, 5.0]), "{}", ext(Category::Sphere));
        assert!(near(ext(Category::Torus), [8.0, 8.0, 2.0]), "{}", ext(Category::Torus));
        assert!(near(ext(Category::Cone), [5.0, 5.0, 5.5]), "{}", ext(Category::Cone));
        assert!(near(ext(Category::Pyramid), [5.0, 5.0, 4.5]), "{}", ext(Category::Pyramid));
        assert!(near(ext(Category::Capsule), [3.2, 3.2, 7.0]), "{}", ext(Category::Capsule));
        assert!(near(ext(Category::Bowl), [11.0, 11.0, 4.0]), "{}", ext(Category::Bowl));
        assert!(near(ext(Category::HexPrism), [5.2, 4.5, 4.0]), "{}", ext(Category::HexPrism));
        assert!(near(ext(Category::Egg), [4.4, 4.4, 5.8]), "{}", ext(Category::Egg));
        assert!(near(ext(Category::Top), [5.6, 5.6, 5.0]), "{}", ext(Category::Top));
        assert!(near(ext(Category::Dome), [6.0, 6.0, 3.0]), "{}", ext(Category::Dome));
        assert!(near(ext(Category::TriPrism), [4.5, 3.9, 7.0]), "{}", ext(Category::TriPrism));
        assert!(near(ext(Category::Gem), [5.2, 5.2, 5.2]), "{}", ext(Category::Gem));
        assert!(near(ext(Category::Spool), [5.2, 5.2, 6.0]), "{}", ext(Category::Spool));
        assert!(near(ext(Category::Arch), [5.0, 5.0, 2.5]), "{}", ext(Category::Arch));
        let star = ext(Category::Star);
        assert!(near(star, [star.x, star.y, 1.8]) && star.x > 6.0 && star.y > 5.5, "{star}");
        let mug = ext(Category::Mug);
        assert!(near(mug, [mug.x, 7.0, 7.5]) && mug.x > 8.0 && mug.x < 9.5, "{mug}");
    }

    #[test]
    fn graspable_and_pile_fits() {
        for c in Category::EVERY {
            let m = build_model(c);
            let mut e: Vec<f32> = m.extents().iter().copied().collect();
            e.sort_by(f32::total_cmp);
            assert!(e[0] <= 0.085, "{c}: smallest extent {}", e[0]);
            if c.is_novel() {
                // Graspable across its grasp axis whichever way it lies.
                assert!(e[1] <= 0.085, "{c}: second extent {}", e[1]);
            }
            let (_, most) = c.dense_pile_range();
            let volume = m.extents().product() * most as f32;
            assert!(volume <= 0.20 * 0.20 * 0.20, "{c}: {most} AABBs take {volume} m3");
        }
    }

    #[test]
    fn collision_parts_cover_the_mesh() {
        for c in Category::EVERY {
            let m = build_model(c);
            let want = match c {
                Category::Bottle => 3,
                Category::Torus => 8,
                Category::Mug => 12,
                Category::Bowl => 17,
                Category::Top => 2,
                Category::Spool => 3,
                Category::Star => 5,
                _ => 1,
            };
            assert_eq!(m.collision_parts.len(), want, "{c}");
            let mut lo = Point3::new(f32::MAX, f32::MAX, f32::MAX);
            let mut hi = Point3::new(f32::MIN, f32::MIN, f32::MIN);
            for (i, part) in m.collision_parts.iter().enumerate() {
                assert!(part.len() >= 4, "{c} part {i}");
                let p0 = part[0];
                let far = part.iter().max_by(|a, b| (*a - p0).norm().total_cmp(&(*b - p0).norm())).unwrap();
                let u = far - p0;
                let n = part.iter().map(|q| u.cross(&(q - p0))).max_by(|a, b| a.norm().total_cmp(&b.norm())).unwrap();
                let depth = part.iter().map(|q| n.normalize().dot(&(q - p0)).abs()).fold(0.0f32, f32::max);
                assert!(depth > 1e-3, "{c} part {i} is flat");
                for q in part {
                    lo = lo.inf(q);
                    hi = hi.sup(q);
                }
            }
            let (mlo, mhi) = m.variants[0].bounds();
            let err = (lo - mlo).abs().max().max((hi - mhi).abs().max());
            assert!(err < 0.003, "{c}: parts AABB {lo}..{hi} vs mesh {mlo}..{mhi}");
        }
    }

    #[test]
    fn collision_hulls_match_mesh_volume() {
        for c in Category::EVERY {
            let m = build_model(c);
            let hull_volume: f32 = m
                .collision_parts
                .iter()
                .map(|p| {
                    let h = parry3d::shape::ConvexPolyhedron::from_convex_hull(p).expect("part has a convex hull");
                    parry3d::shape::Shape::mass_properties(&h, 1.0).mass()
                })
                .sum();
            let mesh_volume = signed_volume(&m.variants[0]);
            let ratio = hull_volume / mesh_volume;
            // Hulls of wall sectors fill their chords (bowl, mug); never much less.
            let max = if matches!(c, Category::Bowl | Category::Mug) { 1.8 } else { 1.1 };
            assert!(ratio > 0.95 && ratio < max, "{c}: hulls {hull_volume} m3 vs mesh {mesh_volume} m3");
        }
    }
}
