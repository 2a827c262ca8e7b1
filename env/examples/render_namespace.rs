//! What loading the Vulkan driver in its own link-map namespace costs: two
//! renderers in one process, one with the loader and lavapipe in their own
//! namespace (`dlmopen`, the default), one in the process's (wgpu's `dlopen`),
//! render the same 20-object scene alternately; the frames must be
//! bit-identical, and the per-frame medians are printed side by side.
//!
//! `cargo run --release -p odip-env --example render_namespace -- [frames]` (200 by default)

use std::time::Instant;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use odip_env::objects::build_model;
use odip_env::render::{Camera, DrawInstance, Intrinsics, Lighting, Renderer, VulkanNamespace};
use odip_env::Category;

fn rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmRSS:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok()))
        .map_or(0.0, |kb| kb / 1024.0)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// A renderer with every category's first variant uploaded, and 20 instances of them.
fn scene(namespace: VulkanNamespace) -> Result<(Renderer, Vec<DrawInstance>), Box<dyn std::error::Error>> {
    let mut r = Renderer::with_namespace(namespace)?;
    let mut meshes = Vec::new();
    for &c in Category::EVERY.iter() {
        meshes.push(r.add_mesh(&build_model(c).variants[0])?);
    }
    let instances = (0..20u32)
        .map(|i| {
            let (x, y) = ((i % 5) as f32 * 0.07 - 0.14, (i / 5) as f32 * 0.07 - 0.1);
            DrawInstance {
                mesh: meshes[i as usize % meshes.len()],
                pose: Isometry3::from_parts(Translation3::new(x, y, 0.04), UnitQuaternion::from_euler_angles(0.3 * i as f32, 0.2, 0.7 * i as f32)),
                scale: Vector3::repeat(1.0),
                instance_id: i + 1,
                tint: [1.0; 3],
            }
        })
        .collect();
    Ok((r, instances))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let frames: usize = std::env::args().nth(1).map(|s| s.parse()).transpose()?.unwrap_or(200);
    let rss0 = rss_mb();
    let (mut own, instances) = scene(VulkanNamespace::Own)?;
    let rss_own = rss_mb() - rss0;
    assert_eq!(own.vulkan_namespace(), Some(VulkanNamespace::Own), "the driver did not load in its own namespace");
    let (mut shared, _) = scene(VulkanNamespace::Shared)?;
    let rss_shared = rss_mb() - rss0 - rss_own;
    println!("adapter: {}; resident memory of the first renderer {rss_own:.1} MB (own namespace), the second {rss_shared:.1} MB (shared)", own.adapter_name());
    let light = Lighting::default();
    for side in [128u32, 256, 640] {
        let k = Intrinsics::centered(side, side, side as f32 * 0.9, 0.02, 1.5);
        let cam = Camera::look_at(k, Point3::new(0.0, -0.05, 0.45), Point3::origin(), Vector3::y());
        let (a, b) = (own.render(&cam, &light, &instances)?, shared.render(&cam, &light, &instances)?);
        assert!(a.rgb == b.rgb && a.depth == b.depth && a.ids == b.ids, "{side}²: the two namespaces rendered different frames");
        let (mut t_own, mut t_shared) = (Vec::new(), Vec::new());
        let mut frame = a;
        for i in 0..frames {
            // alternate which goes first, so that neither always runs on a warmer cache
            for which in [i % 2, 1 - i % 2] {
                let (r, times) = if which == 0 { (&mut own, &mut t_own) } else { (&mut shared, &mut t_shared) };
                let t = Instant::now();
                r.render_into(&cam, &light, &instances, &mut frame)?;
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
        let (o, s) = (median(&mut t_own), median(&mut t_shared));
        println!("{side}x{side}: own namespace {o:.3} ms, shared {s:.3} ms a frame (medians of {frames}; own/shared {:.3}); frames identical", o / s);
    }
    Ok(())
}
