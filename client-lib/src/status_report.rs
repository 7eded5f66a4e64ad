//! The daemon's status as `balancectl status` and the fleet bridge (`balance-zenoh`) show it:
//! one telemetry snapshot as sections of rows, built once by [`rows`], written as a table by
//! [`table`] and as JSON by [`json`](fn@json). The bridge publishes the very JSON of
//! `balancectl status --json`, so a desk reads one robot's status the same way over ssh or
//! over the network. A row's key is its JSON
//! key and the table's row name, so the two forms cannot name anything differently; every
//! count and stage is named by balance-client's tables (`Counters::FIELDS`, [`Stage::name`]).
//!
//! Enumerations appear as a snake_case name plus the raw code in JSON (so an unknown code is
//! still visible), latencies in integer ns exactly as sent, and the config hash as a hex
//! string because a u64 does not fit a JSON number losslessly.

use std::fmt::Write as _;

use crate::messages::{
    FaultCode, RejectReason, Request, RequestVerdict, Stage, Telemetry, UnknownCodeError,
};
use crate::rt;
use serde_json::{json, Map, Value};

/// One row: what the table shows and what JSON carries, either of which may be absent (a raw
/// code only JSON carries, a heading row only the table shows).
pub struct Row {
    /// The JSON key and the table's row name.
    pub key: String,
    /// The table's text; `None` for a row only JSON carries.
    pub text: Option<String>,
    /// The JSON value; `None` for a row only the table shows.
    pub json: Option<Value>,
}

impl Row {
    /// A row both forms show.
    fn both(key: impl Into<String>, text: impl ToString, json: Value) -> Row {
        Row {
            key: key.into(),
            text: Some(text.to_string()),
            json: Some(json),
        }
    }

    /// A count or another plain number, shown as it is.
    fn count(key: impl Into<String>, value: u64) -> Row {
        Row::both(key, value, json!(value))
    }

    /// A row only JSON carries.
    fn json_only(key: impl Into<String>, json: Value) -> Row {
        Row {
            key: key.into(),
            text: None,
            json: Some(json),
        }
    }

    /// A row only the table shows.
    fn table_only(key: impl Into<String>, text: impl ToString) -> Row {
        Row {
            key: key.into(),
            text: Some(text.to_string()),
            json: None,
        }
    }
}

/// A group of rows: a JSON object (or the top level) and a part of the table under a heading.
pub struct Section {
    /// The JSON object's key; `None` puts the rows at the top level.
    pub json: Option<&'static str>,
    /// The table's heading; empty for none.
    pub heading: &'static str,
    /// The rows, in the order both forms show them.
    pub rows: Vec<Row>,
}

/// The snapshot `t` of `robot`'s daemon, as rows.
pub fn rows(robot: &str, t: &Telemetry) -> Vec<Section> {
    vec![
        Section {
            json: None,
            heading: "",
            rows: identity(robot, t),
        },
        Section {
            json: Some("state"),
            heading: "state (newest cycle)",
            rows: state(t),
        },
        Section {
            json: Some("reference"),
            heading: "",
            rows: vec![
                Row::json_only("x_m", json!(t.reference[Telemetry::REFERENCE_X_D])),
                Row::json_only("yaw_rad", json!(t.reference[Telemetry::REFERENCE_PSI_D])),
            ],
        },
        Section {
            json: Some("command"),
            heading: "command",
            rows: ["i_left_a", "i_right_a"]
                .into_iter()
                .zip(t.command_a)
                .map(|(key, a)| Row::both(key, format!("{a:+.4} A"), json!(a)))
                .collect(),
        },
        Section {
            json: Some("counters"),
            heading: "counters",
            rows: t.counters.values().map(|(n, v)| Row::count(n, v)).collect(),
        },
        Section {
            json: Some("rejected_by_reason"),
            heading: "rejected_by_reason",
            rows: RejectReason::ALL
                .iter()
                .map(|&r| Row::count(snake_case(&format!("{r:?}")), t.rejected_for(r)))
                .collect(),
        },
        Section {
            json: None,
            heading: "verdicts (newest first)",
            rows: verdicts(t),
        },
        Section {
            json: Some("latency_ns"),
            heading: "latency_ns (\u{b5}s in the table)",
            rows: latency(t),
        },
        Section {
            json: None,
            heading: "controller diagnostics",
            rows: vec![
                // serde_json writes a non-finite float as null rather than failing.
                Row::both(
                    "sliding_s",
                    format!("{:+.6e}", t.sliding_s),
                    json!(t.sliding_s),
                ),
                Row::both(
                    "sliding_s3",
                    format!("{:+.6e}", t.sliding_s3),
                    json!(t.sliding_s3),
                ),
                Row::both(
                    "weight_norms",
                    triple(&t.weight_norms),
                    json!(t.weight_norms),
                ),
                Row::both("f_hat", triple(&t.f_hat), json!(t.f_hat)),
                Row::both("f_nominal", triple(&t.f_nominal), json!(t.f_nominal)),
            ],
        },
        Section {
            json: Some("rt_status"),
            heading: "rt_status",
            rows: rt_status(t.rt_status),
        },
        Section {
            json: None,
            heading: "wait",
            rows: wait(t),
        },
    ]
}

