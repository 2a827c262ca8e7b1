//! The C2F network ([`C2fNet`], private) and [`C2fModel`], the network with its variables.

use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::{linear, Linear, Module, VarBuilder, VarMap};
use serde::{Deserialize, Serialize};

use super::bins::BINS;
use super::kernel;
use super::quality::{QualityHead, QUALITY_FEATURES};
use crate::detect::init::seeded_var_builder;
use crate::error::{AgentError, Result};

/// Sizes of the C2F network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct C2fConfig {
    /// Neighbours of each point in the EdgeConv graph, at most the
    /// [`CloudIndex`](crate::grasp::CloudIndex)'s (12 within 3 cm). `12` by default.
    pub k: usize,
    /// Widths of the two EdgeConv layers. `[24, 48]` by default.
    pub edge: [usize; 2],
    /// Width of the point-wise and global features. `96` by default.
    pub point: usize,
    /// Width of the head MLP. `96` by default.
    pub head: usize,
    /// Quality heads of the fine stage, an ensemble: their mean logit ranks the
    /// grasps. `1` by default (and in checkpoints written before there could be more).
    #[serde(default = "one")]
    pub quality_heads: usize,
}

fn one() -> usize {
    1
}

/// candle-nn's sigmoid, the same bits.
fn sigmoid(x: f32) -> f32 {
    ((-x).exp() + 1.0).recip()
}

/// candle's ReLU, the same bits.
fn relu(v: &mut [f32]) {
    for v in v {
        *v = v.max(0f32);
    }
}

/// A tensor's values, row-major.
fn values(t: &Tensor) -> Result<Vec<f32>> {
    Ok(t.flatten_all()?.to_vec1()?)
}

/// `x (m×k, row-major) · Wᵀ (+ bias)`, where `W` is the columns `off..off + k` of an
/// `[n, w_cols]` row-major weight: what candle's `Linear::forward`, or `matmul` by a
/// narrowed weight's transpose, computes for a 2-D input, the same bits (the same `gemm`
/// call, [`matmul_f32`](crate::detect::gemm::matmul_f32), with the bias added after).
/// Where the product is large enough it is cut into one block per thread along the
/// output's longer side: candle's own two-thread `gemm` ran the network slower than one
/// thread.
#[allow(clippy::too_many_arguments)]
fn dense(x: &[f32], m: usize, k: usize, w: &[f32], w_cols: usize, off: usize, n: usize, bias: Option<&[f32]>) -> Vec<f32> {
    debug_assert!(x.len() == m * k && off + k <= w_cols && w.len() >= n * w_cols, "dense: {m}×{k} by columns {off}.. of [{n}, {w_cols}]");
    let mut out = vec![0f32; m * n];
    if m > 0 && n > 0 && k > 0 {
        crate::detect::gemm::matmul_f32(m, n, k, &mut out, x, k, 1, &w[off..], 1, w_cols);
    }
    if let (Some(b), true) = (bias, n > 0) {
        for row in out.chunks_exact_mut(n) {
            for (v, &b) in row.iter_mut().zip(b) {
                *v += b;
            }
        }
    }
    out
}

/// A linear layer's weight `[out, in]` and bias, as values.
fn linear_values(l: &Linear) -> Result<(Vec<f32>, Option<Vec<f32>>)> {
    Ok((values(l.weight())?, l.bias().map(values).transpose()?))
}

impl Default for C2fConfig {
    fn default() -> Self {
        C2fConfig { k: 12, edge: [24, 48], point: 96, head: 96, quality_heads: 1 }
    }
}

/// Neighbours per point the C2F neighbour index keeps (within 3 cm): the most a
/// [`C2fConfig::k`] can use.
pub const INDEX_K: usize = 12;
/// Points at most this far above the table top are the table: no grasp is decoded
/// there, and in training they are negatives in every bin. Metres.
pub const ON_TABLE: f32 = 0.004;

/// Outputs per (point, bin) after the score: offset xyz, the tilt's azimuth as
/// (cos φ, sin φ), the tilt residual, width (see [`bins`](super::bins)).
pub const FINE: usize = 7;
/// Input features per point: position ×10 and normal.
pub const IN_FEATURES: usize = 6;

struct EdgeConv {
    l1: Linear,
    l2: Linear,
}

impl EdgeConv {
    fn new(c_in: usize, c_out: usize, vb: VarBuilder) -> Result<Self> {
        Ok(EdgeConv { l1: linear(2 * c_in, c_out, vb.pp("l1"))?, l2: linear(c_out, c_out, vb.pp("l2"))? })
    }

