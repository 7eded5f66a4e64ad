//! The hybrid wait strategy: sleep on the timer until just before the next sample is due,
//! spin for it, and fall back to the event listener when it is late.
//!
//! Why: on a virtual machine an event wake-up costs tens of microseconds (the futex or socket
//! path through the hypervisor), while spinning costs a whole core and, at SCHED_FIFO, trips
//! the kernel's RT throttling. A plant that samples on a fixed schedule makes arrivals
//! predictable, so the loop can sleep most of the period and spin only around the arrival.
//!
//! [`ArrivalPredictor`] learns the sample period and phase from the arrival times and sizes
//! the guard (how early to stop sleeping) and the window (how long to spin) from the observed
//! jitter and the timer's own lateness. It is pure arithmetic on integers: no allocation, no
//! clock of its own, so it is tested with made-up arrival times.

/// The configured bounds of the hybrid wait (`loop.hybrid_guard_us`, `loop.hybrid_window_us`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HybridSettings {
    /// Smallest guard: the sleep ends at least this long before the predicted arrival, ns.
    pub min_guard_ns: u64,
    /// Smallest spin window after the predicted arrival, ns.
    pub min_window_ns: u64,
    /// Whether guard and window grow with the observed jitter and timer lateness.
    pub adapt: bool,
}

/// What the control thread should do for the next sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WaitPlan {
    /// Sleep on CLOCK_MONOTONIC until this instant (0: do not sleep, spin at once).
    pub sleep_until_ns: u64,
    /// Spin until this instant; then fall back to the event listener.
    pub spin_until_ns: u64,
}

/// Learns when samples arrive. Times are CLOCK_MONOTONIC ns of the control thread noticing a
/// sample (for a spinning thread that is within a microsecond of its publication).
#[derive(Debug, Clone, Copy)]
pub struct ArrivalPredictor {
    settings: HybridSettings,
    nominal_period_ns: u64,
    period_ns: f64,
    last_arrival_ns: Option<u64>,
    /// Exponentially weighted mean absolute deviation of arrivals from the prediction, ns.
    jitter_ns: f64,
    /// Exponentially weighted lateness of the timer (woke − asked), ns.
    timer_lateness_ns: f64,
}

/// Weight of a new observation in the running estimates: about the last 32 samples count.
const SMOOTHING: f64 = 1.0 / 32.0;
/// Guard and window cover this many mean deviations (≈ 3 standard deviations for a normal).
const DEVIATIONS: f64 = 4.0;

impl ArrivalPredictor {
    /// A predictor for samples nominally `nominal_period_ns` apart.
    pub fn new(settings: HybridSettings, nominal_period_ns: u64) -> Self {
        ArrivalPredictor {
            settings,
            nominal_period_ns,
            period_ns: nominal_period_ns as f64,
            last_arrival_ns: None,
            jitter_ns: 0.0,
            timer_lateness_ns: 0.0,
        }
    }

    /// The guard in force, ns.
    pub fn guard_ns(&self) -> u64 {
        let adaptive = if self.settings.adapt {
            (self.timer_lateness_ns + DEVIATIONS * self.jitter_ns) as u64
        } else {
            0
        };
        self.settings.min_guard_ns.max(adaptive)
    }

    /// The spin window in force, ns.
    pub fn window_ns(&self) -> u64 {
        let adaptive = if self.settings.adapt {
            (DEVIATIONS * self.jitter_ns) as u64
        } else {
            0
        };
        self.settings.min_window_ns.max(adaptive)
    }

