//! The daemon and the plant as two real processes over real iceoryx2.

use std::process::Command;
use std::time::{Duration, Instant};

use balance_client::Driver;
use balance_tests::drive::{drive_until_balancing, sigterm_to_safe_stop};
use balance_tests::{assert_success, binary, read_csv, Namespace, EVENT_LOOP, LOCKSTEP_LOOP};

/// The columns the lockstep run must reproduce exactly: t, the state and the command.
const EXACT_COLUMNS: usize = 9;

fn lockstep_matches_the_simulator(controller: &str) {
    let ns = Namespace::new(&format!("lockstep-{controller}"));
    // The plant's lockstep samples are on the simulated clock; the daemon must be told so.
    let config = ns.daemon_config(controller, LOCKSTEP_LOOP);
    let plant = ns.run_with_plant(
        &config,
        "paper-nominal.toml",
        "lockstep",
        &["--duration", "10"],
    );

    let simulated = ns.simulated_trajectory(controller);

    let (plant_header, plant_rows) = read_csv(&plant.csv);
    let (sim_header, sim_rows) = read_csv(&simulated);
    assert_eq!(plant_header, sim_header);
    assert_eq!(plant_rows.len(), 10_000, "10 s at 1 kHz");
    for (k, (p, s)) in plant_rows.iter().zip(&sim_rows).enumerate() {
        assert_eq!(
            p[..EXACT_COLUMNS],
            s[..EXACT_COLUMNS],
            "{controller}: step {k} differs from balance-sim"
        );
    }
}

#[test]
fn lockstep_reproduces_balance_sim_bit_for_bit_ahsmc() {
    lockstep_matches_the_simulator("ahsmc");
}

#[test]
fn lockstep_reproduces_balance_sim_bit_for_bit_hsmc() {
    lockstep_matches_the_simulator("hsmc");
}

#[test]
fn lockstep_reproduces_balance_sim_bit_for_bit_lqr() {
    lockstep_matches_the_simulator("lqr");
}

#[test]
fn sigterm_publishes_a_zero_current_safe_stop_and_exits_zero() {
    let ns = Namespace::new("sigterm");
    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let mut driver = Driver::builder(&ns.robot)
        .ipc(ns.ipc())
        .command_timeout(Duration::from_secs(5))
        .create()
        .expect("driver connects");
    // Balance for a while so that the daemon is really commanding current.
    drive_until_balancing(&mut driver, &ns);
    sigterm_to_safe_stop(&daemon, &mut driver);
    ns.terminate_daemon(&mut daemon, "daemon");
    assert!(
        ns.read("daemon.out").contains("end_to_end"),
        "the report is printed"
    );
}

#[test]
fn a_bad_config_is_a_clear_error_not_a_panic() {
    let ns = Namespace::new("badconfig");
    let config = ns.daemon_config("ahsmc", &["loop.trigger=sideways"]);
    let out = Command::new(binary("balanced"))
        .args(config.args())
        .output()
        .expect("balanced runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("balanced.toml"), "{stderr}");
    assert!(stderr.contains("loop.trigger"), "{stderr}");
    assert!(stderr.contains("sideways"), "{stderr}");
    assert!(stderr.contains("on-state"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// The demo's question, "did it stay up?", as an exit code: a robot wired with one motor
/// backwards falls within a second of balancing (the daemon pushes the wrong way), and the
/// plant says so in one line; with `--fail-on-fall` it exits 3, without it 0 as before (a
/// fall is one way for a run to end). Lockstep, so the fall is the same on a loaded machine.
#[test]
fn fail_on_fall_turns_a_fall_into_exit_3_and_a_plain_run_still_exits_0() {
    let ns = Namespace::new("fell");
    let config = ns.daemon_config("hsmc", LOCKSTEP_LOOP);
    for (flags, expected) in [(&["--fail-on-fall"][..], 3), (&[][..], 0)] {
        let mut daemon = ns.spawn_daemon(&config, &[]);
        let csv = ns.path("plant.csv");
        let plant = ns
            .plant("paper-nominal.toml", "lockstep", &csv)
            .args(["--duration", "10", "--reverse-wheel", "left"])
            .args(flags)
            .output()
            .expect("balance-plant runs");
        ns.terminate_daemon(&mut daemon, "daemon");
        let stderr = String::from_utf8_lossy(&plant.stderr);
        assert_eq!(plant.status.code(), Some(expected), "{flags:?}: {stderr}");
        assert!(stderr.contains("the robot fell at t = "), "{stderr}");
        let (header, rows) = read_csv(&csv);
        let theta = header
            .iter()
            .position(|c| c == "theta")
            .expect("a theta column");
        assert!(rows.len() < 10_000, "the run ends at the fall");
        let last: f64 = rows.last().expect("steps before the fall")[theta]
            .parse()
            .expect("a number");
        assert!(
            last.abs() > std::f64::consts::FRAC_PI_2,
            "the last step is the fall: theta {last}"
        );
    }
}

/// A lockstep run ends its session as a real-time one does: once the plant's last sample is
/// in, the daemon logs the end of a run, not a stale-sample stop some time after the samples
/// cease. The daemon is left running until the end is logged (or 10 s pass), so a loaded
/// machine delays the line, never removes it; the 2 s stale limit of `LOCKSTEP_LOOP` would
/// log the stale stop well within that wait if the session were not ended.
#[test]
fn a_lockstep_run_ends_its_session_and_the_daemon_disarms_on_driver_end() {
    let ns = Namespace::new("lockstep-end");
    let config = ns.daemon_config("ahsmc", LOCKSTEP_LOOP);
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let csv = ns.path("plant.csv");
    let plant = ns
        .plant("paper-nominal.toml", "lockstep", &csv)
        .args(["--duration", "1"])
        .output()
        .expect("balance-plant runs");
    assert_success(&plant);
    let ended = "Balancing -> Disarmed on driver end (cause DriverEnded)";
    let deadline = Instant::now() + Duration::from_secs(10);
    while !ns.read("daemon.err").contains(ended) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    ns.terminate_daemon(&mut daemon, "daemon");
    let log = ns.read("daemon.err");
    assert!(log.contains(ended), "{log}");
    assert!(!log.contains("SafeStop(StaleSamples)"), "{log}");
}
