//! The grasp-evaluation protocol of `odip grasp-eval` and `odip.grasp_eval`: every
//! policy on the same dense piles of each novel category, a retry rule after a miss, an
//! attempt cap, tallies per pile, 95 % bootstrap intervals over the piles, and paired
//! comparisons between the policies. Writes `results.json`, `comparisons.json`,
//! `attempts.jsonl` and the proposal pictures into the output folder.

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Vector3;
use odip_env::image::RgbImage;
use odip_env::{Category, Cell, CellConfig, Observation, ResetOptions};
use serde::{Deserialize, Serialize};

use super::{action_pose, builtin, GraspCandidate, RetryRule};
use crate::error::{AgentError, Result};
use crate::eval::{bootstrap_difference, bootstrap_mean_rate, PileCounts};
use crate::plot::line::thick_line;

/// The cell of grasp data and evaluation: default piles and cameras; one small support
/// view and no base objects, because only the grasp matters here.
pub fn cell_config() -> CellConfig {
    CellConfig { support_views: 1, support_size: 32, base_objects: (0, 0), ..Default::default() }
}

/// What [`evaluate_grasping`] runs.
#[derive(Clone, Debug, PartialEq)]
pub struct GraspEvalConfig {
    /// Built-in policy names ([`super::BUILTIN`]), each run on the same piles.
    pub policies: Vec<String>,
    /// The learned policies' checkpoint (`None`: the shipped C2F, compiled in).
    pub model: Option<PathBuf>,
    /// Dense piles a category. `1`.
    pub piles: usize,
    /// Seed of the first pile; pile `p` of category `c` is reset with `seed + c·piles + p`. `0`.
    pub seed: u64,
    /// Attempts allowed a pile, as a multiple of its size. `2.0`.
    pub attempt_cap: f32,
    /// After a miss, try the best candidate farther than this (metres, in the table's
    /// plane) from every miss since the last success; 0 takes the next candidate of the
    /// fresh proposal ([`RetryRule`]). `0.04`.
    pub retry_radius: f32,
}

impl Default for GraspEvalConfig {
    fn default() -> Self {
        GraspEvalConfig {
            policies: ["top-down", "antipodal", "learned"].map(String::from).to_vec(),
            model: None,
            piles: 1,
            seed: 0,
            attempt_cap: 2.0,
            retry_radius: 0.04,
        }
    }
}

/// What [`evaluate_grasping`] measured (also written to its folder).
#[derive(Clone, Debug, PartialEq)]
pub struct GraspEvalReport {
    /// Per policy, one row a category and an `all` row (the `results.json` rows).
    pub rows: Vec<GraspEvalRow>,
    /// Every pair of policies, paired by pile (`comparisons.json`).
    pub comparisons: Vec<Comparison>,
    /// Attempts made (the lines of `attempts.jsonl`).
    pub attempts: usize,
    /// The `results.json` written.
    pub results: PathBuf,
}

#[derive(Serialize, Default, Clone)]
struct Tally {
    piles: usize,
    objects: usize,
    attempts: usize,
    successes: usize,
    /// Attempts made with the top-ranked candidate of a fresh proposal (the
    /// first try at an object) and how many of them held it.
    first_attempts: usize,
    first_successes: usize,
    cleared_piles: usize,
    /// Attempts and objects of the piles that were cleared: issue 5's "a pile
    /// cleared with at most 1.2 attempts per object" reads these.
    cleared_attempts: usize,
    cleared_objects: usize,
    propose_ms: Vec<f64>,
    /// One entry a pile, in the order they were run.
    per_pile: Vec<PileTally>,
}

