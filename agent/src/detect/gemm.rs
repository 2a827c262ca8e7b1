//! The gemm products of the convolution and of the grasp network's linears: the very
//! `gemm` call candle's CPU matmul makes (so a product has the bits `Tensor::matmul`
//! would give), cut into one single-threaded block per thread where that keeps `gemm`'s
//! summation path, so the bits do not depend on the thread count.
use candle_core::CpuStorage;
use std::mem::MaybeUninit;

/// The scalars of [`Conv2d`].
pub(super) trait ConvScalar: Copy + Default + std::ops::AddAssign + Send + Sync + 'static {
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
pub(super) fn gemm_into<T: ConvScalar>(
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

/// [`gemm_into`] where `split`, else one single-threaded call: the same bits.
#[allow(clippy::too_many_arguments)]
pub(super) fn product<T: ConvScalar>(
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
pub(super) fn gemm_threads() -> usize {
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

/// `s` as a destination to be overwritten: sound, since only initialised `T`s are ever
/// written through it.
pub(super) fn as_dst<T>(s: &mut [T]) -> &mut [MaybeUninit<T>] {
    // SAFETY: `MaybeUninit<T>` has `T`'s layout, and the callers write only values of `T`.
    unsafe { &mut *(s as *mut [T] as *mut [MaybeUninit<T>]) }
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

    #[test]
    fn gemm_blocks_keep_the_bits_of_one_call() {
        blocks_keep_the_bits::<f32>();
        blocks_keep_the_bits::<f64>();
    }
}
