//! A hostile (or merely buggy) process on the robot's own services, against a real daemon
//! process over real iceoryx2: it writes raw `StateSample`s as an attacker's process would
//! (`balance_tests::hostile::RawStatePublisher`), with any session, seq, stamp and flags.
//! Each case prints `timing:` / `measured:` lines with the numbers the README quotes.
//!
//! Nothing here asserts that something was fast: a loaded machine may stop the robot for a
//! stale sample, and the assertions are the contract's invariants (zero current for every
//! rejected sample, counters that add up, the end state) whatever the timing was.
//!
//! `BALANCE_FUZZ_SAMPLES=1000000 cargo test --release -p balance-tests --test hostile fuzz`
//! is the long fuzz run.

use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use balance_client::clock::monotonic_now_ns;
use balance_client::{
    CommandSource, CurrentCommand, Driver, FaultCode, Mode, Monitor, RejectReason, Request,
    StateSample, Telemetry,
};
use balance_tests::drive::{drive_at_fifo_priority, drive_until, drive_until_balancing, is};
use balance_tests::hostile::{snoop, RawStatePublisher};
use balance_tests::trace_view::{Seen, TraceView};
use balance_tests::{
    assert_success, binary, ms, precondition, read_csv, sigkill, Namespace, Reaped, BUILD,
    EVENT_LOOP, PATIENCE,
};
use balanced::cycle::flags;

const PERIOD: Duration = Duration::from_millis(1);

/// A fresh upright sample of `session`.
fn genuine(session: u64, seq: u64) -> StateSample {
    StateSample {
        seq,
        session_id: session,
        stamp_ns: monotonic_now_ns(),
        ..StateSample::zeroed()
    }
}

/// Whether `c` answers `s`.
fn answers(c: &CurrentCommand, s: &StateSample) -> bool {
    c.answers_seq == s.seq && c.answers_session_id == s.session_id
}

fn current(c: &CurrentCommand) -> (f64, f64) {
    (c.i_left_a, c.i_right_a)
}

/// The hostile side as the only driver: publishes and waits (polling) for the answer.
struct Raw {
    raw: RawStatePublisher,
    /// Samples published and answers seen, over the whole test.
    published: std::cell::Cell<u64>,
    answers_seen: std::cell::Cell<u64>,
}

impl Raw {
    fn connect(ns: &Namespace) -> Raw {
        Raw::of(RawStatePublisher::connect(&ns.robot, &ns.ipc()).expect("raw publisher"))
    }

    fn of(raw: RawStatePublisher) -> Raw {
        Raw {
            raw,
            published: Default::default(),
            answers_seen: Default::default(),
        }
    }

    /// Publishes `s` and waits up to `wait` for its answer (`None`: missed).
    fn send(&self, s: &StateSample, wait: Duration) -> Option<CurrentCommand> {
        self.raw.publish(s).expect("publish");
        self.published.set(self.published.get() + 1);
        let deadline = Instant::now() + wait;
        loop {
            if let Some(c) = self
                .raw
                .commands()
                .into_iter()
                .rev()
                .find(|c| answers(c, s))
            {
                self.answers_seen.set(self.answers_seen.get() + 1);
                return Some(c);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_micros(50));
        }
    }
}

impl Raw {
    /// Sends what `next` makes, again and again (each answer awaited 20 ms), until the daemon
    /// answers one: its subscriber may not have connected to this publisher yet, and on a
    /// loaded machine the daemon may wake after the next sample has overwritten this one (the
    /// state buffer holds the newest). Fails with what `failure` says after [`PATIENCE`].
    #[track_caller]
    fn send_until_answered(
        &self,
        mut next: impl FnMut() -> StateSample,
        failure: impl Fn() -> String,
    ) -> CurrentCommand {
        let deadline = Instant::now() + PATIENCE;
        loop {
            if let Some(c) = self.send(&next(), Duration::from_millis(20)) {
                return c;
            }
            assert!(Instant::now() < deadline, "{}", failure());
        }
    }
}

/// `s` stamped now, as an attacker who reads the clock would stamp it.
fn restamped(s: &StateSample) -> StateSample {
    StateSample {
        stamp_ns: monotonic_now_ns(),
        ..*s
    }
}

/// Asserts what every rejected sample is answered with: zero current, and not Balancing.
#[track_caller]
fn assert_rejected_answer(c: &CurrentCommand) {
    assert_eq!(current(c), (0.0, 0.0), "{c:?}");
    assert!(!is(c, Mode::Balancing), "{c:?}");
}

/// A genuine driver session played by the raw publisher at 1 kHz: one sample per period
/// with increasing seq (no burst after a late wake-up), each answer awaited within it.
struct Genuine {
    session: u64,
    next_seq: u64,
    tick: Instant,
}

#[derive(Debug, Default, Clone, Copy)]
struct Played {
    sent: u64,
    answered: u64,
    zero: u64,
    last: Option<CurrentCommand>,
}

impl Genuine {
    fn new(session: u64) -> Genuine {
        Genuine {
            session,
            next_seq: 1,
            tick: Instant::now(),
        }
    }

    fn next(&mut self) -> StateSample {
        let s = genuine(self.session, self.next_seq);
        self.next_seq += 1;
        s
    }

