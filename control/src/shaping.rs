//! Reference shaping: whatever trajectory an operator asks for, the controllers are handed a
//! reference whose rate and acceleration stay inside configured limits.
//!
//! A step of 100 m, or a heading of 1e7 rad, is a reference no balancing robot can follow:
//! the sliding surfaces see a huge position error, the law saturates both wheels at
//! `i_max` for hundreds of cycles, and the body falls. A body accelerates at a only by
//! leaning about atan(a/g) into the motion first, so a reference is followable when its
//! acceleration keeps that lean well inside what the controller can hold, and its rate
//! within what the robot may drive. The [`AxisShaper`] makes every reference so: it is a
//! discrete time-optimal second-order rate limiter (a double integrator steered by Han's
//! `fhan`, the discrete minimum-time synthesis function of the tracking differentiator, Han
//! 2009, "From PID to active disturbance rejection control", eq. 18) that follows the raw
//! trajectory's value, rate and acceleration as closely as the limits allow: it moves
//! toward a far target at the largest acceleration and rate allowed, brakes in time to stop
//! on it without overshoot, and, once it has caught up with a trajectory that is inside the
//! limits, follows it.
//!
//! Its three outputs are consistent with each other: the value advances by one period of
//! the rate and the rate by one period of the acceleration (the forward-Euler double
//! integrator `fhan` is the minimum-time control of), so the controllers' x_d, ẋ_d and ẍ_d
//! (and ψ's) describe one motion. The ends of the range are walls: the shaper brakes so as
//! to stop on them, and the value never leaves the range once inside (where braking stops
//! short of an end by `fhan`'s boundary layer, about 1e-7, the value is clipped to it).
//!
//! Like every step function of this crate, [`AxisShaper::step`] and [`ReferenceShaper::step`]
//! are total and allocate nothing: a non-finite target is treated as "stay where you are",
//! and every output is finite and within the limits whatever the input.

use crate::model::{idx, State};
use crate::reference::Reference;

/// The limits of one shaped axis: where the reference may be, how fast it may change and how
/// fast its rate may change. For x: m, m/s, m/s²; for ψ: rad, rad/s, rad/s².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisLimits {
    /// Lowest value the reference may take.
    pub min: f64,
    /// Highest value the reference may take.
    pub max: f64,
    /// Largest |rate|.
    pub rate_max: f64,
    /// Largest |acceleration|.
    pub accel_max: f64,
}

/// The limits of both shaped axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapingLimits {
    /// Forward position x: m, m/s, m/s².
    pub x: AxisLimits,
    /// Heading ψ: rad, rad/s, rad/s².
    pub psi: AxisLimits,
}

impl ShapingLimits {
    /// The defaults of the daemon's `limits.*` keys and of a scenario without `[limits]`,
    /// defined once here so that the daemon and the offline simulator shape alike (their
    /// lockstep runs must agree to the bit). Why each number, with config/robot.toml's robot:
    ///
    /// - x in ±100 m: a workspace of the lab's size; a setpoint outside it is refused.
    /// - ẋ ≤ 1 m/s: a walking pace.
    /// - ẍ ≤ 0.5 m/s²: to accelerate at a the body must lean by about atan(a/g) into the
    ///   motion, atan(0.5/9.81) = 2.9°, and to get there the wheels first roll the other way
    ///   (the zero dynamics of a wheeled pendulum), so the lean peaks higher when the
    ///   acceleration switches. Measured in the offline simulator with all three controllers:
    ///   5.7–6.2° for a 100 m move, 7.1–7.8° for the paper's 1 m step (whose acceleration
    ///   reverses at once, from +a to −a), at most 10.7° over 3000 arbitrary setpoint
    ///   sequences per controller (tests/tests/setpoint_shaping.rs, θ_d changes included): a
    ///   third of the 30° fall angle. 1 m/s² peaked at 12° on a single move. The wheels then
    ///   push (m_b + 2 m_w + 2 J/r²) a = (11.6 + 2.28 + 1.14) kg × 0.5 m/s² = 7.5 N, 0.75 N·m
    ///   at r = 0.1 m: 0.75 A of the 2 × 20 A the motors may carry (k_m = 1 N·m/A).
    /// - ψ in ±1e6 rad: the bound of a valid sample's heading (the daemon rejects a sample
    ///   beyond it as a sensor fault), so a reference never leads the robot there.
    /// - ψ̇ ≤ 2 rad/s: a third of a turn per second.
    /// - ψ̈ ≤ 5 rad/s²: the yaw inertia m33 = I3 + 2K + (m_w + J/r²) d²/2 = 0.237 kg·m² turns
    ///   at k_m d/(2r) / m33 = 4.0 rad/s² per ampere of i_R − i_L, so 5 rad/s² takes 1.25 A of
    ///   differential current, and it leaves the paper's ψ_d = 0.1 sin(2πt) (peak 3.95 rad/s²)
    ///   inside the limits. Turning barely tips the body: at 2 rad/s the pitch coupling
    ///   (I3 − I1 − m_b l²) ψ̇² sin θ cos θ is 0.3 N·m at a 6° lean, a tenth of gravity's
    ///   m_b g l sin θ = 2.7 N·m there.
    pub const DEFAULT: ShapingLimits = ShapingLimits {
        x: AxisLimits {
            min: -100.0,
            max: 100.0,
            rate_max: 1.0,
            accel_max: 0.5,
        },
        psi: AxisLimits {
            min: -1.0e6,
            max: 1.0e6,
            rate_max: 2.0,
            accel_max: 5.0,
        },
    };
}

