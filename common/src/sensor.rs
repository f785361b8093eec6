//! What the controller reads of the state (not in the paper; ideal by default): encoder
//! quantisation of `q`, white Gaussian noise on `q` and on the measured acceleration `q''`
//! (which IV.C feeds back). The noise is counter-based, a pure function of
//! `(seed, tick, channel)`, so `sim` and the live controller read the same values without
//! sharing generator state. The physics (plant, disturbance, trace, V) always uses the
//! true state; only the law sees the reading.

use serde::{Deserialize, Serialize};

use crate::control::Measurement;
use crate::disturbance::splitmix64;
use crate::model::V3;
use crate::observer::Observer;

/// The sensor model of a run.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Sensor {
    /// Encoder resolution of `q` [m, rad per count] (0: continuous).
    pub resolution: f64,
    /// Standard deviation of the noise on `q` [m, rad].
    pub noise_q: f64,
    /// Standard deviation of the noise on `q''` [m/s², rad/s²].
    pub noise_ddq: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Sensor {
    /// Whether the reading is the state itself.
    pub fn is_ideal(&self) -> bool {
        self.resolution == 0.0 && self.noise_q == 0.0 && self.noise_ddq == 0.0
    }

    /// The reading of `x` at tick `k`: `q` quantised to the resolution (round to the
    /// nearest count) plus noise, `q'` as is, `q''` plus noise.
    #[inline]
    pub fn read(&self, k: u64, x: &Measurement) -> Measurement {
        if self.is_ideal() {
            return *x;
        }
        let mut q = x.q;
        if self.resolution > 0.0 {
            q = q.map(|v| (v / self.resolution).round() * self.resolution);
        }
        let noise = |channel: u64| V3::from(std::array::from_fn(|i| gaussian(self.seed, k, channel + i as u64)));
        if self.noise_q > 0.0 {
            q += self.noise_q * noise(0);
        }
        let mut ddq = x.ddq;
        if self.noise_ddq > 0.0 {
            ddq += self.noise_ddq * noise(3);
        }
        Measurement { q, dq: x.dq, ddq }
    }
}

/// What a controller process reads each tick: the sensor's reading of the state, and,
/// in position-only mode, the observer's estimate of `q'` and `q''` from its `q`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reader {
    sensor: Sensor,
    observer: Option<Observer>,
}

impl Reader {
    /// A reader for `sensor`, with `observer` when only `q` is measured.
    pub fn new(sensor: Sensor, observer: Option<Observer>) -> Reader {
        Reader { sensor, observer }
    }

    /// What the law is given at tick `k` of the true state `x`.
    #[inline]
    pub fn read(&mut self, k: u64, x: &Measurement) -> Measurement {
        let reading = self.sensor.read(k, x);
        match self.observer.as_mut() {
            None => reading,
            Some(o) => o.update(k, &reading.q),
        }
    }
}

/// A standard normal sample for `(seed, tick, channel)` (Box–Muller on two uniforms).
#[inline]
fn gaussian(seed: u64, tick: u64, channel: u64) -> f64 {
    let a = splitmix64(seed ^ splitmix64(tick ^ splitmix64(channel)));
    let b = splitmix64(a);
    // 53 bits each; u1 in (0, 1] so that ln(u1) is finite.
    let u1 = ((a >> 11) + 1) as f64 / (1u64 << 53) as f64;
    let u2 = (b >> 11) as f64 / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn x() -> Measurement {
        Measurement {
            q: V3::new(0.123_456_7, -0.012_345, 0.5),
            dq: V3::new(1.0, 2.0, 3.0),
            ddq: V3::new(-4.0, 5.0, 6.0),
        }
    }

    #[test]
    fn the_ideal_sensor_reads_the_state_bit_for_bit() {
        let s = Sensor::default();
        assert!(s.is_ideal());
        assert_eq!(s.read(7, &x()), x());
    }

    #[test]
    fn quantisation_rounds_to_the_nearest_count() {
        let s = Sensor { resolution: 1e-3, ..Default::default() };
        let r = s.read(0, &x());
        for i in 0..3 {
            assert!((r.q[i] - x().q[i]).abs() <= 0.5e-3 + 1e-15);
            let counts = r.q[i] / 1e-3;
            assert!((counts - counts.round()).abs() < 1e-9, "{counts}");
        }
        assert_eq!((r.dq, r.ddq), (x().dq, x().ddq));
    }

    /// Zero mean, the given deviation, uncorrelated between channels and ticks,
    /// reproducible from the seed.
    #[test]
    fn the_noise_is_white_gaussian_and_seeded() {
        let s = Sensor { noise_q: 2e-3, noise_ddq: 0.5, seed: 9, ..Default::default() };
        let n = 200_000;
        let (mut sum, mut sq, mut cross, mut lag) = ([0.0; 2], [0.0; 2], 0.0, 0.0);
        let mut prev = 0.0;
        for k in 0..n {
            let r = s.read(k, &x());
            let (eq, ea) = ((r.q[0] - x().q[0]) / 2e-3, (r.ddq[0] - x().ddq[0]) / 0.5);
            for (j, e) in [eq, ea].into_iter().enumerate() {
                sum[j] += e;
                sq[j] += e * e;
            }
            cross += eq * ea;
            lag += eq * prev;
            prev = eq;
        }
        let n = n as f64;
        for j in 0..2 {
            assert!((sum[j] / n).abs() < 0.01, "mean {}", sum[j] / n);
            assert!((sq[j] / n - 1.0).abs() < 0.02, "variance {}", sq[j] / n);
        }
        assert!((cross / n).abs() < 0.01 && (lag / n).abs() < 0.01, "correlated: {} {}", cross / n, lag / n);
        assert_eq!(s.read(123, &x()), s.read(123, &x()));
        assert_ne!(s.read(123, &x()), Sensor { seed: 10, ..s }.read(123, &x()));
    }
}
