//! A parallel-jaw gripper moving in free space, as grasp-research simulators
//! model one: a kinematic palm driven along a trajectory, and two dynamic
//! fingers on prismatic joints whose force-limited motors squeeze the object.
//! Grasps are real physics: an object is held only by finger friction.
//!
//! Frame (the *tool centre point*, TCP): `z` is the approach direction (from
//! the palm towards the fingertips), `x` the closing axis, `y = z × x`. The TCP
//! sits between the finger pads, [`GripperParameters::tip_beyond_tcp`] short of
//! the fingertips.

use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use rapier3d::prelude::*;

use super::world::{groups, PhysicsWorld};

/// Geometry and motor limits of the gripper.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GripperParameters {
    /// Largest distance between the finger pads, metres. `0.085` by default.
    pub max_opening: f32,
    /// Force limit of each finger motor, newtons. `8.0` by default.
    pub finger_force: f32,
    /// Finger length along the approach axis, metres. `0.055` by default.
    pub finger_length: f32,
    /// Finger thickness along the closing axis, metres. `0.008` by default.
    pub finger_thickness: f32,
    /// Finger width across the closing axis, metres. `0.022` by default.
    pub finger_width: f32,
    /// How far the fingertips reach beyond the TCP along `z`, metres. `0.012` by default.
    pub tip_beyond_tcp: f32,
    /// Palm half extents, metres. `(0.065, 0.02, 0.012)` by default.
    pub palm_half: [f32; 3],
}

impl Default for GripperParameters {
    fn default() -> Self {
        GripperParameters {
            max_opening: 0.085,
            finger_force: 8.0,
            finger_length: 0.055,
            finger_thickness: 0.008,
            finger_width: 0.022,
            tip_beyond_tcp: 0.012,
            palm_half: [0.065, 0.02, 0.012],
        }
    }
}

impl GripperParameters {
    /// Centre of finger `i` (0 at −x, 1 at +x) in the TCP frame for a pad gap `opening`.
    pub fn finger_center(&self, i: usize, opening: f32) -> Point3<f32> {
        let s = if i == 0 { -1.0 } else { 1.0 };
        Point3::new(s * (opening / 2.0 + self.finger_thickness / 2.0), 0.0, self.tip_beyond_tcp - self.finger_length / 2.0)
    }

    /// Centre of the palm box in the TCP frame.
    pub fn palm_center(&self) -> Point3<f32> {
        Point3::new(0.0, 0.0, self.tip_beyond_tcp - self.finger_length - self.palm_half[2])
    }

    /// Finger half extents.
    pub fn finger_half(&self) -> Vector3<f32> {
        Vector3::new(self.finger_thickness / 2.0, self.finger_width / 2.0, self.finger_length / 2.0)
    }
}

/// The gripper's bodies in a [`PhysicsWorld`].
pub struct Gripper {
    pub params: GripperParameters,
    /// Kinematic body whose pose is the TCP.
    pub palm: RigidBodyHandle,
    pub fingers: [RigidBodyHandle; 2],
    pub finger_colliders: [ColliderHandle; 2],
    joints: [ImpulseJointHandle; 2],
}

impl Gripper {
    /// Adds the gripper at `tcp`, fully open.
    pub fn spawn(world: &mut PhysicsWorld, params: GripperParameters, tcp: Isometry3<f32>) -> Gripper {
        let palm = world.bodies.insert(RigidBodyBuilder::kinematic_position_based().pose(tcp).build());
        let ph = params.palm_half;
        let palm_collider = ColliderBuilder::cuboid(ph[0], ph[1], ph[2])
            .translation(params.palm_center().coords)
            .friction(world.params.friction)
            .collision_groups(InteractionGroups::new(groups::PALM, groups::OBJECT | groups::TABLE, InteractionTestMode::And))
            .build();
        world.colliders.insert_with_parent(palm_collider, palm, &mut world.bodies);

        let fh = params.finger_half();
        let mut fingers = [palm; 2];
        let mut finger_colliders = [ColliderHandle::invalid(); 2];
        let mut joints = [ImpulseJointHandle::invalid(); 2];
        for i in 0..2 {
            let c = params.finger_center(i, params.max_opening);
            let pose = tcp * Translation3::from(c.coords);
            let body = world.bodies.insert(RigidBodyBuilder::dynamic().pose(pose).gravity_scale(0.0).can_sleep(false).additional_solver_iterations(4).build());
            let collider = ColliderBuilder::cuboid(fh.x, fh.y, fh.z)
                .density(2000.0)
                .friction(1.0)
                .collision_groups(InteractionGroups::new(groups::FINGER, groups::OBJECT | groups::TABLE, InteractionTestMode::And))
                .build();
            finger_colliders[i] = world.colliders.insert_with_parent(collider, body, &mut world.bodies);
            let s = if i == 0 { -1.0 } else { 1.0 };
            let axis = UnitVector::new_normalize(Vector3::new(s, 0.0, 0.0));
            let lo = params.finger_thickness / 2.0;
            let hi = params.max_opening / 2.0 + params.finger_thickness / 2.0;
            let joint = PrismaticJointBuilder::new(axis)
                .local_anchor1(Point3::new(0.0, 0.0, c.z))
                .local_anchor2(Point3::origin())
                .limits([lo, hi])
                .motor_model(MotorModel::ForceBased)
                .motor_position(hi, 4000.0, 60.0)
                .motor_max_force(params.finger_force)
                .build();
            joints[i] = world.impulse_joints.insert(palm, body, joint, true);
            fingers[i] = body;
        }
        Gripper { params, palm, fingers, finger_colliders, joints }
    }

