//! COCO evaluation in Rust, agreeing with pycocotools (checked by
//! `tests/python/test_coco_eval.py` to within 0.1 AP; in practice to 1e-12).
//!
//! Use [`evaluate_detections`] for the twelve COCO numbers plus a per-category table,
//! [`CocoEval`] for the raw precision/recall arrays, and the [`format`] types to read
//! and write `annotations.json` and results files. The `coco_eval` example is the CLI:
//! `cargo run --release -p odip-agent --example coco_eval -- GT.json DT.json`.
//! [`bootstrap`] gives intervals over piles for `odip grasp-eval`'s success rates.
pub mod bootstrap;
pub mod coco;
pub mod format;

pub use bootstrap::{bootstrap_difference, bootstrap_mean_rate, mean_of_rates, Interval, PileCounts};
pub use coco::{coco_iou, evaluate_detections, CategoryAp, CocoEval, CocoParams, CocoSummary};
pub use format::{load_detections, CocoAnnotation, CocoCategory, CocoDataset, CocoDetection, CocoImage};
