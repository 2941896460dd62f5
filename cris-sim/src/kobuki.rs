//! A Kobuki (TurtleBot 2) emulator written from the protocol specification (the protocol
//! appendix of yujinrobot/kobuki_core's documentation), for tests and bring-up without a robot.
//!
//! [`KobukiEmulator`] is the robot's logic as a pure state machine, fed the host's bytes and
//! the time (a [`SerialRobot`]): it streams a feedback packet every 20 ms from power-on (basic
//! sensor data, docking IR, inertial sensor, cliff PSD, motor currents, raw gyro, general
//! purpose input: the default sub-payloads), decodes the host's packets with its own framing
//! code (not the driver's), applies Base Control by the specification's conversion table (radius
//! 0: translation; radius 1: rotation in place; otherwise `speed` is the outer wheel's speed on
//! an arc of `radius` mm, the centre on the left for a positive radius), integrates the wrapping
//! 16-bit encoders (2578.33 ticks per turn of a 70 mm wheel) and an exact ground-truth pose,
//! answers Request Extra (hardware and firmware version, UDID) and Get Controller Gain, and
//! consumes Sound, Sound Sequence, General Purpose Output and Set Controller Gain.
//!
//! On demand: bumpers, wheel drops, cliffs, the battery voltage; corrupted checksums,
//! truncated packets, garbage before packets, garbage only, silence — each injected defect
//! counted in [`KobukiCounters`], so a test compares the driver's counts with what was injected.
//! Connected in memory ([`KobukiLink`], on test time) or behind a pty ([`PtyKobuki`], on its
//! own thread).

use std::f64::consts::PI;
use std::io;
use std::path::Path;
use std::time::Duration;

use cris::types::Pose2D;
use cris::{Timestamp, WheelSpeeds};

use crate::serial_robot::{PtyRobot, RobotLink, SerialRobot};

/// The firmware's wheel base ("bias") \[m\].
pub const BIAS: f64 = 0.230;
/// Encoder ticks per wheel turn: 52 per motor turn through a 6545:132 gear.
pub const TICKS_PER_TURN: f64 = 52.0 * 6545.0 / 132.0;
/// The wheel diameter \[m\].
pub const WHEEL_DIAMETER: f64 = 0.070;

/// Configuration of the emulator.
#[derive(Clone, Debug, PartialEq)]
pub struct KobukiEmulatorConfig {
    /// Feedback period (the Kobuki's is 20 ms, 50 Hz).
    pub period: Duration,
    /// Battery voltage at power-up \[0.1 V\] (16.7 V full).
    pub battery: u8,
    /// Encoder values at power-up (left, right).
    pub encoders: (u16, u16),
    /// The robot's millisecond time stamp at power-up (it wraps at 65536).
    pub timestamp: u16,
    /// Hardware version (major, minor, patch).
    pub hardware: (u8, u8, u8),
    /// Firmware version (major, minor, patch).
    pub firmware: (u8, u8, u8),
    /// The unique device identifier.
    pub udid: [u32; 3],
}

impl Default for KobukiEmulatorConfig {
    fn default() -> Self {
        KobukiEmulatorConfig {
            period: Duration::from_millis(20),
            battery: 165,
            encoders: (0, 0),
            timestamp: 0,
            hardware: (1, 0, 4),
            firmware: (1, 2, 0),
            udid: [0x0016_2A3B, 0x3450_5747, 0x1234_5678],
        }
    }
}

/// Counters of the emulator (what it did, and every defect it was told to inject).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct KobukiCounters {
    /// Feedback packets sent (valid and damaged).
    pub packets_sent: u64,
    /// Valid host packets received.
    pub commands_received: u64,
    /// Base Control sub-payloads applied.
    pub base_controls: u64,
    /// Request Extra and Get Controller Gain answered.
    pub answers: u64,
    /// Host packets with a bad checksum (dropped).
    pub bad_checksum_received: u64,
    /// Host bytes outside packets (skipped).
    pub garbage_received: u64,
    /// Host sub-payloads of unknown id (skipped by their length).
    pub unknown_commands: u64,
    /// Packets sent with a corrupted checksum.
    pub corrupted: u64,
    /// Packets sent cut short.
    pub truncated: u64,
    /// Garbage bytes sent.
    pub garbage_bytes: u64,
    /// Bytes that could not be written to the pty (it was full).
    pub unsent: u64,
}

