//! The topics every balanced recording and live view carries, and the one conversion from a
//! cycle record to their messages.
//!
//! Pinned: other tools (the tests' independent reader, the shipped Foxglove layout,
//! `balance-sim replay`) find the data by these topic names and field names. The messages are
//! JSON with a JSON schema (schemars), which Foxglove's Plot, Raw Messages and Log panels read
//! with no set-up, and which any reader decodes without generated code. Field names carry
//! their units, like the wire messages.
//!
//! The desk's fleet view (`balance-foxglove --zenoh`, [`FleetTopics`]) carries the same
//! messages per robot under `/<robot>` ([`ROBOT_TOPICS`], [`robot_topic`]), with the same
//! schemas, and again on the combined `/fleet/…` topics with a `robot` field ([`OfRobot`]),
//! which a layout's `{robot==$robot}` filter selects.

use std::sync::Arc;

use balance_client::messages::trace::{flags, CycleRecord, TransitionTrace};
use balance_client::Stage;
use balance_client::{FaultCode, Mode, TransitionCause};
use foxglove::messages::{Log, Timestamp};
use foxglove::{Channel, ChannelBuilder, Context};
use schemars::JsonSchema;
use serde::{Deserialize, Deserializer, Serialize};

/// `/state`: the state the controller saw, one message per cycle.
pub const STATE: &str = "/state";
/// `/command`: the wheel currents the daemon published, one message per cycle.
pub const COMMAND: &str = "/command";
/// `/reference`: the reference trajectory the controller tracked, one message per cycle.
pub const REFERENCE: &str = "/reference";
/// `/controller`: the controller's internals, one message per cycle.
pub const CONTROLLER: &str = "/controller";
/// `/timing`: the cycle's stage latencies, one message per cycle.
pub const TIMING: &str = "/timing";
/// `/mode`: every lifecycle transition with its cause, as a `foxglove.Log`.
pub const MODE: &str = "/mode";

/// Every topic, in the order a reader lists them.
pub const ALL: [&str; 6] = [STATE, COMMAND, REFERENCE, CONTROLLER, TIMING, MODE];
/// The topics with exactly one message per recorded cycle.
pub const PER_CYCLE: [&str; 5] = [STATE, COMMAND, REFERENCE, CONTROLLER, TIMING];

/// Implements Foxglove's `Encode` for a topic's message: JSON, with the JSON schema schemars
/// derives (definitions inlined, as Foxglove needs) under a stable name of ours
/// (`balanced.State`...), so neither a Rust path nor its move to another module shows in a
/// recording.
macro_rules! json_topic {
    ($type:ty, $schema_name:literal) => {
        impl foxglove::Encode for $type {
            type Error = serde_json::Error;

            fn get_schema() -> Option<foxglove::Schema> {
                let generator = schemars::generate::SchemaSettings::draft07()
                    .with(|s| s.inline_subschemas = true)
                    .into_generator();
                let schema = generator.into_root_schema_for::<$type>();
                Some(foxglove::Schema::new(
                    $schema_name,
                    "jsonschema",
                    serde_json::to_vec(&schema).ok()?,
                ))
            }

            fn get_message_encoding() -> String {
                "json".to_owned()
            }

            fn encode(&self, buf: &mut impl foxglove::bytes::BufMut) -> Result<(), Self::Error> {
                serde_json::to_writer(foxglove::bytes::BufMut::writer(buf), self)
            }
        }
    };
}

json_topic!(StateMessage, "balanced.State");
json_topic!(CommandMessage, "balanced.Command");
json_topic!(ReferenceMessage, "balanced.Reference");
json_topic!(ControllerMessage, "balanced.Controller");
json_topic!(TimingMessage, "balanced.Timing");

/// A NaN or infinity has no JSON form (serde_json writes `null`): read `null` back as NaN so
/// a rejected sample's garbage round-trips as "not a number" instead of failing the reader.
fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// `None` for a value that is not finite, so a diagnostic a controller does not have (NaN)
/// shows as a gap in a plot, not as a spike.
fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// `/state`. The keys are those of `balancectl status --json`'s `state` object.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StateMessage {
    /// The sample's sequence number (the key that joins the per-cycle topics).
    pub seq: u64,
    /// When the driver measured it, `CLOCK_MONOTONIC` ns (simulated ns for balance-sim).
    pub stamp_ns: u64,
    /// The driver session that sent it (a restarted driver is a new one).
    pub session_id: u64,
    /// Cycles the daemon's ring dropped right before this one: they have no messages.
    pub dropped_before: u64,
    #[serde(deserialize_with = "nan_if_null")]
    pub x_m: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub x_dot_m_s: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub pitch_rad: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub pitch_rate_rad_s: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub yaw_rad: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub yaw_rate_rad_s: f64,
    /// The sample was rejected (the command is zero current).
    pub rejected: bool,
}

