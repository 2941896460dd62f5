//! The SDO server of a simulated drive: expedited and segmented transfers, aborts by the book.

use cris::Timestamp;
use cris::can::CanFrame;
use cris::canopen::sdo::{
    SdoAbortCode, SdoRequest, decode_request, encode_download_response,
    encode_download_segment_ack, encode_server_abort, encode_upload_expedited,
    encode_upload_initiated, encode_upload_segment_response,
};

use super::{DriveSim, Out, STRING_MAX, Server, Str};

impl DriveSim {
    pub(super) fn on_sdo(&mut self, frame: &CanFrame, now: Timestamp, out: Out<'_>) {
        let Ok(req) = decode_request(frame) else {
            return;
        };
        self.counters.sdo_requests += 1;
        let node = self.node;
        let abort = |s: &mut DriveSim, index: u16, sub: u8, code: SdoAbortCode, out: Out<'_>| {
            s.server = Server::Idle;
            s.counters.sdo_aborts += 1;
            let f = encode_server_abort(node, index, sub, code);
            s.emit(out, f);
        };
        match (self.server, req) {
            (_, SdoRequest::Abort { .. }) => self.server = Server::Idle,
            (_, SdoRequest::DownloadExpedited { index, sub, data }) => {
                self.server = Server::Idle;
                match self.write(index, sub, data.as_slice(), now, out) {
                    Ok(()) => {
                        let f = encode_download_response(node, index, sub);
                        self.emit(out, f);
                    }
                    Err(code) => abort(self, index, sub, code, out),
                }
            }
            (_, SdoRequest::DownloadInitiate { index, sub, size }) => {
                if size.is_some_and(|s| s as usize > STRING_MAX) {
                    return abort(self, index, sub, SdoAbortCode::OUT_OF_MEMORY, out);
                }
                if let Err(code) = self.read(index, sub) {
                    return abort(self, index, sub, code, out);
                }
                self.server = Server::Download {
                    index,
                    sub,
                    buf: Str::new(b""),
                    toggle: false,
                };
                let f = encode_download_response(node, index, sub);
                self.emit(out, f);
            }
            (
                Server::Download {
                    index,
                    sub,
                    mut buf,
                    toggle,
                },
                SdoRequest::DownloadSegment {
                    toggle: t,
                    data,
                    last,
                },
            ) => {
                if t != toggle {
                    return abort(self, index, sub, SdoAbortCode::TOGGLE_NOT_ALTERNATED, out);
                }
                let d = data.as_slice();
                if buf.len + d.len() > STRING_MAX {
                    return abort(self, index, sub, SdoAbortCode::OUT_OF_MEMORY, out);
                }
                buf.bytes[buf.len..buf.len + d.len()].copy_from_slice(d);
                buf.len += d.len();
                if last {
                    self.server = Server::Idle;
                    if let Err(code) = self.write(index, sub, buf.as_slice(), now, out) {
                        return abort(self, index, sub, code, out);
                    }
                } else {
                    self.server = Server::Download {
                        index,
                        sub,
                        buf,
                        toggle: !toggle,
                    };
                }
                let f = encode_download_segment_ack(node, t);
                self.emit(out, f);
            }
            (_, SdoRequest::UploadInitiate { index, sub }) => {
                self.server = Server::Idle;
                match self.read(index, sub) {
                    Err(code) => abort(self, index, sub, code, out),
                    Ok(v) if v.len <= 4 && v.len > 0 => {
                        if let Ok(f) = encode_upload_expedited(node, index, sub, v.as_slice()) {
                            self.emit(out, f);
                        }
                    }
                    Ok(v) if v.len == 0 => abort(self, index, sub, SdoAbortCode(0x0800_0024), out),
                    Ok(v) => {
                        self.server = Server::Upload {
                            index,
                            sub,
                            buf: v,
                            pos: 0,
                            toggle: false,
                        };
                        let f = encode_upload_initiated(node, index, sub, v.len as u32);
                        self.emit(out, f);
                    }
                }
            }
            (
                Server::Upload {
                    index,
                    sub,
                    buf,
                    pos,
                    toggle,
                },
                SdoRequest::UploadSegment { toggle: t },
            ) => {
                if t != toggle {
                    return abort(self, index, sub, SdoAbortCode::TOGGLE_NOT_ALTERNATED, out);
                }
                let n = (buf.len - pos).min(7);
                let last = pos + n == buf.len;
                let f = encode_upload_segment_response(node, t, &buf.bytes[pos..pos + n], last);
                self.server = if last {
                    Server::Idle
                } else {
                    Server::Upload {
                        index,
                        sub,
                        buf,
                        pos: pos + n,
                        toggle: !toggle,
                    }
                };
                self.emit(out, f);
            }
            (_, SdoRequest::Block { index, sub }) => {
                abort(self, index, sub, SdoAbortCode::INVALID_COMMAND, out)
            }
            // A segment outside a transfer, or of the other direction.
            (server, _) => {
                let (index, sub) = match server {
                    Server::Download { index, sub, .. } | Server::Upload { index, sub, .. } => {
                        (index, sub)
                    }
                    Server::Idle => (0, 0),
                };
                abort(self, index, sub, SdoAbortCode::INVALID_COMMAND, out)
            }
        }
    }
}
