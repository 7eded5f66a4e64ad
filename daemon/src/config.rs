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

use balance_control::config::{read_config_text, ConfigFileProblem};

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
    stale_limit_ms: Option<i64>,
    event_timeout_ms: Option<i64>,
    clock: Option<String>,
    hybrid_guard_us: Option<i64>,
    hybrid_window_us: Option<i64>,
    hybrid_adapt: Option<bool>,
    hybrid_max_spin_duty: Option<f64>,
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

/// Whose clock the daemon judges samples by: the daemon's configuration (`loop.clock`), never
/// the sample's choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleClock {
    /// `"monotonic"`: samples are stamped on CLOCK_MONOTONIC, shared with the daemon; a sample
    /// with the simulated-clock flag is rejected, and staleness is judged on the daemon's own
    /// CLOCK_MONOTONIC against `loop.stale_limit_ms`.
    Monotonic,
    /// `"simulated"`: lockstep runs (`balance-plant --mode lockstep`), whose stamps are the
    /// simulation's time; every sample must carry the simulated-clock flag, and staleness is a
    /// wall-clock silence of `loop.event_timeout_ms`.
    Simulated,
}

/// The clock choices as the file spells them.
const CLOCK_CHOICES: [(&str, SampleClock); 2] = [
    ("monotonic", SampleClock::Monotonic),
    ("simulated", SampleClock::Simulated),
];

impl fmt::Display for SampleClock {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = CLOCK_CHOICES
            .iter()
            .find(|(_, clock)| clock == self)
            .map_or("?", |(name, _)| name);
        f.write_str(name)
    }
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
    /// `loop.hybrid_max_spin_duty`: the largest share of the last second the hybrid wait may
    /// spin, 0 < v <= 1, default 0.1; a wait that would spin more sleeps on the event instead.
    pub hybrid_max_spin_duty: f64,
    /// `loop.deadline_budget_us` in ns: stamp-to-publish budget; the file's 1..=1_000_000 µs,
    /// default 500 µs.
    pub deadline_budget_ns: u64,
    /// `loop.stale_limit_ms` in ns: a monotonic-clock sample older than this is stale and
    /// rejected, and no valid sample for this long stops the robot; the file's 1..=1000 ms and
    /// at least 2 control periods, default 20 ms (the driver's command watchdog: one late sample
    /// must not cut the motors, and 20 ms of the last command is recoverable for a body that
    /// falls from the arm angle in a few hundred ms).
    pub stale_limit_ns: u64,
    /// `loop.event_timeout_ms` in ns: longest wait for a state before the cycle times out; the
    /// file's 1..=10000 ms, default 100 ms. With the simulated clock it is also the stale limit.
    pub event_timeout_ns: u64,
    /// `loop.clock`: `"monotonic"` (default) or `"simulated"` (lockstep runs); see
    /// [`SampleClock`].
    pub clock: SampleClock,
}

impl LoopConfig {
    /// The control period, ns (rounded to the nearest ns).
    pub fn period_ns(&self) -> u64 {
        period_ns(self.rate_hz)
    }
}

/// The control period at `rate_hz`, ns (rounded to the nearest ns).
fn period_ns(rate_hz: u32) -> u64 {
    (1_000_000_000 + u64::from(rate_hz) / 2) / u64::from(rate_hz)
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
    /// The `--set` overrides applied to the file, in order: they decide which origin an error
    /// about a key names.
    sets: Vec<SetOverride>,
    /// The file's text, for the line and column of a key named by a later check.
    file_text: String,
}