impl StateMessage {
    /// The sample as the control crate's state vector [x, ẋ, θ, θ̇, ψ, ψ̇], the order of the
    /// daemon's CSV record and of every trajectory file.
    pub fn state_array(&self) -> [f64; 6] {
        [
            self.x_m,
            self.x_dot_m_s,
            self.pitch_rad,
            self.pitch_rate_rad_s,
            self.yaw_rad,
            self.yaw_rate_rad_s,
        ]
    }
}

/// `/command`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CommandMessage {
    pub seq: u64,
    #[serde(deserialize_with = "nan_if_null")]
    pub i_left_a: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub i_right_a: f64,
    /// The daemon's mode when it answered (`Balancing`, `SafeStop`, ...).
    pub mode: String,
    /// Why it is stopped (`None` while nothing is wrong, `StaleSamples`, `Fall`, ...).
    pub fault: String,
    /// Clamped to `limits.i_max_a` on at least one wheel.
    pub saturated: bool,
    /// Limited by `limits.slew_a_per_ms`.
    pub slew_limited: bool,
}

/// `/reference`: x_d, θ_d, ψ_d and their first two derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ReferenceMessage {
    pub seq: u64,
    pub x_m: Option<f64>,
    pub x_dot_m_s: Option<f64>,
    pub x_ddot_m_s2: Option<f64>,
    pub pitch_rad: Option<f64>,
    pub pitch_rate_rad_s: Option<f64>,
    pub pitch_acc_rad_s2: Option<f64>,
    pub yaw_rad: Option<f64>,
    pub yaw_rate_rad_s: Option<f64>,
    pub yaw_acc_rad_s2: Option<f64>,
}

/// `/controller`: the sliding surfaces, and per subsystem (forward x, pitch θ, yaw ψ) the RBF
/// weight norm ‖Ŵ‖ and the learnt estimate f̂ beside the nominal model's f. `null` where the
/// running controller has no such quantity (LQR has no surface; HSMC no networks).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ControllerMessage {
    pub seq: u64,
    /// Hierarchical sliding surface S.
    pub sliding_s: Option<f64>,
    /// Third-layer sliding variable s3.
    pub s3: Option<f64>,
    pub weight_norm_x: Option<f64>,
    pub weight_norm_pitch: Option<f64>,
    pub weight_norm_yaw: Option<f64>,
    pub f_hat_x: Option<f64>,
    pub f_hat_pitch: Option<f64>,
    pub f_hat_yaw: Option<f64>,
    pub f_nominal_x: Option<f64>,
    pub f_nominal_pitch: Option<f64>,
    pub f_nominal_yaw: Option<f64>,
}

/// `/timing`: each stage of the cycle in µs (the daemon's histograms keep ns; µs plot at a
/// readable scale), `null` where the stage did not happen. A stage's field is its
/// [`Stage::name`] with `_us` (a test holds them together). The default is a cycle nothing
/// timed, as an offline simulator's.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TimingMessage {
    pub seq: u64,
    pub wake_us: Option<f64>,
    pub compute_us: Option<f64>,
    pub publish_us: Option<f64>,
    pub end_to_end_us: Option<f64>,
    pub periodic_lateness_us: Option<f64>,
    /// The control thread saw the cycle overrun its budget.
    pub deadline_miss: bool,
}

/// The five per-cycle messages of one record.
#[derive(Debug, Clone, PartialEq)]
pub struct CycleMessages {
    pub state: StateMessage,
    pub command: CommandMessage,
    pub reference: ReferenceMessage,
    pub controller: ControllerMessage,
    pub timing: TimingMessage,
}

fn mode_name(code: u32) -> String {
    match Mode::from_code(code) {
        Ok(m) => format!("{m:?}"),
        Err(_) => format!("unknown({code})"),
    }
}

fn fault_name(code: u32) -> String {
    match FaultCode::from_code(code) {
        Ok(f) => format!("{f:?}"),
        Err(_) => format!("unknown({code})"),
    }
}

fn stage_us(stage: Stage, r: &CycleRecord) -> Option<f64> {
    stage.duration_ns(r).map(|ns| ns as f64 / 1e3)
}

