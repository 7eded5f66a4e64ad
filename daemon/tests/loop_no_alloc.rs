//! The daemon's real control thread function, `run_control` — wait for a state over iceoryx2,
//! validate it, run AHSMC, publish the command, push the cycle record, take requests from the
//! request ring and answer them through the verdict ring — runs thousands of cycles with every
//! wait strategy on a thread served by the daemon's pool allocator, and not one allocation
//! reaches the system allocator. A driver on the test's thread publishes the samples; the test
//! also plays the statistics thread's end of the rings. Its own test binary, because the global
//! allocator is process-wide; each strategy has its own iceoryx2 prefix, so they run in
//! parallel.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread;
use std::time::Duration;

use balance_client::clock::sleep_until_ns;
use balance_client::{
    ControlPorts, CurrentCommand, Driver, FaultCode, IpcSettings, Mode, Request, RequestVerdict,
    Setpoint, StateSample,
};
use balance_control::ControllerKind;
use balanced::alloc_pool::{self, PoolAllocator};
use balanced::config::{SampleClock, Trigger, WaitStrategy};
use balanced::control_loop::fixture::{self, PERIOD_NS};
use balanced::control_loop::{ControlLoop, LoopParams};
use balanced::control_thread::run_control;
use balanced::cycle::{flags, monotonic_ns, CycleConsumer, CycleRecord, CycleRing};
use balanced::hybrid::HybridSettings;
use balanced::shared_status::SharedStatus;
use balanced::waiter::WaitSettings;

#[global_allocator]
static ALLOCATOR: PoolAllocator = PoolAllocator;

const CYCLES: u64 = 3_000;
/// A round of requests every this many cycles: disarm and a bring-up pulse in the left wheel,
/// then, after the pulse, arm.
const REQUEST_EVERY: u64 = 500;
/// The bring-up pulse's length, cycles.
const PULSE_CYCLES: u64 = 50;
/// How long the driver waits for the answer to one sample before the test gives up: a bound
/// on a hang, far above any scheduling delay, not a latency requirement.
const ANSWER_PATIENCE: Duration = Duration::from_secs(10);

fn control_loop(clock: SampleClock) -> ControlLoop {
    // The shared fixture with a patient stale limit (the test's driver shares a loaded
    // machine) and a pulse short enough for every round.
    let params = LoopParams {
        clock,
        stale_limit_ns: 1_000_000_000,
        event_timeout_ns: 1_000_000_000,
        bringup: fixture::bringup(0.3, PULSE_CYCLES * PERIOD_NS),
        ..fixture::params(true)
    };
    ControlLoop::new(
        fixture::controller(ControllerKind::Ahsmc),
        params,
        fixture::step_plan(),
    )
    .unwrap()
}

/// What the control thread reports after `run_control` returned.
struct ControlSide {
    fallbacks: u64,
    pool_served: u64,
}

/// What the test, as the statistics thread, popped from the rings.
#[derive(Default)]
struct StatsSide {
    records: Vec<CycleRecord>,
    transitions: u64,
    /// Transitions that carried a bring-up pulse's report.
    pulse_reports: u64,
    verdicts: Vec<balance_client::VerdictEntry>,
}

fn run(name: &str, trigger: Trigger, wait: WaitStrategy, clock: SampleClock) -> StatsSide {
    alloc_pool::init();
    let ipc = IpcSettings::with_prefix(format!("loopalloc{}_{name}_", std::process::id()));
    let robot = "loop-alloc";
    let shared = Arc::new(SharedStatus::default());
    let (producer, mut rings) = CycleRing::with_capacity(4 * CYCLES as usize);
    let settings = wait_settings(trigger, wait, clock);
    let warm = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel();

    let control_thread = thread::spawn({
        let (shared, warm, ipc) = (Arc::clone(&shared), Arc::clone(&warm), ipc.clone());
        move || {
            let ports = ControlPorts::builder(robot).ipc(ipc).create().unwrap();
            ready_tx.send(()).unwrap();
            // Connect first, as a running daemon is by the time it balances: connecting a
            // peer maps its segment, which the loop never has to do for a driver it already
            // knows. The samples and commands of this warm-up never reach the loop body.
            while ports.newest_state().unwrap().is_none() {
                thread::sleep(Duration::from_millis(1));
            }
            while !warm.load(Ordering::Acquire) {
                let zero = CurrentCommand::zero(Mode::Disarmed, FaultCode::None);
                ports.publish_command(&zero).unwrap();
                thread::sleep(Duration::from_millis(1));
            }
            let pool_before = alloc_pool::pool_allocations();
            run_control(&settings, control_loop(clock), &ports, producer, &shared);
            ControlSide {
                fallbacks: alloc_pool::thread_fallbacks(),
                pool_served: alloc_pool::pool_allocations() - pool_before,
            }
        }
    });

    ready_rx.recv().unwrap();
    let mut driver = Driver::builder(robot).ipc(ipc).create().unwrap();
    let mut seq = warm_up(&mut driver, &warm, clock);

    let mut stats = StatsSide::default();
    drive_cycles(name, &mut driver, &mut seq, clock, &mut rings, &mut stats);
    pop_rings(&mut rings, &mut stats);
    let rounds = CYCLES / REQUEST_EVERY;
    check_transitions_of_the_rounds(name, &stats, rounds);
    shared.stop.store(true, Ordering::Relaxed);
    let control = control_thread.join().unwrap();
    pop_rings(&mut rings, &mut stats);
    // Stopping stops the robot (the event wait may first time out into a stale stop).
    assert!(stats.transitions > 1 + 5 * rounds, "{name}");

    check_no_system_allocation(name, &control, &shared);
    check_requests_answered_and_modes_run(name, &stats, rounds);
    stats
}

