//! The motor-driver side: publish state, apply the newest valid command.

use core::time::Duration;

use crate::clock::{duration_ns, monotonic_now_ns};
use crate::control_ports::PublisherPort;
use core::fmt;

use crate::ipc::{
    self, ConnectError, Connector, IpcNode, IpcNotifier, IpcSettings, MessagePublishError,
    MessageReceiveError, MessageWaitError, PreciseListener, Pub, Sub,
};
use crate::messages::{CurrentCommand, FaultCode, Mode, StateSample};
use crate::names::ServiceNames;

/// One sensor reading, in the units of [`StateSample`]. [`Driver::publish_state`] adds
/// `seq`, `session_id` and the stamp.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StateReading {
    /// Wheel-axle position, m.
    pub x_m: f64,
    /// Wheel-axle velocity, m/s.
    pub x_dot_m_s: f64,
    /// Body pitch from upright, rad.
    pub pitch_rad: f64,
    /// Body pitch rate, rad/s.
    pub pitch_rate_rad_s: f64,
    /// Heading, rad.
    pub yaw_rad: f64,
    /// Heading rate, rad/s.
    pub yaw_rate_rad_s: f64,
}

impl StateReading {
    /// A reading from a state vector in the controller's order
    /// `[x, x_dot, theta, theta_dot, psi, psi_dot]` (theta = pitch, psi = yaw), as a
    /// simulator or an estimator holds it.
    pub const fn from_state_array(s: [f64; 6]) -> Self {
        Self {
            x_m: s[0],
            x_dot_m_s: s[1],
            pitch_rad: s[2],
            pitch_rate_rad_s: s[3],
            yaw_rad: s[4],
            yaw_rate_rad_s: s[5],
        }
    }

    /// The sample that carries this reading as `seq` of `session_id`, measured at `stamp_ns`,
    /// with no flags: what [`Driver::publish_state`] sends, for a process that stamps and
    /// numbers its own samples (a simulator in lockstep, a test).
    pub const fn sample(&self, seq: u64, session_id: u64, stamp_ns: u64) -> StateSample {
        StateSample {
            seq,
            session_id,
            stamp_ns,
            x_m: self.x_m,
            x_dot_m_s: self.x_dot_m_s,
            pitch_rad: self.pitch_rad,
            pitch_rate_rad_s: self.pitch_rate_rad_s,
            yaw_rad: self.yaw_rad,
            yaw_rate_rad_s: self.yaw_rate_rad_s,
            flags: 0,
            _reserved: 0,
        }
    }
}

/// Why [`CommandView::command`] is what it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandSource {
    /// The newest command from the daemon, received within the timeout, finite, answering
    /// this driver's session: apply it.
    Fresh,
    /// The newest command was received longer ago than the driver's command timeout: the
    /// daemon is dead, stuck or descheduled. Zero current substituted.
    TimedOut,
    /// The newest command has a NaN or infinite current. Zero current substituted.
    NonFinite,
    /// The newest command answers a state sample of another session (a previous run of
    /// this driver) or no sample at all (session 0): it was not computed from this driver's
    /// state. Zero current substituted.
    OtherSession,
    /// No command has been received since this driver connected. Zero current.
    NeverReceived,
}

/// What to apply to the motors now, and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandView {
    /// The command to apply. Zero current unless `source` is [`CommandSource::Fresh`].
    pub command: CurrentCommand,
    /// Why `command` was chosen.
    pub source: CommandSource,
    /// The newest command actually received, even when it was refused (for logging).
    pub received: Option<CurrentCommand>,
    /// Time since `received` arrived, ns, on this driver's monotonic clock.
    pub age_ns: Option<u64>,
}

impl CommandView {
    /// True when the daemon's command is applied as sent.
    pub fn is_fresh(&self) -> bool {
        self.source == CommandSource::Fresh
    }

    /// `(left, right)` current to apply, A.
    pub fn currents_a(&self) -> (f64, f64) {
        (self.command.i_left_a, self.command.i_right_a)
    }
}

/// Builder for [`Driver`]; see [`Driver::builder`].
#[derive(Debug, Clone)]
pub struct DriverBuilder {
    robot: String,
    ipc: IpcSettings,
    command_timeout: Duration,
}

