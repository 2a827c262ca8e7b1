//! The category-count trend of `f_0`: novel and base AP of pretrained few-shot detectors
//! against the number of categories they were pretrained on, as a table and a plot
//! (`models/detect/README.md`).
//!
//! Each point is a folder written by `scripts/eval_f0.sh CKPT DIR` (COCO evaluations
//! `{base_test,ycb_test,dense_test}.{0,1,2}.json`, one a support draw) and, if present,
//! `uval100.json` (the held-out universe categories, draw 0):
//!
//! ```sh
//! cargo run --release --example f0_trend -- --out docs/f0_trend 8=out/eval_c8 72=out/eval_c72 264=out/eval_c264 1008=out/eval_c1008
//! ```
//!
//! prints a markdown table (means over the draws, range in brackets) and writes
//! `OUT.png` and `OUT.svg` (AP against categories on a log-2 axis).
use odip_agent::eval::CocoSummary;
use odip_agent::plot::{palette, LineChart, Series};
use std::path::{Path, PathBuf};

type Res<T> = Result<T, Box<dyn std::error::Error>>;

/// What `odip eval --json` writes, as far as this tool reads it.
#[derive(serde::Deserialize)]
struct EvalFile {
    summary: CocoSummary,
}

/// AP (%) of one evaluation file.
fn ap(path: &Path) -> Res<f64> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let eval: EvalFile = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(100.0 * eval.summary.ap)
}

/// Mean, min and max AP (%) of a test set over the support draws 0, 1, 2.
fn draws(dir: &Path, set: &str) -> Res<(f64, f64, f64)> {
    let v: Vec<f64> = (0..3).map(|d| ap(&dir.join(format!("{set}.{d}.json")))).collect::<Res<_>>()?;
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    Ok((mean, v.iter().copied().fold(f64::INFINITY, f64::min), v.iter().copied().fold(f64::NEG_INFINITY, f64::max)))
}

fn main() -> Res<()> {
    let mut out: Option<PathBuf> = None;
    let mut points: Vec<(f64, PathBuf)> = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--out" {
            out = Some(args.next().ok_or("--out needs a path prefix")?.into());
        } else {
            let (n, dir) = a.split_once('=').ok_or_else(|| format!("{a:?}: expected CATEGORIES=EVAL_DIR"))?;
            let n: f64 = n.parse().map_err(|_| format!("{n:?}: the number of categories must be a number"))?;
            if n < 1.0 {
                return Err(format!("{n}: the number of categories must be at least 1").into());
            }
            points.push((n, dir.into()));
        }
    }
    let out = out.ok_or("--out PREFIX is required")?;
    if points.len() < 2 {
        return Err("give at least two CATEGORIES=EVAL_DIR points".into());
    }
    points.sort_by(|a, b| a.0.total_cmp(&b.0));

    let sets = [("ycb_test", "YCB2D (novel)"), ("dense_test", "Dense-YCB2D (novel)"), ("base_test", "base")];
    let mut series: Vec<Series> = sets.iter().enumerate().map(|(i, (_, name))| Series::new(*name, vec![], palette(i))).collect();
    let mut uval = Series::new("held-out universe (uval100)", vec![], palette(3));
    println!("| categories | YCB2D AP | Dense AP | base AP | uval100 AP |");
    println!("|---|---|---|---|---|");
    for (n, dir) in &points {
        let mut row = format!("| {n} |");
        for (k, (set, _)) in sets.iter().enumerate() {
            let (mean, lo, hi) = draws(dir, set)?;
            row += &format!(" {mean:.1} ({lo:.1}–{hi:.1}) |");
            series[k].points.push((*n, mean));
        }
        let u = dir.join("uval100.json");
        if u.exists() {
            let a = ap(&u)?;
            row += &format!(" {a:.1} |");
            uval.points.push((*n, a));
        } else {
            row += " |";
        }
        println!("{row}");
    }
    let mut chart = LineChart::new("f_0 before adaptation: AP by pretraining categories");
    chart.x_label = "categories in pretraining (log scale)".into();
    chart.y_label = "AP (%), mean of 3 support draws".into();
    chart.x_log2 = true;
    chart.series = series;
    if !uval.points.is_empty() {
        chart.series.push(uval);
    }
    let png = out.with_extension("png");
    chart.render().save_png(&png)?;
    chart.save_svg(out.with_extension("svg"))?;
    println!("\nwrote {} and .svg", png.display());
    Ok(())
}
