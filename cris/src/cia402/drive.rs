//! What the base knows of each drive: its bring-up and enable stage, its last process data,
//! and the counters of the CANopen layer.

use std::fmt;

use crate::canopen::cob::NodeId;
use crate::canopen::emcy::Emcy;
use crate::canopen::heartbeat::HeartbeatConsumer;
use crate::canopen::nmt::NmtState;
use crate::canopen::sdo::SdoClient;
use crate::cia402::config::{Cia402Config, Side};
use crate::cia402::plan::{Plan, build_plan};
use crate::cia402::state::{State, command};
use crate::time::Timestamp;

pub(super) const NAME_MAX: usize = 32;

/// Counters of the CANopen layer, cumulative since the driver was opened.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Cia402Stats {
    /// SDO transfers completed.
    pub sdo_transfers: u64,
    /// SDO transfers aborted by a node.
    pub sdo_aborts: u64,
    /// SDO transfers that timed out.
    pub sdo_timeouts: u64,
    /// EMCY messages received (errors and resets).
    pub emcy: u64,
    /// Heartbeats received.
    pub heartbeats: u64,
    /// Heartbeat losses.
    pub heartbeat_lost: u64,
    /// TPDOs received.
    pub tpdos: u64,
    /// RPDOs sent.
    pub rpdos_sent: u64,
    /// NMT commands sent.
    pub nmt_sent: u64,
    /// Frames of other nodes or objects (not an error).
    pub frames_ignored: u64,
    /// CANopen frames of our nodes with the wrong length (SDO not 8 bytes, TPDO shorter than
    /// its mapping, heartbeat not 1 byte, EMCY not 8), or an undefined heartbeat state.
    pub bad_length: u64,
    /// Fault resets sent (controlword bit 7 rising).
    pub fault_resets: u64,
    /// Times both drives reached Operation enabled.
    pub enables: u64,
}

impl fmt::Display for Cia402Stats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "SDO {} done / {} aborted / {} timed out, EMCY {}, heartbeats {} (lost {}), TPDO {}, \
             RPDO sent {}, NMT sent {}, ignored frames {}, bad length {}, fault resets {}, enables {}",
            self.sdo_transfers,
            self.sdo_aborts,
            self.sdo_timeouts,
            self.emcy,
            self.heartbeats,
            self.heartbeat_lost,
            self.tpdos,
            self.rpdos_sent,
            self.nmt_sent,
            self.frames_ignored,
            self.bad_length,
            self.fault_resets,
            self.enables
        )
    }
}

/// The driver's view of one drive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriveInfo {
    /// The node id.
    pub node: NodeId,
    /// The wheel.
    pub side: Side,
    /// Object 0x1000 as read during the bring-up.
    pub device_type: Option<u32>,
    name: [u8; NAME_MAX],
    name_len: u8,
    /// The last statusword received.
    pub statusword: Option<u16>,
    /// The NMT state of the last heartbeat.
    pub nmt: Option<NmtState>,
    /// The last position actual value \[increments\].
    pub position: Option<i32>,
    /// The last velocity actual value \[increments/s\].
    pub velocity: i32,
    /// The target velocity last sent \[increments/s\].
    pub target: i32,
    /// The controlword last sent.
    pub controlword: u16,
    /// The last EMCY received.
    pub last_emcy: Option<Emcy>,
    /// Whether the drive is in Operation enabled and the driver commands it.
    pub enabled: bool,
}

impl DriveInfo {
    /// The drive's name (0x1008), if it has one.
    pub fn name(&self) -> Option<&str> {
        (self.name_len > 0)
            .then(|| std::str::from_utf8(&self.name[..usize::from(self.name_len)]).ok())
            .flatten()
    }

    /// The CiA 402 state of the last statusword.
    pub fn state(&self) -> Option<State> {
        self.statusword.and_then(State::from_statusword)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Stage {
    /// Running the SDO bring-up plan.
    Configuring,
    /// NMT started; walking the 402 state machine to Operation enabled.
    Enabling { since: Timestamp },
    /// Operation enabled: following the velocity command.
    Enabled,
    /// Shut down (Shutdown sent, NMT pre-operational).
    Released,
}

#[derive(Clone, Debug)]
pub(super) struct Drive {
    pub(super) id: NodeId,
    pub(super) side: Side,
    pub(super) inverted: bool,
    pub(super) sdo: SdoClient,
    pub(super) plan: Plan,
    pub(super) step: usize,
    pub(super) stage: Stage,
    pub(super) started_at: Timestamp,
    pub(super) hb: HeartbeatConsumer,
    pub(super) nmt_lost: Option<u8>,
    pub(super) statusword: Option<u16>,
    pub(super) position: Option<i32>,
    pub(super) velocity: i32,
    pub(super) tpdo_at: Timestamp,
    pub(super) cw: u16,
    pub(super) target: i32,
    pub(super) sent: Option<(u16, i32)>,
    pub(super) sent_at: Timestamp,
    pub(super) device_type: Option<u32>,
    pub(super) name: [u8; NAME_MAX],
    pub(super) name_len: u8,
    pub(super) last_emcy: Option<Emcy>,
}

impl Drive {
    pub(super) fn new(
        id: NodeId,
        side: Side,
        inverted: bool,
        cfg: &Cia402Config,
        now: Timestamp,
    ) -> Self {
        Drive {
            id,
            side,
            inverted,
            sdo: SdoClient::new(id, cfg.sdo_timeout),
            plan: build_plan(cfg, id),
            step: 0,
            stage: Stage::Configuring,
            started_at: now,
            hb: HeartbeatConsumer::new(cfg.heartbeat_timeout),
            nmt_lost: None,
            statusword: None,
            position: None,
            velocity: 0,
            tpdo_at: now,
            cw: command::DISABLE_VOLTAGE,
            target: 0,
            sent: None,
            sent_at: now,
            device_type: None,
            name: [0; NAME_MAX],
            name_len: 0,
            last_emcy: None,
        }
    }

    pub(super) fn restart(&mut self, now: Timestamp) {
        self.sdo.reset();
        self.step = 0;
        self.stage = Stage::Configuring;
        self.started_at = now;
        self.hb.reset();
        self.nmt_lost = None;
        self.statusword = None;
        self.position = None;
        self.velocity = 0;
        self.tpdo_at = now;
        self.cw = command::DISABLE_VOLTAGE;
        self.target = 0;
        self.sent = None;
        self.last_emcy = None;
    }

    pub(super) fn info(&self) -> DriveInfo {
        DriveInfo {
            node: self.id,
            side: self.side,
            device_type: self.device_type,
            name: self.name,
            name_len: self.name_len,
            statusword: self.statusword,
            nmt: self.hb.state(),
            position: self.position,
            velocity: self.velocity,
            target: self.target,
            controlword: self.cw,
            last_emcy: self.last_emcy,
            enabled: self.stage == Stage::Enabled,
        }
    }

    pub(super) fn sign(&self) -> f64 {
        if self.inverted { -1.0 } else { 1.0 }
    }
}
