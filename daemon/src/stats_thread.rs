//! The statistics thread: folds the control thread's records, logs its transitions and
//! verdicts, publishes telemetry, writes `--record` and `--hlog` as it goes, speaks to systemd
//! and prints the status line. Everything here may allocate, lock and block; nothing here is
//! on the control path.

use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::{mpsc, Arc};
use std::thread;
use std::time::{Duration, SystemTime};

use balance_client::{
    IpcSettings, Mode, RejectReason, Request, RequestVerdict, Telemetry, TelemetryPublisher,
    VerdictEntry,
};
use balance_control::ControllerKind;

use crate::alloc_pool;
use crate::cycle::{monotonic_ns, CycleConsumer, CycleRecord};
use crate::lifecycle::Transition;
use crate::sdnotify::{LoopHealth, SdNotify, StatusSummary};
use crate::setpoint_intake::SetpointIntake;
use crate::shared_status::SharedStatus;
use crate::stats::{CsvSink, HlogWriter, RecordSink, Stage, Stats};

/// What the statistics thread needs. It also speaks systemd's notification protocol when
/// `NOTIFY_SOCKET` is set, with the watchdog from `WATCHDOG_USEC` ([`crate::sdnotify`]): the
/// service manager passes those in the environment, so they are not settings.
pub struct StatsThreadSettings {
    pub robot_name: String,
    pub ipc: IpcSettings,
    pub budget_ns: u64,
    pub telemetry_period_ns: u64,
    pub controller: ControllerKind,
    pub config_hash: u64,
    /// `--record`: every cycle, through a [`RecordSink`].
    pub record_path: Option<PathBuf>,
    /// `--hlog`: the latency interval log, one interval a second.
    pub hlog_path: Option<PathBuf>,
    /// Print a one-line status to stderr once a second.
    pub status_line: bool,
}

/// What the statistics thread hands back when the control thread has ended.
pub struct StatsOutcome {
    pub stats: Stats,
    pub ring_drops: u64,
    pub errors: Vec<String>,
    /// Writing `--record` or `--hlog` failed at some point (logged when it happened): the exit
    /// code says so.
    pub record_failed: bool,
    /// Failed writes of `--record` and `--hlog`.
    pub record_write_errors: u64,
    /// Transitions the log missed (never expected): the exit code says so.
    pub transitions_lost: u64,
    /// Transitions logged.
    pub transitions: u64,
}

/// What the statistics thread learned from the control thread's transition and verdict rings.
#[derive(Debug, Clone, Copy, Default)]
pub struct ReportState {
    /// Index of the newest transition logged.
    pub transitions: u64,
    /// Transitions missing from the log: gaps in the indices.
    pub transition_gaps: u64,
    /// The newest verdicts, newest first.
    pub verdicts: [VerdictEntry; Telemetry::VERDICTS],
    /// `seq` of the newest request taken.
    pub last_setpoint_seq: u64,
    /// `--record` and `--hlog` write failures.
    pub record_write_errors: u64,
}

impl ReportState {
    /// Keeps `verdict` as the newest.
    pub fn remember(&mut self, verdict: VerdictEntry) {
        self.verdicts.copy_within(0..Telemetry::VERDICTS - 1, 1);
        self.verdicts[0] = verdict;
        self.last_setpoint_seq = verdict.seq;
    }

    /// Counts `t`, and any transitions between the previous one and it that never arrived.
    pub fn count(&mut self, t: &Transition) {
        self.transition_gaps += t.index.saturating_sub(self.transitions + 1);
        self.transitions = self.transitions.max(t.index);
    }
}

