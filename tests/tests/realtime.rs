//! The realtime closed loop, in a test binary of its own: cargo runs test binaries one after
//! another, so the lockstep tests (which load both cores flat out) cannot starve this one's
//! plant of CPU and make a timing failure out of a scheduling one.

use std::sync::Mutex;

use balance_tests::{read_csv, Namespace, EVENT_LOOP};
use balanced::cycle::flags::{GAP, REJECTED};
use balanced::stats::ExitReport;

/// The realtime tests run one at a time, for the same reason this binary exists.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The plant's log and the daemon's report and record of a [`realtime_run`].
struct Realtime {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
    report: String,
    exit_report: ExitReport,
    plant_out: String,
    /// Rows of the daemon's `--record` that stand for a cycle, and gap rows (ring drops).
    record_cycles: usize,
    record_gaps: usize,
    /// The `--record` cycles: (seq, session, rejected, i_l, i_r), in order.
    cycles: Vec<RecordedCycle>,
}

/// One cycle of the daemon's `--record`.
#[derive(Debug, Clone, Copy)]
struct RecordedCycle {
    seq: u64,
    session_id: u64,
    rejected: bool,
    i_l: f64,
    i_r: f64,
}

/// Runs `controller` with the `loop_sets` overrides against the realtime plant (paper-nominal, SCHED_FIFO 5
/// below the daemon's 10, as a hardware driver runs) for `seconds`, and checks what every
/// realtime run must show whatever its wait: the robot stayed up the whole time (one plant
/// row per 1 kHz step, |theta| < 0.5 rad) and the control thread never fell back to the
/// allocator.
fn realtime_run(test: &str, controller: &str, loop_sets: &[&str], seconds: usize) -> Realtime {
    let ns = Namespace::new(test);
    let config = ns.daemon_config(controller, loop_sets);
    let duration = seconds.to_string();
    let plant = ns.run_with_plant(
        &config,
        "paper-nominal.toml",
        "realtime",
        &["--duration", &duration, "--rt-priority", "5"],
    );
    let (header, rows) = read_csv(&plant.csv);
    let theta = header.iter().position(|h| h == "theta").unwrap();
    let max_theta = rows
        .iter()
        .map(|r| r[theta].parse::<f64>().unwrap().abs())
        .fold(0.0, f64::max);
    assert_eq!(
        rows.len(),
        seconds * 1_000,
        "{seconds} s at 1 kHz: the robot stayed up"
    );
    assert!(
        max_theta < 0.5,
        "the robot must stay up: max |theta| {max_theta}"
    );
    let report = plant.report;
    let exit_report = plant.exit_report;
    assert_eq!(exit_report.allocator_fallbacks, 0, "{report}");
    // Read here: the namespace, and the record with it, is removed when it is dropped.
    let (record_header, record_rows) = read_csv(&plant.record);
    let flags = record_header.iter().position(|h| h == "flags").unwrap();
    let record_gaps = record_rows
        .iter()
        .filter(|r| r[flags].parse::<u32>().is_ok_and(|f| f & GAP != 0))
        .count();
    let col = |name: &str| record_header.iter().position(|h| h == name).unwrap();
    let (seq, session, i_l, i_r) = (col("seq"), col("session_id"), col("i_l"), col("i_r"));
    let cycles = record_rows
        .iter()
        .filter(|r| r[flags].parse::<u32>().is_ok_and(|f| f & GAP == 0))
        .map(|r| RecordedCycle {
            seq: r[seq].parse().unwrap(),
            session_id: r[session].parse().unwrap(),
            rejected: r[flags].parse::<u32>().unwrap() & REJECTED != 0,
            i_l: r[i_l].parse().unwrap(),
            i_r: r[i_r].parse().unwrap(),
        })
        .collect();
    Realtime {
        header,
        rows,
        report,
        exit_report,
        plant_out: plant.stdout,
        record_cycles: record_rows.len() - record_gaps,
        record_gaps,
        cycles,
    }
}

