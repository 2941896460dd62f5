//! The bring-up probe: what answers on a serial link, or exactly why nothing does.

use std::time::{Duration, Instant};

use crate::byte_link::ByteLink;
use crate::create2::codec::{self, OiMode};
use crate::create2::parser::{ParserStats, StreamLayout, StreamParser};
use crate::error::{DeviceError, HexBytes, LinkIoError};
use crate::link::Link;
use crate::serial::SerialPort;

/// The packets the probe streams: bumps, voltage, current, charge, capacity, OI mode.
pub const PROBE_STREAM: [u8; 6] = [7, 22, 23, 25, 26, 35];

/// What answered a probe.
#[derive(Clone, Debug, PartialEq)]
pub struct ProbeReport {
    /// The link string.
    pub device: String,
    /// The OI mode the robot reported.
    pub mode: OiMode,
    /// Whether the robot had to be woken with Start (it did not stream before).
    pub woken_with_start: bool,
    /// Battery voltage \[V\].
    pub voltage: f64,
    /// Battery current \[A\], negative discharging.
    pub current: f64,
    /// Battery charge \[Ah\].
    pub charge: f64,
    /// Battery capacity \[Ah\].
    pub capacity: f64,
    /// Valid frames received.
    pub frames: u64,
    /// Parser counters during the probe.
    pub stats: ParserStats,
}

impl std::fmt::Display for ProbeReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let pct = if self.capacity > 0.0 {
            100.0 * self.charge / self.capacity
        } else {
            0.0
        };
        write!(
            f,
            "{}: iRobot Create 2 OI answers: mode {}{}, battery {:.2} V {:+.2} A, charge {:.3}/{:.3} Ah ({pct:.0} %), {} valid frames, {} dropped, {} garbage bytes",
            self.device,
            self.mode,
            if self.woken_with_start {
                " (woken with Start)"
            } else {
                ""
            },
            self.voltage,
            self.current,
            self.charge,
            self.capacity,
            self.frames,
            self.stats.bad_checksum + self.stats.truncated + self.stats.malformed,
            self.stats.garbage_bytes
        )
    }
}

/// Why nothing answered a probe.
#[derive(Debug, thiserror::Error)]
pub enum ProbeError {
    /// The device could not be opened or configured (no such device, permission, not a tty).
    #[error(transparent)]
    Open(#[from] DeviceError),
    /// The device opened but no byte came back.
    #[error(
        "{device}: opened, but no byte arrived within {timeout:?} after Stream and Start: the robot is off or asleep, or this is not its OI port"
    )]
    NoBytes {
        /// The link string.
        device: String,
        /// How long the probe waited.
        timeout: Duration,
    },
    /// Bytes came back, none of them a valid frame.
    #[error(
        "{device}: {bytes} bytes arrived within {timeout:?} but no valid OI frame (garbage only: {bad_checksum} bad checksum, {truncated} truncated, {malformed} malformed, {garbage} garbage bytes; wrong baud rate or not a Create?); first bytes: {sample}"
    )]
    GarbageOnly {
        /// The link string.
        device: String,
        /// How long the probe waited.
        timeout: Duration,
        /// Bytes received.
        bytes: u64,
        /// Candidate frames with a wrong checksum.
        bad_checksum: u64,
        /// Truncated candidates.
        truncated: u64,
        /// Malformed candidates.
        malformed: u64,
        /// Bytes outside any frame.
        garbage: u64,
        /// The first bytes received.
        sample: HexBytes,
    },
    /// Bytes came back but the frame did not complete in time.
    #[error(
        "{device}: {bytes} bytes arrived but no complete frame within {timeout:?}; first bytes: {sample}"
    )]
    Timeout {
        /// The link string.
        device: String,
        /// How long the probe waited.
        timeout: Duration,
        /// Bytes received.
        bytes: u64,
        /// The first bytes received.
        sample: HexBytes,
    },
    /// Writing the probe commands failed.
    #[error("{device}: cannot write the probe commands: {error}")]
    Write {
        /// The link string.
        device: String,
        /// The failure.
        error: LinkIoError,
    },
    /// The link hung up during the probe.
    #[error("{device}: the link hung up during the probe: {error}")]
    Lost {
        /// The link string.
        device: String,
        /// The failure.
        error: LinkIoError,
    },
}

/// Opens `link` and asks what answers (see [`probe_byte_link`]).
pub fn probe(link: &Link, timeout: Duration) -> Result<ProbeReport, ProbeError> {
    let mut port = SerialPort::open(link)?;
    probe_byte_link(&mut port, timeout)
}

