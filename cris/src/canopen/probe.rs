//! A bring-up probe of a CAN link: which CANopen nodes answer, or exactly why none does.

use std::fmt;
use std::time::{Duration, Instant};

use crate::can::{CanBus, CanFrame, CanStats, open_bus};
use crate::canopen::cob::{CanOpenFrame, NodeId, PROFILE_402, classify};
use crate::canopen::emcy::Emcy;
use crate::canopen::nmt::NmtState;
use crate::canopen::sdo::{
    SdoClient, SdoProgress, SdoResponse, decode_response, encode_upload_initiate,
};
use crate::error::{DeviceError, HexBytes, LinkIoError};
use crate::link::Link;
use crate::time::Timestamp;

/// One node that answered.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeReport {
    /// The node id.
    pub node: NodeId,
    /// The NMT state of its last heartbeat, if it sends them.
    pub state: Option<NmtState>,
    /// Heartbeats seen.
    pub heartbeats: u64,
    /// Object 0x1000 (device type), if it answered the SDO.
    pub device_type: Option<u32>,
    /// Object 0x1008 (manufacturer device name), if it has one.
    pub name: Option<String>,
    /// The last EMCY it sent.
    pub emcy: Option<Emcy>,
}

impl fmt::Display for NodeReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "node {}:", self.node)?;
        match self.state {
            Some(s) => write!(f, " {s} ({} heartbeats)", self.heartbeats)?,
            None => f.write_str(" no heartbeat")?,
        }
        match self.device_type {
            Some(t) if t & 0xFFFF == u32::from(PROFILE_402) => {
                write!(f, ", device type 0x{t:08X} (CiA 402 drive)")?
            }
            Some(t) => write!(f, ", device type 0x{t:08X} (profile {})", t & 0xFFFF)?,
            None => f.write_str(", no SDO answer")?,
        }
        if let Some(n) = &self.name {
            write!(f, ", name \"{n}\"")?;
        }
        if let Some(e) = &self.emcy {
            write!(f, ", last {e}")?;
        }
        Ok(())
    }
}

/// What answered.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProbeReport {
    /// The link string.
    pub device: String,
    /// The nodes, by id.
    pub nodes: Vec<NodeReport>,
    /// Bus counters during the probe.
    pub stats: CanStats,
}

impl fmt::Display for ProbeReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {} CANopen node{} answer{}",
            self.device,
            self.nodes.len(),
            if self.nodes.len() == 1 { "" } else { "s" },
            if self.nodes.len() == 1 { "s" } else { "" },
        )?;
        for n in &self.nodes {
            write!(f, "\n  {n}")?;
        }
        write!(
            f,
            "\n  {} frames received, {} malformed lines, {} adapter errors, {} error frames",
            self.stats.frames_received,
            self.stats.malformed + self.stats.truncated,
            self.stats.adapter_errors,
            self.stats.error_frames
        )
    }
}

