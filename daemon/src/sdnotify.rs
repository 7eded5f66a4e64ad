//! The service manager's side of the daemon: systemd's `sd_notify` protocol (`Type=notify`,
//! `WatchdogSec=`), spoken from the statistics thread and never from the control thread.
//!
//! What is sent, and when:
//! - `READY=1` once the control thread has finished its real-time setup, created its iceoryx2
//!   ports and entered its loop (its [heartbeat](crate::shared_status::SharedStatus::heartbeat) is
//!   non-zero). From then on a driver that connects finds a daemon listening, so a plant unit
//!   ordered `After=balanced.service` starts against a ready daemon. Readiness does not wait
//!   for a first answered sample: a daemon waiting for its driver is up.
//! - `WATCHDOG=1` every half `WATCHDOG_USEC`, but only when the last interval was healthy (see
//!   [`Health`]): when the control thread hangs or, while balancing, misses its deadlines or
//!   runs on stale samples, the pings stop and systemd kills and restarts the daemon.
//! - `STATUS=` a one-line [`StatusSummary`] (`key=value` pairs) at most once a second, which
//!   `systemctl status balanced` shows.
//! - `STOPPING=1` as soon as a stop is requested (SIGTERM) or the control thread ended.
//!
//! Nothing is sent unless `NOTIFY_SOCKET` is set. The protocol is one datagram of
//! newline-separated `KEY=value` lines to the `AF_UNIX` socket named by `NOTIFY_SOCKET`, a
//! path or, with a leading `@`, a Linux abstract socket name (sd_notify(3) defines both). It
//! is written here (std only) rather than taken from the `sd-notify` crate because that crate
//! (0.5) connects to the variable's value as a path and so cannot reach an abstract socket.

use std::ffi::{OsStr, OsString};
use std::fmt;
use std::io;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::Duration;

use balance_client::{FaultCode, Mode};

/// The environment variable that names the notification socket.
pub const NOTIFY_SOCKET: &str = "NOTIFY_SOCKET";
/// The environment variable that carries the watchdog timeout, µs.
pub const WATCHDOG_USEC: &str = "WATCHDOG_USEC";
/// The environment variable that names the process the watchdog timeout is meant for.
pub const WATCHDOG_PID: &str = "WATCHDOG_PID";

/// A deadline-miss share above this, in one watchdog interval while balancing, is unhealthy:
/// more than 1 % of cycles late is no longer noise from the host but a daemon that cannot
/// keep its rate. "Above", not "at": at 1 kHz with `WatchdogSec=200ms` an interval has 100
/// cycles, and one late cycle must not withhold a ping (two withheld in a row and systemd
/// restarts the daemon, which drops the robot for longer than any miss would).
pub const MAX_MISS_RATIO: f64 = 0.01;
/// A share of stale samples above this, in one interval while balancing, is unhealthy.
pub const MAX_STALE_RATIO: f64 = 0.01;
/// The shortest silence of the control thread that counts as a hang, ns. The statistics
/// thread samples the heartbeat every few ms and a loaded host delays both threads, so a
/// loop that waits 1 ms per iteration is not called stalled after 2 ms.
pub const MIN_STALL_NS: u64 = 50_000_000;
/// How often `STATUS=` is sent, ns.
pub const STATUS_PERIOD_NS: u64 = 1_000_000_000;
/// The health verdict's interval when systemd runs no watchdog (it then only feeds
/// `STATUS=`), ns.
pub const UNWATCHED_JUDGE_PERIOD_NS: u64 = 1_000_000_000;
/// How long one send may block the statistics thread when the service manager does not
/// read its socket. The thread has a 16 s ring behind it, so this costs no records.
const SEND_TIMEOUT: Duration = Duration::from_millis(100);

