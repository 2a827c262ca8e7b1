//! [`Scene`]: the physical cell — both tables, their objects, the gripper —
//! and how it is drawn. The [`crate::Cell`] runs GOR steps on a scene; the
//! dataset generators build scenes directly.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::RigidBodyHandle;

use super::config::Randomization;
use super::layout::{self, Table, B_TABLE, HOME_TCP, N_TABLE, TABLE_HALF};
use super::props::cuboid_mesh;
use crate::error::Result;
use crate::objects::{build_model, sample_style, Category, InstanceStyle, Looks, ObjectModel};
use crate::physics::{Gripper, GripperParameters, PhysicsParameters, PhysicsWorld};
use crate::render::{Camera, DrawInstance, Frame, Intrinsics, Lighting, MeshId, Renderer};

/// Instance ids at and above this value are fixtures (tables, gripper, backdrop), not objects.
pub const FIXTURE_ID: u32 = 0xF000;
const TABLE_IDS: [u32; 2] = [FIXTURE_ID, FIXTURE_ID + 1];
const GRIPPER_ID: u32 = FIXTURE_ID + 0x10;
const BACKDROP_ID: u32 = FIXTURE_ID + 0x20;

/// One object in the scene.
#[derive(Clone, Debug)]
pub struct SceneObject {
    pub body: RigidBodyHandle,
    pub category: Category,
    pub style: InstanceStyle,
    /// Unique within an episode; the value in rendered id masks.
    pub instance_id: u32,
    /// The table the object was placed on or released on.
    pub table: Table,
    mesh: MeshId,
}

/// How a table surface looks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TableLook {
    pub color: [f32; 3],
    /// Index into the table meshes: 0 plain, 1 checker, 2 wood, 3 speckle.
    pub pattern: usize,
}

/// Physics, objects, cameras and renderer of one cell.
pub struct Scene {
    pub world: PhysicsWorld,
    pub gripper: Gripper,
    pub objects: Vec<SceneObject>,
    pub lighting: Lighting,
    pub table_look: [TableLook; 2],
    /// Overhead cameras of the N-table and the B-table.
    pub cameras: [Camera; 2],
    renderer: Renderer,
    models: Vec<ObjectModel>,
    meshes: Vec<Vec<MeshId>>,
    /// Models of the universe categories this scene has spawned, built on first use.
    universe: std::collections::HashMap<u16, ObjectModel>,
    /// How universe instances get their looks ([`Scene::set_looks`]).
    looks: Looks,
    /// Meshes up to here live as long as the scene; later ones (painted universe
    /// instances) are freed by [`Scene::clear`].
    fixed_meshes: usize,
    table_meshes: Vec<MeshId>,
    /// Tray walls along x and along y.
    tray_meshes: [MeshId; 2],
    palm_mesh: MeshId,
    finger_mesh: MeshId,
    backdrop_mesh: MeshId,
    physics: PhysicsParameters,
    gripper_params: GripperParameters,
    next_id: u32,
}

/// The model of `c` among the named `models` (indexed by [`cat_index`]) and the built
/// universe ones; a universe category not built yet panics (see [`Scene::ensure_models`]).
fn model_of<'a>(models: &'a [ObjectModel], universe: &'a std::collections::HashMap<u16, ObjectModel>, c: Category) -> &'a ObjectModel {
    match c {
        Category::Universe(i) => universe.get(&i).unwrap_or_else(|| panic!("{c}: no model yet; call Scene::ensure_models first")),
        _ => &models[cat_index(c)],
    }
}

/// Index of a named category in [`Category::EVERY`].
fn cat_index(c: Category) -> usize {
    (c.coco_id() - 1) as usize
}

