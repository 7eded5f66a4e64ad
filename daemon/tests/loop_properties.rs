//! Properties of the loop body over arbitrary interleavings of samples (any field values,
//! from the genuine driver and from strays), operator requests and clock steps, with an
//! injected clock. These are the safety contract, stated as invariants rather than examples:
//!
//! - current flows only in answer to an accepted, fresh sample of the followed session while
//!   balancing; it is never non-finite, never above the limit, and the slew limit holds;
//! - every state change is reported, in order, with the cause its event gives;
//! - from every state the documented recovery reaches balancing again;
//! - no single stray sample locks the genuine driver out.

use balance_client::{Mode, Request, Setpoint, StateSample, TrajectoryWire};
use balance_control::gains::GainSet;
use balance_control::reference::ReferencePlan;
use balance_control::{AnyController, ControllerKind, RobotParams};
use balanced::control_loop::{ControlLoop, CycleOutput, LoopParams, SampleClock, SetpointEnvelope};
use balanced::cycle::flags;
use balanced::lifecycle::{State, Transition};
use proptest::prelude::*;

const PERIOD: u64 = 1_000_000;
const STALE: u64 = 20 * PERIOD;
const FUTURE: u64 = PERIOD / 4;
const I_MAX: f64 = 8.0;
const SLEW: f64 = 0.5;
/// The genuine driver's session (strays may use it too).
const GENUINE: u64 = 0x5eed_0000_0000_0001;
/// The session the recovery property starts; never generated.
const RECOVERY: u64 = 0x7e57_0000_0000_0002;

fn params(auto_arm: bool, clock: SampleClock) -> LoopParams {
    LoopParams {
        period_ns: PERIOD,
        clock,
        stale_limit_ns: STALE,
        simulated_silence_ns: 100 * PERIOD,
        future_tolerance_ns: FUTURE,
        i_max_a: I_MAX,
        slew_a_per_period: SLEW,
        envelope: SetpointEnvelope {
            x_min_m: -5.0,
            x_max_m: 5.0,
            speed_max_m_s: 1.0,
            yaw_rate_max_rad_s: 2.0,
            theta_d_max_rad: 0.3,
        },
        fall_angle_rad: 0.5,
        arm_angle_rad: 0.1,
        auto_arm,
        rejection_limit: 3,
        resume_within_ns: 100 * PERIOD,
    }
}

fn control(p: LoopParams) -> ControlLoop {
    let controller = AnyController::build(
        ControllerKind::Hsmc,
        RobotParams::default(),
        &GainSet::DEFAULT,
    )
    .unwrap();
    ControlLoop::new(controller, p, ReferencePlan::HOLD_ORIGIN)
}

/// A stray sample's fields: interesting values more often than uniform bits would give them.
#[derive(Debug, Clone)]
struct Stray {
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
            |(session, seq_offset, stamp_offset, state_bits, use_bits, pitch, flags)| Stray {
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
    /// The genuine driver's next sample, `pitch` rad, after `gap_periods` periods.
    Genuine {
        pitch: f64,
        gap_periods: u64,
    },
    Stray(Stray),
    Request(u32),
    Setpoint {
        x: f64,
        theta_d: f64,
        kind: u32,
    },
    /// The clock moves on; the control thread's wait times out (a silent cycle).
    Silence {
        ns: u64,
    },
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        6 => (-0.6f64..0.6, prop_oneof![4 => Just(1u64), 1 => 0u64..150])
            .prop_map(|(pitch, gap_periods)| Op::Genuine { pitch, gap_periods }),
        3 => stray().prop_map(Op::Stray),
        1 => prop_oneof![0u32..4, any::<u32>()].prop_map(Op::Request),
        1 => (-10.0f64..10.0, -0.5f64..0.5, prop_oneof![0u32..4, any::<u32>()])
            .prop_map(|(x, theta_d, kind)| Op::Setpoint { x, theta_d, kind }),
        1 => prop_oneof![0u64..(2 * PERIOD), 0u64..(300 * PERIOD)]
            .prop_map(|ns| Op::Silence { ns }),
    ]
}

/// Drives a loop and checks every output against the contract.
struct Harness {
    control: ControlLoop,
    now: u64,
    genuine_seq: u64,
    last_currents: (f64, f64),
    last_index: u64,
    reported_state: State,
}

impl Harness {
    fn new(p: LoopParams) -> Harness {
        let control = control(p);
        let reported_state = control.state();
        Harness {
            control,
            now: 1_000 * PERIOD,
            genuine_seq: 0,
            last_currents: (0.0, 0.0),
            last_index: 0,
            reported_state,
        }
    }

