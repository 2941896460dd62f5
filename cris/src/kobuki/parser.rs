//! The streaming parser of Kobuki packets.
//!
//! Bytes go into a fixed receive buffer ([`RX_BUFFER`] bytes, an [`RxBuffer`]);
//! [`PacketParser::next_packet`] returns validated packets one by one, borrowed from it.
//! Everything that is not part of a valid packet is dropped and counted, as the Create 2's
//! stream parser does:
//!
//! - **garbage bytes**: bytes outside any packet, skipped while looking for `AA 55` (including
//!   an `AA 55` whose length byte is below 3, which cannot start a packet);
//! - **bad checksum**: a complete candidate whose sub-payloads tile its payload but whose XOR
//!   is not zero;
//! - **malformed**: a candidate whose sub-payload lengths do not add up to its length;
//! - **truncated**: a candidate cut short: a valid packet starts inside it, or the stream went
//!   quiet before its end ([`PacketParser::flush_partial`]).
//!
//! Every byte received is delivered in a packet, discarded or still buffered (checked by a
//! property test). A packet returned always has a zero XOR and sub-payloads that tile it.

use crate::error::{RejectKind, RejectedFrame};
use crate::kobuki::codec::{HEADER, MIN_PAYLOAD, sub_payloads_tile, xor};
use crate::rx_buffer::RxBuffer;

/// Size of the receive buffer (about four of the longest packets).
pub const RX_BUFFER: usize = 1024;

/// The parser's counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PacketParserStats {
    /// Bytes given to the parser.
    pub bytes_received: u64,
    /// Valid packets returned.
    pub packets_ok: u64,
    /// Candidates dropped for a wrong checksum.
    pub bad_checksum: u64,
    /// Candidates dropped as truncated.
    pub truncated: u64,
    /// Candidates dropped for sub-payloads that do not tile the payload.
    pub malformed: u64,
    /// Bytes skipped outside packets.
    pub garbage_bytes: u64,
    /// All bytes dropped (garbage plus the bytes of dropped candidates).
    pub bytes_discarded: u64,
    /// Bytes refused because the buffer was full.
    pub rx_overflow: u64,
}

enum Check {
    /// The bytes at the start cannot begin a packet.
    NotHeader,
    /// More bytes are needed to decide.
    Incomplete,
    /// A valid packet of this length.
    Valid(usize),
    /// A failed candidate of this length.
    Invalid { len: usize, kind: RejectKind },
}

fn check(d: &[u8]) -> Check {
    match d {
        [] | [_] => return Check::Incomplete,
        [a, b, ..] if [*a, *b] != HEADER => return Check::NotHeader,
        [_, _] => return Check::Incomplete,
        _ => {}
    }
    let n = usize::from(d[2]);
    if n < MIN_PAYLOAD {
        return Check::NotHeader;
    }
    let total = n + 4;
    if d.len() < total {
        return Check::Incomplete;
    }
    if !sub_payloads_tile(&d[3..3 + n]) {
        return Check::Invalid {
            len: total,
            kind: RejectKind::Malformed,
        };
    }
    if xor(&d[2..total]) == 0 {
        Check::Valid(total)
    } else {
        Check::Invalid {
            len: total,
            kind: RejectKind::BadChecksum,
        }
    }
}

/// A validated packet, borrowed from the parser's buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Packet<'a> {
    bytes: &'a [u8],
}

impl<'a> Packet<'a> {
    /// The whole packet, headers and checksum included.
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// The payload (the sub-payloads).
    pub fn payload(&self) -> &'a [u8] {
        &self.bytes[3..self.bytes.len() - 1]
    }
}

/// The streaming packet parser (see the [module documentation](self)).
#[derive(Clone, Default)]
pub struct PacketParser {
    rx: RxBuffer<RX_BUFFER>,
    stats: PacketParserStats,
    last_rejected: Option<RejectedFrame>,
}

impl std::fmt::Debug for PacketParser {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PacketParser")
            .field("buffered", &self.rx.len())
            .field("stats", &self.stats)
            .finish()
    }
}