/// Why no node answered.
#[derive(Debug, thiserror::Error)]
pub enum ProbeError {
    /// The link could not be opened (no such device or interface, permission, not a tty).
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
    /// Nothing at all arrived.
    #[error(
        "{device}: nothing arrived within {waited:?} (no adapter answer, no frame): is the adapter \
         or the bus powered, the bitrate right, a terminating resistor fitted?"
    )]
    Silent {
        /// The link string.
        device: String,
        /// How long the probe listened.
        waited: Duration,
    },
    /// The adapter answers but no CAN frame arrived.
    #[error(
        "{device}: the adapter answers ({answers} messages, {adapter_errors} of them errors) but \
         no CAN frame arrived: no node on the bus, or the wrong bitrate?"
    )]
    NoTraffic {
        /// The link string.
        device: String,
        /// slcan messages other than frames.
        answers: u64,
        /// Error answers (BEL) among them.
        adapter_errors: u64,
    },
    /// Bytes arrived but no valid slcan line (wrong serial baud rate, not an slcan adapter).
    #[error(
        "{device}: garbage only: {bytes} bytes, {malformed} malformed lines, no valid slcan message \
         (wrong baud rate or not an slcan adapter?); last dropped: {last}"
    )]
    Garbage {
        /// The link string.
        device: String,
        /// Bytes received.
        bytes: u64,
        /// Lines that did not decode.
        malformed: u64,
        /// The last dropped line.
        last: HexBytes,
    },
    /// CAN traffic, but no ODrive axis sent a heartbeat.
    #[error(
        "{device}: {frames} CAN frames but no ODrive heartbeat (CAN Simple command 0x01, 8 bytes)"
    )]
    NoAxis {
        /// The link string.
        device: String,
        /// Frames received.
        frames: u64,
    },
    /// CAN traffic, but no CANopen node answered the SDO scan or sent a heartbeat.
    #[error(
        "{device}: {frames} CAN frames but no CANopen node answered (SDO 0x1000 to nodes 1..127) \
         or sent a heartbeat"
    )]
    NoNode {
        /// The link string.
        device: String,
        /// Frames received.
        frames: u64,
    },
}

#[derive(Clone, Debug, Default)]
struct Seen {
    state: Option<NmtState>,
    heartbeats: u64,
    device_type: Option<u32>,
    emcy: Option<Emcy>,
}

fn note(seen: &mut [Seen; 128], frame: &CanFrame) {
    match classify(frame) {
        CanOpenFrame::Heartbeat(n) => {
            let s = &mut seen[usize::from(n.get())];
            s.heartbeats += 1;
            s.state = frame.data().first().and_then(|b| NmtState::from_code(*b));
        }
        CanOpenFrame::Emcy(n) => {
            if let Ok(e) = Emcy::decode(frame) {
                seen[usize::from(n.get())].emcy = Some(e);
            }
        }
        CanOpenFrame::SdoResponse(n) => {
            if let Ok(SdoResponse::UploadExpedited {
                index: 0x1000,
                sub: 0,
                data,
            }) = decode_response(frame)
            {
                let d = data.as_slice();
                let mut b = [0u8; 4];
                b[..d.len()].copy_from_slice(d);
                seen[usize::from(n.get())].device_type = Some(u32::from_le_bytes(b));
            }
        }
        _ => {}
    }
}

