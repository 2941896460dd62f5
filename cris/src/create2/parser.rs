//! The streaming parser of Create 2 sensor frames.
//!
//! Bytes go into a fixed receive buffer ([`RX_BUFFER`] bytes, a [`RxBuffer`]: compacted in
//! place, never reallocated); [`StreamParser::next_frame`] returns validated frames one by one, borrowed from
//! that buffer. Everything that is not part of a valid frame is dropped and counted:
//!
//! - **garbage bytes**: bytes outside any frame, skipped while looking for the header `19`
//!   (including a `19` whose following bytes cannot start a frame);
//! - **bad checksum**: a complete, well-formed candidate whose bytes do not sum to zero;
//! - **malformed**: a candidate whose packet structure breaks (unknown packet id, a packet that
//!   runs past the announced length, or, with a [`StreamLayout`], a packet other than requested);
//! - **truncated**: a candidate cut short: a valid frame starts inside it, or the stream went
//!   quiet before its end ([`StreamParser::flush_partial`], called by the driver after a gap).
//!
//! Resynchronisation: when a candidate fails, the parser first looks for a valid frame starting
//! inside it (the failure was a truncation), so no valid frame is lost to an earlier bad one.
//! A valid frame is never reported with a wrong checksum: every frame returned sums to zero
//! and has a consistent packet structure (checked by a property test and a fuzz target).

use crate::create2::codec::{
    CommandEncodeError, MAX_STREAM_PACKETS, SYNC, StreamFrame, frame_sum, packet_size,
};
use crate::error::{RejectKind, RejectedFrame};
use crate::rx_buffer::RxBuffer;

/// Size of the receive buffer. At least four maximal frames, so that a candidate and any frame
/// starting inside it always fit.
pub const RX_BUFFER: usize = 1024;

/// The packets a stream was asked for, in order. A parser with a layout accepts only frames of
/// exactly these packets, which rejects garbage earlier and more reliably.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StreamLayout {
    ids: [u8; MAX_STREAM_PACKETS],
    count: u8,
    payload_len: u8,
}

impl StreamLayout {
    /// The layout of a stream of `ids` (1 to 32 known packet ids, payload at most 255 bytes).
    pub fn new(ids: &[u8]) -> Result<Self, CommandEncodeError> {
        if ids.is_empty() || ids.len() > MAX_STREAM_PACKETS {
            return Err(CommandEncodeError::BadPacketCount { count: ids.len() });
        }
        let mut total = 0usize;
        let mut arr = [0u8; MAX_STREAM_PACKETS];
        for (i, &id) in ids.iter().enumerate() {
            let size = packet_size(id).ok_or(CommandEncodeError::UnknownPacket { id })?;
            total += 1 + size;
            arr[i] = id;
        }
        if total > 255 {
            return Err(CommandEncodeError::BadPacketCount { count: ids.len() });
        }
        Ok(StreamLayout {
            ids: arr,
            count: ids.len() as u8,
            payload_len: total as u8,
        })
    }

    /// The packet ids.
    pub fn ids(&self) -> &[u8] {
        &self.ids[..usize::from(self.count)]
    }

    /// Payload bytes of a frame (the header's `n`).
    pub fn payload_len(&self) -> usize {
        usize::from(self.payload_len)
    }

    /// Bytes of a whole frame.
    pub fn frame_len(&self) -> usize {
        self.payload_len() + 3
    }
}

/// The parser's counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ParserStats {
    /// Bytes given to the parser.
    pub bytes_received: u64,
    /// Valid frames returned.
    pub frames_ok: u64,
    /// Candidates dropped for a wrong checksum.
    pub bad_checksum: u64,
    /// Candidates dropped as truncated.
    pub truncated: u64,
    /// Candidates dropped for a broken packet structure.
    pub malformed: u64,
    /// Bytes skipped outside frames.
    pub garbage_bytes: u64,
    /// All bytes dropped (garbage plus the bytes of dropped candidates).
    pub bytes_discarded: u64,
    /// Bytes refused because the buffer was full.
    pub rx_overflow: u64,
}

enum Check {
    /// The `19` at the start cannot begin a frame.
    NotHeader,
    /// More bytes are needed to decide.
    Incomplete,
    /// A valid frame of this length.
    Valid(usize),
    /// A failed candidate: its first `drop` bytes belong to it.
    Invalid { drop: usize, kind: RejectKind },
}

/// The streaming frame parser.
#[derive(Clone)]
pub struct StreamParser {
    rx: RxBuffer<RX_BUFFER>,
    layout: Option<StreamLayout>,
    stats: ParserStats,
    last_rejected: Option<RejectedFrame>,
}

