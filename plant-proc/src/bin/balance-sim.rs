//! balance-sim: the offline simulator. Runs scenarios with the controllers in-process, replays
//! recorded currents open loop, and designs stable sliding surfaces.
//!
//! Every error prints one line naming the file, key, value or range to stderr and exits 2;
//! nothing panics (stdout is written without `println!`, which would panic on a closed pipe).

use std::io::{IsTerminal as _, Write as _};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use balance_control::config::{gains_to_toml, load_gains, load_robot, LoadedGains};
use balance_control::gains::{
    check_surface, design_surface, round_significant, DesignedSurface, GainSet, HsmcGains,
    UnstableSurfaceError, ZeroDynamics,
};
use balance_control::model::State;
use balance_control::time::period_ns_from_seconds;
use balance_control::{AnyController, ControllerKind, RobotParams};
use balance_plant::closed_loop::{self, ClosedLoopRun};
use balance_plant::metrics::{to_json, to_markdown, Metrics};
use balance_plant::paths::resolve_config_path;
use balance_plant::plot::{plot_comparison_with_spans, pulse_spans};
use balance_plant::recording::SimulatedRecording;
use balance_plant::replay::{replay, ReplayError, ReplayInputs};
use balance_plant::scenario::{PlantAccuracy, Scenario, DEFAULT_SUBSTEP_S};
use balance_plant::sweep::{check_params, summary_lines, to_csv, Sweep, SweepParam};
use balance_plant::sweep_plot::plot_sweep;
use balance_plant::trajectory_csv::{write_states, write_trajectory};
use clap::{Parser, Subcommand};

/// Offline simulator of the two-wheeled balancing robot
#[derive(Parser)]
#[command(name = "balance-sim", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario with one or all controllers; write CSVs, metrics and a comparison plot.
    Run(RunArgs),
    /// Replay recorded wheel currents open loop from a known initial state.
    Replay(ReplayArgs),
    /// Design a stable sliding surface with a triple pole at -omega.
    Design(DesignArgs),
    /// Run a scenario over a line or a grid of model errors, pushes, noise or delay, one full
    /// run per cell on every core; write DIR/sweep.csv and the survival map DIR/sweep.png.
    Sweep(SweepArgs),
}

/// `--plant-accuracy`'s values, from the scenario module's one list.
fn accuracy_choices() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(PlantAccuracy::NAMED.iter().map(|(n, _)| *n))
}

#[derive(clap::Args)]
struct SweepArgs {
    /// Scenario file (config/scenarios/*.toml); every cell is this scenario with the swept
    /// keys set.
    #[arg(long)]
    scenario: PathBuf,
    /// Which controller to sweep; `all` sweeps every registered one (one panel each).
    #[arg(long, value_parser = controller_choices())]
    controller: String,
    /// KEY=START:STOP:STEP, STOP included; twice for a grid. KEY: a `[plant]` scale (m_b_scale,
    /// ...: the true parameter over the model's), force_scale (every pulse's force times it),
    /// noise_scale (every noise std times it) or delay_periods.
    #[arg(long = "param", value_name = "KEY=START:STOP:STEP", required = true)]
    params: Vec<String>,
    /// Gains file [default: config/gains/default.toml].
    #[arg(long)]
    gains: Option<PathBuf>,
    /// Nominal robot file, the controllers' model [default: config/robot.toml].
    #[arg(long)]
    robot: Option<PathBuf>,
    /// How the plant is integrated: reference (the scenario's RK4 substep) or fast (one RK4
    /// step per control period; its error is in bench/README.md).
    #[arg(long, value_parser = accuracy_choices(), default_value = "reference")]
    plant_accuracy: String,
    /// Worker threads [default: one per core].
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
}

/// `--controller`'s values: every name in balance-control's registry, and `all`.
fn controller_choices() -> clap::builder::PossibleValuesParser {
    let names = ControllerKind::ALL.iter().map(|k| k.name());
    clap::builder::PossibleValuesParser::new(names.chain(["all"]))
}

