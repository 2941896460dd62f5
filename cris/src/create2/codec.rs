//! Pure codec of the iRobot Create 2 Open Interface (OI): commands are encoded into a
//! caller-provided buffer, stream frames decoded from a slice. No I/O, no allocation.
//!
//! Facts from the Create 2 OI specification used here:
//! - 115200 baud 8N1; every command is an opcode byte followed by its data bytes.
//! - Start (128) → Passive; Safe (131) / Full (132) → Safe / Full; Stop (173) → Off.
//! - Drive (137): velocity \[mm/s, ±500\] and radius [mm, ±2000; 0x8000/0x7FFF straight, ±1 turn
//!   in place], big-endian i16. Drive Direct (145): right then left wheel \[mm/s, ±500\].
//! - Stream (148): `[148][n]\[id…\]`; the robot then sends every 15 ms a frame
//!   `[19][n][id data…]\[checksum\]` where `n` counts the bytes between itself and the checksum
//!   and all bytes of the frame sum to 0 modulo 256.
//! - Sensor packets used: 7 bumps and wheel drops (bit 0 bump right, 1 bump left, 2 drop right,
//!   3 drop left), 9–12 cliffs, 22 voltage \[mV u16\], 23 current \[mA i16\], 25 charge \[mAh u16\],
//!   26 capacity \[mAh u16\], 35 OI mode \[u8\], 43/44 left/right encoder counts \[u16, wrapping\].

use crate::error::FrameDecodeError;

/// The header byte of a stream frame.
pub const SYNC: u8 = 19;
/// Largest wheel speed the OI accepts \[mm/s\].
pub const MAX_SPEED_MM_S: i16 = 500;
/// Largest turn radius the OI accepts \[mm\].
pub const MAX_RADIUS_MM: i16 = 2000;
/// Drive radius meaning "straight" (0x8000).
pub const RADIUS_STRAIGHT: i16 = i16::MIN;
/// Alternative drive radius meaning "straight" (0x7FFF).
pub const RADIUS_STRAIGHT_ALT: i16 = i16::MAX;
/// Drive radius meaning "turn in place clockwise".
pub const RADIUS_TURN_CW: i16 = -1;
/// Drive radius meaning "turn in place counter-clockwise".
pub const RADIUS_TURN_CCW: i16 = 1;
/// Most packets one stream may request.
pub const MAX_STREAM_PACKETS: usize = 32;
/// Longest stream frame: header, length, 255 payload bytes, checksum.
pub const MAX_FRAME_LEN: usize = 258;

/// OI opcodes.
pub mod opcode {
    /// Reset (soft reset, prints a banner).
    pub const RESET: u8 = 7;
    /// Start: enter Passive mode.
    pub const START: u8 = 128;
    /// Baud: set the baud rate (1 data byte).
    pub const BAUD: u8 = 129;
    /// Control: same as Safe (older OI).
    pub const CONTROL: u8 = 130;
    /// Safe mode.
    pub const SAFE: u8 = 131;
    /// Full mode.
    pub const FULL: u8 = 132;
    /// Power down (Passive).
    pub const POWER: u8 = 133;
    /// Spot cleaning (Passive).
    pub const SPOT: u8 = 134;
    /// Cleaning (Passive).
    pub const CLEAN: u8 = 135;
    /// Max cleaning (Passive).
    pub const MAX: u8 = 136;
    /// Drive: velocity, radius (4 data bytes).
    pub const DRIVE: u8 = 137;
    /// Cleaning motors (1 data byte).
    pub const MOTORS: u8 = 138;
    /// LEDs (3 data bytes).
    pub const LEDS: u8 = 139;
    /// Song: number, length, notes (2 + 2·length data bytes).
    pub const SONG: u8 = 140;
    /// Play a song (1 data byte).
    pub const PLAY: u8 = 141;
    /// Sensors: one packet, answered without header or checksum (1 data byte).
    pub const SENSORS: u8 = 142;
    /// Seek the dock (Passive).
    pub const SEEK_DOCK: u8 = 143;
    /// PWM of the cleaning motors (3 data bytes).
    pub const PWM_MOTORS: u8 = 144;
    /// Drive Direct: right, left wheel velocity (4 data bytes).
    pub const DRIVE_DIRECT: u8 = 145;
    /// Drive PWM: right, left wheel PWM (4 data bytes).
    pub const DRIVE_PWM: u8 = 146;
    /// Stream: count and packet ids.
    pub const STREAM: u8 = 148;
    /// Query List: count and packet ids, answered without header or checksum.
    pub const QUERY_LIST: u8 = 149;
    /// Pause (0) / resume (1) the stream (1 data byte).
    pub const PAUSE_RESUME_STREAM: u8 = 150;
    /// Scheduling LEDs (2 data bytes).
    pub const SCHEDULING_LEDS: u8 = 162;
    /// Digit LEDs raw (4 data bytes).
    pub const DIGIT_LEDS_RAW: u8 = 163;
    /// Digit LEDs ASCII (4 data bytes).
    pub const DIGIT_LEDS_ASCII: u8 = 164;
    /// Buttons (1 data byte).
    pub const BUTTONS: u8 = 165;
    /// Schedule (15 data bytes).
    pub const SCHEDULE: u8 = 167;
    /// Set day and time (3 data bytes).
    pub const SET_DAY_TIME: u8 = 168;
    /// Stop: enter Off mode.
    pub const STOP: u8 = 173;
}

