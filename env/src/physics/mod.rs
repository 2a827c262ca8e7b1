//! Physics: the rapier3d world and the gripper.
mod gripper;
mod world;

pub use gripper::{Gripper, GripperParameters};
pub use world::{groups, PhysicsParameters, PhysicsWorld};
