//! The one-stage CenterNet-style head at stride 8, its training targets, loss and decoder.
use candle_core::{Device, Tensor};
use candle_nn::VarBuilder;

use super::boxes::Detection;
use super::layers::{Conv, ConvNorm};
use crate::error::Result;

/// A 3×3 ConvNorm tower and one 1×1 output: `classes` heat logits, then offset (2) and
/// log-size (2) channels. Names: `{prefix}.tower.*`, `{prefix}.out.*`.
pub(crate) struct CenterHead {
    tower: ConvNorm,
    out: Conv,
    classes: usize,
}

/// Heat logits start at -2.19 (prior probability 0.1), as in CenterNet/RetinaNet.
const HEAT_PRIOR_LOGIT: f64 = -2.19;

impl CenterHead {
    pub fn new(c: usize, classes: usize, groups: usize, vb: VarBuilder) -> Result<Self> {
        let tower = ConvNorm::new(c, c, 3, 1, groups, vb.pp("tower"))?;
        let out = Conv::output(c, classes + 4, 0.0, vb.pp("out"))?;
        Ok(CenterHead { tower, out, classes })
    }
    /// `(B, C, H, W)` → `(B, classes + 4, H, W)`; heat logits have the prior added.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.out.forward(&self.tower.forward(x)?)?;
        let mut prior = vec![0f32; self.classes + 4];
        prior[..self.classes].iter_mut().for_each(|p| *p = HEAT_PRIOR_LOGIT as f32);
        let prior = Tensor::from_vec(prior, (1, self.classes + 4, 1, 1), &Device::Cpu)?.to_dtype(y.dtype())?;
        Ok(y.broadcast_add(&prior)?)
    }
}

/// One training box in query-input pixels (xyxy), with its heat channel and whether the
/// loss ignores it (COCO `iscrowd`/`ignore`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetBox {
    pub bbox: [f32; 4],
    pub class: usize,
    pub ignore: bool,
    /// Whether the box trains the offset and size at its centre too (`false`: a
    /// position-only pseudo-label, [`CocoAnnotation::position_only`](crate::eval::CocoAnnotation)).
    pub regress: bool,
}

/// Dense targets for one batch: heat `(B, classes, H, W)`, heat weight (0 inside ignored
/// boxes), regression targets `(B, 4, H, W)` and their mask `(B, 1, H, W)` at centres.
pub(crate) struct Targets {
    pub heat: Tensor,
    pub heat_weight: Tensor,
    pub reg: Tensor,
    pub reg_mask: Tensor,
    pub num_pos: f32,
}

