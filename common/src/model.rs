//! The CMM plant model of Section III: Table I, the geometry behind `l1`, `l2`, `I_CM`,
//! the ten parameters `a` of eq (2), the matrix form `H q'' + C q' + K q = τ + d` of
//! eqs (3)–(6), the regressor `Y` of eq (9), the 6-state state space and the
//! single-input companion form of eq (20).
//!
//! Coordinates are ordered `q = [x, θ, x3]`. The plant is the matrix form (3)–(6); the
//! literal third line of eq (1) drops the reaction to `τ1` (see docs/MODEL-NOTES.md) and is not
//! used. Everything here is pure: plain values in, plain values out.

use nalgebra::{Complex, Matrix3, SMatrix, SVector, Vector3};
use serde::{Deserialize, Serialize};

/// Number of unknown parameters of the multi-input model, eq (2).
pub const N_PARAMS: usize = 10;

/// 3-vector in `[x, θ, x3]` order.
pub type V3 = Vector3<f64>;
/// The regressor of eq (9): 3 × 10.
pub type Regressor = SMatrix<f64, 3, N_PARAMS>;
/// Continuous-time state matrix of `[q, q']`.
pub type StateMatrix = SMatrix<f64, 6, 6>;
/// Input matrix of `[q, q']` for the three generalised forces.
pub type InputMatrix = SMatrix<f64, 6, 3>;

/// Where the point mass `m` sits along the beam (Table I gives `l_a` without saying from
/// what it is measured).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LaFrom {
    /// `l_a` measured from end A (belt 1); the reading docs/MODEL-NOTES.md uses.
    EndA,
    /// `l_a` measured from the beam's centre towards B.
    Center,
}

/// Table I, plus the geometry that Table I leaves out (overridable).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Physical {
    /// Position of the point mass `m` on the beam [m].
    pub l_a: f64,
    /// Beam length [m].
    pub length: f64,
    /// Beam mass `M` [kg].
    pub big_m: f64,
    /// Point mass `m` [kg].
    pub m: f64,
    /// Actuator mass `m_a` [kg].
    pub m_a: f64,
    /// Actuator damping `c` [N·s/m].
    pub c: f64,
    /// Belt 1 damping [N·s/m].
    pub c1: f64,
    /// Belt 2 damping [N·s/m].
    pub c2: f64,
    /// Belt 1 stiffness [N/m].
    pub k1: f64,
    /// Belt 2 stiffness [N/m].
    pub k2: f64,
    /// What `l_a` is measured from.
    pub l_a_from: LaFrom,
    /// Override of the derived distance from the centre of mass to belt 1 [m].
    pub l1: Option<f64>,
    /// Override of the derived distance from the centre of mass to belt 2 [m].
    pub l2: Option<f64>,
    /// Override of the derived moment of inertia about the centre of mass [kg·m²].
    pub i_cm: Option<f64>,
}

impl Default for Physical {
    /// Table I of the paper.
    fn default() -> Self {
        Physical {
            l_a: 0.4,
            length: 1.5,
            big_m: 200.0,
            m: 100.0,
            m_a: 50.0,
            c: 50.0,
            c1: 50.0,
            c2: 45.0,
            k1: 2000.0,
            k2: 1500.0,
            l_a_from: LaFrom::EndA,
            l1: None,
            l2: None,
            i_cm: None,
        }
    }
}

/// The geometry behind `l1`, `l2`, `I_CM`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Distance from the combined centre of mass to belt 1 (end A) [m].
    pub l1: f64,
    /// Distance from the combined centre of mass to belt 2 (end B) [m].
    pub l2: f64,
    /// Moment of inertia of beam + point mass about the combined centre of mass [kg·m²].
    pub i_cm: f64,
}

