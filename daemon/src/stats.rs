//! Statistics over [`CycleRecord`]s, on the statistics thread.
//!
//! [`Stats`] folds every record popped from the ring into HdrHistograms (one per [`Stage`] for
//! the whole run, and one per stage for the current interval) and counters. Histograms have
//! fixed bounds 1 ns..=1 s at 3 significant digits and never resize, so memory is allocated
//! once; a value outside the bounds is clamped and counted, never a panic. From there:
//! [`Stats::report`] is the human summary printed at exit, [`IntervalLog`] receives one tagged
//! histogram per stage per interval (an HdrHistogram interval log, readable by
//! `HistogramLogProcessor` and by [`hdrhistogram::serialization::interval_log::IntervalLogIterator`]),
//! and [`RecordWriter`] writes the `--record` CSV, one row per record.

use std::fmt::{self, Write as _};
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::Histogram;

use crate::cycle::{flags, CycleRecord, REJECT_REASONS};

/// Lowest value the histograms distinguish, ns.
pub const HISTOGRAM_LOW_NS: u64 = 1;
/// Highest value the histograms hold, ns (1 s: a cycle later than that is a failure, not a
/// latency, and is counted as out of range).
pub const HISTOGRAM_HIGH_NS: u64 = 1_000_000_000;
/// Significant decimal digits kept: 3 gives 0.1 % resolution at every magnitude.
pub const HISTOGRAM_SIGFIGS: u8 = 3;

/// One timed stage of a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// State stamp → control thread awake: transport plus wake-up latency.
    WakeLatency,
    /// Awake → command computed.
    Compute,
    /// Computed → command published.
    Publish,
    /// State stamp → command published: what the plant sees.
    EndToEnd,
    /// Awake − ideal wake-up time, periodic trigger only: timer lateness.
    PeriodicLateness,
}

impl Stage {
    /// All stages, in report order.
    pub const ALL: [Stage; 5] = [
        Stage::WakeLatency,
        Stage::Compute,
        Stage::Publish,
        Stage::EndToEnd,
        Stage::PeriodicLateness,
    ];

    /// The tag of this stage's histograms in interval logs.
    pub fn tag(self) -> &'static str {
        match self {
            Stage::WakeLatency => "wake_latency",
            Stage::Compute => "compute",
            Stage::Publish => "publish",
            Stage::EndToEnd => "end_to_end",
            Stage::PeriodicLateness => "periodic_lateness",
        }
    }

    /// The name in the human report.
    pub fn label(self) -> &'static str {
        match self {
            Stage::WakeLatency => "wake latency",
            Stage::Compute => "compute",
            Stage::Publish => "publish",
            Stage::EndToEnd => "end-to-end",
            Stage::PeriodicLateness => "periodic lateness",
        }
    }

    /// The stage's duration in `record`, ns, signed (negative means the clocks disagree), or
    /// `None` when one of its endpoints did not happen this cycle.
    pub fn duration_ns(self, record: &CycleRecord) -> Option<i128> {
        let (start, end) = match self {
            Stage::WakeLatency => (record.stamp_ns, record.woke_ns),
            Stage::Compute => (record.woke_ns, record.computed_ns),
            Stage::Publish => (record.computed_ns, record.published_ns),
            Stage::EndToEnd => (record.stamp_ns, record.published_ns),
            Stage::PeriodicLateness => (record.ideal_wake_ns, record.woke_ns),
        };
        (start != 0 && end != 0).then(|| i128::from(end) - i128::from(start))
    }

    pub fn index(self) -> usize {
        self as usize
    }
}

/// The quantiles [`Stats::percentiles`] returns, in order (the last entry is the maximum).
pub const PERCENTILES: [f64; 5] = [0.5, 0.9, 0.99, 0.999, 0.9999];

fn new_histogram() -> Histogram<u64> {
    let mut h = Histogram::new_with_bounds(HISTOGRAM_LOW_NS, HISTOGRAM_HIGH_NS, HISTOGRAM_SIGFIGS)
        .expect("constant bounds 1..=1e9 at 3 digits are valid");
    // Fixed size: memory is allocated here, never while folding.
    h.auto(false);
    h
}

/// The run-long and the current interval's histogram of one stage.
struct StageHistograms {
    total: Histogram<u64>,
    interval: Histogram<u64>,
    /// Values outside 0..=HISTOGRAM_HIGH_NS, recorded clamped.
    out_of_range: u64,
}

