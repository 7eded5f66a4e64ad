//! `balancectl`: the operator's command line for a running `balanced` daemon. It finds the
//! robots that run (`list`, [`list`]), reads telemetry (`status`, and `watch`: a live terminal
//! view, [`watch_view`], or one line per refresh) and sends setpoints and mode requests
//! (`setpoint`, `arm`, `disarm`, `reset`, and `bringup`'s pulses, [`bringup`]) through the
//! monitor side of `balance-client`, and nothing else: it never touches the daemon's
//! configuration or the motor-driver services.
//!
//! Exit codes (also in `--help` and the README): see [`EXIT_CODES`]. A request exits 0 only
//! when the daemon's verdict says it was accepted, and a setpoint only if no fault followed
//! it within `--fault-window-ms`. Every error is one line on stderr, and
//! nothing here panics on a closed stdout or stderr: output is written with
//! `let _ = writeln!(..)`.

use std::fmt::Write as _;
use std::io::{self, IsTerminal as _, Write as _};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use balance_client::status_report::{
    self as status, code_text, micros, mode_text, snake_case, uptime_text,
};
use balance_client::{
    ConnectError, FaultCode, IpcSettings, Mode, Monitor, Request, RequestVerdict, Setpoint, Stage,
    Telemetry, TrajectoryWire, UnknownCodeError, VerdictEntry, VerdictWait,
};
use balance_control::reference::Trajectory;
use balanced::control_loop::decode_trajectory;
use clap::{Parser, Subcommand};

/// The trajectory forms `--x` and `--psi` accept, quoted in every parse error.
const TRAJECTORY_FORMS: &str = "hold:V | step:INITIAL:FINAL:AT_S | ramp:INITIAL:RATE:START_S | \
                                sine:OFFSET:AMP:FREQ_HZ:PHASE";

/// Longest single wait while polling for the first telemetry. iceoryx2 hands a late
/// subscriber the history sample when the daemon's publisher notices it, which raises no
/// event (and the event of a regular send can fire before our listener is connected); short
/// slices bound how long such a sample sits unseen, where one long wait would only find it
/// at the deadline.
const POLL_SLICE: Duration = Duration::from_millis(20);

/// Longest sleep between checks of the Ctrl-C flag in `watch`, so it stops promptly even
/// with a long refresh interval. The terminal view also reads telemetry this often, so its
/// history has every message of the daemon's default 10 Hz.
const STOP_CHECK: Duration = Duration::from_millis(50);

/// `watch --interval-ms` when not given: a line every half second is readable as it scrolls;
/// the terminal view redraws in place, so it can follow the daemon's 10 Hz telemetry.
const LINE_REFRESH_MS: u64 = 500;
const SCREEN_REFRESH_MS: u64 = 100;

#[path = "balancectl/list.rs"]
mod list;
#[path = "balancectl/watch_view.rs"]
mod watch_view;

#[path = "balancectl/bringup.rs"]
mod bringup;

