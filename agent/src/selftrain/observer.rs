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

/// `log.jsonl` of a run folder, as the CLI and the Python package write it: one JSON
/// object a line, each stamped with `t`, the seconds since the log was opened (to the
/// millisecond). Appends, so a resumed run continues the same file.
pub struct RunLog {
    file: std::fs::File,
    t0: std::time::Instant,
}

impl RunLog {
    /// Opens (or creates) `path` for appending.
    pub fn open(path: &std::path::Path) -> crate::Result<RunLog> {
        let file = std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(|e| crate::AgentError::Io(format!("{}: {e}", path.display())))?;
        Ok(RunLog { file, t0: std::time::Instant::now() })
    }

    /// Writes `record` with its `t`; a failed write is dropped (the log is a diagnosis,
    /// never a reason to stop a run: the database holds the results).
    pub fn write(&mut self, record: &serde_json::Value) {
        use std::io::Write;
        let mut r = record.clone();
        if let Some(o) = r.as_object_mut() {
            o.insert("t".into(), serde_json::json!((self.t0.elapsed().as_secs_f64() * 1000.0).round() / 1000.0));
        }
        let _ = writeln!(self.file, "{r}");
    }

    /// The line a person reads when a round or a baseline finishes
    /// (`"round odip/2: YCB2D AP 21.4, Dense AP 18.4"`); `None` for other records.
    pub fn summary(record: &serde_json::Value) -> Option<String> {
        matches!(record["event"].as_str(), Some("round" | "baseline")).then(|| {
            format!(
                "{} {}: YCB2D AP {:.1}, Dense AP {:.1}",
                record["event"].as_str().unwrap_or(""),
                record["name"].as_str().unwrap_or(""),
                100.0 * record["ycb2d_ap"].as_f64().unwrap_or(f64::NAN),
                100.0 * record["dense_ap"].as_f64().unwrap_or(f64::NAN)
            )
        })
    }
}
