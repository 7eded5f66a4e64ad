//! The real-robot chain on emulated hardware: `balanced` ⇄ `balance-odrive` ⇄ `balance-plant
//! --mode hardware` (two ODrive axes on the userspace CAN bus, an IIO IMU), each test with its
//! own copy of config/hardware/emulated.toml (its bus socket, IIO tree and FIFO under the
//! namespace's temp dir, and the `[faults]` it asks for), and readers for what the run leaves
//! behind: the emulator's `--hardware-log` (frames.csv, axes.csv, truth.csv), its trajectory,
//! and the driver's `--estimate-log`.
//!
//! Every time in those logs is CLOCK_MONOTONIC ns, the clock of
//! [`balance_client::clock::monotonic_now_ns`], so a test can place its own signals (a
//! `kill -9`, a SIGSTOP) among the frames the axes saw.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use balance_client::Mode;
pub use balance_plant::hardware::truth_log::{self, TruthRow};

use crate::drive::telemetry_until;
use crate::{
    binary, config_file, read_csv, terminate, workspace, LogsIn, Namespace, Reaped, PATIENCE,
};

/// The `[faults]` of a test's hardware file; `Faults::default()` is healthy hardware.
#[derive(Debug, Clone, Copy, Default)]
pub struct Faults {
    /// From this time after the emulator's start the bus carries nothing, s.
    pub cut_bus_at_s: Option<f64>,
    /// (time after the emulator's start s, node, ODrive error bits): the axis latches them.
    pub axis_error: Option<(f64, u8, u32)>,
    /// "left" or "right": that motor is wired backwards.
    pub reversed_motor: Option<&'static str>,
}

/// One test's emulated hardware: where its files are.
pub struct Hardware {
    /// The test's hardware file (`--hardware`).
    pub file: PathBuf,
    /// The bus socket (`can.bus = "unix:…"` of the driver).
    pub can: PathBuf,
    /// The IIO device directory the emulator creates (`imu.device_dir`).
    pub device_dir: PathBuf,
    /// The FIFO standing in for /dev/iio:deviceN (`imu.buffer`).
    pub buffer: PathBuf,
    /// `--hardware-log DIR`.
    pub log_dir: PathBuf,
    /// The emulator's `--out`: the true state per step after the release.
    pub trajectory: PathBuf,
    /// The driver's `--estimate-log`.
    pub estimate: PathBuf,
    /// The driver's `--report-json`.
    pub driver_report: PathBuf,
}

impl Hardware {
    /// Writes `ns`'s copy of config/hardware/emulated.toml: the shipped file with this test's
    /// paths and `faults`, so that what the tests run is what ships.
    pub fn new(ns: &Namespace, faults: &Faults) -> Hardware {
        let emu = ns.path("emu");
        std::fs::create_dir_all(&emu).expect("emulator dir");
        let hw = Hardware {
            file: ns.path("hardware.toml"),
            can: emu.join("can0.sock"),
            device_dir: emu.join("iio").join("iio:device0"),
            buffer: emu.join("iio-buffer"),
            log_dir: ns.path("hwlog"),
            trajectory: ns.path("trajectory.csv"),
            estimate: ns.path("estimate.csv"),
            driver_report: ns.path("driver.json"),
        };
        let shipped = config_file("hardware/emulated.toml");
        let text = std::fs::read_to_string(&shipped).expect("config/hardware/emulated.toml");
        let mut table: toml::Table = text.parse().expect("the shipped hardware file is TOML");
        let section = |table: &mut toml::Table, name: &str| -> toml::Table {
            table
                .remove(name)
                .and_then(|v| v.as_table().cloned())
                .unwrap_or_else(|| panic!("{}: no [{name}]", shipped.display()))
        };
        let mut can = section(&mut table, "can");
        can.insert("path".into(), path_value(&hw.can));
        table.insert("can".into(), can.into());
        let mut imu = section(&mut table, "imu");
        imu.insert("dir".into(), path_value(&emu.join("iio")));
        imu.insert("buffer".into(), path_value(&hw.buffer));
        table.insert("imu".into(), imu.into());
        let mut f = toml::Table::new();
        if let Some(at) = faults.cut_bus_at_s {
            f.insert("cut_bus_at_s".into(), at.into());
        }
        if let Some((at, node, code)) = faults.axis_error {
            f.insert("axis_error_at_s".into(), at.into());
            f.insert("axis_error_node".into(), i64::from(node).into());
            f.insert("axis_error_code".into(), i64::from(code).into());
        }
        if let Some(side) = faults.reversed_motor {
            f.insert("reversed_motor".into(), side.into());
        }
        if !f.is_empty() {
            table.insert("faults".into(), f.into());
        }
        std::fs::write(&hw.file, toml::to_string(&table).expect("serialisable")).unwrap();
        hw
    }