/// What each exit code means; printed at the end of `--help`.
const EXIT_CODES: &str = "Exit codes:
  0  done; for arm, disarm, reset: the daemon accepted the request; for setpoint: accepted,
     and no fault followed within --fault-window-ms; for list: the listing worked, even if it
     found no robot
  1  the daemon is not reachable (no telemetry, or it did not take the request in time); for
     list: iceoryx2's files could not be read
  2  usage error: bad flag or value, malformed trajectory, invalid robot name or IPC setting
  3  the daemon refused the request; the reason is on stderr
  4  the daemon took the request but its verdict is unknown (no longer in telemetry after a
     burst of requests, or a verdict code this balancectl does not know): check `status`
  5  bringup: a wheel did not turn the documented way; the fix is printed
  6  bringup: the daemon aborted a pulse (zero current); its log says why
  7  setpoint: accepted, but within --fault-window-ms (1000 ms) of the verdict the daemon's
     telemetry showed the robot fallen, Fault(Fall); `balancectl reset` clears it
  8  setpoint: accepted, but within --fault-window-ms the daemon latched another fault,
     Fault(NonFiniteOutput) (the controller's current was not finite); the fault is named";

/// Longest `--timeout-ms` and `--interval-ms`, ms (one hour): longer is never meant, and the
/// bound keeps deadline arithmetic far from overflow.
const MAX_WAIT_MS: u64 = 3_600_000;

/// `setpoint --fault-window-ms` when not given, ms. A reference the robot cannot follow made
/// it fall 86 to 243 ms after it was accepted (before the daemon shaped references), and the
/// body falls from the 5° arm angle to the 30° fall angle in about 190 ms without current: a
/// second covers either several times over, and is short enough to wait for on every
/// setpoint.
const FAULT_WINDOW_MS: u64 = 1000;

/// Inspect and command a running balanced daemon
#[derive(Parser, Debug)]
#[command(name = "balancectl", version)]
#[command(arg_required_else_help = true, after_help = EXIT_CODES)]
struct Cli {
    /// Robot whose daemon to talk to (the daemon's `robot_name`).
    #[arg(long, global = true, value_name = "NAME", default_value = "sim")]
    robot_name: String,
    /// iceoryx2 file prefix; must match the daemon's `ipc.prefix`.
    #[arg(long, global = true, value_name = "P", default_value = IpcSettings::DEFAULT_PREFIX)]
    ipc_prefix: String,
    /// iceoryx2 root directory (absolute); must match the daemon's `ipc.root_path`.
    #[arg(long, global = true, value_name = "DIR")]
    ipc_root: Option<PathBuf>,
    /// How long to wait for telemetry, and then for the daemon's verdict on a request, before
    /// deciding the daemon is not reachable, ms (1..=3600000).
    #[arg(
        long,
        global = true,
        value_name = "N",
        default_value_t = 1000,
        value_parser = clap::value_parser!(u64).range(1..=MAX_WAIT_MS)
    )]
    timeout_ms: u64,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// List every robot with a daemon under --ipc-prefix and --ipc-root, with its mode,
    /// controller and uptime; a robot whose daemon died or is silent is listed as such
    /// (--robot-name is not used).
    List {
        /// One JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Every robot of the fleet over zenoh: name, alive or gone, mode, fault, misses, p99,
    /// last seen (`balancectl fleet --connect tcp/DESK:7447 [--json] [--follow]`). Runs
    /// `balance-fleet list` (or `balance-fleet disarm ROBOT …` after `disarm`), found beside
    /// balancectl or on PATH, so that this package links no network stack. See `balance-fleet
    /// list --help` for its flags.
    Fleet {
        /// Passed to `balance-fleet`.
        #[arg(
            trailing_var_arg = true,
            allow_hyphen_values = true,
            value_name = "ARGS"
        )]
        args: Vec<String>,
    },
    /// Print one telemetry snapshot.
    Status {
        /// One JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Follow the daemon until q or Ctrl-C: on a terminal a live view (pitch, position against
    /// its reference, currents and latency over time; mode and the last transition), else one
    /// status line per refresh.
    Watch {
        /// Time between refreshes, ms (1..=3600000); 100 for the terminal view, 500 for lines.
        #[arg(
            long,
            value_name = "N",
            value_parser = clap::value_parser!(u64).range(1..=MAX_WAIT_MS)
        )]
        interval_ms: Option<u64>,
        /// Stop after this many lines (implies --plain).
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
        count: Option<u64>,
        /// One status line per refresh even on a terminal, as when stdout is a pipe or a file.
        #[arg(long)]
        plain: bool,
    },
    /// Send new reference trajectories for x (m) and psi (rad) and a pitch offset. The daemon
    /// shapes every reference it accepts to limits.speed_max_m_s and limits.accel_max_m_s2
    /// (x) and limits.yaw_rate_max_rad_s and limits.yaw_accel_max_rad_s2 (psi), starting from
    /// where the robot is: a step or a hold far away becomes a move at those limits. It
    /// refuses, naming the limit (exit 3): x outside [limits.x_min_m, limits.x_max_m]; psi
    /// outside +-1e6 rad; a ramp's rate or a sine's peak rate or acceleration beyond the
    /// limits; a sine above loop.rate_hz / 2; a value or derivative that overflows f64 (e.g.
    /// sine:0:5e-324:1e308:0); |theta_d| > 0.05 rad. After "accepted" it watches telemetry for
    /// --fault-window-ms and exits 7 or 8 if the robot faulted.
    Setpoint {
        /// Wheel-axle position reference, m (rates in m/s).
        #[arg(
            long = "x",
            value_name = "TRAJECTORY",
            default_value = "hold:0",
            value_parser = parse_trajectory
        )]
        x: TrajectoryWire,
        /// Heading reference, rad (rates in rad/s).
        #[arg(
            long,
            value_name = "TRAJECTORY",
            default_value = "hold:0",
            value_parser = parse_trajectory
        )]
        psi: TrajectoryWire,
        /// Desired pitch offset from upright, rad (at most 0.05 in magnitude).
        #[arg(
            long,
            value_name = "RAD",
            default_value = "0",
            value_parser = parse_finite,
            allow_negative_numbers = true
        )]
        theta_d: f64,
        /// After the daemon accepted the setpoint, how long to watch its telemetry for a
        /// fault the setpoint may have caused, ms (0..=3600000; 0 does not watch): Fault(Fall)
        /// exits 7, any other fault 8. A fault already latched before the setpoint is not
        /// counted.
        #[arg(
            long,
            value_name = "N",
            default_value_t = FAULT_WINDOW_MS,
            value_parser = clap::value_parser!(u64).range(0..=MAX_WAIT_MS)
        )]
        fault_window_ms: u64,
    },
    /// Ask the daemon to start balancing.
    Arm,
    /// Ask the daemon to stop balancing (safe stop, then disarmed).
    Disarm,
    /// Clear a latched fault (back to disarmed, never straight to balancing).
    Reset,
    /// Check the wiring before the first balance, wheels off the ground: the daemon (only
    /// from disarmed) drives each wheel in turn with limits.bringup_current_a for
    /// limits.bringup_duration_ms and judges from the samples whether it turned the
    /// documented way (x_dot, psi_dot); prints the fix for the driver if not.
    Bringup {
        /// Confirms that both wheels are off the ground and free to turn; without it nothing
        /// is sent.
        #[arg(long)]
        wheels_off_ground: bool,
        /// How long to wait for the wheels to coast to rest before a pulse, ms (1..=3600000).
        #[arg(
            long,
            value_name = "N",
            default_value_t = 10_000,
            value_parser = clap::value_parser!(u64).range(1..=MAX_WAIT_MS)
        )]
        settle_timeout_ms: u64,
    },
}

