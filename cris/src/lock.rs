//! One owner per device: the runtime directory, lock files naming their owner, and the
//! exclusive opening of ttys.
//!
//! Two processes commanding one robot is a safety defect (each believes it drives the base). A
//! driver therefore owns its device for as long as it is open:
//!
//! - **Serial ttys** (the Create 2, the Kobuki, slcan CAN adapters): a lock file in the runtime
//!   directory, held with `flock` and naming the owner's pid and command line; the tty itself
//!   opened with `TIOCEXCL` (a further `open` by anyone but root fails with `EBUSY`) and
//!   `flock`ed (root's `open` passes `TIOCEXCL`, but not the lock; the owner of a tty lock is
//!   found through `/proc/locks` even when it belongs to another user, whose runtime directory is
//!   not ours). A symbolic link (`/dev/serial/by-id/...`) names the same device as its target.
//! - **SocketCAN interfaces**: a lock file per interface (`can-can0.lock`). Other programs
//!   (`candump`) may still listen; a second driver is refused.
//!
//! A second owner gets [`DeviceError::InUse`] naming the owner's pid and command. The locks are
//! `flock`s: a process that dies releases them with its file descriptors, so a stale lock file
//! never blocks anyone (the next owner takes it over). The file is removed when its owner closes
//! the device; an owner that lost a race for a file being removed opens the new one.
//!
//! # The runtime directory
//!
//! Lock files are in `<runtime dir>/locks/`, mode 0600 ([`rundir::lock_dir`]; the runtime
//! directory, its checks and its whole layout are described once, in the `opros-rundir` crate):
//!
//! ```text
//! <runtime dir>/locks/tty-dev-ttyUSB0.lock    a serial tty (by its canonical path)
//! <runtime dir>/locks/can-can0.lock           a SocketCAN interface
//! ```
//!
//! Written by hand: the exclusion must hold across processes and users with the kernel's own
//! mechanisms (`flock`, `TIOCEXCL`), and the error must name the owner; the lock-file crates
//! neither name owners nor handle ttys.

use std::fs::{File, OpenOptions};
use std::io::{self, Read, Write};
use std::os::fd::{AsFd, AsRawFd};
use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

use nix::errno::Errno;
use nix::fcntl::{Flock, FlockArg};

use crate::error::DeviceError;
pub use crate::error::Owner;

pub use rundir::{RuntimeDirError, lock_dir, runtime_dir};

/// The name of a lock file for `kind` and `key`: letters, digits, `.` and `_` kept, `/` as `-`,
/// anything else as `%XX` (so that different keys never share a file).
fn lock_name(kind: &str, key: &str) -> String {
    let mut s = format!("{kind}-");
    for b in key.trim_start_matches('/').bytes() {
        match b {
            b'a'..=b'z' | b'A'..=b'Z' | b'0'..=b'9' | b'.' | b'_' => s.push(b as char),
            b'/' => s.push('-'),
            other => s.push_str(&format!("%{other:02X}")),
        }
    }
    s.push_str(".lock");
    s
}

fn command_of(pid: u32) -> Option<String> {
    let raw = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    let words: Vec<String> = raw
        .split(|&b| b == 0)
        .filter(|w| !w.is_empty())
        .map(|w| String::from_utf8_lossy(w).into_owned())
        .collect();
    if words.is_empty() {
        return None;
    }
    let mut s = words.join(" ");
    if s.len() > 160 {
        let mut cut = 157;
        while !s.is_char_boundary(cut) {
            cut -= 1;
        }
        s.truncate(cut);
        s.push_str("...");
    }
    Some(s)
}

fn owner_of_pid(pid: Option<u32>) -> Owner {
    Owner {
        pid,
        command: pid.and_then(command_of),
    }
}

