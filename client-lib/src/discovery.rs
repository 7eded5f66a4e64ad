//! Which robots have a daemon under one [`IpcSettings`]: `balancectl list`, and the hints a
//! driver or viewer prints when nobody answers it, or when the daemon that answers never
//! balances.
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
use crate::messages::{CurrentCommand, FaultCode, Mode};
use crate::names::ServiceNames;
use crate::shm::SHM_DIR;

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
        None => os_path(iceoryx2::prelude::Config::default().global.root_path()),
    }
}

/// Removes the iceoryx2 files whose names `matches` accepts: in [`SHM_DIR`], and in iceoryx2's
/// default root and the node and service folders in it (the folders [`list_robots`] reads).
///
/// A process killed with SIGKILL (or one that crashed) leaves its shared-memory segments and
/// its node and service files behind, and a prefix keeps its `…global_mgmt` segment in
/// /dev/shm even after a clean shutdown. A supervisor or test that gives its processes a
/// private prefix calls this once they have ended, so that repeated runs do not fill /dev/shm
/// or list robots that are long gone. Only files that no live process uses should match:
/// removing a running process's segment breaks its connections. A file that cannot be removed
/// stays, as it would have without the sweep.
pub fn remove_ipc_files(matches: impl Fn(&str) -> bool) {
    let config = iceoryx2::prelude::Config::default();
    let global = &config.global;
    let dirs = [
        PathBuf::from(SHM_DIR),
        os_path(global.root_path()),
        os_path(&global.node_dir()),
        os_path(&global.service_dir()),
    ];
    for dir in dirs {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            if matches(&entry.file_name().to_string_lossy()) {
                let path = entry.path();
                let _ = std::fs::remove_file(&path).or_else(|_| std::fs::remove_dir_all(&path));
            }
        }
    }
}

fn os_path(path: &iceoryx2::prelude::Path) -> PathBuf {
    PathBuf::from(OsString::from_vec(path.as_bytes().to_vec()))
}

/// How long a driver waits for its first fresh command before it says no daemon answers: a
/// daemon answers each sample within a period once connected, and a second covers connecting
/// on a loaded machine.
pub const ANSWER_WINDOW: core::time::Duration = core::time::Duration::from_secs(1);

/// The one line a driver prints when no daemon answered within [`ANSWER_WINDOW`]: what it
/// tried (robot name, prefix, root: a typo in any of them leaves the driver on zero current,
/// looking healthy) and the command that lists the robots that do run there.
pub fn no_daemon_answered(robot: &str, settings: &IpcSettings) -> String {
    format!(
        "no daemon answered within {} s: no fresh command for robot {robot:?} {}; {}",
        ANSWER_WINDOW.as_secs(),
        under(settings),
        list_shows(settings),
    )
}

/// The one line a live viewer (`balance-foxglove`) prints when no trace batch came within
/// [`ANSWER_WINDOW`] of subscribing: a viewer with a robot name, prefix or root no daemon uses
/// serves an empty view and would otherwise say nothing. `daemon` is what [`list_robots`]
/// found of the robot (`None`: no telemetry service, so no daemon), which tells "no daemon"
/// from "a daemon without a driver" (the daemon traces a cycle per sample, so with no driver
/// there is nothing to show). The viewer keeps serving: the daemon may start later.
pub fn no_trace(robot: &str, settings: &IpcSettings, daemon: Option<DaemonNode>) -> String {
    let why = match daemon {
        None | Some(DaemonNode::Absent) => "no daemon runs for it".to_owned(),
        Some(DaemonNode::Dead { pid }) => format!("its daemon (pid {pid}) died"),
        Some(DaemonNode::Alive { pid }) => format!(
            "its daemon runs (pid {pid}) but traced no cycle: no driver is sending it samples"
        ),
        Some(DaemonNode::Unknown) => {
            "whether its daemon runs is unknown (another user's?)".to_owned()
        }
    };
    format!(
        "no trace within {} s for robot {robot:?} {} ({why}); {}; still serving, the view \
         fills once the trace starts",
        ANSWER_WINDOW.as_secs(),
        under(settings),
        list_shows(settings),
    )
}

/// "under ipc prefix P and root D": where a program looked for the robot.
fn under(settings: &IpcSettings) -> String {
    format!(
        "under ipc prefix {:?} and root {}",
        settings.prefix,
        ipc_root(settings).display(),
    )
}

/// "`balancectl list …` shows the robots that run there", for the same prefix and root.
fn list_shows(settings: &IpcSettings) -> String {
    let mut list = format!("balancectl list --ipc-prefix {}", settings.prefix);
    if let Some(root) = &settings.root_path {
        list.push_str(&format!(
            " --ipc-root {}",
            shell_word(&root.display().to_string())
        ));
    }
    format!("`{list}` shows the robots that run there")
}