impl StageHistograms {
    fn new() -> Self {
        StageHistograms {
            total: new_histogram(),
            interval: new_histogram(),
            out_of_range: 0,
        }
    }

    fn record(&mut self, value_ns: i128) {
        let clamped = value_ns.clamp(0, i128::from(HISTOGRAM_HIGH_NS)) as u64;
        if i128::from(clamped) != value_ns {
            self.out_of_range += 1;
        }
        for h in [&mut self.total, &mut self.interval] {
            if h.record(clamped).is_err() {
                // Unreachable with the clamp above; kept so that a change of bounds degrades
                // to saturation instead of losing the sample.
                h.saturating_record(clamped);
            }
        }
    }
}

/// What the exit report says of the lifecycle: counted by the control and statistics threads,
/// not folded from records.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LifecycleCounts {
    /// Setpoints and requests refused.
    pub setpoint_rejections: u64,
    /// Transitions logged.
    pub transitions: u64,
    /// Transitions or verdicts that never reached the log.
    pub transitions_lost: u64,
}

/// Counters over all folded records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StatsCounters {
    /// Records folded.
    pub cycles: u64,
    /// Cycles that published a command.
    pub answered: u64,
    /// Cycles whose state was rejected.
    pub rejected: u64,
    /// Rejected cycles by reject reason; reasons ≥ 7 share the last bucket.
    pub rejected_by_reason: [u64; REJECT_REASONS],
    /// Cycles whose end-to-end latency exceeded the budget, or that the control thread flagged.
    pub deadline_misses: u64,
    /// State samples skipped by sequence number, summed.
    pub seq_gap_samples: u64,
    /// Cycles that saw a sequence gap.
    pub seq_gap_events: u64,
    /// Cycles whose command was clamped at the current limit.
    pub saturated: u64,
    /// Cycles whose command the slew limit changed.
    pub slew_limited: u64,
    /// Cycles in which AHSMC projected its weights back onto the ‖Ŵ‖ ball.
    pub weight_clamps: u64,
    /// Cycles without a fresh state before the event timeout.
    pub timed_out: u64,
    /// Records the ring dropped, as reported by the records that followed them.
    pub ring_dropped: u64,
}

/// Histograms and counters of a run; see the module documentation.
pub struct Stats {
    budget_ns: u64,
    stages: [StageHistograms; 5],
    counters: StatsCounters,
    first_ns: Option<u64>,
    last_ns: u64,
    /// Start of the interval accumulating in the per-interval histograms, `CLOCK_MONOTONIC` ns.
    interval_start_ns: Option<u64>,
}

impl Stats {
    /// Empty statistics; a cycle whose end-to-end latency exceeds `budget_ns` is a deadline miss.
    /// Allocates the ten histograms (about 1.7 MiB) here.
    pub fn new(budget_ns: u64) -> Stats {
        Stats {
            budget_ns,
            stages: std::array::from_fn(|_| StageHistograms::new()),
            counters: StatsCounters::default(),
            first_ns: None,
            last_ns: 0,
            interval_start_ns: None,
        }
    }

    /// The deadline budget, ns.
    pub fn budget_ns(&self) -> u64 {
        self.budget_ns
    }

    /// Adds one record.
    pub fn fold(&mut self, record: &CycleRecord) {
        let c = &mut self.counters;
        c.cycles += 1;
        if record.published_ns != 0 {
            c.answered += 1;
        }
        if record.flags & flags::REJECTED != 0 {
            c.rejected += 1;
            // Codes this build does not know land in `Other`.
            let bucket = match balance_client::RejectReason::from_code(record.reject_reason) {
                Ok(reason) => reason.index(),
                Err(_) => balance_client::RejectReason::Other.index(),
            };
            c.rejected_by_reason[bucket] += 1;
        }
        if record.flags & flags::SATURATED != 0 {
            c.saturated += 1;
        }
        if record.flags & flags::SLEW_LIMITED != 0 {
            c.slew_limited += 1;
        }
        if record.flags & flags::WEIGHTS_CLAMPED != 0 {
            c.weight_clamps += 1;
        }
        if record.flags & flags::TIMED_OUT != 0 {
            c.timed_out += 1;
        }
        if record.seq_gap != 0 {
            c.seq_gap_events += 1;
            c.seq_gap_samples += record.seq_gap;
        }
        c.ring_dropped += record.ring_dropped_before;
        let over_budget = Stage::EndToEnd
            .duration_ns(record)
            .is_some_and(|e2e| e2e > i128::from(self.budget_ns));
        if over_budget || record.flags & flags::DEADLINE_MISS != 0 {
            c.deadline_misses += 1;
        }
        for stage in Stage::ALL {
            if let Some(d) = stage.duration_ns(record) {
                self.stages[stage.index()].record(d);
            }
        }
        let t = record.time_ns();
        if t != 0 {
            self.first_ns.get_or_insert(t);
            self.interval_start_ns.get_or_insert(t);
            self.last_ns = self.last_ns.max(t);
        }
    }

