//! `balance-zenoh`: one robot's daemon on zenoh.
//!
//! Two threads, so that nothing on the network can hold up the reading of shared memory:
//! - the **reader** (this module's [`run`], on the caller's thread) owns every iceoryx2 handle
//!   (they are not `Send`): a [`Monitor`] for telemetry and the disarm request, and a
//!   [`TraceSubscriber`] for every cycle and transition. It decimates cycles to `--state-hz`,
//!   turns telemetry into the `balancectl status --json` object, and pushes items into two
//!   [`DropOldest`] queues without ever waiting;
//! - the **publisher** (`publish_loop`) owns the zenoh publishers (all
//!   `CongestionControl::Drop`), takes items from the queues and puts them, each with its
//!   [`SampleStamp`] attachment, and once a second puts the bridge's own counts.
//!
//! The daemon never waits for either: the trace and telemetry services overflow into this
//! process's own buffers (the daemon counts nothing against the robot for it), and the
//! queues drop their oldest item when zenoh cannot keep up, counting each one.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use balance_client::clock::monotonic_now_ns;
use balance_client::fleet::{self, FleetKeys, SampleStamp};
use balance_client::messages::trace::{CycleRecord, TransitionTrace};
use balance_client::status_report;
use balance_client::{
    IpcSettings, Monitor, Request, RequestVerdict, Telemetry, TracePublisher, TraceSubscriber,
    VerdictWait,
};
use balance_foxglove::topics::{FleetStateMessage, TransitionMessage};
use serde_json::json;
use zenoh::bytes::Encoding;
use zenoh::handlers::RingChannelHandler;
use zenoh::qos::CongestionControl;
use zenoh::query::{Query, Queryable};
use zenoh::{Session, Wait};

use crate::queue::{DropOldest, QueueCounts};
use crate::remote;
use balance_foxglove::fleet_session::{self as session, Role, SessionArgs};

/// What a bridge serves, from its command line.
#[derive(Debug, Clone)]
pub struct BridgeSettings {
    /// The robot (the daemon's `robot_name`).
    pub robot: String,
    /// Where the daemon's iceoryx2 services are.
    pub ipc: IpcSettings,
    /// The zenoh session.
    pub session: SessionArgs,
    /// Cycles per second on `balanced/<robot>/state` (the daemon runs 1 kHz).
    pub state_hz: f64,
    /// Serve `balanced/<robot>/disarm` (refused unless the session is mutual TLS with an ACL).
    pub allow_disarm: bool,
    /// Items the state-and-telemetry queue holds before it drops the oldest.
    pub queue_capacity: usize,
}

/// How long the reader waits for a trace batch before it looks at the rest.
const READ_SLICE: Duration = Duration::from_millis(5);
/// How often the bridge's own counts go out on `balanced/<robot>/bridge`.
const BRIDGE_PERIOD: Duration = Duration::from_secs(1);
/// Without the telemetry feed (all its slots taken), how often the reader asks for a status.
const STATUS_POLL: Duration = Duration::from_millis(100);
/// How long a remote disarm waits for the daemon's verdict before it answers "no verdict".
const DISARM_PATIENCE: Duration = Duration::from_millis(500);
/// Transitions the queue holds: a burst of stops far beyond any real one, never dropped in
/// practice, and counted if it were.
const TRANSITION_QUEUE: usize = 4096;

/// Counts the reader and the publisher keep; `balanced/<robot>/bridge` publishes them.
#[derive(Debug, Default)]
pub struct BridgeCounts {
    /// Telemetry messages read from the daemon.
    pub telemetry_read: AtomicU64,
    /// Telemetry messages the daemon published that this bridge never read (its `seq` gaps;
    /// the feed keeps only the newest).
    pub telemetry_skipped: AtomicU64,
    /// Cycles read from the trace.
    pub cycles_read: AtomicU64,
    /// Trace batches the bridge never received (its subscriber buffer overflowed).
    pub trace_batches_missed: AtomicU64,
    /// Transitions read.
    pub transitions_read: AtomicU64,
    /// Transitions the bridge never saw: gaps in their index within one daemon run.
    pub transitions_lost: AtomicU64,
    /// Puts that zenoh refused with an error.
    pub publish_errors: AtomicU64,
    /// Items put on zenoh, per kind.
    pub telemetry_published: AtomicU64,
    /// Cycles put on `state`.
    pub state_published: AtomicU64,
    /// Transitions put.
    pub transitions_published: AtomicU64,
    /// Remote disarm requests served (answered with the daemon's verdict or its absence).
    pub disarm_requests: AtomicU64,
    /// Requests refused because the network may never ask for them (`arm`, `reset`, …).
    pub refused_requests: AtomicU64,
}

