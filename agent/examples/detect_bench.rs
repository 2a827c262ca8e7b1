//! Throughput of the detectors at a given configuration on a dataset directory:
//! `detect_bench TRAIN_DIR TEST_DIR [query_size] [steps]` prints JSON with training and
//! inference images/s, estimated GFLOP/s (analytic FLOPs, training = 3× forward) and the
//! peak resident memory. It runs twice in one process, side by side: `reference` (candle's
//! GroupNorm + add + relu, per-tap im2col op + candle's batched matmul) and `fused` (the
//! fused GroupNorm op, the convolution as one op with row im2col/col2im), so that the two
//! figures share the machine's load; `speedup` divides them. It also measures the
//! machine's fp32 peak on as many threads (independent fused multiply-adds in registers,
//! AVX-512 where the CPU has it, else AVX2: `fma_peak_gflops`, before and after the
//! detectors) and gives each training figure as a share of it (`*_of_peak`). The issue's
//! yardstick, a large matmul, is measured too: candle's fp32 matmul of two 2048×2048
//! matrices on the same threads, best of three (`matmul_peak_gflops`, also before and
//! after), and each training figure as a share of it (`*_of_matmul_peak`).
//!
//! It runs as `odip train-detector` and `odip eval` do: freed memory kept for reuse
//! (`keep_freed_memory`) and the main thread working inside rayon's pool
//! (`drive_global_pool`; `in_pool` in the JSON), with candle's element-wise workers parking
//! after a short spin (`short_candle_spin`; `candle_spin_limit` in the JSON, the
//! `CANDLE_BARRIER_POOL_SPIN_LIMIT` in force). `avx512_gemm` says whether the build has
//! the `avx512` feature (gemm's AVX-512 kernels where the CPU has them).
//!
//! `detect_bench TRAIN_DIR TEST_DIR query_size steps LANES` with `LANES` > 1 measures
//! training as `odip run` does it instead: candle on one thread
//! (`selftrain::single_threaded_kernels`) and `LANES` training jobs side by side, one
//! thread each, in one process. The few-shot jobs run together, then (after a barrier)
//! the conventional ones, on the fused path only. It prints each lane's rate and their
//! sum (`*_total`), the FMA peak on `LANES` threads, and the large-matmul yardstick as
//! `LANES` one-thread products at once (`lanes_matmul_gflops`, their summed rate).
use odip_agent::detect::ops::set_fused_kernels;
use odip_agent::detect::{evaluate_on, train_conventional_on, train_fsod_on, DetectorConfig, ImageSet, SupportSet, TrainConfig};

fn peak_rss_mib() -> f64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    s.lines().find(|l| l.starts_with("VmHWM")).and_then(|l| l.split_whitespace().nth(1)).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0) / 1024.0
}

/// fp32 GFLOP/s of 12 independent FMA chains per thread, 200 M iterations each, on
/// `threads` threads (AVX-512 where available, else AVX2 + FMA; 0 elsewhere).
fn fma_peak_gflops(threads: usize) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        #[target_feature(enable = "avx512f")]
        unsafe fn chains512(iters: usize) -> f32 {
            let (a, b) = (_mm512_set1_ps(1.000_001), _mm512_set1_ps(-0.000_001));
            let mut acc = [_mm512_set1_ps(1.0); 12];
            for _ in 0..iters {
                for v in acc.iter_mut() {
                    *v = _mm512_fmadd_ps(*v, a, b);
                }
            }
            acc.iter().map(|&v| _mm512_reduce_add_ps(v)).sum()
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn chains256(iters: usize) -> f32 {
            let (a, b) = (_mm256_set1_ps(1.000_001), _mm256_set1_ps(-0.000_001));
            let mut acc = [_mm256_set1_ps(1.0); 12];
            for _ in 0..iters {
                for v in acc.iter_mut() {
                    *v = _mm256_fmadd_ps(*v, a, b);
                }
            }
            let mut out = [0f32; 8];
            _mm256_storeu_ps(out.as_mut_ptr(), acc.iter().fold(_mm256_setzero_ps(), |s, &v| _mm256_add_ps(s, v)));
            out.iter().sum()
        }
        let lanes = if std::is_x86_feature_detected!("avx512f") {
            16
        } else if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            8
        } else {
            return 0.0;
        };
        let iters = 200_000_000 / lanes;
        let t = std::time::Instant::now();
        let sum: f32 = std::thread::scope(|s| {
            let hs: Vec<_> = (0..threads)
                .map(|_| {
                    // SAFETY: the features were detected above.
                    s.spawn(move || unsafe {
                        if lanes == 16 {
                            chains512(iters)
                        } else {
                            chains256(iters)
                        }
                    })
                })
                .collect();
            hs.into_iter().map(|h| h.join().unwrap()).sum()
        });
        std::hint::black_box(sum);
        (threads * iters * 12 * lanes * 2) as f64 / t.elapsed().as_secs_f64() / 1e9
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = threads;
        0.0
    }
}