fn wait_settings(trigger: Trigger, wait: WaitStrategy, clock: SampleClock) -> WaitSettings {
    WaitSettings {
        trigger,
        wait,
        clock,
        period_ns: PERIOD_NS,
        hybrid: HybridSettings {
            min_guard_ns: 50_000,
            min_window_ns: 100_000,
            adapt: true,
        },
        hybrid_max_spin_duty: 0.1,
    }
}

/// The driver's sample `seq`, stamped on the clock the loop expects.
fn state_sample(seq: u64, session: u64, clock: SampleClock) -> StateSample {
    StateSample {
        seq,
        session_id: session,
        stamp_ns: match clock {
            SampleClock::Monotonic => monotonic_ns(),
            SampleClock::Simulated => seq * PERIOD_NS,
        },
        pitch_rad: 0.01,
        flags: match clock {
            SampleClock::Monotonic => 0,
            SampleClock::Simulated => StateSample::FLAG_SIMULATED_CLOCK,
        },
        ..StateSample::zeroed()
    }
}

/// Publishes samples until the control thread answers, then lets it start the loop; returns
/// the last sequence number used.
fn warm_up(driver: &mut Driver, warm: &AtomicBool, clock: SampleClock) -> u64 {
    let session = driver.session_id();
    let mut seq = 0;
    loop {
        seq += 1;
        driver
            .publish_state_sample(state_sample(seq, session, clock))
            .unwrap();
        if driver
            .wait_command(Duration::from_millis(1))
            .unwrap()
            .is_some()
        {
            warm.store(true, Ordering::Release);
            break;
        }
    }
    // The warm-up's commands answer nothing; let the loop start on a clean listener.
    thread::sleep(Duration::from_millis(5));
    let _ = driver.latest_command();
    seq
}

/// `CYCLES` samples on the period grid, each answered, with a round of requests every
/// `REQUEST_EVERY`; the rings are drained as the statistics thread would.
fn drive_cycles(
    name: &str,
    driver: &mut Driver,
    seq: &mut u64,
    clock: SampleClock,
    rings: &mut CycleConsumer,
    stats: &mut StatsSide,
) {
    let session = driver.session_id();
    let start = monotonic_ns();
    for k in 1..=CYCLES {
        let requests: &[Request] = match k % REQUEST_EVERY {
            250 => &[Request::Disarm, Request::BringUpLeft],
            400 => &[Request::Arm],
            _ => &[],
        };
        // As the statistics thread hands them over: through the request ring.
        for &request in requests {
            let setpoint = Setpoint {
                seq: k * 10 + u64::from(request.code()),
                ..Setpoint::request(request)
            };
            rings.push_request(setpoint).unwrap();
        }
        // Paced on the period grid, so that the hybrid wait learns a phase and the periodic
        // trigger finds a new sample on most ticks.
        sleep_until_ns(start + k * PERIOD_NS);
        *seq += 1;
        driver
            .publish_state_sample(state_sample(*seq, session, clock))
            .unwrap();
        let answered = driver
            .wait_command_answering(*seq, ANSWER_PATIENCE)
            .unwrap();
        assert!(
            answered.is_some(),
            "{name}: sample {seq} was never answered"
        );
        pop_rings(rings, stats);
    }
}

