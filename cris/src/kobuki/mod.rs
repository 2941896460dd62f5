//! The Kobuki (TurtleBot 2) base over its serial protocol: the codec of its packets, a
//! streaming parser, the driver ([`Kobuki`]) and a probe. (An emulator written from the
//! protocol specification is in the `opros-cris-sim` crate.)

pub mod codec;
mod driver;
pub mod parser;
mod probe;

pub use driver::{Kobuki, KobukiConfig, KobukiStats, KobukiVersions, kobuki_geometry};
pub use probe::{KobukiProbeError, KobukiProbeReport, probe, probe_byte_link};
