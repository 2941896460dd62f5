//! The streaming parser of slcan input: bytes in, [`SlcanMessage`]s out.
//!
//! Bytes go into a fixed receive buffer ([`RX_BUFFER`] bytes, a [`RxBuffer`]: compacted in
//! place, never reallocated). [`SlcanParser::next_message`] returns the valid messages one by one;
//! everything else is dropped and counted:
//!
//! - **malformed**: a complete line (up to `\r`) that does not decode (bad hex, bad length,
//!   unknown command, an identifier out of range);
//! - **truncated**: a line cut short: longer than any slcan message ([`MAX_LINE`]) — the parser
//!   then skips to the next `\r` and resynchronises there —, a line interrupted by a BEL, or
//!   the stream stopped inside it ([`SlcanParser::flush_partial`]);
//! - **garbage bytes**: line feeds and NUL bytes between lines;
//! - **CAN FD frames**: recognised and dropped (classic CAN only).
//!
//! Every received byte is either delivered (in a valid message), discarded, or still buffered:
//! `bytes_received == bytes_delivered + bytes_discarded + buffered()` at all times (checked by
//! a property test and the fuzz target).

use crate::can::slcan::{self, BELL, CR, MAX_LINE, SlcanDecodeError, SlcanMessage};
use crate::error::{RejectKind, RejectedFrame};
use crate::rx_buffer::RxBuffer;

/// Size of the receive buffer: room for many lines per read.
pub const RX_BUFFER: usize = 512;

/// The parser's counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SlcanParserStats {
    /// Bytes given to the parser.
    pub bytes_received: u64,
    /// Bytes of valid messages (terminators included).
    pub bytes_delivered: u64,
    /// Valid messages returned (frames and the rest).
    pub messages_ok: u64,
    /// Valid CAN frames among them.
    pub frames_ok: u64,
    /// Complete lines that did not decode.
    pub malformed: u64,
    /// Lines cut short (overlong, interrupted by a BEL, or the stream stopped inside them).
    pub truncated: u64,
    /// CAN FD frame lines dropped.
    pub fd_frames: u64,
    /// Line feeds and NUL bytes skipped between lines.
    pub garbage_bytes: u64,
    /// All bytes dropped (garbage plus the bytes of dropped lines).
    pub bytes_discarded: u64,
    /// Bytes refused because the buffer was full.
    pub rx_overflow: u64,
}

/// The streaming slcan parser. See the [module documentation](self).
#[derive(Clone)]
pub struct SlcanParser {
    rx: RxBuffer<RX_BUFFER>,
    /// Inside an overlong line: skip to the next CR.
    skipping: bool,
    stats: SlcanParserStats,
    last_rejected: Option<RejectedFrame>,
    last_error: Option<SlcanDecodeError>,
}

impl std::fmt::Debug for SlcanParser {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SlcanParser")
            .field("buffered", &self.buffered())
            .field("skipping", &self.skipping)
            .field("stats", &self.stats)
            .finish()
    }
}

impl Default for SlcanParser {
    fn default() -> Self {
        Self::new()
    }
}

impl SlcanParser {
    /// An empty parser.
    pub fn new() -> Self {
        SlcanParser {
            rx: RxBuffer::new(),
            skipping: false,
            stats: SlcanParserStats::default(),
            last_rejected: None,
            last_error: None,
        }
    }

    /// The counters.
    pub fn stats(&self) -> SlcanParserStats {
        self.stats
    }

    /// The last line dropped (garbage bytes are not recorded).
    pub fn last_rejected(&self) -> Option<RejectedFrame> {
        self.last_rejected
    }

    /// Why the last malformed line did not decode.
    pub fn last_error(&self) -> Option<SlcanDecodeError> {
        self.last_error
    }

    /// Bytes buffered and not yet consumed.
    pub fn buffered(&self) -> usize {
        self.rx.len()
    }

    /// Whether part of a line is buffered.
    pub fn has_partial(&self) -> bool {
        !self.rx.is_empty() || self.skipping
    }

    /// The free tail of the buffer, to read into directly; follow with [`SlcanParser::commit`].
    /// Drain messages with [`SlcanParser::next_message`] before asking again.
    pub fn spare_mut(&mut self) -> &mut [u8] {
        self.rx.spare_mut()
    }

    /// Marks `n` bytes of the slice returned by [`SlcanParser::spare_mut`] as received.
    pub fn commit(&mut self, n: usize) {
        let n = self.rx.commit(n);
        self.stats.bytes_received += n as u64;
    }

    /// Copies `bytes` into the buffer; returns how many fitted (the rest is counted as overflow).
    /// Call [`SlcanParser::next_message`] until `None` between pushes.
    pub fn push(&mut self, bytes: &[u8]) -> usize {
        let n = self.rx.push(bytes);
        self.stats.bytes_received += n as u64;
        let lost = (bytes.len() - n) as u64;
        self.stats.rx_overflow += lost;
        self.stats.bytes_received += lost;
        self.stats.bytes_discarded += lost;
        n
    }

