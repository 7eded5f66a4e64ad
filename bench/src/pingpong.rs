//! Transport floors: a ping-pong between two processes that carries the product's own
//! messages (`StateSample` out, `CurrentCommand` back) and does nothing else, so that its
//! latency is what the transport and the wake-up cost before any control code runs.
//!
//! The ping side stands where `balance-plant` stands (a thread on the plant's CPU at the
//! plant's priority, paced at the control rate by an absolute timer, because a wake-up from idle is what the
//! product pays each period and a back-to-back loop would hide it); the pong side stands
//! where the daemon's control thread stands (a separate process, SCHED_FIFO at the daemon's
//! priority, pinned to its CPU, memory locked). The pong is this binary started again with
//! the hidden `pong` subcommand.
//!
//! One way is the ping's send stamp to the moment the pong holds the sample (the pong writes
//! that moment into the reply's `issued_ns`; both sides read the same `CLOCK_MONOTONIC`);
//! round trip is the send stamp to the moment the ping holds the reply.
//!
//! Transports:
//! - `raw-busy`: raw iceoryx2 publish-subscribe, both sides spinning on `receive()`.
//! - `raw-event`: raw iceoryx2 publish-subscribe plus an event service; both sides sleep in
//!   `Listener::timed_wait` (not the WaitSet, which allocates per wake-up). Its timeout is
//!   rounded up to jiffies, which only lengthens a wait that times out (a lost sample); a
//!   notification ends it at once.
//! - `ports`: balance-client's `Driver` against its `ControlPorts`, the product's real
//!   services, QoS and `select`-based waits: the floor of the product's event path.
//! - `unix`: the same messages over a Unix datagram socket pair, blocking `recv`: the
//!   kernel's own IPC wake-up, for comparison.

use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use balance_client::rt::{pin_current_thread, set_current_thread_fifo, setup_realtime};
use balance_client::{
    ControlPorts, CurrentCommand, Driver, FaultCode, IpcSettings, Mode, StateReading, StateSample,
};
use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::hist::{new_histogram, record};
use crate::procs::{output_file, Guard, Namespace, Placement};
use crate::timer::{now_ns, rt_settings, sleep_until};

/// Which transport a ping-pong runs over; see the module documentation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// Raw iceoryx2, busy-polling `receive()`.
    RawBusy,
    /// Raw iceoryx2 with event notifications, sleeping in the Listener.
    RawEvent,
    /// balance-client's Driver and ControlPorts (the product's services and waits).
    Ports,
    /// A Unix datagram socket pair, blocking.
    Unix,
}

impl Transport {
    /// Every transport, in report order.
    pub const ALL: [Transport; 4] = [
        Transport::RawBusy,
        Transport::RawEvent,
        Transport::Ports,
        Transport::Unix,
    ];

    /// The name on the command line and in file names.
    pub fn name(self) -> &'static str {
        match self {
            Transport::RawBusy => "raw-busy",
            Transport::RawEvent => "raw-event",
            Transport::Ports => "ports",
            Transport::Unix => "unix",
        }
    }

    /// A short description for reports.
    pub fn label(self) -> &'static str {
        match self {
            Transport::RawBusy => "raw iceoryx2, busy-poll",
            Transport::RawEvent => "raw iceoryx2, event Listener",
            Transport::Ports => "balance-client Driver ↔ ControlPorts (event, select)",
            Transport::Unix => "Unix datagram socket, blocking",
        }
    }
}

/// What a ping-pong measured.
pub struct PingPongResult {
    /// Ping send → pong holds the sample, ns.
    pub one_way: Histogram<u64>,
    /// Ping send → ping holds the reply, ns.
    pub round_trip: Histogram<u64>,
    /// Samples sent during the measurement (after the connection was confirmed).
    pub sent: u64,
    /// Samples without a reply within [`REPLY_TIMEOUT`].
    pub lost: u64,
    /// Ticks of the pacing timer skipped because a reply came back more than a period late.
    pub skipped_ticks: u64,
}

