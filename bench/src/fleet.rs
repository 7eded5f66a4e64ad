//! The fleet row: what `balance-zenoh` costs the robot, and how late its data reaches a desk.
//!
//! Two runs of the event product row's pair, one after the other on the same CPUs: one with
//! no bridge (relay off), one with `balance-zenoh` publishing every cycle (`--state-hz 1000`,
//! the worst case) to a zenoh subscriber in this process over loopback TCP (relay on). The
//! bridge runs at normal priority on the plant side's CPU, as its unit runs it off the control
//! thread's CPU. Measured:
//! - end to end from the daemon's stamp (a cycle's command publish, `CLOCK_MONOTONIC`, in the
//!   sample's attachment) to the subscriber's callback, on the same host: the trace's
//!   batching (a batch is at most 20 ms old when the stats thread sends it), the bridge's
//!   read and queue, and zenoh's hop;
//! - the bridge's CPU time over its life as a share of one core;
//! - the control loop's end-to-end p99 and deadline misses with the relay on against off.

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use balance_client::clock::monotonic_now_ns;
use balance_client::fleet::{self, FleetKeys, SampleStamp};
use balance_foxglove::fleet_session::{self, Role, SessionArgs};
use balanced::stats::{Stage, StageLatency};
use hdrhistogram::Histogram;
use zenoh::Wait;

use crate::hist::{new_histogram, percentiles, record};
use crate::procs::{output_file, Guard, Namespace};
use crate::product::{Binaries, PairRun};

/// The control loop in one of the two runs.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopSide {
    /// Cycles the daemon ran.
    pub cycles: u64,
    /// Cycles over the deadline budget.
    pub deadline_misses: u64,
    /// Sample stamp → command published, ns.
    pub end_to_end: StageLatency,
}

impl LoopSide {
    fn of(run: &PairRun) -> LoopSide {
        LoopSide {
            cycles: run.report.counters.cycles,
            deadline_misses: run.report.counters.deadline_misses,
            end_to_end: run.report.stage(Stage::EndToEnd),
        }
    }

    /// Misses per cycle.
    pub fn miss_rate(&self) -> f64 {
        self.deadline_misses as f64 / self.cycles.max(1) as f64
    }
}

/// What the fleet row measured.
#[derive(Debug, Clone)]
pub struct FleetRun {
    /// The loop without a bridge.
    pub off: LoopSide,
    /// The loop with the bridge publishing every cycle.
    pub on: LoopSide,
    /// Daemon stamp → zenoh subscriber, ns, one value per cycle received.
    pub relay: Histogram<u64>,
    /// Cycles the subscriber received.
    pub received: u64,
    /// The bridge's CPU time over its life, share of one core; `None` if unreadable.
    pub relay_cpu: Option<f64>,
}

impl FleetRun {
    /// The relay's latency percentiles (p50, p90, p99, p99.9, p99.99, max), ns.
    pub fn relay_percentiles(&self) -> Option<[u64; 6]> {
        percentiles(&self.relay)
    }

    /// The goal, "no measurable change": with the relay on, the loop's end-to-end p99 is
    /// within 10 % (plus 5 µs of timer granularity) of the run without it, and its miss rate
    /// within 1 in 10 000 cycles of it.
    pub fn no_measurable_change(&self) -> bool {
        let (off, on) = (self.off.end_to_end.p99, self.on.end_to_end.p99);
        let p99_ok = u128::from(on) * 10 <= u128::from(off) * 11 + 50_000;
        let misses_ok = self.on.miss_rate() <= self.off.miss_rate() + 1e-4;
        p99_ok && misses_ok
    }
}

