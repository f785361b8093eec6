//! Interleaved rounds: every configuration of a comparison runs once per round, in an
//! order that alternates between rounds, and each ratio is the median of its per-round
//! ratios. Whatever the host does during one block of time then lands on both sides of
//! a ratio, or on one round of several, instead of on one side of the only one (pure).

use serde::Serialize;

use super::{ratio, Stats};

/// The order of `n` configurations in round `round`: forward in even rounds, backward in
/// odd ones, so that no configuration always runs right after the same one and the
/// mean position of each is the same.
pub fn order(round: usize, n: usize) -> Vec<usize> {
    if round.is_multiple_of(2) {
        (0..n).collect()
    } else {
        (0..n).rev().collect()
    }
}

/// The median of `values` (the mean of the middle two for an even count); NaN if empty.
fn median(values: &[f64]) -> f64 {
    let mut v: Vec<f64> = values.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// A figure measured in every round: its median, its spread, every round's value.
#[derive(Debug, Clone, Serialize)]
pub struct Spread {
    /// Median over the rounds kept (NaN, `null` in JSON, if none is).
    pub median: f64,
    /// Smallest round kept.
    pub min: f64,
    /// Largest round kept.
    pub max: f64,
    /// Every round's value, in the order run.
    pub rounds: Vec<f64>,
    /// The rounds (indices into `rounds`) left out of median, min and max: a ratio's
    /// round in which one of its two runs found the host in another state
    /// (`core_probe`). Empty for anything else.
    pub left_out: Vec<usize>,
}

impl Spread {
    /// The spread of `rounds`, all kept.
    pub fn of(rounds: Vec<f64>) -> Spread {
        Spread::leaving_out(rounds, Vec::new())
    }

    /// The spread of `rounds` without those in `left_out`.
    pub fn leaving_out(rounds: Vec<f64>, left_out: Vec<usize>) -> Spread {
        let kept: Vec<f64> =
            rounds.iter().enumerate().filter(|(i, _)| !left_out.contains(i)).map(|(_, &v)| v).collect();
        let (min, max) = match kept.is_empty() {
            true => (f64::NAN, f64::NAN),
            false => (
                kept.iter().copied().fold(f64::INFINITY, f64::min),
                kept.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            ),
        };
        Spread { median: median(&kept), min, max, rounds, left_out }
    }
}

/// One configuration in every round: the per-percentile median over the rounds, and
/// every round's figures.
#[derive(Debug, Clone, Serialize)]
pub struct Measured {
    /// Each percentile's median over the rounds (all of them: what the loop costs on
    /// this host, whatever state the host was in).
    pub median: Stats,
    /// Every round, in the order run.
    pub rounds: Vec<Stats>,
    /// Per round, the host's state during the run: the slower p50 [µs] of its probes
    /// right before and right after it (`core_probe`; empty without probes).
    pub host_p50_us: Vec<f64>,
    /// Per round, whether that run found the host in its usual state (all `true`
    /// without probes).
    pub usual_host: Vec<bool>,
}

impl Measured {
    /// The median of `rounds`, percentile by percentile (the count is each round's).
    pub fn of(rounds: Vec<Stats>) -> Measured {
        let m = |f: fn(&Stats) -> f64| median(&rounds.iter().map(f).collect::<Vec<_>>());
        let median = Stats {
            count: rounds.first().map_or(0, |s| s.count),
            min_us: m(|s| s.min_us),
            p50_us: m(|s| s.p50_us),
            p90_us: m(|s| s.p90_us),
            p99_us: m(|s| s.p99_us),
            p999_us: m(|s| s.p999_us),
            p9999_us: m(|s| s.p9999_us),
            max_us: m(|s| s.max_us),
        };
        let usual_host = vec![true; rounds.len()];
        Measured { median, rounds, host_p50_us: Vec::new(), usual_host }
    }

    /// The same, each round's run having found the host as `host_p50_us` says, and in
    /// its usual state when that is within [`super::core_probe::CHANGED`] of
    /// `usual_p50_us`.
    pub fn probed(rounds: Vec<Stats>, host_p50_us: Vec<f64>, usual_p50_us: f64) -> Measured {
        let usual_host = host_p50_us.iter().map(|&p| super::core_probe::usual(p, usual_p50_us)).collect();
        Measured { usual_host, host_p50_us, ..Measured::of(rounds) }
    }

    /// `self / other` at the percentile `at` picks, round by round; a round in which
    /// either run found the host in another state is kept but left out of the median.
    pub fn over(&self, other: &Measured, at: fn(&Stats) -> f64) -> Spread {
        let values = self.rounds.iter().zip(&other.rounds).map(|(a, b)| ratio(at(a), at(b))).collect();
        let both = self.usual_host.iter().zip(&other.usual_host);
        Spread::leaving_out(values, both.enumerate().filter(|(_, (a, b))| !(**a && **b)).map(|(i, _)| i).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(p50: f64) -> Stats {
        Stats {
            count: 10,
            min_us: p50 / 2.0,
            p50_us: p50,
            p90_us: 2.0 * p50,
            p99_us: 3.0 * p50,
            p999_us: 4.0 * p50,
            p9999_us: 5.0 * p50,
            max_us: 6.0 * p50,
        }
    }

    /// Every round runs every configuration once; the order alternates, so each
    /// configuration's mean position is the same and no pair is always adjacent the
    /// same way round.
    #[test]
    fn rounds_alternate_and_cover_every_configuration() {
        let n = 5;
        let rounds: Vec<Vec<usize>> = (0..4).map(|r| order(r, n)).collect();
        for r in &rounds {
            let mut sorted = r.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..n).collect::<Vec<_>>());
        }
        for c in 0..n {
            let mean: f64 = rounds.iter().map(|r| r.iter().position(|x| *x == c).unwrap() as f64).sum::<f64>() / 4.0;
            assert_eq!(mean, (n - 1) as f64 / 2.0, "configuration {c}");
        }
        assert_ne!(rounds[0], rounds[1]);
    }

    /// The spread is the median, min and max of the rounds, which it keeps.
    #[test]
    fn the_spread_is_the_median_and_range_of_the_rounds() {
        let s = Spread::of(vec![3.0, 1.0, 2.0, 10.0, 2.5]);
        assert_eq!((s.median, s.min, s.max), (2.5, 1.0, 10.0));
        assert_eq!(s.rounds, [3.0, 1.0, 2.0, 10.0, 2.5]);
        assert_eq!(Spread::of(vec![1.0, 3.0]).median, 2.0);
        assert!(Spread::of(vec![]).median.is_nan());
    }

    /// A round in which either run found the host in another state is left out of a
    /// ratio's median, min and max, and kept in its rounds; with none left, the ratio
    /// is NaN, not a median of nothing pretending to be one.
    #[test]
    fn a_ratio_leaves_out_the_rounds_that_found_the_host_elsewhere() {
        let rounds = |p50: [f64; 4]| p50.map(stats).to_vec();
        let a = Measured::probed(rounds([2.0, 2.2, 9.0, 2.4]), vec![0.1, 0.1, 0.5, 0.1], 0.1);
        let b = Measured::probed(rounds([1.0, 1.0, 1.0, 1.0]), vec![0.1, 0.2, 0.1, 0.11], 0.1);
        assert_eq!(a.usual_host, [true, true, false, true]);
        assert_eq!(b.usual_host, [true, false, true, true], "0.2 is over 1.5 x 0.1");
        let r = a.over(&b, |s| s.p50_us);
        assert_eq!(r.rounds, [2.0, 2.2, 9.0, 2.4]);
        assert_eq!(r.left_out, [1, 2]);
        assert_eq!((r.median, r.min, r.max), (2.2, 2.0, 2.4));
        let c = Measured::probed(rounds([1.0, 1.0, 1.0, 1.0]), vec![0.5, 0.5, 0.1, 0.5], 0.1);
        let none = a.over(&c, |s| s.p50_us);
        assert_eq!(none.left_out, [0, 1, 2, 3]);
        assert!(none.median.is_nan() && none.min.is_nan() && none.max.is_nan());
        assert_eq!(Measured::of(rounds([1.0; 4])).over(&b, |s| s.p50_us).left_out, [1]);
    }

    /// A ratio is the median of the per-round quotients, not the quotient of medians:
    /// one slow round of the numerator moves it less.
    #[test]
    fn a_ratio_is_the_median_of_the_rounds_quotients() {
        let a = Measured::of(vec![stats(2.0), stats(4.0), stats(30.0)]);
        let b = Measured::of(vec![stats(1.0), stats(2.0), stats(10.0)]);
        let r = a.over(&b, |s| s.p50_us);
        assert_eq!(r.rounds, [2.0, 2.0, 3.0]);
        assert_eq!(r.median, 2.0);
        assert_eq!(a.median.p50_us, 4.0);
        assert_eq!(a.median.max_us, 24.0, "each percentile's own median");
    }
}