    /// The emulator for `scenario` (a file of config/scenarios), `duration_s` of plant time
    /// after the release, `extra` flags; its stdout and stderr in `emulator.out` / `.err`.
    /// It runs at SCHED_FIFO 20, above the daemon's 10 and the driver's 8: it is the hardware,
    /// and hardware is never descheduled. At normal priority, and at 5 beside other tests'
    /// real-time processes on this shared two-core machine, it stalled for 11-19 ms, which
    /// the driver rightly took for a dead bus (encoders older than its 10 ms sensor timeout):
    /// it stopped the axes and the robot fell. It needs about 5 % of a core.
    pub fn spawn_emulator(
        &self,
        ns: &Namespace,
        scenario: &str,
        duration_s: f64,
        extra: &[&str],
    ) -> Reaped {
        let child = Command::new(binary("balance-plant"))
            .current_dir(workspace())
            .args(["--mode", "hardware", "--hardware"])
            .arg(&self.file)
            .arg("--scenario")
            .arg(config_file(&format!("scenarios/{scenario}")))
            .arg("--out")
            .arg(&self.trajectory)
            .args(["--duration", &duration_s.to_string()])
            .arg("--hardware-log")
            .arg(&self.log_dir)
            .args(["--rt-priority", "20"])
            .args(extra)
            .logs_in(ns, "emulator")
            .spawn()
            .expect("balance-plant starts");
        let emulator = Reaped(child);
        self.wait_for_device(ns);
        emulator
    }

