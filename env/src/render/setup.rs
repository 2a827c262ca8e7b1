//! GPU-side building blocks of the renderer: per-instance and per-frame data
//! layouts, the pipeline, render targets, and the readback unpacking.

use nalgebra::{Matrix3, Matrix4, Vector3};

use super::camera::Camera;
use super::frame::Frame;
use super::renderer::{DrawInstance, Lighting};
use crate::error::{EnvError, Result};
use crate::objects::Vertex;

/// Per-instance vertex data (step mode Instance), 128 bytes.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(super) struct InstanceRaw {
    model: [f32; 16],
    normal: [f32; 9],
    tint: [f32; 3],
    id: u32,
    _pad: [u32; 3],
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(super) struct Globals {
    clip_from_world: [f32; 16],
    eye: [f32; 4],
    light_dir: [f32; 4],
    light_color: [f32; 4],
    ambient: [f32; 4],
}

pub(super) struct GpuMesh {
    pub(super) vertices: wgpu::Buffer,
    pub(super) indices: wgpu::Buffer,
    pub(super) index_count: u32,
}

/// Render targets and the readback buffer of one resolution.
pub(super) struct Targets {
    pub(super) color: wgpu::TextureView,
    pub(super) depth_id: wgpu::TextureView,
    pub(super) zbuffer: wgpu::TextureView,
    pub(super) textures: [wgpu::Texture; 2],
    pub(super) readback: wgpu::Buffer,
    /// Padded bytes per row of each target in `readback` (4 and 8 bytes a pixel).
    pub(super) row_bytes: [u32; 2],
}

pub(super) const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
pub(super) const DEPTH_ID_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rg32Uint;
pub(super) const Z_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

pub(super) fn make_pipeline(device: &wgpu::Device, layout: &wgpu::PipelineLayout, module: &wgpu::ShaderModule, cull: wgpu::Face) -> wgpu::RenderPipeline {
    let vertex_attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x3, 3 => Uint32];
    let instance_attrs = wgpu::vertex_attr_array![
        4 => Float32x4, 5 => Float32x4, 6 => Float32x4, 7 => Float32x4,
        8 => Float32x3, 9 => Float32x3, 10 => Float32x3, 11 => Float32x3, 12 => Uint32
    ];
    let target = |format| Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL });
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("odip-render pipeline"),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module,
            entry_point: Some("vs_main"),
            compilation_options: Default::default(),
            buffers: &[
                Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<Vertex>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &vertex_attrs,
                }),
                Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<InstanceRaw>() as u64,
                    step_mode: wgpu::VertexStepMode::Instance,
                    attributes: &instance_attrs,
                }),
            ],
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            front_face: wgpu::FrontFace::Ccw,
            cull_mode: Some(cull),
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: Z_FORMAT,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::Greater), // reverse z
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module,
            entry_point: Some("fs_main"),
            compilation_options: Default::default(),
            targets: &[target(COLOR_FORMAT), target(DEPTH_ID_FORMAT)],
        }),
        multiview_mask: None,
        cache: None,
    })
}

pub(super) fn make_instance_buffer(device: &wgpu::Device, capacity: usize) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("instances"),
        size: (capacity * std::mem::size_of::<InstanceRaw>()) as u64,
        usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

pub(super) fn make_targets(device: &wgpu::Device, w: u32, h: u32) -> Targets {
    let tex = |label, format, usage| {
        device.create_texture(&wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage,
            view_formats: &[],
        })
    };
    let out = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
    let textures = [tex("color", COLOR_FORMAT, out), tex("depth and ids", DEPTH_ID_FORMAT, out)];
    let zbuffer = tex("zbuffer", Z_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT);
    let view = |t: &wgpu::Texture| t.create_view(&Default::default());
    let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let row_bytes = [4, 8].map(|b| (w * b).div_ceil(align) * align);
    let readback = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size: (row_bytes[0] + row_bytes[1]) as u64 * h as u64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    Targets { color: view(&textures[0]), depth_id: view(&textures[1]), zbuffer: view(&zbuffer), textures, readback, row_bytes }
}