fn listen(bus: &mut dyn CanBus, seen: &mut [Seen; 128], until: Instant) -> Result<(), LinkIoError> {
    while Instant::now() < until {
        match bus.recv()? {
            Some(f) => note(seen, &f),
            None => {
                bus.flush()?;
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
    Ok(())
}

/// Why nothing answered on a CAN link, from the bus counters: `frames_but_none` when frames
/// came but none of the kind looked for.
pub(crate) fn nothing_answered(
    device: String,
    stats: &CanStats,
    start: Instant,
    last_rejected: Option<crate::error::RejectedFrame>,
    frames_but_none: impl FnOnce(String, u64) -> ProbeError,
) -> ProbeError {
    if stats.frames_received > 0 {
        frames_but_none(device, stats.frames_received)
    } else if stats.other_messages > 0 {
        ProbeError::NoTraffic {
            device,
            answers: stats.other_messages,
            adapter_errors: stats.adapter_errors,
        }
    } else if stats.bytes_received == 0 {
        ProbeError::Silent {
            device,
            waited: start.elapsed(),
        }
    } else {
        ProbeError::Garbage {
            device,
            bytes: stats.bytes_received,
            malformed: stats.malformed + stats.truncated,
            last: HexBytes(
                last_rejected
                    .map(|r| r.bytes().to_vec())
                    .unwrap_or_default(),
            ),
        }
    }
}

/// Reads the device name (0x1008) of `node`, if it has one.
fn read_name(bus: &mut dyn CanBus, node: NodeId, seen: &mut [Seen; 128]) -> Option<String> {
    let mut c = SdoClient::new(node, Duration::from_millis(200));
    let f = c.upload(0x1008, 0, Timestamp::now()).ok()?;
    bus.send(&f).ok()?;
    let give_up = Instant::now() + Duration::from_millis(500);
    while Instant::now() < give_up {
        let Some(frame) = bus.recv().ok()? else {
            let _ = bus.flush();
            if let Some(SdoProgress::Failed { abort, .. }) = c.poll(Timestamp::now()) {
                if let Some(a) = abort {
                    let _ = bus.send(&a);
                }
                return None;
            }
            std::thread::sleep(Duration::from_millis(1));
            continue;
        };
        if classify(&frame) != CanOpenFrame::SdoResponse(node) {
            note(seen, &frame);
            continue;
        }
        match c.on_response(&frame, Timestamp::now()) {
            SdoProgress::Send(next) => {
                bus.send(&next).ok()?;
            }
            SdoProgress::Done => {
                let d = c.data();
                let end = d.iter().position(|&b| b == 0).unwrap_or(d.len());
                return Some(String::from_utf8_lossy(&d[..end]).trim().to_owned());
            }
            SdoProgress::Failed { abort, .. } => {
                if let Some(a) = abort {
                    let _ = bus.send(&a);
                }
                return None;
            }
            SdoProgress::Ignored => {}
        }
    }
    None
}

/// Probes a CAN link: listens for heartbeats, asks every node id 1..=127 for its device type
/// (SDO upload of 0x1000), reads the device name (0x1008) of each node that answered, and
/// reports them; or says exactly why nothing answered. `bitrate` applies to slcan adapters.
/// Cold path; takes about `timeout`.
///
/// The SDO scan is a master's action: do not probe a bus where another master is running
/// transfers.
pub fn probe(link: &Link, bitrate: u32, timeout: Duration) -> Result<ProbeReport, ProbeError> {
    let mut bus = open_bus(link, bitrate)?;
    let device = bus.name().to_owned();
    let link_err = |error| ProbeError::Link {
        device: device.clone(),
        error,
    };
    let start = Instant::now();
    let mut seen: [Seen; 128] = std::array::from_fn(|_| Seen::default());
    // Let the adapter settle and producers show themselves.
    listen(&mut *bus, &mut seen, start + timeout / 3).map_err(link_err)?;
    for id in 1..=127u8 {
        let Some(node) = NodeId::new(id) else {
            continue;
        };
        let f = encode_upload_initiate(node, 0x1000, 0);
        let retry_until = Instant::now() + Duration::from_millis(50);
        while !bus.send(&f).map_err(link_err)? && Instant::now() < retry_until {
            bus.flush().map_err(link_err)?;
            listen(
                &mut *bus,
                &mut seen,
                Instant::now() + Duration::from_millis(1),
            )
            .map_err(link_err)?;
        }
        if let Some(fr) = bus.recv().map_err(link_err)? {
            note(&mut seen, &fr);
        }
    }
    listen(&mut *bus, &mut seen, start + timeout * 2 / 3).map_err(link_err)?;
    let mut nodes = Vec::new();
    for id in 1..=127u8 {
        let s = seen[usize::from(id)].clone();
        if s.heartbeats == 0 && s.device_type.is_none() {
            continue;
        }
        let Some(node) = NodeId::new(id) else {
            continue;
        };
        let name = if s.device_type.is_some() {
            read_name(&mut *bus, node, &mut seen)
        } else {
            None
        };
        let s = seen[usize::from(id)].clone();
        nodes.push(NodeReport {
            node,
            state: s.state,
            heartbeats: s.heartbeats,
            device_type: s.device_type,
            name,
            emcy: s.emcy,
        });
    }
    let stats = bus.stats();
    if nodes.is_empty() {
        let last = bus.last_rejected();
        return Err(nothing_answered(
            device,
            &stats,
            start,
            last,
            |device, frames| ProbeError::NoNode { device, frames },
        ));
    }
    Ok(ProbeReport {
        device,
        nodes,
        stats,
    })
}
