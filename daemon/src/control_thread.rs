//! The real-time control thread: wait for a sample, run [`ControlLoop`], publish the command,
//! push a record. It builds its own iceoryx2 ports because iceoryx2 ports are not `Send`.

use std::sync::atomic::Ordering;
use std::sync::{mpsc, Arc};
use std::thread;
use std::time::Duration;

use balance_client::{ControlPorts, CurrentCommand, IpcSettings, Mode, StateSample, VerdictEntry};

use balance_client::clock::sleep_until_ns;
use balance_client::rt::{setup_realtime, RtReport, RtSettings};

use crate::alloc_pool;
use crate::config::{Trigger, WaitStrategy};
use crate::control_loop::{ControlLoop, CycleOutput};
use crate::cycle::{flags, monotonic_ns, CycleProducer};
use crate::hybrid::{ArrivalPredictor, HybridSettings};
use crate::shared_status::SharedStatus;

/// What the control thread needs besides the loop itself.
pub struct ControlThreadSettings {
    pub robot_name: String,
    pub ipc: IpcSettings,
    pub rt: RtSettings,
    pub trigger: Trigger,
    pub wait: WaitStrategy,
    pub period_ns: u64,
    /// Longest wait for a sample while not balancing.
    pub idle_timeout_ns: u64,
    /// Bounds of the hybrid wait.
    pub hybrid: HybridSettings,
}

/// Why the control thread could not start.
#[derive(Debug)]
pub enum ControlStartError {
    Rt(String),
    Ipc(String),
}

impl std::fmt::Display for ControlStartError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ControlStartError::Rt(e) => write!(f, "real-time setup failed: {e}"),
            ControlStartError::Ipc(e) => write!(f, "cannot connect to iceoryx2: {e}"),
        }
    }
}

/// Start the control thread. Returns once it has finished its setup (RT report and iceoryx2
/// ports), or with the reason it could not.
pub fn spawn_control_thread(
    settings: ControlThreadSettings,
    control: ControlLoop,
    producer: CycleProducer,
    shared: Arc<SharedStatus>,
) -> Result<(thread::JoinHandle<()>, RtReport), ControlStartError> {
    let (ready_tx, ready_rx) = mpsc::channel::<Result<RtReport, ControlStartError>>();
    let handle = thread::Builder::new()
        .name("balanced-control".into())
        .spawn(move || {
            let report = match setup_realtime(&settings.rt) {
                Ok(report) => report,
                Err(err) => {
                    let _ = ready_tx.send(Err(ControlStartError::Rt(err.to_string())));
                    return;
                }
            };
            let ports = match ControlPorts::builder(&settings.robot_name)
                .ipc(settings.ipc.clone())
                .create()
            {
                Ok(ports) => ports,
                Err(err) => {
                    let _ = ready_tx.send(Err(ControlStartError::Ipc(err.to_string())));
                    return;
                }
            };
            shared
                .rt_status
                .store(report.status_bits(), Ordering::Relaxed);
            publish_mode(&control, &shared);
            let _ = ready_tx.send(Ok(report));
            run_control(&settings, control, &ports, producer, &shared);
        })
        .map_err(|e| ControlStartError::Rt(format!("cannot spawn the control thread: {e}")))?;
    match ready_rx.recv() {
        Ok(Ok(report)) => Ok((handle, report)),
        Ok(Err(err)) => {
            let _ = handle.join();
            Err(err)
        }
        Err(_) => {
            let _ = handle.join();
            Err(ControlStartError::Rt(
                "the control thread died during setup".into(),
            ))
        }
    }
}

