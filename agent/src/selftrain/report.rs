//! The run's report: `results.md` (tables laid out like the paper's), `results.json`,
//! `plot.png` and `plot.svg` (AP against stage, baselines as reference lines) and contact sheets of
//! predictions and pseudo-labels per round, all from the run database.
use odip_env::image::PixelBox;
use odip_env::Category;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

use super::results::{BaselineResult, RoundResult, Variant};
use super::testsets::TestScore;
use super::trainer::SelfTrainer;
use crate::detect::{draw_detections, xywh_to_xyxy, Detection, ImageSet};
use crate::error::{AgentError, Result};
use crate::plot::{grid, palette, titled, LineChart, RefLine, Series};

/// Where and when a report was made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunMeta {
    pub command: String,
    /// UTC, `YYYY-MM-DD HH:MM`.
    pub date: String,
    pub machine: String,
    /// Wall seconds of the invocation that wrote the report.
    pub seconds: f64,
    /// Wall seconds of the whole run (its finished invocations, summed).
    #[serde(default)]
    pub run_seconds: Option<f64>,
}

impl RunMeta {
    /// This machine, now.
    pub fn here(command: &str, seconds: f64) -> RunMeta {
        RunMeta { command: command.into(), date: utc_now(), machine: machine(), seconds, run_seconds: None }
    }
}

/// `2026-12-25 08:37 UTC`: when a report was written.
fn utc_now() -> String {
    let t = time::OffsetDateTime::now_utc();
    format!("{:04}-{:02}-{:02} {:02}:{:02} UTC", t.year(), u8::from(t.month()), t.day(), t.hour(), t.minute())
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split(':').nth(1)).map(|s| s.trim().to_string()))
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let mem = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| s.lines().next().and_then(|l| l.split_whitespace().nth(1)).and_then(|k| k.parse::<f64>().ok()))
        .map(|kb| format!(", {:.0} GiB", kb / 1024.0 / 1024.0))
        .unwrap_or_default();
    format!("{cpu}, {cores} cores{mem}, {} {}, no GPU used", std::env::consts::OS, std::env::consts::ARCH)
}

/// The files [`write`] made, and a short text summary for the terminal.
pub struct ReportFiles {
    pub markdown: PathBuf,
    pub json: PathBuf,
    pub plot: PathBuf,
    pub sheets: Vec<PathBuf>,
    pub summary: String,
}

/// One of the four claims, checked on the run's numbers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Claim {
    pub claim: String,
    /// `None` when the run lacks the rows to decide.
    pub holds: Option<bool>,
    pub evidence: String,
}

/// Everything `results.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Results {
    pub meta: RunMeta,
    pub preset: super::preset::Preset,
    pub grasp_policy: String,
    pub gors: usize,
    pub one_shot_iou_median: Option<f32>,
    /// GORs whose pick box the robot found, and those boxes' median IoU against the
    /// grasped object's tight box in the UDO image (evaluation only).
    #[serde(default)]
    pub pick_boxes: usize,
    #[serde(default)]
    pub pick_iou_median: Option<f32>,
    pub odip: Vec<RoundResult>,
    pub udo_only: Vec<RoundResult>,
    pub moa_only: Vec<RoundResult>,
    pub baselines: Vec<BaselineResult>,
    pub claims: Vec<Claim>,
}

fn pct(v: f64) -> String {
    if v < 0.0 || v.is_nan() {
        "-".into()
    } else {
        format!("{:.1}", 100.0 * v)
    }
}

/// AP in percent, with the range over the support draws when there were several:
/// `20.5 (18.6–22.5)`.
fn ap_draws(s: &TestScore) -> String {
    match s.draw_range() {
        Some((lo, hi)) => format!("{} ({}–{})", pct(s.summary.ap), pct(lo), pct(hi)),
        None => pct(s.summary.ap),
    }
}

fn cat_ap(s: &TestScore, c: Category) -> f64 {
    s.summary.per_category.iter().find(|x| x.category_id == c.coco_id()).map(|x| x.ap).unwrap_or(-1.0)
}

