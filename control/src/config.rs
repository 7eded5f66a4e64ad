//! Loaders for the robot model file and the gains file (feature `config`).
//!
//! Both files are flat TOML whose keys are the paper's symbols. They are read into a table and
//! taken key by key, so that every error can name the file, the key, the value and the allowed
//! range, and a key that is misspelt is an error rather than a silently ignored line.

use std::fmt;
use std::path::Path;
use std::string::{String, ToString};
use std::vec::Vec;

use crate::gains::{
    AhsmcGains, EstimateForm, GainSet, HsmcGains, LqrWeights, RbfLayout, ZeroDynamics,
};
use crate::hsmc::{validate_law, ControllerBuildError, SurfacePolicy};
use crate::lqr::Lqr;
use crate::robot::RobotParams;

/// What went wrong with a config file. `Display` always starts with the file.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    pub file: String,
    pub kind: ConfigErrorKind,
}

/// The kinds of config errors, each with what explains it.
#[derive(Debug, Clone, PartialEq)]
pub enum ConfigErrorKind {
    /// The file could not be read.
    Unreadable { reason: String },
    /// Not valid TOML.
    Syntax { message: String },
    /// A key this file does not have.
    UnknownKey { key: String, allowed: String },
    /// A required key is absent.
    MissingKey { key: String, expected: String },
    /// The value has the wrong type.
    WrongType {
        key: String,
        value: String,
        expected: String,
    },
    /// The value is outside its range.
    OutOfRange {
        key: String,
        value: String,
        allowed: String,
    },
    /// The values are each fine but the controller they make is not (e.g. unstable surface).
    Rejected { section: String, reason: String },
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let file = &self.file;
        match &self.kind {
            ConfigErrorKind::Unreadable { reason } => write!(f, "{file}: cannot read: {reason}"),
            ConfigErrorKind::Syntax { message } => {
                write!(f, "{file}: invalid TOML: {}", message.trim_end())
            }
            ConfigErrorKind::UnknownKey { key, allowed } => {
                write!(f, "{file}: unknown key `{key}`; allowed keys: {allowed}")
            }
            ConfigErrorKind::MissingKey { key, expected } => {
                write!(f, "{file}: missing key `{key}` ({expected})")
            }
            ConfigErrorKind::WrongType {
                key,
                value,
                expected,
            } => write!(
                f,
                "{file}: key `{key}` = {value} has the wrong type; expected {expected}"
            ),
            ConfigErrorKind::OutOfRange {
                key,
                value,
                allowed,
            } => write!(
                f,
                "{file}: key `{key}` = {value} is out of range; allowed {allowed}"
            ),
            ConfigErrorKind::Rejected { section, reason } => {
                write!(f, "{file}: [{section}] {reason}")
            }
        }
    }
}

impl std::error::Error for ConfigError {}

/// The allowed range of a number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Allowed {
    /// Finite and > 0.
    Positive,
    /// Finite and ≥ 0.
    NonNegative,
    /// Finite, lo ≤ v ≤ hi.
    Inclusive(f64, f64),
    /// Finite, lo < v < hi.
    Exclusive(f64, f64),
    /// Any finite number.
    Finite,
}

impl Allowed {
    pub fn contains(self, v: f64) -> bool {
        v.is_finite()
            && match self {
                Allowed::Positive => v > 0.0,
                Allowed::NonNegative => v >= 0.0,
                Allowed::Inclusive(lo, hi) => lo <= v && v <= hi,
                Allowed::Exclusive(lo, hi) => lo < v && v < hi,
                Allowed::Finite => true,
            }
    }
}

impl fmt::Display for Allowed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Allowed::Positive => f.write_str("finite and > 0"),
            Allowed::NonNegative => f.write_str("finite and >= 0"),
            Allowed::Inclusive(lo, hi) => write!(f, "{lo} <= value <= {hi}"),
            Allowed::Exclusive(lo, hi) => write!(f, "{lo} < value < {hi}"),
            Allowed::Finite => f.write_str("any finite number"),
        }
    }
}

/// One TOML table being taken apart key by key. Keys are removed as they are read, so that
/// [`TableReader::finish`] can reject whatever is left as unknown.
pub struct TableReader<'f> {
    file: &'f str,
    /// Dotted path of this table ("" at the top, "ahsmc.rbf" below).
    path: String,
    table: toml::Table,
    known: Vec<&'static str>,
}

