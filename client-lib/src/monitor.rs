//! The operator side (`balancectl`): read telemetry, send setpoints and requests.
//!
//! Requests, their verdicts and `status` go over the monitor's own operator channel
//! ([`crate::operator`]), so no number of idle monitors, viewers or hostile processes holding
//! shared slots keeps an operator from the daemon. The telemetry feed (the daemon's 10 Hz
//! publish-subscribe service) is a convenience for watching: when all its subscriber slots
//! are taken the monitor says who holds them ([`Monitor::feed_refusal`]) and asks the daemon
//! for its status over the channel instead.

use core::time::Duration;
use std::collections::VecDeque;

use crate::clock::{duration_ns, monotonic_now_ns};
use crate::ipc::{
    self, ConnectError, Connector, IpcNode, IpcSettings, MessagePublishError, MessageReceiveError,
    MessageWaitError, PreciseListener, Sub,
};
use crate::messages::{
    OperatorAnswer, OperatorRequest, OperatorResponse, Request, Setpoint, Telemetry, VerdictEntry,
};
use crate::names::ServiceNames;
use crate::operator::{Awaited, OperatorClient, SERVE_PATIENCE};

/// Builder for [`Monitor`]; see [`Monitor::builder`].
#[derive(Debug, Clone)]
pub struct MonitorBuilder {
    robot: String,
    ipc: IpcSettings,
}

impl MonitorBuilder {
    /// Where iceoryx2 keeps its files; must match the daemon's.
    pub fn ipc(mut self, settings: IpcSettings) -> Self {
        self.ipc = settings;
        self
    }

    /// Creates this monitor's operator channel and subscribes to the telemetry feed where a
    /// slot is free; works whether or not the daemon runs.
    pub fn create(self) -> Result<Monitor, ConnectError> {
        let (names, c, node) = Connector::open(&self.robot, &self.ipc, "monitor")?;
        let (feed, feed_refusal) = match TelemetryFeed::open(&c, &node, &names) {
            Ok(feed) => (Some(feed), None),
            Err(why) => (None, Some(why)),
        };
        let operator = OperatorClient::open(&c, &node, &names)?;
        Ok(Monitor {
            feed,
            feed_refusal,
            operator,
            awaited: Vec::new(),
            answers: VecDeque::new(),
            _node: node,
            names,
            latest: None,
            last_seq: 0,
        })
    }
}

/// The daemon's telemetry service, read as a subscriber.
struct TelemetryFeed {
    subscriber: Sub<Telemetry>,
    listener: PreciseListener,
}

impl TelemetryFeed {
    /// Subscribes; the error names who holds the slots when there is none.
    fn open(c: &Connector, node: &IpcNode, names: &ServiceNames) -> Result<Self, String> {
        let (subscriber, listener) = c
            .subscribing(node, names, &ipc::TELEMETRY)
            .map_err(|e| e.to_string())?;
        Ok(Self {
            subscriber,
            listener,
        })
    }
}

/// An operator's connection to a daemon: telemetry in, setpoints and requests out, each
/// request answered on the monitor's own channel.
///
/// A request is sent only once the daemon serves the channel ([`Monitor::send_setpoint`]
/// waits for that), so no request is left behind for a daemon started later: an old "arm"
/// never acts.
///
/// Not `Send`: build it on the thread that uses it.
///
/// An operator's request to a robot whose daemon is not running is refused, never left
/// waiting for a daemon started later (here nothing serves `doc-robot`):
///
/// ```
/// use balance_client::{MessagePublishError, Monitor, IpcSettings, Request};
/// use std::time::Duration;
///
/// let ipc = IpcSettings {
///     root_path: Some(std::env::temp_dir().join("balance-doc-monitor")),
///     prefix: format!("docmon{}_", std::process::id()),
/// };
/// let mut monitor = Monitor::builder("doc-robot").ipc(ipc).create()?;
/// assert!(monitor.status(Duration::from_millis(20))?.is_none());
/// match monitor.send_request(Request::Arm) {
///     Err(MessagePublishError::NotServed { .. }) => {} // `balancectl arm` exits 3 on this
///     other => panic!("an arm without a daemon must be refused, got {other:?}"),
/// }
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Monitor {
    feed: Option<TelemetryFeed>,
    feed_refusal: Option<String>,
    operator: OperatorClient,
    awaited: Vec<Awaited>,
    /// Responses received and not yet handed out, oldest first.
    answers: VecDeque<(u64, VerdictEntry, Telemetry)>,
    _node: IpcNode,
    names: ServiceNames,
    latest: Option<Telemetry>,
    last_seq: u64,
}

/// How long a status request waits for its answer when the caller did not say.
const STATUS_PATIENCE: Duration = Duration::from_millis(200);

impl Monitor {
    /// Starts configuring a monitor for `robot_name`.
    pub fn builder(robot_name: &str) -> MonitorBuilder {
        MonitorBuilder {
            robot: robot_name.to_owned(),
            ipc: IpcSettings::default(),
        }
    }

    /// The service names this monitor uses.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// Why this monitor reads no telemetry feed (every subscriber slot was taken, naming the
    /// processes that hold them); `None` when it is subscribed. Without the feed, telemetry
    /// comes from status requests on the monitor's own channel.
    pub fn feed_refusal(&self) -> Option<&str> {
        self.feed_refusal.as_deref()
    }

