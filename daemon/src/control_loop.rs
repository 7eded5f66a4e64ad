//! The control loop's body, without threads, waits or IPC: given a state sample and the time,
//! decide the mode, run the controller and produce the command and the cycle record. The
//! runner ([`crate::runner`]) feeds it from iceoryx2; tests feed it directly with an injected
//! clock, so every lifecycle and validation rule is tested deterministically.
//!
//! Nothing here allocates, locks or logs: it runs on the real-time thread.

use balance_client::{
    CurrentCommand, FaultCode, Mode, RejectReason, Request, Setpoint, StateSample, TransitionCause,
};
use balance_control::reference::{ReferencePlan, Trajectory};
use balance_control::time::seconds_from_ns;
use balance_control::{AnyController, Controller};

use crate::cycle::{flags, CycleRecord};

/// Physical bounds beyond which a sample is not a measurement of a balancing robot but a sensor
/// or wiring fault (|θ| may reach π: a fallen robot is still a valid measurement).
pub mod bounds {
    /// |x|, m.
    pub const POSITION_M: f64 = 1.0e6;
    /// |ẋ|, m/s.
    pub const SPEED_M_S: f64 = 100.0;
    /// |θ|, rad.
    pub const PITCH_RAD: f64 = core::f64::consts::PI;
    /// |θ̇| and |ψ̇|, rad/s.
    pub const RATE_RAD_S: f64 = 100.0;
    /// |ψ|, rad (heading accumulates over turns).
    pub const YAW_RAD: f64 = 1.0e6;
}

/// The envelope a setpoint must stay in. A setpoint outside it is rejected whole and counted;
/// at run time the position reference is also held inside [x_min, x_max], because a ramp
/// leaves any bounded range eventually.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointEnvelope {
    pub x_min_m: f64,
    pub x_max_m: f64,
    /// Largest |ẋ_d| a trajectory may ask for, m/s.
    pub speed_max_m_s: f64,
    /// Largest |ψ̇_d| a trajectory may ask for, rad/s.
    pub yaw_rate_max_rad_s: f64,
    /// Largest |θ_d|, rad.
    pub theta_d_max_rad: f64,
}

impl SetpointEnvelope {
    /// Why `plan` leaves the envelope, if it does (for messages: the offending quantity).
    pub fn violation(&self, plan: &ReferencePlan) -> Option<&'static str> {
        if !(plan.x.is_finite() && plan.psi.is_finite() && plan.theta_d.is_finite()) {
            return Some("a non-finite value");
        }
        let in_range = |v: f64| v >= self.x_min_m && v <= self.x_max_m;
        let x_ok = match plan.x {
            Trajectory::Hold { value } => in_range(value),
            Trajectory::Step {
                initial,
                final_value,
                ..
            } => in_range(initial) && in_range(final_value),
            Trajectory::Ramp {
                initial,
                rate_per_s,
                ..
            } => in_range(initial) && rate_per_s.abs() <= self.speed_max_m_s,
            Trajectory::Sine {
                offset,
                amplitude,
                frequency_hz,
                ..
            } => {
                in_range(offset - amplitude.abs())
                    && in_range(offset + amplitude.abs())
                    && peak_rate(amplitude, frequency_hz) <= self.speed_max_m_s
            }
        };
        if !x_ok {
            return Some("x position or speed");
        }
        let psi_ok = match plan.psi {
            Trajectory::Hold { .. } | Trajectory::Step { .. } => true,
            Trajectory::Ramp { rate_per_s, .. } => rate_per_s.abs() <= self.yaw_rate_max_rad_s,
            Trajectory::Sine {
                amplitude,
                frequency_hz,
                ..
            } => peak_rate(amplitude, frequency_hz) <= self.yaw_rate_max_rad_s,
        };
        if !psi_ok {
            return Some("yaw rate");
        }
        if plan.theta_d.abs() > self.theta_d_max_rad {
            return Some("theta_d");
        }
        None
    }
}

/// Peak rate of A sin(2π f t), unit/s.
fn peak_rate(amplitude: f64, frequency_hz: f64) -> f64 {
    amplitude.abs() * core::f64::consts::TAU * frequency_hz.abs()
}