    fn discard(&mut self, n: usize) {
        self.rx.consume(n);
        self.stats.bytes_discarded += n as u64;
    }

    fn reject(&mut self, kind: RejectKind, len: usize) {
        self.last_rejected = Some(RejectedFrame::new(kind, self.rx.take(len)));
        match kind {
            RejectKind::Truncated => self.stats.truncated += 1,
            _ => self.stats.malformed += 1,
        }
        self.stats.bytes_discarded += len as u64;
    }

    /// The next valid message, or `None` when the buffered bytes hold no complete one.
    pub fn next_message(&mut self) -> Option<SlcanMessage> {
        loop {
            if self.rx.is_empty() {
                return None;
            }
            if self.skipping {
                let pending = self.rx.pending();
                match pending.iter().position(|&b| b == CR) {
                    Some(i) => {
                        self.discard(i + 1);
                        self.skipping = false;
                        continue;
                    }
                    None => {
                        let n = pending.len();
                        self.discard(n);
                        return None;
                    }
                }
            }
            let first = self.rx.pending()[0];
            if first == b'\n' || first == 0 {
                self.stats.garbage_bytes += 1;
                self.discard(1);
                continue;
            }
            if first == BELL {
                self.rx.consume(1);
                self.deliver(1, false);
                return Some(SlcanMessage::Error);
            }
            let pending = self.rx.pending();
            let window = &pending[..pending.len().min(MAX_LINE)];
            match window.iter().position(|&b| b == CR || b == BELL) {
                Some(i) if window[i] == BELL => {
                    // A line interrupted by an error answer: the line is lost.
                    self.reject(RejectKind::Truncated, i);
                }
                Some(i) => match slcan::decode(&window[..i]) {
                    Ok(msg) => {
                        self.rx.consume(i + 1);
                        self.deliver(i + 1, matches!(msg, SlcanMessage::Frame { .. }));
                        return Some(msg);
                    }
                    Err(SlcanDecodeError::FdUnsupported) => {
                        self.last_error = Some(SlcanDecodeError::FdUnsupported);
                        self.stats.fd_frames += 1;
                        self.discard(i + 1);
                    }
                    Err(e) => {
                        self.last_error = Some(e);
                        self.reject(RejectKind::Malformed, i + 1);
                    }
                },
                None if window.len() >= MAX_LINE => {
                    // Longer than any message: drop it and resynchronise on the next CR.
                    self.reject(RejectKind::Truncated, MAX_LINE);
                    self.skipping = true;
                }
                None => return None,
            }
        }
    }

    fn deliver(&mut self, n: usize, frame: bool) {
        self.stats.bytes_delivered += n as u64;
        self.stats.messages_ok += 1;
        if frame {
            self.stats.frames_ok += 1;
        }
    }

    /// Drops a partial line as truncated (the driver calls this when the stream went quiet
    /// inside a line).
    pub fn flush_partial(&mut self) {
        if self.skipping {
            let n = self.buffered();
            self.discard(n);
            self.skipping = false;
        } else if self.buffered() > 0 {
            self.reject(RejectKind::Truncated, self.buffered());
        }
    }

    /// Drops everything buffered (after a reconnect), counted as discarded.
    pub fn discard_all(&mut self) {
        let n = self.buffered();
        self.discard(n);
        self.skipping = false;
        self.rx.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::frame::{CanFrame, CanId};
    use proptest::prelude::*;

    fn all(p: &mut SlcanParser) -> Vec<SlcanMessage> {
        std::iter::from_fn(|| p.next_message()).collect()
    }

    fn frame(id: u16, data: &[u8]) -> SlcanMessage {
        SlcanMessage::Frame {
            frame: CanFrame::standard(id, data).unwrap(),
            timestamp: None,
        }
    }

    #[test]
    fn splits_lines_and_answers() {
        let mut p = SlcanParser::new();
        p.push(b"t1234DEADBEEF\rO\r\x07z\rT00000701111\r\r");
        let m = all(&mut p);
        assert_eq!(
            m,
            vec![
                frame(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]),
                SlcanMessage::Open,
                SlcanMessage::Error,
                SlcanMessage::TxAck { extended: false },
                SlcanMessage::Frame {
                    frame: CanFrame::new(CanId::Extended(0x701), &[0x11]).unwrap(),
                    timestamp: None
                },
                SlcanMessage::Ok,
            ]
        );
        let s = p.stats();
        assert_eq!((s.messages_ok, s.frames_ok, s.bytes_discarded), (6, 2, 0));
    }

    #[test]
    fn lines_split_across_pushes_are_reassembled() {
        let mut p = SlcanParser::new();
        for chunk in b"t70210".chunks(1) {
            p.push(chunk);
            assert!(p.next_message().is_none());
        }
        p.push(b"5\rt7");
        assert_eq!(p.next_message(), Some(frame(0x702, &[0x05])));
        assert_eq!(p.next_message(), None);
        assert_eq!(p.buffered(), 2);
    }

