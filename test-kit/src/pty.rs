//! Pseudo-terminal pairs standing in for serial cables.
//!
//! [`PtyCable`] is a null-modem cable between two pseudo-terminals: what a program writes to
//! one end, a program that opened the other end reads. Each end is a pty slave that a program
//! opens by path like any serial device (the Rust driver one end, a Python peer the other). An
//! end whose slave nobody has open is absent: bytes towards it are dropped and counted
//! ([`PtyCable::dropped`]), so a peer that starts later never reads stale traffic.

use std::io;
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nix::errno::Errno;
use nix::fcntl::{FcntlArg, OFlag, fcntl};
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use nix::sys::termios::{self, BaudRate, ControlFlags, SetArg, SpecialCharacterIndices};

fn nix_io(e: Errno) -> io::Error {
    io::Error::from_raw_os_error(e as i32)
}

/// Opens a pty pair whose slave is raw 8N1 at 115200 baud (no echo, no line editing, no CR/LF
/// translation) and whose master is non-blocking. Returns the master, the slave and the
/// slave's path. The settings stay while either side is open.
pub fn open_raw() -> io::Result<(OwnedFd, OwnedFd, PathBuf)> {
    let pty = nix::pty::openpty(None, None).map_err(nix_io)?;
    let path = nix::unistd::ttyname(&pty.slave).map_err(nix_io)?;
    let mut t = termios::tcgetattr(&pty.slave).map_err(nix_io)?;
    termios::cfmakeraw(&mut t);
    t.control_flags |= ControlFlags::CLOCAL | ControlFlags::CREAD;
    t.control_chars[SpecialCharacterIndices::VMIN as usize] = 1;
    t.control_chars[SpecialCharacterIndices::VTIME as usize] = 0;
    termios::cfsetspeed(&mut t, BaudRate::B115200).map_err(nix_io)?;
    termios::tcsetattr(&pty.slave, SetArg::TCSANOW, &t).map_err(nix_io)?;
    fcntl(&pty.master, FcntlArg::F_SETFL(OFlag::O_NONBLOCK)).map_err(nix_io)?;
    Ok((pty.master, pty.slave, path))
}

/// A null-modem cable between two pty slaves, relayed by a thread (see the
/// [module documentation](self)). Dropping it stops the relay and closes both ends.
#[derive(Debug)]
pub struct PtyCable {
    a: PathBuf,
    b: PathBuf,
    stop: Arc<AtomicBool>,
    dropped: Arc<AtomicU64>,
    thread: Option<JoinHandle<()>>,
}

impl PtyCable {
    /// Opens the two ends and starts the relay.
    pub fn new() -> io::Result<PtyCable> {
        let (ma, sa, a) = open_raw()?;
        let (mb, sb, b) = open_raw()?;
        // Closing our slaves leaves both ends absent until a program opens them.
        drop((sa, sb));
        let stop = Arc::new(AtomicBool::new(false));
        let dropped = Arc::new(AtomicU64::new(0));
        let (s, d) = (Arc::clone(&stop), Arc::clone(&dropped));
        let thread = std::thread::Builder::new()
            .name("pty-cable".into())
            .spawn(move || relay([ma, mb], &s, &d))?;
        Ok(PtyCable {
            a,
            b,
            stop,
            dropped,
            thread: Some(thread),
        })
    }

    /// The path of end A (a pty slave, e.g. `/dev/pts/4`).
    pub fn a(&self) -> &Path {
        &self.a
    }

    /// The path of end B.
    pub fn b(&self) -> &Path {
        &self.b
    }

    /// Bytes dropped because the end they were going to was absent (or did not take them).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

impl Drop for PtyCable {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn relay(ends: [OwnedFd; 2], stop: &AtomicBool, dropped: &AtomicU64) {
    let mut present = [false, false];
    let mut buf = [0u8; 4096];
    while !stop.load(Ordering::SeqCst) {
        let mut fds = [
            PollFd::new(ends[0].as_fd(), PollFlags::POLLIN),
            PollFd::new(ends[1].as_fd(), PollFlags::POLLIN),
        ];
        let _ = poll(&mut fds, PollTimeout::from(2u8));
        let mut moved = false;
        for from in 0..2 {
            let to = 1 - from;
            match nix::unistd::read(&ends[from], &mut buf) {
                Ok(n) => {
                    present[from] = true;
                    moved |= n > 0;
                    if !present[to] {
                        dropped.fetch_add(n as u64, Ordering::Relaxed);
                        continue;
                    }
                    let sent = write_all(&ends[to], &buf[..n]);
                    dropped.fetch_add((n - sent) as u64, Ordering::Relaxed);
                }
                Err(Errno::EAGAIN | Errno::EINTR) => present[from] = true,
                // EIO: nobody has this end's slave open.
                Err(_) => present[from] = false,
            }
        }
        // An absent end makes poll return at once (hang-up): do not spin.
        let both = present[0] && present[1];
        if !moved && !both {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// Writes `bytes` to a non-blocking master, retrying for up to 100 ms; returns what went out.
fn write_all(fd: &OwnedFd, bytes: &[u8]) -> usize {
    let mut sent = 0;
    let give_up = Instant::now() + Duration::from_millis(100);
    while sent < bytes.len() && Instant::now() < give_up {
        match nix::unistd::write(fd, &bytes[sent..]) {
            Ok(k) => sent += k,
            Err(Errno::EAGAIN | Errno::EINTR) => std::thread::sleep(Duration::from_millis(1)),
            Err(_) => break,
        }
    }
    sent
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};

    fn read_until(f: &mut std::fs::File, n: usize) -> Vec<u8> {
        let mut got = Vec::new();
        let mut buf = [0u8; 64];
        let end = Instant::now() + Duration::from_secs(10);
        while got.len() < n && Instant::now() < end {
            match f.read(&mut buf) {
                Ok(k) => got.extend_from_slice(&buf[..k]),
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    std::thread::sleep(Duration::from_millis(1))
                }
                Err(e) => panic!("{e}"),
            }
        }
        got
    }

    fn open_end(p: &Path) -> std::fs::File {
        use std::os::unix::fs::OpenOptionsExt;
        std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(nix::libc::O_NONBLOCK | nix::libc::O_NOCTTY)
            .open(p)
            .unwrap()
    }

    #[test]
    fn bytes_cross_the_cable_untouched_and_an_absent_end_drops_them() {
        let cable = PtyCable::new().unwrap();
        let mut a = open_end(cable.a());
        // B is absent: what A writes is dropped, counted.
        a.write_all(b"lost\r").unwrap();
        let end = Instant::now() + Duration::from_secs(10);
        while cable.dropped() < 5 && Instant::now() < end {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(cable.dropped(), 5);
        let mut b = open_end(cable.b());
        // Once B has written, the relay knows both ends are there.
        b.write_all(b"pong").unwrap();
        assert_eq!(read_until(&mut a, 4), b"pong");
        // Raw both ways: CR, LF, ^C, DEL and NUL pass unchanged, nothing echoes.
        let bytes = [0x13, b'\r', b'\n', 0x03, 0x7F, 0x00];
        a.write_all(&bytes).unwrap();
        assert_eq!(read_until(&mut b, bytes.len()), bytes);
        assert_eq!(cable.dropped(), 5);
    }
}