fn add(counter: &AtomicU64, n: u64) {
    counter.fetch_add(n, Ordering::Relaxed);
}

fn get(counter: &AtomicU64) -> u64 {
    counter.load(Ordering::Relaxed)
}

/// One item on its way to zenoh.
#[derive(Debug)]
pub enum Item {
    /// The status JSON of one telemetry message.
    Telemetry(String, SampleStamp),
    /// One decimated cycle.
    State(Box<FleetStateMessage>, SampleStamp),
    /// One transition.
    Transition(TransitionMessage, SampleStamp),
}

/// The queues and counts the two threads share.
struct Shared {
    keys: FleetKeys,
    stream: DropOldest<Item>,
    transitions: DropOldest<Item>,
    counts: BridgeCounts,
    /// The newest telemetry JSON and its stamp, for the `status` queryable.
    latest_status: Mutex<Option<(String, SampleStamp)>>,
    started: Instant,
    disarm_enabled: bool,
}

/// Runs the bridge until `stop` is set. Errors name what failed (the config key, the service).
pub fn run(settings: &BridgeSettings, stop: &AtomicBool) -> Result<(), String> {
    let keys = FleetKeys::new(&settings.robot).map_err(|e| e.to_string())?;
    let config = session::config(&settings.session, Role::Bridge)?;
    let disarm_key = keys.key(fleet::DISARM_KEY);
    if settings.allow_disarm {
        let why = remote::disarm_refusals(&config, &disarm_key);
        if !why.is_empty() {
            return Err(format!(
                "--allow-disarm refused: the zenoh config must make every peer prove who it \
                 is before {disarm_key} is served:\n  - {}",
                why.join("\n  - ")
            ));
        }
    }
    if !(settings.state_hz > 0.0 && settings.state_hz <= 1000.0) {
        return Err(format!(
            "--state-hz {}: expected more than 0 and at most 1000 (the daemon's rate)",
            settings.state_hz
        ));
    }
    let session = session::open(config)?;
    let shared = Arc::new(Shared {
        stream: DropOldest::new(settings.queue_capacity),
        transitions: DropOldest::new(TRANSITION_QUEUE),
        counts: BridgeCounts::default(),
        latest_status: Mutex::new(None),
        started: Instant::now(),
        disarm_enabled: settings.allow_disarm,
        keys: keys.clone(),
    });
    let _alive = session
        .liveliness()
        .declare_token(keys.key(fleet::ALIVE_KEY))
        .wait()
        .map_err(|e| format!("cannot declare the liveliness token: {e}"))?;
    let _status = declare_status(&session, &shared)?;
    let _refused = declare_refusals(&session, &shared)?;
    let disarm = if settings.allow_disarm {
        Some(
            session
                .declare_queryable(&disarm_key)
                // A ring drops the oldest query when full; a FIFO would stall zenoh's receive
                // thread, and with it every stream, behind a flood of disarms.
                .with(zenoh::handlers::RingChannel::new(8))
                .wait()
                .map_err(|e| format!("cannot declare {disarm_key}: {e}"))?,
        )
    } else {
        None
    };
    let publisher = {
        let (session, shared) = (session.clone(), Arc::clone(&shared));
        std::thread::Builder::new()
            .name("zenoh-publish".into())
            .spawn(move || publish_loop(&session, &shared))
            .map_err(|e| format!("cannot start the publisher thread: {e}"))?
    };
    let read = read_loop(settings, &shared, disarm.as_ref(), stop);
    shared.stream.close();
    shared.transitions.close();
    let published = publisher
        .join()
        .map_err(|_| "the publisher thread panicked".to_owned())?;
    eprintln!("balance-zenoh: stopped: {}", bridge_report(&shared));
    read.and(published)
}

