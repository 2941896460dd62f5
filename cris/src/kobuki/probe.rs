//! The bring-up probe of a Kobuki: what answers on a serial link, or exactly why nothing does.

use std::fmt;
use std::time::{Duration, Instant};

use crate::byte_link::ByteLink;
use crate::error::{DeviceError, HexBytes, LinkIoError};
use crate::kobuki::codec::{BasicSensorData, encode_request_extra, extra, feedback, sub_payloads};
use crate::kobuki::parser::{PacketParser, PacketParserStats};
use crate::link::Link;
use crate::serial::SerialPort;

/// What answered a probe.
#[derive(Clone, Debug, PartialEq)]
pub struct KobukiProbeReport {
    /// The link string.
    pub device: String,
    /// The last basic sensor data.
    pub basic: BasicSensorData,
    /// Hardware version (major, minor, patch), if it answered Request Extra.
    pub hardware: Option<(u8, u8, u8)>,
    /// Firmware version (major, minor, patch), if it answered.
    pub firmware: Option<(u8, u8, u8)>,
    /// Valid packets received.
    pub packets: u64,
    /// Parser counters during the probe.
    pub stats: PacketParserStats,
}

impl fmt::Display for KobukiProbeReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = |v: Option<(u8, u8, u8)>| {
            v.map_or_else(|| "?".to_owned(), |(a, b, c)| format!("{a}.{b}.{c}"))
        };
        let b = &self.basic;
        write!(
            f,
            "{}: Kobuki answers: firmware {}, hardware {}, battery {:.1} V, charger {}, bumper \
             0x{:02X}, wheel drop 0x{:02X}, cliff 0x{:02X}, {} valid packets, {} dropped, {} \
             garbage bytes",
            self.device,
            v(self.firmware),
            v(self.hardware),
            f64::from(b.battery) * 0.1,
            match b.charger {
                0 => "discharging",
                2 => "docking, charged",
                6 => "docking, charging",
                18 => "adapter, charged",
                22 => "adapter, charging",
                _ => "(unknown state)",
            },
            b.bumper,
            b.wheel_drop,
            b.cliff,
            self.packets,
            self.stats.bad_checksum + self.stats.truncated + self.stats.malformed,
            self.stats.garbage_bytes
        )
    }
}

/// Why nothing answered a probe.
#[derive(Debug, thiserror::Error)]
pub enum KobukiProbeError {
    /// The device could not be opened or configured.
    #[error(transparent)]
    Open(#[from] DeviceError),
    /// Reading or writing failed.
    #[error("{device}: {error}")]
    Link {
        /// The link string.
        device: String,
        /// The failure.
        error: LinkIoError,
    },
    /// No byte arrived.
    #[error(
        "{device}: opened, but no byte arrived within {timeout:?}: the Kobuki streams 50 packets a \
         second from power-on, so it is off, or this is not its port"
    )]
    NoBytes {
        /// The link string.
        device: String,
        /// How long the probe waited.
        timeout: Duration,
    },
    /// Bytes but no valid packet.
    #[error(
        "{device}: {bytes} bytes but no valid Kobuki packet ({dropped} dropped, {garbage} garbage \
         bytes: wrong baud rate, or not a Kobuki?); first bytes: {first}"
    )]
    Garbage {
        /// The link string.
        device: String,
        /// Bytes received.
        bytes: u64,
        /// Candidates dropped.
        dropped: u64,
        /// Garbage bytes.
        garbage: u64,
        /// The first bytes received (at most 16).
        first: HexBytes,
    },
    /// Packets, but none with basic sensor data.
    #[error("{device}: {packets} valid packets but no basic sensor data (sub-payload 1)")]
    NoSensorData {
        /// The link string.
        device: String,
        /// Valid packets.
        packets: u64,
    },
}

/// Probes a serial link for a Kobuki: listens for its feedback, sends Request Extra (versions)
/// and reports; sends no motion command. Cold path; takes about `timeout`.
pub fn probe(link: &Link, timeout: Duration) -> Result<KobukiProbeReport, KobukiProbeError> {
    let mut port = SerialPort::open(link)?;
    probe_byte_link(&mut port, timeout)
}

/// [`probe`] over any byte link.
pub fn probe_byte_link(
    link: &mut impl ByteLink,
    timeout: Duration,
) -> Result<KobukiProbeReport, KobukiProbeError> {
    let device = link.name().to_owned();
    let err = |error| KobukiProbeError::Link {
        device: device.clone(),
        error,
    };
    let req = encode_request_extra(extra::HARDWARE_VERSION | extra::FIRMWARE_VERSION);
    let mut sent = 0;
    while sent < req.len() {
        let n = link.write(&req[sent..]).map_err(err)?;
        if n == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
        sent += n;
    }
    let mut parser = PacketParser::new();
    let mut first = Vec::new();
    let (mut basic, mut hardware, mut firmware) = (None, None, None);
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        let spare = parser.spare_mut();
        let n = link.read(spare).map_err(err)?;
        if n == 0 {
            std::thread::sleep(Duration::from_millis(2));
            continue;
        }
        if first.len() < 16 {
            let take = n.min(16 - first.len());
            first.extend_from_slice(&spare[..take]);
        }
        parser.commit(n);
        while let Some(p) = parser.next_packet() {
            for (id, data) in sub_payloads(p.payload()) {
                match (id, data) {
                    (feedback::BASIC_SENSOR_DATA, d) => {
                        basic = BasicSensorData::decode(d).or(basic);
                    }
                    (feedback::HARDWARE_VERSION, [p, mi, ma, _]) => hardware = Some((*ma, *mi, *p)),
                    (feedback::FIRMWARE_VERSION, [p, mi, ma, _]) => firmware = Some((*ma, *mi, *p)),
                    _ => {}
                }
            }
        }
        if basic.is_some() && hardware.is_some() && firmware.is_some() {
            break;
        }
    }
    let stats = parser.stats();
    match basic {
        Some(basic) => Ok(KobukiProbeReport {
            device,
            basic,
            hardware,
            firmware,
            packets: stats.packets_ok,
            stats,
        }),
        None if stats.bytes_received == 0 => Err(KobukiProbeError::NoBytes { device, timeout }),
        None if stats.packets_ok == 0 => Err(KobukiProbeError::Garbage {
            device,
            bytes: stats.bytes_received,
            dropped: stats.bad_checksum + stats.truncated + stats.malformed,
            garbage: stats.garbage_bytes,
            first: HexBytes(first),
        }),
        None => Err(KobukiProbeError::NoSensorData {
            device,
            packets: stats.packets_ok,
        }),
    }
}
