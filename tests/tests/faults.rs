//! Process faults, with real processes killed for real: the plant falls silent, the daemon or
//! the plant dies by SIGKILL and comes back, a second daemon tries to take the robot, and a
//! SIGTERM must still leave complete logs.
//!
//! Every test prints its measured detection and recovery times on lines that start with
//! `timing:` (run with `--nocapture` to see them); the assertions on times are only generous
//! upper bounds, because this machine is shared and a test must not fail on a slow moment.
//! The tests take turns (one lock): they run several real-time processes each, the machine
//! has two cores, and a time measured while another test's processes compete is noise, not
//! a property of the daemon.

use std::time::{Duration, Instant};

use balance_client::clock::monotonic_now_ns;
use balance_client::{
    CommandSource, CurrentCommand, Driver, FaultCode, Mode, Monitor, Request, StateReading,
};
use balance_control::Trajectory;
use balance_tests::drive::{
    drive_for, drive_until, drive_until_balancing, is, listen_until, sigterm_to_safe_stop,
    telemetry_until, telemetry_until_balancing,
};
use balance_tests::trace_view::{Seen, TraceView};
use balance_tests::{
    ms, read_csv, sigkill, terminate, Namespace, Reaped, BUILD, EVENT_LOOP, PATIENCE, RUN_LOGS,
};

/// Starts the realtime plant (paper-nominal, 60 s), its output in `<name>.out` / `.err`.
fn spawn_plant(ns: &Namespace, name: &str) -> Reaped {
    ns.spawn_plant_for_a_minute("paper-nominal.toml", name, &[])
}

/// Sends `arm` while `driver` keeps publishing upright samples, until a command answering
/// the driver's session is Balancing; returns how long that took. A request sent before the
/// daemon's setpoint subscriber has connected to this publisher is lost (iceoryx2 history
/// 0), so it is resent every 300 ms until the daemon balances (an `arm` while balancing is
/// accepted and changes nothing).
fn arm_while_driving(driver: &mut Driver, operator: &mut Monitor) -> Option<Duration> {
    let start = Instant::now();
    let session = driver.session_id();
    let mut next_request = Instant::now();
    drive_until(driver, PATIENCE, |c| {
        if Instant::now() >= next_request {
            operator.send_request(Request::Arm).expect("send arm");
            next_request = Instant::now() + Duration::from_millis(300);
        }
        is(c, Mode::Balancing) && c.answers_session_id == session
    })
    .map(|t| t - start)
}

/// Asserts what a new driver session after a stop must get until an operator arms: answers
/// to its own samples, each with zero current and none of them Balancing. Returns how many.
#[track_caller]
fn assert_answered_but_not_balanced(
    seen: &[CurrentCommand],
    session: u64,
    ns: &Namespace,
) -> usize {
    let answered: Vec<_> = seen
        .iter()
        .filter(|c| c.answers_session_id == session)
        .collect();
    assert_none_moved(
        &answered,
        |c| is(c, Mode::Balancing) || (c.i_left_a, c.i_right_a) != (0.0, 0.0),
        "answers",
        ns,
    )
}

/// The check of `assert_answered_but_not_balanced` and `assert_cycles_not_balanced` on
/// what a new session got (`what` names them in the failure): at least one, and none that
/// `moves` the robot. Returns how many.
#[track_caller]
fn assert_none_moved<T: std::fmt::Debug>(
    answered: &[T],
    moves: impl Fn(&T) -> bool,
    what: &str,
    ns: &Namespace,
) -> usize {
    assert!(
        !answered.is_empty(),
        "the new session is answered: {}",
        ns.read("daemon.err")
    );
    let moving: Vec<_> = answered.iter().filter(|c| moves(c)).collect();
    assert!(
        moving.is_empty(),
        "a new session after a stop waits for an arm request, but {} of {} {what} balanced, \
         first {:?}\n{}",
        moving.len(),
        answered.len(),
        moving.first(),
        ns.read("daemon.err")
    );
    answered.len()
}

