//! Classic CAN: the frame type, the slcan (Lawicel) ASCII codec and its streaming parser, and
//! the two buses a driver talks through: slcan over a serial tty ([`SlcanBus`]) and Linux
//! SocketCAN ([`SocketCanBus`]).
//!
//! Everything here is allocation-free per frame: [`CanFrame`] is a `Copy` value of 20 bytes,
//! the slcan parser works in a fixed buffer, and both buses send from and receive into fixed
//! buffers. A bus is non-blocking: [`CanBus::recv`] returns `Ok(None)` when nothing is there,
//! [`CanBus::send`] returns `Ok(false)` when the link cannot take a frame now (and counts it).

pub mod slcan;
mod slcan_bus;
pub mod slcan_parser;
mod socketcan_bus;

use std::fmt;

pub use slcan_bus::SlcanBus;
pub use slcan_parser::{SlcanParser, SlcanParserStats};
pub use socketcan_bus::SocketCanBus;

use crate::error::{DeviceError, LinkIoError, RejectedFrame};
use crate::link::Link;

/// The largest standard (11-bit) identifier.
pub const MAX_STANDARD_ID: u16 = 0x7FF;
/// The largest extended (29-bit) identifier.
pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;

/// A CAN identifier: standard (11 bit) or extended (29 bit).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CanId {
    /// An 11-bit identifier (0..=0x7FF).
    Standard(u16),
    /// A 29-bit identifier (0..=0x1FFF_FFFF).
    Extended(u32),
}

impl CanId {
    /// A standard identifier, if `id` fits in 11 bits.
    pub const fn standard(id: u16) -> Option<CanId> {
        if id <= MAX_STANDARD_ID {
            Some(CanId::Standard(id))
        } else {
            None
        }
    }

    /// An extended identifier, if `id` fits in 29 bits.
    pub const fn extended(id: u32) -> Option<CanId> {
        if id <= MAX_EXTENDED_ID {
            Some(CanId::Extended(id))
        } else {
            None
        }
    }

    /// The numeric identifier.
    pub const fn raw(self) -> u32 {
        match self {
            CanId::Standard(id) => id as u32,
            CanId::Extended(id) => id,
        }
    }

    /// Whether this is a 29-bit identifier.
    pub const fn is_extended(self) -> bool {
        matches!(self, CanId::Extended(_))
    }
}

impl fmt::Display for CanId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CanId::Standard(id) => write!(f, "{id:03X}"),
            CanId::Extended(id) => write!(f, "{id:08X}"),
        }
    }
}

/// Why a [`CanFrame`] cannot be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CanFrameError {
    /// More than 8 data bytes (classic CAN).
    TooLong {
        /// The length asked for.
        len: usize,
    },
    /// The identifier does not fit its format.
    IdOutOfRange {
        /// The identifier.
        id: u32,
        /// Whether it was meant as an extended identifier.
        extended: bool,
    },
}

impl fmt::Display for CanFrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CanFrameError::TooLong { len } => {
                write!(f, "{len} data bytes, a classic CAN frame has at most 8")
            }
            CanFrameError::IdOutOfRange {
                id,
                extended: false,
            } => {
                write!(f, "identifier 0x{id:X} does not fit 11 bits")
            }
            CanFrameError::IdOutOfRange { id, extended: true } => {
                write!(f, "identifier 0x{id:X} does not fit 29 bits")
            }
        }
    }
}

impl std::error::Error for CanFrameError {}

