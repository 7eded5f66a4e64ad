//! Seeing the robot: a run's MCAP recording and interval log read by independent readers, and
//! the live bridge serving every cycle to a WebSocket client. Real daemon, real plant, real
//! iceoryx2, and readers that are not ours (PyPI's `mcap` and `hdrhistogram`, a raw
//! WebSocket client speaking the Foxglove protocol).

use std::collections::BTreeMap;
use std::io::ErrorKind;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use balance_tests::foxglove_ws::{announced_port, connect, Socket};
use balance_tests::{assert_success, binary, python, read_csv, Namespace, Reaped, PATIENCE};
use serde_json::Value;

/// The per-cycle topics, as the issue pins them.
const PER_CYCLE: [&str; 5] = ["/state", "/command", "/reference", "/controller", "/timing"];

fn counts(v: &Value) -> BTreeMap<String, u64> {
    serde_json::from_value(v.clone()).unwrap_or_default()
}

#[test]
fn a_realtime_runs_mcap_and_hlog_open_in_independent_readers() {
    let Some(python) = python::or_skip(python::python(), "mcap and hdrhistogram") else {
        return;
    };
    let ns = Namespace::new("mcap");
    let config = ns.daemon_config("ahsmc", balance_tests::EVENT_LOOP);
    let hlog = ns.path("run.hlog");
    let hlog_arg = hlog.display().to_string();
    let run = ns.run_with_plant_recording(
        &config,
        "run.mcap",
        &["--hlog", &hlog_arg],
        "paper-nominal.toml",
        "realtime",
        &["--duration", "10", "--rt-priority", "5"],
    );
    let out = Command::new(python)
        .arg(python::script("read_run.py"))
        .arg(&run.record)
        .arg(&hlog)
        .output()
        .expect("python runs");
    assert_success(&out);
    let read: Value = serde_json::from_slice(&out.stdout).expect("the reader prints JSON");
    let report = &run.exit_report;
    let c = &report.counters;
    // Every cycle the daemon ran and did not lose in its own ring (`cycles`: the lost ones
    // are `ring_drops`, counted, not recorded) is one message on each per-cycle topic.
    let recorded = c.cycles;
    assert!(c.cycles >= 9_000, "10 s at 1 kHz: {}", run.report);
    let topic_counts = counts(&read["mcap"]["counts"]);
    for topic in PER_CYCLE {
        assert_eq!(
            topic_counts.get(topic).copied(),
            Some(recorded),
            "{topic}: one message per recorded cycle (cycles {}, ring_drops {})",
            c.cycles,
            c.ring_drops
        );
        let seqs: Vec<u64> = serde_json::from_value(read["mcap"]["seqs"][topic].clone()).unwrap();
        let state: Vec<u64> =
            serde_json::from_value(read["mcap"]["seqs"]["/state"].clone()).unwrap();
        assert_eq!(
            seqs, state,
            "{topic} carries the same cycles as /state, in order"
        );
        assert!(
            seqs.windows(2).all(|w| w[0] < w[1]),
            "{topic}: one session, rising seq"
        );
    }
    assert_eq!(
        topic_counts.get("/mode").copied().unwrap_or(0),
        report.counters.transitions,
        "every transition is a /mode message"
    );
    assert!(
        report.counters.transitions >= 1,
        "at least the arm: {}",
        run.report
    );
    // The schemas Foxglove plots without set-up: JSON with a JSON schema, and foxglove.Log.
    let schemas = &read["mcap"]["schemas"];
    assert_eq!(
        schemas["/state"],
        serde_json::json!(["balanced.State", "jsonschema", "json"])
    );
    assert_eq!(schemas["/mode"][0], "foxglove.Log");
    assert_eq!(
        read["mcap"]["metadata"]["balanced.recording"]["cycles"],
        recorded.to_string(),
        "the file says what it holds"
    );
    assert!(
        read["mcap"]["chunks"].as_u64().unwrap() >= 2,
        "chunked: {}",
        read["mcap"]
    );
    assert_eq!(read["mcap"]["compression"], serde_json::json!(["zstd"]));

    // The interval log: one interval a second per stage while samples came, and the reader's
    // sum over them is every latency the daemon measured.
    let intervals = counts(&read["hlog"]["intervals"]);
    let totals = counts(&read["hlog"]["totals"]);
    assert!(
        intervals.get("end_to_end").copied().unwrap_or(0) >= 10,
        "ten intervals for a 10 s run: {intervals:?}"
    );
    assert_eq!(
        totals.get("end_to_end").copied(),
        Some(report.latency_ns["end_to_end"].samples),
        "the intervals add up to the daemon's own histogram"
    );
    println!(
        "mcap: {recorded} cycles, {} bytes ({:.0} B/cycle); hlog: {} end_to_end intervals",
        std::fs::metadata(&run.record).map(|m| m.len()).unwrap_or(0),
        std::fs::metadata(&run.record).map(|m| m.len()).unwrap_or(0) as f64 / recorded as f64,
        intervals["end_to_end"]
    );
}