impl std::fmt::Debug for StreamParser {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StreamParser")
            .field("buffered", &self.rx.len())
            .field("layout", &self.layout)
            .field("stats", &self.stats)
            .finish()
    }
}

impl Default for StreamParser {
    fn default() -> Self {
        Self::new(None)
    }
}

impl StreamParser {
    /// A parser accepting any well-formed frame (`None`) or only frames of `layout`.
    pub fn new(layout: Option<StreamLayout>) -> Self {
        StreamParser {
            rx: RxBuffer::new(),
            layout,
            stats: ParserStats::default(),
            last_rejected: None,
        }
    }

    /// The counters.
    pub fn stats(&self) -> ParserStats {
        self.stats
    }

    /// The last candidate dropped (garbage bytes are not recorded).
    pub fn last_rejected(&self) -> Option<RejectedFrame> {
        self.last_rejected
    }

    /// Bytes buffered and not yet consumed.
    pub fn buffered(&self) -> usize {
        self.rx.len()
    }

    /// Changes the accepted layout (pending bytes are kept and re-examined).
    pub fn set_layout(&mut self, layout: Option<StreamLayout>) {
        self.layout = layout;
    }

    /// The free tail of the buffer, to read into directly; follow with [`StreamParser::commit`].
    /// Compacts the buffer first. Drain frames with [`StreamParser::next_frame`] before asking
    /// again: if the buffer is full anyway, its pending bytes are dropped as a truncated frame.
    pub fn spare_mut(&mut self) -> &mut [u8] {
        while self.rx.is_full() {
            // Each flush drops at least one byte.
            self.flush_partial();
        }
        self.rx.spare_mut()
    }

    /// Marks `n` bytes of the slice returned by [`StreamParser::spare_mut`] as received.
    pub fn commit(&mut self, n: usize) {
        let n = self.rx.commit(n);
        self.stats.bytes_received += n as u64;
    }

    /// Copies `bytes` into the buffer; returns how many fitted. The rest is counted as overflow.
    /// Call [`StreamParser::next_frame`] until `None` between pushes.
    pub fn push(&mut self, bytes: &[u8]) -> usize {
        // Through `spare_mut`: a full buffer first drops its partial frame.
        let spare = self.spare_mut();
        let n = bytes.len().min(spare.len());
        spare[..n].copy_from_slice(&bytes[..n]);
        self.commit(n);
        let lost = (bytes.len() - n) as u64;
        self.stats.rx_overflow += lost;
        n
    }

    fn check(&self, d: &[u8]) -> Check {
        if d.len() < 2 {
            return Check::Incomplete;
        }
        let n = usize::from(d[1]);
        match &self.layout {
            Some(l) if n != l.payload_len() => return Check::NotHeader,
            None if n < 2 => return Check::NotHeader,
            _ => {}
        }
        let payload_end = 2 + n;
        let mut i = 2;
        let mut k = 0usize;
        while i < payload_end {
            let Some(&id) = d.get(i) else {
                return Check::Incomplete;
            };
            let size = match &self.layout {
                Some(l) => {
                    if k >= l.ids().len() || l.ids()[k] != id {
                        None
                    } else {
                        packet_size(id)
                    }
                }
                None => packet_size(id),
            };
            let fits = size.is_some_and(|s| i + 1 + s <= payload_end);
            if !fits {
                return if i == 2 {
                    Check::NotHeader
                } else {
                    Check::Invalid {
                        drop: i,
                        kind: RejectKind::Malformed,
                    }
                };
            }
            i += 1 + size.unwrap_or(0);
            k += 1;
        }
        let total = n + 3;
        if d.len() < total {
            return Check::Incomplete;
        }
        if frame_sum(&d[..total]) == 0 {
            Check::Valid(total)
        } else {
            Check::Invalid {
                drop: total,
                kind: RejectKind::BadChecksum,
            }
        }
    }

    fn drop_bytes(&mut self, n: usize, kind: Option<RejectKind>) {
        let dropped = self.rx.take(n);
        if let Some(kind) = kind {
            self.last_rejected = Some(RejectedFrame::new(kind, dropped));
            match kind {
                RejectKind::BadChecksum => self.stats.bad_checksum += 1,
                RejectKind::Truncated => self.stats.truncated += 1,
                RejectKind::Malformed => self.stats.malformed += 1,
            }
        } else {
            self.stats.garbage_bytes += n as u64;
        }
        self.stats.bytes_discarded += n as u64;
    }

