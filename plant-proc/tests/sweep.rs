//! `balance-sim sweep`: the same CSV whatever the number of threads, each cell the run
//! `balance-sim run` would make of it, the pinned columns, and the CLI's files and errors.

use std::path::PathBuf;
use std::sync::atomic::AtomicUsize;

use balance_control::ControllerKind;
use balance_plant::metrics::Metrics;
use balance_plant::scenario::{PlantAccuracy, Scenario};
use balance_plant::sweep::{check_params, to_csv, Sweep, SweepParam};

mod common;
mod scenario_toml;
use common::{config, run_controller, shipped_gains, shipped_robot, sim};
use scenario_toml::ScenarioToml;

/// paper-disturbed cut to 3 s, the push earlier, with noise: every kind of key applies.
fn small() -> String {
    ScenarioToml {
        noise: "theta = 1e-3\nseed = 3",
        ..ScenarioToml::default()
    }
    .text()
}

fn sweep_of(params: &[&str], accuracy: PlantAccuracy) -> Sweep {
    let nominal = shipped_robot();
    let gains = shipped_gains("gains/default.toml", &nominal);
    let scenario = Scenario::parse("small.toml", &small())
        .unwrap()
        .with_accuracy(accuracy);
    let texts: Vec<String> = params.iter().map(|s| s.to_string()).collect();
    let params: Vec<SweepParam> = texts
        .iter()
        .map(|t| SweepParam::parse(t).unwrap())
        .collect();
    check_params(&scenario, &texts, &params, ControllerKind::ALL.len()).unwrap();
    Sweep {
        scenario,
        params,
        controllers: ControllerKind::ALL.to_vec(),
        nominal,
        gains,
    }
}

fn csv_on(threads: usize, sweep: &Sweep) -> String {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let cells = pool.install(|| sweep.run(&AtomicUsize::new(0))).unwrap();
    to_csv(&sweep.params, &cells)
}

#[test]
fn the_csv_is_the_same_bytes_on_one_thread_and_on_many() {
    // Pushes up to 12× fell some cells: the fall columns are compared too.
    let sweep = sweep_of(
        &["m_b_scale=0.8:2.0:0.6", "force_scale=0:12:4"],
        PlantAccuracy::Reference,
    );
    let one = csv_on(1, &sweep);
    let many = csv_on(4, &sweep);
    assert_eq!(one, many);
    assert_eq!(one.lines().count(), 1 + 3 * 3 * 4, "{one}");
    assert!(one.contains(",true,"), "no cell fell: {one}");
    assert!(one.contains(",false,"), "every cell fell: {one}");
    let fast = sweep_of(&["noise_scale=0:10:5"], PlantAccuracy::Fast);
    assert_eq!(csv_on(1, &fast), csv_on(3, &fast));
}

#[test]
fn the_columns_are_the_pinned_ones() {
    let sweep = sweep_of(
        &["delay_periods=0:2:2", "force_scale=1:1:1"],
        PlantAccuracy::Fast,
    );
    let csv = csv_on(2, &sweep);
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "controller,delay_periods,force_scale,fell,fell_at_s,final_x_err_m,\
         max_abs_theta_rad,peak_abs_current_a,x_settling_s"
    );
    let first: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(&first[..5], ["ahsmc", "0", "1", "false", ""]);
}

