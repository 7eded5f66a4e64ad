//! Properties of the loop body over arbitrary interleavings of samples (any field values,
//! from the genuine driver and from strays), operator requests and clock steps, with an
//! injected clock. These are the safety contract, stated as invariants rather than examples:
//!
//! - current flows only in answer to an accepted, fresh sample, and only in two ways: the
//!   controller's while balancing, or a bring-up pulse: in one wheel only (exactly 0 in the
//!   other), positive and at most `limits.bringup_current_a`, only before
//!   `limits.bringup_duration_ms` from the pulse's start on the daemon's clock; it is never
//!   non-finite, never above the limit, and the slew limit holds;
//! - a pulse starts only from Disarmed, ends at the first cycle at or after its time is up
//!   whatever else happens, reports what it did on the transition that ends it, and never
//!   leads back to current without an operator's arm or reset;
//! - every state change is reported, in order, with the cause its event gives;
//! - from every state the documented recovery reaches balancing again;
//! - no single stray sample locks the genuine driver out;
//! - a driver is its publisher port: current flows only for the port that balancing (after
//!   arm, upright) or a pulse was started for, and only that port resumes a stop, whatever
//!   session, seq and stamp another port's samples copy (the walk has impersonators that
//!   continue the genuine session, restarted drivers with new ports, strays from any port).

use balance_client::{
    Mode, PublisherPort, Request, RequestVerdict, Setpoint, StateSample, TrajectoryWire,
};
use balance_control::reference::ReferencePlan;
use balance_control::{ControllerKind, Wheel};
use balanced::control_loop::fixture::{self, PERIOD_NS as PERIOD};
use balanced::control_loop::{ControlLoop, CycleOutput, LoopParams, SampleClock, SetpointEnvelope};
use balanced::cycle::flags;
use balanced::lifecycle::{transition, Event, Policy, State, Transition};
use proptest::prelude::*;

const STALE: u64 = 20 * PERIOD;
const FUTURE: u64 = PERIOD / 4;
const I_MAX: f64 = 8.0;
const SLEW: f64 = 0.5;
/// `limits.bringup_current_a`: above the slew step, so the pulse's ramp is exercised.
const PULSE_A: f64 = 0.8;
/// `limits.bringup_duration_ms`, short against the sequences so that they see pulses end.
const PULSE_NS: u64 = 40 * PERIOD;
/// The genuine driver's session (strays may use it too).
const GENUINE: u64 = 0x5eed_0000_0000_0001;
/// The genuine driver's first publisher port (a restart gives it another).
const GENUINE_PORT: u128 = 0x9e40_0000_0000_0000_0000_0000_0000_0001;
/// The session the recovery property starts; never generated.
const RECOVERY: u64 = 0x7e57_0000_0000_0002;
/// The port of the driver the recovery property starts (a restarted process's).
const RECOVERY_PORT: u128 = 0x7e57_0000_0000_0000_0000_0000_0000_0002;

/// The shared fixture with this walk's limits: a longer stale limit and resume window than
/// the unit tests', a tight current and slew limit, and short pulses.
fn params(auto_arm: bool, clock: SampleClock) -> LoopParams {
    let base = fixture::params(auto_arm);
    LoopParams {
        clock,
        stale_limit_ns: STALE,
        future_tolerance_ns: FUTURE,
        i_max_a: I_MAX,
        slew_a_per_period: SLEW,
        envelope: SetpointEnvelope {
            theta_d_max_rad: 0.3,
            ..base.envelope
        },
        resume_within_ns: 100 * PERIOD,
        bringup: fixture::bringup(PULSE_A, PULSE_NS),
        ..base
    }
}

fn control(p: LoopParams) -> ControlLoop {
    let controller = fixture::controller(ControllerKind::Hsmc);
    ControlLoop::new(controller, p, ReferencePlan::HOLD_ORIGIN).unwrap()
}

/// A stray sample's fields: interesting values more often than uniform bits would give them.
#[derive(Debug, Clone)]
struct Stray {
    /// The port it comes from: the genuine driver's (a bug in the driver itself) or any.
    port: Option<u128>,
    session: u64,
    seq_offset: i64,
    stamp_offset: i64,
    state_bits: [u64; 6],
    use_bits: bool,
    pitch: f64,
    flags: u32,
}