/// Longest wait for one reply. Longer than the ~50 ms RT-throttling stall a spinning
/// SCHED_FIFO pong suffers every second, so that the stall is measured as a latency instead
/// of counted as a loss.
pub const REPLY_TIMEOUT: Duration = Duration::from_millis(200);
/// How long the ping retries before the pong answers for the first time (process start,
/// node creation, connection).
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);
/// The wait between connection attempts: iceoryx2 drops samples published before the
/// subscriber connected (history 0), so the ping resends until one is answered.
const CONNECT_RETRY: Duration = Duration::from_millis(20);
/// The pong's sleep when nothing arrives, before it checks its own deadline again.
const PONG_POLL: Duration = Duration::from_millis(50);

/// Where the two ends meet: an iceoryx2 namespace and, for `unix`, two socket paths.
#[derive(Debug, Clone)]
pub struct Rendezvous {
    /// iceoryx2 settings (a prefix of the row's own).
    pub ipc: IpcSettings,
    /// Robot name, for the `ports` transport's service names and the raw services'.
    pub robot: String,
    /// Directory of the Unix sockets.
    pub socket_dir: PathBuf,
}

impl Rendezvous {
    fn ping_socket(&self) -> PathBuf {
        self.socket_dir.join("ping.sock")
    }

    fn pong_socket(&self) -> PathBuf {
        self.socket_dir.join("pong.sock")
    }

    fn service(&self, leg: &str) -> String {
        format!("bench/{}/{leg}", self.robot)
    }
}

/// Runs one ping-pong row: starts the pong process (`exe pong …`) on the control side, runs
/// the ping on a thread of the plant side at one sample per `period_ns` for `duration`, and
/// stops the pong. Call it from the main thread (see [`crate::procs`]).
pub fn ping_pong(
    exe: &Path,
    transport: Transport,
    ns: &Namespace,
    placement: &Placement,
    period_ns: u64,
    duration: Duration,
) -> Result<PingPongResult, String> {
    let Placement {
        plant_cpu,
        plant_priority,
        ..
    } = *placement;
    let rendezvous = Rendezvous {
        ipc: ns.ipc(),
        robot: ns.robot.clone(),
        socket_dir: ns.dir.clone(),
    };
    let bound = CONNECT_TIMEOUT + duration + Duration::from_secs(5);
    let err_path = ns.path("pong.err");
    let mut pong = spawn_pong(exe, transport, ns, placement, bound)?;
    let ping = std::thread::Builder::new()
        .name("bench-ping".into())
        .spawn(move || -> Result<PingPongResult, String> {
            if let Some(cpu) = plant_cpu {
                pin_current_thread(cpu).map_err(|e| e.to_string())?;
            }
            // The thread ends with the row, so its priority cannot outlive it.
            if let Some(p) = plant_priority {
                set_current_thread_fifo(p).map_err(|e| e.to_string())?;
            }
            ping(transport, &rendezvous, period_ns, duration)
        })
        .map_err(|e| format!("cannot spawn the ping thread: {e}"))?;
    let result = ping
        .join()
        .map_err(|_| "the ping thread panicked".to_string())?;
    pong.terminate(Duration::from_secs(2));
    result.map_err(|e| {
        let pong_err = std::fs::read_to_string(&err_path).unwrap_or_default();
        if pong_err.trim().is_empty() {
            e
        } else {
            format!("{e}; pong: {}", pong_err.trim())
        }
    })
}