/// Waits for the plant's run to end, which must succeed, and stops the daemon it ran against.
#[track_caller]
fn end_the_run(ns: &Namespace, plant: &mut Reaped, daemon: &mut Reaped) {
    let plant_exit = plant.0.wait().expect("the plant ends");
    assert!(plant_exit.success(), "plant: {}", ns.read("plant.err"));
    ns.terminate_daemon(&mut daemon.0, "daemon");
}

/// The bridge's announced port, from its first stderr line.
fn bridge_port(ns: &Namespace, bridge: &mut Reaped) -> u16 {
    announced_port(ns, "bridge.err", bridge)
}

/// Connects with the Foxglove subprotocol, waits for the channel advertisement and
/// subscribes to `topic`.
fn subscribe(port: u16, topic: &str) -> Socket {
    let mut socket = connect(port);
    loop {
        let message = socket.read().expect("the advertisement arrives");
        let tungstenite::Message::Text(text) = message else {
            continue;
        };
        let json: Value = serde_json::from_str(&text).unwrap();
        if json["op"] != "advertise" {
            continue;
        }
        let channels = json["channels"].as_array().unwrap();
        let topics: Vec<&str> = channels
            .iter()
            .filter_map(|c| c["topic"].as_str())
            .collect();
        for pinned in PER_CYCLE.iter().chain(&["/mode"]) {
            assert!(
                topics.contains(pinned),
                "{pinned} is advertised: {topics:?}"
            );
        }
        let id = channels.iter().find(|c| c["topic"] == topic).unwrap()["id"].clone();
        let subscribe = serde_json::json!({
            "op": "subscribe",
            "subscriptions": [{"id": 1, "channelId": id}],
        });
        socket
            .send(tungstenite::Message::text(subscribe.to_string()))
            .unwrap();
        return socket;
    }
}

#[test]
fn the_live_bridge_serves_every_cycle_over_websocket() {
    let ns = Namespace::new("live");
    let config = ns.daemon_config("ahsmc", balance_tests::EVENT_LOOP);
    let record = ns.path("cycles.csv");
    let record_arg = record.display().to_string();
    let mut daemon = ns.spawn_daemon(&config, &["--record", &record_arg]);
    let mut bridge = Reaped(
        Command::new(binary("balance-foxglove"))
            .args(["--robot-name", &ns.robot, "--ipc-prefix", &ns.prefix])
            .args(["--listen", "127.0.0.1:0"])
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(ns.path("bridge.err")).unwrap())
            .spawn()
            .expect("balance-foxglove starts"),
    );
    let port = bridge_port(&ns, &mut bridge);
    let mut socket = subscribe(port, "/state");
    let mut plant = ns.spawn_realtime_plant(4);
    // A second of /state from the first message on.
    let mut seqs: Vec<u64> = Vec::new();
    let mut until = None;
    while until.is_none_or(|t| Instant::now() < t) {
        match socket.read() {
            Ok(tungstenite::Message::Binary(data)) => {
                assert_eq!(data[0], 1, "messageData opcode");
                let json: Value = serde_json::from_slice(&data[13..]).unwrap();
                seqs.push(json["seq"].as_u64().unwrap());
                until.get_or_insert_with(|| Instant::now() + Duration::from_secs(1));
            }
            Ok(_) => {}
            Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => {
                panic!("no /state for {PATIENCE:?}: {}", ns.read("bridge.err"))
            }
            Err(e) => panic!("websocket: {e}"),
        }
    }
    drop(socket);
    end_the_run(&ns, &mut plant, &mut daemon);
    ns.terminate_cleanly(&mut bridge.0, "bridge", PATIENCE);

    // Every cycle the daemon recorded in that window reached the client, in order: the
    // record is the daemon's own account of its cycles.
    let (header, rows) = read_csv(&record);
    let seq_col = header.iter().position(|h| h == "seq").unwrap();
    let flags_col = header.iter().position(|h| h == "flags").unwrap();
    let (first, last) = (seqs[0], *seqs.last().unwrap());
    let recorded: Vec<u64> = rows
        .iter()
        .filter(|r| {
            r[flags_col]
                .parse::<u32>()
                .is_ok_and(|f| f & (1 << 31) == 0)
        })
        .map(|r| r[seq_col].parse().unwrap())
        .filter(|s| (first..=last).contains(s))
        .collect();
    assert!(
        seqs.len() >= 500,
        "a second at 1 kHz: {} messages",
        seqs.len()
    );
    assert_eq!(
        seqs, recorded,
        "every recorded cycle of the window, in order"
    );
    println!(
        "live: {} /state messages in 1 s, seq {first}..={last}",
        seqs.len()
    );
}

