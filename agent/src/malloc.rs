//! [`keep_freed_memory`]: glibc's allocator tuned for candle's allocation pattern.
//!
//! By default glibc gives freed blocks above a dynamic threshold back to the kernel
//! (`munmap`, and trimming the heap top past 128 KiB), so a candle op's fresh output
//! buffer of a few MB is page-faulted in and zeroed by the kernel on every forward pass.
//! Measured on the 2-core machine, one thread, interleaved: the C2F grasp network's
//! forward pass 146–166 ms → 45–57 ms (`examples/c2f_timing.rs`); 30 few-shot
//! detector training steps (`odip train-detector`) 29.9 s / 23.5 s → 24.9 s / 19.6 s
//! (identical weights, same peak RSS), but `detect_bench`'s throughput figures moved
//! 0.8–1.2× either way on the same noisy host: no clear effect on the detectors.

/// Keeps freed memory in the process for reuse: blocks under 32 MiB come from the
/// heap (`M_MMAP_THRESHOLD`), and up to 256 MiB free at its top stays mapped
/// (`M_TRIM_THRESHOLD`). Process-wide and idempotent; each setting is left alone
/// when its `MALLOC_*_` environment variable is set. A no-op off glibc. The `odip`
/// CLI calls it at start, the Python package before training or detecting.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        if std::env::var_os("MALLOC_MMAP_THRESHOLD_").is_none() {
            // SAFETY: mallopt only changes allocator parameters; any value is accepted or refused
            unsafe { libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20) };
        }
        if std::env::var_os("MALLOC_TRIM_THRESHOLD_").is_none() {
            // SAFETY: as above
            unsafe { libc::mallopt(libc::M_TRIM_THRESHOLD, 256 << 20) };
        }
    }
}
