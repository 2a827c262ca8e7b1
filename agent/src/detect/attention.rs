//! DAnA's two attention mechanisms, from basic candle ops (differentiable; checked
//! against numerical gradients).
use candle_core::{Tensor, D};
use candle_nn::{init, ops::softmax, VarBuilder};

use super::layers::Conv;
use super::norm::layer_norm_last;
use crate::error::AgentError;
use crate::error::Result;

/// Background attenuation: a 1×1 conv scores every support position, a softmax over the
/// positions of each shot weighs the features into one global vector `g`, and
/// `F' = F + γ·g` is returned (broadcast over positions). Names: `{prefix}.score.*`.
pub(crate) struct BackgroundAttenuation {
    score: Conv,
    gamma: f64,
}

impl BackgroundAttenuation {
    pub fn new(c: usize, gamma: f64, vb: VarBuilder) -> Result<Self> {
        Ok(BackgroundAttenuation { score: Conv::new(c, 1, 1, 1, true, vb.pp("score"))?, gamma })
    }
    /// `(N, C, h, w)` → `(N, C, h, w)`.
    pub fn forward(&self, f: &Tensor) -> Result<Tensor> {
        let (n, c, h, w) = f.dims4()?;
        let a = softmax(&self.score.forward(f)?.reshape((n, 1, h * w))?, D::Minus1)?;
        let g = f.reshape((n, c, h * w))?.broadcast_mul(&a)?.sum_keepdim(D::Minus1)?; // (N, C, 1)
        Ok(f.broadcast_add(&(g * self.gamma)?.reshape((n, c, 1, 1))?)?)
    }
}

/// Cross-image spatial attention. Query and support features are projected to `d`
/// channels, layer-normed, given a sinusoidal position encoding and mean-centred over
/// positions; every query position attends (scaled dot product ÷√d, softmax over all
/// positions of one shot) over the support positions and reads the support features;
/// the result is averaged over the `k` shots. Names: `{prefix}.q.*`, `{prefix}.k.*`,
/// `{prefix}.q_norm.*`, `{prefix}.k_norm.*`.
pub(crate) struct CrossImageAttention {
    q: Tensor,
    k: Tensor,
    q_norm: (Tensor, Tensor),
    k_norm: (Tensor, Tensor),
    d: usize,
}

fn norm_params(d: usize, vb: VarBuilder) -> Result<(Tensor, Tensor)> {
    Ok((vb.get_with_hints(d, "weight", init::ONE)?, vb.get_with_hints(d, "bias", init::ZERO)?))
}

impl CrossImageAttention {
    pub fn new(c: usize, d: usize, vb: VarBuilder) -> Result<Self> {
        let lin = init::Init::Randn { mean: 0.0, stdev: (1.0 / c as f64).sqrt() };
        Ok(CrossImageAttention {
            q: vb.get_with_hints((c, d), "q.weight", lin)?,
            k: vb.get_with_hints((c, d), "k.weight", lin)?,
            q_norm: norm_params(d, vb.pp("q_norm"))?,
            k_norm: norm_params(d, vb.pp("k_norm"))?,
            d,
        })
    }

    fn embed(&self, f: &Tensor, w: &Tensor, norm: &(Tensor, Tensor)) -> Result<Tensor> {
        let (n, c, h, wd) = f.dims4()?;
        let x = f.reshape((n, c, h * wd))?.transpose(1, 2)?.contiguous()?; // (N, L, C)
        let e = layer_norm_last(&x.broadcast_matmul(w)?, &norm.0, &norm.1, 1e-5)?;
        let e = e.broadcast_add(&position_encoding(h, wd, self.d)?.to_dtype(e.dtype())?)?;
        Ok(e.broadcast_sub(&e.mean_keepdim(1)?)?)
    }

    /// `query (B, C, H, W)`, `support (B·k, C, h, w)` (shots of episode `b` are rows
    /// `b·k .. b·k+k`) → attended support features `(B, C, H, W)`.
    pub fn forward(&self, query: &Tensor, support: &Tensor, shots: usize) -> Result<Tensor> {
        let (b, c, hq, wq) = query.dims4()?;
        let (_, _, hs, ws) = support.dims4()?;
        let q = self.embed(query, &self.q, &self.q_norm)?.unsqueeze(1)?; // (B, 1, Lq, d)
        let k = self.embed(support, &self.k, &self.k_norm)?.reshape((b, shots, hs * ws, self.d))?;
        let s = (q.broadcast_matmul(&k.transpose(2, 3)?)? / (self.d as f64).sqrt())?; // (B, k, Lq, Ls)
        let a = softmax(&s, D::Minus1)?;
        let v = support.reshape((b, shots, c, hs * ws))?.transpose(2, 3)?; // (B, k, Ls, C)
        let out = a.matmul(&v.contiguous()?)?.mean(1)?; // (B, Lq, C)
        Ok(out.transpose(1, 2)?.reshape((b, c, hq, wq))?)
    }
}

/// Sinusoidal 2-D position encoding `(h·w, dim)`: the first half of the channels encode
/// the row, the second half the column (sin/cos pairs at geometric frequencies, as in
/// DETR); positions are normalised to `[0, 2π]` so that query and support maps of
/// different sizes share one frame.
pub(crate) fn position_encoding(h: usize, w: usize, dim: usize) -> Result<Tensor> {
    if !dim.is_multiple_of(4) {
        return Err(AgentError::Detector(format!("position encoding dim {dim} is not a multiple of 4")));
    }
    let q = dim / 4;
    let mut v = vec![0f32; h * w * dim];
    for y in 0..h {
        for x in 0..w {
            let p = &mut v[(y * w + x) * dim..(y * w + x + 1) * dim];
            let (py, px) = ((y as f32 + 0.5) / h as f32 * std::f32::consts::TAU, (x as f32 + 0.5) / w as f32 * std::f32::consts::TAU);
            for i in 0..q {
                let f = 10000f32.powf(i as f32 / q as f32).recip() * 8.0;
                p[2 * i] = (py * f).sin();
                p[2 * i + 1] = (py * f).cos();
                p[2 * q + 2 * i] = (px * f).sin();
                p[2 * q + 2 * i + 1] = (px * f).cos();
            }
        }
    }
    Ok(Tensor::from_vec(v, (h * w, dim), &candle_core::Device::Cpu)?)
}
