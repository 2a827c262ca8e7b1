//! `odip grasp-data`, `odip train-grasp`, `odip grasp-eval`: grasp trials in the
//! cell, the learned C2F detector trained on them, and every policy measured
//! on dense piles.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use nalgebra::Vector3;
use odip_agent::eval::{bootstrap_difference, bootstrap_mean_rate, PileCounts};
use odip_agent::grasp::{
    action_pose, load_samples, save_samples, train_c2f, train_c2f_from, C2fModel, C2fPolicy, GraspCandidate, GraspSample, TrainGraspConfig,
};
use odip_agent::{AntipodalPolicy, GraspPolicy, RandomPolicy, RetryRule, TopDownPolicy};
use odip_env::image::RgbImage;
use odip_env::{Category, Cell, CellConfig, Observation, ResetOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::names::{LearnedProposals, PolicyName};

/// The cell of grasp data and evaluation: default piles and cameras; one
/// small support view and no base objects, because only the grasp matters here.
fn grasp_cell_config() -> CellConfig {
    CellConfig { support_views: 1, support_size: 32, base_objects: (0, 0), ..Default::default() }
}

#[derive(clap::Args)]
pub struct GraspDataArgs {
    /// Output safetensors file of trials.
    #[arg(long, default_value = "data/grasp/trials.safetensors")]
    pub out: PathBuf,
    /// Dense piles to run (categories in turn: cube, can, box, bottle).
    #[arg(long, default_value_t = 40)]
    pub piles: usize,
    /// Seed of the first pile (pile i uses seed + i) and of the proposer choice.
    #[arg(long, default_value_t = 1000)]
    pub seed: u64,
    /// Stop after this many seconds (the trials so far are kept).
    #[arg(long, default_value_t = 420.0)]
    pub max_seconds: f64,
    /// A learned checkpoint that proposes a share of the trials too: its own
    /// confident mistakes become labels (on-policy data, as in self-supervised
    /// grasp learning).
    #[arg(long)]
    pub learned: Option<PathBuf>,
    /// Share of the trials `--learned` proposes (the rest are split as without it).
    #[arg(long, default_value_t = 0.5)]
    pub learned_share: f32,
    /// (point, bin) pairs `--learned` decodes per proposal (default: the policy's, 1000).
    #[arg(long)]
    pub learned_decode: Option<usize>,
    /// Grasps `--learned` shortlists for its fine stage (default: the policy's, 64).
    #[arg(long)]
    pub learned_shortlist: Option<usize>,
    /// How `--learned` proposes: `learned` (its decoded grasps and antipodal pairs,
    /// ranked by its quality heads) or `c2f` (its decoded grasps alone).
    #[arg(long, value_enum, default_value_t = LearnedProposals::Learned)]
    pub learned_policy: LearnedProposals,
}

/// Runs the antipodal (50 %), top-down (35 %) and random (15 %) proposers in
/// dense piles — and, with `--learned`, a learned checkpoint for
/// `--learned-share` of the trials — executing a random one of each's top 6
/// candidates, and records (cloud, grasp, success) of every executed trial.
pub fn data(a: GraspDataArgs) -> anyhow::Result<()> {
    if !(0.0..1.0).contains(&a.learned_share) {
        anyhow::bail!("--learned-share {} is not in [0, 1)", a.learned_share);
    }
    let pairs = a.learned_policy == LearnedProposals::Learned;
    let cfg = grasp_cell_config();
    let mut learned = match &a.learned {
        Some(path) => {
            let mut p = C2fPolicy::new(C2fModel::load(path)?, cfg.gripper.clone());
            p.decode = a.learned_decode.unwrap_or(p.decode);
            p.shortlist = a.learned_shortlist.unwrap_or(p.shortlist);
            if !pairs {
                p.analytic = None;
            }
            Some(p)
        }
        None => None,
    };
    let mut cell = Cell::new(cfg.clone()).context("opening the cell")?;
    let mut anti = AntipodalPolicy::new(cfg.gripper.clone());
    let mut top = TopDownPolicy::default();
    let mut random = RandomPolicy::new(a.seed);
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let mut samples: Vec<GraspSample> = Vec::new();
    let t0 = Instant::now();
    if let Some(dir) = a.out.parent() {
        std::fs::create_dir_all(dir)?;
    }
    'piles: for p in 0..a.piles {
        let ci = p % 4;
        let (mut obs, info) = cell.reset(a.seed + p as u64, &ResetOptions { category: Some(Category::NOVEL[ci]), pile_size: None })?;
        for _ in 0..2 * info.pile_size {
            if t0.elapsed().as_secs_f64() > a.max_seconds {
                break 'piles;
            }
            let mut u: f32 = rng.random();
            anti.seed = rng.random();
            let mut policy: Option<&mut dyn GraspPolicy> = None;
            if let Some(l) = learned.as_mut() {
                if u < a.learned_share {
                    policy = Some(l);
                } else {
                    u = (u - a.learned_share) / (1.0 - a.learned_share);
                }
            }
            let policy: &mut dyn GraspPolicy = match policy {
                Some(p) => p,
                None if u < 0.5 => &mut anti,
                None if u < 0.85 => &mut top,
                None => &mut random,
            };
            let cands = match policy.propose(&obs, cell.envelope()) {
                Ok(c) if !c.is_empty() => c,
                _ => random.propose(&obs, cell.envelope())?,
            };
            let c = &cands[rng.random_range(0..cands.len().min(6))];
            let out = cell.step(&c.action)?;
            samples.push(GraspSample { cloud: obs.cloud.clone(), action: c.action.clone(), success: out.info.grasp_success, category: ci as u8 });
            obs = out.observation;
            if out.terminated {
                break;
            }
        }
        save_samples(&samples, &a.out)?;
        let ok = samples.iter().filter(|s| s.success).count();
        println!("pile {p} ({}) done: {} trials, {ok} successes, {:.0} s", Category::NOVEL[ci].name(), samples.len(), t0.elapsed().as_secs_f64());
    }
    save_samples(&samples, &a.out)?;
    println!("{} trials written to {}", samples.len(), a.out.display());
    Ok(())
}

