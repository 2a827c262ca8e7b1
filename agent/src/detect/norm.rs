//! Fused GroupNorm (+ residual) (+ ReLU) as one custom op with a hand-written backward.
//!
//! candle's `GroupNorm` is eight element-wise passes forward (reshape, mean, sub, sqr,
//! mean, div, mul, add) and about twice that backward, each allocating a full tensor,
//! plus the ReLU and the residual add; on our trunk they cost more than the gemms. Here
//! forward is two passes (statistics, then normalise·γ+β (+r), ReLU) and backward four
//! (statistics, the ReLU mask, per-channel sums, dx). Statistics and sums are accumulated
//! in f64, one batch item and group at a time in a fixed order, so results do not depend
//! on thread counts.
//! Checked against numerical gradients in `agent/tests/detect_gradients.rs`.
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Storage, Tensor};

use crate::error::{AgentError, Result};

/// `y = act(GroupNorm(x)·γ + β (+ r))` for `x (B, C, *)`, `gb = [γ ‖ β]` `(2C,)`.
#[derive(Clone, Copy, Debug)]
struct GroupNormAct {
    groups: usize,
    eps: f64,
    relu: bool,
}

/// f32 and f64 element access for the kernels (statistics in f64).
trait Elem: Copy + Default + Send + Sync + 'static {
    fn f(self) -> f64;
    fn from(v: f64) -> Self;
    fn storage(v: Vec<Self>) -> CpuStorage;
    /// `(self - m)·a + b`.
    fn norm(self, m: Self, a: Self, b: Self) -> Self;
    fn add(self, o: Self) -> Self;
    /// ReLU when `relu`, else identity.
    fn act(self, relu: bool) -> Self;
    /// `self` where the ReLU's output `y` is positive, else 0 (the ReLU's backward).
    #[inline(always)]
    fn masked(self, y: Self) -> Self {
        if y.f() <= 0.0 {
            Self::from(0.0)
        } else {
            self
        }
    }
}
impl Elem for f32 {
    #[inline(always)]
    fn f(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn from(v: f64) -> Self {
        v as f32
    }
    fn storage(v: Vec<Self>) -> CpuStorage {
        CpuStorage::F32(v)
    }
    #[inline(always)]
    fn norm(self, m: Self, a: Self, b: Self) -> Self {
        (self - m) * a + b
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        self + o
    }
    #[inline(always)]
    fn act(self, relu: bool) -> Self {
        if relu {
            self.max(0.0)
        } else {
            self
        }
    }
}
impl Elem for f64 {
    #[inline(always)]
    fn f(self) -> f64 {
        self
    }
    #[inline(always)]
    fn from(v: f64) -> Self {
        v
    }
    fn storage(v: Vec<Self>) -> CpuStorage {
        CpuStorage::F64(v)
    }
    #[inline(always)]
    fn norm(self, m: Self, a: Self, b: Self) -> Self {
        (self - m) * a + b
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        self + o
    }
    #[inline(always)]
    fn act(self, relu: bool) -> Self {
        if relu {
            self.max(0.0)
        } else {
            self
        }
    }
}

/// Geometry of one call: batch, channels, positions per channel.
#[derive(Clone, Copy)]
struct Dims {
    b: usize,
    c: usize,
    hw: usize,
}

impl GroupNormAct {
    fn dims(&self, l: &Layout) -> candle_core::Result<Dims> {
        let d = l.shape().dims();
        if d.len() < 3 || !d[1].is_multiple_of(self.groups) {
            candle_core::bail!("group norm of {} groups expects (B, C, ...) with C divisible, got {d:?}", self.groups);
        }
        Ok(Dims { b: d[0], c: d[1], hw: d[2..].iter().product() })
    }

