//! The operator always gets through, and every request is answered or counted: a real daemon
//! balancing a real plant, with a second process of the same user (`balance-test-peer`)
//! holding every shared slot it can, or flooding the daemon with requests, while `balancectl`
//! works as the operator would.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use balance_tests::{
    assert_success, binary, read_csv, text, Namespace, Reaped, EVENT_LOOP, PATIENCE,
};
use serde_json::Value;

/// A daemon (auto_arm, `--report-json`) and a realtime plant for `seconds`, balancing.
struct Robot {
    daemon: Reaped,
    plant: Reaped,
    /// The status requests it took to see the robot balance.
    statuses: u64,
}

fn balancing_robot(ns: &Namespace, seconds: u32) -> Robot {
    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    let report = ns.path("report.json").display().to_string();
    let daemon = ns.spawn_daemon(&config, &["--report-json", &report]);
    let plant = ns.spawn_realtime_plant(seconds);
    let deadline = Instant::now() + PATIENCE;
    let mut statuses = 0;
    loop {
        statuses += 1;
        if ns.status_json().is_some_and(|v| v["mode"] == "balancing") {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "never balancing: {}\n{}",
            ns.read("daemon.err"),
            ns.read("plant.err")
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    Robot {
        daemon,
        plant,
        statuses,
    }
}

fn peer(ns: &Namespace, args: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_balance-test-peer"));
    cmd.args(args)
        .args([ns.robot.as_str(), ns.prefix.as_str()])
        .stdin(Stdio::null())
        .stderr(Stdio::inherit());
    cmd
}

/// The plant's log says the robot stayed up: |theta| below the fall angle on every row.
#[track_caller]
fn assert_stayed_up(ns: &Namespace) {
    let (header, rows) = read_csv(&ns.path("plant.csv"));
    let theta = header.iter().position(|h| h == "theta").unwrap();
    let max = rows
        .iter()
        .map(|r| r[theta].parse::<f64>().unwrap().abs())
        .fold(0.0, f64::max);
    assert!(!rows.is_empty());
    assert!(max < 0.5, "the robot fell: max |theta| {max}");
}

#[test]
fn the_operator_gets_through_beside_idle_clients_holding_every_shared_slot() {
    let ns = Namespace::one_at_a_time("idle-peers");
    let mut robot = balancing_robot(&ns, 60);
    let mut idle = Reaped(
        peer(&ns, &["idle"])
            .stdout(Stdio::piped())
            .spawn()
            .expect("the peer starts"),
    );
    let mut ready = String::new();
    BufReader::new(idle.stdout.take().unwrap())
        .read_line(&mut ready)
        .unwrap();
    println!("peer {ready}");
    assert!(
        ready.starts_with(
            "ready: 8 telemetry subscribers, 20 operator channels, 16 knock \
             notifiers, 3 trace viewers"
        ),
        "the peer holds every slot: {ready}"
    );

    // Status: on the operator's own channel, with the knock's slots all taken (the daemon's
    // own scan finds the channel).
    let v = ns.status_json().expect("status answers");
    assert_eq!(v["mode"], "balancing", "{v:#}");

    // watch cannot get the telemetry feed, says who holds it, and shows the robot anyway.
    let out = ns.balancectl(&["watch", "--count", "2", "--interval-ms", "50"]);
    assert_success(&out);
    let err = text(&out.stderr);
    assert!(
        err.contains(&format!("held by pid {} (8)", idle.id())),
        "names the holder: {err}"
    );
    assert_eq!(text(&out.stdout).lines().count(), 2);

    // The requests an operator needs most, each with its verdict and the mode it led to (an
    // armed robot that is still upright may be balancing again by the time of the answer).
    for (request, effects) in [
        ("disarm", &["balancing -> disarmed"][..]),
        ("arm", &["disarmed -> armed", "disarmed -> balancing"][..]),
    ] {
        let out = ns.balancectl(&[request]);
        assert!(
            out.status.success(),
            "{request}: {}\n{}",
            text(&out.stderr),
            ns.read("daemon.err")
        );
        let said = text(&out.stdout);
        assert!(
            effects.iter().any(|e| said.contains(e)),
            "{request}: {said}"
        );
    }
    // reset: accepted while armed, refused while balancing: a verdict either way.
    let out = ns.balancectl(&["reset"]);
    let said = text(&out.stdout) + &text(&out.stderr);
    assert!(
        (out.status.code() == Some(0) && said.contains("accepted"))
            || (out.status.code() == Some(3) && said.contains("nothing to reset")),
        "reset: {said}"
    );

    // A live viewer is refused by the trace service's full slots, and told who holds them.
    let out = Command::new(binary("balance-foxglove"))
        .args([
            "--robot-name",
            &ns.robot,
            "--ipc-prefix",
            &ns.prefix,
            "--listen",
            "127.0.0.1:0",
        ])
        .stdin(Stdio::null())
        .output()
        .expect("balance-foxglove runs");
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(
        err.contains(&format!("held by pid {} (3)", idle.id())),
        "names the holder: {err}"
    );

    drop(idle);
    let _ = robot.plant.kill();
    ns.terminate_daemon(&mut robot.daemon, "daemon");
}

#[test]
fn a_flood_is_answered_or_refused_at_its_sender_and_starves_no_other_operator() {
    let ns = Namespace::one_at_a_time("flood");
    let mut robot = balancing_robot(&ns, 8);
    let flood = peer(&ns, &["flood"])
        .arg("3")
        .stdout(Stdio::piped())
        .spawn()
        .expect("the flood starts");
    // Another operator meanwhile: every status answered, the robot balancing throughout.
    let started = Instant::now();
    let mut statuses = 0u64;
    while started.elapsed() < Duration::from_secs(2) {
        let asked = Instant::now();
        let v = ns.status_json().expect("status answers during the flood");
        statuses += 1;
        assert_eq!(v["mode"], "balancing", "{v:#}");
        println!(
            "measured: a status during the flood took {:.1} ms",
            asked.elapsed().as_secs_f64() * 1e3
        );
    }
    let out = flood.wait_with_output().expect("the flood ends");
    assert!(out.status.success());
    let counts: Value = serde_json::from_slice(&out.stdout).expect("the flood's counts");
    println!("measured: flood {counts}, other operator's statuses {statuses}");
    let n = |key: &str| counts[key].as_u64().unwrap();
    assert!(n("sent") > 10, "a flood: {counts}");
    assert_eq!(n("tried"), n("sent") + n("refused"));
    assert_eq!(n("sent"), n("answered") + n("unanswered"), "{counts}");

    let _ = robot.plant.wait();
    ns.terminate_daemon(&mut robot.daemon, "daemon");
    assert_stayed_up(&ns);

    // The daemon counted exactly what was sent to it, and answered all it received but what
    // nobody waited for any more.
    let report: Value =
        serde_json::from_str(&ns.read("report.json")).expect("the exit report's JSON");
    let l = &report["counters"];
    let d = |key: &str| l[key].as_u64().unwrap();
    let received = n("sent") + statuses + robot.statuses;
    assert_eq!(d("requests_received"), received, "{l:#}");
    assert_eq!(
        d("requests_answered") + d("requests_unanswered"),
        received,
        "{l:#}"
    );
    assert!(d("requests_unanswered") <= n("unanswered"), "{l:#}");
    // Every transition and verdict reached the log.
    assert_eq!(d("transitions_lost"), 0, "{l:#}");
    assert_eq!(d("verdicts_lost"), 0, "{l:#}");
    let log = ns.read("daemon.err");
    let indices: Vec<u64> = log
        .lines()
        .filter_map(|l| l.split("] #").nth(1))
        .filter_map(|rest| rest.split(' ').next()?.parse().ok())
        .collect();
    assert!(indices.windows(2).all(|w| w[1] == w[0] + 1), "{indices:?}");
}

#[test]
fn setpoints_from_another_process_are_shaped_or_refused_and_the_robot_stays_up() {
    let ns = Namespace::one_at_a_time("far-setpoints");
    let mut robot = balancing_robot(&ns, 12);
    // The setpoints that once made the robot fall or latch a fault, sent as an operator
    // would: each is accepted and followed as a limited motion, or refused with its limit.
    for x_or_psi in [
        ["--x", "step:0:100:0"],
        ["--x", "hold:100"],
        ["--psi", "hold:1e300"],
        ["--psi", "step:0:1e300:0"],
        ["--psi", "hold:1e7"],
        ["--x", "sine:0:5e-324:1e308:0"],
        ["--x", "hold:0.5"],
    ] {
        let mut args = vec!["setpoint", "--fault-window-ms", "300"];
        args.extend(x_or_psi);
        let out = ns.balancectl(&args);
        let said = text(&out.stdout) + &text(&out.stderr);
        println!(
            "measured: {}: exit {:?}: {}",
            x_or_psi.join(" "),
            out.status.code(),
            said.trim()
        );
        assert!(
            matches!(out.status.code(), Some(0) | Some(3)),
            "{x_or_psi:?}: accepted and followed, or refused; never a fault: {said}"
        );
        // A stop here names its cause in the daemon's log: a setpoint's, or a starved
        // daemon's (`SafeStop(DaemonStall)` beside higher-priority real-time work).
        let mode = ns.status_json().map(|v| v["mode"].clone());
        assert_eq!(
            mode,
            Some(Value::from("balancing")),
            "after {x_or_psi:?}; the daemon's log:\n{}",
            ns.read("daemon.err")
        );
    }
    let _ = robot.plant.wait();
    ns.terminate_daemon(&mut robot.daemon, "daemon");
    assert_stayed_up(&ns);
    assert!(
        !ns.read("daemon.err").contains("-> Fault("),
        "{}",
        ns.read("daemon.err")
    );
}
