//! `balance-report`: the figures of one closed-loop run: DIR/trajectory.png from the plant's
//! trajectory CSV and DIR/latency.png from the daemon's `--hlog` interval log.
//!
//! The figures explain themselves when told what ran: `--scenario` shades its disturbance
//! pulses and names it, `--record` (the daemon's) shades where the daemon stood in SafeStop or
//! Fault, and `--config` (the daemon's) names the controller and draws its deadline budget.
//! Titles say what ran (scenario, controller, duration), never a file path.
//!
//! The dashed references are the daemon's own with `--record` (its x_d and ψ_d of every cycle
//! it balanced, each cycle where the record's cycles are placed), and the trajectory's (the
//! scenario's at the plant's simulated time) without it. They differ on a loaded machine: the
//! daemon evaluates the reference at the samples' stamps, and a plant that runs late skips
//! ahead on that clock, so the scenario's reference would lag the one the daemon tracked.
//!
//! A run on emulated hardware (`balance-plant --mode hardware` + `balance-odrive`) adds
//! DIR/estimate.png with `--estimate` (the driver's `--estimate-log`) and `--truth` (the
//! emulator's `--hardware-log DIR/truth.csv`): θ, θ̇, x and ψ as the driver estimated them
//! over the truth, with the error. The truth also places the record's cycles: there the
//! driver's seq numbers count its own samples from its calibration on, not plant steps, so
//! each cycle goes where its stamp meets the truth's CLOCK_MONOTONIC.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use balance_bench::estimate::{join, plot_estimate, read_estimate, summary_line};
use balance_bench::hist::read_interval_log;
use balance_bench::plot::{
    latency_text, plot_percentiles_with_limit, plot_trajectory, pulse_spans, record_reference,
    stop_spans, Limit, Reference, Series, Span,
};
use balance_control::ControllerKind;
use balance_plant::daemon_record::{read_record_csv, Record, RecordedCycle};
use balance_plant::hardware::truth_log::{self, TruthRow};
use balance_plant::scenario::Scenario;
use balance_plant::trajectory_csv::read_trajectory;
use balanced::config::DaemonConfig;
use balanced::stats::Stage;
use clap::Parser;
use hdrhistogram::Histogram;

/// Trajectory and latency figures of a closed-loop run
#[derive(Parser, Debug)]
#[command(name = "balance-report", version)]
struct Args {
    /// The plant's trajectory CSV (`balance-plant --out`, or `balance-sim run`'s).
    #[arg(long, value_name = "CSV")]
    trajectory: PathBuf,
    /// The daemon's interval log (`balanced --hlog`).
    #[arg(long, value_name = "FILE")]
    hlog: PathBuf,
    /// Where trajectory.png and latency.png go (created if missing).
    #[arg(long, value_name = "DIR")]
    out_dir: PathBuf,
    /// The run's name in the trajectory legend.
    #[arg(long, default_value = "balanced + balance-plant")]
    label: String,
    /// The daemon's record of the run (`balanced --record FILE.csv`): the cycles it spent in
    /// SafeStop or Fault are shaded on trajectory.png, named by their cause, and the dashed
    /// x_d and ψ_d are the reference the daemon tracked instead of the trajectory's.
    #[arg(long, value_name = "CSV")]
    record: Option<PathBuf>,
    /// The scenario the plant ran: its disturbance pulses are shaded on trajectory.png, and
    /// its name is in both titles.
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// The daemon's config file: its controller is in both titles, and its
    /// `loop.deadline_budget_us` is drawn across latency.png.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The controller that ran, when it is not the config's (`balanced --controller`).
    #[arg(long, value_parser = controller_names())]
    controller: Option<String>,
    /// The deadline budget to draw, us (1..=1000000), when it is not the config's
    /// (`--set loop.deadline_budget_us=…`).
    #[arg(long, value_name = "US", value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    budget_us: Option<u64>,
    /// balance-odrive's estimate log (`--estimate-log FILE`): with `--truth`, DIR/estimate.png
    /// draws θ, θ̇, x and ψ as the driver estimated them over the truth, with the error's RMS.
    #[arg(long, value_name = "CSV", requires = "truth")]
    estimate: Option<PathBuf>,
    /// The emulated hardware's truth (`balance-plant --mode hardware --hardware-log DIR`:
    /// DIR/truth.csv). Places `--record`'s cycles by their stamps on CLOCK_MONOTONIC instead
    /// of by seq, which counts the driver's samples, not the plant's steps.
    #[arg(long, value_name = "CSV")]
    truth: Option<PathBuf>,
}