/// The reader: iceoryx2 in, queues out.
fn read_loop(
    settings: &BridgeSettings,
    shared: &Shared,
    disarm: Option<&Queryable<RingChannelHandler<Query>>>,
    stop: &AtomicBool,
) -> Result<(), String> {
    let robot = &settings.robot;
    let mut monitor = Monitor::builder(robot)
        .ipc(settings.ipc.clone())
        .create()
        .map_err(|e| format!("robot {robot:?}: cannot open the operator channel: {e}"))?;
    if let Some(why) = monitor.feed_refusal() {
        eprintln!("balance-zenoh: no telemetry feed ({why}); asking for status instead");
    }
    let mut trace: TraceSubscriber = TracePublisher::builder(robot)
        .ipc(settings.ipc.clone())
        .subscriber()
        .map_err(|e| format!("robot {robot:?}: cannot read the trace: {e}"))?;
    // Said once every port is open: from here no transition is missed.
    eprintln!(
        "balance-zenoh: robot {} on balanced/{}/… (state at {} Hz, disarm {})",
        settings.robot,
        settings.robot,
        settings.state_hz,
        if settings.allow_disarm {
            "served: the config passed the mutual-TLS and access checks"
        } else {
            "not served"
        }
    );
    let mut reader = Reader::new(settings.state_hz);
    let mut last_status_poll = Instant::now() - STATUS_POLL;
    while !stop.load(Ordering::Relaxed) {
        let _ = trace.wait(READ_SLICE);
        trace
            .receive(|batch| {
                reader.daemon_started_ns = Some(batch.daemon_started_ns);
                for r in batch.records() {
                    reader.cycle(r, shared);
                }
                for t in batch.transitions() {
                    reader.transition(batch.daemon_started_ns, t, shared);
                }
            })
            .map_err(|e| format!("trace receive failed: {e}"))?;
        shared
            .counts
            .trace_batches_missed
            .store(trace.missed_batches(), Ordering::Relaxed);
        let telemetry = if monitor.feed_refusal().is_none() {
            monitor.latest_telemetry().map_err(|e| e.to_string())?
        } else if last_status_poll.elapsed() >= STATUS_POLL {
            last_status_poll = Instant::now();
            monitor.status(READ_SLICE).ok().flatten()
        } else {
            None
        };
        if let Some(t) = telemetry {
            reader.telemetry(robot, &t, shared);
        }
        if let Some(queryable) = disarm {
            while let Ok(Some(query)) = queryable.try_recv() {
                serve_disarm(&mut monitor, &query, shared);
            }
        }
    }
    Ok(())
}

/// The reader's state between batches: what was seen last, to decimate and to find gaps.
struct Reader {
    state_period_ns: u64,
    /// The slot (publish time ÷ period) of the newest cycle put out.
    last_state_slot: Option<u64>,
    last_telemetry_seq: u64,
    /// `(daemon run, newest transition index)`.
    last_transition: Option<(u64, u64)>,
    daemon_started_ns: Option<u64>,
}

impl Reader {
    fn new(state_hz: f64) -> Reader {
        Reader {
            state_period_ns: ((1e9 / state_hz) as u64).max(1),
            last_state_slot: None,
            last_telemetry_seq: 0,
            last_transition: None,
            daemon_started_ns: None,
        }
    }

    /// The first cycle of each slot of the daemon's clock goes out (slot = publish time ÷
    /// period): decimated by the daemon's clock, so the rate holds whatever the batching, and
    /// at the daemon's own rate every cycle goes out but those whose jitter puts two in one
    /// slot.
    fn cycle(&mut self, r: &CycleRecord, shared: &Shared) {
        add(&shared.counts.cycles_read, 1);
        let at = r.published_ns.max(r.woke_ns);
        let slot = at / self.state_period_ns;
        if self.last_state_slot.is_some_and(|last| slot <= last) {
            return;
        }
        self.last_state_slot = Some(slot);
        let stamp = SampleStamp {
            seq: r.seq,
            stamp_ns: at,
        };
        shared
            .stream
            .push(Item::State(Box::new(FleetStateMessage::of(r)), stamp));
    }