    /// The learned period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns as u64
    }

    /// How to wait for the sample after the one that arrived last. Before the first arrival
    /// there is nothing to predict: spin for one period from `now_ns`.
    pub fn plan(&self, now_ns: u64) -> WaitPlan {
        let Some(last) = self.last_arrival_ns else {
            return WaitPlan {
                sleep_until_ns: 0,
                spin_until_ns: now_ns + self.nominal_period_ns,
            };
        };
        let mut predicted = last + self.period_ns as u64;
        // Samples were missed: aim at the next slot of the same phase.
        while predicted + self.window_ns() < now_ns {
            predicted += self.period_ns as u64;
        }
        let wake = predicted.saturating_sub(self.guard_ns());
        WaitPlan {
            sleep_until_ns: if wake > now_ns { wake } else { 0 },
            spin_until_ns: predicted + self.window_ns(),
        }
    }

    /// A sample was noticed at `arrival_ns`.
    pub fn observe_arrival(&mut self, arrival_ns: u64) {
        if let Some(last) = self.last_arrival_ns {
            let delta = arrival_ns.saturating_sub(last) as f64;
            let nominal = self.nominal_period_ns as f64;
            // An interval of about one period updates the period and the jitter; a longer one
            // (a lost sample, a pause) only moves the phase.
            if delta > 0.5 * nominal && delta < 1.5 * nominal {
                let deviation = (delta - self.period_ns).abs();
                self.jitter_ns += SMOOTHING * (deviation - self.jitter_ns);
                self.period_ns += SMOOTHING * (delta - self.period_ns);
            }
        }
        self.last_arrival_ns = Some(arrival_ns);
    }

    /// The timer was asked for `asked_ns` and the thread woke at `woke_ns`.
    pub fn observe_timer(&mut self, asked_ns: u64, woke_ns: u64) {
        let lateness = woke_ns.saturating_sub(asked_ns) as f64;
        self.timer_lateness_ns += SMOOTHING * (lateness - self.timer_lateness_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PERIOD: u64 = 1_000_000;

    fn settings() -> HybridSettings {
        HybridSettings {
            min_guard_ns: 20_000,
            min_window_ns: 50_000,
            adapt: true,
        }
    }

    #[test]
    fn spins_for_a_period_before_the_first_sample() {
        let p = ArrivalPredictor::new(settings(), PERIOD);
        assert_eq!(
            p.plan(5),
            WaitPlan {
                sleep_until_ns: 0,
                spin_until_ns: 5 + PERIOD
            }
        );
    }

    #[test]
    fn sleeps_until_the_guard_before_a_regular_arrival() {
        let mut p = ArrivalPredictor::new(settings(), PERIOD);
        for k in 0..100 {
            p.observe_arrival(1_000 + k * PERIOD);
        }
        let now = 1_000 + 99 * PERIOD + 10_000;
        let plan = p.plan(now);
        let next = 1_000 + 100 * PERIOD;
        assert_eq!(plan.sleep_until_ns, next - p.guard_ns());
        assert_eq!(plan.spin_until_ns, next + p.window_ns());
        assert_eq!(p.guard_ns(), 20_000, "no jitter: the configured minimum");
    }

    #[test]
    fn jitter_and_timer_lateness_widen_guard_and_window() {
        let mut p = ArrivalPredictor::new(settings(), PERIOD);
        let mut t = 0;
        for k in 0..200u64 {
            // ±30 µs of alternating jitter.
            t += if k % 2 == 0 {
                PERIOD + 30_000
            } else {
                PERIOD - 30_000
            };
            p.observe_arrival(t);
            p.observe_timer(t, t + 40_000);
        }
        assert!(p.window_ns() > 100_000, "window {}", p.window_ns());
        assert!(
            p.guard_ns() > p.window_ns(),
            "the guard also covers timer lateness"
        );
        let (min_guard, min_window) = (settings().min_guard_ns, settings().min_window_ns);
        let fixed = ArrivalPredictor::new(
            HybridSettings {
                adapt: false,
                ..settings()
            },
            PERIOD,
        );
        assert_eq!(
            (fixed.guard_ns(), fixed.window_ns()),
            (min_guard, min_window)
        );
    }

    #[test]
    fn a_missed_sample_keeps_the_phase() {
        let mut p = ArrivalPredictor::new(settings(), PERIOD);
        for k in 0..50 {
            p.observe_arrival(k * PERIOD);
        }
        // Sample 50 never came; we are past its window, so aim at 51.
        let now = 50 * PERIOD + 200_000;
        let plan = p.plan(now);
        assert_eq!(plan.spin_until_ns, 51 * PERIOD + p.window_ns());
        // A long pause does not corrupt the period.
        p.observe_arrival(80 * PERIOD);
        assert_eq!(p.period_ns(), PERIOD);
    }
}