/// Sensor packet ids used by the driver.
pub mod packet {
    /// Bumps and wheel drops (1 byte).
    pub const BUMPS_WHEEL_DROPS: u8 = 7;
    /// Cliff left (1 byte).
    pub const CLIFF_LEFT: u8 = 9;
    /// Cliff front left (1 byte).
    pub const CLIFF_FRONT_LEFT: u8 = 10;
    /// Cliff front right (1 byte).
    pub const CLIFF_FRONT_RIGHT: u8 = 11;
    /// Cliff right (1 byte).
    pub const CLIFF_RIGHT: u8 = 12;
    /// Distance since last read \[mm, i16\].
    pub const DISTANCE: u8 = 19;
    /// Angle since last read \[deg, i16\].
    pub const ANGLE: u8 = 20;
    /// Charging state (1 byte).
    pub const CHARGING_STATE: u8 = 21;
    /// Battery voltage \[mV, u16\].
    pub const VOLTAGE: u8 = 22;
    /// Battery current \[mA, i16\].
    pub const CURRENT: u8 = 23;
    /// Battery temperature \[°C, i8\].
    pub const TEMPERATURE: u8 = 24;
    /// Battery charge \[mAh, u16\].
    pub const CHARGE: u8 = 25;
    /// Battery capacity \[mAh, u16\].
    pub const CAPACITY: u8 = 26;
    /// OI mode (1 byte: 0 Off, 1 Passive, 2 Safe, 3 Full).
    pub const OI_MODE: u8 = 35;
    /// Number of stream packets (1 byte).
    pub const STREAM_PACKETS: u8 = 38;
    /// Requested velocity \[mm/s, i16\].
    pub const REQUESTED_VELOCITY: u8 = 39;
    /// Requested radius \[mm, i16\].
    pub const REQUESTED_RADIUS: u8 = 40;
    /// Requested right velocity \[mm/s, i16\].
    pub const REQUESTED_RIGHT_VELOCITY: u8 = 41;
    /// Requested left velocity \[mm/s, i16\].
    pub const REQUESTED_LEFT_VELOCITY: u8 = 42;
    /// Left encoder counts (u16, wrapping).
    pub const LEFT_ENCODER: u8 = 43;
    /// Right encoder counts (u16, wrapping).
    pub const RIGHT_ENCODER: u8 = 44;
    /// Group: all sensor packets 7–58 (80 bytes).
    pub const GROUP_ALL: u8 = 100;
}

/// Data bytes of packet 7..=58 (index `id - 7`), from the OI specification.
const ATOMIC_SIZES: [u8; 52] = [
    1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, // 7-18
    2, 2, 1, 2, 2, 1, 2, 2, // 19-26
    2, 2, 2, 2, 2, 1, 2, 1, // 27-34 (32 unused: 1 byte, 33 unused: 2 bytes)
    1, 1, 1, 1, 2, 2, 2, 2, // 35-42
    2, 2, 1, 2, 2, 2, 2, 2, 2, 1, 1, // 43-53
    2, 2, 2, 2, 1, // 54-58
];

/// The member packets of a group packet, as an inclusive range of ids.
pub const fn group_members(id: u8) -> Option<(u8, u8)> {
    match id {
        0 => Some((7, 26)),
        1 => Some((7, 16)),
        2 => Some((17, 20)),
        3 => Some((21, 26)),
        4 => Some((27, 34)),
        5 => Some((35, 42)),
        6 => Some((7, 42)),
        100 => Some((7, 58)),
        101 => Some((43, 58)),
        106 => Some((46, 51)),
        107 => Some((54, 58)),
        _ => None,
    }
}

