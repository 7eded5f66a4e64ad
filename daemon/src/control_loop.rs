//! The control loop's body, without threads, waits or IPC: given a state sample and the time,
//! decide the mode, run the controller and produce the command and the cycle record. The
//! control thread ([`crate::control_thread`]) feeds it from iceoryx2; tests feed it directly with an injected
//! clock, so every lifecycle and validation rule is tested deterministically.
//!
//! Nothing here allocates, locks or logs: it runs on the real-time thread.
//!
//! # Which driver is followed
//! A driver is the iceoryx2 publisher port its samples come from ([`PublisherPort`], taken
//! by the control thread from the transport with every sample), together with the session
//! id it writes. The session id and seq are payload: the driver's own bookkeeping, and
//! anyone who reads the robot's traffic (a recorder of the trace, say) can copy them into a
//! sample of its own. The port it cannot copy: iceoryx2 assigns it, and a process sends only
//! from its own. So the loop follows (port, session): a sample from another port, whatever
//! session and seq it writes, is another driver. While the followed one is alive such a
//! sample is rejected ([`RejectReason::ForeignSession`]); after the followed one has been
//! silent for the silence limit it is adopted like any new driver, and it never resumes a
//! stop, because a resume ([`Event::Resume`]) needs the very port and session that was
//! balancing. A new driver gets current only after `arm` (or from Armed, upright).

use balance_client::{
    CurrentCommand, FaultCode, Mode, PublisherPort, RejectReason, Request, RequestVerdict,
    Setpoint, StateSample, TransitionCause,
};
use balance_control::reference::{ReferencePlan, Trajectory};
use balance_control::shaping::{AxisLimits, ReferenceShaper, ShaperBuildError, ShapingLimits};
use balance_control::time::seconds_from_ns;
use balance_control::{AnyController, Controller, RobotParams, Wheel, WheelCurrents};

use crate::bringup::{BringUpParams, Pulse};
use crate::config::DaemonConfig;
use crate::cycle::{flags, CycleRecord};
use crate::lifecycle::{transition, Current, Event, Outcome, Policy, State, Transition};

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

/// What a setpoint may ask for, and the limits every reference is shaped to.
///
/// A reference the robot cannot follow is either refused here, with the limit it breaks, or
/// made followable by the [`ReferenceShaper`] at run time: a ramp or a sine asks for a rate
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
        let checks = [
            (
                x.within(limits.x.min, limits.x.max),
                RequestVerdict::OutsideEnvelopeX,
            ),
            (
                x.rate <= limits.x.rate_max,
                RequestVerdict::OutsideEnvelopeXSpeed,
            ),
            (
                x.accel <= limits.x.accel_max,
                RequestVerdict::OutsideEnvelopeXAccel,
            ),
            (
                psi.within(limits.psi.min, limits.psi.max),
                RequestVerdict::OutsideEnvelopePsi,
            ),
            (
                psi.rate <= limits.psi.rate_max,
                RequestVerdict::OutsideEnvelopeYawRate,
            ),
            (
                psi.accel <= limits.psi.accel_max,
                RequestVerdict::OutsideEnvelopeYawAccel,
            ),
            (
                plan.theta_d.abs() <= self.theta_d_max_rad,
                RequestVerdict::OutsideEnvelopeThetaD,
            ),
        ];
        checks
            .iter()
            .find(|(ok, _)| !ok)
            .map(|&(_, verdict)| verdict)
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

/// Which clock the daemon judges sample stamps on (`loop.clock`).
pub use crate::config::SampleClock;

/// The loop's settings, taken from the validated daemon config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopParams {
    /// Control period, ns; the controller's dt is `seconds_from_ns(period_ns)`, the same rule
    /// the offline simulator uses, so lockstep runs match it bit for bit.
    pub period_ns: u64,
    /// The clock samples must be stamped on.
    pub clock: SampleClock,
    /// A monotonic sample older than this (by its stamp) is stale; so is a silence this long.
    pub stale_limit_ns: u64,
    /// The wall-clock silence after which a simulated-clock (lockstep) session counts as
    /// stale. Such a plant runs at its own pace, so the stale limit would misfire whenever
    /// the machine is busy; a dead lockstep plant is still caught after this long.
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
    /// Balancing starts from Armed only below this |θ|, rad.
    pub arm_angle_rad: f64,
    /// Start Armed, and return to Armed after a reset (never after a disarm).
    pub auto_arm: bool,
    /// This many rejected samples in a row while balancing → safe stop.
    pub rejection_limit: u32,
    /// After a stale or stall stop, samples of the same session that resume within this time
    /// of the outage's start put the robot back to balancing without a new arm; 0 never does.
    pub resume_within_ns: u64,
    /// The bring-up pulse (`limits.bringup_*` and the robot's track width).
    pub bringup: BringUpParams,
}

impl LoopParams {
    /// The loop's settings from the validated `config`, exactly as the daemon runs them
    /// (`robot` is the model the controller was built for; bring-up judges the wheels with
    /// it). Tests that drive the loop body with the shipped config build it here too.
    pub fn from_config(config: &DaemonConfig, robot: &RobotParams) -> LoopParams {
        let lp = &config.control_loop;
        LoopParams {
            period_ns: lp.period_ns(),
            clock: lp.clock,
            stale_limit_ns: lp.stale_limit_ns,
            simulated_silence_ns: lp.event_timeout_ns,
            // Both clocks are this machine's CLOCK_MONOTONIC: a stamp can only be "ahead" by
            // the read order of two cores, far below a quarter period.
            future_tolerance_ns: lp.period_ns() / 4,
            i_max_a: config.limits.i_max_a,
            slew_a_per_period: config.limits.slew_a_per_ms * lp.period_ns() as f64 / 1e6,
            envelope: config.limits.envelope,
            fall_angle_rad: config.limits.fall_angle_rad,
            arm_angle_rad: config.limits.arm_angle_rad,
            auto_arm: config.auto_arm,
            rejection_limit: config.limits.consecutive_rejections,
            resume_within_ns: config.limits.resume_within_ns,
            bringup: BringUpParams::new(&config.limits.bringup, robot),
        }
    }
}

/// What one cycle produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleOutput {
    pub command: CurrentCommand,
    pub record: CycleRecord,
}

/// The driver the loop follows (its port and session), and where its sequence stands. Only an
/// accepted sample moves it: a rejected sample changes no validation state, so no single
/// sample can make the genuine driver's next samples look like replays.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Session {
    /// The publisher port its samples come from: who the driver is.
    port: PublisherPort,
    /// The session id its samples carry (the driver's own bookkeeping).
    id: u64,
    last_seq: u64,
    last_stamp_ns: u64,
    /// Daemon clock when its newest sample was accepted.
    last_accepted_ns: u64,
}

/// A stale or stall stop that may resume: which driver (port and session) was balancing and
/// when the outage began. Only that port's samples of that session resume it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Outage {
    port: PublisherPort,
    session_id: u64,
    started_ns: u64,
}

impl Outage {
    /// The outage of the driver `session`, which went quiet at `started_ns`.
    fn of(session: Session, started_ns: u64) -> Outage {
        Outage {
            port: session.port,
            session_id: session.id,
            started_ns,
        }
    }
}

/// How an accepted sample relates to the followed driver.
enum Admission {
    /// The followed driver's next sample (same port, same session); `seq_gap` samples were
    /// skipped.
    Continues { seq_gap: u64 },
    /// The first sample of a new driver: another port or another session (none was
    /// followed, or the followed one went silent).
    Adopts,
}

/// Transitions waiting for the control thread, which hands them to the statistics thread. A cycle
/// makes at most two (Armed → Balancing → Fault) and a request one; the control thread drains after
/// every call, so the capacity is never reached in the daemon. If it were, the index still
/// counts the lost one, and the reader sees the gap.
struct PendingTransitions {
    buffer: [Option<Transition>; PendingTransitions::CAPACITY],
    len: usize,
    next_index: u64,
    lost: u64,
}

impl PendingTransitions {
    const CAPACITY: usize = 8;

    fn push(&mut self, mut t: Transition) {
        self.next_index += 1;
        t.index = self.next_index;
        if self.len < Self::CAPACITY {
            self.buffer[self.len] = Some(t);
            self.len += 1;
        } else {
            self.lost += 1;
        }
    }
}

/// The loop's state between cycles.
pub struct ControlLoop {
    controller: AnyController,
    params: LoopParams,
    policy: Policy,
    dt: f64,
    plan: ReferencePlan,
    /// Stamp at which the current plan's time is 0; set at the first sample after balancing
    /// starts or a new setpoint is accepted.
    plan_start_ns: Option<u64>,
    /// Shapes the plan's raw reference into one within the envelope's rate and acceleration
    /// limits. It advances one control period per controller step, and carries its motion
    /// across a new setpoint (the reference stays continuous) and a resume.
    shaper: ReferenceShaper,
    /// The shaper must start again where the robot is: set when balancing starts afresh, so
    /// that the first reference is the robot's own position and heading, not a jump.
    shaper_from_robot: bool,
    state: State,
    last_cause: TransitionCause,
    session: Option<Session>,
    outage: Option<Outage>,
    consecutive_rejections: u32,
    /// When the previous cycle (sample or silent wait) began, for the stall check.
    last_cycle_ns: Option<u64>,
    /// Rejected samples of the followed session ahead of its last accepted seq: they were
    /// seen, so the next accepted sample's gap must not count them as missed too. Statistics
    /// only; validation never reads it.
    rejected_ahead: u64,
    command_seq: u64,
    /// The currents of the last command, for the slew limit.
    last_currents: (f64, f64),
    /// x_dot and ψ_dot of the newest accepted sample: a bring-up starts only with the wheels
    /// at rest.
    last_rates: (f64, f64),
    /// The bring-up pulse while the state is `BringUp`.
    pulse: Option<Pulse>,
    /// Setpoints and requests refused.
    setpoint_rejections: u64,
    transitions: PendingTransitions,
}

