//! The one place the project reads the clock.
//!
//! Every timestamp that crosses a process boundary (`stamp_ns`, `issued_ns`) and every
//! timeout is `CLOCK_MONOTONIC` in nanoseconds: it never jumps with NTP or the wall clock
//! and is the same clock in every process on the machine, so stamps from the driver and the
//! daemon can be subtracted.

/// `CLOCK_MONOTONIC` now, in nanoseconds since an arbitrary machine-wide origin (boot).
///
/// Served by the vDSO on Linux: no system call, no allocation, no lock, so it is safe to
/// call in the real-time loop. `u64` nanoseconds overflow after 584 years of uptime.
pub fn monotonic_now_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// CPU time the calling thread has used, ns (`CLOCK_THREAD_CPUTIME_ID`): what a thread's
/// work cost, as opposed to how long it ran. Not for the real-time loop: unlike the
/// monotonic clock this is a system call.
pub fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// `clock_gettime(clock)` in ns; 0 if the clock cannot be read.
#[allow(unsafe_code)]
fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = core::mem::MaybeUninit::<libc::timespec>::uninit();
    // SAFETY: `ts.as_mut_ptr()` points to writable, properly aligned storage for one
    // `timespec` owned by this frame; `clock_gettime` writes exactly that struct and nothing
    // else. `assume_init` runs only when the call reported success (rc == 0), i.e. after the
    // kernel/vDSO filled every field.
    let ts = unsafe {
        if libc::clock_gettime(clock, ts.as_mut_ptr()) != 0 {
            // CLOCK_MONOTONIC cannot fail on Linux; returning 0 rather than panicking keeps
            // the loop total, and a 0 stamp is rejected downstream as stale.
            return 0;
        }
        ts.assume_init()
    };
    // Both fields are non-negative for these clocks.
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until `deadline_ns` on `CLOCK_MONOTONIC` (`clock_nanosleep` with `TIMER_ABSTIME`):
/// a periodic loop that sleeps to absolute instants does not accumulate its own lateness, as
/// sleeping for relative durations would. A deadline in the past returns at once. A signal
/// ends the sleep early; callers re-check their deadline, so that only shortens one period.
/// No allocation; one system call.
#[allow(unsafe_code)]
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: `ts` is a valid, initialised timespec that outlives the call; a null remainder
    // pointer is allowed with TIMER_ABSTIME (nothing is written back).
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            core::ptr::null_mut(),
        );
    }
}

/// A `Duration` as whole nanoseconds, saturating at `u64::MAX` (585 years) instead of
/// silently truncating the `u128`.
pub const fn duration_ns(d: core::time::Duration) -> u64 {
    let ns = d.as_nanos();
    if ns > u64::MAX as u128 {
        u64::MAX
    } else {
        ns as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleep_until_reaches_its_absolute_deadline() {
        let deadline = monotonic_now_ns() + 2_000_000;
        sleep_until_ns(deadline);
        assert!(monotonic_now_ns() >= deadline);
        // A deadline in the past returns without sleeping a period.
        let before = monotonic_now_ns();
        sleep_until_ns(before - 1_000_000);
        assert!(monotonic_now_ns() - before < 1_000_000_000);
    }

    #[test]
    fn monotonic_clock_does_not_go_backwards_and_advances() {
        let a = monotonic_now_ns();
        std::thread::sleep(core::time::Duration::from_millis(2));
        let b = monotonic_now_ns();
        assert!(a > 0);
        assert!(
            b >= a + 1_000_000,
            "slept 2 ms but clock moved {} ns",
            b - a
        );
    }

    #[test]
    fn duration_ns_saturates() {
        assert_eq!(
            duration_ns(core::time::Duration::from_millis(20)),
            20_000_000
        );
        assert_eq!(duration_ns(core::time::Duration::MAX), u64::MAX);
    }
}
