//! The experiment: CLI flags over a TOML file over the paper's defaults, validated in one
//! place before anything starts. Every process receives the resolved [`Experiment`], so
//! all three agree on it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::control::baseline::Baseline;
use crate::control::multi_input::{GainPreset, Gains, Leakage, MultiInput};
use crate::observer::{MeasurementMode, Observer};
use crate::sensor::{Reader, Sensor};

/// Longest `--delay-ticks`.
pub const MAX_DELAY_TICKS: u64 = 100_000;

/// σ of `--leakage` when not given.
pub const DEFAULT_SIGMA: f64 = 0.01;

/// The position-only observer's bandwidth is at most this many radians per tick.
pub const OBSERVER_MAX_BANDWIDTH_TICKS: f64 = 10.0;

/// A value-enum's kebab-case name, for messages.
pub(crate) fn report_kebab<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_value(v).ok().and_then(|j| j.as_str().map(str::to_owned)).unwrap_or_default()
}
use crate::control::robust::Robust;
use crate::control::single_input::{SingleGains, SingleInput, N_SINGLE};
use crate::control::{Law, LawKind, MAX_ESTIMATES};
use crate::disturbance::{Disturbance, Profile};
use crate::integrate::PlantState;
use crate::model::{Params, Physical, N_PARAMS, V3};
use crate::trajectory::Trajectory;

/// How the initial estimate `â(0)` is given.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum EstimateSpec {
    /// A fraction of the truth: `â(0) = f a`.
    Fraction(f64),
    /// Explicit values (10 for the multi-input laws, `[h, α1..α5]` for IV.C).
    Explicit(Vec<f64>),
}

impl std::str::FromStr for EstimateSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        let parse = |p: &str| p.parse::<f64>().map_err(|_| format!("`{p}` is not a number"));
        if parts.len() == 1 {
            Ok(EstimateSpec::Fraction(parse(parts[0])?))
        } else {
            Ok(EstimateSpec::Explicit(parts.into_iter().map(parse).collect::<Result<_, _>>()?))
        }
    }
}

/// Whether the law adapts its estimates (`--adaptation`): `off` freezes them where
/// they are, as the safe state does (not in the paper: a way to watch a tuned law
/// without learning, or to stop learning once the estimates are good).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Adaptation {
    /// The paper's update laws (eqs 8, 15, 26).
    #[default]
    On,
    /// The estimates stay as they are.
    Off,
}

/// Where the machine starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Start {
    /// At rest at the origin (the paper's runs).
    Rest,
    /// On the desired trajectory: `q(0) = q_d(0)`, `q'(0) = q_d'(0)`.
    OnTrajectory,
}

