//! The iceoryx2 side: settings → `Config`, the QoS of every service, and the helpers that
//! open services and ports with them. Both peers open a service through these helpers, so
//! they always ask for identical settings.

use core::fmt;
use core::marker::PhantomData;
use std::os::unix::ffi::OsStrExt;
use std::path::PathBuf;

use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::prelude::{ipc, Config, FileName, NodeName, Path, SemanticString, ServiceName};
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{event, publish_subscribe, PortFactory};
use iceoryx2_bb_posix::file_descriptor_set::{
    FileDescriptorSet, FileDescriptorSetWaitError, FileEvent,
};

use iceoryx2::port::notifier::NotifierNotifyError;
use iceoryx2::port::update_connections::ConnectionFailure;
use iceoryx2::port::{LoanError, ReceiveError, SendError};

use crate::clock::{duration_ns, monotonic_now_ns};
use crate::messages::{CurrentCommand, StateSample, Telemetry, TraceBatch};
use crate::names::{InvalidRobotNameError, ServiceNames};
use crate::qos::{EventQos, PubSubQos};
use crate::shm::SharedMemoryFullError;

/// Where iceoryx2 keeps its files, chosen in code.
///
/// The iceoryx2 `Config` is built from these settings and never read from a file: iceoryx2's
/// own default (`Config::global_config()`) loads `./config/iceoryx2.toml` relative to the
/// working directory first, and this repository has a `config/` folder, so the daemon's
/// behaviour would depend on where it was started.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcSettings {
    /// Directory for node and service description files. `None` keeps iceoryx2's default,
    /// `/tmp/iceoryx2/` on Linux. Shared-memory segments always live in `/dev/shm`.
    pub root_path: Option<PathBuf>,
    /// Prefix of every file iceoryx2 creates. Processes only see each other when both root
    /// path and prefix match, which is how tests run in parallel without interfering.
    pub prefix: String,
}

impl IpcSettings {
    /// iceoryx2's default prefix, kept so iceoryx2's own tools (`iox2 service list`) see our
    /// services.
    pub const DEFAULT_PREFIX: &'static str = "iox2_";

    /// Default root path with the given prefix.
    pub fn with_prefix(prefix: impl Into<String>) -> Self {
        Self {
            root_path: None,
            prefix: prefix.into(),
        }
    }

    /// The iceoryx2 config: `Config::default()` with our prefix and root path, and dead-node
    /// cleanup on node creation and on service open switched on explicitly, so a driver or
    /// daemon restarted after `kill -9` reclaims the publisher slot of its dead predecessor
    /// instead of failing with "exceeds max publishers".
    pub fn to_config(&self) -> Result<Config, IpcSettingsError> {
        let mut cfg = Config::default();
        cfg.global.prefix =
            FileName::new(self.prefix.as_bytes()).map_err(|e| IpcSettingsError {
                field: "prefix",
                value: self.prefix.clone(),
                reason: format!("not a valid file name prefix ({e:?})"),
            })?;
        if let Some(root) = &self.root_path {
            let invalid = |reason: String| IpcSettingsError {
                field: "root_path",
                value: root.display().to_string(),
                reason,
            };
            if !root.is_absolute() {
                return Err(invalid("must be an absolute path".into()));
            }
            let path = Path::new(root.as_os_str().as_bytes())
                .map_err(|e| invalid(format!("not a valid iceoryx2 path ({e:?})")))?;
            cfg.global.set_root_path(&path);
        }
        cfg.global.node.cleanup_dead_nodes_on_creation = true;
        cfg.global.node.cleanup_dead_nodes_on_destruction = true;
        cfg.global.service.cleanup_dead_nodes_on_open = true;
        Ok(cfg)
    }
}

impl Default for IpcSettings {
    fn default() -> Self {
        Self::with_prefix(Self::DEFAULT_PREFIX)
    }
}

/// An [`IpcSettings`] field iceoryx2 cannot use.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcSettingsError {
    /// `"prefix"` or `"root_path"`.
    pub field: &'static str,
    /// The rejected value.
    pub value: String,
    /// Why it was rejected.
    pub reason: String,
}

impl fmt::Display for IpcSettingsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "invalid IPC setting {} = {:?}: {}",
            self.field, self.value, self.reason
        )
    }
}

impl std::error::Error for IpcSettingsError {}