    /// Commands the finger motors towards a pad gap of `opening` metres
    /// (0 closes with the full force limit).
    pub fn command_opening(&self, world: &mut PhysicsWorld, opening: f32) {
        let target = opening.clamp(0.0, self.params.max_opening) / 2.0 + self.params.finger_thickness / 2.0;
        for j in self.joints {
            if let Some(joint) = world.impulse_joints.get_mut(j, true) {
                joint.data.set_motor_position(JointAxis::LinX, target, 4000.0, 60.0);
            }
        }
    }

    /// Sets where the kinematic palm (TCP) will be at the end of the next step.
    pub fn drive_to(&self, world: &mut PhysicsWorld, tcp: Isometry3<f32>) {
        if let Some(b) = world.bodies.get_mut(self.palm) {
            b.set_next_kinematic_position(tcp);
        }
    }

    /// Moves palm and fingers instantly to `tcp` with the fingers at `opening`,
    /// all at rest. Used to park the gripper and to carry a held object.
    pub fn teleport(&self, world: &mut PhysicsWorld, tcp: Isometry3<f32>, opening: f32) {
        if let Some(b) = world.bodies.get_mut(self.palm) {
            b.set_position(tcp, true);
            b.set_next_kinematic_position(tcp);
        }
        for i in 0..2 {
            let pose = tcp * Translation3::from(self.params.finger_center(i, opening).coords);
            if let Some(b) = world.bodies.get_mut(self.fingers[i]) {
                b.set_position(pose, true);
                b.set_linvel(Vector3::zeros(), true);
                b.set_angvel(Vector3::zeros(), true);
            }
        }
        self.command_opening(world, opening);
    }

    /// Current TCP pose.
    pub fn tcp(&self, world: &PhysicsWorld) -> Isometry3<f32> {
        world.pose(self.palm).unwrap_or_else(Isometry3::identity)
    }

    /// Measured gap between the finger pads, metres.
    pub fn opening(&self, world: &PhysicsWorld) -> f32 {
        let tcp_inv = self.tcp(world).inverse();
        let x = |i: usize| world.pose(self.fingers[i]).map(|p| (tcp_inv * p).translation.vector.x).unwrap_or(0.0);
        (x(1) - x(0) - self.params.finger_thickness).max(0.0)
    }

    /// Whether `collider` touches finger `i`.
    pub fn touches(&self, world: &PhysicsWorld, i: usize, collider: ColliderHandle) -> bool {
        world.narrow_phase.contact_pair(self.finger_colliders[i], collider).is_some_and(|p| p.has_any_active_contact)
    }

    /// The body in contact with both fingers, if any.
    pub fn held_body(&self, world: &PhysicsWorld) -> Option<RigidBodyHandle> {
        world.narrow_phase.contact_pairs_with(self.finger_colliders[0]).find_map(|pair| {
            if !pair.has_any_active_contact {
                return None;
            }
            let other = if pair.collider1 == self.finger_colliders[0] { pair.collider2 } else { pair.collider1 };
            if !self.touches(world, 1, other) {
                return None;
            }
            world.colliders.get(other).and_then(|c| c.parent())
        })
    }

    /// Wakes every body the fingers or the palm touch. Call it every step
    /// the gripper moves: a sleeping object squeezed by the fingers must
    /// follow the hand, not stay pinned where it fell asleep.
    pub fn wake_touched(&self, world: &mut PhysicsWorld) {
        let mut touched = Vec::new();
        let palm_colliders = world.bodies.get(self.palm).map(|b| b.colliders().to_vec()).unwrap_or_default();
        for c in self.finger_colliders.iter().chain(palm_colliders.iter()) {
            for pair in world.narrow_phase.contact_pairs_with(*c) {
                let other = if pair.collider1 == *c { pair.collider2 } else { pair.collider1 };
                if let Some(parent) = world.colliders.get(other).and_then(|o| o.parent()) {
                    touched.push(parent);
                }
            }
        }
        for h in touched {
            if let Some(b) = world.bodies.get_mut(h) {
                if b.is_sleeping() {
                    b.wake_up(true);
                }
            }
        }
    }

    /// Poses of the palm box and the two fingers, for rendering.
    pub fn part_poses(&self, world: &PhysicsWorld) -> [Isometry3<f32>; 3] {
        let tcp = self.tcp(world);
        let palm = tcp * Translation3::from(self.params.palm_center().coords);
        let f = |i: usize| world.pose(self.fingers[i]).unwrap_or(tcp);
        [palm, f(0), f(1)]
    }
}
