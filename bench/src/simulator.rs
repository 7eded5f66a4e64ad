//! `balance-bench simulator`: the offline simulator at its limit, in one run.
//!
//! - **Steps per second of one core** (the timing thread's CPU time; the wall clock beside
//!   it) for each controller on paper-nominal (20 s): the loop of `balance-sim run`
//!   (trajectory kept) and of a sweep's cell (folded into a summary), in the reference and
//!   the fast plant mode, against the **cost floor** measured in the same run: the
//!   controller's step plus the plant's RK4 substeps (`rk4_steps_with`, the plant's own
//!   integration) and nothing else (no sample, no shaping, no record, no fall check),
//!   stepped over the same references.
//! - **Settled against transient**: a noise-free run from a 0.05 rad lean to rest, its step
//!   time in the first seconds against the last (a subnormal slowdown shows there), with a
//!   count of subnormal numbers in its records.
//! - **The fast mode's error** against the reference on the paper's scenarios.
//! - **A 20×20 grid** of paper-disturbed per controller on every core, both modes.
//!
//! Every figure is the median of `repeats` runs, the repeats interleaved so that a neighbour's
//! load hits every row alike; the goals print `met` or `not met` with both numbers.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::atomic::AtomicUsize;
use std::time::Instant;

use balance_control::config::{load_gains, load_robot};
use balance_control::gains::GainSet;
use balance_control::integrator::rk4_steps_with;
use balance_control::model::idx;
use balance_control::reference::Reference;
use balance_control::time::seconds_from_ns;
use balance_control::{AnyController, Controller, ControllerKind, RobotParams};
use balance_plant::closed_loop::{self, ShapedPlan, StepRecord};
use balance_plant::metrics::RunSummary;
use balance_plant::scenario::{PlantAccuracy, Scenario};
use balance_plant::sweep::{Sweep, SweepParam};
use balance_plant::timing::control_dt_s;

use balance_client::clock::thread_cpu_ns;

use crate::machine::{load_average, Machine};

/// What to measure.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// Runs per figure (the median is reported).
    pub repeats: usize,
    /// Also time the 20×20 grids.
    pub grid: bool,
    /// Length of the settled run, s.
    pub settled_s: f64,
    /// The repository's config/ directory.
    pub config: PathBuf,
}

/// The reference plant's goal: the loop within this factor of its floor.
pub const FLOOR_FACTOR_GOAL: f64 = 1.2;
/// The fast mode's goals: real-time factor per core for AHSMC, and max |θ| error, rad.
pub const FAST_REAL_TIME_GOAL: f64 = 2000.0;
pub const FAST_THETA_ERROR_GOAL: f64 = 1e-4;
/// A 20×20 grid of 20 s runs per controller, s of wall time.
pub const GRID_GOAL_S: f64 = 10.0;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

fn verdict(met: bool) -> &'static str {
    if met {
        "met"
    } else {
        "not met"
    }
}

struct Setup {
    robot: RobotParams,
    gains: GainSet,
}

impl Setup {
    fn controller(&self, kind: ControllerKind) -> AnyController {
        // The shipped gains build every controller (a test loads them).
        AnyController::build(kind, self.robot, &self.gains).expect("shipped gains build")
    }
}

/// What a timed loop cost per step: the CPU time of this thread, what one core spent on the
/// work (the figure the goals judge: a neighbour's load takes the core away from the loop, it
/// does not make the loop's work bigger), and the wall time it took, load included.
#[derive(Debug, Clone, Copy)]
struct PerStep {
    cpu_ns: f64,
    wall_ns: f64,
}

/// Times `work`, which returns how many steps it took.
fn per_step(work: impl FnOnce() -> usize) -> PerStep {
    let (cpu, wall) = (thread_cpu_ns(), Instant::now());
    let steps = work() as f64;
    PerStep {
        cpu_ns: thread_cpu_ns().saturating_sub(cpu) as f64 / steps,
        wall_ns: wall.elapsed().as_nanos() as f64 / steps,
    }
}

/// Per step, `balance-sim run`'s loop.
fn time_run(setup: &Setup, scenario: &Scenario, kind: ControllerKind) -> PerStep {
    let mut c = setup.controller(kind);
    per_step(|| {
        closed_loop::run(scenario, &setup.robot, &mut c)
            .expect("scenario runs")
            .records
            .len()
    })
}

/// Per step, a sweep cell's loop.
fn time_drive(setup: &Setup, scenario: &Scenario, kind: ControllerKind) -> PerStep {
    let mut c = setup.controller(kind);
    let mut summary = RunSummary::new();
    let mut steps = 0usize;
    let cost = per_step(|| {
        closed_loop::drive(scenario, &setup.robot, &mut c, |s| {
            summary.add(s.record);
            steps += 1;
        })
        .expect("scenario runs");
        steps
    });
    std::hint::black_box(summary);
    cost
}

