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
//! # Measured (2-core Xeon, shared machine; `detect_bench`, `conv_bench`, `gemm_shapes` examples)
//!
//! 2026-12-20: the convolution's products were changed so that a second thread helps
//! (gemm's own two-thread split ran the stride-4 products at 0.7× one thread): each
//! product is cut into one single-threaded gemm block per thread where gemm's summation
//! path stays the same (`ops::gemm_into`), the images of a batch and the im2col/col2im
//! channels run in parallel, and the weight gradient is written as `cols · dYᵀ`, which
//! gemm runs 1.1–1.4× as fast as `dY · colsᵀ` on the trunk's products (`gemm_shapes`).
//! Checkpoints after 30 few-shot steps (on 1 and 2 threads) and 20 conventional ones are
//! byte-identical to the previous build's. `detect_bench TRAIN TEST 256 10`, the old
//! build and the new in turn, one pair each (a busy host; measured fp32 FMA peak 188
//! GFLOP/s on 2 threads, 96 on 1, against the ~296 of a quiet one): on 2 threads few-shot
//! training 1.75 → 1.85 steps/s (17.3 GFLOP/s, 9 % of the measured peak), conventional
//! training 2.83 → 3.54 images/s (26.0 GFLOP/s, 14 %), inference 1.14× and 1.26×; on 1
//! thread within the noise (1.57 → 1.40 few-shot steps/s, 2.02 → 2.11 conventional).
//! With gemm's AVX-512 kernels as well (its `x86-v4` feature) few-shot training ran at
//! 1.29–1.30× the old build on 2 threads (2.24–3.30 steps/s, 15–16 % of the measured
//! peak), but they also reach candle's matmul and change the learned grasp policy's
//! proposals, and with them the piles: off by default, on with the crate's `avx512`
//! feature (`agent/Cargo.toml`). On 2026-12-21, both builds inside the pool, in turn:
//! few-shot training 1.28–1.33× on 2 threads and 1.54× on 1, conventional 1.40–1.51× and
//! 1.54×, losses within 1e-7 relative of the default build's (docs/detectors.md, "AVX-512, opt in").
//!
//! `RAYON_NUM_THREADS=1 detect_bench TRAIN TEST 256 10` (`odip dataset finetune`: 40
//! training images, seed 1, and 30 test images, seed 2), reference kernels vs fused, side
//! by side in one run (2026-12-17, at `b75dade`, a busy host: absolute rates about half
//! those of the 2026-12-12 run below):
//!
//! | 256², 1 thread              | reference        | fused            | speed-up |
//! |-----------------------------|------------------|------------------|----------|
//! | few-shot training, steps/s  | 1.24 (11.6 GF/s) | 1.82 (17.0 GF/s) | 1.47×    |
//! | conventional training, img/s| 1.44 (10.6 GF/s) | 3.07 (22.6 GF/s) | 2.14×    |
//! | few-shot inference, img/s (4 categories) | 3.15 (14.8 GF/s) | 4.02 (18.9 GF/s) | 1.28× |
//! | conventional inference, img/s | 7.07 (17.3 GF/s) | 10.34 (25.3 GF/s) | 1.46×  |
//!
//! (GF/s: analytic FLOPs, training = 3× forward; peak RSS 355 MiB.) "Reference" is
//! candle's GroupNorm + add + relu, the per-tap im2col/col2im ops and candle's batched
//! matmul ([`ops::set_fused_kernels`]); "fused" is [`norm::group_norm_act`] (two passes
//! forward instead of ~25 allocating ones) and the convolution as one op with its own
//! backward (`ops::Conv2d`: the columns kept from forward, the gemm calls of candle's
//! matmul on slices, row im2col/col2im). Against the fused path before the convolution op
//! (`58499fe`), 30 steps of `odip train-detector fsod` on one thread took a median 19.8 s
//! and 13.3 s after, run in turn five times each, with byte-identical weights.
//!
//! The 2026-12-12 run (finetune sets of 40 and 30 images; the machine shared with another
//! job, load ≈ 3), before the convolution op: few-shot training 2.33 → 3.41 steps/s (21.8
//! → 31.9 GF/s, 1.46×), conventional training 3.05 → 4.33 img/s (1.42×), few-shot
//! inference 6.9 → 7.6 img/s, conventional inference 14.6 → 16.9 img/s. Before that
//! change a profile of few-shot training had gemm 37 %, the im2col closure 10 %,
//! `ReduceSum` 11 %, memset 7 %, broadcast binary ops 11 %. One thread peaks near 150
//! GFLOP/s (AVX-512; candle's gemm uses the AVX2 kernels), so few-shot training reached
//! 21 % of one core's peak on 2026-12-12 and 11 % on 2026-12-17's busy host (11 % and 6 %
//! of the 2-core ~296 GFLOP/s). glibc malloc
//! thresholds (`MALLOC_MMAP_THRESHOLD_`, `MALLOC_TRIM_THRESHOLD_`) changed both paths by
//! < 5 %, within noise here. At 128² one thread trains 4.5 few-shot steps/s (reference
//! path).
mod attention;
pub mod boxes;
mod config;
mod conventional;
pub mod data;
mod fewshot;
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
