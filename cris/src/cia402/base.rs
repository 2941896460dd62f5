//! A differential base over two CiA 402 drives in profile velocity mode.

use std::f64::consts::PI;
use std::fmt;
use std::time::Duration;

use crate::can::{CanBus, CanFrame, open_bus};
use crate::canopen::pdo::{PdoConfig, PdoDirection, SdoWrite};
use crate::canopen::sdo::SdoProgress;
use crate::canopen::{
    CanOpenFrame, Emcy, HeartbeatConsumer, NmtCommand, NmtState, NodeId, PROFILE_402, PdoEntry,
    PdoMapping, SdoClient, SdoError, classify, encode_nmt, rpdo_cob_id, tpdo_cob_id,
};
use crate::cia402::{MODE_PROFILE_VELOCITY, State, command, enable_controlword, object};
use crate::error::{BaseCommandError, BaseIoError, DeviceError, Fault, LinkIoError};
use crate::link::{Cia402Options, Cia402Spec};
use crate::stats::LinkStats;
use crate::time::Timestamp;
use crate::traits::{Battery, Bumpers, Driver, MobileBase};
use crate::types::{BaseLimits, BatteryState, BumperState, Odometry, Pose2D, Twist, WheelSpeeds};

/// Which wheel a drive turns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Side {
    /// The left wheel.
    Left,
    /// The right wheel.
    Right,
}

impl fmt::Display for Side {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Side::Left => "left",
            Side::Right => "right",
        })
    }
}

/// Configuration of the CiA 402 differential base. The device string's options
/// ([`Cia402Options`]) override the matching fields.
#[derive(Clone, Debug, PartialEq)]
pub struct Cia402Config {
    /// Node id of the left wheel's drive.
    pub left_node: u8,
    /// Node id of the right wheel's drive.
    pub right_node: u8,
    /// Encoder increments per motor revolution (the unit of 0x6064, 0x606C, 0x60FF).
    pub counts_per_rev: u32,
    /// Motor revolutions per wheel revolution.
    pub gear_ratio: f64,
    /// Wheel diameter \[m\].
    pub wheel_diameter: f64,
    /// Distance between the wheels' contact points \[m\].
    pub wheel_base: f64,
    /// Whether the left drive counts backwards (its positive direction drives the robot back).
    pub left_inverted: bool,
    /// Whether the right drive counts backwards (the usual case for a mirrored motor).
    pub right_inverted: bool,
    /// Wheel ground speed limit \[m/s\].
    pub max_wheel_speed: f64,
    /// CAN bitrate of an slcan adapter \[bit/s\] (a SocketCAN interface is set up by the system).
    pub bitrate: u32,
    /// Deadman: no velocity command within this time sets the target velocity to zero.
    pub deadman_timeout: Duration,
    /// The drives' heartbeat period (written to 0x1017).
    pub heartbeat_period: Duration,
    /// Heartbeat consumer timeout: no heartbeat within this time is a lost node.
    pub heartbeat_timeout: Duration,
    /// SDO response timeout during the bring-up.
    pub sdo_timeout: Duration,
    /// Both drives must reach Operation enabled within this time of their NMT start.
    pub enable_timeout: Duration,
    /// The drives send their TPDOs (status, position, velocity) at this period (event timer).
    pub tpdo_period: Duration,
    /// No TPDO within this time (while the drive runs) is a lost node.
    pub pdo_timeout: Duration,
    /// The controlword/target RPDO is re-sent at this interval even when unchanged.
    pub rpdo_refresh: Duration,
    /// RPDO deadline monitoring written to the drives (0x1400:5): a drive that gets no RPDO
    /// for this long stops with an EMCY (the host died). Zero: not configured.
    pub rpdo_deadline: Duration,
    /// An slcan line with no new byte for this long is dropped as truncated.
    pub frame_gap: Duration,
    /// Read the drives' names (0x1008, segmented SDO) during the bring-up.
    pub read_device_name: bool,
}

impl Default for Cia402Config {
    fn default() -> Self {
        Cia402Config {
            left_node: 1,
            right_node: 2,
            counts_per_rev: 4096,
            gear_ratio: 10.0,
            wheel_diameter: 0.15,
            wheel_base: 0.40,
            left_inverted: false,
            right_inverted: false,
            max_wheel_speed: 1.0,
            bitrate: crate::can::DEFAULT_BITRATE,
            deadman_timeout: Duration::from_millis(500),
            heartbeat_period: Duration::from_millis(100),
            heartbeat_timeout: Duration::from_millis(350),
            sdo_timeout: Duration::from_millis(300),
            enable_timeout: Duration::from_secs(2),
            tpdo_period: Duration::from_millis(20),
            pdo_timeout: Duration::from_millis(500),
            rpdo_refresh: Duration::from_millis(100),
            rpdo_deadline: Duration::from_millis(500),
            frame_gap: Duration::from_millis(50),
            read_device_name: true,
        }
    }
}

impl Cia402Config {
    /// This configuration with the options of a device string applied.
    pub fn with_options(mut self, o: &Cia402Options) -> Self {
        if let Some(v) = o.left {
            self.left_node = v;
        }
        if let Some(v) = o.right {
            self.right_node = v;
        }
        if let Some(v) = o.counts_per_rev {
            self.counts_per_rev = v;
        }
        if let Some(v) = o.gear_ratio {
            self.gear_ratio = v;
        }
        if let Some(v) = o.wheel_diameter {
            self.wheel_diameter = v;
        }
        if let Some(v) = o.wheel_base {
            self.wheel_base = v;
        }
        if let Some(v) = o.max_wheel_speed {
            self.max_wheel_speed = v;
        }
        if let Some(v) = o.bitrate {
            self.bitrate = v;
        }
        if let Some(v) = o.invert {
            (self.left_inverted, self.right_inverted) = v.sides();
        }
        self
    }

