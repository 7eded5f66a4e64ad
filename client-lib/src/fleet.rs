//! The fleet's zenoh key expressions and the attachment every fleet sample carries.
//!
//! The fleet bridge (`balance-zenoh`) publishes a robot's daemon on zenoh under
//! `balanced/<robot>/…`, and the desk tools (`balancectl fleet`, `balance-foxglove --zenoh`)
//! read it back. The keys are built here, from the same robot-name rule and root as the
//! iceoryx2 service names ([`crate::names`]), so no process spells a key of its own and a
//! valid robot name is always a valid zenoh key chunk (no `*`, `$`, `?`, `#` or `/`).
//!
//! This module is plain strings and bytes: no zenoh types, so a motor driver linking this
//! crate still links no network stack.

use crate::names::{InvalidRobotNameError, ServiceNames, SERVICE_ROOT};

/// `balanced/<robot>/telemetry`: the `balancectl status --json` object of every telemetry
/// message the daemon publishes (10 Hz).
pub const TELEMETRY_KEY: &str = "telemetry";
/// `balanced/<robot>/state`: state, reference and command of one cycle, decimated.
pub const STATE_KEY: &str = "state";
/// `balanced/<robot>/transitions`: every lifecycle transition, in order.
pub const TRANSITIONS_KEY: &str = "transitions";
/// `balanced/<robot>/bridge`: the bridge's own counts (published, dropped, gaps), 1 Hz.
pub const BRIDGE_KEY: &str = "bridge";
/// `balanced/<robot>/alive`: the bridge's liveliness token; it ends when the bridge does.
pub const ALIVE_KEY: &str = "alive";
/// `balanced/<robot>/status`: a queryable answering the newest telemetry JSON.
pub const STATUS_KEY: &str = "status";
/// `balanced/<robot>/disarm`: a queryable that disarms the robot and answers the daemon's
/// verdict; declared only when the bridge's config allows it (mutual TLS and an ACL).
pub const DISARM_KEY: &str = "disarm";
/// Requests a network peer may ask for and is always refused: the bridge answers each with
/// an error naming the local command, so a desk sees a refusal rather than silence.
pub const REFUSED_KEYS: [&str; 4] = ["arm", "reset", "setpoint", "bringup"];

/// Every key a bridge uses for one robot: `balanced/<robot>/<channel>`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FleetKeys {
    robot: String,
}

impl FleetKeys {
    /// The keys of `robot`; the name follows the daemon's rule (1–64 of `[A-Za-z0-9_-]`).
    pub fn new(robot: &str) -> Result<FleetKeys, InvalidRobotNameError> {
        ServiceNames::new(robot)?;
        Ok(FleetKeys {
            robot: robot.to_owned(),
        })
    }

    /// The robot's name.
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// `balanced/<robot>/<channel>` for one of this module's channel constants.
    pub fn key(&self, channel: &str) -> String {
        format!("{SERVICE_ROOT}/{}/{channel}", self.robot)
    }
}

/// `balanced/*/<channel>`: the channel of every robot, for a desk's subscriber.
pub fn every_robot(channel: &str) -> String {
    format!("{SERVICE_ROOT}/*/{channel}")
}

/// The robot a fleet key belongs to (`balanced/<robot>/…`), if it is one.
pub fn robot_of(key: &str) -> Option<&str> {
    let rest = key.strip_prefix(SERVICE_ROOT)?.strip_prefix('/')?;
    let (robot, _channel) = rest.split_once('/')?;
    ServiceNames::new(robot).ok().map(|_| robot)
}

/// What every fleet sample carries beside its payload, as zenoh's attachment: the daemon's
/// sequence number of the item and its stamp, so a reader sees gaps and age without parsing
/// the payload. 16 bytes, both little-endian `u64`.
///
/// `stamp_ns` is the robot computer's `CLOCK_MONOTONIC` ([`crate::clock`]) when the daemon
/// made the item: a cycle's command publish, a transition's time, a telemetry message's
/// (the daemon's start plus its uptime). It is comparable only with clocks of the same
/// computer; a desk uses its own arrival time for "last seen".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleStamp {
    /// The daemon's number of the item: a cycle's `seq`, a telemetry message's `seq`, a
    /// transition's `index`.
    pub seq: u64,
    /// The daemon's `CLOCK_MONOTONIC` stamp, ns.
    pub stamp_ns: u64,
}

impl SampleStamp {
    /// The attachment's size in bytes.
    pub const LEN: usize = 16;

    /// The attachment's bytes.
    pub fn to_bytes(self) -> [u8; SampleStamp::LEN] {
        let mut b = [0; SampleStamp::LEN];
        b[..8].copy_from_slice(&self.seq.to_le_bytes());
        b[8..].copy_from_slice(&self.stamp_ns.to_le_bytes());
        b
    }

    /// Reads an attachment; `None` unless it is exactly [`SampleStamp::LEN`] bytes.
    pub fn from_bytes(bytes: &[u8]) -> Option<SampleStamp> {
        let bytes: &[u8; SampleStamp::LEN] = bytes.try_into().ok()?;
        let (seq, stamp) = bytes.split_at(8);
        Some(SampleStamp {
            seq: u64::from_le_bytes(seq.try_into().ok()?),
            stamp_ns: u64::from_le_bytes(stamp.try_into().ok()?),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_share_the_service_root_and_the_robot_name_rule() {
        let k = FleetKeys::new("wheelie-2_b").unwrap();
        assert_eq!(k.key(TELEMETRY_KEY), "balanced/wheelie-2_b/telemetry");
        assert_eq!(k.key(ALIVE_KEY), "balanced/wheelie-2_b/alive");
        assert_eq!(every_robot(STATE_KEY), "balanced/*/state");
        assert!(FleetKeys::new("a/b").is_err());
        assert!(FleetKeys::new("**").is_err());
    }

    #[test]
    fn robot_of_reads_back_only_valid_names() {
        assert_eq!(robot_of("balanced/r1/telemetry"), Some("r1"));
        assert_eq!(robot_of("balanced/r1/a/b"), Some("r1"));
        assert_eq!(robot_of("balanced/r*/telemetry"), None);
        assert_eq!(robot_of("other/r1/telemetry"), None);
        assert_eq!(robot_of("balanced/r1"), None);
    }

    #[test]
    fn stamps_round_trip_and_refuse_other_lengths() {
        let s = SampleStamp {
            seq: 0x0102_0304_0506_0708,
            stamp_ns: u64::MAX - 1,
        };
        let b = s.to_bytes();
        assert_eq!(b[0], 0x08, "little-endian");
        assert_eq!(SampleStamp::from_bytes(&b), Some(s));
        assert_eq!(SampleStamp::from_bytes(&b[..15]), None);
        assert_eq!(SampleStamp::from_bytes(&[0; 17]), None);
    }
}
