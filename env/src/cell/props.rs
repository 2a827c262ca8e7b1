//! Meshes of the cell's fixtures: table slabs, the gripper's palm and fingers,
//! and the backdrop behind the observe station.

use crate::objects::{Mesh, Vertex};

/// A box mesh with half extents `half`, flat normals, one colour and surface pattern.
pub fn cuboid_mesh(half: [f32; 3], color: [f32; 3], pattern: u32) -> Mesh {
    let [hx, hy, hz] = half;
    let mut m = Mesh::default();
    // (normal, two in-plane axes u, v with u × v = normal)
    let faces: [([f32; 3], [f32; 3], [f32; 3]); 6] = [
        ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]),
        ([-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]),
        ([0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]),
        ([0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
        ([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
        ([0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]),
    ];
    for (n, u, v) in faces {
        let base = m.vertices.len() as u32;
        for (su, sv) in [(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            let p = [(n[0] + su * u[0] + sv * v[0]) * hx, (n[1] + su * u[1] + sv * v[1]) * hy, (n[2] + su * u[2] + sv * v[2]) * hz];
            m.vertices.push(Vertex { position: p, normal: n, color, pattern });
        }
        m.indices.extend_from_slice(&[base, base + 1, base + 2, base, base + 2, base + 3]);
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every face of the box winds counter-clockwise seen from outside.
    #[test]
    fn cuboid_faces_wind_outwards() {
        let m = cuboid_mesh([0.1, 0.2, 0.3], [1.0; 3], 0);
        for t in m.indices.chunks(3) {
            let p = |i: u32| nalgebra::Vector3::from(m.vertices[i as usize].position);
            let n = (p(t[1]) - p(t[0])).cross(&(p(t[2]) - p(t[0])));
            let c = (p(t[0]) + p(t[1]) + p(t[2])) / 3.0;
            assert!(n.dot(&c) > 0.0);
        }
        assert_eq!(m.triangle_count(), 12);
    }
}
