//! The convolution as a hand-written differentiable op: im2col and one gemm forward,
//! col2im in backward, because candle's stock conv2d backward is ~25× its forward on CPU;
//! the whole convolution is one op, `Conv2d`, so that candle's autograd adds nothing
//! around its gemms (the products: [`super::gemm`]). Checked against numerical gradients
//! in `agent/tests/detect_gradients.rs` and bit for bit against the reference path
//! (candle's ops, [`set_fused_kernels`]) in `agent/tests/detect_conv.rs`.
use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Shape, Storage, Tensor};
use std::mem::MaybeUninit;
use std::sync::atomic::{AtomicBool, Ordering};

use super::gemm::{as_dst, gemm_threads, product, ConvScalar};
use crate::error::{AgentError, Result};

static FUSED: AtomicBool = AtomicBool::new(true);

/// Selects the fused kernels (the default: [`super::norm::group_norm_act`], the
/// convolution as one op with row-copy im2col/col2im) or, with `false`, the reference
/// path they replaced (candle's `GroupNorm` + add + `relu`; per-tap im2col/col2im ops and
/// candle's batched matmul), process-wide. For side-by-side
/// benchmarks (`detect_bench`) and equivalence tests; both give the same results to float
/// rounding and both are deterministic.
pub fn set_fused_kernels(on: bool) {
    FUSED.store(on, Ordering::Relaxed);
}

/// Whether the fused kernels are selected (see [`set_fused_kernels`]).
pub fn fused_kernels() -> bool {
    FUSED.load(Ordering::Relaxed)
}

/// Geometry of a square-kernel 2-D convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Geom {
    c: usize,
    h: usize,
    w: usize,
    k: usize,
    stride: usize,
    pad: usize,
}

impl Geom {
    fn out(&self) -> (usize, usize) {
        ((self.h + 2 * self.pad - self.k) / self.stride + 1, (self.w + 2 * self.pad - self.k) / self.stride + 1)
    }
    fn ckk(&self) -> usize {
        self.c * self.k * self.k
    }
    /// A 1×1 convolution without stride or padding: the columns are the input itself.
    fn pointwise(&self) -> bool {
        self.k == 1 && self.stride == 1 && self.pad == 0
    }
    /// Calls `f(col_row, col_index, image_index)` for every in-bounds tap of one batch item.
    #[inline]
    fn for_taps(&self, mut f: impl FnMut(usize, usize, usize)) {
        let (ho, wo) = self.out();
        let l = ho * wo;
        for c in 0..self.c {
            for ky in 0..self.k {
                for kx in 0..self.k {
                    let row = (c * self.k + ky) * self.k + kx;
                    for oy in 0..ho {
                        let iy = (oy * self.stride + ky) as isize - self.pad as isize;
                        if iy < 0 || iy >= self.h as isize {
                            continue;
                        }
                        let base_i = (c * self.h + iy as usize) * self.w;
                        let base_o = row * l + oy * wo;
                        for ox in 0..wo {
                            let ix = (ox * self.stride + kx) as isize - self.pad as isize;
                            if ix >= 0 && ix < self.w as isize {
                                f(row, base_o + ox, base_i + ix as usize);
                            }
                        }
                    }
                }
            }
        }
    }
}

