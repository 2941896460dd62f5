//! One simulated drive: its state, NMT, the 402 state machine, heartbeats, PDOs. The object
//! dictionary and the SDO server are in the submodules.

mod dictionary;
mod sdo_server;

use std::time::Duration;

use cris::Timestamp;
use cris::can::{CanFrame, CanId};
use cris::canopen::{
    CanOpenFrame, Emcy, NmtCommand, NmtState, NodeId, PdoEntry, classify, encode_heartbeat,
};
use cris::cia402::{
    DeviceStateMachine, MODE_PROFILE_VELOCITY, SW_REMOTE, SW_TARGET_REACHED, State, object,
};

/// The longest string object (0x1008, 0x2000), in bytes.
pub const STRING_MAX: usize = 32;

/// EMCY code of an RPDO deadline miss ("RPDO timeout").
pub const EMCY_RPDO_TIMEOUT: u16 = 0x8250;

/// EMCY code of a heartbeat consumer timeout ("life guard error or heartbeat error").
pub const EMCY_HEARTBEAT: u16 = 0x8130;

/// The most entries a simulated drive's heartbeat consumer (0x1016) can have.
pub const CONSUMER_MAX: usize = 4;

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
    /// Whether 0x1400/0x1401 have sub-index 5 (the RPDO deadline, optional in CiA 301).
    pub rpdo_event_timer: bool,
    /// The entries of the heartbeat consumer 0x1016 (0: the drive has no 0x1016; at most
    /// [`CONSUMER_MAX`]).
    pub consumer_entries: u8,
    /// 0x6007 at power-up, what the drive does when its heartbeat consumer times out: 0 nothing,
    /// 1 fault (EMCY 0x8130), 2 disable voltage, 3 quick stop. NMT goes to pre-operational
    /// in every case (0x1029:1 = 0, the CiA 301 default).
    pub abort_connection: i16,
    /// Fixed (read-only) mappings of RPDO1, RPDO2, TPDO1, TPDO2, as their entries
    /// (`index << 16 | sub << 8 | bits`); `None`: configurable.
    pub fixed_mappings: [Option<&'static [u32]>; 4],
}