impl<'f> TableReader<'f> {
    /// Parse `text` (the contents of `file`) as a TOML document.
    pub fn parse(file: &'f str, text: &str) -> Result<Self, ConfigError> {
        let table: toml::Table = text.parse().map_err(|err: toml::de::Error| ConfigError {
            file: file.to_string(),
            kind: ConfigErrorKind::Syntax {
                message: err.to_string(),
            },
        })?;
        Ok(TableReader::from_table(file, table))
    }

    /// The top table of `file`, already parsed (a caller that words syntax errors its own way).
    pub fn from_table(file: &'f str, table: toml::Table) -> Self {
        TableReader {
            file,
            path: String::new(),
            table,
            known: Vec::new(),
        }
    }

    /// The dotted key of `key` in this table.
    pub fn key_path(&self, key: &str) -> String {
        if self.path.is_empty() {
            key.to_string()
        } else {
            format!("{}.{key}", self.path)
        }
    }

    /// An error about this file.
    pub fn error(&self, kind: ConfigErrorKind) -> ConfigError {
        ConfigError {
            file: self.file.to_string(),
            kind,
        }
    }

    /// The raw value of `key`, removed (for a shape no typed reader below covers).
    pub fn take(&mut self, key: &'static str) -> Option<toml::Value> {
        self.known.push(key);
        self.table.remove(key)
    }

    /// `key` is absent; `expected` says what it should have been.
    pub fn missing(&self, key: &str, expected: &str) -> ConfigError {
        self.error(ConfigErrorKind::MissingKey {
            key: self.key_path(key),
            expected: expected.to_string(),
        })
    }

    /// `key` holds `value`, which is not `expected`.
    pub fn wrong_type(&self, key: &str, value: &toml::Value, expected: &str) -> ConfigError {
        self.error(ConfigErrorKind::WrongType {
            key: self.key_path(key),
            value: value.to_string(),
            expected: expected.to_string(),
        })
    }

    /// `key` holds `value`, of the right type but outside `allowed`.
    pub fn out_of_range(&self, key: &str, value: String, allowed: String) -> ConfigError {
        self.error(ConfigErrorKind::OutOfRange {
            key: self.key_path(key),
            value,
            allowed,
        })
    }

    fn number(&self, key: &str, value: &toml::Value, allowed: Allowed) -> Result<f64, ConfigError> {
        let v = match value {
            toml::Value::Float(v) => *v,
            toml::Value::Integer(v) => *v as f64,
            other => return Err(self.wrong_type(key, other, "a number")),
        };
        if allowed.contains(v) {
            Ok(v)
        } else {
            Err(self.out_of_range(key, format!("{v}"), allowed.to_string()))
        }
    }

    /// A required number.
    pub fn f64(&mut self, key: &'static str, allowed: Allowed) -> Result<f64, ConfigError> {
        match self.take(key) {
            Some(value) => self.number(key, &value, allowed),
            None => Err(self.missing(key, &format!("a number, {allowed}"))),
        }
    }

    /// An optional number, `None` when absent.
    pub fn f64_opt(
        &mut self,
        key: &'static str,
        allowed: Allowed,
    ) -> Result<Option<f64>, ConfigError> {
        match self.take(key) {
            Some(value) => self.number(key, &value, allowed).map(Some),
            None => Ok(None),
        }
    }

    /// An optional number.
    pub fn f64_or(
        &mut self,
        key: &'static str,
        default: f64,
        allowed: Allowed,
    ) -> Result<f64, ConfigError> {
        Ok(self.f64_opt(key, allowed)?.unwrap_or(default))
    }

    /// A required array of exactly `N` numbers.
    pub fn f64_array<const N: usize>(
        &mut self,
        key: &'static str,
        allowed: Allowed,
    ) -> Result<[f64; N], ConfigError> {
        let expected = format!("an array of {N} numbers, each {allowed}");
        let value = self.take(key).ok_or_else(|| self.missing(key, &expected))?;
        let items = match &value {
            toml::Value::Array(items) if items.len() == N => items,
            other => return Err(self.wrong_type(key, other, &expected)),
        };
        let mut out = [0.0; N];
        for (i, item) in items.iter().enumerate() {
            let element = format!("{key}[{i}]");
            out[i] = self.number(&element, item, allowed)?;
        }
        Ok(out)
    }