impl Geom {
    /// Valid output columns `ox` of kernel column `kx`: those with `0 <= ox·s + kx - pad < w`.
    #[inline]
    fn ox_range(&self, kx: usize) -> (usize, usize) {
        let (_, wo) = self.out();
        let lo = self.pad.saturating_sub(kx).div_ceil(self.stride).min(wo);
        // ox·s + kx - pad <= w - 1  ⇔  ox <= (w - 1 + pad - kx) / s
        let hi = if self.w + self.pad > kx { ((self.w - 1 + self.pad - kx) / self.stride + 1).min(wo) } else { 0 };
        (lo, hi.max(lo))
    }
    /// im2col of one channel of one batch item by rows: zero runs and (strided) copies,
    /// no per-tap closure. Writes every one of `out`'s values, that channel's
    /// `k·k · Ho·Wo` (so `out` need not be initialised).
    fn im2col_channel<T: Copy + Default>(&self, x: &[T], c: usize, out: &mut [MaybeUninit<T>]) {
        let (ho, wo) = self.out();
        let z = MaybeUninit::new(T::default());
        let mut at = 0;
        for ky in 0..self.k {
            for kx in 0..self.k {
                let (lo, hi) = self.ox_range(kx);
                for oy in 0..ho {
                    let dst = &mut out[at..at + wo];
                    at += wo;
                    let iy = (oy * self.stride + ky) as isize - self.pad as isize;
                    if iy < 0 || iy >= self.h as isize {
                        dst.fill(z);
                        continue;
                    }
                    let row = &x[(c * self.h + iy as usize) * self.w..][..self.w];
                    dst[..lo].fill(z);
                    let first = lo * self.stride + kx - self.pad;
                    if self.stride == 1 {
                        let src = &row[first..first + (hi - lo)];
                        // SAFETY: `MaybeUninit<T>` has `T`'s layout, and the two slices are
                        // `hi - lo` long and do not overlap (`out` is borrowed exclusively).
                        unsafe { std::ptr::copy_nonoverlapping(src.as_ptr(), dst[lo..hi].as_mut_ptr().cast::<T>(), src.len()) };
                    } else {
                        dst[lo..hi].iter_mut().zip(row[first..].iter().step_by(self.stride)).for_each(|(d, &v)| *d = MaybeUninit::new(v));
                    }
                    dst[hi..].fill(z);
                }
            }
        }
    }
    /// col2im of one channel of one batch item by rows (the adjoint of
    /// [`Self::im2col_channel`]): `out` (zeroed, that channel's `H·W` plane) accumulates
    /// the taps of the channel's `k·k` rows of `cols` (all `C·k·k` rows of the item).
    fn col2im_channel<T: Copy + std::ops::AddAssign>(&self, cols: &[T], c: usize, out: &mut [T]) {
        let (ho, wo) = self.out();
        for ky in 0..self.k {
            for kx in 0..self.k {
                let (lo, hi) = self.ox_range(kx);
                let r = (c * self.k + ky) * self.k + kx;
                for oy in 0..ho {
                    let iy = (oy * self.stride + ky) as isize - self.pad as isize;
                    if iy < 0 || iy >= self.h as isize || hi == lo {
                        continue;
                    }
                    let src = &cols[(r * ho + oy) * wo + lo..(r * ho + oy) * wo + hi];
                    let first = lo * self.stride + kx - self.pad;
                    let dst = &mut out[iy as usize * self.w + first..(iy as usize + 1) * self.w];
                    if self.stride == 1 {
                        // A plain zip vectorises; `step_by(1)` did not.
                        dst.iter_mut().zip(src).for_each(|(d, &v)| *d += v);
                    } else {
                        dst.iter_mut().step_by(self.stride).zip(src).for_each(|(d, &v)| *d += v);
                    }
                }
            }
        }
    }
    /// col2im of one batch item, `out` (zeroed, `C·H·W`): its channels in parallel where
    /// the work is large enough (each channel's sums in the same order either way).
    fn col2im_rows<T: Copy + std::ops::AddAssign + Send + Sync>(&self, cols: &[T], out: &mut [T]) {
        use rayon::prelude::*;
        let plane = self.h * self.w;
        if plane == 0 {
            return; // an empty input has no taps to take
        }
        if parallel_copies(cols.len()) {
            out.par_chunks_mut(plane).enumerate().for_each(|(c, o)| self.col2im_channel(cols, c, o));
        } else {
            out.chunks_mut(plane).enumerate().for_each(|(c, o)| self.col2im_channel(cols, c, o));
        }
    }
}

/// Whether a copy pass over `n` values is worth rayon's hand-off (more than one thread
/// and at least 2¹⁶ values).
fn parallel_copies(n: usize) -> bool {
    n >= 1 << 16 && gemm_threads() > 1
}

/// im2col of a batch with the row kernel, one channel of one item a task (in parallel
/// where the work is large enough; the same values either way).
fn im2col_fast<T: Copy + Default + Send + Sync>(x: &[T], g: &Geom, b: usize) -> Vec<T> {
    use rayon::prelude::*;
    let (ho, wo) = g.out();
    let (per_in, per_c) = (g.c * g.h * g.w, g.k * g.k * ho * wo);
    let task = |(j, o): (usize, &mut [MaybeUninit<T>])| g.im2col_channel(&x[(j / g.c) * per_in..(j / g.c + 1) * per_in], j % g.c, o);
    // SAFETY: the chunks of `per_c` values tile the whole buffer (`b·C` of them, and none
    // when `per_c` is 0), and `im2col_channel` writes every value of its chunk.
    unsafe {
        written_by(b * g.c * per_c, |out| match per_c {
            0 => {} // no taps or no output positions: nothing to write
            _ if parallel_copies(out.len()) => out.par_chunks_mut(per_c).enumerate().for_each(task),
            _ => out.chunks_mut(per_c).enumerate().for_each(task),
        })
    }
}

