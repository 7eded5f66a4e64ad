//! Everything the daemon checks before it starts, in one function that both start and
//! `--check-config` run, so that `--check-config` saying "ok" means the daemon will start.
//!
//! [`preflight`] loads the robot model and the gains, builds the controller, hashes the
//! configuration, checks the reference against the setpoint envelope, checks that `rt.cpu` is
//! a CPU this process may run on, checks the iceoryx2 root path ([`crate::security`]), and
//! creates (truncates) the `--record`, `--hlog` and `--report-json` files to prove they can be written. It
//! creates no thread, no iceoryx2 node and no port; what it returns is what start needs next.
//! Every error is one line that names what is wrong and where it came from.

use std::fmt;
use std::io;
use std::path::{Path, PathBuf};

use balance_client::rt::{allowed_cpus, format_cpu_list};
use balance_client::IpcSettings;
use balance_control::config::{load_gains, load_robot};
use balance_control::reference::ReferencePlan;
use balance_control::{AnyController, RobotParams};

use crate::config::{ConfigError, ConfigProblem, DaemonConfig};
use crate::security::{check_ipc_root, ipc_root, InsecureRootError};

/// The output files of a run, checked before it starts.
#[derive(Debug, Clone, Copy, Default)]
pub struct OutputFiles<'a> {
    /// `--record FILE`.
    pub record: Option<&'a Path>,
    /// `--hlog FILE`.
    pub hlog: Option<&'a Path>,
    /// `--report-json FILE`.
    pub report_json: Option<&'a Path>,
}

/// What the checks built, for start to use.
pub struct Preflight {
    /// The controller of `controller`, built from the gains file for the robot model.
    pub controller: AnyController,
    /// [`DaemonConfig::config_hash`].
    pub config_hash: u64,
    /// The gains loader's warnings (an unstable surface let through), to print loudly.
    pub warnings: Vec<String>,
    /// The iceoryx2 settings of `[ipc]`, whose root path passed the check.
    pub ipc: IpcSettings,
    /// The reference of `[reference]`, inside the setpoint envelope.
    pub plan: ReferencePlan,
    /// The robot model the controller was built for (bring-up judges the wheels with it).
    pub robot: RobotParams,
}

/// Why the daemon cannot start.
#[derive(Debug)]
pub enum PreflightError {
    /// The daemon config itself (a key, including `rt.cpu`), or a file it names could not be
    /// hashed.
    Config(ConfigError),
    /// The robot model or the gains file.
    Files(balance_control::config::ConfigError),
    /// The gains load but the controller cannot be built from them.
    Controller {
        /// The gains file.
        gains: PathBuf,
        /// The builder's reason.
        reason: String,
    },
    /// `[reference]` leaves the envelope of `[limits]`.
    Reference {
        /// Where the reference came from (the file, or a `--set`).
        origin: String,
        /// The offending quantity.
        what: &'static str,
    },
    /// Someone else could write the iceoryx2 root path.
    InsecureRoot(InsecureRootError),
    /// `--record`, `--hlog` or `--report-json` cannot be created.
    Output {
        /// `--record`, `--hlog` or `--report-json`.
        flag: &'static str,
        /// The path as given.
        path: PathBuf,
        /// The OS error.
        error: io::Error,
    },
}

impl fmt::Display for PreflightError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PreflightError::Config(e) => write!(f, "{e}"),
            PreflightError::Files(e) => write!(f, "{e}"),
            PreflightError::Controller { gains, reason } => {
                write!(f, "{}: {reason}", gains.display())
            }
            PreflightError::Reference { origin, what } => write!(
                f,
                "{origin}: [reference] leaves the setpoint envelope of [limits] ({what}); widen \
                 the limits or change the reference"
            ),
            PreflightError::InsecureRoot(e) => write!(f, "{e}"),
            PreflightError::Output { flag, path, error } => {
                write!(f, "{flag} {}: cannot create: {error}", path.display())
            }
        }
    }
}

impl std::error::Error for PreflightError {}

