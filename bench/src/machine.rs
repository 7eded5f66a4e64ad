//! What the numbers were measured on: kernel, CPU, preemption model, RT throttling, date and
//! commit. A latency without these is not a result.

use std::process::Command;

/// The machine and source a suite ran on.
#[derive(Debug, Clone)]
pub struct Machine {
    /// `uname -r`.
    pub kernel: String,
    /// `uname -v` (carries PREEMPT, PREEMPT_DYNAMIC or PREEMPT_RT).
    pub kernel_version: String,
    /// The preemption model in words.
    pub preemption: String,
    /// `model name` of /proc/cpuinfo and the number of online CPUs.
    pub cpu: String,
    /// `sched_rt_runtime_us` and `sched_rt_period_us`, with what they mean ([`rt_throttling`]).
    pub rt_throttling: String,
    /// UTC date and time.
    pub date: String,
    /// `git rev-parse HEAD`, with "(dirty)" when the work tree has changes.
    pub commit: String,
    /// Whether the hypervisor flag is set in /proc/cpuinfo.
    pub virtualised: bool,
    /// /proc/loadavg when the suite started: other work on the machine shows here.
    pub load_before: String,
}

/// The 1, 5 and 15 minute load averages.
pub fn load_average() -> String {
    read("/proc/loadavg")
        .map(|l| l.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|| "?".into())
}

fn run(cmd: &str, args: &[&str]) -> Option<String> {
    let out = Command::new(cmd).args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn read(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_string())
}

/// Whether the kernel throttles RT tasks with these settings (µs). -1 is "no limit", and the
/// kernel skips the check when the runtime is at least the period (`sched_rt_runtime_exceeded`
/// in kernel/sched/rt.c), so only 0 <= runtime < period throttles: the same rule as
/// `balance_client::rt::throttling_note`, which the daemon prints for the spin wait.
pub fn rt_throttled(runtime_us: i64, period_us: i64) -> bool {
    (0..period_us).contains(&runtime_us)
}

/// The machine table's RT-throttling line for `sched_rt_runtime_us` and `sched_rt_period_us`
/// (µs): off, or on with how long RT tasks stop. The stop only comes once a CPU's RT tasks have
/// used the whole runtime, which a spinning SCHED_FIFO thread (the spin wait) does and a loop
/// that sleeps most of each period does not, so the line says which kind it hits.
pub fn rt_throttling(runtime_us: i64, period_us: i64) -> String {
    let settings = format!("sched_rt_runtime_us = {runtime_us}, sched_rt_period_us = {period_us}");
    if runtime_us < 0 {
        format!("off ({settings}: no limit)")
    } else if !rt_throttled(runtime_us, period_us) {
        format!("off ({settings}: the runtime covers the whole period)")
    } else {
        format!(
            "on ({settings}): RT tasks stop for {} ms of every {} ms once they have run {} ms of \
             it on a CPU, which a spinning SCHED_FIFO thread does",
            ms(period_us - runtime_us),
            ms(period_us),
            ms(runtime_us)
        )
    }
}

/// µs as ms, without trailing zeros: 50000 → "50", 49500 → "49.5".
fn ms(us: i64) -> String {
    let text = format!("{:.3}", us as f64 / 1e3);
    text.trim_end_matches('0').trim_end_matches('.').to_string()
}