/// A message type with its versioned iceoryx2 type name, so connect errors can say which
/// version this process speaks. A unit test checks it against the derive's `type_name`.
pub(crate) trait WireMessage:
    fmt::Debug + Copy + iceoryx2::prelude::ZeroCopySend + 'static
{
    const TYPE_NAME: &'static str;
}

impl WireMessage for StateSample {
    const TYPE_NAME: &'static str = "balanced.StateSample.v1";
}
impl WireMessage for CurrentCommand {
    const TYPE_NAME: &'static str = "balanced.CurrentCommand.v1";
}
impl WireMessage for TraceBatch {
    const TYPE_NAME: &'static str = "balanced.TraceBatch.v1";
}
impl WireMessage for Telemetry {
    const TYPE_NAME: &'static str = "balanced.Telemetry.v7";
}

pub(crate) type IpcNode = Node<ipc::Service>;
pub(crate) type PubSubFactory<T> = publish_subscribe::PortFactory<ipc::Service, T, ()>;
pub(crate) type EventFactory = event::PortFactory<ipc::Service>;
pub(crate) type Pub<T> = Publisher<ipc::Service, T, ()>;
pub(crate) type Sub<T> = Subscriber<ipc::Service, T, ()>;
pub(crate) type IpcNotifier = Notifier<ipc::Service>;
pub(crate) type IpcListener = Listener<ipc::Service>;

/// One publish-subscribe stream of a robot: its service, the event service its publisher
/// notifies after each send, its QoS, and the words a [`ConnectError`] uses for it. Each
/// stream is one row of the table below, so its two ends open it with the same names and
/// settings and report a failure in the same words.
pub(crate) struct Stream<T> {
    service: fn(&ServiceNames) -> &str,
    event: fn(&ServiceNames) -> &str,
    qos: &'static PubSubQos,
    /// What it carries: "already publishes {carries}", "already reads the {carries}".
    carries: &'static str,
    publisher: &'static str,
    notifier: &'static str,
    subscriber: &'static str,
    listener: &'static str,
    message: PhantomData<fn() -> T>,
}

/// A macro because a port's label is the stream's topic and the port's kind ("command
/// publisher"), and only `concat!` builds a `&'static str` from two literals.
macro_rules! streams {
    ($(
        $name:ident: $message:ty = $topic:literal, $service:ident, $event:ident, $carries:literal;
    )*) => {
        $(pub(crate) const $name: Stream<$message> = Stream {
            service: ServiceNames::$service,
            event: ServiceNames::$event,
            qos: &crate::qos::$name,
            carries: $carries,
            publisher: concat!($topic, " publisher"),
            notifier: concat!($topic, " notifier"),
            subscriber: concat!($topic, " subscriber"),
            listener: concat!($topic, " listener"),
            message: PhantomData,
        };)*
    };
}

// Each constant takes the QoS of the same name in `crate::qos`.
streams! {
    // name    message          topic        service    event            carries
    STATE:     StateSample    = "state",     state,     state_event,     "state samples";
    COMMAND:   CurrentCommand = "command",   command,   command_event,   "commands";
    TELEMETRY: Telemetry      = "telemetry", telemetry, telemetry_event, "telemetry";
    TRACE:     TraceBatch     = "trace",     trace,     trace_event,     "cycle traces";
}

/// The iceoryx2 node name of one role of one robot, `balanced-<role>-<robot>`: what
/// `iox2 node list` shows, and how [`crate::discovery`] tells the daemon's node from a monitor's.
pub(crate) fn node_name(role: &str, robot: &str) -> String {
    format!("balanced-{role}-{robot}")
}

/// Opening the iceoryx2 node, services or ports of a robot failed.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum ConnectError {
    /// The robot name cannot be part of a service name.
    InvalidRobotName(InvalidRobotNameError),
    /// The [`IpcSettings`](crate::IpcSettings) cannot be turned into an iceoryx2 config.
    InvalidIpcSettings(IpcSettingsError),
    /// `/dev/shm` has less room than the robot's iceoryx2 segments need; checked before
    /// iceoryx2 maps anything, because a segment page tmpfs cannot back is a SIGBUS on first
    /// touch.
    SharedMemoryFull(SharedMemoryFullError),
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
            ConnectError::SharedMemoryFull(e) => e.fmt(f),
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
            ConnectError::SharedMemoryFull(e) => Some(e),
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

