//! [`Motion`]: how the arm moves through a GOR — the stand-offs, heights, clearances and
//! phase durations of grasp, observe and release, and how long the tables are let
//! settle. Distances in metres, durations in simulated seconds.
//!
//! The defaults are the motions every stored dataset and run was made with; changing
//! one changes the GORs a seed gives.

use serde::{Deserialize, Serialize};

use crate::error::{EnvError, Result};

/// One settling of a table's objects ([`crate::physics::World::settle`]): step until each
/// moves slower than `speed` m/s (and 10 × `speed` rad/s), for at least `min_s` and at
/// most `max_s`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Settle {
    pub speed: f32,
    pub min_s: f32,
    pub max_s: f32,
}

/// The arm's motion through one GOR. Every phase moves the TCP with a smoothstep (grasp)
/// or linear (release) interpolation at the physics rate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    /// Stand-off of the pre-grasp pose along the approach axis. `0.10` by default.
    pub approach_distance: f32,
    /// Approach from the pre-grasp pose to the grasp pose. `0.35` s by default.
    pub approach_s: f32,
    /// Closing the fingers at the grasp pose. `0.3` s by default.
    pub close_s: f32,
    /// Straight-up lift after closing, metres. `0.15` by default.
    pub lift_height: f32,
    /// The lift. `0.45` s by default.
    pub lift_s: f32,
    /// Holding still at the top of the lift. `0.15` s by default.
    pub hold_s: f32,
    /// An object counts as held when, after the hold, it is between the fingers and this
    /// far above the N-table top. `0.08` by default.
    pub held_min_height: f32,
    /// Opening the hand after a grasp that holds nothing. `0.1` s by default.
    pub miss_open_s: f32,
    /// At the release pose the held object's lowest point is this far above the
    /// B-table top... `0.012` by default.
    pub release_object_clearance: f32,
    /// ...and the fingertips at least this far. `0.008` by default.
    pub release_tip_clearance: f32,
    /// Opening the fingers at the release pose. `0.15` s by default.
    pub release_open_s: f32,
    /// Retreat straight up after the release, metres. `0.12` by default.
    pub retreat_height: f32,
    /// The retreat. `0.15` s by default.
    pub retreat_s: f32,
    /// The N-table pile after each GOR, before its next UDO image. `(0.01, 0.05, 1.0)`.
    pub settle_n: Settle,
    /// The B-table after a release, before the MOA image. `(0.01, 0.2, 1.5)`.
    pub settle_b: Settle,
}

impl Default for Motion {
    fn default() -> Self {
        Motion {
            approach_distance: 0.10,
            approach_s: 0.35,
            close_s: 0.3,
            lift_height: 0.15,
            lift_s: 0.45,
            hold_s: 0.15,
            held_min_height: 0.08,
            miss_open_s: 0.1,
            release_object_clearance: 0.012,
            release_tip_clearance: 0.008,
            release_open_s: 0.15,
            retreat_height: 0.12,
            retreat_s: 0.15,
            settle_n: Settle { speed: 0.01, min_s: 0.05, max_s: 1.0 },
            settle_b: Settle { speed: 0.01, min_s: 0.2, max_s: 1.5 },
        }
    }
}

impl Motion {
    /// Whether these are the defaults (the config leaves `motion` out when it is).
    pub fn is_default(&self) -> bool {
        *self == Motion::default()
    }

    /// Checks every field, naming the first bad one: distances within (0, 0.5] m,
    /// durations within (0, 5] s, and each settle's `min_s <= max_s`.
    pub fn validate(&self) -> Result<()> {
        let distances = [
            ("approach_distance", self.approach_distance),
            ("lift_height", self.lift_height),
            ("held_min_height", self.held_min_height),
            ("release_object_clearance", self.release_object_clearance),
            ("release_tip_clearance", self.release_tip_clearance),
            ("retreat_height", self.retreat_height),
        ];
        for (f, v) in distances {
            if !(v.is_finite() && v > 0.0 && v <= 0.5) {
                return Err(EnvError::invalid(format!("config.motion.{f}"), v, "must be within (0, 0.5] m"));
            }
        }
        if self.held_min_height >= self.lift_height {
            return Err(EnvError::invalid("config.motion.held_min_height", self.held_min_height, "must be below lift_height (nothing would count as held)"));
        }
        let durations = [
            ("approach_s", self.approach_s),
            ("close_s", self.close_s),
            ("lift_s", self.lift_s),
            ("hold_s", self.hold_s),
            ("miss_open_s", self.miss_open_s),
            ("release_open_s", self.release_open_s),
            ("retreat_s", self.retreat_s),
        ];
        for (f, v) in durations {
            if !(v.is_finite() && v > 0.0 && v <= 5.0) {
                return Err(EnvError::invalid(format!("config.motion.{f}"), v, "must be within (0, 5] s"));
            }
        }
        for (f, s) in [("settle_n", self.settle_n), ("settle_b", self.settle_b)] {
            if !(s.speed.is_finite() && s.speed > 0.0) {
                return Err(EnvError::invalid(format!("config.motion.{f}.speed"), s.speed, "must be a positive speed in m/s"));
            }
            if !(s.min_s.is_finite() && s.max_s.is_finite() && 0.0 <= s.min_s && s.min_s <= s.max_s && s.max_s <= 10.0) {
                return Err(EnvError::invalid(
                    format!("config.motion.{f}"),
                    format!("min_s {} max_s {}", s.min_s, s.max_s),
                    "must satisfy 0 <= min_s <= max_s <= 10 s",
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_motions_name_the_field_and_value() {
        assert!(Motion::default().validate().is_ok() && Motion::default().is_default());
        let e = Motion { lift_s: 0.0, ..Default::default() }.validate().unwrap_err().to_string();
        assert!(e.contains("config.motion.lift_s") && e.contains('0'), "{e}");
        let e = Motion { approach_distance: f32::NAN, ..Default::default() }.validate().unwrap_err().to_string();
        assert!(e.contains("config.motion.approach_distance") && e.contains("NaN"), "{e}");
        let e = Motion { held_min_height: 0.2, ..Default::default() }.validate().unwrap_err().to_string();
        assert!(e.contains("held_min_height"), "{e}");
        let e = Motion { settle_b: Settle { speed: 0.01, min_s: 2.0, max_s: 1.0 }, ..Default::default() }.validate().unwrap_err().to_string();
        assert!(e.contains("config.motion.settle_b") && e.contains("min_s 2"), "{e}");
    }
}
