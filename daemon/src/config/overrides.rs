//! Command-line overrides: `--set KEY=VALUE` for any key of the file, and the older
//! `--robot-name`, `--controller` and `--gains` flags. Both are validated exactly like the
//! file, and an error about a value an override wrote names the override.

use std::collections::BTreeMap;
use std::path::PathBuf;

use super::error::{ConfigError, ConfigProblem};
use super::lookup;
use super::validate::Check;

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

/// What a `--set` argument must look like, for its error.
const SET_FORM: &str = "KEY=VALUE, KEY a dotted key of the config file such as loop.rate_hz, \
                        VALUE a TOML value or a bare string";

impl SetOverride {
    /// Parses one `--set` argument. VALUE is read as a TOML value (a number, a boolean, a
    /// quoted string, an inline table or array); text that is not one is taken as a string,
    /// so that `loop.clock=simulated` needs no quotes.
    pub fn parse(arg: &str) -> Result<SetOverride, ConfigError> {
        let malformed = || {
            ConfigError::invalid(
                "command line",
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
    pub(super) fn covers(&self, key: &str) -> bool {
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

    /// Checks the override like a one-line file applied to `file`, whose document so far is
    /// `so_far`: a replaced or unknown key, or a value of the wrong type, is an error that
    /// names the `--set`. A VALUE that reads as a number or a boolean where the key wants a
    /// string is taken as the string it was written as (`robot_name=1234`). Returns the
    /// override as it will be applied.
    pub(super) fn check(
        &self,
        file: &str,
        so_far: &toml::Table,
    ) -> Result<SetOverride, ConfigError> {
        let origin = self.origin();
        let applied_to = |mut e: ConfigError| {
            if let ConfigError::Invalid(invalid) = &mut e {
                invalid.applied_to = Some(file.to_string());
            }
            e
        };
        let rate_key = super::keys::RATE_HZ.name;
        let doc = self.document(self.value.clone());
        let rate_hz = lookup(&doc, rate_key)
            .or_else(|| lookup(so_far, rate_key))
            .and_then(toml::Value::as_integer);
        if let Some(e) = (Check {
            origin: &origin,
            doc: &doc,
        })
        .replaced(rate_hz)
        {
            return Err(applied_to(e));
        }
        let shape_of = |value: &toml::Value| {
            let doc = self.document(value.clone());
            Check {
                origin: &origin,
                doc: &doc,
            }
            .shape(&doc, "")
        };
        match shape_of(&self.value) {
            Ok(()) => Ok(self.clone()),
            Err(e) => {
                let as_string = toml::Value::String(self.raw_value.clone());
                let wrong_type = matches!(
                    &e,
                    ConfigError::Invalid(invalid)
                        if matches!(invalid.problem, ConfigProblem::WrongType { .. })
                );
                if wrong_type && self.value != as_string && shape_of(&as_string).is_ok() {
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
    pub(super) fn apply(&self, table: &mut toml::Table) {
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

/// The `--set` an error about `key` is due to: the last one that wrote the key (or a table
/// holding it), or, for a key the file does not have (a missing one), the last one that wrote
/// into the innermost table on its way that the file does not have either.
pub(super) fn set_behind<'s>(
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

/// Every value a config table sets, under its dotted key (`loop.clock`), tables opened: the
/// names `--set KEY=VALUE` and keys.rs give what a file writes as `[loop] clock = …`. The
/// tests that hold the service config to keys.rs compare files in these terms.
pub fn dotted_values(table: &toml::Table) -> BTreeMap<String, toml::Value> {
    fn open(prefix: &str, table: &toml::Table, out: &mut BTreeMap<String, toml::Value>) {
        for (key, value) in table {
            let dotted = if prefix.is_empty() {
                key.clone()
            } else {
                format!("{prefix}.{key}")
            };
            match value {
                toml::Value::Table(inner) => open(&dotted, inner, out),
                other => {
                    out.insert(dotted, other.clone());
                }
            }
        }
    }
    let mut out = BTreeMap::new();
    open("", table, &mut out);
    out
}
