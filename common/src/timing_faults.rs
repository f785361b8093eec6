//! Timing faults scripted into `supervisor sim`: ticks whose control or disturbance
//! sample does not reach the plant in time. `sim` hands them to the same
//! `plant_policy` the live plant uses, so a scripted miss holds, counts, enters and
//! leaves the safe state exactly as a real one does.

use std::ops::Range;

use crate::config::ConfigError;

/// A set of ticks, as half-open ranges (`--lose-controls 100..120,500`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TickSet {
    ranges: Vec<Range<u64>>,
}

impl TickSet {
    /// Whether tick `k` is in the set.
    #[inline]
    pub fn contains(&self, k: u64) -> bool {
        self.ranges.iter().any(|r| r.contains(&k))
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.ranges.is_empty()
    }

    /// Parses `K`, `A..B` (half-open) and `A..=B`, comma-separated; `field` names the flag
    /// in the error.
    pub fn parse(field: &str, text: &str) -> Result<TickSet, ConfigError> {
        let bad = || ConfigError {
            field: field.into(),
            value: text.into(),
            accepted: "ticks as K, A..B (A < B) or A..=B (A <= B), comma-separated".into(),
        };
        let mut ranges = Vec::new();
        for part in text.split(',').map(str::trim) {
            let num = |s: &str| s.trim().parse::<u64>().map_err(|_| bad());
            let r = if let Some((a, b)) = part.split_once("..=") {
                let (a, b) = (num(a)?, num(b)?);
                if a > b || b == u64::MAX {
                    return Err(bad());
                }
                a..b + 1
            } else if let Some((a, b)) = part.split_once("..") {
                let (a, b) = (num(a)?, num(b)?);
                if a >= b {
                    return Err(bad());
                }
                a..b
            } else {
                let k = num(part)?;
                k..k.checked_add(1).ok_or_else(bad)?
            };
            ranges.push(r);
        }
        Ok(TickSet { ranges })
    }
}

/// What `sim` loses, and the policy's miss limit.
#[derive(Debug, Clone, PartialEq)]
pub struct TimingFaults {
    /// Ticks whose `Control_k` misses its deadline.
    pub lost_controls: TickSet,
    /// Ticks whose `Disturbance_k` misses its deadline.
    pub lost_disturbances: TickSet,
    /// Consecutive control misses that enter the safe state (`--miss-limit`).
    pub miss_limit: u32,
    /// Control components beyond this (or non-finite) are rejected, as the live plant
    /// does (`--max-force`) [N].
    pub max_force: f64,
}

impl TimingFaults {
    /// No faults: every sample on time.
    pub fn none() -> Self {
        let live = crate::options::LiveOptions::default();
        TimingFaults {
            lost_controls: TickSet::default(),
            lost_disturbances: TickSet::default(),
            miss_limit: live.miss_limit,
            max_force: live.max_force,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_sets_parse_every_form_and_reject_the_rest() {
        let s = TickSet::parse("--lose-controls", "3, 10..12,20..=21").unwrap();
        let got: Vec<u64> = (0..30).filter(|&k| s.contains(k)).collect();
        assert_eq!(got, vec![3, 10, 11, 20, 21]);
        for bad in ["", "a", "5..5", "6..2", "3..=2", "1,,2", "-1", "18446744073709551615"] {
            let e = TickSet::parse("--lose-controls", bad).unwrap_err();
            assert_eq!(e.field, "--lose-controls", "{bad}");
        }
    }
}

/// Whether the control of tick `k` is lost at random with probability `p` (`--miss-rate`):
/// a counter-based draw, a pure function of `(seed, k)`, so a run is reproducible and
/// two runs with the same seed lose the same ticks.
#[inline]
pub fn lost_at_random(seed: u64, k: u64, p: f64) -> bool {
    if p <= 0.0 {
        return false;
    }
    // A stream apart from the disturbance's and the sensor's draws of the same seed.
    let z = crate::disturbance::splitmix64(seed ^ crate::disturbance::splitmix64(k ^ 0x6D69_7373_7261_7465));
    ((z >> 11) as f64 / (1u64 << 53) as f64) < p
}

#[cfg(test)]
mod random_tests {
    use super::lost_at_random;

    #[test]
    fn the_random_misses_have_their_rate_and_their_seed() {
        for p in [0.001, 0.01, 0.1, 0.5] {
            let n = 200_000u64;
            let lost = (0..n).filter(|&k| lost_at_random(3, k, p)).count() as f64;
            let sd = (n as f64 * p * (1.0 - p)).sqrt();
            assert!((lost - n as f64 * p).abs() < 5.0 * sd, "p = {p}: {lost} of {n}");
        }
        assert!((0..10_000).all(|k| !lost_at_random(3, k, 0.0)));
        assert!((0..10_000).all(|k| lost_at_random(3, k, 1.0)));
        let a: Vec<bool> = (0..1000).map(|k| lost_at_random(1, k, 0.3)).collect();
        assert_eq!(a, (0..1000).map(|k| lost_at_random(1, k, 0.3)).collect::<Vec<_>>());
        assert_ne!(a, (0..1000).map(|k| lost_at_random(2, k, 0.3)).collect::<Vec<_>>());
    }
}