/// The number of data bytes of packet `id` (atomic or group), or `None` if the OI has no such packet.
pub const fn packet_size(id: u8) -> Option<usize> {
    if id >= 7 && id <= 58 {
        return Some(ATOMIC_SIZES[(id - 7) as usize] as usize);
    }
    match group_members(id) {
        Some((lo, hi)) => {
            let mut sum = 0usize;
            let mut i = lo;
            while i <= hi {
                sum += ATOMIC_SIZES[(i - 7) as usize] as usize;
                i += 1;
            }
            Some(sum)
        }
        None => None,
    }
}

/// The OI operating mode (packet 35).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum OiMode {
    /// Off: listens only for Start.
    Off,
    /// Passive: sensors readable, actuators not commandable.
    Passive,
    /// Safe: full control, the robot stops itself on cliff or wheel drop.
    Safe,
    /// Full: full control, no safety reactions.
    Full,
}

impl OiMode {
    /// From the value of packet 35.
    pub const fn from_u8(v: u8) -> Option<OiMode> {
        match v {
            0 => Some(OiMode::Off),
            1 => Some(OiMode::Passive),
            2 => Some(OiMode::Safe),
            3 => Some(OiMode::Full),
            _ => None,
        }
    }

    /// The value of packet 35.
    pub const fn as_u8(self) -> u8 {
        match self {
            OiMode::Off => 0,
            OiMode::Passive => 1,
            OiMode::Safe => 2,
            OiMode::Full => 3,
        }
    }

    /// Whether the wheels can be commanded.
    pub const fn drivable(self) -> bool {
        matches!(self, OiMode::Safe | OiMode::Full)
    }
}

impl std::fmt::Display for OiMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            OiMode::Off => "Off",
            OiMode::Passive => "Passive",
            OiMode::Safe => "Safe",
            OiMode::Full => "Full",
        })
    }
}

/// Why a command could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CommandEncodeError {
    /// The output buffer is too small.
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
    },
    /// No packets, or more than [`MAX_STREAM_PACKETS`], or a payload longer than 255 bytes.
    BadPacketCount {
        /// The count given.
        count: usize,
    },
    /// A packet id the OI does not define.
    UnknownPacket {
        /// The id.
        id: u8,
    },
}

impl std::fmt::Display for CommandEncodeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CommandEncodeError::BufferTooSmall { needed } => {
                write!(f, "output buffer too small ({needed} bytes needed)")
            }
            CommandEncodeError::BadPacketCount { count } => {
                write!(f, "bad packet count {count} (1 to {MAX_STREAM_PACKETS})")
            }
            CommandEncodeError::UnknownPacket { id } => write!(f, "unknown packet id {id}"),
        }
    }
}

impl std::error::Error for CommandEncodeError {}

fn put(buf: &mut [u8], bytes: &[u8]) -> Result<usize, CommandEncodeError> {
    let out = buf
        .get_mut(..bytes.len())
        .ok_or(CommandEncodeError::BufferTooSmall {
            needed: bytes.len(),
        })?;
    out.copy_from_slice(bytes);
    Ok(bytes.len())
}

/// Encodes an opcode without data (Start, Safe, Full, Stop...).
pub fn encode_opcode(buf: &mut [u8], opcode: u8) -> Result<usize, CommandEncodeError> {
    put(buf, &[opcode])
}

/// Encodes Drive (137). Velocity is clamped to ±500 mm/s; the radius to ±2000 mm unless it is
/// one of the special values (straight 0x8000/0x7FFF, ±1 turn in place).
pub fn encode_drive(
    buf: &mut [u8],
    velocity_mm_s: i16,
    radius_mm: i16,
) -> Result<usize, CommandEncodeError> {
    let v = velocity_mm_s.clamp(-MAX_SPEED_MM_S, MAX_SPEED_MM_S);
    let r = match radius_mm {
        RADIUS_STRAIGHT | RADIUS_STRAIGHT_ALT | RADIUS_TURN_CW | RADIUS_TURN_CCW => radius_mm,
        r => r.clamp(-MAX_RADIUS_MM, MAX_RADIUS_MM),
    };
    let [v0, v1] = v.to_be_bytes();
    let [r0, r1] = r.to_be_bytes();
    put(buf, &[opcode::DRIVE, v0, v1, r0, r1])
}

