//! Every key of `config/balanced.toml`, defined once: dotted name, type, default, range or
//! choices, and documentation.
//!
//! Validation ([`super::validate`]) reads the range and default from here, the errors' "allowed
//! …" text is [`KeyKind::allowed`] of the same entry, and the shipped file is
//! [`render_documented_config`] of this table (a test holds the two byte for byte), so the four
//! places a key used to be described cannot disagree. A constraint between two keys (the stale
//! limit against the rate, `x_max_m` against `x_min_m`, …) is a [`Cross`] in the entry: its text
//! is here, its check is explicit in validation, where both values are known.

use std::fmt::{self, Write as _};

use balance_control::ControllerKind;

use super::{SampleClock, Trigger, WaitStrategy};

/// One key: its dotted name, what it means and how the shipped file sets it, and its kind
/// (type, range, default).
#[derive(Debug)]
pub struct Key<K: 'static> {
    /// Dotted name, e.g. `loop.rate_hz`; `reference.*.` for a trajectory parameter of either
    /// axis.
    pub name: &'static str,
    /// What the key means and why, in sentences. The allowed values and the default are not
    /// written here: they are appended from `kind`. A line that starts with a space is kept as
    /// it is (a list, an example); the others are wrapped.
    pub doc: &'static str,
    /// Type, range and default.
    pub kind: K,
    /// How the shipped file sets the key.
    pub shipped: Shipped,
}

/// How `config/balanced.toml` sets a key.
#[derive(Debug, Clone, Copy)]
pub enum Shipped {
    /// The default, written out.
    Default,
    /// This TOML value (for a required key, or where the simulator wants other than the
    /// default).
    Value(&'static str),
    /// A commented-out example of this TOML value (an optional key left absent).
    Example(&'static str),
}

/// The TOML type a key's value must have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TomlType {
    Integer,
    /// A float or an integer (`20` means `20.0`).
    Float,
    Boolean,
    String,
}

impl TomlType {
    /// The type's name in errors.
    pub fn describe(self) -> &'static str {
        match self {
            TomlType::Integer => "an integer",
            TomlType::Float => "a number",
            TomlType::Boolean => "a boolean",
            TomlType::String => "a string",
        }
    }

    /// Whether `value` is of this type.
    pub fn admits(self, value: &toml::Value) -> bool {
        matches!(
            (self, value),
            (TomlType::Integer, toml::Value::Integer(_))
                | (
                    TomlType::Float,
                    toml::Value::Float(_) | toml::Value::Integer(_)
                )
                | (TomlType::Boolean, toml::Value::Boolean(_))
                | (TomlType::String, toml::Value::String(_))
        )
    }
}

/// What a kind of key tells the rest of the module: the words for what it allows, its
/// default, and its TOML type.
pub trait KeyKind {
    /// What is allowed, as errors and the documented file say it, e.g. `1..=99`.
    fn allowed(&self) -> String;
    /// The default as TOML, or `None` for a key that is required or may be absent.
    fn default_toml(&self) -> Option<String>;
    /// The default as the documentation says it (`20`, not `20.0`).
    fn default_text(&self) -> Option<String> {
        self.default_toml()
    }
    /// Whether the key must be given ([`default_toml`](KeyKind::default_toml) `None` and
    /// absence not allowed).
    fn required(&self) -> bool;
    /// The TOML type of the value.
    fn toml_type(&self) -> TomlType;
}

/// A key whose kind is not known statically: what the shape check and the renderer need.
pub trait AnyKey: Sync {
    fn name(&self) -> &'static str;
    fn doc(&self) -> &'static str;
    fn shipped(&self) -> Shipped;
    fn kind(&self) -> &dyn KeyKind;
}

impl<K: KeyKind + Sync> AnyKey for Key<K> {
    fn name(&self) -> &'static str {
        self.name
    }
    fn doc(&self) -> &'static str {
        self.doc
    }
    fn shipped(&self) -> Shipped {
        self.shipped
    }
    fn kind(&self) -> &dyn KeyKind {
        &self.kind
    }
}

