//! [`map_indexed`]: a map over `0..n` that uses rayon's pool where it has more than one
//! thread and returns the same values in the same order on any thread count.
//!
//! The grasp policies' per-point and per-grasp work (normals, collision checks, grasp
//! features) is independent from item to item, so it can run on every core of the
//! machine without changing a bit of the proposals. On a one-thread pool (`odip run`
//! keeps candle on one thread) the map runs on the calling thread: a hand-off to rayon's
//! lone worker would only add a wake-up.

use rayon::prelude::*;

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