/// A vector of `n` values that `fill` writes, without zero-filling it first: the
/// convolution's columns and its gemm destinations are written whole. Zeroing them
/// beforehand was 5 % of a one-thread profile of few-shot training; measured in turn,
/// dropping it gained 1–7 % in conventional training and nothing beyond the noise in
/// few-shot training (docs/detectors.md, "quiet").
///
/// # Safety
/// `fill` must write every one of the `n` values (on return; if it panics, the vector
/// is dropped empty).
unsafe fn written_by<T>(n: usize, fill: impl FnOnce(&mut [MaybeUninit<T>])) -> Vec<T> {
    let mut v = Vec::with_capacity(n);
    fill(&mut v.spare_capacity_mut()[..n]);
    // SAFETY: the capacity is at least `n`, and the caller's `fill` initialised `..n`.
    unsafe { v.set_len(n) };
    v
}

fn slice<'a, T>(v: &'a [T], l: &Layout) -> candle_core::Result<&'a [T]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("im2col/col2im need a contiguous tensor"),
    }
}

/// Runs `f(x, out, geometry)` per batch item on f32 or f64 storage.
fn per_item<T: Copy + Default>(x: &[T], b: usize, per_in: usize, per_out: usize, f: impl Fn(&[T], &mut [T])) -> Vec<T> {
    let mut out = vec![T::default(); b * per_out];
    for i in 0..b {
        f(&x[i * per_in..(i + 1) * per_in], &mut out[i * per_out..(i + 1) * per_out]);
    }
    out
}

/// `(B, C, H, W)` → `(B, C·k·k, Ho·Wo)`.
struct Im2Col(Geom);
/// `(B, C·k·k, Ho·Wo)` → `(B, C, H, W)`, summing overlapping taps (the adjoint of im2col).
struct Col2Im(Geom);

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "odip-im2col"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = self.0;
        let dims = l.shape().dims();
        if dims.len() != 4 || dims[1] != g.c || dims[2] != g.h || dims[3] != g.w {
            candle_core::bail!("im2col expects (B, {}, {}, {}), got {:?}", g.c, g.h, g.w, dims);
        }
        let (ho, wo) = g.out();
        let (b, per_in, per_out) = (dims[0], g.c * g.h * g.w, g.ckk() * ho * wo);
        let out = match s {
            CpuStorage::F32(v) => CpuStorage::F32(per_item(slice(v, l)?, b, per_in, per_out, |x, o| g.for_taps(|_, oi, ii| o[oi] = x[ii]))),
            CpuStorage::F64(v) => CpuStorage::F64(per_item(slice(v, l)?, b, per_in, per_out, |x, o| g.for_taps(|_, oi, ii| o[oi] = x[ii]))),
            _ => candle_core::bail!("im2col supports f32 and f64"),
        };
        Ok((out, Shape::from((b, g.ckk(), ho * wo))))
    }
    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1(Col2Im(self.0))?))
    }
}

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "odip-col2im"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = self.0;
        let dims = l.shape().dims();
        let (ho, wo) = g.out();
        if dims.len() != 3 || dims[1] != g.ckk() || dims[2] != ho * wo {
            candle_core::bail!("col2im expects (B, {}, {}), got {:?}", g.ckk(), ho * wo, dims);
        }
        let (b, per_in, per_out) = (dims[0], g.ckk() * ho * wo, g.c * g.h * g.w);
        let out = match s {
            CpuStorage::F32(v) => CpuStorage::F32(per_item(slice(v, l)?, b, per_in, per_out, |x, o| g.for_taps(|_, ci, ii| o[ii] += x[ci]))),
            CpuStorage::F64(v) => CpuStorage::F64(per_item(slice(v, l)?, b, per_in, per_out, |x, o| g.for_taps(|_, ci, ii| o[ii] += x[ci]))),
            _ => candle_core::bail!("col2im supports f32 and f64"),
        };
        Ok((out, Shape::from((b, g.c, g.h, g.w))))
    }
    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1(Im2Col(self.0))?))
    }
}