/// Encodes Drive Direct (145): right wheel first, each clamped to ±500 mm/s.
pub fn encode_drive_direct(
    buf: &mut [u8],
    right_mm_s: i16,
    left_mm_s: i16,
) -> Result<usize, CommandEncodeError> {
    let [r0, r1] = right_mm_s
        .clamp(-MAX_SPEED_MM_S, MAX_SPEED_MM_S)
        .to_be_bytes();
    let [l0, l1] = left_mm_s
        .clamp(-MAX_SPEED_MM_S, MAX_SPEED_MM_S)
        .to_be_bytes();
    put(buf, &[opcode::DRIVE_DIRECT, r0, r1, l0, l1])
}

fn encode_id_list(buf: &mut [u8], op: u8, ids: &[u8]) -> Result<usize, CommandEncodeError> {
    if ids.is_empty() || ids.len() > MAX_STREAM_PACKETS {
        return Err(CommandEncodeError::BadPacketCount { count: ids.len() });
    }
    if let Some(&id) = ids.iter().find(|&&id| packet_size(id).is_none()) {
        return Err(CommandEncodeError::UnknownPacket { id });
    }
    let needed = 2 + ids.len();
    if buf.len() < needed {
        return Err(CommandEncodeError::BufferTooSmall { needed });
    }
    buf[0] = op;
    buf[1] = ids.len() as u8;
    buf[2..needed].copy_from_slice(ids);
    Ok(needed)
}

/// Encodes Stream (148) of the given packet ids.
pub fn encode_stream(buf: &mut [u8], ids: &[u8]) -> Result<usize, CommandEncodeError> {
    encode_id_list(buf, opcode::STREAM, ids)
}

/// Encodes Query List (149) of the given packet ids.
pub fn encode_query_list(buf: &mut [u8], ids: &[u8]) -> Result<usize, CommandEncodeError> {
    encode_id_list(buf, opcode::QUERY_LIST, ids)
}

/// Encodes Pause/Resume Stream (150).
pub fn encode_pause_resume(buf: &mut [u8], resume: bool) -> Result<usize, CommandEncodeError> {
    put(buf, &[opcode::PAUSE_RESUME_STREAM, u8::from(resume)])
}

/// Encodes Sensors (142) for one packet.
pub fn encode_sensors(buf: &mut [u8], id: u8) -> Result<usize, CommandEncodeError> {
    if packet_size(id).is_none() {
        return Err(CommandEncodeError::UnknownPacket { id });
    }
    put(buf, &[opcode::SENSORS, id])
}

/// The sum of `bytes` modulo 256 (zero for a valid frame).
pub fn frame_sum(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0u8, |a, &b| a.wrapping_add(b))
}

/// The checksum byte that makes `bytes` plus itself sum to zero modulo 256.
pub fn checksum_for(bytes: &[u8]) -> u8 {
    0u8.wrapping_sub(frame_sum(bytes))
}

/// Encodes a stream frame around `payload` (`\[id data…\]…`): `[19][n][payload]\[checksum\]`.
/// The payload's packet structure is checked.
pub fn encode_stream_frame(buf: &mut [u8], payload: &[u8]) -> Result<usize, FrameEncodeError> {
    if payload.len() > 255 {
        return Err(FrameEncodeError::PayloadTooLong { len: payload.len() });
    }
    check_structure(payload, 2).map_err(FrameEncodeError::Structure)?;
    let needed = payload.len() + 3;
    if buf.len() < needed {
        return Err(FrameEncodeError::BufferTooSmall { needed });
    }
    buf[0] = SYNC;
    buf[1] = payload.len() as u8;
    buf[2..2 + payload.len()].copy_from_slice(payload);
    buf[needed - 1] = checksum_for(&buf[..needed - 1]);
    Ok(needed)
}

/// Why a stream frame could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FrameEncodeError {
    /// The output buffer is too small.
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
    },
    /// More than 255 payload bytes.
    PayloadTooLong {
        /// The payload length.
        len: usize,
    },
    /// The payload's packet structure is wrong.
    Structure(FrameDecodeError),
}

impl std::fmt::Display for FrameEncodeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FrameEncodeError::BufferTooSmall { needed } => {
                write!(f, "output buffer too small ({needed} bytes needed)")
            }
            FrameEncodeError::PayloadTooLong { len } => {
                write!(f, "payload of {len} bytes exceeds 255")
            }
            FrameEncodeError::Structure(e) => write!(f, "bad payload: {e}"),
        }
    }
}

