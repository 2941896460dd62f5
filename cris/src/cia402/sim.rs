//! A simulated CiA 402 drive node, written from CiA 301 and CiA 402, for tests and bring-up
//! without hardware. The python test peer (`tests/peers/cia402_peer.py`) implements the same
//! behaviour on python-canopen's `LocalNode`; both follow this specification:
//!
//! - **NMT** slave: boots into Pre-operational with a boot-up message; Start, Stop, Enter
//!   pre-operational; Reset node / Reset communication restore the communication parameters
//!   (PDOs, heartbeat) and send a boot-up message. SDOs are served except in Stopped; PDOs only
//!   in Operational.
//! - **Heartbeat** producer at 0x1017 ms (0: none).
//! - **SDO server**: expedited and segmented upload and download, with abort codes for
//!   unknown objects and sub-indices, read-only and write-only access, wrong lengths,
//!   toggle errors, mappings of unmappable objects; block transfers are aborted.
//! - **PDOs**: RPDO1–2 (0x1400/0x1600…) and TPDO1–2 (0x1800/0x1A00…) configured by SDO with
//!   the CiA 301 rules (mapping changes only with the PDO disabled and sub 0 at zero). The drive
//!   applies received RPDOs through their mapping itself. TPDOs go out every event timer
//!   period and when the statusword changes. RPDO deadline monitoring (0x1400:5): no RPDO for
//!   that long while in Operation enabled is a fault with EMCY 0x8250.
//! - **CiA 402** state machine ([`DeviceStateMachine`]) driven by the controlword (by RPDO
//!   or SDO); quick stop option code 2 (stop, then Switch on disabled). In profile velocity
//!   mode (0x6060 = 3) and Operation enabled the velocity actual equals the target velocity at
//!   once (no ramp); otherwise it is zero. The position actual integrates the velocity exactly
//!   (integer nanosecond arithmetic) and wraps at 32 bits.
//! - **Faults**: [`DriveSim::inject_fault`] sends an EMCY with the code, goes through Fault
//!   reaction active to Fault (velocity 0); a fault reset clears it and sends EMCY 0x0000.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::can::{CanBus, CanFrame, CanStats};
use crate::canopen::sdo::{
    SdoAbortCode, SdoRequest, decode_request, encode_download_response,
    encode_download_segment_ack, encode_server_abort, encode_upload_expedited,
    encode_upload_initiated, encode_upload_segment_response,
};
use crate::canopen::{
    CanOpenFrame, Emcy, NmtCommand, NmtState, NodeId, PdoEntry, classify, encode_heartbeat,
};
use crate::cia402::{DeviceStateMachine, SW_REMOTE, SW_TARGET_REACHED, State, object};
use crate::error::{DeviceError, LinkIoError};
use crate::time::Timestamp;

/// The longest string object (0x1008, 0x2000), in bytes.
pub const STRING_MAX: usize = 32;

/// EMCY code of an RPDO deadline miss ("RPDO timeout").
pub const EMCY_RPDO_TIMEOUT: u16 = 0x8250;

/// Configuration of a simulated drive.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DriveSimConfig {
    /// The node id (1..=127).
    pub node: u8,
    /// 0x1008, the device name (at most [`STRING_MAX`] bytes).
    pub name: String,
    /// 0x1000, the device type (low 16 bits: profile 402).
    pub device_type: u32,
    /// The position actual value at power-up.
    pub initial_position: i32,
    /// 0x1017 at power-up (0: no heartbeat until configured).
    pub heartbeat_ms: u16,
}

