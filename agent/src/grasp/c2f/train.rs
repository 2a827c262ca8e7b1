//! Grasp trials as training data, label assignment and the C2F training loop.
//!
//! A [`GraspSample`] is one physically executed trial in the cell: the cloud
//! the robot saw, the action it executed, and whether the object was still
//! held after the lift (`StepInfo::grasp_success`). Sets of them are stored
//! as one safetensors file (`cloud [M, N, 3]`, `grasp [M, 8]` = position,
//! quaternion w x y z, width; `success [M]`; `category [M]` as
//! `Category::NOVEL` indices) — see [`save_samples`] / [`load_samples`].

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use odip_env::GorAction;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::bins::{axis_neighbours, encode, BINS};
use super::net::{C2fConfig, C2fModel, FINE, INDEX_K, IN_FEATURES, ON_TABLE};
use super::quality::{grasp_features, mirrored, HeightField, QUALITY_FEATURES};
use crate::error::{AgentError, Result};
use crate::grasp::pose::action_pose;
use crate::grasp::CloudIndex;

/// One executed grasp trial.
#[derive(Clone, Debug)]
pub struct GraspSample {
    pub cloud: Vec<[f32; 3]>,
    pub action: GorAction,
    pub success: bool,
    /// Index into `Category::NOVEL` of the pile's category.
    pub category: u8,
}

impl GraspSample {
    /// The quality-head features of the trial's own grasp on the cloud it saw.
    pub fn quality_features(&self) -> [f32; QUALITY_FEATURES] {
        let pts: Vec<Point3<f32>> = self.cloud.iter().map(|p| Point3::new(p[0], p[1], p[2])).collect();
        // the cell's table top is at z = 0
        grasp_features(&HeightField::new(&pts, 0.0), &action_pose(&self.action), self.action.width)
    }
}

/// Writes samples (all with clouds of one size) to a safetensors file.
pub fn save_samples(samples: &[GraspSample], path: impl AsRef<Path>) -> Result<()> {
    let path = path.as_ref();
    let m = samples.len();
    if m == 0 {
        return Err(AgentError::Data("no grasp samples to save".into()));
    }
    let n = samples[0].cloud.len();
    if let Some((i, s)) = samples.iter().enumerate().find(|(_, s)| s.cloud.len() != n) {
        return Err(AgentError::Data(format!("sample {i} has {} cloud points, sample 0 has {n}", s.cloud.len())));
    }
    let cloud: Vec<f32> = samples.iter().flat_map(|s| s.cloud.iter().flatten().copied()).collect();
    let grasp: Vec<f32> = samples.iter().flat_map(|s| s.action.position.into_iter().chain(s.action.orientation).chain([s.action.width])).collect();
    let mut t = HashMap::new();
    t.insert("cloud".to_string(), Tensor::from_vec(cloud, (m, n, 3), &Device::Cpu)?);
    t.insert("grasp".to_string(), Tensor::from_vec(grasp, (m, 8), &Device::Cpu)?);
    t.insert("success".to_string(), Tensor::from_vec(samples.iter().map(|s| s.success as u8 as f32).collect::<Vec<_>>(), m, &Device::Cpu)?);
    t.insert("category".to_string(), Tensor::from_vec(samples.iter().map(|s| s.category as f32).collect::<Vec<_>>(), m, &Device::Cpu)?);
    candle_core::safetensors::save(&t, path).map_err(|e| AgentError::Io(format!("{}: {e}", path.display())))
}

/// Reads samples written by [`save_samples`].
pub fn load_samples(path: impl AsRef<Path>) -> Result<Vec<GraspSample>> {
    let path = path.as_ref();
    let t = candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| AgentError::Io(format!("{}: {e}", path.display())))?;
    let get = |k: &str| t.get(k).ok_or_else(|| AgentError::Data(format!("{} lacks tensor {k}", path.display())));
    let cloud = get("cloud")?;
    let (m, n, _) = cloud.dims3()?;
    let cloud: Vec<f32> = cloud.flatten_all()?.to_vec1()?;
    let grasp: Vec<f32> = get("grasp")?.flatten_all()?.to_vec1()?;
    let success: Vec<f32> = get("success")?.to_vec1()?;
    let category: Vec<f32> = get("category")?.to_vec1()?;
    if grasp.len() != m * 8 || success.len() != m || category.len() != m {
        return Err(AgentError::Data(format!("{}: tensors disagree on the number of samples ({m})", path.display())));
    }
    Ok((0..m)
        .map(|i| {
            let g = &grasp[i * 8..i * 8 + 8];
            GraspSample {
                cloud: cloud[i * n * 3..(i + 1) * n * 3].chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
                action: GorAction { position: [g[0], g[1], g[2]], orientation: [g[3], g[4], g[5], g[6]], width: g[7], release: None },
                success: success[i] > 0.5,
                category: category[i] as u8,
            }
        })
        .collect())
}

