//! The Rust motor-driver example (`client-lib/examples/motor_driver.rs`) as a new user runs
//! it: against a real daemon, twice in a row. The second run is a new driver session of a
//! daemon that stopped safely when the first went silent, so it gets fresh commands of zero
//! current for the whole run; it must say so and exit non-zero rather than print "N fresh"
//! and exit 0, and the `balancectl` command it names must be the one that fixes it.

use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

use balance_tests::{count_after, example, text, Namespace, EVENT_LOOP};

/// The example's exit code for a run the daemon answered but never drove (its `--help`).
const EXIT_NEVER_BALANCED: i32 = 4;

/// The example, built if `cargo test` did not build it.
fn motor_driver() -> PathBuf {
    example("motor_driver")
}

fn run(example: &PathBuf, ns: &Namespace) -> Output {
    run_for(example, &ns.robot, ns, &["--seconds", "1"])
}

/// The example for `robot` under the namespace's prefix, with `more` arguments.
fn run_for(example: &PathBuf, robot: &str, ns: &Namespace, more: &[&str]) -> Output {
    Command::new(example)
        .args(["--robot-name", robot, "--ipc-prefix", &ns.prefix])
        .args(more)
        .stdin(Stdio::null())
        .output()
        .expect("the example runs")
}

/// What `during` returns, run while a daemon of `ns` (hsmc, the event loop) is up; the daemon
/// is stopped cleanly afterwards.
fn beside_a_daemon<T>(ns: &Namespace, during: impl FnOnce() -> T) -> T {
    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    let mut daemon = ns.spawn_daemon(&config, &[]);
    ns.assert_daemon_up(&mut ns.monitor());
    let result = during();
    ns.terminate_daemon(&mut daemon, "daemon");
    result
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

/// The example as shipped, against a real daemon of its robot: it prints its summary line
/// ("N cycles for robot R: F fresh, …") and exits 0, and some of its cycles were answered.
#[test]
fn the_example_as_shipped_is_answered_by_a_real_daemon() {
    let ns = Namespace::new("example-shipped");
    let example = motor_driver();
    let out = beside_a_daemon(&ns, || {
        run_for(&example, &ns.robot, &ns, &["--seconds", "1.5"])
    });
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", text(&out.stderr));
    let (cycles, rest) = stdout
        .split_once(&format!(" cycles for robot {}: ", ns.robot))
        .unwrap_or_else(|| panic!("no summary: {stdout}"));
    let cycles: u64 = cycles.trim().parse().unwrap();
    let fresh: u64 = rest.split(' ').next().unwrap().parse().unwrap();
    assert!(fresh > 0 && fresh <= cycles, "{stdout}");
}

/// The example for a robot no daemon runs: no summary, exit 3, and a warning that names the
/// robot, the prefix and the root it looked in, and suggests the `balancectl list` that finds
/// the robot that does run.
#[test]
fn the_example_with_a_wrong_robot_name_says_so_and_exits_3() {
    let ns = Namespace::new("example-wrong");
    let example = motor_driver();
    let (out, list) = beside_a_daemon(&ns, || {
        let out = run_for(&example, "no-such-bot", &ns, &[]);
        (out, ns.balancectl(&["list", "--json"]))
    });
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert_eq!(
        text(&out.stdout),
        "",
        "no summary for a run nobody answered"
    );
    let warning = stderr
        .lines()
        .find(|l| l.contains("no daemon answered"))
        .unwrap_or_else(|| panic!("no warning: {stderr}"));
    let root = balance_client::discovery::ipc_root(&ns.ipc());
    for part in [
        "\"no-such-bot\"".to_owned(),
        format!("prefix \"{}\"", ns.prefix),
        format!("root {}", root.display()),
    ] {
        assert!(warning.contains(&part), "{part} missing: {warning}");
    }
    let suggested = format!("`balancectl list --ipc-prefix {}`", ns.prefix);
    assert!(warning.contains(&suggested), "{warning}");
    // The command it suggests finds the robot that does run.
    assert!(list.status.success(), "{}", text(&list.stderr));
    let listing: serde_json::Value = serde_json::from_slice(&list.stdout)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {}", text(&list.stdout)));
    let row = listing["robots"]
        .as_array()
        .expect("a robots array")
        .iter()
        .find(|r| r["robot"] == *ns.robot);
    assert_eq!(
        row.map(|r| &r["daemon"]),
        Some(&serde_json::json!("running")),
        "{listing:#}"
    );
}
