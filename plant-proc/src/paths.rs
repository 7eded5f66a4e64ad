//! Where the default config files are: the binaries take `config/...` paths that work from the
//! repository root, and from anywhere else in a development build.

use std::path::{Path, PathBuf};

/// An explicit path as given; a default path relative to the current directory, or else
/// relative to the workspace this binary was built from, so that a dev build works from any
/// directory.
pub fn resolve_config_path(explicit: Option<PathBuf>, default: &str) -> PathBuf {
    if let Some(path) = explicit {
        return path;
    }
    let here = PathBuf::from(default);
    if here.exists() {
        return here;
    }
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(default);
    if workspace.exists() {
        workspace
    } else {
        here
    }
}
