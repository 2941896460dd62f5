//! SDO (CiA 301 §7.2.4): the codec of requests and responses, the named abort codes, and a
//! non-blocking client for expedited and segmented transfers.
//!
//! Every SDO frame has 8 bytes. Byte 0 is the command specifier; bytes 1–2 the index (little
//! endian), byte 3 the sub-index, bytes 4–7 data or size. Client to server (`0x600+node`):
//!
//! | byte 0                | request                                        |
//! |-----------------------|------------------------------------------------|
//! | `0x23/27/2B/2F`       | expedited download of 4/3/2/1 bytes            |
//! | `0x21`                | initiate segmented download, size in bytes 4–7 |
//! | `000t nnnc`           | download segment (toggle t, 7−n bytes, c last)  |
//! | `0x40`                | initiate upload                                |
//! | `011t 0000`           | upload segment                                 |
//! | `0x80`                | abort, code in bytes 4–7                        |
//!
//! Server to client (`0x580+node`): `0x60` download initiated, `001t 0000` segment
//! acknowledged, `0x43/47/4B/4F` expedited upload of 4/3/2/1 bytes, `0x41` segmented upload
//! with size, `000t nnnc` upload segment, `0x80` abort. Block transfers (command specifiers 5
//! and 6) are not supported: the client never starts one, and the codec reports them as
//! [`SdoRequest::Block`] so that a server can abort them.

use std::fmt;
use std::time::Duration;

use crate::can::CanFrame;
use crate::canopen::{COB_SDO_RX, COB_SDO_TX, NodeId};
use crate::time::Timestamp;

/// An SDO abort code (CiA 301 Table 22), displayed with its meaning.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SdoAbortCode(pub u32);

impl SdoAbortCode {
    /// Toggle bit not alternated.
    pub const TOGGLE_NOT_ALTERNATED: SdoAbortCode = SdoAbortCode(0x0503_0000);
    /// SDO protocol timed out.
    pub const TIMEOUT: SdoAbortCode = SdoAbortCode(0x0504_0000);
    /// Client/server command specifier not valid or unknown.
    pub const INVALID_COMMAND: SdoAbortCode = SdoAbortCode(0x0504_0001);
    /// Out of memory.
    pub const OUT_OF_MEMORY: SdoAbortCode = SdoAbortCode(0x0504_0005);
    /// Unsupported access to an object.
    pub const UNSUPPORTED_ACCESS: SdoAbortCode = SdoAbortCode(0x0601_0000);
    /// Attempt to read a write-only object.
    pub const WRITE_ONLY: SdoAbortCode = SdoAbortCode(0x0601_0001);
    /// Attempt to write a read-only object.
    pub const READ_ONLY: SdoAbortCode = SdoAbortCode(0x0601_0002);
    /// Object does not exist in the object dictionary.
    pub const NO_OBJECT: SdoAbortCode = SdoAbortCode(0x0602_0000);
    /// Object cannot be mapped to the PDO.
    pub const NOT_MAPPABLE: SdoAbortCode = SdoAbortCode(0x0604_0041);
    /// The number and length of the objects to be mapped would exceed the PDO length.
    pub const PDO_TOO_LONG: SdoAbortCode = SdoAbortCode(0x0604_0042);
    /// General parameter incompatibility reason.
    pub const PARAMETER_INCOMPATIBLE: SdoAbortCode = SdoAbortCode(0x0604_0043);
    /// Data type does not match, length of service parameter does not match.
    pub const LENGTH_MISMATCH: SdoAbortCode = SdoAbortCode(0x0607_0010);
    /// Sub-index does not exist.
    pub const NO_SUBINDEX: SdoAbortCode = SdoAbortCode(0x0609_0011);
    /// Invalid value for parameter (download only).
    pub const INVALID_VALUE: SdoAbortCode = SdoAbortCode(0x0609_0030);
    /// General error.
    pub const GENERAL: SdoAbortCode = SdoAbortCode(0x0800_0000);
    /// Data cannot be transferred or stored because of the present device state.
    pub const DEVICE_STATE: SdoAbortCode = SdoAbortCode(0x0800_0022);

    /// The meaning of the code, if CiA 301 defines it.
    pub fn name(self) -> Option<&'static str> {
        Some(match self.0 {
            0x0503_0000 => "toggle bit not alternated",
            0x0504_0000 => "SDO protocol timed out",
            0x0504_0001 => "client/server command specifier not valid or unknown",
            0x0504_0002 => "invalid block size",
            0x0504_0003 => "invalid sequence number",
            0x0504_0004 => "CRC error",
            0x0504_0005 => "out of memory",
            0x0601_0000 => "unsupported access to an object",
            0x0601_0001 => "attempt to read a write-only object",
            0x0601_0002 => "attempt to write a read-only object",
            0x0602_0000 => "object does not exist in the object dictionary",
            0x0604_0041 => "object cannot be mapped to the PDO",
            0x0604_0042 => {
                "the number and length of the objects to be mapped would exceed the PDO length"
            }
            0x0604_0043 => "general parameter incompatibility",
            0x0604_0047 => "general internal incompatibility in the device",
            0x0606_0000 => "access failed due to a hardware error",
            0x0607_0010 => "data type does not match, length of service parameter does not match",
            0x0607_0012 => "data type does not match, length of service parameter too high",
            0x0607_0013 => "data type does not match, length of service parameter too low",
            0x0609_0011 => "sub-index does not exist",
            0x0609_0030 => "invalid value for parameter",
            0x0609_0031 => "value of parameter written too high",
            0x0609_0032 => "value of parameter written too low",
            0x0609_0036 => "maximum value is less than minimum value",
            0x060A_0023 => "resource not available: SDO connection",
            0x0800_0000 => "general error",
            0x0800_0020 => "data cannot be transferred or stored to the application",
            0x0800_0021 => "data cannot be transferred or stored because of local control",
            0x0800_0022 => {
                "data cannot be transferred or stored because of the present device state"
            }
            0x0800_0023 => {
                "object dictionary dynamic generation failed or no object dictionary is present"
            }
            0x0800_0024 => "no data available",
            _ => return None,
        })
    }
}

