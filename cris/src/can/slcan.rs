//! The slcan (Lawicel CANUSB / CAN232) ASCII protocol: pure encoding and decoding of one line.
//!
//! Every message is ASCII terminated by a carriage return (`\r`), except the error answer,
//! which is a single BEL (`0x07`). Frames:
//!
//! | line                     | meaning                                                    |
//! |--------------------------|------------------------------------------------------------|
//! | `tiiildd…\r`             | standard data frame: 3 hex digits of id, DLC digit, data   |
//! | `Tiiiiiiiildd…\r`        | extended data frame: 8 hex digits of id                    |
//! | `riiil\r`, `Riiiiiiiil\r` | remote request (standard, extended)                       |
//!
//! A frame line may end with 4 hex digits of timestamp (milliseconds, when the adapter's
//! timestamps are on, `Z1`). Commands of the host: `Sn` bitrate (`S0` 10k … `S8` 1M),
//! `sxxyy` bit timing registers, `O` open, `L` open listen-only, `C` close, `V` / `N` / `F`
//! version, serial number and status queries, `Z0`/`Z1` timestamps. Answers of the adapter:
//! `\r` OK, BEL error, `z\r`/`Z\r` frame queued, `Vhhss\r`, `Nxxxx\r`, `Fxx\r`.
//!
//! The decoder accepts both directions (a host's commands and an adapter's answers), so that
//! two hosts can share a null-modem cable (a pty pair) in tests. CAN FD lines (`d`, `D`, `b`,
//! `B`) are recognised and refused: this is a classic CAN stack.

use std::fmt;

use crate::can::frame::{CanFrame, CanId, MAX_EXTENDED_ID, MAX_STANDARD_ID};

/// The line terminator.
pub const CR: u8 = b'\r';
/// The adapter's error answer (BEL), a message without terminator.
pub const BELL: u8 = 0x07;
/// The longest slcan message including its terminator: `T` + 8 + 1 + 16 data + 4 timestamp + CR.
pub const MAX_LINE: usize = 31;

/// The standard bitrates of the `Sn` command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Bitrate {
    /// `S0`: 10 kbit/s.
    K10,
    /// `S1`: 20 kbit/s.
    K20,
    /// `S2`: 50 kbit/s.
    K50,
    /// `S3`: 100 kbit/s.
    K100,
    /// `S4`: 125 kbit/s.
    K125,
    /// `S5`: 250 kbit/s.
    K250,
    /// `S6`: 500 kbit/s.
    K500,
    /// `S7`: 800 kbit/s in the Lawicel documentation (python-can calls it 750 kbit/s).
    K800,
    /// `S8`: 1 Mbit/s.
    M1,
    /// `S9`: 83.3 kbit/s (an extension of some adapters).
    K83,
}

impl Bitrate {
    /// All codes, `S0` to `S9`.
    pub const ALL: [Bitrate; 10] = [
        Bitrate::K10,
        Bitrate::K20,
        Bitrate::K50,
        Bitrate::K100,
        Bitrate::K125,
        Bitrate::K250,
        Bitrate::K500,
        Bitrate::K800,
        Bitrate::M1,
        Bitrate::K83,
    ];

    /// The digit of the `Sn` command.
    pub fn code(self) -> u8 {
        Bitrate::ALL.iter().position(|b| *b == self).unwrap_or(8) as u8
    }

    /// The bitrate of a digit `0`..`9`.
    pub fn from_code(digit: u8) -> Option<Bitrate> {
        Bitrate::ALL.get(usize::from(digit)).copied()
    }

    /// Bits per second.
    pub fn bps(self) -> u32 {
        match self {
            Bitrate::K10 => 10_000,
            Bitrate::K20 => 20_000,
            Bitrate::K50 => 50_000,
            Bitrate::K100 => 100_000,
            Bitrate::K125 => 125_000,
            Bitrate::K250 => 250_000,
            Bitrate::K500 => 500_000,
            Bitrate::K800 => 800_000,
            Bitrate::M1 => 1_000_000,
            Bitrate::K83 => 83_300,
        }
    }

    /// The code for `bps` bits per second (750 000 is accepted as `S7`, as python-can does).
    pub fn from_bps(bps: u32) -> Option<Bitrate> {
        if bps == 750_000 {
            return Some(Bitrate::K800);
        }
        Bitrate::ALL.iter().copied().find(|b| b.bps() == bps)
    }
}

