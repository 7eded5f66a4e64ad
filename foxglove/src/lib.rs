//! `balance-foxglove`: the robot's cycles as Foxglove topics.
//!
//! One crate owns the topics (names, message fields, the conversion from a cycle record), so
//! a recording of the daemon (`balanced --record run.mcap`), of the offline simulator
//! (`balance-sim run --record`), of the plant process (`balance-plant --record`) and the
//! live view (the `balance-foxglove` bridge) carry the same data under the same names and
//! open side by side in Foxglove.
//!
//! It links the client library only (the wire's [`CycleRecord`](balance_client::messages::CycleRecord)
//! and trace service), never the control math or the daemon. The live server is behind the
//! default `websocket` feature; recorders leave it off. The fleet's zenoh session
//! ([`fleet_session`]), which both the fleet bridge and `balance-foxglove --zenoh` open, and
//! the desk's reading of it into one robot-per-prefix view ([`fleet_view`],
//! [`topics::FleetTopics`]) are behind the default `zenoh` feature, beside the topics both
//! carry.

#[cfg(feature = "zenoh")]
pub mod fleet_session;
#[cfg(feature = "zenoh")]
pub mod fleet_view;
pub mod read;
pub mod recorder;
pub mod topics;

pub use read::{read_recording, ReadError, RecordedCycle, Recording};
pub use recorder::{rotated_path, tagged_path, FileCounts, McapRecorder};
pub use topics::{CycleMessages, Topics, WallClock};
