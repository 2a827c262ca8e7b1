//! Hand-written differentiable ops: an im2col convolution (one gemm forward, col2im in
//! backward, because candle's stock conv2d backward is ~25× its forward on CPU; the whole
//! convolution is one op, `Conv2d`, so that candle's autograd adds nothing around its
//! gemms) and a layer norm built from basic ops (candle's fused one has no gradient).
//! Each is checked against numerical gradients in `agent/tests/detect_gradients.rs`.
use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Shape, Storage, Tensor, D};
use std::mem::MaybeUninit;
use std::sync::atomic::{AtomicBool, Ordering};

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

/// `s` as a destination to be overwritten: sound, since only initialised `T`s are ever
/// written through it.
fn as_dst<T>(s: &mut [T]) -> &mut [MaybeUninit<T>] {
    // SAFETY: `MaybeUninit<T>` has `T`'s layout, and the callers write only values of `T`.
    unsafe { &mut *(s as *mut [T] as *mut [MaybeUninit<T>]) }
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

/// The scalars of [`Conv2d`].
trait ConvScalar: Copy + Default + std::ops::AddAssign + Send + Sync + 'static {
    const ZERO: Self;
    const ONE: Self;
    fn storage(v: Vec<Self>) -> CpuStorage;
    /// The values of `s` when it holds this type.
    fn of(s: &CpuStorage) -> Option<&[Self]>;
}
impl ConvScalar for f32 {
    const ZERO: f32 = 0.0;
    const ONE: f32 = 1.0;
    fn storage(v: Vec<f32>) -> CpuStorage {
        CpuStorage::F32(v)
    }
    fn of(s: &CpuStorage) -> Option<&[f32]> {
        match s {
            CpuStorage::F32(v) => Some(v),
            _ => None,
        }
    }
}
impl ConvScalar for f64 {
    const ZERO: f64 = 0.0;
    const ONE: f64 = 1.0;
    fn storage(v: Vec<f64>) -> CpuStorage {
        CpuStorage::F64(v)
    }
    fn of(s: &CpuStorage) -> Option<&[f64]> {
        match s {
            CpuStorage::F64(v) => Some(v),
            _ => None,
        }
    }
}

/// `dst (m×n) = lhs (m×k) · rhs (k×n)`, each matrix a slice with its row and column
/// strides: the `gemm` call candle's CPU matmul makes, so a product gives the same bits
/// as `Tensor::matmul` would. With more than one thread and at least [`SPLIT_MIN_MACS`]
/// multiply-adds, the product is cut along the longer of `dst`'s two sides into one
/// block per thread, each a single-threaded `gemm` run on rayon's pool. On the trunk's
/// forward products two such blocks ran 1.3–2.2× one thread, where `gemm`'s own
/// two-thread split ran 0.7–2.0×, and on the stride-4 ones (64 × 4,096 outputs) 1.7–1.9×
/// against 0.7× (`gemm_shapes` example, two runs, 2026-12-20). A block's entries are the same dot products
/// where `gemm` takes the same path for a block as for the whole (`same_gemm_path`; the
/// product runs as one call where it would not), so the bits do not depend on the thread
/// count (tested).
#[allow(clippy::too_many_arguments)]
fn gemm_into<T: ConvScalar>(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [MaybeUninit<T>],
    lhs: &[T],
    lhs_rs: usize,
    lhs_cs: usize,
    rhs: &[T],
    rhs_rs: usize,
    rhs_cs: usize,
) {
    let threads = gemm_threads();
    let parts = if threads > 1 && m * n * k >= SPLIT_MIN_MACS { threads } else { 1 };
    gemm_parts(parts, m, n, k, dst, lhs, lhs_rs, lhs_cs, rhs, rhs_rs, rhs_cs)
}

