//! Balancing through the real-robot chain: `balanced` ⇄ `balance-odrive` ⇄ emulated ODrive
//! axes and IIO IMU (`balance-plant --mode hardware`), for every controller on both paper
//! scenarios, beside the full-state run of the same scenario and controller, so the cost of
//! real sensing (gyro bias and noise, encoder quantisation, the accelerometer's own motion,
//! the 1 kHz IMU and CAN) is a number; and the driver's estimate against the emulator's truth.
//!
//! Its own test binary: each run is three real processes at 1 kHz, and cargo runs test
//! binaries one after another, so the watchdog tests cannot starve these of CPU. Within it the
//! chains take turns ([`one_at_a_time`]): with three at once on two cores, the machine once
//! stalled an emulator and its driver together for 11 ms, and the driver did what it must
//! with encoders older than `loop.sensor_timeout_ms` (10 ms): it stopped the axes and ended
//! its session, and the robot fell. The full-state runs, plain computation, go on beside the
//! next chain.

use std::sync::Mutex;
use std::time::Duration;

use balance_control::config::{load_gains, load_robot, LoadedGains};
use balance_control::model::idx;
use balance_control::{AnyController, ControllerKind};
use balance_plant::closed_loop::{self, has_fallen, ClosedLoopRun};
use balance_plant::metrics::Metrics;
use balance_plant::scenario::Scenario;
use balance_plant::trajectory_csv::read_trajectory;
use balance_tests::hardware::{Chain, Faults, Finished, Hardware, ENGAGED};
use balance_tests::{config_file, one_at_a_time, read_csv, Namespace, BUILD, EVENT_LOOP};

/// Plant seconds after the release, as `scripts/hardware-demo` and the README's table run.
const SECONDS: f64 = 10.0;
/// The driver's `--seconds`: calibration (1 s), the hold until closed loop, the run, and
/// room; it ends earlier by itself once the emulator is gone (stale sensors).
const DRIVER_SECONDS: f64 = SECONDS + 8.0;
/// Threads of the comparison: one runs a chain while the other computes a full-state run.
const THREADS: usize = 2;

const SCENARIOS: [&str; 2] = ["paper-nominal.toml", "paper-disturbed.toml"];

/// Runs the chain for `controller` on `scenario` and checks what every balancing run must
/// show: the robot stayed up, the daemon balanced once, the driver engaged once.
fn run_chain(test: &str, controller: &str, scenario: &str) -> (Namespace, Finished) {
    let _turn = one_at_a_time();
    let ns = Namespace::new(test);
    let hw = Hardware::new(&ns, &Faults::default());
    let config = ns.daemon_config(controller, EVENT_LOOP);
    let chain = Chain::start(&ns, hw, &config, scenario, SECONDS, DRIVER_SECONDS, &[]);
    let done = chain.finish(&ns, Duration::from_secs(1));
    assert_eq!(done.emulator_exit, Some(0), "{}", done.logs());
    assert_eq!(done.driver_exit, Some(0), "{}", done.logs());
    assert!(
        done.stayed_up(),
        "{controller} on {scenario}: the robot fell\n{}",
        done.logs()
    );
    assert_eq!(done.daemon_entered("Balancing"), 1, "{}", done.logs());
    assert_eq!(done.driver_entered("Engaging"), 1, "{}", done.logs());
    assert_eq!(done.driver_entered("Engaged"), 1, "{}", done.logs());
    (ns, done)
}

fn scenario(file: &str) -> Scenario {
    let mut s = Scenario::load(&config_file(&format!("scenarios/{file}"))).unwrap();
    s.duration_ns = (SECONDS * 1e9) as u64;
    s
}