    /// A required whole number in `lo..=hi`.
    pub fn usize_in(
        &mut self,
        key: &'static str,
        lo: usize,
        hi: usize,
    ) -> Result<usize, ConfigError> {
        self.u64_in(key, lo as u64, hi as u64).map(|v| v as usize)
    }

    /// An optional whole number in `lo..=hi`, `None` when absent.
    pub fn u64_opt(
        &mut self,
        key: &'static str,
        lo: u64,
        hi: u64,
    ) -> Result<Option<u64>, ConfigError> {
        match self.take(key) {
            None => Ok(None),
            Some(toml::Value::Integer(v)) if v >= 0 && (v as u64) >= lo && (v as u64) <= hi => {
                Ok(Some(v as u64))
            }
            Some(toml::Value::Integer(v)) => {
                Err(self.out_of_range(key, v.to_string(), format!("{lo}..={hi}")))
            }
            Some(other) => {
                Err(self.wrong_type(key, &other, &format!("a whole number, {lo}..={hi}")))
            }
        }
    }

    /// A required whole number in `lo..=hi`.
    pub fn u64_in(&mut self, key: &'static str, lo: u64, hi: u64) -> Result<u64, ConfigError> {
        self.u64_opt(key, lo, hi)?
            .ok_or_else(|| self.missing(key, &format!("a whole number, {lo}..={hi}")))
    }

    /// An optional whole number in `lo..=hi`.
    pub fn u64_or(
        &mut self,
        key: &'static str,
        default: u64,
        lo: u64,
        hi: u64,
    ) -> Result<u64, ConfigError> {
        Ok(self.u64_opt(key, lo, hi)?.unwrap_or(default))
    }

    /// A required non-empty string; `expected` says what it names ("a non-empty path").
    pub fn non_empty_string(
        &mut self,
        key: &'static str,
        expected: &str,
    ) -> Result<String, ConfigError> {
        match self.take(key) {
            Some(toml::Value::String(s)) if !s.is_empty() => Ok(s),
            Some(toml::Value::String(s)) => {
                Err(self.out_of_range(key, format!("{s:?}"), expected.to_string()))
            }
            Some(other) => Err(self.wrong_type(key, &other, expected)),
            None => Err(self.missing(key, expected)),
        }
    }

    /// An optional boolean.
    pub fn bool_or(&mut self, key: &'static str, default: bool) -> Result<bool, ConfigError> {
        match self.take(key) {
            Some(toml::Value::Boolean(v)) => Ok(v),
            Some(other) => Err(self.wrong_type(key, &other, "true or false")),
            None => Ok(default),
        }
    }

    /// A required string that must be one of `choices`.
    pub fn choice(
        &mut self,
        key: &'static str,
        choices: &[&'static str],
    ) -> Result<&'static str, ConfigError> {
        let expected = format!("one of {}", choices.join(", "));
        match self.take(key) {
            Some(toml::Value::String(s)) => match choices.iter().find(|c| **c == s) {
                Some(choice) => Ok(choice),
                None => Err(self.out_of_range(key, format!("{s:?}"), expected)),
            },
            Some(other) => Err(self.wrong_type(key, &other, &expected)),
            None => Err(self.missing(key, &expected)),
        }
    }