/// How one pile went: its reset seed, its size, the attempts made, the objects
/// removed, whether it was cleared within the attempt cap, and its first attempts.
#[derive(Serialize, Deserialize, Default, Clone, Debug, PartialEq)]
pub struct PileTally {
    pub seed: u64,
    pub objects: usize,
    pub attempts: usize,
    pub removed: usize,
    pub cleared: bool,
    /// First tries at an object in this pile, and how many held.
    pub first_attempts: usize,
    pub first_successes: usize,
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct GraspEvalRow {
    pub policy: String,
    pub category: String,
    pub first_attempt_success: f64,
    pub success_per_attempt: f64,
    pub attempts_per_object: f64,
    /// Attempts per object over the cleared piles only (an uncleared pile spends
    /// its whole attempt cap on the objects it could not remove).
    pub attempts_per_object_cleared: f64,
    pub objects_removed: usize,
    pub objects: usize,
    pub cleared_piles: usize,
    pub piles: usize,
    pub ms_per_proposal: f64,
    /// First tries that held over all the objects in the piles, where
    /// `first_attempt_success` divides by the first tries made (a first try: no miss
    /// since the pile's start or the last success). An object the policy never tried
    /// (it proposed nothing, or the attempt cap ran out) or that left the tray without
    /// being held counts as not picked, so a policy that gives up on the hard objects
    /// is not spared them. It is `first_attempt_success` × first tries / objects.
    pub picked_first_per_object: f64,
    /// 95 % bootstrap interval of `picked_first_per_object` over the piles (a category's
    /// row; the `all` row gives the mean of the categories' instead).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub picked_first_per_object_ci95: Option<[f64; 2]>,
    /// The `all` row: the mean over the categories of `picked_first_per_object` and its
    /// 95 % bootstrap interval over the piles.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub picked_first_mean_of_categories: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub picked_first_mean_of_categories_ci95: Option<[f64; 2]>,
    /// 95 % bootstrap interval of `first_attempt_success` over the piles (a category's
    /// row; the `all` row gives the mean of the categories' instead, below).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_attempt_ci95: Option<[f64; 2]>,
    /// The `all` row: the mean over the categories of their first-attempt success (the
    /// headline figure) and its 95 % bootstrap interval over the piles.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_of_categories: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_of_categories_ci95: Option<[f64; 2]>,
    pub per_pile: Vec<PileTally>,
}

/// Two policies run on the same piles in one evaluation: the difference of their mean
/// first-attempt success over the categories, with a paired 95 % bootstrap interval,
/// and the same for the objects picked at the first try over all objects in the piles.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct Comparison {
    pub policy: String,
    pub against: String,
    pub difference: f64,
    pub ci95: [f64; 2],
    pub per_object_difference: f64,
    pub per_object_ci95: [f64; 2],
    pub resamples: usize,
}

/// Bootstrap draws of the piles for the intervals (seeded: a run's figures repeat).
const RESAMPLES: usize = 2000;

/// Per category, per pile: (first-attempt successes, `of` the pile), where `of` is
/// [`FIRST_ATTEMPTS`] (first-attempt success) or [`OBJECTS`] (picked first per object).
fn pile_counts(rows: &[GraspEvalRow], of: fn(&PileTally) -> usize) -> PileCounts {
    rows.iter().map(|r| r.per_pile.iter().map(|p| (p.first_successes, of(p))).collect()).collect()
}
const FIRST_ATTEMPTS: fn(&PileTally) -> usize = |p| p.first_attempts;
const OBJECTS: fn(&PileTally) -> usize = |p| p.objects;

fn row(policy: &str, category: &str, t: &Tally) -> GraspEvalRow {
    let d = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    GraspEvalRow {
        policy: policy.into(),
        category: category.into(),
        first_attempt_success: d(t.first_successes, t.first_attempts),
        success_per_attempt: d(t.successes, t.attempts),
        attempts_per_object: d(t.attempts, t.successes),
        attempts_per_object_cleared: d(t.cleared_attempts, t.cleared_objects),
        objects_removed: t.successes,
        objects: t.objects,
        cleared_piles: t.cleared_piles,
        piles: t.piles,
        ms_per_proposal: t.propose_ms.iter().sum::<f64>() / t.propose_ms.len().max(1) as f64,
        picked_first_per_object: d(t.first_successes, t.objects),
        picked_first_per_object_ci95: None,
        picked_first_mean_of_categories: None,
        picked_first_mean_of_categories_ci95: None,
        first_attempt_ci95: None,
        mean_of_categories: None,
        mean_of_categories_ci95: None,
        per_pile: t.per_pile.clone(),
    }
}

