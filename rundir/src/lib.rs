//! The per-user runtime directory of the OPRoS platform: the one place where every part keeps
//! what it must not share with other users, and the checks that keep it private.
//!
//! # Where it is
//!
//! [`runtime_dir`] is, in this order:
//!
//! 1. `$XDG_RUNTIME_DIR/opros` when the session has a runtime directory (a login session of
//!    systemd: `/run/user/<uid>`, owned by the user, mode 0700, removed at logout);
//! 2. `/run/opros/<uid>` for root (creating `/run/opros` mode 0755 if needed), or for another
//!    user when an administrator created it for them;
//! 3. `/tmp/opros-<uid>` (`$TMPDIR` if set) otherwise.
//!
//! Whichever it is, it is created with mode 0700 and **checked before every use**: it must be a
//! directory, not a symbolic link, owned by the effective user, with no access for group or
//! others. Anything else is refused with the reason ([`RuntimeDirError`]) — in particular a
//! `/tmp/opros-<uid>` that another user created first (squatting) or a symbolic link planted
//! there. The same check applies to every subdirectory below.
//!
//! # Its layout (the one description; everything else links here)
//!
//! ```text
//! <runtime dir>/                          0700  (checked: owner, mode, not a link)
//!   locks/                                0700  device locks (cris::lock)
//!     tty-dev-ttyUSB0.lock                0600  a serial tty, by canonical path
//!     can-can0.lock                       0600  a SocketCAN interface
//!   iox2/                                 0700  iceoryx2's root path (global.root-path) for
//!                                               every namespace of the user: node and service
//!                                               files and event sockets, each named with its
//!                                               namespace's prefix `opros_<namespace>_`
//!                                               (iceoryx2 makes them 0600/0400, and its
//!                                               `nodes/`, `services/` 0750). One short
//!                                               directory, not one per namespace: the event
//!                                               sockets' paths must fit in 107 bytes
//!   runs/                                 0700
//!     <namespace>/                        0700  one run of `opros run` (the engine's rundir)
//!       owner                             0600  supervisor pid and start time
//!       plan.json                         0600  the deployment plan the engines read
//!       control.sock                            the supervisor's control socket (the
//!                                               directory's mode keeps other users out; the
//!                                               peer's uid is checked on accept as well)
//!       report-<node>.json                0600  each engine's report
//! ```
//!
//! Outside it, in `/dev/shm` (a platform constant of iceoryx2, not configurable): the
//! namespace's segments, named `opros_<namespace>_…`, mode 0600 — except iceoryx2's global
//! management segment `opros_<namespace>_…global_mgmt`, which iceoryx2 0.10 always creates
//! 0666 (see `SECURITY.md`: it holds a 32-bit node counter and nothing else).
//!
//! Files are written with [`write_private`]: mode 0600, never through a symbolic link.
//!
//! Written by hand: the checks are a handful of `stat` fields, and they must name what is
//! wrong; no crate does exactly this.

use std::fs::OpenOptions;
use std::io::{self, Write};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

pub mod access;

/// The subdirectory of the device locks.
pub const LOCKS: &str = "locks";
/// The subdirectory that is iceoryx2's root path.
pub const ICEORYX2: &str = "iox2";
/// The subdirectory holding one directory per run.
pub const RUNS: &str = "runs";

/// Why the runtime directory (or a directory in it) cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("runtime directory {path}: {reason}")]
pub struct RuntimeDirError {
    /// The directory.
    pub path: PathBuf,
    /// What is wrong with it.
    pub reason: String,
}

impl From<RuntimeDirError> for io::Error {
    fn from(e: RuntimeDirError) -> io::Error {
        io::Error::new(io::ErrorKind::PermissionDenied, e)
    }
}

/// The effective user id of this process.
pub fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// Checks that `dir` is private: a directory, not a symbolic link, owned by the effective user,
/// no access for group or others. Does not create it.
pub fn check_private(dir: &Path) -> Result<(), RuntimeDirError> {
    let err = |reason: String| RuntimeDirError {
        path: dir.to_owned(),
        reason,
    };
    let m = std::fs::symlink_metadata(dir).map_err(|e| err(format!("cannot stat it: {e}")))?;
    if m.file_type().is_symlink() {
        return Err(err(
            "is a symbolic link (refused: it could point anywhere)".into()
        ));
    }
    if !m.is_dir() {
        return Err(err("is not a directory".into()));
    }
    if m.uid() != euid() {
        return Err(err(format!(
            "is owned by uid {}, not by this user (uid {}): refused (another user may have \
             created it first; remove it or set XDG_RUNTIME_DIR)",
            m.uid(),
            euid()
        )));
    }
    let mode = m.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        return Err(err(format!(
            "has mode {mode:04o}: group or others have access (it must be 0700): refused"
        )));
    }
    Ok(())
}

/// Creates `dir` (mode 0700, whatever the umask) if it is missing, then [`check_private`]s it.
pub fn private_dir(dir: &Path) -> Result<(), RuntimeDirError> {
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
        Err(e) => {
            return Err(RuntimeDirError {
                path: dir.to_owned(),
                reason: format!("cannot create it: {e}"),
            });
        }
    }
    check_private(dir)
}

/// The per-user runtime directory (see the [crate documentation](crate)), created if missing
/// and checked before use. Cold path.
pub fn runtime_dir() -> Result<PathBuf, RuntimeDirError> {
    if let Some(x) = std::env::var_os("XDG_RUNTIME_DIR") {
        let x = PathBuf::from(x);
        if x.is_absolute() && x.is_dir() {
            let d = x.join("opros");
            private_dir(&d)?;
            return Ok(d);
        }
    }
    let uid = euid();
    let run = Path::new("/run/opros");
    let mine = run.join(uid.to_string());
    if mine.is_dir() || (uid == 0 && Path::new("/run").is_dir()) {
        if uid == 0 && !run.is_dir() {
            // /run/opros itself holds one private directory per user; a failure shows below.
            let _ = std::fs::DirBuilder::new().mode(0o755).create(run);
        }
        if private_dir(&mine).is_ok() {
            return Ok(mine);
        }
    }
    let tmp = std::env::temp_dir().join(format!("opros-{uid}"));
    private_dir(&tmp)?;
    Ok(tmp)
}

