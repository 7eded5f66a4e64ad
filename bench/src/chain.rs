//! The hardware chain row: `balanced` + `balance-odrive` (the real robot's motor driver) +
//! emulated hardware (`balance-plant --mode hardware`: two ODrive axes on a Unix-datagram CAN
//! bus and an IIO IMU around the simulated robot), paper-nominal in real time. The number is
//! the driver's own `chain_imu_to_torque_us` (its `--report-json`): from the IMU sample's
//! hardware timestamp to the moment the driver wrote the Set_Input_Torque frame answering the
//! state built from it. That spans the sample's age when the driver read it (up to one IMU
//! period), the estimator, the daemon's round trip and the driver's wait for the answer.
//!
//! The daemon runs as in the event product row (control side's CPU and priority); the driver
//! stands where balance-plant stands in the other rows (plant side's CPU and priority); the
//! emulator, the hardware, runs at the plant side's priority on no CPU in particular, so that
//! the kernel puts it wherever there is room, as real hardware never waits for a CPU.

use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use balanced::stats::{Stage, StageLatency};

use crate::procs::{output_file, Guard, Namespace};
use crate::product::{
    config_file, daemon_sets, read_daemon_report, wait_ready, workspace, Binaries, DaemonSpec,
    PlantMode, DAEMON_STOP,
};

/// The driver's IMU-to-torque chain as its exit report gives it, µs (HdrHistogram values).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChainLatency {
    /// Torque frames timed: commands that answered a sample whose IMU stamp the driver kept.
    pub count: u64,
    /// Median.
    pub p50_us: u64,
    /// 90th percentile.
    pub p90_us: u64,
    /// 99th percentile.
    pub p99_us: u64,
    /// 99.9th percentile.
    pub p999_us: u64,
    /// Largest.
    pub max_us: u64,
}

/// `chain_imu_to_torque_us` of balance-odrive's `--report-json` text.
pub fn parse_chain(json: &str) -> Result<ChainLatency, String> {
    let report: serde_json::Value =
        serde_json::from_str(json).map_err(|e| format!("not JSON: {e}"))?;
    let chain = report
        .get("chain_imu_to_torque_us")
        .ok_or("no chain_imu_to_torque_us")?;
    let field = |key: &str| {
        chain
            .get(key)
            .and_then(serde_json::Value::as_u64)
            .ok_or_else(|| format!("chain_imu_to_torque_us.{key} is missing or not a count"))
    };
    Ok(ChainLatency {
        count: field("count")?,
        p50_us: field("p50")?,
        p90_us: field("p90")?,
        p99_us: field("p99")?,
        p999_us: field("p999")?,
        max_us: field("max")?,
    })
}

/// Whether the emulated robot stayed up, from the emulator's last summary line.
#[derive(Debug, Clone, PartialEq)]
pub enum Upright {
    /// "the robot did not fall".
    StayedUp,
    /// "the robot FELL at t = T s": plant time since the release, s.
    Fell(f64),
    /// Never released (the axes never reached closed loop), or no summary at all.
    NotReleased,
}

/// [`Upright`] of the emulator's stderr.
pub fn parse_upright(stderr: &str) -> Upright {
    let Some(last) = stderr
        .lines()
        .rev()
        .find(|l| l.starts_with("balance-plant hardware: held") || l.contains("plant time;"))
    else {
        return Upright::NotReleased;
    };
    if last.contains("the robot did not fall") {
        return Upright::StayedUp;
    }
    last.split("FELL at t = ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next()?.parse().ok())
        .map_or(Upright::NotReleased, Upright::Fell)
}

/// What the chain row measured.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainRun {
    /// The driver's chain latency.
    pub chain: ChainLatency,
    /// Samples the driver published.
    pub published: u64,
    /// The daemon's cycles, from its exit report.
    pub cycles: u64,
    /// The daemon's end-to-end (sample stamp → command published), ns.
    pub end_to_end: StageLatency,
    /// Whether the robot stayed up.
    pub upright: Upright,
    /// The driver's last stderr line (its summary), quoted in the report.
    pub driver_line: String,
}

