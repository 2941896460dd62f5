//! The serial tty: raw 8N1, non-blocking, configured through termios; a [`ByteLink`].

use std::io;
use std::os::fd::AsFd;
use std::path::{Path, PathBuf};

use nix::errno::Errno;
use nix::fcntl::OFlag;
use nix::sys::stat::Mode;
use nix::sys::termios::{
    self, BaudRate, ControlFlags, FlushArg, InputFlags, SetArg, SpecialCharacterIndices,
};

use crate::byte_link::ByteLink;
use crate::error::{DeviceError, LinkIoError};
use crate::link::Link;
use crate::lock::{ExclusiveTty, LockFile, busy_tty, exclusive_tty, lock_tty};

/// A serial tty opened raw, 8 data bits, no parity, 1 stop bit, no flow control, non-blocking,
/// and owned exclusively (see [`crate::lock`]): a lock file in the runtime directory naming this
/// process, `TIOCEXCL` and a `flock` on the tty. A second owner is refused with
/// [`DeviceError::InUse`] naming the first one's pid.
#[derive(Debug)]
pub struct SerialPort {
    fd: Option<ExclusiveTty>,
    _lock: LockFile,
    path: PathBuf,
    baud: u32,
    name: String,
}

fn baud_rate(baud: u32) -> Option<BaudRate> {
    Some(match baud {
        1200 => BaudRate::B1200,
        2400 => BaudRate::B2400,
        4800 => BaudRate::B4800,
        9600 => BaudRate::B9600,
        19_200 => BaudRate::B19200,
        38_400 => BaudRate::B38400,
        57_600 => BaudRate::B57600,
        115_200 => BaudRate::B115200,
        230_400 => BaudRate::B230400,
        460_800 => BaudRate::B460800,
        500_000 => BaudRate::B500000,
        576_000 => BaudRate::B576000,
        921_600 => BaudRate::B921600,
        1_000_000 => BaudRate::B1000000,
        1_500_000 => BaudRate::B1500000,
        2_000_000 => BaudRate::B2000000,
        3_000_000 => BaudRate::B3000000,
        _ => return None,
    })
}

fn io_err(e: Errno) -> io::Error {
    io::Error::from_raw_os_error(e as i32)
}

/// Configures `fd` raw 8N1 at `baud`: no echo, no line editing, no CR/LF translation, no flow
/// control, reads return what is there (the fd is non-blocking).
pub fn configure_raw(fd: impl AsFd, baud: u32) -> io::Result<()> {
    let rate = baud_rate(baud).ok_or_else(|| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("unsupported baud rate {baud}"),
        )
    })?;
    let fd = fd.as_fd();
    let mut t = termios::tcgetattr(fd).map_err(|e| {
        if e == Errno::ENOTTY {
            io::Error::new(
                io::ErrorKind::InvalidInput,
                "not a terminal device (ENOTTY)",
            )
        } else {
            io_err(e)
        }
    })?;
    termios::cfmakeraw(&mut t);
    t.control_flags |= ControlFlags::CS8 | ControlFlags::CREAD | ControlFlags::CLOCAL;
    t.control_flags &= !(ControlFlags::PARENB | ControlFlags::CSTOPB | ControlFlags::CRTSCTS);
    t.input_flags &= !(InputFlags::IXON | InputFlags::IXOFF | InputFlags::IXANY);
    // With O_NONBLOCK, VMIN=1 makes "no data" EAGAIN and a hang-up a zero-length read.
    t.control_chars[SpecialCharacterIndices::VMIN as usize] = 1;
    t.control_chars[SpecialCharacterIndices::VTIME as usize] = 0;
    termios::cfsetspeed(&mut t, rate).map_err(io_err)?;
    termios::tcsetattr(fd, SetArg::TCSANOW, &t).map_err(io_err)?;
    termios::tcflush(fd, FlushArg::TCIOFLUSH).map_err(io_err)?;
    Ok(())
}

fn map_errno(e: Errno) -> Result<usize, LinkIoError> {
    match e {
        Errno::EAGAIN | Errno::EINTR => Ok(0),
        Errno::EIO | Errno::ENXIO | Errno::ENODEV | Errno::EBADF | Errno::EPIPE => {
            Err(LinkIoError::Closed)
        }
        other => Err(LinkIoError::Os(other as i32)),
    }
}

impl SerialPort {
    /// Opens a `serial:` link. Other link kinds are refused with a descriptive error.
    pub fn open(link: &Link) -> Result<Self, DeviceError> {
        match link {
            Link::Serial { path, baud } => Self::open_path(path, *baud),
            Link::Sim => Err(DeviceError::Config {
                device: link.to_string(),
                reason: "`sim` is not a serial link".into(),
            }),
            Link::Slcan { .. } | Link::SocketCan { .. } => Err(DeviceError::Config {
                device: link.to_string(),
                reason: "a CAN link is not a byte link (open it with `cris::can::open_bus`)".into(),
            }),
        }
    }