    /// Wheel travel per encoder increment \[m\]: π · diameter / (increments · gear ratio).
    pub fn metres_per_count(&self) -> f64 {
        PI * self.wheel_diameter / (f64::from(self.counts_per_rev) * self.gear_ratio)
    }

    fn validate(&self, device: &str) -> Result<(), DeviceError> {
        let bad = |reason: String| DeviceError::Config {
            device: device.to_owned(),
            reason,
        };
        for (name, id) in [
            ("left_node", self.left_node),
            ("right_node", self.right_node),
        ] {
            if NodeId::new(id).is_none() {
                return Err(bad(format!("{name} {id} is not a node id (1 to 127)")));
            }
        }
        if self.left_node == self.right_node {
            return Err(bad(format!(
                "left and right drive are the same node ({})",
                self.left_node
            )));
        }
        for (name, v) in [
            ("gear_ratio", self.gear_ratio),
            ("wheel_diameter", self.wheel_diameter),
            ("wheel_base", self.wheel_base),
            ("max_wheel_speed", self.max_wheel_speed),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(format!("{name} must be a positive number, got {v}")));
            }
        }
        if self.counts_per_rev == 0 {
            return Err(bad("counts_per_rev must be positive".into()));
        }
        for (name, d) in [
            ("deadman_timeout", self.deadman_timeout),
            ("heartbeat_period", self.heartbeat_period),
            ("heartbeat_timeout", self.heartbeat_timeout),
            ("sdo_timeout", self.sdo_timeout),
            ("enable_timeout", self.enable_timeout),
            ("tpdo_period", self.tpdo_period),
            ("pdo_timeout", self.pdo_timeout),
            ("rpdo_refresh", self.rpdo_refresh),
            ("frame_gap", self.frame_gap),
        ] {
            if d.is_zero() {
                return Err(bad(format!("{name} must be positive")));
            }
        }
        for (name, d) in [
            ("heartbeat_period", self.heartbeat_period),
            ("tpdo_period", self.tpdo_period),
            ("rpdo_deadline", self.rpdo_deadline),
        ] {
            if d.as_millis() > u128::from(u16::MAX) {
                return Err(bad(format!("{name} must be at most 65535 ms")));
            }
        }
        if self.heartbeat_timeout <= self.heartbeat_period {
            return Err(bad(format!(
                "heartbeat_timeout ({:?}) must exceed heartbeat_period ({:?})",
                self.heartbeat_timeout, self.heartbeat_period
            )));
        }
        if !self.rpdo_deadline.is_zero() && self.rpdo_deadline <= self.rpdo_refresh {
            return Err(bad(format!(
                "rpdo_deadline ({:?}) must exceed rpdo_refresh ({:?})",
                self.rpdo_deadline, self.rpdo_refresh
            )));
        }
        if crate::can::slcan::Bitrate::from_bps(self.bitrate).is_none() {
            return Err(bad(format!("{} bit/s is not a CAN bitrate", self.bitrate)));
        }
        Ok(())
    }
}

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

const NAME_MAX: usize = 32;
const PLAN_MAX: usize = 48;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Step {
    Nmt(NmtCommand),
    ReadDeviceType,
    ReadName,
    Write(SdoWrite),
}

#[derive(Clone, Copy, Debug)]
struct Plan {
    steps: [Step; PLAN_MAX],
    len: usize,
}

impl Plan {
    fn push(&mut self, s: Step) {
        if self.len < PLAN_MAX {
            self.steps[self.len] = s;
            self.len += 1;
        }
    }
}

/// RPDO1: controlword and target velocity.
const RPDO1: [PdoEntry; 2] = [
    PdoEntry::new(object::CONTROLWORD, 0, 16),
    PdoEntry::new(object::TARGET_VELOCITY, 0, 32),
];
/// TPDO1: statusword and position actual.
const TPDO1: [PdoEntry; 2] = [
    PdoEntry::new(object::STATUSWORD, 0, 16),
    PdoEntry::new(object::POSITION_ACTUAL, 0, 32),
];
/// TPDO2: velocity actual.
const TPDO2: [PdoEntry; 1] = [PdoEntry::new(object::VELOCITY_ACTUAL, 0, 32)];

fn mapping(entries: &[PdoEntry]) -> PdoMapping {
    // The three mappings above are valid by construction (checked by a unit test).
    PdoMapping::new(entries).unwrap_or_default()
}

fn ms16(d: Duration) -> u16 {
    u16::try_from(d.as_millis()).unwrap_or(u16::MAX)
}

