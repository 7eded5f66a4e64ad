//! `balancectl list`: every robot with a telemetry service under one prefix and root, what its
//! daemon is doing, and what is wrong with those that have no running daemon. The robots come
//! from iceoryx2's service files ([`balance_client::list_robots`]); the mode, controller and
//! uptime from each live daemon's telemetry, read through one [`Monitor`] per robot, all
//! waited for at once so that the listing takes one `--timeout-ms` however many robots run.
//!
//! A robot whose daemon died (its node is dead) or whose daemon is silent is listed as such,
//! never left out: "my robot is gone" is what an operator runs `list` to find out.

use std::io::{self, Write as _};
use std::time::Instant;

use balance_client::discovery::ipc_root;
use balance_client::{list_robots, DaemonNode, IpcSettings, Monitor, RobotListError, Telemetry};
use serde_json::{json, Value};

use super::{CommandRunError, POLL_SLICE};
use balance_client::status_report::{code_name, mode_text, uptime_text};

/// What `list` found of one robot.
enum Found {
    /// Its daemon publishes telemetry.
    Running(Box<Telemetry>),
    /// Its daemon's node lives but sent no telemetry within the timeout (stuck, or still
    /// starting).
    Silent,
    /// Its daemon died without cleaning up.
    Dead,
    /// Only other processes hold its service open.
    NoDaemon,
    /// iceoryx2 cannot tell whether a daemon lives, and no telemetry came.
    Unknown,
    /// Its services could not be opened or read: the reason.
    Unreadable(String),
}

impl Found {
    /// The `daemon` word of the table and the JSON.
    fn word(&self) -> &'static str {
        match self {
            Found::Running(_) => "running",
            Found::Silent => "silent",
            Found::Dead => "dead",
            Found::NoDaemon => "none",
            Found::Unknown => "unknown",
            Found::Unreadable(_) => "unreadable",
        }
    }

    /// Why a robot without telemetry has none, in words; `None` for a running one.
    fn note(&self, robot: &str, timeout_ms: u64) -> Option<String> {
        Some(match self {
            Found::Running(_) => return None,
            Found::Silent => {
                format!("its daemon's process lives but sent no telemetry within {timeout_ms} ms")
            }
            Found::Dead => format!(
                "its daemon died without cleaning up (killed or crashed); iceoryx2 reclaims \
                 what it left when the next process of this prefix starts (a new daemon for \
                 {robot}, a driver, balancectl)"
            ),
            Found::NoDaemon => {
                "no daemon: only other processes (monitors) hold its telemetry service open"
                    .to_owned()
            }
            Found::Unknown => format!(
                "iceoryx2 cannot see whether its daemon lives (another user's process?), and no \
                 telemetry came within {timeout_ms} ms"
            ),
            Found::Unreadable(reason) => reason.clone(),
        })
    }
}

/// One row of the listing.
struct Row {
    robot: String,
    pid: Option<i32>,
    found: Found,
}

/// Lists, prints, and exits 0 when iceoryx2 could be read (an empty listing included: "no
/// robots" on stderr), 1 when it could not.
pub(super) fn list(ipc: &IpcSettings, timeout_ms: u64, json: bool) -> Result<(), CommandRunError> {
    let robots = list_robots(ipc).map_err(|e| match e {
        RobotListError::InvalidIpcSettings(_) => CommandRunError::Usage(e.to_string()),
        other => CommandRunError::Unreachable(other.to_string()),
    })?;
    let rows = read_telemetry(robots, ipc, timeout_ms);
    let root = ipc_root(ipc);
    let mut out = io::stdout().lock();
    if json {
        let text = serde_json::to_string_pretty(&list_json(ipc, &rows, timeout_ms))
            .map_err(|e| CommandRunError::Unreachable(format!("cannot encode JSON: {e}")))?;
        let _ = writeln!(out, "{text}");
    } else if !rows.is_empty() {
        let _ = write!(out, "{}", list_table(&rows, timeout_ms));
    }
    if rows.is_empty() {
        // A root that does not exist is the likelier mistake: no daemon ever ran with it.
        let hint = if root.exists() {
            ""
        } else {
            " (that root does not exist: compare --ipc-root with the daemon's ipc.root_path)"
        };
        let _ = writeln!(
            io::stderr(),
            "balancectl: no robots under ipc prefix {:?} and root {}: no daemon runs there{hint}",
            ipc.prefix,
            root.display()
        );
    }
    Ok(())
}

