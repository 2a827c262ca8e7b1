//! Renderer tests: projection against `Camera::project`, depth, ids, depth test,
//! determinism, errors, and a saved scene image.

use std::sync::{Mutex, OnceLock};

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::*;
use crate::error::EnvError;
use crate::objects::{Mesh, Vertex};

/// One renderer shared by all tests (creation costs ~25 ms), with its meshes:
/// `[unit cube plain, unit cube checker, unit cube wood, unit cube speckle]`.
fn with_renderer<T>(f: impl FnOnce(&mut Renderer, &[MeshId]) -> T) -> T {
    static R: OnceLock<Mutex<(Renderer, Vec<MeshId>)>> = OnceLock::new();
    let cell = R.get_or_init(|| {
        let mut r = Renderer::new().expect("renderer");
        let ids = (0..4).map(|p| r.add_mesh(&unit_cube([0.8, 0.8, 0.8], p)).unwrap()).collect();
        Mutex::new((r, ids))
    });
    let mut guard = cell.lock().unwrap_or_else(|e| e.into_inner());
    let (r, ids) = &mut *guard;
    f(r, ids)
}

/// A cube of side 1 centred at the origin, flat normals, CCW outward faces.
pub(crate) fn unit_cube(color: [f32; 3], pattern: u32) -> Mesh {
    let mut mesh = Mesh::default();
    for a in 0..3 {
        for s in [1.0f32, -1.0] {
            let mut n = Vector3::zeros();
            n[a] = s;
            let (mut u, mut v) = (Vector3::zeros(), Vector3::zeros());
            u[(a + 1) % 3] = 1.0;
            v[(a + 2) % 3] = 1.0;
            if s < 0.0 {
                std::mem::swap(&mut u, &mut v);
            }
            let base = mesh.vertices.len() as u32;
            for (du, dv) in [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)] {
                let p = n * 0.5 + u * du + v * dv;
                mesh.vertices.push(Vertex { position: p.into(), normal: n.into(), color, pattern });
            }
            mesh.indices.extend([0, 1, 2, 0, 2, 3].map(|i| base + i));
        }
    }
    mesh
}

fn inst(mesh: MeshId, pose: Isometry3<f32>, scale: Vector3<f32>, id: u32) -> DrawInstance {
    DrawInstance { mesh, pose, scale, instance_id: id, tint: [1.0, 1.0, 1.0] }
}

fn test_camera() -> Camera {
    let k = Intrinsics { width: 320, height: 240, fx: 300.0, fy: 310.0, cx: 161.3, cy: 118.7, near: 0.05, far: 10.0 };
    Camera::look_at(k, Point3::new(0.9, -0.7, 0.8), Point3::new(0.02, 0.01, 0.05), Vector3::z())
}

fn cube_pose() -> Isometry3<f32> {
    Isometry3::from_parts(Translation3::new(0.03, -0.02, 0.08), UnitQuaternion::from_euler_angles(0.3, -0.2, 0.7))
}

/// Camera z where the ray through pixel centre (u, v) first hits the box
/// `pose * diag(scale) * [-0.5, 0.5]^3`, by the slab method.
fn ray_box_z(cam: &Camera, u: u32, v: u32, pose: &Isometry3<f32>, scale: &Vector3<f32>) -> Option<f32> {
    let dir_cam = cam.unproject_camera(u as f32, v as f32, 1.0).coords; // z = 1
    let to_local = pose.inverse() * cam.world_from_camera;
    let o = to_local * Point3::origin();
    let d = to_local * dir_cam;
    let (mut t0, mut t1) = (0.0f32, f32::MAX);
    for a in 0..3 {
        let h = 0.5 * scale[a];
        let (ta, tb) = ((-h - o[a]) / d[a], (h - o[a]) / d[a]);
        t0 = t0.max(ta.min(tb));
        t1 = t1.min(ta.max(tb));
    }
    (t0 <= t1).then_some(t0) // t along a ray with unit camera z is the camera z
}