/// Runs every check start depends on; see the module documentation.
pub fn preflight(
    config: &DaemonConfig,
    outputs: OutputFiles<'_>,
) -> Result<Preflight, PreflightError> {
    let robot = load_robot(&config.robot_model).map_err(PreflightError::Files)?;
    let loaded = load_gains(&config.gains, &robot).map_err(PreflightError::Files)?;
    let controller =
        AnyController::build(config.controller, robot, &loaded.gains).map_err(|err| {
            PreflightError::Controller {
                gains: config.gains.clone(),
                reason: err.to_string(),
            }
        })?;
    let config_hash = config.config_hash().map_err(PreflightError::Config)?;
    let plan = reference_inside_envelope(config)?;
    check_rt_cpu(config)?;

    let ipc = IpcSettings {
        root_path: config.ipc.root_path.clone(),
        prefix: config.ipc.prefix.clone(),
    };
    // iceoryx2 has no access control of its own: refuse a root path someone else could
    // write, before any node is created in it.
    check_ipc_root(&ipc_root(&ipc)).map_err(PreflightError::InsecureRoot)?;

    // Last, so that a run refused for another reason leaves an earlier record untouched.
    create_outputs(outputs)?;

    Ok(Preflight {
        controller,
        config_hash,
        warnings: loaded.warnings,
        ipc,
        plan,
        robot,
    })
}

fn reference_inside_envelope(config: &DaemonConfig) -> Result<ReferencePlan, PreflightError> {
    let plan = ReferencePlan {
        x: config.reference.x,
        theta_d: config.reference.theta_d_rad,
        psi: config.reference.psi,
    };
    let Some(what) = config.limits.envelope.violation(&plan) else {
        return Ok(plan);
    };
    // The last --set that moved the reference or the envelope, or else the file.
    let origin = config
        .sets()
        .iter()
        .rev()
        .find(|set| set.key.starts_with("reference") || set.key.starts_with("limits"))
        .map_or_else(|| config.path.display().to_string(), |set| set.origin());
    Err(PreflightError::Reference {
        origin,
        what: what.describe(),
    })
}

/// `rt.cpu` must be a CPU this process may run on; checked here so that `--check-config`
/// refuses what pinning at start would.
fn check_rt_cpu(config: &DaemonConfig) -> Result<(), PreflightError> {
    let Some(cpu) = config.rt.cpu else {
        return Ok(());
    };
    let allowed = allowed_cpus().ok_or_else(|| {
        PreflightError::Config(config.key_error(
            "rt.cpu",
            Some(cpu.to_string()),
            ConfigProblem::OutOfRange,
            "a CPU this process may run on (sched_getaffinity failed)".to_string(),
        ))
    })?;
    if !allowed.contains(&cpu) {
        return Err(PreflightError::Config(config.key_error(
            "rt.cpu",
            Some(cpu.to_string()),
            ConfigProblem::OutOfRange,
            format!(
                "a CPU this process may run on: {}",
                format_cpu_list(&allowed)
            ),
        )));
    }
    Ok(())
}