impl From<SharedMemoryFullError> for ConnectError {
    fn from(e: SharedMemoryFullError) -> Self {
        ConnectError::SharedMemoryFull(e)
    }
}

/// The settings an opened service really has, as iceoryx2 reports them, in the form they
/// were asked for in, so the two can be compared.
trait ServiceQos {
    type Qos: fmt::Debug + PartialEq;
    fn qos(&self) -> Self::Qos;
}

impl<T: WireMessage> ServiceQos for PubSubFactory<T> {
    type Qos = PubSubQos;
    fn qos(&self) -> PubSubQos {
        let c = self.static_config();
        PubSubQos {
            max_publishers: c.max_publishers(),
            max_subscribers: c.max_subscribers(),
            subscriber_max_buffer_size: c.subscriber_max_buffer_size(),
            history_size: c.history_size(),
            enable_safe_overflow: c.has_safe_overflow(),
            max_nodes: c.max_nodes(),
        }
    }
}

impl ServiceQos for EventFactory {
    type Qos = EventQos;
    fn qos(&self) -> EventQos {
        let c = self.static_config();
        EventQos {
            max_notifiers: c.max_notifiers(),
            max_listeners: c.max_listeners(),
            max_nodes: c.max_nodes(),
        }
    }
}

/// One robot's connection context: who connects and with which config. Setup only.
#[derive(Clone)]
pub(crate) struct Connector {
    pub(crate) robot: String,
    pub(crate) config: Config,
}

impl Connector {
    /// Every role connects through here, so this is where a full `/dev/shm` is refused,
    /// before any node or segment exists (see [`crate::shm`]).
    pub(crate) fn new(robot: &str, settings: &IpcSettings) -> Result<Self, ConnectError> {
        let config = settings.to_config()?;
        crate::shm::check_before_connect(robot)?;
        Ok(Self {
            robot: robot.to_owned(),
            config,
        })
    }

    /// What every role opens first, in this order: the robot's service names (a bad robot
    /// name fails here, before iceoryx2 is touched), the connector, and the role's node.
    pub(crate) fn open(
        robot: &str,
        settings: &IpcSettings,
        role: &'static str,
    ) -> Result<(ServiceNames, Self, IpcNode), ConnectError> {
        let names = ServiceNames::new(robot)?;
        let c = Self::new(robot, settings)?;
        let node = c.node(role)?;
        Ok((names, c, node))
    }

    /// Every node is created with our config; iceoryx2's global config (which reads files)
    /// is never consulted.
    pub(crate) fn node(&self, role: &'static str) -> Result<IpcNode, ConnectError> {
        let err = |detail: String| ConnectError::NodeCreate {
            robot: self.robot.clone(),
            role,
            detail,
        };
        let name =
            NodeName::new(&node_name(role, &self.robot)).map_err(|e| err(format!("{e:?}")))?;
        NodeBuilder::new()
            .name(&name)
            .config(&self.config)
            .create::<ipc::Service>()
            .map_err(|e| err(e.to_string()))
    }

    pub(crate) fn service_name(&self, service: &str) -> Result<ServiceName, ConnectError> {
        ServiceName::new(service).map_err(|e| self.open_error(service, format!("{e:?}")))
    }

    fn pubsub<T: WireMessage>(
        &self,
        node: &IpcNode,
        service: &str,
        qos: &PubSubQos,
    ) -> Result<PubSubFactory<T>, ConnectError> {
        qos.request(
            node.service_builder(&self.service_name(service)?)
                .publish_subscribe::<T>(),
        )
        .open_or_create()
        .map_err(|e| self.map_pubsub_error::<T>(service, e))
        .and_then(|factory| self.exact_qos(service, factory, qos))
    }

    /// iceoryx2 opens a service whose limits are at least the requested ones; ours must be
    /// exactly these, or a service created elsewhere with room for more publishers or
    /// subscribers would admit them (see [`PubSubQos`]).
    fn exact_qos<F: ServiceQos>(
        &self,
        service: &str,
        factory: F,
        wanted: &F::Qos,
    ) -> Result<F, ConnectError> {
        let found = factory.qos();
        if found == *wanted {
            return Ok(factory);
        }
        Err(ConnectError::QosMismatch {
            robot: self.robot.clone(),
            service: service.to_owned(),
            detail: format!("it has {found:?}; this process needs exactly {wanted:?}"),
        })
    }

