//! What one run of the latency suite found, row by row: the data [`crate::suite`] measures and
//! [`crate::report`] writes, kept apart from both so that neither imports the other.

use std::path::PathBuf;
use std::time::Duration;

use hdrhistogram::Histogram;

use balanced::stats::{Stage, StageLatency};

use crate::chain::ChainRun;
use crate::compute::RbfTiming;
use crate::fleet::FleetRun;
use crate::hist::percentiles;
use crate::machine::Machine;
use crate::product::{parse_round_trip, DaemonSpec, PairRun, Recording, RoundTrip};

/// The suite's settings, from the command line.
#[derive(Debug, Clone)]
pub struct Options {
    /// A few seconds per row and a reduced scaling section, for CI.
    pub quick: bool,
    /// Control rate of the floors and product rows, Hz.
    pub rate_hz: u32,
    /// Length of each floor and product row.
    pub duration: Duration,
    /// Control-side CPU (A) and plant-side CPU (B).
    pub control_cpu: Option<usize>,
    /// See `control_cpu`.
    pub plant_cpu: Option<usize>,
    /// SCHED_FIFO priority of the control side.
    pub priority: u8,
    /// SCHED_FIFO priority of the plant side; `None` runs it SCHED_OTHER.
    pub plant_priority: Option<u8>,
    /// Run CPU hogs on the plant side's CPUs during the whole suite.
    pub load: bool,
    /// Output directory.
    pub out: PathBuf,
    /// Build `balanced` and `balance-plant` first (skip with `--no-build`).
    pub build: bool,
    /// The command line, for the report.
    pub command_line: String,
}

/// The product's deadline budget, µs (config/balanced.toml's default), capped at the period
/// for rates above 2 kHz, where a budget longer than a period would hide every miss.
pub const BUDGET_US: u64 = 500;

/// One floor row.
pub struct FloorRow {
    /// File stem of its interval log.
    pub key: String,
    /// Row name in tables and the chart.
    pub name: String,
    /// What the row measures.
    pub what: String,
    /// Tagged histograms, ns; the first is the row's main one (charted).
    pub histograms: Vec<(&'static str, Histogram<u64>)>,
    /// Counts and caveats.
    pub notes: String,
}

impl FloorRow {
    /// A histogram by tag.
    pub fn get(&self, tag: &str) -> Option<&Histogram<u64>> {
        self.histograms
            .iter()
            .find(|(t, h)| *t == tag && !h.is_empty())
            .map(|(_, h)| h)
    }
}

/// One product row: a wait strategy, its run or why it did not run.
pub struct ProductRow {
    /// File stem of its interval log.
    pub key: String,
    /// Row name.
    pub name: String,
    /// Its daemon settings.
    pub spec: DaemonSpec,
    /// The run, or why there is none.
    pub outcome: Result<PairRun, String>,
}

/// What one recording-cost row measured, taken from the daemon's exit report and the size of
/// its record file: plain numbers, so the table can be rendered (and tested) without a run.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingCost {
    /// Cycles the statistics thread folded, i.e. the cycles the record holds (a cycle the
    /// ring dropped is neither).
    pub cycles: u64,
    /// End-to-end latency over the run, from the exit report, ns.
    pub end_to_end: StageLatency,
    /// The statistics thread's CPU time over the daemon's uptime, 0..=1.
    pub stats_thread_cpu_duty: f64,
    /// The control thread's CPU share while the plant ran, when readable.
    pub control_thread_cpu: Option<f64>,
    /// Size of the record file, bytes; `None` without `--record`.
    pub record_bytes: Option<u64>,
    /// Deadline misses, from the exit report.
    pub deadline_misses: u64,
    /// When the plant's robot fell, s.
    pub fell_at_s: Option<f64>,
}

impl RecordingCost {
    /// The numbers of `run`.
    pub fn of(run: &PairRun) -> RecordingCost {
        RecordingCost {
            cycles: run.report.counters.cycles,
            end_to_end: run.report.stage(Stage::EndToEnd),
            stats_thread_cpu_duty: run.report.stats_thread_cpu_duty,
            control_thread_cpu: run.cpu.map(|c| c.share),
            record_bytes: run.record_bytes,
            deadline_misses: run.report.counters.deadline_misses,
            fell_at_s: run.fell_at_s,
        }
    }

    /// The record's size per recorded cycle; `None` without a record or without cycles.
    pub fn bytes_per_cycle(&self) -> Option<f64> {
        bytes_per_cycle(self.record_bytes?, self.cycles)
    }
}

/// `bytes / cycles`, the file's whole size (CSV header, MCAP summary and index included)
/// spread over its cycles; `None` for no cycles, where there is nothing to spread it over.
pub fn bytes_per_cycle(bytes: u64, cycles: u64) -> Option<f64> {
    (cycles > 0).then(|| bytes as f64 / cycles as f64)
}

/// One row of the recording-cost table: the event product row run with `recording`.
pub struct RecordingRow {
    /// What the daemon recorded.
    pub recording: Recording,
    /// The row's numbers, or why there are none.
    pub outcome: Result<RecordingCost, String>,
}

/// What one row of the drivers section measured: the driver's own round trip beside the
/// daemon's view of the same run, as plain numbers (so the table renders without a run).
#[derive(Debug, Clone, PartialEq)]
pub struct DriverRun {
    /// From the driver's summary line.
    pub round_trip: RoundTrip,
    /// The daemon's cycles, from its exit report.
    pub cycles: u64,
    /// The daemon's end-to-end (sample stamp → command published), from its exit report, ns.
    pub end_to_end: StageLatency,
    /// Deadline misses, from the exit report.
    pub deadline_misses: u64,
    /// The driver process's CPU over its life, share of a core.
    pub driver_cpu: Option<f64>,
    /// The driver's summary line, quoted in the report.
    pub line: String,
}