fn full_stage(r: &RoundResult, p: &super::preset::Preset) -> bool {
    r.categories.len() == p.categories.len()
}

/// Bootstrap resamples of the stage slope, and their seed (fixed: the same run gives the
/// same interval).
const SLOPE_RESAMPLES: usize = 2000;
const SLOPE_SEED: u64 = 0x5109e;

/// The least-squares slope of `ys` over `xs` (0 when the xs do not vary).
fn slope(xs: &[f64], ys: &[f64]) -> f64 {
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    let sxy: f64 = xs.iter().zip(ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    if sxx <= 0.0 {
        0.0
    } else {
        sxy / sxx
    }
}

/// The 95 % percentile interval of the slope over `resamples` resamples of the
/// `(x, y)` pairs with replacement (resamples whose xs do not vary are drawn again).
fn slope_interval(xs: &[f64], ys: &[f64], resamples: usize, seed: u64) -> (f64, f64) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n = xs.len();
    let mut v = Vec::with_capacity(resamples);
    while v.len() < resamples {
        let idx: Vec<usize> = (0..n).map(|_| rng.random_range(0..n)).collect();
        if idx.iter().all(|&i| xs[i] == xs[idx[0]]) {
            continue;
        }
        let (a, b): (Vec<f64>, Vec<f64>) = idx.iter().map(|&i| (xs[i], ys[i])).unzip();
        v.push(slope(&a, &b));
    }
    v.sort_by(f64::total_cmp);
    (v[(0.025 * resamples as f64) as usize], v[((0.975 * resamples as f64) as usize).min(resamples - 1)])
}

