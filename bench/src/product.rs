//! The product rows: `balanced` and `balance-plant` as separate processes over iceoryx2, each
//! pair in a namespace of its own: the shipped daemon config with `--set` overrides for the
//! row, and a scenario written for its rate.
//!
//! Numbers come from where the product reports them: latencies from the daemon's `--hlog`,
//! cycles, deadline misses and allocator fallbacks from the exit report it writes on SIGTERM
//! (`--report-json`, deserialized into the daemon's own [`ExitReport`]), the plant's view
//! from its last line, and the control thread's CPU time from
//! `/proc/<pid>/task/<tid>/schedstat` (ns on CPU; `stat`'s utime + stime, 10 ms ticks, when
//! schedstat is missing) of the thread named `balanced-control`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;

use balance_plant::closed_loop::has_fallen;
use balance_plant::trajectory_csv::read_trajectory;
use balanced::stats::ExitReport;

use crate::hist::read_interval_log;
use crate::procs::{output_file, Guard, Namespace};

/// The workspace root (config/ lives there).
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A shipped config file.
pub fn config_file(relative: &str) -> PathBuf {
    workspace().join("config").join(relative)
}

/// The product binaries.
#[derive(Debug, Clone)]
pub struct Binaries {
    /// `balanced`.
    pub daemon: PathBuf,
    /// `balance-plant`.
    pub plant: PathBuf,
    /// `balance-odrive`, the real robot's driver: only the hardware chain row needs it, and
    /// says "not run" when it is missing.
    pub odrive: PathBuf,
    /// `balance-zenoh`, the fleet bridge: only the fleet row needs it, and says "not run"
    /// when it is missing.
    pub zenoh: PathBuf,
}

impl Binaries {
    /// The binaries next to this one (`target/<profile>/`; a test binary's `deps/` counts as
    /// its profile's), built first when `build`.
    pub fn beside_this_exe(build: bool) -> Result<Binaries, String> {
        let dir = profile_dir()?;
        if build {
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let mut cmd = Command::new(cargo);
            // `--bin` without `-p`: cargo resolves features for the whole workspace, as for the
            // README's `cargo build --release`, so the suite rebuilds nothing that build made
            // (selecting packages would change the dependencies' features and recompile them).
            cmd.current_dir(workspace()).args([
                "build",
                "-q",
                "--bin",
                "balanced",
                "--bin",
                "balance-plant",
                "--bin",
                "balance-odrive",
                "--bin",
                "balance-zenoh",
            ]);
            if dir.file_name().is_some_and(|n| n == "release") {
                cmd.arg("--release");
            }
            eprintln!(
                "balance-bench: building balanced, balance-plant, balance-odrive and balance-zenoh ({cmd:?})"
            );
            let status = cmd.status().map_err(|e| format!("cannot run cargo: {e}"))?;
            if !status.success() {
                return Err(format!(
                    "building balanced, balance-plant, balance-odrive and balance-zenoh failed ({status}); fix the build or pass \
                 --no-build to use the binaries already in {}",
                    dir.display()
                ));
            }
        }
        let bins = Binaries {
            daemon: dir.join("balanced"),
            plant: dir.join("balance-plant"),
            odrive: dir.join("balance-odrive"),
            zenoh: dir.join("balance-zenoh"),
        };
        for path in [&bins.daemon, &bins.plant] {
            if !path.is_file() {
                return Err(format!(
                    "{} is missing; build it (cargo build --release --bin balanced --bin balance-plant)",
                    path.display()
                ));
            }
        }
        Ok(bins)
    }
}

/// `target/<profile>/` of this executable (a test binary's `deps/` counts as its profile's).
fn profile_dir() -> Result<PathBuf, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let dir = exe
        .parent()
        .ok_or("the executable has no directory")?
        .to_path_buf();
    Ok(match dir.file_name() {
        Some(name) if name == "deps" => dir.parent().unwrap_or(&dir).to_path_buf(),
        _ => dir,
    })
}

/// The cargo target directory this executable was built into: where `.ci/run` makes the
/// Python test venv (`<target>/py-venv`).
pub fn target_dir() -> Result<PathBuf, String> {
    let profile = profile_dir()?;
    profile
        .parent()
        .map(Path::to_path_buf)
        .ok_or_else(|| format!("{} has no parent directory", profile.display()))
}

/// How one daemon runs: the `[loop]` and `[rt]` keys the suite varies.
#[derive(Debug, Clone)]
pub struct DaemonSpec {
    /// `loop.rate_hz`.
    pub rate_hz: u32,
    /// `loop.trigger`: "on-state" or "periodic".
    pub trigger: &'static str,
    /// `loop.wait`: "event", "spin", "hybrid".
    pub wait: &'static str,
    /// `rt.cpu`.
    pub cpu: Option<usize>,
    /// `rt.priority`.
    pub priority: u8,
    /// `loop.deadline_budget_us`.
    pub budget_us: u64,
    /// `--record`, if any. The record stays in the pair's namespace and goes with it: the
    /// suite keeps its size, not its content.
    pub record: Recording,
}