/// One slcan message, either direction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SlcanMessage {
    /// A CAN frame (`t`, `T`, `r`, `R`), with the adapter's timestamp in ms if it sent one.
    Frame {
        /// The frame.
        frame: CanFrame,
        /// The timestamp (0..=0xEA5F ms), when timestamps are on.
        timestamp: Option<u16>,
    },
    /// `\r`: the adapter accepted the last command (an empty line).
    Ok,
    /// BEL: the adapter refused the last command.
    Error,
    /// `z\r` (standard) / `Z\r` (extended): the adapter queued a frame for transmission.
    TxAck {
        /// For an extended frame.
        extended: bool,
    },
    /// `Sn\r`: set a standard bitrate.
    SetBitrate(Bitrate),
    /// `sxxyy\r`: set the SJA1000 bit timing registers BTR0, BTR1.
    SetBitTiming {
        /// BTR0.
        btr0: u8,
        /// BTR1.
        btr1: u8,
    },
    /// `O\r`: open the channel.
    Open,
    /// `L\r`: open the channel listen-only.
    ListenOnly,
    /// `C\r`: close the channel.
    Close,
    /// `Z0\r` / `Z1\r`: timestamps off / on.
    SetTimestamps(bool),
    /// `V\r`: ask for the version.
    VersionQuery,
    /// `Vhhss\r`: hardware and software version (two digits each).
    Version {
        /// Hardware version.
        hardware: u8,
        /// Software version.
        software: u8,
    },
    /// `N\r`: ask for the serial number.
    SerialQuery,
    /// `Nxxxx\r`: the serial number (four characters).
    Serial([u8; 4]),
    /// `F\r`: ask for the status flags.
    StatusQuery,
    /// `Fxx\r`: the status flags (bit 0 RX FIFO full, 1 TX FIFO full, 2 error warning, 3 data
    /// overrun, 5 error passive, 6 arbitration lost, 7 bus error).
    Status(u8),
}

/// Why a line is not a valid slcan message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SlcanDecodeError {
    /// The first character is not an slcan message.
    UnknownCommand {
        /// The byte.
        byte: u8,
    },
    /// A character that should be a hexadecimal digit is not.
    BadHex {
        /// Its offset in the line.
        offset: usize,
    },
    /// The DLC digit is not `0`..`8`.
    BadDlc {
        /// The character found.
        byte: u8,
    },
    /// The line is shorter or longer than its kind needs.
    BadLength {
        /// The kind of message (its first character).
        kind: u8,
        /// The length found (without the terminator).
        len: usize,
    },
    /// The identifier of a `t`/`r` line exceeds 0x7FF, or of a `T`/`R` line 0x1FFFFFFF.
    IdOutOfRange {
        /// The identifier.
        id: u32,
    },
    /// A CAN FD line (`d`, `D`, `b`, `B`): not supported by this classic CAN stack.
    FdUnsupported,
}

impl fmt::Display for SlcanDecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SlcanDecodeError::UnknownCommand { byte } => {
                write!(f, "unknown slcan message `{}`", Printable(*byte))
            }
            SlcanDecodeError::BadHex { offset } => {
                write!(f, "not a hexadecimal digit at offset {offset}")
            }
            SlcanDecodeError::BadDlc { byte } => {
                write!(f, "data length `{}` is not 0 to 8", Printable(*byte))
            }
            SlcanDecodeError::BadLength { kind, len } => write!(
                f,
                "`{}` message of {len} characters has the wrong length",
                Printable(*kind)
            ),
            SlcanDecodeError::IdOutOfRange { id } => {
                write!(f, "identifier 0x{id:X} out of range")
            }
            SlcanDecodeError::FdUnsupported => f.write_str("CAN FD frame (classic CAN only)"),
        }
    }
}

impl std::error::Error for SlcanDecodeError {}

struct Printable(u8);

impl fmt::Display for Printable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_ascii_graphic() {
            write!(f, "{}", self.0 as char)
        } else {
            write!(f, "\\x{:02X}", self.0)
        }
    }
}

/// The output buffer is too small for the message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SlcanEncodeError {
    /// Bytes needed.
    pub needed: usize,
}

impl fmt::Display for SlcanEncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "output buffer too small: {} bytes needed", self.needed)
    }
}

impl std::error::Error for SlcanEncodeError {}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

fn hex_val(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'A'..=b'F' => Some(c - b'A' + 10),
        b'a'..=b'f' => Some(c - b'a' + 10),
        _ => None,
    }
}

