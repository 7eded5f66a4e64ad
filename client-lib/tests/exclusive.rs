//! One command publisher per robot: a second daemon must fail loudly. One reader each of
//! state (the daemon) and commands (the driver), whoever created the services; and the port
//! every sample names is the sending driver's own.

mod common;

use balance_client::{
    qos, ConnectError, ControlPorts, CurrentCommand, Driver, PubSubQos, ServiceNames, StateReading,
    StateSample, TelemetryPublisher,
};
use common::{ipc, until, PATIENCE, ROBOT};
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::prelude::{ipc, ZeroCopySend};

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

/// A raw iceoryx2 node of `settings`, as a process outside this crate would make one.
fn raw_node(settings: &balance_client::IpcSettings) -> iceoryx2::node::Node<ipc::Service> {
    iceoryx2::node::NodeBuilder::new()
        .config(&settings.to_config().unwrap())
        .create::<ipc::Service>()
        .unwrap()
}

/// Opens `service` with the crate's QoS `q`, or with `q` but room for more subscribers.
fn raw_pubsub<T: std::fmt::Debug + Copy + ZeroCopySend + 'static>(
    node: &iceoryx2::node::Node<ipc::Service>,
    service: &str,
    q: &PubSubQos,
) -> iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()> {
    node.service_builder(&service.try_into().unwrap())
        .publish_subscribe::<T>()
        .max_publishers(q.max_publishers)
        .max_subscribers(q.max_subscribers)
        .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
        .history_size(q.history_size)
        .enable_safe_overflow(q.enable_safe_overflow)
        .max_nodes(q.max_nodes)
        .open_or_create()
        .unwrap()
}

#[test]
fn state_and_commands_have_one_reader_each_and_a_second_is_refused() {
    let ns = ipc("one_reader");
    let settings = ns.settings.clone();
    let names = ServiceNames::new(ROBOT).unwrap();
    let ports = ControlPorts::builder(ROBOT)
        .ipc(settings.clone())
        .create()
        .unwrap();
    let driver = Driver::builder(ROBOT)
        .ipc(settings.clone())
        .create()
        .unwrap();
    let node = raw_node(&settings);
    let state = raw_pubsub::<StateSample>(&node, names.state(), &qos::STATE);
    let command = raw_pubsub::<CurrentCommand>(&node, names.command(), &qos::COMMAND);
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
    let err = match ControlPorts::builder(ROBOT).ipc(settings.clone()).create() {
        Ok(_) => panic!("the daemon started beside another state reader"),
        Err(e) => e,
    };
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
    let err = match Driver::builder(ROBOT).ipc(settings).create() {
        Ok(_) => panic!("the driver started beside another command reader"),
        Err(e) => e,
    };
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
    let _state = raw_pubsub::<StateSample>(&node, names.state(), &roomy);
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
