//! A driver and the daemon-side ports over real iceoryx2, in one process.

mod common;

use balance_client::clock::monotonic_now_ns;
use balance_client::{
    CommandSource, Counters, CurrentCommand, FaultCode, MessagePublishError, Mode, Monitor,
    OperatorCounts, OperatorServer, Request, RequestVerdict, Setpoint, StateReading, Telemetry,
    TelemetryPublisher, TrajectoryWire, VerdictEntry, VerdictWait,
};
use common::{connect, ipc, open_driver, open_ports, until, Namespace, PATIENCE, ROBOT};
use std::time::Duration;

fn reading(k: u32) -> StateReading {
    StateReading {
        x_m: 0.5 + f64::from(k),
        x_dot_m_s: -0.25,
        pitch_rad: 0.01,
        pitch_rate_rad_s: -0.02,
        yaw_rad: 1.5,
        yaw_rate_rad_s: 0.125,
    }
}

/// What the daemon answers to `s`: currents derived from the sample so the test can check
/// the driver got the answer to the right sample.
fn answer(seq: u64, s: &balance_client::StateSample) -> CurrentCommand {
    CurrentCommand {
        seq,
        answers_seq: s.seq,
        answers_session_id: s.session_id,
        answers_stamp_ns: s.stamp_ns,
        issued_ns: monotonic_now_ns(),
        i_left_a: s.x_m * 2.0,
        i_right_a: -s.x_m,
        mode: Mode::Balancing.code(),
        fault: FaultCode::None.code(),
    }
}

#[test]
fn state_reaches_the_daemon_and_the_answer_reaches_the_driver() {
    let ns = ipc("round_trip");
    let settings = ns.settings.clone();
    let ports = open_ports(&settings);
    let mut driver = open_driver(&settings);
    assert_eq!(driver.latest_command().source, CommandSource::NeverReceived);

    // The first samples can be lost while the connection forms: publish until one arrives.
    let mut k = 0;
    let (sent, got) = until(PATIENCE, || {
        k += 1;
        let sent = driver.publish_state(&reading(k)).unwrap();
        ports.wait_state_event(Duration::from_millis(1)).unwrap();
        ports.newest_state().unwrap().map(|got| (sent, got))
    })
    .expect("daemon side never received a state sample");
    assert_eq!(
        got.port,
        driver.port(),
        "the daemon sees the driver's own port"
    );
    let got = got.sample;
    assert_eq!(got, sent, "sample must arrive bit for bit");
    assert_eq!(got.session_id, driver.session_id());
    assert_eq!(got.x_m, 0.5 + f64::from(k));
    assert_eq!(got.flags, 0);
    assert!(got.stamp_ns > 0);

    let mut cseq = 0;
    let cmd = until(PATIENCE, || {
        cseq += 1;
        ports.publish_command(&answer(cseq, &got)).unwrap();
        driver
            .wait_command_answering(got.seq, Duration::from_millis(1))
            .unwrap()
    })
    .expect("driver never received the command");
    assert_eq!(cmd.answers_seq, got.seq);
    assert_eq!(cmd.answers_session_id, driver.session_id());
    assert_eq!(cmd.i_left_a, got.x_m * 2.0);

    let view = driver.latest_command();
    assert_eq!(view.source, CommandSource::Fresh);
    assert!(view.is_fresh());
    assert_eq!(view.currents_a(), (got.x_m * 2.0, -got.x_m));
    assert_eq!(view.received, Some(cmd));
}

#[test]
fn seq_increases_and_only_the_newest_state_is_returned() {
    let ns = ipc("newest_state");
    let settings = ns.settings.clone();
    let ports = open_ports(&settings);
    let mut driver = open_driver(&settings);
    connect(&ports, &mut driver);

    let a = driver.publish_state(&reading(1)).unwrap();
    let b = driver.publish_state(&reading(2)).unwrap();
    let c = driver.publish_state(&reading(3)).unwrap();
    assert!(a.seq < b.seq && b.seq < c.seq);
    assert_eq!(c.seq, a.seq + 2);
    // Buffer 1 with safe overflow: the newest wins, older samples are gone.
    assert_eq!(ports.newest_state().unwrap().map(|r| r.sample), Some(c));
    assert_eq!(ports.newest_state().unwrap(), None);
}