impl Realtime {
    /// The invariants of a realtime run, which hold however busy the machine is: every
    /// sample the plant sent is accounted for, every one the daemon took was answered, and
    /// every rejected one with zero current.
    fn assert_every_sample_accounted_for(&self) {
        let Realtime {
            report,
            exit_report,
            record_cycles,
            record_gaps,
            cycles: recorded,
            ..
        } = self;
        let (record_cycles, record_gaps) = (*record_cycles, *record_gaps);
        // Invariants, not timing: how many samples a busy machine delays past the stale limit
        // or overwrites in the buffer of one is luck, but every one of them is accounted for.
        let cycles = exit_report.counts.cycles;
        let published = exit_report.counts.commands_published;
        let rejected = exit_report.counts.rejected;
        let ring_drops = exit_report.ring_drops;
        // Nothing lost: the record has a row for every cycle, or a gap row for what the ring
        // dropped, and the drops are reported.
        assert_eq!(record_cycles, cycles as usize, "{report}");
        assert_eq!(record_gaps > 0, ring_drops > 0, "{report}");
        // Every sample the daemon took was answered: accepted ones by the controller, rejected
        // ones with zero current.
        assert_eq!(
            published, cycles,
            "every cycle published a command\n{report}"
        );
        let recorded_rejected = recorded.iter().filter(|c| c.rejected).count() as u64;
        if ring_drops == 0 {
            assert_eq!(recorded_rejected, rejected, "{report}");
        }
        for c in recorded.iter().filter(|c| c.rejected) {
            assert_eq!(
                (c.i_l, c.i_r),
                (0.0, 0.0),
                "a rejected sample got current: {c:?}"
            );
        }
        // One driver session, one plant: its seqs only increase, each taken at most once.
        let session = recorded.first().expect("cycles recorded").session_id;
        assert!(recorded.iter().all(|c| c.session_id == session), "{report}");
        assert!(
            recorded.windows(2).all(|w| w[0].seq < w[1].seq),
            "a sample taken twice or out of order"
        );
        // Every sample the plant sent (one per row of its log) is accounted for: lost before
        // the daemon's subscriber connected (seqs before the first it saw), taken by the daemon
        // (answered or rejected), missed (a gap in seq: overwritten, or dropped from the record
        // by a full ring), or after the last one the daemon saw (lost when the plant exited).
        let sent = self.rows.len() as u64;
        let (first, last) = (recorded[0].seq, recorded.last().unwrap().seq);
        assert!(last <= sent, "seq {last} of {sent} samples sent");
        let answered = cycles - rejected;
        // The record's seq gaps hold the overwritten samples and the cycles whose record the
        // ring dropped (those ran and were answered, and are known only by count).
        let missed = (last - first + 1) - recorded.len() as u64 - ring_drops;
        let before = first - 1;
        let after = sent - last;
        println!(
            "measured: sent {sent} = lost while connecting {before} + answered {answered} + \
             rejected {rejected} + missed {missed} + after the last seen {after}; ring drops \
             {ring_drops}"
        );
        assert_eq!(
            before + answered + rejected + ring_drops + missed + after,
            sent,
            "{report}"
        );
    }
}

#[test]
fn realtime_loop_balances_and_counts_every_cycle() {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let run = realtime_run("realtime", "ahsmc", EVENT_LOOP, 5);
    let Realtime {
        header,
        rows,
        report,
        plant_out,
        ..
    } = &run;
    let x = header.iter().position(|h| h == "x").unwrap();
    let final_x = rows.last().unwrap()[x].parse::<f64>().unwrap();
    assert!(
        final_x > 0.8 && final_x < 1.2,
        "x approaches 1 m: {final_x}"
    );

    run.assert_every_sample_accounted_for();
    assert!(report.contains("deadline misses"), "{report}");
    assert!(plant_out.contains("with a fresh command"), "{plant_out}");
}

#[test]
fn hybrid_wait_balances_with_spin_like_latency() {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let run = realtime_run(
        "hybrid",
        "hsmc",
        &["loop.trigger=on-state", "loop.wait=hybrid"],
        3,
    );
    run.assert_every_sample_accounted_for();
}
