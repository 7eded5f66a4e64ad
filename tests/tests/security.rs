//! The daemon as an operating-system service: what it tells systemd (`Type=notify`, the
//! watchdog), and who may talk to it (iceoryx2 has no access control, so only the daemon's
//! own user may reach its files). Real `balanced` processes, a real notification socket, a
//! real process of another user.

use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread;
use std::time::{Duration, Instant};

use balance_client::{IpcSettings, Mode, Monitor};
use balance_tests::drive::{
    drive_at_fifo_priority, drive_for, drive_until, drive_until_balancing, is,
};
use balance_tests::{
    assert_success, binary, count_after, example, ms, precondition, profile_dir, shipped_units,
    sigterm, terminate, workspace, DaemonSetup, Namespace, Reaped, BUILD, EVENT_LOOP, PATIENCE,
};

/// systemd's `WatchdogSec=` for the tests: the daemon pings every 100 ms.
const WATCHDOG_USEC: u64 = 200_000;

/// One `KEY=value` line the daemon sent, and when it arrived.
#[derive(Debug, Clone)]
struct Note {
    at: Instant,
    line: String,
}

/// The service manager's end of `NOTIFY_SOCKET`: a datagram socket in the namespace, read by
/// a thread so that the test's driver loop keeps its pace.
struct NotifySocket {
    path: PathBuf,
    notes: mpsc::Receiver<Note>,
    seen: Vec<Note>,
    stop: Arc<AtomicBool>,
    thread: Option<thread::JoinHandle<()>>,
}

impl NotifySocket {
    fn bind(ns: &Namespace) -> NotifySocket {
        let path = ns.path("notify.sock");
        let socket = UnixDatagram::bind(&path).expect("bind the notify socket");
        socket
            .set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let (tx, notes) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let stop_reader = Arc::clone(&stop);
        let thread = thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while !stop_reader.load(Ordering::Relaxed) {
                if let Ok(n) = socket.recv(&mut buf) {
                    let at = Instant::now();
                    for line in String::from_utf8_lossy(&buf[..n]).lines() {
                        let _ = tx.send(Note {
                            at,
                            line: line.to_owned(),
                        });
                    }
                }
            }
        });
        NotifySocket {
            path,
            notes,
            seen: Vec::new(),
            stop,
            thread: Some(thread),
        }
    }

    fn drain(&mut self) {
        while let Ok(note) = self.notes.try_recv() {
            self.seen.push(note);
        }
    }

    /// Waits until a line equal to `line` arrives; returns when.
    fn wait_for(&mut self, line: &str, limit: Duration) -> Option<Instant> {
        let deadline = Instant::now() + limit;
        loop {
            self.drain();
            if let Some(note) = self.seen.iter().find(|n| n.line == line) {
                return Some(note.at);
            }
            if Instant::now() >= deadline {
                return None;
            }
            thread::sleep(Duration::from_millis(5));
        }
    }

    fn pings_between(&mut self, from: Instant, to: Instant) -> Vec<Instant> {
        self.drain();
        self.seen
            .iter()
            .filter(|n| n.line == "WATCHDOG=1" && n.at >= from && n.at <= to)
            .map(|n| n.at)
            .collect()
    }

    fn finish(mut self) -> Vec<Note> {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.drain();
        std::mem::take(&mut self.seen)
    }
}

/// Starts the daemon as systemd would for `Type=notify` with `WatchdogSec=200ms`.
fn spawn_notified_daemon(ns: &Namespace, config: &DaemonSetup, socket: &NotifySocket) -> Reaped {
    let child = ns
        .daemon_command(config, "daemon")
        .env("NOTIFY_SOCKET", &socket.path)
        .env("WATCHDOG_USEC", WATCHDOG_USEC.to_string())
        .env_remove("WATCHDOG_PID")
        .spawn()
        .expect("balanced starts");
    Reaped(child)
}

/// A `STATUS=` line split into its `key=value` pairs, in order.
fn status_fields(line: &str) -> Vec<(String, String)> {
    line.trim_start_matches("STATUS=")
        .split(' ')
        .map(|pair| {
            let (k, v) = pair
                .split_once('=')
                .unwrap_or_else(|| panic!("{pair:?} in {line:?} is not key=value"));
            (k.to_owned(), v.to_owned())
        })
        .collect()
}

