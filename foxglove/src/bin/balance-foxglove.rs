//! `balance-foxglove`: the live view. Reads every cycle from a robot's `trace` service and
//! serves it over the Foxglove WebSocket protocol (the Foxglove SDK's server), on the same
//! topics as a `--record FILE.mcap` recording, so a layout made on a recording works live.
//!
//! It runs beside the daemon as its own process at normal priority: a slow viewer, a slow
//! network or a crash here costs the live view, never a control cycle (the trace service
//! overflows into this process's queue; the daemon never waits for it).
//!
//! A bridge started with a robot name, prefix or root no daemon uses would serve an empty view
//! and say nothing. So when no trace batch has come a second after it subscribed, it prints
//! one line naming robot, prefix and root, why (no daemon, or a daemon with no driver: the
//! daemon traces one cycle per sample) and the `balancectl list` command that shows what runs
//! there; it keeps serving, since the daemon may start later, and says once when the trace
//! does start.
//!
//! With `--zenoh ENDPOINT` it shows the fleet instead: it reads no iceoryx2, connects to the
//! fleet's zenoh (the desk's router, or a robot's bridge) and serves every robot whose bridge
//! publishes there, under `/<robot>/…` and on the combined `/fleet/…` topics whose messages
//! carry the robot's name ([`balance_foxglove::fleet_view`]).

use std::net::SocketAddr;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use balance_client::discovery::{list_robots, no_trace, ANSWER_WINDOW};
use balance_client::usage::{clap_error_line, IpcArgs};
use balance_client::{DaemonNode, IpcSettings, TraceBatch, TracePublisher, TraceSubscriber};
use balance_foxglove::{topics, Topics, WallClock};
use clap::Parser;
use foxglove::{Context, WebSocketServer, WebSocketServerHandle};

/// Serve a robot's every control cycle live to Foxglove over WebSocket, or with --zenoh
/// every robot of the fleet
#[derive(Parser, Debug)]
#[command(name = "balance-foxglove", version)]
struct Args {
    /// Robot whose daemon to show (the daemon's `robot_name`).
    #[arg(long, value_name = "NAME", default_value = "sim")]
    robot_name: String,
    #[command(flatten)]
    ipc: IpcArgs,
    /// Where the WebSocket server listens. Loopback by default: the protocol has no
    /// authentication, so reach it from another machine through an SSH tunnel
    /// (`ssh -L 8765:127.0.0.1:8765 robot`), not by binding a public address. Port 0 picks a
    /// free port (printed at start).
    #[arg(long, value_name = "ADDR:PORT", default_value = "127.0.0.1:8765")]
    listen: SocketAddr,
    /// Serve the fleet instead of one robot: connect to this zenoh endpoint (the desk's
    /// router, e.g. `tcp/192.0.2.10:7447`, or a robot's bridge) and serve every robot seen
    /// there under `/<robot>/…` and on `/fleet/…`. Reads no iceoryx2. Repeatable (a client
    /// takes the first that answers).
    #[arg(
        long,
        value_name = "ENDPOINT",
        conflicts_with_all = ["robot_name", "ipc_prefix", "ipc_root"]
    )]
    zenoh: Vec<String>,
    /// A zenoh json5 config file for the fleet view (TLS, a router list, …); `--zenoh`
    /// endpoints replace its own. Alone, it also selects the fleet view.
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with_all = ["robot_name", "ipc_prefix", "ipc_root"]
    )]
    zenoh_config: Option<std::path::PathBuf>,
}

impl Args {
    /// `--zenoh` or `--zenoh-config`: the fleet view.
    fn fleet(&self) -> bool {
        !self.zenoh.is_empty() || self.zenoh_config.is_some()
    }
}

/// Messages the server queues per client before it drops the oldest: 4 s of all five
/// per-cycle topics at 1 kHz, so a viewer that stalls for a moment still sees every cycle.
const CLIENT_BACKLOG: usize = 20_000;

fn main() -> ExitCode {
    let args = match Args::try_parse() {
        Ok(args) => args,
        Err(e) => {
            eprintln!(
                "balance-foxglove: {}",
                clap_error_line(e, "balance-foxglove")
            );
            return ExitCode::from(2);
        }
    };
    let served = if args.fleet() {
        run_fleet(&args)
    } else {
        run(&args)
    };
    match served {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("balance-foxglove: {message}");
            ExitCode::FAILURE
        }
    }
}

/// The WebSocket server at `--listen`, serving `context`'s channels.
fn serve(
    args: &Args,
    name: String,
    context: &Arc<Context>,
) -> Result<WebSocketServerHandle, String> {
    WebSocketServer::new()
        .name(name)
        .bind(args.listen.ip().to_string(), args.listen.port())
        .message_backlog_size(CLIENT_BACKLOG)
        .context(context)
        .start_blocking()
        .map_err(|e| format!("--listen {}: cannot serve: {e}", args.listen))
}

