//! A robot at the far end of a serial cable, for the emulators of serial robots (the Create 2,
//! the Kobuki): the trait an emulator implements ([`SerialRobot`]), an in-memory byte link on
//! the caller's time line ([`RobotLink`]) and a pseudo-terminal served from a thread on the
//! wall clock ([`PtyRobot`]).

use std::io;
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use cris::{ByteLink, DeviceError, Link, LinkIoError, Timestamp};
use nix::errno::Errno;
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};

use crate::pty::{open_raw, set_alias};

/// A robot that speaks a byte protocol: fed the host's bytes and the time, it writes the
/// robot's bytes into `out`.
pub trait SerialRobot: Send + 'static {
    /// A copy of its state for tests.
    type Snapshot;
    /// Bytes from the host at `now`.
    fn receive(&mut self, bytes: &[u8], now: Timestamp, out: &mut Vec<u8>);
    /// Runs the robot until `now` (periodic output).
    fn advance(&mut self, now: Timestamp, out: &mut Vec<u8>);
    /// Counts bytes that could not be written to the host (the pty was full).
    fn count_unsent(&mut self, n: u64);
    /// A copy of its state.
    fn snapshot(&self) -> Self::Snapshot;
    /// The name of its in-memory link (`emulator:create2`).
    fn link_name(&self) -> &'static str;
    /// The name of its pty thread.
    fn thread_name(&self) -> &'static str;
}

/// A [`ByteLink`] whose other end is a robot emulator in the same thread. Time is explicit:
/// call [`RobotLink::advance`] with the same `now` before each driver update, and the whole
/// exchange is deterministic.
#[derive(Debug)]
pub struct RobotLink<R> {
    emu: R,
    rx: Vec<u8>,
    rx_pos: usize,
    now: Timestamp,
    unplugged: bool,
    max_read: usize,
    name: String,
}

impl<R: SerialRobot> RobotLink<R> {
    /// Connects to `emu`.
    pub fn new(emu: R) -> Self {
        let name = emu.link_name().to_owned();
        RobotLink {
            emu,
            rx: Vec::with_capacity(4096),
            rx_pos: 0,
            now: Timestamp::ZERO,
            unplugged: false,
            max_read: usize::MAX,
            name,
        }
    }

    /// Lets the robot run until `now` (frames due by then become readable).
    pub fn advance(&mut self, now: Timestamp) {
        self.now = now;
        if self.rx_pos == self.rx.len() {
            self.rx.clear();
            self.rx_pos = 0;
        }
        if !self.unplugged {
            self.emu.advance(now, &mut self.rx);
        }
    }

    /// Makes each read return at most `n` bytes (to split frames across updates).
    pub fn set_max_read(&mut self, n: usize) {
        self.max_read = n.max(1);
    }

    /// Puts raw bytes on the wire towards the driver (for crafted bad input).
    pub fn inject_bytes(&mut self, bytes: &[u8]) {
        self.rx.extend_from_slice(bytes);
    }

    /// The emulator.
    pub fn emulator(&self) -> &R {
        &self.emu
    }

    /// The emulator, mutably.
    pub fn emulator_mut(&mut self) -> &mut R {
        &mut self.emu
    }

    /// Pulls the cable: reads and writes fail, reopening fails until [`RobotLink::replug`].
    /// Bytes in flight are lost.
    pub fn unplug(&mut self) {
        self.unplugged = true;
        self.rx.clear();
        self.rx_pos = 0;
    }

    /// Plugs the cable back in.
    pub fn replug(&mut self) {
        self.unplugged = false;
    }
}

impl<R: SerialRobot> ByteLink for RobotLink<R> {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, LinkIoError> {
        if self.unplugged {
            return Err(LinkIoError::Closed);
        }
        let avail = &self.rx[self.rx_pos..];
        let n = avail.len().min(buf.len()).min(self.max_read);
        buf[..n].copy_from_slice(&avail[..n]);
        self.rx_pos += n;
        Ok(n)
    }

    fn write(&mut self, bytes: &[u8]) -> Result<usize, LinkIoError> {
        if self.unplugged {
            return Err(LinkIoError::Closed);
        }
        self.emu.receive(bytes, self.now, &mut self.rx);
        Ok(bytes.len())
    }

    fn reopen(&mut self) -> Result<(), DeviceError> {
        if self.unplugged {
            return Err(DeviceError::Open {
                device: self.name.clone(),
                cause: io::Error::from_raw_os_error(nix::libc::ENOENT),
            });
        }
        self.rx.clear();
        self.rx_pos = 0;
        Ok(())
    }

    fn name(&self) -> &str {
        &self.name
    }
}