/// Runs every policy of `a` on the same piles and writes the results into `out_dir`;
/// `log` gets one human-readable line a category, policy and comparison as they finish.
/// Errors name the bad value (no pile, an unknown policy) or the file that could not be
/// written.
pub fn evaluate_grasping(a: &GraspEvalConfig, out_dir: &Path, log: &mut dyn FnMut(&str)) -> Result<GraspEvalReport> {
    if a.piles == 0 {
        return Err(AgentError::Data("piles = 0: at least one pile a category is needed".into()));
    }
    if a.policies.is_empty() {
        return Err(AgentError::Data("no grasp policy to evaluate".into()));
    }
    let cfg = cell_config();
    let mut cell = Cell::new(cfg.clone())?;
    let io = |p: &Path| {
        let p = p.display().to_string();
        move |e: std::io::Error| AgentError::Io(format!("{p}: {e}"))
    };
    std::fs::create_dir_all(out_dir).map_err(io(out_dir))?;
    let mut rows = Vec::new();
    let mut attempts_log = Vec::new();
    // per policy, its first attempts per category and pile, for the paired comparisons
    let mut per_policy: Vec<(String, PileCounts, PileCounts)> = Vec::new();
    for name in a.policies.iter().map(String::as_str) {
        let mut policy = builtin(name, a.model.as_deref(), &cfg.gripper, a.seed)?;
        let mut all = Tally::default();
        for (ci, cat) in Category::NOVEL.iter().enumerate() {
            let mut t = Tally::default();
            for p in 0..a.piles {
                let seed = a.seed + (ci * a.piles + p) as u64;
                let (mut obs, info) = cell.reset(seed, &ResetOptions { category: Some(*cat), pile_size: None })?;
                t.piles += 1;
                t.objects += info.pile_size;
                let cap = (a.attempt_cap * info.pile_size as f32).ceil() as usize;
                let mut retry = RetryRule::new(a.retry_radius);
                let (attempts0, successes0, first0, first_ok0) = (t.attempts, t.successes, t.first_attempts, t.first_successes);
                let mut cleared = false;
                // the last proposal and the observation it was made for
                let mut last: Option<(Observation, Vec<GraspCandidate>)> = None;
                for attempt in 0..cap {
                    let t0 = Instant::now();
                    let cands = policy.propose(&obs, cell.envelope())?;
                    t.propose_ms.push(t0.elapsed().as_secs_f64() * 1e3);
                    if attempt == 0 && p == 0 {
                        draw_proposals(&obs, &cands, 8).save_png(out_dir.join(format!("{name}_{}.png", cat.name())))?;
                    }
                    let Some(c) = retry.choose(&cands) else {
                        last = Some((obs.clone(), cands));
                        break;
                    };
                    let truth = attempt_truth(&cell, &c.action);
                    let out = cell.step(&c.action)?;
                    attempts_log.push(AttemptRow {
                        policy: name.to_string(),
                        category: cat.name().to_string(),
                        seed,
                        attempt,
                        first: retry.misses() == 0,
                        success: out.info.grasp_success,
                        finger_gap: out.info.finger_gap,
                        score: c.score,
                        width: c.action.width,
                        at_max_opening: c.action.width >= cfg.gripper.max_opening - 1e-4,
                        tilt_deg: tilt_deg(&c.action),
                        position: c.action.position,
                        nearest: truth,
                    });
                    t.attempts += 1;
                    if retry.misses() == 0 {
                        t.first_attempts += 1;
                        t.first_successes += out.info.grasp_success as usize;
                    }
                    t.successes += out.info.grasp_success as usize;
                    retry.record(c, out.info.grasp_success);
                    let before = std::mem::replace(&mut obs, out.observation);
                    last = Some((before, cands));
                    if out.terminated {
                        cleared = true;
                        break;
                    }
                }
                let pile = PileTally {
                    seed,
                    objects: info.pile_size,
                    attempts: t.attempts - attempts0,
                    removed: t.successes - successes0,
                    cleared,
                    first_attempts: t.first_attempts - first0,
                    first_successes: t.first_successes - first_ok0,
                };
                if !cleared {
                    // what was left, and the last proposal on the cloud it was made for (empty
                    // when the policy gave up; proposing again would move a seeded policy's generator)
                    let stem = format!("{name}_{}_seed{seed}_left", cat.name());
                    obs.udo_rgb.save_png(out_dir.join(format!("{stem}_rgb.png")))?;
                    if let Some((seen, cands)) = &last {
                        draw_proposals(seen, cands, 8).save_png(out_dir.join(format!("{stem}.png")))?;
                    }
                }
                if cleared {
                    t.cleared_piles += 1;
                    t.cleared_attempts += pile.attempts;
                    t.cleared_objects += pile.removed;
                }
                t.per_pile.push(pile);
            }
            let mut r = row(name, cat.name(), &t);
            let ci = bootstrap_mean_rate(&pile_counts(std::slice::from_ref(&r), FIRST_ATTEMPTS), RESAMPLES, 0.95, a.seed)?;
            r.first_attempt_ci95 = Some([ci.lo, ci.hi]);
            let ci = bootstrap_mean_rate(&pile_counts(std::slice::from_ref(&r), OBJECTS), RESAMPLES, 0.95, a.seed)?;
            r.picked_first_per_object_ci95 = Some([ci.lo, ci.hi]);
            log(&format!(
                "{name:>10} {:>7}: first-attempt {:5.1} %  picked first per object {:5.1} %  per attempt {:5.1} %  attempts/object {:.2} ({:.2} in cleared piles)  removed {}/{}  cleared {}/{}  {:.1} ms/proposal",
                cat.name(), 100.0 * r.first_attempt_success, 100.0 * r.picked_first_per_object, 100.0 * r.success_per_attempt, r.attempts_per_object, r.attempts_per_object_cleared, r.objects_removed, r.objects, r.cleared_piles, r.piles, r.ms_per_proposal
            ));
            rows.push(r);
            all.piles += t.piles;
            all.objects += t.objects;
            all.attempts += t.attempts;
            all.successes += t.successes;
            all.first_attempts += t.first_attempts;
            all.first_successes += t.first_successes;
            all.cleared_piles += t.cleared_piles;
            all.cleared_attempts += t.cleared_attempts;
            all.cleared_objects += t.cleared_objects;
            all.propose_ms.extend(t.propose_ms);
            all.per_pile.extend(t.per_pile);
        }
        let k = rows.len();
        let cats = &rows[k - Category::NOVEL.len()..];
        let (counts, objects) = (pile_counts(cats, FIRST_ATTEMPTS), pile_counts(cats, OBJECTS));
        let mean = bootstrap_mean_rate(&counts, RESAMPLES, 0.95, a.seed)?;
        let picked = bootstrap_mean_rate(&objects, RESAMPLES, 0.95, a.seed)?;
        per_policy.push((name.to_string(), counts, objects));
        let mut r = row(name, "all", &all);
        (r.mean_of_categories, r.mean_of_categories_ci95) = (Some(mean.estimate), Some([mean.lo, mean.hi]));
        (r.picked_first_mean_of_categories, r.picked_first_mean_of_categories_ci95) = (Some(picked.estimate), Some([picked.lo, picked.hi]));
        log(&format!(
            "{name:>10}     all: first-attempt {:5.1} % (mean of categories {:5.1} %, 95 % interval over piles {:.1}-{:.1})  picked first per object {:5.1} % (mean of categories, {:.1}-{:.1})  attempts/object {:.2} ({:.2} in the {} cleared piles of {})  {:.1} ms/proposal",
            100.0 * r.first_attempt_success, 100.0 * mean.estimate, 100.0 * mean.lo, 100.0 * mean.hi, 100.0 * picked.estimate, 100.0 * picked.lo, 100.0 * picked.hi, r.attempts_per_object, r.attempts_per_object_cleared, r.cleared_piles, r.piles, r.ms_per_proposal
        ));
        rows.push(r);
    }
    let json = |e: serde_json::Error| AgentError::Data(format!("grasp evaluation results: {e}"));
    let path = out_dir.join("results.json");
    std::fs::write(&path, serde_json::to_string_pretty(&rows).map_err(json)?).map_err(io(&path))?;
    let mut lines = String::new();
    for r in &attempts_log {
        lines.push_str(&serde_json::to_string(r).map_err(json)?);
        lines.push('\n');
    }
    let attempts_path = out_dir.join("attempts.jsonl");
    std::fs::write(&attempts_path, lines).map_err(io(&attempts_path))?;
    // every pair of policies, paired by pile: who is ahead, and by how much for sure
    let mut comparisons = Vec::new();
    for (i, (pa, ca, oa)) in per_policy.iter().enumerate() {
        for (pb, cb, ob) in &per_policy[i + 1..] {
            let d = bootstrap_difference(ca, cb, RESAMPLES, 0.95, a.seed)?;
            let o = bootstrap_difference(oa, ob, RESAMPLES, 0.95, a.seed)?;
            log(&format!(
                "{pa} - {pb}: mean of categories {:+.1} points, paired 95 % interval over piles {:+.1} to {:+.1}; picked first per object {:+.1} ({:+.1} to {:+.1})",
                100.0 * d.estimate, 100.0 * d.lo, 100.0 * d.hi, 100.0 * o.estimate, 100.0 * o.lo, 100.0 * o.hi
            ));
            comparisons.push(Comparison {
                policy: pa.clone(),
                against: pb.clone(),
                difference: d.estimate,
                ci95: [d.lo, d.hi],
                per_object_difference: o.estimate,
                per_object_ci95: [o.lo, o.hi],
                resamples: RESAMPLES,
            });
        }
    }
    if !comparisons.is_empty() {
        let p = out_dir.join("comparisons.json");
        std::fs::write(&p, serde_json::to_string_pretty(&comparisons).map_err(json)?).map_err(io(&p))?;
    }
    Ok(GraspEvalReport { rows, comparisons, attempts: attempts_log.len(), results: path })
}