/// Why the notification socket or the watchdog settings cannot be used.
#[derive(Debug)]
pub enum NotifySetupError {
    /// `NOTIFY_SOCKET` is empty or of a kind other than a path or an abstract name (systemd
    /// also knows `vsock:` addresses, for virtual machines; a daemon inside a VM is not this
    /// daemon's deployment).
    UnsupportedAddress { address: OsString },
    /// The socket could not be created.
    Socket { address: OsString, error: io::Error },
    /// `WATCHDOG_USEC` is not a positive integer.
    InvalidWatchdogUsec { value: OsString },
}

impl fmt::Display for NotifySetupError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NotifySetupError::UnsupportedAddress { address } => write!(
                f,
                "{NOTIFY_SOCKET}={:?} is not a socket path (starting with '/') or an abstract \
                 socket name (starting with '@')",
                address
            ),
            NotifySetupError::Socket { address, error } => {
                write!(
                    f,
                    "cannot open the socket {NOTIFY_SOCKET}={address:?}: {error}"
                )
            }
            NotifySetupError::InvalidWatchdogUsec { value } => write!(
                f,
                "{WATCHDOG_USEC}={value:?} is not a positive number of microseconds"
            ),
        }
    }
}

impl std::error::Error for NotifySetupError {}

/// An unconnected datagram socket and the service manager's address.
pub struct NotifySocket {
    socket: UnixDatagram,
    address: SocketAddr,
    name: OsString,
}

impl NotifySocket {
    /// The socket named by `NOTIFY_SOCKET`, or `None` when the variable is unset (the daemon
    /// was not started by a service manager that listens).
    pub fn from_env() -> Result<Option<NotifySocket>, NotifySetupError> {
        match std::env::var_os(NOTIFY_SOCKET) {
            Some(value) => NotifySocket::new(&value).map(Some),
            None => Ok(None),
        }
    }

    /// A socket for `address`: a path (`/run/systemd/notify`) or an abstract name
    /// (`@/org/freedesktop/systemd1/notify/…`; the `@` stands for the leading NUL byte).
    pub fn new(address: &OsStr) -> Result<NotifySocket, NotifySetupError> {
        let bytes = address.as_bytes();
        let socket_error = |error: io::Error| NotifySetupError::Socket {
            address: address.to_owned(),
            error,
        };
        let parsed = match bytes.first() {
            Some(b'/') => SocketAddr::from_pathname(std::path::Path::new(address)),
            Some(b'@') if bytes.len() > 1 => SocketAddr::from_abstract_name(&bytes[1..]),
            _ => {
                return Err(NotifySetupError::UnsupportedAddress {
                    address: address.to_owned(),
                })
            }
        }
        .map_err(socket_error)?;
        let socket = UnixDatagram::unbound().map_err(socket_error)?;
        socket
            .set_write_timeout(Some(SEND_TIMEOUT))
            .map_err(socket_error)?;
        Ok(NotifySocket {
            socket,
            address: parsed,
            name: address.to_owned(),
        })
    }

    /// The address as given in `NOTIFY_SOCKET`.
    pub fn name(&self) -> &OsStr {
        &self.name
    }

    /// Sends one datagram of `KEY=value` lines.
    pub fn send(&self, message: &str) -> io::Result<()> {
        let sent = self
            .socket
            .send_to_addr(message.as_bytes(), &self.address)?;
        if sent == message.len() {
            Ok(())
        } else {
            Err(io::Error::new(
                io::ErrorKind::WriteZero,
                format!("sent {sent} of {} bytes", message.len()),
            ))
        }
    }
}

/// The watchdog timeout systemd set for this process (`WATCHDOG_USEC`), or `None` when there
/// is none or it is meant for another process (`WATCHDOG_PID` names another pid, as when the
/// variable is inherited by a child).
pub fn watchdog_timeout_from_env() -> Result<Option<Duration>, NotifySetupError> {
    parse_watchdog(
        std::env::var_os(WATCHDOG_USEC).as_deref(),
        std::env::var_os(WATCHDOG_PID).as_deref(),
        std::process::id(),
    )
}