impl Machine {
    /// Reads everything now.
    pub fn probe() -> Machine {
        let kernel = run("uname", &["-r"]).unwrap_or_else(|| "unknown".into());
        let kernel_version = run("uname", &["-v"]).unwrap_or_else(|| "unknown".into());
        let realtime = read("/sys/kernel/realtime").is_some_and(|v| v == "1");
        // PREEMPT_DYNAMIC kernels say which model is active in debugfs, when it is mounted.
        let dynamic = read("/sys/kernel/debug/sched/preempt")
            .and_then(|s| {
                s.split_whitespace()
                    .find(|w| w.starts_with('('))
                    .map(|w| w.trim_matches(|c| c == '(' || c == ')').to_string())
            })
            .map(|m| format!(", active model {m}"))
            .unwrap_or_else(|| ", active model not readable (debugfs not mounted)".into());
        let preemption = if realtime || kernel_version.contains("PREEMPT_RT") {
            "PREEMPT_RT (/sys/kernel/realtime = 1)".to_string()
        } else if kernel_version.contains("PREEMPT_DYNAMIC") {
            format!("PREEMPT_DYNAMIC, not PREEMPT_RT (no /sys/kernel/realtime){dynamic}")
        } else if kernel_version.contains("PREEMPT") {
            "PREEMPT (full), not PREEMPT_RT".to_string()
        } else {
            "no forced preemption (voluntary or none), not PREEMPT_RT".to_string()
        };
        let cpuinfo = read("/proc/cpuinfo").unwrap_or_default();
        let model = cpuinfo
            .lines()
            .find(|l| l.starts_with("model name"))
            .and_then(|l| l.split(':').nth(1))
            .map(|m| m.trim().to_string())
            .unwrap_or_else(|| "unknown".into());
        let virtualised = cpuinfo
            .lines()
            .any(|l| l.starts_with("flags") && l.split_whitespace().any(|f| f == "hypervisor"));
        let cpus = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        let cpu = format!(
            "{model}, {cpus} CPUs{}",
            if virtualised {
                " (virtual machine: hypervisor flag set)"
            } else {
                ""
            }
        );
        let rt_us = |path: &str| read(path).and_then(|v| v.parse::<i64>().ok());
        let rt_throttling = match (
            rt_us("/proc/sys/kernel/sched_rt_runtime_us"),
            rt_us("/proc/sys/kernel/sched_rt_period_us"),
        ) {
            (Some(runtime), Some(period)) => rt_throttling(runtime, period),
            _ => "not readable (/proc/sys/kernel/sched_rt_{runtime,period}_us)".to_string(),
        };
        let date = run("date", &["-u", "+%Y-%m-%d %H:%M:%S UTC"]).unwrap_or_else(|| "?".into());
        let root = crate::product::workspace();
        let root = root.to_string_lossy();
        let commit = run("git", &["-C", &root, "rev-parse", "HEAD"])
            .map(|c| {
                let dirty = run("git", &["-C", &root, "status", "--porcelain"])
                    .is_some_and(|s| !s.is_empty());
                if dirty {
                    format!("{c} (dirty work tree)")
                } else {
                    c
                }
            })
            .unwrap_or_else(|| "unknown (no git)".into());
        Machine {
            kernel,
            kernel_version,
            preemption,
            cpu,
            rt_throttling,
            date,
            commit,
            virtualised,
            load_before: load_average(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rt_throttling_is_off_for_minus_one_and_for_a_runtime_of_the_whole_period() {
        let off = rt_throttling(-1, 1_000_000);
        assert!(off.starts_with("off (sched_rt_runtime_us = -1,"), "{off}");
        assert!(!off.contains("stop"), "{off}");
        let equal = rt_throttling(1_000_000, 1_000_000);
        assert!(equal.starts_with("off ("), "{equal}");
        assert!(equal.contains("covers the whole period"), "{equal}");
        assert!(!equal.contains("stop"), "{equal}");
    }

    #[test]
    fn rt_throttling_on_says_how_long_rt_tasks_stop() {
        let on = rt_throttling(950_000, 1_000_000);
        assert!(on.starts_with("on (sched_rt_runtime_us = 950000"), "{on}");
        assert!(
            on.contains("RT tasks stop for 50 ms of every 1000 ms once they have run 950 ms"),
            "{on}"
        );
        assert!(rt_throttling(950_500, 1_000_000).contains("stop for 49.5 ms"));
    }

    #[test]
    fn rt_throttling_agrees_with_the_daemons_spin_note() {
        for (runtime, period) in [
            (-1, 1_000_000),
            (0, 1_000_000),
            (950_000, 1_000_000),
            (999_999, 1_000_000),
            (1_000_000, 1_000_000),
            (500, 0),
        ] {
            assert_eq!(
                rt_throttled(runtime, period),
                balance_client::rt::throttling_note(runtime, period).is_some(),
                "{runtime} of {period}"
            );
        }
    }
}
