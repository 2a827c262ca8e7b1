//! [`AntipodalPolicy`]: antipodal point pairs from the cloud, checked for collision.
//!
//! 1. Normals by local PCA over the 12 nearest neighbours ([`CloudIndex`]),
//!    oriented towards the N-table camera, tilted outwards at the rims of
//!    flat faces (whose sides an overhead view rarely sees).
//! 2. Seeds drawn (seeded) among the points above the table; for each, the
//!    partners within the opening whose normals face away from each other
//!    along the line joining them (antipodality: the mean of `-n_i·d` and
//!    `n_j·d`, at least [`AntipodalPolicy::min_antipodality`]). From a single
//!    overhead view the visible pairs are mostly the rims of top faces, whose
//!    PCA normals tilt outwards; that is enough to find the closing line.
//! 3. The closing axis is the pair direction; the approach is world-down
//!    projected perpendicular to it (the most vertical choice), then tilted
//!    about the closing axis by ±25°, ±50° while within the reach envelope.
//!    The TCP goes [`AntipodalPolicy::grasp_depth`] along the approach beyond
//!    the pair's midpoint.
//! 4. The swept gripper ([`GripperShape`]: fingers at the pre-grasp opening,
//!    palm) is checked against every cloud point, table and tray included,
//!    and its fingers must stay inside the tray below the walls' top
//!    ([`GripperShape::clear_of_walls`]: the cloud shows a wall only as its
//!    inner face); the narrowest collision-free opening of three is kept.
//! 5. Score = antipodality + 0.6·verticality + 0.4·clearance (per cm, capped
//!    at 1) + 0.5·height (per 10 cm, capped at 1); grasp NMS at 2 cm and 5°.

use nalgebra::{Point3, UnitQuaternion, Vector3};
use odip_env::cell::ReachEnvelope;
use odip_env::physics::GripperParameters;
use odip_env::Observation;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::cloud_index::CloudIndex;
use super::gripper_shape::GripperShape;
use super::policy::{GraspCandidate, GraspPolicy};
use super::pose::{action_from, grasp_nms, rotation_from_axes};
use super::top_down::validate_cloud;
use crate::error::Result;
use crate::parallel::map_indexed;

/// Points farther than this from a pair's middle are left out of its collision checks,
/// metres (a hand's reach from its TCP).
const NEAR: f32 = 0.2;

/// Tunables of [`AntipodalPolicy`].
pub struct AntipodalPolicy {
    /// Height of the table top, metres. `0.0` by default.
    pub table_z: f32,
    /// Seeds sampled per proposal. `300` by default.
    pub seeds: usize,
    /// Pairs (best antipodality first) turned into poses. `160` by default.
    pub pairs: usize,
    /// Smallest antipodality accepted. `0.3` by default.
    pub min_antipodality: f32,
    /// How far beyond the contact midpoint the TCP goes along the approach, metres. `0.015` by default.
    pub grasp_depth: f32,
    /// Candidates returned. `16` by default.
    pub candidates: usize,
    /// Seed of the sampler (the same observation gives the same candidates). `0` by default.
    pub seed: u64,
    shape: GripperShape,
}

impl Default for AntipodalPolicy {
    fn default() -> Self {
        Self::new(GripperParameters::default())
    }
}

/// One candidate closing line.
struct Pair {
    a: usize,
    b: usize,
    anti: f32,
}

impl AntipodalPolicy {
    /// A sampler for the gripper of `params` (use the cell's `config.gripper`).
    pub fn new(params: GripperParameters) -> Self {
        AntipodalPolicy {
            table_z: 0.0,
            seeds: 300,
            pairs: 160,
            min_antipodality: 0.3,
            grasp_depth: 0.015,
            candidates: 16,
            seed: 0,
            shape: GripperShape::new(params),
        }
    }

