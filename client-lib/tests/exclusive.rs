//! One command publisher per robot: a second daemon must fail loudly. One reader each of
//! state (the daemon) and commands (the driver), whoever created the services; and the port
//! every sample names is the sending driver's own.

mod common;

use balance_client::{
    qos, ConnectError, ControlPorts, CurrentCommand, Driver, PubSubQos, ServiceNames, StateReading,
    StateSample, TelemetryPublisher,
};
use common::{ipc, open_driver, open_ports, raw_node, raw_pubsub, refused, until, PATIENCE, ROBOT};
use iceoryx2::port::subscriber::SubscriberCreateError;

#[test]
fn a_second_daemon_for_the_same_robot_cannot_publish_commands() {
    let ns = ipc("second_daemon");
    let settings = ns.settings.clone();
    let first = open_ports(&settings);
    let err = refused(
        ControlPorts::builder(ROBOT).ipc(settings.clone()).create(),
        "a second command publisher was admitted",
    );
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
    open_ports(&settings);
}

#[test]
fn a_second_telemetry_publisher_is_refused() {
    let ns = ipc("second_telemetry");
    let settings = ns.settings.clone();
    let _first = TelemetryPublisher::builder(ROBOT)
        .ipc(settings.clone())
        .create()
        .unwrap();
    let err = refused(
        TelemetryPublisher::builder(ROBOT).ipc(settings).create(),
        "a second telemetry publisher was admitted",
    );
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
    let err = refused(
        Driver::builder("no/slashes")
            .ipc(ipc("badname").settings.clone())
            .create(),
        "accepted a robot name with a slash",
    );
    assert!(matches!(&err, ConnectError::InvalidRobotName(e) if e.name == "no/slashes"));
    assert!(err.to_string().contains("\"no/slashes\""), "{err}");
}

#[test]
fn invalid_ipc_settings_are_reported() {
    let ns = ipc("badprefix");
    let mut settings = ns.settings.clone();
    settings.prefix = "bad/prefix".into();
    let err = refused(
        ControlPorts::builder(ROBOT).ipc(settings).create(),
        "accepted a prefix with a slash",
    );
    assert!(
        matches!(&err, ConnectError::InvalidIpcSettings(e) if e.field == "prefix"),
        "{err:?}"
    );
}

#[test]
fn state_and_commands_have_one_reader_each_and_a_second_is_refused() {
    let ns = ipc("one_reader");
    let settings = ns.settings.clone();
    let names = ServiceNames::new(ROBOT).unwrap();
    let ports = open_ports(&settings);
    let driver = open_driver(&settings);
    let node = raw_node(&settings);
    let state = raw_pubsub::<StateSample>(&node, names.state(), &qos::STATE)
        .open_or_create()
        .unwrap();
    let command = raw_pubsub::<CurrentCommand>(&node, names.command(), &qos::COMMAND)
        .open_or_create()
        .unwrap();
    assert!(matches!(
        state.subscriber_builder().create(),
        Err(SubscriberCreateError::ExceedsMaxSupportedSubscribers)
    ));
    assert!(matches!(
        command.subscriber_builder().create(),
        Err(SubscriberCreateError::ExceedsMaxSupportedSubscribers)
    ));
    drop((ports, driver));

    // A process that took a slot first keeps the daemon or the driver out, and they say so.
    let snooper = state.subscriber_builder().create().unwrap();
    let err = refused(
        ControlPorts::builder(ROBOT).ipc(settings.clone()).create(),
        "the daemon started beside another state reader",
    );
    assert!(
        matches!(
            &err,
            ConnectError::AlreadySubscribed {
                what: "state samples",
                ..
            }
        ),
        "{err:?}"
    );
    assert!(
        err.to_string()
            .contains("another process already reads the state samples of robot testbot"),
        "{err}"
    );
    drop(snooper);
    let _snooper = command.subscriber_builder().create().unwrap();
    let err = refused(
        Driver::builder(ROBOT).ipc(settings).create(),
        "the driver started beside another command reader",
    );
    assert!(
        matches!(
            &err,
            ConnectError::AlreadySubscribed {
                what: "commands",
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn a_service_made_elsewhere_with_room_for_more_readers_is_refused() {
    // iceoryx2 opens a service whose limits exceed the requested ones; the crate must not,
    // or whoever creates the service first decides how many may read it.
    let ns = ipc("roomy");
    let settings = ns.settings.clone();
    let names = ServiceNames::new(ROBOT).unwrap();
    let node = raw_node(&settings);
    let roomy = PubSubQos {
        max_subscribers: 8,
        ..qos::STATE
    };
    let _state = raw_pubsub::<StateSample>(&node, names.state(), &roomy)
        .open_or_create()
        .unwrap();
    for (who, result) in [
        (
            "driver",
            Driver::builder(ROBOT)
                .ipc(settings.clone())
                .create()
                .map(drop),
        ),
        (
            "daemon",
            ControlPorts::builder(ROBOT)
                .ipc(settings)
                .create()
                .map(drop),
        ),
    ] {
        let err = result.expect_err(who);
        assert!(
            matches!(&err, ConnectError::QosMismatch { service, .. } if service == names.state()),
            "{who}: {err:?}"
        );
        assert!(err.to_string().contains("max_subscribers: 8"), "{err}");
    }
}

#[test]
fn every_sample_names_the_port_of_the_driver_that_sent_it() {
    let ns = ipc("ports");
    let settings = ns.settings.clone();
    let ports = open_ports(&settings);
    let mut seen = Vec::new();
    for _ in 0..2 {
        // A restarted driver: the same robot, a new process's publisher.
        let mut driver = open_driver(&settings);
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