impl Scene {
    /// Opens the renderer and uploads every category's meshes. Costs ~0.1 s; reuse the scene.
    pub fn new(physics: PhysicsParameters, gripper: GripperParameters, image_size: u32, focal_256: f32) -> Result<Scene> {
        let mut renderer = Renderer::new()?;
        let models: Vec<ObjectModel> = Category::EVERY.iter().map(|&c| build_model(c)).collect();
        let mut meshes = Vec::new();
        for m in &models {
            meshes.push(m.variants.iter().map(|v| renderer.add_mesh(v)).collect::<Result<Vec<_>>>()?);
        }
        let table_meshes = (0..4u32).map(|p| renderer.add_mesh(&cuboid_mesh(TABLE_HALF.into(), [1.0; 3], p))).collect::<Result<Vec<_>>>()?;
        let [(_, hx), _, (_, hy), _] = tray_walls();
        let tray_meshes = [renderer.add_mesh(&cuboid_mesh(hx.into(), [1.0; 3], 0))?, renderer.add_mesh(&cuboid_mesh(hy.into(), [1.0; 3], 0))?];
        let ph = gripper.palm_half;
        let palm_mesh = renderer.add_mesh(&cuboid_mesh(ph, [0.12, 0.12, 0.13], 0))?;
        let finger_mesh = renderer.add_mesh(&cuboid_mesh(gripper.finger_half().into(), [0.35, 0.36, 0.38], 0))?;
        let backdrop_mesh = renderer.add_mesh(&cuboid_mesh([0.6, 0.01, 0.5], [0.55, 0.57, 0.6], 3))?;
        let mut world = PhysicsWorld::new(physics.clone());
        let g = Gripper::spawn(&mut world, gripper.clone(), home_pose());
        let cameras = table_cameras(image_size, focal_256, None, 0.0);
        let fixed_meshes = renderer.mesh_count();
        Ok(Scene {
            world,
            gripper: g,
            objects: Vec::new(),
            lighting: Lighting::default(),
            table_look: [TableLook { color: [0.62, 0.5, 0.38], pattern: 2 }, TableLook { color: [0.55, 0.6, 0.62], pattern: 0 }],
            cameras,
            renderer,
            models,
            meshes,
            universe: Default::default(),
            looks: Looks::default(),
            fixed_meshes,
            table_meshes,
            tray_meshes,
            palm_mesh,
            finger_mesh,
            backdrop_mesh,
            physics,
            gripper_params: gripper,
            next_id: 1,
        })
    }

    /// Name of the graphics adapter (`llvmpipe …` on a CPU).
    pub fn adapter_name(&self) -> String {
        self.renderer.adapter_name()
    }

    /// Empties the world: new physics, both tables, the gripper parked at home,
    /// and (when randomising) new light, table looks and camera jitter.
    pub fn clear(&mut self, image_size: u32, focal_256: f32, rand: &Randomization, rng: &mut ChaCha8Rng) {
        self.world = PhysicsWorld::new(self.physics.clone());
        for c in [N_TABLE, B_TABLE] {
            self.world.add_fixed_box(Point3::new(c.x, c.y, c.z - TABLE_HALF.z), TABLE_HALF);
        }
        for (pose, half) in tray_walls() {
            self.world.add_fixed_box(Point3::from(pose.translation.vector), half);
        }
        self.gripper = Gripper::spawn(&mut self.world, self.gripper_params.clone(), home_pose());
        self.objects.clear();
        self.renderer.truncate_meshes(self.fixed_meshes);
        self.next_id = 1;
        self.lighting = if rand.light { random_lighting(rng) } else { Lighting::default() };
        if rand.table {
            for look in &mut self.table_look {
                let base = [rng.random_range(0.35..0.8f32), rng.random_range(0.3..0.75f32), rng.random_range(0.25..0.7f32)];
                *look = TableLook { color: base, pattern: rng.random_range(0..4usize) };
            }
        }
        self.cameras = table_cameras(image_size, focal_256, rand.camera.then_some(&mut *rng), rand.camera_jitter_m);
    }

    /// How the universe objects spawned from now on get their looks
    /// ([`Looks::PerInstance`] unless set).
    pub fn set_looks(&mut self, looks: Looks) {
        self.looks = looks;
    }

    /// The canonical model of a category. A universe category's model exists once the
    /// scene has spawned one ([`Scene::ensure_models`]); before that this panics.
    pub fn model(&self, c: Category) -> &ObjectModel {
        model_of(&self.models, &self.universe, c)
    }

    /// Builds the models of the universe categories among `categories` that this scene
    /// has not built yet (named categories are built with the scene).
    pub fn ensure_models(&mut self, categories: &[Category]) {
        for &c in categories {
            if let Category::Universe(i) = c {
                self.universe.entry(i).or_insert_with(|| build_model(c));
            }
        }
    }

    /// Adds an object of `category` with a seeded style at `pose`, on `table`. A universe
    /// object also draws its appearance from the shared bank, painted on a mesh of its own
    /// that lives until the next [`Scene::clear`].
    pub fn spawn(&mut self, category: Category, pose: Isometry3<f32>, table: Table, rng: &mut ChaCha8Rng) -> Option<usize> {
        self.ensure_models(&[category]);
        // fields borrowed one by one, so the world and the renderer stay free to change
        let model = model_of(&self.models, &self.universe, category);
        let style = sample_style(model, rng);
        let body = self.world.add_object(&model.collision_parts, &style.scale, model.density, pose)?;
        let mesh = if let Category::Universe(i) = category {
            let mut m = model.variants[0].clone();
            self.looks.draw(i, rng).paint(&mut m, model.half_extents);
            self.renderer.add_mesh(&m).ok()?
        } else {
            self.meshes[cat_index(category)][style.variant.min(model.variants.len() - 1)]
        };
        let instance_id = self.next_id;
        self.next_id += 1;
        self.objects.push(SceneObject { body, category, style, instance_id, table, mesh });
        Some(self.objects.len() - 1)
    }