/// Why a shaper cannot be built: a limit that is not finite, not positive or not ordered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ShaperBuildError {
    /// `min` is not below `max`, or either is not finite.
    Range { min: f64, max: f64 },
    /// The rate limit is not finite and positive.
    RateMax(f64),
    /// The acceleration limit is not finite and positive.
    AccelMax(f64),
    /// The period is not finite and positive.
    Period(f64),
}

impl core::fmt::Display for ShaperBuildError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            ShaperBuildError::Range { min, max } => {
                write!(f, "the range [{min}, {max}] is not a finite interval")
            }
            ShaperBuildError::RateMax(v) => write!(f, "rate limit {v} is not finite and > 0"),
            ShaperBuildError::AccelMax(v) => {
                write!(f, "acceleration limit {v} is not finite and > 0")
            }
            ShaperBuildError::Period(v) => write!(f, "period {v} s is not finite and > 0"),
        }
    }
}

/// One axis's shaped reference: its value, rate and acceleration now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shaped {
    pub value: f64,
    pub rate: f64,
    pub accel: f64,
    /// The raw target lay outside [min, max] and was held at the nearer end.
    pub held: bool,
}

/// A discrete time-optimal second-order rate limiter on one axis (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisShaper {
    limits: AxisLimits,
    /// The period the shaper advances by at every step, s.
    h: f64,
    value: f64,
    rate: f64,
}

impl AxisShaper {
    /// A shaper at rest at the nearest point of [min, max] to 0, advancing `period_s` per
    /// step.
    pub fn new(limits: AxisLimits, period_s: f64) -> Result<Self, ShaperBuildError> {
        let AxisLimits {
            min,
            max,
            rate_max,
            accel_max,
        } = limits;
        if !(min.is_finite() && max.is_finite() && min < max) {
            return Err(ShaperBuildError::Range { min, max });
        }
        if !(rate_max.is_finite() && rate_max > 0.0) {
            return Err(ShaperBuildError::RateMax(rate_max));
        }
        if !(accel_max.is_finite() && accel_max > 0.0) {
            return Err(ShaperBuildError::AccelMax(accel_max));
        }
        if !(period_s.is_finite() && period_s > 0.0) {
            return Err(ShaperBuildError::Period(period_s));
        }
        Ok(AxisShaper {
            limits,
            h: period_s,
            value: 0.0_f64.clamp(min, max),
            rate: 0.0,
        })
    }

    /// The limits it shapes to.
    pub fn limits(&self) -> &AxisLimits {
        &self.limits
    }

    /// Start again from `value` moving at `rate` (where the robot is): the reference then
    /// begins at the robot instead of jumping to the raw trajectory. The rate is clamped to
    /// the limit; a non-finite value or rate counts as 0. The value is kept as it is even
    /// outside [min, max]: the shaper then brings it back inside at the limited rate.
    pub fn reset(&mut self, value: f64, rate: f64) {
        self.value = if value.is_finite() { value } else { 0.0 };
        self.rate = if rate.is_finite() {
            rate.clamp(-self.limits.rate_max, self.limits.rate_max)
        } else {
            0.0
        };
    }

