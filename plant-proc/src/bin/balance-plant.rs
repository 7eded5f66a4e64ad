//! `balance-plant`: the simulated robot as a process, talking to `balanced` over iceoryx2
//! through balance-client's driver API, exactly as a hardware motor driver does.
//!
//! - `--mode realtime`: a state sample every control period on a CLOCK_MONOTONIC absolute
//!   schedule, the newest valid command applied zero-order-hold (zero current after the
//!   driver's own timeout), RK4 substeps in between.
//! - `--mode lockstep`: publish state k, wait for the command that answers it, integrate one
//!   period, repeat as fast as possible. Deterministic: with the same scenario and gains the
//!   trajectory equals `balance-sim run`'s to the last bit.
//! - `--mode hardware --hardware FILE.toml`: no iceoryx2 at all. The plant, paced as in
//!   realtime mode, sits behind two emulated ODrive axes on the userspace CAN bus and an
//!   emulated IIO IMU, for the real `balance-odrive` driver process
//!   (`balance_plant::hardware`). Held upright until both axes are first in closed loop.
//!
//! Every numeric argument is bounded and checked by the command line parser, and `--out` is
//! created before connecting, so a bad command line fails at once with one line on stderr
//! (exit 2) instead of after a run, or with a panic.
//!
//! `--wheels-off-ground` holds the simulated robot on a stand with its wheels spinning freely
//! (the bench of `balancectl bringup`), and `--reverse-wheel left|right` wires one motor
//! backwards, the first-day mistake bring-up catches.
//!
//! `--record FILE.mcap` writes every step on the daemon's Foxglove topics (the state sent,
//! the currents applied, the daemon's mode as its commands said, the round trip as
//! end-to-end), from a thread of its own so that the loop never formats or compresses.
//!
//! Nothing is lost on the way out: SIGINT and SIGTERM only set a flag that both loops read
//! every step, and a run that fails part-way (the daemon stops answering in lockstep) ends the
//! same way, so the trajectory up to the last step, the summary and a closed MCAP file are
//! written whatever ended the run. Exit codes: 0 the run ended (its duration, or the robot
//! fell), 2 a usage or run error (after writing what ran), 3 the robot fell and
//! `--fail-on-fall` was given, 130 stopped by SIGINT, 143 by SIGTERM (128 + the signal, the
//! shell's convention, so that a script can tell an interrupted run from a finished one).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use balance_client::clock::{monotonic_now_ns, sleep_until_ns};
use balance_client::rt::{setup_realtime, RtSettings};
use balance_client::{CommandSource, Driver, IpcSettings, StateReading, StateSample};
use balance_control::config::load_robot;
use balance_control::{Wheel, WheelCurrents};
use balance_foxglove::WallClock;
use balance_plant::closed_loop::{has_fallen, record_of, ShapedPlan, StepRecord};
use balance_plant::paths::resolve_config_path;
use balance_plant::plant::{PlantConfig, SimulatedPlant, Support};
use balance_plant::recording::{plant_cycle, HeardModes, PlantStep, RunRecording};
use balance_plant::scenario::Scenario;
use balance_plant::trajectory_csv::write_trajectory;
use clap::{Parser, ValueEnum};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mode {
    Realtime,
    Lockstep,
    /// Emulated hardware: two ODrive axes on the userspace CAN bus and an IIO IMU, for the
    /// real `balance-odrive` driver (no iceoryx2).
    Hardware,
}

/// A wheel as `--reverse-wheel` names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum WheelArg {
    Left,
    Right,
}

impl From<WheelArg> for Wheel {
    fn from(w: WheelArg) -> Wheel {
        match w {
            WheelArg::Left => Wheel::Left,
            WheelArg::Right => Wheel::Right,
        }
    }
}

/// Longest `--duration`, s (24 h). The trajectory is kept in memory until the end, about 100
/// bytes per control period (8.6 GB for 24 h at 1 kHz), so runs that long need the memory.
const MAX_DURATION_S: f64 = 86_400.0;

/// Records reserved up front: ten minutes at 1 kHz (about 60 MB). A longer run grows its
/// buffers as it goes, so no argument can make the start-up reserve an absurd amount.
const PREALLOC_STEPS: u64 = 600_000;

/// Longest of the `--…-timeout-ms` waits, ms (one hour): longer is never meant, and the bound
/// keeps deadline arithmetic far from overflow.
const MAX_WAIT_MS: u64 = 3_600_000;

/// Longest `--command-timeout-ms`, ms: a robot running on one current for a minute without a
/// correction is not being driven.
const MAX_COMMAND_TIMEOUT_MS: u64 = 60_000;