    /// `(mean, rstd)` of every `(batch item, group)`.
    fn stats<T: Elem>(&self, x: &[T], d: Dims) -> Vec<(f64, f64)> {
        let cg = d.c / self.groups;
        let n = (cg * d.hw) as f64;
        x.chunks_exact(cg * d.hw)
            .map(|g| {
                // Four partial sums let the compiler vectorise; the order is fixed.
                let (mut s, mut q) = ([0f64; 4], [0f64; 4]);
                let mut it = g.chunks_exact(4);
                for v in &mut it {
                    for k in 0..4 {
                        let a = v[k].f();
                        s[k] += a;
                        q[k] += a * a;
                    }
                }
                let (mut s1, mut q1) = (s[0] + s[1] + s[2] + s[3], q[0] + q[1] + q[2] + q[3]);
                for v in it.remainder() {
                    s1 += v.f();
                    q1 += v.f() * v.f();
                }
                let mean = s1 / n;
                let var = (q1 / n - mean * mean).max(0.0);
                (mean, 1.0 / (var + self.eps).sqrt())
            })
            .collect()
    }

    fn fwd<T: Elem>(&self, x: &[T], gb: &[T], r: Option<&[T]>, d: Dims) -> Vec<T> {
        let stats = self.stats(x, d);
        let cg = d.c / self.groups;
        let mut y: Vec<T> = Vec::with_capacity(x.len());
        for bc in 0..d.b * d.c {
            let (mean, rstd) = stats[bc / cg];
            let c = bc % d.c;
            // y = (x - mean)·a + β with a = γ·rstd, in T's precision.
            let (m, a, beta) = (T::from(mean), T::from(gb[c].f() * rstd), gb[d.c + c]);
            let xs = &x[bc * d.hw..(bc + 1) * d.hw];
            match r {
                Some(r) => {
                    let rs = &r[bc * d.hw..(bc + 1) * d.hw];
                    y.extend(xs.iter().zip(rs).map(|(&v, &rv)| v.norm(m, a, beta).add(rv).act(self.relu)));
                }
                None => y.extend(xs.iter().map(|&v| v.norm(m, a, beta).act(self.relu))),
            }
        }
        y
    }

    /// `(dx, dgb, dr)` from `x`, the output `y` (for the ReLU mask) and `dy`.
    ///
    /// `dz` (`dy` through the ReLU mask, which is also `dr`) is computed once. The
    /// per-channel sums `Σ dz` and `Σ dz·x̂` are f64 sums in element order, one chain per
    /// channel as before; four channels run side by side so that eight chains hide the
    /// adds' latency (the single chain was most of this backward's time), with each sum's
    /// order, and so its bits, unchanged.
    fn bwd_cpu<T: Elem>(&self, x: &[T], gb: &[T], y: &[T], dy: &[T], d: Dims) -> (Vec<T>, Vec<T>, Vec<T>) {
        let stats = self.stats(x, d);
        let cg = d.c / self.groups;
        let n = (cg * d.hw) as f64;
        let dz: Vec<T> = if self.relu { dy.iter().zip(y).map(|(&g, &v)| g.masked(v)).collect() } else { dy.to_vec() };
        // Per (batch item, channel): Σ dz and Σ dz·x̂.
        let (bcs, hw) = (d.b * d.c, d.hw);
        let mut s1 = vec![0f64; bcs];
        let mut s2 = vec![0f64; bcs];
        const LANES: usize = 4;
        let mut bc = 0;
        while bc < bcs {
            let lanes = LANES.min(bcs - bc);
            let (mut mean, mut rstd) = ([0f64; LANES], [0f64; LANES]);
            for k in 0..lanes {
                (mean[k], rstd[k]) = stats[(bc + k) / cg];
            }
            let (mut a, mut b) = ([0f64; LANES], [0f64; LANES]);
            if lanes == LANES {
                let xs: [&[T]; LANES] = std::array::from_fn(|k| &x[(bc + k) * hw..(bc + k + 1) * hw]);
                let gs: [&[T]; LANES] = std::array::from_fn(|k| &dz[(bc + k) * hw..(bc + k + 1) * hw]);
                for i in 0..hw {
                    for k in 0..LANES {
                        let g = gs[k][i].f();
                        a[k] += g;
                        b[k] += g * (xs[k][i].f() - mean[k]) * rstd[k];
                    }
                }
            } else {
                for k in 0..lanes {
                    for i in (bc + k) * hw..(bc + k + 1) * hw {
                        let g = dz[i].f();
                        a[k] += g;
                        b[k] += g * (x[i].f() - mean[k]) * rstd[k];
                    }
                }
            }
            s1[bc..bc + lanes].copy_from_slice(&a[..lanes]);
            s2[bc..bc + lanes].copy_from_slice(&b[..lanes]);
            bc += lanes;
        }
        let mut dgb = vec![0f64; 2 * d.c];
        for bc in 0..bcs {
            let c = bc % d.c;
            dgb[c] += s2[bc];
            dgb[d.c + c] += s1[bc];
        }
        let mut dx: Vec<T> = Vec::with_capacity(x.len());
        for (bg, &(mean, rstd)) in stats.iter().enumerate().take(d.b * self.groups) {
            // Group means of dx̂ = γ·dz and of dx̂·x̂.
            let (mut m1, mut m2) = (0f64, 0f64);
            for j in 0..cg {
                let bc = bg * cg + j;
                let g = gb[bc % d.c].f();
                m1 += g * s1[bc];
                m2 += g * s2[bc];
            }
            let (m1, m2) = (m1 / n, m2 / n);
            for j in 0..cg {
                let bc = bg * cg + j;
                let g = gb[bc % d.c].f();
                let (xs, gs) = (&x[bc * hw..(bc + 1) * hw], &dz[bc * hw..(bc + 1) * hw]);
                dx.extend(xs.iter().zip(gs).map(|(&xv, &gv)| {
                    let xh = (xv.f() - mean) * rstd;
                    T::from(rstd * (g * gv.f() - m1 - xh * m2))
                }));
            }
        }
        (dx, dgb.into_iter().map(T::from).collect(), dz)
    }
}

fn contiguous<'a, T>(v: &'a [T], l: &Layout) -> candle_core::Result<&'a [T]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("group norm needs contiguous tensors"),
    }
}