/// Creates (truncates) each output file given, to prove it can be written.
fn create_outputs(outputs: OutputFiles<'_>) -> Result<(), PreflightError> {
    for (flag, path) in [
        ("--record", outputs.record),
        ("--hlog", outputs.hlog),
        ("--report-json", outputs.report_json),
    ] {
        if let Some(path) = path {
            std::fs::File::create(path).map_err(|error| PreflightError::Output {
                flag,
                path: path.to_path_buf(),
                error,
            })?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SetOverride;

    fn shipped(sets: &[&str]) -> DaemonConfig {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/balanced.toml");
        let sets: Vec<SetOverride> = sets
            .iter()
            .map(|s| SetOverride::parse(s).unwrap())
            .collect();
        DaemonConfig::load_with(&path, &sets).unwrap_or_else(|e| panic!("{e}"))
    }

    fn scratch(test: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("balanced-preflight-{}-{test}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn error(config: &DaemonConfig, outputs: OutputFiles<'_>) -> String {
        match preflight(config, outputs) {
            Ok(_) => panic!("preflight passed"),
            Err(e) => e.to_string(),
        }
    }

    /// An owner-only iceoryx2 root, so that the shipped config's default `/tmp/iceoryx2`
    /// (whoever made it on this machine) does not decide these tests.
    fn private_root(dir: &Path) -> String {
        use std::os::unix::fs::PermissionsExt;
        let root = dir.join("iceoryx2");
        std::fs::create_dir_all(&root).unwrap();
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o700)).unwrap();
        format!("ipc.root_path={}", root.display())
    }

    #[test]
    fn the_shipped_config_passes_and_its_outputs_are_created() {
        let dir = scratch("ok");
        let root = private_root(&dir);
        let record = dir.join("cycles.csv");
        std::fs::write(&record, "an old record").unwrap();
        let hlog = dir.join("latency.hlog");
        let ready = preflight(
            &shipped(&[&root]),
            OutputFiles {
                record: Some(&record),
                hlog: Some(&hlog),
                report_json: None,
            },
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(ready.ipc.prefix, "iox2_");
        assert_eq!(std::fs::metadata(&record).unwrap().len(), 0, "truncated");
        assert!(hlog.exists());
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn a_cpu_this_process_may_not_run_on_is_an_error_naming_the_allowed_ones() {
        let dir = scratch("cpu");
        let root = private_root(&dir);
        let allowed = allowed_cpus().unwrap();
        assert!(!allowed.is_empty());
        let outside = allowed.last().unwrap() + 1;
        let config = shipped(&[&root, &format!("rt.cpu={outside}")]);
        let err = error(&config, OutputFiles::default());
        assert!(
            err.starts_with(&format!(
                "--set rt.cpu={outside}: rt.cpu = {outside} is out of range"
            )),
            "{err}"
        );
        assert!(
            err.contains(&format!(
                "a CPU this process may run on: {}",
                format_cpu_list(&allowed)
            )),
            "{err}"
        );
        let inside = shipped(&[&root, &format!("rt.cpu={}", allowed[0])]);
        assert!(preflight(&inside, OutputFiles::default()).is_ok());
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn an_insecure_ipc_root_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = scratch("root");
        let root = dir.join("open");
        std::fs::create_dir_all(&root).unwrap();
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o777)).unwrap();
        let config = shipped(&[&format!("ipc.root_path={}", root.display())]);
        let err = error(&config, OutputFiles::default());
        assert!(err.contains("insecure iceoryx2 root path"), "{err}");
        assert!(err.contains("mode 0777"), "{err}");
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn a_reference_outside_the_envelope_is_refused() {
        let dir = scratch("envelope");
        let root = private_root(&dir);
        let config = shipped(&[&root, "limits.x_max_m=0.5"]);
        let err = error(&config, OutputFiles::default());
        assert!(
            err.starts_with(
                "--set limits.x_max_m=0.5: [reference] leaves the setpoint envelope of [limits]"
            ),
            "{err}"
        );
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn a_controller_that_cannot_be_built_is_refused() {
        let dir = scratch("gains");
        let root = private_root(&dir);
        let gains = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/gains/paper.toml");
        let text = std::fs::read_to_string(gains).unwrap().replace(
            "allow_unstable_surface = true",
            "allow_unstable_surface = false",
        );
        let file = dir.join("unstable.toml");
        std::fs::write(&file, text).unwrap();
        let config = shipped(&[&root, &format!("gains=\"{}\"", file.display())]);
        let err = error(&config, OutputFiles::default());
        assert!(err.contains("unstable.toml"), "{err}");
        assert!(!err.contains('\n'), "{err}");
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn unwritable_outputs_name_the_flag_the_path_and_the_os_error() {
        let dir = scratch("outputs");
        let root = private_root(&dir);
        let config = shipped(&[&root]);
        let missing = dir.join("no/such/dir/cycles.csv");
        let err = error(
            &config,
            OutputFiles {
                record: Some(&missing),
                hlog: None,
                report_json: None,
            },
        );
        assert_eq!(
            err,
            format!(
                "--record {}: cannot create: No such file or directory (os error 2)",
                missing.display()
            )
        );
        let err = error(
            &config,
            OutputFiles {
                record: None,
                hlog: Some(&dir),
                report_json: None,
            },
        );
        assert!(
            err.starts_with(&format!("--hlog {}: cannot create: ", dir.display())),
            "{err}"
        );
        assert!(err.contains("Is a directory"), "{err}");
        let _ = std::fs::remove_dir_all(dir);
    }
}
