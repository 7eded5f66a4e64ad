//! The daemon configuration, `config/balanced.toml`: parsed, then validated into types.
//!
//! Two layers, as in ripgrep's low- and high-level arguments: `Raw*` structs shaped like the
//! file (serde, `deny_unknown_fields`, every key optional so that validation, not serde, reports
//! what is missing), then [`DaemonConfig`] shaped like the program's needs (enums instead of
//! strings, resolved paths, nanoseconds and radians instead of the file's friendlier units).
//! Every error is a [`ConfigError`] that names the file, the dotted key, the value, and what is
//! allowed, e.g. `config/balanced.toml: rt.priority = 120 is out of range; allowed 1..=99
//! (line 14, column 12)`. The keys are documented once in the shipped `config/balanced.toml` and
//! once on the fields below.

use balance_control::reference::Trajectory;
pub use balance_control::ControllerKind;
use std::fmt;
use std::io;
use std::ops::{Range, RangeInclusive};
use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::de::{DeTable, DeValue};

use crate::rt::{RtSettings, DEFAULT_STACK_PREFAULT_BYTES};

// ---------------------------------------------------------------------------------------------
// Raw layer: the file's shape.

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    robot_name: Option<String>,
    robot_model: Option<String>,
    controller: Option<String>,
    gains: Option<String>,
    auto_arm: Option<bool>,
    #[serde(rename = "loop")]
    control_loop: Option<RawLoop>,
    rt: Option<RawRt>,
    limits: Option<RawLimits>,
    reference: Option<RawReference>,
    telemetry: Option<RawTelemetry>,
    ipc: Option<RawIpc>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLoop {
    rate_hz: Option<i64>,
    trigger: Option<String>,
    wait: Option<String>,
    deadline_budget_us: Option<i64>,
    stale_limit_periods: Option<i64>,
    event_timeout_ms: Option<i64>,
    hybrid_guard_us: Option<i64>,
    hybrid_window_us: Option<i64>,
    hybrid_adapt: Option<bool>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRt {
    cpu: Option<i64>,
    priority: Option<i64>,
    lock_memory: Option<bool>,
    hold_dma_latency: Option<bool>,
    required: Option<bool>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLimits {
    i_max_a: Option<f64>,
    slew_a_per_ms: Option<f64>,
    fall_angle_deg: Option<f64>,
    arm_angle_deg: Option<f64>,
    consecutive_rejections: Option<i64>,
    resume_within_ms: Option<i64>,
    x_min_m: Option<f64>,
    x_max_m: Option<f64>,
    speed_max_m_s: Option<f64>,
    yaw_rate_max_rad_s: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawReference {
    x: Option<RawTrajectory>,
    psi: Option<RawTrajectory>,
    theta_d_rad: Option<f64>,
}

/// All parameters of all kinds; validation keeps those of the chosen kind and rejects the rest.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTrajectory {
    kind: Option<String>,
    value: Option<f64>,
    initial: Option<f64>,
    #[serde(rename = "final")]
    final_value: Option<f64>,
    at_s: Option<f64>,
    rate_per_s: Option<f64>,
    start_s: Option<f64>,
    offset: Option<f64>,
    amplitude: Option<f64>,
    frequency_hz: Option<f64>,
    phase_rad: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTelemetry {
    rate_hz: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawIpc {
    root_path: Option<String>,
    prefix: Option<String>,
}

// ---------------------------------------------------------------------------------------------
// Validated layer: the program's shape.

/// The controller choices as the file and the command line spell them.
const CONTROLLER_CHOICES: [(&str, ControllerKind); 3] = [
    ("ahsmc", ControllerKind::Ahsmc),
    ("hsmc", ControllerKind::Hsmc),
    ("lqr", ControllerKind::Lqr),
];

/// What starts a control cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trigger {
    /// Every new state sample.
    OnState,
    /// A timer at `loop.rate_hz`; the cycle uses the newest sample.
    Periodic,
}

/// How the control thread waits for its trigger.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitStrategy {
    /// Sleep on an iceoryx2 event listener (about 30 µs wake-up on the reference machine).
    Event,
    /// Busy-poll (about 1 µs; burns a core; see [`crate::rt::rt_throttling_note`]).
    Spin,
    /// Sleep on the timer until a guard before the predicted arrival, spin for the sample,
    /// fall back to the event listener (see [`crate::hybrid`]).
    Hybrid,
}

/// `[loop]`: timing of the control loop.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopConfig {
    /// `loop.rate_hz`: control rate, Hz, 10..=20000, default 1000.
    pub rate_hz: u32,
    /// `loop.trigger`: `"on-state"` (default) or `"periodic"`.
    pub trigger: Trigger,
    /// `loop.wait`: `"event"` (default), `"spin"` or `"hybrid"`.
    pub wait: WaitStrategy,
    /// `loop.hybrid_guard_us`, `loop.hybrid_window_us`, `loop.hybrid_adapt`: the hybrid wait's
    /// minimum guard (0..=10000 µs, default 50), minimum spin window (1..=10000 µs, default
    /// 100) and whether both grow with the observed jitter (default true).
    pub hybrid: crate::hybrid::HybridSettings,
    /// `loop.deadline_budget_us` in ns: stamp-to-publish budget; the file's 1..=1_000_000 µs,
    /// default 500 µs.
    pub deadline_budget_ns: u64,
    /// `loop.stale_limit_periods`: a state older than this many periods is rejected, 1..=1000,
    /// default 3.
    pub stale_limit_periods: u32,
    /// `loop.event_timeout_ms` in ns: longest wait for a state before the cycle times out; the
    /// file's 1..=10000 ms, default 100 ms.
    pub event_timeout_ns: u64,
}

impl LoopConfig {
    /// The control period, ns (rounded to the nearest ns).
    pub fn period_ns(&self) -> u64 {
        (1_000_000_000 + u64::from(self.rate_hz) / 2) / u64::from(self.rate_hz)
    }

    /// Age beyond which a state is stale, ns.
    pub fn stale_limit_ns(&self) -> u64 {
        self.period_ns() * u64::from(self.stale_limit_periods)
    }
}

/// `[rt]`: real-time setup of the control thread (see [`crate::rt`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtConfig {
    /// `rt.cpu`: CPU to pin the control thread to, 0..=1023; `None` (absent, the default) leaves
    /// the affinity alone.
    pub cpu: Option<usize>,
    /// `rt.priority`: SCHED_FIFO priority, 1..=99, default 80.
    pub priority: u8,
    /// `rt.lock_memory`: `mlockall(MCL_CURRENT | MCL_FUTURE)`, default true.
    pub lock_memory: bool,
    /// `rt.hold_dma_latency`: hold `/dev/cpu_dma_latency` at 0 µs, default false.
    pub hold_dma_latency: bool,
    /// `rt.required`: a failed real-time step is fatal, default false.
    pub required: bool,
}

