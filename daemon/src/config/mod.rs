//! The daemon configuration, `config/balanced.toml`: parsed, then validated into types.
//!
//! Every key is defined once, in [`keys`]: its dotted name, type, default, range or choices and
//! documentation. Validation, the "allowed …" part of every error and the shipped file itself
//! ([`document::render_documented_config`]) are produced from that table, so they cannot disagree.
//!
//! The file is parsed by `toml` into a document; each `--set KEY=VALUE` is checked like a
//! one-line file and written into it ([`overrides`]); `validate` checks the shape of the
//! document against the key table and turns it into [`DaemonConfig`], shaped like the
//! program's needs (enums instead of strings, resolved paths, nanoseconds and radians instead
//! of the file's friendlier units). Every error is a [`ConfigError`] ([`error`]) that names the
//! file or the `--set`, the dotted key, the value, and what is allowed, e.g.
//! `config/balanced.toml: rt.priority = 120 is out of range; allowed 1..=99 (line 14, column 1)`.
//!
//! The validated config then builds each thread's settings (`runtime.rs`:
//! [`DaemonConfig::loop_params`], [`DaemonConfig::wait_settings`],
//! [`DaemonConfig::control_thread_settings`], [`DaemonConfig::stats_thread_settings`]).

mod document;
pub mod error;
pub mod keys;
mod kinds;
pub mod overrides;
mod runtime;
mod validate;

#[cfg(test)]
mod tests;

use std::fmt;
use std::hash::Hasher;
use std::io;
use std::path::{Path, PathBuf};

use balance_control::config::{read_config_text, ConfigFileProblem};
use balance_control::reference::Trajectory;
pub use balance_control::ControllerKind;
use fnv::FnvHasher;
use toml::de::DeTable;

pub use crate::control_loop::SetpointEnvelope;
use balance_client::rt::{RtSettings, DEFAULT_STACK_PREFAULT_BYTES};

pub use document::render_documented_config;
pub use error::{ConfigError, ConfigProblem, InvalidKey};
pub use overrides::{dotted_values, ConfigOverrides, SetOverride};
pub use runtime::RunOutputs;

use error::{line_column, locate_in_file};
use validate::Check;

/// What starts a control cycle (`loop.trigger`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trigger {
    /// Every new state sample.
    OnState,
    /// A timer at `loop.rate_hz`; the cycle uses the newest sample.
    Periodic,
}

/// How the control thread waits for its trigger (`loop.wait`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitStrategy {
    /// Sleep on an iceoryx2 event listener (about 30 µs wake-up on the reference machine).
    Event,
    /// Busy-poll (about 1 µs; burns a core; see [`balance_client::rt::rt_throttling_note`]).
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

impl fmt::Display for SampleClock {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(keys::CLOCK.kind.name_of(*self).unwrap_or("?"))
    }
}

// The field docs below name each field's key and the conversion from the file's unit; the
// key's range, default and meaning are in its entry in [`keys`], and nowhere else.

/// `[loop]`: timing of the control loop.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopConfig {
    /// `loop.rate_hz`, Hz.
    pub rate_hz: u32,
    /// `loop.trigger`.
    pub trigger: Trigger,
    /// `loop.wait`.
    pub wait: WaitStrategy,
    /// `loop.hybrid_guard_us`, `loop.hybrid_window_us` (both in ns here) and
    /// `loop.hybrid_adapt`.
    pub hybrid: crate::hybrid::HybridSettings,
    /// `loop.hybrid_max_spin_duty`: the share of one core the hybrid wait may spin; beyond
    /// it the wait sleeps on the event.
    pub hybrid_max_spin_duty: f64,
    /// `loop.deadline_budget_us`, in ns.
    pub deadline_budget_ns: u64,
    /// `loop.stale_limit_ms`, in ns.
    pub stale_limit_ns: u64,
    /// `loop.event_timeout_ms`, in ns: the longest wait for a sample while no current flows,
    /// and with the simulated clock the stale limit. One name from the file to the loop body
    /// ([`crate::control_loop::LoopParams::event_timeout_ns`]).
    pub event_timeout_ns: u64,
    /// `loop.clock`; see [`SampleClock`].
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