/// The daemon's configuration for `spec` in `ns` as the arguments after `--config FILE` (or
/// `--check-config FILE`), where FILE is the shipped config/balanced.toml (its robot, gains,
/// reference and limits): `--set` overrides for this namespace's robot name and prefix and
/// the keys the suite varies. A lockstep plant's samples are on the simulated clock, so its
/// daemon runs `loop.clock = "simulated"`.
pub fn daemon_sets(ns: &Namespace, spec: &DaemonSpec, mode: PlantMode) -> Vec<String> {
    let mut sets = vec![
        format!("robot_name=\"{}\"", ns.robot),
        "controller=\"ahsmc\"".to_string(),
        "auto_arm=true".to_string(),
        format!("loop.rate_hz={}", spec.rate_hz),
        format!("loop.trigger=\"{}\"", spec.trigger),
        format!("loop.wait=\"{}\"", spec.wait),
        format!("loop.deadline_budget_us={}", spec.budget_us),
        format!("rt.priority={}", spec.priority),
        "rt.lock_memory=true".to_string(),
        "rt.hold_dma_latency=false".to_string(),
        format!("ipc.prefix=\"{}\"", ns.prefix),
    ];
    if let Some(cpu) = spec.cpu {
        sets.push(format!("rt.cpu={cpu}"));
    }
    if mode == PlantMode::Lockstep {
        sets.push("loop.clock=simulated".to_string());
    }
    sets.into_iter()
        .flat_map(|set| ["--set".to_string(), set])
        .collect()
}

/// `balanced --check-config` of the shipped config with [`daemon_sets`] `sets`: `Ok` or the
/// daemon's own error text (how the suite learns whether this build accepts
/// `wait = "hybrid"`, and whether the daemon would start at all: the check runs every
/// start-up check).
pub fn check_config(bins: &Binaries, sets: &[String]) -> Result<(), String> {
    let out = Command::new(&bins.daemon)
        .arg("--check-config")
        .arg(config_file("balanced.toml"))
        .args(sets)
        .output()
        .map_err(|e| format!("{}: {e}", bins.daemon.display()))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).trim().to_string())
    }
}

/// paper-nominal at `rate_hz`: the shipped file for 1 kHz, otherwise a copy with the control
/// period (and an RK4 substep that divides it, at most the shipped 100 µs) rewritten.
pub fn scenario_for_rate(ns: &Namespace, rate_hz: u32) -> Result<PathBuf, String> {
    let shipped = config_file("scenarios/paper-nominal.toml");
    if rate_hz == 1000 {
        return Ok(shipped);
    }
    let period_ns = 1_000_000_000u64 / u64::from(rate_hz);
    if period_ns * u64::from(rate_hz) != 1_000_000_000 {
        return Err(format!(
            "rate {rate_hz} Hz has no whole-nanosecond period; the plant's scenario needs one"
        ));
    }
    let substeps = (1..=period_ns)
        .find(|k| period_ns.is_multiple_of(*k) && period_ns / k <= 100_000)
        .unwrap_or(period_ns);
    let substep_ns = period_ns / substeps;
    let steps = (20_000_000_000u64 / period_ns).clamp(1, 1_000_000);
    let text =
        std::fs::read_to_string(&shipped).map_err(|e| format!("{}: {e}", shipped.display()))?;
    let seconds = |ns: u64| format!("{:.9}", ns as f64 / 1e9);
    let rewritten: Vec<String> = text
        .lines()
        .map(|line| {
            let key = line.split('=').next().unwrap_or("").trim();
            match key {
                "duration_s" => format!("duration_s = {}", seconds(steps * period_ns)),
                "control_period_s" => format!("control_period_s = {}", seconds(period_ns)),
                "substep_s" => format!("substep_s = {}", seconds(substep_ns)),
                _ => line.to_string(),
            }
        })
        .collect();
    let path = ns.path(&format!("paper-nominal-{rate_hz}hz.toml"));
    std::fs::write(&path, rewritten.join("\n") + "\n").map_err(|e| e.to_string())?;
    balance_plant::scenario::Scenario::load(&path).map_err(|e| e.to_string())?;
    Ok(path)
}

/// CPU time of one thread, read twice.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CpuUse {
    /// CPU time over wall time, 1.0 = one whole core.
    pub share: f64,
    /// Where the number came from.
    pub source: CpuSource,
}

/// Which file [`CpuUse`] was read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CpuSource {
    /// The control thread's schedstat (ns).
    ThreadSchedstat,
    /// The control thread's stat utime + stime (clock ticks).
    ThreadStat,
    /// The whole daemon process's stat (the thread was not found).
    ProcessStat,
}

impl CpuSource {
    /// For reports.
    pub fn describe(self) -> &'static str {
        match self {
            CpuSource::ThreadSchedstat => "thread balanced-control, schedstat",
            CpuSource::ThreadStat => "thread balanced-control, stat utime+stime",
            CpuSource::ProcessStat => "whole daemon process, stat utime+stime",
        }
    }
}

/// A reading of a thread's (or process's) CPU time, ns.
#[derive(Debug, Clone, Copy)]
struct CpuSample {
    at: Instant,
    cpu_ns: u64,
    source: CpuSource,
}

fn clock_ticks_per_s() -> u64 {
    // SAFETY: sysconf has no preconditions.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if ticks > 0 {
        ticks as u64
    } else {
        100
    }
}

/// utime + stime of a `stat` file, ns. The command name (field 2) may contain spaces, so the
/// fields are counted after its closing parenthesis.
fn stat_cpu_ns(path: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(path).ok()?;
    let after = &text[text.rfind(')')? + 1..];
    let fields: Vec<&str> = after.split_whitespace().collect();
    // After the name: state is field 3, so utime (14) and stime (15) are at 11 and 12.
    let utime: u64 = fields.get(11)?.parse().ok()?;
    let stime: u64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) * 1_000_000_000 / clock_ticks_per_s())
}