/// `clip_from_world` for the OpenCV pinhole `k`: x_ndc = 2u/W - 1, y_ndc = 1 - 2v/H,
/// reverse z (near -> 1, far -> 0), clip.w = camera z.
pub(super) fn make_globals(camera: &Camera, lighting: &Lighting) -> Result<Globals> {
    let k = camera.intrinsics;
    for (name, v) in [("intrinsics.fx", k.fx), ("intrinsics.fy", k.fy), ("intrinsics.cx", k.cx), ("intrinsics.cy", k.cy)] {
        crate::error::ensure_finite(name, v)?;
    }
    if k.fx == 0.0 || k.fy == 0.0 {
        return Err(EnvError::invalid("intrinsics.fx", format!("{}, fy = {}", k.fx, k.fy), "focal lengths must be non-zero"));
    }
    if !(k.near.is_finite() && k.near > 0.0) {
        return Err(EnvError::invalid("intrinsics.near", k.near, "must be a finite number > 0"));
    }
    if !(k.far.is_finite() && k.far > k.near) {
        return Err(EnvError::invalid("intrinsics.far", k.far, format!("must be finite and > intrinsics.near = {}", k.near)));
    }
    let pose = &camera.world_from_camera;
    if pose.translation.vector.iter().chain(pose.rotation.coords.iter()).any(|x| !x.is_finite()) {
        return Err(EnvError::invalid("camera.world_from_camera", "non-finite", "pose must be finite"));
    }
    let (w, h) = (k.width as f64, k.height as f64);
    let (fx, fy, cx, cy, n, f) = (k.fx as f64, k.fy as f64, k.cx as f64, k.cy as f64, k.near as f64, k.far as f64);
    #[rustfmt::skip]
    let proj = Matrix4::new(
        2.0 * fx / w, 0.0, 2.0 * cx / w - 1.0, 0.0,
        0.0, -2.0 * fy / h, 1.0 - 2.0 * cy / h, 0.0,
        0.0, 0.0, -n / (f - n), f * n / (f - n),
        0.0, 0.0, 1.0, 0.0,
    );
    let clip = (proj * camera.view().cast::<f64>().to_homogeneous()).cast::<f32>();
    let d = lighting.direction;
    let d = if d.iter().all(|x| x.is_finite()) && d.norm() > 1e-12 { d.normalize() } else { Vector3::z() };
    let c4 = |c: [f32; 3]| [c[0], c[1], c[2], 0.0];
    let eye = camera.eye();
    Ok(Globals {
        clip_from_world: clip.as_slice().try_into().expect("4x4"),
        eye: [eye.x, eye.y, eye.z, 1.0],
        light_dir: [d.x, d.y, d.z, 0.0],
        light_color: c4(lighting.color),
        ambient: c4(lighting.ambient),
    })
}

pub(super) fn instance_raw(i: usize, inst: &DrawInstance) -> Result<InstanceRaw> {
    let s = inst.scale;
    if s.iter().any(|x| !x.is_finite() || *x == 0.0) {
        return Err(EnvError::invalid(format!("instances[{i}].scale"), format!("{:?}", s.as_slice()), "components must be finite and non-zero"));
    }
    let p = &inst.pose;
    if p.translation.vector.iter().chain(p.rotation.coords.iter()).chain(&inst.tint).any(|x| !x.is_finite()) {
        return Err(EnvError::invalid(format!("instances[{i}]"), "non-finite", "pose and tint must be finite"));
    }
    let model = p.to_homogeneous() * Matrix4::new_nonuniform_scaling(&s);
    let rot: Matrix3<f32> = p.rotation.to_rotation_matrix().into_inner();
    let normal = rot * Matrix3::from_diagonal(&s.map(|x| 1.0 / x));
    Ok(InstanceRaw {
        model: model.as_slice().try_into().expect("4x4"),
        normal: normal.as_slice().try_into().expect("3x3"),
        tint: inst.tint,
        id: inst.instance_id,
        _pad: [0; 3],
    })
}

/// Copies the two padded planes of the readback buffer (RGBA8, then
/// (depth bits, id) pairs) into `frame`. Written to be fast unoptimised too.
pub(super) fn unpack(data: &[u8], w: u32, h: u32, row_bytes: [u32; 2], frame: &mut Frame) {
    let (wu, hu) = (w as usize, h as usize);
    let (rb0, rb1) = (row_bytes[0] as usize, row_bytes[1] as usize);
    let (colour, depth_id) = data.split_at(rb0 * hu);
    let Frame { width, height, rgb, depth, ids } = frame;
    (*width, *height) = (w, h);
    rgb.resize(wu * hu * 3, 0);
    depth.clear();
    ids.clear();
    for (y, dst) in rgb.chunks_exact_mut(wu * 3).enumerate() {
        let src = &colour[y * rb0..y * rb0 + wu * 4];
        let groups = wu / 4;
        match bytemuck::try_cast_slice::<u8, u32>(&src[..groups * 16]) {
            Ok(px) => {
                // Four RGBA pixels (little-endian words) -> three words of RGB.
                for (o, p) in dst.chunks_exact_mut(12).zip(px.chunks_exact(4)) {
                    let (a, b, c, d) = (p[0] & 0xff_ffff, p[1] & 0xff_ffff, p[2] & 0xff_ffff, p[3] & 0xff_ffff);
                    let words = [a | (b << 24), (b >> 8) | (c << 16), (c >> 16) | (d << 8)];
                    o.copy_from_slice(bytemuck::bytes_of(&words.map(u32::to_le)));
                }
            }
            Err(_) => copy_rgb(&mut dst[..groups * 12], &src[..groups * 16]),
        }
        copy_rgb(&mut dst[groups * 12..], &src[groups * 16..]);
        let src = &depth_id[y * rb1..y * rb1 + wu * 8];
        match bytemuck::try_cast_slice::<u8, [u32; 2]>(src) {
            Ok(pairs) => {
                depth.extend(pairs.iter().map(|p| f32::from_bits(p[0])));
                ids.extend(pairs.iter().map(|p| p[1]));
            }
            Err(_) => {
                let word = |s: &[u8]| u32::from_ne_bytes([s[0], s[1], s[2], s[3]]);
                depth.extend(src.chunks_exact(8).map(|s| f32::from_bits(word(s))));
                ids.extend(src.chunks_exact(8).map(|s| word(&s[4..])));
            }
        }
    }
}

fn copy_rgb(dst: &mut [u8], src: &[u8]) {
    for (d, s) in dst.chunks_exact_mut(3).zip(src.chunks_exact(4)) {
        d.copy_from_slice(&s[..3]);
    }
}
