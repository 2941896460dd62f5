//! The Kobuki (TurtleBot 2) serial protocol: pure functions from and to bytes.
//!
//! A packet is `AA 55 | length | payload | checksum`: the length counts the payload only (at
//! least 3), the checksum is the XOR of the length and every payload byte, so the XOR of
//! everything after the two headers is zero. The payload is a series of sub-payloads
//! `id | length | data`; multi-byte values are little endian. Commands (host → robot) and
//! feedback (robot → host, 50 Hz from power-on) use the same framing. Written from the
//! protocol appendix of the Kobuki driver documentation (yujinrobot/kobuki_core).

/// The two header bytes.
pub const HEADER: [u8; 2] = [0xAA, 0x55];

/// The longest packet: headers, length, 255 payload bytes, checksum.
pub const MAX_PACKET: usize = 259;

/// The shortest payload (one sub-payload of one byte).
pub const MIN_PAYLOAD: usize = 3;

/// Command sub-payload identifiers.
pub mod command {
    /// Base Control: speed (i16, mm/s), radius (i16, mm).
    pub const BASE_CONTROL: u8 = 1;
    /// Sound: note (u16), duration (u8, ms).
    pub const SOUND: u8 = 3;
    /// Sound Sequence: a predefined sound (u8).
    pub const SOUND_SEQUENCE: u8 = 4;
    /// Request Extra: flags (u16): 0x01 hardware version, 0x02 firmware version, 0x08 UDID.
    pub const REQUEST_EXTRA: u8 = 9;
    /// General Purpose Output (u16 flags: digital outputs, external power, LEDs).
    pub const GENERAL_PURPOSE_OUTPUT: u8 = 12;
    /// Set Controller Gain: type (u8), P, I, D (u32, ×1000).
    pub const SET_CONTROLLER_GAIN: u8 = 13;
    /// Get Controller Gain (u8, unused).
    pub const GET_CONTROLLER_GAIN: u8 = 14;
}

/// Feedback sub-payload identifiers.
pub mod feedback {
    /// Basic Sensor Data (15 bytes).
    pub const BASIC_SENSOR_DATA: u8 = 1;
    /// Docking IR (3 bytes).
    pub const DOCKING_IR: u8 = 3;
    /// Inertial sensor: angle (i16, 0.01°), angle rate (i16, 0.01°/s), 3 unused bytes.
    pub const INERTIAL_SENSOR: u8 = 4;
    /// Cliff sensor PSD values (3 × u16).
    pub const CLIFF: u8 = 5;
    /// Wheel motor currents (2 × u8, 10 mA).
    pub const CURRENT: u8 = 6;
    /// Hardware version: patch, minor, major, 0.
    pub const HARDWARE_VERSION: u8 = 10;
    /// Firmware version: patch, minor, major, 0.
    pub const FIRMWARE_VERSION: u8 = 11;
    /// Raw data of the 3-axis gyro.
    pub const RAW_GYRO: u8 = 13;
    /// General purpose input (16 bytes).
    pub const GENERAL_PURPOSE_INPUT: u8 = 16;
    /// Unique device identifier (3 × u32).
    pub const UDID: u8 = 19;
    /// Controller info: type, P, I, D.
    pub const CONTROLLER_INFO: u8 = 21;
}

/// Request Extra flags.
pub mod extra {
    /// Hardware version.
    pub const HARDWARE_VERSION: u16 = 0x01;
    /// Firmware version.
    pub const FIRMWARE_VERSION: u16 = 0x02;
    /// Unique device identifier.
    pub const UDID: u16 = 0x08;
}

/// The distance between the wheels the firmware assumes (the "bias"), 230 mm.
pub const BIAS_MM: f64 = 230.0;

/// Why bytes cannot be encoded into a packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum KobukiEncodeError {
    /// The output buffer is too small.
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
    },
    /// The payload is shorter than 3 or longer than 255 bytes.
    PayloadLength {
        /// The payload length.
        len: usize,
    },
}

/// The XOR of `bytes` (the checksum of length and payload).
pub fn xor(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0, |a, b| a ^ b)
}

