//! The SDO frame codec: requests and responses both ways, pure functions.

use std::fmt;

use crate::can::frame::CanFrame;
use crate::canopen::cob::{COB_SDO_RX, COB_SDO_TX, NodeId};
use crate::canopen::sdo::error::{SdoAbortCode, SdoError};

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

#[cfg(test)]
mod tests {
    use super::*;
    fn n(id: u8) -> NodeId {
        NodeId::new(id).unwrap()
    }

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
}
