//! balance-plant against a real `balanced` over real iceoryx2, ended early by a signal: what
//! it ran must still be on disk (every step up to the stop, no row missing) and its summary
//! printed, and the daemon's own record of that run must replay.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::Instant;

use balance_plant::timing::reference_time_s;
use balance_plant::trajectory_csv::{read_states, read_trajectory, TRAJECTORY_HEADER};
use balance_tests::{binary, Namespace, Reaped, EVENT_LOOP, PATIENCE};

/// The daemon's record must show at least this many cycles before the plant is signalled,
/// so that the trajectory has something to lose.
const CYCLES_BEFORE_THE_SIGNAL: usize = 300;

/// paper-nominal at 1 kHz: the steps of a run nobody interrupts.
const SCENARIO_STEPS: usize = 20_000;

struct Interrupted {
    ns: Namespace,
    status: ExitStatus,
    trajectory: PathBuf,
    record: PathBuf,
    stdout: String,
    stderr: String,
}

/// Lines of `path` so far (0 while it does not exist).
fn lines(path: &Path) -> usize {
    std::fs::read_to_string(path).map_or(0, |text| text.lines().count())
}

/// Runs paper-nominal in realtime against a real daemon that records every cycle, sends
/// `signal` to the plant once the record holds [`CYCLES_BEFORE_THE_SIGNAL`] cycles, and waits
/// for the plant to end; then stops the daemon cleanly, so that its record is complete.
fn interrupt_a_run(test: &str, signal: libc::c_int) -> Interrupted {
    let ns = Namespace::new(test);
    let config = ns.daemon_config("ahsmc", EVENT_LOOP);
    let record = ns.path("cycles.csv");
    let record_arg = record.display().to_string();
    let mut daemon = ns.spawn_daemon(&config, &["--record", &record_arg]);
    let trajectory = ns.path("plant.csv");
    let mut plant = Reaped(
        ns.plant("paper-nominal.toml", "realtime", &trajectory)
            .stdout(File::create(ns.path("plant.out")).unwrap())
            .stderr(File::create(ns.path("plant.err")).unwrap())
            .stdin(Stdio::null())
            .spawn()
            .expect("balance-plant starts"),
    );
    // The record is flushed every telemetry period (100 ms): header + cycles.
    let deadline = Instant::now() + PATIENCE;
    while lines(&record) <= CYCLES_BEFORE_THE_SIGNAL {
        assert!(
            Instant::now() < deadline,
            "the daemon recorded {} lines in {PATIENCE:?}\nplant: {}\ndaemon: {}",
            lines(&record),
            ns.read("plant.err"),
            ns.read("daemon.err")
        );
        assert!(
            plant.try_wait().unwrap().is_none(),
            "the plant ended by itself: {}",
            ns.read("plant.err")
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // SAFETY: kill(2) on the pid of a child this test owns and has not reaped.
    unsafe {
        libc::kill(plant.id() as libc::pid_t, signal);
    }
    let deadline = Instant::now() + PATIENCE;
    let status = loop {
        if let Some(status) = plant.try_wait().unwrap() {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "the plant did not end within {PATIENCE:?} of the signal: {}",
            ns.read("plant.err")
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    };
    ns.terminate_daemon(&mut daemon, "daemon");
    Interrupted {
        status,
        trajectory,
        record,
        stdout: ns.read("plant.out"),
        stderr: ns.read("plant.err"),
        ns,
    }
}

/// The trajectory has its header and one row per step from t = 0 to the stop, none missing,
/// and as many as the summary and the stop message count.
#[track_caller]
fn assert_kept_up_to_the_stop(run: &Interrupted, signal_name: &str) {
    let text = std::fs::read_to_string(&run.trajectory).unwrap();
    assert_eq!(text.lines().next(), Some(TRAJECTORY_HEADER));
    let rows = read_trajectory(&run.trajectory).unwrap();
    assert!(
        rows.len() >= CYCLES_BEFORE_THE_SIGNAL && rows.len() < SCENARIO_STEPS,
        "{} rows",
        rows.len()
    );
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row.t, reference_time_s(k as u64, 1_000_000), "row {k}");
    }
    assert!(
        run.stdout
            .contains(&format!("balance-plant realtime: {} cycles", rows.len())),
        "summary: {}",
        run.stdout
    );
    assert!(
        run.stderr.contains(&format!(
            "balance-plant: stopped by {signal_name} after {} of {SCENARIO_STEPS} steps",
            rows.len()
        )),
        "stderr: {}",
        run.stderr
    );
}

#[test]
fn sigint_keeps_the_trajectory_and_the_summary_and_exits_130() {
    let run = interrupt_a_run("plant-sigint", libc::SIGINT);
    assert_eq!(run.status.code(), Some(130), "stderr: {}", run.stderr);
    assert_kept_up_to_the_stop(&run, "SIGINT");
}

#[test]
fn sigterm_keeps_the_trajectory_and_the_summary_and_exits_143() {
    let run = interrupt_a_run("plant-sigterm", libc::SIGTERM);
    assert_eq!(run.status.code(), Some(143), "stderr: {}", run.stderr);
    assert_kept_up_to_the_stop(&run, "SIGTERM");

    // The daemon's own record of the same run replays: from its first row's state, one output
    // row per recorded cycle (at the record's t_s) and one more.
    let replayed = run.ns.path("replayed.csv");
    let out = Command::new(binary("balance-sim"))
        .arg("replay")
        .arg("--inputs")
        .arg(&run.record)
        .arg("--out")
        .arg(&replayed)
        .output()
        .expect("balance-sim runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let record = balance_plant::daemon_record::read_record_csv(&run.record).unwrap();
    let cycles: Vec<_> = record.cycles().filter(|c| !c.is_rejected()).collect();
    let states = read_states(&replayed).unwrap();
    assert!(cycles.len() >= CYCLES_BEFORE_THE_SIGNAL, "{}", cycles.len());
    assert_eq!(states.len(), cycles.len() + 1);
    assert_eq!(states[0].1, cycles[0].state);
    for (cycle, (t, _)) in cycles.iter().zip(&states) {
        assert!(
            (cycle.t_s - t).abs() < 1e-9,
            "line {}: {} vs {t}",
            cycle.line,
            cycle.t_s
        );
    }
}
