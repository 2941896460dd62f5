//! CAN over an slcan (Lawicel) adapter on a serial tty.

use crate::byte_link::ByteLink;
use crate::can::bus::{CanBus, CanStats};
use crate::can::frame::CanFrame;
use crate::can::slcan::{self, Bitrate, MAX_LINE, SlcanMessage};
use crate::can::slcan_parser::SlcanParser;
use crate::error::{DeviceError, LinkIoError, RejectedFrame};
use crate::link::Link;
use crate::serial::SerialPort;

/// Size of the transmit queue: about 40 full-length lines.
pub const TX_QUEUE: usize = 1024;

/// Reads per [`CanBus::recv`] call at most this many times before reporting "nothing now".
const MAX_READS_PER_RECV: usize = 4;

/// A CAN bus through an slcan adapter: ASCII lines over a [`ByteLink`] (a tty, or a pty
/// in tests).
///
/// Opening sends `C\r` (close, in case the adapter was left open), `Sn\r` (the bitrate) and
/// `O\r` (open); the adapter's answers (`\r`, or BEL when it refuses, e.g. `C` on a closed
/// channel) are counted, not waited for. Frames go out as `t`/`T`/`r`/`R` lines through a
/// fixed transmit queue of 1 KiB; what does not fit is dropped and counted.
/// Received lines go through an [`SlcanParser`]; non-frame messages (answers, and the commands
/// of a second host on a null-modem cable) are counted as `other_messages`.
#[derive(Debug)]
pub struct SlcanBus<L: ByteLink = SerialPort> {
    link: L,
    name: String,
    bitrate: Bitrate,
    parser: SlcanParser,
    tx: [u8; TX_QUEUE],
    tx_len: usize,
    stats: CanStats,
}

impl SlcanBus<SerialPort> {
    /// Opens the adapter of an `slcan:` link and sets it to `bitrate` bit/s (one of the `Sn`
    /// bitrates: 10k, 20k, 50k, 100k, 125k, 250k, 500k, 800k, 1M, 83.3k). Cold path.
    pub fn open(link: &Link, bitrate: u32) -> Result<Self, DeviceError> {
        let Link::Slcan { path, baud } = link else {
            return Err(DeviceError::Config {
                device: link.to_string(),
                reason: "not an slcan link".into(),
            });
        };
        let name = link.to_string();
        let rate = check_bitrate(&name, bitrate)?;
        let port = SerialPort::open_named(path, *baud, name.clone())?;
        let mut bus = SlcanBus::with_byte_link_named(port, rate, name);
        bus.send_open_sequence()
            .map_err(|error| DeviceError::Write {
                device: bus.name.clone(),
                error,
            })?;
        Ok(bus)
    }
}

fn check_bitrate(name: &str, bitrate: u32) -> Result<Bitrate, DeviceError> {
    Bitrate::from_bps(bitrate).ok_or_else(|| DeviceError::Config {
        device: name.to_owned(),
        reason: format!(
            "CAN bitrate {bitrate} bit/s is not an slcan bitrate (10000, 20000, 50000, 100000, \
             125000, 250000, 500000, 800000, 1000000, 83300)"
        ),
    })
}

/// The serial port names itself `serial:...`; errors of this bus name the `slcan:` link.
fn rename(e: DeviceError, name: &str) -> DeviceError {
    match e {
        DeviceError::Open { cause, .. } => DeviceError::Open {
            device: name.to_owned(),
            cause,
        },
        DeviceError::Configure { cause, .. } => DeviceError::Configure {
            device: name.to_owned(),
            cause,
        },
        other => other,
    }
}

impl<L: ByteLink> SlcanBus<L> {
    /// An slcan bus over any byte link; sends the open sequence (`C`, `Sn`, `O`).
    pub fn with_byte_link(link: L, bitrate: u32) -> Result<Self, DeviceError> {
        let name = link.name().to_owned();
        let rate = check_bitrate(&name, bitrate)?;
        let mut bus = SlcanBus::with_byte_link_named(link, rate, name);
        bus.send_open_sequence()
            .map_err(|error| DeviceError::Write {
                device: bus.name.clone(),
                error,
            })?;
        Ok(bus)
    }