fn parse_watchdog(
    usec: Option<&OsStr>,
    pid: Option<&OsStr>,
    own_pid: u32,
) -> Result<Option<Duration>, NotifySetupError> {
    let Some(usec) = usec else {
        return Ok(None);
    };
    if let Some(pid) = pid {
        if pid.to_str().and_then(|p| p.parse::<u32>().ok()) != Some(own_pid) {
            return Ok(None);
        }
    }
    match usec.to_str().and_then(|v| v.parse::<u64>().ok()) {
        Some(us) if us > 0 => Ok(Some(Duration::from_micros(us))),
        _ => Err(NotifySetupError::InvalidWatchdogUsec {
            value: usec.to_owned(),
        }),
    }
}

/// What the statistics thread knows about the loop at one moment: the control thread's
/// heartbeat and the counters it has folded so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LoopHealth {
    /// Loop iterations the control thread has started.
    pub heartbeat: u64,
    /// The longest one iteration of the control thread may wait for a sample, ns.
    pub wait_bound_ns: u64,
    /// The daemon's mode code.
    pub mode: u32,
    /// Cycles folded (every received sample, answered or rejected).
    pub cycles: u64,
    /// Deadline misses folded.
    pub deadline_misses: u64,
    /// Samples rejected as stale, folded.
    pub stale_rejections: u64,
}

/// The verdict on one watchdog interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Health {
    /// The control thread loops and, if balancing, keeps its rate on fresh samples.
    Healthy,
    /// The control thread has not started an iteration for `silent_ns`, longer than twice
    /// its longest wait (and [`MIN_STALL_NS`]): it hangs.
    ControlStalled { silent_ns: u64 },
    /// Balancing, but no cycle was folded in the interval: samples are not reaching the
    /// statistics (the loop would have left balancing after the stale limit otherwise).
    NoCycles { interval_ns: u64 },
    /// Balancing with `misses` of `cycles` over budget, more than [`MAX_MISS_RATIO`].
    DeadlineMisses { misses: u64, cycles: u64 },
    /// Balancing with `stale` of `cycles` rejected as stale, more than [`MAX_STALE_RATIO`].
    StaleSamples { stale: u64, cycles: u64 },
}

impl Health {
    /// True for [`Health::Healthy`].
    pub fn is_healthy(&self) -> bool {
        matches!(self, Health::Healthy)
    }

    /// A one-word tag for `STATUS=` lines.
    pub fn tag(&self) -> &'static str {
        match self {
            Health::Healthy => "ok",
            Health::ControlStalled { .. } => "control-stalled",
            Health::NoCycles { .. } => "no-cycles",
            Health::DeadlineMisses { .. } => "deadline-misses",
            Health::StaleSamples { .. } => "stale-samples",
        }
    }
}

/// Judges watchdog intervals from successive [`LoopHealth`] snapshots.
///
/// Healthy means: the control thread is looping (always required), and, only while the
/// daemon is balancing, the interval had cycles, at most [`MAX_MISS_RATIO`] of them missed
/// their deadline and at most [`MAX_STALE_RATIO`] ran into a stale sample.
///
/// Outside balancing (disarmed with no driver connected, a safe stop after the plant died, a
/// latched fault) only the looping counts: the daemon commands zero current, so nothing it
/// does late can move the robot, and it must stay up to answer the driver when it comes
/// back. A restart by systemd would not bring a dead plant back; it would only lose the
/// daemon's statistics and the operator's fault state.
#[derive(Debug, Clone)]
pub struct HealthJudge {
    last_heartbeat: u64,
    last_beat_change_ns: u64,
    interval_start: LoopHealth,
    interval_start_ns: u64,
}

impl HealthJudge {
    /// A judge whose first interval starts at `now_ns` with `initial`.
    pub fn new(initial: LoopHealth, now_ns: u64) -> HealthJudge {
        HealthJudge {
            last_heartbeat: initial.heartbeat,
            last_beat_change_ns: now_ns,
            interval_start: initial,
            interval_start_ns: now_ns,
        }
    }