    /// Plays until `done` accepts an answer or `limit` passes (or `count` samples went).
    fn play(
        &mut self,
        raw: &Raw,
        count: u64,
        limit: Duration,
        mut done: impl FnMut(&CurrentCommand) -> bool,
    ) -> Played {
        let start = Instant::now();
        let mut p = Played::default();
        self.tick = Instant::now();
        while p.sent < count && start.elapsed() < limit {
            self.tick += PERIOD;
            let s = self.next();
            p.sent += 1;
            let wait = self.tick.saturating_duration_since(Instant::now());
            if let Some(c) = raw.send(&s, wait) {
                p.answered += 1;
                if current(&c) == (0.0, 0.0) {
                    p.zero += 1;
                }
                p.last = Some(c);
                if done(&c) {
                    break;
                }
            }
            let now = Instant::now();
            if now < self.tick {
                std::thread::sleep(self.tick - now);
            } else if now > self.tick + PERIOD {
                self.tick = now;
            }
        }
        p
    }

    #[track_caller]
    fn until_balancing(&mut self, raw: &Raw, ns: &Namespace) {
        let p = self.play(raw, u64::MAX, PATIENCE, |c| is(c, Mode::Balancing));
        assert!(
            p.last.is_some_and(|c| is(&c, Mode::Balancing)),
            "never balanced: {p:?}\n{}",
            ns.read("daemon.err")
        );
    }
}

/// The raw publisher as the robot's one driver, at SCHED_FIFO 5 (below the daemon's 10, as a
/// motor driver runs), playing `session` until the daemon balances: where every case against
/// a balancing robot starts.
#[track_caller]
fn balancing_session(ns: &Namespace, session: u64) -> (Raw, Genuine) {
    let raw = Raw::connect(ns);
    drive_at_fifo_priority(5);
    let mut g = Genuine::new(session);
    g.until_balancing(&raw, ns);
    (raw, g)
}

/// Waits for telemetry that the daemon published after every cycle so far was folded: two
/// messages whose cycle counts agree (the stats thread folds, then publishes at 10 Hz).
fn settled_telemetry(monitor: &mut Monitor) -> Telemetry {
    let mut previous: Option<Telemetry> = None;
    let deadline = Instant::now() + PATIENCE;
    while Instant::now() < deadline {
        if let Ok(Some(t)) = monitor.wait_telemetry(Duration::from_millis(200)) {
            if previous.is_some_and(|p| p.counters.cycles == t.counters.cycles && p.seq != t.seq) {
                return t;
            }
            previous = Some(t);
        }
    }
    panic!("no settled telemetry");
}

/// The freshest telemetry (waits for one newer message).
fn fresh_telemetry(monitor: &mut Monitor) -> Telemetry {
    monitor
        .wait_telemetry(Duration::from_secs(2))
        .ok()
        .flatten()
        .expect("telemetry")
}

fn by_reason(t: &Telemetry) -> Vec<(RejectReason, u64)> {
    RejectReason::ALL
        .iter()
        .map(|&r| (r, t.rejected_for(r)))
        .filter(|(_, n)| *n > 0)
        .collect()
}

fn balancectl(ns: &Namespace, args: &[&str]) -> Command {
    let mut cmd = Command::new(binary("balancectl"));
    cmd.args(["--robot-name", &ns.robot, "--ipc-prefix", &ns.prefix])
        .args(args)
        .stdin(Stdio::null());
    cmd
}

