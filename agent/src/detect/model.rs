//! Models with their variables: seeded construction and safetensors checkpoints.
//!
//! A checkpoint is two files: `NAME.safetensors` (all variables, f32, written by
//! `VarMap::save`, readable with Python's `safetensors.numpy.load_file`) and
//! `NAME.json` (a [`CheckpointMeta`]: kind, config, category ids). Tensor names follow
//! the module paths, e.g. `trunk.stem1.conv.weight` `(32, 3, 3, 3)`,
//! `trunk.res8.b.norm.bias`, `ba.score.weight`, `cisa.q.weight` `(C, d)`,
//! `cisa.q_norm.weight`, `fuse.conv.weight`, `head.tower.conv.weight`,
//! `head.out.weight` `(classes + 4, C, 1, 1)`, `head.out.bias`, and with
//! `DetectorConfig::prototype_logit` `proto.scale` and `proto.offset` `(1)`; the conventional
//! detector has `neck.{a,b}.*` instead of `ba`, `cisa`, `fuse`.
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

use super::config::DetectorConfig;
use super::conventional::Detector;
use super::fewshot::FewShotDetector;
use super::init::seeded_var_builder;
use crate::error::{AgentError, Result};

/// `models/detect/fsod_base.{json,safetensors}`, embedded (2.6 MB): [`FewShotModel::shipped_base`].
const SHIPPED_BASE_JSON: &str = include_str!("../../models/detect/fsod_base.json");
const SHIPPED_BASE_WEIGHTS: &[u8] = include_bytes!("../../models/detect/fsod_base.safetensors");

/// The JSON sidecar of a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// `"fsod"` or `"conventional"`.
    pub kind: String,
    pub config: DetectorConfig,
    /// Heat channel → COCO category id (conventional only; empty for few-shot).
    pub category_ids: Vec<u32>,
}

fn paths(path: &Path) -> (PathBuf, PathBuf) {
    (path.with_extension("safetensors"), path.with_extension("json"))
}

fn save(map: &VarMap, meta: &CheckpointMeta, path: &Path) -> Result<()> {
    let (st, js) = paths(path);
    map.save(&st).map_err(|e| AgentError::Io(format!("{}: {e}", st.display())))?;
    crate::eval::format::write_json(&js, meta)
}

fn read_meta(path: &Path, kind: &str) -> Result<CheckpointMeta> {
    let (_, js) = paths(path);
    let text = std::fs::read_to_string(&js).map_err(|e| AgentError::Io(format!("{}: {e}", js.display())))?;
    let meta: CheckpointMeta = serde_json::from_str(&text).map_err(|e| AgentError::Data(format!("{}: {e}", js.display())))?;
    if meta.kind != kind {
        return Err(AgentError::Data(format!("{} holds a {} model, expected {kind}", js.display(), meta.kind)));
    }
    Ok(meta)
}

fn load_vars(map: &mut VarMap, path: &Path) -> Result<()> {
    let (st, _) = paths(path);
    let names: Vec<String> = map.data().lock().unwrap().keys().cloned().collect();
    let file = candle_core::safetensors::load(&st, &candle_core::Device::Cpu).map_err(|e| AgentError::Io(format!("{}: {e}", st.display())))?;
    if let Some(missing) = names.iter().find(|n| !file.contains_key(*n)) {
        return Err(AgentError::Data(format!("{} lacks tensor {missing}", st.display())));
    }
    map.load(&st).map_err(|e| AgentError::Data(format!("{}: {e}", st.display())))
}

/// Copies every variable of `from` whose name passes `keep` into `to` (same shapes
/// required); returns how many were copied.
fn copy_vars(from: &VarMap, to: &VarMap, keep: impl Fn(&str) -> bool) -> Result<usize> {
    let src = from.data().lock().map_err(|_| AgentError::Detector("poisoned variable map".into()))?;
    let dst = to.data().lock().map_err(|_| AgentError::Detector("poisoned variable map".into()))?;
    let mut n = 0;
    for (name, var) in src.iter().filter(|(n, _)| keep(n)) {
        if let Some(d) = dst.get(name) {
            if d.shape() != var.shape() {
                return Err(AgentError::Detector(format!("tensor {name}: shape {:?} vs {:?}", var.shape(), d.shape())));
            }
            d.set(var.as_tensor())?;
            n += 1;
        }
    }
    Ok(n)
}