impl Physical {
    /// Derives the geometry: `M` is a uniform beam of length `L` with belt 1 at end A and
    /// belt 2 at end B, `m` a point mass at `l_a`; `l1`, `l2` are the distances from the
    /// combined centre of mass to A and B and `I_CM` is taken about that centre
    /// (parallel-axis theorem). Explicit overrides win.
    pub fn geometry(&self) -> Geometry {
        let x_m = match self.l_a_from {
            LaFrom::EndA => self.l_a,
            LaFrom::Center => 0.5 * self.length + self.l_a,
        };
        let total = self.big_m + self.m;
        let x_cm = (self.big_m * 0.5 * self.length + self.m * x_m) / total;
        let beam_offset = 0.5 * self.length - x_cm;
        let mass_offset = x_m - x_cm;
        let i_cm = self.big_m * self.length * self.length / 12.0
            + self.big_m * beam_offset * beam_offset
            + self.m * mass_offset * mass_offset;
        Geometry {
            l1: self.l1.unwrap_or(x_cm),
            l2: self.l2.unwrap_or(self.length - x_cm),
            i_cm: self.i_cm.unwrap_or(i_cm),
        }
    }

    /// The ten parameters of eq (2).
    pub fn params(&self) -> Params {
        let g = self.geometry();
        let (l1, l2) = (g.l1, g.l2);
        Params::new([
            g.i_cm,
            self.c1 + self.c2,
            self.c1 * l1 - self.c2 * l2,
            self.c1 * l1 * l1 + self.c2 * l2 * l2,
            self.c1 + self.c2 + self.c,
            self.k1 + self.k2,
            self.k1 * l1 - self.k2 * l2,
            self.k1 * l1 * l1 + self.k2 * l2 * l2,
            self.big_m + self.m,
            self.m_a,
        ])
    }
}

/// The parameter vector `a = [a1, ..., a10]` of eq (2) and the matrices it defines.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// `a1..a10` (index 0 is `a1`).
    pub a: [f64; N_PARAMS],
}

impl Params {
    /// Wraps a parameter vector.
    pub const fn new(a: [f64; N_PARAMS]) -> Self {
        Params { a }
    }

    /// `H = diag(a9, a1, a10)`, eq (3).
    pub fn mass(&self) -> Matrix3<f64> {
        let a = &self.a;
        Matrix3::from_diagonal(&V3::new(a[8], a[0], a[9]))
    }

    /// `C` of eq (4) in parameter form.
    pub fn damping(&self) -> Matrix3<f64> {
        let a = &self.a;
        Matrix3::new(a[1], a[2], -a[1], a[2], a[3], -a[2], -a[1], -a[2], a[4])
    }

    /// `K` of eq (5) in parameter form.
    pub fn stiffness(&self) -> Matrix3<f64> {
        let a = &self.a;
        Matrix3::new(a[5], a[6], -a[5], a[6], a[7], -a[6], -a[5], -a[6], a[5])
    }

    /// `q'' = H⁻¹ (F − C q' − K q)` for a generalised force `F = τ + d`, eq (6).
    /// `H` is diagonal, so this divides instead of inverting.
    #[inline]
    pub fn acceleration(&self, q: &V3, dq: &V3, force: &V3) -> V3 {
        let rhs = force - self.damping() * dq - self.stiffness() * q;
        let a = &self.a;
        V3::new(rhs[0] / a[8], rhs[1] / a[0], rhs[2] / a[9])
    }

