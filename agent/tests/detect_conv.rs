//! The fused convolution op against the reference path it replaced (per-tap im2col op +
//! candle's batched matmul), forward and backward, bit for bit. One test in a binary of
//! its own, because it switches [`set_fused_kernels`], which is process-wide.
use candle_core::{DType, Device, Tensor, Var};
use odip_agent::detect::ops::{conv2d_im2col, set_fused_kernels};

fn randn(shape: &[usize], seed: u64, dtype: DType) -> Tensor {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n: usize = shape.iter().product();
    let v: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap().to_dtype(dtype).unwrap()
}

/// The bits of a tensor (f32 or f64), so that −0 and +0 differ.
fn bits(t: &Tensor) -> Vec<u64> {
    let t = t.flatten_all().unwrap();
    match t.dtype() {
        DType::F32 => t.to_vec1::<f32>().unwrap().into_iter().map(|v| v.to_bits() as u64).collect(),
        _ => t.to_vec1::<f64>().unwrap().into_iter().map(f64::to_bits).collect(),
    }
}

/// `[y, dw, db, dx]` of `sum(conv(x, w, b) · r)` on the selected path; `dx` only when `x`
/// is a variable (a constant input, like the images, gets no gradient).
fn run(fused: bool, x: &Tensor, w: &Var, b: &Var, s: usize, p: usize, r: &Tensor) -> Vec<Vec<u64>> {
    set_fused_kernels(fused);
    let y = conv2d_im2col(x, w, Some(b), s, p).unwrap();
    let g = (&y * r).unwrap().sum_all().unwrap().backward().unwrap();
    let mut out = vec![bits(&y), bits(g.get(w).unwrap()), bits(g.get(b).unwrap())];
    if let Some(dx) = g.get(x) {
        out.push(bits(dx));
    }
    out
}

#[test]
fn fused_conv_matches_the_reference_path_bit_for_bit() {
    for dtype in [DType::F64, DType::F32] {
        // Batches 1-3, strides 1 and 2, 1×1 / 3×3 / 5×5, and (40 × 42) an output wide
        // enough that the weight gradient's gemm runs its k dimension in several blocks;
        // the last two are large enough for the im2col and col2im passes to run their
        // channels in parallel (with more than one thread).
        for (batch, c, h, k, s, p) in [
            (1, 3, 9, 3, 2, 1),
            (1, 4, 8, 3, 1, 1),
            (3, 3, 7, 3, 1, 1),
            (2, 5, 6, 1, 1, 0),
            (1, 6, 5, 1, 1, 0),
            (2, 2, 9, 5, 1, 2),
            (3, 4, 40, 3, 1, 1),
            (2, 8, 64, 3, 2, 1),
        ] {
            let xt = randn(&[batch, c, h, h + 2], 1, dtype);
            let w = Var::from_tensor(&randn(&[4, c, k, k], 2, dtype)).unwrap();
            let b = Var::from_tensor(&randn(&[4], 3, dtype)).unwrap();
            let (ho, wo) = ((h + 2 * p - k) / s + 1, (h + 2 + 2 * p - k) / s + 1);
            let r = randn(&[batch, 4, ho, wo], 4, dtype);
            let x = Var::from_tensor(&xt).unwrap();
            for (input, what) in [(x.as_tensor(), "variable x"), (&xt, "constant x")] {
                let ours = run(true, input, &w, &b, s, p, &r);
                let theirs = run(false, input, &w, &b, s, p, &r);
                assert_eq!(ours.len(), theirs.len(), "{what}: gradients present");
                assert_eq!(ours.len(), if what == "variable x" { 4 } else { 3 });
                for (name, (a, t)) in ["y", "dw", "db", "dx"].iter().zip(ours.iter().zip(&theirs)) {
                    assert_eq!(a, t, "{dtype:?} batch {batch} c{c} k{k} s{s} ({what}): {name} differs");
                }
            }
        }
    }
    set_fused_kernels(true);
    // Without gradients, twice on the same inputs: the same output (no state kept between
    // calls), and candle's own conv2d agrees to float rounding.
    let x = randn(&[2, 3, 6, 6], 5, DType::F32);
    let w = randn(&[4, 3, 3, 3], 6, DType::F32);
    let a = conv2d_im2col(&x, &w, None, 1, 1).unwrap();
    assert_eq!(bits(&a), bits(&conv2d_im2col(&x, &w, None, 1, 1).unwrap()));
    let theirs = x.conv2d(&w, 1, 1, 1, 1).unwrap();
    let d: f32 = (a - theirs).unwrap().abs().unwrap().max_all().unwrap().to_scalar().unwrap();
    assert!(d < 1e-5, "max diff against candle's conv2d {d}");
}