#[test]
fn silent_samples_safe_stop_and_a_new_driver_session_is_balanced_only_after_arm() {
    let ns = Namespace::one_at_a_time("fault-stale");
    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    assert!(config.load().auto_arm);
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let mut operator = ns.monitor();
    let mut first = ns.driver();
    drive_until_balancing(&mut first, &ns);
    drive_for(&mut first, Duration::from_millis(300));

    // The plant dies or the cable is pulled: no more samples.
    first
        .publish_state(&StateReading::default())
        .expect("publish state");
    let last_sample = Instant::now();
    let stop = listen_until(&mut first, Duration::from_secs(2), |c| {
        is(c, Mode::SafeStop)
    });
    let (stopped, command) = stop.unwrap_or_else(|| {
        panic!(
            "no safe stop after the samples stopped: {}",
            ns.read("daemon.err")
        )
    });
    let detection = stopped - last_sample;
    println!(
        "timing: samples stop -> zero-current SafeStop (StaleSamples) command at the driver: \
         {:.1} ms (stale limit loop.stale_limit_ms = 20 ms)",
        ms(detection)
    );
    assert_eq!(command.decode_fault(), Ok(FaultCode::StaleSamples));
    assert_eq!((command.i_left_a, command.i_right_a), (0.0, 0.0));
    assert!(
        detection < Duration::from_millis(500),
        "{:.1} ms",
        ms(detection)
    );
    // The state service admits one publisher: the restarted driver needs the slot.
    drop(first);

    // A new driver process: a new session, answered, but never re-armed by itself, even
    // with auto_arm (it acts only at start and after reset).
    let mut second = ns.driver();
    let session = second.session_id();
    let seen = drive_for(&mut second, Duration::from_millis(500));
    let answered = assert_answered_but_not_balanced(&seen, session, &ns);
    let last = seen.last().expect("commands");
    assert_eq!(last.decode_mode(), Ok(Mode::SafeStop), "{last:?}");
    assert_eq!(last.decode_fault(), Ok(FaultCode::StaleSamples), "{last:?}");
    println!("new session: {answered} answers in 500 ms, all zero current in SafeStop");

    let armed = arm_while_driving(&mut second, &mut operator).unwrap_or_else(|| {
        panic!(
            "the new session was not balanced after arm: {}",
            ns.read("daemon.err")
        )
    });
    println!(
        "timing: arm request (new driver session) -> Balancing: {:.1} ms",
        ms(armed)
    );
    let view = second.latest_command();
    assert_eq!(view.source, CommandSource::Fresh, "{view:?}");
    ns.terminate_daemon(&mut daemon, "daemon");
}

#[test]
fn without_auto_arm_the_daemon_waits_disarmed_and_a_new_session_waits_for_an_arm_request() {
    let ns = Namespace::one_at_a_time("fault-arm");
    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    assert!(config.load().auto_arm);
    let config = config.set("auto_arm=false");
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let mut operator = ns.monitor();
    let mut first = ns.driver();

    let seen = drive_for(&mut first, Duration::from_millis(500));
    assert!(!seen.is_empty(), "no answer: {}", ns.read("daemon.err"));
    let armed: Vec<_> = seen.iter().filter(|c| !is(c, Mode::Disarmed)).collect();
    assert!(
        armed.is_empty(),
        "disarmed until armed, but {} of {} commands were not, first {:?}",
        armed.len(),
        seen.len(),
        armed.first()
    );
    let armed = arm_while_driving(&mut first, &mut operator)
        .unwrap_or_else(|| panic!("the arm request did not arm: {}", ns.read("daemon.err")));
    println!("timing: arm request -> Balancing: {:.1} ms", ms(armed));

    first
        .publish_state(&StateReading::default())
        .expect("publish state");
    let stop = listen_until(&mut first, Duration::from_secs(2), |c| {
        is(c, Mode::SafeStop)
    })
    .expect("a safe stop after the samples stopped");
    assert_eq!(stop.1.decode_fault(), Ok(FaultCode::StaleSamples));
    drop(first);

    // The new session is answered, in the safe stop, until an arm request.
    let mut second = ns.driver();
    let seen = drive_for(&mut second, Duration::from_millis(700));
    assert_answered_but_not_balanced(&seen, second.session_id(), &ns);
    let rearmed = arm_while_driving(&mut second, &mut operator)
        .unwrap_or_else(|| panic!("the second arm did not arm: {}", ns.read("daemon.err")));
    println!(
        "timing: arm request after a new session -> Balancing: {:.1} ms",
        ms(rearmed)
    );
    ns.terminate_daemon(&mut daemon, "daemon");
}

