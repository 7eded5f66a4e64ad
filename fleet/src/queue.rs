//! The bounded, drop-oldest queue between the bridge's iceoryx2 side and its zenoh side.
//!
//! zenoh's `put` with `CongestionControl::Drop` waits at most its `wait_before_drop` (1 ms by
//! default) for a congested link, and a peer may stall it longer through scheduling. The
//! iceoryx2 side must never wait for that: a bridge that stops reading the daemon's trace only
//! loses its own view (the daemon never waits for a reader), but it would then report stale
//! data as new. So the reader pushes here and never blocks; when the queue is full the oldest
//! item goes, because a fleet view wants the newest state, and every item dropped is counted.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// A fixed-capacity FIFO whose `push` never waits: a full queue drops its oldest item.
pub struct DropOldest<T> {
    capacity: usize,
    inner: Mutex<Inner<T>>,
    ready: Condvar,
}

struct Inner<T> {
    items: VecDeque<T>,
    pushed: u64,
    dropped: u64,
    closed: bool,
}

/// What a queue has seen: every pushed item was either popped, dropped, or is still queued.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct QueueCounts {
    /// Items pushed in total.
    pub pushed: u64,
    /// Items dropped because the queue was full when a newer one came.
    pub dropped: u64,
    /// Items waiting now.
    pub queued: u64,
}

impl<T> DropOldest<T> {
    /// An empty queue of `capacity` items (at least 1).
    pub fn new(capacity: usize) -> DropOldest<T> {
        let capacity = capacity.max(1);
        DropOldest {
            capacity,
            inner: Mutex::new(Inner {
                items: VecDeque::with_capacity(capacity),
                pushed: 0,
                dropped: 0,
                closed: false,
            }),
            ready: Condvar::new(),
        }
    }

    /// The lock; a panic elsewhere while it was held leaves plain counts and items, which are
    /// still consistent, so the queue goes on rather than poisoning the bridge.
    fn lock(&self) -> MutexGuard<'_, Inner<T>> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Queues `item`, dropping the oldest when full. Never waits for the consumer.
    pub fn push(&self, item: T) {
        let mut inner = self.lock();
        if inner.items.len() == self.capacity {
            inner.items.pop_front();
            inner.dropped += 1;
        }
        inner.items.push_back(item);
        inner.pushed += 1;
        drop(inner);
        self.ready.notify_one();
    }

    /// The oldest item, waiting up to `timeout` for one; `None` on timeout or once closed and
    /// empty.
    pub fn pop(&self, timeout: Duration) -> Option<T> {
        let inner = self.lock();
        let (mut inner, _) = self
            .ready
            .wait_timeout_while(inner, timeout, |i| i.items.is_empty() && !i.closed)
            .unwrap_or_else(|e| e.into_inner());
        inner.items.pop_front()
    }

    /// Wakes the consumer for good: `pop` returns what is left, then `None` at once.
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    /// Whether [`DropOldest::close`] was called.
    pub fn is_closed(&self) -> bool {
        self.lock().closed
    }

    /// The counts as of now.
    pub fn counts(&self) -> QueueCounts {
        let inner = self.lock();
        QueueCounts {
            pushed: inner.pushed,
            dropped: inner.dropped,
            queued: inner.items.len() as u64,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_full_queue_keeps_the_newest() {
        let q = DropOldest::new(3);
        for i in 0..5 {
            q.push(i);
        }
        let got: Vec<i32> = std::iter::from_fn(|| q.pop(Duration::ZERO)).collect();
        assert_eq!(got, [2, 3, 4]);
        assert_eq!(
            q.counts(),
            QueueCounts {
                pushed: 5,
                dropped: 2,
                queued: 0
            }
        );
    }

    #[test]
    fn close_wakes_a_waiting_consumer() {
        let q = std::sync::Arc::new(DropOldest::<u8>::new(1));
        let waiter = {
            let q = q.clone();
            std::thread::spawn(move || q.pop(Duration::from_secs(60)))
        };
        std::thread::sleep(Duration::from_millis(20));
        q.close();
        assert_eq!(waiter.join().unwrap(), None);
    }

    proptest! {
        /// Whatever the interleaving of pushes and pops: nothing is invented, nothing is
        /// lost uncounted, order is kept, and the queue never holds more than its capacity.
        #[test]
        fn every_item_is_popped_dropped_or_queued(
            capacity in 1usize..6,
            ops in proptest::collection::vec(any::<bool>(), 0..200),
        ) {
            let q = DropOldest::new(capacity);
            let (mut next, mut popped) = (0u64, Vec::new());
            for push in ops {
                if push {
                    q.push(next);
                    next += 1;
                } else if let Some(v) = q.pop(Duration::ZERO) {
                    popped.push(v);
                }
                prop_assert!(q.counts().queued as usize <= capacity);
            }
            let c = q.counts();
            prop_assert_eq!(c.pushed, next);
            prop_assert_eq!(c.pushed, popped.len() as u64 + c.dropped + c.queued);
            prop_assert!(popped.windows(2).all(|w| w[0] < w[1]));
        }
    }
}
