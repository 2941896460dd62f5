//! The iRobot Create 2 driver: Open Interface over a serial link.

use std::time::Duration;

use crate::byte_link::ByteLink;
use crate::create2::codec::{
    self, MAX_FRAME_LEN, OiMode, Sensor, decode_sensor, encode_drive_direct, encode_opcode,
    encode_stream, opcode,
};
use crate::create2::odometry::{EncoderGeometry, EncoderOdometry};
use crate::create2::parser::{StreamLayout, StreamParser};
use crate::error::{BaseCommandError, BaseIoError, DeviceError, Fault, LinkIoError, RejectedFrame};
use crate::limit::check_twist;
use crate::link::Link;
use crate::serial::SerialPort;
use crate::stats::LinkStats;
use crate::time::Timestamp;
use crate::traits::{Battery, Bumpers, Driver, MobileBase};
use crate::types::{BaseLimits, BatteryState, BumperState, Odometry, Pose2D, Twist, WheelSpeeds};

/// The packets the driver streams: bumps and wheel drops, the four cliff sensors, voltage,
/// current, charge, capacity, OI mode, left and right encoder counts.
pub const DRIVER_STREAM: [u8; 12] = [7, 9, 10, 11, 12, 22, 23, 25, 26, 35, 43, 44];

/// The OI mode the driver puts the robot in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ControlMode {
    /// Safe (131): the robot itself stops and drops to Passive on a cliff or wheel drop.
    Safe,
    /// Full (132): no safety reactions by the robot (the driver's own checks still apply).
    Full,
}

impl ControlMode {
    fn opcode(self) -> u8 {
        match self {
            ControlMode::Safe => opcode::SAFE,
            ControlMode::Full => opcode::FULL,
        }
    }

    fn oi_mode(self) -> OiMode {
        match self {
            ControlMode::Safe => OiMode::Safe,
            ControlMode::Full => OiMode::Full,
        }
    }
}

/// Configuration of the Create 2 driver.
#[derive(Clone, Debug, PartialEq)]
pub struct Create2Config {
    /// The mode to arm the robot in.
    pub control_mode: ControlMode,
    /// Encoder and wheel geometry.
    pub geometry: EncoderGeometry,
    /// Wheel speed limit \[m/s\], at most 0.5.
    pub max_wheel_speed: f64,
    /// Deadman: the driver sends zero wheel speeds when no command arrived within this time
    /// (the Create has no command watchdog of its own).
    pub deadman_timeout: Duration,
    /// Stale stream: no valid frame within this time is a fault.
    pub stale_timeout: Duration,
    /// The robot must report the commanded mode within this time after arming.
    pub arm_timeout: Duration,
    /// Pause between Start and the mode and stream commands.
    pub start_settle: Duration,
    /// The robot's stream period (15 ms on a Create 2); the time base of the velocity estimate.
    pub stream_period: Duration,
    /// The current wheel command is re-sent at this interval even when unchanged.
    pub resend_interval: Duration,
    /// A partial frame with no new byte for this long is dropped as truncated.
    pub frame_gap: Duration,
    /// Raise a safety stop on a wheel drop.
    pub stop_on_wheel_drop: bool,
    /// Raise a safety stop on a cliff sensor.
    pub stop_on_cliff: bool,
}

impl Default for Create2Config {
    fn default() -> Self {
        Create2Config {
            control_mode: ControlMode::Safe,
            geometry: EncoderGeometry::default(),
            max_wheel_speed: 0.5,
            deadman_timeout: Duration::from_millis(500),
            stale_timeout: Duration::from_millis(500),
            arm_timeout: Duration::from_secs(1),
            start_settle: Duration::from_millis(50),
            stream_period: Duration::from_millis(15),
            resend_interval: Duration::from_millis(200),
            frame_gap: Duration::from_millis(50),
            stop_on_wheel_drop: true,
            stop_on_cliff: true,
        }
    }
}