fn field<'a>(fields: &'a [(String, String)], key: &str) -> &'a str {
    &fields.iter().find(|(k, _)| k == key).unwrap().1
}

#[test]
fn sd_notify_says_ready_feeds_the_watchdog_reports_status_and_says_stopping() {
    let ns = Namespace::new("sdnotify");
    // This test proves the notification protocol (READY, pings while healthy, STATUS,
    // STOPPING), not the host's latency: with the 500 µs budget and the 20 ms stale limit a
    // loaded machine (p99 11 ms seen while the starvation test beside it ran) makes enough
    // misses and stale stops to withhold the pings it waits for. Withholding itself is proven
    // by `the_watchdog_starves_while_balancing_misses_every_deadline_and_is_fed_again_after`.
    let config = ns
        .daemon_config("hsmc", EVENT_LOOP)
        .set("loop.deadline_budget_us=100000")
        .set("loop.stale_limit_ms=200");
    let mut socket = NotifySocket::bind(&ns);
    // Resolved (and built, once per test process) before the clock starts.
    binary("balanced");
    let spawned = Instant::now();
    let mut daemon = spawn_notified_daemon(&ns, &config, &socket);

    let ready = socket.wait_for("READY=1", PATIENCE).unwrap_or_else(|| {
        panic!("no READY=1: {}", ns.read("daemon.err"));
    });
    println!(
        "timing: spawn -> READY=1 ({BUILD}): {:.1} ms",
        ms(ready - spawned)
    );

    // No driver yet: a daemon waiting for its driver is alive, so the watchdog is fed.
    thread::sleep(Duration::from_millis(700));
    let idle = socket.pings_between(ready, Instant::now());
    println!(
        "waiting for a driver: {} WATCHDOG=1 in 700 ms (one per 100 ms expected)",
        idle.len()
    );
    assert!(idle.len() >= 3, "{idle:?}\n{}", ns.read("daemon.err"));

    // The daemon's health counts deadline misses from the sample's stamp: a test driver at
    // normal priority that a busy machine delays between stamping and publishing makes
    // misses of its own, and more than 1 % of them in a 100 ms interval (2 of 100 cycles)
    // withholds that ping. Drive as a motor driver runs, at SCHED_FIFO below the daemon.
    let fifo = drive_at_fifo_priority(5);
    println!("test driver at SCHED_FIFO 5: {fifo}");
    let mut driver = ns.driver();
    let armed = drive_until_balancing(&mut driver, &ns);
    drive_for(&mut driver, Duration::from_millis(1600));
    let healthy_end = Instant::now();
    let pings = socket.pings_between(armed, healthy_end);
    let max_gap = pings
        .windows(2)
        .map(|w| w[1] - w[0])
        .max()
        .unwrap_or_default();
    println!(
        "balancing: {} WATCHDOG=1 in {:.0} ms, largest gap {:.1} ms (timeout {} ms)",
        pings.len(),
        ms(healthy_end - armed),
        ms(max_gap),
        WATCHDOG_USEC / 1000
    );
    socket.drain();
    let statuses_then: Vec<&str> = socket
        .seen
        .iter()
        .filter(|n| n.line.starts_with("STATUS="))
        .map(|n| n.line.as_str())
        .collect();
    assert!(
        pings.len() >= 5,
        "{pings:?}\n{statuses_then:?}\n{}",
        ns.read("daemon.err")
    );

    sigterm(&daemon);
    let signalled = Instant::now();
    // Fresh samples until the end, so that the stop is the signal's.
    drive_until(&mut driver, Duration::from_secs(5), |c| {
        is(c, Mode::SafeStop)
    });
    let exit = terminate(&mut daemon, Duration::from_secs(10));
    let stopping = socket.wait_for("STOPPING=1", Duration::from_secs(2));
    let notes = socket.finish();
    assert_eq!(exit, Some(0), "{}", ns.read("daemon.err"));
    let stopping = stopping.expect("STOPPING=1 after SIGTERM");
    println!(
        "timing: SIGTERM -> STOPPING=1: {:.1} ms",
        ms(stopping - signalled)
    );

    // Order: READY=1 first; no ping before it or after STOPPING=1.
    assert_eq!(notes[0].line, "READY=1", "{notes:?}");
    let stop_index = notes.iter().position(|n| n.line == "STOPPING=1").unwrap();
    assert!(
        notes[stop_index..].iter().all(|n| n.line != "WATCHDOG=1"),
        "a ping after STOPPING=1: {:?}",
        &notes[stop_index..]
    );
    for note in &notes {
        assert!(
            ["READY=1", "WATCHDOG=1", "STOPPING=1"].contains(&note.line.as_str())
                || note.line.starts_with("STATUS="),
            "unexpected notification {:?}",
            note.line
        );
    }

    // STATUS: parseable key=value lines, at most one a second, counters that only grow.
    let statuses: Vec<&Note> = notes
        .iter()
        .filter(|n| n.line.starts_with("STATUS=") && n.line != "STATUS=stopping")
        .collect();
    assert!(statuses.len() >= 2, "{notes:?}");
    let mut last_cycles = 0u64;
    let mut balanced_status = false;
    for status in &statuses {
        let fields = status_fields(&status.line);
        let keys: Vec<&str> = fields.iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(
            keys,
            [
                "mode",
                "fault",
                "cycles",
                "e2e_p50_us",
                "e2e_p99_us",
                "misses",
                "health"
            ],
            "{}",
            status.line
        );
        let mode = field(&fields, "mode");
        assert!(
            Mode::ALL.iter().any(|m| format!("{m:?}") == mode),
            "{}",
            status.line
        );
        let cycles: u64 = field(&fields, "cycles").parse().unwrap();
        let p50: f64 = field(&fields, "e2e_p50_us").parse().unwrap();
        let p99: f64 = field(&fields, "e2e_p99_us").parse().unwrap();
        let _misses: u64 = field(&fields, "misses").parse().unwrap();
        assert!(cycles >= last_cycles, "{}", status.line);
        assert!(p50 <= p99, "{}", status.line);
        last_cycles = cycles;
        if mode == "Balancing" && cycles > 0 {
            balanced_status = true;
            assert!(p50 > 0.0, "{}", status.line);
        }
    }
    assert!(balanced_status, "no STATUS while balancing: {statuses:?}");
    for pair in statuses.windows(2) {
        let gap = pair[1].at - pair[0].at;
        assert!(
            gap >= Duration::from_millis(900),
            "two STATUS lines {:.0} ms apart",
            ms(gap)
        );
    }
    println!("last status: {}", statuses.last().unwrap().line);
}