#[test]
fn a_cell_is_the_run_balance_sim_run_makes_of_it() {
    let sweep = sweep_of(
        &["m_b_scale=1.3:1.3:1", "force_scale=1:25:24"],
        PlantAccuracy::Reference,
    );
    let cells = sweep.run(&AtomicUsize::new(0)).unwrap();
    let mut fell = 0;
    for cell in &cells {
        let (scenario, _) = sweep.cell_scenario(cell.index);
        let run = run_controller(&scenario, sweep.nominal, cell.controller, &sweep.gains);
        let m = Metrics::of(&run, &scenario);
        let s = &cell.summary;
        let what = format!("{} at {:?}", cell.controller, cell.values);
        assert_eq!(s.fell_at_s, m.fell_at_s, "{what}");
        assert_eq!(s.x_settling_s, m.x_settling_time_s, "{what}");
        assert_eq!(s.max_abs_theta_rad, m.theta_max_abs_rad, "{what}");
        assert_eq!(
            s.peak_abs_current_a,
            m.i_l_peak_a.max(m.i_r_peak_a),
            "{what}"
        );
        let last = run.records.last().unwrap();
        assert_eq!(s.final_x_err_m, last.state[0] - last.x_d, "{what}");
        fell += usize::from(s.fell_at_s.is_some());
    }
    // The scenario as written stays up; 25 times its push fells something.
    assert!(
        fell > 0 && fell < cells.len(),
        "{fell} of {} fell",
        cells.len()
    );
    // At force_scale = 1 the cell is the scenario's own run, bit for bit.
    let written = cells.iter().find(|c| c.values[1] == 1.0).unwrap();
    let scenario = Scenario::parse("small.toml", &small()).unwrap();
    let run = run_controller(&scenario, sweep.nominal, written.controller, &sweep.gains);
    assert_eq!(
        written.summary.max_abs_theta_rad,
        Metrics::of(&run, &scenario).theta_max_abs_rad
    );
}

fn scratch(name: &str) -> PathBuf {
    common::scratch(&format!("balance-sim-sweep-{name}"))
}

#[test]
fn the_cli_writes_the_csv_the_map_and_one_line_per_controller() {
    let dir = scratch("cli");
    let scenario = dir.join("small.toml");
    std::fs::write(&scenario, small()).unwrap();
    let out = sim(&[
        "sweep",
        "--scenario",
        scenario.to_str().unwrap(),
        "--controller",
        "all",
        "--param",
        "m_b_scale=1:2:1",
        "--param",
        "force_scale=0:20:10",
        "--plant-accuracy",
        "fast",
        "--threads",
        "2",
        "--out",
        dir.join("out").to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    let csv = std::fs::read_to_string(dir.join("out/sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 3 * 2 * 3);
    let png = std::fs::read(dir.join("out/sweep.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 3, "{stdout}");
    for (line, kind) in lines.iter().zip(ControllerKind::ALL) {
        assert!(line.starts_with(&format!("{kind}: ")), "{line}");
        assert!(
            line.contains("m_b_scale") && line.contains("force_scale"),
            "{line}"
        );
    }
    // Not a terminal: no progress bar, only the timing line.
    assert!(!stderr.contains('\r'), "{stderr:?}");
}

#[test]
fn a_bad_param_exits_2_naming_the_flag_the_value_and_what_is_allowed() {
    let dir = scratch("bad");
    let nominal = config("scenarios/paper-nominal.toml");
    let out_dir = dir.join("out");
    for (params, says) in [
        (
            vec!["mass=1:2:0.1"],
            "--param mass=1:2:0.1: unknown key `mass`; allowed: m_b_scale",
        ),
        (
            vec!["m_b_scale=1:2:0"],
            "--param m_b_scale=1:2:0: STEP 0 is out of range; allowed > 0",
        ),
        (
            vec!["force_scale=0:2:1"],
            "paper-nominal.toml has no [[disturbance]] to scale",
        ),
        (
            vec!["m_b_scale=1:2:1", "m_b_scale=1:3:1"],
            "--param m_b_scale=1:3:1: this key is already swept",
        ),
        (
            vec!["m_b_scale=1:2:1", "l_scale=1:2:1", "g_scale=1:2:1"],
            "3 --param is out of range; allowed 1 or 2",
        ),
    ] {
        let mut args = vec![
            "sweep",
            "--scenario",
            nominal.to_str().unwrap(),
            "--controller",
            "lqr",
            "--out",
            out_dir.to_str().unwrap(),
        ];
        for p in &params {
            args.extend(["--param", p]);
        }
        let out = sim(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{params:?}: {stderr}");
        assert!(stderr.starts_with("balance-sim: error: "), "{stderr}");
        assert!(stderr.contains(says), "{params:?}: {stderr}");
        assert!(!out_dir.exists(), "{params:?} wrote files");
    }
}
