//! Forward + backward time of one 3×3 convolution, im2col vs candle's conv2d:
//! `conv_bench C H` (square `(1, C, H, H)` input, C → C channels).
use candle_core::{Device, Tensor, Var};
use odip_agent::detect::ops::conv2d_im2col;
use std::time::Instant;

fn main() -> odip_agent::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let (c, h): (usize, usize) = (a[1].parse().unwrap(), a[2].parse().unwrap());
    let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (1, c, h, h), &Device::Cpu)?)?;
    let w = Var::from_tensor(&Tensor::randn(0f32, 0.1, (c, c, 3, 3), &Device::Cpu)?)?;
    let flops = 2.0 * (h * h * c * c * 9) as f64;
    for name in ["im2col", "candle"] {
        let run = |bwd: bool| -> odip_agent::Result<f64> {
            let n = 20;
            let t = Instant::now();
            for _ in 0..n {
                let y = if name == "im2col" { conv2d_im2col(&x, &w, None, 1, 1)? } else { x.conv2d(&w, 1, 1, 1, 1)? };
                let l = y.sum_all()?;
                if bwd {
                    l.backward()?;
                }
            }
            Ok(t.elapsed().as_secs_f64() / n as f64)
        };
        let (f, fb) = (run(false)?, run(true)?);
        println!("{name}: fwd {:.2} ms ({:.1} GFLOP/s), fwd+bwd {:.2} ms ({:.1} GFLOP/s)", f * 1e3, flops / f / 1e9, fb * 1e3, 3.0 * flops / fb / 1e9);
    }
    Ok(())
}
