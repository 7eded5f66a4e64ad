//! The balance-sim binary as a user runs it: its files, its errors, replay, design and
//! determinism. Each test works in its own directory so they run in parallel.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use balance_client::discovery::remove_ipc_files;
use balance_client::messages::trace::CycleRecord;
use balance_control::config::load_gains;
use balance_control::gains::GainSet;
use balance_control::RobotParams;
use balance_plant::closed_loop::StepRecord;
use balance_plant::daemon_record::read_record;
use balance_plant::trajectory_csv::{
    read_numeric, read_states, read_trajectory, STATES_HEADER, TRAJECTORY_HEADER,
};

mod common;
use common::{config, sim};

/// A fresh directory for one test of this file.
fn scratch(name: &str) -> PathBuf {
    common::scratch(&format!("balance-sim-{name}"))
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn assert_ok(out: &Output) {
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {}\nstderr: {}",
        out.status.code(),
        text(&out.stdout),
        text(&out.stderr)
    );
}

fn run_scenario(scenario: &Path, controller: &str, out: &Path) -> Output {
    run_scenario_with(scenario, controller, out, &[])
}

fn run_scenario_with(scenario: &Path, controller: &str, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "run",
        "--scenario",
        scenario.to_str().unwrap(),
        "--controller",
        controller,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    sim(&args)
}

/// The short scenario with `controller`, recorded to `record` (`--record`).
fn run_short_recorded(controller: &str, out: &Path, record: &Path) -> Output {
    run_scenario_with(
        &config("scenarios/short.toml"),
        controller,
        out,
        &["--record", record.to_str().unwrap()],
    )
}

/// The short scenario with hsmc on the gains file `gains`.
fn run_short_hsmc_with_gains(gains: &Path, out: &Path) -> Output {
    run_scenario_with(
        &config("scenarios/short.toml"),
        "hsmc",
        out,
        &["--gains", gains.to_str().unwrap()],
    )
}

/// `balance-sim replay` of `inputs` into `out`, plus `extra`.
fn replay(inputs: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "replay",
        "--inputs",
        inputs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    sim(&args)
}

/// Exit 2 and no panic; the stderr that explains the refusal.
#[track_caller]
fn refusal_stderr(out: &Output) -> String {
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}

/// `mcap` (balance-sim's `--record`) holds the run of trajectory `csv`: one /state and one
/// /command per row, on the simulated clock, with the row's state (the sample is the truth
/// in a scenario without noise) and currents to the bit, closed with its cycle count.
#[track_caller]
fn assert_recording_is_the_trajectory(mcap: &Path, csv: &Path) {
    let rows = read_trajectory(csv).unwrap();
    let recording = balance_foxglove::read_recording(mcap).unwrap();
    assert_eq!(recording.cycles.len(), rows.len(), "{}", mcap.display());
    assert_eq!(recording.metadata_cycles(), Some(rows.len() as u64));
    let t0 = recording.cycles[0].log_time_ns;
    for (k, (cycle, row)) in recording.cycles.iter().zip(&rows).enumerate() {
        let s = &cycle.state;
        assert_eq!(
            [
                s.x_m,
                s.x_dot_m_s,
                s.pitch_rad,
                s.pitch_rate_rad_s,
                s.yaw_rad,
                s.yaw_rate_rad_s
            ],
            row.state,
            "{}: step {k}",
            mcap.display()
        );
        assert_eq!(
            (cycle.command.i_left_a, cycle.command.i_right_a),
            (row.currents.left_a, row.currents.right_a),
            "step {k}"
        );
        assert_eq!((s.seq, s.stamp_ns), (k as u64 + 1, k as u64 * 1_000_000));
        assert_eq!(cycle.log_time_ns - t0, s.stamp_ns, "the simulated clock");
    }
}

