//! The Rust motor-driver example (`client-lib/examples/motor_driver.rs`) as a new user runs
//! it: against a real daemon, twice in a row. The second run is a new driver session of a
//! daemon that stopped safely when the first went silent, so it gets fresh commands of zero
//! current for the whole run; it must say so and exit non-zero rather than print "N fresh"
//! and exit 0, and the `balancectl` command it names must be the one that fixes it.

use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

use balance_tests::{cargo_build, count_after, profile_dir, text, Namespace};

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

/// The number before ` fresh` in the example's summary line.
fn fresh_of(stdout: &str) -> u64 {
    count_after(stdout, ": ").unwrap_or_else(|| panic!("no fresh count in {stdout:?}"))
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

    ns.assert_example_runs_again_after_arm(
        EXIT_NEVER_BALANCED,
        || run(&example, &ns),
        |first| assert!(fresh_of(first) > 0),
        |second| {
            assert!(fresh_of(second) > 0, "answered: {second}");
            assert!(
                second.contains("last current applied (0.0, 0.0) A"),
                "{second}"
            );
        },
    );
}
