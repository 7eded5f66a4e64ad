//! A fleet from one desk in Foxglove: two robots (a daemon, a plant and a fleet bridge each)
//! on zenoh over 127.0.0.1, one `balance-foxglove --zenoh` serving both on one WebSocket
//! server, and a raw WebSocket client speaking the Foxglove protocol, as Foxglove does.

use std::collections::BTreeMap;
use std::process::Command;
use std::time::Instant;

use balance_tests::fleet::{bridge, free_port};
use balance_tests::foxglove_ws::{announced_port, connect, Socket};
use balance_tests::{binary, sigterm, terminate, Namespace, Reaped, EVENT_LOOP, PATIENCE};
use serde_json::Value;

/// Reads advertisements (the server sends one for each batch of new channels) until every
/// topic of `wanted` is advertised; every channel advertised by then, by topic.
fn advertised(socket: &mut Socket, wanted: &[String], desk_log: impl Fn() -> String) -> Channels {
    let deadline = Instant::now() + PATIENCE;
    let mut channels = Channels::new();
    while !wanted.iter().all(|t| channels.contains_key(t)) {
        assert!(
            Instant::now() < deadline,
            "advertised {:?}, not all of {wanted:?}: {}",
            channels.keys().collect::<Vec<_>>(),
            desk_log()
        );
        let message = socket
            .read()
            .unwrap_or_else(|e| panic!("no advertisement: {e}: {}", desk_log()));
        let tungstenite::Message::Text(text) = message else {
            continue;
        };
        let json: Value = serde_json::from_str(&text).unwrap();
        if json["op"] != "advertise" {
            continue;
        }
        for c in json["channels"].as_array().unwrap() {
            channels.insert(c["topic"].as_str().unwrap().to_owned(), c.clone());
        }
    }
    channels
}

type Channels = BTreeMap<String, Value>;

/// The subscriptions a client made.
struct Subscribed {
    /// The topic of each subscription id.
    topics: BTreeMap<u32, String>,
    /// The subscription id of each channel id.
    of_channel: BTreeMap<u64, u32>,
}

/// Subscribes to `topics`.
fn subscribe(socket: &mut Socket, channels: &Channels, topics: &[String]) -> Subscribed {
    let mut subscribed = Subscribed {
        topics: BTreeMap::new(),
        of_channel: BTreeMap::new(),
    };
    for (i, topic) in topics.iter().enumerate() {
        let channel = channels[topic]["id"].as_u64().unwrap();
        send_subscribe(socket, i as u32, channel);
        subscribed.topics.insert(i as u32, topic.clone());
        subscribed.of_channel.insert(channel, i as u32);
    }
    subscribed
}

fn send_subscribe(socket: &mut Socket, id: u32, channel: u64) {
    let subscribe = serde_json::json!({
        "op": "subscribe",
        "subscriptions": [{"id": id, "channelId": channel}],
    });
    socket
        .send(tungstenite::Message::text(subscribe.to_string()))
        .unwrap();
}

/// A messageData frame: its subscription id, log time (Unix ns) and payload.
struct Message {
    subscription: u32,
    log_time_ns: u64,
    payload: Vec<u8>,
}

/// The next messageData frame.
///
/// The Foxglove SDK's server (0.30.3) sends a channel's advertisement before it enters the
/// channel in the client's table, so a subscription sent at once can be refused with
/// "Unknown channel ID" when the thread that made the channel is preempted in between (the
/// plants' and daemons' real-time threads do that here): the client then subscribes again.
fn next_message(
    socket: &mut Socket,
    subscribed: &Subscribed,
    desk_log: impl Fn() -> String,
) -> Message {
    loop {
        match socket.read() {
            Ok(tungstenite::Message::Binary(data)) => {
                assert_eq!(data[0], 1, "messageData opcode");
                return Message {
                    subscription: u32::from_le_bytes(data[1..5].try_into().unwrap()),
                    log_time_ns: u64::from_le_bytes(data[5..13].try_into().unwrap()),
                    payload: data[13..].to_vec(),
                };
            }
            Ok(tungstenite::Message::Text(text)) => {
                let json: Value = serde_json::from_str(&text).unwrap();
                let refused = json["message"]
                    .as_str()
                    .and_then(|m| m.strip_prefix("Unknown channel ID: "))
                    .and_then(|id| id.parse::<u64>().ok());
                if let Some(channel) = refused.filter(|_| json["op"] == "status") {
                    println!("subscribing again to channel {channel}: {text}");
                    send_subscribe(socket, subscribed.of_channel[&channel], channel);
                }
            }
            Ok(_) => {}
            Err(e) => panic!("no message: {e}: {}", desk_log()),
        }
    }
}

/// A realtime plant for `ns`'s robot that runs until the test stops it.
fn spawn_plant(ns: &Namespace) -> Reaped {
    ns.spawn_realtime_plant(120)
}

