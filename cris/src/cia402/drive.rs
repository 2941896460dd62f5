//! What the base knows of each drive: its bring-up and enable stage, its last process data,
//! and the counters of the CANopen layer.

use std::fmt;

use crate::canopen::cob::NodeId;
use crate::canopen::emcy::Emcy;
use crate::canopen::heartbeat::HeartbeatConsumer;
use crate::canopen::nmt::NmtState;
use crate::canopen::pdo::PdoMapping;
use crate::canopen::sdo::SdoClient;
use crate::cia402::config::{Cia402Config, Side};
use crate::cia402::plan::{OdHints, Plan, Slot, build_plan, mapping};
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
    /// Heartbeats the master sent (COB-ID 0x700 + master node).
    pub master_heartbeats: u64,
    /// SYNC messages sent.
    pub syncs: u64,
    /// Optional objects the drives lack (an abort "object/sub-index does not exist" on an
    /// optional object during the bring-up: a missing capability, not a failure).
    pub optional_absent: u64,
    /// Fixed PDO mappings read back and used.
    pub fixed_mappings: u64,
}

impl fmt::Display for Cia402Stats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "SDO {} done / {} aborted / {} timed out, EMCY {}, heartbeats {} (lost {}), TPDO {}, \
             RPDO sent {}, NMT sent {}, ignored frames {}, bad length {}, fault resets {}, enables {}, \
             master heartbeats {}, SYNC {}, optional objects absent {}, fixed mappings {}",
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
            self.enables,
            self.master_heartbeats,
            self.syncs,
            self.optional_absent,
            self.fixed_mappings
        )
    }
}

/// Why a drive's heartbeat consumer does not watch the master.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ConsumerMissing {
    /// The master sends no heartbeat (configured off), so nothing was asked.
    NotAsked,
    /// The drive has no 0x1016 (or no entry in it).
    NoObject,
    /// Every entry of 0x1016 watches another producer (none was overwritten).
    AllUsed {
        /// The number of entries.
        entries: u8,
    },
    /// The drive refused the write (the abort code).
    Refused {
        /// The SDO abort code.
        code: u32,
    },
}

/// What a drive can do, as the bring-up found it (see [`DriveInfo::caps`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct DriveCapabilities {
    /// The RPDO deadline configured in 0x1400:5 \[ms\], `None` when none was configured.
    pub rpdo_deadline_ms: Option<u16>,
    /// The drive has no 0x1400:5 (the optional RPDO event timer of CiA 301).
    pub rpdo_deadline_absent: bool,
    /// The entry of 0x1016 watching the master: (sub-index, consumer time \[ms\]).
    pub consumer: Option<(u8, u16)>,
    /// Why no entry watches the master, when none does (`None` before the bring-up got there).
    pub consumer_missing: Option<ConsumerMissing>,
    /// The drive sends heartbeats (0x1017 was written).
    pub heartbeat_producer: bool,
    /// The TPDOs have no event timer: they go out on SYNC (or on a change only).
    pub tpdo_timer_absent: bool,
    /// Per PDO (RPDO1, TPDO1, TPDO2): the mapping was fixed and read back.
    pub fixed_mapping: [bool; 3],
    /// Per PDO: the mapping in use (empty: the PDO is not used).
    pub mappings: [PdoMapping; 3],
    /// The velocity comes from 0x606C; otherwise it is derived from the position.
    pub velocity_measured: bool,
}

/// How a drive notices that its host died.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum HostWatchdog {
    /// Both the RPDO deadline (0x1400:5) and the heartbeat consumer (0x1016) watch the host.
    Both,
    /// Only the RPDO deadline.
    RpdoDeadline,
    /// Only the heartbeat consumer watching the master.
    Heartbeat,
    /// Nothing: the drive keeps its last command when the host dies.
    None,
}

impl DriveCapabilities {
    /// How the drive notices that its host died.
    pub fn host_watchdog(&self) -> HostWatchdog {
        match (self.rpdo_deadline_ms.is_some(), self.consumer.is_some()) {
            (true, true) => HostWatchdog::Both,
            (true, false) => HostWatchdog::RpdoDeadline,
            (false, true) => HostWatchdog::Heartbeat,
            (false, false) => HostWatchdog::None,
        }
    }
}

