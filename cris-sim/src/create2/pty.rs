//! The emulator behind a pseudo-terminal, on its own thread: a robot at the end of a cable.

use std::io;
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use cris::{Link, Timestamp};
use nix::errno::Errno;
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};

use super::emulator::{Emulator, EmulatorConfig, EmulatorSnapshot};
use crate::pty::{open_raw, set_alias};

/// A Create 2 emulator serving the slave side of a pty pair. The driver opens
/// [`PtyEmulator::path`] like any serial device; the emulator thread reads commands from the
/// master side, runs the robot on the wall clock and writes the robot's bytes back.
///
/// With an alias path ([`PtyEmulator::spawn_at`]) the pty is reached through a symbolic link,
/// like a udev `/dev/serial/by-id/...` name, so that [`PtyEmulator::unplug`] followed by
/// [`PtyEmulator::replug`] brings the "same" device back on a new pty.
#[derive(Debug)]
pub struct PtyEmulator {
    emu: Arc<Mutex<Emulator>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    slave_path: PathBuf,
    alias: Option<PathBuf>,
}

impl PtyEmulator {
    /// Starts an emulator with `cfg` on a new pty.
    pub fn spawn(cfg: EmulatorConfig) -> io::Result<Self> {
        Self::spawn_emulator(Emulator::new(cfg), None)
    }

    /// Starts an emulator on a new pty reached through the symbolic link `alias` (replaced if
    /// it exists).
    pub fn spawn_at(cfg: EmulatorConfig, alias: &Path) -> io::Result<Self> {
        Self::spawn_emulator(Emulator::new(cfg), Some(alias.to_owned()))
    }

    /// Starts the given emulator on a new pty.
    pub fn spawn_emulator(emu: Emulator, alias: Option<PathBuf>) -> io::Result<Self> {
        let mut me = PtyEmulator {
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
        let thread = std::thread::Builder::new()
            .name("create2-emu".into())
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
    pub fn lock(&self) -> MutexGuard<'_, Emulator> {
        self.emu.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Runs `f` on the emulator.
    pub fn with<R>(&self, f: impl FnOnce(&mut Emulator) -> R) -> R {
        f(&mut self.lock())
    }

    /// A copy of the emulator's state.
    pub fn snapshot(&self) -> EmulatorSnapshot {
        self.lock().snapshot()
    }

    /// Polls the state until `pred` holds or `timeout` passes; returns whether it held.
    pub fn wait_until(
        &self,
        timeout: Duration,
        mut pred: impl FnMut(&EmulatorSnapshot) -> bool,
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

impl Drop for PtyEmulator {
    fn drop(&mut self) {
        self.unplug();
    }
}

fn serve(master: OwnedFd, slave: OwnedFd, emu: Arc<Mutex<Emulator>>, stop: Arc<AtomicBool>) {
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
