//! Staged self-training: Algorithm 1 of the ODIP paper, end to end on the cell.
//!
//! For stage `t = 1..T`: `N` GORs per category (a pile reset before each; categories in
//! the preset's order, one after another), stored in the run [`db`]; `k` supports
//! from the robot's close-ups, picked at random or by how well each finds the robot's
//! own one-shot boxes ([`SupportChoice`]); the previous stage's model `f_{t-1}`
//! pseudo-labels **all** UDO images so far ([`pseudo_label`]: one pass per shot, NMS
//! at IoU 0.3, a score cutoff: the original's 0.5, ours half the median score the
//! labelling model gives the robot's one-shot boxes, [`Cutoff`]); the model is reset to the pretrained `f_0` and fine-tuned
//! on pseudo-UDO ⊕ MOA until the windowed loss stops falling
//! ([`Convergence`]); then `L` steps on MOA only at `η`; then it is evaluated on the
//! held-out `ycb2d` and `dense-ycb2d` sets with the robot's supports.
//!
//! No ground truth is read in the loop: the GOR's one-shot box comes from the cell's
//! release pose and depth images, pseudo-labels from the model. The cell's pick box
//! (the grasped object's box in its UDO image, from the N-table depth before and after
//! the GOR) is stored with each GOR; [`PickBoxes`] says whether it joins the UDO labels
//! (off by default: Algorithm 1 as published). The simulator's truth
//! of each UDO image is stored in an evaluation-only table and read only to report
//! the pseudo-labels' precision and recall ([`PseudoQuality`]).
//!
//! * [`preset`]: the named protocols (`smoke`, `quick`, `paper`).
//! * [`supports`]: which `k` close-ups a category is labelled and scored with.
//! * [`db`]: SQLite in WAL mode, one transaction per GOR, resumable; one writer at a
//!   time ([`RunLock`]).
//! * [`SelfTrainer`]: runs rounds, the UDO-only / MOA-only ablation and the baselines.
//! * [`report`]: `results.md`, `results.json`, the AP-by-stage plot, contact sheets.
//! * [`remote`]: the training jobs on another process or machine ([`Executor`],
//!   [`run_job`]; `odip.run(..., executor="ray")`), their inputs encoded by [`wire`].
pub mod db;
mod gor;
mod jobs;
mod lock;
mod observer;
pub mod preset;
pub mod pseudo;
pub mod remote;
pub mod report;
mod results;
pub mod seeds;
pub mod supports;
pub mod testsets;
mod trainer;
pub mod wire;

pub use db::{Database, GorEntry};
pub use gor::{collect_gor, CollectedGor};
pub use jobs::{det_rows, round_supports, training_set, Baseline};
pub use lock::RunLock;
pub use observer::{Observer, Quiet, RunLog};
pub use preset::{Baselines, Convergence, Cutoff, PickBoxes, Preset, Pretrained, PseudoLabelConfig, Round, TestSets, PICK_BOX_OVERLAP};
pub use pseudo::{candidates, one_shot_score, pseudo_label, relative_cutoff, with_pick_box, PseudoQuality};
pub use remote::{run_job, Executor, GorWorker};
pub use results::{BaselineResult, RoundResult, TrainSummary, Variant};
pub use seeds::mix;
pub use supports::{choose_crops, choose_supports, SupportChoice, SupportChooser};
pub use trainer::{SelfTrainer, DB_FILE};

/// Makes candle's CPU kernels single-threaded unless `RAYON_NUM_THREADS` is already set.
///
/// At this model size one thread trains faster than two: 60 few-shot steps at 256² took
/// 22.8 s with `RAYON_NUM_THREADS=1` and 37.8 s with 2 on the 2-core machine (same run).
/// The self-trainer uses the second core itself (evaluation, pseudo-labelling).
/// Call it before candle first runs (the rayon pool is sized then).
pub fn single_threaded_kernels() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
}
