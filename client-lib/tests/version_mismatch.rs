//! A peer built with another message layout or version gets a clean connect error.

mod common;

use balance_client::{qos, ConnectError, Driver, ServiceNames, StateSample};
use common::{ipc, raw_node, raw_pubsub, refused, ROBOT};
use iceoryx2::prelude::*;

/// Same layout as `StateSample`, previous version name: what an old driver would send.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("balanced.StateSample.v0")]
struct StateSampleV0 {
    seq: u64,
    session_id: u64,
    stamp_ns: u64,
    state: [f64; 6],
    flags: u32,
    _reserved: u32,
}

#[test]
fn another_message_version_on_the_state_service_is_a_layout_mismatch() {
    let ns = ipc("version_mismatch");
    let settings = ns.settings.clone();
    let names = ServiceNames::new(ROBOT).unwrap();
    let node = raw_node(&settings);
    let _old = raw_pubsub::<StateSampleV0>(&node, names.state(), &qos::STATE)
        .create()
        .unwrap();

    let err = refused(
        Driver::builder(ROBOT).ipc(settings).create(),
        "connected to a service of another message version",
    );
    match &err {
        ConnectError::LayoutMismatch {
            robot,
            service,
            type_name,
            detail,
        } => {
            assert_eq!(robot, ROBOT);
            assert_eq!(service, names.state());
            assert_eq!(*type_name, "balanced.StateSample.v1");
            assert!(detail.contains("IncompatibleTypes"), "{detail}");
        }
        other => panic!("expected LayoutMismatch, got {other:?}"),
    }
    let msg = err.to_string();
    assert!(msg.contains("message layout/version mismatch"), "{msg}");
    assert!(msg.contains(names.state()), "{msg}");
}

#[test]
fn other_qos_on_an_existing_service_is_a_qos_mismatch() {
    let ns = ipc("qos_mismatch");
    let settings = ns.settings.clone();
    let names = ServiceNames::new(ROBOT).unwrap();
    let node = raw_node(&settings);
    // Right type, but fewer subscribers than this version asks for (qos::STATE wants 4).
    let _old = node
        .service_builder(&names.state().try_into().unwrap())
        .publish_subscribe::<StateSample>()
        .max_subscribers(1)
        .create()
        .unwrap();

    let err = refused(
        Driver::builder(ROBOT).ipc(settings).create(),
        "connected despite different QoS",
    );
    assert!(matches!(&err, ConnectError::QosMismatch { .. }), "{err:?}");
    assert!(err.to_string().contains("different QoS"), "{err}");
}