    /// The daemon's telemetry as of now, asked on this monitor's own channel (never through
    /// a shared slot); `Ok(None)` when no daemon answered within `timeout`.
    pub fn status(&mut self, timeout: Duration) -> Result<Option<Telemetry>, MessageWaitError> {
        let pending = match self
            .operator
            .send(&self._node, &OperatorRequest::status(), timeout)
        {
            Ok(pending) => pending,
            Err(_) => return Ok(None),
        };
        let awaited = Awaited::new(0, Request::None.code(), pending);
        let deadline = monotonic_now_ns().saturating_add(duration_ns(timeout));
        loop {
            for response in awaited
                .responses()
                .map_err(|e| MessageWaitError::Receive(e.0))?
            {
                if response.decode_answer() == Ok(OperatorAnswer::Status) {
                    self.latest = Some(response.telemetry);
                    return Ok(self.latest);
                }
            }
            if monotonic_now_ns() >= deadline {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// The newest telemetry seen so far (kept across calls), or `None` if none arrived: from
    /// the feed, or, without one, a status request.
    pub fn latest_telemetry(&mut self) -> Result<Option<Telemetry>, MessageReceiveError> {
        match &self.feed {
            Some(feed) => {
                if let Some(t) = ipc::receive_newest(&feed.subscriber)? {
                    self.latest = Some(t);
                }
            }
            None => {
                let _ = self.status(STATUS_PATIENCE);
            }
        }
        Ok(self.latest)
    }

    /// Waits up to `timeout` for telemetry newer than what this monitor has seen and
    /// returns it; `Ok(None)` on timeout. Without a feed it asks for a status.
    pub fn wait_telemetry(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<Telemetry>, MessageWaitError> {
        let Some(feed) = &self.feed else {
            return self.status(timeout);
        };
        feed.listener.wait_for(timeout, || {
            let got = ipc::receive_newest(&feed.subscriber)?;
            if got.is_some() {
                self.latest = got;
            }
            Ok(got)
        })
    }

    /// Sends a setpoint on this monitor's channel, once the daemon serves it (waiting up to
    /// [`SERVE_PATIENCE`]). Overwrites `seq` with `CLOCK_MONOTONIC` ns (strictly increasing
    /// for this monitor), by which [`Monitor::wait_verdict`] finds its answer; returns it.
    pub fn send_setpoint(&mut self, setpoint: &Setpoint) -> Result<u64, MessagePublishError> {
        let seq = monotonic_now_ns().max(self.last_seq + 1);
        let mut s = *setpoint;
        s.seq = seq;
        let pending =
            self.operator
                .send(&self._node, &OperatorRequest::setpoint(s), SERVE_PATIENCE)?;
        self.awaited.push(Awaited::new(seq, s.request, pending));
        self.last_seq = seq;
        Ok(seq)
    }

    /// Moves every response that arrived into `answers`, and forgets requests whose every
    /// answer came.
    fn collect(&mut self) -> Result<(), MessageReceiveError> {
        let mut finished = Vec::new();
        for (i, awaited) in self.awaited.iter().enumerate() {
            for response in awaited.responses()? {
                let last = is_last_answer(&response, awaited.request);
                self.latest = Some(response.telemetry);
                self.answers.push_back((
                    awaited.operator_seq,
                    response.entry(awaited.request),
                    response.telemetry,
                ));
                if last {
                    finished.push(i);
                }
            }
        }
        for i in finished.into_iter().rev() {
            self.awaited.remove(i);
        }
        Ok(())
    }

    /// Waits up to `timeout` for the daemon's next answer to setpoint or request `seq` (the
    /// value [`Monitor::send_setpoint`] returned): its verdict, under the daemon's own number
    /// for the request (what its log shows), and the telemetry of right after it. A bring-up request is answered twice (the verdict, then the pulse's result,
    /// [`crate::RequestVerdict::is_bringup_result`]): call again for the second.
    pub fn wait_verdict(
        &mut self,
        seq: u64,
        timeout: Duration,
    ) -> Result<VerdictWait, MessageWaitError> {
        let deadline = monotonic_now_ns().saturating_add(duration_ns(timeout));
        loop {
            self.collect().map_err(|e| MessageWaitError::Receive(e.0))?;
            if let Some(at) = self.answers.iter().position(|(s, _, _)| *s == seq) {
                let (_, entry, telemetry) = self.answers.remove(at).expect("found above");
                return Ok(VerdictWait::Verdict { entry, telemetry });
            }
            if monotonic_now_ns() >= deadline {
                return Ok(VerdictWait::NotTaken);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Sends a mode request (see [`Setpoint::request`]: the daemon ignores the trajectories
    /// of a request). Returns the `seq` used.
    pub fn send_request(&mut self, request: Request) -> Result<u64, MessagePublishError> {
        self.send_setpoint(&Setpoint::request(request))
    }
}

/// Whether `response` is the last one its request gets: a bring-up request accepted gets
/// its pulse's result after the verdict.
fn is_last_answer(response: &OperatorResponse, request: u32) -> bool {
    match response.decode_answer() {
        Ok(OperatorAnswer::Verdict) => !response.entry(request).result_follows(),
        _ => true,
    }
}

/// What became of one setpoint or request, as [`Monitor::wait_verdict`] found it.
#[derive(Debug, Clone, Copy, PartialEq)]
// Returned once per request and matched at once, never stored in bulk: boxing the
// telemetry would cost an allocation per answer for nothing.
#[allow(clippy::large_enum_variant)]
pub enum VerdictWait {
    /// The daemon's verdict ([`VerdictEntry::decode_verdict`]) and the telemetry that carried
    /// it (its mode is the mode right after the verdict).
    Verdict {
        /// The daemon's entry for this `seq`.
        entry: VerdictEntry,
        /// The telemetry message that carried it.
        telemetry: Telemetry,
    },
    /// No answer within the timeout: the daemon has not acted on it yet (a bring-up pulse
    /// still runs), or it stopped.
    NotTaken,
}
