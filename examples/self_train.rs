//! The main job from Rust: ODIP's staged self-training (Algorithm 1) with your own grasp
//! policy. Runs the `smoke` preset (seconds) into `out/self_train`, prints each stage's
//! AP and the report's path; `--preset quick` runs the README's main job.
//!
//! `cargo run --release --example self_train [-- --preset quick]`
use odip_agent::selftrain::{report, Observer, Preset, SelfTrainer};
use odip_agent::{GraspCandidate, GraspPolicy, TopDownPolicy};
use odip_env::cell::ReachEnvelope;
use odip_env::Observation;

/// The built-in top-down policy, counting how often the trainer asks it for grasps.
struct Counting {
    inner: TopDownPolicy,
    calls: std::rc::Rc<std::cell::Cell<usize>>,
}

impl GraspPolicy for Counting {
    fn name(&self) -> &str {
        "counting-top-down"
    }
    fn propose(&mut self, obs: &Observation, envelope: &ReachEnvelope) -> odip_agent::Result<Vec<GraspCandidate>> {
        self.calls.set(self.calls.get() + 1);
        self.inner.propose(obs, envelope)
    }
}

/// Prints each finished round.
struct Print;
impl Observer for Print {
    fn log(&mut self, r: &serde_json::Value) {
        if r["event"] == "round" {
            println!("{}: YCB2D AP {:.3}, Dense AP {:.3}", r["name"].as_str().unwrap_or(""), r["ycb2d_ap"], r["dense_ap"]);
        }
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let name = args.iter().position(|a| a == "--preset").and_then(|i| args.get(i + 1)).map(String::as_str).unwrap_or("smoke");
    let preset = Preset::named(name)?;
    let out = std::path::PathBuf::from(format!("out/self_train_{name}"));
    let calls = std::rc::Rc::new(std::cell::Cell::new(0));
    let policy = Box::new(Counting { inner: TopDownPolicy::default(), calls: calls.clone() });
    let t0 = std::time::Instant::now();
    let mut trainer = SelfTrainer::new(preset, &out, policy, Box::new(Print))?;
    let rounds = trainer.run()?;
    let files = report::write(&mut trainer, &report::RunMeta::here(&format!("cargo run --example self_train -- --preset {name}"), t0.elapsed().as_secs_f64()))?;
    assert_eq!(rounds.len(), trainer.preset().rounds().len(), "one result a round");
    assert!(rounds.iter().all(|r| (0.0..=1.0).contains(&r.dense.summary.ap)));
    println!("the policy was asked for grasps {} times (0 when resumed from a finished run)", calls.get());
    println!("{} rounds; report {} (rerun: everything is resumed from {})", rounds.len(), files.markdown.display(), trainer.database().path().display());
    Ok(())
}