impl ControlLoop {
    /// A loop in its ready state (Armed with `auto_arm`, else Disarmed) with the default `plan`.
    /// Fails only when the envelope's limits or the period cannot make a shaper (not finite,
    /// not positive, x_min_m not below x_max_m), which the config's ranges rule out.
    pub fn new(
        controller: AnyController,
        params: LoopParams,
        plan: ReferencePlan,
    ) -> Result<Self, ShaperBuildError> {
        let policy = Policy {
            auto_arm: params.auto_arm,
        };
        let dt = seconds_from_ns(params.period_ns);
        let shaper = ReferenceShaper::new(&params.envelope.shaping_limits(), dt)?;
        Ok(ControlLoop {
            controller,
            dt,
            params,
            policy,
            plan,
            plan_start_ns: None,
            shaper,
            shaper_from_robot: true,
            state: policy.ready(),
            last_cause: if params.auto_arm {
                TransitionCause::AutoArm
            } else {
                TransitionCause::Startup
            },
            session: None,
            outage: None,
            consecutive_rejections: 0,
            last_cycle_ns: None,
            rejected_ahead: 0,
            command_seq: 0,
            last_currents: (0.0, 0.0),
            last_rates: (0.0, 0.0),
            pulse: None,
            setpoint_rejections: 0,
            transitions: PendingTransitions {
                buffer: [None; PendingTransitions::CAPACITY],
                len: 0,
                next_index: 0,
                lost: 0,
            },
        })
    }

    /// Setpoints and requests refused so far.
    pub fn setpoint_rejections(&self) -> u64 {
        self.setpoint_rejections
    }

    /// The lifecycle state.
    pub fn state(&self) -> State {
        self.state
    }

    pub fn mode(&self) -> Mode {
        self.state.mode()
    }

    pub fn fault(&self) -> FaultCode {
        self.state.fault()
    }

    pub fn last_cause(&self) -> TransitionCause {
        self.last_cause
    }

    pub fn controller(&self) -> &AnyController {
        &self.controller
    }

    pub fn params(&self) -> &LoopParams {
        &self.params
    }

    /// Hands every transition since the last call to `sink`, oldest first.
    pub fn drain_transitions(&mut self, mut sink: impl FnMut(Transition)) {
        let pending = &mut self.transitions;
        for slot in pending.buffer[..pending.len].iter_mut() {
            if let Some(t) = slot.take() {
                sink(t);
            }
        }
        pending.len = 0;
    }

    /// The running bring-up pulse, if any.
    pub fn pulse(&self) -> Option<&Pulse> {
        self.pulse.as_ref()
    }

    /// How long the control thread may wait for the next sample at `now_ns`: while current
    /// flows, no longer than the silence limit (a stale stop must come on time), and during
    /// a pulse not past its end (the zero command then goes out even without a sample);
    /// otherwise `idle_timeout_ns`.
    pub fn wait_timeout_ns(&self, now_ns: u64, idle_timeout_ns: u64) -> u64 {
        match (&self.pulse, self.state.drives_current()) {
            (Some(pulse), _) => self
                .silence_limit_ns()
                .min(pulse.ends_ns.saturating_sub(now_ns)),
            (None, true) => self.silence_limit_ns(),
            (None, false) => idle_timeout_ns,
        }
    }

    /// Transitions that did not fit the pending buffer between two drains (never expected: a
    /// cycle makes at most two, and the control thread drains after every call).
    pub fn transitions_lost(&self) -> u64 {
        self.transitions.lost
    }

    /// Asks the lifecycle table what `event` does now, and records a change of state.
    fn apply(&mut self, event: Event, now_ns: u64) -> Outcome {
        let outcome = transition(self.state, event, self.policy);
        if outcome.next != self.state {
            let from = self.state;
            // Leaving a pulse, whatever the reason: what it did goes with the transition.
            let pulse = match from {
                State::BringUp(_) => self
                    .pulse
                    .take()
                    .map(|p| p.report(event == Event::PulseEnd, &self.params.bringup)),
                _ => None,
            };
            self.state = outcome.next;
            self.last_cause = event.cause();
            if outcome.next == State::Balancing && event != Event::Resume {
                // A fresh start: forget what the controller learned, restart the plan, and
                // shape it from where the robot is.
                self.controller.reset();
                self.plan_start_ns = None;
                self.shaper_from_robot = true;
            }
            if !outcome.next.resumable() {
                self.outage = None;
            }
            self.transitions.push(Transition {
                index: 0,
                at_ns: now_ns,
                from,
                to: outcome.next,
                event,
                cause: self.last_cause,
                pulse,
            });
        }
        outcome
    }

    /// A zero-current command in the current mode that answers `sample` (or nothing).
    fn zero_command(&mut self, answers: Option<&StateSample>, now_ns: u64) -> CurrentCommand {
        self.command_seq += 1;
        self.last_currents = (0.0, 0.0);
        let mut command = CurrentCommand::zero(self.mode(), self.fault());
        command.seq = self.command_seq;
        command.issued_ns = now_ns;
        if let Some(sample) = answers {
            command.answers_seq = sample.seq;
            command.answers_session_id = sample.session_id;
            command.answers_stamp_ns = sample.stamp_ns;
        }
        command
    }

    /// Whether `sample`, sent from `port`, may reach the controller, and how it relates to the
    /// followed driver; or why not. Reads the loop's state, changes nothing.
    fn admit(
        &self,
        sample: &StateSample,
        port: PublisherPort,
        now_ns: u64,
    ) -> Result<Admission, RejectReason> {
        if sample.unknown_flags() != 0 {
            return Err(RejectReason::UnknownFlags);
        }
        if sample.session_id == 0 {
            return Err(RejectReason::ZeroSession);
        }
        let simulated = self.params.clock == SampleClock::Simulated;
        if sample.has_simulated_clock() != simulated {
            return Err(RejectReason::WrongClock);
        }
        if !sample.is_finite() {
            return Err(RejectReason::NonFinite);
        }
        let s = sample.state_array();
        let within = s[0].abs() <= bounds::POSITION_M
            && s[1].abs() <= bounds::SPEED_M_S
            && s[2].abs() <= bounds::PITCH_RAD
            && s[3].abs() <= bounds::RATE_RAD_S
            && s[4].abs() <= bounds::YAW_RAD
            && s[5].abs() <= bounds::RATE_RAD_S;
        if !within {
            return Err(RejectReason::OutOfBounds);
        }
        if !simulated {
            if sample.stamp_ns > now_ns.saturating_add(self.params.future_tolerance_ns) {
                return Err(RejectReason::StampInFuture);
            }
            if now_ns.saturating_sub(sample.stamp_ns) > self.params.stale_limit_ns {
                return Err(RejectReason::Stale);
            }
        }
        let Some(session) = self.session else {
            return Ok(Admission::Adopts);
        };
        // Another port is another driver, whatever session and seq it writes: the seq checks
        // below belong to the followed driver's own stream and say nothing about it.
        if session.port != port || session.id != sample.session_id {
            let alive = now_ns.saturating_sub(session.last_accepted_ns) <= self.silence_limit_ns();
            return if alive {
                Err(RejectReason::ForeignSession)
            } else {
                Ok(Admission::Adopts)
            };
        }
        if sample.seq <= session.last_seq {
            return Err(RejectReason::SeqNotIncreasing);
        }
        if sample.stamp_ns < session.last_stamp_ns {
            return Err(RejectReason::StampOutOfOrder);
        }
        let jump = sample.seq - session.last_seq;
        let period = self.params.period_ns.max(1);
        // A driver publishes one sample per period and never catches up with a burst, so
        // J samples take more than J - 1 periods of stamp time, and 1 + 1.25 per period
        // allows every genuine jump. A stray sample published before the genuine driver's
        // next one is less than 1.25 periods (one period plus the future tolerance) ahead of
        // the last stamp, so it can jump by at most 2 and cost the genuine driver at most two
        // samples, fewer than the default rejection limit of 3. A monotonic stamp is pinned to
        // this machine's clock, so its advance is the driver's; a simulated stamp is not, so
        // there the daemon's own clock counts (a lockstep plant advances by exactly one).
        let elapsed_ns = if simulated {
            now_ns.saturating_sub(session.last_accepted_ns)
        } else {
            sample.stamp_ns - session.last_stamp_ns
        };
        let allowed = 1 + elapsed_ns.saturating_mul(5) / period.saturating_mul(4);
        if jump > allowed {
            return Err(RejectReason::SeqJump);
        }
        if simulated
            && sample.stamp_ns - session.last_stamp_ns
                > jump.saturating_mul(2).saturating_mul(period)
        {
            return Err(RejectReason::StampOutOfOrder);
        }
        Ok(Admission::Continues { seq_gap: jump - 1 })
    }