/// Tunables of [`train_c2f`].
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainGraspConfig {
    pub model: C2fConfig,
    /// Optimiser steps. `3000` by default.
    pub steps: usize,
    /// Stop early after this many seconds. `420` by default.
    pub max_seconds: f64,
    /// Clouds a step. `1` by default.
    pub batch: usize,
    /// Adam learning rate (no weight decay). `1e-3` by default, as the original.
    pub lr: f64,
    /// Weight of the (point, bin) pairs no trial labelled, as negatives. `0.05` by default.
    pub unlabelled_weight: f32,
    /// Radius around a trial's TCP whose points take its label, metres. `0.025` by default.
    pub label_radius: f32,
    /// Weight of a trial's label in the two bins beside its own in closing-axis
    /// direction (±15°: a grasp turned that little mostly ends the same). `0.5` by default.
    pub neighbour_weight: f32,
    /// Held-out fraction (the last samples) for the validation AUC. `0.1` by default.
    pub val_fraction: f32,
    /// Optimiser steps of the quality head (after the network's). `3000` by default.
    pub quality_steps: usize,
    /// Grasps a quality-head step (each trial mirrored four ways). `256` by default.
    pub quality_batch: usize,
    pub seed: u64,
}

impl Default for TrainGraspConfig {
    fn default() -> Self {
        TrainGraspConfig {
            model: C2fConfig::default(),
            steps: 3000,
            max_seconds: 420.0,
            batch: 1,
            lr: 1e-3,
            unlabelled_weight: 0.05,
            label_radius: 0.025,
            neighbour_weight: 0.5,
            val_fraction: 0.1,
            quality_steps: 3000,
            quality_batch: 256,
            seed: 0,
        }
    }
}

/// What [`train_c2f`] measured.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct TrainGraspReport {
    pub samples: usize,
    pub train_samples: usize,
    pub positives: usize,
    pub steps: usize,
    pub seconds: f64,
    /// `(step, focal, regression)` every 50 steps (means over those steps).
    pub losses: Vec<(usize, f32, f32)>,
    /// Held-out AUC of the trial's mean score (at its points and bin) against its outcome.
    pub val_auc: Option<f32>,
    /// Held-out AUC of the quality heads' probability (the ensemble's) for the trial's grasp.
    #[serde(default)]
    pub quality_val_auc: Option<f32>,
    /// The same of each quality head alone (the ensemble's members).
    #[serde(default)]
    pub quality_head_val_aucs: Vec<Option<f32>>,
    /// `(step, loss)` of the quality head every 500 steps (means over those steps).
    #[serde(default)]
    pub quality_losses: Vec<(usize, f32)>,
}

/// A sample prepared once: features, graph, the rows near the TCP and on the table.
struct Prepared {
    points: Vec<Point3<f32>>,
    feats: Vec<f32>,
    idx: Vec<u32>,
    near: Vec<u32>,
    table: Vec<u32>,
    tcp: Point3<f32>,
    rot: UnitQuaternion<f32>,
    width: f32,
    success: bool,
}

fn prepare(model: &C2fModel, s: &GraspSample, radius: f32) -> Result<Prepared> {
    crate::grasp::validate_cloud(&s.cloud)?;
    // the N-table camera looks down from 0.45 m over the tray centre
    let index = CloudIndex::new(&s.cloud, INDEX_K, Point3::new(0.0, 0.0, 0.45));
    let (f, idx) = model.inputs(&index, 0)?;
    let pose = action_pose(&s.action);
    let tcp = Point3::from(pose.translation.vector);
    let mut near = Vec::new();
    index.radius_unordered(&tcp, radius, &mut near);
    near.retain(|&j| index.points[j as usize].z > ON_TABLE);
    let table = (0..index.points.len() as u32).filter(|&j| index.points[j as usize].z <= ON_TABLE).collect();
    Ok(Prepared {
        points: index.points.clone(),
        feats: f.flatten_all()?.to_vec1()?,
        idx,
        near,
        table,
        tcp,
        rot: pose.rotation,
        width: s.action.width,
        success: s.success,
    })
}