/// The simulated robot, over iceoryx2
#[derive(Parser, Debug)]
#[command(name = "balance-plant", version)]
struct Args {
    /// Scenario file (config/scenarios/*.toml), the same files balance-sim reads.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// realtime: paced by the clock; lockstep: as fast as the daemon answers.
    #[arg(long, value_enum)]
    mode: Mode,
    /// Robot instance name; must match the daemon's robot_name.
    #[arg(long, default_value = "sim")]
    robot_name: String,
    /// The nominal robot (the scenario's [plant] section scales it into the true robot);
    /// default config/robot.toml.
    #[arg(long, value_name = "FILE")]
    robot: Option<PathBuf>,
    /// Trajectory CSV (balance-sim's header); created (or truncated) at start, written at the
    /// end of the run, also when SIGINT or SIGTERM ended it.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Also record every step as MCAP on the topics of `balanced --record FILE.mcap`: the
    /// state sent, the currents applied, the daemon's mode and fault as its commands said
    /// (a `/mode` message when they change) and the round trip (state stamp -> command
    /// arrival) as /timing's end_to_end. Created at start, flushed every second, closed at the
    /// end of the run, also when SIGINT or SIGTERM ended it.
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Run for this many seconds instead of the scenario's duration (finite, > 0, at most
    /// 86400 = 24 h).
    #[arg(long, value_name = "SECONDS", value_parser = parse_duration_s)]
    duration: Option<f64>,
    /// iceoryx2 file prefix; must match the daemon's [ipc] prefix.
    #[arg(long, default_value = IpcSettings::DEFAULT_PREFIX)]
    ipc_prefix: String,
    /// iceoryx2 root path; must match the daemon's [ipc] root_path.
    #[arg(long, value_name = "DIR")]
    ipc_root: Option<PathBuf>,
    /// Realtime: zero current when no command arrived for this long, ms (1..=60000).
    #[arg(long, default_value_t = 20,
          value_parser = clap::value_parser!(u64).range(1..=MAX_COMMAND_TIMEOUT_MS))]
    command_timeout_ms: u64,
    /// Lockstep: give up when a command takes longer than this, ms (1..=3600000).
    #[arg(long, default_value_t = 2000,
          value_parser = clap::value_parser!(u64).range(1..=MAX_WAIT_MS))]
    lockstep_timeout_ms: u64,
    /// Realtime: run the plant's loop at this SCHED_FIFO priority (1..=99), as a hardware
    /// driver would; without it a busy machine delays the plant, not just the daemon.
    #[arg(long, value_name = "PRIORITY", value_parser = clap::value_parser!(u8).range(1..=99))]
    rt_priority: Option<u8>,
    /// The bench of `balancectl bringup`: the body held upright on a stand, both wheels off
    /// the ground and spinning freely (J φ̈ = K_m i − cα φ̇ each); the samples report x and ψ
    /// from the wheel angles as a driver's encoder formulas do. The scenario's disturbances
    /// act on the held body and are ignored.
    #[arg(long)]
    wheels_off_ground: bool,
    /// Simulates a wiring mistake: this wheel's motor gets the negated current. The
    /// trajectory's i_l and i_r stay the currents the daemon commanded.
    #[arg(long, value_enum, value_name = "WHEEL")]
    reverse_wheel: Option<WheelArg>,
    /// Hardware mode: the emulated hardware's file (config/hardware/emulated.toml): the bus
    /// socket, the two ODrive axes, the IIO IMU and optional faults.
    #[arg(long, value_name = "FILE.toml")]
    hardware: Option<PathBuf>,
    /// Hardware mode: write DIR/frames.csv (every frame the axes received or sent),
    /// DIR/axes.csv (every axis state or error change) and DIR/truth.csv (the true state each
    /// period, stamped on CLOCK_MONOTONIC) at the end of the run, also after SIGINT or SIGTERM.
    #[arg(long, value_name = "DIR")]
    hardware_log: Option<PathBuf>,
    /// Lockstep: how long to wait for the daemon to appear before the run, ms (1..=3600000).
    #[arg(long, default_value_t = 10_000,
          value_parser = clap::value_parser!(u64).range(1..=MAX_WAIT_MS))]
    connect_timeout_ms: u64,
    /// Realtime and lockstep: exit 3 when the robot fell (after writing what ran), for a
    /// script whose question is "did it stay up?", such as scripts/closed-loop-demo. Without
    /// it a fall is one way for the run to end, and the exit is 0.
    #[arg(long)]
    fail_on_fall: bool,
}

/// `--duration`: a finite number of seconds in (0, [`MAX_DURATION_S`]].
fn parse_duration_s(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 && s <= MAX_DURATION_S => Ok(s),
        Ok(_) => Err(format!(
            "out of range; allowed finite, > 0 and <= {MAX_DURATION_S} s (24 h)"
        )),
        Err(_) => Err("not a number of seconds".to_owned()),
    }
}

/// The exit code of a run whose robot fell, with `--fail-on-fall`: apart from 2 (a usage or
/// run error) so that a script can tell "it fell" from "it could not run".
const FELL_EXIT: u8 = 3;

fn fail(message: impl std::fmt::Display) -> ExitCode {
    eprintln!("balance-plant: {message}");
    ExitCode::from(2)
}

fn main() -> ExitCode {
    balance_client::install_sigbus_report("balance-plant");
    let args = match Args::try_parse() {
        Ok(args) => args,
        Err(err) => return clap_failure(err),
    };
    let stop = match StopSignal::install() {
        Ok(stop) => stop,
        Err(message) => return fail(message),
    };
    match run(&args, &stop) {
        Ok(Ending::Finished) => ExitCode::SUCCESS,
        Ok(Ending::Fell) => ExitCode::from(FELL_EXIT),
        Ok(Ending::Stopped(signal)) => ExitCode::from(128 + signal.number() as u8),
        Err(message) => fail(message),
    }
}

