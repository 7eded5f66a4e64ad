//! One name per count and per stage, in every output. balance-client defines them once
//! (`Counters::FIELDS`, `Counters::DERIVED`, `Stage::NAMES`); this runs a real daemon briefly,
//! collects the names every output of that run uses (the exit report's JSON and text,
//! `balancectl status --json` and its table, the `--hlog` tags and the `--record` CSV
//! header), and those of the MCAP `/timing` message, the Python package and the C header, and
//! fails on any that names a count or stage differently, leaves one out or adds one.

use std::collections::BTreeSet;
use std::process::Command;
use std::time::Duration;

use balance_client::{Counters, Stage};
use balance_tests::drive::{drive_for, drive_until_balancing};
use balance_tests::{precondition, read_csv, text, workspace, Namespace, EVENT_LOOP, RUN_LOGS};
use serde_json::Value;

/// Every count's one name, the derived ones included.
fn count_names() -> BTreeSet<String> {
    Counters::all_specs().map(|s| s.name.to_owned()).collect()
}

/// Every stage's one name.
fn stage_names() -> BTreeSet<String> {
    Stage::NAMES.iter().map(|s| s.to_string()).collect()
}

/// The keys of a JSON object.
fn keys(v: &Value, what: &str) -> BTreeSet<String> {
    v.as_object()
        .unwrap_or_else(|| panic!("{what} is not an object: {v}"))
        .keys()
        .cloned()
        .collect()
}

/// Fails naming `output` when `found` is not exactly `expected`.
#[track_caller]
fn same(output: &str, found: BTreeSet<String>, expected: &BTreeSet<String>) {
    let missing: Vec<_> = expected.difference(&found).collect();
    let other: Vec<_> = found.difference(expected).collect();
    assert!(
        missing.is_empty() && other.is_empty(),
        "{output}: names differ from balance-client's tables; missing {missing:?}, \
         named otherwise {other:?}"
    );
}

/// Whether a line of `text` starts with the word `name`: a row of a printed table.
fn has_row(text: &str, name: &str) -> bool {
    text.lines()
        .any(|l| l.split_whitespace().next() == Some(name))
}

/// The `--hlog` tags of every interval.
fn hlog_tags(path: &std::path::Path) -> BTreeSet<String> {
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let whole = &bytes[..bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1)];
    IntervalLogIterator::new(whole)
        .filter_map(|entry| match entry {
            Ok(LogEntry::Interval(h)) => h.tag().map(|t| t.as_str().to_owned()),
            _ => None,
        })
        .collect()
}