/// A constraint that involves another key; checked in validation once both are known.
#[derive(Debug, Clone, Copy)]
pub enum Cross {
    /// At least `periods` control periods of the rate key `of`, in ms.
    AtLeastPeriods { periods: u32, of: &'static str },
    /// Greater than the key.
    Above(&'static str),
    /// Less than the key.
    Below(&'static str),
    /// At most half of the key (a frequency against the sampling rate, Nyquist).
    UpToHalf(&'static str),
}

impl fmt::Display for Cross {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Cross::AtLeastPeriods { periods, of } => {
                write!(f, "at least {periods} periods of {of}")
            }
            Cross::Above(key) => write!(f, "> {key}"),
            Cross::Below(key) => write!(f, "< {key}"),
            Cross::UpToHalf(key) => write!(f, "<= {key}/2"),
        }
    }
}

/// An integer in `min..=max`.
#[derive(Debug, Clone, Copy)]
pub struct Int {
    pub min: i64,
    pub max: i64,
    /// `None`: the key may be absent, and absence means something (see its doc).
    pub default: Option<i64>,
    pub cross: Option<Cross>,
}

impl Int {
    /// The allowed text once the other key of [`Int::cross`] is known: `other` is its value.
    pub fn allowed_given(&self, other: f64) -> String {
        let range = format!("{}..={}", self.min, self.max);
        match self.cross {
            Some(Cross::AtLeastPeriods { periods, of }) => format!(
                "at least {periods} periods of {of} = {other}, i.e. >= {} ms, and {range}",
                f64::from(periods) * 1000.0 / other
            ),
            Some(cross) => format!("{range}, and {cross} ({other})"),
            None => range,
        }
    }
}

impl KeyKind for Int {
    fn allowed(&self) -> String {
        let mut text = format!("{}..={}", self.min, self.max);
        if let Some(cross) = self.cross {
            let _ = write!(text, ", and {cross}");
        }
        if self.default.is_none() {
            text.push_str(", or absent");
        }
        text
    }
    fn default_toml(&self) -> Option<String> {
        self.default.map(|v| v.to_string())
    }
    fn required(&self) -> bool {
        false
    }
    fn toml_type(&self) -> TomlType {
        TomlType::Integer
    }
}

/// The finite numbers a float key admits.
#[derive(Debug, Clone, Copy)]
pub enum Interval {
    /// Any finite number.
    Finite,
    /// `v >= lo`.
    AtLeast(f64),
    /// `lo <= v <= hi`.
    Closed(f64, f64),
    /// `lo < v <= hi`.
    AboveUpTo(f64, f64),
    /// `lo < v < hi`.
    Open(f64, f64),
}

impl Interval {
    /// Whether `v` (finite) lies in the interval.
    pub fn contains(self, v: f64) -> bool {
        match self {
            Interval::Finite => true,
            Interval::AtLeast(lo) => v >= lo,
            Interval::Closed(lo, hi) => lo <= v && v <= hi,
            Interval::AboveUpTo(lo, hi) => lo < v && v <= hi,
            Interval::Open(lo, hi) => lo < v && v < hi,
        }
    }
}

impl fmt::Display for Interval {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Interval::Finite => f.write_str("a finite number"),
            Interval::AtLeast(lo) => write!(f, "a finite number >= {lo}"),
            Interval::Closed(lo, hi) => write!(f, "{lo}..={hi}"),
            Interval::AboveUpTo(lo, hi) => write!(f, "{lo} < v <= {hi}"),
            Interval::Open(lo, hi) => write!(f, "{lo} < v < {hi}"),
        }
    }
}

/// A finite float.
#[derive(Debug, Clone, Copy)]
pub struct Float {
    pub range: Interval,
    /// `None`: required (the trajectory parameters of the chosen kind).
    pub default: Option<f64>,
    pub cross: Option<Cross>,
}

impl Float {
    /// The allowed text once the other key of [`Float::cross`] is known: `other` is its value.
    pub fn allowed_given(&self, other: f64) -> String {
        match (self.range, self.cross) {
            (Interval::AtLeast(lo), Some(Cross::UpToHalf(of))) => {
                format!("{lo}..={} (half of {of} = {other})", other / 2.0)
            }
            (range, Some(cross)) => format!("{range}, and {cross} ({other})"),
            (range, None) => range.to_string(),
        }
    }
}

impl KeyKind for Float {
    fn allowed(&self) -> String {
        match (self.range, self.cross) {
            (Interval::AtLeast(lo), Some(Cross::UpToHalf(of))) => format!("{lo}..={of}/2"),
            (range, Some(cross)) => format!("{range}, and {cross}"),
            (range, None) => range.to_string(),
        }
    }
    fn default_toml(&self) -> Option<String> {
        // Debug keeps the decimal point, so that the file says 20.0 (a float), not 20.
        self.default.map(|v| format!("{v:?}"))
    }
    fn default_text(&self) -> Option<String> {
        self.default.map(|v| v.to_string())
    }
    fn required(&self) -> bool {
        self.default.is_none()
    }
    fn toml_type(&self) -> TomlType {
        TomlType::Float
    }
}

/// `true` or `false`.
#[derive(Debug, Clone, Copy)]
pub struct Bool {
    pub default: bool,
}

impl KeyKind for Bool {
    fn allowed(&self) -> String {
        "true or false".to_string()
    }
    fn default_toml(&self) -> Option<String> {
        Some(self.default.to_string())
    }
    fn required(&self) -> bool {
        false
    }
    fn toml_type(&self) -> TomlType {
        TomlType::Boolean
    }
}

/// One of a few strings, each naming a value of `T`.
#[derive(Debug, Clone, Copy)]
pub struct Choice<T: 'static> {
    pub choices: &'static [(&'static str, T)],
    /// `None`: required.
    pub default: Option<T>,
}

impl<T: Copy + PartialEq> Choice<T> {
    /// The value `name` spells.
    pub fn find(&self, name: &str) -> Option<T> {
        self.choices
            .iter()
            .find(|(n, _)| *n == name)
            .map(|&(_, value)| value)
    }

    /// How `value` is spelt.
    pub fn name_of(&self, value: T) -> Option<&'static str> {
        self.choices
            .iter()
            .find(|(_, v)| *v == value)
            .map(|&(name, _)| name)
    }
}

impl<T: Copy + PartialEq + Sync> KeyKind for Choice<T> {
    fn allowed(&self) -> String {
        let quoted: Vec<String> = self.choices.iter().map(|(n, _)| format!("{n:?}")).collect();
        match quoted.split_last() {
            Some((last, [])) => last.clone(),
            Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
            None => String::new(),
        }
    }
    fn default_toml(&self) -> Option<String> {
        self.default
            .and_then(|d| self.name_of(d))
            .map(|n| format!("{n:?}"))
    }
    fn required(&self) -> bool {
        self.default.is_none()
    }
    fn toml_type(&self) -> TomlType {
        TomlType::String
    }
}

