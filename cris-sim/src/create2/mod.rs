//! A Create 2 emulator written from the Open Interface specification, for tests and demos.
//!
//! [`Emulator`] is the robot's logic as a pure state machine: it is fed the bytes the host sends
//! and the current time, and produces the bytes the robot would send. It tracks the OI mode
//! (Off, Passive, Safe, Full) through Start, Safe, Full, Stop and the cleaning opcodes; applies
//! Drive and Drive Direct in Safe and Full mode; integrates the wheel encoders and an exact
//! ground-truth pose from the wheel speeds and time; answers Sensors (142) and Query List (149)
//! for every packet 7–58 and the groups (including 100, all sensors); streams the requested
//! packets (148, pause/resume 150) every 15 ms with correct checksums; reverts from Safe to
//! Passive on a wheel drop or cliff. It accepts and ignores LEDs, songs and the other opcodes,
//! consuming their data bytes.
//!
//! For bad-input tests it can be told ([`Injection`]) to put garbage before frames, corrupt
//! checksums, truncate frames, send only garbage (a wrong baud rate) or stop streaming; every
//! injected defect is counted in [`EmulatorCounters`] so tests can compare the driver's counts
//! with what was injected. Bump, wheel-drop and cliff sensors are set on demand.
//!
//! Two ways to connect it: [`EmulatorLink`] is an in-memory [`ByteLink`](cris::ByteLink)
//! driven by test time (deterministic); [`PtyEmulator`] runs it on a thread behind a
//! pseudo-terminal, exactly as a robot behind a USB serial cable (`create2-emu` binary).

mod emulator;
mod link;
mod pty;

pub use emulator::{Emulator, EmulatorConfig, EmulatorCounters, EmulatorSnapshot, Injection};
pub use link::EmulatorLink;
pub use pty::PtyEmulator;