    /// The first linear's two per-point projections of `f` (`[P, C]`): the point's own
    /// share `(W_a − W_b)·f_i + bias` and the share it gives its neighbours `W_b·f_j`
    /// (see [`Self::forward`]), each `[P, C_out]`.
    fn projections(&self, f: &Tensor) -> Result<(Tensor, Tensor)> {
        let c = f.dim(1)?;
        let w = self.l1.weight();
        let (wa, wb) = (w.narrow(1, 0, c)?, w.narrow(1, c, c)?);
        let own = f.matmul(&(wa - &wb)?.t()?)?;
        let own = match self.l1.bias() {
            Some(b) => own.broadcast_add(b)?,
            None => own,
        };
        Ok((own, f.matmul(&wb.t()?)?))
    }

    /// `f`: `[P, C]`, `idx`: `[P·k]` neighbour rows of `f` → `[P, C_out]`.
    ///
    /// The first linear over the edge feature `[f_i, f_j − f_i]` is
    /// `W·[f_i, f_j − f_i] = (W_a − W_b)·f_i + W_b·f_j` (`W = [W_a, W_b]`), so it is
    /// applied to the `P` points, not the `P·k` edges, and the edges gather the
    /// two projections: k× fewer multiply-adds there, the same function.
    fn forward(&self, f: &Tensor, idx: &Tensor, k: usize) -> Result<Tensor> {
        let p = f.dim(0)?;
        let (own, other) = self.projections(f)?;
        let co = own.dim(1)?;
        let e = other.index_select(idx, 0)?.reshape((p, k, co))?.broadcast_add(&own.unsqueeze(1)?)?;
        // max over the neighbours, then the ReLU: the same values (ReLU is monotone), k× fewer
        let h = self.l2.forward(&e.reshape((p * k, co))?.relu()?)?;
        Ok(h.reshape((p, k, co))?.max(1)?.relu()?)
    }

    /// [`Self::infer`] on tensors, for the tests.
    #[cfg(test)]
    fn forward_infer(&self, f: &Tensor, idx: &[u32], k: usize) -> Result<Tensor> {
        let out = self.infer(&values(f)?, f.dim(1)?, idx, k)?;
        let (co, p) = (self.l2.weight().dim(0)?, f.dim(0)?);
        Ok(Tensor::from_vec(out, (p, co), f.device())?)
    }

    /// [`Self::forward`] for inference (no gradients), on values, the same bits: `f` is
    /// `[P, c]` row-major, the result `[P, C_out]`, `idx` the `[P·k]` neighbour rows of
    /// `f`. After the first linear's projections ([`dense`]), the gather, the sum, the
    /// ReLU, the second linear and the max over the neighbours are one fused pass
    /// ([`kernel::edge_max`], AVX2 and FMA), or, on other CPUs, [`Self::edge_max_candle`].
    fn infer(&self, f: &[f32], c: usize, idx: &[u32], k: usize) -> Result<Vec<f32>> {
        let inputs = self.l1.weight().dim(1)?;
        if c == 0 || !f.len().is_multiple_of(c) || inputs != 2 * c {
            return Err(AgentError::Data(format!("{} values are not rows of {c} features for a layer of {inputs} (2 × {c}) inputs", f.len())));
        }
        let p = f.len() / c;
        if idx.len() != p * k {
            return Err(AgentError::Data(format!("{} neighbour rows for {p} points of {k} neighbours", idx.len())));
        }
        if let Some(&bad) = idx.iter().find(|&&j| j as usize >= p) {
            return Err(AgentError::Data(format!("neighbour row {bad} of {p} points")));
        }
        // the projections of `Self::projections`: f·(W_a − W_b)ᵀ + bias and f·W_bᵀ
        let (w, b1) = linear_values(&self.l1)?;
        let co = w.len() / (2 * c).max(1);
        let diff: Vec<f32> = (0..co * c).map(|q| w[q / c * 2 * c + q % c] - w[q / c * 2 * c + c + q % c]).collect();
        let own = dense(f, p, c, &diff, c, 0, co, b1.as_deref());
        let other = dense(f, p, c, &w, 2 * c, c, co, None);
        let (w2, b2) = linear_values(&self.l2)?;
        let bias = b2.unwrap_or_else(|| vec![0.0; co]);
        match kernel::edge_max(&own, &other, idx, k, &w2, &bias) {
            Some(out) => Ok(out),
            None => self.edge_max_candle(&own, &other, idx, k, &bias, &Device::Cpu),
        }
    }