fn to_bytes(map: &VarMap) -> Result<Vec<u8>> {
    let data = map.data().lock().map_err(|_| AgentError::Detector("poisoned variable map".into()))?;
    let tensors: Vec<(String, candle_core::Tensor)> = data.iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect();
    let mut sorted = tensors;
    sorted.sort_by(|a, b| a.0.cmp(&b.0));
    let dir = std::env::temp_dir().join(format!("odip-ckpt-{}-{:?}", std::process::id(), std::thread::current().id()));
    std::fs::create_dir_all(&dir).map_err(|e| AgentError::Io(format!("{}: {e}", dir.display())))?;
    let p = dir.join("w.safetensors");
    candle_core::safetensors::save(&sorted.into_iter().collect::<std::collections::HashMap<_, _>>(), &p)?;
    let b = std::fs::read(&p).map_err(|e| AgentError::Io(format!("{}: {e}", p.display())))?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(b)
}

/// Sets every variable of `map` from safetensors `bytes` (each must be there, same shape).
pub(crate) fn from_bytes(map: &VarMap, bytes: &[u8]) -> Result<()> {
    let file = candle_core::safetensors::load_buffer(bytes, &candle_core::Device::Cpu)?;
    let data = map.data().lock().map_err(|_| AgentError::Detector("poisoned variable map".into()))?;
    for (name, var) in data.iter() {
        let t = file.get(name).ok_or_else(|| AgentError::Data(format!("checkpoint bytes lack tensor {name}")))?;
        if t.shape() != var.shape() {
            return Err(AgentError::Data(format!("tensor {name}: shape {:?} in the checkpoint, model has {:?}", t.shape(), var.shape())));
        }
        var.set(t)?;
    }
    Ok(())
}

/// A [`FewShotDetector`] with its variables.
pub struct FewShotModel {
    pub varmap: VarMap,
    pub net: FewShotDetector,
}

impl FewShotModel {
    /// A freshly initialised model; the same seed gives bit-identical weights.
    pub fn new(cfg: &DetectorConfig, seed: u64) -> Result<Self> {
        let varmap = VarMap::new();
        let net = FewShotDetector::new(cfg, seeded_var_builder(&varmap, seed))?;
        Ok(FewShotModel { varmap, net })
    }
    /// Writes `path.safetensors` and `path.json`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let meta = CheckpointMeta { kind: "fsod".into(), config: self.net.config().clone(), category_ids: vec![] };
        save(&self.varmap, &meta, path.as_ref())
    }
    /// An independent copy (same config, same weights, its own variables).
    pub fn try_clone(&self) -> Result<Self> {
        let m = Self::new(self.net.config(), 0)?;
        copy_vars(&self.varmap, &m.varmap, |_| true)?;
        Ok(m)
    }
    /// The weights as safetensors bytes (what [`Self::save`] writes to `.safetensors`).
    pub fn to_safetensors(&self) -> Result<Vec<u8>> {
        to_bytes(&self.varmap)
    }
    /// A model of `cfg` with the weights of [`Self::to_safetensors`] bytes.
    pub fn from_safetensors(cfg: &DetectorConfig, bytes: &[u8]) -> Result<Self> {
        let m = Self::new(cfg, 0)?;
        from_bytes(&m.varmap, bytes)?;
        Ok(m)
    }
    /// The shipped pretrained `f_0` (`models/detect/fsod_base`, see its README),
    /// compiled into the library so that an installed binary or wheel needs no checkout.
    pub fn shipped_base() -> Result<Self> {
        let meta: CheckpointMeta = serde_json::from_str(SHIPPED_BASE_JSON).map_err(|e| AgentError::Data(format!("shipped fsod_base.json: {e}")))?;
        Self::from_safetensors(&meta.config, SHIPPED_BASE_WEIGHTS)
    }
    /// Reads a checkpoint written by [`Self::save`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let meta = read_meta(path.as_ref(), "fsod")?;
        let mut m = Self::new(&meta.config, 0)?;
        load_vars(&mut m.varmap, path.as_ref())?;
        Ok(m)
    }
}