/// `--controller`'s values: the names of balance-control's registry.
fn controller_names() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(ControllerKind::ALL.iter().map(|k| k.name()))
}

fn main() -> ExitCode {
    let args = match Args::try_parse() {
        Ok(args) => args,
        Err(err) => {
            let line = balance_client::usage::clap_error_line(err, "balance-report");
            eprintln!("balance-report: {line}");
            return ExitCode::from(2);
        }
    };
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("balance-report: {message}");
            ExitCode::from(2)
        }
    }
}

/// The scenario's name: its file's stem ("paper-nominal"), as the shipped files are named.
fn scenario_name(path: &Path) -> String {
    path.file_stem().map_or_else(
        || path.display().to_string(),
        |s| s.to_string_lossy().into_owned(),
    )
}

/// A run's length, s: its rows times its period (the first two rows' spacing), so that a
/// 10 s run at 1 kHz, whose last row is at 9.999 s, says 10 s.
fn duration_s(times: &[f64]) -> f64 {
    match times {
        [] => 0.0,
        [only] => *only,
        [first, second, ..] => times.len() as f64 * (second - first),
    }
}

/// "paper-nominal, ahsmc, 10.0 s": what ran, from what the report was told.
fn what_ran(scenario: Option<&str>, controller: Option<&str>, duration_s: f64) -> String {
    scenario
        .into_iter()
        .chain(controller)
        .map(str::to_string)
        .chain(std::iter::once(format!("{duration_s:.1} s")))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Where a record's cycles go on the trajectory's time axis: balance-plant publishes step k as
/// sample seq k + 1 (in lockstep its probes take the first few seqs, a few periods' offset), so
/// a cycle of the plant's session is at (seq − 1) · T whatever its wall-clock stamp says. The
/// stamps would not do: a plant that was stopped or starved is late on the wall clock, never
/// in its own time, and in lockstep the run goes faster than the wall clock. The plant's
/// session is the record's last one (a daemon may have served an earlier plant before it).
struct PlantTime {
    session_id: Option<u64>,
    period_s: f64,
}

impl PlantTime {
    fn new(record: &Record, times: &[f64]) -> PlantTime {
        PlantTime {
            session_id: record.cycles().last().map(|c| c.session_id),
            period_s: match times {
                [first, second, ..] => second - first,
                _ => 0.0,
            },
        }
    }

    fn of(&self, cycle: &RecordedCycle) -> Option<f64> {
        (Some(cycle.session_id) == self.session_id)
            .then(|| cycle.seq.saturating_sub(1) as f64 * self.period_s)
    }

    /// Warns when the record's last cycle is not near the trajectory's end: the record is then
    /// of another run, or this trajectory is not balance-plant's.
    fn check(&self, record: &Record, trajectory_s: f64) {
        let Some(last) = record.cycles().last().and_then(|c| self.of(c)) else {
            return;
        };
        if (last - trajectory_s).abs() > 0.05 + 0.05 * trajectory_s {
            eprintln!(
                "balance-report: warning: the record's last cycle is at t = {last:.3} s of the \
                 plant (seq − 1 periods) but the trajectory is {trajectory_s:.3} s long; is \
                 --record the record of this run?"
            );
        }
    }
}

/// Where a record's cycles go when the plant ran behind emulated hardware: at the plant time
/// of the newest truth row at or before the cycle's stamp (both CLOCK_MONOTONIC on this
/// host). A cycle before the release (the driver publishes while the emulator still holds
/// the body), or more than two plant periods after the last truth row, is left out. Only
/// the record's last driver session is placed, as with [`PlantTime`].
struct TruthTime {
    session_id: Option<u64>,
    /// Released truth rows: (mono_ns, t_s).
    released: Vec<(u64, f64)>,
    max_age_ns: u64,
}

impl TruthTime {
    fn new(record: &Record, truth: &[TruthRow]) -> TruthTime {
        let released: Vec<(u64, f64)> = truth
            .iter()
            .filter(|r| r.t_s.is_finite())
            .map(|r| (r.mono_ns, r.t_s))
            .collect();
        let max_age_ns = match released.as_slice() {
            [first, second, ..] => 2 * second.0.saturating_sub(first.0),
            _ => 0,
        };
        TruthTime {
            session_id: record.cycles().last().map(|c| c.session_id),
            released,
            max_age_ns,
        }
    }

    fn of(&self, cycle: &RecordedCycle) -> Option<f64> {
        if Some(cycle.session_id) != self.session_id {
            return None;
        }
        let n = self
            .released
            .partition_point(|(mono, _)| *mono <= cycle.stamp_ns);
        let (mono, t_s) = *self.released.get(n.checked_sub(1)?)?;
        (cycle.stamp_ns - mono <= self.max_age_ns).then_some(t_s)
    }
}

/// How the record's cycles are placed on the trajectory's time axis: by seq for
/// balance-plant's own sessions, by stamp against the truth for emulated hardware.
enum RecordTime {
    Plant(PlantTime),
    Truth(TruthTime),
}

impl RecordTime {
    fn of(&self, cycle: &RecordedCycle) -> Option<f64> {
        match self {
            RecordTime::Plant(p) => p.of(cycle),
            RecordTime::Truth(t) => t.of(cycle),
        }
    }
}

/// The dashed reference of trajectory.png: the daemon's from `record`, placed by
/// `record_time`; `None` (the trajectory's own, said on stderr) when the record holds none
/// that the daemon tracked in the placed cycles.
fn daemon_reference(record: &Record, record_time: &RecordTime) -> Option<Reference> {
    let reference = record_reference(record, |cycle| record_time.of(cycle));
    if reference.x_d.is_empty() {
        eprintln!(
            "balance-report: warning: {} holds no reference the daemon tracked in this run; the \
             dashed x_d and ψ_d are the trajectory's (the scenario's at the plant's time)",
            record.file
        );
        return None;
    }
    Some(reference)
}

/// The deadline budget drawn across latency.png: `--budget-us` when given, else the
/// config's, with the control period beside it so that the headroom can be read off.
fn deadline_budget(budget_us: Option<u64>, config: Option<&DaemonConfig>) -> Option<Limit> {
    match (budget_us, config) {
        (Some(us), _) => Some(Limit {
            value_ns: us * 1000,
            label: format!("deadline budget {} (--budget-us)", latency_text(us as f64)),
        }),
        (None, Some(config)) => {
            let lp = &config.control_loop;
            Some(Limit {
                value_ns: lp.deadline_budget_ns,
                label: format!(
                    "deadline budget {} (loop.deadline_budget_us; the control period is {})",
                    latency_text(lp.deadline_budget_ns as f64 / 1e3),
                    latency_text(lp.period_ns() as f64 / 1e3)
                ),
            })
        }
        (None, None) => None,
    }
}

/// What trajectory.png draws over the trajectory: the scenario's pulses and the daemon's
/// stops shaded, and the daemon's reference dashed (`None`: the trajectory's own). The
/// record's cycles are placed by the truth's clock when there is one, else on the plant's
/// time (`times`, the trajectory's, `length_s` long).
fn trajectory_overlays(
    scenario: Option<&Scenario>,
    record: Option<&Record>,
    truth: Option<&[TruthRow]>,
    times: &[f64],
    length_s: f64,
) -> (Vec<Span>, Option<Reference>) {
    let mut spans: Vec<Span> = scenario.map(pulse_spans).unwrap_or_default();
    let mut reference = None;
    if let Some(record) = record {
        let record_time = match truth {
            Some(truth) => RecordTime::Truth(TruthTime::new(record, truth)),
            None => {
                let plant_time = PlantTime::new(record, times);
                plant_time.check(record, length_s);
                RecordTime::Plant(plant_time)
            }
        };
        spans.extend(stop_spans(record, |cycle| record_time.of(cycle)));
        reference = daemon_reference(record, &record_time);
    }
    (spans, reference)
}

/// The curves of latency.png: the daemon's stages in its report order, then any other tag
/// the log carries.
fn stage_series(histograms: &BTreeMap<String, Histogram<u64>>) -> Vec<Series<'_>> {
    let mut series = Vec::new();
    for stage in Stage::ALL {
        if let Some(h) = histograms.get(stage.name()) {
            series.push(Series {
                label: stage.name().to_string(),
                histogram: h,
                dashed: false,
            });
        }
    }
    for (tag, h) in histograms {
        if !Stage::ALL.iter().any(|s| s.name() == tag) {
            series.push(Series {
                label: if tag.is_empty() {
                    "untagged".into()
                } else {
                    tag.clone()
                },
                histogram: h,
                dashed: false,
            });
        }
    }
    series
}

