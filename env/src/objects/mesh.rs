//! Triangle meshes with per-vertex colour, the one geometry format shared by
//! the object generators, the physics colliders and the renderer.

use nalgebra::{Isometry3, Point3, Vector3};

/// One mesh vertex as the renderer consumes it (`#[repr(C)]`, 40 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Vertex {
    /// Position in the mesh's local frame, metres.
    pub position: [f32; 3],
    /// Unit outward normal in the local frame.
    pub normal: [f32; 3],
    /// Linear RGB albedo in `[0, 1]`.
    pub color: [f32; 3],
    /// Surface pattern code: 0 plain, 1 checker, 2 wood grain, 3 speckle noise,
    /// 4 stripes, 5 dots, 6 blotches
    /// (evaluated in the shader from the local position; see `render/shader.wgsl`).
    pub pattern: u32,
}

/// An indexed triangle mesh, counter-clockwise front faces, in its local frame.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub vertices: Vec<Vertex>,
    /// Triangles as index triples into `vertices`.
    pub indices: Vec<u32>,
}

impl Mesh {
    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.indices.len() / 3
    }

    /// Appends `other`, offsetting its indices.
    pub fn append(&mut self, other: &Mesh) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.indices.extend(other.indices.iter().map(|i| i + base));
    }

    /// Returns a copy moved by `pose` (normals rotated).
    pub fn transformed(&self, pose: &Isometry3<f32>) -> Mesh {
        let vertices = self
            .vertices
            .iter()
            .map(|v| {
                let p = pose * Point3::from(v.position);
                let n = pose.rotation * Vector3::from(v.normal);
                Vertex { position: p.coords.into(), normal: n.into(), ..*v }
            })
            .collect();
        Mesh { vertices, indices: self.indices.clone() }
    }

    /// Axis-aligned bounds `(min, max)` of the vertices in the local frame.
    pub fn bounds(&self) -> (Point3<f32>, Point3<f32>) {
        let mut lo = Point3::new(f32::MAX, f32::MAX, f32::MAX);
        let mut hi = Point3::new(f32::MIN, f32::MIN, f32::MIN);
        for v in &self.vertices {
            for k in 0..3 {
                lo[k] = lo[k].min(v.position[k]);
                hi[k] = hi[k].max(v.position[k]);
            }
        }
        (lo, hi)
    }

    /// Vertex positions as points.
    pub fn points(&self) -> Vec<Point3<f32>> {
        self.vertices.iter().map(|v| Point3::from(v.position)).collect()
    }
}
