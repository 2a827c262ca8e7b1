//! The rapier3d world of the cell.
//!
//! [`PhysicsWorld`] bundles every rapier set with public fields, the way
//! rapier's own examples do: the cell owns one and borrows what it needs.
//! Use [`PhysicsWorld::step`] to advance time and the helpers below to add
//! objects with sensible parameters for table-top manipulation.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::shape::SharedShape;
use rapier3d::prelude::*;

/// Tunables of the physics world.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PhysicsParameters {
    /// Timestep, seconds. `1/240` by default: grasps (force-limited fingers
    /// squeezing 2–5 cm objects) are stable at this step, and piles settle.
    pub dt: f32,
    /// Velocity solver iterations. `4` by default.
    pub solver_iterations: usize,
    /// Friction coefficient of objects, tables and fingers. `0.9` by default.
    pub friction: f32,
    /// Angular damping of objects, standing in for rolling and spinning
    /// friction (rapier has none): without it cylinders roll forever. `4.0` by default.
    pub angular_damping: f32,
    /// Linear damping of objects. `0.1` by default.
    pub linear_damping: f32,
    /// Natural frequency of the soft contact constraints, Hz. `300` by default:
    /// rapier's 30 Hz lets 8 N fingers sink through a 15 g cube (its softness
    /// scales with mass); at 300 Hz the pads stop within 1 mm of the surface.
    pub contact_frequency: f32,
    /// Penetration the solver leaves uncorrected, metres. `0.0002` by default
    /// (rapier's 1 mm is a third of a finger-pad contact patch here).
    pub allowed_penetration: f32,
    /// Seconds a body must stay nearly still before it sleeps (sleeping
    /// bodies cost nothing to step). `0.5` by default; rapier's is 2.
    pub sleep_after: f32,
}

impl Default for PhysicsParameters {
    fn default() -> Self {
        PhysicsParameters {
            dt: 1.0 / 240.0,
            solver_iterations: 4,
            friction: 0.9,
            angular_damping: 4.0,
            linear_damping: 0.1,
            contact_frequency: 300.0,
            allowed_penetration: 0.0002,
            sleep_after: 0.5,
        }
    }
}

/// Collision groups: tables, objects, gripper fingers and palm.
pub mod groups {
    use rapier3d::prelude::Group;
    pub const TABLE: Group = Group::GROUP_1;
    pub const OBJECT: Group = Group::GROUP_2;
    pub const FINGER: Group = Group::GROUP_3;
    pub const PALM: Group = Group::GROUP_4;
}

/// Every rapier set plus the pipeline that steps them.
pub struct PhysicsWorld {
    pub params: PhysicsParameters,
    pub gravity: Vector3<f32>,
    pub integration: IntegrationParameters,
    pub pipeline: PhysicsPipeline,
    pub islands: IslandManager,
    pub broad_phase: BroadPhaseBvh,
    pub narrow_phase: NarrowPhase,
    pub bodies: RigidBodySet,
    pub colliders: ColliderSet,
    pub impulse_joints: ImpulseJointSet,
    pub multibody_joints: MultibodyJointSet,
    pub ccd: CCDSolver,
    /// Simulated time since creation, seconds.
    pub time: f64,
    /// Steps taken since creation.
    pub steps: u64,
    /// Bodies below this height have fallen off a table: [`PhysicsWorld::settle`]
    /// no longer waits for them. `-0.1` by default.
    pub floor_z: f32,
}

impl PhysicsWorld {
    /// An empty world with gravity −9.81 m/s² along z.
    pub fn new(params: PhysicsParameters) -> Self {
        let mut integration = IntegrationParameters {
            dt: params.dt,
            num_solver_iterations: params.solver_iterations,
            normalized_allowed_linear_error: params.allowed_penetration,
            ..Default::default()
        };
        integration.contact_softness.natural_frequency = params.contact_frequency;
        PhysicsWorld {
            params,
            gravity: Vector3::new(0.0, 0.0, -9.81),
            integration,
            pipeline: PhysicsPipeline::new(),
            islands: IslandManager::new(),
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: NarrowPhase::new(),
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            ccd: CCDSolver::new(),
            time: 0.0,
            steps: 0,
            floor_z: -0.1,
        }
    }

    /// Advances the world by one timestep.
    pub fn step(&mut self) {
        self.pipeline.step(
            &self.gravity,
            &self.integration,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibody_joints,
            &mut self.ccd,
            &(),
            &(),
        );
        self.time += self.params.dt as f64;
        self.steps += 1;
    }