    fn map_pubsub_error<T: WireMessage>(
        &self,
        service: &str,
        e: PublishSubscribeOpenOrCreateError,
    ) -> ConnectError {
        use PublishSubscribeOpenError as O;
        let robot = self.robot.clone();
        let service = service.to_owned();
        let detail = e.to_string();
        match e {
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(O::IncompatibleTypes) => {
                ConnectError::LayoutMismatch {
                    robot,
                    service,
                    type_name: T::TYPE_NAME,
                    detail,
                }
            }
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                O::DoesNotSupportRequestedMinBufferSize
                | O::DoesNotSupportRequestedMinHistorySize
                | O::DoesNotSupportRequestedMinSubscriberBorrowedSamples
                | O::DoesNotSupportRequestedAmountOfPublishers
                | O::DoesNotSupportRequestedAmountOfSubscribers
                | O::DoesNotSupportRequestedAmountOfNodes
                | O::IncompatibleOverflowBehavior
                | O::IncompatibleAttributes,
            ) => ConnectError::QosMismatch {
                robot,
                service,
                detail,
            },
            _ => ConnectError::ServiceOpen {
                robot,
                service,
                detail,
            },
        }
    }

    pub(crate) fn event(
        &self,
        node: &IpcNode,
        service: &str,
        qos: &EventQos,
    ) -> Result<EventFactory, ConnectError> {
        node.service_builder(&self.service_name(service)?)
            .event()
            .max_notifiers(qos.max_notifiers)
            .max_listeners(qos.max_listeners)
            .max_nodes(qos.max_nodes)
            .open_or_create()
            .map_err(|e| match e {
                EventOpenOrCreateError::EventOpenError(_)
                | EventOpenOrCreateError::EventCreateError(_)
                | EventOpenOrCreateError::SystemInFlux => self.open_error(service, e.to_string()),
            })
            .and_then(|factory| self.exact_qos(service, factory, qos))
    }

    /// The sending end of `stream`: its publisher and the notifier that wakes readers.
    /// `by` is who publishes (`"balanced daemon"`), for the error when the publisher slot is
    /// taken.
    pub(crate) fn publishing<T: WireMessage>(
        &self,
        node: &IpcNode,
        names: &ServiceNames,
        stream: &Stream<T>,
        by: &'static str,
    ) -> Result<(Pub<T>, IpcNotifier), ConnectError> {
        let service = (stream.service)(names);
        let factory = self.pubsub::<T>(node, service, stream.qos)?;
        let publisher = factory.publisher_builder().create().map_err(|e| match e {
            PublisherCreateError::ExceedsMaxSupportedPublishers => ConnectError::AlreadyPublished {
                robot: self.robot.clone(),
                service: service.to_owned(),
                by,
                what: stream.carries,
            },
            other => self.port_error(service, stream.publisher, other.to_string()),
        })?;
        let event_service = (stream.event)(names);
        let event = self.event(node, event_service, &crate::qos::EVENT)?;
        let notifier = self.notifier(&event, event_service, stream.notifier)?;
        Ok((publisher, notifier))
    }

    /// The reading end of a stream that admits many readers: its subscriber and the listener
    /// that wakes it.
    pub(crate) fn subscribing<T: WireMessage>(
        &self,
        node: &IpcNode,
        names: &ServiceNames,
        stream: &Stream<T>,
    ) -> Result<(Sub<T>, PreciseListener), ConnectError> {
        self.reading(node, names, stream, None)
    }

    /// The one reading end of a one-subscriber stream (state, command). `by` is the reader
    /// it is for (`"motor driver"`), for the error when another process holds the slot.
    pub(crate) fn exclusive_subscribing<T: WireMessage>(
        &self,
        node: &IpcNode,
        names: &ServiceNames,
        stream: &Stream<T>,
        by: &'static str,
    ) -> Result<(Sub<T>, PreciseListener), ConnectError> {
        self.reading(node, names, stream, Some(by))
    }

    fn reading<T: WireMessage>(
        &self,
        node: &IpcNode,
        names: &ServiceNames,
        stream: &Stream<T>,
        exclusive_for: Option<&'static str>,
    ) -> Result<(Sub<T>, PreciseListener), ConnectError> {
        let service = (stream.service)(names);
        let factory = self.pubsub::<T>(node, service, stream.qos)?;
        let subscriber = factory.subscriber_builder().create().map_err(|e| {
            let full = e == SubscriberCreateError::ExceedsMaxSupportedSubscribers;
            match exclusive_for {
                Some(by) if full => ConnectError::AlreadySubscribed {
                    robot: self.robot.clone(),
                    service: service.to_owned(),
                    by,
                    what: stream.carries,
                },
                // Nothing the daemon can do frees a slot a live process holds: say who does.
                None if full => self.port_error(
                    service,
                    stream.subscriber,
                    format!("{e}; {}", subscriber_holders(&factory)),
                ),
                _ => self.port_error(service, stream.subscriber, e.to_string()),
            }
        })?;
        let event_service = (stream.event)(names);
        let event = self.event(node, event_service, &crate::qos::EVENT)?;
        let listener = self.listener(&event, event_service, stream.listener)?;
        Ok((subscriber, listener))
    }

    fn notifier(
        &self,
        factory: &EventFactory,
        service: &str,
        port: &'static str,
    ) -> Result<IpcNotifier, ConnectError> {
        factory
            .notifier_builder()
            .create()
            .map_err(|e| self.port_error(service, port, e.to_string()))
    }

    fn listener(
        &self,
        factory: &EventFactory,
        service: &str,
        port: &'static str,
    ) -> Result<PreciseListener, ConnectError> {
        let listener = factory
            .listener_builder()
            .create()
            .map_err(|e| self.port_error(service, port, e.to_string()))?;
        PreciseListener::new(listener).map_err(|e| self.port_error(service, port, e))
    }

    /// iceoryx2 could not open or create `service` of this robot.
    pub(crate) fn open_error(&self, service: &str, detail: String) -> ConnectError {
        ConnectError::ServiceOpen {
            robot: self.robot.clone(),
            service: service.to_owned(),
            detail,
        }
    }

    /// iceoryx2 could not create `port` on `service` of this robot.
    pub(crate) fn port_error(
        &self,
        service: &str,
        port: &'static str,
        detail: String,
    ) -> ConnectError {
        ConnectError::PortCreate {
            robot: self.robot.clone(),
            service: service.to_owned(),
            port,
            detail,
        }
    }
}