/// Parses `digits` as a hexadecimal number; `start` is their offset in the line (for errors).
fn hex_num(digits: &[u8], start: usize) -> Result<u32, SlcanDecodeError> {
    let mut v = 0u32;
    for (i, &c) in digits.iter().enumerate() {
        let d = hex_val(c).ok_or(SlcanDecodeError::BadHex { offset: start + i })?;
        v = (v << 4) | u32::from(d);
    }
    Ok(v)
}

/// A small cursor writing into a caller's buffer.
struct Out<'a> {
    buf: &'a mut [u8],
    len: usize,
    needed: usize,
}

impl Out<'_> {
    fn byte(&mut self, b: u8) {
        if self.len < self.buf.len() {
            self.buf[self.len] = b;
            self.len += 1;
        }
        self.needed += 1;
    }

    fn hex(&mut self, v: u32, digits: u32) {
        for i in (0..digits).rev() {
            self.byte(HEX[((v >> (4 * i)) & 0xF) as usize]);
        }
    }

    fn finish(self) -> Result<usize, SlcanEncodeError> {
        if self.needed > self.buf.len() {
            Err(SlcanEncodeError {
                needed: self.needed,
            })
        } else {
            Ok(self.len)
        }
    }
}

/// Encodes `msg` into `out` with its terminator; returns the number of bytes written.
///
/// `t1234DEADBEEF` style: `encode(&SlcanMessage::Frame { frame, timestamp: None }, &mut buf)`
/// gives `t1234DEADBEEF\r` for id 0x123 with data DE AD BE EF.
pub fn encode(msg: &SlcanMessage, out: &mut [u8]) -> Result<usize, SlcanEncodeError> {
    let mut o = Out {
        buf: out,
        len: 0,
        needed: 0,
    };
    match *msg {
        SlcanMessage::Frame { frame, timestamp } => {
            let (kind, digits) = match (frame.id(), frame.is_remote()) {
                (CanId::Standard(_), false) => (b't', 3),
                (CanId::Extended(_), false) => (b'T', 8),
                (CanId::Standard(_), true) => (b'r', 3),
                (CanId::Extended(_), true) => (b'R', 8),
            };
            o.byte(kind);
            o.hex(frame.raw_id(), digits);
            o.byte(b'0' + frame.dlc());
            for &b in frame.data() {
                o.hex(u32::from(b), 2);
            }
            if let Some(ts) = timestamp {
                o.hex(u32::from(ts), 4);
            }
            o.byte(CR);
        }
        SlcanMessage::Ok => o.byte(CR),
        SlcanMessage::Error => o.byte(BELL),
        SlcanMessage::TxAck { extended } => {
            o.byte(if extended { b'Z' } else { b'z' });
            o.byte(CR);
        }
        SlcanMessage::SetBitrate(b) => {
            o.byte(b'S');
            o.byte(b'0' + b.code());
            o.byte(CR);
        }
        SlcanMessage::SetBitTiming { btr0, btr1 } => {
            o.byte(b's');
            o.hex(u32::from(btr0), 2);
            o.hex(u32::from(btr1), 2);
            o.byte(CR);
        }
        SlcanMessage::Open => {
            o.byte(b'O');
            o.byte(CR);
        }
        SlcanMessage::ListenOnly => {
            o.byte(b'L');
            o.byte(CR);
        }
        SlcanMessage::Close => {
            o.byte(b'C');
            o.byte(CR);
        }
        SlcanMessage::SetTimestamps(on) => {
            o.byte(b'Z');
            o.byte(if on { b'1' } else { b'0' });
            o.byte(CR);
        }
        SlcanMessage::VersionQuery => {
            o.byte(b'V');
            o.byte(CR);
        }
        SlcanMessage::Version { hardware, software } => {
            o.byte(b'V');
            for v in [hardware, software] {
                o.byte(b'0' + (v / 10) % 10);
                o.byte(b'0' + v % 10);
            }
            o.byte(CR);
        }
        SlcanMessage::SerialQuery => {
            o.byte(b'N');
            o.byte(CR);
        }
        SlcanMessage::Serial(s) => {
            o.byte(b'N');
            for b in s {
                o.byte(b);
            }
            o.byte(CR);
        }
        SlcanMessage::StatusQuery => {
            o.byte(b'F');
            o.byte(CR);
        }
        SlcanMessage::Status(flags) => {
            o.byte(b'F');
            o.hex(u32::from(flags), 2);
            o.byte(CR);
        }
    }
    o.finish()
}