/// A classic CAN frame: identifier, data or remote request, 0 to 8 bytes. `Copy`, 20 bytes, no
/// heap. Displays like candump: `123#DEADBEEF`, `12345678#01`, `123#R2`.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: CanId,
    rtr: bool,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// A data frame with `data` (at most 8 bytes).
    pub fn new(id: CanId, data: &[u8]) -> Result<CanFrame, CanFrameError> {
        check_id(id)?;
        if data.len() > 8 {
            return Err(CanFrameError::TooLong { len: data.len() });
        }
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Ok(CanFrame {
            id,
            rtr: false,
            len: data.len() as u8,
            data: d,
        })
    }

    /// A data frame with a standard identifier; `None` if `id` or `data` is out of range.
    pub fn standard(id: u16, data: &[u8]) -> Option<CanFrame> {
        CanFrame::new(CanId::standard(id)?, data).ok()
    }

    /// A remote transmission request for `dlc` bytes (at most 8).
    pub fn remote(id: CanId, dlc: u8) -> Result<CanFrame, CanFrameError> {
        check_id(id)?;
        if dlc > 8 {
            return Err(CanFrameError::TooLong {
                len: usize::from(dlc),
            });
        }
        Ok(CanFrame {
            id,
            rtr: true,
            len: dlc,
            data: [0; 8],
        })
    }

    /// A standard data frame built by this crate from constants: the identifier is masked to
    /// 11 bits and at most 8 bytes are taken (callers stay within both; checked in debug).
    pub(crate) fn std(cob: u16, data: &[u8]) -> CanFrame {
        debug_assert!(cob <= MAX_STANDARD_ID && data.len() <= 8);
        let len = data.len().min(8);
        let mut d = [0u8; 8];
        d[..len].copy_from_slice(&data[..len]);
        CanFrame {
            id: CanId::Standard(cob & MAX_STANDARD_ID),
            rtr: false,
            len: len as u8,
            data: d,
        }
    }

    /// The identifier.
    pub const fn id(&self) -> CanId {
        self.id
    }

    /// The numeric identifier (11 or 29 bits).
    pub const fn raw_id(&self) -> u32 {
        self.id.raw()
    }

    /// Whether this is a remote transmission request.
    pub const fn is_remote(&self) -> bool {
        self.rtr
    }

    /// The data length code (0 to 8); for a remote frame the length requested.
    pub const fn dlc(&self) -> u8 {
        self.len
    }

    /// The data bytes (empty for a remote frame).
    pub fn data(&self) -> &[u8] {
        if self.rtr {
            &[]
        } else {
            &self.data[..usize::from(self.len)]
        }
    }
}

fn check_id(id: CanId) -> Result<(), CanFrameError> {
    match id {
        CanId::Standard(v) if v > MAX_STANDARD_ID => Err(CanFrameError::IdOutOfRange {
            id: u32::from(v),
            extended: false,
        }),
        CanId::Extended(v) if v > MAX_EXTENDED_ID => Err(CanFrameError::IdOutOfRange {
            id: v,
            extended: true,
        }),
        _ => Ok(()),
    }
}

impl fmt::Display for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}#", self.id)?;
        if self.rtr {
            return write!(f, "R{}", self.len);
        }
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "CanFrame({self})")
    }
}

/// Counters of a CAN bus, cumulative since it was opened (they survive `reopen`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CanStats {
    /// Bytes read from the link (slcan: ASCII bytes; SocketCAN: 16 per frame).
    pub bytes_received: u64,
    /// Bytes written to the link.
    pub bytes_sent: u64,
    /// CAN frames received.
    pub frames_received: u64,
    /// CAN frames handed to the link.
    pub frames_sent: u64,
    /// Frames not sent because the link could not take them (transmit queue or socket buffer
    /// full).
    pub tx_dropped: u64,
    /// slcan: complete lines that are not valid slcan messages.
    pub malformed: u64,
    /// slcan: lines cut short (longer than any slcan message, or the stream stopped inside one).
    pub truncated: u64,
    /// slcan: bytes skipped outside any line (line feeds, NUL).
    pub garbage_bytes: u64,
    /// slcan: every byte that was not part of a valid message.
    pub bytes_discarded: u64,
    /// slcan: bytes lost because the receive buffer was full.
    pub rx_overflow: u64,
    /// slcan: non-frame messages seen (acknowledgements, commands and answers of the peer).
    pub other_messages: u64,
    /// slcan: error answers (BEL, 0x07) of the adapter.
    pub adapter_errors: u64,
    /// SocketCAN: error frames reported by the controller (bus errors, error passive...).
    pub error_frames: u64,
    /// SocketCAN: bus-off events among the error frames.
    pub bus_off: u64,
    /// CAN FD frames received and dropped (classic CAN only).
    pub fd_frames_dropped: u64,
}

impl fmt::Display for CanStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "rx {} B / {} frames, tx {} B / {} frames, tx dropped {}, malformed {}, truncated {}, \
             garbage {} B, discarded {} B, rx overflow {} B, other messages {}, adapter errors {}, \
             error frames {}, bus off {}, fd dropped {}",
            self.bytes_received,
            self.frames_received,
            self.bytes_sent,
            self.frames_sent,
            self.tx_dropped,
            self.malformed,
            self.truncated,
            self.garbage_bytes,
            self.bytes_discarded,
            self.rx_overflow,
            self.other_messages,
            self.adapter_errors,
            self.error_frames,
            self.bus_off,
            self.fd_frames_dropped
        )
    }
}