/// Opens a monitor for every robot whose daemon may be alive and waits, up to the timeout in
/// all, until each has shown telemetry. A dead or absent daemon is not waited for: nothing
/// would come, and opening its service would only reclaim the dead node's files, which is the
/// next daemon's business, not a listing's.
fn read_telemetry(
    robots: Vec<balance_client::RobotService>,
    ipc: &IpcSettings,
    timeout_ms: u64,
) -> Vec<Row> {
    let mut rows = Vec::with_capacity(robots.len());
    let mut monitors: Vec<(usize, Monitor)> = Vec::new();
    for service in robots {
        let (pid, found) = match service.daemon {
            DaemonNode::Alive { pid } => (Some(pid), Found::Silent),
            DaemonNode::Dead { pid } => (Some(pid), Found::Dead),
            DaemonNode::Absent => (None, Found::NoDaemon),
            DaemonNode::Unknown => (None, Found::Unknown),
        };
        let waits = matches!(found, Found::Silent | Found::Unknown);
        let mut row = Row {
            robot: service.robot,
            pid,
            found,
        };
        if waits {
            match Monitor::builder(&row.robot).ipc(ipc.clone()).create() {
                Ok(monitor) => monitors.push((rows.len(), monitor)),
                Err(e) => row.found = Found::Unreadable(format!("cannot connect: {e}")),
            }
        }
        rows.push(row);
    }
    let deadline = Instant::now() + std::time::Duration::from_millis(timeout_ms);
    while !monitors.is_empty() {
        monitors.retain_mut(|(index, monitor)| match monitor.latest_telemetry() {
            Ok(Some(t)) => {
                rows[*index].found = Found::Running(Box::new(t));
                false
            }
            Ok(None) => true,
            Err(e) => {
                rows[*index].found =
                    Found::Unreadable(format!("cannot receive its telemetry: {e}"));
                false
            }
        });
        let now = Instant::now();
        if now >= deadline {
            break;
        }
        if let Some((_, monitor)) = monitors.first_mut() {
            // Wakes early on this robot's telemetry; the others are polled each slice. A
            // failed or interrupted wait only ends the slice: the next poll reports errors.
            let _ = monitor.wait_telemetry((deadline - now).min(POLL_SLICE));
        }
    }
    rows
}

fn list_table(rows: &[Row], timeout_ms: u64) -> String {
    let header = ["robot", "daemon", "mode", "controller", "uptime"];
    let cells: Vec<[String; 5]> = rows
        .iter()
        .map(|row| {
            let daemon = match row.pid {
                Some(pid) => format!("{} (pid {pid})", row.found.word()),
                None => row.found.word().to_owned(),
            };
            let (mode, controller, uptime) = match &row.found {
                Found::Running(t) => (
                    mode_text(t),
                    t.controller().unwrap_or("unknown").to_owned(),
                    uptime_text(t.uptime_ns),
                ),
                _ => ("-".to_owned(), "-".to_owned(), "-".to_owned()),
            };
            [row.robot.clone(), daemon, mode, controller, uptime]
        })
        .collect();
    let mut widths = header.map(str::len);
    for row in &cells {
        for (width, cell) in widths.iter_mut().zip(row) {
            *width = (*width).max(cell.chars().count());
        }
    }
    let line = |cells: &[&str], note: Option<String>| {
        let mut text = String::new();
        for (i, (cell, width)) in cells.iter().zip(widths).enumerate() {
            if i + 1 == cells.len() && note.is_none() {
                text.push_str(cell);
            } else {
                text.push_str(&format!("{cell:<width$}  "));
            }
        }
        if let Some(note) = note {
            text.push_str(&note);
        }
        text.push('\n');
        text
    };
    let mut text = line(&header, None);
    for (row, cells) in rows.iter().zip(&cells) {
        let cells: Vec<&str> = cells.iter().map(String::as_str).collect();
        text.push_str(&line(&cells, row.found.note(&row.robot, timeout_ms)));
    }
    text
}