/// One `--set KEY=VALUE`: a dotted key of the config file and a TOML value for it, applied to
/// the parsed file before validation, so that it is validated exactly like the file.
#[derive(Debug, Clone, PartialEq)]
pub struct SetOverride {
    /// The argument as given, `KEY=VALUE`.
    pub arg: String,
    /// The dotted key, e.g. `loop.clock`.
    pub key: String,
    /// VALUE as a TOML value; a VALUE that is not one (`simulated`, `/tmp/x`) is a string.
    pub value: toml::Value,
    /// VALUE as written, kept for the fallback to a string (see [`SetOverride::check`]).
    raw_value: String,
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
    /// A key that no longer exists; `by` is the key that replaced it, and the error's
    /// `allowed` says how to convert.
    Replaced {
        /// e.g. `loop.stale_limit_ms`.
        by: String,
    },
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
    /// For an error in a `--set` value: the config file it was applied to.
    pub applied_to: Option<String>,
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
                    applied_to,
                } = &**invalid;
                write!(f, "{origin}: {key}")?;
                let wrong_type;
                let what = match problem {
                    ConfigProblem::OutOfRange => "is out of range",
                    ConfigProblem::NotFinite => "is not finite",
                    ConfigProblem::WrongType { detail } => {
                        wrong_type = format!("has the wrong type ({detail})");
                        &wrong_type
                    }
                    ConfigProblem::NotAChoice => "is not one of the choices",
                    ConfigProblem::UnknownKey => "is not a known key",
                    ConfigProblem::Missing => "is missing",
                    ConfigProblem::Malformed => "is malformed",
                    // What to write instead, not a value that is wrong.
                    ConfigProblem::Replaced { by } => {
                        write!(f, " was replaced by {by} ({allowed})")?;
                        ""
                    }
                };
                if !what.is_empty() {
                    if let Some(value) = value {
                        write!(f, " = {value}")?;
                    }
                    write!(f, " {what}; allowed {allowed}")?;
                }
                if let Some((line, column)) = position {
                    write!(f, " (line {line}, column {column})")?;
                }
                if let Some(file) = applied_to {
                    write!(f, " (applied to {file})")?;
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
        "loop.hybrid_max_spin_duty" => "0 < v <= 1",
        "loop.deadline_budget_us" => "1..=1000000",
        "loop.stale_limit_ms" => "1..=1000, and at least 2 periods of loop.rate_hz",
        "loop.event_timeout_ms" => "1..=10000",
        "loop.clock" => "\"monotonic\" or \"simulated\"",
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
            applied_to: None,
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
        hybrid_max_spin_duty: check.float(
            "loop.hybrid_max_spin_duty",
            l.hybrid_max_spin_duty,
            Some(0.1),
            |v| v > 0.0 && v <= 1.0,
            allowed("loop.hybrid_max_spin_duty"),
        )?,
        deadline_budget_ns: check.int(
            "loop.deadline_budget_us",
            l.deadline_budget_us,
            500,
            1..=1_000_000,
        )? as u64
            * 1000,
        stale_limit_ns: stale_limit_ns(&check, l.stale_limit_ms, rate_hz)?,
        event_timeout_ns: check.int("loop.event_timeout_ms", l.event_timeout_ms, 100, 1..=10_000)?
            as u64
            * 1_000_000,
        clock: check.choice(
            "loop.clock",
            l.clock.as_deref(),
            Some(SampleClock::Monotonic),
            &CLOCK_CHOICES,
        )?,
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
        sets: Vec::new(),
        file_text: String::new(),
    })
}

/// `loop.stale_limit_ms` in ns: 1..=1000 ms, and at least 2 control periods, so that one
/// sample that arrives a period late is not already stale.
fn stale_limit_ns(check: &Check<'_>, value: Option<i64>, rate_hz: u32) -> Result<u64, ConfigError> {
    let key = "loop.stale_limit_ms";
    let ms = check.int(key, value, 20, 1..=1000)?;
    let limit_ns = ms as u64 * 1_000_000;
    let two_periods_ns = 2 * period_ns(rate_hz);
    if limit_ns < two_periods_ns {
        let written = match value {
            Some(_) => ms.to_string(),
            None => format!("{ms} (the default)"),
        };
        return Err(check.error(
            key,
            Some(written),
            ConfigProblem::OutOfRange,
            format!(
                "at least 2 periods of loop.rate_hz = {rate_hz}, i.e. >= {} ms, up to 1000",
                two_periods_ns as f64 / 1e6
            ),
        ));
    }
    Ok(limit_ns)
}

