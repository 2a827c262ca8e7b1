//! Loading a user's Wavefront OBJ file as an object model's mesh.
//!
//! Supported: `v` (extra colour values ignored), `vn`, and `f` lines with
//! `v`, `v/t`, `v//n` or `v/t/n` references (1-based or negative relative
//! indices); polygons are fan-triangulated. `vt`, `vp`, `o`, `g`, `s`, `l`,
//! `p`, `usemtl`, `mtllib` and comments are skipped; anything else is an error.

use super::mesh::{Mesh, Vertex};
use crate::error::{EnvError, Result};
use nalgebra::{Point3, Vector3};
use std::path::Path;

/// Colour of a loaded mesh (neutral light grey, linear RGB).
pub const OBJ_COLOR: [f32; 3] = [0.6, 0.6, 0.6];

/// Reads the OBJ at `path`, scales it by `scale` (e.g. 0.001 for millimetres)
/// and moves its origin to the AABB centre, like the built-in models. Faces
/// whose corners all carry normals keep them; other faces get flat normals.
/// Returns the mesh and one convex collision part made of all its vertices.
/// Errors name the path and, for a malformed line, its number.
pub fn load_obj(path: &Path, scale: f32) -> Result<(Mesh, Vec<Vec<Point3<f32>>>)> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(EnvError::invalid("scale", scale, "must be a positive finite number"));
    }
    let text = std::fs::read_to_string(path).map_err(|e| EnvError::io(path, e))?;
    parse_obj(&text, scale).map_err(|reason| EnvError::Mesh { path: path.display().to_string(), reason })
}

fn parse_floats(words: &[&str], lineno: usize) -> std::result::Result<Vector3<f32>, String> {
    if words.len() < 3 {
        return Err(format!("line {lineno}: expected 3 coordinates, found {}", words.len()));
    }
    let mut v = Vector3::zeros();
    for k in 0..3 {
        v[k] = words[k].parse::<f32>().ok().filter(|x| x.is_finite()).ok_or_else(|| format!("line {lineno}: {:?} is not a finite number", words[k]))?;
    }
    Ok(v)
}

/// Resolves a 1-based (or negative, relative) OBJ index against `count` items.
fn resolve(word: &str, count: usize, what: &str, lineno: usize) -> std::result::Result<usize, String> {
    let i: i64 = word.parse().map_err(|_| format!("line {lineno}: bad {what} index {word:?}"))?;
    let idx = if i > 0 { i - 1 } else { count as i64 + i };
    if i == 0 || idx < 0 || idx >= count as i64 {
        return Err(format!("line {lineno}: {what} index {i} out of range (have {count})"));
    }
    Ok(idx as usize)
}

/// A parsed mesh and its collision parts.
type Parsed = (Mesh, Vec<Vec<Point3<f32>>>);

fn parse_obj(text: &str, scale: f32) -> std::result::Result<Parsed, String> {
    let mut positions: Vec<Vector3<f32>> = Vec::new();
    let mut normals: Vec<Vector3<f32>> = Vec::new();
    let mut mesh = Mesh::default();
    for (i, raw) in text.lines().enumerate() {
        let lineno = i + 1;
        let line = raw.split('#').next().unwrap_or("");
        let words: Vec<&str> = line.split_whitespace().collect();
        let Some((&kw, rest)) = words.split_first() else { continue };
        match kw {
            "v" => positions.push(parse_floats(rest, lineno)? * scale),
            "vn" => normals.push(parse_floats(rest, lineno)?),
            "f" => {
                if rest.len() < 3 {
                    return Err(format!("line {lineno}: a face needs at least 3 vertices, found {}", rest.len()));
                }
                let mut corners = Vec::with_capacity(rest.len());
                for r in rest {
                    let mut it = r.split('/');
                    let v = resolve(it.next().unwrap_or(""), positions.len(), "vertex", lineno)?;
                    let _texture = it.next();
                    let n = match it.next() {
                        Some(w) if !w.is_empty() => Some(resolve(w, normals.len(), "normal", lineno)?),
                        _ => None,
                    };
                    corners.push((v, n));
                }
                for k in 1..corners.len() - 1 {
                    let tri = [corners[0], corners[k], corners[k + 1]];
                    let [a, b, c] = tri.map(|(v, _)| positions[v]);
                    let flat = (b - a).cross(&(c - a)).try_normalize(1e-20).unwrap_or(Vector3::z());
                    let base = mesh.vertices.len() as u32;
                    for (v, n) in tri {
                        let normal = match (tri.iter().all(|t| t.1.is_some()), n) {
                            (true, Some(n)) => normals[n].try_normalize(1e-20).unwrap_or(flat),
                            _ => flat,
                        };
                        mesh.vertices.push(Vertex { position: positions[v].into(), normal: normal.into(), color: OBJ_COLOR, pattern: 0 });
                    }
                    mesh.indices.extend([base, base + 1, base + 2]);
                }
            }
            "vt" | "vp" | "o" | "g" | "s" | "l" | "p" | "usemtl" | "mtllib" => {}
            other => return Err(format!("line {lineno}: unsupported statement {other:?}")),
        }
    }
    if mesh.indices.is_empty() {
        return Err("no faces".to_string());
    }
    let (lo, hi) = mesh.bounds();
    let centre = nalgebra::center(&lo, &hi).coords;
    for v in &mut mesh.vertices {
        v.position = (Vector3::from(v.position) - centre).into();
    }
    let points = mesh.points();
    if !has_volume(&points) {
        return Err("all vertices are coplanar; a collision part needs volume".to_string());
    }
    Ok((mesh, vec![points]))
}