    /// Contact normals: the PCA normal tilted outwards at the rim of a flat
    /// face. An overhead view rarely sees the sides of a box, so the rim's
    /// PCA normals stay vertical; the neighbours at the same height then all
    /// lie inwards, and their mean offset `m` says where outwards is:
    /// `normalize(n − m̂ · min(|m| / 5 mm, 1))`.
    fn contact_normals(&self, index: &CloudIndex) -> Vec<Vector3<f32>> {
        (0..index.points.len())
            .map(|i| {
                let p = index.points[i];
                let (mut m, mut c) = (Vector3::zeros(), 0);
                for &j in &index.neighbours[i] {
                    let d = index.points[j as usize] - p;
                    if d.z.abs() < 0.004 {
                        m += Vector3::new(d.x, d.y, 0.0);
                        c += 1;
                    }
                }
                let n = index.normals[i];
                if c < 3 {
                    return n;
                }
                let m = m / c as f32;
                let len = m.norm();
                if len < 1e-4 {
                    return n;
                }
                (n - m / len * (len / 0.005).min(1.0)).normalize()
            })
            .collect()
    }

    /// The antipodal pairs of a cloud, best first.
    fn sample_pairs(&self, index: &CloudIndex, rng: &mut ChaCha8Rng) -> Vec<Pair> {
        let normals = self.contact_normals(index);
        let max_w = self.shape.params().max_opening;
        let mut seeds: Vec<usize> = (0..index.points.len()).filter(|&i| index.points[i].z > self.table_z + 0.004).collect();
        seeds.shuffle(rng);
        seeds.truncate(self.seeds);
        // each seed's best partners on its own: on both cores where rayon has them
        let per_seed = map_indexed(seeds.len(), 16, Vec::new, |nb, s| {
            let a = seeds[s];
            let pa = index.points[a];
            index.radius(&pa, max_w - 0.01, nb);
            let mut best: Vec<Pair> = Vec::new();
            for &b in nb.iter() {
                let b = b as usize;
                let pb = index.points[b];
                if b == a || pb.z <= self.table_z + 0.004 {
                    continue;
                }
                let d = pb - pa;
                let len = d.norm();
                if len < 0.012 {
                    continue;
                }
                let d = d / len;
                let (ca, cb) = (-normals[a].dot(&d), normals[b].dot(&d));
                let anti = 0.5 * (ca + cb);
                if ca.min(cb) < 0.15 || anti < self.min_antipodality {
                    continue;
                }
                best.push(Pair { a, b, anti });
            }
            best.sort_by(|x, y| y.anti.total_cmp(&x.anti).then(x.b.cmp(&y.b)));
            best.truncate(3);
            best
        });
        let mut pairs: Vec<Pair> = per_seed.into_iter().flatten().collect();
        pairs.sort_by(|x, y| y.anti.total_cmp(&x.anti).then(x.a.cmp(&y.a)).then(x.b.cmp(&y.b)));
        pairs.truncate(self.pairs);
        pairs
    }

