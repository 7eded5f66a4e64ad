//! The realtime closed loop, in a test binary of its own: cargo runs test binaries one after
//! another, so the lockstep tests (which load both cores flat out) cannot starve this one's
//! plant of CPU and make a timing failure out of a scheduling one.

use std::sync::Mutex;
use std::time::Duration;

use balance_tests::{read_csv, terminate, Namespace};

/// The realtime tests run one at a time, for the same reason this binary exists.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn report_value(report: &str, label: &str) -> u64 {
    let start = report
        .find(label)
        .unwrap_or_else(|| panic!("{label:?} not in report:\n{report}"))
        + label.len();
    report[start..]
        .trim_start()
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no number after {label:?} in:\n{report}"))
}

#[test]
fn realtime_loop_balances_and_counts_every_cycle() {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let ns = Namespace::new("realtime");
    let config = ns.daemon_config("ahsmc", "trigger = \"on-state\"\nwait = \"event\"");
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let plant_csv = ns.path("plant.csv");
    let plant = ns
        .plant("paper-nominal.toml", "realtime", &plant_csv)
        .args(["--duration", "5", "--rt-priority", "5"])
        .output()
        .expect("balance-plant runs");
    let daemon_exit = terminate(&mut daemon, Duration::from_secs(10));
    let plant_out = String::from_utf8_lossy(&plant.stdout);
    assert!(
        plant.status.success(),
        "{}",
        String::from_utf8_lossy(&plant.stderr)
    );
    assert_eq!(daemon_exit, Some(0), "daemon: {}", ns.read("daemon.err"));

    let (header, rows) = read_csv(&plant_csv);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (theta, x) = (col("theta"), col("x"));
    let value = |row: &Vec<String>, c: usize| row[c].parse::<f64>().unwrap();
    assert_eq!(rows.len(), 5_000, "5 s at 1 kHz");
    let max_theta = rows
        .iter()
        .map(|r| value(r, theta).abs())
        .fold(0.0, f64::max);
    assert!(
        max_theta < 0.5,
        "the robot must stay up: max |theta| {max_theta}"
    );
    let final_x = value(rows.last().unwrap(), x);
    assert!(
        final_x > 0.8 && final_x < 1.2,
        "x approaches 1 m: {final_x}"
    );

    let report = ns.read("daemon.out");
    let cycles = report_value(&report, "cycles");
    let answered = report_value(&report, "answered");
    let rejected = report_value(&report, "rejected");
    assert_eq!(report_value(&report, "allocator fallbacks"), 0, "{report}");
    // Every cycle the daemon ran answered its sample; the plant sent 5000 samples, of which a
    // few may be lost while the subscriber connects.
    assert_eq!(
        cycles, answered,
        "every cycle published a command\n{report}"
    );
    assert_eq!(rejected, 0, "{report}");
    assert!(
        (4_900..=5_000).contains(&cycles),
        "daemon cycles {cycles}\n{report}"
    );
    assert!(report.contains("deadline misses"), "{report}");
    assert!(report.contains("ring drops"), "{report}");
    assert!(plant_out.contains("with a fresh command"), "{plant_out}");
}

#[test]
fn hybrid_wait_balances_with_spin_like_latency() {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let ns = Namespace::new("hybrid");
    let config = ns.daemon_config("hsmc", "trigger = \"on-state\"\nwait = \"hybrid\"");
    let mut daemon = ns.spawn_daemon(&config, &[]);
    let plant_csv = ns.path("plant.csv");
    let plant = ns
        .plant("paper-nominal.toml", "realtime", &plant_csv)
        .args(["--duration", "3", "--rt-priority", "5"])
        .output()
        .expect("balance-plant runs");
    let daemon_exit = terminate(&mut daemon, Duration::from_secs(10));
    assert!(
        plant.status.success(),
        "{}",
        String::from_utf8_lossy(&plant.stderr)
    );
    assert_eq!(daemon_exit, Some(0), "daemon: {}", ns.read("daemon.err"));
    let (header, rows) = read_csv(&plant_csv);
    let theta = header.iter().position(|h| h == "theta").unwrap();
    let max_theta = rows
        .iter()
        .map(|r| r[theta].parse::<f64>().unwrap().abs())
        .fold(0.0, f64::max);
    assert_eq!(rows.len(), 3_000, "the robot stayed up for 3 s");
    assert!(max_theta < 0.5, "max |theta| {max_theta}");
    let report = ns.read("daemon.out");
    assert_eq!(report_value(&report, "allocator fallbacks"), 0, "{report}");
    assert!(report_value(&report, "cycles") >= 2_900, "{report}");
}