impl DriverBuilder {
    /// Where iceoryx2 keeps its files; must match the daemon's. Default: [`IpcSettings::default`].
    pub fn ipc(mut self, settings: IpcSettings) -> Self {
        self.ipc = settings;
        self
    }

    /// How long a received command stays valid (default 20 ms, i.e. 20 periods at 1 kHz).
    /// Pick it from the plant: the longest time the robot may run on one current without a
    /// fresh correction before zero current is the safer choice.
    pub fn command_timeout(mut self, timeout: Duration) -> Self {
        self.command_timeout = timeout;
        self
    }

    /// Opens the state and command services (creating them if the daemon is not running
    /// yet, so the driver can start first).
    pub fn create(self) -> Result<Driver, ConnectError> {
        let (names, c, node) = Connector::open(&self.robot, &self.ipc, "driver")?;

        let (state_publisher, state_notifier) =
            c.publishing(&node, &names, &ipc::STATE, "motor driver")?;
        let (command_subscriber, command_listener) =
            c.exclusive_subscribing(&node, &names, &ipc::COMMAND, "motor driver")?;

        let session_id = new_session_id();
        Ok(Driver {
            state_publisher,
            state_notifier,
            command_subscriber,
            command_listener,
            _node: node,
            names,
            session_id,
            next_seq: 1,
            last_published: None,
            current_session: session_id,
            command_timeout_ns: duration_ns(self.command_timeout),
            newest: None,
            receive_errors: 0,
        })
    }
}

#[derive(Debug, Clone, Copy)]
struct Received {
    command: CurrentCommand,
    received_ns: u64,
}

/// Receives everything queued; the newest becomes `newest`. Returns it if any arrived during
/// this call. It takes the driver's two fields rather than the driver so that a wait can
/// sleep on the listener beside them.
fn receive_into(
    subscriber: &Sub<CurrentCommand>,
    newest: &mut Option<Received>,
) -> Result<Option<CurrentCommand>, MessageReceiveError> {
    let got = ipc::receive_newest(subscriber)?;
    if let Some(command) = got {
        *newest = Some(Received {
            command,
            received_ns: monotonic_now_ns(),
        });
    }
    Ok(got)
}

/// The motor driver's connection to the daemon: publishes [`StateSample`]s, receives
/// [`CurrentCommand`]s, and guards the motors with its own watchdog.
///
/// The watchdog is the second line of defence. The daemon stops commanding current when
/// it detects a fault, but if the daemon itself dies, hangs or is descheduled, nobody sends
/// that zero. So the driver judges every command on its own clock:
/// [`Driver::latest_command`] returns zero current once the newest command is older than the
/// command timeout, is non-finite, or answers another session. Call it every cycle and
/// apply exactly what it returns.
///
/// Not `Send`: iceoryx2 ports are bound to the thread that created them. Create the
/// driver on the thread that runs the loop.
///
/// One period of a driver's loop. With no daemon running (as here), the sample is published
/// all the same and the command the motors get is zero current, and says why:
///
/// ```
/// use balance_client::{CommandSource, Driver, IpcSettings, StateReading};
///
/// let ipc = IpcSettings {
///     root_path: Some(std::env::temp_dir().join("balance-doc-driver")),
///     prefix: format!("docdrv{}_", std::process::id()),
/// };
/// let mut driver = Driver::builder("doc-robot").ipc(ipc).create()?;
///
/// // 1. Read the sensors, 2. publish at once, so the stamp is the sensing time.
/// let reading = StateReading { pitch_rad: 0.01, ..StateReading::default() };
/// let sample = driver.publish_state(&reading)?;
/// assert_eq!(sample.seq, 1);
///
/// // 3. Apply exactly what the watchdog allows.
/// let view = driver.latest_command();
/// assert_eq!(view.source, CommandSource::NeverReceived);
/// assert_eq!(view.currents_a(), (0.0, 0.0));
///
/// // A driver that stops on purpose says so, and the daemon disarms instead of waiting.
/// driver.end_session(&reading)?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Driver {
    // Ports are declared before the node so they are dropped first.
    state_publisher: Pub<StateSample>,
    state_notifier: IpcNotifier,
    command_subscriber: Sub<CurrentCommand>,
    command_listener: PreciseListener,
    _node: IpcNode,
    names: ServiceNames,
    session_id: u64,
    next_seq: u64,
    last_published: Option<(u64, u64)>,
    current_session: u64,
    command_timeout_ns: u64,
    newest: Option<Received>,
    receive_errors: u64,
}

