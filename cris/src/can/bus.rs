//! The non-blocking CAN bus endpoint that drivers are generic over, and its counters.

use std::fmt;

use crate::can::frame::CanFrame;
use crate::error::{DeviceError, LinkIoError, RejectedFrame};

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
