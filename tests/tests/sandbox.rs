//! The daemon and the simulated driver under the sandbox of their systemd units, as far as
//! a machine without systemd as PID 1 can build it, each process in a sandbox of its own as
//! two units are: a network namespace (`PrivateNetwork=yes`), a mount namespace with a private
//! /dev that holds the host's /dev/shm (`PrivateDevices=yes`), a /proc that shows only
//! processes (`ProtectProc=invisible`, `ProcSubset=pid`), a read-only root with the test's
//! directory writable (`ProtectSystem=strict` with `RuntimeDirectory=`), one unprivileged user
//! with no capability and no new privileges (`User=`, `CapabilityBoundingSet=`,
//! `NoNewPrivileges=yes`), and a user namespace of its own (`PrivateUsers=yes`). The closed
//! loop must still run: iceoryx2's shared memory and events reach across all of it.
//!
//! Not built here, because only systemd builds them: the seccomp filter
//! (`SystemCallFilter=`, `MemoryDenyWriteExecute=`), the cgroup device and IP filters, and the
//! raised rlimits (`LimitRTPRIO=`); see "Installing as a service" in README.md.

use std::os::unix::fs::{chown, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use balance_tests::{
    assert_success, binary, config_file, count_after, one_at_a_time, precondition, terminate, text,
    Namespace, Reaped,
};

/// The service user of the sandbox: nobody, which owns nothing else the test touches.
const USER: u32 = 65534;

/// The unit's mounts, built as root in the new mount namespace; then the unit's user without
/// capabilities, in a user namespace of its own that maps it to itself, runs "$@". `$WRITABLE`
/// stays writable under the read-only root, as `RuntimeDirectory=` and `StateDirectory=` do.
const SANDBOX: &str = r#"set -e
dev=$(mktemp -d)
mount -t tmpfs -o mode=0755,nosuid,noexec tmpfs "$dev"
for node in null zero full random urandom tty; do
  touch "$dev/$node"
  mount --bind "/dev/$node" "$dev/$node"
done
mkdir "$dev/shm"
mount --bind /dev/shm "$dev/shm"
ln -s /proc/self/fd "$dev/fd"
mount --move "$dev" /dev
mount -t proc -o nosuid,nodev,noexec,hidepid=invisible,subset=pid proc /proc
mount --bind "$WRITABLE" "$WRITABLE"
mount -o remount,bind,ro /
exec setpriv --reuid=65534 --regid=65534 --clear-groups --bounding-set=-all --inh-caps=-all \
  --no-new-privs -- unshare --user --map-current-user -- "$@"
"#;

/// `program args…` inside a fresh sandbox; `writable` is the one directory it may write.
fn sandboxed(writable: &Path, program: &Path) -> Command {
    let mut cmd = Command::new("unshare");
    cmd.args(["--net", "--mount", "--propagation", "private", "sh", "-c"])
        .arg(SANDBOX)
        .arg("sh")
        .arg(program)
        .env("WRITABLE", writable)
        .stdin(Stdio::null());
    cmd
}

/// A copy of a workspace binary that the sandbox's user can run (the target directory may
/// sit below one only root can enter).
fn runnable_copy(name: &str, dir: &Path) -> PathBuf {
    let copy = dir.join(name);
    std::fs::copy(binary(name), &copy).unwrap();
    std::fs::set_permissions(&copy, std::fs::Permissions::from_mode(0o755)).unwrap();
    copy
}

/// `/etc/balanced` as installed: the service config with the robot, gains and scenarios.
fn installed_etc(dir: &Path) -> PathBuf {
    let etc = dir.join("etc-balanced");
    for sub in ["gains", "scenarios"] {
        std::fs::create_dir_all(etc.join(sub)).unwrap();
    }
    for (from, to) in [
        ("systemd/balanced.toml", "balanced.toml"),
        ("robot.toml", "robot.toml"),
        ("gains/default.toml", "gains/default.toml"),
        (
            "scenarios/paper-nominal.toml",
            "scenarios/paper-nominal.toml",
        ),
    ] {
        std::fs::copy(config_file(from), etc.join(to)).unwrap();
    }
    etc
}

/// `key: value` lines a probe printed.
fn probe_value<'a>(out: &'a str, key: &str) -> &'a str {
    out.lines()
        .find_map(|l| l.strip_prefix(key)?.strip_prefix(": "))
        .unwrap_or_else(|| panic!("no {key} in the probe's output:\n{out}"))
        .trim()
}