/// The telemetry snapshot of `stats`, the newest record and what the rings reported.
pub fn telemetry_snapshot(
    stats: &Stats,
    latest: &CycleRecord,
    shared: &SharedStatus,
    settings: &StatsThreadSettings,
    reports: &ReportState,
    ring_drops: u64,
    uptime_ns: u64,
) -> Telemetry {
    let c = stats.counters();
    let mut t = Telemetry::zeroed();
    t.uptime_ns = uptime_ns;
    t.config_hash = settings.config_hash;
    t.cycles = c.cycles;
    t.commands_published = c.commands_published;
    t.rejected = c.rejected;
    t.rejected_by_reason = c.rejected_by_reason;
    t.deadline_misses = c.deadline_misses;
    t.seq_gap_samples = c.seq_gap_samples;
    t.ring_drops = ring_drops;
    t.allocator_fallbacks = alloc_pool::fallbacks();
    t.saturated_cycles = c.saturated;
    t.slew_limited_cycles = c.slew_limited;
    t.weight_clamps = c.weight_clamps;
    t.setpoint_rejections = shared.setpoint_rejections.load(Ordering::Relaxed);
    for stage in Stage::ALL {
        t.latency_ns[stage.index()] = stats.percentiles(stage);
    }
    t.sliding_s = latest.sliding_s;
    t.sliding_s3 = latest.s3;
    t.weight_norms = latest.weight_norms;
    t.f_hat = latest.f_hat;
    t.f_nominal = latest.f_nominal;
    t.spin_duty = if uptime_ns > 0 {
        shared.spin_ns.load(Ordering::Relaxed) as f64 / uptime_ns as f64
    } else {
        0.0
    };
    t.hybrid_fallbacks = shared.hybrid_fallbacks.load(Ordering::Relaxed);
    t.hybrid_spin_duty = f64::from_bits(shared.hybrid_spin_duty_bits.load(Ordering::Relaxed));
    t.hybrid_max_spin_duty =
        f64::from_bits(shared.hybrid_max_spin_duty_bits.load(Ordering::Relaxed));
    t.mode = shared.mode.load(Ordering::Relaxed);
    t.fault = shared.fault.load(Ordering::Relaxed);
    t.last_transition_cause = shared.cause.load(Ordering::Relaxed);
    t.rt_status = shared.rt_status.load(Ordering::Relaxed);
    t.set_controller(settings.controller.name());
    t.last_setpoint_seq = reports.last_setpoint_seq;
    t.verdicts = reports.verdicts;
    t.transitions = reports.transitions;
    t.transitions_lost = reports.transition_gaps;
    t.record_write_errors = reports.record_write_errors;
    t
}

/// Says at once, not at exit, that `flag`'s output (`--record`, `--hlog`) failed: an
/// operator watching the journal must know the record has stopped while the robot still
/// runs. Counted for telemetry and the exit code.
fn fail_record(
    flag: &str,
    what: &str,
    e: impl std::fmt::Display,
    errors: &mut Vec<String>,
    reports: &mut ReportState,
) {
    let message = format!("{flag} {what} failed: {e}; recording stopped");
    eprintln!("balanced: {message}");
    errors.push(message);
    reports.record_write_errors += 1;
}

/// Brings the run-wide latency histograms up to date, and the `--hlog` interval in progress
/// with them.
fn sync_latencies(stats: &mut Stats, hlog: &mut Option<HlogWriter>) {
    match hlog.as_mut() {
        Some(log) => stats.sync(|stage, h| log.add(stage, h)),
        None => stats.sync(|_, _| {}),
    }
}

/// The log line of one transition (stderr, the journal under systemd).
fn log_transition(uptime_ns: u64, t: &Transition) {
    eprintln!(
        "balanced: [{:.3} s] #{} {}",
        uptime_ns as f64 / 1e9,
        t.index,
        t.describe()
    );
}

/// The log line of one request's verdict.
fn log_verdict(uptime_ns: u64, v: &VerdictEntry) {
    let request = Request::from_code(v.request)
        .map(|r| format!("{r:?}"))
        .unwrap_or_else(|_| format!("code {}", v.request));
    let verdict = v.decode_verdict().unwrap_or(RequestVerdict::UnknownRequest);
    let what = if v.request == Request::None.code() {
        "setpoint".to_string()
    } else {
        format!("request {request}")
    };
    if verdict.is_accepted() {
        eprintln!(
            "balanced: [{:.3} s] {what} (seq {}) accepted",
            uptime_ns as f64 / 1e9,
            v.seq
        );
    } else {
        eprintln!(
            "balanced: [{:.3} s] {what} (seq {}) refused: {}",
            uptime_ns as f64 / 1e9,
            v.seq,
            verdict.describe()
        );
    }
}