/// A name: 1 to `max_len` characters of `[A-Za-z0-9_-]` and `extra`.
#[derive(Debug, Clone, Copy)]
pub struct Name {
    pub max_len: usize,
    /// Characters allowed besides `[A-Za-z0-9_-]`.
    pub extra: &'static str,
    /// `None`: required.
    pub default: Option<&'static str>,
}

impl Name {
    /// Whether `value` is such a name.
    pub fn admits(&self, value: &str) -> bool {
        !value.is_empty()
            && value.chars().count() <= self.max_len
            && value.chars().all(|c| {
                c.is_ascii_alphanumeric() || c == '_' || c == '-' || self.extra.contains(c)
            })
    }
}

impl KeyKind for Name {
    fn allowed(&self) -> String {
        format!(
            "1 to {} characters of [A-Za-z0-9_{}-]",
            self.max_len, self.extra
        )
    }
    fn default_toml(&self) -> Option<String> {
        self.default.map(|d| format!("{d:?}"))
    }
    fn required(&self) -> bool {
        self.default.is_none()
    }
    fn toml_type(&self) -> TomlType {
        TomlType::String
    }
}

/// A required path to a file, resolved against the config file's directory.
#[derive(Debug, Clone, Copy)]
pub struct FilePath {
    /// What the file is, e.g. `the robot model TOML`.
    pub what: &'static str,
}

impl KeyKind for FilePath {
    fn allowed(&self) -> String {
        format!("a non-empty path to {}", self.what)
    }
    fn default_toml(&self) -> Option<String> {
        None
    }
    fn required(&self) -> bool {
        true
    }
    fn toml_type(&self) -> TomlType {
        TomlType::String
    }
}

/// An absolute path, or absent.
#[derive(Debug, Clone, Copy)]
pub struct AbsolutePath;

impl KeyKind for AbsolutePath {
    fn allowed(&self) -> String {
        "an absolute path, or absent".to_string()
    }
    fn default_toml(&self) -> Option<String> {
        None
    }
    fn required(&self) -> bool {
        false
    }
    fn toml_type(&self) -> TomlType {
        TomlType::String
    }
}

/// A table of the file, with the text that introduces it.
#[derive(Debug)]
pub struct TableSpec {
    /// Dotted name, e.g. `loop`, `reference.x`.
    pub name: &'static str,
    /// The comment above the table's header (may be empty).
    pub doc: &'static str,
}

/// The kinds of reference trajectory and the parameters each takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrajectoryKind {
    Hold,
    Step,
    Ramp,
    Sine,
}