#[derive(clap::Args)]
struct RunArgs {
    /// Scenario file (config/scenarios/*.toml).
    #[arg(long)]
    scenario: PathBuf,
    /// Which controller to run; `all` runs every registered one and draws compare.png.
    #[arg(long, value_parser = controller_choices())]
    controller: String,
    /// Gains file [default: config/gains/default.toml].
    #[arg(long)]
    gains: Option<PathBuf>,
    /// Nominal robot file, the controllers' model [default: config/robot.toml].
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Also record every step as MCAP, on the Foxglove topics of `balanced --record
    /// FILE.mcap`: the sample the controller saw, the reference, the command, S, s3, the
    /// weight norms and f̂ beside f, on the simulated clock from now. With `--controller all`,
    /// one file per controller (FILE.ahsmc.mcap, ...).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// How the plant is integrated: reference (the scenario's RK4 substep, what the daemon in
    /// lockstep reproduces) or fast (one RK4 step per control period).
    #[arg(long, value_parser = accuracy_choices(), default_value = "reference")]
    plant_accuracy: String,
}

#[derive(clap::Args)]
struct ReplayArgs {
    /// The daemon's record (`balanced --record FILE.csv` or `FILE.mcap`, by the extension;
    /// any `--record FILE.mcap` of balance-sim or balance-plant too), or a CSV with columns
    /// t, i_l, i_r (other columns are ignored, so a trajectory file replays directly). Each
    /// current is held until the next row's time.
    #[arg(long)]
    inputs: PathBuf,
    /// Initial state x,x_dot,theta,theta_dot,psi,psi_dot (m, m/s, rad, rad/s, rad, rad/s)
    /// [default: the first row's, when the file has state columns].
    #[arg(long, value_parser = parse_state, allow_hyphen_values = true)]
    initial: Option<State>,
    /// Robot file [default: config/robot.toml].
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Longest RK4 step, s; an interval it does not divide is cut into equal shorter steps.
    #[arg(long, default_value_t = DEFAULT_SUBSTEP_S, allow_negative_numbers = true)]
    substep: f64,
    /// Output CSV (t,x,x_dot,theta,theta_dot,psi,psi_dot).
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args)]
struct DesignArgs {
    /// Triple pole of the motion on S = 0 at -omega, rad/s.
    #[arg(long, allow_negative_numbers = true)]
    omega: f64,
    /// Weight of s1 in S (beta1 scales with it).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    lambda1: f64,
    /// Robot file [default: config/robot.toml].
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Write a complete gains file (the defaults with this surface in both the hsmc and ahsmc sections).
    #[arg(long)]
    out: Option<PathBuf>,
}

fn parse_state(text: &str) -> Result<State, String> {
    let fields: Vec<&str> = text.split(',').collect();
    if fields.len() != 6 {
        return Err(format!(
            "expected 6 comma-separated numbers x,x_dot,theta,theta_dot,psi,psi_dot; got {}",
            fields.len()
        ));
    }
    let mut state = [0.0; 6];
    for (value, field) in state.iter_mut().zip(fields) {
        *value = field
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{field:?} is not a finite number"))?;
    }
    Ok(state)
}

/// A failure at the edge, already worded for the user.
struct CliError(String);

impl<E: std::fmt::Display> From<E> for CliError {
    fn from(err: E) -> Self {
        CliError(err.to_string())
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(err) => return clap_failure(err),
    };
    let result = match cli.command {
        Command::Run(args) => run(args),
        Command::Replay(args) => replay_command(args),
        Command::Design(args) => design(args),
        Command::Sweep(args) => sweep(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(CliError(message)) => {
            eprintln!("balance-sim: error: {message}");
            ExitCode::from(2)
        }
    }
}

/// Help and version go to stdout with exit 0, as clap does; any other clap error becomes one
/// line (its first, which names the flag, the value and the reason) and exit 2, like every
/// other error here.
fn clap_failure(err: clap::Error) -> ExitCode {
    let line = balance_client::usage::clap_error_line(err, "balance-sim");
    eprintln!("balance-sim: error: {line}");
    ExitCode::from(2)
}

/// Write to stdout, ignoring a closed pipe (`balance-sim run … | head` must not panic).
fn say(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes());
    let _ = out.flush();
}

fn load_nominal(robot: Option<PathBuf>) -> Result<RobotParams, CliError> {
    Ok(load_robot(&resolve_config_path(
        robot,
        "config/robot.toml",
    ))?)
}

