//! `balancectl bringup` against a real daemon and a real balance-plant on the bench
//! (`--wheels-off-ground`): a correctly wired robot passes both wheels; a left motor wired
//! backwards (`--reverse-wheel left`) is caught and named, with the fix; current flows only
//! inside the two pulses, in one wheel at a time, at the configured current, never longer
//! than `limits.bringup_duration_ms` on the daemon's clock, and is exactly zero before, between
//! and after them; and bring-up is refused without the confirmation and outside Disarmed.
//!
//! The tests take turns (one lock): each runs a real-time daemon and plant, and the machine
//! has two cores.

use std::path::Path;
use std::process::Output;
use std::time::Duration;

use balance_client::{Mode, Monitor};
use balance_tests::drive::telemetry_until;
use balance_tests::{read_csv, terminate, text, Namespace, Reaped, EVENT_LOOP, PATIENCE};

/// The shipped defaults the assertions hold the run to (`limits.bringup_*`).
const PULSE_A: f64 = 0.3;
const PULSE_NS: u64 = 400_000_000;

/// The realtime plant for a minute, `extra` added, its output in `plant.out` / `plant.err`.
fn spawn_plant(ns: &Namespace, scenario: &str, extra: &[&str]) -> Reaped {
    ns.spawn_plant_for_a_minute(scenario, "plant", extra)
}

/// Waits until the daemon has answered samples for a while in `mode`.
fn wait_for(monitor: &mut Monitor, ns: &Namespace, mode: Mode) {
    telemetry_until(monitor, PATIENCE, |t| {
        t.counters.cycles > 200 && t.decode_mode() == Ok(mode)
    })
    .unwrap_or_else(|| {
        panic!(
            "the daemon never ran in {mode:?} with the plant: {}\nplant: {}",
            ns.read("daemon.err"),
            ns.read("plant.err")
        )
    });
}

/// One bench run: the daemon (disarmed, recording every cycle), the plant on its stand with
/// `plant_args`, `balancectl bringup --wheels-off-ground`; then both stopped, so that their
/// records are complete. Returns balancectl's output.
fn bench_run(ns: &Namespace, plant_args: &[&str]) -> Output {
    let config = ns.daemon_config("hsmc", EVENT_LOOP).set("auto_arm=false");
    let record = ns.path("cycles.csv").display().to_string();
    let mut daemon = ns.spawn_daemon(&config, &["--record", &record]);
    let mut args = vec!["--wheels-off-ground"];
    args.extend_from_slice(plant_args);
    let mut plant = spawn_plant(ns, "short.toml", &args);
    wait_for(&mut ns.monitor(), ns, Mode::Disarmed);
    let out = ns.bringup_wheels_off_ground();
    // SIGTERM: the plant writes its trajectory up to there and exits 143.
    assert_eq!(
        terminate(&mut plant, Duration::from_secs(10)),
        Some(143),
        "plant: {}",
        ns.read("plant.err")
    );
    ns.terminate_daemon(&mut daemon, "daemon");
    out
}

