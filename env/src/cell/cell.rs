//! [`Cell`]: the GOR environment with `reset` and `step`.

use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::action::{top_down_rotation, GorAction};
use super::cloud::{back_project, sample_fixed, CloudFrame};
use super::config::CellConfig;
use super::labels::{free_spot, one_shot_box, pick_box};
use super::layout::{self, ReachEnvelope, Table, B_TABLE, N_TABLE};
use super::outcome::{GorRecord, Observation, ResetInfo, StepInfo, StepOutcome};
use super::scene::{table_centre, Scene};
use super::truth::GroundTruth;
use crate::error::{EnvError, Result};
use crate::image::{DepthImage, RgbImage};
use crate::objects::Category;
use crate::render::{Camera, Frame, Intrinsics};

/// Options of [`Cell::reset`].
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ResetOptions {
    /// Category of the N-table pile; `None` draws one of `config.categories` from the seed.
    pub category: Option<Category>,
    /// Exact pile size; `None` draws one from the configured range.
    pub pile_size: Option<usize>,
}

struct Episode {
    category: Category,
    steps: u32,
    terminated: bool,
    n_frame: Frame,
    b_frame: Frame,
    /// Ground truth of the last MOA image (evaluation only).
    moa_truth: Option<GroundTruth>,
}

/// The grasp height of a top-down grasp at `(x, y)` on the N-table, from the robot's own
/// depth image: 1.5 cm below the highest surface within 1.5 cm of `(x, y)`, at least
/// 1.4 cm above the table, at most the envelope's `z_max`. What [`Cell::top_down_action`]
/// uses; exposed for policies that propose `(x, y, yaw, width)` only.
pub fn top_down_height(depth: &DepthImage, cam: &Camera, envelope: &ReachEnvelope, x: f32, y: f32) -> f32 {
    let mut top = N_TABLE.z;
    if let Some((uv, _)) = cam.project(&Point3::new(x, y, N_TABLE.z)) {
        let r = (0.015 * cam.intrinsics.fx / layout::CAMERA_HEIGHT).ceil() as i64;
        for dy in -r..=r {
            for dx in -r..=r {
                let (u, v) = (uv.x as i64 + dx, uv.y as i64 + dy);
                if u < 0 || v < 0 || u >= depth.width as i64 || v >= depth.height as i64 {
                    continue;
                }
                let z = depth.get(u as u32, v as u32);
                if z > 0.0 {
                    let p = cam.unproject_world(u as f32, v as f32, z);
                    if (p.x - x).hypot(p.y - y) <= 0.015 {
                        top = top.max(p.z);
                    }
                }
            }
        }
    }
    (top - 0.015).max(N_TABLE.z + 0.014).min(N_TABLE.z + envelope.z_max)
}

/// The simulated robot cell.
///
/// ```no_run
/// use odip_env::{Cell, CellConfig, ResetOptions};
/// let mut cell = Cell::new(CellConfig::default())?;
/// let (obs, _) = cell.reset(7, &ResetOptions::default())?;
/// # Ok::<(), odip_env::EnvError>(())
/// ```
pub struct Cell {
    config: CellConfig,
    envelope: ReachEnvelope,
    scene: Scene,
    rng: ChaCha8Rng,
    episode: Option<Episode>,
}

impl Cell {
    /// Validates `config` and opens the renderer (about 0.1 s; reuse the cell).
    pub fn new(config: CellConfig) -> Result<Cell> {
        config.validate()?;
        let scene = Scene::new(config.physics.clone(), config.gripper.clone(), config.image_size, config.focal_256)?;
        Ok(Cell { config, envelope: ReachEnvelope::default(), scene, rng: ChaCha8Rng::seed_from_u64(0), episode: None })
    }

    pub fn config(&self) -> &CellConfig {
        &self.config
    }

    /// The reach envelope actions are checked against.
    pub fn envelope(&self) -> &ReachEnvelope {
        &self.envelope
    }

