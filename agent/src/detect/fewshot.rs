//! The support-conditioned, class-agnostic few-shot detector.
use candle_core::Tensor;
use candle_nn::VarBuilder;
use odip_env::image::RgbImage;

use super::attention::{BackgroundAttenuation, CrossImageAttention};
use super::boxes::Detection;
use super::config::DetectorConfig;
use super::data::images_to_tensor;
use super::head::{decode, CenterHead};
use super::layers::{ConvNorm, Trunk};
use crate::error::{AgentError, Result};

/// Query image + `k` support crops of one category → boxes of that category only.
///
/// `trunk` (shared by query and supports) → background attenuation of the support
/// features (`ba`) → cross-image spatial attention (`cisa`) → `fuse`, a 1×1 ConvNorm
/// of `[query ‖ attended ‖ query ⊙ attended]` → one-channel CenterNet `head`. With
/// [`DetectorConfig::prototype_logit`] the heat logit also gets `scale · (cos − offset)`
/// from `prototype_cosine` (measured in `models/detect/README.md`: base AP 18.7 → 24.1,
/// novel AP within noise).
pub struct FewShotDetector {
    cfg: DetectorConfig,
    trunk: Trunk,
    ba: BackgroundAttenuation,
    cisa: CrossImageAttention,
    fuse: ConvNorm,
    head: CenterHead,
    /// `(scale, offset)` of the prototype-match logit, when the config has it.
    proto: Option<(Tensor, Tensor)>,
}

/// Cosine similarity `(B, 1, H, W)` of every query position `(B, C, H, W)` to the
/// prototype of its `shots` support maps `(B·shots, C, h, w)`: their mean feature.
pub(crate) fn prototype_cosine(qf: &Tensor, sf: &Tensor, shots: usize) -> Result<Tensor> {
    let (b, c, _, _) = qf.dims4()?;
    let (_, _, hs, ws) = sf.dims4()?;
    // ε inside the root: a position whose (post-ReLU) features are all zero would
    // otherwise give sqrt's infinite slope times zero, a NaN gradient.
    let unit = |x: &Tensor| -> Result<Tensor> { Ok(x.broadcast_div(&(x.sqr()?.sum_keepdim(1)? + 1e-12)?.sqrt()?)?) };
    let proto = sf.reshape((b, shots, c, hs * ws))?.mean(3)?.mean(1)?; // (B, C)
    let proto = unit(&proto)?.reshape((b, c, 1, 1))?;
    Ok(unit(qf)?.broadcast_mul(&proto)?.sum_keepdim(1)?)
}

impl FewShotDetector {
    pub fn new(cfg: &DetectorConfig, vb: VarBuilder) -> Result<Self> {
        cfg.check()?;
        let c = cfg.widths[2];
        Ok(FewShotDetector {
            cfg: cfg.clone(),
            trunk: Trunk::new(cfg, vb.pp("trunk"))?,
            ba: BackgroundAttenuation::new(c, cfg.gamma, vb.pp("ba"))?,
            cisa: CrossImageAttention::new(c, cfg.attn_dim, vb.pp("cisa"))?,
            fuse: ConvNorm::new(3 * c, c, 1, 1, cfg.groups, vb.pp("fuse"))?,
            head: CenterHead::new(c, 1, cfg.groups, vb.pp("head"))?,
            proto: if cfg.prototype_logit {
                Some((
                    vb.get_with_hints(1, "proto.scale", candle_nn::init::Init::Const(4.0))?,
                    vb.get_with_hints(1, "proto.offset", candle_nn::init::Init::Const(1.0))?,
                ))
            } else {
                None
            },
        })
    }
    pub fn config(&self) -> &DetectorConfig {
        &self.cfg
    }
    /// Normalised queries `(B, 3, S, S)` → trunk features `(B, C, S/8, S/8)`.
    pub fn query_features(&self, query: &Tensor) -> Result<Tensor> {
        self.trunk.forward(query)
    }
    /// Normalised support crops `(N, 3, s, s)` → attenuated features `(N, C, s/8, s/8)`.
    pub fn support_features(&self, supports: &Tensor) -> Result<Tensor> {
        self.ba.forward(&self.trunk.forward(supports)?)
    }
    /// Head output `(B, 5, S/8, S/8)` (heat logit, offset xy, log-size wh) from query
    /// features `(B, …)` and support features `(B·shots, …)`.
    pub fn head(&self, qf: &Tensor, sf: &Tensor, shots: usize) -> Result<Tensor> {
        let (b, n) = (qf.dim(0)?, sf.dim(0)?);
        if shots == 0 || n != b * shots {
            return Err(AgentError::Detector(format!("{n} support maps for {b} queries with {shots} shots")));
        }
        let att = self.cisa.forward(qf, sf, shots)?;
        let x = Tensor::cat(&[qf, &att, &(qf * &att)?], 1)?;
        let out = self.head.forward(&self.fuse.forward(&x)?)?;
        let Some((scale, offset)) = &self.proto else { return Ok(out) };
        let m = prototype_cosine(qf, sf, shots)?.broadcast_sub(offset)?.broadcast_mul(scale)?;
        let heat = (out.narrow(1, 0, 1)? + m)?;
        Ok(Tensor::cat(&[&heat, &out.narrow(1, 1, 4)?], 1)?)
    }
    /// The whole forward pass.
    pub fn forward(&self, query: &Tensor, supports: &Tensor, shots: usize) -> Result<Tensor> {
        self.head(&self.query_features(query)?, &self.support_features(supports)?, shots)
    }
    /// Boxes (in `query`'s own pixels) of instances of the supports' category, labelled
    /// `category_id`, best first, at most `max_detections`.
    pub fn detect(&self, query: &RgbImage, supports: &[RgbImage], category_id: u32) -> Result<Vec<Detection>> {
        let qf = self.query_features(&images_to_tensor(&[query], self.cfg.query_size)?)?;
        let sf = self.support_features(&images_to_tensor(&supports.iter().collect::<Vec<_>>(), self.cfg.support_size)?)?;
        self.detect_features(&qf, &sf, supports.len(), category_id, query.width, query.height)
    }
    /// [`Self::detect`] from precomputed features of one query and its shots.
    pub fn detect_features(&self, qf: &Tensor, sf: &Tensor, shots: usize, category_id: u32, width: u32, height: u32) -> Result<Vec<Detection>> {
        let out = self.head(qf, sf, shots)?.squeeze(0)?;
        let dets = decode(&out, &[category_id], DetectorConfig::STRIDE, self.cfg.score_threshold, self.cfg.max_detections)?;
        Ok(rescale(dets, self.cfg.query_size, width, height))
    }
}

/// Maps boxes from the `size`² network input back to a `width`×`height` image.
pub(crate) fn rescale(mut dets: Vec<Detection>, size: usize, width: u32, height: u32) -> Vec<Detection> {
    let (sx, sy) = (width as f32 / size as f32, height as f32 / size as f32);
    for d in &mut dets {
        d.bbox = [d.bbox[0] * sx, d.bbox[1] * sy, d.bbox[2] * sx, d.bbox[3] * sy];
    }
    dets
}