    /// [`kernel::edge_max`] with candle's matrix product: the gather, the sum and the
    /// ReLU before the second linear are one pass over plain slices, and so are the max
    /// over the neighbours and the ReLU after it, where candle would make a tensor of
    /// each step. Rows `co` wide.
    fn edge_max_candle(&self, own: &[f32], other: &[f32], idx: &[u32], k: usize, bias: &[f32], device: &Device) -> Result<Vec<f32>> {
        let co = bias.len();
        let p = own.len() / co;
        let mut e = Vec::with_capacity(p * k * co);
        for (i, mine) in own.chunks_exact(co).enumerate() {
            for &j in &idx[i * k..(i + 1) * k] {
                let theirs = &other[j as usize * co..(j as usize + 1) * co];
                e.extend(theirs.iter().zip(mine).map(|(&a, &b)| (a + b).max(0.0)));
            }
        }
        // the second linear without its bias, added after the max: rounding is monotone,
        // so max_t (h_t + b) = (max_t h_t) + b bit for bit
        let e = Tensor::from_vec(e, (p * k, co), device)?;
        let h: Vec<f32> = e.matmul(&self.l2.weight().t()?)?.flatten_all()?.to_vec1()?;
        let mut out = Vec::with_capacity(p * co);
        let mut m = vec![0f32; co];
        for edges in h.chunks_exact(k * co) {
            m.copy_from_slice(&edges[..co]);
            for edge in edges.chunks_exact(co).skip(1) {
                for (m, &v) in m.iter_mut().zip(edge) {
                    // candle's max keeps the first of equal values: a select, not f32::max
                    *m = if v > *m { v } else { *m };
                }
            }
            out.extend(m.iter().zip(bias).map(|(&m, &b)| (m + b).max(0.0)));
        }
        Ok(out)
    }
}

/// EdgeConv backbone and per-point coarse/fine head.
pub(crate) struct C2fNet {
    cfg: C2fConfig,
    e1: EdgeConv,
    e2: EdgeConv,
    pw: Linear,
    h1: Linear,
    h2: Linear,
    score: Linear,
    fine: Linear,
}

impl C2fNet {
    fn new(cfg: &C2fConfig, vb: VarBuilder) -> Result<Self> {
        let [a, b] = cfg.edge;
        let cat = a + b + 2 * cfg.point;
        let score_vb = vb.pp("score");
        // score bias at a prior of 1 % so the focal loss starts calm (as RetinaNet)
        let prior = -(99.0f64).ln();
        let score_w = score_vb.get_with_hints((BINS, cfg.head), "weight", candle_nn::init::Init::Randn { mean: 0.0, stdev: 0.01 })?;
        let score_b = score_vb.get_with_hints(BINS, "bias", candle_nn::init::Init::Const(prior))?;
        Ok(C2fNet {
            cfg: cfg.clone(),
            e1: EdgeConv::new(IN_FEATURES, a, vb.pp("edge1"))?,
            e2: EdgeConv::new(a, b, vb.pp("edge2"))?,
            pw: linear(a + b, cfg.point, vb.pp("point"))?,
            h1: linear(cat, cfg.head, vb.pp("head1"))?,
            h2: linear(cfg.head, cfg.head, vb.pp("head2"))?,
            score: Linear::new(score_w, Some(score_b)),
            fine: linear(cfg.head, BINS * FINE, vb.pp("fine"))?,
        })
    }

    /// `feats`: `[B·N, 6]`, `idx`: `[B·N·k]` (u32 rows of `feats`), `b` clouds of
    /// `N` points → (score logits `[B·N, BINS]`, fine `[B·N, BINS, FINE]`).
    pub(crate) fn forward(&self, feats: &Tensor, idx: &Tensor, b: usize) -> Result<(Tensor, Tensor)> {
        let h = self.hidden(feats, idx, b)?;
        Ok((self.score.forward(&h)?, self.fine(&h)?))
    }

    /// Per-point local features `[P, a + b]` (both EdgeConv layers) and point-wise features `[P, point]`.
    fn backbone(&self, feats: &Tensor, idx: &Tensor) -> Result<(Tensor, Tensor)> {
        let k = self.cfg.k;
        let f1 = self.e1.forward(feats, idx, k)?;
        let f2 = self.e2.forward(&f1, idx, k)?;
        let local = Tensor::cat(&[&f1, &f2], 1)?;
        let pw = self.pw.forward(&local)?.relu()?;
        Ok((local, pw))
    }

    /// The head's features `[B·N, head]`, from which score and fine outputs are read.
    fn hidden(&self, feats: &Tensor, idx: &Tensor, b: usize) -> Result<Tensor> {
        let (local, pw) = self.backbone(feats, idx)?;
        let (p, c) = pw.dims2()?;
        let n = p / b;
        let global = pw.reshape((b, n, c))?.max_keepdim(1)?.broadcast_as((b, n, c))?.reshape((p, c))?;
        let x = Tensor::cat(&[&local, &pw, &global], 1)?;
        Ok(self.h2.forward(&self.h1.forward(&x)?.relu()?)?.relu()?)
    }

    /// [`Self::hidden_rows`] on tensors, for the tests.
    #[cfg(test)]
    fn hidden_at(&self, feats: &Tensor, idx: &[u32], rows: &[u32]) -> Result<Tensor> {
        let h = self.hidden_rows(&values(feats)?, idx, rows)?;
        Ok(Tensor::from_vec(h, (rows.len(), self.cfg.head), feats.device())?)
    }