impl RtConfig {
    /// The settings for [`crate::rt::setup_realtime`], with the default stack pre-fault.
    pub fn settings(&self) -> RtSettings {
        RtSettings {
            cpu: self.cpu,
            priority: self.priority,
            lock_memory: self.lock_memory,
            hold_dma_latency: self.hold_dma_latency,
            required: self.required,
            stack_prefault_bytes: DEFAULT_STACK_PREFAULT_BYTES,
        }
    }
}

pub use crate::control_loop::SetpointEnvelope;

/// `[limits]`: safety limits.
#[derive(Debug, Clone, PartialEq)]
pub struct LimitsConfig {
    /// `limits.i_max_a`: largest wheel current commanded, A, 0 < v ≤ 100, default 20.
    pub i_max_a: f64,
    /// `limits.slew_a_per_ms`: largest change of a wheel current between two commands while
    /// balancing, A per ms of control period, 0 < v ≤ 1000, default 10. Cutting the current
    /// (the safe state) is never slew-limited.
    pub slew_a_per_ms: f64,
    /// `limits.consecutive_rejections`: this many rejected samples in a row while balancing
    /// stop the robot (SafeStop), 1..=1000, default 3.
    pub consecutive_rejections: u32,
    /// `limits.resume_within_ms` in ns: after a stale-sample stop while balancing, samples of
    /// the same driver session that come back within this silence resume balancing without a
    /// new arm; 0..=10000 ms, default 100 (0: always re-arm).
    pub resume_within_ns: u64,
    /// `limits.x_min_m`, `x_max_m`, `speed_max_m_s`, `yaw_rate_max_rad_s`: the envelope a
    /// setpoint must stay in (defaults −100 m, 100 m, 1 m/s, 2 rad/s).
    pub envelope: SetpointEnvelope,
    /// `limits.fall_angle_deg` in rad: tilt beyond which the robot has fallen; the file's
    /// 0 < v < 90 degrees, default 30°.
    pub fall_angle_rad: f64,
    /// `limits.arm_angle_deg` in rad: tilt below which the controller may arm; the file's
    /// 0 < v < fall_angle_deg degrees, default 5°.
    pub arm_angle_rad: f64,
}

/// `[reference]`: the default reference used until a setpoint arrives.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceConfig {
    /// `[reference.x]`: forward position, m; default hold 0.
    pub x: Trajectory,
    /// `[reference.psi]`: heading, rad; default hold 0.
    pub psi: Trajectory,
    /// `reference.theta_d_rad`: commanded pitch, rad, |v| < 0.5, default 0.
    pub theta_d_rad: f64,
}

/// `[telemetry]`.
#[derive(Debug, Clone, PartialEq)]
pub struct TelemetryConfig {
    /// `telemetry.rate_hz`: telemetry message rate, Hz, 0.1..=1000, default 10.
    pub rate_hz: f64,
}

impl TelemetryConfig {
    /// The telemetry period, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }
}

/// `[ipc]`: iceoryx2 instance separation.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcConfig {
    /// `ipc.root_path`: iceoryx2 root path, absolute; `None` (absent) uses iceoryx2's default.
    pub root_path: Option<PathBuf>,
    /// `ipc.prefix`: prefix of iceoryx2's file names, 1 to 32 characters of `[A-Za-z0-9_.-]`,
    /// default `"iox2_"`.
    pub prefix: String,
}

/// The validated daemon configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct DaemonConfig {
    /// The file this was loaded from.
    pub path: PathBuf,
    /// `robot_name`: the robot instance, part of every service name; 1 to 64 characters of
    /// `[A-Za-z0-9_-]`. Required.
    pub robot_name: String,
    /// `robot_model`: robot model TOML, resolved against the config file's directory. Required.
    pub robot_model: PathBuf,
    /// `controller`: `"ahsmc"`, `"hsmc"` or `"lqr"`. Required.
    pub controller: ControllerKind,
    /// `gains`: gains TOML of the controller, resolved like `robot_model`. Required.
    pub gains: PathBuf,
    /// `auto_arm`: arm by itself once upright, default false.
    pub auto_arm: bool,
    /// `[loop]`.
    pub control_loop: LoopConfig,
    /// `[rt]`.
    pub rt: RtConfig,
    /// `[limits]`.
    pub limits: LimitsConfig,
    /// `[reference]`.
    pub reference: ReferenceConfig,
    /// `[telemetry]`.
    pub telemetry: TelemetryConfig,
    /// `[ipc]`.
    pub ipc: IpcConfig,
    /// FNV-1a state after the config file's bytes.
    file_hash: u64,
    /// `flag=value` of every command-line override applied, in order.
    overrides: Vec<String>,
}

/// Command-line overrides of file keys, validated like the file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ConfigOverrides {
    /// `--robot-name`.
    pub robot_name: Option<String>,
    /// `--controller`.
    pub controller: Option<String>,
    /// `--gains`: taken as given, i.e. relative to the working directory, as a shell user expects.
    pub gains: Option<PathBuf>,
}

// ---------------------------------------------------------------------------------------------
// Errors.

/// What is wrong with a value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ConfigProblem {
    /// A number outside its range.
    OutOfRange,
    /// NaN or infinite.
    NotFinite,
    /// A value of the wrong TOML type; `detail` is toml's description.
    WrongType {
        /// e.g. `invalid type: string "high", expected i64`.
        detail: String,
    },
    /// A string that is none of the choices.
    NotAChoice,
    /// A key the table does not have.
    UnknownKey,
    /// A required key is absent.
    Missing,
    /// A string of the wrong form (characters, length, relative path).
    Malformed,
}

/// A configuration that cannot be used; the message names file, key, value and what is allowed.
#[derive(Debug)]
pub enum ConfigError {
    /// The file could not be read (missing, permissions).
    Read {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        source: io::Error,
    },
    /// The file is not TOML.
    Syntax {
        /// The file.
        file: PathBuf,
        /// 1-based line of the error.
        line: usize,
        /// 1-based column (characters) of the error.
        column: usize,
        /// toml's description.
        message: String,
    },
    /// A key's value is not allowed (boxed: errors travel through every `?` of validation).
    Invalid(Box<InvalidKey>),
}

