//! # odip-env: the ODIP robot cell
//!
//! A simulated cell for *Grasp–Observe–Release* (GOR): a parallel-jaw gripper
//! picks one novel object out of a dense pile on the **N-table**, shows it to a
//! close-up camera from several wrist rotations (the *support* images) and
//! releases it on the sparse **B-table**, where its own release pose and its own
//! before/after camera images give a one-shot box label.
//!
//! Layers, one folder each:
//! - [`objects`]: categories, procedural meshes, convex collision parts.
//! - [`physics`]: the rapier3d world, the force-limited gripper.
//! - [`render`]: cameras and the headless wgpu renderer (RGB, depth, instance ids).
//! - [`cell`]: [`Cell`] with `reset`/`step` over [`GorAction`]s.
//! - [`dataset`]: COCO dataset generators for evaluation and pretraining.

pub mod cell;
pub mod dataset;
pub mod error;
pub mod image;
pub mod objects;
pub mod physics;
pub mod render;

pub use cell::{Cell, CellConfig, GorAction, GorRecord, Observation, ResetOptions, StepOutcome, Table};
pub use error::{EnvError, Result};
pub use objects::Category;
