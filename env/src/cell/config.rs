//! [`CellConfig`]: everything that shapes a cell, with named presets.

use serde::{Deserialize, Serialize};

use super::motion::Motion;

use crate::error::{EnvError, Result};
use crate::objects::Category;
use crate::physics::{GripperParameters, PhysicsParameters};

/// Seeded domain randomisation, each switch on by default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Randomization {
    /// Light direction, colour and ambient level per reset.
    pub light: bool,
    /// Table colour and surface pattern (plain, checker, wood, speckle) per reset.
    pub table: bool,
    /// Camera pose jitter: up to `camera_jitter_m` metres and 1.5° per reset.
    pub camera: bool,
    /// Largest camera position jitter, metres. `0.01` by default.
    pub camera_jitter_m: f32,
}

impl Default for Randomization {
    fn default() -> Self {
        Randomization { light: true, table: true, camera: true, camera_jitter_m: 0.01 }
    }
}

impl Randomization {
    /// No randomisation at all (fixed light, table and cameras).
    pub fn none() -> Self {
        Randomization { light: false, table: false, camera: false, camera_jitter_m: 0.0 }
    }
}

/// Configuration of a [`crate::Cell`].
///
/// Use `CellConfig { image_size: 128, ..Default::default() }` to change one
/// field; [`CellConfig::validate`] runs in [`crate::Cell::new`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellConfig {
    /// Side of the square table images (UDO and MOA), pixels. `256` by default.
    pub image_size: u32,
    /// Focal length of the table cameras at 256 px, scaled with `image_size`.
    /// `309.0` by default, as in the original cell (about 45° field of view).
    pub focal_256: f32,
    /// Number of support views `k` (wrist rotations spread over 45°–225°). `5` by default.
    pub support_views: usize,
    /// Side of each square support crop, pixels. `128` by default.
    pub support_size: u32,
    /// Novel categories the N-table pile is drawn from when `reset` names none.
    /// The four novel categories by default.
    pub categories: Vec<Category>,
    /// Pile size range (inclusive); `None` uses each category's dense range
    /// (cube 20–22, can 18–20, box and bottle 16–18).
    pub pile_size: Option<(usize, usize)>,
    /// Largest number of distractors of each other novel category added to a pile. `0` by default.
    pub distractors: usize,
    /// Base objects on the B-table, inclusive range, fewer than six. `(3, 5)` by default.
    pub base_objects: (usize, usize),
    /// Points in the fixed-size, seeded point-cloud sample. `2048` by default.
    pub cloud_points: usize,
    /// Remove the released object from the B-table after its MOA image, so that
    /// every MOA image holds exactly one novel object. `true` by default.
    pub clear_released: bool,
    /// Steps after which an episode is truncated; `None` never truncates
    /// (use gymnasium's `TimeLimit`). `None` by default.
    pub max_steps: Option<u32>,
    pub randomization: Randomization,
    pub physics: PhysicsParameters,
    pub gripper: GripperParameters,
    /// How the arm moves through a GOR ([`Motion`]). Left out of the serialised config
    /// when it is the default, so configs written before it existed read the same.
    #[serde(default, skip_serializing_if = "Motion::is_default")]
    pub motion: Motion,
}

impl Default for CellConfig {
    fn default() -> Self {
        CellConfig {
            image_size: 256,
            focal_256: 309.0,
            support_views: 5,
            support_size: 128,
            categories: Category::NOVEL.to_vec(),
            pile_size: None,
            distractors: 0,
            base_objects: (3, 5),
            cloud_points: 2048,
            clear_released: true,
            max_steps: None,
            randomization: Randomization::default(),
            physics: PhysicsParameters::default(),
            gripper: GripperParameters::default(),
            motion: Motion::default(),
        }
    }
}

impl CellConfig {
    /// A small, fast cell for tests: 128 px images, 3 support views, piles of 6–8.
    pub fn small() -> Self {
        CellConfig { image_size: 128, support_views: 3, support_size: 64, pile_size: Some((6, 8)), ..Default::default() }
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        if !(32..=2048).contains(&self.image_size) {
            return Err(EnvError::invalid("config.image_size", self.image_size, "must be within 32..=2048"));
        }
        if !(self.focal_256.is_finite() && self.focal_256 > 10.0) {
            return Err(EnvError::invalid("config.focal_256", self.focal_256, "must be a finite focal length above 10 px"));
        }
        if !(1..=16).contains(&self.support_views) {
            return Err(EnvError::invalid("config.support_views", self.support_views, "must be within 1..=16"));
        }
        if !(16..=512).contains(&self.support_size) {
            return Err(EnvError::invalid("config.support_size", self.support_size, "must be within 16..=512"));
        }
        if self.categories.is_empty() {
            return Err(EnvError::invalid("config.categories", "[]", "must name at least one category"));
        }
        if let Some(c) = self.categories.iter().find(|c| c.is_extra()) {
            return Err(EnvError::invalid("config.categories", c.name(), "is a pretraining-only shape; the cell piles its twelve categories"));
        }
        if let Some((lo, hi)) = self.pile_size {
            if lo == 0 || lo > hi || hi > 30 {
                return Err(EnvError::invalid("config.pile_size", format!("({lo}, {hi})"), "must satisfy 1 <= lo <= hi <= 30"));
            }
        }
        if self.distractors > 3 {
            return Err(EnvError::invalid("config.distractors", self.distractors, "must be at most 3 per category"));
        }
        let (lo, hi) = self.base_objects;
        if lo > hi || hi > 5 {
            return Err(EnvError::invalid("config.base_objects", format!("({lo}, {hi})"), "must satisfy lo <= hi <= 5 (a sparse B-table)"));
        }
        if !(16..=65536).contains(&self.cloud_points) {
            return Err(EnvError::invalid("config.cloud_points", self.cloud_points, "must be within 16..=65536"));
        }
        let p = &self.physics;
        if !(p.dt.is_finite() && p.dt > 0.0 && p.dt <= 0.02) {
            return Err(EnvError::invalid("config.physics.dt", p.dt, "must be within (0, 0.02] seconds"));
        }
        if p.solver_iterations == 0 || p.solver_iterations > 64 {
            return Err(EnvError::invalid("config.physics.solver_iterations", p.solver_iterations, "must be within 1..=64"));
        }
        let g = &self.gripper;
        if !(g.max_opening.is_finite() && g.max_opening > 0.01 && g.max_opening <= 0.2) {
            return Err(EnvError::invalid("config.gripper.max_opening", g.max_opening, "must be within (0.01, 0.2] m"));
        }
        if !(g.finger_force.is_finite() && g.finger_force > 0.0) {
            return Err(EnvError::invalid("config.gripper.finger_force", g.finger_force, "must be a positive force in newtons"));
        }
        self.motion.validate()
    }
}