/// The details of [`ConfigError::Invalid`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InvalidKey {
    /// The file, or `command line` for overrides.
    pub origin: String,
    /// Dotted key, e.g. `rt.priority` (or `--controller` for an override).
    pub key: String,
    /// The value as written (`None` when the key is missing).
    pub value: Option<String>,
    /// What is wrong.
    pub problem: ConfigProblem,
    /// What is allowed, e.g. `1..=99`.
    pub allowed: String,
    /// 1-based line and column in the file, when known.
    pub position: Option<(usize, usize)>,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::Read { file, source } => {
                write!(f, "{}: cannot read: {source}", file.display())
            }
            ConfigError::Syntax {
                file,
                line,
                column,
                message,
            } => write!(
                f,
                "{}: TOML syntax error at line {line}, column {column}: {message}",
                file.display()
            ),
            ConfigError::Invalid(invalid) => {
                let InvalidKey {
                    origin,
                    key,
                    value,
                    problem,
                    allowed,
                    position,
                } = &**invalid;
                write!(f, "{origin}: {key}")?;
                if let Some(value) = value {
                    write!(f, " = {value}")?;
                }
                let what = match problem {
                    ConfigProblem::OutOfRange => "is out of range".to_string(),
                    ConfigProblem::NotFinite => "is not finite".to_string(),
                    ConfigProblem::WrongType { detail } => format!("has the wrong type ({detail})"),
                    ConfigProblem::NotAChoice => "is not one of the choices".to_string(),
                    ConfigProblem::UnknownKey => "is not a known key".to_string(),
                    ConfigProblem::Missing => "is missing".to_string(),
                    ConfigProblem::Malformed => "is malformed".to_string(),
                };
                write!(f, " {what}; allowed {allowed}")?;
                if let Some((line, column)) = position {
                    write!(f, " (line {line}, column {column})")?;
                }
                Ok(())
            }
        }
    }
}

impl std::error::Error for ConfigError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            ConfigError::Read { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// What each key allows, in the words of the error messages. Trajectory parameters are looked
/// up with the axis replaced by `*`.
fn allowed(key: &str) -> String {
    let normalized = key
        .strip_prefix("reference.x.")
        .or_else(|| key.strip_prefix("reference.psi."))
        .map(|param| format!("reference.*.{param}"));
    let text = match normalized.as_deref().unwrap_or(key) {
        "robot_name" => "1 to 64 characters of [A-Za-z0-9_-]",
        "robot_model" => "a non-empty path to the robot model TOML",
        "controller" => "\"ahsmc\", \"hsmc\" or \"lqr\"",
        "gains" => "a non-empty path to the gains TOML",
        "auto_arm" | "rt.lock_memory" | "rt.hold_dma_latency" | "rt.required" => "true or false",
        "loop" | "rt" | "limits" | "reference" | "reference.x" | "reference.psi" | "telemetry"
        | "ipc" => "a table",
        "loop.rate_hz" => "10..=20000",
        "loop.trigger" => "\"on-state\" or \"periodic\"",
        "loop.wait" => "\"event\", \"spin\" or \"hybrid\"",
        "loop.hybrid_guard_us" => "0..=10000",
        "loop.hybrid_window_us" => "1..=10000",
        "loop.hybrid_adapt" => "true or false",
        "loop.deadline_budget_us" => "1..=1000000",
        "loop.stale_limit_periods" => "1..=1000",
        "loop.event_timeout_ms" => "1..=10000",
        "rt.cpu" => "0..=1023, or absent",
        "rt.priority" => "1..=99",
        "limits.i_max_a" => "0 < v <= 100",
        "limits.slew_a_per_ms" => "0 < v <= 1000",
        "limits.consecutive_rejections" => "1..=1000",
        "limits.resume_within_ms" => "0..=10000",
        "limits.x_min_m" => "a finite number",
        "limits.x_max_m" => "a finite number > limits.x_min_m",
        "limits.speed_max_m_s" => "0 < v <= 10",
        "limits.yaw_rate_max_rad_s" => "0 < v <= 20",
        "limits.fall_angle_deg" => "0 < v < 90",
        "limits.arm_angle_deg" => "0 < v < limits.fall_angle_deg",
        "reference.theta_d_rad" => "-0.5 < v < 0.5",
        "reference.*.kind" => "\"hold\", \"step\", \"ramp\" or \"sine\"",
        "reference.*.at_s" | "reference.*.start_s" => "a finite number >= 0",
        "reference.*.frequency_hz" => "0..=loop.rate_hz/2",
        "reference.*.value"
        | "reference.*.initial"
        | "reference.*.final"
        | "reference.*.rate_per_s"
        | "reference.*.offset"
        | "reference.*.amplitude"
        | "reference.*.phase_rad" => "a finite number",
        "telemetry.rate_hz" => "0.1..=1000",
        "ipc.root_path" => "an absolute path, or absent",
        "ipc.prefix" => "1 to 32 characters of [A-Za-z0-9_.-]",
        _ => "no such key",
    };
    text.to_string()
}

/// Builds validation errors for one origin (a file or the command line).
struct Check<'a> {
    origin: &'a str,
}

impl Check<'_> {
    fn error(
        &self,
        key: &str,
        value: Option<String>,
        problem: ConfigProblem,
        allowed: String,
    ) -> ConfigError {
        ConfigError::Invalid(Box::new(InvalidKey {
            origin: self.origin.to_string(),
            key: key.to_string(),
            value,
            problem,
            allowed,
            position: None,
        }))
    }

    fn missing(&self, key: &str) -> ConfigError {
        self.error(key, None, ConfigProblem::Missing, allowed(key))
    }

    fn int(
        &self,
        key: &str,
        value: Option<i64>,
        default: i64,
        range: RangeInclusive<i64>,
    ) -> Result<i64, ConfigError> {
        let v = value.unwrap_or(default);
        if range.contains(&v) {
            Ok(v)
        } else {
            Err(self.error(
                key,
                Some(v.to_string()),
                ConfigProblem::OutOfRange,
                allowed(key),
            ))
        }
    }

    fn float(
        &self,
        key: &str,
        value: Option<f64>,
        default: Option<f64>,
        in_range: impl Fn(f64) -> bool,
        allowed_text: String,
    ) -> Result<f64, ConfigError> {
        let v = value.or(default).ok_or_else(|| self.missing(key))?;
        if !v.is_finite() {
            return Err(self.error(
                key,
                Some(v.to_string()),
                ConfigProblem::NotFinite,
                allowed_text,
            ));
        }
        if !in_range(v) {
            return Err(self.error(
                key,
                Some(v.to_string()),
                ConfigProblem::OutOfRange,
                allowed_text,
            ));
        }
        Ok(v)
    }

    fn choice<T: Copy>(
        &self,
        key: &str,
        value: Option<&str>,
        default: Option<T>,
        choices: &[(&str, T)],
    ) -> Result<T, ConfigError> {
        let Some(v) = value else {
            return default.ok_or_else(|| self.missing(key));
        };
        choices
            .iter()
            .find(|(name, _)| *name == v)
            .map(|&(_, t)| t)
            .ok_or_else(|| {
                self.error(
                    key,
                    Some(format!("{v:?}")),
                    ConfigProblem::NotAChoice,
                    allowed(key),
                )
            })
    }

    fn name(
        &self,
        key: &str,
        value: &str,
        max_len: usize,
        extra: &[char],
    ) -> Result<(), ConfigError> {
        let ok = !value.is_empty()
            && value.chars().count() <= max_len
            && value
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || extra.contains(&c));
        if ok {
            Ok(())
        } else {
            Err(self.error(
                key,
                Some(format!("{value:?}")),
                ConfigProblem::Malformed,
                allowed(key),
            ))
        }
    }

    fn robot_name(&self, key: &str, value: Option<&str>) -> Result<String, ConfigError> {
        let v = value.ok_or_else(|| self.missing(key))?;
        self.name(key, v, 64, &[])?;
        Ok(v.to_string())
    }

    fn path(&self, key: &str, value: Option<&str>, base: &Path) -> Result<PathBuf, ConfigError> {
        let v = value.ok_or_else(|| self.missing(key))?;
        if v.is_empty() || v.contains('\0') {
            return Err(self.error(
                key,
                Some(format!("{v:?}")),
                ConfigProblem::Malformed,
                allowed(key),
            ));
        }
        Ok(base.join(v))
    }
}