/// `[rt]`: real-time setup of the control thread (see [`balance_client::rt`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtConfig {
    /// `rt.cpu`; `None` (absent) leaves the affinity alone.
    pub cpu: Option<usize>,
    /// `rt.priority`, SCHED_FIFO.
    pub priority: u8,
    /// `rt.lock_memory`.
    pub lock_memory: bool,
    /// `rt.hold_dma_latency`.
    pub hold_dma_latency: bool,
    /// `rt.required`.
    pub required: bool,
}

impl RtConfig {
    /// The settings for [`balance_client::rt::setup_realtime`], with the default stack pre-fault.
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

/// `[limits]`: safety limits.
#[derive(Debug, Clone, PartialEq)]
pub struct LimitsConfig {
    /// `limits.i_max_a`, A.
    pub i_max_a: f64,
    /// `limits.slew_a_per_ms`, A per ms of control period. Cutting the current (the safe
    /// state) is never slew-limited.
    pub slew_a_per_ms: f64,
    /// `limits.consecutive_rejections`.
    pub consecutive_rejections: u32,
    /// `limits.resume_within_ms`, in ns (0: always re-arm).
    pub resume_within_ns: u64,
    /// `limits.bringup_*`: the bring-up pulse.
    pub bringup: BringUpConfig,
    /// `limits.x_min_m`, `x_max_m`, `speed_max_m_s`, `yaw_rate_max_rad_s`, and
    /// [`keys::THETA_D_MAX_RAD`]: the envelope a setpoint must stay in.
    pub envelope: SetpointEnvelope,
    /// `limits.fall_angle_deg`, in rad.
    pub fall_angle_rad: f64,
    /// `limits.arm_angle_deg`, in rad.
    pub arm_angle_rad: f64,
}

/// `limits.bringup_current_a`, `bringup_duration_ms` and `bringup_min_speed_m_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BringUpConfig {
    /// `limits.bringup_current_a`, A (commanded at most `limits.i_max_a`).
    pub current_a: f64,
    /// `limits.bringup_duration_ms`, in ns.
    pub duration_ns: u64,
    /// `limits.bringup_min_speed_m_s`, m/s.
    pub min_speed_m_s: f64,
}

/// `[reference]`: the default reference used until a setpoint arrives.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceConfig {
    /// `[reference.x]`: forward position, m; hold 0 when absent.
    pub x: Trajectory,
    /// `[reference.psi]`: heading, rad; hold 0 when absent.
    pub psi: Trajectory,
    /// `reference.theta_d_rad`, rad.
    pub theta_d_rad: f64,
}

/// `[telemetry]`.
#[derive(Debug, Clone, PartialEq)]
pub struct TelemetryConfig {
    /// `telemetry.rate_hz`, Hz.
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
    /// `ipc.root_path`; `None` (absent) uses iceoryx2's default.
    pub root_path: Option<PathBuf>,
    /// `ipc.prefix`.
    pub prefix: String,
}

/// The validated daemon configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct DaemonConfig {
    /// The file this was loaded from.
    pub path: PathBuf,
    /// `robot_name`: the robot instance, part of every service name.
    pub robot_name: String,
    /// `robot_model`, resolved against the config file's directory.
    pub robot_model: PathBuf,
    /// `controller`.
    pub controller: ControllerKind,
    /// `gains`, resolved like `robot_model`.
    pub gains: PathBuf,
    /// `auto_arm`.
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
    /// FNV-1a state after the config file's bytes (see [`DaemonConfig::config_hash`]).
    file_hash: u64,
    /// `flag=value` of every command-line override applied, in order.
    overrides: Vec<String>,
    /// The `--set` overrides applied to the file, in order: they decide which origin an error
    /// about a key names.
    sets: Vec<SetOverride>,
    /// The file's text, for the line and column of a key named by a later check.
    file_text: String,
}