    /// Adds a fixed box (a table), `half` its half extents, centred at `center`.
    pub fn add_fixed_box(&mut self, center: Point3<f32>, half: Vector3<f32>) -> RigidBodyHandle {
        let body = self.bodies.insert(RigidBodyBuilder::fixed().translation(center.coords).build());
        let collider = ColliderBuilder::cuboid(half.x, half.y, half.z)
            .friction(self.params.friction)
            .collision_groups(InteractionGroups::new(groups::TABLE, Group::ALL, InteractionTestMode::And))
            .build();
        self.colliders.insert_with_parent(collider, body, &mut self.bodies);
        body
    }

    /// Adds a dynamic object made of convex parts (point sets, local frame),
    /// scaled per axis, with the given density, at `pose`.
    /// Returns `None` if no part has a valid convex hull.
    pub fn add_object(&mut self, parts: &[Vec<Point3<f32>>], scale: &Vector3<f32>, density: f32, pose: Isometry3<f32>) -> Option<RigidBodyHandle> {
        let shapes: Vec<(Isometry3<f32>, SharedShape)> = parts
            .iter()
            .filter_map(|part| {
                let pts: Vec<Point3<f32>> = part.iter().map(|p| Point3::new(p.x * scale.x, p.y * scale.y, p.z * scale.z)).collect();
                SharedShape::convex_hull(&pts).map(|s| (Isometry3::identity(), s))
            })
            .collect();
        if shapes.is_empty() {
            return None;
        }
        let shape = if shapes.len() == 1 { shapes.into_iter().next().map(|(_, s)| s)? } else { SharedShape::compound(shapes) };
        let mut rb = RigidBodyBuilder::dynamic().pose(pose).angular_damping(self.params.angular_damping).linear_damping(self.params.linear_damping).build();
        let act = rb.activation_mut();
        act.time_until_sleep = self.params.sleep_after;
        act.normalized_linear_threshold = 0.01;
        act.angular_threshold = 0.2;
        let body = self.bodies.insert(rb);
        let collider = ColliderBuilder::new(shape)
            .density(density)
            .friction(self.params.friction)
            .collision_groups(InteractionGroups::new(groups::OBJECT, Group::ALL, InteractionTestMode::And))
            .build();
        self.colliders.insert_with_parent(collider, body, &mut self.bodies);
        Some(body)
    }

    /// Removes a body with its colliders and joints.
    pub fn remove_body(&mut self, handle: RigidBodyHandle) {
        self.bodies.remove(handle, &mut self.islands, &mut self.colliders, &mut self.impulse_joints, &mut self.multibody_joints, true);
    }

    /// Pose of a body, or `None` if the handle is stale.
    pub fn pose(&self, handle: RigidBodyHandle) -> Option<Isometry3<f32>> {
        self.bodies.get(handle).map(|b| *b.position())
    }

    /// Largest linear speed (m/s) and angular speed (rad/s) among the dynamic
    /// `handles` that are awake and above `floor_z`.
    pub fn max_speeds(&self, handles: impl IntoIterator<Item = RigidBodyHandle>) -> (f32, f32) {
        let mut lin: f32 = 0.0;
        let mut ang: f32 = 0.0;
        for h in handles {
            if let Some(b) = self.bodies.get(h) {
                if b.is_sleeping() || b.translation().z < self.floor_z {
                    continue;
                }
                lin = lin.max(b.linvel().norm());
                ang = ang.max(b.angvel().norm());
            }
        }
        (lin, ang)
    }

    /// Steps until every body in `handles` moves slower than `lin_tol` m/s
    /// (and 10·`lin_tol` rad/s), for at least `min_time` and at most `max_time`
    /// simulated seconds. Returns the simulated time spent and whether it settled.
    pub fn settle(&mut self, handles: &[RigidBodyHandle], lin_tol: f32, min_time: f32, max_time: f32) -> (f32, bool) {
        let dt = self.params.dt;
        let mut t = 0.0;
        loop {
            self.step();
            t += dt;
            if t >= min_time {
                let (lin, ang) = self.max_speeds(handles.iter().copied());
                if lin < lin_tol && ang < lin_tol * 10.0 {
                    return (t, true);
                }
            }
            if t >= max_time {
                return (t, false);
            }
        }
    }
}
