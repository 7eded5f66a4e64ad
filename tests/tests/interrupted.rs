//! balance-plant against a real `balanced` over real iceoryx2, ended early by a signal: what
//! it ran must still be on disk (every step up to the stop, no row missing; its MCAP
//! recording closed, one cycle per step) and its summary printed, and the daemon's own record
//! of that run, CSV or MCAP, must replay and show the very samples the plant sent.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus};
use std::time::Instant;

use balance_plant::daemon_record::{read_record, RecordedCycle};
use balance_plant::timing::reference_time_s;
use balance_plant::trajectory_csv::{read_states, read_trajectory, TRAJECTORY_HEADER};
use balance_tests::{assert_success, binary, LogsIn, Namespace, Reaped, EVENT_LOOP, PATIENCE};

/// The daemon's record must show at least this many cycles before the plant is signalled,
/// so that the trajectory has something to lose.
const CYCLES_BEFORE_THE_SIGNAL: usize = 300;

/// paper-nominal at 1 kHz: the steps of a run nobody interrupts.
const SCENARIO_STEPS: usize = 20_000;

struct Interrupted {
    ns: Namespace,
    status: ExitStatus,
    trajectory: PathBuf,
    /// The daemon's `--record`.
    record: PathBuf,
    /// The plant's `--record`.
    plant_record: PathBuf,
    stdout: String,
    stderr: String,
}

/// Cycles in the daemon's record so far: an MCAP's complete chunks (none before its first),
/// a CSV's lines after the header (its last line may be torn, which a line count ignores).
fn recorded_cycles(path: &Path) -> usize {
    if balance_plant::recording::is_mcap(path) {
        read_record(path).map_or(0, |record| record.cycles().count())
    } else {
        std::fs::read_to_string(path).map_or(0, |text| text.lines().count().saturating_sub(1))
    }
}