/// Start the statistics thread; it runs until the ring is abandoned and drained. Returns once
/// it has subscribed to setpoints: a daemon that cannot hear its operators does not start.
pub fn spawn_stats_thread(
    settings: StatsThreadSettings,
    mut consumer: CycleConsumer,
    shared: Arc<SharedStatus>,
) -> std::io::Result<thread::JoinHandle<StatsOutcome>> {
    let (intake_ready, intake_result) = mpsc::channel();
    let handle = thread::Builder::new()
        .name("balanced-stats".into())
        .spawn(move || {
            let mut intake = match SetpointIntake::open(&settings.robot_name, &settings.ipc) {
                Ok(intake) => {
                    let _ = intake_ready.send(Ok(()));
                    Some(intake)
                }
                Err(e) => {
                    let _ = intake_ready.send(Err(e.to_string()));
                    None
                }
            };
            let mut errors = Vec::new();
            let mut stats = Stats::new(settings.budget_ns);
            let publisher = match TelemetryPublisher::builder(&settings.robot_name)
                .ipc(settings.ipc.clone())
                .create()
            {
                Ok(p) => Some(p),
                Err(e) => {
                    errors.push(format!("telemetry disabled: {e}"));
                    None
                }
            };
            let mut reports = ReportState::default();
            let mut sink: Option<Box<dyn RecordSink>> = match &settings.record_path {
                Some(path) => match CsvSink::create(path) {
                    Ok(csv) => Some(Box::new(csv)),
                    Err(e) => {
                        fail_record("--record", "create", e, &mut errors, &mut reports);
                        None
                    }
                },
                None => None,
            };
            let mut hlog = match &settings.hlog_path {
                Some(path) => match HlogWriter::create(path, SystemTime::now(), monotonic_ns()) {
                    Ok(log) => Some(log),
                    Err(e) => {
                        fail_record("--hlog", "create", e, &mut errors, &mut reports);
                        None
                    }
                },
                None => None,
            };
            let mut notify = match SdNotify::from_env() {
                Ok(notify) => notify,
                Err(e) => {
                    // Printed now, not with the errors at exit: under systemd a daemon that
                    // cannot say READY=1 is killed at the start timeout, and the journal
                    // should say why.
                    eprintln!("balanced: systemd notification disabled: {e}");
                    None
                }
            };
            let started = monotonic_ns();
            let mut next_telemetry = started;
            let mut next_status = started + 1_000_000_000;
            let mut latest = CycleRecord::default();
            let mut seq = 0u64;
            loop {
                let abandoned = consumer.is_abandoned();
                let mut new_verdicts = false;
                if let Some(intake) = intake.as_mut() {
                    intake.hand_over(&mut consumer);
                }
                // Transitions and verdicts first: they happened before the records that
                // follow them were pushed, and a request's sender is waiting.
                while let Some(t) = consumer.pop_transition() {
                    log_transition(t.at_ns.saturating_sub(started), &t);
                    reports.count(&t);
                }
                while let Some(v) = consumer.pop_verdict() {
                    log_verdict(monotonic_ns() - started, &v);
                    reports.remember(v);
                    new_verdicts = true;
                }
                reports.transition_gaps = reports
                    .transition_gaps
                    .max(shared.transitions_unbuffered.load(Ordering::Relaxed));
                while let Some(record) = consumer.pop() {
                    stats.fold(&record);
                    if let Some(s) = sink.as_mut() {
                        if let Err(e) = s.write(&record) {
                            fail_record("--record", "write", e, &mut errors, &mut reports);
                            sink = None;
                        }
                    }
                    latest = record;
                }
                let now = monotonic_ns();
                if let Some(n) = notify.as_mut() {
                    if abandoned || shared.stop.load(Ordering::Relaxed) {
                        n.stopping();
                    }
                    n.tick(loop_health(&stats, &shared), now);
                }
                let telemetry_due = now >= next_telemetry || abandoned || new_verdicts;
                let status_line_due = settings.status_line && now >= next_status;
                let hlog_due = hlog.as_ref().is_some_and(|log| log.interval_due(now));
                // Latencies reach the run-wide histograms when something is about to read
                // them (or an hlog interval ends), not per record: see `Stats::sync`.
                if telemetry_due
                    || status_line_due
                    || hlog_due
                    || notify.as_ref().is_some_and(|n| n.status_due(now))
                {
                    sync_latencies(&mut stats, &mut hlog);
                }
                if let Some(log) = hlog.as_mut().filter(|_| hlog_due) {
                    if let Err(e) = log.write_interval(now) {
                        fail_record("--hlog", "write", e, &mut errors, &mut reports);
                        hlog = None;
                    }
                }
                if let Some(n) = notify.as_mut() {
                    if n.status_due(now) {
                        n.send_status(status_summary(&stats, &shared), now);
                    }
                }
                if telemetry_due {
                    next_telemetry = now + settings.telemetry_period_ns;
                    let mut t = telemetry_snapshot(
                        &stats,
                        &latest,
                        &shared,
                        &settings,
                        &reports,
                        consumer.drops(),
                        now - started,
                    );
                    seq += 1;
                    t.seq = seq;
                    if let Some(p) = &publisher {
                        let _ = p.publish(&t);
                    }
                    // Flushed once per telemetry interval: a SIGKILL loses at most that much
                    // of the record.
                    if let Some(s) = sink.as_mut() {
                        if let Err(e) = s.flush() {
                            fail_record("--record", "flush", e, &mut errors, &mut reports);
                            sink = None;
                        }
                    }
                }
                // A monitor that connected since the last tick gets the history sample only
                // when the publisher next acts; do that every tick, not only at 10 Hz.
                if let Some(p) = &publisher {
                    let _ = p.update_connections();
                }
                if status_line_due {
                    next_status = now + 1_000_000_000;
                    let e2e = stats.percentiles(Stage::EndToEnd);
                    let mode = Mode::from_code(shared.mode.load(Ordering::Relaxed))
                        .map(|m| format!("{m:?}"))
                        .unwrap_or_else(|_| "?".into());
                    eprint!(
                        "\rbalanced: {mode:<9} cycles {:>7}  x {:>7.3} m  theta {:>7.4} rad  \
                         e2e p50 {:>6.1} us p99 {:>6.1} us  misses {}   ",
                        stats.counters().cycles,
                        latest.state[0],
                        latest.state[2],
                        e2e[0] as f64 / 1e3,
                        e2e[2] as f64 / 1e3,
                        stats.counters().deadline_misses,
                    );
                    let _ = std::io::stderr().flush();
                }
                if abandoned && consumer.is_empty() {
                    break;
                }
                thread::sleep(Duration::from_millis(2));
            }
            if settings.status_line {
                eprintln!();
            }
            if let Some(s) = sink {
                if let Err(e) = s.finish() {
                    fail_record("--record", "flush", e, &mut errors, &mut reports);
                }
            }
            // What arrived since the last view, and the last (short) interval of the hlog.
            sync_latencies(&mut stats, &mut hlog);
            if let Some(mut log) = hlog {
                if let Err(e) = log.write_interval(monotonic_ns()) {
                    fail_record("--hlog", "write", e, &mut errors, &mut reports);
                }
            }
            let transitions_lost = reports.transition_gaps + consumer.side_drops();
            if transitions_lost > 0 {
                errors.push(format!(
                    "{transitions_lost} transitions or verdicts were lost between the control \
                     thread and the log"
                ));
            }
            if let Some(n) = &notify {
                if n.send_failures() > 0 {
                    errors.push(format!(
                        "sd_notify: {} messages were not delivered",
                        n.send_failures()
                    ));
                }
                let (sent, withheld) = n.watchdog_counts();
                if withheld > 0 {
                    errors.push(format!(
                        "systemd watchdog: {withheld} of {} pings withheld for unhealthy \
                         intervals",
                        sent + withheld
                    ));
                }
            }
            if let Some(failed) = intake.as_ref().map(|i| i.receive_errors()) {
                if failed > 0 {
                    errors.push(format!("{failed} setpoint receives failed"));
                }
            }
            StatsOutcome {
                ring_drops: consumer.drops(),
                stats,
                errors,
                record_failed: reports.record_write_errors > 0,
                record_write_errors: reports.record_write_errors,
                transitions_lost,
                transitions: reports.transitions,
            }
        })?;
    match intake_result.recv() {
        Ok(Ok(())) => Ok(handle),
        // The thread carries on until the control side of the rings is dropped, then ends.
        Ok(Err(e)) => Err(std::io::Error::other(format!(
            "cannot subscribe to setpoints: {e}"
        ))),
        Err(_) => Err(std::io::Error::other(
            "the statistics thread died during setup",
        )),
    }
}

