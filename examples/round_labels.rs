//! A diagnosis, not the method: re-runs one ODIP round of a finished run with other
//! labels on its UDO images, ground truth among them, and scores it on validation sets.
//!
//! ODIP's round trains `f_0` on the UDO images with the previous model's pseudo-labels
//! plus the MOA images with the robot's one-shot boxes. This tool keeps everything but
//! the UDO labels, so it says how much a round loses to its pseudo-labels and why:
//!
//! | `--labels` | UDO labels |
//! |---|---|
//! | `pseudo` | the round's own: the labeller's boxes above the one-shot-relative cutoff |
//! | `pseudo-true` | (truth used) only those pseudo-labels that match a true instance (IoU ≥ 0.5), their boxes as the labeller drew them |
//! | `pseudo-true-exact` | (truth used) the same objects, each with its true box |
//! | `truth-subset` | (truth used) as many true boxes as `pseudo-true` keeps, drawn at random |
//! | `truth` | (truth used) every true instance of the pile's category |
//! | `none` | no UDO image (MOA only) |
//!
//! The truth comes from the run database's evaluation-only table; the validation sets
//! (48 `ycb2d` and 48 `dense-ycb2d` images, seeds 555000 / 556000, the ones
//! `BASELINE_LR` was chosen on) are generated into `RUN/val/` on first use, disjoint
//! from the test sets. Scores average `--draws` draws of 3 robot supports a category.
//!
//! ```sh
//! odip run --preset quick --out out/run
//! cargo run --release --example round_labels -- --run out/run --labels truth --steps 600 --lr 2e-3
//! ```
use odip_agent::detect::{fine_tune_fsod, iou, Detection, FewShotModel, SupportSet, TrainConfig};
use odip_agent::selftrain::testsets::{dataset, score};
use odip_agent::selftrain::{candidates, mix, one_shot_score, relative_cutoff, training_set, Cutoff, Database, GorEntry, Preset};
use odip_env::cell::InstanceTruth;
use odip_env::dataset::DatasetKind;
use odip_env::image::RgbImage;
use odip_env::Category;
use rand::seq::IndexedRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

type Res<T> = Result<T, Box<dyn std::error::Error>>;

struct Args {
    run: PathBuf,
    stage: Option<usize>,
    labels: String,
    steps: usize,
    lr: f64,
    draws: u64,
    seed: u64,
}

fn args() -> Res<Args> {
    let mut a = Args { run: "out/run".into(), stage: None, labels: "pseudo".into(), steps: 200, lr: 5e-4, draws: 4, seed: 0 };
    let v: Vec<String> = std::env::args().skip(1).collect();
    for p in v.chunks(2) {
        let val = p.get(1).ok_or_else(|| format!("{} needs a value", p[0]))?;
        match p[0].as_str() {
            "--run" => a.run = val.into(),
            "--stage" => a.stage = Some(val.parse().map_err(|_| format!("--stage {val:?}: not a number"))?),
            "--labels" => a.labels = val.clone(),
            "--steps" => a.steps = val.parse().map_err(|_| format!("--steps {val:?}: not a number"))?,
            "--lr" => a.lr = val.parse().map_err(|_| format!("--lr {val:?}: not a number"))?,
            "--seed" => a.seed = val.parse().map_err(|_| format!("--seed {val:?}: not a number"))?,
            "--draws" => a.draws = val.parse().map_err(|_| format!("--draws {val:?}: not a number"))?,
            other => return Err(format!("unknown argument {other:?} (--run, --stage, --labels, --steps, --lr, --seed, --draws)").into()),
        }
    }
    const LABELS: [&str; 6] = ["pseudo", "pseudo-true", "pseudo-true-exact", "truth-subset", "truth", "none"];
    if !LABELS.contains(&a.labels.as_str()) {
        return Err(format!("--labels {:?}: expected one of {}", a.labels, LABELS.join(", ")).into());
    }
    Ok(a)
}

/// The run's database, opened with whichever named preset it was made with.
fn open(run: &std::path::Path) -> Res<(Database, Preset)> {
    let path = run.join(odip_agent::selftrain::DB_FILE);
    if !path.is_file() {
        return Err(format!("{}: no run database (run `odip run --out {}` first)", path.display(), run.display()).into());
    }
    for name in Preset::NAMES {
        let p = Preset::named(name)?;
        if let Ok(db) = Database::open(&path, &serde_json::to_string(&p)?) {
            return Ok((db, p));
        }
    }
    Err(format!("{}: made by none of the named presets", path.display()).into())
}

/// `k` robot close-ups of `category`.
fn supports(gors: &[GorEntry], category: Category, k: usize, rng: &mut ChaCha8Rng) -> Vec<RgbImage> {
    let v: Vec<&RgbImage> = gors.iter().filter(|g| g.category == category).flat_map(|g| g.supports.iter()).collect();
    v.choose_multiple(rng, k.min(v.len())).map(|x| (*x).clone()).collect()
}

