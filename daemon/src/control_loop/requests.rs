//! Operator requests: setpoints and the lifecycle's requests (`arm`, `disarm`, `reset`,
//! `bringup`), each answered with a verdict, and the envelope a setpoint must stay in. Kept
//! apart because this is the one way in from the operators' channels: whatever a request
//! carries is decoded and checked here, and what it does to the lifecycle is the table's.

use balance_client::{
    CurrentCommand, Request, RequestVerdict, Setpoint, TrajectoryKind, TrajectoryWire,
    UnknownCodeError,
};
use balance_control::reference::{ReferencePlan, Trajectory};
use balance_control::shaping::{AxisLimits, ShapingLimits};
use balance_control::Wheel;

use super::{bounds, Context, ControlLoop};
use crate::lifecycle::Event;

/// What a setpoint may ask for, and the limits every reference is shaped to.
///
/// A reference the robot cannot follow is either refused here, with the limit it breaks, or
/// made followable by the [`ReferenceShaper`](balance_control::shaping::ReferenceShaper) at run time: a ramp or a sine asks for a rate
/// (and a sine for an acceleration) for as long as it runs, so one beyond the limits is
/// refused; a hold or a step asks for a place, and the shaper drives there within the
/// limits, however far (inside the range) it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointEnvelope {
    pub x_min_m: f64,
    pub x_max_m: f64,
    /// Largest |ẋ_d|, m/s: of a ramp or a sine, and of every shaped reference.
    pub speed_max_m_s: f64,
    /// Largest |ẍ_d|, m/s²: of a sine, and of every shaped reference.
    pub accel_max_m_s2: f64,
    /// Largest |ψ̇_d|, rad/s.
    pub yaw_rate_max_rad_s: f64,
    /// Largest |ψ̈_d|, rad/s².
    pub yaw_accel_max_rad_s2: f64,
    /// Largest |θ_d|, rad.
    pub theta_d_max_rad: f64,
    /// Highest sine frequency, Hz: half the control rate (the config's own bound).
    pub frequency_max_hz: f64,
}

/// The most a trajectory asks for over all time: its lowest and highest value (a ramp's
/// start: it leaves any range eventually and is held at run time), its largest |rate| and
/// |acceleration| (zero for a hold or a step, whose jump the shaper smooths). Computed in
/// the same order as [`Trajectory::evaluate`], so a finite extent means every value the
/// trajectory evaluates to is finite.
struct Extent {
    low: f64,
    high: f64,
    rate: f64,
    accel: f64,
    frequency_hz: f64,
}

impl Extent {
    fn of(t: &Trajectory) -> Extent {
        match *t {
            Trajectory::Hold { value } => Extent::place(value, value),
            Trajectory::Step {
                initial,
                final_value,
                ..
            } => Extent::place(initial.min(final_value), initial.max(final_value)),
            Trajectory::Ramp {
                initial,
                rate_per_s,
                ..
            } => Extent {
                rate: rate_per_s.abs(),
                ..Extent::place(initial, initial)
            },
            Trajectory::Sine {
                offset,
                amplitude,
                frequency_hz,
                ..
            } => {
                let omega = core::f64::consts::TAU * frequency_hz.abs();
                let a = amplitude.abs();
                Extent {
                    low: offset - a,
                    high: offset + a,
                    rate: a * omega,
                    accel: a * omega * omega,
                    frequency_hz: frequency_hz.abs(),
                }
            }
        }
    }

    fn place(low: f64, high: f64) -> Extent {
        Extent {
            low,
            high,
            rate: 0.0,
            accel: 0.0,
            frequency_hz: 0.0,
        }
    }

    fn is_finite(&self) -> bool {
        self.low.is_finite()
            && self.high.is_finite()
            && self.rate.is_finite()
            && self.accel.is_finite()
    }

    fn within(&self, min: f64, max: f64) -> bool {
        self.low >= min && self.high <= max
    }