/// A copy of the emulator's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KobukiSnapshot {
    /// The last Base Control (speed mm/s, radius mm).
    pub command: (i16, i16),
    /// The wheel speeds it asks for (left, right) \[mm/s\].
    pub wheels_mm_s: (f64, f64),
    /// The exact pose from the wheel speeds and time.
    pub truth: Pose2D,
    /// The encoders (left, right).
    pub encoders: (u16, u16),
    /// The robot's millisecond time stamp.
    pub timestamp: u16,
    /// Bumpers, wheel drops, cliffs (protocol bit masks).
    pub bumper: u8,
    /// Wheel drops.
    pub wheel_drop: u8,
    /// Cliffs.
    pub cliff: u8,
    /// Counters.
    pub counters: KobukiCounters,
}

/// The Kobuki emulator (see the [module documentation](self)).
#[derive(Clone, Debug)]
pub struct KobukiEmulator {
    cfg: KobukiEmulatorConfig,
    rx: Vec<u8>,
    command: (i16, i16),
    wheels: (f64, f64),
    ticks: (f64, f64),
    truth: Pose2D,
    millis: f64,
    battery: u8,
    bumper: u8,
    wheel_drop: u8,
    cliff: u8,
    charger: u8,
    last: Option<Timestamp>,
    next_packet: Option<Timestamp>,
    silent: bool,
    garbage_only: bool,
    corrupt_next: u32,
    truncate_next: u32,
    garbage_next: u32,
    counters: KobukiCounters,
}

fn xor(b: &[u8]) -> u8 {
    b.iter().fold(0, |a, x| a ^ x)
}

/// Appends the packet of `payload` to `out` (headers, length, payload, checksum).
fn packet(payload: &[u8], out: &mut Vec<u8>) {
    out.extend_from_slice(&[0xAA, 0x55, payload.len() as u8]);
    out.extend_from_slice(payload);
    out.push(xor(payload) ^ payload.len() as u8);
}

impl KobukiEmulator {
    /// A robot powered up with `cfg`.
    pub fn new(cfg: KobukiEmulatorConfig) -> Self {
        KobukiEmulator {
            rx: Vec::with_capacity(1024),
            command: (0, 0),
            wheels: (0.0, 0.0),
            ticks: (f64::from(cfg.encoders.0), f64::from(cfg.encoders.1)),
            truth: Pose2D::ORIGIN,
            millis: f64::from(cfg.timestamp),
            battery: cfg.battery,
            bumper: 0,
            wheel_drop: 0,
            cliff: 0,
            charger: 0,
            last: None,
            next_packet: None,
            silent: false,
            garbage_only: false,
            corrupt_next: 0,
            truncate_next: 0,
            garbage_next: 0,
            counters: KobukiCounters::default(),
            cfg,
        }
    }

    /// A copy of the state.
    pub fn snapshot(&self) -> KobukiSnapshot {
        KobukiSnapshot {
            command: self.command,
            wheels_mm_s: self.wheels,
            truth: self.truth,
            encoders: self.encoders(),
            timestamp: self.timestamp(),
            bumper: self.bumper,
            wheel_drop: self.wheel_drop,
            cliff: self.cliff,
            counters: self.counters,
        }
    }

    /// Presses bumpers (0x01 right, 0x02 centre, 0x04 left; 0 releases).
    pub fn set_bumper(&mut self, mask: u8) {
        self.bumper = mask & 0x07;
    }

    /// Drops wheels (0x01 right, 0x02 left).
    pub fn set_wheel_drop(&mut self, mask: u8) {
        self.wheel_drop = mask & 0x03;
    }

    /// Sets cliff sensors (0x01 right, 0x02 centre, 0x04 left).
    pub fn set_cliff(&mut self, mask: u8) {
        self.cliff = mask & 0x07;
    }

    /// Sets the battery voltage \[0.1 V\].
    pub fn set_battery(&mut self, decivolts: u8) {
        self.battery = decivolts;
    }

    /// Sets the charger state (0 discharging, 2, 6, 18, 22).
    pub fn set_charger(&mut self, state: u8) {
        self.charger = state;
    }

    /// Stops sending anything (or resumes).
    pub fn set_silent(&mut self, silent: bool) {
        self.silent = silent;
    }

    /// Sends only garbage (a wrong baud rate), or normal packets again.
    pub fn set_garbage_only(&mut self, on: bool) {
        self.garbage_only = on;
    }