impl CycleMessages {
    /// The messages of `r`: the only place a record becomes topics.
    pub fn of(r: &CycleRecord) -> CycleMessages {
        let [x, x_dot, theta, theta_dot, psi, psi_dot] = r.state;
        let f = r.reference.map(finite);
        CycleMessages {
            state: StateMessage {
                seq: r.seq,
                stamp_ns: r.stamp_ns,
                session_id: r.session_id,
                dropped_before: r.ring_dropped_before,
                x_m: x,
                x_dot_m_s: x_dot,
                pitch_rad: theta,
                pitch_rate_rad_s: theta_dot,
                yaw_rad: psi,
                yaw_rate_rad_s: psi_dot,
                rejected: r.flags & flags::REJECTED != 0,
            },
            command: CommandMessage {
                seq: r.seq,
                i_left_a: r.i_l_a,
                i_right_a: r.i_r_a,
                mode: mode_name(r.mode),
                fault: fault_name(r.fault),
                saturated: r.flags & flags::SATURATED != 0,
                slew_limited: r.flags & flags::SLEW_LIMITED != 0,
            },
            reference: ReferenceMessage {
                seq: r.seq,
                x_m: f[0],
                x_dot_m_s: f[1],
                x_ddot_m_s2: f[2],
                pitch_rad: f[3],
                pitch_rate_rad_s: f[4],
                pitch_acc_rad_s2: f[5],
                yaw_rad: f[6],
                yaw_rate_rad_s: f[7],
                yaw_acc_rad_s2: f[8],
            },
            controller: ControllerMessage {
                seq: r.seq,
                sliding_s: finite(r.sliding_s),
                s3: finite(r.s3),
                weight_norm_x: finite(r.weight_norms[0]),
                weight_norm_pitch: finite(r.weight_norms[1]),
                weight_norm_yaw: finite(r.weight_norms[2]),
                f_hat_x: finite(r.f_hat[0]),
                f_hat_pitch: finite(r.f_hat[1]),
                f_hat_yaw: finite(r.f_hat[2]),
                f_nominal_x: finite(r.f_nominal[0]),
                f_nominal_pitch: finite(r.f_nominal[1]),
                f_nominal_yaw: finite(r.f_nominal[2]),
            },
            timing: TimingMessage {
                seq: r.seq,
                wake_us: stage_us(Stage::Wake, r),
                compute_us: stage_us(Stage::Compute, r),
                publish_us: stage_us(Stage::Publish, r),
                end_to_end_us: stage_us(Stage::EndToEnd, r),
                periodic_lateness_us: stage_us(Stage::PeriodicLateness, r),
                deadline_miss: r.flags & flags::DEADLINE_MISS != 0,
            },
        }
    }
}

/// `balanced/<robot>/state` on zenoh: one cycle's state, reference and command, the very
/// messages of the `/state`, `/reference` and `/command` topics, so the fleet bridge and the
/// Foxglove bridge share one definition (a desk's `balance-foxglove --zenoh` logs them under
/// `/<robot>/state`... unchanged).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FleetStateMessage {
    pub state: StateMessage,
    pub reference: ReferenceMessage,
    pub command: CommandMessage,
}

impl FleetStateMessage {
    /// The fleet message of `r`.
    pub fn of(r: &CycleRecord) -> FleetStateMessage {
        let m = CycleMessages::of(r);
        FleetStateMessage {
            state: m.state,
            reference: m.reference,
            command: m.command,
        }
    }
}

/// `balanced/<robot>/transitions` on zenoh: one lifecycle transition, with the names and the
/// raw codes (an unknown code stays visible) and the daemon's own text.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct TransitionMessage {
    /// Counts the daemon run's transitions from 1: a gap is a lost transition.
    pub index: u64,
    /// The robot computer's `CLOCK_MONOTONIC` ns when it happened.
    pub at_ns: u64,
    pub mode: String,
    pub mode_code: u32,
    pub fault: String,
    pub fault_code: u32,
    pub cause: String,
    pub cause_code: u32,
    /// The daemon's description (`Balancing -> SafeStop on stale (cause StaleSamples)`).
    pub text: String,
}

impl TransitionMessage {
    /// The fleet message of `t`.
    pub fn of(t: &TransitionTrace) -> TransitionMessage {
        TransitionMessage {
            index: t.index,
            at_ns: t.at_ns,
            mode: mode_name(t.mode),
            mode_code: t.mode,
            fault: fault_name(t.fault),
            fault_code: t.fault,
            cause: match TransitionCause::from_code(t.cause) {
                Ok(c) => format!("{c:?}"),
                Err(_) => format!("unknown({})", t.cause),
            },
            cause_code: t.cause,
            text: t.text().into_owned(),
        }
    }

    /// The `/mode` log of this transition at `unix_ns`, as [`mode_log`] writes a local one.
    pub fn log(&self, unix_ns: u64, process: &str) -> Log {
        use foxglove::messages::log::Level;
        let stopped = matches!(self.mode.as_str(), "SafeStop" | "Fault") || self.fault != "None";
        Log {
            timestamp: Some(timestamp(unix_ns)),
            level: if stopped { Level::Warning } else { Level::Info } as i32,
            message: format!("#{} {}", self.index, self.text),
            name: process.to_owned(),
            file: String::new(),
            line: 0,
        }
    }
}

/// A `foxglove.Log`'s timestamp of Unix time `unix_ns`.
fn timestamp(unix_ns: u64) -> Timestamp {
    Timestamp::new(
        (unix_ns / 1_000_000_000) as u32,
        (unix_ns % 1_000_000_000) as u32,
    )
}

