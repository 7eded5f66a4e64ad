//! The daemon's lifecycle as one table: (state, event) → (next state, current, verdict).
//!
//! Every safety decision about *whether* current may flow is made here and nowhere else; the
//! loop body ([`crate::control_loop`]) only classifies what happened into an [`Event`], asks
//! [`transition`], and runs the controller when the answer is [`Current::Controller`]. A table
//! can be read whole, printed in the README, and walked pair by pair by a test, which a web of
//! `if`s spread over the loop body cannot.
//!
//! The README's lifecycle table is parsed by a test and compared with [`transition`] for every
//! (state, event) pair under both `auto_arm` settings, so the documented and the running
//! lifecycle cannot drift apart.

use balance_client::{FaultCode, Mode, RequestVerdict, TransitionCause};

/// Where the daemon is. Each state is one (mode, fault) pair on the wire; the table keeps the
/// causes of a stop apart because they recover differently.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum State {
    /// Zero current; waits for `arm`.
    Disarmed,
    /// Zero current; starts balancing at the first accepted sample with the robot upright.
    Armed,
    /// The controller's current flows.
    Balancing,
    /// Zero current: the samples stopped or came too late while balancing. A brief outage of
    /// the same driver session resumes by itself.
    StoppedStale,
    /// Zero current: the daemon itself woke later than the stale limit (stopped, starved).
    /// Recovers like [`State::StoppedStale`].
    StoppedStall,
    /// Zero current: too many samples in a row were rejected while balancing. The driver is
    /// sending garbage; only `arm` or `reset` takes the robot back.
    StoppedRejections,
    /// Zero current: the daemon is shutting down. Terminal.
    ShuttingDown,
    /// Latched: the robot fell. Only `reset` clears it.
    Fallen,
    /// Latched: the controller produced a non-finite current. Only `reset` clears it.
    ControllerFailed,
}

impl State {
    /// Every state, in the README's row order.
    pub const ALL: [State; 9] = [
        State::Disarmed,
        State::Armed,
        State::Balancing,
        State::StoppedStale,
        State::StoppedStall,
        State::StoppedRejections,
        State::ShuttingDown,
        State::Fallen,
        State::ControllerFailed,
    ];

    /// The wire mode of this state.
    pub const fn mode(self) -> Mode {
        match self {
            State::Disarmed => Mode::Disarmed,
            State::Armed => Mode::Armed,
            State::Balancing => Mode::Balancing,
            State::StoppedStale
            | State::StoppedStall
            | State::StoppedRejections
            | State::ShuttingDown => Mode::SafeStop,
            State::Fallen | State::ControllerFailed => Mode::Fault,
        }
    }

    /// The wire fault code of this state.
    pub const fn fault(self) -> FaultCode {
        match self {
            State::Disarmed | State::Armed | State::Balancing => FaultCode::None,
            State::StoppedStale => FaultCode::StaleSamples,
            State::StoppedStall => FaultCode::DaemonStall,
            State::StoppedRejections => FaultCode::ConsecutiveRejections,
            State::ShuttingDown => FaultCode::ShutdownRequested,
            State::Fallen => FaultCode::Fall,
            State::ControllerFailed => FaultCode::NonFiniteOutput,
        }
    }

    /// The name used in the README table and the log.
    pub const fn name(self) -> &'static str {
        match self {
            State::Disarmed => "Disarmed",
            State::Armed => "Armed",
            State::Balancing => "Balancing",
            State::StoppedStale => "SafeStop(StaleSamples)",
            State::StoppedStall => "SafeStop(DaemonStall)",
            State::StoppedRejections => "SafeStop(ConsecutiveRejections)",
            State::ShuttingDown => "SafeStop(ShutdownRequested)",
            State::Fallen => "Fault(Fall)",
            State::ControllerFailed => "Fault(NonFiniteOutput)",
        }
    }

    /// The state whose name is `name` ([`State::name`]).
    pub fn from_name(name: &str) -> Option<State> {
        State::ALL.into_iter().find(|s| s.name() == name)
    }

    /// A stop that a brief outage of the same driver session may resume from.
    pub const fn resumable(self) -> bool {
        matches!(self, State::StoppedStale | State::StoppedStall)
    }
}

/// What happened, as the loop body classifies it. Sample events come from an accepted
/// sample of the current driver session; the loop checks validation and the daemon's own
/// timing first, so a sample that is rejected or arrives after a stall is never `Upright`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Event {
    /// Accepted sample, |θ| below `limits.arm_angle_deg`.
    Upright,
    /// Accepted sample, |θ| between the arm and the fall angle.
    Tilted,
    /// Accepted sample, |θ| beyond `limits.fall_angle_deg`.
    Fell,
    /// Accepted sample of the session that was balancing before a stale or stall stop, within
    /// `limits.resume_within_ms` of the start of the outage, |θ| not beyond the fall angle.
    Resume,
    /// A rejected sample, fewer than `limits.consecutive_rejections` in a row.
    Rejected,
    /// The `limits.consecutive_rejections`-th (or later) rejected sample in a row.
    RejectionLimit,
    /// No accepted sample for longer than the stale limit.
    Stale,
    /// The control thread woke later than the stale limit after its previous cycle.
    Stall,
    /// The controller returned a non-finite current for this cycle's sample.
    ControllerFault,
    /// `balancectl arm`.
    Arm,
    /// `balancectl disarm`.
    Disarm,
    /// `balancectl reset`.
    Reset,
    /// SIGTERM or SIGINT.
    Shutdown,
}

