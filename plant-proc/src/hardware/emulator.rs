//! The emulated robot's loop: the true plant, paced by CLOCK_MONOTONIC at the scenario's
//! period, behind two ODrive axes on the userspace CAN bus and an IIO IMU.
//!
//! Each period, in this order: take every datagram off the bus (after a cut, drop it), hand
//! the frames whose latency has passed to both axes (feeding watchdogs, answering requests),
//! fire due faults, check the watchdogs, queue the cyclic heartbeats and encoder estimates,
//! send the frames whose latency has passed to every driver end heard from, release the robot
//! when both axes are first in closed loop, write an IMU sample if one is due, record the
//! truth, apply the axes' torques as equivalent wheel currents and advance the plant one
//! period (unless it is still held).
//!
//! Everything the loop keeps is preallocated plain data; the CSV logs are formatted at the end.

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::io::{self, Write};
use std::ops::ControlFlow;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};

use balance_client::clock::{monotonic_now_ns, sleep_until_ns};
use balance_control::model::{idx, State};
use balance_control::{RobotParams, WheelCurrents};
use balance_odrive::can_simple::{axis_error, axis_state, CanFrame, Command, RAW_FRAME_LEN};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::config::{AxisErrorFault, HardwareConfig, Side};
use super::iio::IioDevice;
use super::imu::{body_reading, ImuSensor};
use super::odrive::{Axis, AxisChange, Cadence, Readings};
use super::truth_log::{self, TruthRow};
use crate::closed_loop::{has_fallen, record_of, ShapedPlan, StepRecord};
use crate::plant::{SimulatedPlant, Support};
use crate::scenario::Scenario;

/// Driver ends the bus answers at once (a driver and a test probe, with room to spare).
const MAX_PEERS: usize = 8;
/// Frames the latency queues hold each way; beyond that a frame is dropped (a bus this full
/// is far past its bit rate).
const QUEUE_FRAMES: usize = 4096;
/// How often `buffer/enable` is read, ns.
const IIO_POLL_NS: u64 = 10_000_000;
/// Internal resistance of the emulated battery, Ω: the bus voltage sags by this times the
/// bus current.
const BUS_RESISTANCE_OHM: f64 = 0.05;
/// Rows reserved up front: ten minutes of truth at 1 kHz, one minute of frames at 6 a period.
const PREALLOC_PERIODS: usize = 600_000;
const PREALLOC_FRAMES: usize = 360_000;

/// One frame as the axes saw it.
#[derive(Debug, Clone, Copy)]
pub struct FrameRow {
    pub mono_ns: u64,
    /// Sent by the axes (true) or received by them.
    pub tx: bool,
    pub frame: CanFrame,
}

/// What `--hardware-log DIR` writes.
#[derive(Default)]
pub struct HardwareLog {
    pub frames: Vec<FrameRow>,
    pub axes: Vec<(u64, AxisChange)>,
    pub truth: Vec<TruthRow>,
}

/// Counters for the summary.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    pub nodes: [u8; 2],
    pub frames_rx: [u64; 2],
    pub frames_tx: [u64; 2],
    pub watchdog_trips: [u64; 2],
    pub frames_cut: u64,
    pub frames_bad: u64,
    pub frames_queue_full: u64,
    pub frames_undelivered: u64,
    pub bus_bits: u64,
    pub imu_written: u64,
    pub imu_dropped: u64,
    /// Another emulator took over the IIO paths: this one stopped writing its IMU.
    pub imu_superseded: bool,
    pub imu_clipped: u64,
    pub held_s: f64,
    /// `--wheels-off-ground`: the body is on the stand and never held by hand.
    pub on_stand: bool,
    pub released: bool,
    pub fell_at_s: Option<f64>,
    pub plant_s: f64,
    pub run_s: f64,
    pub bitrate: u64,
    pub final_states: [(u32, u32); 2],
}