/// Who holds a service's subscriber slots, for the message of a subscriber refused for want
/// of one: "its 8 subscriber slots are held by pid 4242 (5), pid 4250 (3)". The operator can
/// then stop those processes; the daemon cannot take a slot back from a live process.
pub(crate) fn subscriber_holders<T: WireMessage>(factory: &PubSubFactory<T>) -> String {
    let mut by_pid: std::collections::BTreeMap<String, usize> = Default::default();
    use iceoryx2::prelude::{CallbackProgression, PortFactory};
    factory.dynamic_config().list_subscribers(|details| {
        let pid = details
            .node_id
            .pid::<ipc::Service>()
            .map_or_else(|_| "an unknown process".to_owned(), |p| format!("pid {p}"));
        *by_pid.entry(pid).or_default() += 1;
        CallbackProgression::Continue
    });
    let total: usize = by_pid.values().sum();
    let holders: Vec<String> = by_pid
        .into_iter()
        .map(|(pid, n)| format!("{pid} ({n})"))
        .collect();
    format!(
        "its {total} subscriber slots are held by {}",
        if holders.is_empty() {
            "nobody any more".to_owned()
        } else {
            holders.join(", ")
        }
    )
}

/// Loan, write, send, then wake the receiver. The only allocation is the one inside
/// iceoryx2's `loan_uninit` (an `Rc`, upstream issue #101).
#[inline]
pub(crate) fn publish<T: WireMessage>(
    publisher: &Pub<T>,
    notifier: &IpcNotifier,
    value: &T,
) -> Result<(), MessagePublishError> {
    use MessagePublishError as E;
    let sample = publisher.loan_uninit().map_err(E::Loan)?;
    sample.write_payload(*value).send().map_err(E::Send)?;
    notifier.notify().map_err(E::Notify)?;
    Ok(())
}