/// Why a command did not succeed; each variant maps to one exit code of [`EXIT_CODES`].
#[derive(Debug)]
enum CommandRunError {
    /// The command line or a setting is wrong: exit 2.
    Usage(String),
    /// The daemon did not answer or the transport failed: exit 1.
    Unreachable(String),
    /// The daemon's verdict refused the request: exit 3.
    Refused(String),
    /// The daemon took the request, but its verdict is not known: exit 4.
    Unconfirmed(String),
    /// Bring-up found a wheel that did not turn the documented way: exit 5.
    NotAsDocumented(String),
    /// The daemon aborted a bring-up pulse: exit 6.
    Aborted(String),
    /// An accepted setpoint was followed by Fault(Fall) within the fault window: exit 7.
    FellAfter(String),
    /// An accepted setpoint was followed by another fault within the fault window: exit 8.
    FaultedAfter(String),
}

impl CommandRunError {
    fn report(self) -> ExitCode {
        let (message, code) = match self {
            CommandRunError::Usage(m) => (m, 2),
            CommandRunError::Unreachable(m) => (m, 1),
            CommandRunError::Refused(m) => (m, 3),
            CommandRunError::Unconfirmed(m) => (m, 4),
            CommandRunError::NotAsDocumented(m) => (m, 5),
            CommandRunError::Aborted(m) => (m, 6),
            CommandRunError::FellAfter(m) => (m, 7),
            CommandRunError::FaultedAfter(m) => (m, 8),
        };
        let _ = writeln!(io::stderr(), "balancectl: {message}");
        ExitCode::from(code)
    }
}

impl From<ConnectError> for CommandRunError {
    fn from(e: ConnectError) -> Self {
        match e {
            ConnectError::InvalidRobotName(_) | ConnectError::InvalidIpcSettings(_) => {
                CommandRunError::Usage(e.to_string())
            }
            other => CommandRunError::Unreachable(other.to_string()),
        }
    }
}

fn main() -> ExitCode {
    balance_client::install_sigbus_report("balancectl");
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(err) => return clap_failure(err),
    };
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => err.report(),
    }
}

/// Help and version go to stdout with exit 0, and a bare `balancectl` prints the help, as
/// clap does. Any other clap error is squeezed into our one-line format: its first line
/// already names the flag, the value and our parser's reason.
fn clap_failure(err: clap::Error) -> ExitCode {
    CommandRunError::Usage(balance_client::usage::clap_error_line(err, "balancectl")).report()
}

fn run(cli: &Cli) -> Result<(), CommandRunError> {
    if let Command::Bringup {
        wheels_off_ground, ..
    } = cli.command
    {
        bringup::confirm(wheels_off_ground)?;
    }
    let ipc = IpcSettings {
        root_path: cli.ipc_root.clone(),
        prefix: cli.ipc_prefix.clone(),
    };
    // Every command but `list` talks to one robot. `list` must not open a monitor: one for
    // --robot-name would create that robot's telemetry service, and the listing would show it.
    let connect = || Monitor::builder(&cli.robot_name).ipc(ipc.clone()).create();
    let timeout = Duration::from_millis(cli.timeout_ms);
    match &cli.command {
        Command::List { json } => list::list(&ipc, cli.timeout_ms, *json),
        Command::Fleet { args } => Err(run_fleet_tool(args)),
        Command::Status { json } => {
            let mut monitor = connect()?;
            let t = require_telemetry(&mut monitor, cli, timeout)?;
            let rows = status::rows(&cli.robot_name, &t);
            let text = if *json {
                serde_json::to_string_pretty(&status::json(&rows))
                    .map_err(|e| CommandRunError::Unreachable(format!("cannot encode JSON: {e}")))?
            } else {
                status::table(&rows)
            };
            let _ = writeln!(io::stdout(), "{text}");
            Ok(())
        }
        Command::Watch {
            interval_ms,
            count,
            plain,
        } => {
            let mut monitor = connect()?;
            let screen = !*plain && count.is_none() && io::stdout().is_terminal();
            let default_ms = if screen {
                SCREEN_REFRESH_MS
            } else {
                LINE_REFRESH_MS
            };
            let interval = Duration::from_millis(interval_ms.unwrap_or(default_ms));
            watch(&mut monitor, cli, timeout, interval, *count, screen)
        }
        Command::Setpoint {
            x,
            psi,
            theta_d,
            fault_window_ms,
        } => {
            let setpoint = Setpoint::new(*x, *psi, *theta_d);
            let what = format!(
                "x = {}, psi = {}, theta_d = {theta_d} rad",
                describe_trajectory(x, "m"),
                describe_trajectory(psi, "rad"),
            );
            let mut monitor = connect()?;
            let accepted = send(&mut monitor, cli, timeout, &setpoint, "setpoint", &what)?;
            watch_for_fault(
                &mut monitor,
                cli,
                &accepted,
                Duration::from_millis(*fault_window_ms),
            )
        }
        Command::Arm => send_request(&mut connect()?, cli, timeout, Request::Arm),
        Command::Disarm => send_request(&mut connect()?, cli, timeout, Request::Disarm),
        Command::Reset => send_request(&mut connect()?, cli, timeout, Request::ResetFault),
        Command::Bringup {
            settle_timeout_ms, ..
        } => bringup::run(
            &mut connect()?,
            cli,
            timeout,
            Duration::from_millis(*settle_timeout_ms),
        ),
    }
}

