//! Who may touch the daemon's iceoryx2 files, checked before the daemon creates any.
//!
//! iceoryx2 0.10 has no per-service users, groups or access control lists: whoever can open
//! a service's files can publish on it. Its files are owner-only (segments in `/dev/shm`
//! `0600`, the root path's `nodes/` and `services/` `0750`), so in practice the daemon and
//! its driver must run as one user, and nobody else may be able to write into the root path:
//! a user who can create or replace entries there can squat the robot's service names,
//! plant service descriptions, or remove the daemon's and so take the motors' command
//! channel. [`check_ipc_root`] refuses a root path where that is possible.
//!
//! The rules follow OpenSSH's `StrictModes` (every directory on the way to a secret must be
//! owned by root or the user and not writable by anyone else):
//! - the root path itself, when it exists, must be a directory owned by the daemon's
//!   effective uid and not writable by group or others;
//! - when it does not exist yet (iceoryx2 creates it, `0750`, at the first node), the
//!   nearest existing ancestor is where it will be created: it and every directory above it
//!   must be owned by root or the daemon's uid and not writable by group or others, unless
//!   sticky (`/tmp`, `1777`: others may add entries but not remove or rename ours);
//! - every symbolic link on the way must be owned by root or the daemon's uid (its owner can
//!   repoint it), and the directories it leads to are checked like the rest.
//!
//! What remains with a sticky parent such as `/tmp`: another local user can create
//! `/tmp/iceoryx2` first. If that happened before the check, the check refuses it (wrong
//! owner); if it happens in the milliseconds between the check and iceoryx2's `mkdir`,
//! nothing here can tell. A root path under a directory only the daemon's user can write
//! (`RuntimeDirectory=balanced` → `/run/balanced`, mode `0700`) leaves no such window; that is
//! what config/systemd/balanced.service sets up.
//!
//! The refusal says what to do, and that depends on who owns the failing path
//! ([`InsecureRootError::remedy`]): a directory of the daemon's own user that is too open is
//! fixed with `chmod go-w`; one that belongs to another user (typically the first user's
//! `/tmp/iceoryx2`, met by a second user's daemon on the same machine) cannot be changed by
//! this user at all, so the advice is a root path of one's own (`--set ipc.root_path=…`, and
//! the same `--ipc-root` for every other program of the robot).

use std::fmt;
use std::io;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// Permission bits that let group or others create, remove or rename entries.
const GROUP_OR_OTHER_WRITE: u32 = 0o022;
/// The sticky bit: in a directory, only an entry's owner may remove or rename it.
const STICKY: u32 = 0o1000;

/// The root path iceoryx2 will use: defined once, beside the robot discovery that needs it too.
pub use balance_client::discovery::ipc_root;

/// This process's effective uid.
pub fn effective_uid() -> u32 {
    // SAFETY: geteuid(2) has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// Checks that only this process's effective user can write where iceoryx2 keeps its files;
/// see the module documentation for the rules. Call it before the first iceoryx2 node is
/// created.
pub fn check_ipc_root(root: &Path) -> Result<(), InsecureRootError> {
    check_ipc_root_as(root, effective_uid())
}

/// [`check_ipc_root`] for a daemon running as `euid` (tests judge paths for another user
/// without being that user).
pub fn check_ipc_root_as(root: &Path, euid: u32) -> Result<(), InsecureRootError> {
    let judge = Judge { root, euid };
    if !root.is_absolute() {
        return Err(judge.error(root, PathRole::Root, RootProblem::NotAbsolute));
    }
    let existing = judge.nearest_existing()?;
    judge.check_symlinks_on(existing)?;
    judge.check_directories_of(existing, existing == root)
}

/// The root path under judgement and the user it must be safe for; every refusal names both.
struct Judge<'a> {
    root: &'a Path,
    euid: u32,
}