#[test]
fn the_watchdog_starves_while_balancing_misses_every_deadline_and_is_fed_again_after() {
    let ns = Namespace::new("sdwatchdog");
    // A 1 us budget: every cycle is a deadline miss.
    let config = ns
        .daemon_config("hsmc", EVENT_LOOP)
        .set("loop.deadline_budget_us=1");
    let mut socket = NotifySocket::bind(&ns);
    let mut daemon = spawn_notified_daemon(&ns, &config, &socket);
    let ready = socket
        .wait_for("READY=1", PATIENCE)
        .unwrap_or_else(|| panic!("no READY=1: {}", ns.read("daemon.err")));
    thread::sleep(Duration::from_millis(500));
    let idle = socket.pings_between(ready, Instant::now());
    assert!(idle.len() >= 2, "fed while idle: {idle:?}");

    let mut driver = ns.driver();
    let armed = drive_until_balancing(&mut driver, &ns);
    drive_for(&mut driver, Duration::from_millis(1200));
    let missed_end = Instant::now();
    // The interval that was open when balancing started may still end in a ping; none after.
    let starved = socket.pings_between(armed + Duration::from_millis(150), missed_end);
    println!(
        "balancing with every deadline missed: {} WATCHDOG=1 in {:.0} ms",
        starved.len(),
        ms(missed_end - armed - Duration::from_millis(150))
    );
    assert!(starved.is_empty(), "{starved:?}");

    // The samples stop: the daemon safe-stops, and waiting for a driver is healthy again.
    let quiet = Instant::now();
    thread::sleep(Duration::from_millis(700));
    let fed = socket.pings_between(quiet, Instant::now());
    println!(
        "safe-stopped, no driver: {} WATCHDOG=1 in 700 ms",
        fed.len()
    );
    assert!(fed.len() >= 3, "{fed:?}");

    sigterm(&daemon);
    let exit = terminate(&mut daemon, Duration::from_secs(10));
    let notes = socket.finish();
    assert_eq!(exit, Some(0), "{}", ns.read("daemon.err"));
    let starving_status = notes.iter().find(|n| {
        n.line.starts_with("STATUS=mode=Balancing") && n.line.ends_with("health=deadline-misses")
    });
    assert!(
        starving_status.is_some(),
        "no STATUS naming the misses: {:?}",
        notes
            .iter()
            .filter(|n| n.line.starts_with("STATUS="))
            .collect::<Vec<_>>()
    );
    let stderr = ns.read("daemon.err");
    assert!(stderr.contains("pings withheld"), "{stderr}");
}