/// `balancectl` with the flags that reach `robot`'s daemon under `settings`, then `verb`:
/// `--robot-name` always, `--ipc-prefix` and `--ipc-root` only when they differ from the
/// defaults, so the line is what an operator would type. A root path that the shell would
/// split is single-quoted.
pub fn balancectl_command(robot: &str, settings: &IpcSettings, verb: &str) -> String {
    let mut line = format!("balancectl --robot-name {robot}");
    if settings.prefix != IpcSettings::DEFAULT_PREFIX {
        line.push_str(&format!(" --ipc-prefix {}", settings.prefix));
    }
    if let Some(root) = &settings.root_path {
        line.push_str(&format!(
            " --ipc-root {}",
            shell_word(&root.display().to_string())
        ));
    }
    line.push(' ');
    line.push_str(verb);
    line
}

/// `word` as one shell word: as it is when it holds only characters no shell treats
/// specially, else in single quotes. (Robot names and prefixes are validated to such
/// characters; a root path is any path.)
fn shell_word(word: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "_-./:=@%+,".contains(c);
    if !word.is_empty() && word.chars().all(plain) {
        word.to_owned()
    } else {
        format!("'{}'", word.replace('\'', "'\\''"))
    }
}

/// The one line a driver prints when a daemon answered it (`fresh` fresh commands) but every
/// command carried zero current because the daemon was never balancing: a driver that
/// reports "N fresh" would otherwise look healthy while the motors got nothing. `last` is the
/// newest fresh command, whose mode and fault say why; the line names the robot, that mode and
/// fault, and what to do about it, as the exact `balancectl` command where one exists
/// ([`balancectl_command`]). The usual case is a driver started again against a running
/// daemon: the daemon stopped safely when the first one went silent, and a new driver session
/// never resumes by itself (README, the lifecycle table).
pub fn never_balanced(
    robot: &str,
    settings: &IpcSettings,
    last: &CurrentCommand,
    fresh: u64,
) -> String {
    let fault = match FaultCode::from_code(last.fault) {
        Ok(FaultCode::None) => String::new(),
        Ok(f) => format!(", fault {f:?}"),
        Err(e) => format!(", fault code {}", e.code),
    };
    let mode = match Mode::from_code(last.mode) {
        Ok(m) => format!("{m:?}"),
        Err(e) => format!("code {}", e.code),
    };
    let run = |verb: &str| format!("run `{}`", balancectl_command(robot, settings, verb));
    let shutting_down = last.fault == FaultCode::ShutdownRequested.code();
    let (why, fix) = match Mode::from_code(last.mode) {
        Ok(Mode::Disarmed) => ("it holds zero current until armed", run("arm")),
        Ok(Mode::SafeStop) if shutting_down => {
            ("it is shutting down", "start balanced again".to_owned())
        }
        Ok(Mode::SafeStop) => (
            "a safe stop never resumes for a new driver session, only after arm or reset",
            run("arm"),
        ),
        // arm is refused in a latched fault.
        Ok(Mode::Fault) => ("a fault is latched until reset", run("reset")),
        Ok(Mode::Armed) => (
            "it waits for a sample with |pitch| below limits.arm_angle_deg",
            "check the pitch the driver sends (rad, positive leaning forward)".to_owned(),
        ),
        // Not expected here (these modes drive current); said as it is rather than hidden.
        Ok(Mode::Balancing | Mode::BringUp) => ("it drives current", run("status")),
        Err(_) => ("this build does not know that mode", run("status")),
    };
    format!(
        "the daemon answered but never balanced: {fresh} fresh commands for robot {robot:?}, \
         all with zero current; its mode as last seen: {mode}{fault} ({why}); {fix}"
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

/// Whether `name` is a daemon's node, `balanced-telemetry-<robot>`: what tells a daemon's
/// process from a monitor's, alive or dead.
pub(crate) fn is_daemon_node(name: &str) -> bool {
    name.strip_prefix(&node_name(crate::telemetry::NODE_ROLE, ""))
        .is_some_and(|robot| !robot.is_empty())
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
    use std::path::Path;

    #[test]
    fn removing_ipc_files_takes_the_matching_files_and_folders_only() {
        let prefix = format!("balrm{}_", std::process::id());
        let root = ipc_root(&IpcSettings::default());
        std::fs::create_dir_all(&root).unwrap();
        let segment = Path::new(SHM_DIR).join(format!("{prefix}segment"));
        let folder = root.join(format!("{prefix}folder"));
        let other = Path::new(SHM_DIR).join(format!("other_{prefix}segment"));
        std::fs::write(&segment, b"").unwrap();
        std::fs::create_dir_all(folder.join("inside")).unwrap();
        std::fs::write(&other, b"").unwrap();
        remove_ipc_files(|name| name.starts_with(&prefix));
        assert!(!segment.exists() && !folder.exists());
        assert!(other.exists());
        std::fs::remove_file(&other).unwrap();
    }

    #[test]
    fn only_a_telemetry_node_with_a_robot_is_a_daemon() {
        assert!(is_daemon_node("balanced-telemetry-wheelie-2"));
        assert!(!is_daemon_node("balanced-telemetry-"));
        assert!(!is_daemon_node("balanced-monitor-wheelie-2"));
        assert!(!is_daemon_node("balanced-driver-wheelie-2"));
    }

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
    fn the_balancectl_line_has_the_flags_that_differ_from_the_defaults() {
        let default = IpcSettings::default();
        assert_eq!(
            balancectl_command("sim", &default, "arm"),
            "balancectl --robot-name sim arm"
        );
        let own = IpcSettings {
            root_path: Some("/run/balanced/iceoryx2".into()),
            prefix: "p_".into(),
        };
        assert_eq!(
            balancectl_command("wheelie", &own, "reset"),
            "balancectl --robot-name wheelie --ipc-prefix p_ --ipc-root /run/balanced/iceoryx2 reset"
        );
        let odd = IpcSettings {
            root_path: Some("/tmp/my robot's/iox".into()),
            prefix: IpcSettings::DEFAULT_PREFIX.into(),
        };
        assert_eq!(
            balancectl_command("sim", &odd, "arm"),
            "balancectl --robot-name sim --ipc-root '/tmp/my robot'\\''s/iox' arm"
        );
    }

    #[test]
    fn never_balanced_names_robot_mode_fault_and_the_fix_for_each_mode() {
        let ipc = IpcSettings::with_prefix("t1_");
        let line = |mode: Mode, fault: FaultCode| {
            never_balanced("wheelie", &ipc, &CurrentCommand::zero(mode, fault), 1999)
        };
        let stale = line(Mode::SafeStop, FaultCode::StaleSamples);
        assert!(
            stale.starts_with("the daemon answered but never balanced: 1999 fresh commands for robot \"wheelie\", all with zero current"),
            "{stale}"
        );
        assert!(
            stale.contains("mode as last seen: SafeStop, fault StaleSamples"),
            "{stale}"
        );
        assert!(
            stale.ends_with("run `balancectl --robot-name wheelie --ipc-prefix t1_ arm`"),
            "{stale}"
        );
        let disarmed = line(Mode::Disarmed, FaultCode::None);
        assert!(
            disarmed.contains("mode as last seen: Disarmed ("),
            "{disarmed}"
        );
        assert!(disarmed.ends_with("t1_ arm`"), "{disarmed}");
        // arm is refused in a latched fault: the fix is reset.
        let fall = line(Mode::Fault, FaultCode::Fall);
        assert!(fall.contains("Fault, fault Fall"), "{fall}");
        assert!(fall.ends_with("t1_ reset`"), "{fall}");
        // Nothing to arm while the daemon shuts down, and nothing to type while it is armed.
        let shutdown = line(Mode::SafeStop, FaultCode::ShutdownRequested);
        assert!(shutdown.ends_with("start balanced again"), "{shutdown}");
        let armed = line(Mode::Armed, FaultCode::None);
        assert!(armed.contains("limits.arm_angle_deg"), "{armed}");
        assert!(!armed.contains("balancectl"), "{armed}");
        let mut unknown = CurrentCommand::zero(Mode::Disarmed, FaultCode::None);
        unknown.mode = 77;
        let unknown = never_balanced("wheelie", &ipc, &unknown, 5);
        assert!(unknown.contains("mode as last seen: code 77"), "{unknown}");
        assert!(unknown.ends_with("t1_ status`"), "{unknown}");
    }

    #[test]
    fn no_daemon_and_no_trace_name_robot_prefix_root_and_the_list_command() {
        let ipc = IpcSettings {
            root_path: Some("/run/balanced/iceoryx2".into()),
            prefix: "p_".into(),
        };
        let under = "under ipc prefix \"p_\" and root /run/balanced/iceoryx2";
        let list = "`balancectl list --ipc-prefix p_ --ipc-root /run/balanced/iceoryx2` shows \
                    the robots that run there";
        assert_eq!(
            no_daemon_answered("wheely", &ipc),
            format!("no daemon answered within 1 s: no fresh command for robot \"wheely\" {under}; {list}")
        );
        assert_eq!(
            no_trace("wheely", &ipc, None),
            format!(
                "no trace within 1 s for robot \"wheely\" {under} (no daemon runs for it); \
                 {list}; still serving, the view fills once the trace starts"
            )
        );
        let idle = no_trace("wheely", &ipc, Some(DaemonNode::Alive { pid: 42 }));
        assert!(
            idle.contains("(its daemon runs (pid 42) but traced no cycle: no driver"),
            "{idle}"
        );
        let dead = no_trace("wheely", &ipc, Some(DaemonNode::Dead { pid: 7 }));
        assert!(dead.contains("(its daemon (pid 7) died)"), "{dead}");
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