    fn genuine(&mut self, pitch: f64, session: u64) -> StateSample {
        self.genuine_seq += 1;
        StateSample {
            seq: self.genuine_seq,
            session_id: session,
            stamp_ns: self.now,
            pitch_rad: pitch,
            ..StateSample::zeroed()
        }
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

    /// One sample through the loop; returns the output after checking it.
    fn sample(&mut self, s: &StateSample) -> CycleOutput {
        let now = self.now;
        let out = self.control.on_sample(s, now, || now);
        let (l, r) = (out.command.i_left_a, out.command.i_right_a);
        assert!(l.is_finite() && r.is_finite(), "non-finite current {out:?}");
        assert!(
            l.abs() <= I_MAX && r.abs() <= I_MAX,
            "above the limit {out:?}"
        );
        if l != 0.0 || r != 0.0 {
            let accepted = out.record.flags & flags::REJECTED == 0;
            let fresh = s.flags == 0
                && s.session_id != 0
                && s.stamp_ns <= now + FUTURE
                && now.saturating_sub(s.stamp_ns) <= STALE;
            assert!(accepted, "current for a rejected sample {s:?} {out:?}");
            assert!(fresh, "current for a sample that is not fresh {s:?}");
            assert_eq!(self.control.mode(), Mode::Balancing, "{out:?}");
            assert_eq!(out.command.mode, Mode::Balancing.code());
            assert_eq!(
                (out.command.answers_seq, out.command.answers_session_id),
                (s.seq, s.session_id),
                "current that answers another sample"
            );
            let (pl, pr) = self.last_currents;
            assert!(
                (l - pl).abs() <= SLEW + 1e-9 && (r - pr).abs() <= SLEW + 1e-9,
                "slew limit: {:?} -> {:?}",
                self.last_currents,
                (l, r)
            );
        }
        self.last_currents = (l, r);
        self.check_transitions();
        out
    }

    fn silence(&mut self, ns: u64) {
        self.now += ns;
        if let Some(c) = self.control.on_silence(self.now) {
            assert_eq!((c.i_left_a, c.i_right_a), (0.0, 0.0));
            self.last_currents = (0.0, 0.0);
        }
        self.check_transitions();
    }

    fn request(&mut self, setpoint: &Setpoint) {
        let before = self.control.state();
        let verdict = self.control.on_request(setpoint, self.now);
        if !verdict.is_accepted() {
            assert_eq!(self.control.state(), before, "a refusal changed the state");
        }
        self.check_transitions();
    }

    /// Every transition since the last check: contiguous indices, a chain from the state
    /// reported last to the state the loop is in, each with its event's cause.
    fn check_transitions(&mut self) {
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
            assert_eq!(t.cause, t.event.cause());
            self.last_index = t.index;
            self.reported_state = t.to;
        }
        assert_eq!(
            self.reported_state,
            self.control.state(),
            "an unreported change"
        );
        assert_eq!(self.control.transitions_lost(), 0);
    }

    fn run(&mut self, op: &Op) {
        match op {
            Op::Genuine { pitch, gap_periods } => {
                self.now += gap_periods * PERIOD;
                let s = self.genuine(*pitch, GENUINE);
                self.sample(&s);
                self.now += PERIOD;
            }
            Op::Stray(stray) => {
                let s = self.stray_sample(stray);
                self.sample(&s);
            }
            Op::Request(code) => {
                let mut setpoint = Setpoint::request(Request::Arm);
                setpoint.request = *code;
                self.request(&setpoint);
            }
            Op::Setpoint { x, theta_d, kind } => {
                let mut setpoint = Setpoint::new(
                    TrajectoryWire::hold(*x),
                    TrajectoryWire::hold(0.0),
                    *theta_d,
                );
                setpoint.x_trajectory.kind = *kind;
                self.request(&setpoint);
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
        h.genuine_seq = 0;
        let mut balanced = false;
        for _ in 0..5 {
            let s = h.genuine(0.0, RECOVERY);
            let out = h.sample(&s);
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
                let s = h.genuine(0.0, GENUINE);
                h.sample(&s);
                h.now += PERIOD;
            }
        }
        let mut strays_all_rejected = true;
        for (stray, genuine_after) in &strays {
            let s = with.stray_sample(stray);
            let out = with.sample(&s);
            strays_all_rejected &= out.record.flags & flags::REJECTED != 0;
            // The next three genuine samples: at most two rejected, the third accepted.
            let mut rejected = 0;
            for k in 0..(genuine_after + 3) {
                let s = with.genuine(0.0, GENUINE);
                let out = with.sample(&s);
                with.now += PERIOD;
                let r = out.record.flags & flags::REJECTED != 0;
                if k < 3 && r {
                    rejected += 1;
                }
                prop_assert!(!(k >= 2 && r), "genuine sample {k} after {stray:?} rejected");
                let s = without.genuine(0.0, GENUINE);
                without.sample(&s);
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
            let out = c.on_sample(&sample, now, || now);
            if out.command.i_left_a != 0.0 || out.command.i_right_a != 0.0 {
                prop_assert_eq!(sample.flags, StateSample::FLAG_SIMULATED_CLOCK);
                prop_assert!(sample.session_id != 0);
            }
        }
    }
}
