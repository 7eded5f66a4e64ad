//! LQR on the model linearized at upright: what most practitioners run, shipped as the
//! baseline. Two decoupled loops, (x, ẋ, θ, θ̇) with u1 and (ψ, ψ̇) with u2; the gains come
//! from the Riccati equations solved when the controller is built.

use nalgebra::{SMatrix, SVector};

use crate::controller::{
    finish, inputs_are_finite, ControlOutput, Controller, Diagnostics, TrackingErrors,
    WheelCurrents,
};
use crate::gains::LqrWeights;
use crate::hsmc::{require, require_i_max, require_robot, ControllerBuildError};
use crate::model::State;
use crate::reference::Reference;
use crate::riccati::{solve_care_2, solve_care_4};
use crate::robot::RobotParams;

/// State-feedback LQR with a yaw feedforward.
#[derive(Debug, Clone)]
pub struct Lqr {
    /// u1 = −K_pitch [e1, e2, e3, e4].
    pitch_gain: [f64; 4],
    /// u2 = −K_yaw [e5, e6] + feedforward.
    yaw_gain: [f64; 2],
    /// ψ̈ = a_ψ ψ̇ + b_ψ u2, the linear yaw model the feedforward inverts.
    yaw_a_psi: f64,
    yaw_b_psi: f64,
    i_max: f64,
    /// The weights the gains were solved for, for reports.
    weights: LqrWeights,
}

impl Lqr {
    /// Linearize `robot` at upright and solve both Riccati equations.
    pub fn new(
        robot: RobotParams,
        weights: LqrWeights,
        i_max: f64,
    ) -> Result<Self, ControllerBuildError> {
        require_robot(&robot)?;
        require_i_max(i_max)?;
        let psd = "finite and >= 0";
        for (name, value) in [
            ("q_pitch[0]", weights.q_pitch[0]),
            ("q_pitch[1]", weights.q_pitch[1]),
            ("q_pitch[2]", weights.q_pitch[2]),
            ("q_pitch[3]", weights.q_pitch[3]),
            ("q_yaw[0]", weights.q_yaw[0]),
            ("q_yaw[1]", weights.q_yaw[1]),
        ] {
            require(name, value, psd, value >= 0.0)?;
        }
        require(
            "r_pitch",
            weights.r_pitch,
            "finite and > 0",
            weights.r_pitch > 0.0,
        )?;
        require(
            "r_yaw",
            weights.r_yaw,
            "finite and > 0",
            weights.r_yaw > 0.0,
        )?;

        let lin = robot.upright_linearization();
        let a = SMatrix::<f64, 4, 4>::from_fn(|i, j| lin.pitch_a[i][j]);
        let b = SVector::<f64, 4>::from_column_slice(&lin.pitch_b);
        let q = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from_column_slice(&weights.q_pitch));
        let p = solve_care_4(&a, &b, &q, weights.r_pitch)
            .map_err(|_| ControllerBuildError::NoStabilizingSolution { subsystem: "pitch" })?;
        let k = b.transpose() * p / weights.r_pitch;

        let a_yaw = SMatrix::<f64, 2, 2>::new(0.0, 1.0, 0.0, lin.yaw_a_psi);
        let b_yaw = SVector::<f64, 2>::new(0.0, lin.yaw_b_psi);
        let q_yaw =
            SMatrix::<f64, 2, 2>::from_diagonal(&SVector::from_column_slice(&weights.q_yaw));
        let p_yaw = solve_care_2(&a_yaw, &b_yaw, &q_yaw, weights.r_yaw)
            .map_err(|_| ControllerBuildError::NoStabilizingSolution { subsystem: "yaw" })?;
        let k_yaw = b_yaw.transpose() * p_yaw / weights.r_yaw;

        Ok(Lqr {
            pitch_gain: [k[0], k[1], k[2], k[3]],
            yaw_gain: [k_yaw[0], k_yaw[1]],
            yaw_a_psi: lin.yaw_a_psi,
            yaw_b_psi: lin.yaw_b_psi,
            i_max,
            weights,
        })
    }

    /// K of the pitch loop, for (x, ẋ, θ, θ̇).
    pub fn pitch_gain(&self) -> [f64; 4] {
        self.pitch_gain
    }

    /// K of the yaw loop, for (ψ, ψ̇).
    pub fn yaw_gain(&self) -> [f64; 2] {
        self.yaw_gain
    }

    pub fn weights(&self) -> &LqrWeights {
        &self.weights
    }
}

impl Controller for Lqr {
    fn step(&mut self, state: &State, reference: &Reference, dt: f64) -> ControlOutput {
        if !inputs_are_finite(state, reference, dt) {
            return ControlOutput::rejected_input();
        }
        let e = TrackingErrors::new(state, reference);
        let k = &self.pitch_gain;
        let u1 = -(k[0] * e.e1 + k[1] * e.e2 + k[2] * e.e3 + k[3] * e.e4);
        let feedforward =
            (reference.psi_d_ddot - self.yaw_a_psi * reference.psi_d_dot) / self.yaw_b_psi;
        let u2 = -(self.yaw_gain[0] * e.e5 + self.yaw_gain[1] * e.e6) + feedforward;
        finish(
            WheelCurrents::from_virtual(u1, u2),
            self.i_max,
            Diagnostics::EMPTY,
        )
    }

    fn reset(&mut self) {}

    fn name(&self) -> &'static str {
        "lqr"
    }
}