/// Replaces this process with `balance-fleet`: its exit code and signals are the command's.
/// Only returns when that fails.
fn run_fleet_tool(args: &[String]) -> CommandRunError {
    use std::os::unix::process::CommandExt as _;
    let beside = std::env::current_exe()
        .ok()
        .map(|exe| exe.with_file_name("balance-fleet"))
        .filter(|path| path.is_file());
    let program = beside.unwrap_or_else(|| PathBuf::from("balance-fleet"));
    let subcommand = match args.first().map(String::as_str) {
        Some("disarm" | "router" | "list") => None,
        _ => Some("list"),
    };
    let err = std::process::Command::new(&program)
        .args(subcommand)
        .args(args)
        .exec();
    CommandRunError::Unreachable(format!(
        "fleet: cannot run {}: {err} (build it with `cargo build --release --bin balance-fleet`; \
         it is part of the workspace)",
        program.display()
    ))
}

fn send_request(
    monitor: &mut Monitor,
    cli: &Cli,
    timeout: Duration,
    request: Request,
) -> Result<(), CommandRunError> {
    let name = match request {
        Request::Arm => "arm",
        Request::Disarm => "disarm",
        Request::ResetFault => "reset",
        Request::BringUpLeft | Request::BringUpRight => "bringup",
        Request::None => "setpoint",
    };
    let what = format!("request {}", snake_case(&format!("{request:?}")));
    send(
        monitor,
        cli,
        timeout,
        &Setpoint::request(request),
        name,
        &what,
    )
    .map(|_| ())
}

/// What `send` saw of an accepted request: the telemetry before it was sent and the one that
/// carried the verdict, and its seq.
struct Accepted {
    before: Telemetry,
    verdict: Telemetry,
    seq: u64,
}

/// After an accepted setpoint, watches telemetry for `window` and fails with exit 7
/// (Fault(Fall)) or 8 (another fault) if the daemon latched a fault in that time: a
/// setpoint whose effect was a fault must not exit 0. A fault already latched before the
/// setpoint was sent is not its effect, and is not watched for.
fn watch_for_fault(
    monitor: &mut Monitor,
    cli: &Cli,
    accepted: &Accepted,
    window: Duration,
) -> Result<(), CommandRunError> {
    let latched = |t: &Telemetry| t.decode_mode() == Ok(Mode::Fault);
    if window.is_zero() || latched(&accepted.before) {
        return Ok(());
    }
    let started = Instant::now();
    let deadline = started + window;
    let mut seen = accepted.verdict;
    loop {
        if latched(&seen) {
            let robot = &cli.robot_name;
            let seq = accepted.seq;
            let fault = code_text(seen.decode_fault());
            let after = started.elapsed().as_millis();
            let text = format!(
                "setpoint: accepted by the daemon of robot {robot} (seq {seq}), but its \
                 telemetry showed mode {} {after} ms after the verdict (fault {fault}; last \
                 transition cause {}); `balancectl reset` clears it",
                mode_text(&seen),
                code_text(seen.decode_transition_cause()),
            );
            return Err(match seen.decode_fault() {
                Ok(FaultCode::Fall) => CommandRunError::FellAfter(text),
                _ => CommandRunError::FaultedAfter(text),
            });
        }
        let now = Instant::now();
        if now >= deadline {
            return Ok(());
        }
        match monitor.wait_telemetry(deadline - now) {
            Ok(Some(t)) => seen = t,
            Ok(None) => {}
            // A signal that did not end the process only cuts this wait short.
            Err(e) if e.is_interrupt() => {}
            Err(e) => return Err(receive_failure(cli, e)),
        }
    }
}

