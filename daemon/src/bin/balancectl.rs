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

// `status_json`'s one `json!` object has more keys than the default limit of 128 expansions
// allows (serde_json's documented remedy).
#![recursion_limit = "256"]

use std::fmt::Write as _;
use std::io::{self, IsTerminal as _, Write as _};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use balance_client::rt;
use balance_client::{
    ConnectError, FaultCode, IpcSettings, Mode, Monitor, RejectReason, Request, RequestVerdict,
    Setpoint, Telemetry, Trajectory, TrajectoryWire, UnknownCodeError, VerdictWait,
};
use clap::{Parser, Subcommand};
use serde_json::{json, Map, Value};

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

#[derive(Parser, Debug)]
#[command(
    name = "balancectl",
    version,
    about = "Inspect and command a running balanced daemon",
    arg_required_else_help = true,
    after_help = EXIT_CODES
)]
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
        Command::Status { json } => {
            let mut monitor = connect()?;
            let t = require_telemetry(&mut monitor, cli, timeout)?;
            let text = if *json {
                serde_json::to_string_pretty(&status_json(&cli.robot_name, &t))
                    .map_err(|e| CommandRunError::Unreachable(format!("cannot encode JSON: {e}")))?
            } else {
                status_table(&cli.robot_name, &t)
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
        VerdictWait::NotTaken => Err(CommandRunError::Unreachable(format!(
            "sent {name} ({what}) to robot {robot}, but no verdict came within {} ms: the \
             daemon may have stopped",
            cli.timeout_ms
        ))),
        // From here on `seq` is the daemon's number for the request, as its log shows it.
        VerdictWait::Verdict { entry, telemetry } => {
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
                Err(e) => Err(CommandRunError::Unconfirmed(format!(
                    "{name}: the daemon of robot {robot} answered seq {seq} with verdict code {}, \
                 which this balancectl does not know (the daemon is newer); mode now {}: check \
                 `balancectl status`",
                    e.code,
                    mode_text(&telemetry)
                ))),
            }
        }
    }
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
    let e2e = &t.latency_ns[Telemetry::STAGE_END_TO_END];
    format!(
        "up {:>10}  mode {:<18}  cycles {:>10}  e2e p50 {:>8} \u{b5}s  p99 {:>8} \u{b5}s  misses {:>6}  \
         S {:+.3e}  s3 {:+.3e}  theta {:+.3e} rad  x {:+.3} m (x_d {:+.3})  i {:+.2} {:+.2} A",
        uptime_text(t.uptime_ns),
        mode_text(t),
        t.cycles,
        micros(e2e[Telemetry::P50]),
        micros(e2e[Telemetry::P99]),
        t.deadline_misses,
        t.sliding_s,
        t.sliding_s3,
        t.state[Telemetry::STATE_THETA],
        t.state[Telemetry::STATE_X],
        t.reference[Telemetry::REFERENCE_X_D],
        t.command_a[Telemetry::COMMAND_LEFT],
        t.command_a[Telemetry::COMMAND_RIGHT],
    )
}