/// How long the emulator gets to create its bus socket and IIO buffer.
const HARDWARE_START: Duration = Duration::from_secs(10);

/// Runs the chain row for `duration` of plant time after the release (the driver's gyro
/// calibration, about a second, comes first). `logs` gets the processes' output.
#[allow(clippy::too_many_arguments)]
pub fn run_chain(
    bins: &Binaries,
    ns: &Namespace,
    spec: &DaemonSpec,
    hlog: &Path,
    logs: &Path,
    plant_cpu: Option<usize>,
    plant_priority: Option<u8>,
    duration: Duration,
) -> Result<ChainRun, String> {
    if !bins.odrive.is_file() {
        return Err(format!(
            "not run: {} is missing (cargo build --release --bin balance-odrive)",
            bins.odrive.display()
        ));
    }
    let hw = EmulatedHardware::configure(ns)?;
    let mut daemon = start_daemon(bins, ns, spec, hlog)?;
    let mut emulator = start_emulator(bins, ns, &hw, duration, plant_priority)?;
    wait_for_hardware(&mut emulator, ns, &hw)?;

    // --seconds only bounds a driver whose emulator hangs; it is stopped when the plant ends.
    let bound = duration * 3 + Duration::from_secs(30);
    let mut driver = start_driver(bins, ns, &hw, bound, plant_cpu, plant_priority)?;

    let emulator_status = emulator.wait_for(bound);
    if emulator_status.is_none() {
        emulator.kill();
    }
    let driver_status = driver.terminate(DAEMON_STOP);
    let daemon_status = daemon.terminate(DAEMON_STOP);
    keep_logs(ns, logs);
    chain_result(ns, emulator_status, driver_status, daemon_status)
}

/// Where the emulator puts its bus and IMU: the shipped emulated-hardware config with its
/// directory moved into the namespace, so that parallel runs do not share a bus.
struct EmulatedHardware {
    /// The emulator's directory.
    dir: PathBuf,
    /// The emulator's config file.
    config: PathBuf,
    /// The CAN bus (a Unix datagram socket).
    socket: PathBuf,
    /// The IIO buffer (a FIFO).
    fifo: PathBuf,
}

impl EmulatedHardware {
    fn configure(ns: &Namespace) -> Result<Self, String> {
        let dir = ns.path("hw");
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let shipped = config_file("hardware/emulated.toml");
        let text =
            std::fs::read_to_string(&shipped).map_err(|e| format!("{}: {e}", shipped.display()))?;
        let config = ns.path("emulated.toml");
        std::fs::write(
            &config,
            text.replace("/tmp/balanced-emu", &dir.display().to_string()),
        )
        .map_err(|e| format!("{}: {e}", config.display()))?;
        Ok(Self {
            socket: dir.join("can0.sock"),
            fifo: dir.join("iio-buffer"),
            dir,
            config,
        })
    }
}

/// A process's stdout or stderr file `name` in the namespace.
fn log_file(ns: &Namespace, name: &str) -> Result<Stdio, String> {
    output_file(&ns.path(name)).map_err(|e| e.to_string())
}

/// Starts the daemon as in the event product row and waits until it is ready.
fn start_daemon(
    bins: &Binaries,
    ns: &Namespace,
    spec: &DaemonSpec,
    hlog: &Path,
) -> Result<Guard, String> {
    let mut cmd = Command::new(&bins.daemon);
    cmd.arg("--config")
        .arg(config_file("balanced.toml"))
        .args(daemon_sets(ns, spec, PlantMode::Realtime))
        .arg("--hlog")
        .arg(hlog)
        .arg("--report-json")
        .arg(ns.path("report.json"))
        .stdout(log_file(ns, "daemon.out")?)
        .stderr(log_file(ns, "daemon.err")?);
    let mut daemon = Guard::spawn(&mut cmd, "balanced", None)
        .map_err(|e| format!("cannot start {}: {e}", bins.daemon.display()))?;
    wait_ready(&mut daemon, &ns.path("daemon.err"))?;
    Ok(daemon)
}