impl Summary {
    /// The lines printed on stderr at the end.
    pub fn lines(&self) -> Vec<String> {
        let mut out = Vec::new();
        for i in 0..2 {
            let side = if i == 0 { "left" } else { "right" };
            out.push(format!(
                "axis {side} (node {}): {} frames received, {} sent, {} watchdog trips, ends {} \
                 with errors {}",
                self.nodes[i],
                self.frames_rx[i],
                self.frames_tx[i],
                self.watchdog_trips[i],
                axis_state::name(self.final_states[i].0),
                axis_error::names(self.final_states[i].1)
            ));
        }
        let load = if self.run_s > 0.0 {
            100.0 * self.bus_bits as f64 / (self.bitrate as f64 * self.run_s)
        } else {
            0.0
        };
        out.push(format!(
            "bus: {load:.1} % of {} bit/s (worst-case stuffing), {} frames lost to the cut, {} \
             undecodable, {} over the queue, {} undeliverable to a driver end",
            self.bitrate,
            self.frames_cut,
            self.frames_bad,
            self.frames_queue_full,
            self.frames_undelivered
        ));
        out.push(format!(
            "imu: {} samples written, {} dropped (buffer disabled is not dropped; no reader or \
             a full FIFO is), {} clipped",
            self.imu_written, self.imu_dropped, self.imu_clipped
        ));
        if self.imu_superseded {
            out.push(
                "imu: another emulator re-created the IIO tree and FIFO on these paths; this one \
                 stopped writing to them"
                    .to_string(),
            );
        }
        let fell = match self.fell_at_s {
            Some(t) => format!("the robot FELL at t = {t:.3} s"),
            None if self.released => "the robot did not fall".to_string(),
            None => "the robot was never released".to_string(),
        };
        let held = if self.on_stand {
            "on the stand, never held".to_string()
        } else {
            format!(
                "held {:.3} s until both axes were in closed loop",
                self.held_s
            )
        };
        out.push(format!(
            "{held}, then {:.3} s of plant time; {fell}",
            self.plant_s
        ));
        out
    }
}

/// What the loop hands back, whatever ended it.
pub struct Outcome {
    pub records: Vec<StepRecord>,
    pub log: Option<HardwareLog>,
    pub summary: Summary,
    /// The stop flag ended the run.
    pub stopped: bool,
}

/// The bus end of the userspace CAN bus: bound at the configured path, answering every
/// driver end that sent it a frame (a CAN bus is a broadcast medium).
struct Bus {
    socket: UnixDatagram,
    path: PathBuf,
    peers: Vec<PathBuf>,
}