/// The keys that were replaced, with the error that says by what: an old file must not
/// silently run on a default.
fn replaced_key(
    check: &Check<'_>,
    key: &str,
    value: &toml::Value,
    rate_hz: Option<&toml::Value>,
) -> Option<ConfigError> {
    match key {
        "loop.stale_limit_periods" => {
            let rate = rate_hz.and_then(toml::Value::as_integer).unwrap_or(1000);
            let how = match value.as_integer() {
                Some(periods) if rate > 0 => format!(
                    "a time in ms; {periods} periods at {rate} Hz were {} ms",
                    periods as f64 * 1000.0 / rate as f64
                ),
                _ => "a time in ms".to_string(),
            };
            Some(check.error(
                key,
                Some(value.to_string()),
                ConfigProblem::Replaced {
                    by: "loop.stale_limit_ms".to_string(),
                },
                how,
            ))
        }
        _ => None,
    }
}

/// The keys [`replaced_key`] knows.
const REPLACED_KEYS: [&str; 1] = ["loop.stale_limit_periods"];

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
        applied_to: None,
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
        DaemonConfig::load_with(path, &[])
    }

    /// Reads the config file at `path`, applies `sets` (in order, a later one winning) and
    /// validates the result.
    pub fn load_with(path: &Path, sets: &[SetOverride]) -> Result<DaemonConfig, ConfigError> {
        let text = read_text(path)?;
        DaemonConfig::parse_with(&text, path, sets)
    }

    /// Validates `text` as if it had been read from `path` (which names the file in errors and
    /// anchors relative paths).
    pub fn parse(text: &str, path: &Path) -> Result<DaemonConfig, ConfigError> {
        DaemonConfig::parse_with(text, path, &[])
    }

    /// [`DaemonConfig::parse`] with `--set` overrides applied to the parsed document before
    /// validation. The file must be well-formed on its own (its unknown keys and wrong types
    /// are errors even when a `--set` would replace them); each `--set` is checked like a
    /// one-line file; then the merged document is validated, and an error about a key a
    /// `--set` wrote names that `--set`.
    pub fn parse_with(
        text: &str,
        path: &Path,
        sets: &[SetOverride],
    ) -> Result<DaemonConfig, ConfigError> {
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
        let mut table: toml::Table =
            toml::from_str(text).map_err(|e| schema_error(&origin, text, doc.get_ref(), &e))?;
        let file_check = Check { origin: &origin };
        for key in REPLACED_KEYS {
            let rate_hz = lookup(&table, "loop.rate_hz");
            if let Some(mut e) =
                lookup(&table, key).and_then(|value| replaced_key(&file_check, key, value, rate_hz))
            {
                locate_in_file(&mut e, doc.get_ref(), text);
                return Err(e);
            }
        }
        let _: RawConfig =
            toml::from_str(text).map_err(|e| schema_error(&origin, text, doc.get_ref(), &e))?;
        let file_table = table.clone();
        let mut applied = Vec::with_capacity(sets.len());
        for set in sets {
            let set = set.check(&origin, lookup(&table, "loop.rate_hz"))?;
            set.apply(&mut table);
            applied.push(set);
        }
        let raw: RawConfig = toml::Value::Table(table).try_into().map_err(|e| {
            // Each part deserialized on its own; what is left is a clash between them.
            file_check.error(
                "(merged --set overrides)",
                None,
                ConfigProblem::WrongType {
                    detail: e.to_string().trim().to_string(),
                },
                "the keys of config/balanced.toml".to_string(),
            )
        })?;
        let mut config = validate(raw, path).map_err(|mut e| {
            let by_set = match &mut e {
                ConfigError::Invalid(invalid) => {
                    set_behind(&applied, &file_table, &invalid.key).map(|set| (invalid, set))
                }
                _ => None,
            };
            match by_set {
                Some((invalid, set)) => {
                    invalid.origin = set.origin();
                    invalid.applied_to = Some(origin.clone());
                }
                None => locate_in_file(&mut e, doc.get_ref(), text),
            }
            e
        })?;
        config.file_hash = fnv1a_part(FNV_OFFSET, text.as_bytes());
        config.file_text = text.to_string();
        config.overrides = applied
            .iter()
            .map(|set| format!("--set {}={}", set.key, set.value))
            .collect();
        config.sets = applied;
        Ok(config)
    }

    /// The `--set` overrides applied to the file, in order.
    pub fn sets(&self) -> &[SetOverride] {
        &self.sets
    }

    /// Where `key`'s value came from, as errors name it: the last `--set` that wrote it, or
    /// the file.
    pub fn origin_of(&self, key: &str) -> String {
        match self.sets.iter().rev().find(|set| set.covers(key)) {
            Some(set) => set.origin(),
            None => self.path.display().to_string(),
        }
    }

    /// An error about `key` found after validation (e.g. by the start-up checks), with the
    /// origin of its value and, for the file, its line and column.
    pub fn key_error(
        &self,
        key: &str,
        value: Option<String>,
        problem: ConfigProblem,
        allowed: String,
    ) -> ConfigError {
        let origin = self.origin_of(key);
        let mut e = Check { origin: &origin }.error(key, value, problem, allowed);
        if self.sets.iter().any(|set| set.covers(key)) {
            if let ConfigError::Invalid(invalid) = &mut e {
                invalid.applied_to = Some(self.path.display().to_string());
            }
        } else if let Ok(doc) = DeTable::parse(&self.file_text) {
            locate_in_file(&mut e, doc.get_ref(), &self.file_text);
        }
        e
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
            hash = fnv1a_part(hash, read_text(file)?.as_bytes());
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

/// Reads a config file with [`read_config_text`]: a regular file of at most 1 MiB, UTF-8.
fn read_text(path: &Path) -> Result<String, ConfigError> {
    read_config_text(path).map_err(|e| match e.problem {
        ConfigFileProblem::Io(source) => ConfigError::Read {
            file: e.file,
            source,
        },
        ConfigFileProblem::NotUtf8 { line, column } => ConfigError::Syntax {
            file: e.file,
            line,
            column,
            message: "the file is not UTF-8".to_string(),
        },
        other => ConfigError::Read {
            file: e.file,
            source: io::Error::new(io::ErrorKind::InvalidInput, other.to_string()),
        },
    })
}

/// The value at dotted `key` of `table`.
fn lookup<'t>(table: &'t toml::Table, key: &str) -> Option<&'t toml::Value> {
    let (first, rest) = match key.split_once('.') {
        Some((first, rest)) => (first, Some(rest)),
        None => (key, None),
    };
    let value = table.get(first)?;
    match (rest, value) {
        (None, value) => Some(value),
        (Some(rest), toml::Value::Table(inner)) => lookup(inner, rest),
        _ => None,
    }
}