/// A non-blocking CAN bus endpoint. Drivers are generic over it (an slcan adapter, a SocketCAN
/// interface, or an in-memory bus in tests).
pub trait CanBus: Send {
    /// Receives one frame if one has arrived; `Ok(None)` when none is there. Never blocks and
    /// allocates nothing.
    fn recv(&mut self) -> Result<Option<CanFrame>, LinkIoError>;

    /// Sends `frame`; `Ok(false)` if the link cannot take it now (counted as `tx_dropped`).
    /// Never blocks and allocates nothing.
    fn send(&mut self, frame: &CanFrame) -> Result<bool, LinkIoError>;

    /// Pushes out whatever the bus still holds for sending (slcan: its transmit queue).
    fn flush(&mut self) -> Result<(), LinkIoError> {
        Ok(())
    }

    /// Bytes or frames still waiting to go out (slcan: its transmit queue).
    fn tx_pending(&self) -> usize {
        0
    }

    /// Drops a partly received message when nothing arrived for a while (slcan; counted as
    /// truncated). The driver calls it after a gap with no byte.
    fn flush_partial(&mut self) {}

    /// Closes and opens the bus again (after it was lost). Cold path.
    fn reopen(&mut self) -> Result<(), DeviceError>;

    /// The link string, for errors.
    fn name(&self) -> &str;

    /// The counters.
    fn stats(&self) -> CanStats;

    /// The last message the bus dropped, for fault reports (slcan: the line).
    fn last_rejected(&self) -> Option<RejectedFrame> {
        None
    }
}

impl<B: CanBus + ?Sized> CanBus for Box<B> {
    fn recv(&mut self) -> Result<Option<CanFrame>, LinkIoError> {
        (**self).recv()
    }
    fn send(&mut self, frame: &CanFrame) -> Result<bool, LinkIoError> {
        (**self).send(frame)
    }
    fn flush(&mut self) -> Result<(), LinkIoError> {
        (**self).flush()
    }
    fn tx_pending(&self) -> usize {
        (**self).tx_pending()
    }
    fn flush_partial(&mut self) {
        (**self).flush_partial()
    }
    fn reopen(&mut self) -> Result<(), DeviceError> {
        (**self).reopen()
    }
    fn name(&self) -> &str {
        (**self).name()
    }
    fn stats(&self) -> CanStats {
        (**self).stats()
    }
    fn last_rejected(&self) -> Option<RejectedFrame> {
        (**self).last_rejected()
    }
}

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
    fn frames_check_their_ranges_and_display_like_candump() {
        let f = CanFrame::new(CanId::Standard(0x123), &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
        assert_eq!(f.to_string(), "123#DEADBEEF");
        assert_eq!(f.data(), &[0xDE, 0xAD, 0xBE, 0xEF]);
        assert_eq!((f.dlc(), f.raw_id(), f.is_remote()), (4, 0x123, false));
        let e = CanFrame::new(CanId::Extended(0x1234_5678), &[1]).unwrap();
        assert_eq!(e.to_string(), "12345678#01");
        assert!(e.id().is_extended());
        let r = CanFrame::remote(CanId::Standard(0x7FF), 2).unwrap();
        assert_eq!(r.to_string(), "7FF#R2");
        assert!(r.data().is_empty());
        assert_eq!(
            CanFrame::new(CanId::Standard(0x800), &[]),
            Err(CanFrameError::IdOutOfRange {
                id: 0x800,
                extended: false
            })
        );
        assert_eq!(
            CanFrame::new(CanId::Extended(0x2000_0000), &[])
                .unwrap_err()
                .to_string(),
            "identifier 0x20000000 does not fit 29 bits"
        );
        assert_eq!(
            CanFrame::new(CanId::Standard(1), &[0; 9]),
            Err(CanFrameError::TooLong { len: 9 })
        );
        assert!(CanFrame::remote(CanId::Standard(1), 9).is_err());
        assert_eq!(
            CanFrame::standard(0x700, &[5]).unwrap().to_string(),
            "700#05"
        );
        assert!(CanFrame::standard(0x800, &[]).is_none());
        assert_eq!(std::mem::size_of::<CanFrame>(), 20);
    }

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