/// The experiment flags every run shares (`supervisor sim` and the live `supervisor`),
/// and the keys of the TOML file (same names, `_` for `-`). Every field is optional:
/// CLI over TOML over defaults.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct ExperimentArgs {
    /// Control law [default: robust, which is IV.A exactly when D = 0]
    #[arg(long, value_enum)]
    pub controller: Option<LawKind>,
    /// Disturbance bound D ≥ 0 [N] (0 = no disturbance) [default: 0]
    #[arg(long, value_name = "D", allow_negative_numbers = true)]
    pub disturbance: Option<f64>,
    /// Disturbance profile [default: smooth]
    #[arg(long, value_enum)]
    pub profile: Option<Profile>,
    /// Seed of the random disturbance profile [default: 1]
    #[arg(long)]
    pub seed: Option<u64>,
    /// Duration of the run [s] [default: 10]
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Control rate [Hz] [default: 1000]
    #[arg(long, value_name = "HZ", allow_negative_numbers = true)]
    pub rate: Option<f64>,
    /// RK4 steps per control period [default: 1]
    #[arg(long)]
    pub substeps: Option<u32>,
    /// Initial estimate: a fraction of the truth (0.5) or explicit comma-separated values
    /// (10 for multi-input/robust, the fixed model of computed-torque; h,α1..α5 for
    /// single-input; pd has none) [default: 0.5]
    #[arg(long, value_name = "F|V1,V2,..", allow_negative_numbers = true)]
    pub initial_estimate: Option<EstimateSpec>,
    /// Initial state [default: rest]
    #[arg(long, value_enum)]
    pub start: Option<Start>,
    /// Desired trajectory [default: paper; sin-squared for single-input]
    #[arg(long, value_enum)]
    pub trajectory: Option<Trajectory>,
    /// λ of the sliding surface [default: 50; 20 for single-input]
    #[arg(long, allow_negative_numbers = true)]
    pub lambda: Option<f64>,
    /// Gain set: `paper` (the paper's λ, K_d, Γ) or `excitation` (from the initial
    /// estimate and the trajectory only: K_d = 20 Ĥ₀, Γ_i = 1 / M_ii with
    /// M = mean(Yᵀ K_d⁻¹ Y) along q_d; not for pd, which has no estimate;
    /// docs/MODEL-NOTES.md); `--kd` and `--gamma` override its entries [default: paper]
    #[arg(long, value_enum)]
    pub gains: Option<GainPreset>,
    /// Diagonal of K_d: one value (k_d I) or three [default: 20, or the preset's]
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub kd: Option<Vec<f64>>,
    /// Adaptation gains: the 10 diagonal entries of Γ (multi-input, robust) or the one γ
    /// (single-input); unused by pd and computed-torque [default: 10,2,4,5,5,2,9,7,10,11;
    /// 1000 for single-input]
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub gamma: Option<Vec<f64>>,
    /// Boundary layer φ ≥ 0 of the robust law [default: D / min k_d]
    #[arg(long, allow_negative_numbers = true)]
    pub phi: Option<f64>,
    /// Sliding gain k of the single-input law [default: 5000]
    #[arg(long, allow_negative_numbers = true)]
    pub k: Option<f64>,
    /// Cubic belt hardening η ≥ 0 of the belt profile [1/m²] [default: 100]
    #[arg(long, allow_negative_numbers = true)]
    pub belt_hardening: Option<f64>,
    /// Not in the paper: leakage of the adaptation toward the initial estimate a₀:
    /// `sigma` (σ-modification, `â̇ = −Γ(Yᵀe + σ(â − a₀))`) or `e` (e-modification, `σ‖e‖`
    /// instead of σ) against parameter drift under a disturbance (multi-input, robust)
    /// [default: none]
    #[arg(long, value_enum)]
    pub leakage: Option<Leakage>,
    /// σ ≥ 0 of `--leakage` [default: 0.01]
    #[arg(long, allow_negative_numbers = true)]
    pub sigma: Option<f64>,
    /// Not in the paper: keep the physically non-negative estimates (damping and
    /// stiffness sums) ≥ 0 and the masses and inertia (a9, a1, a10) ≥ a tenth of their
    /// initial estimate, by projection (multi-input, robust) [default: off]
    #[arg(long, num_args = 0..=1, default_missing_value = "true")]
    pub projection: Option<bool>,
    /// Not in the paper: encoder resolution of q the controller reads [m, rad per
    /// count; 0: continuous] [default: 0]
    #[arg(long, allow_negative_numbers = true)]
    pub encoder_resolution: Option<f64>,
    /// Not in the paper: white Gaussian noise (standard deviation) on the q the
    /// controller reads [m, rad], seeded by --seed [default: 0]
    #[arg(long, allow_negative_numbers = true)]
    pub noise_q: Option<f64>,
    /// Not in the paper: white Gaussian noise (standard deviation) on the measured
    /// acceleration q'' (IV.C feeds it back) [m/s², rad/s²] [default: 0]
    #[arg(long, allow_negative_numbers = true)]
    pub noise_ddq: Option<f64>,
    /// Not in the paper: what the controller measures; `position` gives it q alone and
    /// a high-gain observer estimates q' (and q'' for single-input) [default: full]
    #[arg(long, value_enum)]
    pub measurement: Option<MeasurementMode>,
    /// Bandwidth ω of the position-only observer: every pole at −ω [rad/s]
    /// [default: 1000, or one radian per tick below 1 kHz]
    #[arg(long, value_name = "RAD_PER_S", allow_negative_numbers = true)]
    pub observer_bandwidth: Option<f64>,
    /// Timing fault of `sim` and `sweep` (not live): the control computed from x_k is
    /// applied from tick k + N (zero force before) [default: 0]
    #[arg(long, value_name = "N")]
    pub delay_ticks: Option<u64>,
    /// Timing fault of `sim` and `sweep` (not live): each control is lost with this
    /// probability, seeded by --seed; the plant policy holds it as a live miss
    /// [default: 0]
    #[arg(long, value_name = "P", allow_negative_numbers = true)]
    pub miss_rate: Option<f64>,
    /// Not in the paper: `off` freezes the estimates (multi-input, robust,
    /// single-input) [default: on]
    #[arg(long, value_enum)]
    pub adaptation: Option<Adaptation>,
    /// The plant (Table I and geometry overrides); TOML only, as a `[plant]` table.
    #[arg(skip)]
    pub plant: Option<Physical>,
}