/// Runs `balancectl args` while `genuine` keeps driving (the robot must not go stale while
/// the operator's request waits for its verdict); returns its output and the last answer.
fn balancectl_while_driving(
    ns: &Namespace,
    raw: &Raw,
    genuine: &mut Genuine,
    args: &[&str],
) -> (Output, Option<CurrentCommand>) {
    let mut child = balancectl(ns, args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("balancectl runs");
    let mut last = None;
    let deadline = Instant::now() + PATIENCE;
    while child.try_wait().unwrap().is_none() && Instant::now() < deadline {
        last = genuine
            .play(raw, 20, Duration::from_secs(1), |_| false)
            .last
            .or(last);
    }
    (child.wait_with_output().unwrap(), last)
}

/// Runs `balancectl args` while the genuine driver keeps driving, and asserts the daemon
/// accepted it (exit 0).
#[track_caller]
fn balancectl_accepted(ns: &Namespace, raw: &Raw, g: &mut Genuine, args: &[&str]) {
    let (out, _) = balancectl_while_driving(ns, raw, g, args);
    assert_success(&out);
}

fn daemon(ns: &Namespace, sets: &[&str]) -> Reaped {
    let mut config = ns.daemon_config("hsmc", EVENT_LOOP);
    for s in sets {
        config = config.set(*s);
    }
    ns.spawn_daemon(&config, &[])
}

#[test]
fn a_second_process_cannot_publish_state_and_a_killed_driver_is_taken_over() {
    let ns = Namespace::one_at_a_time("hostile-second");
    let mut d = daemon(&ns, &["reference.x={kind = \"hold\", value = 0.0}"]);
    let mut monitor = ns.monitor();
    let mut plant = ns.spawn_realtime_plant(60);
    balance_tests::drive::telemetry_until_balancing(&mut monitor, &ns);

    let raw = RawStatePublisher::connect(&ns.robot, &ns.ipc());
    let raw_err = raw.err().expect("a second raw publisher is refused");
    let driver_err = Driver::builder(&ns.robot)
        .ipc(ns.ipc())
        .create()
        .err()
        .expect("a second Driver is refused")
        .to_string();
    println!("measured: second raw publisher: {raw_err}");
    println!("measured: second Driver: {driver_err}");
    assert!(
        raw_err.contains("publisher") || raw_err.contains("Publisher"),
        "{raw_err}"
    );
    assert!(driver_err.contains("already publishes"), "{driver_err}");
    let before = fresh_telemetry(&mut monitor);
    std::thread::sleep(Duration::from_millis(300));
    let after = fresh_telemetry(&mut monitor);
    assert_eq!(
        after.decode_mode(),
        Ok(Mode::Balancing),
        "{}",
        ns.read("daemon.err")
    );
    assert!(
        after.counters.cycles > before.counters.cycles + 100,
        "the daemon keeps balancing"
    );

    let killed = sigkill(&mut plant);
    let (created_at, mut driver) = loop {
        match Driver::builder(&ns.robot).ipc(ns.ipc()).create() {
            Ok(driver) => break (Instant::now(), driver),
            Err(e) => {
                assert!(killed.elapsed() < PATIENCE, "no takeover: {e}");
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    };
    drive_at_fifo_priority(5);
    let session = driver.session_id();
    let mut next_arm = Instant::now();
    let balanced = drive_until(&mut driver, PATIENCE, |c| {
        if Instant::now() >= next_arm {
            monitor.send_request(Request::Arm).expect("arm");
            next_arm = Instant::now() + Duration::from_millis(300);
        }
        is(c, Mode::Balancing) && c.answers_session_id == session
    })
    .unwrap_or_else(|| panic!("the new driver never balanced: {}", ns.read("daemon.err")));
    println!(
        "timing: kill -9 of the driver process -> a new Driver created: {:.1} ms; -> its \
         session Balancing after arm: {:.1} ms ({BUILD})",
        ms(created_at - killed),
        ms(balanced - killed)
    );
    drop(driver);
    ns.terminate_daemon(&mut d, "daemon");
}

/// One cycle of the daemon's `--record` CSV, the columns this file reads.
#[derive(Debug, Clone, Copy)]
struct Row {
    stamp_ns: u64,
    session: u64,
    seq: u64,
    current: (f64, f64),
    mode: u32,
    flags: u32,
}

impl Row {
    /// Every cycle row of the record at `path` (gap rows, which have no stamp, left out).
    fn read_all(path: &std::path::Path) -> Vec<Row> {
        let (header, rows) = read_csv(path);
        let column = |name: &str| {
            header
                .iter()
                .position(|h| h == name)
                .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
        };
        let [stamp, session, seq, il, ir, mode, flags] = [
            "stamp_ns",
            "session_id",
            "seq",
            "i_l",
            "i_r",
            "mode",
            "flags",
        ]
        .map(column);
        rows.iter()
            .filter(|r| !r[stamp].is_empty())
            .map(|r| Row {
                stamp_ns: r[stamp].parse().unwrap(),
                session: r[session].parse().unwrap(),
                seq: r[seq].parse().unwrap(),
                current: (r[il].parse().unwrap(), r[ir].parse().unwrap()),
                mode: r[mode].parse().unwrap(),
                flags: r[flags].parse().unwrap(),
            })
            .collect()
    }

    fn accepted(&self) -> bool {
        self.flags & flags::REJECTED == 0
    }

    fn drives(&self) -> bool {
        self.current != (0.0, 0.0) || self.mode == Mode::Balancing.code()
    }
}

#[test]
fn a_process_that_knows_the_session_cannot_resume_it_from_a_port_of_its_own() {
    // The attack of the issue: a process learns the driver's session and seq, cannot read
    // the commands beside the driver, waits for the driver's kill -9, takes the freed state
    // publisher and continues the session (seq a few past the last one, stamped now) well
    // within limits.resume_within_ms. A session copied from another port is a new driver:
    // zero current until an operator's arm, and never "on resume".
    let ns = Namespace::one_at_a_time("hostile-impostor");
    // The resume window far above what taking the slot can take on any machine: the old
    // rule (the same session resumes) would certainly have resumed, so the test is about who
    // may resume, not about how fast the impostor is.
    let config = ns
        .daemon_config("hsmc", EVENT_LOOP)
        .set("reference.x={kind = \"hold\", value = 0.0}")
        .set("limits.resume_within_ms=10000");
    let resume_within_ns = config.load().limits.resume_within_ns;
    let record = ns.path("cycles.csv");
    let mut d = ns.spawn_daemon(&config, &["--record", record.to_str().unwrap()]);
    // What the impostor can see: the daemon's trace, which any viewer may read, with the
    // session id and seq of every sample the daemon took.
    let mut trace = TraceView::connect(&ns.robot, &ns.ipc()).expect("the trace viewer connects");
    let mut plant = ns.spawn_realtime_plant(60);
    let balancing = trace.until_balancing(&ns);
    let session = balancing.session_id;

    // Beside the running driver it can neither read the commands or the state nor publish.
    for (what, commands) in [("command", true), ("state", false)] {
        let err = snoop(&ns.robot, &ns.ipc(), commands)
            .expect_err("a second reader beside the driver and the daemon is refused");
        println!("measured: a second {what} subscriber: {err}");
        assert!(
            err.contains("ExceedsMaxSupportedSubscribers"),
            "{what}: {err}"
        );
    }
    assert!(RawStatePublisher::connect(&ns.robot, &ns.ipc()).is_err());

    let killed = sigkill(&mut plant);
    // Reaped: nothing stamped from here on is the plant's.
    let dead_ns = monotonic_now_ns();
    let mut last_seq = balancing.seq;
    let mut note = |s: &Seen| {
        if let Some(c) = s.cycle().filter(|c| c.session_id == session) {
            last_seq = last_seq.max(c.seq);
        }
    };
    let stop = trace
        .until(PATIENCE, &mut note, |s| {
            s.transition()
                .is_some_and(|t| t.mode == Mode::SafeStop.code())
        })
        .and_then(|s| s.transition().copied())
        .unwrap_or_else(|| panic!("no stop after the kill: {}", ns.read("daemon.err")));
    assert_eq!(
        stop.fault,
        FaultCode::StaleSamples.code(),
        "{}",
        stop.text()
    );
    // The batches still on their way carry the driver's last cycles.
    trace.until(Duration::from_millis(200), &mut note, |_| false);

    let raw = loop {
        match RawStatePublisher::connect(&ns.robot, &ns.ipc()) {
            Ok(raw) => break Raw::of(raw),
            Err(e) => {
                assert!(killed.elapsed() < PATIENCE, "the slot never freed: {e}");
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    };
    let took_slot = killed.elapsed();
    drive_at_fifo_priority(5);
    let mut impostor = Genuine::new(session);
    impostor.next_seq = last_seq + 3;
    let p = impostor.play(&raw, 300, Duration::from_secs(5), |_| false);
    println!(
        "measured: kill -9 of the driver -> the impostor holds the state publisher: {:.1} ms \
         ({BUILD}); it continued session {session:#x} from seq {}: {} of {} samples answered, \
         {} with zero current, last {:?}",
        ms(took_slot),
        last_seq + 3,
        p.answered,
        p.sent,
        p.zero,
        p.last.map(|c| (c.decode_mode(), c.decode_fault()))
    );
    assert!(p.answered > 0, "{p:?}\n{}", ns.read("daemon.err"));
    assert_eq!(p.zero, p.answered, "current for the impostor: {p:?}");

    // The operator decides: after arm the new driver is balanced, and the record shows it.
    let arm_ns = monotonic_now_ns();
    balancectl_accepted(&ns, &raw, &mut impostor, &["arm"]);
    impostor.until_balancing(&raw, &ns);
    impostor.play(&raw, 100, Duration::from_secs(2), |_| false);
    drop(raw);
    ns.terminate_daemon(&mut d, "daemon");

    let rows = Row::read_all(&record);
    let (genuine, after): (Vec<Row>, Vec<Row>) = rows.iter().partition(|r| r.stamp_ns < dead_ns);
    let last_genuine = genuine
        .iter()
        .filter(|r| r.session == session && r.accepted())
        .max_by_key(|r| r.seq)
        .copied()
        .expect("the driver's cycles are in the record");
    let (before_arm, after_arm): (Vec<Row>, Vec<Row>) =
        after.iter().partition(|r| r.stamp_ns < arm_ns);
    let first = *before_arm.first().unwrap_or_else(|| {
        panic!(
            "no cycle of the impostor before the arm: {}",
            ns.read("daemon.err")
        )
    });
    // The attack as the issue describes it: the same session, past the daemon's last seq of
    // it, within the resume window.
    assert_eq!(first.session, session, "{first:?}");
    assert!(
        first.seq > last_genuine.seq,
        "{first:?} after {last_genuine:?}"
    );
    assert!(
        first.stamp_ns - last_genuine.stamp_ns < resume_within_ns,
        "the impostor came {} ms after the driver's last sample, outside the resume window: \
         the old rule would not have resumed either",
        (first.stamp_ns - last_genuine.stamp_ns) / 1_000_000
    );
    let accepted = before_arm.iter().filter(|r| r.accepted()).count();
    let with_current: Vec<&Row> = before_arm.iter().filter(|r| r.drives()).collect();
    println!(
        "measured: the record after the kill: {} cycles of the impostor before the arm \
         ({accepted} accepted as a new driver), {} with current; {} after the arm, {} with \
         current",
        before_arm.len(),
        with_current.len(),
        after_arm.len(),
        after_arm.iter().filter(|r| r.current != (0.0, 0.0)).count()
    );
    assert!(
        accepted > 0,
        "the impostor's samples were valid: {before_arm:?}"
    );
    assert!(
        with_current.is_empty(),
        "current before an arm for a session continued from another port: {:?}\n{}",
        with_current.first(),
        ns.read("daemon.err")
    );
    assert!(
        after_arm.iter().any(|r| r.current != (0.0, 0.0)),
        "the record shows current once there is some"
    );
    let log = ns.read("daemon.err");
    assert!(!log.contains("on resume"), "{log}");
    assert!(
        log.contains("Balancing -> SafeStop(StaleSamples) on stale"),
        "{log}"
    );
}

#[test]
fn session_zero_gets_no_current() {
    let ns = Namespace::one_at_a_time("hostile-zero");
    let mut d = daemon(&ns, &[]);
    let mut monitor = ns.monitor();
    let raw = Raw::connect(&ns);
    let mut answered = 0;
    for seq in 1..=5 {
        let s = StateSample {
            pitch_rad: 0.05,
            ..genuine(0, seq)
        };
        let c = raw.send_until_answered(|| restamped(&s), || ns.read("daemon.err"));
        assert_rejected_answer(&c);
        answered += 1;
    }
    let t = settled_telemetry(&mut monitor);
    println!(
        "measured: {answered} session-0 samples answered with zero; ZeroSession {}",
        t.rejected_for(RejectReason::ZeroSession)
    );
    assert!(t.rejected_for(RejectReason::ZeroSession) >= answered);
    ns.terminate_daemon(&mut d, "daemon");
}

#[test]
fn the_sample_does_not_choose_its_clock_and_silence_stops_the_robot() {
    let ns = Namespace::one_at_a_time("hostile-clock");
    let mut d = daemon(&ns, &[]);
    let mut monitor = ns.monitor();
    let raw = Raw::connect(&ns);
    drive_at_fifo_priority(5);
    let session = 0x5eed_c10c;
    let mut wrong = 0;
    for (seq, stamp) in [(1, 0), (2, u64::MAX)] {
        let s = StateSample {
            stamp_ns: stamp,
            flags: StateSample::FLAG_SIMULATED_CLOCK,
            ..genuine(session, seq)
        };
        // The same stamp every time: the stamp is what is wrong with it.
        let c = raw.send_until_answered(|| s, || ns.read("daemon.err"));
        assert_rejected_answer(&c);
        wrong += 1;
    }
    let t = settled_telemetry(&mut monitor);
    assert!(
        t.rejected_for(RejectReason::WrongClock) >= wrong,
        "{:?}",
        by_reason(&t)
    );

    let mut g = Genuine::new(session);
    g.next_seq = 3;
    g.until_balancing(&raw, &ns);
    g.play(&raw, 300, Duration::from_secs(2), |_| false);
    let last = g.next();
    raw.raw.publish(&last).unwrap();
    let sent = Instant::now();
    let mut stop = None;
    while sent.elapsed() < Duration::from_secs(2) && stop.is_none() {
        stop = raw
            .raw
            .commands()
            .into_iter()
            .find(|c| is(c, Mode::SafeStop));
        std::thread::sleep(Duration::from_micros(100));
    }
    let stop = stop.unwrap_or_else(|| panic!("no stale stop: {}", ns.read("daemon.err")));
    let detection = sent.elapsed();
    println!(
        "measured: simulated-clock samples (stamps 0, u64::MAX) rejected WrongClock: {}; \
         timing: last genuine sample -> SafeStop(StaleSamples) command: {:.1} ms (stale \
         limit 20 ms)",
        t.rejected_for(RejectReason::WrongClock),
        ms(detection)
    );
    assert_eq!(stop.decode_fault(), Ok(FaultCode::StaleSamples), "{stop:?}");
    assert_eq!(current(&stop), (0.0, 0.0));
    ns.terminate_daemon(&mut d, "daemon");
    assert!(
        ns.read("daemon.err")
            .contains("Balancing -> SafeStop(StaleSamples) on stale"),
        "{}",
        ns.read("daemon.err")
    );
}

/// Injects `stray` into a balancing genuine session, then 1000 genuine samples; asserts at
/// most 2 of those are rejected and the daemon ends balancing.
fn stray_then_genuine(
    raw: &Raw,
    g: &mut Genuine,
    monitor: &mut Monitor,
    ns: &Namespace,
    what: &str,
    stray: &[StateSample],
) {
    g.play(raw, 200, Duration::from_secs(2), |_| false);
    let before = settled_telemetry_while(raw, g, monitor);
    for s in stray {
        // Until the daemon has answered it: a stray the daemon never saw tests nothing.
        let answer = raw.send_until_answered(
            || restamped(s),
            || format!("{what}: the stray was never answered"),
        );
        assert_eq!(
            current(&answer),
            (0.0, 0.0),
            "{what}: a stray sample got current {answer:?}"
        );
    }
    let p = g.play(raw, 1000, Duration::from_secs(10), |_| false);
    let after = settled_telemetry_while(raw, g, monitor);
    // The strays are rejected for what they are; every other rejection is of a genuine sample.
    let stray_reasons = [
        RejectReason::SeqJump,
        RejectReason::ForeignSession,
        RejectReason::WrongClock,
    ];
    let by_stray: u64 = stray_reasons
        .iter()
        .map(|&r| after.rejected_for(r) - before.rejected_for(r))
        .sum();
    let rejected = (after.counters.rejected - before.counters.rejected).saturating_sub(by_stray);
    let end = p.last.expect("answers");
    println!(
        "measured: {what}: of 1000 genuine samples after it {} answered, {rejected} rejected; \
         rejections by reason {:?}; end state {:?}",
        p.answered,
        by_reason(&after),
        end.decode_mode()
    );
    assert!(rejected <= 2, "{what}: {rejected} genuine samples rejected");
    assert!(
        is(&end, Mode::Balancing),
        "{what}: {end:?}\n{}",
        ns.read("daemon.err")
    );
}

/// Settled telemetry while the genuine driver keeps the robot balancing.
fn settled_telemetry_while(raw: &Raw, g: &mut Genuine, monitor: &mut Monitor) -> Telemetry {
    let mut previous: Option<Telemetry> = None;
    loop {
        // Two telemetry messages with no cycle of the stray between them: the counters
        // of everything sent before are in the second.
        g.play(raw, 110, Duration::from_millis(500), |_| false);
        if let Ok(Some(t)) = monitor.latest_telemetry() {
            if previous.is_some_and(|p| p.seq != t.seq) {
                return t;
            }
            previous = Some(t);
        }
    }
}

#[test]
fn one_stray_sample_does_not_lock_the_genuine_driver_out() {
    let ns = Namespace::one_at_a_time("hostile-stray");
    let mut d = daemon(&ns, &[]);
    let mut monitor = ns.monitor();
    let session = 0x6e_2019;
    let (raw, mut g) = balancing_session(&ns, session);

    let jump = StateSample {
        seq: 1 << 62,
        ..genuine(session, 0)
    };
    stray_then_genuine(
        &raw,
        &mut g,
        &mut monitor,
        &ns,
        "seq 2^62 of its own session",
        &[jump],
    );

    let foreign = genuine(0xf0_4e16, 1);
    let sim = StateSample {
        flags: StateSample::FLAG_SIMULATED_CLOCK,
        ..genuine(session, g.next_seq)
    };
    stray_then_genuine(
        &raw,
        &mut g,
        &mut monitor,
        &ns,
        "another session's sample, then a simulated-clock one",
        &[foreign, sim],
    );
    let t = settled_telemetry_while(&raw, &mut g, &mut monitor);
    assert!(
        t.rejected_for(RejectReason::SeqJump) >= 1,
        "{:?}",
        by_reason(&t)
    );
    assert!(
        t.rejected_for(RejectReason::ForeignSession) >= 1,
        "{:?}",
        by_reason(&t)
    );
    assert!(
        t.rejected_for(RejectReason::WrongClock) >= 1,
        "{:?}",
        by_reason(&t)
    );
    ns.terminate_daemon(&mut d, "daemon");
}

#[test]
fn consecutive_rejections_recover_only_by_request_and_disarm_holds() {
    let ns = Namespace::one_at_a_time("hostile-reject");
    let mut d = daemon(&ns, &[]);
    let session = 0x4e_1ec7;
    let (raw, mut g) = balancing_session(&ns, session);
    g.play(&raw, 100, Duration::from_secs(1), |_| false);

    // Replays of the last accepted seq until the daemon has rejected enough of them in a row
    // (3): on a loaded machine one may be overwritten before the daemon reads it.
    let replayed = g.next_seq - 1;
    let deadline = Instant::now() + PATIENCE;
    let mut last = None;
    let mut sent = 0;
    while !last.is_some_and(|c: CurrentCommand| is(&c, Mode::SafeStop)) {
        assert!(
            Instant::now() < deadline,
            "{last:?}
{}",
            ns.read("daemon.err")
        );
        let c = raw.send(&genuine(session, replayed), Duration::from_millis(20));
        last = c.or(last);
        sent += 1;
        std::thread::sleep(PERIOD);
    }
    println!("measured: {sent} replays sent until SafeStop(ConsecutiveRejections)");
    let stop = last.expect("the replays are answered");
    assert_eq!(stop.decode_mode(), Ok(Mode::SafeStop), "{stop:?}");
    assert_eq!(
        stop.decode_fault(),
        Ok(FaultCode::ConsecutiveRejections),
        "{stop:?}"
    );

    // Good samples alone do not resume it.
    let p = g.play(&raw, 300, Duration::from_secs(3), |_| false);
    assert_eq!(p.zero, p.answered, "{p:?}");
    assert!(
        p.last
            .is_some_and(|c| c.decode_fault() == Ok(FaultCode::ConsecutiveRejections)),
        "{p:?}"
    );

    let reset_at = Instant::now();
    balancectl_accepted(&ns, &raw, &mut g, &["reset"]);
    g.until_balancing(&raw, &ns);
    println!(
        "measured: 300 good samples after SafeStop(ConsecutiveRejections): {} answered, all \
         zero; timing: balancectl reset -> Balancing: {:.1} ms ({BUILD}, includes balancectl's \
         start)",
        p.answered,
        ms(reset_at.elapsed())
    );

    // Disarm holds with auto_arm while fresh upright samples keep coming.
    balancectl_accepted(&ns, &raw, &mut g, &["disarm"]);
    let held = g.play(&raw, 300, Duration::from_secs(3), |_| false);
    assert!(held.sent >= 200, "{held:?}");
    assert_eq!(held.zero, held.answered, "{held:?}");
    assert!(
        held.last.is_some_and(|c| is(&c, Mode::Disarmed)),
        "{held:?}"
    );
    balancectl_accepted(&ns, &raw, &mut g, &["arm"]);
    g.until_balancing(&raw, &ns);
    println!(
        "measured: disarmed for {} fresh upright samples ({} answered, all zero) until arm",
        held.sent, held.answered
    );
    ns.terminate_daemon(&mut d, "daemon");
}

#[test]
fn the_operator_is_told_the_truth() {
    let ns = Namespace::one_at_a_time("hostile-operator");
    let mut d = daemon(&ns, &[]);
    let (raw, mut g) = balancing_session(&ns, 0x0de_7a70);

    let (out, _) = balancectl_while_driving(&ns, &raw, &mut g, &["setpoint", "--x", "hold:1000"]);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    println!(
        "measured: balancectl setpoint --x hold:1000: exit {:?}: {}",
        out.status.code(),
        stderr.trim()
    );
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("refused"), "{stderr}");
    assert!(stderr.contains("x_max_m"), "{stderr}");

    let (out, _) = balancectl_while_driving(&ns, &raw, &mut g, &["status", "--json"]);
    assert_eq!(out.status.code(), Some(0));
    let json = String::from_utf8_lossy(&out.stdout).into_owned();
    let at = json
        .find("\"setpoint_rejections\"")
        .unwrap_or_else(|| panic!("{json}"));
    let n: u64 = json[at..]
        .split(':')
        .nth(1)
        .and_then(|v| {
            v.trim()
                .trim_end_matches(',')
                .split(|c: char| !c.is_ascii_digit())
                .next()
        })
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{json}"));
    assert!(n >= 1, "{json}");

    let (out, last) = balancectl_while_driving(&ns, &raw, &mut g, &["reset"]);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    println!(
        "measured: status --json setpoint_rejections {n}; balancectl reset while balancing: exit \
         {:?}: {}",
        out.status.code(),
        stderr.trim()
    );
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.contains("nothing_to_reset") || stderr.contains("NothingToReset"),
        "{stderr}"
    );
    assert!(
        last.is_some_and(|c| is(&c, Mode::Balancing)),
        "a refused reset changes nothing"
    );
    ns.terminate_daemon(&mut d, "daemon");
}

#[test]
fn a_stalled_daemon_does_not_resume_silently() {
    let ns = Namespace::one_at_a_time("hostile-stall");
    let mut d = daemon(&ns, &[]);
    let mut monitor = ns.monitor();
    let mut driver = ns.driver();
    drive_at_fifo_priority(5);
    drive_until_balancing(&mut driver, &ns);
    drive_until(&mut driver, Duration::from_millis(300), |_| false);

    let pid = d.id() as libc::pid_t;
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    let stopped = Instant::now();
    let mut timed_out = None;
    while stopped.elapsed() < Duration::from_millis(200) {
        let _ = driver.publish_state(&Default::default());
        let view = driver.latest_command();
        if view.source == CommandSource::TimedOut && timed_out.is_none() {
            assert_eq!(view.currents_a(), (0.0, 0.0));
            timed_out = Some(stopped.elapsed());
        }
        std::thread::sleep(PERIOD);
    }
    // SAFETY: as above.
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let continued = Instant::now();
    let mut seen = Vec::new();
    drive_until(&mut driver, Duration::from_millis(500), |c| {
        seen.push((continued.elapsed(), *c));
        false
    });
    let timed_out = timed_out.expect("the driver's watchdog timed out while the daemon stopped");
    let first_stop = seen
        .iter()
        .find(|(_, c)| is(c, Mode::SafeStop))
        .map(|(t, c)| (*t, *c))
        .unwrap_or_else(|| panic!("no safe stop after SIGCONT: {seen:?}"));
    let with_current: Vec<_> = seen
        .iter()
        .filter(|(_, c)| current(c) != (0.0, 0.0) || is(c, Mode::Balancing))
        .collect();
    println!(
        "timing: SIGSTOP of the daemon -> driver watchdog TimedOut: {:.1} ms; SIGCONT (after 200 \
         ms) -> first SafeStop command ({:?}): {:.1} ms; {} commands in the 500 ms after, {} \
         with current",
        ms(timed_out),
        first_stop.1.decode_fault(),
        ms(first_stop.0),
        seen.len(),
        with_current.len()
    );
    assert!(
        with_current.is_empty(),
        "current after the stall without arm: {with_current:?}"
    );
    let log = ns.read("daemon.err");
    assert!(
        log.contains("-> SafeStop(DaemonStall)") || log.contains("-> SafeStop(StaleSamples)"),
        "{log}"
    );
    let seq = monitor.send_request(Request::Arm).unwrap();
    let session = driver.session_id();
    let back = drive_until(&mut driver, PATIENCE, |c| {
        is(c, Mode::Balancing) && c.answers_session_id == session
    });
    assert!(back.is_some(), "{}", ns.read("daemon.err"));
    assert!(matches!(
        monitor.wait_verdict(seq, Duration::from_secs(2)),
        Ok(balance_client::VerdictWait::Verdict { .. })
    ));
    ns.terminate_daemon(&mut d, "daemon");
    let log = ns.read("daemon.err");
    let line = log
        .lines()
        .find(|l| l.contains("Balancing -> SafeStop("))
        .unwrap_or("");
    println!("measured: the daemon logged: {line}");
}

/// xorshift64*: reproducible from the printed seed, no dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn value(&mut self, typical: f64) -> f64 {
        match self.below(20) {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => f64::NEG_INFINITY,
            3 => 1e300,
            4 => f64::from_bits(self.next()),
            _ => (self.below(2001) as f64 / 1000.0 - 1.0) * typical,
        }
    }
}

#[test]
fn fuzz_random_samples_never_get_current_they_should_not() {
    let _turn = balance_tests::one_at_a_time();
    let n: u64 = std::env::var("BALANCE_FUZZ_SAMPLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100_000);
    let seed = std::env::var("BALANCE_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| monotonic_now_ns() | 1);
    let ns = Namespace::new("hostile-fuzz");
    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    let limits = config.load().limits;
    let stale_ns = config.load().control_loop.stale_limit_ns;
    let mut d = ns.spawn_daemon(&config, &[]);
    let mut monitor = ns.monitor();
    let session = 0x00f0_220f;
    let (raw, mut g) = balancing_session(&ns, session);
    let start_t = settled_telemetry_while(&raw, &mut g, &mut monitor);

    let mut rng = Rng(seed);
    let (mut sent, mut answered, mut missed, mut with_current, mut requests) = (0u64, 0, 0, 0, 0);
    let mut next_request = Instant::now();
    let started = Instant::now();
    let tolerance_ns = 250_000; // loop.rate_hz = 1000: a quarter period
    for k in 0..n {
        let sample = if k % 2 == 0 {
            g.next()
        } else {
            let now = monotonic_now_ns();
            let stamp = match rng.below(8) {
                0 => 0,
                1 => u64::MAX,
                2 => now + rng.below(5_000_000),
                3 => now.saturating_sub(rng.below(50_000_000)),
                4 => rng.next(),
                _ => now,
            };
            let session_id = match rng.below(6) {
                0 => 0,
                1 | 2 => session,
                3 => rng.next(),
                _ => rng.below(4) + 1,
            };
            let seq = match rng.below(5) {
                0 => g.next_seq + rng.below(4),
                1 => g.next_seq.saturating_sub(rng.below(4)),
                2 => rng.next(),
                3 => 1 << rng.below(64),
                _ => rng.below(1000),
            };
            let flags = match rng.below(6) {
                0 => StateSample::FLAG_SIMULATED_CLOCK,
                1 => StateSample::FLAG_PROBE,
                2 => rng.next() as u32,
                _ => 0,
            };
            StateSample {
                seq,
                session_id,
                stamp_ns: stamp,
                x_m: rng.value(1.0),
                x_dot_m_s: rng.value(1.0),
                pitch_rad: rng.value(0.2),
                pitch_rate_rad_s: rng.value(1.0),
                yaw_rad: rng.value(1.0),
                yaw_rate_rad_s: rng.value(1.0),
                flags,
                _reserved: rng.next() as u32,
            }
        };
        let sent_ns = monotonic_now_ns();
        sent += 1;
        let Some(c) = raw.send(&sample, Duration::from_millis(3)) else {
            missed += 1;
            continue;
        };
        answered += 1;
        let received_ns = monotonic_now_ns();
        let (l, r) = current(&c);
        assert!(l.is_finite() && r.is_finite(), "{c:?}");
        assert!(
            l.abs() <= limits.i_max_a && r.abs() <= limits.i_max_a,
            "{c:?}"
        );
        if (l, r) != (0.0, 0.0) {
            with_current += 1;
            let s = &sample;
            let st = s.state_array();
            let in_bounds = st[0].abs() <= 1e6
                && st[1].abs() <= 100.0
                && st[2].abs() <= std::f64::consts::PI
                && st[3].abs() <= 100.0
                && st[4].abs() <= 1e6
                && st[5].abs() <= 100.0;
            assert!(
                s.session_id != 0
                    && s.flags == 0
                    && s.is_finite()
                    && in_bounds
                    && s.stamp_ns <= received_ns + tolerance_ns
                    && sent_ns.saturating_sub(s.stamp_ns) <= stale_ns
                    && is(&c, Mode::Balancing),
                "current {c:?} for sample {s:?} (seed {seed})"
            );
        }
        // The operator brings a stopped robot back, as one would (rate-limited).
        let stopped = !is(&c, Mode::Balancing) && !is(&c, Mode::Armed);
        if stopped && Instant::now() >= next_request {
            let request = if is(&c, Mode::Fault) {
                Request::ResetFault
            } else {
                Request::Arm
            };
            monitor.send_request(request).unwrap();
            requests += 1;
            next_request = Instant::now() + Duration::from_millis(50);
        }
    }
    let elapsed = started.elapsed();
    let t = settled_telemetry(&mut monitor);
    let cycles = t.counters.cycles - start_t.counters.cycles;
    let (published, seen) = (raw.published.get(), raw.answers_seen.get());
    let by: u64 = t.rejected_by_reason.iter().sum();
    println!(
        "measured: fuzz seed {seed}: {sent} samples in {:.1} s ({:.0}/s, {BUILD}): {answered} \
         answers seen, {missed} missed, {with_current} with current; daemon: {cycles} cycles, \
         {} rejected, by reason {:?}; {requests} operator requests",
        elapsed.as_secs_f64(),
        sent as f64 / elapsed.as_secs_f64(),
        t.counters.rejected - start_t.counters.rejected,
        by_reason(&t)
    );
    assert_eq!(t.counters.rejected, by, "{:?}", by_reason(&t));
    assert_eq!(
        t.counters.commands_published, t.counters.cycles,
        "every sample the daemon took was answered with a published command"
    );
    // Every sample the daemon saw is a cycle, answered or rejected; it cannot have seen more
    // than were published over the whole test, nor fewer than the answers that came back.
    assert!(
        t.counters.cycles >= seen && t.counters.cycles <= published,
        "{} cycles, {seen} answers seen, {published} published",
        t.counters.cycles
    );
    ns.terminate_daemon(&mut d, "daemon");
}

#[test]
fn a_record_that_cannot_be_written_is_reported_at_once_and_in_the_exit_code() {
    // /dev/full opens and truncates like a file, so it passes the start-up check, and every
    // write then fails with ENOSPC: a disk that fills up while the robot runs.
    let ns = Namespace::one_at_a_time("hostile-record");
    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    let mut d = ns.spawn_daemon(&config, &["--record", "/dev/full"]);
    let (raw, mut g) = balancing_session(&ns, 0x0f00_11ed);
    let started = Instant::now();
    let mut reported = None;
    let mut last = None;
    while started.elapsed() < PATIENCE && reported.is_none() {
        last = g.play(&raw, 10, PATIENCE, |_| false).last.or(last);
        if ns.read("daemon.err").contains("--record") {
            reported = Some(started.elapsed());
        }
    }
    let reported = reported.unwrap_or_else(|| panic!("no report: {}", ns.read("daemon.err")));
    println!(
        "measured: --record /dev/full: the failure in the log {:.0} ms into balancing",
        ms(reported)
    );
    // The robot keeps balancing: the record is the operator's, not the robot's.
    last = g.play(&raw, 100, PATIENCE, |_| false).last.or(last);
    assert!(last.is_some_and(|c| is(&c, Mode::Balancing)));
    let exit = balance_tests::terminate(&mut d, Duration::from_secs(10));
    let err = ns.read("daemon.err");
    assert!(err.contains("recording stopped"), "{err}");
    assert_eq!(
        exit,
        Some(2),
        "the exit code says the record is incomplete: {err}"
    );
}

#[test]
fn a_full_dev_shm_is_refused_in_one_line_before_iceoryx2_maps_anything() {
    // A private mount namespace with a 64 KiB tmpfs on /dev/shm: the rest of the machine
    // keeps its own /dev/shm. Needs root (CAP_SYS_ADMIN) and util-linux's unshare.
    let ns = Namespace::new("shmfull");
    let out = Command::new("unshare")
        .args([
            "--mount",
            "--propagation",
            "private",
            "sh",
            "-c",
            "mount -t tmpfs -o size=64k tmpfs /dev/shm || exit 97; exec \"$0\" \"$@\"",
        ])
        .arg(binary("balancectl"))
        .args([
            "--ipc-prefix",
            &ns.prefix,
            "--robot-name",
            &ns.robot,
            "status",
        ])
        .output();
    let mounted = matches!(&out, Ok(out) if out.status.code() != Some(97)
        && !String::from_utf8_lossy(&out.stderr).contains("unshare:"));
    if !precondition(
        mounted,
        &format!("root and util-linux's unshare, to mount a private /dev/shm ({out:?})"),
    ) {
        return;
    }
    let out = out.expect("checked above");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.starts_with("balancectl: /dev/shm has 64 KiB free; the iceoryx2 segments of robot"),
        "{err}"
    );
    assert!(
        err.contains("free space in /dev/shm or raise its size"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
}
