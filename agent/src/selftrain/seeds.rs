//! The seeds of a run: every GOR, round, baseline and evaluation draws from a stream of
//! its own, `mix(&[preset seed, SALT, …its key])`, so that a resumed run draws exactly
//! what a fresh one would. The salts are here, in one place; changing one changes every
//! run's numbers.

/// A 64-bit mix of seed parts (splitmix64 on each), so that every GOR, round and test
/// set draws from its own stream and a resumed run draws exactly what a fresh one would.
pub fn mix(parts: &[u64]) -> u64 {
    let mut h: u64 = 0x9e37_79b9_7f4a_7c15;
    for &p in parts {
        let mut z = h ^ p.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        h = z ^ (z >> 31);
    }
    h
}

/// The salts of [`mix`]'s streams (the second part of every key).
pub mod salt {
    /// A GOR's pile and its grasp policy's reseed: `[seed, GOR, stage, category index, idx]`.
    pub const GOR: u64 = 0x60e;
    /// A baseline's training: `[seed, BASELINE, images, few-shot as 0/1]`.
    pub const BASELINE: u64 = 0xba5e;
    /// A round's pseudo-labelling supports: `[seed, PSEUDO, stage, known, variant]`.
    pub const PSEUDO: u64 = 0x5a;
    /// The MOA images' supports for the one-shot-relative cutoff: `[seed, CUTOFF, stage, known, variant]`.
    pub const CUTOFF: u64 = 0x0a5;
    /// A round's training: `[seed, TRAIN, stage, known, variant]`.
    pub const TRAIN: u64 = 0x7a;
    /// A round's evaluation supports, shared by its variants: `[seed, EVAL, stage, known]`.
    pub const EVAL: u64 = 0xe7a1;
    /// XORed into a round's training seed for its MOA steps.
    pub const MOA_STEPS: u64 = 0x30a;
}