    /// The reference now, following the raw `target` = [value, rate, acceleration]; then
    /// advances one period. Total: a NaN target value holds the reference where it is (it
    /// brakes to rest), an infinite one is beyond the range (held at its end), and non-finite
    /// target derivatives count as 0.
    pub fn step(&mut self, target: [f64; 3]) -> Shaped {
        let AxisLimits {
            min,
            max,
            rate_max,
            accel_max,
        } = self.limits;
        let [raw_value, raw_rate, raw_accel] = target;
        let (goal, goal_rate, goal_accel, held) = if raw_value.is_nan() {
            (self.value.clamp(min, max), 0.0, 0.0, false)
        } else if raw_value < min || raw_value > max {
            // Held at the end of the range: a target that stands still there.
            (raw_value.clamp(min, max), 0.0, 0.0, true)
        } else {
            let finite_or_zero = |v: f64| if v.is_finite() { v } else { 0.0 };
            (
                raw_value,
                finite_or_zero(raw_rate).clamp(-rate_max, rate_max),
                finite_or_zero(raw_accel).clamp(-accel_max, accel_max),
                false,
            )
        };
        let h = self.h;
        // Error coordinates: e1' = e2, e2' = u − r̈, driven to 0 in minimum time.
        let e1 = self.value - goal;
        let e2 = self.rate - goal_rate;
        // The feedback plans its braking with the acceleration the target's own leaves it:
        // planned with all of accel_max, it would brake too late whenever the target itself
        // accelerates near the limit, and circle a sine at 90 % of the limit for ever (10 % of
        // the amplitude behind, measured) instead of catching up. A twentieth of the limit at
        // least keeps the boundary layer d = r h² from vanishing.
        let authority = (accel_max - goal_accel.abs()).max(accel_max / 20.0);
        let toward_goal = goal_accel + fhan(e1, e2, authority, h);
        let u = self.short_of_the_ends(toward_goal);
        let next_rate = (self.rate + h * u).clamp(-rate_max, rate_max);
        // The acceleration actually applied, after the rate limit, so that the three outputs
        // describe one motion: rate(k+1) = rate(k) + h·accel(k) (to rounding; the clamp only
        // takes off what rounding added).
        let accel = ((next_rate - self.rate) / h).clamp(-accel_max, accel_max);
        let out = Shaped {
            value: self.value,
            rate: self.rate,
            accel: if accel.is_finite() { accel } else { 0.0 },
            held,
        };
        let mut next_value = self.value + h * self.rate;
        if (min..=max).contains(&self.value) {
            // The braking above stops on an end to within the boundary layer of `fhan`
            // (1e-7 m, measured); a reference inside the range stays inside it exactly.
            next_value = next_value.clamp(min, max);
        }
        // Finite by construction (|rate| ≤ rate_max, h finite); the guard keeps the step total
        // even for a value already near f64::MAX.
        self.value = if next_value.is_finite() {
            next_value
        } else {
            goal
        };
        self.rate = if next_rate.is_finite() {
            next_rate
        } else {
            0.0
        };
        out
    }

    /// `u` within ±accel_max, and never accelerating toward an end of the range harder than
    /// the minimum-time stop on it allows: the ends are walls, not only targets, and a
    /// reference following a ramp into an end at full rate would otherwise overshoot it by
    /// rate²/(2 accel_max) when the held target stops there. Far from the ends this is
    /// accel_max and changes nothing.
    ///
    /// Far from an end its `fhan` is exactly ±accel_max, which the clamp applies anyway;
    /// `pushes_at_full` says so without the square root and the division, with the same
    /// bits as the result.
    fn short_of_the_ends(&self, u: f64) -> f64 {
        let AxisLimits {
            min,
            max,
            accel_max,
            ..
        } = self.limits;
        let (to_max, to_min, h) = (self.value - max, self.value - min, self.h);
        let mut u = u;
        if !pushes_at_full(to_max, self.rate, accel_max, h) {
            u = u.min(fhan(to_max, self.rate, accel_max, h));
        }
        if !pushes_at_full(to_min, self.rate, accel_max, h) {
            u = u.max(fhan(to_min, self.rate, accel_max, h));
        }
        u.clamp(-accel_max, accel_max)
    }
}

/// Han's `fhan(x1, x2, r, h)`: the acceleration, within ±r, that brings the forward-Euler
/// double integrator x1(k+1) = x1 + h x2, x2(k+1) = x2 + h u to the origin in the fewest
/// steps, without the chattering of the continuous bang-bang law (inside a boundary layer of
/// width d = r h² it is linear). Finite for every finite input: the square root's argument
/// may overflow to +∞ only when |y| is near f64::MAX, and then `a` is ±∞ and the result
/// −r·sign(a).
fn fhan(x1: f64, x2: f64, r: f64, h: f64) -> f64 {
    let d = r * h * h;
    let a0 = h * x2;
    let y = x1 + a0;
    let a1 = libm::sqrt(d * (d + 8.0 * y.abs()));
    let a2 = a0 + sign(y) * (a1 - d) / 2.0;
    let a = if y.abs() <= d { a0 + y } else { a2 };
    let u = if a.abs() <= d {
        -r * a / d
    } else {
        -r * sign(a)
    };
    if u.is_finite() {
        u
    } else {
        0.0
    }
}

