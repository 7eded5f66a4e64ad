//! `balancectl bringup --wheels-off-ground` through the CAN path: a disarmed daemon,
//! `balance-odrive`, and the emulated ODrive axes with the robot on the stand
//! (`balance-plant --mode hardware --wheels-off-ground`). Wired right, both wheels pass
//! (exit 0); with the left motor wired backwards (`[faults] reversed_motor = "left"`) the
//! left wheel is named REVERSED (exit 5). Each pulse arms the axes through the driver's
//! handshake and ends with them idle again: torque reaches them only inside the pulses.

use std::process::Output;
use std::time::Duration;

use balance_client::Mode;
use balance_tests::drive::telemetry_until;
use balance_tests::hardware::{Chain, Faults, Finished, Hardware};
use balance_tests::{text, Namespace, EVENT_LOOP, PATIENCE};

/// On the stand the emulator runs until SIGTERM; this is only its upper bound.
const STAND_SECONDS: f64 = 120.0;

/// One bench run: daemon (auto_arm = false, as tests/tests/bringup.rs and the service config
/// run it), emulator on the stand with `faults`, driver; `balancectl bringup` once samples
/// flow; then all three stopped. Returns balancectl's output and the finished chain.
fn bench_run(test: &str, faults: &Faults) -> (Namespace, Output, Finished) {
    let ns = Namespace::one_at_a_time(test);
    let hw = Hardware::new(&ns, faults);
    let config = ns.daemon_config("hsmc", EVENT_LOOP).set("auto_arm=false");
    let chain = Chain::start(
        &ns,
        hw,
        &config,
        "short.toml",
        STAND_SECONDS,
        STAND_SECONDS,
        &["--wheels-off-ground"],
    );
    // The driver publishes once its gyro is calibrated (1 s); the daemon then answers.
    telemetry_until(&mut ns.monitor(), 3 * PATIENCE, |t| {
        t.counters.cycles > 200 && t.decode_mode() == Ok(Mode::Disarmed)
    })
    .unwrap_or_else(|| {
        panic!(
            "no samples through balance-odrive: {}\n{}",
            ns.read("driver.err"),
            ns.read("emulator.err")
        )
    });
    let out = ns.bringup_wheels_off_ground();
    // SIGTERM ends the emulator (143) with its logs written; the driver then stops (0).
    balance_tests::sigterm(&chain.emulator);
    let done = chain.finish(&ns, Duration::from_secs(2));
    assert_eq!(done.emulator_exit, Some(143), "{}", done.logs());
    assert_eq!(done.driver_exit, Some(0), "{}", done.logs());
    (ns, out, done)
}

/// Torque reached the axes only between an arm handshake and the stop that followed it, and
/// the driver engaged once per pulse.
fn assert_torque_only_inside_pulses(done: &Finished) {
    let frames = done.hw.frames();
    let mut armed = [false; 2];
    for f in frames.iter().filter(|f| f.to_axes) {
        let node = usize::from(f.node);
        if f.is_closed_loop_request() {
            armed[node] = true;
        } else if f.is_idle_request() {
            armed[node] = false;
        } else if f.cmd == "SetInputTorque" && f.data != "00000000" {
            assert!(armed[node], "torque to idle node {node}: {f:?}");
        }
    }
    assert_eq!(done.driver_entered("Engaged"), 2, "{}", done.logs());
    assert_eq!(done.daemon_entered("Balancing"), 0, "{}", done.logs());
}

#[test]
fn bringup_passes_both_wheels_through_the_can_path() {
    let (_ns, out, done) = bench_run("hw-bringup-ok", &Faults::default());
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}{}", done.logs());
    assert!(stdout.contains("left wheel: ok"), "{stdout}");
    assert!(stdout.contains("right wheel: ok"), "{stdout}");
    assert_torque_only_inside_pulses(&done);
}

#[test]
fn bringup_names_a_left_motor_wired_backwards() {
    let faults = Faults {
        reversed_motor: Some("left"),
        ..Faults::default()
    };
    let (_ns, out, done) = bench_run("hw-bringup-reversed", &faults);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(5), "{stdout}{}", done.logs());
    assert!(stdout.contains("left wheel: REVERSED"), "{stdout}");
    assert!(stdout.contains("right wheel: ok"), "{stdout}");
    assert_torque_only_inside_pulses(&done);
}