#[test]
fn every_output_of_a_real_run_names_counts_and_stages_as_the_tables_do() {
    let ns = Namespace::one_at_a_time("names");
    let config = ns.daemon_config("lqr", EVENT_LOOP);
    let (mut daemon, [record, hlog, _]) = ns.spawn_daemon_writing(&config, RUN_LOGS);
    let mut driver = ns.driver();
    drive_until_balancing(&mut driver, &ns);
    // More than a second, so the hlog closes an interval with every stage in it.
    drive_for(&mut driver, Duration::from_millis(1500));

    let status = ns.balancectl(&["status", "--json"]);
    assert!(status.status.success(), "{}", text(&status.stderr));
    let status: Value = serde_json::from_slice(&status.stdout).expect("status --json is JSON");
    let table = ns.balancectl(&["status"]);
    assert!(table.status.success(), "{}", text(&table.stderr));
    let table = text(&table.stdout);

    drop(driver);
    ns.terminate_daemon(&mut daemon, "daemon");
    let (counts, stages) = (count_names(), stage_names());

    // The exit report for programs, and balancectl status as JSON: the same two objects.
    let json: Value = serde_json::from_str(&ns.read("report.json")).expect("report JSON");
    for (output, v) in [("--report-json", &json), ("status --json", &status)] {
        same(
            &format!("{output} counters"),
            keys(&v["counters"], "counters"),
            &counts,
        );
        same(
            &format!("{output} latency_ns"),
            keys(&v["latency_ns"], "latency_ns"),
            &stages,
        );
    }

    // The exit report for people, and balancectl status as a table.
    let human = ns.read("daemon.out");
    for spec in Counters::FIELDS {
        let value = json["counters"][spec.name].as_u64().unwrap();
        let shown = format!("{} {value}", spec.name);
        assert!(
            human.contains(&shown),
            "the exit report lacks {shown:?}:\n{human}"
        );
    }
    for stage in Stage::NAMES {
        assert!(
            has_row(&human, stage),
            "the exit report has no row {stage}:\n{human}"
        );
    }
    for name in counts.iter().chain(&stages) {
        assert!(
            has_row(&table, name),
            "the status table has no row {name}:\n{table}"
        );
    }

    // The interval log's tags and the record's stage columns.
    same("--hlog tags", hlog_tags(&hlog), &stages);
    let (header, _) = read_csv(&record);
    let columns: BTreeSet<String> = header
        .iter()
        .filter(|c| *c != "stamp_ns")
        .filter_map(|c| c.strip_suffix("_ns").map(str::to_owned))
        .collect();
    same("--record CSV stage columns", columns, &stages);

    // An MCAP record's /timing fields: the stage names with `_us`.
    let timing = balance_foxglove::topics::TimingMessage::default();
    let timing: BTreeSet<String> = keys(&serde_json::to_value(timing).unwrap(), "/timing")
        .iter()
        .filter_map(|k| k.strip_suffix("_us").map(str::to_owned))
        .collect();
    same("MCAP /timing", timing, &stages);

    // The C header: the fields of balanced_Counters, the stage row macros.
    let header = std::fs::read_to_string(workspace().join("client-lib/include/balance_client.h"))
        .expect("the C header");
    let body = header
        .split("typedef struct balanced_Counters {")
        .nth(1)
        .and_then(|rest| rest.split("} balanced_Counters;").next())
        .expect("balanced_Counters in the header");
    let c_fields: BTreeSet<String> = body
        .lines()
        .filter_map(|l| l.trim().strip_prefix("uint64_t "))
        .map(|f| f.trim_end_matches(';').to_owned())
        .collect();
    let fields: BTreeSet<String> = Counters::FIELDS.iter().map(|s| s.name.to_owned()).collect();
    same("C balanced_Counters", c_fields, &fields);
    let c_stages: BTreeSet<String> = header
        .lines()
        .filter_map(|l| l.strip_prefix("#define balanced_Telemetry_STAGE_"))
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_lowercase)
        .collect();
    same("C balanced_Telemetry_STAGE_*", c_stages, &stages);

    // The Python package's field and stage names (its messages module is plain ctypes, read
    // here without the iceoryx2 wheel the package needs to connect).
    let script = "import importlib.util, json, sys\n\
                  spec = importlib.util.spec_from_file_location('m', sys.argv[1])\n\
                  m = importlib.util.module_from_spec(spec)\n\
                  spec.loader.exec_module(m)\n\
                  print(json.dumps({'fields': list(m.Counters.FIELDS), \
                  'derived': list(m.Counters.DERIVED), 'stages': list(m.STAGE_NAMES), \
                  'telemetry_stages': list(m.Telemetry.STAGE_NAMES)}))";
    let messages = workspace().join("client-lib/python/src/balance_client/messages.py");
    let python = Command::new("python3")
        .args(["-c", script])
        .arg(&messages)
        .output();
    let ran = python.as_ref().is_ok_and(|o| o.status.success());
    if precondition(ran, "python3 to read the Python package's names") {
        let py: Value = serde_json::from_slice(&python.unwrap().stdout).expect("JSON");
        let list = |key: &str| -> Vec<String> {
            serde_json::from_value(py[key].clone()).expect("a list of names")
        };
        let in_order: Vec<String> = Counters::FIELDS.iter().map(|s| s.name.to_owned()).collect();
        assert_eq!(list("fields"), in_order, "Python Counters.FIELDS");
        let derived: Vec<String> = Counters::DERIVED
            .iter()
            .map(|s| s.name.to_owned())
            .collect();
        assert_eq!(list("derived"), derived, "Python Counters.DERIVED");
        let stages_in_order: Vec<String> = Stage::NAMES.iter().map(|s| s.to_string()).collect();
        assert_eq!(list("stages"), stages_in_order, "Python STAGE_NAMES");
        assert_eq!(
            list("telemetry_stages"),
            stages_in_order,
            "Telemetry.STAGE_NAMES"
        );
    }
}