/// Draws DIR/estimate.png from the driver's estimate log `estimate` over `truth` and prints
/// the error summary; returns the figure's path.
fn estimate_figure(
    estimate: &Path,
    truth: &[TruthRow],
    out_dir: &Path,
    ran: &str,
) -> Result<PathBuf, String> {
    let estimates = read_estimate(estimate).map_err(|e| format!("--estimate: {e}"))?;
    let joined = join(&estimates, truth);
    let estimate_png = out_dir.join("estimate.png");
    plot_estimate(
        &estimate_png,
        &format!("estimate (dashed) against the truth (solid): {ran}"),
        &joined,
    )
    .map_err(|e| e.to_string())?;
    println!("{}", summary_line(&joined));
    Ok(estimate_png)
}

/// The file an optional flag names, loaded by `load` when the flag was given; an error names
/// the flag, so that it says which of the files did not load.
fn load_given<T, E: std::fmt::Display>(
    path: Option<&Path>,
    flag: &str,
    load: impl FnOnce(&Path) -> Result<T, E>,
) -> Result<Option<T>, String> {
    path.map(load)
        .transpose()
        .map_err(|e| format!("{flag}: {e}"))
}

fn run(args: &Args) -> Result<(), String> {
    std::fs::create_dir_all(&args.out_dir)
        .map_err(|e| format!("{}: cannot create: {e}", args.out_dir.display()))?;
    let scenario = load_given(args.scenario.as_deref(), "--scenario", Scenario::load)?;
    let config = load_given(args.config.as_deref(), "--config", DaemonConfig::load)?;
    let record = load_given(args.record.as_deref(), "--record", read_record_csv)?;
    let controller = args
        .controller
        .clone()
        .or_else(|| config.as_ref().map(|c| c.controller.name().to_string()));
    let budget = deadline_budget(args.budget_us, config.as_ref());

    let times: Vec<f64> = read_trajectory(&args.trajectory)
        .map_err(|e| format!("--trajectory: {e}"))?
        .iter()
        .map(|r| r.t)
        .collect();
    let length_s = duration_s(&times);
    let name = args.scenario.as_deref().map(scenario_name);
    let ran = what_ran(name.as_deref(), controller.as_deref(), length_s);

    let truth = load_given(args.truth.as_deref(), "--truth", truth_log::read)?;

    let (spans, reference) = trajectory_overlays(
        scenario.as_ref(),
        record.as_ref(),
        truth.as_deref(),
        &times,
        length_s,
    );
    let trajectory_png = args.out_dir.join("trajectory.png");
    plot_trajectory(
        &args.trajectory,
        &trajectory_png,
        &format!("closed loop over iceoryx2: {ran}"),
        &args.label,
        &spans,
        reference.as_ref(),
    )
    .map_err(|e| e.to_string())?;

    let histograms = read_interval_log(&args.hlog).map_err(|e| e.to_string())?;
    let latency_png = args.out_dir.join("latency.png");
    plot_percentiles_with_limit(
        &latency_png,
        &format!("latency per stage: {ran}"),
        &stage_series(&histograms),
        budget.as_ref(),
    )
    .map_err(|e| e.to_string())?;
    let mut figures = vec![trajectory_png, latency_png];
    if let (Some(estimate), Some(truth)) = (&args.estimate, &truth) {
        figures.push(estimate_figure(estimate, truth, &args.out_dir, &ran)?);
    }
    let names: Vec<String> = figures.iter().map(|f| f.display().to_string()).collect();
    println!("figures: {}", names.join(" "));
    Ok(())
}