    /// Removes object `index` from the world and the list.
    pub fn remove(&mut self, index: usize) -> SceneObject {
        let o = self.objects.remove(index);
        self.world.remove_body(o.body);
        o
    }

    /// Bounding radius of a styled object (half the diagonal of its scaled AABB).
    pub fn radius(&self, o: &SceneObject) -> f32 {
        self.model(o.category).half_extents.component_mul(&o.style.scale).norm()
    }

    /// Drops `categories` over a square of side `region` centred on `table`:
    /// objects start on a jittered lattice (one bounding-sphere diameter
    /// apart, lowest layer `z0` above the top, random orientations), fall and
    /// settle. Returns the simulated settling time and whether all came to rest.
    pub fn drop_pile(&mut self, categories: &[Category], table: Table, region: f32, z0: f32, rng: &mut ChaCha8Rng) -> (f32, bool) {
        self.ensure_models(categories);
        let centre = table_centre(table);
        let spacing = categories.iter().map(|&c| self.model(c).half_extents.norm() * 2.0 * 1.12).fold(0.03f32, f32::max);
        let per_side = ((region / spacing).round() as usize).max(2);
        let per_layer = per_side * per_side;
        let mut handles = Vec::new();
        for (k, &c) in categories.iter().enumerate() {
            let layer = k / per_layer;
            let cell = k % per_layer;
            let (i, j) = (cell % per_side, cell / per_side);
            let off = (per_side as f32 - 1.0) / 2.0;
            let jitter = spacing * 0.05;
            let x = centre.x + (i as f32 - off) * spacing + rng.random_range(-jitter..jitter);
            let y = centre.y + (j as f32 - off) * spacing + rng.random_range(-jitter..jitter);
            let z = centre.z + z0 + layer as f32 * spacing + spacing / 2.0;
            let rot = random_rotation(rng);
            if let Some(i) = self.spawn(c, Isometry3::from_parts(Translation3::new(x, y, z), rot), table, rng) {
                handles.push(self.objects[i].body);
            }
        }
        self.world.settle(&handles, 0.01, 0.3, 4.0)
    }