/// The `/mode` message of a transition at `unix_ns`: a warning when it leaves the robot
/// without current (SafeStop, Fault), information otherwise.
pub fn mode_log(t: &TransitionTrace, unix_ns: u64, process: &str) -> Log {
    TransitionMessage::of(t).log(unix_ns, process)
}

/// The six topics' channels in one Foxglove context, so a recorder or a live server attached
/// to that context gets exactly these.
pub struct Topics {
    context: Arc<Context>,
    process: String,
    state: Channel<StateMessage>,
    command: Channel<CommandMessage>,
    reference: Channel<ReferenceMessage>,
    controller: Channel<ControllerMessage>,
    timing: Channel<TimingMessage>,
    mode: Channel<Log>,
}

impl Topics {
    /// The channels in a new context of their own; `process` names the writer in `/mode`
    /// messages (`balanced`, `balance-sim`...).
    pub fn new(process: &str) -> Topics {
        let context = Context::new();
        let channel = |topic: &str| ChannelBuilder::new(topic).context(&context);
        Topics {
            state: channel(STATE).build(),
            command: channel(COMMAND).build(),
            reference: channel(REFERENCE).build(),
            controller: channel(CONTROLLER).build(),
            timing: channel(TIMING).build(),
            mode: channel(MODE).build(),
            process: process.to_owned(),
            context,
        }
    }

    /// The context recorders and servers attach to.
    pub fn context(&self) -> &Arc<Context> {
        &self.context
    }

    /// Logs one cycle on the five per-cycle topics at `unix_ns`.
    pub fn log_cycle(&self, record: &CycleRecord, unix_ns: u64) {
        let m = CycleMessages::of(record);
        self.state.log_with_time(&m.state, unix_ns);
        self.command.log_with_time(&m.command, unix_ns);
        self.reference.log_with_time(&m.reference, unix_ns);
        self.controller.log_with_time(&m.controller, unix_ns);
        self.timing.log_with_time(&m.timing, unix_ns);
    }

    /// Logs one transition on `/mode` at `unix_ns`.
    pub fn log_transition(&self, transition: &TransitionTrace, unix_ns: u64) {
        self.mode
            .log_with_time(&mode_log(transition, unix_ns, &self.process), unix_ns);
    }
}

/// Maps `CLOCK_MONOTONIC` stamps to the Unix time Foxglove's time axis expects, by the offset
/// between the two clocks when it is made (a later wall-clock step does not bend a run).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WallClock {
    offset_ns: i128,
}

impl WallClock {
    /// The offset now.
    pub fn now() -> WallClock {
        let unix = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as i128)
            .unwrap_or(0);
        let mono = i128::from(balance_client::clock::monotonic_now_ns());
        WallClock {
            offset_ns: unix - mono,
        }
    }

    /// A clock that puts monotonic time `start_ns` at Unix time `unix_start_ns`: a simulated
    /// run starts where the wall clock is when it starts.
    pub fn starting_at(start_ns: u64, unix_start_ns: u64) -> WallClock {
        WallClock {
            offset_ns: i128::from(unix_start_ns) - i128::from(start_ns),
        }
    }

    /// Unix ns of monotonic `ns` (saturating at the ends of u64).
    pub fn unix_ns(&self, ns: u64) -> u64 {
        (i128::from(ns) + self.offset_ns).clamp(0, i128::from(u64::MAX)) as u64
    }
}

/// `/telemetry`: a robot's `balancectl status --json` object as its fleet bridge publishes it
/// (10 Hz). Only the desk's fleet view has it; a local view has the per-cycle topics instead.
pub const TELEMETRY: &str = "/telemetry";
/// The topics of every robot in the desk's fleet view (`balance-foxglove --zenoh`), each under
/// `/<robot>` ([`robot_topic`]) and again, for every robot with its name, under `/fleet`.
pub const ROBOT_TOPICS: [&str; 5] = [STATE, REFERENCE, COMMAND, MODE, TELEMETRY];
/// The combined topics' first level: `/fleet/state`... carry every robot's messages with a
/// `robot` field. Foxglove's message paths take a variable in a filter
/// (`/fleet/state{robot==$robot}.pitch_rad`) but never in a topic name, so a layout whose
/// panels follow a `robot` variable reads these. A robot of this name gets no topics of its
/// own (they would be these); it is on the combined ones like any other.
pub const FLEET: &str = "fleet";
/// The schema name of `/<robot>/telemetry` and `/fleet/telemetry`.
pub const STATUS_SCHEMA: &str = "balanced.Status";

/// `/<robot><topic>`: one of [`ROBOT_TOPICS`] for one robot (or for [`FLEET`]).
pub fn robot_topic(robot: &str, topic: &str) -> String {
    format!("/{robot}{topic}")
}

