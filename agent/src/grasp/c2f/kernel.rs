//! The inference EdgeConv's second half as one fused pass: for each point `i`,
//! each of its `k` edges' `relu(own_i + other_j)`, times the second linear's
//! weights, and the max over the edges, then the bias and the ReLU. No edge
//! tensor is written: the edges' features live in registers.
//!
//! Candle multiplies the `[P·k, C]` edge matrix at 12–17 GFLOP/s on one core
//! here (measured: the matrices are thin, `C` is 24 or 48), and the edge matrix
//! and its product (4.7 MB each for the second layer) go through memory. This
//! kernel keeps each edge's `C` outputs in AVX registers: the network's time in
//! a proposal fell from a median of 21.5 ms to 14.6 ms (`c2f_timing`, one
//! thread, five runs of each build in turn). Each output is the same sequence of fused multiply-adds over the
//! input channels, in order from zero, that candle's `gemm` performs, so the
//! result is the same bits (checked by `EdgeConv`'s tests against the training
//! path). It needs AVX2 and FMA, detected at run time; elsewhere
//! [`edge_max`] returns `None` and the caller uses candle. Blocks of 256 points run in
//! parallel where rayon has more than one thread (each point's output is its own).
//! Edges go two at a time: one edge's accumulators are a chain of dependent FMAs (48
//! deep), and a second, independent chain beside it hides their latency; each output's
//! sequence is unchanged. The network's time in a proposal fell from 17.6–22.1 to
//! 9.4–13.9 ms (`c2f_timing 4`, one thread, three runs of each build in turn, the same
//! digest).

/// Whether this CPU runs the kernel (AVX2 and FMA).
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(super) fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// `out[i] = relu(max_t (relu(own_i + other_{idx[i·k+t]}) · Wᵀ) + bias)`, each
/// row `C` wide (`C` = 24 or 48); `w` is the linear's `[C_out, C_in]` weight
/// (row-major, as candle stores it). `None` where the CPU lacks AVX2/FMA or
/// `C` is another width. The caller has checked `idx` against the rows.
pub(super) fn edge_max(own: &[f32], other: &[f32], idx: &[u32], k: usize, w: &[f32], bias: &[f32]) -> Option<Vec<f32>> {
    let c = bias.len();
    if c == 0 || k == 0 || !own.len().is_multiple_of(c) || !other.len().is_multiple_of(c) || w.len() != c * c || idx.len() != own.len() / c * k {
        return None;
    }
    #[cfg(target_arch = "x86_64")]
    {
        if available() {
            // the weights transposed to [C_in, C_out], so an input channel's row of weights is contiguous
            let mut wt = vec![0f32; c * c];
            for o in 0..c {
                for i in 0..c {
                    wt[i * c + o] = w[o * c + i];
                }
            }
            // SAFETY: AVX2 and FMA are present (checked just above).
            return match c {
                24 => Some(unsafe { edge_max_blocks::<24>(own, other, idx, k, &wt, bias) }),
                48 => Some(unsafe { edge_max_blocks::<48>(own, other, idx, k, &wt, bias) }),
                _ => None,
            };
        }
    }
    None
}

/// Points per block of [`edge_max_blocks`]: a block of the first layer (24 wide, 12
/// edges) is about 0.2 ms of work, so a rayon hand-off is a small share of it.
#[cfg(target_arch = "x86_64")]
const BLOCK: usize = 256;

/// [`edge_max_fma`] over blocks of [`BLOCK`] points, in parallel on rayon's pool where it
/// has more than one thread: each
/// point's output depends on its own inputs only, so the values are the same on any
/// number of threads.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
unsafe fn edge_max_blocks<const C: usize>(own: &[f32], other: &[f32], idx: &[u32], k: usize, wt: &[f32], bias: &[f32]) -> Vec<f32> {
    use rayon::prelude::*;
    let mut out = vec![0f32; own.len()];
    let block = |(b, dst): (usize, &mut [f32])| {
        let (p0, n) = (b * BLOCK, dst.len() / C);
        // SAFETY: AVX2 and FMA are present (this function's contract).
        unsafe { edge_max_fma::<C>(&own[p0 * C..(p0 + n) * C], other, &idx[p0 * k..(p0 + n) * k], k, wt, bias, dst) }
    };
    if rayon::current_num_threads() > 1 {
        out.par_chunks_mut(BLOCK * C).enumerate().for_each(block);
    } else {
        // one thread: no hand-off to rayon's worker
        out.chunks_mut(BLOCK * C).enumerate().for_each(block);
    }
    out
}

