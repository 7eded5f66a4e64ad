//! The Euler-Lagrange model of the robot (the paper's eq. 2, after Kim, Kim & Kwak 2005):
//!
//! M(q) q̈ + (C(q, q̇) + D) q̇ + G(q) = B τ + τ_ext,   q = [x, θ, ψ],   τ = [i_L, i_R].
//!
//! M is block-diagonal (x and θ couple, ψ stands alone), so the forward dynamics solve a 2×2
//! block in closed form instead of a general 3×3 system.

use crate::robot::RobotParams;

/// Index of each component in a [`State`]: [x, ẋ, θ, θ̇, ψ, ψ̇].
pub mod idx {
    /// Forward position x, m.
    pub const X: usize = 0;
    /// Forward velocity ẋ, m/s.
    pub const X_DOT: usize = 1;
    /// Pitch θ, rad (0 = upright).
    pub const THETA: usize = 2;
    /// Pitch rate θ̇, rad/s.
    pub const THETA_DOT: usize = 3;
    /// Yaw ψ, rad.
    pub const PSI: usize = 4;
    /// Yaw rate ψ̇, rad/s.
    pub const PSI_DOT: usize = 5;
}

/// The robot's state [x, ẋ, θ, θ̇, ψ, ψ̇] in m, m/s, rad, rad/s, rad, rad/s.
pub type State = [f64; 6];

/// An external generalized force τ_ext = [F_x (N), T_θ (N·m), T_ψ (N·m)]: the disturbances.
pub type GeneralizedForce = [f64; 3];

/// Whether every component is finite.
#[inline]
pub fn all_finite<const N: usize>(values: &[f64; N]) -> bool {
    values.iter().all(|v| v.is_finite())
}

/// The matrices of eq. 2 at one state, in the block structure the dynamics use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelMatrices {
    /// Mass matrix entries m11, m12 (= m21), m22, m33.
    pub m11: f64,
    pub m12: f64,
    pub m22: f64,
    pub m33: f64,
    /// Coriolis/centrifugal matrix C, row-major.
    pub c: [[f64; 3]; 3],
    /// Damping matrix D, row-major.
    pub d: [[f64; 3]; 3],
    /// Gravity vector G.
    pub gravity: [f64; 3],
    /// Input matrix B (columns i_L, i_R).
    pub b: [[f64; 2]; 3],
}

/// The control-affine form ẍ = f1 + g1 u1, θ̈ = f2 + g2 u1, ψ̈ = f3 + g3 u2 with the paper's
/// virtual inputs u1 = i_L + i_R and u2 = i_R − i_L.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlAffine {
    /// f = M⁻¹(−(C + D) q̇ − G): the drift, m/s², rad/s², rad/s².
    pub f: [f64; 3],
    /// (g1, g2, g3), read off M⁻¹B: acceleration per ampere of u1 (g1, g2) and of u2 (g3).
    pub g: [f64; 3],
}

impl RobotParams {
    /// I3 − I1 − m_B l², the inertia difference that drives the pitch/yaw coupling.
    #[inline]
    fn yaw_pitch_coupling(&self) -> f64 {
        self.i3 - self.i1 - self.m_b * self.l * self.l
    }

