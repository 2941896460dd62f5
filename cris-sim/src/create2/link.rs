//! An in-memory byte link to an [`Emulator`], driven by test time.

use std::io;

use cris::{ByteLink, DeviceError, LinkIoError, Timestamp};

use super::emulator::Emulator;

/// A [`ByteLink`] whose other end is an [`Emulator`] in the same thread. Time is explicit:
/// call [`EmulatorLink::advance`] with the same `now` before each driver update, and the whole
/// exchange is deterministic.
#[derive(Debug)]
pub struct EmulatorLink {
    emu: Emulator,
    rx: Vec<u8>,
    rx_pos: usize,
    now: Timestamp,
    unplugged: bool,
    max_read: usize,
    name: String,
}

impl EmulatorLink {
    /// Connects to `emu`.
    pub fn new(emu: Emulator) -> Self {
        EmulatorLink {
            emu,
            rx: Vec::with_capacity(4096),
            rx_pos: 0,
            now: Timestamp::ZERO,
            unplugged: false,
            max_read: usize::MAX,
            name: "emulator:create2".to_owned(),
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
    pub fn emulator(&self) -> &Emulator {
        &self.emu
    }

    /// The emulator, mutably.
    pub fn emulator_mut(&mut self) -> &mut Emulator {
        &mut self.emu
    }

    /// Pulls the cable: reads and writes fail, reopening fails until [`EmulatorLink::replug`].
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

impl ByteLink for EmulatorLink {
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