/// [`edge_max`] for a width of `C`, compiled for AVX2 and FMA, into `out` (the rows of
/// `own`'s points). Plain Rust over fixed-size arrays: the compiler keeps `acc` and `m`
/// in registers and turns the `mul_add`s into vector FMAs.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn edge_max_fma<const C: usize>(own: &[f32], other: &[f32], idx: &[u32], k: usize, wt: &[f32], bias: &[f32], out: &mut [f32]) {
    // an edge's features relu(own_i + other_j)
    let edge = |mine: &[f32], j: u32, e: &mut [f32; C]| {
        let theirs = &other[j as usize * C..(j as usize + 1) * C];
        for ((e, &a), &b) in e.iter_mut().zip(theirs).zip(mine) {
            *e = (a + b).max(0.0);
        }
    };
    // the running max over the edges, in edge order
    let merge = |m: &mut [f32; C], acc: &[f32; C], first: bool| {
        if first {
            *m = *acc;
        } else {
            for (m, &v) in m.iter_mut().zip(acc) {
                // candle's max keeps the first of equal values: a select, not f32::max
                *m = if v > *m { v } else { *m };
            }
        }
    };
    let (mut ea, mut eb) = ([0f32; C], [0f32; C]);
    for (i, (mine, dst)) in own.chunks_exact(C).zip(out.chunks_exact_mut(C)).enumerate() {
        let mut m = [0f32; C];
        let nb = &idx[i * k..(i + 1) * k];
        // two edges at a time: each output's multiply-adds keep their order, and the two
        // edges' independent chains hide the FMA's latency
        let mut t = 0;
        while t + 1 < k {
            edge(mine, nb[t], &mut ea);
            edge(mine, nb[t + 1], &mut eb);
            let (mut acc_a, mut acc_b) = ([0f32; C], [0f32; C]);
            for ((&xa, &xb), row) in ea.iter().zip(&eb).zip(wt.chunks_exact(C)) {
                for ((aa, ab), &w) in acc_a.iter_mut().zip(acc_b.iter_mut()).zip(row) {
                    *aa = xa.mul_add(w, *aa);
                    *ab = xb.mul_add(w, *ab);
                }
            }
            merge(&mut m, &acc_a, t == 0);
            merge(&mut m, &acc_b, false);
            t += 2;
        }
        if t < k {
            edge(mine, nb[t], &mut ea);
            let mut acc = [0f32; C];
            for (&x, row) in ea.iter().zip(wt.chunks_exact(C)) {
                for (acc, &w) in acc.iter_mut().zip(row) {
                    *acc = x.mul_add(w, *acc);
                }
            }
            merge(&mut m, &acc, t == 0);
        }
        for ((d, &m), &b) in dst.iter_mut().zip(&m).zip(bias) {
            *d = (m + b).max(0.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unsupported_shapes_are_declined() {
        // an edge list of the wrong length
        assert!(edge_max(&[0.0; 48], &[0.0; 48], &[0, 0], 1, &[0.0; 48 * 48], &[0.0; 48]).is_none());
        // no channels, no neighbours
        assert!(edge_max(&[], &[], &[], 1, &[], &[]).is_none());
        assert!(edge_max(&[0.0; 48], &[0.0; 48], &[], 0, &[0.0; 48 * 48], &[0.0; 48]).is_none());
        // a width the kernel is not built for
        assert!(edge_max(&[0.0; 16], &[0.0; 16], &[0], 1, &[0.0; 16 * 16], &[0.0; 16]).is_none());
        // a weight of the wrong size
        assert!(edge_max(&[0.0; 24], &[0.0; 24], &[0], 1, &[0.0; 24], &[0.0; 24]).is_none());
    }

    #[test]
    fn a_point_takes_the_max_over_its_edges_then_the_bias_and_relu() {
        if !available() {
            return; // nothing to check: the kernel declines and candle computes it
        }
        // width 24, identity weights: the output is relu(max_t relu(own + other_j) + bias)
        let c = 24;
        let mut w = vec![0f32; c * c];
        for i in 0..c {
            w[i * c + i] = 1.0;
        }
        let own = vec![0.5f32; c];
        let other: Vec<f32> = (0..3 * c).map(|v| (v / c) as f32 - 1.0).collect(); // rows of -1, 0, 1
        let bias: Vec<f32> = (0..c).map(|o| if o % 2 == 0 { -2.0 } else { 0.25 }).collect();
        let out = edge_max(&own, &other, &[0, 2, 1], 3, &w, &bias).expect("width 24 is supported");
        for (o, &v) in out.iter().enumerate() {
            // edges: relu(-0.5) = 0, relu(1.5) = 1.5, relu(0.5) = 0.5; max 1.5
            assert_eq!(v, (1.5 + bias[o]).max(0.0), "output {o}");
        }
    }
}