/// The robot and the gains for it (the default files where none is given), with the gains'
/// warnings on stderr; also the gains file's path, which the reports name.
fn load_nominal_and_gains(
    robot: Option<PathBuf>,
    gains: Option<PathBuf>,
) -> Result<(RobotParams, PathBuf, GainSet), CliError> {
    let nominal = load_nominal(robot)?;
    let gains_path = resolve_config_path(gains, "config/gains/default.toml");
    let LoadedGains {
        gains, warnings, ..
    } = load_gains(&gains_path, &nominal)?;
    for warning in &warnings {
        eprintln!("balance-sim: {warning}");
    }
    Ok((nominal, gains_path, gains))
}

/// clap admits only the listed names.
fn accuracy(name: &str) -> PlantAccuracy {
    PlantAccuracy::from_name(name).unwrap_or_default()
}

fn run(args: RunArgs) -> Result<(), CliError> {
    let scenario = Scenario::load(&args.scenario)?.with_accuracy(accuracy(&args.plant_accuracy));
    let (nominal, gains_path, gains) = load_nominal_and_gains(args.robot, args.gains)?;
    let one;
    let kinds: &[ControllerKind] = match ControllerKind::from_name(&args.controller) {
        Some(kind) => {
            one = [kind];
            &one
        }
        // clap admits only registered names and "all".
        None => ControllerKind::ALL,
    };
    std::fs::create_dir_all(&args.out)
        .map_err(|err| CliError(format!("{}: cannot create: {err}", args.out.display())))?;

    // The wall clock places the recordings on Foxglove's time axis; the simulation never
    // reads it. Every controller of this run starts at the same instant.
    let unix_start_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);

    let mut runs: Vec<ClosedLoopRun> = Vec::new();
    let mut metrics = Vec::new();
    for &kind in kinds {
        let mut controller = AnyController::build(kind, nominal, &gains)
            .map_err(|err| CliError(format!("{}: [{kind}] {err}", gains_path.display())))?;
        let mut recording = match &args.record {
            Some(base) => Some(SimulatedRecording::create(
                &record_path(base, kind, kinds.len() > 1),
                &format!("{kind} on {}", file_stem(&args.scenario)),
                unix_start_ns,
            )?),
            None => None,
        };
        let run = closed_loop::run_observed(&scenario, &nominal, &mut controller, |step| {
            if let Some(r) = recording.as_mut() {
                r.step(step);
            }
        })
        .map_err(|err| CliError(format!("{}: {err}", scenario.file)))?;
        write_trajectory(&args.out.join(format!("{kind}.csv")), &run.records)?;
        if let Some(r) = recording {
            r.finish().map_err(|e| CliError(format!("--record: {e}")))?;
        }
        metrics.push(Metrics::of(&run, &scenario));
        runs.push(run);
    }
    write_text(&args.out.join("metrics.json"), &to_json(&metrics))?;
    let table = to_markdown(&metrics);
    write_text(&args.out.join("metrics.md"), &table)?;
    if runs.len() > 1 {
        let title = format!(
            "{} (gains: {})",
            file_stem(&args.scenario),
            file_stem(&gains_path)
        );
        plot_comparison_with_spans(
            &args.out.join("compare.png"),
            &title,
            &runs,
            &pulse_spans(&scenario),
        )?;
    }
    say(&table);
    Ok(())
}

/// Where `--record base` puts `kind`'s recording: `base` itself, or with several controllers
/// `base` with the controller's name before the extension (`run.mcap` → `run.ahsmc.mcap`).
fn record_path(base: &Path, kind: ControllerKind, several: bool) -> PathBuf {
    if several {
        balance_foxglove::tagged_path(base, kind.name())
    } else {
        base.to_path_buf()
    }
}

fn file_stem(path: &Path) -> String {
    path.file_stem().map_or_else(
        || path.display().to_string(),
        |s| s.to_string_lossy().into_owned(),
    )
}

fn write_text(path: &Path, text: &str) -> Result<(), CliError> {
    std::fs::write(path, text)
        .map_err(|err| CliError(format!("{}: cannot write: {err}", path.display())))
}

