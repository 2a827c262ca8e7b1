//! The learned coarse-to-fine grasp detector (C2F, after the paper's), CPU-sized.
//!
//! # Design, and why
//!
//! * **Input**: the observation's 2,048-point world-frame cloud, each point
//!   with its position (×10, so the tray spans about ±1.7) and its PCA normal
//!   ([`CloudIndex`](super::CloudIndex)); the kNN graph (k = 12 within 3 cm, shared with the normals) is built once
//!   per cloud outside the tensor graph.
//! * **Backbone** (EdgeConv, DGCNN-like, [`C2fConfig`]): two EdgeConv layers
//!   (`[f_i, f_j − f_i]` → 2-layer MLP → max over the k neighbours), a
//!   point-wise layer, a global max feature, and a per-point head MLP.
//!   No normalisation layers (batches are 1–4 clouds).
//! * **Coarse grid** ([`bins`]): 4 pitch (tilt from straight down, 20° bins
//!   over the 80° envelope) × 12 yaw (30° bins) = 48 approach bins, instead
//!   of the original 24 × 25 = 600: the cell's grasps are mostly near
//!   vertical, our labels are a few thousand executed trials (600 bins
//!   would leave almost all of them empty), and the head stays small
//!   enough for the CPU.
//! * **Fine**: per point and bin, an xyz offset of the TCP from the point
//!   (world frame, in units of 2 cm), the roll about the approach as
//!   `(cos 2r, sin 2r)` (the gripper is symmetric under a half turn), and
//!   the opening (÷ 8.5 cm). No pitch/yaw residuals: bin centres are used.
//! * **Loss**: focal loss (α 0.25, γ 2) over every (point, bin) score,
//!   normalised by the number of positives; L1 on offset, roll and width at
//!   the positives.
//! * **Labels** ([`train`]): physically executed trials in the cell, from
//!   `odip grasp-data`. A trial's grasp is assigned to the cloud points
//!   within 2.5 cm of its TCP, in the trial's bin: positive when the object
//!   was still held after the lift, a full-weight negative when not; every
//!   other (point, bin) is a negative at weight 0.05 (nothing was seen to
//!   work there), points on the table a full-weight negative in every bin.
//! * **Decoding** ([`C2fPolicy`]): the top-scoring (point, bin) pairs, decoded
//!   and checked against the cloud with the swept gripper (the same check as
//!   the antipodal sampler), then grasp NMS at 5° and 2 cm.
pub mod bins;
mod net;
mod policy;
pub mod train;

pub use net::{C2fConfig, C2fModel};
pub use policy::C2fPolicy;
pub use train::{load_samples, save_samples, train_c2f, GraspSample, TrainGraspConfig, TrainGraspReport};