/// Whether `pts` contain four non-coplanar points (relative to their size).
fn has_volume(pts: &[Point3<f32>]) -> bool {
    let p0 = pts[0];
    let Some(far) = pts.iter().max_by(|a, b| (*a - p0).norm().total_cmp(&(*b - p0).norm())) else { return false };
    let u = far - p0;
    let size = u.norm();
    let Some(n) = pts.iter().map(|q| u.cross(&(q - p0))).max_by(|a, b| a.norm().total_cmp(&b.norm())) else { return false };
    if size == 0.0 || n.norm() <= 1e-6 * size * size {
        return false;
    }
    let n = n.normalize();
    pts.iter().any(|q| n.dot(&(q - p0)).abs() > 1e-4 * size)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> std::path::PathBuf {
        let p = std::env::temp_dir().join(format!("odip_obj_{}_{name}.obj", std::process::id()));
        std::fs::write(&p, text).unwrap();
        p
    }

    const PYRAMID: &str = "# square pyramid: 4 triangles and a quad\no pyr\nv 0 0 0\nv 10 0 0\nv 10 10 0\nv 0 10 0\nv 5 5 10\n\
        f 1 4 3 2\nf 1 2 5\nf 2 3 5\nf 3 4 5\nf 4 1 5\n";

    #[test]
    fn loads_polygon_obj_with_computed_normals() {
        let p = write("pyramid", PYRAMID);
        let (m, parts) = load_obj(&p, 0.01).unwrap();
        std::fs::remove_file(&p).ok();
        assert_eq!(m.triangle_count(), 6);
        let (lo, hi) = m.bounds();
        assert!((hi - lo - Vector3::new(0.1, 0.1, 0.1)).norm() < 1e-6);
        assert!(nalgebra::center(&lo, &hi).coords.norm() < 1e-6);
        crate::objects::model::tests::assert_closed(&m, "obj");
        let vol = crate::objects::model::tests::signed_volume(&m);
        assert!((vol - 0.1 * 0.1 * 0.1 / 3.0).abs() < 1e-7, "{vol}");
        for t in m.indices.chunks(3) {
            let v = &m.vertices[t[0] as usize];
            let c = t.iter().map(|&i| Vector3::from(m.vertices[i as usize].position)).sum::<Vector3<f32>>() / 3.0;
            assert!(Vector3::from(v.normal).dot(&(c - Vector3::new(0.0, 0.0, -0.025))) > 0.0);
        }
        assert_eq!(parts.len(), 1);
        assert_eq!(parts[0].len(), m.vertices.len());
    }

    #[test]
    fn keeps_given_normals_and_negative_indices() {
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvn 0 0 -1\n\
            f -4/1/1 -2/1/1 -3/1/1\nf 1//1 2//1 4//1\nf 1 4 3\nf 2 3 4\n";
        let p = write("normals", text);
        let (m, _) = load_obj(&p, 1.0).unwrap();
        std::fs::remove_file(&p).ok();
        assert_eq!(m.triangle_count(), 4);
        assert_eq!(m.vertices[0].normal, [0.0, 0.0, -1.0]);
        assert!(crate::objects::model::tests::signed_volume(&m) > 0.0);
    }

    #[test]
    fn errors_name_path_and_line() {
        let p = write("bad", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n");
        let msg = load_obj(&p, 1.0).unwrap_err().to_string();
        assert!(msg.contains("line 4") && msg.contains(&p.display().to_string()), "{msg}");
        std::fs::write(&p, "v 0 0 0\nv 1 0 zz\n").unwrap();
        assert!(load_obj(&p, 1.0).unwrap_err().to_string().contains("line 2"));
        std::fs::write(&p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n").unwrap();
        assert!(load_obj(&p, 1.0).unwrap_err().to_string().contains("out of range"));
        std::fs::write(&p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
        assert!(load_obj(&p, 1.0).unwrap_err().to_string().contains("coplanar"));
        std::fs::write(&p, "v 0 0 0\nbogus 1\n").unwrap();
        assert!(load_obj(&p, 1.0).unwrap_err().to_string().contains("line 2"));
        std::fs::remove_file(&p).ok();
        assert!(load_obj(&p, 1.0).unwrap_err().to_string().contains(&p.display().to_string()));
        assert!(load_obj(&p, -1.0).unwrap_err().to_string().contains("scale"));
    }
}
