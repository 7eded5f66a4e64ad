//! The loop a motor-driver integrator copies: read sensors → publish state → apply the
//! newest valid command, at 1 kHz. The sensor and motor here are fakes so it runs anywhere:
//!
//! ```text
//! cargo run -p balance-client --example motor_driver -- --help
//! cargo run -p balance-client --example motor_driver -- --robot-name sim --seconds 2
//! cargo run -p balance-client --example motor_driver -- --rt-priority 70 --cpu 1
//! ```
//!
//! Replace `FakeSensor` and `FakeMotors` with your hardware and keep the rest: the pacing, the
//! watchdog (zero current unless the newest command is fresh) and the no-daemon check.
//!
//! A driver started with a robot name or IPC prefix no daemon uses would run on the watchdog's
//! zero current forever and look healthy. So if no fresh command has come one second after the
//! loop started, it says which robot, prefix and root it tried and how to see the robots that
//! do run, and exits with `EXIT_NO_DAEMON` (3).
//!
//! A daemon can also answer every sample and still never command current: it is disarmed,
//! latched in a fault, or (the usual case) in the safe stop it made when the previous driver
//! went silent, which a new driver session never leaves by itself. Those fresh commands carry
//! zero current and the daemon's mode, so at the end a run that got fresh commands but none
//! from a daemon driving current (balancing or a bring-up pulse) says which mode the daemon
//! was in and the `balancectl` command that fixes it, and exits with `EXIT_NEVER_BALANCED` (4).
//! A run that was driven at any point exits 0.
//!
//! A real driver's loop is as time-critical as the daemon's: a state published late is a
//! command computed late. `--rt-priority` runs the same real-time setup as the daemon's control
//! thread (`balance_client::rt`: mlockall, pinning to `--cpu`, SCHED_FIFO, stack pre-fault) and
//! prints what each step did or why it failed; `--rt-required` makes a failure fatal.

use balance_client::clock::{monotonic_now_ns, sleep_until_ns};
use balance_client::discovery::{never_balanced, no_daemon_answered, ANSWER_WINDOW};
use balance_client::rt::{setup_realtime, RtSettings};
use balance_client::usage::{clap_error_line, IpcArgs};
use balance_client::{CommandSource, CurrentCommand, Driver, IpcSettings, StateReading};
use clap::Parser;
use std::process::ExitCode;

const PERIOD_NS: u64 = 1_000_000; // 1 kHz

/// How long after the loop starts the first fresh command must have come, ns
/// (`balance_client::discovery::ANSWER_WINDOW`, which every driver shares).
const ANSWER_WINDOW_NS: u64 = ANSWER_WINDOW.as_nanos() as u64;

/// Exit code when no daemon answered within [`ANSWER_WINDOW_NS`].
const EXIT_NO_DAEMON: u8 = 3;

/// Exit code when the daemon answered but never drove current during the run.
const EXIT_NEVER_BALANCED: u8 = 4;

const EXIT_CODES: &str = "Exit codes:
  0  ran for --seconds, with a daemon answering that balanced (or pulsed) at some point
  1  could not connect or publish, or a required real-time step failed
  2  usage error: bad flag or value
  3  no fresh command within 1 s of starting: no daemon serves this robot name, prefix and root
  4  the daemon answered but never balanced: every fresh command carried zero current (it was
     disarmed, stopped or in a fault; a new driver session needs `balancectl arm`); stderr
     names its mode and the balancectl command to run";

/// Longest `--seconds`: a day. A longer run is never meant, and the bound keeps the deadline
/// arithmetic far from overflow.
const MAX_SECONDS: f64 = 86_400.0;