    /// A required sub-table.
    pub fn table(&mut self, key: &'static str) -> Result<TableReader<'f>, ConfigError> {
        self.table_opt(key)?
            .ok_or_else(|| self.missing(key, "a table"))
    }

    /// An optional sub-table, `None` when absent.
    pub fn table_opt(&mut self, key: &'static str) -> Result<Option<TableReader<'f>>, ConfigError> {
        match self.take(key) {
            Some(toml::Value::Table(table)) => Ok(Some(TableReader {
                file: self.file,
                path: self.key_path(key),
                table,
                known: Vec::new(),
            })),
            Some(other) => Err(self.wrong_type(key, &other, "a table")),
            None => Ok(None),
        }
    }

    /// Whether the table has `key` (without consuming it).
    pub fn has(&self, key: &str) -> bool {
        self.table.contains_key(key)
    }

    /// Reject a key outside `keys` before reading any: a misspelt key is then reported as
    /// unknown rather than as the correct key missing.
    pub fn expect_only(&self, keys: &[&'static str]) -> Result<(), ConfigError> {
        match self.table.keys().find(|key| !keys.contains(&key.as_str())) {
            Some(key) => Err(self.error(ConfigErrorKind::UnknownKey {
                key: self.key_path(key),
                allowed: keys.join(", "),
            })),
            None => Ok(()),
        }
    }

    /// Reject any key that was not read.
    pub fn finish(self) -> Result<(), ConfigError> {
        if let Some(key) = self.table.keys().next() {
            return Err(self.error(ConfigErrorKind::UnknownKey {
                key: self.key_path(key),
                allowed: self.known.join(", "),
            }));
        }
        Ok(())
    }
}

/// The largest config file [`read_config_text`] reads: every shipped file is a few kB, so a
/// file larger than this is a mistake (a log, a disk image) rather than a configuration.
pub const MAX_CONFIG_BYTES: u64 = 1024 * 1024;

/// A config file that could not be read, or is not one. `Display` is one line that starts
/// with the file.
#[derive(Debug)]
pub struct ConfigFileError {
    /// The path as given.
    pub file: std::path::PathBuf,
    /// What is wrong with it.
    pub problem: ConfigFileProblem,
}

/// What [`read_config_text`] refused.
#[derive(Debug)]
pub enum ConfigFileProblem {
    /// `stat`, `open` or `read` failed (missing, permissions).
    Io(std::io::Error),
    /// Not a regular file; `what` names what it is ("a FIFO", "a directory", ...).
    NotRegular { what: &'static str },
    /// Larger than [`MAX_CONFIG_BYTES`]; `size` is what was seen (at least the limit + 1).
    TooLarge { size: u64 },
    /// Not UTF-8; 1-based line and column (characters) of the first bad byte.
    NotUtf8 { line: usize, column: usize },
}

impl fmt::Display for ConfigFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: cannot read: {}", self.file.display(), self.problem)
    }
}

impl fmt::Display for ConfigFileProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigFileProblem::Io(err) => write!(f, "{err}"),
            ConfigFileProblem::NotRegular { what } => write!(f, "{what}, not a regular file"),
            ConfigFileProblem::TooLarge { size } => write!(
                f,
                "{size} bytes or more, larger than a config file may be ({MAX_CONFIG_BYTES} bytes)"
            ),
            ConfigFileProblem::NotUtf8 { line, column } => {
                write!(f, "not UTF-8 (line {line}, column {column})")
            }
        }
    }
}

impl std::error::Error for ConfigFileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match &self.problem {
            ConfigFileProblem::Io(err) => Some(err),
            _ => None,
        }
    }
}

/// What a non-regular file is, for the error.
fn file_type_name(file_type: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if file_type.is_dir() {
        "a directory"
    } else if file_type.is_fifo() {
        "a FIFO"
    } else if file_type.is_char_device() {
        "a character device"
    } else if file_type.is_block_device() {
        "a block device"
    } else if file_type.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    }
}

/// Reads a config file (daemon config, robot model, gains, scenario) as text, refusing
/// anything but a regular file of at most [`MAX_CONFIG_BYTES`].
///
/// The type is checked with `stat` before the file is opened, because opening a FIFO for
/// reading blocks until a writer appears, and a device such as `/dev/zero` never ends. The
/// read itself stops at the limit + 1 byte, so a file that grows after the `stat` cannot
/// slip through; the opened file is checked again, for one swapped in between.
pub fn read_config_text(path: &Path) -> Result<String, ConfigFileError> {
    use std::io::Read;
    let error = |problem| ConfigFileError {
        file: path.to_path_buf(),
        problem,
    };
    let regular = |meta: &std::fs::Metadata| -> Result<(), ConfigFileError> {
        if !meta.is_file() {
            return Err(error(ConfigFileProblem::NotRegular {
                what: file_type_name(meta.file_type()),
            }));
        }
        if meta.len() > MAX_CONFIG_BYTES {
            return Err(error(ConfigFileProblem::TooLarge { size: meta.len() }));
        }
        Ok(())
    };
    regular(&std::fs::metadata(path).map_err(|e| error(ConfigFileProblem::Io(e)))?)?;
    let file = std::fs::File::open(path).map_err(|e| error(ConfigFileProblem::Io(e)))?;
    regular(
        &file
            .metadata()
            .map_err(|e| error(ConfigFileProblem::Io(e)))?,
    )?;
    let mut bytes = Vec::new();
    file.take(MAX_CONFIG_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| error(ConfigFileProblem::Io(e)))?;
    if bytes.len() as u64 > MAX_CONFIG_BYTES {
        return Err(error(ConfigFileProblem::TooLarge {
            size: bytes.len() as u64,
        }));
    }
    String::from_utf8(bytes).map_err(|e| {
        let valid = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        // The valid prefix is text; the bad byte sits right after it.
        let before = std::str::from_utf8(valid).unwrap_or("");
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let column = before[line_start..].chars().count() + 1;
        error(ConfigFileProblem::NotUtf8 { line, column })
    })
}

