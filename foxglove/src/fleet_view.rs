//! `balance-foxglove --zenoh`: every robot's fleet bridge, read from zenoh into the
//! [`FleetTopics`] one Foxglove server serves.
//!
//! Nothing here waits: zenoh runs the callbacks on its own threads, and each one decodes a
//! sample, logs it into the Foxglove channels (which queue per client and drop the oldest, never
//! block) and counts it under a lock held for a few assignments. A desk that falls behind
//! loses messages at its WebSocket clients, never holds up zenoh, so a bridge's publisher (a
//! `Drop` one) never sees it.
//!
//! A message's time is its robot's stamp (the attachment's [`SampleStamp`]) placed on the
//! desk's wall clock by [`StampClock`]: the stamp is the robot computer's `CLOCK_MONOTONIC`,
//! which no other computer can read, so the desk takes the offset from its own arrival times
//! (the smallest `arrival − stamp` of the last 10 to 20 s: the fastest delivery). A robot's
//! messages then keep its own intervals (the arrival times bunch by tens of ms: batches,
//! the bridge's queue, the network), no time is later than its arrival, and two robots line up
//! within the difference of their fastest deliveries (well under a millisecond on loopback).
//! A sample without a stamp gets its arrival time. Each robot's topics keep their times in
//! order; a combined `/fleet/…` topic is in order per robot (each has its own clock), which is
//! how a `{robot==$robot}` filter reads it.
use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex};

use balance_client::fleet::{self, SampleStamp};
use foxglove::messages::log::Level;
use zenoh::sample::{Sample, SampleKind};
use zenoh::{Session, Wait};

use crate::topics::{
    robot_topic, FleetStateMessage, FleetTopics, TransitionMessage, FLEET, ROBOT_TOPICS,
};

/// What the desk received from one robot.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RobotCounts {
    /// Cycles logged (`balanced/<robot>/state`).
    pub state: u64,
    /// Transitions logged.
    pub transitions: u64,
    /// Status objects logged.
    pub telemetry: u64,
    /// Samples whose payload is not the message its key says: not logged.
    pub undecodable: u64,
    /// Logged samples without a 16-byte [`SampleStamp`] attachment (not from a bridge): they
    /// are logged at their arrival time.
    pub unstamped: u64,
    /// Times the bridge's liveliness token appeared.
    pub alive: u64,
    /// Times it ended.
    pub gone: u64,
}

/// Lines for the desk's stderr the callbacks leave for the caller's thread to print (a
/// callback never writes to a pipe that could be full). Bounded: a flapping link cannot grow it.
const NOTES: usize = 256;

/// Places one robot's `CLOCK_MONOTONIC` stamps on the desk's wall clock: stamp plus the
/// smallest `arrival − stamp` of the window that is filling and of the one before it, so the
/// offset follows the fastest delivery and a drift between the two clocks (tens of ppm)
/// within two windows.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StampClock {
    /// The window that is filling: its first arrival and its smallest `arrival − stamp`.
    window: Option<(u64, i128)>,
    /// The smallest `arrival − stamp` of the window before.
    previous: Option<i128>,
    /// The newest stamp seen.
    newest_stamp: u64,
}

impl StampClock {
    /// One window of arrivals, ns.
    pub const WINDOW_NS: u64 = 10_000_000_000;
    /// A stamp this far behind the newest one is a new clock (the robot computer restarted):
    /// the mapping starts over. Far beyond any queue a bridge keeps.
    pub const RESTART_NS: u64 = 5_000_000_000;

    /// The desk's Unix time of a sample stamped `stamp_ns` that arrived at `arrival_ns`;
    /// never after its arrival.
    pub fn time(&mut self, stamp_ns: u64, arrival_ns: u64) -> u64 {
        if stamp_ns.saturating_add(Self::RESTART_NS) < self.newest_stamp {
            *self = StampClock::default();
        }
        self.newest_stamp = self.newest_stamp.max(stamp_ns);
        let delay = i128::from(arrival_ns) - i128::from(stamp_ns);
        let current = match self.window {
            Some((start, least)) if arrival_ns < start.saturating_add(Self::WINDOW_NS) => {
                least.min(delay)
            }
            Some((_, least)) => {
                self.previous = Some(least);
                self.window = Some((arrival_ns, delay));
                delay
            }
            None => delay,
        };
        self.window = Some((self.window.map_or(arrival_ns, |(start, _)| start), current));
        let offset = self.previous.map_or(current, |p| p.min(current));
        (i128::from(stamp_ns) + offset).clamp(0, i128::from(arrival_ns)) as u64
    }
}

