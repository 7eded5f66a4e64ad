//! The daemon's stats-thread side: publish telemetry.

use crate::ipc::{
    self, ConnectError, Connector, IpcNode, IpcNotifier, IpcSettings, MessagePublishError, Pub,
};
use crate::messages::Telemetry;
use crate::names::ServiceNames;

/// The role in the daemon's telemetry node name: the one node of a robot that only its daemon
/// creates, which is how [`crate::discovery`] knows whether a robot's daemon is alive.
pub(crate) const NODE_ROLE: &str = "telemetry";

/// Builder for [`TelemetryPublisher`]; see [`TelemetryPublisher::builder`].
#[derive(Debug, Clone)]
pub struct TelemetryPublisherBuilder {
    robot: String,
    ipc: IpcSettings,
}

impl TelemetryPublisherBuilder {
    /// Where iceoryx2 keeps its files; must match the monitors'.
    pub fn ipc(mut self, settings: IpcSettings) -> Self {
        self.ipc = settings;
        self
    }

    /// Opens (or creates) the telemetry services. Fails with
    /// [`ConnectError::AlreadyPublished`] if another daemon publishes telemetry for the robot.
    pub fn create(self) -> Result<TelemetryPublisher, ConnectError> {
        let (names, c, node) = Connector::open(&self.robot, &self.ipc, NODE_ROLE)?;
        let (publisher, notifier) =
            c.publishing(&node, &names, &ipc::TELEMETRY, "balanced daemon")?;
        Ok(TelemetryPublisher {
            publisher,
            notifier,
            _node: node,
            names,
        })
    }
}

/// Publishes [`Telemetry`] for monitors. Used from the daemon's non-real-time stats thread,
/// never the control thread: telemetry is reported after the fact.
///
/// Not `Send`: build it on the thread that publishes.
pub struct TelemetryPublisher {
    publisher: Pub<Telemetry>,
    notifier: IpcNotifier,
    _node: IpcNode,
    names: ServiceNames,
}

impl TelemetryPublisher {
    /// Starts configuring a telemetry publisher for `robot_name`.
    pub fn builder(robot_name: &str) -> TelemetryPublisherBuilder {
        TelemetryPublisherBuilder {
            robot: robot_name.to_owned(),
            ipc: IpcSettings::default(),
        }
    }

    /// The service names this publisher uses.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// Publishes one telemetry message as given (the caller fills `seq`) and wakes monitors.
    pub fn publish(&self, telemetry: &Telemetry) -> Result<(), MessagePublishError> {
        ipc::publish(&self.publisher, &self.notifier, telemetry)
    }

    /// Connects monitors that arrived since the last call and hands them the last message.
    ///
    /// iceoryx2 delivers a service's history from the publisher's side, when the publisher
    /// notices the new subscriber, which it otherwise does only in the next `publish`. Call
    /// this on every stats-thread tick so `balancectl status` answers at once even when
    /// telemetry is published rarely. Cheap when nothing changed.
    pub fn update_connections(&self) -> Result<(), MessagePublishError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.publisher
            .update_connections()
            .map_err(MessagePublishError::Connection)
    }
}