/// `<runtime dir>/<name>`, created private if missing and checked.
pub fn subdir(name: &str) -> Result<PathBuf, RuntimeDirError> {
    let d = runtime_dir()?.join(name);
    private_dir(&d)?;
    Ok(d)
}

/// `<runtime dir>/<area>/<name>`, created private if missing and checked (`area` is
/// [`RUNS`]).
pub fn area_dir(area: &str, name: &str) -> Result<PathBuf, RuntimeDirError> {
    let bad = name.is_empty() || name == "." || name == ".." || name.contains('/');
    let a = subdir(area)?;
    if bad {
        return Err(RuntimeDirError {
            path: a,
            reason: format!("{name:?} is not a plain file name"),
        });
    }
    let d = a.join(name);
    private_dir(&d)?;
    Ok(d)
}

/// The directory of the lock files, `<runtime dir>/locks`.
pub fn lock_dir() -> Result<PathBuf, RuntimeDirError> {
    subdir(LOCKS)
}

/// iceoryx2's root path: `<runtime dir>/iox2`, created.
pub fn iceoryx2_root() -> Result<PathBuf, RuntimeDirError> {
    subdir(ICEORYX2)
}

/// The run directory of `namespace`: `<runtime dir>/runs/<namespace>`, created.
pub fn run_dir(namespace: &str) -> Result<PathBuf, RuntimeDirError> {
    area_dir(RUNS, namespace)
}

/// The names of the entries of `<runtime dir>/<area>` (nothing if it does not exist).
pub fn list_area(area: &str) -> Vec<String> {
    let Ok(dir) = subdir(area) else {
        return Vec::new();
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<String> = entries
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Writes `contents` to `path` with mode 0600, replacing an existing file but never following
/// a symbolic link (`O_NOFOLLOW`: a link planted at `path` makes this fail with `ELOOP`).
/// A file that exists is made 0600 before it is written.
pub fn write_private(path: &Path, contents: &[u8]) -> io::Result<()> {
    let mut f = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
        .open(path)?;
    let m = f.metadata()?;
    if m.uid() != euid() {
        return Err(io::Error::new(
            io::ErrorKind::PermissionDenied,
            format!(
                "{} is owned by uid {}, not by this user: refused",
                path.display(),
                m.uid()
            ),
        ));
    }
    if m.permissions().mode() & 0o077 != 0 {
        f.set_permissions(std::fs::Permissions::from_mode(0o600))?;
    }
    f.write_all(contents)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_runtime_directory_is_private() {
        let d = runtime_dir().unwrap();
        let m = std::fs::symlink_metadata(&d).unwrap();
        assert!(m.is_dir());
        assert_eq!(m.permissions().mode() & 0o077, 0);
        assert_eq!(m.uid(), euid());
        for area in [LOCKS, ICEORYX2, RUNS] {
            let a = subdir(area).unwrap();
            assert_eq!(a.parent(), Some(d.as_path()));
            assert_eq!(
                std::fs::metadata(&a).unwrap().permissions().mode() & 0o777,
                0o700
            );
        }
    }

    #[test]
    fn open_modes_links_and_bad_names_are_refused_with_the_reason() {
        let t = tempfile::tempdir().unwrap();
        let open = t.path().join("open");
        std::fs::create_dir(&open).unwrap();
        std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o755)).unwrap();
        let e = private_dir(&open).unwrap_err().to_string();
        assert!(e.contains("mode 0755") && e.contains("refused"), "{e}");
        let link = t.path().join("link");
        std::fs::create_dir(t.path().join("target")).unwrap();
        std::os::unix::fs::symlink(t.path().join("target"), &link).unwrap();
        let e = private_dir(&link).unwrap_err().to_string();
        assert!(e.contains("symbolic link"), "{e}");
        let file = t.path().join("file");
        std::fs::write(&file, b"x").unwrap();
        let e = private_dir(&file).unwrap_err().to_string();
        assert!(e.contains("not a directory"), "{e}");
        for bad in ["", "..", "a/b"] {
            let e = area_dir(RUNS, bad).unwrap_err().to_string();
            assert!(e.contains("not a plain file name"), "{e}");
        }
        // A fresh private directory passes whatever the umask gave its parent.
        let fresh = t.path().join("fresh");
        private_dir(&fresh).unwrap();
        assert_eq!(
            std::fs::metadata(&fresh).unwrap().permissions().mode() & 0o777,
            0o700
        );
    }

    #[test]
    fn private_files_are_0600_and_never_written_through_a_link() {
        let t = tempfile::tempdir().unwrap();
        let f = t.path().join("plan.json");
        std::fs::write(&f, b"old").unwrap();
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o644)).unwrap();
        write_private(&f, b"new").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"new");
        assert_eq!(
            std::fs::metadata(&f).unwrap().permissions().mode() & 0o777,
            0o600
        );
        let victim = t.path().join("victim");
        std::fs::write(&victim, b"keep").unwrap();
        let link = t.path().join("report.json");
        std::os::unix::fs::symlink(&victim, &link).unwrap();
        let e = write_private(&link, b"evil").unwrap_err();
        assert_eq!(e.raw_os_error(), Some(libc::ELOOP), "{e}");
        assert_eq!(std::fs::read(&victim).unwrap(), b"keep");
    }
}