#[test]
fn daemon_and_driver_close_the_loop_each_in_its_units_sandbox() {
    let _turn = one_at_a_time();
    // SAFETY: geteuid(2) cannot fail.
    let root = unsafe { libc::geteuid() } == 0;
    let ns = Namespace::new("sandbox");
    std::fs::set_permissions(&ns.dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let probe = sandboxed(&ns.dir, Path::new("sh"))
        .args([
            "-c",
            "echo uid: $(id -u); \
             echo capabilities: $(sed -n 's/^CapEff:\\s*//p' /proc/self/status); \
             echo shm: $(stat -L -c %d:%i /dev/shm); \
             echo dma: $(test -e /dev/cpu_dma_latency && echo present || echo absent); \
             echo interfaces: $(tail -n +3 /proc/self/net/dev | cut -d: -f1 | tr -d ' '); \
             echo pid 1: $(test -e /proc/1 && echo visible || echo invisible); \
             echo proc sys: $(test -e /proc/sys && echo present || echo absent); \
             echo root: $(touch /sandbox-probe 2>/dev/null && echo writable || echo read-only)",
        ])
        .output();
    let built = matches!(&probe, Ok(out) if out.status.success());
    if !precondition(
        root && built,
        &format!(
            "root, util-linux's unshare and setpriv, mount namespaces and unprivileged user \
             namespaces, to build the units' sandbox ({probe:?})"
        ),
    ) {
        return;
    }
    let said = text(&probe.expect("checked above").stdout);
    println!("the sandbox, from inside:\n{said}");
    // The unit's user without any capability.
    assert_eq!(probe_value(&said, "uid"), USER.to_string());
    assert_eq!(probe_value(&said, "capabilities"), "0000000000000000");
    // A private /dev that holds the host's very /dev/shm, and nothing like cpu_dma_latency.
    let host_shm = std::fs::metadata("/dev/shm").unwrap();
    use std::os::unix::fs::MetadataExt;
    assert_eq!(
        probe_value(&said, "shm"),
        format!("{}:{}", host_shm.dev(), host_shm.ino())
    );
    assert_eq!(probe_value(&said, "dma"), "absent");
    // Its own network namespace (loopback only), no other user's processes and no /proc/sys,
    // a read-only root.
    assert_eq!(probe_value(&said, "interfaces"), "lo");
    assert_eq!(probe_value(&said, "pid 1"), "invisible");
    assert_eq!(probe_value(&said, "proc sys"), "absent");
    assert_eq!(probe_value(&said, "root"), "read-only");

    // The installed files and a runtime directory of the service user's, mode 0700.
    let etc = installed_etc(&ns.dir);
    let daemon_bin = runnable_copy("balanced", &ns.dir);
    let plant_bin = runnable_copy("balance-plant", &ns.dir);
    let run = ns.path("run-balanced");
    std::fs::create_dir(&run).unwrap();
    std::fs::set_permissions(&run, std::fs::Permissions::from_mode(0o700)).unwrap();
    chown(&run, Some(USER), Some(USER)).unwrap();
    let ipc_root = run.join("iceoryx2");
    let out_dir = ns.path("out");
    std::fs::create_dir(&out_dir).unwrap();
    chown(&out_dir, Some(USER), Some(USER)).unwrap();

    // The service config with this test's names. rt.required = false: the sandbox gives no
    // capability and this host's rlimits are what they are (no systemd raises them), so
    // the real-time steps may fail; the log says which and why.
    let report = out_dir.join("report.json");
    let mut daemon = Reaped(
        sandboxed(&ns.dir, &daemon_bin)
            .arg("--config")
            .arg(etc.join("balanced.toml"))
            .args(["--set", &format!("robot_name=\"{}\"", ns.robot)])
            .args(["--set", &format!("ipc.prefix=\"{}\"", ns.prefix)])
            .args([
                "--set",
                &format!("ipc.root_path=\"{}\"", ipc_root.display()),
            ])
            .args(["--set", "rt.required=false", "--set", "auto_arm=true"])
            .arg("--report-json")
            .arg(&report)
            .stdout(std::fs::File::create(ns.path("daemon.out")).unwrap())
            .stderr(std::fs::File::create(ns.path("daemon.err")).unwrap())
            .spawn()
            .expect("the sandboxed daemon starts"),
    );
    // balance-plant.service's command line with this test's names and a short run.
    let plant = sandboxed(&ns.dir, &plant_bin)
        .args(["--mode", "realtime", "--scenario"])
        .arg(etc.join("scenarios/paper-nominal.toml"))
        .arg("--robot")
        .arg(etc.join("robot.toml"))
        .args(["--robot-name", &ns.robot, "--ipc-prefix", &ns.prefix])
        .arg("--ipc-root")
        .arg(&ipc_root)
        .args(["--rt-priority", "70", "--duration", "3"])
        .arg("--out")
        .arg(out_dir.join("trajectory.csv"))
        .output()
        .expect("the sandboxed plant runs");
    let daemon_exit = terminate(&mut daemon, Duration::from_secs(10));
    let daemon_log = ns.read("daemon.err");
    println!("plant: {}{}", text(&plant.stdout), text(&plant.stderr));
    println!("daemon: {daemon_log}");
    assert_success(&plant);
    assert_eq!(daemon_exit, Some(0), "daemon: {daemon_log}");

    // The loop closed across the two sandboxes: the plant had fresh commands, the daemon
    // answered samples and published commands.
    let summary = text(&plant.stdout);
    let fresh = count_after(&summary, " cycles, ")
        .unwrap_or_else(|| panic!("no fresh-command count in {summary:?}"));
    assert!(fresh > 0, "{summary}");
    let exit_report = balanced::stats::ExitReport::read_json(&report)
        .unwrap_or_else(|e| panic!("{}: {e}: {daemon_log}", report.display()));
    assert!(exit_report.counters.accepted() > 0, "{daemon_log}");
    assert!(exit_report.counters.commands_published > 0, "{daemon_log}");
    println!(
        "measured: in the sandbox, {fresh} fresh commands at the plant; the daemon accepted {} \
         of {} samples and published {} commands",
        exit_report.counters.accepted(),
        exit_report.counters.samples(),
        exit_report.counters.commands_published
    );

    // Real time is the rlimits' to grant, not a capability's: where the hard limit is 0 (no
    // systemd raised it), SCHED_FIFO fails and the daemon names RLIMIT_RTPRIO.
    let mut rtprio = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit(2) writes the struct it is given.
    let rc = unsafe { libc::getrlimit(libc::RLIMIT_RTPRIO, &mut rtprio) };
    assert_eq!(rc, 0);
    if rtprio.rlim_max == 0 {
        assert!(
            daemon_log.contains("RLIMIT_RTPRIO is 0 < priority 80; raise LimitRTPRIO="),
            "{daemon_log}"
        );
    }
}