/// The `--set` an error about `key` is due to: the last one that wrote the key (or a table
/// holding it), or, for a key the file does not have (a missing one), the last one that wrote
/// into the innermost table on its way that the file does not have either.
fn set_behind<'s>(
    sets: &'s [SetOverride],
    file: &toml::Table,
    key: &str,
) -> Option<&'s SetOverride> {
    if let Some(set) = sets.iter().rev().find(|set| set.covers(key)) {
        return Some(set);
    }
    let mut dotted = key;
    while lookup(file, dotted).is_none() {
        let (parent, _) = dotted.rsplit_once('.')?;
        if lookup(file, parent).is_some() {
            return None;
        }
        let inside = format!("{parent}.");
        if let Some(set) = sets.iter().rev().find(|set| set.key.starts_with(&inside)) {
            return Some(set);
        }
        dotted = parent;
    }
    None
}

/// Gives an error about a key of the file the key's line and column; a missing key points at
/// the nearest table that exists.
fn locate_in_file(e: &mut ConfigError, doc: &DeTable<'_>, text: &str) {
    if let ConfigError::Invalid(invalid) = e {
        let InvalidKey { key, position, .. } = &mut **invalid;
        let mut dotted = key.as_str();
        *position = loop {
            if let Some(span) = key_span(doc, dotted) {
                break Some(line_column(text, span.start));
            }
            match dotted.rsplit_once('.') {
                Some((parent, _)) => dotted = parent,
                None => break None,
            }
        };
    }
}

/// What a `--set` argument must look like, for its error.
const SET_FORM: &str = "KEY=VALUE, KEY a dotted key of the config file such as loop.rate_hz, \
                        VALUE a TOML value or a bare string";