/// A flag SIGINT and SIGTERM set.
fn stop_flag() -> Result<Arc<AtomicBool>, String> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .map_err(|e| format!("cannot handle signal {signal}: {e}"))?;
    }
    Ok(stop)
}

/// The fleet view: zenoh in, one WebSocket server out, until a signal.
#[cfg(feature = "zenoh")]
fn run_fleet(args: &Args) -> Result<(), String> {
    use balance_foxglove::fleet_session::{self, Role, SessionArgs};
    use balance_foxglove::fleet_view::FleetWatch;
    use balance_foxglove::topics::{FleetTopics, ROBOT_TOPICS};
    use zenoh::Wait;

    zenoh::init_log_from_env_or("error");
    let stop = stop_flag()?;
    let session_args = SessionArgs {
        connect: args.zenoh.clone(),
        listen: Vec::new(),
        zenoh_config: args.zenoh_config.clone(),
    };
    let config = fleet_session::config(&session_args, Role::Desk)?;
    let connect = fleet_session::endpoints(&config, "connect/endpoints");
    let session = zenoh::open(config).wait().map_err(|e| {
        format!(
            "cannot open the zenoh session (connect {connect:?}): {e} (does the desk's \
             router or a robot's bridge listen there?)"
        )
    })?;
    let topics = Arc::new(FleetTopics::new());
    let server = serve(args, "balanced fleet".into(), topics.context())?;
    eprintln!(
        "balance-foxglove: the fleet on zenoh {} on ws://{}:{} (topics /<robot>{{{}}} for each \
         robot, and {} with every robot's name in `robot`; times are each robot's stamps on \
         this desk's clock, offset by the fastest arrival)",
        connect.join(" "),
        args.listen.ip(),
        server.port(),
        ROBOT_TOPICS.join(","),
        FleetTopics::combined_topics().join(" "),
    );
    let watch = FleetWatch::start(&session, Arc::clone(&topics))?;
    let watching = Instant::now();
    let mut warned = false;
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(100));
        for note in watch.take_notes() {
            eprintln!("balance-foxglove: {note}");
        }
        // The liveliness history answers within the window: no token by then is no bridge.
        if !warned && watching.elapsed() >= ANSWER_WINDOW && watch.counts().is_empty() {
            warned = true;
            eprintln!(
                "balance-foxglove: no robot's bridge answered on zenoh {} within {:.0} s (no \
                 balance-zenoh publishes there, or its access control refuses this desk); \
                 serving, and a robot appears when its bridge does",
                connect.join(" "),
                ANSWER_WINDOW.as_secs_f64()
            );
        }
    }
    let counts = watch.counts();
    drop(watch);
    server.stop().wait_blocking();
    if let Err(e) = session.close().wait() {
        eprintln!("balance-foxglove: closing the zenoh session: {e}");
    }
    if counts.is_empty() {
        eprintln!("balance-foxglove: no robot was seen");
    }
    for (robot, c) in counts {
        eprintln!(
            "balance-foxglove: robot {robot:?}: {} cycles, {} transitions, {} status objects; \
             {} undecodable, {} without a stamp; bridge alive {} times, gone {} times",
            c.state, c.transitions, c.telemetry, c.undecodable, c.unstamped, c.alive, c.gone
        );
    }
    Ok(())
}

#[cfg(not(feature = "zenoh"))]
fn run_fleet(_: &Args) -> Result<(), String> {
    Err("--zenoh: this balance-foxglove was built without the `zenoh` feature".to_owned())
}

