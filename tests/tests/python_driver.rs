//! The Python package `balance_client` (client-lib/python) against the Rust side: its ctypes
//! layouts equal the compiled Rust types field by field, its codes and service QoS equal the
//! Rust enums and `balance_client::qos`, its lockstep replay makes a real daemon answer exactly
//! what balance-sim's controller computed, its motor-driver example drives a real daemon that
//! balances for the whole run, and its Monitor gets a real daemon's verdicts over its own
//! operator channel.
//!
//! The package is installed the way a user installs it (`pip install ./client-lib/python`,
//! which brings `iceoryx2` from PyPI) into the tests' venv (`target/py-venv`, see
//! `balance_tests::python`), once per run of this file, so the tests always see the package
//! of this checkout.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::{Mutex, MutexGuard};

use balance_client::wire_layout::{self, TypeLayout};
use balance_client::{
    qos, EventQos, FaultCode, Mode, OperatorAnswer, OperatorAsk, PubSubQos, RejectReason, Request,
    RequestResponseQos, RequestVerdict, TrajectoryKind, TransitionCause,
};
use balance_tests::{
    assert_success, python, read_csv, workspace, Namespace, EVENT_LOOP, LOCKSTEP_LOOP,
};
use serde_json::Value;

/// The structures the Python package defines; the layout test fails if it stops defining one.
const PYTHON_TYPES: [&str; 9] = [
    "StateSample",
    "CurrentCommand",
    "TrajectoryWire",
    "Setpoint",
    "VerdictEntry",
    "Counters",
    "Telemetry",
    "OperatorRequest",
    "OperatorResponse",
];

/// The venv's python with this checkout's package installed; `None` (after the precondition
/// has said why) when the host has no python3 or no PyPI and skipping is allowed.
fn python_with_package() -> Option<PathBuf> {
    python::or_skip(python::python_with_client(), "the balance_client package")
}

/// The tests that run a daemon run one at a time: each keeps a core busy (lockstep polls, the
/// example spins for its answers), and the example's 1 kHz loop must not share the machine's
/// two cores with three lockstep runs.
fn one_daemon_at_a_time() -> MutexGuard<'static, ()> {
    static DAEMONS: Mutex<()> = Mutex::new(());
    DAEMONS.lock().unwrap_or_else(|p| p.into_inner())
}

/// What tests/python/print_layouts.py prints with `args`, read as JSON: the package's side
/// of the layout, code and QoS comparisons. `None` when the host has no venv with the package
/// (see [`python_with_package`]); fails unless the script exits 0 with JSON.
fn print_layouts<T: serde::de::DeserializeOwned>(args: &[&str]) -> Option<T> {
    let python = python_with_package()?;
    let out = Command::new(python)
        .arg(python::script("print_layouts.py"))
        .args(args)
        .current_dir(std::env::temp_dir())
        .output()
        .expect("python runs");
    assert_success(&out);
    let printed = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("print_layouts.py {args:?} prints JSON: {e}"));
    Some(printed)
}

fn u64_of(v: &Value, key: &str, what: &str) -> u64 {
    v[key]
        .as_u64()
        .unwrap_or_else(|| panic!("{what}: `{key}` is not a whole number: {v}"))
}

fn str_of<'a>(v: &'a Value, key: &str, what: &str) -> &'a str {
    v[key]
        .as_str()
        .unwrap_or_else(|| panic!("{what}: `{key}` is not a string: {v}"))
}

/// Compares one Python type with its Rust layout; every difference is one line.
fn layout_differences(rust: &TypeLayout, py: &Value) -> Vec<String> {
    let name = rust.name;
    let mut out = Vec::new();
    for (key, expected) in [("size", rust.size), ("align", rust.align)] {
        let got = u64_of(py, key, name);
        if got != expected as u64 {
            out.push(format!(
                "{name}: {key} is {got} in Python, {expected} in Rust"
            ));
        }
    }
    let py_type_name = str_of(py, "type_name", name);
    if py_type_name != rust.type_name {
        out.push(format!(
            "{name}: type name {py_type_name:?} in Python, {:?} in Rust",
            rust.type_name
        ));
    }
    let py_fields: BTreeMap<&str, &Value> = py["fields"]
        .as_array()
        .unwrap_or_else(|| panic!("{name}: no field list: {py}"))
        .iter()
        .map(|f| (str_of(f, "name", name), f))
        .collect();
    for field in &rust.fields {
        let Some(py_field) = py_fields.get(field.name) else {
            out.push(format!("{name}.{}: missing in Python", field.name));
            continue;
        };
        for (key, expected) in [
            ("offset", field.offset),
            ("size", field.size),
            ("align", field.align),
        ] {
            let got = u64_of(py_field, key, field.name);
            if got != expected as u64 {
                out.push(format!(
                    "{name}.{}: {key} is {got} in Python, {expected} in Rust",
                    field.name
                ));
            }
        }
    }
    for py_name in py_fields.keys() {
        if !rust.fields.iter().any(|f| f.name == *py_name) {
            out.push(format!("{name}.{py_name}: in Python, not in Rust"));
        }
    }
    out
}