/// True boxes (tight, xyxy) of the pile's category, heavily occluded ones left out.
fn truth(db: &Database, g: &GorEntry) -> Res<Vec<[f32; 4]>> {
    let t: Vec<InstanceTruth> = serde_json::from_str(&db.udo_truth(g.id)?.ok_or_else(|| format!("GOR {}: no stored truth", g.id))?)?;
    Ok(t.iter().filter(|i| i.category == g.category && !i.heavily_occluded).filter_map(|i| i.tight_box.map(|b| b.to_xyxy())).collect())
}

fn best_match(truth: &[[f32; 4]], b: &[f32; 4]) -> Option<([f32; 4], f32)> {
    truth.iter().map(|t| (*t, iou(t, b))).max_by(|x, y| x.1.total_cmp(&y.1))
}

fn main() -> Res<()> {
    odip_agent::selftrain::single_threaded_kernels();
    let a = args()?;
    let (db, p) = open(&a.run)?;
    let stage = a.stage.unwrap_or(p.stages);
    if stage < 1 || stage > p.stages {
        return Err(format!("--stage {stage}: expected 1..={}", p.stages).into());
    }
    // the stage's last round (all categories so far) and the round before it, the labeller
    let rounds = p.rounds();
    let i = rounds.iter().rposition(|r| r.stage == stage).ok_or_else(|| format!("stage {stage}: no round"))?;
    let known = p.categories[..rounds[i].known].to_vec();
    // the run's own f_0 (stored by the run; the shipped one for `quick` and `paper`)
    let f0 = match db.model("f0")? {
        Some(b) => FewShotModel::from_safetensors(&p.detector, &b)?,
        None => FewShotModel::shipped_base()?,
    };
    let (labeller_name, labeller) = match i.checked_sub(1) {
        None => ("f_0".to_string(), f0.try_clone()?),
        Some(j) => {
            let name = format!("odip/{}", rounds[j].label(&p));
            let blob = db.model(&name)?.ok_or_else(|| format!("the run has no model {name:?} yet"))?;
            (name, FewShotModel::from_safetensors(&p.detector, &blob)?)
        }
    };
    let gors = db.gors(stage, &known)?;
    let id = |g: &GorEntry| g.category.coco_id();
    let mut rng = ChaCha8Rng::seed_from_u64(mix(&[p.seed, 0x1abe1, stage as u64]));

    // the round's pseudo-labels, as compute_round makes them (cutoff from the one-shot boxes)
    let mut pseudo: Vec<(i64, Vec<Detection>)> = Vec::new();
    let mut cutoff = f32::NAN;
    if a.labels != "none" && a.labels != "truth" {
        let scores = gors
            .iter()
            .map(|g| {
                let sh = supports(&gors, g.category, p.shots, &mut rng);
                one_shot_score(&labeller, &g.moa, &sh, id(g), &g.one_shot.to_xyxy(), p.pseudo.nms_iou)
            })
            .collect::<Result<Vec<f32>, _>>()?;
        cutoff = match p.pseudo.cutoff {
            Cutoff::Fixed(s) => s,
            Cutoff::OneShotRelative { fraction, floor } => relative_cutoff(&scores, fraction, floor),
        };
        for g in &gors {
            let sh = supports(&gors, g.category, p.shots, &mut rng);
            let mut c: Vec<Detection> = candidates(&labeller, &g.udo, &sh, id(g), p.pseudo.nms_iou)?.into_iter().filter(|d| d.score >= cutoff).collect();
            c.sort_by(|x, y| y.score.total_cmp(&x.score));
            c.truncate(p.pseudo.max_per_image);
            pseudo.push((g.id, c));
        }
    }
    // label quality against the truth, then the variant's labels
    let (mut n, mut tp, mut inst, mut ious) = (0usize, 0usize, 0usize, Vec::new());
    let mut labels: Vec<(i64, Vec<Detection>)> = Vec::new();
    for (k, g) in gors.iter().enumerate() {
        let t = truth(&db, g)?;
        inst += t.len();
        let det = |b: [f32; 4]| Detection { bbox: b, score: 1.0, category_id: id(g) };
        let mine: Vec<Detection> = pseudo.get(k).map(|x| x.1.clone()).unwrap_or_default();
        let matched: Vec<(Detection, [f32; 4])> = mine
            .iter()
            .filter_map(|d| best_match(&t, &d.bbox).filter(|m| m.1 >= 0.5).map(|m| (d.clone(), m.0)))
            .collect();
        n += mine.len();
        tp += matched.len();
        ious.extend(mine.iter().filter_map(|d| best_match(&t, &d.bbox).map(|m| m.1).filter(|&v| v >= 0.5)));
        let l: Vec<Detection> = match a.labels.as_str() {
            "pseudo" => mine,
            "pseudo-true" => matched.into_iter().map(|m| m.0).collect(),
            "pseudo-true-exact" => matched.into_iter().map(|m| det(m.1)).collect(),
            "truth-subset" => {
                let mut r = ChaCha8Rng::seed_from_u64(mix(&[p.seed, 0x5b5e7, g.id as u64]));
                t.choose_multiple(&mut r, matched.len()).map(|b| det(*b)).collect()
            }
            "truth" => t.iter().map(|b| det(*b)).collect(),
            _ => Vec::new(),
        };
        labels.push((g.id, l));
    }
    let udo_boxes: usize = labels.iter().map(|l| l.1.len()).sum();
    if a.labels.starts_with("pseudo-true") {
        assert_eq!(udo_boxes, tp, "the variant keeps exactly the true pseudo-labels' objects");
    }
    if a.labels == "truth-subset" {
        // fewer where two pseudo-labels matched one instance
        assert!(udo_boxes <= tp, "{udo_boxes} true boxes drawn for {tp} true pseudo-labels");
    }
    if a.labels == "truth" {
        assert_eq!(udo_boxes, inst, "every true instance is a label");
    }
    ious.sort_by(f32::total_cmp);
    let q = |f: f64| ious.get(((ious.len().max(1) - 1) as f64 * f).round() as usize).copied().unwrap_or(f32::NAN);
    if !pseudo.is_empty() {
        println!(
            "pseudo-labels of {labeller_name} on {} UDO images: cutoff {cutoff:.3}, {n} boxes, precision {:.2}, recall {:.2}, IoU of the true ones q25/q50/q75 {:.2}/{:.2}/{:.2}",
            gors.len(),
            tp as f64 / n.max(1) as f64,
            tp as f64 / inst.max(1) as f64,
            q(0.25),
            q(0.5),
            q(0.75)
        );
    }

    // the round: f_0 fine-tuned on UDO (these labels) ⊕ MOA, then L steps on MOA at η
    let t0 = std::time::Instant::now();
    let with_udo = a.labels != "none";
    let set = training_set(&gors, &labels, with_udo, true);
    let pool = SupportSet { by_category: known.iter().map(|c| (c.coco_id(), gors.iter().filter(|g| g.category == *c).flat_map(|g| g.supports.clone()).collect())).collect() };
    let model = f0.try_clone()?;
    // the training draws (queries, supports, augmentation); `--seed` varies them alone
    let seed = mix(&[p.seed, 0x7a, stage as u64, a.seed]);
    let tc = TrainConfig { model: p.detector.clone(), steps: a.steps, lr: a.lr, warmup: p.convergence.warmup, shots: p.shots, seed, ..Default::default() };
    let r = fine_tune_fsod(&model, &tc, &set, Some(&pool), &mut |_, _| true)?;
    if p.moa_steps > 0 {
        let moa = training_set(&gors, &[], false, true);
        let tm = TrainConfig { model: p.detector.clone(), steps: p.moa_steps, lr: p.moa_lr, warmup: 0, cosine: false, shots: p.shots, seed: seed ^ 0x30a, ..Default::default() };
        fine_tune_fsod(&model, &tm, &moa, Some(&pool), &mut |_, _| true)?;
    }
    let train_s = t0.elapsed().as_secs_f64();

    let val = a.run.join("val");
    let quiet = |_: usize| {};
    let vy = dataset(&val.join("ycb2d"), DatasetKind::Ycb2d, 48, 555_000, 2, &quiet)?;
    let vd = dataset(&val.join("dense-ycb2d"), DatasetKind::DenseYcb2d, 48, 556_000, 2, &quiet)?;
    let mut aps = Vec::new();
    for draw in 0..a.draws.max(1) {
        let mut erng = ChaCha8Rng::seed_from_u64(mix(&[p.seed, 0xe7a1, 1000 + draw]));
        let sup = SupportSet { by_category: known.iter().map(|&c| (c.coco_id(), supports(&gors, c, p.shots, &mut erng))).collect() };
        let y = score(&model, &vy, &known, Some(&sup), 0)?.summary.ap * 100.0;
        let d = score(&model, &vd, &known, Some(&sup), 0)?.summary.ap * 100.0;
        aps.push((y, d));
    }
    assert!(aps.iter().all(|x| (0.0..=100.0).contains(&x.0) && (0.0..=100.0).contains(&x.1)), "AP out of range: {aps:?}");
    let mean = |f: fn(&(f64, f64)) -> f64| aps.iter().map(f).sum::<f64>() / aps.len() as f64;
    let w = r.losses.len().min(40);
    println!(
        "stage {stage}, labels {}, seed {}: {} UDO boxes + {} MOA boxes, {} steps at lr {}: validation AP {:.1} (YCB2D) / {:.1} (Dense), by support draw {} | loss {:.3} -> {:.3} (last {w}) | {train_s:.0} s training",
        a.labels,
        a.seed,
        udo_boxes,
        gors.len(),
        a.steps,
        a.lr,
        mean(|x| x.0),
        mean(|x| x.1),
        aps.iter().map(|x| format!("{:.1}/{:.1}", x.0, x.1)).collect::<Vec<_>>().join(" "),
        r.losses[0],
        r.losses[r.losses.len() - w..].iter().sum::<f32>() / w as f32,
    );
    Ok(())
}
