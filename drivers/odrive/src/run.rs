//! The driver's loop, once per period: read the bus and the IMU, estimate, publish the state,
//! wait briefly for the daemon's answer, judge it, and let the [`engagement`] table decide
//! what reaches the axes.
//!
//! Nothing in the loop allocates after start-up but iceoryx2: the estimate log and the latency
//! histogram are sized before the first period, the status line is formatted straight into
//! stderr, and messages are built only on transitions. Each published sample costs the one
//! `Rc` iceoryx2's `loan_uninit` allocates (`balance_client::ipc::publish`, upstream issue
//! #101), which the daemon serves from its pool allocator and this driver, so far, from the
//! system's (tests/tests/hardware_alloc.rs counts both).

use crate::axes::Axes;
use crate::can_bus::CanBus;
use crate::can_simple::{axis_error, axis_state};
use crate::config::DriverConfig;
use crate::engagement::{self, Action, CommandClass, Engagement, Event, Observations};
use crate::iio::{IioConfig, IioReader, ImuSample};
use crate::sensing::Sensing;
use balance_client::alloc_pool;
use balance_client::clock::{monotonic_now_ns, sleep_until_ns};
use balance_client::{CommandView, Driver, Mode, StateReading};
use hdrhistogram::Histogram;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// How a run ended without an error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunEnd {
    /// SIGINT, SIGTERM or `--seconds`: the axes were stopped and the session ended.
    Stopped,
    /// With `--seconds`: no fresh command came within the answer window.
    NoDaemon,
}

/// What the command line adds to the config.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    pub seconds: Option<f64>,
    pub answer_window_ns: u64,
    pub estimate_log: Option<PathBuf>,
    pub report_json: Option<PathBuf>,
}

/// One period as the estimate log keeps it.
#[derive(Debug, Clone, Copy, Default)]
struct LogRow {
    now_ns: u64,
    imu_stamp_ns: i64,
    state: [f64; 6],
    published: bool,
    engagement: u8,
    mode: u32,
    left_torque_nm: f32,
    right_torque_nm: f32,
}

fn engagement_name(e: Engagement) -> &'static str {
    match e {
        Engagement::Calibrating => "Calibrating",
        Engagement::Idle { .. } => "Idle",
        Engagement::Engaging => "Engaging",
        Engagement::Engaged => "Engaged",
    }
}

fn engagement_code(e: Engagement) -> u8 {
    match e {
        Engagement::Calibrating => 0,
        Engagement::Idle { .. } => 1,
        Engagement::Engaging => 2,
        Engagement::Engaged => 3,
    }
}

/// Classifies the judged command: fresh and driving (or armed), fresh and disarmed, fresh and
/// stopped otherwise, or stale.
fn command_class(view: &CommandView) -> CommandClass {
    if !view.is_fresh() {
        return CommandClass::Stale;
    }
    match view.command.decode_mode() {
        Ok(Mode::Balancing | Mode::BringUp | Mode::Armed) => CommandClass::Drive,
        Ok(Mode::Disarmed) => CommandClass::Disarmed,
        Ok(Mode::SafeStop | Mode::Fault) | Err(_) => CommandClass::Stopped,
    }
}

/// Counters of the exit report.
#[derive(Debug, Default)]
struct Counts {
    periods: u64,
    published: u64,
    overruns: u64,
    stale_sensor_periods: u64,
    stops: u64,
    session_ends: u64,
    engagements: u64,
    imu_samples: u64,
    /// Allocations of the loop thread that the pool could not serve and the system did.
    allocator_fallbacks: u64,
}

pub fn run(
    config: &DriverConfig,
    mut driver: Driver,
    mut bus: Box<dyn CanBus>,
    shutdown: &AtomicBool,
    options: &RunOptions,
) -> Result<RunEnd, Box<dyn std::error::Error>> {
    let mut driver_loop = DriverLoop::new(config, options)?;
    driver_loop.announce(bus.as_ref());

    // From here the loop thread's allocations (iceoryx2's `loan_uninit` makes one per
    // published sample) come from the pool, constant-time and lock-free, when the binary
    // installed `alloc_pool::PoolAllocator`; any that reach the system are counted.
    alloc_pool::enter_realtime();
    let fallbacks_before = alloc_pool::thread_fallbacks();
    let end = driver_loop.run_until_end(&mut driver, bus.as_mut(), shutdown)?;
    driver_loop.counts.allocator_fallbacks = alloc_pool::thread_fallbacks() - fallbacks_before;
    alloc_pool::leave_realtime();
    if end == RunEnd::Stopped {
        driver_loop.stop_cleanly(&mut driver, bus.as_mut());
    }
    driver_loop.finish()?;
    Ok(end)
}

