//! The emulated robot: the Open Interface as a pure state machine.

use std::time::Duration;

use cris::Timestamp;
use cris::create2::codec::{
    self, MAX_FRAME_LEN, MAX_SPEED_MM_S, OiMode, SYNC, command_len, drive_wheel_speeds,
    encode_stream_frame, group_members, opcode, packet, packet_size,
};
use cris::create2::odometry::EncoderGeometry;
use cris::rng::SmallRng;
use cris::types::{Pose2D, normalize_angle};

/// Configuration of the emulated robot.
#[derive(Clone, Debug, PartialEq)]
pub struct EmulatorConfig {
    /// Encoder and wheel geometry.
    pub geometry: EncoderGeometry,
    /// Stream period (15 ms on the real robot).
    pub stream_period: Duration,
    /// Encoder counts (left, right) at start, to exercise wraparound.
    pub initial_encoders: (u16, u16),
    /// Battery voltage \[mV\].
    pub voltage_mv: u16,
    /// Current drawn standing still \[mA\] (reported negative).
    pub idle_current_ma: u16,
    /// Extra current with both wheels at 500 mm/s \[mA\].
    pub drive_current_ma: u16,
    /// Charge at start \[mAh\].
    pub charge_mah: u16,
    /// Capacity \[mAh\].
    pub capacity_mah: u16,
    /// Seed for the garbage generator.
    pub seed: u64,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        EmulatorConfig {
            geometry: EncoderGeometry::default(),
            stream_period: Duration::from_millis(15),
            initial_encoders: (0, 0),
            voltage_mv: 15_600,
            idle_current_ma: 250,
            drive_current_ma: 1_000,
            charge_mah: 2_400,
            capacity_mah: 2_696,
            seed: 0x0C2E_A7E2,
        }
    }
}

/// Defects the emulator injects into its stream. A period of 0 disables that defect; with a
/// period N the defect hits every Nth frame (frames counted from 1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Injection {
    /// Put 1–8 garbage bytes (never the sync byte 19) before every Nth frame.
    pub garbage_every: u32,
    /// Send every Nth frame with a wrong checksum.
    pub corrupt_every: u32,
    /// Send only the first half of every Nth frame.
    pub truncate_every: u32,
    /// Send garbage instead of frames (like a robot at the wrong baud rate).
    pub garbage_only: bool,
    /// Stop streaming (a hung robot); commands are still processed.
    pub silent: bool,
}

/// What the emulator received and sent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EmulatorCounters {
    /// Bytes received from the host.
    pub bytes_received: u64,
    /// Complete commands received.
    pub commands: u64,
    /// Bytes that are not an opcode where one was expected.
    pub unknown_bytes: u64,
    /// Commands ignored in the current mode (e.g. Drive in Passive, anything but Start in Off).
    pub ignored_commands: u64,
    /// Frames sent (including the corrupted and truncated ones).
    pub frames_sent: u64,
    /// Frames sent with a wrong checksum.
    pub frames_corrupted: u64,
    /// Frames sent truncated.
    pub frames_truncated: u64,
    /// Garbage bytes sent.
    pub garbage_bytes_sent: u64,
    /// Replies to Sensors and Query List.
    pub sensor_replies: u64,
    /// Bytes the host did not take (pty full); dropped like bytes on a wire nobody reads.
    pub bytes_unsent: u64,
}

/// A copy of the emulator's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmulatorSnapshot {
    /// OI mode.
    pub mode: OiMode,
    /// Wheel speeds in effect (right, left) \[mm/s\].
    pub wheels_mm_s: (i16, i16),
    /// Exact pose integrated from the wheel speeds.
    pub truth: Pose2D,
    /// The exact pose when the last frame was sent.
    pub truth_at_last_frame: Pose2D,
    /// Encoder counts (left, right).
    pub encoders: (u16, u16),
    /// Whether a stream is configured and running.
    pub streaming: bool,
    /// Counters.
    pub counters: EmulatorCounters,
    /// How many times each opcode was received (complete commands only).
    pub opcode_counts: [u32; 256],
    /// The last complete command's opcode.
    pub last_opcode: Option<u8>,
    /// The emulator's time.
    pub time: Timestamp,
}

