//! The Kobuki (TurtleBot 2) driver: base control and feedback over a serial link.

use std::time::Duration;

use crate::byte_link::ByteLink;
use crate::create2::odometry::{EncoderGeometry, EncoderOdometry};
use crate::error::{BaseCommandError, BaseIoError, DeviceError, Fault, LinkIoError, RejectedFrame};
use crate::kobuki::codec::{
    BasicSensorData, MAX_PACKET, encode_base_control, encode_request_extra, extra, feedback,
    sub_payloads, twist_to_base_control,
};
use crate::kobuki::parser::PacketParser;
use crate::limit::check_twist;
use crate::link::Link;
use crate::serial::SerialPort;
use crate::stats::LinkStats;
use crate::time::Timestamp;
use crate::traits::{Battery, Bumpers, Driver, MobileBase};
use crate::types::{BaseLimits, BatteryState, BumperState, Odometry, Pose2D, Twist, WheelSpeeds};

/// The Kobuki's wheel and encoder geometry: 52 ticks per motor turn through a 6545:132 gear
/// (2578.33 ticks per wheel turn), 70 mm wheels, 230 mm between them.
pub fn kobuki_geometry() -> EncoderGeometry {
    EncoderGeometry {
        counts_per_rev: 52.0 * 6545.0 / 132.0,
        wheel_diameter: 0.070,
        wheel_base: 0.230,
    }
}

/// Configuration of the Kobuki driver.
#[derive(Clone, Debug, PartialEq)]
pub struct KobukiConfig {
    /// Encoder and wheel geometry.
    pub geometry: EncoderGeometry,
    /// Wheel speed limit \[m/s\] (the Kobuki's top speed is 0.7 m/s).
    pub max_wheel_speed: f64,
    /// Deadman: the driver sends a stop when no command arrived within this time (the
    /// firmware keeps its last command).
    pub deadman_timeout: Duration,
    /// Stale stream: no valid packet for this long is a fault (the robot sends 50 a second).
    pub stale_timeout: Duration,
    /// The current command is re-sent at this interval even when unchanged.
    pub resend_interval: Duration,
    /// A partial packet with no new byte for this long is dropped as truncated.
    pub frame_gap: Duration,
    /// Raise a safety stop on a wheel drop.
    pub stop_on_wheel_drop: bool,
    /// Raise a safety stop on a cliff sensor.
    pub stop_on_cliff: bool,
    /// The battery's capacity \[Ah\] (2.2 for the small pack, 4.4 for the large); 0: unknown.
    /// The Kobuki reports only its voltage.
    pub battery_capacity: f64,
}

impl Default for KobukiConfig {
    fn default() -> Self {
        KobukiConfig {
            geometry: kobuki_geometry(),
            max_wheel_speed: 0.7,
            deadman_timeout: Duration::from_millis(500),
            stale_timeout: Duration::from_millis(500),
            resend_interval: Duration::from_millis(100),
            frame_gap: Duration::from_millis(50),
            stop_on_wheel_drop: true,
            stop_on_cliff: true,
            battery_capacity: 0.0,
        }
    }
}

impl KobukiConfig {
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
        if !(self.max_wheel_speed > 0.0 && self.max_wheel_speed <= 0.7) {
            return Err(bad(format!(
                "max_wheel_speed must be in (0, 0.7] m/s, got {}",
                self.max_wheel_speed
            )));
        }
        if !(self.battery_capacity.is_finite() && self.battery_capacity >= 0.0) {
            return Err(bad(format!(
                "battery_capacity must be 0 or positive, got {}",
                self.battery_capacity
            )));
        }
        for (name, d) in [
            ("deadman_timeout", self.deadman_timeout),
            ("stale_timeout", self.stale_timeout),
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

/// Counters of the Kobuki protocol layer, cumulative since the driver was opened.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct KobukiStats {
    /// Basic sensor data sub-payloads read.
    pub basic: u64,
    /// Sub-payloads of known ids with a wrong length (skipped).
    pub bad_sub_payloads: u64,
    /// Sub-payloads of ids the driver does not read (docking IR, gyro, ...; skipped).
    pub other_sub_payloads: u64,
    /// Base control commands sent.
    pub commands_sent: u64,
    /// Packets with the over-current flag of a wheel motor set.
    pub overcurrent: u64,
}

/// Versions the robot reported (on request, at start).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct KobukiVersions {
    /// Hardware version (major, minor, patch).
    pub hardware: Option<(u8, u8, u8)>,
    /// Firmware version (major, minor, patch).
    pub firmware: Option<(u8, u8, u8)>,
    /// The unique device identifier.
    pub udid: Option<[u32; 3]>,
}

