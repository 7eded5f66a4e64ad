//! The fleet's processes for the zenoh tests: a robot (daemon + realtime plant) with its
//! `balance-zenoh` bridge, the desk's router, and a free loopback port for each. Every
//! endpoint is 127.0.0.1 and multicast scouting is off in every process (the fleet's default),
//! so no test reaches or announces anything beyond this machine.

use std::io::{BufRead, BufReader};
use std::net::TcpListener;
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::{binary, Namespace, Reaped, EVENT_LOOP, PATIENCE};

/// A TCP port of 127.0.0.1 nothing listens on now (the kernel's pick, released at once).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

/// `tcp/127.0.0.1:<port>`.
pub fn tcp(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// `balance-fleet router --listen tcp/127.0.0.1:<port>`, its log in `router.err` of `ns`,
/// once it listens: a desk tool started before then finds nothing to connect to and exits.
pub fn router(ns: &Namespace, port: u16) -> Reaped {
    let mut router = Reaped(
        Command::new(binary("balance-fleet"))
            .args(["router", "--listen", &tcp(port)])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(ns.path("router.err")).unwrap())
            .spawn()
            .expect("balance-fleet router starts"),
    );
    // Said once its session is open, which is once its listener is bound.
    wait_for_log(ns, "router.err", "listening on", &mut router);
    router
}

/// Waits up to [`PATIENCE`] for `said` in the file `log` of `ns` that `process` writes to;
/// the panic shows the log when the process exits first or never says it.
#[track_caller]
fn wait_for_log(ns: &Namespace, log: &str, said: &str, process: &mut Reaped) {
    let deadline = Instant::now() + PATIENCE;
    while !ns.read(log).contains(said) {
        if let Ok(Some(status)) = process.0.try_wait() {
            panic!("exited {status} before saying {said:?}: {}", ns.read(log));
        }
        assert!(
            Instant::now() < deadline,
            "{said:?} not said within {PATIENCE:?}: {}",
            ns.read(log)
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// One robot of the fleet: its daemon (auto_arm), its bridge, and a realtime plant.
pub struct FleetRobot {
    pub daemon: Reaped,
    pub bridge: Reaped,
    pub plant: Reaped,
}

/// Starts `ns`'s daemon, then its bridge with `bridge_args` (so the bridge sees the
/// transitions from the first), then a realtime plant of `seconds`.
pub fn robot(ns: &Namespace, bridge_args: &[&str], seconds: u32) -> FleetRobot {
    let daemon = ns.spawn_daemon(&ns.daemon_config("hsmc", EVENT_LOOP), &[]);
    // The bridge's trace subscriber must exist before the first transition (auto_arm on the
    // plant's first samples) for the test to see every one.
    let bridge = bridge(ns, bridge_args);
    let plant = ns.spawn_realtime_plant(seconds);
    FleetRobot {
        daemon,
        bridge,
        plant,
    }
}

/// `balance-zenoh` for `ns`'s robot with `zenoh_args`, its log in `bridge.err` of `ns`, once
/// it says its start line: its ports are open and its session (so its listener, if any) is
/// too, so a peer or desk started next finds it.
pub fn bridge(ns: &Namespace, zenoh_args: &[&str]) -> Reaped {
    let mut bridge = Reaped(
        Command::new(binary("balance-zenoh"))
            .args(["--robot-name", &ns.robot, "--ipc-prefix", &ns.prefix])
            .args(zenoh_args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(ns.path("bridge.err")).unwrap())
            .spawn()
            .expect("balance-zenoh starts"),
    );
    wait_for_log(ns, "bridge.err", "on balanced/", &mut bridge);
    bridge
}

/// A child's stdout as JSON lines, read on a thread of its own so the test can wait with a
/// deadline; a line that is not JSON is kept as a string.
pub fn json_lines(stdout: ChildStdout) -> Receiver<Value> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let value = serde_json::from_str(&line).unwrap_or(Value::String(line));
            if tx.send(value).is_err() {
                return;
            }
        }
    });
    rx
}

/// The first line of `lines` for which `want` holds, within `within`; the panic shows the
/// last line seen and `what`.
#[track_caller]
pub fn wait_for(
    lines: &Receiver<Value>,
    within: Duration,
    what: &str,
    want: impl Fn(&Value) -> bool,
) -> Value {
    let deadline = Instant::now() + within;
    let mut last = Value::Null;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match lines.recv_timeout(left) {
            Ok(v) if want(&v) => return v,
            Ok(v) => last = v,
            Err(_) => panic!("{what}: not seen within {within:?}; last line: {last}"),
        }
    }
}

/// A spawned child with piped stdout, as JSON lines.
pub fn spawn_json(mut cmd: Command) -> (Reaped, Receiver<Value>) {
    let mut child: Child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .spawn()
        .expect("the reader starts");
    let lines = json_lines(child.stdout.take().expect("piped"));
    (Reaped(child), lines)
}