impl Bus {
    fn bind(path: &Path) -> Result<Bus, String> {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|e| format!("[can] path: cannot create {}: {e}", parent.display()))?;
        }
        // A previous emulator's socket: binding over it fails with EADDRINUSE.
        let _ = std::fs::remove_file(path);
        let socket = UnixDatagram::bind(path)
            .map_err(|e| format!("[can] path {}: cannot bind: {e}", path.display()))?;
        socket
            .set_nonblocking(true)
            .map_err(|e| format!("[can] path {}: {e}", path.display()))?;
        Ok(Bus {
            socket,
            path: path.to_owned(),
            peers: Vec::with_capacity(MAX_PEERS),
        })
    }

    /// The next frame, its sender remembered. An empty datagram is a driver end joining the
    /// bus (`balance_odrive::can_bus::UnixCanBus` sends one on connect and while it hears
    /// nothing): on a real bus every node hears every frame without sending one first.
    fn recv(&mut self) -> Option<io::Result<[u8; RAW_FRAME_LEN]>> {
        let mut raw = [0u8; RAW_FRAME_LEN];
        loop {
            let got = self.socket.recv_from(&mut raw);
            if let Ok((0, from)) = &got {
                if let Some(peer) = from.as_pathname() {
                    self.remember(peer);
                }
                continue;
            }
            return self.take(got, raw);
        }
    }

    fn remember(&mut self, peer: &Path) {
        if !self.peers.iter().any(|p| p == peer) {
            if self.peers.len() == MAX_PEERS {
                self.peers.remove(0);
            }
            self.peers.push(peer.to_owned());
        }
    }

    fn take(
        &mut self,
        got: io::Result<(usize, std::os::unix::net::SocketAddr)>,
        raw: [u8; RAW_FRAME_LEN],
    ) -> Option<io::Result<[u8; RAW_FRAME_LEN]>> {
        match got {
            Ok((n, from)) => {
                if let Some(peer) = from.as_pathname() {
                    self.remember(peer);
                }
                if n == RAW_FRAME_LEN {
                    Some(Ok(raw))
                } else {
                    Some(Err(io::Error::new(io::ErrorKind::InvalidData, "short")))
                }
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => None,
            Err(e) => Some(Err(e)),
        }
    }

    /// Sends to every known driver end; an end that is gone is forgotten. Returns whether
    /// some end could not take it.
    fn send(&mut self, frame: &CanFrame) -> bool {
        let raw = frame.to_raw();
        let mut undelivered = false;
        let mut i = 0;
        while i < self.peers.len() {
            match self.socket.send_to(&raw, &self.peers[i]) {
                Ok(_) => i += 1,
                Err(e)
                    if matches!(
                        e.raw_os_error(),
                        Some(libc::ECONNREFUSED | libc::ENOENT | libc::ENOTCONN)
                    ) =>
                {
                    self.peers.remove(i);
                }
                Err(_) => {
                    undelivered = true;
                    i += 1;
                }
            }
        }
        undelivered
    }
}

impl Drop for Bus {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Everything the loop needs that is not the plant.
pub struct Setup<'a> {
    pub scenario: &'a Scenario,
    pub hardware: &'a HardwareConfig,
    /// Periods to run after the release.
    pub steps: u64,
    pub log: bool,
    /// Creates the IIO buffer's FIFO (mkfifo), supplied by the binary.
    pub make_fifo: &'a dyn Fn(&Path) -> io::Result<()>,
}

/// Motor-side readings of both wheels from the true state: the wheel angles relative to the
/// body, φ = (x ∓ d ψ/2)/r − θ (the README's encoder formulas solved for φ_L, φ_R), in motor
/// turns, the mirrored right motor's sign flipped.
fn motor_turns(s: &State, r: f64, d: f64, gear: f64, signs: [f64; 2], held: bool) -> [[f64; 2]; 2] {
    let per_rad = gear / (2.0 * std::f64::consts::PI);
    let left = (s[idx::X] - d * s[idx::PSI] / 2.0) / r - s[idx::THETA];
    let right = (s[idx::X] + d * s[idx::PSI] / 2.0) / r - s[idx::THETA];
    let (left_rate, right_rate) = if held {
        (0.0, 0.0)
    } else {
        (
            (s[idx::X_DOT] - d * s[idx::PSI_DOT] / 2.0) / r - s[idx::THETA_DOT],
            (s[idx::X_DOT] + d * s[idx::PSI_DOT] / 2.0) / r - s[idx::THETA_DOT],
        )
    };
    [
        [signs[0] * left * per_rad, signs[0] * left_rate * per_rad],
        [signs[1] * right * per_rad, signs[1] * right_rate * per_rad],
    ]
}

fn realtime_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Prepares the bus and the IIO device, then runs until the steps after the release are
/// done, the robot falls, or `stop()` says so.
pub fn run(
    setup: &Setup<'_>,
    plant: SimulatedPlant,
    support: Support,
    stop: &dyn Fn() -> bool,
) -> Result<Outcome, String> {
    let mut emulator = Emulator::new(setup, plant, support)?;
    let stopped = emulator.run_until_end(stop);
    Ok(emulator.outcome(stopped))
}