    /// [`Self::hidden`] of one cloud at its points `rows` only, for inference, on values
    /// (`feats` `[N, 6]` row-major; the result `[R, head]`): the backbone and the global
    /// feature see every point, the head runs on `rows`, and the global feature's share of
    /// the first head layer (the same for every point) is computed once. The same function
    /// as `hidden`, not the same bits. Candle's arithmetic in candle's order, op by op, on
    /// plain slices: the EdgeConv layers ([`EdgeConv::infer`]), the point-wise layer, the
    /// global max, then the head.
    fn hidden_rows(&self, feats: &[f32], idx: &[u32], rows: &[u32]) -> Result<Vec<f32>> {
        let k = self.cfg.k;
        let ([a, b], c, head) = (self.cfg.edge, self.cfg.point, self.cfg.head);
        let f1 = self.e1.infer(feats, IN_FEATURES, idx, k)?;
        let f2 = self.e2.infer(&f1, a, idx, k)?;
        let nl = a + b;
        let mut local = Vec::with_capacity(f1.len() / a * nl);
        for (x, y) in f1.chunks_exact(a).zip(f2.chunks_exact(b)) {
            local.extend_from_slice(x);
            local.extend_from_slice(y);
        }
        let (wp, bp) = linear_values(&self.pw)?;
        let p = f1.len() / a;
        let mut pw = dense(&local, p, nl, &wp, nl, 0, c, bp.as_deref());
        relu(&mut pw);
        if pw.is_empty() {
            return Err(AgentError::Data("a cloud of no points has no global feature".into()));
        }
        // the global feature: the max over the points (the first of equal values, as candle)
        let mut gmax = pw[..c].to_vec();
        for row in pw.chunks_exact(c).skip(1) {
            for (m, &v) in gmax.iter_mut().zip(row) {
                *m = if v > *m { v } else { *m };
            }
        }
        // the first head layer's weight is [W_local, W_point, W_global]
        let (w1, b1) = linear_values(&self.h1)?;
        let w1c = nl + 2 * c;
        let mut g = dense(&gmax, 1, c, &w1, w1c, nl + c, head, None);
        if let Some(b1) = b1 {
            for (g, b) in g.iter_mut().zip(b1) {
                *g += b;
            }
        }
        let select =
            |src: &[f32], width: usize| -> Vec<f32> { rows.iter().flat_map(|&r| src[r as usize * width..(r as usize + 1) * width].iter().copied()).collect() };
        let r = rows.len();
        let ya = dense(&select(&local, nl), r, nl, &w1, w1c, 0, head, None);
        let yb = dense(&select(&pw, c), r, c, &w1, w1c, nl, head, None);
        let mut y: Vec<f32> = ya.iter().zip(&yb).enumerate().map(|(q, (&ya, &yb))| (ya + yb) + g[q % head]).collect();
        relu(&mut y);
        let (w2, b2) = linear_values(&self.h2)?;
        let mut h = dense(&y, r, head, &w2, head, 0, head, b2.as_deref());
        relu(&mut h);
        Ok(h)
    }

    /// Fine outputs `[R, BINS, FINE]` of head features `h` (`[R, head]`).
    fn fine(&self, h: &Tensor) -> Result<Tensor> {
        let r = h.dim(0)?;
        Ok(self.fine.forward(h)?.reshape((r, BINS, FINE))?)
    }
}

/// Head features of some of one cloud's points, from [`C2fModel::scores`]: the
/// fine outputs of the points a caller decodes come from [`C2fModel::fine_at`],
/// so that a proposal computes them for a few hundred (point, bin) pairs, not
/// for all 2,048 points × 48 bins.
pub struct C2fHidden {
    /// `[R, head]`, row-major.
    h: Vec<f32>,
    head: usize,
}

/// Checkpoint metadata, next to the safetensors file.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Meta {
    kind: String,
    config: C2fConfig,
}

/// A [`C2fNet`] with its variables: build, save, load.
pub struct C2fModel {
    pub varmap: VarMap,
    pub(crate) net: C2fNet,
    /// The quality heads: the first's variables are `quality.*`, head `i`'s `quality.{i}.*`.
    pub(crate) quality: Vec<QualityHead>,
    config: C2fConfig,
}

/// `models/grasp/c2f.{json,safetensors}`, embedded (0.3 MB): [`C2fModel::shipped`].
const SHIPPED_JSON: &str = include_str!("../../../models/grasp/c2f.json");
const SHIPPED_WEIGHTS: &[u8] = include_bytes!("../../../models/grasp/c2f.safetensors");

fn paths(path: &Path) -> (PathBuf, PathBuf) {
    (path.with_extension("safetensors"), path.with_extension("json"))
}

