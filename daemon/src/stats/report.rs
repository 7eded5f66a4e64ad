//! The exit report: one [`ExitReport`] built from the run's statistics, printed for people
//! (its `Display`, on stdout at exit) and written for programs (`--report-json`, read back by
//! the bench). Both come from the same struct, so they cannot disagree.

use std::collections::BTreeMap;
use std::fmt;
use std::io;
use std::path::Path;

use balance_client::{Counters, RejectReason, Telemetry};
use serde::{Deserialize, Serialize};

use super::fold::Stats;
use super::stage::Stage;
use balance_client::rt::{
    describe_status_bits, AFFINITY_OK, DMA_LATENCY_OK, MLOCK_OK, SCHED_FIFO_OK, STACK_PREFAULTED,
};

/// [`ExitReport::version`] of this build: raised when a field changes meaning or goes away.
/// 2: the counts are [`Counters`] under their one names (`counters`), `latency_ns` keyed by
/// [`Stage::name`].
pub const EXIT_REPORT_VERSION: u32 = 2;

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

/// What the control thread's waits cost over the run, as the final telemetry says (the
/// duties are computed once, for telemetry): the share of the run it spent spinning (spin and
/// hybrid waits, and the lockstep poll), and for the hybrid wait the duty of its last second
/// and its cap. The waits the cap sent to the event are `counters.hybrid_fallbacks`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct WaitSummary {
    /// `Telemetry::spin_duty`: spinning time over the run's duration, 0..=1.
    pub spin_duty: f64,
    /// `Telemetry::hybrid_spin_duty`: the hybrid wait's spin duty over its last second.
    #[serde(default)]
    pub hybrid_spin_duty: f64,
    /// `Telemetry::hybrid_max_spin_duty`: `loop.hybrid_max_spin_duty` when the wait is
    /// hybrid, else 0.
    pub hybrid_max_spin_duty: f64,
}

impl WaitSummary {
    /// The duties `t` carries.
    pub fn of(t: &Telemetry) -> WaitSummary {
        WaitSummary {
            spin_duty: t.spin_duty,
            hybrid_spin_duty: t.hybrid_spin_duty,
            hybrid_max_spin_duty: t.hybrid_max_spin_duty,
        }
    }
}

/// [`Counters`] in JSON: an object keyed by [`Counters::FIELDS`]' names, the derived counts
/// ([`Counters::DERIVED`]) beside them for readers; reading takes the fields and recomputes
/// the rest.
mod counters_json {
    use std::collections::BTreeMap;

    use balance_client::Counters;
    use serde::de::Error as _;
    use serde::ser::SerializeMap as _;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(c: &Counters, out: S) -> Result<S::Ok, S::Error> {
        let mut map = out.serialize_map(None)?;
        for (name, value) in c.values() {
            map.serialize_entry(name, &value)?;
        }
        map.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(input: D) -> Result<Counters, D::Error> {
        let map = BTreeMap::<String, u64>::deserialize(input)?;
        let mut values = [0; Counters::COUNT];
        for (slot, spec) in values.iter_mut().zip(Counters::FIELDS) {
            *slot = *map
                .get(spec.name)
                .ok_or_else(|| D::Error::missing_field(spec.name))?;
        }
        Ok(Counters::from_values(values))
    }
}

/// The daemon's exit report; see the module documentation. The JSON's keys are the field
/// names: `counters` by [`Counters::FIELDS`] (and [`Counters::DERIVED`]), `rejected_by_reason`
/// by reject reason name (`Stale`, ...), `latency_ns` by [`Stage::name`] (as in the `--hlog`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExitReport {
    /// [`EXIT_REPORT_VERSION`] of the daemon that wrote it.
    pub version: u32,
    /// Every count of the run: the final telemetry's.
    #[serde(with = "counters_json")]
    pub counters: Counters,
    pub rejected_by_reason: BTreeMap<String, u64>,
    pub latency_ns: BTreeMap<String, StageLatency>,
    pub deadline_budget_ns: u64,
    pub wait: WaitSummary,
    pub rt: RtSummary,
    /// The statistics thread's CPU time over the run's duration, 0..=1: what folding,
    /// telemetry, `--record` and the live trace cost (absent in reports before MCAP).
    #[serde(default)]
    pub stats_thread_cpu_duty: f64,
    pub errors: Vec<String>,
}