    /// The matrices of eq. 2 at state `s`.
    pub fn matrices(&self, s: &State) -> ModelMatrices {
        let (sin_t, cos_t) = libm::sincos(s[idx::THETA]);
        let theta_dot = s[idx::THETA_DOT];
        let psi_dot = s[idx::PSI_DOT];
        let r2 = self.r * self.r;
        let coupling = self.yaw_pitch_coupling();
        let mbl = self.m_b * self.l;

        let m11 = self.m_b + 2.0 * self.m_w + 2.0 * self.j / r2;
        let m12 = mbl * cos_t;
        let m22 = self.i2 + mbl * self.l;
        let m33 = self.i3 + 2.0 * self.k + (self.m_w + self.j / r2) * self.d * self.d / 2.0
            - coupling * sin_t * sin_t;

        let c = [
            [0.0, -mbl * theta_dot * sin_t, -mbl * psi_dot * sin_t],
            [0.0, 0.0, coupling * psi_dot * sin_t * cos_t],
            [
                mbl * psi_dot * sin_t,
                -coupling * psi_dot * sin_t * cos_t,
                -coupling * theta_dot * sin_t * cos_t,
            ],
        ];
        let ca = self.c_alpha;
        let d = [
            [2.0 * ca / r2, -2.0 * ca / self.r, 0.0],
            [-2.0 * ca / self.r, 2.0 * ca, 0.0],
            [0.0, 0.0, self.d * self.d * ca / (2.0 * r2)],
        ];
        let gravity = [0.0, -mbl * self.g * sin_t, 0.0];
        let km_r = self.k_m / self.r;
        let yaw_arm = self.k_m * self.d / (2.0 * self.r);
        let b = [[km_r, km_r], [-self.k_m, -self.k_m], [-yaw_arm, yaw_arm]];
        ModelMatrices {
            m11,
            m12,
            m22,
            m33,
            c,
            d,
            gravity,
            b,
        }
    }

    /// The state-independent part of eq. 2, computed once per integration step or control
    /// step instead of once per evaluation (it holds every division by r and by r²).
    #[inline]
    pub fn constants(&self) -> ModelConstants {
        let r2 = self.r * self.r;
        let mbl = self.m_b * self.l;
        ModelConstants {
            mbl,
            coupling: self.yaw_pitch_coupling(),
            m11: self.m_b + 2.0 * self.m_w + 2.0 * self.j / r2,
            m22: self.i2 + mbl * self.l,
            m33_upright: self.i3 + 2.0 * self.k + (self.m_w + self.j / r2) * self.d * self.d / 2.0,
            d11: 2.0 * self.c_alpha / r2,
            d12: -2.0 * self.c_alpha / self.r,
            d22: 2.0 * self.c_alpha,
            d33: self.d * self.d * self.c_alpha / (2.0 * r2),
            force_per_amp: self.k_m / self.r,
            torque_per_amp: self.k_m,
            yaw_torque_per_amp: self.k_m * self.d / (2.0 * self.r),
            gravity_torque: mbl * self.g,
        }
    }

    /// q̈ = M⁻¹(Bτ + τ_ext − (C + D) q̇ − G), the forward dynamics.
    pub fn accelerations(
        &self,
        s: &State,
        currents: [f64; 2],
        external: &GeneralizedForce,
    ) -> [f64; 3] {
        self.constants().accelerations(s, currents, external)
    }

    /// The full state derivative ṡ for RK4.
    pub fn state_derivative(
        &self,
        s: &State,
        currents: [f64; 2],
        external: &GeneralizedForce,
    ) -> State {
        self.constants().state_derivative(s, currents, external)
    }

    /// f and g of the control-affine form at state `s`, computed from the matrices (the paper's
    /// printed eq. 3 has a wrong f2, so it is deliberately not transcribed).
    pub fn control_affine(&self, s: &State) -> ControlAffine {
        self.constants().control_affine(s)
    }

    /// Total mechanical energy ½ q̇ᵀ M q̇ + m_B g l cos θ, J. It never increases without input
    /// when cα > 0 and is conserved when cα = 0: the model tests rest on that.
    pub fn energy(&self, s: &State) -> f64 {
        let mats = self.matrices(s);
        let [xd, td, pd] = velocities(s);
        let kinetic = 0.5 * (mats.m11 * xd * xd + 2.0 * mats.m12 * xd * td + mats.m22 * td * td)
            + 0.5 * mats.m33 * pd * pd;
        kinetic + self.m_b * self.g * self.l * libm::cos(s[idx::THETA])
    }