impl std::error::Error for FrameEncodeError {}

/// Checks that `payload` is a sequence of `\[id data…\]` with known ids and sizes that exactly fill
/// it. `base` is the offset of the payload within its frame, for the error.
pub fn check_structure(payload: &[u8], base: usize) -> Result<(), FrameDecodeError> {
    let mut i = 0;
    if payload.is_empty() {
        return Err(FrameDecodeError::TooShort { needed: 5, got: 3 });
    }
    while i < payload.len() {
        let id = payload[i];
        let size = packet_size(id).ok_or(FrameDecodeError::UnknownPacket {
            id,
            offset: base + i,
        })?;
        if i + 1 + size > payload.len() {
            return Err(FrameDecodeError::PacketOverrun {
                id,
                offset: base + i,
            });
        }
        i += 1 + size;
    }
    Ok(())
}

/// A validated stream frame borrowed from a byte slice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StreamFrame<'a> {
    frame: &'a [u8],
}

impl<'a> StreamFrame<'a> {
    /// Decodes exactly one frame: header 19, length, payload with a valid packet structure,
    /// checksum making the sum zero.
    pub fn decode(frame: &'a [u8]) -> Result<StreamFrame<'a>, FrameDecodeError> {
        if frame.len() < 5 {
            return Err(FrameDecodeError::TooShort {
                needed: 5,
                got: frame.len(),
            });
        }
        if frame[0] != SYNC {
            return Err(FrameDecodeError::NotSync { found: frame[0] });
        }
        let expected = usize::from(frame[1]) + 3;
        if frame.len() < expected {
            return Err(FrameDecodeError::TooShort {
                needed: expected,
                got: frame.len(),
            });
        }
        if frame.len() > expected {
            return Err(FrameDecodeError::TrailingBytes {
                expected,
                got: frame.len(),
            });
        }
        let sum = frame_sum(frame);
        if sum != 0 {
            return Err(FrameDecodeError::BadChecksum { sum });
        }
        check_structure(&frame[2..expected - 1], 2)?;
        Ok(StreamFrame { frame })
    }

    /// Wraps bytes already validated by the stream parser.
    pub(crate) fn from_validated(frame: &'a [u8]) -> Self {
        StreamFrame { frame }
    }

    /// The whole frame, header to checksum.
    pub fn bytes(&self) -> &'a [u8] {
        self.frame
    }

    /// The payload: `\[id data…\]…`.
    pub fn payload(&self) -> &'a [u8] {
        &self.frame[2..self.frame.len() - 1]
    }

    /// The atomic packets of the frame, with group packets expanded into their members.
    pub fn packets(&self) -> Packets<'a> {
        Packets::new(self.payload())
    }
}

/// One atomic sensor packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Packet<'a> {
    /// Packet id (7..=58).
    pub id: u8,
    /// Its data bytes.
    pub data: &'a [u8],
}

/// Iterator over the atomic packets of a payload whose structure has been checked.
#[derive(Clone, Debug)]
pub struct Packets<'a> {
    payload: &'a [u8],
    pos: usize,
    group: Option<(u8, u8)>,
}

impl<'a> Packets<'a> {
    /// Iterates over `payload` (`\[id data…\]…`, structure already checked).
    pub fn new(payload: &'a [u8]) -> Self {
        Packets {
            payload,
            pos: 0,
            group: None,
        }
    }
}

impl<'a> Iterator for Packets<'a> {
    type Item = Packet<'a>;

    fn next(&mut self) -> Option<Packet<'a>> {
        if let Some((next, last)) = self.group {
            let size = packet_size(next)?;
            let data = self.payload.get(self.pos..self.pos + size)?;
            self.pos += size;
            self.group = if next < last {
                Some((next + 1, last))
            } else {
                None
            };
            return Some(Packet { id: next, data });
        }
        let id = *self.payload.get(self.pos)?;
        if let Some((lo, hi)) = group_members(id) {
            self.pos += 1;
            self.group = Some((lo, hi));
            return self.next();
        }
        let size = packet_size(id)?;
        let data = self.payload.get(self.pos + 1..self.pos + 1 + size)?;
        self.pos += 1 + size;
        Some(Packet { id, data })
    }
}

