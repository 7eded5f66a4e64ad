//! Hierarchical sliding-mode control (the paper's sections 3.1–3.2, errata applied): one
//! hierarchical surface S = λ1 s1 + β1 s2 steers forward motion and pitch with u1, a second
//! surface s3 steers yaw with u2.

use core::fmt;

use crate::controller::{
    finish, inputs_are_finite, sat, ControlOutput, Controller, Diagnostics, TrackingErrors,
    WheelCurrents,
};
use crate::gains::{check_surface, HsmcGains, UnstableSurfaceError, ZeroDynamics};
use crate::model::State;
use crate::reference::Reference;
use crate::robot::RobotParams;

/// Whether a constructor refuses gains whose sliding surface is unstable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SurfacePolicy {
    /// Refuse them (the default everywhere).
    RequireStable,
    /// Accept them: only for reproducing the paper's falling robot.
    AllowUnstable,
}

/// Why a controller could not be built. After construction a step cannot fail.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControllerBuildError {
    /// A gain is outside its allowed range.
    InvalidGain {
        name: &'static str,
        value: f64,
        allowed: &'static str,
    },
    /// The nominal robot is not physically meaningful.
    InvalidRobot { name: &'static str, value: f64 },
    /// The gains' sliding surface is unstable and the policy requires a stable one.
    UnstableSurface(UnstableSurfaceError),
    /// More RBF nodes than the controller's fixed capacity.
    TooManyNodes { requested: usize, capacity: usize },
    /// The Riccati equation of an LQR loop has no stabilizing solution.
    NoStabilizingSolution { subsystem: &'static str },
}

impl fmt::Display for ControllerBuildError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ControllerBuildError::InvalidGain {
                name,
                value,
                allowed,
            } => write!(
                f,
                "gain {name} = {value} is out of range; allowed {allowed}"
            ),
            ControllerBuildError::InvalidRobot { name, value } => write!(
                f,
                "robot parameter {name} = {value} is out of range; allowed finite and > 0"
            ),
            ControllerBuildError::UnstableSurface(err) => err.fmt(f),
            ControllerBuildError::TooManyNodes {
                requested,
                capacity,
            } => write!(
                f,
                "rbf.nodes = {requested} is out of range; allowed 1..={capacity} (the \
                 controller's fixed capacity)"
            ),
            ControllerBuildError::NoStabilizingSolution { subsystem } => write!(
                f,
                "the LQR Riccati equation of the {subsystem} loop has no stabilizing solution \
                 for these weights; Q must be positive semi-definite and R > 0"
            ),
        }
    }
}

/// Check a gain against its allowed range.
pub(crate) fn require(
    name: &'static str,
    value: f64,
    allowed: &'static str,
    ok: bool,
) -> Result<(), ControllerBuildError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(ControllerBuildError::InvalidGain {
            name,
            value,
            allowed,
        })
    }
}

pub(crate) fn require_robot(robot: &RobotParams) -> Result<(), ControllerBuildError> {
    match robot.first_invalid() {
        Some((name, value)) => Err(ControllerBuildError::InvalidRobot { name, value }),
        None => Ok(()),
    }
}

/// Validate the law's gains and, unless allowed otherwise, the stability of its surface.
/// Returns the zero dynamics so a caller can print the roots or warn about them.
pub fn validate_law(
    robot: &RobotParams,
    gains: &HsmcGains,
    policy: SurfacePolicy,
) -> Result<ZeroDynamics, ControllerBuildError> {
    require_robot(robot)?;
    let positive = "finite and > 0";
    let non_negative = "finite and >= 0";
    require("lambda1", gains.lambda1, positive, gains.lambda1 > 0.0)?;
    require("beta1", gains.beta1, positive, gains.beta1 > 0.0)?;
    require("c1", gains.c1, positive, gains.c1 > 0.0)?;
    require("c2", gains.c2, positive, gains.c2 > 0.0)?;
    require("k2", gains.k2, non_negative, gains.k2 >= 0.0)?;
    require("eta2", gains.eta2, non_negative, gains.eta2 >= 0.0)?;
    require("c3", gains.c3, positive, gains.c3 > 0.0)?;
    require("k3", gains.k3, non_negative, gains.k3 >= 0.0)?;
    require("eta3", gains.eta3, non_negative, gains.eta3 >= 0.0)?;
    match (check_surface(robot, gains), policy) {
        (Ok(zero_dynamics), _) => Ok(zero_dynamics),
        (Err(err), SurfacePolicy::AllowUnstable) => Ok(err.zero_dynamics),
        (Err(err), SurfacePolicy::RequireStable) => Err(ControllerBuildError::UnstableSurface(err)),
    }
}

