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
//!
//! The window grows with the jitter, so on a noisy host (a VM whose timer is late by 2 ms at
//! p99) it grows past the period and hybrid becomes spin: 57 % of a core was measured. The
//! promise of hybrid is to spin a small part of the time, so [`SpinDutyCap`] keeps the spin
//! time of the last second under `loop.hybrid_max_spin_duty`: a wait whose planned spin would
//! break it goes to the event listener instead, and is counted.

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

impl WaitPlan {
    /// How long this plan spins at most when it starts at `now_ns`: from the end of its sleep
    /// (or now, if it does not sleep) to the end of its window, ns.
    pub fn spin_budget_ns(&self, now_ns: u64) -> u64 {
        self.spin_until_ns
            .saturating_sub(self.sleep_until_ns.max(now_ns))
    }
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

/// Length of the sliding window over which [`SpinDutyCap`] judges the spin duty, ns.
pub const DUTY_WINDOW_NS: u64 = 1_000_000_000;
/// The window is kept as this many buckets, so that it slides in steps of a tenth.
const DUTY_BUCKETS: usize = 10;
const DUTY_BUCKET_NS: u64 = DUTY_WINDOW_NS / DUTY_BUCKETS as u64;

/// The spin time of the last second, against a cap (`loop.hybrid_max_spin_duty`).
///
/// The window is the current bucket of 100 ms and the nine before it, so it covers the last
/// 0.9 to 1 s. A spin is allowed only if what was spun in the window plus the longest this
/// spin may last stays within `max_duty` of a second. The window only loses spin time as it
/// slides, so the spin time of any window stays within the cap, give or take the last poll of
/// a spin that ends just after its plan. Before a second has passed the window is judged as a
/// full second, which lets the first arrival be found by spinning.
#[derive(Debug, Clone, Copy)]
pub struct SpinDutyCap {
    max_duty: f64,
    budget_ns: u64,
    spun_ns: [u64; DUTY_BUCKETS],
    /// Absolute index (`now_ns / DUTY_BUCKET_NS`) of the newest bucket.
    newest: u64,
}

impl SpinDutyCap {
    /// A cap of `max_duty` (0 < v <= 1; 1 never refuses a spin).
    pub fn new(max_duty: f64) -> Self {
        SpinDutyCap {
            max_duty,
            budget_ns: (max_duty * DUTY_WINDOW_NS as f64) as u64,
            spun_ns: [0; DUTY_BUCKETS],
            newest: 0,
        }
    }

    /// The configured cap.
    pub fn max_duty(&self) -> f64 {
        self.max_duty
    }

    /// Moves the window so that its newest bucket holds `now_ns`, emptying the buckets it
    /// leaves behind.
    fn slide_to(&mut self, now_ns: u64) {
        let index = now_ns / DUTY_BUCKET_NS;
        if index <= self.newest {
            return;
        }
        let passed = (index - self.newest).min(DUTY_BUCKETS as u64);
        for k in 1..=passed {
            self.spun_ns[((self.newest + k) % DUTY_BUCKETS as u64) as usize] = 0;
        }
        self.newest = index;
    }

    /// Spin time in the window ending at `now_ns`, ns.
    pub fn spun_in_window_ns(&mut self, now_ns: u64) -> u64 {
        self.slide_to(now_ns);
        self.spun_ns.iter().sum()
    }

    /// The spin duty of the window ending at `now_ns` (0..=1).
    pub fn duty(&mut self, now_ns: u64) -> f64 {
        self.spun_in_window_ns(now_ns) as f64 / DUTY_WINDOW_NS as f64
    }

    /// Whether a spin of at most `planned_ns` starting at `now_ns` keeps the window's spin
    /// time within the cap.
    pub fn allows(&mut self, now_ns: u64, planned_ns: u64) -> bool {
        if self.max_duty >= 1.0 {
            return true;
        }
        self.spun_in_window_ns(now_ns).saturating_add(planned_ns) <= self.budget_ns
    }

