//! The watchdog chain across real processes: `balanced` ⇄ `balance-odrive` ⇄ emulated ODrive
//! axes, balancing, then one failure per test: `kill -9` of the driver, SIGSTOP of the daemon,
//! the bus cut, a latched axis error. Each must end with both axes IDLE within the ODrive
//! watchdog timeout of the failure, nothing from the driver reaching the axes after its stop,
//! and nothing resuming without `arm`: no CLOSED_LOOP_CONTROL again, no Clear_Errors, the
//! daemon balancing once and the driver engaging once in the whole run.
//!
//! The emulator logs every frame the axes saw and every change of their state on
//! CLOCK_MONOTONIC, the clock the test reads when it sends its signal, so the times below are
//! on one clock. The bound is the watchdog timeout plus [`MARGIN_NS`] for a loaded machine;
//! each test prints what it measured. The tests take turns, as those of hardware_balance.rs
//! do and for the same reason: a stall of the whole machine longer than the driver's sensor
//! timeout would stop the chain before the failure the test is about.

use std::time::Duration;

use balance_client::clock::monotonic_now_ns;
use balance_odrive::config::DriverConfig;
use balance_plant::hardware::config::HardwareConfig;
use balance_tests::hardware::{
    first_state_at_or_after, AxisRow, Chain, Faults, Finished, FrameRow, Hardware,
};
use balance_tests::{config_file, one_at_a_time, sigkill, Namespace, EVENT_LOOP};

/// What a loaded two-core machine may add to a bound, ns: a period of the emulator that came
/// late, a descheduled driver.
const MARGIN_NS: u64 = 100_000_000;
/// Plant seconds after the release the emulator runs at most; the robot falls sooner once
/// the axes are idle, and the emulator ends there.
const SECONDS: f64 = 10.0;
/// When the bus is cut and the axis fault latches, s after the emulator's start: well after
/// the calibration (1 s) and the engagement.
const FAULT_AT_S: f64 = 4.0;
/// DRV_FAULT, the error bit the axis-error case latches.
const DRV_FAULT: u32 = 0x20;
const NODES: [u8; 2] = [0, 1];

/// The ODrive watchdog timeout: the emulator's and the driver's config must agree on it
/// (odrive.watchdog_timeout_ms is what the README tells the owner to set on the ODrive).
fn watchdog_ns(hw: &Hardware) -> u64 {
    let emulated = HardwareConfig::load(&hw.file).unwrap().odrive.watchdog_ns;
    let driver = DriverConfig::load(&config_file("odrive.toml"))
        .unwrap()
        .watchdog_timeout_ns;
    assert_eq!(emulated, driver, "emulated.toml and odrive.toml disagree");
    emulated
}

fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

/// Starts the chain (AHSMC on paper-nominal) with `faults` and waits until it balances.
fn balancing(test: &str, faults: &Faults) -> (Namespace, Chain, u64) {
    let ns = Namespace::new(test);
    let hw = Hardware::new(&ns, faults);
    let watchdog = watchdog_ns(&hw);
    let config = ns.daemon_config("ahsmc", EVENT_LOOP);
    let chain = Chain::start(&ns, hw, &config, "paper-nominal.toml", SECONDS, 30.0, &[]);
    chain.wait_balancing(&ns, 500);
    (ns, chain, watchdog)
}

/// What every case must show after the failure at `failed_ns`: both axes reach IDLE within
/// the watchdog timeout (+ margin), nothing enters CLOSED_LOOP_CONTROL again, no Clear_Errors
/// or closed-loop request reaches them, and the daemon and the driver each armed once.
/// Returns the per-node IDLE rows.
fn assert_idle_and_nothing_resumes(done: &Finished, failed_ns: u64, watchdog: u64) -> [AxisRow; 2] {
    let axes = done.hw.axes();
    let frames = done.hw.frames();
    for node in NODES {
        assert!(
            axes.iter().any(|a| a.node == node
                && a.state == "CLOSED_LOOP_CONTROL"
                && a.mono_ns < failed_ns),
            "node {node} was never in closed loop before the failure: {axes:?}\n{}",
            done.logs()
        );
    }
    let idle = NODES.map(|node| {
        let row = first_state_at_or_after(&axes, node, "IDLE", failed_ns)
            .unwrap_or_else(|| panic!("node {node} never went IDLE: {axes:?}\n{}", done.logs()))
            .clone();
        assert!(
            row.mono_ns - failed_ns <= watchdog + MARGIN_NS,
            "node {node} IDLE {:.1} ms after the failure, the watchdog is {:.0} ms\n{}",
            ms(row.mono_ns - failed_ns),
            ms(watchdog),
            done.logs()
        );
        row
    });
    let resumed: Vec<&AxisRow> = axes
        .iter()
        .filter(|a| a.mono_ns > failed_ns && a.state == "CLOSED_LOOP_CONTROL")
        .collect();
    assert!(resumed.is_empty(), "closed loop again: {resumed:?}");
    let rearm: Vec<&FrameRow> = frames
        .iter()
        .filter(|f| f.mono_ns > failed_ns && (f.cmd == "ClearErrors" || f.is_closed_loop_request()))
        .collect();
    assert!(rearm.is_empty(), "re-armed without `arm`: {rearm:?}");
    assert_eq!(done.daemon_entered("Balancing"), 1, "{}", done.logs());
    assert_eq!(done.driver_entered("Engaging"), 1, "{}", done.logs());
    idle
}

