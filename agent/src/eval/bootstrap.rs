//! Bootstrap intervals over piles, for success rates measured on a few dense piles.
//!
//! `odip grasp-eval` reports first-attempt success as the mean over the categories of
//! each category's pooled rate. Its piles are few (4–8 a category), and one pile of
//! 20 objects moves a category's rate by several points, so two policies a point
//! apart may be level. [`bootstrap_mean_rate`] resamples the piles of each category
//! with replacement (a percentile interval), and [`bootstrap_difference`] resamples
//! the same piles for two policies run on the same seeds (a paired interval of their
//! difference): the question "is this policy ahead in the same run" with its noise.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{AgentError, Result};

/// Per group (category), per pile: `(successes, trials)`.
pub type PileCounts = Vec<Vec<(usize, usize)>>;

/// An estimate with a two-sided percentile interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    /// The statistic on the piles as measured.
    pub estimate: f64,
    pub lo: f64,
    pub hi: f64,
}

/// The mean over groups of each group's pooled rate (successes over trials of the
/// piles in `pick`, a group's pile indices; all piles when `None`). A group with no
/// trials counts as a rate of 0, as `grasp-eval`'s rows do.
pub fn mean_of_rates(counts: &PileCounts, pick: Option<&[Vec<usize>]>) -> f64 {
    if counts.is_empty() {
        return 0.0;
    }
    let rate = |g: usize| {
        let (s, n) = match pick {
            Some(p) => p[g].iter().fold((0, 0), |(s, n), &i| (s + counts[g][i].0, n + counts[g][i].1)),
            None => counts[g].iter().fold((0, 0), |(s, n), c| (s + c.0, n + c.1)),
        };
        if n == 0 {
            0.0
        } else {
            s as f64 / n as f64
        }
    };
    (0..counts.len()).map(rate).sum::<f64>() / counts.len() as f64
}

fn check(counts: &PileCounts, what: &str) -> Result<()> {
    for (g, piles) in counts.iter().enumerate() {
        if piles.is_empty() {
            return Err(AgentError::Data(format!("{what}: group {g} has no piles to resample")));
        }
        if let Some((i, c)) = piles.iter().enumerate().find(|(_, c)| c.0 > c.1) {
            return Err(AgentError::Data(format!("{what}: group {g}, pile {i} has {} successes of {} trials", c.0, c.1)));
        }
    }
    Ok(())
}

/// Resampled pile indices, each group's piles drawn with replacement.
fn draws(counts: &PileCounts, resamples: usize, seed: u64) -> impl Iterator<Item = Vec<Vec<usize>>> + '_ {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..resamples).map(move |_| counts.iter().map(|piles| (0..piles.len()).map(|_| rng.random_range(0..piles.len())).collect()).collect())
}