/// Encodes a data or remote frame (no timestamp) into `out`; returns the bytes written.
pub fn encode_frame(frame: &CanFrame, out: &mut [u8]) -> Result<usize, SlcanEncodeError> {
    encode(
        &SlcanMessage::Frame {
            frame: *frame,
            timestamp: None,
        },
        out,
    )
}

/// Decodes one line, given without its terminating `\r` (an empty line is [`SlcanMessage::Ok`];
/// a lone BEL is [`SlcanMessage::Error`]).
pub fn decode(line: &[u8]) -> Result<SlcanMessage, SlcanDecodeError> {
    let Some((&kind, rest)) = line.split_first() else {
        return Ok(SlcanMessage::Ok);
    };
    let len = line.len();
    let bad_len = SlcanDecodeError::BadLength { kind, len };
    match kind {
        b't' | b'T' | b'r' | b'R' => decode_frame(line),
        b'd' | b'D' | b'b' | b'B' => Err(SlcanDecodeError::FdUnsupported),
        BELL if rest.is_empty() => Ok(SlcanMessage::Error),
        b'z' if rest.is_empty() => Ok(SlcanMessage::TxAck { extended: false }),
        b'Z' => match rest {
            [] => Ok(SlcanMessage::TxAck { extended: true }),
            [b'0'] => Ok(SlcanMessage::SetTimestamps(false)),
            [b'1'] => Ok(SlcanMessage::SetTimestamps(true)),
            _ => Err(bad_len),
        },
        b'S' => match rest {
            [d @ b'0'..=b'9'] => Bitrate::from_code(d - b'0')
                .map(SlcanMessage::SetBitrate)
                .ok_or(bad_len),
            _ => Err(bad_len),
        },
        b's' => {
            if rest.len() != 4 {
                return Err(bad_len);
            }
            let v = hex_num(rest, 1)?;
            Ok(SlcanMessage::SetBitTiming {
                btr0: (v >> 8) as u8,
                btr1: v as u8,
            })
        }
        b'O' | b'L' | b'C' if rest.is_empty() => Ok(match kind {
            b'O' => SlcanMessage::Open,
            b'L' => SlcanMessage::ListenOnly,
            _ => SlcanMessage::Close,
        }),
        b'V' => match rest {
            [] => Ok(SlcanMessage::VersionQuery),
            [a, b, c, d] => {
                let dig = |x: u8, off: usize| {
                    if x.is_ascii_digit() {
                        Ok(x - b'0')
                    } else {
                        Err(SlcanDecodeError::BadHex { offset: off })
                    }
                };
                Ok(SlcanMessage::Version {
                    hardware: dig(*a, 1)? * 10 + dig(*b, 2)?,
                    software: dig(*c, 3)? * 10 + dig(*d, 4)?,
                })
            }
            _ => Err(bad_len),
        },
        b'N' => match rest {
            [] => Ok(SlcanMessage::SerialQuery),
            [a, b, c, d] if [a, b, c, d].iter().all(|x| x.is_ascii_graphic()) => {
                Ok(SlcanMessage::Serial([*a, *b, *c, *d]))
            }
            _ => Err(bad_len),
        },
        b'F' => match rest {
            [] => Ok(SlcanMessage::StatusQuery),
            [_, _] => Ok(SlcanMessage::Status(hex_num(rest, 1)? as u8)),
            _ => Err(bad_len),
        },
        b'O' | b'L' | b'C' | b'z' | BELL => Err(bad_len),
        other => Err(SlcanDecodeError::UnknownCommand { byte: other }),
    }
}