/// The frames from the driver at or after `from_ns`.
fn from_driver_after(frames: &[FrameRow], from_ns: u64) -> Vec<&FrameRow> {
    frames
        .iter()
        .filter(|f| f.to_axes && f.mono_ns >= from_ns)
        .collect()
}

/// After the driver's stop (its Set_Axis_State(IDLE) to both nodes, at or after `failed_ns`)
/// nothing more from it reaches the axes. Returns when the stop reached them.
fn assert_stop_then_silence(done: &Finished, failed_ns: u64) -> u64 {
    let frames = done.hw.frames();
    let after = from_driver_after(&frames, failed_ns);
    let stop_ns = NODES.map(|node| {
        after
            .iter()
            .find(|f| f.node == node && f.is_idle_request())
            .unwrap_or_else(|| panic!("no IDLE request to node {node}: {after:?}"))
            .mono_ns
    });
    let last_stop = stop_ns[0].max(stop_ns[1]);
    let later: Vec<&&FrameRow> = after.iter().filter(|f| f.mono_ns > last_stop).collect();
    assert!(
        later.is_empty(),
        "the driver sent after its stop: {later:?}\n{}",
        done.logs()
    );
    // In the period of the stop, the IDLE request is the last frame to each node.
    for node in NODES {
        let last = after.iter().rev().find(|f| f.node == node).unwrap();
        assert!(last.is_idle_request(), "node {node}: {last:?} after IDLE");
    }
    last_stop
}

#[test]
fn kill_9_of_the_driver_idles_both_axes_by_their_watchdog() {
    let _turn = one_at_a_time();
    let (ns, mut chain, watchdog) = balancing("hw-kill", &Faults::default());
    let killed_ns = monotonic_now_ns();
    sigkill(&mut chain.driver);
    let done = chain.finish(&ns, Duration::from_secs(1));
    let idle = assert_idle_and_nothing_resumes(&done, killed_ns, watchdog);
    let frames = done.hw.frames();
    for (node, row) in NODES.iter().zip(&idle) {
        assert_eq!(row.error, "WATCHDOG_TIMER_EXPIRED", "node {node}");
        let last = frames
            .iter()
            .filter(|f| f.to_axes && f.node == *node)
            .map(|f| f.mono_ns)
            .max()
            .unwrap();
        // Datagrams the driver sent just before it died are taken in the emulator's next
        // period; nothing comes after the idle.
        assert!(last < row.mono_ns, "node {node}: a frame after its IDLE");
        let silent = row.mono_ns - last;
        assert!(
            silent + 2_000_000 >= watchdog,
            "node {node} tripped {:.1} ms after its last frame, before its {:.0} ms watchdog",
            ms(silent),
            ms(watchdog)
        );
        println!(
            "kill -9: node {node} IDLE ({}) {:.1} ms after its last frame, {:.1} ms after the \
             kill (watchdog {:.0} ms)",
            row.error,
            ms(silent),
            ms(row.mono_ns - killed_ns),
            ms(watchdog)
        );
    }
}

#[test]
fn sigstop_of_the_daemon_stops_the_axes_and_sigcont_does_not_resume() {
    let _turn = one_at_a_time();
    let (ns, chain, watchdog) = balancing("hw-sigstop", &Faults::default());
    let pid = chain.daemon.id() as libc::pid_t;
    let stopped_ns = monotonic_now_ns();
    // SAFETY: kill(2) on the daemon, a child this test owns and has not reaped.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    // Past the daemon's stale limit and the driver's command timeout (both 20 ms), and short
    // enough that the robot, its axes idle, is still falling when the daemon runs again.
    std::thread::sleep(Duration::from_millis(100));
    // SAFETY: as above.
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let continued_ns = monotonic_now_ns();
    // The daemon runs again while the robot still falls: it must not balance it again.
    std::thread::sleep(Duration::from_millis(1000));
    let done = chain.finish(&ns, Duration::from_secs(1));
    let idle = assert_idle_and_nothing_resumes(&done, stopped_ns, watchdog);
    let stop_ns = assert_stop_then_silence(&done, stopped_ns);
    assert!(
        done.driver_err.contains("Engaged -> Idle on CommandStale"),
        "{}",
        done.driver_err
    );
    let frames = done.hw.frames();
    let after_cont = from_driver_after(&frames, continued_ns);
    assert!(
        after_cont.is_empty(),
        "frames after SIGCONT: {after_cont:?}"
    );
    for (node, row) in NODES.iter().zip(&idle) {
        // The driver's own IDLE came long before the axis's watchdog could trip.
        assert_eq!(row.error, "none", "node {node}: {}", done.logs());
        println!(
            "SIGSTOP: node {node} IDLE (driver's request) {:.1} ms after the SIGSTOP (the \
             driver's command timeout is 20 ms, the watchdog {:.0} ms)",
            ms(row.mono_ns - stopped_ns),
            ms(watchdog)
        );
    }
    println!(
        "SIGSTOP: the driver's last frame (IDLE) {:.1} ms after the SIGSTOP; nothing from it \
         in the {:.0} ms until the emulator ended (SIGCONT at +{:.0} ms)",
        ms(stop_ns - stopped_ns),
        ms(frames.last().map_or(stop_ns, |f| f.mono_ns) - stop_ns),
        ms(continued_ns - stopped_ns)
    );
    for line in done.daemon_err.lines().filter(|l| l.contains(" -> ")) {
        println!("SIGSTOP: {line}");
    }
}