/// A message of a combined `/fleet/…` topic: the robot's name beside the message's own
/// fields, so `{robot==$robot}` picks one robot's messages and the fields keep their paths.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct OfRobot<T> {
    /// The robot (its daemon's `robot_name`, the key `balanced/<robot>/…` it came on).
    pub robot: String,
    #[serde(flatten)]
    pub message: T,
}

impl<T> OfRobot<T> {
    /// `message` of `robot`.
    pub fn new(robot: &str, message: T) -> OfRobot<T> {
        OfRobot {
            robot: robot.to_owned(),
            message,
        }
    }
}

json_topic!(OfRobot<StateMessage>, "balanced.fleet.State");
json_topic!(OfRobot<CommandMessage>, "balanced.fleet.Command");
json_topic!(OfRobot<ReferenceMessage>, "balanced.fleet.Reference");

/// The JSON schema of the status object (`balancectl status --json`, `/<robot>/telemetry`),
/// derived from the object [`status_report`](balance_client::status_report) builds, so a
/// field added there is in the schema with nothing to change here. A number may be `null`
/// (a float that is not finite has no JSON form).
#[cfg(feature = "zenoh")]
pub fn status_schema() -> foxglove::Schema {
    use balance_client::status_report;
    let mut sample = balance_client::Telemetry::default();
    // One verdict, so that the list's items have their shape in the schema.
    sample.verdicts[0].seq = 1;
    let mut schema = schema_of_value(&status_report::json(&status_report::rows("robot", &sample)));
    schema["title"] = STATUS_SCHEMA.into();
    foxglove::Schema::new(
        STATUS_SCHEMA,
        "jsonschema",
        serde_json::to_vec(&schema).expect("a schema serialises"),
    )
}

/// A JSON schema that `value`'s shape satisfies, and any value of the same shape.
#[cfg(feature = "zenoh")]
fn schema_of_value(value: &serde_json::Value) -> serde_json::Value {
    use serde_json::{json, Value};
    match value {
        Value::Object(fields) => json!({
            "type": "object",
            "properties": fields
                .iter()
                .map(|(k, v)| (k.clone(), schema_of_value(v)))
                .collect::<serde_json::Map<_, _>>(),
        }),
        Value::Array(items) => json!({
            "type": "array",
            "items": items.first().map_or_else(|| json!({}), schema_of_value),
        }),
        Value::String(_) => json!({ "type": "string" }),
        Value::Bool(_) => json!({ "type": "boolean" }),
        Value::Number(_) | Value::Null => json!({ "type": ["number", "null"] }),
    }
}

/// The status object's channel on `topic`: JSON, which Foxglove's WebSocket client takes
/// only with a schema.
#[cfg(feature = "zenoh")]
fn status_channel(context: &Arc<Context>, topic: &str) -> Arc<foxglove::RawChannel> {
    ChannelBuilder::new(topic)
        .context(context)
        .message_encoding("json")
        .schema(status_schema())
        .build_raw()
        .expect("a message encoding is given")
}

/// One robot's topics in the fleet view, `/<robot>/state`... ([`ROBOT_TOPICS`]), with the
/// local topics' schemas, so a panel made on a robot's own `/state` reads `/<robot>/state`.
#[cfg(feature = "zenoh")]
pub struct RobotTopics {
    state: Channel<StateMessage>,
    reference: Channel<ReferenceMessage>,
    command: Channel<CommandMessage>,
    mode: Channel<Log>,
    telemetry: Arc<foxglove::RawChannel>,
}

#[cfg(feature = "zenoh")]
impl RobotTopics {
    fn new(context: &Arc<Context>, robot: &str) -> RobotTopics {
        let channel = |topic: &str| ChannelBuilder::new(robot_topic(robot, topic)).context(context);
        RobotTopics {
            state: channel(STATE).build(),
            reference: channel(REFERENCE).build(),
            command: channel(COMMAND).build(),
            mode: channel(MODE).build(),
            telemetry: status_channel(context, &robot_topic(robot, TELEMETRY)),
        }
    }
}

/// The combined topics of the fleet view: `/fleet/state`... ([`FLEET`]).
#[cfg(feature = "zenoh")]
struct CombinedTopics {
    state: Channel<OfRobot<StateMessage>>,
    reference: Channel<OfRobot<ReferenceMessage>>,
    command: Channel<OfRobot<CommandMessage>>,
    mode: Channel<Log>,
    telemetry: Arc<foxglove::RawChannel>,
}

