//! A diagnosis, not the method: re-runs one ODIP round of a finished run with other
//! labels on its UDO images, ground truth among them, and scores it on validation sets.
//!
//! ODIP's round trains `f_0` on the UDO images with the previous model's pseudo-labels
//! plus the MOA images with the robot's one-shot boxes. This tool keeps everything but
//! the UDO labels, so it says how much a round loses to its pseudo-labels and why:
//!
//! | `--labels` | UDO labels |
//! |---|---|
//! | `pseudo` | the round's own, exactly as the run made them (same supports, cutoff and filter) |
//! | `pseudo-true` | (truth used) only those pseudo-labels that match a true instance (IoU ≥ 0.5, one to one, best score first), their boxes as the labeller drew them |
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
//! Training runs a fixed `--steps` at peak rate `--lr` (defaults: the round's step
//! budget, `Convergence::budget` of its training images, and the preset's `lr`),
//! without the round's early stop, then the preset's
//! `L` MOA steps at `η`. `--horizon H` stretches the cosine over `H` steps while training
//! still stops after `--steps`, as a round stopped early by its convergence rule (whose
//! cosine runs over its budget) does. `--seed` varies the training draws; no seed
//! repeats the run's own round exactly, so compare rows of this tool with each other,
//! over several seeds.
//!
//! `--train-boxes yes|no` trains the UDO labels with their boxes or position-only
//! (`PseudoLabelConfig::train_boxes`; default: the run's preset). `--f0 PATH` starts
//! the round from another pretrained checkpoint, which is also the labeller at stage 1
//! (the round a candidate `f_0` would make on the same GORs).
//! `--labeller f0` labels the round's UDO images with `f_0` instead of the previous
//! round's model (the stages without their chain). `--support-choice random|validated|validated:C:R` overrides the preset's
//! [`SupportChoice`] (the labeller's supports and the scoring draws');
//! `--ignore-below F` trains the labels scoring below `F` × the round's cutoff as
//! ignored regions (neither positive nor background); `--hue`, `--grey` and
//! `--support-scale` set the round's augmentation (`TrainConfig`; 0 in the presets).
//!
//! ```sh
//! odip run --preset quick --out out/run
//! cargo run --release --example round_labels -- --run out/run --labels truth --steps 600 --lr 2e-3
//! ```
use odip_agent::detect::{fine_tune_fsod, iou, Detection, FewShotModel, SupportSet, TrainConfig};
use odip_agent::selftrain::seeds::salt;
use odip_agent::selftrain::testsets::{dataset, score};
use odip_agent::selftrain::{
    mix, one_shot_score, pseudo_label, relative_cutoff, round_supports, training_set, Cutoff, Database, GorEntry, Preset, SupportChoice, SupportChooser,
};
use odip_env::cell::InstanceTruth;
use odip_env::dataset::DatasetKind;
use odip_env::image::RgbImage;
use rand::seq::IndexedRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

type Res<T> = Result<T, Box<dyn std::error::Error>>;

struct Args {
    stage: Option<usize>,
    labels: String,
    /// `None`: the round's budget
    steps: Option<usize>,
    lr: f64,
    draws: u64,
    seed: u64,
    horizon: Option<usize>,
    ignore_below: Option<f32>,
    aug: [f32; 3],
    support_choice: Option<SupportChoice>,
    f0_labels: bool,
    /// `--train-boxes yes|no`: overrides the preset's `pseudo.train_boxes`
    train_boxes: Option<bool>,
    /// `--f0 PATH`: another pretrained checkpoint as `f_0` (the round's start and, at stage 1, its labeller)
    f0: Option<PathBuf>,
}