    /// The first of `[range, rate, acceleration]` whose limit in `limits` this extent
    /// breaks, in that order.
    fn violation(
        &self,
        limits: &AxisLimits,
        verdicts: [RequestVerdict; 3],
    ) -> Option<RequestVerdict> {
        let [range, rate, accel] = verdicts;
        first_failed([
            (self.within(limits.min, limits.max), range),
            (self.rate <= limits.rate_max, rate),
            (self.accel <= limits.accel_max, accel),
        ])
    }
}

/// The verdict of the first check that does not hold.
fn first_failed<const N: usize>(checks: [(bool, RequestVerdict); N]) -> Option<RequestVerdict> {
    checks
        .into_iter()
        .find(|(ok, _)| !ok)
        .map(|(_, verdict)| verdict)
}

impl SetpointEnvelope {
    /// How `plan` leaves the envelope, if it does, as the refusal a request gets
    /// ([`RequestVerdict::describe`] words it). The checks run in this order: parameters
    /// finite, the trajectories' values and derivatives finite, a sine below Nyquist, then x
    /// (range, speed, acceleration), ψ (range, rate, acceleration) and θ_d.
    pub fn violation(&self, plan: &ReferencePlan) -> Option<RequestVerdict> {
        if !(plan.x.is_finite() && plan.psi.is_finite() && plan.theta_d.is_finite()) {
            return Some(RequestVerdict::NonFinite);
        }
        let (x, psi) = (Extent::of(&plan.x), Extent::of(&plan.psi));
        if !(x.is_finite() && psi.is_finite()) {
            return Some(RequestVerdict::DerivativeNotFinite);
        }
        if x.frequency_hz > self.frequency_max_hz || psi.frequency_hz > self.frequency_max_hz {
            return Some(RequestVerdict::FrequencyAboveNyquist);
        }
        let limits = self.shaping_limits();
        x.violation(
            &limits.x,
            [
                RequestVerdict::OutsideEnvelopeX,
                RequestVerdict::OutsideEnvelopeXSpeed,
                RequestVerdict::OutsideEnvelopeXAccel,
            ],
        )
        .or_else(|| {
            psi.violation(
                &limits.psi,
                [
                    RequestVerdict::OutsideEnvelopePsi,
                    RequestVerdict::OutsideEnvelopeYawRate,
                    RequestVerdict::OutsideEnvelopeYawAccel,
                ],
            )
        })
        .or_else(|| {
            first_failed([(
                plan.theta_d.abs() <= self.theta_d_max_rad,
                RequestVerdict::OutsideEnvelopeThetaD,
            )])
        })
    }

    /// The limits the reference is shaped to: x inside [x_min_m, x_max_m] at
    /// `speed_max_m_s` and `accel_max_m_s2`, ψ inside the heading a valid sample may report
    /// (±[`bounds::YAW_RAD`]) at `yaw_rate_max_rad_s` and `yaw_accel_max_rad_s2`.
    pub fn shaping_limits(&self) -> ShapingLimits {
        ShapingLimits {
            x: AxisLimits {
                min: self.x_min_m,
                max: self.x_max_m,
                rate_max: self.speed_max_m_s,
                accel_max: self.accel_max_m_s2,
            },
            psi: AxisLimits {
                min: -bounds::YAW_RAD,
                max: bounds::YAW_RAD,
                rate_max: self.yaw_rate_max_rad_s,
                accel_max: self.yaw_accel_max_rad_s2,
            },
        }
    }
}

impl ControlLoop {
    /// An operator setpoint or request, taken at `now_ns`: the daemon's verdict. A refusal
    /// changes nothing and is counted.
    pub fn on_request(&mut self, setpoint: &Setpoint, now_ns: u64) -> RequestVerdict {
        let verdict = match setpoint.decode_request() {
            Err(_) => RequestVerdict::UnknownRequest,
            Ok(Request::None) => self.take_reference(setpoint),
            Ok(Request::Arm) => self.request(Event::Arm, now_ns),
            Ok(Request::Disarm) => self.request(Event::Disarm, now_ns),
            Ok(Request::ResetFault) => self.request(Event::Reset, now_ns),
            Ok(Request::BringUpLeft) => self.request_bringup(Wheel::Left, setpoint.seq, now_ns),
            Ok(Request::BringUpRight) => self.request_bringup(Wheel::Right, setpoint.seq, now_ns),
        };
        if !verdict.is_accepted() {
            self.setpoint_rejections += 1;
        }
        verdict
    }