impl Event {
    /// Every event, in the README's column order.
    pub const ALL: [Event; 13] = [
        Event::Upright,
        Event::Tilted,
        Event::Fell,
        Event::Resume,
        Event::Rejected,
        Event::RejectionLimit,
        Event::Stale,
        Event::Stall,
        Event::ControllerFault,
        Event::Arm,
        Event::Disarm,
        Event::Reset,
        Event::Shutdown,
    ];

    /// The column header used in the README table.
    pub const fn name(self) -> &'static str {
        match self {
            Event::Upright => "upright",
            Event::Tilted => "tilted",
            Event::Fell => "fell",
            Event::Resume => "resume",
            Event::Rejected => "rejected",
            Event::RejectionLimit => "rejection limit",
            Event::Stale => "stale",
            Event::Stall => "stall",
            Event::ControllerFault => "controller fault",
            Event::Arm => "arm",
            Event::Disarm => "disarm",
            Event::Reset => "reset",
            Event::Shutdown => "shutdown",
        }
    }

    /// An operator request (it gets a verdict; it commands no current by itself).
    pub const fn is_request(self) -> bool {
        matches!(self, Event::Arm | Event::Disarm | Event::Reset)
    }

    /// The cause reported for a state change this event makes.
    pub const fn cause(self) -> TransitionCause {
        match self {
            Event::Upright => TransitionCause::Upright,
            Event::Resume => TransitionCause::Resumed,
            Event::Arm => TransitionCause::ArmRequest,
            Event::Disarm => TransitionCause::DisarmRequest,
            Event::Reset => TransitionCause::ResetFaultRequest,
            Event::Shutdown => TransitionCause::Shutdown,
            Event::Tilted
            | Event::Fell
            | Event::Rejected
            | Event::RejectionLimit
            | Event::Stale
            | Event::Stall
            | Event::ControllerFault => TransitionCause::Fault,
        }
    }
}

/// What current this cycle commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Current {
    /// Zero in both wheels.
    Zero,
    /// What the controller computes for this sample (limited, slew-limited).
    Controller,
}

/// The configuration the table depends on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Policy {
    /// `auto_arm`: the state at start and after `reset` is [`State::Armed`] instead of
    /// [`State::Disarmed`].
    pub auto_arm: bool,
}

impl Policy {
    /// Where the daemon starts, and where `reset` leads.
    pub const fn ready(self) -> State {
        if self.auto_arm {
            State::Armed
        } else {
            State::Disarmed
        }
    }
}

/// One row of the table's answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outcome {
    pub next: State,
    pub current: Current,
    /// For requests: accepted, or the refusal (the state is then unchanged). Accepted for
    /// every other event.
    pub verdict: RequestVerdict,
}

impl Outcome {
    const fn to(next: State) -> Outcome {
        Outcome {
            next,
            current: Current::Zero,
            verdict: RequestVerdict::Accepted,
        }
    }

    const fn balancing() -> Outcome {
        Outcome {
            next: State::Balancing,
            current: Current::Controller,
            verdict: RequestVerdict::Accepted,
        }
    }

    const fn refused(state: State, verdict: RequestVerdict) -> Outcome {
        Outcome {
            next: state,
            current: Current::Zero,
            verdict,
        }
    }
}