/// [`gemm_into`] on `f32`, for the crate's other models (the C2F grasp network's
/// inference): `dst (m×n, row-major) = lhs (m×k) · rhs (k×n)` with the strides given,
/// the same bits as candle's `Tensor::matmul` of those views on any thread count.
#[allow(clippy::too_many_arguments)]
pub(crate) fn matmul_f32(m: usize, n: usize, k: usize, dst: &mut [f32], lhs: &[f32], lhs_rs: usize, lhs_cs: usize, rhs: &[f32], rhs_rs: usize, rhs_cs: usize) {
    gemm_into(m, n, k, as_dst(dst), lhs, lhs_rs, lhs_cs, rhs, rhs_rs, rhs_cs)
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

/// [`gemm_into`] where `split`, else one single-threaded call: the same bits.
#[allow(clippy::too_many_arguments)]
fn product<T: ConvScalar>(
    split: bool,
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [MaybeUninit<T>],
    lhs: &[T],
    lhs_rs: usize,
    lhs_cs: usize,
    rhs: &[T],
    rhs_rs: usize,
    rhs_cs: usize,
) {
    if split {
        gemm_into(m, n, k, dst, lhs, lhs_rs, lhs_cs, rhs, rhs_rs, rhs_cs)
    } else {
        gemm_parts(1, m, n, k, dst, lhs, lhs_rs, lhs_cs, rhs, rhs_rs, rhs_cs)
    }
}

/// The threads products may use: candle's count, at most rayon's pool.
fn gemm_threads() -> usize {
    candle_core::utils::get_num_threads().min(rayon::current_num_threads())
}

/// Products smaller than this many multiply-adds run on one thread (a rayon hand-off
/// costs microseconds; 2²⁰ multiply-adds take about 40 µs here).
const SPLIT_MIN_MACS: usize = 1 << 20;

/// A raw pointer that blocks of one product share; each block writes its own entries.
#[derive(Clone, Copy)]
struct SharedMut<T>(*mut T);
// SAFETY: only used by `gemm_parts`, whose blocks write disjoint entries of `dst`.
unsafe impl<T> Send for SharedMut<T> {}
unsafe impl<T> Sync for SharedMut<T> {}
impl<T> SharedMut<T> {
    fn ptr(self) -> *mut T {
        self.0
    }
}

/// [`gemm_into`] in `parts` blocks (1: one call). Writes all of `dst[..m·n]` whatever
/// it held before: `gemm` is called without reading its destination (`read_dst` false:
/// gemm 0.19's x86 kernels and its gemv and gevv paths then store without loading the
/// old values, also where `k` is 0).
#[allow(clippy::too_many_arguments)]
fn gemm_parts<T: ConvScalar>(
    parts: usize,
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [MaybeUninit<T>],
    lhs: &[T],
    lhs_rs: usize,
    lhs_cs: usize,
    rhs: &[T],
    rhs_rs: usize,
    rhs_cs: usize,
) {
    use rayon::prelude::*;
    let last = |rows: usize, cols: usize, rs: usize, cs: usize| (rows.max(1) - 1) * rs + (cols.max(1) - 1) * cs;
    assert!(dst.len() >= m * n, "gemm: destination of {} for {m}×{n}", dst.len());
    assert!(m * k == 0 || lhs.len() > last(m, k, lhs_rs, lhs_cs), "gemm: lhs of {} for {m}×{k}", lhs.len());
    assert!(k * n == 0 || rhs.len() > last(k, n, rhs_rs, rhs_cs), "gemm: rhs of {} for {k}×{n}", rhs.len());
    let (width, height) = (n.div_ceil(parts.max(1)).next_multiple_of(16), m.div_ceil(parts.max(1)));
    // the smallest block: the last one
    let smallest = if n >= m { (m, n - (n.div_ceil(width) - 1) * width) } else { (m - (m.div_ceil(height) - 1) * height, n) };
    if parts <= 1 || m * n == 0 || !same_gemm_path((m, n), smallest) {
        // SAFETY: the asserts above keep every index the strides reach inside the slices,
        // and `dst` (exclusively borrowed) overlaps neither input.
        unsafe { gemm_raw(m, n, k, dst.as_mut_ptr().cast::<T>(), n, lhs.as_ptr(), lhs_rs, lhs_cs, rhs.as_ptr(), rhs_rs, rhs_cs) };
    } else if n >= m {
        // column blocks, multiples of 16 wide: block j is dst[.., c0..c0 + w] = lhs · rhs[.., c0..c0 + w]
        let out = SharedMut(dst.as_mut_ptr().cast::<T>());
        (0..n.div_ceil(width)).into_par_iter().for_each(|j| {
            let (c0, w) = (j * width, width.min(n - j * width));
            // SAFETY: as above, and the blocks write disjoint columns of `dst`.
            unsafe { gemm_raw(m, w, k, out.ptr().add(c0), n, lhs.as_ptr(), lhs_rs, lhs_cs, rhs.as_ptr().add(c0 * rhs_cs), rhs_rs, rhs_cs) };
        });
    } else {
        // row blocks: block j is dst[r0..r0 + h, ..] = lhs[r0..r0 + h, ..] · rhs
        dst[..m * n].par_chunks_mut(height * n).enumerate().for_each(|(j, d)| {
            let r0 = j * height;
            // SAFETY: as above; `d` is this block's rows of `dst`.
            unsafe { gemm_raw(d.len() / n, n, k, d.as_mut_ptr().cast::<T>(), n, lhs.as_ptr().add(r0 * lhs_rs), lhs_rs, lhs_cs, rhs.as_ptr(), rhs_rs, rhs_cs) };
        });
    }
}

/// Whether `gemm` (0.19) takes the same path, and so sums each entry in the same order,
/// for an `m×n` destination as for the `block` cut from it: it sums dot products of up
/// to 16×16 entries with its horizontal kernels, and gives destinations of at most
/// 64×64 another k-blocking (`kc = min(k, 512)`) than larger ones.
fn same_gemm_path((m, n): (usize, usize), (mb, nb): (usize, usize)) -> bool {
    (m * n <= 256) == (mb * nb <= 256) && (m <= 64 && n <= 64) == (mb <= 64 && nb <= 64)
}

/// One single-threaded `gemm` call: `dst` row-major with row stride `dst_rs`.
///
/// # Safety
/// Every index the sizes and strides reach must be inside the allocations, and `dst`'s
/// entries must overlap neither input nor another thread's writes.
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_raw<T: ConvScalar>(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut T,
    dst_rs: usize,
    lhs: *const T,
    lhs_rs: usize,
    lhs_cs: usize,
    rhs: *const T,
    rhs_rs: usize,
    rhs_cs: usize,
) {
    gemm::gemm(
        m,
        n,
        k,
        dst,
        1,
        dst_rs as isize,
        false,
        lhs,
        lhs_cs as isize,
        lhs_rs as isize,
        rhs,
        rhs_cs as isize,
        rhs_rs as isize,
        T::ZERO,
        T::ONE,
        false,
        false,
        false,
        gemm::Parallelism::None,
    )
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

/// Layer norm over the last dimension from basic ops (differentiable, unlike
/// `candle_nn::ops::layer_norm`): `(x - mean) / sqrt(var + eps) * gamma + beta`.
pub fn layer_norm_last(x: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f64) -> Result<Tensor> {
    let mean = x.mean_keepdim(D::Minus1)?;
    let xc = x.broadcast_sub(&mean)?;
    let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
    let y = xc.broadcast_div(&(var + eps)?.sqrt()?)?;
    Ok(y.broadcast_mul(gamma)?.broadcast_add(beta)?)
}

/// Sinusoidal 2-D position encoding `(h·w, dim)`: the first half of the channels encode
/// the row, the second half the column (sin/cos pairs at geometric frequencies, as in
/// DETR); positions are normalised to `[0, 2π]` so that query and support maps of
/// different sizes share one frame.
pub fn position_encoding(h: usize, w: usize, dim: usize) -> Result<Tensor> {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn values<T: ConvScalar + From<f32>>(n: usize, seed: u32) -> Vec<T> {
        (0..n).map(|i| T::from(((i as u32).wrapping_mul(2654435761).wrapping_add(seed) >> 8) as f32 / (1u32 << 24) as f32 - 0.5)).collect()
    }

    /// Cut into blocks, a product has the bits of the single call, along either side and
    /// with transposed operands; and it is the product.
    fn blocks_keep_the_bits<T: ConvScalar + From<f32> + Into<f64> + PartialEq + std::fmt::Debug>() {
        // (m, n, k, lhs transposed, rhs transposed): wide and tall destinations, a k long
        // enough for several of gemm's k-blocks, and sides that are no multiple of 16.
        // 128×64 and 60×100 would cut into blocks of at most 64×64, which gemm sums in
        // other k-blocks: they must stay whole.
        for (m, n, k, lt, rt) in [
            (64, 300, 77, false, false),
            (300, 40, 50, false, true),
            (37, 1030, 700, true, false),
            (200, 201, 9, true, true),
            (128, 64, 1152, false, false),
            (60, 100, 1500, true, true),
        ] {
            let (lhs, rhs) = (values::<T>(m * k, 1), values::<T>(k * n, 2));
            let (lrs, lcs) = if lt { (1, m) } else { (k, 1) };
            let (rrs, rcs) = if rt { (1, k) } else { (n, 1) };
            let mut one = vec![T::default(); m * n];
            gemm_parts(1, m, n, k, as_dst(&mut one), &lhs, lrs, lcs, &rhs, rrs, rcs);
            for parts in [2, 3, 5] {
                let mut split = vec![T::default(); m * n];
                gemm_parts(parts, m, n, k, as_dst(&mut split), &lhs, lrs, lcs, &rhs, rrs, rcs);
                assert!(one == split, "{m}×{n}×{k} in {parts} blocks differs");
            }
            let (i, j) = (m / 2, n - 1);
            let naive: f64 = (0..k).map(|t| lhs[i * lrs + t * lcs].into() * rhs[t * rrs + j * rcs].into()).sum();
            assert!((one[i * n + j].into() - naive).abs() < 1e-3, "{m}×{n}×{k}: {:?} against {naive}", one[i * n + j]);
        }
    }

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

    #[test]
    fn gemm_blocks_keep_the_bits_of_one_call() {
        blocks_keep_the_bits::<f32>();
        blocks_keep_the_bits::<f64>();
    }
}
