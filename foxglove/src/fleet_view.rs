//! `balance-foxglove --zenoh`: every robot's fleet bridge, read from zenoh into the
//! [`FleetTopics`] one Foxglove server serves.
//!
//! Nothing here waits: zenoh runs the callbacks on its own threads, and each one decodes a
//! sample, logs it into the Foxglove channels (which queue per client and drop the oldest, never
//! block) and counts it under a lock held for a few assignments. A desk that falls behind
//! loses messages at its WebSocket clients, never holds up zenoh, so a bridge's publisher (a
//! `Drop` one) never sees it.
//!
//! A message's time is the desk's wall clock when it arrived: the stamp in its attachment
//! ([`SampleStamp`]) is the robot computer's `CLOCK_MONOTONIC`, which says nothing on another
//! computer. So two robots' plots line up as the desk received them, within the network's
//! delay (about a millisecond on a lab network). The stamps stay in the messages (`/state`'s
//! `stamp_ns`, a transition's `at_ns`) for intervals on the robot's own clock.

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
    /// Logged samples without a 16-byte [`SampleStamp`] attachment (not from a bridge).
    pub unstamped: u64,
    /// Times the bridge's liveliness token appeared.
    pub alive: u64,
    /// Times it ended.
    pub gone: u64,
}

/// Lines for the desk's stderr the callbacks leave for the caller's thread to print (a
/// callback never writes to a pipe that could be full). Bounded: a flapping link cannot grow it.
const NOTES: usize = 256;

#[derive(Default)]
struct State {
    robots: BTreeMap<String, RobotCounts>,
    notes: VecDeque<String>,
    notes_dropped: u64,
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
    fn robot(&mut self, robot: &str) -> &mut RobotCounts {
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
            .map(|(robot, c)| (robot.clone(), *c))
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
    {
        let mut s = lock(state);
        let c = s.robot(robot);
        if alive {
            c.alive += 1;
        } else {
            c.gone += 1;
        }
        s.note(if alive {
            format!("robot {robot:?}: bridge alive ({key})")
        } else {
            format!("robot {robot:?}: bridge gone ({key} ended); its topics stay")
        });
    }
    if alive {
        topics.log_note(robot, Level::Info, &format!("bridge alive: {key}"), now);
    } else {
        topics.log_note(
            robot,
            Level::Warning,
            &format!(
                "bridge gone: {key} ended (the bridge stopped, its link was cut or its lease ran \
                 out); the robot's last messages are the last it sent"
            ),
            now,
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
    let stamped = sample
        .attachment()
        .and_then(|a| SampleStamp::from_bytes(&a.to_bytes()))
        .is_some();
    {
        let mut s = lock(state);
        let c = s.robot(robot);
        match &decoded {
            None => c.undecodable += 1,
            Some(Decoded::State(_)) => c.state += 1,
            Some(Decoded::Transition(_)) => c.transitions += 1,
            Some(Decoded::Telemetry) => c.telemetry += 1,
        }
        if decoded.is_some() && !stamped {
            c.unstamped += 1;
        }
    }
    match decoded {
        Some(Decoded::State(m)) => topics.log_state(robot, &m, now),
        Some(Decoded::Transition(t)) => topics.log_transition(robot, &t, now),
        Some(Decoded::Telemetry) => topics.log_telemetry(robot, &payload, now),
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

    #[test]
    fn a_robot_is_noted_once_with_its_topics_and_the_notes_are_bounded() {
        let mut s = State::default();
        s.robot("r1").state += 1;
        s.robot("r1").state += 1;
        s.robot(FLEET);
        assert_eq!(s.notes.len(), 2);
        assert!(
            s.notes[0].contains("/r1/state /r1/reference"),
            "{:?}",
            s.notes
        );
        assert!(s.notes[1].contains("combined topics only"), "{:?}", s.notes);
        assert_eq!(s.robots["r1"].state, 2);
        for i in 0..NOTES + 3 {
            s.note(format!("line {i}"));
        }
        assert_eq!(s.notes.len(), NOTES);
        assert_eq!(s.notes_dropped, 5);
    }
}
