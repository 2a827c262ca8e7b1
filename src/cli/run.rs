//! `odip run`: the main job — ODIP's staged self-training (Algorithm 1) on the cell,
//! with its baselines, ablation and report. Resumable: run the same command again.
use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use odip_agent::selftrain::{report, Observer, Preset, RunLog, SelfTrainer};
use odip_env::CellConfig;

use super::names::{name, PolicyName, PresetName};

#[derive(clap::Args)]
pub struct RunArgs {
    /// Named protocol: smoke (seconds, tests), quick (the README's main job, minutes),
    /// paper (T = 16, N = 16, k = 3, L = 16, η = 1e-4, 2,048 images; hours on a CPU).
    #[arg(long, value_enum, default_value_t = PresetName::Quick)]
    pub preset: PresetName,
    /// Run folder: odip.db (the resumable database), data/ (test and fine-tune sets),
    /// results.md, results.json, plot.png and plot.svg, sheets/, log.jsonl.
    #[arg(long, default_value = "out/run")]
    pub out: PathBuf,
    /// Grasp policy of the GORs: top-down, antipodal, learned (C2F's grasps and antipodal
    /// pairs ranked by its quality heads), c2f (C2F's grasps alone) or random.
    #[arg(long, value_enum, default_value_t = PolicyName::TopDown)]
    pub grasp_policy: PolicyName,
    /// C2F checkpoint for `--grasp-policy learned` or `c2f` (default: the shipped one, compiled in).
    #[arg(long)]
    pub grasp_model: Option<PathBuf>,
    /// Override the preset's seed (a different seed is a different run: use another --out).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Use this few-shot checkpoint (`odip train-detector fsod --out CKPT`) as the
    /// pretrained f_0 instead of the preset's (its detector config must be the preset's;
    /// a checkpoint with the prototype-match logit turns that on for the whole run).
    #[arg(long)]
    pub pretrained: Option<PathBuf>,
    /// Override the preset's `mix_halves`: the share of the rounds' joint fine-tuning
    /// steps whose query is two images of other categories side by side (0 to 1).
    #[arg(long)]
    pub mix_halves: Option<f32>,
    /// Override the preset's `eval_draws`: the support draws (k supports a category each)
    /// every round and few-shot baseline is scored with; the report gives their mean.
    #[arg(long)]
    pub eval_draws: Option<usize>,
    /// Override the preset's `pseudo.pick_boxes`, the use of the robot's pick box (where
    /// the N-table's depth sank when the grasped object left) among a UDO image's labels:
    /// `off` (Algorithm 1 as published), `add` (in place of the pseudo-labels on that
    /// object), `only` (the UDO image's only label), `positive` (the only label, the rest
    /// of the UDO image ignored for its category).
    #[arg(long)]
    pub pick_boxes: Option<odip_agent::selftrain::PickBoxes>,
    /// Override the preset's `pseudo.train_boxes`: whether the UDO images' pseudo-labels
    /// train the box offset and size (`true`, Algorithm 1 as published) or only where
    /// objects are (`false`).
    #[arg(long)]
    pub train_boxes: Option<bool>,
    /// Override the preset's `convergence.steps_per_image`: a round's step budget grows
    /// with its training images (`ceil(F · images)` within the preset's min and max
    /// steps); 0 gives every round the max.
    #[arg(long, value_name = "F")]
    pub steps_per_image: Option<f64>,
    /// Override the preset's `convergence.max_steps`, the most steps a round trains.
    #[arg(long, value_name = "N")]
    pub max_steps: Option<usize>,
    /// Override the preset's `convergence.early_stop`: `false` trains every round its
    /// whole step budget instead of stopping when the loss levels off.
    #[arg(long)]
    pub early_stop: Option<bool>,
    /// Worker threads: training lanes (one job each: the ODIP chain, the ablation
    /// chains and the baselines side by side) and dataset generation.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Only (re)write the report from the run folder's database.
    #[arg(long)]
    pub report_only: bool,
    /// Do not store the simulator's truth of UDO images (the evaluation-only table behind
    /// the pseudo-label precision/recall); the run is otherwise identical.
    #[arg(long)]
    pub no_truth: bool,
    /// No progress bars (the log still goes to DIR/log.jsonl).
    #[arg(long)]
    pub quiet: bool,
}