    /// Opens the tty at `path` at `baud`.
    pub fn open_path(path: &Path, baud: u32) -> Result<Self, DeviceError> {
        let name = format!("serial:{}@{baud}", path.display());
        Self::open_named(path, baud, name)
    }

    /// Opens the tty at `path` at `baud`, naming it `name` in errors (an slcan adapter names
    /// itself `slcan:...`).
    pub fn open_named(path: &Path, baud: u32, name: String) -> Result<Self, DeviceError> {
        let lock = lock_tty(path, &name)?;
        let fd = Self::open_fd(path, baud, &name)?;
        tracing::debug!(device = %name, "serial link open");
        Ok(SerialPort {
            fd: Some(fd),
            _lock: lock,
            path: path.to_owned(),
            baud,
            name,
        })
    }

    fn open_fd(path: &Path, baud: u32, name: &str) -> Result<ExclusiveTty, DeviceError> {
        let fd = nix::fcntl::open(
            path,
            OFlag::O_RDWR | OFlag::O_NOCTTY | OFlag::O_NONBLOCK | OFlag::O_CLOEXEC,
            Mode::empty(),
        )
        .map_err(|e| match e {
            Errno::EBUSY => busy_tty(path, name),
            e => DeviceError::Open {
                device: name.to_owned(),
                cause: io_err(e),
            },
        })?;
        configure_raw(&fd, baud).map_err(|cause| DeviceError::Configure {
            device: name.to_owned(),
            cause,
        })?;
        exclusive_tty(fd, name)
    }

    /// The device path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the port is open.
    pub fn is_open(&self) -> bool {
        self.fd.is_some()
    }
}

impl ByteLink for SerialPort {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, LinkIoError> {
        let Some(fd) = &self.fd else {
            return Err(LinkIoError::Closed);
        };
        if buf.is_empty() {
            return Ok(0);
        }
        match nix::unistd::read(fd, buf) {
            Ok(0) => Err(LinkIoError::Closed),
            Ok(n) => Ok(n),
            Err(e) => map_errno(e),
        }
    }

    fn write(&mut self, bytes: &[u8]) -> Result<usize, LinkIoError> {
        let Some(fd) = &self.fd else {
            return Err(LinkIoError::Closed);
        };
        if bytes.is_empty() {
            return Ok(0);
        }
        match nix::unistd::write(fd, bytes) {
            Ok(n) => Ok(n),
            Err(e) => map_errno(e),
        }
    }

    fn reopen(&mut self) -> Result<(), DeviceError> {
        self.fd = None;
        let fd = Self::open_fd(&self.path, self.baud, &self.name)?;
        self.fd = Some(fd);
        tracing::info!(device = %self.name, "serial link reopened");
        Ok(())
    }

    fn name(&self) -> &str {
        &self.name
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_errors_name_the_device() {
        let e = SerialPort::open(&Link::parse("serial:/dev/does-not-exist@115200").unwrap())
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(
                "serial:/dev/does-not-exist@115200: cannot open: No such file or directory"
            ),
            "{e}"
        );
        let e = SerialPort::open(&Link::parse("serial:/dev/null").unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a terminal device"), "{e}");
        let e = SerialPort::open(&Link::parse("socketcan:can0").unwrap())
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "socketcan:can0: invalid configuration: a CAN link is not a byte link (open it with \
             `cris::can::open_bus`)"
        );
        let e = SerialPort::open(&Link::Sim).unwrap_err().to_string();
        assert!(e.contains("not a serial link"), "{e}");
    }

    #[test]
    fn pty_round_trip_nonblocking_and_hangup() {
        let pty = nix::pty::openpty(None, None).unwrap();
        let path = nix::unistd::ttyname(&pty.slave).unwrap();
        let mut port = SerialPort::open_path(&path, 115_200).unwrap();
        let mut buf = [0u8; 64];
        assert_eq!(
            port.read(&mut buf),
            Ok(0),
            "nothing there: no block, no error"
        );
        // Raw mode: 0x0D, 0x0A, 0x03 pass untouched; no echo back to the master.
        nix::unistd::write(&pty.master, &[0x13, 0x0D, 0x0A, 0x03, 0x7F]).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(20));
        assert_eq!(port.read(&mut buf), Ok(5));
        assert_eq!(&buf[..5], &[0x13, 0x0D, 0x0A, 0x03, 0x7F]);
        assert_eq!(port.write(&[128, 131]), Ok(2));
        std::thread::sleep(std::time::Duration::from_millis(20));
        let n = nix::unistd::read(&pty.master, &mut buf).unwrap();
        assert_eq!(&buf[..n], &[128, 131]);
        drop(pty.master);
        drop(pty.slave);
        assert_eq!(
            port.read(&mut buf),
            Err(LinkIoError::Closed),
            "hang-up is reported"
        );
        assert!(port.reopen().is_err(), "the pty is gone");
        assert!(!port.is_open());
        assert_eq!(port.write(&[1]), Err(LinkIoError::Closed));
    }
}