/// The sample interval of `imu.rate_hz`, ns, at most one sample per control period.
fn imu_interval_ns(setup: &Setup<'_>) -> Result<u64, String> {
    let hw = setup.hardware;
    let period = setup.scenario.period_ns;
    let imu_interval_ns = (1e9 / hw.imu.rate_hz).round() as u64;
    if imu_interval_ns < period {
        return Err(format!(
            "{}: key `imu.rate_hz` = {} is out of range; allowed at most one sample per control \
             period ({} Hz for {})",
            hw.file,
            hw.imu.rate_hz,
            1e9 / period as f64,
            setup.scenario.file
        ));
    }
    Ok(imu_interval_ns)
}

/// The IIO tree and its buffer's FIFO, created afresh over whatever a previous run left.
fn create_iio(
    hw: &HardwareConfig,
    make_fifo: &dyn Fn(&Path) -> io::Result<()>,
) -> Result<IioDevice, String> {
    if let Some(parent) = hw.imu.buffer.parent() {
        std::fs::create_dir_all(parent)
            .map_err(|e| format!("[imu] buffer: cannot create {}: {e}", parent.display()))?;
    }
    let _ = std::fs::remove_file(&hw.imu.buffer);
    make_fifo(&hw.imu.buffer)
        .map_err(|e| format!("[imu] buffer {}: mkfifo: {e}", hw.imu.buffer.display()))?;
    IioDevice::create(
        &hw.imu.dir,
        &hw.imu.buffer,
        hw.imu.rate_hz,
        hw.imu.accel_scale,
        hw.imu.gyro_scale,
    )
}

/// The torque signs of the left and right motors: how each is mounted, then the fault
/// that reverses one.
fn motor_signs(hw: &HardwareConfig) -> ([f64; 2], [f64; 2]) {
    let mount = [1.0, if hw.odrive.right_mirrored { -1.0 } else { 1.0 }];
    let reversed = match hw.faults.reversed_motor {
        None => [1.0, 1.0],
        Some(Side::Left) => [-1.0, 1.0],
        Some(Side::Right) => [1.0, -1.0],
    };
    (mount, reversed)
}

/// The emulated robot between periods: plant, axes, bus, IMU and what is logged of them.
struct Emulator<'a> {
    setup: &'a Setup<'a>,
    plant: SimulatedPlant,
    support: Support,
    robot: RobotParams,
    bus: Bus,
    iio: IioDevice,
    sensor: ImuSensor,
    vel_rng: ChaCha8Rng,
    vel_noise: Normal<f64>,
    nodes: [u8; 2],
    axes: [Axis; 2],
    mount: [f64; 2],
    reversed: [f64; 2],
    summary: Summary,
    log: Option<HardwareLog>,
    records: Vec<StepRecord>,
    plan: ShapedPlan,
    /// Frames on their way to the axes, and from them, each with the time it arrives.
    rx_queue: VecDeque<(u64, CanFrame)>,
    tx_queue: VecDeque<(u64, CanFrame)>,
    started_ns: u64,
    heartbeats: [Cadence; 2],
    encoders: [Cadence; 2],
    imu_cadence: Cadence,
    iio_poll: Cadence,
    error_fault: Option<AxisErrorFault>,
    cut_at: Option<u64>,
    last_changes: [AxisChange; 2],
    /// On the stand the body never needs holding; on the ground it is held until armed.
    held: bool,
    released_at_ns: Option<u64>,
    step: u64,
}

