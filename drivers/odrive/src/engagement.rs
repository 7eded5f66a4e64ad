//! Whether the ODrive axes may carry torque: the driver's lifecycle, a table of (state, event).
//!
//! The daemon decides when current may flow; the driver decides when the motor controllers are
//! armed, and it is the last process that can still take torque away when the daemon, the bus
//! or an axis fails. Its rule is a chain of watchdogs:
//!
//! - the daemon's command goes stale (or its mode stops driving) → the driver sends zero
//!   torque and `Set_Axis_State(IDLE)` to both axes, once, and then **nothing more** to them;
//! - ODrive feeds its own watchdog on *every* frame addressed to an axis, polls included
//!   (`can_simple.cpp` calls `watchdog_feed()` before dispatch), so silence is the only way a
//!   dead driver lets the axis's watchdog trip. A killed driver, a dead bus and a driver that
//!   went silent all end the same way: the axis idles itself within `watchdog_timeout`.
//!
//! After any stop that the daemon did not order as `Disarmed`, the driver ends its session
//! (`Driver::end_session`) and starts a new one, so the daemon disarms and nothing resumes
//! balancing without `balancectl arm`, whatever the daemon's own resume rule would allow. The
//! table below is the whole rule; `tests` walk it with arbitrary event sequences.

/// What the driver is doing with the axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Engagement {
    /// Estimating the gyro bias with the robot at rest: no state is published, no frame sent.
    Calibrating,
    /// Axes idle, the driver silent to them. `cleared` says whether a stop still waits for a
    /// fresh non-driving command from the daemon before the axes may be armed again.
    Idle { cleared: bool },
    /// The arm handshake was sent (Clear_Errors, Set_Controller_Mode torque + passthrough,
    /// Set_Axis_State closed loop); zero torque each period until both heartbeats say
    /// CLOSED_LOOP_CONTROL.
    Engaging,
    /// Both axes in closed loop: the daemon's fresh command becomes torque each period.
    Engaged,
}

/// What happened this period, in the order of precedence [`classify`] gives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// Gyro bias and initial attitude are known.
    Calibrated,
    /// A fresh command whose mode drives current (Balancing, BringUp) or is about to (Armed).
    Drive,
    /// A fresh command from a daemon that is Disarmed: it ordered the stop, and leaving it
    /// needs `arm`.
    Disarmed,
    /// A fresh command from a daemon that is stopped in any other way (SafeStop, Fault, an
    /// unknown mode): it may resume by itself, which the driver does not follow.
    Stopped,
    /// No fresh command: timed out, non-finite, answering another session, none yet.
    CommandStale,
    /// The encoders or the IMU are older than their limit: no state to publish.
    SensorsStale,
    /// An axis heartbeat carries an error, or shows it left closed loop by itself.
    AxisFault,
    /// An axis heartbeat is older than its limit: the bus or the axis is gone.
    HeartbeatLost,
    /// Both heartbeats say CLOSED_LOOP_CONTROL without error.
    ClosedLoop,
    /// The handshake did not reach closed loop within `odrive.arm_timeout_ms`.
    EngageTimeout,
    /// SIGINT or SIGTERM.
    Shutdown,
}

impl Event {
    pub const ALL: [Event; 11] = [
        Event::Calibrated,
        Event::Drive,
        Event::Disarmed,
        Event::Stopped,
        Event::CommandStale,
        Event::SensorsStale,
        Event::AxisFault,
        Event::HeartbeatLost,
        Event::ClosedLoop,
        Event::EngageTimeout,
        Event::Shutdown,
    ];
}

/// The frames a transition sends, and whether it ends the daemon session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Nothing to the axes.
    Silent,
    /// The arm handshake: Clear_Errors, Set_Controller_Mode, Set_Input_Torque(0),
    /// Set_Axis_State(CLOSED_LOOP_CONTROL), to both axes.
    Handshake,
    /// Set_Input_Torque(0) to both axes (it feeds their watchdogs while closed loop is awaited
    /// or the daemon is armed but not yet balancing).
    ZeroTorque,
    /// The daemon's command as torque to both axes.
    Torque,
    /// Set_Input_Torque(0) and Set_Axis_State(IDLE) to both axes, once; then silence.
    Stop,
    /// [`Action::Stop`], and end the daemon session (a new one starts at once): the daemon
    /// disarms, and only `arm` lets current flow again.
    StopAndEndSession,
}

