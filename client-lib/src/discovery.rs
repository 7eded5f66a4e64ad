//! Which robots have a daemon under one [`IpcSettings`]: `balancectl list`, and the hint a
//! driver prints when nobody answers it.
//!
//! A robot is known by its telemetry service, `balanced/<robot>/telemetry`: the daemon creates it
//! at start-up and iceoryx2 removes it when the last process using it goes, so it exists while
//! a daemon runs (or a monitor still holds it, or a daemon died without cleaning up). Whether a
//! daemon is behind it comes from the service's node list: only the daemon creates the node
//! `balanced-telemetry-<robot>`, and iceoryx2 knows whether that node's process is alive.
//!
//! Listing reads iceoryx2's service and node files and creates nothing, so it neither shows up
//! in another listing nor keeps a service alive.

use core::fmt;
use std::ffi::OsString;
use std::os::unix::ffi::OsStringExt;
use std::path::PathBuf;

use iceoryx2::node::NodeView;
use iceoryx2::prelude::{ipc, CallbackProgression, NodeState, SemanticString};
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
use iceoryx2::service::{Service, ServiceDetails};

use crate::ipc::{node_name, IpcSettings, IpcSettingsError};
use crate::names::ServiceNames;

/// What the node list of a robot's telemetry service says about its daemon.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DaemonNode {
    /// The daemon's telemetry node belongs to a live process: a daemon runs.
    Alive {
        /// The daemon's process id.
        pid: i32,
    },
    /// The daemon's process died without cleaning up (`kill -9`, a crash): no daemon runs. The
    /// next daemon for the robot reclaims what it left.
    Dead {
        /// The process id the daemon had.
        pid: i32,
    },
    /// No daemon node: only other processes (monitors, a `balancectl` still waiting) hold the
    /// service open.
    Absent,
    /// iceoryx2 cannot tell whether the daemon's process lives (it belongs to another user, or
    /// its node files are inconsistent); its telemetry decides.
    Unknown,
}

/// One robot whose telemetry service exists.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotService {
    /// The robot name (the daemon's `robot_name`).
    pub robot: String,
    /// Whether its daemon's node is alive.
    pub daemon: DaemonNode,
}

/// iceoryx2's files could not be listed.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum RobotListError {
    /// The settings cannot be turned into an iceoryx2 config.
    InvalidIpcSettings(IpcSettingsError),
    /// iceoryx2 could not read its service directory.
    List {
        /// The root path iceoryx2 looked in.
        root: PathBuf,
        /// The prefix it looked for.
        prefix: String,
        /// The iceoryx2 error.
        detail: String,
    },
}

impl fmt::Display for RobotListError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RobotListError::InvalidIpcSettings(e) => e.fmt(f),
            RobotListError::List {
                root,
                prefix,
                detail,
            } => write!(
                f,
                "cannot list the iceoryx2 services under root {} with prefix {prefix:?}: {detail}",
                root.display()
            ),
        }
    }
}

impl std::error::Error for RobotListError {}

impl From<IpcSettingsError> for RobotListError {
    fn from(e: IpcSettingsError) -> Self {
        RobotListError::InvalidIpcSettings(e)
    }
}

/// The root directory iceoryx2 uses for `settings`: the configured one, or iceoryx2's own
/// default (`/tmp/iceoryx2/` on Linux), taken from iceoryx2 rather than spelled here.
pub fn ipc_root(settings: &IpcSettings) -> PathBuf {
    match &settings.root_path {
        Some(root) => root.clone(),
        None => {
            let default = iceoryx2::prelude::Config::default();
            PathBuf::from(OsString::from_vec(
                default.global.root_path().as_bytes().to_vec(),
            ))
        }
    }
}

/// How long a driver waits for its first fresh command before it says no daemon answers: a
/// daemon answers each sample within a period once connected, and a second covers connecting
/// on a loaded machine.
pub const ANSWER_WINDOW: core::time::Duration = core::time::Duration::from_secs(1);

/// The one line a driver prints when no daemon answered within [`ANSWER_WINDOW`]: what it
/// tried (robot name, prefix, root: a typo in any of them leaves the driver on zero current,
/// looking healthy) and the command that lists the robots that do run there.
pub fn no_daemon_answered(robot: &str, settings: &IpcSettings) -> String {
    let mut list = format!("balancectl list --ipc-prefix {}", settings.prefix);
    if let Some(root) = &settings.root_path {
        list.push_str(&format!(" --ipc-root {}", root.display()));
    }
    format!(
        "no daemon answered within {} s: no fresh command for robot {robot:?} under ipc prefix \
         {:?} and root {}; `{list}` shows the robots that run there",
        ANSWER_WINDOW.as_secs(),
        settings.prefix,
        ipc_root(settings).display(),
    )
}