/// Starts the emulated hardware around the simulated robot, paper-nominal for `duration`.
fn start_emulator(
    bins: &Binaries,
    ns: &Namespace,
    hw: &EmulatedHardware,
    duration: Duration,
    plant_priority: Option<u8>,
) -> Result<Guard, String> {
    let seconds = format!("{:.3}", duration.as_secs_f64());
    let mut cmd = Command::new(&bins.plant);
    cmd.current_dir(workspace())
        .args(["--mode", "hardware", "--hardware"])
        .arg(&hw.config)
        .arg("--scenario")
        .arg(config_file("scenarios/paper-nominal.toml"))
        .arg("--out")
        .arg(ns.path("trajectory.csv"))
        .args(["--duration", &seconds])
        .stdout(log_file(ns, "plant.out")?)
        .stderr(log_file(ns, "plant.err")?);
    Guard::spawn_with(
        &mut cmd,
        "balance-plant --mode hardware",
        None,
        plant_priority,
    )
    .map_err(|e| format!("cannot start {}: {e}", bins.plant.display()))
}

/// Waits until the emulator has made its bus socket and IIO buffer, which the driver opens
/// as it starts.
fn wait_for_hardware(
    emulator: &mut Guard,
    ns: &Namespace,
    hw: &EmulatedHardware,
) -> Result<(), String> {
    let deadline = Instant::now() + HARDWARE_START;
    let is = |path: &Path, kind: fn(&std::fs::FileType) -> bool| {
        std::fs::symlink_metadata(path).is_ok_and(|m| kind(&m.file_type()))
    };
    while !(is(&hw.socket, |t| t.is_socket()) && is(&hw.fifo, |t| t.is_fifo())) {
        if emulator.try_status().is_some() || Instant::now() > deadline {
            return Err(format!(
                "the emulator made no bus and IIO buffer within {HARDWARE_START:?}: {}",
                std::fs::read_to_string(ns.path("plant.err"))
                    .unwrap_or_default()
                    .trim()
            ));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

/// Starts balance-odrive on the emulated bus and IMU, where balance-plant stands in the other
/// rows; it gives up after `bound`.
fn start_driver(
    bins: &Binaries,
    ns: &Namespace,
    hw: &EmulatedHardware,
    bound: Duration,
    plant_cpu: Option<usize>,
    plant_priority: Option<u8>,
) -> Result<Guard, String> {
    let mut cmd = Command::new(&bins.odrive);
    let set = |key: &str, value: String| ["--set".to_string(), format!("{key}={value}")];
    cmd.arg("--config")
        .arg(config_file("odrive.toml"))
        .args(set("robot_name", format!("\"{}\"", ns.robot)))
        .args(set("ipc.prefix", format!("\"{}\"", ns.prefix)))
        .args(set("can.bus", format!("\"unix:{}\"", hw.socket.display())))
        .args(set(
            "imu.device_dir",
            format!("\"{}\"", hw.dir.join("iio").join("iio:device0").display()),
        ))
        .args(set("imu.buffer", format!("\"{}\"", hw.fifo.display())))
        .args(["--seconds", &format!("{:.0}", bound.as_secs_f64())])
        .arg("--report-json")
        .arg(ns.path("driver.json"))
        .stdout(log_file(ns, "driver.out")?)
        .stderr(log_file(ns, "driver.err")?);
    let cpus = plant_cpu.map(|c| vec![c]);
    Guard::spawn_with(&mut cmd, "balance-odrive", cpus.as_deref(), plant_priority)
        .map_err(|e| format!("cannot start {}: {e}", bins.odrive.display()))
}

/// The row's numbers from the three processes' exits and reports, or why there are none:
/// the emulator's exit first, then the driver's, then the daemon's.
fn chain_result(
    ns: &Namespace,
    emulator_status: Option<ExitStatus>,
    driver_status: Option<ExitStatus>,
    daemon_status: Option<ExitStatus>,
) -> Result<ChainRun, String> {
    let read = |name: &str| std::fs::read_to_string(ns.path(name)).unwrap_or_default();
    let (plant_err, driver_err) = (read("plant.err"), read("driver.err"));
    match emulator_status {
        Some(s) if s.success() => {}
        other => {
            return Err(format!(
                "the emulator ended with {other:?}: {}",
                plant_err.trim()
            ))
        }
    }
    if !driver_status.is_some_and(|s| s.success()) {
        return Err(format!(
            "balance-odrive ended with {driver_status:?}: {}",
            driver_err.lines().last().unwrap_or("").trim()
        ));
    }
    let json = read("driver.json");
    let chain = parse_chain(&json).map_err(|e| format!("driver.json: {e}"))?;
    let published = serde_json::from_str::<serde_json::Value>(&json)
        .ok()
        .and_then(|v| v.get("published")?.as_u64())
        .unwrap_or(0);
    let report = match (daemon_status, read_daemon_report(&ns.path("report.json"))) {
        (Some(s), Ok(report)) if s.success() => report,
        (status, report) => {
            return Err(format!(
                "the daemon ended with {status:?} without a report {}: {}",
                report.err().unwrap_or_default(),
                read("daemon.err").trim()
            ))
        }
    };
    Ok(ChainRun {
        chain,
        published,
        cycles: report.counters.cycles,
        end_to_end: report.stage(Stage::EndToEnd),
        upright: parse_upright(&plant_err),
        driver_line: driver_err
            .lines()
            .rev()
            .find(|l| l.contains("chain IMU->torque") && l.contains("periods"))
            .unwrap_or("")
            .trim_start_matches("balance-odrive: ")
            .to_string(),
    })
}

/// The row's outputs beside the report (best effort: the numbers are already parsed).
fn keep_logs(ns: &Namespace, logs: &Path) {
    let with = |ext: &str| {
        let mut name = logs.as_os_str().to_owned();
        name.push(ext);
        PathBuf::from(name)
    };
    let read = |f: &str| std::fs::read_to_string(ns.path(f)).unwrap_or_default();
    for (ext, files) in [
        (".daemon.txt", ["daemon.out", "daemon.err"]),
        (".emulator.txt", ["plant.out", "plant.err"]),
        (".driver.txt", ["driver.out", "driver.err"]),
    ] {
        let text = format!(
            "== {}\n{}\n== {}\n{}",
            files[0],
            read(files[0]),
            files[1],
            read(files[1])
        );
        let _ = std::fs::write(with(ext), text);
    }
    let _ = std::fs::copy(ns.path("driver.json"), with(".driver.json"));
    let _ = std::fs::copy(ns.path("trajectory.csv"), with(".trajectory.csv"));
    let _ = std::fs::copy(ns.path("report.json"), with(".report.json"));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_drivers_chain_and_the_emulators_verdict_parse() {
        let json = r#"{"published": 10001, "chain_imu_to_torque_us": {"count": 9991,
            "max": 9831, "p50": 433, "p90": 879, "p99": 1348, "p999": 4863}}"#;
        assert_eq!(
            parse_chain(json),
            Ok(ChainLatency {
                count: 9991,
                p50_us: 433,
                p90_us: 879,
                p99_us: 1348,
                p999_us: 4863,
                max_us: 9831,
            })
        );
        assert!(parse_chain(r#"{"chain_imu_to_torque_us": {"count": 1}}"#)
            .unwrap_err()
            .contains("p50"));
        assert!(parse_chain("{}").is_err());

        let held = "balance-plant hardware: imu: 10917 samples written\n\
                    balance-plant hardware: held 1.322 s until both axes were in closed loop, \
                    then 10.000 s of plant time; ";
        assert_eq!(
            parse_upright(&format!("{held}the robot did not fall\n")),
            Upright::StayedUp
        );
        assert_eq!(
            parse_upright(&format!("{held}the robot FELL at t = 2.345 s\n")),
            Upright::Fell(2.345)
        );
        assert_eq!(
            parse_upright(&format!("{held}the robot was never released\n")),
            Upright::NotReleased
        );
        assert_eq!(parse_upright(""), Upright::NotReleased);
    }
}
