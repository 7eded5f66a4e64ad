//! `balanced`: the real-time balancing daemon. See the README for the deployment and
//! `balanced --help` for the flags.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use balance_client::rt::{rt_throttling_note, RtReport};
use balanced::alloc_pool::{self, PoolAllocator};
use balanced::config::{ConfigOverrides, DaemonConfig, RunOutputs, SetOverride, WaitStrategy};
use balanced::control_loop::ControlLoop;
use balanced::control_thread::spawn_control_thread;
use balanced::cycle::CycleRing;
use balanced::preflight::{preflight, OutputFiles, Preflight};
use balanced::shared_status::SharedStatus;
use balanced::stats::ExitReport;
use balanced::stats_thread::{spawn_stats_thread, StatsOutcome};
use clap::Parser;

/// The control thread's allocations come from a preallocated pool; see `alloc_pool`.
#[global_allocator]
static ALLOCATOR: PoolAllocator = PoolAllocator;

/// Records the ring holds before the statistics thread must catch up: 16 s at 1 kHz.
const RING_CAPACITY: usize = 16_384;

/// Real-time balancing daemon for a two-wheeled robot
#[derive(Parser, Debug)]
#[command(name = "balanced", version)]
struct Args {
    /// The daemon config (config/balanced.toml).
    #[arg(long, value_name = "FILE", required_unless_present = "check_config")]
    config: Option<PathBuf>,
    /// Validate a config (with its robot and gains files) and exit.
    #[arg(long, value_name = "FILE", conflicts_with = "config")]
    check_config: Option<PathBuf>,
    /// Override a key of the config file, validated like the file: `loop.clock=simulated`,
    /// `limits.i_max_a=5`, `reference.x={kind = "hold", value = 0.0}`. VALUE is a TOML value,
    /// or a string when it is not one. Repeatable; a later one wins.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Override `robot_name`.
    #[arg(long, value_name = "NAME")]
    robot_name: Option<String>,
    /// Override `controller` (ahsmc, hsmc, lqr).
    #[arg(long, value_name = "NAME")]
    controller: Option<String>,
    /// Override `gains` (a gains TOML, relative to the working directory).
    #[arg(long, value_name = "FILE")]
    gains: Option<PathBuf>,
    /// Write every cycle to this file: FILE.mcap is MCAP (the Foxglove topics /state,
    /// /command, /reference, /controller, /timing and /mode), any other name is CSV.
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// Rotate an MCAP record to FILE.1.mcap, FILE.2.mcap... once a file reaches N MiB
    /// (1..=1048576; CSV records do not rotate).
    #[arg(
        long,
        value_name = "N",
        requires = "record",
        value_parser = clap::value_parser!(u64).range(1..=1_048_576)
    )]
    record_max_mb: Option<u64>,
    /// Write the latency histograms to this HdrHistogram interval log as the daemon runs, one
    /// interval a second per stage (a SIGKILL loses at most the last second).
    #[arg(long, value_name = "FILE")]
    hlog: Option<PathBuf>,
    /// Write the exit report to this file as JSON as well (the human one goes to stdout).
    #[arg(long, value_name = "FILE")]
    report_json: Option<PathBuf>,
    /// Print a one-line live status to stderr once a second.
    #[arg(long)]
    status: bool,
}

/// Every error is one line on stderr, `balanced: ` first, and exit code 2.
fn fail(message: impl std::fmt::Display) -> ExitCode {
    let message = message.to_string();
    let one_line: Vec<&str> = message.lines().map(str::trim).collect();
    eprintln!("balanced: {}", one_line.join(" "));
    ExitCode::from(2)
}

fn main() -> ExitCode {
    balance_client::install_sigbus_report("balanced");
    alloc_pool::init();
    let args = match Args::try_parse() {
        Ok(args) => args,
        Err(err) => return fail(balance_client::usage::clap_error_line(err, "balanced")),
    };
    let path = match args.check_config.as_ref().or(args.config.as_ref()) {
        Some(path) => path.clone(),
        None => return fail("--config FILE is required"),
    };
    let sets: Result<Vec<SetOverride>, _> =
        args.set.iter().map(|arg| SetOverride::parse(arg)).collect();
    let sets = match sets {
        Ok(sets) => sets,
        Err(err) => return fail(err),
    };
    let config = match DaemonConfig::load_with(&path, &sets).and_then(|c| {
        c.with_overrides(&ConfigOverrides {
            robot_name: args.robot_name.clone(),
            controller: args.controller.clone(),
            gains: args.gains.clone(),
        })
    }) {
        Ok(config) => config,
        Err(err) => return fail(err),
    };
    // The same checks for start and --check-config, so that "ok" means it will start.
    let ready = match preflight(
        &config,
        OutputFiles {
            record: args.record.as_deref(),
            hlog: args.hlog.as_deref(),
            report_json: args.report_json.as_deref(),
        },
    ) {
        Ok(ready) => ready,
        Err(err) => return fail(err),
    };
    for warning in &ready.warnings {
        eprintln!("balanced: {warning}");
    }
    if args.check_config.is_some() {
        println!(
            "{}: ok (robot {}, controller {}, {} Hz, clock {}, config hash {:016x})",
            path.display(),
            config.robot_name,
            config.controller,
            config.control_loop.rate_hz,
            config.control_loop.clock,
            ready.config_hash
        );
        return ExitCode::SUCCESS;
    }
    run(config, ready, &args)
}