/// The daemon's control thread. The kernel keeps 15 bytes of a thread name, so
/// "balanced-control" reads back as "balanced-contro".
fn control_thread(pid: u32) -> Option<PathBuf> {
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).ok()?;
    tasks.flatten().map(|t| t.path()).find(|task| {
        std::fs::read_to_string(task.join("comm"))
            .map(|c| c.trim() == &"balanced-control"[..15])
            .unwrap_or(false)
    })
}

fn cpu_sample(pid: u32) -> Option<CpuSample> {
    let at = Instant::now();
    if let Some(task) = control_thread(pid) {
        let schedstat = std::fs::read_to_string(task.join("schedstat"))
            .ok()
            .and_then(|s| s.split_whitespace().next()?.parse::<u64>().ok());
        if let Some(cpu_ns) = schedstat {
            return Some(CpuSample {
                at,
                cpu_ns,
                source: CpuSource::ThreadSchedstat,
            });
        }
        if let Some(cpu_ns) = stat_cpu_ns(&task.join("stat")) {
            return Some(CpuSample {
                at,
                cpu_ns,
                source: CpuSource::ThreadStat,
            });
        }
    }
    stat_cpu_ns(Path::new(&format!("/proc/{pid}/stat"))).map(|cpu_ns| CpuSample {
        at,
        cpu_ns,
        source: CpuSource::ProcessStat,
    })
}

fn cpu_between(a: Option<CpuSample>, b: Option<CpuSample>) -> Option<CpuUse> {
    let (a, b) = (a?, b?);
    if a.source != b.source {
        return None;
    }
    let wall = b.at.duration_since(a.at).as_nanos() as f64;
    (wall > 0.0).then(|| CpuUse {
        share: b.cpu_ns.saturating_sub(a.cpu_ns) as f64 / wall,
        source: a.source,
    })
}

/// What the daemon records with `--record`, if anything. The daemon picks the format from the
/// file's extension, so the variant only chooses the file name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recording {
    /// No `--record`: the statistics thread still folds, publishes telemetry and the trace.
    Off,
    /// `--record record.csv`.
    Csv,
    /// `--record record.mcap` (zstd chunks, one file: no `--record-max-mb`).
    Mcap,
}

impl Recording {
    /// In the order the suite runs them: the baseline first.
    pub const ALL: [Recording; 3] = [Recording::Off, Recording::Csv, Recording::Mcap];

    /// File stems of the row's logs.
    pub fn key(self) -> &'static str {
        match self {
            Recording::Off => "off",
            Recording::Csv => "csv",
            Recording::Mcap => "mcap",
        }
    }

    /// The daemon's record file in the pair's namespace; `None` when not recording.
    pub fn file_name(self) -> Option<&'static str> {
        match self {
            Recording::Off => None,
            Recording::Csv => Some("record.csv"),
            Recording::Mcap => Some("record.mcap"),
        }
    }

    /// How the row is named in the report: the daemon's flag as the user types it.
    pub fn label(self) -> &'static str {
        match self {
            Recording::Off => "no --record",
            Recording::Csv => "--record x.csv",
            Recording::Mcap => "--record x.mcap",
        }
    }
}

/// The exit report the daemon wrote to `path` (`balanced --report-json`).
pub fn read_daemon_report(path: &Path) -> Result<ExitReport, String> {
    ExitReport::read_json(path).map_err(|e| format!("{}: {e}", path.display()))
}

/// One daemon + plant pair's outcome.
pub struct PairRun {
    /// The daemon's histograms by stage tag, ns.
    pub histograms: BTreeMap<String, Histogram<u64>>,
    /// The daemon's exit report.
    pub report: ExitReport,
    /// The control thread's CPU use while the plant ran.
    pub cpu: Option<CpuUse>,
    /// The plant's summary line.
    pub plant_line: String,
    /// Where the daemon's interval log is.
    pub hlog: PathBuf,
    /// When the plant's robot fell (|θ| > π/2 in its trajectory; the plant stops there), s.
    pub fell_at_s: Option<f64>,
    /// Rows of the plant's trajectory: the periods it ran.
    pub plant_cycles: u64,
    /// The daemon's "#n From -> To on event (cause C)" lines, with their times.
    pub transitions: Vec<String>,
    /// Size of the daemon's `--record` file once it exited, bytes; `None` without one.
    pub record_bytes: Option<u64>,
    /// The driver process's CPU time over its life (start-up included) as a share of one
    /// core, from the kernel's accounting at its exit.
    pub driver_cpu: Option<f64>,
}

impl PairRun {
    /// A stage's histogram (empty when the daemon logged none).
    pub fn stage(&self, tag: &str) -> Option<&Histogram<u64>> {
        self.histograms.get(tag).filter(|h| !h.is_empty())
    }

    /// Deadline misses over cycles.
    pub fn miss_rate(&self) -> f64 {
        if self.report.counters.cycles == 0 {
            0.0
        } else {
            self.report.counters.deadline_misses as f64 / self.report.counters.cycles as f64
        }
    }
}

/// How the plant runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlantMode {
    /// Paced by its clock at the scenario's rate.
    Realtime,
    /// As fast as the daemon answers.
    Lockstep,
}