/// The claims of the paper, decided on this run.
pub fn claims(res: &Results) -> Vec<Claim> {
    let p = &res.preset;
    let stages: Vec<&RoundResult> = res.odip.iter().filter(|r| full_stage(r, p)).collect();
    let mut out = Vec::new();
    // 1. ODIP at stage 4 beats the conventional detector at its largest fine-tune set
    let conv = res.baselines.iter().filter(|b| b.kind == "conventional").max_by_key(|b| b.images);
    let s4 = stages.iter().find(|r| r.stage == 4.min(p.stages)).copied();
    out.push(match (s4, conv) {
        (Some(s), Some(c)) => Claim {
            claim: format!("ODIP at stage {} beats the conventional detector fine-tuned on {} annotated images on both test sets", s.stage, c.images),
            holds: Some(s.ycb2d.summary.ap > c.ycb2d.summary.ap && s.dense.summary.ap > c.dense.summary.ap),
            evidence: format!(
                "YCB2D AP {} vs {}, Dense AP {} vs {}",
                pct(s.ycb2d.summary.ap),
                pct(c.ycb2d.summary.ap),
                pct(s.dense.summary.ap),
                pct(c.dense.summary.ap)
            ),
        },
        _ => Claim { claim: "ODIP at stage 4 beats the conventional detector".into(), holds: None, evidence: "no stage-4 row or no baseline".into() },
    });
    // 2. AP rises with stages: the least-squares slope of AP over the full stages, with a
    //    95 % bootstrap interval over the stages (pairs resampled), must exclude 0 on both
    //    test sets; stage 16 above stage 1 alone is not a trend
    if stages.len() >= 3 {
        let xs: Vec<f64> = stages.iter().map(|r| r.stage as f64).collect();
        let fit = |ys: Vec<f64>| (slope(&xs, &ys), slope_interval(&xs, &ys, SLOPE_RESAMPLES, SLOPE_SEED));
        let (ys, yi) = fit(stages.iter().map(|r| r.ycb2d.summary.ap).collect());
        let (ds, di) = fit(stages.iter().map(|r| r.dense.summary.ap).collect());
        let per = |v: f64| format!("{:+.2}", 100.0 * v);
        out.push(Claim {
            claim: format!(
                "AP rises with stages (slope over stages {} to {}, 95 % bootstrap interval above 0 on both test sets)",
                stages[0].stage,
                stages[stages.len() - 1].stage
            ),
            holds: Some(yi.0 > 0.0 && di.0 > 0.0),
            evidence: format!(
                "AP points a stage: YCB2D {} ({} to {}), Dense {} ({} to {}); by stage (Dense): {}",
                per(ys),
                per(yi.0),
                per(yi.1),
                per(ds),
                per(di.0),
                per(di.1),
                stages.iter().map(|r| pct(r.dense.summary.ap)).collect::<Vec<_>>().join(", ")
            ),
        });
    } else {
        out.push(Claim { claim: "AP rises with stages".into(), holds: None, evidence: "fewer than three full stages: no slope interval".into() });
    }
    // 3. joint training beats UDO-only and MOA-only (Dense AP, at each ablation stage)
    let abl: Vec<(usize, f64, f64, f64)> = res
        .udo_only
        .iter()
        .filter(|r| full_stage(r, p))
        .filter_map(|u| {
            let m = res.moa_only.iter().find(|m| m.label == u.label)?;
            let j = res.odip.iter().find(|j| j.label == u.label)?;
            Some((u.stage, j.dense.summary.ap, u.dense.summary.ap, m.dense.summary.ap))
        })
        .collect();
    out.push(if abl.is_empty() {
        Claim { claim: "joint training beats UDO-only and MOA-only".into(), holds: None, evidence: "no ablation rows".into() }
    } else {
        Claim {
            claim: "joint training (UDO + MOA) beats UDO-only and MOA-only (Dense AP)".into(),
            holds: Some(abl.iter().all(|(_, j, u, m)| j > u && j > m)),
            evidence: abl.iter().map(|(s, j, u, m)| format!("stage {s}: both {} / UDO {} / MOA {}", pct(*j), pct(*u), pct(*m))).collect::<Vec<_>>().join("; "),
        }
    });
    // 4. no forgetting: an earlier category's AP after later ones arrive stays within 5
    //    points of its best score in the rounds before
    let seq: Vec<&RoundResult> = res.odip.iter().filter(|r| r.stage == 1).collect();
    if p.sequential_first_stage && seq.len() >= 2 {
        let mut worst = (0.0f64, String::new());
        for (i, c) in p.categories.iter().enumerate() {
            let mut best: Option<(f64, &str)> = None;
            for r in seq.iter().filter(|r| r.categories.len() > i) {
                let a = cat_ap(&r.ycb2d, *c);
                if a < 0.0 {
                    continue; // no ground truth of this category in this round's set
                }
                if let Some((b, at)) = best {
                    if b - a > worst.0 {
                        worst = (b - a, format!("{} AP {} at {at} -> {} at {}", c.name(), pct(b), pct(a), r.label));
                    }
                }
                if best.is_none_or(|(b, _)| a > b) {
                    best = Some((a, r.label.as_str()));
                }
            }
        }
        out.push(Claim {
            claim: "no catastrophic forgetting as categories arrive one after another (YCB2D AP of earlier categories stays within 5 points of their best earlier score)".into(),
            holds: Some(worst.0 < 0.05),
            evidence: if worst.1.is_empty() { "no earlier category lost AP".into() } else { format!("largest drop: {}", worst.1) },
        });
    } else {
        out.push(Claim { claim: "no catastrophic forgetting".into(), holds: None, evidence: "the preset has no sequential first stage".into() });
    }
    out
}