/// Asks the daemon's status first (on this run's own operator channel), sends, then stays
/// until the daemon answers with its verdict and the telemetry of right after it
/// ([`Monitor::wait_verdict`]), and tells the truth about it: exit 0 only for "accepted".
///
/// A request is sent only once the daemon serves the channel, so none is left for a daemon
/// started later; no daemon is exit 1, telling the operator (or a script) that nothing
/// happened instead of printing a false "sent".
///
/// `name` is the command as typed (`arm`, `setpoint`…), `what` the message's content.
fn send(
    monitor: &mut Monitor,
    cli: &Cli,
    timeout: Duration,
    setpoint: &Setpoint,
    name: &str,
    what: &str,
) -> Result<Accepted, CommandRunError> {
    let before = require_telemetry(monitor, cli, timeout)?;
    let robot = &cli.robot_name;
    let seq = monitor.send_setpoint(setpoint).map_err(|e| {
        CommandRunError::Unreachable(format!("cannot send {name} ({what}) to robot {robot}: {e}"))
    })?;
    let sent = format!("sent {name} ({what}) to robot {robot}");
    // From here on `seq` is the daemon's number for the request, as its log shows it.
    let (entry, telemetry) = verdict(monitor, cli, timeout, seq, &sent)?;
    let seq = entry.seq;
    match entry.decode_verdict() {
        Ok(verdict) if verdict.is_accepted() => {
            let _ = writeln!(
                io::stdout(),
                "{name}: accepted by the daemon of robot {robot} (seq {seq}; mode {} -> {}; \
                 {what})",
                mode_text(&before),
                mode_text(&telemetry)
            );
            Ok(Accepted {
                before,
                verdict: telemetry,
                seq,
            })
        }
        Ok(verdict) => Err(CommandRunError::Refused(refusal_text(
            name, robot, seq, verdict, &telemetry,
        ))),
        Err(e) => Err(unknown_verdict(name, robot, seq, e, &telemetry)),
    }
}

/// The daemon's first word on request `seq`: its verdict and the telemetry that carried it.
/// `sent` says what was sent ("sent arm (…) to robot sim"), for the error when no verdict
/// comes within `timeout`.
fn verdict(
    monitor: &mut Monitor,
    cli: &Cli,
    timeout: Duration,
    seq: u64,
    sent: &str,
) -> Result<(VerdictEntry, Telemetry), CommandRunError> {
    let deadline = Instant::now() + timeout;
    let outcome = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match monitor.wait_verdict(seq, left) {
            Ok(outcome) => break outcome,
            // A signal that did not end the process only cuts the wait short.
            Err(e) if e.is_interrupt() => {}
            Err(e) => return Err(receive_failure(cli, e)),
        }
    };
    match outcome {
        VerdictWait::Verdict { entry, telemetry } => Ok((entry, telemetry)),
        VerdictWait::NotTaken => Err(CommandRunError::Unreachable(format!(
            "{sent}, but no verdict came within {} ms: the daemon may have stopped",
            cli.timeout_ms
        ))),
    }
}

/// `arm: the daemon of robot sim answered seq 42 with verdict code 99, which this balancectl
/// does not know …`: a daemon newer than this balancectl.
fn unknown_verdict(
    name: &str,
    robot: &str,
    seq: u64,
    e: UnknownCodeError,
    after: &Telemetry,
) -> CommandRunError {
    CommandRunError::Unconfirmed(format!(
        "{name}: the daemon of robot {robot} answered seq {seq} with verdict code {}, which \
         this balancectl does not know (the daemon is newer); mode now {}: check \
         `balancectl status`",
        e.code,
        mode_text(after)
    ))
}

/// `setpoint refused by the daemon: x leaves … (robot sim, seq 42; mode balancing)`.
fn refusal_text(
    name: &str,
    robot: &str,
    seq: u64,
    verdict: RequestVerdict,
    after: &Telemetry,
) -> String {
    format!(
        "{name} refused by the daemon: {} (robot {robot}, seq {seq}, verdict {}; mode {})",
        verdict.describe(),
        snake_case(&format!("{verdict:?}")),
        mode_text(after)
    )
}

/// The daemon's status, asked on this run's own operator channel (so no number of idle
/// monitors holding the telemetry feed's slots keeps it away); exit 1 if no daemon answers
/// within `timeout`.
fn require_telemetry(
    monitor: &mut Monitor,
    cli: &Cli,
    timeout: Duration,
) -> Result<Telemetry, CommandRunError> {
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match monitor.status(left) {
            Ok(Some(t)) => return Ok(t),
            Ok(None) => {
                return Err(CommandRunError::Unreachable(format!(
                    "no answer from robot {}'s daemon within {} ms: is balanced running with \
                     the same robot name and ipc prefix ({})?",
                    cli.robot_name, cli.timeout_ms, cli.ipc_prefix
                )))
            }
            // A signal that did not end the process only cuts the wait short.
            Err(e) if e.is_interrupt() => {}
            Err(e) => return Err(receive_failure(cli, e)),
        }
    }
}

fn receive_failure(cli: &Cli, e: impl std::fmt::Display) -> CommandRunError {
    CommandRunError::Unreachable(format!(
        "cannot receive telemetry from robot {}: {e}",
        cli.robot_name
    ))
}

