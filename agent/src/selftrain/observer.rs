//! How a run reports its progress ([`Observer`]); the CLI and the Python package
//! implement it (progress bars, `log.jsonl`).

/// How a run reports progress: phases with a known amount of work, and structured log
/// records (the CLI draws progress bars and writes `log.jsonl`).
pub trait Observer {
    /// A phase of `total` units starts (`"gor stage 2"`, `"pseudo-label odip/2"`, ...).
    fn begin(&mut self, _phase: &str, _total: u64) {}
    /// A training phase of `steps` optimiser steps starts (`"train odip/2"`); its
    /// `advance` counts steps. By default the same as [`Observer::begin`].
    fn begin_training(&mut self, phase: &str, steps: u64) {
        self.begin(phase, steps)
    }
    /// `done` units of the current phase are done; `msg` says e.g. the loss.
    fn advance(&mut self, _done: u64, _msg: &str) {}
    fn end(&mut self) {}
    /// A structured record (one JSON object).
    fn log(&mut self, _record: &serde_json::Value) {}
}

/// An [`Observer`] that ignores everything.
pub struct Quiet;
impl Observer for Quiet {}
