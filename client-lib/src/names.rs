//! Service names, built in one place from the robot name so the daemon, drivers and
//! monitors cannot disagree on a spelling.

use core::fmt;

/// Longest accepted robot name, in characters.
pub const MAX_ROBOT_NAME_LEN: usize = 64;

// The parts of every service name, `<SERVICE_ROOT>/<robot>/<channel>`. They are constants,
// not literals inside `ServiceNames::new`, so the C header (generated from this file) and
// any other binding state them from the one definition.

/// First segment of every service name.
pub const SERVICE_ROOT: &str = "balanced";
/// [`StateSample`](crate::StateSample), driver → daemon.
pub const STATE_CHANNEL: &str = "state";
/// Event notified by the driver after each state sample.
pub const STATE_EVENT_CHANNEL: &str = "state-event";
/// [`CurrentCommand`](crate::CurrentCommand), daemon → driver.
pub const COMMAND_CHANNEL: &str = "command";
/// Event notified by the daemon after each command.
pub const COMMAND_EVENT_CHANNEL: &str = "command-event";
/// [`Telemetry`](crate::Telemetry), daemon → monitors.
pub const TELEMETRY_CHANNEL: &str = "telemetry";
/// Event notified by the daemon after each telemetry message.
pub const TELEMETRY_EVENT_CHANNEL: &str = "telemetry-event";
/// [`TraceBatch`](crate::TraceBatch), daemon → recorders and live viewers.
pub const TRACE_CHANNEL: &str = "trace";
/// Event notified by the daemon after each trace batch.
pub const TRACE_EVENT_CHANNEL: &str = "trace-event";
/// Operator channels, one request-response service per operator:
/// `balanced/<robot>/operator/<id>` (see [`crate::Monitor`]).
pub const OPERATOR_CHANNEL: &str = "operator";
/// Event an operator notifies (and lets go of at once) when its channel wants serving.
pub const OPERATOR_EVENT_CHANNEL: &str = "operator-event";

/// The iceoryx2 service names of one robot: `balanced/<robot>/<channel>`.
///
/// Every publish-subscribe service has its own event service (`…-event`) that the publisher
/// notifies after each send, so the receiver can sleep in the kernel instead of polling.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    robot: String,
    state: String,
    state_event: String,
    command: String,
    command_event: String,
    telemetry: String,
    telemetry_event: String,
    trace: String,
    trace_event: String,
    operator_event: String,
}

impl ServiceNames {
    /// Validates the robot name (1–64 characters of `[A-Za-z0-9_-]`) and builds every name.
    ///
    /// The character set is restricted because the name becomes part of file names under
    /// `/dev/shm` and the iceoryx2 root path; a `/` or `..` would escape the namespace.
    pub fn new(robot_name: &str) -> Result<Self, InvalidRobotNameError> {
        validate_robot_name(robot_name)?;
        let n = |channel: &str| format!("{SERVICE_ROOT}/{robot_name}/{channel}");
        Ok(Self {
            robot: robot_name.to_owned(),
            state: n(STATE_CHANNEL),
            state_event: n(STATE_EVENT_CHANNEL),
            command: n(COMMAND_CHANNEL),
            command_event: n(COMMAND_EVENT_CHANNEL),
            telemetry: n(TELEMETRY_CHANNEL),
            telemetry_event: n(TELEMETRY_EVENT_CHANNEL),
            trace: n(TRACE_CHANNEL),
            trace_event: n(TRACE_EVENT_CHANNEL),
            operator_event: n(OPERATOR_EVENT_CHANNEL),
        })
    }