    /// A spin of `spun_ns` ended at `now_ns`.
    pub fn record(&mut self, now_ns: u64, spun_ns: u64) {
        self.slide_to(now_ns);
        let bucket = (self.newest % DUTY_BUCKETS as u64) as usize;
        self.spun_ns[bucket] = self.spun_ns[bucket].saturating_add(spun_ns);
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

    /// Replays arrivals at `PERIOD` plus `jitter(k)` through the predictor and the cap as the
    /// hybrid waiter does (sleep, then spin until the sample or the window's end, or the event
    /// when the cap refuses), with a timer `timer_late_ns` late. Returns the largest duty seen,
    /// the fallbacks and the spin time of the whole run, ns.
    fn replay(
        max_duty: f64,
        cycles: u64,
        timer_late_ns: u64,
        jitter: impl Fn(u64) -> i64,
    ) -> (f64, u64, u64) {
        let mut p = ArrivalPredictor::new(settings(), PERIOD);
        let mut cap = SpinDutyCap::new(max_duty);
        let (mut worst, mut fallbacks, mut total) = (0.0f64, 0, 0);
        let mut now = 0;
        for k in 1..=cycles {
            let arrival = (k * PERIOD).saturating_add_signed(jitter(k)).max(now);
            let plan = p.plan(now);
            if cap.allows(now, plan.spin_budget_ns(now)) {
                if plan.sleep_until_ns != 0 {
                    let woke = plan.sleep_until_ns + timer_late_ns;
                    p.observe_timer(plan.sleep_until_ns, woke);
                    now = woke;
                }
                let end = arrival.clamp(now, plan.spin_until_ns.max(now));
                cap.record(end, end - now);
                total += end - now;
            } else {
                fallbacks += 1;
            }
            now = now.max(arrival);
            p.observe_arrival(arrival);
            worst = worst.max(cap.duty(now));
        }
        (worst, fallbacks, total)
    }

    /// A noisy host: arrivals scattered over ±400 µs (a deterministic pseudo-random
    /// sequence), used with a timer 1.5 ms late.
    fn noisy(k: u64) -> i64 {
        let x = k
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((x >> 33) % 800_001) as i64 - 400_000
    }

    #[test]
    fn on_a_noisy_host_the_cap_holds_the_spin_duty_and_counts_the_fallbacks() {
        let cycles = 20_000;
        let (uncapped, none, _) = replay(1.0, cycles, 1_500_000, noisy);
        assert_eq!(none, 0, "a cap of 1 never refuses");
        assert!(
            uncapped > 0.3,
            "without the cap hybrid spins: duty {uncapped}"
        );
        let (worst, fallbacks, total) = replay(0.1, cycles, 1_500_000, noisy);
        assert!(worst <= 0.1, "duty {worst} over the cap");
        assert!(fallbacks > 0);
        assert!(total > 0, "the cap still lets some waits spin");
        let seconds = cycles * PERIOD / DUTY_WINDOW_NS;
        assert!(
            total <= (seconds + 1) * DUTY_WINDOW_NS / 10,
            "spun {total} ns"
        );
    }

    #[test]
    fn on_a_quiet_host_the_default_cap_never_refuses() {
        // ±1 µs of jitter, a timer 10 µs late: the guard and window stay at their minimum
        // (150 µs planned per 1 ms, about 50 µs spun).
        let (worst, fallbacks, _) = replay(0.1, 10_000, 10_000, |k| (k % 3) as i64 * 1_000 - 1_000);
        assert_eq!(fallbacks, 0);
        assert!(worst < 0.1, "duty {worst}");
    }

    #[test]
    fn the_window_slides_and_forgets_old_spins() {
        let mut cap = SpinDutyCap::new(0.1);
        let tenth = DUTY_WINDOW_NS / 10;
        assert!(cap.allows(0, tenth), "the whole budget, once");
        cap.record(50_000_000, tenth);
        assert!(!cap.allows(60_000_000, 1), "the budget is spent");
        assert_eq!(cap.duty(60_000_000), 0.1);
        // Still inside the window 0.95 s later...
        assert!(!cap.allows(DUTY_WINDOW_NS - 1, 1));
        // ...and gone once its bucket has left it.
        assert!(cap.allows(DUTY_WINDOW_NS + 50_000_000, tenth));
        assert_eq!(cap.spun_in_window_ns(DUTY_WINDOW_NS + 50_000_000), 0);
        // A long silence empties every bucket.
        cap.record(2 * DUTY_WINDOW_NS, tenth / 2);
        assert_eq!(cap.spun_in_window_ns(10 * DUTY_WINDOW_NS), 0);
    }

    #[test]
    fn a_plans_spin_budget_runs_from_the_end_of_its_sleep() {
        let plan = WaitPlan {
            sleep_until_ns: 1_000,
            spin_until_ns: 1_500,
        };
        assert_eq!(plan.spin_budget_ns(0), 500);
        assert_eq!(plan.spin_budget_ns(1_200), 300);
        assert_eq!(plan.spin_budget_ns(2_000), 0);
    }
}
