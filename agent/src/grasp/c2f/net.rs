//! The C2F network ([`C2fNet`], private) and [`C2fModel`], the network with its variables.

use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::{linear, Linear, Module, VarBuilder, VarMap};
use serde::{Deserialize, Serialize};

use super::bins::BINS;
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
}

impl Default for C2fConfig {
    fn default() -> Self {
        C2fConfig { k: 12, edge: [24, 48], point: 96, head: 96 }
    }
}

/// Outputs per (point, bin) after the score: offset xyz, cos 2r, sin 2r, width.
pub const FINE: usize = 6;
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

    /// `f`: `[P, C]`, `idx`: `[P·k]` neighbour rows of `f` → `[P, C_out]`.
    fn forward(&self, f: &Tensor, idx: &Tensor, k: usize) -> Result<Tensor> {
        let (p, c) = f.dims2()?;
        let fj = f.index_select(idx, 0)?;
        let fi = f.unsqueeze(1)?.broadcast_as((p, k, c))?.reshape((p * k, c))?;
        let e = Tensor::cat(&[&fi, &(fj - &fi)?], 1)?;
        let h = self.l2.forward(&self.l1.forward(&e)?.relu()?)?.relu()?;
        let co = h.dim(1)?;
        Ok(h.reshape((p, k, co))?.max(1)?)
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
        let k = self.cfg.k;
        let f1 = self.e1.forward(feats, idx, k)?;
        let f2 = self.e2.forward(&f1, idx, k)?;
        let local = Tensor::cat(&[&f1, &f2], 1)?;
        let pw = self.pw.forward(&local)?.relu()?;
        let (p, c) = pw.dims2()?;
        let n = p / b;
        let global = pw.reshape((b, n, c))?.max_keepdim(1)?.broadcast_as((b, n, c))?.reshape((p, c))?;
        let x = Tensor::cat(&[&local, &pw, &global], 1)?;
        let h = self.h2.forward(&self.h1.forward(&x)?.relu()?)?.relu()?;
        let score = self.score.forward(&h)?;
        let fine = self.fine.forward(&h)?.reshape((p, BINS, FINE))?;
        Ok((score, fine))
    }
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
    config: C2fConfig,
}

/// `models/grasp/c2f.{json,safetensors}`, embedded (0.3 MB): [`C2fModel::shipped`].
const SHIPPED_JSON: &str = include_str!("../../../../models/grasp/c2f.json");
const SHIPPED_WEIGHTS: &[u8] = include_bytes!("../../../../models/grasp/c2f.safetensors");

fn paths(path: &Path) -> (PathBuf, PathBuf) {
    (path.with_extension("safetensors"), path.with_extension("json"))
}

impl C2fModel {
    /// A freshly initialised model; the same seed gives bit-identical weights.
    pub fn new(cfg: &C2fConfig, seed: u64) -> Result<Self> {
        let varmap = VarMap::new();
        let net = C2fNet::new(cfg, seeded_var_builder(&varmap, seed))?;
        Ok(C2fModel { varmap, net, config: cfg.clone() })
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
        Ok((Tensor::from_vec(f, (n, IN_FEATURES), &Device::Cpu)?.to_dtype(DType::F32)?, idx))
    }

    /// Scores (sigmoid) `[N, BINS]` and fine outputs `[N, BINS, FINE]` of one cloud, as vectors.
    pub fn predict(&self, index: &crate::grasp::CloudIndex) -> Result<(Vec<f32>, Vec<f32>)> {
        let (f, idx) = self.inputs(index, 0)?;
        let n = idx.len();
        let idx = Tensor::from_vec(idx, n, &Device::Cpu)?;
        let (s, fine) = self.net.forward(&f, &idx, 1)?;
        let s = candle_nn::ops::sigmoid(&s)?;
        Ok((s.flatten_all()?.to_vec1()?, fine.flatten_all()?.to_vec1()?))
    }
}