    /// Waits until the emulator has made its IIO tree (the last of it is the timestamp
    /// channel's type file; the FIFO and the bus socket come before it), so that the driver,
    /// which reads the tree once at its start, finds all of it.
    fn wait_for_device(&self, ns: &Namespace) {
        let last = self.device_dir.join("scan_elements/in_timestamp_type");
        let deadline = Instant::now() + PATIENCE;
        while !std::fs::read_to_string(&last).is_ok_and(|t| t.ends_with('\n')) {
            assert!(
                Instant::now() < deadline,
                "the emulator never made {}: {}",
                last.display(),
                ns.read("emulator.err")
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// The `--set` overrides that point config/odrive.toml at this namespace and hardware,
    /// and run its loop at SCHED_FIFO 8 (below the daemon's 10), as on a robot.
    pub fn driver_sets(&self, ns: &Namespace) -> Vec<String> {
        vec![
            "rt.priority=8".to_owned(),
            format!("robot_name={:?}", ns.robot),
            format!("ipc.prefix={:?}", ns.prefix),
            format!("can.bus={:?}", format!("unix:{}", self.can.display())),
            format!("imu.device_dir={:?}", self.device_dir.display().to_string()),
            format!("imu.buffer={:?}", self.buffer.display().to_string()),
        ]
    }

    /// `balance-odrive --config config/odrive.toml` for this namespace and hardware, for
    /// `seconds`, with the estimate log and the JSON report; its stderr in `driver.err`.
    pub fn spawn_driver(&self, ns: &Namespace, seconds: f64) -> Reaped {
        let mut cmd = Command::new(binary("balance-odrive"));
        cmd.arg("--config").arg(config_file("odrive.toml"));
        for set in self.driver_sets(ns) {
            cmd.arg("--set").arg(set);
        }
        let child = cmd
            .args(["--seconds", &seconds.to_string()])
            .arg("--estimate-log")
            .arg(&self.estimate)
            .arg("--report-json")
            .arg(&self.driver_report)
            .logs_in(ns, "driver")
            .spawn()
            .expect("balance-odrive starts");
        Reaped(child)
    }

    /// Every frame the axes received or sent.
    pub fn frames(&self) -> Vec<FrameRow> {
        self.emulator_log("frames.csv", |r| FrameRow {
            mono_ns: r[0].parse().unwrap(),
            to_axes: r[1] == "rx",
            node: r[2].parse().unwrap(),
            cmd: r[3].clone(),
            data: r[5].clone(),
        })
    }

    /// Every change of an axis's state or error, the first row of each the emulator's start.
    pub fn axes(&self) -> Vec<AxisRow> {
        self.emulator_log("axes.csv", |r| AxisRow {
            mono_ns: r[0].parse().unwrap(),
            node: r[1].parse().unwrap(),
            state: r[2].clone(),
            error: r[3].clone(),
        })
    }

    /// The true state of every emulator period, held ones included (t_s NaN).
    pub fn truth(&self) -> Vec<TruthRow> {
        let path = self.log_dir.join("truth.csv");
        truth_log::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    /// Every row of the emulator's log `name` (in `--hardware-log`), as `row` reads it.
    fn emulator_log<T>(&self, name: &str, row: impl Fn(&[String]) -> T) -> Vec<T> {
        let (_, rows) = read_csv(&self.log_dir.join(name));
        rows.iter().map(|r| row(r)).collect()
    }

    /// The driver's estimate log, one row per period.
    pub fn estimates(&self) -> Vec<EstimateRow> {
        let (header, rows) = read_csv(&self.estimate);
        assert_eq!(
            header.join(","),
            "mono_ns,imu_stamp_ns,x,x_dot,theta,theta_dot,psi,psi_dot,published,engagement,\
             mode,left_torque_nm,right_torque_nm",
            "{}",
            self.estimate.display()
        );
        rows.iter()
            .map(|r| EstimateRow {
                mono_ns: r[0].parse().unwrap(),
                state: std::array::from_fn(|i| r[2 + i].parse().unwrap()),
                published: r[8] == "1",
                engagement: r[9].parse().unwrap(),
                torque_nm: [r[11].parse().unwrap(), r[12].parse().unwrap()],
            })
            .collect()
    }
}

fn path_value(path: &Path) -> toml::Value {
    path.display().to_string().into()
}

/// One row of frames.csv.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRow {
    pub mono_ns: u64,
    /// Received by the axes (`rx`): a frame from the driver. Otherwise sent by them.
    pub to_axes: bool,
    pub node: u8,
    /// The CAN Simple command, as `balance_odrive::can_simple::Command`'s Debug name.
    pub cmd: String,
    /// The payload, hex.
    pub data: String,
}

impl FrameRow {
    /// Set_Axis_State(IDLE) to the axis.
    pub fn is_idle_request(&self) -> bool {
        self.to_axes && self.cmd == "SetAxisState" && self.data == "01000000"
    }

    /// Set_Axis_State(CLOSED_LOOP_CONTROL) to the axis.
    pub fn is_closed_loop_request(&self) -> bool {
        self.to_axes && self.cmd == "SetAxisState" && self.data == "08000000"
    }
}

/// One row of axes.csv: an axis's state or error changed.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisRow {
    pub mono_ns: u64,
    pub node: u8,
    /// `axis_state::name`: IDLE, CLOSED_LOOP_CONTROL, …
    pub state: String,
    /// `axis_error::names`: none, WATCHDOG_TIMER_EXPIRED, DRV_FAULT, …
    pub error: String,
}

/// One row of the driver's estimate log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateRow {
    pub mono_ns: u64,
    /// x, ẋ, θ, θ̇, ψ, ψ̇ as estimated.
    pub state: [f64; 6],
    /// This period's estimate went to the daemon.
    pub published: bool,
    /// 0 Calibrating, 1 Idle, 2 Engaging, 3 Engaged.
    pub engagement: u8,
    /// Left, right motor torque sent, N·m.
    pub torque_nm: [f64; 2],
}

/// `balance-odrive`'s engagement codes in its estimate log.
pub const ENGAGED: u8 = 3;

/// The first change of `node` at or after `from_ns` that leaves it in `state`.
pub fn first_state_at_or_after<'a>(
    axes: &'a [AxisRow],
    node: u8,
    state: &str,
    from_ns: u64,
) -> Option<&'a AxisRow> {
    axes.iter()
        .find(|a| a.node == node && a.state == state && a.mono_ns >= from_ns)
}

/// Starts the daemon with `config`, then the emulator (`scenario`, `duration_s`,
/// `emulator_extra`), then the driver for `driver_seconds`: the order of a robot's boot, and
/// the one in which nothing waits on something that is not there yet.
pub struct Chain {
    pub hw: Hardware,
    pub daemon: Reaped,
    pub emulator: Reaped,
    pub driver: Reaped,
}

