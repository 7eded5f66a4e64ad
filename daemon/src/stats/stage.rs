//! The timed stages of a cycle and the one histogram shape every stage is kept in.

use hdrhistogram::Histogram;

use crate::cycle::CycleRecord;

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

    /// The tag of this stage's histograms in interval logs, and its key in the JSON report.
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

    /// Position in [`Stage::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// An empty histogram of the one shape all stage histograms share, so that any of them can be
/// added to any other. Fixed size: its memory (about 180 KiB) is allocated here, never while
/// recording.
pub fn new_histogram() -> Histogram<u64> {
    let mut h = Histogram::new_with_bounds(HISTOGRAM_LOW_NS, HISTOGRAM_HIGH_NS, HISTOGRAM_SIGFIGS)
        .expect("constant bounds 1..=1e9 at 3 digits are valid");
    h.auto(false);
    h
}

/// `value_ns` clamped into 0..=[`HISTOGRAM_HIGH_NS`], and whether it had to be.
pub fn clamp_ns(value_ns: i128) -> (u64, bool) {
    let clamped = value_ns.clamp(0, i128::from(HISTOGRAM_HIGH_NS)) as u64;
    (clamped, i128::from(clamped) != value_ns)
}
