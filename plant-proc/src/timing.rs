//! The one definition of controller time that every loop in the project shares.
//!
//! The offline simulator and the daemon running in lockstep with the plant process must hand
//! their controllers bit-identical reference times and periods, or their trajectories drift
//! apart in the last bits and then visibly. Both derive them here from integer nanoseconds
//! through [`balance_control::time::seconds_from_ns`]; no loop may accumulate `t += dt` in
//! floating point.

use balance_control::time::seconds_from_ns;

/// The reference time at control step `step`, s: `seconds_from_ns(step · period_ns)`.
///
/// Step 0 is the first sample; the controller's reference at step k is `plan.at(this)`.
#[inline]
pub fn reference_time_s(step: u64, period_ns: u64) -> f64 {
    seconds_from_ns(step * period_ns)
}

/// The `dt` a controller is stepped with, s: `seconds_from_ns(period_ns)`.
#[inline]
pub fn control_dt_s(period_ns: u64) -> f64 {
    seconds_from_ns(period_ns)
}

/// The start of substep `substep` of control period `step`, ns: `step · period_ns +
/// substep · substep_ns`. Disturbances are evaluated at this instant.
#[inline]
pub fn substep_start_ns(step: u64, period_ns: u64, substep: u64, substep_ns: u64) -> u64 {
    step * period_ns + substep * substep_ns
}