impl Default for DriveSimConfig {
    fn default() -> Self {
        DriveSimConfig {
            node: 1,
            name: "opros simulated CiA 402 drive".into(),
            device_type: 0x0002_0192,
            initial_position: 0,
            heartbeat_ms: 0,
            rpdo_event_timer: true,
            consumer_entries: 1,
            abort_connection: 1,
            fixed_mappings: [None; 4],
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

/// The PDOs with the fixed mappings applied (their entries in place, the count set).
fn fixed(mut pdos: [Pdo; 2], maps: &[Option<&'static [u32]>]) -> [Pdo; 2] {
    for (p, m) in pdos.iter_mut().zip(maps) {
        if let Some(entries) = m {
            let n = entries.len().min(8);
            p.map.entries[..n].copy_from_slice(&entries[..n]);
            p.map.count = n as u8;
        }
    }
    pdos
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
    /// Heartbeat consumer timeouts (a watched producer fell silent).
    pub consumer_timeouts: u64,
    /// SYNC messages received.
    pub syncs: u64,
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
    /// 0x1016 entries 1.. (`node << 16 | ms`; 0 unused).
    pub consumer: [u32; CONSUMER_MAX],
    /// How long the watched producer had been silent when the consumer last timed out.
    pub last_consumer_silence: Option<Duration>,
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
    rpdo_event_timer: bool,
    consumer_entries: u8,
    consumer: [u32; CONSUMER_MAX],
    consumer_last: [Option<Timestamp>; CONSUMER_MAX],
    last_consumer_silence: Option<Duration>,
    abort_connection: i16,
    fixed_mappings: [Option<&'static [u32]>; 4],
    sync_count: u32,
    pending_rpdo: [Option<CanFrame>; 2],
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

pub use crate::node::Out;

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
            rpdo_event_timer: cfg.rpdo_event_timer,
            consumer_entries: cfg.consumer_entries.min(CONSUMER_MAX as u8),
            consumer: [0; CONSUMER_MAX],
            consumer_last: [None; CONSUMER_MAX],
            last_consumer_silence: None,
            abort_connection: cfg.abort_connection,
            fixed_mappings: cfg.fixed_mappings,
            sync_count: 0,
            pending_rpdo: [None; 2],
            rpdo: fixed(default_pdos(node, 0x200), &cfg.fixed_mappings[..2]),
            tpdo: fixed(default_pdos(node, 0x180), &cfg.fixed_mappings[2..]),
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
        self.rpdo = fixed(default_pdos(self.node, 0x200), &self.fixed_mappings[..2]);
        self.tpdo = fixed(default_pdos(self.node, 0x180), &self.fixed_mappings[2..]);
        self.consumer = [0; CONSUMER_MAX];
        self.consumer_last = [None; CONSUMER_MAX];
        self.pending_rpdo = [None; 2];
        self.sync_count = 0;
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
            consumer: self.consumer,
            last_consumer_silence: self.last_consumer_silence,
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

    /// Schedules a fault with EMCY `code` for the next [`DriveSim::step`] (a thread that does
    /// not own the bus, e.g. a bring-up console, injects faults this way).
    pub fn schedule_fault(&mut self, code: u16) {
        self.pending_fault = Some(code);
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
        self.velocity =
            if self.sm.state() == State::OperationEnabled && self.mode == MODE_PROFILE_VELOCITY {
                self.target_velocity
            } else {
                0
            };
    }

    /// Advances the drive to `now`: integrates the position, completes fault reactions and
    /// quick stops, checks the RPDO deadline, sends heartbeats and TPDOs.
    pub fn step(&mut self, now: Timestamp, out: Out<'_>) {
        if let Some(code) = self.pending_fault.take() {
            self.inject_fault(code, out);
        }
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
        self.check_consumers(now, out);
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
                // Synchronous TPDOs (transmission type 1..240) go out on SYNC only.
                if !p.valid() || p.comm.transmission_type <= 240 {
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
        // The COB-ID is masked to 11 bits and `at` is at most 8: the frame always builds.
        if let Ok(f) = CanFrame::new(CanId::Standard(p.cob()), &d[..at.min(8)]) {
            self.emit(out, f);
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

    /// The heartbeat consumer (CiA 301): a watched producer silent for longer than its
    /// consumer time (timing starts at its first heartbeat) is a heartbeat event: EMCY 0x8130,
    /// the reaction of 0x6007, NMT pre-operational.
    fn check_consumers(&mut self, now: Timestamp, out: Out<'_>) {
        for k in 0..usize::from(self.consumer_entries) {
            let e = self.consumer[k];
            let ms = u64::from(e & 0xFFFF);
            let Some(last) = self.consumer_last[k] else {
                continue;
            };
            if e == 0 || ms == 0 {
                continue;
            }
            let silence = now.saturating_since(last);
            if silence <= Duration::from_millis(ms) {
                continue;
            }
            self.counters.consumer_timeouts += 1;
            self.consumer_last[k] = None;
            self.last_consumer_silence = Some(silence);
            match self.abort_connection {
                1 => self.inject_fault(EMCY_HEARTBEAT, out),
                other => {
                    self.error_register |= 0x10;
                    let emcy = Emcy {
                        code: EMCY_HEARTBEAT,
                        register: self.error_register,
                        vendor: [0; 5],
                    };
                    self.counters.emcy += 1;
                    let f = emcy.encode(self.node);
                    self.emit(out, f);
                    match other {
                        2 => {
                            self.sm.on_controlword(0x0000);
                        }
                        3 => self.sm.quick_stop(),
                        _ => {}
                    }
                    self.update_velocity();
                }
            }
            if self.nmt == NmtState::Operational {
                self.nmt = NmtState::PreOperational;
            }
        }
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
                    if self.rpdo[i].comm.transmission_type <= 240 {
                        // Synchronous: applied at the next SYNC.
                        self.pending_rpdo[i] = Some(*frame);
                        self.last_rpdo = Some(now);
                    } else {
                        self.on_rpdo(i, frame, now, out);
                    }
                }
            }
            CanOpenFrame::Heartbeat(producer) => {
                for k in 0..usize::from(self.consumer_entries) {
                    let e = self.consumer[k];
                    if e != 0 && (e >> 16) & 0xFF == u32::from(producer.get()) && e & 0xFFFF != 0 {
                        self.consumer_last[k] = Some(now);
                    }
                }
            }
            CanOpenFrame::Sync if self.nmt == NmtState::Operational => {
                self.counters.syncs += 1;
                self.sync_count = self.sync_count.wrapping_add(1);
                for i in 0..2 {
                    if let Some(f) = self.pending_rpdo[i].take() {
                        self.on_rpdo(i, &f, now, out);
                    }
                }
                for i in 0..2 {
                    let p = self.tpdo[i];
                    let tt = u32::from(p.comm.transmission_type);
                    if p.valid() && (1..=240).contains(&tt) && self.sync_count.is_multiple_of(tt) {
                        self.send_tpdo(i, out);
                    }
                }
            }
            _ => {}
        }
    }
}

impl crate::node::SimNode for DriveSim {
    fn node_id(&self) -> u8 {
        self.node.get()
    }

    fn boot(&mut self, now: Timestamp, out: Out<'_>) {
        DriveSim::boot(self, now, out);
    }

    fn step(&mut self, now: Timestamp, out: Out<'_>) {
        DriveSim::step(self, now, out);
    }

    fn receive(&mut self, frame: &CanFrame, now: Timestamp, out: Out<'_>) {
        DriveSim::receive(self, frame, now, out);
    }
}