#[test]
fn a_cut_bus_idles_both_axes_by_their_watchdog_and_the_driver_stops() {
    let faults = Faults {
        cut_bus_at_s: Some(FAULT_AT_S),
        ..Faults::default()
    };
    let _turn = one_at_a_time();
    let (ns, chain, watchdog) = balancing("hw-cut", &faults);
    let done = chain.finish(&ns, Duration::from_secs(1));
    let axes = done.hw.axes();
    // The emulator logs its axes' first state at its start, the origin of the fault times.
    let cut_ns = axes[0].mono_ns + (FAULT_AT_S * 1e9) as u64;
    let idle = assert_idle_and_nothing_resumes(&done, cut_ns, watchdog);
    let frames = done.hw.frames();
    assert!(
        from_driver_after(&frames, cut_ns).is_empty(),
        "a frame crossed the cut bus"
    );
    for (node, row) in NODES.iter().zip(&idle) {
        assert_eq!(row.error, "WATCHDOG_TIMER_EXPIRED", "node {node}");
        println!(
            "bus cut: node {node} IDLE ({}) {:.1} ms after the cut (watchdog {:.0} ms)",
            row.error,
            ms(row.mono_ns - cut_ns),
            ms(watchdog)
        );
    }
    // The driver noticed: encoders stale (or heartbeats lost), stop, session ended.
    let stop = done
        .driver_err
        .lines()
        .find(|l| l.contains("Engaged -> Idle on"))
        .unwrap_or_else(|| panic!("the driver never stopped: {}", done.driver_err));
    assert!(
        (stop.contains("on SensorsStale") || stop.contains("on HeartbeatLost"))
            && stop.contains("the daemon session ended"),
        "{stop}"
    );
    println!("bus cut: {stop}");
    assert!(
        !done.emulator_err.contains(" 0 frames lost to the cut"),
        "{}",
        done.emulator_err
    );
}

#[test]
fn a_latched_axis_error_idles_the_other_axis_and_silences_the_driver() {
    let faults = Faults {
        axis_error: Some((FAULT_AT_S, 1, DRV_FAULT)),
        ..Faults::default()
    };
    let _turn = one_at_a_time();
    let (ns, chain, watchdog) = balancing("hw-axis-error", &faults);
    let done = chain.finish(&ns, Duration::from_secs(1));
    let axes = done.hw.axes();
    let fault = axes
        .iter()
        .find(|a| a.node == 1 && a.error == "DRV_FAULT")
        .unwrap_or_else(|| panic!("the fault never latched: {axes:?}\n{}", done.logs()))
        .clone();
    assert_eq!(fault.state, "IDLE", "the faulted axis idles itself");
    let idle = assert_idle_and_nothing_resumes(&done, fault.mono_ns, watchdog);
    assert_eq!(idle[1], fault);
    assert_eq!(idle[0].error, "none", "the driver idled the healthy axis");
    let stop_ns = assert_stop_then_silence(&done, fault.mono_ns);
    let stop = done
        .driver_err
        .lines()
        .find(|l| l.contains("Engaged -> Idle on AxisFault"))
        .unwrap_or_else(|| panic!("the driver never saw the fault: {}", done.driver_err));
    assert!(stop.contains("DRV_FAULT"), "{stop}");
    // The error stays latched: nothing cleared it.
    let last_of_node_1 = axes.iter().rev().find(|a| a.node == 1).unwrap();
    assert_eq!(last_of_node_1.error, "DRV_FAULT");
    println!(
        "axis error: node 1 IDLE with DRV_FAULT; node 0 IDLE (driver's request) {:.1} ms \
         later, the driver's last frame {:.1} ms after the fault (watchdog {:.0} ms)",
        ms(idle[0].mono_ns - fault.mono_ns),
        ms(stop_ns - fault.mono_ns),
        ms(watchdog)
    );
    println!("axis error: {stop}");
}