fn stray() -> impl Strategy<Value = Stray> {
    (
        prop_oneof![Just(None), any::<u128>().prop_map(Some)],
        prop_oneof![Just(GENUINE), Just(0u64), any::<u64>()],
        prop_oneof![-3i64..=5, Just(1i64 << 62), Just(i64::MIN), any::<i64>()],
        prop_oneof![
            -(2 * PERIOD as i64)..=(2 * PERIOD as i64),
            Just(i64::MAX),
            Just(i64::MIN),
            any::<i64>()
        ],
        any::<[u64; 6]>(),
        any::<bool>(),
        -1.0f64..1.0,
        prop_oneof![
            Just(0u32),
            Just(StateSample::FLAG_SIMULATED_CLOCK),
            any::<u32>()
        ],
    )
        .prop_map(
            |(port, session, seq_offset, stamp_offset, state_bits, use_bits, pitch, flags)| Stray {
                port,
                session,
                seq_offset,
                stamp_offset,
                state_bits,
                use_bits,
                pitch,
                flags,
            },
        )
}

#[derive(Debug, Clone)]
enum Op {
    /// The genuine driver's next sample, `pitch` rad, the wheels at `x_dot` m/s and
    /// `yaw_rate` rad/s, after `gap_periods` periods.
    Genuine {
        pitch: f64,
        gap_periods: u64,
        x_dot: f64,
        yaw_rate: f64,
    },
    Stray(Stray),
    /// Another process on a port of its own that has read the genuine driver's session and
    /// seq: the genuine session (or `session`), a seq `seq_ahead` past the genuine driver's
    /// last, stamped now, valid in every field (sometimes a probe).
    Impersonate {
        port: u128,
        session: Option<u64>,
        seq_ahead: u64,
        pitch: f64,
        probe: bool,
    },
    /// The genuine driver restarts: a new publisher port, seq from 1, its session id kept
    /// (a driver may reuse one) or a new one.
    Restart {
        port: u128,
        session: Option<u64>,
    },
    Request(u32),
    /// A reference: both axes' kind codes and parameters as they would come off the wire.
    Setpoint {
        x: TrajectoryWire,
        psi: TrajectoryWire,
        theta_d: f64,
    },
    /// The clock moves on; the control thread's wait times out (a silent cycle).
    Silence {
        ns: u64,
    },
}

fn op() -> impl Strategy<Value = Op> {
    op_with(6, 3)
}

/// Mostly the genuine driver, few strays: long enough stretches of accepted samples that
/// pulses run to their end (a rejected stray ends one at once).
fn quiet_op() -> impl Strategy<Value = Op> {
    op_with(40, 1)
}

/// Operations with these weights of genuine samples and strays (requests 2, setpoints and
/// silent waits 1 each).
fn op_with(genuine: u32, strays: u32) -> impl Strategy<Value = Op> {
    prop_oneof![
        genuine => (
            -0.6f64..0.6,
            prop_oneof![4 => Just(1u64), 1 => 0u64..150],
            rate(),
            rate(),
        )
            .prop_map(|(pitch, gap_periods, x_dot, yaw_rate)| Op::Genuine {
                pitch,
                gap_periods,
                x_dot,
                yaw_rate,
            }),
        strays => stray().prop_map(Op::Stray),
        strays => (
            any::<u128>(),
            prop_oneof![3 => Just(None), 1 => any::<u64>().prop_map(Some)],
            prop_oneof![3 => 1u64..=5, 1 => any::<u64>()],
            -0.6f64..0.6,
            prop_oneof![4 => Just(false), 1 => Just(true)],
        )
            .prop_map(|(port, session, seq_ahead, pitch, probe)| Op::Impersonate {
                port,
                session,
                seq_ahead,
                pitch,
                probe,
            }),
        1 => (any::<u128>(), prop_oneof![Just(None), any::<u64>().prop_map(Some)])
            .prop_map(|(port, session)| Op::Restart { port, session }),
        // Every request code (bring-up included) often, and any other code now and then.
        2 => prop_oneof![4 => 0u32..6, 1 => any::<u32>()].prop_map(Op::Request),
        1 => (trajectory(), trajectory(), prop_oneof![-0.5f64..0.5, wire_number()])
            .prop_map(|(x, psi, theta_d)| Op::Setpoint { x, psi, theta_d }),
        1 => prop_oneof![0u64..(2 * PERIOD), 0u64..(300 * PERIOD)]
            .prop_map(|ns| Op::Silence { ns }),
    ]
}

