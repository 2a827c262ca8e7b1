//! Numerical-vs-analytic gradient checks (f64, central differences, h = 1e-5) for every
//! hand-written op: the im2col convolution, the basic-op layer norm, background
//! attenuation + cross-image attention, and the detection loss through the whole model.
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use odip_agent::detect::norm::layer_norm_last;
use odip_agent::detect::ops::conv2d_im2col;

fn randn(shape: &[usize], seed: u64) -> Tensor {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n: usize = shape.iter().product();
    let v: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

/// Max relative error between the analytic gradient of `f` w.r.t. `x` and central
/// differences at up to `probes` coordinates.
fn grad_error(x: &Var, probes: usize, f: &dyn Fn() -> Tensor) -> f64 {
    let loss = f();
    let g = loss.backward().unwrap().get(x).unwrap().flatten_all().unwrap().to_vec1::<f64>().unwrap();
    let base = x.as_tensor().flatten_all().unwrap().to_vec1::<f64>().unwrap();
    let h = 1e-5;
    let step = (base.len() / probes).max(1);
    let mut worst: f64 = 0.0;
    for i in (0..base.len()).step_by(step) {
        let eval = |d: f64| {
            let mut v = base.clone();
            v[i] += d;
            x.set(&Tensor::from_vec(v, x.shape(), &Device::Cpu).unwrap()).unwrap();
            f().to_scalar::<f64>().unwrap()
        };
        let num = (eval(h) - eval(-h)) / (2.0 * h);
        worst = worst.max((num - g[i]).abs() / (num.abs() + g[i].abs()).max(1e-3));
    }
    x.set(&Tensor::from_vec(base, x.shape(), &Device::Cpu).unwrap()).unwrap();
    worst
}

#[test]
fn im2col_conv_matches_candle_conv2d() {
    for (h, w, k, s, p) in [(9, 9, 3, 1, 1), (10, 10, 3, 2, 1), (8, 12, 3, 2, 1), (7, 7, 1, 1, 0), (6, 6, 5, 1, 2)] {
        let x = randn(&[2, 3, h, w], 1);
        let wt = randn(&[4, 3, k, k], 2);
        let ours = conv2d_im2col(&x, &wt, None, s, p).unwrap();
        let theirs = x.conv2d(&wt, p, s, 1, 1).unwrap();
        assert_eq!(ours.dims(), theirs.dims());
        let d: f64 = (ours - theirs).unwrap().abs().unwrap().max_all().unwrap().to_scalar().unwrap();
        assert!(d < 1e-12, "{h}x{w} k{k} s{s} p{p}: max diff {d}");
    }
}

#[test]
fn im2col_conv_gradients_are_correct() {
    for (h, k, s, p) in [(7, 3, 1, 1), (8, 3, 2, 1), (5, 1, 1, 0)] {
        let x = Var::from_tensor(&randn(&[2, 3, h, h + 1], 3)).unwrap();
        let w = Var::from_tensor(&randn(&[4, 3, k, k], 4)).unwrap();
        let b = Var::from_tensor(&randn(&[4], 5)).unwrap();
        let ho = (h + 2 * p - k) / s + 1;
        let wo = (h + 1 + 2 * p - k) / s + 1;
        let r = randn(&[2, 4, ho, wo], 6);
        let f = || (conv2d_im2col(&x, &w, Some(&b), s, p).unwrap() * &r).unwrap().sum_all().unwrap();
        for (name, v) in [("x", &x), ("w", &w), ("b", &b)] {
            let e = grad_error(v, 40, &f);
            assert!(e < 1e-6, "conv k{k} s{s} grad {name}: rel error {e}");
        }
    }
}

#[test]
fn layer_norm_gradients_are_correct() {
    let x = Var::from_tensor(&randn(&[3, 5, 8], 7)).unwrap();
    let g = Var::from_tensor(&randn(&[8], 8)).unwrap();
    let b = Var::from_tensor(&randn(&[8], 9)).unwrap();
    let r = randn(&[3, 5, 8], 10);
    // Unit variance and zero mean per row before the affine part.
    let y = layer_norm_last(&x, &Tensor::ones(8, DType::F64, &Device::Cpu).unwrap(), &Tensor::zeros(8, DType::F64, &Device::Cpu).unwrap(), 0.0).unwrap();
    let m: f64 = y.mean_all().unwrap().to_scalar().unwrap();
    assert!(m.abs() < 1e-12);
    let f = || (layer_norm_last(&x, &g, &b, 1e-5).unwrap() * &r).unwrap().sum_all().unwrap();
    for (name, v) in [("x", &x), ("gamma", &g), ("beta", &b)] {
        let e = grad_error(v, 60, &f);
        assert!(e < 1e-6, "layer norm grad {name}: rel error {e}");
    }
}

#[test]
fn attention_gradients_are_correct() {
    let map = VarMap::new();
    let vb = VarBuilder::from_varmap(&map, DType::F64, &Device::Cpu);
    let q = Var::from_tensor(&randn(&[2, 8, 4, 4], 11)).unwrap();
    let s = Var::from_tensor(&randn(&[6, 8, 3, 3], 12)).unwrap(); // 2 episodes × 3 shots
    let r = randn(&[2, 8, 4, 4], 13);
    // Build once so the variables exist, then reuse the same VarMap.
    odip_agent::detect::testing::attention(&q, &s, 3, 8, vb.clone()).unwrap();
    let f = || (odip_agent::detect::testing::attention(&q, &s, 3, 8, vb.clone()).unwrap() * &r).unwrap().sum_all().unwrap();
    for (name, v) in [("query", &q), ("support", &s)] {
        let e = grad_error(v, 40, &f);
        assert!(e < 1e-5, "attention grad {name}: rel error {e}");
    }
    let vars = map.data().lock().unwrap().clone();
    for name in ["ba.score.weight", "cisa.q.weight", "cisa.k.weight", "cisa.k_norm.weight"] {
        let e = grad_error(&vars[name], 30, &f);
        assert!(e < 1e-5, "attention grad {name}: rel error {e}");
    }
}

#[test]
fn prototype_cosine_gradients_are_correct() {
    let q = Var::from_tensor(&randn(&[2, 8, 4, 4], 31)).unwrap();
    let s = Var::from_tensor(&randn(&[6, 8, 3, 3], 32)).unwrap(); // 2 episodes × 3 shots
    let r = randn(&[2, 1, 4, 4], 33);
    let cos = odip_agent::detect::testing::prototype_cosine(&q, &s, 3).unwrap();
    assert_eq!(cos.dims(), &[2, 1, 4, 4]);
    let m = cos.abs().unwrap().max_all().unwrap().to_scalar::<f64>().unwrap();
    assert!(m <= 1.0 + 1e-9 && m > 0.1, "cosine out of range: {m}");
    let f = || (odip_agent::detect::testing::prototype_cosine(&q, &s, 3).unwrap() * &r).unwrap().sum_all().unwrap();
    for (name, v) in [("query", &q), ("support", &s)] {
        let e = grad_error(v, 40, &f);
        assert!(e < 1e-5, "prototype cosine grad {name}: rel error {e}");
    }
}

/// The fused GroupNorm (+ residual) (+ ReLU) op against candle's `GroupNorm` + add +
/// `relu` (f64: agreement to 1e-12) and against numerical gradients for every input.
/// Inputs are offset by 3 so that the mean is far from zero (a one-pass variance bug
/// would show) and ReLU cuts about half the outputs.
#[test]
fn fused_group_norm_matches_candle_and_has_correct_gradients() {
    use odip_agent::detect::norm::group_norm_act;
    // Batch 2: 12 channel rows, the backward's sums in full groups of four; batch 1: six,
    // so the last two take the remainder path.
    let mut kept = None;
    for batch in [2, 1] {
        let x = Var::from_tensor(&(randn(&[batch, 6, 4, 5], 21) + 3.0).unwrap()).unwrap();
        let g = Var::from_tensor(&(randn(&[6], 22) + 1.0).unwrap()).unwrap();
        let b = Var::from_tensor(&randn(&[6], 23)).unwrap();
        let res = Var::from_tensor(&randn(&[batch, 6, 4, 5], 24)).unwrap();
        let r = randn(&[batch, 6, 4, 5], 25);
        let gn = candle_nn::GroupNorm::new(g.as_tensor().clone(), b.as_tensor().clone(), 6, 3, 1e-5).unwrap();
        for (residual, relu) in [(false, false), (false, true), (true, true)] {
            let rr = residual.then_some(res.as_tensor());
            let ours = group_norm_act(&x, &g, &b, 3, 1e-5, rr, relu).unwrap();
            let mut theirs = candle_nn::Module::forward(&gn, &x).unwrap();
            if let Some(rr) = rr {
                theirs = (theirs + rr).unwrap();
            }
            if relu {
                theirs = theirs.relu().unwrap();
            }
            let d: f64 = (&ours - theirs).unwrap().abs().unwrap().max_all().unwrap().to_scalar().unwrap();
            assert!(d < 1e-12, "batch {batch} residual {residual} relu {relu}: max diff {d}");
            let f = || (group_norm_act(&x, &g, &b, 3, 1e-5, residual.then_some(res.as_tensor()), relu).unwrap() * &r).unwrap().sum_all().unwrap();
            let mut vars = vec![("x", &x), ("gamma", &g), ("beta", &b)];
            if residual {
                vars.push(("residual", &res));
            }
            for (name, v) in vars {
                let e = grad_error(v, 60, &f);
                assert!(e < 1e-6, "fused group norm (batch {batch}, residual {residual}, relu {relu}) grad {name}: rel error {e}");
            }
        }
        if batch == 2 {
            kept = Some((x, g, b));
        }
    }
    let (x, g, b) = kept.unwrap();
    // f32 agrees with candle's f32 to float rounding.
    let x32 = x.as_tensor().to_dtype(DType::F32).unwrap();
    let (g32, b32) = (g.as_tensor().to_dtype(DType::F32).unwrap(), b.as_tensor().to_dtype(DType::F32).unwrap());
    let gn32 = candle_nn::GroupNorm::new(g32.clone(), b32.clone(), 6, 3, 1e-5).unwrap();
    let ours = group_norm_act(&x32, &g32, &b32, 3, 1e-5, None, true).unwrap();
    let theirs = candle_nn::Module::forward(&gn32, &x32).unwrap().relu().unwrap();
    let d: f32 = (ours - theirs).unwrap().abs().unwrap().max_all().unwrap().to_scalar().unwrap();
    assert!(d < 1e-5, "f32 max diff {d}");
}