impl EmulatorSnapshot {
    /// How many times `op` was received.
    pub fn count(&self, op: u8) -> u32 {
        self.opcode_counts[usize::from(op)]
    }
}

/// Largest command: Song with 255 notes.
const CMD_CAPACITY: usize = 3 + 2 * 255;

/// The emulated Create 2.
#[derive(Clone, Debug)]
pub struct Emulator {
    cfg: EmulatorConfig,
    mode: OiMode,
    cmd: Vec<u8>,
    wheels: (i16, i16),
    truth: Pose2D,
    truth_at_last_frame: Pose2D,
    travel: (f64, f64),
    stream: [u8; codec::MAX_STREAM_PACKETS],
    stream_len: usize,
    paused: bool,
    next_frame_at: Option<Timestamp>,
    bumps: (bool, bool),
    drops: (bool, bool),
    cliffs: [bool; 4],
    charge_mah: f64,
    current_ma: i16,
    last: Option<Timestamp>,
    injection: Injection,
    counters: EmulatorCounters,
    opcode_counts: [u32; 256],
    last_opcode: Option<u8>,
    frame_index: u64,
    rng: SmallRng,
    scratch: [u8; MAX_FRAME_LEN],
    payload: Vec<u8>,
}

impl Emulator {
    /// A robot in Off mode, at the origin, not streaming.
    pub fn new(cfg: EmulatorConfig) -> Self {
        Emulator {
            mode: OiMode::Off,
            cmd: Vec::with_capacity(CMD_CAPACITY),
            wheels: (0, 0),
            truth: Pose2D::ORIGIN,
            truth_at_last_frame: Pose2D::ORIGIN,
            travel: (0.0, 0.0),
            stream: [0; codec::MAX_STREAM_PACKETS],
            stream_len: 0,
            paused: false,
            next_frame_at: None,
            bumps: (false, false),
            drops: (false, false),
            cliffs: [false; 4],
            charge_mah: f64::from(cfg.charge_mah),
            current_ma: -(cfg.idle_current_ma as i16),
            last: None,
            injection: Injection::default(),
            counters: EmulatorCounters::default(),
            opcode_counts: [0; 256],
            last_opcode: None,
            frame_index: 0,
            rng: SmallRng::new(cfg.seed),
            scratch: [0; MAX_FRAME_LEN],
            payload: Vec::with_capacity(256),
            cfg,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &EmulatorConfig {
        &self.cfg
    }

    /// The OI mode.
    pub fn mode(&self) -> OiMode {
        self.mode
    }

    /// Sets the injected defects.
    pub fn inject(&mut self, injection: Injection) {
        self.injection = injection;
    }

    /// The injected defects.
    pub fn injection(&self) -> Injection {
        self.injection
    }

    /// Presses or releases the bumpers.
    pub fn set_bumps(&mut self, left: bool, right: bool) {
        self.bumps = (left, right);
    }

    /// Lifts or lowers the wheels.
    pub fn set_wheel_drop(&mut self, left: bool, right: bool) {
        self.drops = (left, right);
        self.safety_reaction();
    }

    /// Sets the cliff sensors (left, front left, front right, right).
    pub fn set_cliffs(&mut self, cliffs: [bool; 4]) {
        self.cliffs = cliffs;
        self.safety_reaction();
    }

    /// A copy of the state.
    pub fn snapshot(&self) -> EmulatorSnapshot {
        EmulatorSnapshot {
            mode: self.mode,
            wheels_mm_s: self.wheels,
            truth: self.truth,
            truth_at_last_frame: self.truth_at_last_frame,
            encoders: self.encoders(),
            streaming: self.streaming(),
            counters: self.counters,
            opcode_counts: self.opcode_counts,
            last_opcode: self.last_opcode,
            time: self.last.unwrap_or(Timestamp::ZERO),
        }
    }

    /// Adds to the count of bytes the host did not take.
    pub fn count_unsent(&mut self, n: u64) {
        self.counters.bytes_unsent += n;
    }

    fn streaming(&self) -> bool {
        self.stream_len > 0 && !self.paused && self.mode != OiMode::Off
    }

    fn encoders(&self) -> (u16, u16) {
        let k = self.cfg.geometry.metres_per_count();
        let l = (self.travel.0 / k).floor() as i64;
        let r = (self.travel.1 / k).floor() as i64;
        (
            (i64::from(self.cfg.initial_encoders.0) + l) as u16,
            (i64::from(self.cfg.initial_encoders.1) + r) as u16,
        )
    }

    fn safety_reaction(&mut self) {
        let unsafe_now = self.drops.0 || self.drops.1 || self.cliffs.iter().any(|&c| c);
        if self.mode == OiMode::Safe && unsafe_now {
            self.wheels = (0, 0);
            self.mode = OiMode::Passive;
        }
    }

    /// Integrates wheel motion up to `t`.
    fn integrate_to(&mut self, t: Timestamp) {
        let Some(last) = self.last else {
            self.last = Some(t);
            return;
        };
        if t <= last {
            return;
        }
        let dt = t.secs_since(last);
        self.last = Some(t);
        let vr = f64::from(self.wheels.0) * 1e-3;
        let vl = f64::from(self.wheels.1) * 1e-3;
        self.travel.0 += vl * dt;
        self.travel.1 += vr * dt;
        let v = 0.5 * (vl + vr);
        let w = (vr - vl) / self.cfg.geometry.wheel_base;
        let th = self.truth.theta;
        if w.abs() < 1e-12 {
            self.truth.x += v * dt * th.cos();
            self.truth.y += v * dt * th.sin();
        } else {
            let r = v / w;
            let th2 = th + w * dt;
            self.truth.x += r * (th2.sin() - th.sin());
            self.truth.y -= r * (th2.cos() - th.cos());
            self.truth.theta = normalize_angle(th2);
        }
        let load = (f64::from(self.wheels.0.unsigned_abs())
            + f64::from(self.wheels.1.unsigned_abs()))
            / (2.0 * f64::from(MAX_SPEED_MM_S));
        let current =
            f64::from(self.cfg.idle_current_ma) + f64::from(self.cfg.drive_current_ma) * load;
        self.current_ma = -(current.round() as i16);
        self.charge_mah = (self.charge_mah - current * dt / 3600.0).max(0.0);
    }

    /// Processes bytes from the host at time `now`; replies (Sensors, Query List) are appended
    /// to `out`. Commands may be split across calls.
    pub fn receive(&mut self, bytes: &[u8], now: Timestamp, out: &mut Vec<u8>) {
        self.integrate_to(now);
        self.counters.bytes_received += bytes.len() as u64;
        for &b in bytes {
            if self.cmd.is_empty() && command_len(b, &[]).is_err() {
                self.counters.unknown_bytes += 1;
                continue;
            }
            self.cmd.push(b);
            if let Ok(Some(total)) = command_len(self.cmd[0], &self.cmd[1..])
                && self.cmd.len() >= total
            {
                let cmd = std::mem::take(&mut self.cmd);
                self.execute(&cmd, now, out);
                self.cmd = cmd;
                self.cmd.clear();
            }
        }
    }

    fn execute(&mut self, cmd: &[u8], now: Timestamp, out: &mut Vec<u8>) {
        let op = cmd[0];
        let data = &cmd[1..];
        self.counters.commands += 1;
        self.opcode_counts[usize::from(op)] += 1;
        self.last_opcode = Some(op);
        if self.mode == OiMode::Off && op != opcode::START {
            self.counters.ignored_commands += 1;
            return;
        }
        let be = |i: usize| i16::from_be_bytes([data[i], data[i + 1]]);
        match op {
            opcode::START => {
                self.mode = OiMode::Passive;
                self.wheels = (0, 0);
            }
            opcode::SAFE | opcode::CONTROL => {
                self.mode = OiMode::Safe;
                self.safety_reaction();
            }
            opcode::FULL => self.mode = OiMode::Full,
            opcode::POWER | opcode::SPOT | opcode::CLEAN | opcode::MAX | opcode::SEEK_DOCK => {
                self.mode = OiMode::Passive;
                self.wheels = (0, 0);
            }
            opcode::STOP => {
                self.mode = OiMode::Off;
                self.wheels = (0, 0);
                self.stream_len = 0;
                self.next_frame_at = None;
            }
            opcode::RESET => {
                self.mode = OiMode::Off;
                self.wheels = (0, 0);
                self.stream_len = 0;
                self.next_frame_at = None;
                out.extend_from_slice(b"bl-start\r\nCreate 2 OI emulator\r\n");
            }
            opcode::DRIVE | opcode::DRIVE_DIRECT | opcode::DRIVE_PWM => {
                if !self.mode.drivable() {
                    self.counters.ignored_commands += 1;
                    return;
                }
                let m = MAX_SPEED_MM_S;
                self.wheels = match op {
                    opcode::DRIVE => {
                        let (r, l) =
                            drive_wheel_speeds(be(0), be(2), self.cfg.geometry.wheel_base * 1000.0);
                        (r.round() as i16, l.round() as i16)
                    }
                    opcode::DRIVE_DIRECT => (be(0).clamp(-m, m), be(2).clamp(-m, m)),
                    _ => {
                        let pwm = |p: i16| (i32::from(p.clamp(-255, 255)) * 500 / 255) as i16;
                        (pwm(be(0)), pwm(be(2)))
                    }
                };
            }
            opcode::SENSORS => {
                let id = data[0];
                if packet_size(id).is_some() {
                    self.write_packet_data(id, out);
                    self.counters.sensor_replies += 1;
                } else {
                    self.counters.ignored_commands += 1;
                }
            }
            opcode::QUERY_LIST => {
                let ids = &data[1..];
                if ids.iter().all(|&id| packet_size(id).is_some()) {
                    for &id in ids {
                        self.write_packet_data(id, out);
                    }
                    self.counters.sensor_replies += 1;
                } else {
                    self.counters.ignored_commands += 1;
                }
            }
            opcode::STREAM => {
                let ids = &data[1..];
                let total: Option<usize> =
                    ids.iter().map(|&id| packet_size(id).map(|s| s + 1)).sum();
                match total {
                    Some(t) if t <= 255 && ids.len() <= self.stream.len() => {
                        self.stream[..ids.len()].copy_from_slice(ids);
                        self.stream_len = ids.len();
                        self.paused = false;
                        self.next_frame_at =
                            (!ids.is_empty()).then(|| now + self.cfg.stream_period);
                    }
                    _ => self.counters.ignored_commands += 1,
                }
            }
            opcode::PAUSE_RESUME_STREAM => {
                self.paused = data[0] == 0;
                if !self.paused {
                    self.next_frame_at = Some(now + self.cfg.stream_period);
                }
            }
            // LEDs, songs, motors, schedule, baud...: accepted, no effect on what is emulated.
            _ => {}
        }
    }

    fn write_packet_data(&self, id: u8, out: &mut Vec<u8>) {
        if let Some((lo, hi)) = group_members(id) {
            for member in lo..=hi {
                self.write_packet_data(member, out);
            }
            return;
        }
        let u16be = |out: &mut Vec<u8>, v: u16| out.extend_from_slice(&v.to_be_bytes());
        let (enc_l, enc_r) = self.encoders();
        match id {
            packet::BUMPS_WHEEL_DROPS => out.push(
                u8::from(self.bumps.1)
                    | u8::from(self.bumps.0) << 1
                    | u8::from(self.drops.1) << 2
                    | u8::from(self.drops.0) << 3,
            ),
            9..=12 => out.push(u8::from(self.cliffs[usize::from(id - 9)])),
            packet::VOLTAGE => u16be(out, self.cfg.voltage_mv),
            packet::CURRENT => u16be(out, self.current_ma as u16),
            packet::TEMPERATURE => out.push(25),
            packet::CHARGE => u16be(out, self.charge_mah.round() as u16),
            packet::CAPACITY => u16be(out, self.cfg.capacity_mah),
            packet::OI_MODE => out.push(self.mode.as_u8()),
            packet::STREAM_PACKETS => out.push(self.stream_len as u8),
            packet::REQUESTED_VELOCITY => u16be(
                out,
                ((i32::from(self.wheels.0) + i32::from(self.wheels.1)) / 2) as u16,
            ),
            packet::REQUESTED_RADIUS => u16be(out, codec::RADIUS_STRAIGHT as u16),
            packet::REQUESTED_RIGHT_VELOCITY => u16be(out, self.wheels.0 as u16),
            packet::REQUESTED_LEFT_VELOCITY => u16be(out, self.wheels.1 as u16),
            packet::LEFT_ENCODER => u16be(out, enc_l),
            packet::RIGHT_ENCODER => u16be(out, enc_r),
            other => {
                let n = packet_size(other).unwrap_or(0);
                out.extend(std::iter::repeat_n(0u8, n));
            }
        }
    }

    fn garbage(&mut self, n: usize, out: &mut Vec<u8>) {
        for _ in 0..n {
            let mut b = self.rng.byte();
            if b == SYNC {
                b = !SYNC;
            }
            out.push(b);
        }
        self.counters.garbage_bytes_sent += n as u64;
    }

    fn emit_frame(&mut self, out: &mut Vec<u8>) {
        let mut payload = std::mem::take(&mut self.payload);
        payload.clear();
        for i in 0..self.stream_len {
            let id = self.stream[i];
            payload.push(id);
            self.write_packet_data(id, &mut payload);
        }
        let encoded = encode_stream_frame(&mut self.scratch, &payload);
        self.payload = payload;
        let Ok(len) = encoded else {
            return;
        };
        self.frame_index += 1;
        self.truth_at_last_frame = self.truth;
        let inj = self.injection;
        let k = self.frame_index;
        let hits = |every: u32| every > 0 && k.is_multiple_of(u64::from(every));
        if inj.garbage_only {
            self.garbage(len, out);
            return;
        }
        if hits(inj.garbage_every) {
            let n = 1 + (self.rng.byte() % 8) as usize;
            self.garbage(n, out);
        }
        self.counters.frames_sent += 1;
        if hits(inj.corrupt_every) {
            self.scratch[len - 1] = self.scratch[len - 1].wrapping_add(1);
            self.counters.frames_corrupted += 1;
            out.extend_from_slice(&self.scratch[..len]);
        } else if hits(inj.truncate_every) {
            self.counters.frames_truncated += 1;
            out.extend_from_slice(&self.scratch[..len / 2]);
        } else {
            out.extend_from_slice(&self.scratch[..len]);
        }
    }

    /// Advances the robot to `now`: integrates motion and appends every frame due by then to
    /// `out` (each with the state at its own send time).
    pub fn advance(&mut self, now: Timestamp, out: &mut Vec<u8>) {
        let period = self.cfg.stream_period;
        while let Some(t) = self.next_frame_at {
            if t > now {
                break;
            }
            if !self.streaming() || self.injection.silent {
                self.next_frame_at = Some(now + period);
                break;
            }
            self.integrate_to(t);
            self.emit_frame(out);
            self.next_frame_at = Some(t + period);
        }
        self.integrate_to(now);
    }
}

impl crate::serial_robot::SerialRobot for Emulator {
    type Snapshot = EmulatorSnapshot;

    fn receive(&mut self, bytes: &[u8], now: Timestamp, out: &mut Vec<u8>) {
        Emulator::receive(self, bytes, now, out);
    }

    fn advance(&mut self, now: Timestamp, out: &mut Vec<u8>) {
        Emulator::advance(self, now, out);
    }

    fn count_unsent(&mut self, n: u64) {
        Emulator::count_unsent(self, n);
    }

    fn snapshot(&self) -> EmulatorSnapshot {
        Emulator::snapshot(self)
    }

    fn link_name(&self) -> &'static str {
        "emulator:create2"
    }

    fn thread_name(&self) -> &'static str {
        "create2-emu"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cris::create2::StreamParser;
    use cris::create2::codec::{StreamFrame, encode_drive};

    fn t(ms: u64) -> Timestamp {
        Timestamp::from_millis(ms)
    }

    fn frames(bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut p = StreamParser::new(None);
        p.push(bytes);
        let mut v = Vec::new();
        while let Some(f) = p.next_frame() {
            v.push(f.bytes().to_vec());
        }
        v
    }

    #[test]
    fn mode_transitions_follow_the_spec() {
        let mut e = Emulator::new(EmulatorConfig::default());
        let mut out = Vec::new();
        assert_eq!(e.mode(), OiMode::Off);
        e.receive(&[opcode::SAFE], t(0), &mut out);
        assert_eq!(e.mode(), OiMode::Off, "Safe is ignored before Start");
        e.receive(&[opcode::START], t(1), &mut out);
        assert_eq!(e.mode(), OiMode::Passive);
        e.receive(&[145, 0, 100, 0, 100], t(2), &mut out);
        assert_eq!(e.snapshot().wheels_mm_s, (0, 0), "no driving in Passive");
        e.receive(&[opcode::SAFE], t(3), &mut out);
        assert_eq!(e.mode(), OiMode::Safe);
        e.receive(&[opcode::FULL], t(4), &mut out);
        assert_eq!(e.mode(), OiMode::Full);
        e.receive(&[opcode::SPOT], t(5), &mut out);
        assert_eq!(e.mode(), OiMode::Passive);
        e.receive(&[opcode::STOP], t(6), &mut out);
        assert_eq!(e.mode(), OiMode::Off);
        let s = e.snapshot();
        assert_eq!(s.count(opcode::SAFE), 2);
        assert_eq!(s.counters.ignored_commands, 2);
        assert_eq!(s.last_opcode, Some(opcode::STOP));
    }

    #[test]
    fn drives_and_integrates_exactly() {
        let mut e = Emulator::new(EmulatorConfig::default());
        let mut out = Vec::new();
        e.receive(&[128, 132], t(0), &mut out);
        e.receive(&[145, 0, 200, 0, 200], t(0), &mut out); // 200 mm/s both
        e.advance(t(1000), &mut out);
        let s = e.snapshot();
        assert!((s.truth.x - 0.2).abs() < 1e-12 && s.truth.y.abs() < 1e-12);
        let k = EncoderGeometry::default().metres_per_count();
        assert_eq!(s.encoders.0, (0.2 / k).floor() as u16);
        // Drive turning in place counter-clockwise at 100 mm/s for 1 s.
        let mut b = [0u8; 5];
        encode_drive(&mut b, 100, codec::RADIUS_TURN_CCW).unwrap();
        e.receive(&b, t(1000), &mut out);
        e.advance(t(2000), &mut out);
        let s = e.snapshot();
        assert_eq!(s.wheels_mm_s, (100, -100));
        assert!((s.truth.theta - 0.2 / 0.235).abs() < 1e-9);
        assert!((s.truth.x - 0.2).abs() < 1e-9);
    }

    #[test]
    fn streams_every_period_with_valid_checksums() {
        let mut e = Emulator::new(EmulatorConfig::default());
        let mut out = Vec::new();
        e.receive(&[128, 148, 3, 7, 35, 43], t(0), &mut out);
        assert!(out.is_empty());
        e.advance(t(150), &mut out);
        let f = frames(&out);
        assert_eq!(f.len(), 10, "one frame per 15 ms");
        for fr in &f {
            let d = StreamFrame::decode(fr).unwrap();
            let ids: Vec<u8> = d.packets().map(|p| p.id).collect();
            assert_eq!(ids, vec![7, 35, 43]);
        }
        assert_eq!(e.snapshot().counters.frames_sent, 10);
        out.clear();
        e.receive(&[150, 0], t(150), &mut out);
        e.advance(t(300), &mut out);
        assert!(out.is_empty(), "paused");
        e.receive(&[150, 1], t(300), &mut out);
        e.advance(t(330), &mut out);
        assert_eq!(frames(&out).len(), 2);
        out.clear();
        e.receive(&[173], t(330), &mut out);
        e.advance(t(400), &mut out);
        assert!(out.is_empty(), "Stop ends the stream");
    }

    #[test]
    fn answers_sensor_queries_including_group_100() {
        let mut e = Emulator::new(EmulatorConfig::default());
        let mut out = Vec::new();
        e.receive(&[128, 131], t(0), &mut out);
        e.receive(&[142, 100], t(0), &mut out);
        assert_eq!(out.len(), 80);
        assert_eq!(out[40], 2, "OI mode at offset 40 of packet 100");
        assert_eq!(u16::from_be_bytes([out[17], out[18]]), 15_600, "voltage");
        assert_eq!(u16::from_be_bytes([out[24], out[25]]), 2_696, "capacity");
        out.clear();
        e.receive(&[149, 2, 35, 22], t(0), &mut out);
        assert_eq!(out, vec![2, 0x3C, 0xF0]);
    }

    #[test]
    fn safe_mode_reverts_to_passive_on_wheel_drop() {
        let mut e = Emulator::new(EmulatorConfig::default());
        let mut out = Vec::new();
        e.receive(&[128, 131, 145, 0, 100, 0, 100], t(0), &mut out);
        assert_eq!(e.snapshot().wheels_mm_s, (100, 100));
        e.set_wheel_drop(true, false);
        assert_eq!(e.mode(), OiMode::Passive);
        assert_eq!(e.snapshot().wheels_mm_s, (0, 0));
        // Full mode has no safety reaction.
        e.set_wheel_drop(false, false);
        e.receive(&[132, 145, 0, 100, 0, 100], t(1), &mut out);
        e.set_cliffs([false, true, false, false]);
        assert_eq!(e.mode(), OiMode::Full);
        e.receive(&[142, 7], t(2), &mut out);
        e.receive(&[142, 10], t(2), &mut out);
        assert_eq!(out, vec![0, 1]);
    }

    #[test]
    fn skips_songs_leds_and_unknown_bytes() {
        let mut e = Emulator::new(EmulatorConfig::default());
        let mut out = Vec::new();
        // Start, song 0 with 2 notes, play, LEDs, digits, an unknown byte, then Safe, split
        // across calls.
        let bytes = [
            128, 140, 0, 2, 70, 10, 72, 10, 141, 0, 139, 0, 0, 0, 164, 32, 32, 32, 32, 0x42, 131,
        ];
        for chunk in bytes.chunks(3) {
            e.receive(chunk, t(0), &mut out);
        }
        let s = e.snapshot();
        assert_eq!(s.mode, OiMode::Safe);
        assert_eq!(s.count(140), 1);
        assert_eq!(s.count(164), 1);
        assert_eq!(s.counters.unknown_bytes, 1);
        assert_eq!(s.counters.commands, 6);
    }

    #[test]
    fn injected_defects_are_counted() {
        let mut e = Emulator::new(EmulatorConfig::default());
        let mut out = Vec::new();
        e.receive(&[128, 148, 2, 7, 35], t(0), &mut out);
        e.inject(Injection {
            corrupt_every: 3,
            truncate_every: 5,
            garbage_every: 7,
            ..Default::default()
        });
        e.advance(t(15 * 105), &mut out);
        let c = e.snapshot().counters;
        assert_eq!(c.frames_sent, 105);
        assert_eq!(c.frames_corrupted, 35);
        assert_eq!(
            c.frames_truncated,
            21 - 7,
            "multiples of 15 are corrupted, not truncated"
        );
        assert!(c.garbage_bytes_sent >= 15);
        let good = frames(&out).len() as u64;
        assert_eq!(good, 105 - 35 - 14);
        e.inject(Injection {
            garbage_only: true,
            ..Default::default()
        });
        out.clear();
        e.advance(t(15 * 110), &mut out);
        assert!(!out.is_empty() && frames(&out).is_empty());
        e.inject(Injection {
            silent: true,
            ..Default::default()
        });
        out.clear();
        e.advance(t(15 * 120), &mut out);
        assert!(out.is_empty());
    }
}