/// Help and version go to stdout with exit 0, as clap does; any other clap error becomes one
/// line (its first, which names the flag, the value and the reason) and exit 2.
fn clap_failure(err: clap::Error) -> ExitCode {
    fail(balance_client::usage::clap_error_line(err, "balance-plant"))
}

/// The signals that end a run early and keep what it did: Ctrl-C and the service manager's stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StopSignalKind {
    Interrupt,
    Terminate,
}

impl StopSignalKind {
    const ALL: [StopSignalKind; 2] = [StopSignalKind::Interrupt, StopSignalKind::Terminate];

    fn number(self) -> i32 {
        match self {
            StopSignalKind::Interrupt => signal_hook::consts::SIGINT,
            StopSignalKind::Terminate => signal_hook::consts::SIGTERM,
        }
    }

    fn name(self) -> &'static str {
        match self {
            StopSignalKind::Interrupt => "SIGINT",
            StopSignalKind::Terminate => "SIGTERM",
        }
    }
}

/// Which stop signal arrived, if any: the handler only stores the signal's number, and the
/// loops look at it once a step, so the run ends between steps with every record kept.
#[derive(Clone)]
struct StopSignal(Arc<AtomicUsize>);

impl StopSignal {
    fn install() -> Result<StopSignal, String> {
        let flag = Arc::new(AtomicUsize::new(0));
        for kind in StopSignalKind::ALL {
            signal_hook::flag::register_usize(
                kind.number(),
                Arc::clone(&flag),
                kind.number() as usize,
            )
            .map_err(|e| format!("cannot install the {} handler: {e}", kind.name()))?;
        }
        Ok(StopSignal(flag))
    }

    fn received(&self) -> Option<StopSignalKind> {
        let number = self.0.load(Ordering::Relaxed);
        StopSignalKind::ALL
            .into_iter()
            .find(|kind| kind.number() as usize == number)
    }
}

/// How a run ended, for the exit code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ending {
    /// Its duration ran out, or the robot fell without `--fail-on-fall`.
    Finished,
    /// The robot fell, and `--fail-on-fall` asked for the exit to say so.
    Fell,
    /// A stop signal ended it early.
    Stopped(StopSignalKind),
}

/// What a loop hands back whatever ended it: every step it took, and why it stopped. A failure
/// part-way is carried here rather than returned at once, so that the steps before it are
/// written too.
struct LoopOutcome {
    records: Vec<StepRecord>,
    stopped_by: Option<StopSignalKind>,
    failure: Option<String>,
}

impl LoopOutcome {
    /// No steps yet, and room for `steps` records (up to `PREALLOC_STEPS`).
    fn with_room_for(steps: u64) -> Self {
        LoopOutcome {
            records: Vec::with_capacity(steps.min(PREALLOC_STEPS) as usize),
            stopped_by: None,
            failure: None,
        }
    }

    /// A run that ended before its first step.
    fn failed(failure: String) -> Self {
        LoopOutcome {
            records: Vec::new(),
            stopped_by: None,
            failure: Some(failure),
        }
    }
}

fn run(args: &Args, stop: &StopSignal) -> Result<Ending, String> {
    let (scenario, plant_config, steps) = load_plant(args)?;
    if args.mode == Mode::Hardware {
        return hardware(args, &scenario, plant_config, steps, stop);
    }
    if args.hardware.is_some() || args.hardware_log.is_some() {
        return Err("--hardware and --hardware-log need --mode hardware".to_owned());
    }
    let plant = SimulatedPlant::new(plant_config).map_err(|e| format!("{}: {e}", scenario.file))?;
    // Started before the loop's thread may take SCHED_FIFO, so the writer does not inherit it.
    let recorder = args.record.as_deref().map(Recorder::start).transpose()?;
    let connected = Driver::builder(&args.robot_name)
        .ipc(ipc_settings(args))
        .command_timeout(Duration::from_millis(args.command_timeout_ms))
        .create();
    let mut driver = match connected {
        Ok(driver) => driver,
        Err(e) => {
            // An empty recording, but a closed one.
            let _ = recorder.map(Recorder::finish);
            return Err(e.to_string());
        }
    };
    let record = |step: PlantStep| {
        if let Some(r) = &recorder {
            r.take(step);
        }
    };
    if let Some(priority) = args.rt_priority {
        set_fifo_priority(priority);
    }
    let outcome = match ShapedPlan::new(&scenario) {
        Err(e) => LoopOutcome::failed(format!("[limits]: {e}")),
        Ok(plan) => {
            let plant_loop = PlantLoop {
                scenario: &scenario,
                plant,
                driver: &mut driver,
                steps,
                stop,
                record: &record,
                plan,
                outcome: LoopOutcome::with_room_for(steps),
            };
            match args.mode {
                Mode::Lockstep => plant_loop.lockstep(args),
                Mode::Hardware => unreachable!("hardware mode returned above"),
                Mode::Realtime => {
                    plant_loop.realtime(&balance_client::discovery::no_daemon_answered(
                        &args.robot_name,
                        &ipc_settings(args),
                    ))
                }
            }
        }
    };
    end_run(args, outcome, recorder, steps)
}