    /// Places `categories` upright with random yaw at non-touching spots within
    /// `±half` of the centre of `table` (at least `gap` metres apart), then settles.
    pub fn scatter(&mut self, categories: &[Category], table: Table, half: f32, gap: f32, rng: &mut ChaCha8Rng) -> (f32, bool) {
        self.ensure_models(categories);
        let centre = table_centre(table);
        let mut placed: Vec<(f32, f32, f32)> = self
            .objects
            .iter()
            .filter(|o| o.table == table)
            .filter_map(|o| self.world.pose(o.body).map(|p| (p.translation.x, p.translation.y, self.radius(o))))
            .collect();
        let mut handles = Vec::new();
        for &c in categories {
            let model = self.model(c);
            let r_est = model.half_extents.xy().norm() * 1.1;
            let hz = model.half_extents.z * 1.1;
            for _ in 0..200 {
                let x = centre.x + rng.random_range(-half..half);
                let y = centre.y + rng.random_range(-half..half);
                if placed.iter().all(|&(px, py, pr)| ((px - x).powi(2) + (py - y).powi(2)).sqrt() > pr + r_est + gap) {
                    let yaw = rng.random_range(0.0..std::f32::consts::TAU);
                    let pose = Isometry3::from_parts(Translation3::new(x, y, hz + 0.003), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw));
                    if let Some(i) = self.spawn(c, pose, table, rng) {
                        handles.push(self.objects[i].body);
                        placed.push((x, y, r_est));
                    }
                    break;
                }
            }
        }
        self.world.settle(&handles, 0.01, 0.1, 2.0)
    }

    /// Indices of objects on `table`.
    pub fn on_table(&self, table: Table) -> Vec<usize> {
        (0..self.objects.len()).filter(|&i| self.objects[i].table == table).collect()
    }

    /// Indices of the N-table's objects whose centre is inside the tray: the ones the
    /// robot can reach and see. An object thrown over a wall stays on the table, out of
    /// reach and mostly out of view.
    pub fn in_tray(&self) -> Vec<usize> {
        let h = layout::TRAY_HALF;
        self.on_table(Table::N)
            .into_iter()
            .filter(|&i| {
                let p = self.world.pose(self.objects[i].body).map(|p| p.translation.vector).unwrap_or_default();
                (p.x - N_TABLE.x).abs() < h && (p.y - N_TABLE.y).abs() < h
            })
            .collect()
    }

    /// Removes objects that left their table (fell off its edge). Returns how
    /// many, and how many were found *below* the table top within its
    /// footprint (fell through: a physics bug that tests pin at zero).
    pub fn remove_fallen(&mut self) -> (usize, usize) {
        let (mut off, mut through) = (0, 0);
        let mut i = 0;
        while i < self.objects.len() {
            let o = &self.objects[i];
            let p = self.world.pose(o.body).map(|p| p.translation.vector).unwrap_or_default();
            let c = table_centre(o.table);
            let inside = (p.x - c.x).abs() < TABLE_HALF.x && (p.y - c.y).abs() < TABLE_HALF.y;
            if inside && p.z < c.z - 0.005 {
                through += 1;
            }
            if !inside || p.z < c.z - 0.005 {
                off += 1;
                self.remove(i);
            } else {
                i += 1;
            }
        }
        (off, through)
    }

    /// Draw list of the objects on `table` and the table itself.
    fn table_instances(&self, table: Table) -> Vec<DrawInstance> {
        let t = table as usize;
        let c = table_centre(table);
        let look = self.table_look[t];
        let mut v = vec![DrawInstance {
            mesh: self.table_meshes[look.pattern],
            pose: Isometry3::translation(c.x, c.y, c.z - TABLE_HALF.z),
            scale: Vector3::new(1.0, 1.0, 1.0),
            instance_id: TABLE_IDS[t],
            tint: look.color,
        }];
        if table == Table::N {
            for (k, (pose, _)) in tray_walls().into_iter().enumerate() {
                let tint = look.color.map(|c| c * 0.7);
                v.push(DrawInstance { mesh: self.tray_meshes[k / 2], pose, scale: Vector3::new(1.0, 1.0, 1.0), instance_id: TABLE_IDS[0], tint });
            }
        }
        for o in self.objects.iter().filter(|o| o.table == table) {
            if let Some(pose) = self.world.pose(o.body) {
                v.push(self.object_instance(o, pose));
            }
        }
        v
    }

    fn object_instance(&self, o: &SceneObject, pose: Isometry3<f32>) -> DrawInstance {
        DrawInstance { mesh: o.mesh, pose, scale: o.style.scale, instance_id: o.instance_id, tint: o.style.tint }
    }

    /// Renders `table` from its overhead camera: RGB, metric depth and instance ids.
    pub fn render_table(&mut self, table: Table) -> Result<Frame> {
        let cam = self.cameras[table as usize];
        self.render_table_from(table, &cam)
    }

    /// Renders `table` and its objects from any `camera` (one pass: RGB, depth, ids).
    pub fn render_table_from(&mut self, table: Table, camera: &Camera) -> Result<Frame> {
        let inst = self.table_instances(table);
        self.renderer.render(camera, &self.lighting, &inst)
    }

    /// Renders the gripper at `tcp` with finger gap `opening`, holding object
    /// `held` at `object_pose`, from `camera` (the observe station, with the backdrop).
    pub fn render_hand(&mut self, camera: &Camera, tcp: Isometry3<f32>, opening: f32, held: Option<(usize, Isometry3<f32>)>) -> Result<Frame> {
        let p = &self.gripper_params;
        let one = Vector3::new(1.0, 1.0, 1.0);
        let mut inst = vec![
            DrawInstance { mesh: self.palm_mesh, pose: tcp * Translation3::from(p.palm_center().coords), scale: one, instance_id: GRIPPER_ID, tint: [1.0; 3] },
            DrawInstance {
                mesh: self.backdrop_mesh,
                pose: Isometry3::translation(layout::OBSERVE_TCP.x, layout::OBSERVE_TCP.y + 0.3, layout::OBSERVE_TCP.z),
                scale: one,
                instance_id: BACKDROP_ID,
                tint: [1.0; 3],
            },
        ];
        for i in 0..2 {
            let pose = tcp * Translation3::from(p.finger_center(i, opening).coords);
            inst.push(DrawInstance { mesh: self.finger_mesh, pose, scale: one, instance_id: GRIPPER_ID + 1 + i as u32, tint: [1.0; 3] });
        }
        if let Some((i, pose)) = held {
            inst.push(self.object_instance(&self.objects[i], pose));
        }
        self.renderer.render(camera, &self.lighting, &inst)
    }

    /// World-frame points of the scaled collision hull of object `i` at its
    /// current pose (vertices of its convex parts).
    pub fn hull_points_world(&self, i: usize) -> Vec<Point3<f32>> {
        let o = &self.objects[i];
        let pose = self.world.pose(o.body).unwrap_or_else(Isometry3::identity);
        let s = o.style.scale;
        self.model(o.category).collision_parts.iter().flatten().map(|p| pose * Point3::new(p.x * s.x, p.y * s.y, p.z * s.z)).collect()
    }

    /// Parks the gripper at home, open.
    pub fn park_gripper(&mut self) {
        let max = self.gripper_params.max_opening;
        self.gripper.teleport(&mut self.world, home_pose(), max);
    }
}