/// Deadline k is start + k periods; after an overrun, the next deadline is the next period
/// ahead rather than a burst of samples catching up.
struct Deadlines {
    start_ns: u64,
    period_ns: u64,
    k: u64,
}

impl Deadlines {
    fn sleep_until_next(&mut self, overruns: &mut u64) {
        self.k += 1;
        let after = monotonic_now_ns();
        if self.start_ns + self.k * self.period_ns < after {
            *overruns += 1;
            self.k = (after - self.start_ns).div_ceil(self.period_ns);
        }
        sleep_until_ns(self.start_ns + self.k * self.period_ns);
    }
}

/// Everything the loop keeps from one period to the next, sized before the first.
struct DriverLoop<'a> {
    config: &'a DriverConfig,
    options: &'a RunOptions,
    imu: IioReader,
    sensing: Sensing,
    axes: Axes,
    log: Vec<LogRow>,
    /// IMU sample stamp → torque frame on the bus, µs: the chain the daemon sits in the
    /// middle of.
    chain_us: Histogram<u64>,
    /// The IMU stamp behind each published seq, so the command answering it can be timed.
    stamp_of_seq: [(u64, i64); 64],
    counts: Counts,
    start_ns: u64,
    end_ns: Option<u64>,
    state: Engagement,
    handshake_at: u64,
    engaged_at: u64,
    first_publish_ns: Option<u64>,
    answered: bool,
    /// The daemon's mode as of the last command: during bring-up ψ̇ comes from the wheels.
    bring_up: bool,
    poll_index: u64,
    poll_period_ns: u64,
    next_poll_ns: u64,
    next_status_ns: u64,
    status_bits_at: (u64, u64, u64),
    last_reading: StateReading,
    heartbeat_limit_ns: u64,
}