    /// The 6-state state space `d/dt [q, q'] = A [q, q'] + B F`.
    pub fn state_space(&self) -> (StateMatrix, InputMatrix) {
        let h_inv = self.mass().try_inverse().expect("H has a zero mass on its diagonal");
        let mut a = StateMatrix::zeros();
        a.fixed_view_mut::<3, 3>(0, 3).copy_from(&Matrix3::identity());
        a.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-h_inv * self.stiffness()));
        a.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-h_inv * self.damping()));
        let mut b = InputMatrix::zeros();
        b.fixed_view_mut::<3, 3>(3, 0).copy_from(&h_inv);
        (a, b)
    }

    /// Single-input companion form of eq (20), derived from these parameters.
    pub fn companion(&self) -> Companion {
        Companion::from_params(self)
    }

    /// Coefficients `[n3, n2, n1, n0]` of the numerator of `X(s)/F(s)` (highest power
    /// first). With `P(s) = H s² + C s + K`, `X/F = adj(P)_{13} / det P` and
    /// `adj(P)_{13} = P12 P23 − P13 P22 = (a2 s + a6)(a1 s² + a4 s + a8) − (a3 s + a7)²`.
    pub fn f_to_x_numerator(&self) -> [f64; 4] {
        let a = &self.a;
        [
            a[1] * a[0],
            a[1] * a[3] + a[5] * a[0] - a[2] * a[2],
            a[1] * a[7] + a[5] * a[3] - 2.0 * a[2] * a[6],
            a[5] * a[7] - a[6] * a[6],
        ]
    }

    /// The three zeros of `F → x`: eigenvalues of the companion matrix of the numerator.
    pub fn f_to_x_zeros(&self) -> [Complex<f64>; 3] {
        let n = self.f_to_x_numerator();
        let companion = Matrix3::new(-n[1] / n[0], -n[2] / n[0], -n[3] / n[0], 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
        let z = companion.complex_eigenvalues();
        [z[0], z[1], z[2]]
    }
}

/// The regressor `Y(q, q', q''_r)` of eq (9) with `Y a = H q''_r + C q' + K q`.
///
/// The paper's law uses `C q'` (not `C q'_r` as a robot law would, see eq (8)), so `q'_r`
/// does not enter.
#[inline]
pub fn regressor(q: &V3, dq: &V3, ddq_r: &V3) -> Regressor {
    let (x, th, x3) = (q[0], q[1], q[2]);
    let (dx, dth, dx3) = (dq[0], dq[1], dq[2]);
    #[rustfmt::skip]
    let y = Regressor::from_row_slice(&[
        // a1        a2         a3         a4   a5   a6       a7   a8  a9        a10
        0.0,        dx - dx3,  dth,       0.0, 0.0, x - x3,  th,  0.0, ddq_r[0], 0.0,
        ddq_r[1],   0.0,       dx - dx3,  dth, 0.0, 0.0,     x - x3, th, 0.0,    0.0,
        0.0,        -dx,       -dth,      0.0, dx3, x3 - x,  -th, 0.0, 0.0,      ddq_r[2],
    ]);
    y
}

/// A parameter vector as an nalgebra column.
#[inline]
pub fn param_vector(a: &[f64; N_PARAMS]) -> SVector<f64, N_PARAMS> {
    SVector::<f64, N_PARAMS>::from_column_slice(a)
}

/// Number of terms of the companion form (20). The paper writes five: with
/// `x'' = −(a2 x' + a3 θ' − a2 x3' + a6 (x − x3) + a7 θ)/a9` eliminated, the states
/// that remain are `f = [x', x3', θ', θ, x − x3]` (K's null vector merges x and x3).
pub const N_COMPANION: usize = 5;

/// Single-input companion form `h x''' + Σ α_i f_i = u` of eq (20) (IV.C), valid when
/// `τ1 = τ2 = 0` and `τ3 = F = u`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Companion {
    /// High-frequency gain `h = (M+m) m_a / (c1 + c2)`.
    pub h: f64,
    /// `α_1..α_5`, the coefficients of `f`.
    pub alpha: [f64; N_COMPANION],
}

impl Companion {
    /// Derives `h` and `α` by differentiating the first line of (1) and substituting
    /// `θ''`, `x3''` (lines 2 and 3 of the matrix form) and `x''` (line 1 itself).
    pub fn from_params(p: &Params) -> Self {
        let a = &p.a;
        // Coefficients over f = [x', x3', θ', θ, x − x3].
        let ddx = [-a[1] / a[8], a[1] / a[8], -a[2] / a[8], -a[6] / a[8], -a[5] / a[8]];
        let ddth = [-a[2] / a[0], a[2] / a[0], -a[3] / a[0], -a[7] / a[0], -a[6] / a[0]];
        // a9 x''' = −a2 x'' − a3 θ'' + a2 x3'' − a6 x' + a6 x3' − a7 θ'   (line 1, d/dt)
        // a10 x3'' = u + a2 x' + a3 θ' − a5 x3' + a6 (x − x3) + a7 θ      (line 3)
        let h = a[8] * a[9] / a[1];
        let first = [-a[5], a[5], -a[6], 0.0, 0.0];
        let third = [a[1], -a[4], a[2], a[6], a[5]];
        let mut alpha = [0.0; N_COMPANION];
        for i in 0..N_COMPANION {
            let line1 = -a[1] * ddx[i] - a[2] * ddth[i] + first[i];
            // h x''' − u = (a10/a2)·line1 + third; α = −(that).
            alpha[i] = -(a[9] / a[1] * line1 + third[i]);
        }
        Companion { h, alpha }
    }