    /// Every transition goes out; a jump in the index within one run is counted as lost.
    fn transition(&mut self, run: u64, t: &TransitionTrace, shared: &Shared) {
        add(&shared.counts.transitions_read, 1);
        if let Some((last_run, last)) = self.last_transition {
            if last_run == run && t.index > last + 1 {
                let lost = t.index - last - 1;
                add(&shared.counts.transitions_lost, lost);
                eprintln!(
                    "balance-zenoh: {lost} transition(s) before #{} were never received \
                     (the trace overflowed this bridge's buffer)",
                    t.index
                );
            }
        }
        self.last_transition = Some((run, t.index));
        let stamp = SampleStamp {
            seq: t.index,
            stamp_ns: t.at_ns,
        };
        shared
            .transitions
            .push(Item::Transition(TransitionMessage::of(t), stamp));
    }

    /// A telemetry message newer than the last one becomes the status JSON, published and
    /// kept for the `status` queryable.
    fn telemetry(&mut self, robot: &str, t: &Telemetry, shared: &Shared) {
        if t.seq == self.last_telemetry_seq {
            return;
        }
        if t.seq > self.last_telemetry_seq + 1 && self.last_telemetry_seq != 0 {
            add(
                &shared.counts.telemetry_skipped,
                t.seq - self.last_telemetry_seq - 1,
            );
        }
        self.last_telemetry_seq = t.seq;
        add(&shared.counts.telemetry_read, 1);
        let text = status_report::json(&status_report::rows(robot, t)).to_string();
        let stamp = SampleStamp {
            seq: t.seq,
            stamp_ns: self
                .daemon_started_ns
                .map_or_else(monotonic_now_ns, |s| s.saturating_add(t.uptime_ns)),
        };
        *shared
            .latest_status
            .lock()
            .unwrap_or_else(|e| e.into_inner()) = Some((text.clone(), stamp));
        shared.stream.push(Item::Telemetry(text, stamp));
    }
}

/// Sends the daemon a disarm on the bridge's own operator channel and answers the query with
/// its verdict, as `balancectl disarm` would print it.
fn serve_disarm(monitor: &mut Monitor, query: &Query, shared: &Shared) {
    add(&shared.counts.disarm_requests, 1);
    let answer = match monitor.send_request(Request::Disarm) {
        Err(e) => Err(format!("the daemon did not take the request: {e}")),
        Ok(seq) => match monitor.wait_verdict(seq, DISARM_PATIENCE) {
            Ok(VerdictWait::Verdict { entry, telemetry }) => Ok(json!({
                "robot": shared.keys.robot(),
                "request": "disarm",
                "verdict": status_report::code_name(entry.decode_verdict()),
                "accepted": entry.decode_verdict().is_ok_and(RequestVerdict::is_accepted),
                "daemon_seq": entry.seq,
                "mode": status_report::code_name(telemetry.decode_mode()),
            })),
            Ok(VerdictWait::NotTaken) => Err(format!(
                "no verdict within {} ms: the daemon did not act on it",
                DISARM_PATIENCE.as_millis()
            )),
            Err(e) => Err(format!("waiting for the verdict failed: {e}")),
        },
    };
    let sent = match answer {
        Ok(body) => query
            .reply(query.key_expr().clone(), body.to_string())
            .encoding(Encoding::APPLICATION_JSON)
            .wait(),
        Err(why) => query.reply_err(why).wait(),
    };
    if let Err(e) = sent {
        eprintln!("balance-zenoh: cannot answer a disarm: {e}");
    }
}