/// Per step, the floor: the controller's step on the true state with the run's references,
/// then the plant's RK4 substeps with its current (the integration the plant itself runs),
/// and nothing else.
fn time_floor(
    setup: &Setup,
    scenario: &Scenario,
    kind: ControllerKind,
    references: &[Reference],
) -> PerStep {
    let model = scenario.true_robot(&setup.robot).constants();
    let substeps = scenario.period_ns / scenario.substep_ns;
    let h = seconds_from_ns(scenario.substep_ns);
    let dt = control_dt_s(scenario.period_ns);
    let mut c = setup.controller(kind);
    let mut state = scenario.initial;
    let cost = per_step(|| {
        for reference in references {
            let out = c.step(&state, reference, dt);
            let currents = [out.currents.left_a, out.currents.right_a];
            state = rk4_steps_with(&model, &state, currents, &[0.0; 3], h, substeps);
        }
        references.len()
    });
    std::hint::black_box(state);
    cost
}

/// The references the run of `records` tracked (paper-nominal has no noise: the sample is
/// the true state).
fn references_of(scenario: &Scenario, records: &[StepRecord]) -> Vec<Reference> {
    let mut plan = ShapedPlan::new(scenario).expect("shipped limits");
    records
        .iter()
        .enumerate()
        .map(|(k, r)| plan.step(k as u64, &r.state))
        .collect()
}

fn records(setup: &Setup, scenario: &Scenario, kind: ControllerKind) -> Vec<StepRecord> {
    let mut c = setup.controller(kind);
    closed_loop::run(scenario, &setup.robot, &mut c)
        .expect("scenario runs")
        .records
}

fn load(config: &std::path::Path, name: &str) -> Result<Scenario, String> {
    Scenario::load(&config.join(format!("scenarios/{name}.toml"))).map_err(|e| e.to_string())
}

/// Measure everything; the Markdown report.
pub fn run(options: &SimOptions) -> Result<String, String> {
    let machine = Machine::probe();
    let robot = load_robot(&options.config.join("robot.toml")).map_err(|e| e.to_string())?;
    let gains = load_gains(&options.config.join("gains/default.toml"), &robot)
        .map_err(|e| e.to_string())?
        .gains;
    let setup = Setup { robot, gains };
    let repeats = options.repeats.max(1);
    let mut out = String::new();
    let _ = writeln!(out, "# The offline simulator at its limit\n");
    let _ = writeln!(
        out,
        "{} ({} CPUs online), kernel {}, commit {}, {}; load average at the start {}; \
         medians of {repeats} interleaved runs.\n",
        machine.cpu,
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        machine.kernel,
        machine.commit,
        machine.date,
        machine.load_before,
    );

    let mut goals = String::new();
    one_core(&setup, options, repeats, &mut out, &mut goals)?;
    settled(&setup, options, repeats, &mut out)?;
    fast_mode_error(&setup, options, &mut out, &mut goals)?;
    if options.grid {
        grids(&setup, options, &mut out, &mut goals)?;
    }
    let _ = writeln!(out, "\n## Goals\n\n{goals}");
    let _ = writeln!(out, "Load average at the end: {}.", load_average());
    Ok(out)
}

