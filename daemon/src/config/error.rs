//! [`ConfigError`]: what is wrong with a configuration, and where. Every message names the
//! file (or the `--set` or flag), the dotted key, the value and what is allowed, and for a key
//! of the file its line and column, found from the spans `toml`'s [`DeTable`] keeps.

use std::fmt;
use std::io;
use std::path::PathBuf;

use toml::de::{DeTable, DeValue};

/// What is wrong with a value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ConfigProblem {
    /// A number outside its range.
    OutOfRange,
    /// NaN or infinite.
    NotFinite,
    /// A value of the wrong TOML type.
    WrongType {
        /// e.g. `expected an integer, found a string`.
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

impl ConfigError {
    /// An error about `key` of `origin`, without a position yet.
    pub(super) fn invalid(
        origin: &str,
        key: &str,
        value: Option<String>,
        problem: ConfigProblem,
        allowed: String,
    ) -> ConfigError {
        ConfigError::Invalid(Box::new(InvalidKey {
            origin: origin.to_string(),
            key: key.to_string(),
            value,
            problem,
            allowed,
            position: None,
            applied_to: None,
        }))
    }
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

/// 1-based line and column (in characters) of byte offset `at` of `text`. toml's own errors
/// compute this too but do not expose it, and its spans are byte offsets.
pub(super) fn line_column(text: &str, at: usize) -> (usize, usize) {
    let before = text
        .get(..at)
        .or_else(|| (0..at.min(text.len())).rev().find_map(|i| text.get(..i)))
        .unwrap_or("");
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    (
        before.matches('\n').count() + 1,
        before[line_start..].chars().count() + 1,
    )
}

/// Gives an error about a key of the file the line and column of the key, from the spans of
/// the parsed document; a missing key points at the nearest table on its way that exists.
pub(super) fn locate_in_file(e: &mut ConfigError, doc: &DeTable<'_>, text: &str) {
    let ConfigError::Invalid(invalid) = e else {
        return;
    };
    let mut table = doc;
    let mut found = None;
    for part in invalid.key.split('.') {
        let Some((key, value)) = table.get_key_value(part) else {
            break;
        };
        found = Some(key.span().start);
        match value.get_ref() {
            DeValue::Table(inner) => table = inner,
            _ => break,
        }
    }
    invalid.position = found.map(|at| line_column(text, at));
}