impl Create2Config {
    fn validate(&self, device: &str) -> Result<(), DeviceError> {
        let bad = |reason: String| DeviceError::Config {
            device: device.to_owned(),
            reason,
        };
        if !self.geometry.is_valid() {
            return Err(bad(format!(
                "encoder geometry must be positive numbers: {:?}",
                self.geometry
            )));
        }
        if !(self.max_wheel_speed > 0.0 && self.max_wheel_speed <= 0.5) {
            return Err(bad(format!(
                "max_wheel_speed must be in (0, 0.5] m/s, got {}",
                self.max_wheel_speed
            )));
        }
        for (name, d) in [
            ("deadman_timeout", self.deadman_timeout),
            ("stale_timeout", self.stale_timeout),
            ("arm_timeout", self.arm_timeout),
            ("stream_period", self.stream_period),
            ("resend_interval", self.resend_interval),
            ("frame_gap", self.frame_gap),
        ] {
            if d.is_zero() {
                return Err(bad(format!("{name} must be positive")));
            }
        }
        Ok(())
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Arm {
    /// Start sent; waiting `start_settle` before the mode and stream commands.
    Starting { since: Timestamp },
    /// Mode and stream sent; waiting for a frame reporting the mode.
    Arming { since: Timestamp },
    /// The robot reported the commanded mode.
    Armed,
    /// Shut down (Stop sent).
    Stopped,
}

const TX_CAPACITY: usize = 96;

#[derive(Clone, Debug)]
struct TxQueue {
    buf: [u8; TX_CAPACITY],
    len: usize,
}

impl TxQueue {
    fn new() -> Self {
        TxQueue {
            buf: [0; TX_CAPACITY],
            len: 0,
        }
    }

    fn push(&mut self, bytes: &[u8]) -> bool {
        if self.len + bytes.len() > TX_CAPACITY {
            return false;
        }
        self.buf[self.len..self.len + bytes.len()].copy_from_slice(bytes);
        self.len += bytes.len();
        true
    }

    fn flush(&mut self, t: &mut impl ByteLink) -> Result<usize, LinkIoError> {
        let mut total = 0;
        while self.len > 0 {
            let n = t.write(&self.buf[..self.len])?;
            if n == 0 {
                break;
            }
            self.buf.copy_within(n..self.len, 0);
            self.len -= n;
            total += n;
        }
        Ok(total)
    }
}

/// Reads per update at most this many times (bounds the work of one step).
const MAX_READS_PER_UPDATE: usize = 16;

/// The iRobot Create 2 driver (device string `create2:serial:/dev/ttyUSB0@115200`).
///
/// Opening sends Start (128); after [`Create2Config::start_settle`] the first update sends the
/// control mode (Safe 131 or Full 132) and Stream (148) of [`DRIVER_STREAM`]; the driver is
/// *armed* once a frame reports the commanded mode. Wheel commands go out as Drive Direct (145)
/// when they change and every [`Create2Config::resend_interval`].
#[derive(Debug)]
pub struct Create2<L: ByteLink = SerialPort> {
    link: L,
    device: String,
    cfg: Create2Config,
    parser: StreamParser,
    odo: EncoderOdometry,
    odometry_stamp: Timestamp,
    bumpers: BumperState,
    battery: BatteryState,
    mode: Option<OiMode>,
    tx: TxQueue,
    target: (i16, i16),
    sent: Option<(i16, i16)>,
    sent_at: Timestamp,
    last_command: Timestamp,
    deadman_tripped: bool,
    arm: Arm,
    fault: Option<BaseIoError>,
    last_frame_at: Timestamp,
    last_byte_at: Timestamp,
    bytes_since_frame: u64,
    dropped_at_last_frame: u64,
    stats: LinkStats,
}

impl Create2<SerialPort> {
    /// Opens the robot on a `serial:` link and sends Start.
    pub fn open(link: &Link, cfg: Create2Config, now: Timestamp) -> Result<Self, DeviceError> {
        cfg.validate(&link.to_string())?;
        let port = SerialPort::open(link)?;
        Self::with_byte_link(port, cfg, now)
    }
}

impl<L: ByteLink> Create2<L> {
    /// Drives the robot over any byte link (a serial port, or an in-memory emulator link in
    /// tests) and sends Start.
    pub fn with_byte_link(
        link: L,
        cfg: Create2Config,
        now: Timestamp,
    ) -> Result<Self, DeviceError> {
        let device = link.name().to_owned();
        cfg.validate(&device)?;
        let layout = StreamLayout::new(&DRIVER_STREAM).map_err(|e| DeviceError::Config {
            device: device.clone(),
            reason: format!("stream layout: {e}"),
        })?;
        let mut d = Create2 {
            link,
            parser: StreamParser::new(Some(layout)),
            odo: EncoderOdometry::new(cfg.geometry),
            odometry_stamp: now,
            bumpers: BumperState::default(),
            battery: BatteryState::default(),
            mode: None,
            tx: TxQueue::new(),
            target: (0, 0),
            sent: None,
            sent_at: now,
            last_command: now,
            deadman_tripped: true,
            arm: Arm::Starting { since: now },
            fault: None,
            last_frame_at: now,
            last_byte_at: now,
            bytes_since_frame: 0,
            dropped_at_last_frame: 0,
            stats: LinkStats::default(),
            device,
            cfg,
        };
        d.begin_start(now)?;
        Ok(d)
    }

    fn begin_start(&mut self, now: Timestamp) -> Result<(), DeviceError> {
        self.tx.len = 0;
        self.tx.push(&[opcode::START]);
        self.arm = Arm::Starting { since: now };
        self.flush_tx().map_err(|error| DeviceError::Write {
            device: self.device.clone(),
            error,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Create2Config {
        &self.cfg
    }

    /// The OI mode the robot last reported.
    pub fn oi_mode(&self) -> Option<OiMode> {
        self.mode
    }

    /// Whether the robot confirmed the commanded mode.
    pub fn is_armed(&self) -> bool {
        self.arm == Arm::Armed
    }

    /// The last frame the parser dropped.
    pub fn last_rejected(&self) -> Option<RejectedFrame> {
        self.parser.last_rejected()
    }

    /// The byte link.
    pub fn byte_link(&self) -> &L {
        &self.link
    }

    /// The byte link, mutably (tests drive an emulator link through this).
    pub fn byte_link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    fn flush_tx(&mut self) -> Result<(), LinkIoError> {
        let n = self.tx.flush(&mut self.link)?;
        self.stats.bytes_sent += n as u64;
        Ok(())
    }

    fn queue(&mut self, bytes: &[u8]) {
        if !self.tx.push(bytes) {
            self.stats.tx_dropped += 1;
        }
    }

    fn queue_drive(&mut self, right: i16, left: i16, now: Timestamp) {
        let mut b = [0u8; 5];
        if encode_drive_direct(&mut b, right, left).is_ok() {
            if self.tx.push(&b) {
                self.sent = Some((right, left));
                self.sent_at = now;
            } else {
                self.stats.tx_dropped += 1;
            }
        }
    }

    fn apply_frame(&mut self, frame: &[u8], now: Timestamp) {
        let (mut left, mut right) = (None, None);
        let f = codec::StreamFrame::from_validated(frame);
        for p in f.packets() {
            match decode_sensor(p) {
                Sensor::BumpsWheelDrops {
                    bump_right,
                    bump_left,
                    drop_right,
                    drop_left,
                } => {
                    self.bumpers.bump_left = bump_left;
                    self.bumpers.bump_right = bump_right;
                    self.bumpers.wheel_drop_left = drop_left;
                    self.bumpers.wheel_drop_right = drop_right;
                }
                Sensor::Cliff { id, on } => match id {
                    9 => self.bumpers.cliff_left = on,
                    10 => self.bumpers.cliff_front_left = on,
                    11 => self.bumpers.cliff_front_right = on,
                    _ => self.bumpers.cliff_right = on,
                },
                Sensor::Voltage(mv) => self.battery.voltage = f64::from(mv) * 1e-3,
                Sensor::Current(ma) => self.battery.current = f64::from(ma) * 1e-3,
                Sensor::Charge(mah) => self.battery.charge = f64::from(mah) * 1e-3,
                Sensor::Capacity(mah) => self.battery.capacity = f64::from(mah) * 1e-3,
                Sensor::Mode(m) => self.mode = OiMode::from_u8(m),
                Sensor::LeftEncoder(c) => left = Some(c),
                Sensor::RightEncoder(c) => right = Some(c),
                Sensor::Temperature(_) | Sensor::Other(_) => {}
            }
        }
        self.bumpers.stamp = now;
        self.battery.stamp = now;
        let dropped = self.parser.stats();
        let dropped = dropped.bad_checksum + dropped.truncated + dropped.malformed;
        let lost = dropped.saturating_sub(self.dropped_at_last_frame);
        self.dropped_at_last_frame = dropped;
        if let (Some(l), Some(r)) = (left, right) {
            let dt = self.cfg.stream_period.as_secs_f64() * (1 + lost) as f64;
            self.odo.update(l, r, dt);
            self.odometry_stamp = now;
        }
        self.last_frame_at = now;
        self.bytes_since_frame = 0;
    }

    fn drain_frames(&mut self, now: Timestamp) {
        let mut copy = [0u8; MAX_FRAME_LEN];
        while let Some(len) = self.parser.next_frame().map(|f| {
            let b = f.bytes();
            copy[..b.len()].copy_from_slice(b);
            b.len()
        }) {
            self.apply_frame(&copy[..len], now);
        }
    }

    fn pump_rx(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        for _ in 0..MAX_READS_PER_UPDATE {
            let spare = self.parser.spare_mut();
            let n = self.link.read(spare)?;
            if n == 0 {
                break;
            }
            self.parser.commit(n);
            self.last_byte_at = now;
            self.bytes_since_frame += n as u64;
            self.drain_frames(now);
        }
        if self.parser.has_partial() && now.saturating_since(self.last_byte_at) > self.cfg.frame_gap
        {
            self.parser.flush_partial();
            self.drain_frames(now);
        }
        Ok(())
    }

    fn step(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        self.pump_rx(now)?;
        if self.arm == Arm::Stopped {
            return Ok(());
        }
        if !matches!(self.arm, Arm::Starting { .. })
            && now.saturating_since(self.last_frame_at) > self.cfg.stale_timeout
        {
            self.stats.stale += 1;
            return Err(if self.bytes_since_frame == 0 {
                BaseIoError::NoData
            } else {
                BaseIoError::NoValidFrame
            });
        }
        match self.arm {
            Arm::Starting { since } if now.saturating_since(since) >= self.cfg.start_settle => {
                let mut b = [0u8; 2 + DRIVER_STREAM.len()];
                self.queue(&[self.cfg.control_mode.opcode()]);
                if let Ok(n) = encode_stream(&mut b, &DRIVER_STREAM) {
                    self.queue(&b[..n]);
                }
                self.arm = Arm::Arming { since: now };
                self.last_frame_at = now;
                self.bytes_since_frame = 0;
            }
            Arm::Arming { since } => {
                if self.mode == Some(self.cfg.control_mode.oi_mode()) {
                    self.arm = Arm::Armed;
                } else if now.saturating_since(since) > self.cfg.arm_timeout {
                    return Err(BaseIoError::ArmTimeout);
                }
            }
            _ => {}
        }
        if self.cfg.stop_on_wheel_drop && self.bumpers.any_wheel_drop() {
            return Err(BaseIoError::WheelDrop);
        }
        if self.cfg.stop_on_cliff && self.bumpers.any_cliff() {
            return Err(BaseIoError::Cliff);
        }
        if self.arm == Arm::Armed
            && let Some(m) = self.mode
            && !m.drivable()
        {
            return Err(BaseIoError::ModeLost {
                reported: m.as_u8(),
            });
        }
        if !self.deadman_tripped
            && now.saturating_since(self.last_command) > self.cfg.deadman_timeout
        {
            self.deadman_tripped = true;
            if self.target != (0, 0) {
                self.stats.deadman_stops += 1;
            }
            self.target = (0, 0);
        }
        if self.arm == Arm::Armed
            && (self.sent != Some(self.target)
                || now.saturating_since(self.sent_at) >= self.cfg.resend_interval)
        {
            let (r, l) = self.target;
            self.queue_drive(r, l, now);
        }
        self.flush_tx()?;
        Ok(())
    }

    fn raise(&mut self, e: BaseIoError, now: Timestamp) {
        match e.fault() {
            Fault::LinkLost => {
                if matches!(e, BaseIoError::Link(_)) {
                    self.stats.link_lost += 1;
                }
            }
            Fault::SafetyStop => self.stats.safety_stops += 1,
            Fault::Protocol => {}
        }
        self.fault = Some(e);
        self.target = (0, 0);
        self.deadman_tripped = true;
        // Best effort: stop the wheels now (fails harmlessly if the link is gone).
        self.tx.len = 0;
        self.queue_drive(0, 0, now);
        let _ = self.flush_tx();
    }
}

impl<L: ByteLink> Driver for Create2<L> {
    fn device(&self) -> &str {
        &self.device
    }

    fn update(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        if let Some(e) = self.fault {
            // Keep draining so that counters stay current and the buffer does not go stale.
            if !matches!(e, BaseIoError::Link(_)) {
                let _ = self.pump_rx(now);
                let _ = self.flush_tx();
            }
            return Err(e);
        }
        match self.step(now) {
            Ok(()) => Ok(()),
            Err(e) => {
                self.raise(e, now);
                Err(e)
            }
        }
    }

    fn latched_error(&self) -> Option<BaseIoError> {
        self.fault
    }

    fn reconnect(&mut self, now: Timestamp) -> Result<(), DeviceError> {
        let lost = matches!(self.fault.map(BaseIoError::fault), Some(Fault::LinkLost));
        if lost {
            self.link.reopen()?;
        }
        self.parser.discard_all();
        let s = self.parser.stats();
        self.dropped_at_last_frame = s.bad_checksum + s.truncated + s.malformed;
        self.odo.rebaseline();
        self.mode = None;
        self.bumpers = BumperState::default();
        self.fault = None;
        self.target = (0, 0);
        self.sent = None;
        self.last_command = now;
        self.deadman_tripped = true;
        self.last_frame_at = now;
        self.last_byte_at = now;
        self.bytes_since_frame = 0;
        match self.begin_start(now) {
            Ok(()) => {
                self.stats.reconnects += 1;
                tracing::info!(device = %self.device, "re-armed");
                Ok(())
            }
            Err(e) => {
                self.fault = Some(BaseIoError::Link(LinkIoError::Closed));
                Err(e)
            }
        }
    }

    fn shutdown(&mut self) -> Result<(), DeviceError> {
        self.tx.len = 0;
        let mut b = [0u8; 5];
        let _ = encode_drive_direct(&mut b, 0, 0);
        self.tx.push(&b);
        let _ = encode_opcode(&mut b, opcode::STOP);
        self.tx.push(&b[..1]);
        self.target = (0, 0);
        self.arm = Arm::Stopped;
        // Cold path: give the tty a moment if its output buffer is full.
        for _ in 0..200 {
            self.flush_tx().map_err(|error| DeviceError::Write {
                device: self.device.clone(),
                error,
            })?;
            if self.tx.len == 0 {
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
        let p = self.parser.stats();
        LinkStats {
            bytes_received: p.bytes_received,
            frames_ok: p.frames_ok,
            bad_checksum: p.bad_checksum,
            truncated: p.truncated,
            malformed: p.malformed,
            garbage_bytes: p.garbage_bytes,
            bytes_discarded: p.bytes_discarded,
            rx_overflow: p.rx_overflow,
            ..self.stats
        }
    }

    fn fault_report(&self) -> Option<DeviceError> {
        self.fault.map(|error| DeviceError::Fault {
            device: self.device.clone(),
            error,
            last_rejected: self.parser.last_rejected(),
        })
    }
}

impl<L: ByteLink> MobileBase for Create2<L> {
    fn set_twist(&mut self, twist: Twist, now: Timestamp) -> Result<(), BaseCommandError> {
        let w = check_twist(twist, &self.limits(), self.fault, &mut self.stats)?;
        let mm = |v: f64| (v * 1000.0).round().clamp(-500.0, 500.0) as i16;
        self.target = (mm(w.right), mm(w.left));
        self.last_command = now;
        self.deadman_tripped = false;
        Ok(())
    }

    fn stop(&mut self, now: Timestamp) {
        self.target = (0, 0);
        self.last_command = now;
    }

    fn odometry(&self) -> Odometry {
        Odometry {
            pose: self.odo.pose(),
            twist: self.odo.twist(),
            stamp: self.odometry_stamp,
        }
    }

    fn reset_odometry(&mut self, pose: Pose2D) {
        self.odo.set_pose(pose);
    }

    fn wheel_speeds(&self) -> WheelSpeeds {
        self.odo.wheel_speeds()
    }

    fn limits(&self) -> BaseLimits {
        BaseLimits::differential(self.cfg.geometry.wheel_base, self.cfg.max_wheel_speed)
    }
}

impl<L: ByteLink> Bumpers for Create2<L> {
    fn bumpers(&self) -> BumperState {
        self.bumpers
    }
}

impl<L: ByteLink> Battery for Create2<L> {
    fn battery(&self) -> BatteryState {
        self.battery
    }
}

impl<L: ByteLink> Drop for Create2<L> {
    /// The Create keeps its last wheel command forever: dropping the driver sends zero wheel
    /// speeds (best effort). It does not send Stop; call [`Driver::shutdown`] for that.
    fn drop(&mut self) {
        if self.arm != Arm::Stopped {
            let mut b = [0u8; 5];
            if encode_drive_direct(&mut b, 0, 0).is_ok() {
                let _ = self.link.write(&b);
            }
        }
    }
}