/// Writes the packet carrying `payload` (sub-payloads already laid out) into `out`; returns its
/// length (payload + 4).
pub fn encode_packet(payload: &[u8], out: &mut [u8]) -> Result<usize, KobukiEncodeError> {
    let n = payload.len();
    if !(MIN_PAYLOAD..=255).contains(&n) {
        return Err(KobukiEncodeError::PayloadLength { len: n });
    }
    let total = n + 4;
    if out.len() < total {
        return Err(KobukiEncodeError::BufferTooSmall { needed: total });
    }
    out[..2].copy_from_slice(&HEADER);
    out[2] = n as u8;
    out[3..3 + n].copy_from_slice(payload);
    out[3 + n] = xor(&out[2..3 + n]);
    Ok(total)
}

/// The Base Control packet: `speed` mm/s, `radius` mm (10 bytes).
pub fn encode_base_control(speed: i16, radius: i16) -> [u8; 10] {
    let s = speed.to_le_bytes();
    let r = radius.to_le_bytes();
    let payload = [command::BASE_CONTROL, 4, s[0], s[1], r[0], r[1]];
    let mut out = [0u8; 10];
    // Six payload bytes always fit ten.
    let _ = encode_packet(&payload, &mut out);
    out
}

/// The Request Extra packet for `flags` (8 bytes).
pub fn encode_request_extra(flags: u16) -> [u8; 8] {
    let f = flags.to_le_bytes();
    let mut out = [0u8; 8];
    let _ = encode_packet(&[command::REQUEST_EXTRA, 2, f[0], f[1]], &mut out);
    out
}

/// kobuki_core's conversion of a twist (`vx` m/s, `wz` rad/s) into Base Control (speed mm/s,
/// radius mm), with its ε of 0.0001, its saturation to i16 and its truncation toward zero:
///
/// - straight (|wz| < ε): radius 0, speed 1000·vx;
/// - turning in place (|vx| < ε, or |radius| ≤ 1 mm): radius 1, speed 1000·wz·b/2;
/// - an arc: radius 1000·vx/wz, speed (radius ± 1000·b/2)·wz, the outer wheel's speed.
pub fn twist_to_base_control(vx: f64, wz: f64) -> (i16, i16) {
    const EPS: f64 = 0.0001;
    let b = BIAS_MM / 1000.0;
    let bound = |v: f64| v.clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16;
    if wz.abs() < EPS {
        return (bound(1000.0 * vx), 0);
    }
    let radius = vx * 1000.0 / wz;
    if vx.abs() < EPS || radius.abs() <= 1.0 {
        return (bound(1000.0 * b * wz / 2.0), 1);
    }
    let speed = if radius > 0.0 {
        (radius + 1000.0 * b / 2.0) * wz
    } else {
        (radius - 1000.0 * b / 2.0) * wz
    };
    (bound(speed), bound(radius))
}

/// The wheel speeds (left, right) in mm/s a Base Control command asks for, by the protocol's
/// conversion table: radius 0 is a translation at `speed`; radius 1 (and −1, mirrored) a
/// rotation in place, `speed` the right wheel's speed (positive: counter-clockwise); otherwise
/// `speed` is the outer wheel's speed on an arc of `radius` mm (positive: centre on the left).
pub fn base_control_to_wheels(speed: i16, radius: i16) -> (f64, f64) {
    let s = f64::from(speed);
    let half = BIAS_MM / 2.0;
    match radius {
        0 => (s, s),
        1 => (-s, s),
        -1 => (s, -s),
        r => {
            let r = f64::from(r);
            // speed = v·(R ± b/2)/R: the outer wheel. v = speed·R/(R ± b/2).
            let v = if r > 0.0 {
                s * r / (r + half)
            } else {
                s * r / (r - half)
            };
            let w = v / r;
            (v - w * half, v + w * half)
        }
    }
}