impl Judge<'_> {
    fn error(&self, path: &Path, role: PathRole, problem: RootProblem) -> InsecureRootError {
        InsecureRootError {
            root: self.root.to_path_buf(),
            path: path.to_path_buf(),
            role,
            euid: self.euid,
            problem,
        }
    }

    fn cannot_inspect(&self, path: &Path, e: io::Error) -> InsecureRootError {
        self.error(
            path,
            PathRole::Ancestor,
            RootProblem::CannotInspect {
                error: e.to_string(),
            },
        )
    }

    /// The nearest existing path: the root itself, or the directory it would be created in.
    fn nearest_existing(&self) -> Result<&Path, InsecureRootError> {
        let mut existing = self.root;
        loop {
            match std::fs::symlink_metadata(existing) {
                Ok(_) => return Ok(existing),
                // ENOTDIR: a file on the way; walk up to it and report it as not a directory.
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::NotFound | io::ErrorKind::NotADirectory
                    ) =>
                {
                    match existing.parent() {
                        Some(parent) => existing = parent,
                        None => return Err(self.cannot_inspect(existing, e)),
                    }
                }
                Err(e) => return Err(self.cannot_inspect(existing, e)),
            }
        }
    }

    /// Pass 1, the path as written: every symbolic link on it must belong to root or us.
    fn check_symlinks_on(&self, existing: &Path) -> Result<(), InsecureRootError> {
        for path in existing.ancestors() {
            let meta = std::fs::symlink_metadata(path).map_err(|e| self.cannot_inspect(path, e))?;
            if meta.file_type().is_symlink() && !trusted_owner(meta.uid(), self.euid) {
                return Err(self.error(
                    path,
                    PathRole::Symlink,
                    RootProblem::OwnedByAnotherUser {
                        mode: mode_bits(&meta),
                        owner_uid: meta.uid(),
                    },
                ));
            }
        }
        Ok(())
    }

    /// Pass 2, where the links lead: the real directories.
    fn check_directories_of(
        &self,
        existing: &Path,
        root_exists: bool,
    ) -> Result<(), InsecureRootError> {
        let resolved =
            std::fs::canonicalize(existing).map_err(|e| self.cannot_inspect(existing, e))?;
        for (depth, path) in resolved.ancestors().enumerate() {
            let meta = std::fs::metadata(path).map_err(|e| self.cannot_inspect(path, e))?;
            let role = match (depth, root_exists) {
                (0, true) => PathRole::Root,
                (0, false) => PathRole::Parent,
                _ => PathRole::Ancestor,
            };
            self.check_directory(path, role, &meta)?;
        }
        Ok(())
    }

    fn check_directory(
        &self,
        path: &Path,
        role: PathRole,
        meta: &std::fs::Metadata,
    ) -> Result<(), InsecureRootError> {
        let mode = mode_bits(meta);
        let owner_uid = meta.uid();
        if !meta.is_dir() {
            return Err(self.error(path, role, RootProblem::NotADirectory { mode, owner_uid }));
        }
        let owner_ok = match role {
            PathRole::Root => owner_uid == self.euid,
            _ => trusted_owner(owner_uid, self.euid),
        };
        if !owner_ok {
            return Err(self.error(
                path,
                role,
                RootProblem::OwnedByAnotherUser { mode, owner_uid },
            ));
        }
        // The root itself gets no sticky exception: others must not add entries there at all.
        let sticky_ok = role != PathRole::Root && mode & STICKY != 0;
        if mode & GROUP_OR_OTHER_WRITE != 0 && !sticky_ok {
            return Err(self.error(
                path,
                role,
                RootProblem::WritableByOthers { mode, owner_uid },
            ));
        }
        Ok(())
    }
}

fn trusted_owner(uid: u32, euid: u32) -> bool {
    uid == 0 || uid == euid
}

fn mode_bits(meta: &std::fs::Metadata) -> u32 {
    meta.permissions().mode() & 0o7777
}

/// Which part of the way to the root path failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PathRole {
    /// The root path itself (after following symbolic links).
    Root,
    /// The nearest existing directory above a root path that does not exist yet: iceoryx2
    /// will create the root there.
    Parent,
    /// A directory further up.
    Ancestor,
    /// A symbolic link on the path as configured.
    Symlink,
}

/// What is wrong with a path on the way to the root.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RootProblem {
    /// Group or others may write (`mode` is the permission bits, `0o7777` mask).
    WritableByOthers { mode: u32, owner_uid: u32 },
    /// Owned by a user the daemon cannot trust with it.
    OwnedByAnotherUser { mode: u32, owner_uid: u32 },
    /// Not a directory.
    NotADirectory { mode: u32, owner_uid: u32 },
    /// A relative root path depends on the working directory.
    NotAbsolute,
    /// `stat` failed (a directory on the way is not searchable, for instance).
    CannotInspect { error: String },
}