/// Asks the robot on `t` what it is: first streams [`PROBE_STREAM`] without waking it (so a
/// robot already in Safe or Full mode keeps its mode and reports it); if nothing valid arrives
/// within half the timeout, sends Start and asks again. On success pauses the stream. Blocks
/// for at most about `timeout`. Cold path.
pub fn probe_byte_link<L: ByteLink>(
    t: &mut L,
    timeout: Duration,
) -> Result<ProbeReport, ProbeError> {
    let device = t.name().to_owned();
    let layout = StreamLayout::new(&PROBE_STREAM).map_err(|e| DeviceError::Config {
        device: device.clone(),
        reason: format!("probe stream: {e}"),
    })?;
    let mut parser = StreamParser::new(Some(layout));
    let mut sample: Vec<u8> = Vec::new();
    let mut cmd = [0u8; 2 + PROBE_STREAM.len()];
    let n = codec::encode_stream(&mut cmd, &PROBE_STREAM).unwrap_or(0);
    let write_all = |t: &mut L, bytes: &[u8]| -> Result<(), ProbeError> {
        let mut off = 0;
        let deadline = Instant::now() + Duration::from_millis(200);
        while off < bytes.len() {
            let k = t.write(&bytes[off..]).map_err(|error| ProbeError::Write {
                device: t.name().to_owned(),
                error,
            })?;
            off += k;
            if k == 0 {
                if Instant::now() > deadline {
                    return Err(ProbeError::Write {
                        device: t.name().to_owned(),
                        error: LinkIoError::Os(nix::libc::EAGAIN),
                    });
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        Ok(())
    };
    let started = Instant::now();
    let half = timeout / 2;
    let mut woken = false;
    write_all(t, &cmd[..n])?;
    loop {
        let spare = parser.spare_mut();
        let k = t.read(spare).map_err(|error| ProbeError::Lost {
            device: device.clone(),
            error,
        })?;
        if k > 0 {
            if sample.len() < 32 {
                let take = k.min(32 - sample.len());
                sample.extend_from_slice(&spare[..take]);
            }
            parser.commit(k);
        }
        let mut report = None;
        while let Some(frame) = parser.next_frame() {
            let mut r = ProbeReport {
                device: device.clone(),
                mode: OiMode::Off,
                woken_with_start: woken,
                voltage: 0.0,
                current: 0.0,
                charge: 0.0,
                capacity: 0.0,
                frames: 0,
                stats: ParserStats::default(),
            };
            for p in frame.packets() {
                match codec::decode_sensor(p) {
                    codec::Sensor::Mode(m) => r.mode = OiMode::from_u8(m).unwrap_or(OiMode::Off),
                    codec::Sensor::Voltage(v) => r.voltage = f64::from(v) * 1e-3,
                    codec::Sensor::Current(c) => r.current = f64::from(c) * 1e-3,
                    codec::Sensor::Charge(c) => r.charge = f64::from(c) * 1e-3,
                    codec::Sensor::Capacity(c) => r.capacity = f64::from(c) * 1e-3,
                    _ => {}
                }
            }
            report = Some(r);
        }
        if let Some(mut r) = report {
            let mut pause = [0u8; 2];
            let _ = codec::encode_pause_resume(&mut pause, false);
            let _ = write_all(t, &pause);
            r.stats = parser.stats();
            r.frames = r.stats.frames_ok;
            return Ok(r);
        }
        let elapsed = started.elapsed();
        if !woken && elapsed >= half {
            woken = true;
            write_all(t, &[codec::opcode::START])?;
            std::thread::sleep(Duration::from_millis(20));
            write_all(t, &cmd[..n])?;
        }
        if elapsed >= timeout {
            break;
        }
        if k == 0 {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let s = parser.stats();
    if s.bytes_received == 0 {
        return Err(ProbeError::NoBytes { device, timeout });
    }
    let rejected = s.bad_checksum + s.truncated + s.malformed;
    if rejected == 0 && s.garbage_bytes == 0 {
        return Err(ProbeError::Timeout {
            device,
            timeout,
            bytes: s.bytes_received,
            sample: HexBytes(sample),
        });
    }
    Err(ProbeError::GarbageOnly {
        device,
        timeout,
        bytes: s.bytes_received,
        bad_checksum: s.bad_checksum,
        truncated: s.truncated,
        malformed: s.malformed,
        garbage: s.garbage_bytes,
        sample: HexBytes(sample),
    })
}