fn validate(raw: RawConfig, path: &Path) -> Result<DaemonConfig, ConfigError> {
    let origin = path.display().to_string();
    let check = Check { origin: &origin };
    let base = config_dir(path);

    let robot_name = check.robot_name("robot_name", raw.robot_name.as_deref())?;
    let robot_model = check.path("robot_model", raw.robot_model.as_deref(), &base)?;
    let controller = check.choice(
        "controller",
        raw.controller.as_deref(),
        None,
        &CONTROLLER_CHOICES,
    )?;
    let gains = check.path("gains", raw.gains.as_deref(), &base)?;

    let l = raw.control_loop.unwrap_or_default();
    let rate_hz = check.int("loop.rate_hz", l.rate_hz, 1000, 10..=20_000)? as u32;
    let control_loop = LoopConfig {
        rate_hz,
        trigger: check.choice(
            "loop.trigger",
            l.trigger.as_deref(),
            Some(Trigger::OnState),
            &[
                ("on-state", Trigger::OnState),
                ("periodic", Trigger::Periodic),
            ],
        )?,
        wait: check.choice(
            "loop.wait",
            l.wait.as_deref(),
            Some(WaitStrategy::Event),
            &[
                ("event", WaitStrategy::Event),
                ("spin", WaitStrategy::Spin),
                ("hybrid", WaitStrategy::Hybrid),
            ],
        )?,
        hybrid: crate::hybrid::HybridSettings {
            min_guard_ns: check.int("loop.hybrid_guard_us", l.hybrid_guard_us, 50, 0..=10_000)?
                as u64
                * 1000,
            min_window_ns: check.int(
                "loop.hybrid_window_us",
                l.hybrid_window_us,
                100,
                1..=10_000,
            )? as u64
                * 1000,
            adapt: l.hybrid_adapt.unwrap_or(true),
        },
        deadline_budget_ns: check.int(
            "loop.deadline_budget_us",
            l.deadline_budget_us,
            500,
            1..=1_000_000,
        )? as u64
            * 1000,
        stale_limit_periods: check.int(
            "loop.stale_limit_periods",
            l.stale_limit_periods,
            3,
            1..=1000,
        )? as u32,
        event_timeout_ns: check.int("loop.event_timeout_ms", l.event_timeout_ms, 100, 1..=10_000)?
            as u64
            * 1_000_000,
    };

    let r = raw.rt.unwrap_or_default();
    let cpu = match r.cpu {
        None => None,
        Some(cpu) => Some(check.int("rt.cpu", Some(cpu), 0, 0..=1023)? as usize),
    };
    let rt = RtConfig {
        cpu,
        priority: check.int("rt.priority", r.priority, 80, 1..=99)? as u8,
        lock_memory: r.lock_memory.unwrap_or(true),
        hold_dma_latency: r.hold_dma_latency.unwrap_or(false),
        required: r.required.unwrap_or(false),
    };

    let lim = raw.limits.unwrap_or_default();
    let i_max_a = check.float(
        "limits.i_max_a",
        lim.i_max_a,
        Some(20.0),
        |v| v > 0.0 && v <= 100.0,
        allowed("limits.i_max_a"),
    )?;
    let fall_deg = check.float(
        "limits.fall_angle_deg",
        lim.fall_angle_deg,
        Some(30.0),
        |v| v > 0.0 && v < 90.0,
        allowed("limits.fall_angle_deg"),
    )?;
    let arm_deg = check.float(
        "limits.arm_angle_deg",
        lim.arm_angle_deg,
        Some(5.0),
        |v| v > 0.0 && v < fall_deg,
        format!("0 < v < limits.fall_angle_deg ({fall_deg})"),
    )?;
    let slew_a_per_ms = check.float(
        "limits.slew_a_per_ms",
        lim.slew_a_per_ms,
        Some(10.0),
        |v| v > 0.0 && v <= 1000.0,
        allowed("limits.slew_a_per_ms"),
    )?;
    let consecutive_rejections = check.int(
        "limits.consecutive_rejections",
        lim.consecutive_rejections,
        3,
        1..=1000,
    )? as u32;
    let resume_within_ns = check.int(
        "limits.resume_within_ms",
        lim.resume_within_ms,
        100,
        0..=10_000,
    )? as u64
        * 1_000_000;
    let x_min_m = check.float(
        "limits.x_min_m",
        lim.x_min_m,
        Some(-100.0),
        |v| v.is_finite(),
        allowed("limits.x_min_m"),
    )?;
    let x_max_m = check.float(
        "limits.x_max_m",
        lim.x_max_m,
        Some(100.0),
        |v| v > x_min_m,
        format!("a finite number > limits.x_min_m ({x_min_m})"),
    )?;
    let speed_max_m_s = check.float(
        "limits.speed_max_m_s",
        lim.speed_max_m_s,
        Some(1.0),
        |v| v > 0.0 && v <= 10.0,
        allowed("limits.speed_max_m_s"),
    )?;
    let yaw_rate_max_rad_s = check.float(
        "limits.yaw_rate_max_rad_s",
        lim.yaw_rate_max_rad_s,
        Some(2.0),
        |v| v > 0.0 && v <= 20.0,
        allowed("limits.yaw_rate_max_rad_s"),
    )?;
    let limits = LimitsConfig {
        i_max_a,
        slew_a_per_ms,
        fall_angle_rad: fall_deg.to_radians(),
        arm_angle_rad: arm_deg.to_radians(),
        consecutive_rejections,
        resume_within_ns,
        envelope: SetpointEnvelope {
            x_min_m,
            x_max_m,
            speed_max_m_s,
            yaw_rate_max_rad_s,
            theta_d_max_rad: 0.5,
        },
    };

    let re = raw.reference.unwrap_or_default();
    let reference = ReferenceConfig {
        x: trajectory(&check, "x", re.x, rate_hz)?,
        psi: trajectory(&check, "psi", re.psi, rate_hz)?,
        theta_d_rad: check.float(
            "reference.theta_d_rad",
            re.theta_d_rad,
            Some(0.0),
            |v| v.abs() < 0.5,
            allowed("reference.theta_d_rad"),
        )?,
    };

    let t = raw.telemetry.unwrap_or_default();
    let telemetry = TelemetryConfig {
        rate_hz: check.float(
            "telemetry.rate_hz",
            t.rate_hz,
            Some(10.0),
            |v| (0.1..=1000.0).contains(&v),
            allowed("telemetry.rate_hz"),
        )?,
    };

    let i = raw.ipc.unwrap_or_default();
    let root_path = match i.root_path {
        None => None,
        Some(p) => {
            if !Path::new(&p).is_absolute() || p.contains('\0') {
                return Err(check.error(
                    "ipc.root_path",
                    Some(format!("{p:?}")),
                    ConfigProblem::Malformed,
                    allowed("ipc.root_path"),
                ));
            }
            Some(PathBuf::from(p))
        }
    };
    let prefix = i.prefix.unwrap_or_else(|| "iox2_".to_string());
    check.name("ipc.prefix", &prefix, 32, &['.'])?;

    Ok(DaemonConfig {
        path: path.to_path_buf(),
        robot_name,
        robot_model,
        controller,
        gains,
        auto_arm: raw.auto_arm.unwrap_or(false),
        control_loop,
        rt,
        limits,
        reference,
        telemetry,
        ipc: IpcConfig { root_path, prefix },
        file_hash: FNV_OFFSET,
        overrides: Vec::new(),
    })
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Kind {
    Hold,
    Step,
    Ramp,
    Sine,
}

fn trajectory(
    check: &Check<'_>,
    axis: &str,
    raw: Option<RawTrajectory>,
    rate_hz: u32,
) -> Result<Trajectory, ConfigError> {
    let Some(raw) = raw else {
        return Ok(Trajectory::Hold { value: 0.0 });
    };
    let key = |param: &str| format!("reference.{axis}.{param}");
    let kind = check.choice(
        &key("kind"),
        raw.kind.as_deref(),
        None,
        &[
            ("hold", Kind::Hold),
            ("step", Kind::Step),
            ("ramp", Kind::Ramp),
            ("sine", Kind::Sine),
        ],
    )?;
    let (kind_name, wanted): (&str, &[&str]) = match kind {
        Kind::Hold => ("hold", &["value"]),
        Kind::Step => ("step", &["initial", "final", "at_s"]),
        Kind::Ramp => ("ramp", &["initial", "rate_per_s", "start_s"]),
        Kind::Sine => (
            "sine",
            &["offset", "amplitude", "frequency_hz", "phase_rad"],
        ),
    };
    let params = [
        ("value", raw.value),
        ("initial", raw.initial),
        ("final", raw.final_value),
        ("at_s", raw.at_s),
        ("rate_per_s", raw.rate_per_s),
        ("start_s", raw.start_s),
        ("offset", raw.offset),
        ("amplitude", raw.amplitude),
        ("frequency_hz", raw.frequency_hz),
        ("phase_rad", raw.phase_rad),
    ];
    for (name, value) in params {
        if let Some(v) = value {
            if !wanted.contains(&name) {
                return Err(check.error(
                    &key(name),
                    Some(v.to_string()),
                    ConfigProblem::UnknownKey,
                    format!("for kind \"{kind_name}\": {}", wanted.join(", ")),
                ));
            }
        }
    }
    let param = |name: &str| {
        params
            .iter()
            .find(|(n, _)| *n == name)
            .and_then(|(_, v)| *v)
    };
    let any =
        |name: &str| check.float(&key(name), param(name), None, |_| true, allowed(&key(name)));
    let time = |name: &str| {
        check.float(
            &key(name),
            param(name),
            None,
            |v| v >= 0.0,
            allowed(&key(name)),
        )
    };
    Ok(match kind {
        Kind::Hold => Trajectory::Hold {
            value: any("value")?,
        },
        Kind::Step => Trajectory::Step {
            initial: any("initial")?,
            final_value: any("final")?,
            at_s: time("at_s")?,
        },
        Kind::Ramp => Trajectory::Ramp {
            initial: any("initial")?,
            rate_per_s: any("rate_per_s")?,
            start_s: time("start_s")?,
        },
        Kind::Sine => {
            let nyquist = f64::from(rate_hz) / 2.0;
            Trajectory::Sine {
                offset: any("offset")?,
                amplitude: any("amplitude")?,
                frequency_hz: check.float(
                    &key("frequency_hz"),
                    param("frequency_hz"),
                    None,
                    |v| (0.0..=nyquist).contains(&v),
                    format!("0..={nyquist} (half of loop.rate_hz = {rate_hz})"),
                )?,
                phase_rad: any("phase_rad")?,
            }
        }
    })
}

fn config_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

// ---------------------------------------------------------------------------------------------
// Locating keys and errors in the document, for line numbers and for serde's errors, which
// carry a byte span but no key path.

/// 1-based line and column (in characters) of byte offset `at`.
fn line_column(text: &str, at: usize) -> (usize, usize) {
    let at = at.min(text.len());
    let at = (0..=at)
        .rev()
        .find(|&i| text.is_char_boundary(i))
        .unwrap_or(0);
    let before = &text[..at];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    (line, text[line_start..at].chars().count() + 1)
}

/// The dotted path of the deepest key whose key or value span contains byte `at`, and the span
/// of its value.
fn key_at(table: &DeTable<'_>, at: usize, path: &mut Vec<String>) -> Option<Range<usize>> {
    for (key, value) in table.iter() {
        path.push(key.get_ref().to_string());
        if let DeValue::Table(inner) = value.get_ref() {
            if let Some(span) = key_at(inner, at, path) {
                return Some(span);
            }
        }
        if key.span().contains(&at) || value.span().contains(&at) {
            return Some(value.span());
        }
        path.pop();
    }
    None
}

/// The span of `dotted`'s key in the document.
fn key_span(table: &DeTable<'_>, dotted: &str) -> Option<Range<usize>> {
    let mut table = table;
    let mut parts = dotted.split('.').peekable();
    while let Some(part) = parts.next() {
        let (key, value) = table.iter().find(|(k, _)| k.get_ref() == part)?;
        if parts.peek().is_none() {
            return Some(key.span());
        }
        match value.get_ref() {
            DeValue::Table(inner) => table = inner,
            _ => return None,
        }
    }
    None
}

/// Turns a serde error from the raw layer into a [`ConfigError`] that names the key.
fn schema_error(origin: &str, text: &str, doc: &DeTable<'_>, e: &toml::de::Error) -> ConfigError {
    let message = e.message().trim().to_string();
    let span = e.span();
    let mut path = Vec::new();
    let value_span = span.as_ref().and_then(|s| key_at(doc, s.start, &mut path));
    let key = if path.is_empty() {
        "(top level)".to_string()
    } else {
        path.join(".")
    };
    let value = value_span.and_then(|r| text.get(r)).map(|v| {
        let v = v.trim();
        if v.chars().count() > 60 {
            format!("{}...", v.chars().take(60).collect::<String>())
        } else {
            v.to_string()
        }
    });
    let (problem, allowed_text) = if message.starts_with("unknown field") {
        let expected = message
            .split_once("expected ")
            .map_or_else(|| "no other keys".to_string(), |(_, rest)| rest.to_string());
        (ConfigProblem::UnknownKey, expected)
    } else {
        (
            ConfigProblem::WrongType {
                detail: message.clone(),
            },
            allowed(&key),
        )
    };
    ConfigError::Invalid(Box::new(InvalidKey {
        origin: origin.to_string(),
        key,
        value,
        problem,
        allowed: allowed_text,
        position: span.map(|s| line_column(text, s.start)),
    }))
}

// ---------------------------------------------------------------------------------------------
// Hashing: FNV-1a, 64 bit. Not cryptographic; it identifies which configuration a run used.

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

fn fnv1a(mut hash: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        hash ^= u64::from(b);
        hash = hash.wrapping_mul(FNV_PRIME);
    }
    hash
}