impl Default for DriveSimConfig {
    fn default() -> Self {
        DriveSimConfig {
            node: 1,
            name: "opros simulated CiA 402 drive".into(),
            device_type: 0x0002_0192,
            initial_position: 0,
            heartbeat_ms: 0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct PdoComm {
    cob_id: u32,
    transmission_type: u8,
    inhibit_time: u16,
    event_timer: u16,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct PdoMap {
    count: u8,
    entries: [u32; 8],
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Pdo {
    comm: PdoComm,
    map: PdoMap,
}

impl Pdo {
    fn valid(&self) -> bool {
        self.comm.cob_id & 0x8000_0000 == 0 && self.map.count > 0
    }

    fn cob(&self) -> u16 {
        (self.comm.cob_id & 0x7FF) as u16
    }
}

fn default_pdos(node: NodeId, base: u16) -> [Pdo; 2] {
    std::array::from_fn(|i| Pdo {
        comm: PdoComm {
            // Disabled until configured.
            cob_id: 0x8000_0000 | u32::from(base + 0x100 * i as u16 + u16::from(node.get())),
            transmission_type: 255,
            inhibit_time: 0,
            event_timer: 0,
        },
        map: PdoMap {
            count: 0,
            entries: [0; 8],
        },
    })
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Str {
    bytes: [u8; STRING_MAX],
    len: usize,
}

impl Str {
    fn new(s: &[u8]) -> Str {
        let len = s.len().min(STRING_MAX);
        let mut bytes = [0u8; STRING_MAX];
        bytes[..len].copy_from_slice(&s[..len]);
        Str { bytes, len }
    }

    fn as_slice(&self) -> &[u8] {
        &self.bytes[..self.len]
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Server {
    Idle,
    Download {
        index: u16,
        sub: u8,
        buf: Str,
        toggle: bool,
    },
    Upload {
        index: u16,
        sub: u8,
        buf: Str,
        pos: usize,
        toggle: bool,
    },
}

/// Counters of a simulated drive.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DriveSimCounters {
    /// Frames received that were for this node (or broadcast).
    pub frames_received: u64,
    /// Frames sent.
    pub frames_sent: u64,
    /// SDO requests served.
    pub sdo_requests: u64,
    /// SDO aborts sent.
    pub sdo_aborts: u64,
    /// RPDOs applied.
    pub rpdos: u64,
    /// TPDOs sent.
    pub tpdos: u64,
    /// Heartbeats sent.
    pub heartbeats: u64,
    /// EMCY messages sent.
    pub emcy: u64,
    /// NMT commands obeyed.
    pub nmt: u64,
    /// Controlwords received (RPDO or SDO).
    pub controlwords: u64,
    /// RPDO deadline misses.
    pub rpdo_timeouts: u64,
}

/// A copy of a simulated drive's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DriveSimSnapshot {
    /// The node id.
    pub node: NodeId,
    /// The NMT state.
    pub nmt: NmtState,
    /// The CiA 402 state.
    pub state: State,
    /// The statusword.
    pub statusword: u16,
    /// The last controlword.
    pub controlword: u16,
    /// 0x6060.
    pub mode: i8,
    /// 0x60FF.
    pub target_velocity: i32,
    /// 0x606C.
    pub velocity: i32,
    /// 0x6064.
    pub position: i32,
    /// 0x1017.
    pub heartbeat_ms: u16,
    /// 0x603F.
    pub error_code: u16,
    /// Whether the drive plays dead.
    pub silent: bool,
    /// Counters.
    pub counters: DriveSimCounters,
}

/// One simulated CiA 402 drive. Time is passed in; frames go out through a callback.
#[derive(Clone, Debug)]
pub struct DriveSim {
    cfg_name: Str,
    device_type: u32,
    node: NodeId,
    nmt: NmtState,
    sm: DeviceStateMachine,
    controlword: u16,
    mode: i8,
    quick_stop_option: i16,
    target_velocity: i32,
    velocity: i32,
    position: i32,
    remainder: i64,
    error_code: u16,
    error_register: u8,
    label: Str,
    heartbeat_ms: u16,
    boot_heartbeat_ms: u16,
    rpdo: [Pdo; 2],
    tpdo: [Pdo; 2],
    server: Server,
    last_step: Option<Timestamp>,
    next_heartbeat: Timestamp,
    next_tpdo: [Timestamp; 2],
    last_tpdo_statusword: [Option<u16>; 2],
    last_rpdo: Option<Timestamp>,
    silent: bool,
    booted: bool,
    pending_fault: Option<u16>,
    counters: DriveSimCounters,
}

/// Frames out of a simulated drive.
pub type Out<'a> = &'a mut dyn FnMut(CanFrame);

impl DriveSim {
    /// A drive that has not booted yet (call [`DriveSim::boot`]). `None` if the node id is
    /// not 1..=127.
    pub fn new(cfg: &DriveSimConfig) -> Option<DriveSim> {
        let node = NodeId::new(cfg.node)?;
        Some(DriveSim {
            cfg_name: Str::new(cfg.name.as_bytes()),
            device_type: cfg.device_type,
            node,
            nmt: NmtState::BootUp,
            sm: DeviceStateMachine::new(),
            controlword: 0,
            mode: 0,
            quick_stop_option: 2,
            target_velocity: 0,
            velocity: 0,
            position: cfg.initial_position,
            remainder: 0,
            error_code: 0,
            error_register: 0,
            label: Str::new(b""),
            heartbeat_ms: cfg.heartbeat_ms,
            boot_heartbeat_ms: cfg.heartbeat_ms,
            rpdo: default_pdos(node, 0x200),
            tpdo: default_pdos(node, 0x180),
            server: Server::Idle,
            last_step: None,
            next_heartbeat: Timestamp::ZERO,
            next_tpdo: [Timestamp::ZERO; 2],
            last_tpdo_statusword: [None; 2],
            last_rpdo: None,
            silent: false,
            booted: false,
            pending_fault: None,
            counters: DriveSimCounters::default(),
        })
    }

    /// The node id.
    pub fn node(&self) -> NodeId {
        self.node
    }

    fn emit(&mut self, out: Out<'_>, f: CanFrame) {
        if !self.silent {
            self.counters.frames_sent += 1;
            out(f);
        }
    }

    /// Powers up: boot-up message, Pre-operational, the 402 machine to Switch on disabled.
    pub fn boot(&mut self, now: Timestamp, out: Out<'_>) {
        self.booted = true;
        self.sm.boot();
        self.reset_communication(now, out);
    }

    fn reset_communication(&mut self, now: Timestamp, out: Out<'_>) {
        self.rpdo = default_pdos(self.node, 0x200);
        self.tpdo = default_pdos(self.node, 0x180);
        self.heartbeat_ms = self.boot_heartbeat_ms;
        self.server = Server::Idle;
        self.last_rpdo = None;
        self.nmt = NmtState::PreOperational;
        self.next_heartbeat = now + Duration::from_millis(u64::from(self.heartbeat_ms));
        let f = encode_heartbeat(self.node, NmtState::BootUp);
        self.emit(out, f);
    }

    /// Plays dead (sends nothing, ignores everything) or comes back.
    pub fn set_silent(&mut self, silent: bool) {
        self.silent = silent;
    }

    /// A copy of the state.
    pub fn snapshot(&self) -> DriveSimSnapshot {
        DriveSimSnapshot {
            node: self.node,
            nmt: self.nmt,
            state: self.sm.state(),
            statusword: self.statusword(),
            controlword: self.controlword,
            mode: self.mode,
            target_velocity: self.target_velocity,
            velocity: self.velocity,
            position: self.position,
            heartbeat_ms: self.heartbeat_ms,
            error_code: self.error_code,
            silent: self.silent,
            counters: self.counters,
        }
    }

    /// The statusword: the state's bits, remote, and target reached (velocity = target).
    pub fn statusword(&self) -> u16 {
        let mut sw = self.sm.state().statusword_bits() | SW_REMOTE;
        if self.sm.state() == State::OperationEnabled && self.velocity == self.target_velocity {
            sw |= SW_TARGET_REACHED;
        }
        sw
    }

    /// A fault occurs (over-current, over-temperature...): EMCY `code`, Fault reaction active,
    /// then Fault at the next step.
    pub fn inject_fault(&mut self, code: u16, out: Out<'_>) {
        self.sm.fault();
        self.error_code = code;
        self.error_register |= 0x01
            | match code >> 12 {
                0x2 => 0x02,
                0x3 => 0x04,
                0x4 => 0x08,
                0x8 => 0x10,
                _ => 0,
            };
        self.velocity = 0;
        let e = Emcy {
            code,
            register: self.error_register,
            vendor: [0; 5],
        };
        self.counters.emcy += 1;
        let f = e.encode(self.node);
        self.emit(out, f);
    }

    /// A local quick stop input (a stop button wired to the drive): Operation enabled goes to
    /// Quick stop active, the wheel stops, then Switch on disabled (option code 2).
    pub fn quick_stop_input(&mut self) {
        self.sm.quick_stop();
        self.update_velocity();
    }

    fn apply_controlword(&mut self, cw: u16, out: Out<'_>) {
        self.counters.controlwords += 1;
        self.controlword = cw;
        if self.sm.on_controlword(cw) == Some(15) {
            self.error_code = 0;
            self.error_register = 0;
            let e = Emcy {
                code: 0,
                register: 0,
                vendor: [0; 5],
            };
            self.counters.emcy += 1;
            let f = e.encode(self.node);
            self.emit(out, f);
        }
        self.update_velocity();
    }

    fn update_velocity(&mut self) {
        self.velocity = if self.sm.state() == State::OperationEnabled
            && self.mode == crate::cia402::MODE_PROFILE_VELOCITY
        {
            self.target_velocity
        } else {
            0
        };
    }

    /// Advances the drive to `now`: integrates the position, completes fault reactions and
    /// quick stops, checks the RPDO deadline, sends heartbeats and TPDOs.
    pub fn step(&mut self, now: Timestamp, out: Out<'_>) {
        if !self.booted {
            return;
        }
        let dt = match self.last_step {
            Some(t) => now.saturating_since(t),
            None => Duration::ZERO,
        };
        self.last_step = Some(now);
        let dt_ns = i64::try_from(dt.as_nanos()).unwrap_or(i64::MAX / 4);
        // Exact integration: increments = velocity [1/s] x time [ns] / 1e9.
        let total = self.remainder + i64::from(self.velocity) * dt_ns.min(10_000_000_000);
        self.position = self.position.wrapping_add((total / 1_000_000_000) as i32);
        self.remainder = total % 1_000_000_000;
        if self.sm.settle().is_some() {
            self.update_velocity();
        }
        if self.nmt == NmtState::Operational
            && self.sm.state() == State::OperationEnabled
            && self.rpdo[0].valid()
            && self.rpdo[0].comm.event_timer > 0
            && let Some(t) = self.last_rpdo
            && now.saturating_since(t)
                > Duration::from_millis(u64::from(self.rpdo[0].comm.event_timer))
        {
            self.counters.rpdo_timeouts += 1;
            self.last_rpdo = None;
            self.inject_fault(EMCY_RPDO_TIMEOUT, out);
        }
        if self.heartbeat_ms > 0 && now >= self.next_heartbeat {
            self.counters.heartbeats += 1;
            let f = encode_heartbeat(self.node, self.nmt);
            self.emit(out, f);
            self.next_heartbeat = now + Duration::from_millis(u64::from(self.heartbeat_ms));
        }
        if self.nmt == NmtState::Operational {
            let sw = self.statusword();
            for i in 0..2 {
                let p = self.tpdo[i];
                if !p.valid() {
                    continue;
                }
                let timer = p.comm.event_timer > 0 && now >= self.next_tpdo[i];
                let maps_sw = p.map.entries[..usize::from(p.map.count)]
                    .iter()
                    .any(|e| (e >> 16) as u16 == object::STATUSWORD);
                let changed = maps_sw && self.last_tpdo_statusword[i] != Some(sw);
                if timer || changed {
                    self.send_tpdo(i, out);
                    self.last_tpdo_statusword[i] = Some(sw);
                    self.next_tpdo[i] =
                        now + Duration::from_millis(u64::from(p.comm.event_timer.max(1)));
                }
            }
        }
    }

    fn send_tpdo(&mut self, i: usize, out: Out<'_>) {
        let p = self.tpdo[i];
        let mut d = [0u8; 8];
        let mut at = 0;
        for &e in &p.map.entries[..usize::from(p.map.count)] {
            let entry = PdoEntry::decode(e);
            let n = entry.bytes();
            if let Some((v, len)) = self.mappable(entry.index, entry.sub)
                && len == n
                && at + n <= 8
            {
                d[at..at + n].copy_from_slice(&v[..n]);
            }
            at += n;
        }
        self.counters.tpdos += 1;
        let f = CanFrame::std(p.cob(), &d[..at.min(8)]);
        self.emit(out, f);
    }

    /// The value of a mappable object (little endian) and its length.
    fn mappable(&self, index: u16, sub: u8) -> Option<([u8; 4], usize)> {
        if sub != 0 {
            return None;
        }
        let v = |b: &[u8]| {
            let mut a = [0u8; 4];
            a[..b.len()].copy_from_slice(b);
            Some((a, b.len()))
        };
        match index {
            object::CONTROLWORD => v(&self.controlword.to_le_bytes()),
            object::STATUSWORD => v(&self.statusword().to_le_bytes()),
            object::ERROR_CODE => v(&self.error_code.to_le_bytes()),
            object::MODES_OF_OPERATION => v(&self.mode.to_le_bytes()),
            object::MODES_DISPLAY => v(&self.mode.to_le_bytes()),
            object::POSITION_ACTUAL => v(&self.position.to_le_bytes()),
            object::VELOCITY_ACTUAL => v(&self.velocity.to_le_bytes()),
            object::TARGET_VELOCITY => v(&self.target_velocity.to_le_bytes()),
            _ => None,
        }
    }

    fn read(&self, index: u16, sub: u8) -> Result<Str, SdoAbortCode> {
        let n = |b: &[u8]| Ok(Str::new(b));
        let pdo = |p: &Pdo, transmit: bool| -> Result<Str, SdoAbortCode> {
            match sub {
                0 => n(&[5]),
                1 => n(&p.comm.cob_id.to_le_bytes()),
                2 => n(&[p.comm.transmission_type]),
                3 if transmit => n(&p.comm.inhibit_time.to_le_bytes()),
                5 => n(&p.comm.event_timer.to_le_bytes()),
                _ => Err(SdoAbortCode::NO_SUBINDEX),
            }
        };
        let map = |p: &Pdo| -> Result<Str, SdoAbortCode> {
            match sub {
                0 => n(&[p.map.count]),
                1..=8 => n(&p.map.entries[usize::from(sub) - 1].to_le_bytes()),
                _ => Err(SdoAbortCode::NO_SUBINDEX),
            }
        };
        match index {
            0x1000 if sub == 0 => n(&self.device_type.to_le_bytes()),
            0x1001 if sub == 0 => n(&[self.error_register]),
            0x1008 if sub == 0 => Ok(self.cfg_name),
            0x1017 if sub == 0 => n(&self.heartbeat_ms.to_le_bytes()),
            0x1018 => match sub {
                0 => n(&[4]),
                1 => n(&0x0000_0F0Fu32.to_le_bytes()),
                2 => n(&0x0000_0402u32.to_le_bytes()),
                3 => n(&1u32.to_le_bytes()),
                4 => n(&u32::from(self.node.get()).to_le_bytes()),
                _ => Err(SdoAbortCode::NO_SUBINDEX),
            },
            0x1400 | 0x1401 => pdo(&self.rpdo[usize::from(index - 0x1400)], false),
            0x1600 | 0x1601 => map(&self.rpdo[usize::from(index - 0x1600)]),
            0x1800 | 0x1801 => pdo(&self.tpdo[usize::from(index - 0x1800)], true),
            0x1A00 | 0x1A01 => map(&self.tpdo[usize::from(index - 0x1A00)]),
            0x2000 if sub == 0 => Ok(self.label),
            object::QUICK_STOP_OPTION if sub == 0 => n(&self.quick_stop_option.to_le_bytes()),
            0x1000 | 0x1001 | 0x1008 | 0x1017 | 0x2000 | object::QUICK_STOP_OPTION => {
                Err(SdoAbortCode::NO_SUBINDEX)
            }
            _ => match self.mappable(index, sub) {
                Some((v, len)) => n(&v[..len]),
                None if self.mappable(index, 0).is_some() => Err(SdoAbortCode::NO_SUBINDEX),
                None => Err(SdoAbortCode::NO_OBJECT),
            },
        }
    }

    fn write(
        &mut self,
        index: u16,
        sub: u8,
        data: &[u8],
        now: Timestamp,
        out: Out<'_>,
    ) -> Result<(), SdoAbortCode> {
        let len = |want: usize| {
            if data.len() == want {
                Ok(())
            } else {
                Err(SdoAbortCode::LENGTH_MISMATCH)
            }
        };
        let u16v = || u16::from_le_bytes([data[0], data[1]]);
        let u32v = || u32::from_le_bytes([data[0], data[1], data[2], data[3]]);
        match (index, sub) {
            (0x1000 | 0x1001 | 0x1008 | 0x1018, _)
            | (object::STATUSWORD | object::MODES_DISPLAY | object::POSITION_ACTUAL, 0)
            | (object::VELOCITY_ACTUAL | object::ERROR_CODE, 0) => match self.read(index, sub) {
                Err(e) => Err(e),
                Ok(_) => Err(SdoAbortCode::READ_ONLY),
            },
            (0x1017, 0) => {
                len(2)?;
                self.heartbeat_ms = u16v();
                self.next_heartbeat = now;
                Ok(())
            }
            (0x1400 | 0x1401 | 0x1800 | 0x1801, _) => {
                let transmit = index >= 0x1800;
                let p = if transmit {
                    &mut self.tpdo[usize::from(index - 0x1800)]
                } else {
                    &mut self.rpdo[usize::from(index - 0x1400)]
                };
                match sub {
                    0 => Err(SdoAbortCode::READ_ONLY),
                    1 => {
                        len(4)?;
                        let v = u32v();
                        let enabling = v & 0x8000_0000 == 0;
                        let valid_now = p.comm.cob_id & 0x8000_0000 == 0;
                        // CiA 301: the COB-ID of a valid PDO cannot change.
                        if enabling && valid_now && (v & 0x7FF) != (p.comm.cob_id & 0x7FF) {
                            return Err(SdoAbortCode::INVALID_VALUE);
                        }
                        if v & 0x2000_0000 != 0 || (v & 0x7FF) == 0 {
                            return Err(SdoAbortCode::INVALID_VALUE);
                        }
                        p.comm.cob_id = v;
                        Ok(())
                    }
                    2 => {
                        len(1)?;
                        p.comm.transmission_type = data[0];
                        Ok(())
                    }
                    3 if transmit => {
                        len(2)?;
                        if p.comm.cob_id & 0x8000_0000 == 0 {
                            return Err(SdoAbortCode::INVALID_VALUE);
                        }
                        p.comm.inhibit_time = u16v();
                        Ok(())
                    }
                    5 => {
                        len(2)?;
                        p.comm.event_timer = u16v();
                        Ok(())
                    }
                    _ => Err(SdoAbortCode::NO_SUBINDEX),
                }
            }
            (0x1600 | 0x1601 | 0x1A00 | 0x1A01, _) => {
                let transmit = index >= 0x1A00;
                let i = usize::from(index & 0xFF);
                let cur = if transmit { self.tpdo[i] } else { self.rpdo[i] };
                if sub > 8 {
                    return Err(SdoAbortCode::NO_SUBINDEX);
                }
                if cur.comm.cob_id & 0x8000_0000 == 0 {
                    // Mapping changes need the PDO disabled first.
                    return Err(SdoAbortCode::PARAMETER_INCOMPATIBLE);
                }
                let mut map = cur.map;
                if sub == 0 {
                    len(1)?;
                    let count = data[0];
                    if count > 8 {
                        return Err(SdoAbortCode::PDO_TOO_LONG);
                    }
                    let mut bytes = 0usize;
                    for &e in &map.entries[..usize::from(count)] {
                        let entry = PdoEntry::decode(e);
                        match self.mappable(entry.index, entry.sub) {
                            Some((_, l)) if l * 8 == usize::from(entry.bits) => bytes += l,
                            _ => return Err(SdoAbortCode::NOT_MAPPABLE),
                        }
                    }
                    if bytes > 8 {
                        return Err(SdoAbortCode::PDO_TOO_LONG);
                    }
                    map.count = count;
                } else {
                    len(4)?;
                    if map.count != 0 {
                        return Err(SdoAbortCode::PARAMETER_INCOMPATIBLE);
                    }
                    let entry = PdoEntry::decode(u32v());
                    let writable_rx = matches!(
                        entry.index,
                        object::CONTROLWORD | object::TARGET_VELOCITY | object::MODES_OF_OPERATION
                    );
                    match self.mappable(entry.index, entry.sub) {
                        Some((_, l))
                            if l * 8 == usize::from(entry.bits) && (transmit || writable_rx) => {}
                        _ => return Err(SdoAbortCode::NOT_MAPPABLE),
                    }
                    map.entries[usize::from(sub) - 1] = u32v();
                }
                if transmit {
                    self.tpdo[i].map = map;
                } else {
                    self.rpdo[i].map = map;
                }
                Ok(())
            }
            (0x2000, 0) => {
                if data.len() > STRING_MAX {
                    return Err(SdoAbortCode(0x0607_0012));
                }
                self.label = Str::new(data);
                Ok(())
            }
            (object::CONTROLWORD, 0) => {
                len(2)?;
                self.apply_controlword(u16v(), out);
                Ok(())
            }
            (object::TARGET_VELOCITY, 0) => {
                len(4)?;
                self.target_velocity = u32v() as i32;
                self.update_velocity();
                Ok(())
            }
            (object::MODES_OF_OPERATION, 0) => {
                len(1)?;
                self.mode = data[0] as i8;
                self.update_velocity();
                Ok(())
            }
            (object::QUICK_STOP_OPTION, 0) => {
                len(2)?;
                self.quick_stop_option = u16v() as i16;
                Ok(())
            }
            (
                0x2000 | object::CONTROLWORD | object::TARGET_VELOCITY | object::MODES_OF_OPERATION,
                _,
            )
            | (object::QUICK_STOP_OPTION | 0x1017, _) => Err(SdoAbortCode::NO_SUBINDEX),
            _ => match self.read(index, sub) {
                Err(e) => Err(e),
                Ok(_) => Err(SdoAbortCode::READ_ONLY),
            },
        }
    }

    fn on_sdo(&mut self, frame: &CanFrame, now: Timestamp, out: Out<'_>) {
        let Ok(req) = decode_request(frame) else {
            return;
        };
        self.counters.sdo_requests += 1;
        let node = self.node;
        let abort = |s: &mut DriveSim, index: u16, sub: u8, code: SdoAbortCode, out: Out<'_>| {
            s.server = Server::Idle;
            s.counters.sdo_aborts += 1;
            let f = encode_server_abort(node, index, sub, code);
            s.emit(out, f);
        };
        match (self.server, req) {
            (_, SdoRequest::Abort { .. }) => self.server = Server::Idle,
            (_, SdoRequest::DownloadExpedited { index, sub, data }) => {
                self.server = Server::Idle;
                match self.write(index, sub, data.as_slice(), now, out) {
                    Ok(()) => {
                        let f = encode_download_response(node, index, sub);
                        self.emit(out, f);
                    }
                    Err(code) => abort(self, index, sub, code, out),
                }
            }
            (_, SdoRequest::DownloadInitiate { index, sub, size }) => {
                if size.is_some_and(|s| s as usize > STRING_MAX) {
                    return abort(self, index, sub, SdoAbortCode::OUT_OF_MEMORY, out);
                }
                if let Err(code) = self.read(index, sub) {
                    return abort(self, index, sub, code, out);
                }
                self.server = Server::Download {
                    index,
                    sub,
                    buf: Str::new(b""),
                    toggle: false,
                };
                let f = encode_download_response(node, index, sub);
                self.emit(out, f);
            }
            (
                Server::Download {
                    index,
                    sub,
                    mut buf,
                    toggle,
                },
                SdoRequest::DownloadSegment {
                    toggle: t,
                    data,
                    last,
                },
            ) => {
                if t != toggle {
                    return abort(self, index, sub, SdoAbortCode::TOGGLE_NOT_ALTERNATED, out);
                }
                let d = data.as_slice();
                if buf.len + d.len() > STRING_MAX {
                    return abort(self, index, sub, SdoAbortCode::OUT_OF_MEMORY, out);
                }
                buf.bytes[buf.len..buf.len + d.len()].copy_from_slice(d);
                buf.len += d.len();
                if last {
                    self.server = Server::Idle;
                    if let Err(code) = self.write(index, sub, buf.as_slice(), now, out) {
                        return abort(self, index, sub, code, out);
                    }
                } else {
                    self.server = Server::Download {
                        index,
                        sub,
                        buf,
                        toggle: !toggle,
                    };
                }
                let f = encode_download_segment_ack(node, t);
                self.emit(out, f);
            }
            (_, SdoRequest::UploadInitiate { index, sub }) => {
                self.server = Server::Idle;
                match self.read(index, sub) {
                    Err(code) => abort(self, index, sub, code, out),
                    Ok(v) if v.len <= 4 && v.len > 0 => {
                        if let Ok(f) = encode_upload_expedited(node, index, sub, v.as_slice()) {
                            self.emit(out, f);
                        }
                    }
                    Ok(v) if v.len == 0 => abort(self, index, sub, SdoAbortCode(0x0800_0024), out),
                    Ok(v) => {
                        self.server = Server::Upload {
                            index,
                            sub,
                            buf: v,
                            pos: 0,
                            toggle: false,
                        };
                        let f = encode_upload_initiated(node, index, sub, v.len as u32);
                        self.emit(out, f);
                    }
                }
            }
            (
                Server::Upload {
                    index,
                    sub,
                    buf,
                    pos,
                    toggle,
                },
                SdoRequest::UploadSegment { toggle: t },
            ) => {
                if t != toggle {
                    return abort(self, index, sub, SdoAbortCode::TOGGLE_NOT_ALTERNATED, out);
                }
                let n = (buf.len - pos).min(7);
                let last = pos + n == buf.len;
                let f = encode_upload_segment_response(node, t, &buf.bytes[pos..pos + n], last);
                self.server = if last {
                    Server::Idle
                } else {
                    Server::Upload {
                        index,
                        sub,
                        buf,
                        pos: pos + n,
                        toggle: !toggle,
                    }
                };
                self.emit(out, f);
            }
            (_, SdoRequest::Block { index, sub }) => {
                abort(self, index, sub, SdoAbortCode::INVALID_COMMAND, out)
            }
            // A segment outside a transfer, or of the other direction.
            (server, _) => {
                let (index, sub) = match server {
                    Server::Download { index, sub, .. } | Server::Upload { index, sub, .. } => {
                        (index, sub)
                    }
                    Server::Idle => (0, 0),
                };
                abort(self, index, sub, SdoAbortCode::INVALID_COMMAND, out)
            }
        }
    }

    fn on_rpdo(&mut self, i: usize, frame: &CanFrame, now: Timestamp, out: Out<'_>) {
        let p = self.rpdo[i];
        let data = frame.data();
        let mut at = 0;
        let mut cw = None;
        for &e in &p.map.entries[..usize::from(p.map.count)] {
            let entry = PdoEntry::decode(e);
            let n = entry.bytes();
            if at + n > data.len() {
                // Shorter than the mapping: not processed (a real drive sends EMCY 0x8210).
                return;
            }
            let mut b = [0u8; 4];
            b[..n].copy_from_slice(&data[at..at + n]);
            let v = u32::from_le_bytes(b);
            match entry.index {
                object::CONTROLWORD => cw = Some(v as u16),
                object::TARGET_VELOCITY => self.target_velocity = v as i32,
                object::MODES_OF_OPERATION => self.mode = v as u8 as i8,
                _ => {}
            }
            at += n;
        }
        self.counters.rpdos += 1;
        self.last_rpdo = Some(now);
        if let Some(cw) = cw {
            self.apply_controlword(cw, out);
        }
        self.update_velocity();
    }

    /// Handles a frame from the bus.
    pub fn receive(&mut self, frame: &CanFrame, now: Timestamp, out: Out<'_>) {
        if self.silent || !self.booted || frame.is_remote() {
            return;
        }
        match classify(frame) {
            CanOpenFrame::Nmt { command, node } if node.is_none() || node == Some(self.node) => {
                self.counters.frames_received += 1;
                self.counters.nmt += 1;
                match NmtCommand::from_code(command) {
                    Some(NmtCommand::Start) => self.nmt = NmtState::Operational,
                    Some(NmtCommand::Stop) => self.nmt = NmtState::Stopped,
                    Some(NmtCommand::EnterPreOperational) => self.nmt = NmtState::PreOperational,
                    Some(NmtCommand::ResetNode) => {
                        self.sm = DeviceStateMachine::new();
                        self.sm.boot();
                        self.controlword = 0;
                        self.mode = 0;
                        self.target_velocity = 0;
                        self.error_code = 0;
                        self.error_register = 0;
                        self.update_velocity();
                        self.reset_communication(now, out);
                    }
                    Some(NmtCommand::ResetCommunication) => self.reset_communication(now, out),
                    None => {}
                }
                self.last_tpdo_statusword = [None; 2];
            }
            CanOpenFrame::SdoRequest(n) if n == self.node && self.nmt != NmtState::Stopped => {
                self.counters.frames_received += 1;
                self.on_sdo(frame, now, out);
            }
            CanOpenFrame::Rpdo(..) if self.nmt == NmtState::Operational => {
                let cob = (frame.raw_id() & 0x7FF) as u16;
                if let Some(i) = (0..2).find(|&i| self.rpdo[i].valid() && self.rpdo[i].cob() == cob)
                {
                    self.counters.frames_received += 1;
                    self.on_rpdo(i, frame, now, out);
                }
            }
            _ => {}
        }
    }
}

/// Simulated drives on an in-memory bus, on the caller's time line: the driver's frames go to
/// every drive at once; the drives' frames queue up for the driver. [`SimBus::advance`] steps
/// the drives. The queue is pre-sized, so steady-state traffic allocates nothing.
#[derive(Debug)]
pub struct SimBus {
    drives: Vec<DriveSim>,
    rx: VecDeque<CanFrame>,
    now: Timestamp,
    name: String,
    stats: CanStats,
    unplugged: bool,
}

/// Capacity of the in-memory receive queue.
const SIM_QUEUE: usize = 4096;

impl SimBus {
    /// Boots `drives` at `now` on a bus named `name`.
    pub fn new(drives: Vec<DriveSim>, now: Timestamp, name: &str) -> SimBus {
        let mut b = SimBus {
            drives,
            rx: VecDeque::with_capacity(SIM_QUEUE),
            now,
            name: name.to_owned(),
            stats: CanStats::default(),
            unplugged: false,
        };
        let rx = &mut b.rx;
        for d in &mut b.drives {
            d.boot(now, &mut |f| push(rx, f));
        }
        b
    }

    /// Two drives with default configuration, as nodes `left` and `right`.
    pub fn pair(left: u8, right: u8, now: Timestamp) -> SimBus {
        let mk = |node| {
            DriveSim::new(&DriveSimConfig {
                node,
                ..DriveSimConfig::default()
            })
        };
        let drives = [mk(left), mk(right)].into_iter().flatten().collect();
        SimBus::new(drives, now, "sim-can")
    }

    /// Steps every drive to `now`.
    pub fn advance(&mut self, now: Timestamp) {
        self.now = now;
        let rx = &mut self.rx;
        for d in &mut self.drives {
            d.step(now, &mut |f| push(rx, f));
        }
    }

    /// The drives.
    pub fn drives(&self) -> &[DriveSim] {
        &self.drives
    }

    /// The drive of `node`.
    pub fn drive_mut(&mut self, node: u8) -> Option<&mut DriveSim> {
        self.drives.iter_mut().find(|d| d.node.get() == node)
    }

    /// A snapshot of the drive of `node`.
    pub fn snapshot(&self, node: u8) -> Option<DriveSimSnapshot> {
        self.drives
            .iter()
            .find(|d| d.node.get() == node)
            .map(DriveSim::snapshot)
    }

    /// Runs `f` on the drive of `node` with a way to send frames.
    pub fn with_drive(&mut self, node: u8, f: impl FnOnce(&mut DriveSim, Out<'_>)) {
        let rx = &mut self.rx;
        if let Some(d) = self.drives.iter_mut().find(|d| d.node.get() == node) {
            f(d, &mut |fr| push(rx, fr));
        }
    }

    /// Puts a raw frame on the bus towards the driver (bad frames, other nodes' traffic).
    pub fn inject(&mut self, frame: CanFrame) {
        push(&mut self.rx, frame);
    }

    /// Pulls the cable: reads and writes fail with a hang-up until [`SimBus::replug`].
    pub fn unplug(&mut self) {
        self.unplugged = true;
    }

    /// Plugs the cable back in.
    pub fn replug(&mut self) {
        self.unplugged = false;
    }
}

fn push(rx: &mut VecDeque<CanFrame>, f: CanFrame) {
    if rx.len() < SIM_QUEUE {
        rx.push_back(f);
    }
}

impl CanBus for SimBus {
    fn recv(&mut self) -> Result<Option<CanFrame>, LinkIoError> {
        if self.unplugged {
            return Err(LinkIoError::Closed);
        }
        let f = self.rx.pop_front();
        if f.is_some() {
            self.stats.frames_received += 1;
        }
        Ok(f)
    }

    fn send(&mut self, frame: &CanFrame) -> Result<bool, LinkIoError> {
        if self.unplugged {
            return Err(LinkIoError::Closed);
        }
        self.stats.frames_sent += 1;
        let now = self.now;
        let rx = &mut self.rx;
        for d in &mut self.drives {
            d.receive(frame, now, &mut |f| push(rx, f));
        }
        Ok(true)
    }

    fn reopen(&mut self) -> Result<(), DeviceError> {
        if self.unplugged {
            return Err(DeviceError::Open {
                device: self.name.clone(),
                cause: std::io::Error::from_raw_os_error(nix::libc::ENODEV),
            });
        }
        self.rx.clear();
        Ok(())
    }

    fn name(&self) -> &str {
        &self.name
    }

    fn stats(&self) -> CanStats {
        self.stats
    }
}

/// Simulated drives served on a real CAN bus (an slcan pty, a SocketCAN interface) from a
/// thread on the wall clock: the far end of the cable for bring-up and tests.
#[derive(Debug)]
pub struct SimServer {
    drives: Arc<Mutex<Vec<DriveSim>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<CanStats>>,
    path: Option<std::path::PathBuf>,
    alias: Option<std::path::PathBuf>,
}

impl SimServer {
    /// Serves `drives` on `bus`, stepping them about every millisecond.
    pub fn spawn(bus: Box<dyn CanBus>, drives: Vec<DriveSim>) -> std::io::Result<SimServer> {
        let drives = Arc::new(Mutex::new(drives));
        let stop = Arc::new(AtomicBool::new(false));
        let (d, s) = (Arc::clone(&drives), Arc::clone(&stop));
        let thread = std::thread::Builder::new()
            .name("cia402-sim".into())
            .spawn(move || serve(bus, d, s))?;
        Ok(SimServer {
            drives,
            stop,
            thread: Some(thread),
            path: None,
            alias: None,
        })
    }

    /// Serves `drives` over slcan on a new pty; a driver opens [`SimServer::path`] (the
    /// symbolic link `alias` if given). The far end speaks slcan as a second host would (it
    /// sends `C`, `S8`, `O` first, which a driver counts as other messages).
    pub fn spawn_pty(
        drives: Vec<DriveSim>,
        alias: Option<&std::path::Path>,
    ) -> std::io::Result<SimServer> {
        let (master, path) = pty::open()?;
        if let Some(a) = alias {
            let _ = std::fs::remove_file(a);
            std::os::unix::fs::symlink(&path, a)?;
        }
        let bus = crate::can::SlcanBus::with_byte_link(master, crate::can::DEFAULT_BITRATE)
            .map_err(|e| std::io::Error::other(e.to_string()))?;
        let mut s = SimServer::spawn(Box::new(bus), drives)?;
        s.path = Some(path);
        s.alias = alias.map(|a| a.to_owned());
        Ok(s)
    }

    /// The path to open (the alias if there is one, else the pty slave), for a pty server.
    pub fn path(&self) -> Option<&std::path::Path> {
        self.alias.as_deref().or(self.path.as_deref())
    }

    /// Locks the drives (to inject faults, read state).
    pub fn lock(&self) -> MutexGuard<'_, Vec<DriveSim>> {
        self.drives.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// A snapshot of the drive of `node`.
    pub fn snapshot(&self, node: u8) -> Option<DriveSimSnapshot> {
        self.lock()
            .iter()
            .find(|d| d.node().get() == node)
            .map(DriveSim::snapshot)
    }

    /// Injects a fault with EMCY `code` into the drive of `node` (sent at the next step).
    pub fn inject_fault(&self, node: u8, code: u16) {
        if let Some(d) = self.lock().iter_mut().find(|d| d.node().get() == node) {
            d.pending_fault = Some(code);
        }
    }

    /// Stops serving; returns the bus counters of the server's side.
    pub fn stop(mut self) -> CanStats {
        self.halt()
    }

    fn halt(&mut self) -> CanStats {
        self.stop.store(true, Ordering::SeqCst);
        let stats = self
            .thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default();
        if let Some(a) = &self.alias {
            let _ = std::fs::remove_file(a);
        }
        stats
    }
}

impl Drop for SimServer {
    fn drop(&mut self) {
        self.halt();
    }
}

fn serve(
    mut bus: Box<dyn CanBus>,
    drives: Arc<Mutex<Vec<DriveSim>>>,
    stop: Arc<AtomicBool>,
) -> CanStats {
    let mut out: Vec<CanFrame> = Vec::with_capacity(256);
    {
        let now = Timestamp::now();
        let mut ds = drives.lock().unwrap_or_else(|p| p.into_inner());
        for d in ds.iter_mut() {
            d.boot(now, &mut |f| out.push(f));
        }
    }
    while !stop.load(Ordering::SeqCst) {
        let now = Timestamp::now();
        let mut ds = drives.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            match bus.recv() {
                Ok(Some(f)) => {
                    for d in ds.iter_mut() {
                        d.receive(&f, now, &mut |o| out.push(o));
                    }
                }
                Ok(None) => break,
                Err(_) => break,
            }
        }
        for d in ds.iter_mut() {
            if let Some(code) = d.pending_fault.take() {
                d.inject_fault(code, &mut |o| out.push(o));
            }
            d.step(now, &mut |o| out.push(o));
        }
        drop(ds);
        for f in out.drain(..) {
            let _ = bus.send(&f);
        }
        let _ = bus.flush();
        std::thread::sleep(Duration::from_millis(1));
    }
    bus.stats()
}

/// The master side of a pty as a byte link (the simulator's end of the cable).
mod pty {
    use std::os::fd::OwnedFd;
    use std::path::PathBuf;

    use nix::errno::Errno;
    use nix::fcntl::{FcntlArg, OFlag, fcntl};

    use crate::error::{DeviceError, LinkIoError};
    use crate::byte_link::ByteLink;
    use crate::serial::configure_raw;

    /// The pty master; the slave is kept open so that the master never sees a hang-up when
    /// the driver closes its end.
    #[derive(Debug)]
    pub struct Master {
        master: OwnedFd,
        _slave: OwnedFd,
        name: String,
    }

    pub fn open() -> std::io::Result<(Master, PathBuf)> {
        let io = |e: Errno| std::io::Error::from_raw_os_error(e as i32);
        let pty = nix::pty::openpty(None, None).map_err(io)?;
        let path = nix::unistd::ttyname(&pty.slave).map_err(io)?;
        configure_raw(&pty.slave, 115_200)?;
        fcntl(&pty.master, FcntlArg::F_SETFL(OFlag::O_NONBLOCK)).map_err(io)?;
        let name = format!("pty-master:{}", path.display());
        Ok((
            Master {
                master: pty.master,
                _slave: pty.slave,
                name,
            },
            path,
        ))
    }

    impl ByteLink for Master {
        fn read(&mut self, buf: &mut [u8]) -> Result<usize, LinkIoError> {
            match nix::unistd::read(&self.master, buf) {
                Ok(n) => Ok(n),
                Err(Errno::EAGAIN | Errno::EINTR | Errno::EIO) => Ok(0),
                Err(e) => Err(LinkIoError::Os(e as i32)),
            }
        }

        fn write(&mut self, bytes: &[u8]) -> Result<usize, LinkIoError> {
            match nix::unistd::write(&self.master, bytes) {
                Ok(n) => Ok(n),
                Err(Errno::EAGAIN | Errno::EINTR) => Ok(0),
                Err(e) => Err(LinkIoError::Os(e as i32)),
            }
        }

        fn reopen(&mut self) -> Result<(), DeviceError> {
            Ok(())
        }

        fn name(&self) -> &str {
            &self.name
        }
    }
}