#[test]
fn the_python_structures_have_the_rust_layouts_field_by_field() {
    let Some(py) = print_layouts::<Vec<Value>>(&[]) else {
        return;
    };
    let py_by_name: BTreeMap<&str, &Value> = py
        .iter()
        .map(|t| (str_of(t, "name", "a Python type"), t))
        .collect();
    let defined: Vec<&str> = py_by_name.keys().copied().collect();
    let mut expected = PYTHON_TYPES.to_vec();
    expected.sort_unstable();
    assert_eq!(defined, expected, "the structures the package defines");

    let rust = wire_layout::all();
    let mut differences = Vec::new();
    for (name, py_type) in &py_by_name {
        match rust.iter().find(|t| t.name == *name) {
            Some(r) => differences.extend(layout_differences(r, py_type)),
            None => differences.push(format!("{name}: defined in Python, not in Rust")),
        }
    }
    assert!(
        differences.is_empty(),
        "the Python package's structures differ from the Rust wire:\n{}",
        differences.join("\n")
    );
}

#[test]
fn a_drifted_python_field_is_caught() {
    // The comparison itself, on a Python description with one field moved, one renamed and
    // the type name of another version: each is a line of the failure.
    let rust = wire_layout::all().remove(0);
    let mut py: Value =
        serde_json::from_str(&rust.to_json()).expect("the Rust layout is JSON the test reads");
    assert!(layout_differences(&rust, &py).is_empty());
    py["fields"][3]["offset"] = Value::from(25);
    py["fields"][4]["name"] = Value::from("x_dot");
    py["type_name"] = Value::from("balanced.StateSample.v2");
    let found = layout_differences(&rust, &py);
    assert!(
        found.iter().any(|d| d.contains("x_m: offset is 25")),
        "{found:?}"
    );
    assert!(
        found
            .iter()
            .any(|d| d.contains("x_dot_m_s: missing in Python")),
        "{found:?}"
    );
    assert!(
        found
            .iter()
            .any(|d| d.contains("x_dot: in Python, not in Rust")),
        "{found:?}"
    );
    assert!(found.iter().any(|d| d.contains("type name")), "{found:?}");
}

/// `{"Mode": {"Disarmed": 0, ...}, ...}` of the Rust enumerations, as the script prints them.
fn rust_codes() -> BTreeMap<String, BTreeMap<String, u64>> {
    fn of<T: core::fmt::Debug + Copy>(all: &[T], code: impl Fn(T) -> u32) -> BTreeMap<String, u64> {
        all.iter()
            .map(|&v| (format!("{v:?}"), u64::from(code(v))))
            .collect()
    }
    BTreeMap::from([
        ("Mode".into(), of(Mode::ALL, Mode::code)),
        ("FaultCode".into(), of(FaultCode::ALL, FaultCode::code)),
        (
            "RejectReason".into(),
            of(RejectReason::ALL, RejectReason::code),
        ),
        (
            "TransitionCause".into(),
            of(TransitionCause::ALL, TransitionCause::code),
        ),
        ("Request".into(), of(Request::ALL, Request::code)),
        (
            "TrajectoryKind".into(),
            of(TrajectoryKind::ALL, TrajectoryKind::code),
        ),
        (
            "RequestVerdict".into(),
            of(RequestVerdict::ALL, RequestVerdict::code),
        ),
        (
            "OperatorAsk".into(),
            of(OperatorAsk::ALL, OperatorAsk::code),
        ),
        (
            "OperatorAnswer".into(),
            of(OperatorAnswer::ALL, OperatorAnswer::code),
        ),
    ])
}

