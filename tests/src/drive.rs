//! The motor driver's side of the protocol, as the tests play it: publish a state at 1 kHz,
//! take the commands that come back, and wait for the one a test is about.

use std::process::Child;
use std::time::{Duration, Instant};

use balance_client::{CurrentCommand, Driver, FaultCode, Mode, Monitor, StateReading, Telemetry};

use crate::{sigterm, Namespace, PATIENCE};

/// Whether `command` is in `mode` (an undecodable mode is none).
pub fn is(command: &CurrentCommand, mode: Mode) -> bool {
    command.decode_mode() == Ok(mode)
}

/// Publishes an upright, resting state every millisecond, like a motor driver at 1 kHz, and
/// takes the commands that arrive in between, until `done` accepts one or `limit` passes.
/// Returns when the accepted command arrived.
pub fn drive_until(
    driver: &mut Driver,
    limit: Duration,
    mut done: impl FnMut(&CurrentCommand) -> bool,
) -> Option<Instant> {
    const PERIOD: Duration = Duration::from_millis(1);
    let start = Instant::now();
    let mut tick = start;
    while start.elapsed() < limit {
        tick += PERIOD;
        driver
            .publish_state(&StateReading::default())
            .expect("publish state");
        loop {
            let now = Instant::now();
            if now >= tick {
                break;
            }
            if let Ok(Some(command)) = driver.wait_command(tick - now) {
                if done(&command) {
                    return Some(Instant::now());
                }
            }
        }
        // Descheduled for more than a period: start again from now instead of bursting.
        let now = Instant::now();
        if now > tick + PERIOD {
            tick = now;
        }
    }
    None
}

/// Drives for `length`; returns the commands seen.
pub fn drive_for(driver: &mut Driver, length: Duration) -> Vec<CurrentCommand> {
    let mut seen = Vec::new();
    drive_until(driver, length, |c| {
        seen.push(*c);
        false
    });
    seen
}

/// Drives until the daemon of `ns` balances (auto_arm arms it on the first fresh samples),
/// for [`PATIENCE`] at the most; returns when. Every test of a running robot starts here,
/// and one that fails here shows the daemon's `daemon.err`.
#[track_caller]
pub fn drive_until_balancing(driver: &mut Driver, ns: &Namespace) -> Instant {
    drive_until(driver, PATIENCE, |c| is(c, Mode::Balancing))
        .unwrap_or_else(|| panic!("the daemon never armed: {}", ns.read("daemon.err")))
}

/// SIGTERMs a daemon that is balancing for `driver` and drives on (5 s at the most), so that
/// the stop is the signal's and not a stale-sample stop, until a safe stop arrives. Asserts
/// that the last command received is what a shutdown must leave the wheels with: SafeStop
/// for ShutdownRequested, at zero current. Returns when the signal went and when the stop
/// arrived.
#[track_caller]
pub fn sigterm_to_safe_stop(daemon: &Child, driver: &mut Driver) -> (Instant, Instant) {
    sigterm(daemon);
    let signalled = Instant::now();
    let stopped = drive_until(driver, Duration::from_secs(5), |c| is(c, Mode::SafeStop))
        .expect("a safe-stop command after SIGTERM");
    let last = driver
        .latest_command()
        .received
        .expect("a command was received");
    assert_eq!(last.decode_mode(), Ok(Mode::SafeStop));
    assert_eq!(last.decode_fault(), Ok(FaultCode::ShutdownRequested));
    assert_eq!((last.i_left_a, last.i_right_a), (0.0, 0.0));
    (signalled, stopped)
}

/// Takes what `next` brings (each call waits a little for one message) until `done` accepts
/// one or `limit` passes; returns the accepted one and when it came.
fn receive_until<T>(
    limit: Duration,
    mut next: impl FnMut() -> Option<T>,
    mut done: impl FnMut(&T) -> bool,
) -> Option<(Instant, T)> {
    let deadline = Instant::now() + limit;
    while Instant::now() < deadline {
        if let Some(message) = next() {
            if done(&message) {
                return Some((Instant::now(), message));
            }
        }
    }
    None
}

/// Waits without publishing until a command satisfies `done`: the driver of a plant that
/// died, or an observer that is no session.
pub fn listen_until(
    driver: &mut Driver,
    limit: Duration,
    done: impl FnMut(&CurrentCommand) -> bool,
) -> Option<(Instant, CurrentCommand)> {
    receive_until(
        limit,
        || driver.wait_command(Duration::from_millis(5)).ok().flatten(),
        done,
    )
}

/// Waits until a telemetry message (10 Hz) satisfies `done`.
pub fn telemetry_until(
    monitor: &mut Monitor,
    limit: Duration,
    done: impl FnMut(&Telemetry) -> bool,
) -> Option<(Instant, Telemetry)> {
    receive_until(
        limit,
        || {
            monitor
                .wait_telemetry(Duration::from_millis(50))
                .ok()
                .flatten()
        },
        done,
    )
}

/// Waits (for [`PATIENCE`] at the most) until `monitor`'s telemetry says the daemon of `ns`
/// balances the plant the test started; one that fails shows `daemon.err` and `plant.err`.
#[track_caller]
pub fn telemetry_until_balancing(monitor: &mut Monitor, ns: &Namespace) {
    let up = telemetry_until(monitor, PATIENCE, |t| {
        t.decode_mode() == Ok(Mode::Balancing)
    });
    assert!(
        up.is_some(),
        "the plant was never balanced: {}\nplant: {}",
        ns.read("daemon.err"),
        ns.read("plant.err")
    );
}

/// Puts the calling thread at SCHED_FIFO `priority`, as a motor driver runs (and as the
/// tests run `balance-plant --rt-priority 5`, below the daemon's 10): a test that judges the
/// daemon's health while balancing must not measure how long its own driver thread waited
/// for a CPU. Returns whether it took effect (it needs root or `RLIMIT_RTPRIO`); the thread
/// stays at normal priority otherwise.
pub fn drive_at_fifo_priority(priority: i32) -> bool {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pthread_setschedparam on the calling thread with a valid sched_param.
    unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) == 0 }
}