/// An event listener whose timed wait honours short timeouts.
///
/// `Listener::timed_wait` in iceoryx2 0.10 sets `SO_RCVTIMEO` on a Unix datagram socket.
/// The kernel rounds that timeout up to whole jiffies (a 50 µs timeout sleeps 8 ms at
/// HZ=250), and a timeout under 1 µs truncates to 0, which means "no timeout" and blocks
/// forever. A control loop that waits one period for a sample would oversleep by several
/// periods whenever the sample is late. So the wait is done with `select` on the listener's
/// file descriptor (hrtimer precision), and the notifications are then consumed with the
/// non-blocking `try_wait`. Neither allocates. `select` limits descriptor numbers to
/// `FD_SETSIZE` (1024); a process with that many open files fails at setup, not in the loop.
pub(crate) struct PreciseListener {
    // The set refers to the listener's descriptor by number only; declared first so it is
    // dropped before the listener closes that descriptor.
    fd_set: FileDescriptorSet,
    listener: IpcListener,
}

impl PreciseListener {
    pub(crate) fn new(listener: IpcListener) -> Result<Self, String> {
        let fd_set = FileDescriptorSet::new();
        let guard = fd_set.add(&listener).map_err(|e| format!("{e:?}"))?;
        // The guard would deregister the descriptor when dropped and borrows the listener.
        // Forgetting it keeps the descriptor registered; that is sound because the set only
        // stores the number and lives exactly as long as the listener beside it.
        core::mem::forget(guard);
        Ok(Self { fd_set, listener })
    }

    /// Sleeps until notified or `timeout` passes, then consumes every pending notification.
    /// Returns the number of notifications consumed (0 on timeout).
    #[inline]
    pub(crate) fn wait_at_most(
        &self,
        timeout: core::time::Duration,
    ) -> Result<u64, ListenerWaitError> {
        if let Err(e) = self.fd_set.timed_wait(timeout, FileEvent::Read, |_| {}) {
            return Err(match e {
                FileDescriptorSetWaitError::Interrupt => ListenerWaitError::InterruptSignal,
                _ => ListenerWaitError::InternalFailure,
            });
        }
        self.listener.try_wait(|_| {})
    }

    /// Tries `take` until it yields something, sleeping on this listener in between, for up
    /// to `timeout` in all; `Ok(None)` once that has passed. A wake-up may be left over from
    /// a message an earlier `take` drained: `take` then finds nothing new and the wait goes
    /// on for the time left.
    pub(crate) fn wait_for<R>(
        &self,
        timeout: core::time::Duration,
        mut take: impl FnMut() -> Result<Option<R>, MessageWaitError>,
    ) -> Result<Option<R>, MessageWaitError> {
        let deadline = monotonic_now_ns().saturating_add(duration_ns(timeout));
        loop {
            if let Some(taken) = take()? {
                return Ok(Some(taken));
            }
            let now = monotonic_now_ns();
            if now >= deadline {
                return Ok(None);
            }
            self.wait_at_most(core::time::Duration::from_nanos(deadline - now))
                .map_err(MessageWaitError::Wait)?;
        }
    }
}

/// Receive everything queued and keep the newest; the samples are returned to the
/// publisher as soon as they are copied out.
#[inline]
pub(crate) fn receive_newest<T: WireMessage>(
    subscriber: &Sub<T>,
) -> Result<Option<T>, MessageReceiveError> {
    receive_newest_by(subscriber, |sample| *sample.payload())
}