/// One attempt of `grasp-eval`, a line of `attempts.jsonl`: what the policy chose and
/// what happened, and (evaluation only, read from the simulator after the policy had
/// proposed) the object nearest the TCP and where the grasp sat on it.
#[derive(Serialize)]
struct AttemptRow {
    policy: String,
    category: String,
    /// The pile's reset seed and the attempt's index in it.
    seed: u64,
    attempt: usize,
    /// The first try at an object: no miss since the pile's start or the last success.
    first: bool,
    success: bool,
    /// Finger gap after the lift, metres (0 when the fingers closed on nothing).
    finger_gap: f32,
    score: f32,
    /// Pre-grasp opening, metres, and whether it is the gripper's full opening.
    width: f32,
    at_max_opening: bool,
    /// Angle of the approach from straight down, degrees.
    tilt_deg: f32,
    /// The TCP in the world frame, metres.
    position: [f32; 3],
    nearest: Option<NearestObject>,
}

/// Evaluation only: the object on the N-table whose centre was nearest the TCP before
/// the attempt, and the grasp in that object's frame.
#[derive(Serialize)]
struct NearestObject {
    category: String,
    /// Distance from the TCP to the object's centre, metres.
    distance: f32,
    /// The object's half extents along its own x, y, z, metres.
    half_extents: [f32; 3],
    /// Which of the object's axes (0 x, 1 y, 2 z) points most nearly up, and which
    /// most nearly along the closing axis, with the |cos| of that alignment.
    up_axis: usize,
    closing_axis: usize,
    closing_alignment: f32,
    /// The TCP in the object's frame, metres.
    tcp_in_object: [f32; 3],
}

