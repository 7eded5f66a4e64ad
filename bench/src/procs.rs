//! Child processes and iceoryx2 namespaces of the suite, each cleaned up however the suite
//! ends.
//!
//! Every child is started with `PR_SET_PDEATHSIG = SIGKILL`, so the kernel kills it if the
//! suite dies (a panic, `kill -9`); a [`Guard`] kills it when dropped; and every child is
//! given its own time bound (`--duration`, `-D`, `--timeout`) besides. The death signal fires
//! when the *thread* that forked the child exits, so children are spawned from the suite's
//! main thread only.
//!
//! Every row runs in a [`Namespace`] of its own (an iceoryx2 prefix, a robot name, a temp
//! directory); dropping it removes the prefix's files from `/dev/shm` and the iceoryx2 root,
//! which iceoryx2 leaves behind even after a clean shutdown.

use std::fs::File;
use std::io;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use balance_client::discovery::remove_ipc_files;

/// Where the two sides of a measurement run: the control side (daemon, pong, timer) and the
/// plant side (balance-plant, ping).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Placement {
    /// The control side's CPU.
    pub control_cpu: Option<usize>,
    /// The control side's SCHED_FIFO priority.
    pub control_priority: u8,
    /// The plant side's CPU.
    pub plant_cpu: Option<usize>,
    /// The plant side's SCHED_FIFO priority; `None` is SCHED_OTHER.
    pub plant_priority: Option<u8>,
}

/// A running child that is killed (SIGKILL) and reaped when dropped.
pub struct Guard {
    child: Option<Child>,
    name: String,
}

impl Guard {
    /// Spawns `cmd`, pinned to `cpus` when given, with the parent-death signal set. Stdin is
    /// closed; the caller chooses stdout and stderr.
    pub fn spawn(cmd: &mut Command, name: &str, cpus: Option<&[usize]>) -> io::Result<Guard> {
        Guard::spawn_with(cmd, name, cpus, None)
    }

