//! ODrive motor controllers over CAN Simple (firmware 0.5 and 0.6): the protocol codec and a
//! differential base over two axes in closed-loop velocity control ([`OdriveBase`]). (An
//! ODrive simulator written from the protocol documentation is in the `opros-cris-sim` crate.)

mod base;
pub mod codec;
mod config;
mod probe;

pub use base::{AxisInfo, OdriveBase, OdriveStats};
pub use codec::{Firmware, MAX_NODE};
pub use config::OdriveConfig;
pub use probe::{AxisReport, OdriveProbeReport, probe};