/// Whether `fhan(x1, x2, r, h)` is certainly `−r·sign(x1)` at full authority: the point
/// lies outside the boundary layer (|y| > d) and so far beyond the switching curve that
/// |a| > d with a's sign that of y, whatever the rounding of `fhan`'s own arithmetic.
///
/// With y = x1 + h·x2 outside the layer, a = h·x2 + sign(y)·(√(d² + 8d|y|) − d)/2, and
/// |a| > d with sign(a) = sign(y) holds once √(d² + 8d|y|) > 2|h·x2| + 3d, that is once
/// d(d + 8|y|) > (2|h·x2| + 3d)²; a relative margin of 1e-6 covers every rounding (each
/// term is exact to a few ulps, 1e-15 relative). A NaN or an overflow on the right answers
/// `false`, and `fhan` itself decides.
fn pushes_at_full(x1: f64, x2: f64, r: f64, h: f64) -> bool {
    let d = r * h * h;
    let a0 = h * x2;
    let y = x1 + a0;
    let reach = 2.0 * a0.abs() + 3.0 * d;
    y.abs() > d && d * (d + 8.0 * y.abs()) > reach * reach * (1.0 + 1e-6)
}

/// −1, 0 or 1 (`f64::signum` gives ±1 for ±0, which `fhan` must not see as a direction).
fn sign(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Shapes a whole [`Reference`]: x and ψ each through an [`AxisShaper`]; θ_d passes
/// through (it is bounded by the setpoint envelope, and its derivatives are zero).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceShaper {
    x: AxisShaper,
    psi: AxisShaper,
}

/// The shaped reference of one step, and whether a raw target was held at its range's end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapedReference {
    pub reference: Reference,
    /// x or ψ's raw target lay outside its range.
    pub held: bool,
}

impl ReferenceShaper {
    /// Shapers for both axes, advancing `period_s` per step.
    pub fn new(limits: &ShapingLimits, period_s: f64) -> Result<Self, ShaperBuildError> {
        Ok(ReferenceShaper {
            x: AxisShaper::new(limits.x, period_s)?,
            psi: AxisShaper::new(limits.psi, period_s)?,
        })
    }

    /// Start both axes where the robot is: x and ẋ, ψ and ψ̇ of `state`.
    pub fn reset_to(&mut self, state: &State) {
        self.x.reset(state[idx::X], state[idx::X_DOT]);
        self.psi.reset(state[idx::PSI], state[idx::PSI_DOT]);
    }

    /// The shaped reference now for the raw reference `raw`; then advances one period.
    pub fn step(&mut self, raw: &Reference) -> ShapedReference {
        let x = self.x.step([raw.x_d, raw.x_d_dot, raw.x_d_ddot]);
        let psi = self.psi.step([raw.psi_d, raw.psi_d_dot, raw.psi_d_ddot]);
        ShapedReference {
            reference: Reference {
                x_d: x.value,
                x_d_dot: x.rate,
                x_d_ddot: x.accel,
                psi_d: psi.value,
                psi_d_dot: psi.rate,
                psi_d_ddot: psi.accel,
                ..*raw
            },
            held: x.held || psi.held,
        }
    }

    /// The x axis's shaper.
    pub fn x(&self) -> &AxisShaper {
        &self.x
    }