impl fmt::Display for HostWatchdog {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            HostWatchdog::Both => "RPDO deadline and heartbeat consumer",
            HostWatchdog::RpdoDeadline => "RPDO deadline (0x1400:05)",
            HostWatchdog::Heartbeat => "heartbeat consumer (0x1016)",
            HostWatchdog::None => "none (the drive keeps its last command if the host dies)",
        })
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
    /// What the bring-up found the drive can do.
    pub caps: DriveCapabilities,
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

/// Where the current bring-up step is (steps of several SDO transfers).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Phase {
    /// The step has not begun.
    Start,
    /// A single-transfer step is running.
    Single,
    /// 0x1016: reading the number of entries.
    ConsumerCount,
    /// 0x1016: reading entry n.
    ConsumerEntry(u8),
    /// 0x1016: writing entry n.
    ConsumerWrite(u8),
    /// PDO: COB-ID with bit 31 (disabled).
    Disable,
    /// PDO: transmission type.
    TxType,
    /// TPDO: inhibit time.
    Inhibit,
    /// PDO: event timer (RPDO: deadline).
    Timer,
    /// PDO: mapping count 0.
    MapClear,
    /// PDO: mapping entry n.
    MapEntry(u8),
    /// PDO: mapping count.
    MapCount,
    /// PDO: COB-ID without bit 31 (enabled).
    Enable,
    /// Fixed PDO: reading the COB-ID.
    ReadCob,
    /// Fixed PDO: reading the mapping count.
    ReadCount,
    /// Fixed PDO: reading mapping entry n.
    ReadEntry(u8),
}

#[derive(Clone, Debug)]
pub(super) struct Drive {
    pub(super) id: NodeId,
    pub(super) side: Side,
    pub(super) inverted: bool,
    pub(super) sdo: SdoClient,
    pub(super) hints: OdHints,
    pub(super) plan: Plan,
    pub(super) step: usize,
    pub(super) phase: Phase,
    /// Scratch of a multi-transfer step: entries read back, their count.
    pub(super) scratch: [u32; 8],
    pub(super) scratch_len: u8,
    /// Whether the current PDO was disabled by us (and must be enabled again).
    pub(super) pdo_disabled: bool,
    /// Per slot: the COB-ID in use.
    pub(super) cobs: [u16; 3],
    pub(super) caps: DriveCapabilities,
    /// The previous position and its time, to derive the velocity without 0x606C.
    pub(super) last_position: Option<(i32, Timestamp)>,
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
        hints: OdHints,
        now: Timestamp,
    ) -> Self {
        Drive {
            id,
            side,
            inverted,
            sdo: SdoClient::new(id, cfg.sdo_timeout),
            hints,
            plan: build_plan(cfg, &hints),
            step: 0,
            phase: Phase::Start,
            scratch: [0; 8],
            scratch_len: 0,
            pdo_disabled: false,
            cobs: Slot::ALL.map(|s| s.default_cob(id)),
            caps: initial_caps(),
            last_position: None,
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
        self.phase = Phase::Start;
        self.scratch_len = 0;
        self.pdo_disabled = false;
        self.cobs = Slot::ALL.map(|s| s.default_cob(self.id));
        self.caps = initial_caps();
        self.last_position = None;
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
            caps: self.caps,
        }
    }

    /// The slot of a TPDO with COB-ID `cob`, if it is one of ours in use.
    pub(super) fn tpdo_slot(&self, cob: u16) -> Option<Slot> {
        [Slot::Tpdo1, Slot::Tpdo2].into_iter().find(|&s| {
            self.cobs[s as usize] == cob && !self.caps.mappings[s as usize].entries().is_empty()
        })
    }

    pub(super) fn sign(&self) -> f64 {
        if self.inverted { -1.0 } else { 1.0 }
    }
}

/// The capabilities before a bring-up: the mappings the base asks for.
fn initial_caps() -> DriveCapabilities {
    DriveCapabilities {
        mappings: Slot::ALL.map(|s| mapping(s.wanted())),
        velocity_measured: true,
        ..DriveCapabilities::default()
    }
}