/// The pid holding a `flock` on the file `(dev, ino)`, from `/proc/locks`
/// (`1: FLOCK  ADVISORY  WRITE 4242 00:1a:12345 0 EOF`).
fn flock_holder(dev: u64, ino: u64) -> Option<u32> {
    let locks = std::fs::read_to_string("/proc/locks").ok()?;
    let (maj, min) = (nix::sys::stat::major(dev), nix::sys::stat::minor(dev));
    for line in locks.lines() {
        let w: Vec<&str> = line.split_whitespace().collect();
        // A blocked waiter's line starts with `->`; holders have the id field first.
        if w.len() < 6 || w[1] != "FLOCK" {
            continue;
        }
        let mut file = w[5].split(':');
        let (Some(a), Some(b), Some(i)) = (file.next(), file.next(), file.next()) else {
            continue;
        };
        let same = u64::from_str_radix(a, 16).ok() == Some(maj)
            && u64::from_str_radix(b, 16).ok() == Some(min)
            && i.parse::<u64>().ok() == Some(ino);
        if same {
            return w[4].parse().ok();
        }
    }
    None
}

/// A held lock file in the lock directory, naming this process; removed on drop.
#[derive(Debug)]
pub struct LockFile {
    _file: Flock<File>,
    path: PathBuf,
}

impl LockFile {
    /// Takes the lock `kind`/`key` for `device` (the link string in errors). Fails with
    /// [`DeviceError::InUse`] naming the owner when another process holds it. Cold path.
    pub fn acquire(kind: &str, key: &str, device: &str) -> Result<LockFile, DeviceError> {
        let dir = lock_dir().map_err(|e| DeviceError::Lock {
            device: device.to_owned(),
            reason: e.to_string(),
        })?;
        let path = dir.join(lock_name(kind, key));
        let lock_err = |reason: String| DeviceError::Lock {
            device: device.to_owned(),
            reason: format!("{}: {reason}", path.display()),
        };
        // A bounded number of attempts: each retry means the file was removed by its previous
        // owner between our open and our lock.
        for _ in 0..16 {
            let file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .mode(0o600)
                .custom_flags(nix::libc::O_NOFOLLOW | nix::libc::O_CLOEXEC)
                .open(&path)
                .map_err(|e| lock_err(format!("cannot open: {e}")))?;
            let mut file = match Flock::lock(file, FlockArg::LockExclusiveNonblock) {
                Ok(f) => f,
                Err((mut f, Errno::EWOULDBLOCK)) => {
                    let pid = read_pid(&mut f);
                    return Err(DeviceError::InUse {
                        device: device.to_owned(),
                        owner: owner_of_pid(pid),
                        lock: path,
                    });
                }
                Err((_, e)) => return Err(lock_err(format!("cannot lock: {e}"))),
            };
            // The previous owner may have removed the file after we opened it: our lock is then
            // on a file nobody else will look at. Lock the file at the path instead.
            let ours = nix::sys::stat::fstat(file.as_fd())
                .map_err(|e| lock_err(format!("cannot stat: {e}")))?;
            match std::fs::symlink_metadata(&path) {
                Ok(m) if m.ino() == ours.st_ino && m.dev() == ours.st_dev => {}
                _ => continue,
            }
            let me = std::process::id();
            let cmd = command_of(me).unwrap_or_default();
            let written = file
                .set_len(0)
                .and_then(|()| writeln!(&*file, "{me}\n{cmd}\n{device}"));
            written.map_err(|e| lock_err(format!("cannot write: {e}")))?;
            file.flush()
                .map_err(|e| lock_err(format!("cannot write: {e}")))?;
            return Ok(LockFile { _file: file, path });
        }
        Err(lock_err(
            "the lock file keeps being replaced by other processes".into(),
        ))
    }