/// What the daemon's user can do about an [`InsecureRootError`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RootRemedy {
    /// The failing path is the daemon's user's own (or the daemon runs as root, who owns
    /// whatever passed the owner check): remove the group and other write bits.
    Chmod,
    /// The failing path belongs to another user, who alone can change it: use a root path of
    /// one's own, such as `suggestion`.
    OwnRoot {
        /// A root path that only the daemon's user can write on a usual system:
        /// `/run/user/<uid>/iceoryx2` (the login session's runtime directory) or, for root,
        /// `/run/balanced/iceoryx2` (the shipped systemd units' `RuntimeDirectory=`).
        suggestion: PathBuf,
    },
}

/// The iceoryx2 root path is writable by, or controlled by, someone other than the daemon's
/// user. Names the root, the failing path, its mode and owner, what is required, and what to
/// do ([`InsecureRootError::remedy`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InsecureRootError {
    /// The root path that was checked.
    pub root: PathBuf,
    /// The path that fails: the root, the directory it would be created in, an ancestor, or
    /// a symbolic link on the way.
    pub path: PathBuf,
    /// Which of those `path` is.
    pub role: PathRole,
    /// The daemon's effective uid.
    pub euid: u32,
    /// What is wrong with it.
    pub problem: RootProblem,
}

impl InsecureRootError {
    /// What the daemon's user can do: `chmod` a path it owns, or choose a root path of its
    /// own when the path belongs to another user (chmod would fail with EPERM). `None` when
    /// the requirement already says it (a relative path, a file in the way, a directory that
    /// cannot be inspected).
    pub fn remedy(&self) -> Option<RootRemedy> {
        let own_root = || RootRemedy::OwnRoot {
            suggestion: if self.euid == 0 {
                PathBuf::from("/run/balanced/iceoryx2")
            } else {
                PathBuf::from(format!("/run/user/{}/iceoryx2", self.euid))
            },
        };
        match &self.problem {
            // The owner check passed, so the owner is this uid or root; only the owner (or
            // root) may chmod.
            RootProblem::WritableByOthers { owner_uid, .. } if *owner_uid == self.euid => {
                Some(RootRemedy::Chmod)
            }
            RootProblem::WritableByOthers { .. } | RootProblem::OwnedByAnotherUser { .. } => {
                Some(own_root())
            }
            RootProblem::NotADirectory { .. }
            | RootProblem::NotAbsolute
            | RootProblem::CannotInspect { .. } => None,
        }
    }
}

impl fmt::Display for InsecureRootError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match self.role {
            PathRole::Root => "the root path".to_string(),
            PathRole::Parent => "the directory it would be created in".to_string(),
            PathRole::Ancestor => "a directory above it".to_string(),
            PathRole::Symlink => "a symbolic link on it".to_string(),
        };
        write!(
            f,
            "insecure iceoryx2 root path {}: {} ({what}) ",
            self.root.display(),
            self.path.display()
        )?;
        let euid = self.euid;
        let required = match self.role {
            PathRole::Root => format!(
                "a directory owned by uid {euid} (this daemon's effective uid) and not \
                 writable by group or others (e.g. mode 0700 or 0750)"
            ),
            PathRole::Symlink => format!(
                "symbolic links on the root path owned by root (uid 0) or uid {euid}, since \
                 their owner can repoint them"
            ),
            PathRole::Parent | PathRole::Ancestor => format!(
                "directories owned by root (uid 0) or uid {euid} and not writable by group or \
                 others unless sticky (like /tmp, mode 1777)"
            ),
        };
        match &self.problem {
            RootProblem::WritableByOthers { mode, owner_uid } => write!(
                f,
                "is writable by group or others: mode {mode:04o}, owner uid {owner_uid}; \
                 required: {required}"
            )?,
            RootProblem::OwnedByAnotherUser { mode, owner_uid } => write!(
                f,
                "is owned by another user: owner uid {owner_uid}, mode {mode:04o}; \
                 required: {required}"
            )?,
            RootProblem::NotADirectory { mode, owner_uid } => write!(
                f,
                "is not a directory: mode {mode:04o}, owner uid {owner_uid}; required: \
                 {required}"
            )?,
            RootProblem::NotAbsolute => write!(f, "is relative; required: an absolute path")?,
            RootProblem::CannotInspect { error } => write!(
                f,
                "cannot be inspected: {error}; required: {required}, searchable by uid {euid}"
            )?,
        }
        match self.remedy() {
            Some(RootRemedy::Chmod) => write!(f, "; fix: `chmod go-w {}`", self.path.display())?,
            Some(RootRemedy::OwnRoot { suggestion }) => {
                let owner = match &self.problem {
                    RootProblem::WritableByOthers { owner_uid, .. }
                    | RootProblem::OwnedByAnotherUser { owner_uid, .. } => {
                        format!("uid {owner_uid}")
                    }
                    _ => "another user".to_owned(),
                };
                write!(
                    f,
                    "; it belongs to {owner}, so uid {euid} cannot chmod it: choose a root \
                     path of your own, a directory only uid {euid} can write, e.g. `--set \
                     {key}={root}`, and give balancectl, balance-plant, balance-foxglove and \
                     the motor driver the same `--ipc-root {root}`",
                    key = crate::config::keys::ROOT_PATH.name,
                    root = suggestion.display()
                )?
            }
            None => {}
        }
        write!(
            f,
            ". iceoryx2 has no access control of its own: anyone who can write there can \
             take over the robot's services, so the daemon and its driver must run as one \
             user who alone can write the root path"
        )
    }
}