impl fmt::Display for SdoAbortCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.name() {
            Some(n) => write!(f, "0x{:08X} ({n})", self.0),
            None => write!(f, "0x{:08X} (unknown abort code)", self.0),
        }
    }
}

/// Why an SDO transfer failed. `Copy`, for the hot path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SdoError {
    /// The server aborted the transfer.
    Abort {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The server's reason.
        code: SdoAbortCode,
    },
    /// No response within the timeout (the client sent an abort 0x05040000).
    Timeout {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
    },
    /// A response that does not fit the transfer (wrong command, object or length); the client
    /// aborted.
    Protocol {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The command byte received.
        command: u8,
    },
    /// A segment with the wrong toggle bit; the client aborted.
    ToggleMismatch {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
    },
    /// The object is larger than the client's buffer ([`SDO_BUFFER`]); the client aborted.
    TooLong {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The size announced or reached.
        size: u32,
    },
    /// A transfer is already running on this client.
    Busy,
    /// A download of no bytes, or of more than [`SDO_BUFFER`].
    BadLength {
        /// The length asked for.
        len: usize,
    },
}

impl SdoError {
    /// The object the transfer was about, if any.
    pub fn object(self) -> Option<(u16, u8)> {
        match self {
            SdoError::Abort { index, sub, .. }
            | SdoError::Timeout { index, sub }
            | SdoError::Protocol { index, sub, .. }
            | SdoError::ToggleMismatch { index, sub }
            | SdoError::TooLong { index, sub, .. } => Some((index, sub)),
            SdoError::Busy | SdoError::BadLength { .. } => None,
        }
    }
}

impl fmt::Display for SdoError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SdoError::Abort { index, sub, code } => {
                write!(f, "SDO 0x{index:04X}:{sub:02X} aborted by the node: {code}")
            }
            SdoError::Timeout { index, sub } => {
                write!(f, "SDO 0x{index:04X}:{sub:02X}: no response (timed out)")
            }
            SdoError::Protocol {
                index,
                sub,
                command,
            } => write!(
                f,
                "SDO 0x{index:04X}:{sub:02X}: unexpected response (command byte 0x{command:02X})"
            ),
            SdoError::ToggleMismatch { index, sub } => {
                write!(f, "SDO 0x{index:04X}:{sub:02X}: toggle bit not alternated")
            }
            SdoError::TooLong { index, sub, size } => write!(
                f,
                "SDO 0x{index:04X}:{sub:02X}: {size} bytes exceed the client buffer of {SDO_BUFFER}"
            ),
            SdoError::Busy => f.write_str("an SDO transfer is already running"),
            SdoError::BadLength { len } => write!(
                f,
                "an SDO download of {len} bytes (1 to {SDO_BUFFER} are supported)"
            ),
        }
    }
}

impl std::error::Error for SdoError {}

/// The largest object the client transfers (segmented), in bytes.
pub const SDO_BUFFER: usize = 64;

/// Why an SDO frame does not decode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SdoDecodeError {
    /// SDO frames have 8 bytes.
    BadLength {
        /// The length found.
        len: usize,
    },
    /// A command specifier that does not exist in this direction.
    BadCommand {
        /// The command byte.
        command: u8,
    },
}

impl fmt::Display for SdoDecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SdoDecodeError::BadLength { len } => {
                write!(f, "SDO frame of {len} bytes (8 expected)")
            }
            SdoDecodeError::BadCommand { command } => {
                write!(f, "invalid SDO command byte 0x{command:02X}")
            }
        }
    }
}

impl std::error::Error for SdoDecodeError {}

/// Up to 7 bytes of an SDO frame's payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SdoData {
    bytes: [u8; 7],
    len: u8,
}

impl SdoData {
    fn new(src: &[u8]) -> SdoData {
        let len = src.len().min(7);
        let mut bytes = [0u8; 7];
        bytes[..len].copy_from_slice(&src[..len]);
        SdoData {
            bytes,
            len: len as u8,
        }
    }

    /// The bytes.
    pub fn as_slice(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }
}

/// A request, client to server.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SdoRequest {
    /// Expedited download of 1 to 4 bytes.
    DownloadExpedited {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The data (4 bytes when the request does not indicate the size).
        data: SdoData,
    },
    /// Initiate a segmented download.
    DownloadInitiate {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The size, if indicated.
        size: Option<u32>,
    },
    /// A download segment.
    DownloadSegment {
        /// Toggle bit.
        toggle: bool,
        /// 0 to 7 bytes.
        data: SdoData,
        /// The last segment.
        last: bool,
    },
    /// Initiate an upload.
    UploadInitiate {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
    },
    /// Ask for the next upload segment.
    UploadSegment {
        /// Toggle bit.
        toggle: bool,
    },
    /// Abort.
    Abort {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Reason.
        code: SdoAbortCode,
    },
    /// A block transfer request (not supported; a server aborts it).
    Block {
        /// Object index (meaningful for initiate requests).
        index: u16,
        /// Sub-index.
        sub: u8,
    },
}