/// [`receive_newest`], keeping what `read` takes from the newest sample (its payload and,
/// for the daemon's state, the port it came from) before the sample goes back.
#[inline]
pub(crate) fn receive_newest_by<T: WireMessage, R>(
    subscriber: &Sub<T>,
    mut read: impl FnMut(&iceoryx2::sample::Sample<ipc::Service, T, ()>) -> R,
) -> Result<Option<R>, MessageReceiveError> {
    let mut newest = None;
    while let Some(sample) = subscriber.receive().map_err(MessageReceiveError)? {
        newest = Some(read(&sample));
    }
    Ok(newest)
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

#[cfg(test)]
mod tests {
    use super::*;

    fn derived_type_name<T: iceoryx2::prelude::ZeroCopySend>() -> &'static str {
        // SAFETY: `type_name` is unsafe to *implement* (a wrong name defeats iceoryx2's type
        // check); calling it only reads a static string.
        #[allow(unsafe_code)]
        unsafe {
            <T as iceoryx2::prelude::ZeroCopySend>::type_name()
        }
    }

    /// The labels are what a user reads in a connect error, and the names are both peers'
    /// meeting point: a row of the table must not drift from either.
    #[test]
    fn each_stream_names_its_services_and_ports_after_its_topic() {
        fn described<T>(s: &Stream<T>, names: &ServiceNames) -> Vec<String> {
            let (service, event) = ((s.service)(names), (s.event)(names));
            [
                service,
                event,
                s.publisher,
                s.notifier,
                s.subscriber,
                s.listener,
            ]
            .map(str::to_owned)
            .to_vec()
        }
        let names = ServiceNames::new("r").unwrap();
        let expected = |topic: &str| {
            [
                format!("balanced/r/{topic}"),
                format!("balanced/r/{topic}-event"),
                format!("{topic} publisher"),
                format!("{topic} notifier"),
                format!("{topic} subscriber"),
                format!("{topic} listener"),
            ]
            .to_vec()
        };
        assert_eq!(described(&STATE, &names), expected("state"));
        assert_eq!(described(&COMMAND, &names), expected("command"));
        assert_eq!(described(&TELEMETRY, &names), expected("telemetry"));
        assert_eq!(described(&TRACE, &names), expected("trace"));
        assert_eq!(
            [
                STATE.carries,
                COMMAND.carries,
                TELEMETRY.carries,
                TRACE.carries
            ],
            ["state samples", "commands", "telemetry", "cycle traces"]
        );
        assert_eq!(*STATE.qos, crate::qos::STATE);
        assert_eq!(*COMMAND.qos, crate::qos::COMMAND);
        assert_eq!(*TELEMETRY.qos, crate::qos::TELEMETRY);
        assert_eq!(*TRACE.qos, crate::qos::TRACE);
    }

    #[test]
    fn wire_type_names_match_the_derive_attribute() {
        assert_eq!(derived_type_name::<StateSample>(), StateSample::TYPE_NAME);
        assert_eq!(
            derived_type_name::<CurrentCommand>(),
            CurrentCommand::TYPE_NAME
        );
        assert_eq!(
            derived_type_name::<crate::OperatorRequest>(),
            crate::OperatorRequest::TYPE_NAME
        );
        assert_eq!(
            derived_type_name::<crate::OperatorResponse>(),
            crate::OperatorResponse::TYPE_NAME
        );
        assert_eq!(derived_type_name::<Telemetry>(), Telemetry::TYPE_NAME);
        assert_eq!(derived_type_name::<TraceBatch>(), TraceBatch::TYPE_NAME);
        assert_eq!(
            derived_type_name::<crate::TrajectoryWire>(),
            "balanced.TrajectoryWire.v1"
        );
    }

    #[test]
    fn settings_build_a_config_with_our_prefix_root_and_cleanup() {
        let s = IpcSettings {
            root_path: Some("/tmp/balanced-test-root/".into()),
            prefix: "bal_test_".into(),
        };
        let cfg = s.to_config().unwrap();
        assert_eq!(cfg.global.prefix.as_bytes(), b"bal_test_");
        assert_eq!(
            cfg.global.root_path().as_bytes(),
            b"/tmp/balanced-test-root/"
        );
        assert!(cfg.global.node.cleanup_dead_nodes_on_creation);
        assert!(cfg.global.service.cleanup_dead_nodes_on_open);
    }

    #[test]
    fn default_settings_keep_the_iceoryx2_default_root() {
        let cfg = IpcSettings::default().to_config().unwrap();
        assert_eq!(cfg.global.prefix.as_bytes(), b"iox2_");
        assert_eq!(
            cfg.global.root_path().as_bytes(),
            Config::default().global.root_path().as_bytes()
        );
    }

    #[test]
    fn invalid_settings_name_the_field_and_value() {
        let e = IpcSettings::with_prefix("a/b").to_config().unwrap_err();
        assert_eq!(e.field, "prefix");
        assert_eq!(e.value, "a/b");
        assert!(e.to_string().contains("prefix = \"a/b\""), "{e}");

        let e = IpcSettings {
            root_path: Some("relative/dir".into()),
            prefix: "x_".into(),
        }
        .to_config()
        .unwrap_err();
        assert_eq!(e.field, "root_path");
        assert!(e.to_string().contains("absolute"), "{e}");
    }
}