/// Dense targets of one prepared sample rotated by `quarter` quarter turns about world z.
struct Targets {
    feats: Vec<f32>,
    target: Vec<f32>,
    weight: Vec<f32>,
    /// `(row·BINS + bin, [offset xyz, cos φ, sin φ, tilt residual, width])` of the positives.
    fine: Vec<(u32, [f32; FINE])>,
}

fn targets(p: &Prepared, quarter: u32, unlabelled: f32, neighbour: f32) -> Targets {
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), quarter as f32 * std::f32::consts::FRAC_PI_2);
    let n = p.points.len();
    let mut feats = p.feats.clone();
    for i in 0..n {
        let f = &mut feats[i * IN_FEATURES..(i + 1) * IN_FEATURES];
        let (q, m) = (r * Vector3::new(f[0], f[1], f[2]), r * Vector3::new(f[3], f[4], f[5]));
        f.copy_from_slice(&[q.x, q.y, q.z, m.x, m.y, m.z]);
    }
    let mut target = vec![0.0f32; n * BINS];
    let mut weight = vec![unlabelled; n * BINS];
    for &j in &p.table {
        weight[j as usize * BINS..(j as usize + 1) * BINS].fill(1.0);
    }
    let rot = r * p.rot;
    let e = encode(&(rot * Vector3::z()), &(rot * Vector3::x()));
    let tcp = r * p.tcp;
    let label = if p.success { 1.0 } else { 0.0 };
    let mut fine = Vec::new();
    for &j in &p.near {
        let row = j as usize * BINS;
        for b in axis_neighbours(e.bin) {
            weight[row + b] = neighbour.max(unlabelled);
            target[row + b] = label;
        }
        weight[row + e.bin] = 1.0;
        target[row + e.bin] = label;
        if p.success {
            let off = (tcp - r * p.points[j as usize]) / 0.02;
            fine.push(((row + e.bin) as u32, [off.x, off.y, off.z, e.azimuth[0], e.azimuth[1], e.tilt_residual, p.width / 0.085]));
        }
    }
    Targets { feats, target, weight, fine }
}

/// Binary cross-entropy of logits against targets, element-wise, from basic ops
/// (whose gradients candle has): relu(s) − s·t + log(1 + exp(−|s|)).
fn bce_with_logits(logits: &Tensor, target: &Tensor) -> Result<Tensor> {
    Ok(((logits.relu()? - (logits * target)?)? + (logits.abs()?.neg()?.exp()? + 1.0)?.log()?)?)
}

/// Focal loss (α 0.25, γ 2) summed with weights, over the number of positives (at least 1).
fn focal_loss(logits: &Tensor, target: &Tensor, weight: &Tensor, positives: usize) -> Result<Tensor> {
    let p = candle_nn::ops::sigmoid(logits)?;
    let ce = bce_with_logits(logits, target)?;
    let pt = ((&p * target)? + ((1.0 - &p)? * (1.0 - target)?)?)?;
    let modulating = (1.0 - pt)?.sqr()?;
    let alpha = ((target * 0.25)? + ((1.0 - target)? * 0.75)?)?;
    let l = (((ce * modulating)? * alpha)? * weight)?.sum_all()?;
    Ok((l / positives.max(1) as f64)?)
}

/// Trains a C2F model on executed grasp trials (the last `val_fraction` held out):
/// `cfg.steps` steps of the network, then `cfg.quality_steps` of the quality head.
pub fn train_c2f(cfg: &TrainGraspConfig, samples: &[GraspSample], log: impl FnMut(&str)) -> Result<(C2fModel, TrainGraspReport)> {
    train_c2f_from(C2fModel::new(&cfg.model, cfg.seed)?, cfg, samples, log)
}