/// Writes the report of `trainer`'s run into its folder.
pub fn write(trainer: &mut SelfTrainer<'_>, meta: &RunMeta) -> Result<ReportFiles> {
    let out = trainer.out().to_path_buf();
    let p = trainer.preset().clone();
    let mut meta = meta.clone();
    meta.run_seconds = trainer.run_seconds()?;
    let grasp_policy = trainer.database().meta("grasp_policy")?.unwrap_or_default();
    let mut res = Results {
        meta,
        preset: p.clone(),
        grasp_policy,
        gors: trainer.database().row_counts()?[0],
        one_shot_iou_median: upper_median(trainer.database().one_shot_ious()?),
        pick_boxes: trainer.database().pick_box_count()?,
        pick_iou_median: upper_median(trainer.database().pick_ious()?),
        odip: trainer.round_results(Variant::Joint)?,
        udo_only: trainer.round_results(Variant::UdoOnly)?,
        moa_only: trainer.round_results(Variant::MoaOnly)?,
        baselines: trainer.baseline_results()?,
        claims: vec![],
    };
    res.claims = claims(&res);
    let io = |p: &Path, e: std::io::Error| AgentError::Io(format!("{}: {e}", p.display()));
    let json = out.join("results.json");
    std::fs::write(&json, serde_json::to_string_pretty(&res).map_err(|e| AgentError::Data(e.to_string()))?).map_err(|e| io(&json, e))?;
    let md = markdown(&res);
    let markdown_path = out.join("results.md");
    std::fs::write(&markdown_path, &md).map_err(|e| io(&markdown_path, e))?;
    let plot = out.join("plot.png");
    let ap_chart = chart(&res);
    ap_chart.render().save_png(&plot)?;
    ap_chart.save_svg(out.join("plot.svg"))?;
    let sheets = contact_sheets(trainer, &res)?;
    let mut summary = String::new();
    for r in res.odip.iter().filter(|r| full_stage(r, &p)) {
        summary += &format!(
            "ODIP stage {:>2}: YCB2D AP {:>5} AP50 {:>5} | Dense AP {:>5} AP50 {:>5}\n",
            r.label,
            pct(r.ycb2d.summary.ap),
            pct(r.ycb2d.summary.ap50),
            pct(r.dense.summary.ap),
            pct(r.dense.summary.ap50)
        );
    }
    for c in &res.claims {
        summary += &format!(
            "[{}] {} ({})\n",
            match c.holds {
                Some(true) => "holds",
                Some(false) => "fails",
                None => "n/a",
            },
            c.claim,
            c.evidence
        );
    }
    Ok(ReportFiles { markdown: markdown_path, json, plot, sheets, summary })
}

/// The middle value of `v` (the upper of the two middle ones of an even count), or
/// `None` when empty.
fn upper_median(mut v: Vec<f32>) -> Option<f32> {
    v.sort_by(f32::total_cmp);
    v.get(v.len() / 2).copied()
}