/// The newest telemetry of a running `watch`, and when it last changed.
struct TelemetryFeed {
    latest: Telemetry,
    changed: Instant,
}

impl TelemetryFeed {
    fn new(first: Telemetry) -> Self {
        Self {
            latest: first,
            changed: Instant::now(),
        }
    }

    /// Takes the newest message; true when it is a new one.
    fn poll(&mut self, monitor: &mut Monitor, cli: &Cli) -> Result<bool, CommandRunError> {
        let received = monitor
            .latest_telemetry()
            .map_err(|e| receive_failure(cli, e))?;
        let Some(t) = received else {
            return Ok(false);
        };
        // seq restarts with a new daemon run, uptime does not repeat: either change means a
        // new message.
        let new = t.seq != self.latest.seq || t.uptime_ns != self.latest.uptime_ns;
        if new {
            self.changed = Instant::now();
        }
        self.latest = t;
        Ok(new)
    }

    /// How long nothing new has come, once that is longer than `timeout`.
    fn stale_for(&self, timeout: Duration) -> Option<Duration> {
        let silent = self.changed.elapsed();
        (silent > timeout).then_some(silent)
    }
}

fn watch(
    monitor: &mut Monitor,
    cli: &Cli,
    timeout: Duration,
    interval: Duration,
    count: Option<u64>,
    screen: bool,
) -> Result<(), CommandRunError> {
    if let Some(why) = monitor.feed_refusal() {
        eprintln!(
            "balancectl: no telemetry feed ({why}); watching by asking the daemon for its \
             status instead"
        );
    }
    // Ctrl-C only sets a flag, so the loop ends normally and the monitor's iceoryx2 node is
    // removed on drop instead of being left for the next process's dead-node cleanup. (In the
    // terminal view Ctrl-C is a key; SIGTERM and SIGINT from elsewhere still come here.)
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(signal, Arc::clone(&stop)) {
            return Err(CommandRunError::Unreachable(format!(
                "cannot install the handler of signal {signal}: {e}"
            )));
        }
    }
    let mut feed = TelemetryFeed::new(require_telemetry(monitor, cli, timeout)?);
    if screen {
        match watch_view::Screen::start() {
            Ok(screen) => {
                return watch_screen(screen, monitor, cli, timeout, interval, &stop, feed)
            }
            Err(e) => {
                let _ = writeln!(
                    io::stderr(),
                    "balancectl: cannot start the terminal view ({e}); printing one line per \
                     refresh instead (as with --plain)"
                );
            }
        }
    }
    let mut out = io::stdout().lock();
    let tty = out.is_terminal();
    let mut shown = 0u64;
    loop {
        let mut line = watch_line(&feed.latest);
        if let Some(silent) = feed.stale_for(timeout) {
            let _ = write!(
                line,
                "  [stale: no new telemetry for {} ms]",
                silent.as_millis()
            );
        }
        if writeln!(out, "{line}").and_then(|()| out.flush()).is_err() {
            // The reader went away (`balancectl watch | head`): nobody is left to show to.
            return Ok(());
        }
        shown += 1;
        if count.is_some_and(|c| shown >= c) {
            return Ok(());
        }
        let next = Instant::now() + interval;
        while let Some(left) = next.checked_duration_since(Instant::now()) {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            std::thread::sleep(left.min(STOP_CHECK));
        }
        if stop.load(Ordering::Relaxed) {
            // On a terminal the ^C echo sits at the end of the last line; end it cleanly.
            if tty {
                let _ = writeln!(out);
            }
            return Ok(());
        }
        feed.poll(monitor, cli)?;
    }
}

/// The terminal view: redrawn every `interval` and at once on a resize, with every new
/// telemetry message in the history, until q, Ctrl-C or a signal. `screen` is dropped on
/// every way out, which restores the terminal before `main` prints any error.
fn watch_screen(
    mut screen: watch_view::Screen,
    monitor: &mut Monitor,
    cli: &Cli,
    timeout: Duration,
    interval: Duration,
    stop: &AtomicBool,
    mut feed: TelemetryFeed,
) -> Result<(), CommandRunError> {
    let mut history = watch_view::History::default();
    history.push(&feed.latest);
    // The terminal failing under the view is the reader going away, as a closed pipe is for
    // the lines; only now, with the terminal restored, can that be said.
    let ended = |screen: watch_view::Screen, e: io::Error| {
        drop(screen);
        let _ = writeln!(io::stderr(), "balancectl: the terminal view ended: {e}");
        Ok(())
    };
    loop {
        let view = watch_view::WatchView {
            robot: &cli.robot_name,
            history: &history,
            latest: &feed.latest,
            stale_for: feed.stale_for(timeout),
            refresh: interval,
        };
        if let Err(e) = screen.draw(&view) {
            return ended(screen, e);
        }
        let next = Instant::now() + interval;
        while let Some(left) = next.checked_duration_since(Instant::now()) {
            if stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            match screen.input(left.min(STOP_CHECK)) {
                Ok(watch_view::Input::Quit) => return Ok(()),
                Ok(watch_view::Input::Redraw) => break,
                Ok(watch_view::Input::Nothing) => {}
                Err(e) => return ended(screen, e),
            }
            if feed.poll(monitor, cli)? {
                history.push(&feed.latest);
            }
        }
    }
}

