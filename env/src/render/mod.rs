//! Cameras and the headless renderer.
//!
//! Use [`Renderer`] whenever the cell needs images: the camera observations of
//! the N- and B-tables, the close-up support views, dataset generation. It runs
//! on any wgpu adapter; on a machine without a GPU that is Mesa's lavapipe
//! (software Vulkan) or llvmpipe (GL), picked with `WGPU_BACKEND=vulkan|gl`.
//! Create one `Renderer` and reuse it (creation and the first frame cost tens
//! of ms); upload each mesh once with [`Renderer::add_mesh`] and draw it as many
//! [`DrawInstance`]s as needed. One [`Renderer::render`] call produces a
//! [`Frame`] with RGB, depth and instance ids from a single render pass.
//!
//! On Linux with glibc the Vulkan loader and driver are loaded in a link-map
//! namespace of their own, so that lavapipe's LLVM and any other LLVM in the
//! process (PyTorch's triton, numba's llvmlite) never bind to each other
//! ([`VulkanNamespace`]; docs/python.md tells the story). GL is initialised only
//! when Vulkan gives no adapter.
//!
//! Conventions:
//! - Cameras follow OpenCV (see [`Camera`]): x right, y down, z forward;
//!   a world point projecting by [`Camera::project`] to continuous pixel
//!   `(u, v)` lands in pixel `(floor(u), floor(v))`, i.e. pixel centres are at
//!   `+0.5`. Row 0 of every image is the top row.
//! - [`Frame::depth`] is camera-frame z in metres, `0.0` where nothing is hit
//!   (including geometry outside `[near, far]`); [`Frame::ids`] holds
//!   [`DrawInstance::instance_id`], `0` for background.
//! - Colours (vertex albedo, tint, lighting) are linear RGB; [`Frame::rgb`] is
//!   sRGB-encoded. Shading is Lambert + ambient + a mild Blinn-Phong highlight
//!   with one directional light ([`Lighting`]).
//! - Meshes are closed with counter-clockwise front faces; back faces are
//!   culled (front faces, for instances whose scale mirrors).
//! - [`Vertex::pattern`](crate::objects::Vertex) selects a procedural texture
//!   evaluated on the local (pre-scale) position: 0 plain, 1 checker of 2 cm
//!   squares (albedo ×1 / ×0.75), 2 wood rings around local x (±15 %),
//!   3 speckle noise (±10 %).
mod camera;
mod driver;
mod frame;
mod renderer;
mod setup;
#[cfg(test)]
mod tests;

pub use camera::{Camera, Intrinsics};
pub use driver::VulkanNamespace;
pub use frame::Frame;
pub use renderer::{DrawInstance, Lighting, MeshId, Renderer, MAX_SIDE};
