//! Classic CAN: the frame type, the slcan (Lawicel) ASCII codec and its streaming parser, and
//! the two buses a driver talks through: slcan over a serial tty ([`SlcanBus`]) and Linux
//! SocketCAN ([`SocketCanBus`]).
//!
//! Everything here is allocation-free per frame: [`CanFrame`] is a `Copy` value of 20 bytes,
//! the slcan parser works in a fixed buffer, and both buses send from and receive into fixed
//! buffers. A bus is non-blocking: [`CanBus::recv`] returns `Ok(None)` when nothing is there,
//! [`CanBus::send`] returns `Ok(false)` when the link cannot take a frame now (and counts it).

pub(crate) mod bus;
pub(crate) mod frame;
pub mod slcan;
mod slcan_bus;
pub mod slcan_parser;
mod socketcan_bus;

pub use bus::{CanBus, CanStats};
pub use frame::{CanFrame, CanFrameError, CanId, MAX_EXTENDED_ID, MAX_STANDARD_ID};
pub use slcan_bus::SlcanBus;
pub use slcan_parser::{SlcanParser, SlcanParserStats};
pub use socketcan_bus::SocketCanBus;

use crate::error::DeviceError;
use crate::link::Link;

/// The default CAN bitrate of an slcan link \[bit/s\] (the usual CANopen drive setting).
pub const DEFAULT_BITRATE: u32 = 1_000_000;

/// Opens the CAN bus of a `slcan:` or `socketcan:` link. `bitrate` applies to slcan adapters
/// (a SocketCAN interface is configured by the system, e.g. `ip link set can0 type can bitrate
/// 1000000`). Cold path.
pub fn open_bus(link: &Link, bitrate: u32) -> Result<Box<dyn CanBus>, DeviceError> {
    match link {
        Link::Slcan { .. } => Ok(Box::new(SlcanBus::open(link, bitrate)?)),
        Link::SocketCan { interface } => Ok(Box::new(SocketCanBus::open(interface)?)),
        other => Err(DeviceError::Config {
            device: other.to_string(),
            reason: "not a CAN link (expected `slcan:<path>[@baud]` or `socketcan:<interface>`)"
                .into(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_bus_refuses_non_can_links() {
        let e = open_bus(
            &Link::parse("serial:/dev/ttyUSB0").unwrap(),
            DEFAULT_BITRATE,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("not a CAN link"), "{e}");
    }
}