const TX_CAPACITY: usize = 64;

/// Reads per update at most this many times (bounds the work of one step).
const MAX_READS_PER_UPDATE: usize = 16;

/// The Kobuki driver (device string `kobuki:serial:/dev/ttyUSB0@115200`, or
/// `kobuki:/dev/ttyUSB0`).
///
/// The Kobuki streams its feedback at 50 Hz from power-on; opening sends Request Extra
/// (hardware and firmware version, UDID), and the driver is *ready* at the first basic sensor
/// data. Velocity commands go out as Base Control (speed, radius: kobuki_core's conversion,
/// [`twist_to_base_control`]) on change and every [`KobukiConfig::resend_interval`].
/// **Deadman**: no command for [`KobukiConfig::deadman_timeout`] sends a stop. **Stale stream**:
/// no valid packet for [`KobukiConfig::stale_timeout`] is `NoData` or `NoValidFrame`.
///
/// Odometry integrates the 16-bit wrapping encoders on the robot's own time stamps (the basic
/// sensor data's milliseconds), so host-side arrival jitter does not show in the velocities.
/// Bumpers: the centre bumper presses both sides (`bump_left` and `bump_right`); cliffs: the
/// centre cliff sensor sets both front cliffs. A wheel drop or cliff is a safety stop (each
/// configurable). The battery is the voltage only (capacity from the configuration).
#[derive(Debug)]
pub struct Kobuki<L: ByteLink = SerialPort> {
    link: L,
    device: String,
    cfg: KobukiConfig,
    parser: PacketParser,
    odo: EncoderOdometry,
    last_timestamp: Option<u16>,
    odometry_stamp: Timestamp,
    bumpers: BumperState,
    battery: BatteryState,
    basic: Option<BasicSensorData>,
    versions: KobukiVersions,
    tx: [u8; TX_CAPACITY],
    tx_len: usize,
    target: (i16, i16),
    sent: Option<(i16, i16)>,
    sent_at: Timestamp,
    last_command: Timestamp,
    deadman_tripped: bool,
    stopped: bool,
    fault: Option<BaseIoError>,
    last_packet_at: Timestamp,
    last_byte_at: Timestamp,
    bytes_since_packet: u64,
    stats: LinkStats,
    kob: KobukiStats,
}

impl Kobuki<SerialPort> {
    /// Opens the robot on a `serial:` link and sends Request Extra.
    pub fn open(link: &Link, cfg: KobukiConfig, now: Timestamp) -> Result<Self, DeviceError> {
        cfg.validate(&link.to_string())?;
        let port = SerialPort::open(link)?;
        Self::with_byte_link(port, cfg, now)
    }
}

impl<L: ByteLink> Kobuki<L> {
    /// Drives the robot over any byte link (a serial port, or an in-memory emulator link in
    /// tests) and sends Request Extra.
    pub fn with_byte_link(link: L, cfg: KobukiConfig, now: Timestamp) -> Result<Self, DeviceError> {
        let device = link.name().to_owned();
        cfg.validate(&device)?;
        let mut k = Kobuki {
            link,
            parser: PacketParser::new(),
            odo: EncoderOdometry::new(cfg.geometry),
            last_timestamp: None,
            odometry_stamp: now,
            bumpers: BumperState::default(),
            battery: BatteryState {
                capacity: cfg.battery_capacity,
                ..BatteryState::default()
            },
            basic: None,
            versions: KobukiVersions::default(),
            tx: [0; TX_CAPACITY],
            tx_len: 0,
            target: (0, 0),
            sent: None,
            sent_at: now,
            last_command: now,
            deadman_tripped: true,
            stopped: false,
            fault: None,
            last_packet_at: now,
            last_byte_at: now,
            bytes_since_packet: 0,
            stats: LinkStats::default(),
            kob: KobukiStats::default(),
            device,
            cfg,
        };
        k.queue(&encode_request_extra(
            extra::HARDWARE_VERSION | extra::FIRMWARE_VERSION | extra::UDID,
        ));
        k.flush_tx().map_err(|error| DeviceError::Write {
            device: k.device.clone(),
            error,
        })?;
        Ok(k)
    }

    /// The configuration.
    pub fn config(&self) -> &KobukiConfig {
        &self.cfg
    }

    /// Whether basic sensor data has arrived since the (re)start.
    pub fn is_ready(&self) -> bool {
        self.basic.is_some()
    }

    /// The last basic sensor data.
    pub fn basic_sensor_data(&self) -> Option<BasicSensorData> {
        self.basic
    }

