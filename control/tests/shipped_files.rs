//! Every shipped robot and gains file loads, and says what the code's defaults say.

use std::path::PathBuf;

use balance_control::config::{load_gains, load_robot};
use balance_control::gains::GainSet;
use balance_control::RobotParams;

fn config_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config")
}

#[test]
fn shipped_robot_is_the_default_robot() {
    let robot = load_robot(&config_dir().join("robot.toml")).unwrap();
    let default = RobotParams::default();
    for ((key, a), (_, b)) in robot.named_values().iter().zip(default.named_values()) {
        assert!(
            (a - b).abs() <= 1e-12 * b.abs(),
            "{key}: file {a} vs code {b}"
        );
    }
}

#[test]
fn shipped_default_gains_are_the_code_defaults() {
    let robot = RobotParams::default();
    let loaded = load_gains(&config_dir().join("gains/default.toml"), &robot).unwrap();
    assert_eq!(loaded.gains, GainSet::DEFAULT);
    assert!(loaded.warnings.is_empty());
}

#[test]
fn shipped_paper_gains_load_only_with_a_loud_warning() {
    let robot = RobotParams::default();
    let loaded = load_gains(&config_dir().join("gains/paper.toml"), &robot).unwrap();
    assert_eq!(loaded.gains, GainSet::PAPER);
    assert_eq!(loaded.warnings.len(), 2, "{:?}", loaded.warnings);
    assert!(loaded.warnings[0].contains("unstable"));
}
