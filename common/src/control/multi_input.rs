//! IV.A: full-state multi-input adaptive sliding control without disturbance.
//!
//! `s = q̃' + λ q̃` with `q̃ = q − q_d`, `q'_r = q'_d − λ q̃`, `q''_r = q''_d − λ q̃'`;
//! `τ = Y(q, q', q''_r) â − K_d s` and `â̇ = −Γ Yᵀ s`, so that `V' = −sᵀ K_d s` (eq 12).

use nalgebra::SVector;

use super::{ControlLaw, ControlOutput, Measurement, MAX_ESTIMATES};
use crate::identifiability::desired_gram;
use crate::model::{param_vector, regressor, Params, N_PARAMS, V3};
use crate::trajectory::Trajectory;

/// Gains shared by IV.A and IV.B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// `λ > 0` of the sliding surface.
    pub lambda: f64,
    /// Diagonal of `K_d > 0`.
    pub kd: V3,
    /// Diagonal of `Γ > 0`.
    pub gamma: [f64; N_PARAMS],
}

impl Gains {
    /// The paper's gains: `Γ = diag(10,2,4,5,5,2,9,7,10,11)`, `λ = 50`, `K_d = 20 I`.
    pub const PAPER: Gains = Gains {
        lambda: 50.0,
        kd: V3::new(20.0, 20.0, 20.0),
        gamma: [10.0, 2.0, 4.0, 5.0, 5.0, 2.0, 9.0, 7.0, 10.0, 11.0],
    };
}

/// Named gain sets (`--gains`); flags `--kd` and `--gamma` override their entries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum GainPreset {
    /// The paper's: `Γ = diag(10,2,4,5,5,2,9,7,10,11)`, `λ = 50`, `K_d = 20 I`.
    Paper,
    /// Not in the paper, from what the controller knows: `K_d = κ Ĥ₀` (`Ĥ₀` the masses and
    /// inertia of the initial estimate) and `Γ_i = γ₀ / M_ii`, `M = mean(Yᵀ K_d⁻¹ Y)`
    /// along the desired trajectory, so that every parameter's own averaged adaptation
    /// rate is γ₀ (docs/MODEL-NOTES.md, "Gains that do not know the answer")
    Excitation,
}

/// `K_d = EXCITATION_BANDWIDTH · Ĥ₀` in the excitation preset [1/s].
pub const EXCITATION_BANDWIDTH: f64 = 20.0;
/// `Γ_i M_ii = EXCITATION_RATE` in the excitation preset [1/s].
pub const EXCITATION_RATE: f64 = 1.0;
/// The window over which `M` is averaged [s], and its samples.
pub const EXCITATION_WINDOW: (f64, usize) = (30.0, 30_000);

impl Gains {
    /// The excitation preset for `trajectory`, from the initial estimate `prior` alone:
    /// `None` if the prior's masses and inertia (`a9`, `a1`, `a10`) are not all positive.
    ///
    /// `K_d = κ Ĥ₀` gives every axis the same bandwidth κ as far as the controller
    /// knows the masses. By the averaging argument ([`crate::identifiability`]) the
    /// estimate error decays as `ã' ≈ −Γ M ã` with `M = mean(Yᵀ K_d⁻¹ Y)`; on the desired
    /// trajectory (`q = q_d`, so `q''_r = q''_d`) `Γ_i = γ₀ / M_ii` gives each parameter
    /// alone the rate γ₀. Directions that mix parameters still spread around γ₀ (the
    /// eigenvalues of `Γ^½ M Γ^½`, which `supervisor sim` reports). A column the
    /// trajectory never excites (`M_ii = 0`) keeps the paper's `Γ_i`.
    pub fn excitation(trajectory: Trajectory, prior: &[f64; N_PARAMS]) -> Option<Gains> {
        let h0 = MASS_INERTIA.map(|i| prior[i]);
        if h0.iter().any(|m| !(m.is_finite() && *m > 0.0)) {
            return None;
        }
        let kd = EXCITATION_BANDWIDTH * V3::from(h0);
        let (window, n) = EXCITATION_WINDOW;
        let m = desired_gram(trajectory, &kd, window, n);
        let gamma =
            std::array::from_fn(|i| if m[(i, i)] > 0.0 { EXCITATION_RATE / m[(i, i)] } else { Gains::PAPER.gamma[i] });
        Some(Gains { lambda: Gains::PAPER.lambda, kd, gamma })
    }
}

