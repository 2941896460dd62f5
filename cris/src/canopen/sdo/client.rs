//! A non-blocking SDO client: one transfer at a time, expedited or segmented.

use std::time::Duration;

use crate::can::frame::CanFrame;
use crate::canopen::cob::NodeId;
use crate::canopen::sdo::codec::{
    SdoResponse, decode_response, encode_client_abort, encode_download_expedited,
    encode_download_initiate, encode_download_segment, encode_upload_initiate,
    encode_upload_segment,
};
use crate::canopen::sdo::error::{SDO_BUFFER, SdoAbortCode, SdoError};
use crate::time::Timestamp;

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
    use crate::canopen::sdo::codec::{
        encode_download_response, encode_download_segment_ack, encode_server_abort,
        encode_upload_expedited, encode_upload_initiated, encode_upload_segment_response,
    };
    fn n(id: u8) -> NodeId {
        NodeId::new(id).unwrap()
    }

    const T0: Timestamp = Timestamp::from_millis(1000);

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
