//! `balancectl` as a real process over real iceoryx2. The test plays the daemon: a thread
//! receives setpoints with `ControlPorts` and publishes telemetry with `TelemetryPublisher`,
//! acknowledging each setpoint it took in `last_setpoint_seq` as the daemon does. Every test
//! has its own iceoryx2 prefix, so the tests run in parallel without seeing each other's
//! services.

use std::process::{Command, Output};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::{self, sleep};
use std::time::Duration;

use balance_client::{
    ControlPorts, ControllerCode, FaultCode, IpcSettings, Mode, RejectReason, Request, Setpoint,
    Telemetry, TelemetryPublisher, TrajectoryWire, TransitionCause,
};

const ROBOT: &str = "ctltest";

/// Longest a test waits for a setpoint the fake daemon forwards; a give-up limit for a
/// broken build, not a timing requirement.
const SETPOINT_WAIT: Duration = Duration::from_secs(2);

/// Unique per process and test, so parallel tests and concurrent runs never share services.
fn prefix(test: &str) -> String {
    format!("ctl{}_{test}_", std::process::id())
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

/// The daemon's side of the operator services, on its own thread (iceoryx2 ports are not
/// `Send`, so they are built there). Every 5 ms it drains the setpoint queue, forwards each
/// setpoint to the test and acknowledges it in `last_setpoint_seq`, then publishes telemetry
/// and connects late monitors, like the daemon's control and stats threads together.
/// Without `telemetry` it only receives: a daemon whose telemetry never reaches balancectl.
struct FakeDaemon {
    stop: Arc<AtomicBool>,
    setpoints: mpsc::Receiver<Setpoint>,
    thread: Option<thread::JoinHandle<()>>,
}

impl FakeDaemon {
    fn start(prefix: &str, telemetry: Option<Telemetry>) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel();
        let (setpoint_tx, setpoints) = mpsc::channel();
        let ipc = IpcSettings::with_prefix(prefix);
        let flag = Arc::clone(&stop);
        let thread = thread::spawn(move || {
            let ports = ControlPorts::builder(ROBOT)
                .ipc(ipc.clone())
                .create()
                .expect("control ports");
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
                while let Some(s) = ports.try_setpoint().expect("setpoint receive") {
                    if let Some((_, t)) = publisher.as_mut() {
                        t.last_setpoint_seq = s.seq;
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
        cycles: 123_456,
        answered: 123_400,
        rejected: 56,
        deadline_misses: 3,
        sliding_s: 0.125,
        sliding_s3: -0.5,
        weight_norms: [1.0, 2.0, 3.0],
        spin_duty: 0.25,
        mode: Mode::Balancing.code(),
        fault: FaultCode::None.code(),
        last_transition_cause: TransitionCause::ArmRequest.code(),
        controller: ControllerCode::Hsmc.code(),
        rt_status: Telemetry::MLOCK_OK | Telemetry::SCHED_FIFO_OK,
        ..Telemetry::zeroed()
    };
    t.rejected_by_reason[RejectReason::Stale.index()] = 56;
    t.latency_ns[Telemetry::STAGE_END_TO_END][Telemetry::P99] = 45_678;
    t.latency_ns[Telemetry::STAGE_END_TO_END][Telemetry::P50] = 12_345;
    t
}

#[test]
fn status_json_reports_what_the_daemon_published() {
    let prefix = prefix("json");
    let published = sample_telemetry();
    let _daemon = FakeDaemon::start(&prefix, Some(published));

    let out = balancectl(&prefix, &["status", "--json"]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {}", text(&out.stdout)));
    assert_eq!(v["robot"], ROBOT);
    assert_eq!(v["cycles"], 123_456);
    assert_eq!(v["deadline_misses"], 3);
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
    assert_eq!(v["spin_duty_fraction"], 0.25);
}

#[test]
fn status_table_shows_names_units_and_decoded_bits() {
    let prefix = prefix("table");
    let _daemon = FakeDaemon::start(&prefix, Some(sample_telemetry()));

    let out = balancectl(&prefix, &["status"]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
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
            "no telemetry from robot {ROBOT} within 200 ms: is balanced running with the same \
             robot name and ipc prefix"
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

#[test]
fn arm_delivers_an_arm_request_and_waits_for_the_daemon_to_take_it() {
    let prefix = prefix("arm");
    let daemon = FakeDaemon::start(&prefix, Some(sample_telemetry()));

    let out = balancectl(&prefix, &["arm"]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let s = daemon.next_setpoint().expect("the daemon took a setpoint");
    assert_eq!(s.decode_request(), Ok(Request::Arm));
    assert_ne!(s.seq, 0, "the monitor stamps seq");
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains(&format!(
            "sent request arm to robot {ROBOT} (seq {})",
            s.seq
        )),
        "{stdout}"
    );
    assert!(stdout.contains("taken by the daemon"), "{stdout}");
}

#[test]
fn disarm_and_reset_send_their_requests() {
    let prefix = prefix("requests");
    let daemon = FakeDaemon::start(&prefix, Some(sample_telemetry()));
    for (command, request) in [("disarm", Request::Disarm), ("reset", Request::ResetFault)] {
        let out = balancectl(&prefix, &[command]);
        assert!(out.status.success(), "{command}: {}", text(&out.stderr));
        let s = daemon.next_setpoint().expect("the daemon took a setpoint");
        assert_eq!(s.decode_request(), Ok(request), "{command}");
    }
}

#[test]
fn setpoint_delivers_the_parsed_trajectories() {
    let prefix = prefix("setpoint");
    let daemon = FakeDaemon::start(&prefix, Some(sample_telemetry()));

    let out = balancectl(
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
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let s = daemon.next_setpoint().expect("the daemon took a setpoint");
    assert_eq!(s.decode_request(), Ok(Request::None));
    assert_eq!(s.x_trajectory, TrajectoryWire::step(0.0, 1.5, 2.0));
    assert_eq!(s.psi_trajectory, TrajectoryWire::sine(0.0, 0.1, 0.5, 0.25));
    assert_eq!(s.theta_d_rad, -0.02);

    let out = balancectl(&prefix, &["setpoint"]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let s = daemon.next_setpoint().expect("the daemon took a setpoint");
    assert_eq!(s.x_trajectory, TrajectoryWire::hold(0.0));
    assert_eq!(s.psi_trajectory, TrajectoryWire::hold(0.0));
    assert_eq!(s.theta_d_rad, 0.0);
}

#[test]
fn requests_without_telemetry_exit_1_and_are_not_sent() {
    let prefix = prefix("norequest");
    let daemon = FakeDaemon::start(&prefix, None);

    let out = balancectl(&prefix, &["--timeout-ms", "200", "arm"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(text(&out.stderr).contains("no telemetry from robot"));
    assert!(out.stdout.is_empty(), "{}", text(&out.stdout));
    assert_eq!(daemon.next_setpoint(), None);
}

#[test]
fn watch_prints_one_line_per_refresh_and_stops_after_count() {
    let prefix = prefix("watch");
    let _daemon = FakeDaemon::start(&prefix, Some(sample_telemetry()));

    let out = balancectl(&prefix, &["watch", "--interval-ms", "20", "--count", "3"]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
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
        ] {
            assert!(line.contains(expected), "no {expected:?} in {line}");
        }
    }
}