fn status_table(robot: &str, t: &Telemetry) -> String {
    let mut s = String::new();
    // Pads by visible width: the combining hat of "Ŵ" and "f̂" is a char that takes no column.
    let row = |s: &mut String, name: &str, value: &dyn std::fmt::Display| {
        let width = name
            .chars()
            .filter(|c| !('\u{300}'..='\u{36f}').contains(c))
            .count();
        let _ = writeln!(
            s,
            "{name}{:pad$}{value}",
            "",
            pad = 24usize.saturating_sub(width)
        );
    };
    row(&mut s, "robot", &robot);
    row(&mut s, "mode", &code_text(t.decode_mode()));
    row(&mut s, "fault", &code_text(t.decode_fault()));
    row(
        &mut s,
        "last transition cause",
        &code_text(t.decode_transition_cause()),
    );
    row(&mut s, "controller", &t.controller().unwrap_or("unknown"));
    row(&mut s, "uptime", &uptime_text(t.uptime_ns));
    row(&mut s, "telemetry seq", &t.seq);
    row(&mut s, "last setpoint taken", &t.last_setpoint_seq);
    row(&mut s, "config hash", &format!("{:#018x}", t.config_hash));

    let _ = writeln!(s, "\nrobot (newest cycle)");
    // Each state beside its reference; a rate beside the reference's rate, which follows it.
    for (name, state, reference, unit) in [
        ("  x", Telemetry::STATE_X, Telemetry::REFERENCE_X_D, "m"),
        (
            "  x_dot",
            Telemetry::STATE_X_DOT,
            Telemetry::REFERENCE_X_D + 1,
            "m/s",
        ),
        (
            "  theta (pitch)",
            Telemetry::STATE_THETA,
            Telemetry::REFERENCE_THETA_D,
            "rad",
        ),
        (
            "  theta_dot",
            Telemetry::STATE_THETA_DOT,
            Telemetry::REFERENCE_THETA_D + 1,
            "rad/s",
        ),
        (
            "  psi (yaw)",
            Telemetry::STATE_PSI,
            Telemetry::REFERENCE_PSI_D,
            "rad",
        ),
        (
            "  psi_dot",
            Telemetry::STATE_PSI_DOT,
            Telemetry::REFERENCE_PSI_D + 1,
            "rad/s",
        ),
    ] {
        let text = format!(
            "{:+.6} {unit}   reference {:+.6} {unit}",
            t.state[state], t.reference[reference]
        );
        row(&mut s, name, &text);
    }
    row(
        &mut s,
        "  i_left",
        &format!("{:+.4} A", t.command_a[Telemetry::COMMAND_LEFT]),
    );
    row(
        &mut s,
        "  i_right",
        &format!("{:+.4} A", t.command_a[Telemetry::COMMAND_RIGHT]),
    );

    let _ = writeln!(s, "\ncounters");
    row(&mut s, "  cycles", &t.cycles);
    row(&mut s, "  commands published", &t.commands_published);
    row(&mut s, "  rejected", &t.rejected);
    for &reason in RejectReason::ALL {
        let name = format!("    {}", snake_case(&format!("{reason:?}")));
        row(&mut s, &name, &t.rejected_for(reason));
    }
    row(&mut s, "  deadline misses", &t.deadline_misses);
    row(&mut s, "  seq gap samples", &t.seq_gap_samples);
    row(&mut s, "  ring drops", &t.ring_drops);
    row(&mut s, "  allocator fallbacks", &t.allocator_fallbacks);
    row(&mut s, "  saturated cycles", &t.saturated_cycles);
    row(&mut s, "  slew limited cycles", &t.slew_limited_cycles);
    row(&mut s, "  weight clamps", &t.weight_clamps);
    row(&mut s, "  setpoint rejections", &t.setpoint_rejections);
    row(&mut s, "  transitions", &t.transitions);
    row(&mut s, "  transitions lost", &t.transitions_lost);
    row(&mut s, "  record write errors", &t.record_write_errors);
    row(&mut s, "  requests received", &t.requests_received);
    row(&mut s, "  requests answered", &t.requests_answered);
    row(&mut s, "  requests unanswered", &t.requests_unanswered);

    let recent: Vec<_> = t.verdicts.iter().filter(|v| v.seq != 0).collect();
    if !recent.is_empty() {
        let _ = writeln!(s, "\nrecent verdicts (newest first)");
        for v in recent {
            let name = format!("  seq {}", v.seq);
            let text = format!(
                "{}: {}",
                code_text(Request::from_code(v.request)),
                code_text(v.decode_verdict())
            );
            row(&mut s, &name, &text);
        }
    }

    let _ = write!(s, "\n{:<24}", "latency (\u{b5}s)");
    for name in Telemetry::PERCENTILE_NAMES {
        let _ = write!(s, "{name:>11}");
    }
    let _ = writeln!(s);
    for (name, stage) in Telemetry::STAGE_NAMES.iter().zip(&t.latency_ns) {
        let _ = write!(s, "  {name:<22}");
        for &ns in stage {
            let _ = write!(s, "{:>11}", micros(ns));
        }
        let _ = writeln!(s);
    }

    let _ = writeln!(s, "\ncontroller diagnostics");
    row(&mut s, "  S", &format!("{:+.6e}", t.sliding_s));
    row(&mut s, "  s3", &format!("{:+.6e}", t.sliding_s3));
    row(
        &mut s,
        "  \u{2016}W\u{302}\u{2016}",
        &triple(&t.weight_norms),
    );
    row(&mut s, "  f\u{302}", &triple(&t.f_hat));
    row(&mut s, "  f nominal", &triple(&t.f_nominal));

    let _ = writeln!(s, "\nreal time");
    row(&mut s, "  rt status", &rt_text(t.rt_status));
    row(
        &mut s,
        "  spin duty",
        &format!("{:.1} %", t.spin_duty * 100.0),
    );
    // Only a hybrid daemon sends a cap; the other strategies spin all or nothing by design.
    if t.hybrid_max_spin_duty > 0.0 {
        row(
            &mut s,
            "  hybrid spin duty",
            &format!(
                "{:.1} % of the last second (cap {:.1} %)",
                t.hybrid_spin_duty * 100.0,
                t.hybrid_max_spin_duty * 100.0
            ),
        );
        row(&mut s, "  hybrid fallbacks", &t.hybrid_fallbacks);
    }
    // The rows end in '\n'; the caller's writeln adds the last one.
    s.truncate(s.trim_end().len());
    s
}

