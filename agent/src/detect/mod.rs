//! Object detectors: the support-conditioned [`FewShotDetector`] (our CPU-sized DAnA) and
//! the conventional [`Detector`] baseline, with training, evaluation and drawing.
//!
//! # Design, and why
//!
//! * **Trunk** (shared, [`DetectorConfig::widths`] `[32, 64, 128]`): 3×3 s2 stem, 3×3 s2,
//!   residual block at stride 4, 3×3 s2, residual block at stride 8; GroupNorm (batches
//!   are one query, so BatchNorm statistics would be noise). Stride 8 rather than DAnA's
//!   16 because our objects are 10–40 px in 256² images: a stride-8 grid still gives each
//!   object its own centre cell in dense scenes.
//! * **Background attenuation** of the support features (DAnA): a 1×1 conv scores each
//!   support position, the softmax over positions weighs the features into a global
//!   support vector `g`, and `F + γ·g` with γ = 0.1 is passed on.
//! * **Cross-image spatial attention** (DAnA): query and support features are projected to
//!   `attn_dim` = 64 channels, layer-normed, given a sinusoidal 2-D position encoding and
//!   mean-centred over positions; each query position attends (÷√d, softmax over all
//!   support positions of a shot) over the support positions and reads the support
//!   features; the result is averaged over shots.
//! * **Fusion + head**: `[query ‖ attended ‖ query ⊙ attended]` → 1×1 ConvNorm → a
//!   one-stage, anchor-free CenterNet head at stride 8 (one heat channel: "an instance of
//!   the support's category here", plus centre offset and log-size). One-stage because a
//!   proposal stage and RoIAlign (missing from candle) would dominate CPU time; CenterNet
//!   over FCOS because its targets and decoding (local maxima + top-k, NMS-free) are the
//!   simplest to get exactly right. The output is class-agnostic and support-conditioned:
//!   run it once per category with that category's supports.
//! * **Sizes**: queries 256² by default (the dataset's native size; [`DetectorConfig::fast`]
//!   is 128²), supports 64² (8×8 support positions per shot).
//! * **Conventional baseline**: the same trunk, a residual neck, and a head with one heat
//!   channel per category (a CenterNet), trained on fully annotated images.
//! * **Ops**: convolutions are im2col + one gemm with col2im in backward, as one candle
//!   op with its own backward ([`ops`]), because candle's stock conv2d backward is ~25×
//!   its forward on CPU and its autograd around a matmul-based one cost a fifth of a
//!   step; the layer norm and softmax are built from basic ops because candle's fused
//!   ones have no gradient. All are checked against numerical gradients
//!   (`agent/tests/detect_gradients.rs`), the convolution also bit for bit against the
//!   reference path (`agent/tests/detect_conv.rs`).
//! * **Determinism**: weights come from a seeded ChaCha8 stream per variable name
//!   ([`init::seeded_var_builder`]), episodes and augmentation from a seeded ChaCha8 RNG:
//!   the same seed gives bit-identical losses.
//!
//! # Library API (for `odip train-detector` / `odip eval`)
//!
//! * [`train_fsod`]`(&TrainConfig, data_dir) -> (FewShotModel, TrainReport)`: episodic
//!   2-way training (up to `positive_episodes` positive episodes and a negative one per
//!   step on one query pass, flips + colour jitter, optionally half-mixed queries).
//! * [`train_conventional`]`(&TrainConfig, data_dir) -> (ConventionalModel, TrainReport)`.
//! * [`evaluate`]`(&model, data_dir, Some(&supports)) -> EvalReport` with a
//!   [`CocoSummary`](crate::eval::CocoSummary) (overall + per-category table, serde) and
//!   the detections in COCO results format; [`SupportSet::sample`] draws `k` GT crops per
//!   category (or fill [`SupportSet::by_category`] with the robot's close-ups).
//! * [`draw_detections`] / [`draw_report`] for `--draw DIR`.
//! * Checkpoints: [`FewShotModel::save`]/[`FewShotModel::load`] (and the conventional
//!   ones) write `NAME.safetensors` + `NAME.json`; tensor names are listed in [`model`].
//! * Box utilities: [`iou`], [`nms`], [`top_k`], [`xyxy_to_xywh`], [`xywh_to_xyxy`].
//!
//! # Speed
//!
//! What each kernel choice measured, with the commands, is in `docs/detectors.md`.
mod attention;
pub mod boxes;
mod config;
mod conventional;
pub mod data;
mod fewshot;
pub(crate) mod gemm;
mod head;
mod infer;
pub mod init;
mod layers;
pub mod model;
pub mod norm;
pub mod ops;
mod optim;
mod train;

pub use boxes::{iou, nms, nms_detections, top_k, xywh_to_xyxy, xyxy_to_xywh, Detection};
pub use config::DetectorConfig;
pub use conventional::Detector;
pub use data::ImageSet;
pub use fewshot::FewShotDetector;
pub use head::{LossParts, TargetBox};
pub use infer::{draw_detections, draw_report, evaluate, evaluate_on, resolve_categories, BoxPredictor, EvalReport, SupportSet};
pub use model::{AnyModel, CheckpointMeta, ConventionalModel, FewShotModel};
pub use optim::{AdamW, AdamWParams, AdamWState};
pub use train::{
    continue_fsod, continue_fsod_with, fine_tune_conventional, fine_tune_fsod, fine_tune_fsod_resumable, train_conventional, train_conventional_on,
    train_conventional_with, train_fsod, train_fsod_on, Checkpoints, LossPartsSer, Progress, TrainConfig, TrainReport, TrainState,
};

/// Attention blocks exposed for gradient checks and benchmarks only.
#[doc(hidden)]
pub mod testing {
    use crate::Result;
    use candle_core::Tensor;
    use candle_nn::VarBuilder;
    /// Background attenuation followed by cross-image attention, as in the model.
    pub fn attention(query: &Tensor, support: &Tensor, shots: usize, d: usize, vb: VarBuilder) -> Result<Tensor> {
        let c = query.dim(1)?;
        let ba = super::attention::BackgroundAttenuation::new(c, 0.1, vb.pp("ba"))?;
        let cisa = super::attention::CrossImageAttention::new(c, d, vb.pp("cisa"))?;
        cisa.forward(query, &ba.forward(support)?, shots)
    }
    /// The prototype-match cosine of `DetectorConfig::prototype_logit`.
    pub fn prototype_cosine(query: &Tensor, support: &Tensor, shots: usize) -> Result<Tensor> {
        super::fewshot::prototype_cosine(query, support, shots)
    }
}