/// The loop's health for the systemd watchdog: the control thread's heartbeat and the counters
/// folded so far.
fn loop_health(stats: &Stats, shared: &SharedStatus) -> LoopHealth {
    let c = stats.counters();
    LoopHealth {
        heartbeat: shared.heartbeat.load(Ordering::Relaxed),
        wait_bound_ns: shared.wait_bound_ns.load(Ordering::Relaxed),
        mode: shared.mode.load(Ordering::Relaxed),
        cycles: c.cycles,
        deadline_misses: c.deadline_misses,
        stale_rejections: c
            .rejected_by_reason
            .get(RejectReason::Stale.index())
            .copied()
            .unwrap_or(0),
    }
}

/// The `STATUS=` summary of the run so far; `health` is filled by [`SdNotify::send_status`].
/// Walks the end-to-end histogram, so call it only when a status is due.
fn status_summary(stats: &Stats, shared: &SharedStatus) -> StatusSummary {
    let e2e = stats.percentiles(Stage::EndToEnd);
    StatusSummary {
        mode: shared.mode.load(Ordering::Relaxed),
        fault: shared.fault.load(Ordering::Relaxed),
        cycles: stats.counters().cycles,
        e2e_p50_ns: e2e[0],
        e2e_p99_ns: e2e[2],
        deadline_misses: stats.counters().deadline_misses,
        health: crate::sdnotify::Health::Healthy,
    }
}

#[cfg(test)]
mod controller_name_tests {
    use balance_client::Telemetry;
    use balance_control::ControllerKind;

    #[test]
    fn every_registered_controller_travels_by_its_whole_name() {
        for &kind in ControllerKind::ALL {
            let mut t = Telemetry::zeroed();
            t.set_controller(kind.name());
            assert_eq!(t.controller(), Some(kind.name()));
        }
    }
}
