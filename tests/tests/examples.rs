//! The Rust motor-driver example (`client-lib/examples/motor_driver.rs`) as a new user runs
//! it: against a real daemon, twice in a row. The second run is a new driver session of a
//! daemon that stopped safely when the first went silent, so it gets fresh commands of zero
//! current for the whole run; it must say so and exit non-zero rather than print "N fresh"
//! and exit 0, and the `balancectl` command it names must be the one that fixes it.

use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

use balance_tests::{
    assert_success, binary, cargo_build, profile_dir, Namespace, EVENT_LOOP, PATIENCE,
};

/// The example's exit code for a run the daemon answered but never drove (its `--help`).
const EXIT_NEVER_BALANCED: i32 = 4;

/// The example, built if `cargo test` did not build it.
fn motor_driver() -> PathBuf {
    cargo_build(&["-p", "balance-client", "--example", "motor_driver"]);
    profile_dir().join("examples").join("motor_driver")
}

fn run(example: &PathBuf, ns: &Namespace) -> Output {
    Command::new(example)
        .args(["--robot-name", &ns.robot, "--ipc-prefix", &ns.prefix])
        .args(["--seconds", "1"])
        .stdin(Stdio::null())
        .output()
        .expect("the example runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// The number before ` fresh` in the example's summary line.
fn fresh_of(stdout: &str) -> u64 {
    stdout
        .split(": ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no fresh count in {stdout:?}"))
}

#[test]
fn a_second_run_against_the_same_daemon_names_the_mode_and_the_arm_command() {
    let ns = Namespace::new("example-again");
    let example = motor_driver();
    let help = Command::new(&example).arg("--help").output().unwrap();
    let help = text(&help.stdout);
    assert!(
        help.contains(&format!(
            "  {EXIT_NEVER_BALANCED}  the daemon answered but never balanced"
        )),
        "the exit code is documented beside the others: {help}"
    );

    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let mut monitor = ns.monitor();
    assert!(
        monitor.wait_telemetry(PATIENCE).unwrap().is_some(),
        "the daemon is not up: {}",
        ns.read("daemon.err")
    );

    // The first run: the daemon starts armed (auto_arm) and balances it.
    let first = run(&example, &ns);
    println!("first run: {}", text(&first.stdout).trim());
    assert!(
        first.status.success(),
        "{}\ndaemon: {}",
        text(&first.stderr),
        ns.read("daemon.err")
    );
    assert!(fresh_of(&text(&first.stdout)) > 0);

    // At once again: a new session, answered with zero current until someone arms.
    let second = run(&example, &ns);
    let (stdout, stderr) = (text(&second.stdout), text(&second.stderr));
    println!("second run: {}\n{}", stdout.trim(), stderr.trim());
    assert_eq!(
        second.status.code(),
        Some(EXIT_NEVER_BALANCED),
        "{stdout}{stderr}\ndaemon: {}",
        ns.read("daemon.err")
    );
    assert!(fresh_of(&stdout) > 0, "answered: {stdout}");
    assert!(
        stdout.contains("last current applied (0.0, 0.0) A"),
        "{stdout}"
    );
    let fix = ns.assert_arm_hint(&stderr);

    // The command it names is the fix: typed as printed, it is accepted, and the next run
    // balances.
    let arm = Command::new(binary("balancectl"))
        .args(&fix)
        .stdin(Stdio::null())
        .output()
        .expect("balancectl runs");
    assert_success(&arm);
    let third = run(&example, &ns);
    println!("after arm: {}", text(&third.stdout).trim());
    assert!(
        third.status.success(),
        "{}\ndaemon: {}",
        text(&third.stderr),
        ns.read("daemon.err")
    );
    ns.terminate_daemon(&mut daemon, "daemon");
}