/// The desk's fleet view: the combined `/fleet/…` topics from the start, and each robot's own
/// topics from the first time anything of it is logged (they stay when its bridge goes, so a
/// layout keeps its last messages). Every `log_*` writes the message on both.
///
/// The caller gives each message's time on the desk's wall clock: a robot's stamps are its
/// own `CLOCK_MONOTONIC`, which no other computer can read, so `balance-foxglove --zenoh`
/// places them by the samples' arrival ([`crate::fleet_view::StampClock`]); the stamps stay
/// in the messages (`/state`'s `stamp_ns`, a transition's `at_ns`).
#[cfg(feature = "zenoh")]
pub struct FleetTopics {
    context: Arc<Context>,
    combined: CombinedTopics,
    robots: std::sync::Mutex<std::collections::BTreeMap<String, Arc<RobotTopics>>>,
}

#[cfg(feature = "zenoh")]
impl Default for FleetTopics {
    fn default() -> FleetTopics {
        FleetTopics::new()
    }
}

#[cfg(feature = "zenoh")]
impl FleetTopics {
    /// The combined topics in a new context of their own.
    pub fn new() -> FleetTopics {
        let context = Context::new();
        let channel =
            |topic: &str| ChannelBuilder::new(robot_topic(FLEET, topic)).context(&context);
        FleetTopics {
            combined: CombinedTopics {
                state: channel(STATE).build(),
                reference: channel(REFERENCE).build(),
                command: channel(COMMAND).build(),
                mode: channel(MODE).build(),
                telemetry: status_channel(&context, &robot_topic(FLEET, TELEMETRY)),
            },
            robots: Default::default(),
            context,
        }
    }

    /// The context recorders and servers attach to.
    pub fn context(&self) -> &Arc<Context> {
        &self.context
    }

    /// The combined topics, in the order of [`ROBOT_TOPICS`].
    pub fn combined_topics() -> [String; 5] {
        ROBOT_TOPICS.map(|t| robot_topic(FLEET, t))
    }

    /// `robot`'s own topics, made the first time; `None` for a robot named [`FLEET`].
    fn robot(&self, robot: &str) -> Option<Arc<RobotTopics>> {
        if robot == FLEET {
            return None;
        }
        let mut robots = self.robots.lock().unwrap_or_else(|e| e.into_inner());
        let topics = robots
            .entry(robot.to_owned())
            .or_insert_with(|| Arc::new(RobotTopics::new(&self.context, robot)));
        Some(Arc::clone(topics))
    }

    /// One cycle of `robot` at `unix_ns`: `/state`, `/reference` and `/command`.
    pub fn log_state(&self, robot: &str, m: &FleetStateMessage, unix_ns: u64) {
        if let Some(own) = self.robot(robot) {
            own.state.log_with_time(&m.state, unix_ns);
            own.reference.log_with_time(&m.reference, unix_ns);
            own.command.log_with_time(&m.command, unix_ns);
        }
        let c = &self.combined;
        c.state
            .log_with_time(&OfRobot::new(robot, m.state), unix_ns);
        c.reference
            .log_with_time(&OfRobot::new(robot, m.reference), unix_ns);
        c.command
            .log_with_time(&OfRobot::new(robot, m.command.clone()), unix_ns);
    }

    /// One transition of `robot` on `/mode` at `unix_ns`, the robot named as the log's writer
    /// (Foxglove's Log panel shows it beside each line).
    pub fn log_transition(&self, robot: &str, t: &TransitionMessage, unix_ns: u64) {
        self.log_mode(robot, &t.log(unix_ns, robot), unix_ns);
    }

    /// A line of the desk's own on `robot`'s `/mode` at `unix_ns` (its bridge came or went).
    pub fn log_note(
        &self,
        robot: &str,
        level: foxglove::messages::log::Level,
        text: &str,
        unix_ns: u64,
    ) {
        let log = Log {
            timestamp: Some(timestamp(unix_ns)),
            level: level as i32,
            message: text.to_owned(),
            name: robot.to_owned(),
            file: String::new(),
            line: 0,
        };
        self.log_mode(robot, &log, unix_ns);
    }

    fn log_mode(&self, robot: &str, log: &Log, unix_ns: u64) {
        if let Some(own) = self.robot(robot) {
            own.mode.log_with_time(log, unix_ns);
        }
        self.combined.mode.log_with_time(log, unix_ns);
    }