fn sweep(args: SweepArgs) -> Result<(), CliError> {
    let accuracy = accuracy(&args.plant_accuracy);
    let scenario = Scenario::load(&args.scenario)?.with_accuracy(accuracy);
    let (nominal, gains_path, gains) = load_nominal_and_gains(args.robot, args.gains)?;
    let controllers: Vec<ControllerKind> = match ControllerKind::from_name(&args.controller) {
        Some(kind) => vec![kind],
        None => ControllerKind::ALL.to_vec(),
    };
    let params = args
        .params
        .iter()
        .map(|text| SweepParam::parse(text))
        .collect::<Result<Vec<_>, _>>()?;
    check_params(&scenario, &args.params, &params, controllers.len())?;
    if args.threads == Some(0) {
        return Err(CliError(
            "--threads 0 is out of range; allowed >= 1".to_string(),
        ));
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .build()
        .map_err(|err| CliError(format!("cannot start the worker threads: {err}")))?;
    std::fs::create_dir_all(&args.out)
        .map_err(|err| CliError(format!("{}: cannot create: {err}", args.out.display())))?;
    let axis_labels: Vec<String> = params
        .iter()
        .map(|p| p.key.axis_label(&scenario, &nominal))
        .collect();
    let sweep = Sweep {
        scenario,
        params,
        controllers,
        nominal,
        gains,
    };
    let total = sweep.cells().len();
    let done = AtomicUsize::new(0);
    let finished = AtomicBool::new(false);
    let started = Instant::now();
    let threads = pool.current_num_threads();
    let cells = std::thread::scope(|scope| {
        if std::io::stderr().is_terminal() {
            scope.spawn(|| progress(&done, &finished, total, started));
        }
        let cells = pool.install(|| sweep.run(&done));
        finished.store(true, Ordering::Relaxed);
        cells
    })
    .map_err(|err| CliError(format!("{}: {err}", sweep.scenario.file)))?;
    let elapsed = started.elapsed().as_secs_f64();
    write_text(&args.out.join("sweep.csv"), &to_csv(&sweep.params, &cells))?;
    let title = format!(
        "Survival map: {} (gains: {}, plant accuracy {})",
        file_stem(&args.scenario),
        file_stem(&gains_path),
        accuracy.name()
    );
    plot_sweep(
        &args.out.join("sweep.png"),
        &title,
        &sweep,
        &cells,
        &axis_labels,
    )?;
    eprintln!(
        "balance-sim: {total} runs of {} s in {elapsed:.1} s on {threads} threads",
        sweep.scenario.duration_ns as f64 / 1e9
    );
    say(&summary_lines(&sweep, &cells));
    Ok(())
}

/// A progress bar on stderr, redrawn in place five times a second until `finished`; only
/// started when stderr is a terminal, so a log or a pipe gets none of it.
fn progress(done: &AtomicUsize, finished: &AtomicBool, total: usize, started: Instant) {
    const WIDTH: usize = 30;
    let mut err = std::io::stderr();
    loop {
        let stop = finished.load(Ordering::Relaxed);
        let n = done.load(Ordering::Relaxed).min(total);
        let filled = n * WIDTH / total.max(1);
        let elapsed = started.elapsed().as_secs_f64();
        let left = if n > 0 {
            format!(", ~{:.0} s left", elapsed / n as f64 * (total - n) as f64)
        } else {
            String::new()
        };
        let _ = write!(
            err,
            "\r[{}{}] {n}/{total} runs, {elapsed:.0} s{left}\x1b[K",
            "#".repeat(filled),
            "-".repeat(WIDTH - filled)
        );
        let _ = err.flush();
        if stop {
            let _ = write!(err, "\r\x1b[K");
            let _ = err.flush();
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
}

fn replay_command(args: ReplayArgs) -> Result<(), CliError> {
    let robot = load_nominal(args.robot)?;
    let substep_ns = period_ns_from_seconds(args.substep).ok_or_else(|| {
        CliError(format!(
            "--substep {} is out of range; allowed finite and > 0 (s)",
            args.substep
        ))
    })?;
    let inputs = ReplayInputs::read(&args.inputs)?;
    if let Some(note) = inputs.bridged.describe(&inputs.file) {
        eprintln!("balance-sim: {note}");
    }
    // Only the initial state can be refused here, and it comes from the file when --initial
    // is absent (parse_state refuses a non-finite one): name the file then.
    let states = replay(robot, args.initial, &inputs, substep_ns).map_err(|err| match err {
        ReplayError::Plant(_) => CliError(format!("{}: {err}", inputs.file)),
        other => CliError::from(other),
    })?;
    write_states(&args.out, &states)?;
    Ok(())
}

fn design(args: DesignArgs) -> Result<(), CliError> {
    let robot = load_nominal(args.robot)?;
    let surface = design_surface(&robot, args.omega, args.lambda1)?;
    let rounded = HsmcGains {
        lambda1: round_significant(surface.lambda1, 3),
        beta1: round_significant(surface.beta1, 3),
        c1: round_significant(surface.c1, 3),
        c2: round_significant(surface.c2, 3),
        ..HsmcGains::DEFAULT
    };
    let rounded_check = check_surface(&robot, &rounded);
    say(&design_report(&surface, &rounded, &rounded_check));
    rounded_check?;
    if let Some(out) = &args.out {
        write_designed_gains(out, (args.omega, args.lambda1), &rounded, &robot)?;
    }
    Ok(())
}

/// The designed surface, exact and rounded, its zero dynamics and the rounded gains' TOML.
fn design_report(
    surface: &DesignedSurface,
    rounded: &HsmcGains,
    rounded_check: &Result<ZeroDynamics, UnstableSurfaceError>,
) -> String {
    let z = &surface.zero_dynamics;
    let roots = |r: &[balance_control::gains::Root; 3]| format!("{}, {}, {}", r[0], r[1], r[2]);
    let mut text = String::new();
    use std::fmt::Write as _;
    let _ = writeln!(
        text,
        "Sliding surface for a triple pole at -{} rad/s (nominal robot):",
        surface.omega
    );
    for (name, exact, short) in [
        ("lambda1", surface.lambda1, rounded.lambda1),
        ("beta1", surface.beta1, rounded.beta1),
        ("c1", surface.c1, rounded.c1),
        ("c2", surface.c2, rounded.c2),
    ] {
        let _ = writeln!(
            text,
            "  {name:<8} = {exact:<22} (3 significant digits: {short})"
        );
    }
    let _ = writeln!(
        text,
        "Zero dynamics on S = 0, designed: roots {}",
        roots(&z.roots)
    );
    let _ = writeln!(
        text,
        "  beta1/lambda1 = {:.4} > g1/|g2| = {:.4}, and c2 > c1 > 0",
        z.rho, z.rho_min
    );
    match rounded_check {
        Ok(zr) => {
            let _ = writeln!(
                text,
                "Zero dynamics, rounded: roots {} (stable)",
                roots(&zr.roots)
            );
        }
        Err(err) => {
            let _ = writeln!(text, "Rounded gains are NOT stable: {err}");
        }
    }
    let _ = writeln!(text, "\nTOML for both [hsmc] and [ahsmc]:");
    let _ = writeln!(text, "lambda1 = {:?}", rounded.lambda1);
    let _ = writeln!(text, "beta1 = {:?}", rounded.beta1);
    let _ = writeln!(text, "c1 = {:?}", rounded.c1);
    let _ = writeln!(text, "c2 = {:?}", rounded.c2);
    text
}

/// The shipped gains with the rounded surface in both sliding-mode laws, written to `out`
/// with the `--omega` and `--lambda1` that designed it.
fn write_designed_gains(
    out: &Path,
    (omega, lambda1): (f64, f64),
    rounded: &HsmcGains,
    robot: &RobotParams,
) -> Result<(), CliError> {
    let mut gains = GainSet::DEFAULT;
    for law in [&mut gains.hsmc, &mut gains.ahsmc.law] {
        law.lambda1 = rounded.lambda1;
        law.beta1 = rounded.beta1;
        law.c1 = rounded.c1;
        law.c2 = rounded.c2;
    }
    let header = format!(
        "Designed by `balance-sim design --omega {} --lambda1 {}`: the motion on S = 0 has a\n\
         triple pole at -{} rad/s for the nominal robot; surface gains rounded to 3\n\
         significant digits. Every other gain is the shipped default.",
        omega, lambda1, omega
    );
    write_text(out, &gains_to_toml(&gains, &header))?;
    // Read the file back as `run --gains` will, so a file this writes is one it accepts.
    load_gains(out, robot)?;
    eprintln!("balance-sim: wrote {}", out.display());
    Ok(())
}