/// The loop's settings, taken from the validated daemon config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopParams {
    /// Control period, ns; the controller's dt is `seconds_from_ns(period_ns)`, the same rule
    /// the offline simulator uses, so lockstep runs match it bit for bit.
    pub period_ns: u64,
    /// A sample older than this (by its stamp) is stale; so is a silence this long.
    pub stale_limit_ns: u64,
    /// The silence after which a simulated-clock (lockstep) session counts as stale. Such a
    /// plant runs at its own pace, so the wall-clock stale limit would misfire whenever the
    /// machine is busy; a dead lockstep plant is still caught after this long.
    pub simulated_silence_ns: u64,
    /// How far in the future a stamp may be (clock granularity between processes), ns.
    pub future_tolerance_ns: u64,
    /// Hardware current limit, A, applied after the controller's own saturation.
    pub i_max_a: f64,
    /// Largest change of a wheel current from one command to the next while balancing, A.
    /// (The config gives A per ms; this is per control period.)
    pub slew_a_per_period: f64,
    /// What a setpoint may ask for.
    pub envelope: SetpointEnvelope,
    /// |θ| beyond this while balancing latches a fall fault, rad.
    pub fall_angle_rad: f64,
    /// Arming is allowed only below this |θ|, rad.
    pub arm_angle_rad: f64,
    /// Arm by itself once samples are fresh and the robot is upright (the simulator setup).
    pub auto_arm: bool,
    /// This many rejected samples in a row while balancing → safe stop.
    pub rejection_limit: u32,
    /// After a stale-sample safe stop, samples of the same session that resume within this
    /// silence put the robot back to balancing without a new arm; 0 always needs one.
    pub resume_within_ns: u64,
}

/// What one cycle produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleOutput {
    pub command: CurrentCommand,
    pub record: CycleRecord,
}

/// The loop's state between cycles.
pub struct ControlLoop {
    controller: AnyController,
    params: LoopParams,
    dt: f64,
    plan: ReferencePlan,
    /// Stamp at which the current plan's time is 0; set when balancing starts or a new
    /// setpoint is accepted (at the next sample).
    plan_start_ns: Option<u64>,
    mode: Mode,
    fault: FaultCode,
    last_cause: TransitionCause,
    arm_requested: bool,
    session_id: Option<u64>,
    session_simulated_clock: bool,
    last_seq: u64,
    /// Monotonic time the last valid sample was taken in.
    last_valid_ns: Option<u64>,
    consecutive_rejections: u32,
    command_seq: u64,
    /// The currents of the last command, for the slew limit.
    last_currents: (f64, f64),
    /// Setpoints refused (non-finite, unknown code, outside the envelope).
    setpoint_rejections: u64,
    /// The current stale-sample safe stop interrupted balancing (so a brief one may resume).
    stopped_while_balancing: bool,
}

impl ControlLoop {
    /// A loop that starts disarmed with the default `plan`.
    pub fn new(controller: AnyController, params: LoopParams, plan: ReferencePlan) -> Self {
        ControlLoop {
            controller,
            dt: seconds_from_ns(params.period_ns),
            params,
            plan,
            plan_start_ns: None,
            mode: Mode::Disarmed,
            fault: FaultCode::None,
            last_cause: TransitionCause::Startup,
            arm_requested: false,
            session_id: None,
            session_simulated_clock: false,
            last_seq: 0,
            last_valid_ns: None,
            consecutive_rejections: 0,
            command_seq: 0,
            last_currents: (0.0, 0.0),
            setpoint_rejections: 0,
            stopped_while_balancing: false,
        }
    }