    /// The versions the robot reported.
    pub fn versions(&self) -> KobukiVersions {
        self.versions
    }

    /// The protocol counters.
    pub fn kobuki_stats(&self) -> KobukiStats {
        self.kob
    }

    /// The last Base Control sent (speed mm/s, radius mm).
    pub fn last_command(&self) -> Option<(i16, i16)> {
        self.sent
    }

    /// The last packet the parser dropped.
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

    fn queue(&mut self, bytes: &[u8]) -> bool {
        if self.tx_len + bytes.len() > TX_CAPACITY {
            self.stats.tx_dropped += 1;
            return false;
        }
        self.tx[self.tx_len..self.tx_len + bytes.len()].copy_from_slice(bytes);
        self.tx_len += bytes.len();
        true
    }

    fn flush_tx(&mut self) -> Result<(), LinkIoError> {
        let mut sent = 0;
        while sent < self.tx_len {
            let n = self.link.write(&self.tx[sent..self.tx_len])?;
            if n == 0 {
                break;
            }
            sent += n;
        }
        self.tx.copy_within(sent..self.tx_len, 0);
        self.tx_len -= sent;
        self.stats.bytes_sent += sent as u64;
        Ok(())
    }

    fn queue_command(&mut self, cmd: (i16, i16), now: Timestamp) {
        if self.queue(&encode_base_control(cmd.0, cmd.1)) {
            self.sent = Some(cmd);
            self.sent_at = now;
            self.kob.commands_sent += 1;
        }
    }

    fn apply_packet(&mut self, payload: &[u8], now: Timestamp) {
        for (id, data) in sub_payloads(payload) {
            match id {
                feedback::BASIC_SENSOR_DATA => {
                    let Some(b) = BasicSensorData::decode(data) else {
                        self.kob.bad_sub_payloads += 1;
                        continue;
                    };
                    self.apply_basic(b, now);
                }
                feedback::HARDWARE_VERSION | feedback::FIRMWARE_VERSION => {
                    // patch, minor, major, 0 (old firmware: 2 bytes, a u16).
                    let v = match data {
                        [patch, minor, major, _] => (*major, *minor, *patch),
                        [lo, hi] => (0, *hi, *lo),
                        _ => {
                            self.kob.bad_sub_payloads += 1;
                            continue;
                        }
                    };
                    if id == feedback::HARDWARE_VERSION {
                        self.versions.hardware = Some(v);
                    } else {
                        self.versions.firmware = Some(v);
                    }
                }
                feedback::UDID => {
                    if data.len() != 12 {
                        self.kob.bad_sub_payloads += 1;
                        continue;
                    }
                    let w = |i: usize| {
                        u32::from_le_bytes([data[i], data[i + 1], data[i + 2], data[i + 3]])
                    };
                    self.versions.udid = Some([w(0), w(4), w(8)]);
                }
                _ => self.kob.other_sub_payloads += 1,
            }
        }
        self.last_packet_at = now;
        self.bytes_since_packet = 0;
    }

    fn apply_basic(&mut self, b: BasicSensorData, now: Timestamp) {
        self.kob.basic += 1;
        let centre_bump = b.bumper & 0x02 != 0;
        let centre_cliff = b.cliff & 0x02 != 0;
        self.bumpers = BumperState {
            bump_left: b.bumper & 0x04 != 0 || centre_bump,
            bump_right: b.bumper & 0x01 != 0 || centre_bump,
            wheel_drop_left: b.wheel_drop & 0x02 != 0,
            wheel_drop_right: b.wheel_drop & 0x01 != 0,
            cliff_left: b.cliff & 0x04 != 0,
            cliff_front_left: centre_cliff,
            cliff_front_right: centre_cliff,
            cliff_right: b.cliff & 0x01 != 0,
            stamp: now,
        };
        self.battery.voltage = f64::from(b.battery) * 0.1;
        self.battery.stamp = now;
        if b.overcurrent != 0 {
            self.kob.overcurrent += 1;
        }
        // The robot's milliseconds, wrapping at 65536: the time base of the velocities.
        let dt = self
            .last_timestamp
            .map_or(0.0, |t| f64::from(b.timestamp.wrapping_sub(t)) * 1e-3);
        self.last_timestamp = Some(b.timestamp);
        self.odo.update(b.left_encoder, b.right_encoder, dt);
        self.odometry_stamp = now;
        self.basic = Some(b);
    }

