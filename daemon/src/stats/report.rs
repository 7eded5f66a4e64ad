//! The exit report: one [`ExitReport`] built from the run's statistics, printed for people
//! (its `Display`, on stdout at exit) and written for programs (`--report-json`, read back by
//! the bench). Both come from the same struct, so they cannot disagree.

use std::collections::BTreeMap;
use std::fmt;
use std::io;
use std::path::Path;

use balance_client::RejectReason;
use serde::{Deserialize, Serialize};

use super::fold::Stats;
use super::stage::Stage;
use balance_client::rt::{
    describe_status_bits, AFFINITY_OK, DMA_LATENCY_OK, MLOCK_OK, SCHED_FIFO_OK, STACK_PREFAULTED,
};

/// [`ExitReport::version`] of this build: raised when a field changes meaning or goes away.
pub const EXIT_REPORT_VERSION: u32 = 1;

/// What the exit report says of the lifecycle: counted by the control and statistics threads,
/// not folded from records.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LifecycleCounts {
    /// Setpoints and requests refused.
    pub setpoint_rejections: u64,
    /// Transitions logged.
    pub transitions: u64,
    /// Transitions or verdicts that never reached the log.
    pub transitions_lost: u64,
    /// Operator requests taken from the operators' channels (statuses included).
    #[serde(default)]
    pub requests_received: u64,
    /// Operator requests answered.
    #[serde(default)]
    pub requests_answered: u64,
    /// Operator requests lost: received, never answered (the operator left first).
    #[serde(default)]
    pub requests_unanswered: u64,
}

/// Where every state sample went. `samples = accepted + rejected + missed + unrecorded`:
/// accepted (answered by the controller, or with zero current while not balancing), rejected (answered
/// with zero current), missed (never seen: a gap in seq, e.g. overwritten while the loop ran),
/// or run but unrecorded (the ring dropped its record; known only by count).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SampleCounts {
    pub samples: u64,
    pub accepted: u64,
    pub rejected: u64,
    pub missed: u64,
    pub unrecorded: u64,
    /// Cycles recorded (answered + rejected).
    pub cycles: u64,
    pub commands_published: u64,
    /// Cycles without a fresh state before the event timeout.
    pub timed_out: u64,
    /// Cycles whose command was clamped at the current limit.
    pub saturated: u64,
    /// Cycles whose command the slew limit changed.
    pub slew_limited: u64,
    /// Cycles in which AHSMC projected its weights back onto the ‖Ŵ‖ ball.
    pub weight_clamps: u64,
    /// Cycles that saw a gap in seq (`missed` counts the samples in them).
    pub seq_gaps: u64,
}

/// One stage's latency over the whole run, ns (HdrHistogram bucket values, within 0.1 %;
/// zeros when the stage had no sample).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StageLatency {
    pub samples: u64,
    pub p50: u64,
    pub p90: u64,
    pub p99: u64,
    pub p99_9: u64,
    pub p99_99: u64,
    pub max: u64,
    /// Samples outside 0..=1 s, recorded clamped.
    pub out_of_range: u64,
}

/// The real-time setup the control thread ran with.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtSummary {
    /// [`balance_client::rt::RtReport::status_bits`].
    pub status_bits: u32,
    pub mlock: bool,
    pub stack_prefaulted: bool,
    pub affinity: bool,
    pub sched_fifo: bool,
    pub dma_latency: bool,
    /// The `rt:` line of the human report.
    pub summary: String,
}

impl RtSummary {
    /// The summary of a status word.
    pub fn from_status_bits(bits: u32) -> RtSummary {
        RtSummary {
            status_bits: bits,
            mlock: bits & MLOCK_OK != 0,
            stack_prefaulted: bits & STACK_PREFAULTED != 0,
            affinity: bits & AFFINITY_OK != 0,
            sched_fifo: bits & SCHED_FIFO_OK != 0,
            dma_latency: bits & DMA_LATENCY_OK != 0,
            summary: describe_status_bits(bits),
        }
    }
}

