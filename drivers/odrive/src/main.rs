//! `balance-odrive`: the motor driver of a real robot. See the crate docs and README.md
//! ("Running on a real robot").

use balance_client::discovery::{no_daemon_answered, ANSWER_WINDOW};
use balance_client::rt::{setup_realtime, RtSettings};
use balance_client::usage::clap_error_line;
use balance_client::{Driver, IpcSettings};
use balance_odrive::config::DriverConfig;
use balance_odrive::run::{run, RunEnd, RunOptions};
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// The loop thread's allocations come from a preallocated pool (iceoryx2 allocates one `Rc`
/// per published sample); see `balance_client::alloc_pool`.
#[global_allocator]
static ALLOCATOR: balance_client::alloc_pool::PoolAllocator =
    balance_client::alloc_pool::PoolAllocator;

const EXIT_CODES: &str = "Exit codes:
  0  ran until SIGINT/SIGTERM (or --seconds), the axes left idle
  1  could not start: the bus, the IMU, the daemon's services, or a required real-time step
  2  usage or config error: bad flag, bad key, a bus that cannot carry the traffic
  3  with --seconds: no fresh command from a daemon within 1 s of the first sample";

/// Motor driver for two ODrive axes on CAN and an IIO IMU: estimates the state,
/// publishes it to balanced, applies its currents as ODrive torque
#[derive(Parser, Debug)]
#[command(name = "balance-odrive", version)]
#[command(after_help = EXIT_CODES)]
struct Args {
    /// The driver's config file (config/odrive.toml documents every key).
    #[arg(long, value_name = "FILE", default_value = "/etc/balanced/odrive.toml")]
    config: PathBuf,
    /// Override one config key, e.g. `--set can.bus=unix:/run/balanced/can.sock` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Validate the config, print the bus budget, and exit.
    #[arg(long)]
    check_config: bool,
    /// Stop after this many seconds (tests, the demo); without it, run until SIGINT/SIGTERM.
    #[arg(long, value_name = "S", value_parser = parse_seconds)]
    seconds: Option<f64>,
    /// Write every period's estimate (and what the driver did) as CSV at the end.
    #[arg(long, value_name = "FILE")]
    estimate_log: Option<PathBuf>,
    /// Write the exit report (frames, stops, the IMU-to-torque chain latency) as JSON.
    #[arg(long, value_name = "FILE")]
    report_json: Option<PathBuf>,
}

fn parse_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if s > 0.0 && s <= 86_400.0 => Ok(s),
        _ => Err("allowed: a number above 0 and at most 86400".to_owned()),
    }
}

fn main() -> ExitCode {
    balance_client::install_sigbus_report("balance-odrive");
    // Fault the pool in before anything real-time runs.
    balance_client::alloc_pool::init();
    let args = match Args::try_parse() {
        Ok(args) => args,
        Err(e) => {
            eprintln!("balance-odrive: {}", clap_error_line(e, "balance-odrive"));
            return ExitCode::from(2);
        }
    };
    let config = match DriverConfig::load_with(&args.config, &args.overrides) {
        Ok(config) => config,
        Err(e) => {
            eprintln!("balance-odrive: {e}");
            return ExitCode::from(2);
        }
    };
    if args.check_config {
        println!(
            "{}: ok; robot {}, bus {} at {} bit/s, axes {} (left) and {} (right); bus \
             budget: {}",
            config.file,
            config.robot_name,
            config.bus,
            config.bitrate,
            config.left.node_id,
            config.right.node_id,
            config.bus_budget.arithmetic()
        );
        return ExitCode::SUCCESS;
    }
    match start(&args, &config) {
        Ok(RunEnd::Stopped) => ExitCode::SUCCESS,
        Ok(RunEnd::NoDaemon) => {
            let ipc = ipc_settings(&config);
            eprintln!(
                "balance-odrive: {}",
                no_daemon_answered(&config.robot_name, &ipc)
            );
            ExitCode::from(3)
        }
        Err(e) => {
            eprintln!("balance-odrive: {e}");
            ExitCode::FAILURE
        }
    }
}

fn ipc_settings(config: &DriverConfig) -> IpcSettings {
    let mut ipc = IpcSettings::default();
    if let Some(prefix) = &config.ipc_prefix {
        ipc.prefix = prefix.clone();
    }
    if let Some(root) = &config.ipc_root {
        ipc.root_path = Some(root.clone());
    }
    ipc
}

fn start(args: &Args, config: &DriverConfig) -> Result<RunEnd, Box<dyn std::error::Error>> {
    // Real-time setup first, on the thread that runs the loop, so the memory iceoryx2 maps
    // afterwards is locked too (the daemon's control thread does the same).
    let _rt = match config.rt_priority {
        Some(priority) => {
            let settings = RtSettings {
                cpu: config.rt_cpu,
                priority,
                required: config.rt_required,
                ..RtSettings::default()
            };
            let report = setup_realtime(&settings).inspect_err(|e| e.report.print_to_stderr())?;
            report.print_to_stderr();
            Some(report)
        }
        None => {
            eprintln!(
                "balance-odrive: real-time setup off (`rt.priority` in the config turns it on)"
            );
            None
        }
    };
    let shutdown = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&shutdown))?;
    }
    let ipc = ipc_settings(config);
    let driver = Driver::builder(&config.robot_name)
        .ipc(ipc)
        .command_timeout(std::time::Duration::from_nanos(config.command_timeout_ns))
        .create()?;
    let bus = config.bus.open()?;
    let options = RunOptions {
        seconds: args.seconds,
        answer_window_ns: ANSWER_WINDOW.as_nanos() as u64,
        estimate_log: args.estimate_log.clone(),
        report_json: args.report_json.clone(),
    };
    run(config, driver, bus, &shutdown, &options)
}