    /// The linearization at upright rest (θ = 0, q̇ = 0), where C vanishes (it is quadratic in
    /// the velocities) and G ≈ −m_B g l θ.
    pub fn upright_linearization(&self) -> UprightLinearization {
        let upright = [0.0; 6];
        let mats = self.matrices(&upright);
        let gravity_stiffness = self.m_b * self.g * self.l;
        // ∂(M⁻¹ rhs)/∂θ with rhs = [0, m_B g l θ]: the gravity column.
        let by_theta = mats.solve([0.0, gravity_stiffness, 0.0]);
        // ∂/∂ẋ and ∂/∂θ̇ through the damping only.
        let by_x_dot = mats.solve([-mats.d[0][0], -mats.d[1][0], 0.0]);
        let by_theta_dot = mats.solve([-mats.d[0][1], -mats.d[1][1], 0.0]);
        let affine = self.control_affine(&upright);
        UprightLinearization {
            pitch_a: [
                [0.0, 1.0, 0.0, 0.0],
                [0.0, by_x_dot[0], by_theta[0], by_theta_dot[0]],
                [0.0, 0.0, 0.0, 1.0],
                [0.0, by_x_dot[1], by_theta[1], by_theta_dot[1]],
            ],
            pitch_b: [0.0, affine.g[0], 0.0, affine.g[1]],
            yaw_a_psi: -mats.d[2][2] / mats.m33,
            yaw_b_psi: affine.g[2],
            g: affine.g,
            f_theta: [by_theta[0], by_theta[1]],
        }
    }
}

/// The state-independent constants of eq. 2 and the dynamics written out entry by entry.
///
/// [`RobotParams::matrices`] states eq. 2 as matrices (the reference, used by the energy and
/// skew checks); this is the same equation with the zero entries dropped and the constants
/// hoisted, which the integrator calls four times per substep. A test checks the two agree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelConstants {
    mbl: f64,
    coupling: f64,
    m11: f64,
    m22: f64,
    /// m33 at θ = 0; m33(θ) = m33_upright − coupling·sin²θ.
    m33_upright: f64,
    d11: f64,
    d12: f64,
    d22: f64,
    d33: f64,
    /// K_m/r: forward force per ampere of u1.
    force_per_amp: f64,
    /// K_m: pitch reaction torque per ampere of u1.
    torque_per_amp: f64,
    /// K_m d/(2r): yaw torque per ampere of u2.
    yaw_torque_per_amp: f64,
    /// m_B g l.
    gravity_torque: f64,
}

impl ModelConstants {
    /// q̈ = M⁻¹(Bτ + τ_ext − (C + D) q̇ − G).
    #[inline(always)]
    pub fn accelerations(
        &self,
        s: &State,
        currents: [f64; 2],
        external: &GeneralizedForce,
    ) -> [f64; 3] {
        let (sin_t, cos_t) = libm::sincos(s[idx::THETA]);
        self.accelerations_at(s, sin_t, cos_t, currents, external)
    }

    /// [`ModelConstants::accelerations`] with sin θ and cos θ already known.
    #[inline(always)]
    fn accelerations_at(
        &self,
        s: &State,
        sin_t: f64,
        cos_t: f64,
        currents: [f64; 2],
        external: &GeneralizedForce,
    ) -> [f64; 3] {
        let (x_dot, theta_dot, psi_dot) = (s[idx::X_DOT], s[idx::THETA_DOT], s[idx::PSI_DOT]);
        let u1 = currents[0] + currents[1];
        let u2 = currents[1] - currents[0];
        let m12 = self.mbl * cos_t;
        let m33 = minus_tiny_product(self.m33_upright, self.coupling * sin_t, sin_t);
        let coupling_sc = self.coupling * sin_t * cos_t;
        // Rows of Bτ + τ_ext − (C + D)q̇ − G, with c12 = −m_B l θ̇ sinθ, c13 = −m_B l ψ̇ sinθ,
        // c23 = coupling ψ̇ sinθ cosθ, c31 = m_B l ψ̇ sinθ, c32 = −coupling ψ̇ sinθ cosθ,
        // c33 = −coupling θ̇ sinθ cosθ and G2 = −m_B g l sinθ.
        let rhs_x = self.force_per_amp * u1 + external[0]
            - (self.d11 * x_dot
                + minus_tiny_product(self.d12, self.mbl * theta_dot, sin_t) * theta_dot
                - self.mbl * psi_dot * sin_t * psi_dot);
        let rhs_theta = -self.torque_per_amp * u1 + external[1]
            - (self.d12 * x_dot + self.d22 * theta_dot + coupling_sc * psi_dot * psi_dot)
            + self.gravity_torque * sin_t;
        let rhs_psi = self.yaw_torque_per_amp * u2 + external[2]
            - (self.mbl * psi_dot * sin_t * x_dot - coupling_sc * psi_dot * theta_dot
                + minus_tiny_product(self.d33, coupling_sc, theta_dot) * psi_dot);
        let det = self.m11 * self.m22 - m12 * m12;
        [
            (self.m22 * rhs_x - m12 * rhs_theta) / det,
            (self.m11 * rhs_theta - m12 * rhs_x) / det,
            rhs_psi / m33,
        ]
    }

