//! The wgpu renderer: meshes uploaded once, instances drawn per frame into
//! RGB + linear depth + instance-id targets in one pass, read back together.

use std::collections::HashMap;
use std::sync::mpsc;

use nalgebra::{Isometry3, Matrix3, Matrix4, Vector3};
use wgpu::util::DeviceExt;

use super::camera::Camera;
use super::frame::Frame;
use crate::error::{EnvError, Result};
use crate::objects::{Mesh, Vertex};

/// Largest accepted image side, pixels.
pub const MAX_SIDE: u32 = 4096;

/// Handle of a mesh uploaded with [`Renderer::add_mesh`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct MeshId(pub u32);

/// One directional light plus ambient, and the background colour. Colours are linear RGB.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lighting {
    /// Unit vector in the world frame pointing *towards* the light.
    pub direction: Vector3<f32>,
    pub color: [f32; 3],
    pub ambient: [f32; 3],
    pub background: [f32; 3],
}

impl Default for Lighting {
    /// Light from above (+z world up) and slightly in front (+x, -y), white-ish,
    /// ambient 0.3, dark grey background.
    fn default() -> Self {
        Lighting {
            direction: Vector3::new(0.3, -0.4, 1.0).normalize(),
            color: [0.85, 0.85, 0.8],
            ambient: [0.3, 0.3, 0.3],
            background: [0.05, 0.05, 0.05],
        }
    }
}

/// One mesh placed in the scene: `world = pose * diag(scale) * local`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DrawInstance {
    pub mesh: MeshId,
    pub pose: Isometry3<f32>,
    /// Per-axis scale in the mesh's local frame, applied before `pose`; non-zero.
    pub scale: Vector3<f32>,
    /// Written to [`Frame::ids`]. 0 is the background id: an instance with id 0 is
    /// drawn in RGB and depth but is indistinguishable from background in `ids`.
    pub instance_id: u32,
    /// Multiplies the vertex colour.
    pub tint: [f32; 3],
}

/// Per-instance vertex data (step mode Instance), 128 bytes.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct InstanceRaw {
    model: [f32; 16],
    normal: [f32; 9],
    tint: [f32; 3],
    id: u32,
    _pad: [u32; 3],
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Globals {
    clip_from_world: [f32; 16],
    eye: [f32; 4],
    light_dir: [f32; 4],
    light_color: [f32; 4],
    ambient: [f32; 4],
}

struct GpuMesh {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
}

/// Render targets and the readback buffer of one resolution.
struct Targets {
    color: wgpu::TextureView,
    depth_bits: wgpu::TextureView,
    ids: wgpu::TextureView,
    zbuffer: wgpu::TextureView,
    textures: [wgpu::Texture; 3],
    readback: wgpu::Buffer,
    /// Padded bytes per row of each target in `readback` (all are 4 bytes a pixel).
    row_bytes: u32,
}

const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const Z_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// The headless renderer. Create once and reuse: creation costs tens of ms.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    /// Culling back faces; for instances with a mirroring scale, culling front faces.
    pipelines: [wgpu::RenderPipeline; 2],
    globals: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    instances: wgpu::Buffer,
    instance_capacity: usize,
    staging: Vec<InstanceRaw>,
    meshes: Vec<GpuMesh>,
    targets: HashMap<(u32, u32), Targets>,
}

fn render_err(what: &str, e: impl std::fmt::Display) -> EnvError {
    EnvError::Render(format!("{what}: {e}"))
}