impl SetOverride {
    /// Parses one `--set` argument. VALUE is read as a TOML value (a number, a boolean, a
    /// quoted string, an inline table or array); text that is not one is taken as a string,
    /// so that `loop.clock=simulated` needs no quotes.
    pub fn parse(arg: &str) -> Result<SetOverride, ConfigError> {
        let malformed = || {
            Check {
                origin: "command line",
            }
            .error(
                "--set",
                Some(format!("{arg:?}")),
                ConfigProblem::Malformed,
                SET_FORM.to_string(),
            )
        };
        let (key, raw_value) = arg.split_once('=').ok_or_else(malformed)?;
        let key = key.trim();
        let bare_key = |part: &str| {
            !part.is_empty()
                && part
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        };
        if !key.split('.').all(bare_key) {
            return Err(malformed());
        }
        let value = match toml::from_str::<toml::Table>(&format!("v = {raw_value}")) {
            Ok(mut doc) if doc.len() == 1 => doc
                .remove("v")
                .unwrap_or_else(|| toml::Value::String(raw_value.to_string())),
            _ => toml::Value::String(raw_value.to_string()),
        };
        Ok(SetOverride {
            arg: arg.to_string(),
            key: key.to_string(),
            value,
            raw_value: raw_value.to_string(),
        })
    }

    /// How errors name this override: `--set KEY=VALUE`.
    pub fn origin(&self) -> String {
        format!("--set {}", self.arg)
    }

    /// Whether this override wrote `key` (the key itself, a key inside the table it set, or
    /// the table that holds it).
    fn covers(&self, key: &str) -> bool {
        key == self.key
            || key
                .strip_prefix(self.key.as_str())
                .is_some_and(|rest| rest.starts_with('.'))
    }

    /// The override as a document of its own: `{a = {b = value}}` for `a.b`.
    fn document(&self, value: toml::Value) -> toml::Table {
        let mut value = value;
        for part in self.key.rsplit('.') {
            let mut table = toml::Table::new();
            table.insert(part.to_string(), value);
            value = toml::Value::Table(table);
        }
        match value {
            toml::Value::Table(table) => table,
            _ => toml::Table::new(),
        }
    }

    /// Checks the override like a one-line file: a replaced or unknown key, or a value of the
    /// wrong type, is an error that names the `--set`. A VALUE that reads as a number or a
    /// boolean where the key wants a string is taken as the string it was written as
    /// (`robot_name=1234`). Returns the override as it will be applied.
    fn check(&self, file: &str, rate_hz: Option<&toml::Value>) -> Result<SetOverride, ConfigError> {
        let origin = self.origin();
        let check = Check { origin: &origin };
        let applied_to = |mut e: ConfigError| {
            if let ConfigError::Invalid(invalid) = &mut e {
                invalid.position = None;
                invalid.applied_to = Some(file.to_string());
            }
            e
        };
        let doc = self.document(self.value.clone());
        let rate_hz = lookup(&doc, "loop.rate_hz").or(rate_hz);
        for key in REPLACED_KEYS {
            if let Some(e) =
                lookup(&doc, key).and_then(|value| replaced_key(&check, key, value, rate_hz))
            {
                return Err(applied_to(e));
            }
        }
        let try_value = |value: &toml::Value| -> Result<(), ConfigError> {
            let text = toml::to_string(&self.document(value.clone())).map_err(|e| {
                check.error(
                    &self.key,
                    Some(self.raw_value.clone()),
                    ConfigProblem::Malformed,
                    format!("a value TOML can write ({e})"),
                )
            })?;
            let doc = DeTable::parse(&text).map_err(|e| {
                check.error(
                    &self.key,
                    Some(self.raw_value.clone()),
                    ConfigProblem::Malformed,
                    format!("a TOML value ({})", e.message().trim()),
                )
            })?;
            toml::from_str::<RawConfig>(&text)
                .map(|_| ())
                .map_err(|e| schema_error(&origin, &text, doc.get_ref(), &e))
        };
        match try_value(&self.value) {
            Ok(()) => Ok(self.clone()),
            Err(e) => {
                let as_string = toml::Value::String(self.raw_value.clone());
                let wrong_type = matches!(
                    &e,
                    ConfigError::Invalid(invalid)
                        if matches!(invalid.problem, ConfigProblem::WrongType { .. })
                );
                if wrong_type && self.value != as_string && try_value(&as_string).is_ok() {
                    Ok(SetOverride {
                        value: as_string,
                        ..self.clone()
                    })
                } else {
                    Err(applied_to(e))
                }
            }
        }
    }