    /// ṡ = [ẋ, ẍ, θ̇, θ̈, ψ̇, ψ̈].
    #[inline(always)]
    pub fn state_derivative(
        &self,
        s: &State,
        currents: [f64; 2],
        external: &GeneralizedForce,
    ) -> State {
        let acc = self.accelerations(s, currents, external);
        [
            s[idx::X_DOT],
            acc[0],
            s[idx::THETA_DOT],
            acc[1],
            s[idx::PSI_DOT],
            acc[2],
        ]
    }

    /// f = q̈ with zero input; g = M⁻¹B per ampere of u1 (x, θ rows) and u2 (ψ row).
    #[inline]
    pub fn control_affine(&self, s: &State) -> ControlAffine {
        let (sin_t, cos_t) = libm::sincos(s[idx::THETA]);
        let f = self.accelerations_at(s, sin_t, cos_t, [0.0, 0.0], &[0.0; 3]);
        let m12 = self.mbl * cos_t;
        let m33 = self.m33_upright - self.coupling * sin_t * sin_t;
        let det = self.m11 * self.m22 - m12 * m12;
        let (bx, btheta) = (self.force_per_amp, -self.torque_per_amp);
        ControlAffine {
            f,
            g: [
                (self.m22 * bx - m12 * btheta) / det,
                (self.m11 * btheta - m12 * bx) / det,
                self.yaw_torque_per_amp / m33,
            ],
        }
    }
}

/// Below this magnitude both factors of a product are "settled": their product is under
/// 1e-300, zero or subnormal.
const TINY: f64 = 1e-150;

/// `c − a·b`, exactly as written, without multiplying two settled numbers.
///
/// A robot at rest without noise decays towards zero state for ever; once θ and θ̇ are below
/// about 1e-154 their products underflow, and every underflowing multiplication takes the
/// CPU's slow path (measured: a settled noise-free run stepped 3.5–3.9× slower after 300 s).
/// When |a|, |b| < 1e-150 the product is below 1e-300 in magnitude, which is less than half a
/// unit in the last place of any |c| > 1e-280, so `c − a·b` rounds to `c` itself: returning `c`
/// is the same bits, and the product is never formed. NaN fails the comparisons and takes the
/// written path.
///
/// The settled case multiplies by zero instead of branching: the compiler computes both arms
/// of a branch this cheap and keeps the underflow (measured). The zero is made by masking b's
/// bits, which the compiler cannot turn back into a product of a and b; `a · 0` is ±0, never
/// slow, and `c − ±0 = c`.
#[inline(always)]
fn minus_tiny_product(c: f64, a: f64, b: f64) -> f64 {
    let settled = a.abs() < TINY && b.abs() < TINY && c.abs() > 1e-280;
    let mask = (settled as u64).wrapping_sub(1);
    c - a * f64::from_bits(b.to_bits() & mask)
}

/// The model linearized at upright rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UprightLinearization {
    /// A of (x, ẋ, θ, θ̇) with input u1.
    pub pitch_a: [[f64; 4]; 4],
    /// B of (x, ẋ, θ, θ̇) with input u1.
    pub pitch_b: [f64; 4],
    /// a_ψ of the yaw model ψ̈ = a_ψ ψ̇ + b_ψ u2, 1/s.
    pub yaw_a_psi: f64,
    /// b_ψ of the yaw model, rad/s² per A.
    pub yaw_b_psi: f64,
    /// (g1, g2, g3) at upright.
    pub g: [f64; 3],
    /// (A1, A2) = (∂f1/∂θ, ∂f2/∂θ) at upright, the gravity terms of the zero dynamics.
    pub f_theta: [f64; 2],
}