/// The motor-driver process a pair's daemon serves.
#[derive(Debug, Clone)]
pub enum DriverProgram {
    /// `balance-plant`: the Rust `Driver` with the simulated robot behind it.
    Plant,
    /// `client-lib/python/examples/motor_driver.py` under this interpreter, its stand-in
    /// hardware reporting a robot at rest (the daemon balances a robot that does not move).
    /// Realtime only: the example paces itself by the clock.
    PythonExample {
        /// A Python with `balance_client` importable.
        python: PathBuf,
    },
}

impl DriverProgram {
    /// The Python example's path in the workspace.
    pub fn python_example() -> PathBuf {
        workspace().join("client-lib/python/examples/motor_driver.py")
    }

    /// For messages.
    fn name(&self) -> &'static str {
        match self {
            DriverProgram::Plant => "balance-plant",
            DriverProgram::PythonExample { .. } => "motor_driver.py",
        }
    }

    /// Whether `line` of the driver's stdout is the one the suite quotes: balance-plant's
    /// summary, or the example's round-trip line.
    fn is_summary(&self, line: &str) -> bool {
        match self {
            DriverProgram::Plant => line.starts_with("balance-plant"),
            DriverProgram::PythonExample { .. } => {
                line.starts_with("motor_driver: state published ->")
            }
        }
    }

    /// The driver's command for `pair`, running `duration`; stdout and stderr are the
    /// caller's.
    fn command(
        &self,
        bins: &Binaries,
        pair: &PairSpec<'_>,
        mode: PlantMode,
        duration: Duration,
    ) -> Result<Command, String> {
        let seconds = format!("{:.3}", duration.as_secs_f64());
        match self {
            DriverProgram::Plant => {
                let scenario = scenario_for_rate(pair.ns, pair.daemon.rate_hz)?;
                let mut cmd = Command::new(&bins.plant);
                cmd.current_dir(workspace())
                    .arg("--scenario")
                    .arg(&scenario)
                    .args([
                        "--mode",
                        match mode {
                            PlantMode::Realtime => "realtime",
                            PlantMode::Lockstep => "lockstep",
                        },
                    ])
                    .args([
                        "--robot-name",
                        &pair.ns.robot,
                        "--ipc-prefix",
                        &pair.ns.prefix,
                    ])
                    .arg("--out")
                    .arg(pair.ns.path("trajectory.csv"))
                    .args(["--duration", &seconds]);
                Ok(cmd)
            }
            DriverProgram::PythonExample { python } => {
                if mode != PlantMode::Realtime {
                    return Err("the Python example runs in realtime only".into());
                }
                if pair.daemon.rate_hz != 1000 {
                    return Err(format!(
                        "the Python example runs at its CONFIG's 1000 Hz, not {} Hz",
                        pair.daemon.rate_hz
                    ));
                }
                let mut cmd = Command::new(python);
                cmd.current_dir(&pair.ns.dir)
                    .arg(DriverProgram::python_example())
                    .args([
                        "--robot-name",
                        &pair.ns.robot,
                        "--ipc-prefix",
                        &pair.ns.prefix,
                    ])
                    .args(["--seconds", &seconds]);
                // SCHED_FIFO is inherited from the spawn already; the flag adds the example's
                // mlockall, as balance-plant locks its memory.
                if let Some(priority) = pair.plant_priority {
                    cmd.args(["--rt-priority", &priority.to_string()]);
                }
                Ok(cmd)
            }
        }
    }
}

/// One pair to run: its namespace, daemon spec, and where its hlog goes.
pub struct PairSpec<'a> {
    /// The pair's namespace.
    pub ns: &'a Namespace,
    /// The daemon's settings.
    pub daemon: DaemonSpec,
    /// Where the daemon writes its interval log.
    pub hlog: PathBuf,
    /// The plant's CPU.
    pub plant_cpu: Option<usize>,
    /// The plant's SCHED_FIFO priority; `None` runs it SCHED_OTHER.
    pub plant_priority: Option<u8>,
    /// Where to keep the pair's logs and trajectory (`<logs>.daemon.txt`, `.plant.txt`,
    /// `.trajectory.csv`), so that a surprising row can be looked into afterwards.
    pub logs: Option<PathBuf>,
}

/// How long a daemon gets to start (RT setup, iceoryx2 services).
const DAEMON_START: Duration = Duration::from_secs(15);
/// How long a daemon gets to write its report after SIGTERM.
pub(crate) const DAEMON_STOP: Duration = Duration::from_secs(10);