/// The JSON form of a snapshot. Enumerations appear as a snake_case name plus the raw code
/// (so an unknown code is still visible), latencies in integer ns exactly as sent, and the
/// config hash as a hex string because a u64 does not fit a JSON number losslessly.
fn status_json(robot: &str, t: &Telemetry) -> Value {
    let mut latency = Map::new();
    for (name, stage) in Telemetry::STAGE_NAMES.iter().zip(&t.latency_ns) {
        let percentiles: Map<String, Value> = Telemetry::PERCENTILE_NAMES
            .iter()
            .zip(stage)
            .map(|(p, &ns)| ((*p).to_owned(), json!(ns)))
            .collect();
        latency.insert((*name).to_owned(), Value::Object(percentiles));
    }
    let by_reason: Map<String, Value> = RejectReason::ALL
        .iter()
        .map(|&r| (snake_case(&format!("{r:?}")), json!(t.rejected_for(r))))
        .collect();
    // Newest first, unused entries left out; names plus raw codes, as for the modes.
    let verdicts: Vec<Value> = t
        .verdicts
        .iter()
        .filter(|v| v.seq != 0)
        .map(|v| {
            json!({
                "seq": v.seq,
                "request": code_name(Request::from_code(v.request)),
                "request_code": v.request,
                "verdict": code_name(v.decode_verdict()),
                "verdict_code": v.verdict,
                "accepted": v.decode_verdict().is_ok_and(RequestVerdict::is_accepted),
            })
        })
        .collect();
    let state: Map<String, Value> = Telemetry::STATE_NAMES
        .iter()
        .zip(t.state)
        .map(|(name, v)| ((*name).to_owned(), json!(v)))
        .collect();
    let reference = json!({
        "x_m": t.reference[Telemetry::REFERENCE_X_D],
        "yaw_rad": t.reference[Telemetry::REFERENCE_PSI_D],
    });
    let command = json!({
        "i_left_a": t.command_a[Telemetry::COMMAND_LEFT],
        "i_right_a": t.command_a[Telemetry::COMMAND_RIGHT],
    });
    let mut rt = Map::new();
    rt.insert("bits".to_owned(), json!(t.rt_status));
    // One key per row of the step table, so a new step is reported without a change here.
    for step in &rt::STEPS {
        rt.insert(
            step.name.to_owned(),
            json!(t.rt_status & step.status_bit != 0),
        );
    }
    rt.insert(
        "unknown_bits".to_owned(),
        json!(t.rt_status & !rt::KNOWN_STATUS_BITS),
    );
    json!({
        "robot": robot,
        "seq": t.seq,
        "uptime_ns": t.uptime_ns,
        "last_setpoint_seq": t.last_setpoint_seq,
        "mode": code_name(t.decode_mode()),
        "mode_code": t.mode,
        "fault": code_name(t.decode_fault()),
        "fault_code": t.fault,
        "last_transition_cause": code_name(t.decode_transition_cause()),
        "last_transition_cause_code": t.last_transition_cause,
        "controller": t.controller().unwrap_or("unknown"),
        "config_hash": format!("{:#018x}", t.config_hash),
        "cycles": t.cycles,
        "commands_published": t.commands_published,
        "rejected": t.rejected,
        "rejected_by_reason": by_reason,
        "deadline_misses": t.deadline_misses,
        "seq_gap_samples": t.seq_gap_samples,
        "ring_drops": t.ring_drops,
        "allocator_fallbacks": t.allocator_fallbacks,
        "saturated_cycles": t.saturated_cycles,
        "slew_limited_cycles": t.slew_limited_cycles,
        "weight_clamps": t.weight_clamps,
        "setpoint_rejections": t.setpoint_rejections,
        "transitions": t.transitions,
        "transitions_lost": t.transitions_lost,
        "record_write_errors": t.record_write_errors,
        "requests_received": t.requests_received,
        "requests_answered": t.requests_answered,
        "requests_unanswered": t.requests_unanswered,
        "verdicts": verdicts,
        "latency_ns": latency,
        // serde_json writes a non-finite float as null rather than failing.
        "sliding_s": t.sliding_s,
        "sliding_s3": t.sliding_s3,
        "weight_norms": t.weight_norms,
        "f_hat": t.f_hat,
        "f_nominal": t.f_nominal,
        "rt_status": rt,
        "spin_duty_fraction": t.spin_duty,
        "hybrid_spin_duty_fraction": t.hybrid_spin_duty,
        "hybrid_max_spin_duty_fraction": t.hybrid_max_spin_duty,
        "hybrid_fallbacks": t.hybrid_fallbacks,
        "state": state,
        "reference": reference,
        "command": command,
    })
}

