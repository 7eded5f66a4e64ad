//! The fleet over zenoh, end to end: real daemons balancing real plants, a `balance-zenoh`
//! bridge each, the desk's router, `balancectl fleet`, and an independent subscriber in
//! another language (PyPI's eclipse-zenoh, tests/python/fleet_subscriber.py). Only 127.0.0.1
//! endpoints, multicast scouting off everywhere.

use std::process::Command;
use std::sync::mpsc::Receiver;
use std::time::Duration;

use balance_tests::fleet::{free_port, robot, router, spawn_json, tcp, wait_for};
use balance_tests::python::{python, script};
use balance_tests::{binary, one_at_a_time, precondition, sigkill, Namespace};
use serde_json::Value;

/// Whether the host has what the Python subscriber needs (see `precondition`).
fn has_the_subscribers_python() -> bool {
    balance_tests::python::or_skip(python(), "eclipse-zenoh").is_some()
}

/// The first `balancectl fleet --follow` line of `lines`, within `within`, whose robots
/// (none if it lists none) satisfy `want`; the panic shows the last line seen and `what`.
#[track_caller]
fn wait_for_listing(
    lines: &Receiver<Value>,
    within: Duration,
    what: &str,
    want: impl Fn(&[Value]) -> bool,
) -> Value {
    wait_for(lines, within, what, |l| {
        want(l["robots"].as_array().map_or(&[], Vec::as_slice))
    })
}

fn subscriber(connect: &str, seconds: u32, stall: Option<(u32, u32)>) -> Command {
    let python = python().unwrap_or_else(|e| panic!("{e}"));
    let mut cmd = Command::new(python);
    cmd.arg(script("fleet_subscriber.py")).args([
        "--connect",
        connect,
        "--seconds",
        &seconds.to_string(),
    ]);
    if let Some((after, length)) = stall {
        cmd.args([
            "--stall-after",
            &after.to_string(),
            "--stall-for",
            &length.to_string(),
        ]);
    }
    cmd
}

fn status(ns: &Namespace) -> Value {
    ns.status_json().unwrap_or(Value::Null)
}

/// The robot's entry in a subscriber summary line.
fn seen<'a>(line: &'a Value, robot: &str) -> &'a Value {
    &line["robots"][robot]
}

fn count(line: &Value, robot: &str, channel: &str) -> u64 {
    seen(line, robot)[channel].as_u64().unwrap_or(0)
}

/// Transition indices a subscriber saw, in order, with none missing between the first and
/// the last: what "none lost" means to a reader.
#[track_caller]
fn assert_contiguous(line: &Value, robot: &str) {
    let indices: Vec<u64> = seen(line, robot)["transition_indices"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_u64).collect())
        .unwrap_or_default();
    assert!(!indices.is_empty(), "{robot}: no transition seen: {line}");
    assert!(
        indices.windows(2).all(|w| w[1] == w[0] + 1),
        "{robot}: transitions with a gap: {indices:?}"
    );
}

#[test]
fn two_robots_reach_a_python_subscriber_and_a_killed_one_is_shown_gone() {
    let _serial = one_at_a_time();
    if !has_the_subscribers_python() {
        return;
    }
    let (a, b) = (Namespace::new("fleet-a"), Namespace::new("fleet-b"));
    let port = free_port();
    let _router = router(&a, port);
    let desk = tcp(port);
    let (_py, py_lines) = spawn_json(subscriber(&desk, 90, None));
    // Its first summary comes a second after it subscribed: the robots start after that, so
    // their first transitions (published once) find its subscriptions at the router.
    wait_for(
        &py_lines,
        Duration::from_secs(40),
        "the subscriber's first summary",
        |l| l["event"] == "summary",
    );
    let (_fleet, fleet_lines) = spawn_json({
        let mut cmd = Command::new(binary("balancectl"));
        cmd.args(["fleet", "--connect", &desk, "--json", "--follow"]);
        cmd
    });
    let mut ra = robot(&a, &["--connect", &desk], 80);
    let mut rb = robot(&b, &["--connect", &desk], 80);

    // Both robots' telemetry, state and transitions reach the other language, with
    // attachments that decode and transitions in order.
    let both = wait_for(
        &py_lines,
        Duration::from_secs(40),
        "both robots seen",
        |l| {
            [&a.robot, &b.robot].iter().all(|r| {
                seen(l, r)["mode"] == "balancing"
                    && count(l, r, "state") >= 50
                    && count(l, r, "telemetry") >= 5
                    && count(l, r, "transitions") >= 1
            })
        },
    );
    for r in [&a.robot, &b.robot] {
        assert_eq!(seen(&both, r)["bad_attachments"], 0, "{r}: {both}");
        assert_eq!(seen(&both, r)["alive"], true, "{r}: {both}");
        assert_contiguous(&both, r);
    }
    let listed = wait_for_listing(
        &fleet_lines,
        Duration::from_secs(20),
        "fleet lists both",
        |robots| {
            [&a.robot, &b.robot].iter().all(|name| {
                robots
                    .iter()
                    .any(|r| r["robot"] == **name && r["alive"] == true && r["mode"] == "balancing")
            })
        },
    );
    eprintln!("balancectl fleet: {listed}");

    // Killing robot b (its bridge holds the token) ends its liveliness; the listing keeps it
    // as gone, and a keeps going.
    let killed = sigkill(&mut rb.bridge.0);
    sigkill(&mut rb.plant.0);
    sigkill(&mut rb.daemon.0);
    wait_for(&py_lines, Duration::from_secs(10), "b's token ends", |l| {
        l["event"] == "liveliness" && l["robot"] == b.robot.as_str() && l["alive"] == false
    });
    eprintln!(
        "b's liveliness ended within {:.0} ms of SIGKILL",
        killed.elapsed().as_secs_f64() * 1e3
    );
    let shown = wait_for_listing(
        &fleet_lines,
        Duration::from_secs(10),
        "fleet shows b gone",
        |robots| {
            let entry = |name: &str| robots.iter().find(|r| r["robot"] == name);
            entry(&b.robot).is_some_and(|r| r["alive"] == false)
                && entry(&a.robot).is_some_and(|r| r["alive"] == true)
        },
    );
    eprintln!("balancectl fleet after the kill: {shown}");
    let later = wait_for(&py_lines, Duration::from_secs(10), "a still flows", |l| {
        l["event"] == "summary" && count(l, &a.robot, "state") > count(&both, &a.robot, "state")
    });
    assert_contiguous(&later, &a.robot);
    // The one-shot table names the gone robot too when it saw it go; here it only sees a.
    let table = Command::new(binary("balancectl"))
        .args(["fleet", "--connect", &desk])
        .output()
        .expect("balancectl fleet runs");
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(table.status.success(), "{text}");
    assert!(text.contains(&a.robot) && text.contains("alive"), "{text}");
    sigkill(&mut ra.bridge.0);
}