fn args(p: &Preset) -> Res<Args> {
    let mut a = Args {
        stage: None,
        labels: "pseudo".into(),
        steps: None,
        lr: p.convergence.lr,
        draws: 4,
        seed: 0,
        horizon: None,
        ignore_below: None,
        aug: [0.0; 3],
        support_choice: None,
        f0_labels: false,
        train_boxes: None,
        f0: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        const FLAGS: [&str; 16] = [
            "--run",
            "--stage",
            "--labels",
            "--steps",
            "--lr",
            "--seed",
            "--draws",
            "--horizon",
            "--ignore-below",
            "--hue",
            "--grey",
            "--support-scale",
            "--support-choice",
            "--labeller",
            "--train-boxes",
            "--f0",
        ];
        if !FLAGS.contains(&flag.as_str()) {
            return Err(format!("unknown argument {flag:?} (expected {})", FLAGS.join(", ")).into());
        }
        let val = it.next().filter(|v| !v.starts_with("--")).ok_or_else(|| format!("{flag} needs a value"))?;
        let num = |v: &str| v.parse::<u64>().map_err(|_| format!("{flag} {v:?}: not a whole number"));
        match flag.as_str() {
            "--run" => {} // read first, by run_dir
            "--stage" => a.stage = Some(num(&val)? as usize),
            "--labels" => a.labels = val,
            "--steps" => a.steps = Some(num(&val)? as usize),
            "--lr" => a.lr = val.parse().ok().filter(|l: &f64| *l > 0.0 && l.is_finite()).ok_or_else(|| format!("--lr {val:?}: not a positive number"))?,
            "--seed" => a.seed = num(&val)?,
            "--horizon" => a.horizon = Some(num(&val)? as usize),
            "--hue" => a.aug[0] = val.parse().map_err(|_| "--hue: not a number")?,
            "--grey" => a.aug[1] = val.parse().map_err(|_| "--grey: not a number")?,
            "--support-scale" => a.aug[2] = val.parse().map_err(|_| "--support-scale: not a number")?,
            "--support-choice" => a.support_choice = Some(val.parse().map_err(|e| format!("--support-choice: {e}"))?),
            "--train-boxes" => {
                a.train_boxes = match val.as_str() {
                    "yes" => Some(true),
                    "no" => Some(false),
                    _ => return Err(format!("--train-boxes {val:?}: expected yes or no").into()),
                }
            }
            "--labeller" => {
                a.f0_labels = match val.as_str() {
                    "f0" => true,
                    "previous" => false,
                    _ => return Err(format!("--labeller {val:?}: expected f0 or previous").into()),
                }
            }
            "--f0" => a.f0 = Some(val.into()),
            "--ignore-below" => a.ignore_below = Some(val.parse().map_err(|_| format!("--ignore-below {val:?}: not a number"))?),
            _ => a.draws = num(&val)?,
        }
    }
    if let (Some(h), Some(s)) = (a.horizon, a.steps) {
        if h < s {
            return Err(format!("--horizon {h}: less than --steps {s}").into());
        }
    }
    if a.steps == Some(0) || a.draws == 0 {
        return Err(format!("--steps {:?} / --draws {}: need at least 1", a.steps, a.draws).into());
    }
    const LABELS: [&str; 6] = ["pseudo", "pseudo-true", "pseudo-true-exact", "truth-subset", "truth", "none"];
    if !LABELS.contains(&a.labels.as_str()) {
        return Err(format!("--labels {:?}: expected one of {}", a.labels, LABELS.join(", ")).into());
    }
    Ok(a)
}

/// `--run DIR` (read first: the other defaults come from the run's preset).
fn run_dir() -> Res<PathBuf> {
    let v: Vec<String> = std::env::args().collect();
    Ok(match v.iter().position(|x| x == "--run") {
        Some(i) => v.get(i + 1).filter(|d| !d.starts_with("--")).ok_or("--run needs a value")?.into(),
        None => "out/run".into(),
    })
}

/// The run's database, opened with whichever named preset it was made with.
fn open(run: &std::path::Path) -> Res<(Database, Preset)> {
    let path = run.join(odip_agent::selftrain::DB_FILE);
    if !path.is_file() {
        return Err(format!("{}: no run database (run `odip run --out {}` first)", path.display(), run.display()).into());
    }
    for name in Preset::NAMES {
        let p = Preset::named(name)?;
        match Database::open(&path, &serde_json::to_string(&p)?) {
            Ok(db) => return Ok((db, p)),
            // a run still going: say so, not "made by none of the presets"
            Err(e @ odip_agent::AgentError::Busy(_)) => return Err(e.into()),
            Err(_) => {}
        }
    }
    // a named preset with overrides (`odip run --pretrained`, `--eval-draws`, ...): the stored one
    let json = Database::stored_preset(&path)?;
    let p: Preset = serde_json::from_str(&json).map_err(|e| format!("{}: its preset does not parse: {e}", path.display()))?;
    Ok((Database::open(&path, &json)?, p))
}