#[cfg(test)]
#[path = "../record_fixture.rs"]
mod record_fixture;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn titles_say_what_ran() {
        assert_eq!(
            what_ran(Some("paper-nominal"), Some("ahsmc"), 10.0),
            "paper-nominal, ahsmc, 10.0 s"
        );
        assert_eq!(what_ran(None, None, 2.5), "2.5 s");
        let times: Vec<f64> = (0..10_000).map(|k| k as f64 * 1e-3).collect();
        assert!((duration_s(&times) - 10.0).abs() < 1e-9);
        assert_eq!(
            scenario_name(Path::new("config/scenarios/paper-disturbed.toml")),
            "paper-disturbed"
        );
    }

    #[test]
    fn the_dashed_reference_is_the_daemons_from_its_record_placed_on_the_plants_time() {
        use balance_client::Mode;
        use balance_plant::daemon_record::RecordRow;
        use std::f64::consts::TAU;
        let period_s = 1e-3;
        let times: Vec<f64> = (0..100).map(|k| k as f64 * period_s).collect();
        // The trajectory's reference (the scenario's at the plant's time k·T) and the
        // daemon's, which ran 20 periods ahead of it, as on a loaded machine.
        let scenario_psi_d = |t: f64| 0.1 * (TAU * t).sin();
        let lead_s = 20.0 * period_s;
        let daemon = |k: u64| {
            let t = k as f64 * period_s + lead_s;
            (0.5 * t, scenario_psi_d(t))
        };
        let cycle = |seq: u64, session_id: u64, mode: Mode, x_d: f64, psi_d: f64| {
            RecordRow::Cycle(RecordedCycle {
                x_d: Some(x_d),
                psi_d: Some(psi_d),
                mode: mode.code(),
                ..record_fixture::cycle(seq, session_id)
            })
        };
        // An earlier plant's session first, then this plant's: step k is seq k + 1, and the
        // daemon stood in SafeStop (recording zeros) on steps 40..50.
        let mut rows = vec![cycle(5, 2, Mode::Balancing, 9.0, 9.0)];
        for k in 0..100 {
            let (x_d, psi_d) = daemon(k);
            rows.push(match k {
                40..50 => cycle(k + 1, 3, Mode::SafeStop, 0.0, 0.0),
                _ => cycle(k + 1, 3, Mode::Balancing, x_d, psi_d),
            });
        }
        let record = Record {
            file: "cycles.csv".into(),
            rows,
        };
        let time = RecordTime::Plant(PlantTime::new(&record, &times));
        let Some(Reference { label, x_d, psi_d }) = daemon_reference(&record, &time) else {
            panic!("the record's reference is drawn");
        };
        assert_eq!(label, "x_d, ψ_d (daemon, from --record; dashed)");
        assert_eq!((x_d.len(), psi_d.len()), (100, 100), "one point per step");
        for (k, (&(t, x), &(t_psi, psi))) in (0..).zip(x_d.iter().zip(&psi_d)) {
            assert_eq!(
                (t, t_psi),
                (times[k as usize], times[k as usize]),
                "step {k}"
            );
            if (40..50).contains(&k) {
                assert!(
                    x.is_nan() && psi.is_nan(),
                    "step {k}: the stop breaks the line"
                );
                continue;
            }
            assert_eq!((x, psi), daemon(k), "step {k}: the record's value");
            // Not the trajectory's: the daemon's ψ_d leads it by 20 periods.
            assert!((psi - scenario_psi_d(t)).abs() > 1e-3, "step {k}");
        }

        // A record with no reference the daemon tracked (balance-plant's own) draws the
        // trajectory's.
        let mut plant_record = record.clone();
        for row in &mut plant_record.rows {
            if let RecordRow::Cycle(c) = row {
                (c.x_d, c.psi_d) = (None, None);
            }
        }
        let time = RecordTime::Plant(PlantTime::new(&plant_record, &times));
        assert_eq!(daemon_reference(&plant_record, &time), None);
    }

    #[test]
    fn a_hardware_runs_record_is_placed_by_its_stamps_against_the_truth() {
        use balance_plant::daemon_record::RecordRow;
        // The driver's seq 1 was published while the body was still held (stamp 1500, before
        // the release at 3000); seq 100 at 4200 is 1.2 periods after the truth row at plant
        // time 0.001; seq 101 at 9001 is long after the plant stopped at 5000.
        let cycle = |seq: u64, session_id: u64, stamp_ns: u64| {
            RecordRow::Cycle(RecordedCycle {
                stamp_ns,
                x_d: None,
                psi_d: None,
                ..record_fixture::cycle(seq, session_id)
            })
        };
        let record = Record {
            file: "cycles.csv".into(),
            rows: vec![
                cycle(7, 1, 3500),
                cycle(1, 2, 1500),
                cycle(100, 2, 4200),
                cycle(101, 2, 9001),
            ],
        };
        let truth: Vec<TruthRow> = [(2000, f64::NAN), (3000, 0.0), (4000, 0.001), (5000, 0.002)]
            .iter()
            .map(|&(mono_ns, t_s)| TruthRow {
                mono_ns,
                t_s,
                state: [0.0; 6],
            })
            .collect();
        let time = TruthTime::new(&record, &truth);
        let placed: Vec<Option<f64>> = record.cycles().map(|c| time.of(c)).collect();
        // Session 1 is not the record's last; the held-phase and the stale cycle have no time.
        assert_eq!(placed, [None, None, Some(0.001), None]);
    }
}
