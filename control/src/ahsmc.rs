//! Adaptive hierarchical sliding-mode control (the paper's section 3.3): the HSMC law with the
//! drift f replaced by the output of three RBF networks that learn it online (eq. 37). The
//! input gains g stay nominal.

use crate::controller::{
    finish, inputs_are_finite, ControlOutput, Controller, Diagnostics, TrackingErrors,
    WheelCurrents,
};
use crate::gains::{AhsmcGains, EstimateForm, ZeroDynamics};
use crate::hsmc::{
    require, require_i_max, sliding_mode_law, validate_law, ControllerBuildError, SurfacePolicy,
};
use crate::model::State;
use crate::rbf::{RbfLayoutError, RbfNetwork};
use crate::reference::Reference;
use crate::robot::RobotParams;

/// The default node capacity: enough for every shipped layout, small enough (≈ 20 KiB) to
/// live on a thread's stack.
pub const DEFAULT_NODE_CAPACITY: usize = 256;

/// AHSMC with room for up to `CAP` RBF nodes per network.
#[derive(Debug, Clone)]
pub struct Ahsmc<const CAP: usize = DEFAULT_NODE_CAPACITY> {
    robot: RobotParams,
    gains: AhsmcGains,
    i_max: f64,
    network: RbfNetwork<CAP>,
    /// Ŵ1, Ŵ2, Ŵ3: the output weights of the three networks (they share the hidden layer).
    weights: [[f64; CAP]; 3],
    /// Scratch for h, kept here so a step touches no fresh stack array of CAP values.
    activations: [f64; CAP],
    /// ‖Ŵ_k‖ after the last update (the update computes them anyway).
    norms: [f64; 3],
    zero_dynamics: ZeroDynamics,
}

impl<const CAP: usize> Ahsmc<CAP> {
    /// Build the controller for the nominal `robot` with all weights at zero.
    pub fn new(
        robot: RobotParams,
        gains: AhsmcGains,
        i_max: f64,
        policy: SurfacePolicy,
    ) -> Result<Self, ControllerBuildError> {
        let zero_dynamics = validate_law(&robot, &gains.law, policy)?;
        require_i_max(i_max)?;
        let non_negative = "finite and >= 0";
        for (name, value) in [
            ("f1", gains.learning_rates[0]),
            ("f2", gains.learning_rates[1]),
            ("f3", gains.learning_rates[2]),
            ("alpha", gains.alpha),
            ("sigma", gains.sigma),
        ] {
            require(name, value, non_negative, value >= 0.0)?;
        }
        let max = gains.weight_norm_max;
        if max.is_nan() || max <= 0.0 {
            return Err(ControllerBuildError::InvalidGain {
                name: "weight_norm_max",
                value: max,
                allowed: "> 0 (inf disables the projection)",
            });
        }
        let network = RbfNetwork::new(&gains.rbf).map_err(|err| match err {
            RbfLayoutError::TooManyNodes {
                requested,
                capacity,
            } => ControllerBuildError::TooManyNodes {
                requested,
                capacity,
            },
            RbfLayoutError::NoNodes => ControllerBuildError::InvalidGain {
                name: "rbf.nodes",
                value: 0.0,
                allowed: ">= 1",
            },
            RbfLayoutError::EmptyRange { lo, hi, .. } => ControllerBuildError::InvalidGain {
                name: "rbf.hi",
                value: hi - lo,
                allowed: "hi - lo finite and > 0 in every dimension",
            },
            RbfLayoutError::InvalidWidthFactor { b } => ControllerBuildError::InvalidGain {
                name: "rbf.b",
                value: b,
                allowed: "finite and > 0",
            },
        })?;
        Ok(Ahsmc {
            robot,
            gains,
            i_max,
            network,
            weights: [[0.0; CAP]; 3],
            activations: [0.0; CAP],
            norms: [0.0; 3],
            zero_dynamics,
        })
    }