/// Starts the pong process on the control side (its CPU and priority); it ends by itself
/// after `bound`, should the suite not stop it.
fn spawn_pong(
    exe: &Path,
    transport: Transport,
    ns: &Namespace,
    placement: &Placement,
    bound: Duration,
) -> Result<Guard, String> {
    let mut cmd = Command::new(exe);
    cmd.arg("pong")
        .args(["--transport", transport.name()])
        .args(["--prefix", &ns.prefix, "--robot", &ns.robot])
        .arg("--socket-dir")
        .arg(&ns.dir)
        .args(["--priority", &placement.control_priority.to_string()])
        .args(["--seconds", &format!("{:.3}", bound.as_secs_f64())]);
    if let Some(cpu) = placement.control_cpu {
        cmd.args(["--cpu", &cpu.to_string()]);
    }
    cmd.stdout(output_file(&ns.path("pong.out")).map_err(|e| e.to_string())?)
        .stderr(output_file(&ns.path("pong.err")).map_err(|e| e.to_string())?);
    Guard::spawn(&mut cmd, "pong", None).map_err(|e| e.to_string())
}

/// The ping end over `transport`, on the calling thread.
fn ping(
    transport: Transport,
    rendezvous: &Rendezvous,
    period_ns: u64,
    duration: Duration,
) -> Result<PingPongResult, String> {
    match transport {
        Transport::RawBusy | Transport::RawEvent => {
            let ends = RawEnds::<StateSample, CurrentCommand>::open(rendezvous, "ping", "pong")?;
            let event = transport == Transport::RawEvent;
            run_ping(period_ns, duration, |seq, timeout| {
                ends.exchange(seq, timeout, event)
            })
        }
        Transport::Ports => {
            let mut driver = Driver::builder(&rendezvous.robot)
                .ipc(rendezvous.ipc.clone())
                .create()
                .map_err(|e| e.to_string())?;
            run_ping(period_ns, duration, |_, timeout| {
                let sent = driver
                    .publish_state(&StateReading::default())
                    .map_err(|e| e.to_string())?;
                let reply = driver
                    .wait_command_answering(sent.seq, timeout)
                    .map_err(|e| e.to_string())?;
                Ok(reply.map(|c| (sent.stamp_ns, c.issued_ns, now_ns())))
            })
        }
        Transport::Unix => {
            let socket = UnixPing::open(rendezvous)?;
            run_ping(period_ns, duration, |seq, timeout| {
                socket.exchange(seq, timeout)
            })
        }
    }
}

/// Confirms the connection, then paces exchanges at `period_ns` for `duration`. An exchange
/// sends sample `seq` and waits up to the timeout for its reply; it returns (sent stamp,
/// pong's receive stamp, reply received stamp), or `None` on timeout.
fn run_ping(
    period_ns: u64,
    duration: Duration,
    mut exchange: impl FnMut(u64, Duration) -> Result<Option<(u64, u64, u64)>, String>,
) -> Result<PingPongResult, String> {
    let mut seq = 0;
    let connect_deadline = now_ns() + CONNECT_TIMEOUT.as_nanos() as u64;
    loop {
        seq += 1;
        if exchange(seq, CONNECT_RETRY)?.is_some() {
            break;
        }
        if now_ns() > connect_deadline {
            return Err(format!(
                "the pong did not answer within {} s",
                CONNECT_TIMEOUT.as_secs()
            ));
        }
    }
    let mut result = PingPongResult {
        one_way: new_histogram(),
        round_trip: new_histogram(),
        sent: 0,
        lost: 0,
        skipped_ticks: 0,
    };
    let end = now_ns() + duration.as_nanos() as u64;
    let mut next = now_ns() + period_ns;
    while next < end {
        sleep_until(next);
        seq += 1;
        result.sent += 1;
        match exchange(seq, REPLY_TIMEOUT)? {
            Some((sent, received, back)) => {
                record(&mut result.one_way, i128::from(received) - i128::from(sent));
                record(&mut result.round_trip, i128::from(back) - i128::from(sent));
            }
            None => result.lost += 1,
        }
        next += period_ns;
        let now = now_ns();
        if next < now {
            let behind = (now - next) / period_ns + 1;
            result.skipped_ticks += behind;
            next += behind * period_ns;
        }
    }
    Ok(result)
}

type Svc = ipc::Service;