impl<'a> Emulator<'a> {
    fn new(
        setup: &'a Setup<'a>,
        plant: SimulatedPlant,
        support: Support,
    ) -> Result<Emulator<'a>, String> {
        let hw = setup.hardware;
        let od = &hw.odrive;
        let imu_interval_ns = imu_interval_ns(setup)?;
        let bus = Bus::bind(&hw.can.path)?;
        let iio = create_iio(hw, setup.make_fifo)?;
        let sensor = ImuSensor::new(&hw.imu);
        let vel_rng = ChaCha8Rng::seed_from_u64(hw.imu.seed ^ 0x0D21_7E00);
        let vel_noise = Normal::new(0.0, od.vel_noise_turns_s).expect("validated std");
        let nodes = [od.left_node, od.right_node];
        let axes =
            nodes.map(|n| Axis::new(n, od.torque_limit_nm, od.motor_kt_nm_per_a, od.watchdog_ns));
        let (mount, reversed) = motor_signs(hw);
        let summary = Summary {
            nodes,
            bitrate: hw.can.bitrate,
            on_stand: support == Support::WheelsOffGround,
            ..Summary::default()
        };
        let mut log = setup.log.then(|| HardwareLog {
            frames: Vec::with_capacity(PREALLOC_FRAMES),
            axes: Vec::with_capacity(1024),
            truth: Vec::with_capacity(PREALLOC_PERIODS),
        });
        let records = Vec::with_capacity((setup.steps as usize).min(PREALLOC_PERIODS));
        let plan = ShapedPlan::new(setup.scenario).map_err(|e| format!("[limits]: {e}"))?;