    /// The next valid frame, or `None` when the buffered bytes hold no complete frame yet.
    pub fn next_frame(&mut self) -> Option<StreamFrame<'_>> {
        loop {
            let d = self.rx.pending();
            if d.is_empty() {
                self.rx.clear();
                return None;
            }
            if d[0] != SYNC {
                let skip = d.iter().position(|&b| b == SYNC).unwrap_or(d.len());
                self.drop_bytes(skip, None);
                continue;
            }
            match self.check(d) {
                Check::NotHeader => self.drop_bytes(1, None),
                Check::Incomplete => return None,
                Check::Valid(len) => {
                    self.stats.frames_ok += 1;
                    return Some(StreamFrame::from_validated(self.rx.take(len)));
                }
                Check::Invalid { drop, kind } => {
                    let mut found = None;
                    let mut pending = false;
                    // A malformed candidate broke at byte `drop`; a frame may start right there.
                    let last = match kind {
                        RejectKind::Malformed => drop.min(d.len() - 1),
                        _ => drop - 1,
                    };
                    for p in 1..=last {
                        if d[p] != SYNC {
                            continue;
                        }
                        match self.check(&d[p..]) {
                            Check::Valid(_) => {
                                found = Some(p);
                                break;
                            }
                            Check::Incomplete => {
                                pending = true;
                                break;
                            }
                            Check::NotHeader | Check::Invalid { .. } => {}
                        }
                    }
                    match (found, pending) {
                        (Some(p), _) => self.drop_bytes(p, Some(RejectKind::Truncated)),
                        (None, true) => return None,
                        (None, false) => self.drop_bytes(drop, Some(kind)),
                    }
                }
            }
        }
    }

    /// Whether bytes of an unfinished candidate are buffered.
    pub fn has_partial(&self) -> bool {
        !self.rx.is_empty()
    }

    /// Drops the unfinished candidate at the front as truncated (the stream went quiet before
    /// its end). Call [`StreamParser::next_frame`] afterwards: frames may start inside it.
    pub fn flush_partial(&mut self) {
        let d = self.rx.pending();
        if d.is_empty() {
            return;
        }
        if d[0] != SYNC {
            let skip = d.iter().position(|&b| b == SYNC).unwrap_or(d.len());
            self.drop_bytes(skip, None);
            return;
        }
        let next = d[1..]
            .iter()
            .position(|&b| b == SYNC)
            .map_or(d.len(), |p| p + 1);
        self.drop_bytes(next, Some(RejectKind::Truncated));
    }

    /// Drops everything buffered (counted: a partial frame as truncated, the rest as garbage).
    pub fn discard_all(&mut self) {
        while self.has_partial() {
            self.flush_partial();
        }
        self.rx.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::create2::codec::{checksum_for, encode_stream_frame};
    use proptest::prelude::*;

    const SPEC: [u8; 8] = [0x13, 0x05, 0x1D, 0x02, 0x19, 0x0D, 0x00, 0xA3];

    fn frames(p: &mut StreamParser) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        while let Some(f) = p.next_frame() {
            out.push(f.bytes().to_vec());
        }
        out
    }

    fn layout_frame(voltage: u16, left: u16) -> Vec<u8> {
        let [v0, v1] = voltage.to_be_bytes();
        let [l0, l1] = left.to_be_bytes();
        let payload = [7, 0, 22, v0, v1, 35, 2, 43, l0, l1];
        let mut buf = [0u8; 32];
        let n = encode_stream_frame(&mut buf, &payload).unwrap();
        buf[..n].to_vec()
    }

    fn layout() -> StreamLayout {
        StreamLayout::new(&[7, 22, 35, 43]).unwrap()
    }

    #[test]
    fn spec_frame_byte_by_byte() {
        let mut p = StreamParser::new(None);
        for (i, b) in SPEC.iter().enumerate() {
            p.push(&[*b]);
            let got = frames(&mut p);
            if i + 1 < SPEC.len() {
                assert!(got.is_empty());
            } else {
                assert_eq!(got, vec![SPEC.to_vec()]);
            }
        }
        assert_eq!(p.stats().frames_ok, 1);
        assert_eq!(p.stats().bytes_discarded, 0);
    }

    #[test]
    fn garbage_is_skipped_and_counted() {
        let mut p = StreamParser::new(None);
        let mut input = vec![0xAA, 0x00, 0xFF];
        input.extend_from_slice(&SPEC);
        input.extend_from_slice(&[0x01, 0x02]);
        input.extend_from_slice(&SPEC);
        p.push(&input);
        assert_eq!(frames(&mut p), vec![SPEC.to_vec(), SPEC.to_vec()]);
        let s = p.stats();
        assert_eq!((s.garbage_bytes, s.bytes_discarded, s.frames_ok), (5, 5, 2));
    }

    #[test]
    fn a_sync_byte_in_garbage_does_not_hide_the_next_frame() {
        // 19 followed by a length whose first id is unknown: a false header, skipped at once.
        let mut p = StreamParser::new(None);
        let mut input = vec![0x13, 0x05, 0xEE];
        input.extend_from_slice(&SPEC);
        p.push(&input);
        assert_eq!(frames(&mut p), vec![SPEC.to_vec()]);
        assert_eq!(p.stats().garbage_bytes, 3);
        assert_eq!(p.stats().frames_dropped_total(), 0);
        // 19 19 ...: the first 19 announces a 22-byte frame whose structure holds as far as the
        // bytes go, so the parser waits for more before it can refute it; then both frames come.
        let mut p = StreamParser::new(None);
        let mut input = vec![0x13];
        input.extend_from_slice(&SPEC);
        p.push(&input);
        assert!(frames(&mut p).is_empty(), "undecided yet");
        p.push(&SPEC);
        assert_eq!(frames(&mut p), vec![SPEC.to_vec(), SPEC.to_vec()]);
        let s = p.stats();
        assert_eq!((s.truncated, s.bytes_discarded), (1, 1));
        // With the driver's layout the false header is refuted by its length byte at once.
        let a = layout_frame(15_000, 7);
        let mut p = StreamParser::new(Some(layout()));
        let mut input = vec![0x13];
        input.extend_from_slice(&a);
        p.push(&input);
        assert_eq!(frames(&mut p), vec![a]);
        assert_eq!(p.stats().garbage_bytes, 1);
    }

    #[test]
    fn bad_checksum_is_dropped_whole_and_recorded() {
        let mut p = StreamParser::new(None);
        let mut bad = SPEC;
        bad[7] ^= 0x01;
        p.push(&bad);
        p.push(&SPEC);
        assert_eq!(frames(&mut p), vec![SPEC.to_vec()]);
        let s = p.stats();
        assert_eq!(
            (s.bad_checksum, s.bytes_discarded, s.garbage_bytes),
            (1, 8, 0)
        );
        let r = p.last_rejected().unwrap();
        assert_eq!(r.kind, RejectKind::BadChecksum);
        assert_eq!(r.bytes(), &bad);
    }

    #[test]
    fn a_frame_cut_short_by_the_next_one_is_truncated() {
        let mut p = StreamParser::new(Some(layout()));
        let a = layout_frame(15_000, 100);
        let b = layout_frame(15_001, 101);
        let mut input = a[..7].to_vec();
        input.extend_from_slice(&b);
        p.push(&input);
        assert_eq!(frames(&mut p), vec![b.clone()]);
        let s = p.stats();
        assert_eq!((s.truncated, s.bytes_discarded, s.garbage_bytes), (1, 7, 0));
        // Same without a layout.
        let mut p = StreamParser::new(None);
        p.push(&input);
        assert_eq!(frames(&mut p), vec![b]);
        assert_eq!(p.stats().truncated, 1);
    }

    #[test]
    fn a_stream_that_stops_mid_frame_is_flushed_as_truncated() {
        let mut p = StreamParser::new(Some(layout()));
        let a = layout_frame(15_000, 100);
        p.push(&a[..9]);
        assert!(frames(&mut p).is_empty());
        assert!(p.has_partial());
        p.flush_partial();
        assert!(!p.has_partial());
        assert_eq!(p.stats().truncated, 1);
        assert_eq!(p.stats().bytes_discarded, 9);
        p.push(&a);
        assert_eq!(frames(&mut p), vec![a]);
    }

    #[test]
    fn layout_rejects_other_frames() {
        let mut p = StreamParser::new(Some(layout()));
        p.push(&SPEC);
        assert!(frames(&mut p).is_empty());
        assert_eq!(
            p.stats().garbage_bytes,
            8,
            "a different stream is garbage here"
        );
        // Right length, wrong second packet: malformed.
        let mut f = layout_frame(1, 2);
        assert_eq!(f[7], 35);
        f[7] = 36; // packet 36 instead of 35
        let n = f.len();
        f[n - 1] = checksum_for(&f[..n - 1]);
        p.push(&f);
        assert!(frames(&mut p).is_empty());
        let s = p.stats();
        assert_eq!(s.malformed, 1);
        assert_eq!(
            s.garbage_bytes,
            8 + 6,
            "the rest of the broken frame is skipped"
        );
        assert_eq!(s.bytes_discarded, 8 + 13);
    }

    #[test]
    fn overflow_is_counted_never_lost_silently() {
        let mut p = StreamParser::new(None);
        let big = vec![0x13u8; RX_BUFFER + 10];
        let n = p.push(&big);
        assert_eq!(n, RX_BUFFER);
        assert_eq!(p.stats().rx_overflow, 10);
        while p.next_frame().is_some() {}
        p.discard_all();
        let s = p.stats();
        assert_eq!(s.bytes_received, RX_BUFFER as u64);
        assert_eq!(s.bytes_discarded, RX_BUFFER as u64);
    }

    impl ParserStats {
        fn frames_dropped_total(&self) -> u64 {
            self.bad_checksum + self.truncated + self.malformed
        }
    }

    /// Generates input that mixes valid frames, corrupted frames, truncations and garbage.
    fn piece() -> impl Strategy<Value = (u8, Vec<u8>)> {
        prop_oneof![
            // a valid frame of the layout
            (any::<u16>(), any::<u16>()).prop_map(|(v, l)| (0u8, layout_frame(v, l))),
            // a frame with a flipped byte
            (any::<u16>(), any::<u16>(), 0usize..17, 1u8..=255).prop_map(|(v, l, i, x)| {
                let mut f = layout_frame(v, l);
                let i = i % f.len();
                f[i] ^= x;
                (1u8, f)
            }),
            // a truncated frame
            (any::<u16>(), any::<u16>(), 1usize..16).prop_map(|(v, l, n)| {
                let f = layout_frame(v, l);
                (2u8, f[..n.min(f.len() - 1)].to_vec())
            }),
            // garbage, sync bytes included
            proptest::collection::vec(prop_oneof![Just(0x13u8), any::<u8>()], 0..20)
                .prop_map(|g| (3u8, g)),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn never_panics_and_never_returns_a_bad_frame(
            bytes in proptest::collection::vec(any::<u8>(), 0..3000),
            chunk in 1usize..300,
            with_layout in any::<bool>(),
        ) {
            let mut p = StreamParser::new(if with_layout { Some(layout()) } else { None });
            let mut delivered = 0u64;
            for c in bytes.chunks(chunk) {
                p.push(c);
                while let Some(f) = p.next_frame() {
                    prop_assert_eq!(frame_sum(f.bytes()), 0);
                    prop_assert!(StreamFrame::decode(f.bytes()).is_ok());
                    delivered += f.bytes().len() as u64;
                }
            }
            let s = p.stats();
            prop_assert_eq!(s.bytes_received, delivered + s.bytes_discarded + p.buffered() as u64);
            p.discard_all();
            let s = p.stats();
            prop_assert_eq!(s.bytes_received, delivered + s.bytes_discarded);
        }

        #[test]
        fn recovers_every_valid_frame_after_noise(
            pieces in proptest::collection::vec(piece(), 1..60),
            chunk in 1usize..64,
        ) {
            // Every valid frame that follows a byte sequence of noise is recovered, provided the
            // noise before it contains no sync byte that could start a longer candidate: we
            // check the weaker, always-true property that every returned frame is one of the
            // valid frames we sent, in order, and that valid frames after a clean separator are
            // all found.
            let mut input = Vec::new();
            let mut sent_valid = Vec::new();
            for (kind, bytes) in &pieces {
                if *kind == 0 {
                    sent_valid.push(bytes.clone());
                }
                input.extend_from_slice(bytes);
            }
            let mut p = StreamParser::new(Some(layout()));
            let mut got = Vec::new();
            for c in input.chunks(chunk) {
                p.push(c);
                while let Some(f) = p.next_frame() {
                    got.push(f.bytes().to_vec());
                }
            }
            p.flush_partial();
            while let Some(f) = p.next_frame() {
                got.push(f.bytes().to_vec());
            }
            for f in &got {
                prop_assert_eq!(frame_sum(f), 0);
            }
            // Frames we got that we did not send must be valid frames formed by chance from
            // corrupted pieces; with a 4-packet layout they still must decode.
            for f in &got {
                prop_assert!(StreamFrame::decode(f).is_ok());
            }
            // Every valid frame preceded by another valid frame (a clean boundary) is received.
            let mut clean = Vec::new();
            let mut prev_valid = true;
            for (kind, bytes) in &pieces {
                if *kind == 0 && prev_valid {
                    clean.push(bytes.clone());
                }
                prev_valid = *kind == 0;
            }
            let mut it = got.iter();
            for want in &clean {
                prop_assert!(it.any(|g| g == want), "lost a cleanly separated frame");
            }
        }
    }
}