/// The Basic Sensor Data sub-payload (id 1, 15 bytes).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct BasicSensorData {
    /// The robot's time stamp \[ms\], wrapping at 65536.
    pub timestamp: u16,
    /// Bumpers: 0x01 right, 0x02 centre, 0x04 left.
    pub bumper: u8,
    /// Wheel drops: 0x01 right, 0x02 left.
    pub wheel_drop: u8,
    /// Cliffs: 0x01 right, 0x02 centre, 0x04 left.
    pub cliff: u8,
    /// Left encoder \[ticks\], wrapping; increments forward.
    pub left_encoder: u16,
    /// Right encoder \[ticks\].
    pub right_encoder: u16,
    /// Left motor PWM (negative backwards).
    pub left_pwm: i8,
    /// Right motor PWM.
    pub right_pwm: i8,
    /// Buttons: 0x01 B0, 0x02 B1, 0x04 B2.
    pub buttons: u8,
    /// Charger: 0 discharging, 2 docking charged, 6 docking charging, 18 adapter charged, 22
    /// adapter charging.
    pub charger: u8,
    /// Battery voltage \[0.1 V\].
    pub battery: u8,
    /// Over-current: 0x01 left wheel, 0x02 right wheel.
    pub overcurrent: u8,
}

impl BasicSensorData {
    /// The data length.
    pub const LEN: usize = 15;

    /// Decodes the 15 data bytes.
    pub fn decode(d: &[u8]) -> Option<BasicSensorData> {
        if d.len() != Self::LEN {
            return None;
        }
        let u16_at = |i: usize| u16::from_le_bytes([d[i], d[i + 1]]);
        Some(BasicSensorData {
            timestamp: u16_at(0),
            bumper: d[2],
            wheel_drop: d[3],
            cliff: d[4],
            left_encoder: u16_at(5),
            right_encoder: u16_at(7),
            left_pwm: d[9] as i8,
            right_pwm: d[10] as i8,
            buttons: d[11],
            charger: d[12],
            battery: d[13],
            overcurrent: d[14],
        })
    }

    /// Encodes the sub-payload (id, length and the 15 bytes).
    pub fn encode(&self) -> [u8; 17] {
        let mut o = [0u8; 17];
        o[0] = feedback::BASIC_SENSOR_DATA;
        o[1] = Self::LEN as u8;
        o[2..4].copy_from_slice(&self.timestamp.to_le_bytes());
        o[4] = self.bumper;
        o[5] = self.wheel_drop;
        o[6] = self.cliff;
        o[7..9].copy_from_slice(&self.left_encoder.to_le_bytes());
        o[9..11].copy_from_slice(&self.right_encoder.to_le_bytes());
        o[11] = self.left_pwm as u8;
        o[12] = self.right_pwm as u8;
        o[13] = self.buttons;
        o[14] = self.charger;
        o[15] = self.battery;
        o[16] = self.overcurrent;
        o
    }
}

/// The sub-payloads of a validated packet's payload, as (id, data).
pub fn sub_payloads(payload: &[u8]) -> SubPayloads<'_> {
    SubPayloads { rest: payload }
}

/// An iterator over sub-payloads (stops at the first one that runs past the payload).
#[derive(Clone, Debug)]
pub struct SubPayloads<'a> {
    rest: &'a [u8],
}