        let started_ns = monotonic_now_ns();
        let last_changes = axes.each_ref().map(|a| a.change());
        if let Some(log) = log.as_mut() {
            for change in last_changes {
                log.axes.push((started_ns, change));
            }
        }
        let held = support == Support::OnGround;
        Ok(Emulator {
            setup,
            robot: *plant.robot(),
            plant,
            support,
            bus,
            iio,
            sensor,
            vel_rng,
            vel_noise,
            nodes,
            axes,
            mount,
            reversed,
            summary,
            log,
            records,
            plan,
            rx_queue: VecDeque::with_capacity(QUEUE_FRAMES),
            tx_queue: VecDeque::with_capacity(QUEUE_FRAMES),
            started_ns,
            heartbeats: [Cadence::new(od.heartbeat_ns, started_ns); 2],
            encoders: [Cadence::new(od.encoder_ns, started_ns); 2],
            imu_cadence: Cadence::new(imu_interval_ns, started_ns),
            iio_poll: Cadence::new(IIO_POLL_NS, started_ns),
            error_fault: hw.faults.axis_error,
            cut_at: hw.faults.cut_bus_at_ns.map(|t| started_ns + t),
            last_changes,
            held,
            released_at_ns: if held { None } else { Some(started_ns) },
            step: 0,
        })
    }

    /// Periods until the run ends; whether `stop()` ended it.
    fn run_until_end(&mut self, stop: &dyn Fn() -> bool) -> bool {
        let period = self.setup.scenario.period_ns;
        let mut next = self.started_ns;
        loop {
            sleep_until_ns(next);
            if stop() {
                return true;
            }
            let now = monotonic_now_ns();
            next = (next + period).max(now + period / 2);
            if self.period(now).is_break() {
                return false;
            }
        }
    }

    /// One period, in the order the module's docs give.
    fn period(&mut self, now: u64) -> ControlFlow<()> {
        let cut = self.cut_at.is_some_and(|t| now >= t);
        let truth = self.plant.true_state();
        let readings = self.readings(&truth);
        self.receive_frames(now, cut);
        self.deliver_frames(now, &readings);
        self.fire_faults(now);
        self.watch_axes(now);
        self.queue_cyclic(now, &readings);
        self.send_frames(now, cut);
        // The hand lets go the first time both axes hold the robot.
        if self.held && self.axes.iter().all(Axis::closed_loop) {
            self.held = false;
            self.released_at_ns = Some(now);
            self.summary.held_s = (now - self.started_ns) as f64 * 1e-9;
        }
        let currents = self.apply_torques();
        self.write_imu(now, &truth);
        self.record(now, &truth, currents)
    }

    /// What the axes report this period.
    fn readings(&mut self, truth: &State) -> [Readings; 2] {
        let od = &self.setup.hardware.odrive;
        let robot = &self.robot;
        let turns = motor_turns(
            truth,
            robot.r,
            robot.d,
            od.gear_ratio,
            self.mount,
            self.held,
        );
        let cpr = f64::from(od.encoder_cpr);
        let mut readings = [Readings::default(); 2];
        let mut bus_current = [0.0; 2];
        for i in 0..2 {
            let omega = turns[i][1] * 2.0 * std::f64::consts::PI;
            bus_current[i] = self.axes[i].motor_torque_nm() * omega / od.bus_voltage_v;
        }
        let voltage = od.bus_voltage_v - BUS_RESISTANCE_OHM * (bus_current[0] + bus_current[1]);
        for i in 0..2 {
            readings[i] = Readings {
                pos_turns: ((turns[i][0] * cpr).round() / cpr) as f32,
                vel_turns_s: (turns[i][1] + self.vel_noise.sample(&mut self.vel_rng)) as f32,
                bus_voltage_v: voltage as f32,
                bus_current_a: bus_current[i] as f32,
            };
        }
        readings
    }

    /// Frames from the driver, into the latency queue towards the axes.
    fn receive_frames(&mut self, now: u64, cut: bool) {
        let latency = self.setup.hardware.can.latency_ns;
        while let Some(received) = self.bus.recv() {
            match received.map(|raw| CanFrame::from_raw(&raw)) {
                _ if cut => self.summary.frames_cut += 1,
                Ok(Ok(frame)) => {
                    if self.rx_queue.len() == QUEUE_FRAMES {
                        self.summary.frames_queue_full += 1;
                    } else {
                        self.rx_queue.push_back((now + latency, frame));
                    }
                }
                _ => self.summary.frames_bad += 1,
            }
        }
    }

    /// The frames whose latency has passed, to both axes; their answers queued.
    fn deliver_frames(&mut self, now: u64, readings: &[Readings; 2]) {
        let latency = self.setup.hardware.can.latency_ns;
        while self.rx_queue.front().is_some_and(|(due, _)| *due <= now) {
            let (_, frame) = self.rx_queue.pop_front().expect("checked");
            self.summary.bus_bits += u64::from(CanFrame::worst_case_bits(frame.len, frame.rtr));
            self.log_frame(now, false, frame);
            for (i, axis) in self.axes.iter_mut().enumerate() {
                let mut queue_full = false;
                let tx_queue = &mut self.tx_queue;
                axis.receive(&frame, now, &readings[i], &mut |answer| {
                    if tx_queue.len() == QUEUE_FRAMES {
                        queue_full = true;
                    } else {
                        tx_queue.push_back((now + latency, answer));
                    }
                });
                self.summary.frames_queue_full += u64::from(queue_full);
            }
        }
    }

    fn fire_faults(&mut self, now: u64) {
        if let Some(fault) = self.error_fault {
            if now >= self.started_ns + fault.at_ns {
                for axis in self.axes.iter_mut().filter(|a| a.node == fault.node) {
                    axis.fault(fault.code);
                }
                self.error_fault = None;
            }
        }
    }

    /// Watchdogs checked, and each axis's change of state or error logged.
    fn watch_axes(&mut self, now: u64) {
        for axis in self.axes.iter_mut() {
            axis.check_watchdog(now);
        }
        for (i, axis) in self.axes.iter().enumerate() {
            let change = axis.change();
            if change != self.last_changes[i] {
                self.last_changes[i] = change;
                if let Some(log) = self.log.as_mut() {
                    log.axes.push((now, change));
                }
            }
        }
    }

    /// The heartbeats and encoder estimates that are due.
    fn queue_cyclic(&mut self, now: u64, readings: &[Readings; 2]) {
        let latency = self.setup.hardware.can.latency_ns;
        let (nodes, axes, tx_queue) = (self.nodes, &self.axes, &mut self.tx_queue);
        for i in 0..2 {
            if self.heartbeats[i].due(now) && tx_queue.len() < QUEUE_FRAMES {
                tx_queue.push_back((now + latency, axes[i].heartbeat_message().encode(nodes[i])));
            }
            if self.encoders[i].due(now) && tx_queue.len() < QUEUE_FRAMES {
                let message = axes[i].encoder_message(&readings[i]);
                tx_queue.push_back((now + latency, message.encode(nodes[i])));
            }
        }
    }

    /// The frames from the axes whose latency has passed, to every driver end.
    fn send_frames(&mut self, now: u64, cut: bool) {
        while self.tx_queue.front().is_some_and(|(due, _)| *due <= now) {
            let (_, frame) = self.tx_queue.pop_front().expect("checked");
            if cut {
                self.summary.frames_cut += 1;
                continue;
            }
            self.summary.bus_bits += u64::from(CanFrame::worst_case_bits(frame.len, frame.rtr));
            if let Some(i) = self.nodes.iter().position(|n| *n == frame.node_id()) {
                self.summary.frames_tx[i] += 1;
            }
            self.summary.frames_undelivered += u64::from(self.bus.send(&frame));
            self.log_frame(now, true, frame);
        }
    }

    fn log_frame(&mut self, mono_ns: u64, tx: bool, frame: CanFrame) {
        if let Some(log) = self.log.as_mut() {
            log.frames.push(FrameRow { mono_ns, tx, frame });
        }
    }

    /// The wheels: equivalent currents i = wheel torque / K_m of the true robot, applied
    /// unless the robot is held.
    fn apply_torques(&mut self) -> WheelCurrents {
        let gear_ratio = self.setup.hardware.odrive.gear_ratio;
        let wheel_torque = [0, 1].map(|i| {
            gear_ratio * self.axes[i].motor_torque_nm() * self.mount[i] * self.reversed[i]
        });
        let currents = WheelCurrents {
            left_a: wheel_torque[0] / self.robot.k_m,
            right_a: wheel_torque[1] / self.robot.k_m,
        };
        if !self.held {
            self.plant.apply(currents);
        }
        currents
    }

    /// The IMU: body rates and specific force; held or on the stand the body is still.
    fn write_imu(&mut self, now: u64, truth: &State) {
        if self.iio_poll.due(now) {
            self.iio.poll();
        }
        if !self.imu_cadence.due(now) {
            return;
        }
        let (plant, robot) = (&self.plant, &self.robot);
        let height_m = self.setup.hardware.imu.height_m;
        let still = self.held || self.support == Support::WheelsOffGround;
        let body = if still {
            let mut at_rest = *truth;
            for i in [idx::X_DOT, idx::THETA_DOT, idx::PSI_DOT] {
                at_rest[i] = 0.0;
            }
            body_reading(&at_rest, [0.0; 3], height_m, robot.g)
        } else {
            let motor = plant.motor_currents(plant.active_command());
            let external = plant.external_force_at(plant.time_ns());
            let q_ddot = robot.accelerations(truth, [motor.left_a, motor.right_a], &external);
            body_reading(truth, q_ddot, height_m, robot.g)
        };
        let counts = self.sensor.sample(&body);
        if self.iio.enabled() {
            self.iio.push(&counts, now, realtime_now_ns());
        }
    }

    /// The truth logged, and once released the step recorded and the plant advanced; breaks
    /// when the robot fell or the steps are done.
    fn record(&mut self, now: u64, truth: &State, currents: WheelCurrents) -> ControlFlow<()> {
        let t_s = if self.held {
            f64::NAN
        } else {
            crate::timing::reference_time_s(self.step, self.setup.scenario.period_ns)
        };
        if let Some(log) = self.log.as_mut() {
            log.truth.push(TruthRow {
                mono_ns: now,
                t_s,
                state: *truth,
            });
        }
        if self.held {
            return ControlFlow::Continue(());
        }
        self.records.push(record_of(
            self.setup.scenario,
            &mut self.plan,
            self.step,
            truth,
            *truth,
            currents,
        ));
        if has_fallen(truth) {
            self.summary.fell_at_s = Some(t_s);
            return ControlFlow::Break(());
        }
        self.step += 1;
        if self.step >= self.setup.steps {
            return ControlFlow::Break(());
        }
        self.plant.advance_period();
        ControlFlow::Continue(())
    }

    /// The summary completed from the axes, the IMU and the clock.
    fn outcome(self, stopped: bool) -> Outcome {
        let mut summary = self.summary;
        let end_ns = monotonic_now_ns();
        summary.run_s = (end_ns - self.started_ns) as f64 * 1e-9;
        summary.released = self.released_at_ns.is_some();
        if self.held {
            summary.held_s = summary.run_s;
        }
        summary.plant_s = self.step as f64 * self.setup.scenario.period_ns as f64 * 1e-9;
        for (i, axis) in self.axes.iter().enumerate() {
            summary.frames_rx[i] = axis.frames_rx;
            summary.watchdog_trips[i] = axis.watchdog_trips;
            summary.final_states[i] = (axis.state(), axis.error());
        }
        summary.imu_written = self.iio.written;
        summary.imu_dropped = self.iio.dropped;
        summary.imu_superseded = self.iio.superseded;
        summary.imu_clipped = self.sensor.clipped;
        Outcome {
            records: self.records,
            log: self.log,
            summary,
            stopped,
        }
    }
}