impl Driver {
    /// Starts configuring a driver for `robot_name` (validated by [`Driver::builder`]'s
    /// `create`, see [`ServiceNames::new`]).
    pub fn builder(robot_name: &str) -> DriverBuilder {
        DriverBuilder {
            robot: robot_name.to_owned(),
            ipc: IpcSettings::default(),
            command_timeout: Duration::from_millis(20),
        }
    }

    /// The service names this driver uses.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// The random session id [`Driver::publish_state`] stamps on every sample. It is the
    /// driver's own bookkeeping (which commands answer this run's samples) and a label in
    /// records and logs, not a credential: anything that reads the robot's traffic can learn
    /// it. The daemon tells drivers apart by [`Driver::port`].
    pub fn session_id(&self) -> u64 {
        self.session_id
    }

    /// This driver's state publisher port, as the daemon sees it on every sample
    /// ([`ReceivedState::port`](crate::ReceivedState::port)). iceoryx2 assigns it when the
    /// driver is created; a new driver (a restarted process) has another one.
    pub fn port(&self) -> PublisherPort {
        PublisherPort::from_raw(self.state_publisher.id().value())
    }

    /// The command timeout in ns.
    pub fn command_timeout_ns(&self) -> u64 {
        self.command_timeout_ns
    }

    /// Receive errors seen while draining commands. [`Driver::latest_command`] cannot fail
    /// (the motors must always get a current), so it counts them here instead; while they
    /// persist, the watchdog times out and zero current is applied.
    pub fn receive_errors(&self) -> u64 {
        self.receive_errors
    }

    /// Publishes a reading stamped now (`CLOCK_MONOTONIC`) with the next `seq` of this
    /// driver's session, and wakes the daemon. Call it right after reading the sensors so
    /// the stamp is the sensing time. Returns the sample as sent.
    pub fn publish_state(
        &mut self,
        reading: &StateReading,
    ) -> Result<StateSample, StatePublishError> {
        self.publish_reading(reading, 0)
    }

    /// Publishes `reading` as this driver's last sample ([`StateSample::FLAG_SESSION_END`]):
    /// call it once when the driver stops on purpose (its run is over, it was told to quit),
    /// so that the daemon ends the session (a balancing robot is disarmed, cause
    /// `DriverEnded`) instead of waiting for the samples to go stale, and the log says the
    /// run ended rather than that it stopped on stale samples. Apply zero current afterwards.
    pub fn end_session(
        &mut self,
        reading: &StateReading,
    ) -> Result<StateSample, StatePublishError> {
        self.publish_reading(reading, StateSample::FLAG_SESSION_END)
    }

    /// Continues in a new session after [`Driver::end_session`]: a new random id, and `seq`
    /// starting again at 1. For a driver that keeps running after it stopped its motors on its
    /// own (an axis fault, a dead bus, a stale command): the daemon adopts the new session at
    /// once as a new driver, disarmed, and never resumes balancing in it without `balancectl
    /// arm`, whatever its resume rule would have allowed the old one.
    pub fn begin_new_session(&mut self) {
        self.session_id = new_session_id();
        self.next_seq = 1;
    }

    fn publish_reading(
        &mut self,
        reading: &StateReading,
        flags: u32,
    ) -> Result<StateSample, StatePublishError> {
        let sample = StateSample {
            flags,
            ..reading.sample(self.next_seq, self.session_id, monotonic_now_ns())
        };
        self.publish_state_sample(sample)?;
        Ok(sample)
    }

    /// Publishes a sample the caller filled completely (a simulator with
    /// [`StateSample::FLAG_SIMULATED_CLOCK`], or hardware with its own sensing stamps).
    ///
    /// Still refuses a `seq` that does not increase within a session, because the daemon
    /// would reject it as a replay. A new `session_id` starts a new session, and commands
    /// are then only accepted if they answer it.
    pub fn publish_state_sample(&mut self, sample: StateSample) -> Result<(), StatePublishError> {
        if sample.session_id == 0 {
            return Err(StatePublishError::ZeroSessionId);
        }
        if let Some((session_id, previous)) = self.last_published {
            if session_id == sample.session_id && sample.seq <= previous {
                return Err(StatePublishError::SeqNotIncreasing {
                    session_id,
                    previous,
                    got: sample.seq,
                });
            }
        }
        ipc::publish(&self.state_publisher, &self.state_notifier, &sample)?;
        self.last_published = Some((sample.session_id, sample.seq));
        self.current_session = sample.session_id;
        if sample.session_id == self.session_id {
            self.next_seq = sample.seq.saturating_add(1);
        }
        Ok(())
    }

