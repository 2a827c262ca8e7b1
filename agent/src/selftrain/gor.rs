//! One GOR of Algorithm 1: reset the cell, grasp with the policy until a GOR completes.
use odip_env::cell::{GroundTruth, Table};
use odip_env::{Category, Cell, GorRecord, ResetOptions};

use super::preset::Preset;
use super::seeds::{mix, salt};
use crate::error::{AgentError, Result};
use crate::grasp::{GraspPolicy, RetryRule};

/// A completed GOR with its bookkeeping.
pub struct CollectedGor {
    pub record: GorRecord,
    /// Seed of the pile reset that produced it.
    pub seed: u64,
    /// Grasps tried on that pile, and resets before it.
    pub attempts: usize,
    pub resets: usize,
    /// Evaluation only: the truth of the UDO image the object was picked from, and the
    /// one-shot box's IoU against the released object's tight box, and the pick box's
    /// against the grasped object's tight box in the UDO image.
    pub udo_truth: GroundTruth,
    pub one_shot_iou: Option<f32>,
    pub pick_iou: Option<f32>,
}

/// The GOR of key `(stage, category_index, idx)` of a run of preset `p`: the policy
/// reseeded and the piles reset from seeds of the key alone, so any cell with the same
/// policy gives the same GOR (the run's own, or an executor's [`super::GorWorker`]).
pub fn collect_keyed(cell: &mut Cell, policy: &mut dyn GraspPolicy, p: &Preset, stage: usize, category_index: usize, idx: usize) -> Result<CollectedGor> {
    let category = *p.categories.get(category_index).ok_or_else(|| AgentError::Data(format!("category index {category_index} of {}", p.categories.len())))?;
    let parts = [p.seed, salt::GOR, stage as u64, category_index as u64, idx as u64];
    policy.reseed(mix(&parts));
    collect_gor(cell, policy, category, &parts, p.max_attempts, p.max_resets)
}

/// Runs GOR attempts on fresh piles of `category` until one completes: each pile is
/// reset with `mix(seed_parts ++ [reset])`; on a pile, after a miss the [`RetryRule`]
/// picks the best candidate away from the misses (the pile is often unchanged), up to
/// `max_attempts` grasps.
/// Fails (naming the category and policy) after `max_resets` piles without a GOR.
pub fn collect_gor(
    cell: &mut Cell,
    policy: &mut dyn GraspPolicy,
    category: Category,
    seed_parts: &[u64],
    max_attempts: usize,
    max_resets: usize,
) -> Result<CollectedGor> {
    let mut total_attempts = 0;
    for reset in 0..max_resets {
        let mut parts = seed_parts.to_vec();
        parts.push(reset as u64);
        let seed = mix(&parts);
        let (mut obs, _) = cell.reset(seed, &ResetOptions { category: Some(category), pile_size: None })?;
        let mut retry = RetryRule::default();
        for attempt in 0..max_attempts {
            // evaluation only: the truth of the image the robot picks from now
            let truth = cell.privileged_ground_truth(Table::N)?;
            let cands = policy.propose(&obs, cell.envelope())?;
            let Some(c) = retry.choose(&cands) else { break };
            let out = cell.step(&c.action)?;
            total_attempts += 1;
            if let Some(record) = out.record {
                return Ok(CollectedGor {
                    record,
                    seed,
                    attempts: attempt + 1,
                    resets: reset,
                    udo_truth: truth,
                    one_shot_iou: out.info.one_shot_iou,
                    pick_iou: out.info.pick_box_iou,
                });
            }
            retry.record(c, out.info.grasp_success);
            obs = out.observation;
            if out.terminated || out.truncated {
                break;
            }
        }
    }
    Err(AgentError::Data(format!("the {} policy completed no GOR on {max_resets} piles of {} ({total_attempts} grasps)", policy.name(), category.name())))
}
