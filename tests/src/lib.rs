//! Helpers for the cross-process tests: where the binaries are, a private iceoryx2 namespace
//! per test, and the daemon's command line for it: the shipped config/balanced.toml with
//! `--set` overrides, so that the tests run the file that ships rather than a copy of it. Every test runs real processes over real
//! iceoryx2; the namespace (prefix + robot name) keeps parallel tests from seeing each other.
//!
//! What more than one test file does lives here, so that every test says the same thing the
//! same way: [`process`] starts, signals and reaps processes, [`drive`] plays the motor
//! driver's side of the protocol, [`hostile`] a process that speaks raw iceoryx2,
//! [`trace_view`] watches every cycle as a viewer does, [`python`] gives the independent
//! readers, [`hardware`] runs the daemon with `balance-odrive` against the emulated ODrive
//! axes and IIO IMU and reads the emulator's logs, [`fleet`] starts robots with their zenoh
//! bridges and the desk's router, [`foxglove_ws`] is a Foxglove viewer's client.

pub mod drive;
pub mod fleet;
pub mod foxglove_ws;
pub mod hardware;
pub mod hostile;
pub mod process;
pub mod python;
pub mod trace_view;

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Once;
use std::time::Duration;

use balance_client::discovery::remove_ipc_files;
use balance_client::{Driver, Monitor};

pub use process::{assert_success, sigkill, sigterm, terminate, LogsIn, Reaped};

/// The on-state trigger with the event wait: the daemon's default loop, as `--set` overrides.
pub const EVENT_LOOP: &[&str] = &["loop.trigger=on-state", "loop.wait=event"];

/// The loop of a lockstep run: [`EVENT_LOOP`] on the plant's simulated clock, with a stale
/// limit that a loaded machine does not reach. On that clock the daemon takes a wall-clock
/// silence of `loop.event_timeout_ms` for a dead plant and stops (SafeStop, StaleSamples);
/// the default 100 ms is shorter than a debug plant is descheduled on a loaded two-core
/// machine (a SIGSTOP of 150 ms reproduces the failure, and it was seen beside two CPU hogs).
/// These runs check the numbers, not the timing: 2 s, the plant's own lockstep timeout.
pub const LOCKSTEP_LOOP: &[&str] = &[
    "loop.trigger=on-state",
    "loop.wait=event",
    "loop.clock=simulated",
    "loop.event_timeout_ms=2000",
];

/// Every log a daemon run can leave for a test to read back, as the `outputs` of
/// [`Namespace::spawn_daemon_writing`]: the CSV record of every cycle, the latency interval
/// log and the JSON exit report.
pub const RUN_LOGS: [(&str, &str); 3] = [
    ("--record", "cycles.csv"),
    ("--hlog", "latency.hlog"),
    ("--report-json", "report.json"),
];

/// How long a test waits for something that takes milliseconds when the machine is idle.
pub const PATIENCE: Duration = Duration::from_secs(10);

/// Which build the printed times are for: startup times differ several-fold between them.
pub const BUILD: &str = if cfg!(debug_assertions) {
    "debug build"
} else {
    "release build"
};

/// The environment variable that lets a test whose host lacks something it needs (root, a
/// tool) pass without running. Unset, such a test fails, naming what is missing: a test that
/// passed silently because it could not run would prove nothing while looking green.
pub const ALLOW_SKIP: &str = "BALANCE_ALLOW_SKIP";

/// Whether a test may go on: true when `present`; otherwise false if [`ALLOW_SKIP`] is set
/// (the caller returns, having printed why), and a failure naming `missing` if it is not.
pub fn precondition(present: bool, missing: &str) -> bool {
    if present {
        return true;
    }
    if std::env::var_os(ALLOW_SKIP).is_some_and(|v| !v.is_empty()) {
        println!("skipped ({ALLOW_SKIP} is set): {missing}");
        return false;
    }
    panic!(
        "this host lacks what the test needs: {missing}. Install it (README.md, \
         \"Prerequisites\"), or set {ALLOW_SKIP}=1 to skip such tests knowingly"
    );
}

/// The turn of one test among those of its test binary that must not share the machine's two
/// cores (each runs a real-time daemon and a 1 kHz driver). A test that failed while holding
/// it does not block the rest. Every test binary links its own copy of this crate, so the
/// turns are per binary; cargo runs the binaries one after another.
pub fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

/// A process's output as text.
pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// The whole number after the first `before` in `text`, up to the next space: a count in a
/// program's summary line.
pub fn count_after(text: &str, before: &str) -> Option<u64> {
    text.split(before)
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
}