/// The sliding surface of IV.A: returns `(s, q''_r)`.
#[inline]
pub fn sliding_surface(x: &Measurement, q_d: &V3, dq_d: &V3, ddq_d: &V3, lambda: f64) -> (V3, V3) {
    let e = x.q - q_d;
    let de = x.dq - dq_d;
    let s = de + lambda * e;
    let ddq_r = ddq_d - lambda * de;
    (s, ddq_r)
}

/// `V = ½ eᵀ H e + ½ ãᵀ Γ⁻¹ ã` with `ã = â − a` (eq 7 with `e = s`, eq 14 with `e = s_Δ`).
pub fn lyapunov_multi(truth: &Params, gamma: &[f64; N_PARAMS], e: &V3, a_hat: &[f64]) -> f64 {
    let kinetic = 0.5 * e.dot(&(truth.mass() * e));
    let mut estimate = 0.0;
    for i in 0..N_PARAMS {
        let err = a_hat[i] - truth.a[i];
        estimate += 0.5 * err * err / gamma[i];
    }
    kinetic + estimate
}

/// Parameters that are physically non-negative (inertia, masses, damping and stiffness
/// sums and their second moments); `a3`, `a7` (first moments) may have either sign.
pub const NON_NEGATIVE: [bool; N_PARAMS] = [true, true, false, true, true, true, false, true, true, true];

/// The diagonal of `H = diag(a9, a1, a10)` (eq 3): masses and inertia, which must stay
/// positive for `Y â` to be a model of a machine at all.
pub const MASS_INERTIA: [usize; 3] = [8, 0, 9];

/// With `--projection`, masses and inertia are kept at or above this fraction of their
/// prior (the initial estimate), not only at or above zero.
pub const MASS_FLOOR_FRACTION: f64 = 0.1;

/// The lower bounds of the projection box: `−∞` for the first moments `a3`, `a7`, `0`
/// for the other non-negative parameters, `MASS_FLOOR_FRACTION · prior` for the masses
/// and inertia (0 if the prior is not positive).
pub fn projection_floor(prior: &[f64; N_PARAMS]) -> [f64; N_PARAMS] {
    let mut floor: [f64; N_PARAMS] = std::array::from_fn(|i| if NON_NEGATIVE[i] { 0.0 } else { f64::NEG_INFINITY });
    for i in MASS_INERTIA {
        floor[i] = (MASS_FLOOR_FRACTION * prior[i]).max(0.0);
    }
    floor
}

/// The optional parameter projection (not in the paper): after each update the estimates
/// are clamped to the box `â_i ≥ floor_i` ([`projection_floor`]). With `Γ` diagonal,
/// clamping to an axis-aligned box is the `Γ⁻¹`-weighted projection onto it, so `ãᵀΓ⁻¹ã`
/// can only shrink when the true parameters are inside the box: `V` keeps decreasing.
#[inline]
pub fn project(a_hat: &mut SVector<f64, N_PARAMS>, floor: &[f64; N_PARAMS]) {
    for i in 0..N_PARAMS {
        if a_hat[i] < floor[i] {
            a_hat[i] = floor[i];
        }
    }
}

/// Leakage in the adaptation (not in the paper; off by default): a pull of the
/// estimates toward their prior `a₀` (the initial estimate) that keeps them bounded when
/// a disturbance makes IV.A's `â̇ = −Γ Yᵀ s` drift (parameter drift):
/// - σ-modification (Ioannou): `â̇ = −Γ (Yᵀ e + σ (â − a₀))`;
/// - e-modification (Narendra–Annaswamy): `â̇ = −Γ (Yᵀ e + σ ‖e‖ (â − a₀))`, which
///   vanishes with the error, so it does not bias the estimates once tracking is exact;
///
/// `e` is the adaptation signal: `s` in IV.A, the boundary layer `s_Δ` in IV.B. The
/// leak is integrated exactly over each tick ([`leak_step`]), stable for every gain.
/// Either costs exact convergence to `a` (the equilibrium is biased toward `a₀`); V of
/// eq (7) then decreases only outside a ball whose size grows with `σ ‖a − a₀‖`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Leakage {
    /// The paper's laws.
    None,
    /// `σ (â − a₀)`.
    Sigma,
    /// `σ ‖e‖ (â − a₀)`.
    E,
}