fn run(args: &Args) -> Result<(), String> {
    let stop = stop_flag()?;
    let ipc = args.ipc.settings();
    let mut trace: TraceSubscriber = TracePublisher::builder(&args.robot_name)
        .ipc(ipc.clone())
        .subscriber()
        .map_err(|e| e.to_string())?;
    let subscribed = Instant::now();
    let topics = Topics::new("balanced");
    let server = serve(
        args,
        format!("balanced {}", args.robot_name),
        topics.context(),
    )?;
    eprintln!(
        "balance-foxglove: robot {} on ws://{}:{} (topics {})",
        args.robot_name,
        args.listen.ip(),
        server.port(),
        topics::ALL.join(" ")
    );
    let clock = WallClock::now();
    let mut forwarded = Forwarded::default();
    let mut silence = Silence::Waiting;
    while !stop.load(Ordering::Relaxed) {
        // A signal interrupts the wait; the loop then sees the flag.
        let _ = trace.wait(Duration::from_millis(100));
        trace
            .receive(|batch| forwarded.forward(&topics, &clock, batch))
            .map_err(|e| format!("trace receive failed: {e}"))?;
        let (next, say) = silence.next(trace.received_batches() > 0, subscribed.elapsed());
        silence = next;
        match say {
            Say::Nothing => {}
            Say::NoTrace => eprintln!(
                "balance-foxglove: {}",
                no_trace(&args.robot_name, &ipc, daemon_of(&args.robot_name, &ipc))
            ),
            Say::Started => eprintln!(
                "balance-foxglove: the trace of robot {:?} started {:.1} s after subscribing; \
                 serving it",
                args.robot_name,
                subscribed.elapsed().as_secs_f64()
            ),
        }
    }
    server.stop().wait_blocking();
    eprintln!(
        "balance-foxglove: forwarded {} cycles and {} transitions in {} batches; missed {} \
         batches; the daemon's ring dropped {} cycles",
        forwarded.cycles,
        forwarded.transitions,
        trace.received_batches(),
        trace.missed_batches(),
        forwarded.ring_drops_total
    );
    Ok(())
}

/// Whether the bridge has said that no trace came.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Silence {
    /// Nothing received yet, within [`ANSWER_WINDOW`] of subscribing: quiet.
    Waiting,
    /// Nothing received for [`ANSWER_WINDOW`]: warned once, waiting on.
    Warned,
    /// The trace came: nothing more to say.
    Flowing,
}

/// What to print on a step of [`Silence`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Say {
    Nothing,
    /// The one warning: no trace within the window.
    NoTrace,
    /// The trace started after that warning.
    Started,
}

impl Silence {
    /// The state after a wait, `received` saying whether any batch has come so far and
    /// `elapsed` the time since subscribing, and what to print. Warns at most once, and says
    /// the trace started only after a warning.
    fn next(self, received: bool, elapsed: Duration) -> (Silence, Say) {
        match (self, received) {
            (Silence::Waiting, true) => (Silence::Flowing, Say::Nothing),
            (Silence::Waiting, false) if elapsed >= ANSWER_WINDOW => {
                (Silence::Warned, Say::NoTrace)
            }
            (Silence::Warned, true) => (Silence::Flowing, Say::Started),
            (state, _) => (state, Say::Nothing),
        }
    }
}

/// What iceoryx2 knows of `robot`'s daemon under `ipc`: `None` when no daemon ever made its
/// telemetry service there (or iceoryx2's files cannot be read, which the warning then
/// treats alike: no daemon found).
fn daemon_of(robot: &str, ipc: &IpcSettings) -> Option<DaemonNode> {
    list_robots(ipc)
        .ok()?
        .into_iter()
        .find(|r| r.robot == robot)
        .map(|r| r.daemon)
}

/// What the bridge has passed on.
#[derive(Default)]
struct Forwarded {
    cycles: u64,
    transitions: u64,
    ring_drops_total: u64,
}

impl Forwarded {
    fn forward(&mut self, topics: &Topics, clock: &WallClock, batch: &TraceBatch) {
        for record in batch.records() {
            topics.log_cycle(record, clock.unix_ns(record.time_ns()));
        }
        for transition in batch.transitions() {
            topics.log_transition(transition, clock.unix_ns(transition.at_ns));
        }
        self.cycles += batch.records().len() as u64;
        self.transitions += batch.transitions().len() as u64;
        self.ring_drops_total = batch.ring_drops_total;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BEFORE: Duration = Duration::from_millis(500);
    const AFTER: Duration = Duration::from_millis(1500);

    #[test]
    fn a_trace_within_the_window_says_nothing() {
        assert_eq!(
            Silence::Waiting.next(false, BEFORE),
            (Silence::Waiting, Say::Nothing)
        );
        assert_eq!(
            Silence::Waiting.next(true, BEFORE),
            (Silence::Flowing, Say::Nothing)
        );
        assert_eq!(
            Silence::Flowing.next(true, AFTER),
            (Silence::Flowing, Say::Nothing)
        );
    }

    #[test]
    fn silence_past_the_window_warns_once_then_says_the_start_once() {
        let (state, say) = Silence::Waiting.next(false, AFTER);
        assert_eq!((state, say), (Silence::Warned, Say::NoTrace));
        assert_eq!(
            state.next(false, AFTER * 2),
            (Silence::Warned, Say::Nothing)
        );
        let (state, say) = state.next(true, AFTER * 3);
        assert_eq!((state, say), (Silence::Flowing, Say::Started));
        assert_eq!(
            state.next(true, AFTER * 4),
            (Silence::Flowing, Say::Nothing)
        );
    }
}