fn main() -> odip_agent::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let lanes: usize = a
        .get(5)
        .map(|s| s.parse().map_err(|_| odip_agent::AgentError::Data(format!("LANES = {s:?}: a whole number of jobs, 1 or more"))))
        .transpose()?
        .unwrap_or(1);
    if lanes == 0 {
        return Err(odip_agent::AgentError::Data("LANES = 0: at least one job".into()));
    }
    if lanes > 1 {
        // before candle or rayon first run, as `odip run` does
        odip_agent::selftrain::single_threaded_kernels();
    }
    odip_agent::keep_freed_memory();
    let candle_spin_limit = odip_agent::short_candle_spin();
    let in_pool = if lanes > 1 { false } else { odip_agent::drive_global_pool() };
    let train = ImageSet::load(&a[1])?;
    let test = ImageSet::load(&a[2])?;
    let size: usize = a.get(3).and_then(|s| s.parse().ok()).unwrap_or(256);
    let steps: usize = a.get(4).and_then(|s| s.parse().ok()).unwrap_or(20);
    if lanes > 1 {
        return side_by_side(&train, size, steps, lanes, candle_spin_limit);
    }
    let threads = candle_core::utils::get_num_threads();
    let peak_before = fma_peak_gflops(threads);
    let matmul_before = matmul_gflops(1)?;
    set_fused_kernels(false);
    let mut reference = bench(&train, &test, size, steps)?;
    set_fused_kernels(true);
    let mut fused = bench(&train, &test, size, steps)?;
    let peak = 0.5 * (peak_before + fma_peak_gflops(threads));
    let matmul_peak = 0.5 * (matmul_before + matmul_gflops(1)?);
    for run in [&mut reference, &mut fused] {
        for k in ["fsod_train", "conv_train"] {
            let gflops = run[format!("{k}_gflops")].as_f64().unwrap();
            run[format!("{k}_of_peak")] = serde_json::json!(gflops / peak);
            run[format!("{k}_of_matmul_peak")] = serde_json::json!(gflops / matmul_peak);
        }
    }
    let mut speedup = serde_json::Map::new();
    for (k, v) in fused.as_object().unwrap() {
        if k.ends_with("images_per_s") {
            speedup.insert(k.clone(), serde_json::json!(v.as_f64().unwrap() / reference[k].as_f64().unwrap()));
        }
    }
    // The two paths round differently (f64 statistics in the fused norm): not bit-identical
    // to each other, but each is bit-identical run to run (`detect_model` tests).
    let losses = |v: &serde_json::Value| v["fsod_losses"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect::<Vec<_>>();
    let max_rel_loss_diff = losses(&reference).iter().zip(losses(&fused)).map(|(a, b)| (a - b).abs() / a.abs().max(1e-9)).fold(0.0, f64::max);
    let out = serde_json::json!({
        "query_size": size, "steps": steps, "threads": threads, "fma_peak_gflops": peak,
        "matmul_peak_gflops": matmul_peak,
        "in_pool": in_pool, "candle_spin_limit": candle_spin_limit, "avx512_gemm": cfg!(feature = "avx512"),
        "reference": reference, "fused": fused, "speedup": speedup,
        "peak_rss_mib": peak_rss_mib(), "fsod_max_rel_loss_diff": max_rel_loss_diff,
    });
    println!("{}", serde_json::to_string_pretty(&out).unwrap());
    Ok(())
}