/// What the daemon knows of its run beyond the folded records, for [`ExitReport::new`].
#[derive(Debug, Clone, Default)]
pub struct RunSummary {
    /// What waiting cost the control thread.
    pub wait: WaitSummary,
    /// Records the ring dropped (the producer's count).
    pub ring_drops: u64,
    pub allocator_fallbacks: u64,
    pub lifecycle: LifecycleCounts,
    /// [`balance_client::rt::RtReport::status_bits`].
    pub rt_status_bits: u32,
    pub command_publish_errors: u64,
    /// Failed writes of `--record` or `--hlog`.
    pub record_write_errors: u64,
    /// The statistics thread's CPU time over the run's duration, 0..=1.
    pub stats_thread_cpu_duty: f64,
    /// Everything that went wrong, one sentence each.
    pub errors: Vec<String>,
}

/// What the control thread's waits cost over the run: the share of the run it spent spinning
/// (spin and hybrid waits, and the lockstep poll), and for the hybrid wait its cap and how
/// many waits the cap sent to the event instead.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct WaitSummary {
    /// Spinning time over the run's duration, 0..=1.
    pub spin_duty: f64,
    /// `loop.hybrid_max_spin_duty` when the wait is hybrid, else 0.
    pub hybrid_max_spin_duty: f64,
    /// Hybrid waits the cap sent to the event listener.
    pub hybrid_fallbacks: u64,
}

/// The daemon's exit report; see the module documentation. The JSON's keys are the field
/// names; `rejected_by_reason` is keyed by reject reason name (`Stale`, ...), `latency_ns` by
/// stage tag (`end_to_end`, ..., as in the `--hlog`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExitReport {
    /// [`EXIT_REPORT_VERSION`] of the daemon that wrote it.
    pub version: u32,
    pub counts: SampleCounts,
    pub rejected_by_reason: BTreeMap<String, u64>,
    pub latency_ns: BTreeMap<String, StageLatency>,
    pub deadline_budget_ns: u64,
    /// Cycles whose end-to-end latency exceeded the budget, or that the control thread flagged.
    pub deadline_misses: u64,
    /// Allocations of the control thread that the pool could not serve.
    pub allocator_fallbacks: u64,
    /// Records the ring dropped.
    pub ring_drops: u64,
    pub lifecycle: LifecycleCounts,
    pub wait: WaitSummary,
    pub rt: RtSummary,
    pub command_publish_errors: u64,
    pub record_write_errors: u64,
    /// The statistics thread's CPU time over the run's duration, 0..=1: what folding,
    /// telemetry, `--record` and the live trace cost (absent in reports before MCAP).
    #[serde(default)]
    pub stats_thread_cpu_duty: f64,
    pub errors: Vec<String>,
}

impl ExitReport {
    /// The report of `stats` (synced: its histograms are read as they are) and `run`.
    pub fn new(stats: &Stats, run: RunSummary) -> ExitReport {
        let c = stats.counters();
        let latency_ns = Stage::ALL
            .iter()
            .map(|&stage| {
                let [p50, p90, p99, p99_9, p99_99, max] = stats.percentiles(stage);
                let latency = StageLatency {
                    samples: stats.histogram(stage).len(),
                    p50,
                    p90,
                    p99,
                    p99_9,
                    p99_99,
                    max,
                    out_of_range: stats.out_of_range(stage),
                };
                (stage.tag().to_string(), latency)
            })
            .collect();
        let rejected_by_reason = RejectReason::ALL
            .iter()
            .map(|&r| (format!("{r:?}"), c.rejected_by_reason[r.index()]))
            .collect();
        ExitReport {
            version: EXIT_REPORT_VERSION,
            counts: SampleCounts {
                samples: c.cycles + c.ring_dropped + c.seq_gap_samples,
                accepted: c.cycles - c.rejected,
                rejected: c.rejected,
                missed: c.seq_gap_samples,
                unrecorded: c.ring_dropped,
                cycles: c.cycles,
                commands_published: c.commands_published,
                timed_out: c.timed_out,
                saturated: c.saturated,
                slew_limited: c.slew_limited,
                weight_clamps: c.weight_clamps,
                seq_gaps: c.seq_gap_events,
            },
            rejected_by_reason,
            latency_ns,
            deadline_budget_ns: stats.budget_ns(),
            deadline_misses: c.deadline_misses,
            allocator_fallbacks: run.allocator_fallbacks,
            ring_drops: run.ring_drops,
            lifecycle: run.lifecycle,
            rt: RtSummary::from_status_bits(run.rt_status_bits),
            command_publish_errors: run.command_publish_errors,
            wait: run.wait,
            record_write_errors: run.record_write_errors,
            stats_thread_cpu_duty: run.stats_thread_cpu_duty,
            errors: run.errors,
        }
    }