/// The `level` (e.g. 0.95) percentile interval of a sorted sample.
fn percentiles(mut v: Vec<f64>, estimate: f64, level: f64) -> Interval {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((q * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
    Interval { estimate, lo: at((1.0 - level) / 2.0), hi: at((1.0 + level) / 2.0) }
}

fn check_args(resamples: usize, level: f64) -> Result<()> {
    if resamples == 0 {
        return Err(AgentError::Data("bootstrap: 0 resamples".into()));
    }
    if !(level > 0.0 && level < 1.0) {
        return Err(AgentError::Data(format!("bootstrap: level {level} is not between 0 and 1")));
    }
    Ok(())
}

/// [`mean_of_rates`] with a `level` percentile interval from `resamples` draws of the
/// piles (seeded: the same inputs give the same interval).
pub fn bootstrap_mean_rate(counts: &PileCounts, resamples: usize, level: f64, seed: u64) -> Result<Interval> {
    check_args(resamples, level)?;
    check(counts, "bootstrap")?;
    let stats = draws(counts, resamples, seed).map(|p| mean_of_rates(counts, Some(&p))).collect();
    Ok(percentiles(stats, mean_of_rates(counts, None), level))
}

/// `mean_of_rates(a) − mean_of_rates(b)` for two policies run on the same piles, with a
/// paired interval: each draw takes the same piles for both.
pub fn bootstrap_difference(a: &PileCounts, b: &PileCounts, resamples: usize, level: f64, seed: u64) -> Result<Interval> {
    check_args(resamples, level)?;
    check(a, "bootstrap (first policy)")?;
    check(b, "bootstrap (second policy)")?;
    let shape = |c: &PileCounts| c.iter().map(Vec::len).collect::<Vec<_>>();
    if shape(a) != shape(b) {
        return Err(AgentError::Data(format!("bootstrap: paired piles differ, {:?} against {:?} piles a group", shape(a), shape(b))));
    }
    let stats = draws(a, resamples, seed).map(|p| mean_of_rates(a, Some(&p)) - mean_of_rates(b, Some(&p))).collect();
    Ok(percentiles(stats, mean_of_rates(a, None) - mean_of_rates(b, None), level))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn piles(rates: &[&[(usize, usize)]]) -> PileCounts {
        rates.iter().map(|g| g.to_vec()).collect()
    }

    #[test]
    fn mean_of_rates_pools_each_group_then_averages() {
        let c = piles(&[&[(9, 10), (1, 10)], &[(3, 4)]]);
        assert!((mean_of_rates(&c, None) - (0.5 + 0.75) / 2.0).abs() < 1e-12);
        // the second pile of the first group twice
        assert!((mean_of_rates(&c, Some(&[vec![1, 1], vec![0]])) - (0.1 + 0.75) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn the_interval_holds_the_estimate_and_is_seeded() {
        let c = piles(&[&[(18, 20), (15, 20), (20, 20), (12, 20)], &[(16, 18), (17, 19), (14, 20), (19, 20)]]);
        let i = bootstrap_mean_rate(&c, 2000, 0.95, 7).unwrap();
        assert!(i.lo < i.estimate && i.estimate < i.hi, "{i:?}");
        assert!(i.hi - i.lo > 0.02 && i.hi - i.lo < 0.3, "{i:?}");
        assert_eq!(bootstrap_mean_rate(&c, 2000, 0.95, 7).unwrap(), i);
        // a pile that always succeeds gives no spread
        let same = piles(&[&[(5, 5), (7, 7)]]);
        assert_eq!(bootstrap_mean_rate(&same, 100, 0.9, 1).unwrap(), Interval { estimate: 1.0, lo: 1.0, hi: 1.0 });
    }

    #[test]
    fn the_paired_difference_sees_a_lead_on_every_pile() {
        // a is 2 of 20 ahead on every pile of very different piles: unpaired intervals
        // overlap, the paired difference is 0.1 in every draw
        let a = piles(&[&[(20, 20), (10, 20), (16, 20)]]);
        let b = piles(&[&[(18, 20), (8, 20), (14, 20)]]);
        let ia = bootstrap_mean_rate(&a, 1000, 0.95, 3).unwrap();
        let ib = bootstrap_mean_rate(&b, 1000, 0.95, 3).unwrap();
        assert!(ib.hi > ia.lo, "{ia:?} {ib:?}");
        let d = bootstrap_difference(&a, &b, 1000, 0.95, 3).unwrap();
        assert!((d.estimate - 0.1).abs() < 1e-12 && (d.lo - 0.1).abs() < 1e-12 && (d.hi - 0.1).abs() < 1e-12, "{d:?}");
        // the same policy against itself: exactly level
        assert_eq!(bootstrap_difference(&a, &a, 100, 0.95, 3).unwrap(), Interval { estimate: 0.0, lo: 0.0, hi: 0.0 });
    }

    #[test]
    fn bad_inputs_are_named() {
        let a = piles(&[&[(1, 2)]]);
        let err = bootstrap_difference(&a, &piles(&[&[(1, 2), (1, 2)]]), 10, 0.95, 0).unwrap_err().to_string();
        assert!(err.contains("[1] against [2]"), "{err}");
        let err = bootstrap_mean_rate(&piles(&[&[(3, 2)]]), 10, 0.95, 0).unwrap_err().to_string();
        assert!(err.contains("3 successes of 2 trials"), "{err}");
        assert!(bootstrap_mean_rate(&piles(&[&[]]), 10, 0.95, 0).unwrap_err().to_string().contains("group 0 has no piles"));
        assert!(bootstrap_mean_rate(&a, 0, 0.95, 0).unwrap_err().to_string().contains("0 resamples"));
        assert!(bootstrap_mean_rate(&a, 10, 1.5, 0).unwrap_err().to_string().contains("level 1.5"));
        assert!(bootstrap_mean_rate(&a, 10, f64::NAN, 0).is_err());
    }
}