    /// The table's verdict on the request `event`.
    fn request(&mut self, event: Event, now_ns: u64) -> RequestVerdict {
        self.apply(event, now_ns, Context::default()).verdict
    }

    /// A bring-up pulse in `wheel` for the request `seq`: the event says whether the bench is
    /// ready for one (the followed driver's samples fresh, both wheels at rest), and the table
    /// decides.
    fn request_bringup(&mut self, wheel: Wheel, seq: u64, now_ns: u64) -> RequestVerdict {
        let (x_dot, yaw_rate) = self.last_rates;
        let event = if !self.is_fresh(now_ns) {
            Event::BringUpWithoutSamples
        } else if !self.params.bringup.at_rest(x_dot, yaw_rate) {
            Event::BringUpWhileTurning
        } else {
            Event::BringUp(wheel)
        };
        let context = Context {
            request_seq: seq,
            ..Context::default()
        };
        self.apply(event, now_ns, context).verdict
    }

    /// A new reference, if it decodes, is finite and stays in the envelope.
    fn take_reference(&mut self, setpoint: &Setpoint) -> RequestVerdict {
        let (Ok(x), Ok(psi)) = (
            decode_trajectory(&setpoint.x_trajectory),
            decode_trajectory(&setpoint.psi_trajectory),
        ) else {
            return RequestVerdict::UnknownTrajectory;
        };
        if !setpoint.is_finite() {
            return RequestVerdict::NonFinite;
        }
        let plan = ReferencePlan {
            x,
            theta_d: setpoint.theta_d_rad,
            psi,
        };
        if let Some(violation) = self.params.envelope.violation(&plan) {
            return violation;
        }
        self.plan = plan;
        // The new plan's time starts at the next sample.
        self.plan_start_ns = None;
        RequestVerdict::Accepted
    }

    /// The command for shutting down: zero current, safe stop.
    pub fn shutdown_command(&mut self, now_ns: u64) -> CurrentCommand {
        self.apply(Event::Shutdown, now_ns, Context::default());
        self.zero_command(None, now_ns)
    }
}

/// A wire trajectory as the control crate's trajectory; fails on an unknown kind code.
pub const fn decode_trajectory(w: &TrajectoryWire) -> Result<Trajectory, UnknownCodeError> {
    let [a, b, c, d] = w.params;
    Ok(match TrajectoryKind::from_code(w.kind) {
        Ok(TrajectoryKind::Hold) => Trajectory::Hold { value: a },
        Ok(TrajectoryKind::Step) => Trajectory::Step {
            initial: a,
            final_value: b,
            at_s: c,
        },
        Ok(TrajectoryKind::Ramp) => Trajectory::Ramp {
            initial: a,
            rate_per_s: b,
            start_s: c,
        },
        Ok(TrajectoryKind::Sine) => Trajectory::Sine {
            offset: a,
            amplitude: b,
            frequency_hz: c,
            phase_rad: d,
        },
        Err(e) => return Err(e),
    })
}

/// The wire form of a control-crate trajectory, the inverse of [`decode_trajectory`].
pub const fn encode_trajectory(t: &Trajectory) -> TrajectoryWire {
    let kind = match t {
        Trajectory::Hold { .. } => TrajectoryKind::Hold,
        Trajectory::Step { .. } => TrajectoryKind::Step,
        Trajectory::Ramp { .. } => TrajectoryKind::Ramp,
        Trajectory::Sine { .. } => TrajectoryKind::Sine,
    };
    TrajectoryWire {
        kind: kind.code(),
        _pad: 0,
        params: t.params(),
    }
}
