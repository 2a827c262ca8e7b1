//! A diagnosis: scores the models a finished run stored (its rounds, the ablation's,
//! `f_0`) on validation sets, with the supports picked by a rule of your choice.
//!
//! A round is scored in the run with `eval_draws` draws of the robot's supports; this
//! tool re-scores the stored model on the validation sets of `examples/round_labels.rs`
//! (48 `ycb2d` + 48 `dense-ycb2d` images, seeds 555000 / 556000, generated into
//! `RUN/val/` on first use, disjoint from the test sets), so that support rules are
//! compared without looking at the test sets. Supports come from the GORs of the
//! model's stage (all categories it knows), `--draws` draws, each from the stream
//! `mix([seed, EVAL, 1000 + draw])` as in `round_labels`.
//!
//! ```sh
//! odip run --preset quick --out out/run
//! cargo run --release --example score_rounds -- --run out/run --models odip/1,odip/4,f0@1 --choice random
//! cargo run --release --example score_rounds -- --run out/run --models odip/1,odip/4 --choice validated:40:8
//! ```
//!
//! `--models`: stored names (`odip/2`, `udo-only/1`, `moa-only/2`, ...), or `f0@S` for
//! the run's `f_0` with the supports of stage `S`. `--choice`: `random`, `validated`
//! (the presets' 40 candidates and 8 references) or `validated:C:R`. `--shots K`
//! (default: the preset's `k`).
use odip_agent::detect::{FewShotModel, SupportSet};
use odip_agent::selftrain::seeds::salt;
use odip_agent::selftrain::testsets::{dataset, score};
use odip_agent::selftrain::{mix, Database, Preset, SupportChoice, SupportChooser};
use odip_env::dataset::DatasetKind;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

type Res<T> = Result<T, Box<dyn std::error::Error>>;

struct Args {
    run: PathBuf,
    models: Vec<String>,
    choice: SupportChoice,
    shots: Option<usize>,
    draws: u64,
}

fn args() -> Res<Args> {
    let mut a = Args { run: "out/run".into(), models: vec![], choice: SupportChoice::Random, shots: None, draws: 4 };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        const FLAGS: [&str; 5] = ["--run", "--models", "--choice", "--shots", "--draws"];
        if !FLAGS.contains(&flag.as_str()) {
            return Err(format!("unknown argument {flag:?} (expected {})", FLAGS.join(", ")).into());
        }
        let val = it.next().filter(|v| !v.starts_with("--")).ok_or_else(|| format!("{flag} needs a value"))?;
        let num = |v: &str| v.parse::<usize>().map_err(|_| format!("{flag} {v:?}: not a whole number"));
        match flag.as_str() {
            "--run" => a.run = val.into(),
            "--models" => a.models = val.split(',').map(String::from).collect(),
            "--shots" => a.shots = Some(num(&val)?).filter(|&k| k > 0),
            "--draws" => a.draws = num(&val)? as u64,
            _ => a.choice = val.parse().map_err(|e| format!("--choice: {e}"))?,
        }
    }
    if a.models.is_empty() || a.draws == 0 {
        return Err("--models needs at least one name and --draws at least 1".into());
    }
    Ok(a)
}

fn main() -> Res<()> {
    odip_agent::selftrain::single_threaded_kernels();
    let a = args()?;
    let path = a.run.join(odip_agent::selftrain::DB_FILE);
    if !path.is_file() {
        return Err(format!("{}: no run database", path.display()).into());
    }
    let json = Database::stored_preset(&path)?;
    let p: Preset = serde_json::from_str(&json)?;
    let db = Database::open(&path, &json)?;
    let k = a.shots.unwrap_or(p.shots);
    a.choice.validate(k)?;
    let val = a.run.join("val");
    let quiet = |_: usize| {};
    let vy = dataset(&val.join("ycb2d"), DatasetKind::Ycb2d, 48, 555_000, 2, &quiet)?;
    let vd = dataset(&val.join("dense-ycb2d"), DatasetKind::DenseYcb2d, 48, 556_000, 2, &quiet)?;
    let rounds = p.rounds();
    for name in &a.models {
        // the round whose GORs give the supports: `f0@S`, else the name's last part
        // (`2`, or `1.2` in a sequential first stage: stage 1 with two categories)
        let round_of = |s: &str| {
            let bad = || format!("{name:?}: no round in the name (expected e.g. odip/2, odip/1.2 or f0@2)");
            let mut parts = s.split('.');
            let stage = parts.next().and_then(|x| x.parse::<usize>().ok()).ok_or_else(bad)?;
            let known = parts.next().map(|x| x.parse::<usize>().map_err(|_| bad())).transpose()?;
            let r = rounds.iter().rev().find(|r| r.stage == stage && known.is_none_or(|k| r.known == k));
            r.ok_or_else(|| format!("{name:?}: the preset has no such round"))
        };
        let (r, model) = match name.strip_prefix("f0@") {
            Some(s) => {
                let m = match db.model("f0")? {
                    Some(b) => FewShotModel::from_safetensors(&p.detector, &b)?,
                    None => FewShotModel::shipped_base()?,
                };
                (round_of(s)?, m)
            }
            None => {
                let blob = db.model(name)?.ok_or_else(|| format!("the run has no model {name:?}"))?;
                (round_of(name.rsplit('/').next().unwrap_or(""))?, FewShotModel::from_safetensors(&p.detector, &blob)?)
            }
        };
        let stage = r.stage;
        let known = p.categories[..r.known].to_vec();
        let gors = db.gors(stage, &known)?;
        let t0 = std::time::Instant::now();
        let mut aps = Vec::new();
        let mut chooser = SupportChooser::new(&model, &gors);
        for draw in 0..a.draws {
            let mut erng = ChaCha8Rng::seed_from_u64(mix(&[p.seed, salt::EVAL, 1000 + draw]));
            let by_category = known.iter().map(|&c| Ok((c.coco_id(), chooser.choose(c, k, a.choice, &mut erng)?))).collect::<Res<_>>()?;
            let sup = SupportSet { by_category };
            let y = score(&model, &vy, &known, Some(&sup), 0)?.summary.ap * 100.0;
            let d = score(&model, &vd, &known, Some(&sup), 0)?.summary.ap * 100.0;
            aps.push((y, d));
        }
        // COCO's -1 (a category without an instance) would read -100 here
        assert!(aps.iter().all(|x| (0.0..=100.0).contains(&x.0) && (0.0..=100.0).contains(&x.1)), "AP out of range: {aps:?}");
        let mean = |f: fn(&(f64, f64)) -> f64| aps.iter().map(f).sum::<f64>() / aps.len() as f64;
        println!(
            "{name}: {:?}, k = {k}: validation AP {:.1} (YCB2D) / {:.1} (Dense), by draw {} | {:.0} s",
            a.choice,
            mean(|x| x.0),
            mean(|x| x.1),
            aps.iter().map(|x| format!("{:.1}/{:.1}", x.0, x.1)).collect::<Vec<_>>().join(" "),
            t0.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