#[test]
fn state_event_wakes_the_daemon() {
    // Also covers the zero-timeout wait: iceoryx2's `timed_wait(0)` would block forever.
    let ns = ipc("state_event");
    let settings = ns.settings.clone();
    let ports = open_ports(&settings);
    let mut driver = open_driver(&settings);
    connect(&ports, &mut driver);
    // Consume any notification left from the connection phase.
    while ports.wait_state_event(Duration::ZERO).unwrap() {}

    assert!(!ports.wait_state_event(Duration::from_millis(5)).unwrap());
    driver.publish_state(&reading(1)).unwrap();
    assert!(ports.wait_state_event(Duration::from_secs(5)).unwrap());
    // Drained: the one notification does not wake the next wait too.
    assert!(!ports.wait_state_event(Duration::from_millis(5)).unwrap());
    assert!(ports.newest_state().unwrap().is_some());
}

/// The daemon side on its own thread, as in the daemon (ports are not Send, so the thread
/// builds its own), answering every sample; the driver runs a lockstep loop.
#[test]
fn lockstep_loop_against_a_daemon_thread() {
    let ns = ipc("lockstep");
    let settings = ns.settings.clone();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let (stop_tx, stop_rx) = std::sync::mpsc::channel::<()>();
    let daemon_settings = settings.clone();
    let daemon = std::thread::spawn(move || {
        let ports = open_ports(&daemon_settings);
        ready_tx.send(()).unwrap();
        let mut seq = 0;
        while stop_rx.try_recv().is_err() {
            ports.wait_state_event(Duration::from_millis(2)).unwrap();
            if let Some(s) = ports.newest_state().unwrap().map(|r| r.sample) {
                seq += 1;
                ports.publish_command(&answer(seq, &s)).unwrap();
            }
        }
        seq
    });
    ready_rx.recv().unwrap();
    let mut driver = open_driver(&settings);

    let mut answered = 0;
    for k in 0..200 {
        let s = driver.publish_state(&reading(k)).unwrap();
        if let Some(c) = driver
            .wait_command_answering(s.seq, Duration::from_millis(50))
            .unwrap()
        {
            assert_eq!(c.answers_seq, s.seq, "answered the wrong sample");
            assert_eq!(c.i_left_a, s.x_m * 2.0);
            answered += 1;
        }
    }
    stop_tx.send(()).unwrap();
    let commands_sent = daemon.join().unwrap();
    // Only the first samples may be lost while connecting.
    assert!(answered >= 150, "only {answered} of 200 samples answered");
    assert!(commands_sent >= answered);
}

/// An operator's channel to the daemon's server in a namespace of its own, once the daemon's
/// first pass (answering `status`) has found it.
fn operator_channel(test_name: &str, status: Telemetry) -> (Namespace, OperatorServer, Monitor) {
    let ns = ipc(test_name);
    let mut server = OperatorServer::open(ROBOT, &ns.settings).unwrap();
    let monitor = Monitor::builder(ROBOT)
        .ipc(ns.settings.clone())
        .create()
        .unwrap();
    server.serve(monotonic_now_ns(), &mut Vec::<Setpoint>::new(), || status);
    assert_eq!(server.open_channels(), 1);
    (ns, server, monitor)
}

/// Serves `server` until it hands a setpoint to the control loop, and returns it.
fn next_taken(server: &mut OperatorServer, status: Telemetry) -> Setpoint {
    until(PATIENCE, || {
        let mut taken = Vec::<Setpoint>::new();
        server.serve(monotonic_now_ns(), &mut taken, || status);
        assert!(taken.len() <= 1, "one request per channel at a time");
        taken.pop()
    })
    .expect("the request reached the daemon's side")
}