fn ipc_settings(args: &Args) -> IpcSettings {
    IpcSettings {
        root_path: args.ipc_root.clone(),
        prefix: args.ipc_prefix.clone(),
    }
}

/// The scenario, the plant it describes with the command line's changes, and the run's length
/// in control periods.
fn load_plant(args: &Args) -> Result<(Scenario, PlantConfig, u64), String> {
    let scenario = Scenario::load(&args.scenario).map_err(|e| e.to_string())?;
    let robot_path = resolve_config_path(args.robot.clone(), "config/robot.toml");
    let nominal = load_robot(&robot_path).map_err(|e| e.to_string())?;
    // The parser bounded the duration, so this cannot overflow: at most 24 h of periods.
    let steps = match args.duration {
        Some(seconds) => (seconds * 1e9 / scenario.period_ns as f64).round().max(1.0) as u64,
        None => scenario.steps(),
    };
    // Before connecting: a run must not end with nowhere to put its trajectory.
    std::fs::File::create(&args.out)
        .map_err(|e| format!("--out {}: cannot create: {e}", args.out.display()))?;
    let mut plant_config = scenario.plant_config(&nominal);
    if args.wheels_off_ground {
        plant_config.support = Support::WheelsOffGround;
    }
    plant_config.reversed_wheel = args.reverse_wheel.map(Wheel::from);
    Ok((scenario, plant_config, steps))
}

/// Writes the trajectory and closes the recording whatever ended the loop, then says how it
/// ended: the loop's failure as the error, a stop signal on stderr.
fn end_run(
    args: &Args,
    outcome: LoopOutcome,
    recorder: Option<Recorder>,
    steps: u64,
) -> Result<Ending, String> {
    let written = write_trajectory(&args.out, &outcome.records)
        .map_err(|e| format!("--out {}: {e}", args.out.display()));
    // Closed whatever happened to the trajectory: the recording is the other half of the run.
    let recorded = recorder.map_or(Ok(()), Recorder::finish);
    written?;
    recorded?;
    if let Some(failure) = outcome.failure {
        return Err(match outcome.records.len() {
            0 => failure,
            done => format!(
                "{failure} (the {done} steps before it are in {})",
                args.out.display()
            ),
        });
    }
    let fell = outcome.records.last().filter(|r| has_fallen(&r.state));
    if let Some(last) = fell {
        eprintln!(
            "balance-plant: the robot fell at t = {} s (|theta| > pi/2) after {} of {steps} \
             steps; the trajectory is in {}",
            last.t,
            outcome.records.len(),
            args.out.display()
        );
    }
    match outcome.stopped_by {
        None if fell.is_some() && args.fail_on_fall => Ok(Ending::Fell),
        Some(signal) => {
            let t = outcome.records.last().map_or(0.0, |r| r.t);
            eprintln!(
                "balance-plant: stopped by {} after {} of {steps} steps (t = {t} s); the \
                 trajectory up to there is in {}",
                signal.name(),
                outcome.records.len(),
                args.out.display()
            );
            Ok(Ending::Stopped(signal))
        }
        None => Ok(Ending::Finished),
    }
}

/// `--mode hardware`: the plant behind emulated ODrive axes and an IIO IMU, until the
/// duration after the release, a fall, or a stop signal; then the trajectory, the hardware
/// log and the summary (stderr). Exit codes as realtime mode's.
fn hardware(
    args: &Args,
    scenario: &Scenario,
    mut plant_config: PlantConfig,
    steps: u64,
    stop: &StopSignal,
) -> Result<Ending, String> {
    use balance_plant::hardware::{config::HardwareConfig, emulator};
    let Some(path) = args.hardware.as_deref() else {
        return Err(
            "--mode hardware needs --hardware FILE.toml (config/hardware/emulated.toml)".to_owned(),
        );
    };
    if args.reverse_wheel.is_some() {
        return Err("--reverse-wheel is not for --mode hardware: set [faults] reversed_motor in the hardware file"
            .to_owned());
    }
    if args.record.is_some() {
        return Err("--record is not for --mode hardware: use --hardware-log DIR".to_owned());
    }
    let config = HardwareConfig::load(path).map_err(|e| e.to_string())?;
    plant_config.reversed_wheel = None;
    let support = plant_config.support;
    let plant = SimulatedPlant::new(plant_config).map_err(|e| format!("{}: {e}", scenario.file))?;
    if let Some(priority) = args.rt_priority {
        set_fifo_priority(priority);
    }
    let setup = emulator::Setup {
        scenario,
        hardware: &config,
        steps,
        log: args.hardware_log.is_some(),
        make_fifo: &make_fifo,
    };
    eprintln!(
        "balance-plant hardware: bus unix:{}, ODrive nodes {} (left) and {} (right), IIO at {}, buffer {}; {}",
        config.can.path.display(),
        config.odrive.left_node,
        config.odrive.right_node,
        config.imu.dir.join("iio:device0").display(),
        config.imu.buffer.display(),
        if support == Support::WheelsOffGround {
            "wheels off the ground, not held"
        } else {
            "held upright until both axes are in closed loop"
        }
    );
    let outcome = emulator::run(&setup, plant, support, &|| stop.received().is_some())?;
    let written = write_trajectory(&args.out, &outcome.records)
        .map_err(|e| format!("--out {}: {e}", args.out.display()));
    let logged = match (&args.hardware_log, &outcome.log) {
        (Some(dir), Some(log)) => emulator::write_log(dir, log),
        _ => Ok(()),
    };
    for line in outcome.summary.lines() {
        eprintln!("balance-plant hardware: {line}");
    }
    written?;
    logged?;
    match (outcome.stopped, stop.received()) {
        (true, Some(signal)) => {
            eprintln!(
                "balance-plant: stopped by {}; the trajectory up to there ({} rows) is in {}",
                signal.name(),
                outcome.records.len(),
                args.out.display()
            );
            Ok(Ending::Stopped(signal))
        }
        _ => Ok(Ending::Finished),
    }
}