/// The table. Every (state, event) pair is spelled out; a new event or state makes this match
/// fail to compile until its row is written.
pub fn next(state: Engagement, event: Event) -> (Engagement, Action) {
    use Action::*;
    use Engagement::*;
    match (state, event) {
        (Calibrating, Event::Calibrated) => (Idle { cleared: true }, Silent),
        (Calibrating, Event::Shutdown) => (Calibrating, Silent),
        (
            Calibrating,
            Event::Drive
            | Event::Disarmed
            | Event::Stopped
            | Event::CommandStale
            | Event::SensorsStale
            | Event::AxisFault
            | Event::HeartbeatLost
            | Event::ClosedLoop
            | Event::EngageTimeout,
        ) => (Calibrating, Silent),

        (Idle { cleared: true }, Event::Drive) => (Engaging, Handshake),
        (Idle { cleared: false }, Event::Drive) => (Idle { cleared: false }, Silent),
        (Idle { .. }, Event::Disarmed | Event::Stopped) => (Idle { cleared: true }, Silent),
        (
            Idle { cleared },
            Event::Calibrated
            | Event::CommandStale
            | Event::SensorsStale
            | Event::AxisFault
            | Event::HeartbeatLost
            | Event::ClosedLoop
            | Event::EngageTimeout
            | Event::Shutdown,
        ) => (Idle { cleared }, Silent),

        (Engaging, Event::Drive | Event::Calibrated) => (Engaging, ZeroTorque),
        (Engaging, Event::ClosedLoop) => (Engaged, ZeroTorque),

        (Engaged, Event::Drive | Event::ClosedLoop | Event::Calibrated) => (Engaged, Torque),

        // Armed, engaging or engaged alike: a stop the daemon ordered as Disarmed (or a
        // shutdown) only idles the axes; any other ends the session as well.
        (Engaging | Engaged, Event::Disarmed | Event::Shutdown) => (Idle { cleared: false }, Stop),
        (
            Engaging | Engaged,
            Event::Stopped
            | Event::CommandStale
            | Event::SensorsStale
            | Event::AxisFault
            | Event::HeartbeatLost
            | Event::EngageTimeout,
        ) => (Idle { cleared: false }, StopAndEndSession),
    }
}

/// What the period's observations amount to, most severe first: a shutdown, then the axes'
/// own faults, then missing sensors, then the daemon's command. Only one event per period, so
/// the worst one wins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Observations {
    pub shutdown: bool,
    pub calibrated_now: bool,
    pub axis_fault: bool,
    pub heartbeat_lost: bool,
    pub engage_timed_out: bool,
    pub both_closed_loop: bool,
    pub sensors_stale: bool,
    pub command: CommandClass,
}

/// The daemon's newest command as [`classify`] needs it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CommandClass {
    #[default]
    Stale,
    Drive,
    Disarmed,
    Stopped,
}