/// The `motor_driver` example, built if needed, copied where any user can run it (the
/// workspace may sit below a directory only root can enter).
fn motor_driver_for_anyone(ns: &Namespace) -> PathBuf {
    let copy = ns.path("motor_driver");
    std::fs::copy(example("motor_driver"), &copy).expect("copy the example");
    std::fs::set_permissions(&copy, std::fs::Permissions::from_mode(0o755)).unwrap();
    std::fs::set_permissions(&ns.dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    copy
}

fn setpriv() -> Option<PathBuf> {
    ["/usr/bin/setpriv", "/bin/setpriv"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.exists())
}

fn run_motor_driver(example: &Path, ns: &Namespace, as_nobody: Option<&Path>) -> Output {
    let mut cmd = match as_nobody {
        Some(setpriv) => {
            let mut c = Command::new(setpriv);
            c.args(["--reuid=65534", "--regid=65534", "--clear-groups"])
                .arg(example);
            c
        }
        None => Command::new(example),
    };
    cmd.args([
        "--robot-name",
        &ns.robot,
        "--ipc-prefix",
        &ns.prefix,
        "--seconds",
        "1",
    ])
    .current_dir(&ns.dir)
    .stdin(Stdio::null())
    .output()
    .expect("the example runs")
}

fn cycles_now(monitor: &mut Monitor) -> u64 {
    // The newest telemetry after a fresh one arrived (10 Hz), so the count is current.
    let _ = monitor.wait_telemetry(Duration::from_millis(300));
    monitor
        .latest_telemetry()
        .ok()
        .flatten()
        .map_or(0, |t| t.counters.cycles)
}

#[test]
fn a_process_of_another_user_can_neither_connect_nor_inject_a_state() {
    // SAFETY: geteuid(2) cannot fail.
    let euid = unsafe { libc::geteuid() };
    if !precondition(
        euid == 0,
        &format!("root, to run a process under another uid (euid {euid})"),
    ) {
        return;
    }
    let setpriv = setpriv();
    if !precondition(setpriv.is_some(), "setpriv (util-linux)") {
        return;
    }
    let setpriv = setpriv.expect("checked above");
    let ns = Namespace::new("foreign");
    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    let example = motor_driver_for_anyone(&ns);
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let mut monitor = ns.monitor();
    ns.assert_daemon_up(&mut monitor);

    // The root path iceoryx2 created for the daemon passes the daemon's own check.
    let root = balanced::security::ipc_root(&ns.ipc());
    let mode = std::fs::metadata(&root).unwrap().permissions().mode() & 0o7777;
    println!("iceoryx2 root {} has mode {mode:04o}", root.display());
    assert_eq!(balanced::security::check_ipc_root(&root), Ok(()));

    let foreign = run_motor_driver(&example, &ns, Some(&setpriv));
    let stderr = String::from_utf8_lossy(&foreign.stderr);
    println!("as uid 65534: {}", stderr.trim());
    assert!(!foreign.status.success(), "uid 65534 connected: {stderr}");
    // It ran and failed in iceoryx2 (not, say, at exec): no node, so no port of any kind.
    assert!(
        stderr.contains("cannot create the iceoryx2 node") && stderr.contains("NodeCreation"),
        "{stderr}"
    );
    assert_eq!(
        cycles_now(&mut monitor),
        0,
        "the daemon counted samples from uid 65534"
    );

    // The same binary as the daemon's user connects and is answered: the check above could
    // have failed.
    let own = run_motor_driver(&example, &ns, None);
    let stdout = String::from_utf8_lossy(&own.stdout);
    println!("as the daemon's user: {}", stdout.trim());
    assert_success(&own);
    let fresh =
        count_after(&stdout, ": ").unwrap_or_else(|| panic!("no fresh count in {stdout:?}"));
    assert!(fresh > 0, "{stdout}");
    assert!(cycles_now(&mut monitor) > 0);
    ns.terminate_daemon(&mut daemon, "daemon");
}

#[test]
fn the_daemon_refuses_an_ipc_root_others_can_write_and_runs_on_its_own() {
    let ns = Namespace::new("insecure-root");
    let root = ns.path("iceoryx2");
    std::fs::create_dir(&root).unwrap();
    std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o777)).unwrap();
    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    assert_eq!(config.load().ipc.prefix, ns.prefix);
    let config = config.set(format!("ipc.root_path=\"{}\"", root.display()));

    let refused = Command::new(binary("balanced"))
        .args(config.args())
        .stdin(Stdio::null())
        .output()
        .expect("balanced runs");
    let stderr = String::from_utf8_lossy(&refused.stderr);
    println!("{}", stderr.trim());
    assert!(!refused.status.success(), "{stderr}");
    assert!(stderr.contains("insecure iceoryx2 root path"), "{stderr}");
    assert!(stderr.contains(&root.display().to_string()), "{stderr}");
    assert!(stderr.contains("mode 0777"), "{stderr}");
    assert!(stderr.contains("required:"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        std::fs::read_dir(&root).unwrap().next().is_none(),
        "nothing was created in the refused root"
    );

    // Owner-only, it runs.
    std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o700)).unwrap();
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let mut monitor = Monitor::builder(&ns.robot)
        .ipc(IpcSettings {
            root_path: Some(root.clone()),
            prefix: ns.prefix.clone(),
        })
        .create()
        .expect("the monitor connects");
    ns.assert_daemon_up(&mut monitor);
    ns.terminate_daemon(&mut daemon, "daemon");
}