/// A response, server to client.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SdoResponse {
    /// The download was initiated (expedited: done).
    DownloadInitiated {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
    },
    /// A download segment was accepted.
    DownloadSegmentAck {
        /// Toggle bit.
        toggle: bool,
    },
    /// Expedited upload data.
    UploadExpedited {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// 1 to 4 bytes.
        data: SdoData,
    },
    /// A segmented upload starts.
    UploadInitiated {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The size, if indicated.
        size: Option<u32>,
    },
    /// An upload segment.
    UploadSegment {
        /// Toggle bit.
        toggle: bool,
        /// 0 to 7 bytes.
        data: SdoData,
        /// The last segment.
        last: bool,
    },
    /// Abort.
    Abort {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Reason.
        code: SdoAbortCode,
    },
}

fn frame8(cob: u16, command: u8, index: u16, sub: u8, tail: [u8; 4]) -> CanFrame {
    let i = index.to_le_bytes();
    CanFrame::std(
        cob,
        &[command, i[0], i[1], sub, tail[0], tail[1], tail[2], tail[3]],
    )
}

fn segment8(cob: u16, command: u8, data: &[u8]) -> CanFrame {
    let mut d = [0u8; 8];
    d[0] = command;
    let n = data.len().min(7);
    d[1..1 + n].copy_from_slice(&data[..n]);
    CanFrame::std(cob, &d)
}

fn req(node: NodeId) -> u16 {
    COB_SDO_RX + u16::from(node.get())
}

fn resp(node: NodeId) -> u16 {
    COB_SDO_TX + u16::from(node.get())
}

fn tail(data: &[u8]) -> [u8; 4] {
    let mut t = [0u8; 4];
    let n = data.len().min(4);
    t[..n].copy_from_slice(&data[..n]);
    t
}

/// Client: expedited download of 1 to 4 bytes (`0x23/0x27/0x2B/0x2F`).
pub fn encode_download_expedited(
    node: NodeId,
    index: u16,
    sub: u8,
    data: &[u8],
) -> Result<CanFrame, SdoError> {
    if data.is_empty() || data.len() > 4 {
        return Err(SdoError::BadLength { len: data.len() });
    }
    let cmd = 0x23 | (((4 - data.len()) as u8) << 2);
    Ok(frame8(req(node), cmd, index, sub, tail(data)))
}

/// Client: initiate a segmented download of `size` bytes (`0x21`).
pub fn encode_download_initiate(node: NodeId, index: u16, sub: u8, size: u32) -> CanFrame {
    frame8(req(node), 0x21, index, sub, size.to_le_bytes())
}

/// Client: a download segment of 0 to 7 bytes.
pub fn encode_download_segment(node: NodeId, toggle: bool, data: &[u8], last: bool) -> CanFrame {
    let n = data.len().min(7);
    let cmd = (u8::from(toggle) << 4) | (((7 - n) as u8) << 1) | u8::from(last);
    segment8(req(node), cmd, &data[..n])
}

/// Client: initiate an upload (`0x40`).
pub fn encode_upload_initiate(node: NodeId, index: u16, sub: u8) -> CanFrame {
    frame8(req(node), 0x40, index, sub, [0; 4])
}

/// Client: ask for an upload segment (`0x60` / `0x70`).
pub fn encode_upload_segment(node: NodeId, toggle: bool) -> CanFrame {
    segment8(req(node), 0x60 | (u8::from(toggle) << 4), &[])
}

/// Client: abort a transfer (`0x80`).
pub fn encode_client_abort(node: NodeId, index: u16, sub: u8, code: SdoAbortCode) -> CanFrame {
    frame8(req(node), 0x80, index, sub, code.0.to_le_bytes())
}

/// Server: download initiated or expedited download done (`0x60`).
pub fn encode_download_response(node: NodeId, index: u16, sub: u8) -> CanFrame {
    frame8(resp(node), 0x60, index, sub, [0; 4])
}

/// Server: download segment accepted (`0x20` / `0x30`).
pub fn encode_download_segment_ack(node: NodeId, toggle: bool) -> CanFrame {
    segment8(resp(node), 0x20 | (u8::from(toggle) << 4), &[])
}

/// Server: expedited upload of 1 to 4 bytes (`0x43/0x47/0x4B/0x4F`).
pub fn encode_upload_expedited(
    node: NodeId,
    index: u16,
    sub: u8,
    data: &[u8],
) -> Result<CanFrame, SdoError> {
    if data.is_empty() || data.len() > 4 {
        return Err(SdoError::BadLength { len: data.len() });
    }
    let cmd = 0x43 | (((4 - data.len()) as u8) << 2);
    Ok(frame8(resp(node), cmd, index, sub, tail(data)))
}

/// Server: a segmented upload of `size` bytes starts (`0x41`).
pub fn encode_upload_initiated(node: NodeId, index: u16, sub: u8, size: u32) -> CanFrame {
    frame8(resp(node), 0x41, index, sub, size.to_le_bytes())
}