fn watch_line(t: &Telemetry) -> String {
    let e2e = t.latency(Stage::EndToEnd);
    format!(
        "up {:>10}  mode {:<18}  cycles {:>10}  end_to_end p50 {:>8} \u{b5}s  p99 {:>8} \u{b5}s  \
         deadline_misses {:>6}  \
         S {:+.3e}  s3 {:+.3e}  theta {:+.3e} rad  x {:+.3} m (x_d {:+.3})  i {:+.2} {:+.2} A",
        uptime_text(t.uptime_ns),
        mode_text(t),
        t.counters.cycles,
        micros(e2e[Telemetry::P50]),
        micros(e2e[Telemetry::P99]),
        t.counters.deadline_misses,
        t.sliding_s,
        t.sliding_s3,
        t.state[Telemetry::STATE_THETA],
        t.state[Telemetry::STATE_X],
        t.reference[Telemetry::REFERENCE_X_D],
        t.command_a[Telemetry::COMMAND_LEFT],
        t.command_a[Telemetry::COMMAND_RIGHT],
    )
}

fn describe_trajectory(w: &TrajectoryWire, unit: &str) -> String {
    match decode_trajectory(w) {
        Ok(Trajectory::Hold { value }) => format!("hold {value} {unit}"),
        Ok(Trajectory::Step {
            initial,
            final_value,
            at_s,
        }) => format!("step {initial} -> {final_value} {unit} at {at_s} s"),
        Ok(Trajectory::Ramp {
            initial,
            rate_per_s,
            start_s,
        }) => {
            format!("ramp from {initial} {unit} at {rate_per_s} {unit}/s starting at {start_s} s")
        }
        Ok(Trajectory::Sine {
            offset,
            amplitude,
            frequency_hz,
            phase_rad,
        }) => format!(
            "sine {offset} + {amplitude} * sin(2 pi {frequency_hz} Hz t + {phase_rad} rad) {unit}"
        ),
        Err(e) => e.to_string(),
    }
}

/// `hold:V | step:INITIAL:FINAL:AT_S | ramp:INITIAL:RATE:START_S |
/// sine:OFFSET:AMP:FREQ_HZ:PHASE`. clap prefixes the error with the flag and the value.
fn parse_trajectory(text: &str) -> Result<TrajectoryWire, String> {
    let mut parts = text.split(':');
    let kind = parts.next().unwrap_or_default();
    let numbers: Vec<&str> = parts.collect();
    let (form, names): (&str, &[&str]) = match kind {
        "hold" => ("hold:V", &["V"]),
        "step" => ("step:INITIAL:FINAL:AT_S", &["INITIAL", "FINAL", "AT_S"]),
        "ramp" => ("ramp:INITIAL:RATE:START_S", &["INITIAL", "RATE", "START_S"]),
        "sine" => (
            "sine:OFFSET:AMP:FREQ_HZ:PHASE",
            &["OFFSET", "AMP", "FREQ_HZ", "PHASE"],
        ),
        _ => {
            return Err(format!(
                "unknown trajectory form; allowed forms: {TRAJECTORY_FORMS}"
            ))
        }
    };
    if numbers.len() != names.len() {
        return Err(format!(
            "{kind} takes {} number(s), {form}, got {}; allowed forms: {TRAJECTORY_FORMS}",
            names.len(),
            numbers.len()
        ));
    }
    let mut p = [0.0; 4];
    for ((slot, name), number) in p.iter_mut().zip(names).zip(&numbers) {
        *slot = parse_finite(number).map_err(|e| format!("{name} of {form}: {e}"))?;
    }
    Ok(match kind {
        "hold" => TrajectoryWire::hold(p[0]),
        "step" => TrajectoryWire::step(p[0], p[1], p[2]),
        "ramp" => TrajectoryWire::ramp(p[0], p[1], p[2]),
        _ => TrajectoryWire::sine(p[0], p[1], p[2], p[3]),
    })
}