/// A unit file's `Key=value` lines (continuations joined), in order, sections ignored.
fn unit_entries(path: &Path) -> Vec<(String, String)> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut joined = Vec::new();
    let mut pending = String::new();
    for line in text.lines() {
        let line = line.trim();
        if pending.is_empty() && (line.is_empty() || line.starts_with('#') || line.starts_with('['))
        {
            continue;
        }
        match line.strip_suffix('\\') {
            Some(head) => {
                pending.push_str(head);
                pending.push(' ');
            }
            None => {
                pending.push_str(line);
                joined.push(std::mem::take(&mut pending));
            }
        }
    }
    joined
        .iter()
        .map(|l| {
            let (k, v) = l
                .split_once('=')
                .unwrap_or_else(|| panic!("{}: {l:?} is not Key=value", path.display()));
            (
                k.to_owned(),
                v.split_whitespace().collect::<Vec<_>>().join(" "),
            )
        })
        .collect()
}

fn unit_value<'a>(entries: &'a [(String, String)], key: &str) -> &'a str {
    entries
        .iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.as_str())
        .unwrap_or_else(|| panic!("no {key}= in the unit"))
}

fn flag_value<'a>(command_line: &'a str, flag: &str) -> &'a str {
    let mut words = command_line.split(' ');
    words.find(|w| *w == flag);
    words
        .next()
        .unwrap_or_else(|| panic!("no {flag} in {command_line:?}"))
}