/// A decoded sensor value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sensor {
    /// Packet 7.
    BumpsWheelDrops {
        /// Bit 0.
        bump_right: bool,
        /// Bit 1.
        bump_left: bool,
        /// Bit 2.
        drop_right: bool,
        /// Bit 3.
        drop_left: bool,
    },
    /// Packets 9–12: which cliff sensor (the packet id) and whether it fires.
    Cliff {
        /// 9 left, 10 front left, 11 front right, 12 right.
        id: u8,
        /// Fires.
        on: bool,
    },
    /// Packet 22 \[mV\].
    Voltage(u16),
    /// Packet 23 \[mA\], negative discharging.
    Current(i16),
    /// Packet 24 \[°C\].
    Temperature(i8),
    /// Packet 25 \[mAh\].
    Charge(u16),
    /// Packet 26 \[mAh\].
    Capacity(u16),
    /// Packet 35.
    Mode(u8),
    /// Packet 43.
    LeftEncoder(u16),
    /// Packet 44.
    RightEncoder(u16),
    /// Any other packet (not interpreted).
    Other(u8),
}

fn be_u16(d: &[u8]) -> u16 {
    match d {
        [a, b, ..] => u16::from_be_bytes([*a, *b]),
        _ => 0,
    }
}

/// Interprets one atomic packet.
pub fn decode_sensor(p: Packet<'_>) -> Sensor {
    let b0 = p.data.first().copied().unwrap_or(0);
    match p.id {
        packet::BUMPS_WHEEL_DROPS => Sensor::BumpsWheelDrops {
            bump_right: b0 & 0x01 != 0,
            bump_left: b0 & 0x02 != 0,
            drop_right: b0 & 0x04 != 0,
            drop_left: b0 & 0x08 != 0,
        },
        9..=12 => Sensor::Cliff {
            id: p.id,
            on: b0 != 0,
        },
        packet::VOLTAGE => Sensor::Voltage(be_u16(p.data)),
        packet::CURRENT => Sensor::Current(be_u16(p.data) as i16),
        packet::TEMPERATURE => Sensor::Temperature(b0 as i8),
        packet::CHARGE => Sensor::Charge(be_u16(p.data)),
        packet::CAPACITY => Sensor::Capacity(be_u16(p.data)),
        packet::OI_MODE => Sensor::Mode(b0),
        packet::LEFT_ENCODER => Sensor::LeftEncoder(be_u16(p.data)),
        packet::RIGHT_ENCODER => Sensor::RightEncoder(be_u16(p.data)),
        other => Sensor::Other(other),
    }
}

/// Wheel speeds `(right, left)` \[mm/s\] that a Drive (137) command produces on a base of
/// `wheel_base_mm`, following the OI's radius convention (positive radius turns left).
pub fn drive_wheel_speeds(velocity_mm_s: i16, radius_mm: i16, wheel_base_mm: f64) -> (f64, f64) {
    let v = f64::from(velocity_mm_s.clamp(-MAX_SPEED_MM_S, MAX_SPEED_MM_S));
    match radius_mm {
        RADIUS_STRAIGHT | RADIUS_STRAIGHT_ALT => (v, v),
        RADIUS_TURN_CW => (-v, v),
        RADIUS_TURN_CCW => (v, -v),
        r => {
            let r = f64::from(r.clamp(-MAX_RADIUS_MM, MAX_RADIUS_MM));
            if r == 0.0 {
                return (v, v);
            }
            let half = 0.5 * wheel_base_mm;
            (v * (r + half) / r, v * (r - half) / r)
        }
    }
}