impl PacketParser {
    /// An empty parser.
    pub fn new() -> Self {
        PacketParser::default()
    }

    /// The counters.
    pub fn stats(&self) -> PacketParserStats {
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

    /// The free tail of the buffer, to read into directly; follow with [`PacketParser::commit`].
    /// Drain packets with [`PacketParser::next_packet`] before asking again: if the buffer is
    /// full anyway, its pending bytes are dropped as a truncated packet.
    pub fn spare_mut(&mut self) -> &mut [u8] {
        while self.rx.is_full() {
            // Each flush drops at least one byte.
            self.flush_partial();
        }
        self.rx.spare_mut()
    }

    /// Marks `n` bytes of the slice of [`PacketParser::spare_mut`] as received.
    pub fn commit(&mut self, n: usize) {
        let n = self.rx.commit(n);
        self.stats.bytes_received += n as u64;
    }

    /// Copies `bytes` into the buffer; returns how many fitted (the rest is counted as
    /// overflow). Call [`PacketParser::next_packet`] until `None` between pushes.
    pub fn push(&mut self, bytes: &[u8]) -> usize {
        let spare = self.spare_mut();
        let n = bytes.len().min(spare.len());
        spare[..n].copy_from_slice(&bytes[..n]);
        self.commit(n);
        self.stats.rx_overflow += (bytes.len() - n) as u64;
        n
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

    /// The next valid packet, or `None` when the buffered bytes hold no complete packet yet.
    pub fn next_packet(&mut self) -> Option<Packet<'_>> {
        loop {
            let d = self.rx.pending();
            if d.is_empty() {
                self.rx.clear();
                return None;
            }
            if d[0] != HEADER[0] {
                let skip = d.iter().position(|&b| b == HEADER[0]).unwrap_or(d.len());
                self.drop_bytes(skip, None);
                continue;
            }
            match check(d) {
                Check::NotHeader => self.drop_bytes(1, None),
                Check::Incomplete => return None,
                Check::Valid(len) => {
                    self.stats.packets_ok += 1;
                    return Some(Packet {
                        bytes: self.rx.take(len),
                    });
                }
                Check::Invalid { len, kind } => {
                    // A packet may start inside the failed candidate: it was cut short.
                    // Two packets cut in a row: the first is dropped up to the second, which
                    // then fails (and is counted) on its own.
                    let mut found = None;
                    let mut pending = false;
                    let mut first_cut = None;
                    for p in 1..len {
                        if d[p] != HEADER[0] {
                            continue;
                        }
                        match check(&d[p..]) {
                            Check::Valid(_) => {
                                found = Some(first_cut.unwrap_or(p));
                                break;
                            }
                            Check::Incomplete => {
                                pending = true;
                                break;
                            }
                            Check::Invalid { .. } => {
                                first_cut.get_or_insert(p);
                            }
                            Check::NotHeader => {}
                        }
                    }
                    match (found, pending) {
                        (Some(p), _) => self.drop_bytes(p, Some(RejectKind::Truncated)),
                        (None, true) => return None,
                        (None, false) => self.drop_bytes(len, Some(kind)),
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
    /// its end). Call [`PacketParser::next_packet`] afterwards: packets may start inside it.
    pub fn flush_partial(&mut self) {
        let d = self.rx.pending();
        if d.is_empty() {
            return;
        }
        if d[0] != HEADER[0] {
            let skip = d.iter().position(|&b| b == HEADER[0]).unwrap_or(d.len());
            self.drop_bytes(skip, None);
            return;
        }
        let next = d[1..]
            .iter()
            .position(|&b| b == HEADER[0])
            .map_or(d.len(), |p| p + 1);
        self.drop_bytes(next, Some(RejectKind::Truncated));
    }

    /// Drops everything buffered (counted: a partial packet as truncated, the rest as garbage).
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
    use crate::kobuki::codec::{encode_base_control, encode_packet};
    use proptest::prelude::*;

    fn packets(p: &mut PacketParser) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        while let Some(f) = p.next_packet() {
            out.push(f.bytes().to_vec());
        }
        out
    }

    const STOP: [u8; 10] = [0xAA, 0x55, 0x06, 0x01, 0x04, 0x00, 0x00, 0x00, 0x00, 0x03];

    #[test]
    fn a_packet_byte_by_byte_and_garbage_around_it() {
        let mut p = PacketParser::new();
        for (i, b) in STOP.iter().enumerate() {
            p.push(&[*b]);
            let got = packets(&mut p);
            assert_eq!(got.is_empty(), i + 1 < STOP.len());
        }
        let mut input = vec![0x00, 0xAA, 0x00, 0x55];
        input.extend_from_slice(&STOP);
        input.extend_from_slice(&[0xAA, 0x55, 0x01]);
        input.extend_from_slice(&STOP);
        p.push(&input);
        assert_eq!(packets(&mut p), vec![STOP.to_vec(), STOP.to_vec()]);
        let s = p.stats();
        assert_eq!(
            (s.packets_ok, s.garbage_bytes, s.bytes_discarded),
            (3, 7, 7)
        );
        assert_eq!(p.buffered(), 0);
    }

    #[test]
    fn bad_checksum_malformed_and_truncated_are_told_apart() {
        let mut p = PacketParser::new();
        let mut bad = STOP;
        bad[9] ^= 1;
        p.push(&bad);
        p.push(&STOP);
        assert_eq!(packets(&mut p), vec![STOP.to_vec()]);
        assert_eq!(p.stats().bad_checksum, 1);
        assert_eq!(p.last_rejected().unwrap().bytes(), &bad);
        // A sub-payload claiming 5 bytes in a 6-byte payload: lengths do not tile.
        let mut wrong = STOP;
        wrong[4] = 5;
        wrong[9] = xor(&wrong[2..9]);
        p.push(&wrong);
        p.push(&STOP);
        assert_eq!(packets(&mut p), vec![STOP.to_vec()]);
        assert_eq!(p.stats().malformed, 1);
        // Cut after 6 bytes, a new packet right behind: truncated.
        p.push(&STOP[..6]);
        p.push(&encode_base_control(100, 0));
        assert_eq!(packets(&mut p), vec![encode_base_control(100, 0).to_vec()]);
        assert_eq!(p.stats().truncated, 1);
        // Cut and then silence: flushed as truncated.
        p.push(&STOP[..4]);
        assert!(packets(&mut p).is_empty());
        p.flush_partial();
        assert!(packets(&mut p).is_empty());
        let s = p.stats();
        assert_eq!(s.truncated, 2);
        assert_eq!(s.bytes_received, s.bytes_discarded + 10 * s.packets_ok);
    }

    proptest! {
        #[test]
        fn every_byte_is_accounted_for_and_no_bad_packet_is_returned(
            chunks in proptest::collection::vec(
                prop_oneof![
                    proptest::collection::vec(any::<u8>(), 0..40),
                    (any::<i16>(), any::<i16>()).prop_map(|(s, r)| encode_base_control(s, r).to_vec()),
                    proptest::collection::vec(any::<u8>(), 3..60).prop_map(|mut body| {
                        // A well-formed packet of one sub-payload of random data.
                        let n = body.len() - 2;
                        body[0] = 7;
                        body[1] = n as u8;
                        let mut out = vec![0u8; body.len() + 4];
                        let len = encode_packet(&body, &mut out).unwrap();
                        out.truncate(len);
                        out
                    }),
                ],
                0..20,
            ),
            cut in any::<bool>(),
        ) {
            let mut p = PacketParser::new();
            let mut delivered = 0u64;
            for c in &chunks {
                p.push(c);
                while let Some(pkt) = p.next_packet() {
                    let b = pkt.bytes();
                    prop_assert_eq!(&b[..2], &HEADER);
                    prop_assert_eq!(xor(&b[2..]), 0);
                    prop_assert!(sub_payloads_tile(pkt.payload()));
                    delivered += b.len() as u64;
                }
            }
            if cut {
                p.discard_all();
            }
            let s = p.stats();
            prop_assert_eq!(
                s.bytes_received,
                delivered + s.bytes_discarded + p.buffered() as u64
            );
        }
    }
}