/// Read a whole config file ([`read_config_text`]), as an error that names it when it cannot
/// be read or is not a config file.
pub fn read_file(path: &Path) -> Result<String, ConfigError> {
    read_config_text(path).map_err(|err| ConfigError {
        file: path.display().to_string(),
        kind: ConfigErrorKind::Unreadable {
            reason: err.problem.to_string(),
        },
    })
}

/// Parse a robot file (config/robot.toml): exactly the thirteen keys of [`RobotParams`],
/// each finite and positive.
pub fn parse_robot(file: &str, text: &str) -> Result<RobotParams, ConfigError> {
    let mut reader = TableReader::parse(file, text)?;
    let keys = RobotParams::default().named_values().map(|(key, _)| key);
    reader.expect_only(&keys)?;
    let p = Allowed::Positive;
    let robot = RobotParams {
        m_b: reader.f64("m_b", p)?,
        m_w: reader.f64("m_w", p)?,
        r: reader.f64("r", p)?,
        l: reader.f64("l", p)?,
        d: reader.f64("d", p)?,
        i1: reader.f64("i1", p)?,
        i2: reader.f64("i2", p)?,
        i3: reader.f64("i3", p)?,
        j: reader.f64("j", p)?,
        k: reader.f64("k", p)?,
        k_m: reader.f64("k_m", p)?,
        c_alpha: reader.f64("c_alpha", p)?,
        g: reader.f64("g", p)?,
    };
    reader.finish()?;
    Ok(robot)
}

/// Load a robot file.
pub fn load_robot(path: &Path) -> Result<RobotParams, ConfigError> {
    parse_robot(&path.display().to_string(), &read_file(path)?)
}

/// The upper bound on RBF nodes a gains file may ask for; the daemon's controller has this
/// fixed capacity.
pub const MAX_RBF_NODES: usize = crate::ahsmc::DEFAULT_NODE_CAPACITY;

fn read_law(section: &mut TableReader<'_>) -> Result<HsmcGains, ConfigError> {
    let p = Allowed::Positive;
    let nn = Allowed::NonNegative;
    Ok(HsmcGains {
        lambda1: section.f64("lambda1", p)?,
        beta1: section.f64("beta1", p)?,
        c1: section.f64("c1", p)?,
        c2: section.f64("c2", p)?,
        k2: section.f64("k2", nn)?,
        eta2: section.f64("eta2", nn)?,
        c3: section.f64("c3", p)?,
        k3: section.f64("k3", nn)?,
        eta3: section.f64("eta3", nn)?,
    })
}

/// A loaded gains file, with the warnings its loader wants printed loudly.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedGains {
    pub gains: GainSet,
    /// Zero dynamics of the HSMC and AHSMC surfaces for the nominal robot.
    pub hsmc_zero_dynamics: ZeroDynamics,
    pub ahsmc_zero_dynamics: ZeroDynamics,
    /// Non-empty when `allow_unstable_surface = true` let an unstable surface through.
    pub warnings: Vec<String>,
}

/// Parse a gains file and check it against the nominal `robot`: every value in range, each
/// surface stable (unless `allow_unstable_surface = true`, which turns the refusal into a
/// warning), and an LQR that has a stabilizing Riccati solution.
pub fn parse_gains(
    file: &str,
    text: &str,
    robot: &RobotParams,
) -> Result<LoadedGains, ConfigError> {
    let mut reader = TableReader::parse(file, text)?;
    let i_max_a = reader.f64("i_max_a", Allowed::Exclusive(0.0, 1000.0))?;
    let allow_unstable_surface = reader.bool_or("allow_unstable_surface", false)?;

    let mut hsmc_section = reader.table("hsmc")?;
    let hsmc = read_law(&mut hsmc_section)?;
    hsmc_section.finish()?;
    let ahsmc = read_ahsmc(reader.table("ahsmc")?)?;
    let lqr = read_lqr(reader.table("lqr")?)?;
    reader.finish()?;

    let gains = GainSet {
        hsmc,
        ahsmc,
        lqr,
        i_max_a,
        allow_unstable_surface,
    };
    check_gains(file, gains, robot)
}