fn bench(train: &ImageSet, test: &ImageSet, size: usize, steps: usize) -> odip_agent::Result<serde_json::Value> {
    let (train, test) = (train.clone(), test.clone());
    let model = DetectorConfig { query_size: size, ..Default::default() };
    let cfg = TrainConfig { model: model.clone(), steps, ..Default::default() };
    let (fsod_flops, conv_flops) = train_flops(&cfg, &train);
    let (fsod, r1) = train_fsod_on(&cfg, &train)?;
    let fsod_train_gflops = fsod_flops * r1.images_per_second / 1e9;
    let (conv, r2) = train_conventional_on(&cfg, &train)?;
    let classes = train.category_ids().len();
    let conv_train_gflops = conv_flops * r2.images_per_second / 1e9;
    let supports = SupportSet::sample(&train, cfg.shots, model.support_size, 6.0, 0);
    let e1 = evaluate_on(&fsod, &test, Some(&supports))?;
    let k = supports.by_category.len() as f64;
    let fsod_inf_flops = model.trunk_flops(size) + k * (model.fsod_forward_flops(cfg.shots, 1) - model.trunk_flops(size));
    let e2 = evaluate_on(&conv, &test, None)?;
    Ok(serde_json::json!({
        "fsod_train_images_per_s": r1.images_per_second, "fsod_train_gflops": fsod_train_gflops,
        "fsod_forward_gflop_per_step": fsod_flops / 3.0 / 1e9,
        "conv_train_images_per_s": r2.images_per_second, "conv_train_gflops": conv_train_gflops,
        "conv_forward_gflop_per_image": conv_flops / 3.0 / 1e9,
        "fsod_infer_images_per_s": e1.images_per_second, "fsod_infer_categories": k,
        "fsod_infer_gflops": fsod_inf_flops * e1.images_per_second / 1e9,
        "conv_infer_images_per_s": e2.images_per_second,
        "conv_infer_gflops": model.conventional_forward_flops(classes) * e2.images_per_second / 1e9,
        "fsod_last_loss": r1.losses.last(), "conv_last_loss": r2.losses.last(),
        "fsod_losses": r1.losses,
    }))
}

/// FLOPs of one few-shot training step and of one conventional training image under
/// `cfg` on `train`'s categories (analytic; training = 3× forward).
fn train_flops(cfg: &TrainConfig, train: &ImageSet) -> (f64, f64) {
    let ep = if cfg.negative_episodes { 2 } else { 1 };
    (3.0 * cfg.model.fsod_forward_flops(cfg.shots, ep), 3.0 * cfg.model.conventional_forward_flops(train.category_ids().len()))
}

/// fp32 GFLOP/s of `jobs` candle matmuls of two 2048×2048 matrices at once, each using
/// candle's threads (best of three rounds, after a warm-up round): their summed rate.
/// One job on two threads is the yardstick. A single job runs on this thread,
/// which in the one-job run is one of rayon's workers (`drive_global_pool`): blocked
/// on a thread of its own, it would leave the product one worker.
fn matmul_gflops(jobs: usize) -> odip_agent::Result<f64> {
    use candle_core::{Device, Tensor};
    let n = 2048;
    let pairs: Vec<(Tensor, Tensor)> = (0..jobs)
        .map(|_| Ok((Tensor::randn(0f32, 1.0, (n, n), &Device::Cpu)?, Tensor::randn(0f32, 1.0, (n, n), &Device::Cpu)?)))
        .collect::<odip_agent::Result<_>>()?;
    let round = || -> odip_agent::Result<f64> {
        let t = std::time::Instant::now();
        if let [(a, b)] = &pairs[..] {
            std::hint::black_box(a.matmul(b)?);
        } else {
            std::thread::scope(|s| {
                let hs: Vec<_> = pairs.iter().map(|(a, b)| s.spawn(move || a.matmul(b).map(std::hint::black_box))).collect();
                hs.into_iter().try_for_each(|h| h.join().expect("a matmul thread panicked").map(|_| ()))
            })?;
        }
        Ok(t.elapsed().as_secs_f64())
    };
    round()?;
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        best = best.min(round()?);
    }
    Ok(jobs as f64 * 2.0 * (n * n * n) as f64 / best / 1e9)
}