impl<'a> DriverLoop<'a> {
    fn new(
        config: &'a DriverConfig,
        options: &'a RunOptions,
    ) -> Result<DriverLoop<'a>, Box<dyn std::error::Error>> {
        let imu = IioReader::open(&IioConfig {
            device_dir: config.imu_device_dir.clone(),
            buffer_path: config.imu_buffer.clone(),
            configure: config.imu_configure,
            buffer_length: 100,
        })?;
        let sensing = Sensing::new(config);
        let axes = Axes::new(config.left.node_id, config.right.node_id);
        let capacity = options
            .seconds
            .map_or(0, |s| (s * 1e9 / config.period_ns as f64) as usize + 16)
            .min(3_600_000);
        let log_capacity = if options.estimate_log.is_some() {
            capacity
        } else {
            0
        };
        let log = Vec::with_capacity(log_capacity);
        let chain_us = Histogram::<u64>::new_with_bounds(1, 10_000_000, 3)?;
        let start_ns = monotonic_now_ns();
        let poll_period_ns = if config.telemetry_rate_hz > 0 {
            1_000_000_000 / u64::from(config.telemetry_rate_hz)
        } else {
            u64::MAX
        };
        Ok(DriverLoop {
            config,
            options,
            imu,
            sensing,
            axes,
            log,
            chain_us,
            stamp_of_seq: [(0u64, 0i64); 64],
            counts: Counts::default(),
            start_ns,
            end_ns: options
                .seconds
                .map(|s| start_ns.saturating_add((s * 1e9) as u64)),
            state: Engagement::Calibrating,
            handshake_at: 0,
            engaged_at: 0,
            first_publish_ns: None,
            answered: false,
            bring_up: false,
            poll_index: 0,
            poll_period_ns,
            next_poll_ns: 0,
            next_status_ns: start_ns + config.status_period_ns,
            status_bits_at: (start_ns, 0, 0),
            last_reading: StateReading::default(),
            heartbeat_limit_ns: 3 * config.heartbeat_rate_ns + config.command_timeout_ns,
        })
    }

    fn announce(&self, bus: &dyn CanBus) {
        let config = self.config;
        eprintln!(
            "balance-odrive: robot {}, bus {}, axes {} (left) and {} (right), IMU {}; \
             calibrating the gyro for {:.1} s: keep the robot still",
            config.robot_name,
            bus.describe(),
            config.left.node_id,
            config.right.node_id,
            config.imu_device_dir.display(),
            config.estimator.tuning().calibration_s
        );
    }

    /// Periods until a stop (SIGINT, SIGTERM, `--seconds`) or, with `--seconds`, no daemon.
    fn run_until_end(
        &mut self,
        driver: &mut Driver,
        bus: &mut dyn CanBus,
        shutdown: &AtomicBool,
    ) -> Result<RunEnd, Box<dyn std::error::Error>> {
        let mut deadlines = Deadlines {
            start_ns: self.start_ns,
            period_ns: self.config.period_ns,
            k: 0,
        };
        loop {
            let now = monotonic_now_ns();
            let stopping =
                shutdown.load(Ordering::Relaxed) || self.end_ns.is_some_and(|end| now >= end);
            self.period(driver, bus, now, stopping)?;
            if stopping {
                return Ok(RunEnd::Stopped);
            }
            if self.no_daemon_answered(now) {
                return Ok(RunEnd::NoDaemon);
            }
            deadlines.sleep_until_next(&mut self.counts.overruns);
        }
    }

    fn period(
        &mut self,
        driver: &mut Driver,
        bus: &mut dyn CanBus,
        now: u64,
        stopping: bool,
    ) -> Result<(), Box<dyn std::error::Error>> {
        self.sense(bus, now);
        let mut seen = Observations {
            shutdown: stopping,
            ..Observations::default()
        };
        let published_seq = self.estimate(driver, now, &mut seen)?;
        let view = self.judge_command(driver, published_seq);
        seen.command = command_class(&view);
        self.observe_axes(&mut seen);
        let event = engagement::classify(self.state, &seen);
        let (next, action) = engagement::next(self.state, event);
        let (left_nm, right_nm) = self.act(action, &view, bus);
        self.follow(next, event, action, driver, bus, now);
        self.state = next;
        self.counts.periods += 1;
        if self.log.len() < self.log.capacity() {
            self.log.push(LogRow {
                now_ns: now,
                imu_stamp_ns: self.sensing.imu_stamp_ns(),
                state: self.sensing.state_array(),
                published: published_seq.is_some(),
                engagement: engagement_code(self.state),
                mode: view.command.mode,
                left_torque_nm: left_nm,
                right_torque_nm: right_nm,
            });
        }
        if self.config.status_period_ns > 0 && now >= self.next_status_ns {
            print_status(
                &self.axes,
                self.state,
                &view,
                &self.chain_us,
                &mut self.status_bits_at,
                now,
                self.config,
            );
            self.next_status_ns = now + self.config.status_period_ns;
        }
        Ok(())
    }

    /// Everything the bus and the IMU hold, into the sensing.
    fn sense(&mut self, bus: &mut dyn CanBus, now: u64) {
        self.axes.receive_all(bus, now);
        let sensing = &mut self.sensing;
        let mut newest_imu: Option<ImuSample> = None;
        let fault = self.imu.read_available(&mut |sample| {
            sensing.take_imu(&sample);
            newest_imu = Some(sample);
        });
        if fault.is_err() {
            sensing.note_imu_fault();
        }
        if newest_imu.is_some() {
            self.counts.imu_samples += 1;
        }
        sensing.take_encoders(&self.axes.left, &self.axes.right);
    }

    /// Calibrates the gyro, or publishes the state when the sensors are fresh; the seq of
    /// the sample published.
    fn estimate(
        &mut self,
        driver: &mut Driver,
        now: u64,
        seen: &mut Observations,
    ) -> Result<Option<u64>, Box<dyn std::error::Error>> {
        let fresh = self.sensing.fresh(now, self.config.sensor_timeout_ns);
        let mut published_seq = None;
        if self.state == Engagement::Calibrating {
            match self.sensing.calibrate(now) {
                Ok(true) => {
                    seen.calibrated_now = true;
                    eprintln!(
                        "balance-odrive: gyro calibrated: {}",
                        self.sensing.calibration_summary()
                    );
                }
                Ok(false) => {}
                Err(moved) => eprintln!("balance-odrive: calibration restarted: {moved}"),
            }
        } else if fresh {
            self.sensing.yaw_rate_from_wheels(self.bring_up);
            let reading = self.sensing.reading();
            self.last_reading = reading;
            let sample = driver.publish_state(&reading)?;
            self.counts.published += 1;
            self.first_publish_ns.get_or_insert(now);
            self.stamp_of_seq[(sample.seq % 64) as usize] =
                (sample.seq, self.sensing.imu_stamp_ns());
            published_seq = Some(sample.seq);
        } else {
            self.counts.stale_sensor_periods += 1;
        }
        seen.sensors_stale = self.state != Engagement::Calibrating && !fresh;
        Ok(published_seq)
    }

    /// The daemon's command, once it answered this period's sample or the wait ran out.
    fn judge_command(&mut self, driver: &mut Driver, published_seq: Option<u64>) -> CommandView {
        // The daemon answers within a few tens of µs; waiting for it here (bounded) sends this
        // period's torque from this period's state rather than the previous one's.
        if let Some(seq) = published_seq {
            let _ = driver.wait_command_answering(
                seq,
                std::time::Duration::from_nanos(self.config.answer_wait_ns),
            );
        }
        let view = driver.latest_command();
        if view.is_fresh() {
            self.answered = true;
        }
        self.bring_up = view.is_fresh() && view.command.decode_mode() == Ok(Mode::BringUp);
        view
    }

    /// What the axes' heartbeats say, while they are armed.
    fn observe_axes(&self, seen: &mut Observations) {
        let state = self.state;
        if !matches!(state, Engagement::Engaging | Engagement::Engaged) {
            return;
        }
        let now = monotonic_now_ns();
        let axes = self.axes.both();
        let limit_ns = self.heartbeat_limit_ns;
        seen.axis_fault = axes.iter().any(|a| {
            a.error() != 0
                || (state == Engagement::Engaged
                    && a.heartbeat.is_some_and(|(at, _, s)| {
                        at > self.engaged_at && s != axis_state::CLOSED_LOOP_CONTROL
                    }))
        });
        // While the handshake's first heartbeat is on its way, an old one is no loss.
        let waited =
            state == Engagement::Engaged || now.saturating_sub(self.handshake_at) > limit_ns;
        seen.heartbeat_lost = waited && axes.iter().any(|a| a.heartbeat_age_ns(now) > limit_ns);
        seen.engage_timed_out = now.saturating_sub(self.handshake_at) > self.config.arm_timeout_ns;
        seen.both_closed_loop = axes.iter().all(|a| a.closed_loop_since(self.handshake_at));
    }

    /// Sends what the table's action says; the torques sent, N·m (left, right).
    fn act(&mut self, action: Action, view: &CommandView, bus: &mut dyn CanBus) -> (f32, f32) {
        let config = self.config;
        let (mut left_nm, mut right_nm) = (0.0f32, 0.0f32);
        match action {
            Action::Silent => {}
            Action::Handshake => {
                self.axes.send_handshake(bus);
                self.handshake_at = monotonic_now_ns();
                self.counts.engagements += 1;
            }
            Action::ZeroTorque => self.axes.send_torque(bus, 0.0, 0.0),
            Action::Torque => {
                if view.command.decode_mode().is_ok_and(|m| m.drives_current()) {
                    let (left_a, right_a) = view.currents_a();
                    left_nm = config.motor_torque_nm(&config.left, left_a);
                    right_nm = config.motor_torque_nm(&config.right, right_a);
                }
                self.axes.send_torque(bus, left_nm, right_nm);
                self.time_chain(view);
            }
            Action::Stop | Action::StopAndEndSession => {
                self.axes.send_stop(bus);
                self.counts.stops += 1;
            }
        }
        (left_nm, right_nm)
    }

    /// Records IMU stamp → torque frame for the command just sent, if it answered a sample
    /// this driver still knows.
    fn time_chain(&mut self, view: &CommandView) {
        let sent = monotonic_now_ns();
        let (seq, imu_stamp) = self.stamp_of_seq[(view.command.answers_seq % 64) as usize];
        if seq == view.command.answers_seq && imu_stamp > 0 {
            let us = sent.saturating_sub(imu_stamp as u64) / 1000;
            let _ = self.chain_us.record(us.max(1));
        }
    }

    /// The transition's report, the session it ends, and the telemetry polls of an engaged
    /// driver.
    fn follow(
        &mut self,
        next: Engagement,
        event: Event,
        action: Action,
        driver: &mut Driver,
        bus: &mut dyn CanBus,
        now: u64,
    ) {
        if next != self.state {
            if next == Engagement::Engaged {
                self.engaged_at = monotonic_now_ns();
            }
            report_transition(
                self.state,
                next,
                event,
                action,
                &self.axes,
                self.config,
                self.start_ns,
            );
        }
        if action == Action::StopAndEndSession {
            // The daemon disarms on this sample and adopts the next session as a new driver,
            // so nothing resumes without `arm`.
            let _ = driver.end_session(&self.last_reading);
            driver.begin_new_session();
            self.counts.session_ends += 1;
        }
        if next == Engagement::Engaged && now >= self.next_poll_ns {
            self.axes.send_telemetry_poll(bus, self.poll_index);
            self.poll_index += 1;
            self.next_poll_ns = now.saturating_add(self.poll_period_ns);
        }
    }

    /// With `--seconds`: the first sample went out longer than the answer window ago and no
    /// fresh command ever came.
    fn no_daemon_answered(&self, now: u64) -> bool {
        self.options.seconds.is_some()
            && !self.answered
            && self
                .first_publish_ns
                .is_some_and(|first| now.saturating_sub(first) > self.options.answer_window_ns)
    }

    /// A clean stop: the axes idle if they were armed, the daemon told the session is over.
    fn stop_cleanly(&mut self, driver: &mut Driver, bus: &mut dyn CanBus) {
        if matches!(self.state, Engagement::Engaging | Engagement::Engaged) {
            self.axes.send_stop(bus);
        }
        let _ = driver.end_session(&self.last_reading);
    }
}