/// mkfifo(3) with mode 0600: the emulated IIO buffer.
#[allow(unsafe_code)]
fn make_fifo(path: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c_path = std::ffi::CString::new(path.as_os_str().as_bytes())
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidInput, "a NUL in the path"))?;
    // SAFETY: `c_path` is a valid NUL-terminated string that outlives the call; mkfifo reads
    // it and touches no other memory.
    if unsafe { libc::mkfifo(c_path.as_ptr(), 0o600) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// How often the `--record` thread hands its file to the operating system: at most this much
/// of a run is lost to a SIGKILL.
const RECORD_FLUSH: Duration = Duration::from_secs(1);

/// The `--record` thread. The loops hand it each step (a copy of plain data: no formatting,
/// compression or file I/O on the loop's thread); it makes the records, notes the daemon's
/// mode changes, writes them and flushes every [`RECORD_FLUSH`]. It stops at the first error,
/// which it prints at once and [`Recorder::finish`] returns.
struct Recorder {
    steps: mpsc::Sender<PlantStep>,
    thread: JoinHandle<Result<(), String>>,
}

impl Recorder {
    /// Creates the file (refusing a name that is not `.mcap`) and starts the thread.
    fn start(path: &Path) -> Result<Recorder, String> {
        let mut recording = RunRecording::create(path, "balance-plant", WallClock::now())?;
        let (steps, inbox) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("record".into())
            .spawn(move || {
                write_steps(&mut recording, &inbox)
                    .and_then(|()| recording.finish().map(drop))
                    .map_err(|e| {
                        let message = format!("--record: {e}; the recording stops there");
                        eprintln!("balance-plant: {message}");
                        message
                    })
            })
            .map_err(|e| format!("--record: cannot start its thread: {e}"))?;
        Ok(Recorder { steps, thread })
    }

    /// Queues one step. After an error the thread is gone and the step is dropped; the run
    /// goes on and its end reports the error.
    fn take(&self, step: PlantStep) {
        let _ = self.steps.send(step);
    }

    /// Writes what is queued, closes the file and returns the thread's error, if any.
    fn finish(self) -> Result<(), String> {
        drop(self.steps);
        self.thread
            .join()
            .unwrap_or_else(|_| Err("--record: its thread panicked".to_owned()))
    }
}

fn write_steps(
    recording: &mut RunRecording,
    inbox: &mpsc::Receiver<PlantStep>,
) -> std::io::Result<()> {
    let mut modes = HeardModes::default();
    let mut flushed = Instant::now();
    loop {
        match inbox.recv_timeout(RECORD_FLUSH) {
            Ok(step) => {
                if let Some(transition) = modes.observe(&step) {
                    recording.transition(&transition)?;
                }
                recording.cycle(&plant_cycle(&step))?;
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(()),
        }
        if flushed.elapsed() >= RECORD_FLUSH {
            recording.flush()?;
            flushed = Instant::now();
        }
    }
}

fn sample_of(
    state: &[f64; 6],
    seq: u64,
    session_id: u64,
    stamp_ns: u64,
    flags: u32,
) -> StateSample {
    StateSample {
        seq,
        session_id,
        stamp_ns,
        x_m: state[0],
        x_dot_m_s: state[1],
        pitch_rad: state[2],
        pitch_rate_rad_s: state[3],
        yaw_rad: state[4],
        yaw_rate_rad_s: state[5],
        flags,
        _reserved: 0,
    }
}

/// What both loops run: the plant, its connection to the daemon and the scenario's shaped
/// plan, for `steps` periods, each step handed to `record` and kept in `outcome`.
struct PlantLoop<'a> {
    scenario: &'a Scenario,
    plant: SimulatedPlant,
    driver: &'a mut Driver,
    steps: u64,
    stop: &'a StopSignal,
    record: &'a dyn Fn(PlantStep),
    plan: ShapedPlan,
    outcome: LoopOutcome,
}

impl PlantLoop<'_> {
    /// Hands step `k` to the recorder and keeps its record, then advances the plant a period
    /// on the currents applied; false when the robot fell, which ends the run.
    fn keep(&mut self, k: u64, step: PlantStep, measured: &[f64; 6], truth: [f64; 6]) -> bool {
        let currents = step.applied;
        (self.record)(step);
        let kept = record_of(self.scenario, &mut self.plan, k, measured, truth, currents);
        self.outcome.records.push(kept);
        if has_fallen(&truth) {
            return false;
        }
        self.plant.apply(currents);
        self.plant.advance_period();
        true
    }

    fn lockstep(mut self, args: &Args) -> LoopOutcome {
        let session = self.driver.session_id();
        let Some(probes) = self.probe_until_answered(args, session) else {
            return self.outcome;
        };
        let timeout = Duration::from_millis(args.lockstep_timeout_ms);
        let started = Instant::now();
        // Steps whose sample went out: step k is seq `probes + k + 1` at `k` periods.
        let mut attempted = 0;
        for k in 0..self.steps {
            if let Some(signal) = self.stop.received() {
                self.outcome.stopped_by = Some(signal);
                break;
            }
            attempted = k + 1;
            if !self.lockstep_step(k, probes + k + 1, session, timeout, args) {
                break;
            }
        }
        // As the real-time loop does, the run ends its session on purpose, so the daemon
        // logs the end of a run (`-> Disarmed on driver end`) rather than a stale-sample stop
        // once the samples cease. `Driver::end_session` stamps the wall clock; this session is
        // on the simulated clock, so its last sample is the next period's, flagged as both.
        let _ = self.driver.publish_state_sample(sample_of(
            &self.plant.measure(),
            probes + attempted + 1,
            session,
            attempted * self.scenario.period_ns,
            StateSample::FLAG_SIMULATED_CLOCK | StateSample::FLAG_SESSION_END,
        ));
        let elapsed = started.elapsed().as_secs_f64();
        say(&format!(
            "balance-plant lockstep: {} cycles in {elapsed:.6} s ({:.0} cycles/s)",
            self.outcome.records.len(),
            self.outcome.records.len() as f64 / elapsed.max(1e-9)
        ));
        self.outcome
    }

    /// The first samples are lost while the daemon's subscriber connects, so probe until a
    /// command answers. Probes (FLAG_PROBE, at simulated time 0) are answered with zero and
    /// never step the controller; the run then goes on in the same session, so the daemon's
    /// controller starts at the run's first sample, as balance-sim's does. The last probe's
    /// seq, or none when a stop signal or a failure (in the outcome) ended the run.
    fn probe_until_answered(&mut self, args: &Args, session: u64) -> Option<u64> {
        let connect_deadline = Instant::now() + Duration::from_millis(args.connect_timeout_ms);
        let initial = self.plant.true_state();
        let mut probe_seq = 0;
        loop {
            if let Some(signal) = self.stop.received() {
                self.outcome.stopped_by = Some(signal);
                return None;
            }
            probe_seq += 1;
            let probe = sample_of(
                &initial,
                probe_seq,
                session,
                0,
                StateSample::FLAG_SIMULATED_CLOCK | StateSample::FLAG_PROBE,
            );
            let answered = self
                .driver
                .publish_state_sample(probe)
                .map_err(|e| e.to_string())
                .and_then(|()| {
                    self.driver
                        .wait_command_answering(probe_seq, Duration::from_millis(20))
                        .map_err(|e| e.to_string())
                });
            match answered {
                Ok(Some(_)) => return Some(probe_seq),
                Ok(None) => {}
                Err(message) => {
                    self.outcome.failure = Some(message);
                    return None;
                }
            }
            if Instant::now() > connect_deadline {
                self.outcome.failure = Some(format!(
                    "no daemon answered for robot {:?} within {} ms; is balanced running with the same robot_name and ipc prefix?",
                    args.robot_name, args.connect_timeout_ms
                ));
                return None;
            }
        }
    }

    /// Step `k`: publish the measured state as sample `seq`, wait up to `timeout` for the
    /// command that answers it, apply it; false when the run ends here.
    fn lockstep_step(
        &mut self,
        k: u64,
        seq: u64,
        session: u64,
        timeout: Duration,
        args: &Args,
    ) -> bool {
        let truth = self.plant.true_state();
        let measured = self.plant.measure();
        let stamp = k * self.scenario.period_ns;
        let sent = sample_of(
            &measured,
            seq,
            session,
            stamp,
            StateSample::FLAG_SIMULATED_CLOCK,
        );
        let sent_at_ns = monotonic_now_ns();
        if let Err(e) = self.driver.publish_state_sample(sent) {
            self.outcome.failure = Some(format!("step {k}: {e}"));
            return false;
        }
        let answer = poll_then_wait(self.driver, seq, timeout, self.stop);
        let arrived_ns = monotonic_now_ns();
        let command = match answer {
            Ok(Answer::Command(command)) => command,
            Ok(Answer::Stopped(signal)) => {
                self.outcome.stopped_by = Some(signal);
                return false;
            }
            Ok(Answer::TimedOut) => {
                self.outcome.failure = Some(format!(
                    "step {k}: no command answered within {} ms{}",
                    args.lockstep_timeout_ms,
                    newest_command_note(self.driver)
                ));
                return false;
            }
            Err(e) => {
                self.outcome.failure = Some(format!("step {k}: {e}"));
                return false;
            }
        };
        let currents = if command.is_finite() {
            WheelCurrents {
                left_a: command.i_left_a,
                right_a: command.i_right_a,
            }
        } else {
            WheelCurrents::ZERO
        };
        let step = PlantStep {
            sent,
            sent_at_ns,
            answer: Some((command, arrived_ns)),
            heard: Some(command),
            applied: currents,
        };
        self.keep(k, step, &measured, truth)
    }
}

