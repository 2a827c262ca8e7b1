//! `odip grasp-data`, `odip train-grasp`, `odip grasp-eval`: grasp trials in the
//! cell, the learned C2F detector trained on them, and every policy measured
//! on dense piles.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use odip_agent::grasp::{load_samples, save_samples, train_c2f, train_c2f_from, C2fModel, C2fPolicy, GraspSample, TrainGraspConfig};
use odip_agent::{AntipodalPolicy, GraspPolicy, RandomPolicy, TopDownPolicy};
use odip_env::{Category, Cell, CellConfig, ResetOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::names::{LearnedProposals, PolicyName};

use odip_agent::grasp::evaluate::{cell_config as grasp_cell_config, evaluate_grasping, GraspEvalConfig};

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

/// The policy `name`; `learned` loads `model`, or the shipped C2F checkpoint when `None`.
pub fn make_policy(name: &str, model: Option<&Path>, cfg: &CellConfig, seed: u64) -> anyhow::Result<Box<dyn GraspPolicy>> {
    Ok(odip_agent::grasp::builtin(name, model, &cfg.gripper, seed)?)
}

pub fn eval(a: GraspEvalArgs) -> anyhow::Result<()> {
    let cfg = GraspEvalConfig {
        policies: a.policy.iter().map(|&p| super::names::name(p)).collect(),
        model: a.model.clone(),
        piles: a.piles,
        seed: a.seed,
        attempt_cap: a.attempt_cap,
        retry_radius: a.retry_radius,
    };
    let report = evaluate_grasping(&cfg, &a.out, &mut |line| println!("{line}"))?;
    println!("results {}", report.results.display());
    Ok(())
}
