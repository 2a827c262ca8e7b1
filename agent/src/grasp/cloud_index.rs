//! [`CloudIndex`]: a uniform-grid neighbour index over a point cloud, with
//! normals from local PCA over the `k` nearest neighbours.
//!
//! Use it when a policy needs neighbourhoods of a 2,048-point cloud: building
//! the grid and all normals takes about a millisecond in release builds,
//! where a k-d tree would buy nothing at this size.

use std::collections::HashMap;

use nalgebra::{Matrix3, Point3, Vector3};

/// Grid cell side, metres: about the spacing of a 2,048-point sample of the tray.
const CELL: f32 = 0.01;

/// Grid index, normals and the points themselves.
pub struct CloudIndex {
    pub points: Vec<Point3<f32>>,
    /// Unit normals, oriented towards `viewpoint`.
    pub normals: Vec<Vector3<f32>>,
    /// Smallest PCA eigenvalue over the sum: 0 on a plane, 1/3 for isotropic scatter.
    pub curvature: Vec<f32>,
    /// The up to `k` nearest neighbours of each point within 3 cm (itself first), nearest first.
    pub neighbours: Vec<Vec<u32>>,
    grid: HashMap<(i32, i32, i32), Vec<u32>>,
}

fn cell_of(p: &Point3<f32>) -> (i32, i32, i32) {
    ((p.x / CELL).floor() as i32, (p.y / CELL).floor() as i32, (p.z / CELL).floor() as i32)
}

impl CloudIndex {
    /// Indexes `cloud` and estimates each point's normal from its `k` nearest
    /// neighbours (searched within 3 cm), oriented towards `viewpoint` (the camera).
    pub fn new(cloud: &[[f32; 3]], k: usize, viewpoint: Point3<f32>) -> CloudIndex {
        let points: Vec<Point3<f32>> = cloud.iter().map(|p| Point3::from(*p)).collect();
        let mut grid: HashMap<(i32, i32, i32), Vec<u32>> = HashMap::new();
        for (i, p) in points.iter().enumerate() {
            grid.entry(cell_of(p)).or_default().push(i as u32);
        }
        let mut index = CloudIndex { points, normals: Vec::new(), curvature: Vec::new(), neighbours: Vec::new(), grid };
        let mut nb = Vec::new();
        let (mut normals, mut curv, mut neighbours) = (Vec::with_capacity(index.points.len()), Vec::with_capacity(index.points.len()), Vec::with_capacity(index.points.len()));
        for i in 0..index.points.len() {
            index.knn(i, k, 0.03, &mut nb);
            let (n, c) = pca_normal(&index.points, &nb, index.points[i], viewpoint);
            normals.push(n);
            curv.push(c);
            neighbours.push(nb.clone());
        }
        index.normals = normals;
        index.curvature = curv;
        index.neighbours = neighbours;
        index
    }

    /// Indices of points within `r` of `c` (unordered), appended to `out` after clearing it.
    pub fn radius(&self, c: &Point3<f32>, r: f32, out: &mut Vec<u32>) {
        out.clear();
        let (lo, hi) = (cell_of(&(c - Vector3::repeat(r))), cell_of(&(c + Vector3::repeat(r))));
        let r2 = r * r;
        let cells = ((hi.0 - lo.0 + 1) * (hi.1 - lo.1 + 1) * (hi.2 - lo.2 + 1)) as usize;
        if cells > self.grid.len() {
            // a wide query: scanning the points beats visiting mostly empty cells
            out.extend((0..self.points.len() as u32).filter(|&j| (self.points[j as usize] - c).norm_squared() <= r2));
            return;
        }
        for x in lo.0..=hi.0 {
            for y in lo.1..=hi.1 {
                for z in lo.2..=hi.2 {
                    if let Some(v) = self.grid.get(&(x, y, z)) {
                        out.extend(v.iter().copied().filter(|&j| (self.points[j as usize] - c).norm_squared() <= r2));
                    }
                }
            }
        }
    }

    /// The `k` nearest neighbours of point `i` within `r_max` (itself included), nearest first.
    pub fn knn(&self, i: usize, k: usize, r_max: f32, out: &mut Vec<u32>) {
        let c = self.points[i];
        self.radius(&c, r_max, out);
        let d = |j: &u32| (self.points[*j as usize] - c).norm_squared();
        out.sort_by(|a, b| d(a).total_cmp(&d(b)).then(a.cmp(b)));
        out.truncate(k);
    }
}

/// Normal (smallest-eigenvalue eigenvector of the neighbourhood covariance,
/// towards `view`) and curvature of `p`. Fewer than 3 neighbours: straight up.
fn pca_normal(points: &[Point3<f32>], nb: &[u32], p: Point3<f32>, view: Point3<f32>) -> (Vector3<f32>, f32) {
    if nb.len() < 3 {
        return (Vector3::z(), 0.0);
    }
    let n = nb.len() as f32;
    let mean = nb.iter().fold(Vector3::zeros(), |a, &j| a + points[j as usize].coords) / n;
    let cov = nb.iter().fold(Matrix3::zeros(), |a, &j| {
        let d = points[j as usize].coords - mean;
        a + d * d.transpose()
    }) / n;
    let eig = cov.symmetric_eigen();
    let (mut m, mut sum) = (0, 0.0);
    for r in 0..3 {
        sum += eig.eigenvalues[r].max(0.0);
        if eig.eigenvalues[r] < eig.eigenvalues[m] {
            m = r;
        }
    }
    let mut normal: Vector3<f32> = eig.eigenvectors.column(m).into_owned();
    if normal.dot(&(view - p)) < 0.0 {
        normal = -normal;
    }
    let curvature = if sum > 0.0 { eig.eigenvalues[m].max(0.0) / sum } else { 0.0 };
    (normal.normalize(), curvature)
}
