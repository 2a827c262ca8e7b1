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
        if self.query_size % 8 != 0 || self.support_size % 8 != 0 || self.query_size == 0 || self.support_size == 0 {
            return bad(format!("query_size {} and support_size {} must be positive multiples of 8", self.query_size, self.support_size));
        }
        if self.widths.iter().any(|w| w % self.groups != 0) {
            return bad(format!("groups {} do not divide widths {:?}", self.groups, self.widths));
        }
        if self.attn_dim % 4 != 0 {
            return bad(format!("attn_dim {} is not a multiple of 4", self.attn_dim));
        }
        Ok(())
    }
}
