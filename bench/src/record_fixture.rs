//! The daemon-record cycle the figures' tests build their records from: the library's tests
//! and balance-report's (which includes this file by path) vary it by struct update.

use balance_control::WheelCurrents;
use balance_plant::daemon_record::RecordedCycle;

/// Cycle `seq` of driver session `session_id` on CSV line `seq + 1`, stamped `seq` ms: at
/// rest, with a zero reference and command, mode and fault code 0, no flags.
pub fn cycle(seq: u64, session_id: u64) -> RecordedCycle {
    RecordedCycle {
        line: seq as usize + 1,
        t_s: 0.0,
        seq,
        session_id,
        stamp_ns: seq * 1_000_000,
        state: [0.0; 6],
        x_d: Some(0.0),
        psi_d: Some(0.0),
        currents: WheelCurrents::ZERO,
        mode: 0,
        fault: 0,
        flags: 0,
    }
}
