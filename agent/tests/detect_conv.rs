//! The fused convolution op against the reference path it replaced (per-tap im2col op +
//! candle's batched matmul), forward and backward. In a test binary of its own, because
//! it switches [`set_fused_kernels`], which is process-wide.
use candle_core::{DType, Device, Tensor, Var};
use odip_agent::detect::ops::{conv2d_im2col, set_fused_kernels};

fn randn(shape: &[usize], seed: u64, dtype: DType) -> Tensor {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n: usize = shape.iter().product();
    let v: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap().to_dtype(dtype).unwrap()
}

/// `(y, dx, dw, db)` of `sum(conv(x, w, b) · r)` on the selected path.
fn run(fused: bool, x: &Var, w: &Var, b: &Var, s: usize, p: usize, r: &Tensor) -> Vec<Vec<f64>> {
    set_fused_kernels(fused);
    let y = conv2d_im2col(x, w, Some(b), s, p).unwrap();
    let g = (&y * r).unwrap().sum_all().unwrap().backward().unwrap();
    set_fused_kernels(true);
    let flat = |t: &Tensor| t.flatten_all().unwrap().to_dtype(DType::F64).unwrap().to_vec1::<f64>().unwrap();
    vec![flat(&y), flat(g.get(x).unwrap()), flat(g.get(w).unwrap()), flat(g.get(b).unwrap())]
}

#[test]
fn fused_conv_matches_the_reference_path() {
    for dtype in [DType::F64, DType::F32] {
        for (batch, c, h, k, s, p) in [(1, 3, 9, 3, 2, 1), (1, 4, 8, 3, 1, 1), (3, 3, 7, 3, 1, 1), (2, 5, 6, 1, 1, 0), (1, 6, 5, 1, 1, 0), (2, 2, 9, 5, 1, 2), (3, 4, 40, 3, 1, 1)] {
            let x = Var::from_tensor(&randn(&[batch, c, h, h + 2], 1, dtype)).unwrap();
            let w = Var::from_tensor(&randn(&[4, c, k, k], 2, dtype)).unwrap();
            let b = Var::from_tensor(&randn(&[4], 3, dtype)).unwrap();
            let (ho, wo) = ((h + 2 * p - k) / s + 1, (h + 2 + 2 * p - k) / s + 1);
            let r = randn(&[batch, 4, ho, wo], 4, dtype);
            let ours = run(true, &x, &w, &b, s, p, &r);
            let theirs = run(false, &x, &w, &b, s, p, &r);
            for (name, (a, t)) in ["y", "dx", "dw", "db"].iter().zip(ours.iter().zip(&theirs)) {
                assert_eq!(a.len(), t.len(), "{name}");
                // The very gemm calls of candle's matmul, summed in the same order: the same bits.
                assert_eq!(a, t, "{dtype:?} batch {batch} c{c} k{k} s{s}: {name} differs");
            }
        }
    }
}

/// The fused op keeps no state between calls and runs on a tensor that needs no gradient.
#[test]
fn fused_conv_without_gradients_and_repeated() {
    let x = randn(&[2, 3, 6, 6], 5, DType::F32);
    let w = randn(&[4, 3, 3, 3], 6, DType::F32);
    let a = conv2d_im2col(&x, &w, None, 1, 1).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let b = conv2d_im2col(&x, &w, None, 1, 1).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(a, b);
    let theirs = x.conv2d(&w, 1, 1, 1, 1).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let d = a.iter().zip(&theirs).map(|(u, v)| (u - v).abs()).fold(0f32, f32::max);
    assert!(d < 1e-5, "max diff against candle's conv2d {d}");
}