#[derive(Default)]
struct State {
    robots: BTreeMap<String, RobotEntry>,
    notes: VecDeque<String>,
    notes_dropped: u64,
}

#[derive(Default)]
struct RobotEntry {
    counts: RobotCounts,
    clock: StampClock,
    /// The time of the newest message on each [`Lane`].
    newest_ns: [u64; Lane::COUNT],
}

/// The robot's topics that each keep their messages' times in order.
#[derive(Debug, Clone, Copy)]
enum Lane {
    /// `/state`, `/reference`, `/command`: one sample each.
    Cycles,
    /// `/mode`: transitions and the desk's notes.
    Mode,
    /// `/telemetry`.
    Telemetry,
}

impl Lane {
    const COUNT: usize = 3;
}

impl RobotEntry {
    /// The time of a message on `lane` stamped `stamp_ns` (none: its arrival) that arrived at
    /// `arrival_ns`: never before the lane's previous one, since a faster delivery can move
    /// the clock's offset back by more than the stamps advanced (while it learns, at the
    /// start) and Foxglove draws a live topic in the order its times say.
    fn place(&mut self, lane: Lane, stamp_ns: Option<u64>, arrival_ns: u64) -> u64 {
        let t = stamp_ns.map_or(arrival_ns, |s| self.clock.time(s, arrival_ns));
        let newest = &mut self.newest_ns[lane as usize];
        *newest = t.max(*newest);
        *newest
    }
}

impl State {
    fn note(&mut self, line: String) {
        if self.notes.len() == NOTES {
            self.notes.pop_front();
            self.notes_dropped += 1;
        }
        self.notes.push_back(line);
    }

    /// `robot`'s entry; the first time, a note of what it is served on.
    fn robot(&mut self, robot: &str) -> &mut RobotEntry {
        if !self.robots.contains_key(robot) {
            let line = if robot == FLEET {
                format!(
                    "robot {robot:?} seen: on the combined topics only ({}{{robot==\"{robot}\"}}…), \
                     since its own would be those",
                    robot_topic(FLEET, ROBOT_TOPICS[0])
                )
            } else {
                let topics: Vec<String> =
                    ROBOT_TOPICS.iter().map(|t| robot_topic(robot, t)).collect();
                format!("robot {robot:?} seen: serving {}", topics.join(" "))
            };
            self.note(line);
        }
        self.robots.entry(robot.to_owned()).or_default()
    }
}

/// Keeps the desk's subscriptions alive; dropping it ends them.
pub struct FleetWatch {
    state: Arc<Mutex<State>>,
    _liveliness: zenoh::pubsub::Subscriber<()>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
}

/// The desk's wall clock, Unix ns.
fn arrival_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn lock(state: &Mutex<State>) -> std::sync::MutexGuard<'_, State> {
    state.lock().unwrap_or_else(|e| e.into_inner())
}

/// What a sample on one of the channels carries, decoded.
enum Decoded {
    State(Box<FleetStateMessage>),
    Transition(TransitionMessage),
    /// The status object's JSON text, checked to be an object naming the key's robot.
    Telemetry,
}

/// Decodes `payload` of `channel` from `robot`, or `None` if it is not that channel's message.
fn decode(channel: &str, robot: &str, payload: &[u8]) -> Option<Decoded> {
    match channel {
        fleet::STATE_KEY => serde_json::from_slice(payload)
            .ok()
            .map(|m| Decoded::State(Box::new(m))),
        fleet::TRANSITIONS_KEY => serde_json::from_slice(payload)
            .ok()
            .map(Decoded::Transition),
        fleet::TELEMETRY_KEY => {
            let value: serde_json::Value = serde_json::from_slice(payload).ok()?;
            (value.get("robot")?.as_str()? == robot).then_some(Decoded::Telemetry)
        }
        _ => None,
    }
}