/// A duration in milliseconds, for the `timing:` lines the tests print.
pub fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A shipped config file.
pub fn config_file(relative: &str) -> PathBuf {
    workspace().join("config").join(relative)
}

/// Every systemd unit in config/systemd, sorted, so that a unit added there is checked too.
pub fn shipped_units() -> Vec<PathBuf> {
    let mut units: Vec<PathBuf> = std::fs::read_dir(config_file("systemd"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "service"))
        .collect();
    units.sort();
    assert!(units.len() >= 4, "{units:?}");
    units
}

/// `target/<profile>`, where cargo puts the workspace binaries these tests run.
pub fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary knows its path");
    exe.parent()
        .and_then(Path::parent)
        .expect("test binaries live in target/<profile>/deps")
        .to_path_buf()
}

/// Builds every binary and example of the workspace, once per test binary, in the profile
/// these tests were built in, so that they land in [`profile_dir`] beside the binaries the
/// tests already run.
///
/// Why these targets and no others: cargo resolves dependency features per command, and
/// `cargo test --workspace` resolves them for the whole workspace with its dev-dependencies.
/// `build --workspace --bins --examples` is the one build that resolves them the same way
/// (examples may use dev-dependencies), so under the README's test command it finds every
/// dependency built and compiles only the binaries `cargo test` had no use for (those of the
/// packages without integration tests: balance-zenoh's, balance-foxglove's, about 8 s).
/// Selecting packages (`-p`) or bins (`--bin`) resolves other features and recompiled about
/// 150 dependencies, 2 GB each time, beside the test build: the disk a CI run ran out of.
pub fn build_workspace_binaries() {
    static BUILT: Once = Once::new();
    BUILT.call_once(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut build = Command::new(cargo);
        build
            .current_dir(workspace())
            .args(["build", "--workspace", "--bins", "--examples"]);
        // `cargo test` gives a test binary the package's variables (CARGO_PKG_NAME,
        // CARGO_MANIFEST_DIR, ...). A build script that tracks one (ring's, under zenoh) would
        // see it change from a plain `cargo build` and rerun, rebuilding zenoh and every binary
        // above it on each test run: build with the environment a plain `cargo build` has.
        for (key, _) in std::env::vars_os() {
            let key = key.to_string_lossy();
            if key.starts_with("CARGO_PKG_")
                || key.starts_with("CARGO_MANIFEST_")
                || [
                    "CARGO_CRATE_NAME",
                    "CARGO_BIN_NAME",
                    "CARGO_PRIMARY_PACKAGE",
                    "CARGO_TARGET_TMPDIR",
                ]
                .contains(&&*key)
            {
                build.env_remove(&*key);
            }
        }
        if profile_dir().file_name().is_some_and(|n| n == "release") {
            build.arg("--release");
        }
        let status = build.status().expect("cargo runs");
        assert!(
            status.success(),
            "cargo build --workspace --bins --examples failed"
        );
    });
}

/// The path of a workspace binary, built by [`build_workspace_binaries`] if `cargo test` did
/// not build it already (it does for `cargo test --workspace`; not for `cargo test -p
/// balance-tests`).
pub fn binary(name: &str) -> PathBuf {
    build_workspace_binaries();
    let path = profile_dir().join(name);
    assert!(path.exists(), "{} was not built", path.display());
    path
}

/// The path of a workspace example (`client-lib/examples/motor_driver.rs` is
/// `example("motor_driver")`), built as [`binary`] builds binaries.
pub fn example(name: &str) -> PathBuf {
    build_workspace_binaries();
    let path = profile_dir().join("examples").join(name);
    assert!(path.exists(), "{} was not built", path.display());
    path
}

/// A private namespace: a temp directory, an iceoryx2 prefix and a robot name of its own.
///
/// Dropping it removes what iceoryx2 leaves of the namespace in the default root (the
/// per-prefix `global_mgmt` segment in /dev/shm survives even a clean shutdown, and a
/// SIGKILLed process leaves its files until someone reaps them), so that repeated runs do
/// not fill /dev/shm; `BALTEST_KEEP=1` keeps those files for inspection. Bind it before
/// anything that starts a process, so that it is dropped after every process of the test is
/// gone. The temp directory is kept when the test fails, for its logs.
pub struct Namespace {
    pub dir: PathBuf,
    pub prefix: String,
    pub robot: String,
    /// The [`one_at_a_time`] turn of [`Namespace::one_at_a_time`]: a field drops after
    /// `Drop::drop`, so the next test starts only once this one's files are gone.
    turn: Option<std::sync::MutexGuard<'static, ()>>,
}