pub(crate) fn build_targets(batch: &[Vec<TargetBox>], classes: usize, h: usize, w: usize, stride: usize) -> Result<Targets> {
    let b = batch.len();
    let hw = h * w;
    let mut heat = vec![0f32; b * classes * hw];
    let mut weight = vec![1f32; b * classes * hw];
    let mut reg = vec![0f32; b * 4 * hw];
    let mut mask = vec![0f32; b * hw];
    // centres counted in `num_pos` (one a cell, as the mask was before position-only boxes)
    let mut counted = vec![false; b * hw];
    let mut num_pos = 0f32;
    let s = stride as f32;
    for (bi, boxes) in batch.iter().enumerate() {
        for t in boxes.iter().filter(|t| t.ignore) {
            let (x0, y0) = ((t.bbox[0] / s).floor().max(0.0) as usize, (t.bbox[1] / s).floor().max(0.0) as usize);
            let (x1, y1) = (((t.bbox[2] / s).ceil() as usize).min(w), ((t.bbox[3] / s).ceil() as usize).min(h));
            for y in y0..y1 {
                for x in x0..x1 {
                    weight[(bi * classes + t.class) * hw + y * w + x] = 0.0;
                }
            }
        }
        for t in boxes.iter().filter(|t| !t.ignore) {
            let (bw, bh) = (t.bbox[2] - t.bbox[0], t.bbox[3] - t.bbox[1]);
            if bw < 1.0 || bh < 1.0 {
                continue;
            }
            let (cx, cy) = ((t.bbox[0] + t.bbox[2]) / 2.0 / s, (t.bbox[1] + t.bbox[3]) / 2.0 / s);
            let (ix, iy) = ((cx.floor() as usize).min(w - 1), (cy.floor() as usize).min(h - 1));
            // Gaussian of the box size: sigma = (2r + 1) / 6 with r = 0.3·min(w, h) in cells.
            let r = 0.3 * bw.min(bh) / s;
            let sigma = (2.0 * r + 1.0) / 6.0;
            let rad = (3.0 * sigma).ceil() as isize;
            for dy in -rad..=rad {
                for dx in -rad..=rad {
                    let (x, y) = (ix as isize + dx, iy as isize + dy);
                    if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                        continue;
                    }
                    let v = (-((dx * dx + dy * dy) as f32) / (2.0 * sigma * sigma)).exp();
                    let i = (bi * classes + t.class) * hw + y as usize * w + x as usize;
                    heat[i] = heat[i].max(v);
                    weight[i] = 1.0;
                }
            }
            let c = iy * w + ix;
            heat[(bi * classes + t.class) * hw + c] = 1.0;
            if !counted[bi * hw + c] {
                counted[bi * hw + c] = true;
                num_pos += 1.0;
            }
            if t.regress {
                mask[bi * hw + c] = 1.0;
                let r = [cx - ix as f32, cy - iy as f32, (bw / s).ln(), (bh / s).ln()];
                for (k, v) in r.into_iter().enumerate() {
                    reg[(bi * 4 + k) * hw + c] = v;
                }
            }
        }
    }
    let dev = &Device::Cpu;
    Ok(Targets {
        heat: Tensor::from_vec(heat, (b, classes, h, w), dev)?,
        heat_weight: Tensor::from_vec(weight, (b, classes, h, w), dev)?,
        reg: Tensor::from_vec(reg, (b, 4, h, w), dev)?,
        reg_mask: Tensor::from_vec(mask, (b, 1, h, w), dev)?,
        num_pos,
    })
}

/// `log(1 + e^x)`, stable, from basic ops.
fn softplus(x: &Tensor) -> Result<Tensor> {
    Ok((x.relu()? + ((x.abs()?.neg()?.exp()? + 1.0)?.log()?))?)
}

/// Loss terms of one batch.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct LossParts {
    pub heat: f32,
    pub offset: f32,
    pub size: f32,
}

/// CenterNet's penalty-reduced focal loss (α = 2, β = 4) on the heat channels plus L1 on
/// offset and log-size at object centres, all divided by the number of objects (≥ 1).
pub(crate) fn center_loss(out: &Tensor, t: &Targets, classes: usize) -> Result<(Tensor, LossParts)> {
    let logits = out.narrow(1, 0, classes)?;
    let reg = out.narrow(1, classes, 4)?;
    let p = candle_nn::ops::sigmoid(&logits)?;
    let log_p = softplus(&logits.neg()?)?.neg()?;
    let log_1mp = softplus(&logits)?.neg()?;
    let pos = t.heat.eq(1f32)?.to_dtype(candle_core::DType::F32)?;
    let neg = (1.0 - &pos)?;
    let pos_term = ((1.0 - &p)?.sqr()? * log_p)?.mul(&pos)?;
    let neg_w = (1.0 - &t.heat)?.powf(4.0)?;
    let neg_term = (p.sqr()? * log_1mp)?.mul(&neg_w)?.mul(&neg)?;
    let n = t.num_pos.max(1.0) as f64;
    let heat = ((pos_term + neg_term)?.mul(&t.heat_weight)?.sum_all()? * (-1.0 / n))?;
    let l1 = (reg - &t.reg)?.abs()?.broadcast_mul(&t.reg_mask)?;
    let offset = (l1.narrow(1, 0, 2)?.sum_all()? * (1.0 / n))?;
    let size = (l1.narrow(1, 2, 2)?.sum_all()? * (0.5 / n))?;
    let parts = LossParts { heat: heat.to_scalar()?, offset: offset.to_scalar()?, size: size.to_scalar()? };
    Ok((((heat + offset)? + size)?, parts))
}