impl<'a> Iterator for SubPayloads<'a> {
    type Item = (u8, &'a [u8]);

    fn next(&mut self) -> Option<Self::Item> {
        let [id, len, rest @ ..] = self.rest else {
            return None;
        };
        let n = usize::from(*len);
        if rest.len() < n {
            self.rest = &[];
            return None;
        }
        let (data, tail) = rest.split_at(n);
        self.rest = tail;
        Some((*id, data))
    }
}

/// Whether `payload`'s sub-payload lengths add up to exactly its length.
pub fn sub_payloads_tile(payload: &[u8]) -> bool {
    let mut i = 0;
    while i < payload.len() {
        if i + 2 > payload.len() {
            return false;
        }
        i += 2 + usize::from(payload[i + 1]);
    }
    i == payload.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base_control_vectors_by_the_protocol_rules() {
        // The conversion table of the protocol appendix and kobuki_core's diff_drive.cpp,
        // byte for byte (computed independently of this code from the same rules).
        let v = |vx, wz| {
            let (s, r) = twist_to_base_control(vx, wz);
            encode_base_control(s, r)
        };
        assert_eq!(
            v(0.0, 0.0),
            [0xAA, 0x55, 0x06, 0x01, 0x04, 0x00, 0x00, 0x00, 0x00, 0x03]
        );
        assert_eq!(
            v(0.1, 0.0),
            [0xAA, 0x55, 0x06, 0x01, 0x04, 0x64, 0x00, 0x00, 0x00, 0x67]
        );
        assert_eq!(
            v(0.0, 1.0),
            [0xAA, 0x55, 0x06, 0x01, 0x04, 0x73, 0x00, 0x01, 0x00, 0x71]
        );
        assert_eq!(
            v(0.0, -1.0),
            [0xAA, 0x55, 0x06, 0x01, 0x04, 0x8D, 0xFF, 0x01, 0x00, 0x70]
        );
        assert_eq!(
            v(0.2, 0.5),
            [0xAA, 0x55, 0x06, 0x01, 0x04, 0x01, 0x01, 0x90, 0x01, 0x92]
        );
        assert_eq!(
            v(0.2, -0.5),
            [0xAA, 0x55, 0x06, 0x01, 0x04, 0x01, 0x01, 0x70, 0xFE, 0x8D]
        );
        assert_eq!(
            v(-0.2, 0.5),
            [0xAA, 0x55, 0x06, 0x01, 0x04, 0xFF, 0xFE, 0x70, 0xFE, 0x8C]
        );
        assert_eq!(
            encode_request_extra(0x0B),
            [0xAA, 0x55, 0x04, 0x09, 0x02, 0x0B, 0x00, 0x04]
        );
    }

    #[test]
    fn the_wheels_of_a_command() {
        assert_eq!(base_control_to_wheels(100, 0), (100.0, 100.0));
        assert_eq!(base_control_to_wheels(115, 1), (-115.0, 115.0));
        // speed 257 at radius 400: v = 257·400/515, the outer (right) wheel at 257.
        let (l, r) = base_control_to_wheels(257, 400);
        assert!((r - 257.0).abs() < 1e-9, "{l} {r}");
        assert!(((l + r) / 2.0 - 257.0 * 400.0 / 515.0).abs() < 1e-9);
        let (l, r) = base_control_to_wheels(257, -400);
        assert!((l - 257.0).abs() < 1e-9 && r < l, "{l} {r}");
        // Back and forth: the wheels of the converted twist are the twist's, to the mm/s.
        for (vx, wz) in [(0.2, 0.5), (-0.3, 0.4), (0.25, -1.0), (0.0, 2.0)] {
            let (s, r) = twist_to_base_control(vx, wz);
            let (l, rr) = base_control_to_wheels(s, r);
            let (el, er) = (1000.0 * (vx - wz * 0.115), 1000.0 * (vx + wz * 0.115));
            assert!(
                (l - el).abs() < 1.5 && (rr - er).abs() < 1.5,
                "{vx} {wz}: {l} {rr}"
            );
        }
    }

    #[test]
    fn the_feedback_example_packet() {
        // Basic sensor data (timestamp 0x1234, left encoder 1000, right 65535, battery 16.0 V)
        // and an inertial sub-payload (90.00°), computed from the protocol tables.
        let pkt = [
            0xAA, 0x55, 0x1A, 0x01, 0x0F, 0x34, 0x12, 0x00, 0x00, 0x00, 0xE8, 0x03, 0xFF, 0xFF,
            0x00, 0x00, 0x00, 0x00, 0xA0, 0x00, 0x04, 0x07, 0x28, 0x23, 0x00, 0x00, 0x00, 0x00,
            0x00, 0x71,
        ];
        assert_eq!(xor(&pkt[2..]), 0, "checksum");
        let payload = &pkt[3..pkt.len() - 1];
        assert!(sub_payloads_tile(payload));
        let subs: Vec<_> = sub_payloads(payload).collect();
        assert_eq!(subs.len(), 2);
        let b = BasicSensorData::decode(subs[0].1).unwrap();
        assert_eq!(
            (b.timestamp, b.left_encoder, b.right_encoder, b.battery),
            (0x1234, 1000, 65535, 160)
        );
        assert_eq!(subs[1].0, feedback::INERTIAL_SENSOR);
        assert_eq!(i16::from_le_bytes([subs[1].1[0], subs[1].1[1]]), 9000);
        let mut again = [0u8; 30];
        let mut body = Vec::new();
        body.extend_from_slice(&b.encode());
        body.extend_from_slice(&[0x04, 0x07, 0x28, 0x23, 0, 0, 0, 0, 0]);
        assert_eq!(encode_packet(&body, &mut again), Ok(30));
        assert_eq!(again, pkt);
    }
}