/// A field that failed validation: one line naming the field, the value and what is
/// accepted.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// The flag / TOML key.
    pub field: String,
    /// The offending value as given.
    pub value: String,
    /// What would have been accepted.
    pub accepted: String,
}

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "invalid {} = {}: expected {}", self.field, self.value, self.accepted)
    }
}

impl std::error::Error for ConfigError {}

pub(crate) fn bad(field: &str, value: impl std::fmt::Display, accepted: &str) -> ConfigError {
    ConfigError { field: field.to_owned(), value: value.to_string(), accepted: accepted.to_owned() }
}

/// The most ticks a run may have: `sim` with a trace writes some 2e5 ticks/s here, so
/// 1e10 is about half a day; a realtime run of as many ticks at 1 kHz lasts 116 days,
/// and the live loop refuses more than [`MAX_LIVE_SECONDS`] on its own.
pub const MAX_TICKS: f64 = 1e10;

/// The longest realtime live run [s]: a day.
pub const MAX_LIVE_SECONDS: f64 = 86_400.0;

/// A fully resolved and validated experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Experiment {
    /// The law.
    pub controller: LawKind,
    /// `D ≥ 0`.
    pub disturbance: f64,
    /// The disturbance profile.
    pub profile: Profile,
    /// Seed of the random profile.
    pub seed: u64,
    /// Duration [s].
    pub duration: f64,
    /// Control rate [Hz].
    pub rate: f64,
    /// RK4 steps per period.
    pub substeps: u32,
    /// `â(0)`, resolved to values.
    pub initial_estimate: Vec<f64>,
    /// Initial state.
    pub start: Start,
    /// `q_d(t)`.
    pub trajectory: Trajectory,
    /// `λ`.
    pub lambda: f64,
    /// The gain set `kd` and `gamma` were taken from (before `--kd`, `--gamma`).
    pub gains: GainPreset,
    /// Diagonal of `K_d` (multi-input laws).
    pub kd: [f64; 3],
    /// Diagonal of `Γ` (multi-input laws) or `[γ]` (IV.C).
    pub gamma: Vec<f64>,
    /// Boundary layer `φ` (robust law).
    pub phi: f64,
    /// `k` (IV.C).
    pub k: f64,
    /// Belt hardening `η` of the belt profile.
    pub belt_hardening: f64,
    /// Parameter projection onto the physical box (`multi_input::projection_floor`).
    pub projection: bool,
    /// What the controller reads of the state (`sensor.rs`); the seed is `seed`.
    pub sensor: Sensor,
    /// Full state or position only (`observer.rs`).
    pub measurement: MeasurementMode,
    /// The position-only observer's bandwidth ω [rad/s].
    pub observer_bandwidth: f64,
    /// `sim` only: ticks between computing a control and applying it.
    pub delay_ticks: u64,
    /// `sim` only: probability that a control is lost.
    pub miss_rate: f64,
    /// Leakage toward the initial estimate.
    pub leakage: Leakage,
    /// Its σ.
    pub sigma: f64,
    /// Whether the estimates adapt.
    pub adaptation: Adaptation,
    /// The plant.
    pub plant: Physical,
}

/// Reads a TOML experiment file (the same keys as the flags).
pub fn read_toml(path: &Path) -> Result<ExperimentArgs, ConfigError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| bad("--config", path.display(), &format!("a readable TOML file ({e})")))?;
    toml::from_str(&text).map_err(|e| {
        let msg = e.message().replace('\n', " ");
        let at =
            e.span().map(|s| format!(" at line {}", text[..s.start].matches('\n').count() + 1)).unwrap_or_default();
        bad("--config", path.display(), &format!("valid experiment TOML ({msg}{at})"))
    })
}

