//! `balance-plant --mode hardware` as the real driver sees it: this test is the driver, on
//! the userspace CAN bus with raw CAN Simple frames and on the IIO tree and FIFO. Each test
//! has its own directory, bus and IIO tree, so they run in parallel. Timing is asserted only
//! as invariants with generous margins: the machine is shared and loaded.

use std::fs::{File, OpenOptions};
use std::io::Read;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Process, Output, Stdio};
use std::time::{Duration, Instant};

use balance_odrive::can_bus::{BusError, CanBus, UnixCanBus};
use balance_odrive::can_simple::{axis_error, axis_state, request, CanFrame, Command, Message};

mod common;
use common::config;

fn scratch(name: &str) -> PathBuf {
    common::scratch(&format!("hw-{name}"))
}

/// The shipped hardware file with this test's paths, `encoder_rate_ms`, ODrive's default
/// heartbeat and `extra` appended.
fn hardware_file(dir: &Path, encoder_rate_ms: u32, extra: &str) -> PathBuf {
    let shipped = std::fs::read_to_string(config("hardware/emulated.toml")).unwrap();
    let mut text = String::new();
    for line in shipped.lines() {
        let key = line.split('=').next().unwrap_or("").trim();
        let replaced = match key {
            "path" => format!("path = \"{}\"", dir.join("can.sock").display()),
            "dir" => format!("dir = \"{}\"", dir.join("iio").display()),
            "buffer" => format!("buffer = \"{}\"", dir.join("iio-buffer").display()),
            "encoder_rate_ms" => format!("encoder_rate_ms = {encoder_rate_ms}"),
            // The firmware's default cadence, which these tests check (the shipped file has
            // the 10 ms a balancing robot's driver needs).
            "heartbeat_rate_ms" => "heartbeat_rate_ms = 100".to_string(),
            _ => line.to_string(),
        };
        text.push_str(&replaced);
        text.push('\n');
    }
    text.push_str(extra);
    let path = dir.join("hardware.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// short.toml leaning `theta` rad at the start.
fn scenario_file(dir: &Path, theta: f64) -> PathBuf {
    let mut text = std::fs::read_to_string(config("scenarios/short.toml")).unwrap();
    text.push_str(&format!("\n[initial]\ntheta = {theta}\n"));
    let path = dir.join("scenario.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn start(dir: &Path, hardware: &Path, scenario: &Path, extra: &[&str]) -> Child {
    Process::new(env!("CARGO_BIN_EXE_balance-plant"))
        .args(["--mode", "hardware", "--hardware"])
        .arg(hardware)
        .arg("--scenario")
        .arg(scenario)
        .arg("--out")
        .arg(dir.join("trajectory.csv"))
        .arg("--hardware-log")
        .arg(dir.join("log"))
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("balance-plant starts")
}

/// The emulator with its wheels off the ground (nothing falls), for longer than a test takes.
fn start_on_the_stand(dir: &Path, hardware: &Path, scenario: &Path) -> Child {
    start(
        dir,
        hardware,
        scenario,
        &["--wheels-off-ground", "--duration", "120"],
    )
}

/// SIGTERM, then everything it printed.
fn finish(child: Child) -> Output {
    let pid = child.id().to_string();
    let _ = Process::new("kill").args(["-TERM", &pid]).status();
    child.wait_with_output().unwrap()
}

fn csv(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

/// The driver's end: raw frames, everything received kept with its arrival.
struct Driver {
    bus: UnixCanBus,
    got: Vec<(Instant, CanFrame)>,
}

impl Driver {
    fn connect(dir: &Path) -> Driver {
        let bus = UnixCanBus::connect(&dir.join("can.sock")).unwrap();
        let mut driver = Driver {
            bus,
            got: Vec::new(),
        };
        // The emulator answers the ends it heard from: say something (a request, which is
        // harmless) until the bus exists.
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            match driver.bus.send(&request(0, Command::Heartbeat)) {
                Ok(()) => break,
                Err(BusError::Down { .. }) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                Err(e) => panic!("{e}"),
            }
        }
        driver
    }

    fn send(&mut self, node: u8, message: Message) {
        self.send_frame(message.encode(node));
    }

    fn send_frame(&mut self, frame: CanFrame) {
        // A full queue on a loaded machine: try again shortly.
        for _ in 0..100 {
            match self.bus.send(&frame) {
                Ok(()) => return,
                Err(BusError::QueueFull { .. }) => {
                    self.pump(Duration::from_millis(1));
                }
                Err(e) => panic!("{e}"),
            }
        }
        panic!("the bus never took {frame:?}");
    }

    /// Receives for `how_long`.
    fn pump(&mut self, how_long: Duration) {
        let until = Instant::now() + how_long;
        loop {
            while let Some(frame) = self.bus.try_recv().unwrap() {
                self.got.push((Instant::now(), frame));
            }
            if Instant::now() >= until {
                return;
            }
            std::thread::sleep(Duration::from_micros(500));
        }
    }

    /// The first answer of `node` to a request (RTR) for `command` sent now that `pick`
    /// accepts, within 10 s.
    fn answer<T>(&mut self, node: u8, command: Command, pick: impl Fn(Message) -> Option<T>) -> T {
        let from = self.got.len();
        self.send_frame(request(node, command));
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            self.pump(Duration::from_millis(2));
            let answer =
                self.got[from..]
                    .iter()
                    .find_map(|(_, frame)| match Message::decode(frame) {
                        Ok((n, message)) if n == node => pick(message),
                        _ => None,
                    });
            if let Some(answer) = answer {
                return answer;
            }
        }
        panic!("node {node} sent no {command:?}");
    }

    /// The next heartbeat of `node` after now (asked for by RTR), as (error, state).
    fn heartbeat(&mut self, node: u8) -> (u32, u32) {
        self.answer(node, Command::Heartbeat, |message| match message {
            Message::Heartbeat {
                axis_error,
                axis_state,
                ..
            } => Some((axis_error, axis_state)),
            _ => None,
        })
    }

    fn iq(&mut self, node: u8) -> f32 {
        self.answer(node, Command::GetIq, |message| match message {
            Message::Iq { setpoint_a, .. } => Some(setpoint_a),
            _ => None,
        })
    }

    fn arm(&mut self, node: u8) {
        self.send(
            node,
            Message::SetControllerMode {
                control_mode: 1,
                input_mode: 1,
            },
        );
        self.send(node, Message::SetAxisState { requested_state: 8 });
    }
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Heartbeats about every 100 ms, IDLE without error.
fn check_heartbeats_every_100_ms(d: &mut Driver) {
    d.pump(Duration::from_millis(1000));
    let beats: Vec<Instant> = d
        .got
        .iter()
        .filter(|(_, f)| f.id == Command::Heartbeat.id_for(0) && !f.rtr)
        .map(|(t, _)| *t)
        .collect();
    assert!(
        (5..=13).contains(&beats.len()),
        "{} heartbeats of node 0 in 1 s",
        beats.len()
    );
    assert_eq!(d.heartbeat(0), (0, axis_state::IDLE));
    assert_eq!(d.heartbeat(1), (0, axis_state::IDLE));
}

/// From the logs: each trip came between the timeout and the timeout + 200 ms after the last
/// frame the axis received.
fn check_each_trip_followed_the_timeout(dir: &Path) {
    let frames = csv(&dir.join("log/frames.csv"));
    let axes = csv(&dir.join("log/axes.csv"));
    let trips: Vec<(u64, String)> = axes
        .iter()
        .filter(|r| r[3] == "WATCHDOG_TIMER_EXPIRED")
        .map(|r| (r[0].parse().unwrap(), r[1].clone()))
        .collect();
    assert!(trips.len() >= 2, "{axes:?}");
    let mut seen = [false; 2];
    for (tripped_ns, node) in &trips {
        let last_rx: u64 = frames
            .iter()
            .filter(|r| r[1] == "rx" && &r[2] == node)
            .map(|r| r[0].parse::<u64>().unwrap())
            .filter(|t| t < tripped_ns)
            .max()
            .unwrap();
        let silent_ms = (tripped_ns - last_rx) as f64 / 1e6;
        assert!(
            (50.0..=250.0).contains(&silent_ms),
            "node {node} tripped after {silent_ms} ms of silence"
        );
        seen[node.parse::<usize>().unwrap()] = true;
    }
    assert_eq!(seen, [true, true]);
    for row in &frames {
        assert!(row[1] == "rx" || row[1] == "tx");
        assert!(row[4] == "0" || row[4] == "1");
    }
}

/// The axes' firmware semantics over the bus, on the stand (no hold, no fall).
#[test]
fn axes_follow_the_odrive_semantics_on_the_bus() {
    let dir = scratch("axes");
    let hardware = hardware_file(&dir, 10, "");
    let scenario = scenario_file(&dir, 0.0);
    let child = start_on_the_stand(&dir, &hardware, &scenario);
    let mut d = Driver::connect(&dir);

    check_heartbeats_every_100_ms(&mut d);

    // Torque only in closed loop with torque control.
    d.send(0, Message::SetInputTorque { torque_nm: 0.5 });
    assert_eq!(d.iq(0), 0.0, "idle: no torque");
    d.arm(0);
    d.arm(1);
    assert_eq!(d.heartbeat(0).1, axis_state::CLOSED_LOOP_CONTROL);
    assert_eq!(d.iq(0), 0.0, "entering closed loop zeroes the input");
    d.send(0, Message::SetInputTorque { torque_nm: 0.5 });
    assert_eq!(d.iq(0), 0.5, "Kt = 1 N·m/A");

    // The trap: RTR polls alone keep node 0 armed, while node 1, sent nothing, trips.
    let polled_until = Instant::now() + Duration::from_millis(400);
    while Instant::now() < polled_until {
        d.send_frame(request(0, Command::EncoderEstimates));
        d.pump(Duration::from_millis(10));
    }
    let (error0, state0) = d.heartbeat(0);
    assert_eq!((error0, state0), (0, axis_state::CLOSED_LOOP_CONTROL));
    let (error1, state1) = d.heartbeat(1);
    assert_eq!(error1, axis_error::WATCHDOG_TIMER_EXPIRED);
    assert_eq!(state1, axis_state::IDLE);

    // The wheel driven with 0.5 N·m on the stand turns forward.
    d.pump(Duration::from_millis(50));
    let last_velocity = d
        .got
        .iter()
        .rev()
        .find_map(|(_, f)| match Message::decode(f) {
            Ok((0, Message::EncoderEstimates { vel_turns_s, .. })) => Some(vel_turns_s),
            _ => None,
        })
        .unwrap();
    assert!(last_velocity > 0.5, "left wheel at {last_velocity} turns/s");

    // Silence trips node 0 too.
    std::thread::sleep(Duration::from_millis(300));
    d.pump(Duration::from_millis(5));
    assert_eq!(
        d.heartbeat(0),
        (axis_error::WATCHDOG_TIMER_EXPIRED, axis_state::IDLE)
    );

    // Latched until Clear_Errors; closed loop refused meanwhile.
    d.send(1, Message::SetAxisState { requested_state: 8 });
    assert_eq!(
        d.heartbeat(1),
        (axis_error::WATCHDOG_TIMER_EXPIRED, axis_state::IDLE)
    );
    d.send(1, Message::ClearErrors { identify: false });
    assert_eq!(d.heartbeat(1), (0, axis_state::IDLE));
    d.send(1, Message::SetAxisState { requested_state: 8 });
    assert_eq!(d.heartbeat(1), (0, axis_state::CLOSED_LOOP_CONTROL));
    d.send(1, Message::Estop);
    assert_eq!(
        d.heartbeat(1),
        (axis_error::ESTOP_REQUESTED, axis_state::IDLE)
    );

    let out = finish(child);
    assert_eq!(out.status.code(), Some(143), "{}", text(&out.stderr));
    let stderr = text(&out.stderr);
    assert!(stderr.contains("watchdog trips"), "{stderr}");

    check_each_trip_followed_the_timeout(&dir);
}

fn read_trimmed(path: &Path) -> String {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .trim()
        .to_owned()
}

/// The tree per Documentation/ABI/testing/sysfs-bus-iio, then configured as a driver does:
/// every channel on, monotonic stamps, a 256-record buffer. The accelerometer's scale.
fn check_and_configure_iio_tree(dev: &Path) -> f64 {
    assert_eq!(read_trimmed(&dev.join("name")), "icm42688-emulated");
    let accel_scale: f64 = read_trimmed(&dev.join("in_accel_scale")).parse().unwrap();
    let gyro_scale: f64 = read_trimmed(&dev.join("in_anglvel_scale")).parse().unwrap();
    assert!(accel_scale > 0.0 && gyro_scale > 0.0);
    assert_eq!(read_trimmed(&dev.join("sampling_frequency")), "1000");
    assert_eq!(
        read_trimmed(&dev.join("current_timestamp_clock")),
        "realtime"
    );
    let scan = dev.join("scan_elements");
    let mut index = Vec::new();
    for (name, kind) in [
        ("in_accel_x", "le:s16/16>>0"),
        ("in_accel_y", "le:s16/16>>0"),
        ("in_accel_z", "le:s16/16>>0"),
        ("in_anglvel_x", "le:s16/16>>0"),
        ("in_anglvel_y", "le:s16/16>>0"),
        ("in_anglvel_z", "le:s16/16>>0"),
        ("in_timestamp", "le:s64/64>>0"),
    ] {
        assert_eq!(read_trimmed(&scan.join(format!("{name}_type"))), kind);
        assert_eq!(read_trimmed(&scan.join(format!("{name}_en"))), "0");
        index.push(read_trimmed(&scan.join(format!("{name}_index"))));
        std::fs::write(scan.join(format!("{name}_en")), "1\n").unwrap();
    }
    assert_eq!(index, ["0", "1", "2", "3", "4", "5", "6"]);
    std::fs::write(dev.join("current_timestamp_clock"), "monotonic\n").unwrap();
    std::fs::write(dev.join("buffer/length"), "256\n").unwrap();
    accel_scale
}

/// A reader on the FIFO, then enable: 24-byte records at about 1 kHz, stamped on
/// CLOCK_MONOTONIC, measuring gravity at pitch `theta`. The reader stays open for the rest
/// of the run, as a driver's would.
fn check_imu_stream(dir: &Path, dev: &Path, accel_scale: f64, theta: f64) -> File {
    let mut fifo = OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(dir.join("iio-buffer"))
        .unwrap();
    std::fs::write(dev.join("buffer/enable"), "1\n").unwrap();
    let mut bytes = Vec::new();
    let mut chunk = [0u8; 4096];
    let started = Instant::now();
    let mut first_data = None;
    while started.elapsed() < Duration::from_millis(1500) {
        match fifo.read(&mut chunk) {
            Ok(n) if n > 0 => {
                first_data.get_or_insert_with(Instant::now);
                bytes.extend_from_slice(&chunk[..n]);
            }
            _ => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    let streamed_s = first_data.expect("no IMU data").elapsed().as_secs_f64();
    assert_eq!(bytes.len() % 24, 0, "whole records");
    let records: Vec<&[u8]> = bytes.chunks(24).collect();
    let rate = records.len() as f64 / streamed_s;
    assert!(
        (300.0..=1300.0).contains(&rate),
        "{} records in {streamed_s} s",
        records.len()
    );
    let now_ns = balance_client::clock::monotonic_now_ns() as i64;
    let mut last_stamp = 0;
    let (mut sum_x, mut sum_z) = (0.0, 0.0);
    for r in &records {
        let s16 = |i: usize| f64::from(i16::from_le_bytes([r[2 * i], r[2 * i + 1]]));
        sum_x += s16(0) * accel_scale;
        sum_z += s16(2) * accel_scale;
        let stamp = i64::from_le_bytes(r[16..24].try_into().unwrap());
        assert!(stamp > last_stamp, "stamps increase");
        assert!(now_ns - stamp < 5_000_000_000, "CLOCK_MONOTONIC stamps");
        last_stamp = stamp;
        assert_eq!(&r[12..16], &[0, 0, 0, 0], "padding");
    }
    let n = records.len() as f64;
    let g = 9.81;
    assert!((sum_z / n - g * theta.cos()).abs() < 0.2, "z {}", sum_z / n);
    assert!((sum_x / n + g * theta.sin()).abs() < 0.2, "x {}", sum_x / n);
    fifo
}

/// The truth: NaN plant time while held, then from 0 on; the trajectory from the release,
/// which arming node 0 alone did not cause.
fn check_the_release_in_the_logs(dir: &Path) {
    let truth = csv(&dir.join("log/truth.csv"));
    let held: Vec<&Vec<String>> = truth.iter().filter(|r| r[1] == "NaN").collect();
    assert!(held.len() > 300, "{} held rows", held.len());
    assert!(
        held.iter().all(|r| r[4] == held[0][4]),
        "theta constant while held"
    );
    let released: Vec<&Vec<String>> = truth.iter().filter(|r| r[1] != "NaN").collect();
    assert_eq!(released[0][1], "0");
    let trajectory = csv(&dir.join("trajectory.csv"));
    assert_eq!(trajectory.len(), released.len());
    let last_theta: f64 = trajectory.last().unwrap()[3].parse().unwrap();
    assert!(
        last_theta > std::f64::consts::FRAC_PI_2,
        "fell forward: {last_theta}"
    );
    // Arming node 0 alone did not release it.
    let axes = csv(&dir.join("log/axes.csv"));
    let node0_armed: u64 = axes
        .iter()
        .find(|r| r[1] == "0" && r[2] == "CLOSED_LOOP_CONTROL")
        .unwrap()[0]
        .parse()
        .unwrap();
    let release_ns: u64 = released[0][0].parse().unwrap();
    assert!(release_ns > node0_armed + 100_000_000);
}

/// The IIO tree and FIFO as a driver reads them, and the hold until both axes are armed.
#[test]
fn the_imu_streams_while_held_and_the_robot_is_released_when_armed() {
    let dir = scratch("imu");
    let hardware = hardware_file(&dir, 1, "");
    let theta = 0.05;
    let scenario = scenario_file(&dir, theta);
    let child = start(&dir, &hardware, &scenario, &["--duration", "30"]);
    let dev = dir.join("iio/iio:device0");
    let deadline = Instant::now() + Duration::from_secs(30);
    while !dev.join("scan_elements/in_timestamp_type").exists() {
        assert!(Instant::now() < deadline, "no IIO tree");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(50));

    let accel_scale = check_and_configure_iio_tree(&dev);

    let _fifo = check_imu_stream(&dir, &dev, accel_scale, theta);

    // Held: no plant time passes, the encoders stand still.
    let mut d = Driver::connect(&dir);
    d.pump(Duration::from_millis(300));
    let positions: Vec<f32> = d
        .got
        .iter()
        .filter_map(|(_, f)| match Message::decode(f) {
            Ok((0, Message::EncoderEstimates { pos_turns, .. })) => Some(pos_turns),
            _ => None,
        })
        .collect();
    assert!(positions.len() > 20, "{} encoder frames", positions.len());
    assert!(positions.windows(2).all(|w| w[0] == w[1]), "held still");

    // One axis armed is not enough; both are, and the robot falls on zero torque.
    d.arm(0);
    for _ in 0..30 {
        d.send(0, Message::SetInputTorque { torque_nm: 0.0 });
        d.pump(Duration::from_millis(5));
    }
    assert_eq!(d.heartbeat(0).1, axis_state::CLOSED_LOOP_CONTROL);
    d.arm(1);
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut child = child;
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break Some(status);
        }
        // The emulator ends when the robot falls, and its bus goes with it.
        for node in [0, 1] {
            let _ = d
                .bus
                .send(&Message::SetInputTorque { torque_nm: 0.0 }.encode(node));
        }
        std::thread::sleep(Duration::from_millis(5));
        while let Ok(Some(_)) = d.bus.try_recv() {}
        if Instant::now() > deadline {
            break None;
        }
    };
    let out = match status {
        Some(_) => child.wait_with_output().unwrap(),
        None => finish(child),
    };
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("FELL"), "{stderr}");

    check_the_release_in_the_logs(&dir);
}

/// `[faults]`: a motor wired backwards, a latched DRV_FAULT, then the cable pulled.
#[test]
fn injected_faults_act_as_the_file_says() {
    let dir = scratch("faults");
    let hardware = hardware_file(
        &dir,
        10,
        "[faults]\nreversed_motor = \"left\"\naxis_error_at_s = 1.0\naxis_error_node = 1\n\
         axis_error_code = 0x20\ncut_bus_at_s = 2.5\n",
    );
    let scenario = scenario_file(&dir, 0.0);
    let spawned = Instant::now();
    let child = start_on_the_stand(&dir, &hardware, &scenario);
    let mut d = Driver::connect(&dir);
    d.arm(0);
    d.arm(1);
    // The left motor pushes forward and its wheel turns backwards; its encoder says so.
    let mut velocity = 0.0;
    let until = Instant::now() + Duration::from_millis(300);
    while Instant::now() < until {
        d.send(0, Message::SetInputTorque { torque_nm: 0.5 });
        d.send(1, Message::SetInputTorque { torque_nm: 0.0 });
        d.pump(Duration::from_millis(10));
    }
    for (_, f) in d.got.iter().rev() {
        if let Ok((0, Message::EncoderEstimates { vel_turns_s, .. })) = Message::decode(f) {
            velocity = vel_turns_s;
            break;
        }
    }
    assert!(velocity < -0.5, "reversed left wheel at {velocity} turns/s");

    // DRV_FAULT latches on node 1 at 1 s (never before), and refuses closed loop.
    let deadline = Instant::now() + Duration::from_secs(15);
    loop {
        d.send(0, Message::SetInputTorque { torque_nm: 0.0 });
        let (error, state) = d.heartbeat(1);
        if error == axis_error::DRV_FAULT {
            assert_eq!(state, axis_state::IDLE);
            assert!(spawned.elapsed() >= Duration::from_secs(1));
            break;
        }
        assert!(Instant::now() < deadline, "no DRV_FAULT");
        d.pump(Duration::from_millis(10));
    }
    d.send(1, Message::SetAxisState { requested_state: 8 });
    assert_eq!(d.heartbeat(1), (axis_error::DRV_FAULT, axis_state::IDLE));

    // At 2.5 s the bus goes silent both ways, whatever the driver sends.
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut last_heard = Instant::now();
    loop {
        let before = d.got.len();
        let _ = d
            .bus
            .send(&Message::SetInputTorque { torque_nm: 0.0 }.encode(0));
        d.pump(Duration::from_millis(10));
        if d.got.len() > before {
            last_heard = Instant::now();
        } else if last_heard.elapsed() > Duration::from_millis(400) {
            break;
        }
        assert!(Instant::now() < deadline, "the bus never went silent");
    }
    assert!(spawned.elapsed() >= Duration::from_millis(2500));
    let out = finish(child);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(143), "{stderr}");
    assert!(!stderr.contains(" 0 frames lost to the cut"), "{stderr}");
    // Cut off from its driver, node 0's watchdog idled it.
    let axes = csv(&dir.join("log/axes.csv"));
    assert!(
        axes.iter()
            .any(|r| r[1] == "0" && r[3] == "WATCHDOG_TIMER_EXPIRED"),
        "{axes:?}"
    );
    assert!(axes.iter().any(|r| r[1] == "1" && r[3] == "DRV_FAULT"));
}
