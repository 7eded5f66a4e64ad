//! Error types. Setup errors carry owned text (robot, service, the iceoryx2 error) because
//! they are printed once and explain a misconfiguration; loop errors carry only the `Copy`
//! iceoryx2 error values so that reporting them allocates nothing.

use core::fmt;
use iceoryx2::port::listener::ListenerWaitError;
use iceoryx2::port::notifier::NotifierNotifyError;
use iceoryx2::port::update_connections::ConnectionFailure;
use iceoryx2::port::{LoanError, ReceiveError, SendError};

pub use crate::ipc::IpcSettingsError;
pub use crate::messages::UnknownCodeError;
pub use crate::names::InvalidRobotNameError;
use crate::shm::human_bytes;

/// Opening the iceoryx2 node, services or ports of a robot failed.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum ConnectError {
    /// The robot name cannot be part of a service name.
    InvalidRobotName(InvalidRobotNameError),
    /// The [`IpcSettings`](crate::IpcSettings) cannot be turned into an iceoryx2 config.
    InvalidIpcSettings(IpcSettingsError),
    /// `/dev/shm` has less room than the robot's iceoryx2 segments need
    /// ([`robot_segments_bytes`](crate::shm::robot_segments_bytes)); checked before iceoryx2
    /// maps anything, because a segment page tmpfs cannot back is a SIGBUS on first touch.
    SharedMemoryFull {
        /// Robot the segments are for.
        robot: String,
        /// The shared-memory directory, [`SHM_DIR`](crate::shm::SHM_DIR).
        dir: &'static str,
        /// Free bytes there (`statvfs`).
        free_bytes: u64,
        /// The estimate of what the robot's segments need.
        needed_bytes: u64,
    },
    /// iceoryx2 refused to create the node (permissions on the root path, /dev/shm full…).
    NodeCreate {
        /// Robot the node was for.
        robot: String,
        /// Which side was connecting (`"driver"`, `"control"`, …).
        role: &'static str,
        /// The iceoryx2 error.
        detail: String,
    },
    /// The service exists with another message type name, size or alignment: the peer was
    /// built against another version of this crate's messages.
    LayoutMismatch {
        /// Robot the service belongs to.
        robot: String,
        /// Full service name.
        service: String,
        /// The versioned type name this process uses.
        type_name: &'static str,
        /// The iceoryx2 error.
        detail: String,
    },
    /// The service exists with other QoS settings (buffer, history, publishers…), which also
    /// means the peer was built from another version of this crate.
    QosMismatch {
        /// Robot the service belongs to.
        robot: String,
        /// Full service name.
        service: String,
        /// The iceoryx2 error.
        detail: String,
    },
    /// Opening or creating the service failed for another reason.
    ServiceOpen {
        /// Robot the service belongs to.
        robot: String,
        /// Full service name.
        service: String,
        /// The iceoryx2 error.
        detail: String,
    },
    /// The service's publisher slots are taken, e.g. a second daemon started for the same
    /// robot tried to publish commands.
    AlreadyPublished {
        /// Robot the service belongs to.
        robot: String,
        /// Full service name.
        service: String,
        /// Who holds the publisher, e.g. `"balanced daemon"`.
        by: &'static str,
        /// What is published, e.g. `"commands"`.
        what: &'static str,
    },
    /// The subscriber slot of a one-subscriber service (state, command) is taken: another
    /// process reads what only the daemon (state) or the driver (commands) may read, or the
    /// dead holder's slot has not been reclaimed yet.
    AlreadySubscribed {
        /// Robot the service belongs to.
        robot: String,
        /// Full service name.
        service: String,
        /// Who the one subscriber is for, e.g. `"motor driver"`.
        by: &'static str,
        /// What it reads, e.g. `"commands"`.
        what: &'static str,
    },
    /// Creating a publisher, subscriber, notifier or listener failed for another reason.
    PortCreate {
        /// Robot the service belongs to.
        robot: String,
        /// Full service name.
        service: String,
        /// Which port, e.g. `"command publisher"`.
        port: &'static str,
        /// The iceoryx2 error.
        detail: String,
    },
}

impl fmt::Display for ConnectError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConnectError::InvalidRobotName(e) => e.fmt(f),
            ConnectError::InvalidIpcSettings(e) => e.fmt(f),
            ConnectError::SharedMemoryFull {
                robot,
                dir,
                free_bytes,
                needed_bytes,
            } => write!(
                f,
                "{dir} has {} free; the iceoryx2 segments of robot {robot:?} need about {} \
                 (free space in {dir} or raise its size)",
                human_bytes(*free_bytes),
                human_bytes(*needed_bytes)
            ),
            ConnectError::NodeCreate {
                robot,
                role,
                detail,
            } => write!(
                f,
                "cannot create the iceoryx2 node ({role}) for robot {robot}: {detail}"
            ),
            ConnectError::LayoutMismatch {
                robot,
                service,
                type_name,
                detail,
            } => write!(
                f,
                "message layout/version mismatch on service {service} of robot {robot}: this \
                 process uses {type_name} but the service was created by a peer built with \
                 another message layout or version; build both against the same \
                 balance-client ({detail})"
            ),
            ConnectError::QosMismatch {
                robot,
                service,
                detail,
            } => write!(
                f,
                "service {service} of robot {robot} exists with different QoS settings; the \
                 peer was built from another balance-client version ({detail})"
            ),
            ConnectError::ServiceOpen {
                robot,
                service,
                detail,
            } => write!(
                f,
                "cannot open or create service {service} of robot {robot}: {detail}"
            ),
            ConnectError::AlreadyPublished {
                robot,
                service,
                by,
                what,
            } => write!(
                f,
                "another {by} already publishes {what} for robot {robot} (service {service} \
                 admits no more publishers)"
            ),
            ConnectError::AlreadySubscribed {
                robot,
                service,
                by,
                what,
            } => write!(
                f,
                "another process already reads the {what} of robot {robot} (service {service} \
                 admits one subscriber, the {by})"
            ),
            ConnectError::PortCreate {
                robot,
                service,
                port,
                detail,
            } => write!(
                f,
                "cannot create the {port} on service {service} of robot {robot}: {detail}"
            ),
        }
    }
}