fn markdown(res: &Results) -> String {
    let p = &res.preset;
    let mut s = format!("# ODIP run: preset `{}`\n\n", p.name);
    s += &format!(
        "- command: `{}`\n- date: {}\n- machine: {}\n- run wall time: {}\n- protocol: T = {}, N = {} GORs a category a stage, k = {}, L = {}, η = {:e}, categories {}\n- GORs stored: {}; one-shot box median IoU vs ground truth (evaluation only): {}; pick boxes found: {} (median IoU {}){}\n- test sets: YCB2D {} images, Dense-YCB2D {} images (seeds {} / {}, disjoint from training); scored with {} support draw(s) of k = {} a category{}, AP the draws' mean (their range in brackets)\n\n",
        res.meta.command,
        res.meta.date,
        res.meta.machine,
        res.meta.run_seconds.map(|s| format!("{s:.0} s ({:.1} min)", s / 60.0)).unwrap_or_else(|| "not finished".into()),
        p.stages,
        p.gors_per_category,
        p.shots,
        p.moa_steps,
        p.moa_lr,
        p.categories.iter().map(|c| c.name()).collect::<Vec<_>>().join(", "),
        res.gors,
        res.one_shot_iou_median.map(|v| format!("{v:.2}")).unwrap_or("-".into()),
        res.pick_boxes,
        res.pick_iou_median.map(|v| format!("{v:.2}")).unwrap_or("-".into()),
        match p.pseudo.pick_boxes {
            super::preset::PickBoxes::Off => ", not used",
            super::preset::PickBoxes::Add => ", each in place of the pseudo-labels on its object",
            super::preset::PickBoxes::Only => ", each its UDO image's only label",
            super::preset::PickBoxes::Positive => ", each its UDO image's only label, the rest of the image ignored",
        },
        p.test.ycb2d,
        p.test.dense_ycb2d,
        p.test.seed,
        p.test.seed + 1,
        p.eval_draws,
        p.shots,
        match p.support_choice {
            super::SupportChoice::Random => String::new(),
            super::SupportChoice::Validated { candidates, references } => format!(
                " (the robot's close-ups; each draw the k best of up to {candidates} by their score of the robot's one-shot boxes on up to {references} MOA images of other GORs, the same rule for the pseudo-labels and, with its annotated crops, for the few-shot baseline)"
            ),
        }
    );
    s += "## Stages (AP / AP50, %)\n\n| method | YCB2D AP | YCB2D AP50 | Dense AP | Dense AP50 |\n|---|---|---|---|---|\n";
    let mut bs = res.baselines.clone();
    bs.sort_by_key(|b| (b.kind.clone(), b.images));
    for b in &bs {
        let name = if b.kind == "conventional" { "Conventional detector" } else { "Few-shot detector, fine-tuned conventionally" };
        s += &format!(
            "| {name}, {} annotated | {} | {} | {} | {} |\n",
            b.images,
            ap_draws(&b.ycb2d),
            pct(b.ycb2d.summary.ap50),
            ap_draws(&b.dense),
            pct(b.dense.summary.ap50)
        );
    }
    for r in res.odip.iter().filter(|r| full_stage(r, p)) {
        s += &format!(
            "| ODIP stage {} ({} images) | {} | {} | {} | {} |\n",
            r.stage,
            r.udo_images + r.moa_images,
            ap_draws(&r.ycb2d),
            pct(r.ycb2d.summary.ap50),
            ap_draws(&r.dense),
            pct(r.dense.summary.ap50)
        );
    }
    s += "\n## Per category (AP %, YCB2D / Dense)\n\n| round |";
    for c in &p.categories {
        s += &format!(" {} |", c.name());
    }
    s += "\n|---|";
    s += &"---|".repeat(p.categories.len());
    s += "\n";
    for r in &res.odip {
        s += &format!("| {} |", r.label);
        for c in &p.categories {
            s += &if r.categories.contains(c) { format!(" {} / {} |", pct(cat_ap(&r.ycb2d, *c)), pct(cat_ap(&r.dense, *c))) } else { " - |".into() };
        }
        s += "\n";
    }
    if p.sequential_first_stage {
        s += "\n## Categories introduced one after another (stage 1, YCB2D AP %)\n\n| added category |";
        for c in &p.categories {
            s += &format!(" {} |", c.name());
        }
        s += "\n|---|";
        s += &"---|".repeat(p.categories.len());
        s += "\n";
        for r in res.odip.iter().filter(|r| r.stage == 1) {
            s += &format!("| {} |", r.categories.last().map(|c| c.name()).unwrap_or("-"));
            for c in &p.categories {
                s += &if r.categories.contains(c) { format!(" {} |", pct(cat_ap(&r.ycb2d, *c))) } else { " - |".into() };
            }
            s += "\n";
        }
    }
    if !res.udo_only.is_empty() {
        let rows: Vec<&RoundResult> = res.odip.iter().filter(|r| res.udo_only.iter().any(|u| u.label == r.label)).collect();
        s += "\n## Ablation (Dense-YCB2D AP %)\n\n| training data |";
        for r in &rows {
            s += &format!(" stage {} |", r.label);
        }
        s += "\n|---|";
        s += &"---|".repeat(rows.len());
        s += "\n";
        for (name, v) in [("UDO only", &res.udo_only), ("MOA only", &res.moa_only), ("UDO + MOA (ODIP)", &res.odip)] {
            s += &format!("| {name} |");
            for r in &rows {
                s += &format!(" {} |", v.iter().find(|x| x.label == r.label).map(|x| pct(x.dense.summary.ap)).unwrap_or("-".into()));
            }
            s += "\n";
        }
    }
    s += "\n## Pseudo-labels of the UDO images (against the evaluation-only ground truth, IoU ≥ 0.5)\n\n| round | UDO images | score cutoff | labels | instances | precision | recall | train steps (converged) | round seconds |\n|---|---|---|---|---|---|---|---|---|\n";
    for r in &res.odip {
        s += &format!(
            "| {} | {} | {:.3} | {} | {} | {:.2} | {:.2} | {} ({}) | {:.0} |\n",
            r.label,
            r.udo_images,
            r.pseudo_cutoff,
            r.pseudo.labels,
            r.pseudo.instances,
            r.pseudo_precision,
            r.pseudo_recall,
            r.train.steps,
            if r.train.converged { "yes" } else { "max" },
            r.seconds
        );
    }
    s += "\n## The paper's claims on this run\n\n";
    for c in &res.claims {
        s += &format!(
            "- **{}** — {}: {}\n",
            match c.holds {
                Some(true) => "holds",
                Some(false) => "does not hold",
                None => "not decided",
            },
            c.claim,
            c.evidence
        );
    }
    s += "\n![AP by stage](plot.png)\n\nContact sheets: `sheets/predictions_*.png` (test images, boxes with score ≥ 0.3), `sheets/pseudo_*.png` (UDO images with the round's pseudo-labels, ground truth never drawn).\n";
    s
}

