//! Starting, signalling and reaping the processes a test runs.

use std::ops::{Deref, DerefMut};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::Namespace;

/// The stdio of a process a test starts.
pub trait LogsIn {
    /// No stdin, and stdout and stderr in `<log>.out` and `<log>.err` of the namespace `ns`:
    /// the files a failing test shows.
    fn logs_in(&mut self, ns: &Namespace, log: &str) -> &mut Self;
}

impl LogsIn for Command {
    fn logs_in(&mut self, ns: &Namespace, log: &str) -> &mut Command {
        let file = |name: String| {
            let path = ns.path(&name);
            std::fs::File::create(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        };
        self.stdin(Stdio::null())
            .stdout(file(format!("{log}.out")))
            .stderr(file(format!("{log}.err")))
    }
}

/// A child process that is killed when the test ends, also when it fails: a failed test
/// must not leave a real-time daemon or a plant running on the machine.
pub struct Reaped(pub Child);

impl Deref for Reaped {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl DerefMut for Reaped {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// Sends SIGTERM, the service manager's stop, and returns at once.
pub fn sigterm(child: &Child) {
    // SAFETY: kill(2) on the pid of a child we own; at worst it fails with ESRCH.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
}

/// Kills with SIGKILL, the crash no handler sees, and reaps; returns when the signal went.
pub fn sigkill(child: &mut Child) -> Instant {
    // SAFETY: kill(2) on a child we own and have not reaped.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGKILL);
    }
    let killed = Instant::now();
    let _ = child.wait();
    killed
}

/// Send SIGTERM and wait (bounded) for the exit code.
pub fn terminate(child: &mut Child, within: Duration) -> Option<i32> {
    sigterm(child);
    let deadline = Instant::now() + within;
    while Instant::now() < deadline {
        if let Ok(Some(status)) = child.try_wait() {
            return status.code();
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
    None
}

/// Asserts that a finished process exited 0; its stderr is the failure message, because that
/// is where every binary of the workspace says why it did not.
#[track_caller]
pub fn assert_success(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
