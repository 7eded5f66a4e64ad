//! `balance-client`: everything a process needs to talk to the `balanced` daemon over
//! iceoryx2 shared memory, and nothing else. It holds the wire messages (one module per
//! direction), the service names and QoS (defined once, so both sides always agree), the
//! code-built iceoryx2 configuration, the project's only clock, and one small API per role:
//! [`Driver`] for a motor driver or simulated plant, [`ControlPorts`],
//! [`OperatorServer`], [`TelemetryPublisher`] and [`TracePublisher`] for the daemon,
//! [`Monitor`] for `balancectl` (each on an operator channel of its own, [`operator`]),
//! [`TraceSubscriber`] for recorders and live viewers, and
//! [`list_robots`] for finding which robots have a daemon.
//!
//! This is the one crate a motor-driver process links, so it must never depend on the
//! control math (`balance-control`) or on the daemon, never read iceoryx2 configuration
//! from files (the working directory decides which file iceoryx2 would pick), never
//! allocate or log in a per-cycle method beyond the single allocation inside iceoryx2's
//! `loan_uninit`, and never put a Rust enum into shared memory. `unsafe` is confined to the
//! system calls of [`clock`], [`shm`] and [`rt`] (`clock_gettime`, `statvfs`, `sigaction`,
//! `mlockall`, `getrlimit`, the thread's stack bounds).
//!
//! # Who a driver is
//! The daemon tells drivers apart by the iceoryx2 publisher port their samples come from
//! ([`PublisherPort`], handed out with every sample by [`ControlPorts::newest_state`]), not
//! by anything a sample carries: `session_id` and `seq` are the driver's own bookkeeping, and
//! anything that reads the robot's traffic can copy them. The state and command services
//! admit one publisher and one subscriber each ([`qos`]), checked exactly when a service is
//! opened, so beside a running driver and daemon no other process can publish state or read
//! either stream; recorders and viewers read the daemon's trace ([`TraceSubscriber`]).
//!
//! [`rt`] is the real-time setup of a thread (memory locking, pinning, SCHED_FIFO, the DMA
//! latency hold, the stack pre-fault), each step reported loudly: the daemon's control thread
//! and a motor driver's loop need the same, so it lives here rather than in the daemon.
//!
//! # Threads
//! iceoryx2 `ipc::Service` nodes and ports are not `Send`. Every handle here owns its own
//! node; build each one on the thread that uses it (the daemon's control thread builds
//! [`ControlPorts`], its stats thread an [`OperatorServer`] and a [`TelemetryPublisher`]).
//!
//! # A motor driver in brief
//! ```no_run
//! use balance_client::{Driver, StateReading};
//! let mut driver = Driver::builder("wheelie").create()?;
//! loop {
//!     let reading = StateReading::default(); // read the sensors here
//!     driver.publish_state(&reading)?;
//!     let view = driver.latest_command(); // zero current unless fresh and finite
//!     let (_left_a, _right_a) = view.currents_a(); // apply to the motors here
//! #   break;
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//! `examples/motor_driver.rs` is the full, paced version.

#![deny(unsafe_code)]
#![warn(missing_docs)]

#[allow(unsafe_code)]
// a GlobalAlloc is unsafe by definition; the module says why each block is sound
pub mod alloc_count;
#[allow(unsafe_code)]
// a GlobalAlloc is unsafe by definition; the module says why each block is sound
pub mod alloc_pool;
pub mod clock;
mod control_ports;
pub mod discovery;
mod driver;
pub mod error;
pub mod fleet;
mod ipc;
pub mod messages;
mod monitor;
pub mod names;
pub mod operator;
pub mod qos;
pub mod rt;
pub mod shm;
#[cfg(feature = "json")]
pub mod status_report;
mod telemetry;
mod trace;
pub mod usage;
pub mod wire_layout;

pub use control_ports::{ControlPorts, ControlPortsBuilder, PublisherPort, ReceivedState};
pub use discovery::{list_robots, DaemonNode, RobotListError, RobotService};
pub use driver::{
    CommandSource, CommandView, Driver, DriverBuilder, StatePublishError, StateReading,
};
pub use ipc::{
    ConnectError, IpcSettings, IpcSettingsError, MessagePublishError, MessageReceiveError,
    MessageWaitError,
};
pub use messages::{
    CountSpec, Counters, CurrentCommand, FaultCode, Mode, OperatorAnswer, OperatorAsk,
    OperatorRequest, OperatorResponse, RejectReason, Request, RequestVerdict, Setpoint, Stage,
    StateSample, Telemetry, TraceBatch, TrajectoryKind, TrajectoryWire, TransitionCause,
    TransitionTrace, UnknownCodeError, VerdictEntry,
};
pub use monitor::{Monitor, MonitorBuilder, VerdictWait};
pub use names::{InvalidRobotNameError, ServiceNames, MAX_ROBOT_NAME_LEN};
pub use operator::{ControlQueue, OperatorCounts, OperatorServer};
pub use qos::{EventQos, PubSubQos, RequestResponseQos};
pub use shm::{install_sigbus_report, SharedMemoryFullError};
pub use telemetry::{TelemetryPublisher, TelemetryPublisherBuilder};
pub use trace::{TraceBuilder, TracePublisher, TraceSubscriber};