    /// Corrupts the checksum of the next `n` packets.
    pub fn corrupt(&mut self, n: u32) {
        self.corrupt_next += n;
    }

    /// Cuts the next `n` packets short.
    pub fn truncate(&mut self, n: u32) {
        self.truncate_next += n;
    }

    /// Puts garbage before the next `n` packets.
    pub fn garbage(&mut self, n: u32) {
        self.garbage_next += n;
    }

    fn encoders(&self) -> (u16, u16) {
        let w = |t: f64| (t.floor().rem_euclid(65536.0)) as u16;
        (w(self.ticks.0), w(self.ticks.1))
    }

    fn timestamp(&self) -> u16 {
        (self.millis.floor().rem_euclid(65536.0)) as u16
    }

    /// The spec's conversion table, backwards: the wheel speeds of a Base Control.
    fn wheels_of(speed: i16, radius: i16) -> (f64, f64) {
        let s = f64::from(speed);
        let half = BIAS * 1000.0 / 2.0;
        match radius {
            0 => (s, s),
            1 => (-s, s),
            -1 => (s, -s),
            r => {
                let r = f64::from(r);
                let v = if r > 1.0 {
                    s * r / (r + half)
                } else {
                    s * r / (r - half)
                };
                let w = v / r;
                (v - w * half, v + w * half)
            }
        }
    }

    fn integrate(&mut self, dt: f64) {
        let ticks_per_mm = TICKS_PER_TURN / (PI * WHEEL_DIAMETER * 1000.0);
        // Exact for any wheel speeds constant over the step: sub-steps of at most 1 ms.
        let n = (dt / 0.001).ceil().max(1.0);
        let h = dt / n;
        let (l, r) = (self.wheels.0 * 1e-3, self.wheels.1 * 1e-3);
        for _ in 0..n as u64 {
            self.truth.integrate(0.5 * (l + r) * h, (r - l) / BIAS * h);
        }
        self.ticks.0 += self.wheels.0 * dt * ticks_per_mm;
        self.ticks.1 += self.wheels.1 * dt * ticks_per_mm;
        self.millis += dt * 1000.0;
    }

    fn feedback(&self) -> Vec<u8> {
        let (l, r) = self.encoders();
        let pwm = |mm: f64| (mm / 700.0 * 100.0).clamp(-100.0, 100.0) as i8 as u8;
        let mut p = Vec::with_capacity(80);
        // Basic sensor data.
        p.extend_from_slice(&[1, 15]);
        p.extend_from_slice(&self.timestamp().to_le_bytes());
        p.extend_from_slice(&[self.bumper, self.wheel_drop, self.cliff]);
        p.extend_from_slice(&l.to_le_bytes());
        p.extend_from_slice(&r.to_le_bytes());
        p.extend_from_slice(&[
            pwm(self.wheels.0),
            pwm(self.wheels.1),
            0,
            self.charger,
            self.battery,
            0,
        ]);
        // Docking IR: nothing seen.
        p.extend_from_slice(&[3, 3, 0, 0, 0]);
        // Inertial sensor: heading in 0.01°, rate in 0.01°/s.
        let angle = (self.truth.theta.to_degrees() * 100.0).round() as i16;
        let rate = ((self.wheels.1 - self.wheels.0) * 1e-3 / BIAS).to_degrees() * 100.0;
        p.extend_from_slice(&[4, 7]);
        p.extend_from_slice(&angle.to_le_bytes());
        p.extend_from_slice(&(rate.round() as i16).to_le_bytes());
        p.extend_from_slice(&[0, 0, 0]);
        // Cliff PSD: floor seen (about 1000 counts each) unless a cliff is set.
        p.extend_from_slice(&[5, 6]);
        for bit in [0x01, 0x02, 0x04] {
            let v: u16 = if self.cliff & bit != 0 { 100 } else { 1000 };
            p.extend_from_slice(&v.to_le_bytes());
        }
        // Motor currents (10 mA).
        let cur = |mm: f64| (mm.abs() / 700.0 * 20.0) as u8;
        p.extend_from_slice(&[6, 2, cur(self.wheels.0), cur(self.wheels.1)]);
        // Raw gyro: one sample of z (0.00875 °/s per digit).
        let z = (rate / 100.0 / 0.00875) as i16;
        p.extend_from_slice(&[13, 8, 0, 6, 0, 0, 0, 0]);
        p.extend_from_slice(&z.to_le_bytes());
        // General purpose input: nothing connected.
        p.extend_from_slice(&[16, 16]);
        p.extend_from_slice(&[0; 16]);
        p
    }