impl Chain {
    pub fn start(
        ns: &Namespace,
        hw: Hardware,
        config: &crate::DaemonSetup,
        scenario: &str,
        duration_s: f64,
        driver_seconds: f64,
        emulator_extra: &[&str],
    ) -> Chain {
        let record = ns.path("cycles.csv").display().to_string();
        let daemon = ns.spawn_daemon(config, &["--record", &record]);
        let emulator = hw.spawn_emulator(ns, scenario, duration_s, emulator_extra);
        let driver = hw.spawn_driver(ns, driver_seconds);
        Chain {
            hw,
            daemon,
            emulator,
            driver,
        }
    }

    /// [`wait_balancing`] on this chain.
    pub fn wait_balancing(&self, ns: &Namespace, cycles: u64) {
        wait_balancing(ns, cycles);
    }

    /// Waits for the emulator to end by itself (its duration, or the robot fell), then for
    /// the driver (its `--seconds`, or SIGTERM after `driver_grace`), then SIGTERMs the
    /// daemon and asserts it exits 0. Returns the emulator's and the driver's exits.
    pub fn finish(mut self, ns: &Namespace, driver_grace: Duration) -> Finished {
        let emulator = wait_exit(&mut self.emulator, Duration::from_secs(60));
        let driver = match wait_exit(&mut self.driver, driver_grace) {
            Some(status) => status.code(),
            None => terminate(&mut self.driver, Duration::from_secs(10)),
        };
        ns.terminate_daemon(&mut self.daemon, "daemon");
        let emulator_err = ns.read("emulator.err");
        let emulator =
            emulator.unwrap_or_else(|| panic!("the emulator never ended: {emulator_err}"));
        Finished {
            hw: self.hw,
            emulator_exit: emulator.code(),
            driver_exit: driver,
            emulator_err,
            driver_err: ns.read("driver.err"),
            daemon_err: ns.read("daemon.err"),
        }
    }
}

/// A finished [`Chain`].
pub struct Finished {
    pub hw: Hardware,
    pub emulator_exit: Option<i32>,
    pub driver_exit: Option<i32>,
    pub emulator_err: String,
    pub driver_err: String,
    pub daemon_err: String,
}

impl Finished {
    /// Whether the emulator's summary says the robot stayed up after its release.
    pub fn stayed_up(&self) -> bool {
        self.emulator_err.contains("the robot did not fall")
    }

    /// How many of the daemon's transitions went into `state` (`-> State`).
    pub fn daemon_entered(&self, state: &str) -> usize {
        entered(&self.daemon_err, "balanced: [", state)
    }

    /// How many of the driver's transitions went into `state` (`-> Engaging`, …).
    pub fn driver_entered(&self, state: &str) -> usize {
        entered(&self.driver_err, "balance-odrive: [", state)
    }

    /// Everything the three processes said, for a failure message.
    pub fn logs(&self) -> String {
        format!(
            "daemon:\n{}\ndriver:\n{}\nemulator:\n{}",
            self.daemon_err, self.driver_err, self.emulator_err
        )
    }
}

fn entered(log: &str, prefix: &str, state: &str) -> usize {
    let arrow = format!("-> {state} ");
    log.lines()
        .filter(|l| l.starts_with(prefix) && l.contains(&arrow))
        .count()
}

/// Waits until `ns`'s daemon has balanced on the driver's samples for `cycles` cycles.
pub fn wait_balancing(ns: &Namespace, cycles: u64) {
    let mut monitor = ns.monitor();
    let mut first = None;
    telemetry_until(&mut monitor, 3 * PATIENCE, |t| {
        if t.decode_mode() != Ok(Mode::Balancing) {
            return false;
        }
        let first = *first.get_or_insert(t.counters.cycles);
        t.counters.cycles >= first + cycles
    })
    .unwrap_or_else(|| {
        panic!(
            "the daemon never balanced through balance-odrive:\ndaemon: {}\ndriver: {}\n\
             emulator: {}",
            ns.read("daemon.err"),
            ns.read("driver.err"),
            ns.read("emulator.err")
        )
    });
}

/// Waits up to `within` for `child` to exit by itself.
pub fn wait_exit(child: &mut Child, within: Duration) -> Option<ExitStatus> {
    let deadline = Instant::now() + within;
    loop {
        if let Ok(Some(status)) = child.try_wait() {
            return Some(status);
        }
        if Instant::now() >= deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}