/// Server: an upload segment of 0 to 7 bytes.
pub fn encode_upload_segment_response(
    node: NodeId,
    toggle: bool,
    data: &[u8],
    last: bool,
) -> CanFrame {
    let n = data.len().min(7);
    let cmd = (u8::from(toggle) << 4) | (((7 - n) as u8) << 1) | u8::from(last);
    segment8(resp(node), cmd, &data[..n])
}

/// Server: abort a transfer (`0x80`).
pub fn encode_server_abort(node: NodeId, index: u16, sub: u8, code: SdoAbortCode) -> CanFrame {
    frame8(resp(node), 0x80, index, sub, code.0.to_le_bytes())
}

fn fields(d: &[u8]) -> (u16, u8, [u8; 4]) {
    (
        u16::from_le_bytes([d[1], d[2]]),
        d[3],
        [d[4], d[5], d[6], d[7]],
    )
}

fn seg(d: &[u8]) -> (bool, SdoData, bool) {
    let c = d[0];
    let n = 7 - usize::from((c >> 1) & 7);
    (c & 0x10 != 0, SdoData::new(&d[1..1 + n]), c & 1 != 0)
}

fn expedited(c: u8, t: [u8; 4]) -> SdoData {
    let n = if c & 1 != 0 {
        4 - usize::from((c >> 2) & 3)
    } else {
        4
    };
    SdoData::new(&t[..n])
}

/// Decodes an SDO request (a frame to `0x600+node`).
pub fn decode_request(frame: &CanFrame) -> Result<SdoRequest, SdoDecodeError> {
    let d = frame.data();
    if d.len() != 8 {
        return Err(SdoDecodeError::BadLength { len: d.len() });
    }
    let c = d[0];
    let (index, sub, t) = fields(d);
    Ok(match c >> 5 {
        0 => {
            let (toggle, data, last) = seg(d);
            SdoRequest::DownloadSegment { toggle, data, last }
        }
        1 if c & 2 != 0 => SdoRequest::DownloadExpedited {
            index,
            sub,
            data: expedited(c, t),
        },
        1 => SdoRequest::DownloadInitiate {
            index,
            sub,
            size: (c & 1 != 0).then(|| u32::from_le_bytes(t)),
        },
        2 => SdoRequest::UploadInitiate { index, sub },
        3 => SdoRequest::UploadSegment {
            toggle: c & 0x10 != 0,
        },
        4 => SdoRequest::Abort {
            index,
            sub,
            code: SdoAbortCode(u32::from_le_bytes(t)),
        },
        5 | 6 => SdoRequest::Block { index, sub },
        _ => return Err(SdoDecodeError::BadCommand { command: c }),
    })
}

/// Decodes an SDO response (a frame from `0x580+node`).
pub fn decode_response(frame: &CanFrame) -> Result<SdoResponse, SdoDecodeError> {
    let d = frame.data();
    if d.len() != 8 {
        return Err(SdoDecodeError::BadLength { len: d.len() });
    }
    let c = d[0];
    let (index, sub, t) = fields(d);
    Ok(match c >> 5 {
        0 => {
            let (toggle, data, last) = seg(d);
            SdoResponse::UploadSegment { toggle, data, last }
        }
        1 => SdoResponse::DownloadSegmentAck {
            toggle: c & 0x10 != 0,
        },
        2 if c & 2 != 0 => SdoResponse::UploadExpedited {
            index,
            sub,
            data: expedited(c, t),
        },
        2 => SdoResponse::UploadInitiated {
            index,
            sub,
            size: (c & 1 != 0).then(|| u32::from_le_bytes(t)),
        },
        3 => SdoResponse::DownloadInitiated { index, sub },
        4 => SdoResponse::Abort {
            index,
            sub,
            code: SdoAbortCode(u32::from_le_bytes(t)),
        },
        _ => return Err(SdoDecodeError::BadCommand { command: c }),
    })
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    Idle,
    /// Expedited download, or initiate of a segmented one, waiting for `0x60`.
    DownloadInitiate,
    /// Waiting for the acknowledgement of the segment sent with `toggle`.
    DownloadSegment {
        toggle: bool,
        last: bool,
    },
    /// Waiting for the initiate response.
    UploadInitiate,
    /// Waiting for the segment asked for with `toggle`.
    UploadSegment {
        toggle: bool,
    },
}

/// What a response did to the running transfer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SdoProgress {
    /// Send this frame next.
    Send(CanFrame),
    /// The transfer finished; an upload's data is in [`SdoClient::data`].
    Done,
    /// The transfer failed. `abort` is the abort frame to send, if the client must tell the
    /// server (not when the server aborted).
    Failed {
        /// Why.
        error: SdoError,
        /// The client's abort frame.
        abort: Option<CanFrame>,
    },
    /// The frame was not for this transfer (no transfer running); ignored.
    Ignored,
}

/// A non-blocking SDO client of one node: one transfer at a time, expedited or segmented,
/// with a response timeout. It never reads the clock: [`SdoClient::poll`] gets the time.
#[derive(Clone, Debug)]
pub struct SdoClient {
    node: NodeId,
    timeout: Duration,
    phase: Phase,
    index: u16,
    sub: u8,
    buf: [u8; SDO_BUFFER],
    len: usize,
    pos: usize,
    expected: Option<u32>,
    deadline: Timestamp,
}

