//! Operator channels: how `balancectl` (any [`crate::Monitor`]) reaches the daemon whatever
//! else runs on the robot computer.
//!
//! A shared service has a fixed number of ports, and iceoryx2 cannot take a port back from a
//! live process: eight idle monitors once held every slot of the setpoint and telemetry
//! services, and `balancectl disarm` could no longer reach a balancing robot. So every
//! operator opens a request-response service of its own, `balanced/<robot>/operator/<id>`
//! (one client: it; one server: the daemon), and the daemon's statistics thread finds new
//! channels by listing the robot's services ([`OperatorServer::serve`]). No shared slot
//! stands between an operator and the daemon: idle channels cost the daemon nothing but an
//! entry in its table, and the least recently active is closed when a new one needs its
//! place (its owner is served again, reopened, when it next asks).
//!
//! Finding a channel by listing takes the daemon a directory scan, so an operator also
//! knocks: it opens `balanced/<robot>/operator-event`, notifies once and lets go at once, so
//! that knocking holds no slot either. The daemon scans on a knock and every
//! [`SCAN_INTERVAL`] regardless, so a knock that could not be made (every notifier slot
//! taken at that instant) costs latency, never the request.
//!
//! Every request gets a response: a status, or the control loop's verdict with the
//! telemetry of the moment right after it. One request per channel is with the control loop
//! at a time and channels take turns, so one operator's flood cannot starve another's
//! request; a channel's own backlog is bounded by its `max_active_requests_per_client`
//! ([`qos::OPERATOR`]), and a request beyond it fails at the sender
//! ([`crate::MessagePublishError::Busy`]), which therefore always knows. The daemon counts
//! what it received, answered and could not answer (the sender left first).

use core::time::Duration;
use std::collections::VecDeque;

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::node::{DeadNodeView, NodeView};
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::{Client, RequestSendError};
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::request_response;

use crate::clock::monotonic_now_ns;
use crate::discovery::is_daemon_node;
use crate::ipc::{
    ConnectError, Connector, IpcNode, IpcSettings, MessagePublishError, MessageReceiveError,
    WireMessage,
};
use crate::messages::{
    OperatorAnswer, OperatorAsk, OperatorRequest, OperatorResponse, RequestVerdict, Setpoint,
    Telemetry, VerdictEntry,
};
use crate::names::ServiceNames;
use crate::qos;