/// [`train_c2f`] starting from `model`'s weights (its config, not `cfg.model`, sizes
/// the network). With `cfg.steps` 0 the network stays as it is and only the quality
/// head goes on learning, e.g. from trials its own proposals produced.
pub fn train_c2f_from(model: C2fModel, cfg: &TrainGraspConfig, samples: &[GraspSample], mut log: impl FnMut(&str)) -> Result<(C2fModel, TrainGraspReport)> {
    let t0 = Instant::now();
    let prepared: Vec<Prepared> = samples.iter().map(|s| prepare(&model, s, cfg.label_radius)).collect::<Result<_>>()?;
    let n_val = ((samples.len() as f32 * cfg.val_fraction) as usize).min(samples.len().saturating_sub(1));
    let n_train = samples.len() - n_val;
    if n_train == 0 {
        return Err(AgentError::Data("no grasp samples to train on".into()));
    }
    let (train, val) = prepared.split_at(n_train);
    log(&format!("prepared {} samples ({} train, {} val) in {:.1} s", samples.len(), n_train, n_val, t0.elapsed().as_secs_f64()));
    let mut opt = AdamW::new(model.varmap.all_vars(), ParamsAdamW { lr: cfg.lr, weight_decay: 0.0, ..Default::default() })?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5eed);
    let mut report =
        TrainGraspReport { samples: samples.len(), train_samples: n_train, positives: train.iter().filter(|p| p.success).count(), ..Default::default() };
    let (mut acc_f, mut acc_r, mut acc_n) = (0.0f32, 0.0f32, 0usize);
    let start = Instant::now();
    for step in 0..cfg.steps {
        if start.elapsed().as_secs_f64() > cfg.max_seconds {
            log(&format!("time limit reached at step {step}"));
            break;
        }
        let (mut feats, mut idx, mut target, mut weight, mut fine_rows, mut fine_t) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut rows = 0usize;
        for _ in 0..cfg.batch {
            let p = &train[rng.random_range(0..train.len())];
            let t = targets(p, rng.random_range(0..4), cfg.unlabelled_weight, cfg.neighbour_weight);
            feats.extend(t.feats);
            idx.extend(p.idx.iter().map(|&j| j + rows as u32));
            target.extend(t.target);
            weight.extend(t.weight);
            for (q, v) in t.fine {
                fine_rows.push(q + (rows * BINS) as u32);
                fine_t.extend(v);
            }
            rows += p.points.len();
        }
        let dev = &Device::Cpu;
        let f = Tensor::from_vec(feats, (rows, IN_FEATURES), dev)?;
        let nidx = idx.len();
        let (score, fine) = model.net.forward(&f, &Tensor::from_vec(idx, nidx, dev)?, cfg.batch)?;
        let positives = fine_rows.len();
        let lf = focal_loss(&score, &Tensor::from_vec(target, (rows, BINS), dev)?, &Tensor::from_vec(weight, (rows, BINS), dev)?, positives)?;
        let mut loss = lf.clone();
        let mut lr_val = 0.0;
        if positives > 0 {
            let sel = fine.reshape((rows * BINS, FINE))?.index_select(&Tensor::from_vec(fine_rows, positives, dev)?, 0)?;
            let lr = (sel - Tensor::from_vec(fine_t, (positives, FINE), dev)?)?.abs()?.mean_all()?;
            lr_val = lr.to_scalar::<f32>()?;
            loss = (loss + lr)?;
        }
        opt.backward_step(&loss)?;
        acc_f += lf.to_scalar::<f32>()?;
        acc_r += lr_val;
        acc_n += 1;
        report.steps = step + 1;
        if (step + 1) % 50 == 0 {
            let (mf, mr) = (acc_f / acc_n as f32, acc_r / acc_n as f32);
            report.losses.push((step + 1, mf, mr));
            log(&format!("step {:>5}  focal {mf:.4}  regression {mr:.4}  {:.0} s", step + 1, start.elapsed().as_secs_f64()));
            (acc_f, acc_r, acc_n) = (0.0, 0.0, 0);
        }
    }
    report.val_auc = validation_auc(&model, val)?;
    log(&format!("network: held-out AUC {:?}", report.val_auc));
    let features: Vec<[f32; QUALITY_FEATURES]> = samples.iter().map(GraspSample::quality_features).collect();
    let labels: Vec<f32> = samples.iter().map(|s| s.success as u8 as f32).collect();
    report.quality_losses = train_quality(&model, cfg, &features[..n_train], &labels[..n_train], &mut log)?;
    let outcomes = || samples[n_train..].iter().map(|s| s.success);
    report.quality_val_auc = auc(&model.quality(&features[n_train..])?.into_iter().zip(outcomes()).collect::<Vec<_>>());
    report.quality_head_val_aucs =
        model.quality_per_head(&features[n_train..])?.into_iter().map(|p| auc(&p.into_iter().zip(outcomes()).collect::<Vec<_>>())).collect();
    log(&format!("quality head: held-out AUC {:?}", report.quality_val_auc));
    report.seconds = start.elapsed().as_secs_f64();
    Ok((model, report))
}