#[test]
fn id_mask_matches_analytic_projection_and_depth() {
    let cam = test_camera();
    let scale = Vector3::new(0.1, 0.2, 0.15);
    let frame = with_renderer(|r, m| r.render(&cam, &Lighting::default(), &[inst(m[0], cube_pose(), scale, 7)])).unwrap();
    assert_eq!((frame.width, frame.height), (320, 240));
    assert_eq!(frame.rgb.len(), 320 * 240 * 3);

    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for c in 0..8 {
        let local = Point3::new(c & 1, (c >> 1) & 1, (c >> 2) & 1).map(|b| b as f32 - 0.5);
        let (px, _) = cam.project(&(cube_pose() * Point3::from(local.coords.component_mul(&scale)))).unwrap();
        for k in 0..2 {
            lo[k] = lo[k].min(px[k]);
            hi[k] = hi[k].max(px[k]);
        }
    }
    let (mut mlo, mut mhi) = ([u32::MAX; 2], [0u32; 2]);
    for v in 0..frame.height {
        for u in 0..frame.width {
            let id = frame.ids[frame.index(u, v)];
            assert!(id == 0 || id == 7, "unexpected id {id}");
            if id == 7 {
                mlo = [mlo[0].min(u), mlo[1].min(v)];
                mhi = [mhi[0].max(u), mhi[1].max(v)];
            } else {
                assert_eq!(frame.depth[frame.index(u, v)], 0.0, "background depth at ({u}, {v})");
            }
        }
    }
    for k in 0..2 {
        assert!((mlo[k] as f32 - lo[k].floor()).abs() <= 1.0, "axis {k}: mask min {} vs analytic {}", mlo[k], lo[k]);
        assert!((mhi[k] as f32 - hi[k].floor()).abs() <= 1.0, "axis {k}: mask max {} vs analytic {}", mhi[k], hi[k]);
    }
    assert!(mhi[0] - mlo[0] > 20 && mhi[1] - mlo[1] > 20, "cube too small to test: {mlo:?}..{mhi:?}");
    for (u, v) in [(0, 0), (319, 0), (0, 239), (319, 239)] {
        assert_eq!(frame.ids[frame.index(u, v)], 0);
    }

    let (u, v) = ((mlo[0] + mhi[0]) / 2, (mlo[1] + mhi[1]) / 2);
    let z = ray_box_z(&cam, u, v, &cube_pose(), &scale).expect("centre ray hits the box");
    let got = frame.depth[frame.index(u, v)];
    assert!((got - z).abs() < 1e-3, "depth at ({u}, {v}): rendered {got}, analytic {z}");
    assert_eq!(frame.ids[frame.index(u, v)], 7);
}

#[test]
fn nearer_cube_wins_in_either_draw_order() {
    let k = Intrinsics::centered(128, 96, 120.0, 0.1, 5.0);
    let cam = Camera::look_at(k, Point3::new(0.0, 0.0, 1.0), Point3::origin(), Vector3::y());
    let s = Vector3::repeat(0.2);
    let far = Isometry3::translation(0.0, 0.0, 0.0);
    let near = Isometry3::translation(0.08, 0.02, 0.4);
    with_renderer(|r, m| {
        let a = [inst(m[0], far, s, 1), inst(m[1], near, s, 2)];
        let b = [a[1], a[0]];
        for scene in [a, b] {
            let f = r.render(&cam, &Lighting::default(), &scene).unwrap();
            let i = f.index(64, 48);
            assert_eq!(f.ids[i], 2);
            assert!((f.depth[i] - 0.5).abs() < 1e-3, "depth {}", f.depth[i]);
            // A pixel only the far cube covers.
            let j = f.index(64 - 10, 48);
            assert_eq!(f.ids[j], 1);
            assert!((f.depth[j] - 0.9).abs() < 1e-3, "depth {}", f.depth[j]);
        }
    });
}

