//! A bring-up probe of a CAN link for ODrive axes: which nodes send CAN Simple heartbeats, in
//! which state and with which errors, or exactly why none does.

use std::fmt;
use std::time::{Duration, Instant};

use crate::can::{CanBus, CanFrame, CanId, CanStats, open_bus};
use crate::canopen::probe::{ProbeError, nothing_answered};
use crate::link::Link;
use crate::odrive::codec::{self, AxisErrors, Firmware, Heartbeat, MAX_NODE, axis_state_name, cmd};

/// One axis that sent heartbeats.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisReport {
    /// The CAN Simple node id.
    pub node: u8,
    /// Heartbeats seen.
    pub heartbeats: u64,
    /// The last heartbeat.
    pub heartbeat: Heartbeat,
    /// The last encoder estimate (position \[turns\], velocity \[turns/s\]), cyclic or answered.
    pub encoder: Option<(f32, f32)>,
    /// 0.6: the answer to Get_Version (protocol, hw major/minor/variant, fw major/minor/revision).
    pub version: Option<[u8; 7]>,
    /// The firmware the heartbeat was read as.
    pub firmware: Firmware,
}

impl fmt::Display for AxisReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let h = &self.heartbeat;
        write!(
            f,
            "axis {}: {} ({} heartbeats), error {}",
            self.node,
            axis_state_name(h.state),
            self.heartbeats,
            AxisErrors {
                bits: h.axis_error,
                fw: self.firmware
            }
        )?;
        if let Some((p, v)) = self.encoder {
            write!(f, ", position {p:.3} turns, velocity {v:.3} turns/s")?;
        }
        if let Some(v) = self.version {
            write!(
                f,
                ", firmware {}.{}.{}, hardware {}.{}.{}",
                v[4], v[5], v[6], v[1], v[2], v[3]
            )?;
        }
        Ok(())
    }
}

/// What answered.
#[derive(Clone, Debug, PartialEq)]
pub struct OdriveProbeReport {
    /// The link string.
    pub device: String,
    /// The axes, by node id.
    pub axes: Vec<AxisReport>,
    /// Bus counters during the probe.
    pub stats: CanStats,
}

impl fmt::Display for OdriveProbeReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {} ODrive axis{} answer{}",
            self.device,
            self.axes.len(),
            if self.axes.len() == 1 { "" } else { "es" },
            if self.axes.len() == 1 { "s" } else { "" },
        )?;
        for a in &self.axes {
            write!(f, "\n  {a}")?;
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

#[derive(Clone, Copy, Debug, Default)]
struct Seen {
    heartbeats: u64,
    heartbeat: Heartbeat,
    encoder: Option<(f32, f32)>,
    version: Option<[u8; 7]>,
}

fn note(seen: &mut [Seen; 64], f: &CanFrame, fw: Firmware) {
    let CanId::Standard(id) = f.id() else {
        return;
    };
    if f.is_remote() {
        return;
    }
    let (node, command) = codec::split_id(id);
    let s = &mut seen[usize::from(node)];
    match command {
        cmd::HEARTBEAT => {
            if let Ok(h) = Heartbeat::decode(f, fw) {
                s.heartbeats += 1;
                s.heartbeat = h;
            }
        }
        cmd::GET_ENCODER_ESTIMATES => {
            if let Ok(e) = codec::decode_encoder_estimates(f) {
                s.encoder = Some(e);
            }
        }
        cmd::GET_VERSION if fw == Firmware::V06 && f.data().len() == 8 => {
            let d = f.data();
            s.version = Some([d[0], d[1], d[2], d[3], d[4], d[5], d[6]]);
        }
        _ => {}
    }
}

fn listen(
    bus: &mut dyn CanBus,
    seen: &mut [Seen; 64],
    until: Instant,
    fw: Firmware,
) -> Result<(), crate::error::LinkIoError> {
    while Instant::now() < until {
        match bus.recv()? {
            Some(f) => note(seen, &f, fw),
            None => {
                bus.flush()?;
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
    Ok(())
}

/// Probes a CAN link for ODrive axes: listens for heartbeats (firmware `fw`'s layout), then
/// asks every axis heard for its encoder estimates and (0.6) its version by remote frame, and
/// reports them; or says exactly why nothing answered. Sends no command that moves or arms an
/// axis. Cold path; takes about `timeout`.
///
/// A CAN Simple heartbeat is any 8-byte frame with command 0x01; on a bus shared with CANopen
/// some CANopen frames look the same (an EMCY of node 1 is id 0x081: node 4, command 1).
pub fn probe(
    link: &Link,
    bitrate: u32,
    timeout: Duration,
    fw: Firmware,
) -> Result<OdriveProbeReport, ProbeError> {
    let mut bus = open_bus(link, bitrate)?;
    let device = bus.name().to_owned();
    let link_err = |error| ProbeError::Link {
        device: device.clone(),
        error,
    };
    let start = Instant::now();
    let mut seen = [Seen::default(); 64];
    listen(&mut *bus, &mut seen, start + timeout / 2, fw).map_err(link_err)?;
    for node in 0..=MAX_NODE {
        if seen[usize::from(node)].heartbeats == 0 {
            continue;
        }
        bus.send(&codec::request(node, cmd::GET_ENCODER_ESTIMATES))
            .map_err(link_err)?;
        if fw == Firmware::V06 {
            bus.send(&codec::request(node, cmd::GET_VERSION))
                .map_err(link_err)?;
        }
    }
    listen(&mut *bus, &mut seen, start + timeout, fw).map_err(link_err)?;
    let axes: Vec<AxisReport> = (0..=MAX_NODE)
        .filter_map(|node| {
            let s = seen[usize::from(node)];
            (s.heartbeats > 0).then_some(AxisReport {
                node,
                heartbeats: s.heartbeats,
                heartbeat: s.heartbeat,
                encoder: s.encoder,
                version: s.version,
                firmware: fw,
            })
        })
        .collect();
    let stats = bus.stats();
    if axes.is_empty() {
        let last = bus.last_rejected();
        return Err(nothing_answered(
            device,
            &stats,
            start,
            last,
            |device, frames| ProbeError::NoAxis { device, frames },
        ));
    }
    Ok(OdriveProbeReport {
        device,
        axes,
        stats,
    })
}