fn report_transition(
    from: Engagement,
    to: Engagement,
    event: Event,
    action: Action,
    axes: &Axes,
    config: &DriverConfig,
    start_ns: u64,
) {
    let t = (monotonic_now_ns() - start_ns) as f64 * 1e-9;
    let mut line = format!(
        "balance-odrive: [{t:.3} s] {} -> {} on {event:?}",
        engagement_name(from),
        engagement_name(to)
    );
    match action {
        Action::Handshake => line.push_str(": Clear_Errors, torque mode, closed loop requested"),
        Action::Stop => {
            line.push_str(": zero torque and IDLE sent; silent to the axes until the next arm")
        }
        Action::StopAndEndSession => {
            let _ = write!(
                line,
                ": zero torque and IDLE sent, silent to nodes {} and {} (their watchdogs trip \
                 if the frames were lost); the daemon session ended, so balancing needs \
                 `balancectl arm`",
                config.left.node_id, config.right.node_id
            );
        }
        _ => {}
    }
    if matches!(
        event,
        Event::AxisFault | Event::HeartbeatLost | Event::EngageTimeout
    ) {
        for (name, a) in [("left", &axes.left), ("right", &axes.right)] {
            let _ = write!(
                line,
                "; {name} axis (node {}): {} error {}, heartbeat {}",
                a.node_id,
                axis_state::name(a.state()),
                axis_error::names(a.error()),
                match a.heartbeat {
                    Some((at, _, _)) => format!(
                        "{:.0} ms old",
                        monotonic_now_ns().saturating_sub(at) as f64 * 1e-6
                    ),
                    None => "never seen".to_owned(),
                }
            );
        }
    }
    eprintln!("{line}");
}