    /// The event an accepted sample of the followed driver, sent from `port`, makes.
    fn classify(&self, sample: &StateSample, port: PublisherPort, now_ns: u64) -> Event {
        let pitch = sample.pitch_rad.abs();
        if pitch > self.params.fall_angle_rad {
            return Event::Fell;
        }
        // Only the driver that was balancing resumes: its port and its session. A sample that
        // copies the session id (and a seq past the last one) from another port is a new
        // driver, which needs `arm`.
        let resumes = self.state.resumable()
            && self.params.resume_within_ns > 0
            && self.outage.is_some_and(|o| {
                o.port == port
                    && o.session_id == sample.session_id
                    && now_ns.saturating_sub(o.started_ns) <= self.params.resume_within_ns
            });
        if resumes {
            Event::Resume
        } else if pitch < self.params.arm_angle_rad {
            Event::Upright
        } else {
            Event::Tilted
        }
    }

    /// One cycle for a newly received `sample`, which came from the publisher `port` (the
    /// transport's identity of its sender, [`balance_client::ReceivedState::port`]).
    /// `woke_ns` is when the thread woke for it; `clock` reads CLOCK_MONOTONIC (injected so
    /// tests control time).
    pub fn on_sample(
        &mut self,
        sample: &StateSample,
        port: PublisherPort,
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
        // The daemon's own stall: the driver has had no fresh command for longer than the
        // stale limit, whatever this sample says.
        let previous_cycle = self.last_cycle_ns.replace(woke_ns);
        let stalled_since = previous_cycle.filter(|&previous| {
            self.state.drives_current()
                && woke_ns.saturating_sub(previous) > self.silence_limit_ns()
        });
        // The driver followed before this sample: a stall's outage is its, even when this
        // sample adopts another driver.
        let followed = self.session;
        let event = match self.admit(sample, port, woke_ns) {
            Err(reason) => {
                record.flags |= flags::REJECTED;
                record.reject_reason = reason.code();
                self.consecutive_rejections = self.consecutive_rejections.saturating_add(1);
                if self.session.is_some_and(|s| {
                    s.port == port && s.id == sample.session_id && sample.seq > s.last_seq
                }) {
                    self.rejected_ahead += 1;
                }
                // Rejected samples do not keep the session alive: without an accepted one for
                // the stale limit, the samples are stale however many others arrive.
                let stale = self.session.is_some_and(|s| {
                    woke_ns.saturating_sub(s.last_accepted_ns) > self.silence_limit_ns()
                });
                // A driver that keeps sending garbage is alive: the rejection limit names the
                // fault better than staleness does, and it does not resume by itself.
                if stalled_since.is_some() {
                    Event::Stall
                } else if self.consecutive_rejections >= self.params.rejection_limit {
                    Event::RejectionLimit
                } else if stale {
                    self.note_outage_if_balancing();
                    Event::Stale
                } else {
                    Event::Rejected
                }
            }
            Ok(admission) => {
                self.consecutive_rejections = 0;
                let adopted = match admission {
                    Admission::Continues { seq_gap } => {
                        record.seq_gap = seq_gap.saturating_sub(self.rejected_ahead);
                        false
                    }
                    Admission::Adopts => true,
                };
                self.rejected_ahead = 0;
                self.session = Some(Session {
                    port,
                    id: sample.session_id,
                    last_seq: sample.seq,
                    last_stamp_ns: sample.stamp_ns,
                    last_accepted_ns: woke_ns,
                });
                self.last_rates = (sample.x_dot_m_s, sample.yaw_rate_rad_s);
                if stalled_since.is_some() {
                    Event::Stall
                } else if adopted && self.state.drives_current() {
                    // The followed driver went silent for the silence limit and another driver
                    // (another port, or another session) spoke first, before a silent cycle
                    // noticed. That is a stale stop, whatever the sample is (a probe or an
                    // end would otherwise adopt the newcomer without one, and its next sample
                    // would find the robot still balancing). The new driver is balanced only
                    // after `arm`; it is no resume: the outage belongs to the old driver.
                    Event::Stale
                } else if sample.is_session_end() {
                    // The driver stops on purpose: its session is over. Forgetting it means
                    // the next driver is adopted at once instead of after the silence limit,
                    // and the outage no one will come back from is no longer resumable.
                    self.session = None;
                    self.outage = None;
                    Event::DriverEnd
                } else if sample.is_probe() {
                    // A probe is heard and answered, and is no event of the lifecycle, except
                    // that it ends a pulse whose time is up, as every cycle does.
                    if !self.pulse.is_some_and(|p| p.is_over(woke_ns)) {
                        let command = self.zero_command(Some(sample), clock());
                        return self.finish(record, command);
                    }
                    Event::PulseEnd
                } else if let Some(pulse) = self.pulse.as_mut() {
                    pulse.observe(sample.x_dot_m_s, sample.yaw_rate_rad_s);
                    if pulse.is_over(woke_ns) {
                        Event::PulseEnd
                    } else {
                        self.classify(sample, port, woke_ns)
                    }
                } else {
                    self.classify(sample, port, woke_ns)
                }
            }
        };
        // Only a balancing robot's stall may resume by itself: a pulse never leads back to
        // current without an operator. The outage is the driver's that was balancing, not the
        // one this sample may have adopted: only the former may resume.
        if let (Event::Stall, Some(started_ns), Some(session), State::Balancing) =
            (event, stalled_since, followed, self.state)
        {
            self.outage = Some(Outage::of(session, started_ns));
        }
        match self.apply(event, woke_ns).current {
            Current::Zero => {
                let command = self.zero_command(Some(sample), clock());
                self.finish(record, command)
            }
            Current::Controller => self.balance(sample, record, clock),
            Current::Pulse(wheel) => self.pulse_command(sample, record, wheel, clock),
        }
    }

    /// The controller's command for `sample` while balancing: reference, controller step,
    /// current limit and slew limit. A non-finite output latches a fault and commands zero.
    fn balance(
        &mut self,
        sample: &StateSample,
        mut record: CycleRecord,
        mut clock: impl FnMut() -> u64,
    ) -> CycleOutput {
        let start = *self.plan_start_ns.get_or_insert(sample.stamp_ns);
        let raw = self
            .plan
            .at(seconds_from_ns(sample.stamp_ns.saturating_sub(start)));
        if self.shaper_from_robot {
            self.shaper.reset_to(&sample.state_array());
            self.shaper_from_robot = false;
        }
        let shaped = self.shaper.step(&raw);
        if shaped.held {
            // A ramp has run to the edge of the envelope (or a target lies beyond it): the
            // reference stops at the edge.
            record.flags |= flags::REFERENCE_HELD;
        }
        let reference = shaped.reference;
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
        let (left, right) = (out.currents.left_a, out.currents.right_a);
        if diag.is_safe_fallback() || !left.is_finite() || !right.is_finite() {
            let now = clock();
            self.apply(Event::ControllerFault, now);
            let command = self.zero_command(Some(sample), now);
            return self.finish(record, command);
        }
        if diag.weights_projected {
            record.flags |= flags::WEIGHTS_CLAMPED;
        }
        let limit = self.params.i_max_a;
        if diag.saturated_left || diag.saturated_right || left.abs() > limit || right.abs() > limit
        {
            record.flags |= flags::SATURATED;
        }
        let limited = WheelCurrents {
            left_a: left.clamp(-limit, limit),
            right_a: right.clamp(-limit, limit),
        };
        self.limited_command(sample, record, limited, clock)
    }

    /// The controller's `currents` (within the current limit) after the slew limit.
    fn limited_command(
        &mut self,
        sample: &StateSample,
        mut record: CycleRecord,
        currents: WheelCurrents,
        clock: impl FnMut() -> u64,
    ) -> CycleOutput {
        let (left, right) = (currents.left_a, currents.right_a);
        let slew = self.params.slew_a_per_period;
        let (previous_left, previous_right) = self.last_currents;
        let left_limited = left.clamp(previous_left - slew, previous_left + slew);
        let right_limited = right.clamp(previous_right - slew, previous_right + slew);
        if left_limited != left || right_limited != right {
            record.flags |= flags::SLEW_LIMITED;
        }
        let limited = WheelCurrents {
            left_a: left_limited,
            right_a: right_limited,
        };
        self.command_of(sample, record, limited, clock)
    }

    /// The bring-up pulse's command: `limits.bringup_current_a` (at most `limits.i_max_a`)
    /// in `wheel`, reached at the slew rate from what that wheel had (a soft start, as for
    /// every command, but never from below zero), and exactly zero in the other wheel at
    /// once, whatever it had: cutting is never slowed, and the pulse must show one wheel
    /// alone. (The previous command need not be zero: `disarm` and a new request can come
    /// between two samples.)
    fn pulse_command(
        &mut self,
        sample: &StateSample,
        mut record: CycleRecord,
        wheel: Wheel,
        clock: impl FnMut() -> u64,
    ) -> CycleOutput {
        let target = self.params.bringup.current_a.min(self.params.i_max_a);
        let (previous_left, previous_right) = self.last_currents;
        let previous = match wheel {
            Wheel::Left => previous_left,
            Wheel::Right => previous_right,
        };
        let amps = target.min(previous.max(0.0) + self.params.slew_a_per_period);
        if amps != target {
            record.flags |= flags::SLEW_LIMITED;
        }
        self.command_of(sample, record, WheelCurrents::only(wheel, amps), clock)
    }