impl DriverRun {
    /// The numbers of `run`, or why its driver printed no round trip.
    pub fn of(run: &PairRun) -> Result<DriverRun, String> {
        Ok(DriverRun {
            round_trip: parse_round_trip(&run.plant_line).ok_or_else(|| {
                format!(
                    "no round-trip line in the driver's output: {:?}",
                    run.plant_line
                )
            })?,
            cycles: run.report.counters.cycles,
            end_to_end: run.report.stage(Stage::EndToEnd),
            deadline_misses: run.report.counters.deadline_misses,
            driver_cpu: run.driver_cpu,
            line: run.plant_line.clone(),
        })
    }
}

/// One row of the drivers section: the same daemon config served by one driver.
pub struct DriverRow {
    /// File stem of its interval log.
    pub key: &'static str,
    /// Which driver, as the report names it.
    pub name: &'static str,
    /// How long it waits for the answer to its sample before it applies the newest command:
    /// the round trips it can measure end there.
    pub answer_wait: &'static str,
    /// The row's numbers, or why there are none ("not run: …" when the driver is missing).
    pub outcome: Result<DriverRun, String>,
}

/// One control rate of the scaling section.
pub struct RateRow {
    /// Hz.
    pub rate_hz: u32,
    /// The budget used, µs.
    pub budget_us: u64,
    /// The run, or why there is none.
    pub outcome: Result<PairRun, String>,
}

/// N pairs side by side.
pub struct RobotsRow {
    /// Pairs.
    pub n: usize,
    /// One run per pair, or why there is none.
    pub outcome: Result<Vec<PairRun>, String>,
}

/// Lockstep throughput of one path.
pub struct LockstepRow {
    /// Which path.
    pub name: String,
    /// (cycles, seconds), or why there is none.
    pub outcome: Result<(u64, f64), String>,
}

/// Everything the report is written from.
pub struct Results {
    /// The options.
    pub options: Options,
    /// The machine.
    pub machine: Machine,
    /// Floors in run order.
    pub floors: Vec<FloorRow>,
    /// cyclictest's command and summary, or why it did not run.
    pub cyclictest: Result<(String, String), String>,
    /// Product rows.
    pub products: Vec<ProductRow>,
    /// The event product row without a record, with CSV and with MCAP.
    pub recordings: Vec<RecordingRow>,
    /// The event row's daemon at 1 kHz served by the Rust Driver and by the Python example.
    pub drivers: Vec<DriverRow>,
    /// The event row's daemon at 1 kHz served by balance-odrive on emulated hardware: the IMU
    /// sample → torque frame chain, or why it did not run.
    pub chain: Result<ChainRun, String>,
    /// The event row's pair with and without `balance-zenoh` publishing every cycle, or why
    /// it did not run.
    pub fleet: Result<FleetRun, String>,
    /// Rates.
    pub rates: Vec<RateRow>,
    /// RBF widths.
    pub rbf: Result<Vec<RbfTiming>, String>,
    /// Robots.
    pub robots: Vec<RobotsRow>,
    /// Lockstep paths.
    pub lockstep: Vec<LockstepRow>,
    /// What ran as load, if anything.
    pub load: Option<String>,
    /// Wall time of the whole suite.
    pub wall: Duration,
    /// /proc/loadavg when the suite ended.
    pub load_after: String,
}

impl Results {
    /// A floor by key.
    pub fn floor(&self, key: &str) -> Option<&FloorRow> {
        self.floors.iter().find(|f| f.key == key)
    }

    /// A product row's run by key.
    pub fn product(&self, key: &str) -> Option<&PairRun> {
        self.products
            .iter()
            .find(|p| p.key == key)
            .and_then(|p| p.outcome.as_ref().ok())
    }
}

/// The budget at `rate_hz`: [`BUDGET_US`], or one period when that is shorter.
pub fn budget_for(rate_hz: u32) -> u64 {
    BUDGET_US.min(1_000_000 / u64::from(rate_hz).max(1))
}

/// "SCHED_FIFO 70" or "SCHED_OTHER".
pub fn policy_text(priority: Option<u8>) -> String {
    priority.map_or("SCHED_OTHER".into(), |p| format!("SCHED_FIFO {p}"))
}

impl Options {
    /// Where the two sides run.
    pub fn placement(&self) -> crate::procs::Placement {
        crate::procs::Placement {
            control_cpu: self.control_cpu,
            control_priority: self.priority,
            plant_cpu: self.plant_cpu,
            plant_priority: self.plant_priority,
        }
    }
}

/// Percentiles of `h` in µs, or `None`.
pub fn us_percentiles(h: Option<&Histogram<u64>>) -> Option<[f64; 6]> {
    percentiles(h?).map(|p| p.map(us))
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_per_cycle_spreads_the_whole_file_and_has_no_value_without_cycles() {
        assert_eq!(bytes_per_cycle(3_710_000, 10_000), Some(371.0));
        assert_eq!(bytes_per_cycle(1234, 0), None);
        let cost = RecordingCost {
            cycles: 4,
            end_to_end: StageLatency::default(),
            stats_thread_cpu_duty: 0.0,
            control_thread_cpu: None,
            record_bytes: None,
            deadline_misses: 0,
            fell_at_s: None,
        };
        assert_eq!(cost.bytes_per_cycle(), None, "no record, no size");
        let cost = RecordingCost {
            record_bytes: Some(10),
            ..cost
        };
        assert_eq!(cost.bytes_per_cycle(), Some(2.5));
    }
}