fn finite(field: &str, v: f64, ok: bool, accepted: &str) -> Result<f64, ConfigError> {
    if v.is_finite() && ok {
        Ok(v)
    } else {
        Err(bad(field, v, accepted))
    }
}

fn positive(field: &str, v: f64) -> Result<f64, ConfigError> {
    finite(field, v, v > 0.0, "a finite number > 0")
}

fn non_negative(field: &str, v: f64) -> Result<f64, ConfigError> {
    finite(field, v, v >= 0.0, "a finite number ≥ 0")
}

pub(crate) fn list(values: &[f64]) -> String {
    values.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",")
}

fn validate_plant(p: &Physical) -> Result<(), ConfigError> {
    for (name, v) in [
        ("plant.length", p.length),
        ("plant.big_m", p.big_m),
        ("plant.m_a", p.m_a),
        ("plant.k1", p.k1),
        ("plant.k2", p.k2),
    ] {
        positive(name, v)?;
    }
    for (name, v) in [("plant.m", p.m), ("plant.c", p.c), ("plant.c1", p.c1), ("plant.c2", p.c2)] {
        non_negative(name, v)?;
    }
    if p.c1 + p.c2 <= 0.0 {
        return Err(bad("plant.c1 + plant.c2", p.c1 + p.c2, "> 0 (the belts must be damped)"));
    }
    let range = match p.l_a_from {
        crate::model::LaFrom::EndA => (0.0, p.length),
        crate::model::LaFrom::Center => (-0.5 * p.length, 0.5 * p.length),
    };
    finite("plant.l_a", p.l_a, p.l_a >= range.0 && p.l_a <= range.1, "a position on the beam")?;
    for (name, v) in [("plant.l1", p.l1), ("plant.l2", p.l2), ("plant.i_cm", p.i_cm)] {
        if let Some(v) = v {
            positive(name, v)?;
        }
    }
    Ok(())
}

impl ExperimentArgs {
    /// `self` over `lower`, field by field.
    pub fn or(self, lower: ExperimentArgs) -> ExperimentArgs {
        ExperimentArgs {
            controller: self.controller.or(lower.controller),
            disturbance: self.disturbance.or(lower.disturbance),
            profile: self.profile.or(lower.profile),
            seed: self.seed.or(lower.seed),
            duration: self.duration.or(lower.duration),
            rate: self.rate.or(lower.rate),
            substeps: self.substeps.or(lower.substeps),
            initial_estimate: self.initial_estimate.or(lower.initial_estimate),
            start: self.start.or(lower.start),
            trajectory: self.trajectory.or(lower.trajectory),
            lambda: self.lambda.or(lower.lambda),
            gains: self.gains.or(lower.gains),
            kd: self.kd.or(lower.kd),
            gamma: self.gamma.or(lower.gamma),
            phi: self.phi.or(lower.phi),
            k: self.k.or(lower.k),
            belt_hardening: self.belt_hardening.or(lower.belt_hardening),
            projection: self.projection.or(lower.projection),
            encoder_resolution: self.encoder_resolution.or(lower.encoder_resolution),
            noise_q: self.noise_q.or(lower.noise_q),
            noise_ddq: self.noise_ddq.or(lower.noise_ddq),
            measurement: self.measurement.or(lower.measurement),
            observer_bandwidth: self.observer_bandwidth.or(lower.observer_bandwidth),
            delay_ticks: self.delay_ticks.or(lower.delay_ticks),
            miss_rate: self.miss_rate.or(lower.miss_rate),
            leakage: self.leakage.or(lower.leakage),
            sigma: self.sigma.or(lower.sigma),
            adaptation: self.adaptation.or(lower.adaptation),
            plant: self.plant.or(lower.plant),
        }
    }

    /// Merges these flags over the TOML file `config` (if any) and the defaults, and
    /// validates the result.
    pub fn resolve_with_file(self, config: Option<&Path>) -> Result<Experiment, ConfigError> {
        let file = match config {
            Some(p) => read_toml(p)?,
            None => ExperimentArgs::default(),
        };
        self.or(file).resolve()
    }