/// Runs `f(i, out_i, split)` on each image's `per` values of `out`: the images in
/// parallel, each product on one thread (`split` false), where there are several images
/// and threads; otherwise one after another, each product cut into blocks
/// ([`gemm_into`], `split` true). The same values either way.
fn for_images<T: Send>(out: &mut [T], per: usize, f: impl Fn(usize, &mut [T], bool) + Sync) {
    use rayon::prelude::*;
    if per == 0 {
        return; // nothing to compute (a zero-sized output)
    }
    if out.len() > per && gemm_threads() > 1 {
        out.par_chunks_mut(per).enumerate().for_each(|(i, o)| f(i, o, false));
    } else {
        out.chunks_mut(per).enumerate().for_each(|(i, o)| f(i, o, true));
    }
}

/// The convolution `x (B, C, H, W)` ⊛ `w (O, C, k, k)` as one op: im2col of each image
/// and one gemm `W (O, C·k·k) · cols (C·k·k, Ho·Wo)` per image, forward; backward, with
/// the columns kept from forward, `dW = Σ_b dY_b · cols_bᵀ` and `dX_b = col2im(Wᵀ · dY_b)`,
/// one image's columns at a time.
///
/// The same arithmetic as [`Im2Col`] + candle's batched matmul, in the same order, so the
/// same bits (tested), without what candle's autograd adds around them: the weight
/// broadcast over the batch (its gradient a strided sum over the batch), and a zero-filled
/// gradient accumulator plus an add pass for each intermediate (the columns, the
/// reshapes). Those were about a fifth of a few-shot training step (profiled).
struct Conv2d {
    g: Geom,
    /// The forward's columns (`None` for a pointwise conv, whose columns are `x`).
    cols: std::sync::OnceLock<Option<CpuStorage>>,
}

impl Conv2d {
    fn new(g: Geom) -> Self {
        Conv2d { g, cols: std::sync::OnceLock::new() }
    }
    /// `(B, O)` of the inputs, checked against the geometry.
    fn batch_out(&self, x: &Layout, w: &Layout) -> candle_core::Result<(usize, usize)> {
        let g = self.g;
        let (xd, wd) = (x.shape().dims(), w.shape().dims());
        if xd.len() != 4 || xd[1] != g.c || xd[2] != g.h || xd[3] != g.w || wd.len() != 4 || wd[1] != g.c || wd[2] != g.k || wd[3] != g.k {
            candle_core::bail!("conv expects x (B, {}, {}, {}) and w (O, {}, {}, {}), got {:?} and {:?}", g.c, g.h, g.w, g.c, g.k, g.k, xd, wd);
        }
        Ok((xd[0], wd[0]))
    }
    fn fwd<T: ConvScalar>(&self, x: &[T], w: &[T], b: usize, o: usize) -> (Vec<T>, Option<Vec<T>>) {
        let g = &self.g;
        let ((ho, wo), ckk) = (g.out(), g.ckk());
        let l = ho * wo;
        let cols = (!g.pointwise()).then(|| im2col_fast(x, g, b));
        let src = cols.as_deref().unwrap_or(x);
        // SAFETY: `for_images` hands out every image's `o·l` values, and each product writes all of them.
        let y = unsafe {
            written_by(b * o * l, |y| for_images(y, o * l, |i, yi, split| product(split, o, l, ckk, yi, w, ckk, 1, &src[i * ckk * l..(i + 1) * ckk * l], l, 1)))
        };
        (y, cols)
    }
    /// `(dX, dW)`; `dX` only when `want_dx`.
    fn bwd_cpu<T: ConvScalar>(&self, x: &[T], w: &[T], cols: Option<&[T]>, dy: &[T], (b, o): (usize, usize), want_dx: bool) -> (Option<Vec<T>>, Vec<T>) {
        let g = &self.g;
        let ((ho, wo), ckk) = (g.out(), g.ckk());
        let (l, per_in) = (ho * wo, g.c * g.h * g.w);
        let src = cols.unwrap_or(x);
        // dWᵀ = Σ_b cols_b (C·k·k × L) · dY_bᵀ (L × O), each product on its own and then
        // summed in batch order, then transposed. The gemm crate runs this product
        // 1.1–1.4× as fast as dW = dY · colsᵀ on the trunk's products (`gemm_shapes`
        // example; 1.7–2.6× with its AVX-512 kernels). Each entry is the same dot
        // product over L; the batch sum is candle's order (sum over the broadcast batch).
        let mut dw = vec![T::default(); o * ckk];
        if b > 0 && o * ckk > 0 {
            // SAFETY: as in `fwd`, every image's `ckk·o` values are written by its product.
            let mut parts = unsafe {
                written_by(b * ckk * o, |p| {
                    for_images(p, ckk * o, |i, d, split| {
                        product(split, ckk, o, l, d, &src[i * ckk * l..(i + 1) * ckk * l], l, 1, &dy[i * o * l..(i + 1) * o * l], 1, l)
                    })
                })
            };
            let (dwt, rest) = parts.split_at_mut(ckk * o);
            for part in rest.chunks_exact(ckk * o) {
                dwt.iter_mut().zip(part).for_each(|(d, &p)| *d += p);
            }
            for (r, row) in dwt.chunks_exact(o).enumerate() {
                for (oi, &v) in row.iter().enumerate() {
                    dw[oi * ckk + r] = v;
                }
            }
        }
        let dx = want_dx.then(|| {
            let mut dx = vec![T::default(); b * per_in];
            for_images(&mut dx, per_in, |i, dxi, split| {
                let dyi = &dy[i * o * l..(i + 1) * o * l];
                // Wᵀ (C·k·k × O) · dY_b (O × L)
                if g.pointwise() {
                    product(split, ckk, l, o, as_dst(dxi), w, 1, ckk, dyi, l, 1);
                } else {
                    // SAFETY: the product writes all `ckk·l` values.
                    let dcols = unsafe { written_by(ckk * l, |d| product(split, ckk, l, o, d, w, 1, ckk, dyi, l, 1)) };
                    g.col2im_rows(&dcols, dxi);
                }
            });
            dx
        });
        (dx, dw)
    }
}