impl C2fModel {
    /// A freshly initialised model; the same seed gives bit-identical weights.
    pub fn new(cfg: &C2fConfig, seed: u64) -> Result<Self> {
        if !(1..=INDEX_K).contains(&cfg.k) {
            return Err(AgentError::Data(format!("C2F config k = {} is not in 1..={INDEX_K} (the neighbour index keeps {INDEX_K})", cfg.k)));
        }
        let varmap = VarMap::new();
        let net = C2fNet::new(cfg, seeded_var_builder(&varmap, seed))?;
        if cfg.quality_heads == 0 {
            return Err(AgentError::Data("C2F config quality_heads = 0: the fine stage needs at least one".into()));
        }
        let mut model = C2fModel { varmap, net, quality: Vec::new(), config: C2fConfig { quality_heads: 0, ..cfg.clone() } };
        model.add_quality_heads(cfg.quality_heads, seed)?;
        Ok(model)
    }

    /// Grows the quality ensemble to `heads`, freshly initialised ones (seeded by
    /// `seed` and their names) after those it has; fewer than it has is an error.
    pub fn with_quality_heads(mut self, heads: usize, seed: u64) -> Result<Self> {
        if heads < self.quality.len() {
            return Err(AgentError::Data(format!("{heads} quality heads asked of a model with {}: heads are added, not dropped", self.quality.len())));
        }
        self.add_quality_heads(heads, seed)?;
        Ok(self)
    }

    fn add_quality_heads(&mut self, heads: usize, seed: u64) -> Result<()> {
        for i in self.quality.len()..heads {
            // their own names, so the network's initial weights are those of a model without them
            let name = if i == 0 { "quality".to_string() } else { format!("quality.{i}") };
            self.quality.push(QualityHead::new(seeded_var_builder(&self.varmap, seed).pp(name))?);
        }
        self.config.quality_heads = heads;
        Ok(())
    }

    pub fn config(&self) -> &C2fConfig {
        &self.config
    }