fn print_status(
    axes: &Axes,
    state: Engagement,
    view: &CommandView,
    chain_us: &Histogram<u64>,
    last: &mut (u64, u64, u64),
    now: u64,
    config: &DriverConfig,
) {
    let frames =
        axes.left.frames_in + axes.left.frames_out + axes.right.frames_in + axes.right.frames_out;
    let dt = (now - last.0).max(1) as f64 * 1e-9;
    let fps = (frames - last.1) as f64 / dt;
    let load = 100.0 * (axes.bits - last.2) as f64 / dt / f64::from(config.bitrate);
    *last = (now, frames, axes.bits);
    let mode = view.command.decode_mode();
    let mode = Shown(|f| match mode {
        Ok(m) => write!(f, "{m:?}"),
        Err(_) => f.write_str("unknown"),
    });
    let iq = |a: &crate::axes::AxisView| {
        let iq = a.iq_a;
        Shown(move |f| match iq {
            Some((_, m)) => write!(f, "{m:+.2} A"),
            None => f.write_str("-"),
        })
    };
    let vbus = axes.left.bus_v_a;
    let vbus = Shown(|f| match vbus {
        Some((v, _)) => write!(f, "{v:.1} V"),
        None => f.write_str("-"),
    });
    eprintln!(
        "balance-odrive: {} | daemon {mode} ({:?}) | left {} Iq {} | right {} Iq {} | Vbus {vbus} | \
         bus {fps:.0} frames/s {load:.1} % | chain IMU->torque p50 {} µs p99 {} µs",
        engagement_name(state),
        view.source,
        axis_state::name(axes.left.state()),
        iq(&axes.left),
        axis_state::name(axes.right.state()),
        iq(&axes.right),
        chain_us.value_at_quantile(0.5),
        chain_us.value_at_quantile(0.99),
    );
}

