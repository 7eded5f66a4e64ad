//! What a viewer of the daemon's `trace` sees: every cycle (the sample's session and seq, the
//! command's currents, mode and fault, on the daemon's clock) and every transition. The trace
//! is the second reader of the robot's traffic that the design has; the state and command
//! services admit one subscriber each (the daemon, the driver). So a test that watches what a
//! driver process is told watches it here, as `balance-foxglove` would.
//!
//! A trace batch holds the cycles and the transitions of up to 20 ms in two arrays, so the
//! order between a cycle and a transition of the same batch is not kept; compare their times
//! instead (`CycleRecord::woke_ns`, `TransitionTrace::at_ns`, both `CLOCK_MONOTONIC`, the
//! clock of `balance_client::clock::monotonic_now_ns`).

use std::time::{Duration, Instant};

use balance_client::messages::CycleRecord;
use balance_client::{IpcSettings, Mode, TracePublisher, TraceSubscriber, TransitionTrace};

use crate::{Namespace, PATIENCE};

/// One entry of the trace.
#[derive(Debug, Clone, Copy)]
pub enum Seen {
    Cycle(CycleRecord),
    Transition(TransitionTrace),
}

impl Seen {
    /// The cycle, if this is one.
    pub fn cycle(&self) -> Option<&CycleRecord> {
        match self {
            Seen::Cycle(c) => Some(c),
            Seen::Transition(_) => None,
        }
    }

    /// The transition, if this is one.
    pub fn transition(&self) -> Option<&TransitionTrace> {
        match self {
            Seen::Cycle(_) => None,
            Seen::Transition(t) => Some(t),
        }
    }
}

/// A live viewer of one robot's trace.
pub struct TraceView {
    subscriber: TraceSubscriber,
}

impl TraceView {
    pub fn connect(robot: &str, ipc: &IpcSettings) -> Result<TraceView, String> {
        let subscriber = TracePublisher::builder(robot)
            .ipc(ipc.clone())
            .subscriber()
            .map_err(|e| e.to_string())?;
        Ok(TraceView { subscriber })
    }

    /// Everything that arrived since the last call: batch by batch, each batch's cycles
    /// before its transitions.
    pub fn drain(&mut self) -> Vec<Seen> {
        let mut seen = Vec::new();
        let _ = self.subscriber.receive(|batch| {
            seen.extend(batch.records().iter().copied().map(Seen::Cycle));
            seen.extend(batch.transitions().iter().copied().map(Seen::Transition));
        });
        seen
    }

    /// Waits up to `limit` for an entry that satisfies `done`; every entry seen on the way,
    /// that one included, is handed to `each` first.
    pub fn until(
        &mut self,
        limit: Duration,
        mut each: impl FnMut(&Seen),
        mut done: impl FnMut(&Seen) -> bool,
    ) -> Option<Seen> {
        let deadline = Instant::now() + limit;
        while Instant::now() < deadline {
            for s in self.drain() {
                each(&s);
                if done(&s) {
                    return Some(s);
                }
            }
            let _ = self.subscriber.wait(Duration::from_millis(5));
        }
        None
    }

    /// Waits (for [`PATIENCE`] at the most) for a cycle that the daemon of `ns` ran in
    /// Balancing, and returns it; one that fails shows `daemon.err` and `plant.err`.
    #[track_caller]
    pub fn until_balancing(&mut self, ns: &Namespace) -> CycleRecord {
        self.until(
            PATIENCE,
            |_| {},
            |s| s.cycle().is_some_and(|c| c.mode == Mode::Balancing.code()),
        )
        .and_then(|s| s.cycle().copied())
        .unwrap_or_else(|| {
            panic!(
                "the plant was never balanced: {}\nplant: {}",
                ns.read("daemon.err"),
                ns.read("plant.err")
            )
        })
    }
}