/// Hashes the length first so that moving bytes from one part to the next changes the hash.
fn fnv1a_part(hash: u64, bytes: &[u8]) -> u64 {
    fnv1a(fnv1a(hash, &(bytes.len() as u64).to_le_bytes()), bytes)
}

impl DaemonConfig {
    /// Reads and validates the config file at `path`.
    pub fn load(path: &Path) -> Result<DaemonConfig, ConfigError> {
        let bytes = std::fs::read(path).map_err(|source| ConfigError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        let text = std::str::from_utf8(&bytes).map_err(|e| {
            let (line, column) = line_column(
                // The valid prefix is text; the error sits right after it.
                std::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or(""),
                e.valid_up_to(),
            );
            ConfigError::Syntax {
                file: path.to_path_buf(),
                line,
                column,
                message: "the file is not UTF-8".to_string(),
            }
        })?;
        DaemonConfig::parse(text, path)
    }

    /// Validates `text` as if it had been read from `path` (which names the file in errors and
    /// anchors relative paths).
    pub fn parse(text: &str, path: &Path) -> Result<DaemonConfig, ConfigError> {
        let origin = path.display().to_string();
        let doc = DeTable::parse(text).map_err(|e| {
            let (line, column) = line_column(text, e.span().map_or(0, |s| s.start));
            ConfigError::Syntax {
                file: path.to_path_buf(),
                line,
                column,
                message: e.message().trim().to_string(),
            }
        })?;
        let raw: RawConfig =
            toml::from_str(text).map_err(|e| schema_error(&origin, text, doc.get_ref(), &e))?;
        let mut config = validate(raw, path).map_err(|mut e| {
            if let ConfigError::Invalid(invalid) = &mut e {
                let InvalidKey { key, position, .. } = &mut **invalid;
                // A missing key has no position; point at the nearest table that exists.
                let mut dotted = key.as_str();
                *position = loop {
                    if let Some(span) = key_span(doc.get_ref(), dotted) {
                        break Some(line_column(text, span.start));
                    }
                    match dotted.rsplit_once('.') {
                        Some((parent, _)) => dotted = parent,
                        None => break None,
                    }
                };
            }
            e
        })?;
        config.file_hash = fnv1a_part(FNV_OFFSET, text.as_bytes());
        Ok(config)
    }

    /// Applies command-line overrides, validated like the file's keys. Errors name the flag.
    pub fn with_overrides(
        mut self,
        overrides: &ConfigOverrides,
    ) -> Result<DaemonConfig, ConfigError> {
        let check = Check {
            origin: "command line",
        };
        if let Some(name) = &overrides.robot_name {
            let name = check
                .robot_name("--robot-name", Some(name))
                .map_err(|e| retarget(e, "robot_name"))?;
            self.overrides.push(format!("robot_name={name}"));
            self.robot_name = name;
        }
        if let Some(controller) = &overrides.controller {
            self.controller = check
                .choice("--controller", Some(controller), None, &CONTROLLER_CHOICES)
                .map_err(|e| retarget(e, "controller"))?;
            self.overrides.push(format!("controller={controller}"));
        }
        if let Some(gains) = &overrides.gains {
            if gains.as_os_str().is_empty() {
                return Err(retarget(
                    check.error(
                        "--gains",
                        Some("\"\"".to_string()),
                        ConfigProblem::Malformed,
                        String::new(),
                    ),
                    "gains",
                ));
            }
            self.overrides.push(format!("gains={}", gains.display()));
            self.gains = gains.clone();
        }
        Ok(self)
    }

    /// A stable 64-bit FNV-1a hash of what this run is configured by: the config file's bytes,
    /// the robot model file's bytes, the gains file's bytes, and any command-line overrides.
    /// Reads the robot and gains files now, so a missing one is an error here.
    pub fn config_hash(&self) -> Result<u64, ConfigError> {
        let mut hash = self.file_hash;
        for file in [&self.robot_model, &self.gains] {
            let bytes = std::fs::read(file).map_err(|source| ConfigError::Read {
                file: file.clone(),
                source,
            })?;
            hash = fnv1a_part(hash, &bytes);
        }
        for o in &self.overrides {
            hash = fnv1a_part(hash, o.as_bytes());
        }
        Ok(hash)
    }

    /// The directory relative paths in the file are resolved against.
    pub fn config_dir(&self) -> PathBuf {
        config_dir(&self.path)
    }
}

/// Override errors use the flag as the key but the file key's allowed text.
fn retarget(mut e: ConfigError, file_key: &str) -> ConfigError {
    if let ConfigError::Invalid(invalid) = &mut e {
        invalid.allowed = allowed(file_key);
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const MINIMAL: &str = r#"
robot_name = "bot"
robot_model = "robot.toml"
controller = "lqr"
gains = "gains/default.toml"
"#;

    fn shipped_path() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/balanced.toml")
    }

    fn parse(text: &str) -> Result<DaemonConfig, ConfigError> {
        DaemonConfig::parse(text, Path::new("config/balanced.toml"))
    }

    #[test]
    fn the_shipped_file_loads_with_the_documented_values() {
        let path = shipped_path();
        let c = DaemonConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(c.robot_name, "sim");
        assert_eq!(c.controller, ControllerKind::Ahsmc);
        assert_eq!(c.robot_model, path.parent().unwrap().join("robot.toml"));
        assert_eq!(c.gains, path.parent().unwrap().join("gains/default.toml"));
        assert_eq!(c.control_loop.rate_hz, 1000);
        assert_eq!(c.control_loop.period_ns(), 1_000_000);
        assert_eq!(c.control_loop.trigger, Trigger::OnState);
        assert_eq!(c.control_loop.wait, WaitStrategy::Event);
        assert_eq!(c.control_loop.deadline_budget_ns, 500_000);
        assert_eq!(c.control_loop.stale_limit_ns(), 3_000_000);
        assert_eq!(c.control_loop.event_timeout_ns, 100_000_000);
        assert_eq!(c.rt.priority, 80);
        assert_eq!(c.rt.cpu, None);
        assert!(c.auto_arm);
        assert_eq!(
            c.reference.x,
            Trajectory::Step {
                initial: 0.0,
                final_value: 1.0,
                at_s: 0.0
            }
        );
        assert_eq!(
            c.reference.psi,
            Trajectory::Sine {
                offset: 0.0,
                amplitude: 0.1,
                frequency_hz: 1.0,
                phase_rad: 0.0
            }
        );
        assert_eq!(c.reference.theta_d_rad, 0.0);
        assert!((c.limits.fall_angle_rad - 30f64.to_radians()).abs() < 1e-15);
        assert_eq!(c.telemetry.period_ns(), 100_000_000);
        assert_eq!(c.ipc.prefix, "iox2_");
        // The robot and gains files belong to someone else; hash them when they exist.
        if c.robot_model.exists() && c.gains.exists() {
            let h = c.config_hash().unwrap();
            assert_eq!(h, c.config_hash().unwrap());
        }
    }

    #[test]
    fn defaults_fill_everything_optional() {
        let c = parse(MINIMAL).unwrap();
        assert_eq!(c.control_loop.rate_hz, 1000);
        assert_eq!(c.control_loop.stale_limit_periods, 3);
        assert_eq!(c.rt.settings(), RtSettings::default());
        assert_eq!(c.limits.i_max_a, 20.0);
        assert!((c.limits.arm_angle_rad - 5f64.to_radians()).abs() < 1e-15);
        assert_eq!(c.reference.x, Trajectory::Hold { value: 0.0 });
        assert!(!c.auto_arm);
        assert_eq!(c.telemetry.rate_hz, 10.0);
        assert_eq!(c.ipc.root_path, None);
        assert_eq!(c.robot_model, Path::new("config/robot.toml"));
    }

    /// `(what, file text, substrings the error must contain)`.
    fn bad_files() -> Vec<(&'static str, String, Vec<&'static str>)> {
        let with = |extra: &str| format!("{MINIMAL}{extra}");
        vec![
            (
                "unknown key",
                with("[rt]\npriorty = 80\n"),
                vec![
                    "rt.priorty",
                    "= 80",
                    "not a known key",
                    "`priority`",
                    "line 7",
                ],
            ),
            (
                "unknown top-level key",
                with("robot = 1\n"),
                vec!["robot = 1", "not a known key", "`robot_name`"],
            ),
            (
                "wrong type",
                with("[rt]\npriority = \"high\"\n"),
                vec!["rt.priority", "\"high\"", "wrong type", "1..=99"],
            ),
            (
                "wrong type, bool",
                with("auto_arm = 1\n"),
                vec!["auto_arm = 1", "wrong type", "true or false"],
            ),
            (
                "priority out of range",
                with("[rt]\npriority = 120\n"),
                vec!["config/balanced.toml: rt.priority = 120 is out of range; allowed 1..=99"],
            ),
            (
                "rate out of range",
                with("[loop]\nrate_hz = 5\n"),
                vec!["loop.rate_hz = 5", "out of range", "10..=20000"],
            ),
            (
                "budget out of range",
                with("[loop]\ndeadline_budget_us = 0\n"),
                vec!["loop.deadline_budget_us = 0", "1..=1000000"],
            ),
            (
                "negative cpu",
                with("[rt]\ncpu = -1\n"),
                vec!["rt.cpu = -1", "0..=1023"],
            ),
            (
                "current limit out of range",
                with("[limits]\ni_max_a = 150.0\n"),
                vec!["limits.i_max_a = 150", "0 < v <= 100"],
            ),
            (
                "arm angle above fall angle",
                with("[limits]\nfall_angle_deg = 20.0\narm_angle_deg = 25.0\n"),
                vec!["limits.arm_angle_deg = 25", "limits.fall_angle_deg (20)"],
            ),
            (
                "telemetry rate out of range",
                with("[telemetry]\nrate_hz = 0.01\n"),
                vec!["telemetry.rate_hz = 0.01", "0.1..=1000"],
            ),
            (
                "theta_d out of range",
                with("[reference]\ntheta_d_rad = 0.7\n"),
                vec!["reference.theta_d_rad = 0.7", "-0.5 < v < 0.5"],
            ),
            (
                "non-finite",
                with("[limits]\ni_max_a = nan\n"),
                vec!["limits.i_max_a = NaN", "not finite", "0 < v <= 100"],
            ),
            (
                "non-finite trajectory parameter",
                with("[reference.x]\nkind = \"hold\"\nvalue = inf\n"),
                vec!["reference.x.value = inf", "not finite", "a finite number"],
            ),
            (
                "sine above Nyquist",
                with(
                    "[reference.psi]\nkind = \"sine\"\noffset = 0.0\namplitude = 1.0\n\
                     frequency_hz = 600.0\nphase_rad = 0.0\n",
                ),
                vec!["reference.psi.frequency_hz = 600", "0..=500"],
            ),
            (
                "parameter of another kind",
                with("[reference.x]\nkind = \"hold\"\nvalue = 1.0\namplitude = 2.0\n"),
                vec![
                    "reference.x.amplitude = 2",
                    "not a known key",
                    "for kind \"hold\": value",
                ],
            ),
            (
                "missing trajectory parameter",
                with("[reference.x]\nkind = \"step\"\ninitial = 0.0\nfinal = 1.0\n"),
                vec![
                    "reference.x.at_s is missing",
                    "a finite number >= 0",
                    "line 6",
                ],
            ),
            (
                "bad enum string",
                MINIMAL.replace("\"lqr\"", "\"pid\""),
                vec![
                    "controller = \"pid\"",
                    "not one of the choices",
                    "\"ahsmc\", \"hsmc\" or \"lqr\"",
                ],
            ),
            (
                "bad trigger",
                with("[loop]\ntrigger = \"sometimes\"\n"),
                vec![
                    "loop.trigger = \"sometimes\"",
                    "\"on-state\" or \"periodic\"",
                ],
            ),
            (
                "bad trajectory kind",
                with("[reference.x]\nkind = \"square\"\n"),
                vec![
                    "reference.x.kind = \"square\"",
                    "\"hold\", \"step\", \"ramp\" or \"sine\"",
                ],
            ),
            (
                "bad robot name",
                MINIMAL.replace("\"bot\"", "\"my robot!\""),
                vec![
                    "robot_name = \"my robot!\"",
                    "1 to 64 characters of [A-Za-z0-9_-]",
                    "line 2",
                ],
            ),
            (
                "too long robot name",
                MINIMAL.replace("\"bot\"", &format!("\"{}\"", "a".repeat(65))),
                vec!["robot_name", "1 to 64 characters"],
            ),
            (
                "missing required key",
                MINIMAL.replace("controller = \"lqr\"\n", ""),
                vec!["controller is missing", "\"ahsmc\", \"hsmc\" or \"lqr\""],
            ),
            (
                "relative ipc root",
                with("[ipc]\nroot_path = \"tmp/iox\"\n"),
                vec!["ipc.root_path = \"tmp/iox\"", "an absolute path"],
            ),
            (
                "bad ipc prefix",
                with("[ipc]\nprefix = \"a/b\"\n"),
                vec!["ipc.prefix = \"a/b\"", "[A-Za-z0-9_.-]"],
            ),
            (
                "syntax error",
                with("[rt\npriority = 1\n"),
                vec!["TOML syntax error at line 6"],
            ),
        ]
    }

    #[test]
    fn bad_files_name_file_key_value_and_range() {
        for (what, text, needles) in bad_files() {
            let err = match parse(&text) {
                Ok(_) => panic!("{what}: accepted:\n{text}"),
                Err(e) => e.to_string(),
            };
            assert!(err.contains("config/balanced.toml"), "{what}: {err}");
            for needle in needles {
                assert!(err.contains(needle), "{what}: {err:?} lacks {needle:?}");
            }
        }
    }

    #[test]
    fn a_missing_file_names_the_file() {
        let err = DaemonConfig::load(Path::new("/nonexistent/balanced.toml")).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("/nonexistent/balanced.toml: cannot read"),
            "{text}"
        );
        assert!(matches!(err, ConfigError::Read { .. }));
    }

