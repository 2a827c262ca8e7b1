//! What a run stores and reports: the variants of a chain of rounds, each round's and
//! baseline's result (serde: the run database and `results.json` hold them).
use serde::{Deserialize, Serialize};

use super::pseudo::PseudoQuality;
use super::testsets::TestScore;
use odip_env::Category;

/// Which training data a chain of rounds uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Variant {
    /// ODIP: pseudo-UDO ⊕ MOA, then `L` steps on MOA.
    Joint,
    /// Ablation: pseudo-labelled UDO images only (no MOA, no MOA steps).
    UdoOnly,
    /// Ablation: MOA images with their one-shot boxes only.
    MoaOnly,
}

impl Variant {
    pub fn name(self) -> &'static str {
        match self {
            Variant::Joint => "odip",
            Variant::UdoOnly => "udo-only",
            Variant::MoaOnly => "moa-only",
        }
    }
}

/// What the joint fine-tuning did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    pub steps: usize,
    /// Stopped by the convergence rule (not by `max_steps`).
    pub converged: bool,
    pub first_loss: f32,
    pub last_window_loss: f32,
    pub moa_steps: usize,
    pub seconds: f64,
}

/// One finished round of one variant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoundResult {
    pub variant: Variant,
    /// `"3"`, or `"1.2"` within a sequential stage 1.
    pub label: String,
    pub stage: usize,
    pub categories: Vec<Category>,
    pub udo_images: usize,
    pub moa_images: usize,
    /// The score a pseudo-label of this round needed ([`Cutoff`]; 0 for MOA-only, which
    /// has none).
    pub pseudo_cutoff: f32,
    /// Pseudo-label quality against the evaluation-only truth.
    pub pseudo: PseudoQuality,
    pub pseudo_precision: f64,
    pub pseudo_recall: f64,
    pub train: TrainSummary,
    pub ycb2d: TestScore,
    pub dense: TestScore,
    pub seconds: f64,
}

/// One baseline: a detector fine-tuned on `images` fully annotated images.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BaselineResult {
    /// `"conventional"` or `"fsod"`.
    pub kind: String,
    pub images: usize,
    pub steps: usize,
    pub seconds: f64,
    pub ycb2d: TestScore,
    pub dense: TestScore,
}