/// Runs the pairs side by side: all daemons first (each ready before the next starts), then
/// all plants for `duration`, then SIGTERM to every daemon; returns one [`PairRun`] per pair,
/// in order. The lockstep plant prints its own cycles per second, returned in `plant_line`.
pub fn run_pairs(
    bins: &Binaries,
    pairs: &[PairSpec<'_>],
    mode: PlantMode,
    duration: Duration,
) -> Result<Vec<PairRun>, String> {
    run_pairs_driven_by(bins, pairs, mode, duration, &DriverProgram::Plant)
}

/// [`run_pairs`] with `driver` in place of balance-plant. Without the plant there is no
/// trajectory: such a run has no plant periods and no fall.
pub fn run_pairs_driven_by(
    bins: &Binaries,
    pairs: &[PairSpec<'_>],
    mode: PlantMode,
    duration: Duration,
    driver: &DriverProgram,
) -> Result<Vec<PairRun>, String> {
    let mut daemons = start_daemons(bins, pairs, mode)?;
    let mut plants = start_drivers(bins, pairs, mode, duration, driver)?;
    let before: Vec<_> = daemons.iter().map(|d| cpu_sample(d.pid())).collect();
    // A realtime plant runs `duration`; a lockstep one as long as the daemon takes, bounded
    // by the plant's own per-step timeout.
    let bound = duration * 3 + Duration::from_secs(30);
    let (plant_failures, driver_cpu) = wait_for_drivers(&mut plants, pairs, driver, bound);
    let after: Vec<_> = daemons.iter().map(|d| cpu_sample(d.pid())).collect();
    let mut runs = Vec::new();
    let mut errors = plant_failures;
    for (i, (daemon, pair)) in daemons.iter_mut().zip(pairs).enumerate() {
        let cpu = cpu_between(before[i], after[i]);
        if let Some(run) = finish_pair(i, daemon, pair, driver, cpu, driver_cpu[i], &mut errors)? {
            runs.push(run);
        }
    }
    if errors.is_empty() {
        Ok(runs)
    } else {
        Err(errors.join("; "))
    }
}

/// Starts every pair's daemon, each ready before the next starts.
fn start_daemons(
    bins: &Binaries,
    pairs: &[PairSpec<'_>],
    mode: PlantMode,
) -> Result<Vec<Guard>, String> {
    let mut daemons = Vec::new();
    for pair in pairs {
        let mut cmd = Command::new(&bins.daemon);
        cmd.arg("--config")
            .arg(config_file("balanced.toml"))
            .args(daemon_sets(pair.ns, &pair.daemon, mode))
            .arg("--hlog")
            .arg(&pair.hlog)
            .arg("--report-json")
            .arg(pair.ns.path("report.json"));
        if let Some(name) = pair.daemon.record.file_name() {
            cmd.arg("--record").arg(pair.ns.path(name));
        }
        cmd.stdout(output_file(&pair.ns.path("daemon.out")).map_err(|e| e.to_string())?)
            .stderr(output_file(&pair.ns.path("daemon.err")).map_err(|e| e.to_string())?);
        let mut guard = Guard::spawn(&mut cmd, "balanced", None)
            .map_err(|e| format!("cannot start {}: {e}", bins.daemon.display()))?;
        wait_ready(&mut guard, &pair.ns.path("daemon.err"))?;
        daemons.push(guard);
    }
    Ok(daemons)
}

/// Starts every pair's driver, each with the moment it started, from which its CPU share is
/// taken.
fn start_drivers(
    bins: &Binaries,
    pairs: &[PairSpec<'_>],
    mode: PlantMode,
    duration: Duration,
    driver: &DriverProgram,
) -> Result<Vec<(Guard, Instant)>, String> {
    let mut plants = Vec::new();
    for pair in pairs {
        let mut cmd = driver.command(bins, pair, mode, duration)?;
        cmd.stdout(output_file(&pair.ns.path("plant.out")).map_err(|e| e.to_string())?)
            .stderr(output_file(&pair.ns.path("plant.err")).map_err(|e| e.to_string())?);
        let cpus = pair.plant_cpu.map(|c| vec![c]);
        let started = Instant::now();
        plants.push((
            Guard::spawn_with(
                &mut cmd,
                driver.name(),
                cpus.as_deref(),
                pair.plant_priority,
            )
            .map_err(|e| format!("cannot start {}: {e}", driver.name()))?,
            started,
        ));
    }
    Ok(plants)
}

/// Waits up to `bound` for each driver in turn, killing one that does not end. Returns why
/// drivers failed, and each driver's CPU time as a share of its wall time (`None` for one
/// that failed).
fn wait_for_drivers(
    plants: &mut [(Guard, Instant)],
    pairs: &[PairSpec<'_>],
    driver: &DriverProgram,
    bound: Duration,
) -> (Vec<String>, Vec<Option<f64>>) {
    let mut plant_failures = Vec::new();
    let mut driver_cpu = vec![None; plants.len()];
    for (i, (plant, started)) in plants.iter_mut().enumerate() {
        match plant.wait_for_with_cpu(bound) {
            Some((status, cpu)) if status.success() => {
                let wall = started.elapsed().as_secs_f64();
                driver_cpu[i] = (wall > 0.0).then(|| cpu.as_secs_f64() / wall);
            }
            Some((status, _)) => plant_failures.push(format!(
                "{} {i} exited with {status}: {}",
                driver.name(),
                std::fs::read_to_string(pairs[i].ns.path("plant.err"))
                    .unwrap_or_default()
                    .trim()
            )),
            None => {
                plant.kill();
                plant_failures.push(format!(
                    "{} {i} did not finish within {bound:?}; killed",
                    driver.name()
                ));
            }
        }
    }
    (plant_failures, driver_cpu)
}

/// Stops pair `i`'s daemon and reads what the pair left: its report, record, interval log,
/// trajectory and the driver's summary line. A pair without a report or a readable record is
/// pushed onto `errors` (`None`), so that every pair's failure is named; an unreadable
/// interval log ends the run.
fn finish_pair(
    i: usize,
    daemon: &mut Guard,
    pair: &PairSpec<'_>,
    driver: &DriverProgram,
    cpu: Option<CpuUse>,
    driver_cpu: Option<f64>,
    errors: &mut Vec<String>,
) -> Result<Option<PairRun>, String> {
    let status = daemon.terminate(DAEMON_STOP);
    let err = std::fs::read_to_string(pair.ns.path("daemon.err")).unwrap_or_default();
    let report = match (status, read_daemon_report(&pair.ns.path("report.json"))) {
        (Some(s), Ok(report)) if s.success() => report,
        (status, report) => {
            let why = report.err().unwrap_or_default();
            errors.push(format!(
                "daemon {i} ({}) ended with {status:?} without a report {why}: {}",
                pair.ns.robot,
                err.trim()
            ));
            return Ok(None);
        }
    };
    let record_bytes = match pair.daemon.record.file_name() {
        None => None,
        Some(name) => match std::fs::metadata(pair.ns.path(name)) {
            Ok(meta) => Some(meta.len()),
            Err(e) => {
                errors.push(format!(
                    "daemon {i} ({}) exited cleanly but its --record {name} is unreadable: {e}",
                    pair.ns.robot
                ));
                return Ok(None);
            }
        },
    };
    let histograms = read_interval_log(&pair.hlog).map_err(|e| e.to_string())?;
    let trajectory = read_trajectory(&pair.ns.path("trajectory.csv")).unwrap_or_default();
    let fell_at_s = trajectory
        .iter()
        .find(|r| has_fallen(&r.state))
        .map(|r| r.t);
    if let Some(logs) = &pair.logs {
        keep_logs(pair.ns, logs);
    }
    let plant_line = std::fs::read_to_string(pair.ns.path("plant.out"))
        .unwrap_or_default()
        .lines()
        .find(|l| driver.is_summary(l))
        .unwrap_or("")
        .to_string();
    Ok(Some(PairRun {
        histograms,
        report,
        cpu,
        plant_line,
        hlog: pair.hlog.clone(),
        fell_at_s,
        plant_cycles: trajectory.len() as u64,
        transitions: err
            .lines()
            // The daemon logs each transition as `[t s] #n From -> To on event (cause C)`.
            .filter(|l| l.contains("] #") && l.contains(" -> "))
            .map(|l| l.trim_start_matches("balanced: ").to_string())
            .collect(),
        record_bytes,
        driver_cpu,
    }))
}

/// Copies a pair's outputs next to the report (best effort: they are for reading, the
/// numbers are already parsed).
fn keep_logs(ns: &Namespace, logs: &Path) {
    let with = |ext: &str| {
        let mut name = logs.as_os_str().to_owned();
        name.push(ext);
        PathBuf::from(name)
    };
    let joined = |a: &str, b: &str| {
        let read = |f: &str| std::fs::read_to_string(ns.path(f)).unwrap_or_default();
        format!("== {a}\n{}\n== {b}\n{}", read(a), read(b))
    };
    let _ = std::fs::write(with(".daemon.txt"), joined("daemon.out", "daemon.err"));
    let _ = std::fs::write(with(".plant.txt"), joined("plant.out", "plant.err"));
    let _ = std::fs::copy(ns.path("trajectory.csv"), with(".trajectory.csv"));
    let _ = std::fs::copy(ns.path("report.json"), with(".report.json"));
}

/// Waits until the daemon says it is waiting for samples, or fails with its stderr.
pub(crate) fn wait_ready(daemon: &mut Guard, stderr: &Path) -> Result<(), String> {
    let deadline = Instant::now() + DAEMON_START;
    loop {
        let text = std::fs::read_to_string(stderr).unwrap_or_default();
        if text.contains("waiting for state samples") {
            return Ok(());
        }
        if let Some(status) = daemon.try_status() {
            return Err(format!(
                "{} exited with {status} during start-up: {}",
                daemon.name(),
                text.trim()
            ));
        }
        if Instant::now() > deadline {
            daemon.kill();
            return Err(format!(
                "{} did not get ready within {DAEMON_START:?}: {}",
                daemon.name(),
                text.trim()
            ));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Cycles and seconds of a lockstep plant's line "… lockstep: N cycles in T s (…)".
pub fn parse_lockstep(line: &str) -> Option<(u64, f64)> {
    let rest = &line[line.find("lockstep:")? + 9..];
    let mut words = rest.split_whitespace();
    let cycles = words.next()?.parse().ok()?;
    let _ = words.next()?; // "cycles"
    let _ = words.next()?; // "in"
    let seconds = words.next()?.parse().ok()?;
    Some((cycles, seconds))
}

/// A driver's round trip, state published → the command answering it received, as its
/// summary line reports it (µs, on the driver's clock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoundTrip {
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// Largest.
    pub max_us: f64,
    /// Samples answered within the driver's wait: the only ones measured, so the
    /// percentiles say nothing about the rest.
    pub answered: u64,
}

/// The round trip of a driver's summary line: balance-plant's "state published -> command
/// arrived: p50 X us, p99 Y us, max Z us (N answered …" or the Python example's "state
/// published -> its answer received: …" (the same words after the colon).
pub fn parse_round_trip(line: &str) -> Option<RoundTrip> {
    let rest = &line[line.find("state published ->")?..];
    let word_after = |key: &str| {
        rest[rest.find(key)? + key.len()..]
            .split_whitespace()
            .next()
    };
    let us = |key: &str| {
        word_after(key)?
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && *v >= 0.0)
    };
    Some(RoundTrip {
        p50_us: us("p50 ")?,
        p99_us: us("p99 ")?,
        max_us: us("max ")?,
        answered: word_after(" (")?.parse().ok()?,
    })
}

/// The Python that runs [`DriverProgram::PythonExample`]: `override_python` (the
/// `BALANCE_PYTHON` variable) or `<target>/py-venv/bin/python`, the venv `.ci/run` makes;
/// checked to import `balance_client`, or why not, in words a report can show.
pub fn locate_python(
    override_python: Option<std::ffi::OsString>,
    target: &Path,
) -> Result<PathBuf, String> {
    let from_env = override_python.is_some();
    let python = override_python
        .map(PathBuf::from)
        .unwrap_or_else(|| target.join("py-venv").join("bin").join("python"));
    if !python.is_file() {
        return Err(if from_env {
            format!("BALANCE_PYTHON={} is not a file", python.display())
        } else {
            format!(
                "no Python venv at {} (make it as .ci/run does: python3 -m venv target/py-venv; \
                 target/py-venv/bin/pip install ./client-lib/python), or set BALANCE_PYTHON",
                python.display()
            )
        });
    }
    let example = DriverProgram::python_example();
    if !example.is_file() {
        return Err(format!("{} is missing", example.display()));
    }
    let out = Command::new(&python)
        .args(["-c", "import balance_client"])
        .output()
        .map_err(|e| format!("cannot run {}: {e}", python.display()))?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        return Err(format!(
            "{} cannot import balance_client ({}); pip install ./client-lib/python into it",
            python.display(),
            stderr.lines().last().unwrap_or("no message").trim()
        ));
    }
    Ok(python)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two seconds of one real daemon (on-state trigger, event wait, 1 kHz, 500 µs budget, low
    /// priorities on any CPU) in a namespace of its own, its plant side played by `driver`.
    fn two_seconds_of_one_pair(
        namespace: &str,
        record: Recording,
        driver: &DriverProgram,
    ) -> PairRun {
        // The test build's own binaries: the suite's build (`--bin`, as a user's release
        // build resolves features) would recompile dependencies beside `cargo test`'s.
        balance_tests::build_workspace_binaries();
        let bins = Binaries::beside_this_exe(false).unwrap_or_else(|e| panic!("{e}"));
        let ns = Namespace::new(namespace).unwrap();
        let pair = PairSpec {
            ns: &ns,
            daemon: DaemonSpec {
                rate_hz: 1000,
                trigger: "on-state",
                wait: "event",
                cpu: None,
                priority: 10,
                budget_us: 500,
                record,
            },
            hlog: ns.path("latency.hlog"),
            plant_cpu: None,
            plant_priority: Some(5),
            logs: None,
        };
        run_pairs_driven_by(
            &bins,
            std::slice::from_ref(&pair),
            PlantMode::Realtime,
            Duration::from_secs(2),
            driver,
        )
        .unwrap_or_else(|e| panic!("{e}"))
        .pop()
        .unwrap()
    }

    /// A real daemon and plant for two seconds, recording MCAP: the bench gets its numbers from
    /// the JSON the daemon wrote, and they agree with the daemon's own interval log.
    #[test]
    fn the_bench_reads_a_real_daemons_json_report() {
        let run = two_seconds_of_one_pair("report", Recording::Mcap, &DriverProgram::Plant);
        let report = &run.report;
        let c = &report.counters;
        assert_eq!(report.version, balanced::stats::EXIT_REPORT_VERSION);
        assert!(c.cycles > 0, "{report:?}");
        // Every cycle's command went out: a failed publish is the one way this differs.
        assert_eq!(c.commands_published, c.cycles, "{report:?}");
        assert_eq!(c.command_publish_errors, 0, "{report:?}");
        assert_eq!(report.deadline_budget_ns, 500_000);
        assert!(report.rt.summary.starts_with("rt: "), "{:?}", report.rt);
        assert!(report.errors.is_empty(), "{:?}", report.errors);
        // Every end-to-end sample once in both: the report's run-wide histogram and the sum of
        // the hlog's intervals.
        let e2e = report.stage(balanced::stats::Stage::EndToEnd);
        let logged = run
            .stage("end_to_end")
            .expect("the hlog has end-to-end samples");
        assert_eq!(e2e.samples, logged.len());
        assert_eq!(e2e.max, logged.max());
        assert!(e2e.p50 > 0 && e2e.p50 <= e2e.p99 && e2e.p99 <= e2e.max);
        assert!((0.0..=1.0).contains(&run.miss_rate()));
        // The recording-cost rows read these two: the record's size once the daemon closed
        // it, and the statistics thread's own CPU share, which recording every cycle makes
        // non-zero.
        assert!(
            run.record_bytes.is_some_and(|b| b > 0),
            "{:?}",
            run.record_bytes
        );
        assert!(
            report.stats_thread_cpu_duty > 0.0 && report.stats_thread_cpu_duty <= 1.0,
            "{report:?}"
        );
    }

    #[test]
    fn daemon_sets_configure_the_shipped_file_and_the_clock_follows_the_plant_mode() {
        let ns = Namespace::new("sets").unwrap();
        let spec = DaemonSpec {
            rate_hz: 2000,
            trigger: "periodic",
            wait: "hybrid",
            cpu: Some(0),
            priority: 42,
            budget_us: 250,
            record: Recording::Off,
        };
        let load = |mode| {
            let args = daemon_sets(&ns, &spec, mode);
            let sets: Vec<balanced::config::SetOverride> = args
                .chunks(2)
                .map(|pair| {
                    assert_eq!(pair[0], "--set");
                    balanced::config::SetOverride::parse(&pair[1]).unwrap()
                })
                .collect();
            balanced::config::DaemonConfig::load_with(&config_file("balanced.toml"), &sets)
                .unwrap_or_else(|e| panic!("{e}"))
        };
        use balanced::config::{SampleClock, Trigger, WaitStrategy};
        let realtime = load(PlantMode::Realtime);
        assert_eq!(realtime.robot_name, ns.robot);
        assert_eq!(realtime.ipc.prefix, ns.prefix);
        assert_eq!(realtime.control_loop.rate_hz, 2000);
        assert_eq!(realtime.control_loop.trigger, Trigger::Periodic);
        assert_eq!(realtime.control_loop.wait, WaitStrategy::Hybrid);
        assert_eq!(realtime.control_loop.deadline_budget_ns, 250_000);
        assert_eq!(realtime.rt.cpu, Some(0));
        assert_eq!(realtime.rt.priority, 42);
        assert_eq!(realtime.control_loop.clock, SampleClock::Monotonic);
        assert_eq!(
            load(PlantMode::Lockstep).control_loop.clock,
            SampleClock::Simulated
        );
    }

    #[test]
    fn both_drivers_round_trip_lines_parse_and_others_do_not() {
        let rust = "balance-plant realtime: 3000 cycles, 2998 with a fresh command, 2 on the \
                    watchdog's zero current; state published -> command arrived: p50 61.2 us, \
                    p99 240.5 us, max 1204.0 us (2996 answered within half a period)";
        assert_eq!(
            parse_round_trip(rust),
            Some(RoundTrip {
                p50_us: 61.2,
                p99_us: 240.5,
                max_us: 1204.0,
                answered: 2996
            })
        );
        let python = "motor_driver: state published -> its answer received: p50 180.3 us, \
                      p99 395.0 us, max 399.9 us (2871 answered within 400 us)";
        assert_eq!(
            parse_round_trip(python),
            Some(RoundTrip {
                p50_us: 180.3,
                p99_us: 395.0,
                max_us: 399.9,
                answered: 2871
            })
        );
        // The example's other summary line, a cut-off line and a garbled number are not one.
        assert_eq!(
            parse_round_trip("motor_driver: 3000 cycles at 1000 Hz for robot sim: 3000 fresh"),
            None
        );
        assert_eq!(
            parse_round_trip(&python[..python.find("max").unwrap()]),
            None
        );
        assert_eq!(parse_round_trip(&python.replace("180.3", "NaN")), None);
    }

    #[test]
    fn a_missing_python_says_where_it_looked() {
        let target = std::env::temp_dir().join(format!("bench-nopy-{}", std::process::id()));
        let venv = locate_python(None, &target).unwrap_err();
        assert!(venv.contains("py-venv/bin/python"), "{venv}");
        assert!(venv.contains("BALANCE_PYTHON"), "{venv}");
        let given = locate_python(Some(target.join("python").into()), &target).unwrap_err();
        assert!(given.starts_with("BALANCE_PYTHON="), "{given}");
    }

    /// The Python example as the driver of a real daemon: the suite gets its round trip, the
    /// daemon's latencies and its CPU. The Python is `BALANCE_PYTHON` or the tests' venv,
    /// made here if missing by the helper every Python test shares, so a fresh clone's
    /// `cargo test --workspace` needs nothing prepared.
    #[test]
    fn the_python_example_drives_a_daemon_the_suite_reads() {
        let given = std::env::var_os("BALANCE_PYTHON")
            .map(Ok)
            .unwrap_or_else(|| balance_tests::python::python_with_client().map(Into::into));
        let python = match given
            .and_then(|python| target_dir().and_then(|t| locate_python(Some(python), &t)))
        {
            Ok(python) => python,
            Err(why) => {
                if !balance_tests::precondition(false, &format!("the Python driver: {why}")) {
                    return;
                }
                unreachable!("precondition(false) either returns false or panics")
            }
        };
        let run = two_seconds_of_one_pair(
            "pydriver",
            Recording::Off,
            &DriverProgram::PythonExample { python },
        );
        let rt = parse_round_trip(&run.plant_line)
            .unwrap_or_else(|| panic!("no round trip in {:?}", run.plant_line));
        assert!(rt.answered > 0 && rt.answered <= 2000, "{rt:?}");
        assert!(rt.p50_us > 0.0 && rt.p50_us <= rt.p99_us && rt.p99_us <= rt.max_us);
        // Every answered sample was a daemon cycle.
        assert!(
            run.report.counters.cycles >= rt.answered,
            "{:?}",
            run.report
        );
        assert!(run.stage("end_to_end").is_some());
        // A process that ran a 1 kHz loop for 2 s used some CPU, and at most the two cores
        // a Python process with a helper thread could.
        let cpu = run.driver_cpu.expect("the driver's CPU at its exit");
        assert!(cpu > 0.0 && cpu <= 2.0, "{cpu}");
        assert_eq!((run.plant_cycles, run.fell_at_s), (0, None));
    }

    #[test]
    fn lockstep_line_parses() {
        let line = "balance-plant lockstep: 20000 cycles in 1.234 s (16207 cycles/s)";
        assert_eq!(parse_lockstep(line), Some((20000, 1.234)));
    }

    #[test]
    fn stat_fields_after_a_name_with_spaces() {
        let path = std::env::temp_dir().join(format!("bench-stat-{}", std::process::id()));
        std::fs::write(
            &path,
            "123 (balanced control) S 1 2 3 4 5 6 7 8 9 10 250 150 0 0 20 0 1 0\n",
        )
        .unwrap();
        assert_eq!(
            stat_cpu_ns(&path),
            Some(400 * 1_000_000_000 / clock_ticks_per_s())
        );
        let _ = std::fs::remove_file(path);
    }
}