/// Decodes one image's head output `(classes + 4, H, W)` into boxes in the query input's
/// pixels: 3×3 local maxima of the sigmoid heat above `threshold`, best `max_det` per
/// class; `category_ids[c]` labels channel `c`.
/// The competition term of many-way episodes: `out` holds one episode a batch row (the
/// same query, each with another category's supports); at each object centre of an
/// episode's targets, the episodes' heat logits go through a softmax over the episodes
/// and the loss is the negative log-probability of the episode the object belongs to,
/// averaged over the centres. Zero where there is no centre.
pub(crate) fn compete_loss(out: &Tensor, t: &Targets) -> Result<Tensor> {
    let logits = out.narrow(1, 0, 1)?;
    let lse = logits.log_sum_exp(0)?.unsqueeze(0)?;
    let log_p = logits.broadcast_sub(&lse)?;
    let pos = t.heat.eq(1f32)?.to_dtype(candle_core::DType::F32)?;
    let n = pos.sum_all()?.to_scalar::<f32>()?.max(1.0) as f64;
    Ok((log_p.mul(&pos)?.sum_all()? * (-1.0 / n))?)
}

pub(crate) fn decode(out: &Tensor, category_ids: &[u32], stride: usize, threshold: f32, max_det: usize) -> Result<Vec<Detection>> {
    let classes = category_ids.len();
    let (_, h, w) = out.dims3()?;
    let heat: Vec<f32> = candle_nn::ops::sigmoid(&out.narrow(0, 0, classes)?)?.flatten_all()?.to_vec1()?;
    let reg: Vec<f32> = out.narrow(0, classes, 4)?.flatten_all()?.to_vec1()?;
    let hw = h * w;
    let s = stride as f32;
    let mut dets = Vec::new();
    for c in 0..classes {
        let hm = &heat[c * hw..(c + 1) * hw];
        let mut cand: Vec<(usize, f32)> = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let v = hm[y * w + x];
                if v < threshold {
                    continue;
                }
                let mut is_max = true;
                'n: for ny in y.saturating_sub(1)..(y + 2).min(h) {
                    for nx in x.saturating_sub(1)..(x + 2).min(w) {
                        if hm[ny * w + nx] > v {
                            is_max = false;
                            break 'n;
                        }
                    }
                }
                if is_max {
                    cand.push((y * w + x, v));
                }
            }
        }
        let scores: Vec<f32> = cand.iter().map(|c| c.1).collect();
        for i in super::boxes::top_k(&scores, max_det) {
            let (pos, score) = cand[i];
            let (x, y) = ((pos % w) as f32, (pos / w) as f32);
            let cx = (x + reg[pos]) * s;
            let cy = (y + reg[hw + pos]) * s;
            let bw = reg[2 * hw + pos].clamp(-6.0, 6.0).exp() * s;
            let bh = reg[3 * hw + pos].clamp(-6.0, 6.0).exp() * s;
            let (iw, ih) = ((w * stride) as f32, (h * stride) as f32);
            let bbox = [(cx - bw / 2.0).max(0.0), (cy - bh / 2.0).max(0.0), (cx + bw / 2.0).min(iw), (cy + bh / 2.0).min(ih)];
            dets.push(Detection { bbox, score, category_id: category_ids[c] });
        }
    }
    Ok(dets)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_position_only_box_trains_the_heat_map_not_the_box() {
        // two boxes on an 8×8 grid of stride 4: one exact, one position-only
        let b = |x: f32, regress: bool| TargetBox { bbox: [x, 4.0, x + 8.0, 12.0], class: 0, ignore: false, regress };
        let t = build_targets(&[vec![b(0.0, true), b(16.0, false)]], 1, 8, 8, 4).unwrap();
        let heat: Vec<f32> = t.heat.flatten_all().unwrap().to_vec1().unwrap();
        let mask: Vec<f32> = t.reg_mask.flatten_all().unwrap().to_vec1().unwrap();
        // centres at cells (1, 2) and (5, 2): both peaks in the heat map, both counted
        assert_eq!((heat[2 * 8 + 1], heat[2 * 8 + 5]), (1.0, 1.0));
        assert_eq!(t.num_pos, 2.0);
        // only the exact box's centre trains offset and size
        assert_eq!((mask[2 * 8 + 1], mask[2 * 8 + 5]), (1.0, 0.0));
        assert_eq!(mask.iter().sum::<f32>(), 1.0);
    }
}