fn tilt_deg(a: &odip_env::GorAction) -> f32 {
    let approach = action_pose(a).rotation * Vector3::z();
    (-approach.z).clamp(-1.0, 1.0).acos().to_degrees()
}

/// The [`NearestObject`] of an attempt at `action`, from the simulator's state.
fn attempt_truth(cell: &Cell, action: &odip_env::GorAction) -> Option<NearestObject> {
    let scene = cell.scene();
    let pose = action_pose(action);
    let tcp = pose.translation.vector;
    let (o, op) = scene
        .objects
        .iter()
        .filter(|o| o.table == odip_env::Table::N)
        .filter_map(|o| Some((o, scene.world.pose(o.body)?)))
        .min_by(|a, b| (a.1.translation.vector - tcp).norm().total_cmp(&(b.1.translation.vector - tcp).norm()))?;
    let local = op.inverse() * pose;
    let largest = |v: Vector3<f32>| {
        let a = v.abs();
        let i = (0..3).max_by(|&i, &j| a[i].total_cmp(&a[j])).unwrap_or(0);
        (i, a[i])
    };
    let (closing_axis, closing_alignment) = largest(local.rotation * Vector3::x());
    let (up_axis, _) = largest(op.inverse_transform_vector(&Vector3::z()));
    let h = scene.model(o.category).half_extents;
    let t = local.translation.vector;
    Some(NearestObject {
        category: o.category.name().to_string(),
        distance: (op.translation.vector - tcp).norm(),
        half_extents: [h.x, h.y, h.z],
        up_axis,
        closing_axis,
        closing_alignment,
        tcp_in_object: [t.x, t.y, t.z],
    })
}