    /// Fills defaults and validates.
    pub fn resolve(self) -> Result<Experiment, ConfigError> {
        let controller = self.controller.unwrap_or(LawKind::Robust);
        let single = controller == LawKind::SingleInput;
        let disturbance = non_negative("--disturbance", self.disturbance.unwrap_or(0.0))?;
        let (duration, rate, substeps) = self.timing()?;
        let lambda = positive("--lambda", self.lambda.unwrap_or(if single { 20.0 } else { 50.0 }))?;
        let gains = self.gains.unwrap_or(GainPreset::Paper);
        let trajectory = self.trajectory.unwrap_or(if single { Trajectory::SinSquared } else { Trajectory::Paper });
        let plant = self.plant.unwrap_or_default();
        validate_plant(&plant)?;
        let initial_estimate = self.initial_estimate_of(controller, &plant)?;
        let (kd, gamma) = self.kd_and_gamma(controller, gains, trajectory, &initial_estimate)?;
        let kd_min = kd.iter().cloned().fold(f64::INFINITY, f64::min);
        let phi = non_negative("--phi", self.phi.unwrap_or(disturbance / kd_min))?;
        let k = positive("--k", self.k.unwrap_or(SingleGains::DEFAULT.k))?;
        let belt_hardening = non_negative("--belt-hardening", self.belt_hardening.unwrap_or(100.0))?;
        let (projection, leakage, sigma, adaptation) = self.adaptation_of(controller)?;
        let seed = self.seed.unwrap_or(1);
        let sensor = Sensor {
            resolution: non_negative("--encoder-resolution", self.encoder_resolution.unwrap_or(0.0))?,
            noise_q: non_negative("--noise-q", self.noise_q.unwrap_or(0.0))?,
            noise_ddq: non_negative("--noise-ddq", self.noise_ddq.unwrap_or(0.0))?,
            seed,
        };
        let (measurement, observer_bandwidth) = self.measurement_of(rate, &sensor)?;
        let delay_ticks = self.delay_ticks.unwrap_or(0);
        if delay_ticks > MAX_DELAY_TICKS {
            return Err(bad("--delay-ticks", delay_ticks, &format!("an integer in 0..={MAX_DELAY_TICKS}")));
        }
        let miss_rate = self.miss_rate.unwrap_or(0.0);
        finite("--miss-rate", miss_rate, (0.0..=1.0).contains(&miss_rate), "a probability in [0, 1]")?;
        Ok(Experiment {
            controller,
            disturbance,
            profile: self.profile.unwrap_or(Profile::Smooth),
            seed,
            duration,
            rate,
            substeps,
            initial_estimate,
            start: self.start.unwrap_or(Start::Rest),
            trajectory,
            lambda,
            gains,
            kd,
            gamma,
            phi,
            k,
            belt_hardening,
            projection,
            sensor,
            measurement,
            observer_bandwidth,
            delay_ticks,
            miss_rate,
            leakage,
            sigma,
            adaptation,
            plant,
        })
    }

    /// Duration [s], rate [Hz] and RK4 substeps, validated together (the run's ticks).
    fn timing(&self) -> Result<(f64, f64, u32), ConfigError> {
        let duration = positive("--duration", self.duration.unwrap_or(10.0))?;
        let rate = self.rate.unwrap_or(1000.0);
        finite("--rate", rate, rate > 0.0 && rate <= 1e6, "a finite number in (0, 1e6] Hz")?;
        if (duration * rate).round() < 1.0 {
            return Err(bad("--duration", duration, "at least one control period (duration × rate ≥ 1)"));
        }
        if duration * rate > MAX_TICKS {
            return Err(bad(
                "--duration",
                duration,
                &format!("at most {MAX_TICKS:e} ticks at --rate {rate} (duration × rate): more would run for days"),
            ));
        }
        let substeps = self.substeps.unwrap_or(1);
        if !(1..=10_000).contains(&substeps) {
            return Err(bad("--substeps", substeps, "an integer in 1..=10000"));
        }
        Ok((duration, rate, substeps))
    }