    /// The scene, for inspection (poses, cameras). Reading object poses from
    /// it is privileged: policies must not.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Starts an episode: a new N-table pile dropped and settled, a new
    /// B-table scatter, new randomisation, all from `seed`.
    pub fn reset(&mut self, seed: u64, options: &ResetOptions) -> Result<(Observation, ResetInfo)> {
        if let Some(c) = options.category {
            if !c.is_novel() && !self.config.categories.contains(&c) {
                return Err(EnvError::invalid("options.category", c.name(), "must be a novel category or one of config.categories"));
            }
        }
        if let Some(n) = options.pile_size {
            if n == 0 || n > 30 {
                return Err(EnvError::invalid("options.pile_size", n, "must be within 1..=30"));
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let category = options.category.unwrap_or_else(|| self.config.categories[rng.random_range(0..self.config.categories.len())]);
        let (lo, hi) = self.config.pile_size.unwrap_or_else(|| category.dense_pile_range());
        let n = options.pile_size.unwrap_or_else(|| rng.random_range(lo..=hi));
        let mut pile = vec![category; n];
        for &other in &Category::NOVEL {
            if other != category && self.config.distractors > 0 {
                let k = rng.random_range(0..=self.config.distractors);
                pile.extend(std::iter::repeat_n(other, k));
            }
        }
        let (blo, bhi) = self.config.base_objects;
        let nb = rng.random_range(blo..=bhi);
        let base: Vec<Category> = (0..nb).map(|_| Category::BASE[rng.random_range(0..Category::BASE.len())]).collect();

        let cfg = &self.config;
        self.scene.clear(cfg.image_size, cfg.focal_256, &cfg.randomization, &mut rng);
        let (settle_time, settled) = self.scene.drop_pile(&pile, Table::N, layout::PILE_REGION, 0.02, &mut rng);
        self.scene.scatter(&base, Table::B, layout::B_REGION_HALF, 0.02, &mut rng);
        let (fell_off, fell_through) = self.scene.remove_fallen();
        let n_frame = self.scene.render_table(Table::N)?;
        let b_frame = self.scene.render_table(Table::B)?;
        self.rng = rng;
        self.episode = Some(Episode { category, steps: 0, terminated: false, n_frame, b_frame, moa_truth: None });
        let info = ResetInfo {
            seed,
            category: Some(category),
            pile_size: self.scene.on_table(Table::N).len(),
            base_objects: self.scene.on_table(Table::B).len(),
            settle_time_s: settle_time,
            settled,
            fell_off,
            fell_through,
        };
        Ok((self.observe(), info))
    }

    /// Runs one Grasp–Observe–Release. An invalid action, or a call outside
    /// an episode, returns an error and changes nothing.
    pub fn step(&mut self, action: &GorAction) -> Result<StepOutcome> {
        let Some(ep) = self.episode.as_ref() else {
            return Err(EnvError::State("step called before reset".into()));
        };
        if ep.terminated {
            return Err(EnvError::State("the episode has terminated (the tray is empty); call reset".into()));
        }
        let rot = action.validate(&self.envelope, self.config.gripper.max_opening)?;
        let t0 = self.scene.world.time;
        let udo = self.episode.as_ref().map(|e| e.n_frame.clone()).expect("episode checked above");
        let mut info = StepInfo::default();

        // grasp
        let grasped = self.grasp(action, rot);
        info.finger_gap = grasped.finger_gap;
        let held_id = grasped.held.map(|i| self.scene.objects[i].instance_id);
        let mut record = None;
        if let Some(index) = grasped.held {
            info.grasp_success = true;
            info.reward_terms.grasp = 1.0;
            info.grasped_category = Some(self.scene.objects[index].category);
            let tcp = self.scene.gripper.tcp(&self.scene.world);
            let obj = self.scene.world.pose(self.scene.objects[index].body).unwrap_or(tcp);
            let rel = tcp.inverse() * obj;
            let opening = self.scene.gripper.opening(&self.scene.world);
            // observe
            let supports = self.observe_views(index, rel, opening)?;
            // release
            let released = self.release(action, rot, index, rel, opening, &udo, supports)?;
            info.reward_terms.release = released.on_table as u8 as f32;
            info.one_shot_iou = released.one_shot_iou;
            if released.record.is_some() {
                info.reward_terms.label = 1.0;
            }
            record = released.record;
        } else {
            self.open_after_miss();
        }
        self.scene.park_gripper();
        let n_handles: Vec<_> = self.scene.on_table(Table::N).iter().map(|&i| self.scene.objects[i].body).collect();
        let settle = self.config.motion.settle_n;
        self.scene.world.settle(&n_handles, settle.speed, settle.min_s, settle.max_s);
        let (off, through) = self.scene.remove_fallen();
        info.fell_off += off;
        info.fell_through += through;
        let n_frame = self.scene.render_table(Table::N)?;
        if let Some(r) = record.as_mut() {
            r.pick_box = pick_box(&r.udo_depth, &frame_depth(&n_frame), &self.scene.cameras[0], action.point());
            // evaluation only: against the grasped object's pixels in the UDO image
            if let (Some(b), Some(t)) = (r.pick_box, held_id.and_then(|id| udo.instance_box(id))) {
                info.pick_box_iou = Some(b.iou(&t));
            }
        }
        let ep = self.episode.as_mut().expect("episode checked above");
        ep.n_frame = n_frame;
        ep.steps += 1;
        info.step = ep.steps;
        info.objects_left = self.scene.in_tray().len();
        info.objects_out_of_tray = self.scene.on_table(Table::N).len() - info.objects_left;
        ep.terminated = info.objects_left == 0;
        let terminated = ep.terminated;
        let truncated = self.config.max_steps.is_some_and(|m| ep.steps >= m) && !terminated;
        info.sim_time_s = (self.scene.world.time - t0) as f32;
        let t = info.reward_terms;
        Ok(StepOutcome { observation: self.observe(), reward: t.grasp * t.release * t.label, terminated, truncated, record, info })
    }

    /// A top-down GOR action at `(x, y)` with the closing axis at `yaw`, its
    /// height chosen from the robot's own N-table depth image: 1.5 cm below
    /// the highest surface within 1.5 cm of `(x, y)`, at least 1.4 cm above
    /// the table. For action modes that leave z to the cell.
    pub fn top_down_action(&self, x: f32, y: f32, yaw: f32, width: f32) -> Result<GorAction> {
        for (f, v) in [("action.x", x), ("action.y", y), ("action.yaw", yaw), ("action.width", width)] {
            crate::error::ensure_finite(f, v)?;
        }
        let ep = self.episode.as_ref().ok_or_else(|| EnvError::State("no episode: call reset first".into()))?;
        let f = &ep.n_frame;
        let depth = DepthImage { width: f.width, height: f.height, data: f.depth.clone() };
        let z = top_down_height(&depth, &self.scene.cameras[0], &self.envelope, x, y);
        Ok(GorAction::top_down(x, y, z, yaw, width))
    }

    /// Privileged ground truth of the current image of `table` — for
    /// evaluation and dataset annotation only, never for a policy.
    pub fn privileged_ground_truth(&self, table: Table) -> Result<GroundTruth> {
        let ep = self.episode.as_ref().ok_or_else(|| EnvError::State("no episode: call reset first".into()))?;
        let frame = match table {
            Table::N => &ep.n_frame,
            Table::B => &ep.b_frame,
        };
        Ok(GroundTruth::from_frame(&self.scene, table, frame, &self.scene.cameras[table as usize]))
    }

    /// Privileged ground truth of the MOA image of the last completed release
    /// (the released object included, even when `clear_released` has since
    /// removed it) — for evaluation only.
    pub fn privileged_moa_truth(&self) -> Option<&GroundTruth> {
        self.episode.as_ref()?.moa_truth.as_ref()
    }

    /// The category of the current episode's pile (the robot's task).
    pub fn category(&self) -> Option<Category> {
        self.episode.as_ref().map(|e| e.category)
    }

    /// A composed view for humans: N-table | B-table side by side.
    pub fn render_composite(&self) -> Option<RgbImage> {
        let ep = self.episode.as_ref()?;
        let (a, b) = (frame_rgb(&ep.n_frame), frame_rgb(&ep.b_frame));
        let mut out = RgbImage::filled(a.width + b.width + 4, a.height.max(b.height), [255; 3]);
        out.blit(&a, 0, 0);
        out.blit(&b, a.width + 4, 0);
        Some(out)
    }

    fn observe(&mut self) -> Observation {
        let ep = self.episode.as_ref().expect("observe is called inside an episode");
        let udo_depth = frame_depth(&ep.n_frame);
        let cam = self.scene.cameras[0];
        let half = self.envelope.xy_half;
        let pts: Vec<Point3<f32>> = back_project(&udo_depth, &cam, CloudFrame::World)
            .into_iter()
            .filter(|p| (p.x - N_TABLE.x).abs() <= half && (p.y - N_TABLE.y).abs() <= half && p.z > N_TABLE.z - layout::CLOUD_FLOOR_MARGIN)
            .collect();
        let cloud = sample_fixed(&pts, self.config.cloud_points, &mut self.rng).into_iter().map(|p| p.coords.into()).collect();
        Observation {
            udo_rgb: frame_rgb(&ep.n_frame),
            udo_depth,
            cloud,
            moa_rgb: frame_rgb(&ep.b_frame),
            moa_depth: frame_depth(&ep.b_frame),
            n_camera: cam,
            b_camera: self.scene.cameras[1],
        }
    }

    /// The grasp phase: approach, close, lift, hold ([`Motion`](super::Motion)). Returns
    /// the object held after the lift, if any, and the finger gap.
    fn grasp(&mut self, action: &GorAction, rot: UnitQuaternion<f32>) -> Grasped {
        let dt = self.config.physics.dt;
        let m = self.config.motion;
        let scene = &mut self.scene;
        let grasp = Isometry3::from_parts(Translation3::from(action.point().coords), rot);
        let approach = rot * Vector3::z();
        let pre = Translation3::from(-approach * m.approach_distance) * grasp;
        let g = &scene.gripper;
        g.teleport(&mut scene.world, pre, action.width);
        let lerp = |a: &Isometry3<f32>, b: &Isometry3<f32>, t: f32| a.lerp_slerp(b, t);
        let lifted = Translation3::new(0.0, 0.0, m.lift_height) * grasp;
        // (seconds, from, to, finger command at the start): approach, close, lift, hold
        let phases =
            [(m.approach_s, pre, grasp, None), (m.close_s, grasp, grasp, Some(0.0)), (m.lift_s, grasp, lifted, None), (m.hold_s, lifted, lifted, None)];
        for (duration, from, to, close) in phases {
            if let Some(w) = close {
                g.command_opening(&mut scene.world, w);
            }
            let n = (duration / dt).ceil() as usize;
            for k in 1..=n {
                let t = k as f32 / n as f32;
                let s = t * t * (3.0 - 2.0 * t);
                g.drive_to(&mut scene.world, lerp(&from, &to, s));
                g.wake_touched(&mut scene.world);
                scene.world.step();
            }
        }
        let finger_gap = g.opening(&scene.world);
        let held = (|| {
            let body = g.held_body(&scene.world)?;
            let index = scene.objects.iter().position(|o| o.body == body && o.table == Table::N)?;
            let z = scene.world.pose(body)?.translation.z;
            (z > N_TABLE.z + m.held_min_height).then_some(index)
        })();
        Grasped { held, finger_gap }
    }

    /// After a grasp that holds nothing: the hand opens in place.
    fn open_after_miss(&mut self) {
        let max = self.config.gripper.max_opening;
        self.scene.gripper.command_opening(&mut self.scene.world, max);
        for _ in 0..(self.config.motion.miss_open_s / self.config.physics.dt) as usize {
            self.scene.world.step();
        }
    }

    /// Renders the `k` support views of held object `index` at wrist rotations
    /// spread over 45°–225°, each framed on the held object
    /// ([`support_camera`](Self::support_camera)).
    fn observe_views(&mut self, index: usize, rel: Isometry3<f32>, opening: f32) -> Result<Vec<RgbImage>> {
        let k = self.config.support_views;
        let s = self.config.support_size;
        let mut out = Vec::with_capacity(k);
        for i in 0..k {
            let deg = if k == 1 { 45.0 } else { 45.0 + 180.0 * i as f32 / (k - 1) as f32 };
            let tcp = Isometry3::from_parts(Translation3::from(layout::OBSERVE_TCP.coords), top_down_rotation(deg.to_radians()));
            let view = self.support_camera(index, tcp, rel, opening)?;
            let frame = self.scene.render_hand(&view, tcp, opening, Some((index, tcp * rel)))?;
            out.push(frame_rgb(&frame).resized(s, s));
        }
        Ok(out)
    }

    /// The camera of one support view of held object `index`, the hand at `tcp`: the
    /// object's window in the search region ([`search_window`](Self::search_window)),
    /// with [`SUPPORT_MARGIN`]; the hand region where the window is under
    /// [`MIN_WINDOW_PX`] (the object hidden behind the fingers) or empty.
    fn support_camera(&mut self, index: usize, tcp: Isometry3<f32>, rel: Isometry3<f32>, opening: f32) -> Result<Camera> {
        let (search, window) = self.search_window(index, tcp, rel, opening, SEARCH_RADII)?;
        match window.filter(|w| (w[2] - w[0]).max(w[3] - w[1]) >= MIN_WINDOW_PX) {
            Some(window) => Ok(zoomed(&search, window, SUPPORT_MARGIN, self.config.support_size)),
            None => hand_crop(&observe_camera(), hand_centre(tcp), layout::HAND_REGION_RADIUS),
        }
    }

    /// The close-up camera cropped to `radii` × the hand region around the hand at
    /// `tcp`, and the held object's pixel window in it ([`object_window`]): the view
    /// shows nothing but the hand, the held object and the backdrop.
    fn search_window(&mut self, index: usize, tcp: Isometry3<f32>, rel: Isometry3<f32>, opening: f32, radii: f32) -> Result<(Camera, Option<[u32; 4]>)> {
        let search = hand_crop(&observe_camera(), hand_centre(tcp), radii * layout::HAND_REGION_RADIUS)?;
        let with_object = self.scene.render_hand(&search, tcp, opening, Some((index, tcp * rel)))?;
        let bare = self.scene.render_hand(&search, tcp, opening, None)?;
        Ok((search, object_window(&with_object, &bare)))
    }

    /// The release phase: carries the held object to the B-table, releases it, lets it
    /// settle, takes the MOA image and derives the one-shot box; the GOR's record when
    /// the object rests on the B-table and the box was found.
    #[allow(clippy::too_many_arguments)]
    fn release(
        &mut self,
        action: &GorAction,
        rot: UnitQuaternion<f32>,
        index: usize,
        rel: Isometry3<f32>,
        opening: f32,
        udo: &Frame,
        supports: Vec<RgbImage>,
    ) -> Result<Released> {
        let dt = self.config.physics.dt;
        let m = self.config.motion;
        let ep = self.episode.as_ref().expect("release runs inside an episode");
        let before = frame_depth(&ep.b_frame);
        let category = ep.category;
        let b_cam = self.scene.cameras[1];
        let spot = match action.release_point() {
            Some(p) => p,
            None => free_spot(&before, &b_cam, Point2::new(B_TABLE.x, B_TABLE.y), self.envelope.release_half, B_TABLE.z, &mut self.rng),
        };
        // lowest point of the held object and of the fingertips with the TCP at (spot, 0)
        let probe = Isometry3::from_parts(Translation3::new(spot.x, spot.y, 0.0), rot);
        let hull = self.scene.hull_points_world(index);
        let obj_now = self.scene.world.pose(self.scene.objects[index].body).unwrap_or_else(Isometry3::identity);
        let to_local = obj_now.inverse();
        let min_obj = hull.iter().map(|p| (probe * rel * (to_local * p)).z).fold(f32::MAX, f32::min);
        let gp = &self.config.gripper;
        let min_tip = (probe * Point3::new(0.0, 0.0, gp.tip_beyond_tcp)).z;
        let lift = (B_TABLE.z + m.release_object_clearance - min_obj).max(B_TABLE.z + m.release_tip_clearance - min_tip);
        let tcp = Translation3::new(0.0, 0.0, lift) * probe;
        let scene = &mut self.scene;
        scene.gripper.teleport(&mut scene.world, tcp, opening);
        let body = scene.objects[index].body;
        if let Some(b) = scene.world.bodies.get_mut(body) {
            b.set_position(tcp * rel, true);
            b.set_linvel(Vector3::zeros(), true);
            b.set_angvel(Vector3::zeros(), true);
        }
        scene.objects[index].table = Table::B;
        let max = gp.max_opening;
        scene.gripper.command_opening(&mut scene.world, max);
        let up = Translation3::new(0.0, 0.0, m.retreat_height) * tcp;
        for (duration, from, to) in [(m.release_open_s, tcp, tcp), (m.retreat_s, tcp, up)] {
            let n = (duration / dt).ceil() as usize;
            for k in 1..=n {
                scene.gripper.drive_to(&mut scene.world, from.lerp_slerp(&to, k as f32 / n as f32));
                scene.world.step();
            }
        }
        scene.park_gripper();
        let b_handles: Vec<_> = scene.on_table(Table::B).iter().map(|&i| scene.objects[i].body).collect();
        scene.world.settle(&b_handles, m.settle_b.speed, m.settle_b.min_s, m.settle_b.max_s);
        let released_id = scene.objects[index].instance_id;
        let on_table = scene.world.pose(body).is_some_and(|p| {
            let c = table_centre(Table::B);
            (p.translation.x - c.x).abs() < layout::TABLE_HALF.x && (p.translation.y - c.y).abs() < layout::TABLE_HALF.y && p.translation.z > c.z
        });
        let moa = scene.render_table(Table::B)?;
        let moa_depth = frame_depth(&moa);
        let release_point = Point3::new(spot.x, spot.y, B_TABLE.z);
        let label = one_shot_box(&before, &moa_depth, &b_cam, release_point);
        let truth = GroundTruth::from_frame(scene, Table::B, &moa, &b_cam);
        // evaluation only: against the released object's pixels in the MOA image
        let one_shot_iou = match (label, truth.instance(released_id).and_then(|t| t.tight_box)) {
            (Some(b), Some(t)) => Some(b.iou(&t)),
            _ => None,
        };
        let next_b = if self.config.clear_released {
            if let Some(i) = scene.objects.iter().position(|o| o.instance_id == released_id) {
                scene.remove(i);
            }
            scene.render_table(Table::B)?
        } else {
            moa.clone()
        };
        let ep = self.episode.as_mut().expect("release runs inside an episode");
        ep.b_frame = next_b;
        ep.moa_truth = Some(truth);
        let record = label.filter(|_| on_table).map(|one_shot_box| GorRecord {
            category,
            udo_rgb: frame_rgb(udo),
            udo_depth: frame_depth(udo),
            supports,
            moa_rgb: frame_rgb(&moa),
            moa_depth,
            one_shot_box,
            release_point: release_point.coords.into(),
            pick_box: None,
        });
        Ok(Released { on_table, one_shot_iou, record })
    }
}

/// What the grasp phase did.
struct Grasped {
    /// The index of the object held after the lift, if any.
    held: Option<usize>,
    /// Finger gap after the lift, metres.
    finger_gap: f32,
}

/// What the release phase did.
struct Released {
    /// The object came to rest on the B-table.
    on_table: bool,
    /// IoU of the one-shot box with the released object's true box (evaluation only).
    one_shot_iou: Option<f32>,
    /// The GOR's data, when the object rests on the B-table and its box was found.
    record: Option<GorRecord>,
}

/// A camera whose image is the square of `cam`'s image plane around the projection
/// of the sphere (`centre`, `radius`): what the robot knows of where its hand is, with
/// no mask involved. The square may reach past `cam`'s own width and height (the
/// search region, twice the hand region's radius, is about 276 px of the 256² close-up):
/// the close-up is a pinhole camera rendered on demand, not a fixed sensor.
fn hand_crop(cam: &Camera, centre: Point3<f32>, radius: f32) -> Result<Camera> {
    let (uv, z) = cam.project(&centre).ok_or_else(|| EnvError::Render("hand is behind the observe camera".into()))?;
    let k = cam.intrinsics;
    let side = (2.0 * radius * k.fx / z).ceil().max(8.0);
    let (x0, y0) = ((uv.x - side / 2.0).floor(), (uv.y - side / 2.0).floor());
    let intrinsics = Intrinsics { width: side as u32, height: side as u32, cx: k.cx - x0, cy: k.cy - y0, ..k };
    Ok(Camera { intrinsics, world_from_camera: cam.world_from_camera })
}

/// The 256² close-up camera at the observe station.
fn observe_camera() -> Camera {
    let intr = Intrinsics::centered(256, 256, layout::OBSERVE_FOCAL_256, 0.02, 2.0);
    Camera::look_at(intr, layout::OBSERVE_CAMERA, layout::OBSERVE_TCP, Vector3::z())
}

/// The centre of the hand region of a hand at `tcp`.
fn hand_centre(tcp: Isometry3<f32>) -> Point3<f32> {
    tcp * Point3::new(0.0, 0.0, layout::HAND_REGION_OFFSET)
}

/// The held object is looked for within this many times the hand region's radius
/// (2 × 7.5 cm): a held box or bottle reaches past the region itself.
const SEARCH_RADII: f32 = 2.0;

/// How [`Cell`] frames its support views, as run databases record it: the held object,
/// found by depth within [`SEARCH_RADII`] × the hand region's radius, on a square of
/// [`SUPPORT_MARGIN`] × its larger side, the hand region under a [`MIN_WINDOW_PX`]
/// window. A new rule gets a new name (a test builds it from the constants).
pub const SUPPORT_VIEW: &str = "object-window-2r-1.2-min6px";

/// A support view's side over the held object's larger side: the margin of the
/// detector's support crops of annotated boxes (`crop_support`, 1.2).
const SUPPORT_MARGIN: f32 = 1.2;

/// The smallest object window (its larger side, pixels of the search view) a support
/// is framed on; below it the object is mostly hidden and the hand region is shown.
const MIN_WINDOW_PX: u32 = 6;

/// The pixel box `[x0, y0, x1, y1)` of the held object in a hand view: where the view
/// with the object is nearer than the same view rendered with the hand alone (the
/// robot's model of its own gripper and of the backdrop), by depth only. `None` when no
/// pixel differs (the object hidden behind the fingers).
fn object_window(with_object: &Frame, hand_only: &Frame) -> Option<[u32; 4]> {
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for v in 0..with_object.height {
        for u in 0..with_object.width {
            let i = with_object.index(u, v);
            let (d, d0) = (with_object.depth[i], hand_only.depth[i]);
            if d > 0.0 && (d0 == 0.0 || d < d0 - 0.002) {
                (x0, y0, x1, y1) = (x0.min(u), y0.min(v), x1.max(u + 1), y1.max(v + 1));
            }
        }
    }
    (x1 > x0).then_some([x0, y0, x1, y1])
}

/// A `size`² camera whose image is the square of side `margin` × the larger side of
/// `window` (pixels of `cam`, at least 8), centred on it, rendered at full resolution.
fn zoomed(cam: &Camera, window: [u32; 4], margin: f32, size: u32) -> Camera {
    let [x0, y0, x1, y1] = window.map(|x| x as f32);
    let side = (margin * (x1 - x0).max(y1 - y0)).max(8.0);
    let (ox, oy) = ((x0 + x1 - side) / 2.0, (y0 + y1 - side) / 2.0);
    let k = cam.intrinsics;
    let z = size as f32 / side;
    let intrinsics = Intrinsics { width: size, height: size, fx: k.fx * z, fy: k.fy * z, cx: (k.cx - ox) * z, cy: (k.cy - oy) * z, ..k };
    Camera { intrinsics, world_from_camera: cam.world_from_camera }
}

pub(crate) fn frame_rgb(f: &Frame) -> RgbImage {
    RgbImage { width: f.width, height: f.height, data: f.rgb.clone() }
}

pub(crate) fn frame_depth(f: &Frame) -> DepthImage {
    DepthImage { width: f.width, height: f.height, data: f.depth.clone() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point2;

    fn frame(w: u32, h: u32, depth: impl Fn(u32, u32) -> f32) -> Frame {
        let depth = (0..h).flat_map(|v| (0..w).map(move |u| (u, v))).map(|(u, v)| depth(u, v)).collect();
        Frame { width: w, height: h, rgb: vec![0; (w * h * 3) as usize], depth, ids: vec![0; (w * h) as usize] }
    }

    /// A window that reaches the edge of its view: the object is cut off there.
    fn touches_edge(w: [u32; 4], cam: &Camera) -> bool {
        w[0] == 0 || w[1] == 0 || w[2] >= cam.intrinsics.width || w[3] >= cam.intrinsics.height
    }

    /// Moves object `i` of the cell to rest on the N-table at `(x, y)`.
    fn put_on_table(cell: &mut Cell, i: usize, x: f32, y: f32) {
        let h = cell.scene.objects[i].body;
        let body = cell.scene.world.bodies.get_mut(h).unwrap();
        body.set_position(Isometry3::translation(x, y, 0.04), true);
        body.set_linvel(Vector3::zeros(), true);
        body.set_angvel(Vector3::zeros(), true);
    }

    #[test]
    fn objects_thrown_out_of_the_tray_do_not_keep_an_episode_going() {
        let cfg = CellConfig { image_size: 64, support_views: 1, support_size: 32, pile_size: Some((2, 2)), base_objects: (0, 0), ..Default::default() };
        let mut cell = Cell::new(cfg).unwrap();
        cell.reset(3, &ResetOptions { category: Some(Category::Cube), pile_size: None }).unwrap();
        // a grasp at an empty corner of the tray: a miss that leaves the pile as it is
        let miss = cell.top_down_action(0.14, -0.14, 0.0, 0.08).unwrap();
        // one cube beyond a wall, on the table (out of reach and out of view)
        put_on_table(&mut cell, 0, 0.0, 0.24);
        let out = cell.step(&miss).unwrap();
        assert!(!out.info.grasp_success);
        assert_eq!((out.info.objects_left, out.info.objects_out_of_tray, out.info.fell_off), (1, 1, 0));
        assert!(!out.terminated);
        // the other one too: the tray is empty, the episode ends
        put_on_table(&mut cell, 1, -0.24, 0.1);
        let out = cell.step(&miss).unwrap();
        assert_eq!((out.info.objects_left, out.info.objects_out_of_tray), (0, 2));
        assert!(out.terminated);
        assert!(matches!(cell.step(&miss), Err(EnvError::State(_))));
    }

    #[test]
    fn support_view_name_follows_its_constants() {
        assert_eq!(SUPPORT_VIEW, format!("object-window-{SEARCH_RADII}r-{SUPPORT_MARGIN}-min{MIN_WINDOW_PX}px"));
    }

    /// A cell holding a bottle 1 cm from its end, its axis across the approach axis
    /// (the bottle's local z onto the hand's x): it reaches about 9.5 cm out to the side
    /// of the fingers. Returns the cell, the bottle's index, its pose in the hand and
    /// its hull points in its own frame.
    fn bottle_held_near_its_end() -> (Cell, usize, Isometry3<f32>, Vec<Point3<f32>>) {
        let cfg = CellConfig { image_size: 96, support_views: 2, support_size: 48, pile_size: Some((4, 4)), ..Default::default() };
        let mut cell = Cell::new(cfg).unwrap();
        cell.reset(7, &ResetOptions { category: Some(Category::Bottle), pile_size: None }).unwrap();
        let index = cell.scene.objects.iter().position(|o| o.category == Category::Bottle).unwrap();
        let pose = cell.scene.world.pose(cell.scene.objects[index].body).unwrap();
        let local: Vec<Point3<f32>> = cell.scene.hull_points_world(index).iter().map(|p| pose.inverse() * p).collect();
        let lo = local.iter().fold(Vector3::repeat(f32::MAX), |a, p| a.inf(&p.coords));
        let hi = local.iter().fold(Vector3::repeat(f32::MIN), |a, p| a.sup(&p.coords));
        assert!(hi.z - lo.z > 0.09, "a bottle is about 10.5 cm tall: {}", hi.z - lo.z);
        let mid = (lo + hi) / 2.0;
        let across = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f32::consts::FRAC_PI_2);
        let reach = (hi.z - lo.z) / 2.0 - 0.01;
        let rel = Isometry3::from_parts(Translation3::new(reach, 0.0, layout::HAND_REGION_OFFSET), across) * Translation3::from(-mid);
        (cell, index, rel, local)
    }

    #[test]
    fn a_bottle_held_near_its_end_is_framed_whole() {
        let (mut cell, index, rel, local) = bottle_held_near_its_end();
        // the five support rotations: the hand region alone cuts the bottle off in some
        // (the case the search region fixes); every support view shows it whole
        let mut cut = 0;
        for deg in [45.0f32, 90.0, 135.0, 180.0, 225.0] {
            let tcp = Isometry3::from_parts(Translation3::from(layout::OBSERVE_TCP.coords), top_down_rotation(deg.to_radians()));
            let (near, w1) = cell.search_window(index, tcp, rel, 0.03, 1.0).unwrap();
            cut += touches_edge(w1.expect("the bottle is in view"), &near) as usize;
            // the camera observe_views renders with: every hull vertex of the bottle
            // projects inside its image
            let view = cell.support_camera(index, tcp, rel, 0.03).unwrap();
            let (w, h) = (view.intrinsics.width as f32, view.intrinsics.height as f32);
            for p in &local {
                let (uv, _) = view.project(&(tcp * rel * p)).expect("in front of the camera");
                assert!((0.0..w).contains(&uv.x) && (0.0..h).contains(&uv.y), "{deg}°: the bottle leaves its support view at {uv}");
            }
        }
        assert!(cut > 0, "the hand region alone cut the bottle off in no view: the test holds it too near");
    }

    #[test]
    fn an_object_out_of_view_falls_back_to_the_hand_region() {
        let (mut cell, index, _, _) = bottle_held_near_its_end();
        // "held" a metre away: no window in the search region
        let away = Isometry3::translation(1.0, 0.0, 0.0);
        let tcp = Isometry3::from_parts(Translation3::from(layout::OBSERVE_TCP.coords), top_down_rotation(0.8));
        assert_eq!(cell.search_window(index, tcp, away, 0.03, SEARCH_RADII).unwrap().1, None);
        let view = cell.support_camera(index, tcp, away, 0.03).unwrap();
        let hand = hand_crop(&observe_camera(), hand_centre(tcp), layout::HAND_REGION_RADIUS).unwrap();
        assert_eq!((view.intrinsics.width, view.intrinsics.cx, view.intrinsics.cy), (hand.intrinsics.width, hand.intrinsics.cx, hand.intrinsics.cy));
    }

    #[test]
    fn object_window_is_where_the_view_is_nearer_than_the_hand_alone() {
        // the hand alone: a backdrop at 0.5 m, a finger at 0.3 m in columns 2..4
        let hand = |u: u32, _v: u32| if (2..4).contains(&u) { 0.3 } else { 0.5 };
        let bare = frame(16, 12, hand);
        // the object at 0.4 m over columns 4..9, rows 5..8
        let full = frame(16, 12, |u, v| if (4..9).contains(&u) && (5..8).contains(&v) { 0.4 } else { hand(u, v) });
        assert_eq!(object_window(&full, &bare), Some([4, 5, 9, 8]));
        // nothing nearer (within 2 mm): no window
        assert_eq!(object_window(&frame(16, 12, |u, v| hand(u, v) - 0.001), &bare), None);
        // where the hand view hits nothing, any hit is the object
        let empty = frame(16, 12, |_, _| 0.0);
        assert_eq!(object_window(&frame(16, 12, |u, v| if u == 7 && v == 2 { 0.9 } else { 0.0 }), &empty), Some([7, 2, 8, 3]));
    }

    #[test]
    fn zoomed_camera_frames_the_window_with_the_margin() {
        let intr = Intrinsics::centered(256, 256, 229.45, 0.02, 2.0);
        let cam = Camera::look_at(intr, Point3::new(0.0, -0.3, 0.0), Point3::origin(), Vector3::z());
        let window = [100, 90, 140, 110]; // 40 × 20 px
        let z = zoomed(&cam, window, 1.2, 96);
        assert_eq!((z.intrinsics.width, z.intrinsics.height), (96, 96));
        // a world point seen at parent pixel (u, v) lands at ((u, v) - corner) · 96 / 48
        let side = 48.0;
        let corner = Point2::new(120.0 - side / 2.0, 100.0 - side / 2.0);
        for p in [Point3::new(0.01, 0.0, 0.02), Point3::new(-0.02, 0.05, -0.01)] {
            let (a, da) = cam.project(&p).unwrap();
            let (b, db) = z.project(&p).unwrap();
            assert!((da - db).abs() < 1e-6);
            let want = (a - corner) * (96.0 / side);
            assert!((b.coords - want).norm() < 1e-3, "{b} vs {want}");
        }
    }
}