#[test]
fn one_foxglove_server_serves_every_robot_of_the_fleet_and_says_when_a_bridge_goes() {
    let a = Namespace::new("fleet-a");
    let b = Namespace::new("fleet-b");
    let mut daemons: Vec<Reaped> = [&a, &b]
        .iter()
        .map(|ns| ns.spawn_daemon(&ns.daemon_config("hsmc", EVENT_LOOP), &[]))
        .collect();
    // Robot a's bridge listens (a zenoh peer); b's connects to it, and so does the desk.
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut bridge_a = bridge(&a, &["--listen", &endpoint]);
    let mut bridge_b = bridge(&b, &["--connect", &endpoint]);
    let mut desk = Reaped(
        Command::new(binary("balance-foxglove"))
            .args(["--zenoh", &endpoint, "--listen", "127.0.0.1:0"])
            .stdout(std::fs::File::create(a.path("desk.out")).unwrap())
            .stderr(std::fs::File::create(a.path("desk.err")).unwrap())
            .spawn()
            .expect("balance-foxglove starts"),
    );
    let desk_log = || a.read("desk.err");
    let ws_port = announced_port(&a, "desk.err", &mut desk);
    let mut socket = connect(ws_port);

    // Each robot's channels come with its first sample (the liveliness token's, from the
    // history, or its 10 Hz telemetry); the combined ones are there from the start.
    let own = |ns: &Namespace, topic: &str| format!("/{}{topic}", ns.robot);
    let mut wanted: Vec<String> = Vec::new();
    for ns in [&a, &b] {
        for topic in ["/state", "/reference", "/command", "/mode", "/telemetry"] {
            wanted.push(own(ns, topic));
        }
    }
    for topic in ["/state", "/command", "/mode", "/telemetry"] {
        wanted.push(format!("/fleet{topic}"));
    }
    let channels = advertised(&mut socket, &wanted, desk_log);

    // The same schemas as a robot's own bridge serves, and a robot field on the combined ones.
    let local = balance_foxglove::Topics::new("test");
    for topic in ["/state", "/reference", "/command", "/mode"] {
        let schema = local
            .context()
            .get_channel_by_topic(topic)
            .and_then(|c| c.schema().map(|s| s.name.clone()))
            .unwrap();
        for ns in [&a, &b] {
            assert_eq!(
                channels[&own(ns, topic)]["schemaName"],
                schema.as_str(),
                "{topic}"
            );
        }
    }
    for ns in [&a, &b] {
        assert_eq!(
            channels[&own(ns, "/telemetry")]["schemaName"],
            "balanced.Status"
        );
        assert_eq!(channels[&own(ns, "/telemetry")]["encoding"], "json");
    }
    assert_eq!(
        channels["/fleet/state"]["schemaName"],
        "balanced.fleet.State"
    );
    let fleet_state_schema: Value =
        serde_json::from_str(channels["/fleet/state"]["schema"].as_str().unwrap()).unwrap();
    for field in ["robot", "seq", "pitch_rad"] {
        assert!(
            fleet_state_schema["properties"].get(field).is_some(),
            "/fleet/state has {field}: {fleet_state_schema}"
        );
    }

    let topics = [
        own(&a, "/state"),
        own(&b, "/state"),
        "/fleet/state".to_owned(),
        own(&a, "/telemetry"),
        "/fleet/mode".to_owned(),
        own(&b, "/mode"),
        "/fleet/telemetry".to_owned(),
    ];
    let subscribed = subscribe(&mut socket, &channels, &topics);
    let by_id = &subscribed.topics;
    // The drivers start once both robots' telemetry reaches this client, so each robot's
    // arm shows on /fleet/mode: a transition is published once, and one published before
    // the desk's subscriptions reached that robot's bridge over zenoh reaches nobody. The
    // desk declares its telemetry subscriber after its transitions one, on the same session.
    let mut plants: Vec<Reaped> = Vec::new();
    let mut fleet_telemetry_robots: BTreeMap<String, u64> = BTreeMap::new();

    let mut seqs: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    let mut fleet_robots: BTreeMap<String, u64> = BTreeMap::new();
    let mut telemetry_robot = None;
    let mut mode_lines: Vec<String> = Vec::new();
    let mut newest_ns: BTreeMap<String, u64> = BTreeMap::new();
    let enough = |seqs: &BTreeMap<String, Vec<u64>>, fleet: &BTreeMap<String, u64>| {
        [own(&a, "/state"), own(&b, "/state")]
            .iter()
            .all(|t| seqs.get(t).is_some_and(|s| s.len() >= 25))
            && [&a.robot, &b.robot]
                .iter()
                .all(|r| fleet.get(*r).is_some_and(|n| *n >= 25))
    };
    let deadline = Instant::now() + PATIENCE * 2;
    while !(enough(&seqs, &fleet_robots) && telemetry_robot.is_some()) {
        if plants.is_empty() && fleet_telemetry_robots.len() == 2 {
            plants = [&a, &b].iter().map(|ns| spawn_plant(ns)).collect();
        }
        if Instant::now() >= deadline {
            // The desk's counts at its exit say what reached it.
            terminate(&mut desk.0, PATIENCE);
            panic!(
                "in {:?}: {:?} per-robot cycles, {fleet_robots:?} combined; telemetry \
                 {telemetry_robot:?}, combined {fleet_telemetry_robots:?}: {}\nbridge a: {}",
                PATIENCE * 2,
                seqs.iter().map(|(t, s)| (t, s.len())).collect::<Vec<_>>(),
                desk_log(),
                a.read("bridge.err") + &a.read("desk.out")
            );
        }
        let m = next_message(&mut socket, &subscribed, desk_log);
        let topic = &by_id[&m.subscription];
        // A robot's stamps on the desk's clock: never after the message reached this client,
        // never before the previous message of the robot on that topic (each robot has its
        // own clock, so a combined topic is in order per robot, as {robot==$robot} reads it).
        let now_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64;
        assert!(m.log_time_ns <= now_ns, "{topic}: a time in the future");
        let mut in_order = |key: String| {
            let newest = newest_ns.entry(key.clone()).or_insert(0);
            assert!(m.log_time_ns >= *newest, "{key}: a time out of order");
            *newest = m.log_time_ns;
        };
        if topic.ends_with("/mode") {
            if !topic.starts_with("/fleet/") {
                in_order(topic.clone());
            }
            mode_lines.push(String::from_utf8_lossy(&m.payload).into_owned());
            continue;
        }
        let json: Value = serde_json::from_slice(&m.payload).unwrap();
        if topic == "/fleet/state" {
            let robot = json["robot"].as_str().unwrap().to_owned();
            in_order(format!("{topic} of {robot}"));
            assert!(json["pitch_rad"].is_number(), "{json}");
            *fleet_robots.entry(robot).or_default() += 1;
        } else if topic == "/fleet/telemetry" {
            let robot = json["robot"].as_str().unwrap().to_owned();
            in_order(format!("{topic} of {robot}"));
            *fleet_telemetry_robots.entry(robot).or_default() += 1;
        } else if topic.ends_with("/telemetry") {
            in_order(topic.clone());
            telemetry_robot = json["robot"].as_str().map(str::to_owned);
        } else {
            in_order(topic.clone());
            assert!(json.get("robot").is_none(), "a robot's own topic: {json}");
            assert!(json["pitch_rad"].is_number(), "{json}");
            seqs.entry(topic.clone())
                .or_default()
                .push(json["seq"].as_u64().unwrap());
        }
    }
    assert_eq!(telemetry_robot.as_deref(), Some(a.robot.as_str()));
    for (topic, s) in &seqs {
        assert!(s.windows(2).all(|w| w[0] < w[1]), "{topic} in order: {s:?}");
    }
    assert_eq!(
        fleet_robots.len(),
        2,
        "only the two robots: {fleet_robots:?}"
    );

    // Robot b's bridge stops: its /mode says so, and the desk keeps serving a.
    sigterm(&bridge_b.0);
    let gone_deadline = Instant::now() + PATIENCE;
    let gone = loop {
        assert!(
            Instant::now() < gone_deadline,
            "no \"bridge gone\" on /{}/mode: {mode_lines:?}: {}",
            b.robot,
            desk_log()
        );
        let m = next_message(&mut socket, &subscribed, desk_log);
        if by_id[&m.subscription] == own(&b, "/mode") {
            let line = String::from_utf8_lossy(&m.payload).into_owned();
            if line.contains("bridge gone") {
                break line;
            }
            mode_lines.push(line);
        }
    };
    assert!(gone.contains(&b.robot), "the log names the robot: {gone:?}");
    let transitions: Vec<&String> = mode_lines.iter().filter(|l| l.contains(" -> ")).collect();
    assert!(
        !transitions.is_empty(),
        "the arms reached /fleet/mode: {mode_lines:?}"
    );
    drop(socket);

    assert_eq!(terminate(&mut desk.0, PATIENCE), Some(0), "{}", desk_log());
    let text = desk_log();
    for ns in [&a, &b] {
        assert!(
            text.contains(&format!(
                "robot {:?} seen: serving /{}/state",
                ns.robot, ns.robot
            )),
            "{text}"
        );
    }
    assert!(
        text.contains(&format!("robot {:?}: bridge gone", b.robot)),
        "{text}"
    );
    println!("{text}");
    assert_eq!(
        bridge_b.0.wait().ok().and_then(|s| s.code()),
        Some(0),
        "{}",
        b.read("bridge.err")
    );
    a.terminate_cleanly(&mut bridge_a.0, "bridge", PATIENCE);
    for plant in &mut plants {
        terminate(&mut plant.0, PATIENCE);
    }
    for (ns, daemon) in [&a, &b].into_iter().zip(&mut daemons) {
        ns.terminate_daemon(&mut daemon.0, "daemon");
    }
}
