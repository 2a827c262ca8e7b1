//! [`map_indexed`]: a map over `0..n` that uses rayon's pool where it has more than one
//! thread and returns the same values in the same order on any thread count.
//!
//! The grasp policies' per-point and per-grasp work (normals, collision checks, grasp
//! features) is independent from item to item, so it can run on every core of the
//! machine without changing a bit of the proposals. On a one-thread pool (`odip run`
//! keeps candle on one thread) the map runs on the calling thread: a hand-off to rayon's
//! lone worker would only add a wake-up. [`drive_global_pool`] makes a thread that
//! drives such work a worker of the pool itself, so that a region does not pay for waking
//! it up again. [`short_candle_spin`] keeps candle's own element-wise workers from
//! spinning on a core that rayon's workers need.

use rayon::prelude::*;

/// Makes the calling thread worker 0 of rayon's global pool, when that pool is not built
/// yet and will have more than one thread (`RAYON_NUM_THREADS`, else the machine's
/// cores; the calling thread counts as one). Returns whether it did.
///
/// Why: a parallel region entered from outside the pool hands its job to a worker and
/// sleeps until the job is done, so every region pays for waking a worker and then for
/// waking the caller. On the 2-core VM a wake-up cost 250–400 µs (`rayon::join` of two
/// 200 µs halves: 220 µs with the workers awake, 460–580 µs after a 1–5 ms serial gap), and
/// a detector training step or a grasp proposal runs dozens of regions between serial
/// stretches. Entered from a worker, a region wakes at most one other thread and the caller
/// works on it meanwhile: rayon's `join` runs the half nobody stole itself. The values are
/// the same, since every parallel map here is ordered and every parallel write disjoint.
///
/// For a thread that drives the work itself, such as the `odip` command's main thread:
/// while it is outside rayon it does not pick up jobs other threads inject into the pool.
/// Call it before anything uses rayon.
pub fn drive_global_pool() -> bool {
    let n = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|s| s.parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    n > 1 && rayon::ThreadPoolBuilder::new().num_threads(n).use_current_thread().build_global().is_ok()
}

/// The spin limit [`short_candle_spin`] gives candle's element-wise pool.
pub const CANDLE_SPIN_LIMIT: &str = "100";

/// Shortens the spin of candle's element-wise workers: sets
/// `CANDLE_BARRIER_POOL_SPIN_LIMIT` to [`CANDLE_SPIN_LIMIT`] unless it is set, and returns
/// the limit in force.
///
/// Why: candle 0.11 runs its element-wise ops on a pool of its own (`candle-bp-*`
/// threads, one fewer than rayon's), whose idle workers spin 25,000 times before they
/// sleep. After every element-wise op such a worker holds a core while rayon's workers
/// (the convolution's products, im2col, the norms) want it. On the 2-core AMD EPYC VM,
/// `detect_bench TRAIN TEST 256 10` in five rounds of the two settings in turn: few-shot
/// training 3.25 → 3.75 steps/s (medians; ahead in 4 of 5 rounds), conventional 6.22 →
/// 7.04 images/s (4 of 5), identical losses (docs/detectors.md, "candle's spinning pool").
/// Only timings change: the ops split their elements the same way whatever the limit.
///
/// Call it at the start of the program, before other threads run and before candle's
/// first element-wise op (the pool reads the variable once, when it is built). The
/// `odip` CLI and `detect_bench` call it; the Python package does not (setting a
/// variable while other threads may read the environment is unsafe).
pub fn short_candle_spin() -> String {
    const VAR: &str = "CANDLE_BARRIER_POOL_SPIN_LIMIT";
    match std::env::var(VAR) {
        Ok(v) => v,
        Err(_) => {
            std::env::set_var(VAR, CANDLE_SPIN_LIMIT);
            CANDLE_SPIN_LIMIT.to_string()
        }
    }
}

/// `f(state, i)` for `i` in `0..n`, in order. With more than one rayon thread, blocks of
/// at least `min_len` items run in parallel, each block's `state` made by `init`;
/// otherwise one `state` serves every item on this thread.
pub(crate) fn map_indexed<S, U: Send>(n: usize, min_len: usize, init: impl Fn() -> S + Sync + Send, f: impl Fn(&mut S, usize) -> U + Sync + Send) -> Vec<U> {
    if rayon::current_num_threads() > 1 && n > min_len {
        (0..n).into_par_iter().with_min_len(min_len.max(1)).map_init(init, f).collect()
    } else {
        let mut state = init();
        (0..n).map(|i| f(&mut state, i)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_values_in_order_on_one_thread_and_on_several() {
        // a scratch buffer as the state, as the callers use one
        let f = |buf: &mut Vec<u64>, i: usize| {
            buf.clear();
            buf.extend(0..i as u64 % 5);
            (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) + buf.iter().sum::<u64>()
        };
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| map_indexed(1000, 16, Vec::new, f));
        let four = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap().install(|| map_indexed(1000, 16, Vec::new, f));
        assert_eq!(one, four);
        assert_eq!(one.len(), 1000);
        assert_eq!(one[7], 7u64.wrapping_mul(0x9e37_79b9_7f4a_7c15) + 1);
        assert!(map_indexed(0, 16, || (), |_, i| i).is_empty());
    }
}