/// How many bytes the command starting with `opcode` occupies, given the bytes that follow it so
/// far (`rest`). `Ok(None)` means more bytes are needed to know; `Err(())` means `opcode` is not
/// an OI opcode.
#[allow(clippy::result_unit_err)]
pub fn command_len(opcode: u8, rest: &[u8]) -> Result<Option<usize>, ()> {
    use opcode::*;
    let fixed = |n: usize| Ok(Some(1 + n));
    match opcode {
        RESET | START | CONTROL | SAFE | FULL | POWER | SPOT | CLEAN | MAX | SEEK_DOCK | STOP => {
            fixed(0)
        }
        BAUD | MOTORS | PLAY | SENSORS | PAUSE_RESUME_STREAM | BUTTONS => fixed(1),
        SCHEDULING_LEDS => fixed(2),
        LEDS | PWM_MOTORS | SET_DAY_TIME => fixed(3),
        DRIVE | DRIVE_DIRECT | DRIVE_PWM | DIGIT_LEDS_RAW | DIGIT_LEDS_ASCII => fixed(4),
        SCHEDULE => fixed(15),
        SONG => Ok(rest.get(1).map(|&n| 3 + 2 * usize::from(n))),
        STREAM | QUERY_LIST => Ok(rest.first().map(|&n| 2 + usize::from(n))),
        _ => Err(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_vector_drive() {
        // OI spec: Drive at -200 mm/s with a 500 mm radius.
        let mut buf = [0u8; 8];
        let n = encode_drive(&mut buf, -200, 500).unwrap();
        assert_eq!(&buf[..n], &[0x89, 0xFF, 0x38, 0x01, 0xF4]);
        // Special radii pass through, others are clamped; velocity clamped to ±500.
        let n = encode_drive(&mut buf, 900, RADIUS_STRAIGHT).unwrap();
        assert_eq!(&buf[..n], &[137, 0x01, 0xF4, 0x80, 0x00]);
        let n = encode_drive(&mut buf, 100, 3000).unwrap();
        assert_eq!(&buf[..n], &[137, 0x00, 0x64, 0x07, 0xD0]);
        assert_eq!(
            encode_drive(&mut buf[..4], 0, 0),
            Err(CommandEncodeError::BufferTooSmall { needed: 5 })
        );
    }

    #[test]
    fn spec_vector_stream_frame() {
        // OI spec: a stream of packets 29 (2 bytes) and 13 (1 byte).
        let frame = [0x13, 0x05, 0x1D, 0x02, 0x19, 0x0D, 0x00, 0xA3];
        assert_eq!(frame_sum(&frame), 0);
        let f = StreamFrame::decode(&frame).unwrap();
        let p: Vec<Packet<'_>> = f.packets().collect();
        assert_eq!(
            p,
            vec![
                Packet {
                    id: 29,
                    data: &[0x02, 0x19]
                },
                Packet { id: 13, data: &[0] }
            ]
        );
        let mut buf = [0u8; 16];
        let n = encode_stream_frame(&mut buf, &frame[2..7]).unwrap();
        assert_eq!(&buf[..n], &frame);
    }

    #[test]
    fn drive_direct_is_right_wheel_first_big_endian() {
        let mut buf = [0u8; 5];
        encode_drive_direct(&mut buf, 200, -100).unwrap();
        assert_eq!(buf, [145, 0x00, 0xC8, 0xFF, 0x9C]);
        encode_drive_direct(&mut buf, 600, -600).unwrap();
        assert_eq!(buf, [145, 0x01, 0xF4, 0xFE, 0x0C], "clamped to ±500");
    }

    #[test]
    fn stream_and_query_commands() {
        let mut buf = [0u8; 40];
        let n = encode_stream(&mut buf, &[7, 43, 44]).unwrap();
        assert_eq!(&buf[..n], &[148, 3, 7, 43, 44]);
        let n = encode_query_list(&mut buf, &[35, 22]).unwrap();
        assert_eq!(&buf[..n], &[149, 2, 35, 22]);
        assert_eq!(
            encode_stream(&mut buf, &[7, 99]),
            Err(CommandEncodeError::UnknownPacket { id: 99 })
        );
        assert_eq!(
            encode_stream(&mut buf, &[]),
            Err(CommandEncodeError::BadPacketCount { count: 0 })
        );
        let n = encode_pause_resume(&mut buf, false).unwrap();
        assert_eq!(&buf[..n], &[150, 0]);
        let n = encode_sensors(&mut buf, 100).unwrap();
        assert_eq!(&buf[..n], &[142, 100]);
        assert_eq!(encode_opcode(&mut buf, opcode::STOP), Ok(1));
        assert_eq!(buf[0], 173);
    }

    #[test]
    fn packet_sizes_match_the_spec_groups() {
        assert_eq!(packet_size(0), Some(26));
        assert_eq!(packet_size(1), Some(10));
        assert_eq!(packet_size(2), Some(6));
        assert_eq!(packet_size(3), Some(10));
        assert_eq!(packet_size(4), Some(14));
        assert_eq!(packet_size(5), Some(12));
        assert_eq!(packet_size(6), Some(52));
        assert_eq!(packet_size(100), Some(80));
        assert_eq!(packet_size(101), Some(28));
        assert_eq!(packet_size(106), Some(12));
        assert_eq!(packet_size(107), Some(9));
        assert_eq!(packet_size(43), Some(2));
        assert_eq!(packet_size(35), Some(1));
        assert_eq!(packet_size(59), None);
        assert_eq!(packet_size(8), Some(1));
    }

    #[test]
    fn decode_rejects_each_defect() {
        let good = [0x13, 0x05, 0x1D, 0x02, 0x19, 0x0D, 0x00, 0xA3];
        let mut bad = good;
        bad[7] = 0xA4;
        assert_eq!(
            StreamFrame::decode(&bad),
            Err(FrameDecodeError::BadChecksum { sum: 1 })
        );
        assert_eq!(
            StreamFrame::decode(&good[..6]),
            Err(FrameDecodeError::TooShort { needed: 8, got: 6 })
        );
        let mut long = good.to_vec();
        long.push(0);
        assert!(matches!(
            StreamFrame::decode(&long),
            Err(FrameDecodeError::TrailingBytes { .. })
        ));
        assert_eq!(
            StreamFrame::decode(&[0x14, 1, 2, 3, 4]),
            Err(FrameDecodeError::NotSync { found: 0x14 })
        );
        // Unknown packet 99 with a correct checksum.
        let mut f = [0x13, 0x02, 99, 0x00, 0];
        f[4] = checksum_for(&f[..4]);
        assert_eq!(
            StreamFrame::decode(&f),
            Err(FrameDecodeError::UnknownPacket { id: 99, offset: 2 })
        );
        // Packet 22 needs 2 bytes, only 1 present.
        let mut f = [0x13, 0x02, 22, 0x00, 0];
        f[4] = checksum_for(&f[..4]);
        assert_eq!(
            StreamFrame::decode(&f),
            Err(FrameDecodeError::PacketOverrun { id: 22, offset: 2 })
        );
    }

    #[test]
    fn sensors_decode_and_groups_expand() {
        let payload = [
            7u8, 0b1010, 22, 0x3A, 0x98, 23, 0xFE, 0x0C, 35, 2, 43, 0xFF, 0xFE,
        ];
        let mut buf = [0u8; 32];
        let n = encode_stream_frame(&mut buf, &payload).unwrap();
        let f = StreamFrame::decode(&buf[..n]).unwrap();
        let s: Vec<Sensor> = f.packets().map(decode_sensor).collect();
        assert_eq!(
            s,
            vec![
                Sensor::BumpsWheelDrops {
                    bump_right: false,
                    bump_left: true,
                    drop_right: false,
                    drop_left: true
                },
                Sensor::Voltage(15000),
                Sensor::Current(-500),
                Sensor::Mode(2),
                Sensor::LeftEncoder(0xFFFE),
            ]
        );
        // Group 101 = packets 43..=58 (28 bytes).
        let mut payload = vec![101u8];
        payload.extend((0..28).map(|i| i as u8));
        let n = encode_stream_frame(&mut buf, &payload).unwrap();
        let f = StreamFrame::decode(&buf[..n]).unwrap();
        let ids: Vec<u8> = f.packets().map(|p| p.id).collect();
        assert_eq!(ids, (43..=58).collect::<Vec<u8>>());
        let total: usize = f.packets().map(|p| p.data.len()).sum();
        assert_eq!(total, 28);
        assert_eq!(f.packets().next().unwrap().data, &[0, 1]);
    }

    #[test]
    fn drive_radius_convention() {
        let (r, l) = drive_wheel_speeds(200, RADIUS_STRAIGHT, 235.0);
        assert_eq!((r, l), (200.0, 200.0));
        let (r, l) = drive_wheel_speeds(100, RADIUS_TURN_CCW, 235.0);
        assert_eq!((r, l), (100.0, -100.0));
        let (r, l) = drive_wheel_speeds(-200, 500, 235.0);
        assert!((r - (-200.0 * 617.5 / 500.0)).abs() < 1e-9 && l > r);
    }

    #[test]
    fn command_lengths() {
        assert_eq!(command_len(opcode::START, &[]), Ok(Some(1)));
        assert_eq!(command_len(opcode::DRIVE_DIRECT, &[]), Ok(Some(5)));
        assert_eq!(command_len(opcode::STREAM, &[]), Ok(None));
        assert_eq!(command_len(opcode::STREAM, &[3]), Ok(Some(5)));
        assert_eq!(command_len(opcode::SONG, &[0]), Ok(None));
        assert_eq!(command_len(opcode::SONG, &[0, 2]), Ok(Some(7)));
        assert_eq!(command_len(0x42, &[]), Err(()));
        assert_eq!(OiMode::from_u8(2), Some(OiMode::Safe));
        assert_eq!(OiMode::from_u8(4), None);
        assert!(OiMode::Full.drivable() && !OiMode::Passive.drivable());
    }
}