/// Runs paper-nominal in realtime against a real daemon that records every cycle in
/// `record_file` (its extension picks the format), the plant recording its own MCAP, sends
/// `signal` to the plant once the daemon's record holds [`CYCLES_BEFORE_THE_SIGNAL`] cycles,
/// and waits for the plant to end; then stops the daemon cleanly, so that its record is
/// complete.
fn interrupt_a_run(test: &str, signal: libc::c_int, record_file: &str) -> Interrupted {
    let ns = Namespace::new(test);
    let config = ns.daemon_config("ahsmc", EVENT_LOOP);
    let record = ns.path(record_file);
    let record_arg = record.display().to_string();
    let mut daemon = ns.spawn_daemon(&config, &["--record", &record_arg]);
    let trajectory = ns.path("plant.csv");
    let plant_record = ns.path("plant.mcap");
    let mut plant = Reaped(
        ns.plant("paper-nominal.toml", "realtime", &trajectory)
            .arg("--record")
            .arg(&plant_record)
            .logs_in(&ns, "plant")
            .spawn()
            .expect("balance-plant starts"),
    );
    // The record is flushed every telemetry period (100 ms).
    let deadline = Instant::now() + PATIENCE;
    while recorded_cycles(&record) < CYCLES_BEFORE_THE_SIGNAL {
        assert!(
            Instant::now() < deadline,
            "the daemon recorded {} cycles in {PATIENCE:?}\nplant: {}\ndaemon: {}",
            recorded_cycles(&record),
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
        plant_record,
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

/// The plant's MCAP recording is closed (its cycle count written at the end, after the
/// signal) and holds one cycle per trajectory row: the state it sent (paper-nominal has no
/// noise, so the sample is the row's true state) and the currents it applied, to the bit; its
/// `/mode` messages follow the daemon's mode as the commands said it, ending where the last
/// cycle's command stands.
#[track_caller]
fn assert_plant_recording_is_its_trajectory(run: &Interrupted) {
    let rows = read_trajectory(&run.trajectory).unwrap();
    let recording = balance_foxglove::read_recording(&run.plant_record).unwrap();
    assert_eq!(
        recording.metadata_cycles(),
        Some(rows.len() as u64),
        "closed on the signal, with every step: {}",
        run.stderr
    );
    assert_eq!(recording.cycles.len(), rows.len());
    for (k, (cycle, row)) in recording.cycles.iter().zip(&rows).enumerate() {
        let s = &cycle.state;
        let sent = s.state_array();
        assert_eq!(sent, row.state, "step {k}");
        assert_eq!(
            (cycle.command.i_left_a, cycle.command.i_right_a),
            (row.currents.left_a, row.currents.right_a),
            "step {k}"
        );
        assert_eq!(s.seq, k as u64 + 1, "the driver's seq, one per step");
    }
    let last = &recording.cycles.last().unwrap().command;
    let last_mode = match last.fault.as_str() {
        "None" => last.mode.clone(),
        fault => format!("{}({fault})", last.mode),
    };
    let transitions = &recording.transitions;
    assert!(
        transitions
            .first()
            .is_some_and(|t| t.ends_with("seen by the plant (its first command)")),
        "{transitions:?}"
    );
    assert!(
        transitions.iter().all(|t| t.contains("seen by the plant")),
        "{transitions:?}"
    );
    let newest = transitions.last().unwrap();
    let target = newest
        .split(" -> ")
        .nth(1)
        .or_else(|| newest.split("daemon mode ").nth(1))
        .and_then(|t| t.split(" seen by").next());
    assert_eq!(target, Some(last_mode.as_str()), "{transitions:?}");
}

/// The daemon's record of the run replays: from its first row's state, one output row per
/// recorded cycle (at the record's t_s) and one more. And it saw what the plant sent: every
/// sample of the plant's recording that the daemon recorded is there with the same session
/// and state, to the bit.
#[track_caller]
fn assert_daemon_record_replays_and_matches_the_plant(run: &Interrupted) {
    let replayed = run.ns.path("replayed.csv");
    let out = Command::new(binary("balance-sim"))
        .arg("replay")
        .arg("--inputs")
        .arg(&run.record)
        .arg("--out")
        .arg(&replayed)
        .output()
        .expect("balance-sim runs");
    assert_success(&out);
    let record = read_record(&run.record).unwrap();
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

    let plant = read_record(&run.plant_record).unwrap();
    let daemon_saw: std::collections::HashMap<u64, &RecordedCycle> =
        cycles.iter().map(|c| (c.seq, *c)).collect();
    let mut matched = 0;
    for sent in plant.cycles() {
        if let Some(seen) = daemon_saw.get(&sent.seq) {
            assert_eq!(seen.session_id, sent.session_id, "seq {}", sent.seq);
            assert_eq!(seen.stamp_ns, sent.stamp_ns, "seq {}", sent.seq);
            assert_eq!(seen.state, sent.state, "seq {}", sent.seq);
            matched += 1;
        }
    }
    assert!(
        matched >= CYCLES_BEFORE_THE_SIGNAL,
        "{matched} samples in both records"
    );
}

/// Interrupts a run with `signal` (`name`), the daemon recording into `record_file`, and
/// asserts that the plant exits with `code` and loses nothing up to the stop.
#[track_caller]
fn assert_interrupted_run_keeps_everything(
    test: &str,
    signal: libc::c_int,
    name: &str,
    code: i32,
    record_file: &str,
) {
    let run = interrupt_a_run(test, signal, record_file);
    assert_eq!(run.status.code(), Some(code), "stderr: {}", run.stderr);
    assert_kept_up_to_the_stop(&run, name);
    assert_plant_recording_is_its_trajectory(&run);
    assert_daemon_record_replays_and_matches_the_plant(&run);
}

#[test]
fn sigint_keeps_the_trajectory_and_the_summary_and_exits_130() {
    // The daemon records MCAP here, CSV in the SIGTERM test: both replay.
    assert_interrupted_run_keeps_everything(
        "plant-sigint",
        libc::SIGINT,
        "SIGINT",
        130,
        "cycles.mcap",
    );
}

#[test]
fn sigterm_keeps_the_trajectory_and_the_summary_and_exits_143() {
    assert_interrupted_run_keeps_everything(
        "plant-sigterm",
        libc::SIGTERM,
        "SIGTERM",
        143,
        "cycles.csv",
    );
}