/// Centre of a table's top.
pub fn table_centre(table: Table) -> Point3<f32> {
    match table {
        Table::N => N_TABLE,
        Table::B => B_TABLE,
    }
}

/// Poses and half extents of the four tray walls on the N-table (two along x, two along y).
fn tray_walls() -> [(Isometry3<f32>, Vector3<f32>); 4] {
    let (h, t, hz) = (layout::TRAY_HALF, layout::TRAY_WALL_HALF_THICKNESS, layout::TRAY_WALL_HEIGHT / 2.0);
    let c = N_TABLE;
    let along_x = Vector3::new(h + 2.0 * t, t, hz);
    let along_y = Vector3::new(t, h + 2.0 * t, hz);
    [
        (Isometry3::translation(c.x, c.y - h - t, c.z + hz), along_x),
        (Isometry3::translation(c.x, c.y + h + t, c.z + hz), along_x),
        (Isometry3::translation(c.x - h - t, c.y, c.z + hz), along_y),
        (Isometry3::translation(c.x + h + t, c.y, c.z + hz), along_y),
    ]
}

fn home_pose() -> Isometry3<f32> {
    Isometry3::from_parts(Translation3::from(HOME_TCP.coords), super::action::top_down_rotation(0.0))
}

/// Overhead cameras of both tables, optionally jittered.
fn table_cameras(size: u32, focal_256: f32, rng: Option<&mut ChaCha8Rng>, jitter: f32) -> [Camera; 2] {
    let k = Intrinsics::centered(size, size, focal_256 * size as f32 / 256.0, 0.02, layout::TABLE_CAMERA_FAR);
    let mut offsets = [(Vector3::zeros(), Vector3::zeros()); 2];
    if let Some(rng) = rng {
        let tilt = (1.5f32).to_radians().tan() * layout::CAMERA_HEIGHT;
        for o in &mut offsets {
            let mut r = |a: f32| rng.random_range(-a..=a.max(1e-9));
            o.0 = Vector3::new(r(jitter), r(jitter), r(jitter));
            o.1 = Vector3::new(r(tilt), r(tilt), 0.0);
        }
    }
    let cam = |c: Point3<f32>, (de, dt): (Vector3<f32>, Vector3<f32>)| {
        Camera::look_at(k, c + Vector3::new(0.0, 0.0, layout::CAMERA_HEIGHT) + de, c + dt, Vector3::y())
    };
    [cam(N_TABLE, offsets[0]), cam(B_TABLE, offsets[1])]
}

fn random_lighting(rng: &mut ChaCha8Rng) -> Lighting {
    let az = rng.random_range(0.0..std::f32::consts::TAU);
    let el = rng.random_range(45.0f32..85.0).to_radians();
    let direction = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
    let i = rng.random_range(0.75..1.0f32);
    let warm = rng.random_range(-0.06..0.06f32);
    Lighting { direction, color: [i * (1.0 + warm), i, i * (1.0 - warm)], ambient: [rng.random_range(0.25..0.4f32); 3], background: [0.2, 0.2, 0.22] }
}

/// A uniformly random rotation.
pub fn random_rotation(rng: &mut ChaCha8Rng) -> UnitQuaternion<f32> {
    loop {
        let q = nalgebra::Quaternion::new(
            rng.random_range(-1.0..1.0f32),
            rng.random_range(-1.0..1.0f32),
            rng.random_range(-1.0..1.0f32),
            rng.random_range(-1.0..1.0f32),
        );
        let n = q.norm();
        if n > 0.1 && n <= 1.0 {
            return UnitQuaternion::from_quaternion(q);
        }
    }
}