impl SdoClient {
    /// A client of `node`'s default SDO server with a response timeout.
    pub fn new(node: NodeId, timeout: Duration) -> Self {
        SdoClient {
            node,
            timeout,
            phase: Phase::Idle,
            index: 0,
            sub: 0,
            buf: [0; SDO_BUFFER],
            len: 0,
            pos: 0,
            expected: None,
            deadline: Timestamp::ZERO,
        }
    }

    /// The node.
    pub fn node(&self) -> NodeId {
        self.node
    }

    /// Whether no transfer is running.
    pub fn is_idle(&self) -> bool {
        self.phase == Phase::Idle
    }

    /// The object of the running (or last) transfer.
    pub fn object(&self) -> (u16, u8) {
        (self.index, self.sub)
    }

    /// The data of the last finished upload.
    pub fn data(&self) -> &[u8] {
        &self.buf[..self.len]
    }

    /// Abandons a running transfer without telling the server (after a reconnect).
    pub fn reset(&mut self) {
        self.phase = Phase::Idle;
    }

    fn begin(&mut self, index: u16, sub: u8, now: Timestamp) -> Result<(), SdoError> {
        if self.phase != Phase::Idle {
            return Err(SdoError::Busy);
        }
        self.index = index;
        self.sub = sub;
        self.pos = 0;
        self.expected = None;
        self.deadline = now + self.timeout;
        Ok(())
    }

    /// Starts writing `data` (1 to [`SDO_BUFFER`] bytes) to `index:sub`: expedited up to 4
    /// bytes, segmented above. Returns the first frame to send.
    pub fn download(
        &mut self,
        index: u16,
        sub: u8,
        data: &[u8],
        now: Timestamp,
    ) -> Result<CanFrame, SdoError> {
        if data.is_empty() || data.len() > SDO_BUFFER {
            return Err(SdoError::BadLength { len: data.len() });
        }
        self.begin(index, sub, now)?;
        self.buf[..data.len()].copy_from_slice(data);
        self.len = data.len();
        self.phase = Phase::DownloadInitiate;
        if data.len() <= 4 {
            encode_download_expedited(self.node, index, sub, data)
        } else {
            Ok(encode_download_initiate(
                self.node,
                index,
                sub,
                data.len() as u32,
            ))
        }
    }

    /// Starts reading `index:sub`. Returns the frame to send.
    pub fn upload(&mut self, index: u16, sub: u8, now: Timestamp) -> Result<CanFrame, SdoError> {
        self.begin(index, sub, now)?;
        self.len = 0;
        self.phase = Phase::UploadInitiate;
        Ok(encode_upload_initiate(self.node, index, sub))
    }

    fn fail(&mut self, error: SdoError, tell_server: bool) -> SdoProgress {
        self.phase = Phase::Idle;
        let code = match error {
            SdoError::ToggleMismatch { .. } => SdoAbortCode::TOGGLE_NOT_ALTERNATED,
            SdoError::TooLong { .. } => SdoAbortCode::OUT_OF_MEMORY,
            SdoError::Timeout { .. } => SdoAbortCode::TIMEOUT,
            _ => SdoAbortCode::INVALID_COMMAND,
        };
        SdoProgress::Failed {
            error,
            abort: tell_server.then(|| encode_client_abort(self.node, self.index, self.sub, code)),
        }
    }

    fn protocol(&mut self, command: u8) -> SdoProgress {
        let e = SdoError::Protocol {
            index: self.index,
            sub: self.sub,
            command,
        };
        self.fail(e, true)
    }

    fn next_download_segment(&mut self, toggle: bool) -> SdoProgress {
        let n = (self.len - self.pos).min(7);
        let last = self.pos + n == self.len;
        let f = encode_download_segment(self.node, toggle, &self.buf[self.pos..self.pos + n], last);
        self.pos += n;
        self.phase = Phase::DownloadSegment { toggle, last };
        SdoProgress::Send(f)
    }

