//! Shared by the integration tests: every test gets its own iceoryx2 namespace (prefix from
//! the process id and the test name), so tests run in parallel and never see each other or
//! a daemon running on the machine.
#![allow(dead_code)]

use balance_client::IpcSettings;
use std::time::{Duration, Instant};

pub const ROBOT: &str = "testbot";

pub fn ipc(test_name: &str) -> IpcSettings {
    IpcSettings::with_prefix(format!("baltest_{}_{}_", std::process::id(), test_name))
}

/// Retries `f` until it returns `Some` or `limit` passes. Connections form lazily in
/// iceoryx2 and the first samples can be lost, so a test resends until the peer sees one;
/// the bound only keeps a broken build from hanging.
pub fn until<T>(limit: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let start = Instant::now();
    while start.elapsed() < limit {
        if let Some(v) = f() {
            return Some(v);
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    None
}

pub const PATIENCE: Duration = Duration::from_secs(5);
