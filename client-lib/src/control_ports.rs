//! The daemon's control-thread side of the robot's services: [`ControlPorts`] (state in,
//! commands out). Operators' requests arrive elsewhere, on the statistics thread
//! ([`crate::OperatorServer`]).
//!
//! Why apart: iceoryx2 connects new peers inside `receive`, `send` and `notify`
//! (`update_connections`), mapping the peer's segment and allocating. Every `balancectl` run
//! is a new operator, so serving operators on the control thread would make the real-time
//! loop map and allocate whenever an operator types a command. The control thread's ports
//! are therefore only the two whose peers are the one driver.
//!
//! # Who sent a state sample
//! Every sample comes with the [`PublisherPort`] it arrived from ([`ReceivedState`]). The
//! sample's own fields (`session_id`, `seq`, `stamp_ns`) are written by whoever sends it, and
//! anything that reads the robot's traffic can copy them; the port is not in the payload at
//! all. It is the id iceoryx2 gave the sending publisher when it was created, read on the
//! receiving side from the connection the sample came through, so a process can only ever
//! send from its own port, and a port dies with its process. The daemon follows one driver
//! as (port, session): see `daemon/src/control_loop.rs`.

use core::time::Duration;

use crate::ipc::{
    self, ConnectError, Connector, IpcNode, IpcNotifier, IpcSettings, MessagePublishError,
    MessageReceiveError, MessageWaitError, PreciseListener, Pub, Sub,
};
use crate::messages::{CurrentCommand, StateSample};
use crate::names::ServiceNames;

/// The iceoryx2 publisher port a state sample came from: which driver sent it, as the
/// transport knows it.
///
/// iceoryx2 gives every publisher a system-wide unique id when it is created (from the
/// process, the time and a counter; a new publisher, a restarted driver's among them, never
/// gets an old one). [`ControlPorts::newest_state`] takes it from the connection the sample
/// arrived through (iceoryx2's `Sample::origin`), not from anything in shared memory that the
/// sender writes per sample: neither the payload nor the sample header, which sits in the
/// sender's own writable segment. So a process can learn a driver's session id and seq from
/// any reader of the robot's traffic and still cannot send a sample that comes from the
/// driver's port.
///
/// Opaque on purpose: the daemon only compares ports for equality. [`PublisherPort::from_raw`]
/// exists so that the loop body can be tested with made-up ports; a value made that way names
/// no port of this process and cannot be attached to a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PublisherPort(u128);

impl PublisherPort {
    /// The port whose iceoryx2 publisher id is `raw`.
    pub const fn from_raw(raw: u128) -> Self {
        PublisherPort(raw)
    }

    /// The iceoryx2 publisher id (`UniquePublisherId::value`), for logs and tests.
    pub const fn raw(self) -> u128 {
        self.0
    }
}

/// A state sample as the daemon received it: the payload and the port that sent it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReceivedState {
    /// The sample as the sender wrote it.
    pub sample: StateSample,
    /// The publisher port it came from, as iceoryx2 knows it.
    pub port: PublisherPort,
}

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
    /// commands for robot X"). The state service admits one subscriber, this one: if another
    /// process holds it, the daemon does not start ([`ConnectError::AlreadySubscribed`]).
    pub fn create(self) -> Result<ControlPorts, ConnectError> {
        let (names, c, node) = Connector::open(&self.robot, &self.ipc, "control")?;

        let (command_publisher, command_notifier) =
            c.publishing(&node, &names, &ipc::COMMAND, "balanced daemon")?;
        let (state_subscriber, state_listener) =
            c.exclusive_subscribing(&node, &names, &ipc::STATE, "balanced daemon")?;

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

    /// The newest state sample received since the last call and the port it came from, or
    /// `None`. Older queued samples are dropped unread: the controller only ever wants the
    /// latest state. Allocation-free: the port is a copy of the connection's publisher id.
    pub fn newest_state(&self) -> Result<Option<ReceivedState>, MessageReceiveError> {
        ipc::receive_newest_by(&self.state_subscriber, |sample| ReceivedState {
            sample: *sample.payload(),
            port: PublisherPort(sample.origin().value()),
        })
    }

    /// Publishes a command and wakes the driver.
    pub fn publish_command(&self, command: &CurrentCommand) -> Result<(), MessagePublishError> {
        ipc::publish(&self.command_publisher, &self.command_notifier, command)
    }
}