    /// The command to apply now: the newest valid command, or zero current with the reason.
    ///
    /// Drains everything the daemon sent since the last call and stamps the newest with this
    /// driver's clock, so call it every cycle: the age is measured from when the driver saw
    /// the command. Substituted commands are `CurrentCommand::zero(Mode::SafeStop,
    /// FaultCode::None)` (or `Mode::Disarmed` before anything arrived). Allocates nothing,
    /// cannot fail, does not block.
    pub fn latest_command(&mut self) -> CommandView {
        self.drain_commands();
        self.judge(monotonic_now_ns())
    }

    /// Waits up to `timeout` for a new command and returns the newest one, unjudged (it may
    /// be non-finite: apply [`Driver::latest_command`], not this). `Ok(None)` on timeout.
    ///
    /// Sleeps on the command event with `select` on the listener's descriptor: not a
    /// WaitSet (it allocates on every wake-up) and not `Listener::timed_wait` (it rounds
    /// the timeout up to kernel jiffies, milliseconds).
    pub fn wait_command(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<CurrentCommand>, MessageWaitError> {
        self.wait_command_where(timeout, |_| true)
    }

    /// Lockstep helper: waits up to `timeout` for a command that answers sample `seq` (or a
    /// later one) of the current session, skipping commands that answer older samples.
    pub fn wait_command_answering(
        &mut self,
        seq: u64,
        timeout: Duration,
    ) -> Result<Option<CurrentCommand>, MessageWaitError> {
        let session = self.current_session;
        self.wait_command_where(timeout, |c| {
            c.answers_session_id == session && c.answers_seq >= seq
        })
    }

    fn wait_command_where(
        &mut self,
        timeout: Duration,
        accept: impl Fn(&CurrentCommand) -> bool,
    ) -> Result<Option<CurrentCommand>, MessageWaitError> {
        self.command_listener.wait_for(timeout, || {
            let got = receive_into(&self.command_subscriber, &mut self.newest)?;
            Ok(got.filter(|c| accept(c)))
        })
    }

    fn drain_commands(&mut self) {
        if receive_into(&self.command_subscriber, &mut self.newest).is_err() {
            self.receive_errors += 1;
        }
    }

    fn judge(&self, now_ns: u64) -> CommandView {
        let Some(r) = self.newest else {
            return CommandView {
                command: CurrentCommand::zero(Mode::Disarmed, FaultCode::None),
                source: CommandSource::NeverReceived,
                received: None,
                age_ns: None,
            };
        };
        let age_ns = now_ns.saturating_sub(r.received_ns);
        let answers = r.command.answers_session_id;
        let source = if age_ns > self.command_timeout_ns {
            CommandSource::TimedOut
        } else if !r.command.is_finite() {
            CommandSource::NonFinite
        } else if answers == 0 || answers != self.current_session {
            // 0 answers no sample: a zero command of a daemon that has nothing to answer,
            // never current to apply.
            CommandSource::OtherSession
        } else {
            CommandSource::Fresh
        };
        let command = if source == CommandSource::Fresh {
            r.command
        } else {
            CurrentCommand::zero(Mode::SafeStop, FaultCode::None)
        };
        CommandView {
            command,
            source,
            received: Some(r.command),
            age_ns: Some(age_ns),
        }
    }
}

/// A random, non-zero id per driver session. Seeded from the OS through std's `RandomState`
/// (which draws its keys from the kernel's random source) mixed with pid and time, so two
/// drivers, or one driver restarted within the same nanosecond, do not collide. Not
/// cryptographic; it only has to tell sessions apart.
fn new_session_id() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    loop {
        let mut h = std::collections::hash_map::RandomState::new().build_hasher();
        h.write_u32(std::process::id());
        h.write_u64(monotonic_now_ns());
        let id = h.finish();
        if id != 0 {
            return id;
        }
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn session_ids_differ_and_are_non_zero() {
        let a = new_session_id();
        let b = new_session_id();
        assert_ne!(a, 0);
        assert_ne!(a, b);
    }
}