impl GroupNormAct {
    fn cpu(&self, x: (&CpuStorage, &Layout), gb: (&CpuStorage, &Layout), r: Option<(&CpuStorage, &Layout)>) -> candle_core::Result<(CpuStorage, Shape)> {
        let d = self.dims(x.1)?;
        if gb.1.shape().elem_count() != 2 * d.c {
            candle_core::bail!("group norm parameters have {} values for {} channels", gb.1.shape().elem_count(), d.c);
        }
        if let Some(r) = r {
            if r.1.shape() != x.1.shape() {
                candle_core::bail!("residual {:?} does not match input {:?}", r.1.shape(), x.1.shape());
            }
        }
        let out = match (x.0, gb.0, r.map(|r| r.0)) {
            (CpuStorage::F32(xv), CpuStorage::F32(g), rv) => {
                let rv = match rv {
                    Some(CpuStorage::F32(v)) => Some(contiguous(v, r.unwrap().1)?),
                    Some(_) => candle_core::bail!("group norm: residual dtype differs"),
                    None => None,
                };
                CpuStorage::F32(self.fwd(contiguous(xv, x.1)?, contiguous(g, gb.1)?, rv, d))
            }
            (CpuStorage::F64(xv), CpuStorage::F64(g), rv) => {
                let rv = match rv {
                    Some(CpuStorage::F64(v)) => Some(contiguous(v, r.unwrap().1)?),
                    Some(_) => candle_core::bail!("group norm: residual dtype differs"),
                    None => None,
                };
                CpuStorage::F64(self.fwd(contiguous(xv, x.1)?, contiguous(g, gb.1)?, rv, d))
            }
            _ => candle_core::bail!("group norm supports f32 and f64 (all inputs one dtype)"),
        };
        Ok((out, x.1.shape().clone()))
    }