/// One tick of the leaky adaptation `z' = −Γ_i (g + σ z)` for `z = â_i − a0_i`, with
/// `g = (Yᵀe)_i` held over the tick, integrated exactly:
/// `z⁺ = z − (1 − e^{−Γ_i σ T}) (z + g/σ)`. Explicit Euler multiplies `z` by
/// `1 − Γ_i σ T`, unstable beyond `Γ_i σ T = 2` (reached by the excitation preset at
/// σ ≈ 1e-3); the exact factor `e^{−Γ_i σ T}` lies in (0, 1) for every gain. As
/// `σ → 0` it tends to the Euler step `z − Γ_i T g` of the paper's law.
/// Below `x = Γ_i σ T = 1e-8` the Euler step is used: its increment differs from the
/// exact one by about `x/2` relative (5e-9 at most), and it avoids `g/σ` for a
/// vanishing σ.
#[inline]
pub fn leak_step(z: f64, g: f64, gamma: f64, sigma: f64, dt: f64) -> f64 {
    let x = gamma * sigma * dt;
    if x < 1e-8 {
        return z - dt * gamma * (g + sigma * z);
    }
    let decay = -(-x).exp_m1();
    z - decay * (z + g / sigma)
}

/// The IV.A law.
#[derive(Debug, Clone)]
pub struct MultiInput {
    /// Gains.
    pub gains: Gains,
    /// Desired trajectory `q_d(t)`.
    pub trajectory: Trajectory,
    /// Clamp the estimates into the physical box after each update ([`project`]).
    pub projection: bool,
    /// Leakage toward the prior, and its `σ ≥ 0`.
    pub leakage: (Leakage, f64),
    a_hat: SVector<f64, N_PARAMS>,
    /// `a₀`, the initial estimate: where leakage pulls, what the floor scales.
    prior: SVector<f64, N_PARAMS>,
    floor: [f64; N_PARAMS],
}

impl MultiInput {
    /// A law starting from the estimate `a_hat0`.
    pub fn new(gains: Gains, trajectory: Trajectory, a_hat0: [f64; N_PARAMS]) -> Self {
        MultiInput {
            gains,
            trajectory,
            projection: false,
            leakage: (Leakage::None, 0.0),
            a_hat: param_vector(&a_hat0),
            prior: param_vector(&a_hat0),
            floor: projection_floor(&a_hat0),
        }
    }

    /// One tick, with the adaptation driven by `adaptation_signal(s)` instead of `s`
    /// (IV.B passes the boundary layer `s_Δ`; IV.A passes `s` itself).
    #[inline]
    pub fn step_with(
        &mut self,
        t: f64,
        x: &Measurement,
        dt: f64,
        adaptation_signal: impl Fn(&V3) -> V3,
    ) -> ControlOutput {
        let d = self.trajectory.at(t);
        let (s, ddq_r) = sliding_surface(x, &d.q, &d.dq, &d.ddq, self.gains.lambda);
        let y = regressor(&x.q, &x.dq, &ddq_r);
        let tau = y * self.a_hat - self.gains.kd.component_mul(&s);
        let mut used = [0.0; MAX_ESTIMATES];
        used[..N_PARAMS].copy_from_slice(self.a_hat.as_slice());
        let e = adaptation_signal(&s);
        let yts = y.transpose() * e;
        let sigma = match self.leakage {
            (Leakage::None, _) => 0.0,
            (Leakage::Sigma, sigma) => sigma,
            (Leakage::E, sigma) => sigma * e.norm(),
        };
        for i in 0..N_PARAMS {
            if sigma == 0.0 {
                self.a_hat[i] += dt * (-self.gains.gamma[i] * yts[i]);
            } else {
                self.a_hat[i] =
                    self.prior[i] + leak_step(self.a_hat[i] - self.prior[i], yts[i], self.gains.gamma[i], sigma, dt);
            }
        }
        if self.projection {
            project(&mut self.a_hat, &self.floor);
        }
        ControlOutput { tau, s, estimates: used }
    }

    /// Eq (7) at the output of a tick.
    pub fn lyapunov(&self, truth: &Params, out: &ControlOutput) -> f64 {
        lyapunov_multi(truth, &self.gains.gamma, &out.s, &out.estimates)
    }
}

impl ControlLaw for MultiInput {
    #[inline]
    fn step(&mut self, t: f64, x: &Measurement, dt: f64) -> ControlOutput {
        self.step_with(t, x, dt, |s| *s)
    }

    fn estimates(&self) -> [f64; MAX_ESTIMATES] {
        let mut v = [0.0; MAX_ESTIMATES];
        v[..N_PARAMS].copy_from_slice(self.a_hat.as_slice());
        v
    }