    /// Feeds a response frame of this node's server (`0x580+node`) to the running transfer.
    pub fn on_response(&mut self, frame: &CanFrame, now: Timestamp) -> SdoProgress {
        if self.phase == Phase::Idle {
            return SdoProgress::Ignored;
        }
        let command = frame.data().first().copied().unwrap_or(0);
        let Ok(r) = decode_response(frame) else {
            return self.protocol(command);
        };
        self.deadline = now + self.timeout;
        let same = |i: u16, s: u8| i == self.index && s == self.sub;
        match (self.phase, r) {
            (_, SdoResponse::Abort { index, sub, code }) if same(index, sub) => {
                self.fail(SdoError::Abort { index, sub, code }, false)
            }
            (_, SdoResponse::Abort { index, sub, code }) => {
                // An abort naming another object still ends this transfer (the server has one
                // SDO channel); report the object it named.
                self.fail(SdoError::Abort { index, sub, code }, false)
            }
            (Phase::DownloadInitiate, SdoResponse::DownloadInitiated { index, sub })
                if same(index, sub) =>
            {
                if self.len <= 4 {
                    self.phase = Phase::Idle;
                    SdoProgress::Done
                } else {
                    self.next_download_segment(false)
                }
            }
            (
                Phase::DownloadSegment { toggle, last },
                SdoResponse::DownloadSegmentAck { toggle: t },
            ) => {
                if t != toggle {
                    let e = SdoError::ToggleMismatch {
                        index: self.index,
                        sub: self.sub,
                    };
                    return self.fail(e, true);
                }
                if last {
                    self.phase = Phase::Idle;
                    SdoProgress::Done
                } else {
                    self.next_download_segment(!toggle)
                }
            }
            (Phase::UploadInitiate, SdoResponse::UploadExpedited { index, sub, data })
                if same(index, sub) =>
            {
                let d = data.as_slice();
                self.buf[..d.len()].copy_from_slice(d);
                self.len = d.len();
                self.phase = Phase::Idle;
                SdoProgress::Done
            }
            (Phase::UploadInitiate, SdoResponse::UploadInitiated { index, sub, size })
                if same(index, sub) =>
            {
                if let Some(s) = size
                    && s as usize > SDO_BUFFER
                {
                    let e = SdoError::TooLong {
                        index,
                        sub,
                        size: s,
                    };
                    return self.fail(e, true);
                }
                self.expected = size;
                self.len = 0;
                self.phase = Phase::UploadSegment { toggle: false };
                SdoProgress::Send(encode_upload_segment(self.node, false))
            }
            (
                Phase::UploadSegment { toggle },
                SdoResponse::UploadSegment {
                    toggle: t,
                    data,
                    last,
                },
            ) => {
                if t != toggle {
                    let e = SdoError::ToggleMismatch {
                        index: self.index,
                        sub: self.sub,
                    };
                    return self.fail(e, true);
                }
                let d = data.as_slice();
                if self.len + d.len() > SDO_BUFFER {
                    let e = SdoError::TooLong {
                        index: self.index,
                        sub: self.sub,
                        size: (self.len + d.len()) as u32,
                    };
                    return self.fail(e, true);
                }
                self.buf[self.len..self.len + d.len()].copy_from_slice(d);
                self.len += d.len();
                if last {
                    self.phase = Phase::Idle;
                    match self.expected {
                        Some(s) if s as usize != self.len => {
                            let e = SdoError::Protocol {
                                index: self.index,
                                sub: self.sub,
                                command,
                            };
                            self.fail(e, false)
                        }
                        _ => SdoProgress::Done,
                    }
                } else {
                    self.phase = Phase::UploadSegment { toggle: !toggle };
                    SdoProgress::Send(encode_upload_segment(self.node, !toggle))
                }
            }
            _ => self.protocol(command),
        }
    }