/// Adam on binary cross-entropy over minibatches of trials, each drawn in one of its
/// four mirror images. Returns the mean loss every 500 steps.
fn train_quality(
    model: &C2fModel,
    cfg: &TrainGraspConfig,
    features: &[[f32; QUALITY_FEATURES]],
    labels: &[f32],
    log: &mut impl FnMut(&str),
) -> Result<Vec<(usize, f32)>> {
    if cfg.quality_steps > 0 && cfg.quality_batch == 0 {
        return Err(AgentError::Data(format!("quality_batch is 0 with {} quality steps", cfg.quality_steps)));
    }
    let vars: Vec<_> = {
        let data = model.varmap.data().lock().map_err(|_| AgentError::Data("poisoned variable map".into()))?;
        let mut named: Vec<_> = data.iter().filter(|(k, _)| k.starts_with("quality.")).map(|(k, v)| (k.clone(), v.clone())).collect();
        named.sort_by(|a, b| a.0.cmp(&b.0));
        named.into_iter().map(|(_, v)| v).collect()
    };
    let mut opt = AdamW::new(vars, ParamsAdamW { lr: cfg.lr, weight_decay: 0.0, ..Default::default() })?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x9a11);
    let (mut acc, mut n, mut out) = (0.0f32, 0usize, Vec::new());
    let dev = &Device::Cpu;
    // each head its own minibatches (one stream, drawn head after head) and its own
    // initial weights: the ensemble's members differ as bagged models do
    let heads = model.quality.len() as f32;
    for step in 0..cfg.quality_steps {
        let mut loss: Option<Tensor> = None;
        for head in &model.quality {
            let mut x = Vec::with_capacity(cfg.quality_batch * QUALITY_FEATURES);
            let mut y = Vec::with_capacity(cfg.quality_batch);
            for _ in 0..cfg.quality_batch {
                let i = rng.random_range(0..features.len());
                let m: u8 = rng.random_range(0..4);
                x.extend(mirrored(&features[i], m & 1 == 1, m & 2 == 2));
                y.push(labels[i]);
            }
            let logits = head.forward(&Tensor::from_vec(x, (cfg.quality_batch, QUALITY_FEATURES), dev)?)?;
            let t = Tensor::from_vec(y, cfg.quality_batch, dev)?;
            let l = bce_with_logits(&logits, &t)?.mean_all()?;
            loss = Some(match loss {
                Some(sum) => (sum + l)?,
                None => l,
            });
        }
        let loss = loss.ok_or_else(|| AgentError::Data("a C2F model without quality heads".into()))?;
        opt.backward_step(&loss)?;
        acc += loss.to_scalar::<f32>()? / heads;
        n += 1;
        if (step + 1) % 500 == 0 {
            out.push((step + 1, acc / n as f32));
            log(&format!("quality step {:>5}  loss {:.4}", step + 1, acc / n as f32));
            (acc, n) = (0.0, 0);
        }
    }
    Ok(out)
}

/// Area under the ROC curve of `(score, positive)` pairs (ties count half); `None`
/// without both classes.
fn auc(scored: &[(f32, bool)]) -> Option<f32> {
    let (pos, neg) = (scored.iter().filter(|s| s.1).count(), scored.iter().filter(|s| !s.1).count());
    if pos == 0 || neg == 0 {
        return None;
    }
    let mut wins = 0.0f64;
    for a in scored.iter().filter(|s| s.1) {
        for b in scored.iter().filter(|s| !s.1) {
            wins += if a.0 > b.0 {
                1.0
            } else if a.0 == b.0 {
                0.5
            } else {
                0.0
            };
        }
    }
    Some((wins / (pos * neg) as f64) as f32)
}

/// AUC of each held-out trial's mean score (at its labelled points and bin) against its outcome.
fn validation_auc(model: &C2fModel, val: &[Prepared]) -> Result<Option<f32>> {
    let mut scored = Vec::new();
    for p in val.iter().filter(|p| !p.near.is_empty()) {
        let n = p.points.len();
        let f = Tensor::from_vec(p.feats.clone(), (n, IN_FEATURES), &Device::Cpu)?;
        let (s, _) = model.net.forward(&f, &Tensor::from_vec(p.idx.clone(), p.idx.len(), &Device::Cpu)?, 1)?;
        let s: Vec<f32> = candle_nn::ops::sigmoid(&s)?.flatten_all()?.to_vec1()?;
        let b = encode(&(p.rot * Vector3::z()), &(p.rot * Vector3::x())).bin;
        let mean = p.near.iter().map(|&j| s[j as usize * BINS + b]).sum::<f32>() / p.near.len() as f32;
        scored.push((mean, p.success));
    }
    Ok(auc(&scored))
}
