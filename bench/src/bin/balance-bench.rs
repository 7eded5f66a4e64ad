//! `balance-bench`: the latency suite (`balance-bench latency`), and the hidden helpers it
//! starts as separate processes (`pong`, the control side of a transport floor; `hog`, CPU
//! load when stress-ng is missing).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use balance_bench::pingpong::{pong, Rendezvous, Transport};
use balance_bench::results::Options;
use balance_bench::simulator::{self, SimOptions};
use balance_bench::suite;
use balance_client::IpcSettings;
use clap::{Parser, Subcommand};

/// Latency benchmarks of balanced
#[derive(Parser, Debug)]
#[command(name = "balance-bench", version)]
struct Args {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Floors, the product per wait strategy, ratios, scaling and goals, in one run:
    /// DIR/report.md, DIR/latency.png and one interval log per row.
    Latency(LatencyArgs),
    /// The offline simulator at its limit: steps/s of one core against the cost floor, settled
    /// against transient, the fast plant mode's error, 20×20 sweep grids; Markdown on stdout.
    Simulator(SimulatorArgs),
    /// The control side of a transport floor (started by `latency`).
    #[command(hide = true)]
    Pong(PongArgs),
    /// A busy loop for `seconds` (load when stress-ng is missing).
    #[command(hide = true)]
    Hog {
        #[arg(long)]
        seconds: f64,
    },
}

#[derive(clap::Args, Debug)]
struct LatencyArgs {
    /// A few seconds per row and a reduced scaling section (for CI).
    #[arg(long)]
    quick: bool,
    /// Control rate, Hz (10..=20000, a whole number of ns per period).
    #[arg(long, default_value_t = 1000)]
    rate: u32,
    /// Seconds per floor and product row (default 30, or 3 with --quick).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Control-side CPU A (daemon, pong, timer) and plant-side CPU B (plant, ping).
    /// Default: the last CPU and CPU 0.
    #[arg(long, value_name = "A,B")]
    cpus: Option<String>,
    /// SCHED_FIFO priority of the control side (the daemon's rt.priority).
    #[arg(long, default_value_t = 80)]
    priority: u8,
    /// SCHED_FIFO priority of the plant side (balance-plant, ping), standing in for a
    /// real-time motor driver; 0 runs it SCHED_OTHER. Default: --priority minus 10.
    #[arg(long, value_name = "P")]
    plant_priority: Option<u8>,
    /// CPU hogs (stress-ng, else a busy loop) on every CPU but A for the whole suite.
    #[arg(long)]
    load: bool,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "bench-out")]
    out: PathBuf,
    /// Use the balanced and balance-plant binaries as they are instead of building them.
    #[arg(long)]
    no_build: bool,
}

#[derive(clap::Args, Debug)]
struct SimulatorArgs {
    /// Runs per figure; the median is reported.
    #[arg(long, default_value_t = 7)]
    repeats: usize,
    /// Skip the 20×20 grids (the longest part).
    #[arg(long)]
    no_grid: bool,
    /// Length of the settled run, s.
    #[arg(long, default_value_t = 120.0)]
    settled_s: f64,
    /// Also write the report here.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
struct PongArgs {
    #[arg(long, value_enum)]
    transport: Transport,
    #[arg(long)]
    prefix: String,
    #[arg(long)]
    robot: String,
    #[arg(long)]
    socket_dir: PathBuf,
    #[arg(long)]
    cpu: Option<usize>,
    #[arg(long)]
    priority: u8,
    /// Hard bound on the pong's life, s.
    #[arg(long)]
    seconds: f64,
}

fn parse_cpus(text: Option<&str>) -> Result<(Option<usize>, Option<usize>), String> {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let Some(text) = text else {
        return Ok((Some(cpus - 1), Some(0)));
    };
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let parse = |s: &str| -> Result<usize, String> {
        let cpu: usize = s
            .parse()
            .map_err(|_| format!("--cpus {text}: {s:?} is not a CPU number"))?;
        if cpu >= cpus {
            return Err(format!(
                "--cpus {text}: CPU {cpu} does not exist (0..{cpus})"
            ));
        }
        Ok(cpu)
    };
    match parts.as_slice() {
        [a, b] => Ok((Some(parse(a)?), Some(parse(b)?))),
        _ => Err(format!(
            "--cpus {text}: expected A,B (control side, plant side)"
        )),
    }
}

impl LatencyArgs {
    /// The suite's options, or why the arguments are refused: checked before anything is
    /// built or started, so that a typo does not cost a build.
    fn options(self) -> Result<Options, String> {
        let LatencyArgs {
            quick,
            rate,
            duration,
            cpus,
            priority,
            plant_priority,
            load,
            out,
            no_build,
        } = self;
        if !(10..=20_000).contains(&rate) || 1_000_000_000 % rate != 0 {
            return Err(format!(
                "--rate {rate}: allowed 10..=20000 Hz with a whole number of ns per period"
            ));
        }
        if !(1..=99).contains(&priority) {
            return Err(format!("--priority {priority}: allowed 1..=99"));
        }
        let seconds = duration.unwrap_or(if quick { 3.0 } else { 30.0 });
        if !(seconds.is_finite() && (0.5..=3600.0).contains(&seconds)) {
            return Err(format!("--duration {seconds}: allowed 0.5..=3600 s"));
        }
        let plant_priority = match plant_priority {
            Some(0) => None,
            Some(p) if p <= 99 => Some(p),
            Some(p) => return Err(format!("--plant-priority {p}: allowed 0..=99")),
            None => Some(priority.saturating_sub(10).max(1)),
        };
        let (control_cpu, plant_cpu) = parse_cpus(cpus.as_deref())?;
        Ok(Options {
            quick,
            rate_hz: rate,
            duration: Duration::from_secs_f64(seconds),
            control_cpu,
            plant_cpu,
            priority,
            plant_priority,
            load,
            out,
            build: !no_build,
            command_line: std::env::args().collect::<Vec<_>>().join(" "),
        })
    }
}

fn latency(args: LatencyArgs) -> Result<(), String> {
    let report = suite::run(args.options()?)?;
    println!("{}", std::fs::read_to_string(&report).unwrap_or_default());
    println!("balance-bench: report {}", report.display());
    Ok(())
}

fn simulator(args: SimulatorArgs) -> Result<(), String> {
    let SimulatorArgs {
        repeats,
        no_grid,
        settled_s,
        out,
    } = args;
    if !(settled_s.is_finite() && (12.0..=600.0).contains(&settled_s)) {
        return Err(format!("--settled-s {settled_s}: allowed 12..=600 s"));
    }
    let config = balance_plant::paths::resolve_config_path(None, "config");
    let report = simulator::run(&SimOptions {
        repeats,
        grid: !no_grid,
        settled_s,
        config,
    })?;
    println!("{report}");
    if let Some(out) = out {
        std::fs::write(&out, &report)
            .map_err(|e| format!("{}: cannot write: {e}", out.display()))?;
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    let result = match args.command {
        Cmd::Latency(args) => latency(args),
        Cmd::Pong(args) => pong(
            args.transport,
            &Rendezvous {
                ipc: IpcSettings::with_prefix(args.prefix),
                robot: args.robot,
                socket_dir: args.socket_dir,
            },
            args.cpu,
            args.priority,
            args.seconds,
        ),
        Cmd::Simulator(args) => simulator(args),
        Cmd::Hog { seconds } => {
            suite::hog(seconds);
            Ok(())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("balance-bench: {message}");
            ExitCode::from(2)
        }
    }
}