/// Progress bars on stderr and one JSON object a line in `log.jsonl`.
struct Cli {
    bar: Option<ProgressBar>,
    log: RunLog,
    quiet: bool,
}

impl Observer for Cli {
    fn begin(&mut self, phase: &str, total: u64) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
        if !self.quiet {
            let b = ProgressBar::new(total);
            if let Ok(s) = ProgressStyle::with_template("{prefix:>24} [{bar:30}] {pos}/{len} {msg} ETA {eta}") {
                b.set_style(s.progress_chars("=> "));
            }
            b.set_prefix(phase.to_string());
            self.bar = Some(b);
        }
        self.log(&serde_json::json!({"event": "phase", "phase": phase, "total": total}));
    }
    fn advance(&mut self, done: u64, msg: &str) {
        if let Some(b) = &self.bar {
            b.set_position(done);
            b.set_message(msg.to_string());
        }
    }
    fn end(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
    }
    fn log(&mut self, record: &serde_json::Value) {
        self.log.write(record);
        if let Some(line) = RunLog::summary(record).filter(|_| !self.quiet) {
            match &self.bar {
                Some(b) => b.println(line),
                None => eprintln!("{line}"),
            }
        }
    }
}

pub fn run(a: RunArgs) -> anyhow::Result<()> {
    odip_agent::selftrain::single_threaded_kernels();
    let mut preset = Preset::named(&name(a.preset))?;
    if let Some(s) = a.seed {
        preset.seed = s;
    }
    if let Some(m) = a.mix_halves {
        preset.mix_halves = m;
    }
    if let Some(d) = a.eval_draws {
        preset.eval_draws = d;
    }
    if let Some(b) = a.pick_boxes {
        preset.pseudo.pick_boxes = b;
    }
    if let Some(b) = a.train_boxes {
        preset.pseudo.train_boxes = b;
    }
    if let Some(f) = a.steps_per_image {
        preset.convergence.steps_per_image = f;
    }
    if let Some(n) = a.max_steps {
        preset.convergence.max_steps = n;
    }
    if let Some(e) = a.early_stop {
        preset.convergence.early_stop = e;
    }
    if let Some(p) = &a.pretrained {
        // A checkpoint with the prototype-match logit brings it into every model of the run.
        let f0 = odip_agent::detect::FewShotModel::load(p).with_context(|| format!("reading --pretrained {}", p.display()))?;
        preset.detector.prototype_logit = f0.net.config().prototype_logit;
        preset.pretrained = odip_agent::selftrain::Pretrained::Checkpoint(p.clone());
    }
    if a.report_only && !a.out.join(odip_agent::selftrain::DB_FILE).is_file() {
        anyhow::bail!("--report-only: {} holds no run database to report on", a.out.display());
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let log = RunLog::open(&a.out.join("log.jsonl"))?;
    let observer = Cli { bar: None, log, quiet: a.quiet };
    let policy = super::grasp::make_policy(&name(a.grasp_policy), a.grasp_model.as_deref(), &CellConfig::default(), preset.seed)?;
    let policy_name = policy.name().to_string();
    let mut trainer = SelfTrainer::new(preset, &a.out, policy, Box::new(observer)).with_context(|| format!("opening the run in {}", a.out.display()))?;
    trainer.set_threads(a.threads);
    trainer.record_truth = !a.no_truth;
    let t0 = std::time::Instant::now();
    if !a.report_only {
        eprintln!("odip run --preset {} --out {} (grasp policy {policy_name}); stop any time, the same command resumes", name(a.preset), a.out.display());
        trainer.run()?;
    }
    let meta = report::RunMeta::here(&format!("odip run --preset {} --grasp-policy {}", name(a.preset), name(a.grasp_policy)), t0.elapsed().as_secs_f64());
    let files = report::write(&mut trainer, &meta)?;
    print!("{}", files.summary);
    println!("report: {}", files.markdown.display());
    Ok(())
}