fn decode_frame(line: &[u8]) -> Result<SlcanMessage, SlcanDecodeError> {
    let kind = line[0];
    let extended = kind == b'T' || kind == b'R';
    let remote = kind == b'r' || kind == b'R';
    let digits = if extended { 8 } else { 3 };
    let bad_len = SlcanDecodeError::BadLength {
        kind,
        len: line.len(),
    };
    if line.len() < 2 + digits {
        return Err(bad_len);
    }
    let id = hex_num(&line[1..1 + digits], 1)?;
    let dlc_byte = line[1 + digits];
    let dlc = match dlc_byte {
        b'0'..=b'8' => dlc_byte - b'0',
        _ => return Err(SlcanDecodeError::BadDlc { byte: dlc_byte }),
    };
    let body = 2 + digits;
    let data_len = if remote { 0 } else { 2 * usize::from(dlc) };
    let rest = line.len() - body;
    let timestamp = if rest == data_len {
        None
    } else if rest == data_len + 4 {
        Some(hex_num(&line[body + data_len..], body + data_len)? as u16)
    } else {
        return Err(bad_len);
    };
    let can_id = if extended {
        if id > MAX_EXTENDED_ID {
            return Err(SlcanDecodeError::IdOutOfRange { id });
        }
        CanId::Extended(id)
    } else {
        if id > u32::from(MAX_STANDARD_ID) {
            return Err(SlcanDecodeError::IdOutOfRange { id });
        }
        CanId::Standard(id as u16)
    };
    let frame = if remote {
        CanFrame::remote(can_id, dlc)
    } else {
        let mut data = [0u8; 8];
        for (i, d) in data.iter_mut().take(usize::from(dlc)).enumerate() {
            let off = body + 2 * i;
            *d = hex_num(&line[off..off + 2], off)? as u8;
        }
        CanFrame::new(can_id, &data[..usize::from(dlc)])
    };
    // The ranges were checked above, so building the frame cannot fail.
    let frame = frame.map_err(|_| SlcanDecodeError::IdOutOfRange { id })?;
    Ok(SlcanMessage::Frame { frame, timestamp })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn enc(msg: SlcanMessage) -> String {
        let mut b = [0u8; MAX_LINE];
        let n = encode(&msg, &mut b).unwrap();
        String::from_utf8(b[..n].to_vec()).unwrap()
    }

    fn frame(f: CanFrame) -> SlcanMessage {
        SlcanMessage::Frame {
            frame: f,
            timestamp: None,
        }
    }

    fn dec(s: &str) -> Result<SlcanMessage, SlcanDecodeError> {
        let b = s.as_bytes();
        assert_eq!(b.last(), Some(&CR), "test lines end with CR");
        decode(&b[..b.len() - 1])
    }

    #[test]
    fn frame_vectors() {
        let f = CanFrame::new(CanId::Standard(0x123), &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
        assert_eq!(enc(frame(f)), "t1234DEADBEEF\r");
        assert_eq!(dec("t1234DEADBEEF\r"), Ok(frame(f)));
        assert_eq!(dec("t1234deadbeef\r"), Ok(frame(f)), "lower-case hex");
        let e = CanFrame::new(CanId::Extended(0x1234_5678), &[0x11, 0x22]).unwrap();
        assert_eq!(enc(frame(e)), "T1234567821122\r");
        assert_eq!(dec("T1234567821122\r"), Ok(frame(e)));
        let r = CanFrame::remote(CanId::Standard(0x7FF), 8).unwrap();
        assert_eq!(enc(frame(r)), "r7FF8\r");
        assert_eq!(dec("r7FF8\r"), Ok(frame(r)));
        let rx = CanFrame::remote(CanId::Extended(0x1FFF_FFFF), 0).unwrap();
        assert_eq!(enc(frame(rx)), "R1FFFFFFF0\r");
        assert_eq!(dec("R1FFFFFFF0\r"), Ok(frame(rx)));
        let z = CanFrame::new(CanId::Standard(0), &[]).unwrap();
        assert_eq!(enc(frame(z)), "t0000\r");
        // CANopen heartbeat of node 2 (Operational) and an SDO request.
        let hb = CanFrame::standard(0x702, &[0x05]).unwrap();
        assert_eq!(enc(frame(hb)), "t702105\r");
        let sdo = CanFrame::standard(0x602, &[0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0]).unwrap();
        assert_eq!(enc(frame(sdo)), "t60284000100000000000\r");
        // A timestamp after the data.
        assert_eq!(
            dec("t1231AB1234\r"),
            Ok(SlcanMessage::Frame {
                frame: CanFrame::standard(0x123, &[0xAB]).unwrap(),
                timestamp: Some(0x1234)
            })
        );
        assert_eq!(
            enc(SlcanMessage::Frame {
                frame: CanFrame::standard(0x123, &[0xAB]).unwrap(),
                timestamp: Some(0xEA5F)
            }),
            "t1231ABEA5F\r"
        );
        let mut b = [0u8; MAX_LINE];
        let full = CanFrame::new(CanId::Extended(1), &[0xFF; 8]).unwrap();
        let n = encode(
            &SlcanMessage::Frame {
                frame: full,
                timestamp: Some(0),
            },
            &mut b,
        )
        .unwrap();
        assert_eq!(n, MAX_LINE, "the longest line");
        assert_eq!(encode_frame(&f, &mut b), Ok(14));
    }

    #[test]
    fn command_and_answer_vectors() {
        assert_eq!(enc(SlcanMessage::Open), "O\r");
        assert_eq!(enc(SlcanMessage::Close), "C\r");
        assert_eq!(enc(SlcanMessage::ListenOnly), "L\r");
        assert_eq!(enc(SlcanMessage::SetBitrate(Bitrate::M1)), "S8\r");
        assert_eq!(enc(SlcanMessage::SetBitrate(Bitrate::K500)), "S6\r");
        assert_eq!(enc(SlcanMessage::SetBitrate(Bitrate::K10)), "S0\r");
        assert_eq!(
            enc(SlcanMessage::SetBitTiming {
                btr0: 0x03,
                btr1: 0x1C
            }),
            "s031C\r"
        );
        assert_eq!(enc(SlcanMessage::Ok), "\r");
        assert_eq!(enc(SlcanMessage::Error), "\x07");
        assert_eq!(enc(SlcanMessage::TxAck { extended: false }), "z\r");
        assert_eq!(enc(SlcanMessage::TxAck { extended: true }), "Z\r");
        assert_eq!(enc(SlcanMessage::SetTimestamps(true)), "Z1\r");
        assert_eq!(
            enc(SlcanMessage::Version {
                hardware: 10,
                software: 13
            }),
            "V1013\r"
        );
        assert_eq!(enc(SlcanMessage::Serial(*b"A123")), "NA123\r");
        assert_eq!(enc(SlcanMessage::Status(0xA5)), "FA5\r");
        assert_eq!(enc(SlcanMessage::StatusQuery), "F\r");
        for s in [
            "O\r", "C\r", "L\r", "S8\r", "S0\r", "S9\r", "s031C\r", "\r", "z\r", "Z\r", "Z0\r",
            "Z1\r", "V\r", "V1013\r", "N\r", "NA123\r", "F\r", "FA5\r",
        ] {
            let m = dec(s).unwrap_or_else(|e| panic!("{s:?}: {e}"));
            assert_eq!(enc(m), s, "round trip of {s:?}");
        }
        assert_eq!(decode(&[BELL]), Ok(SlcanMessage::Error));
        for bps in [
            10_000, 125_000, 250_000, 500_000, 800_000, 1_000_000, 83_300,
        ] {
            assert_eq!(Bitrate::from_bps(bps).unwrap().bps(), bps);
        }
        assert_eq!(Bitrate::from_bps(750_000), Some(Bitrate::K800));
        assert_eq!(Bitrate::from_bps(42), None);
    }

    #[test]
    fn bad_lines_say_what_is_wrong() {
        assert_eq!(
            dec("t12G4DEADBEEF\r"),
            Err(SlcanDecodeError::BadHex { offset: 3 })
        );
        assert_eq!(dec("t1239\r"), Err(SlcanDecodeError::BadDlc { byte: b'9' }));
        assert_eq!(
            dec("t1234DEAD\r"),
            Err(SlcanDecodeError::BadLength { kind: b't', len: 9 })
        );
        assert_eq!(
            dec("t8001AA\r"),
            Err(SlcanDecodeError::IdOutOfRange { id: 0x800 })
        );
        assert_eq!(
            dec("T200000000\r"),
            Err(SlcanDecodeError::IdOutOfRange { id: 0x2000_0000 })
        );
        assert_eq!(dec("d1231AA\r"), Err(SlcanDecodeError::FdUnsupported));
        assert_eq!(
            dec("X\r"),
            Err(SlcanDecodeError::UnknownCommand { byte: b'X' })
        );
        assert_eq!(
            dec("OK\r"),
            Err(SlcanDecodeError::BadLength { kind: b'O', len: 2 })
        );
        assert_eq!(
            dec("r1238AA\r"),
            Err(SlcanDecodeError::BadLength { kind: b'r', len: 7 }),
            "a remote frame carries no data"
        );
        assert_eq!(
            dec("t12\r"),
            Err(SlcanDecodeError::BadLength { kind: b't', len: 3 })
        );
        assert_eq!(
            SlcanDecodeError::UnknownCommand { byte: 0x01 }.to_string(),
            "unknown slcan message `\\x01`"
        );
        let mut small = [0u8; 4];
        assert_eq!(
            encode_frame(&CanFrame::standard(1, &[1, 2]).unwrap(), &mut small),
            Err(SlcanEncodeError { needed: 10 })
        );
    }
}