/// A trajectory as the wire carries it: a kind code (mostly known) and four numbers.
fn trajectory() -> impl Strategy<Value = TrajectoryWire> {
    (
        prop_oneof![8 => 0u32..4, 1 => any::<u32>()],
        [wire_number(), wire_number(), wire_number(), wire_number()],
    )
        .prop_map(|(kind, params)| TrajectoryWire {
            kind,
            _pad: 0,
            params,
        })
}

/// A number a setpoint may carry: mostly ordinary, often one that breaks arithmetic.
fn wire_number() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -10.0f64..10.0,
        1 => Just(0.0),
        1 => prop_oneof![Just(1e308), Just(-1e308), Just(f64::MAX), Just(5e-324), Just(-5e-324)],
        1 => prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
        1 => any::<f64>(),
    ]
}

/// A wheel speed: mostly at rest (a bring-up may start), sometimes turning.
fn rate() -> impl Strategy<Value = f64> {
    prop_oneof![6 => Just(0.0), 1 => -2.0f64..2.0]
}

/// Finite currents within `I_MAX`, whatever the input; returns them.
fn check_currents_within_the_limit(out: &CycleOutput) -> (f64, f64) {
    let (l, r) = (out.command.i_left_a, out.command.i_right_a);
    assert!(l.is_finite() && r.is_finite(), "non-finite current {out:?}");
    assert!(
        l.abs() <= I_MAX && r.abs() <= I_MAX,
        "above the limit {out:?}"
    );
    (l, r)
}

fn check_reference_within_the_envelope(out: &CycleOutput) {
    // Whatever was asked, the reference a controller step followed is finite and inside
    // the rate and acceleration limits of params' envelope (zero when no step ran). Its
    // position may lie outside the envelope's range: it starts where the robot is.
    let reference = out.record.reference;
    assert!(reference.iter().all(|v| v.is_finite()), "{out:?}");
    assert!(
        reference[1].abs() <= 1.0 && reference[2].abs() <= 0.5,
        "x_d: {out:?}"
    );
    assert!(
        reference[7].abs() <= 2.0 && reference[8].abs() <= 5.0,
        "psi_d: {out:?}"
    );
    assert!(
        reference[3].abs() <= 0.3,
        "theta_d outside the envelope: {out:?}"
    );
}

/// Drives a loop and checks every output against the contract.
struct Harness {
    control: ControlLoop,
    /// The table's configuration, to hold every transition and verdict to its cell.
    policy: Policy,
    now: u64,
    /// The genuine driver: its port, session and last seq.
    genuine_port: PublisherPort,
    genuine_session: u64,
    genuine_seq: u64,
    /// The port of the newest accepted sample: the driver the loop follows.
    followed: Option<PublisherPort>,
    /// The port that may get current: the one balancing started for (an accepted sample
    /// from Armed, upright) or a pulse was started for. Only this port may resume a stop.
    entitled: Option<PublisherPort>,
    last_currents: (f64, f64),
    last_index: u64,
    reported_state: State,
    /// The running pulse as the transitions reported it: its wheel, when it started and
    /// the seq of the request that started it.
    pulse: Option<(Wheel, u64, u64)>,
    /// Set when a pulse ends; cleared by an accepted arm or reset. No transition may enter
    /// Balancing while it is set.
    pulse_needs_operator: bool,
    next_request_seq: u64,
    /// Pulses started and cycles with pulse current, for the coverage checks.
    pulses: u64,
    pulse_cycles: u64,
}

impl Harness {
    fn new(p: LoopParams) -> Harness {
        let control = control(p);
        let reported_state = control.state();
        Harness {
            control,
            policy: Policy {
                auto_arm: p.auto_arm,
            },
            now: 1_000 * PERIOD,
            genuine_port: PublisherPort::from_raw(GENUINE_PORT),
            genuine_session: GENUINE,
            genuine_seq: 0,
            followed: None,
            entitled: None,
            last_currents: (0.0, 0.0),
            last_index: 0,
            reported_state,
            pulse: None,
            pulse_needs_operator: false,
            next_request_seq: 0,
            pulses: 0,
            pulse_cycles: 0,
        }
    }

