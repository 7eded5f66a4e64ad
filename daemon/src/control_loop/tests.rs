use super::*;
use crate::cycle::flags;
use balance_client::{RejectReason, Request, RequestVerdict, Setpoint, TrajectoryWire};
use balance_control::reference::Trajectory;
use balance_control::{ControllerKind, RobotParams, Wheel, WheelCurrents};

use super::fixture::{self, params, PERIOD_NS as PERIOD};

fn control(p: LoopParams) -> ControlLoop {
    ControlLoop::new(
        fixture::controller(ControllerKind::Hsmc),
        p,
        fixture::step_plan(),
    )
    .unwrap()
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

fn step_from(c: &mut ControlLoop, port: PublisherPort, s: &StateSample, now: u64) -> CycleOutput {
    c.on_sample(s, port, now)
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

/// An upright sample like `sample`'s, of session `session_id` instead of 7.
fn sample_of(session_id: u64, seq: u64, now: u64) -> StateSample {
    StateSample {
        session_id,
        ..sample(seq, now, 0.0)
    }
}

/// A loop balancing session 7 after one sample at `now`.
fn balancing_at(now: u64) -> ControlLoop {
    let mut c = control(params(true));
    step(&mut c, &sample(1, now, 0.0), now);
    assert_eq!(c.state(), State::Balancing);
    c
}

/// A loop balancing session 7 from `now` whose driver then went quiet: a silent wait at
/// `now + 2 PERIOD`, within the stale limit, changed nothing yet.
fn quiet_within_the_stale_limit(now: u64) -> ControlLoop {
    let mut c = balancing_at(now);
    assert_eq!(
        c.on_silence(now + 2 * PERIOD),
        None,
        "within the stale limit"
    );
    c
}

/// A newcomer's (session 9's) first sample at `at` while the followed driver is silent:
/// accepted, but no current for a session nobody armed, and the robot stopped in `stop`.
fn newcomer_stops(c: &mut ControlLoop, at: u64, stop: State) {
    let out = step(c, &sample_of(9, 1, at), at);
    assert_eq!(
        out.record.flags & flags::REJECTED,
        0,
        "accepted: the old one is silent"
    );
    assert!(is_zero(&out), "no current for a session nobody armed");
    assert_eq!(c.state(), stop);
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
        (sample_of(0, 2, now), RejectReason::ZeroSession),
        (sample_of(8, 1, now), RejectReason::ForeignSession),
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
    let mut c = quiet_within_the_stale_limit(now);
    let command = c.on_silence(now + 4 * PERIOD).expect("a zero command");
    assert_eq!((command.i_left_a, command.i_right_a), (0.0, 0.0));
    assert_eq!(c.state(), State::StoppedStale);
    // A restarted plant: new session, seq starts over. Accepted, but not balanced.
    let restarted = sample_of(8, 1, now + 10 * PERIOD);
    let out = step(&mut c, &restarted, now + 10 * PERIOD);
    assert!(out.record.flags & flags::REJECTED == 0);
    assert!(is_zero(&out));
    assert_eq!(c.state(), State::StoppedStale);
    assert_eq!(request(&mut c, Request::Arm), RequestVerdict::Accepted);
    let again = sample_of(8, 2, now + 11 * PERIOD);
    assert!(!is_zero(&step(&mut c, &again, now + 11 * PERIOD)));
}

#[test]
fn a_new_session_that_speaks_first_after_silence_stops_the_robot_until_arm() {
    // The followed driver went silent past the stale limit, and before the daemon woke to
    // notice, another session's sample came: it must not take over the current.
    let now = 10 * PERIOD;
    let mut c = quiet_within_the_stale_limit(now);
    let at = now + 4 * PERIOD;
    newcomer_stops(&mut c, at, State::StoppedStale);
    let out = step(&mut c, &sample_of(9, 2, at + PERIOD), at + PERIOD);
    assert!(
        is_zero(&out) && c.state() == State::StoppedStale,
        "no resume either"
    );
    assert_eq!(request(&mut c, Request::Arm), RequestVerdict::Accepted);
    assert!(!is_zero(&step(
        &mut c,
        &sample_of(9, 3, at + 2 * PERIOD),
        at + 2 * PERIOD
    )));
}

#[test]
fn a_stale_stop_that_a_newcomer_reveals_is_the_balancing_drivers_outage_like_any_other() {
    // However the stop is noticed (a silent wait, a rejected sample, or, here, another
    // driver's first sample after the followed one went quiet), the cell is the same: the
    // outage is the driver's that was balancing, and only its own return resumes.
    let now = 10 * PERIOD;
    let mut c = quiet_within_the_stale_limit(now);
    let at = now + 4 * PERIOD;
    let newcomer = sample_of(9, 1, at);
    assert!(is_zero(&step_from(&mut c, OTHER, &newcomer, at)));
    assert_eq!(c.state(), State::StoppedStale);
    // The newcomer goes quiet in turn; the balancing driver is back within the window.
    let back = at + 4 * PERIOD;
    let out = step(&mut c, &sample(2, back, 0.2), back);
    assert_eq!(out.record.flags & flags::REJECTED, 0);
    assert_eq!(c.state(), State::Balancing);
    assert_eq!(c.last_cause(), TransitionCause::Resumed);
    assert!(!is_zero(&out));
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
            let impostor = sample_of(session, 9 + k, at);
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
        let out = step_from(&mut c, OTHER, &sample_of(session, 29, at), at);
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
    let mut c = quiet_within_the_stale_limit(now);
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
    let at = now + 2 * PERIOD;
    let out = step(&mut c, &sample_of(8, 1, at), at);
    assert!(out.record.flags & flags::REJECTED == 0 && is_zero(&out));
    assert_eq!(request(&mut c, Request::Arm), RequestVerdict::Accepted);
    assert!(!is_zero(&step(
        &mut c,
        &sample_of(8, 2, at + PERIOD),
        at + PERIOD
    )));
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
    let at = now + 4 * PERIOD;
    newcomer_stops(&mut c, at, State::StoppedStall);
    for k in 1..=10 {
        let t = at + k * PERIOD;
        let out = step(&mut c, &sample_of(9, 1 + k, t), t);
        assert!(is_zero(&out), "sample {k} after: no resume");
        assert_eq!(c.state(), State::StoppedStall);
    }
    assert_eq!(request(&mut c, Request::Arm), RequestVerdict::Accepted);
    let t = at + 11 * PERIOD;
    assert!(!is_zero(&step(&mut c, &sample_of(9, 12, t), t)));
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
    let cases = outside_the_envelope();
    for (setpoint, verdict) in cases {
        assert_eq!(c.on_request(&setpoint, 0), verdict, "{setpoint:?}");
    }
    assert_eq!(c.setpoint_rejections(), cases.len() as u64);
    // Inside the envelope: taken. A step or a hold however far inside the range is
    // shaped, not refused.
    for fine in inside_the_envelope() {
        assert_eq!(c.on_request(&fine, 0), RequestVerdict::Accepted, "{fine:?}");
    }
    assert_eq!(c.setpoint_rejections(), cases.len() as u64);
}

/// Setpoints the loop must refuse, each with the verdict that names why.
fn outside_the_envelope() -> [(Setpoint, RequestVerdict); 16] {
    let x = |x: TrajectoryWire| Setpoint::new(x, TrajectoryWire::hold(0.0), 0.0);
    let psi = |psi: TrajectoryWire| Setpoint::new(TrajectoryWire::hold(0.0), psi, 0.0);
    let leaning = Setpoint::new(TrajectoryWire::hold(0.0), TrajectoryWire::hold(0.0), 0.7);
    let mut unknown_kind = x(TrajectoryWire::hold(50.0));
    unknown_kind.x_trajectory.kind = 99;
    let mut unknown_request = Setpoint::request(Request::Arm);
    unknown_request.request = 77;
    [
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
    ]
}

fn inside_the_envelope() -> [Setpoint; 2] {
    [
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
    ]
}

/// A loop that arms on an upright sample and has accepted the references `x` and `psi`.
fn following(x: TrajectoryWire, psi: TrajectoryWire) -> ControlLoop {
    let mut c = control(params(true));
    assert!(c.on_request(&Setpoint::new(x, psi, 0.0), 0).is_accepted());
    c
}

#[test]
fn a_far_step_is_shaped_from_where_the_robot_is_within_the_limits() {
    let mut c = following(
        TrajectoryWire::step(0.0, 5.0, 0.0),
        TrajectoryWire::hold(1e6),
    );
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
    let mut c = following(
        TrajectoryWire::ramp(0.0, 1.0, 0.0),
        TrajectoryWire::hold(0.0),
    );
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
    let wait = c.wait_timeout_ns(t);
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

#[test]
fn trajectories_round_trip_through_the_wire_form() {
    let all = [
        Trajectory::Hold { value: 1.5 },
        Trajectory::Step {
            initial: 0.0,
            final_value: 2.0,
            at_s: 1.0,
        },
        Trajectory::Ramp {
            initial: -1.0,
            rate_per_s: 0.25,
            start_s: 0.5,
        },
        Trajectory::Sine {
            offset: 0.1,
            amplitude: 0.2,
            frequency_hz: 0.5,
            phase_rad: 1.0,
        },
    ];
    let kinds = [
        balance_client::TrajectoryKind::Hold,
        balance_client::TrajectoryKind::Step,
        balance_client::TrajectoryKind::Ramp,
        balance_client::TrajectoryKind::Sine,
    ];
    for (t, kind) in all.into_iter().zip(kinds) {
        let w = encode_trajectory(&t);
        assert_eq!(w.kind, kind.code());
        assert_eq!(decode_trajectory(&w), Ok(t));
    }
}
