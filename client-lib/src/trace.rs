//! The `trace` service: every control cycle, in batches, from the daemon's statistics thread
//! to recorders and live viewers (`balance-foxglove`).

use core::time::Duration;

use crate::ipc::{
    self, ConnectError, Connector, IpcNode, IpcNotifier, IpcSettings, MessagePublishError,
    MessageReceiveError, MessageWaitError, PreciseListener, Pub, Sub,
};
use crate::messages::TraceBatch;

/// Builder for [`TracePublisher`] and [`TraceSubscriber`].
#[derive(Debug, Clone)]
pub struct TraceBuilder {
    robot: String,
    ipc: IpcSettings,
}

impl TraceBuilder {
    /// Where iceoryx2 keeps its files; must match the daemon's.
    pub fn ipc(mut self, settings: IpcSettings) -> Self {
        self.ipc = settings;
        self
    }

    /// The daemon's end. Fails with [`ConnectError::AlreadyPublished`] if another daemon
    /// traces the robot.
    pub fn publisher(self) -> Result<TracePublisher, ConnectError> {
        let (names, c, node) = Connector::open(&self.robot, &self.ipc, "trace")?;
        let (publisher, notifier) = c.publishing(&node, &names, &ipc::TRACE, "balanced daemon")?;
        Ok(TracePublisher {
            publisher,
            notifier,
            _node: node,
        })
    }

    /// A viewer's end; works whether or not the daemon runs (batches arrive once it does).
    pub fn subscriber(self) -> Result<TraceSubscriber, ConnectError> {
        let (names, c, node) = Connector::open(&self.robot, &self.ipc, "trace-viewer")?;
        let (subscriber, listener) = c.subscribing(&node, &names, &ipc::TRACE)?;
        Ok(TraceSubscriber {
            subscriber,
            listener,
            _node: node,
            run: None,
            missed_batches: 0,
            received_batches: 0,
        })
    }
}

/// Publishes [`TraceBatch`]es; used by the daemon's statistics thread only.
///
/// Not `Send`: build it on the thread that publishes.
pub struct TracePublisher {
    publisher: Pub<TraceBatch>,
    notifier: IpcNotifier,
    _node: IpcNode,
}

impl TracePublisher {
    /// Starts configuring the trace service of `robot_name`.
    pub fn builder(robot_name: &str) -> TraceBuilder {
        TraceBuilder {
            robot: robot_name.to_owned(),
            ipc: IpcSettings::default(),
        }
    }

    /// Publishes one batch and wakes viewers. With no viewer connected this is a loan and a
    /// send into nobody's queue.
    pub fn publish(&self, batch: &TraceBatch) -> Result<(), MessagePublishError> {
        ipc::publish(&self.publisher, &self.notifier, batch)
    }
}

/// A viewer's connection to the trace service: batches in order, with the ones it missed
/// counted (its queue overflowed because it was too slow, see [`crate::qos::TRACE`]).
///
/// Not `Send`: build it on the thread that uses it.
pub struct TraceSubscriber {
    subscriber: Sub<TraceBatch>,
    listener: PreciseListener,
    _node: IpcNode,
    /// `(daemon_started_ns, batch_seq)` of the newest batch seen.
    run: Option<(u64, u64)>,
    missed_batches: u64,
    received_batches: u64,
}

impl TraceSubscriber {
    /// Hands every batch that arrived since the last call to `each`, oldest first, straight
    /// from shared memory; returns how many there were.
    pub fn receive(
        &mut self,
        mut each: impl FnMut(&TraceBatch),
    ) -> Result<usize, MessageReceiveError> {
        let mut count = 0;
        while let Some(sample) = self.subscriber.receive().map_err(MessageReceiveError)? {
            let batch = sample.payload();
            self.account(batch.daemon_started_ns, batch.batch_seq);
            each(batch);
            count += 1;
        }
        Ok(count)
    }

    /// Waits up to `timeout` for the next batch; true when one may be there.
    pub fn wait(&self, timeout: Duration) -> Result<bool, MessageWaitError> {
        self.listener
            .wait_at_most(timeout)
            .map(|n| n > 0)
            .map_err(MessageWaitError::Wait)
    }

    /// Batches this viewer never received: gaps in `batch_seq` within one daemon run.
    pub fn missed_batches(&self) -> u64 {
        self.missed_batches
    }

    /// Batches received so far.
    pub fn received_batches(&self) -> u64 {
        self.received_batches
    }

    fn account(&mut self, started_ns: u64, seq: u64) {
        self.received_batches += 1;
        if let Some((run, last)) = self.run {
            if run == started_ns && seq > last {
                self.missed_batches += seq - last - 1;
            }
        }
        self.run = Some((started_ns, seq));
    }
}