    /// A stage's latency; zeros for a stage the report does not have.
    pub fn stage(&self, stage: Stage) -> StageLatency {
        self.latency_ns
            .get(stage.tag())
            .copied()
            .unwrap_or_default()
    }

    /// Writes the report as JSON to `path` (created or truncated).
    pub fn write_json(&self, path: &Path) -> io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(io::Error::other)?;
        std::fs::write(path, text + "\n")
    }

    /// Reads a report [`ExitReport::write_json`] wrote.
    pub fn read_json(path: &Path) -> io::Result<ExitReport> {
        let text = std::fs::read_to_string(path)?;
        serde_json::from_str(&text).map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))
    }
}

/// The human report: per stage p50, p90, p99, p99.9 and max in µs, then the counters, the
/// ring drops and allocator fallbacks, the lifecycle's counts and the real-time status.
impl fmt::Display for ExitReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let us = |ns: u64| ns as f64 / 1000.0;
        writeln!(
            f,
            "{:<18} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}  (us)",
            "stage", "samples", "p50", "p90", "p99", "p99.9", "max"
        )?;
        for stage in Stage::ALL {
            let l = self.stage(stage);
            writeln!(
                f,
                "{:<18} {:>9} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
                stage.label(),
                l.samples,
                us(l.p50),
                us(l.p90),
                us(l.p99),
                us(l.p99_9),
                us(l.max)
            )?;
        }
        let c = &self.counts;
        writeln!(
            f,
            "samples {} = accepted {} + rejected {} + missed {} + unrecorded {}; cycles {}, \
             commands published {}, timed out {}",
            c.samples,
            c.accepted,
            c.rejected,
            c.missed,
            c.unrecorded,
            c.cycles,
            c.commands_published,
            c.timed_out
        )?;
        let by_reason: Vec<String> = RejectReason::ALL
            .iter()
            .map(|r| {
                let name = format!("{r:?}");
                let n = self.rejected_by_reason.get(&name).copied().unwrap_or(0);
                format!("{name} {n}")
            })
            .collect();
        writeln!(f, "rejected by reason: {}", by_reason.join(", "))?;
        let l = &self.lifecycle;
        writeln!(
            f,
            "requests refused {}, transitions {} (lost {})",
            l.setpoint_rejections, l.transitions, l.transitions_lost
        )?;
        writeln!(
            f,
            "operator requests received {}, answered {}, unanswered {}",
            l.requests_received, l.requests_answered, l.requests_unanswered
        )?;
        writeln!(
            f,
            "deadline misses {} (budget {:.1} us), saturated {}, slew-limited {}, weight clamps \
             {}, seq gaps {} samples in {} gaps",
            self.deadline_misses,
            us(self.deadline_budget_ns),
            c.saturated,
            c.slew_limited,
            c.weight_clamps,
            c.missed,
            c.seq_gaps
        )?;
        let out_of_range: u64 = self.latency_ns.values().map(|l| l.out_of_range).sum();
        writeln!(
            f,
            "ring drops {}, allocator fallbacks {}, out-of-range samples {out_of_range}",
            self.ring_drops, self.allocator_fallbacks
        )?;
        let w = &self.wait;
        write!(f, "wait: spin duty {:.1} %", w.spin_duty * 100.0)?;
        if w.hybrid_max_spin_duty > 0.0 {
            write!(
                f,
                " (hybrid cap {:.1} %, {} waits sent to the event by it)",
                w.hybrid_max_spin_duty * 100.0,
                w.hybrid_fallbacks
            )?;
        }
        writeln!(f)?;
        writeln!(
            f,
            "statistics thread CPU {:.1} % (folding, telemetry, --record, live trace)",
            self.stats_thread_cpu_duty * 100.0
        )?;
        write!(f, "{}", self.rt.summary)?;
        if self.command_publish_errors > 0 {
            write!(
                f,
                "\ncommand publish errors: {}",
                self.command_publish_errors
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::stage::HISTOGRAM_HIGH_NS;
    use crate::stats::testing::cycle;

    fn ramp_report() -> ExitReport {
        let mut stats = Stats::new(900_000);
        for i in 1..=1000u64 {
            stats.fold(&cycle(i, i * 1000));
        }
        let mut late = cycle(1001, 0);
        late.published_ns = late.stamp_ns + 5 * HISTOGRAM_HIGH_NS;
        late.flags = crate::cycle::flags::REJECTED;
        late.reject_reason = RejectReason::Stale.code();
        stats.fold(&late);
        stats.sync(|_, _| {});
        ExitReport::new(
            &stats,
            RunSummary {
                wait: WaitSummary {
                    spin_duty: 0.25,
                    hybrid_max_spin_duty: 0.1,
                    hybrid_fallbacks: 7,
                },
                ring_drops: 3,
                allocator_fallbacks: 2,
                lifecycle: LifecycleCounts {
                    setpoint_rejections: 4,
                    transitions: 5,
                    transitions_lost: 0,
                    requests_received: 9,
                    requests_answered: 8,
                    requests_unanswered: 1,
                },
                rt_status_bits: MLOCK_OK | SCHED_FIFO_OK,
                command_publish_errors: 6,
                record_write_errors: 1,
                stats_thread_cpu_duty: 0.03,
                errors: vec!["--record failed".into()],
            },
        )
    }

    #[test]
    fn the_human_report_names_every_stage_and_counter() {
        let report = ramp_report().to_string();
        assert!(
            report.contains("requests refused 4, transitions 5 (lost 0)"),
            "{report}"
        );
        assert!(
            report.contains(
                "wait: spin duty 25.0 % (hybrid cap 10.0 %, 7 waits sent to the event by it)"
            ),
            "{report}"
        );
        for reason in RejectReason::ALL {
            let n = u64::from(*reason == RejectReason::Stale);
            assert!(report.contains(&format!("{reason:?} {n}")), "{report}");
        }
        for stage in Stage::ALL {
            assert!(report.contains(stage.label()), "{report}");
        }
        assert!(
            report.contains("samples 1001 = accepted 1000 + rejected 1 + missed 0"),
            "{report}"
        );
        assert!(report.contains("cycles 1001"), "{report}");
        // The late cycle's 5 s end-to-end is a miss too.
        assert!(
            report.contains("deadline misses 101 (budget 900.0 us)"),
            "{report}"
        );
        assert!(report.contains("ring drops 3"), "{report}");
        assert!(report.contains("allocator fallbacks 2"), "{report}");
        assert!(report.contains("out-of-range samples 2"), "{report}");
        assert!(report.contains("SCHED_FIFO yes"), "{report}");
        assert!(report.contains("command publish errors: 6"), "{report}");
        assert!(report.contains("statistics thread CPU 3.0 %"), "{report}");
        // p50 of end-to-end is the 501st of 1001 samples (the ramp and the late one): 501.0 µs
        // give or take one HdrHistogram bucket.
        let line = report
            .lines()
            .find(|l| l.starts_with("end-to-end"))
            .unwrap();
        let p50: f64 = line.split_whitespace().nth(2).unwrap().parse().unwrap();
        assert!((p50 - 501.0).abs() <= 1.0, "{line}");
    }

    #[test]
    fn the_json_report_round_trips_and_keys_by_name() {
        let report = ramp_report();
        let path =
            std::env::temp_dir().join(format!("balanced-report-{}.json", std::process::id()));
        report.write_json(&path).unwrap();
        let back = ExitReport::read_json(&path).unwrap();
        assert_eq!(back, report);
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert_eq!(json["rejected_by_reason"]["Stale"], 1);
        assert_eq!(json["latency_ns"]["end_to_end"]["samples"], 1001);
        assert_eq!(json["latency_ns"]["end_to_end"]["out_of_range"], 1);
        assert_eq!(json["counts"]["cycles"], 1001);
        assert_eq!(json["rt"]["sched_fifo"], true);
        assert_eq!(json["rt"]["affinity"], false);
        assert_eq!(json["errors"][0], "--record failed");
        assert_eq!(json["version"], EXIT_REPORT_VERSION);
        let e2e = back.stage(Stage::EndToEnd);
        assert!(e2e.p50 <= e2e.p99 && e2e.p99 <= e2e.max);
        assert_eq!(back.stage(Stage::PeriodicLateness), StageLatency::default());
        let _ = std::fs::remove_file(path);
    }

    #[test]
    fn a_report_that_is_not_json_is_refused() {
        let path =
            std::env::temp_dir().join(format!("balanced-report-bad-{}.json", std::process::id()));
        std::fs::write(&path, "cycles 12").unwrap();
        let err = ExitReport::read_json(&path).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidData);
        let _ = std::fs::remove_file(path);
    }
}