    /// Notes the heartbeat; call it on every tick of the statistics thread, so that the time
    /// of the last iteration is known to the tick.
    pub fn observe(&mut self, heartbeat: u64, now_ns: u64) {
        if heartbeat != self.last_heartbeat {
            self.last_heartbeat = heartbeat;
            self.last_beat_change_ns = now_ns;
        }
    }

    /// The verdict on the interval since the last call (or [`HealthJudge::new`]), which ends
    /// at `now_ns`; the next interval starts here.
    pub fn judge(&mut self, now: LoopHealth, now_ns: u64) -> Health {
        self.observe(now.heartbeat, now_ns);
        let start = std::mem::replace(&mut self.interval_start, now);
        let interval_ns = now_ns.saturating_sub(self.interval_start_ns);
        self.interval_start_ns = now_ns;

        let silent_ns = now_ns.saturating_sub(self.last_beat_change_ns);
        let stall_limit_ns = now.wait_bound_ns.saturating_mul(2).max(MIN_STALL_NS);
        if silent_ns > stall_limit_ns {
            return Health::ControlStalled { silent_ns };
        }
        if now.mode != Mode::Balancing.code() {
            return Health::Healthy;
        }
        let cycles = now.cycles.saturating_sub(start.cycles);
        if cycles == 0 {
            return Health::NoCycles { interval_ns };
        }
        let misses = now.deadline_misses.saturating_sub(start.deadline_misses);
        if misses as f64 > MAX_MISS_RATIO * cycles as f64 {
            return Health::DeadlineMisses { misses, cycles };
        }
        let stale = now.stale_rejections.saturating_sub(start.stale_rejections);
        if stale as f64 > MAX_STALE_RATIO * cycles as f64 {
            return Health::StaleSamples { stale, cycles };
        }
        Health::Healthy
    }
}

/// The `STATUS=` line: `mode=Balancing fault=None cycles=1234 e2e_p50_us=41.2
/// e2e_p99_us=97.5 misses=0 health=ok`, space-separated `key=value` pairs without spaces
/// inside values, so that scripts can split it and a person can read it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusSummary {
    /// The daemon's mode code.
    pub mode: u32,
    /// The daemon's fault code.
    pub fault: u32,
    /// Cycles so far.
    pub cycles: u64,
    /// End-to-end latency (state stamp → command published) over the run, p50, ns.
    pub e2e_p50_ns: u64,
    /// End-to-end latency over the run, p99, ns.
    pub e2e_p99_ns: u64,
    /// Deadline misses so far.
    pub deadline_misses: u64,
    /// The last watchdog verdict.
    pub health: Health,
}

impl fmt::Display for StatusSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match Mode::from_code(self.mode) {
            Ok(mode) => write!(f, "mode={mode:?}")?,
            Err(_) => write!(f, "mode={}", self.mode)?,
        }
        match FaultCode::from_code(self.fault) {
            Ok(fault) => write!(f, " fault={fault:?}")?,
            Err(_) => write!(f, " fault={}", self.fault)?,
        }
        write!(
            f,
            " cycles={} e2e_p50_us={:.1} e2e_p99_us={:.1} misses={} health={}",
            self.cycles,
            self.e2e_p50_ns as f64 / 1e3,
            self.e2e_p99_ns as f64 / 1e3,
            self.deadline_misses,
            self.health.tag()
        )
    }
}

/// The statistics thread's notification state: what was sent, what is due.
pub struct SdNotify {
    socket: NotifySocket,
    /// Half of `WATCHDOG_USEC`, ns; `None` when systemd runs no watchdog for this process.
    ping_period_ns: Option<u64>,
    judge: Option<HealthJudge>,
    judge_period_ns: u64,
    next_judge_ns: u64,
    last_health: Health,
    ready: bool,
    stopping: bool,
    next_status_ns: u64,
    watchdog_pings: u64,
    withheld_pings: u64,
    send_failures: u64,
}

impl SdNotify {
    /// The notifier for this process's environment, or `None` when `NOTIFY_SOCKET` is unset.
    pub fn from_env() -> Result<Option<SdNotify>, NotifySetupError> {
        let Some(socket) = NotifySocket::from_env()? else {
            return Ok(None);
        };
        let watchdog = watchdog_timeout_from_env()?;
        Ok(Some(SdNotify::new(socket, watchdog)))
    }

