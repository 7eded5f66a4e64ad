//! The desk's view of the fleet: which robots answer, in what mode, how late, since when.
//!
//! A robot is **alive** while its bridge's liveliness token (`balanced/<robot>/alive`) lives;
//! zenoh ends the token when the bridge exits, its socket closes, or its 1 s lease runs out
//! (a frozen robot computer, a cut cable). A robot seen during this run whose token ended is
//! shown as **gone**, with the last telemetry it sent. The listing reads the telemetry the
//! bridges publish (the `balancectl status --json` object), so its names are those of
//! `balancectl status`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use balance_client::fleet::{self, SampleStamp};
use balance_client::{Stage, Telemetry};
use serde_json::{json, Value};
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

/// One robot as the desk last saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotRow {
    /// The robot's name.
    pub robot: String,
    /// Its liveliness token lives.
    pub alive: bool,
    /// The newest telemetry object, as published.
    pub telemetry: Option<Value>,
    /// The daemon's `seq` of that telemetry.
    pub telemetry_seq: Option<u64>,
    /// When the desk last heard from it (telemetry or liveliness).
    pub last_seen: Instant,
}

impl RobotRow {
    fn new(robot: &str) -> RobotRow {
        RobotRow {
            robot: robot.to_owned(),
            alive: false,
            telemetry: None,
            telemetry_seq: None,
            last_seen: Instant::now(),
        }
    }

    /// A top-level string field of the telemetry (`mode`, `fault`).
    fn text(&self, key: &str) -> Option<&str> {
        self.telemetry.as_ref()?.get(key)?.as_str()
    }

    /// `counters.deadline_misses`.
    pub fn deadline_misses(&self) -> Option<u64> {
        self.telemetry
            .as_ref()?
            .get("counters")?
            .get("deadline_misses")?
            .as_u64()
    }

    /// The end-to-end p99 of the daemon's last telemetry window, ns.
    pub fn end_to_end_p99_ns(&self) -> Option<u64> {
        self.telemetry
            .as_ref()?
            .get("latency_ns")?
            .get(Stage::EndToEnd.name())?
            .get(Telemetry::PERCENTILE_NAMES[Telemetry::P99])?
            .as_u64()
    }
}

/// What the desk has seen so far, fed by zenoh's callbacks.
#[derive(Debug, Default)]
pub struct FleetView {
    robots: BTreeMap<String, RobotRow>,
}

impl FleetView {
    /// A liveliness token appeared (`alive`) or ended.
    pub fn liveliness(&mut self, robot: &str, alive: bool) {
        let row = self
            .robots
            .entry(robot.to_owned())
            .or_insert_with(|| RobotRow::new(robot));
        row.alive = alive;
        row.last_seen = Instant::now();
    }

    /// A telemetry object arrived.
    pub fn telemetry(&mut self, robot: &str, value: Value, stamp: Option<SampleStamp>) {
        let row = self
            .robots
            .entry(robot.to_owned())
            .or_insert_with(|| RobotRow::new(robot));
        row.telemetry = Some(value);
        row.telemetry_seq = stamp.map(|s| s.seq);
        row.last_seen = Instant::now();
    }

    /// The robots, by name.
    pub fn rows(&self) -> impl Iterator<Item = &RobotRow> {
        self.robots.values()
    }

    /// The listing as JSON: `{"robots": [...]}`, one object per robot.
    pub fn json(&self, now: Instant) -> Value {
        let robots: Vec<Value> = self
            .rows()
            .map(|r| {
                json!({
                    "robot": r.robot,
                    "alive": r.alive,
                    "mode": r.text("mode"),
                    "fault": r.text("fault"),
                    "deadline_misses": r.deadline_misses(),
                    "end_to_end_p99_ns": r.end_to_end_p99_ns(),
                    "telemetry_seq": r.telemetry_seq,
                    "last_seen_s": now.saturating_duration_since(r.last_seen).as_secs_f64(),
                })
            })
            .collect();
        json!({ "robots": robots })
    }

    /// The listing as a table, one line per robot.
    pub fn table(&self, now: Instant) -> String {
        let mut s = format!(
            "{:<20} {:<6} {:<12} {:<16} {:>8} {:>10} {:>10}\n",
            "robot", "state", "mode", "fault", "misses", "p99 µs", "last seen"
        );
        if self.robots.is_empty() {
            s.push_str("(no robot answered)\n");
        }
        for r in self.rows() {
            let dash = || "-".to_owned();
            let _ = writeln!(
                s,
                "{:<20} {:<6} {:<12} {:<16} {:>8} {:>10} {:>9.1}s",
                r.robot,
                if r.alive { "alive" } else { "gone" },
                r.text("mode").unwrap_or("-"),
                r.text("fault").unwrap_or("-"),
                r.deadline_misses().map_or_else(dash, |m| m.to_string()),
                r.end_to_end_p99_ns()
                    .map_or_else(dash, |ns| format!("{:.1}", ns as f64 / 1e3)),
                now.saturating_duration_since(r.last_seen).as_secs_f64(),
            );
        }
        s
    }
}

/// Keeps the desk's subscriptions alive; dropping it ends them.
pub struct FleetWatch {
    view: Arc<Mutex<FleetView>>,
    _liveliness: zenoh::pubsub::Subscriber<()>,
    _telemetry: zenoh::pubsub::Subscriber<()>,
}

