//! [`C2fPolicy`]: a trained [`C2fModel`] behind the [`GraspPolicy`] trait.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use odip_env::cell::ReachEnvelope;
use odip_env::physics::GripperParameters;
use odip_env::Observation;

use super::bins::{decode, AXIS_BINS, BINS};
use super::net::{C2fModel, FINE, INDEX_K, ON_TABLE};
use super::quality::{grasp_features, HeightField};
use crate::error::Result;
use crate::grasp::gripper_shape::GripperShape;
use crate::grasp::policy::{GraspCandidate, GraspPolicy};
use crate::grasp::pose::{action_from, action_pose, grasp_nms, rotation_from_axes, GraspNms};
use crate::grasp::top_down::validate_cloud;
use crate::grasp::{AntipodalPolicy, CloudIndex};
use crate::parallel::map_indexed;

/// Decodes the top (point, bin) scores of a [`C2fModel`] into grasps.
pub struct C2fPolicy {
    pub model: C2fModel,
    /// (point, bin) pairs decoded per proposal, best score first. `1000` by default.
    pub decode: usize,
    /// Drop decoded grasps whose swept gripper hits the cloud, or whose fingers leave
    /// the tray below the walls' top ([`GripperShape::clear_of_walls`]). `true` by default.
    pub collision_check: bool,
    /// Candidates returned after NMS. `16` by default.
    pub candidates: usize,
    /// Grasps kept by the coarse score (after NMS and the collision check) whose TCPs the
    /// fine stage tries in every closing-axis direction; the quality head ranks them
    /// all, and the best [`Self::candidates`] after NMS are returned. `64` by default.
    pub shortlist: usize,
    /// Height of the table top, metres. `0.0` by default.
    pub table_z: f32,
    /// A sampler of antipodal pairs whose grasps (one collision-free pose per pair) the
    /// quality heads rank beside the decoded ones, as Dex-Net ranks sampled grasps; `None`
    /// ranks the network's grasps alone (the built-in policy `c2f`). By default
    /// [`ANALYTIC_SEEDS`] seeds and the best [`ANALYTIC_PAIRS`] pairs.
    pub analytic: Option<AntipodalPolicy>,
    /// Added to the heads' probability of each of [`Self::analytic`]'s grasps when
    /// ranking: at [`PAIR_BONUS`] (1, the default) every collision-free pair ranks above
    /// every decoded grasp, the pairs by the heads, then the decoded grasps by the heads.
    /// At the same head probability a pair held more often than a decoded grasp (first
    /// attempts, `models/grasp/README.md`). `0` ranks both by the heads alone.
    pub pair_bonus: f32,
    shape: GripperShape,
}

/// TCP shifts along the closing axis (metres) the decoder's second pass tries, in
/// turn, when no decoded grasp clears the cloud as decoded.
const CENTRING_SHIFTS: [f32; 4] = [0.005, -0.005, 0.01, -0.01];

/// Seeds and pairs of [`C2fPolicy::analytic`]'s default sampler (the antipodal
/// policy's own are 300 and 160, which cost more time for no better grasps; 32 pairs
/// grasped worse, see `models/grasp/README.md`).
pub const ANALYTIC_SEEDS: usize = 150;
pub const ANALYTIC_PAIRS: usize = 64;
/// [`C2fPolicy::pair_bonus`]'s default: the pairs first.
pub const PAIR_BONUS: f32 = 1.0;

fn analytic_pairs(params: GripperParameters) -> AntipodalPolicy {
    let mut a = AntipodalPolicy::new(params);
    a.seeds = ANALYTIC_SEEDS;
    a.pairs = ANALYTIC_PAIRS;
    a
}

impl C2fPolicy {
    /// The policy of `model` for a gripper of `params`, with the default antipodal pairs
    /// ([`Self::analytic`]).
    pub fn new(model: C2fModel, params: GripperParameters) -> Self {
        C2fPolicy {
            model,
            decode: 1000,
            collision_check: true,
            candidates: 16,
            shortlist: 64,
            table_z: 0.0,
            analytic: Some(analytic_pairs(params.clone())),
            pair_bonus: PAIR_BONUS,
            shape: GripperShape::new(params),
        }
    }
}

impl C2fPolicy {
    /// The points grasps are decoded at (those above the table), on which the network's
    /// head runs: the `rows` of [`C2fModel::scores`].
    pub fn rows(&self, index: &CloudIndex) -> Vec<u32> {
        (0..index.points.len() as u32).filter(|&i| index.points[i as usize].z > self.table_z + ON_TABLE).collect()
    }
}

impl GraspPolicy for C2fPolicy {
    fn name(&self) -> &str {
        if self.analytic.is_some() {
            "learned"
        } else {
            "c2f"
        }
    }