#[test]
fn setpoints_and_requests_arrive_in_order_each_answered_on_the_operators_own_channel() {
    let status = Telemetry {
        seq: 1,
        mode: Mode::Disarmed.code(),
        ..Telemetry::zeroed()
    };
    let (_ns, mut server, mut monitor) = operator_channel("setpoints", status);

    let target = Setpoint::new(
        TrajectoryWire::ramp(0.0, 0.5, 1.0),
        TrajectoryWire::hold(0.25),
        0.01,
    );
    let mut daemon_seqs = Vec::new();
    let mut last = 0;
    for (sent, verdict) in [
        (target, RequestVerdict::Accepted),
        (Setpoint::request(Request::Arm), RequestVerdict::Accepted),
        (
            Setpoint::request(Request::ResetFault),
            RequestVerdict::NothingToReset,
        ),
    ] {
        let seq = monitor.send_setpoint(&sent).unwrap();
        assert!(seq > last, "the operator's numbers increase");
        last = seq;
        let got = next_taken(&mut server, status);
        assert_eq!(got.x_trajectory, sent.x_trajectory);
        assert_eq!(got.psi_trajectory, sent.psi_trajectory);
        assert_eq!(got.theta_d_rad, sent.theta_d_rad);
        assert_eq!(got.request, sent.request);
        daemon_seqs.push(got.seq);
        let after = Telemetry {
            seq: 2,
            last_setpoint_seq: got.seq,
            mode: Mode::Armed.code(),
            ..Telemetry::zeroed()
        };
        let entry = VerdictEntry {
            seq: got.seq,
            request: got.request,
            verdict: verdict.code(),
        };
        server.verdict(&entry, &after);
        // The answer is this request's, under the daemon's number, with the telemetry of
        // right after the verdict.
        assert_eq!(
            monitor.wait_verdict(seq, PATIENCE).unwrap(),
            VerdictWait::Verdict {
                entry,
                telemetry: after
            }
        );
    }
    assert!(
        daemon_seqs.windows(2).all(|w| w[0] < w[1]),
        "{daemon_seqs:?}"
    );
    assert_eq!(
        server.counts(),
        OperatorCounts {
            received: 3,
            answered: 3,
            unanswered: 0
        }
    );
}

#[test]
fn a_request_beyond_the_channels_backlog_fails_at_its_sender_and_a_leaver_is_counted() {
    let status = Telemetry::zeroed();
    let (_ns, mut server, mut monitor) = operator_channel("backlog", status);

    // The daemon takes the first request to its control loop and leaves the rest queued in
    // the channel: the sender has at most `max_active_requests_per_client` outstanding.
    let backlog = balance_client::qos::OPERATOR.max_active_requests_per_client;
    let mut sent = Vec::new();
    for _ in 0..backlog {
        sent.push(monitor.send_request(Request::Arm).unwrap());
    }
    assert_eq!(
        monitor.send_request(Request::Arm),
        Err(MessagePublishError::Busy),
        "one more than the backlog is refused at the sender, which so knows"
    );
    let first = next_taken(&mut server, status);
    // No verdict yet: nothing comes.
    assert_eq!(
        monitor
            .wait_verdict(sent[0], Duration::from_millis(5))
            .unwrap(),
        VerdictWait::NotTaken
    );
    // The operator leaves before its answer: the daemon counts the request unanswered.
    drop(monitor);
    server.verdict(
        &VerdictEntry {
            seq: first.seq,
            request: first.request,
            verdict: RequestVerdict::Accepted.code(),
        },
        &status,
    );
    assert_eq!(
        server.counts(),
        OperatorCounts {
            received: 1,
            answered: 0,
            unanswered: 1
        }
    );
}

#[test]
fn a_late_monitor_sees_the_last_telemetry_and_then_waits_for_new() {
    let ns = ipc("telemetry");
    let settings = ns.settings.clone();
    let publisher = TelemetryPublisher::builder(ROBOT)
        .ipc(settings.clone())
        .create()
        .unwrap();
    let first = Telemetry {
        seq: 7,
        counters: Counters {
            cycles: 1000,
            ..Counters::zeroed()
        },
        mode: Mode::Balancing.code(),
        ..Telemetry::zeroed()
    };
    publisher.publish(&first).unwrap();

    // Created after the publish: history 1 delivers the last message.
    let mut monitor = Monitor::builder(ROBOT).ipc(settings).create().unwrap();
    // History is handed over by the publisher once it notices the new subscriber.
    let seen = until(PATIENCE, || {
        publisher.update_connections().unwrap();
        monitor.latest_telemetry().unwrap()
    })
    .expect("late monitor never saw the history sample");
    assert_eq!(seen, first);
    assert_eq!(
        monitor.latest_telemetry().unwrap(),
        Some(first),
        "kept across calls"
    );
    assert_eq!(
        monitor.wait_telemetry(Duration::from_millis(5)).unwrap(),
        None
    );

    let second = Telemetry { seq: 8, ..first };
    publisher.publish(&second).unwrap();
    assert_eq!(
        monitor.wait_telemetry(Duration::from_secs(5)).unwrap(),
        Some(second)
    );
}