    /// The genuine driver's next sample.
    fn genuine(&mut self, pitch: f64) -> StateSample {
        self.genuine_seq += 1;
        StateSample {
            seq: self.genuine_seq,
            session_id: self.genuine_session,
            stamp_ns: self.now,
            pitch_rad: pitch,
            ..StateSample::zeroed()
        }
    }

    /// A request with a seq of its own, as `balancectl` sends one.
    fn request_code(&mut self, code: u32) {
        self.next_request_seq += 1;
        let mut setpoint = Setpoint::request(Request::Arm);
        setpoint.request = code;
        setpoint.seq = self.next_request_seq;
        self.request(&setpoint);
    }

    fn stray_sample(&self, s: &Stray) -> StateSample {
        let [x, xd, th, thd, psi, psid] = s.state_bits.map(f64::from_bits);
        let mut sample = StateSample {
            seq: self.genuine_seq.wrapping_add_signed(s.seq_offset),
            session_id: s.session,
            stamp_ns: self.now.wrapping_add_signed(s.stamp_offset),
            pitch_rad: s.pitch,
            flags: s.flags,
            ..StateSample::zeroed()
        };
        if s.use_bits {
            sample.x_m = x;
            sample.x_dot_m_s = xd;
            sample.pitch_rad = th;
            sample.pitch_rate_rad_s = thd;
            sample.yaw_rad = psi;
            sample.yaw_rate_rad_s = psid;
        }
        sample
    }

    /// The genuine driver's next sample through the loop, from its port.
    fn genuine_sample(&mut self, pitch: f64) -> CycleOutput {
        let s = self.genuine(pitch);
        self.sample(&s, self.genuine_port)
    }

    /// One sample from `port` through the loop; returns the output after checking it.
    fn sample(&mut self, s: &StateSample, port: PublisherPort) -> CycleOutput {
        let now = self.now;
        let state_before = self.control.state();
        let out = self.control.on_sample(s, port, now);
        if out.record.flags & flags::REJECTED == 0 {
            self.followed = Some(port);
        }
        let (l, r) = check_currents_within_the_limit(&out);
        check_reference_within_the_envelope(&out);
        let previous = self.last_currents;
        if l != 0.0 || r != 0.0 {
            self.check_current_is_earned(s, &out, previous);
        }
        self.last_currents = (l, r);
        self.check_balancing_transitions(s, port, state_before);
        if l != 0.0 || r != 0.0 {
            assert_eq!(
                self.entitled,
                Some(port),
                "current for a port that neither arm nor a pulse was for: {s:?} {out:?}"
            );
        }
        self.check_pulse_ended();
        out
    }

    /// A current only for an accepted, fresh sample, while balancing or in a pulse, and
    /// answering that very sample.
    fn check_current_is_earned(
        &mut self,
        s: &StateSample,
        out: &CycleOutput,
        previous: (f64, f64),
    ) {
        let now = self.now;
        let accepted = out.record.flags & flags::REJECTED == 0;
        let fresh = s.flags == 0
            && s.session_id != 0
            && s.stamp_ns <= now + FUTURE
            && now.saturating_sub(s.stamp_ns) <= STALE;
        assert!(accepted, "current for a rejected sample {s:?} {out:?}");
        assert!(fresh, "current for a sample that is not fresh {s:?}");
        match self.control.state() {
            State::Balancing => self.check_balancing_current(out, previous),
            State::BringUp(wheel) => self.check_pulse_current(wheel, out, previous),
            other => panic!("current in {other:?}: {out:?}"),
        }
        assert_eq!(
            (out.command.answers_seq, out.command.answers_session_id),
            (s.seq, s.session_id),
            "current that answers another sample"
        );
    }

    fn check_balancing_current(&self, out: &CycleOutput, (pl, pr): (f64, f64)) {
        let (l, r) = (out.command.i_left_a, out.command.i_right_a);
        assert_eq!(out.command.mode, Mode::Balancing.code());
        assert!(
            (l - pl).abs() <= SLEW + 1e-9 && (r - pr).abs() <= SLEW + 1e-9,
            "slew limit: {:?} -> {:?}",
            self.last_currents,
            (l, r)
        );
    }