    /// Setpoints refused so far.
    pub fn setpoint_rejections(&self) -> u64 {
        self.setpoint_rejections
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    pub fn fault(&self) -> FaultCode {
        self.fault
    }

    pub fn last_cause(&self) -> TransitionCause {
        self.last_cause
    }

    pub fn controller(&self) -> &AnyController {
        &self.controller
    }

    fn transition(&mut self, mode: Mode, fault: FaultCode, cause: TransitionCause) {
        self.mode = mode;
        self.fault = fault;
        self.last_cause = cause;
    }

    /// A zero-current command in the current mode that answers `sample` (or nothing).
    fn zero_command(&mut self, answers: Option<&StateSample>, now_ns: u64) -> CurrentCommand {
        self.command_seq += 1;
        self.last_currents = (0.0, 0.0);
        let mut command = CurrentCommand::zero(self.mode, self.fault);
        command.seq = self.command_seq;
        command.issued_ns = now_ns;
        if let Some(sample) = answers {
            command.answers_seq = sample.seq;
            command.answers_session_id = sample.session_id;
            command.answers_stamp_ns = sample.stamp_ns;
        }
        command
    }

    /// Why `sample` must not reach the controller, if it must not.
    fn reject_reason(&self, sample: &StateSample, now_ns: u64) -> Option<RejectReason> {
        if sample.unknown_flags() != 0 {
            return Some(RejectReason::UnknownFlags);
        }
        if !sample.is_finite() {
            return Some(RejectReason::NonFinite);
        }
        let s = sample.state_array();
        let within = s[0].abs() <= bounds::POSITION_M
            && s[1].abs() <= bounds::SPEED_M_S
            && s[2].abs() <= bounds::PITCH_RAD
            && s[3].abs() <= bounds::RATE_RAD_S
            && s[4].abs() <= bounds::YAW_RAD
            && s[5].abs() <= bounds::RATE_RAD_S;
        if !within {
            return Some(RejectReason::OutOfBounds);
        }
        let same_session = self.session_id == Some(sample.session_id);
        if same_session {
            if sample.has_simulated_clock() != self.session_simulated_clock {
                return Some(RejectReason::WrongClock);
            }
            if sample.seq <= self.last_seq {
                return Some(RejectReason::SeqNotIncreasing);
            }
        }
        // A simulated clock (lockstep) runs at its own pace: its age says nothing. A monotonic
        // stamp must be from the recent past of this machine's clock.
        if !sample.has_simulated_clock() {
            if sample.stamp_ns > now_ns.saturating_add(self.params.future_tolerance_ns) {
                return Some(RejectReason::StampInFuture);
            }
            if now_ns.saturating_sub(sample.stamp_ns) > self.params.stale_limit_ns {
                return Some(RejectReason::Stale);
            }
        }
        None
    }

    /// One cycle for a newly received `sample`. `woke_ns` is when the thread woke for it;
    /// `clock` reads CLOCK_MONOTONIC (injected so tests control time).
    pub fn on_sample(
        &mut self,
        sample: &StateSample,
        woke_ns: u64,
        mut clock: impl FnMut() -> u64,
    ) -> CycleOutput {
        let mut record = CycleRecord {
            seq: sample.seq,
            session_id: sample.session_id,
            stamp_ns: sample.stamp_ns,
            woke_ns,
            state: sample.state_array(),
            sliding_s: f64::NAN,
            s3: f64::NAN,
            weight_norms: [f64::NAN; 3],
            f_hat: [f64::NAN; 3],
            f_nominal: [f64::NAN; 3],
            ..CycleRecord::default()
        };
        if let Some(reason) = self.reject_reason(sample, woke_ns) {
            record.flags |= flags::REJECTED;
            record.reject_reason = reason.code();
            self.consecutive_rejections = self.consecutive_rejections.saturating_add(1);
            if self.mode == Mode::Balancing
                && self.consecutive_rejections >= self.params.rejection_limit
            {
                self.transition(
                    Mode::SafeStop,
                    FaultCode::ConsecutiveRejections,
                    TransitionCause::Fault,
                );
            }
            let command = self.zero_command(Some(sample), clock());
            return self.finish(record, command);
        }

        self.consecutive_rejections = 0;
        let same_session = self.session_id == Some(sample.session_id);
        let silence_ns = self.last_valid_ns.map(|last| woke_ns.saturating_sub(last));
        if !same_session {
            // A new plant or driver session: its seq starts over. After a restart the robot
            // must be armed again (auto-arm does that by itself).
            if self.session_id.is_some() && self.mode == Mode::Balancing {
                self.transition(
                    Mode::Disarmed,
                    FaultCode::None,
                    TransitionCause::SafeStopComplete,
                );
            }
            self.session_id = Some(sample.session_id);
            self.session_simulated_clock = sample.has_simulated_clock();
        } else if self.last_seq + 1 < sample.seq {
            record.seq_gap = sample.seq - self.last_seq - 1;
        }
        self.last_seq = sample.seq;
        self.last_valid_ns = Some(woke_ns);
        if self.mode == Mode::SafeStop && self.fault == FaultCode::StaleSamples {
            let brief = silence_ns.is_some_and(|s| s <= self.params.resume_within_ns);
            if same_session && brief && self.stopped_while_balancing {
                // A short dropout of the same driver (a late sample, a stalled sensor
                // thread): the motors got zero current meanwhile; take the robot back before
                // it falls, keeping what the controller learned and the reference's time.
                // A longer silence, or a new driver session, needs a fresh arm.
                self.transition(Mode::Balancing, FaultCode::None, TransitionCause::Resumed);
            } else {
                self.transition(
                    Mode::Disarmed,
                    FaultCode::None,
                    TransitionCause::SafeStopComplete,
                );
            }
            self.stopped_while_balancing = false;
        }

        let pitch = sample.pitch_rad;
        if self.mode == Mode::Disarmed
            && (self.arm_requested || self.params.auto_arm)
            && pitch.abs() < self.params.arm_angle_rad
        {
            self.arm_requested = false;
            self.controller.reset();
            self.plan_start_ns = Some(sample.stamp_ns);
            self.transition(
                Mode::Balancing,
                FaultCode::None,
                TransitionCause::ArmRequest,
            );
        }
        if self.mode == Mode::Balancing && pitch.abs() > self.params.fall_angle_rad {
            self.transition(Mode::Fault, FaultCode::Fall, TransitionCause::Fault);
        }
        if self.mode != Mode::Balancing {
            let command = self.zero_command(Some(sample), clock());
            return self.finish(record, command);
        }

        let start = *self.plan_start_ns.get_or_insert(sample.stamp_ns);
        let mut reference = self
            .plan
            .at(seconds_from_ns(sample.stamp_ns.saturating_sub(start)));
        let envelope = &self.params.envelope;
        if reference.x_d < envelope.x_min_m || reference.x_d > envelope.x_max_m {
            // A ramp has run to the edge of the envelope: hold it there.
            reference.x_d = reference.x_d.clamp(envelope.x_min_m, envelope.x_max_m);
            reference.x_d_dot = 0.0;
            reference.x_d_ddot = 0.0;
            record.flags |= flags::REFERENCE_HELD;
        }
        let out = self
            .controller
            .step(&sample.state_array(), &reference, self.dt);
        let diag = out.diagnostics;
        record.reference = reference.as_array();
        record.sliding_s = diag.sliding_s;
        record.s3 = diag.sliding_s3;
        record.weight_norms = diag.weight_norms;
        record.f_hat = diag.f_hat;
        record.f_nominal = diag.f_nominal;
        if diag.is_safe_fallback() {
            self.transition(
                Mode::Fault,
                FaultCode::NonFiniteOutput,
                TransitionCause::Fault,
            );
            let command = self.zero_command(Some(sample), clock());
            return self.finish(record, command);
        }
        if diag.weights_projected {
            record.flags |= flags::WEIGHTS_CLAMPED;
        }
        let limit = self.params.i_max_a;
        let (left, right) = (out.currents.left_a, out.currents.right_a);
        if diag.saturated_left || diag.saturated_right || left.abs() > limit || right.abs() > limit
        {
            record.flags |= flags::SATURATED;
        }
        let (left, right) = (left.clamp(-limit, limit), right.clamp(-limit, limit));
        let slew = self.params.slew_a_per_period;
        let (previous_left, previous_right) = self.last_currents;
        let left_limited = left.clamp(previous_left - slew, previous_left + slew);
        let right_limited = right.clamp(previous_right - slew, previous_right + slew);
        if left_limited != left || right_limited != right {
            record.flags |= flags::SLEW_LIMITED;
        }
        let (left, right) = (left_limited, right_limited);
        self.last_currents = (left, right);
        self.command_seq += 1;
        let command = CurrentCommand {
            seq: self.command_seq,
            answers_seq: sample.seq,
            answers_session_id: sample.session_id,
            answers_stamp_ns: sample.stamp_ns,
            issued_ns: clock(),
            i_left_a: left,
            i_right_a: right,
            mode: self.mode.code(),
            fault: self.fault.code(),
        };
        self.finish(record, command)
    }

    fn finish(&self, mut record: CycleRecord, command: CurrentCommand) -> CycleOutput {
        record.computed_ns = command.issued_ns;
        record.i_l_a = command.i_left_a;
        record.i_r_a = command.i_right_a;
        record.mode = command.mode;
        record.fault = command.fault;
        CycleOutput { command, record }
    }

    /// No sample arrived within the wait. Returns a zero command to publish when the samples
    /// have gone stale (the loop leaves balancing for a safe stop), `None` otherwise.
    pub fn on_silence(&mut self, now_ns: u64) -> Option<CurrentCommand> {
        let stale = match self.last_valid_ns {
            Some(last) => now_ns.saturating_sub(last) > self.silence_limit_ns(),
            None => false,
        };
        if !stale {
            return None;
        }
        if self.mode == Mode::Balancing {
            self.transition(
                Mode::SafeStop,
                FaultCode::StaleSamples,
                TransitionCause::Fault,
            );
            self.stopped_while_balancing = true;
        }
        // Repeat the zero command on every silent wait: a driver that reconnects sees it.
        Some(self.zero_command(None, now_ns))
    }

    /// How long a silence may last before the samples count as stale: the runner waits at
    /// most this long while balancing.
    pub fn silence_limit_ns(&self) -> u64 {
        if self.session_simulated_clock {
            self.params.simulated_silence_ns
        } else {
            self.params.stale_limit_ns
        }
    }

    /// An operator setpoint or request. Returns false when it was rejected (non-finite or an
    /// unknown code): nothing changes then.
    pub fn on_setpoint(&mut self, setpoint: &Setpoint) -> bool {
        match setpoint.decode_request() {
            Ok(Request::None) => {
                let (Ok(x), Ok(psi)) = (
                    setpoint.x_trajectory.decode(),
                    setpoint.psi_trajectory.decode(),
                ) else {
                    self.setpoint_rejections += 1;
                    return false;
                };
                let plan = ReferencePlan {
                    x: to_control_trajectory(&x),
                    theta_d: setpoint.theta_d_rad,
                    psi: to_control_trajectory(&psi),
                };
                if !setpoint.is_finite() || self.params.envelope.violation(&plan).is_some() {
                    self.setpoint_rejections += 1;
                    return false;
                }
                self.plan = plan;
                // The new plan's time starts at the next sample.
                self.plan_start_ns = None;
                true
            }
            Ok(Request::Arm) => {
                self.arm_requested = true;
                true
            }
            Ok(Request::Disarm) => {
                if self.mode != Mode::Fault {
                    self.transition(
                        Mode::Disarmed,
                        FaultCode::None,
                        TransitionCause::DisarmRequest,
                    );
                }
                self.arm_requested = false;
                true
            }
            Ok(Request::ResetFault) => {
                if self.mode == Mode::Fault {
                    self.transition(
                        Mode::Disarmed,
                        FaultCode::None,
                        TransitionCause::ResetFaultRequest,
                    );
                }
                true
            }
            Err(_) => {
                self.setpoint_rejections += 1;
                false
            }
        }
    }

    /// The command for shutting down: zero current, safe stop.
    pub fn shutdown_command(&mut self, now_ns: u64) -> CurrentCommand {
        let fault = if self.mode == Mode::Balancing {
            FaultCode::ShutdownRequested
        } else {
            self.fault
        };
        self.transition(Mode::SafeStop, fault, TransitionCause::Shutdown);
        self.zero_command(None, now_ns)
    }
}

/// The wire trajectory's mirror as the control crate's trajectory.
pub fn to_control_trajectory(t: &balance_client::Trajectory) -> Trajectory {
    match *t {
        balance_client::Trajectory::Hold { value } => Trajectory::Hold { value },
        balance_client::Trajectory::Step {
            initial,
            final_value,
            at_s,
        } => Trajectory::Step {
            initial,
            final_value,
            at_s,
        },
        balance_client::Trajectory::Ramp {
            initial,
            rate_per_s,
            start_s,
        } => Trajectory::Ramp {
            initial,
            rate_per_s,
            start_s,
        },
        balance_client::Trajectory::Sine {
            offset,
            amplitude,
            frequency_hz,
            phase_rad,
        } => Trajectory::Sine {
            offset,
            amplitude,
            frequency_hz,
            phase_rad,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use balance_client::TrajectoryWire;
    use balance_control::gains::GainSet;
    use balance_control::{ControllerKind, RobotParams};

    const PERIOD: u64 = 1_000_000;

    fn params(auto_arm: bool) -> LoopParams {
        LoopParams {
            period_ns: PERIOD,
            stale_limit_ns: 3 * PERIOD,
            simulated_silence_ns: 100 * PERIOD,
            future_tolerance_ns: PERIOD,
            i_max_a: 20.0,
            slew_a_per_period: 10.0,
            envelope: SetpointEnvelope {
                x_min_m: -5.0,
                x_max_m: 5.0,
                speed_max_m_s: 1.0,
                yaw_rate_max_rad_s: 2.0,
                theta_d_max_rad: 0.5,
            },
            fall_angle_rad: 0.5,
            arm_angle_rad: 0.1,
            auto_arm,
            rejection_limit: 3,
            resume_within_ns: 50 * PERIOD,
        }
    }

    fn control(p: LoopParams) -> ControlLoop {
        let controller = AnyController::build(
            ControllerKind::Hsmc,
            RobotParams::default(),
            &GainSet::DEFAULT,
        )
        .unwrap();
        let plan = ReferencePlan {
            x: Trajectory::Step {
                initial: 0.0,
                final_value: 1.0,
                at_s: 0.0,
            },
            ..ReferencePlan::HOLD_ORIGIN
        };
        ControlLoop::new(controller, p, plan)
    }

    /// A fresh sample of session 7 at time `now`.
    fn sample(seq: u64, now: u64, pitch: f64) -> StateSample {
        StateSample {
            seq,
            session_id: 7,
            stamp_ns: now,
            pitch_rad: pitch,
            ..StateSample::zeroed()
        }
    }

    fn step(c: &mut ControlLoop, s: &StateSample, now: u64) -> CycleOutput {
        c.on_sample(s, now, || now)
    }

    fn is_zero(out: &CycleOutput) -> bool {
        out.command.i_left_a == 0.0 && out.command.i_right_a == 0.0
    }

    fn rejected(out: &CycleOutput, reason: RejectReason) -> bool {
        out.record.flags & flags::REJECTED != 0 && out.record.reject_reason == reason.code()
    }

    #[test]
    fn starts_disarmed_and_arms_only_upright_and_when_asked() {
        let mut c = control(params(false));
        let now = 10 * PERIOD;
        let out = step(&mut c, &sample(1, now, 0.0), now);
        assert!(is_zero(&out));
        assert_eq!(c.mode(), Mode::Disarmed);
        assert!(c.on_setpoint(&Setpoint::request(Request::Arm)));
        // Tilted beyond the arm limit: stays disarmed.
        let out = step(&mut c, &sample(2, now + PERIOD, 0.2), now + PERIOD);
        assert!(is_zero(&out) && c.mode() == Mode::Disarmed);
        let out = step(&mut c, &sample(3, now + 2 * PERIOD, 0.01), now + 2 * PERIOD);
        assert_eq!(c.mode(), Mode::Balancing);
        assert!(!is_zero(&out), "balancing commands current");
        assert_eq!(out.command.answers_seq, 3);
    }

    #[test]
    fn bad_samples_are_rejected_by_reason_and_never_reach_the_controller() {
        let mut c = control(params(true));
        let now = 100 * PERIOD;
        step(&mut c, &sample(1, now, 0.0), now);
        assert_eq!(c.mode(), Mode::Balancing);
        let mut nan = sample(2, now, 0.0);
        nan.x_dot_m_s = f64::NAN;
        let cases = [
            (nan, now, RejectReason::NonFinite),
            (sample(2, now, 4.0), now, RejectReason::OutOfBounds),
            (sample(1, now, 0.0), now, RejectReason::SeqNotIncreasing),
            (
                sample(2, now + 5 * PERIOD, 0.0),
                now,
                RejectReason::StampInFuture,
            ),
            (sample(2, now - 10 * PERIOD, 0.0), now, RejectReason::Stale),
            (
                StateSample {
                    flags: 1 << 9,
                    ..sample(2, now, 0.0)
                },
                now,
                RejectReason::UnknownFlags,
            ),
            (
                StateSample {
                    flags: StateSample::FLAG_SIMULATED_CLOCK,
                    ..sample(2, now, 0.0)
                },
                now,
                RejectReason::WrongClock,
            ),
        ];
        for (s, at, reason) in cases {
            let mut fresh = control(params(true));
            step(&mut fresh, &sample(1, now, 0.0), now);
            let out = step(&mut fresh, &s, at);
            assert!(rejected(&out, reason), "{reason:?}: {:?}", out.record);
            assert!(is_zero(&out), "{reason:?} must give zero current");
            assert!(
                out.record.sliding_s.is_nan(),
                "{reason:?} reached the controller"
            );
        }
        // Three rejections in a row stop the robot.
        for k in 0..3 {
            let out = step(&mut c, &sample(1, now + k, 0.0), now + k);
            assert!(rejected(&out, RejectReason::SeqNotIncreasing));
        }
        assert_eq!(c.mode(), Mode::SafeStop);
        assert_eq!(c.fault(), FaultCode::ConsecutiveRejections);
    }

    #[test]
    fn a_fall_latches_until_reset() {
        let mut c = control(params(true));
        let now = 10 * PERIOD;
        step(&mut c, &sample(1, now, 0.0), now);
        let out = step(&mut c, &sample(2, now + PERIOD, 0.6), now + PERIOD);
        assert!(is_zero(&out));
        assert_eq!((c.mode(), c.fault()), (Mode::Fault, FaultCode::Fall));
        // Upright again, auto-arm configured, an arm request: still latched.
        c.on_setpoint(&Setpoint::request(Request::Arm));
        let out = step(&mut c, &sample(3, now + 2 * PERIOD, 0.0), now + 2 * PERIOD);
        assert!(is_zero(&out) && c.mode() == Mode::Fault);
        c.on_setpoint(&Setpoint::request(Request::ResetFault));
        assert_eq!(c.mode(), Mode::Disarmed);
        step(&mut c, &sample(4, now + 3 * PERIOD, 0.0), now + 3 * PERIOD);
        assert_eq!(c.mode(), Mode::Balancing);
    }

    #[test]
    fn silence_stops_the_robot_and_a_new_session_needs_arming() {
        let mut c = control(params(false));
        let now = 10 * PERIOD;
        c.on_setpoint(&Setpoint::request(Request::Arm));
        step(&mut c, &sample(1, now, 0.0), now);
        assert_eq!(c.mode(), Mode::Balancing);
        assert_eq!(
            c.on_silence(now + 2 * PERIOD),
            None,
            "within the stale limit"
        );
        let command = c.on_silence(now + 4 * PERIOD).expect("a zero command");
        assert_eq!((command.i_left_a, command.i_right_a), (0.0, 0.0));
        assert_eq!(
            (c.mode(), c.fault()),
            (Mode::SafeStop, FaultCode::StaleSamples)
        );
        // A restarted plant: new session, seq starts over. Accepted, but not armed by itself.
        let restarted = StateSample {
            session_id: 8,
            ..sample(1, now + 10 * PERIOD, 0.0)
        };
        let out = step(&mut c, &restarted, now + 10 * PERIOD);
        assert!(out.record.flags & flags::REJECTED == 0);
        assert!(is_zero(&out));
        assert_eq!(c.mode(), Mode::Disarmed);
    }

    #[test]
    fn a_brief_dropout_resumes_balancing_and_a_long_one_needs_arming() {
        let now = 10 * PERIOD;
        for (silence, resumes) in [(10 * PERIOD, true), (60 * PERIOD, false)] {
            let mut c = control(params(false));
            c.on_setpoint(&Setpoint::request(Request::Arm));
            step(&mut c, &sample(1, now, 0.0), now);
            assert!(c.on_silence(now + 4 * PERIOD).is_some());
            assert_eq!(c.mode(), Mode::SafeStop);
            let back = now + silence;
            // Tilted beyond the arm angle: only a resume can take it back.
            let out = step(&mut c, &sample(2, back, 0.2), back);
            if resumes {
                assert_eq!(c.mode(), Mode::Balancing, "silence {silence} ns");
                assert_eq!(c.last_cause(), TransitionCause::Resumed);
                assert!(!is_zero(&out));
            } else {
                assert_eq!(c.mode(), Mode::Disarmed, "silence {silence} ns");
                assert!(is_zero(&out));
            }
        }
    }

    #[test]
    fn setpoints_outside_the_envelope_are_refused_and_counted() {
        let mut c = control(params(true));
        let too_far = Setpoint::new(TrajectoryWire::hold(50.0), TrajectoryWire::hold(0.0), 0.0);
        let too_fast = Setpoint::new(
            TrajectoryWire::ramp(0.0, 3.0, 0.0),
            TrajectoryWire::hold(0.0),
            0.0,
        );
        let spinning = Setpoint::new(
            TrajectoryWire::hold(0.0),
            TrajectoryWire::sine(0.0, 1.0, 1.0, 0.0),
            0.0,
        );
        let not_finite = Setpoint::new(
            TrajectoryWire::hold(f64::NAN),
            TrajectoryWire::hold(0.0),
            0.0,
        );
        for setpoint in [too_far, too_fast, spinning, not_finite] {
            assert!(!c.on_setpoint(&setpoint), "{setpoint:?}");
        }
        assert_eq!(c.setpoint_rejections(), 4);
        let fine = Setpoint::new(
            TrajectoryWire::ramp(0.0, 0.5, 0.0),
            TrajectoryWire::sine(0.0, 0.1, 1.0, 0.0),
            0.0,
        );
        assert!(c.on_setpoint(&fine));
        assert_eq!(c.setpoint_rejections(), 4);
    }

    #[test]
    fn a_ramp_is_held_at_the_edge_of_the_envelope() {
        let mut c = control(params(true));
        let ramp = Setpoint::new(
            TrajectoryWire::ramp(0.0, 1.0, 0.0),
            TrajectoryWire::hold(0.0),
            0.0,
        );
        assert!(c.on_setpoint(&ramp));
        step(&mut c, &sample(1, 0, 0.0), 0);
        // 10 s into a 1 m/s ramp the reference would be at 10 m; the envelope ends at 5 m.
        let at = 10_000 * PERIOD;
        let out = step(&mut c, &sample(2, at, 0.0), at);
        assert_eq!(out.record.reference[0], 5.0);
        assert!(out.record.flags & flags::REFERENCE_HELD != 0);
    }

    #[test]
    fn the_slew_limit_bounds_the_change_per_period_but_never_delays_zero() {
        let mut p = params(true);
        p.slew_a_per_period = 0.05;
        let mut c = control(p);
        let now = 10 * PERIOD;
        let out = step(&mut c, &sample(1, now, 0.05), now);
        assert!(out.command.i_left_a.abs() <= 0.05 && out.command.i_right_a.abs() <= 0.05);
        assert!(out.record.flags & flags::SLEW_LIMITED != 0);
        let out = step(&mut c, &sample(2, now + PERIOD, 0.05), now + PERIOD);
        assert!(out.command.i_left_a.abs() <= 0.1 + 1e-12);
        // A fall cuts the current at once.
        let out = step(&mut c, &sample(3, now + 2 * PERIOD, 0.6), now + 2 * PERIOD);
        assert!(is_zero(&out));
    }
}
