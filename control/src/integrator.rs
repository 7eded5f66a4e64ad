//! Classical fourth-order Runge-Kutta with a fixed step: the plant's integrator, in the
//! simulator and in the plant process alike.

use crate::model::{GeneralizedForce, ModelConstants, State};
use crate::robot::RobotParams;

/// One RK4 step of length `h` seconds with the currents and the external force held constant
/// over the step (zero-order hold; the disturbance is evaluated at the start of the substep).
pub fn rk4_step(
    robot: &RobotParams,
    s: &State,
    currents: [f64; 2],
    external: &GeneralizedForce,
    h: f64,
) -> State {
    rk4_step_with(&robot.constants(), s, currents, external, h)
}

/// [`rk4_step`] with the model's constants computed once by the caller
/// ([`RobotParams::constants`]): the same arithmetic in the same order, so the same bits, without
/// the divisions by r and r² of every call. A plant that holds its robot fixed computes them
/// once in its constructor.
#[inline(always)]
pub fn rk4_step_with(
    model: &ModelConstants,
    s: &State,
    currents: [f64; 2],
    external: &GeneralizedForce,
    h: f64,
) -> State {
    let k1 = model.state_derivative(s, currents, external);
    let k2 = model.state_derivative(&offset(s, &k1, h / 2.0), currents, external);
    let k3 = model.state_derivative(&offset(s, &k2, h / 2.0), currents, external);
    let k4 = model.state_derivative(&offset(s, &k3, h), currents, external);
    let mut next = *s;
    for i in 0..6 {
        next[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    next
}

/// `substeps` RK4 steps of `h` with the currents and the external force held: the
/// integration of one control period, stepped exactly as that many [`rk4_step_with`] calls
/// (same arithmetic, same order, so the same bits). One loop that keeps the state in
/// registers; the plant and the benchmark's cost floor both integrate through it.
pub fn rk4_steps_with(
    model: &ModelConstants,
    s: &State,
    currents: [f64; 2],
    external: &GeneralizedForce,
    h: f64,
    substeps: u64,
) -> State {
    let mut state = *s;
    for _ in 0..substeps {
        state = rk4_step_with(model, &state, currents, external, h);
    }
    state
}

#[inline(always)]
fn offset(s: &State, k: &State, h: f64) -> State {
    let mut out = *s;
    for i in 0..6 {
        out[i] += h * k[i];
    }
    out
}