#[test]
fn the_python_codes_are_the_rust_codes() {
    let Some(py) = print_layouts::<BTreeMap<String, BTreeMap<String, u64>>>(&["--codes"]) else {
        return;
    };
    assert_eq!(py, rust_codes());
}

/// `{"STATE": {"max_publishers": 1, ...}, ...}` of every `balance_client::qos` constant, as
/// the script prints the package's. A constant added on one side only is a difference too.
fn rust_qos() -> BTreeMap<String, BTreeMap<String, Value>> {
    fn pubsub(q: PubSubQos) -> BTreeMap<String, Value> {
        BTreeMap::from([
            ("max_publishers".into(), q.max_publishers.into()),
            ("max_subscribers".into(), q.max_subscribers.into()),
            (
                "subscriber_max_buffer_size".into(),
                q.subscriber_max_buffer_size.into(),
            ),
            ("history_size".into(), q.history_size.into()),
            ("enable_safe_overflow".into(), q.enable_safe_overflow.into()),
            ("max_nodes".into(), q.max_nodes.into()),
        ])
    }
    fn event(q: EventQos) -> BTreeMap<String, Value> {
        BTreeMap::from([
            ("max_notifiers".into(), q.max_notifiers.into()),
            ("max_listeners".into(), q.max_listeners.into()),
            ("max_nodes".into(), q.max_nodes.into()),
        ])
    }
    fn request_response(q: RequestResponseQos) -> BTreeMap<String, Value> {
        BTreeMap::from([
            ("max_clients".into(), q.max_clients.into()),
            ("max_servers".into(), q.max_servers.into()),
            (
                "max_active_requests_per_client".into(),
                q.max_active_requests_per_client.into(),
            ),
            (
                "max_response_buffer_size".into(),
                q.max_response_buffer_size.into(),
            ),
            ("max_nodes".into(), q.max_nodes.into()),
        ])
    }
    BTreeMap::from([
        ("STATE".into(), pubsub(qos::STATE)),
        ("COMMAND".into(), pubsub(qos::COMMAND)),
        ("TELEMETRY".into(), pubsub(qos::TELEMETRY)),
        ("TRACE".into(), pubsub(qos::TRACE)),
        ("EVENT".into(), event(qos::EVENT)),
        ("OPERATOR".into(), request_response(qos::OPERATOR)),
        ("OPERATOR_EVENT".into(), event(qos::OPERATOR_EVENT)),
    ])
}

#[test]
fn the_python_qos_is_the_rust_qos() {
    // iceoryx2 refuses a peer that asks for fewer slots than a service has only because
    // the package checks exactly; both sides must ask for the same numbers.
    let Some(py) = print_layouts::<BTreeMap<String, BTreeMap<String, Value>>>(&["--qos"]) else {
        return;
    };
    assert_eq!(py, rust_qos());
}