fn chart(res: &Results) -> LineChart {
    let p = &res.preset;
    let mut c = LineChart::new(format!("ODIP ({} preset): AP by stage", p.name));
    c.x_label = "stage".into();
    c.y_label = "AP (%)".into();
    let stages: Vec<&RoundResult> = res.odip.iter().filter(|r| full_stage(r, p)).collect();
    c.series.push(Series {
        name: "ODIP YCB2D".into(),
        points: stages.iter().map(|r| (r.stage as f64, 100.0 * r.ycb2d.summary.ap)).collect(),
        color: palette(0),
    });
    c.series.push(Series {
        name: "ODIP Dense".into(),
        points: stages.iter().map(|r| (r.stage as f64, 100.0 * r.dense.summary.ap)).collect(),
        color: palette(1),
    });
    for (i, (name, v)) in [("UDO only Dense", &res.udo_only), ("MOA only Dense", &res.moa_only)].into_iter().enumerate() {
        let pts: Vec<(f64, f64)> = v.iter().filter(|r| full_stage(r, p)).map(|r| (r.stage as f64, 100.0 * r.dense.summary.ap)).collect();
        if !pts.is_empty() {
            c.series.push(Series { name: name.into(), points: pts, color: palette(2 + i) });
        }
    }
    let top = c.series.iter().flat_map(|s| s.points.iter().map(|p| p.1)).filter(|v| v.is_finite()).fold(0.0f64, f64::max);
    let mut k = 4;
    for kind in ["conventional", "fsod"] {
        if let Some(b) = res.baselines.iter().filter(|b| b.kind == kind).max_by_key(|b| b.images) {
            let n = if kind == "conventional" { "conventional" } else { "few-shot" };
            c.refs.push(RefLine { name: format!("{n} {} imgs YCB2D", b.images), y: 100.0 * b.ycb2d.summary.ap, color: palette(k) });
            c.refs.push(RefLine { name: format!("{n} {} imgs Dense", b.images), y: 100.0 * b.dense.summary.ap, color: palette(k + 1) });
            k += 2;
        }
    }
    let top = c.refs.iter().map(|r| r.y).filter(|v| v.is_finite()).fold(top, f64::max);
    c.y_range = Some((0.0, ((top / 10.0).ceil() * 10.0).max(10.0)));
    c
}

fn dets_of(s: &TestScore, image_id: u64) -> Vec<Detection> {
    s.sample_detections
        .iter()
        .filter(|d| d.image_id == image_id)
        .map(|d| Detection { bbox: xywh_to_xyxy(d.bbox.map(|v| v as f32)), score: d.score as f32, category_id: d.category_id })
        .collect()
}

