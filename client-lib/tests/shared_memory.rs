//! The shared-memory safety net over real iceoryx2: the estimate the `/dev/shm` check uses
//! covers what a robot's segments really take, and the SIGBUS report prints its one line and
//! exits with its code in a process that really receives SIGBUS.

mod common;

use std::os::unix::fs::MetadataExt as _;
use std::process::Command;

use balance_client::shm::{robot_segments_bytes, SIGBUS_EXIT_CODE};
use balance_client::{
    ControlPorts, Driver, Monitor, TelemetryPublisher, TracePublisher, TraceSubscriber,
};
use common::{ipc, ROBOT};

/// Bytes the files of `prefix` in /dev/shm can take (whole pages): tmpfs allocates a page
/// when it is first touched, so a segment's size, not what is allocated so far, is what a
/// long run comes to (the trace service cycles through all of its slots).
fn allocated_bytes(prefix: &str) -> u64 {
    std::fs::read_dir("/dev/shm")
        .expect("/dev/shm readable")
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .filter_map(|e| e.metadata().ok())
        .map(|m| (m.blocks() * 512).max(m.len().div_ceil(4096) * 4096))
        .sum()
}

#[test]
fn the_estimate_covers_every_role_with_eight_monitors_and_three_viewers() {
    let ns = ipc("footprint");
    let s = &ns.settings;
    let _driver = Driver::builder(ROBOT).ipc(s.clone()).create().unwrap();
    let _control = ControlPorts::builder(ROBOT)
        .ipc(s.clone())
        .create()
        .unwrap();
    let _telemetry = TelemetryPublisher::builder(ROBOT)
        .ipc(s.clone())
        .create()
        .unwrap();
    let _trace = TracePublisher::builder(ROBOT)
        .ipc(s.clone())
        .publisher()
        .unwrap();
    // As many live viewers as the trace service admits.
    let _viewers: Vec<TraceSubscriber> = (0..balance_client::qos::TRACE.max_subscribers)
        .map(|_| {
            TracePublisher::builder(ROBOT)
                .ipc(s.clone())
                .subscriber()
                .unwrap()
        })
        .collect();
    // Eight is the most the setpoint service admits (eight publishers).
    let monitors: Vec<Monitor> = (0..8)
        .map(|_| Monitor::builder(ROBOT).ipc(s.clone()).create().unwrap())
        .collect();
    let used = allocated_bytes(&s.prefix);
    let estimate = robot_segments_bytes();
    eprintln!("segments of one robot: {used} B allocated; the check asks for {estimate} B");
    assert!(used > 0, "no segments found for prefix {}", s.prefix);
    assert!(
        used <= estimate,
        "the robot's segments take {used} B, more than the {estimate} B the check requires"
    );
    // Generous, not absurd: a check that asks for far more than needed refuses machines
    // that would run fine.
    assert!(
        estimate <= 16 * used,
        "estimate {estimate} B is more than 16× the {used} B really used"
    );
    drop(monitors);
}

/// Set in the child: install the report, then raise SIGBUS as a full tmpfs would.
const CHILD: &str = "BALANCE_CLIENT_TEST_SIGBUS_CHILD";

#[test]
fn sigbus_prints_one_line_and_exits_with_its_code() {
    if std::env::var_os(CHILD).is_some() {
        balance_client::install_sigbus_report("sigbus-child");
        #[allow(unsafe_code)]
        // SAFETY: raising a signal for this process; the handler installed above ends it.
        unsafe {
            libc::raise(libc::SIGBUS);
        }
        unreachable!("the SIGBUS handler exits the process");
    }
    let out = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "sigbus_prints_one_line_and_exits_with_its_code",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD, "1")
        .output()
        .expect("the test binary starts");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(SIGBUS_EXIT_CODE),
        "stderr: {stderr}"
    );
    assert_eq!(SIGBUS_EXIT_CODE, 135);
    assert_eq!(
        stderr,
        "sigbus-child: shared memory exhausted (SIGBUS): /dev/shm is full\n"
    );
}