    /// The estimate vector layout of IV.C: `[h, α1..α5]`.
    pub fn as_vector(&self) -> [f64; N_COMPANION + 1] {
        let mut v = [0.0; N_COMPANION + 1];
        v[0] = self.h;
        v[1..].copy_from_slice(&self.alpha);
        v
    }
}

/// The companion-form signals `f = [x', x3', θ', θ, x − x3]` of eq (20).
#[inline]
pub fn companion_signals(q: &V3, dq: &V3) -> [f64; N_COMPANION] {
    [dq[0], dq[2], dq[1], q[1], q[0] - q[2]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geometry_matches_the_beam_reading() {
        let g = Physical::default().geometry();
        // Centre of mass of a 200 kg beam (centre at L/2) and 100 kg at l_a from A.
        let x_cm = (200.0 * 0.75 + 100.0 * 0.4) / 300.0;
        assert!((g.l1 - x_cm).abs() < 1e-12);
        assert!((g.l1 + g.l2 - 1.5).abs() < 1e-12);
        // Parallel axis: the inertia about the CM is the minimum over all axes.
        let about = |p: f64| 200.0 * 1.5 * 1.5 / 12.0 + 200.0 * (0.75 - p).powi(2) + 100.0 * (0.4 - p).powi(2);
        assert!((g.i_cm - about(x_cm)).abs() < 1e-9);
        assert!(about(x_cm + 1e-3) > g.i_cm && about(x_cm - 1e-3) > g.i_cm);
    }

    #[test]
    fn overrides_win_over_the_derivation() {
        let p = Physical { l1: Some(0.7), l2: Some(0.8), i_cm: Some(40.0), ..Default::default() };
        let g = p.geometry();
        assert_eq!((g.l1, g.l2, g.i_cm), (0.7, 0.8, 40.0));
        assert_eq!(p.params().a[0], 40.0);
    }

    #[test]
    fn measuring_la_from_the_centre_moves_the_mass_towards_b() {
        let a_end = Physical::default().params().a;
        let a_mid = Physical { l_a_from: LaFrom::Center, ..Default::default() }.params().a;
        // The CM moves towards B, l1 grows, l2 shrinks: a7 = k1 l1 − k2 l2 flips sign.
        assert!(a_end[6] < 0.0 && a_mid[6] > 0.0);
        // Masses, stiffness sums and damping sums do not depend on the geometry.
        for i in [1, 4, 5, 8, 9] {
            assert_eq!(a_end[i], a_mid[i]);
        }
        // From the centre by l_a = 0.4 is 1.15 m from end A: the CM of a 200 kg beam
        // (centre at 0.75) and 100 kg there, and the inertia about it.
        let g = Physical { l_a_from: LaFrom::Center, ..Default::default() }.geometry();
        let x_cm: f64 = (200.0 * 0.75 + 100.0 * 1.15) / 300.0;
        let i_cm = 200.0 * 1.5 * 1.5 / 12.0 + 200.0 * (0.75 - x_cm).powi(2) + 100.0 * (1.15 - x_cm).powi(2);
        assert!((g.l1 - x_cm).abs() < 1e-12 && (g.l2 - (1.5 - x_cm)).abs() < 1e-12, "{g:?}");
        assert!((g.i_cm - i_cm).abs() < 1e-9, "{g:?}");
    }
}