impl Renderer {
    /// Opens the first adapter wgpu offers (honouring `WGPU_BACKEND`,
    /// `WGPU_ADAPTER_NAME`, `WGPU_POWER_PREF`) and builds the pipelines.
    pub fn new() -> Result<Renderer> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::from_env().unwrap_or_default(),
            ..Default::default()
        }))
        .map_err(|e| render_err("no graphics adapter (install mesa-vulkan-drivers for software Vulkan)", e))?;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("odip-render"),
            required_limits: adapter.limits(),
            ..Default::default()
        }))
        .map_err(|e| render_err("request_device", e))?;
        let info = adapter.get_info();

        let scope = ErrorScope::push(&device);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("odip-render shader"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shader.wgsl").into()),
        });
        let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("globals"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("odip-render layout"),
            bind_group_layouts: &[Some(&bgl)],
            immediate_size: 0,
        });
        let pipelines = [wgpu::Face::Back, wgpu::Face::Front].map(|face| make_pipeline(&device, &layout, &module, face));
        let globals = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("globals"),
            size: std::mem::size_of::<Globals>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("globals"),
            layout: &bgl,
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: globals.as_entire_binding() }],
        });
        let instance_capacity = 64;
        let instances = make_instance_buffer(&device, instance_capacity);
        scope.pop("creating the pipeline")?;
        Ok(Renderer {
            device,
            queue,
            info,
            pipelines,
            globals,
            bind_group,
            instances,
            instance_capacity,
            staging: Vec::new(),
            meshes: Vec::new(),
            targets: HashMap::new(),
        })
    }

    /// Adapter name and backend, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)`.
    pub fn adapter_name(&self) -> String {
        format!("{} ({:?})", self.info.name, self.info.backend)
    }

    /// Uploads a mesh once; draw it with [`DrawInstance::mesh`] = the returned id.
    pub fn add_mesh(&mut self, mesh: &Mesh) -> Result<MeshId> {
        let n = mesh.vertices.len();
        if n == 0 || mesh.indices.is_empty() || mesh.indices.len() % 3 != 0 {
            return Err(EnvError::invalid(
                "mesh.indices.len",
                mesh.indices.len(),
                format!("must be a positive multiple of 3 over a non-empty vertex list (got {n} vertices)"),
            ));
        }
        if let Some((k, &i)) = mesh.indices.iter().enumerate().find(|(_, &i)| i as usize >= n) {
            return Err(EnvError::invalid(format!("mesh.indices[{k}]"), i, format!("must be < {n} (the vertex count)")));
        }
        if let Some(k) = mesh.vertices.iter().position(|v| v.position.iter().chain(&v.normal).chain(&v.color).any(|x| !x.is_finite())) {
            return Err(EnvError::invalid(format!("mesh.vertices[{k}]"), "non-finite", "position, normal and color must be finite"));
        }
        let id = MeshId(self.meshes.len() as u32);
        let scope = ErrorScope::push(&self.device);
        let vertices = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("mesh vertices"),
            contents: bytemuck::cast_slice(&mesh.vertices),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let indices = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("mesh indices"),
            contents: bytemuck::cast_slice(&mesh.indices),
            usage: wgpu::BufferUsages::INDEX,
        });
        scope.pop("uploading a mesh")?;
        self.meshes.push(GpuMesh { vertices, indices, index_count: mesh.indices.len() as u32 });
        Ok(id)
    }

    /// Renders `instances` seen by `camera` and reads RGB, depth and ids back.
    pub fn render(&mut self, camera: &Camera, lighting: &Lighting, instances: &[DrawInstance]) -> Result<Frame> {
        let k = camera.intrinsics;
        for (name, side) in [("intrinsics.width", k.width), ("intrinsics.height", k.height)] {
            if side == 0 || side > MAX_SIDE {
                return Err(EnvError::invalid(name, side, format!("must be in 1..={MAX_SIDE} pixels")));
            }
        }
        let globals = make_globals(camera, lighting)?;
        self.staging.clear();
        for (i, inst) in instances.iter().enumerate() {
            let raw = instance_raw(i, inst)?;
            if inst.mesh.0 as usize >= self.meshes.len() {
                return Err(EnvError::Render(format!(
                    "unknown MeshId({}) in instances[{i}]; the renderer holds {} meshes",
                    inst.mesh.0,
                    self.meshes.len()
                )));
            }
            self.staging.push(raw);
        }

        let scope = ErrorScope::push(&self.device);
        if instances.len() > self.instance_capacity {
            self.instance_capacity = instances.len().next_power_of_two();
            self.instances = make_instance_buffer(&self.device, self.instance_capacity);
        }
        let (w, h) = (k.width, k.height);
        let device = &self.device;
        let t = self.targets.entry((w, h)).or_insert_with(|| make_targets(device, w, h));
        self.queue.write_buffer(&self.globals, 0, bytemuck::bytes_of(&globals));
        if !self.staging.is_empty() {
            self.queue.write_buffer(&self.instances, 0, bytemuck::cast_slice(&self.staging));
        }

        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("frame") });
        {
            let bg = lighting.background.map(|c| if c.is_finite() { c.clamp(0.0, 1.0) as f64 } else { 0.0 });
            let attach = |view, clear| {
                Some(wgpu::RenderPassColorAttachment {
                    view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations { load: wgpu::LoadOp::Clear(clear), store: wgpu::StoreOp::Store },
                })
            };
            let zero = wgpu::Color::TRANSPARENT;
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("frame"),
                color_attachments: &[
                    attach(&t.color, wgpu::Color { r: bg[0], g: bg[1], b: bg[2], a: 1.0 }),
                    attach(&t.depth_bits, zero),
                    attach(&t.ids, zero),
                ],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &t.zbuffer,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(0.0), store: wgpu::StoreOp::Discard }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_bind_group(0, &self.bind_group, &[]);
            pass.set_vertex_buffer(1, self.instances.slice(..));
            let mut bound: Option<(u32, usize)> = None;
            for (i, inst) in instances.iter().enumerate() {
                let mirrored = inst.scale.x * inst.scale.y * inst.scale.z < 0.0;
                let key = (inst.mesh.0, mirrored as usize);
                if bound.map(|b| b.1) != Some(key.1) {
                    pass.set_pipeline(&self.pipelines[key.1]);
                }
                let mesh = &self.meshes[inst.mesh.0 as usize];
                if bound.map(|b| b.0) != Some(key.0) {
                    pass.set_vertex_buffer(0, mesh.vertices.slice(..));
                    pass.set_index_buffer(mesh.indices.slice(..), wgpu::IndexFormat::Uint32);
                }
                bound = Some(key);
                pass.draw_indexed(0..mesh.index_count, 0, i as u32..i as u32 + 1);
            }
        }
        let plane = t.row_bytes as u64 * h as u64;
        for (j, tex) in t.textures.iter().enumerate() {
            encoder.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo { texture: tex, mip_level: 0, origin: wgpu::Origin3d::ZERO, aspect: wgpu::TextureAspect::All },
                wgpu::TexelCopyBufferInfo {
                    buffer: &t.readback,
                    layout: wgpu::TexelCopyBufferLayout { offset: j as u64 * plane, bytes_per_row: Some(t.row_bytes), rows_per_image: Some(h) },
                },
                wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
            );
        }
        self.queue.submit([encoder.finish()]);
        let (tx, rx) = mpsc::channel();
        t.readback.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        let polled = device.poll(wgpu::PollType::wait_indefinitely());
        scope.pop("rendering a frame")?;
        polled.map_err(|e| render_err("waiting for the frame", e))?;
        rx.recv()
            .map_err(|e| render_err("readback callback", e))?
            .map_err(|e| render_err("mapping the readback buffer", e))?;
        let frame = {
            let data = t.readback.get_mapped_range(..).map_err(|e| render_err("reading the readback buffer", e))?;
            unpack(&data, w, h, t.row_bytes as usize)
        };
        t.readback.unmap();
        Ok(frame)
    }
}