    fn send_packet(&mut self, payload: &[u8], out: &mut Vec<u8>) {
        self.counters.packets_sent += 1;
        if self.garbage_next > 0 {
            self.garbage_next -= 1;
            out.extend_from_slice(&[0x11, 0xAA, 0x00, 0x55, 0x42]);
            self.counters.garbage_bytes += 5;
        }
        let start = out.len();
        packet(payload, out);
        if self.corrupt_next > 0 {
            self.corrupt_next -= 1;
            self.counters.corrupted += 1;
            if let Some(last) = out.last_mut() {
                *last ^= 0x5A;
            }
        } else if self.truncate_next > 0 {
            self.truncate_next -= 1;
            self.counters.truncated += 1;
            out.truncate(start + (out.len() - start) / 2);
        }
    }

    fn on_command(&mut self, payload: &[u8], out: &mut Vec<u8>) {
        self.counters.commands_received += 1;
        let mut i = 0;
        while i + 2 <= payload.len() {
            let (id, n) = (payload[i], usize::from(payload[i + 1]));
            let Some(d) = payload.get(i + 2..i + 2 + n) else {
                break;
            };
            match (id, d) {
                (1, [s0, s1, r0, r1]) => {
                    let speed = i16::from_le_bytes([*s0, *s1]);
                    let radius = i16::from_le_bytes([*r0, *r1]);
                    self.command = (speed, radius);
                    self.wheels = Self::wheels_of(speed, radius);
                    self.counters.base_controls += 1;
                }
                (9, [f0, f1]) => {
                    let flags = u16::from_le_bytes([*f0, *f1]);
                    let mut p = Vec::with_capacity(32);
                    let v = |(ma, mi, pa): (u8, u8, u8)| [pa, mi, ma, 0];
                    if flags & 0x01 != 0 {
                        p.extend_from_slice(&[10, 4]);
                        p.extend_from_slice(&v(self.cfg.hardware));
                    }
                    if flags & 0x02 != 0 {
                        p.extend_from_slice(&[11, 4]);
                        p.extend_from_slice(&v(self.cfg.firmware));
                    }
                    if flags & 0x08 != 0 {
                        p.extend_from_slice(&[19, 12]);
                        for w in self.cfg.udid {
                            p.extend_from_slice(&w.to_le_bytes());
                        }
                    }
                    if !p.is_empty() {
                        self.counters.answers += 1;
                        if !self.silent && !self.garbage_only {
                            self.send_packet(&p, out);
                        }
                    }
                }
                (14, [_]) => {
                    // Controller info: factory gains (P 100, I 0.1, D 2, all ×1000).
                    let mut p = vec![21, 13, 0];
                    for g in [100_000u32, 100, 2000] {
                        p.extend_from_slice(&g.to_le_bytes());
                    }
                    self.counters.answers += 1;
                    if !self.silent && !self.garbage_only {
                        self.send_packet(&p, out);
                    }
                }
                (3, [_, _, _])
                | (4, [_])
                | (12, [_, _])
                | (13, [_, _, _, _, _, _, _, _, _, _, _, _, _]) => {}
                _ => self.counters.unknown_commands += 1,
            }
            i += 2 + n;
        }
    }
}

impl SerialRobot for KobukiEmulator {
    type Snapshot = KobukiSnapshot;

    fn receive(&mut self, bytes: &[u8], _now: Timestamp, out: &mut Vec<u8>) {
        self.rx.extend_from_slice(bytes);
        loop {
            let Some(start) = self.rx.windows(2).position(|w| w == [0xAA, 0x55]) else {
                // Keep a trailing 0xAA: it may be the start of a header.
                let keep = usize::from(self.rx.last() == Some(&0xAA));
                let skip = self.rx.len() - keep;
                self.counters.garbage_received += skip as u64;
                self.rx.drain(..skip);
                return;
            };
            self.counters.garbage_received += start as u64;
            self.rx.drain(..start);
            let Some(&n) = self.rx.get(2) else {
                return;
            };
            let total = usize::from(n) + 4;
            if self.rx.len() < total {
                return;
            }
            if n < 3 || xor(&self.rx[2..total]) != 0 {
                self.counters.bad_checksum_received += 1;
                self.rx.drain(..2);
                continue;
            }
            let payload: Vec<u8> = self.rx[3..total - 1].to_vec();
            self.rx.drain(..total);
            self.on_command(&payload, out);
        }
    }