fn pop_rings(rings: &mut CycleConsumer, stats: &mut StatsSide) {
    while let Some(record) = rings.pop() {
        stats.records.push(record);
    }
    while let Some(t) = rings.pop_transition() {
        stats.transitions += 1;
        stats.pulse_reports += u64::from(t.pulse.is_some());
    }
    while let Some(v) = rings.pop_verdict() {
        stats.verdicts.push(v);
    }
}

fn check_transitions_of_the_rounds(name: &str, stats: &StatsSide, rounds: u64) {
    // Armed -> Balancing at the first sample, then per round Disarmed, BringUp(Left),
    // Disarmed at the pulse's end, Armed, Balancing.
    assert_eq!(stats.transitions, 1 + 5 * rounds, "{name}");
    assert_eq!(stats.pulse_reports, rounds, "{name}");
}

fn check_no_system_allocation(name: &str, control: &ControlSide, shared: &SharedStatus) {
    assert_eq!(
        control.fallbacks, 0,
        "{name}: system allocations on the real-time thread"
    );
    assert!(
        control.pool_served > 0,
        "{name}: iceoryx2's per-loan allocation should have been served by the pool"
    );
    assert_eq!(shared.publish_errors.load(Ordering::Relaxed), 0, "{name}");
}

/// Every request accepted, and the controller and the pulse really ran.
fn check_requests_answered_and_modes_run(name: &str, stats: &StatsSide, rounds: u64) {
    assert_eq!(stats.verdicts.len() as u64, 3 * rounds, "{name}");
    for v in &stats.verdicts {
        assert_eq!(
            v.decode_verdict(),
            Ok(RequestVerdict::Accepted),
            "{name}: {v:?}"
        );
    }
    let balancing = stats
        .records
        .iter()
        .filter(|r| r.mode == Mode::Balancing.code())
        .count() as u64;
    assert!(
        balancing > CYCLES - 160 * rounds,
        "{name}: the controller really ran: {balancing} balancing cycles"
    );
    let pulsed: Vec<&CycleRecord> = stats
        .records
        .iter()
        .filter(|r| r.mode == Mode::BringUp.code())
        .collect();
    assert!(
        pulsed.len() as u64 >= rounds * PULSE_CYCLES / 2,
        "{name}: the pulse really ran: {} cycles",
        pulsed.len()
    );
    assert!(
        pulsed.iter().all(|r| r.i_r_a == 0.0 && r.i_l_a <= 0.3),
        "{name}"
    );
}

fn spun(stats: &StatsSide) -> usize {
    stats
        .records
        .iter()
        .filter(|r| r.flags & flags::SPUN != 0)
        .count()
}

#[test]
fn event_wait_makes_no_system_allocation() {
    let stats = run(
        "event",
        Trigger::OnState,
        WaitStrategy::Event,
        SampleClock::Monotonic,
    );
    assert_eq!(spun(&stats), 0, "the plain event wait never polls");
    assert!(stats.records.iter().all(|r| r.ideal_wake_ns == 0));
}

#[test]
fn lockstep_event_wait_polls_and_makes_no_system_allocation() {
    let stats = run(
        "lockstep",
        Trigger::OnState,
        WaitStrategy::Event,
        SampleClock::Simulated,
    );
    // Which samples the poll catches depends on the scheduler; the path must not allocate
    // either way, and every record is timed from the wake-up (a simulated stamp is not on
    // this clock).
    assert!(stats.records.iter().all(|r| r.stamp_ns == r.woke_ns));
}

#[test]
fn spin_wait_makes_no_system_allocation() {
    let stats = run(
        "spin",
        Trigger::OnState,
        WaitStrategy::Spin,
        SampleClock::Monotonic,
    );
    assert_eq!(
        spun(&stats),
        stats.records.len(),
        "every spin cycle is flagged"
    );
}

#[test]
fn hybrid_wait_makes_no_system_allocation() {
    run(
        "hybrid",
        Trigger::OnState,
        WaitStrategy::Hybrid,
        SampleClock::Monotonic,
    );
}

#[test]
fn periodic_trigger_makes_no_system_allocation() {
    let stats = run(
        "periodic",
        Trigger::Periodic,
        WaitStrategy::Event,
        SampleClock::Monotonic,
    );
    assert!(
        stats.records.iter().all(|r| r.ideal_wake_ns != 0),
        "every periodic cycle aims at a tick"
    );
    assert_eq!(spun(&stats), 0);
}