    /// A pulse's current: in its wheel only, within its time, at most its current, rising no
    /// faster than the slew rate.
    fn check_pulse_current(&mut self, wheel: Wheel, out: &CycleOutput, (pl, pr): (f64, f64)) {
        let now = self.now;
        let (l, r) = (out.command.i_left_a, out.command.i_right_a);
        assert_eq!(out.command.mode, Mode::BringUp.code());
        let (reported, started_ns, _) = self.pulse.expect("pulse current with no pulse reported");
        assert_eq!(wheel, reported);
        assert!(
            now < started_ns + PULSE_NS,
            "pulse current {} ns after the pulse's start",
            now - started_ns
        );
        let (pulsed, other, before) = match wheel {
            Wheel::Left => (l, r, pl),
            Wheel::Right => (r, l, pr),
        };
        // The other wheel is cut to exactly zero at once; the pulse's wheel
        // rises at the slew rate at most (from zero if it had less).
        assert_eq!(other, 0.0, "the other wheel's current in {out:?}");
        assert!(
            pulsed > 0.0 && pulsed <= PULSE_A.min(I_MAX),
            "pulse current {pulsed}"
        );
        assert!(
            pulsed - before.max(0.0) <= SLEW + 1e-9,
            "slew limit: {:?} -> {:?}",
            self.last_currents,
            (l, r)
        );
        self.pulse_cycles += 1;
    }

    /// Balancing is entered on upright from armed, which entitles `port`, or resumed by the
    /// entitled port only.
    fn check_balancing_transitions(
        &mut self,
        s: &StateSample,
        port: PublisherPort,
        state_before: State,
    ) {
        for t in self.check_transitions() {
            if t.to == State::Balancing {
                match t.event {
                    Event::Upright => {
                        assert_eq!(t.from, State::Armed, "{t:?}");
                        self.entitled = Some(port);
                    }
                    Event::Resume => assert_eq!(
                        self.entitled,
                        Some(port),
                        "{t:?}: a resume by another port ({state_before:?}, sample {s:?})"
                    ),
                    other => panic!("balancing on {other:?}: {t:?}"),
                }
            }
        }
    }

    fn silence(&mut self, ns: u64) {
        self.now += ns;
        if let Some(c) = self.control.on_silence(self.now) {
            assert_eq!((c.i_left_a, c.i_right_a), (0.0, 0.0));
            self.last_currents = (0.0, 0.0);
        }
        self.check_transitions();
        self.check_pulse_ended();
    }

    /// After any cycle (a sample or a silent wait) at or after a pulse's end, the pulse is
    /// over, whatever the cycle brought.
    fn check_pulse_ended(&self) {
        if let Some((_, started_ns, _)) = self.pulse {
            assert!(
                self.now < started_ns + PULSE_NS,
                "still {:?} {} ns after the pulse's start",
                self.control.state(),
                self.now - started_ns
            );
        }
    }

    fn request(&mut self, setpoint: &Setpoint) {
        let before = self.control.state();
        let verdict = self.control.on_request(setpoint, self.now);
        assert!(!verdict.is_bringup_result(), "a result as a verdict");
        if !verdict.is_accepted() {
            assert_eq!(self.control.state(), before, "a refusal changed the state");
        }
        // A lifecycle request's verdict is its cell's: a bring-up's for one of the three
        // events a bring-up request can be (ready, without samples, while turning).
        let events: &[Event] = match Request::from_code(setpoint.request) {
            Ok(Request::Arm) => &[Event::Arm],
            Ok(Request::Disarm) => &[Event::Disarm],
            Ok(Request::ResetFault) => &[Event::Reset],
            Ok(Request::BringUpLeft) => &[
                Event::BringUp(Wheel::Left),
                Event::BringUpWithoutSamples,
                Event::BringUpWhileTurning,
            ],
            Ok(Request::BringUpRight) => &[
                Event::BringUp(Wheel::Right),
                Event::BringUpWithoutSamples,
                Event::BringUpWhileTurning,
            ],
            Ok(Request::None) | Err(_) => &[],
        };
        if !events.is_empty() {
            assert!(
                events
                    .iter()
                    .any(|&e| transition(before, e, self.policy).verdict == verdict),
                "{before:?}: {verdict:?} is no cell of {events:?}"
            );
        }
        match Request::from_code(setpoint.request) {
            Ok(Request::BringUpLeft | Request::BringUpRight) if verdict.is_accepted() => {
                assert_eq!(before, State::Disarmed, "a pulse started from {before:?}");
                assert!(matches!(self.control.state(), State::BringUp(_)));
                // A pulse is for the driver whose fresh samples it needs: the followed one.
                self.entitled = self.followed;
            }
            Ok(Request::Arm | Request::ResetFault) if verdict.is_accepted() => {
                self.pulse_needs_operator = false;
            }
            _ => {}
        }
        self.check_transitions();
    }