#[test]
fn rendering_is_deterministic_and_resolutions_are_cached() {
    let cam = test_camera();
    let scene: Vec<DrawInstance> =
        (0..4).map(|p| inst(MeshId(p), Isometry3::translation(0.1 * p as f32 - 0.15, 0.0, 0.05), Vector3::repeat(0.08), p + 1)).collect();
    with_renderer(|r, _| {
        let a = r.render(&cam, &Lighting::default(), &scene).unwrap();
        let small = Camera { intrinsics: cam.intrinsics.resized(64, 48), ..cam };
        let c = r.render(&small, &Lighting::default(), &scene).unwrap();
        assert_eq!(c.ids.len(), 64 * 48);
        let b = r.render(&cam, &Lighting::default(), &scene).unwrap();
        assert_eq!(a.rgb, b.rgb);
        assert_eq!(a.ids, b.ids);
        let (da, db): (Vec<u32>, Vec<u32>) = (a.depth.iter().map(|d| d.to_bits()).collect(), b.depth.iter().map(|d| d.to_bits()).collect());
        assert_eq!(da, db);
        for id in 1..=4 {
            assert!(a.ids.contains(&id), "instance {id} not visible");
        }
    });
}

#[test]
fn lit_face_is_brighter_and_patterns_vary() {
    // Looking straight down (+z up world) at a flat slab lit from above.
    let k = Intrinsics::centered(96, 96, 100.0, 0.05, 5.0);
    let cam = Camera::look_at(k, Point3::new(0.0, 0.0, 1.0), Point3::origin(), Vector3::y());
    let slab = Vector3::new(0.5, 0.5, 0.01);
    let top = Lighting { direction: Vector3::z(), ..Lighting::default() };
    let below = Lighting { direction: -Vector3::z(), ..Lighting::default() };
    with_renderer(|r, m| {
        let lit = r.render(&cam, &top, &[inst(m[0], Isometry3::identity(), slab, 1)]).unwrap();
        let dark = r.render(&cam, &below, &[inst(m[0], Isometry3::identity(), slab, 1)]).unwrap();
        let c = lit.index(48, 48) * 3;
        assert!(lit.rgb[c] > dark.rgb[c] + 50, "lit {} vs unlit {}", lit.rgb[c], dark.rgb[c]);
        // A non-uniformly scaled cube keeps unit normals: the top face is lit evenly.
        let checker = r.render(&cam, &top, &[inst(m[1], Isometry3::identity(), slab, 1)]).unwrap();
        let row: Vec<u8> = (20..76).map(|u| checker.rgb[checker.index(u, 48) * 3]).collect();
        let (lo, hi) = (*row.iter().min().unwrap(), *row.iter().max().unwrap());
        assert!(hi > lo + 15, "checker shows no squares: {lo}..{hi}");
    });
}

#[test]
fn bad_inputs_are_errors() {
    let cam = test_camera();
    with_renderer(|r, m| {
        let one = [inst(m[0], Isometry3::identity(), Vector3::repeat(0.1), 1)];
        let e = r.render(&cam, &Lighting::default(), &[inst(MeshId(99), Isometry3::identity(), Vector3::repeat(1.0), 1)]);
        assert!(matches!(&e, Err(EnvError::Render(s)) if s.contains("MeshId(99)")), "{e:?}");
        for w in [0, MAX_SIDE + 1] {
            let bad = Camera { intrinsics: Intrinsics { width: w, ..cam.intrinsics }, ..cam };
            let e = r.render(&bad, &Lighting::default(), &one);
            assert!(matches!(&e, Err(EnvError::InvalidValue { field, .. }) if field == "intrinsics.width"), "{e:?}");
        }
        let e = r.render(&cam, &Lighting::default(), &[inst(m[0], Isometry3::identity(), Vector3::new(1.0, 0.0, 1.0), 1)]);
        assert!(matches!(&e, Err(EnvError::InvalidValue { field, .. }) if field == "instances[0].scale"), "{e:?}");
        let bad = Camera { intrinsics: Intrinsics { near: 0.0, ..cam.intrinsics }, ..cam };
        assert!(r.render(&bad, &Lighting::default(), &one).is_err());
        let e = r.add_mesh(&Mesh { vertices: unit_cube([1.0; 3], 0).vertices, indices: vec![0, 1, 100] });
        assert!(matches!(&e, Err(EnvError::InvalidValue { .. })), "{e:?}");
        assert!(r.add_mesh(&Mesh::default()).is_err());
        // The renderer still works after the errors; an empty scene is background.
        let f = r.render(&cam, &Lighting::default(), &[]).unwrap();
        assert!(f.ids.iter().all(|&i| i == 0) && f.depth.iter().all(|&d| d == 0.0));
        assert!(r.render(&cam, &Lighting::default(), &one).is_ok());
    });
}