    /// A notifier on `socket`; `watchdog_timeout` is systemd's `WatchdogSec`, pinged at half
    /// of it, the rate `sd_watchdog_enabled(3)` recommends.
    pub fn new(socket: NotifySocket, watchdog_timeout: Option<Duration>) -> SdNotify {
        let ping_period_ns =
            watchdog_timeout.map(|t| u64::try_from(t.as_nanos() / 2).unwrap_or(u64::MAX).max(1));
        SdNotify {
            socket,
            ping_period_ns,
            judge: None,
            judge_period_ns: ping_period_ns.unwrap_or(UNWATCHED_JUDGE_PERIOD_NS),
            next_judge_ns: 0,
            last_health: Health::Healthy,
            ready: false,
            stopping: false,
            next_status_ns: 0,
            watchdog_pings: 0,
            withheld_pings: 0,
            send_failures: 0,
        }
    }

    /// The ping period (half the watchdog timeout), if systemd runs a watchdog.
    pub fn ping_period(&self) -> Option<Duration> {
        self.ping_period_ns.map(Duration::from_nanos)
    }

    /// Whether `READY=1` has been sent.
    pub fn is_ready(&self) -> bool {
        self.ready
    }

    /// The last watchdog verdict.
    pub fn last_health(&self) -> Health {
        self.last_health
    }

    /// `WATCHDOG=1` messages sent, and pings withheld because the interval was unhealthy.
    pub fn watchdog_counts(&self) -> (u64, u64) {
        (self.watchdog_pings, self.withheld_pings)
    }

    /// Messages the socket refused.
    pub fn send_failures(&self) -> u64 {
        self.send_failures
    }

    fn send(&mut self, message: &str) {
        if let Err(e) = self.socket.send(message) {
            if self.send_failures == 0 {
                // The first failure is printed at once (under systemd a lost READY=1 ends
                // in a start timeout, and the journal should say why); later ones are counted.
                eprintln!(
                    "balanced: sd_notify to {:?} failed: {e} (further failures are counted)",
                    self.socket.name()
                );
            }
            self.send_failures += 1;
        }
    }

    /// One tick of the statistics thread: sends `READY=1` when the loop has started, and
    /// judges the interval and pings the watchdog when due. Does nothing after
    /// [`SdNotify::stopping`].
    pub fn tick(&mut self, health: LoopHealth, now_ns: u64) {
        if self.stopping {
            return;
        }
        if !self.ready {
            if health.heartbeat == 0 {
                return;
            }
            self.send("READY=1\n");
            self.ready = true;
            self.judge = Some(HealthJudge::new(health, now_ns));
            self.next_judge_ns = now_ns.saturating_add(self.judge_period_ns);
            if self.ping_period_ns.is_some() {
                // The first interval has not been judged yet, but the loop has just proved
                // it runs: ping now so that systemd's first timeout counts from readiness.
                self.send("WATCHDOG=1\n");
                self.watchdog_pings += 1;
            }
            return;
        }
        let Some(judge) = self.judge.as_mut() else {
            return;
        };
        judge.observe(health.heartbeat, now_ns);
        if now_ns < self.next_judge_ns {
            return;
        }
        self.next_judge_ns = now_ns.saturating_add(self.judge_period_ns);
        self.last_health = judge.judge(health, now_ns);
        if self.ping_period_ns.is_some() {
            if self.last_health.is_healthy() {
                self.send("WATCHDOG=1\n");
                self.watchdog_pings += 1;
            } else {
                self.withheld_pings += 1;
            }
        }
    }

    /// Whether a `STATUS=` line is due (ready, not stopping, a second since the last).
    pub fn status_due(&self, now_ns: u64) -> bool {
        self.ready && !self.stopping && now_ns >= self.next_status_ns
    }

