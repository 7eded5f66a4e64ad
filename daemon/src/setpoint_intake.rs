//! Operators' setpoints and requests, taken from iceoryx2 on the statistics thread and handed
//! to the control thread through the request ring ([`crate::cycle`]).
//!
//! Why not on the control thread: iceoryx2 connects new publishers inside `receive`, and every
//! `balancectl setpoint` or `arm` run is a new publisher whose segment the subscriber maps (and
//! allocates for). Here that costs the statistics thread a moment; on the control thread it
//! cost the loop a system allocation and a page-table change per operator command. The price
//! is latency: a request now waits for the statistics thread's next iteration (at most its
//! 2 ms sleep) before the control thread sees it.

use balance_client::{ConnectError, IpcSettings, SetpointSubscriber};

use crate::cycle::CycleConsumer;

/// The statistics thread's setpoint subscriber. Built on the thread that polls it (iceoryx2
/// ports are not `Send`).
pub struct SetpointIntake {
    subscriber: SetpointSubscriber,
    receive_errors: u64,
}

impl SetpointIntake {
    /// Subscribes to `robot_name`'s setpoint service.
    pub fn open(robot_name: &str, ipc: &IpcSettings) -> Result<Self, ConnectError> {
        let subscriber = SetpointSubscriber::builder(robot_name)
            .ipc(ipc.clone())
            .create()?;
        Ok(SetpointIntake {
            subscriber,
            receive_errors: 0,
        })
    }

    /// Moves every queued setpoint into the request ring, in order, as far as the ring has
    /// room; the rest stay queued in iceoryx2 for the next call. Returns how many it moved.
    pub fn hand_over(&mut self, rings: &mut CycleConsumer) -> usize {
        let mut moved = 0;
        while rings.has_request_room() {
            match self.subscriber.try_setpoint() {
                Ok(Some(setpoint)) => {
                    // Room was checked above and only this thread pushes.
                    let _ = rings.push_request(setpoint);
                    moved += 1;
                }
                Ok(None) => break,
                Err(_) => {
                    self.receive_errors += 1;
                    break;
                }
            }
        }
        moved
    }

    /// Receives that failed (iceoryx2 could not connect a publisher or read its sample).
    pub fn receive_errors(&self) -> u64 {
        self.receive_errors
    }
}