#[test]
fn scene_saves_as_png() {
    let k = Intrinsics::from_vfov(320, 240, 50.0, 0.05, 10.0);
    let cam = Camera::look_at(k, Point3::new(0.0, -0.8, 0.6), Point3::new(0.0, 0.0, 0.05), Vector3::z());
    with_renderer(|r, m| {
        let mut scene = vec![inst(m[1], Isometry3::translation(0.0, 0.0, -0.01), Vector3::new(0.8, 0.8, 0.02), 1)];
        let tints = [[0.8, 0.15, 0.1], [0.15, 0.6, 0.15], [0.9, 0.6, 0.3], [0.2, 0.3, 0.85]];
        for (i, (p, tint)) in [(0usize, tints[0]), (2, tints[2]), (3, tints[1]), (0, tints[3])].into_iter().enumerate() {
            let pose = Isometry3::from_parts(
                Translation3::new(-0.24 + 0.16 * i as f32, 0.05 * (i % 2) as f32, 0.05 + 0.02 * i as f32),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4 * i as f32),
            );
            let s = Vector3::new(0.1, 0.08 + 0.02 * i as f32, 0.1 + 0.04 * i as f32);
            scene.push(DrawInstance { tint, ..inst(m[p], pose, s, 2 + i as u32) });
        }
        let f = r.render(&cam, &Lighting::default(), &scene).unwrap();
        let dir = std::env::temp_dir();
        f.save_rgb_png(dir.join("render_check.png")).unwrap();
        f.save_depth_png(dir.join("render_check_depth.png"), 2.0).unwrap();
        assert!(f.save_depth_png(dir.join("x.png"), 0.0).is_err());
        for id in 1..=5 {
            assert!(f.ids.contains(&id), "instance {id} not visible");
        }
        // +z is up in the image: the floor is below the centre, the top row is background.
        assert_eq!(f.ids[f.index(160, 200)], 1);
        assert_eq!(f.ids[f.index(160, 0)], 0);
    });
}

#[test]
fn render_into_reuses_frames_and_mirrored_scale_is_drawn() {
    let cam = test_camera();
    with_renderer(|r, m| {
        let s = Vector3::new(0.1, -0.2, 0.15); // mirrors: front faces swap winding
        let scene = [inst(m[0], cube_pose(), s, 3)];
        let fresh = r.render(&cam, &Lighting::default(), &scene).unwrap();
        let plain = r.render(&cam, &Lighting::default(), &[inst(m[0], cube_pose(), s.abs(), 3)]).unwrap();
        // A box mirrored about a symmetry plane covers the same pixels at the same depth.
        assert_eq!(fresh.ids, plain.ids);
        let mut reused = r.render(&Camera { intrinsics: cam.intrinsics.resized(32, 24), ..cam }, &Lighting::default(), &[]).unwrap();
        r.render_into(&cam, &Lighting::default(), &scene, &mut reused).unwrap();
        assert_eq!(reused, fresh);
    });
}