#[test]
fn the_python_driver_and_monitor_keep_the_rust_semantics() {
    // The watchdog, the answer judgement, seq and session rules and the connect errors,
    // against a stand-in daemon in the script's own process (tests/python/).
    let Some(python) = python_with_package() else {
        return;
    };
    let ns = Namespace::new("pysemantics");
    let out = Command::new(&python)
        .arg(python::script("test_driver_semantics.py"))
        .env("BALANCE_TEST_PREFIX", &ns.prefix)
        .current_dir(&ns.dir)
        .output()
        .expect("python runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("\nOK"), "{stderr}");
}

#[test]
fn the_python_monitor_gets_the_daemons_verdicts_on_its_own_channel() {
    // tests/python/test_monitor_daemon.py: arm and disarm from a Python Monitor, with and
    // without a telemetry feed slot, against a real daemon (armed at start, no driver); then
    // examples/monitor.py --request.
    let Some(python) = python_with_package() else {
        return;
    };
    let ns = Namespace::new("pymonitor");
    let _alone = one_daemon_at_a_time();
    let report = ns.path("report.json");
    let report_arg = report.display().to_string();
    let mut daemon = ns.spawn_daemon(
        &ns.daemon_config("hsmc", EVENT_LOOP),
        &["--report-json", &report_arg],
    );
    {
        // Up and serving operators; this monitor's feed slot goes with it, before the script
        // counts on all eight.
        let mut monitor = ns.monitor();
        assert!(
            monitor.status(balance_tests::PATIENCE).unwrap().is_some(),
            "the daemon is not up: {}",
            ns.read("daemon.err")
        );
    }
    let out = Command::new(&python)
        .arg(python::script("test_monitor_daemon.py"))
        .env("BALANCE_TEST_ROBOT", &ns.robot)
        .env("BALANCE_TEST_PREFIX", &ns.prefix)
        .current_dir(&ns.dir)
        .output()
        .expect("python runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && stderr.contains("\nOK"),
        "{stderr}\ndaemon: {}",
        ns.read("daemon.err")
    );
    // The example's --request prints the verdict with the mode after it, and exits 0 for an
    // accepted request, 3 for a refused one (a bring-up without a driver's samples).
    for (request, code, said) in [
        ("disarm", 0, "Accepted; mode now Disarmed"),
        ("bringup-left", 3, "BringUpNeedsSamples; mode now Disarmed"),
        ("arm", 0, "Accepted; mode now Armed"),
    ] {
        let out = Command::new(&python)
            .arg(workspace().join("client-lib/python/examples/monitor.py"))
            .args(["--robot-name", &ns.robot, "--ipc-prefix", &ns.prefix])
            .args(["--request", request])
            .current_dir(&ns.dir)
            .output()
            .expect("the example runs");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            out.status.code(),
            Some(code),
            "{request}: {stdout}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            stdout.starts_with(&format!("{request} (daemon seq ")) && stdout.contains(said),
            "{request}: {stdout}"
        );
    }
    ns.terminate_daemon(&mut daemon, "daemon");
    // The daemon logged the script's requests under its own numbers, and answered every
    // request it received: the Rust monitor's status, the script's statuses and requests and
    // the example's.
    let log = ns.read("daemon.err");
    for line in [
        "request Disarm (seq ",
        "request Arm (seq ",
        "request BringUpLeft (seq ",
    ] {
        assert!(log.contains(line), "no {line:?} in the daemon's log: {log}");
    }
    let lifecycle = balanced::stats::ExitReport::read_json(&report)
        .unwrap_or_else(|e| panic!("{}: {e}", report.display()))
        .counters;
    assert!(lifecycle.requests_received >= 9, "{lifecycle:?}");
    assert_eq!(
        (lifecycle.requests_answered, lifecycle.requests_unanswered),
        (lifecycle.requests_received, 0),
        "{lifecycle:?}"
    );
}

fn column(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|c| c == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
}

fn float(text: &str) -> f64 {
    text.parse()
        .unwrap_or_else(|_| panic!("{text:?} is not a number"))
}

fn replay_matches_the_simulator(controller: &str) {
    let Some(python) = python_with_package() else {
        return;
    };
    let ns = Namespace::new(&format!("pyreplay-{controller}"));
    let trajectory = ns.simulated_trajectory(controller);
    let _alone = one_daemon_at_a_time();
    let config = ns.daemon_config(controller, LOCKSTEP_LOOP);
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let answered = ns.path("answered.csv");
    let replay = Command::new(&python)
        .args(["-m", "balance_client.replay", "--robot-name", &ns.robot])
        .args(["--ipc-prefix", &ns.prefix])
        .arg("--trajectory")
        .arg(&trajectory)
        .arg("--out")
        .arg(&answered)
        .current_dir(&ns.dir)
        .output()
        .expect("the replay runs");
    ns.terminate_daemon(&mut daemon, "daemon");
    assert!(
        replay.status.success(),
        "replay: {}\ndaemon: {}",
        String::from_utf8_lossy(&replay.stderr),
        ns.read("daemon.err")
    );

    let (sim_header, sim_rows) = read_csv(&trajectory);
    let (header, rows) = read_csv(&answered);
    assert_eq!(header, ["t", "i_l", "i_r"]);
    assert_eq!(sim_rows.len(), 20_000, "20 s at 1 kHz");
    assert_eq!(rows.len(), sim_rows.len(), "one answer per row");
    let sim_columns = ["t", "i_l", "i_r"].map(|c| column(&sim_header, c));
    for (k, (row, sim)) in rows.iter().zip(&sim_rows).enumerate() {
        for (i, &sim_column) in sim_columns.iter().enumerate() {
            let (got, want) = (float(&row[i]), float(&sim[sim_column]));
            assert_eq!(
                got.to_bits(),
                want.to_bits(),
                "{controller}: row {k}, {}: the daemon answered {got:?} to the replay, \
                 balance-sim computed {want:?}",
                header[i]
            );
        }
    }
}

#[test]
fn the_python_replay_reproduces_balance_sim_bit_for_bit_ahsmc() {
    replay_matches_the_simulator("ahsmc");
}

#[test]
fn the_python_replay_reproduces_balance_sim_bit_for_bit_hsmc() {
    replay_matches_the_simulator("hsmc");
}

#[test]
fn the_python_replay_reproduces_balance_sim_bit_for_bit_lqr() {
    replay_matches_the_simulator("lqr");
}

#[test]
fn the_python_replay_refuses_a_bad_trajectory_naming_file_and_line() {
    let Some(python) = python_with_package() else {
        return;
    };
    let ns = Namespace::new("pyreplay-bad");
    let bad = ns.path("bad.csv");
    std::fs::write(
        &bad,
        "t,x,x_dot,theta,theta_dot,psi,psi_dot\n0,0,0,0,0,0,0\n0.0010000004,0,0,0,0,0,0\n",
    )
    .unwrap();
    let out = Command::new(&python)
        .args(["-m", "balance_client.replay", "--robot-name", &ns.robot])
        .args(["--ipc-prefix", &ns.prefix, "--out"])
        .arg(ns.path("out.csv"))
        .arg("--trajectory")
        .arg(&bad)
        .output()
        .expect("the replay runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&format!("{}:3", bad.display())),
        "names file and line: {stderr}"
    );
    assert!(stderr.contains("0.0010000004"), "names the value: {stderr}");
    assert!(!stderr.contains("Traceback"), "{stderr}");
}

/// The example's per-wheel signs and gearing for the test: every sign the opposite of the
/// shipped CONFIG and a gearbox, so a conversion that ignored any of them shows.
const EXAMPLE_CONFIG: &str = "\
counts_per_rev = 2048
gear_ratio = 12.5
left_encoder_sign = -1
left_current_sign = -1
right_encoder_sign = 1
right_current_sign = 1
imu_pitch_sign = -1
";

/// One cycle of the example's `--log`.
struct Cycle {
    state: [f64; 6],
    source: String,
    mode: i64,
    fault: i64,
    command: [f64; 2],
    motor: [f64; 2],
}

fn read_example_log(path: &Path) -> Vec<Cycle> {
    let (header, rows) = read_csv(path);
    let at = |name: &str| column(&header, name);
    let state = ["x", "x_dot", "theta", "theta_dot", "psi", "psi_dot"].map(at);
    let (source, mode, fault) = (at("source"), at("mode"), at("fault"));
    let (i_l, i_r, motor_l, motor_r) = (at("i_l"), at("i_r"), at("motor_l"), at("motor_r"));
    rows.iter()
        .map(|r| Cycle {
            state: state.map(|i| float(&r[i])),
            source: r[source].clone(),
            mode: r[mode].parse().unwrap(),
            fault: r[fault].parse().unwrap(),
            command: [float(&r[i_l]), float(&r[i_r])],
            motor: [float(&r[motor_l]), float(&r[motor_r])],
        })
        .collect()
}

/// `p50 X us, p99 Y us` out of a driver's summary line containing `marker`.
fn round_trip_us(stdout: &str, marker: &str) -> (f64, f64) {
    let line = stdout
        .lines()
        .find(|l| l.contains(marker))
        .unwrap_or_else(|| panic!("no {marker:?} line in {stdout}"));
    let after = |key: &str| -> f64 {
        let rest = &line[line.find(key).unwrap_or_else(|| panic!("{line}")) + key.len()..];
        float(rest.split_whitespace().next().unwrap())
    };
    (after("p50 "), after("p99 "))
}

#[test]
fn the_python_example_drives_a_balancing_daemon_with_its_signs_and_gearing() {
    let Some(python) = python_with_package() else {
        return;
    };
    let ns = Namespace::new("pyexample");
    let trajectory = ns.simulated_trajectory("hsmc");
    let example_config = ns.path("driver.toml");
    std::fs::write(&example_config, EXAMPLE_CONFIG).unwrap();
    let log = ns.path("cycles.csv");
    let _alone = one_daemon_at_a_time();
    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let out = motor_driver_example(&python)
        .args(["--robot-name", &ns.robot, "--ipc-prefix", &ns.prefix])
        .args(["--seconds", "3", "--stand-in", "trajectory", "--trajectory"])
        .arg(&trajectory)
        .arg("--config")
        .arg(&example_config)
        .arg("--log")
        .arg(&log)
        // SCHED_FIFO below the daemon's 10: the loop must not be starved by the tests' builds,
        // nor starve the daemon it drives.
        .args(["--rt-priority", "5"])
        .current_dir(&ns.dir)
        .output()
        .expect("the example runs");
    ns.terminate_daemon(&mut daemon, "daemon");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "example: {stdout}{}\ndaemon: {}",
        String::from_utf8_lossy(&out.stderr),
        ns.read("daemon.err")
    );

    let cycles = read_example_log(&log);
    assert_eq!(cycles.len(), 3000, "3 s at 1 kHz");
    // What the motors got is the daemon's current through the configured signs, exactly, and
    // zero whenever the watchdog refused the command.
    for (k, c) in cycles.iter().enumerate() {
        if c.source != "FRESH" {
            assert_eq!(
                c.command,
                [0.0, 0.0],
                "cycle {k}: {} applies zero",
                c.source
            );
        }
        assert_eq!(c.motor, [-c.command[0], c.command[1]], "cycle {k}");
    }
    // The state the daemon got is the trajectory's, through the stand-in's raw counts and the
    // example's conversion: the pitch exactly (two sign flips), x and psi to one encoder count.
    let (header, rows) = read_csv(&trajectory);
    let truth = ["x", "x_dot", "theta", "theta_dot", "psi", "psi_dot"].map(|n| column(&header, n));
    let (r, d) = (0.1, 0.19);
    let metres_per_count = r * 2.0 * std::f64::consts::PI / (2048.0 * 12.5);
    for (k, (c, row)) in cycles.iter().zip(&rows).enumerate() {
        let want = truth.map(|i| float(&row[i]));
        assert_eq!(c.state[2].to_bits(), want[2].to_bits(), "cycle {k}: pitch");
        assert_eq!(
            c.state[3].to_bits(),
            want[3].to_bits(),
            "cycle {k}: pitch rate"
        );
        assert!(
            (c.state[0] - want[0]).abs() <= metres_per_count,
            "cycle {k}: x"
        );
        assert!(
            (c.state[4] - want[4]).abs() <= 2.0 * metres_per_count / d,
            "cycle {k}: psi"
        );
        for (i, name) in [(1, "x_dot"), (5, "psi_dot")] {
            assert!(
                (c.state[i] - want[i]).abs() <= 1e-9 * (1.0 + want[i].abs()),
                "cycle {k}: {name} {} against {}",
                c.state[i],
                want[i]
            );
        }
    }
    // The daemon balanced on those samples for the whole run: no fault in any command it
    // sent, and it was still balancing when the example stopped.
    let faults: Vec<i64> = cycles.iter().map(|c| c.fault).filter(|&f| f > 0).collect();
    assert!(
        faults.is_empty(),
        "fault codes {faults:?}: {}",
        ns.read("daemon.err")
    );
    let last = cycles.last().unwrap();
    assert_eq!(
        (last.source.as_str(), last.mode),
        ("FRESH", i64::from(Mode::Balancing.code())),
        "daemon: {}",
        ns.read("daemon.err")
    );
    let fresh_balancing = cycles
        .iter()
        .filter(|c| c.source == "FRESH" && c.mode == i64::from(Mode::Balancing.code()))
        .count();
    assert!(
        fresh_balancing >= 2000,
        "only {fresh_balancing} of 3000 cycles applied a balancing command: {stdout}"
    );

    // The same round trip of the Rust Driver, for comparison (balance-plant's realtime mode
    // measures publish -> answer arrived the same way), against a daemon set up alike.
    let rust_ns = Namespace::new("pyexample-rust");
    let rust = rust_ns.run_with_plant(
        &rust_ns.daemon_config("hsmc", EVENT_LOOP),
        "paper-nominal.toml",
        "realtime",
        &["--duration", "3", "--rt-priority", "5"],
    );
    let (py_p50, py_p99) = round_trip_us(&stdout, "state published -> its answer received");
    let (rust_p50, rust_p99) = round_trip_us(&rust.stdout, "state published -> command arrived");
    println!(
        "timing: python driver (examples/motor_driver.py, 1 kHz, SCHED_FIFO 5) publish -> \
         answer received: p50 {py_p50:.1} us, p99 {py_p99:.1} us ({})",
        balance_tests::BUILD
    );
    println!(
        "timing: rust driver (balance-plant --mode realtime, 1 kHz, SCHED_FIFO 5) publish -> \
         answer received: p50 {rust_p50:.1} us, p99 {rust_p99:.1} us ({})",
        balance_tests::BUILD
    );
}

