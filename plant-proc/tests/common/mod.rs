//! Shared by the integration tests: the shipped config files and what they describe, a fresh
//! directory per test, and the balance-sim binary. Each test file uses only some of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use balance_control::config::{load_gains, load_robot};
use balance_control::gains::GainSet;
use balance_control::{AnyController, ControllerKind, RobotParams};
use balance_plant::closed_loop::{self, ClosedLoopRun};
use balance_plant::scenario::Scenario;

/// `path` under the workspace's config/ directory.
pub fn config(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../config")
        .join(path)
}

/// The shipped robot, config/robot.toml.
pub fn shipped_robot() -> RobotParams {
    load_robot(&config("robot.toml")).unwrap()
}

/// The gains file `path` under config/, for `robot`.
pub fn shipped_gains(path: &str, robot: &RobotParams) -> GainSet {
    load_gains(&config(path), robot).unwrap().gains
}

/// `scenario` run closed-loop on `robot` by a new `kind` controller with `gains`.
pub fn run_controller(
    scenario: &Scenario,
    robot: RobotParams,
    kind: ControllerKind,
    gains: &GainSet,
) -> ClosedLoopRun {
    let mut controller = AnyController::build(kind, robot, gains).unwrap();
    closed_loop::run(scenario, &robot, &mut controller).unwrap()
}

/// A fresh, empty directory `name` under cargo's per-target scratch directory; the tests
/// prefix their names by file, so that tests in different files never share one.
pub fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// balance-sim run with `args`, to its end.
pub fn sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_balance-sim"))
        .args(args)
        .output()
        .expect("balance-sim runs")
}