    fn pump_rx(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        for _ in 0..MAX_READS_PER_UPDATE {
            let n = self.link.read(self.parser.spare_mut())?;
            if n == 0 {
                break;
            }
            self.parser.commit(n);
            self.last_byte_at = now;
            self.bytes_since_packet += n as u64;
            self.drain(now);
        }
        if self.parser.has_partial() && now.saturating_since(self.last_byte_at) > self.cfg.frame_gap
        {
            self.parser.flush_partial();
            self.drain(now);
        }
        Ok(())
    }

    fn drain(&mut self, now: Timestamp) {
        let mut copy = [0u8; MAX_PACKET];
        while let Some(len) = self.parser.next_packet().map(|p| {
            let b = p.payload();
            copy[..b.len()].copy_from_slice(b);
            b.len()
        }) {
            self.apply_packet(&copy[..len], now);
        }
    }

    fn step(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        self.pump_rx(now)?;
        if self.stopped {
            self.flush_tx()?;
            return Ok(());
        }
        if now.saturating_since(self.last_packet_at) > self.cfg.stale_timeout {
            self.stats.stale += 1;
            return Err(if self.bytes_since_packet == 0 {
                BaseIoError::NoData
            } else {
                BaseIoError::NoValidFrame
            });
        }
        if self.cfg.stop_on_wheel_drop && self.bumpers.any_wheel_drop() {
            return Err(BaseIoError::WheelDrop);
        }
        if self.cfg.stop_on_cliff && self.bumpers.any_cliff() {
            return Err(BaseIoError::Cliff);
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
        if self.is_ready()
            && (self.sent != Some(self.target)
                || now.saturating_since(self.sent_at) >= self.cfg.resend_interval)
        {
            self.queue_command(self.target, now);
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
        self.tx_len = 0;
        self.queue_command((0, 0), now);
        let _ = self.flush_tx();
    }
}

impl<L: ByteLink> Driver for Kobuki<L> {
    fn device(&self) -> &str {
        &self.device
    }

    fn update(&mut self, now: Timestamp) -> Result<(), BaseIoError> {
        if let Some(e) = self.fault {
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
        if matches!(self.fault.map(BaseIoError::fault), Some(Fault::LinkLost)) {
            self.link.reopen()?;
        }
        self.parser.discard_all();
        self.odo.rebaseline();
        self.last_timestamp = None;
        self.basic = None;
        self.bumpers = BumperState::default();
        self.fault = None;
        self.target = (0, 0);
        self.sent = None;
        self.stopped = false;
        self.last_command = now;
        self.deadman_tripped = true;
        self.last_packet_at = now;
        self.last_byte_at = now;
        self.bytes_since_packet = 0;
        self.tx_len = 0;
        self.queue(&encode_request_extra(
            extra::HARDWARE_VERSION | extra::FIRMWARE_VERSION | extra::UDID,
        ));
        match self.flush_tx() {
            Ok(()) => {
                self.stats.reconnects += 1;
                tracing::info!(device = %self.device, "reconnected");
                Ok(())
            }
            Err(error) => {
                self.fault = Some(BaseIoError::Link(LinkIoError::Closed));
                Err(DeviceError::Write {
                    device: self.device.clone(),
                    error,
                })
            }
        }
    }

    fn shutdown(&mut self) -> Result<(), DeviceError> {
        self.tx_len = 0;
        self.queue(&encode_base_control(0, 0));
        self.kob.commands_sent += 1;
        self.sent = Some((0, 0));
        self.target = (0, 0);
        self.stopped = true;
        // Cold path: give the tty a moment if its output buffer is full.
        for _ in 0..200 {
            self.flush_tx().map_err(|error| DeviceError::Write {
                device: self.device.clone(),
                error,
            })?;
            if self.tx_len == 0 {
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
            frames_ok: p.packets_ok,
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

impl<L: ByteLink> MobileBase for Kobuki<L> {
    fn set_twist(&mut self, twist: Twist, now: Timestamp) -> Result<(), BaseCommandError> {
        let w = check_twist(twist, &self.limits(), self.fault, &mut self.stats)?;
        let t = w.to_twist(self.cfg.geometry.wheel_base);
        self.target = twist_to_base_control(t.linear, t.angular);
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

impl<L: ByteLink> Bumpers for Kobuki<L> {
    fn bumpers(&self) -> BumperState {
        self.bumpers
    }
}

impl<L: ByteLink> Battery for Kobuki<L> {
    fn battery(&self) -> BatteryState {
        self.battery
    }
}

impl<L: ByteLink> Drop for Kobuki<L> {
    /// The Kobuki keeps its last command: dropping the driver sends a stop (best effort).
    fn drop(&mut self) {
        if !self.stopped {
            let _ = self.link.write(&encode_base_control(0, 0));
        }
    }
}