    #[test]
    fn overrides_are_validated_like_the_file() {
        let c = parse(MINIMAL).unwrap();
        let o = ConfigOverrides {
            robot_name: Some("other".into()),
            controller: Some("hsmc".into()),
            gains: Some(PathBuf::from("my-gains.toml")),
        };
        let c = c.with_overrides(&o).unwrap();
        assert_eq!(c.robot_name, "other");
        assert_eq!(c.controller, ControllerKind::Hsmc);
        assert_eq!(c.gains, Path::new("my-gains.toml"));

        let bad = ConfigOverrides {
            controller: Some("pid".into()),
            ..ConfigOverrides::default()
        };
        let err = c.clone().with_overrides(&bad).unwrap_err().to_string();
        assert!(
            err.contains("command line: --controller = \"pid\""),
            "{err}"
        );
        assert!(err.contains("\"ahsmc\", \"hsmc\" or \"lqr\""), "{err}");
        let bad = ConfigOverrides {
            robot_name: Some("a b".into()),
            ..ConfigOverrides::default()
        };
        let err = c.with_overrides(&bad).unwrap_err().to_string();
        assert!(err.contains("--robot-name = \"a b\""), "{err}");
        assert!(err.contains("[A-Za-z0-9_-]"), "{err}");
    }

    #[test]
    fn the_hash_covers_all_three_files_and_the_overrides() {
        let dir = std::env::temp_dir().join(format!("balanced-config-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("gains")).unwrap();
        let path = dir.join("balanced.toml");
        std::fs::write(&path, MINIMAL).unwrap();
        std::fs::write(dir.join("robot.toml"), "mass = 1.0\n").unwrap();
        std::fs::write(dir.join("gains/default.toml"), "k = 1.0\n").unwrap();
        let c = DaemonConfig::load(&path).unwrap();
        let h1 = c.config_hash().unwrap();
        assert_eq!(
            h1,
            DaemonConfig::load(&path).unwrap().config_hash().unwrap()
        );
        std::fs::write(dir.join("robot.toml"), "mass = 2.0\n").unwrap();
        let h2 = c.config_hash().unwrap();
        assert_ne!(h1, h2);
        std::fs::write(dir.join("gains/default.toml"), "k = 2.0\n").unwrap();
        let h3 = c.config_hash().unwrap();
        assert_ne!(h2, h3);
        let overridden = c
            .clone()
            .with_overrides(&ConfigOverrides {
                controller: Some("hsmc".into()),
                ..ConfigOverrides::default()
            })
            .unwrap();
        assert_ne!(overridden.config_hash().unwrap(), h3);
        std::fs::remove_file(dir.join("robot.toml")).unwrap();
        let err = c.config_hash().unwrap_err().to_string();
        assert!(err.contains("robot.toml: cannot read"), "{err}");
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn fnv1a_matches_the_reference_vectors() {
        // From the FNV reference test suite (draft-eastlake-fnv): "" and "a".
        assert_eq!(fnv1a(FNV_OFFSET, b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(FNV_OFFSET, b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a(FNV_OFFSET, b"foobar"), 0x8594_4171_f739_67e8);
    }

    fn toml_value(v: toml::Value) -> String {
        let mut t = toml::Table::new();
        t.insert("k".into(), v);
        toml::to_string(&t)
            .unwrap()
            .trim_start_matches("k = ")
            .trim()
            .to_string()
    }

    proptest! {
        #[test]
        fn random_text_never_panics(text in ".{0,200}") {
            let _ = parse(&text);
        }

        #[test]
        fn random_toml_shaped_text_never_panics(
            lines in prop::collection::vec("(\\[[a-z._]{1,12}\\]|[a-z_]{1,12} = (\"[a-z -]{0,8}\"|-?[0-9]{1,6}(\\.[0-9]{1,3})?|true|nan|inf))", 0..12)
        ) {
            let _ = parse(&format!("{MINIMAL}{}", lines.join("\n")));
        }

        #[test]
        fn priority_is_accepted_exactly_in_range(p in any::<i64>()) {
            let result = parse(&format!("{MINIMAL}[rt]\npriority = {p}\n"));
            if (1..=99).contains(&p) {
                prop_assert_eq!(result.unwrap().rt.priority as i64, p);
            } else {
                let err = result.unwrap_err().to_string();
                prop_assert!(err.contains(&format!("rt.priority = {p} is out of range")), "{}", err);
            }
        }

        #[test]
        fn current_limit_is_accepted_exactly_in_range(v in any::<f64>()) {
            let text = format!("{MINIMAL}[limits]\ni_max_a = {}\n", toml_value(toml::Value::Float(v)));
            let result = parse(&text);
            if v.is_finite() && v > 0.0 && v <= 100.0 {
                prop_assert_eq!(result.unwrap().limits.i_max_a, v);
            } else {
                let err = result.unwrap_err().to_string();
                prop_assert!(err.contains("limits.i_max_a"), "{}", err);
            }
        }

        #[test]
        fn robot_names_and_controllers_never_panic(name in ".{0,80}", controller in ".{0,10}") {
            let text = format!(
                "robot_name = {}\nrobot_model = \"r.toml\"\ncontroller = {}\ngains = \"g.toml\"\n",
                toml_value(toml::Value::String(name.clone())),
                toml_value(toml::Value::String(controller)),
            );
            if let Ok(c) = parse(&text) {
                prop_assert_eq!(c.robot_name, name);
            }
        }
    }
}
