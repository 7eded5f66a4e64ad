//! The timer floor: how late a SCHED_FIFO thread wakes from an absolute `clock_nanosleep`,
//! with the daemon's priority and CPU. No control loop can wake more punctually than this on
//! the machine, so it bounds the periodic trigger and, through the share of wake-ups later
//! than the budget, the deadline miss rate any design can reach. Also cyclictest, the
//! standard tool for the same number, when it is installed.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use balance_client::rt::{setup_realtime, RtSettings, DEFAULT_STACK_PREFAULT_BYTES};
use hdrhistogram::Histogram;

use crate::hist::{new_histogram, record};
use crate::procs::{output_file, Guard};

/// `CLOCK_MONOTONIC` now, ns.
pub fn now_ns() -> u64 {
    balance_client::clock::monotonic_now_ns()
}

/// Sleeps until `deadline_ns` on `CLOCK_MONOTONIC`, absolute: the same call the daemon's
/// periodic trigger and the plant use, so the timer floor measures exactly their timer.
pub use balance_client::clock::sleep_until_ns as sleep_until;

/// The real-time settings of a measuring thread: the daemon's, on `cpu` at `priority`,
/// required (a floor measured without SCHED_FIFO would be no floor).
pub fn rt_settings(cpu: Option<usize>, priority: u8, hold_dma_latency: bool) -> RtSettings {
    RtSettings {
        cpu,
        priority,
        lock_memory: true,
        hold_dma_latency,
        required: true,
        stack_prefault_bytes: DEFAULT_STACK_PREFAULT_BYTES,
    }
}

/// Wake-up lateness of `duration` worth of periodic absolute sleeps, ns, measured on a thread
/// of its own (so that SCHED_FIFO never leaks into the suite's main thread), with
/// `/dev/cpu_dma_latency` held at 0 during the run when `hold_dma_latency`.
pub fn timer_floor(
    cpu: Option<usize>,
    priority: u8,
    period_ns: u64,
    duration: Duration,
    hold_dma_latency: bool,
) -> Result<Histogram<u64>, String> {
    let settings = rt_settings(cpu, priority, hold_dma_latency);
    let handle = std::thread::Builder::new()
        .name("bench-timer".into())
        .spawn(move || -> Result<Histogram<u64>, String> {
            // The report holds the /dev/cpu_dma_latency file open; it lives until the thread
            // ends, i.e. exactly for the measurement.
            let _report = setup_realtime(&settings).map_err(|e| e.to_string())?;
            let mut lateness = new_histogram();
            let end = now_ns() + duration.as_nanos() as u64;
            let mut next = now_ns() + period_ns;
            while next < end {
                sleep_until(next);
                let woke = now_ns();
                record(&mut lateness, i128::from(woke) - i128::from(next));
                next += period_ns;
                if next < woke {
                    // Overslept a whole period (a host stall): resynchronise, as the daemon's
                    // periodic trigger does, instead of a burst of zero-lateness wake-ups.
                    next = woke + period_ns;
                }
            }
            // SAFETY: munlockall has no preconditions; the suite itself need not stay locked.
            unsafe {
                libc::munlockall();
            }
            Ok(lateness)
        })
        .map_err(|e| format!("cannot spawn the timer thread: {e}"))?;
    handle
        .join()
        .map_err(|_| "the timer thread panicked".to_string())?
}

/// cyclictest's result: its summary line and its latency histogram.
pub struct Cyclictest {
    /// The command line run.
    pub command: String,
    /// Its summary: total, min, avg, max (µs), overflows, and its dma-latency line.
    pub summary: String,
    /// Its histogram, 1 µs buckets recorded at the bucket value, ns; overflows at the top
    /// bucket.
    pub histogram: Histogram<u64>,
    /// Samples beyond the histogram's range (recorded at the range's end).
    pub overflows: u64,
}

/// Largest latency cyclictest's histogram resolves, µs.
const CYCLICTEST_HIST_US: u64 = 20_000;

/// Whether `cyclictest` is on PATH.
pub fn cyclictest_path() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|dir| dir.join("cyclictest"))
        .find(|p| p.is_file())
}

