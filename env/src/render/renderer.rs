//! The wgpu renderer: meshes uploaded once, instances drawn per frame into
//! RGB + linear depth + instance-id targets in one pass, read back together.

use std::collections::HashMap;
use std::sync::mpsc;

use nalgebra::{Isometry3, Vector3};
use wgpu::util::DeviceExt;

use super::camera::Camera;
use super::driver::{enter_thread, open_adapter, Opened, VulkanNamespace};
use super::frame::Frame;
use super::setup::{instance_raw, make_globals, make_instance_buffer, make_pipeline, make_targets, unpack, Globals, GpuMesh, InstanceRaw, Targets};
use crate::error::{EnvError, Result};
use crate::objects::Mesh;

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
        Lighting { direction: Vector3::new(0.3, -0.4, 1.0).normalize(), color: [0.85, 0.85, 0.8], ambient: [0.3, 0.3, 0.3], background: [0.05, 0.05, 0.05] }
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

/// The headless renderer. Create once and reuse: creation costs tens of ms.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    namespace: Option<VulkanNamespace>,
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
    /// Opens the first adapter wgpu offers, Vulkan before GL
    /// (`WGPU_BACKEND=vulkan|gl` restricts the backends), with the Vulkan
    /// driver in its own namespace where supported ([`VulkanNamespace::from_env`]),
    /// and builds the pipelines.
    pub fn new() -> Result<Renderer> {
        Self::with_namespace(VulkanNamespace::from_env())
    }

    /// [`Renderer::new`] with the Vulkan loader and driver loaded in `namespace`.
    /// Use `Shared` only to compare with wgpu's own loading: a second LLVM in the
    /// process (triton, PyTorch) may then crash it (see [`VulkanNamespace`]).
    pub fn with_namespace(namespace: VulkanNamespace) -> Result<Renderer> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        // wgpu is built without its `std` feature here, so `from_env` cannot read
        // the environment: apply WGPU_BACKEND ourselves.
        if let Ok(list) = std::env::var("WGPU_BACKEND") {
            desc.backends = wgpu::Backends::from_comma_list(&list);
        }
        quiet_xdg_runtime_dir();
        let Opened { adapter, namespace } =
            open_adapter(&desc, namespace).map_err(|e| render_err("no graphics adapter (install mesa-vulkan-drivers for software Vulkan)", e))?;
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
                ty: wgpu::BindingType::Buffer { ty: wgpu::BufferBindingType::Uniform, has_dynamic_offset: false, min_binding_size: None },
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
            namespace,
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

    /// Where the Vulkan driver was loaded; `None` when the adapter is not Vulkan's.
    pub fn vulkan_namespace(&self) -> Option<VulkanNamespace> {
        self.namespace
    }

    /// Uploads a mesh once; draw it with [`DrawInstance::mesh`] = the returned id.
    pub fn add_mesh(&mut self, mesh: &Mesh) -> Result<MeshId> {
        let n = mesh.vertices.len();
        if n == 0 || mesh.indices.is_empty() || !mesh.indices.len().is_multiple_of(3) {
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
        enter_thread();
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

    /// How many meshes are uploaded.
    pub fn mesh_count(&self) -> usize {
        self.meshes.len()
    }

    /// Frees every mesh from index `n` on (meshes uploaded for one scene only, such as
    /// the universe's per-instance paint jobs); ids below `n` stay valid.
    pub fn truncate_meshes(&mut self, n: usize) {
        self.meshes.truncate(n);
    }

    /// Renders `instances` seen by `camera` and reads RGB, depth and ids back.
    pub fn render(&mut self, camera: &Camera, lighting: &Lighting, instances: &[DrawInstance]) -> Result<Frame> {
        let mut frame = Frame::default();
        self.render_into(camera, lighting, instances, &mut frame)?;
        Ok(frame)
    }

    /// [`Renderer::render`] into an existing frame, reusing its allocations (saves
    /// about 0.3 ms at 640×480). On error `frame` is left as it was.
    pub fn render_into(&mut self, camera: &Camera, lighting: &Lighting, instances: &[DrawInstance], frame: &mut Frame) -> Result<()> {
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
                return Err(EnvError::Render(format!("unknown MeshId({}) in instances[{i}]; the renderer holds {} meshes", inst.mesh.0, self.meshes.len())));
            }
            self.staging.push(raw);
        }

        enter_thread();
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
                color_attachments: &[attach(&t.color, wgpu::Color { r: bg[0], g: bg[1], b: bg[2], a: 1.0 }), attach(&t.depth_id, zero)],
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
        let offsets = [0, t.row_bytes[0] as u64 * h as u64];
        for (j, tex) in t.textures.iter().enumerate() {
            encoder.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo { texture: tex, mip_level: 0, origin: wgpu::Origin3d::ZERO, aspect: wgpu::TextureAspect::All },
                wgpu::TexelCopyBufferInfo {
                    buffer: &t.readback,
                    layout: wgpu::TexelCopyBufferLayout { offset: offsets[j], bytes_per_row: Some(t.row_bytes[j]), rows_per_image: Some(h) },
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
        let read = scope
            .pop("rendering a frame")
            .and_then(|()| polled.map(drop).map_err(|e| render_err("waiting for the frame", e)))
            .and_then(|()| rx.recv().map_err(|e| render_err("readback callback", e)))
            .and_then(|mapped| mapped.map_err(|e| render_err("mapping the readback buffer", e)))
            .and_then(|()| {
                let data = t.readback.get_mapped_range(..).map_err(|e| render_err("reading the readback buffer", e))?;
                unpack(&data, w, h, t.row_bytes, frame);
                Ok(())
            });
        match read {
            Ok(()) => t.readback.unmap(),
            // The targets may be left mapped or invalid: rebuild them next frame.
            Err(_) => drop(self.targets.remove(&(w, h))),
        }
        read
    }
}

impl Drop for Renderer {
    /// The fields' drops call into the driver: make this thread ready for it.
    fn drop(&mut self) {
        enter_thread();
    }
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

/// Mesa's Vulkan loader prints "XDG_RUNTIME_DIR is invalid" on every device
/// open when the variable is unset (headless CI, containers). Point it at a
/// private 0700 directory then; an existing value is left alone.
fn quiet_xdg_runtime_dir() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return;
    }
    let dir = std::env::temp_dir().join("odip-xdg-runtime");
    if std::fs::create_dir_all(&dir).is_ok() {
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
        }
        // Set once, before any driver is loaded; later renderers find it set.
        std::env::set_var("XDG_RUNTIME_DIR", &dir);
    }
}
