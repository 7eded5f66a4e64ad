//! The kinds of config keys ([`Int`], [`Float`], [`Choice`], …) and what each one tells the
//! rest of the module: the words for what it allows, its default and its TOML type. The keys
//! themselves are in [`super::keys`].

use std::fmt::{self, Write as _};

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

impl<K: Copy> Key<K> {
    /// A key the shipped file sets to its default.
    pub const fn new(name: &'static str, kind: K, doc: &'static str) -> Key<K> {
        Key {
            name,
            doc,
            kind,
            shipped: Shipped::Default,
        }
    }

    /// The key, set in the shipped file as `shipped` says.
    pub const fn shipped(self, shipped: Shipped) -> Key<K> {
        Key { shipped, ..self }
    }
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
    /// An integer in `min..=max` that may be absent (see [`Int::or`] for a default).
    pub const fn new(min: i64, max: i64) -> Int {
        Int {
            min,
            max,
            default: None,
            cross: None,
        }
    }

    /// With a default.
    pub const fn or(self, default: i64) -> Int {
        Int {
            default: Some(default),
            ..self
        }
    }

    /// With a constraint against another key.
    pub const fn cross(self, cross: Cross) -> Int {
        Int {
            cross: Some(cross),
            ..self
        }
    }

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
    /// A required float in `range` (see [`Float::or`] for a default).
    pub const fn new(range: Interval) -> Float {
        Float {
            range,
            default: None,
            cross: None,
        }
    }

    /// With a default.
    pub const fn or(self, default: f64) -> Float {
        Float {
            default: Some(default),
            ..self
        }
    }

    /// With a constraint against another key.
    pub const fn cross(self, cross: Cross) -> Float {
        Float {
            cross: Some(cross),
            ..self
        }
    }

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
    pub(super) fn meaning(self) -> &'static str {
        match self {
            TrajectoryKind::Hold => "constant",
            TrajectoryKind::Step => "initial before at_s, final from at_s on",
            TrajectoryKind::Ramp => "initial, then initial + rate_per_s * (t - start_s)",
            TrajectoryKind::Sine => "offset + amplitude * sin(2 pi frequency_hz t + phase_rad)",
        }
    }
}