/// Runs cyclictest with the floor's flags: `-m` (mlockall) `-p` priority `-a` CPU `-i` period
/// `-D` duration `-q`, plus a histogram to a file. It holds `/dev/cpu_dma_latency` at 0 by
/// itself (unless `--laptop`), so compare it with the held timer floor.
pub fn run_cyclictest(
    exe: &Path,
    cpu: Option<usize>,
    priority: u8,
    period_ns: u64,
    duration: Duration,
    scratch: &Path,
) -> Result<Cyclictest, String> {
    let histfile = scratch.join("cyclictest.hist");
    let stdout = scratch.join("cyclictest.out");
    let stderr = scratch.join("cyclictest.err");
    let mut cmd = Command::new(exe);
    cmd.arg("-m")
        .arg(format!("-p{priority}"))
        .arg(format!("-i{}", (period_ns / 1000).max(1)))
        .arg(format!("-D{}", duration.as_secs().max(1)))
        .arg("-q")
        .arg(format!("-h{CYCLICTEST_HIST_US}"))
        .arg(format!("--histfile={}", histfile.display()));
    if let Some(cpu) = cpu {
        cmd.arg(format!("-a{cpu}"));
    }
    let command = format!("{cmd:?}").replace('"', "");
    cmd.stdout(output_file(&stdout).map_err(|e| e.to_string())?)
        .stderr(output_file(&stderr).map_err(|e| e.to_string())?);
    let mut guard = Guard::spawn(&mut cmd, "cyclictest", None)
        .map_err(|e| format!("cannot start cyclictest: {e}"))?;
    let status = guard.wait_for(duration + Duration::from_secs(10));
    guard.kill();
    let out = std::fs::read_to_string(&stdout).unwrap_or_default();
    let err = std::fs::read_to_string(&stderr).unwrap_or_default();
    match status {
        Some(s) if s.success() => {}
        Some(s) => return Err(format!("cyclictest exited with {s}: {}", err.trim())),
        None => return Err("cyclictest did not finish in time; killed".into()),
    }
    let text =
        std::fs::read_to_string(&histfile).map_err(|e| format!("{}: {e}", histfile.display()))?;
    // With --histfile cyclictest writes its summary as comments of that file (Total, Min,
    // Avg, Max in µs) and says on stdout whether it set /dev/cpu_dma_latency.
    let mut summary: Vec<String> = text
        .lines()
        .filter_map(|l| {
            let l = l.strip_prefix("# ")?;
            let (key, value) = l.split_once(':')?;
            let key = key.trim().trim_end_matches(" Latencies");
            matches!(key, "Total" | "Min" | "Avg" | "Max" | "Histogram Overflows").then(|| {
                let value = value.trim().trim_start_matches('0');
                format!("{key} {}", if value.is_empty() { "0" } else { value })
            })
        })
        .collect();
    summary.extend(
        out.lines()
            .chain(err.lines())
            .filter(|l| l.contains("cpu_dma_latency"))
            .map(|l| l.trim_start_matches("# ").to_string()),
    );
    let summary = summary.join(", ");
    let (histogram, overflows) = parse_histogram(&text);
    Ok(Cyclictest {
        command,
        summary,
        histogram,
        overflows,
    })
}

/// Parses cyclictest's `-h` output: lines `<µs> <count>` (one count column per thread; we
/// run one), then `#` comment lines, among them `# Histogram Overflows: <n>`.
fn parse_histogram(text: &str) -> (Histogram<u64>, u64) {
    let mut h = new_histogram();
    let mut overflows = 0;
    for line in text.lines() {
        let line = line.trim();
        if let Some(rest) = line.strip_prefix("# Histogram Overflows:") {
            overflows = rest
                .split_whitespace()
                .filter_map(|v| v.parse::<u64>().ok())
                .sum();
            continue;
        }
        if line.starts_with('#') {
            continue;
        }
        let mut fields = line.split_whitespace().map(str::parse::<u64>);
        if let (Some(Ok(us)), Some(Ok(count))) = (fields.next(), fields.next()) {
            if count > 0 {
                h.saturating_record_n((us * 1000).max(1), count);
            }
        }
    }
    if overflows > 0 {
        h.saturating_record_n(CYCLICTEST_HIST_US * 1000, overflows);
    }
    (h, overflows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cyclictest_histogram_parses() {
        let text = "# Histogram\n000000 000000\n000002 000010\n000003 000090\n\
                    # Total: 000000100\n# Histogram Overflows: 00002\n";
        let (h, overflows) = parse_histogram(text);
        assert_eq!(overflows, 2);
        assert_eq!(h.len(), 102);
        assert_eq!(h.value_at_quantile(0.05), h.highest_equivalent(2000));
        assert!(h.max() >= CYCLICTEST_HIST_US * 1000);
    }
}