/// Runs the row; `pair` runs the event product row's pair in `ns` (the suite's own runner),
/// `logs` gets the bridge's output.
pub fn run_fleet(
    bins: &Binaries,
    logs: &Path,
    plant_cpu: Option<usize>,
    pair: &mut dyn FnMut(&Namespace, &str) -> Result<PairRun, String>,
) -> Result<FleetRun, String> {
    if !bins.zenoh.is_file() {
        return Err(format!(
            "not run: {} is missing (cargo build --release --bin balance-zenoh)",
            bins.zenoh.display()
        ));
    }
    let off_ns = Namespace::new("fleet-off").map_err(|e| e.to_string())?;
    let off = pair(&off_ns, "fleet-off")?;

    let ns = Namespace::new("fleet-on").map_err(|e| e.to_string())?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map_err(|e| format!("no free loopback port: {e}"))?
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut cmd = std::process::Command::new(&bins.zenoh);
    cmd.args(["--robot-name", &ns.robot, "--ipc-prefix", &ns.prefix])
        .args(["--listen", &endpoint, "--state-hz", "1000"])
        .stdout(output_file(&ns.path("bridge.out")).map_err(|e| e.to_string())?)
        .stderr(output_file(&ns.path("bridge.err")).map_err(|e| e.to_string())?);
    let cpus = plant_cpu.map(|c| vec![c]);
    let spawned = Instant::now();
    let mut bridge = Guard::spawn(&mut cmd, "balance-zenoh", cpus.as_deref())
        .map_err(|e| format!("cannot start {}: {e}", bins.zenoh.display()))?;
    let (session, latency) = subscribe(&endpoint, &ns.robot)?;
    let on = pair(&ns, "fleet-on");
    let relay_cpu =
        process_cpu_ns(bridge.pid()).map(|ns| ns as f64 / spawned.elapsed().as_nanos() as f64);
    let _ = bridge.terminate(Duration::from_secs(5));
    let _ = std::fs::copy(ns.path("bridge.err"), logs.with_extension("bridge.txt"));
    drop(session);
    let on = on?;
    let relay = latency.lock().unwrap_or_else(|e| e.into_inner()).clone();
    Ok(FleetRun {
        off: LoopSide::of(&off),
        on: LoopSide::of(&on),
        received: relay.len(),
        relay,
        relay_cpu,
    })
}

/// The relay latencies a subscriber's callback records, ns.
type SharedHistogram = Arc<Mutex<Histogram<u64>>>;

/// A desk's subscriber to the robot's state, timing each sample from its stamp.
fn subscribe(endpoint: &str, robot: &str) -> Result<(zenoh::Session, SharedHistogram), String> {
    let args = SessionArgs {
        connect: vec![endpoint.to_owned()],
        ..SessionArgs::default()
    };
    let mut config = fleet_session::config(&args, Role::Desk)?;
    // The bridge is started just before: wait for it rather than fail.
    config
        .insert_json5("connect/timeout_ms", "10000")
        .map_err(|e| e.to_string())?;
    let session = fleet_session::open(config)?;
    let latency = Arc::new(Mutex::new(new_histogram()));
    let key = FleetKeys::new(robot)
        .map_err(|e| e.to_string())?
        .key(fleet::STATE_KEY);
    let sink = Arc::clone(&latency);
    session
        .declare_subscriber(&key)
        .callback(move |sample| {
            let now = monotonic_now_ns();
            if let Some(stamp) = sample
                .attachment()
                .and_then(|a| SampleStamp::from_bytes(&a.to_bytes()))
            {
                let mut h = sink.lock().unwrap_or_else(|e| e.into_inner());
                record(&mut h, i128::from(now) - i128::from(stamp.stamp_ns));
            }
        })
        .background()
        .wait()
        .map_err(|e| format!("cannot subscribe to {key}: {e}"))?;
    Ok((session, latency))
}

/// CPU time of every thread of `pid` so far, ns (the first field of each thread's
/// `schedstat`); `None` when the kernel does not show it.
fn process_cpu_ns(pid: u32) -> Option<u64> {
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).ok()?;
    let mut total = 0u64;
    for task in tasks.flatten() {
        let text = std::fs::read_to_string(task.path().join("schedstat")).ok()?;
        total += text.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(total)
}
