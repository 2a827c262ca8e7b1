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
//! * **Coarse grid** ([`bins`]): 4 tilt (of the approach from straight down,
//!   20° bins over the 80° envelope) × 12 closing-axis directions (15° bins
//!   over the half turn) = 48 bins, instead of the original 24 × 25 = 600: the
//!   cell's grasps are mostly near vertical, where the closing axis decides
//!   the outcome; our labels are a few thousand executed trials (600 bins
//!   would leave almost all of them empty), and the head stays small enough
//!   for the CPU.
//! * **Fine**: per point and bin, an xyz offset of the TCP from the point
//!   (world frame, in units of 2 cm), the azimuth of the tilt as
//!   `(cos φ, sin φ)`, the tilt's residual inside its bin, and the opening
//!   (÷ 8.5 cm).
//! * **Loss**: focal loss (α 0.25, γ 2) over every (point, bin) score,
//!   normalised by the number of positives; L1 on the fine outputs at the
//!   positives.
//! * **Labels** ([`train`]): physically executed trials in the cell, from
//!   `odip grasp-data`. A trial's grasp is assigned to the cloud points
//!   within 2.5 cm of its TCP, in the trial's bin: positive when the object
//!   was still held after the lift, a full-weight negative when not; the two
//!   bins beside it in closing-axis direction take the same label at half
//!   weight. Every other (point, bin) is a negative at weight 0.05 (nothing
//!   was seen to work there), points on the table a full-weight negative in
//!   every bin.
//! * **Decoding** ([`C2fPolicy`]): the head runs on the points above the table
//!   only (the backbone and the global feature see them all), the fine
//!   outputs are computed for the points of the top-scoring (point, bin)
//!   pairs only; those pairs are decoded best first, each checked against
//!   the cloud points in the swept gripper's box (the same check as the
//!   antipodal sampler, stopping at the first point in the way), with grasp NMS at 5° and 2 cm as they come, until
//!   64 are kept.
//! * **Fine stage** ([`quality`]): at each kept grasp's TCP, the 12
//!   closing-axis directions that clear the cloud are all scored by a small
//!   quality MLP over the heights of the cloud where the fingers go (along
//!   and across the closing axis, at and around each finger), and the best
//!   16 after NMS are returned, ranked by it. Why: the backbone's receptive
//!   field (≈ 3 cm) is smaller than the hand, and its score at a trial's
//!   grasp predicts the outcome no better than the TCP's height (AUC 0.69);
//!   the quality head reaches 0.91 on the same held-out trials. The head is
//!   trained on the executed trials and then on trials of its own proposals
//!   (four rounds, see `models/grasp/README.md`); the shipped checkpoint ranks
//!   by an ensemble of four such heads (the sigmoid of their mean logit):
//!   first-attempt success on dense test piles went from 58.5 % (coarse score
//!   only, 2 piles a category) to 75.9 % (one head) and 82.9 % (the ensemble; 4
//!   piles a category, the same first seeds); with the
//!   [`RetryRule`](super::RetryRule) after misses, 87.3 % on those piles, and
//!   −2.0 to +4.4 points against the old rule over four sets of piles, with
//!   0.01–0.09 fewer attempts per object.
//! * **Antipodal pairs** ([`C2fPolicy::analytic`]): the built-in `learned` policy
//!   also has the heads rank grasps of the antipodal sampler (each pair's first
//!   collision-free pose, from 150 seeds and the best 64 pairs), as Dex-Net ranks
//!   sampled grasps with a learned quality; `c2f` ranks the network's grasps alone.
//!   Why: the two fail in different places. The network's grasps miss most on boxes
//!   (66–81 % first-attempt success), where a pair finds a box's opposite rims; the
//!   sampler alone proposes nothing for standing cans and bottles (the overhead view
//!   does not see their sides) or objects against a wall, where the network's grasps
//!   work. With the same heads, the pairs raised first-attempt success by 0.4–4.7
//!   points on five sets of piles (boxes: 66 → 82 % at seed 0) and cut attempts per
//!   object from 1.14–1.19 to 1.10–1.15, for 1.23× the time a proposal
//!   (`c2f_timing`); on three validation sets it stayed 1.7–3.7 points behind the
//!   sampler alone, which clears about half as many piles.
//! * **Pairs first** ([`C2fPolicy::pair_bonus`]): the heads over-rate the network's
//!   grasps against the pairs (at the same head probability a pair held more often on
//!   first attempts: 93.3 against 87.9 % where both were on offer), so the pairs rank
//!   first, then the decoded grasps, each by the heads: +1.2 points on average over six
//!   sets of piles; ahead of the sampler on three of them, behind on three.
//! * **Inference on every core**: a proposal's independent work is spread over
//!   rayon's threads (`parallel::map_indexed`): each point's neighbours and
//!   normal, the EdgeConv kernel's blocks of points, the network's products (the `gemm`
//!   calls candle makes, on slices, each cut into one block per thread along its longer
//!   side: candle's own two-thread products ran the network slower than one thread), each antipodal seed and pair, each
//!   shortlisted grasp's turns and each grasp's quality features. The decoding with its
//!   grasp NMS stays sequential. A proposal is the same to the bit on any number of
//!   threads (tested); `odip run` keeps one thread, `grasp-eval` uses the machine's.
//! * **Checkpoint**: `models/grasp/c2f` (see its README for the commands that
//!   made it and what it measured), compiled in: [`C2fModel::shipped`].
pub mod bins;
mod kernel;
mod net;
mod policy;
pub mod quality;
pub mod train;

pub use net::{C2fConfig, C2fHidden, C2fModel, FINE, INDEX_K};
pub use policy::{C2fPolicy, ANALYTIC_PAIRS, ANALYTIC_SEEDS, PAIR_BONUS};
pub use train::{load_samples, save_samples, train_c2f, train_c2f_from, GraspSample, TrainGraspConfig, TrainGraspReport};
