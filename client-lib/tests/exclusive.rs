//! One command publisher per robot: a second daemon must fail loudly. The port every sample
//! names is the sending driver's own.

mod common;

use balance_client::{ConnectError, ControlPorts, Driver, StateReading, TelemetryPublisher};
use common::{ipc, until, PATIENCE, ROBOT};

#[test]
fn a_second_daemon_for_the_same_robot_cannot_publish_commands() {
    let ns = ipc("second_daemon");
    let settings = ns.settings.clone();
    let first = ControlPorts::builder(ROBOT)
        .ipc(settings.clone())
        .create()
        .unwrap();
    let err = match ControlPorts::builder(ROBOT).ipc(settings.clone()).create() {
        Ok(_) => panic!("a second command publisher was admitted"),
        Err(e) => e,
    };
    assert!(
        matches!(&err, ConnectError::AlreadyPublished { robot, what: "commands", .. } if robot == ROBOT),
        "{err:?}"
    );
    assert!(
        err.to_string().contains(&format!(
            "another balanced daemon already publishes commands for robot {ROBOT}"
        )),
        "{err}"
    );

    // Another robot is independent.
    ControlPorts::builder("otherbot")
        .ipc(settings.clone())
        .create()
        .unwrap();

    // The slot frees when the first daemon goes away.
    drop(first);
    ControlPorts::builder(ROBOT).ipc(settings).create().unwrap();
}

#[test]
fn a_second_telemetry_publisher_is_refused() {
    let ns = ipc("second_telemetry");
    let settings = ns.settings.clone();
    let _first = TelemetryPublisher::builder(ROBOT)
        .ipc(settings.clone())
        .create()
        .unwrap();
    let err = match TelemetryPublisher::builder(ROBOT).ipc(settings).create() {
        Ok(_) => panic!("a second telemetry publisher was admitted"),
        Err(e) => e,
    };
    assert!(
        matches!(
            err,
            ConnectError::AlreadyPublished {
                what: "telemetry",
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn invalid_robot_names_fail_before_touching_iceoryx2() {
    let err = match Driver::builder("no/slashes")
        .ipc(ipc("badname").settings.clone())
        .create()
    {
        Ok(_) => panic!("accepted a robot name with a slash"),
        Err(e) => e,
    };
    assert!(matches!(&err, ConnectError::InvalidRobotName(e) if e.name == "no/slashes"));
    assert!(err.to_string().contains("\"no/slashes\""), "{err}");
}

#[test]
fn invalid_ipc_settings_are_reported() {
    let ns = ipc("badprefix");
    let mut settings = ns.settings.clone();
    settings.prefix = "bad/prefix".into();
    let err = match ControlPorts::builder(ROBOT).ipc(settings).create() {
        Ok(_) => panic!("accepted a prefix with a slash"),
        Err(e) => e,
    };
    assert!(
        matches!(&err, ConnectError::InvalidIpcSettings(e) if e.field == "prefix"),
        "{err:?}"
    );
}

#[test]
fn every_sample_names_the_port_of_the_driver_that_sent_it() {
    let ns = ipc("ports");
    let settings = ns.settings.clone();
    let ports = ControlPorts::builder(ROBOT)
        .ipc(settings.clone())
        .create()
        .unwrap();
    let mut seen = Vec::new();
    for _ in 0..2 {
        // A restarted driver: the same robot, a new process's publisher.
        let mut driver = Driver::builder(ROBOT)
            .ipc(settings.clone())
            .create()
            .unwrap();
        let got = until(PATIENCE, || {
            driver.publish_state(&StateReading::default()).unwrap();
            ports.newest_state().unwrap()
        })
        .expect("no sample");
        assert_eq!(got.port, driver.port());
        assert_eq!(got.sample.session_id, driver.session_id());
        seen.push(got.port);
    }
    assert_ne!(seen[0], seen[1], "a new driver is a new port");
}