/// Who is running and in what state.
fn identity(robot: &str, t: &Telemetry) -> Vec<Row> {
    let mut rows = vec![Row::both("robot", robot, json!(robot))];
    for (key, name, code) in [
        ("mode", code_name(t.decode_mode()), t.mode),
        ("fault", code_name(t.decode_fault()), t.fault),
        (
            "last_transition_cause",
            code_name(t.decode_transition_cause()),
            t.last_transition_cause,
        ),
    ] {
        rows.push(Row::both(key, &name, json!(name)));
        rows.push(Row::json_only(format!("{key}_code"), json!(code)));
    }
    let controller = t.controller().unwrap_or("unknown");
    let hash = format!("{:#018x}", t.config_hash);
    rows.extend([
        Row::both("controller", controller, json!(controller)),
        Row::both("uptime_ns", uptime_text(t.uptime_ns), json!(t.uptime_ns)),
        Row::count("seq", t.seq),
        Row::count("last_setpoint_seq", t.last_setpoint_seq),
        Row::both("config_hash", &hash, json!(hash)),
    ]);
    rows
}

/// Each state beside its reference in the table; a rate beside the reference's rate, which
/// follows it.
fn state(t: &Telemetry) -> Vec<Row> {
    let references = [
        (Telemetry::REFERENCE_X_D, "m"),
        (Telemetry::REFERENCE_X_D + 1, "m/s"),
        (Telemetry::REFERENCE_THETA_D, "rad"),
        (Telemetry::REFERENCE_THETA_D + 1, "rad/s"),
        (Telemetry::REFERENCE_PSI_D, "rad"),
        (Telemetry::REFERENCE_PSI_D + 1, "rad/s"),
    ];
    Telemetry::STATE_NAMES
        .iter()
        .zip(t.state)
        .zip(references)
        .map(|((name, value), (reference, unit))| {
            let text = format!(
                "{value:+.6} {unit}   reference {:+.6} {unit}",
                t.reference[reference]
            );
            Row::both(*name, text, json!(value))
        })
        .collect()
}

/// The newest verdicts: one JSON array, one table row each.
fn verdicts(t: &Telemetry) -> Vec<Row> {
    let recent: Vec<_> = t.verdicts.iter().filter(|v| v.seq != 0).collect();
    let mut rows: Vec<Row> = recent
        .iter()
        .map(|v| {
            let text = format!(
                "{}: {}",
                code_text(Request::from_code(v.request)),
                code_text(v.decode_verdict())
            );
            Row::table_only(format!("seq {}", v.seq), text)
        })
        .collect();
    // Names plus raw codes, as for the modes.
    let list: Vec<Value> = recent
        .iter()
        .map(|v| {
            json!({
                "seq": v.seq,
                "request": code_name(Request::from_code(v.request)),
                "request_code": v.request,
                "verdict": code_name(v.decode_verdict()),
                "verdict_code": v.verdict,
                "accepted": v.decode_verdict().is_ok_and(RequestVerdict::is_accepted),
            })
        })
        .collect();
    rows.push(Row::json_only("verdicts", Value::Array(list)));
    rows
}

/// One row per stage: its percentiles in µs in the table, in ns in JSON.
fn latency(t: &Telemetry) -> Vec<Row> {
    let mut header = String::new();
    for name in Telemetry::PERCENTILE_NAMES {
        let _ = write!(header, "{name:>11}");
    }
    let mut rows = vec![Row::table_only("stage", header)];
    for stage in Stage::ALL {
        let ns = t.latency(stage);
        let text: String = ns.iter().map(|&v| format!("{:>11}", micros(v))).collect();
        let percentiles: Map<String, Value> = Telemetry::PERCENTILE_NAMES
            .iter()
            .zip(ns)
            .map(|(p, &v)| ((*p).to_owned(), json!(v)))
            .collect();
        rows.push(Row::both(stage.name(), text, Value::Object(percentiles)));
    }
    rows
}

/// The status word in words for the table, one key per row of the step table in JSON, so a
/// new step is reported without a change here.
fn rt_status(bits: u32) -> Vec<Row> {
    let mut rows = vec![Row::both("bits", rt_text(bits), json!(bits))];
    rows.extend(
        rt::STEPS
            .iter()
            .map(|step| Row::json_only(step.name, json!(bits & step.status_bit != 0))),
    );
    rows.push(Row::json_only(
        "unknown_bits",
        json!(bits & !rt::KNOWN_STATUS_BITS),
    ));
    rows
}