/// `balanced/<robot>/status`: the newest telemetry JSON, answered from zenoh's own thread
/// (it touches only the shared copy, never iceoryx2).
fn declare_status(session: &Session, shared: &Arc<Shared>) -> Result<Queryable<()>, String> {
    let key = shared.keys.key(fleet::STATUS_KEY);
    let shared = Arc::clone(shared);
    session
        .declare_queryable(&key)
        .callback(move |query| {
            let latest = shared
                .latest_status
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .clone();
            let sent = match latest {
                Some((text, stamp)) => query
                    .reply(query.key_expr().clone(), text)
                    .encoding(Encoding::APPLICATION_JSON)
                    .attachment(stamp.to_bytes().to_vec())
                    .wait(),
                None => query
                    .reply_err(format!(
                        "no telemetry yet from robot {:?}'s daemon",
                        shared.keys.robot()
                    ))
                    .wait(),
            };
            if let Err(e) = sent {
                eprintln!("balance-zenoh: cannot answer a status query: {e}");
            }
        })
        .wait()
        .map_err(|e| format!("cannot declare {key}: {e}"))
}

/// `balanced/<robot>/{arm,reset,setpoint,bringup}`: always an error naming the local command,
/// so a desk that tries learns why instead of waiting on silence.
fn declare_refusals(session: &Session, shared: &Arc<Shared>) -> Result<Vec<Queryable<()>>, String> {
    fleet::REFUSED_KEYS
        .iter()
        .map(|verb| {
            let key = shared.keys.key(verb);
            let shared = Arc::clone(shared);
            let verb = *verb;
            session
                .declare_queryable(&key)
                .callback(move |query| {
                    add(&shared.counts.refused_requests, 1);
                    let why = format!(
                        "refused: {verb} is never accepted from the network; run `balancectl \
                         --robot-name {} {verb}` on the robot, beside it",
                        shared.keys.robot()
                    );
                    if let Err(e) = query.reply_err(why).wait() {
                        eprintln!("balance-zenoh: cannot refuse a {verb}: {e}");
                    }
                })
                .wait()
                .map_err(|e| format!("cannot declare {key}: {e}"))
        })
        .collect()
}

/// The publisher: queues in, zenoh out, and the bridge's counts once a second.
fn publish_loop(session: &Session, shared: &Shared) -> Result<(), String> {
    let publisher = |channel: &str| {
        let key = shared.keys.key(channel);
        session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Drop)
            .encoding(Encoding::APPLICATION_JSON)
            .wait()
            .map_err(|e| format!("cannot declare the publisher {key}: {e}"))
    };
    let telemetry = publisher(fleet::TELEMETRY_KEY)?;
    let state = publisher(fleet::STATE_KEY)?;
    let transitions = publisher(fleet::TRANSITIONS_KEY)?;
    let bridge = publisher(fleet::BRIDGE_KEY)?;
    let mut next_report = Instant::now();
    let mut report_seq = 0;
    let put = |p: &zenoh::pubsub::Publisher<'_>,
               body: String,
               stamp: SampleStamp,
               n: &AtomicU64| {
        match p.put(body).attachment(stamp.to_bytes().to_vec()).wait() {
            Ok(()) => add(n, 1),
            Err(_) => add(&shared.counts.publish_errors, 1),
        }
    };
    loop {
        let closed = shared.stream.is_closed();
        while let Some(item) = shared.transitions.pop(Duration::ZERO) {
            if let Item::Transition(m, stamp) = item {
                let body = serde_json::to_string(&m).expect("a transition serialises");
                put(
                    &transitions,
                    body,
                    stamp,
                    &shared.counts.transitions_published,
                );
            }
        }
        match shared.stream.pop(READ_SLICE) {
            Some(Item::Telemetry(text, stamp)) => {
                put(&telemetry, text, stamp, &shared.counts.telemetry_published)
            }
            Some(Item::State(m, stamp)) => {
                let body = serde_json::to_string(&*m).expect("a cycle serialises");
                put(&state, body, stamp, &shared.counts.state_published);
            }
            Some(Item::Transition(..)) | None => {}
        }
        if Instant::now() >= next_report || closed {
            report_seq += 1;
            next_report += BRIDGE_PERIOD;
            let stamp = SampleStamp {
                seq: report_seq,
                stamp_ns: monotonic_now_ns(),
            };
            let body = bridge_report(shared).to_string();
            put(&bridge, body, stamp, &AtomicU64::new(0));
        }
        if closed && shared.stream.counts().queued == 0 && shared.transitions.counts().queued == 0 {
            return Ok(());
        }
    }
}

