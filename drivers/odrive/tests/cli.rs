//! The command line as an operator meets it: help, a bad flag, a bad config, the bus budget.

use std::process::Command;

fn odrive(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_balance-odrive"))
        .args(args)
        .output()
        .expect("balance-odrive runs")
}

fn shipped() -> String {
    format!("{}/../../config/odrive.toml", env!("CARGO_MANIFEST_DIR"))
}

/// `--check-config` of the shipped config with each of `sets` as a `--set`.
fn check_config(sets: &[&str]) -> std::process::Output {
    let shipped = shipped();
    let mut args = vec!["--config", shipped.as_str()];
    for set in sets {
        args.extend(["--set", set]);
    }
    args.push("--check-config");
    odrive(&args)
}

#[test]
fn help_lists_the_exit_codes() {
    let out = odrive(&["--help"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("Exit codes:"), "{text}");
    assert!(text.contains("--check-config"), "{text}");
}

#[test]
fn a_bad_flag_is_one_line_and_exit_2() {
    let out = odrive(&["--no-such-flag"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("--no-such-flag"), "{err}");
}

#[test]
fn check_config_prints_the_bus_budget() {
    let out = check_config(&[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("bus socketcan:can0 at 1000000 bit/s"),
        "{text}"
    );
    assert!(text.contains("% of 1000 kbit/s"), "{text}");
}

#[test]
fn a_bus_too_slow_for_the_rate_is_refused_with_the_arithmetic() {
    let out = check_config(&["can.bitrate=250000"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("key `can.bitrate` = 250000 cannot carry"),
        "{err}"
    );
    assert!(err.contains("Set_Input_Torque 2000/s × 95 bit"), "{err}");
}

#[test]
fn a_missing_imu_names_the_file_and_exits_1() {
    let dir = std::env::temp_dir().join(format!("odrive-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("no-such-iio-device");
    let out = odrive(&[
        "--config",
        &shipped(),
        "--set",
        &format!("can.bus=unix:{}", dir.join("bus").display()),
        "--set",
        &format!("imu.device_dir={}", missing.display()),
        "--set",
        "robot_name=odrive_cli_test",
        "--set",
        "ipc.prefix=odrivecli_",
        "--seconds",
        "1",
    ]);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no-such-iio-device"), "{err}");
}