/// True boxes (tight, xyxy) of the pile's category, heavily occluded ones left out.
fn truth(db: &Database, g: &GorEntry) -> Res<Vec<[f32; 4]>> {
    let t: Vec<InstanceTruth> = serde_json::from_str(&db.udo_truth(g.id)?.ok_or_else(|| format!("GOR {}: no stored truth", g.id))?)?;
    Ok(t.iter().filter(|i| i.category == g.category && !i.heavily_occluded).filter_map(|i| i.tight_box.map(|b| b.to_xyxy())).collect())
}

/// Labels matched to true boxes at IoU ≥ 0.5, one to one, best score first (the rule
/// of the report's `PseudoQuality`): `(label, its true box, IoU)`.
fn one_to_one(labels: &[Detection], truth: &[[f32; 4]]) -> Vec<(Detection, [f32; 4], f32)> {
    let mut used = vec![false; truth.len()];
    let mut order: Vec<&Detection> = labels.iter().collect();
    order.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut out = Vec::new();
    for d in order {
        let best = truth.iter().enumerate().filter(|(j, _)| !used[*j]).map(|(j, t)| (j, iou(t, &d.bbox))).max_by(|x, y| x.1.total_cmp(&y.1));
        if let Some((j, v)) = best.filter(|b| b.1 >= 0.5) {
            used[j] = true;
            out.push((*d, truth[j], v));
        }
    }
    out
}

