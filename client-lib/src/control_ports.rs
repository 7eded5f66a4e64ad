//! The daemon's control-thread side of the robot's services: [`ControlPorts`] (state in,
//! commands out). Operators' requests arrive elsewhere, on the statistics thread
//! ([`crate::OperatorServer`]).
//!
//! Why apart: iceoryx2 connects new peers inside `receive`, `send` and `notify`
//! (`update_connections`), mapping the peer's segment and allocating. Every `balancectl` run
//! is a new operator, so serving operators on the control thread would make the real-time
//! loop map and allocate whenever an operator types a command. The control thread's ports
//! are therefore only the two whose peers are the one driver.

use core::time::Duration;

use crate::error::{ConnectError, MessagePublishError, MessageReceiveError, MessageWaitError};
use crate::ipc::{
    self, qos, Connector, IpcNode, IpcNotifier, IpcSettings, PreciseListener, Pub, Sub,
};
use crate::messages::{CurrentCommand, StateSample};
use crate::names::ServiceNames;

/// Builder for [`ControlPorts`]; see [`ControlPorts::builder`].
#[derive(Debug, Clone)]
pub struct ControlPortsBuilder {
    robot: String,
    ipc: IpcSettings,
}

impl ControlPortsBuilder {
    /// Where iceoryx2 keeps its files; must match the driver's.
    pub fn ipc(mut self, settings: IpcSettings) -> Self {
        self.ipc = settings;
        self
    }

    /// Opens (or creates) the services. The command publisher is created first, so a
    /// second daemon for the same robot fails before it touches anything else, with
    /// [`ConnectError::AlreadyPublished`] ("another balanced daemon already publishes
    /// commands for robot X").
    pub fn create(self) -> Result<ControlPorts, ConnectError> {
        let names = ServiceNames::new(&self.robot)?;
        let c = Connector::new(&self.robot, &self.ipc)?;
        let node = c.node("control")?;

        let command = c.pubsub::<CurrentCommand>(&node, names.command(), &qos::COMMAND)?;
        let command_publisher = c.publisher(
            &command,
            names.command(),
            "command publisher",
            ("balanced daemon", "commands"),
        )?;
        let command_event = c.event(&node, names.command_event(), &qos::EVENT)?;
        let command_notifier =
            c.notifier(&command_event, names.command_event(), "command notifier")?;

        let state = c.pubsub::<StateSample>(&node, names.state(), &qos::STATE)?;
        let state_subscriber = c.subscriber(&state, names.state(), "state subscriber")?;
        let state_event = c.event(&node, names.state_event(), &qos::EVENT)?;
        let state_listener = c.listener(&state_event, names.state_event(), "state listener")?;

        Ok(ControlPorts {
            command_publisher,
            command_notifier,
            state_subscriber,
            state_listener,
            _node: node,
            names,
        })
    }
}

/// The ports of the daemon's control thread.
///
/// Every loop method is allocation-free and silent (no logging), except the single
/// allocation inside iceoryx2's `loan_uninit` in [`ControlPorts::publish_command`]
/// (upstream issue #101), which the daemon's allocator pool absorbs. iceoryx2 itself logs
/// when a port operation fails; that only happens on the error path.
///
/// Not `Send`: iceoryx2 ports and nodes are bound to their thread. Build the ports on the
/// control thread itself (after it has its priority and affinity, before the loop).
pub struct ControlPorts {
    // Ports are declared before the node so they are dropped first.
    command_publisher: Pub<CurrentCommand>,
    command_notifier: IpcNotifier,
    state_subscriber: Sub<StateSample>,
    state_listener: PreciseListener,
    _node: IpcNode,
    names: ServiceNames,
}

impl ControlPorts {
    /// Starts configuring the control ports for `robot_name`.
    pub fn builder(robot_name: &str) -> ControlPortsBuilder {
        ControlPortsBuilder {
            robot: robot_name.to_owned(),
            ipc: IpcSettings::default(),
        }
    }

    /// The service names these ports use.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// Sleeps until the driver signals a new state sample or `timeout` passes (microsecond
    /// precision, see below). `Ok(true)` if woken by a notification. Every pending
    /// notification is consumed with `try_wait` afterwards, so the next call does not
    /// return at once for a sample already read.
    ///
    /// A `true` does not guarantee a sample (it may have been read already by
    /// [`ControlPorts::newest_state`]), and `false` does not exclude one (the driver may
    /// publish without a listener connected yet); always follow with `newest_state`.
    ///
    /// The sleep is a `select` on the listener's descriptor, not iceoryx2's
    /// `Listener::timed_wait`: the latter rounds timeouts up to kernel jiffies (8 ms for a
    /// 50 µs timeout at HZ=250), so a late sample would be noticed periods too late.
    pub fn wait_state_event(&self, timeout: Duration) -> Result<bool, MessageWaitError> {
        let woken = self
            .state_listener
            .wait_at_most(timeout)
            .map_err(MessageWaitError::Wait)?;
        Ok(woken > 0)
    }

    /// The newest state sample received since the last call, or `None`. Older queued
    /// samples are dropped unread: the controller only ever wants the latest state.
    pub fn newest_state(&self) -> Result<Option<StateSample>, MessageReceiveError> {
        ipc::receive_newest(&self.state_subscriber)
    }

    /// Publishes a command and wakes the driver.
    pub fn publish_command(&self, command: &CurrentCommand) -> Result<(), MessagePublishError> {
        ipc::publish(&self.command_publisher, &self.command_notifier, command)
    }
}