    /// Checks the response timeout: after it the transfer fails with [`SdoError::Timeout`] and
    /// the abort frame to send (code 0x05040000).
    pub fn poll(&mut self, now: Timestamp) -> Option<SdoProgress> {
        if self.phase != Phase::Idle && now > self.deadline {
            let e = SdoError::Timeout {
                index: self.index,
                sub: self.sub,
            };
            return Some(self.fail(e, true));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn n(id: u8) -> NodeId {
        NodeId::new(id).unwrap()
    }

    const T0: Timestamp = Timestamp::from_millis(1000);

    #[test]
    fn request_and_response_vectors() {
        // Write 0x6040:00 = 0x000F (controlword, 2 bytes) to node 2.
        let f = encode_download_expedited(n(2), 0x6040, 0, &[0x0F, 0x00]).unwrap();
        assert_eq!(f.to_string(), "602#2B4060000F000000");
        assert_eq!(f.data(), &[0x2B, 0x40, 0x60, 0x00, 0x0F, 0x00, 0x00, 0x00]);
        // 4, 3, 1 bytes.
        assert_eq!(
            encode_download_expedited(n(2), 0x1017, 0, &[0x64, 0, 0, 0])
                .unwrap()
                .data()[0],
            0x23
        );
        assert_eq!(
            encode_download_expedited(n(2), 0x1017, 0, &[1, 2, 3])
                .unwrap()
                .data()[0],
            0x27
        );
        assert_eq!(
            encode_download_expedited(n(2), 0x6060, 0, &[3])
                .unwrap()
                .data(),
            &[0x2F, 0x60, 0x60, 0x00, 0x03, 0, 0, 0]
        );
        assert_eq!(
            encode_download_expedited(n(2), 0x6060, 0, &[]),
            Err(SdoError::BadLength { len: 0 })
        );
        // Read 0x1000:00 from node 3.
        let f = encode_upload_initiate(n(3), 0x1000, 0);
        assert_eq!(f.to_string(), "603#4000100000000000");
        // Segmented download of 10 bytes, then its segments.
        assert_eq!(
            encode_download_initiate(n(2), 0x2000, 0, 10).data(),
            &[0x21, 0x00, 0x20, 0x00, 10, 0, 0, 0]
        );
        assert_eq!(
            encode_download_segment(n(2), false, b"abcdefg", false).data(),
            &[0x00, b'a', b'b', b'c', b'd', b'e', b'f', b'g']
        );
        assert_eq!(
            encode_download_segment(n(2), true, b"hij", true).data(),
            &[0x10 | (4 << 1) | 1, b'h', b'i', b'j', 0, 0, 0, 0]
        );
        assert_eq!(encode_upload_segment(n(2), false).data()[0], 0x60);
        assert_eq!(encode_upload_segment(n(2), true).data()[0], 0x70);
        // Abort 0x06020000 (object does not exist).
        let a = encode_server_abort(n(2), 0x2345, 1, SdoAbortCode::NO_OBJECT);
        assert_eq!(a.to_string(), "582#8045230100000206");
        assert_eq!(
            decode_response(&a),
            Ok(SdoResponse::Abort {
                index: 0x2345,
                sub: 1,
                code: SdoAbortCode::NO_OBJECT
            })
        );
        // Responses.
        let r = encode_upload_expedited(n(2), 0x1000, 0, &[0x92, 0x01, 0x02, 0x00]).unwrap();
        assert_eq!(r.to_string(), "582#4300100092010200");
        assert_eq!(
            decode_response(&r),
            Ok(SdoResponse::UploadExpedited {
                index: 0x1000,
                sub: 0,
                data: SdoData::new(&[0x92, 0x01, 0x02, 0x00])
            })
        );
        let r = encode_upload_expedited(n(2), 0x6041, 0, &[0x37, 0x06]).unwrap();
        assert_eq!(r.data()[0], 0x4B);
        assert_eq!(
            decode_response(&encode_upload_initiated(n(2), 0x1008, 0, 17)),
            Ok(SdoResponse::UploadInitiated {
                index: 0x1008,
                sub: 0,
                size: Some(17)
            })
        );
        let s = encode_upload_segment_response(n(2), true, b"xy", true);
        assert_eq!(s.data()[0], 0x10 | (5 << 1) | 1);
        assert_eq!(
            decode_response(&s),
            Ok(SdoResponse::UploadSegment {
                toggle: true,
                data: SdoData::new(b"xy"),
                last: true
            })
        );
        assert_eq!(
            decode_response(&encode_download_response(n(2), 0x6040, 0)),
            Ok(SdoResponse::DownloadInitiated {
                index: 0x6040,
                sub: 0
            })
        );
        assert_eq!(
            decode_response(&encode_download_segment_ack(n(2), true)),
            Ok(SdoResponse::DownloadSegmentAck { toggle: true })
        );
        // Requests decode (the server's side).
        assert_eq!(
            decode_request(&encode_download_expedited(n(2), 0x6040, 0, &[6, 0]).unwrap()),
            Ok(SdoRequest::DownloadExpedited {
                index: 0x6040,
                sub: 0,
                data: SdoData::new(&[6, 0])
            })
        );
        assert_eq!(
            decode_request(&encode_download_initiate(n(2), 0x2000, 0, 10)),
            Ok(SdoRequest::DownloadInitiate {
                index: 0x2000,
                sub: 0,
                size: Some(10)
            })
        );
        assert_eq!(
            decode_request(&encode_download_segment(n(2), true, b"hij", true)),
            Ok(SdoRequest::DownloadSegment {
                toggle: true,
                data: SdoData::new(b"hij"),
                last: true
            })
        );
        assert_eq!(
            decode_request(&encode_upload_segment(n(2), true)),
            Ok(SdoRequest::UploadSegment { toggle: true })
        );
        assert_eq!(
            decode_request(&CanFrame::standard(0x602, &[0xA4, 0, 0x10, 0, 0, 0, 0, 0]).unwrap()),
            Ok(SdoRequest::Block {
                index: 0x1000,
                sub: 0
            })
        );
        assert_eq!(
            decode_response(&CanFrame::standard(0x582, &[0x43, 0, 0x10]).unwrap()),
            Err(SdoDecodeError::BadLength { len: 3 })
        );
        assert_eq!(
            decode_response(&CanFrame::standard(0x582, &[0xE0, 0, 0, 0, 0, 0, 0, 0]).unwrap()),
            Err(SdoDecodeError::BadCommand { command: 0xE0 })
        );
        // Expedited without size indication: 4 bytes.
        assert_eq!(
            decode_request(&CanFrame::standard(0x602, &[0x22, 0x17, 0x10, 0, 1, 2, 3, 4]).unwrap()),
            Ok(SdoRequest::DownloadExpedited {
                index: 0x1017,
                sub: 0,
                data: SdoData::new(&[1, 2, 3, 4])
            })
        );
    }

    #[test]
    fn abort_codes_are_named() {
        assert_eq!(
            SdoAbortCode::NO_OBJECT.to_string(),
            "0x06020000 (object does not exist in the object dictionary)"
        );
        assert_eq!(
            SdoAbortCode(0x1234_5678).to_string(),
            "0x12345678 (unknown abort code)"
        );
        assert_eq!(
            SdoAbortCode::READ_ONLY.name(),
            Some("attempt to write a read-only object")
        );
        assert_eq!(
            SdoAbortCode::TOGGLE_NOT_ALTERNATED.name(),
            Some("toggle bit not alternated")
        );
        let e = SdoError::Abort {
            index: 0x1A00,
            sub: 1,
            code: SdoAbortCode::NOT_MAPPABLE,
        };
        assert_eq!(
            e.to_string(),
            "SDO 0x1A00:01 aborted by the node: 0x06040041 (object cannot be mapped to the PDO)"
        );
    }

    #[test]
    fn client_expedited_download_and_upload() {
        let mut c = SdoClient::new(n(2), Duration::from_millis(100));
        let f = c.download(0x6060, 0, &[3], T0).unwrap();
        assert_eq!(f.raw_id(), 0x602);
        assert_eq!(c.download(0x6060, 0, &[3], T0), Err(SdoError::Busy));
        assert_eq!(
            c.on_response(&encode_download_response(n(2), 0x6060, 0), T0),
            SdoProgress::Done
        );
        assert!(c.is_idle());
        c.upload(0x1000, 0, T0).unwrap();
        let r = encode_upload_expedited(n(2), 0x1000, 0, &[0x92, 0x01, 0x02, 0x00]).unwrap();
        assert_eq!(c.on_response(&r, T0), SdoProgress::Done);
        assert_eq!(c.data(), &[0x92, 0x01, 0x02, 0x00]);
        assert_eq!(
            c.on_response(&r, T0),
            SdoProgress::Ignored,
            "nothing is running"
        );
    }

    #[test]
    fn client_segmented_upload_and_download() {
        let mut c = SdoClient::new(n(5), Duration::from_millis(100));
        c.upload(0x1008, 0, T0).unwrap();
        let name = b"opros 402 drive"; // 15 bytes: 7 + 7 + 1
        let p = c.on_response(&encode_upload_initiated(n(5), 0x1008, 0, 15), T0);
        assert_eq!(p, SdoProgress::Send(encode_upload_segment(n(5), false)));
        let p = c.on_response(
            &encode_upload_segment_response(n(5), false, &name[..7], false),
            T0,
        );
        assert_eq!(p, SdoProgress::Send(encode_upload_segment(n(5), true)));
        let p = c.on_response(
            &encode_upload_segment_response(n(5), true, &name[7..14], false),
            T0,
        );
        assert_eq!(p, SdoProgress::Send(encode_upload_segment(n(5), false)));
        let p = c.on_response(
            &encode_upload_segment_response(n(5), false, &name[14..], true),
            T0,
        );
        assert_eq!(p, SdoProgress::Done);
        assert_eq!(c.data(), name);

        let label = b"left wheel drive"; // 16 bytes: 7 + 7 + 2
        let f = c.download(0x2000, 0, label, T0).unwrap();
        assert_eq!(f, encode_download_initiate(n(5), 0x2000, 0, 16));
        let p = c.on_response(&encode_download_response(n(5), 0x2000, 0), T0);
        assert_eq!(
            p,
            SdoProgress::Send(encode_download_segment(n(5), false, &label[..7], false))
        );
        let p = c.on_response(&encode_download_segment_ack(n(5), false), T0);
        assert_eq!(
            p,
            SdoProgress::Send(encode_download_segment(n(5), true, &label[7..14], false))
        );
        let p = c.on_response(&encode_download_segment_ack(n(5), true), T0);
        assert_eq!(
            p,
            SdoProgress::Send(encode_download_segment(n(5), false, &label[14..], true))
        );
        assert_eq!(
            c.on_response(&encode_download_segment_ack(n(5), false), T0),
            SdoProgress::Done
        );
    }

    #[test]
    fn client_failures_abort_with_the_right_code() {
        let mut c = SdoClient::new(n(2), Duration::from_millis(100));
        // The server aborts: no abort back.
        c.upload(0x2345, 0, T0).unwrap();
        let p = c.on_response(
            &encode_server_abort(n(2), 0x2345, 0, SdoAbortCode::NO_OBJECT),
            T0,
        );
        assert_eq!(
            p,
            SdoProgress::Failed {
                error: SdoError::Abort {
                    index: 0x2345,
                    sub: 0,
                    code: SdoAbortCode::NO_OBJECT
                },
                abort: None
            }
        );
        // Toggle mismatch.
        c.upload(0x1008, 0, T0).unwrap();
        c.on_response(&encode_upload_initiated(n(2), 0x1008, 0, 10), T0);
        let p = c.on_response(
            &encode_upload_segment_response(n(2), true, b"abc", false),
            T0,
        );
        assert_eq!(
            p,
            SdoProgress::Failed {
                error: SdoError::ToggleMismatch {
                    index: 0x1008,
                    sub: 0
                },
                abort: Some(encode_client_abort(
                    n(2),
                    0x1008,
                    0,
                    SdoAbortCode::TOGGLE_NOT_ALTERNATED
                ))
            }
        );
        // Too long.
        c.upload(0x1008, 0, T0).unwrap();
        let p = c.on_response(&encode_upload_initiated(n(2), 0x1008, 0, 1000), T0);
        assert!(matches!(
            p,
            SdoProgress::Failed {
                error: SdoError::TooLong { size: 1000, .. },
                abort: Some(_)
            }
        ));
        // A response for another object.
        c.download(0x6040, 0, &[6, 0], T0).unwrap();
        let p = c.on_response(&encode_download_response(n(2), 0x6041, 0), T0);
        assert!(matches!(
            p,
            SdoProgress::Failed {
                error: SdoError::Protocol { command: 0x60, .. },
                abort: Some(_)
            }
        ));
        // Timeout.
        c.upload(0x1000, 0, T0).unwrap();
        assert_eq!(c.poll(T0 + Duration::from_millis(100)), None);
        let p = c.poll(T0 + Duration::from_millis(101)).unwrap();
        assert_eq!(
            p,
            SdoProgress::Failed {
                error: SdoError::Timeout {
                    index: 0x1000,
                    sub: 0
                },
                abort: Some(encode_client_abort(n(2), 0x1000, 0, SdoAbortCode::TIMEOUT))
            }
        );
        assert!(c.is_idle());
        assert_eq!(
            c.download(0x2000, 0, &[0; 65], T0),
            Err(SdoError::BadLength { len: 65 })
        );
    }
}