/// The contiguous runs of rows with current, as (first row, last row).
fn runs(currents: &[(f64, f64)]) -> Vec<(usize, usize)> {
    let mut runs = Vec::new();
    let mut start = None;
    for (k, &(l, r)) in currents.iter().enumerate() {
        match (l != 0.0 || r != 0.0, start) {
            (true, None) => start = Some(k),
            (false, Some(s)) => {
                runs.push((s, k - 1));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        runs.push((s, currents.len() - 1));
    }
    runs
}

/// Columns `names` of a CSV as numbers, per row; rows with an empty one (a gap row) left out.
fn columns(path: &Path, names: &[&str]) -> Vec<Vec<f64>> {
    let (header, rows) = read_csv(path);
    let at: Vec<usize> = names
        .iter()
        .map(|n| {
            header
                .iter()
                .position(|h| h == n)
                .unwrap_or_else(|| panic!("{}: no column {n}", path.display()))
        })
        .collect();
    rows.iter()
        .filter_map(|row| {
            at.iter()
                .map(|&i| row.get(i).and_then(|v| v.parse::<f64>().ok()))
                .collect()
        })
        .collect()
}

/// What the plant applied and what the daemon commanded: current only in two pulses, the
/// left wheel's then the right wheel's, each in that wheel alone at exactly the configured
/// current (its 10 A/ms slew limit reaches 0.3 A in one step), zero before, between and
/// after; every cycle with current in BringUp, each pulse's cycles within
/// `limits.bringup_duration_ms` of each other on the daemon's clock.
#[track_caller]
fn assert_current_only_in_the_pulses(ns: &Namespace) {
    let applied: Vec<(f64, f64)> = columns(&ns.path("plant.csv"), &["i_l", "i_r"])
        .iter()
        .map(|row| (row[0], row[1]))
        .collect();
    let plant_runs = runs(&applied);
    assert_eq!(
        plant_runs.len(),
        2,
        "two pulses in the plant: {plant_runs:?}"
    );
    let (first, last) = (plant_runs[0], plant_runs[1]);
    assert!(
        first.0 > 0 && last.1 + 1 < applied.len(),
        "zero before and after"
    );
    for (k, &(l, r)) in applied.iter().enumerate() {
        let expected = if (first.0..=first.1).contains(&k) {
            (PULSE_A, 0.0)
        } else if (last.0..=last.1).contains(&k) {
            (0.0, PULSE_A)
        } else {
            (0.0, 0.0)
        };
        assert_eq!((l, r), expected, "plant step {k}");
    }
    println!(
        "plant: left pulse {} steps, right pulse {} steps, of {}",
        first.1 - first.0 + 1,
        last.1 - last.0 + 1,
        applied.len()
    );

    let cycles = columns(
        &ns.path("cycles.csv"),
        &["i_l", "i_r", "mode", "stamp_ns", "wake_ns"],
    );
    let commanded: Vec<(f64, f64)> = cycles.iter().map(|c| (c[0], c[1])).collect();
    let daemon_runs = runs(&commanded);
    assert_eq!(
        daemon_runs.len(),
        2,
        "two pulses commanded: {daemon_runs:?}"
    );
    for (&(from, to), wheel) in daemon_runs.iter().zip(["left", "right"]) {
        for c in &cycles[from..=to] {
            assert_eq!(c[2], f64::from(Mode::BringUp.code()), "{wheel}: {c:?}");
            let (pulsed, other) = if wheel == "left" {
                (c[0], c[1])
            } else {
                (c[1], c[0])
            };
            assert_eq!((pulsed, other), (PULSE_A, 0.0), "{wheel}: {c:?}");
        }
        // woke = stamp + wake latency: the daemon's clock, which bounds the pulse.
        let woke = |c: &Vec<f64>| c[3] as u64 + c[4] as u64;
        let span = woke(&cycles[to]) - woke(&cycles[from]);
        assert!(span < PULSE_NS, "{wheel} pulse spans {span} ns");
        let after = &cycles[to + 1];
        assert_eq!((after[0], after[1]), (0.0, 0.0));
        assert_eq!(after[2], f64::from(Mode::Disarmed.code()), "{after:?}");
        println!(
            "daemon: {wheel} pulse {} cycles over {:.1} ms",
            to - from + 1,
            span as f64 / 1e6
        );
    }
}

#[test]
fn a_correctly_wired_robot_turns_both_wheels_the_documented_way() {
    let ns = Namespace::one_at_a_time("bringup-ok");
    let out = bench_run(&ns, &[]);
    let stdout = text(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{stdout}{}\ndaemon: {}",
        text(&out.stderr),
        ns.read("daemon.err")
    );
    for wheel in ["left", "right"] {
        assert!(
            stdout.contains(&format!("{wheel} wheel: ok (")),
            "{wheel}: {stdout}"
        );
    }
    assert!(
        stdout.contains("both wheels turn the documented way"),
        "{stdout}"
    );
    // The daemon judged every sample and said so in its log.
    let log = ns.read("daemon.err");
    for wheel in ["left", "right"] {
        assert!(
            log.contains(&format!("bring-up {wheel} (seq"))
                && log.contains("the wheel turned the documented way"),
            "{log}"
        );
    }
    assert_current_only_in_the_pulses(&ns);
}

#[test]
fn a_left_motor_wired_backwards_is_caught_and_the_fix_named() {
    let ns = Namespace::one_at_a_time("bringup-reversed");
    let out = bench_run(&ns, &["--reverse-wheel", "left"]);
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    assert_eq!(out.status.code(), Some(5), "{stdout}{stderr}");
    let left = stdout
        .lines()
        .find(|l| l.starts_with("left wheel: REVERSED"))
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(left.contains("negate the left motor current"), "{left}");
    assert!(stdout.contains("right wheel: ok ("), "{stdout}");
    assert!(
        stderr.contains("the left wheel did not turn the documented way"),
        "{stderr}"
    );
    // The daemon cannot tell a motor wired backwards from an encoder read backwards, but
    // its commands were the same: current only in the pulses, one wheel each.
    assert_current_only_in_the_pulses(&ns);
}

/// Runs `balancectl bringup --wheels-off-ground` and asserts the daemon refused it (exit 3)
/// with every one of `reasons` in balancectl's stderr.
#[track_caller]
fn assert_bringup_refused(ns: &Namespace, reasons: &[&str]) {
    let out = ns.bringup_wheels_off_ground();
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(reasons.iter().all(|r| stderr.contains(r)), "{stderr}");
}

#[test]
fn bringup_is_refused_without_the_confirmation_and_outside_disarmed() {
    let ns = Namespace::one_at_a_time("bringup-refused");
    // Without the flag nothing is sent, daemon or not.
    let out = ns.balancectl(&["bringup"]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("off the ground") && stderr.contains("--wheels-off-ground"),
        "{stderr}"
    );

    // Armed (auto_arm), no driver yet: refused by the lifecycle table.
    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    assert!(config.load().auto_arm);
    let record = ns.path("cycles.csv").display().to_string();
    let mut daemon = ns.spawn_daemon(&config, &["--record", &record]);
    let mut monitor = ns.monitor();
    telemetry_until(&mut monitor, PATIENCE, |t| {
        t.decode_mode() == Ok(Mode::Armed)
    })
    .expect("the daemon starts armed");
    assert_bringup_refused(&ns, &["bring-up runs only from disarmed"]);

    // Balancing on the ground: refused, and the robot keeps balancing.
    let mut plant = spawn_plant(&ns, "paper-nominal.toml", &[]);
    wait_for(&mut monitor, &ns, Mode::Balancing);
    assert_bringup_refused(
        &ns,
        &[
            "bring-up runs only from disarmed",
            "verdict bring_up_needs_disarmed",
        ],
    );
    let (_, t) = telemetry_until(&mut monitor, PATIENCE, |_| true).expect("telemetry");
    assert_eq!(t.decode_mode(), Ok(Mode::Balancing));

    // Disarmed, but the driver gone: no fresh samples, refused too.
    assert_eq!(terminate(&mut plant, Duration::from_secs(10)), Some(143));
    let out = ns.balancectl(&["disarm"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert_bringup_refused(&ns, &["no fresh samples"]);
    ns.terminate_daemon(&mut daemon, "daemon");
    // Not one cycle commanded a pulse.
    let modes = columns(&ns.path("cycles.csv"), &["mode"]);
    assert!(!modes.is_empty());
    assert!(modes
        .iter()
        .all(|m| m[0] != f64::from(Mode::BringUp.code())));
}