    /// The command of `currents`, already limited, answering `sample`.
    fn command_of(
        &mut self,
        sample: &StateSample,
        record: CycleRecord,
        currents: WheelCurrents,
        mut clock: impl FnMut() -> u64,
    ) -> CycleOutput {
        let (left, right) = (currents.left_a, currents.right_a);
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
            mode: self.mode().code(),
            fault: self.fault().code(),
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
        self.last_cycle_ns = Some(now_ns);
        let session = self.session?;
        if now_ns.saturating_sub(session.last_accepted_ns) <= self.silence_limit_ns() {
            if !self.pulse.is_some_and(|p| p.is_over(now_ns)) {
                return None;
            }
            // The pulse's time is up without a new sample: end it on the daemon's clock, and
            // tell the driver at once. The zero command answers the last sample again, so a
            // driver still waiting for that sample's answer (the command service keeps only
            // the newest) takes this one: its current for that sample is now zero.
            self.apply(Event::PulseEnd, now_ns);
            let mut command = self.zero_command(None, now_ns);
            command.answers_seq = session.last_seq;
            command.answers_session_id = session.id;
            command.answers_stamp_ns = session.last_stamp_ns;
            return Some(command);
        }
        self.note_outage_if_balancing();
        self.apply(Event::Stale, now_ns);
        // Repeat the zero command on every silent wait: a driver that reconnects sees it.
        Some(self.zero_command(None, now_ns))
    }

    /// Remembers, before a stale stop, which driver was balancing and since when it has
    /// been silent, so that its return may resume.
    fn note_outage_if_balancing(&mut self) {
        if let (State::Balancing, Some(session)) = (self.state, self.session) {
            self.outage = Some(Outage::of(session, session.last_accepted_ns));
        }
    }

    /// How long a silence may last before the samples count as stale: the control thread waits at
    /// most this long while balancing.
    pub fn silence_limit_ns(&self) -> u64 {
        match self.params.clock {
            SampleClock::Monotonic => self.params.stale_limit_ns,
            SampleClock::Simulated => self.params.simulated_silence_ns,
        }
    }

    /// An operator setpoint or request, taken at `now_ns`: the daemon's verdict. A refusal
    /// changes nothing and is counted.
    pub fn on_request(&mut self, setpoint: &Setpoint, now_ns: u64) -> RequestVerdict {
        let verdict = match setpoint.decode_request() {
            Err(_) => RequestVerdict::UnknownRequest,
            Ok(Request::None) => self.take_reference(setpoint),
            Ok(Request::Arm) => self.apply(Event::Arm, now_ns).verdict,
            Ok(Request::Disarm) => self.apply(Event::Disarm, now_ns).verdict,
            Ok(Request::ResetFault) => self.apply(Event::Reset, now_ns).verdict,
            Ok(Request::BringUpLeft) => self.request_bringup(Wheel::Left, setpoint.seq, now_ns),
            Ok(Request::BringUpRight) => self.request_bringup(Wheel::Right, setpoint.seq, now_ns),
        };
        if !verdict.is_accepted() {
            self.setpoint_rejections += 1;
        }
        verdict
    }

    /// A bring-up pulse in `wheel` for the request `seq`. Where the table would start one, it
    /// needs the followed driver session's samples fresh (current flows only in answer to
    /// them, and they are what the pulse is judged on) and both wheels at rest (or the
    /// samples could not tell what the pulse did); elsewhere the table's verdict stands.
    fn request_bringup(&mut self, wheel: Wheel, seq: u64, now_ns: u64) -> RequestVerdict {
        let event = Event::BringUp(wheel);
        let starts = transition(self.state, event, self.policy).next == State::BringUp(wheel)
            && self.state != State::BringUp(wheel);
        if starts {
            let fresh = self.session.is_some_and(|s| {
                now_ns.saturating_sub(s.last_accepted_ns) <= self.silence_limit_ns()
            });
            if !fresh {
                return RequestVerdict::BringUpNeedsSamples;
            }
            let (x_dot, yaw_rate) = self.last_rates;
            if !self.params.bringup.at_rest(x_dot, yaw_rate) {
                return RequestVerdict::BringUpWheelsTurning;
            }
        }
        let outcome = self.apply(event, now_ns);
        if starts {
            self.pulse = Some(Pulse::start(wheel, seq, now_ns, &self.params.bringup));
        }
        outcome.verdict
    }