type Input<'a> = (&'a CpuStorage, &'a Layout);

impl Conv2d {
    /// [`Self::fwd`] on storage of type `T`: `(y, cols)`.
    fn fwd_storage<T: ConvScalar>(&self, x: Input<'_>, w: Input<'_>, b: usize, o: usize) -> candle_core::Result<(CpuStorage, Option<CpuStorage>)> {
        let (Some(xv), Some(wv)) = (T::of(x.0), T::of(w.0)) else { candle_core::bail!("conv input and weight of different dtypes") };
        let (y, cols) = self.fwd(slice(xv, x.1)?, slice(wv, w.1)?, b, o);
        Ok((T::storage(y), cols.map(T::storage)))
    }
    /// [`Self::bwd_cpu`] on storage of type `T`: `(dX, dW)`.
    fn grads<T: ConvScalar>(
        &self,
        x: Input<'_>,
        w: Input<'_>,
        dy: Input<'_>,
        cols: Option<&CpuStorage>,
        bo: (usize, usize),
        want_dx: bool,
    ) -> candle_core::Result<(Option<CpuStorage>, CpuStorage)> {
        let (Some(xv), Some(wv), Some(gv)) = (T::of(x.0), T::of(w.0), T::of(dy.0)) else { candle_core::bail!("conv backward on inputs of different dtypes") };
        let cols = match cols {
            None => None,
            Some(c) => Some(T::of(c).ok_or_else(|| candle_core::Error::Msg("conv columns of another dtype than the input".into()))?),
        };
        let (dx, dw) = self.bwd_cpu(slice(xv, x.1)?, slice(wv, w.1)?, cols, slice(gv, dy.1)?, bo, want_dx);
        Ok((dx.map(T::storage), T::storage(dw)))
    }
}

