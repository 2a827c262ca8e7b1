//! [`CloudIndex`]: a uniform-grid neighbour index over a point cloud, with
//! normals from local PCA over the `k` nearest neighbours.
//!
//! Use it when a policy needs neighbourhoods of a 2,048-point cloud. The grid is
//! the occupied cells sorted by `(x, y, z)`: a radius query binary-searches one
//! column of cells per `(x, y)` and reads its `z` run. (The first version hashed every
//! cell of the query box, 343 lookups a 3 cm query: 45 ms to index a dense pile's
//! cloud; see `examples/c2f_timing.rs`.) Beside it, the points by `(x, y)` column,
//! sorted by height, in one array: the k-nearest search and the collision checks' box
//! queries ([`CloudIndex::aabb_points`]) read a slice per column. (The cell runs cost
//! a search per column, and the grid's rule for a query over more cells than are
//! occupied, a scan of every point, sent each hand-sized query to the scan: 22 µs a
//! collision check, most of the learned policy's decoding.) The points' neighbours and
//! normals are computed in parallel where rayon has more than one thread, the same
//! values on any count.

use crate::parallel::map_indexed;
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
    grid: Grid,
    stacks: Stacks,
}

/// The points by `(x, y)` column (the grid's cells), each column's points by height,
/// in one array: a box query reads a slice per column (the grid's cell runs cost a
/// search per column, a tall box's columns most of the time).
struct Stacks {
    /// Point indices by (column, z, index).
    items: Vec<u32>,
    /// Their heights, in the same order.
    z: Vec<f32>,
    /// `items[start[c]..start[c + 1]]` are column `c`'s (`c = (x − x0)·ny + (y − y0)`);
    /// empty when the cloud is, has a height that is not finite, or its box has many
    /// more columns than points (then queries scan the points).
    start: Vec<u32>,
    x0: i64,
    y0: i64,
    nx: i64,
    ny: i64,
}

