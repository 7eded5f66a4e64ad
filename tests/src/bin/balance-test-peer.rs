//! A second process of the robot's own user, for the cross-process tests of the operator's
//! path: it plays what a careless or hostile process on the robot computer does.
//!
//! - `idle ROBOT PREFIX`: takes every shared slot it can and then does nothing: all eight
//!   telemetry subscriber slots (monitors that never read), twenty operator channels that
//!   never ask (more than the daemon keeps open), every notifier slot of the operators'
//!   knock, and the trace service's three viewer slots. Prints `ready` with the counts, then
//!   sleeps until killed.
//! - `flood ROBOT PREFIX SECONDS`: one operator sending `arm` and `reset` as fast as its
//!   channel lets it for SECONDS (a balancing robot's state changes with neither), then
//!   waiting for every answer. Prints one JSON line: what it tried, sent, had answered, had
//!   refused at the sender, and never got answered.
//!
//! It speaks iceoryx2 directly where a hostile process would (the notifiers and the trace
//! slots) and `balance_client::Monitor` where a careless one would.

use std::collections::VecDeque;
use std::io::Write;
use std::time::{Duration, Instant};

use balance_client::{
    qos, IpcSettings, MessagePublishError, Monitor, Request, ServiceNames, TracePublisher,
    VerdictWait,
};
use iceoryx2::prelude::*;

fn usage() -> ! {
    eprintln!("usage: balance-test-peer idle ROBOT PREFIX | flood ROBOT PREFIX SECONDS");
    std::process::exit(2);
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.iter().map(String::as_str).collect::<Vec<_>>()[..] {
        ["idle", robot, prefix] => idle(robot, prefix),
        ["flood", robot, prefix, seconds] => {
            flood(robot, prefix, seconds.parse().unwrap_or_else(|_| usage()))
        }
        _ => usage(),
    }
}

fn idle(robot: &str, prefix: &str) {
    let ipc = IpcSettings::with_prefix(prefix);
    // Monitors first: the first eight take the telemetry feed's slots, all of them an
    // operator channel each.
    let monitors: Vec<Monitor> = (0..20)
        .map(|_| {
            Monitor::builder(robot)
                .ipc(ipc.clone())
                .create()
                .expect("a monitor")
        })
        .collect();
    let subscribed = monitors
        .iter()
        .filter(|m| m.feed_refusal().is_none())
        .count();
    // Every knock notifier: nobody else can knock now.
    let config = ipc.to_config().expect("ipc config");
    let node = NodeBuilder::new()
        .config(&config)
        .create::<ipc::Service>()
        .expect("a node");
    let names = ServiceNames::new(robot).expect("robot name");
    let knock = node
        .service_builder(&names.operator_event().try_into().expect("service name"))
        .event()
        .max_notifiers(qos::OPERATOR_EVENT.max_notifiers)
        .max_listeners(qos::OPERATOR_EVENT.max_listeners)
        .max_nodes(qos::OPERATOR_EVENT.max_nodes)
        .open_or_create()
        .expect("the knock service");
    let notifiers: Vec<_> = (0..qos::OPERATOR_EVENT.max_notifiers)
        .map_while(|_| knock.notifier_builder().create().ok())
        .collect();
    // Every trace viewer slot.
    let viewers: Vec<_> = (0..qos::TRACE.max_subscribers)
        .map_while(|_| {
            TracePublisher::builder(robot)
                .ipc(ipc.clone())
                .subscriber()
                .ok()
        })
        .collect();
    println!(
        "ready: {subscribed} telemetry subscribers, {} operator channels, {} knock notifiers, \
         {} trace viewers",
        monitors.len(),
        notifiers.len(),
        viewers.len()
    );
    let _ = std::io::stdout().flush();
    loop {
        std::thread::sleep(Duration::from_secs(3600));
    }
}

/// Answers waited for at the end of a flood; a give-up limit for a daemon that stopped.
const DRAIN: Duration = Duration::from_secs(10);

fn flood(robot: &str, prefix: &str, seconds: f64) {
    let mut monitor = Monitor::builder(robot)
        .ipc(IpcSettings::with_prefix(prefix))
        .create()
        .expect("a monitor");
    let (mut tried, mut refused, mut answered, mut unanswered) = (0u64, 0u64, 0u64, 0u64);
    let mut outstanding: VecDeque<u64> = VecDeque::new();
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let mut next = Request::Arm;
    let mut wait_one = |monitor: &mut Monitor, seq: u64, patience: Duration| match monitor
        .wait_verdict(seq, patience)
    {
        Ok(VerdictWait::Verdict { .. }) => answered += 1,
        _ => unanswered += 1,
    };
    while Instant::now() < end {
        tried += 1;
        match monitor.send_request(next) {
            Ok(seq) => outstanding.push_back(seq),
            Err(MessagePublishError::Busy) => {
                refused += 1;
                // The channel's backlog is full: the oldest answer frees a place.
                if let Some(seq) = outstanding.pop_front() {
                    wait_one(&mut monitor, seq, DRAIN);
                }
            }
            Err(e) => {
                eprintln!("balance-test-peer: {e}");
                refused += 1;
            }
        }
        next = match next {
            Request::Arm => Request::ResetFault,
            _ => Request::Arm,
        };
    }
    while let Some(seq) = outstanding.pop_front() {
        wait_one(&mut monitor, seq, DRAIN);
    }
    let sent = tried - refused;
    println!(
        "{{\"tried\": {tried}, \"sent\": {sent}, \"answered\": {answered}, \"refused\": \
         {refused}, \"unanswered\": {unanswered}}}"
    );
}