/// One end of a raw iceoryx2 ping-pong: publish `Tx` on one service, receive `Rx` from the
/// other, each with an event service beside it. Buffer 1, history 0, safe overflow: the
/// product's state and command QoS.
struct RawEnds<
    Tx: ZeroCopySend + std::fmt::Debug + Copy + 'static,
    Rx: ZeroCopySend + std::fmt::Debug + Copy + 'static,
> {
    // Ports are declared before the node so they are dropped first.
    publisher: Publisher<Svc, Tx, ()>,
    notifier: Notifier<Svc>,
    subscriber: Subscriber<Svc, Rx, ()>,
    listener: Listener<Svc>,
    _node: Node<Svc>,
}

/// One leg of the ping-pong with the product's state/command QoS: one publisher, one
/// subscriber, buffer 1, no history, the newest sample wins.
fn open_leg<T: ZeroCopySend + std::fmt::Debug + Copy + 'static>(
    node: &Node<Svc>,
    name: &ServiceName,
    leg: &str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>, String> {
    node.service_builder(name)
        .publish_subscribe::<T>()
        .max_publishers(1)
        .max_subscribers(1)
        .subscriber_max_buffer_size(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| format!("service {leg}: {e}"))
}

impl<Tx, Rx> RawEnds<Tx, Rx>
where
    Tx: ZeroCopySend + std::fmt::Debug + Copy + 'static,
    Rx: ZeroCopySend + std::fmt::Debug + Copy + 'static,
{
    fn open(rendezvous: &Rendezvous, tx_leg: &str, rx_leg: &str) -> Result<Self, String> {
        let config = rendezvous.ipc.to_config().map_err(|e| e.to_string())?;
        let node_name =
            NodeName::new(&format!("bench-{tx_leg}")).map_err(|e| format!("node name: {e:?}"))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .create::<Svc>()
            .map_err(|e| format!("node: {e}"))?;
        let name = |leg: &str| {
            ServiceName::new(&rendezvous.service(leg)).map_err(|e| format!("service {leg}: {e:?}"))
        };
        let tx = open_leg::<Tx>(&node, &name(tx_leg)?, tx_leg)?;
        let rx = open_leg::<Rx>(&node, &name(rx_leg)?, rx_leg)?;
        let tx_event = node
            .service_builder(&name(&format!("{tx_leg}-event"))?)
            .event()
            .open_or_create()
            .map_err(|e| format!("service {tx_leg}-event: {e}"))?;
        let rx_event = node
            .service_builder(&name(&format!("{rx_leg}-event"))?)
            .event()
            .open_or_create()
            .map_err(|e| format!("service {rx_leg}-event: {e}"))?;
        Ok(RawEnds {
            publisher: tx.publisher_builder().create().map_err(|e| e.to_string())?,
            notifier: tx_event
                .notifier_builder()
                .create()
                .map_err(|e| e.to_string())?,
            subscriber: rx
                .subscriber_builder()
                .create()
                .map_err(|e| e.to_string())?,
            listener: rx_event
                .listener_builder()
                .create()
                .map_err(|e| e.to_string())?,
            _node: node,
        })
    }

    /// Sends `value`; with `event`, also wakes the peer (in busy mode nobody drains the
    /// event socket, so notifying would only fill it).
    fn send(&self, value: Tx, event: bool) -> Result<(), String> {
        let sample = self.publisher.loan_uninit().map_err(|e| e.to_string())?;
        sample
            .write_payload(value)
            .send()
            .map_err(|e| e.to_string())?;
        if event {
            self.notifier.notify().map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    /// The newest received value accepted by `accept`, waiting until `deadline_ns` (spinning,
    /// or sleeping on the listener with `event`).
    fn receive_until(
        &self,
        deadline_ns: u64,
        event: bool,
        accept: impl Fn(&Rx) -> bool,
    ) -> Result<Option<Rx>, String> {
        loop {
            while let Some(sample) = self.subscriber.receive().map_err(|e| e.to_string())? {
                if accept(&sample) {
                    return Ok(Some(*sample));
                }
            }
            let now = now_ns();
            if now >= deadline_ns {
                return Ok(None);
            }
            if event {
                self.listener
                    .timed_wait(|_| {}, Duration::from_nanos(deadline_ns - now))
                    .map_err(|e| format!("listener: {e:?}"))?;
            } else {
                std::hint::spin_loop();
            }
        }
    }
}

impl RawEnds<StateSample, CurrentCommand> {
    fn exchange(
        &self,
        seq: u64,
        timeout: Duration,
        event: bool,
    ) -> Result<Option<(u64, u64, u64)>, String> {
        let stamp = now_ns();
        self.send(
            StateSample {
                seq,
                session_id: 1,
                stamp_ns: stamp,
                ..StateSample::zeroed()
            },
            event,
        )?;
        let deadline = stamp + timeout.as_nanos() as u64;
        let reply = self.receive_until(deadline, event, |c| c.answers_seq == seq)?;
        Ok(reply.map(|c| (stamp, c.issued_ns, now_ns())))
    }
}

/// The reply to `sample`, stamped with the moment the pong held it.
fn reply_to(sample: &StateSample, received_ns: u64) -> CurrentCommand {
    CurrentCommand {
        seq: sample.seq,
        answers_seq: sample.seq,
        answers_session_id: sample.session_id,
        answers_stamp_ns: sample.stamp_ns,
        issued_ns: received_ns,
        ..CurrentCommand::zero(Mode::Disarmed, FaultCode::None)
    }
}

/// Bytes of the socket messages: the sizes of the iceoryx2 payloads, so every transport moves
/// the same amount.
const STATE_BYTES: usize = size_of::<StateSample>();
const COMMAND_BYTES: usize = size_of::<CurrentCommand>();

fn put(buf: &mut [u8], offset: usize, v: u64) {
    buf[offset..offset + 8].copy_from_slice(&v.to_ne_bytes());
}

fn get(buf: &[u8], offset: usize) -> u64 {
    let mut bytes = [0; 8];
    bytes.copy_from_slice(&buf[offset..offset + 8]);
    u64::from_ne_bytes(bytes)
}

// Field offsets as in the `#[repr(C)]` messages: StateSample {seq, session_id, stamp_ns, ..},
// CurrentCommand {seq, answers_seq, answers_session_id, answers_stamp_ns, issued_ns, ..}.
const SEQ: usize = 0;
const STAMP: usize = 16;
const ANSWERS_SEQ: usize = 8;
const ANSWERS_STAMP: usize = 24;
const ISSUED: usize = 32;

struct UnixPing {
    socket: UnixDatagram,
    pong: PathBuf,
}

impl UnixPing {
    fn open(rendezvous: &Rendezvous) -> Result<Self, String> {
        let path = rendezvous.ping_socket();
        let _ = std::fs::remove_file(&path);
        let socket = UnixDatagram::bind(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(UnixPing {
            socket,
            pong: rendezvous.pong_socket(),
        })
    }

    fn exchange(&self, seq: u64, timeout: Duration) -> Result<Option<(u64, u64, u64)>, String> {
        let mut out = [0u8; STATE_BYTES];
        let stamp = now_ns();
        put(&mut out, SEQ, seq);
        put(&mut out, STAMP, stamp);
        if self.socket.send_to(&out, &self.pong).is_err() {
            // The pong has not bound its socket yet (connecting); the caller retries.
            std::thread::sleep(timeout);
            return Ok(None);
        }
        let deadline = stamp + timeout.as_nanos() as u64;
        let mut buf = [0u8; COMMAND_BYTES];
        loop {
            let now = now_ns();
            if now >= deadline {
                return Ok(None);
            }
            // SO_RCVTIMEO rounds up to jiffies, which only lengthens a wait that times out.
            self.socket
                .set_read_timeout(Some(Duration::from_nanos(deadline - now)))
                .map_err(|e| e.to_string())?;
            match self.socket.recv(&mut buf) {
                Ok(n) if n == COMMAND_BYTES && get(&buf, ANSWERS_SEQ) == seq => {
                    return Ok(Some((stamp, get(&buf, ISSUED), now_ns())));
                }
                Ok(_) => continue,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    return Ok(None)
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(format!("recv: {e}")),
            }
        }
    }
}

/// The pong process (`balance-bench pong`): real-time setup as the daemon's control thread
/// (SCHED_FIFO `priority`, pinned to `cpu`, mlockall, stack pre-faulted; any failure is
/// fatal), then answer every sample until `seconds` have passed or the suite stops it.
pub fn pong(
    transport: Transport,
    rendezvous: &Rendezvous,
    cpu: Option<usize>,
    priority: u8,
    seconds: f64,
) -> Result<(), String> {
    let rt = setup_realtime(&rt_settings(cpu, priority, false)).map_err(|e| e.to_string())?;
    // Into pong.err, beside whatever else the pong says: which steps a row ran under.
    rt.print_to_stderr();
    let end = now_ns() + (seconds.max(0.0) * 1e9) as u64;
    match transport {
        Transport::RawBusy | Transport::RawEvent => {
            pong_raw(rendezvous, transport == Transport::RawEvent, end)
        }
        Transport::Ports => pong_ports(rendezvous, end),
        Transport::Unix => pong_unix(rendezvous, end),
    }
}

/// Answers over the raw iceoryx2 services until `end` (ns), waiting on their event when
/// `event`, else spinning.
fn pong_raw(rendezvous: &Rendezvous, event: bool, end: u64) -> Result<(), String> {
    let ends = RawEnds::<CurrentCommand, StateSample>::open(rendezvous, "pong", "ping")?;
    while now_ns() < end {
        let wait_until = if event {
            now_ns() + PONG_POLL.as_nanos() as u64
        } else {
            // Spinning: return to the deadline check after every empty poll.
            0
        };
        if let Some(sample) = ends.receive_until(wait_until, event, |_| true)? {
            let received = now_ns();
            ends.send(reply_to(&sample, received), event)?;
        }
    }
    Ok(())
}

/// Answers through the daemon's own control ports until `end` (ns).
fn pong_ports(rendezvous: &Rendezvous, end: u64) -> Result<(), String> {
    let ports = ControlPorts::builder(&rendezvous.robot)
        .ipc(rendezvous.ipc.clone())
        .create()
        .map_err(|e| e.to_string())?;
    while now_ns() < end {
        let _ = ports
            .wait_state_event(PONG_POLL)
            .map_err(|e| e.to_string())?;
        if let Some(got) = ports.newest_state().map_err(|e| e.to_string())? {
            let received = now_ns();
            ports
                .publish_command(&reply_to(&got.sample, received))
                .map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}

/// Answers over a Unix datagram socket until `end` (ns).
fn pong_unix(rendezvous: &Rendezvous, end: u64) -> Result<(), String> {
    let path = rendezvous.pong_socket();
    let _ = std::fs::remove_file(&path);
    let socket = UnixDatagram::bind(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    socket
        .set_read_timeout(Some(PONG_POLL))
        .map_err(|e| e.to_string())?;
    let ping = rendezvous.ping_socket();
    let mut buf = [0u8; STATE_BYTES];
    while now_ns() < end {
        match socket.recv(&mut buf) {
            Ok(n) if n == STATE_BYTES => {
                let received = now_ns();
                let mut out = [0u8; COMMAND_BYTES];
                put(&mut out, SEQ, get(&buf, SEQ));
                put(&mut out, ANSWERS_SEQ, get(&buf, SEQ));
                put(&mut out, ANSWERS_STAMP, get(&buf, STAMP));
                put(&mut out, ISSUED, received);
                // A ping that has gone away is not an error of the pong.
                let _ = socket.send_to(&out, &ping);
            }
            Ok(_) => {}
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) => {}
            Err(e) => return Err(format!("recv: {e}")),
        }
    }
    Ok(())
}