/// The `rt_status` word as the names of the steps that succeeded and of those that did not.
fn rt_text(bits: u32) -> String {
    let (ok, missing): (Vec<_>, Vec<_>) = rt::STEPS
        .iter()
        .partition(|step| bits & step.status_bit != 0);
    let names = |v: &[&rt::StepSpec]| {
        if v.is_empty() {
            "none".to_owned()
        } else {
            v.iter()
                .map(|step| step.name)
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    let mut text = format!(
        "{bits:#04x}  ok: {}  missing: {}",
        names(&ok),
        names(&missing)
    );
    let unknown = bits & !rt::KNOWN_STATUS_BITS;
    if unknown != 0 {
        let _ = write!(text, "  unknown bits: {unknown:#x}");
    }
    text
}

/// "balancing", or "fault (fall)" when a fault is latched, for one-line summaries.
fn mode_text(t: &Telemetry) -> String {
    let mode = code_text(t.decode_mode());
    match t.decode_fault() {
        Ok(FaultCode::None) => mode,
        fault => format!("{mode} ({})", code_text(fault)),
    }
}

/// The wire enums derive `Debug` with their variant names; snake_case of that is the name
/// the daemon's config and logs use ("safe_stop", "arm_request", "ahsmc").
fn code_name<E: std::fmt::Debug>(decoded: Result<E, UnknownCodeError>) -> String {
    match decoded {
        Ok(v) => snake_case(&format!("{v:?}")),
        Err(_) => "unknown".to_owned(),
    }
}

fn code_text<E: std::fmt::Debug>(decoded: Result<E, UnknownCodeError>) -> String {
    match decoded {
        Ok(v) => snake_case(&format!("{v:?}")),
        Err(e) => format!("unknown code {}", e.code),
    }
}

fn snake_case(camel: &str) -> String {
    let mut out = String::with_capacity(camel.len() + 4);
    for (i, c) in camel.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

fn micros(ns: u64) -> String {
    format!("{:.3}", ns as f64 / 1_000.0)
}

fn triple(v: &[f64; 3]) -> String {
    format!("[{:+.4e}, {:+.4e}, {:+.4e}]", v[0], v[1], v[2])
}

fn uptime_text(ns: u64) -> String {
    let ms = ns / 1_000_000;
    let (h, m, s, frac) = (
        ms / 3_600_000,
        ms / 60_000 % 60,
        ms / 1_000 % 60,
        ms % 1_000,
    );
    if h > 0 {
        format!("{h}h{m:02}m{s:02}.{frac:03}s")
    } else if m > 0 {
        format!("{m}m{s:02}.{frac:03}s")
    } else {
        format!("{s}.{frac:03}s")
    }
}

fn describe_trajectory(w: &TrajectoryWire, unit: &str) -> String {
    match w.decode() {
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
            cycles: 777,
            mode: Mode::Fault.code(),
            fault: FaultCode::Fall.code(),
            sliding_s: f64::NAN,
            ..Telemetry::zeroed()
        };
        t.latency_ns[Telemetry::STAGE_COMPUTE][Telemetry::P99_9] = 4_321;
        let v = status_json("r", &t);
        assert_eq!(v["cycles"], 777);
        assert_eq!(v["mode"], "fault");
        assert_eq!(v["fault"], "fall");
        assert_eq!(v["latency_ns"]["compute"]["p99.9"], 4_321);
        assert!(v["sliding_s"].is_null());
        // A sample the daemon rejected for a NaN is shown as it came.
        t.state[Telemetry::STATE_THETA] = f64::NAN;
        t.command_a[Telemetry::COMMAND_RIGHT] = -1.5;
        let v = status_json("r", &t);
        assert!(v["state"]["pitch_rad"].is_null());
        assert_eq!(v["state"]["x_m"], 0.0);
        assert_eq!(v["command"]["i_right_a"], -1.5);
        let table = status_table("r", &t);
        assert!(table.contains("4.321"), "{table}");
        assert_eq!(mode_text(&t), "fault (fall)");
    }
}