/// The lifecycle. Total: every (state, event) pair has an answer. Current flows only in the
/// rows that end in `Balancing` with [`Current::Controller`], and only for sample events.
pub const fn transition(state: State, event: Event, policy: Policy) -> Outcome {
    use Event as E;
    use State as S;
    match (state, event) {
        // Shutting down is terminal: nothing but more shutdown.
        (S::ShuttingDown, E::Arm | E::Disarm | E::Reset) => {
            Outcome::refused(state, RequestVerdict::ShuttingDown)
        }
        (S::ShuttingDown, _) => Outcome::to(state),
        (_, E::Shutdown) => Outcome::to(S::ShuttingDown),

        // Balancing: the only state with current.
        (S::Balancing, E::Upright | E::Tilted | E::Resume) => Outcome::balancing(),
        (S::Balancing, E::Fell) => Outcome::to(S::Fallen),
        (S::Balancing, E::ControllerFault) => Outcome::to(S::ControllerFailed),
        // A single rejected sample is answered with zero; the robot stays armed.
        (S::Balancing, E::Rejected) => Outcome::to(S::Balancing),
        (S::Balancing, E::RejectionLimit) => Outcome::to(S::StoppedRejections),
        (S::Balancing, E::Stale) => Outcome::to(S::StoppedStale),
        (S::Balancing, E::Stall) => Outcome::to(S::StoppedStall),
        (S::Balancing, E::Arm) => Outcome::to(S::Balancing),
        (S::Balancing, E::Disarm) => Outcome::to(S::Disarmed),
        (S::Balancing, E::Reset) => Outcome::refused(state, RequestVerdict::NothingToReset),

        // Armed: balancing starts on an upright sample.
        (S::Armed, E::Upright) => Outcome::balancing(),
        (S::Armed, E::Disarm) => Outcome::to(S::Disarmed),
        (S::Armed, E::Reset) => Outcome::to(policy.ready()),
        (S::Armed, _) => Outcome::to(S::Armed),

        // Disarmed holds until arm, whatever auto_arm says.
        (S::Disarmed, E::Arm) => Outcome::to(S::Armed),
        (S::Disarmed, E::Reset) => Outcome::to(policy.ready()),
        (S::Disarmed, _) => Outcome::to(S::Disarmed),

        // Stops: a brief outage resumes by itself; otherwise arm or reset.
        (S::StoppedStale | S::StoppedStall, E::Resume) => Outcome::balancing(),
        (S::StoppedStale | S::StoppedStall | S::StoppedRejections, E::Arm) => Outcome::to(S::Armed),
        (S::StoppedStale | S::StoppedStall | S::StoppedRejections, E::Disarm) => {
            Outcome::to(S::Disarmed)
        }
        (S::StoppedStale | S::StoppedStall | S::StoppedRejections, E::Reset) => {
            Outcome::to(policy.ready())
        }
        (S::StoppedStale | S::StoppedStall | S::StoppedRejections, _) => Outcome::to(state),

        // Faults latch until reset.
        (S::Fallen | S::ControllerFailed, E::Reset) => Outcome::to(policy.ready()),
        (S::Fallen | S::ControllerFailed, E::Arm | E::Disarm) => {
            Outcome::refused(state, RequestVerdict::FaultLatched)
        }
        (S::Fallen | S::ControllerFailed, _) => Outcome::to(state),
    }
}

/// One state change, as the log and telemetry report it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transition {
    /// Counts every transition of one daemon run from 1, so a reader sees a lost one.
    pub index: u64,
    /// `CLOCK_MONOTONIC` ns when it happened (0: at start).
    pub at_ns: u64,
    pub from: State,
    pub to: State,
    pub event: Event,
    pub cause: TransitionCause,
}

impl Transition {
    /// The transition as the trace and the MCAP `/mode` topic carry it.
    pub fn to_trace(&self) -> balance_client::TransitionTrace {
        balance_client::TransitionTrace::new(
            self.index,
            self.at_ns,
            self.to.mode().code(),
            self.to.fault().code(),
            self.cause.code(),
            &self.describe(),
        )
    }

    /// The log line's text after the time stamp.
    pub fn describe(&self) -> String {
        format!(
            "{} -> {} on {} (cause {:?})",
            self.from.name(),
            self.to.name(),
            self.event.name(),
            self.cause
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const POLICIES: [Policy; 2] = [Policy { auto_arm: false }, Policy { auto_arm: true }];

    #[test]
    fn current_flows_only_into_balancing_and_only_for_samples() {
        for policy in POLICIES {
            for state in State::ALL {
                for event in Event::ALL {
                    let out = transition(state, event, policy);
                    if out.current == Current::Controller {
                        assert_eq!(out.next, State::Balancing, "{state:?} {event:?}");
                        assert!(
                            matches!(event, Event::Upright | Event::Tilted | Event::Resume),
                            "{state:?} {event:?}"
                        );
                    }
                    if !out.verdict.is_accepted() {
                        assert!(event.is_request(), "{state:?} {event:?}");
                        assert_eq!(out.next, state, "a refusal changes nothing");
                    }
                }
            }
        }
    }

    #[test]
    fn every_state_but_shutdown_has_a_way_back_to_balancing() {
        // The documented recovery: reset (to the ready state), arm if that left it disarmed,
        // then an upright sample. From a resumable stop, resume alone.
        for policy in POLICIES {
            for state in State::ALL {
                if state == State::ShuttingDown {
                    continue;
                }
                let mut s = state;
                for event in [Event::Reset, Event::Arm, Event::Upright] {
                    s = transition(s, event, policy).next;
                }
                assert_eq!(s, State::Balancing, "from {state:?} with {policy:?}");
                if state.resumable() {
                    assert_eq!(
                        transition(state, Event::Resume, policy).next,
                        State::Balancing
                    );
                }
            }
        }
    }

    #[test]
    fn disarm_holds_until_arm_whatever_auto_arm_says() {
        let policy = Policy { auto_arm: true };
        let mut s = transition(State::Balancing, Event::Disarm, policy).next;
        assert_eq!(s, State::Disarmed);
        for event in [Event::Upright, Event::Tilted, Event::Stale, Event::Disarm] {
            s = transition(s, event, policy).next;
            assert_eq!(s, State::Disarmed, "{event:?}");
        }
        assert_eq!(transition(s, Event::Arm, policy).next, State::Armed);
    }

    #[test]
    fn names_round_trip() {
        for state in State::ALL {
            assert_eq!(State::from_name(state.name()), Some(state));
        }
        assert_eq!(State::from_name("Nowhere"), None);
    }
}