/// How long the lockstep plant polls for the daemon's answer before it sleeps on the command
/// event. The daemon answers within microseconds of the sample (its compute plus, when it polls
/// too, no wake-up at all), while an event wake-up costs tens of microseconds on a VM: polling
/// first is what lets lockstep run faster than two wake-ups per step. A daemon that takes
/// longer is waited for on the event as before.
const LOCKSTEP_POLL: Duration = Duration::from_micros(200);

/// The longest single sleep on the command event in lockstep: a stop signal is seen within
/// this, however long `--lockstep-timeout-ms` is (a Ctrl-C in a terminal stops the daemon
/// too, and the plant must not sit out the whole timeout before it writes its trajectory).
const LOCKSTEP_SIGNAL_CHECK: Duration = Duration::from_millis(50);

/// What the lockstep plant got while it waited for its answer.
enum Answer {
    Command(balance_client::CurrentCommand),
    TimedOut,
    Stopped(StopSignalKind),
}

/// The command answering sample `seq`: polled for [`LOCKSTEP_POLL`], then waited for on the
/// event for the rest of `timeout`, in slices of [`LOCKSTEP_SIGNAL_CHECK`] between which a stop
/// signal ends the wait.
fn poll_then_wait(
    driver: &mut Driver,
    seq: u64,
    timeout: Duration,
    stop: &StopSignal,
) -> Result<Answer, balance_client::MessageWaitError> {
    let started = Instant::now();
    while started.elapsed() < LOCKSTEP_POLL {
        // A zero timeout only looks: it never sleeps.
        if let Some(command) = driver.wait_command_answering(seq, Duration::ZERO)? {
            return Ok(Answer::Command(command));
        }
    }
    loop {
        let left = timeout.saturating_sub(started.elapsed());
        if left.is_zero() {
            return Ok(Answer::TimedOut);
        }
        if let Some(command) =
            driver.wait_command_answering(seq, left.min(LOCKSTEP_SIGNAL_CHECK))?
        {
            return Ok(Answer::Command(command));
        }
        if let Some(signal) = stop.received() {
            return Ok(Answer::Stopped(signal));
        }
    }
}