    /// [`Guard::spawn`], and SCHED_FIFO at `fifo_priority` when given (inherited across exec,
    /// so the program needs no flag for it).
    pub fn spawn_with(
        cmd: &mut Command,
        name: &str,
        cpus: Option<&[usize]>,
        fifo_priority: Option<u8>,
    ) -> io::Result<Guard> {
        // Everything the pre-exec hook uses is made here, before fork: between fork and exec
        // the child may only make async-signal-safe calls (another thread of the suite may hold
        // the allocator's lock at the moment of the fork). That is also why the hook uses raw
        // system calls instead of balance_client::rt: thread-priority goes through
        // pthread_setschedparam, which POSIX does not list as async-signal-safe, and
        // core_affinity pins to one CPU, not to a set.
        // SAFETY: an all-zero cpu_set_t is the empty set; CPU_SET writes one bit of it.
        let mask = cpus.map(|cpus| unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &cpu in cpus {
                libc::CPU_SET(cpu, &mut set);
            }
            set
        });
        let param = fifo_priority.map(|p| libc::sched_param {
            sched_priority: i32::from(p),
        });
        let suite_pid = std::process::id() as libc::pid_t;
        // SAFETY: the hook runs between fork and exec. It only calls prctl(2), getppid(2),
        // sched_setaffinity(2) and sched_setscheduler(2), which are async-signal-safe, on
        // memory copied into the child, and makes its errors from errno values
        // (`last_os_error`, `from_raw_os_error`), which io::Error stores inline: nothing in it
        // allocates.
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                    return Err(io::Error::last_os_error());
                }
                // The suite may have died between fork and prctl; then nobody will kill us.
                // (Compared with the suite's pid rather than 1: a subreaper may adopt us.)
                // ESRCH, "no such process", is the one errno that says so; std passes only the
                // errno of a failed hook to the parent, so a message would be lost anyway.
                if libc::getppid() != suite_pid {
                    return Err(io::Error::from_raw_os_error(libc::ESRCH));
                }
                if let Some(set) = &mask {
                    if libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), set) != 0 {
                        return Err(io::Error::last_os_error());
                    }
                }
                if let Some(param) = &param {
                    if libc::sched_setscheduler(0, libc::SCHED_FIFO, param) != 0 {
                        return Err(io::Error::last_os_error());
                    }
                }
                Ok(())
            });
        }
        cmd.stdin(Stdio::null());
        let child = cmd.spawn()?;
        Ok(Guard {
            child: Some(child),
            name: name.to_string(),
        })
    }

    /// The child's pid.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map(Child::id).unwrap_or(0)
    }

    /// The name given at spawn, for messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The exit status if the child has exited, without waiting.
    pub fn try_status(&mut self) -> Option<ExitStatus> {
        self.child
            .as_mut()
            .and_then(|c| c.try_wait().ok().flatten())
    }

    /// Waits up to `limit` for the child to exit by itself.
    pub fn wait_for(&mut self, limit: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + limit;
        loop {
            if let Some(status) = self.try_status() {
                return Some(status);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// [`Guard::wait_for`], and the child's CPU time (user + system, its own children's
    /// included) from the kernel's accounting at its exit: exact, where sampling `/proc` would
    /// miss whatever it ran after the last sample. Reaps with wait4(2) itself, so the std
    /// `Child` is dropped unwaited (its drop neither signals nor waits).
    pub fn wait_for_with_cpu(&mut self, limit: Duration) -> Option<(ExitStatus, Duration)> {
        use std::os::unix::process::ExitStatusExt;
        let pid = self.child.as_ref()?.id() as libc::pid_t;
        let deadline = Instant::now() + limit;
        loop {
            let mut status = 0;
            // SAFETY: an all-zero rusage is a valid value for wait4 to overwrite.
            let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
            // SAFETY: wait4 on our own unreaped child, writing into the two locals.
            let reaped = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut usage) };
            if reaped == pid {
                self.child = None;
                let time = |t: libc::timeval| {
                    Duration::from_secs(t.tv_sec as u64) + Duration::from_micros(t.tv_usec as u64)
                };
                return Some((
                    ExitStatus::from_raw(status),
                    time(usage.ru_utime) + time(usage.ru_stime),
                ));
            }
            let interrupted =
                reaped < 0 && io::Error::last_os_error().kind() == io::ErrorKind::Interrupted;
            if (reaped < 0 && !interrupted) || Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// SIGTERM, then up to `within` for the child to exit, then SIGKILL. Returns the exit
    /// status if it exited after SIGTERM (the daemon prints its report only then).
    pub fn terminate(&mut self, within: Duration) -> Option<ExitStatus> {
        if let Some(status) = self.try_status() {
            return Some(status);
        }
        self.signal(libc::SIGTERM);
        let status = self.wait_for(within);
        if status.is_none() {
            self.kill();
        }
        status
    }

    /// Sends `signal` to the child.
    pub fn signal(&self, signal: i32) {
        if let Some(child) = &self.child {
            // SAFETY: kill(2) on the pid of a child we have not reaped yet; at worst ESRCH.
            unsafe {
                libc::kill(child.id() as libc::pid_t, signal);
            }
        }
    }

    /// SIGKILL and reap.
    pub fn kill(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Stdout or stderr of a child into `path`.
pub fn output_file(path: &Path) -> io::Result<Stdio> {
    Ok(Stdio::from(File::create(path)?))
}

/// Our prefixes are `bb<pid>r<n>_`: the pid lets [`sweep_stale`] tell a dead run's files from
/// those of a suite still running.
const PREFIX_HEAD: &str = "bb";

static NAMESPACES: AtomicU32 = AtomicU32::new(0);

/// A private iceoryx2 namespace and scratch directory for one row.
pub struct Namespace {
    /// iceoryx2 file prefix.
    pub prefix: String,
    /// Robot name (service names are `balanced/<robot>/…`).
    pub robot: String,
    /// Scratch directory for configs, sockets and logs.
    pub dir: PathBuf,
}

impl Namespace {
    /// A new namespace; `tag` names it in the robot name.
    pub fn new(tag: &str) -> io::Result<Namespace> {
        let n = NAMESPACES.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let dir = std::env::temp_dir().join(format!("balance-bench-{pid}-{n}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir)?;
        Ok(Namespace {
            prefix: format!("{PREFIX_HEAD}{pid}r{n}_"),
            robot: format!("bench-{tag}-{n}"),
            dir,
        })
    }

    /// A path in the scratch directory.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// The iceoryx2 settings of this namespace.
    pub fn ipc(&self) -> balance_client::IpcSettings {
        balance_client::IpcSettings::with_prefix(self.prefix.clone())
    }
}

impl Drop for Namespace {
    fn drop(&mut self) {
        remove_ipc_files(|name| name.starts_with(&self.prefix));
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Removes the iceoryx2 files of earlier suites that died before cleaning up (their pid in
/// the prefix no longer runs).
pub fn sweep_stale() {
    remove_ipc_files(|name| {
        let Some(rest) = name.strip_prefix(PREFIX_HEAD) else {
            return false;
        };
        let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
        let tail_ok = rest[digits.len()..].starts_with('r');
        match digits.parse::<u32>() {
            Ok(pid) if tail_ok => {
                pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists()
            }
            _ => false,
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pre-exec hook pins the child, and its check for a dead suite does not refuse a
    /// child of a live one.
    #[test]
    fn a_spawned_child_runs_pinned_to_its_cpus() {
        let cpu = *balance_client::rt::allowed_cpus().unwrap().last().unwrap();
        let out = std::env::temp_dir().join(format!("procs-test-{}.txt", std::process::id()));
        let mut cmd = Command::new("cat");
        cmd.arg("/proc/self/status")
            .stdout(output_file(&out).unwrap())
            .stderr(Stdio::null());
        let mut child = Guard::spawn(&mut cmd, "cat", Some(&[cpu])).unwrap();
        let status = child.wait_for(Duration::from_secs(60)).unwrap();
        assert!(status.success());
        let text = std::fs::read_to_string(&out).unwrap();
        let _ = std::fs::remove_file(&out);
        let allowed = text
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .unwrap()
            .trim();
        assert_eq!(allowed, cpu.to_string(), "{text}");
    }
}