    #[test]
    fn bad_lines_are_counted_and_the_next_good_one_is_found() {
        let mut p = SlcanParser::new();
        p.push(b"t12G1AA\r\n\n\x00t1231AA\r");
        assert_eq!(all(&mut p), vec![frame(0x123, &[0xAA])]);
        let s = p.stats();
        assert_eq!((s.malformed, s.garbage_bytes), (1, 3));
        assert_eq!(s.bytes_discarded, 8 + 3);
        assert_eq!(p.last_error(), Some(SlcanDecodeError::BadHex { offset: 3 }));
        let r = p.last_rejected().unwrap();
        assert_eq!(
            (r.kind, r.bytes()),
            (RejectKind::Malformed, &b"t12G1AA\r"[..])
        );
    }

    #[test]
    fn resynchronises_on_cr_after_an_overlong_line() {
        let mut p = SlcanParser::new();
        let mut junk = vec![b'x'; 100];
        junk.extend_from_slice(b"\rt1231AA\r");
        p.push(&junk);
        assert_eq!(all(&mut p), vec![frame(0x123, &[0xAA])]);
        let s = p.stats();
        assert_eq!(s.truncated, 1);
        assert_eq!(s.bytes_discarded, 101);
        // Overlong across pushes.
        p.push(&[b'y'; 40]);
        assert!(p.next_message().is_none());
        p.push(&[b'y'; 40]);
        assert!(p.next_message().is_none());
        p.push(b"yy\rt1231BB\r");
        assert_eq!(all(&mut p), vec![frame(0x123, &[0xBB])]);
        assert_eq!(p.stats().truncated, 2);
    }

    #[test]
    fn a_bell_inside_a_line_and_a_quiet_stream_truncate_it() {
        let mut p = SlcanParser::new();
        p.push(b"t12\x07t1231AA\rt12");
        assert_eq!(
            all(&mut p),
            vec![SlcanMessage::Error, frame(0x123, &[0xAA])]
        );
        assert_eq!(p.stats().truncated, 1);
        assert!(p.has_partial());
        p.flush_partial();
        assert_eq!(p.stats().truncated, 2);
        assert_eq!(p.buffered(), 0);
        p.push(b"d1231AA\r");
        assert!(p.next_message().is_none());
        assert_eq!(p.stats().fd_frames, 1);
    }

    proptest! {
        #[test]
        fn never_panics_and_accounts_for_every_byte(
            data in proptest::collection::vec(any::<u8>(), 0..600),
            chunk in 1usize..64,
        ) {
            let mut p = SlcanParser::new();
            for c in data.chunks(chunk) {
                let mut rest = c;
                while !rest.is_empty() {
                    let n = p.push(rest);
                    rest = &rest[n..];
                    while p.next_message().is_some() {}
                    if n == 0 { break; }
                }
            }
            let s = p.stats();
            prop_assert_eq!(s.bytes_received, s.bytes_delivered + s.bytes_discarded + p.buffered() as u64);
            prop_assert!(p.buffered() < MAX_LINE);
            p.flush_partial();
            let s = p.stats();
            prop_assert_eq!(s.bytes_received, s.bytes_delivered + s.bytes_discarded);
        }

        #[test]
        fn resynchronises_on_cr_after_any_garbage(
            garbage in proptest::collection::vec(any::<u8>(), 0..200),
            id in 0u16..0x800,
            data in proptest::collection::vec(any::<u8>(), 0..=8),
        ) {
            let f = CanFrame::standard(id, &data).unwrap();
            let mut line = [0u8; MAX_LINE];
            let n = slcan::encode_frame(&f, &mut line).unwrap();
            let mut p = SlcanParser::new();
            p.push(&garbage);
            while p.next_message().is_some() {}
            // A CR ends whatever the garbage left open; the frame after it is found.
            p.push(b"\r");
            while p.next_message().is_some() {}
            p.push(&line[..n]);
            let mut got = None;
            while let Some(m) = p.next_message() {
                if let SlcanMessage::Frame { frame, .. } = m { got = Some(frame); }
            }
            prop_assert_eq!(got, Some(f));
        }

        #[test]
        fn every_encoded_frame_decodes_to_itself(
            ext in any::<bool>(), rtr in any::<bool>(), raw in any::<u32>(),
            data in proptest::collection::vec(any::<u8>(), 0..=8),
            ts in proptest::option::of(0u16..0xEA60),
        ) {
            let id = if ext { CanId::Extended(raw & 0x1FFF_FFFF) } else { CanId::Standard((raw & 0x7FF) as u16) };
            let f = if rtr { CanFrame::remote(id, data.len() as u8).unwrap() } else { CanFrame::new(id, &data).unwrap() };
            let msg = SlcanMessage::Frame { frame: f, timestamp: ts };
            let mut b = [0u8; MAX_LINE];
            let n = slcan::encode(&msg, &mut b).unwrap();
            let mut p = SlcanParser::new();
            p.push(&b[..n]);
            prop_assert_eq!(p.next_message(), Some(msg));
        }
    }
}