    fn with_byte_link_named(link: L, bitrate: Bitrate, name: String) -> Self {
        SlcanBus {
            link,
            name,
            bitrate,
            parser: SlcanParser::new(),
            tx: [0; TX_QUEUE],
            tx_len: 0,
            stats: CanStats::default(),
        }
    }

    fn send_open_sequence(&mut self) -> Result<(), LinkIoError> {
        self.tx_len = 0;
        for msg in [
            SlcanMessage::Close,
            SlcanMessage::SetBitrate(self.bitrate),
            SlcanMessage::Open,
        ] {
            self.queue_message(&msg);
        }
        self.flush_tx()
    }

    /// Sends the close command (`C\r`): the adapter leaves the bus. Cold path.
    pub fn close_channel(&mut self) -> Result<(), LinkIoError> {
        self.queue_message(&SlcanMessage::Close);
        self.flush_tx()
    }

    fn queue_message(&mut self, msg: &SlcanMessage) -> bool {
        let mut line = [0u8; MAX_LINE];
        let Ok(n) = slcan::encode(msg, &mut line) else {
            return false;
        };
        if self.tx_len + n > TX_QUEUE {
            return false;
        }
        self.tx[self.tx_len..self.tx_len + n].copy_from_slice(&line[..n]);
        self.tx_len += n;
        true
    }

    fn flush_tx(&mut self) -> Result<(), LinkIoError> {
        let mut sent = 0;
        while sent < self.tx_len {
            let n = self.link.write(&self.tx[sent..self.tx_len])?;
            if n == 0 {
                break;
            }
            sent += n;
        }
        self.tx.copy_within(sent..self.tx_len, 0);
        self.tx_len -= sent;
        self.stats.bytes_sent += sent as u64;
        Ok(())
    }

    /// The parser (its counters and last dropped line).
    pub fn parser(&self) -> &SlcanParser {
        &self.parser
    }

    /// The byte link.
    pub fn byte_link(&self) -> &L {
        &self.link
    }

    /// The byte link, mutably.
    pub fn byte_link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    /// Bytes waiting in the transmit queue.
    pub fn tx_pending(&self) -> usize {
        self.tx_len
    }
}

impl<L: ByteLink> CanBus for SlcanBus<L> {
    fn recv(&mut self) -> Result<Option<CanFrame>, LinkIoError> {
        let mut reads = 0;
        loop {
            while let Some(msg) = self.parser.next_message() {
                match msg {
                    SlcanMessage::Frame { frame, .. } => {
                        self.stats.frames_received += 1;
                        return Ok(Some(frame));
                    }
                    SlcanMessage::Error => {
                        self.stats.adapter_errors += 1;
                        self.stats.other_messages += 1;
                    }
                    _ => self.stats.other_messages += 1,
                }
            }
            if reads == MAX_READS_PER_RECV {
                return Ok(None);
            }
            reads += 1;
            let n = self.link.read(self.parser.spare_mut())?;
            if n == 0 {
                return Ok(None);
            }
            self.parser.commit(n);
        }
    }

    fn send(&mut self, frame: &CanFrame) -> Result<bool, LinkIoError> {
        let msg = SlcanMessage::Frame {
            frame: *frame,
            timestamp: None,
        };
        if !self.queue_message(&msg) {
            self.flush_tx()?;
            if !self.queue_message(&msg) {
                self.stats.tx_dropped += 1;
                return Ok(false);
            }
        }
        self.stats.frames_sent += 1;
        self.flush_tx()?;
        Ok(true)
    }

    fn flush(&mut self) -> Result<(), LinkIoError> {
        self.flush_tx()
    }

    fn tx_pending(&self) -> usize {
        self.tx_len
    }

    fn flush_partial(&mut self) {
        self.parser.flush_partial();
    }