/// The `[ahsmc]` section: the HSMC law's keys, then the adaptation's, then `[ahsmc.rbf]`.
fn read_ahsmc(mut section: TableReader<'_>) -> Result<AhsmcGains, ConfigError> {
    let law = read_law(&mut section)?;
    let nn = Allowed::NonNegative;
    let learning_rates = [
        section.f64("f1", nn)?,
        section.f64("f2", nn)?,
        section.f64("f3", nn)?,
    ];
    let alpha = section.f64("alpha", nn)?;
    let sigma = section.f64("sigma", nn)?;
    let form = match section.choice("form", &["paper", "residual"])? {
        "residual" => EstimateForm::Residual,
        _ => EstimateForm::Paper,
    };
    let weight_norm_max = section.f64_or(
        "weight_norm_max",
        AhsmcGains::DEFAULT.weight_norm_max,
        Allowed::Positive,
    )?;
    let rbf = read_rbf(section.table("rbf")?)?;
    section.finish()?;
    Ok(AhsmcGains {
        law,
        learning_rates,
        alpha,
        sigma,
        form,
        rbf,
        weight_norm_max,
    })
}

/// The `[ahsmc.rbf]` section; each centre range must be non-empty (`hi > lo`).
fn read_rbf(mut section: TableReader<'_>) -> Result<RbfLayout, ConfigError> {
    let nodes = section.usize_in("nodes", 1, MAX_RBF_NODES)?;
    let lo = section.f64_array::<6>("lo", Allowed::Finite)?;
    let hi = section.f64_array::<6>("hi", Allowed::Finite)?;
    for j in 0..6 {
        if hi[j] <= lo[j] {
            return Err(section.error(ConfigErrorKind::OutOfRange {
                key: section.key_path(&format!("hi[{j}]")),
                value: format!("{}", hi[j]),
                allowed: format!("> lo[{j}] = {}", lo[j]),
            }));
        }
    }
    let b = section.f64("b", Allowed::Positive)?;
    section.finish()?;
    Ok(RbfLayout { nodes, lo, hi, b })
}

/// The `[lqr]` section.
fn read_lqr(mut section: TableReader<'_>) -> Result<LqrWeights, ConfigError> {
    let nn = Allowed::NonNegative;
    let lqr = LqrWeights {
        q_pitch: section.f64_array::<4>("q_pitch", nn)?,
        r_pitch: section.f64("r_pitch", Allowed::Positive)?,
        q_yaw: section.f64_array::<2>("q_yaw", nn)?,
        r_yaw: section.f64("r_yaw", Allowed::Positive)?,
    };
    section.finish()?;
    Ok(lqr)
}

/// Checks in-range `gains` against the nominal `robot`: the HSMC surface, then the AHSMC
/// surface (each refused when unstable, or let through with a warning when the file allows
/// it), then the LQR's Riccati solution.
fn check_gains(
    file: &str,
    gains: GainSet,
    robot: &RobotParams,
) -> Result<LoadedGains, ConfigError> {
    let rejected = |section: &str, err: ControllerBuildError| ConfigError {
        file: file.to_string(),
        kind: ConfigErrorKind::Rejected {
            section: section.to_string(),
            reason: err.to_string(),
        },
    };
    let mut warnings = Vec::new();
    let mut check = |section: &str, law: &HsmcGains| -> Result<ZeroDynamics, ConfigError> {
        let zero_dynamics = validate_law(robot, law, SurfacePolicy::RequireStable);
        match zero_dynamics {
            Ok(z) => Ok(z),
            Err(ControllerBuildError::UnstableSurface(err)) if gains.allow_unstable_surface => {
                warnings.push(format!(
                    "WARNING: {file}: [{section}] allow_unstable_surface = true lets through {err}"
                ));
                Ok(err.zero_dynamics)
            }
            Err(err) => Err(rejected(section, err)),
        }
    };
    let hsmc_zero_dynamics = check("hsmc", &gains.hsmc)?;
    let ahsmc_zero_dynamics = check("ahsmc", &gains.ahsmc.law)?;
    Lqr::new(*robot, gains.lqr, gains.i_max_a).map_err(|err| rejected("lqr", err))?;
    Ok(LoadedGains {
        gains,
        hsmc_zero_dynamics,
        ahsmc_zero_dynamics,
        warnings,
    })
}