impl std::error::Error for InsecureRootError {}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs;
    use std::os::unix::fs::symlink;

    struct TempDir(PathBuf);

    impl TempDir {
        fn new(name: &str) -> TempDir {
            let dir = std::env::temp_dir()
                .join(format!("balanced-security-{}-{name}", std::process::id()));
            let _ = fs::remove_dir_all(&dir);
            fs::create_dir(&dir).unwrap();
            chmod(&dir, 0o700);
            TempDir(dir)
        }

        fn dir(&self, name: &str, mode: u32) -> PathBuf {
            let path = self.0.join(name);
            fs::create_dir(&path).unwrap();
            chmod(&path, mode);
            path
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    fn chmod(path: &Path, mode: u32) {
        fs::set_permissions(path, fs::Permissions::from_mode(mode)).unwrap();
    }

    fn me() -> u32 {
        effective_uid()
    }

    fn is_root() -> bool {
        me() == 0
    }

    #[test]
    fn an_own_root_too_open_is_told_to_chmod() {
        let t = TempDir::new("advice-chmod");
        let root = t.dir("root", 0o777);
        let e = check_ipc_root(&root).unwrap_err();
        assert_eq!(e.remedy(), Some(RootRemedy::Chmod));
        let msg = e.to_string();
        assert!(msg.contains(&root.display().to_string()), "{msg}");
        assert!(msg.contains("mode 0777"), "{msg}");
        assert!(msg.contains(&format!("owner uid {}", me())), "{msg}");
        assert!(
            msg.contains(&format!("; fix: `chmod go-w {}`", root.display())),
            "{msg}"
        );
        assert!(!msg.contains("ipc.root_path"), "{msg}");
    }

    #[test]
    fn another_users_root_is_told_to_choose_a_root_of_ones_own() {
        // The second user's daemon on the first user's /tmp/iceoryx2: judged for a daemon of
        // another uid, our directory is someone else's, and no chmod of its can change that.
        let t = TempDir::new("advice-own-root");
        let root = t.dir("iceoryx2", 0o750);
        let other = me().wrapping_add(4242);
        let e = check_ipc_root_as(&root, other).unwrap_err();
        let suggestion = PathBuf::from(format!("/run/user/{other}/iceoryx2"));
        assert_eq!(
            e.remedy(),
            Some(RootRemedy::OwnRoot {
                suggestion: suggestion.clone()
            })
        );
        let msg = e.to_string();
        assert!(msg.contains(&root.display().to_string()), "{msg}");
        assert!(msg.contains("mode 0750"), "{msg}");
        assert!(msg.contains(&format!("owner uid {}", me())), "{msg}");
        assert!(
            msg.contains(&format!(
                "it belongs to uid {}, so uid {other} cannot chmod it: choose a root path of \
                 your own",
                me()
            )),
            "{msg}"
        );
        let set = format!("ipc.root_path={}", suggestion.display());
        assert!(msg.contains(&format!("`--set {set}`")), "{msg}");
        assert!(
            msg.contains(&format!("the same `--ipc-root {}`", suggestion.display())),
            "{msg}"
        );
        assert!(!msg.contains("fix: `chmod"), "{msg}");
        // The suggested override is one the daemon takes as it is printed.
        let parsed = crate::config::SetOverride::parse(&set).unwrap();
        assert_eq!(parsed.key, crate::config::keys::ROOT_PATH.name);
        assert_eq!(parsed.value.as_str(), Some(suggestion.to_str().unwrap()));
        // The same for a root that would be created in a writable directory of another
        // user (root's, when the tests run as root): chmod is not this uid's to run.
        let open = t.dir("open", 0o777);
        let e = check_ipc_root_as(&open.join("iceoryx2"), other).unwrap_err();
        assert_eq!(e.role, PathRole::Parent);
        assert!(
            matches!(e.remedy(), Some(RootRemedy::OwnRoot { .. })),
            "{e}"
        );
        // A daemon run as root on another user's root gets the shipped units' path.
        let e = InsecureRootError {
            euid: 0,
            ..check_ipc_root_as(&root, other).unwrap_err()
        };
        assert!(
            e.to_string()
                .contains("`--set ipc.root_path=/run/balanced/iceoryx2`"),
            "{e}"
        );
    }

    #[test]
    fn an_owner_only_root_passes() {
        let t = TempDir::new("owner-only");
        for mode in [0o700, 0o750, 0o755, 0o500] {
            let root = t.dir(&format!("root-{mode:o}"), mode);
            assert_eq!(check_ipc_root(&root), Ok(()), "mode {mode:o}");
        }
    }

    #[test]
    fn a_group_or_world_writable_root_is_refused_with_path_mode_owner_and_requirement() {
        let t = TempDir::new("writable");
        for mode in [0o770, 0o757, 0o777, 0o1777, 0o720] {
            let root = t.dir(&format!("root-{mode:o}"), mode);
            let e = check_ipc_root(&root).unwrap_err();
            assert_eq!(e.path, root);
            assert_eq!(e.role, PathRole::Root);
            assert_eq!(
                e.problem,
                RootProblem::WritableByOthers {
                    mode,
                    owner_uid: me()
                }
            );
            let msg = e.to_string();
            assert!(msg.contains(&root.display().to_string()), "{msg}");
            assert!(msg.contains(&format!("mode {mode:04o}")), "{msg}");
            assert!(msg.contains(&format!("owner uid {}", me())), "{msg}");
            assert!(msg.contains("required: a directory owned by uid"), "{msg}");
        }
    }

    #[test]
    fn a_root_owned_by_another_user_is_refused() {
        let t = TempDir::new("other-owner");
        let root = t.dir("root", 0o700);
        let other = me().wrapping_add(4242);
        let e = check_ipc_root_as(&root, other).unwrap_err();
        assert_eq!(
            e.problem,
            RootProblem::OwnedByAnotherUser {
                mode: 0o700,
                owner_uid: me()
            }
        );
        let msg = e.to_string();
        assert!(msg.contains(&format!("owner uid {}", me())), "{msg}");
        assert!(msg.contains(&format!("owned by uid {other}")), "{msg}");
    }

    #[test]
    fn as_root_a_directory_chowned_to_nobody_is_refused() {
        if !is_root() {
            println!("skipped: chown to another uid needs root (euid {})", me());
            return;
        }
        let t = TempDir::new("chown");
        let root = t.dir("root", 0o700);
        std::os::unix::fs::chown(&root, Some(65534), Some(65534)).unwrap();
        let e = check_ipc_root(&root).unwrap_err();
        assert_eq!(
            e.problem,
            RootProblem::OwnedByAnotherUser {
                mode: 0o700,
                owner_uid: 65534
            }
        );
        // An ancestor owned by another user could rename the root away and put its own in
        // its place.
        let parent = t.dir("parent", 0o755);
        let inner = parent.join("root");
        fs::create_dir(&inner).unwrap();
        std::os::unix::fs::chown(&parent, Some(65534), Some(65534)).unwrap();
        let e = check_ipc_root(&inner).unwrap_err();
        assert_eq!(e.path, parent);
        assert_eq!(e.role, PathRole::Ancestor);
        assert!(matches!(
            e.problem,
            RootProblem::OwnedByAnotherUser {
                owner_uid: 65534,
                ..
            }
        ));
    }

    #[test]
    fn a_missing_root_under_a_safe_parent_passes() {
        let t = TempDir::new("missing-ok");
        let parent = t.dir("run", 0o700);
        assert_eq!(check_ipc_root(&parent.join("iceoryx2")), Ok(()));
        assert_eq!(check_ipc_root(&parent.join("a/b/iceoryx2")), Ok(()));
        // A sticky, world-writable parent (like /tmp) is allowed: others cannot remove or
        // rename what the daemon creates there.
        let sticky = t.dir("tmp", 0o1777);
        assert_eq!(check_ipc_root(&sticky.join("iceoryx2")), Ok(()));
    }

    #[test]
    fn a_missing_root_under_a_writable_parent_is_refused_naming_the_parent() {
        let t = TempDir::new("missing-bad");
        let parent = t.dir("shared", 0o777);
        let root = parent.join("deep/iceoryx2");
        let e = check_ipc_root(&root).unwrap_err();
        assert_eq!(e.root, root);
        assert_eq!(e.path, parent);
        assert_eq!(e.role, PathRole::Parent);
        assert_eq!(
            e.problem,
            RootProblem::WritableByOthers {
                mode: 0o777,
                owner_uid: me()
            }
        );
        let msg = e.to_string();
        assert!(
            msg.contains("the directory it would be created in"),
            "{msg}"
        );
        assert!(msg.contains("mode 0777"), "{msg}");
    }

    #[test]
    fn a_writable_ancestor_is_refused() {
        let t = TempDir::new("ancestor");
        let open = t.dir("open", 0o775);
        let root = open.join("iceoryx2");
        fs::create_dir(&root).unwrap();
        chmod(&root, 0o700);
        let e = check_ipc_root(&root).unwrap_err();
        assert_eq!(
            (e.path.as_path(), e.role),
            (open.as_path(), PathRole::Ancestor)
        );
    }

    #[test]
    fn tmp_itself_is_never_a_root() {
        // /tmp is 1777: fine to create a root in, never a root of its own.
        let e = check_ipc_root(Path::new("/tmp")).unwrap_err();
        assert_eq!(e.role, PathRole::Root);
        assert!(
            matches!(
                e.problem,
                RootProblem::WritableByOthers { .. } | RootProblem::OwnedByAnotherUser { .. }
            ),
            "{e}"
        );
    }

    #[test]
    fn a_file_is_not_a_root_nor_a_place_to_create_one() {
        let t = TempDir::new("file");
        let file = t.0.join("file");
        fs::write(&file, b"x").unwrap();
        chmod(&file, 0o600);
        let e = check_ipc_root(&file).unwrap_err();
        assert_eq!(e.role, PathRole::Root);
        assert!(
            matches!(e.problem, RootProblem::NotADirectory { .. }),
            "{e}"
        );
        let e = check_ipc_root(&file.join("iceoryx2")).unwrap_err();
        assert_eq!(
            (e.path.as_path(), e.role),
            (file.as_path(), PathRole::Parent)
        );
        assert!(e.to_string().contains("is not a directory"), "{e}");
    }

    #[test]
    fn symlinks_are_followed_and_their_targets_checked() {
        let t = TempDir::new("symlink");
        let good = t.dir("good", 0o700);
        let bad = t.dir("bad", 0o777);
        let to_good = t.0.join("to-good");
        let to_bad = t.0.join("to-bad");
        symlink(&good, &to_good).unwrap();
        symlink(&bad, &to_bad).unwrap();
        assert_eq!(check_ipc_root(&to_good), Ok(()));
        let e = check_ipc_root(&to_bad).unwrap_err();
        assert_eq!(e.path, fs::canonicalize(&bad).unwrap());
        assert!(matches!(e.problem, RootProblem::WritableByOthers { .. }));
    }

    #[test]
    fn a_symlink_owned_by_another_user_is_refused() {
        let t = TempDir::new("symlink-owner");
        let good = t.dir("good", 0o700);
        let link = t.0.join("link");
        symlink(&good, &link).unwrap();
        let e = if is_root() {
            // Root's own links are trusted, so give this one to nobody.
            std::os::unix::fs::lchown(&link, Some(65534), Some(65534)).unwrap();
            check_ipc_root(&link).unwrap_err()
        } else {
            // Judged for a daemon of another uid, the link (ours) is someone else's.
            check_ipc_root_as(&link, me().wrapping_add(4242)).unwrap_err()
        };
        assert_eq!(
            (e.path.as_path(), e.role),
            (link.as_path(), PathRole::Symlink)
        );
        assert!(e.to_string().contains("repoint"), "{e}");
    }

    #[test]
    fn a_relative_root_is_refused() {
        let e = check_ipc_root(Path::new("run/iceoryx2")).unwrap_err();
        assert_eq!(e.problem, RootProblem::NotAbsolute);
        assert!(e.to_string().contains("absolute"), "{e}");
    }

    #[test]
    fn the_default_root_is_iceoryx2s() {
        use balance_client::IpcSettings;
        assert_eq!(
            ipc_root(&IpcSettings::default()),
            PathBuf::from("/tmp/iceoryx2/")
        );
        let custom = IpcSettings {
            root_path: Some("/run/balanced/iceoryx2".into()),
            prefix: "x_".into(),
        };
        assert_eq!(ipc_root(&custom), PathBuf::from("/run/balanced/iceoryx2"));
    }
}
