//! How the cell scales over threads, below the Python layer (a benchmark, not a test):
//! 1 and 2 cells on as many threads, each replaying the same seeded piles and
//! top-down actions (so 2 cells do exactly twice the work of one), on the workload of
//! `examples/bench_gym.py` (128² images, 20-object piles, 1 support view, 5 picks an
//! episode). Prints wall time, GOR steps/s and each cell's time in resets and steps.
//!
//! `cargo run --release -p odip-env --example cell_scaling [EPISODES] [SPREAD]`
//! (SPREAD: the fraction of the reach envelope the actions are drawn from, 0.5).
use odip_env::{Cell, CellConfig, ResetOptions};
use std::time::Instant;

fn episodes(cell: &mut Cell, eps: usize, spread: f32) -> (f64, f64, usize) {
    let (mut tr, mut ts, mut n) = (0.0, 0.0, 0);
    let mut s: u64 = 12345;
    let mut rnd = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((s >> 33) as f32) / (1u64 << 31) as f32
    };
    for ep in 0..eps {
        let t = Instant::now();
        cell.reset(ep as u64 * 7 + 1, &ResetOptions::default()).unwrap();
        tr += t.elapsed().as_secs_f64();
        for _ in 0..5 {
            let h = cell.envelope().xy_half;
            let a = match cell.top_down_action((rnd() * 2.0 - 1.0) * h * spread, (rnd() * 2.0 - 1.0) * h * spread, rnd() * 3.0, 0.06) {
                Ok(a) => a,
                Err(_) => continue,
            };
            let t = Instant::now();
            let out = cell.step(&a).unwrap();
            ts += t.elapsed().as_secs_f64();
            n += 1;
            if out.terminated {
                break;
            }
        }
    }
    (tr, ts, n)
}

fn main() {
    let eps: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(6);
    let spread: f32 = std::env::args().nth(2).and_then(|s| s.parse().ok()).unwrap_or(0.5);
    let cfg = CellConfig { image_size: 128, pile_size: Some((20, 20)), support_views: 1, support_size: 32, ..Default::default() };
    for rep in 0..2 {
        for n in [1usize, 2] {
            let mut cells: Vec<Cell> = (0..n).map(|_| Cell::new(cfg.clone()).unwrap()).collect();
            let t = Instant::now();
            let r: Vec<(f64, f64, usize)> = std::thread::scope(|s| {
                let hs: Vec<_> = cells.iter_mut().map(|c| s.spawn(move || episodes(c, eps, spread))).collect();
                hs.into_iter().map(|h| h.join().unwrap()).collect()
            });
            let w = t.elapsed().as_secs_f64();
            let steps: usize = r.iter().map(|x| x.2).sum();
            println!(
                "rep {rep} cells {n}: wall {w:.2} s, {:.2} steps/s; per cell reset {:?} step {:?}",
                steps as f64 / w,
                r.iter().map(|x| (x.0 * 100.0).round() / 100.0).collect::<Vec<_>>(),
                r.iter().map(|x| (x.1 * 100.0).round() / 100.0).collect::<Vec<_>>()
            );
        }
    }
}