/// A finite f64: the daemon rejects non-finite references, so refuse them here, where the
/// operator can still correct the command.
fn parse_finite(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("'{text}' is not finite; give a finite number")),
        Err(_) => Err(format!("'{text}' is not a number")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use balance_client::status_report::{code_name, rt_text};
    use balance_client::{Mode, TransitionCause};

    #[test]
    fn every_trajectory_form_parses_into_its_wire_slots() {
        assert_eq!(parse_trajectory("hold:1.5"), Ok(TrajectoryWire::hold(1.5)));
        assert_eq!(
            parse_trajectory("step:0:-1:2"),
            Ok(TrajectoryWire::step(0.0, -1.0, 2.0))
        );
        assert_eq!(
            parse_trajectory("ramp:1:0.25:0.5"),
            Ok(TrajectoryWire::ramp(1.0, 0.25, 0.5))
        );
        assert_eq!(
            parse_trajectory("sine:0:0.1:0.5:1e-1"),
            Ok(TrajectoryWire::sine(0.0, 0.1, 0.5, 0.1))
        );
    }

    #[test]
    fn malformed_trajectories_say_what_is_allowed() {
        for bad in ["bogus", "", "hold", "hold:1:2", "step:0:1", "sine:1:2:3"] {
            let e = parse_trajectory(bad).unwrap_err();
            assert!(e.contains(TRAJECTORY_FORMS), "{bad}: {e}");
        }
        let e = parse_trajectory("step:0:x:1").unwrap_err();
        assert!(e.contains("FINAL") && e.contains("'x'"), "{e}");
    }

    #[test]
    fn non_finite_numbers_are_rejected() {
        for bad in [
            "hold:inf",
            "hold:NaN",
            "ramp:0:-infinity:0",
            "sine:0:1:1:nan",
        ] {
            assert!(
                parse_trajectory(bad).unwrap_err().contains("not finite"),
                "{bad}"
            );
        }
        assert!(parse_finite("inf").is_err());
        assert_eq!(parse_finite("-0.05"), Ok(-0.05));
    }

    #[test]
    fn names_are_snake_case_of_the_variants() {
        assert_eq!(code_name(Ok(Mode::SafeStop)), "safe_stop");
        assert_eq!(code_name(Ok(TransitionCause::ArmRequest)), "arm_request");
        assert_eq!(code_name(Mode::from_code(42)), "unknown");
        assert_eq!(code_text(Mode::from_code(42)), "unknown code 42");
    }

    #[test]
    fn rt_status_decodes_into_words() {
        let text = rt_text(Telemetry::MLOCK_OK | Telemetry::SCHED_FIFO_OK | 1 << 9);
        assert!(text.contains("ok: mlockall, sched_fifo"), "{text}");
        assert!(
            text.contains("missing: cpu_affinity, cpu_dma_latency"),
            "{text}"
        );
        assert!(text.contains("unknown bits: 0x200"), "{text}");
    }

    #[test]
    fn uptime_is_readable() {
        assert_eq!(uptime_text(1_234_000_000), "1.234s");
        assert_eq!(uptime_text(3_723_456_000_000), "1h02m03.456s");
    }

    #[test]
    fn json_and_table_carry_the_published_values() {
        let mut t = Telemetry {
            counters: balance_client::Counters {
                cycles: 777,
                ..balance_client::Counters::zeroed()
            },
            mode: Mode::Fault.code(),
            fault: FaultCode::Fall.code(),
            sliding_s: f64::NAN,
            ..Telemetry::zeroed()
        };
        t.latency_ns[Stage::Compute.index()][Telemetry::P99_9] = 4_321;
        let v = status::json(&status::rows("r", &t));
        assert_eq!(v["counters"]["cycles"], 777);
        assert_eq!(v["mode"], "fault");
        assert_eq!(v["fault"], "fall");
        assert_eq!(v["latency_ns"]["compute"]["p99.9"], 4_321);
        assert!(v["sliding_s"].is_null());
        // A sample the daemon rejected for a NaN is shown as it came.
        t.state[Telemetry::STATE_THETA] = f64::NAN;
        t.command_a[Telemetry::COMMAND_RIGHT] = -1.5;
        let v = status::json(&status::rows("r", &t));
        assert!(v["state"]["pitch_rad"].is_null());
        assert_eq!(v["state"]["x_m"], 0.0);
        assert_eq!(v["command"]["i_right_a"], -1.5);
        let table = status::table(&status::rows("r", &t));
        assert!(table.contains("4.321"), "{table}");
        assert_eq!(mode_text(&t), "fault (fall)");
    }

    #[test]
    fn table_and_json_name_every_count_and_stage_alike() {
        let t = Telemetry::zeroed();
        let rows = status::rows("r", &t);
        let (table, v) = (status::table(&rows), status::json(&rows));
        let counters = v["counters"].as_object().unwrap();
        for spec in balance_client::Counters::all_specs() {
            assert!(counters.contains_key(spec.name), "JSON lacks {}", spec.name);
            assert!(
                table.lines().any(|l| l.trim_start().starts_with(spec.name)),
                "the table lacks {}:\n{table}",
                spec.name
            );
        }
        assert_eq!(
            counters.len(),
            balance_client::Counters::FIELDS.len() + balance_client::Counters::DERIVED.len()
        );
        let latency = v["latency_ns"].as_object().unwrap();
        assert_eq!(latency.len(), Stage::COUNT);
        for name in Stage::NAMES {
            assert!(latency.contains_key(name), "JSON lacks {name}");
            assert!(
                table.lines().any(|l| l.trim_start().starts_with(name)),
                "the table lacks {name}"
            );
        }
    }
}