    fn advance(&mut self, now: Timestamp, out: &mut Vec<u8>) {
        let dt = self.last.map_or(0.0, |t| now.secs_since(t)).min(10.0);
        self.last = Some(now);
        self.integrate(dt);
        let due = *self.next_packet.get_or_insert(now);
        if now < due {
            return;
        }
        // One packet per period; after a long gap, restart the period from now.
        let next = due + self.cfg.period;
        self.next_packet = Some(if next > now {
            next
        } else {
            now + self.cfg.period
        });
        if self.silent {
            return;
        }
        if self.garbage_only {
            out.extend_from_slice(&[0x3C, 0x17, 0xE0, 0x00, 0xFF, 0x81, 0x7E, 0x02]);
            self.counters.garbage_bytes += 8;
            return;
        }
        let p = self.feedback();
        self.send_packet(&p, out);
    }

    fn count_unsent(&mut self, n: u64) {
        self.counters.unsent += n;
    }

    fn snapshot(&self) -> KobukiSnapshot {
        KobukiEmulator::snapshot(self)
    }

    fn link_name(&self) -> &'static str {
        "emulator:kobuki"
    }

    fn thread_name(&self) -> &'static str {
        "kobuki-emu"
    }
}

/// The wheel speeds (left, right) \[m/s\] of a twist on the Kobuki's wheel base.
pub fn wheels_of_twist(v: f64, w: f64) -> WheelSpeeds {
    WheelSpeeds::from_twist(cris::Twist::new(v, w), BIAS)
}

/// The emulator on an in-memory byte link, on test time.
pub type KobukiLink = RobotLink<KobukiEmulator>;

/// The emulator behind a pseudo-terminal, on its own thread.
pub type PtyKobuki = PtyRobot<KobukiEmulator>;

impl PtyRobot<KobukiEmulator> {
    /// Starts an emulator with `cfg` on a new pty.
    pub fn spawn(cfg: KobukiEmulatorConfig) -> io::Result<Self> {
        Self::spawn_emulator(KobukiEmulator::new(cfg), None)
    }

    /// Starts an emulator on a new pty reached through the symbolic link `alias`.
    pub fn spawn_at(cfg: KobukiEmulatorConfig, alias: &Path) -> io::Result<Self> {
        Self::spawn_emulator(KobukiEmulator::new(cfg), Some(alias.to_owned()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_streams_from_power_on_and_follows_base_control() {
        let mut e = KobukiEmulator::new(KobukiEmulatorConfig::default());
        let mut out = Vec::new();
        let mut t = Timestamp::from_millis(1000);
        e.advance(t, &mut out);
        assert_eq!(&out[..3], &[0xAA, 0x55, 71], "one packet at once");
        assert_eq!(xor(&out[2..]), 0);
        // Base Control 100 mm/s straight (the spec's bytes), for one second.
        e.receive(
            &[0xAA, 0x55, 0x06, 0x01, 0x04, 0x64, 0x00, 0x00, 0x00, 0x67],
            t,
            &mut out,
        );
        for _ in 0..50 {
            t += Duration::from_millis(20);
            e.advance(t, &mut out);
        }
        let s = e.snapshot();
        assert_eq!(s.command, (100, 0));
        assert!((s.truth.x - 0.1).abs() < 1e-9, "{:?}", s.truth);
        // 0.1 m at 11724.4 ticks/m: 1172 ticks.
        assert_eq!(s.encoders, (1172, 1172));
        assert_eq!(s.counters.packets_sent, 51);
        assert_eq!(s.timestamp, 1000);
        // Rotation in place: radius 1, speed 115 mm/s at 230 mm: 1 rad/s.
        e.receive(
            &[0xAA, 0x55, 0x06, 0x01, 0x04, 0x73, 0x00, 0x01, 0x00, 0x71],
            t,
            &mut out,
        );
        t += Duration::from_millis(500);
        e.advance(t, &mut out);
        assert!((e.snapshot().truth.theta - 0.5).abs() < 1e-9);
        // A corrupted command is dropped and counted.
        e.receive(
            &[0xAA, 0x55, 0x06, 0x01, 0x04, 0x64, 0x00, 0x00, 0x00, 0x68],
            t,
            &mut out,
        );
        assert_eq!(e.snapshot().counters.bad_checksum_received, 1);
        assert_eq!(e.snapshot().command, (115, 1));
    }
}