#[test]
fn a_killed_daemon_times_out_at_the_driver_and_a_restarted_one_takes_over() {
    let ns = Namespace::one_at_a_time("fault-killd");
    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    let mut daemon = ns.spawn_daemon(&config, &[]);
    // The default 20 ms command timeout: the watchdog a real driver runs.
    let mut driver = ns.driver();
    assert_eq!(driver.command_timeout_ns(), 20_000_000);
    drive_until_balancing(&mut driver, &ns);
    drive_for(&mut driver, Duration::from_millis(300));
    assert!(driver.latest_command().is_fresh());

    let killed = sigkill(&mut daemon);
    // Keep running the driver loop: publish, apply what the watchdog allows.
    let deadline = Instant::now() + Duration::from_secs(2);
    let mut timed_out = None;
    while Instant::now() < deadline {
        let _ = driver.publish_state(&StateReading::default());
        let view = driver.latest_command();
        if view.source == CommandSource::TimedOut {
            timed_out = Some((Instant::now(), view));
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let (at, view) = timed_out.expect("the driver's watchdog times out");
    println!(
        "timing: daemon SIGKILL -> driver watchdog zero current (TimedOut): {:.1} ms \
         (command timeout 20 ms)",
        ms(at - killed)
    );
    assert_eq!(view.currents_a(), (0.0, 0.0));
    assert!(at - killed < Duration::from_millis(500));

    // Restart on the same namespace: the dead daemon's node is reaped when the new one is
    // created, so its one command publisher slot is free again.
    // The binary was resolved (and built, once per test process) by the first spawn, so
    // the clock measures the daemon's start alone.
    let restarted = Instant::now();
    let mut daemon = ns.spawn_named_daemon(&config, &[], "daemon2");
    let mut first_answer = None;
    let session = driver.session_id();
    let balancing = drive_until(&mut driver, PATIENCE, |c| {
        // The new daemon's first answer to this driver's samples (its zero commands
        // before the first sample answer nothing).
        if c.answers_session_id == session {
            first_answer.get_or_insert_with(Instant::now);
        }
        is(c, Mode::Balancing)
    });
    let balancing = balancing.unwrap_or_else(|| {
        panic!(
            "the restarted daemon did not take over: {}",
            ns.read("daemon2.err")
        )
    });
    let first_answer = first_answer.unwrap_or(balancing);
    println!(
        "timing: daemon restart (spawn, {BUILD}) -> first command at the driver: {:.1} ms, \
         -> Balancing (auto_arm): {:.1} ms",
        ms(first_answer - restarted),
        ms(balancing - restarted)
    );
    drive_for(&mut driver, Duration::from_millis(200));
    let view = driver.latest_command();
    assert_eq!(view.source, CommandSource::Fresh, "{view:?}");
    assert!(is(&view.command, Mode::Balancing), "{view:?}");
    assert!(balancing - restarted < PATIENCE);
    ns.terminate_daemon(&mut daemon, "daemon2");
}

/// Asserts what the trace shows of a new driver session after a stop until an operator arms:
/// cycles answering its samples, each with zero current and none Balancing. Returns how many.
#[track_caller]
fn assert_cycles_not_balanced(seen: &[Seen], session: u64, ns: &Namespace) -> usize {
    let answered: Vec<_> = seen
        .iter()
        .filter_map(Seen::cycle)
        .filter(|c| c.session_id == session)
        .collect();
    assert_none_moved(
        &answered,
        |c| c.mode == Mode::Balancing.code() || (c.i_l_a, c.i_r_a) != (0.0, 0.0),
        "cycles",
        ns,
    )
}

#[test]
fn a_killed_plant_safe_stops_the_daemon_and_a_restarted_plant_is_balanced_after_arm() {
    let ns = Namespace::one_at_a_time("fault-killp");
    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    // Hold x = 0 instead of the shipped 1 m step: a robot driving off leans by more than the
    // arm angle, and a load spike on this shared machine that outlasts the stale limit
    // would then safe-stop it for good before the kill this test is about. Upright, it
    // can be armed again.
    let step = Trajectory::Step {
        initial: 0.0,
        final_value: 1.0,
        at_s: 0.0,
    };
    assert_eq!(config.load().reference.x, step);
    let config = config.set("reference.x={kind = \"hold\", value = 0.0}");
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let mut telemetry = ns.monitor();
    // Watches every cycle the daemon runs for the plant, on the daemon's clock, through the
    // trace, as a viewer does: the command service admits one subscriber, the plant's.
    let mut trace = TraceView::connect(&ns.robot, &ns.ipc()).expect("the trace viewer connects");

    let mut plant = spawn_plant(&ns, "plant");
    telemetry_until_balancing(&mut telemetry, &ns);
    std::thread::sleep(Duration::from_millis(500));
    // The plant ends its run when the robot falls; it must be up to be killed.
    assert_eq!(
        plant.try_wait().unwrap(),
        None,
        "the plant ended before the kill: {}\ndaemon: {}",
        ns.read("plant.out"),
        ns.read("daemon.err")
    );
    let balancing = trace.until_balancing(&ns);
    let first_session = balancing.session_id;

    let killed_ns = monotonic_now_ns();
    let killed = sigkill(&mut plant);
    let stopped_in_trace = trace.until(
        Duration::from_secs(2),
        |_| {},
        |s| {
            s.transition()
                .is_some_and(|t| t.mode == Mode::SafeStop.code())
        },
    );
    let stopped = telemetry_until(&mut telemetry, Duration::from_secs(5), |t| {
        t.decode_mode() == Ok(Mode::SafeStop)
    });
    let (seen_at, t) = stopped.unwrap_or_else(|| {
        panic!(
            "telemetry never showed a safe stop: {}",
            ns.read("daemon.err")
        )
    });
    assert_eq!(t.decode_fault(), Ok(FaultCode::StaleSamples));
    let stop = stopped_in_trace
        .and_then(|s| s.transition().copied())
        .expect("a safe stop in the trace after the plant died");
    assert_eq!(
        stop.fault,
        FaultCode::StaleSamples.code(),
        "{}",
        stop.text()
    );
    println!(
        "timing: plant SIGKILL -> SafeStop(StaleSamples) on the daemon's clock: {:.1} ms; -> \
         SafeStop in telemetry: {:.1} ms (10 Hz telemetry)",
        stop.at_ns.saturating_sub(killed_ns) as f64 / 1e6,
        ms(seen_at - killed)
    );
    assert!(stop.at_ns.saturating_sub(killed_ns) < 500_000_000);

    // The restarted plant is a new session: answered with zero current, still in the safe
    // stop, until the operator arms.
    let restarted_ns = monotonic_now_ns();
    let mut plant = spawn_plant(&ns, "plant2");
    let mut waiting = Vec::new();
    let first_answer = trace
        .until(
            PATIENCE,
            |s| waiting.push(*s),
            |s| {
                s.cycle()
                    .is_some_and(|c| c.session_id != first_session && c.session_id != 0)
            },
        )
        .and_then(|s| s.cycle().copied())
        .unwrap_or_else(|| {
            panic!(
                "the restarted plant was never answered: {}\nplant: {}",
                ns.read("daemon.err"),
                ns.read("plant2.err")
            )
        });
    let session = first_answer.session_id;
    let hold_until = Instant::now() + Duration::from_millis(300);
    while Instant::now() < hold_until {
        waiting.extend(trace.drain());
        std::thread::sleep(Duration::from_millis(5));
    }
    let answers = assert_cycles_not_balanced(&waiting, session, &ns);
    println!(
        "timing: plant restart (spawn, {BUILD}) -> first answer to its new session: {:.1} ms; \
         {answers} answers in the next 300 ms, none balancing",
        first_answer.woke_ns.saturating_sub(restarted_ns) as f64 / 1e6
    );
    assert_eq!(
        plant.try_wait().unwrap(),
        None,
        "the restarted plant ended: {}",
        ns.read("plant2.out")
    );

    let arm_sent_ns = monotonic_now_ns();
    let seq = telemetry.send_request(Request::Arm).expect("send arm");
    let verdict = telemetry
        .wait_verdict(seq, PATIENCE)
        .expect("wait for the verdict");
    assert!(
        matches!(verdict, balance_client::VerdictWait::Verdict { entry, .. }
            if entry.decode_verdict().is_ok_and(|v| v.is_accepted())),
        "{verdict:?}\n{}",
        ns.read("daemon.err")
    );
    let back = trace
        .until(
            PATIENCE,
            |_| {},
            |s| {
                s.cycle()
                    .is_some_and(|c| c.mode == Mode::Balancing.code() && c.session_id == session)
            },
        )
        .and_then(|s| s.cycle().copied())
        .unwrap_or_else(|| {
            panic!(
                "the restarted plant was not balanced after arm: {}\nplant: {}",
                ns.read("daemon.err"),
                ns.read("plant2.err")
            )
        });
    println!(
        "timing: arm request -> the restarted plant's session Balancing: {:.1} ms",
        back.woke_ns.saturating_sub(arm_sent_ns) as f64 / 1e6
    );
    // Still up and balanced a moment later: it did not just arm and fall.
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(
        plant.try_wait().unwrap(),
        None,
        "the restarted plant ended: {}",
        ns.read("plant2.out")
    );
    let cycles_then = telemetry
        .latest_telemetry()
        .unwrap()
        .map_or(0, |t| t.counters.cycles);
    let still = telemetry_until(&mut telemetry, Duration::from_secs(2), |t| {
        t.decode_mode() == Ok(Mode::Balancing) && t.counters.cycles > cycles_then
    });
    assert!(still.is_some(), "{}", ns.read("daemon.err"));
    sigkill(&mut plant);
    ns.terminate_daemon(&mut daemon, "daemon");
}

#[test]
fn a_second_daemon_for_the_same_robot_refuses_to_start_and_the_first_keeps_running() {
    let ns = Namespace::one_at_a_time("fault-second");
    let config = ns.daemon_config("hsmc", EVENT_LOOP);
    let mut first = ns.spawn_daemon(&config, &[]);
    let mut driver = ns.driver();
    drive_until_balancing(&mut driver, &ns);

    let seq_before = driver.latest_command().received.map_or(0, |c| c.seq);
    let started = Instant::now();
    let mut second = ns.spawn_named_daemon(&config, &[], "second");
    // Keep the first one busy while the second tries.
    let mut exit = None;
    while started.elapsed() < PATIENCE {
        drive_for(&mut driver, Duration::from_millis(20));
        if let Some(status) = second.try_wait().unwrap() {
            exit = Some(status);
            break;
        }
    }
    let refused_after = started.elapsed();
    let Some(exit) = exit else {
        let _ = second.kill();
        let _ = second.wait();
        panic!("the second daemon did not exit: {}", ns.read("second.err"));
    };
    let stderr = ns.read("second.err");
    println!(
        "timing: second daemon refused after {:.1} ms; its error: {}",
        ms(refused_after),
        stderr
            .lines()
            .find(|l| l.contains("another"))
            .unwrap_or("(none)")
    );
    assert!(!exit.success(), "{stderr}");
    assert!(stderr.contains("another balanced daemon"), "{stderr}");
    assert!(stderr.contains(&ns.robot), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");

    // The first daemon is untouched: still running, still answering this driver, and every
    // command continues its sequence (the second one's would start again at 1).
    assert_eq!(first.try_wait().unwrap(), None, "{}", ns.read("daemon.err"));
    let seen = drive_for(&mut driver, Duration::from_millis(300));
    assert!(seen.len() >= 50, "{} commands in 300 ms", seen.len());
    assert!(
        seen.iter().all(|c| c.seq > seq_before),
        "a command from another publisher: {:?}",
        seen.iter().find(|c| c.seq <= seq_before)
    );
    let balancing = seen.iter().filter(|c| is(c, Mode::Balancing)).count();
    println!(
        "first daemon after the refusal: {balancing} of {} commands balancing",
        seen.len()
    );
    let view = driver.latest_command();
    assert!(view.is_fresh(), "{view:?}");
    assert!(is(&view.command, Mode::Balancing), "{view:?}");
    ns.terminate_daemon(&mut first, "daemon");
}

#[test]
fn sigterm_sends_a_zero_current_safe_stop_and_leaves_complete_logs() {
    let ns = Namespace::one_at_a_time("fault-term");
    let config = ns.daemon_config("ahsmc", EVENT_LOOP);
    let (mut daemon, [record, hlog, report]) = ns.spawn_daemon_writing(&config, RUN_LOGS);
    let mut driver = ns.driver();
    drive_until_balancing(&mut driver, &ns);
    drive_for(&mut driver, Duration::from_millis(500));

    let (signalled, stopped) = sigterm_to_safe_stop(&daemon, &mut driver);
    let exit = terminate(&mut daemon, Duration::from_secs(10));
    let exited = Instant::now();
    println!(
        "timing: SIGTERM -> zero-current SafeStop command: {:.1} ms; -> exit (logs written): \
         {:.1} ms",
        ms(stopped - signalled),
        ms(exited - signalled)
    );
    assert_eq!(exit, Some(0), "{}", ns.read("daemon.err"));

    // The record: the documented header, then one complete row per cycle.
    let (header, rows) = read_csv(&record);
    assert_eq!(header.join(","), balanced::stats::RECORD_HEADER);
    assert!(rows.len() >= 100, "{} rows", rows.len());
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row.len(), header.len(), "row {k} is cut: {row:?}");
    }
    let e2e_col = header.iter().position(|h| h == "end_to_end_ns").unwrap();
    let timed_rows = rows.iter().filter(|r| !r[e2e_col].is_empty()).count() as u64;

    // The interval log: parses with hdrhistogram's reader, every stage in every interval, and
    // the end-to-end intervals together hold exactly the cycles the CSV timed.
    let text = std::fs::read(&hlog).unwrap();
    let intervals = read_intervals(&hlog, &text);
    assert!(!intervals.is_empty(), "no interval in {}", hlog.display());
    let mut e2e_samples = 0;
    let mut e2e_max = 0;
    for interval in &intervals {
        let tags: Vec<&str> = interval.iter().map(|(tag, _)| tag.as_str()).collect();
        assert_eq!(tags, STAGE_TAGS, "an interval without every stage");
        let (_, e2e) = &interval[3];
        e2e_samples += e2e.len();
        e2e_max = e2e_max.max(e2e.max());
    }
    assert_eq!(e2e_samples, timed_rows);
    assert!(e2e_max > 0);

    // The JSON exit report says the same as the record and the log.
    let report = balanced::stats::ExitReport::read_json(&report)
        .unwrap_or_else(|e| panic!("{}: {e}", report.display()));
    assert_eq!(report.counters.cycles, rows.len() as u64);
    let e2e = report.stage(balanced::stats::Stage::EndToEnd);
    assert_eq!(e2e.samples, timed_rows);
    assert_eq!(e2e.max, e2e_max);
    assert!(report.errors.is_empty(), "{:?}", report.errors);
}

/// The tags of `balanced --hlog`, in the order the daemon writes each interval: the stages'
/// one names.
const STAGE_TAGS: [&str; balance_client::Stage::COUNT] = balance_client::Stage::NAMES;

/// The intervals of a `--hlog` file: each a run of consecutive entries with one start time,
/// as (tag, histogram) in file order. Everything up to the last newline must parse; a last
/// line without one (a write that a SIGKILL cut) is left out.
fn read_intervals(
    path: &std::path::Path,
    text: &[u8],
) -> Vec<Vec<(String, hdrhistogram::Histogram<u64>)>> {
    use base64::Engine as _;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    let whole_lines = &text[..text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1)];
    let mut intervals: Vec<(Duration, Vec<_>)> = Vec::new();
    for entry in IntervalLogIterator::new(whole_lines) {
        let LogEntry::Interval(h) = entry.unwrap_or_else(|e| panic!("{}: {e:?}", path.display()))
        else {
            continue;
        };
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(h.encoded_histogram())
            .expect("base64 histogram");
        let histogram: hdrhistogram::Histogram<u64> =
            hdrhistogram::serialization::Deserializer::new()
                .deserialize(&mut &bytes[..])
                .expect("a V2 histogram");
        let tag = h.tag().map(|t| t.as_str().to_owned()).unwrap_or_default();
        match intervals.last_mut() {
            Some((start, entries)) if *start == h.start_timestamp() => {
                entries.push((tag, histogram))
            }
            _ => intervals.push((h.start_timestamp(), vec![(tag, histogram)])),
        }
    }
    intervals.into_iter().map(|(_, entries)| entries).collect()
}

