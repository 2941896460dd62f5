//! An in-memory byte link to an [`Emulator`], driven by test time.

use super::emulator::Emulator;
use crate::serial_robot::RobotLink;

/// A [`cris::ByteLink`] whose other end is an [`Emulator`] in the same thread ([`RobotLink`]).
/// Time is explicit: call `advance` with the same `now` before each driver update, and the whole
/// exchange is deterministic.
pub type EmulatorLink = RobotLink<Emulator>;