    /// K_d (three entries) and Γ (ten, or one γ for single-input): the preset's, with
    /// `--kd` / `--gamma` over them, positive definite. The preset sees the initial
    /// estimate, never the plant.
    fn kd_and_gamma(
        &self,
        controller: LawKind,
        gains: GainPreset,
        trajectory: Trajectory,
        initial_estimate: &[f64],
    ) -> Result<([f64; 3], Vec<f64>), ConfigError> {
        let single = controller == LawKind::SingleInput;
        let preset = match gains {
            GainPreset::Paper => Gains::PAPER,
            GainPreset::Excitation if single => {
                return Err(bad("--gains", "excitation", "paper with --controller single-input (its γ is one scalar)"));
            }
            GainPreset::Excitation => {
                let prior: [f64; N_PARAMS] = std::array::from_fn(|i| initial_estimate.get(i).copied().unwrap_or(0.0));
                Gains::excitation(trajectory, &prior).ok_or_else(|| {
                    bad(
                        "--gains",
                        "excitation",
                        "an initial estimate with a9, a1, a10 > 0 (its K_d is 20 × their masses), or --gains paper",
                    )
                })?
            }
        };
        let kd = match self.kd.as_deref() {
            None => preset.kd.into(),
            Some([v]) => [*v; 3],
            Some([a, b, c]) => [*a, *b, *c],
            Some(other) => return Err(bad("--kd", list(other), "one value (k_d I) or three")),
        };
        for v in kd {
            finite("--kd", v, v > 0.0, "finite entries > 0 (K_d positive definite)")?;
        }
        let gamma = match self.gamma.clone() {
            None if single => vec![SingleGains::DEFAULT.gamma],
            None => preset.gamma.to_vec(),
            Some(g) => {
                let n = if single { 1 } else { N_PARAMS };
                if g.len() != n {
                    let what =
                        if single { "one value γ > 0 for single-input" } else { "10 values (the diagonal of Γ)" };
                    return Err(bad("--gamma", list(&g), what));
                }
                g
            }
        };
        if gamma.iter().any(|g| !(g.is_finite() && *g > 0.0)) {
            return Err(bad("--gamma", list(&gamma), "finite entries > 0 (Γ positive definite)"));
        }
        Ok((kd, gamma))
    }

    /// The measurement mode and the observer's bandwidth, which only position-only runs
    /// use: positive, and at most `OBSERVER_MAX_BANDWIDTH_TICKS / T` (beyond it the
    /// sampled observer is already deadbeat).
    fn measurement_of(&self, rate: f64, sensor: &Sensor) -> Result<(MeasurementMode, f64), ConfigError> {
        let mode = self.measurement.unwrap_or_default();
        let bandwidth = self.observer_bandwidth.unwrap_or(crate::observer::DEFAULT_BANDWIDTH.min(rate));
        if mode == MeasurementMode::Full && self.observer_bandwidth.is_some() {
            return Err(bad("--observer-bandwidth", bandwidth, "only with --measurement position"));
        }
        if mode == MeasurementMode::Position && sensor.noise_ddq != 0.0 {
            return Err(bad("--noise-ddq", sensor.noise_ddq, "0 with --measurement position (q'' is not measured)"));
        }
        let most = OBSERVER_MAX_BANDWIDTH_TICKS * rate;
        finite(
            "--observer-bandwidth",
            bandwidth,
            bandwidth > 0.0 && bandwidth <= most,
            &format!("a bandwidth in (0, {most}] rad/s ({OBSERVER_MAX_BANDWIDTH_TICKS} × the rate)"),
        )?;
        Ok((mode, bandwidth))
    }

    /// Projection and leakage (only for the laws that adapt â), σ, and whether the
    /// estimates adapt at all (only a law with an update can stop it).
    fn adaptation_of(&self, controller: LawKind) -> Result<(bool, Leakage, f64, Adaptation), ConfigError> {
        let projection = self.projection.unwrap_or(false);
        let adapts_a = matches!(controller, LawKind::MultiInput | LawKind::Robust);
        if projection && !adapts_a {
            return Err(bad("--projection", "true", "the multi-input or robust law (the others do not adapt â)"));
        }
        let leakage = self.leakage.unwrap_or(Leakage::None);
        if leakage != Leakage::None && !adapts_a {
            return Err(bad("--leakage", report_kebab(&leakage), "none except with the multi-input or robust law"));
        }
        let sigma = non_negative("--sigma", self.sigma.unwrap_or(DEFAULT_SIGMA))?;
        let adaptation = self.adaptation.unwrap_or_default();
        if adaptation == Adaptation::Off && !(adapts_a || controller == LawKind::SingleInput) {
            return Err(bad("--adaptation", "off", "on with pd and computed-torque (they have no update law)"));
        }
        Ok((projection, leakage, sigma, adaptation))
    }

