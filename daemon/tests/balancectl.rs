//! `balancectl` as a real process over real iceoryx2. Most tests play the daemon: a thread
//! serves the operators' channels with `OperatorServer` and publishes telemetry with
//! `TelemetryPublisher`, answering each setpoint it took with a verdict and putting it into
//! `Telemetry::verdicts` (newest first) as the daemon does. The robot's values are
//! checked against the real `balanced` too, with the test as its motor driver; `list` against
//! several real daemons; and the shipped `motor_driver` example against a real daemon, whose
//! warning on a wrong robot name points at `list`. Every test has its own iceoryx2 prefix, so
//! the tests run in parallel without seeing each other's services.

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::{self, sleep};
use std::time::{Duration, Instant};

use balance_client::discovery::remove_ipc_files;
use balance_client::{
    Counters, Driver, FaultCode, IpcSettings, Mode, OperatorServer, RejectReason, Request,
    RequestVerdict, Setpoint, Stage, StateReading, Telemetry, TelemetryPublisher, TrajectoryWire,
    TransitionCause, VerdictEntry,
};

const ROBOT: &str = "ctltest";

/// Longest a test waits for a setpoint the fake daemon forwards; a give-up limit for a
/// broken build, not a timing requirement.
const SETPOINT_WAIT: Duration = Duration::from_secs(2);

/// Unique per process and test, so parallel tests and concurrent runs never share services.
fn prefix(test: &str) -> TestPrefix {
    TestPrefix(format!("ctl{}_{test}_", std::process::id()))
}

/// A test's iceoryx2 prefix. Dropping it removes what iceoryx2 leaves of the prefix even after
/// a clean shutdown (its `global_mgmt` segment in /dev/shm), so repeated runs do not fill
/// /dev/shm. Bind it first in a test, so that it is dropped after every process and port.
struct TestPrefix(String);

