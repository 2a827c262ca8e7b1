//! The convolution products of the default 256² trunk, one at a time, as the fused
//! convolution (`odip_agent::detect::ops`) lays them out: `gemm_shapes [reps]` prints
//! GFLOP/s of the forward product `W · cols`, of the weight gradient written two ways
//! (`dY · colsᵀ` and its transpose `cols · dYᵀ`, which the op uses), and of the forward
//! on two threads two ways (gemm's own `Parallelism::Rayon(2)` against two
//! single-threaded calls on the halves of the output's columns, which the op uses). All in
//! one run, so that the ratios share the machine's load.
use std::time::Instant;

/// `dst (m×n, row-major) = lhs (m×k; rs, cs) · rhs (k×n; rs, cs)`, `dst` row stride `drs`.
#[allow(clippy::too_many_arguments)]
fn gemm(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    drs: usize,
    lhs: *const f32,
    lrs: usize,
    lcs: usize,
    rhs: *const f32,
    rrs: usize,
    rcs: usize,
    par: gemm::Parallelism,
) {
    // SAFETY: every caller passes buffers of the sizes and strides it names.
    unsafe {
        gemm::gemm(m, n, k, dst, 1, drs as isize, false, lhs, lcs as isize, lrs as isize, rhs, rcs as isize, rrs as isize, 0.0, 1.0, false, false, false, par)
    }
}

fn seconds(reps: usize, f: &mut dyn FnMut()) -> f64 {
    f();
    let t = Instant::now();
    for _ in 0..reps {
        f();
    }
    t.elapsed().as_secs_f64() / reps as f64
}

#[derive(Clone, Copy)]
struct Ptr(*mut f32);
// SAFETY: the two halves write disjoint columns.
unsafe impl Send for Ptr {}
unsafe impl Sync for Ptr {}
impl Ptr {
    fn get(self) -> *mut f32 {
        self.0
    }
}

fn main() {
    let reps: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(10);
    rayon::ThreadPoolBuilder::new().num_threads(2).build_global().expect("a fresh pool");
    let one = gemm::Parallelism::None;
    println!("{:<9} {:>4} {:>5} {:>6} | {:>7} {:>9} {:>9} | {:>9} {:>9}", "conv", "O", "C·k·k", "L", "fwd", "dY·colsᵀ", "cols·dYᵀ", "rayon(2)", "2 halves");
    // (name, O, C·k·k, L = Ho·Wo) of the trunk at 256² and of a 64² support at stride 8
    for (name, o, ckk, l) in [
        ("stem", 32, 27, 16384),
        ("s4 down", 64, 288, 4096),
        ("s4 res", 64, 576, 4096),
        ("s8 down", 128, 576, 1024),
        ("s8 res", 128, 1152, 1024),
        ("sup s8", 128, 1152, 64),
    ] {
        let w: Vec<f32> = (0..o * ckk).map(|i| (i % 7) as f32 * 0.1).collect();
        let cols: Vec<f32> = (0..ckk * l).map(|i| (i % 5) as f32 * 0.1).collect();
        let dy: Vec<f32> = (0..o * l).map(|i| (i % 3) as f32 * 0.1).collect();
        let (mut y, mut dw) = (vec![0f32; o * l], vec![0f32; o * ckk]);
        let gf = 2.0 * (o * ckk * l) as f64 / 1e9;
        let fwd = seconds(reps, &mut || gemm(o, l, ckk, y.as_mut_ptr(), l, w.as_ptr(), ckk, 1, cols.as_ptr(), l, 1, one));
        let dw_direct = seconds(reps, &mut || gemm(o, ckk, l, dw.as_mut_ptr(), ckk, dy.as_ptr(), l, 1, cols.as_ptr(), 1, l, one));
        let dw_transposed = seconds(reps, &mut || gemm(ckk, o, l, dw.as_mut_ptr(), o, cols.as_ptr(), l, 1, dy.as_ptr(), 1, l, one));
        let rayon2 = seconds(reps, &mut || gemm(o, l, ckk, y.as_mut_ptr(), l, w.as_ptr(), ckk, 1, cols.as_ptr(), l, 1, gemm::Parallelism::Rayon(2)));
        let (h, out) = (l / 2, Ptr(y.as_mut_ptr()));
        let halves = seconds(reps, &mut || {
            rayon::join(
                || gemm(o, h, ckk, out.get(), l, w.as_ptr(), ckk, 1, cols.as_ptr(), l, 1, one),
                // SAFETY (of the offsets): column h is inside rows of l columns
                || gemm(o, l - h, ckk, unsafe { out.get().add(h) }, l, w.as_ptr(), ckk, 1, unsafe { cols.as_ptr().add(h) }, l, 1, one),
            );
        });
        println!(
            "{name:<9} {o:>4} {ckk:>5} {l:>6} | {:>7.1} {:>9.1} {:>9.1} | {:>9.1} {:>9.1}",
            gf / fwd,
            gf / dw_direct,
            gf / dw_transposed,
            gf / rayon2,
            gf / halves
        );
    }
    println!("(GFLOP/s; the first three on one thread)");
}