#[test]
fn a_sigkilled_daemon_leaves_every_hlog_interval_and_mcap_chunk_but_the_last_second() {
    let ns = Namespace::one_at_a_time("fault-kill-hlog");
    let config = ns.daemon_config("ahsmc", EVENT_LOOP);
    let (mut daemon, [hlog, mcap]) = ns.spawn_daemon_writing(
        &config,
        [("--hlog", "latency.hlog"), ("--record", "run.mcap")],
    );
    let mut driver = ns.driver();
    let balancing = drive_until_balancing(&mut driver, &ns);
    // Past two interval boundaries (one a second from the daemon's start, which was earlier),
    // so that at least one interval ended while the daemon was balancing.
    let commands = drive_for(&mut driver, Duration::from_millis(2_500));
    assert!(!commands.is_empty(), "the daemon stopped answering");
    let killed = sigkill(&mut daemon);
    println!(
        "timing: SIGKILL {:.0} ms after balancing began",
        ms(killed - balancing)
    );

    let text = std::fs::read(&hlog).unwrap();
    let intervals = read_intervals(&hlog, &text);
    let complete: Vec<_> = intervals
        .iter()
        .filter(|interval| interval.iter().map(|(tag, _)| tag.as_str()).eq(STAGE_TAGS))
        .collect();
    assert!(
        !complete.is_empty(),
        "no complete interval in {} ({} bytes)",
        hlog.display(),
        text.len()
    );
    // Written while the driver was answered: the intervals hold real cycles, and the run
    // as the log shows it is at least the one complete second that ended before the kill.
    let e2e: u64 = complete.iter().map(|interval| interval[3].1.len()).sum();
    assert!(e2e > 0, "the complete intervals hold no end-to-end sample");
    println!(
        "measured: {} complete intervals, {e2e} end-to-end samples survived the SIGKILL",
        complete.len()
    );

    // The MCAP record never got its end: what its ended chunks hold still reads, in order.
    let recording = balance_foxglove::read_recording(&mcap)
        .unwrap_or_else(|e| panic!("a killed daemon's MCAP must read: {e}"));
    assert_eq!(recording.metadata_cycles(), None, "never closed");
    let seqs: Vec<u64> = recording.cycles.iter().map(|c| c.state.seq).collect();
    assert!(!seqs.is_empty(), "no chunk ended in 2.5 s of balancing");
    assert!(
        seqs.windows(2).all(|w| w[0] < w[1]),
        "one session, in order"
    );
    println!(
        "measured: {} cycles of the MCAP record survived the SIGKILL",
        seqs.len()
    );
}
