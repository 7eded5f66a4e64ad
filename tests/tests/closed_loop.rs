//! The daemon and the plant as two real processes over real iceoryx2.

use std::process::Command;
use std::time::{Duration, Instant};

use balance_client::{Driver, FaultCode, Mode};
use balance_tests::{binary, config_file, read_csv, terminate, workspace, Namespace};

/// The columns the lockstep run must reproduce exactly: t, the state and the command.
const EXACT_COLUMNS: usize = 9;

fn lockstep_matches_the_simulator(controller: &str) {
    let ns = Namespace::new(&format!("lockstep-{controller}"));
    let config = ns.daemon_config(controller, "trigger = \"on-state\"\nwait = \"event\"");
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let plant_csv = ns.path("plant.csv");
    let plant = ns
        .plant("paper-nominal.toml", "lockstep", &plant_csv)
        .args(["--duration", "10"])
        .output()
        .expect("balance-plant runs");
    let daemon_exit = terminate(&mut daemon, Duration::from_secs(10));
    assert!(
        plant.status.success(),
        "plant failed: {}\ndaemon: {}",
        String::from_utf8_lossy(&plant.stderr),
        ns.read("daemon.err")
    );
    assert_eq!(daemon_exit, Some(0), "daemon: {}", ns.read("daemon.err"));

    let sim_dir = ns.path("sim");
    let sim = Command::new(binary("balance-sim"))
        .current_dir(workspace())
        .args(["run", "--controller", controller, "--scenario"])
        .arg(config_file("scenarios/paper-nominal.toml"))
        .arg("--out")
        .arg(&sim_dir)
        .output()
        .expect("balance-sim runs");
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );

    let (plant_header, plant_rows) = read_csv(&plant_csv);
    let (sim_header, sim_rows) = read_csv(&sim_dir.join(format!("{controller}.csv")));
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
    let config = ns.daemon_config("hsmc", "trigger = \"on-state\"\nwait = \"event\"");
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let mut driver = Driver::builder(&ns.robot)
        .ipc(ns.ipc())
        .command_timeout(Duration::from_secs(5))
        .create()
        .expect("driver connects");
    // Balance for a while so that the daemon is really commanding current.
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut balancing = false;
    while Instant::now() < deadline && !balancing {
        driver
            .publish_state(&balance_client::StateReading::default())
            .unwrap();
        if let Ok(Some(command)) = driver.wait_command(Duration::from_millis(5)) {
            balancing = command.decode_mode() == Ok(Mode::Balancing);
        }
    }
    assert!(
        balancing,
        "the daemon never armed: {}",
        ns.read("daemon.err")
    );
    // SAFETY: kill(2) on our own child.
    unsafe {
        libc::kill(daemon.id() as libc::pid_t, libc::SIGTERM);
    }
    // Keep the samples fresh, so that the stop is the signal's and not a stale-sample stop.
    let mut last = None;
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        let _ = driver.publish_state(&balance_client::StateReading::default());
        if let Ok(Some(command)) = driver.wait_command(Duration::from_millis(1)) {
            last = Some(command);
            if command.decode_mode() == Ok(Mode::SafeStop) {
                break;
            }
        }
    }
    let last = last.expect("a command after SIGTERM");
    assert_eq!(last.decode_mode(), Ok(Mode::SafeStop));
    assert_eq!(last.decode_fault(), Ok(FaultCode::ShutdownRequested));
    assert_eq!((last.i_left_a, last.i_right_a), (0.0, 0.0));
    let exit = terminate(&mut daemon, Duration::from_secs(10));
    assert_eq!(exit, Some(0), "{}", ns.read("daemon.err"));
    assert!(
        ns.read("daemon.out").contains("end-to-end"),
        "the report is printed"
    );
}

#[test]
fn a_bad_config_is_a_clear_error_not_a_panic() {
    let ns = Namespace::new("badconfig");
    let config = ns.daemon_config("ahsmc", "trigger = \"sideways\"");
    let out = Command::new(binary("balanced"))
        .arg("--config")
        .arg(&config)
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