/// The metrics of the emulator's true trajectory, scored against the reference the daemon
/// commanded. The emulator's own x_d and ψ_d start at its release, which comes when both axes
/// report closed loop, some 10 ms after the daemon started balancing (and its reference) on
/// the driver's first sample: against a 1 Hz ψ_d of 0.1 rad that offset alone reads as about
/// 6 mrad RMS of "tracking error". So each record takes x_d and ψ_d from the daemon's newest
/// cycle at or before the emulator's period, on CLOCK_MONOTONIC.
fn hardware_metrics(
    ns: &Namespace,
    done: &Finished,
    kind: ControllerKind,
    scenario: &Scenario,
) -> Metrics {
    let mut records = read_trajectory(&done.hw.trajectory).unwrap();
    let (header, rows) = read_csv(&ns.path("cycles.csv"));
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (stamp, x_d, psi_d) = (col("stamp_ns"), col("x_d"), col("psi_d"));
    let mut cycles: Vec<(u64, f64, f64)> = rows
        .iter()
        .filter_map(|r| {
            Some((
                r[stamp].parse().ok()?,
                r[x_d].parse().ok()?,
                r[psi_d].parse().ok()?,
            ))
        })
        .collect();
    cycles.sort_by_key(|c| c.0);
    let released: Vec<_> = done
        .hw
        .truth()
        .into_iter()
        .filter(|t| !t.t_s.is_nan())
        .collect();
    assert_eq!(
        released.len(),
        records.len(),
        "one truth row per trajectory row"
    );
    for (record, truth) in records.iter_mut().zip(&released) {
        let at = cycles.partition_point(|c| c.0 <= truth.mono_ns);
        if let Some(&(_, x, psi)) = at.checked_sub(1).map(|i| &cycles[i]) {
            record.x_d = x;
            record.psi_d = psi;
        }
    }
    let fell_at_s = records.last().filter(|r| has_fallen(&r.state)).map(|r| r.t);
    let run = ClosedLoopRun {
        controller: kind.name(),
        records,
        fell_at_s,
    };
    Metrics::of(&run, scenario)
}

/// The same scenario and controller with the true state fed back (balance-sim's run).
fn full_state_metrics(kind: ControllerKind, scenario: &Scenario) -> Metrics {
    let nominal = load_robot(&config_file("robot.toml")).unwrap();
    let LoadedGains { gains, .. } =
        load_gains(&config_file("gains/default.toml"), &nominal).unwrap();
    let mut controller = AnyController::build(kind, nominal, &gains).unwrap();
    let run = closed_loop::run(scenario, &nominal, &mut controller).unwrap();
    Metrics::of(&run, scenario)
}

fn cell(v: Option<f64>, scale: f64, unit: &str) -> String {
    v.map_or_else(
        || "never".to_owned(),
        |v| format!("{:.3} {unit}", v * scale),
    )
}

#[test]
fn balances_through_the_chain_every_controller_both_scenarios() {
    let jobs: Vec<(ControllerKind, &str)> = SCENARIOS
        .iter()
        .flat_map(|s| ControllerKind::ALL.iter().map(move |k| (*k, *s)))
        .collect();
    let queue = Mutex::new(jobs.clone().into_iter().enumerate());
    let results = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..THREADS {
            scope.spawn(|| loop {
                let Some((i, (kind, file))) = queue.lock().unwrap().next() else {
                    return;
                };
                let name = format!("hw-{}-{}", kind.name(), &file[6..file.len() - 5]);
                let (ns, done) = run_chain(&name, kind.name(), file);
                let s = scenario(file);
                let hardware = hardware_metrics(&ns, &done, kind, &s);
                let full = full_state_metrics(kind, &s);
                // The chain's logs go with its numbers: a bound that fails names what the
                // daemon, the driver and the emulator saw (stops, overruns, late periods).
                let logs = done.logs();
                results
                    .lock()
                    .unwrap()
                    .push((i, kind, file, hardware, full, logs));
            });
        }
    });
    let mut results = results.into_inner().unwrap();
    results.sort_by_key(|r| r.0);
    println!(
        "hardware (daemon + balance-odrive + emulated ODrive/IIO, {BUILD}) vs full state, \
         {SECONDS} s:"
    );
    println!(
        "| scenario | controller | x settling (2 cm) hw / full | max |θ| hw / full | ψ RMS after \
         2 s hw / full |"
    );
    println!("|---|---|---|---|---|");
    for (_, kind, file, hw, full, _) in &results {
        println!(
            "| {} | {} | {} / {} | {} / {} | {} / {} |",
            file.trim_end_matches(".toml"),
            kind.name(),
            cell(hw.x_settling_time_s, 1.0, "s"),
            cell(full.x_settling_time_s, 1.0, "s"),
            cell(Some(hw.theta_max_abs_rad), 1e3, "mrad"),
            cell(Some(full.theta_max_abs_rad), 1e3, "mrad"),
            cell(hw.psi_rms_after_2s_rad, 1e3, "mrad"),
            cell(full.psi_rms_after_2s_rad, 1e3, "mrad"),
        );
    }
    assert_eq!(results.len(), jobs.len());
    for (_, kind, file, hw, _, logs) in &results {
        assert!(!hw.fell, "{} on {file} fell\n{logs}", kind.name());
        // Far inside the fall limit (π/2) and the daemon's fall angle: the chain balanced,
        // it did not merely not fall yet.
        assert!(
            hw.theta_max_abs_rad < 0.5,
            "{} on {file}: max |θ| {} rad\n{logs}",
            kind.name(),
            hw.theta_max_abs_rad
        );
    }
}