    fn reopen(&mut self) -> Result<(), DeviceError> {
        self.link.reopen().map_err(|e| rename(e, &self.name))?;
        self.parser.discard_all();
        self.send_open_sequence()
            .map_err(|error| DeviceError::Write {
                device: self.name.clone(),
                error,
            })
    }

    fn name(&self) -> &str {
        &self.name
    }

    fn stats(&self) -> CanStats {
        let p = self.parser.stats();
        CanStats {
            bytes_received: p.bytes_received,
            malformed: p.malformed,
            truncated: p.truncated,
            garbage_bytes: p.garbage_bytes,
            bytes_discarded: p.bytes_discarded,
            rx_overflow: p.rx_overflow,
            fd_frames_dropped: p.fd_frames,
            ..self.stats
        }
    }

    fn last_rejected(&self) -> Option<RejectedFrame> {
        self.parser.last_rejected()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn pty_bus() -> (nix::pty::OpenptyResult, SlcanBus) {
        let pty = nix::pty::openpty(None, None).unwrap();
        let path = nix::unistd::ttyname(&pty.slave).unwrap();
        let link = Link::Slcan {
            path,
            baud: 115_200,
        };
        let bus = SlcanBus::open(&link, 1_000_000).unwrap();
        (pty, bus)
    }

    fn read_master(pty: &nix::pty::OpenptyResult) -> String {
        std::thread::sleep(Duration::from_millis(20));
        let mut buf = [0u8; 256];
        let n = nix::unistd::read(&pty.master, &mut buf).unwrap();
        String::from_utf8_lossy(&buf[..n]).into_owned()
    }

    #[test]
    fn opens_with_close_bitrate_open_and_exchanges_frames() {
        let (pty, mut bus) = pty_bus();
        assert_eq!(read_master(&pty), "C\rS8\rO\r");
        let f = CanFrame::standard(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
        assert_eq!(bus.send(&f), Ok(true));
        assert_eq!(read_master(&pty), "t1234DEADBEEF\r");
        assert_eq!(bus.recv(), Ok(None));
        nix::unistd::write(&pty.master, b"\x07\rt7021").unwrap();
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(bus.recv(), Ok(None), "a partial line waits");
        nix::unistd::write(&pty.master, b"05\rtXYZ\r").unwrap();
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(
            bus.recv(),
            Ok(Some(CanFrame::standard(0x702, &[5]).unwrap()))
        );
        assert_eq!(bus.recv(), Ok(None));
        let s = bus.stats();
        assert_eq!(
            (
                s.frames_sent,
                s.frames_received,
                s.adapter_errors,
                s.other_messages
            ),
            (1, 1, 1, 2)
        );
        assert_eq!(s.malformed, 1);
        assert_eq!(s.bytes_sent, 7 + 14);
        assert!(
            bus.last_rejected()
                .unwrap()
                .to_string()
                .contains("74 58 59 5A")
        );
        assert_eq!(
            bus.name(),
            format!("slcan:{}@115200", bus.byte_link().path().display())
        );
    }

    #[test]
    fn errors_name_the_slcan_link() {
        let e = SlcanBus::open(
            &Link::parse("slcan:/dev/no-such-adapter").unwrap(),
            1_000_000,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.starts_with("slcan:/dev/no-such-adapter@115200: cannot open: No such file"),
            "{e}"
        );
        let pty = nix::pty::openpty(None, None).unwrap();
        let path = nix::unistd::ttyname(&pty.slave).unwrap();
        let e = SlcanBus::open(
            &Link::Slcan {
                path,
                baud: 115_200,
            },
            42,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("CAN bitrate 42 bit/s is not an slcan bitrate"),
            "{e}"
        );
    }

    #[test]
    fn a_hang_up_is_reported() {
        let (pty, mut bus) = pty_bus();
        drop(pty.master);
        drop(pty.slave);
        assert_eq!(bus.recv(), Err(LinkIoError::Closed));
        assert!(bus.reopen().is_err());
    }
}