    /// The path of the lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

fn read_pid(f: &mut File) -> Option<u32> {
    // The owner writes its pid right after taking the lock: give it a moment.
    for _ in 0..50 {
        let mut s = String::new();
        if std::io::Seek::rewind(f).is_ok()
            && f.read_to_string(&mut s).is_ok()
            && let Some(pid) = s.lines().next().and_then(|l| l.trim().parse().ok())
        {
            return Some(pid);
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    None
}

impl Drop for LockFile {
    fn drop(&mut self) {
        // Removed while still locked; a process that opened it meanwhile sees that the path no
        // longer names its file and retries.
        let _ = std::fs::remove_file(&self.path);
    }
}

/// The lock of a serial tty at `path` (by its canonical path: an alias and its target are one
/// device), for the link string `device`.
pub fn lock_tty(path: &Path, device: &str) -> Result<LockFile, DeviceError> {
    let canonical = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_owned());
    LockFile::acquire("tty", &canonical.to_string_lossy(), device)
}

/// The lock of the SocketCAN interface `interface`, for the link string `device`.
pub fn lock_can_interface(interface: &str, device: &str) -> Result<LockFile, DeviceError> {
    LockFile::acquire("can", interface, device)
}

/// A tty opened exclusively ([`exclusive_tty`]): `TIOCEXCL` set and an exclusive `flock` held.
/// Dropping it clears `TIOCEXCL` (`TIOCNXCL`: the flag would outlive our descriptor while the
/// other side of a pty keeps its slave open), releases the lock and closes the tty.
#[derive(Debug)]
pub struct ExclusiveTty {
    fd: Flock<std::os::fd::OwnedFd>,
}

impl AsFd for ExclusiveTty {
    fn as_fd(&self) -> std::os::fd::BorrowedFd<'_> {
        self.fd.as_fd()
    }
}

impl Drop for ExclusiveTty {
    fn drop(&mut self) {
        // SAFETY: the descriptor is open (the field is dropped, unlocking and closing it, after
        // this); TIOCNXCL takes no argument and only clears the exclusive flag of the tty. A
        // failure (the tty is gone) is harmless.
        let _ = unsafe { nix::libc::ioctl(self.fd.as_raw_fd(), nix::libc::TIOCNXCL) };
    }
}

/// The error for a tty whose `open` failed with `EBUSY` (another process set `TIOCEXCL`),
/// naming the holder of its lock when `/proc/locks` shows one.
pub fn busy_tty(path: &Path, device: &str) -> DeviceError {
    let holder = nix::sys::stat::stat(path)
        .ok()
        .and_then(|s| flock_holder(s.st_dev, s.st_ino));
    DeviceError::InUse {
        device: device.to_owned(),
        owner: owner_of_pid(holder),
        lock: PathBuf::from("/proc/locks"),
    }
}

/// Makes an open tty exclusive: `TIOCEXCL` (further opens fail with `EBUSY`, except root's)
/// and an exclusive `flock` on the tty itself (which root cannot pass either). On a conflict,
/// [`DeviceError::InUse`] names the process holding the tty (found in `/proc/locks`). Cold path.
pub fn exclusive_tty(fd: std::os::fd::OwnedFd, device: &str) -> Result<ExclusiveTty, DeviceError> {
    match Flock::lock(fd, FlockArg::LockExclusiveNonblock) {
        Ok(f) => {
            // SAFETY: `f` is an open descriptor owned here; TIOCEXCL takes no argument and only
            // sets a flag on the tty.
            let r = unsafe { nix::libc::ioctl(f.as_raw_fd(), nix::libc::TIOCEXCL) };
            if r != 0 {
                return Err(DeviceError::Lock {
                    device: device.to_owned(),
                    reason: format!("TIOCEXCL: {}", io::Error::last_os_error()),
                });
            }
            Ok(ExclusiveTty { fd: f })
        }
        Err((fd, Errno::EWOULDBLOCK)) => {
            let holder = nix::sys::stat::fstat(fd.as_fd())
                .ok()
                .and_then(|s| flock_holder(s.st_dev, s.st_ino));
            Err(DeviceError::InUse {
                device: device.to_owned(),
                owner: owner_of_pid(holder),
                lock: PathBuf::from("/proc/locks"),
            })
        }
        Err((_, e)) => Err(DeviceError::Lock {
            device: device.to_owned(),
            reason: format!("flock: {e}"),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lock_names_are_distinct_and_readable() {
        assert_eq!(lock_name("tty", "/dev/ttyUSB0"), "tty-dev-ttyUSB0.lock");
        assert_eq!(lock_name("tty", "/dev/pts/4"), "tty-dev-pts-4.lock");
        assert_eq!(lock_name("can", "can0"), "can-can0.lock");
        assert_ne!(lock_name("tty", "/a-b"), lock_name("tty", "/a/b"));
        assert_eq!(lock_name("tty", "/a-b"), "tty-a%2Db.lock");
    }

    #[test]
    fn lock_files_live_in_the_private_runtime_directory() {
        use std::os::unix::fs::PermissionsExt;
        let d = lock_dir().unwrap();
        assert_eq!(d.parent(), Some(runtime_dir().unwrap().as_path()));
        let m = std::fs::symlink_metadata(&d).unwrap();
        assert!(m.is_dir());
        assert_eq!(m.permissions().mode() & 0o777, 0o700);
        assert_eq!(m.uid(), rundir::euid());
    }

    #[test]
    fn a_lock_file_names_its_owner_and_goes_away() {
        let key = format!("/test/{}", std::process::id());
        let a = LockFile::acquire("test", &key, "test:a").unwrap();
        let text = std::fs::read_to_string(a.path()).unwrap();
        assert!(
            text.starts_with(&format!("{}\n", std::process::id())),
            "{text}"
        );
        assert!(text.ends_with("test:a\n"), "{text}");
        // flock is per open file: a second acquisition, even in this process, is refused.
        let e = LockFile::acquire("test", &key, "test:b").unwrap_err();
        match &e {
            DeviceError::InUse { owner, .. } => {
                assert_eq!(owner.pid, Some(std::process::id()));
            }
            other => panic!("{other}"),
        }
        let s = e.to_string();
        assert!(
            s.starts_with(&format!("test:b: in use by pid {}", std::process::id())),
            "{s}"
        );
        let path = a.path().to_owned();
        drop(a);
        assert!(!path.exists(), "removed with its owner");
        let b = LockFile::acquire("test", &key, "test:b").unwrap();
        drop(b);
    }

    #[test]
    fn a_tty_is_opened_exclusively_and_its_holder_named() {
        let pty = nix::pty::openpty(None, None).unwrap();
        let path = nix::unistd::ttyname(&pty.slave).unwrap();
        let open = || {
            nix::fcntl::open(
                &path,
                nix::fcntl::OFlag::O_RDWR | nix::fcntl::OFlag::O_NOCTTY,
                nix::sys::stat::Mode::empty(),
            )
        };
        let first = exclusive_tty(open().unwrap(), "serial:first").unwrap();
        // Root passes TIOCEXCL, anyone else gets EBUSY; the flock stops both.
        match open() {
            Err(Errno::EBUSY) => {}
            Ok(fd) => {
                let e = exclusive_tty(fd, "serial:second").unwrap_err();
                let s = e.to_string();
                assert!(
                    s.starts_with(&format!(
                        "serial:second: in use by pid {}",
                        std::process::id()
                    )),
                    "{s}"
                );
            }
            Err(e) => panic!("{e}"),
        }
        drop(first);
        let again = exclusive_tty(open().unwrap(), "serial:again");
        assert!(again.is_ok(), "free again once the owner closed it");
    }

    #[test]
    fn a_can_interface_has_one_owner() {
        let name = format!("test{}", std::process::id() % 100_000);
        let a = lock_can_interface(&name, "socketcan:test").unwrap();
        assert!(a.path().ends_with(format!("can-{name}.lock")));
        let e = lock_can_interface(&name, "socketcan:test")
            .unwrap_err()
            .to_string();
        assert!(e.contains("in use by pid"), "{e}");
    }
}