fn contact_sheets(trainer: &mut SelfTrainer<'_>, res: &Results) -> Result<Vec<PathBuf>> {
    let dir = trainer.out().join("sheets");
    std::fs::create_dir_all(&dir).map_err(|e| AgentError::Io(format!("{}: {e}", dir.display())))?;
    let n = res.preset.sheet_images;
    let mut files = Vec::new();
    let (ty, td): (ImageSet, ImageSet) = {
        let (a, b) = trainer.tests()?;
        (super::testsets::first(a, n), super::testsets::first(b, n))
    };
    // predictions of every ODIP round and baseline on the first test images
    let mut rows: Vec<(String, &TestScore, &TestScore)> = res.odip.iter().map(|r| (format!("odip_{}", r.label), &r.ycb2d, &r.dense)).collect();
    for b in &res.baselines {
        rows.push((format!("{}_{}", b.kind, b.images), &b.ycb2d, &b.dense));
    }
    for (name, y, d) in rows {
        let mut tiles = Vec::new();
        for (set, s, tag) in [(&ty, y, "YCB2D"), (&td, d, "Dense")] {
            for (im, px) in set.coco.images.iter().zip(&set.images) {
                let dets = dets_of(s, im.id);
                tiles.push((draw_detections(px, &dets, 0.3), format!("{tag} {} ({} boxes)", im.id, dets.len())));
            }
        }
        let sheet = titled(&grid(&tiles, n.max(1), 192), &format!("{name}: predictions, score >= 0.3"));
        let f = dir.join(format!("predictions_{}.png", name.replace('/', "_")));
        sheet.save_png(&f)?;
        files.push(f);
    }
    // pseudo-labels of the first UDO images, round after round
    let gors = trainer.database().gors(res.preset.stages, &res.preset.categories)?;
    let shown: Vec<_> = gors.iter().take(n).collect();
    for r in &res.odip {
        let name = format!("odip/{}", r.label);
        let labels: std::collections::BTreeMap<i64, String> = trainer.database().pseudo(&name)?.into_iter().collect();
        let mut tiles = Vec::new();
        for g in &shown {
            let rows: Vec<[f32; 5]> = labels.get(&g.id).and_then(|j| serde_json::from_str(j).ok()).unwrap_or_default();
            let mut img = g.udo.clone();
            for b in &rows {
                img.draw_box(&PixelBox { x0: b[0], y0: b[1], x1: b[2], y1: b[3] }, [255, 40, 40], 1);
            }
            tiles.push((img, format!("GOR {} {} ({})", g.id, g.category.name(), if labels.contains_key(&g.id) { rows.len().to_string() } else { "-".into() })));
        }
        if tiles.is_empty() {
            continue;
        }
        let sheet = titled(&grid(&tiles, n.max(1), 192), &format!("{name}: pseudo-labels inferred by the previous model"));
        let f = dir.join(format!("pseudo_odip_{}.png", r.label));
        sheet.save_png(&f)?;
        files.push(f);
    }
    Ok(files)
}

#[cfg(test)]
mod claim_tests {
    use super::*;

    #[test]
    fn a_rising_trend_needs_a_slope_interval_above_zero() {
        let xs = [1.0, 2.0, 4.0, 8.0, 16.0];
        assert!((slope(&xs, &[1.0, 2.0, 4.0, 8.0, 16.0]) - 1.0).abs() < 1e-12);
        let (lo, hi) = slope_interval(&xs, &[0.10, 0.12, 0.15, 0.19, 0.30], 2000, 1);
        assert!(lo > 0.0 && hi > lo, "({lo}, {hi})");
        // stage 16 above stage 1, but no trend in between: the interval holds 0
        let (lo, hi) = slope_interval(&xs, &[0.10, 0.16, 0.08, 0.15, 0.12], 2000, 1);
        assert!(lo < 0.0 && hi > 0.0, "({lo}, {hi})");
        assert_eq!(slope_interval(&xs, &[0.1, 0.2, 0.1, 0.3, 0.2], 500, 7), slope_interval(&xs, &[0.1, 0.2, 0.1, 0.3, 0.2], 500, 7));
    }
}