impl std::error::Error for ConnectError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            ConnectError::InvalidRobotName(e) => Some(e),
            ConnectError::InvalidIpcSettings(e) => Some(e),
            _ => None,
        }
    }
}

impl From<InvalidRobotNameError> for ConnectError {
    fn from(e: InvalidRobotNameError) -> Self {
        ConnectError::InvalidRobotName(e)
    }
}

impl From<IpcSettingsError> for ConnectError {
    fn from(e: IpcSettingsError) -> Self {
        ConnectError::InvalidIpcSettings(e)
    }
}

/// Publishing a message failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MessagePublishError {
    /// No shared-memory slot could be loaned (all slots still held by slow subscribers).
    Loan(LoanError),
    /// The loaned sample could not be delivered.
    Send(SendError),
    /// The message was delivered but waking the receiver failed; a receiver that polls
    /// still sees it.
    Notify(NotifierNotifyError),
    /// Connecting to a newly arrived subscriber failed.
    Connection(ConnectionFailure),
    /// No daemon opened this operator's channel within the patience: none runs for the
    /// robot, prefix and root, or it is stopped.
    NotServed {
        /// How long the operator waited, ms.
        waited_ms: u64,
    },
    /// The operator already has as many requests unanswered as its channel allows
    /// (`qos::OPERATOR`): this one was not sent. Wait for an answer, then send again.
    Busy,
}

impl fmt::Display for MessagePublishError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MessagePublishError::Loan(e) => write!(f, "cannot loan a sample: {e}"),
            MessagePublishError::Send(e) => write!(f, "cannot send the sample: {e}"),
            MessagePublishError::Notify(e) => {
                write!(f, "sample sent but the event notification failed: {e}")
            }
            MessagePublishError::Connection(e) => {
                write!(f, "cannot connect to a new subscriber: {e}")
            }
            MessagePublishError::NotServed { waited_ms } => write!(
                f,
                "no daemon served this operator's channel within {waited_ms} ms"
            ),
            MessagePublishError::Busy => write!(
                f,
                "not sent: this operator already has its most unanswered requests outstanding"
            ),
        }
    }
}

impl std::error::Error for MessagePublishError {}

/// Publishing a state sample failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StatePublishError {
    /// `seq` must increase within a session; the daemon would reject this sample as a replay.
    SeqNotIncreasing {
        /// Session the samples belong to.
        session_id: u64,
        /// `seq` of the previous sample of that session.
        previous: u64,
        /// The offending `seq`.
        got: u64,
    },
    /// `session_id` 0 is reserved for "answers no sample" in [`crate::CurrentCommand`].
    ZeroSessionId,
    /// The transport failed.
    Publish(MessagePublishError),
}

impl fmt::Display for StatePublishError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StatePublishError::SeqNotIncreasing {
                session_id,
                previous,
                got,
            } => write!(
                f,
                "state seq must increase within session {session_id:#x}: previous {previous}, got {got}"
            ),
            StatePublishError::ZeroSessionId => {
                write!(f, "state session_id 0 is reserved; use a random non-zero id")
            }
            StatePublishError::Publish(e) => write!(f, "cannot publish state: {e}"),
        }
    }
}

impl std::error::Error for StatePublishError {}

impl From<MessagePublishError> for StatePublishError {
    fn from(e: MessagePublishError) -> Self {
        StatePublishError::Publish(e)
    }
}

/// Receiving from a subscriber failed (a broken connection to a publisher).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageReceiveError(pub ReceiveError);

impl fmt::Display for MessageReceiveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "cannot receive: {}", self.0)
    }
}

impl std::error::Error for MessageReceiveError {}

/// Waiting for a message failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MessageWaitError {
    /// The event wait failed; [`ListenerWaitError::InterruptSignal`] means a signal arrived
    /// (check your shutdown flag and wait again).
    Wait(ListenerWaitError),
    /// Receiving after the wake-up failed.
    Receive(ReceiveError),
}

impl MessageWaitError {
    /// True when a signal interrupted the wait; not a fault.
    pub fn is_interrupt(&self) -> bool {
        matches!(
            self,
            MessageWaitError::Wait(ListenerWaitError::InterruptSignal)
        )
    }
}

impl fmt::Display for MessageWaitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MessageWaitError::Wait(e) => write!(f, "cannot wait for the event: {e}"),
            MessageWaitError::Receive(e) => write!(f, "cannot receive after wake-up: {e}"),
        }
    }
}

impl std::error::Error for MessageWaitError {}

impl From<MessageReceiveError> for MessageWaitError {
    fn from(e: MessageReceiveError) -> Self {
        MessageWaitError::Receive(e.0)
    }
}