impl TrajectoryKind {
    /// The parameters of this kind, in the order the documentation lists them; a parameter
    /// of another kind is an error.
    pub fn params(self) -> &'static [&'static str] {
        match self {
            TrajectoryKind::Hold => &["value"],
            TrajectoryKind::Step => &["initial", "final", "at_s"],
            TrajectoryKind::Ramp => &["initial", "rate_per_s", "start_s"],
            TrajectoryKind::Sine => &["offset", "amplitude", "frequency_hz", "phase_rad"],
        }
    }

    /// What the trajectory is, for the documented file.
    fn meaning(self) -> &'static str {
        match self {
            TrajectoryKind::Hold => "constant",
            TrajectoryKind::Step => "initial before at_s, final from at_s on",
            TrajectoryKind::Ramp => "initial, then initial + rate_per_s * (t - start_s)",
            TrajectoryKind::Sine => "offset + amplitude * sin(2 pi frequency_hz t + phase_rad)",
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The keys.

pub const ROBOT_NAME: Key<Name> = Key {
    name: "robot_name",
    doc: "Name of the robot instance; part of every iceoryx2 service name, so the daemon and \
          its plant or driver must agree on it.",
    kind: Name {
        max_len: 64,
        extra: "",
        default: None,
    },
    shipped: Shipped::Value("\"sim\""),
};

pub const ROBOT_MODEL: Key<FilePath> = Key {
    name: "robot_model",
    doc: "Robot model (masses, inertias, geometry, motor constants) as TOML, relative to this \
          file's directory.",
    kind: FilePath {
        what: "the robot model TOML",
    },
    shipped: Shipped::Value("\"robot.toml\""),
};

pub const CONTROLLER: Key<Choice<ControllerKind>> = Key {
    name: "controller",
    doc: "Control law: \"ahsmc\" (adaptive hierarchical sliding mode, RBF-estimated dynamics), \
          \"hsmc\" (hierarchical sliding mode on the nominal model) or \"lqr\".",
    kind: Choice {
        choices: &[
            ("ahsmc", ControllerKind::Ahsmc),
            ("hsmc", ControllerKind::Hsmc),
            ("lqr", ControllerKind::Lqr),
        ],
        default: None,
    },
    shipped: Shipped::Value("\"ahsmc\""),
};

pub const GAINS: Key<FilePath> = Key {
    name: "gains",
    doc: "Gains of the chosen controller as TOML, relative to this file's directory.",
    kind: FilePath {
        what: "the gains TOML",
    },
    shipped: Shipped::Value("\"gains/default.toml\""),
};

pub const AUTO_ARM: Key<Bool> = Key {
    name: "auto_arm",
    doc: "Arm the controller by itself once the robot is upright (|theta| < \
          limits.arm_angle_deg) instead of waiting for an arm request. True here so the \
          simulator balances out of the box.",
    kind: Bool { default: false },
    shipped: Shipped::Value("true"),
};

pub const RATE_HZ: Key<Int> = Key {
    name: "loop.rate_hz",
    doc: "Control rate, Hz: the period expected between state samples (on-state trigger) or \
          the timer period (periodic trigger).",
    kind: Int {
        min: 10,
        max: 20_000,
        default: Some(1000),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const TRIGGER: Key<Choice<Trigger>> = Key {
    name: "loop.trigger",
    doc: "What starts a cycle: \"on-state\" (every new state sample) or \"periodic\" (a timer \
          at rate_hz that uses the newest sample).",
    kind: Choice {
        choices: &[
            ("on-state", Trigger::OnState),
            ("periodic", Trigger::Periodic),
        ],
        default: Some(Trigger::OnState),
    },
    shipped: Shipped::Default,
};

pub const WAIT: Key<Choice<WaitStrategy>> = Key {
    name: "loop.wait",
    doc: "How the control thread waits: \"event\" (sleeps on an iceoryx2 event; ~30 us \
          wake-up), \"spin\" (busy-polls; ~1 us, burns a core, and needs \
          kernel.sched_rt_runtime_us = -1 or the kernel stops the thread for 50 ms every \
          second) or \"hybrid\" (learns the sample period and phase, sleeps on the timer until \
          a guard before the predicted arrival, spins for the sample, and falls back to the \
          event when it is late: spin-like latency at a fraction of a core).",
    kind: Choice {
        choices: &[
            ("event", WaitStrategy::Event),
            ("spin", WaitStrategy::Spin),
            ("hybrid", WaitStrategy::Hybrid),
        ],
        default: Some(WaitStrategy::Event),
    },
    shipped: Shipped::Default,
};

pub const HYBRID_GUARD_US: Key<Int> = Key {
    name: "loop.hybrid_guard_us",
    doc: "Hybrid only: the smallest guard before the predicted arrival at which the sleep \
          ends, us.",
    kind: Int {
        min: 0,
        max: 10_000,
        default: Some(50),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const HYBRID_WINDOW_US: Key<Int> = Key {
    name: "loop.hybrid_window_us",
    doc: "Hybrid only: the smallest spin window after the predicted arrival, us.",
    kind: Int {
        min: 1,
        max: 10_000,
        default: Some(100),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const HYBRID_ADAPT: Key<Bool> = Key {
    name: "loop.hybrid_adapt",
    doc: "Hybrid only: whether guard and window grow with the observed arrival jitter and \
          timer lateness.",
    kind: Bool { default: true },
    shipped: Shipped::Default,
};

pub const HYBRID_MAX_SPIN_DUTY: Key<Float> = Key {
    name: "loop.hybrid_max_spin_duty",
    doc: "Hybrid only: the largest share of one core the hybrid wait may spend spinning. When \
          the spin window the observed jitter asks for would exceed it, the hybrid wait sleeps \
          on the event instead, and counts the fallback in telemetry.",
    kind: Float {
        range: Interval::AboveUpTo(0.0, 1.0),
        default: Some(0.1),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const DEADLINE_BUDGET_US: Key<Int> = Key {
    name: "loop.deadline_budget_us",
    doc: "Latency budget from state stamp to published command, us; a cycle over it counts as \
          a deadline miss.",
    kind: Int {
        min: 1,
        max: 1_000_000,
        default: Some(500),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const STALE_LIMIT_MS: Key<Int> = Key {
    name: "loop.stale_limit_ms",
    doc: "Stale limit, ms: a sample older than this (by the daemon's CLOCK_MONOTONIC) is \
          rejected, and no valid sample for this long stops the robot (SafeStop, zero \
          current). Why 20: the motor driver's own command watchdog is 20 ms, so the daemon \
          gives up no sooner than the driver would; a single late sample (a host stall of a \
          few ms) must not cut the motors of a robot that is standing, which then leans past \
          arm_angle_deg and can no longer be re-armed; and the body falls from the arm angle \
          in a few hundred ms, so 20 ms on the last command is recoverable. Two periods at \
          least, so that one sample a period late is not already stale. (This replaced \
          stale_limit_periods: 3 periods at 1000 Hz were 3 ms, which one late sample \
          exceeded.)",
    kind: Int {
        min: 1,
        max: 1000,
        default: Some(20),
        cross: Some(Cross::AtLeastPeriods {
            periods: 2,
            of: "loop.rate_hz",
        }),
    },
    shipped: Shipped::Default,
};

pub const EVENT_TIMEOUT_MS: Key<Int> = Key {
    name: "loop.event_timeout_ms",
    doc: "Longest wait for a state sample before the cycle times out and the loop checks its \
          health, ms. With clock = \"simulated\" it is also the stale limit (a silence of this \
          long, on the wall clock).",
    kind: Int {
        min: 1,
        max: 10_000,
        default: Some(100),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const CLOCK: Key<Choice<SampleClock>> = Key {
    name: "loop.clock",
    doc: "Whose clock the samples' stamps are on. The clock is this configuration, never the \
          sample's choice: a sample that claims the other clock is rejected.\n  \
          \"monotonic\": the driver stamps on CLOCK_MONOTONIC, shared with the daemon. Samples \
          with the\n               simulated-clock flag are rejected, and staleness is judged \
          on the daemon's own\n               CLOCK_MONOTONIC against stale_limit_ms. Every \
          real robot and realtime run.\n  \
          \"simulated\": lockstep runs (balance-plant --mode lockstep), whose stamps are \
          simulation\n               time. Samples must carry the simulated-clock flag, and \
          staleness is a\n               wall-clock silence of event_timeout_ms. Start such a \
          daemon with\n               --set loop.clock=simulated.",
    kind: Choice {
        choices: &[
            ("monotonic", SampleClock::Monotonic),
            ("simulated", SampleClock::Simulated),
        ],
        default: Some(SampleClock::Monotonic),
    },
    shipped: Shipped::Default,
};

pub const CPU: Key<Int> = Key {
    name: "rt.cpu",
    doc: "CPU to pin the control thread to (ideally an isolated core); absent leaves the \
          affinity alone.",
    kind: Int {
        min: 0,
        max: 1023,
        default: None,
        cross: None,
    },
    shipped: Shipped::Example("1"),
};

pub const PRIORITY: Key<Int> = Key {
    name: "rt.priority",
    doc: "SCHED_FIFO priority of the control thread.",
    kind: Int {
        min: 1,
        max: 99,
        default: Some(80),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const LOCK_MEMORY: Key<Bool> = Key {
    name: "rt.lock_memory",
    doc: "mlockall(MCL_CURRENT | MCL_FUTURE) so that no page fault reaches the control loop.",
    kind: Bool { default: true },
    shipped: Shipped::Default,
};

pub const HOLD_DMA_LATENCY: Key<Bool> = Key {
    name: "rt.hold_dma_latency",
    doc: "Hold /dev/cpu_dma_latency at 0 us: idle CPUs stay out of deep C-states, roughly \
          halving event wake-up latency at the cost of power.",
    kind: Bool { default: false },
    shipped: Shipped::Default,
};

pub const REQUIRED: Key<Bool> = Key {
    name: "rt.required",
    doc: "Exit (non-zero) if any configured real-time step fails, instead of running degraded.",
    kind: Bool { default: false },
    shipped: Shipped::Default,
};

pub const I_MAX_A: Key<Float> = Key {
    name: "limits.i_max_a",
    doc: "Largest wheel current commanded, A; commands are clamped to +-i_max_a.",
    kind: Float {
        range: Interval::AboveUpTo(0.0, 100.0),
        default: Some(20.0),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const FALL_ANGLE_DEG: Key<Float> = Key {
    name: "limits.fall_angle_deg",
    doc: "Tilt beyond which the robot is considered fallen and the motors are cut, degrees.",
    kind: Float {
        range: Interval::Open(0.0, 90.0),
        default: Some(30.0),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const ARM_ANGLE_DEG: Key<Float> = Key {
    name: "limits.arm_angle_deg",
    doc: "Tilt below which the controller may arm, degrees.",
    kind: Float {
        range: Interval::Open(0.0, 90.0),
        default: Some(5.0),
        cross: Some(Cross::Below("limits.fall_angle_deg")),
    },
    shipped: Shipped::Default,
};

pub const SLEW_A_PER_MS: Key<Float> = Key {
    name: "limits.slew_a_per_ms",
    doc: "Largest change of a wheel current from one command to the next while balancing, A \
          per ms of control period (a soft start for the gearbox). Cutting the current is \
          never slowed down.",
    kind: Float {
        range: Interval::AboveUpTo(0.0, 1000.0),
        default: Some(10.0),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const CONSECUTIVE_REJECTIONS: Key<Int> = Key {
    name: "limits.consecutive_rejections",
    doc: "This many rejected state samples in a row while balancing stop the robot (SafeStop).",
    kind: Int {
        min: 1,
        max: 1000,
        default: Some(3),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const RESUME_WITHIN_MS: Key<Int> = Key {
    name: "limits.resume_within_ms",
    doc: "After a stale-sample stop (zero current) while balancing, samples of the same driver \
          session that come back within this silence resume balancing without a new arm, \
          keeping what the controller learned: a late sample must not drop a robot that was \
          standing. A longer silence or a new driver session needs an arm (or auto_arm). ms; \
          0 means always re-arm.",
    kind: Int {
        min: 0,
        max: 10_000,
        default: Some(100),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const X_MIN_M: Key<Float> = Key {
    name: "limits.x_min_m",
    doc: "Lower end of the position envelope, m. Every setpoint (and the reference below) must \
          stay in the envelope; a setpoint outside it is refused and counted. The position \
          reference is also held inside [x_min_m, x_max_m] at run time, because a ramp leaves \
          any range eventually.",
    kind: Float {
        range: Interval::Finite,
        default: Some(-100.0),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const X_MAX_M: Key<Float> = Key {
    name: "limits.x_max_m",
    doc: "Upper end of the position envelope, m.",
    kind: Float {
        range: Interval::Finite,
        default: Some(100.0),
        cross: Some(Cross::Above("limits.x_min_m")),
    },
    shipped: Shipped::Default,
};

pub const SPEED_MAX_M_S: Key<Float> = Key {
    name: "limits.speed_max_m_s",
    doc: "Largest forward speed a trajectory may ask for (ramp rate, sine peak), m/s.",
    kind: Float {
        range: Interval::AboveUpTo(0.0, 10.0),
        default: Some(1.0),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const YAW_RATE_MAX_RAD_S: Key<Float> = Key {
    name: "limits.yaw_rate_max_rad_s",
    doc: "Largest yaw rate a trajectory may ask for, rad/s.",
    kind: Float {
        range: Interval::AboveUpTo(0.0, 20.0),
        default: Some(2.0),
        cross: None,
    },
    shipped: Shipped::Default,
};

/// The largest |θ_d| of the reference and of every setpoint, rad: the file's bound on
/// `reference.theta_d_rad` and the setpoint envelope's `theta_d_max_rad` are this one number.
/// Inclusive in both, because a "largest" value is allowed (as `i_max_a` and `speed_max_m_s`
/// are).
pub const THETA_D_MAX_RAD: f64 = 0.5;

pub const THETA_D_RAD: Key<Float> = Key {
    name: "reference.theta_d_rad",
    doc: "Commanded body pitch, rad; setpoints are held to the same bound.",
    kind: Float {
        range: Interval::Closed(-THETA_D_MAX_RAD, THETA_D_MAX_RAD),
        default: Some(0.0),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const TELEMETRY_RATE_HZ: Key<Float> = Key {
    name: "telemetry.rate_hz",
    doc: "Rate of telemetry messages (status, statistics snapshot), Hz.",
    kind: Float {
        range: Interval::Closed(0.1, 1000.0),
        default: Some(10.0),
        cross: None,
    },
    shipped: Shipped::Default,
};

pub const ROOT_PATH: Key<AbsolutePath> = Key {
    name: "ipc.root_path",
    doc: "iceoryx2 root path (where its service and node files live); separates daemon \
          instances. Absent uses iceoryx2's default.",
    kind: AbsolutePath,
    shipped: Shipped::Example("\"/tmp/iceoryx2\""),
};

pub const PREFIX: Key<Name> = Key {
    name: "ipc.prefix",
    doc: "Prefix of iceoryx2's shared-memory and file names; instances with different \
          prefixes do not see each other.",
    kind: Name {
        max_len: 32,
        extra: ".",
        default: Some("iox2_"),
    },
    shipped: Shipped::Default,
};

/// Every key outside the trajectory tables, in the order of the documented file.
pub const KEYS: &[&dyn AnyKey] = &[
    &ROBOT_NAME,
    &ROBOT_MODEL,
    &CONTROLLER,
    &GAINS,
    &AUTO_ARM,
    &RATE_HZ,
    &TRIGGER,
    &WAIT,
    &HYBRID_GUARD_US,
    &HYBRID_WINDOW_US,
    &HYBRID_ADAPT,
    &HYBRID_MAX_SPIN_DUTY,
    &DEADLINE_BUDGET_US,
    &STALE_LIMIT_MS,
    &EVENT_TIMEOUT_MS,
    &CLOCK,
    &CPU,
    &PRIORITY,
    &LOCK_MEMORY,
    &HOLD_DMA_LATENCY,
    &REQUIRED,
    &I_MAX_A,
    &FALL_ANGLE_DEG,
    &ARM_ANGLE_DEG,
    &SLEW_A_PER_MS,
    &CONSECUTIVE_REJECTIONS,
    &RESUME_WITHIN_MS,
    &X_MIN_M,
    &X_MAX_M,
    &SPEED_MAX_M_S,
    &YAW_RATE_MAX_RAD_S,
    &THETA_D_RAD,
    &TELEMETRY_RATE_HZ,
    &ROOT_PATH,
    &PREFIX,
];

// ---------------------------------------------------------------------------------------------
// The trajectory tables, `[reference.x]` and `[reference.psi]`: the same keys for both axes.

/// The axes that take a trajectory.
pub const TRAJECTORY_AXES: [&str; 2] = ["x", "psi"];

pub const TRAJECTORY_KIND: Key<Choice<TrajectoryKind>> = Key {
    name: "reference.*.kind",
    doc: "the kind of trajectory; its parameters are required, any other is an error",
    kind: Choice {
        choices: &[
            ("hold", TrajectoryKind::Hold),
            ("step", TrajectoryKind::Step),
            ("ramp", TrajectoryKind::Ramp),
            ("sine", TrajectoryKind::Sine),
        ],
        default: None,
    },
    shipped: Shipped::Default,
};

/// A parameter of some trajectory kind that any finite number may take.
const fn any_number(name: &'static str, doc: &'static str) -> Key<Float> {
    Key {
        name,
        doc,
        kind: Float {
            range: Interval::Finite,
            default: None,
            cross: None,
        },
        shipped: Shipped::Default,
    }
}

/// A time since the reference starts, s.
const fn time_s(name: &'static str, doc: &'static str) -> Key<Float> {
    Key {
        name,
        doc,
        kind: Float {
            range: Interval::AtLeast(0.0),
            default: None,
            cross: None,
        },
        shipped: Shipped::Default,
    }
}

pub const VALUE: Key<Float> = any_number("reference.*.value", "the constant");
pub const INITIAL: Key<Float> = any_number("reference.*.initial", "the value at the start");
pub const FINAL: Key<Float> = any_number("reference.*.final", "the value after the step");
pub const AT_S: Key<Float> = time_s("reference.*.at_s", "when the step happens, s");
pub const RATE_PER_S: Key<Float> = any_number("reference.*.rate_per_s", "slope, per s");
pub const START_S: Key<Float> = time_s("reference.*.start_s", "when the ramp starts, s");
pub const OFFSET: Key<Float> = any_number("reference.*.offset", "the sine's mean");
pub const AMPLITUDE: Key<Float> = any_number("reference.*.amplitude", "the sine's amplitude");
pub const FREQUENCY_HZ: Key<Float> = Key {
    name: "reference.*.frequency_hz",
    doc: "the sine's frequency, Hz",
    kind: Float {
        range: Interval::AtLeast(0.0),
        default: None,
        cross: Some(Cross::UpToHalf("loop.rate_hz")),
    },
    shipped: Shipped::Default,
};
pub const PHASE_RAD: Key<Float> = any_number("reference.*.phase_rad", "the sine's phase, rad");

/// The parameters of every trajectory kind, by the name the file gives them.
pub const TRAJECTORY_PARAMS: [(&str, &Key<Float>); 10] = [
    ("value", &VALUE),
    ("initial", &INITIAL),
    ("final", &FINAL),
    ("at_s", &AT_S),
    ("rate_per_s", &RATE_PER_S),
    ("start_s", &START_S),
    ("offset", &OFFSET),
    ("amplitude", &AMPLITUDE),
    ("frequency_hz", &FREQUENCY_HZ),
    ("phase_rad", &PHASE_RAD),
];

/// Every table of the file, in the order of the documented file, each with the comment above
/// its header.
pub const TABLES: &[TableSpec] = &[
    TableSpec {
        name: "loop",
        doc: "",
    },
    TableSpec {
        name: "rt",
        doc: "",
    },
    TableSpec {
        name: "limits",
        doc: "",
    },
    TableSpec {
        name: "reference",
        doc: "Reference trajectory used until a setpoint arrives. Each axis, [reference.x] and \
              [reference.psi], is a table with a `kind` and the parameters of that kind; both \
              default to hold 0. Times are seconds since the reference starts.",
    },
    TableSpec {
        name: "reference.x",
        doc: "Forward position x, m (rate_per_s in m/s).",
    },
    TableSpec {
        name: "reference.psi",
        doc: "Heading psi, rad (rate_per_s in rad/s).",
    },
    TableSpec {
        name: "telemetry",
        doc: "",
    },
    TableSpec {
        name: "ipc",
        doc: "",
    },
];

/// A trajectory as the shipped file sets it.
struct ShippedTrajectory {
    axis: &'static str,
    kind: &'static str,
    /// `(parameter, TOML value)`.
    params: &'static [(&'static str, &'static str)],
}

/// The trajectories of the shipped file: a step forward and a gentle sine of the heading, so
/// that a simulator run shows both axes tracking.
const SHIPPED_TRAJECTORIES: [ShippedTrajectory; 2] = [
    ShippedTrajectory {
        axis: "x",
        kind: "step",
        params: &[("initial", "0.0"), ("final", "1.0"), ("at_s", "0.0")],
    },
    ShippedTrajectory {
        axis: "psi",
        kind: "sine",
        params: &[
            ("offset", "0.0"),
            ("amplitude", "0.1"),
            ("frequency_hz", "1.0"),
            ("phase_rad", "0.0"),
        ],
    },
];

/// The keys that were replaced: `(old, new)`. An old file must not silently run on a default,
/// so the old key is an error that says what to write instead.
pub const REPLACED: [(&str, &str); 1] = [("loop.stale_limit_periods", "loop.stale_limit_ms")];

/// The key definition for a dotted name (a trajectory parameter of either axis included).
pub fn find(dotted: &str) -> Option<&'static dyn AnyKey> {
    if let Some(key) = KEYS.iter().find(|key| key.name() == dotted) {
        return Some(*key);
    }
    let (axis, param) = dotted.strip_prefix("reference.")?.split_once('.')?;
    if !TRAJECTORY_AXES.contains(&axis) {
        return None;
    }
    if param == "kind" {
        return Some(&TRAJECTORY_KIND);
    }
    TRAJECTORY_PARAMS
        .iter()
        .find(|(name, _)| *name == param)
        .map(|&(_, key)| key as &dyn AnyKey)
}

/// Whether `dotted` names a table of the file.
pub fn is_table(dotted: &str) -> bool {
    TABLES.iter().any(|table| table.name == dotted)
}

/// The names allowed directly inside the table `parent` (`""` for the top level), in the
/// documented order.
pub fn children(parent: &str) -> Vec<&'static str> {
    let inside = |dotted: &'static str| -> Option<&'static str> {
        if parent.is_empty() {
            (!dotted.contains('.')).then_some(dotted)
        } else {
            dotted
                .strip_prefix(parent)
                .and_then(|rest| rest.strip_prefix('.'))
                .filter(|rest| !rest.contains('.'))
        }
    };
    let mut names: Vec<&'static str> = KEYS.iter().filter_map(|key| inside(key.name())).collect();
    names.extend(TABLES.iter().filter_map(|table| inside(table.name)));
    let axis = parent
        .strip_prefix("reference.")
        .filter(|axis| TRAJECTORY_AXES.contains(axis));
    if axis.is_some() {
        names.push("kind");
        names.extend(TRAJECTORY_PARAMS.iter().map(|(name, _)| *name));
    }
    names
}

/// What a key or table allows, in the words of the error messages.
pub fn allowed(dotted: &str) -> String {
    match find(dotted) {
        Some(key) => key.kind().allowed(),
        None if is_table(dotted) => "a table".to_string(),
        None => "no such key".to_string(),
    }
}

// ---------------------------------------------------------------------------------------------
// The documented file.

/// The comment at the top of the documented file.
const HEADER: &str = "balanced daemon configuration.\n\
    \n\
    Every key is documented here once: what it is, its unit, its allowed values and its \
    default. Keys marked \"required\" have no default. Unknown keys are an error, so a typo \
    cannot silently fall back to a default. Relative paths are resolved against the directory \
    of this file. Any key can be overridden on the command line, validated exactly like this \
    file:\n  \
    balanced --config config/balanced.toml --set loop.clock=simulated --set rt.cpu=1\n\
    (VALUE is a TOML value, or a string when it is not one); `balanced --check-config FILE` \
    takes the same --set flags and runs every check the daemon runs at start.\n\
    \n\
    This file is generated from the key definitions in daemon/src/config/keys.rs (a test \
    compares the two); edit those and regenerate with\n  \
    BLESS=1 cargo test -p balanced --lib config::tests::the_shipped_file_is_the_documented_one";

/// Longest line of the documented file, characters.
const WIDTH: usize = 100;

/// Stands for a space the wrapping must not break at (inside `0 < v <= 100`); written as a
/// space. Not whitespace, so that `split_whitespace` keeps the words around it together.
const UNBROKEN_SPACE: char = '\u{1}';

/// Writes `text` as `#` comment lines: a line that starts with a space as it is, the others
/// wrapped at [`WIDTH`]; an empty line as a bare `#`.
fn comment(out: &mut String, text: &str) {
    for paragraph in text.split('\n') {
        if paragraph.is_empty() {
            out.push_str("#\n");
            continue;
        }
        if paragraph.starts_with(' ') {
            let _ = writeln!(out, "# {paragraph}");
            continue;
        }
        let mut line = String::from("#");
        for word in paragraph.split_whitespace() {
            if line.len() > 1 && line.len() + 1 + word.len() > WIDTH {
                let _ = writeln!(out, "{}", line.replace(UNBROKEN_SPACE, " "));
                line = String::from("#");
            }
            line.push(' ');
            line.push_str(word);
        }
        let _ = writeln!(out, "{}", line.replace(UNBROKEN_SPACE, " "));
    }
}

/// The sentence that follows a key's doc: whether it is required, what it allows, its default.
fn allowed_sentence(kind: &dyn KeyKind) -> String {
    let allowed = kind.allowed();
    // A short range reads as one term; a list of choices may break between them.
    let allowed = if allowed.len() <= 24 {
        allowed.replace(' ', &UNBROKEN_SPACE.to_string())
    } else {
        allowed
    };
    match kind.default_text() {
        _ if kind.required() => format!("Required; allowed: {allowed}."),
        Some(default) => format!("Allowed: {allowed}; default {default}."),
        None => format!("Allowed: {allowed} (the default)."),
    }
}

/// A key's comment and its line.
fn key_block(out: &mut String, key: &dyn AnyKey, leaf: &str) {
    let sentence = allowed_sentence(key.kind());
    let doc = key.doc();
    // A prose doc ends in the sentence; a doc that ends in a kept-as-is line gets it below.
    let text = if doc.rsplit('\n').next().is_some_and(|l| l.starts_with(' ')) {
        format!("{doc}\n{sentence}")
    } else {
        format!("{doc} {sentence}")
    };
    comment(out, &text);
    let line = match key.shipped() {
        Shipped::Default => key.kind().default_toml().map(|v| format!("{leaf} = {v}")),
        Shipped::Value(v) => Some(format!("{leaf} = {v}")),
        Shipped::Example(v) => Some(format!("# {leaf} = {v}")),
    };
    if let Some(line) = line {
        let _ = writeln!(out, "{line}");
    }
}

/// The comment of `[reference]`: the kinds and the parameters, from their definitions.
fn reference_doc(table_doc: &str) -> String {
    let mut text = format!("{table_doc}\n  kind: {}", TRAJECTORY_KIND.kind.allowed());
    for &(name, kind) in TRAJECTORY_KIND.kind.choices {
        let line = format!("    {name:?} ({}): ", kind.params().join(", "));
        // "# " and the line must fit in WIDTH; a long meaning goes on a line of its own.
        if 2 + line.len() + kind.meaning().len() <= WIDTH {
            let _ = write!(text, "\n{line}{}", kind.meaning());
        } else {
            let _ = write!(text, "\n{}\n        {}", line.trim_end(), kind.meaning());
        }
    }
    for (name, key) in TRAJECTORY_PARAMS {
        let _ = write!(
            text,
            "\n  {:<14}{}; {}",
            format!("{name}:"),
            key.doc,
            key.kind.allowed()
        );
    }
    text
}

/// `config/balanced.toml` as the key definitions document it: every key with its meaning,
/// allowed values and default, set as the shipped file sets it.
pub fn render_documented_config() -> String {
    let mut out = String::new();
    comment(&mut out, HEADER);
    for key in KEYS.iter().filter(|key| !key.name().contains('.')) {
        out.push('\n');
        key_block(&mut out, *key, key.name());
    }
    for table in TABLES {
        out.push('\n');
        if table.name == "reference" {
            comment(&mut out, &reference_doc(table.doc));
        } else if !table.doc.is_empty() {
            comment(&mut out, table.doc);
        }
        let _ = writeln!(out, "[{}]", table.name);
        let prefix = format!("{}.", table.name);
        for key in KEYS {
            if let Some(leaf) = key.name().strip_prefix(&prefix) {
                if !leaf.contains('.') {
                    key_block(&mut out, *key, leaf);
                }
            }
        }
        let axis = table.name.strip_prefix("reference.");
        if let Some(shipped) = SHIPPED_TRAJECTORIES.iter().find(|t| Some(t.axis) == axis) {
            let _ = writeln!(out, "kind = {:?}", shipped.kind);
            for (param, value) in shipped.params {
                let _ = writeln!(out, "{param} = {value}");
            }
        }
    }
    out
}