#[test]
fn the_service_units_agree_with_their_config_and_verify() {
    let dir = workspace().join("config/systemd");
    let daemon_unit = unit_entries(&dir.join("balanced.service"));
    let plant_unit = unit_entries(&dir.join("balance-plant.service"));
    let viewer_unit = unit_entries(&dir.join("balance-foxglove.service"));
    let odrive_unit = unit_entries(&dir.join("balance-odrive.service"));
    let bridge_unit = unit_entries(&dir.join("balance-zenoh.service"));

    // The config as installed (/etc/balanced with the robot and gains files beside it)
    // passes the daemon's own check.
    let ns = Namespace::new("units");
    let etc = ns.path("etc-balanced");
    std::fs::create_dir_all(etc.join("gains")).unwrap();
    std::fs::copy(dir.join("balanced.toml"), etc.join("balanced.toml")).unwrap();
    std::fs::copy(
        workspace().join("config/robot.toml"),
        etc.join("robot.toml"),
    )
    .unwrap();
    std::fs::copy(
        workspace().join("config/gains/default.toml"),
        etc.join("gains/default.toml"),
    )
    .unwrap();
    let check = Command::new(binary("balanced"))
        .arg("--check-config")
        .arg(etc.join("balanced.toml"))
        .output()
        .expect("balanced runs");
    assert_success(&check);
    let config = balanced::config::DaemonConfig::load(&etc.join("balanced.toml")).unwrap();

    // The daemon unit: notify, watchdog, restart, the config it checks and runs.
    assert_eq!(unit_value(&daemon_unit, "Type"), "notify");
    assert!(!unit_value(&daemon_unit, "WatchdogSec").is_empty());
    assert_eq!(unit_value(&daemon_unit, "Restart"), "on-failure");
    let config_path = "/etc/balanced/balanced.toml";
    assert!(unit_value(&daemon_unit, "ExecStart").ends_with(&format!("--config {config_path}")));
    assert!(unit_value(&daemon_unit, "ExecStartPre")
        .ends_with(&format!("--check-config {config_path}")));

    // Real time: the limits allow what the config asks for.
    let rtprio: u8 = unit_value(&daemon_unit, "LimitRTPRIO").parse().unwrap();
    assert!(rtprio >= config.rt.priority, "LimitRTPRIO {rtprio}");
    assert_eq!(unit_value(&daemon_unit, "LimitMEMLOCK"), "infinity");
    let affinity: Vec<usize> = unit_value(&daemon_unit, "CPUAffinity")
        .split(' ')
        .map(|c| c.parse().unwrap())
        .collect();
    let cpu = config
        .rt
        .cpu
        .expect("the service config pins the control thread");
    assert!(affinity.contains(&cpu), "rt.cpu {cpu} outside {affinity:?}");
    let plant_affinity: Vec<usize> = unit_value(&plant_unit, "CPUAffinity")
        .split(' ')
        .map(|c| c.parse().unwrap())
        .collect();
    assert!(
        plant_affinity.iter().all(|c| !affinity.contains(c)),
        "the driver shares a CPU with the daemon"
    );

    // One user, one owner-only runtime directory that holds the iceoryx2 root path, and no
    // capability at all: real time comes from the rlimits alone.
    for unit in [
        &daemon_unit,
        &plant_unit,
        &viewer_unit,
        &odrive_unit,
        &bridge_unit,
    ] {
        assert_eq!(unit_value(unit, "User"), "balanced");
        assert_eq!(unit_value(unit, "Group"), "balanced");
        assert_eq!(unit_value(unit, "RuntimeDirectory"), "balanced");
        assert_eq!(unit_value(unit, "RuntimeDirectoryMode"), "0700");
        assert_eq!(unit_value(unit, "RuntimeDirectoryPreserve"), "yes");
        assert_eq!(unit_value(unit, "CapabilityBoundingSet"), "");
        assert_eq!(unit_value(unit, "AmbientCapabilities"), "");
        assert_eq!(unit_value(unit, "PrivateUsers"), "yes");
        assert_eq!(unit_value(unit, "DevicePolicy"), "closed");
        // RemoveIPC=yes would delete the other units' segments (same user) at a stop.
        assert!(!unit.iter().any(|(k, _)| k == "RemoveIPC"));
        // It would make every thread FIFO at exec, not only the control thread.
        assert!(!unit.iter().any(|(k, _)| k == "CPUSchedulingPolicy"));
    }
    for unit in [&daemon_unit, &plant_unit, &odrive_unit] {
        assert_eq!(unit_value(unit, "LimitRTPRIO"), "90");
        assert_eq!(unit_value(unit, "LimitMEMLOCK"), "infinity");
        // RestrictRealtime=yes refuses SCHED_FIFO whatever the rlimit says.
        assert!(!unit.iter().any(|(k, _)| k == "RestrictRealtime"));
    }
    // A private /dev keeps the host's /dev/shm (systemd bind-mounts it in), so daemon and
    // simulated driver both take one and stay off the network; iceoryx2's events are
    // pathname AF_UNIX sockets, which cross network namespaces.
    for unit in [&daemon_unit, &plant_unit] {
        assert_eq!(unit_value(unit, "PrivateDevices"), "yes");
        assert_eq!(unit_value(unit, "PrivateNetwork"), "yes");
        assert_eq!(unit_value(unit, "RestrictAddressFamilies"), "AF_UNIX");
    }
    assert_eq!(unit_value(&viewer_unit, "PrivateDevices"), "yes");
    // The real driver: the host's network for CAN and the host's /dev, but only the IMU.
    assert_eq!(unit_value(&odrive_unit, "PrivateDevices"), "no");
    assert_eq!(
        unit_value(&odrive_unit, "DeviceAllow"),
        "/dev/iio:device0 r"
    );
    assert_eq!(
        unit_value(&odrive_unit, "RestrictAddressFamilies"),
        "AF_UNIX AF_CAN AF_NETLINK"
    );
    let root = config
        .ipc
        .root_path
        .clone()
        .expect("the service config sets root_path");
    assert!(root.starts_with("/run/balanced"), "{}", root.display());
    let plant_exec = unit_value(&plant_unit, "ExecStart");
    assert_eq!(Path::new(flag_value(plant_exec, "--ipc-root")), root);
    assert_eq!(flag_value(plant_exec, "--robot-name"), config.robot_name);
    assert_eq!(config.ipc.prefix, IpcSettings::DEFAULT_PREFIX);
    let scenario = flag_value(plant_exec, "--scenario");
    let shipped = workspace()
        .join("config/scenarios")
        .join(Path::new(scenario).file_name().unwrap());
    assert!(shipped.exists(), "{scenario} is not a shipped scenario");
    // The installed robot file, the same one the daemon's config names.
    assert_eq!(
        flag_value(plant_exec, "--robot"),
        "/etc/balanced/robot.toml"
    );
    assert!(unit_value(&plant_unit, "After").contains("balanced.service"));
    // The real driver relates to the daemon as the simulated one does.
    for key in ["Wants", "After"] {
        assert_eq!(unit_value(&odrive_unit, key), unit_value(&plant_unit, key));
    }
    let odrive_cpus = unit_value(&odrive_unit, "CPUAffinity");
    assert_eq!(odrive_cpus, unit_value(&plant_unit, "CPUAffinity"));
    // The live view and the fleet bridge: the daemon's robot and root, started after it, off
    // the control thread's CPU.
    for (unit, what) in [(&viewer_unit, "the viewer"), (&bridge_unit, "the bridge")] {
        let exec = unit_value(unit, "ExecStart");
        assert_eq!(Path::new(flag_value(exec, "--ipc-root")), root, "{what}");
        assert_eq!(
            flag_value(exec, "--robot-name"),
            config.robot_name,
            "{what}"
        );
        assert!(
            unit_value(unit, "After").contains("balanced.service"),
            "{what}"
        );
        assert!(
            unit_value(unit, "CPUAffinity")
                .split(' ')
                .all(|c| !affinity.contains(&c.parse().unwrap())),
            "{what} shares a CPU with the daemon"
        );
    }
    // The live view: loopback only.
    let viewer_exec = unit_value(&viewer_unit, "ExecStart");
    assert!(flag_value(viewer_exec, "--listen").starts_with("127.0.0.1:"));
    // The fleet bridge: its zenoh config from /etc/balanced, no real time, a firewall that
    // denies by default.
    let bridge_exec = unit_value(&bridge_unit, "ExecStart");
    assert!(flag_value(bridge_exec, "--zenoh-config").starts_with("/etc/balanced/"));
    assert_eq!(unit_value(&bridge_unit, "RestrictRealtime"), "yes");
    assert_eq!(unit_value(&bridge_unit, "IPAddressDeny"), "any");
    let plant_priority: u8 = flag_value(plant_exec, "--rt-priority").parse().unwrap();
    let plant_rtprio: u8 = unit_value(&plant_unit, "LimitRTPRIO").parse().unwrap();
    assert!(plant_priority <= plant_rtprio && plant_priority < config.rt.priority);

    // systemd's own reading of the units, in a scratch root that has the binaries where
    // ExecStart expects them (verify checks they exist) and the host's system units.
    let Some(analyze) = systemd_analyze("to verify the shipped units") else {
        return;
    };
    let host_units = ["/usr/lib/systemd/system", "/lib/systemd/system"]
        .iter()
        .map(Path::new)
        .find(|p| p.join("sysinit.target").exists());
    if !precondition(
        host_units.is_some(),
        "a systemd unit directory (/usr/lib/systemd/system), to verify the shipped units",
    ) {
        return;
    }
    let host_units = host_units.expect("checked above");
    let sysroot = ns.path("root");
    let bin = sysroot.join("usr/local/bin");
    let units = sysroot.join("etc/systemd/system");
    let system = sysroot.join("usr/lib/systemd/system");
    for d in [&bin, &units, &system] {
        std::fs::create_dir_all(d).unwrap();
    }
    for name in [
        "balanced",
        "balance-plant",
        "balance-foxglove",
        "balance-zenoh",
    ] {
        std::fs::copy(binary(name), bin.join(name)).unwrap();
    }
    // balance-odrive is not a binary of this build yet; verify checks only that ExecStart
    // names an executable, so any executable stands in for it.
    let odrive = profile_dir().join("balance-odrive");
    let stand_in = if odrive.exists() {
        odrive
    } else {
        binary("balanced")
    };
    std::fs::copy(stand_in, bin.join("balance-odrive")).unwrap();
    for entry in std::fs::read_dir(host_units).unwrap().flatten() {
        if entry.file_type().is_ok_and(|t| t.is_file()) {
            let _ = std::fs::copy(entry.path(), system.join(entry.file_name()));
        }
    }
    let mut verify = Command::new(&analyze);
    verify
        .arg(format!("--root={}", sysroot.display()))
        .arg("verify");
    for unit in shipped_units() {
        let name = unit.file_name().expect("a unit file");
        std::fs::copy(&unit, units.join(name)).unwrap();
        verify.arg(units.join(name));
    }
    let out = verify.output().expect("systemd-analyze runs");
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!(
        "systemd-analyze verify: {}",
        if said.is_empty() { "clean" } else { &said }
    );
    // verify exits 0 on unknown keys and only warns, so its output must be empty too.
    assert!(out.status.success() && said.trim().is_empty(), "{said}");
}

