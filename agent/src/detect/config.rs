//! Detector configuration with presets.
use serde::{Deserialize, Serialize};

/// Sizes of the trunk, attention and head shared by [`super::FewShotDetector`] and
/// [`super::Detector`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DetectorConfig {
    /// Query images are resized to `query_size`² (must be a multiple of 8). `256` by default.
    pub query_size: usize,
    /// Support crops are resized to `support_size`² (multiple of 8). `64` by default.
    pub support_size: usize,
    /// Channels after the stride-2 stem, at stride 4 and at stride 8. `[32, 64, 128]`.
    pub widths: [usize; 3],
    /// Channels of the attention projections. `64` by default.
    pub attn_dim: usize,
    /// Weight of the background-attenuation global vector. `0.1` (DAnA).
    pub gamma: f64,
    /// Groups of every GroupNorm; must divide all widths. `8` by default.
    pub groups: usize,
    /// At most this many boxes per image and category. `100` (COCO maxDets).
    pub max_detections: usize,
    /// Boxes below this score are dropped at inference. `0.01`.
    pub score_threshold: f32,
    /// Add `scale · (cos − offset)` to the heat logit, where `cos` is the cosine
    /// similarity of each query position's features to the shots' prototype (their
    /// mean feature), `scale` and `offset` learned: a direct path from "looks like
    /// the supports" to the score, as prototypical networks have. `false` by default
    /// (and in checkpoints written before it existed). Written only when on, so that
    /// configs, checkpoints and runs without it serialise as they did before it existed.
    #[serde(default, skip_serializing_if = "is_false")]
    pub prototype_logit: bool,
    /// Resolve each place to one category at inference: when the supports of several
    /// categories are run on one image, a box that overlaps a higher-scoring box of
    /// another category (IoU ≥ [`RESOLVE_IOU`]) keeps [`RESOLVE_FACTOR`] of its score.
    /// `false` by default; written only when on.
    #[serde(default, skip_serializing_if = "is_false")]
    pub resolve_categories: bool,
}

/// The overlap at which [`DetectorConfig::resolve_categories`] calls two boxes one place.
pub const RESOLVE_IOU: f32 = 0.6;
/// The share of its score a box keeps where another category wins its place.
pub const RESOLVE_FACTOR: f32 = 0.3;

fn is_false(b: &bool) -> bool {
    !*b
}

impl Default for DetectorConfig {
    fn default() -> Self {
        DetectorConfig {
            query_size: 256,
            support_size: 64,
            widths: [32, 64, 128],
            attn_dim: 64,
            gamma: 0.1,
            groups: 8,
            max_detections: 100,
            score_threshold: 0.01,
            prototype_logit: false,
            resolve_categories: false,
        }
    }
}

impl DetectorConfig {
    /// 128² queries: about 4× faster, for quick experiments on sparse scenes.
    pub fn fast() -> Self {
        DetectorConfig { query_size: 128, ..Default::default() }
    }
    /// A very small model for tests: 64² queries, 32² supports, widths 8/16/32.
    pub fn tiny() -> Self {
        DetectorConfig { query_size: 64, support_size: 32, widths: [8, 16, 32], attn_dim: 16, groups: 4, ..Default::default() }
    }
    /// The output stride of the trunk and head.
    pub const STRIDE: usize = 8;

    pub(crate) fn check(&self) -> crate::Result<()> {
        let bad = |m: String| Err(crate::AgentError::Detector(m));
        if !self.query_size.is_multiple_of(8) || !self.support_size.is_multiple_of(8) || self.query_size == 0 || self.support_size == 0 {
            return bad(format!("query_size {} and support_size {} must be positive multiples of 8", self.query_size, self.support_size));
        }
        if self.widths.iter().any(|w| w % self.groups != 0) {
            return bad(format!("groups {} do not divide widths {:?}", self.groups, self.widths));
        }
        if !self.attn_dim.is_multiple_of(4) {
            return bad(format!("attn_dim {} is not a multiple of 4", self.attn_dim));
        }
        Ok(())
    }
}

/// Analytic operation counts (2 FLOPs per multiply-add; convolutions, attention and
/// head only; norms and element-wise work are left out), for throughput reports.
impl DetectorConfig {
    /// Trunk forward FLOPs for one `size`² image.
    pub fn trunk_flops(&self, size: usize) -> f64 {
        let [w0, w1, w2] = self.widths.map(|w| w as f64);
        let s = size as f64;
        let conv = |hw: f64, cin: f64, cout: f64, k: f64| 2.0 * hw * cin * k * k * cout;
        conv((s / 2.0).powi(2), 3.0, w0, 3.0)
            + conv((s / 4.0).powi(2), w0, w1, 3.0)
            + 2.0 * conv((s / 4.0).powi(2), w1, w1, 3.0)
            + conv((s / 8.0).powi(2), w1, w2, 3.0)
            + 2.0 * conv((s / 8.0).powi(2), w2, w2, 3.0)
    }
    /// Head forward FLOPs (tower + output) on one query map with `outputs` channels.
    fn head_flops(&self, outputs: usize) -> f64 {
        let lq = (self.query_size / Self::STRIDE).pow(2) as f64;
        let c = self.widths[2] as f64;
        2.0 * lq * (9.0 * c * c + c * outputs as f64)
    }
    /// Forward FLOPs of one few-shot step: one query trunk, `episodes · shots` support
    /// trunks, and per episode background attenuation, attention, fusion and head.
    pub fn fsod_forward_flops(&self, shots: usize, episodes: usize) -> f64 {
        let lq = (self.query_size / Self::STRIDE).pow(2) as f64;
        let ls = (self.support_size / Self::STRIDE).pow(2) as f64;
        let (c, d) = (self.widths[2] as f64, self.attn_dim as f64);
        let n = (shots * episodes) as f64;
        let attn = 2.0 * (lq * c * d + n / episodes as f64 * ls * c * d) + 2.0 * n / episodes as f64 * lq * ls * (d + c);
        let per_episode = attn + 2.0 * lq * 3.0 * c * c + self.head_flops(1);
        self.trunk_flops(self.query_size) + n * self.trunk_flops(self.support_size) + episodes as f64 * per_episode
    }
    /// Forward FLOPs of the conventional detector on one image.
    pub fn conventional_forward_flops(&self, classes: usize) -> f64 {
        let lq = (self.query_size / Self::STRIDE).pow(2) as f64;
        let c = self.widths[2] as f64;
        self.trunk_flops(self.query_size) + 2.0 * 2.0 * lq * 9.0 * c * c + self.head_flops(classes + 4)
    }
}
