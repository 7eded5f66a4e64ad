//! A Python with the independent readers the observability tests use (the `mcap` and
//! `hdrhistogram` packages from PyPI, pinned in `tests/python/requirements.txt`): a file written by our Rust is only proven readable when
//! someone else's code reads it.
//!
//! The venv lives in the target directory, made once per machine (`.ci/run` makes it before
//! the tests; a test makes it itself if it is missing), so a clean checkout needs nothing but
//! `python3` and access to PyPI.

use std::path::PathBuf;
use std::process::Command;
use std::sync::Mutex;

static MADE: Mutex<Option<Result<PathBuf, String>>> = Mutex::new(None);

/// Where the venv is: `target/py-venv` of the workspace (or of `CARGO_TARGET_DIR`).
pub fn venv_dir() -> PathBuf {
    crate::profile_dir()
        .parent()
        .map(|target| target.join("py-venv"))
        .unwrap_or_else(|| PathBuf::from("target/py-venv"))
}

fn has_packages(python: &PathBuf) -> bool {
    Command::new(python)
        .args(["-c", "import mcap.reader, hdrh.log"])
        .output()
        .is_ok_and(|o| o.status.success())
}

fn make() -> Result<PathBuf, String> {
    let dir = venv_dir();
    let python = dir.join("bin/python");
    if has_packages(&python) {
        return Ok(python);
    }
    let run = |cmd: &mut Command, what: &str| -> Result<(), String> {
        let out = cmd.output().map_err(|e| format!("{what}: {e}"))?;
        if out.status.success() {
            Ok(())
        } else {
            Err(format!(
                "{what} failed: {}",
                String::from_utf8_lossy(&out.stderr)
            ))
        }
    };
    run(
        Command::new("python3").args(["-m", "venv"]).arg(&dir),
        "python3 -m venv",
    )?;
    run(
        Command::new(&python)
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
                "-r",
            ])
            .arg(script("requirements.txt")),
        "pip install",
    )?;
    if has_packages(&python) {
        Ok(python)
    } else {
        Err(format!(
            "{} has no mcap or hdrh after pip install",
            python.display()
        ))
    }
}

/// The venv's python, made on first use; the error says what failed (no python3, no PyPI).
pub fn python() -> Result<PathBuf, String> {
    let mut made = MADE.lock().unwrap_or_else(|p| p.into_inner());
    made.get_or_insert_with(make).clone()
}

/// A script of `tests/python/`.
pub fn script(name: &str) -> PathBuf {
    crate::workspace().join("tests/python").join(name)
}