    /// The counters.
    pub fn counters(&self) -> &StatsCounters {
        &self.counters
    }

    /// The whole run's histogram of a stage, ns.
    pub fn histogram(&self, stage: Stage) -> &Histogram<u64> {
        &self.stages[stage.index()].total
    }

    /// Samples of `stage` that fell outside 0..=1 s and were recorded clamped.
    pub fn out_of_range(&self, stage: Stage) -> u64 {
        self.stages[stage.index()].out_of_range
    }

    /// p50, p90, p99, p99.9, p99.99 and max of a stage over the whole run, ns (zeros when the
    /// stage has no samples). Values are HdrHistogram bucket values: within 0.1 %.
    pub fn percentiles(&self, stage: Stage) -> [u64; 6] {
        let h = self.histogram(stage);
        if h.is_empty() {
            return [0; 6];
        }
        let mut out = [0; 6];
        for (slot, q) in out.iter_mut().zip(PERCENTILES) {
            *slot = h.value_at_quantile(q);
        }
        out[5] = h.max();
        out
    }

    /// The human report: per stage p50, p90, p99, p99.9 and max in µs, then the counters, the
    /// ring drops and allocator fallbacks (read by the caller from the ring and the allocator),
    /// the lifecycle's counts, and the real-time status from
    /// [`balance_client::rt::RtReport::status_bits`].
    pub fn report(
        &self,
        ring_drops: u64,
        allocator_fallbacks: u64,
        lifecycle: LifecycleCounts,
        rt_status_bits: u32,
    ) -> String {
        let mut out = String::new();
        let us = |ns: u64| ns as f64 / 1000.0;
        let _ = writeln!(
            out,
            "{:<18} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}  (us)",
            "stage", "samples", "p50", "p90", "p99", "p99.9", "max"
        );
        for stage in Stage::ALL {
            let p = self.percentiles(stage);
            let _ = writeln!(
                out,
                "{:<18} {:>9} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
                stage.label(),
                self.histogram(stage).len(),
                us(p[0]),
                us(p[1]),
                us(p[2]),
                us(p[3]),
                us(p[5])
            );
        }
        let c = &self.counters;
        // Every sample the peer sent is accounted for exactly once: answered by the
        // controller (or with zero current while not balancing), rejected (answered with zero
        // current), or missed (never seen: a gap in seq, e.g. overwritten while the loop ran).
        // Cycles whose record the ring dropped ran (their command went out) but are known only
        // by count; they stand beside the answered ones.
        let _ = writeln!(
            out,
            "samples {} = answered {} + rejected {} + missed {} + unrecorded {}; cycles {}, \
             commands published {}, timed out {}",
            c.cycles + c.ring_dropped + c.seq_gap_samples,
            c.cycles - c.rejected,
            c.rejected,
            c.seq_gap_samples,
            c.ring_dropped,
            c.cycles,
            c.answered,
            c.timed_out
        );
        let by_reason: Vec<String> = balance_client::RejectReason::ALL
            .iter()
            .map(|&r| format!("{r:?} {}", c.rejected_by_reason[r.index()]))
            .collect();
        let _ = writeln!(out, "rejected by reason: {}", by_reason.join(", "));
        let _ = writeln!(
            out,
            "requests refused {}, transitions {} (lost {})",
            lifecycle.setpoint_rejections, lifecycle.transitions, lifecycle.transitions_lost
        );
        let _ = writeln!(
            out,
            "deadline misses {} (budget {:.1} us), saturated {}, slew-limited {}, weight clamps \
             {}, seq gaps {} samples in {} gaps",
            c.deadline_misses,
            us(self.budget_ns),
            c.saturated,
            c.slew_limited,
            c.weight_clamps,
            c.seq_gap_samples,
            c.seq_gap_events
        );
        let out_of_range: u64 = self.stages.iter().map(|s| s.out_of_range).sum();
        let _ = writeln!(
            out,
            "ring drops {ring_drops}, allocator fallbacks {allocator_fallbacks}, out-of-range \
             samples {out_of_range}"
        );
        let _ = writeln!(
            out,
            "{}",
            balance_client::rt::describe_status_bits(rt_status_bits)
        );
        out
    }

