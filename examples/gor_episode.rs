//! One GOR episode with the top-down policy: reset a pile of cans, grasp,
//! observe, release until the tray is empty (or 30 steps), and check what
//! each completed GOR yields.
//!
//! `cargo run --release --example gor_episode`

use odip_agent::{GraspPolicy, RetryRule, TopDownPolicy};
use odip_env::{Category, Cell, CellConfig, ResetOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let config = CellConfig::default();
    let mut cell = Cell::new(config.clone())?;
    let (mut obs, info) = cell.reset(42, &ResetOptions { category: Some(Category::Can), pile_size: None })?;
    println!("pile of {} cans settled in {:.2} s simulated", info.pile_size, info.settle_time_s);
    let mut policy = TopDownPolicy::default();
    let (mut records, mut steps) = (0, 0);
    // after a miss, the best candidate away from the grasps that missed
    let mut retry = RetryRule::default();
    while steps < 30 {
        let candidates = policy.propose(&obs, cell.envelope())?;
        let Some(c) = retry.choose(&candidates) else { break };
        let out = cell.step(&c.action)?;
        steps += 1;
        retry.record(c, out.info.grasp_success);
        if let Some(rec) = &out.record {
            records += 1;
            assert_eq!(rec.category, Category::Can);
            assert_eq!(rec.supports.len(), config.support_views);
            assert!(rec.one_shot_box.area() > 0.0);
            assert_eq!(out.reward, 1.0);
        } else {
            assert_eq!(out.reward, 0.0);
        }
        obs = out.observation;
        if out.terminated {
            break;
        }
    }
    println!("{records} completed GORs in {steps} steps");
    assert!(records >= 5, "the top-down policy should complete several GORs on a can pile");
    Ok(())
}