impl FleetWatch {
    /// Watches every robot's liveliness (with the tokens that exist now) and subscribes to
    /// every robot's state, transitions and telemetry, logging them into `topics`.
    pub fn start(session: &Session, topics: Arc<FleetTopics>) -> Result<FleetWatch, String> {
        let state = Arc::new(Mutex::new(State::default()));
        let alive_key = fleet::every_robot(fleet::ALIVE_KEY);
        let liveliness = {
            let (state, topics) = (Arc::clone(&state), Arc::clone(&topics));
            session
                .liveliness()
                .declare_subscriber(&alive_key)
                .history(true)
                .callback(move |sample| liveliness(&state, &topics, &sample))
                .wait()
                .map_err(|e| format!("cannot watch {alive_key}: {e}"))?
        };
        let subscribers = [
            fleet::STATE_KEY,
            fleet::TRANSITIONS_KEY,
            fleet::TELEMETRY_KEY,
        ]
        .into_iter()
        .map(|channel| {
            let key = fleet::every_robot(channel);
            let (state, topics) = (Arc::clone(&state), Arc::clone(&topics));
            session
                .declare_subscriber(&key)
                .callback(move |sample| received(&state, &topics, channel, &sample))
                .wait()
                .map_err(|e| format!("cannot subscribe to {key}: {e}"))
        })
        .collect::<Result<Vec<_>, String>>()?;
        Ok(FleetWatch {
            state,
            _liveliness: liveliness,
            _subscribers: subscribers,
        })
    }

    /// The lines noted since the last call, oldest first (and how many were dropped).
    pub fn take_notes(&self) -> Vec<String> {
        let mut state = lock(&self.state);
        let mut notes: Vec<String> = state.notes.drain(..).collect();
        if state.notes_dropped > 0 {
            notes.push(format!(
                "{} lines were dropped (more than {NOTES} between two prints)",
                state.notes_dropped
            ));
            state.notes_dropped = 0;
        }
        notes
    }

    /// Every robot seen, with what came from it.
    pub fn counts(&self) -> BTreeMap<String, RobotCounts> {
        lock(&self.state)
            .robots
            .iter()
            .map(|(robot, r)| (robot.clone(), r.counts))
            .collect()
    }
}

/// A liveliness token appeared or ended: noted on stderr and on the robot's `/mode`.
fn liveliness(state: &Mutex<State>, topics: &FleetTopics, sample: &Sample) {
    let key = sample.key_expr().as_str();
    let Some(robot) = fleet::robot_of(key) else {
        return;
    };
    let now = arrival_ns();
    let alive = sample.kind() == SampleKind::Put;
    let time = {
        let mut s = lock(state);
        let r = s.robot(robot);
        if alive {
            r.counts.alive += 1;
            // A new bridge, maybe on a restarted computer: its clock is learnt afresh.
            r.clock = StampClock::default();
        } else {
            r.counts.gone += 1;
        }
        let time = r.place(Lane::Mode, None, now);
        s.note(if alive {
            format!("robot {robot:?}: bridge alive ({key})")
        } else {
            format!("robot {robot:?}: bridge gone ({key} ended); its topics stay")
        });
        time
    };
    if alive {
        topics.log_note(robot, Level::Info, &format!("bridge alive: {key}"), time);
    } else {
        topics.log_note(
            robot,
            Level::Warning,
            &format!(
                "bridge gone: {key} ended (the bridge stopped, its link was cut or its lease ran \
                 out); the robot's last messages are the last it sent"
            ),
            time,
        );
    }
}