fn command_name(cmd_id: u8) -> String {
    match Command::from_id(cmd_id) {
        Some(cmd) => format!("{cmd:?}"),
        None => format!("0x{cmd_id:02x}"),
    }
}

/// Writes `DIR/frames.csv`, `DIR/axes.csv` and `DIR/truth.csv`.
pub fn write_log(dir: &Path, log: &HardwareLog) -> Result<(), String> {
    std::fs::create_dir_all(dir)
        .map_err(|e| format!("--hardware-log {}: cannot create: {e}", dir.display()))?;
    let write = |name: &str, fill: &dyn Fn(&mut dyn Write) -> io::Result<()>| {
        let path = dir.join(name);
        let file = std::fs::File::create(&path)
            .map_err(|e| format!("{}: cannot create: {e}", path.display()))?;
        let mut out = io::BufWriter::new(file);
        fill(&mut out)
            .and_then(|()| out.flush())
            .map_err(|e| format!("{}: cannot write: {e}", path.display()))
    };
    write("frames.csv", &|out| {
        writeln!(out, "mono_ns,dir,node,cmd,rtr,data")?;
        let mut hex = String::with_capacity(16);
        for row in &log.frames {
            hex.clear();
            for b in row.frame.payload() {
                let _ = write!(hex, "{b:02x}");
            }
            writeln!(
                out,
                "{},{},{},{},{},{}",
                row.mono_ns,
                if row.tx { "tx" } else { "rx" },
                row.frame.node_id(),
                command_name(row.frame.cmd_id()),
                u8::from(row.frame.rtr),
                hex
            )?;
        }
        Ok(())
    })?;
    write("axes.csv", &|out| {
        writeln!(out, "mono_ns,node,state,error")?;
        for (mono_ns, change) in &log.axes {
            writeln!(
                out,
                "{mono_ns},{},{},{}",
                change.node,
                axis_state::name(change.state),
                axis_error::names(change.error)
            )?;
        }
        Ok(())
    })?;
    write("truth.csv", &|out| {
        writeln!(out, "{}", truth_log::HEADER)?;
        for row in &log.truth {
            let s = &row.state;
            writeln!(
                out,
                "{},{},{},{},{},{},{},{}",
                row.mono_ns, row.t_s, s[0], s[1], s[2], s[3], s[4], s[5]
            )?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_lines_are_single_spaced() {
        let summary = Summary {
            imu_superseded: true,
            ..Summary::default()
        };
        let lines = summary.lines();
        assert!(lines.contains(
            &"imu: another emulator re-created the IIO tree and FIFO on these paths; this one \
              stopped writing to them"
                .to_string()
        ));
        for line in &lines {
            assert!(!line.contains("  "), "{line:?}");
        }
    }
}
