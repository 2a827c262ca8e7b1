//! Cameras and the headless renderer.
mod camera;

pub use camera::{Camera, Intrinsics};
