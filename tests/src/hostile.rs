//! A hostile (or merely buggy) process on the robot's own services, written against iceoryx2
//! directly as such a process would be: no `Driver` checks stand between it and the state
//! service, so it can publish any bytes with any session, seq, stamp and flags. Its command
//! subscriber takes the command service's one subscriber slot, the driver's, so it connects
//! only where no driver runs (or after iceoryx2 reclaimed a dead one's); [`snoop`] is the
//! reader a process would add beside a running driver and daemon, and is refused.

use balance_client::{qos, CurrentCommand, IpcSettings, ServiceNames, StateSample};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

type Svc = ipc::Service;

fn node(ipc: &IpcSettings, role: &str) -> Result<Node<Svc>, String> {
    let config = ipc.to_config().map_err(|e| e.to_string())?;
    let name = NodeName::new(role).map_err(|e| format!("{e:?}"))?;
    NodeBuilder::new()
        .name(&name)
        .config(&config)
        .create::<Svc>()
        .map_err(|e| e.to_string())
}

/// The service names of `robot` and a node of `role` to open them with.
fn robot_node(
    robot: &str,
    ipc: &IpcSettings,
    role: &str,
) -> Result<(ServiceNames, Node<Svc>), String> {
    let names = ServiceNames::new(robot).map_err(|e| e.to_string())?;
    Ok((names, node(ipc, role)?))
}

fn service_name(name: &str) -> Result<ServiceName, String> {
    ServiceName::new(name).map_err(|e| format!("{e:?}"))
}

/// Opens a publish-subscribe service with the product's QoS (iceoryx2 refuses a mismatch).
fn pubsub<T: std::fmt::Debug + Copy + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    name: &str,
    q: &balance_client::PubSubQos,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>, String> {
    q.request(
        node.service_builder(&service_name(name)?)
            .publish_subscribe::<T>(),
    )
    .open_or_create()
    .map_err(|e| e.to_string())
}

/// Publishes any [`StateSample`] on a robot's state service and listens to its commands.
pub struct RawStatePublisher {
    publisher: Publisher<Svc, StateSample, ()>,
    notifier: Notifier<Svc>,
    commands: CommandObserver,
    _node: Node<Svc>,
}

impl RawStatePublisher {
    /// Takes the state service's publisher slot, or says why it cannot (another driver has
    /// it: the error a second driver gets).
    pub fn connect(robot: &str, ipc: &IpcSettings) -> Result<RawStatePublisher, String> {
        let (names, node) = robot_node(robot, ipc, "hostile-driver")?;
        let state = pubsub::<StateSample>(&node, names.state(), &qos::STATE)?;
        let publisher = state
            .publisher_builder()
            .create()
            .map_err(|e| format!("state publisher: {e}"))?;
        let event = node
            .service_builder(&service_name(names.state_event())?)
            .event()
            .max_notifiers(qos::EVENT.max_notifiers)
            .max_listeners(qos::EVENT.max_listeners)
            .max_nodes(qos::EVENT.max_nodes)
            .open_or_create()
            .map_err(|e| e.to_string())?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| e.to_string())?;
        Ok(RawStatePublisher {
            publisher,
            notifier,
            commands: CommandObserver::connect(robot, ipc)?,
            _node: node,
        })
    }

    /// Publishes `sample` as it is and wakes the daemon.
    pub fn publish(&self, sample: &StateSample) -> Result<(), String> {
        self.publisher
            .send_copy(*sample)
            .map_err(|e| format!("send: {e}"))?;
        self.notifier.notify().map_err(|e| format!("notify: {e}"))?;
        Ok(())
    }

    /// Every command received since the last call, oldest first.
    pub fn commands(&self) -> Vec<CurrentCommand> {
        self.commands.drain()
    }
}

/// Subscribes to a robot's commands without publishing anything: the driver's side of the
/// command service, so it is refused while a driver holds the one subscriber slot.
pub struct CommandObserver {
    subscriber: Subscriber<Svc, CurrentCommand, ()>,
    _node: Node<Svc>,
}

impl CommandObserver {
    pub fn connect(robot: &str, ipc: &IpcSettings) -> Result<CommandObserver, String> {
        let (names, node) = robot_node(robot, ipc, "command-observer")?;
        let command = pubsub::<CurrentCommand>(&node, names.command(), &qos::COMMAND)?;
        let subscriber = command
            .subscriber_builder()
            .create()
            .map_err(|e| e.to_string())?;
        Ok(CommandObserver {
            subscriber,
            _node: node,
        })
    }

    /// Every command received since the last call, oldest first (the buffer holds one: the
    /// newest wins, as for the driver).
    pub fn drain(&self) -> Vec<CurrentCommand> {
        let mut out = Vec::new();
        while let Ok(Some(sample)) = self.subscriber.receive() {
            out.push(*sample);
        }
        out
    }
}

/// A second reader of a robot's state or commands, as a process beside the running driver
/// and daemon would try to open one: the error iceoryx2 gives it (`Ok` if it was admitted).
pub fn snoop(robot: &str, ipc: &IpcSettings, commands: bool) -> Result<(), String> {
    let (names, node) = robot_node(robot, ipc, "snooper")?;
    let created = if commands {
        pubsub::<CurrentCommand>(&node, names.command(), &qos::COMMAND)?
            .subscriber_builder()
            .create()
            .map(drop)
    } else {
        pubsub::<StateSample>(&node, names.state(), &qos::STATE)?
            .subscriber_builder()
            .create()
            .map(drop)
    };
    created.map_err(|e| format!("{e:?}"))
}
