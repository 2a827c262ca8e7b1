//! A seeded `VarBuilder` backend: every variable is drawn from a ChaCha8 stream keyed by
//! `(seed, variable name)`, so a model's initial weights depend only on the seed and the
//! names, not on the thread RNG (candle's `VarMap` init) nor on construction order.
use candle_core::{DType, Device, Shape, Tensor, Var};
use candle_nn::init::{Init, NormalOrUniform};
use candle_nn::{VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// FNV-1a of a variable name, mixed with the seed.
fn key(seed: u64, name: &str) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325 ^ seed.wrapping_mul(0x9E3779B97F4A7C15);
    for b in name.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

/// Standard normal by Box–Muller (rand 0.9 has no normal distribution in core).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Values of `init` for `shape`, drawn from the stream of `(seed, name)`.
pub fn init_values(init: &Init, shape: &Shape, seed: u64, name: &str) -> Vec<f32> {
    let n = shape.elem_count();
    let mut rng = ChaCha8Rng::seed_from_u64(key(seed, name));
    match init {
        Init::Const(c) => vec![*c as f32; n],
        Init::Uniform { lo, up } => (0..n).map(|_| (lo + (up - lo) * rng.random::<f64>()) as f32).collect(),
        Init::Randn { mean, stdev } => (0..n).map(|_| (mean + stdev * normal(&mut rng)) as f32).collect(),
        Init::Kaiming { dist, fan, non_linearity } => {
            let std = non_linearity.gain() / (fan.for_shape(shape) as f64).sqrt();
            match dist {
                NormalOrUniform::Uniform => {
                    let b = 3f64.sqrt() * std;
                    (0..n).map(|_| (-b + 2.0 * b * rng.random::<f64>()) as f32).collect()
                }
                NormalOrUniform::Normal => (0..n).map(|_| (std * normal(&mut rng)) as f32).collect(),
            }
        }
    }
}

struct Seeded {
    map: VarMap,
    seed: u64,
}

impl candle_nn::var_builder::SimpleBackend for Seeded {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        let mut data = self.map.data().lock().unwrap();
        if let Some(v) = data.get(name) {
            if v.shape() != &s {
                candle_core::bail!("variable {name} has shape {:?}, asked for {:?}", v.shape(), s);
            }
            return Ok(v.as_tensor().clone());
        }
        let t = Tensor::from_vec(init_values(&h, &s, self.seed, name), s, dev)?.to_dtype(dtype)?;
        let v = Var::from_tensor(&t)?;
        data.insert(name.to_string(), v.clone());
        Ok(v.as_tensor().clone())
    }
    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> candle_core::Result<Tensor> {
        match self.map.data().lock().unwrap().get(name) {
            Some(v) => Ok(v.as_tensor().clone()),
            None => candle_core::bail!("no variable {name}"),
        }
    }
    fn contains_tensor(&self, name: &str) -> bool {
        self.map.data().lock().unwrap().contains_key(name)
    }
}

/// A `VarBuilder` (f32, CPU) whose new variables go into `map`, seeded by `seed`.
pub fn seeded_var_builder(map: &VarMap, seed: u64) -> VarBuilder<'static> {
    VarBuilder::from_backend(Box::new(Seeded { map: map.clone(), seed }), DType::F32, Device::Cpu)
}