impl FleetWatch {
    /// Subscribes to every robot's liveliness (with the tokens that exist now) and telemetry,
    /// and asks every bridge for its status at once, so a robot appears without waiting for
    /// its next telemetry message.
    pub fn start(session: &Session) -> Result<FleetWatch, String> {
        let view = Arc::new(Mutex::new(FleetView::default()));
        let alive_key = fleet::every_robot(fleet::ALIVE_KEY);
        let liveliness = {
            let view = Arc::clone(&view);
            session
                .liveliness()
                .declare_subscriber(&alive_key)
                .history(true)
                .callback(move |sample| {
                    if let Some(robot) = fleet::robot_of(sample.key_expr().as_str()) {
                        let alive = sample.kind() == SampleKind::Put;
                        lock(&view).liveliness(robot, alive);
                    }
                })
                .wait()
                .map_err(|e| format!("cannot watch {alive_key}: {e}"))?
        };
        let telemetry_key = fleet::every_robot(fleet::TELEMETRY_KEY);
        let telemetry = {
            let view = Arc::clone(&view);
            session
                .declare_subscriber(&telemetry_key)
                .callback(move |sample| {
                    let Some(robot) = fleet::robot_of(sample.key_expr().as_str()) else {
                        return;
                    };
                    let Ok(value) = serde_json::from_slice(&sample.payload().to_bytes()) else {
                        return;
                    };
                    let stamp = sample
                        .attachment()
                        .and_then(|a| SampleStamp::from_bytes(&a.to_bytes()));
                    lock(&view).telemetry(robot, value, stamp);
                })
                .wait()
                .map_err(|e| format!("cannot subscribe to {telemetry_key}: {e}"))?
        };
        let status_key = fleet::every_robot(fleet::STATUS_KEY);
        let replies = session
            .get(&status_key)
            .timeout(Duration::from_millis(500))
            .wait()
            .map_err(|e| format!("cannot query {status_key}: {e}"))?;
        while let Ok(reply) = replies.recv() {
            let Ok(sample) = reply.result() else { continue };
            let Some(robot) = fleet::robot_of(sample.key_expr().as_str()) else {
                continue;
            };
            if let Ok(value) = serde_json::from_slice(&sample.payload().to_bytes()) {
                let stamp = sample
                    .attachment()
                    .and_then(|a| SampleStamp::from_bytes(&a.to_bytes()));
                lock(&view).telemetry(robot, value, stamp);
            }
        }
        Ok(FleetWatch {
            view,
            _liveliness: liveliness,
            _telemetry: telemetry,
        })
    }

    /// Runs `f` on the view as it is now.
    pub fn with<R>(&self, f: impl FnOnce(&FleetView) -> R) -> R {
        f(&lock(&self.view))
    }
}

fn lock(view: &Mutex<FleetView>) -> std::sync::MutexGuard<'_, FleetView> {
    view.lock().unwrap_or_else(|e| e.into_inner())
}

/// Asks `robot`'s bridge to disarm it and returns the daemon's verdict as the bridge sent it,
/// or why there is none. A denied query looks exactly like an absent robot in zenoh (no
/// reply), so the error says both.
pub fn disarm(session: &Session, robot: &str, timeout: Duration) -> Result<Value, String> {
    let keys = fleet::FleetKeys::new(robot).map_err(|e| e.to_string())?;
    let key = keys.key(fleet::DISARM_KEY);
    let replies = session
        .get(&key)
        .timeout(timeout)
        .wait()
        .map_err(|e| format!("cannot query {key}: {e}"))?;
    let mut refusal = None;
    while let Ok(reply) = replies.recv() {
        match reply.result() {
            Ok(sample) => {
                return serde_json::from_slice(&sample.payload().to_bytes())
                    .map_err(|e| format!("{key}: the answer is not JSON: {e}"))
            }
            Err(e) => refusal = Some(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
        }
    }
    Err(refusal.unwrap_or_else(|| {
        format!(
            "no reply from {key} within {} ms: this desk is not allowed to disarm it (its \
             certificate or the robot's access control), or no bridge serves it (robot not \
             running, or its bridge runs without --allow-disarm)",
            timeout.as_millis()
        )
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn telemetry(mode: &str, misses: u64, p99: u64) -> Value {
        json!({"mode": mode, "fault": "none", "counters": {"deadline_misses": misses},
               "latency_ns": {"end_to_end": {"p99": p99}}})
    }

    #[test]
    fn a_robot_whose_token_ended_is_gone_and_keeps_its_last_telemetry() {
        let mut v = FleetView::default();
        v.liveliness("r1", true);
        v.liveliness("r2", true);
        v.telemetry("r1", telemetry("balancing", 3, 52_000), None);
        v.telemetry("r2", telemetry("disarmed", 0, 40_000), None);
        v.liveliness("r2", false);
        let j = v.json(Instant::now());
        assert_eq!(j["robots"][0]["robot"], "r1");
        assert_eq!(j["robots"][0]["alive"], true);
        assert_eq!(j["robots"][0]["deadline_misses"], 3);
        assert_eq!(j["robots"][0]["end_to_end_p99_ns"], 52_000);
        assert_eq!(j["robots"][1]["alive"], false);
        assert_eq!(j["robots"][1]["mode"], "disarmed");
        let t = v.table(Instant::now());
        assert!(t.lines().nth(2).unwrap().contains("gone"), "{t}");
        assert!(t.contains("52.0"), "{t}");
    }
}