impl ExitReport {
    /// The report of `stats` (synced: its histograms are read as they are) and of `last`, the
    /// telemetry of the run's end, which holds every count and duty as telemetry showed it.
    pub fn new(
        stats: &Stats,
        last: &Telemetry,
        stats_thread_cpu_duty: f64,
        errors: Vec<String>,
    ) -> ExitReport {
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
                (stage.name().to_string(), latency)
            })
            .collect();
        let rejected_by_reason = RejectReason::ALL
            .iter()
            .map(|&r| (format!("{r:?}"), last.rejected_for(r)))
            .collect();
        ExitReport {
            version: EXIT_REPORT_VERSION,
            counters: last.counters,
            rejected_by_reason,
            latency_ns,
            deadline_budget_ns: stats.budget_ns(),
            wait: WaitSummary::of(last),
            rt: RtSummary::from_status_bits(last.rt_status),
            stats_thread_cpu_duty,
            errors,
        }
    }

    /// Whether the log misses a transition or a verdict: the exit code says so.
    pub fn log_incomplete(&self) -> bool {
        self.counters.transitions_lost > 0 || self.counters.verdicts_lost > 0
    }

    /// A stage's latency; zeros for a stage the report does not have.
    pub fn stage(&self, stage: Stage) -> StageLatency {
        self.latency_ns
            .get(stage.name())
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

/// Counts per line of the human report.
const COUNTS_PER_LINE: usize = 4;

/// The human report: per stage p50, p90, p99, p99.9 and max in µs, where every sample went,
/// then every count by its one name, the rejections by reason, the waits' duties and the
/// real-time status.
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
                stage.name(),
                l.samples,
                us(l.p50),
                us(l.p90),
                us(l.p99),
                us(l.p99_9),
                us(l.max)
            )?;
        }
        let c = &self.counters;
        writeln!(
            f,
            "samples {} = accepted {} + rejected {} + seq_gap_samples {} + ring_drops {}",
            c.samples(),
            c.accepted(),
            c.rejected,
            c.seq_gap_samples,
            c.ring_drops
        )?;
        let counts: Vec<String> = Counters::FIELDS
            .iter()
            .map(|spec| format!("{} {}", spec.name, (spec.get)(c)))
            .collect();
        for line in counts.chunks(COUNTS_PER_LINE) {
            let padded: Vec<String> = line.iter().map(|s| format!("{s:<28}")).collect();
            writeln!(f, "{}", padded.concat().trim_end())?;
        }
        let by_reason: Vec<String> = RejectReason::ALL
            .iter()
            .map(|r| {
                let name = format!("{r:?}");
                let n = self.rejected_by_reason.get(&name).copied().unwrap_or(0);
                format!("{name} {n}")
            })
            .collect();
        writeln!(f, "rejected by reason: {}", by_reason.join(", "))?;
        let out_of_range: u64 = self.latency_ns.values().map(|l| l.out_of_range).sum();
        writeln!(
            f,
            "deadline budget {:.1} us, out-of-range samples {out_of_range}",
            us(self.deadline_budget_ns)
        )?;
        let w = &self.wait;
        write!(f, "wait: spin duty {:.1} %", w.spin_duty * 100.0)?;
        if w.hybrid_max_spin_duty > 0.0 {
            write!(
                f,
                " (hybrid cap {:.1} %, {} waits sent to the event by it)",
                w.hybrid_max_spin_duty * 100.0,
                c.hybrid_fallbacks
            )?;
        }
        writeln!(f)?;
        writeln!(
            f,
            "statistics thread CPU {:.1} % (folding, telemetry, --record, live trace)",
            self.stats_thread_cpu_duty * 100.0
        )?;
        write!(f, "{}", self.rt.summary)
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
        let last = Telemetry {
            counters: Counters {
                ring_drops: 3,
                allocator_fallbacks: 2,
                command_publish_errors: 6,
                setpoint_rejections: 4,
                transitions: 5,
                transitions_lost: 0,
                record_write_errors: 1,
                hybrid_fallbacks: 7,
                requests_received: 9,
                requests_answered: 8,
                requests_unanswered: 1,
                ..*stats.counters()
            },
            rejected_by_reason: *stats.rejected_by_reason(),
            spin_duty: 0.25,
            hybrid_spin_duty: 0.05,
            hybrid_max_spin_duty: 0.1,
            rt_status: MLOCK_OK | SCHED_FIFO_OK,
            ..Telemetry::zeroed()
        };
        ExitReport::new(&stats, &last, 0.03, vec!["--record failed".into()])
    }

    #[test]
    fn the_human_report_names_every_stage_and_counter() {
        let report = ramp_report().to_string();
        // Every count by its one name, and nothing under another.
        for spec in Counters::FIELDS {
            let line = format!("{} {}", spec.name, (spec.get)(&ramp_report().counters));
            assert!(report.contains(&line), "no {line:?} in {report}");
        }
        assert!(report.contains("setpoint_rejections 4"), "{report}");
        assert!(report.contains("transitions 5"), "{report}");
        assert!(report.contains("transitions_lost 0"), "{report}");
        for old in [
            "missed",
            "unrecorded",
            "saturated ",
            "seq gaps",
            "ring drops",
        ] {
            assert!(!report.contains(old), "{old:?} in {report}");
        }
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
            let row = report.lines().find(|l| l.starts_with(stage.name()));
            assert!(row.is_some(), "no row {} in {report}", stage.name());
        }
        assert!(
            report.contains(
                "samples 1004 = accepted 1000 + rejected 1 + seq_gap_samples 0 + ring_drops 3"
            ),
            "{report}"
        );
        assert!(report.contains("cycles 1001"), "{report}");
        // The late cycle's 5 s end-to-end is a miss too.
        assert!(report.contains("deadline_misses 101"), "{report}");
        assert!(report.contains("deadline budget 900.0 us"), "{report}");
        assert!(report.contains("ring_drops 3"), "{report}");
        assert!(report.contains("allocator_fallbacks 2"), "{report}");
        assert!(report.contains("out-of-range samples 2"), "{report}");
        assert!(report.contains("SCHED_FIFO yes"), "{report}");
        assert!(report.contains("command_publish_errors 6"), "{report}");
        assert!(report.contains("statistics thread CPU 3.0 %"), "{report}");
        // p50 of end-to-end is the 501st of 1001 samples (the ramp and the late one): 501.0 µs
        // give or take one HdrHistogram bucket.
        let line = report
            .lines()
            .find(|l| l.starts_with("end_to_end"))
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
        assert_eq!(json["counters"]["cycles"], 1001);
        assert_eq!(json["counters"]["samples"], 1004);
        // Every count and stage by its one name, and no other key.
        fn keys_of(object: &serde_json::Value) -> Vec<&str> {
            object
                .as_object()
                .unwrap()
                .keys()
                .map(String::as_str)
                .collect()
        }
        fn sorted(mut names: Vec<&str>) -> Vec<&str> {
            names.sort_unstable();
            names
        }
        assert_eq!(
            keys_of(&json["counters"]),
            sorted(Counters::all_specs().map(|s| s.name).collect())
        );
        assert_eq!(keys_of(&json["latency_ns"]), sorted(Stage::NAMES.to_vec()));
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