impl std::ops::Deref for TestPrefix {
    type Target = str;
    fn deref(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for TestPrefix {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl Drop for TestPrefix {
    fn drop(&mut self) {
        remove_ipc_files(|name| name.starts_with(&self.0));
    }
}

fn balancectl(prefix: &str, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_balancectl"))
        .args(["--ipc-prefix", prefix, "--robot-name", ROBOT])
        .args(args)
        .output()
        .expect("balancectl starts")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Runs `balancectl` with `args` and asserts it exits 0, showing the arguments and its
/// stderr where it does not.
fn balancectl_ok(prefix: &str, args: &[&str]) -> Output {
    let out = balancectl(prefix, args);
    assert!(
        out.status.success(),
        "balancectl {args:?}: {}",
        text(&out.stderr)
    );
    out
}

/// The daemon's side of the operator services, on its own thread (iceoryx2 ports are not
/// `Send`, so they are built there). Every 5 ms it serves the operator channels, judges each
/// setpoint, answers it, forwards it to the test and acknowledges it in `last_setpoint_seq`,
/// then publishes telemetry and connects late monitors, like the daemon's control and stats
/// threads together. Without `telemetry` it serves no operator: a daemon that never answers.
/// `judge` decides each verdict (and may change the published mode); `None` answers nothing,
/// as a daemon that stopped after taking the request.
struct FakeDaemon {
    stop: Arc<AtomicBool>,
    setpoints: mpsc::Receiver<Setpoint>,
    thread: Option<thread::JoinHandle<()>>,
}

/// What the fake daemon makes of one message.
type Judge = fn(&Setpoint, &mut Telemetry) -> Option<RequestVerdict>;

/// Accepts everything and moves the mode as the real daemon would.
fn accept(s: &Setpoint, t: &mut Telemetry) -> Option<RequestVerdict> {
    match s.decode_request() {
        Ok(Request::Arm) => t.mode = Mode::Armed.code(),
        Ok(Request::Disarm | Request::ResetFault) => t.mode = Mode::Disarmed.code(),
        _ => {}
    }
    Some(RequestVerdict::Accepted)
}

impl FakeDaemon {
    fn start(prefix: &str, telemetry: Option<Telemetry>) -> Self {
        Self::judging(prefix, telemetry, accept)
    }

    fn judging(prefix: &str, telemetry: Option<Telemetry>, judge: Judge) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel();
        let (setpoint_tx, setpoints) = mpsc::channel();
        let ipc = IpcSettings::with_prefix(prefix);
        let flag = Arc::clone(&stop);
        let thread = thread::spawn(move || {
            let mut operators = telemetry.map(|_| {
                OperatorServer::open(ROBOT, &ipc).expect("the operators' channels are served")
            });
            let publisher = telemetry.map(|t| {
                let p = TelemetryPublisher::builder(ROBOT)
                    .ipc(ipc)
                    .create()
                    .expect("telemetry publisher");
                (p, t)
            });
            ready_tx.send(()).expect("test waits for the fake daemon");
            let mut publisher = publisher;
            while !flag.load(Ordering::Relaxed) {
                let mut taken = Vec::<Setpoint>::new();
                if let (Some(server), Some((_, t))) = (operators.as_mut(), publisher.as_ref()) {
                    let now = balance_client::clock::monotonic_now_ns();
                    server.serve(now, &mut taken, || *t);
                }
                for s in taken {
                    if let (Some(server), Some((_, t))) = (operators.as_mut(), publisher.as_mut()) {
                        t.last_setpoint_seq = s.seq;
                        if let Some(verdict) = judge(&s, t) {
                            let entry = VerdictEntry {
                                seq: s.seq,
                                request: s.request,
                                verdict: verdict.code(),
                            };
                            t.verdicts.copy_within(..Telemetry::VERDICTS - 1, 1);
                            t.verdicts[0] = entry;
                            if !verdict.is_accepted() {
                                t.counters.setpoint_rejections += 1;
                            }
                            server.verdict(&entry, t);
                        }
                    }
                    // The test may have stopped listening; the daemon carries on regardless.
                    let _ = setpoint_tx.send(s);
                }
                if let Some((p, t)) = publisher.as_mut() {
                    t.seq += 1;
                    p.publish(t).expect("telemetry published");
                    p.update_connections().expect("telemetry connections");
                }
                sleep(Duration::from_millis(5));
            }
        });
        ready_rx.recv().expect("fake daemon started");
        Self {
            stop,
            setpoints,
            thread: Some(thread),
        }
    }

    /// The next setpoint the daemon took, if one arrives within [`SETPOINT_WAIT`].
    fn next_setpoint(&self) -> Option<Setpoint> {
        self.setpoints.recv_timeout(SETPOINT_WAIT).ok()
    }
}

impl Drop for FakeDaemon {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            // Surface a fake-daemon panic in the test, unless the test is already failing.
            if thread.join().is_err() && !thread::panicking() {
                panic!("fake daemon thread panicked");
            }
        }
    }
}

fn sample_telemetry() -> Telemetry {
    let mut t = Telemetry {
        seq: 7,
        uptime_ns: 65_432_000_000,
        config_hash: 0x0123_4567_89ab_cdef,
        counters: Counters {
            cycles: 123_456,
            commands_published: 123_400,
            rejected: 82,
            deadline_misses: 3,
            setpoint_rejections: 4,
            transitions: 9,
            transitions_lost: 1,
            record_write_errors: 2,
            hybrid_fallbacks: 31,
            ..Counters::zeroed()
        },
        sliding_s: 0.125,
        sliding_s3: -0.5,
        weight_norms: [1.0, 2.0, 3.0],
        spin_duty: 0.25,
        mode: Mode::Balancing.code(),
        fault: FaultCode::None.code(),
        last_transition_cause: TransitionCause::ArmRequest.code(),
        rt_status: Telemetry::MLOCK_OK | Telemetry::SCHED_FIFO_OK,
        ..Telemetry::zeroed()
    };
    t.set_controller("hsmc");
    t.rejected_by_reason[RejectReason::Stale.index()] = 56;
    t.rejected_by_reason[RejectReason::ZeroSession.index()] = 5;
    t.rejected_by_reason[RejectReason::ForeignSession.index()] = 6;
    t.rejected_by_reason[RejectReason::SeqJump.index()] = 7;
    t.rejected_by_reason[RejectReason::StampOutOfOrder.index()] = 8;
    t.hybrid_spin_duty = 0.05;
    t.hybrid_max_spin_duty = 0.125;
    t.verdicts[0] = VerdictEntry {
        seq: 901,
        request: Request::Arm.code(),
        verdict: RequestVerdict::FaultLatched.code(),
    };
    t.verdicts[1] = VerdictEntry {
        seq: 900,
        request: Request::None.code(),
        verdict: RequestVerdict::Accepted.code(),
    };
    t.latency_ns[Stage::EndToEnd.index()][Telemetry::P99] = 45_678;
    t.latency_ns[Stage::EndToEnd.index()][Telemetry::P50] = 12_345;
    t.state = [0.5, -0.25, 0.0125, 0.75, -0.375, 1.5];
    t.reference[Telemetry::REFERENCE_X_D] = 2.5;
    t.reference[Telemetry::REFERENCE_X_D + 1] = 0.125;
    t.reference[Telemetry::REFERENCE_PSI_D] = -0.0625;
    t.command_a = [3.25, -4.5];
    t
}

#[test]
fn status_json_reports_what_the_daemon_published() {
    let prefix = prefix("json");
    let published = sample_telemetry();
    let _daemon = FakeDaemon::start(&prefix, Some(published));

    let out = balancectl_ok(&prefix, &["status", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {}", text(&out.stdout)));
    assert_json_scalars_of_sample(&v);
    assert_json_has_no_old_top_level_names(&v);
    assert_json_rejections_by_reason_of_sample(&v);
    assert_json_verdicts_of_sample(&v);
    assert_json_vectors_of_sample(&v);
}

/// The numbers, names and flags of `sample_telemetry`, each under its one JSON name.
fn assert_json_scalars_of_sample(v: &serde_json::Value) {
    assert_eq!(v["robot"], ROBOT);
    assert_eq!(v["counters"]["cycles"], 123_456);
    assert_eq!(v["counters"]["deadline_misses"], 3);
    assert_eq!(v["mode"], "balancing");
    assert_eq!(v["fault"], "none");
    assert_eq!(v["last_transition_cause"], "arm_request");
    assert_eq!(v["controller"], "hsmc");
    assert_eq!(v["rejected_by_reason"]["stale"], 56);
    assert_eq!(v["latency_ns"]["end_to_end"]["p99"], 45_678);
    assert_eq!(v["latency_ns"]["end_to_end"]["p50"], 12_345);
    assert_eq!(v["sliding_s3"], -0.5);
    assert_eq!(v["weight_norms"][2], 3.0);
    assert_eq!(v["rt_status"]["mlockall"], true);
    assert_eq!(v["rt_status"]["cpu_affinity"], false);
    assert_eq!(v["config_hash"], "0x0123456789abcdef");
    assert_eq!(v["spin_duty"], 0.25);
    assert_eq!(v["counters"]["setpoint_rejections"], 4);
    assert_eq!(v["counters"]["transitions"], 9);
    assert_eq!(v["counters"]["transitions_lost"], 1);
    assert_eq!(v["counters"]["record_write_errors"], 2);
    assert_eq!(v["counters"]["hybrid_fallbacks"], 31);
    assert_eq!(v["counters"]["accepted"], 123_456 - 82);
    assert_eq!(v["hybrid_spin_duty"], 0.05);
    assert_eq!(v["hybrid_max_spin_duty"], 0.125);
}

fn assert_json_has_no_old_top_level_names(v: &serde_json::Value) {
    // The old names are gone: every count is under `counters`, by its one name.
    for old in [
        "cycles",
        "seq_gap_samples",
        "saturated_cycles",
        "spin_duty_fraction",
    ] {
        assert!(v.get(old).is_none(), "{old} at the top level");
    }
}

/// Every reason is present, by name, including those that counted nothing.
fn assert_json_rejections_by_reason_of_sample(v: &serde_json::Value) {
    for (name, count) in [
        ("non_finite", 0),
        ("out_of_bounds", 0),
        ("seq_not_increasing", 0),
        ("stamp_in_future", 0),
        ("stale", 56),
        ("wrong_clock", 0),
        ("unknown_flags", 0),
        ("other", 0),
        ("zero_session", 5),
        ("foreign_session", 6),
        ("seq_jump", 7),
        ("stamp_out_of_order", 8),
    ] {
        assert_eq!(v["rejected_by_reason"][name], count, "{name}");
    }
    assert_eq!(
        v["rejected_by_reason"].as_object().unwrap().len(),
        RejectReason::COUNT
    );
}

fn assert_json_verdicts_of_sample(v: &serde_json::Value) {
    let verdicts = v["verdicts"].as_array().expect("verdicts array");
    assert_eq!(verdicts.len(), 2, "{verdicts:?}");
    assert_eq!(verdicts[0]["seq"], 901);
    assert_eq!(verdicts[0]["request"], "arm");
    assert_eq!(verdicts[0]["verdict"], "fault_latched");
    assert_eq!(verdicts[0]["accepted"], false);
    assert_eq!(verdicts[1]["verdict"], "accepted");
    assert_eq!(verdicts[1]["accepted"], true);
}

/// State, reference and command: objects with units in their keys, not bare arrays.
fn assert_json_vectors_of_sample(v: &serde_json::Value) {
    assert_eq!(
        v["state"],
        serde_json::json!({
            "x_m": 0.5,
            "x_dot_m_s": -0.25,
            "pitch_rad": 0.0125,
            "pitch_rate_rad_s": 0.75,
            "yaw_rad": -0.375,
            "yaw_rate_rad_s": 1.5,
        })
    );
    assert_eq!(
        v["reference"],
        serde_json::json!({ "x_m": 2.5, "yaw_rad": -0.0625 })
    );
    assert_eq!(
        v["command"],
        serde_json::json!({ "i_left_a": 3.25, "i_right_a": -4.5 })
    );
}

#[test]
fn status_names_the_armed_mode_and_the_daemon_stall_fault() {
    let armed_prefix = prefix("armed");
    let armed = Telemetry {
        mode: Mode::Armed.code(),
        last_transition_cause: TransitionCause::AutoArm.code(),
        ..sample_telemetry()
    };
    let daemon = FakeDaemon::start(&armed_prefix, Some(armed));
    let out = balancectl_ok(&armed_prefix, &["status", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["mode"], "armed");
    assert_eq!(v["last_transition_cause"], "auto_arm");
    drop(daemon);

    let stall_prefix = prefix("stall");
    let stalled = Telemetry {
        mode: Mode::SafeStop.code(),
        fault: FaultCode::DaemonStall.code(),
        ..sample_telemetry()
    };
    let _daemon = FakeDaemon::start(&stall_prefix, Some(stalled));
    let out = balancectl_ok(&stall_prefix, &["status"]);
    let table = text(&out.stdout);
    assert!(table.contains("safe_stop"), "{table}");
    assert!(table.contains("daemon_stall"), "{table}");
}

#[test]
fn status_shows_the_hybrid_spin_duty_against_its_cap_and_the_fallbacks() {
    let hybrid_prefix = prefix("hybrid");
    let _daemon = FakeDaemon::start(&hybrid_prefix, Some(sample_telemetry()));
    let out = balancectl_ok(&hybrid_prefix, &["status"]);
    let table = text(&out.stdout);
    let duty = table
        .lines()
        .find(|l| l.contains("hybrid_spin_duty"))
        .unwrap_or_else(|| panic!("no hybrid duty row: {table}"));
    assert!(
        duty.contains("5.0 %") && duty.contains("cap 12.5 %"),
        "{duty}"
    );
    let fallbacks = table
        .lines()
        .find(|l| l.contains("hybrid_fallbacks"))
        .unwrap_or_else(|| panic!("no fallbacks row: {table}"));
    assert!(fallbacks.trim_end().ends_with("31"), "{fallbacks}");
}

#[test]
fn non_finite_or_unbounded_numbers_exit_2_in_one_line_and_send_nothing() {
    let prefix = prefix("numbers");
    let daemon = FakeDaemon::start(&prefix, Some(sample_telemetry()));
    for (args, flag) in [
        (&["setpoint", "--theta-d", "nan"][..], "--theta-d"),
        (&["setpoint", "--theta-d=-inf"][..], "--theta-d"),
        (&["setpoint", "--x", "hold:1e400"][..], "--x"),
        (&["setpoint", "--psi", "sine:0:1:NaN:0"][..], "--psi"),
        (
            &["--timeout-ms", "99999999999999", "status"][..],
            "--timeout-ms",
        ),
        (&["--timeout-ms", "1e12", "arm"][..], "--timeout-ms"),
        (&["--timeout-ms", "0", "arm"][..], "--timeout-ms"),
        (
            &["watch", "--interval-ms", "18446744073709551615"][..],
            "--interval-ms",
        ),
    ] {
        let out = balancectl(&prefix, args);
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(flag), "{args:?}: {err}");
        assert!(
            !err.contains("panicked") && !err.contains("backtrace"),
            "{err}"
        );
        assert!(out.stdout.is_empty(), "{args:?}");
    }
    assert_eq!(
        daemon.next_setpoint(),
        None,
        "a refused command line sent something"
    );
}

#[test]
fn status_table_shows_names_units_and_decoded_bits() {
    let prefix = prefix("table");
    let _daemon = FakeDaemon::start(&prefix, Some(sample_telemetry()));

    let out = balancectl_ok(&prefix, &["status"]);
    let table = text(&out.stdout);
    for expected in [
        "balancing",
        "arm_request",
        "hsmc",
        "123456",
        "45.678",
        "stale",
        "ok: mlockall, sched_fifo",
        "25.0 %",
        "0x0123456789abcdef",
        "1m05.432s",
        "setpoint_rejections",
        "transitions_lost",
        "record_write_errors",
        "zero_session",
        "foreign_session",
        "seq_jump",
        "stamp_out_of_order",
        "verdicts (newest first)",
        "arm: fault_latched",
        "state (newest cycle)",
        "+0.500000 m   reference +2.500000 m",
        "-0.250000 m/s   reference +0.125000 m/s",
        "+0.012500 rad   reference +0.000000 rad",
        "-0.375000 rad   reference -0.062500 rad",
        "+3.2500 A",
        "-4.5000 A",
    ] {
        assert!(table.contains(expected), "no {expected:?} in:\n{table}");
    }
}

#[test]
fn status_without_a_daemon_exits_1_and_says_why() {
    let prefix = prefix("absent");
    let out = balancectl(&prefix, &["--timeout-ms", "200", "status"]);
    assert_eq!(out.status.code(), Some(1));
    let err = text(&out.stderr);
    assert!(
        err.contains(&format!(
            "no answer from robot {ROBOT}'s daemon within 200 ms: is balanced running with \
             the same robot name and ipc prefix"
        )),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(out.stdout.is_empty());
}

#[test]
fn malformed_trajectory_exits_2_naming_flag_value_and_forms() {
    let prefix = prefix("bogus");
    let out = balancectl(&prefix, &["setpoint", "--x", "bogus"]);
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    for expected in ["--x", "bogus", "hold:V", "step:INITIAL:FINAL:AT_S", "sine:"] {
        assert!(err.contains(expected), "no {expected:?} in {err}");
    }
    assert_eq!(err.lines().count(), 1, "{err}");

    let out = balancectl(&prefix, &["setpoint", "--psi", "ramp:0:inf:1"]);
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(err.contains("--psi") && err.contains("not finite"), "{err}");
}

fn disarmed_telemetry() -> Telemetry {
    Telemetry {
        mode: Mode::Disarmed.code(),
        last_transition_cause: TransitionCause::Startup.code(),
        ..sample_telemetry()
    }
}

#[test]
fn an_accepted_arm_exits_0_and_shows_the_mode_change() {
    let prefix = prefix("arm");
    let daemon = FakeDaemon::start(&prefix, Some(disarmed_telemetry()));

    let out = balancectl_ok(&prefix, &["arm"]);
    let s = daemon.next_setpoint().expect("the daemon took a setpoint");
    assert_eq!(s.decode_request(), Ok(Request::Arm));
    assert_ne!(s.seq, 0, "the monitor stamps seq");
    let stdout = text(&out.stdout);
    assert!(
        stdout.starts_with(&format!(
            "arm: accepted by the daemon of robot {ROBOT} (seq {}; mode disarmed -> armed",
            s.seq
        )),
        "{stdout}"
    );
    assert!(out.stderr.is_empty(), "{}", text(&out.stderr));
}

/// Refuses every message with `OutsideEnvelopeX`, as the daemon does for a setpoint beyond
/// `limits.x_max_m`.
fn refuse_x(_: &Setpoint, _: &mut Telemetry) -> Option<RequestVerdict> {
    Some(RequestVerdict::OutsideEnvelopeX)
}

#[test]
fn a_refused_setpoint_exits_3_with_the_reason_on_stderr() {
    let prefix = prefix("refused");
    let daemon = FakeDaemon::judging(&prefix, Some(sample_telemetry()), refuse_x);

    let out = balancectl(&prefix, &["setpoint", "--x", "hold:50"]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    let s = daemon.next_setpoint().expect("the daemon took a setpoint");
    assert!(
        err.starts_with(
            "balancectl: setpoint refused by the daemon: x leaves [limits.x_min_m, \
             limits.x_max_m] (robot"
        ),
        "{err}"
    );
    assert!(err.contains(&format!("seq {}", s.seq)), "{err}");
    assert!(err.contains("outside_envelope_x"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(out.stdout.is_empty(), "{}", text(&out.stdout));
}

fn fault_latched(_: &Setpoint, t: &mut Telemetry) -> Option<RequestVerdict> {
    t.mode = Mode::Fault.code();
    t.fault = FaultCode::Fall.code();
    Some(RequestVerdict::FaultLatched)
}

#[test]
fn a_refused_arm_exits_3_naming_the_latched_fault() {
    let prefix = prefix("armrefused");
    let _daemon = FakeDaemon::judging(&prefix, Some(sample_telemetry()), fault_latched);

    let out = balancectl(&prefix, &["arm"]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(
        err.contains("arm refused by the daemon: a fault is latched; reset first"),
        "{err}"
    );
    assert!(err.contains("mode fault (fall)"), "{err}");
    assert!(!text(&out.stdout).contains("accepted"));
}

/// Takes the message and never answers it: a daemon that stopped right after.
fn no_verdict(_: &Setpoint, _: &mut Telemetry) -> Option<RequestVerdict> {
    None
}

#[test]
fn a_request_taken_but_never_answered_exits_1_and_never_claims_acceptance() {
    let prefix = prefix("lost");
    let daemon = FakeDaemon::judging(&prefix, Some(sample_telemetry()), no_verdict);

    // Long enough for the fake daemon to take the request on a loaded machine (300 ms once
    // was not, beside four builds): the wait that matters is the one for a verdict that never
    // comes, and it ends at the timeout whatever its length.
    let out = balancectl(&prefix, &["--timeout-ms", "2000", "disarm"]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(daemon.next_setpoint().is_some(), "the daemon took it");
    assert!(
        err.contains(&format!(
            "sent disarm (request disarm) to robot {ROBOT}, but no verdict came within 2000 ms"
        )),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(out.stdout.is_empty(), "{}", text(&out.stdout));
}

#[test]
fn disarm_and_reset_send_their_requests() {
    let prefix = prefix("requests");
    let daemon = FakeDaemon::start(&prefix, Some(sample_telemetry()));
    for (command, request) in [("disarm", Request::Disarm), ("reset", Request::ResetFault)] {
        balancectl_ok(&prefix, &[command]);
        let s = daemon.next_setpoint().expect("the daemon took a setpoint");
        assert_eq!(s.decode_request(), Ok(request), "{command}");
    }
}

#[test]
fn setpoint_delivers_the_parsed_trajectories() {
    let prefix = prefix("setpoint");
    let daemon = FakeDaemon::start(&prefix, Some(sample_telemetry()));

    balancectl_ok(
        &prefix,
        &[
            "setpoint",
            "--x",
            "step:0:1.5:2",
            "--psi",
            "sine:0:0.1:0.5:0.25",
            "--theta-d",
            "-0.02",
        ],
    );
    let s = daemon.next_setpoint().expect("the daemon took a setpoint");
    assert_eq!(s.decode_request(), Ok(Request::None));
    assert_eq!(s.x_trajectory, TrajectoryWire::step(0.0, 1.5, 2.0));
    assert_eq!(s.psi_trajectory, TrajectoryWire::sine(0.0, 0.1, 0.5, 0.25));
    assert_eq!(s.theta_d_rad, -0.02);

    balancectl_ok(&prefix, &["setpoint"]);
    let s = daemon.next_setpoint().expect("the daemon took a setpoint");
    assert_eq!(s.x_trajectory, TrajectoryWire::hold(0.0));
    assert_eq!(s.psi_trajectory, TrajectoryWire::hold(0.0));
    assert_eq!(s.theta_d_rad, 0.0);
}

/// Accepts the setpoint, and the robot falls: the telemetry carrying the verdict shows
/// Fault(Fall), as a daemon's would for a reference that dropped the robot at once.
fn accept_then_fall(_: &Setpoint, t: &mut Telemetry) -> Option<RequestVerdict> {
    t.mode = Mode::Fault.code();
    t.fault = FaultCode::Fall.code();
    t.last_transition_cause = TransitionCause::Fault.code();
    Some(RequestVerdict::Accepted)
}

/// Accepts the setpoint, and the controller's output goes non-finite.
fn accept_then_non_finite(_: &Setpoint, t: &mut Telemetry) -> Option<RequestVerdict> {
    t.mode = Mode::Fault.code();
    t.fault = FaultCode::NonFiniteOutput.code();
    t.last_transition_cause = TransitionCause::Fault.code();
    Some(RequestVerdict::Accepted)
}

#[test]
fn an_accepted_setpoint_whose_effect_is_a_fault_exits_7_or_8_naming_it() {
    for (judge, code, fault) in [
        (accept_then_fall as Judge, 7, "fault (fall)"),
        (accept_then_non_finite, 8, "fault (non_finite_output)"),
    ] {
        let prefix = prefix(&format!("fault{code}"));
        let daemon = FakeDaemon::judging(&prefix, Some(sample_telemetry()), judge);
        let out = balancectl(&prefix, &["setpoint", "--x", "step:0:100:0"]);
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "{err}");
        let s = daemon.next_setpoint().expect("the daemon took a setpoint");
        // The acceptance is reported as it happened, and then what it led to.
        assert!(text(&out.stdout).starts_with("setpoint: accepted"), "{err}");
        assert!(
            err.starts_with(&format!(
                "balancectl: setpoint: accepted by the daemon of robot {ROBOT} (seq {}), but \
                 its telemetry showed mode {fault}",
                s.seq
            )),
            "{err}"
        );
        assert!(err.contains("balancectl reset"), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
    }
}

#[test]
fn a_fault_latched_before_the_setpoint_is_not_its_effect() {
    let prefix = prefix("latched");
    let latched = Telemetry {
        mode: Mode::Fault.code(),
        fault: FaultCode::Fall.code(),
        ..sample_telemetry()
    };
    let _daemon = FakeDaemon::start(&prefix, Some(latched));
    balancectl_ok(&prefix, &["setpoint", "--x", "hold:1"]);
}

#[test]
fn a_setpoint_watches_no_longer_than_its_fault_window() {
    let prefix = prefix("window");
    let _daemon = FakeDaemon::start(&prefix, Some(sample_telemetry()));
    for (window, at_least) in [("0", 0), ("300", 300)] {
        let started = Instant::now();
        balancectl_ok(&prefix, &["setpoint", "--fault-window-ms", window]);
        assert!(
            started.elapsed() >= Duration::from_millis(at_least),
            "{window}"
        );
    }
    let out = balancectl(&prefix, &["setpoint", "--fault-window-ms", "3600001"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
}

#[test]
fn requests_without_telemetry_exit_1_and_are_not_sent() {
    let prefix = prefix("norequest");
    let daemon = FakeDaemon::start(&prefix, None);

    let out = balancectl(&prefix, &["--timeout-ms", "200", "arm"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(text(&out.stderr).contains(&format!("no answer from robot {ROBOT}'s daemon")));
    assert!(out.stdout.is_empty(), "{}", text(&out.stdout));
    assert_eq!(daemon.next_setpoint(), None);
}

#[test]
fn watch_prints_one_line_per_refresh_and_stops_after_count() {
    let prefix = prefix("watch");
    let _daemon = FakeDaemon::start(&prefix, Some(sample_telemetry()));

    let out = balancectl_ok(&prefix, &["watch", "--interval-ms", "20", "--count", "3"]);
    let stdout = text(&out.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 3, "{stdout}");
    for line in lines {
        for expected in [
            "balancing",
            "123456",
            "12.345",
            "45.678",
            "misses",
            "+1.250e-1",
            "theta +1.250e-2 rad",
            "x +0.500 m (x_d +2.500)",
            "i +3.25 -4.50 A",
        ] {
            assert!(line.contains(expected), "no {expected:?} in {line}");
        }
    }
}

/// True once the process has a handler for `signal` (its bit in /proc/PID/status `SigCgt`).
fn catches(pid: u32, signal: i32) -> bool {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("SigCgt:"))
        .and_then(|mask| u64::from_str_radix(mask.trim(), 16).ok())
        .is_some_and(|mask| mask & (1 << (signal - 1)) != 0)
}

#[test]
fn sigbus_in_balancectl_prints_one_line_and_exits_135() {
    let prefix = prefix("sigbus");
    // No daemon: `status` waits for telemetry for the whole timeout, long enough to signal it.
    let child = Command::new(env!("CARGO_BIN_EXE_balancectl"))
        .args(["--ipc-prefix", &prefix, "--robot-name", ROBOT])
        .args(["--timeout-ms", "60000", "status"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("balancectl starts");
    let pid = child.id();
    let installed = (0..500).any(|_| {
        sleep(Duration::from_millis(10));
        catches(pid, libc::SIGBUS)
    });
    assert!(installed, "balancectl never installed a SIGBUS handler");
    // SAFETY: signals the child started above, which has not been waited for yet.
    assert_eq!(unsafe { libc::kill(pid as i32, libc::SIGBUS) }, 0);
    let out = child.wait_with_output().expect("balancectl ends");
    remove_ipc_files(|name| name.starts_with(&*prefix));
    assert_eq!(out.status.code(), Some(135), "{}", text(&out.stderr));
    assert_eq!(
        text(&out.stderr),
        "balancectl: shared memory exhausted (SIGBUS): /dev/shm is full\n"
    );
}

/// The state the test's motor driver reports to the real daemon: upright within the arm
/// angle, and every value distinct, so that a swapped index shows.
const DRIVEN: StateReading = StateReading {
    x_m: 0.125,
    x_dot_m_s: -0.0625,
    pitch_rad: 0.02,
    pitch_rate_rad_s: 0.03125,
    yaw_rad: 0.015625,
    yaw_rate_rad_s: -0.046875,
};

/// The reference the real daemon is configured with: constant, so the one telemetry shows is
/// known once the shaped reference, which starts where the robot is, has arrived there (a
/// step from and to 0.25 m, a sine of amplitude 0 around 0.05 rad).
const X_D_M: f64 = 0.25;
const PSI_D_RAD: f64 = 0.05;

/// The current limit the real daemon is configured with, A.
const I_MAX_A: f64 = 5.0;

/// A `balanced` of this test, stopped (SIGTERM, then SIGKILL) and its iceoryx2 files removed
/// however the test ends.
struct RealDaemon {
    child: Child,
    prefix: String,
}

impl RealDaemon {
    fn start(prefix: &str, log: &Path) -> Self {
        Self::for_robot(prefix, ROBOT, &[], log)
    }

    /// A daemon for `robot`, with `more` `--set` overrides after the test's own.
    fn for_robot(prefix: &str, robot: &str, more: &[&str], log: &Path) -> Self {
        let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/balanced.toml");
        let sets = [
            format!("robot_name=\"{robot}\""),
            format!("ipc.prefix=\"{prefix}\""),
            "auto_arm=true".to_owned(),
            // SCHED_FIFO 10 without mlockall, as the cross-process tests run the daemon, so
            // that it runs beside the other tests.
            "rt.priority=10".to_owned(),
            "rt.lock_memory=false".to_owned(),
            format!("limits.i_max_a={I_MAX_A}"),
            format!("reference.x.initial={X_D_M}"),
            format!("reference.x.final={X_D_M}"),
            format!("reference.psi.offset={PSI_D_RAD}"),
            "reference.psi.amplitude=0".to_owned(),
        ];
        let mut daemon = Command::new(env!("CARGO_BIN_EXE_balanced"));
        daemon.arg("--config").arg(config);
        for set in sets.iter().map(String::as_str).chain(more.iter().copied()) {
            daemon.args(["--set", set]);
        }
        let child = daemon
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(log).expect("daemon log"))
            .spawn()
            .expect("balanced starts");
        Self {
            child,
            prefix: prefix.to_owned(),
        }
    }
}

impl Drop for RealDaemon {
    fn drop(&mut self) {
        // A test may have killed and reaped it already; its pid may be another process's now.
        if let Ok(None) = self.child.try_wait() {
            // SAFETY: signals our own child, not yet reaped.
            unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        }
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                remove_ipc_files(|name| name.starts_with(&self.prefix));
                return;
            }
            sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        remove_ipc_files(|name| name.starts_with(&self.prefix));
    }
}

/// The test's motor driver: publishes [`DRIVEN`] every millisecond on its own thread (the
/// driver's ports are not `Send`) until dropped, and takes the commands in between.
struct TestDriver {
    stop: Arc<AtomicBool>,
    thread: Option<thread::JoinHandle<()>>,
}

impl TestDriver {
    fn start(prefix: &str) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let ipc = IpcSettings::with_prefix(prefix);
        let thread = thread::spawn(move || {
            let mut driver = Driver::builder(ROBOT)
                .ipc(ipc)
                .create()
                .expect("the driver connects");
            let period = Duration::from_millis(1);
            let mut tick = Instant::now();
            while !flag.load(Ordering::Relaxed) {
                tick += period;
                driver.publish_state(&DRIVEN).expect("publish state");
                while let Some(left) = tick.checked_duration_since(Instant::now()) {
                    let _ = driver.wait_command(left);
                }
                // Descheduled for more than a period: go on from now instead of bursting.
                tick = tick.max(Instant::now() - period);
            }
        });
        Self {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for TestDriver {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            if thread.join().is_err() && !thread::panicking() {
                panic!("test driver thread panicked");
            }
        }
    }
}

fn status_json(prefix: &str) -> Option<serde_json::Value> {
    let out = balancectl(prefix, &["status", "--json"]);
    out.status
        .success()
        .then(|| serde_json::from_slice(&out.stdout).ok())
        .flatten()
}

/// The first `status --json` that `wanted` accepts. Gives up after 20 s, a limit for a
/// broken build and not a timing requirement, with `never` and the daemon's log at `log`.
fn first_status_where(
    prefix: &str,
    log: &Path,
    never: &str,
    wanted: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        match status_json(prefix) {
            Some(v) if wanted(&v) => return v,
            _ if Instant::now() > deadline => panic!(
                "{never}: {}",
                std::fs::read_to_string(log).unwrap_or_default()
            ),
            _ => sleep(Duration::from_millis(50)),
        }
    }
}

#[test]
fn status_and_watch_show_the_robot_a_real_daemon_controls() {
    let prefix = prefix("real");
    let log = std::env::temp_dir().join(format!("{prefix}daemon.err"));
    let daemon = RealDaemon::start(&prefix, &log);
    let driver = TestDriver::start(&prefix);

    let v = balancing_at_the_reference(&prefix, &log);
    assert_status_shows_the_driven_robot_balancing(&v);
    assert_status_table_shows_the_driven_pitch(&prefix);
    assert_watch_prints_one_line_per_refresh_with_the_robot(&prefix);

    // The samples stop: a stale stop, and the command shown is what the daemon now sends,
    // zero, not the last balancing current.
    drop(driver);
    assert_stale_stop_shows_a_zero_command(&prefix, &log);
    assert_disarm_and_arm_print_the_mode_taken_on_the_verdict(&prefix);
    drop(daemon);
    let _ = std::fs::remove_file(&log);
}

fn balancing_at_the_reference(prefix: &str, log: &Path) -> serde_json::Value {
    // auto_arm arms on the first fresh samples and balances once the robot is upright; the
    // shaped reference starts where the robot is and arrives at the configured one within
    // about a second (0.125 m at limits.accel_max_m_s2). A give-up limit for a broken build,
    // not a timing requirement.
    let arrived = |v: &serde_json::Value| {
        let near = |key: &str, target: f64| {
            v["reference"][key]
                .as_f64()
                .is_some_and(|r| (r - target).abs() < 1e-9)
        };
        near("x_m", X_D_M) && near("yaw_rad", PSI_D_RAD)
    };
    first_status_where(
        prefix,
        log,
        "the daemon never balanced with the driven state in telemetry",
        |v| v["mode"] == "balancing" && v["state"]["pitch_rad"] == DRIVEN.pitch_rad && arrived(v),
    )
}

fn assert_status_shows_the_driven_robot_balancing(v: &serde_json::Value) {
    // The state is what the driver sent, value for value: the daemon passes it through.
    assert_eq!(
        v["state"],
        serde_json::json!({
            "x_m": DRIVEN.x_m,
            "x_dot_m_s": DRIVEN.x_dot_m_s,
            "pitch_rad": DRIVEN.pitch_rad,
            "pitch_rate_rad_s": DRIVEN.pitch_rate_rad_s,
            "yaw_rad": DRIVEN.yaw_rad,
            "yaw_rate_rad_s": DRIVEN.yaw_rate_rad_s,
        }),
        "{v:#}"
    );
    let reference = v["reference"].as_object().expect("a reference object");
    assert_eq!(reference.len(), 2, "{reference:?}");
    let command = v["command"].as_object().expect("a command object");
    assert_eq!(command.len(), 2, "{command:?}");
    for key in ["i_left_a", "i_right_a"] {
        let current = command[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} is not a number: {command:?}"));
        assert!(
            current.abs() <= I_MAX_A,
            "{key} = {current} A beyond the limit"
        );
    }
    // The robot stands 0.125 m short of its reference: balancing, the controller drives.
    assert!(
        command.values().any(|i| i.as_f64() != Some(0.0)),
        "balancing but no current: {command:?}"
    );
    assert!(v["counters"]["cycles"].as_u64().unwrap() > 0);
}

fn assert_status_table_shows_the_driven_pitch(prefix: &str) {
    let out = balancectl_ok(prefix, &["status"]);
    let table = text(&out.stdout);
    let pitch = table
        .lines()
        .find(|l| l.starts_with("  pitch_rad"))
        .unwrap_or_else(|| panic!("no pitch row: {table}"));
    assert!(pitch.contains("+0.020000 rad"), "{pitch}");
}

fn assert_watch_prints_one_line_per_refresh_with_the_robot(prefix: &str) {
    // Not a terminal: one line per refresh, with the robot in it.
    let out = balancectl_ok(prefix, &["watch", "--interval-ms", "20", "--count", "2"]);
    let stdout = text(&out.stdout);
    assert_eq!(stdout.lines().count(), 2, "{stdout}");
    for line in stdout.lines() {
        assert!(
            line.contains("theta +2.000e-2 rad") && line.contains("x +0.125 m (x_d +0.250)"),
            "{line}"
        );
    }
}

fn assert_stale_stop_shows_a_zero_command(prefix: &str, log: &Path) {
    let v = first_status_where(prefix, log, "no stale stop after the driver stopped", |v| {
        v["mode"] == "safe_stop"
    });
    assert_eq!(
        v["command"],
        serde_json::json!({ "i_left_a": 0.0, "i_right_a": 0.0 }),
        "{v:#}"
    );
}

fn assert_disarm_and_arm_print_the_mode_taken_on_the_verdict(prefix: &str) {
    // With no samples flowing the control thread has no cycle to run, yet disarm and arm
    // print the mode the daemon took on the verdict, not the one before it.
    for (request, after) in [("disarm", "-> disarmed;"), ("arm", "disarmed -> armed;")] {
        let out = balancectl_ok(prefix, &[request]);
        let said = text(&out.stdout);
        assert!(said.contains(after), "{request}: {said}");
        assert_eq!(
            status_json(prefix).map(|v| v["mode"].clone()),
            Some(serde_json::json!(request.to_owned() + "ed")),
            "{request}"
        );
    }
}

/// `balancectl list` with one prefix, no robot named, and `more` arguments; asserts it exits 0.
fn list_ok(prefix: &str, more: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_balancectl"))
        .args(["--ipc-prefix", prefix, "list"])
        .args(more)
        .output()
        .expect("balancectl starts");
    assert!(out.status.success(), "list {more:?}: {}", text(&out.stderr));
    out
}

/// `balancectl list` with one prefix, as JSON.
fn list_json(prefix: &str) -> serde_json::Value {
    let out = list_ok(prefix, &["--json"]);
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {}", text(&out.stdout)))
}

/// The listed robot named `robot`, if any.
fn listed<'a>(listing: &'a serde_json::Value, robot: &str) -> Option<&'a serde_json::Value> {
    listing["robots"]
        .as_array()
        .expect("a robots array")
        .iter()
        .find(|r| r["robot"] == robot)
}

#[test]
fn list_shows_every_daemon_of_the_prefix_and_one_that_died() {
    let prefix = prefix("list");
    let log = |robot: &str| std::env::temp_dir().join(format!("{prefix}{robot}.err"));
    // Without auto_arm a daemon stays disarmed, so the mode each row must show is known.
    let mut alpha = RealDaemon::for_robot(
        &prefix,
        "alpha",
        &["controller=\"hsmc\"", "auto_arm=false"],
        &log("a"),
    );
    let bravo = RealDaemon::for_robot(
        &prefix,
        "bravo",
        &["controller=\"lqr\"", "auto_arm=false"],
        &log("b"),
    );
    // Another prefix's daemon is not listed.
    let other_prefix = format!("{prefix}other_");
    let other = RealDaemon::for_robot(&other_prefix, "charlie", &[], &log("c"));

    let listing = alpha_and_bravo_listed_running(&prefix, &log("a"), &log("b"));
    assert_listing_rows_are_each_daemons_own(&listing, &prefix, &alpha, &bravo);
    assert_list_table_shows_both_daemons(&prefix, &alpha, &bravo);
    assert_killed_alpha_is_listed_dead(&prefix, &mut alpha);

    // The live daemons first: removing a prefix's files under a running daemon is not a test.
    drop(other);
    drop(bravo);
    drop(alpha);
    for robot in ["a", "b", "c"] {
        let _ = std::fs::remove_file(log(robot));
    }
}

fn alpha_and_bravo_listed_running(prefix: &str, log_a: &Path, log_b: &Path) -> serde_json::Value {
    // Both daemons start on their own; a give-up limit for a broken build, not a timing
    // requirement.
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let listing = list_json(prefix);
        let running = |robot| listed(&listing, robot).is_some_and(|r| r["daemon"] == "running");
        if running("alpha") && running("bravo") {
            return listing;
        }
        assert!(
            Instant::now() < deadline,
            "both daemons never listed running: {listing:#}\n{}\n{}",
            std::fs::read_to_string(log_a).unwrap_or_default(),
            std::fs::read_to_string(log_b).unwrap_or_default()
        );
        sleep(Duration::from_millis(50));
    }
}

fn assert_listing_rows_are_each_daemons_own(
    listing: &serde_json::Value,
    prefix: &str,
    alpha: &RealDaemon,
    bravo: &RealDaemon,
) {
    assert_eq!(listing["ipc_prefix"], prefix);
    let robots = listing["robots"].as_array().unwrap();
    assert_eq!(robots.len(), 2, "{listing:#}");
    // Each row is that daemon's own telemetry: its controller, its process, its mode.
    for (robot, daemon, controller) in [("alpha", alpha, "hsmc"), ("bravo", bravo, "lqr")] {
        let row = listed(listing, robot).unwrap();
        assert_eq!(row["pid"], daemon.child.id(), "{row:#}");
        assert_eq!(row["controller"], controller, "{row:#}");
        assert_eq!(row["mode"], "disarmed", "{row:#}");
        assert_eq!(row["fault"], "none", "{row:#}");
        assert!(row["uptime_ns"].as_u64().is_some(), "{row:#}");
        assert!(row["note"].is_null(), "{row:#}");
    }
}

fn assert_list_table_shows_both_daemons(prefix: &str, alpha: &RealDaemon, bravo: &RealDaemon) {
    let out = list_ok(prefix, &[]);
    let table = text(&out.stdout);
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 3, "{table}");
    assert!(lines[0].starts_with("robot"), "{table}");
    for (line, robot, daemon, controller) in [
        (lines[1], "alpha", alpha, "hsmc"),
        (lines[2], "bravo", bravo, "lqr"),
    ] {
        let words: Vec<&str> = line.split_whitespace().collect();
        let pid = format!("{})", daemon.child.id());
        assert_eq!(
            words[..6],
            [robot, "running", "(pid", &pid, "disarmed", controller],
            "{table}"
        );
    }
}

fn assert_killed_alpha_is_listed_dead(prefix: &str, alpha: &mut RealDaemon) {
    // Killed, the daemon leaves its services behind with a dead node: listed dead, not hidden.
    let alpha_pid = alpha.child.id();
    alpha.child.kill().expect("SIGKILL alpha's daemon");
    alpha.child.wait().expect("reap alpha's daemon");
    // bravo's daemon scans its operator channels every 200 ms and reclaims dead nodes there;
    // three scans pass before the listing, and none may reap a dead daemon. (Once one did,
    // and alpha was hidden whenever a scan came before balancectl.)
    sleep(Duration::from_millis(600));
    let listing = list_json(prefix);
    let row = listed(&listing, "alpha").unwrap_or_else(|| panic!("alpha hidden: {listing:#}"));
    assert_eq!(row["daemon"], "dead", "{row:#}");
    assert_eq!(row["pid"], alpha_pid, "{row:#}");
    assert!(row["mode"].is_null(), "{row:#}");
    assert!(
        row["note"]
            .as_str()
            .unwrap()
            .contains("died without cleaning up"),
        "{row:#}"
    );
    assert_eq!(listed(&listing, "bravo").unwrap()["daemon"], "running");
}

#[test]
fn list_of_a_prefix_without_daemons_says_no_robots_and_exits_0() {
    let prefix = prefix("list_none");
    let out = list_ok(&prefix, &[]);
    assert_eq!(text(&out.stdout), "");
    let stderr = text(&out.stderr);
    assert!(
        stderr.starts_with("balancectl: no robots under ipc prefix"),
        "{stderr}"
    );
    assert!(stderr.contains(&*prefix), "{stderr}");
    assert_eq!(list_json(&prefix)["robots"], serde_json::json!([]));

    // A root iceoryx2 cannot read as a directory: the listing failed, exit 1.
    let file = std::env::temp_dir().join(format!("{prefix}not-a-dir"));
    std::fs::write(&file, "").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_balancectl"))
        .args(["--ipc-prefix", &prefix, "--ipc-root"])
        .arg(&file)
        .arg("list")
        .output()
        .expect("balancectl starts");
    let _ = std::fs::remove_file(&file);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("cannot list the iceoryx2 services"),
        "{stderr}"
    );
    assert!(stderr.contains(&file.display().to_string()), "{stderr}");
}
