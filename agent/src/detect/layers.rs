//! Layers of the trunk and head: im2col convolutions, GroupNorm, residual blocks.
use candle_core::{Module, Tensor};
use candle_nn::{init, GroupNorm, VarBuilder};

use super::config::DetectorConfig;
use super::norm::group_norm_act;
use super::ops::{conv2d_im2col, fused_kernels};
use crate::error::Result;

/// A square-kernel convolution evaluated by [`conv2d_im2col`].
/// Checkpoint names: `{prefix}.weight` `(O, C, k, k)`, `{prefix}.bias` `(O,)`.
pub(crate) struct Conv {
    weight: Tensor,
    bias: Option<Tensor>,
    stride: usize,
    pad: usize,
}

impl Conv {
    pub fn new(c_in: usize, c_out: usize, k: usize, stride: usize, bias: bool, vb: VarBuilder) -> Result<Self> {
        let weight = vb.get_with_hints((c_out, c_in, k, k), "weight", init::DEFAULT_KAIMING_NORMAL)?;
        let bias = if bias { Some(vb.get_with_hints(c_out, "bias", init::ZERO)?) } else { None };
        Ok(Conv { weight, bias, stride, pad: k / 2 })
    }
    /// An output layer: weights N(0, 0.01²), bias `bias_init`.
    pub fn output(c_in: usize, c_out: usize, bias_init: f64, vb: VarBuilder) -> Result<Self> {
        let weight = vb.get_with_hints((c_out, c_in, 1, 1), "weight", init::Init::Randn { mean: 0.0, stdev: 0.01 })?;
        let bias = Some(vb.get_with_hints(c_out, "bias", init::Init::Const(bias_init))?);
        Ok(Conv { weight, bias, stride: 1, pad: 0 })
    }
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        conv2d_im2col(x, &self.weight, self.bias.as_ref(), self.stride, self.pad)
    }
}

/// Conv → GroupNorm → ReLU. Names: `{prefix}.conv.*`, `{prefix}.norm.{weight,bias}`.
///
/// The norm, residual add and ReLU run as one fused op ([`group_norm_act`]) unless
/// [`super::ops::set_fused_kernels`]`(false)` selects candle's `GroupNorm` + add + `relu`.
pub(crate) struct ConvNorm {
    conv: Conv,
    norm: GroupNorm,
    gamma: Tensor,
    beta: Tensor,
    groups: usize,
}

const GN_EPS: f64 = 1e-5;

impl ConvNorm {
    pub fn new(c_in: usize, c_out: usize, k: usize, stride: usize, groups: usize, vb: VarBuilder) -> Result<Self> {
        let conv = Conv::new(c_in, c_out, k, stride, false, vb.pp("conv"))?;
        let vn = vb.pp("norm");
        let gamma = vn.get_with_hints(c_out, "weight", init::Init::Const(1.))?;
        let beta = vn.get_with_hints(c_out, "bias", init::Init::Const(0.))?;
        let norm = GroupNorm::new(gamma.clone(), beta.clone(), c_out, groups, GN_EPS)?;
        Ok(ConvNorm { conv, norm, gamma, beta, groups })
    }
    /// `act(norm(conv(x)) + residual)`.
    fn apply(&self, x: &Tensor, residual: Option<&Tensor>, relu: bool) -> Result<Tensor> {
        let y = self.conv.forward(x)?;
        if fused_kernels() {
            return group_norm_act(&y, &self.gamma, &self.beta, self.groups, GN_EPS, residual, relu);
        }
        let mut y = self.norm.forward(&y)?;
        if let Some(r) = residual {
            y = (y + r)?;
        }
        Ok(if relu { y.relu()? } else { y })
    }
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.apply(x, None, true)
    }
}

/// Two 3×3 ConvNorms with an identity shortcut. Names: `{prefix}.a.*`, `{prefix}.b.*`.
pub(crate) struct Residual {
    a: ConvNorm,
    b: ConvNorm,
}

impl Residual {
    pub fn new(c: usize, groups: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Residual { a: ConvNorm::new(c, c, 3, 1, groups, vb.pp("a"))?, b: ConvNorm::new(c, c, 3, 1, groups, vb.pp("b"))? })
    }
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.b.apply(&self.a.forward(x)?, Some(x), true)
    }
}

/// The shared trunk to stride 8: stem (3×3 s2, 3×3 s2), residual block at stride 4,
/// 3×3 s2, residual block at stride 8. Names under `trunk.`: `stem1`, `stem2`, `res4`,
/// `down8`, `res8`.
pub(crate) struct Trunk {
    stem1: ConvNorm,
    stem2: ConvNorm,
    res4: Residual,
    down8: ConvNorm,
    res8: Residual,
}

impl Trunk {
    pub fn new(cfg: &DetectorConfig, vb: VarBuilder) -> Result<Self> {
        let [w0, w1, w2] = cfg.widths;
        let g = cfg.groups;
        Ok(Trunk {
            stem1: ConvNorm::new(3, w0, 3, 2, g, vb.pp("stem1"))?,
            stem2: ConvNorm::new(w0, w1, 3, 2, g, vb.pp("stem2"))?,
            res4: Residual::new(w1, g, vb.pp("res4"))?,
            down8: ConvNorm::new(w1, w2, 3, 2, g, vb.pp("down8"))?,
            res8: Residual::new(w2, g, vb.pp("res8"))?,
        })
    }
    /// `(B, 3, H, W)` normalised images → `(B, widths[2], H/8, W/8)`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = self.stem2.forward(&self.stem1.forward(x)?)?;
        let x = self.res4.forward(&x)?;
        self.res8.forward(&self.down8.forward(&x)?)
    }
}