    /// Whether the current interval has lasted at least `interval_ns` at `now_ns`
    /// (`CLOCK_MONOTONIC`). `false` before the first record.
    pub fn interval_elapsed(&self, now_ns: u64, interval_ns: u64) -> bool {
        self.interval_start_ns
            .is_some_and(|start| now_ns.saturating_sub(start) >= interval_ns)
    }

    /// Writes the current interval's histograms (one per stage, tagged [`Stage::tag`]) to `log`
    /// as the interval that ends at `now_ns`, then starts the next interval. Call it from the
    /// statistics thread once a second, and once at exit for what is pending. Writes nothing
    /// before the first record.
    pub fn write_interval(
        &mut self,
        log: &mut IntervalLog,
        now_ns: u64,
    ) -> Result<(), StatsWriteError> {
        let Some(start) = self.interval_start_ns else {
            return Ok(());
        };
        let end = now_ns.max(start);
        let offset = Duration::from_nanos(start.saturating_sub(log.origin_ns));
        let length = Duration::from_nanos(end - start);
        for stage in Stage::ALL {
            let histograms = &mut self.stages[stage.index()];
            log.write(&histograms.interval, offset, length, stage.tag())?;
            histograms.interval.reset();
        }
        self.interval_start_ns = Some(end);
        Ok(())
    }

    /// Writes the whole run's histograms to a new interval log at `path`: one interval per stage
    /// spanning first to last record. The log's BaseTime is the wall clock at the first record,
    /// estimated as now minus the run's length.
    pub fn write_interval_log(&self, path: &Path) -> Result<(), StatsWriteError> {
        let first = self.first_ns.unwrap_or(0);
        let length = Duration::from_nanos(self.last_ns.saturating_sub(first));
        let base = SystemTime::now()
            .checked_sub(length)
            .unwrap_or(SystemTime::UNIX_EPOCH);
        let mut log = IntervalLog::create(path, base, first)?;
        for stage in Stage::ALL {
            log.write(self.histogram(stage), Duration::ZERO, length, stage.tag())?;
        }
        log.finish()
    }
}

/// Why statistics output could not be written.
#[derive(Debug)]
pub struct StatsWriteError {
    /// The file being written.
    pub path: PathBuf,
    /// What failed.
    pub reason: String,
}

impl fmt::Display for StatsWriteError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "cannot write {}: {}", self.path.display(), self.reason)
    }
}

impl std::error::Error for StatsWriteError {}

/// An HdrHistogram interval log file being written.
///
/// Interval timestamps are seconds since the log's BaseTime, which is the wall-clock time that
/// corresponds to `origin_ns` on `CLOCK_MONOTONIC`; take both at the same moment when creating
/// the log.
pub struct IntervalLog {
    out: BufWriter<File>,
    serializer: V2DeflateSerializer,
    path: PathBuf,
    origin_ns: u64,
}

impl IntervalLog {
    /// Creates (truncates) `path` and writes the header: a comment, StartTime and BaseTime.
    pub fn create(
        path: &Path,
        base_time: SystemTime,
        origin_ns: u64,
    ) -> Result<IntervalLog, StatsWriteError> {
        let io_error = |e: io::Error| StatsWriteError {
            path: path.to_path_buf(),
            reason: e.to_string(),
        };
        let file = File::create(path).map_err(io_error)?;
        let mut log = IntervalLog {
            out: BufWriter::new(file),
            serializer: V2DeflateSerializer::new(),
            path: path.to_path_buf(),
            origin_ns,
        };
        let tags: Vec<&str> = Stage::ALL.iter().map(|s| s.tag()).collect();
        IntervalLogWriterBuilder::new()
            .add_comment("balanced cycle latencies, nanoseconds")
            .add_comment(&format!("tags: {}", tags.join(", ")))
            .with_start_time(base_time)
            .with_base_time(base_time)
            .with_max_value_divisor(1.0)
            .begin_log_with(&mut log.out, &mut log.serializer)
            .map_err(io_error)?;
        Ok(log)
    }