/// `{"ipc_prefix", "ipc_root", "robots": [...]}`, one object per robot with the same keys
/// whatever was found (null where nothing is known), so a script reads every row alike.
fn list_json(ipc: &IpcSettings, rows: &[Row], timeout_ms: u64) -> Value {
    let robots: Vec<Value> = rows
        .iter()
        .map(|row| {
            let telemetry = match &row.found {
                Found::Running(t) => Some(t),
                _ => None,
            };
            json!({
                "robot": row.robot,
                "daemon": row.found.word(),
                "pid": row.pid,
                "mode": telemetry.map(|t| code_name(t.decode_mode())),
                "fault": telemetry.map(|t| code_name(t.decode_fault())),
                "controller": telemetry.map(|t| t.controller().unwrap_or("unknown")),
                "uptime_ns": telemetry.map(|t| t.uptime_ns),
                "note": row.found.note(&row.robot, timeout_ms),
            })
        })
        .collect();
    json!({
        "ipc_prefix": ipc.prefix,
        "ipc_root": ipc_root(ipc).display().to_string(),
        "robots": robots,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use balance_client::{FaultCode, Mode};

    fn rows() -> Vec<Row> {
        let mut t = Telemetry {
            mode: Mode::Fault.code(),
            fault: FaultCode::Fall.code(),
            uptime_ns: 61_500_000_000,
            ..Telemetry::zeroed()
        };
        t.set_controller("lqr");
        vec![
            Row {
                robot: "alpha".into(),
                pid: Some(41),
                found: Found::Running(Box::new(t)),
            },
            Row {
                robot: "zulu-long-name".into(),
                pid: Some(99),
                found: Found::Dead,
            },
        ]
    }

    #[test]
    fn the_table_aligns_columns_and_explains_a_robot_without_a_daemon() {
        let table = list_table(&rows(), 1000);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 3, "{table}");
        assert!(lines[0].starts_with("robot           daemon"), "{table}");
        assert!(
            lines[1].starts_with("alpha           running (pid 41)  fault (fall)  lqr"),
            "{table}"
        );
        assert!(lines[1].ends_with("1m01.500s"), "{table}");
        assert!(
            lines[2].starts_with("zulu-long-name  dead (pid 99)     -"),
            "{table}"
        );
        assert!(lines[2].contains("died without cleaning up"), "{table}");
        // Every column starts where its header does.
        let at = |line: &str, word: &str| line.find(word).unwrap();
        assert_eq!(at(lines[0], "mode"), at(lines[1], "fault (fall)"));
        assert_eq!(at(lines[0], "uptime"), at(lines[1], "1m01.500s"));
    }

    #[test]
    fn json_rows_have_the_same_keys_with_nulls_for_the_unknown() {
        let v = list_json(&IpcSettings::with_prefix("p_"), &rows(), 1000);
        assert_eq!(v["ipc_prefix"], "p_");
        let robots = v["robots"].as_array().unwrap();
        assert_eq!(robots[0]["daemon"], "running");
        assert_eq!(robots[0]["mode"], "fault");
        assert_eq!(robots[0]["fault"], "fall");
        assert_eq!(robots[0]["controller"], "lqr");
        assert_eq!(robots[0]["uptime_ns"], 61_500_000_000u64);
        assert!(robots[0]["note"].is_null());
        assert_eq!(robots[1]["daemon"], "dead");
        assert_eq!(robots[1]["pid"], 99);
        assert!(robots[1]["mode"].is_null());
        let keys = |o: &Value| o.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
        assert_eq!(keys(&robots[0]), keys(&robots[1]));
    }
}