    fn set_estimates(&mut self, estimates: &[f64; MAX_ESTIMATES]) {
        self.a_hat = SVector::from_column_slice(&estimates[..N_PARAMS]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Physical;

    /// Exactly on the trajectory (`s = 0`) with estimates away from the prior: the paper's
    /// law and e-modification leave them alone (`Yᵀs = 0`, `σ‖s‖ = 0`); σ-modification
    /// pulls them toward the prior by the factor `e^{−Γ σ T}`.
    #[test]
    fn e_modification_vanishes_with_the_error_and_sigma_does_not() {
        let a = Physical::default().params().a;
        let prior: [f64; N_PARAMS] = std::array::from_fn(|i| 0.5 * a[i]);
        let d = Trajectory::Paper.at(0.7);
        let on = Measurement { q: d.q, dq: d.dq, ddq: d.ddq };
        let dt = 1e-3;
        for (leakage, moves) in [(Leakage::None, false), (Leakage::E, false), (Leakage::Sigma, true)] {
            let mut law = MultiInput::new(Gains::PAPER, Trajectory::Paper, prior);
            law.leakage = (leakage, 0.5);
            let mut start = [0.0; MAX_ESTIMATES];
            start[..N_PARAMS].copy_from_slice(&a);
            law.set_estimates(&start);
            let out = law.step(0.7, &on, dt);
            assert_eq!(out.s, V3::zeros());
            let after = law.estimates();
            for i in 0..N_PARAMS {
                let decay = (-dt * Gains::PAPER.gamma[i] * 0.5).exp();
                let want = if moves { prior[i] + decay * (a[i] - prior[i]) } else { a[i] };
                assert!(
                    (after[i] - want).abs() <= 1e-12 * a[i].abs(),
                    "{leakage:?} a{}: {} vs {want}",
                    i + 1,
                    after[i]
                );
            }
        }
    }

    /// The leak step is the exact flow of `z' = −Γσ z − Γ g`: two half ticks compose to one
    /// tick (explicit Euler does not), its fixed point is `z = −g/σ`, it never grows `|z|`
    /// when `g = 0` whatever `Γ σ T` is, and it tends to the Euler step as `σ → 0`.
    #[test]
    fn the_leak_step_is_the_exact_flow() {
        for (gamma, sigma, g, z) in [(3.0, 0.1, 2.0, -1.5), (4000.0, 0.1, -3.0, 7.0), (5e3, 2.0, 0.5, 1e3)] {
            let dt = 1e-3;
            let half = leak_step(leak_step(z, g, gamma, sigma, dt / 2.0), g, gamma, sigma, dt / 2.0);
            let whole = leak_step(z, g, gamma, sigma, dt);
            assert!((half - whole).abs() <= 1e-12 * (1.0 + whole.abs()), "{half} vs {whole}");
            let fixed = -g / sigma;
            assert!((leak_step(fixed, g, gamma, sigma, dt) - fixed).abs() <= 1e-12 * fixed.abs());
            assert!(leak_step(z, 0.0, gamma, sigma, dt).abs() < z.abs());
            assert!(leak_step(z, 0.0, gamma, sigma, dt) * z > 0.0, "the exact flow never overshoots zero");
        }
        let (gamma, g, z, dt) = (5.0, 2.0, 1.0, 1e-3);
        let sigma = 1e-4;
        let euler = z - dt * gamma * (g + sigma * z);
        let exact = leak_step(z, g, gamma, sigma, dt);
        assert!(exact != euler && (exact - euler).abs() < 1e-8, "{exact} vs {euler}");
    }

    /// With the true parameters and the plant exactly on the trajectory (s = 0), the
    /// law applies the inverse dynamics: τ = H q''_d + C q'_d + K q_d.
    #[test]
    fn exact_estimates_on_the_trajectory_give_inverse_dynamics() {
        let p = Physical::default().params();
        let mut law = MultiInput::new(Gains::PAPER, Trajectory::Paper, p.a);
        for i in 0..20 {
            let t = 0.13 * i as f64;
            let d = Trajectory::Paper.at(t);
            let x = Measurement { q: d.q, dq: d.dq, ddq: d.ddq };
            let out = law.step(t, &x, 1e-3);
            let inverse = p.mass() * d.ddq + p.damping() * d.dq + p.stiffness() * d.q;
            assert!((out.tau - inverse).norm() < 1e-9 * (1.0 + inverse.norm()));
            assert_eq!(out.s.norm(), 0.0);
            // s = 0: the estimates do not move.
            assert_eq!(law.estimates()[..N_PARAMS], p.a[..]);
        }
    }

    /// The projection box holds the prior (the initial estimate is admissible), bounds the
    /// masses and inertia away from zero in proportion to the prior, leaves the first
    /// moments free and the other parameters non-negative; a non-positive prior mass
    /// gives the floor 0, never a negative one.
    #[test]
    fn the_projection_box_holds_the_prior_and_scales_with_it() {
        let a = Physical::default().params().a;
        for prior in [a, a.map(|v| 0.5 * v), a.map(|v| 3.0 * v)] {
            let floor = projection_floor(&prior);
            let doubled = projection_floor(&prior.map(|v| 2.0 * v));
            for i in 0..N_PARAMS {
                assert!(floor[i] < prior[i], "a{}: floor {} not below the prior {}", i + 1, floor[i], prior[i]);
                if MASS_INERTIA.contains(&i) {
                    assert!(floor[i] > 0.0, "a{}: a mass floor must be positive", i + 1);
                    assert_eq!(doubled[i], 2.0 * floor[i], "a{}: the mass floor scales with the prior", i + 1);
                    assert!((floor[i] / prior[i] - MASS_FLOOR_FRACTION).abs() < 1e-15, "a{}", i + 1);
                } else if NON_NEGATIVE[i] {
                    assert_eq!(floor[i], 0.0, "a{}", i + 1);
                } else {
                    assert_eq!(floor[i], f64::NEG_INFINITY, "a{}: a first moment has either sign", i + 1);
                }
            }
        }
        let mut negative = a;
        negative[MASS_INERTIA[0]] = -1.0;
        assert_eq!(projection_floor(&negative)[MASS_INERTIA[0]], 0.0);
    }

    /// Clamping to the box is the `Γ⁻¹`-weighted projection for a diagonal `Γ`: estimates
    /// inside stay exactly where they are, those below a floor land on it, and
    /// `(â − a)ᵀ Γ⁻¹ (â − a)` cannot grow for a true `a` inside the box.
    #[test]
    fn projection_moves_only_what_is_outside_the_box_and_never_away_from_the_truth() {
        let truth = Physical::default().params().a;
        let floor = projection_floor(&truth.map(|v| 0.8 * v));
        let gamma = Gains::PAPER.gamma;
        let weighted = |e: &SVector<f64, N_PARAMS>| (0..N_PARAMS).map(|i| e[i] * e[i] / gamma[i]).sum::<f64>();
        for k in 0..40 {
            // Estimates on both sides of every floor, a different mix each time.
            let raw: [f64; N_PARAMS] = std::array::from_fn(|i| {
                let spread = ((k * 7 + i * 3) % 11) as f64 / 5.0 - 1.0;
                truth[i] * (1.0 + 1.5 * spread) + spread
            });
            let mut a_hat = param_vector(&raw);
            project(&mut a_hat, &floor);
            for i in 0..N_PARAMS {
                if raw[i] >= floor[i] {
                    assert_eq!(a_hat[i], raw[i], "a{}: inside the box, moved", i + 1);
                } else {
                    assert_eq!(a_hat[i], floor[i], "a{}: below the floor, not clamped to it", i + 1);
                }
            }
            let before = weighted(&(param_vector(&raw) - param_vector(&truth)));
            let after = weighted(&(a_hat - param_vector(&truth)));
            assert!(after <= before, "projection moved away from the truth: {after} > {before}");
        }
    }

    /// For every `x = Γσ T`, down to the vanishing leak e-modification gives when `‖e‖` is
    /// tiny, the step is the exact flow, written here without `g/σ`:
    /// `z⁺ = e^{−x} z − Γ T g (1 − e^{−x})/x`; at `σ = 0` it is the paper's Euler step.
    #[test]
    fn the_leak_step_is_exact_down_to_a_vanishing_leak() {
        let (gamma, dt) = (7.0, 1e-3);
        for (z, g) in [(1.5, 2.0), (-4.0, 0.3), (0.2, -9.0)] {
            for sigma in [1e-15, 1e-12, 1e-9, 1e-6, 1e-3, 0.1, 10.0] {
                let x: f64 = gamma * sigma * dt;
                let flow = (-x).exp() * z - gamma * dt * g * (-(-x).exp_m1() / x);
                let step = leak_step(z, g, gamma, sigma, dt);
                // Below x = 1e-8 the Euler step is taken: it differs from the flow by
                // about x/2 of its increment and x²/2 of z; above, only rounding.
                let scale = z.abs() + (gamma * dt * g).abs();
                let tolerance = if x < 1e-8 {
                    0.5 * x * (gamma * dt * g).abs() + x * x * z.abs() + 1e-15 * scale
                } else {
                    1e-12 * scale
                };
                assert!((step - flow).abs() <= tolerance, "σ = {sigma}: {step} vs {flow}");
            }
            assert_eq!(leak_step(z, g, gamma, 0.0, dt), z - dt * gamma * g);
        }
    }
}