/// Removes what dead nodes of the robot's namespace left behind, except a dead daemon's (its
/// telemetry node and every other node of its process): a scan runs every 200 ms in every
/// daemon of the prefix, and reaping a killed neighbour there would hide it from `balancectl
/// list`, which shows it `dead (pid N)` until its own restart, a driver or a `balancectl` of
/// the prefix reclaims it.
fn reclaim_dead_nodes_but_daemons(node: &IpcNode) {
    let mut dead = Vec::new();
    let _ = IpcNode::list(node.config(), |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    let pid = |view: &DeadNodeView<ipc::Service>| view.details().as_ref().map(|d| d.process_id());
    let dead_daemons: Vec<_> = dead
        .iter()
        .filter(|v| {
            v.details()
                .as_ref()
                .is_some_and(|d| is_daemon_node(d.name().as_str()))
        })
        .filter_map(pid)
        .collect();
    for view in dead {
        if !pid(&view).is_some_and(|p| dead_daemons.contains(&p)) {
            let _ = view.try_remove_stale_resources();
        }
    }
}

type Factory =
    request_response::PortFactory<ipc::Service, OperatorRequest, (), OperatorResponse, ()>;
type OpClient = Client<ipc::Service, OperatorRequest, (), OperatorResponse, ()>;
type OpServer = Server<ipc::Service, OperatorRequest, (), OperatorResponse, ()>;
type OpPending = PendingResponse<ipc::Service, OperatorRequest, (), OperatorResponse, ()>;
type OpActive = ActiveRequest<ipc::Service, OperatorRequest, (), OperatorResponse, ()>;

impl WireMessage for OperatorRequest {
    const TYPE_NAME: &'static str = "balanced.OperatorRequest.v1";
}
impl WireMessage for OperatorResponse {
    const TYPE_NAME: &'static str = "balanced.OperatorResponse.v1";
}

/// How often the daemon lists the robot's services for new operator channels when nobody
/// knocks.
pub const SCAN_INTERVAL: Duration = Duration::from_millis(200);

/// The shortest time between two listings however often operators knock: a process that
/// knocks without pause costs the daemon's statistics thread one listing per this, not one
/// per pass.
pub const MIN_SCAN_INTERVAL: Duration = Duration::from_millis(10);

pub use crate::qos::MAX_OPEN_CHANNELS;

/// How long an operator waits for the daemon to open its channel before a request counts as
/// not served: a scan interval and a knock's round, with room for a loaded machine.
pub const SERVE_PATIENCE: Duration = Duration::from_millis(1000);

/// Opens an operator channel's service: one client, one server, the request-response QoS.
fn channel_factory(c: &Connector, node: &IpcNode, service: &str) -> Result<Factory, ConnectError> {
    let q = &qos::OPERATOR;
    node.service_builder(&c.service_name(service)?)
        .request_response::<OperatorRequest, OperatorResponse>()
        .max_clients(q.max_clients)
        .max_servers(q.max_servers)
        .max_active_requests_per_client(q.max_active_requests_per_client)
        .max_response_buffer_size(q.max_response_buffer_size)
        .max_nodes(q.max_nodes)
        .open_or_create()
        .map_err(|e| c.open_error(service, e.to_string()))
}

/// A name no other operator has: pid, a per-process counter and the clock.
fn channel_id() -> String {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    format!(
        "{}-{}-{:x}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed),
        monotonic_now_ns()
    )
}

/// An operator's end of its channel (the client). Not `Send`, like every port.
pub(crate) struct OperatorClient {
    client: OpClient,
    factory: Factory,
    knock_service: String,
    connector: Connector,
}

impl OperatorClient {
    /// Creates this operator's channel under `node`.
    pub(crate) fn open(
        c: &Connector,
        node: &IpcNode,
        names: &ServiceNames,
    ) -> Result<Self, ConnectError> {
        let service = names.operator_channel(&channel_id());
        let factory = channel_factory(c, node, &service)?;
        let client = factory
            .client_builder()
            .create()
            .map_err(|e| c.port_error(&service, "operator client", e.to_string()))?;
        Ok(Self {
            client,
            factory,
            knock_service: names.operator_event().to_owned(),
            connector: c.clone(),
        })
    }

    /// Tells the daemon a channel wants serving: notify once on the robot's operator event,
    /// holding the notifier only for that. Best effort: the daemon also scans on its own.
    fn knock(&self, node: &IpcNode) {
        if let Ok(event) = self
            .connector
            .event(node, &self.knock_service, &qos::OPERATOR_EVENT)
        {
            if let Ok(notifier) = event.notifier_builder().create() {
                let _ = notifier.notify();
            }
        }
    }

    fn served(&self) -> bool {
        self.factory.dynamic_config().number_of_servers() > 0
    }

    /// Sends `request` once the daemon serves this channel, waiting up to `patience` for it
    /// (knocking meanwhile). The response arrives on the returned handle.
    pub(crate) fn send(
        &mut self,
        node: &IpcNode,
        request: &OperatorRequest,
        patience: Duration,
    ) -> Result<OpPending, MessagePublishError> {
        let started = monotonic_now_ns();
        let deadline = started.saturating_add(patience.as_nanos() as u64);
        let mut next_knock = started;
        loop {
            let now = monotonic_now_ns();
            if self.served() {
                let pending = self
                    .client
                    .loan_uninit()
                    .map_err(MessagePublishError::Loan)?
                    .write_payload(*request)
                    .send()
                    .map_err(|e| match e {
                        RequestSendError::ExceedsMaxActiveRequests => MessagePublishError::Busy,
                        RequestSendError::SendError(e) => MessagePublishError::Send(e),
                    })?;
                if pending.number_of_server_connections() > 0 {
                    return Ok(pending);
                }
                // The daemon let the channel go between the check and the send (it closed
                // the least recently active one): ask again.
            }
            if now >= deadline {
                return Err(MessagePublishError::NotServed {
                    waited_ms: (now - started) / 1_000_000,
                });
            }
            if now >= next_knock {
                self.knock(node);
                next_knock = now + 50_000_000;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// One request an operator is waiting on.
pub(crate) struct Awaited {
    pub(crate) operator_seq: u64,
    pub(crate) request: u32,
    pending: OpPending,
}

impl Awaited {
    pub(crate) fn new(operator_seq: u64, request: u32, pending: OpPending) -> Self {
        Self {
            operator_seq,
            request,
            pending,
        }
    }

    /// Responses that arrived since the last call.
    pub(crate) fn responses(&self) -> Result<Vec<OperatorResponse>, MessageReceiveError> {
        let mut out = Vec::new();
        while let Some(response) = self.pending.receive().map_err(MessageReceiveError)? {
            out.push(*response.payload());
        }
        Ok(out)
    }
}

/// The daemon's counts of its operators' requests: every request received is answered, or
/// counted as unanswered when its sender left before the answer could be delivered.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OperatorCounts {
    /// Requests taken from operator channels (statuses included).
    pub received: u64,
    /// Requests answered: a status, or a verdict (a bring-up result is a second answer to
    /// one request and not counted again).
    pub answered: u64,
    /// Requests received but never answered: the operator left (or its channel was closed)
    /// before the answer was ready.
    pub unanswered: u64,
}

/// A channel the daemon serves.
struct Channel {
    name: String,
    factory: Factory,
    server: OpServer,
    /// The request handed to the control loop, whose verdict this channel waits for: at most
    /// one at a time, so channels take turns.
    in_control: Option<u64>,
    last_active_ns: u64,
}

/// A request with the control loop (or a bring-up pulse that will report), by the daemon's
/// own number.
struct InControl {
    daemon_seq: u64,
    operator_seq: u64,
    channel: String,
    request: OpActive,
    /// A bring-up request whose verdict was sent: its result follows.
    awaiting_result: bool,
}

/// What the daemon does with one operator's setpoint: hand it to the control loop
/// (`Ok(())`), or not now because the control loop's queue is full (`Err` gives it back,
/// and the channel keeps the request queued for the next pass).
pub trait ControlQueue {
    /// Whether a setpoint can be taken now.
    fn has_room(&self) -> bool;
    /// Takes `setpoint` (its `seq` is the daemon's number).
    fn push(&mut self, setpoint: Setpoint);
}

/// A queue with room for everything, in arrival order: a stand-in daemon's, or a test's, that
/// judges each setpoint itself right after the pass that took it.
impl ControlQueue for Vec<Setpoint> {
    fn has_room(&self) -> bool {
        true
    }

    fn push(&mut self, setpoint: Setpoint) {
        Vec::push(self, setpoint);
    }
}

/// The daemon's end of every operator channel of one robot (the statistics thread's).
pub struct OperatorServer {
    node: IpcNode,
    connector: Connector,
    prefix: String,
    knock: Option<iceoryx2::port::listener::Listener<ipc::Service>>,
    _knock_factory: crate::ipc::EventFactory,
    channels: Vec<Channel>,
    in_control: VecDeque<InControl>,
    next_scan_ns: u64,
    /// When the last listing was made.
    last_scan_ns: u64,
    /// Where the round-robin pass starts next time.
    turn: usize,
    next_daemon_seq: u64,
    counts: OperatorCounts,
    scan_errors: u64,
}

impl OperatorServer {
    /// Listens for knocks on `robot`'s operator event; channels are found by [`Self::serve`].
    pub fn open(robot: &str, settings: &IpcSettings) -> Result<Self, ConnectError> {
        let (names, connector, node) = Connector::open(robot, settings, "operators")?;
        let knock_factory = connector.event(&node, names.operator_event(), &qos::OPERATOR_EVENT)?;
        let knock = knock_factory.listener_builder().create().ok();
        Ok(Self {
            node,
            prefix: names.operator_channel(""),
            connector,
            knock,
            _knock_factory: knock_factory,
            channels: Vec::new(),
            in_control: VecDeque::new(),
            next_scan_ns: 0,
            last_scan_ns: 0,
            turn: 0,
            next_daemon_seq: 1,
            counts: OperatorCounts::default(),
            scan_errors: 0,
        })
    }

    /// What was received, answered and left unanswered so far.
    pub fn counts(&self) -> OperatorCounts {
        self.counts
    }

    /// Service listings that failed (the root unreadable for a moment); the next scan retries.
    pub fn scan_errors(&self) -> u64 {
        self.scan_errors
    }

    /// Channels open now.
    pub fn open_channels(&self) -> usize {
        self.channels.len()
    }

    /// One pass: finds new channels when knocked or due, closes those whose operator left,
    /// answers statuses with `status()` and hands setpoints to `queue`, one request per
    /// channel, channels in turn.
    pub fn serve(
        &mut self,
        now_ns: u64,
        queue: &mut impl ControlQueue,
        mut status: impl FnMut() -> Telemetry,
    ) {
        let knocked = self
            .knock
            .as_ref()
            .is_some_and(|l| l.try_wait(|_| {}).is_ok_and(|n| n > 0));
        let knock_heard = knocked
            && now_ns.saturating_sub(self.last_scan_ns) >= MIN_SCAN_INTERVAL.as_nanos() as u64;
        if knock_heard || now_ns >= self.next_scan_ns {
            self.next_scan_ns = now_ns + SCAN_INTERVAL.as_nanos() as u64;
            self.last_scan_ns = now_ns;
            self.scan();
        }
        let n = self.channels.len();
        for i in 0..n {
            let index = (self.turn + i) % n;
            if self.channels[index].in_control.is_some() {
                continue;
            }
            if !queue.has_room() {
                break;
            }
            let Ok(Some(request)) = self.channels[index].server.receive() else {
                continue;
            };
            self.counts.received += 1;
            self.channels[index].last_active_ns = now_ns;
            let asked = *request.payload();
            match asked.decode_ask() {
                Ok(OperatorAsk::Status) => {
                    let response = OperatorResponse {
                        answer: OperatorAnswer::Status.code(),
                        telemetry: status(),
                        ..OperatorResponse::default()
                    };
                    self.respond(&request, &response);
                }
                Ok(OperatorAsk::Setpoint) => {
                    let daemon_seq = self.next_daemon_seq;
                    self.next_daemon_seq += 1;
                    let mut setpoint = asked.setpoint;
                    setpoint.seq = daemon_seq;
                    queue.push(setpoint);
                    self.channels[index].in_control = Some(daemon_seq);
                    self.in_control.push_back(InControl {
                        daemon_seq,
                        operator_seq: asked.setpoint.seq,
                        channel: self.channels[index].name.clone(),
                        request,
                        awaiting_result: false,
                    });
                }
                Err(_) => {
                    let response = OperatorResponse {
                        operator_seq: asked.setpoint.seq,
                        answer: OperatorAnswer::Verdict.code(),
                        verdict: RequestVerdict::UnknownRequest.code(),
                        telemetry: status(),
                        ..OperatorResponse::default()
                    };
                    self.respond(&request, &response);
                }
            }
        }
        if n > 0 {
            self.turn = (self.turn + 1) % n;
        }
    }

    /// Sends `response`; counts the request answered or, when its operator is gone,
    /// unanswered. Returns whether it was delivered.
    fn respond(&mut self, request: &OpActive, response: &OperatorResponse) -> bool {
        let delivered = deliver(request, response);
        if delivered {
            self.counts.answered += 1;
        } else {
            self.counts.unanswered += 1;
        }
        delivered
    }

    /// The control loop's verdict on request `entry.seq` (the daemon's number), with the
    /// telemetry of right after it. A verdict for a request no channel sent (none, or its
    /// channel was closed) is ignored.
    pub fn verdict(&mut self, entry: &VerdictEntry, telemetry: &Telemetry) {
        let Some(at) = self
            .in_control
            .iter()
            .position(|r| r.daemon_seq == entry.seq && !r.awaiting_result)
        else {
            return;
        };
        let response = OperatorResponse {
            operator_seq: self.in_control[at].operator_seq,
            daemon_seq: entry.seq,
            answer: OperatorAnswer::Verdict.code(),
            verdict: entry.verdict,
            telemetry: *telemetry,
        };
        let mut taken = self.in_control.remove(at).expect("found above");
        let delivered = self.respond(&taken.request, &response);
        if let Some(c) = self.channels.iter_mut().find(|c| c.name == taken.channel) {
            c.in_control = None;
        }
        if delivered && entry.result_follows() {
            // The pulse's result is a second response to the same request.
            taken.awaiting_result = true;
            self.in_control.push_back(taken);
        }
    }

    /// A bring-up pulse's result, for the request that started it (the daemon's number).
    pub fn bringup_result(&mut self, entry: &VerdictEntry, telemetry: &Telemetry) {
        let Some(at) = self
            .in_control
            .iter()
            .position(|r| r.daemon_seq == entry.seq && r.awaiting_result)
        else {
            return;
        };
        let done = self.in_control.remove(at).expect("found above");
        let response = OperatorResponse {
            operator_seq: done.operator_seq,
            daemon_seq: entry.seq,
            answer: OperatorAnswer::BringUpResult.code(),
            verdict: entry.verdict,
            telemetry: *telemetry,
        };
        // Its request was answered already; a result nobody reads is not counted again.
        let _ = deliver(&done.request, &response);
    }

    /// Lists the robot's operator channels: opens the new ones, closes those whose operator
    /// left, and keeps at most [`MAX_OPEN_CHANNELS`] (closing the least recently active).
    fn scan(&mut self) {
        let mut listed: Vec<String> = Vec::new();
        let prefix = self.prefix.clone();
        let result = ipc::Service::list(&self.connector.config, |details| {
            let name = details.static_details.name().as_str();
            let request_response = matches!(
                details.static_details.messaging_pattern(),
                iceoryx2::service::static_config::messaging_pattern::MessagingPattern::RequestResponse(_)
            );
            if name.starts_with(&prefix) && request_response {
                listed.push(name.to_owned());
            }
            CallbackProgression::Continue
        });
        if result.is_err() {
            self.scan_errors += 1;
            return;
        }
        // Close channels whose operator is gone (no client port left).
        let mut closed = Vec::new();
        self.channels.retain(|c| {
            let alive = c.factory.dynamic_config().number_of_clients() > 0;
            if !alive {
                closed.push(c.name.clone());
            }
            alive
        });
        for name in closed {
            self.forget_channel(&name);
        }
        // Dead operators' ports are reclaimed here too (a killed balancectl leaves its
        // client port behind until someone cleans up after its node).
        reclaim_dead_nodes_but_daemons(&self.node);
        for name in listed {
            if self.channels.iter().any(|c| c.name == name) {
                continue;
            }
            if self.channels.len() >= MAX_OPEN_CHANNELS && !self.close_least_recent() {
                break;
            }
            if let Some(channel) = self.open_channel(&name) {
                self.channels.push(channel);
            }
        }
    }

    fn open_channel(&self, name: &str) -> Option<Channel> {
        let factory = channel_factory(&self.connector, &self.node, name).ok()?;
        if factory.dynamic_config().number_of_clients() == 0 {
            return None;
        }
        let server = factory.server_builder().create().ok()?;
        // Never active yet: of the channels to close for a new one, those that never asked
        // go first, so an operator that is being served keeps its channel.
        Some(Channel {
            name: name.to_owned(),
            factory,
            server,
            in_control: None,
            last_active_ns: 0,
        })
    }

    /// Closes the least recently active channel that has nothing with the control loop and
    /// no request waiting (closing it would lose that request); false when none qualifies.
    fn close_least_recent(&mut self) -> bool {
        let victim = self
            .channels
            .iter()
            .enumerate()
            .filter(|(_, c)| c.in_control.is_none() && c.server.has_requests() == Ok(false))
            .min_by_key(|(_, c)| c.last_active_ns)
            .map(|(i, _)| i);
        match victim {
            Some(i) => {
                let name = self.channels.remove(i).name;
                self.forget_channel(&name);
                true
            }
            None => false,
        }
    }

    /// Drops what a closed channel still had with the control loop: counted unanswered
    /// unless it was only waiting for a bring-up result (its request was answered).
    fn forget_channel(&mut self, name: &str) {
        let mut unanswered = 0;
        self.in_control.retain(|r| {
            let keep = r.channel != name;
            if !keep && !r.awaiting_result {
                unanswered += 1;
            }
            keep
        });
        self.counts.unanswered += unanswered;
    }
}

/// Sends `response` to the operator of `request`; false when it is gone.
fn deliver(request: &OpActive, response: &OperatorResponse) -> bool {
    request.is_connected() && request.send_copy(*response).is_ok()
}