    /// A new reference, if it decodes, is finite and stays in the envelope.
    fn take_reference(&mut self, setpoint: &Setpoint) -> RequestVerdict {
        let (Ok(x), Ok(psi)) = (
            setpoint.x_trajectory.decode(),
            setpoint.psi_trajectory.decode(),
        ) else {
            return RequestVerdict::UnknownTrajectory;
        };
        if !setpoint.is_finite() {
            return RequestVerdict::NonFinite;
        }
        let plan = ReferencePlan {
            x: to_control_trajectory(&x),
            theta_d: setpoint.theta_d_rad,
            psi: to_control_trajectory(&psi),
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
        self.apply(Event::Shutdown, now_ns);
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
            clock: SampleClock::Monotonic,
            stale_limit_ns: 3 * PERIOD,
            simulated_silence_ns: 100 * PERIOD,
            future_tolerance_ns: PERIOD,
            i_max_a: 20.0,
            slew_a_per_period: 10.0,
            envelope: SetpointEnvelope {
                x_min_m: -5.0,
                x_max_m: 5.0,
                speed_max_m_s: 1.0,
                accel_max_m_s2: 0.5,
                yaw_rate_max_rad_s: 2.0,
                yaw_accel_max_rad_s2: 5.0,
                theta_d_max_rad: 0.5,
                frequency_max_hz: 500.0,
            },
            fall_angle_rad: 0.5,
            arm_angle_rad: 0.1,
            auto_arm,
            rejection_limit: 3,
            resume_within_ns: 50 * PERIOD,
            bringup: BringUpParams::new(
                &crate::config::BringUpConfig {
                    current_a: 0.3,
                    duration_ns: 400 * PERIOD,
                    min_speed_m_s: 0.02,
                },
                &RobotParams::default(),
            ),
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
        ControlLoop::new(controller, p, plan).unwrap()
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

    /// The port of the driver every test sample comes from unless a test says otherwise.
    const DRIVER: PublisherPort = PublisherPort::from_raw(0xd71e);
    /// Another process's publisher port.
    const OTHER: PublisherPort = PublisherPort::from_raw(0x0bad);

    fn step(c: &mut ControlLoop, s: &StateSample, now: u64) -> CycleOutput {
        step_from(c, DRIVER, s, now)
    }

    fn step_from(
        c: &mut ControlLoop,
        port: PublisherPort,
        s: &StateSample,
        now: u64,
    ) -> CycleOutput {
        c.on_sample(s, port, now, || now)
    }

    fn request(c: &mut ControlLoop, r: Request) -> RequestVerdict {
        c.on_request(&Setpoint::request(r), 0)
    }

    fn is_zero(out: &CycleOutput) -> bool {
        out.command.i_left_a == 0.0 && out.command.i_right_a == 0.0
    }

    fn rejected(out: &CycleOutput, reason: RejectReason) -> bool {
        out.record.flags & flags::REJECTED != 0 && out.record.reject_reason == reason.code()
    }

    /// A loop balancing session 7 after one sample at `now`.
    fn balancing_at(now: u64) -> ControlLoop {
        let mut c = control(params(true));
        step(&mut c, &sample(1, now, 0.0), now);
        assert_eq!(c.state(), State::Balancing);
        c
    }

    #[test]
    fn starts_disarmed_and_balances_only_upright_and_when_armed() {
        let mut c = control(params(false));
        let now = 10 * PERIOD;
        let out = step(&mut c, &sample(1, now, 0.0), now);
        assert!(is_zero(&out));
        assert_eq!(c.state(), State::Disarmed);
        assert_eq!(request(&mut c, Request::Arm), RequestVerdict::Accepted);
        assert_eq!(c.state(), State::Armed);
        // Tilted beyond the arm limit: armed, waiting.
        let out = step(&mut c, &sample(2, now + PERIOD, 0.2), now + PERIOD);
        assert!(is_zero(&out) && c.state() == State::Armed);
        let out = step(&mut c, &sample(3, now + 2 * PERIOD, 0.01), now + 2 * PERIOD);
        assert_eq!(c.state(), State::Balancing);
        assert_eq!(c.last_cause(), TransitionCause::Upright);
        assert!(!is_zero(&out), "balancing commands current");
        assert_eq!(out.command.answers_seq, 3);
        let mut seen = Vec::new();
        c.drain_transitions(|t| seen.push((t.index, t.from, t.to)));
        assert_eq!(
            seen,
            [
                (1, State::Disarmed, State::Armed),
                (2, State::Armed, State::Balancing)
            ]
        );
    }

    #[test]
    fn bad_samples_are_rejected_by_reason_and_never_reach_the_controller() {
        let now = 100 * PERIOD;
        let mut nan = sample(2, now, 0.0);
        nan.x_dot_m_s = f64::NAN;
        let cases = [
            (nan, RejectReason::NonFinite),
            (sample(2, now, 4.0), RejectReason::OutOfBounds),
            (sample(1, now, 0.0), RejectReason::SeqNotIncreasing),
            (
                sample(2, now + 5 * PERIOD, 0.0),
                RejectReason::StampInFuture,
            ),
            (sample(2, now - 10 * PERIOD, 0.0), RejectReason::Stale),
            (sample(2, now - 1, 0.0), RejectReason::StampOutOfOrder),
            (sample(1 << 62, now, 0.0), RejectReason::SeqJump),
            (
                StateSample {
                    flags: 1 << 9,
                    ..sample(2, now, 0.0)
                },
                RejectReason::UnknownFlags,
            ),
            (
                StateSample {
                    flags: StateSample::FLAG_SIMULATED_CLOCK,
                    ..sample(2, now, 0.0)
                },
                RejectReason::WrongClock,
            ),
            (
                StateSample {
                    session_id: 0,
                    ..sample(2, now, 0.0)
                },
                RejectReason::ZeroSession,
            ),
            (
                StateSample {
                    session_id: 8,
                    ..sample(1, now, 0.0)
                },
                RejectReason::ForeignSession,
            ),
        ];
        for (s, reason) in cases {
            let mut c = balancing_at(now);
            let out = step(&mut c, &s, now);
            assert!(rejected(&out, reason), "{reason:?}: {:?}", out.record);
            assert!(is_zero(&out), "{reason:?} must give zero current");
            assert!(
                out.record.sliding_s.is_nan(),
                "{reason:?} reached the controller"
            );
            // Nothing moved: the genuine driver's next sample is accepted and balanced.
            let next = step(&mut c, &sample(2, now + PERIOD, 0.0), now + PERIOD);
            assert_eq!(next.record.flags & flags::REJECTED, 0, "after {reason:?}");
            assert!(!is_zero(&next), "after {reason:?}");
        }
    }

    #[test]
    fn a_rejected_sample_is_not_also_counted_as_missed() {
        let now = 100 * PERIOD;
        let mut c = balancing_at(now);
        let mut nan = sample(2, now + PERIOD, 0.0);
        nan.pitch_rate_rad_s = f64::NAN;
        assert!(rejected(
            &step(&mut c, &nan, now + PERIOD),
            RejectReason::NonFinite
        ));
        // Seq 4 after 1: sample 3 was never seen, sample 2 was seen and rejected.
        let out = step(&mut c, &sample(4, now + 3 * PERIOD, 0.0), now + 3 * PERIOD);
        assert_eq!(out.record.seq_gap, 1);
    }

    #[test]
    fn consecutive_rejections_stop_the_robot_and_reset_or_arm_take_it_back() {
        for way_back in [Request::ResetFault, Request::Arm] {
            let now = 100 * PERIOD;
            let mut c = balancing_at(now);
            for k in 0..3 {
                let out = step(&mut c, &sample(1, now + k, 0.0), now + k);
                assert!(rejected(&out, RejectReason::SeqNotIncreasing));
            }
            assert_eq!(c.state(), State::StoppedRejections);
            // Good samples alone do not resume: the driver was sending garbage.
            let out = step(&mut c, &sample(2, now + PERIOD, 0.0), now + PERIOD);
            assert!(is_zero(&out) && c.state() == State::StoppedRejections);
            assert_eq!(request(&mut c, way_back), RequestVerdict::Accepted);
            assert_eq!(c.state(), State::Armed, "{way_back:?}");
            let out = step(&mut c, &sample(3, now + 2 * PERIOD, 0.0), now + 2 * PERIOD);
            assert!(!is_zero(&out) && c.state() == State::Balancing);
        }
    }

    #[test]
    fn a_fall_latches_until_reset() {
        let now = 10 * PERIOD;
        let mut c = balancing_at(now);
        let out = step(&mut c, &sample(2, now + PERIOD, 0.6), now + PERIOD);
        assert!(is_zero(&out));
        assert_eq!((c.mode(), c.fault()), (Mode::Fault, FaultCode::Fall));
        // Upright again, auto-arm configured, an arm request: still latched, and told so.
        assert_eq!(request(&mut c, Request::Arm), RequestVerdict::FaultLatched);
        assert_eq!(
            request(&mut c, Request::Disarm),
            RequestVerdict::FaultLatched
        );
        let out = step(&mut c, &sample(3, now + 2 * PERIOD, 0.0), now + 2 * PERIOD);
        assert!(is_zero(&out) && c.mode() == Mode::Fault);
        assert_eq!(c.setpoint_rejections(), 2);
        assert_eq!(
            request(&mut c, Request::ResetFault),
            RequestVerdict::Accepted
        );
        // auto_arm acts after a reset.
        assert_eq!(c.state(), State::Armed);
        step(&mut c, &sample(4, now + 3 * PERIOD, 0.0), now + 3 * PERIOD);
        assert_eq!(c.state(), State::Balancing);
    }

    #[test]
    fn disarm_holds_with_auto_arm_until_arm() {
        let now = 10 * PERIOD;
        let mut c = balancing_at(now);
        assert_eq!(request(&mut c, Request::Disarm), RequestVerdict::Accepted);
        for k in 2..20 {
            let out = step(&mut c, &sample(k, now + k * PERIOD, 0.0), now + k * PERIOD);
            assert!(is_zero(&out));
            assert_eq!(c.state(), State::Disarmed);
        }
        assert_eq!(
            request(&mut c, Request::ResetFault),
            RequestVerdict::Accepted,
            "reset from disarmed goes to the ready state"
        );
        assert_eq!(c.state(), State::Armed);
    }

    #[test]
    fn reset_while_balancing_is_refused_and_changes_nothing() {
        let now = 10 * PERIOD;
        let mut c = balancing_at(now);
        assert_eq!(
            request(&mut c, Request::ResetFault),
            RequestVerdict::NothingToReset
        );
        assert_eq!(c.state(), State::Balancing);
        assert_eq!(c.setpoint_rejections(), 1);
    }

    #[test]
    fn silence_stops_the_robot_and_a_new_session_needs_arming() {
        let now = 10 * PERIOD;
        let mut c = balancing_at(now);
        assert_eq!(
            c.on_silence(now + 2 * PERIOD),
            None,
            "within the stale limit"
        );
        let command = c.on_silence(now + 4 * PERIOD).expect("a zero command");
        assert_eq!((command.i_left_a, command.i_right_a), (0.0, 0.0));
        assert_eq!(c.state(), State::StoppedStale);
        // A restarted plant: new session, seq starts over. Accepted, but not balanced.
        let restarted = StateSample {
            session_id: 8,
            ..sample(1, now + 10 * PERIOD, 0.0)
        };
        let out = step(&mut c, &restarted, now + 10 * PERIOD);
        assert!(out.record.flags & flags::REJECTED == 0);
        assert!(is_zero(&out));
        assert_eq!(c.state(), State::StoppedStale);
        assert_eq!(request(&mut c, Request::Arm), RequestVerdict::Accepted);
        let again = StateSample {
            session_id: 8,
            ..sample(2, now + 11 * PERIOD, 0.0)
        };
        assert!(!is_zero(&step(&mut c, &again, now + 11 * PERIOD)));
    }

    #[test]
    fn a_new_session_that_speaks_first_after_silence_stops_the_robot_until_arm() {
        // The followed driver went silent past the stale limit, and before the daemon woke to
        // notice, another session's sample came: it must not take over the current.
        let now = 10 * PERIOD;
        let mut c = balancing_at(now);
        let other = |seq, at| StateSample {
            session_id: 9,
            ..sample(seq, at, 0.0)
        };
        assert_eq!(
            c.on_silence(now + 2 * PERIOD),
            None,
            "within the stale limit"
        );
        let at = now + 4 * PERIOD;
        let out = step(&mut c, &other(1, at), at);
        assert_eq!(
            out.record.flags & flags::REJECTED,
            0,
            "accepted: the old one is silent"
        );
        assert!(is_zero(&out), "no current for a session nobody armed");
        assert_eq!(c.state(), State::StoppedStale);
        let out = step(&mut c, &other(2, at + PERIOD), at + PERIOD);
        assert!(
            is_zero(&out) && c.state() == State::StoppedStale,
            "no resume either"
        );
        assert_eq!(request(&mut c, Request::Arm), RequestVerdict::Accepted);
        assert!(!is_zero(&step(
            &mut c,
            &other(3, at + 2 * PERIOD),
            at + 2 * PERIOD
        )));
    }

    #[test]
    fn another_port_that_continues_the_session_gets_no_current_and_never_resumes() {
        // The attack: read the driver's session and seq, wait for the driver to die, publish
        // from a port of one's own within the resume window, session copied, seq a few past
        // the last one, stamped now.
        for copy_session in [true, false] {
            let now = 10 * PERIOD;
            let mut c = balancing_at(now);
            for seq in 2..=5 {
                let t = now + (seq - 1) * PERIOD;
                assert!(!is_zero(&step(&mut c, &sample(seq, t, 0.0), t)));
            }
            // While the driver is alive, the other port is refused whatever it writes.
            let t = now + 5 * PERIOD;
            let out = step_from(&mut c, OTHER, &sample(6, t, 0.0), t);
            assert!(rejected(&out, RejectReason::ForeignSession), "{out:?}");
            let out = step(&mut c, &sample(6, t, 0.0), t);
            assert!(!is_zero(&out), "the driver is not locked out");
            // The driver dies: a stale stop.
            assert!(c.on_silence(t + 4 * PERIOD).is_some());
            assert_eq!(c.state(), State::StoppedStale);
            drained(&mut c);
            let session = if copy_session { 7 } else { 0xbad };
            for k in 0..20 {
                let at = t + (5 + k) * PERIOD;
                let impostor = StateSample {
                    session_id: session,
                    ..sample(9 + k, at, 0.0)
                };
                let out = step_from(&mut c, OTHER, &impostor, at);
                assert_eq!(
                    out.record.flags & flags::REJECTED,
                    0,
                    "a new driver: adopted"
                );
                assert!(is_zero(&out), "sample {k}: {out:?}");
                assert_eq!(c.state(), State::StoppedStale);
            }
            assert!(
                drained(&mut c).is_empty(),
                "no resume, no transition at all"
            );
            // The operator decides: after arm the new driver is balanced.
            assert_eq!(request(&mut c, Request::Arm), RequestVerdict::Accepted);
            let at = t + 25 * PERIOD;
            let out = step_from(
                &mut c,
                OTHER,
                &StateSample {
                    session_id: session,
                    ..sample(29, at, 0.0)
                },
                at,
            );
            assert!(!is_zero(&out) && c.state() == State::Balancing);
            assert_eq!(c.last_cause(), TransitionCause::Upright);
        }
    }

    #[test]
    fn the_same_port_and_session_resume_and_nothing_else_does() {
        let now = 10 * PERIOD;
        for (port, session, resumes) in [
            (DRIVER, 7, true),
            (OTHER, 7, false),
            (DRIVER, 8, false),
            (OTHER, 8, false),
        ] {
            let mut c = balancing_at(now);
            assert!(c.on_silence(now + 4 * PERIOD).is_some());
            let back = now + 10 * PERIOD;
            // Tilted beyond the arm angle: only a resume can take it back.
            let s = StateSample {
                session_id: session,
                ..sample(3, back, 0.2)
            };
            let out = step_from(&mut c, port, &s, back);
            assert_eq!(out.record.flags & flags::REJECTED, 0);
            assert_eq!(
                c.state() == State::Balancing,
                resumes,
                "{port:?} session {session}"
            );
            assert_eq!(!is_zero(&out), resumes);
        }
    }

    #[test]
    fn another_port_that_speaks_first_after_a_daemon_stall_does_not_resume_it() {
        // The daemon stalled while its driver died; the first sample after the stall comes
        // from another port that copied the session. The stall's outage is the dead
        // driver's: the newcomer must not resume it.
        let now = 10 * PERIOD;
        let mut c = balancing_at(now);
        let woke = now + 10 * PERIOD;
        let out = step_from(&mut c, OTHER, &sample(11, woke, 0.0), woke);
        assert!(is_zero(&out));
        assert_eq!(c.state(), State::StoppedStall);
        for k in 1..10 {
            let at = woke + k * PERIOD;
            let out = step_from(&mut c, OTHER, &sample(11 + k, at, 0.0), at);
            assert!(is_zero(&out), "sample {k} after the stall: {out:?}");
            assert_eq!(c.state(), State::StoppedStall);
        }
    }

    #[test]
    fn a_probe_from_another_port_after_the_drivers_silence_is_a_stale_stop() {
        // A probe adopts its sender without a lifecycle event; while balancing that would
        // hand the newcomer a robot that is still Balancing, and its next sample current.
        let now = 10 * PERIOD;
        let mut c = balancing_at(now);
        assert_eq!(
            c.on_silence(now + 2 * PERIOD),
            None,
            "within the stale limit"
        );
        let at = now + 4 * PERIOD;
        let probe = StateSample {
            flags: StateSample::FLAG_PROBE,
            ..sample(3, at, 0.0)
        };
        let out = step_from(&mut c, OTHER, &probe, at);
        assert!(is_zero(&out));
        assert_eq!(c.state(), State::StoppedStale);
        let out = step_from(&mut c, OTHER, &sample(4, at + PERIOD, 0.0), at + PERIOD);
        assert!(is_zero(&out) && c.state() == State::StoppedStale, "{out:?}");
    }

    /// The last sample of session 7: the driver stops on purpose.
    fn session_end(seq: u64, now: u64) -> StateSample {
        StateSample {
            flags: StateSample::FLAG_SESSION_END,
            ..sample(seq, now, 0.0)
        }
    }

    #[test]
    fn a_driver_that_ends_its_session_disarms_the_robot_and_the_next_driver_needs_arm() {
        let now = 10 * PERIOD;
        let mut c = balancing_at(now);
        drained(&mut c);
        let out = step(&mut c, &session_end(2, now + PERIOD), now + PERIOD);
        assert!(is_zero(&out), "the end is answered with zero");
        assert_eq!(out.record.flags & flags::REJECTED, 0, "a valid sample");
        assert_eq!(c.state(), State::Disarmed);
        assert_eq!(c.last_cause(), TransitionCause::DriverEnded);
        let log = drained(&mut c);
        assert_eq!(log.len(), 1, "{log:?}");
        assert_eq!(
            log[0].describe(),
            "Balancing -> Disarmed on driver end (cause DriverEnded)"
        );
        // The silence after it is no stale stop, and a new driver (auto_arm notwithstanding)
        // gets current only after arm; it is adopted at once, not after the silence limit.
        assert_eq!(c.on_silence(now + 10 * PERIOD), None);
        assert_eq!(c.state(), State::Disarmed);
        let next = |seq, at| StateSample {
            session_id: 8,
            ..sample(seq, at, 0.0)
        };
        let at = now + 2 * PERIOD;
        let out = step(&mut c, &next(1, at), at);
        assert!(out.record.flags & flags::REJECTED == 0 && is_zero(&out));
        assert_eq!(request(&mut c, Request::Arm), RequestVerdict::Accepted);
        assert!(!is_zero(&step(&mut c, &next(2, at + PERIOD), at + PERIOD)));
    }

    #[test]
    fn an_ended_session_never_resumes_a_stale_stop() {
        let now = 10 * PERIOD;
        let mut c = balancing_at(now);
        assert!(c.on_silence(now + 4 * PERIOD).is_some());
        assert_eq!(c.state(), State::StoppedStale);
        // Back within the resume window, but only to say it ends: disarmed, and a later
        // sample of that session resumes nothing.
        let back = now + 5 * PERIOD;
        assert!(is_zero(&step(&mut c, &session_end(2, back), back)));
        assert_eq!(c.state(), State::Disarmed);
        let out = step(&mut c, &sample(3, back + PERIOD, 0.0), back + PERIOD);
        assert!(is_zero(&out));
        assert_eq!(c.state(), State::Disarmed);
    }

    #[test]
    fn a_brief_dropout_resumes_balancing_and_a_long_one_needs_arming() {
        let now = 10 * PERIOD;
        for (silence, resumes) in [(10 * PERIOD, true), (60 * PERIOD, false)] {
            let mut c = balancing_at(now);
            assert!(c.on_silence(now + 4 * PERIOD).is_some());
            assert_eq!(c.state(), State::StoppedStale);
            let back = now + silence;
            // Tilted beyond the arm angle: only a resume can take it back.
            let out = step(&mut c, &sample(2, back, 0.2), back);
            if resumes {
                assert_eq!(c.state(), State::Balancing, "silence {silence} ns");
                assert_eq!(c.last_cause(), TransitionCause::Resumed);
                assert!(!is_zero(&out));
            } else {
                assert_eq!(c.state(), State::StoppedStale, "silence {silence} ns");
                assert!(is_zero(&out));
            }
        }
    }

    #[test]
    fn a_new_session_whose_first_sample_ends_the_wait_past_the_stale_limit_needs_arm() {
        // While balancing the loop waits at most the stale limit, so a restarted driver's
        // first sample can end that wait just past the limit, before any silent wait saw the
        // old session go: the wake-up is then a stall. The stall's outage belongs to the
        // session that was balancing, never to the newcomer, or the newcomer's next sample
        // would "resume" with nobody's arm (found by running the motor-driver example twice
        // in a row).
        let now = 10 * PERIOD;
        let mut c = balancing_at(now);
        let other = |seq, at| StateSample {
            session_id: 9,
            ..sample(seq, at, 0.0)
        };
        let at = now + 4 * PERIOD;
        let out = step(&mut c, &other(1, at), at);
        assert_eq!(
            out.record.flags & flags::REJECTED,
            0,
            "accepted: the old one is silent"
        );
        assert!(is_zero(&out), "no current for a session nobody armed");
        assert_eq!(c.state(), State::StoppedStall);
        for k in 1..=10 {
            let t = at + k * PERIOD;
            let out = step(&mut c, &other(1 + k, t), t);
            assert!(is_zero(&out), "sample {k} after: no resume");
            assert_eq!(c.state(), State::StoppedStall);
        }
        assert_eq!(request(&mut c, Request::Arm), RequestVerdict::Accepted);
        let t = at + 11 * PERIOD;
        assert!(!is_zero(&step(&mut c, &other(12, t), t)));
        // The balancing session itself coming back after such a stall still resumes.
        let mut c = balancing_at(now);
        let out = step(&mut c, &sample(5, at, 0.0), at);
        assert!(is_zero(&out) && c.state() == State::StoppedStall);
        step(&mut c, &sample(6, at + PERIOD, 0.0), at + PERIOD);
        assert_eq!(c.state(), State::Balancing, "its own session resumes");
    }

    #[test]
    fn a_stalled_daemon_stops_and_resumes_only_after_a_brief_stall() {
        let now = 10 * PERIOD;
        for (stall, resumes) in [(10 * PERIOD, true), (200 * PERIOD, false)] {
            let mut c = balancing_at(now);
            // The driver kept publishing; the daemon woke `stall` later with a fresh sample.
            let woke = now + stall;
            let seq = 1 + stall / PERIOD;
            let out = step(&mut c, &sample(seq, woke, 0.0), woke);
            assert!(is_zero(&out), "the first command after a stall is zero");
            assert_eq!(out.record.flags & flags::REJECTED, 0);
            assert_eq!(c.state(), State::StoppedStall);
            assert_eq!(c.fault(), FaultCode::DaemonStall);
            let next = woke + PERIOD;
            let out = step(&mut c, &sample(seq + 1, next, 0.0), next);
            assert_eq!(c.state() == State::Balancing, resumes, "stall {stall} ns");
            assert_eq!(!is_zero(&out), resumes);
        }
    }

    #[test]
    fn a_simulated_clock_daemon_takes_only_simulated_samples() {
        let mut p = params(true);
        p.clock = SampleClock::Simulated;
        let mut c = control(p);
        let simulated = |seq: u64| StateSample {
            flags: StateSample::FLAG_SIMULATED_CLOCK,
            stamp_ns: seq * PERIOD,
            ..sample(seq, 0, 0.0)
        };
        // Stamps far from the wall clock are fine on a simulated clock.
        let out = step(&mut c, &simulated(1), 1_000 * PERIOD);
        assert!(!is_zero(&out));
        let out = step(&mut c, &sample(2, 1_001 * PERIOD, 0.0), 1_001 * PERIOD);
        assert!(rejected(&out, RejectReason::WrongClock));
        // A stamp far ahead of what the seq allows is refused, and moves nothing.
        let far = StateSample {
            stamp_ns: u64::MAX,
            ..simulated(2)
        };
        let out = step(&mut c, &far, 1_002 * PERIOD);
        assert!(rejected(&out, RejectReason::StampOutOfOrder));
        let out = step(&mut c, &simulated(2), 1_003 * PERIOD);
        assert_eq!(out.record.flags & flags::REJECTED, 0);
        assert_eq!(c.silence_limit_ns(), 100 * PERIOD);
    }

    #[test]
    fn a_probe_is_answered_with_zero_and_never_arms_or_steps_the_controller() {
        let mut c = control(params(true));
        let now = 10 * PERIOD;
        let probe = StateSample {
            flags: StateSample::FLAG_PROBE,
            ..sample(1, now, 0.0)
        };
        let out = step(&mut c, &probe, now);
        assert!(is_zero(&out) && out.record.flags & flags::REJECTED == 0);
        assert_eq!(out.command.answers_seq, 1);
        assert_eq!(c.state(), State::Armed);
        // The same session goes on; its first real sample balances.
        let out = step(&mut c, &sample(2, now + PERIOD, 0.0), now + PERIOD);
        assert!(!is_zero(&out) && c.state() == State::Balancing);
    }

    #[test]
    fn setpoints_outside_the_envelope_are_refused_with_the_reason_and_counted() {
        let mut c = control(params(true));
        let x = |x: TrajectoryWire| Setpoint::new(x, TrajectoryWire::hold(0.0), 0.0);
        let psi = |psi: TrajectoryWire| Setpoint::new(TrajectoryWire::hold(0.0), psi, 0.0);
        let leaning = Setpoint::new(TrajectoryWire::hold(0.0), TrajectoryWire::hold(0.0), 0.7);
        let mut unknown_kind = x(TrajectoryWire::hold(50.0));
        unknown_kind.x_trajectory.kind = 99;
        let mut unknown_request = Setpoint::request(Request::Arm);
        unknown_request.request = 77;
        let cases = [
            (
                x(TrajectoryWire::hold(50.0)),
                RequestVerdict::OutsideEnvelopeX,
            ),
            (
                x(TrajectoryWire::step(0.0, -5.5, 1.0)),
                RequestVerdict::OutsideEnvelopeX,
            ),
            (
                x(TrajectoryWire::ramp(0.0, 3.0, 0.0)),
                RequestVerdict::OutsideEnvelopeXSpeed,
            ),
            // 0.1 m at 1.5 Hz: 0.94 m/s at most, but 8.9 m/s² against 0.5.
            (
                x(TrajectoryWire::sine(0.0, 0.1, 1.5, 0.0)),
                RequestVerdict::OutsideEnvelopeXAccel,
            ),
            (
                psi(TrajectoryWire::sine(0.0, 1.0, 1.0, 0.0)),
                RequestVerdict::OutsideEnvelopeYawRate,
            ),
            // 0.3 rad at 1 Hz: 1.9 rad/s, but 11.8 rad/s² against 5.
            (
                psi(TrajectoryWire::sine(0.0, 0.3, 1.0, 0.0)),
                RequestVerdict::OutsideEnvelopeYawAccel,
            ),
            (
                psi(TrajectoryWire::hold(1e300)),
                RequestVerdict::OutsideEnvelopePsi,
            ),
            (
                psi(TrajectoryWire::step(0.0, -2e6, 0.0)),
                RequestVerdict::OutsideEnvelopePsi,
            ),
            (leaning, RequestVerdict::OutsideEnvelopeThetaD),
            (x(TrajectoryWire::hold(f64::NAN)), RequestVerdict::NonFinite),
            // Finite parameters whose derivatives are not: ω = 2π·1e308 overflows, and so do
            // amplitude · ω (0 · ∞) and offset + amplitude.
            (
                x(TrajectoryWire::sine(0.0, 5e-324, 1e308, 0.0)),
                RequestVerdict::DerivativeNotFinite,
            ),
            (
                psi(TrajectoryWire::sine(0.0, 0.0, 1e308, 0.0)),
                RequestVerdict::DerivativeNotFinite,
            ),
            (
                psi(TrajectoryWire::sine(1e308, 1e308, 0.0, 0.0)),
                RequestVerdict::DerivativeNotFinite,
            ),
            (
                x(TrajectoryWire::sine(0.0, 1e-9, 600.0, 0.0)),
                RequestVerdict::FrequencyAboveNyquist,
            ),
            (unknown_kind, RequestVerdict::UnknownTrajectory),
            (unknown_request, RequestVerdict::UnknownRequest),
        ];
        for (setpoint, verdict) in cases {
            assert_eq!(c.on_request(&setpoint, 0), verdict, "{setpoint:?}");
        }
        assert_eq!(c.setpoint_rejections(), cases.len() as u64);
        // Inside the envelope: taken. A step or a hold however far inside the range is
        // shaped, not refused.
        for fine in [
            Setpoint::new(
                TrajectoryWire::ramp(0.0, 0.5, 0.0),
                TrajectoryWire::sine(0.0, 0.1, 1.0, 0.0),
                0.0,
            ),
            Setpoint::new(
                TrajectoryWire::step(0.0, 5.0, 0.0),
                TrajectoryWire::hold(-1e6),
                -0.5,
            ),
        ] {
            assert_eq!(c.on_request(&fine, 0), RequestVerdict::Accepted, "{fine:?}");
        }
        assert_eq!(c.setpoint_rejections(), cases.len() as u64);
    }

    #[test]
    fn a_far_step_is_shaped_from_where_the_robot_is_within_the_limits() {
        let mut c = control(params(true));
        let far = Setpoint::new(
            TrajectoryWire::step(0.0, 5.0, 0.0),
            TrajectoryWire::hold(1e6),
            0.0,
        );
        assert!(c.on_request(&far, 0).is_accepted());
        let at = |x: f64, psi: f64, seq: u64| StateSample {
            x_m: x,
            yaw_rad: psi,
            ..sample(seq, seq * PERIOD, 0.0)
        };
        // The first reference is the robot's own position and heading, not the step's 5 m.
        let first = step(&mut c, &at(-0.25, 0.5, 1), PERIOD);
        assert_eq!(first.record.reference[0], -0.25);
        assert_eq!(first.record.reference[6], 0.5);
        let (mut x_d, mut psi_d) = (0.0, 0.0);
        for k in 2..=12_000 {
            let out = step(&mut c, &at(-0.25, 0.5, k), k * PERIOD);
            let r = out.record.reference;
            assert!(r[1].abs() <= 1.0 && r[2].abs() <= 0.5, "x at {k}: {r:?}");
            assert!(r[7].abs() <= 2.0 && r[8].abs() <= 5.0, "psi at {k}: {r:?}");
            (x_d, psi_d) = (r[0], r[6]);
        }
        // 5.25 m at 1 m/s and 0.5 m/s²: 2 s each way to and from full speed, 3.25 s at it.
        assert!((x_d - 5.0).abs() < 1e-9, "x_d {x_d} after 12 s");
        assert!(
            (psi_d - (0.5 + 2.0 * 12.0 - 0.4)).abs() < 1e-2,
            "psi_d {psi_d}"
        );
    }

    #[test]
    fn a_ramp_is_held_at_the_edge_of_the_envelope() {
        let mut c = control(params(true));
        let ramp = Setpoint::new(
            TrajectoryWire::ramp(0.0, 1.0, 0.0),
            TrajectoryWire::hold(0.0),
            0.0,
        );
        assert!(c.on_request(&ramp, 0).is_accepted());
        step(&mut c, &sample(1, 0, 0.0), 0);
        // 10 s into a 1 m/s ramp the reference would be at 10 m; the envelope ends at 5 m.
        // Samples every period keep the daemon from seeing a stall.
        let mut out = None;
        for k in 1..=10_000 {
            out = Some(step(&mut c, &sample(k + 1, k * PERIOD, 0.0), k * PERIOD));
        }
        let out = out.unwrap();
        assert_eq!(out.record.reference[0], 5.0);
        assert!(out.record.flags & flags::REFERENCE_HELD != 0);
    }

    /// A fresh sample of session 7 with the wheels at these rates.
    fn turning(seq: u64, now: u64, x_dot: f64, yaw_rate: f64) -> StateSample {
        StateSample {
            x_dot_m_s: x_dot,
            yaw_rate_rad_s: yaw_rate,
            ..sample(seq, now, 0.0)
        }
    }

    fn bringup(c: &mut ControlLoop, wheel: Wheel, seq: u64, now: u64) -> RequestVerdict {
        let request = match wheel {
            Wheel::Left => Request::BringUpLeft,
            Wheel::Right => Request::BringUpRight,
        };
        let mut setpoint = Setpoint::request(request);
        setpoint.seq = seq;
        c.on_request(&setpoint, now)
    }

    /// A disarmed loop that has heard one sample at `now`.
    fn disarmed_at(now: u64) -> ControlLoop {
        let mut c = control(params(false));
        step(&mut c, &sample(1, now, 0.0), now);
        assert_eq!(c.state(), State::Disarmed);
        c
    }

    fn drained(c: &mut ControlLoop) -> Vec<Transition> {
        let mut seen = Vec::new();
        c.drain_transitions(|t| seen.push(t));
        seen
    }

    #[test]
    fn a_pulse_drives_one_wheel_until_its_time_is_up_then_zero_and_disarmed() {
        let now = 10 * PERIOD;
        let d = RobotParams::default().d;
        for (wheel, sign, expected) in [
            (Wheel::Left, 1.0, RequestVerdict::BringUpAsDocumented),
            (Wheel::Right, 1.0, RequestVerdict::BringUpAsDocumented),
            // The samples show the wheel turning backwards: its current or its encoder has
            // the wrong sign.
            (Wheel::Left, -1.0, RequestVerdict::BringUpReversed),
        ] {
            let mut c = disarmed_at(now);
            drained(&mut c);
            assert_eq!(bringup(&mut c, wheel, 42, now), RequestVerdict::Accepted);
            assert_eq!(c.state(), State::BringUp(wheel));
            assert_eq!(c.mode(), Mode::BringUp);
            let ends = c.pulse().unwrap().ends_ns;
            assert_eq!(ends, now + 400 * PERIOD);
            // The wheel's rim speed grows; a left wheel turns ψ negative, a right one positive.
            let yaw_sign = if wheel == Wheel::Left { -1.0 } else { 1.0 };
            let mut k = 1;
            loop {
                let t = now + k * PERIOD;
                let v = sign * 0.002 * k as f64;
                let out = step(&mut c, &turning(1 + k, t, v / 2.0, yaw_sign * v / d), t);
                if t >= ends {
                    assert!(is_zero(&out), "no current from the pulse's end on");
                    break;
                }
                let currents = WheelCurrents {
                    left_a: out.command.i_left_a,
                    right_a: out.command.i_right_a,
                };
                assert_eq!(currents, WheelCurrents::only(wheel, 0.3), "sample {k}");
                assert_eq!(out.command.decode_mode(), Ok(Mode::BringUp));
                assert_eq!(out.command.answers_seq, 1 + k);
                k += 1;
            }
            assert_eq!(k, 400, "one answer with current per period of the pulse");
            assert_eq!(c.state(), State::Disarmed);
            assert_eq!(c.last_cause(), TransitionCause::PulseComplete);
            let seen = drained(&mut c);
            let [start, end] = &seen[..] else {
                panic!("{seen:?}")
            };
            assert_eq!((start.to, start.pulse), (State::BringUp(wheel), None));
            assert_eq!(end.event, Event::PulseEnd);
            let report = end.pulse.expect("the end carries the pulse's report");
            assert_eq!(
                (report.wheel, report.request_seq, report.result),
                (wheel, 42, expected)
            );
            assert_eq!(report.samples, 399, "every sample after the first");
            // Afterwards nothing flows, whatever comes.
            let t = ends + PERIOD;
            assert!(is_zero(&step(&mut c, &sample(402, t, 0.0), t)));
        }
    }

    #[test]
    fn a_pulse_starts_only_disarmed_with_fresh_samples_and_the_wheels_at_rest() {
        let now = 10 * PERIOD;
        // Balancing, armed: refused, nothing changes.
        let mut c = balancing_at(now);
        assert_eq!(
            bringup(&mut c, Wheel::Left, 1, now),
            RequestVerdict::BringUpNeedsDisarmed
        );
        assert_eq!(c.state(), State::Balancing);
        let mut armed = control(params(true));
        assert_eq!(
            bringup(&mut armed, Wheel::Right, 1, now),
            RequestVerdict::BringUpNeedsDisarmed
        );
        // Disarmed, but no driver yet, or its samples stale.
        let mut c = control(params(false));
        assert_eq!(
            bringup(&mut c, Wheel::Left, 1, now),
            RequestVerdict::BringUpNeedsSamples
        );
        let mut c = disarmed_at(now);
        assert_eq!(
            bringup(&mut c, Wheel::Left, 1, now + 4 * PERIOD),
            RequestVerdict::BringUpNeedsSamples
        );
        // A wheel still coasting.
        let mut c = control(params(false));
        step(&mut c, &turning(1, now, 0.05, 0.0), now);
        assert_eq!(
            bringup(&mut c, Wheel::Left, 1, now),
            RequestVerdict::BringUpWheelsTurning
        );
        assert_eq!(c.state(), State::Disarmed);
        assert_eq!(c.setpoint_rejections(), 1);
        // While one runs, only disarm is taken, and it ends the pulse at once.
        let mut c = disarmed_at(now);
        assert!(bringup(&mut c, Wheel::Left, 1, now).is_accepted());
        for asked in [Request::Arm, Request::ResetFault, Request::BringUpRight] {
            assert_eq!(
                request(&mut c, asked),
                RequestVerdict::BringUpRunning,
                "{asked:?}"
            );
        }
        assert_eq!(request(&mut c, Request::Disarm), RequestVerdict::Accepted);
        assert_eq!(c.state(), State::Disarmed);
        let report = drained(&mut c).last().unwrap().pulse.unwrap();
        assert_eq!(report.result, RequestVerdict::BringUpAborted);
    }

    #[test]
    fn the_pulse_ends_on_the_daemons_clock_even_without_a_sample() {
        let now = 10 * PERIOD;
        let mut c = disarmed_at(now);
        assert!(bringup(&mut c, Wheel::Right, 5, now).is_accepted());
        // Samples every period keep it alive; the wait never runs past the end.
        let mut t = now;
        for k in 2..=399 {
            t = now + (k - 1) * PERIOD;
            assert!(!is_zero(&step(&mut c, &sample(k, t, 0.0), t)));
        }
        let ends = c.pulse().unwrap().ends_ns;
        let wait = c.wait_timeout_ns(t, 1_000 * PERIOD);
        assert!(wait <= c.silence_limit_ns(), "{wait}");
        assert_eq!(t + wait, ends, "the control thread wakes at the end");
        let zero = c.on_silence(ends).expect("a zero command at the end");
        assert_eq!((zero.i_left_a, zero.i_right_a), (0.0, 0.0));
        assert_eq!(c.state(), State::Disarmed);
        let end = drained(&mut c).pop().unwrap();
        assert_eq!(end.event, Event::PulseEnd);
        // No samples moved the wheel: no motion.
        assert_eq!(end.pulse.unwrap().result, RequestVerdict::BringUpNoMotion);
    }

    #[test]
    fn stale_samples_and_stalls_abort_a_pulse_and_never_resume_into_balancing() {
        let now = 10 * PERIOD;
        // The driver falls silent: a stale stop, which its return does not resume.
        let mut c = control(params(false));
        step(&mut c, &sample(1, now, 0.0), now);
        assert!(bringup(&mut c, Wheel::Left, 1, now).is_accepted());
        step(&mut c, &sample(2, now + PERIOD, 0.0), now + PERIOD);
        assert!(c.on_silence(now + 5 * PERIOD).is_some());
        assert_eq!(c.state(), State::StoppedStale);
        let back = now + 6 * PERIOD;
        assert!(is_zero(&step(&mut c, &sample(3, back, 0.0), back)));
        assert_eq!(c.state(), State::StoppedStale);
        let stop = drained(&mut c).pop().unwrap();
        assert_eq!(stop.event, Event::Stale);
        assert_eq!(stop.pulse.unwrap().result, RequestVerdict::BringUpAborted);
        // The daemon itself stalls mid-pulse: a stall stop, which does not resume either.
        let mut c = disarmed_at(now);
        assert!(bringup(&mut c, Wheel::Left, 1, now).is_accepted());
        step(&mut c, &sample(2, now + PERIOD, 0.0), now + PERIOD);
        let woke = now + 10 * PERIOD;
        assert!(is_zero(&step(&mut c, &sample(11, woke, 0.0), woke)));
        assert_eq!(c.state(), State::StoppedStall);
        let next = woke + PERIOD;
        assert!(is_zero(&step(&mut c, &sample(12, next, 0.0), next)));
        assert_eq!(c.state(), State::StoppedStall);
        // A rejected sample ends it too.
        let mut c = disarmed_at(now);
        assert!(bringup(&mut c, Wheel::Left, 1, now).is_accepted());
        let mut nan = sample(2, now + PERIOD, 0.0);
        nan.x_dot_m_s = f64::NAN;
        assert!(is_zero(&step(&mut c, &nan, now + PERIOD)));
        assert_eq!(c.state(), State::Disarmed);
        // A shutdown ends it with the shutdown's stop.
        let mut c = disarmed_at(now);
        assert!(bringup(&mut c, Wheel::Right, 1, now).is_accepted());
        let command = c.shutdown_command(now + PERIOD);
        assert_eq!((command.i_left_a, command.i_right_a), (0.0, 0.0));
        assert_eq!(c.state(), State::ShuttingDown);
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
