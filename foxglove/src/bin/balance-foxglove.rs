//! `balance-foxglove`: the live view. Reads every cycle from a robot's `trace` service and
//! serves it over the Foxglove WebSocket protocol (the Foxglove SDK's server), on the same
//! topics as a `--record FILE.mcap` recording, so a layout made on a recording works live.
//!
//! It runs beside the daemon as its own process at normal priority: a slow viewer, a slow
//! network or a crash here costs the live view, never a control cycle (the trace service
//! overflows into this process's queue; the daemon never waits for it).

use std::net::SocketAddr;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use balance_client::usage::{clap_error_line, IpcArgs};
use balance_client::{TraceBatch, TracePublisher, TraceSubscriber};
use balance_foxglove::{topics, Topics, WallClock};
use clap::Parser;
use foxglove::WebSocketServer;

#[derive(Parser, Debug)]
#[command(
    name = "balance-foxglove",
    version,
    about = "Serve a robot's every control cycle live to Foxglove over WebSocket"
)]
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
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("balance-foxglove: {message}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: &Args) -> Result<(), String> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .map_err(|e| format!("cannot handle signal {signal}: {e}"))?;
    }
    let mut trace: TraceSubscriber = TracePublisher::builder(&args.robot_name)
        .ipc(args.ipc.settings())
        .subscriber()
        .map_err(|e| e.to_string())?;
    let topics = Topics::new("balanced");
    let server = WebSocketServer::new()
        .name(format!("balanced {}", args.robot_name))
        .bind(args.listen.ip().to_string(), args.listen.port())
        .message_backlog_size(CLIENT_BACKLOG)
        .context(topics.context())
        .start_blocking()
        .map_err(|e| format!("--listen {}: cannot serve: {e}", args.listen))?;
    eprintln!(
        "balance-foxglove: robot {} on ws://{}:{} (topics {})",
        args.robot_name,
        args.listen.ip(),
        server.port(),
        topics::ALL.join(" ")
    );
    let clock = WallClock::now();
    let mut forwarded = Forwarded::default();
    while !stop.load(Ordering::Relaxed) {
        // A signal interrupts the wait; the loop then sees the flag.
        let _ = trace.wait(Duration::from_millis(100));
        trace
            .receive(|batch| forwarded.forward(&topics, &clock, batch))
            .map_err(|e| format!("trace receive failed: {e}"))?;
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