/// Top view of the cloud (1 px a millimetre over the tray), coloured by
/// height, with the best `k` grasps drawn as lines between the finger pads
/// (red the best, towards yellow the later ones) and a dot at the TCP.
pub fn draw_proposals(obs: &Observation, cands: &[GraspCandidate], k: usize) -> RgbImage {
    let (half, px) = (0.18f32, 0.001f32);
    let side = (2.0 * half / px) as u32;
    let mut img = RgbImage::filled(side, side, [20, 20, 28]);
    let to_px = |x: f32, y: f32| (((x + half) / px) as i64, ((half - y) / px) as i64);
    let zmax = obs.cloud.iter().map(|p| p[2]).fold(0.01f32, f32::max);
    for p in &obs.cloud {
        let t = (p[2] / zmax).clamp(0.0, 1.0);
        // dark blue (table) → green → white (top)
        let c = [(255.0 * (2.0 * t - 1.0).max(0.0)) as u8, (60.0 + 195.0 * t) as u8, (140.0 + 115.0 * t * t) as u8 / 2 + 60];
        let (u, v) = to_px(p[0], p[1]);
        for dy in -1..=1 {
            for dx in -1..=1 {
                img.put(u + dx, v + dy, c);
            }
        }
    }
    for (r, c) in cands.iter().take(k).enumerate().rev() {
        let pose = action_pose(&c.action);
        let x = pose.rotation * Vector3::x();
        let t = pose.translation.vector;
        let h = c.action.width / 2.0;
        let colour = [255, (200.0 * r as f32 / k.max(1) as f32) as u8, 0];
        let (a, b) = (to_px(t.x - x.x * h, t.y - x.y * h), to_px(t.x + x.x * h, t.y + x.y * h));
        let px = |p: (i64, i64)| (p.0 as f64, p.1 as f64);
        thick_line(&mut img, px(a), px(b), colour, 1, |_, _| true);
        thick_line(&mut img, px((a.0, a.1 + 1)), px((b.0, b.1 + 1)), colour, 1, |_, _| true);
        let (u, v) = to_px(t.x, t.y);
        for dy in -2..=2 {
            for dx in -2..=2 {
                img.put(u + dx, v + dy, [255, 0, 255]);
            }
        }
    }
    img
}