    /// The initial estimate: a fraction of the truth (the experiment's choice of how far
    /// off the controller starts) or explicit values; PD has no model, so none.
    fn initial_estimate_of(&self, controller: LawKind, plant: &Physical) -> Result<Vec<f64>, ConfigError> {
        let truth = controller.truth(&plant.params());
        let n_est = controller.n_estimates();
        let pd = controller == LawKind::Pd;
        match self.initial_estimate.clone().unwrap_or(EstimateSpec::Fraction(if pd { 0.0 } else { 0.5 })) {
            EstimateSpec::Fraction(f) if pd && f != 0.0 => {
                Err(bad("--initial-estimate", f, "none with --controller pd (it has no model: â = 0)"))
            }
            EstimateSpec::Explicit(v) if pd && v.iter().any(|x| *x != 0.0) => {
                Err(bad("--initial-estimate", list(&v), "none with --controller pd (it has no model: â = 0)"))
            }
            EstimateSpec::Fraction(f) => {
                finite("--initial-estimate", f, true, "a finite fraction of the truth or explicit values")?;
                Ok(truth[..n_est].iter().map(|v| f * v).collect())
            }
            EstimateSpec::Explicit(v) => {
                if v.len() != n_est || v.iter().any(|x| !x.is_finite()) {
                    let what = if controller == LawKind::SingleInput {
                        "6 finite values h,α1..α5 (or one fraction of the truth)"
                    } else {
                        "10 finite values a1..a10 (or one fraction of the truth)"
                    };
                    return Err(bad("--initial-estimate", list(&v), what));
                }
                Ok(v)
            }
        }
    }
}

impl Experiment {
    /// The control period `T = 1/rate` [s].
    pub fn period(&self) -> f64 {
        1.0 / self.rate
    }

    /// `T` in nanoseconds, rounded: the one conversion every process uses for
    /// deadlines, jitter and naps (rate ≤ 1e6 Hz, so `T` ≥ 1000 ns).
    pub fn period_ns(&self) -> u64 {
        (self.period() * 1e9).round() as u64
    }