    /// Collision-checked candidates of the pairs.
    ///
    /// With `first_clear`, each pair gives its first collision-free pose in the order
    /// tried (tilts 0, ±25°, ±50°; the three openings), with no clearance measured and
    /// its antipodality as the score: for a ranker that scores the grasps itself.
    fn poses(&self, index: &CloudIndex, pairs: &[Pair], envelope: &ReachEnvelope, first_clear: bool) -> Vec<GraspCandidate> {
        let p = self.shape.params();
        let max_w = p.max_opening;
        let (lim, wall_top) = (envelope.xy_half, self.table_z + envelope.wall_height);
        // each pair on its own: on both cores where rayon has them, the same candidates
        let posed = map_indexed(
            pairs.len(),
            4,
            || (),
            |_, i| {
                let pair = &pairs[i];
                let (pa, pb) = (index.points[pair.a], index.points[pair.b]);
                let closing = pb - pa;
                let len = closing.norm();
                let x = closing / len;
                let down = -Vector3::z();
                let a0 = down - x * down.dot(&x);
                if a0.norm() < 0.2 {
                    return None; // a nearly vertical closing line: no approach within reach
                }
                let mid = Point3::from((pa.coords + pb.coords) / 2.0);
                let mut best: Option<GraspCandidate> = None;
                for tilt_deg in [0.0f32, 25.0, -25.0, 50.0, -50.0] {
                    let tilt = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(x), tilt_deg.to_radians());
                    let approach = tilt * a0.normalize();
                    let vert = approach.dot(&down).clamp(-1.0, 1.0);
                    if vert.acos().to_degrees() > envelope.max_tilt_deg - 5.0 {
                        continue;
                    }
                    let rot = rotation_from_axes(&approach, &x);
                    let mut tcp = mid + approach * self.grasp_depth;
                    // keep the fingertips 3 mm above the table
                    let min_z = self.table_z + 0.003 + p.tip_beyond_tcp * vert;
                    tcp.z = tcp.z.max(min_z);
                    if tcp.x.abs() > lim || tcp.y.abs() > lim || tcp.z > self.table_z + envelope.z_max {
                        continue;
                    }
                    let pose = nalgebra::Isometry3::from_parts(nalgebra::Translation3::from(tcp.coords), rot);
                    for width in [len + 0.02, len + 0.035, max_w] {
                        if width > max_w + 1e-6 || !self.shape.clear_of_walls(&pose, width, lim, wall_top) {
                            continue;
                        }
                        if first_clear {
                            let (lo, hi) = self.shape.world_aabb(&pose, &[width], 2.0 * self.shape.margin);
                            if self.shape.collides(&pose, width, index.aabb_points(lo, hi)) {
                                continue;
                            }
                            best = Some(GraspCandidate { action: action_from(tcp, &rot, width), score: pair.anti });
                            break;
                        }
                        // the points within 20 cm of the pair's middle that can be within the
                        // 1 cm cap of the hand: those of its box grown by the cap (and 0.1 mm
                        // for rounding); the clearance is a minimum, the same in any order
                        let (lo, hi) = self.shape.world_aabb(&pose, &[width], 0.01 + 1e-4);
                        let near = index.aabb_points(lo, hi).filter(|q| (*q - mid).norm_squared() <= NEAR * NEAR);
                        let Some(clear) = self.shape.clearance(&pose, width, near, 0.01) else { continue };
                        let height = ((mid.z - self.table_z) / 0.1).min(1.0);
                        let score = pair.anti + 0.6 * vert + 0.4 * (clear / 0.01) + 0.5 * height;
                        if best.as_ref().is_none_or(|b| score > b.score) {
                            best = Some(GraspCandidate { action: action_from(tcp, &rot, width), score });
                        }
                        break;
                    }
                    if first_clear && best.is_some() {
                        break;
                    }
                }
                best
            },
        );
        posed.into_iter().flatten().collect()
    }

    /// The candidates of the cloud behind `index` (built with 12 neighbours), before
    /// grasp NMS: this sampler's pairs, posed as [`Self::poses`] does.
    fn posed_pairs(&self, index: &CloudIndex, envelope: &ReachEnvelope, first_clear: bool) -> Vec<GraspCandidate> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let pairs = self.sample_pairs(index, &mut rng);
        self.poses(index, &pairs, envelope, first_clear)
    }

    /// For a ranker that scores grasps itself: one collision-free pose per pair, the
    /// first found (see [`Self::poses`]), before grasp NMS.
    pub(crate) fn pair_grasps(&self, index: &CloudIndex, envelope: &ReachEnvelope) -> Vec<GraspCandidate> {
        self.posed_pairs(index, envelope, true)
    }
}

impl GraspPolicy for AntipodalPolicy {
    fn name(&self) -> &str {
        "antipodal"
    }

    fn propose(&mut self, obs: &Observation, envelope: &ReachEnvelope) -> Result<Vec<GraspCandidate>> {
        validate_cloud(&obs.cloud)?;
        let cam = obs.n_camera.world_from_camera.translation.vector;
        let index = CloudIndex::new(&obs.cloud, 12, Point3::from(cam));
        let cands = self.posed_pairs(&index, envelope, false);
        Ok(grasp_nms(cands, 0.02, 5f32.to_radians(), self.candidates))
    }
}