#[test]
fn run_all_on_short_writes_every_file() {
    let dir = scratch("short-all");
    let record = dir.join("run.mcap");
    let out = run_short_recorded("all", &dir, &record);
    assert_ok(&out);
    assert!(
        !record.exists(),
        "one recording per controller, named after it"
    );
    let stdout = text(&out.stdout);
    assert!(stdout.starts_with("| controller |"), "{stdout}");
    for name in ["ahsmc", "hsmc", "lqr"] {
        let csv = dir.join(format!("{name}.csv"));
        let first_line = std::fs::read_to_string(&csv)
            .unwrap()
            .lines()
            .next()
            .unwrap()
            .to_string();
        assert_eq!(first_line, TRAJECTORY_HEADER);
        let records = read_trajectory(&csv).unwrap();
        // One row per control step: 2 s at 1 kHz, t = 0 … 1.999 s.
        assert_eq!(records.len(), 2000, "{name}");
        assert_eq!(records[0].t, 0.0);
        assert_eq!(
            records[1999].t,
            balance_control::time::seconds_from_ns(1_999_000_000)
        );
        let lqr = name == "lqr";
        assert_eq!(records[10].sliding_s.is_nan(), lqr, "{name}: S");
        assert_eq!(records[10].sliding_s3.is_nan(), lqr, "{name}: s3");
        assert!(stdout.contains(&format!("| {name} |")), "{stdout}");
        assert_recording_is_the_trajectory(&dir.join(format!("run.{name}.mcap")), &csv);
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    for name in ["ahsmc", "hsmc", "lqr"] {
        let m = &json[name];
        for key in [
            "fell",
            "fell_at_s",
            "x_settling_time_s",
            "x_overshoot_pct",
            "x_dip_m",
            "theta_max_abs_rad",
            "psi_rms_after_2s_rad",
            "i_l_peak_a",
            "i_r_peak_a",
            "disturbance",
        ] {
            assert!(m.get(key).is_some(), "{name} lacks {key}: {m}");
        }
        assert_eq!(m["fell"], false, "{name}");
    }
    assert_eq!(
        std::fs::read_to_string(dir.join("metrics.md")).unwrap(),
        stdout
    );
    let png = std::fs::read(dir.join("compare.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG"), "compare.png is not a PNG");
}

#[test]
fn a_runs_recording_replays_to_its_trajectory_like_its_csv() {
    let dir = scratch("short-record");
    let record = dir.join("ahsmc.mcap");
    assert_ok(&run_short_recorded("ahsmc", &dir, &record));
    let csv = dir.join("ahsmc.csv");
    assert_recording_is_the_trajectory(&record, &csv);
    let recording = balance_foxglove::read_recording(&record).unwrap();
    assert_eq!(
        recording.transitions,
        ["#1 start -> Balancing: ahsmc on short"],
        "it stays up"
    );

    // Its own recording replays like the trajectory file, to the byte.
    let (from_mcap, from_csv) = (dir.join("from-mcap.csv"), dir.join("from-csv.csv"));
    assert_ok(&replay(&record, &from_mcap, &[]));
    assert_ok(&replay(&csv, &from_csv, &[]));
    assert!(std::fs::read(&from_mcap).unwrap() == std::fs::read(&from_csv).unwrap());
    assert_states_match(&csv, &from_mcap);
}

#[test]
fn a_recording_that_is_not_mcap_is_refused_before_the_run() {
    let dir = scratch("record-csv");
    let record = dir.join("run.csv");
    let out = run_short_recorded("lqr", &dir, &record);
    assert_one_line_refusal(
        &out,
        &["--record", "run.csv", "records MCAP only", "FILE.mcap"],
    );
    assert!(!dir.join("lqr.csv").exists(), "refused before it ran");
}

#[test]
fn run_of_one_controller_draws_no_comparison() {
    let dir = scratch("short-lqr");
    assert_ok(&run_scenario(&config("scenarios/short.toml"), "lqr", &dir));
    assert!(dir.join("lqr.csv").exists());
    assert!(!dir.join("compare.png").exists());
    assert!(!dir.join("ahsmc.csv").exists());
}

/// Run a scenario file with `contents` and return stderr, asserting exit code 2 and no panic.
fn refused(name: &str, contents: Option<&str>) -> (String, String) {
    let dir = scratch(name);
    let scenario = dir.join(format!("{name}.toml"));
    if let Some(contents) = contents {
        std::fs::write(&scenario, contents).unwrap();
    }
    let out = run_scenario(&scenario, "lqr", &dir.join("out"));
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
    assert!(!stderr.contains("panicked"), "{name}: {stderr}");
    assert_eq!(
        stderr.lines().count(),
        1,
        "{name}: one line expected: {stderr}"
    );
    (scenario.display().to_string(), stderr)
}

#[test]
fn bad_scenarios_exit_2_naming_file_key_and_range() {
    let (file, stderr) = refused("unknown-key", Some("duration_s = 1.0\nduraton = 2.0\n"));
    assert!(stderr.contains(&file), "{stderr}");
    assert!(stderr.contains("unknown key `duraton`"), "{stderr}");
    assert!(stderr.contains("allowed keys: duration_s"), "{stderr}");

    let (file, stderr) = refused(
        "out-of-range",
        Some("duration_s = 1.0\n[noise]\ntheta = -0.001\n"),
    );
    assert!(stderr.contains(&file), "{stderr}");
    assert!(
        stderr.contains("key `noise.theta` = -0.001 is out of range; allowed finite and >= 0"),
        "{stderr}"
    );

    let (file, stderr) = refused(
        "not-multiple",
        Some("duration_s = 1.0\ncontrol_period_s = 0.001\nsubstep_s = 0.0003\n"),
    );
    assert!(stderr.contains(&file), "{stderr}");
    assert!(
        stderr.contains(
            "key `control_period_s` = 0.001 is out of range; allowed a whole multiple of \
             substep_s = 0.0003"
        ),
        "{stderr}"
    );

    let (file, stderr) = refused("missing-file", None);
    assert!(stderr.contains(&file), "{stderr}");
    assert!(stderr.contains("cannot read"), "{stderr}");
}

#[test]
fn the_papers_gains_without_the_override_exit_2_explaining_why() {
    let dir = scratch("paper-strict");
    let text_in = std::fs::read_to_string(config("gains/paper.toml")).unwrap();
    let strict: String = text_in
        .lines()
        .filter(|l| !l.starts_with("allow_unstable_surface"))
        .map(|l| format!("{l}\n"))
        .collect();
    let gains = dir.join("paper-strict.toml");
    std::fs::write(&gains, strict).unwrap();
    let out = run_short_hsmc_with_gains(&gains, &dir.join("out"));
    let stderr = refusal_stderr(&out);
    for expected in [
        gains.to_str().unwrap(),
        "lambda1 = 3, beta1 = 0.1",
        "roots",
        "beta1/lambda1 > g1/|g2|",
        "c2 > c1 > 0",
    ] {
        assert!(stderr.contains(expected), "missing {expected:?}: {stderr}");
    }
}

#[test]
fn the_papers_gains_run_with_a_loud_warning() {
    let dir = scratch("paper-loud");
    let out = run_short_hsmc_with_gains(&config("gains/paper.toml"), &dir);
    assert_ok(&out);
    assert!(
        text(&out.stderr).contains("WARNING"),
        "{}",
        text(&out.stderr)
    );
}

fn assert_states_match(closed_loop: &Path, replayed: &Path) {
    let records = read_trajectory(closed_loop).unwrap();
    let states = read_states(replayed).unwrap();
    assert_eq!(states.len(), records.len() + 1);
    for (record, (t, state)) in records.iter().zip(&states) {
        assert_eq!(record.t, *t);
        // The same plant type steps the same arithmetic, so in practice the match is exact;
        // the tolerance only allows for a future change in the order of summation.
        for (i, (a, b)) in record.state.iter().zip(state).enumerate() {
            assert!(
                (a - b).abs() <= 1e-12,
                "t = {t}, component {i}: closed loop {a} vs replay {b}"
            );
        }
    }
}

#[test]
fn replaying_a_runs_currents_reproduces_its_trajectory() {
    let dir = scratch("replay");
    assert_ok(&run_scenario(
        &config("scenarios/short.toml"),
        "ahsmc",
        &dir,
    ));
    let closed_loop = dir.join("ahsmc.csv");

    // The t, i_l, i_r columns alone, in the replay input format.
    let table = read_numeric(&closed_loop).unwrap();
    let (t, l, r) = (
        table.column("t").unwrap(),
        table.column("i_l").unwrap(),
        table.column("i_r").unwrap(),
    );
    let mut inputs = String::from("t,i_l,i_r\n");
    for (_, v) in &table.rows {
        inputs.push_str(&format!("{},{},{}\n", v[t], v[l], v[r]));
    }
    let inputs_path = dir.join("inputs.csv");
    std::fs::write(&inputs_path, inputs).unwrap();
    let replayed = dir.join("replayed.csv");
    assert_ok(&replay(
        &inputs_path,
        &replayed,
        &["--initial", "0,0,0,0,0,0"],
    ));
    let header = std::fs::read_to_string(&replayed).unwrap();
    assert_eq!(header.lines().next().unwrap(), STATES_HEADER);
    assert_states_match(&closed_loop, &replayed);

    // A trajectory file replays directly: its extra columns are ignored.
    let direct = dir.join("direct.csv");
    assert_ok(&replay(
        &closed_loop,
        &direct,
        &["--initial", "0,0,0,0,0,0", "--substep", "0.0001"],
    ));
    assert_eq!(
        std::fs::read_to_string(&direct).unwrap(),
        std::fs::read_to_string(&replayed).unwrap()
    );
}

#[test]
fn replay_holds_uneven_inputs_for_their_own_intervals_and_refuses_times_that_go_back() {
    let dir = scratch("replay-bad");
    let out_file = dir.join("out.csv");
    let run = |inputs: &Path, substep: &str| {
        replay(
            inputs,
            &out_file,
            &["--initial", "0,0,0.01,0,0,0", "--substep", substep],
        )
    };
    // Uneven, and 0.3 ms does not divide 1 ms or 1.5 ms: each row is held for its own
    // interval, the last for as long as the one before it.
    let uneven = dir.join("uneven.csv");
    std::fs::write(&uneven, "t,i_l,i_r\n0,0,0\n0.001,0,0\n0.0025,0,0\n").unwrap();
    assert_ok(&run(&uneven, "0.0003"));
    let times: Vec<f64> = read_states(&out_file)
        .unwrap()
        .iter()
        .map(|(t, _)| *t)
        .collect();
    let expected = [0.0, 0.001, 0.0025, 0.004];
    assert_eq!(times.len(), expected.len());
    for (t, e) in times.iter().zip(expected) {
        assert!((t - e).abs() < 1e-12, "{times:?}");
    }

    let back = dir.join("back.csv");
    std::fs::write(&back, "t,i_l,i_r\n0,0,0\n0.002,0,0\n0.001,0,0\n").unwrap();
    let out = run(&back, "0.0001");
    let stderr = refusal_stderr(&out);
    assert!(
        stderr.contains(&format!("{}:4:", back.display())),
        "{stderr}"
    );
    assert!(stderr.contains("after the previous row"), "{stderr}");

    let not_numbers = dir.join("bad.csv");
    std::fs::write(&not_numbers, "t,i_l,i_r\n0,0,zero\n").unwrap();
    let out = run(&not_numbers, "0.0001");
    let stderr = refusal_stderr(&out);
    assert!(
        stderr.contains("bad.csv:2: column `i_r` = \"zero\""),
        "{stderr}"
    );

    // Neither format: the error says what either would have.
    let other = dir.join("other.csv");
    std::fs::write(&other, "time,left,right\n0,0,0\n").unwrap();
    let out = run(&other, "0.0001");
    let stderr = refusal_stderr(&out);
    for expected in [
        "other.csv:1: no column `t`",
        "daemon record",
        "t_s,seq,session_id,stamp_ns",
    ] {
        assert!(stderr.contains(expected), "{expected:?} in {stderr}");
    }
}

/// The daemon's `--record` header (daemon/src/stats/record.rs, `RECORD_HEADER`), as the
/// daemon writes it: the fixture below is a file the daemon could have written.
const RECORD_HEADER: &str = "t_s,seq,session_id,stamp_ns,x,x_dot,theta,theta_dot,psi,psi_dot,\
x_d,x_d_dot,x_d_ddot,theta_d,theta_d_dot,theta_d_ddot,psi_d,psi_d_dot,psi_d_ddot,i_l,i_r,mode,\
fault,flags,reject_reason,S,s3,wake_ns,compute_ns,publish_ns,end_to_end_ns,dropped";

/// The daemon's cycle records of `records`, the k-th sample stamped at `stamp(k)` on a
/// monotonic clock far from zero (as a host's is), with stage stamps 1, 2 and 3 µs apart.
fn cycles_of(records: &[StepRecord], stamp: impl Fn(usize) -> u64) -> Vec<CycleRecord> {
    records
        .iter()
        .enumerate()
        .map(|(k, r)| CycleRecord {
            seq: k as u64 + 1,
            session_id: 42,
            stamp_ns: stamp(k),
            woke_ns: stamp(k) + 1_000,
            computed_ns: stamp(k) + 3_000,
            published_ns: stamp(k) + 6_000,
            state: r.state,
            reference: [r.x_d, 0.0, 0.0, 0.0, 0.0, 0.0, r.psi_d, 0.0, 0.0],
            i_l_a: r.currents.left_a,
            i_r_a: r.currents.right_a,
            mode: 1,
            sliding_s: r.sliding_s,
            s3: r.sliding_s3,
            ..CycleRecord::default()
        })
        .collect()
}

/// `cycles` as the daemon's `--record FILE.csv` writes them (its `CsvSink`): `t_s` from the
/// first record's stamp, a gap row before a record the ring dropped others before.
fn record_csv(cycles: &[CycleRecord]) -> String {
    let mut text = format!("{RECORD_HEADER}\n");
    let origin = cycles[0].time_ns();
    let mut last_seq: Option<u64> = None;
    for r in cycles {
        let t_s = (r.time_ns() - origin) as f64 / 1e9;
        if r.ring_dropped_before > 0 {
            let mut gap = vec![String::new(); RECORD_HEADER.split(',').count()];
            gap[0] = t_s.to_string();
            gap[1] = last_seq.map_or(String::new(), |s| (s + 1).to_string());
            gap[2] = r.session_id.to_string();
            gap[23] = (1u32 << 31).to_string();
            gap[31] = r.ring_dropped_before.to_string();
            text.push_str(&gap.join(","));
            text.push('\n');
        }
        let s = &r.state;
        let d = &r.reference;
        // As `Stage::duration_ns`: signed, empty when a stage did not happen.
        let stage = |from: u64, to: u64| {
            if from == 0 || to == 0 {
                String::new()
            } else {
                (i128::from(to) - i128::from(from)).to_string()
            }
        };
        let row = [
            t_s.to_string(),
            r.seq.to_string(),
            r.session_id.to_string(),
            r.stamp_ns.to_string(),
        ]
        .into_iter()
        .chain(s.iter().chain(d).map(f64::to_string))
        .chain([
            r.i_l_a.to_string(),
            r.i_r_a.to_string(),
            r.mode.to_string(),
            r.fault.to_string(),
            r.flags.to_string(),
            r.reject_reason.to_string(),
            r.sliding_s.to_string(),
            r.s3.to_string(),
            stage(r.stamp_ns, r.woke_ns),
            stage(r.woke_ns, r.computed_ns),
            stage(r.computed_ns, r.published_ns),
            stage(r.stamp_ns, r.published_ns),
            "0".to_owned(),
        ])
        .collect::<Vec<_>>();
        text.push_str(&row.join(","));
        text.push('\n');
        last_seq = Some(r.seq);
    }
    text
}

/// `cycles` as `balanced --record FILE.mcap` writes them (its `McapSink`).
fn record_mcap(cycles: &[CycleRecord], path: &Path) {
    let clock = balance_foxglove::WallClock::now();
    let mut recorder = balance_foxglove::McapRecorder::create(path, None, "balanced").unwrap();
    for r in cycles {
        recorder.write_cycle(r, clock.unix_ns(r.time_ns())).unwrap();
    }
    recorder.finish().unwrap();
}

/// Writes `cycles` as the daemon's CSV record and as its MCAP record (`DIR/NAME-record.csv`
/// and `.mcap`), asserts that both read to the same rows and replay to the same bytes with
/// the same note on stderr, and returns the replay's output file and stderr.
fn replay_both_records(dir: &Path, name: &str, cycles: &[CycleRecord]) -> (PathBuf, String) {
    let csv = dir.join(format!("{name}-record.csv"));
    let mcap = dir.join(format!("{name}-record.mcap"));
    std::fs::write(&csv, record_csv(cycles)).unwrap();
    record_mcap(cycles, &mcap);
    let (from_csv, from_mcap) = (read_record(&csv).unwrap(), read_record(&mcap).unwrap());
    assert_eq!(from_csv.rows.len(), from_mcap.rows.len(), "{name}: rows");
    for (i, (a, b)) in from_csv.rows.iter().zip(&from_mcap.rows).enumerate() {
        assert_eq!(a, b, "{name}: row {i} of the CSV and of the MCAP");
    }

    let replayed = dir.join(format!("{name}-replayed.csv"));
    let replayed_mcap = dir.join(format!("{name}-replayed-mcap.csv"));
    let out = replay(&csv, &replayed, &[]);
    assert_ok(&out);
    let out_mcap = replay(&mcap, &replayed_mcap, &[]);
    assert_ok(&out_mcap);
    assert!(
        std::fs::read(&replayed).unwrap() == std::fs::read(&replayed_mcap).unwrap(),
        "{name}: the MCAP record replays to other bytes than its CSV"
    );
    let stderr = text(&out.stderr);
    assert_eq!(
        text(&out_mcap.stderr),
        stderr.replace(csv.to_str().unwrap(), mcap.to_str().unwrap()),
        "{name}"
    );
    (replayed, stderr)
}

/// Where the daemon's monotonic clock stands at the records' first cycle: far from zero,
/// as a host's is.
const BASE_NS: u64 = 7_200_000_000_000;

/// The ring dropped cycles 500..=502 (one gap row stands for them, as the daemon writes
/// it) and the sample of cycle 900 was rejected (zero current): both are bridged by holding
/// the current before them, so the replay matches up to the gap and has a row per cycle kept.
fn replay_bridges_dropped_and_rejected_cycles(
    dir: &Path,
    even: &[CycleRecord],
    records: &[StepRecord],
) {
    let mut holes = even.to_vec();
    holes[900].i_l_a = 0.0;
    holes[900].i_r_a = 0.0;
    holes[900].flags = 1;
    holes[900].reject_reason = 3;
    holes[503].ring_dropped_before = 3;
    holes.drain(500..=502);
    let (replayed, stderr) = replay_both_records(dir, "holes", &holes);
    for expected in [
        "1 gap rows (3 cycles the daemon's ring dropped) and 1 rejected samples",
        "the first at line 502",
    ] {
        assert!(stderr.contains(expected), "{expected:?} in {stderr}");
    }
    let states = read_states(&replayed).unwrap();
    assert_eq!(states.len(), records.len() - 4 + 1);
    for (record, (t, state)) in records.iter().zip(&states).take(500) {
        assert!((record.t - t).abs() < 1e-12, "{} vs {t}", record.t);
        assert_eq!(&record.state, state, "t = {t}");
    }
    assert!((states[500].0 - 0.503).abs() < 1e-12, "{:?}", states[500].0);
}

/// The first samples were rejected (a stale one, then one stamped far in the future):
/// the record's axis starts at the first row's wake-up, and replay keeps that axis, so
/// every replayed row stands at its cycle's t_s (not at t_s minus where the first
/// accepted cycle happens to fall), and the trajectory is the closed loop's, shifted.
fn replay_keeps_the_axis_of_a_record_that_starts_rejected(
    dir: &Path,
    even: &[CycleRecord],
    records: &[StepRecord],
) {
    let mut late = even.to_vec();
    let rejected = |seq: u64, stamp_ns: u64, woke_ns: u64| CycleRecord {
        seq,
        session_id: 42,
        stamp_ns,
        woke_ns,
        flags: 1,
        reject_reason: 3,
        mode: 1,
        ..CycleRecord::default()
    };
    late.splice(
        0..0,
        [
            rejected(1, BASE_NS - 51_000_000, BASE_NS - 2_000_000),
            rejected(2, u64::MAX / 2, BASE_NS - 1_000_000),
        ],
    );
    let (replayed, stderr) = replay_both_records(dir, "late", &late);
    assert_eq!(
        stderr, "",
        "rejected rows before the first accepted bridge nothing"
    );
    let record = read_record(&dir.join("late-record.csv")).unwrap();
    let accepted: Vec<_> = record.cycles().filter(|c| !c.is_rejected()).collect();
    let states = read_states(&replayed).unwrap();
    assert_eq!(states.len(), accepted.len() + 1);
    assert!(
        (accepted[0].t_s - 0.002).abs() < 1e-12,
        "{}",
        accepted[0].t_s
    );
    for (cycle, (t, _)) in accepted.iter().zip(&states) {
        assert!(
            (cycle.t_s - t).abs() < 1e-12,
            "line {}: {} vs {t}",
            cycle.line,
            cycle.t_s
        );
    }
    for (record, (_, state)) in records.iter().zip(&states) {
        assert_eq!(&record.state, state);
    }
}

/// A robot's samples are not evenly spaced: each command is held for its own interval,
/// and every output row is at its sample's time.
fn replay_holds_each_command_for_its_own_interval(dir: &Path, records: &[StepRecord]) {
    let jitter = |k: usize| [0, 170_000, 40_000, 310_000, 90_000][k % 5];
    let uneven = cycles_of(records, |k| BASE_NS + k as u64 * 1_000_000 + jitter(k));
    let (replayed, _) = replay_both_records(dir, "uneven", &uneven);
    let states = read_states(&replayed).unwrap();
    assert_eq!(states.len(), records.len() + 1);
    assert_eq!(states[0].1, records[0].state);
    for (k, (t, _)) in states.iter().take(records.len()).enumerate() {
        let expected = (k as u64 * 1_000_000 + jitter(k)) as f64 / 1e9;
        assert!((t - expected).abs() < 1e-12, "row {k}: {t} vs {expected}");
    }
}

#[test]
fn replaying_the_daemons_record_of_a_run_reproduces_its_trajectory() {
    let dir = scratch("replay-record");
    assert_ok(&run_scenario(&config("scenarios/short.toml"), "hsmc", &dir));
    let closed_loop = dir.join("hsmc.csv");
    let records = read_trajectory(&closed_loop).unwrap();
    let even = cycles_of(&records, |k| BASE_NS + k as u64 * 1_000_000);

    // Evenly stamped, no initial state given: the first row's state is the start, its
    // commands are the inputs, and the times are the record's t_s.
    let (replayed, stderr) = replay_both_records(&dir, "even", &even);
    assert_eq!(stderr, "", "nothing was bridged");
    assert_states_match(&closed_loop, &replayed);

    replay_bridges_dropped_and_rejected_cycles(&dir, &even, &records);
    replay_keeps_the_axis_of_a_record_that_starts_rejected(&dir, &even, &records);
    replay_holds_each_command_for_its_own_interval(&dir, &records);
}

#[test]
fn design_reproduces_the_default_surface_and_its_file_runs() {
    let dir = scratch("design");
    let gains = dir.join("designed.toml");
    let out = sim(&[
        "design",
        "--omega",
        "2",
        "--lambda1",
        "1",
        "--out",
        gains.to_str().unwrap(),
    ]);
    assert_ok(&out);
    let stdout = text(&out.stdout);
    for expected in [
        "beta1 = 0.774",
        "c1 = 0.667",
        "c2 = 4.27",
        "roots",
        "-2.0000",
    ] {
        assert!(stdout.contains(expected), "missing {expected:?}: {stdout}");
    }
    let loaded = load_gains(&gains, &RobotParams::default()).unwrap();
    assert_eq!(loaded.gains, GainSet::DEFAULT);
    assert!(loaded.warnings.is_empty());
    assert_ok(&run_short_hsmc_with_gains(&gains, &dir.join("out")));
}

#[test]
fn design_refuses_a_bad_omega() {
    let out = sim(&["design", "--omega", "-1"]);
    let stderr = refusal_stderr(&out);
    assert!(stderr.contains("omega = -1"), "{stderr}");
}

#[test]
fn two_runs_of_noisy_delayed_are_identical() {
    // One controller per run: `all` would also draw compare.png, which takes longer than the
    // three simulations together in a debug build and proves nothing about determinism.
    let scenario = config("scenarios/noisy-delayed.toml");
    for controller in ["ahsmc", "hsmc", "lqr"] {
        let (a, b) = (
            scratch(&format!("determinism-{controller}-a")),
            scratch(&format!("determinism-{controller}-b")),
        );
        assert_ok(&run_scenario(&scenario, controller, &a));
        assert_ok(&run_scenario(&scenario, controller, &b));
        for file in [format!("{controller}.csv"), "metrics.json".to_string()] {
            let (x, y) = (
                std::fs::read(a.join(&file)).unwrap(),
                std::fs::read(b.join(&file)).unwrap(),
            );
            assert!(x == y, "{file} differs between two runs");
        }
    }
}

/// Exit 2 with exactly one line on stderr that contains every `expected`, and no panic.
fn assert_one_line_refusal(out: &Output, expected: &[&str]) {
    let stderr = refusal_stderr(out);
    assert_eq!(stderr.lines().count(), 1, "one line expected: {stderr}");
    assert!(
        !stderr.contains("panicked") && !stderr.contains("backtrace"),
        "{stderr}"
    );
    for e in expected {
        assert!(stderr.contains(e), "no {e:?} in {stderr}");
    }
}

#[test]
fn balance_sim_usage_errors_are_one_line() {
    assert_one_line_refusal(
        &sim(&["design", "--omega", "abc"]),
        &["balance-sim: error:", "--omega", "abc"],
    );
    assert_one_line_refusal(&sim(&["design", "--omega", "nan"]), &["omega = NaN"]);
    assert_one_line_refusal(
        &sim(&["design", "--omega", "2", "--lambda1", "inf"]),
        &["lambda1 = inf"],
    );
}

fn plant_prefix() -> String {
    format!("plantcli{}_", std::process::id())
}

fn plant(args: &[String]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_balance-plant"))
        .args(args)
        .output()
        .expect("balance-plant runs")
}

/// A balance-plant command line that would run the short scenario in lockstep, plus `extra`.
fn plant_args(out: &Path, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = [
        "--scenario",
        config("scenarios/short.toml").to_str().unwrap(),
        "--mode",
        "lockstep",
        "--out",
        out.to_str().unwrap(),
        "--ipc-prefix",
        &plant_prefix(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

#[test]
fn balance_plant_refuses_unbounded_and_non_finite_numbers_in_one_line() {
    let dir = scratch("plant-numbers");
    let out = dir.join("t.csv");
    for (extra, flag) in [
        (&["--duration", "1e12"][..], "--duration"),
        (&["--duration", "nan"][..], "--duration"),
        (&["--duration", "inf"][..], "--duration"),
        (&["--duration=-1"][..], "--duration"),
        (&["--duration", "0"][..], "--duration"),
        (
            &["--connect-timeout-ms", "18446744073709551615"][..],
            "--connect-timeout-ms",
        ),
        (&["--lockstep-timeout-ms", "0"][..], "--lockstep-timeout-ms"),
        (
            &["--command-timeout-ms", "60001"][..],
            "--command-timeout-ms",
        ),
        (&["--rt-priority", "100"][..], "--rt-priority"),
        (&["--reverse-wheel", "middle"][..], "--reverse-wheel"),
    ] {
        let args = plant_args(&out, extra);
        assert_one_line_refusal(&plant(&args), &["balance-plant:", flag]);
        assert!(
            !out.exists(),
            "{extra:?}: a refused command line created --out"
        );
    }
}

#[test]
fn balance_plant_checks_out_before_connecting() {
    let dir = scratch("plant-out");
    let missing = dir.join("no-such-dir").join("t.csv");
    // No daemon runs: if --out were checked only at the end, this would wait for one first.
    let args = plant_args(&missing, &["--connect-timeout-ms", "600000"]);
    assert_one_line_refusal(
        &plant(&args),
        &[
            "balance-plant: --out",
            missing.to_str().unwrap(),
            "cannot create",
            "No such file or directory",
        ],
    );
    // So is --record: a name that is not MCAP, a place it cannot be.
    let out = dir.join("t.csv");
    let missing = dir.join("no-such-dir").join("run.mcap");
    for (record, expected) in [
        (
            dir.join("run.csv"),
            vec!["balance-plant: --record", "records MCAP only"],
        ),
        (
            missing.clone(),
            vec![
                "balance-plant: --record: cannot create",
                missing.to_str().unwrap(),
                "No such file or directory",
            ],
        ),
    ] {
        let args = plant_args(
            &out,
            &[
                "--connect-timeout-ms",
                "600000",
                "--record",
                record.to_str().unwrap(),
            ],
        );
        assert_one_line_refusal(&plant(&args), &expected);
    }
}

#[test]
fn sigbus_in_balance_plant_prints_one_line_and_exits_135() {
    let dir = scratch("plant-sigbus");
    // No daemon: lockstep probes for one for the whole connect timeout.
    let args = plant_args(&dir.join("t.csv"), &["--connect-timeout-ms", "60000"]);
    let child = Command::new(env!("CARGO_BIN_EXE_balance-plant"))
        .args(&args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("balance-plant starts");
    let pid = child.id();
    let catches_sigbus = || {
        std::fs::read_to_string(format!("/proc/{pid}/status"))
            .unwrap_or_default()
            .lines()
            .find_map(|l| l.strip_prefix("SigCgt:"))
            .and_then(|mask| u64::from_str_radix(mask.trim(), 16).ok())
            .is_some_and(|mask| mask & (1 << (libc::SIGBUS - 1)) != 0)
    };
    let installed = (0..500).any(|_| {
        std::thread::sleep(std::time::Duration::from_millis(10));
        catches_sigbus()
    });
    assert!(installed, "balance-plant never installed a SIGBUS handler");
    // SAFETY: signals the child started above, which has not been waited for yet.
    assert_eq!(unsafe { libc::kill(pid as i32, libc::SIGBUS) }, 0);
    let out = child.wait_with_output().expect("balance-plant ends");
    remove_ipc_files(|name| name.starts_with(&plant_prefix()));
    assert_eq!(out.status.code(), Some(135), "{}", text(&out.stderr));
    assert_eq!(
        text(&out.stderr),
        "balance-plant: shared memory exhausted (SIGBUS): /dev/shm is full\n"
    );
}

#[test]
fn a_realtime_plant_that_no_daemon_answers_says_so_and_fails_after_a_second() {
    let dir = scratch("plant-no-daemon");
    let out = dir.join("t.csv");
    let mut args = plant_args(
        &out,
        &["--robot-name", "nobody-serves-this", "--duration", "30"],
    );
    // The same run in realtime: a wrong robot name would otherwise run 30 s on zero current.
    let mode = args.iter().position(|a| a == "lockstep").unwrap();
    args[mode] = "realtime".into();
    let started = std::time::Instant::now();
    let ran = plant(&args);
    let err = text(&ran.stderr);
    assert_eq!(ran.status.code(), Some(2), "{err}");
    assert!(
        started.elapsed() < std::time::Duration::from_secs(20),
        "it gave up long before the 30 s run would end"
    );
    for part in [
        "no daemon answered within 1 s",
        "\"nobody-serves-this\"",
        &format!("ipc prefix \"{}\"", plant_prefix()),
        "balancectl list --ipc-prefix",
    ] {
        assert!(err.contains(part), "missing {part:?} in: {err}");
    }
    // What it ran on the way (zero current) is still written.
    let trajectory = std::fs::read_to_string(&out).unwrap();
    assert!(trajectory.lines().count() > 1, "{trajectory}");
}
