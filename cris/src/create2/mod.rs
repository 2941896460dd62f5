//! The iRobot Create 2: Open Interface codec, stream parser, encoder odometry, the driver and a
//! bring-up probe. (The emulator of the robot is in the `opros-cris-sim` crate.)

pub mod codec;
mod driver;
pub mod odometry;
pub mod parser;
mod probe;

pub use codec::OiMode;
pub use driver::{ControlMode, Create2, Create2Config, DRIVER_STREAM};
pub use odometry::{EncoderGeometry, EncoderOdometry};
pub use parser::{ParserStats, StreamLayout, StreamParser};
pub use probe::{PROBE_STREAM, ProbeError, ProbeReport, probe, probe_byte_link};