    /// Checks an experiment that did not come from [`ExperimentArgs::resolve`] (a child's
    /// `--spec`): it is resolved again from its own values, so it gets exactly the flags'
    /// validation, and must come back unchanged.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.to_args().resolve()? == *self {
            Ok(())
        } else {
            Err(bad("--spec", "(experiment)", "an experiment as the supervisor resolves it"))
        }
    }

    /// The flags that resolve to exactly this experiment (every field explicit).
    pub fn to_args(&self) -> ExperimentArgs {
        ExperimentArgs {
            controller: Some(self.controller),
            disturbance: Some(self.disturbance),
            profile: Some(self.profile),
            seed: Some(self.seed),
            duration: Some(self.duration),
            rate: Some(self.rate),
            substeps: Some(self.substeps),
            initial_estimate: Some(EstimateSpec::Explicit(self.initial_estimate.clone())),
            start: Some(self.start),
            trajectory: Some(self.trajectory),
            lambda: Some(self.lambda),
            gains: Some(self.gains),
            kd: Some(self.kd.to_vec()),
            gamma: Some(self.gamma.clone()),
            phi: Some(self.phi),
            k: Some(self.k),
            belt_hardening: Some(self.belt_hardening),
            projection: Some(self.projection),
            encoder_resolution: Some(self.sensor.resolution),
            noise_q: Some(self.sensor.noise_q),
            noise_ddq: Some(self.sensor.noise_ddq),
            measurement: Some(self.measurement),
            // Only position-only runs take the flag; the others resolve to the same default.
            observer_bandwidth: (self.measurement == MeasurementMode::Position).then_some(self.observer_bandwidth),
            delay_ticks: Some(self.delay_ticks),
            miss_rate: Some(self.miss_rate),
            leakage: Some(self.leakage),
            sigma: Some(self.sigma),
            adaptation: Some(self.adaptation),
            plant: Some(self.plant),
        }
    }

    /// Number of ticks `N = round(duration × rate)`; the run covers `t_0 .. t_{N−1}`.
    pub fn ticks(&self) -> u64 {
        (self.duration * self.rate).round() as u64
    }

    /// `t_k = k·T`, computed the same way in every process.
    #[inline]
    pub fn time_of(&self, tick: u64) -> f64 {
        tick as f64 * self.period()
    }

    /// The true parameters of the plant.
    pub fn params(&self) -> Params {
        self.plant.params()
    }

    /// What the controller reads each tick: the sensor, and the observer when only `q`
    /// is measured (a validated bandwidth always gives one).
    pub fn reader(&self) -> Reader {
        let observer = match self.measurement {
            MeasurementMode::Full => None,
            MeasurementMode::Position => {
                let needs_acceleration = self.controller == LawKind::SingleInput;
                Observer::new(needs_acceleration, self.observer_bandwidth, self.period())
            }
        };
        Reader::new(self.sensor, observer)
    }

    /// The law with its initial estimates.
    pub fn law(&self) -> Law {
        let mut est = [0.0; MAX_ESTIMATES];
        est[..self.initial_estimate.len()].copy_from_slice(&self.initial_estimate);
        let mut gamma = [0.0; N_PARAMS];
        let gains = |gamma: [f64; N_PARAMS]| Gains { lambda: self.lambda, kd: V3::from(self.kd), gamma };
        match self.controller {
            LawKind::MultiInput => {
                gamma.copy_from_slice(&self.gamma);
                let mut law = MultiInput::new(gains(gamma), self.trajectory, est);
                law.projection = self.projection;
                law.leakage = (self.leakage, self.sigma);
                Law::MultiInput(law)
            }
            LawKind::Robust => {
                gamma.copy_from_slice(&self.gamma);
                let mut law = Robust::new(gains(gamma), self.trajectory, self.phi, est);
                law.inner.projection = self.projection;
                law.inner.leakage = (self.leakage, self.sigma);
                Law::Robust(law)
            }
            LawKind::Pd => Law::Pd(Baseline::pd(gains(gamma), self.trajectory)),
            LawKind::ComputedTorque => {
                let mut a0 = [0.0; N_PARAMS];
                a0.copy_from_slice(&est[..N_PARAMS]);
                Law::ComputedTorque(Baseline::computed_torque(gains(gamma), self.trajectory, a0))
            }
            LawKind::SingleInput => {
                let mut e = [0.0; N_SINGLE];
                e.copy_from_slice(&est[..N_SINGLE]);
                let g = SingleGains { lambda: self.lambda, k: self.k, gamma: self.gamma[0] };
                Law::SingleInput(SingleInput::new(g, self.trajectory, e))
            }
        }
    }

    /// Whether the law's estimates move (`--adaptation on`).
    pub fn adapts(&self) -> bool {
        self.adaptation == Adaptation::On
    }

    /// The disturbance, if one is configured (`D > 0`).
    pub fn disturbance(&self) -> Option<Disturbance> {
        (self.disturbance > 0.0).then(|| {
            Disturbance::new(
                self.profile,
                self.disturbance,
                self.seed,
                self.lambda,
                self.trajectory,
                &self.plant,
                self.belt_hardening,
            )
            .against_layer(if self.controller == LawKind::Robust { self.phi } else { 0.0 })
        })
    }

    /// `x_0`.
    pub fn initial_state(&self) -> PlantState {
        match self.start {
            Start::Rest => PlantState::rest(),
            Start::OnTrajectory => {
                let d = self.trajectory.at(0.0);
                PlantState { q: d.q, dq: d.dq }
            }
        }
    }
}

/// A path an output will be written to: checked to be creatable before a run starts,
/// so a bad path fails fast instead of after the run.
pub fn check_writable(field: &str, path: &PathBuf) -> Result<(), ConfigError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if path.is_dir() {
        return Err(bad(field, path.display(), "a file path, not a directory"));
    }
    let md = std::fs::metadata(&dir).map_err(|_| bad(field, path.display(), "a path in an existing directory"))?;
    if !md.is_dir() {
        return Err(bad(field, path.display(), "a path in an existing directory"));
    }
    // Probe by opening for append, which truncates nothing; a probe file that did not
    // exist before is removed again, so a run that fails later leaves nothing behind.
    let existed = path.exists();
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| bad(field, path.display(), &format!("a writable file ({e})")))?;
    if !existed {
        let _ = std::fs::remove_file(path);
    }
    Ok(())
}
