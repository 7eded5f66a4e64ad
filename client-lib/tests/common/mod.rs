//! Shared by the integration tests: every test gets its own iceoryx2 namespace (prefix from
//! the process id and the test name), so tests run in parallel and never see each other or
//! a daemon running on the machine.
#![allow(dead_code)]

use balance_client::discovery::remove_ipc_files;
use balance_client::{
    ConnectError, ControlPorts, Driver, IpcSettings, PubSubQos, StateReading, StateSample,
};
use iceoryx2::prelude::{ipc, ZeroCopySend};
use iceoryx2::service::builder::publish_subscribe;
use std::time::{Duration, Instant};

pub const ROBOT: &str = "testbot";

/// A test's private iceoryx2 namespace. Dropping it removes the files iceoryx2 leaves
/// behind even after a clean shutdown (the per-prefix `…global_mgmt` segment in /dev/shm),
/// so repeated test runs do not accumulate them. Bind it first in a test so it is dropped
/// after every node.
pub struct Namespace {
    pub settings: IpcSettings,
}

impl Drop for Namespace {
    fn drop(&mut self) {
        // BALTEST_KEEP=1 keeps the files for inspection.
        if std::env::var_os("BALTEST_KEEP").is_some() {
            return;
        }
        remove_ipc_files(|name| name.starts_with(&self.settings.prefix));
    }
}

pub fn ipc(test_name: &str) -> Namespace {
    Namespace {
        settings: IpcSettings::with_prefix(format!(
            "baltest_{}_{}_",
            std::process::id(),
            test_name
        )),
    }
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

/// The control side on `settings`, as the daemon opens it.
pub fn open_ports(settings: &IpcSettings) -> ControlPorts {
    ControlPorts::builder(ROBOT)
        .ipc(settings.clone())
        .create()
        .unwrap()
}

/// A driver on `settings` with the default command timeout.
pub fn open_driver(settings: &IpcSettings) -> Driver {
    Driver::builder(ROBOT)
        .ipc(settings.clone())
        .create()
        .unwrap()
}

/// Publishes from `driver` until a state sample reaches `ports` (connection set-up takes time
/// and allocates; the steady state does neither), and returns that sample.
pub fn connect(ports: &ControlPorts, driver: &mut Driver) -> StateSample {
    until(PATIENCE, || {
        driver.publish_state(&StateReading::default()).unwrap();
        ports.newest_state().unwrap().map(|r| r.sample)
    })
    .expect("connection never formed")
}

/// The control side and a driver on `settings`, connected by `connect`, with the sample
/// that connected them.
pub fn connected(
    settings: &IpcSettings,
    command_timeout: Duration,
) -> (ControlPorts, Driver, StateSample) {
    let ports = open_ports(settings);
    let mut driver = Driver::builder(ROBOT)
        .ipc(settings.clone())
        .command_timeout(command_timeout)
        .create()
        .unwrap();
    let sample = connect(&ports, &mut driver);
    (ports, driver, sample)
}

/// The error a connect that must fail gave; a success panics with `admitted`, saying what
/// got in that should not have (the port types are not `Debug`, so `expect_err` cannot).
pub fn refused<T>(result: Result<T, ConnectError>, admitted: &str) -> ConnectError {
    match result {
        Ok(_) => panic!("{admitted}"),
        Err(e) => e,
    }
}

/// A raw iceoryx2 node of `settings`, as a process outside this crate would make one.
pub fn raw_node(settings: &IpcSettings) -> iceoryx2::node::Node<ipc::Service> {
    iceoryx2::node::NodeBuilder::new()
        .config(&settings.to_config().unwrap())
        .create::<ipc::Service>()
        .unwrap()
}

/// The builder of `service` for payload `T` with every limit of `q`, as another process
/// would set it up: the caller creates or opens it.
pub fn raw_pubsub<T: std::fmt::Debug + Copy + ZeroCopySend + 'static>(
    node: &iceoryx2::node::Node<ipc::Service>,
    service: &str,
    q: &PubSubQos,
) -> publish_subscribe::Builder<T, (), ipc::Service> {
    q.request(
        node.service_builder(&service.try_into().unwrap())
            .publish_subscribe::<T>(),
    )
}
