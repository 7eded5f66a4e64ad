//! What the three controllers share: the step interface, the output and its diagnostics, the
//! boundary-layer saturation and the current limit.

use crate::model::{all_finite, State};
use crate::reference::Reference;

/// Wheel currents (i_L, i_R), A.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelCurrents {
    pub left_a: f64,
    pub right_a: f64,
}

/// One of the two wheels. Eq. 2 orders its input columns [i_L, i_R]; looking along +x (the
/// robot's forward direction), the left wheel is on the left.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Wheel {
    Left,
    Right,
}

impl Wheel {
    /// Both wheels, left first (the order of eq. 2's input columns).
    pub const BOTH: [Wheel; 2] = [Wheel::Left, Wheel::Right];

    /// `left` or `right`, as the command lines and the reports spell it.
    pub const fn name(self) -> &'static str {
        match self {
            Wheel::Left => "left",
            Wheel::Right => "right",
        }
    }

    /// The wheel on the other side.
    pub const fn other(self) -> Wheel {
        match self {
            Wheel::Left => Wheel::Right,
            Wheel::Right => Wheel::Left,
        }
    }
}

impl WheelCurrents {
    /// `amps` in `wheel` and exactly zero in the other.
    #[inline]
    pub const fn only(wheel: Wheel, amps: f64) -> Self {
        match wheel {
            Wheel::Left => WheelCurrents {
                left_a: amps,
                right_a: 0.0,
            },
            Wheel::Right => WheelCurrents {
                left_a: 0.0,
                right_a: amps,
            },
        }
    }

    /// The current of `wheel`.
    #[inline]
    pub const fn of(&self, wheel: Wheel) -> f64 {
        match wheel {
            Wheel::Left => self.left_a,
            Wheel::Right => self.right_a,
        }
    }

    /// The safe state: no torque on either wheel.
    pub const ZERO: WheelCurrents = WheelCurrents {
        left_a: 0.0,
        right_a: 0.0,
    };

    /// From the paper's virtual inputs u1 = i_L + i_R and u2 = i_R − i_L.
    #[inline]
    pub fn from_virtual(u1: f64, u2: f64) -> Self {
        WheelCurrents {
            left_a: (u1 - u2) / 2.0,
            right_a: (u1 + u2) / 2.0,
        }
    }
}

/// What a controller reports beside its command, for telemetry and the paper's plots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Diagnostics {
    /// The hierarchical surface S = λ1 s1 + β1 s2 (NaN for LQR, which has none).
    pub sliding_s: f64,
    /// The yaw surface s3 = e6 + c3 e5 (NaN for LQR).
    pub sliding_s3: f64,
    /// The left current was clipped to ±i_max.
    pub saturated_left: bool,
    /// The right current was clipped to ±i_max.
    pub saturated_right: bool,
    /// The input (state, reference or dt) was not finite: the output is zero current.
    pub non_finite_input: bool,
    /// The law produced a non-finite value from finite input: the output is zero current.
    pub non_finite_output: bool,
    /// AHSMC projected its weights back onto the ‖Ŵ‖ ball after this step's update.
    pub weights_projected: bool,
    /// The estimate f̂ the law used (AHSMC); NaN where a controller has none.
    pub f_hat: [f64; 3],
    /// The nominal model's f at the sampled state (NaN for LQR).
    pub f_nominal: [f64; 3],
    /// ‖Ŵ_k‖ of each network (AHSMC); NaN elsewhere.
    pub weight_norms: [f64; 3],
}

impl Diagnostics {
    /// Diagnostics with nothing to report.
    pub const EMPTY: Diagnostics = Diagnostics {
        sliding_s: f64::NAN,
        sliding_s3: f64::NAN,
        saturated_left: false,
        saturated_right: false,
        non_finite_input: false,
        non_finite_output: false,
        weights_projected: false,
        f_hat: [f64::NAN; 3],
        f_nominal: [f64::NAN; 3],
        weight_norms: [f64::NAN; 3],
    };

    /// Whether the step fell back to zero current.
    pub fn is_safe_fallback(&self) -> bool {
        self.non_finite_input || self.non_finite_output
    }
}

/// One control step's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    pub currents: WheelCurrents,
    pub diagnostics: Diagnostics,
}

impl ControlOutput {
    /// Zero current, flagged as a rejected non-finite input.
    pub const fn rejected_input() -> Self {
        let mut diagnostics = Diagnostics::EMPTY;
        diagnostics.non_finite_input = true;
        ControlOutput {
            currents: WheelCurrents::ZERO,
            diagnostics,
        }
    }
}

/// The interface every controller implements. A step is total: it never panics and never
/// returns a non-finite current.
pub trait Controller {
    /// Compute the wheel currents for the sampled `state` and `reference`; `dt` is the control
    /// period in seconds (it drives the adaptation laws, not the law itself).
    fn step(&mut self, state: &State, reference: &Reference, dt: f64) -> ControlOutput;

    /// Forget everything learned (the RBF weights); a no-op for memoryless laws.
    fn reset(&mut self);

    /// Short lower-case name: "ahsmc", "hsmc" or "lqr".
    fn name(&self) -> &'static str;
}

/// The paper's eq. 30: v inside the unit boundary layer, sign(v) outside. It replaces sign()
/// everywhere to avoid chattering.
#[inline]
pub fn sat(v: f64) -> f64 {
    v.clamp(-1.0, 1.0)
}

/// Whether a step's inputs are usable; a controller answers zero current otherwise.
#[inline]
pub fn inputs_are_finite(state: &State, reference: &Reference, dt: f64) -> bool {
    all_finite(state) && reference.is_finite() && dt.is_finite() && dt > 0.0
}

/// Clip each current to ±i_max, reject non-finite values, and fill the diagnostics' flags.
/// The one place a law's raw output becomes a command.
pub fn finish(raw: WheelCurrents, i_max: f64, mut diagnostics: Diagnostics) -> ControlOutput {
    if !(raw.left_a.is_finite() && raw.right_a.is_finite()) {
        diagnostics.non_finite_output = true;
        return ControlOutput {
            currents: WheelCurrents::ZERO,
            diagnostics,
        };
    }
    diagnostics.saturated_left = raw.left_a.abs() > i_max;
    diagnostics.saturated_right = raw.right_a.abs() > i_max;
    ControlOutput {
        currents: WheelCurrents {
            left_a: raw.left_a.clamp(-i_max, i_max),
            right_a: raw.right_a.clamp(-i_max, i_max),
        },
        diagnostics,
    }
}

/// The paper's tracking errors e1..e6 (eq. 6, with e3 = x3 − θ_d as corrected).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingErrors {
    pub e1: f64,
    pub e2: f64,
    pub e3: f64,
    pub e4: f64,
    pub e5: f64,
    pub e6: f64,
}

impl TrackingErrors {
    /// Errors of `state` against `reference`.
    pub fn new(state: &State, reference: &Reference) -> Self {
        TrackingErrors {
            e1: state[0] - reference.x_d,
            e2: state[1] - reference.x_d_dot,
            e3: state[2] - reference.theta_d,
            e4: state[3] - reference.theta_d_dot,
            e5: state[4] - reference.psi_d,
            e6: state[5] - reference.psi_d_dot,
        }
    }
}