fn main() -> Res<()> {
    odip_agent::selftrain::single_threaded_kernels();
    let run = run_dir()?;
    let (db, mut p) = open(&run)?;
    let a = args(&p)?;
    if let Some(t) = a.train_boxes {
        p.pseudo.train_boxes = t;
    }
    if let Some(c) = a.support_choice {
        c.validate(p.shots)?;
        p.support_choice = c;
    }
    let stage = a.stage.unwrap_or(p.stages);
    if stage < 1 || stage > p.stages {
        return Err(format!("--stage {stage}: expected 1..={}", p.stages).into());
    }
    // the stage's last round (all categories so far) and the round before it, the labeller
    let rounds = p.rounds();
    let i = rounds.iter().rposition(|r| r.stage == stage).ok_or_else(|| format!("stage {stage}: no round"))?;
    let known = p.categories[..rounds[i].known].to_vec();
    // the run's own f_0 (stored by the run; the shipped one for `quick` and `paper`)
    let f0 = match (&a.f0, db.model("f0")?) {
        (Some(path), _) => {
            let m = FewShotModel::load(path).map_err(|e| format!("--f0 {}: {e}", path.display()))?;
            if m.net.config() != &p.detector {
                return Err(format!("--f0 {}: its detector config {:?} is not the run's {:?}", path.display(), m.net.config(), p.detector).into());
            }
            m
        }
        (None, Some(b)) => FewShotModel::from_safetensors(&p.detector, &b)?,
        (None, None) => FewShotModel::shipped_base()?,
    };
    // `--labeller f0`: f_0 labels every round (no chain of stages)
    let (labeller_name, labeller) = match i.checked_sub(1).filter(|_| !a.f0_labels) {
        None => ("f_0".to_string(), f0.try_clone()?),
        Some(j) => {
            let name = format!("odip/{}", rounds[j].label(&p));
            let blob = db.model(&name)?.ok_or_else(|| format!("the run has no model {name:?} yet"))?;
            (name, FewShotModel::from_safetensors(&p.detector, &blob)?)
        }
    };
    let gors = db.gors(stage, &known)?;
    let id = |g: &GorEntry| g.category.coco_id();
    let known_n = rounds[i].known as u64;

    // the round's pseudo-labels, exactly as the run made them (compute_round, Joint
    // variant): the same support streams, the same cutoff rule, pseudo_label itself
    let mut pseudo: Vec<(i64, Vec<Detection>)> = Vec::new();
    let mut cutoff = f32::NAN;
    if a.labels != "none" && a.labels != "truth" {
        let mut rng = ChaCha8Rng::seed_from_u64(mix(&[p.seed, salt::PSEUDO, stage as u64, known_n, 0]));
        let udo_shots: Vec<Vec<RgbImage>> = round_supports(&labeller, &gors, &p, &mut rng)?.into_iter().map(|x| x.1).collect();
        cutoff = match p.pseudo.cutoff {
            Cutoff::Fixed(s) => s,
            Cutoff::OneShotRelative { fraction, floor } => {
                let mut mrng = ChaCha8Rng::seed_from_u64(mix(&[p.seed, salt::CUTOFF, stage as u64, known_n, 0]));
                let moa_shots: Vec<Vec<RgbImage>> = if p.support_choice.is_random() {
                    round_supports(&labeller, &gors, &p, &mut mrng)?.into_iter().map(|x| x.1).collect()
                } else {
                    udo_shots.clone()
                };
                let scores = gors
                    .iter()
                    .zip(&moa_shots)
                    .map(|(g, sh)| one_shot_score(&labeller, &g.moa, sh, id(g), &g.one_shot.to_xyxy(), p.pseudo.nms_iou))
                    .collect::<Result<Vec<f32>, _>>()?;
                relative_cutoff(&scores, fraction, floor)
            }
        };
        for (g, sh) in gors.iter().zip(&udo_shots) {
            pseudo.push((g.id, pseudo_label(&labeller, &g.udo, sh, id(g), &p.pseudo, cutoff)?));
        }
    }
    // label quality against the truth (one-to-one, greedy by score, as the report's),
    // then the variant's labels
    let needs_truth = !matches!(a.labels.as_str(), "pseudo" | "none");
    let (mut n, mut tp, mut inst, mut ious, mut scored) = (0usize, 0usize, 0usize, Vec::new(), true);
    let mut labels: Vec<(i64, Vec<Detection>)> = Vec::new();
    for (k, g) in gors.iter().enumerate() {
        let mine: Vec<Detection> = pseudo.get(k).map(|x| x.1.clone()).unwrap_or_default();
        let t = match truth(&db, g) {
            Ok(t) => t,
            Err(e) if needs_truth => return Err(e),
            Err(_) => {
                scored = false;
                labels.push((g.id, mine));
                continue;
            }
        };
        inst += t.len();
        let det = |b: [f32; 4]| Detection { bbox: b, score: 1.0, category_id: id(g) };
        let matched = one_to_one(&mine, &t);
        n += mine.len();
        tp += matched.len();
        ious.extend(matched.iter().map(|m| m.2));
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
    ious.sort_by(f32::total_cmp);
    let q = |f: f64| ious.get(((ious.len().max(1) - 1) as f64 * f).round() as usize).copied().unwrap_or(f32::NAN);
    if !pseudo.is_empty() && scored {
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
    let mut set = training_set(&gors, &labels, with_udo, true, false, !p.pseudo.train_boxes);
    if let Some(f) = a.ignore_below {
        // labels scoring below f × the cutoff: ignored regions, neither positive nor negative
        let thr = f * cutoff;
        // the annotation's xywh as training_set writes it
        let xywh = |b: [f32; 4]| [b[0] as f64, b[1] as f64, (b[2] - b[0]) as f64, (b[3] - b[1]) as f64].map(f64::to_bits);
        let low: std::collections::BTreeSet<(u64, [u64; 4])> =
            labels.iter().flat_map(|(id, l)| l.iter().filter(|d| d.score < thr).map(move |d| (2 * *id as u64, xywh(d.bbox)))).collect();
        let mut n = 0;
        for an in &mut set.coco.annotations {
            if an.image_id % 2 == 0 && low.contains(&(an.image_id, an.bbox.map(f64::to_bits))) {
                an.ignore = 1;
                n += 1;
            }
        }
        println!("ignore-below {f} x cutoff = {thr:.3}: {n} of {} UDO labels ignored", labels.iter().map(|l| l.1.len()).sum::<usize>());
    }
    let pool = SupportSet {
        by_category: known.iter().map(|c| (c.coco_id(), gors.iter().filter(|g| g.category == *c).flat_map(|g| g.supports.clone()).collect())).collect(),
    };
    let steps = a.steps.unwrap_or_else(|| p.convergence.budget(set.coco.images.len()));
    if let Some(h) = a.horizon.filter(|&h| h < steps) {
        return Err(format!("--horizon {h}: less than the round's {steps} steps").into());
    }
    let model = f0.try_clone()?;
    // the training draws (queries, supports, augmentation); `--seed` varies them alone
    let seed = mix(&[p.seed, salt::TRAIN, stage as u64, a.seed]);
    // the schedule's cosine runs over `--horizon` steps (default: `--steps`); training
    // stops after `--steps`, as a round stopped early by its convergence rule does
    let tc = TrainConfig {
        model: p.detector.clone(),
        steps: a.horizon.unwrap_or(steps),
        lr: a.lr,
        warmup: p.convergence.warmup,
        shots: p.shots,
        seed,
        // as the round itself (selftrain::jobs::compute_round)
        positive_episodes: p.positive_episodes,
        mix_halves: p.mix_halves,
        hue: a.aug[0],
        grey: a.aug[1],
        support_scale: a.aug[2],
        ..Default::default()
    };
    let r = fine_tune_fsod(&model, &tc, &set, Some(&pool), &mut |s, _| s + 1 < steps)?;
    if p.moa_steps > 0 {
        let moa = training_set(&gors, &[], false, true, false, false);
        let tm = TrainConfig {
            model: p.detector.clone(),
            steps: p.moa_steps,
            lr: p.moa_lr,
            warmup: 0,
            cosine: false,
            shots: p.shots,
            seed: seed ^ salt::MOA_STEPS,
            positive_episodes: p.positive_episodes,
            ..Default::default()
        };
        fine_tune_fsod(&model, &tm, &moa, Some(&pool), &mut |_, _| true)?;
    }
    let train_s = t0.elapsed().as_secs_f64();

    let val = run.join("val");
    let quiet = |_: usize| {};
    let vy = dataset(&val.join("ycb2d"), DatasetKind::Ycb2d, 48, 555_000, 2, &quiet)?;
    let vd = dataset(&val.join("dense-ycb2d"), DatasetKind::DenseYcb2d, 48, 556_000, 2, &quiet)?;
    let mut aps = Vec::new();
    let mut chooser = SupportChooser::new(&model, &gors);
    for draw in 0..a.draws.max(1) {
        let mut erng = ChaCha8Rng::seed_from_u64(mix(&[p.seed, salt::EVAL, 1000 + draw]));
        let by_category = known.iter().map(|&c| Ok((c.coco_id(), chooser.choose(c, p.shots, p.support_choice, &mut erng)?))).collect::<Res<_>>()?;
        let sup = SupportSet { by_category };
        let y = score(&model, &vy, &known, Some(&sup), 0)?.summary.ap * 100.0;
        let d = score(&model, &vd, &known, Some(&sup), 0)?.summary.ap * 100.0;
        aps.push((y, d));
    }
    // COCO's -1 (a category without an instance) would read -100 here
    assert!(aps.iter().all(|x| (-100.0..=100.0).contains(&x.0) && (-100.0..=100.0).contains(&x.1)), "AP out of range: {aps:?}");
    let mean = |f: fn(&(f64, f64)) -> f64| aps.iter().map(f).sum::<f64>() / aps.len() as f64;
    let w = r.losses.len().min(40);
    println!(
        "stage {stage}, labels {}, seed {}: {} UDO boxes + {} MOA boxes, {} steps at lr {}{}: validation AP {:.1} (YCB2D) / {:.1} (Dense), by support draw {} | loss {:.3} -> {:.3} (last {w}) | {train_s:.0} s training",
        a.labels,
        a.seed,
        udo_boxes,
        gors.len(),
        steps,
        a.lr,
        a.horizon.map_or(String::new(), |h| format!(" (cosine over {h})")),
        mean(|x| x.0),
        mean(|x| x.1),
        aps.iter().map(|x| format!("{:.1}/{:.1}", x.0, x.1)).collect::<Vec<_>>().join(" "),
        r.losses.first().copied().unwrap_or(f32::NAN),
        r.losses[r.losses.len() - w..].iter().sum::<f32>() / w as f32,
    );
    Ok(())
}