    fn write(
        &mut self,
        histogram: &Histogram<u64>,
        start_offset: Duration,
        duration: Duration,
        tag: &str,
    ) -> Result<(), StatsWriteError> {
        let tag = Tag::new(tag).ok_or_else(|| StatsWriteError {
            path: self.path.clone(),
            reason: format!("invalid interval log tag {tag:?}"),
        })?;
        // A builder without comments or times writes no header, so a writer per interval
        // appends exactly one line; the writer borrows the file and cannot be stored alongside it.
        let mut writer = IntervalLogWriterBuilder::new()
            .begin_log_with(&mut self.out, &mut self.serializer)
            .map_err(|e| StatsWriteError {
                path: self.path.clone(),
                reason: e.to_string(),
            })?;
        writer
            .write_histogram(histogram, start_offset, duration, Some(tag))
            .map_err(|e| StatsWriteError {
                path: self.path.clone(),
                reason: e.to_string(),
            })
    }

    /// Flushes and closes the file.
    pub fn finish(mut self) -> Result<(), StatsWriteError> {
        self.out.flush().map_err(|e| StatsWriteError {
            path: self.path.clone(),
            reason: e.to_string(),
        })
    }
}

/// The `--record` CSV header. Units: `t_s` s since the first record; state and reference in m,
/// m/s, m/s², rad, rad/s, rad/s²; currents in A; stage columns in ns (signed, empty when a stage
/// did not happen); `dropped` is non-zero only on gap rows.
pub const RECORD_HEADER: &str = "t_s,seq,session_id,stamp_ns,x,x_dot,theta,theta_dot,psi,psi_dot,\
x_d,x_d_dot,x_d_ddot,theta_d,theta_d_dot,theta_d_ddot,psi_d,psi_d_dot,psi_d_ddot,i_l,i_r,mode,\
fault,flags,reject_reason,S,s3,wake_ns,compute_ns,publish_ns,end_to_end_ns,dropped";

/// Writes the `--record` CSV on the statistics thread: [`RECORD_HEADER`], then one row per
/// record. When the ring dropped records before a record, a gap row precedes it: `seq` is the
/// first missing sequence number (previous row's + 1; empty before the first row), `flags` is
/// [`flags::GAP`], `dropped` the number of records lost, and the value columns are empty.
/// Floats are written with Rust's `Display`, which round-trips every f64 exactly.
pub struct RecordWriter<W: Write> {
    out: BufWriter<W>,
    origin_ns: Option<u64>,
    last_seq: Option<u64>,
    line: String,
}

impl RecordWriter<File> {
    /// Creates (truncates) `path` and writes the header.
    pub fn create(path: &Path) -> io::Result<RecordWriter<File>> {
        RecordWriter::new(File::create(path)?)
    }
}

impl<W: Write> RecordWriter<W> {
    /// Wraps `out` (buffered) and writes the header.
    pub fn new(out: W) -> io::Result<RecordWriter<W>> {
        let mut out = BufWriter::new(out);
        writeln!(out, "{RECORD_HEADER}")?;
        Ok(RecordWriter {
            out,
            origin_ns: None,
            last_seq: None,
            line: String::with_capacity(512),
        })
    }

    /// Appends the row of `record`, preceded by a gap row if the ring dropped records before it.
    pub fn write(&mut self, record: &CycleRecord) -> io::Result<()> {
        let t = record.time_ns();
        let origin = *self.origin_ns.get_or_insert(t);
        let t_s = t.saturating_sub(origin) as f64 / 1e9;
        let line = &mut self.line;
        if record.ring_dropped_before > 0 {
            line.clear();
            let _ = write!(line, "{t_s},");
            if let Some(last) = self.last_seq {
                let _ = write!(line, "{}", last + 1);
            }
            let _ = write!(line, ",{},", record.session_id);
            // stamp_ns .. reject_reason minus flags: 1 + 6 + 9 + 2 + 2 fields before flags.
            line.push_str(&",".repeat(20));
            let _ = write!(line, "{},", flags::GAP);
            // reject_reason, S, s3, four stage columns: 7 empty fields, then dropped.
            line.push_str(&",".repeat(7));
            let _ = write!(line, "{}", record.ring_dropped_before);
            writeln!(self.out, "{line}")?;
        }
        line.clear();
        let _ = write!(
            line,
            "{t_s},{},{},{}",
            record.seq, record.session_id, record.stamp_ns
        );
        for v in record.state.iter().chain(&record.reference) {
            let _ = write!(line, ",{v}");
        }
        let _ = write!(
            line,
            ",{},{},{},{},{},{},{},{}",
            record.i_l_a,
            record.i_r_a,
            record.mode,
            record.fault,
            record.flags,
            record.reject_reason,
            record.sliding_s,
            record.s3
        );
        for stage in [
            Stage::WakeLatency,
            Stage::Compute,
            Stage::Publish,
            Stage::EndToEnd,
        ] {
            line.push(',');
            if let Some(d) = stage.duration_ns(record) {
                let _ = write!(line, "{d}");
            }
        }
        line.push_str(",0");
        writeln!(self.out, "{line}")?;
        self.last_seq = Some(record.seq);
        Ok(())
    }