/// RMS and max of |e| over `errors`.
fn rms_max(errors: &[f64]) -> (f64, f64) {
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    (rms, errors.iter().fold(0.0, |m: f64, e| m.max(e.abs())))
}

#[test]
fn the_estimate_follows_the_emulators_truth_while_balancing() {
    // The disturbed scenario: the push at 5 s and the heavier body excite every state.
    let (_ns, done) = run_chain("hw-estimator", "ahsmc", "paper-disturbed.toml");
    let truth = done.hw.truth();
    let estimates = done.hw.estimates();
    // Each estimate the driver published while engaged, against the newest true state at or
    // before it on CLOCK_MONOTONIC (the emulator's period that produced the sensor readings
    // the estimate could have seen).
    let mut errors: [Vec<f64>; 4] = Default::default();
    let columns = [idx::THETA, idx::THETA_DOT, idx::X, idx::PSI];
    for e in estimates
        .iter()
        .filter(|e| e.published && e.engagement == ENGAGED)
    {
        let at = truth.partition_point(|t| t.mono_ns <= e.mono_ns);
        let Some(t) = at.checked_sub(1).map(|i| &truth[i]) else {
            continue;
        };
        if t.t_s.is_nan() {
            continue; // still held: the body is not yet free.
        }
        for (k, &c) in columns.iter().enumerate() {
            errors[k].push(e.state[c] - t.state[c]);
        }
    }
    let n = errors[0].len();
    assert!(
        n > 8_000,
        "only {n} published estimates while engaged over the 10 s: {}",
        done.logs()
    );
    // Bounds: about 3× the worst of five runs of this test on a loaded 2-core machine (RMS
    // θ 0.22 mrad, θ̇ 1.0 mrad/s, x 0.04 mm, ψ 0.19 mrad; max θ 0.84 mrad, θ̇ 4.6 mrad/s,
    // x 1.5 mm, ψ 5.1 mrad), so that a loaded machine passes and a broken estimator (a sign,
    // a missing rθ term, an uncorrected gyro bias of 3 mrad/s) does not.
    let names = ["θ (rad)", "θ̇ (rad/s)", "x (m)", "ψ (rad)"];
    let bounds = [
        (0.001, 0.003),
        (0.003, 0.015),
        (0.0005, 0.005),
        (0.001, 0.015),
    ];
    println!("estimator error over {n} published estimates (ahsmc, paper-disturbed, {BUILD}):");
    let mut failures = Vec::new();
    for k in 0..4 {
        let (rms, max) = rms_max(&errors[k]);
        println!("  {:<12} RMS {rms:.5}  max {max:.5}", names[k]);
        let (rms_bound, max_bound) = bounds[k];
        if rms > rms_bound || max > max_bound {
            failures.push(format!(
                "{}: RMS {rms:.5} (bound {rms_bound}), max {max:.5} (bound {max_bound})",
                names[k]
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("; "));
}
