//! The tests' Python: one venv, made the same way for every test that needs it, so the README's
//! `cargo test --workspace` works on a fresh clone with nothing prepared but `python3` (with
//! its `venv` module) and access to PyPI.
//!
//! Two kinds of test use it. The observability tests read our MCAP and hlog files with
//! independent readers (PyPI's `mcap` and `hdrhistogram`): a file written by our Rust is only
//! proven readable when someone else's code reads it. The Python driver tests (and the
//! bench's Python-driver row) run this checkout's `balance_client` package over PyPI's
//! `iceoryx2`. The ODrive codec test checks balance-odrive's CAN frames against PyPI's
//! `cantools` reading ODrive's DBC, and the fleet tests read every robot's zenoh keys with
//! PyPI's `eclipse-zenoh` (tests/python/fleet_subscriber.py). Versions are pinned in
//! `tests/python/requirements.txt`.
//!
//! The venv lives in the target directory (`target/py-venv`), made once per machine by
//! whichever test needs it first (`.ci/run` makes it up front only to fail earlier); each
//! process installs this checkout's package into it once, so a test never runs an older copy.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};

static MADE: Mutex<Option<Result<PathBuf, String>>> = Mutex::new(None);
static WITH_CLIENT: OnceLock<Result<PathBuf, String>> = OnceLock::new();

/// Where the venv is: `target/py-venv` of the workspace (or of `CARGO_TARGET_DIR`).
pub fn venv_dir() -> PathBuf {
    crate::profile_dir()
        .parent()
        .map(|target| target.join("py-venv"))
        .unwrap_or_else(|| PathBuf::from("target/py-venv"))
}

/// Whether `python` imports every module of `modules` (a Python import list).
fn imports(python: &Path, modules: &str) -> bool {
    Command::new(python)
        .args(["-c", &format!("import {modules}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// The modules `requirements.txt` brings. Not `odrive_can`: the codec test only reads the DBC
/// it ships, never runs its code (and its script says so if the package is missing).
const REQUIRED_MODULES: &str = "mcap.reader, hdrh.log, iceoryx2, cantools, zenoh";

/// Runs `cmd`; the error names `what` and carries its stderr, which says what is missing
/// (`ensurepip is not available`: the python3-venv package; a connection error: no PyPI).
fn run(cmd: &mut Command, what: &str) -> Result<(), String> {
    let out = cmd.output().map_err(|e| format!("{what}: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{what} failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

fn pip_install(python: &Path) -> Command {
    let mut cmd = Command::new(python);
    cmd.args([
        "-m",
        "pip",
        "install",
        "--quiet",
        "--disable-pip-version-check",
    ]);
    cmd
}

fn make() -> Result<PathBuf, String> {
    let dir = venv_dir();
    let python = dir.join("bin/python");
    if imports(&python, REQUIRED_MODULES) {
        return Ok(python);
    }
    if !python.is_file() {
        run(
            Command::new("python3").args(["-m", "venv"]).arg(&dir),
            &format!("python3 -m venv {}", dir.display()),
        )?;
    }
    run(
        pip_install(&python)
            .arg("-r")
            .arg(script("requirements.txt")),
        "pip install -r tests/python/requirements.txt",
    )?;
    if imports(&python, REQUIRED_MODULES) {
        Ok(python)
    } else {
        Err(format!(
            "{} cannot import {REQUIRED_MODULES} after pip install",
            python.display()
        ))
    }
}

/// The venv's python with the pinned requirements, made on first use; the error says what
/// failed (no python3, no venv module, no PyPI).
pub fn python() -> Result<PathBuf, String> {
    let mut made = MADE.lock().unwrap_or_else(|p| p.into_inner());
    made.get_or_insert_with(make).clone()
}

/// [`python`] with this checkout's `balance_client` installed the way a user installs it
/// (`pip install ./client-lib/python`), once per process.
pub fn python_with_client() -> Result<PathBuf, String> {
    WITH_CLIENT
        .get_or_init(|| {
            let python = python()?;
            run(
                pip_install(&python).arg(crate::workspace().join("client-lib/python")),
                "pip install ./client-lib/python",
            )?;
            if imports(&python, "balance_client") {
                Ok(python)
            } else {
                Err(format!(
                    "{} cannot import balance_client after pip install",
                    python.display()
                ))
            }
        })
        .clone()
}

/// The python of `made` ([`python`] or [`python_with_client`]), or `None` once
/// [`crate::precondition`] has said that this host has no venv with `what` (and skipping is
/// allowed): the one way a test asks for the venv it needs.
pub fn or_skip(made: Result<PathBuf, String>, what: &str) -> Option<PathBuf> {
    let present = crate::precondition(
        made.is_ok(),
        &format!(
            "a python3 venv with {what}: {}",
            made.as_ref().err().map_or("", String::as_str)
        ),
    );
    present.then(|| made.unwrap())
}

/// A script of `tests/python/`.
pub fn script(name: &str) -> PathBuf {
    crate::workspace().join("tests/python").join(name)
}