/// A sample on `channel`: logged on the robot's topics and the combined ones, and counted.
fn received(state: &Mutex<State>, topics: &FleetTopics, channel: &str, sample: &Sample) {
    let Some(robot) = fleet::robot_of(sample.key_expr().as_str()) else {
        return;
    };
    let now = arrival_ns();
    let payload = sample.payload().to_bytes();
    let decoded = decode(channel, robot, &payload);
    let stamp = sample
        .attachment()
        .and_then(|a| SampleStamp::from_bytes(&a.to_bytes()));
    let time = {
        let mut s = lock(state);
        let r = s.robot(robot);
        let c = &mut r.counts;
        let lane = match &decoded {
            None => {
                c.undecodable += 1;
                return;
            }
            Some(Decoded::State(_)) => {
                c.state += 1;
                Lane::Cycles
            }
            Some(Decoded::Transition(_)) => {
                c.transitions += 1;
                Lane::Mode
            }
            Some(Decoded::Telemetry) => {
                c.telemetry += 1;
                Lane::Telemetry
            }
        };
        if stamp.is_none() {
            c.unstamped += 1;
        }
        r.place(lane, stamp.map(|s| s.stamp_ns), now)
    };
    match decoded {
        Some(Decoded::State(m)) => topics.log_state(robot, &m, time),
        Some(Decoded::Transition(t)) => topics.log_transition(robot, &t, time),
        Some(Decoded::Telemetry) => topics.log_telemetry(robot, &payload, time),
        None => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_payload_is_taken_only_as_its_channels_message() {
        let status = br#"{"robot": "r1", "mode": "balancing"}"#;
        assert!(matches!(
            decode(fleet::TELEMETRY_KEY, "r1", status),
            Some(Decoded::Telemetry)
        ));
        assert!(
            decode(fleet::TELEMETRY_KEY, "r2", status).is_none(),
            "another robot's status on r2's key"
        );
        assert!(decode(fleet::TELEMETRY_KEY, "r1", b"[1]").is_none());
        assert!(decode(fleet::STATE_KEY, "r1", status).is_none());
        assert!(decode(fleet::TRANSITIONS_KEY, "r1", b"not json").is_none());
        assert!(decode(fleet::BRIDGE_KEY, "r1", status).is_none());
    }

    const MS: u64 = 1_000_000;
    const S: u64 = 1_000_000_000;

    #[test]
    fn stamps_keep_the_robots_intervals_at_the_fastest_delivery() {
        let mut c = StampClock::default();
        let wall = 1_700_000_000 * S;
        // The robot's clock reads 5 s when the desk's reads `wall`; deliveries take 30, 2, 12 ms.
        assert_eq!(c.time(5 * S, wall + 30 * MS), wall + 30 * MS);
        assert_eq!(c.time(5 * S + 20 * MS, wall + 22 * MS), wall + 22 * MS);
        assert_eq!(
            c.time(5 * S + 40 * MS, wall + 52 * MS),
            wall + 42 * MS,
            "20 ms after the previous on the robot's clock, not 30 as it arrived"
        );
        // A later, slower window keeps the faster offset of the window before.
        let t = c.time(16 * S, wall + 11 * S + 50 * MS);
        assert_eq!(t, wall + 11 * S + 2 * MS);
        let t = c.time(27 * S, wall + 22 * S + 50 * MS);
        assert_eq!(
            t,
            wall + 22 * S + 50 * MS,
            "the 2 ms window is two windows old"
        );
    }

    #[test]
    fn no_time_is_after_its_arrival_and_a_restarted_clock_starts_over() {
        let mut c = StampClock::default();
        let wall = 1_700_000_000 * S;
        for i in 0..1000 {
            let stamp = 100 * S + i * 10 * MS;
            let arrival = wall + i * 10 * MS + (i * 7919 % 40) * MS;
            assert!(c.time(stamp, arrival) <= arrival);
        }
        // The robot computer rebooted: its clock reads 3 s.
        let arrival = wall + 20 * S;
        assert_eq!(c.time(3 * S, arrival), arrival);
        assert_eq!(
            c.time(3 * S + 10 * MS, arrival + 15 * MS),
            arrival + 10 * MS
        );
    }

    #[test]
    fn each_lane_keeps_its_times_in_order_while_the_clock_learns() {
        let mut r = RobotEntry::default();
        let wall = 1_700_000_000 * S;
        // The first delivery took 30 ms, the next 2 ms: 20 ms of robot time later, it would
        // be placed 8 ms before the first.
        assert_eq!(
            r.place(Lane::Cycles, Some(5 * S), wall + 30 * MS),
            wall + 30 * MS
        );
        assert_eq!(
            r.place(Lane::Cycles, Some(5 * S + 20 * MS), wall + 22 * MS),
            wall + 30 * MS
        );
        assert_eq!(
            r.place(Lane::Cycles, Some(5 * S + 40 * MS), wall + 43 * MS),
            wall + 42 * MS
        );
        // Another lane has its own order; a sample without a stamp is placed at its arrival.
        assert_eq!(
            r.place(Lane::Telemetry, Some(5 * S + 10 * MS), wall + 45 * MS),
            wall + 12 * MS
        );
        assert_eq!(r.place(Lane::Mode, None, wall + 50 * MS), wall + 50 * MS);
        assert_eq!(
            r.place(Lane::Mode, Some(5 * S + 45 * MS), wall + 51 * MS),
            wall + 50 * MS
        );
    }

    #[test]
    fn a_robot_is_noted_once_with_its_topics_and_the_notes_are_bounded() {
        let mut s = State::default();
        s.robot("r1").counts.state += 1;
        s.robot("r1").counts.state += 1;
        s.robot(FLEET);
        assert_eq!(s.notes.len(), 2);
        assert!(
            s.notes[0].contains("/r1/state /r1/reference"),
            "{:?}",
            s.notes
        );
        assert!(s.notes[1].contains("combined topics only"), "{:?}", s.notes);
        assert_eq!(s.robots["r1"].counts.state, 2);
        for i in 0..NOTES + 3 {
            s.note(format!("line {i}"));
        }
        assert_eq!(s.notes.len(), NOTES);
        assert_eq!(s.notes_dropped, 5);
    }
}