    fn propose(&mut self, obs: &Observation, envelope: &ReachEnvelope) -> Result<Vec<GraspCandidate>> {
        validate_cloud(&obs.cloud)?;
        let cam = obs.n_camera.world_from_camera.translation.vector;
        let index = CloudIndex::new(&obs.cloud, INDEX_K, Point3::from(cam));
        let rows = self.rows(&index);
        if rows.is_empty() {
            return Ok(Vec::new()); // nothing above the table: nothing to grasp
        }
        let (scores, hidden) = self.model.scores(&index, &rows)?;
        let mut order: Vec<usize> = (0..scores.len()).collect();
        let take = self.decode.min(order.len());
        if take > 0 {
            order.select_nth_unstable_by(take - 1, |&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
        }
        order.truncate(take);
        order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
        // fine outputs only for the points decoded
        let mut at: Vec<u32> = order.iter().map(|&q| (q / BINS) as u32).collect();
        at.sort_unstable();
        at.dedup();
        let fine = if at.is_empty() { Vec::new() } else { self.model.fine_at(&hidden, &at)? };
        let p = self.shape.params();
        let (lim, wall_top) = (envelope.xy_half, self.table_z + envelope.wall_height);
        // the points the fine stage's checks need: those in the hand's bounding ball
        let (ball_centre, ball_r) = self.shape.bounding_ball(2.0 * self.shape.margin);
        // grasp NMS as the grasps are decoded, best first: a grasp a kept one
        // suppresses needs no collision check, and decoding stops once enough are kept
        // (the same grasps as decoding all `decode` and suppressing after)
        let mut nms = GraspNms::new(0.02, 5f32.to_radians(), self.shortlist);
        // the decoded grasps as decoded; if none of them clears the cloud (a lone flat box
        // whose decoded TCPs sit a few millimetres off its middle, so that one finger lands
        // on it), a second pass tries each with its TCP moved along the closing axis
        for shifts in [&[0.0f32][..], &CENTRING_SHIFTS[..]] {
            if !nms.is_empty() || (shifts.len() > 1 && !self.collision_check) {
                break;
            }
            for &q in &order {
                if nms.is_full() {
                    break;
                }
                let (r, b) = (q / BINS, q % BINS);
                let i = rows[r] as usize;
                let k = at.binary_search(&(r as u32)).expect("decoded points have fine outputs");
                let f = &fine[(k * BINS + b) * FINE..(k * BINS + b + 1) * FINE];
                let (a, x) = decode(b, [f[3], f[4]], f[5]);
                let rot = rotation_from_axes(&a, &x);
                let decoded = index.points[i] + nalgebra::Vector3::new(f[0], f[1], f[2]) * 0.02;
                let width = (f[6] * p.max_opening + 0.01).clamp(0.02, p.max_opening);
                for &shift in shifts {
                    let mut pos = decoded + x * shift;
                    pos.x = pos.x.clamp(-lim, lim);
                    pos.y = pos.y.clamp(-lim, lim);
                    pos.z = pos.z.max(self.table_z + 0.003 + p.tip_beyond_tcp * (-a.z)).min(self.table_z + envelope.z_max);
                    if nms.suppresses(&action_pose(&action_from(pos, &rot, width))) {
                        continue;
                    }
                    let mut width_ok = Some(width);
                    if self.collision_check {
                        let pose = Isometry3::from_parts(Translation3::from(pos.coords), rot);
                        // the points of the hand's box, read lazily: most decoded grasps collide,
                        // and the check stops at the first point in the way
                        let (lo, hi) = self.shape.world_aabb(&pose, &[width, p.max_opening], 2.0 * self.shape.margin);
                        width_ok = [width, p.max_opening]
                            .into_iter()
                            .find(|&w| self.shape.clear_of_walls(&pose, w, lim, wall_top) && !self.shape.collides(&pose, w, index.aabb_points(lo, hi)));
                    }
                    if let Some(w) = width_ok {
                        nms.keep(GraspCandidate { action: action_from(pos, &rot, w), score: scores[q] });
                        break;
                    }
                }
            }
        }
        // the fine stage: at each kept grasp's TCP, every closing-axis direction (15° apart,
        // about its approach) that clears the cloud, all scored by the quality head
        let shortlist = nms.into_kept();
        // the hand's bounding ball is centred on its approach axis (the hand is symmetric),
        // so every turn about that axis needs the points of one ball
        let on_axis = ball_centre.x.abs() < 1e-6 && ball_centre.y.abs() < 1e-6;
        // each shortlisted grasp's turns on their own: on both cores where rayon has them
        let turned = map_indexed(shortlist.len(), 2, Vec::new, |near, s| {
            let c = &shortlist[s];
            let pose = action_pose(&c.action);
            let mut out = Vec::with_capacity(AXIS_BINS);
            out.push(c.clone());
            if self.collision_check && on_axis {
                index.ball_by_stacks(&(pose * ball_centre), ball_r, near);
            }
            for t in 1..AXIS_BINS {
                let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), t as f32 * std::f32::consts::PI / AXIS_BINS as f32);
                let v = pose * turn;
                if self.collision_check {
                    if !on_axis {
                        index.ball_by_stacks(&(v * ball_centre), ball_r, near);
                    }
                    if !self.shape.clear_of_walls(&v, c.action.width, lim, wall_top)
                        || self.shape.collides(&v, c.action.width, near.iter().map(|&j| &index.points[j as usize]))
                    {
                        continue;
                    }
                }
                out.push(GraspCandidate { action: action_from(Point3::from(v.translation.vector), &v.rotation, c.action.width), score: c.score });
            }
            out
        });
        let mut kept: Vec<GraspCandidate> = turned.into_iter().flatten().collect();
        let decoded = kept.len();
        if let Some(a) = &self.analytic {
            kept.extend(a.pair_grasps(&index, envelope));
        }
        if kept.is_empty() {
            return Ok(kept);
        }
        let hf = HeightField::new(&index.points, self.table_z);
        let feats = map_indexed(kept.len(), 32, || (), |_, i| grasp_features(&hf, &action_pose(&kept[i].action), kept[i].action.width));
        for (i, (c, q)) in kept.iter_mut().zip(self.model.quality(&feats)?).enumerate() {
            c.score = if i < decoded { q } else { q + self.pair_bonus };
        }
        let kept = grasp_nms(kept, 0.02, 5f32.to_radians(), self.candidates);
        Ok(kept)
    }
}
