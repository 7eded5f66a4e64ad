//! The QoS of every service of a robot, and the daemon's limit on operator channels: the
//! numbers that fix how many ports each service admits and how much of `/dev/shm` a robot
//! takes. A leaf module, so both the connector (which asks iceoryx2 for exactly these) and the
//! shared-memory estimate (which sizes the segments from them) can read it.

/// Publish-subscribe QoS. iceoryx2 fixes these when the first peer creates the service and
/// checks them when another opens it, so they live here, once. iceoryx2's own check on open
/// is a minimum (a service that admits 8 subscribers satisfies a request for 1), so every
/// connection of this crate also compares the opened service's settings with these, field by
/// field: a service that some other process created with more slots is refused
/// ([`ConnectError::QosMismatch`](crate::ConnectError::QosMismatch)), instead of quietly
/// admitting the ports these limits exist to keep out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PubSubQos {
    /// Publishers the service admits; 1 makes a second publisher fail to connect.
    pub max_publishers: usize,
    /// Subscribers the service admits.
    pub max_subscribers: usize,
    /// Samples a subscriber queues before the oldest is overwritten.
    pub subscriber_max_buffer_size: usize,
    /// Samples a late subscriber receives on connecting.
    pub history_size: usize,
    /// Overwrite the oldest queued sample instead of blocking the publisher.
    pub enable_safe_overflow: bool,
    /// Processes (nodes) that may open the service.
    pub max_nodes: usize,
}

impl PubSubQos {
    /// `builder` asking for exactly these limits: how the connector opens every
    /// publish-subscribe service, and how a test opening a raw service beside it must (iceoryx2
    /// refuses a service whose limits differ from its creator's).
    pub fn request<T, S>(
        &self,
        builder: iceoryx2::service::builder::publish_subscribe::Builder<T, (), S>,
    ) -> iceoryx2::service::builder::publish_subscribe::Builder<T, (), S>
    where
        T: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend,
        S: iceoryx2::service::Service,
    {
        builder
            .max_publishers(self.max_publishers)
            .max_subscribers(self.max_subscribers)
            .subscriber_max_buffer_size(self.subscriber_max_buffer_size)
            .history_size(self.history_size)
            .enable_safe_overflow(self.enable_safe_overflow)
            .max_nodes(self.max_nodes)
    }
}

/// Event QoS, for the `…-event` services.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventQos {
    /// Notifiers the service admits.
    pub max_notifiers: usize,
    /// Listeners the service admits.
    pub max_listeners: usize,
    /// Processes (nodes) that may open the service.
    pub max_nodes: usize,
}

/// Request-response QoS, for the operator channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RequestResponseQos {
    /// Clients the service admits.
    pub max_clients: usize,
    /// Servers the service admits.
    pub max_servers: usize,
    /// Requests one client may have unanswered; one more fails at the sender.
    pub max_active_requests_per_client: usize,
    /// Responses queued for one request.
    pub max_response_buffer_size: usize,
    /// Processes (nodes) that may open the service.
    pub max_nodes: usize,
}

/// An operator's own channel: the operator is its one client, the daemon its one server
/// (so no third process can answer in the daemon's place once the daemon serves it).
/// Four requests may wait unanswered: `balancectl` has one at a time, and a flood beyond
/// that fails at its sender, which so learns. Two responses per request: a verdict and
/// a bring-up pulse's result.
pub const OPERATOR: RequestResponseQos = RequestResponseQos {
    max_clients: 1,
    max_servers: 1,
    max_active_requests_per_client: 4,
    max_response_buffer_size: 2,
    max_nodes: 2,
};

/// The operators' knock: many notifiers, each held only for one notify; one listener,
/// the daemon's statistics thread (a second daemon of the robot cannot start anyway).
pub const OPERATOR_EVENT: EventQos = EventQos {
    max_notifiers: 16,
    max_listeners: 2,
    max_nodes: 20,
};

/// State, driver → daemon. Newest value wins: a one-slot buffer with safe overflow and
/// no history, so the daemon never computes on a queued old sample and a restarted
/// daemon never sees one from before it started. Exactly one publisher: one driver per
/// robot. A second process cannot publish samples at all (its publisher fails to
/// connect), so no other process can feed the controller a fake state or interleave
/// samples with the genuine driver's. A restarted driver gets in once iceoryx2 has
/// reclaimed its dead predecessor's slot (dead-node cleanup when the new node is created,
/// see [`IpcSettings::to_config`](crate::IpcSettings::to_config)).
///
/// Exactly one subscriber, the daemon's control thread: nothing else in the design reads
/// state (recorders and viewers read the daemon's `trace`, which carries every sample
/// the daemon took), and a second reader would only watch the driver's session and seq.
/// Those do not identify a driver (the daemon follows the sample's publisher port,
/// [`PublisherPort`](crate::PublisherPort)); still, nothing needs them handed out.
pub const STATE: PubSubQos = PubSubQos {
    max_publishers: 1,
    max_subscribers: 1,
    subscriber_max_buffer_size: 1,
    history_size: 0,
    enable_safe_overflow: true,
    max_nodes: 8,
};

/// Commands, daemon → driver. Newest value wins, as for state. Exactly one publisher, so
/// a second daemon for the same robot cannot create its command publisher: two
/// controllers commanding one motor is the failure this prevents. Exactly one
/// subscriber, the driver's: a command answers the driver's sample (`answers_seq`,
/// `answers_session_id`), and the driver is the only process that applies one; a viewer
/// sees every command in the `trace`. A process that wants to read the commands must
/// take the driver's slot, which only a driver that has died frees.
pub const COMMAND: PubSubQos = PubSubQos {
    max_publishers: 1,
    max_subscribers: 1,
    subscriber_max_buffer_size: 1,
    history_size: 0,
    enable_safe_overflow: true,
    max_nodes: 8,
};

/// Telemetry, daemon → monitors. History 1 so a monitor that connects late sees the
/// last message at once; many monitors; one publisher (the daemon).
pub const TELEMETRY: PubSubQos = PubSubQos {
    max_publishers: 1,
    max_subscribers: 8,
    subscriber_max_buffer_size: 1,
    history_size: 1,
    enable_safe_overflow: true,
    max_nodes: 12,
};

/// Trace batches (every cycle), daemon → recorders and live viewers. A deep queue, so a
/// viewer that is descheduled for a while still sees every cycle (48 batches hold about a
/// second up to 3.2 kHz: a batch is flushed every 20 ms or when 64 cycles fill it); safe
/// overflow, so a stuck viewer costs itself the oldest batches (a gap in `batch_seq`) and
/// never blocks the daemon. No history: a viewer shows the run from when it connects.
/// Three viewers at most: each costs the daemon about 1 MiB of `/dev/shm`.
pub const TRACE: PubSubQos = PubSubQos {
    max_publishers: 1,
    max_subscribers: 3,
    subscriber_max_buffer_size: 48,
    history_size: 0,
    enable_safe_overflow: true,
    max_nodes: 12,
};

/// Every `…-event` service. Generous: exclusivity is enforced by the publisher limits.
pub const EVENT: EventQos = EventQos {
    max_notifiers: 4,
    max_listeners: 8,
    max_nodes: 12,
};

/// Operator channels (each a request-response service with [`OPERATOR`]) the daemon keeps
/// open at once; a new one beyond this closes the least recently active (whose owner is
/// served again when it next asks).
pub const MAX_OPEN_CHANNELS: usize = 16;