/// Wires the threads the config's settings describe, waits for them and prints what they
/// report: the start-up lines, then the exit report.
fn run(config: DaemonConfig, ready: Preflight, args: &Args) -> ExitCode {
    let Preflight {
        controller,
        config_hash,
        ipc,
        plan,
        robot,
        ..
    } = ready;
    let shared = Arc::new(SharedStatus::default());
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        if let Err(err) = signal_hook::flag::register(signal, Arc::clone(&shared.stop)) {
            return fail(format!(
                "cannot install the handler of signal {signal}: {err}"
            ));
        }
    }
    let control = match ControlLoop::new(controller, config.loop_params(&robot), plan) {
        Ok(control) => control,
        Err(err) => return fail(format!("cannot shape references: {err}")),
    };
    let (producer, consumer) = CycleRing::with_capacity(RING_CAPACITY);
    if matches!(
        config.control_loop.wait,
        WaitStrategy::Spin | WaitStrategy::Hybrid
    ) {
        if let Some(note) = rt_throttling_note() {
            eprintln!("balanced: {note}");
        }
    }
    let outputs = RunOutputs {
        record: args.record.clone(),
        record_max_mb: args.record_max_mb,
        hlog: args.hlog.clone(),
        status_line: args.status,
    };
    let stats_thread = match spawn_stats_thread(
        config.stats_thread_settings(ipc.clone(), config_hash, outputs),
        consumer,
        Arc::clone(&shared),
    ) {
        Ok(handle) => handle,
        Err(err) => return fail(format!("cannot start the statistics thread: {err}")),
    };
    let started = spawn_control_thread(
        config.control_thread_settings(ipc),
        control,
        producer,
        Arc::clone(&shared),
    );
    let (control_thread, rt_report) = match started {
        Ok(started) => started,
        Err(err) => {
            let _ = stats_thread.join();
            return fail(err);
        }
    };
    print_start(&config, &rt_report, &shared);
    let control_ok = control_thread.join().is_ok();
    let Ok(StatsOutcome {
        report,
        outputs_incomplete,
    }) = stats_thread.join()
    else {
        return fail("the statistics thread panicked");
    };
    let code = report_and_exit(report, control_ok, args, outputs_incomplete);
    // Held to the end, as before the report: the DMA-latency request lives in it.
    drop(rt_report);
    code
}

/// Prints the exit report (stdout, and `--report-json`), the run's errors on stderr, and maps
/// the run to the exit code: 2 when the control thread panicked or an output the operator
/// asked for is incomplete.
fn report_and_exit(
    mut report: ExitReport,
    control_ok: bool,
    args: &Args,
    outputs_incomplete: bool,
) -> ExitCode {
    for error in &report.errors {
        eprintln!("balanced: {error}");
    }
    if !control_ok {
        report.errors.push("the control thread panicked".into());
    }
    println!("{report}");
    let mut output_failed = outputs_incomplete;
    if let Some(path) = &args.report_json {
        if let Err(err) = report.write_json(path) {
            eprintln!("balanced: --report-json {}: {err}", path.display());
            output_failed = true;
        }
    }
    if !control_ok {
        fail("the control thread panicked")
    } else if output_failed {
        // The robot was stopped safely, but what the operator asked to be kept (the record,
        // the interval log, the JSON report, every transition in the log) is incomplete: say
        // so in the code.
        fail(
            "exiting with an error: --record, --hlog, --report-json or the transition log is \
             incomplete",
        )
    } else {
        ExitCode::SUCCESS
    }
}

/// The start-up lines on stderr: the real-time report, the state the daemon starts in, and
/// what it runs.
fn print_start(config: &DaemonConfig, rt_report: &RtReport, shared: &SharedStatus) {
    rt_report.print_to_stderr();
    // The control thread has shown its first state by now (it does before it reports ready).
    if let Ok(mode) = balance_client::Mode::from_code(shared.mode.load(Ordering::Relaxed)) {
        let why = if config.auto_arm { " (auto_arm)" } else { "" };
        eprintln!("balanced: starts {mode:?}{why}");
    }
    if rt_report.is_degraded() {
        eprintln!("balanced: running DEGRADED: real-time setup incomplete (see rt: lines above)");
    }
    let lp = &config.control_loop;
    eprintln!(
        "balanced: robot {} controller {} at {} Hz ({:?}, {:?}); waiting for state samples",
        config.robot_name, config.controller, lp.rate_hz, lp.trigger, lp.wait
    );
}