#[derive(clap::Args)]
pub struct TrainGraspArgs {
    /// Trials from `odip grasp-data` (several files may be given).
    #[arg(long, default_value = "data/grasp/trials.safetensors", num_args = 1..)]
    pub data: Vec<PathBuf>,
    /// Checkpoint path (writes PATH.safetensors and PATH.json).
    #[arg(long, default_value = "models/grasp/c2f")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 3000)]
    pub steps: usize,
    #[arg(long, default_value_t = 420.0)]
    pub max_seconds: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Neighbours of each point in the network's EdgeConv graph (1–12; fewer is faster).
    #[arg(long, default_value_t = odip_agent::grasp::INDEX_K)]
    pub k: usize,
    /// Start from this checkpoint (its network config; `--k` is then ignored). With
    /// `--steps 0` only the quality head trains, e.g. on trials of the checkpoint's own proposals.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Quality heads of the fine stage (an ensemble ranked by their mean logit). With
    /// `--init`, heads are added to the checkpoint's, freshly initialised; default: 1,
    /// or the checkpoint's.
    #[arg(long)]
    pub quality_heads: Option<usize>,
}

pub fn train(a: TrainGraspArgs) -> anyhow::Result<()> {
    let mut samples = Vec::new();
    for d in &a.data {
        samples.extend(load_samples(d)?);
    }
    let model = odip_agent::grasp::C2fConfig { k: a.k, quality_heads: a.quality_heads.unwrap_or(1), ..Default::default() };
    let cfg = TrainGraspConfig { model, steps: a.steps, max_seconds: a.max_seconds, seed: a.seed, ..Default::default() };
    let (model, report) = match &a.init {
        Some(path) => {
            let init = C2fModel::load(path)?;
            let heads = a.quality_heads.unwrap_or(init.config().quality_heads);
            train_c2f_from(init.with_quality_heads(heads, a.seed)?, &cfg, &samples, |s| println!("{s}"))?
        }
        None => train_c2f(&cfg, &samples, |s| println!("{s}"))?,
    };
    if let Some(dir) = a.out.parent() {
        std::fs::create_dir_all(dir)?;
    }
    model.save(&a.out)?;
    std::fs::write(a.out.with_extension("report.json"), serde_json::to_string_pretty(&report)?)?;
    println!(
        "{} steps in {:.0} s on {} trials ({} successes); held-out AUC {} (quality head {}); checkpoint {}",
        report.steps,
        report.seconds,
        report.train_samples,
        report.positives,
        report.val_auc.map(|v| format!("{v:.3}")).unwrap_or_else(|| "-".into()),
        report.quality_val_auc.map(|v| format!("{v:.3}")).unwrap_or_else(|| "-".into()),
        a.out.with_extension("safetensors").display()
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct GraspEvalArgs {
    /// Policies, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "top-down,antipodal,learned")]
    pub policy: Vec<PolicyName>,
    /// Checkpoint of the learned policy (default: the shipped `models/grasp/c2f`, compiled in).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Dense piles per category.
    #[arg(long, default_value_t = 1)]
    pub piles: usize,
    /// Seed of the first pile (evaluation seeds are disjoint from grasp-data's 1000+).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Attempts allowed per pile, as a multiple of its size.
    #[arg(long, default_value_t = 2.0)]
    pub attempt_cap: f32,
    /// After a miss, try the best candidate farther than this (metres, in the
    /// table's plane) from every miss since the last success; 0 takes the next
    /// candidate of the fresh proposal instead (see `RetryRule`).
    #[arg(long, default_value_t = 0.04)]
    pub retry_radius: f32,
    /// Folder for the results JSON (with 95 % bootstrap intervals over the piles),
    /// `comparisons.json` (each pair of policies, paired by pile), `attempts.jsonl`
    /// (one line an attempt, see `AttemptRow`) and the proposal pictures (the first
    /// pile of each category, and what was left of each pile not cleared within the cap).
    #[arg(long, default_value = "out/grasp_eval")]
    pub out: PathBuf,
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
#[derive(Serialize, Default, Clone)]
struct PileTally {
    seed: u64,
    objects: usize,
    attempts: usize,
    removed: usize,
    cleared: bool,
    /// First tries at an object in this pile, and how many held.
    first_attempts: usize,
    first_successes: usize,
}

#[derive(Serialize)]
struct Row {
    policy: String,
    category: String,
    first_attempt_success: f64,
    success_per_attempt: f64,
    attempts_per_object: f64,
    /// Attempts per object over the cleared piles only (an uncleared pile spends
    /// its whole attempt cap on the objects it could not remove).
    attempts_per_object_cleared: f64,
    objects_removed: usize,
    objects: usize,
    cleared_piles: usize,
    piles: usize,
    ms_per_proposal: f64,
    /// First tries that held over all the objects in the piles, where
    /// `first_attempt_success` divides by the first tries made (a first try: no miss
    /// since the pile's start or the last success). An object the policy never tried
    /// (it proposed nothing, or the attempt cap ran out) or that left the tray without
    /// being held counts as not picked, so a policy that gives up on the hard objects
    /// is not spared them. It is `first_attempt_success` × first tries / objects.
    picked_first_per_object: f64,
    /// 95 % bootstrap interval of `picked_first_per_object` over the piles (a category's
    /// row; the `all` row gives the mean of the categories' instead).
    #[serde(skip_serializing_if = "Option::is_none")]
    picked_first_per_object_ci95: Option<[f64; 2]>,
    /// The `all` row: the mean over the categories of `picked_first_per_object` and its
    /// 95 % bootstrap interval over the piles.
    #[serde(skip_serializing_if = "Option::is_none")]
    picked_first_mean_of_categories: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    picked_first_mean_of_categories_ci95: Option<[f64; 2]>,
    /// 95 % bootstrap interval of `first_attempt_success` over the piles (a category's
    /// row; the `all` row gives the mean of the categories' instead, below).
    #[serde(skip_serializing_if = "Option::is_none")]
    first_attempt_ci95: Option<[f64; 2]>,
    /// The `all` row: the mean over the categories of their first-attempt success (the
    /// headline figure) and its 95 % bootstrap interval over the piles.
    #[serde(skip_serializing_if = "Option::is_none")]
    mean_of_categories: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    mean_of_categories_ci95: Option<[f64; 2]>,
    per_pile: Vec<PileTally>,
}

/// Two policies run on the same piles in one `grasp-eval`: the difference of their mean
/// first-attempt success over the categories, with a paired 95 % bootstrap interval,
/// and the same for the objects picked at the first try over all objects in the piles.
#[derive(Serialize)]
struct Comparison {
    policy: String,
    against: String,
    difference: f64,
    ci95: [f64; 2],
    per_object_difference: f64,
    per_object_ci95: [f64; 2],
    resamples: usize,
}

/// Bootstrap draws of the piles for the intervals (seeded: a run's figures repeat).
const RESAMPLES: usize = 2000;

/// Per category, per pile: (first-attempt successes, `of` the pile), where `of` is
/// [`FIRST_ATTEMPTS`] (first-attempt success) or [`OBJECTS`] (picked first per object).
fn pile_counts(rows: &[Row], of: fn(&PileTally) -> usize) -> PileCounts {
    rows.iter().map(|r| r.per_pile.iter().map(|p| (p.first_successes, of(p))).collect()).collect()
}
const FIRST_ATTEMPTS: fn(&PileTally) -> usize = |p| p.first_attempts;
const OBJECTS: fn(&PileTally) -> usize = |p| p.objects;

fn row(policy: &str, category: &str, t: &Tally) -> Row {
    let d = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    Row {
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

/// The policy `name`; `learned` loads `model`, or the shipped C2F checkpoint when `None`.
pub fn make_policy(name: &str, model: Option<&Path>, cfg: &CellConfig, seed: u64) -> anyhow::Result<Box<dyn GraspPolicy>> {
    Ok(odip_agent::grasp::builtin(name, model, &cfg.gripper, seed)?)
}

pub fn eval(a: GraspEvalArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.piles > 0, "--piles 0: at least one pile a category is needed");
    let cfg = grasp_cell_config();
    let mut cell = Cell::new(cfg.clone()).context("opening the cell")?;
    std::fs::create_dir_all(&a.out)?;
    let mut rows = Vec::new();
    let mut attempts_log = Vec::new();
    // per policy, its first attempts per category and pile, for the paired comparisons
    let mut per_policy: Vec<(String, PileCounts, PileCounts)> = Vec::new();
    for policy_name in a.policy.iter().map(|&p| super::names::name(p)) {
        let name = policy_name.as_str();
        let mut policy = make_policy(name, a.model.as_deref(), &cfg, a.seed)?;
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
                        draw_proposals(&obs, &cands, 8).save_png(a.out.join(format!("{name}_{}.png", cat.name())))?;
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
                    obs.udo_rgb.save_png(a.out.join(format!("{stem}_rgb.png")))?;
                    if let Some((seen, cands)) = &last {
                        draw_proposals(seen, cands, 8).save_png(a.out.join(format!("{stem}.png")))?;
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
            println!(
                "{name:>10} {:>7}: first-attempt {:5.1} %  picked first per object {:5.1} %  per attempt {:5.1} %  attempts/object {:.2} ({:.2} in cleared piles)  removed {}/{}  cleared {}/{}  {:.1} ms/proposal",
                cat.name(), 100.0 * r.first_attempt_success, 100.0 * r.picked_first_per_object, 100.0 * r.success_per_attempt, r.attempts_per_object, r.attempts_per_object_cleared, r.objects_removed, r.objects, r.cleared_piles, r.piles, r.ms_per_proposal
            );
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
        println!(
            "{name:>10}     all: first-attempt {:5.1} % (mean of categories {:5.1} %, 95 % interval over piles {:.1}-{:.1})  picked first per object {:5.1} % (mean of categories, {:.1}-{:.1})  attempts/object {:.2} ({:.2} in the {} cleared piles of {})  {:.1} ms/proposal",
            100.0 * r.first_attempt_success, 100.0 * mean.estimate, 100.0 * mean.lo, 100.0 * mean.hi, 100.0 * picked.estimate, 100.0 * picked.lo, 100.0 * picked.hi, r.attempts_per_object, r.attempts_per_object_cleared, r.cleared_piles, r.piles, r.ms_per_proposal
        );
        rows.push(r);
    }
    let path = a.out.join("results.json");
    std::fs::write(&path, serde_json::to_string_pretty(&rows)?)?;
    let mut lines = String::new();
    for r in &attempts_log {
        lines.push_str(&serde_json::to_string(r)?);
        lines.push('\n');
    }
    std::fs::write(a.out.join("attempts.jsonl"), lines)?;
    // every pair of policies, paired by pile: who is ahead, and by how much for sure
    let mut comparisons = Vec::new();
    for (i, (pa, ca, oa)) in per_policy.iter().enumerate() {
        for (pb, cb, ob) in &per_policy[i + 1..] {
            let d = bootstrap_difference(ca, cb, RESAMPLES, 0.95, a.seed)?;
            let o = bootstrap_difference(oa, ob, RESAMPLES, 0.95, a.seed)?;
            println!(
                "{pa} - {pb}: mean of categories {:+.1} points, paired 95 % interval over piles {:+.1} to {:+.1}; picked first per object {:+.1} ({:+.1} to {:+.1})",
                100.0 * d.estimate, 100.0 * d.lo, 100.0 * d.hi, 100.0 * o.estimate, 100.0 * o.lo, 100.0 * o.hi
            );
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
        std::fs::write(a.out.join("comparisons.json"), serde_json::to_string_pretty(&comparisons)?)?;
    }
    println!("results {}", path.display());
    Ok(())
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
        line(&mut img, a, b, colour);
        line(&mut img, (a.0, a.1 + 1), (b.0, b.1 + 1), colour);
        let (u, v) = to_px(t.x, t.y);
        for dy in -2..=2 {
            for dx in -2..=2 {
                img.put(u + dx, v + dy, [255, 0, 255]);
            }
        }
    }
    img
}

/// Bresenham line.
fn line(img: &mut RgbImage, (mut x0, mut y0): (i64, i64), (x1, y1): (i64, i64), c: [u8; 3]) {
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let mut err = dx + dy;
    loop {
        img.put(x0, y0, c);
        if x0 == x1 && y0 == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x0 += sx;
        }
        if e2 <= dx {
            err += dx;
            y0 += sy;
        }
    }
}