    /// `robot`'s status object (JSON text, with its `robot` field) on `/telemetry` at `unix_ns`.
    pub fn log_telemetry(&self, robot: &str, status_json: &[u8], unix_ns: u64) {
        let meta = foxglove::PartialMetadata::with_log_time(unix_ns);
        if let Some(own) = self.robot(robot) {
            own.telemetry.log_with_meta(status_json, meta);
        }
        self.combined.telemetry.log_with_meta(status_json, meta);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_timing_fields_are_the_stages_one_names() {
        let json = serde_json::to_value(TimingMessage::default()).unwrap();
        let stages: Vec<String> = json
            .as_object()
            .unwrap()
            .keys()
            .filter_map(|k| k.strip_suffix("_us").map(str::to_owned))
            .collect();
        let mut names: Vec<String> = Stage::NAMES.iter().map(|s| s.to_string()).collect();
        names.sort_unstable();
        assert_eq!(stages, names);
    }

    #[test]
    fn a_record_becomes_its_topics_with_units_and_gaps() {
        let r = CycleRecord {
            seq: 7,
            stamp_ns: 1_000,
            woke_ns: 3_000,
            computed_ns: 4_000,
            published_ns: 5_500,
            state: [1.0, 2.0, 0.1, 0.2, 0.3, 0.4],
            reference: [0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0],
            i_l_a: -0.5,
            i_r_a: 0.75,
            mode: Mode::Balancing.code(),
            flags: flags::SATURATED,
            sliding_s: 0.01,
            s3: f64::NAN,
            weight_norms: [f64::NAN; 3],
            f_hat: [1.0, 2.0, 3.0],
            f_nominal: [4.0, 5.0, 6.0],
            ..CycleRecord::default()
        };
        let m = CycleMessages::of(&r);
        assert_eq!(m.state.pitch_rad, 0.1);
        assert_eq!(m.state.yaw_rate_rad_s, 0.4);
        assert_eq!((m.command.i_left_a, m.command.i_right_a), (-0.5, 0.75));
        assert_eq!(m.command.mode, "Balancing");
        assert_eq!(m.command.fault, "None");
        assert!(m.command.saturated && !m.command.slew_limited);
        assert_eq!(m.reference.yaw_rad, Some(0.25));
        assert_eq!(m.controller.s3, None);
        assert_eq!(m.controller.weight_norm_x, None);
        assert_eq!(m.controller.f_nominal_yaw, Some(6.0));
        assert_eq!(m.timing.wake_us, Some(2.0));
        assert_eq!(m.timing.end_to_end_us, Some(4.5));
        assert_eq!(m.timing.periodic_lateness_us, None);
        assert!([m.state.seq, m.command.seq, m.timing.seq]
            .iter()
            .all(|s| *s == 7));
    }

    #[test]
    fn a_non_finite_state_round_trips_as_nan() {
        let r = CycleRecord {
            state: [f64::NAN, f64::INFINITY, 0.0, 0.0, 0.0, 0.0],
            flags: flags::REJECTED,
            ..CycleRecord::default()
        };
        let json = serde_json::to_string(&CycleMessages::of(&r).state).unwrap();
        let back: StateMessage = serde_json::from_str(&json).unwrap();
        assert!(back.x_m.is_nan() && back.x_dot_m_s.is_nan() && back.rejected);
    }

    #[test]
    fn a_stop_is_a_warning_and_an_arm_is_information() {
        use foxglove::messages::log::Level;
        let stop = TransitionTrace::new(
            3,
            0,
            Mode::SafeStop.code(),
            FaultCode::StaleSamples.code(),
            0,
            "Balancing -> SafeStop(StaleSamples)",
        );
        let log = mode_log(&stop, 1_500_000_000, "balanced");
        assert_eq!(log.level, Level::Warning as i32);
        assert_eq!(log.message, "#3 Balancing -> SafeStop(StaleSamples)");
        assert_eq!(log.timestamp, Some(Timestamp::new(1, 500_000_000)));
        let arm = TransitionTrace::new(4, 0, Mode::Balancing.code(), 0, 0, "Armed -> Balancing");
        assert_eq!(mode_log(&arm, 0, "balanced").level, Level::Info as i32);
    }

    #[test]
    fn the_wall_clock_keeps_intervals() {
        let c = WallClock::starting_at(1_000, 10_000);
        assert_eq!(c.unix_ns(1_000), 10_000);
        assert_eq!(c.unix_ns(2_500), 11_500);
        assert_eq!(WallClock::starting_at(u64::MAX, 0).unix_ns(0), 0);
    }
}

#[cfg(test)]
mod layout_tests {
    use super::*;
    use foxglove::Encode;

    /// The properties of a topic's JSON schema.
    fn fields(topic: &str) -> Vec<String> {
        let schema = match topic {
            STATE => StateMessage::get_schema(),
            COMMAND => CommandMessage::get_schema(),
            REFERENCE => ReferenceMessage::get_schema(),
            CONTROLLER => ControllerMessage::get_schema(),
            TIMING => TimingMessage::get_schema(),
            other => panic!("the layout plots {other}, which is not a per-cycle topic"),
        }
        .expect("every topic has a schema");
        let json: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        json["properties"]
            .as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect()
    }