impl ModelMatrices {
    /// M⁻¹ v for the block-diagonal M, the 2×2 block in closed form.
    #[inline]
    fn solve(&self, v: [f64; 3]) -> [f64; 3] {
        let det = self.m11 * self.m22 - self.m12 * self.m12;
        [
            (self.m22 * v[0] - self.m12 * v[1]) / det,
            (self.m11 * v[1] - self.m12 * v[0]) / det,
            v[2] / self.m33,
        ]
    }
}

#[inline]
fn velocities(s: &State) -> [f64; 3] {
    [s[idx::X_DOT], s[idx::THETA_DOT], s[idx::PSI_DOT]]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `accelerations_at` as it was written before the settled-product guard.
    fn unguarded(m: &ModelConstants, s: &State, currents: [f64; 2], ext: &[f64; 3]) -> [f64; 3] {
        let (sin_t, cos_t) = libm::sincos(s[idx::THETA]);
        let (x_dot, theta_dot, psi_dot) = (s[idx::X_DOT], s[idx::THETA_DOT], s[idx::PSI_DOT]);
        let u1 = currents[0] + currents[1];
        let u2 = currents[1] - currents[0];
        let m12 = m.mbl * cos_t;
        let m33 = m.m33_upright - m.coupling * sin_t * sin_t;
        let coupling_sc = m.coupling * sin_t * cos_t;
        let rhs_x = m.force_per_amp * u1 + ext[0]
            - (m.d11 * x_dot + (m.d12 - m.mbl * theta_dot * sin_t) * theta_dot
                - m.mbl * psi_dot * sin_t * psi_dot);
        let rhs_theta = -m.torque_per_amp * u1 + ext[1]
            - (m.d12 * x_dot + m.d22 * theta_dot + coupling_sc * psi_dot * psi_dot)
            + m.gravity_torque * sin_t;
        let rhs_psi = m.yaw_torque_per_amp * u2 + ext[2]
            - (m.mbl * psi_dot * sin_t * x_dot - coupling_sc * psi_dot * theta_dot
                + (m.d33 - coupling_sc * theta_dot) * psi_dot);
        let det = m.m11 * m.m22 - m12 * m12;
        [
            (m.m22 * rhs_x - m12 * rhs_theta) / det,
            (m.m11 * rhs_theta - m12 * rhs_x) / det,
            rhs_psi / m33,
        ]
    }

    #[test]
    fn the_settled_product_guard_changes_no_bit() {
        let m = RobotParams::default().constants();
        // Settled, nearly settled, at the guard's edge, ordinary, and not finite.
        let magnitudes = [
            0.0, 5e-324, 1e-310, 1e-200, 1.1e-150, 1e-150, 9.9e-151, 1e-100, 1e-3, 0.3, 2.0,
        ];
        let mut checked = 0;
        for &a in &magnitudes {
            for &b in &magnitudes {
                for sign in [1.0, -1.0] {
                    for s in [
                        [0.0, a, sign * b, a, 0.0, 0.0],
                        [1.0, -a, b, sign * a, 0.2, b],
                        [0.0, b, a, -b, 0.0, sign * a],
                        [a, a, sign * a, a, a, a],
                    ] {
                        for currents in [[0.0, 0.0], [a, -b], [0.5, 0.25]] {
                            let got = m.accelerations(&s, currents, &[0.0, 0.0, 0.0]);
                            let want = unguarded(&m, &s, currents, &[0.0, 0.0, 0.0]);
                            for i in 0..3 {
                                assert_eq!(got[i].to_bits(), want[i].to_bits(), "{s:?} {i}");
                            }
                            checked += 1;
                        }
                    }
                }
            }
        }
        assert!(checked > 2000);
        let nan = [0.0, f64::NAN, 1e-200, 1e-200, 0.0, 0.0];
        assert!(m.accelerations(&nan, [0.0, 0.0], &[0.0; 3])[0].is_nan());
    }
}