    /// Sends `STATUS=` with `summary`; the caller fills it only when [`SdNotify::status_due`],
    /// because the percentiles cost a histogram walk. The summary's health is replaced by the
    /// last verdict.
    pub fn send_status(&mut self, summary: StatusSummary, now_ns: u64) {
        let summary = StatusSummary {
            health: self.last_health,
            ..summary
        };
        self.send(&format!("STATUS={summary}\n"));
        self.next_status_ns = now_ns.saturating_add(STATUS_PERIOD_NS);
    }

    /// Sends `STOPPING=1` (once) and stops pinging: systemd's stop timeout, not the
    /// watchdog, bounds the shutdown.
    pub fn stopping(&mut self) {
        if !self.stopping {
            self.stopping = true;
            self.send("STOPPING=1\nSTATUS=stopping\n");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::net::UnixDatagram;

    const MS: u64 = 1_000_000;

    fn balancing(heartbeat: u64, cycles: u64, misses: u64, stale: u64) -> LoopHealth {
        LoopHealth {
            heartbeat,
            wait_bound_ns: 100 * MS,
            mode: Mode::Balancing.code(),
            cycles,
            deadline_misses: misses,
            stale_rejections: stale,
        }
    }

    fn disarmed(heartbeat: u64, cycles: u64) -> LoopHealth {
        LoopHealth {
            mode: Mode::Disarmed.code(),
            ..balancing(heartbeat, cycles, 0, 0)
        }
    }

    #[test]
    fn a_looping_balancing_loop_within_its_budget_is_healthy() {
        let mut judge = HealthJudge::new(balancing(1, 0, 0, 0), 0);
        // 100 cycles in 100 ms, none late.
        assert_eq!(
            judge.judge(balancing(101, 100, 0, 0), 100 * MS),
            Health::Healthy
        );
    }

    #[test]
    fn more_than_one_percent_of_misses_in_an_interval_is_unhealthy() {
        let mut judge = HealthJudge::new(balancing(1, 0, 0, 0), 0);
        assert_eq!(
            judge.judge(balancing(200, 200, 2, 0), 100 * MS),
            Health::Healthy,
            "exactly 1 % is still healthy"
        );
        assert_eq!(
            judge.judge(balancing(400, 400, 5, 0), 200 * MS),
            Health::DeadlineMisses {
                misses: 3,
                cycles: 200
            },
            "1.5 %, counted per interval, not over the run (5 of 400 would pass)"
        );
        assert_eq!(
            judge.judge(balancing(500, 500, 6, 0), 300 * MS),
            Health::Healthy,
            "one late cycle in 100 is noise"
        );
    }

    #[test]
    fn stale_samples_while_balancing_are_unhealthy() {
        let mut judge = HealthJudge::new(balancing(1, 0, 0, 0), 0);
        assert_eq!(
            judge.judge(balancing(100, 100, 0, 2), 100 * MS),
            Health::StaleSamples {
                stale: 2,
                cycles: 100
            }
        );
    }

    #[test]
    fn balancing_without_cycles_is_unhealthy() {
        let mut judge = HealthJudge::new(balancing(1, 50, 0, 0), 0);
        assert_eq!(
            judge.judge(balancing(30, 50, 0, 0), 100 * MS),
            Health::NoCycles {
                interval_ns: 100 * MS
            }
        );
    }

    #[test]
    fn a_daemon_waiting_for_its_driver_is_healthy_while_it_loops() {
        let mut judge = HealthJudge::new(disarmed(1, 0), 0);
        // Disarmed, no cycles, the loop waking every 100 ms on its idle timeout.
        let mut now = 0;
        for beat in 2..10 {
            now += 100 * MS;
            judge.observe(beat, now);
            assert_eq!(judge.judge(disarmed(beat, 0), now), Health::Healthy);
        }
        // Late and stale samples outside balancing do not count against the daemon.
        let late = LoopHealth {
            deadline_misses: 40,
            stale_rejections: 40,
            ..disarmed(11, 50)
        };
        assert_eq!(judge.judge(late, now + 100 * MS), Health::Healthy);
    }

    #[test]
    fn a_silent_control_thread_is_stalled_whatever_the_mode() {
        for mode in [Mode::Disarmed, Mode::Balancing, Mode::SafeStop, Mode::Fault] {
            let start = LoopHealth {
                mode: mode.code(),
                ..balancing(7, 0, 0, 0)
            };
            let mut judge = HealthJudge::new(start, 0);
            // The bound is 100 ms, so 200 ms of silence is still a long wait...
            let busy = LoopHealth {
                cycles: 100,
                ..start
            };
            assert_eq!(judge.judge(busy, 200 * MS), Health::Healthy, "{mode:?}");
            // ...and 201 ms is a hang.
            assert_eq!(
                judge.judge(busy, 201 * MS),
                Health::ControlStalled {
                    silent_ns: 201 * MS
                },
                "{mode:?}"
            );
        }
    }

    #[test]
    fn short_waits_get_the_minimum_stall_limit() {
        let start = LoopHealth {
            wait_bound_ns: MS,
            ..disarmed(1, 0)
        };
        let mut judge = HealthJudge::new(start, 0);
        assert_eq!(judge.judge(start, MIN_STALL_NS), Health::Healthy);
        assert_eq!(
            judge.judge(start, MIN_STALL_NS + 1),
            Health::ControlStalled {
                silent_ns: MIN_STALL_NS + 1
            }
        );
    }

    #[test]
    fn watchdog_usec_is_parsed_and_checked_against_the_pid() {
        let os = |s: &str| OsString::from(s);
        assert_eq!(parse_watchdog(None, None, 7).unwrap(), None);
        assert_eq!(
            parse_watchdog(Some(&os("200000")), None, 7).unwrap(),
            Some(Duration::from_millis(200))
        );
        assert_eq!(
            parse_watchdog(Some(&os("200000")), Some(&os("7")), 7).unwrap(),
            Some(Duration::from_millis(200))
        );
        assert_eq!(
            parse_watchdog(Some(&os("200000")), Some(&os("8")), 7).unwrap(),
            None,
            "a watchdog meant for another process is not ours"
        );
        for bad in ["0", "-5", "1.5", "", "lots"] {
            let e = parse_watchdog(Some(&os(bad)), None, 7).unwrap_err();
            assert!(e.to_string().contains(WATCHDOG_USEC), "{e}");
            assert!(e.to_string().contains(&format!("{bad:?}")), "{e}");
        }
    }

    #[test]
    fn unsupported_addresses_are_refused_with_the_value() {
        for bad in ["", "@", "relative/path", "vsock:2:1234"] {
            match NotifySocket::new(OsStr::new(bad)) {
                Err(e @ NotifySetupError::UnsupportedAddress { .. }) => {
                    assert!(e.to_string().contains(&format!("{bad:?}")), "{e}")
                }
                Err(other) => panic!("{bad:?}: {other}"),
                Ok(_) => panic!("{bad:?} was accepted"),
            }
        }
    }

    fn receive_all(socket: &UnixDatagram) -> Vec<String> {
        socket.set_nonblocking(true).unwrap();
        let mut out = Vec::new();
        let mut buf = [0u8; 4096];
        while let Ok(n) = socket.recv(&mut buf) {
            out.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
        out
    }

    #[test]
    fn datagrams_reach_a_path_socket() {
        let dir = std::env::temp_dir().join(format!("balanced-sdnotify-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify.sock");
        let server = UnixDatagram::bind(&path).unwrap();
        let socket = NotifySocket::new(path.as_os_str()).unwrap();
        socket.send("READY=1\n").unwrap();
        assert_eq!(receive_all(&server), ["READY=1\n"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn datagrams_reach_an_abstract_socket() {
        let name = format!("balanced-sdnotify-test-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let server = UnixDatagram::bind_addr(&addr).unwrap();
        let socket = NotifySocket::new(OsStr::new(&format!("@{name}"))).unwrap();
        socket.send("STOPPING=1\n").unwrap();
        assert_eq!(receive_all(&server), ["STOPPING=1\n"]);
    }

    #[test]
    fn the_notifier_sends_ready_pings_when_healthy_and_stops_after_stopping() {
        let name = format!("balanced-sdnotify-seq-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let server = UnixDatagram::bind_addr(&addr).unwrap();
        let socket = NotifySocket::new(OsStr::new(&format!("@{name}"))).unwrap();
        let mut notify = SdNotify::new(socket, Some(Duration::from_millis(200)));
        assert_eq!(notify.ping_period(), Some(Duration::from_millis(100)));

        // Before the control loop starts: nothing.
        notify.tick(disarmed(0, 0), 0);
        assert!(!notify.status_due(0));
        assert!(receive_all(&server).is_empty());

        // The loop started: READY=1 and a first ping.
        notify.tick(balancing(1, 0, 0, 0), MS);
        assert!(notify.is_ready());
        assert_eq!(receive_all(&server), ["READY=1\n", "WATCHDOG=1\n"]);

        // Not due before half the timeout.
        notify.tick(balancing(50, 50, 0, 0), 50 * MS);
        assert!(receive_all(&server).is_empty());

        // A healthy interval: ping.
        notify.tick(balancing(101, 100, 0, 0), 101 * MS);
        assert_eq!(receive_all(&server), ["WATCHDOG=1\n"]);

        // An interval with 10 % misses: no ping, and the status says why.
        notify.tick(balancing(201, 200, 10, 0), 201 * MS);
        assert!(receive_all(&server).is_empty());
        assert_eq!(notify.watchdog_counts(), (2, 1));
        assert!(notify.status_due(201 * MS));
        let summary = StatusSummary {
            mode: Mode::Balancing.code(),
            fault: FaultCode::None.code(),
            cycles: 200,
            e2e_p50_ns: 41_234,
            e2e_p99_ns: 97_500,
            deadline_misses: 10,
            health: Health::Healthy,
        };
        notify.send_status(summary, 201 * MS);
        assert_eq!(
            receive_all(&server),
            [
                "STATUS=mode=Balancing fault=None cycles=200 e2e_p50_us=41.2 e2e_p99_us=97.5 \
              misses=10 health=deadline-misses\n"
            ]
        );
        assert!(!notify.status_due(1_200 * MS), "at most once a second");
        assert!(notify.status_due(1_201 * MS));

        notify.stopping();
        notify.stopping();
        notify.tick(balancing(400, 400, 10, 0), 400 * MS);
        assert_eq!(receive_all(&server), ["STOPPING=1\nSTATUS=stopping\n"]);
        assert!(!notify.status_due(5_000 * MS));
        assert_eq!(notify.send_failures(), 0);
    }

    #[test]
    fn without_a_watchdog_only_ready_status_and_stopping_are_sent() {
        let name = format!("balanced-sdnotify-nowd-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let server = UnixDatagram::bind_addr(&addr).unwrap();
        let socket = NotifySocket::new(OsStr::new(&format!("@{name}"))).unwrap();
        let mut notify = SdNotify::new(socket, None);
        notify.tick(disarmed(1, 0), 0);
        for k in 1..30 {
            notify.tick(disarmed(1 + k, 0), k * 100 * MS);
        }
        assert_eq!(receive_all(&server), ["READY=1\n"]);
        assert_eq!(notify.watchdog_counts(), (0, 0));
        notify.stopping();
        assert_eq!(receive_all(&server), ["STOPPING=1\nSTATUS=stopping\n"]);
    }

    #[test]
    fn a_vanished_service_manager_is_counted_not_fatal() {
        let dir =
            std::env::temp_dir().join(format!("balanced-sdnotify-gone-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let socket = NotifySocket::new(dir.join("nobody.sock").as_os_str()).unwrap();
        let mut notify = SdNotify::new(socket, Some(Duration::from_millis(200)));
        notify.tick(disarmed(1, 0), 0);
        assert!(notify.is_ready());
        assert_eq!(notify.send_failures(), 2, "READY=1 and the first ping");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