    /// Flushes the buffer.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Flushes and returns the underlying writer.
    pub fn finish(self) -> io::Result<W> {
        self.out.into_inner().map_err(|e| e.into_error())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    use hdrhistogram::serialization::Deserializer;

    /// A published cycle whose end-to-end latency is `e2e_ns`, split into the stages.
    fn cycle(seq: u64, e2e_ns: u64) -> CycleRecord {
        let stamp = 1_000_000_000 + seq * 1_000_000;
        CycleRecord {
            seq,
            session_id: 7,
            stamp_ns: stamp,
            woke_ns: stamp + e2e_ns / 2,
            computed_ns: stamp + e2e_ns / 2 + e2e_ns / 4,
            published_ns: stamp + e2e_ns,
            ..CycleRecord::default()
        }
    }

    fn within_hdr_precision(value: u64, expected: u64) -> bool {
        // 3 significant digits: bucket values are within 0.1 % (plus one bucket step).
        value.abs_diff(expected) as f64 <= expected as f64 * 0.002
    }

    #[test]
    fn end_to_end_percentiles_and_misses_of_a_known_ramp() {
        let mut stats = Stats::new(900_000);
        for i in 1..=1000u64 {
            stats.fold(&cycle(i, i * 1000));
        }
        let p = stats.percentiles(Stage::EndToEnd);
        assert!(within_hdr_precision(p[0], 500_000), "p50 {}", p[0]);
        assert!(within_hdr_precision(p[1], 900_000), "p90 {}", p[1]);
        assert!(within_hdr_precision(p[2], 990_000), "p99 {}", p[2]);
        assert!(within_hdr_precision(p[5], 1_000_000), "max {}", p[5]);
        let c = stats.counters();
        assert_eq!(c.cycles, 1000);
        assert_eq!(c.answered, 1000);
        assert_eq!(c.deadline_misses, 100);
        assert_eq!(c.rejected, 0);
        assert_eq!(stats.histogram(Stage::Compute).len(), 1000);
        assert!(stats.histogram(Stage::PeriodicLateness).is_empty());
        assert_eq!(stats.percentiles(Stage::PeriodicLateness), [0; 6]);
    }

    #[test]
    fn counters_follow_flags_and_gaps() {
        let mut stats = Stats::new(500_000);
        let mut rejected = cycle(1, 10_000);
        rejected.flags = flags::REJECTED | flags::SATURATED;
        rejected.reject_reason = 3;
        rejected.published_ns = 0;
        stats.fold(&rejected);
        let mut weird = cycle(2, 10_000);
        weird.flags = flags::REJECTED | flags::DEADLINE_MISS;
        weird.reject_reason = 99;
        weird.seq_gap = 4;
        weird.ring_dropped_before = 2;
        stats.fold(&weird);
        let mut periodic = cycle(3, 10_000);
        periodic.ideal_wake_ns = periodic.woke_ns - 2_000;
        stats.fold(&periodic);
        let c = stats.counters();
        assert_eq!(c.cycles, 3);
        assert_eq!(c.answered, 2);
        assert_eq!(c.rejected, 2);
        assert_eq!(c.rejected_by_reason[3], 1);
        assert_eq!(c.rejected_by_reason[7], 1);
        assert_eq!(c.saturated, 1);
        assert_eq!(c.deadline_misses, 1);
        assert_eq!((c.seq_gap_samples, c.seq_gap_events), (4, 1));
        assert_eq!(c.ring_dropped, 2);
        assert_eq!(stats.percentiles(Stage::PeriodicLateness)[5], 2_000);
        // The rejected cycle published nothing, so it has no end-to-end sample.
        assert_eq!(stats.histogram(Stage::EndToEnd).len(), 2);
    }

    #[test]
    fn out_of_range_values_are_clamped_and_counted() {
        let mut stats = Stats::new(1_000);
        let mut late = cycle(1, 0);
        late.published_ns = late.stamp_ns + 5 * HISTOGRAM_HIGH_NS;
        stats.fold(&late);
        let mut backwards = cycle(2, 0);
        backwards.woke_ns = backwards.stamp_ns - 1; // the plant's clock ahead of ours
        stats.fold(&backwards);
        let mut extreme = cycle(3, 0);
        extreme.stamp_ns = 1;
        extreme.woke_ns = u64::MAX;
        extreme.computed_ns = u64::MAX;
        extreme.published_ns = u64::MAX;
        stats.fold(&extreme);
        assert_eq!(stats.out_of_range(Stage::EndToEnd), 2);
        assert_eq!(stats.out_of_range(Stage::WakeLatency), 2);
        assert_eq!(stats.out_of_range(Stage::Publish), 1);
        assert!(stats.percentiles(Stage::EndToEnd)[5] >= HISTOGRAM_HIGH_NS);
        assert_eq!(stats.percentiles(Stage::WakeLatency)[0], 0);
        let report = stats.report(0, 0, LifecycleCounts::default(), 0);
        assert!(report.contains("out-of-range samples 5"), "{report}");
    }

    #[test]
    fn report_names_every_stage_and_counter() {
        let mut stats = Stats::new(900_000);
        for i in 1..=1000u64 {
            stats.fold(&cycle(i, i * 1000));
        }
        let lifecycle = LifecycleCounts {
            setpoint_rejections: 4,
            transitions: 5,
            transitions_lost: 0,
        };
        let report = stats.report(
            3,
            2,
            lifecycle,
            balance_client::rt::MLOCK_OK | balance_client::rt::SCHED_FIFO_OK,
        );
        assert!(
            report.contains("requests refused 4, transitions 5 (lost 0)"),
            "{report}"
        );
        for reason in balance_client::RejectReason::ALL {
            assert!(report.contains(&format!("{reason:?} 0")), "{report}");
        }
        for stage in Stage::ALL {
            assert!(report.contains(stage.label()), "{report}");
        }
        assert!(report.contains("cycles 1000"), "{report}");
        assert!(
            report.contains("deadline misses 100 (budget 900.0 us)"),
            "{report}"
        );
        assert!(report.contains("ring drops 3"), "{report}");
        assert!(report.contains("allocator fallbacks 2"), "{report}");
        assert!(report.contains("SCHED_FIFO yes"), "{report}");
        // p50 of end-to-end is 500.0 µs give or take one HdrHistogram bucket.
        let line = report
            .lines()
            .find(|l| l.starts_with("end-to-end"))
            .unwrap();
        let p50: f64 = line.split_whitespace().nth(2).unwrap().parse().unwrap();
        assert!((p50 - 500.0).abs() <= 1.0, "{line}");
    }

    fn temp_path(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("balanced-stats-{}-{name}", std::process::id()))
    }

