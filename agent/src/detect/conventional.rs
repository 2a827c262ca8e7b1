//! The conventional baseline: the same trunk with a class-specific head.
use candle_nn::VarBuilder;
use odip_env::image::RgbImage;

use super::boxes::Detection;
use super::config::DetectorConfig;
use super::data::images_to_tensor;
use super::fewshot::rescale;
use super::head::{decode, CenterHead};
use super::layers::{Residual, Trunk};
use crate::error::{AgentError, Result};
use candle_core::Tensor;

/// Per-class CenterNet heatmaps on the few-shot detector's trunk, trained on fully
/// annotated images. `trunk` → `neck` (a residual block standing in for the few-shot
/// detector's attention and fusion, so both heads see comparable depth) → `head` with
/// one heat channel per category.
pub struct Detector {
    cfg: DetectorConfig,
    category_ids: Vec<u32>,
    trunk: Trunk,
    neck: Residual,
    head: CenterHead,
}

impl Detector {
    /// `category_ids[c]` labels heat channel `c`.
    pub fn new(cfg: &DetectorConfig, category_ids: &[u32], vb: VarBuilder) -> Result<Self> {
        cfg.check()?;
        if category_ids.is_empty() {
            return Err(AgentError::Detector("a conventional detector needs at least one category".into()));
        }
        let c = cfg.widths[2];
        Ok(Detector {
            // The prototype logit is a few-shot option: a conventional detector has no
            // supports, so it never carries the flag (a run's shared config may have it).
            cfg: DetectorConfig { prototype_logit: false, ..cfg.clone() },
            category_ids: category_ids.to_vec(),
            trunk: Trunk::new(cfg, vb.pp("trunk"))?,
            neck: Residual::new(c, cfg.groups, vb.pp("neck"))?,
            head: CenterHead::new(c, category_ids.len(), cfg.groups, vb.pp("head"))?,
        })
    }
    pub fn config(&self) -> &DetectorConfig {
        &self.cfg
    }
    pub fn category_ids(&self) -> &[u32] {
        &self.category_ids
    }
    /// `(B, 3, S, S)` → `(B, classes + 4, S/8, S/8)`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.head.forward(&self.neck.forward(&self.trunk.forward(x)?)?)
    }
    /// Boxes of all categories in `image`'s own pixels, best `max_detections` per class.
    pub fn detect(&self, image: &RgbImage) -> Result<Vec<Detection>> {
        let out = self.forward(&images_to_tensor(&[image], self.cfg.query_size)?)?.squeeze(0)?;
        let dets = decode(&out, &self.category_ids, DetectorConfig::STRIDE, self.cfg.score_threshold, self.cfg.max_detections)?;
        Ok(rescale(dets, self.cfg.query_size, image.width, image.height))
    }
}
