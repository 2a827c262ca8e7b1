//! Object categories and their procedural models.
mod mesh;

pub use mesh::{Mesh, Vertex};