#[test]
fn a_subscriber_that_stops_reading_for_10_s_slows_nothing_and_recovers() {
    let _serial = one_at_a_time();
    if !has_the_subscribers_python() {
        return;
    }
    let ns = Namespace::new("fleet-stall");
    let port = free_port();
    // The subscriber connects to the bridge itself, so the bridge's own link is the one that
    // backs up; 1000 Hz state makes 10 s of it more than the socket buffers hold.
    let mut r = robot(&ns, &["--listen", &tcp(port), "--state-hz", "1000"], 60);
    let (_py, lines) = spawn_json(subscriber(&tcp(port), 40, Some((4, 10))));
    let flowing = wait_for(&lines, Duration::from_secs(30), "state flows", |l| {
        seen(l, &ns.robot)["mode"] == "balancing" && count(l, &ns.robot, "state") > 500
    });
    let before = status(&ns);
    assert_eq!(before["mode"], "balancing", "{before}");
    let stall = wait_for(&lines, Duration::from_secs(30), "the stall ends", |l| {
        l["stalled"]["to"].is_number()
    });
    let during = status(&ns);
    // Fresh state again: a sample younger than 200 ms within 15 s of the stall's end (the
    // backlog the kernel buffered arrives first).
    let fresh = wait_for(&lines, Duration::from_secs(15), "fresh state", |l| {
        seen(l, &ns.robot)["min_state_age_ms_last_s"]
            .as_f64()
            .is_some_and(|age| age < 200.0)
            && l["stalled"]["to"].is_number()
    });
    let after = status(&ns);
    let report = &seen(&fresh, &ns.robot)["bridge"];
    eprintln!(
        "stall {} -> {} s; bridge: {report}",
        stall["stalled"]["from"], stall["stalled"]["to"]
    );
    for (when, s) in [("before", &before), ("during", &during), ("after", &after)] {
        eprintln!(
            "daemon {when}: mode {} deadline_misses {} end_to_end p99 {} ns",
            s["mode"], s["counters"]["deadline_misses"], s["latency_ns"]["end_to_end"]["p99"]
        );
    }
    // The robot balanced through it: the daemon never waited for the network.
    for s in [&during, &after] {
        assert_eq!(s["mode"], "balancing", "{s}");
        assert_eq!(s["fault"], "none", "{s}");
    }
    // Every item the bridge queued is accounted for: published, dropped (counted), or queued.
    let queue = &report["queue"];
    let published = report["telemetry"]["published"].as_u64().unwrap()
        + report["state"]["published"].as_u64().unwrap();
    assert_eq!(report["publish_errors"], 0, "{report}");
    assert_eq!(
        queue["pushed"].as_u64().unwrap(),
        published + queue["dropped"].as_u64().unwrap() + queue["queued"].as_u64().unwrap(),
        "{report}"
    );
    assert!(count(&fresh, &ns.robot, "state") > count(&flowing, &ns.robot, "state"));
    sigkill(&mut r.bridge.0);
}

/// The robot's real-time processes link no network stack: the fleet lives in its own
/// process, so a bug or a flood in zenoh (or tokio under it) cannot reach the control loop or
/// a motor driver. Checked on the binaries this build made, by their symbols: the workspace
/// builds zenoh, but only the fleet's binaries may contain it.
#[test]
fn the_daemon_and_the_drivers_link_no_network_stack() {
    let nm = Command::new("nm").arg("--version").output();
    if !precondition(nm.is_ok(), "nm (binutils), to read the binaries' symbols") {
        return;
    }
    let network = |name: &str| -> usize {
        let out = Command::new("nm")
            .arg("-C")
            .arg(binary(name))
            .output()
            .expect("nm runs");
        assert!(out.status.success(), "nm {name}");
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter(|l| {
                ["zenoh", "tokio", "tungstenite"]
                    .iter()
                    .any(|c| l.contains(&format!(" {c}::")) || l.contains(&format!("<{c}::")))
            })
            .count()
    };
    for name in ["balanced", "balancectl", "balance-plant", "balance-odrive"] {
        assert_eq!(network(name), 0, "{name} links zenoh, tokio or tungstenite");
    }
    // The check can fail: the bridge's symbols are found.
    assert!(network("balance-zenoh") > 0);
}