impl Stacks {
    /// The stacks of `points`, whose grid cells are `cells` (`cell_of` of each point).
    fn new(points: &[Point3<f32>], cells: &[(i32, i32, i32)]) -> Stacks {
        let col = |c: &(i32, i32, i32)| (c.0 as i64, c.1 as i64);
        let (mut x0, mut y0, mut x1, mut y1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
        for c in cells {
            let (x, y) = col(c);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
        let (nx, ny) = if points.is_empty() { (0, 0) } else { (x1 - x0 + 1, y1 - y0 + 1) };
        let empty = Stacks { items: Vec::new(), z: Vec::new(), start: Vec::new(), x0: 0, y0: 0, nx: 0, ny: 0 };
        if points.is_empty() || points.iter().any(|p| !p.z.is_finite()) || nx.checked_mul(ny).is_none_or(|n| n > 4 * points.len().max(64) as i64) {
            return empty;
        }
        // each point's column computed once, not at every comparison
        let keys: Vec<usize> = cells
            .iter()
            .map(|c| {
                let (x, y) = col(c);
                ((x - x0) * ny + (y - y0)) as usize
            })
            .collect();
        let mut items: Vec<u32> = (0..points.len() as u32).collect();
        items.sort_unstable_by(|&a, &b| keys[a as usize].cmp(&keys[b as usize]).then(points[a as usize].z.total_cmp(&points[b as usize].z)).then(a.cmp(&b)));
        let n = (nx * ny) as usize;
        let mut start = vec![0u32; n + 1];
        for &i in &items {
            start[keys[i as usize] + 1] += 1;
        }
        for c in 0..n {
            start[c + 1] += start[c];
        }
        let z = items.iter().map(|&i| points[i as usize].z).collect();
        Stacks { items, z, start, x0, y0, nx, ny }
    }
}

/// The occupied cells, sorted, each with its points (ascending indices).
struct Grid {
    keys: Vec<(i32, i32, i32)>,
    /// `items[runs[c].0..runs[c].1]` are the points of cell `keys[c]`.
    runs: Vec<(u32, u32)>,
    items: Vec<u32>,
    /// Where each `(x, y)` column's cells start in `keys`, for the columns of
    /// the cloud's bounding box (`columns[(x − x0)·ny + (y − y0)]`, one past the
    /// end at `[len]`): a column is found without a search. Empty when that box
    /// has many more columns than the cloud has points (then: binary search).
    columns: Vec<u32>,
    x0: i64,
    y0: i64,
    nx: i64,
    ny: i64,
}

impl Grid {
    /// The grid of points whose cells are `cells` (`cell_of` of each point).
    fn new(cells: &[(i32, i32, i32)]) -> Grid {
        // each point's cell computed once, not at every comparison
        let mut keyed: Vec<((i32, i32, i32), u32)> = cells.iter().enumerate().map(|(i, &c)| (c, i as u32)).collect();
        keyed.sort_unstable();
        let items: Vec<u32> = keyed.iter().map(|&(_, i)| i).collect();
        let (mut keys, mut runs) = (Vec::new(), Vec::new());
        for (j, &(key, _)) in keyed.iter().enumerate() {
            if keys.last() != Some(&key) {
                keys.push(key);
                runs.push((j as u32, j as u32));
            }
            runs.last_mut().expect("pushed above").1 = j as u32 + 1;
        }
        // the bounding box of the occupied columns, in i64: a cloud's far-off point
        // (cells saturate at i32's ends) must not overflow it
        let (mut x0, mut y0, mut x1, mut y1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
        for k in &keys {
            (x0, y0, x1, y1) = (x0.min(k.0 as i64), y0.min(k.1 as i64), x1.max(k.0 as i64), y1.max(k.1 as i64));
        }
        let (nx, ny) = if keys.is_empty() { (0, 0) } else { (x1 - x0 + 1, y1 - y0 + 1) };
        let mut columns = Vec::new();
        if nx.checked_mul(ny).is_some_and(|n| n <= 4 * cells.len().max(64) as i64) {
            // start of column c: the first key at or after it (keys are sorted by column)
            let n = (nx * ny) as usize;
            columns = vec![keys.len() as u32; n + 1];
            for (c, k) in keys.iter().enumerate().rev() {
                columns[((k.0 as i64 - x0) * ny + (k.1 as i64 - y0)) as usize] = c as u32;
            }
            for c in (0..n).rev() {
                columns[c] = columns[c].min(columns[c + 1]);
            }
        }
        Grid { keys, runs, items, columns, x0, y0, nx, ny }
    }

    /// The points of cells `(x, y, z_lo..=z_hi)`, by `z` then index.
    fn column(&self, x: i32, y: i32, z_lo: i32, z_hi: i32) -> impl Iterator<Item = u32> + '_ {
        let start = if self.columns.is_empty() {
            self.keys.partition_point(|k| *k < (x, y, z_lo))
        } else if (0..self.nx).contains(&(x as i64 - self.x0)) && (0..self.ny).contains(&(y as i64 - self.y0)) {
            let c = ((x as i64 - self.x0) * self.ny + (y as i64 - self.y0)) as usize;
            let (a, b) = (self.columns[c] as usize, self.columns[c + 1] as usize);
            a + self.keys[a..b].partition_point(|k| k.2 < z_lo)
        } else {
            self.keys.len()
        };
        self.keys[start..]
            .iter()
            .zip(&self.runs[start..])
            .take_while(move |(k, _)| **k <= (x, y, z_hi))
            .flat_map(move |(_, &(a, b))| self.items[a as usize..b as usize].iter().copied())
    }
}

fn cell_of(p: &Point3<f32>) -> (i32, i32, i32) {
    (floor_i32(p.x / CELL), floor_i32(p.y / CELL), floor_i32(p.z / CELL))
}

/// `x.floor() as i32` (saturating; NaN gives 0) without the call to libm's `floorf`
/// that `f32::floor` compiles to on x86-64 without SSE4.1: the cast truncates towards
/// zero, one less where that rounded up. (The call was a tenth of indexing a cloud.)
fn floor_i32(x: f32) -> i32 {
    let t = x as i32;
    if (t as f32) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

impl CloudIndex {
    /// Indexes `cloud` and estimates each point's normal from its `k` nearest
    /// neighbours (searched within 3 cm), oriented towards `viewpoint` (the camera).
    pub fn new(cloud: &[[f32; 3]], k: usize, viewpoint: Point3<f32>) -> CloudIndex {
        let points: Vec<Point3<f32>> = cloud.iter().map(|p| Point3::from(*p)).collect();
        // each point's cell, once, for both the grid and the column stacks
        let cells: Vec<(i32, i32, i32)> = points.iter().map(cell_of).collect();
        let grid = Grid::new(&cells);
        let stacks = Stacks::new(&points, &cells);
        let mut index = CloudIndex { points, normals: Vec::new(), curvature: Vec::new(), neighbours: Vec::new(), grid, stacks };
        // each point's neighbours and normal on its own: on both cores where rayon has
        // them (in blocks, so a hand-off is not per point), the same values either way
        let per_point = map_indexed(index.points.len(), 128, Vec::new, |nb, i| {
            index.knn(i, k, 0.03, nb);
            let (n, c) = pca_normal(&index.points, nb, index.points[i], viewpoint);
            (n, c, nb.clone())
        });
        let (mut normals, mut curv, mut neighbours) =
            (Vec::with_capacity(per_point.len()), Vec::with_capacity(per_point.len()), Vec::with_capacity(per_point.len()));
        for (n, c, nb) in per_point {
            normals.push(n);
            curv.push(c);
            neighbours.push(nb);
        }
        index.normals = normals;
        index.curvature = curv;
        index.neighbours = neighbours;
        index
    }

    /// Indices of points within `r` of `c`, ascending, in `out` (cleared first).
    pub fn radius(&self, c: &Point3<f32>, r: f32, out: &mut Vec<u32>) {
        self.radius_unordered(c, r, out);
        out.sort_unstable();
    }

    /// [`Self::radius`] in the grid's order (cells by `x`, `y`, `z`, then index; a
    /// query spanning more cells than are occupied scans the points in index order):
    /// deterministic, for callers to whom the order is moot or who must keep the first
    /// version's order (the C2F training labels).
    pub fn radius_unordered(&self, c: &Point3<f32>, r: f32, out: &mut Vec<u32>) {
        out.clear();
        let (lo, hi) = (cell_of(&(c - Vector3::repeat(r))), cell_of(&(c + Vector3::repeat(r))));
        let r2 = r * r;
        let span = |a: i32, b: i32| (b as i64 - a as i64 + 1) as u64;
        let cells = span(lo.0, hi.0).saturating_mul(span(lo.1, hi.1)).saturating_mul(span(lo.2, hi.2));
        if cells > self.grid.keys.len() as u64 {
            // a wide query: scanning the points beats visiting mostly empty cells
            out.extend((0..self.points.len() as u32).filter(|&j| (self.points[j as usize] - c).norm_squared() <= r2));
            return;
        }
        for x in lo.0..=hi.0 {
            for y in lo.1..=hi.1 {
                out.extend(self.grid.column(x, y, lo.2, hi.2).filter(|&j| (self.points[j as usize] - c).norm_squared() <= r2));
            }
        }
    }

    /// The points inside the axis-aligned box `lo..=hi`, lazily (a caller that stops
    /// at the first point it wants, a collision check, reads few columns), each once,
    /// in a deterministic order: by column then height, or by index when the query
    /// scans (no column stacks, or a box over more columns than the cloud has points).
    pub fn aabb_points<'a>(&'a self, lo: Point3<f32>, hi: Point3<f32>) -> impl Iterator<Item = &'a Point3<f32>> + 'a {
        let st = &self.stacks;
        let inside = move |p: &&Point3<f32>| (lo.x..=hi.x).contains(&p.x) && (lo.y..=hi.y).contains(&p.y) && (lo.z..=hi.z).contains(&p.z);
        // the box's columns clipped to the cloud's; without column stacks, or for a box
        // over more columns than the cloud has points, a scan of the points
        let (a, b) = (cell_of(&lo), cell_of(&hi));
        let (xa, xb) = ((a.0 as i64 - st.x0).max(0), (b.0 as i64 - st.x0).min(st.nx - 1));
        let (ya, yb) = ((a.1 as i64 - st.y0).max(0), (b.1 as i64 - st.y0).min(st.ny - 1));
        let columns = if xb < xa || yb < ya { 0 } else { ((xb - xa + 1) as u64).saturating_mul((yb - ya + 1) as u64) };
        let scan = st.start.is_empty() || columns > self.points.len() as u64;
        let all = scan.then(|| self.points.iter()).into_iter().flatten();
        let cols = (!scan && columns > 0).then(|| (xa..=xb).flat_map(move |x| (ya..=yb).map(move |y| (x * st.ny + y) as usize))).into_iter().flatten();
        let by_column = cols.flat_map(move |c| {
            let (s, e) = (st.start[c] as usize, st.start[c + 1] as usize);
            let from = s + st.z[s..e].partition_point(|&z| z < lo.z);
            st.items[from..e].iter().zip(&st.z[from..e]).take_while(move |(_, &z)| z <= hi.z).map(move |(&j, _)| &self.points[j as usize])
        });
        all.chain(by_column).filter(inside)
    }

    /// The points within `r` of `c` (by the distance test of a scan of every point) in
    /// `out` (cleared first), read from the column stacks: by column, then height.
    /// Faster than [`Self::radius_unordered`] for balls over many cells; its order is
    /// another.
    pub fn ball_by_stacks(&self, c: &Point3<f32>, r: f32, out: &mut Vec<u32>) {
        out.clear();
        let r2 = r * r;
        let st = &self.stacks;
        // the columns and heights read are the ball's box grown by 0.1 mm, so that a point
        // whose rounded distance is exactly r is not cut by the window: the distance
        // test alone decides (for clouds within ~100 m of the origin)
        let w = r + 1e-4;
        let (a, b) = (cell_of(&(c - Vector3::repeat(w))), cell_of(&(c + Vector3::repeat(w))));
        let (xa, xb) = ((a.0 as i64 - st.x0).max(0), (b.0 as i64 - st.x0).min(st.nx - 1));
        let (ya, yb) = ((a.1 as i64 - st.y0).max(0), (b.1 as i64 - st.y0).min(st.ny - 1));
        let columns = if xb < xa || yb < ya { 0 } else { ((xb - xa + 1) as u64).saturating_mul((yb - ya + 1) as u64) };
        if st.start.is_empty() || columns > self.points.len() as u64 {
            out.extend((0..self.points.len() as u32).filter(|&j| (self.points[j as usize] - c).norm_squared() <= r2));
            return;
        }
        let (zlo, zhi) = (c.z - w, c.z + w);
        for x in xa..=xb {
            for y in ya..=yb {
                let col = (x * st.ny + y) as usize;
                let (s, e) = (st.start[col] as usize, st.start[col + 1] as usize);
                let from = s + st.z[s..e].partition_point(|&z| z < zlo);
                for (&j, &z) in st.items[from..e].iter().zip(&st.z[from..e]) {
                    if z > zhi {
                        break;
                    }
                    if (self.points[j as usize] - c).norm_squared() <= r2 {
                        out.push(j);
                    }
                }
            }
        }
    }

    /// The `k` nearest neighbours of point `i` within `r_max` (itself included), nearest first.
    pub fn knn(&self, i: usize, k: usize, r_max: f32, out: &mut Vec<u32>) {
        let c = self.points[i];
        // a smaller ball first: when it holds k points, no point outside it can be
        // among the k nearest, so the answer is the same and the search cheaper
        self.ball_by_stacks(&c, r_max * (2.0 / 3.0), out);
        if out.len() < k {
            self.ball_by_stacks(&c, r_max, out);
        }
        // the k smallest by (distance, index), then only those sorted: a dense pile has
        // a few hundred points within 3 cm
        let mut d: Vec<(f32, u32)> = out.iter().map(|&j| ((self.points[j as usize] - c).norm_squared(), j)).collect();
        let cmp = |a: &(f32, u32), b: &(f32, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
        if k == 0 {
            d.clear();
        } else if d.len() > k {
            d.select_nth_unstable_by(k - 1, cmp);
            d.truncate(k);
        }
        d.sort_by(cmp);
        out.clear();
        out.extend(d.iter().map(|x| x.1));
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
