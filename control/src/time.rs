//! Time conversions shared by every process, so that the simulator and the daemon in lockstep
//! derive the same `f64` seconds from the same integer nanoseconds, to the last bit.

/// Nanoseconds per second.
pub const NANOS_PER_SECOND: u64 = 1_000_000_000;

/// Seconds from integer nanoseconds. Every place that turns a sample stamp or a control period
/// into seconds goes through here: `k * period` in `f64` and `(k * period_ns) as f64 * 1e-9`
/// differ in the last bits, and lockstep equivalence with the offline simulator needs one rule.
#[inline]
pub fn seconds_from_ns(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

/// Integer nanoseconds of a period given in seconds, rounded to the nearest nanosecond.
/// Returns `None` for a non-finite, non-positive or over-long (more than about 584 years) period.
pub fn period_ns_from_seconds(seconds: f64) -> Option<u64> {
    if !seconds.is_finite() || seconds <= 0.0 || seconds > 1.0e9 {
        return None;
    }
    let ns = libm::round(seconds * 1e9);
    if ns < 1.0 {
        None
    } else {
        Some(ns as u64)
    }
}