/// A value written by a closure: the status line formats its optional parts straight into
/// stderr instead of building a `String` for each, so that it allocates nothing.
struct Shown<F: Fn(&mut std::fmt::Formatter<'_>) -> std::fmt::Result>(F);

impl<F: Fn(&mut std::fmt::Formatter<'_>) -> std::fmt::Result> std::fmt::Display for Shown<F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        (self.0)(f)
    }
}

impl DriverLoop<'_> {
    /// The exit report on stderr, then the files `--estimate-log` and `--report-json` ask for.
    fn finish(&self) -> Result<(), Box<dyn std::error::Error>> {
        self.print_report();
        if let Some(path) = &self.options.estimate_log {
            write_estimate_log(path, &self.log)?;
        }
        if let Some(path) = &self.options.report_json {
            self.write_report_json(path)?;
        }
        Ok(())
    }

    fn print_report(&self) {
        let (axes, counts, chain_us) = (&self.axes, &self.counts, &self.chain_us);
        let q = |p: f64| chain_us.value_at_quantile(p);
        eprintln!(
            "balance-odrive: {} periods ({} overruns), {} samples published, {} periods with stale \
             sensors, {} IMU reads; {} engagements, {} stops ({} ended the session); frames to \
             left {} / right {}, from left {} / right {}, {} send failures{}; chain IMU->torque \
             p50 {} µs p99 {} µs max {} µs over {} commands; {} allocations of the loop reached \
             the system allocator",
            counts.periods,
            counts.overruns,
            counts.published,
            counts.stale_sensor_periods,
            counts.imu_samples,
            counts.engagements,
            counts.stops,
            counts.session_ends,
            axes.left.frames_out,
            axes.right.frames_out,
            axes.left.frames_in,
            axes.right.frames_in,
            axes.send_failures,
            axes.last_send_error
                .as_ref()
                .map_or_else(String::new, |e| format!(" (first: {e})")),
            q(0.5),
            q(0.99),
            chain_us.max(),
            chain_us.len(),
            counts.allocator_fallbacks,
        );
    }

    fn write_report_json(&self, path: &Path) -> Result<(), Box<dyn std::error::Error>> {
        let (config, axes, counts, chain_us) =
            (self.config, &self.axes, &self.counts, &self.chain_us);
        let q = |p: f64| chain_us.value_at_quantile(p);
        let report = serde_json::json!({
            "robot_name": config.robot_name,
            "periods": counts.periods,
            "overruns": counts.overruns,
            "published": counts.published,
            "stale_sensor_periods": counts.stale_sensor_periods,
            "engagements": counts.engagements,
            "stops": counts.stops,
            "session_ends": counts.session_ends,
            "frames_out": [axes.left.frames_out, axes.right.frames_out],
            "frames_in": [axes.left.frames_in, axes.right.frames_in],
            "send_failures": axes.send_failures,
            "allocator_fallbacks": counts.allocator_fallbacks,
            "bus_budget_load_percent": config.bus_budget.load_percent(),
            "bus_voltage_v": axes.left.bus_v_a.map(|(v, _)| v),
            "iq_measured_a": [
                axes.left.iq_a.map(|(_, m)| m),
                axes.right.iq_a.map(|(_, m)| m),
            ],
            "chain_imu_to_torque_us": {
                "count": chain_us.len(),
                "p50": q(0.5), "p90": q(0.9), "p99": q(0.99), "p999": q(0.999),
                "max": chain_us.max(),
            },
        });
        std::fs::write(path, serde_json::to_string_pretty(&report)? + "\n")?;
        Ok(())
    }
}

fn write_estimate_log(path: &Path, log: &[LogRow]) -> Result<(), Box<dyn std::error::Error>> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(
        out,
        "mono_ns,imu_stamp_ns,x,x_dot,theta,theta_dot,psi,psi_dot,published,engagement,mode,\
         left_torque_nm,right_torque_nm"
    )?;
    for r in log {
        let s = r.state;
        writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.now_ns,
            r.imu_stamp_ns,
            s[0],
            s[1],
            s[2],
            s[3],
            s[4],
            s[5],
            u8::from(r.published),
            r.engagement,
            r.mode,
            r.left_torque_nm,
            r.right_torque_nm
        )?;
    }
    out.flush()?;
    Ok(())
}