/// The most `systemd-analyze security` may say of a shipped unit: 1.5 is the top of its
/// "OK" band; the score is what the unit still may do, summed over what it was not denied.
const MAX_EXPOSURE: f64 = 1.5;

#[test]
fn every_shipped_unit_scores_at_most_1_5_in_systemd_analyze_security() {
    let Some(analyze) = systemd_analyze("to score the shipped units") else {
        return;
    };
    for unit in shipped_units() {
        // --threshold counts tenths (as .ci/run passes it): 15 fails a unit above 1.5.
        let out = Command::new(&analyze)
            .args(["security", "--offline=yes", "--no-pager"])
            .arg(format!("--threshold={}", (MAX_EXPOSURE * 10.0).round()))
            .arg(&unit)
            .output()
            .expect("systemd-analyze runs");
        let said = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        let name = unit.file_name().unwrap().to_string_lossy().into_owned();
        let score: f64 = said
            .lines()
            .find_map(|l| l.split_once(&format!("Overall exposure level for {name}: ")))
            .and_then(|(_, rest)| rest.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("{name}: no overall exposure level in:\n{said}"));
        println!("systemd-analyze security: {name} {score:.1}");
        assert!(
            score <= MAX_EXPOSURE,
            "{name} scores {score:.1}, above {MAX_EXPOSURE}:\n{said}"
        );
        assert!(
            out.status.success(),
            "{name} scores {score:.1} but --threshold failed it:\n{said}"
        );
    }
}

fn which(program: &str) -> Result<PathBuf, ()> {
    std::env::var_os("PATH")
        .iter()
        .flat_map(std::env::split_paths)
        .map(|dir| dir.join(program))
        .find(|p| p.is_file())
        .ok_or(())
}

/// The host's systemd-analyze, which a test needs `to` do what the precondition names;
/// `None` when the host has none and skipping is allowed.
fn systemd_analyze(to: &str) -> Option<PathBuf> {
    let analyze = which("systemd-analyze");
    precondition(analyze.is_ok(), &format!("systemd-analyze, {to}")).then(|| analyze.unwrap())
}