/// A conventional [`Detector`] with its variables.
pub struct ConventionalModel {
    pub varmap: VarMap,
    pub net: Detector,
}

impl ConventionalModel {
    pub fn new(cfg: &DetectorConfig, category_ids: &[u32], seed: u64) -> Result<Self> {
        let varmap = VarMap::new();
        let net = Detector::new(cfg, category_ids, seeded_var_builder(&varmap, seed))?;
        Ok(ConventionalModel { varmap, net })
    }
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let meta = CheckpointMeta { kind: "conventional".into(), config: self.net.config().clone(), category_ids: self.net.category_ids().to_vec() };
        save(&self.varmap, &meta, path.as_ref())
    }
    /// Copies the shared trunk (`trunk.*`) from a few-shot model of the same widths, so
    /// the baseline starts from the same pretrained features as ODIP's `f_0`.
    pub fn init_trunk_from(&self, fsod: &FewShotModel) -> Result<usize> {
        copy_vars(&fsod.varmap, &self.varmap, |n| n.starts_with("trunk."))
    }
    pub fn to_safetensors(&self) -> Result<Vec<u8>> {
        to_bytes(&self.varmap)
    }
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let meta = read_meta(path.as_ref(), "conventional")?;
        let mut m = Self::new(&meta.config, &meta.category_ids, 0)?;
        load_vars(&mut m.varmap, path.as_ref())?;
        Ok(m)
    }
}

/// Either kind of checkpoint, for callers that learn the kind only from the file (the
/// `odip eval` command, the Python binding). Use the concrete models when the kind is known.
pub enum AnyModel {
    FewShot(FewShotModel),
    Conventional(ConventionalModel),
}

impl AnyModel {
    /// Reads `path.json` to learn the kind, then loads the matching model.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let (_, js) = paths(path);
        let text = std::fs::read_to_string(&js).map_err(|e| AgentError::Io(format!("{}: {e}", js.display())))?;
        let meta: CheckpointMeta = serde_json::from_str(&text).map_err(|e| AgentError::Data(format!("{}: {e}", js.display())))?;
        match meta.kind.as_str() {
            "fsod" => Ok(AnyModel::FewShot(FewShotModel::load(path)?)),
            "conventional" => Ok(AnyModel::Conventional(ConventionalModel::load(path)?)),
            other => Err(AgentError::Data(format!("{}: unknown model kind {other:?} (expected \"fsod\" or \"conventional\")", js.display()))),
        }
    }
    /// A checkpoint from its two files' contents: `meta_json` (what `NAME.json` holds)
    /// and `safetensors` (`NAME.safetensors`). Bytes of another architecture are refused,
    /// naming the first tensor that is missing or of another shape.
    pub fn from_bytes(meta_json: &str, safetensors: &[u8]) -> Result<Self> {
        let meta: CheckpointMeta = serde_json::from_str(meta_json).map_err(|e| AgentError::Data(format!("checkpoint metadata: {e}")))?;
        match meta.kind.as_str() {
            "fsod" => Ok(AnyModel::FewShot(FewShotModel::from_safetensors(&meta.config, safetensors)?)),
            "conventional" => {
                let m = ConventionalModel::new(&meta.config, &meta.category_ids, 0)?;
                from_bytes(&m.varmap, safetensors)?;
                Ok(AnyModel::Conventional(m))
            }
            other => Err(AgentError::Data(format!("checkpoint metadata: unknown model kind {other:?} (expected \"fsod\" or \"conventional\")"))),
        }
    }
    /// `"fsod"` or `"conventional"`, as in [`CheckpointMeta::kind`].
    pub fn kind(&self) -> &'static str {
        match self {
            AnyModel::FewShot(_) => "fsod",
            AnyModel::Conventional(_) => "conventional",
        }
    }
    pub fn config(&self) -> &DetectorConfig {
        match self {
            AnyModel::FewShot(m) => m.net.config(),
            AnyModel::Conventional(m) => m.net.config(),
        }
    }
    /// Whether [`super::BoxPredictor::predict`] needs a support set.
    pub fn needs_supports(&self) -> bool {
        matches!(self, AnyModel::FewShot(_))
    }
}