    /// Writes `path.safetensors` (every variable, f32) and `path.json` (the config).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let (st, js) = paths(path.as_ref());
        self.varmap.save(&st).map_err(|e| AgentError::Io(format!("{}: {e}", st.display())))?;
        let meta = Meta { kind: "c2f".into(), config: self.config.clone() };
        let text = serde_json::to_string_pretty(&meta).map_err(|e| AgentError::Data(e.to_string()))?;
        std::fs::write(&js, text).map_err(|e| AgentError::Io(format!("{}: {e}", js.display())))
    }

    /// Reads a checkpoint written by [`C2fModel::save`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let (st, js) = paths(path.as_ref());
        let text = std::fs::read_to_string(&js).map_err(|e| AgentError::Io(format!("{}: {e}", js.display())))?;
        let bytes = std::fs::read(&st).map_err(|e| AgentError::Io(format!("{}: {e}", st.display())))?;
        Self::from_parts(&text, &bytes, &js.display().to_string(), &st.display().to_string())
    }

    /// The shipped checkpoint (`models/grasp/c2f`, see its report), compiled into the
    /// library so that an installed binary or wheel needs no checkout.
    pub fn shipped() -> Result<Self> {
        Self::from_parts(SHIPPED_JSON, SHIPPED_WEIGHTS, "shipped c2f.json", "shipped c2f.safetensors")
    }

    /// A model from the two files' contents (`json_name`, `st_name` name them in errors).
    fn from_parts(json: &str, weights: &[u8], json_name: &str, st_name: &str) -> Result<Self> {
        let meta: Meta = serde_json::from_str(json).map_err(|e| AgentError::Data(format!("{json_name}: {e}")))?;
        if meta.kind != "c2f" {
            return Err(AgentError::Data(format!("{json_name} holds a {} model, expected c2f", meta.kind)));
        }
        let model = C2fModel::new(&meta.config, 0)?;
        crate::detect::model::from_bytes(&model.varmap, weights).map_err(|e| AgentError::Data(format!("{st_name}: {e}")))?;
        Ok(model)
    }

    /// Network inputs of one cloud: features `[N, 6]` and neighbour rows `[N·k]`
    /// offset by `row0` (for batching).
    pub fn inputs(&self, index: &crate::grasp::CloudIndex, row0: usize) -> Result<(Tensor, Vec<u32>)> {
        let (f, idx) = self.input_values(index, row0);
        Ok((Tensor::from_vec(f, (index.points.len(), IN_FEATURES), &Device::Cpu)?.to_dtype(DType::F32)?, idx))
    }

    /// [`Self::inputs`] as values: features `[N·6]` row-major and the neighbour rows.
    fn input_values(&self, index: &crate::grasp::CloudIndex, row0: usize) -> (Vec<f32>, Vec<u32>) {
        let n = index.points.len();
        let mut f = Vec::with_capacity(n * IN_FEATURES);
        for (p, nrm) in index.points.iter().zip(&index.normals) {
            f.extend_from_slice(&[p.x * 10.0, p.y * 10.0, p.z * 10.0, nrm.x, nrm.y, nrm.z]);
        }
        let k = self.config.k;
        let mut idx = Vec::with_capacity(n * k);
        for (i, nb) in index.neighbours.iter().enumerate() {
            for t in 0..k {
                // fewer neighbours within 3 cm than k: repeat the point itself
                idx.push((row0 + nb.get(t).map_or(i, |&j| j as usize)) as u32);
            }
        }
        (f, idx)
    }

    /// Scores (sigmoid) `[N, BINS]` and fine outputs `[N, BINS, FINE]` of one cloud, as vectors
    /// (the inference path of [`Self::scores`] and [`Self::fine_at`] over every point).
    pub fn predict(&self, index: &crate::grasp::CloudIndex) -> Result<(Vec<f32>, Vec<f32>)> {
        let all: Vec<u32> = (0..index.points.len() as u32).collect();
        let (s, hidden) = self.scores(index, &all)?;
        Ok((s, self.fine_at(&hidden, &all)?))
    }

    /// Scores (sigmoid) `[rows.len(), BINS]` of the cloud's points `rows`, and
    /// their head features for [`Self::fine_at`]. The network sees the whole
    /// cloud; only the head is limited to `rows` (a policy skips the table).
    pub fn scores(&self, index: &crate::grasp::CloudIndex, rows: &[u32]) -> Result<(Vec<f32>, C2fHidden)> {
        let n = index.points.len();
        if let Some(&bad) = rows.iter().find(|&&r| r as usize >= n) {
            return Err(AgentError::Data(format!("row {bad} of a {n}-point cloud")));
        }
        if index.normals.len() != n || index.neighbours.len() != n {
            return Err(AgentError::Data(format!(
                "a neighbour index of {n} points with {} normals and {} neighbour lists",
                index.normals.len(),
                index.neighbours.len()
            )));
        }
        let (f, idx) = self.input_values(index, 0);
        let h = self.net.hidden_rows(&f, &idx, rows)?;
        let head = self.net.cfg.head;
        let (ws, bs) = linear_values(&self.net.score)?;
        let mut s = dense(&h, rows.len(), head, &ws, head, 0, BINS, bs.as_deref());
        for v in &mut s {
            *v = sigmoid(*v);
        }
        Ok((s, C2fHidden { h, head }))
    }

    /// The quality head's probability that each grasp holds, from its
    /// [`grasp_features`](super::quality::grasp_features).
    /// With several heads, the sigmoid of their mean logit.
    pub fn quality(&self, features: &[[f32; QUALITY_FEATURES]]) -> Result<Vec<f32>> {
        let mut sum = vec![0f32; features.len()];
        for head in &self.quality {
            for (s, l) in sum.iter_mut().zip(head.logits(features)?) {
                *s += l;
            }
        }
        let n = self.quality.len() as f32;
        Ok(sum.into_iter().map(|s| sigmoid(s / n)).collect())
    }

    /// Each quality head's own probabilities, `[head][row]`.
    pub fn quality_per_head(&self, features: &[[f32; QUALITY_FEATURES]]) -> Result<Vec<Vec<f32>>> {
        self.quality.iter().map(|h| Ok(h.logits(features)?.into_iter().map(sigmoid).collect())).collect()
    }

    /// Fine outputs `[at.len(), BINS, FINE]` of the points at positions `at`
    /// of the `rows` given to [`Self::scores`].
    pub fn fine_at(&self, hidden: &C2fHidden, at: &[u32]) -> Result<Vec<f32>> {
        let (head, r) = (hidden.head, hidden.h.len() / hidden.head.max(1));
        if let Some(&bad) = at.iter().find(|&&a| a as usize >= r) {
            return Err(AgentError::Data(format!("position {bad} of {r} scored points")));
        }
        let rows: Vec<f32> = at.iter().flat_map(|&a| hidden.h[a as usize * head..(a as usize + 1) * head].iter().copied()).collect();
        let (wf, bf) = linear_values(&self.net.fine)?;
        Ok(dense(&rows, at.len(), head, &wf, head, 0, BINS * FINE, bf.as_deref()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::CloudIndex;
    use nalgebra::Point3;

    fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
    }

    /// A small pile: a table grid and a block, 1,000 points.
    fn cloud() -> Vec<[f32; 3]> {
        let mut c: Vec<[f32; 3]> = (0..900).map(|i| [-0.12 + 0.008 * (i % 30) as f32, -0.12 + 0.008 * (i / 30) as f32, 0.0]).collect();
        c.extend((0..100).map(|i| [0.01 + 0.003 * (i % 10) as f32, -0.02 + 0.003 * (i / 10) as f32, 0.03 + 0.0005 * (i % 7) as f32]));
        c
    }

    /// A model of `seed` and its inputs (features, neighbour rows) for [`cloud`].
    fn model_and_inputs(seed: u64) -> (C2fModel, Tensor, Tensor) {
        let model = C2fModel::new(&C2fConfig::default(), seed).unwrap();
        let index = CloudIndex::new(&cloud(), INDEX_K, Point3::new(0.0, 0.0, 0.45));
        let (f, idx) = model.inputs(&index, 0).unwrap();
        let n = idx.len();
        (model, f, Tensor::from_vec(idx, n, &Device::Cpu).unwrap())
    }

    /// The factorised EdgeConv equals the per-edge formula `MLP([f_i, f_j − f_i])`.
    #[test]
    fn edgeconv_factorisation_is_the_per_edge_formula() {
        let (model, f, idx) = model_and_inputs(5);
        let (e, k) = (&model.net.e1, model.config().k);
        let fast = e.forward(&f, &idx, k).unwrap();
        let (p, c) = f.dims2().unwrap();
        let fj = f.index_select(&idx, 0).unwrap();
        let fi = f.unsqueeze(1).unwrap().broadcast_as((p, k, c)).unwrap().reshape((p * k, c)).unwrap();
        let edge = Tensor::cat(&[&fi, &(fj - &fi).unwrap()], 1).unwrap();
        let h = e.l2.forward(&e.l1.forward(&edge).unwrap().relu().unwrap()).unwrap().relu().unwrap();
        let slow = h.reshape((p, k, h.dim(1).unwrap())).unwrap().max(1).unwrap();
        assert!(max_abs_diff(&fast, &slow) < 1e-5, "EdgeConv differs by {}", max_abs_diff(&fast, &slow));
    }

    /// The inference EdgeConv gives the training one's values bit for bit, on both layers.
    #[test]
    fn inference_edgeconv_is_the_training_one_bit_for_bit() {
        let (model, f, idx) = model_and_inputs(7);
        let k = model.config().k;
        let rows: Vec<u32> = idx.to_vec1().unwrap();
        let train1 = model.net.e1.forward(&f, &idx, k).unwrap();
        let infer1 = model.net.e1.forward_infer(&f, &rows, k).unwrap();
        let bits = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap().into_iter().map(f32::to_bits).collect::<Vec<_>>();
        assert_eq!(bits(&train1), bits(&infer1));
        assert_eq!(bits(&model.net.e2.forward(&train1, &idx, k).unwrap()), bits(&model.net.e2.forward_infer(&infer1, &rows, k).unwrap()));
        assert!(model.net.e1.forward_infer(&f, &rows[1..], k).is_err(), "a short neighbour list is an error");
        let mut bad = rows.clone();
        bad[3] = f.dim(0).unwrap() as u32;
        assert!(model.net.e1.forward_infer(&f, &bad, k).is_err(), "a row past the points is an error");
    }

    /// The fused kernel gives the candle fallback's bits, on both layers' widths (where
    /// the CPU has AVX2 and FMA; elsewhere the kernel declines and the fallback runs).
    #[test]
    fn fused_edge_kernel_is_candle_bit_for_bit() {
        let (model, f, idx) = model_and_inputs(8);
        let k = model.config().k;
        let rows: Vec<u32> = idx.to_vec1().unwrap();
        let f1 = model.net.e1.forward_infer(&f, &rows, k).unwrap();
        for (e, x) in [(&model.net.e1, &f), (&model.net.e2, &f1)] {
            let (own, other) = e.projections(x).unwrap();
            let own: Vec<f32> = own.flatten_all().unwrap().to_vec1().unwrap();
            let other: Vec<f32> = other.flatten_all().unwrap().to_vec1().unwrap();
            let bias: Vec<f32> = e.l2.bias().unwrap().to_vec1().unwrap();
            let w: Vec<f32> = e.l2.weight().flatten_all().unwrap().to_vec1().unwrap();
            let slow = e.edge_max_candle(&own, &other, &rows, k, &bias, &Device::Cpu).unwrap();
            assert!(slow.iter().any(|&v| v > 0.0), "a layer with no active output tests little");
            match kernel::edge_max(&own, &other, &rows, k, &w, &bias) {
                Some(fast) => assert_eq!(fast.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), slow.iter().map(|v| v.to_bits()).collect::<Vec<_>>()),
                None => assert!(!kernel::available(), "the kernel declined on a CPU with AVX2 and FMA"),
            }
        }
    }

    /// [`dense`] is candle's `Linear::forward`, and `matmul` by a narrowed weight's
    /// transpose, to the bit, on one thread and on several (where its rows are cut into
    /// blocks: 2,048 × 48 outputs of 24 inputs is past the split's threshold).
    #[test]
    fn dense_is_candle_bit_for_bit() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let vb = seeded_var_builder(&vm, 3);
        let lin = linear(24, 48, vb.pp("a")).unwrap();
        let wide = linear(72, 40, vb.pp("b")).unwrap();
        let x = Tensor::randn(0f32, 1.0, (2048, 24), &dev).unwrap();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let want = bits(&values(&lin.forward(&x).unwrap()).unwrap());
        // columns 24..48 of a [40, 72] weight, as the first head layer's shares are
        let want_narrow = bits(&values(&x.matmul(&wide.weight().narrow(1, 24, 24).unwrap().t().unwrap()).unwrap()).unwrap());
        let (xv, (w, b), (ww, _)) = (values(&x).unwrap(), linear_values(&lin).unwrap(), linear_values(&wide).unwrap());
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let (got, got_narrow) = pool.install(|| (dense(&xv, 2048, 24, &w, 24, 0, 48, b.as_deref()), dense(&xv, 2048, 24, &ww, 72, 24, 40, None)));
            assert_eq!(bits(&got), want, "Linear::forward on {threads} threads");
            assert_eq!(bits(&got_narrow), want_narrow, "a narrowed weight on {threads} threads");
        }
    }

    /// The slice path of the head ([`C2fNet::hidden_rows`], then the score and fine
    /// layers as [`C2fModel::scores`] and [`C2fModel::fine_at`] apply them) gives the
    /// bits of the candle path it replaced, on one thread and on two: the global
    /// feature's 1-row product, the head's row-split products and the fine layer's
    /// column-split one (300 rows × 336 outputs) included.
    #[test]
    fn slice_head_is_the_candle_head_bit_for_bit() {
        let (model, f, idx) = model_and_inputs(5);
        let net = &model.net;
        let rows: Vec<u32> = (0..1000).step_by(3).take(300).collect();
        let rows_t = Tensor::from_vec(rows.clone(), rows.len(), &Device::Cpu).unwrap();
        // the candle path as it was (its backbone is the training one, the same bits as
        // the inference kernels: `inference_edgeconv_is_the_training_one_bit_for_bit`)
        let (local, pw) = net.backbone(&f, &idx).unwrap();
        let (nl, c) = (local.dim(1).unwrap(), pw.dim(1).unwrap());
        let w = net.h1.weight();
        let (wl, wp, wg) = (w.narrow(1, 0, nl).unwrap(), w.narrow(1, nl, c).unwrap(), w.narrow(1, nl + c, c).unwrap());
        let g = pw.max_keepdim(0).unwrap().matmul(&wg.t().unwrap()).unwrap().broadcast_add(&net.h1.bias().unwrap().unsqueeze(0).unwrap()).unwrap();
        let y = (local.index_select(&rows_t, 0).unwrap().matmul(&wl.t().unwrap()).unwrap()
            + pw.index_select(&rows_t, 0).unwrap().matmul(&wp.t().unwrap()).unwrap())
        .unwrap();
        let h = net.h2.forward(&y.broadcast_add(&g).unwrap().relu().unwrap()).unwrap().relu().unwrap();
        let score = candle_nn::ops::sigmoid(&net.score.forward(&h).unwrap()).unwrap();
        let fine = net.fine(&h).unwrap();
        let bits = |t: &Tensor| values(t).unwrap().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let (fv, iv) = (values(&f).unwrap(), idx.to_vec1::<u32>().unwrap());
        let (ws, bs) = linear_values(&net.score).unwrap();
        let (wf, bf) = linear_values(&net.fine).unwrap();
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let (hv, sv, finev) = pool.install(|| {
                let hv = net.hidden_rows(&fv, &iv, &rows).unwrap();
                let head = net.cfg.head;
                let sv: Vec<f32> = dense(&hv, rows.len(), head, &ws, head, 0, BINS, bs.as_deref()).into_iter().map(sigmoid).collect();
                let finev = dense(&hv, rows.len(), head, &wf, head, 0, BINS * FINE, bf.as_deref());
                (hv, sv, finev)
            });
            let b = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(b(&hv), bits(&h), "head features on {threads} threads");
            assert_eq!(b(&sv), bits(&score), "scores on {threads} threads");
            assert_eq!(b(&finev), bits(&fine), "fine outputs on {threads} threads");
        }
    }

    /// The inference path (head on some rows, the global feature's share as one row)
    /// equals the training path at those rows.
    #[test]
    fn inference_head_is_the_training_head() {
        let (model, f, idx) = model_and_inputs(6);
        let full = model.net.hidden(&f, &idx, 1).unwrap();
        let rows: Vec<u32> = vec![0, 17, 899, 900, 950, 999];
        let rows_t = Tensor::from_vec(rows.clone(), rows.len(), &Device::Cpu).unwrap();
        let part = model.net.hidden_at(&f, &idx.to_vec1::<u32>().unwrap(), &rows).unwrap();
        let want = full.index_select(&rows_t, 0).unwrap();
        let d = max_abs_diff(&part, &want);
        let scale = want.abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
        assert!(scale > 0.0 && d <= 1e-5 * (1.0 + scale), "head features differ by {d} (scale {scale})");
    }
}