/// What the daemon's newest command said, for the failure of a lockstep step that was never
/// answered: a daemon that stopped answers no sample, and its mode and fault say why. The
/// usual cause is a stale stop: with `loop.clock = "simulated"` the daemon takes a wall-clock
/// silence of `loop.event_timeout_ms` for a dead plant, and a plant descheduled that long on
/// a loaded machine (or stopped in a debugger) is one. Without this the failure reads as if
/// the daemon had hung, when its log says it stopped on purpose.
fn newest_command_note(driver: &mut Driver) -> String {
    let Some(newest) = driver.latest_command().received else {
        return "; no command has arrived at all".to_owned();
    };
    let mode = newest
        .decode_mode()
        .map_or_else(|e| e.to_string(), |m| format!("{m:?}"));
    let fault = newest
        .decode_fault()
        .map_or_else(|e| e.to_string(), |f| format!("{f:?}"));
    let answers = if newest.answers_session_id == 0 {
        "answers no sample (it stopped answering: see its log; a plant silent for \
         loop.event_timeout_ms reads as stale to a daemon on the simulated clock)"
            .to_owned()
    } else {
        format!("answers sample {}", newest.answers_seq)
    };
    format!(
        "; the daemon's newest command (#{}), mode {mode}, fault {fault}, {answers}",
        newest.seq
    )
}