    /// Backward from tensors: `(dx, dgb, dr)`.
    fn grads(&self, x: &Tensor, gb: &Tensor, y: &Tensor, dy: &Tensor) -> candle_core::Result<(Tensor, Tensor, Tensor)> {
        let (x, gb, y, dy) = (x.contiguous()?, gb.contiguous()?, y.contiguous()?, dy.contiguous()?);
        let (xs, xl) = x.storage_and_layout();
        let (gs, gl) = gb.storage_and_layout();
        let (ys, yl) = y.storage_and_layout();
        let (ds, dl) = dy.storage_and_layout();
        let d = self.dims(xl)?;
        let (dx, dgb, dr) = match (&*xs, &*gs, &*ys, &*ds) {
            (Storage::Cpu(CpuStorage::F32(a)), Storage::Cpu(CpuStorage::F32(b)), Storage::Cpu(CpuStorage::F32(c)), Storage::Cpu(CpuStorage::F32(e))) => {
                let (dx, dgb, dr) = self.bwd_cpu(contiguous(a, xl)?, contiguous(b, gl)?, contiguous(c, yl)?, contiguous(e, dl)?, d);
                (f32::storage(dx), f32::storage(dgb), f32::storage(dr))
            }
            (Storage::Cpu(CpuStorage::F64(a)), Storage::Cpu(CpuStorage::F64(b)), Storage::Cpu(CpuStorage::F64(c)), Storage::Cpu(CpuStorage::F64(e))) => {
                let (dx, dgb, dr) = self.bwd_cpu(contiguous(a, xl)?, contiguous(b, gl)?, contiguous(c, yl)?, contiguous(e, dl)?, d);
                (f64::storage(dx), f64::storage(dgb), f64::storage(dr))
            }
            _ => candle_core::bail!("group norm backward supports f32 and f64 on the CPU"),
        };
        let dev = x.device();
        let t = |s: CpuStorage, shape: &Shape| -> candle_core::Result<Tensor> {
            match s {
                CpuStorage::F32(v) => Tensor::from_vec(v, shape, dev),
                CpuStorage::F64(v) => Tensor::from_vec(v, shape, dev),
                _ => unreachable!(),
            }
        };
        Ok((t(dx, x.shape())?, t(dgb, gb.shape())?, t(dr, x.shape())?))
    }
}

impl CustomOp2 for GroupNormAct {
    fn name(&self) -> &'static str {
        "odip-group-norm-act"
    }
    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        self.cpu((s1, l1), (s2, l2), None)
    }
    fn bwd(&self, x: &Tensor, gb: &Tensor, res: &Tensor, grad: &Tensor) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (dx, dgb, _) = self.grads(x, gb, res, grad)?;
        Ok((Some(dx), Some(dgb)))
    }
}

impl CustomOp3 for GroupNormAct {
    fn name(&self) -> &'static str {
        "odip-group-norm-add-act"
    }
    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout, s3: &CpuStorage, l3: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        self.cpu((s1, l1), (s2, l2), Some((s3, l3)))
    }
    fn bwd(&self, x: &Tensor, gb: &Tensor, _r: &Tensor, res: &Tensor, grad: &Tensor) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (dx, dgb, dr) = self.grads(x, gb, res, grad)?;
        Ok((Some(dx), Some(dgb), Some(dr)))
    }
}

/// `act(GroupNorm(x; groups, eps)·γ + β + residual)` in one pass, `act` = ReLU when
/// `relu`, for `x (B, C, ...)`, `gamma`, `beta` `(C,)` and an optional `residual` shaped
/// like `x`. Equals candle's `GroupNorm` (+ add) (+ `relu`) to float rounding, with
/// gradients for every input. f32 and f64 on the CPU.
pub fn group_norm_act(x: &Tensor, gamma: &Tensor, beta: &Tensor, groups: usize, eps: f64, residual: Option<&Tensor>, relu: bool) -> Result<Tensor> {
    let c = x.dim(1)?;
    if gamma.elem_count() != c || beta.elem_count() != c {
        return Err(AgentError::Detector(format!("group norm of {c} channels got gamma {:?}, beta {:?}", gamma.dims(), beta.dims())));
    }
    let op = GroupNormAct { groups, eps, relu };
    let gb = Tensor::cat(&[gamma.flatten_all()?, beta.flatten_all()?], 0)?;
    let x = x.contiguous()?;
    Ok(match residual {
        Some(r) => x.apply_op3(&gb, &r.contiguous()?, op)?,
        None => x.apply_op2(&gb, op)?,
    })
}
/// Layer norm over the last dimension from basic ops (differentiable, unlike
/// `candle_nn::ops::layer_norm`): `(x - mean) / sqrt(var + eps) * gamma + beta`.
pub fn layer_norm_last(x: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f64) -> Result<Tensor> {
    let mean = x.mean_keepdim(candle_core::D::Minus1)?;
    let xc = x.broadcast_sub(&mean)?;
    let var = xc.sqr()?.mean_keepdim(candle_core::D::Minus1)?;
    let y = xc.broadcast_div(&(var + eps)?.sqrt()?)?;
    Ok(y.broadcast_mul(gamma)?.broadcast_add(beta)?)
}