/// The Python example's exit code for a run the daemon answered but never drove (its
/// `--help`), the same as the Rust example's.
const EXIT_NEVER_BALANCED: i32 = 4;

/// The Python example driver, as the workspace ships it.
const MOTOR_DRIVER_EXAMPLE: &str = "client-lib/python/examples/motor_driver.py";

/// `python` running the example driver; the caller adds its arguments.
fn motor_driver_example(python: &Path) -> Command {
    let mut cmd = Command::new(python);
    cmd.arg(workspace().join(MOTOR_DRIVER_EXAMPLE));
    cmd
}

fn run_example_for_a_second(python: &Path, ns: &Namespace) -> Output {
    motor_driver_example(python)
        .args(["--robot-name", &ns.robot, "--ipc-prefix", &ns.prefix])
        .args(["--seconds", "1"])
        .current_dir(&ns.dir)
        .output()
        .expect("the example runs")
}

#[test]
fn the_python_example_run_again_names_the_daemons_mode_and_the_arm_command() {
    let Some(python) = python_with_package() else {
        return;
    };
    let ns = Namespace::new("pyexample-again");
    let help = motor_driver_example(&python)
        .arg("--help")
        .output()
        .expect("the example runs");
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(
        help.contains(&format!(
            "  {EXIT_NEVER_BALANCED}    the daemon answered but never balanced"
        )),
        "documented beside the other exit codes: {help}"
    );
    let _alone = one_daemon_at_a_time();
    ns.assert_example_runs_again_after_arm(
        EXIT_NEVER_BALANCED,
        || run_example_for_a_second(&python, &ns),
        |_| {},
        |second| assert!(!second.contains(" 0 fresh"), "it was answered: {second}"),
    );
}