    /// Every transition since the last check: contiguous indices, a chain from the state
    /// reported last to the state the loop is in, each with its event's cause. Returns them.
    fn check_transitions(&mut self) -> Vec<Transition> {
        let mut seen: Vec<Transition> = Vec::new();
        self.control.drain_transitions(|t| seen.push(t));
        for t in &seen {
            assert_eq!(
                t.index,
                self.last_index + 1,
                "a transition is missing: {t:?}"
            );
            assert_eq!(t.from, self.reported_state, "{t:?} does not follow on");
            assert_ne!(t.from, t.to);
            // Every change of state is its cell: the loop decides nothing the table does not.
            assert_eq!(
                transition(t.from, t.event, self.policy).next,
                t.to,
                "{t:?} is not the table's cell"
            );
            assert_eq!(t.cause, t.event.cause());
            // A pulse's report rides on the transition that ends it, and only there.
            match (t.from, self.pulse.take()) {
                (State::BringUp(wheel), Some((reported, _, seq))) => {
                    assert_eq!(wheel, reported);
                    let report = t.pulse.expect("a pulse ended without its report");
                    assert_eq!((report.wheel, report.request_seq), (wheel, seq));
                    assert!(report.result.is_bringup_result(), "{report:?}");
                    if t.event != Event::PulseEnd {
                        assert_eq!(report.result, RequestVerdict::BringUpAborted, "{t:?}");
                    }
                    self.pulse_needs_operator = true;
                }
                (State::BringUp(_), None) => panic!("{t:?} ends a pulse never reported"),
                (_, running) => {
                    assert_eq!(running, None, "{t:?} while a pulse runs");
                    assert_eq!(t.pulse, None, "{t:?}");
                }
            }
            if let (State::BringUp(wheel), Event::BringUp(asked)) = (t.to, t.event) {
                assert_eq!(wheel, asked);
                assert_eq!(t.from, State::Disarmed);
                self.pulse = Some((wheel, t.at_ns, self.next_request_seq));
                self.pulses += 1;
            }
            if t.to == State::Balancing {
                assert!(
                    !self.pulse_needs_operator,
                    "{t:?}: balancing after a pulse without an arm or reset"
                );
            }
            self.last_index = t.index;
            self.reported_state = t.to;
        }
        assert_eq!(
            self.reported_state,
            self.control.state(),
            "an unreported change"
        );
        assert_eq!(self.control.transitions_lost(), 0);
        seen
    }