static COUNTER: AtomicU32 = AtomicU32::new(0);

impl Namespace {
    pub fn new(test: &str) -> Namespace {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let dir = std::env::temp_dir().join(format!("balanced-test-{pid}-{n}-{test}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        Namespace {
            dir,
            prefix: format!("t{pid}x{n}_"),
            robot: format!("{test}-{n}").replace('_', "-"),
            turn: None,
        }
    }

    /// [`Namespace::new`] holding the test's [`one_at_a_time`] turn for as long as it lives.
    pub fn one_at_a_time(test: &str) -> Namespace {
        let turn = one_at_a_time();
        let mut ns = Namespace::new(test);
        ns.turn = Some(turn);
        ns
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Writes `contents` to the namespace's file `name` and returns its path.
    pub fn write(&self, name: &str, contents: impl AsRef<[u8]>) -> PathBuf {
        let path = self.path(name);
        std::fs::write(&path, contents).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        path
    }

    /// The iceoryx2 settings a test-side port needs.
    pub fn ipc(&self) -> balance_client::IpcSettings {
        balance_client::IpcSettings::with_prefix(self.prefix.clone())
    }

    /// A motor driver of this namespace's robot, with the default 20 ms command timeout.
    pub fn driver(&self) -> Driver {
        Driver::builder(&self.robot)
            .ipc(self.ipc())
            .create()
            .expect("the driver connects")
    }

    /// A monitor of this namespace's robot: telemetry and operator requests.
    pub fn monitor(&self) -> Monitor {
        Monitor::builder(&self.robot)
            .ipc(self.ipc())
            .create()
            .expect("the monitor connects")
    }

    /// The daemon's configuration for this namespace: the shipped config/balanced.toml with
    /// this robot name and prefix, the given controller and `[loop]` overrides (`KEY=VALUE`
    /// of `--set`), auto-arm, 1 kHz, and SCHED_FIFO 10 without mlockall (so that tests run
    /// beside each other and without root's memory limits).
    pub fn daemon_config(&self, controller: &str, loop_sets: &[&str]) -> DaemonSetup {
        let mut setup = DaemonSetup {
            file: config_file("balanced.toml"),
            sets: Vec::new(),
        }
        .set(format!("robot_name=\"{}\"", self.robot))
        .set(format!("controller=\"{controller}\""))
        .set("auto_arm=true")
        .set("loop.rate_hz=1000");
        for set in loop_sets {
            setup = setup.set(*set);
        }
        setup
            .set("rt.priority=10")
            .set("rt.lock_memory=false")
            .set(format!("ipc.prefix=\"{}\"", self.prefix))
    }

    /// The daemon's command line with `config`, its stdout and stderr in `<log>.out` and
    /// `<log>.err` of the namespace; for the tests that add flags or environment of their own.
    pub fn daemon_command(&self, config: &DaemonSetup, log: &str) -> Command {
        let mut cmd = Command::new(binary("balanced"));
        cmd.args(config.args()).logs_in(self, log);
        cmd
    }

    /// Start the daemon with `config` and extra flags; its output goes to `daemon.out` and
    /// `daemon.err`.
    pub fn spawn_daemon(&self, config: &DaemonSetup, extra: &[&str]) -> Reaped {
        self.spawn_named_daemon(config, extra, "daemon")
    }

    /// [`Namespace::spawn_daemon`] with, for each `(flag, name)` of `outputs`, the flag and
    /// the path of the namespace's file `name` (`("--hlog", "latency.hlog")`): the files a
    /// test reads back after the run. Returns the daemon and those paths, in order.
    pub fn spawn_daemon_writing<const N: usize>(
        &self,
        config: &DaemonSetup,
        outputs: [(&str, &str); N],
    ) -> (Reaped, [PathBuf; N]) {
        let paths = outputs.map(|(_, name)| self.path(name));
        let mut args = Vec::with_capacity(2 * N);
        for ((flag, _), path) in outputs.iter().zip(&paths) {
            args.push(*flag);
            args.push(path.to_str().expect("the namespace's paths are UTF-8"));
        }
        (self.spawn_daemon(config, &args), paths)
    }

    /// [`Namespace::spawn_daemon`] with its output in `<log>.out` / `<log>.err`, so that a
    /// restarted or second daemon does not overwrite the first one's log.
    pub fn spawn_named_daemon(&self, config: &DaemonSetup, extra: &[&str], log: &str) -> Reaped {
        let child = self
            .daemon_command(config, log)
            .args(extra)
            .spawn()
            .expect("balanced starts");
        Reaped(child)
    }

    /// SIGTERMs a daemon and asserts the clean shutdown every test ends with: exit code 0
    /// within 10 s, by when the report and the logs are written. `log` names its log files,
    /// whose stderr is the failure message.
    #[track_caller]
    pub fn terminate_daemon(&self, daemon: &mut Child, log: &str) {
        self.terminate_cleanly(daemon, log, Duration::from_secs(10));
    }

    /// SIGTERMs any process of the test and asserts that it exits 0 within `within`; `log`
    /// names its log files, whose stderr is the failure message.
    #[track_caller]
    pub fn terminate_cleanly(&self, child: &mut Child, log: &str, within: Duration) {
        let exit = terminate(child, within);
        assert_eq!(exit, Some(0), "{log}: {}", self.read(&format!("{log}.err")));
    }

    /// The plant process with this namespace's robot and prefix.
    pub fn plant(&self, scenario: &str, mode: &str, out: &Path) -> Command {
        let mut cmd = Command::new(binary("balance-plant"));
        cmd.current_dir(workspace())
            .arg("--scenario")
            .arg(config_file(&format!("scenarios/{scenario}")))
            .args([
                "--mode",
                mode,
                "--robot-name",
                &self.robot,
                "--ipc-prefix",
                &self.prefix,
            ])
            .arg("--out")
            .arg(out);
        cmd
    }

    /// A realtime plant of `scenario` for a minute, `extra` added, at SCHED_FIFO 5 (below the
    /// daemon's 10, as a hardware driver runs: at normal priority a busy machine delays the
    /// plant itself past the stale limit); its trajectory in `<log>.csv` and its output in
    /// `<log>.out` / `<log>.err`.
    pub fn spawn_plant_for_a_minute(&self, scenario: &str, log: &str, extra: &[&str]) -> Reaped {
        Reaped(
            self.plant(scenario, "realtime", &self.path(&format!("{log}.csv")))
                .args(["--duration", "60", "--rt-priority", "5"])
                .args(extra)
                .logs_in(self, log)
                .spawn()
                .expect("balance-plant starts"),
        )
    }

    /// A realtime plant of paper-nominal for `seconds` at SCHED_FIFO 5, its trajectory in
    /// `plant.csv` and its stderr in `plant.err`: the driver of the tests that watch a robot
    /// balance while something else happens.
    pub fn spawn_realtime_plant(&self, seconds: u32) -> Reaped {
        Reaped(
            self.plant("paper-nominal.toml", "realtime", &self.path("plant.csv"))
                .args(["--duration", &seconds.to_string(), "--rt-priority", "5"])
                .stdout(Stdio::null())
                .stderr(std::fs::File::create(self.path("plant.err")).unwrap())
                .spawn()
                .expect("the plant starts"),
        )
    }

    /// Runs the daemon with `config` against a plant run of `scenario` in `mode` (with
    /// `plant_args`) to the plant's end, then SIGTERMs the daemon. The closed-loop tests
    /// judge the run by its logs, so this asserts first that both processes exited cleanly
    /// (with the plant's and the daemon's stderr if not): a log cut by a crash proves nothing.
    #[track_caller]
    pub fn run_with_plant(
        &self,
        config: &DaemonSetup,
        scenario: &str,
        mode: &str,
        plant_args: &[&str],
    ) -> PlantRun {
        self.run_with_plant_recording(config, "cycles.csv", &[], scenario, mode, plant_args)
    }

    /// [`Namespace::run_with_plant`] with the daemon's `--record` in `record_file` of the
    /// namespace (its extension picks the format) and `daemon_args` added.
    #[track_caller]
    pub fn run_with_plant_recording(
        &self,
        config: &DaemonSetup,
        record_file: &str,
        daemon_args: &[&str],
        scenario: &str,
        mode: &str,
        plant_args: &[&str],
    ) -> PlantRun {
        let record = self.path(record_file);
        let record_arg = record.display().to_string();
        let report_json = self.path("report.json");
        let report_arg = report_json.display().to_string();
        let mut args = vec!["--record", &record_arg, "--report-json", &report_arg];
        args.extend_from_slice(daemon_args);
        let mut daemon = self.spawn_daemon(config, &args);
        let csv = self.path("plant.csv");
        let plant = self
            .plant(scenario, mode, &csv)
            .args(plant_args)
            .output()
            .expect("balance-plant runs");
        let daemon_exit = terminate(&mut daemon, Duration::from_secs(10));
        assert!(
            plant.status.success(),
            "plant failed: {}\ndaemon: {}",
            String::from_utf8_lossy(&plant.stderr),
            self.read("daemon.err")
        );
        assert_eq!(daemon_exit, Some(0), "daemon: {}", self.read("daemon.err"));
        PlantRun {
            csv,
            record,
            stdout: String::from_utf8_lossy(&plant.stdout).into_owned(),
            report: self.read("daemon.out"),
            daemon_log: self.read("daemon.err"),
            exit_report: balanced::stats::ExitReport::read_json(&report_json)
                .unwrap_or_else(|e| panic!("{}: {e}", report_json.display())),
        }
    }

    /// balance-sim's trajectory of `controller` on the paper's nominal scenario (20 s), run
    /// into `sim/` of the namespace: what a lockstep run of the daemon must reproduce.
    pub fn simulated_trajectory(&self, controller: &str) -> PathBuf {
        let dir = self.path("sim");
        let sim = Command::new(binary("balance-sim"))
            .current_dir(workspace())
            .args(["run", "--controller", controller, "--scenario"])
            .arg(config_file("scenarios/paper-nominal.toml"))
            .arg("--out")
            .arg(&dir)
            .output()
            .expect("balance-sim runs");
        assert_success(&sim);
        dir.join(format!("{controller}.csv"))
    }

    /// `balancectl` for this namespace's robot and prefix, run to its end.
    pub fn balancectl(&self, args: &[&str]) -> Output {
        Command::new(binary("balancectl"))
            .args(["--robot-name", &self.robot, "--ipc-prefix", &self.prefix])
            .args(args)
            .stdin(Stdio::null())
            .output()
            .expect("balancectl runs")
    }

    /// `balancectl bringup --wheels-off-ground`, its exit code and output printed for the
    /// test's log.
    pub fn bringup_wheels_off_ground(&self) -> Output {
        let out = self.balancectl(&["bringup", "--wheels-off-ground"]);
        println!(
            "balancectl bringup (exit {:?}):\n{}{}",
            out.status.code(),
            text(&out.stdout),
            text(&out.stderr)
        );
        out
    }

    /// The daemon's `balancectl status --json` object, or `None` when no daemon answered.
    pub fn status_json(&self) -> Option<serde_json::Value> {
        let out = self.balancectl(&["status", "--json"]);
        out.status
            .success()
            .then(|| serde_json::from_slice(&out.stdout).ok())
            .flatten()
    }

    /// Asserts that an example driver's stderr has the one "never balanced" line for this
    /// robot, naming a mode that needs `arm` and the exact `balancectl … arm` that fixes it,
    /// and returns that command's words after `balancectl`. The daemon is disarmed when the
    /// previous driver ended its session, or in a stale stop when its last sample came late.
    #[track_caller]
    pub fn assert_arm_hint(&self, stderr: &str) -> Vec<String> {
        let hints: Vec<&str> = stderr
            .lines()
            .filter(|l| l.contains("never balanced"))
            .collect();
        assert_eq!(hints.len(), 1, "one line: {stderr}");
        let hint = hints[0];
        assert!(hint.starts_with("motor_driver: "), "{hint}");
        assert!(hint.contains(&format!("robot {:?}", self.robot)), "{hint}");
        assert!(
            hint.contains("mode as last seen: Disarmed")
                || hint.contains("mode as last seen: SafeStop, fault "),
            "{hint}"
        );
        let fix = format!(
            "balancectl --robot-name {} --ipc-prefix {} arm",
            self.robot, self.prefix
        );
        assert!(hint.ends_with(&format!("run `{fix}`")), "{hint}");
        fix.split_whitespace().skip(1).map(String::from).collect()
    }

    /// Asserts that the daemon is up: `monitor` gets its telemetry within [`PATIENCE`].
    #[track_caller]
    pub fn assert_daemon_up(&self, monitor: &mut Monitor) {
        assert!(
            monitor.wait_telemetry(PATIENCE).unwrap().is_some(),
            "the daemon is not up: {}",
            self.read("daemon.err")
        );
    }

    /// An example driver run three times by `run` against a daemon of this namespace (hsmc,
    /// the event loop, up before the first run and stopped cleanly after the last), as a new
    /// user runs it. The first run balances (the daemon starts armed: auto_arm). The second,
    /// at once, is a new session of a daemon that stopped safely when the first went silent:
    /// answered with zero current, it must exit with `never_balanced` (the example's exit code
    /// for that) and print the hint of [`Namespace::assert_arm_hint`]. Typed as printed, the
    /// command the hint names is accepted, and the third run balances. `first_stdout` and
    /// `second_stdout` check what the example printed on those runs.
    #[track_caller]
    pub fn assert_example_runs_again_after_arm(
        &self,
        never_balanced: i32,
        mut run: impl FnMut() -> Output,
        first_stdout: impl FnOnce(&str),
        second_stdout: impl FnOnce(&str),
    ) {
        let config = self.daemon_config("hsmc", EVENT_LOOP);
        let mut daemon = self.spawn_daemon(&config, &[]);
        let mut monitor = self.monitor();
        self.assert_daemon_up(&mut monitor);

        let first = run();
        self.assert_example_balanced("first run", &first);
        first_stdout(&text(&first.stdout));

        let second = run();
        let (stdout, stderr) = (text(&second.stdout), text(&second.stderr));
        println!("second run: {}\n{}", stdout.trim(), stderr.trim());
        assert_eq!(
            second.status.code(),
            Some(never_balanced),
            "{stdout}{stderr}\ndaemon: {}",
            self.read("daemon.err")
        );
        second_stdout(&stdout);
        let fix = self.assert_arm_hint(&stderr);

        let arm = Command::new(binary("balancectl"))
            .args(&fix)
            .stdin(Stdio::null())
            .output()
            .expect("balancectl runs");
        assert_success(&arm);
        self.assert_example_balanced("after arm", &run());
        self.terminate_daemon(&mut daemon, "daemon");
    }

    /// Prints an example driver's summary as `label` and asserts that the run balanced
    /// (exit 0), with its stderr and the daemon's if not.
    #[track_caller]
    fn assert_example_balanced(&self, label: &str, out: &Output) {
        println!("{label}: {}", text(&out.stdout).trim());
        assert!(
            out.status.success(),
            "{}\ndaemon: {}",
            text(&out.stderr),
            self.read("daemon.err")
        );
    }

    pub fn read(&self, name: &str) -> String {
        std::fs::read_to_string(self.path(name)).unwrap_or_default()
    }
}

impl Drop for Namespace {
    fn drop(&mut self) {
        if std::env::var_os("BALTEST_KEEP").is_none() {
            remove_ipc_files(|name| name.starts_with(&self.prefix));
        }
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// A daemon's configuration as its command line: a config file and `--set KEY=VALUE`
/// overrides, applied in order (a later one wins).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DaemonSetup {
    /// The config file (`--config`).
    pub file: PathBuf,
    /// The `KEY=VALUE` of every `--set`, in order.
    pub sets: Vec<String>,
}

impl DaemonSetup {
    /// Adds `--set KEY=VALUE`.
    pub fn set(mut self, key_value: impl Into<String>) -> DaemonSetup {
        self.sets.push(key_value.into());
        self
    }

    /// `--config FILE --set KEY=VALUE …`.
    pub fn args(&self) -> Vec<OsString> {
        let mut args = vec![OsString::from("--config"), self.file.clone().into()];
        for set in &self.sets {
            args.push("--set".into());
            args.push(set.into());
        }
        args
    }

    /// The configuration the daemon will run, loaded as the daemon loads it, for a test to
    /// check what it configured.
    pub fn load(&self) -> balanced::config::DaemonConfig {
        let sets: Vec<balanced::config::SetOverride> = self
            .sets
            .iter()
            .map(|set| balanced::config::SetOverride::parse(set).unwrap_or_else(|e| panic!("{e}")))
            .collect();
        balanced::config::DaemonConfig::load_with(&self.file, &sets)
            .unwrap_or_else(|e| panic!("{e}"))
    }
}

/// What a finished [`Namespace::run_with_plant`] left behind.
pub struct PlantRun {
    /// The plant's log, one row per step.
    pub csv: PathBuf,
    /// The daemon's `--record` of every cycle.
    pub record: PathBuf,
    /// The plant's summary.
    pub stdout: String,
    /// The daemon's report, printed at its shutdown.
    pub report: String,
    /// The daemon's stderr: its set-up lines and every transition.
    pub daemon_log: String,
    /// The same report as the daemon wrote it for programs (`--report-json`).
    pub exit_report: balanced::stats::ExitReport,
}

/// A CSV as a header and rows of strings.
pub fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap_or_default()
        .split(',')
        .map(String::from)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header, rows)
}