    /// The ψ axis's shaper.
    pub fn psi(&self) -> &AxisShaper {
        &self.psi
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const H: f64 = 1e-3;

    fn limits() -> AxisLimits {
        AxisLimits {
            min: -100.0,
            max: 100.0,
            rate_max: 1.0,
            accel_max: 1.0,
        }
    }

    fn shaper() -> AxisShaper {
        AxisShaper::new(limits(), H).unwrap()
    }

    /// Runs `steps` periods toward a fixed `target`, checking the limits and the consistency
    /// of the outputs at every step; returns the outputs.
    fn run_to(s: &mut AxisShaper, target: f64, steps: usize) -> Vec<Shaped> {
        let mut out: Vec<Shaped> = Vec::with_capacity(steps);
        for _ in 0..steps {
            let now = s.step([target, 0.0, 0.0]);
            assert!(
                now.rate.abs() <= 1.0 && now.accel.abs() <= 1.0 + 1e-9,
                "{now:?}"
            );
            if let Some(before) = out.last() {
                assert!((now.value - (before.value + H * before.rate)).abs() < 1e-12);
                assert!((now.rate - (before.rate + H * before.accel)).abs() < 1e-12);
            }
            out.push(now);
        }
        out
    }

    #[test]
    fn a_far_step_is_a_time_optimal_move_that_stops_on_the_target() {
        let mut s = shaper();
        // 10 m at 1 m/s and 1 m/s²: 1 s up to speed (0.5 m), 9 s cruising, 1 s braking.
        let out = run_to(&mut s, 10.0, 12_000);
        let arrived = out
            .iter()
            .position(|o| (o.value - 10.0).abs() < 1e-9 && o.rate.abs() < 1e-9)
            .expect("arrives");
        let t = arrived as f64 * H;
        assert!((t - 11.0).abs() < 0.02, "arrived after {t} s");
        assert!(out.iter().all(|o| o.value <= 10.0 + 1e-9), "no overshoot");
        let last = out.last().unwrap();
        assert!((last.value - 10.0).abs() < 1e-12 && last.rate.abs() < 1e-12);
    }

    #[test]
    fn a_short_step_has_a_triangular_speed_profile() {
        let mut s = shaper();
        // 0.25 m: accelerate for 0.5 s to 0.5 m/s, then brake; never at the rate limit.
        let out = run_to(&mut s, 0.25, 1_500);
        let peak = out.iter().map(|o| o.rate).fold(0.0, f64::max);
        assert!((peak - 0.5).abs() < 0.01, "peak {peak}");
        assert!(out.iter().all(|o| o.value <= 0.25 + 1e-9));
        assert!((out.last().unwrap().value - 0.25).abs() < 1e-12);
    }

    #[test]
    fn a_trajectory_inside_the_limits_is_followed_once_caught_up() {
        // The paper's ψ_d = 0.1 sin(2πt) under the default yaw limits: peak rate 0.63 rad/s,
        // peak acceleration 3.95 rad/s² (79 % of the limit). The shaper starts at rest, so it
        // first catches up with the sine's 0.63 rad/s at t = 0, then follows it to within the
        // difference between the forward-Euler integrator and the analytic sine.
        let mut s = AxisShaper::new(ShapingLimits::DEFAULT.psi, H).unwrap();
        let w = core::f64::consts::TAU;
        let mut worst_late = 0.0_f64;
        for k in 0..5_000 {
            let t = k as f64 * H;
            let (sin, cos) = libm::sincos(w * t);
            let target = [0.1 * sin, 0.1 * w * cos, -0.1 * w * w * sin];
            let now = s.step(target);
            if t >= 1.0 {
                worst_late = worst_late.max((now.value - target[0]).abs());
            }
        }
        assert!(worst_late < 1e-5, "tracking error {worst_late} rad");
    }

    #[test]
    fn a_target_outside_the_range_is_held_at_its_end() {
        let mut s = shaper();
        let out = s.step([1e308, 0.0, 0.0]);
        assert!(out.held);
        let out = run_to(&mut s, 1e308, 110_000);
        let last = out.last().unwrap();
        assert!(last.held && (last.value - 100.0).abs() < 1e-9, "{last:?}");
    }

    #[test]
    fn a_ramp_into_the_end_of_the_range_stops_on_it() {
        let mut s = shaper();
        s.reset(99.0, 0.9);
        let mut worst = 0.0_f64;
        for k in 0..5_000 {
            let t = k as f64 * H;
            let out = s.step([99.0 + 0.9 * t, 0.9, 0.0]);
            worst = worst.max(out.value);
        }
        assert!(worst <= 100.0, "overshot to {worst}");
        assert!((s.step([200.0, 0.0, 0.0]).value - 100.0).abs() < 1e-9);
    }

    #[test]
    fn a_nan_target_brakes_to_rest_where_it_is() {
        let mut s = shaper();
        s.reset(3.0, 1.0);
        let mut last = s.step([f64::NAN, f64::INFINITY, f64::NAN]);
        for _ in 0..3_000 {
            last = s.step([f64::NAN, f64::NAN, f64::NAN]);
            assert!(last.value.is_finite() && last.rate.abs() <= 1.0);
        }
        assert!(last.rate.abs() < 1e-12, "{last:?}");
        assert!(last.value > 3.0 && last.value < 3.6, "{last:?}");
    }

    #[test]
    fn an_infinite_target_is_beyond_the_range() {
        let mut s = shaper();
        for (target, end) in [(f64::INFINITY, 100.0_f64), (f64::NEG_INFINITY, -100.0)] {
            s.reset(0.0, 0.0);
            let out = s.step([target, f64::NAN, f64::INFINITY]);
            assert!(out.held && out.accel.signum() == end.signum(), "{out:?}");
        }
    }

    #[test]
    fn reset_starts_from_the_robot_with_the_rate_clamped() {
        let mut s = shaper();
        s.reset(42.0, -7.0);
        let out = s.step([42.0, 0.0, 0.0]);
        assert_eq!((out.value, out.rate), (42.0, -1.0));
        s.reset(f64::NAN, f64::INFINITY);
        let out = s.step([0.0, 0.0, 0.0]);
        assert_eq!((out.value, out.rate), (0.0, 0.0));
    }

    #[test]
    fn limits_that_are_not_positive_and_finite_are_refused() {
        let bad = [
            (
                AxisLimits {
                    min: 200.0,
                    ..limits()
                },
                H,
            ),
            (
                AxisLimits {
                    rate_max: 0.0,
                    ..limits()
                },
                H,
            ),
            (
                AxisLimits {
                    accel_max: f64::NAN,
                    ..limits()
                },
                H,
            ),
            (limits(), 0.0),
        ];
        for (l, h) in bad {
            assert!(AxisShaper::new(l, h).is_err(), "{l:?} {h}");
        }
    }

    /// A point near where the wall shortcut begins to answer: the step a0 = h·x2 a
    /// log-uniform multiple of the boundary layer d = r h², and y = x1 + a0 within a factor
    /// of ten of the threshold |y| = ((2|a0| + 3d)² − d²)/8d, either sign for each.
    fn near_the_threshold() -> impl Strategy<Value = (f64, f64, f64, f64)> {
        (
            (-3.0..10.0f64, any::<bool>()),
            (-1.0..1.0f64, any::<bool>()),
            -3.0..3.0f64,
            -5.0..-1.0f64,
        )
            .prop_map(|((a0_exp, a0_neg), (y_exp, y_neg), r_exp, h_exp)| {
                let (r, h) = (10f64.powf(r_exp), 10f64.powf(h_exp));
                let d = r * h * h;
                let a0 = if a0_neg { -d } else { d } * 10f64.powf(a0_exp);
                let reach = 2.0 * a0.abs() + 3.0 * d;
                let threshold = (reach * reach - d * d) / (8.0 * d);
                let y = if y_neg { -threshold } else { threshold } * 10f64.powf(y_exp);
                (y - a0, a0 / h, r, h)
            })
    }

    proptest::proptest! {
        /// Wherever the shortcut skips a wall's `fhan`, that `fhan` was exactly full authority
        /// away from the wall: the shaper's output is the same bits with or without it.
        #[test]
        fn the_wall_shortcut_is_fhan_to_the_bit((x1, x2, r, h) in near_the_threshold()) {
            if pushes_at_full(x1, x2, r, h) {
                let full = -r * sign(x1 + h * x2);
                proptest::prop_assert_eq!(fhan(x1, x2, r, h).to_bits(), full.to_bits());
            }
        }
    }

    #[test]
    fn the_wall_shortcut_answers_far_from_the_wall_and_not_near_it() {
        // The shipped x range is ±100 m: a robot 10 m inside it at full speed is far.
        assert!(pushes_at_full(-10.0, 1.0, 1.0, H));
        assert!(pushes_at_full(10.0, -1.0, 1.0, H));
        // Inside the boundary layer, on the switching line, or not a number: fhan decides.
        assert!(!pushes_at_full(0.0, 0.0, 1.0, H));
        assert!(!pushes_at_full(-1e-3 * 1.0, 1.0, 1.0, H));
        assert!(!pushes_at_full(f64::NAN, 0.0, 1.0, H));
    }

    #[test]
    fn fhan_is_finite_at_the_extremes() {
        for &(x1, x2) in &[
            (f64::MAX, 0.0),
            (-f64::MAX, f64::MAX),
            (5e-324, -5e-324),
            (0.0, 0.0),
        ] {
            let u = fhan(x1, x2, 1.0, H);
            assert!(u.is_finite() && u.abs() <= 1.0, "fhan({x1}, {x2}) = {u}");
        }
    }
}
