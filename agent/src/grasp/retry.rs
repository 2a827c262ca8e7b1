//! [`RetryRule`]: which of a fresh proposal's candidates to try after a miss.
//!
//! A grasp that misses usually leaves the pile as it was, so a policy asked
//! again proposes the same grasp first. The old rule took the proposal's next
//! candidate (`misses % len`), which for a learned policy is most often the same
//! object at another closing axis: a box wedged between its neighbours was tried
//! again and again at about 50 % an attempt. This rule moves on: it takes the
//! best candidate whose TCP is farther than `radius` (in the table's plane) from
//! every TCP that missed since the last success. When no candidate is that far,
//! it falls back to the old rule. The memory is cleared by a success, since the
//! pile has then changed.

use super::policy::GraspCandidate;

/// After a miss, try the best grasp away from the ones that missed.
#[derive(Clone, Debug, PartialEq)]
pub struct RetryRule {
    radius: f32,
    missed: Vec<[f32; 2]>,
}

impl Default for RetryRule {
    /// A 4 cm radius: about half the largest novel object, so a retry lands on
    /// a neighbour rather than on another side of the object that missed.
    fn default() -> Self {
        RetryRule::new(0.04)
    }
}

impl RetryRule {
    /// A rule that avoids TCPs within `radius` metres (in x, y) of a miss.
    /// `radius <= 0` (or NaN) gives the old rule: the `misses`-th candidate.
    pub fn new(radius: f32) -> Self {
        RetryRule { radius: if radius > 0.0 { radius } else { 0.0 }, missed: Vec::new() }
    }

    /// The avoidance radius in metres (0: the old rule).
    pub fn radius(&self) -> f32 {
        self.radius
    }

    /// Misses since the last success (a fresh pile takes a fresh rule).
    pub fn misses(&self) -> usize {
        self.missed.len()
    }

    /// The candidate to try from `candidates` (best first); `None` when empty.
    pub fn choose<'a>(&self, candidates: &'a [GraspCandidate]) -> Option<&'a GraspCandidate> {
        if candidates.is_empty() {
            return None;
        }
        let fallback = &candidates[self.missed.len() % candidates.len()];
        if self.missed.is_empty() || self.radius == 0.0 {
            return Some(fallback);
        }
        let r2 = self.radius * self.radius;
        let away = |c: &&GraspCandidate| {
            let [x, y, _] = c.action.position;
            self.missed.iter().all(|m| (x - m[0]).powi(2) + (y - m[1]).powi(2) > r2)
        };
        Some(candidates.iter().find(away).unwrap_or(fallback))
    }

    /// Records the outcome of trying `tried`.
    pub fn record(&mut self, tried: &GraspCandidate, success: bool) {
        if success {
            self.missed.clear();
        } else {
            let [x, y, _] = tried.action.position;
            self.missed.push([x, y]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use odip_env::GorAction;

    fn cand(x: f32, y: f32, score: f32) -> GraspCandidate {
        GraspCandidate { action: GorAction::top_down(x, y, 0.8, 0.0, 0.08), score }
    }

    #[test]
    fn first_try_takes_the_best_and_a_miss_moves_away() {
        let cands = vec![cand(0.0, 0.0, 0.9), cand(0.01, 0.0, 0.8), cand(0.1, 0.0, 0.7), cand(0.2, 0.0, 0.6)];
        let mut rule = RetryRule::default();
        let first = rule.choose(&cands).unwrap();
        assert_eq!(first, &cands[0]);
        rule.record(first, false);
        // the second candidate is 1 cm from the miss: skipped
        assert_eq!(rule.choose(&cands).unwrap(), &cands[2]);
        rule.record(&cands[2], false);
        assert_eq!(rule.choose(&cands).unwrap(), &cands[3]);
        assert_eq!(rule.misses(), 2);
        // a success forgets the misses
        rule.record(&cands[3], true);
        assert_eq!(rule.misses(), 0);
        assert_eq!(rule.choose(&cands).unwrap(), &cands[0]);
    }

    #[test]
    fn falls_back_to_the_next_candidate_when_all_are_near_a_miss() {
        let cands = vec![cand(0.0, 0.0, 0.9), cand(0.01, 0.0, 0.8), cand(0.0, 0.02, 0.7)];
        let mut rule = RetryRule::default();
        rule.record(&cands[0], false);
        assert_eq!(rule.choose(&cands).unwrap(), &cands[1]);
        rule.record(&cands[1], false);
        assert_eq!(rule.choose(&cands).unwrap(), &cands[2]);
        rule.record(&cands[2], false);
        // three misses, three candidates: wraps round
        assert_eq!(rule.choose(&cands).unwrap(), &cands[0]);
        assert!(rule.choose(&[]).is_none());
    }

    #[test]
    fn zero_radius_is_the_old_rule() {
        let cands = vec![cand(0.0, 0.0, 0.9), cand(0.01, 0.0, 0.8), cand(0.1, 0.0, 0.7)];
        let mut rule = RetryRule::new(0.0);
        for misses in 0..5 {
            let tried = rule.choose(&cands).unwrap().clone();
            assert_eq!(tried, cands[misses % 3]);
            rule.record(&tried, false);
        }
        assert_eq!(RetryRule::new(f32::NAN).radius(), 0.0);
    }
}
