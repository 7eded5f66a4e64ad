//! The loop a motor-driver integrator copies: read sensors → publish state → apply the
//! newest valid command, at 1 kHz. The sensor and motor here are fakes so it runs anywhere:
//!
//! ```text
//! cargo run -p balance-client --example motor_driver -- --robot-name NAME --seconds 2
//! cargo run -p balance-client --example motor_driver -- --rt-priority 70 --cpu 1
//! ```
//!
//! Without a daemon every cycle applies zero current (`never received`); with one, cycles
//! get fresh commands. Replace `FakeSensor` and `FakeMotors` with your hardware.
//!
//! A real driver's loop is as time-critical as the daemon's: a state published late is a
//! command computed late. `--rt-priority` runs the same real-time setup as the daemon's control
//! thread (`balance_client::rt`: mlockall, pinning to `--cpu`, SCHED_FIFO, stack pre-fault) and
//! prints what each step did or why it failed; `--rt-required` makes a failure fatal.

use balance_client::clock::monotonic_now_ns;
use balance_client::rt::{setup_realtime, RtSettings};
use balance_client::{CommandSource, Driver, IpcSettings, StateReading};
use std::process::ExitCode;
use std::time::Duration;

const PERIOD_NS: u64 = 1_000_000; // 1 kHz

const USAGE: &str = "\
usage: motor_driver [OPTIONS]

  --robot-name NAME     robot whose daemon to serve (default demo)
  --seconds S           how long to run, seconds (default 2)
  --ipc-prefix PREFIX   iceoryx2 file prefix; must match the daemon's ipc.prefix
  --rt-priority N       real-time setup: mlockall, stack pre-fault and SCHED_FIFO N (1..=99);
                        without it the loop runs at normal priority
  --cpu N               with --rt-priority: pin the loop to CPU N
  --rt-required         with --rt-priority: exit if any real-time step fails
  --help                print this";

fn main() -> ExitCode {
    // A full /dev/shm kills a process with SIGBUS; say so instead of dying silently.
    balance_client::install_sigbus_report("motor_driver");
    // Errors print with Display, one readable line, not main's default Debug dump.
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("motor_driver: {error}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut robot = String::from("demo");
    let mut seconds = 2.0_f64;
    let mut ipc = IpcSettings::default();
    let mut rt_priority: Option<u8> = None;
    let mut cpu: Option<usize> = None;
    let mut rt_required = false;
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = || args.next().ok_or(format!("{arg} needs a value"));
        match arg.as_str() {
            "--robot-name" => robot = value()?,
            "--seconds" => seconds = value()?.parse()?,
            "--ipc-prefix" => ipc.prefix = value()?,
            "--rt-priority" => {
                let text = value()?;
                match text.parse::<u8>() {
                    Ok(n @ 1..=99) => rt_priority = Some(n),
                    _ => return Err(format!("--rt-priority {text}: allowed 1..=99").into()),
                }
            }
            "--cpu" => {
                let text = value()?;
                let n = text
                    .parse()
                    .map_err(|_| format!("--cpu {text}: not a CPU number"))?;
                cpu = Some(n);
            }
            "--rt-required" => rt_required = true,
            "--help" | "-h" => {
                println!("{USAGE}");
                return Ok(());
            }
            other => return Err(format!("unknown argument {other:?}\n{USAGE}").into()),
        }
    }

    // Real-time setup before connecting, as the daemon's control thread does, so that the
    // memory iceoryx2 maps is locked too. The loop below runs on this thread, which is why
    // the setup runs here and not on a helper thread.
    let _rt = match rt_priority {
        Some(priority) => {
            let settings = RtSettings {
                cpu,
                priority,
                required: rt_required,
                ..RtSettings::default()
            };
            // Every step's line either way, then (if required and one failed) the error.
            let report = setup_realtime(&settings).inspect_err(|error| {
                error.report.print_to_stderr();
            })?;
            report.print_to_stderr();
            Some(report)
        }
        None if cpu.is_some() || rt_required => {
            return Err("--cpu and --rt-required need --rt-priority".into());
        }
        None => {
            eprintln!("motor_driver: real-time setup off (--rt-priority N turns it on)");
            None
        }
    };

    // Connect once, before the loop. The default 20 ms command timeout is the watchdog:
    // if the daemon dies, latest_command() returns zero current after 20 ms.
    let mut driver = Driver::builder(&robot).ipc(ipc).create()?;
    let mut sensor = FakeSensor::default();
    let mut motors = FakeMotors::default();
    let mut counts = [0u64; 5]; // indexed like `source_index`

    let cycles = (seconds * 1e9 / PERIOD_NS as f64) as u64;
    let mut next_wake_ns = monotonic_now_ns();
    for _ in 0..cycles {
        // 1. Read the sensors, 2. publish at once so the stamp is the sensing time.
        let reading = sensor.read();
        driver.publish_state(&reading)?;

        // 3. Apply what the watchdog allows: the newest fresh command, else zero current.
        //    (A real driver can also wait briefly for the answer to this sample with
        //    `driver.wait_command_answering(seq, timeout)` before deciding.)
        let view = driver.latest_command();
        let (left_a, right_a) = view.currents_a();
        motors.apply(left_a, right_a);
        counts[source_index(view.source)] += 1;

        // Pace on absolute deadlines so sleep overshoot does not accumulate.
        next_wake_ns += PERIOD_NS;
        let now = monotonic_now_ns();
        if next_wake_ns > now {
            std::thread::sleep(Duration::from_nanos(next_wake_ns - now));
        }
    }

    println!(
        "{cycles} cycles for robot {robot}: {} fresh, {} timed out, {} never received, \
         {} non-finite, {} other session; last current applied {:?} A",
        counts[0], counts[1], counts[4], counts[2], counts[3], motors.last_a
    );
    Ok(())
}

fn source_index(source: CommandSource) -> usize {
    match source {
        CommandSource::Fresh => 0,
        CommandSource::TimedOut => 1,
        CommandSource::NonFinite => 2,
        CommandSource::OtherSession => 3,
        CommandSource::NeverReceived => 4,
    }
}

/// Stands in for encoders and an IMU: a robot wobbling gently in place.
#[derive(Default)]
struct FakeSensor {
    t_s: f64,
}

impl FakeSensor {
    fn read(&mut self) -> StateReading {
        self.t_s += PERIOD_NS as f64 * 1e-9;
        let w = 2.0 * std::f64::consts::PI * 0.5; // 0.5 Hz wobble
        StateReading {
            pitch_rad: 0.02 * (w * self.t_s).sin(),
            pitch_rate_rad_s: 0.02 * w * (w * self.t_s).cos(),
            ..StateReading::default()
        }
    }
}

/// Stands in for the motor controllers.
#[derive(Default)]
struct FakeMotors {
    last_a: (f64, f64),
}

impl FakeMotors {
    fn apply(&mut self, left_a: f64, right_a: f64) {
        self.last_a = (left_a, right_a);
    }
}