/// Steps per second of one core against the floor, both plant modes; its goals.
fn one_core(
    setup: &Setup,
    options: &SimOptions,
    repeats: usize,
    out: &mut String,
    goals: &mut String,
) -> Result<(), String> {
    let nominal = load(&options.config, "paper-nominal")?;
    let fast = nominal.clone().with_accuracy(PlantAccuracy::Fast);
    let real_s = seconds_from_ns(nominal.duration_ns);
    let _ = writeln!(
        out,
        "## One core, paper-nominal ({real_s} s, {} steps)\n\n\
         CPU time of the timing thread per step, so that a neighbour's load, which takes the \
         core away, does not count as work; the last column is the wall clock, load \
         included.\n",
        nominal.steps()
    );
    let _ = writeln!(
        out,
        "| controller | mode | floor (ns/step) | `run` loop (ns/step) | × floor | steps/s | × real time | sweep cell (ns/step) | `run` loop, wall clock (ns/step) |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|");
    for &kind in ControllerKind::ALL {
        let refs = references_of(&nominal, &records(setup, &nominal, kind));
        let mut t: [Vec<PerStep>; 6] = Default::default();
        for _ in 0..repeats {
            t[0].push(time_floor(setup, &nominal, kind, &refs));
            t[1].push(time_run(setup, &nominal, kind));
            t[2].push(time_drive(setup, &nominal, kind));
            t[3].push(time_floor(setup, &fast, kind, &refs));
            t[4].push(time_run(setup, &fast, kind));
            t[5].push(time_drive(setup, &fast, kind));
        }
        let cpu = |v: &Vec<PerStep>| median(v.iter().map(|p| p.cpu_ns).collect());
        let wall = |v: &Vec<PerStep>| median(v.iter().map(|p| p.wall_ns).collect());
        let [floor, run, cell, fast_floor, fast_run, fast_cell] = t.each_ref().map(cpu);
        let (run_wall, fast_run_wall) = (wall(&t[1]), wall(&t[4]));
        for (mode, floor, run, run_wall, cell) in [
            ("reference", floor, run, run_wall, cell),
            ("fast", fast_floor, fast_run, fast_run_wall, fast_cell),
        ] {
            // 1 ms of simulated time per step: real-time factor = 1e6 ns / (ns per step).
            let _ = writeln!(
                out,
                "| {kind} | {mode} | {floor:.0} | {run:.0} | {:.2} | {:.0} | {:.0} | {cell:.0} | {run_wall:.0} ({:.0}×) |",
                run / floor,
                1e9 / run,
                1e6 / run,
                1e6 / run_wall,
            );
        }
        let ratio = run / floor;
        let _ = writeln!(
            goals,
            "- Reference mode within {FLOOR_FACTOR_GOAL}× of its floor, {kind}: {run:.0} ns vs \
             {floor:.0} ns of CPU per step, {ratio:.3}×: {}",
            verdict(ratio <= FLOOR_FACTOR_GOAL)
        );
        if kind == ControllerKind::Ahsmc {
            let factor = 1e6 / fast_run;
            let _ = writeln!(
                goals,
                "- Fast mode ≥ {FAST_REAL_TIME_GOAL:.0}× real time on one core, ahsmc: \
                 {factor:.0}× ({fast_run:.0} ns of CPU per 1 ms step; {:.0}× by the wall \
                 clock): {}",
                1e6 / fast_run_wall,
                verdict(factor >= FAST_REAL_TIME_GOAL)
            );
        }
    }
    Ok(())
}

/// A settled noise-free run's step time against its transient's.
fn settled(
    setup: &Setup,
    options: &SimOptions,
    repeats: usize,
    out: &mut String,
) -> Result<(), String> {
    let settled = settled_scenario(options.settled_s)?;
    let _ = writeln!(
        out,
        "\n## Settled against transient (noise-free, from θ = 0.05 rad to rest, {} s, reference mode, CPU time)\n",
        options.settled_s
    );
    let _ = writeln!(
        out,
        "| controller | first 2 s (ns/step) | last 10 s (ns/step) | last / first | subnormal numbers in the records | max abs state at the end |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|");
    for &kind in ControllerKind::ALL {
        let mut first = Vec::new();
        let mut last = Vec::new();
        let mut subnormal = 0usize;
        let mut end_state = [0.0; 6];
        for _ in 0..repeats.min(3) {
            let (f, l, s, e) = settled_windows(setup, &settled, kind);
            first.push(f);
            last.push(l);
            subnormal = s;
            end_state = e;
        }
        let (f, l) = (median(first), median(last));
        let biggest = end_state.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let _ = writeln!(
            out,
            "| {kind} | {f:.0} | {l:.0} | {:.2} | {subnormal} | {biggest:.3e} |",
            l / f
        );
    }
    Ok(())
}

/// The fast plant mode's error against the reference on the shipped scenarios; its goal.
fn fast_mode_error(
    setup: &Setup,
    options: &SimOptions,
    out: &mut String,
    goals: &mut String,
) -> Result<(), String> {
    let _ = writeln!(out, "\n## Fast mode against reference\n");
    let _ = writeln!(
        out,
        "| scenario | controller | max abs θ error (rad) | max abs x error (m) | fell (reference / fast) |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|");
    let mut worst_ahsmc: f64 = 0.0;
    for name in ["paper-nominal", "paper-disturbed", "noisy-delayed"] {
        let scenario = load(&options.config, name)?;
        let fast = scenario.clone().with_accuracy(PlantAccuracy::Fast);
        for &kind in ControllerKind::ALL {
            let a = records(setup, &scenario, kind);
            let b = records(setup, &fast, kind);
            let mut theta: f64 = 0.0;
            let mut x: f64 = 0.0;
            for (ra, rb) in a.iter().zip(&b) {
                theta = theta.max((ra.state[idx::THETA] - rb.state[idx::THETA]).abs());
                x = x.max((ra.state[idx::X] - rb.state[idx::X]).abs());
            }
            let fell = |r: &[StepRecord], n: usize| {
                if r.len() < n {
                    format!("at {:.3} s", r.last().map_or(0.0, |r| r.t))
                } else {
                    "no".to_string()
                }
            };
            let steps = scenario.steps() as usize;
            let _ = writeln!(
                out,
                "| {name} | {kind} | {theta:.2e} | {x:.2e} | {} / {} |",
                fell(&a, steps),
                fell(&b, steps)
            );
            if kind == ControllerKind::Ahsmc && name.starts_with("paper") {
                worst_ahsmc = worst_ahsmc.max(theta);
            }
        }
    }
    let _ = writeln!(
        goals,
        "- Fast mode max abs θ error ≤ {FAST_THETA_ERROR_GOAL:e} rad against the reference, \
         ahsmc, paper-nominal and paper-disturbed: {worst_ahsmc:.2e} rad: {}",
        verdict(worst_ahsmc <= FAST_THETA_ERROR_GOAL)
    );
    Ok(())
}

