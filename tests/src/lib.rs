//! Helpers for the cross-process tests: where the binaries are, a private iceoryx2 namespace
//! per test, and a daemon config written for it. Every test runs real processes over real
//! iceoryx2; the namespace (prefix + robot name) keeps parallel tests from seeing each other.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Once;
use std::time::{Duration, Instant};

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A shipped config file.
pub fn config_file(relative: &str) -> PathBuf {
    workspace().join("config").join(relative)
}

static BUILD: Once = Once::new();

/// The path of a workspace binary, built once if `cargo test` did not build it already
/// (it does for `cargo test --workspace`; not for `cargo test -p balance-tests`).
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary knows its path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("test binaries live in target/<profile>/deps")
        .to_path_buf();
    let path = dir.join(name);
    BUILD.call_once(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let release = dir.file_name().is_some_and(|n| n == "release");
        let mut build = Command::new(cargo);
        build.current_dir(workspace()).args([
            "build",
            "-p",
            "balanced",
            "-p",
            "balance-plant",
            "--bins",
        ]);
        if release {
            build.arg("--release");
        }
        let status = build.status().expect("cargo runs");
        assert!(status.success(), "building the binaries failed");
    });
    assert!(path.exists(), "{} was not built", path.display());
    path
}

/// A private namespace: a temp directory, an iceoryx2 prefix and a robot name of its own.
pub struct Namespace {
    pub dir: PathBuf,
    pub prefix: String,
    pub robot: String,
}

static COUNTER: AtomicU32 = AtomicU32::new(0);

impl Namespace {
    pub fn new(test: &str) -> Namespace {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let dir = std::env::temp_dir().join(format!("balanced-test-{pid}-{n}-{test}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        Namespace {
            dir,
            prefix: format!("t{pid}x{n}_"),
            robot: format!("{test}-{n}").replace('_', "-"),
        }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// The iceoryx2 settings a test-side port needs.
    pub fn ipc(&self) -> balance_client::IpcSettings {
        balance_client::IpcSettings::with_prefix(self.prefix.clone())
    }

    /// Write a daemon config for this namespace: the shipped one with this robot name and
    /// prefix, absolute model paths, and the given controller and loop table lines.
    pub fn daemon_config(&self, controller: &str, loop_lines: &str) -> PathBuf {
        let text = format!(
            r#"robot_name = "{robot}"
robot_model = "{model}"
controller = "{controller}"
gains = "{gains}"
auto_arm = true

[loop]
rate_hz = 1000
{loop_lines}

[rt]
priority = 10
lock_memory = false

[reference]
theta_d_rad = 0.0
[reference.x]
kind = "step"
initial = 0.0
final = 1.0
at_s = 0.0
[reference.psi]
kind = "sine"
offset = 0.0
amplitude = 0.1
frequency_hz = 1.0
phase_rad = 0.0

[ipc]
prefix = "{prefix}"
"#,
            robot = self.robot,
            model = config_file("robot.toml").display(),
            gains = config_file("gains/default.toml").display(),
            prefix = self.prefix,
        );
        let path = self.path("balanced.toml");
        std::fs::write(&path, text).expect("write config");
        path
    }

    /// Start the daemon with `config` and extra flags; its stdout and stderr go to files.
    pub fn spawn_daemon(&self, config: &Path, extra: &[&str]) -> Child {
        Command::new(binary("balanced"))
            .arg("--config")
            .arg(config)
            .args(extra)
            .stdout(std::fs::File::create(self.path("daemon.out")).unwrap())
            .stderr(std::fs::File::create(self.path("daemon.err")).unwrap())
            .stdin(Stdio::null())
            .spawn()
            .expect("balanced starts")
    }

    /// The plant process with this namespace's robot and prefix.
    pub fn plant(&self, scenario: &str, mode: &str, out: &Path) -> Command {
        let mut cmd = Command::new(binary("balance-plant"));
        cmd.current_dir(workspace())
            .arg("--scenario")
            .arg(config_file(&format!("scenarios/{scenario}")))
            .args([
                "--mode",
                mode,
                "--robot-name",
                &self.robot,
                "--ipc-prefix",
                &self.prefix,
            ])
            .arg("--out")
            .arg(out);
        cmd
    }

    pub fn read(&self, name: &str) -> String {
        std::fs::read_to_string(self.path(name)).unwrap_or_default()
    }
}

impl Drop for Namespace {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// Send SIGTERM and wait (bounded) for the exit code.
pub fn terminate(child: &mut Child, within: Duration) -> Option<i32> {
    // SAFETY: kill(2) on the pid of a child we own; at worst it fails with ESRCH.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
    let deadline = Instant::now() + within;
    while Instant::now() < deadline {
        if let Ok(Some(status)) = child.try_wait() {
            return status.code();
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
    None
}

/// A CSV as a header and rows of strings.
pub fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap_or_default()
        .split(',')
        .map(String::from)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header, rows)
}