    fn decode(encoded: &str) -> Histogram<u64> {
        use base64::Engine as _;
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(encoded)
            .unwrap();
        Deserializer::new().deserialize(&mut &bytes[..]).unwrap()
    }

    #[test]
    fn interval_log_round_trips_through_the_iterator() {
        let path = temp_path("intervals.hlog");
        let mut stats = Stats::new(900_000);
        let origin = 1_000_000_000;
        let mut log = IntervalLog::create(&path, SystemTime::now(), origin).unwrap();
        for i in 1..=100u64 {
            stats.fold(&cycle(i, i * 1000));
        }
        // The first interval starts at the first record, 1 ms after the origin.
        assert!(!stats.interval_elapsed(origin + 1_000_000_000, 1_000_000_000));
        assert!(stats.interval_elapsed(origin + 1_001_000_000, 1_000_000_000));
        stats
            .write_interval(&mut log, origin + 1_001_000_000)
            .unwrap();
        assert!(!stats.interval_elapsed(origin + 1_500_000_000, 1_000_000_000));
        for i in 1001..=1050u64 {
            stats.fold(&cycle(i, 5_000));
        }
        stats
            .write_interval(&mut log, origin + 1_600_000_000)
            .unwrap();
        log.finish().unwrap();

        let text = std::fs::read(&path).unwrap();
        let intervals: Vec<_> = IntervalLogIterator::new(&text)
            .filter_map(|entry| match entry.unwrap() {
                LogEntry::Interval(h) => Some(h),
                _ => None,
            })
            .collect();
        assert_eq!(intervals.len(), 2 * Stage::ALL.len());
        let e2e: Vec<_> = intervals
            .iter()
            .filter(|h| h.tag().map(|t| t.as_str()) == Some("end_to_end"))
            .collect();
        assert_eq!(e2e.len(), 2);
        assert_eq!(e2e[0].start_timestamp(), Duration::from_millis(1));
        assert_eq!(e2e[0].duration(), Duration::from_secs(1));
        assert_eq!(e2e[1].start_timestamp(), Duration::from_millis(1001));
        assert_eq!(e2e[1].duration(), Duration::from_millis(599));
        let first = decode(e2e[0].encoded_histogram());
        assert_eq!(first.len(), 100);
        assert_eq!(
            first.max(),
            stats.histogram(Stage::EndToEnd).highest_equivalent(100_000)
        );
        let second = decode(e2e[1].encoded_histogram());
        assert_eq!(second.len(), 50);
        assert!(within_hdr_precision(second.max(), 5_000));

        let whole = temp_path("whole.hlog");
        stats.write_interval_log(&whole).unwrap();
        let text = std::fs::read(&whole).unwrap();
        let totals: Vec<_> = IntervalLogIterator::new(&text)
            .filter_map(|entry| match entry.unwrap() {
                LogEntry::Interval(h) => Some(h),
                _ => None,
            })
            .collect();
        assert_eq!(totals.len(), Stage::ALL.len());
        assert_eq!(decode(totals[3].encoded_histogram()).len(), 150);
        let _ = std::fs::remove_file(path);
        let _ = std::fs::remove_file(whole);
    }

