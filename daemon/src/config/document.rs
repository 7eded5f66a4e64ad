//! `config/balanced.toml` as the key definitions of [`super::keys`] document it. The shipped
//! file is this text, byte for byte (a test compares them), so a key's range or default cannot
//! be written one way in the file and checked another way in the code.

use std::fmt::Write as _;

use super::keys::{AnyKey, KeyKind, Shipped, KEYS, TABLES, TRAJECTORY_KIND, TRAJECTORY_PARAMS};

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