/// Load a gains file (see [`parse_gains`]).
pub fn load_gains(path: &Path, robot: &RobotParams) -> Result<LoadedGains, ConfigError> {
    parse_gains(&path.display().to_string(), &read_file(path)?, robot)
}

fn array_literal(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(|v| format!("{v:?}")).collect();
    format!("[{}]", items.join(", "))
}

fn law_lines(out: &mut String, law: &HsmcGains) {
    use std::fmt::Write;
    for (key, value, comment) in [
        ("lambda1", law.lambda1, "weight of s1 = c1 e1 + e2 in S"),
        ("beta1", law.beta1, "weight of s2 = c2 e3 + e4 in S"),
        ("c1", law.c1, "1/s"),
        ("c2", law.c2, "1/s"),
        ("k2", law.k2, "linear reaching gain of S, 1/s"),
        ("eta2", law.eta2, "switching reaching gain of S"),
        ("c3", law.c3, "s3 = e6 + c3 e5, 1/s"),
        ("k3", law.k3, "switching reaching gain of s3"),
        ("eta3", law.eta3, "linear reaching gain of s3, 1/s"),
    ] {
        let _ = writeln!(out, "{key} = {value:?}   # {comment}");
    }
}

/// A complete gains file for `gains`, loadable by [`parse_gains`] (used by the designer).
pub fn gains_to_toml(gains: &GainSet, header: &str) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    for line in header.lines() {
        let _ = writeln!(out, "# {line}");
    }
    let _ = writeln!(
        out,
        "i_max_a = {:?}   # output saturation of every law, A",
        gains.i_max_a
    );
    let _ = writeln!(
        out,
        "allow_unstable_surface = {}",
        gains.allow_unstable_surface
    );
    let _ = writeln!(out, "\n[hsmc]");
    law_lines(&mut out, &gains.hsmc);
    let a = &gains.ahsmc;
    let _ = writeln!(out, "\n[ahsmc]");
    law_lines(&mut out, &a.law);
    let _ = writeln!(
        out,
        "f1 = {:?}   # learning rate of network 1",
        a.learning_rates[0]
    );
    let _ = writeln!(
        out,
        "f2 = {:?}   # learning rate of network 2",
        a.learning_rates[1]
    );
    let _ = writeln!(
        out,
        "f3 = {:?}   # learning rate of network 3",
        a.learning_rates[2]
    );
    let _ = writeln!(out, "alpha = {:?}   # leakage of networks 1 and 2", a.alpha);
    let _ = writeln!(out, "sigma = {:?}   # leakage of network 3", a.sigma);
    let form = match a.form {
        EstimateForm::Paper => "paper",
        EstimateForm::Residual => "residual",
    };
    let _ = writeln!(
        out,
        "form = \"{form}\"   # \"paper\": f̂ = Wᵀh; \"residual\": f̂ = f_nominal + Wᵀh"
    );
    let _ = writeln!(
        out,
        "weight_norm_max = {:?}   # projection radius of each ‖W‖",
        a.weight_norm_max
    );
    let _ = writeln!(out, "\n[ahsmc.rbf]");
    let _ = writeln!(out, "nodes = {}", a.rbf.nodes);
    let _ = writeln!(
        out,
        "lo = {}   # x, θ, ψ, ẋ, θ̇, ψ̇",
        array_literal(&a.rbf.lo)
    );
    let _ = writeln!(out, "hi = {}", array_literal(&a.rbf.hi));
    let _ = writeln!(out, "b = {:?}", a.rbf.b);
    let _ = writeln!(out, "\n[lqr]");
    let _ = writeln!(
        out,
        "q_pitch = {}   # x, ẋ, θ, θ̇",
        array_literal(&gains.lqr.q_pitch)
    );
    let _ = writeln!(out, "r_pitch = {:?}", gains.lqr.r_pitch);
    let _ = writeln!(out, "q_yaw = {}   # ψ, ψ̇", array_literal(&gains.lqr.q_yaw));
    let _ = writeln!(out, "r_yaw = {:?}", gains.lqr.r_yaw);
    out
}