/// 20×20 grids of paper-disturbed on every core, both modes; their goals.
fn grids(
    setup: &Setup,
    options: &SimOptions,
    out: &mut String,
    goals: &mut String,
) -> Result<(), String> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let disturbed = load(&options.config, "paper-disturbed")?;
    let _ = writeln!(
        out,
        "\n## 20×20 grid of paper-disturbed (20 s runs), m_b_scale=0.6:2.5:0.1 × \
         force_scale=0:4.75:0.25, {threads} threads\n"
    );
    let _ = writeln!(
        out,
        "| controller | mode | wall time (s) | runs up | steps/s, all threads |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| e.to_string())?;
    for &kind in ControllerKind::ALL {
        for accuracy in [PlantAccuracy::Reference, PlantAccuracy::Fast] {
            let sweep = Sweep {
                scenario: disturbed.clone().with_accuracy(accuracy),
                params: vec![
                    SweepParam::parse("m_b_scale=0.6:2.5:0.1").map_err(|e| e.to_string())?,
                    SweepParam::parse("force_scale=0:4.75:0.25").map_err(|e| e.to_string())?,
                ],
                controllers: vec![kind],
                nominal: setup.robot,
                gains: setup.gains,
            };
            let start = Instant::now();
            let cells = pool
                .install(|| sweep.run(&AtomicUsize::new(0)))
                .map_err(|e| e.to_string())?;
            let wall = start.elapsed().as_secs_f64();
            let up = cells.iter().filter(|c| !c.fell()).count();
            let steps: f64 = cells
                .iter()
                .map(|c| {
                    c.summary
                        .fell_at_s
                        .map_or(disturbed.steps() as f64, |t| t * 1e3 + 1.0)
                })
                .sum();
            let _ = writeln!(
                out,
                "| {kind} | {} | {wall:.2} | {up} of {} | {:.0} |",
                accuracy.name(),
                cells.len(),
                steps / wall
            );
            let _ = writeln!(
                goals,
                "- 20×20 grid of 20 s runs under {GRID_GOAL_S} s on {threads} cores, {kind}, \
                 {}: {wall:.2} s: {}",
                accuracy.name(),
                verdict(wall < GRID_GOAL_S)
            );
        }
    }
    Ok(())
}

fn settled_scenario(seconds: f64) -> Result<Scenario, String> {
    Scenario::parse(
        "settled.toml",
        &format!("duration_s = {seconds}\n[initial]\ntheta = 0.05\n"),
    )
    .map_err(|e| e.to_string())
}

/// CPU ns per step over the first 2 s and the last 10 s of `scenario`, the subnormal numbers in
/// its records, and its last state.
fn settled_windows(
    setup: &Setup,
    scenario: &Scenario,
    kind: ControllerKind,
) -> (f64, f64, usize, [f64; 6]) {
    const CHUNK: u64 = 1000;
    let steps = scenario.steps();
    let mut stamps = Vec::with_capacity((steps / CHUNK + 2) as usize);
    let mut subnormal = 0usize;
    let mut last = [0.0; 6];
    let mut c = setup.controller(kind);
    closed_loop::drive(scenario, &setup.robot, &mut c, |s| {
        if s.step % CHUNK == 0 {
            stamps.push(thread_cpu_ns());
        }
        let r = s.record;
        subnormal += r
            .state
            .iter()
            .chain([r.currents.left_a, r.currents.right_a].iter())
            .filter(|v| v.is_subnormal())
            .count();
        last = r.state;
    })
    .expect("scenario runs");
    let per_step = |from: usize, to: usize| {
        (stamps[to] - stamps[from]) as f64 / ((to - from) as u64 * CHUNK) as f64
    };
    let n = stamps.len() - 1;
    (
        per_step(0, 2.min(n)),
        per_step(n.saturating_sub(10), n),
        subnormal,
        last,
    )
}
