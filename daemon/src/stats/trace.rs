//! The `trace` service's daemon end: every record the statistics thread pops, collected into
//! [`TraceBatch`]es and published for live viewers (`balance-foxglove`).
//!
//! A batch goes out when it is full or [`TraceBatch::FLUSH_INTERVAL_NS`] after its first
//! entry, so a viewer lags at most 20 ms and the daemon publishes at most 50 batches a second
//! below 3.2 kHz. Publishing never waits (the service overflows into the viewer's queue, see
//! `qos::TRACE`); a failed publish is counted, and the batch's cycles are then missing from
//! the live view only.

use balance_client::{ConnectError, IpcSettings, TraceBatch, TracePublisher, TransitionTrace};

use crate::cycle::CycleRecord;

/// The statistics thread's trace publisher and the batch it is filling.
pub struct TraceOutput {
    publisher: TracePublisher,
    /// Boxed: 21 KiB, allocated once here, then reused.
    batch: Box<TraceBatch>,
    /// When the batch's first entry came, ns; 0 while it is empty.
    first_entry_ns: u64,
    publish_errors: u64,
}

impl TraceOutput {
    /// Opens the robot's trace service for a daemon run that started at `started_ns`.
    pub fn open(robot: &str, ipc: &IpcSettings, started_ns: u64) -> Result<Self, ConnectError> {
        let publisher = TracePublisher::builder(robot)
            .ipc(ipc.clone())
            .publisher()?;
        let mut batch = Box::new(TraceBatch::EMPTY);
        batch.daemon_started_ns = started_ns;
        Ok(TraceOutput {
            publisher,
            batch,
            first_entry_ns: 0,
            publish_errors: 0,
        })
    }

    /// Adds a cycle, publishing the batch first when it is full.
    pub fn record(&mut self, record: &CycleRecord, now_ns: u64, ring_drops_total: u64) {
        if !self.batch.has_record_room() {
            self.flush(ring_drops_total);
        }
        self.batch.push_record(record);
        self.started(now_ns);
    }

    /// Adds a transition, publishing the batch first when its transitions are full.
    pub fn transition(&mut self, transition: &TransitionTrace, now_ns: u64, ring_drops_total: u64) {
        if !self.batch.has_transition_room() {
            self.flush(ring_drops_total);
        }
        self.batch.push_transition(transition);
        self.started(now_ns);
    }

    fn started(&mut self, now_ns: u64) {
        if self.first_entry_ns == 0 {
            self.first_entry_ns = now_ns.max(1);
        }
    }

    /// Publishes the batch if its first entry has waited long enough.
    pub fn tick(&mut self, now_ns: u64, ring_drops_total: u64) {
        if self.first_entry_ns != 0
            && now_ns.saturating_sub(self.first_entry_ns) >= TraceBatch::FLUSH_INTERVAL_NS
        {
            self.flush(ring_drops_total);
        }
    }

    /// Publishes what the batch holds (nothing when empty) and starts the next.
    pub fn flush(&mut self, ring_drops_total: u64) {
        if self.batch.is_empty() {
            return;
        }
        self.batch.batch_seq += 1;
        self.batch.ring_drops_total = ring_drops_total;
        if self.publisher.publish(&self.batch).is_err() {
            self.publish_errors += 1;
        }
        self.batch.clear();
        self.first_entry_ns = 0;
    }

    /// Batches that could not be published.
    pub fn publish_errors(&self) -> u64 {
        self.publish_errors
    }
}