    #[test]
    fn csv_has_the_documented_header_and_full_precision_rows() {
        let mut writer = RecordWriter::new(Vec::new()).unwrap();
        let mut r = cycle(41, 20_000);
        r.state = [0.1, -0.2, 1.0 / 3.0, 4.0, 5.5, 6.25];
        r.reference[0] = 1.0;
        r.i_l_a = std::f64::consts::PI;
        r.i_r_a = -1e-300;
        r.flags = flags::SATURATED;
        writer.write(&r).unwrap();
        let mut next = cycle(45, 20_000);
        next.ring_dropped_before = 3;
        writer.write(&next).unwrap();
        let text = String::from_utf8(writer.finish().unwrap()).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], RECORD_HEADER);
        let columns: Vec<&str> = RECORD_HEADER.split(',').collect();
        assert_eq!(columns.len(), 32);
        assert_eq!(lines.len(), 4);
        let row: Vec<&str> = lines[1].split(',').collect();
        assert_eq!(row.len(), columns.len());
        let field = |row: &[&str], name: &str| -> String {
            row[columns.iter().position(|c| *c == name).unwrap()].to_string()
        };
        assert_eq!(field(&row, "t_s"), "0");
        assert_eq!(field(&row, "seq"), "41");
        assert_eq!(field(&row, "theta").parse::<f64>().unwrap(), 1.0 / 3.0);
        assert_eq!(
            field(&row, "i_l").parse::<f64>().unwrap(),
            std::f64::consts::PI
        );
        assert_eq!(field(&row, "i_r").parse::<f64>().unwrap(), -1e-300);
        assert_eq!(field(&row, "flags"), flags::SATURATED.to_string());
        assert_eq!(field(&row, "end_to_end_ns"), "20000");
        assert_eq!(field(&row, "wake_ns"), "10000");
        assert_eq!(field(&row, "dropped"), "0");
        let gap: Vec<&str> = lines[2].split(',').collect();
        assert_eq!(gap.len(), columns.len());
        assert_eq!(field(&gap, "seq"), "42");
        assert_eq!(field(&gap, "flags"), flags::GAP.to_string());
        assert_eq!(field(&gap, "dropped"), "3");
        assert_eq!(field(&gap, "x"), "");
        assert_eq!(field(&gap, "end_to_end_ns"), "");
        let after: Vec<&str> = lines[3].split(',').collect();
        assert_eq!(field(&after, "seq"), "45");
        assert_eq!(field(&after, "t_s"), "0.004");
    }
}