/// The event of a period, for the state it is judged in: closed loop matters only while
/// engaging, and the heartbeat and engage timeout only while the axes are armed.
pub fn classify(state: Engagement, seen: &Observations) -> Event {
    let armed = matches!(state, Engagement::Engaging | Engagement::Engaged);
    if seen.shutdown {
        Event::Shutdown
    } else if seen.calibrated_now {
        Event::Calibrated
    } else if armed && seen.axis_fault {
        Event::AxisFault
    } else if armed && seen.heartbeat_lost {
        Event::HeartbeatLost
    } else if seen.sensors_stale {
        Event::SensorsStale
    } else if state == Engagement::Engaging && seen.engage_timed_out {
        Event::EngageTimeout
    } else {
        match seen.command {
            CommandClass::Stale => Event::CommandStale,
            CommandClass::Disarmed => Event::Disarmed,
            CommandClass::Stopped => Event::Stopped,
            CommandClass::Drive if state == Engagement::Engaging && seen.both_closed_loop => {
                Event::ClosedLoop
            }
            CommandClass::Drive => Event::Drive,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const STATES: [Engagement; 5] = [
        Engagement::Calibrating,
        Engagement::Idle { cleared: true },
        Engagement::Idle { cleared: false },
        Engagement::Engaging,
        Engagement::Engaged,
    ];

    fn sends_frames(action: Action) -> bool {
        action != Action::Silent
    }

    #[test]
    fn torque_flows_only_when_engaged_on_a_driving_command() {
        for state in STATES {
            for event in Event::ALL {
                let (_, action) = next(state, event);
                if action == Action::Torque {
                    assert_eq!(state, Engagement::Engaged, "{event:?}");
                    assert!(
                        matches!(event, Event::Drive | Event::ClosedLoop | Event::Calibrated),
                        "{state:?} {event:?}"
                    );
                }
            }
        }
    }

    fn any_event() -> impl Strategy<Value = Event> {
        (0..Event::ALL.len()).prop_map(|i| Event::ALL[i])
    }

    proptest! {
        /// The watchdog chain: once the axes were told to stop, nothing reaches them until a
        /// driving command arrives after a non-driving one; and every stop the daemon did
        /// not order as Disarmed ends the session.
        #[test]
        fn a_stop_is_followed_by_silence_until_the_daemon_clears_it(
            events in proptest::collection::vec(any_event(), 1..200)
        ) {
            let mut state = Engagement::Calibrating;
            let mut stopped_waiting_clear = false;
            for event in events {
                let before = state;
                let (after, action) = next(state, event);
                if stopped_waiting_clear {
                    // After a stop: silent until a Disarmed or Stopped command is seen.
                    prop_assert!(!sends_frames(action),
                        "{before:?} --{event:?}--> {action:?} while a stop awaits clearing");
                }
                if matches!(action, Action::Stop | Action::StopAndEndSession) {
                    prop_assert!(matches!(before, Engagement::Engaging | Engagement::Engaged));
                    prop_assert_eq!(after, Engagement::Idle { cleared: false });
                    stopped_waiting_clear = true;
                    let daemon_ordered = matches!(event, Event::Disarmed | Event::Shutdown);
                    prop_assert_eq!(action == Action::StopAndEndSession, !daemon_ordered);
                }
                if matches!(event, Event::Disarmed | Event::Stopped)
                    && matches!(before, Engagement::Idle { .. })
                {
                    stopped_waiting_clear = false;
                }
                // Torque only in Engaged, and Engaged only through a closed-loop confirmation.
                if after == Engagement::Engaged && before != Engagement::Engaged {
                    prop_assert_eq!(before, Engagement::Engaging);
                    prop_assert_eq!(event, Event::ClosedLoop);
                }
                state = after;
            }
        }

        /// The classifier never lets a command outrank a fault or a missing sensor.
        #[test]
        fn faults_outrank_commands(
            state_index in 0..STATES.len(),
            shutdown: bool, axis_fault: bool, heartbeat_lost: bool, sensors_stale: bool,
            both_closed_loop: bool, engage_timed_out: bool, command in 0..4u8,
        ) {
            let state = STATES[state_index];
            let seen = Observations {
                shutdown, calibrated_now: false, axis_fault, heartbeat_lost,
                engage_timed_out, both_closed_loop, sensors_stale,
                command: [CommandClass::Stale, CommandClass::Drive, CommandClass::Disarmed,
                          CommandClass::Stopped][usize::from(command)],
            };
            let event = classify(state, &seen);
            let armed = matches!(state, Engagement::Engaging | Engagement::Engaged);
            if shutdown {
                prop_assert_eq!(event, Event::Shutdown);
            } else if armed && (axis_fault || heartbeat_lost) || sensors_stale {
                prop_assert!(matches!(
                    event,
                    Event::AxisFault | Event::HeartbeatLost | Event::SensorsStale
                ));
                let (_, action) = next(state, event);
                prop_assert!(action != Action::Torque && action != Action::Handshake);
            }
        }
    }
}