#[test]
fn the_python_example_says_never_balanced_in_the_rust_words() {
    // The two examples print one line for the same case: the Python example's
    // `never_balanced` against `balance_client::discovery::never_balanced`, for every mode
    // and fault code and one code of each that this build does not know.
    let Some(python) = python_with_package() else {
        return;
    };
    let mut modes: Vec<u32> = Mode::ALL.iter().map(|m| m.code()).collect();
    modes.push(77);
    let mut faults: Vec<u32> = FaultCode::ALL.iter().map(|f| f.code()).collect();
    faults.push(99);
    let settings = [
        balance_client::IpcSettings::default(),
        balance_client::IpcSettings {
            root_path: Some("/run/balanced/iceoryx2".into()),
            prefix: "t9_".into(),
        },
    ];
    let script = "\
import importlib.util, json, sys
spec = importlib.util.spec_from_file_location('example', sys.argv[1])
example = importlib.util.module_from_spec(spec)
spec.loader.exec_module(example)
for case in json.loads(sys.argv[2]):
    print(example.never_balanced(*case))
";
    let mut cases = Vec::new();
    let mut expected = Vec::new();
    for ipc in &settings {
        for &mode in &modes {
            for &fault in &faults {
                let mut last =
                    balance_client::CurrentCommand::zero(Mode::Disarmed, FaultCode::None);
                last.mode = mode;
                last.fault = fault;
                let root = ipc.root_path.as_ref().map(|r| r.display().to_string());
                cases.push(serde_json::json!([
                    "wheelie", ipc.prefix, root, mode, fault, 1234
                ]));
                expected.push(balance_client::discovery::never_balanced(
                    "wheelie", ipc, &last, 1234,
                ));
            }
        }
    }
    let out = Command::new(&python)
        .args(["-c", script])
        .arg(workspace().join(MOTOR_DRIVER_EXAMPLE))
        .arg(Value::from(cases).to_string())
        .output()
        .expect("python runs");
    assert_success(&out);
    let got: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(str::to_owned)
        .collect();
    assert_eq!(got.len(), expected.len());
    for (got, expected) in got.iter().zip(&expected) {
        assert_eq!(got, expected);
    }
}