/// Example motor driver: publish the state at 1 kHz, apply the daemon's newest fresh
/// command, zero current otherwise
#[derive(Parser, Debug)]
#[command(name = "motor_driver", after_help = EXIT_CODES)]
struct Args {
    /// Robot whose daemon to serve (the daemon's `robot_name`).
    #[arg(long, value_name = "NAME", default_value = "sim")]
    robot_name: String,
    /// How long to run, s (above 0, at most 86400).
    #[arg(long, value_name = "S", default_value = "2", value_parser = parse_seconds)]
    seconds: f64,
    #[command(flatten)]
    ipc: IpcArgs,
    /// Real-time setup: mlockall, stack pre-fault and SCHED_FIFO at this priority (1..=99);
    /// without it the loop runs at normal priority.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(1..=99))]
    rt_priority: Option<u8>,
    /// With --rt-priority: pin the loop to this CPU.
    #[arg(long, value_name = "N", requires = "rt_priority")]
    cpu: Option<usize>,
    /// With --rt-priority: exit if any real-time step fails.
    #[arg(long, requires = "rt_priority")]
    rt_required: bool,
}

fn parse_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if s > 0.0 && s <= MAX_SECONDS => Ok(s),
        _ => Err(format!(
            "allowed: a number above 0 and at most {MAX_SECONDS}"
        )),
    }
}

/// Why the run did not succeed; each maps to one line of [`EXIT_CODES`].
enum RunError {
    Failed(Box<dyn std::error::Error>),
    NoDaemon(String),
    NeverBalanced(String),
}

impl<E: Into<Box<dyn std::error::Error>>> From<E> for RunError {
    fn from(e: E) -> Self {
        RunError::Failed(e.into())
    }
}

fn main() -> ExitCode {
    // A full /dev/shm kills a process with SIGBUS; say so instead of dying silently.
    balance_client::install_sigbus_report("motor_driver");
    let args = match Args::try_parse() {
        Ok(args) => args,
        Err(e) => {
            eprintln!("motor_driver: {}", clap_error_line(e, "motor_driver"));
            return ExitCode::from(2);
        }
    };
    // Errors print with Display, one readable line, not main's default Debug dump.
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(RunError::Failed(error)) => {
            eprintln!("motor_driver: {error}");
            ExitCode::FAILURE
        }
        Err(RunError::NoDaemon(warning)) => {
            eprintln!("motor_driver: {warning}");
            ExitCode::from(EXIT_NO_DAEMON)
        }
        Err(RunError::NeverBalanced(warning)) => {
            eprintln!("motor_driver: {warning}");
            ExitCode::from(EXIT_NEVER_BALANCED)
        }
    }
}

fn run(args: &Args) -> Result<(), RunError> {
    // Real-time setup before connecting, as the daemon's control thread does, so that the
    // memory iceoryx2 maps is locked too. The loop below runs on this thread, which is why
    // the setup runs here and not on a helper thread.
    let _rt = match args.rt_priority {
        Some(priority) => {
            let settings = RtSettings {
                cpu: args.cpu,
                priority,
                required: args.rt_required,
                ..RtSettings::default()
            };
            // Every step's line either way, then (if required and one failed) the error.
            let report = setup_realtime(&settings).inspect_err(|error| {
                error.report.print_to_stderr();
            })?;
            report.print_to_stderr();
            Some(report)
        }
        None => {
            eprintln!("motor_driver: real-time setup off (--rt-priority N turns it on)");
            None
        }
    };

    // Connect once, before the loop. The default 20 ms command timeout is the watchdog:
    // if the daemon dies, latest_command() returns zero current after 20 ms.
    let ipc = args.ipc.settings();
    let robot = args.robot_name.as_str();
    let mut driver = Driver::builder(robot).ipc(ipc.clone()).create()?;
    let mut sensor = FakeSensor;
    let mut motors = FakeMotors::default();
    let mut counts = [0u64; 5]; // indexed like `source_index`

    // Deadline k is start + k periods: sleeping to absolute instants keeps the rate exact
    // whatever each cycle costs, where a relative sleep would add every overshoot.
    let periods = (args.seconds * 1e9 / PERIOD_NS as f64) as u64;
    let start_ns = monotonic_now_ns();
    let mut answered = false;
    // Whether any fresh command came from a daemon driving current, and the newest fresh
    // command, whose mode and fault explain a run that was never driven.
    let mut driven = false;
    let mut last_fresh: Option<CurrentCommand> = None;
    let mut cycles = 0u64;
    let mut skipped = 0u64;
    let mut k = 0u64;
    while k < periods {
        // 1. Read the sensors, 2. publish at once so the stamp is the sensing time.
        let reading = sensor.read(monotonic_now_ns() - start_ns);
        driver.publish_state(&reading)?;

        // 3. Apply what the watchdog allows: the newest fresh command, else zero current.
        //    (A real driver can also wait briefly for the answer to this sample with
        //    `driver.wait_command_answering(seq, timeout)` before deciding.)
        let view = driver.latest_command();
        let (left_a, right_a) = view.currents_a();
        motors.apply(left_a, right_a);
        counts[source_index(view.source)] += 1;
        cycles += 1;
        if view.is_fresh() {
            answered = true;
            driven |= view.command.decode_mode().is_ok_and(|m| m.drives_current());
            last_fresh = Some(view.command);
        }

        let now = monotonic_now_ns();
        if !answered && now - start_ns >= ANSWER_WINDOW_NS {
            return Err(RunError::NoDaemon(no_daemon_warning(robot, &ipc, &counts)));
        }
        let next = next_period(k, start_ns, now);
        skipped += next - k - 1;
        k = next;
        sleep_until_ns(start_ns + k * PERIOD_NS);
    }
    // The run is over: say so, so the daemon disarms (`driver end`) instead of waiting for the
    // samples to go stale, then leave the motors without current.
    driver.end_session(&sensor.read(monotonic_now_ns() - start_ns))?;
    // A run shorter than the answer window ends with the same check.
    if !answered {
        return Err(RunError::NoDaemon(no_daemon_warning(robot, &ipc, &counts)));
    }

    println!(
        "{cycles} cycles for robot {robot}: {} fresh, {} timed out, {} never received, \
         {} non-finite, {} other session; {skipped} periods skipped after overruns; last \
         current applied {:?} A",
        counts[0], counts[1], counts[4], counts[2], counts[3], motors.last_a
    );
    // Answered, but never driven: the "N fresh" above alone would hide that every one of
    // those commands was zero current.
    if let (false, Some(last)) = (driven, last_fresh) {
        return Err(RunError::NeverBalanced(never_balanced(
            robot, &ipc, &last, counts[0],
        )));
    }
    Ok(())
}