/// `balance-foxglove` for `robot` under the namespace's prefix on a free port, its stderr in
/// the namespace's file `log`.
fn spawn_bridge(ns: &Namespace, robot: &str, log: &str) -> Reaped {
    Reaped(
        Command::new(binary("balance-foxglove"))
            .args(["--robot-name", robot, "--ipc-prefix", &ns.prefix])
            .args(["--listen", "127.0.0.1:0"])
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(ns.path(log)).unwrap())
            .spawn()
            .expect("balance-foxglove starts"),
    )
}

/// Waits (at most [`PATIENCE`]) for a line containing `needle` in the namespace's file `log`
/// of the running `process`, and returns it.
fn line_in(ns: &Namespace, log: &str, needle: &str, process: &mut Reaped) -> String {
    let deadline = Instant::now() + PATIENCE;
    loop {
        let text = ns.read(log);
        if let Some(line) = text.lines().find(|l| l.contains(needle)) {
            return line.to_owned();
        }
        if let Ok(Some(status)) = process.0.try_wait() {
            panic!("exited {status} before saying {needle:?}: {text}");
        }
        assert!(Instant::now() < deadline, "no {needle:?} in {log}: {text}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Subscribes to `/state` on the bridge at `port` and reads messages until the first one;
/// its seq. A failure shows the bridge's `log`.
fn first_state_seq(port: u16, ns: &Namespace, log: &str) -> u64 {
    let mut socket = subscribe(port, "/state");
    loop {
        match socket.read() {
            Ok(tungstenite::Message::Binary(data)) => {
                let json: Value = serde_json::from_slice(&data[13..]).unwrap();
                return json["seq"].as_u64().unwrap();
            }
            Ok(_) => {}
            Err(e) => panic!("no /state: {e}: {}", ns.read(log)),
        }
    }
}

const NO_TRACE: &str = "no trace within 1 s";
const STARTED: &str = "started";

#[test]
fn a_bridge_started_before_its_daemon_warns_once_keeps_serving_and_says_when_it_starts() {
    let ns = Namespace::new("bridge-early");
    let mut early = spawn_bridge(&ns, &ns.robot, "early.err");
    let port = announced_port(&ns, "early.err", &mut early);
    let warning = line_in(&ns, "early.err", NO_TRACE, &mut early);
    println!("{warning}");
    let root = balance_client::discovery::ipc_root(&ns.ipc());
    for part in [
        format!("robot {:?}", ns.robot),
        format!("ipc prefix {:?}", ns.prefix),
        format!("root {}", root.display()),
        "(no daemon runs for it)".to_owned(),
        format!("`balancectl list --ipc-prefix {}`", ns.prefix),
    ] {
        assert!(warning.contains(&part), "{part:?} in {warning}");
    }
    assert_eq!(early.0.try_wait().unwrap(), None, "it keeps serving");

    // The daemon starts, but no driver: a second bridge says the daemon runs, with its pid.
    let config = ns.daemon_config("hsmc", balance_tests::EVENT_LOOP);
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let mut monitor = ns.monitor();
    ns.assert_daemon_up(&mut monitor);
    let mut idle = spawn_bridge(&ns, &ns.robot, "idle.err");
    let idle_warning = line_in(&ns, "idle.err", NO_TRACE, &mut idle);
    println!("{idle_warning}");
    assert!(
        idle_warning.contains(&format!(
            "(its daemon runs (pid {}) but traced no cycle: no driver is sending it samples)",
            daemon.0.id()
        )),
        "{idle_warning}"
    );

    // A driver: both bridges say once that the trace started, and the early one serves it.
    let mut plant = ns.spawn_realtime_plant(3);
    for (log, bridge) in [("early.err", &mut early), ("idle.err", &mut idle)] {
        let started = line_in(&ns, log, STARTED, bridge);
        println!("{started}");
        assert!(
            started.contains(&format!("the trace of robot {:?} started", ns.robot)),
            "{started}"
        );
    }
    let seq = first_state_seq(port, &ns, "early.err");
    println!("early bridge: /state seq {seq}");
    end_the_run(&ns, &mut plant, &mut daemon);
    for (log, bridge) in [("early", &mut early), ("idle", &mut idle)] {
        ns.terminate_cleanly(&mut bridge.0, log, PATIENCE);
        let text = ns.read(&format!("{log}.err"));
        assert_eq!(text.matches(NO_TRACE).count(), 1, "warned once: {text}");
        assert_eq!(
            text.matches("the trace of robot").count(),
            1,
            "said once: {text}"
        );
    }
}

#[test]
fn a_bridge_says_nothing_for_a_tracing_robot_and_warns_for_a_wrong_name() {
    let ns = Namespace::new("bridge-name");
    let config = ns.daemon_config("hsmc", balance_tests::EVENT_LOOP);
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let mut monitor = ns.monitor();
    ns.assert_daemon_up(&mut monitor);
    let mut plant = ns.spawn_realtime_plant(5);
    // The daemon traces before either bridge subscribes.
    let deadline = Instant::now() + PATIENCE;
    while monitor
        .latest_telemetry()
        .ok()
        .flatten()
        .is_none_or(|t| t.counters.cycles == 0)
    {
        assert!(
            Instant::now() < deadline,
            "no cycles: {}",
            ns.read("daemon.err")
        );
        let _ = monitor.wait_telemetry(Duration::from_millis(100));
    }
    let started = Instant::now();
    let mut right = spawn_bridge(&ns, &ns.robot, "right.err");
    let typo = format!("{}-typo", ns.robot);
    let mut wrong = spawn_bridge(&ns, &typo, "wrong.err");
    let port = announced_port(&ns, "right.err", &mut right);

    let warning = line_in(&ns, "wrong.err", NO_TRACE, &mut wrong);
    println!("{warning}");
    assert!(warning.contains(&format!("robot {typo:?}")), "{warning}");
    assert!(warning.contains("(no daemon runs for it)"), "{warning}");
    assert!(
        warning.contains(&format!("`balancectl list --ipc-prefix {}`", ns.prefix)),
        "{warning}"
    );

    let seq = first_state_seq(port, &ns, "right.err");
    println!("right bridge: /state seq {seq}");
    // Past the window (and the loop's 100 ms wait after it), the right bridge has said nothing.
    if let Some(rest) = Duration::from_millis(1500).checked_sub(started.elapsed()) {
        std::thread::sleep(rest);
    }
    end_the_run(&ns, &mut plant, &mut daemon);
    ns.terminate_cleanly(&mut right.0, "right", PATIENCE);
    ns.terminate_cleanly(&mut wrong.0, "wrong", PATIENCE);
    let text = ns.read("right.err");
    assert!(!text.contains(NO_TRACE), "{text}");
    assert!(!text.contains("the trace of robot"), "{text}");
    assert_eq!(ns.read("wrong.err").matches(NO_TRACE).count(), 1);
}