/// Writes one line to stdout, ignoring a closed pipe: the summary must not panic the process
/// that has a trajectory still to write.
fn say(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

/// SCHED_FIFO for this thread through the real-time setup every process of the project shares,
/// each step reported on stderr; the plant keeps running without it (the numbers it reports
/// then include the scheduler's delays). Only SCHED_FIFO is asked for: the plant stands in for a
/// driver's timing on a shared test machine, where the scheduler is what delays it.
fn set_fifo_priority(priority: u8) {
    let settings = RtSettings {
        cpu: None,
        priority,
        lock_memory: false,
        hold_dma_latency: false,
        required: false,
        stack_prefault_bytes: 0,
    };
    // Not required, so setup_realtime reports failures instead of returning them; take the
    // report either way.
    let report = setup_realtime(&settings).unwrap_or_else(|error| *error.report);
    for line in report.lines() {
        eprintln!("balance-plant: {line}");
    }
    if report.is_degraded() {
        eprintln!("balance-plant: continuing at normal priority");
    }
}

fn percentile(sorted: &[u64], q: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let index = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[index]
}

/// How the daemon answered the realtime plant: the round trip of each sample answered within
/// half a period, and how many steps ran on a fresh command or on the watchdog's zero.
struct AnswerStats {
    latencies_ns: Vec<u64>,
    fresh: u64,
    substituted: u64,
}

impl AnswerStats {
    fn summary(&mut self, cycles: usize) -> String {
        self.latencies_ns.sort_unstable();
        let latencies_ns = &self.latencies_ns;
        let us = |ns: u64| ns as f64 / 1e3;
        format!(
            "balance-plant realtime: {cycles} cycles, {} with a fresh command, {} on the \
             watchdog's zero current; state published -> command arrived: p50 {:.1} us, p99 \
             {:.1} us, max {:.1} us ({} answered within half a period)",
            self.fresh,
            self.substituted,
            us(percentile(latencies_ns, 0.5)),
            us(percentile(latencies_ns, 0.99)),
            us(latencies_ns.last().copied().unwrap_or(0)),
            latencies_ns.len()
        )
    }
}

impl PlantLoop<'_> {
    /// The realtime loop. A run that has had no fresh command [`ANSWER_WINDOW`] after it
    /// started ends with `no_daemon` as its failure: a plant (or driver) started with a robot
    /// name, prefix or root no daemon uses would otherwise run on the watchdog's zero current
    /// to the end and exit 0, looking healthy.
    ///
    /// [`ANSWER_WINDOW`]: balance_client::discovery::ANSWER_WINDOW
    fn realtime(mut self, no_daemon: &str) -> LoopOutcome {
        let period = self.scenario.period_ns;
        let mut answers = AnswerStats {
            latencies_ns: Vec::with_capacity(self.steps.min(PREALLOC_STEPS) as usize),
            fresh: 0,
            substituted: 0,
        };
        let started_ns = monotonic_now_ns();
        let mut next = started_ns + period;
        for k in 0..self.steps {
            sleep_until_ns(next);
            if let Some(signal) = self.stop.received() {
                self.outcome.stopped_by = Some(signal);
                break;
            }
            // A late wake-up does not catch up with a burst of samples: a driver publishes one
            // sample per period, and the daemon bounds how far seq may advance by the time the
            // stream advanced (a burst would look like a forged jump).
            next = (next + period).max(monotonic_now_ns() + period / 2);
            if !self.realtime_step(k, &mut answers, started_ns, no_daemon) {
                break;
            }
        }
        // However the loop ended (the scenario's end, a signal, a fall), the plant stops on
        // purpose: its last sample says so, and the daemon logs the end of a run (`Balancing ->
        // Disarmed on driver end`) rather than a stale-sample stop. Nothing waits for the
        // answer: no current is applied after this.
        let _ = self
            .driver
            .end_session(&StateReading::from_state_array(self.plant.measure()));
        say(&answers.summary(self.outcome.records.len()));
        self.outcome
    }

    /// Step `k`: publish the measured state, wait up to half a period for its answer, apply
    /// the newest valid command; false when the run ends here.
    fn realtime_step(
        &mut self,
        k: u64,
        answers: &mut AnswerStats,
        started_ns: u64,
        no_daemon: &str,
    ) -> bool {
        let period = self.scenario.period_ns;
        let answer_window_ns = balance_client::discovery::ANSWER_WINDOW.as_nanos() as u64;
        let truth = self.plant.true_state();
        let measured = self.plant.measure();
        let reading = StateReading::from_state_array(measured);
        let sent = match self.driver.publish_state(&reading) {
            Ok(sent) => sent,
            Err(e) => {
                self.outcome.failure = Some(format!("step {k}: {e}"));
                return false;
            }
        };
        // Wait for the answer to this sample for up to half a period, then apply whatever is
        // newest and valid: the driver's watchdog substitutes zero current when it is stale.
        let answer = match self
            .driver
            .wait_command_answering(sent.seq, Duration::from_nanos(period / 2))
        {
            Ok(Some(command)) => {
                let arrived_ns = monotonic_now_ns();
                answers
                    .latencies_ns
                    .push(arrived_ns.saturating_sub(sent.stamp_ns));
                Some((command, arrived_ns))
            }
            _ => None,
        };
        let view = self.driver.latest_command();
        if view.source == CommandSource::Fresh {
            answers.fresh += 1;
        } else {
            answers.substituted += 1;
        }
        if answers.fresh == 0 && monotonic_now_ns().saturating_sub(started_ns) >= answer_window_ns {
            self.outcome.failure = Some(no_daemon.to_owned());
            return false;
        }
        let (left_a, right_a) = view.currents_a();
        let currents = WheelCurrents { left_a, right_a };
        let step = PlantStep {
            sent,
            sent_at_ns: sent.stamp_ns,
            answer,
            heard: view.received,
            applied: currents,
        };
        self.keep(k, step, &measured, truth)
    }
}