/// Every robot with a telemetry service under `settings`, sorted by name, with what iceoryx2
/// knows of its daemon. An empty list means no daemon runs there (or none ever did since the
/// last reboot). A robot whose daemon died is listed with [`DaemonNode::Dead`], not left out:
/// that is the case an operator most needs to see.
pub fn list_robots(settings: &IpcSettings) -> Result<Vec<RobotService>, RobotListError> {
    let config = settings.to_config()?;
    let mut robots: Vec<RobotService> = Vec::new();
    ipc::Service::list(&config, |details| {
        if let Some(found) = robot_service(&details) {
            robots.push(found);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| RobotListError::List {
        root: ipc_root(settings),
        prefix: settings.prefix.clone(),
        detail: e.to_string(),
    })?;
    robots.sort_by(|a, b| a.robot.cmp(&b.robot));
    Ok(robots)
}

/// The robot of a `balanced/<robot>/telemetry` publish-subscribe service, else `None`.
fn robot_service(details: &ServiceDetails<ipc::Service>) -> Option<RobotService> {
    if !matches!(
        details.static_details.messaging_pattern(),
        MessagingPattern::PublishSubscribe(_)
    ) {
        return None;
    }
    let robot = robot_of_telemetry_service(details.static_details.name().as_str())?;
    let daemon_node = node_name(crate::telemetry::NODE_ROLE, robot);
    let nodes = details
        .dynamic_details
        .as_ref()
        .map(|d| d.nodes.as_slice())
        .unwrap_or_default();
    Some(RobotService {
        robot: robot.to_owned(),
        daemon: judge_daemon_node(nodes, &daemon_node, details.dynamic_details.is_some()),
    })
}

/// `balanced/<robot>/telemetry` → `robot`, checked by building the names again so that this
/// parse can never accept what [`ServiceNames`] would not produce.
fn robot_of_telemetry_service(service: &str) -> Option<&str> {
    let robot = service
        .strip_prefix("balanced/")?
        .strip_suffix("/telemetry")?;
    let names = ServiceNames::new(robot).ok()?;
    (names.telemetry() == service).then_some(robot)
}

/// A live daemon node wins over a dead one (a daemon restarted after `kill -9` before anyone
/// reaped its predecessor); a node whose liveness iceoryx2 cannot see leaves it unknown.
fn judge_daemon_node(
    nodes: &[NodeState<ipc::Service>],
    daemon_node: &str,
    readable: bool,
) -> DaemonNode {
    if !readable {
        return DaemonNode::Unknown;
    }
    let named = |view: &dyn NodeView| {
        view.details()
            .as_ref()
            .filter(|d| d.name().as_str() == daemon_node)
            .map(|d| d.process_id().value())
    };
    let mut verdict = DaemonNode::Absent;
    for node in nodes {
        match node {
            NodeState::Alive(view) => match named(view) {
                Some(pid) => return DaemonNode::Alive { pid },
                // A live node without readable details may be the daemon's.
                None if view.details().is_none() => verdict = DaemonNode::Unknown,
                None => {}
            },
            NodeState::Dead(view) => {
                if let Some(pid) = named(view) {
                    if verdict == DaemonNode::Absent {
                        verdict = DaemonNode::Dead { pid };
                    }
                }
            }
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => verdict = DaemonNode::Unknown,
        }
    }
    verdict
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_telemetry_service_names_name_a_robot() {
        assert_eq!(
            robot_of_telemetry_service("balanced/wheelie-2/telemetry"),
            Some("wheelie-2")
        );
        for other in [
            "balanced/wheelie/telemetry-event",
            "balanced/wheelie/state",
            "balanced//telemetry",
            "balanced/a/b/telemetry",
            "other/wheelie/telemetry",
            "balanced/dot.ted/telemetry",
        ] {
            assert_eq!(robot_of_telemetry_service(other), None, "{other}");
        }
    }

    #[test]
    fn the_root_is_the_configured_one_or_iceoryx2_s_default() {
        let own = IpcSettings {
            root_path: Some("/run/balanced/iceoryx2".into()),
            prefix: "p_".into(),
        };
        assert_eq!(ipc_root(&own), PathBuf::from("/run/balanced/iceoryx2"));
        let default = ipc_root(&IpcSettings::default());
        assert!(default.is_absolute(), "{}", default.display());
    }

    #[test]
    fn no_nodes_means_no_daemon_and_unreadable_means_unknown() {
        assert_eq!(
            judge_daemon_node(&[], "balanced-telemetry-x", true),
            DaemonNode::Absent
        );
        assert_eq!(
            judge_daemon_node(&[], "balanced-telemetry-x", false),
            DaemonNode::Unknown
        );
    }
}