    pub fn gains(&self) -> &AhsmcGains {
        &self.gains
    }

    /// The zero dynamics of the configured surface (for start-up reports).
    pub fn zero_dynamics(&self) -> &ZeroDynamics {
        &self.zero_dynamics
    }

    /// ‖Ŵ_k‖ of each network.
    pub fn weight_norms(&self) -> [f64; 3] {
        self.norms
    }

    /// Forward-Euler step of eq. 37 with the leakage corrected to σ on the third line, then
    /// projection of each Ŵ_k onto the configured ball. Returns whether any was projected.
    fn adapt(&mut self, sliding_s: f64, sliding_s3: f64, dt: f64) -> bool {
        let mut projected = false;
        let l = self.network.nodes();
        let g = &self.gains;
        let drive = [
            g.law.lambda1 * sliding_s,
            g.law.beta1 * sliding_s,
            sliding_s3,
        ];
        let leakage = [
            g.alpha * sliding_s.abs(),
            g.alpha * sliding_s.abs(),
            g.sigma * sliding_s3.abs(),
        ];
        for k in 0..3 {
            let rate = dt * g.learning_rates[k];
            let w = &mut self.weights[k];
            let mut norm_squared = 0.0;
            for (wi, hi) in w.iter_mut().zip(self.activations.iter()).take(l) {
                *wi += rate * (drive[k] * hi - leakage[k] * *wi);
                norm_squared += *wi * *wi;
            }
            let mut norm = libm::sqrt(norm_squared);
            if norm > g.weight_norm_max {
                projected = true;
                let scale = g.weight_norm_max / norm;
                for wi in w.iter_mut().take(l) {
                    *wi *= scale;
                }
                norm = g.weight_norm_max;
            }
            self.norms[k] = norm;
        }
        projected
    }
}

impl<const CAP: usize> Controller for Ahsmc<CAP> {
    fn step(&mut self, state: &State, reference: &Reference, dt: f64) -> ControlOutput {
        if !inputs_are_finite(state, reference, dt) {
            return ControlOutput::rejected_input();
        }
        let z = [state[0], state[2], state[4], state[1], state[3], state[5]];
        self.network.activations(&z, &mut self.activations);
        let l = self.network.nodes();
        let mut learned = [0.0; 3];
        for (out, w) in learned.iter_mut().zip(self.weights.iter()) {
            *out = w[..l]
                .iter()
                .zip(self.activations[..l].iter())
                .map(|(wi, hi)| wi * hi)
                .sum();
        }
        let nominal = self.robot.control_affine(state);
        let f_hat = match self.gains.form {
            EstimateForm::Paper => learned,
            EstimateForm::Residual => [
                nominal.f[0] + learned[0],
                nominal.f[1] + learned[1],
                nominal.f[2] + learned[2],
            ],
        };
        let errors = TrackingErrors::new(state, reference);
        let law = sliding_mode_law(&self.gains.law, &f_hat, &nominal.g, &errors, reference);
        let diagnostics = Diagnostics {
            sliding_s: law.sliding_s,
            sliding_s3: law.sliding_s3,
            f_hat,
            f_nominal: nominal.f,
            ..Diagnostics::EMPTY
        };
        let mut output = finish(
            WheelCurrents::from_virtual(law.u1, law.u2),
            self.i_max,
            diagnostics,
        );
        // The command above used the pre-update weights, as the paper's discrete form does.
        // A non-finite surface must not poison the weights for every later step.
        if law.sliding_s.is_finite() && law.sliding_s3.is_finite() {
            output.diagnostics.weights_projected = self.adapt(law.sliding_s, law.sliding_s3, dt);
        }
        output.diagnostics.weight_norms = self.weight_norms();
        output
    }

    fn reset(&mut self) {
        self.weights = [[0.0; CAP]; 3];
        self.norms = [0.0; 3];
    }

    fn name(&self) -> &'static str {
        "ahsmc"
    }
}