    fn run(&mut self, op: &Op) {
        match op {
            Op::Genuine {
                pitch,
                gap_periods,
                x_dot,
                yaw_rate,
            } => {
                self.now += gap_periods * PERIOD;
                let s = StateSample {
                    x_dot_m_s: *x_dot,
                    yaw_rate_rad_s: *yaw_rate,
                    ..self.genuine(*pitch)
                };
                self.sample(&s, self.genuine_port);
                self.now += PERIOD;
            }
            Op::Stray(stray) => {
                let s = self.stray_sample(stray);
                let port = stray
                    .port
                    .map_or(self.genuine_port, PublisherPort::from_raw);
                self.sample(&s, port);
            }
            Op::Impersonate {
                port,
                session,
                seq_ahead,
                pitch,
                probe,
            } => {
                let port = PublisherPort::from_raw(*port);
                if port == self.genuine_port {
                    return;
                }
                let s = StateSample {
                    seq: self.genuine_seq.wrapping_add(*seq_ahead),
                    session_id: session.unwrap_or(self.genuine_session),
                    stamp_ns: self.now,
                    pitch_rad: *pitch,
                    flags: if *probe { StateSample::FLAG_PROBE } else { 0 },
                    ..StateSample::zeroed()
                };
                self.sample(&s, port);
                self.now += PERIOD;
            }
            Op::Restart { port, session } => {
                self.genuine_port = PublisherPort::from_raw(*port);
                if let Some(session) = session.filter(|&s| s != 0) {
                    self.genuine_session = session;
                }
                self.genuine_seq = 0;
            }
            Op::Request(code) => self.request_code(*code),
            Op::Setpoint { x, psi, theta_d } => {
                self.request(&Setpoint::new(*x, *psi, *theta_d));
            }
            Op::Silence { ns } => self.silence(*ns),
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn current_only_for_accepted_fresh_samples_while_balancing_and_every_transition_reported(
        auto_arm in any::<bool>(),
        ops in prop::collection::vec(op(), 1..250),
    ) {
        let mut h = Harness::new(params(auto_arm, SampleClock::Monotonic));
        for op in &ops {
            h.run(op);
        }
    }

    #[test]
    fn a_pulse_stays_in_one_wheel_and_within_its_time_whatever_follows(
        right in any::<bool>(),
        auto_arm in any::<bool>(),
        ops in prop::collection::vec(quiet_op(), 1..150),
    ) {
        // Every case starts a pulse: disarmed, a fresh sample of wheels at rest, the request.
        let mut h = Harness::new(params(auto_arm, SampleClock::Monotonic));
        if auto_arm {
            h.request_code(Request::Disarm.code());
        }
        h.genuine_sample(0.0);
        h.now += PERIOD;
        let wheel = if right { Request::BringUpRight } else { Request::BringUpLeft };
        h.request_code(wheel.code());
        prop_assert_eq!(h.pulses, 1);
        for op in &ops {
            h.run(op);
        }
        // However the sequence ended, the pulse's time runs out on the daemon's clock.
        h.silence(PULSE_NS);
        prop_assert!(!matches!(h.control.state(), State::BringUp(_)));
    }

    #[test]
    fn from_every_state_reset_arm_and_a_driver_reach_balancing(
        auto_arm in any::<bool>(),
        ops in prop::collection::vec(op(), 0..150),
    ) {
        let mut h = Harness::new(params(auto_arm, SampleClock::Monotonic));
        for op in &ops {
            h.run(op);
        }
        // The documented recovery for a driver that (re)starts: its predecessor's session
        // goes stale, the operator resets and arms, the robot is upright.
        h.silence(STALE + PERIOD);
        h.request(&Setpoint::request(Request::ResetFault));
        h.request(&Setpoint::request(Request::Arm));
        h.genuine_port = PublisherPort::from_raw(RECOVERY_PORT);
        h.genuine_session = RECOVERY;
        h.genuine_seq = 0;
        let mut balanced = false;
        for _ in 0..5 {
            let out = h.genuine_sample(0.0);
            h.now += PERIOD;
            balanced = out.record.flags & flags::REJECTED == 0
                && h.control.state() == State::Balancing;
        }
        prop_assert!(balanced, "still {:?}", h.control.state());
    }

    #[test]
    fn no_single_stray_sample_locks_the_genuine_driver_out(
        strays in prop::collection::vec((stray(), 0usize..4), 1..40),
    ) {
        // The genuine driver at 1 kHz, upright; after every few of its samples, one stray.
        let mut with = Harness::new(params(true, SampleClock::Monotonic));
        let mut without = Harness::new(params(true, SampleClock::Monotonic));
        for _ in 0..3 {
            for h in [&mut with, &mut without] {
                h.genuine_sample(0.0);
                h.now += PERIOD;
            }
        }
        let mut strays_all_rejected = true;
        for (stray, genuine_after) in &strays {
            let s = with.stray_sample(stray);
            let port = stray.port.map_or(with.genuine_port, PublisherPort::from_raw);
            let out = with.sample(&s, port);
            strays_all_rejected &= out.record.flags & flags::REJECTED != 0;
            // The next three genuine samples: at most two rejected, the third accepted.
            let mut rejected = 0;
            for k in 0..(genuine_after + 3) {
                let out = with.genuine_sample(0.0);
                with.now += PERIOD;
                let r = out.record.flags & flags::REJECTED != 0;
                if k < 3 && r {
                    rejected += 1;
                }
                prop_assert!(!(k >= 2 && r), "genuine sample {k} after {stray:?} rejected");
                without.genuine_sample(0.0);
                without.now += PERIOD;
            }
            prop_assert!(rejected <= 2);
            if strays_all_rejected {
                // A rejected sample changes nothing the genuine driver can notice.
                prop_assert_eq!(with.control.state(), without.control.state());
            }
        }
    }

    #[test]
    fn another_port_never_resumes_a_stop_whatever_it_copies(
        balanced in 1u64..50,
        outage in 0u8..3,
        silence_periods in 21u64..=100,
        other in any::<u128>(),
        seq_ahead in 1u64..6,
        probe_first in any::<bool>(),
        pitches in prop::collection::vec(-0.4f64..0.4, 1..30),
    ) {
        // The genuine driver balances, then falls silent for longer than the stale limit
        // (20 periods) and no longer than the resume window (100): its own port would
        // resume. Another port speaks, copying the session and a seq just past the last.
        prop_assume!(other != GENUINE_PORT);
        let mut h = Harness::new(params(true, SampleClock::Monotonic));
        for _ in 0..balanced {
            h.genuine_sample(0.0);
            h.now += PERIOD;
        }
        prop_assert_eq!(h.control.state(), State::Balancing);
        let silent = silence_periods * PERIOD;
        match outage {
            // The daemon notices the silence: a stale stop.
            0 => h.silence(silent),
            // The daemon itself stalls: its next cycle is the impostor's sample.
            1 => h.now += silent,
            // The daemon waits, within the limit, and the impostor speaks first just after
            // the genuine driver's samples went stale, before any silent cycle noticed.
            _ => {
                h.silence(STALE - PERIOD);
                h.now += silent - (STALE - PERIOD);
            }
        }
        let port = PublisherPort::from_raw(other);
        for (k, pitch) in pitches.iter().enumerate() {
            let s = StateSample {
                seq: h.genuine_seq + seq_ahead + k as u64,
                session_id: GENUINE,
                stamp_ns: h.now,
                pitch_rad: *pitch,
                flags: if probe_first && k == 0 { StateSample::FLAG_PROBE } else { 0 },
                ..StateSample::zeroed()
            };
            let out = h.sample(&s, port);
            prop_assert_eq!(
                (out.command.i_left_a, out.command.i_right_a),
                (0.0, 0.0),
                "impostor sample {}: {:?}", k, out
            );
            prop_assert_ne!(h.control.state(), State::Balancing);
            h.now += PERIOD;
        }
    }

    #[test]
    fn the_balancing_port_resumes_its_own_stop(
        balanced in 1u64..50,
        stall in any::<bool>(),
        silence_periods in 21u64..=90,
    ) {
        // The positive control of the property above: the same port and session, back
        // within the window (100 periods from its last sample), resume without an operator.
        let mut h = Harness::new(params(true, SampleClock::Monotonic));
        for _ in 0..balanced {
            h.genuine_sample(0.0);
            h.now += PERIOD;
        }
        let silent = silence_periods * PERIOD;
        if stall {
            h.now += silent;
            // The first sample after a stall is answered with zero, the next resumes.
            h.genuine_sample(0.0);
            h.now += PERIOD;
        } else {
            h.silence(silent);
        }
        let out = h.genuine_sample(0.2);
        prop_assert_eq!(h.control.state(), State::Balancing);
        prop_assert!(out.command.i_left_a != 0.0 || out.command.i_right_a != 0.0);
    }

    #[test]
    fn a_simulated_clock_daemon_gives_current_only_to_simulated_samples(
        ops in prop::collection::vec(stray(), 1..100),
    ) {
        let mut c = control(params(true, SampleClock::Simulated));
        for (k, s) in ops.iter().enumerate() {
            let now = (k as u64 + 1) * PERIOD;
            let sample = StateSample {
                seq: (k as u64).wrapping_add_signed(s.seq_offset),
                session_id: s.session,
                stamp_ns: now.wrapping_add_signed(s.stamp_offset),
                pitch_rad: s.pitch,
                flags: s.flags,
                ..StateSample::zeroed()
            };
            let port = PublisherPort::from_raw(s.port.unwrap_or(GENUINE_PORT));
            let out = c.on_sample(&sample, port, now);
            if out.command.i_left_a != 0.0 || out.command.i_right_a != 0.0 {
                prop_assert_eq!(sample.flags, StateSample::FLAG_SIMULATED_CLOCK);
                prop_assert!(sample.session_id != 0);
            }
        }
    }
}
