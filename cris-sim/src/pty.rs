//! Pseudo-terminals: the simulated robot holds the master side, a driver opens the slave like
//! any serial device (a USB adapter's `/dev/ttyUSB0`, here `/dev/pts/N` or an alias to it).

use std::io;
use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};

use cris::serial::configure_raw;
use cris::{ByteLink, DeviceError, LinkIoError};
use nix::errno::Errno;
use nix::fcntl::{FcntlArg, OFlag, fcntl};

fn nix_io(e: Errno) -> io::Error {
    io::Error::from_raw_os_error(e as i32)
}

/// Opens a pty pair: the master non-blocking, the slave raw 8N1 at 115200 baud (no echo of the
/// robot's own bytes, no CR/LF mangling; the settings persist while the slave stays open).
/// Returns the master, the slave and the slave's path.
pub fn open_raw() -> io::Result<(OwnedFd, OwnedFd, PathBuf)> {
    let pty = nix::pty::openpty(None, None).map_err(nix_io)?;
    let path = nix::unistd::ttyname(&pty.slave).map_err(nix_io)?;
    configure_raw(&pty.slave, 115_200)?;
    fcntl(&pty.master, FcntlArg::F_SETFL(OFlag::O_NONBLOCK)).map_err(nix_io)?;
    Ok((pty.master, pty.slave, path))
}

/// Points the symbolic link `alias` at `target` (replacing what was there), like a udev
/// `/dev/serial/by-id/...` name.
pub fn set_alias(alias: &Path, target: &Path) -> io::Result<()> {
    let _ = std::fs::remove_file(alias);
    std::os::unix::fs::symlink(target, alias)
}

/// The master side of a pty as a [`ByteLink`] (the simulator's end of the cable). The slave is
/// kept open, so the master never sees a hang-up when a driver closes its end.
#[derive(Debug)]
pub struct PtyMaster {
    master: OwnedFd,
    _slave: OwnedFd,
    name: String,
}

impl PtyMaster {
    /// Opens a pty pair ([`open_raw`]); returns the master and the slave's path.
    pub fn open() -> io::Result<(PtyMaster, PathBuf)> {
        let (master, slave, path) = open_raw()?;
        let name = format!("pty-master:{}", path.display());
        Ok((
            PtyMaster {
                master,
                _slave: slave,
                name,
            },
            path,
        ))
    }
}

impl ByteLink for PtyMaster {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, LinkIoError> {
        match nix::unistd::read(&self.master, buf) {
            Ok(n) => Ok(n),
            Err(Errno::EAGAIN | Errno::EINTR | Errno::EIO) => Ok(0),
            Err(e) => Err(LinkIoError::Os(e as i32)),
        }
    }

    fn write(&mut self, bytes: &[u8]) -> Result<usize, LinkIoError> {
        match nix::unistd::write(&self.master, bytes) {
            Ok(n) => Ok(n),
            Err(Errno::EAGAIN | Errno::EINTR) => Ok(0),
            Err(e) => Err(LinkIoError::Os(e as i32)),
        }
    }

    fn reopen(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }

    fn name(&self) -> &str {
        &self.name
    }
}