/// A robot emulator serving the slave side of a pty pair. The driver opens
/// [`PtyRobot::path`] like any serial device; the emulator thread reads commands from the
/// master side, runs the robot on the wall clock and writes the robot's bytes back.
///
/// With an alias path ([`PtyRobot::spawn_at`]) the pty is reached through a symbolic link,
/// like a udev `/dev/serial/by-id/...` name, so that [`PtyRobot::unplug`] followed by
/// [`PtyRobot::replug`] brings the "same" device back on a new pty.
#[derive(Debug)]
pub struct PtyRobot<R> {
    emu: Arc<Mutex<R>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    slave_path: PathBuf,
    alias: Option<PathBuf>,
}

impl<R: SerialRobot> PtyRobot<R> {
    /// Starts the given emulator on a new pty.
    pub fn spawn_emulator(emu: R, alias: Option<PathBuf>) -> io::Result<Self> {
        let mut me = PtyRobot {
            emu: Arc::new(Mutex::new(emu)),
            stop: Arc::new(AtomicBool::new(false)),
            thread: None,
            slave_path: PathBuf::new(),
            alias,
        };
        me.plug()?;
        Ok(me)
    }

    fn plug(&mut self) -> io::Result<()> {
        // Raw mode on the slave before the host opens it; the emulator keeps the slave open so
        // the settings persist.
        let (master, slave, slave_path) = open_raw()?;
        if let Some(alias) = &self.alias {
            set_alias(alias, &slave_path)?;
        }
        self.slave_path = slave_path;
        self.stop = Arc::new(AtomicBool::new(false));
        let emu = Arc::clone(&self.emu);
        let stop = Arc::clone(&self.stop);
        let name = self.lock().thread_name();
        let thread = std::thread::Builder::new()
            .name(name.into())
            .spawn(move || serve(master, slave, emu, stop))?;
        self.thread = Some(thread);
        Ok(())
    }

    /// The path a driver opens: the alias if there is one, else the pty slave.
    pub fn path(&self) -> &Path {
        self.alias.as_deref().unwrap_or(&self.slave_path)
    }

    /// The pty slave device (e.g. `/dev/pts/3`).
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// The link to give a driver: `serial:<path>@115200`.
    pub fn link(&self) -> Link {
        Link::Serial {
            path: self.path().to_owned(),
            baud: 115_200,
        }
    }

    /// Locks the emulator (to inject defects, press bumpers, read state).
    pub fn lock(&self) -> MutexGuard<'_, R> {
        self.emu.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Runs `f` on the emulator.
    pub fn with<T>(&self, f: impl FnOnce(&mut R) -> T) -> T {
        f(&mut self.lock())
    }

    /// A copy of the emulator's state.
    pub fn snapshot(&self) -> R::Snapshot {
        self.lock().snapshot()
    }

    /// Polls the state until `pred` holds or `timeout` passes; returns whether it held.
    pub fn wait_until(
        &self,
        timeout: Duration,
        mut pred: impl FnMut(&R::Snapshot) -> bool,
    ) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if pred(&self.snapshot()) {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Pulls the cable: closes the pty (master and slave); the host sees a hang-up. The
    /// emulator's state is kept.
    pub fn unplug(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some(alias) = &self.alias {
            let _ = std::fs::remove_file(alias);
        }
    }

    /// Plugs the cable back in: a new pty, the alias pointed at it.
    pub fn replug(&mut self) -> io::Result<()> {
        self.unplug();
        self.plug()
    }
}

impl<R> Drop for PtyRobot<R> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some(alias) = &self.alias {
            let _ = std::fs::remove_file(alias);
        }
    }
}

fn serve<R: SerialRobot>(
    master: OwnedFd,
    slave: OwnedFd,
    emu: Arc<Mutex<R>>,
    stop: Arc<AtomicBool>,
) {
    let mut buf = [0u8; 1024];
    let mut out = Vec::with_capacity(8192);
    while !stop.load(Ordering::SeqCst) {
        let mut fds = [PollFd::new(master.as_fd(), PollFlags::POLLIN)];
        let _ = poll(&mut fds, PollTimeout::from(1u8));
        let n = match nix::unistd::read(&master, &mut buf) {
            Ok(n) => n,
            Err(Errno::EAGAIN | Errno::EINTR) => 0,
            // EIO: no process has the slave open right now (cannot happen while we hold it).
            Err(_) => 0,
        };
        let now = Timestamp::now();
        {
            let mut e = emu.lock().unwrap_or_else(|p| p.into_inner());
            if n > 0 {
                e.receive(&buf[..n], now, &mut out);
            }
            e.advance(now, &mut out);
        }
        let mut sent = 0;
        while sent < out.len() {
            match nix::unistd::write(&master, &out[sent..]) {
                Ok(0) => break,
                Ok(k) => sent += k,
                Err(Errno::EINTR) => {}
                Err(_) => break,
            }
        }
        if sent < out.len() {
            let lost = (out.len() - sent) as u64;
            emu.lock()
                .unwrap_or_else(|p| p.into_inner())
                .count_unsent(lost);
        }
        out.clear();
    }
    drop(slave);
    drop(master);
}
