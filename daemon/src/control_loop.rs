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
    /// |θ| beyond this while balancing latches a fall fault, rad.
    pub fall_angle_rad: f64,
    /// Arming is allowed only below this |θ|, rad.
    pub arm_angle_rad: f64,
    /// Arm by itself once samples are fresh and the robot is upright (the simulator setup).
    pub auto_arm: bool,
    /// This many rejected samples in a row while balancing → safe stop.
    pub rejection_limit: u32,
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
        }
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
        if self.session_id != Some(sample.session_id) {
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
            // Fresh samples again: back to disarmed, to be re-armed.
            self.transition(
                Mode::Disarmed,
                FaultCode::None,
                TransitionCause::SafeStopComplete,
            );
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
        let reference = self
            .plan
            .at(seconds_from_ns(sample.stamp_ns.saturating_sub(start)));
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
        let limit = self.params.i_max_a;
        let (left, right) = (out.currents.left_a, out.currents.right_a);
        if diag.saturated_left || diag.saturated_right || left.abs() > limit || right.abs() > limit
        {
            record.flags |= flags::SATURATED;
        }
        self.command_seq += 1;
        let command = CurrentCommand {
            seq: self.command_seq,
            answers_seq: sample.seq,
            answers_session_id: sample.session_id,
            answers_stamp_ns: sample.stamp_ns,
            issued_ns: clock(),
            i_left_a: left.clamp(-limit, limit),
            i_right_a: right.clamp(-limit, limit),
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
                if !setpoint.is_finite() {
                    return false;
                }
                let (Ok(x), Ok(psi)) = (
                    setpoint.x_trajectory.decode(),
                    setpoint.psi_trajectory.decode(),
                ) else {
                    return false;
                };
                self.plan = ReferencePlan {
                    x: to_control_trajectory(&x),
                    theta_d: setpoint.theta_d_rad,
                    psi: to_control_trajectory(&psi),
                };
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
            Err(_) => false,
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