/// Copies the three padded planes of the readback buffer into a [`Frame`].
fn unpack(data: &[u8], w: u32, h: u32, row_bytes: usize) -> Frame {
    let (wu, hu) = (w as usize, h as usize);
    let plane = row_bytes * hu;
    let mut rgb = Vec::with_capacity(wu * hu * 3);
    let mut depth = Vec::with_capacity(wu * hu);
    let mut ids = Vec::with_capacity(wu * hu);
    for y in 0..hu {
        let row = |j: usize| &data[j * plane + y * row_bytes..][..wu * 4];
        rgb.extend(row(0).chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]));
        depth.extend(row(1).chunks_exact(4).map(|b| f32::from_bits(u32::from_ne_bytes([b[0], b[1], b[2], b[3]]))));
        ids.extend(row(2).chunks_exact(4).map(|b| u32::from_ne_bytes([b[0], b[1], b[2], b[3]])));
    }
    Frame { width: w, height: h, rgb, depth, ids }
}

/// Catches validation and out-of-memory errors of the calls between push and pop.
struct ErrorScope {
    oom: wgpu::ErrorScopeGuard,
    validation: wgpu::ErrorScopeGuard,
}

impl ErrorScope {
    fn push(device: &wgpu::Device) -> Self {
        let validation = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let oom = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        ErrorScope { oom, validation }
    }

    fn pop(self, what: &str) -> Result<()> {
        let oom = pollster::block_on(self.oom.pop());
        let validation = pollster::block_on(self.validation.pop());
        match oom.or(validation) {
            Some(e) => Err(render_err(what, e)),
            None => Ok(()),
        }
    }
}

fn make_pipeline(device: &wgpu::Device, layout: &wgpu::PipelineLayout, module: &wgpu::ShaderModule, cull: wgpu::Face) -> wgpu::RenderPipeline {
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
            targets: &[target(COLOR_FORMAT), target(wgpu::TextureFormat::R32Uint), target(wgpu::TextureFormat::R32Uint)],
        }),
        multiview_mask: None,
        cache: None,
    })
}

fn make_instance_buffer(device: &wgpu::Device, capacity: usize) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("instances"),
        size: (capacity * std::mem::size_of::<InstanceRaw>()) as u64,
        usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

fn make_targets(device: &wgpu::Device, w: u32, h: u32) -> Targets {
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
    let textures = [
        tex("color", COLOR_FORMAT, out),
        tex("depth bits", wgpu::TextureFormat::R32Uint, out),
        tex("ids", wgpu::TextureFormat::R32Uint, out),
    ];
    let zbuffer = tex("zbuffer", Z_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT);
    let view = |t: &wgpu::Texture| t.create_view(&Default::default());
    let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let row_bytes = (w * 4).div_ceil(align) * align;
    let readback = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size: 3 * row_bytes as u64 * h as u64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    Targets {
        color: view(&textures[0]),
        depth_bits: view(&textures[1]),
        ids: view(&textures[2]),
        zbuffer: view(&zbuffer),
        textures,
        readback,
        row_bytes,
    }
}

/// `clip_from_world` for the OpenCV pinhole `k`: x_ndc = 2u/W - 1, y_ndc = 1 - 2v/H,
/// reverse z (near -> 1, far -> 0), clip.w = camera z.
fn make_globals(camera: &Camera, lighting: &Lighting) -> Result<Globals> {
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

fn instance_raw(i: usize, inst: &DrawInstance) -> Result<InstanceRaw> {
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
