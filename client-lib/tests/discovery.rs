//! `list_robots` over real iceoryx2: which robots a prefix holds and what it says of each
//! daemon, including one killed without cleaning up.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use balance_client::{
    list_robots, DaemonNode, Driver, IpcSettings, Monitor, RobotService, TelemetryPublisher,
};

fn listed(settings: &IpcSettings) -> Vec<RobotService> {
    list_robots(settings).expect("iceoryx2's files can be listed")
}

#[test]
fn each_robot_with_a_telemetry_service_is_listed_with_its_daemon_node() {
    let ns = common::ipc("discovery_nodes");
    let pid = std::process::id() as i32;
    assert_eq!(listed(&ns.settings), [], "a fresh prefix holds no robot");

    let daemons: Vec<TelemetryPublisher> = ["bravo", "alpha"]
        .into_iter()
        .map(|robot| {
            TelemetryPublisher::builder(robot)
                .ipc(ns.settings.clone())
                .create()
                .expect("telemetry publisher")
        })
        .collect();
    // A monitor alone holds a robot's telemetry service open without any daemon behind it; a
    // driver opens no telemetry service at all.
    let _waiting = Monitor::builder("charlie")
        .ipc(ns.settings.clone())
        .create()
        .expect("monitor");
    let _driver = Driver::builder("delta")
        .ipc(ns.settings.clone())
        .create()
        .expect("driver");

    let robot = |name: &str, daemon| RobotService {
        robot: name.to_owned(),
        daemon,
    };
    assert_eq!(
        listed(&ns.settings),
        [
            robot("alpha", DaemonNode::Alive { pid }),
            robot("bravo", DaemonNode::Alive { pid }),
            robot("charlie", DaemonNode::Absent),
        ]
    );
    // Another prefix sees none of them.
    let other = common::ipc("discovery_other");
    assert_eq!(listed(&other.settings), []);

    drop(daemons);
    assert_eq!(
        listed(&ns.settings),
        [robot("charlie", DaemonNode::Absent)],
        "a daemon that stops takes its robot out of the list"
    );
}

/// Set in the child: publish telemetry for the robot named here, say so, then wait to be killed.
const CHILD_ROBOT: &str = "BALANCE_CLIENT_TEST_DISCOVERY_DAEMON";
const CHILD_PREFIX: &str = "BALANCE_CLIENT_TEST_DISCOVERY_PREFIX";
const READY: &str = "discovery child publishes telemetry";

#[test]
fn a_daemon_killed_without_cleaning_up_is_listed_dead() {
    if let (Some(robot), Some(prefix)) = (
        std::env::var_os(CHILD_ROBOT),
        std::env::var_os(CHILD_PREFIX),
    ) {
        let _publisher = TelemetryPublisher::builder(robot.to_str().unwrap())
            .ipc(IpcSettings::with_prefix(prefix.to_str().unwrap()))
            .create()
            .expect("telemetry publisher");
        println!("{READY}");
        loop {
            std::thread::sleep(Duration::from_secs(1));
        }
    }
    let ns = common::ipc("discovery_dead");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "a_daemon_killed_without_cleaning_up_is_listed_dead",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ROBOT, "zulu")
        .env(CHILD_PREFIX, &ns.settings.prefix)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("the test binary starts");
    let pid = child.id() as i32;
    let ready = BufReader::new(child.stdout.take().unwrap())
        .lines()
        .map_while(Result::ok)
        // The harness prints the test's name before it, on the same line.
        .any(|line| line.ends_with(READY));
    if !ready {
        let _ = child.kill();
        let _ = child.wait();
        panic!("the child daemon did not start");
    }
    let zulu = |daemon| RobotService {
        robot: "zulu".to_owned(),
        daemon,
    };
    assert_eq!(listed(&ns.settings), [zulu(DaemonNode::Alive { pid })]);

    child.kill().expect("SIGKILL the child");
    child.wait().expect("reap the child");
    assert_eq!(listed(&ns.settings), [zulu(DaemonNode::Dead { pid })]);
}

#[test]
fn an_unusable_prefix_is_an_error_naming_it() {
    let e = list_robots(&IpcSettings::with_prefix("a/b")).unwrap_err();
    assert!(e.to_string().contains("prefix = \"a/b\""), "{e}");
}