    /// Writes the value into `table`, creating the tables on the way.
    fn apply(&self, table: &mut toml::Table) {
        let mut table = table;
        let mut parts = self.key.split('.').peekable();
        while let Some(part) = parts.next() {
            if parts.peek().is_none() {
                table.insert(part.to_string(), self.value.clone());
                return;
            }
            let entry = table
                .entry(part.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if !entry.is_table() {
                *entry = toml::Value::Table(toml::Table::new());
            }
            match entry {
                toml::Value::Table(inner) => table = inner,
                _ => return,
            }
        }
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
        assert_eq!(c.control_loop.stale_limit_ns, 20_000_000);
        assert_eq!(c.control_loop.clock, SampleClock::Monotonic);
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
        assert_eq!(c.control_loop.stale_limit_ns, 20_000_000);
        assert_eq!(c.control_loop.clock, SampleClock::Monotonic);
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
                "bad clock",
                with("[loop]\nclock = \"wall\"\n"),
                vec![
                    "loop.clock = \"wall\"",
                    "not one of the choices",
                    "\"monotonic\" or \"simulated\"",
                ],
            ),
            (
                "stale limit out of range",
                with("[loop]\nstale_limit_ms = 0\n"),
                vec!["loop.stale_limit_ms = 0 is out of range", "1..=1000"],
            ),
            (
                "stale limit under two periods",
                with("[loop]\nrate_hz = 100\nstale_limit_ms = 15\n"),
                vec![
                    "loop.stale_limit_ms = 15 is out of range",
                    "at least 2 periods of loop.rate_hz = 100, i.e. >= 20 ms",
                    "line 8",
                ],
            ),
            (
                "default stale limit under two periods",
                with("[loop]\nrate_hz = 10\n"),
                vec![
                    "loop.stale_limit_ms = 20 (the default) is out of range",
                    "loop.rate_hz = 10, i.e. >= 200 ms",
                ],
            ),
            (
                "the replaced stale limit in periods",
                with("[loop]\nrate_hz = 500\nstale_limit_periods = 3\n"),
                vec![
                    "config/balanced.toml: loop.stale_limit_periods was replaced by \
                     loop.stale_limit_ms (a time in ms; 3 periods at 500 Hz were 6 ms) \
                     (line 8, column 1)",
                ],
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

    fn sets(args: &[&str]) -> Vec<SetOverride> {
        args.iter()
            .map(|a| SetOverride::parse(a).unwrap_or_else(|e| panic!("{a}: {e}")))
            .collect()
    }

    fn parse_set(text: &str, args: &[&str]) -> Result<DaemonConfig, ConfigError> {
        DaemonConfig::parse_with(text, Path::new("config/balanced.toml"), &sets(args))
    }

    #[test]
    fn a_set_value_overrides_the_file_and_the_default() {
        let text = format!("{MINIMAL}[loop]\nrate_hz = 500\nwait = \"event\"\n");
        let c = parse_set(
            &text,
            &[
                "loop.rate_hz=2000",
                "loop.wait=spin",
                "limits.i_max_a=5",
                "rt.cpu=1",
                "auto_arm=true",
                "telemetry.rate_hz=2.5",
            ],
        )
        .unwrap();
        assert_eq!(c.control_loop.rate_hz, 2000);
        assert_eq!(c.control_loop.wait, WaitStrategy::Spin);
        assert_eq!(c.limits.i_max_a, 5.0);
        assert_eq!(c.rt.cpu, Some(1));
        assert!(c.auto_arm);
        assert_eq!(c.telemetry.rate_hz, 2.5);
        // The later of two sets of one key wins.
        let c = parse_set(&text, &["loop.rate_hz=2000", "loop.rate_hz=250"]).unwrap();
        assert_eq!(c.control_loop.rate_hz, 250);
        // Without sets, the file.
        assert_eq!(parse_set(&text, &[]).unwrap().control_loop.rate_hz, 500);
    }

    #[test]
    fn a_string_without_quotes_is_a_string() {
        let c = parse_set(
            MINIMAL,
            &[
                "loop.clock=simulated",
                "ipc.root_path=/tmp/x",
                "ipc.prefix=t123x4_",
                "controller=\"hsmc\"",
                // Reads as a number, but robot_name wants a string: the text as written.
                "robot_name=1234",
            ],
        )
        .unwrap();
        assert_eq!(c.control_loop.clock, SampleClock::Simulated);
        assert_eq!(c.ipc.root_path, Some(PathBuf::from("/tmp/x")));
        assert_eq!(c.ipc.prefix, "t123x4_");
        assert_eq!(c.controller, ControllerKind::Hsmc);
        assert_eq!(c.robot_name, "1234");
        assert_eq!(SampleClock::Simulated.to_string(), "simulated");
        assert_eq!(SampleClock::Monotonic.to_string(), "monotonic");
    }

    #[test]
    fn nested_tables_can_be_set_key_by_key_or_whole() {
        let text = format!(
            "{MINIMAL}[reference.x]\nkind = \"step\"\ninitial = 0.0\nfinal = 1.0\nat_s = 0.0\n"
        );
        let c = parse_set(&text, &["reference.x.final=2.5", "reference.psi.kind=hold"]);
        // psi has no table in the file: kind alone lacks its value, named as the --set's.
        let err = c.unwrap_err().to_string();
        assert!(
            err.starts_with("--set reference.psi.kind=hold: reference.psi.value is missing"),
            "{err}"
        );
        let c = parse_set(
            &text,
            &[
                "reference.x.final=2.5",
                "reference.psi.kind=hold",
                "reference.psi.value=0.25",
            ],
        )
        .unwrap();
        assert_eq!(
            c.reference.x,
            Trajectory::Step {
                initial: 0.0,
                final_value: 2.5,
                at_s: 0.0
            }
        );
        assert_eq!(c.reference.psi, Trajectory::Hold { value: 0.25 });
        // A whole table replaces the file's, so a new kind brings only its own parameters.
        let c = parse_set(&text, &["reference.x={kind = \"hold\", value = 0.0}"]).unwrap();
        assert_eq!(c.reference.x, Trajectory::Hold { value: 0.0 });
        let c = parse_set(&text, &["loop={rate_hz = 200, wait = \"hybrid\"}"]).unwrap();
        assert_eq!(c.control_loop.rate_hz, 200);
        assert_eq!(c.control_loop.wait, WaitStrategy::Hybrid);
    }

    #[test]
    fn an_unknown_set_key_is_an_error_like_in_the_file() {
        for (arg, needles) in [
            (
                "loop.rate=100",
                vec![
                    "--set loop.rate=100: loop.rate = 100 is not a known key",
                    "`rate_hz`",
                ],
            ),
            (
                "robot=1",
                vec!["--set robot=1: robot = 1 is not a known key"],
            ),
            (
                "reference.x={kind = \"hold\", vlue = 1.0}",
                vec!["reference.x.vlue = 1.0 is not a known key", "`value`"],
            ),
            (
                "loop.stale_limit_periods=3",
                vec![
                    "--set loop.stale_limit_periods=3: loop.stale_limit_periods was replaced by \
                     loop.stale_limit_ms (a time in ms; 3 periods at 1000 Hz were 3 ms)",
                ],
            ),
        ] {
            let err = parse_set(MINIMAL, &[arg]).unwrap_err().to_string();
            for needle in needles {
                assert!(err.contains(needle), "{arg}: {err:?} lacks {needle:?}");
            }
            assert!(err.contains("(applied to config/balanced.toml)"), "{err}");
            assert!(!err.contains("line "), "a --set has no line: {err}");
        }
    }

    #[test]
    fn a_bad_set_value_is_an_error_that_names_the_set() {
        for (arg, needle) in [
            (
                "loop.rate_hz=0",
                "--set loop.rate_hz=0: loop.rate_hz = 0 is out of range; allowed 10..=20000",
            ),
            (
                "loop.clock=wall",
                "--set loop.clock=wall: loop.clock = \"wall\" is not one of the choices; \
                 allowed \"monotonic\" or \"simulated\"",
            ),
            (
                "rt.priority=high",
                "--set rt.priority=high: rt.priority = \"high\" has the wrong type",
            ),
            (
                "loop.stale_limit_ms=1",
                "--set loop.stale_limit_ms=1: loop.stale_limit_ms = 1 is out of range; \
                 allowed at least 2 periods of loop.rate_hz = 1000, i.e. >= 2 ms",
            ),
            (
                "ipc.root_path=relative/dir",
                "--set ipc.root_path=relative/dir: ipc.root_path = \"relative/dir\" is malformed",
            ),
            (
                "auto_arm=yes",
                "--set auto_arm=yes: auto_arm = \"yes\" has the wrong type",
            ),
        ] {
            let err = parse_set(MINIMAL, &[arg]).unwrap_err().to_string();
            assert!(
                err.starts_with(needle),
                "{arg}: {err:?} does not start with {needle:?}"
            );
        }
        // An error about a key the --set did not write still names the file and its line.
        let text = format!("{MINIMAL}[rt]\npriority = 120\n");
        let err = parse_set(&text, &["loop.rate_hz=100"])
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("config/balanced.toml: rt.priority = 120 is out of range"),
            "{err}"
        );
        assert!(err.contains("line 7"), "{err}");
        // A file error is not hidden by a --set of the same key.
        let text = format!("{MINIMAL}[rt]\npriorty = 80\n");
        let err = parse_set(&text, &["rt.priority=80"])
            .unwrap_err()
            .to_string();
        assert!(err.contains("rt.priorty"), "{err}");
    }

    #[test]
    fn a_malformed_set_argument_is_an_error() {
        for arg in [
            "loop.rate_hz",
            "=1",
            "loop..rate_hz=1",
            "loop rate=1",
            "a.\"b\"=1",
        ] {
            let err = SetOverride::parse(arg).unwrap_err().to_string();
            assert!(err.starts_with("command line: --set = "), "{arg}: {err}");
            assert!(err.contains("KEY=VALUE"), "{arg}: {err}");
        }
        let set = SetOverride::parse("ipc.root_path=").unwrap();
        assert_eq!(set.value, toml::Value::String(String::new()));
        let set = SetOverride::parse("loop.rate_hz = 100").unwrap();
        assert_eq!(set.key, "loop.rate_hz");
        assert_eq!(set.value, toml::Value::Integer(100));
    }

    #[test]
    fn errors_after_validation_name_where_the_key_was_set() {
        let text = format!("{MINIMAL}[rt]\ncpu = 3\n");
        let c = parse_set(&text, &[]).unwrap();
        let err = c
            .key_error(
                "rt.cpu",
                Some("3".into()),
                ConfigProblem::OutOfRange,
                "0".into(),
            )
            .to_string();
        assert_eq!(
            err,
            "config/balanced.toml: rt.cpu = 3 is out of range; allowed 0 (line 7, column 1)"
        );
        let c = parse_set(&text, &["rt.cpu=5"]).unwrap();
        assert_eq!(c.origin_of("rt.cpu"), "--set rt.cpu=5");
        assert_eq!(c.origin_of("rt.priority"), "config/balanced.toml");
        let err = c
            .key_error(
                "rt.cpu",
                Some("5".into()),
                ConfigProblem::OutOfRange,
                "0".into(),
            )
            .to_string();
        assert_eq!(
            err,
            "--set rt.cpu=5: rt.cpu = 5 is out of range; allowed 0 (applied to config/balanced.toml)"
        );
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
        let set = DaemonConfig::load_with(&path, &sets(&["loop.rate_hz=500"])).unwrap();
        assert_ne!(set.config_hash().unwrap(), h3);
        let other = DaemonConfig::load_with(&path, &sets(&["loop.rate_hz=250"])).unwrap();
        assert_ne!(other.config_hash().unwrap(), set.config_hash().unwrap());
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