/// Feeds one part of what the hash covers: its length first, so that moving bytes from one
/// part to the next changes the hash, then its bytes. Lengths are little-endian so that the
/// hash is the same on every platform.
fn hash_part(hasher: &mut FnvHasher, bytes: &[u8]) {
    hasher.write(&(bytes.len() as u64).to_le_bytes());
    hasher.write(bytes);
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
        let syntax = |e: toml::de::Error| {
            let (line, column) = line_column(text, e.span().map_or(0, |s| s.start));
            ConfigError::Syntax {
                file: path.to_path_buf(),
                line,
                column,
                message: e.message().trim().to_string(),
            }
        };
        let doc = DeTable::parse(text).map_err(syntax)?;
        let located = |mut e: ConfigError| {
            locate_in_file(&mut e, doc.get_ref(), text);
            e
        };
        let file_table: toml::Table = toml::from_str(text).map_err(syntax)?;
        let file_check = Check {
            origin: &origin,
            doc: &file_table,
        };
        let file_rate = lookup(&file_table, keys::RATE_HZ.name).and_then(toml::Value::as_integer);
        if let Some(e) = file_check.replaced(file_rate) {
            return Err(located(e));
        }
        file_check.shape(&file_table, "").map_err(located)?;

        let mut table = file_table.clone();
        let mut applied = Vec::with_capacity(sets.len());
        for set in sets {
            let set = set.check(&origin, &table)?;
            set.apply(&mut table);
            applied.push(set);
        }
        let check = Check {
            origin: &origin,
            doc: &table,
        };
        let mut config = validate::validate(&check, path).map_err(|mut e| {
            let by_set = match &mut e {
                ConfigError::Invalid(invalid) => {
                    overrides::set_behind(&applied, &file_table, &invalid.key)
                        .map(|set| (invalid, set))
                }
                _ => None,
            };
            match by_set {
                Some((invalid, set)) => {
                    invalid.origin = set.origin();
                    invalid.applied_to = Some(origin.clone());
                    e
                }
                None => located(e),
            }
        })?;
        let mut hasher = FnvHasher::default();
        hash_part(&mut hasher, text.as_bytes());
        config.file_hash = hasher.finish();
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
        let mut e = ConfigError::invalid(&self.origin_of(key), key, value, problem, allowed);
        if self.sets.iter().any(|set| set.covers(key)) {
            if let ConfigError::Invalid(invalid) = &mut e {
                invalid.applied_to = Some(self.path.display().to_string());
            }
        } else if let Ok(doc) = DeTable::parse(&self.file_text) {
            locate_in_file(&mut e, doc.get_ref(), &self.file_text);
        }
        e
    }

    /// Applies command-line overrides, validated like the file's keys. Errors name the flag
    /// and what the file's key allows.
    pub fn with_overrides(
        mut self,
        overrides: &ConfigOverrides,
    ) -> Result<DaemonConfig, ConfigError> {
        let nothing = toml::Table::new();
        let check = Check {
            origin: "command line",
            doc: &nothing,
        };
        if let Some(name) = &overrides.robot_name {
            let name = check.name_of("--robot-name", &keys::ROBOT_NAME.kind, name)?;
            self.overrides.push(format!("robot_name={name}"));
            self.robot_name = name;
        }
        if let Some(controller) = &overrides.controller {
            self.controller =
                check.choice_of("--controller", &keys::CONTROLLER.kind, controller)?;
            self.overrides.push(format!("controller={controller}"));
        }
        if let Some(gains) = &overrides.gains {
            if gains.as_os_str().is_empty() {
                return Err(check.error(
                    "--gains",
                    Some("\"\"".to_string()),
                    ConfigProblem::Malformed,
                    keys::allowed(keys::GAINS.name),
                ));
            }
            self.overrides.push(format!("gains={}", gains.display()));
            self.gains = gains.clone();
        }
        Ok(self)
    }

    /// A stable 64-bit FNV-1a hash of what this run is configured by: the config file's bytes,
    /// the robot model file's bytes, the gains file's bytes, and any command-line overrides.
    /// FNV rather than std's `DefaultHasher`, whose values may change between Rust releases:
    /// the hash goes into telemetry and records, to be compared across runs and machines.
    /// Reads the robot and gains files now, so a missing one is an error here.
    pub fn config_hash(&self) -> Result<u64, ConfigError> {
        let mut hasher = FnvHasher::with_key(self.file_hash);
        for file in [&self.robot_model, &self.gains] {
            hash_part(&mut hasher, read_text(file)?.as_bytes());
        }
        for o in &self.overrides {
            hash_part(&mut hasher, o.as_bytes());
        }
        Ok(hasher.finish())
    }

    /// The directory relative paths in the file are resolved against.
    pub fn config_dir(&self) -> PathBuf {
        config_dir(&self.path)
    }
}

fn config_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir.to_path_buf(),
        _ => PathBuf::from("."),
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