pub(crate) fn require_i_max(i_max: f64) -> Result<(), ControllerBuildError> {
    require("i_max_a", i_max, "finite and > 0", i_max > 0.0)
}

/// The sliding-mode law for a given estimate `f` and input gains `g` (eqs. 24 and 29 with the
/// errata: k2 linear and η2 switching in u1; k3 switching and η3 linear in u2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawOutput {
    pub u1: f64,
    pub u2: f64,
    pub sliding_s: f64,
    pub sliding_s3: f64,
}

/// Evaluate the law.
#[inline]
pub fn sliding_mode_law(
    gains: &HsmcGains,
    f: &[f64; 3],
    g: &[f64; 3],
    e: &TrackingErrors,
    reference: &Reference,
) -> LawOutput {
    let s1 = gains.c1 * e.e1 + e.e2;
    let s2 = gains.c2 * e.e3 + e.e4;
    let sliding_s = gains.lambda1 * s1 + gains.beta1 * s2;
    let sliding_s3 = e.e6 + gains.c3 * e.e5;
    let input_gain = gains.lambda1 * g[0] + gains.beta1 * g[1];
    let equivalent = gains.lambda1 * f[0]
        + gains.beta1 * f[1]
        + gains.lambda1 * gains.c1 * e.e2
        + gains.beta1 * gains.c2 * e.e4;
    let reaching = gains.k2 * sliding_s + gains.eta2 * sat(sliding_s)
        - gains.lambda1 * reference.x_d_ddot
        - gains.beta1 * reference.theta_d_ddot;
    let u1 = -equivalent / input_gain - reaching / input_gain;
    let u2 = (-f[2] + reference.psi_d_ddot
        - gains.c3 * e.e6
        - gains.k3 * sat(sliding_s3)
        - gains.eta3 * sliding_s3)
        / g[2];
    LawOutput {
        u1,
        u2,
        sliding_s,
        sliding_s3,
    }
}

/// HSMC with f and g taken from the nominal model at the measured state.
#[derive(Debug, Clone)]
pub struct Hsmc {
    robot: RobotParams,
    gains: HsmcGains,
    i_max: f64,
}

impl Hsmc {
    /// Build the controller for the nominal `robot`; `i_max` clips each wheel current, A.
    pub fn new(
        robot: RobotParams,
        gains: HsmcGains,
        i_max: f64,
        policy: SurfacePolicy,
    ) -> Result<Self, ControllerBuildError> {
        validate_law(&robot, &gains, policy)?;
        require_i_max(i_max)?;
        Ok(Hsmc {
            robot,
            gains,
            i_max,
        })
    }

    pub fn gains(&self) -> &HsmcGains {
        &self.gains
    }
}

impl Controller for Hsmc {
    fn step(&mut self, state: &State, reference: &Reference, dt: f64) -> ControlOutput {
        if !inputs_are_finite(state, reference, dt) {
            return ControlOutput::rejected_input();
        }
        let nominal = self.robot.control_affine(state);
        let errors = TrackingErrors::new(state, reference);
        let law = sliding_mode_law(&self.gains, &nominal.f, &nominal.g, &errors, reference);
        let diagnostics = Diagnostics {
            sliding_s: law.sliding_s,
            sliding_s3: law.sliding_s3,
            f_hat: nominal.f,
            f_nominal: nominal.f,
            ..Diagnostics::EMPTY
        };
        finish(
            WheelCurrents::from_virtual(law.u1, law.u2),
            self.i_max,
            diagnostics,
        )
    }

    fn reset(&mut self) {}

    fn name(&self) -> &'static str {
        "hsmc"
    }
}