/// `lanes` training jobs side by side, one thread each (see the module docs).
fn side_by_side(train: &ImageSet, size: usize, steps: usize, lanes: usize, candle_spin_limit: String) -> odip_agent::Result<()> {
    set_fused_kernels(true);
    let peak_before = fma_peak_gflops(lanes);
    let matmul_before = matmul_gflops(lanes)?;
    let model = DetectorConfig { query_size: size, ..Default::default() };
    let barrier = std::sync::Barrier::new(lanes);
    let per_lane: Vec<(f64, f64, f32, f32)> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..lanes)
            .map(|lane| {
                let (train, model, barrier) = (train.clone(), model.clone(), &barrier);
                s.spawn(move || -> odip_agent::Result<(f64, f64, f32, f32)> {
                    let cfg = TrainConfig { model, steps, seed: lane as u64, ..Default::default() };
                    barrier.wait();
                    let (_, r1) = train_fsod_on(&cfg, &train)?;
                    barrier.wait();
                    let (_, r2) = train_conventional_on(&cfg, &train)?;
                    Ok((r1.images_per_second, r2.images_per_second, *r1.losses.last().unwrap_or(&f32::NAN), *r2.losses.last().unwrap_or(&f32::NAN)))
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().expect("a training lane panicked")).collect::<odip_agent::Result<_>>()
    })?;
    let peak = 0.5 * (peak_before + fma_peak_gflops(lanes));
    let matmul_peak = 0.5 * (matmul_before + matmul_gflops(lanes)?);
    let (fsod_flops, conv_flops) = train_flops(&TrainConfig { model: model.clone(), ..Default::default() }, train);
    let fsod_total: f64 = per_lane.iter().map(|l| l.0).sum();
    let conv_total: f64 = per_lane.iter().map(|l| l.1).sum();
    let (fsod_gflops, conv_gflops) = (fsod_flops * fsod_total / 1e9, conv_flops * conv_total / 1e9);
    let out = serde_json::json!({
        "query_size": size, "steps": steps, "lanes": lanes, "threads_per_lane": candle_core::utils::get_num_threads(),
        "fma_peak_gflops": peak, "lanes_matmul_gflops": matmul_peak, "candle_spin_limit": candle_spin_limit,
        "avx512_gemm": cfg!(feature = "avx512"),
        "fsod_train_images_per_s": per_lane.iter().map(|l| l.0).collect::<Vec<_>>(),
        "conv_train_images_per_s": per_lane.iter().map(|l| l.1).collect::<Vec<_>>(),
        "fsod_last_loss": per_lane.iter().map(|l| l.2).collect::<Vec<_>>(),
        "conv_last_loss": per_lane.iter().map(|l| l.3).collect::<Vec<_>>(),
        "fsod_train_images_per_s_total": fsod_total, "conv_train_images_per_s_total": conv_total,
        "fsod_train_gflops_total": fsod_gflops, "conv_train_gflops_total": conv_gflops,
        "fsod_train_of_peak": fsod_gflops / peak, "conv_train_of_peak": conv_gflops / peak,
        "fsod_train_of_lanes_matmul": fsod_gflops / matmul_peak, "conv_train_of_lanes_matmul": conv_gflops / matmul_peak,
        "peak_rss_mib": peak_rss_mib(),
    });
    println!("{}", serde_json::to_string_pretty(&out).unwrap());
    Ok(())
}