    #[test]
    fn the_shipped_layout_plots_only_fields_the_topics_have() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/foxglove/balanced.json"
        );
        let layout: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let panels = layout["configById"].as_object().unwrap();
        let mut plotted = 0;
        for (id, panel) in panels {
            for path in panel["paths"].as_array().into_iter().flatten() {
                let value = path["value"].as_str().unwrap();
                let (topic, field) = value.split_once('.').unwrap();
                assert!(
                    fields(topic).iter().any(|f| f == field),
                    "{id} plots {value}: {topic} has no field {field}"
                );
                plotted += 1;
            }
        }
        assert!(
            plotted >= 12,
            "θ, x/x_d, ψ/ψ_d, currents, S/s3, stages: {plotted}"
        );
        assert_eq!(panels["RosOut!mode"]["topicToRender"], MODE);
        // Every panel the mosaic places exists.
        let mosaic = layout["layout"].to_string();
        for id in panels.keys() {
            assert!(mosaic.contains(&format!("\"{id}\"")), "{id} is not placed");
        }
    }

    /// The fleet layout's message paths: `(panel, path, whether the panel plots fields)`.
    #[cfg(feature = "zenoh")]
    fn fleet_layout_paths(layout: &serde_json::Value) -> Vec<(String, String, bool)> {
        let mut out = Vec::new();
        for (id, panel) in layout["configById"].as_object().unwrap() {
            for path in panel["paths"].as_array().into_iter().flatten() {
                out.push((id.clone(), path["value"].as_str().unwrap().to_owned(), true));
            }
            for key in ["topicPath", "topicToRender"] {
                if let Some(path) = panel[key].as_str() {
                    out.push((id.clone(), path.to_owned(), false));
                }
            }
        }
        out
    }

    /// Whether the dotted `fields` name a property of the JSON schema `schema`.
    #[cfg(feature = "zenoh")]
    fn schema_has(schema: &serde_json::Value, fields: &str) -> bool {
        fields
            .split('.')
            .try_fold(schema, |s, field| s["properties"].get(field))
            .is_some()
    }

    #[cfg(feature = "zenoh")]
    #[test]
    fn the_fleet_layout_reads_the_combined_topics_of_the_robot_variable() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/foxglove/balanced-fleet.json"
        );
        let layout: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        assert!(
            layout["globalVariables"]["robot"].is_string(),
            "the layout defines the robot variable"
        );
        let fleet = FleetTopics::new();
        let combined = FleetTopics::combined_topics();
        let filter = "{robot==$robot}";
        let mut fields = 0;
        for (id, path, plots) in fleet_layout_paths(&layout) {
            let end = path.find(['{', '.']).unwrap_or(path.len());
            let (topic, rest) = path.split_at(end);
            assert!(
                combined.iter().any(|t| t == topic),
                "{id} reads {path}: {topic} is none of {combined:?}"
            );
            let channel = fleet.context().get_channel_by_topic(topic).unwrap();
            let schema = channel.schema().unwrap();
            if topic == robot_topic(FLEET, MODE) {
                assert_eq!(schema.name, "foxglove.Log");
                assert_eq!(rest, "", "{id}: the Log panel shows every robot's lines");
                continue;
            }
            let rest = rest
                .strip_prefix(filter)
                .unwrap_or_else(|| panic!("{id} reads {path} without {filter}"));
            let json: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
            assert!(schema_has(&json, "robot"), "{topic} has no robot field");
            match rest.strip_prefix('.') {
                Some(field) => {
                    assert!(plots, "{id}: {path}");
                    assert!(
                        schema_has(&json, field),
                        "{id} reads {path}: {topic} ({}) has no {field}",
                        schema.name
                    );
                    fields += 1;
                }
                None => assert!(rest.is_empty() && !plots, "{id}: {path}"),
            }
        }
        assert!(fields >= 10, "θ, x, ψ, currents, latency, mode: {fields}");
        let mosaic = layout["layout"].to_string();
        for id in layout["configById"].as_object().unwrap().keys() {
            assert!(mosaic.contains(&format!("\"{id}\"")), "{id} is not placed");
        }
    }

    #[cfg(feature = "zenoh")]
    #[test]
    fn a_combined_message_is_the_robots_message_with_its_name() {
        let m = OfRobot::new("r1", CycleMessages::of(&CycleRecord::default()).state);
        let json = serde_json::to_value(&m).unwrap();
        assert_eq!(json["robot"], "r1");
        assert_eq!(json["pitch_rad"], 0.0);
        let back: OfRobot<StateMessage> = serde_json::from_value(json).unwrap();
        assert_eq!(back, m);
        let schema = OfRobot::<StateMessage>::get_schema().unwrap();
        let schema: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        for field in fields(STATE).iter().map(String::as_str).chain(["robot"]) {
            assert!(schema_has(&schema, field), "{field}: {schema}");
        }
        let status = status_schema();
        let status: serde_json::Value = serde_json::from_slice(&status.data).unwrap();
        for field in [
            "robot",
            "mode",
            "counters.deadline_misses",
            "latency_ns.end_to_end.p99",
            "state.pitch_rad",
        ] {
            assert!(schema_has(&status, field), "status has {field}: {status}");
        }
        assert_eq!(status["properties"]["verdicts"]["items"]["type"], "object");
    }
}
