//! `odip demo`: one episode with the top-down policy, as a contact sheet.

use std::path::PathBuf;

use anyhow::Context;
use odip_agent::{GraspPolicy, RetryRule, TopDownPolicy};
use odip_env::cell::GroundTruth;
use odip_env::{Category, Cell, CellConfig, ResetOptions};

use super::sheet;

#[derive(clap::Args)]
pub struct DemoArgs {
    /// Episode seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Pile category (cube, can, box, bottle); drawn from the seed when absent.
    #[arg(long)]
    pub category: Option<String>,
    /// Stop after this many GOR steps (the episode may end sooner).
    #[arg(long, default_value_t = 40)]
    pub max_steps: u32,
}

pub fn run(a: DemoArgs) -> anyhow::Result<()> {
    let category = a.category.as_deref().map(Category::from_name).transpose()?;
    let mut cell = Cell::new(CellConfig::default()).context("opening the cell (is mesa-vulkan-drivers installed?)")?;
    let (mut obs, rinfo) = cell.reset(a.seed, &ResetOptions { category, pile_size: None })?;
    println!("episode seed {} category {:?}: {} objects on the N-table, {} base objects", a.seed, rinfo.category, rinfo.pile_size, rinfo.base_objects);
    std::fs::create_dir_all(&a.out)?;
    obs.udo_rgb.save_png(a.out.join("n_table_start.png"))?;
    obs.moa_rgb.save_png(a.out.join("b_table_start.png"))?;
    let mut policy = TopDownPolicy::default();
    let mut rows = Vec::new();
    let (mut attempts, mut labels, mut ious, mut pick_ious) = (0, 0, Vec::new(), Vec::new());
    let mut retry = RetryRule::default();
    for _ in 0..a.max_steps {
        let cands = policy.propose(&obs, cell.envelope())?;
        // after a miss the pile is often unchanged: try the best grasp away from the misses
        let Some(c) = retry.choose(&cands) else { break };
        let out = cell.step(&c.action)?;
        retry.record(c, out.info.grasp_success);
        attempts += 1;
        if let Some(iou) = out.info.one_shot_iou {
            ious.push(iou);
        }
        if let Some(iou) = out.info.pick_box_iou {
            pick_ious.push(iou);
        }
        if let Some(rec) = &out.record {
            labels += 1;
            // ground truth boxes of the MOA image, drawn in red for the human eye only
            let truth: Option<&GroundTruth> = cell.privileged_moa_truth();
            rows.push(sheet::row(rec, truth));
        }
        println!(
            "step {:>2}: grasp {} reward {} one-shot IoU {} pick IoU {} objects left {}",
            out.info.step,
            if out.info.grasp_success { "ok  " } else { "miss" },
            out.reward,
            out.info.one_shot_iou.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into()),
            out.info.pick_box_iou.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into()),
            out.info.objects_left
        );
        obs = out.observation;
        if out.terminated {
            break;
        }
    }
    let sheet_path = a.out.join("contact_sheet.png");
    sheet::stack(&rows).save_png(&sheet_path)?;
    ious.sort_by(f32::total_cmp);
    pick_ious.sort_by(f32::total_cmp);
    let median = ious.get(ious.len() / 2).copied().unwrap_or(0.0);
    let pick_median = pick_ious.get(pick_ious.len() / 2).copied().unwrap_or(0.0);
    println!(
        "{labels} labelled GORs in {attempts} attempts; median one-shot IoU {median:.2}; {} pick boxes, median IoU {pick_median:.2}; contact sheet {}",
        pick_ious.len(),
        sheet_path.display()
    );
    Ok(())
}