/// The bring-up of one node: NMT pre-operational, device type, name, heartbeat producer, the
/// three PDOs, profile velocity mode with target 0, NMT start.
fn build_plan(cfg: &Cia402Config, node: NodeId) -> Plan {
    let mut p = Plan {
        steps: [Step::ReadDeviceType; PLAN_MAX],
        len: 0,
    };
    p.push(Step::Nmt(NmtCommand::EnterPreOperational));
    p.push(Step::ReadDeviceType);
    if cfg.read_device_name {
        p.push(Step::ReadName);
    }
    p.push(Step::Write(SdoWrite::new(
        0x1017,
        0,
        u32::from(ms16(cfg.heartbeat_period)),
        2,
    )));
    let pdos = [
        PdoConfig {
            direction: PdoDirection::Receive,
            number: 1,
            cob_id: rpdo_cob_id(1, node),
            transmission_type: 255,
            inhibit_time: 0,
            event_timer_ms: ms16(cfg.rpdo_deadline),
            mapping: mapping(&RPDO1),
        },
        PdoConfig {
            direction: PdoDirection::Transmit,
            number: 1,
            cob_id: tpdo_cob_id(1, node),
            transmission_type: 255,
            inhibit_time: 0,
            event_timer_ms: ms16(cfg.tpdo_period),
            mapping: mapping(&TPDO1),
        },
        PdoConfig {
            direction: PdoDirection::Transmit,
            number: 2,
            cob_id: tpdo_cob_id(2, node),
            transmission_type: 255,
            inhibit_time: 0,
            event_timer_ms: ms16(cfg.tpdo_period),
            mapping: mapping(&TPDO2),
        },
    ];
    for pdo in &pdos {
        for w in pdo.sdo_writes().as_slice() {
            p.push(Step::Write(*w));
        }
    }
    p.push(Step::Write(SdoWrite::new(
        object::MODES_OF_OPERATION,
        0,
        MODE_PROFILE_VELOCITY as u8 as u32,
        1,
    )));
    p.push(Step::Write(SdoWrite::new(object::TARGET_VELOCITY, 0, 0, 4)));
    p.push(Step::Nmt(NmtCommand::Start));
    p
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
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
struct Drive {
    id: NodeId,
    side: Side,
    inverted: bool,
    sdo: SdoClient,
    plan: Plan,
    step: usize,
    stage: Stage,
    started_at: Timestamp,
    hb: HeartbeatConsumer,
    nmt_lost: Option<u8>,
    statusword: Option<u16>,
    position: Option<i32>,
    velocity: i32,
    tpdo_at: Timestamp,
    cw: u16,
    target: i32,
    sent: Option<(u16, i32)>,
    sent_at: Timestamp,
    device_type: Option<u32>,
    name: [u8; NAME_MAX],
    name_len: u8,
    last_emcy: Option<Emcy>,
}

impl Drive {
    fn new(id: NodeId, side: Side, inverted: bool, cfg: &Cia402Config, now: Timestamp) -> Self {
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

    fn restart(&mut self, now: Timestamp) {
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

    fn info(&self) -> DriveInfo {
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

    fn sign(&self) -> f64 {
        if self.inverted { -1.0 } else { 1.0 }
    }
}

/// Reads per update at most this many frames (bounds the work of one step).
const MAX_FRAMES_PER_UPDATE: usize = 256;

/// A differential base over two CiA 402 drives (device strings
/// `cia402:slcan:/dev/ttyACM0@1000000#left=2,right=3`, `cia402:socketcan:can0#left=2,right=3`).
///
/// # Bring-up (non-blocking, in [`Driver::update`])
///
/// For each drive, through its own SDO channel and in parallel: NMT *Enter pre-operational*;
/// read 0x1000 (must be the CiA 402 profile) and 0x1008 (name, segmented; optional); write
/// 0x1017 (heartbeat period); configure RPDO1 (controlword 0x6040 + target velocity 0x60FF,
/// with deadline monitoring 0x1400:5), TPDO1 (statusword 0x6041 + position actual 0x6064) and
/// TPDO2 (velocity actual 0x606C), both event-driven at [`Cia402Config::tpdo_period`]; write
/// 0x6060 = 3 (profile velocity) and 0x60FF = 0; NMT *Start*. Then the controlword walks the
/// state machine (0x06, 0x07, 0x0F; a Fault first gets a fault reset 0x00 → 0x80) until the
/// statusword reports Operation enabled. When both drives are enabled ([`Cia402Base::is_enabled`])
/// the velocity command goes out.
///
/// # Running
///
/// The RPDO carries controlword 0x0F and the wheel's target velocity; it is sent on change and
/// every [`Cia402Config::rpdo_refresh`]. Odometry integrates the position actual values
/// (32-bit wraparound handled); the twist comes from the velocity actual values. **Deadman**:
/// no velocity command within [`Cia402Config::deadman_timeout`] sets the target to zero.
///
/// # Faults
///
/// Heartbeat lost, no TPDO, or an SDO timeout: [`Fault::LinkLost`]. An EMCY error, the
/// statusword leaving Operation enabled, or the node leaving NMT Operational:
/// [`Fault::SafetyStop`]. An SDO abort, a wrong device type, or a drive that does not enable:
/// [`Fault::Protocol`]. On a fault the driver sends target velocity 0 and latches the error;
/// [`Driver::reconnect`] runs the bring-up again (reopening the bus if it was lost).
///
/// # Bumpers and battery
///
/// Drives have neither: [`Bumpers::bumpers`] reports nothing pressed, [`Battery::battery`]
/// reports zeros with capacity 0 (unknown). A robot with bumpers adds them as another device.
#[derive(Debug)]
pub struct Cia402Base<B: CanBus = Box<dyn CanBus>> {
    bus: B,
    device: String,
    cfg: Cia402Config,
    drives: [Drive; 2],
    pose: Pose2D,
    baseline: Option<(i32, i32)>,
    travel: (f64, f64),
    wheels: WheelSpeeds,
    odometry_stamp: Timestamp,
    command: WheelSpeeds,
    last_command: Timestamp,
    deadman_tripped: bool,
    fault: Option<BaseIoError>,
    last_frame_at: Timestamp,
    enabled: bool,
    tpdo1: PdoMapping,
    tpdo2: PdoMapping,
    rpdo1: PdoMapping,
    stats: LinkStats,
    can: Cia402Stats,
}

impl Cia402Base<Box<dyn CanBus>> {
    /// Opens the bus of a `cia402:` device (its options override `cfg`). Cold path; the
    /// bring-up itself runs in [`Driver::update`].
    pub fn open(spec: &Cia402Spec, cfg: Cia402Config, now: Timestamp) -> Result<Self, DeviceError> {
        let cfg = cfg.with_options(&spec.options);
        cfg.validate(&spec.link.to_string())?;
        let bus = open_bus(&spec.link, cfg.bitrate)?;
        Cia402Base::with_bus(bus, cfg, now)
    }
}

impl<B: CanBus> Cia402Base<B> {
    /// Drives the base over any CAN bus (an slcan adapter, a SocketCAN socket, or an in-memory
    /// bus of simulated drives in tests).
    pub fn with_bus(bus: B, cfg: Cia402Config, now: Timestamp) -> Result<Self, DeviceError> {
        let device = bus.name().to_owned();
        cfg.validate(&device)?;
        let node = |id: u8| {
            NodeId::new(id).ok_or_else(|| DeviceError::Config {
                device: device.clone(),
                reason: format!("{id} is not a node id"),
            })
        };
        let drives = [
            Drive::new(
                node(cfg.left_node)?,
                Side::Left,
                cfg.left_inverted,
                &cfg,
                now,
            ),
            Drive::new(
                node(cfg.right_node)?,
                Side::Right,
                cfg.right_inverted,
                &cfg,
                now,
            ),
        ];
        Ok(Cia402Base {
            bus,
            device,
            drives,
            pose: Pose2D::ORIGIN,
            baseline: None,
            travel: (0.0, 0.0),
            wheels: WheelSpeeds::default(),
            odometry_stamp: now,
            command: WheelSpeeds::default(),
            last_command: now,
            deadman_tripped: true,
            fault: None,
            last_frame_at: now,
            enabled: false,
            tpdo1: mapping(&TPDO1),
            tpdo2: mapping(&TPDO2),
            rpdo1: mapping(&RPDO1),
            stats: LinkStats::default(),
            can: Cia402Stats::default(),
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Cia402Config {
        &self.cfg
    }

    /// Whether both drives are in Operation enabled and follow the velocity command.
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// The driver's view of one drive.
    pub fn drive(&self, side: Side) -> DriveInfo {
        self.drives[side as usize].info()
    }

    /// The CANopen counters.
    pub fn can_stats(&self) -> Cia402Stats {
        self.can
    }

    /// The bus counters.
    pub fn bus_stats(&self) -> crate::can::CanStats {
        self.bus.stats()
    }

    /// The distance each wheel travelled since the driver was opened \[m\] (left, right;
    /// forward positive), from the position actual values.
    pub fn wheel_travel(&self) -> (f64, f64) {
        self.travel
    }

    /// The bus.
    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// The bus, mutably (tests drive an in-memory bus through this).
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    fn send(&mut self, f: &CanFrame) -> Result<(), LinkIoError> {
        self.bus.send(f)?;
        Ok(())
    }

    fn pump_rx(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        let mut got = false;
        for _ in 0..MAX_FRAMES_PER_UPDATE {
            let Some(f) = self.bus.recv()? else {
                break;
            };
            got = true;
            self.on_frame(&f, now)?;
        }
        if got {
            self.last_frame_at = now;
        } else if now.saturating_since(self.last_frame_at) > self.cfg.frame_gap {
            self.bus.flush_partial();
        }
        Ok(())
    }

    fn which(&self, node: NodeId) -> Option<usize> {
        self.drives.iter().position(|d| d.id == node)
    }

    fn on_frame(&mut self, f: &CanFrame, now: Timestamp) -> Result<(), BaseIoError> {
        let kind = classify(f);
        let node = match kind {
            CanOpenFrame::Tpdo(_, n)
            | CanOpenFrame::SdoResponse(n)
            | CanOpenFrame::Heartbeat(n)
            | CanOpenFrame::Emcy(n) => n,
            _ => {
                self.can.frames_ignored += 1;
                return Ok(());
            }
        };
        let Some(i) = self.which(node) else {
            self.can.frames_ignored += 1;
            return Ok(());
        };
        if f.is_remote() {
            self.can.frames_ignored += 1;
            return Ok(());
        }
        match kind {
            CanOpenFrame::Tpdo(1, _) => {
                let mut v = [0u32; 2];
                if self.tpdo1.unpack(f.data(), &mut v).is_err() {
                    self.can.bad_length += 1;
                    return Ok(());
                }
                let d = &mut self.drives[i];
                d.statusword = Some(v[0] as u16);
                d.position = Some(v[1] as i32);
                d.tpdo_at = now;
                self.can.tpdos += 1;
            }
            CanOpenFrame::Tpdo(2, _) => {
                let mut v = [0u32; 1];
                if self.tpdo2.unpack(f.data(), &mut v).is_err() {
                    self.can.bad_length += 1;
                    return Ok(());
                }
                self.drives[i].velocity = v[0] as i32;
                self.can.tpdos += 1;
            }
            CanOpenFrame::Tpdo(..) => self.can.frames_ignored += 1,
            CanOpenFrame::Heartbeat(_) => {
                let state = match f.data() {
                    [b] => NmtState::from_code(*b),
                    _ => None,
                };
                let Some(state) = state else {
                    self.can.bad_length += 1;
                    return Ok(());
                };
                self.can.heartbeats += 1;
                let d = &mut self.drives[i];
                d.hb.on_heartbeat(state, now);
                if d.stage == Stage::Enabled {
                    let settled =
                        now.saturating_since(d.started_at) > 2 * self.cfg.heartbeat_period;
                    if state == NmtState::BootUp || (state != NmtState::Operational && settled) {
                        d.nmt_lost = Some(state.code());
                    }
                }
            }
            CanOpenFrame::Emcy(_) => {
                let Ok(e) = Emcy::decode(f) else {
                    self.can.bad_length += 1;
                    return Ok(());
                };
                self.can.emcy += 1;
                let d = &mut self.drives[i];
                d.last_emcy = Some(e);
                // While the drive runs, an error stops the base. During the bring-up the enable
                // sequence resets the fault; one that persists ends as a drive fault when the
                // enable timeout expires.
                if e.is_error() && d.stage == Stage::Enabled {
                    return Err(BaseIoError::DriveFault {
                        node: node.get(),
                        code: e.code,
                    });
                }
            }
            CanOpenFrame::SdoResponse(_) => {
                if f.data().len() != 8 {
                    self.can.bad_length += 1;
                    return Ok(());
                }
                let p = self.drives[i].sdo.on_response(f, now);
                self.on_sdo(i, p, now)?;
            }
            _ => self.can.frames_ignored += 1,
        }
        Ok(())
    }

    fn on_sdo(&mut self, i: usize, p: SdoProgress, now: Timestamp) -> Result<(), BaseIoError> {
        match p {
            SdoProgress::Ignored => {
                self.can.frames_ignored += 1;
                Ok(())
            }
            SdoProgress::Send(f) => {
                self.send(&f)?;
                Ok(())
            }
            SdoProgress::Done => {
                self.can.sdo_transfers += 1;
                let d = &mut self.drives[i];
                let node = d.id.get();
                match d.plan.steps.get(d.step) {
                    Some(Step::ReadDeviceType) => {
                        let data = d.sdo.data();
                        let mut b = [0u8; 4];
                        let n = data.len().min(4);
                        b[..n].copy_from_slice(&data[..n]);
                        let t = u32::from_le_bytes(b);
                        d.device_type = Some(t);
                        if t & 0xFFFF != u32::from(PROFILE_402) {
                            return Err(BaseIoError::WrongDevice {
                                node,
                                device_type: t,
                            });
                        }
                    }
                    Some(Step::ReadName) => {
                        let data = d.sdo.data();
                        let end = data.iter().position(|&b| b == 0).unwrap_or(data.len());
                        let n = end.min(NAME_MAX);
                        d.name[..n].copy_from_slice(&data[..n]);
                        d.name_len = n as u8;
                    }
                    _ => {}
                }
                d.step += 1;
                self.advance_plan(i, now)
            }
            SdoProgress::Failed { error, abort } => {
                if let Some(a) = abort {
                    self.send(&a)?;
                }
                match error {
                    SdoError::Abort { .. } => self.can.sdo_aborts += 1,
                    SdoError::Timeout { .. } => self.can.sdo_timeouts += 1,
                    _ => {}
                }
                let d = &mut self.drives[i];
                // A drive without a name (0x1008 absent) is fine.
                if d.plan.steps.get(d.step) == Some(&Step::ReadName)
                    && matches!(error, SdoError::Abort { .. })
                {
                    d.step += 1;
                    return self.advance_plan(i, now);
                }
                Err(BaseIoError::Sdo {
                    node: d.id.get(),
                    error,
                })
            }
        }
    }

    /// Sends the next steps of drive `i`'s plan (NMT commands need no answer; an SDO step
    /// waits for its response).
    fn advance_plan(&mut self, i: usize, now: Timestamp) -> Result<(), BaseIoError> {
        loop {
            let d = &mut self.drives[i];
            if d.stage != Stage::Configuring || !d.sdo.is_idle() {
                return Ok(());
            }
            if d.step >= d.plan.len {
                d.stage = Stage::Enabling { since: now };
                d.started_at = now;
                d.tpdo_at = now;
                d.sent = None;
                return Ok(());
            }
            let id = d.id;
            let frame = match d.plan.steps[d.step] {
                Step::Nmt(cmd) => {
                    d.step += 1;
                    self.can.nmt_sent += 1;
                    let f = encode_nmt(cmd, Some(id));
                    self.send(&f)?;
                    continue;
                }
                Step::ReadDeviceType => d.sdo.upload(0x1000, 0, now),
                Step::ReadName => d.sdo.upload(0x1008, 0, now),
                Step::Write(w) => {
                    let (b, n) = w.bytes();
                    d.sdo.download(w.index, w.sub, &b[..n], now)
                }
            };
            match frame {
                Ok(f) => {
                    self.send(&f)?;
                    return Ok(());
                }
                Err(error) => {
                    return Err(BaseIoError::Sdo {
                        node: id.get(),
                        error,
                    });
                }
            }
        }
    }

    fn check_drive(&mut self, i: usize, now: Timestamp) -> Result<(), BaseIoError> {
        let node = self.drives[i].id.get();
        if self.drives[i].hb.check(now) {
            self.can.heartbeat_lost += 1;
            self.stats.stale += 1;
            return Err(BaseIoError::HeartbeatLost { node });
        }
        if let Some(p) = self.drives[i].sdo.poll(now) {
            self.on_sdo(i, p, now)?;
        }
        let d = &mut self.drives[i];
        match d.stage {
            Stage::Configuring => self.advance_plan(i, now)?,
            Stage::Enabling { since } => {
                if let Some(sw) = d.statusword {
                    match State::from_statusword(sw) {
                        Some(State::OperationEnabled) => d.stage = Stage::Enabled,
                        Some(s) => {
                            let cw = enable_controlword(s, d.cw);
                            if cw == command::FAULT_RESET && d.cw != cw {
                                self.can.fault_resets += 1;
                            }
                            d.cw = cw;
                        }
                        None => {}
                    }
                }
                let d = &self.drives[i];
                if d.stage != Stage::Enabled {
                    if now.saturating_since(since) > self.cfg.enable_timeout {
                        let sw = d.statusword.unwrap_or(0);
                        if matches!(
                            State::from_statusword(sw),
                            Some(State::Fault | State::FaultReactionActive)
                        ) {
                            return Err(BaseIoError::DriveFault {
                                node,
                                code: d.last_emcy.map_or(0, |e| e.code),
                            });
                        }
                        return Err(BaseIoError::EnableTimeout {
                            node,
                            statusword: d.statusword.unwrap_or(0),
                        });
                    }
                    if now.saturating_since(d.tpdo_at) > self.cfg.pdo_timeout {
                        self.stats.stale += 1;
                        return Err(BaseIoError::PdoTimeout { node });
                    }
                }
            }
            Stage::Enabled => {
                if let Some(state) = d.nmt_lost {
                    return Err(BaseIoError::NmtStateLost { node, state });
                }
                let sw = d.statusword.unwrap_or(0);
                match State::from_statusword(sw) {
                    Some(State::OperationEnabled) => {}
                    Some(State::Fault | State::FaultReactionActive) => {
                        return Err(BaseIoError::DriveFault {
                            node,
                            code: d.last_emcy.map_or(0, |e| e.code),
                        });
                    }
                    _ => {
                        return Err(BaseIoError::DriveStateLost {
                            node,
                            statusword: sw,
                        });
                    }
                }
                if now.saturating_since(d.tpdo_at) > self.cfg.pdo_timeout {
                    self.stats.stale += 1;
                    return Err(BaseIoError::PdoTimeout { node });
                }
            }
            Stage::Released => {}
        }
        Ok(())
    }

    fn counts_per_second(&self, v: f64, d: &Drive) -> i32 {
        let c = v * d.sign() / self.cfg.metres_per_count();
        c.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }

    fn send_rpdos(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        for i in 0..2 {
            let d = &self.drives[i];
            if !matches!(d.stage, Stage::Enabling { .. } | Stage::Enabled) {
                continue;
            }
            let target = if self.enabled {
                let v = match d.side {
                    Side::Left => self.command.left,
                    Side::Right => self.command.right,
                };
                self.counts_per_second(v, d)
            } else {
                0
            };
            let due = d.sent != Some((d.cw, target))
                || now.saturating_since(d.sent_at) >= self.cfg.rpdo_refresh;
            if due {
                let cob = rpdo_cob_id(1, d.id);
                let f = self.rpdo1.pack(cob, &[u32::from(d.cw), target as u32]);
                let sent = self.bus.send(&f)?;
                let d = &mut self.drives[i];
                d.target = target;
                if sent {
                    d.sent = Some((d.cw, target));
                    d.sent_at = now;
                    self.can.rpdos_sent += 1;
                }
            }
        }
        Ok(())
    }

    fn integrate(&mut self, now: Timestamp) {
        let (Some(l), Some(r)) = (self.drives[0].position, self.drives[1].position) else {
            return;
        };
        let k = self.cfg.metres_per_count();
        let (sl, sr) = (self.drives[0].sign(), self.drives[1].sign());
        self.wheels = WheelSpeeds {
            left: f64::from(self.drives[0].velocity) * k * sl,
            right: f64::from(self.drives[1].velocity) * k * sr,
        };
        match self.baseline {
            None => self.baseline = Some((l, r)),
            Some((bl, br)) if (bl, br) != (l, r) => {
                let dl = f64::from(l.wrapping_sub(bl)) * k * sl;
                let dr = f64::from(r.wrapping_sub(br)) * k * sr;
                self.pose
                    .integrate(0.5 * (dl + dr), (dr - dl) / self.cfg.wheel_base);
                self.travel.0 += dl;
                self.travel.1 += dr;
                self.baseline = Some((l, r));
            }
            Some(_) => {}
        }
        self.odometry_stamp = now;
    }

    fn step(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        self.pump_rx(now)?;
        if self.drives.iter().all(|d| d.stage == Stage::Released) {
            self.bus.flush()?;
            return Ok(());
        }
        for i in 0..2 {
            self.check_drive(i, now)?;
        }
        let both = self.drives.iter().all(|d| d.stage == Stage::Enabled);
        if both && !self.enabled {
            self.can.enables += 1;
            tracing::info!(device = %self.device, "both drives in Operation enabled");
        }
        self.enabled = both;
        if !self.deadman_tripped
            && now.saturating_since(self.last_command) > self.cfg.deadman_timeout
        {
            self.deadman_tripped = true;
            if self.command != WheelSpeeds::default() {
                self.stats.deadman_stops += 1;
            }
            self.command = WheelSpeeds::default();
        }
        self.send_rpdos(now)?;
        self.bus.flush()?;
        self.integrate(now);
        Ok(())
    }

    /// Quick stop (controlword 0x02) to both drives now: they brake on their quick stop ramp
    /// (0x6085) and, with quick stop option code 2, end in Switch on disabled. The base is
    /// released like after [`Driver::shutdown`] (the drives stay NMT Operational);
    /// [`Driver::reconnect`] brings it back. Cold path.
    pub fn quick_stop(&mut self) -> Result<(), DeviceError> {
        for i in 0..2 {
            let d = &self.drives[i];
            if matches!(d.stage, Stage::Enabling { .. } | Stage::Enabled) {
                let f = self
                    .rpdo1
                    .pack(rpdo_cob_id(1, d.id), &[u32::from(command::QUICK_STOP), 0]);
                self.bus.send(&f).map_err(|error| DeviceError::Write {
                    device: self.device.clone(),
                    error,
                })?;
                self.can.rpdos_sent += 1;
            }
            let d = &mut self.drives[i];
            d.stage = Stage::Released;
            d.cw = command::QUICK_STOP;
            d.target = 0;
        }
        self.enabled = false;
        self.command = WheelSpeeds::default();
        self.bus.flush().map_err(|error| DeviceError::Write {
            device: self.device.clone(),
            error,
        })
    }

    /// Best effort: target velocity 0 to both drives now (keeps the controlword).
    fn send_zero(&mut self) {
        for i in 0..2 {
            let d = &self.drives[i];
            if matches!(d.stage, Stage::Enabling { .. } | Stage::Enabled) {
                let f = self.rpdo1.pack(rpdo_cob_id(1, d.id), &[u32::from(d.cw), 0]);
                if self.bus.send(&f).unwrap_or(false) {
                    self.can.rpdos_sent += 1;
                }
                let d = &mut self.drives[i];
                d.target = 0;
                d.sent = Some((d.cw, 0));
            }
        }
        let _ = self.bus.flush();
    }

    fn raise(&mut self, e: BaseIoError) {
        match e.fault() {
            Fault::LinkLost => {
                if matches!(e, BaseIoError::Link(_)) {
                    self.stats.link_lost += 1;
                }
            }
            Fault::SafetyStop => self.stats.safety_stops += 1,
            Fault::Protocol => {}
        }
        tracing::warn!(device = %self.device, "{e}");
        self.fault = Some(e);
        self.enabled = false;
        self.command = WheelSpeeds::default();
        self.deadman_tripped = true;
        if !matches!(e, BaseIoError::Link(_)) {
            self.send_zero();
        }
    }
}

impl<B: CanBus> Driver for Cia402Base<B> {
    fn device(&self) -> &str {
        &self.device
    }

    fn update(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        if let Some(e) = self.fault {
            if !matches!(e, BaseIoError::Link(_)) {
                // Keep draining so that the counters stay current; faults are latched.
                for _ in 0..MAX_FRAMES_PER_UPDATE {
                    match self.bus.recv() {
                        Ok(Some(f)) => {
                            let _ = self.on_frame(&f, now);
                        }
                        _ => break,
                    }
                }
                let _ = self.bus.flush();
            }
            return Err(e);
        }
        match self.step(now) {
            Ok(()) => Ok(()),
            Err(e) => {
                self.raise(e);
                Err(e)
            }
        }
    }

    fn latched_error(&self) -> Option<BaseIoError> {
        self.fault
    }

    fn reconnect(&mut self, now: Timestamp) -> Result<(), DeviceError> {
        if matches!(self.fault, Some(BaseIoError::Link(_))) {
            self.bus.reopen()?;
        }
        for d in &mut self.drives {
            d.restart(now);
        }
        self.baseline = None;
        self.wheels = WheelSpeeds::default();
        self.command = WheelSpeeds::default();
        self.fault = None;
        self.enabled = false;
        self.deadman_tripped = true;
        self.last_command = now;
        self.last_frame_at = now;
        self.stats.reconnects += 1;
        tracing::info!(device = %self.device, "bring-up restarted");
        Ok(())
    }

    fn shutdown(&mut self) -> Result<(), DeviceError> {
        for i in 0..2 {
            let d = &self.drives[i];
            if matches!(d.stage, Stage::Enabling { .. } | Stage::Enabled) {
                let f = self
                    .rpdo1
                    .pack(rpdo_cob_id(1, d.id), &[u32::from(command::SHUTDOWN), 0]);
                self.bus.send(&f).map_err(|error| DeviceError::Write {
                    device: self.device.clone(),
                    error,
                })?;
                self.can.rpdos_sent += 1;
            }
            let id = self.drives[i].id;
            self.bus
                .send(&encode_nmt(NmtCommand::EnterPreOperational, Some(id)))
                .map_err(|error| DeviceError::Write {
                    device: self.device.clone(),
                    error,
                })?;
            self.can.nmt_sent += 1;
            let d = &mut self.drives[i];
            d.stage = Stage::Released;
            d.cw = command::SHUTDOWN;
            d.target = 0;
        }
        self.enabled = false;
        self.command = WheelSpeeds::default();
        // Cold path: give the link a moment if its output is full.
        for _ in 0..200 {
            self.bus.flush().map_err(|error| DeviceError::Write {
                device: self.device.clone(),
                error,
            })?;
            if self.bus.tx_pending() == 0 {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Err(DeviceError::Write {
            device: self.device.clone(),
            error: LinkIoError::Os(nix::libc::EAGAIN),
        })
    }

    fn link_stats(&self) -> LinkStats {
        let b = self.bus.stats();
        LinkStats {
            bytes_received: b.bytes_received,
            bytes_sent: b.bytes_sent,
            frames_ok: b.frames_received.saturating_sub(self.can.bad_length),
            truncated: b.truncated,
            malformed: b.malformed + b.fd_frames_dropped + self.can.bad_length,
            garbage_bytes: b.garbage_bytes,
            bytes_discarded: b.bytes_discarded,
            rx_overflow: b.rx_overflow,
            tx_dropped: b.tx_dropped,
            ..self.stats
        }
    }

    fn fault_report(&self) -> Option<DeviceError> {
        self.fault.map(|error| DeviceError::Fault {
            device: self.device.clone(),
            error,
            last_rejected: self.bus.last_rejected(),
        })
    }
}

impl<B: CanBus> MobileBase for Cia402Base<B> {
    fn set_twist(&mut self, twist: Twist, now: Timestamp) -> Result<(), BaseCommandError> {
        if let Some(e) = self.fault {
            self.stats.commands_rejected += 1;
            return Err(BaseCommandError::Faulted(e.fault()));
        }
        if !twist.is_finite() {
            self.stats.commands_rejected += 1;
            return Err(BaseCommandError::NonFinite);
        }
        let mut w = WheelSpeeds::from_twist(twist, self.cfg.wheel_base);
        if w.limit(self.cfg.max_wheel_speed) {
            self.stats.commands_limited += 1;
        }
        self.command = w;
        self.last_command = now;
        self.deadman_tripped = false;
        Ok(())
    }

    fn stop(&mut self, now: Timestamp) {
        self.command = WheelSpeeds::default();
        self.last_command = now;
    }

    fn odometry(&self) -> Odometry {
        Odometry {
            pose: self.pose,
            twist: self.wheels.to_twist(self.cfg.wheel_base),
            stamp: self.odometry_stamp,
        }
    }

    fn reset_odometry(&mut self, pose: Pose2D) {
        self.pose = pose;
    }

    fn wheel_speeds(&self) -> WheelSpeeds {
        self.wheels
    }

    fn limits(&self) -> BaseLimits {
        BaseLimits::differential(self.cfg.wheel_base, self.cfg.max_wheel_speed)
    }
}

impl<B: CanBus> Bumpers for Cia402Base<B> {
    /// Drives have no bumpers: nothing is ever pressed.
    fn bumpers(&self) -> BumperState {
        BumperState {
            stamp: self.odometry_stamp,
            ..BumperState::default()
        }
    }
}

impl<B: CanBus> Battery for Cia402Base<B> {
    /// Drives report no battery: zeros, capacity 0 (unknown).
    fn battery(&self) -> BatteryState {
        BatteryState {
            stamp: self.odometry_stamp,
            ..BatteryState::default()
        }
    }
}

impl<B: CanBus> Drop for Cia402Base<B> {
    /// Dropping the driver sends target velocity 0 (best effort); the drives' RPDO deadline
    /// monitoring then disables them once no master refreshes them. [`Driver::shutdown`]
    /// releases them explicitly.
    fn drop(&mut self) {
        self.send_zero();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pdo_mappings_are_valid() {
        assert!(PdoMapping::new(&RPDO1).is_ok());
        assert!(PdoMapping::new(&TPDO1).is_ok());
        assert!(PdoMapping::new(&TPDO2).is_ok());
        assert_eq!(mapping(&RPDO1).byte_len(), 6);
    }

    #[test]
    fn the_plan_of_a_node() {
        let cfg = Cia402Config::default();
        let p = build_plan(&cfg, NodeId::new(2).unwrap());
        let steps = &p.steps[..p.len];
        assert_eq!(steps[0], Step::Nmt(NmtCommand::EnterPreOperational));
        assert_eq!(steps[1], Step::ReadDeviceType);
        assert_eq!(steps[2], Step::ReadName);
        assert_eq!(steps[3], Step::Write(SdoWrite::new(0x1017, 0, 100, 2)));
        assert!(steps.contains(&Step::Write(SdoWrite::new(0x1400, 5, 500, 2))));
        assert!(steps.contains(&Step::Write(SdoWrite::new(0x1600, 2, 0x60FF_0020, 4))));
        assert!(steps.contains(&Step::Write(SdoWrite::new(0x1A00, 2, 0x6064_0020, 4))));
        assert!(steps.contains(&Step::Write(SdoWrite::new(0x1A01, 1, 0x606C_0020, 4))));
        assert_eq!(
            steps[p.len - 3],
            Step::Write(SdoWrite::new(0x6060, 0, 3, 1))
        );
        assert_eq!(steps[p.len - 1], Step::Nmt(NmtCommand::Start));
        assert!(p.len < PLAN_MAX);
    }

    #[test]
    fn configuration_is_checked_and_options_apply() {
        let o = crate::link::DeviceSpec::parse(
            "cia402:socketcan:can0#left=5,right=6,invert=right,gear=20",
        )
        .unwrap();
        let crate::link::DeviceSpec::Cia402(spec) = o else {
            panic!()
        };
        let c = Cia402Config::default().with_options(&spec.options);
        assert_eq!((c.left_node, c.right_node), (5, 6));
        assert!(!c.left_inverted && c.right_inverted);
        assert_eq!(c.gear_ratio, 20.0);
        let k = c.metres_per_count();
        assert!((k - PI * 0.15 / (4096.0 * 20.0)).abs() < 1e-15);
        let bad = Cia402Config {
            heartbeat_timeout: Duration::from_millis(50),
            ..Cia402Config::default()
        };
        let e = bad.validate("socketcan:can0").unwrap_err().to_string();
        assert!(e.contains("heartbeat_timeout"), "{e}");
        let bad = Cia402Config {
            right_node: 1,
            ..Cia402Config::default()
        };
        let e = bad.validate("socketcan:can0").unwrap_err().to_string();
        assert_eq!(
            e,
            "socketcan:can0: invalid configuration: left and right drive are the same node (1)"
        );
    }
}