/// The real-time loop. After `enter_realtime` nothing here allocates from the system (the
/// one allocation iceoryx2 makes per `loan_uninit` is served by the pool), locks, or logs.
fn run_control(
    settings: &ControlThreadSettings,
    mut control: ControlLoop,
    ports: &ControlPorts,
    mut producer: CycleProducer,
    shared: &SharedStatus,
) {
    alloc_pool::enter_realtime();
    let mut next_tick = monotonic_ns() + settings.period_ns;
    let mut predictor = ArrivalPredictor::new(settings.hybrid, settings.period_ns);
    let publish = |command: &CurrentCommand| {
        if ports.publish_command(command).is_err() {
            shared.publish_errors.fetch_add(1, Ordering::Relaxed);
        }
    };
    loop {
        shared.beat(
            settings
                .idle_timeout_ns
                .max(settings.period_ns)
                .max(control.silence_limit_ns()),
        );
        if shared.stop.load(Ordering::Relaxed) {
            publish(&control.shutdown_command(monotonic_ns()));
            control.drain_transitions(|t| producer.push_transition(t));
            break;
        }
        while let Ok(Some(setpoint)) = ports.try_setpoint() {
            let verdict = control.on_request(&setpoint, monotonic_ns());
            producer.push_verdict(VerdictEntry {
                seq: setpoint.seq,
                request: setpoint.request,
                verdict: verdict.code(),
            });
            shared
                .setpoint_rejections
                .store(control.setpoint_rejections(), Ordering::Relaxed);
        }
        control.drain_transitions(|t| producer.push_transition(t));
        let timeout_ns = if control.mode() == Mode::Balancing {
            control.silence_limit_ns()
        } else {
            settings.idle_timeout_ns
        };
        let mut ideal_wake_ns = 0;
        let mut spun = false;
        let sample: Option<StateSample> = match (settings.trigger, settings.wait) {
            (Trigger::Periodic, _) => {
                sleep_until_ns(next_tick);
                ideal_wake_ns = next_tick;
                next_tick += settings.period_ns;
                let now = monotonic_ns();
                if next_tick < now {
                    // Overran by more than a period: resynchronise instead of bursting.
                    next_tick = now + settings.period_ns;
                }
                ports.newest_state().ok().flatten()
            }
            (Trigger::OnState, WaitStrategy::Event) => {
                let _ = ports.wait_state_event(Duration::from_nanos(timeout_ns));
                ports.newest_state().ok().flatten()
            }
            (Trigger::OnState, WaitStrategy::Hybrid) => {
                let plan = predictor.plan(monotonic_ns());
                if plan.sleep_until_ns != 0 {
                    sleep_until_ns(plan.sleep_until_ns);
                    predictor.observe_timer(plan.sleep_until_ns, monotonic_ns());
                }
                let spin_start = monotonic_ns();
                let mut found = None;
                while found.is_none() && monotonic_ns() < plan.spin_until_ns {
                    if shared.stop.load(Ordering::Relaxed) {
                        break;
                    }
                    found = ports.newest_state().ok().flatten();
                }
                shared
                    .spin_ns
                    .fetch_add(monotonic_ns().saturating_sub(spin_start), Ordering::Relaxed);
                spun = found.is_some();
                if found.is_none() {
                    // Late: fall back to the event listener. Events of samples taken while
                    // spinning are still pending, so drain them, look once more (the sample
                    // may have landed between the spin and the drain), then sleep.
                    let _ = ports.wait_state_event(Duration::ZERO);
                    found = ports.newest_state().ok().flatten();
                    if found.is_none() {
                        let _ = ports.wait_state_event(Duration::from_nanos(timeout_ns));
                        found = ports.newest_state().ok().flatten();
                    }
                }
                if let Some(sample) = &found {
                    // Learn the phase from the sensing stamp (same clock): a sample noticed late
                    // through the fallback must not shift the next prediction late as well.
                    let arrival = if sample.has_simulated_clock() {
                        monotonic_ns()
                    } else {
                        sample.stamp_ns
                    };
                    predictor.observe_arrival(arrival);
                }
                found
            }
            (Trigger::OnState, WaitStrategy::Spin) => {
                spun = true;
                let start = monotonic_ns();
                let mut found = None;
                while found.is_none() && monotonic_ns().saturating_sub(start) < timeout_ns {
                    if shared.stop.load(Ordering::Relaxed) {
                        break;
                    }
                    found = ports.newest_state().ok().flatten();
                }
                shared
                    .spin_ns
                    .fetch_add(monotonic_ns().saturating_sub(start), Ordering::Relaxed);
                found
            }
        };
        let woke_ns = monotonic_ns();
        match sample {
            Some(sample) => {
                let CycleOutput {
                    command,
                    mut record,
                } = control.on_sample(&sample, woke_ns, monotonic_ns);
                publish(&command);
                record.published_ns = monotonic_ns();
                if spun {
                    // A sample taken by spinning leaves its event pending; drain it after the
                    // command is out, so that events cannot pile up in the listener.
                    let _ = ports.wait_state_event(Duration::ZERO);
                }
                record.ideal_wake_ns = ideal_wake_ns;
                if sample.has_simulated_clock() {
                    // A simulated stamp is not on this clock: time the cycle from the wake-up.
                    record.stamp_ns = woke_ns;
                }
                if spun {
                    record.flags |= flags::SPUN;
                }
                producer.push(record);
            }
            None => {
                if let Some(command) = control.on_silence(woke_ns) {
                    publish(&command);
                }
            }
        }
        control.drain_transitions(|t| producer.push_transition(t));
        publish_mode(&control, shared);
    }
    publish_mode(&control, shared);
    alloc_pool::leave_realtime();
}

/// Shows the loop's mode to the statistics thread (status line, systemd status, telemetry).
/// The log does not read these: it gets every transition through the ring.
fn publish_mode(control: &ControlLoop, shared: &SharedStatus) {
    shared.mode.store(control.mode().code(), Ordering::Relaxed);
    shared
        .fault
        .store(control.fault().code(), Ordering::Relaxed);
    shared
        .cause
        .store(control.last_cause().code(), Ordering::Relaxed);
    shared
        .transitions_unbuffered
        .store(control.transitions_lost(), Ordering::Relaxed);
}