/// The deadline after period `k`'s work, ending at `now_ns`: the next period, or, after an
/// overrun, the first period at least half a period ahead. A driver never catches up with a
/// burst of samples: the daemon would see many samples for little stamp time, and each would
/// be a stale reading by the time it was answered.
fn next_period(k: u64, start_ns: u64, now_ns: u64) -> u64 {
    let next = k + 1;
    if start_ns + next * PERIOD_NS >= now_ns {
        return next;
    }
    (now_ns - start_ns + PERIOD_NS / 2).div_ceil(PERIOD_NS)
}

/// One line: what was tried, what came instead, and the command that shows which robots run.
fn no_daemon_warning(robot: &str, ipc: &IpcSettings, counts: &[u64; 5]) -> String {
    format!(
        "{} ({} never received, {} other session, {} timed out, so zero current was applied)",
        no_daemon_answered(robot, ipc),
        counts[4],
        counts[3],
        counts[1],
    )
}

fn source_index(source: CommandSource) -> usize {
    match source {
        CommandSource::Fresh => 0,
        CommandSource::TimedOut => 1,
        CommandSource::NonFinite => 2,
        CommandSource::OtherSession => 3,
        CommandSource::NeverReceived => 4,
    }
}

/// Stands in for encoders and an IMU: a robot wobbling gently in place.
struct FakeSensor;

impl FakeSensor {
    /// The reading `elapsed_ns` after the loop started.
    fn read(&mut self, elapsed_ns: u64) -> StateReading {
        let t_s = elapsed_ns as f64 * 1e-9;
        let w = 2.0 * std::f64::consts::PI * 0.5; // 0.5 Hz wobble
        StateReading {
            pitch_rad: 0.02 * (w * t_s).sin(),
            pitch_rate_rad_s: 0.02 * w * (w * t_s).cos(),
            ..StateReading::default()
        }
    }
}

/// Stands in for the motor controllers.
#[derive(Default)]
struct FakeMotors {
    last_a: (f64, f64),
}

impl FakeMotors {
    fn apply(&mut self, left_a: f64, right_a: f64) {
        self.last_a = (left_a, right_a);
    }
}