/// What waiting costs the control thread, by telemetry's names. Only a hybrid daemon sends a
/// cap; the other strategies spin all or nothing by design, so the table shows the hybrid
/// rows only for it.
fn wait(t: &Telemetry) -> Vec<Row> {
    let hybrid = t.hybrid_max_spin_duty > 0.0;
    let percent = |f: f64| format!("{:.1} %", f * 100.0);
    vec![
        Row::both("spin_duty", percent(t.spin_duty), json!(t.spin_duty)),
        Row {
            key: "hybrid_spin_duty".into(),
            text: hybrid.then(|| {
                format!(
                    "{} of the last second (cap {})",
                    percent(t.hybrid_spin_duty),
                    percent(t.hybrid_max_spin_duty)
                )
            }),
            json: Some(json!(t.hybrid_spin_duty)),
        },
        Row::json_only("hybrid_max_spin_duty", json!(t.hybrid_max_spin_duty)),
    ]
}

/// Width of the table's name column, in visible characters.
const NAME_WIDTH: usize = 26;

/// The rows as a table: one `name value` line each, sections under their headings.
pub fn table(sections: &[Section]) -> String {
    let mut s = String::new();
    for section in sections {
        let shown: Vec<&Row> = section.rows.iter().filter(|r| r.text.is_some()).collect();
        if shown.is_empty() {
            continue;
        }
        let indent = if section.heading.is_empty() {
            ""
        } else {
            let _ = writeln!(s, "\n{}", section.heading);
            "  "
        };
        for row in shown {
            let name = format!("{indent}{}", row.key);
            let width = name.chars().count();
            let _ = writeln!(
                s,
                "{name}{:pad$}{}",
                "",
                row.text.as_deref().unwrap_or_default(),
                pad = NAME_WIDTH.saturating_sub(width).max(1)
            );
        }
    }
    // The rows end in '\n'; the caller's writeln adds the last one.
    s.truncate(s.trim_end().len());
    s
}

/// The rows as one JSON object: a section's rows in an object under its key, or at the top.
pub fn json(sections: &[Section]) -> Value {
    let mut top = Map::new();
    for section in sections {
        let values = section
            .rows
            .iter()
            .filter_map(|r| r.json.clone().map(|v| (r.key.clone(), v)));
        match section.json {
            Some(key) => {
                top.insert(key.to_owned(), Value::Object(values.collect()));
            }
            None => top.extend(values),
        }
    }
    Value::Object(top)
}

/// The `rt_status` word as the names of the steps that succeeded and of those that did not.
pub fn rt_text(bits: u32) -> String {
    let (ok, missing): (Vec<_>, Vec<_>) = rt::STEPS
        .iter()
        .partition(|step| bits & step.status_bit != 0);
    let names = |v: &[&rt::StepSpec]| {
        if v.is_empty() {
            "none".to_owned()
        } else {
            v.iter()
                .map(|step| step.name)
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    let mut text = format!(
        "{bits:#04x}  ok: {}  missing: {}",
        names(&ok),
        names(&missing)
    );
    let unknown = bits & !rt::KNOWN_STATUS_BITS;
    if unknown != 0 {
        let _ = write!(text, "  unknown bits: {unknown:#x}");
    }
    text
}

/// "balancing", or "fault (fall)" when a fault is latched, for one-line summaries.
pub fn mode_text(t: &Telemetry) -> String {
    let mode = code_text(t.decode_mode());
    match t.decode_fault() {
        Ok(FaultCode::None) => mode,
        fault => format!("{mode} ({})", code_text(fault)),
    }
}

/// The wire enums derive `Debug` with their variant names; snake_case of that is the name
/// the daemon's config and logs use ("safe_stop", "arm_request", "ahsmc").
pub fn code_name<E: std::fmt::Debug>(decoded: Result<E, UnknownCodeError>) -> String {
    match decoded {
        Ok(v) => snake_case(&format!("{v:?}")),
        Err(_) => "unknown".to_owned(),
    }
}

/// As [`code_name`], but an unknown code shows its number.
pub fn code_text<E: std::fmt::Debug>(decoded: Result<E, UnknownCodeError>) -> String {
    match decoded {
        Ok(v) => snake_case(&format!("{v:?}")),
        Err(e) => format!("unknown code {}", e.code),
    }
}

/// `SafeStop` → `safe_stop`: a wire enum's variant name as every output spells it.
pub fn snake_case(camel: &str) -> String {
    let mut out = String::with_capacity(camel.len() + 4);
    for (i, c) in camel.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

/// Nanoseconds as microseconds with three decimals (the tables' unit).
pub fn micros(ns: u64) -> String {
    format!("{:.3}", ns as f64 / 1_000.0)
}

/// Three floats in the diagnostics' scientific form.
pub fn triple(v: &[f64; 3]) -> String {
    format!("[{:+.4e}, {:+.4e}, {:+.4e}]", v[0], v[1], v[2])
}

/// An uptime as `1h02m03.456s`, `2m03.456s` or `3.456s`.
pub fn uptime_text(ns: u64) -> String {
    let ms = ns / 1_000_000;
    let (h, m, s, frac) = (
        ms / 3_600_000,
        ms / 60_000 % 60,
        ms / 1_000 % 60,
        ms % 1_000,
    );
    if h > 0 {
        format!("{h}h{m:02}m{s:02}.{frac:03}s")
    } else if m > 0 {
        format!("{m}m{s:02}.{frac:03}s")
    } else {
        format!("{s}.{frac:03}s")
    }
}
