//! The emulator behind a pseudo-terminal, on its own thread: a robot at the end of a cable.

use std::io;
use std::path::Path;

use super::emulator::{Emulator, EmulatorConfig};
use crate::serial_robot::PtyRobot;

/// A Create 2 emulator serving the slave side of a pty pair ([`PtyRobot`]). The driver opens
/// its `path()` like any serial device; the emulator thread reads commands from the master
/// side, runs the robot on the wall clock and writes the robot's bytes back.
pub type PtyEmulator = PtyRobot<Emulator>;

impl PtyRobot<Emulator> {
    /// Starts an emulator with `cfg` on a new pty.
    pub fn spawn(cfg: EmulatorConfig) -> io::Result<Self> {
        Self::spawn_emulator(Emulator::new(cfg), None)
    }

    /// Starts an emulator on a new pty reached through the symbolic link `alias` (replaced if
    /// it exists).
    pub fn spawn_at(cfg: EmulatorConfig, alias: &Path) -> io::Result<Self> {
        Self::spawn_emulator(Emulator::new(cfg), Some(alias.to_owned()))
    }
}