/// The bridge's own counts: what it read, published and dropped, and its guards.
pub fn bridge_report_of(
    robot: &str,
    uptime: Duration,
    counts: &BridgeCounts,
    stream: QueueCounts,
    transitions: QueueCounts,
    disarm_enabled: bool,
) -> serde_json::Value {
    json!({
        "robot": robot,
        "uptime_s": uptime.as_secs_f64(),
        "telemetry": {
            "read": get(&counts.telemetry_read),
            "skipped": get(&counts.telemetry_skipped),
            "published": get(&counts.telemetry_published),
        },
        "state": {
            "cycles_read": get(&counts.cycles_read),
            "trace_batches_missed": get(&counts.trace_batches_missed),
            "published": get(&counts.state_published),
        },
        "transitions": {
            "read": get(&counts.transitions_read),
            "lost": get(&counts.transitions_lost),
            "published": get(&counts.transitions_published),
            "queue_dropped": transitions.dropped,
        },
        "queue": {
            "pushed": stream.pushed,
            "dropped": stream.dropped,
            "queued": stream.queued,
        },
        "publish_errors": get(&counts.publish_errors),
        "disarm_enabled": disarm_enabled,
        "disarm_requests": get(&counts.disarm_requests),
        "refused_requests": get(&counts.refused_requests),
    })
}

fn bridge_report(shared: &Shared) -> serde_json::Value {
    bridge_report_of(
        shared.keys.robot(),
        shared.started.elapsed(),
        &shared.counts,
        shared.stream.counts(),
        shared.transitions.counts(),
        shared.disarm_enabled,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shared() -> Shared {
        Shared {
            keys: FleetKeys::new("r1").unwrap(),
            stream: DropOldest::new(10_000),
            transitions: DropOldest::new(100),
            counts: BridgeCounts::default(),
            latest_status: Mutex::new(None),
            started: Instant::now(),
            disarm_enabled: false,
        }
    }

    fn cycles(reader: &mut Reader, shared: &Shared, n: u64, jitter_ns: u64) {
        for k in 0..n {
            let mut r = CycleRecord::uncomputed();
            r.seq = k + 1;
            // Alternately early and late around the 1 ms grid, as a loaded loop's cycles are.
            r.published_ns = 5_000_000_000 + k * 1_000_000 + (k % 2) * jitter_ns;
            reader.cycle(&r, shared);
        }
    }

    #[test]
    fn decimation_holds_the_rate_by_the_daemons_clock() {
        let s = shared();
        cycles(&mut Reader::new(50.0), &s, 2000, 300_000);
        assert_eq!(s.stream.counts().pushed, 100, "2 s at 50 Hz");
        let s = shared();
        cycles(&mut Reader::new(1000.0), &s, 2000, 300_000);
        assert_eq!(
            s.stream.counts().pushed,
            2000,
            "every cycle at the daemon's rate"
        );
        assert_eq!(get(&s.counts.cycles_read), 2000);
    }

    #[test]
    fn a_transition_gap_within_a_run_is_counted_and_a_new_run_starts_afresh() {
        let s = shared();
        let mut reader = Reader::new(50.0);
        let t = |index| TransitionTrace::new(index, index * 10, 0, 0, 0, "x");
        for i in [3, 4, 7] {
            reader.transition(1, &t(i), &s);
        }
        assert_eq!(get(&s.counts.transitions_lost), 2, "5 and 6");
        reader.transition(2, &t(1), &s);
        assert_eq!(
            get(&s.counts.transitions_lost),
            2,
            "a restarted daemon counts from 1"
        );
        assert_eq!(s.transitions.counts().pushed, 4, "every one goes out");
    }
}
