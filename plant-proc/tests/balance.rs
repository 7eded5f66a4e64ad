//! The shipped scenarios with the shipped gains, run in-process: the defaults balance and
//! recover, the paper's gains fall, and every shipped scenario file loads.

use balance_control::config::parse_gains;
use balance_control::gains::GainSet;
use balance_control::ControllerKind;
use balance_plant::closed_loop::ClosedLoopRun;
use balance_plant::metrics::Metrics;
use balance_plant::scenario::Scenario;

mod common;
use common::{config, run_controller, shipped_gains, shipped_robot};

fn gains(file: &str) -> GainSet {
    shipped_gains(file, &shipped_robot())
}

fn run(scenario: &str, kind: ControllerKind, gains: &GainSet) -> (Scenario, ClosedLoopRun) {
    let scenario = Scenario::load(&config(scenario)).unwrap();
    let run = run_controller(&scenario, shipped_robot(), kind, gains);
    (scenario, run)
}

fn assert_balances_nominal(kind: ControllerKind) {
    let (scenario, run) = run(
        "scenarios/paper-nominal.toml",
        kind,
        &gains("gains/default.toml"),
    );
    let m = Metrics::of(&run, &scenario);
    assert!(!m.fell, "{kind} fell at {:?}", m.fell_at_s);
    assert_eq!(run.records.len() as u64, scenario.steps());
    assert!(
        m.x_settling_time_s.is_some(),
        "{kind}: x never settles: {m:?}"
    );
    let psi_rms = m.psi_rms_after_2s_rad.unwrap();
    assert!(psi_rms < 1e-3, "{kind}: ψ RMS {psi_rms} rad");
}

fn assert_recovers_from_the_disturbance(kind: ControllerKind) {
    let (scenario, run) = run(
        "scenarios/paper-disturbed.toml",
        kind,
        &gains("gains/default.toml"),
    );
    let m = Metrics::of(&run, &scenario);
    assert!(!m.fell, "{kind} fell at {:?}", m.fell_at_s);
    let d = m.disturbance.expect("the scenario has a pulse");
    assert_eq!(d.start_s, 5.0);
    assert!(d.recovery_time_s.is_some(), "{kind} never recovers: {d:?}");
}

#[test]
fn ahsmc_balances_paper_nominal() {
    assert_balances_nominal(ControllerKind::Ahsmc);
}

#[test]
fn hsmc_balances_paper_nominal() {
    assert_balances_nominal(ControllerKind::Hsmc);
}

#[test]
fn lqr_balances_paper_nominal() {
    assert_balances_nominal(ControllerKind::Lqr);
}

#[test]
fn ahsmc_recovers_in_paper_disturbed() {
    assert_recovers_from_the_disturbance(ControllerKind::Ahsmc);
}

#[test]
fn hsmc_recovers_in_paper_disturbed() {
    assert_recovers_from_the_disturbance(ControllerKind::Hsmc);
}

#[test]
fn lqr_recovers_in_paper_disturbed() {
    assert_recovers_from_the_disturbance(ControllerKind::Lqr);
}

#[test]
fn every_default_controller_stays_up_with_noise_and_delay() {
    let gains = gains("gains/default.toml");
    for &kind in ControllerKind::ALL {
        let (scenario, run) = run("scenarios/noisy-delayed.toml", kind, &gains);
        let m = Metrics::of(&run, &scenario);
        assert!(!m.fell, "{kind} fell at {:?}", m.fell_at_s);
        assert!(m.x_settling_time_s.is_some(), "{kind}: {m:?}");
    }
}

#[test]
fn the_papers_gains_fall_in_paper_nominal() {
    let gains = gains("gains/paper.toml");
    for kind in [ControllerKind::Hsmc, ControllerKind::Ahsmc] {
        let (_, run) = run("scenarios/paper-nominal.toml", kind, &gains);
        let fell_at = run.fell_at_s.unwrap_or_else(|| panic!("{kind} stayed up"));
        let last = run.records.last().unwrap();
        assert_eq!(last.t, fell_at);
        assert!(
            !last.state[2].is_finite() || last.state[2].abs() > core::f64::consts::FRAC_PI_2,
            "{kind}: {last:?}"
        );
    }
}

#[test]
fn the_papers_gains_without_the_override_are_refused() {
    let path = config("gains/paper.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let strict: String = text
        .lines()
        .filter(|line| !line.trim_start().starts_with("allow_unstable_surface"))
        .map(|line| format!("{line}\n"))
        .collect();
    assert_ne!(strict, text, "the override line was not found");
    let err = parse_gains("paper-strict.toml", &strict, &shipped_robot()).unwrap_err();
    let message = err.to_string();
    for expected in [
        "paper-strict.toml",
        "lambda1 = 3",
        "beta1 = 0.1",
        "c1 = 5",
        "c2 = 0.01",
        "roots",
        "beta1/lambda1 > g1/|g2|",
        "c2 > c1 > 0",
    ] {
        assert!(
            message.contains(expected),
            "missing {expected:?} in: {message}"
        );
    }
}

#[test]
fn every_shipped_scenario_loads() {
    let dir = config("scenarios");
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let scenario = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert!(scenario.steps() > 0);
            names.push(path.file_name().unwrap().to_string_lossy().into_owned());
        }
    }
    names.sort();
    assert_eq!(
        names,
        [
            "noisy-delayed.toml",
            "paper-disturbed.toml",
            "paper-nominal.toml",
            "short.toml"
        ]
    );
}

#[test]
fn the_shipped_scenarios_say_what_they_promise() {
    let nominal_scenario = Scenario::load(&config("scenarios/paper-nominal.toml")).unwrap();
    assert_eq!(nominal_scenario.duration_ns, 20_000_000_000);
    assert!(nominal_scenario.disturbances.is_empty());
    let disturbed = Scenario::load(&config("scenarios/paper-disturbed.toml")).unwrap();
    let truth = disturbed.true_robot(&shipped_robot());
    assert!((truth.m_b - 1.3 * shipped_robot().m_b).abs() < 1e-12);
    assert_eq!(disturbed.disturbances.len(), 1);
    assert_eq!(disturbed.disturbances[0].force, [10.0, 2.0, 0.5]);
    assert_eq!(
        (
            disturbed.disturbances[0].start_ns,
            disturbed.disturbances[0].end_ns
        ),
        (5_000_000_000, 5_500_000_000)
    );
    let noisy = Scenario::load(&config("scenarios/noisy-delayed.toml")).unwrap();
    assert_eq!(noisy.delay_periods, 1);
    assert!(noisy.noise.std.iter().all(|s| *s > 0.0));
}