    /// The validated robot name.
    pub fn robot(&self) -> &str {
        &self.robot
    }
    /// `balanced/<robot>/state`: [`StateSample`](crate::StateSample), driver → daemon.
    pub fn state(&self) -> &str {
        &self.state
    }
    /// `balanced/<robot>/state-event`: notified after each state sample.
    pub fn state_event(&self) -> &str {
        &self.state_event
    }
    /// `balanced/<robot>/command`: [`CurrentCommand`](crate::CurrentCommand), daemon → driver.
    pub fn command(&self) -> &str {
        &self.command
    }
    /// `balanced/<robot>/command-event`: notified after each command.
    pub fn command_event(&self) -> &str {
        &self.command_event
    }
    /// `balanced/<robot>/telemetry`: [`Telemetry`](crate::Telemetry), daemon → monitors.
    pub fn telemetry(&self) -> &str {
        &self.telemetry
    }
    /// `balanced/<robot>/telemetry-event`: notified after each telemetry message.
    pub fn telemetry_event(&self) -> &str {
        &self.telemetry_event
    }
    /// `balanced/<robot>/trace`: [`TraceBatch`](crate::TraceBatch), every cycle, daemon →
    /// recorders and live viewers.
    pub fn trace(&self) -> &str {
        &self.trace
    }
    /// `balanced/<robot>/trace-event`: notified after each trace batch.
    pub fn trace_event(&self) -> &str {
        &self.trace_event
    }
    /// `balanced/<robot>/operator/<id>`: one operator's channel (`id` is the operator's own;
    /// an empty `id` gives the prefix every channel of this robot starts with).
    pub fn operator_channel(&self, id: &str) -> String {
        format!("{SERVICE_ROOT}/{}/{OPERATOR_CHANNEL}/{id}", self.robot)
    }
    /// `balanced/<robot>/operator-event`: an operator's knock.
    pub fn operator_event(&self) -> &str {
        &self.operator_event
    }
}

fn validate_robot_name(name: &str) -> Result<(), InvalidRobotNameError> {
    let ok_char = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-';
    let len = name.chars().count();
    if (1..=MAX_ROBOT_NAME_LEN).contains(&len) && name.chars().all(ok_char) {
        Ok(())
    } else {
        Err(InvalidRobotNameError {
            name: name.to_owned(),
        })
    }
}

/// A robot name that cannot be part of a service name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InvalidRobotNameError {
    /// The rejected name, as given.
    pub name: String,
}

impl fmt::Display for InvalidRobotNameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "invalid robot name {:?}: expected 1-{MAX_ROBOT_NAME_LEN} characters of A-Z, a-z, 0-9, '_' or '-'",
            self.name
        )
    }
}

impl std::error::Error for InvalidRobotNameError {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_built_from_the_robot_name() {
        let n = ServiceNames::new("wheelie-2_b").unwrap();
        assert_eq!(n.robot(), "wheelie-2_b");
        assert_eq!(n.state(), "balanced/wheelie-2_b/state");
        assert_eq!(n.state_event(), "balanced/wheelie-2_b/state-event");
        assert_eq!(n.command(), "balanced/wheelie-2_b/command");
        assert_eq!(n.command_event(), "balanced/wheelie-2_b/command-event");
        assert_eq!(
            n.operator_channel("7-0-1f"),
            "balanced/wheelie-2_b/operator/7-0-1f"
        );
        assert_eq!(n.operator_event(), "balanced/wheelie-2_b/operator-event");
        assert_eq!(n.telemetry(), "balanced/wheelie-2_b/telemetry");
        assert_eq!(n.telemetry_event(), "balanced/wheelie-2_b/telemetry-event");
        assert_eq!(n.trace(), "balanced/wheelie-2_b/trace");
        assert_eq!(n.trace_event(), "balanced/wheelie-2_b/trace-event");
    }

    #[test]
    fn valid_names_at_the_length_limits() {
        assert!(ServiceNames::new("a").is_ok());
        assert!(ServiceNames::new(&"Z".repeat(64)).is_ok());
    }

    #[test]
    fn invalid_names_are_rejected_with_the_value_and_the_allowed_form() {
        for bad in [
            "",
            "has space",
            "a/b",
            "..",
            "ä",
            "dot.ted",
            &"x".repeat(65),
        ] {
            let e = ServiceNames::new(bad).unwrap_err();
            assert_eq!(e.name, bad);
            let msg = e.to_string();
            assert!(msg.contains(&format!("{bad:?}")), "{msg}");
            assert!(
                msg.contains("1-64 characters of A-Z, a-z, 0-9, '_' or '-'"),
                "{msg}"
            );
        }
    }
}