impl CustomOp2 for Conv2d {
    fn name(&self) -> &'static str {
        "odip-conv2d"
    }
    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let (b, o) = self.batch_out(l1, l2)?;
        let (y, cols) = match s1 {
            CpuStorage::F32(_) => self.fwd_storage::<f32>((s1, l1), (s2, l2), b, o)?,
            CpuStorage::F64(_) => self.fwd_storage::<f64>((s1, l1), (s2, l2), b, o)?,
            _ => candle_core::bail!("conv supports f32 and f64"),
        };
        if self.cols.set(cols).is_err() {
            candle_core::bail!("a conv op was run twice");
        }
        let (ho, wo) = self.g.out();
        Ok((y, Shape::from((b, o, ho, wo))))
    }
    fn bwd(&self, x: &Tensor, w: &Tensor, _res: &Tensor, grad: &Tensor) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let Some(cols) = self.cols.get() else { candle_core::bail!("conv backward before forward") };
        let grad = grad.contiguous()?;
        let (xs, xl) = x.storage_and_layout();
        let (ws, wl) = w.storage_and_layout();
        let (gs, gl) = grad.storage_and_layout();
        let (b, o) = self.batch_out(xl, wl)?;
        let want_dx = x.track_op();
        let (Storage::Cpu(xs), Storage::Cpu(ws), Storage::Cpu(gs)) = (&*xs, &*ws, &*gs) else { candle_core::bail!("conv backward runs on the CPU") };
        let (dx, dw) = match xs {
            CpuStorage::F32(_) => self.grads::<f32>((xs, xl), (ws, wl), (gs, gl), cols.as_ref(), (b, o), want_dx)?,
            CpuStorage::F64(_) => self.grads::<f64>((xs, xl), (ws, wl), (gs, gl), cols.as_ref(), (b, o), want_dx)?,
            _ => candle_core::bail!("conv backward supports f32 and f64"),
        };
        let dev = x.device();
        let t = |s: CpuStorage, shape: &Shape| match s {
            CpuStorage::F32(v) => Tensor::from_vec(v, shape, dev),
            CpuStorage::F64(v) => Tensor::from_vec(v, shape, dev),
            _ => unreachable!("conv gradients are f32 or f64"),
        };
        Ok((dx.map(|d| t(d, x.shape())).transpose()?, Some(t(dw, w.shape())?)))
    }
}

/// 2-D convolution of `x` `(B, C, H, W)` with `w` `(O, C, k, k)` as im2col + one gemm per
/// image (`Conv2d`; the reference path: im2col op + candle's batched matmul); optional
/// bias `(O,)`. Equals candle's `conv2d` (to float rounding) with correct
/// gradients for `x`, `w` and `b`.
pub fn conv2d_im2col(x: &Tensor, w: &Tensor, b: Option<&Tensor>, stride: usize, pad: usize) -> Result<Tensor> {
    let (bsz, c, h, wd) = x.dims4()?;
    let (o, ci, k, k2) = w.dims4()?;
    if ci != c || k != k2 {
        return Err(AgentError::Detector(format!("conv weight {:?} does not fit input {:?}", w.dims(), x.dims())));
    }
    if h + 2 * pad < k || wd + 2 * pad < k {
        return Err(AgentError::Detector(format!("input {h}x{wd} smaller than kernel {k} with padding {pad}")));
    }
    let g = Geom { c, h, w: wd, k, stride, pad };
    let (ho, wo) = g.out();
    let y = if fused_kernels() {
        x.contiguous()?.apply_op2(&w.contiguous()?, Conv2d::new(g))?
    } else {
        let cols = if g.pointwise() {
            // A 1×1 conv is a plain matmul: no im2col copy needed.
            x.reshape((bsz, c, h * wd))?
        } else {
            x.contiguous()?.apply_op1(Im2Col(g))?
        };
        w.reshape((o, g.ckk()))?.broadcast_left(bsz)?.matmul(&cols)?.reshape((bsz, o, ho, wo))?
    };
    Ok(match b {
        Some(b) => y.broadcast_add(&b.reshape((1, o, 1, 1))?)?,
        None => y,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Zero-sized convolutions (no output channels, an empty batch) give empty outputs
    /// and gradients instead of a panic in the parallel passes.
    #[test]
    fn zero_sized_convolutions_are_empty_not_a_panic() {
        use candle_core::{Device, Var};
        for (x_shape, w_shape) in [((1, 3, 8, 8), (0, 3, 3, 3)), ((0, 3, 8, 8), (4, 3, 3, 3))] {
            let x = Var::zeros(x_shape, candle_core::DType::F32, &Device::Cpu).unwrap();
            let w = Var::zeros(w_shape, candle_core::DType::F32, &Device::Cpu).unwrap();
            let y = conv2d_im2col(&x, &w, None, 1, 1).unwrap();
            assert_eq!(y.dims(), &[x_shape.0, w_shape.0, 8, 8]);
            let g = y.sum_all().unwrap().backward().unwrap();
            assert_eq!(g.get(&w).unwrap().dims(), w.dims());
        }
    }
}
