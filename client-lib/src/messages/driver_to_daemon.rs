//! Motor driver (or simulated plant) → daemon: the sensed state of the robot.

use iceoryx2::prelude::ZeroCopySend;

/// One sensed state of the robot, published by the motor driver every control period.
///
/// The daemon checks every field before it uses a sample (finite, within bounds, `seq`
/// increasing within a session, stamp not in the future, not stale) and counts rejections
/// by [`RejectReason`](super::RejectReason).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("balanced.StateSample.v1")]
pub struct StateSample {
    /// Increases by at least one with every sample of one publisher session, starting at 1,
    /// so the daemon can detect gaps and replays. It restarts when `session_id` changes.
    pub seq: u64,
    /// Random and non-zero, drawn once per publisher session: a restarted driver starts a new
    /// session, so its `seq = 1` is told apart from an old sample replayed from shared memory.
    /// 0 is never valid: the daemon rejects it, because a command answering session 0 could
    /// not be told from one that answers no sample.
    pub session_id: u64,
    /// When the state was sensed: `CLOCK_MONOTONIC` in ns (see [`crate::clock`]), or the
    /// simulated time in ns when `flags` has [`StateSample::FLAG_SIMULATED_CLOCK`].
    pub stamp_ns: u64,
    /// Wheel-axle position along the ground, m.
    pub x_m: f64,
    /// Wheel-axle velocity along the ground, m/s.
    pub x_dot_m_s: f64,
    /// Body pitch from upright, rad (positive leans forward).
    pub pitch_rad: f64,
    /// Body pitch rate, rad/s.
    pub pitch_rate_rad_s: f64,
    /// Heading, rad.
    pub yaw_rad: f64,
    /// Heading rate, rad/s.
    pub yaw_rate_rad_s: f64,
    /// Bit set of `StateSample::FLAG_*`. Unknown bits make the daemon reject the sample.
    pub flags: u32,
    /// Keeps the size a multiple of 8 without implicit padding; write 0.
    pub _reserved: u32,
}

impl StateSample {
    /// `stamp_ns` is simulated time, not `CLOCK_MONOTONIC`: the plant runs in lockstep and
    /// waits for the command answering each sample, so the daemon must not judge staleness
    /// against its own clock.
    pub const FLAG_SIMULATED_CLOCK: u32 = 1 << 0;

    /// A connection probe: the driver wants to know the daemon hears it before it starts.
    /// The daemon validates a probe like any sample (it counts in the session's seq and
    /// stamps) and answers it with zero current, but it is no event of the lifecycle: it
    /// neither arms nor balances, and the controller never steps on it. A lockstep plant
    /// probes until answered and then runs in the same session, so the controller's first
    /// step is the run's first sample.
    pub const FLAG_PROBE: u32 = 1 << 1;

    /// The driver's last sample: it stops now (its run is over, it was told to quit), so the
    /// silence that follows is an end, not an outage. The daemon validates it like any
    /// sample and answers it with zero; from the followed session it ends that session
    /// (`driver end` in the lifecycle table): a balancing robot is disarmed, nothing resumes
    /// it, and the next driver needs `arm`. Without it, a driver that simply stops looks the
    /// same as one that died: a stale-sample stop.
    pub const FLAG_SESSION_END: u32 = 1 << 2;

    /// Every flag bit this protocol version defines.
    pub const KNOWN_FLAGS: u32 =
        Self::FLAG_SIMULATED_CLOCK | Self::FLAG_PROBE | Self::FLAG_SESSION_END;

    /// An all-zero sample (`seq` 0 is never published; use it as a starting value).
    pub const fn zeroed() -> Self {
        Self {
            seq: 0,
            session_id: 0,
            stamp_ns: 0,
            x_m: 0.0,
            x_dot_m_s: 0.0,
            pitch_rad: 0.0,
            pitch_rate_rad_s: 0.0,
            yaw_rad: 0.0,
            yaw_rate_rad_s: 0.0,
            flags: 0,
            _reserved: 0,
        }
    }

    /// The state vector in the order the controller uses:
    /// `[x, x_dot, theta, theta_dot, psi, psi_dot]` (theta = pitch, psi = yaw).
    pub const fn state_array(&self) -> [f64; 6] {
        [
            self.x_m,
            self.x_dot_m_s,
            self.pitch_rad,
            self.pitch_rate_rad_s,
            self.yaw_rad,
            self.yaw_rate_rad_s,
        ]
    }

    /// True when every physical field is finite (no NaN or infinity).
    pub fn is_finite(&self) -> bool {
        self.state_array().iter().all(|v| v.is_finite())
    }

    /// True when the stamp is simulated time (see [`StateSample::FLAG_SIMULATED_CLOCK`]).
    pub const fn has_simulated_clock(&self) -> bool {
        self.flags & Self::FLAG_SIMULATED_CLOCK != 0
    }

    /// True for a connection probe (see [`StateSample::FLAG_PROBE`]).
    pub const fn is_probe(&self) -> bool {
        self.flags & Self::FLAG_PROBE != 0
    }

    /// True for a driver's last sample (see [`StateSample::FLAG_SESSION_END`]).
    pub const fn is_session_end(&self) -> bool {
        self.flags & Self::FLAG_SESSION_END != 0
    }

    /// Flag bits this protocol version does not define (non-zero means reject).
    pub const fn unknown_flags(&self) -> u32 {
        self.flags & !Self::KNOWN_FLAGS
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// A sample whose six state fields are 1 to 6 in field order, so that a test reading them
    /// back elsewhere can tell which field went where.
    pub(in crate::messages) fn numbered_state() -> StateSample {
        StateSample {
            x_m: 1.0,
            x_dot_m_s: 2.0,
            pitch_rad: 3.0,
            pitch_rate_rad_s: 4.0,
            yaw_rad: 5.0,
            yaw_rate_rad_s: 6.0,
            ..StateSample::zeroed()
        }
    }

    #[test]
    fn state_array_order_is_x_xdot_theta_thetadot_psi_psidot() {
        let s = numbered_state();
        assert_eq!(s.state_array(), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    }

    #[test]
    fn layout_has_no_implicit_padding() {
        // 3 u64 + 6 f64 + 2 u32: any other size means the compiler inserted padding, whose
        // bytes would be uninitialised in shared memory.
        assert_eq!(size_of::<StateSample>(), 3 * 8 + 6 * 8 + 2 * 4);
        assert_eq!(align_of::<StateSample>(), 8);
    }

    #[test]
    fn flags_decode() {
        let mut s = StateSample::zeroed();
        assert!(!s.has_simulated_clock());
        s.flags = StateSample::FLAG_SIMULATED_CLOCK;
        assert!(s.has_simulated_clock());
        assert_eq!(s.unknown_flags(), 0);
        s.flags |= 1 << 7;
        assert_eq!(s.unknown_flags(), 1 << 7);
    }

    #[test]
    fn non_finite_is_detected() {
        let mut s = StateSample::zeroed();
        assert!(s.is_finite());
        s.pitch_rate_rad_s = f64::NAN;
        assert!(!s.is_finite());
    }
}
