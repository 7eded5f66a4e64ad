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
    /// `sched_rt_runtime_us` of `sched_rt_period_us`, with what it means.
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
        let runtime = read("/proc/sys/kernel/sched_rt_runtime_us").unwrap_or_else(|| "?".into());
        let period = read("/proc/sys/kernel/sched_rt_period_us").unwrap_or_else(|| "?".into());
        let rt_throttling = if runtime == "-1" {
            "off (sched_rt_runtime_us = -1)".to_string()
        } else {
            format!(
                "on: sched_rt_runtime_us = {runtime} of sched_rt_period_us = {period} (a \
                 spinning SCHED_FIFO thread is stopped for the rest of every period)"
            )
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
