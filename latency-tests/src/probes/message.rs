//! What a probe sends: one `int` or a million, keyed by sender and round, over a data or an
//! event port or as a service call; and the properties that choose it.

use rt_executor::ServiceMethod;
use rt_executor::port::ServiceDecl;

/// Elements of the large payload.
pub const MILLION: usize = 1_000_000;

/// Largest sender index a key can carry.
pub const MAX_SENDER_INDEX: u32 = 255;

const ROUND_BITS: u32 = 23;
const ROUND_MASK: u64 = (1 << ROUND_BITS) - 1;

/// The key of the message of sender `index` in `round`: `index << 23 | round mod 2^23`
/// (non-negative; unique within any 2^23 consecutive rounds).
#[inline]
pub fn key(index: u32, round: u64) -> i32 {
    let v = (u64::from(index.min(MAX_SENDER_INDEX)) << ROUND_BITS) | (round & ROUND_MASK);
    v as i32
}

/// The sender index and round (mod 2^23) of a key.
#[inline]
pub fn split_key(key: i32) -> (u32, u32) {
    let v = key as u32;
    (v >> ROUND_BITS, v & ROUND_MASK as u32)
}

/// `LatencyProbe.probe(int)`: a non-blocking call without result (OPRoS: a non-blocking call
/// returns no value); the caller polls the call until the provider has answered it.
pub struct Probe;

impl ServiceMethod for Probe {
    const NAME: &'static str = "probe";
    type Request = i32;
    type Response = ();
    const BLOCKING: bool = false;
}

/// `LatencyProbeBig.probe(std::vector<int>)`: as [`Probe`], with a million ints.
pub struct ProbeBig;

impl ServiceMethod for ProbeBig {
    const NAME: &'static str = "probe";
    type Request = [i32];
    type Response = ();
    const BLOCKING: bool = false;
    const MAX_LEN: usize = MILLION;
}

/// The `LatencyProbe` service port type (one int).
pub fn probe_service(port: &str) -> ServiceDecl {
    ServiceDecl::new(port, "LatencyProbe").method::<Probe>()
}

/// The `LatencyProbeBig` service port type (a million ints).
pub fn probe_big_service(port: &str) -> ServiceDecl {
    ServiceDecl::new(port, "LatencyProbeBig").method::<ProbeBig>()
}

/// Port kind under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Data ports.
    Data,
    /// Event ports.
    Event,
    /// Service ports.
    Service,
}

impl Kind {
    pub(crate) fn parse(s: &str) -> Option<Kind> {
        match s {
            "data" => Some(Kind::Data),
            "event" => Some(Kind::Event),
            "service" => Some(Kind::Service),
            _ => None,
        }
    }

    /// The property value.
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Data => "data",
            Kind::Event => "event",
            Kind::Service => "service",
        }
    }
}

/// Payload size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Payload {
    /// One `i32`.
    Int,
    /// [`MILLION`] `i32`s.
    Million,
}

impl Payload {
    pub(crate) fn parse(s: &str) -> Option<Payload> {
        match s {
            "int" => Some(Payload::Int),
            "1M" => Some(Payload::Million),
            _ => None,
        }
    }

    /// The property value.
    pub fn as_str(self) -> &'static str {
        match self {
            Payload::Int => "int",
            Payload::Million => "1M",
        }
    }
}

/// How a sender fills a million-int message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fill {
    /// Written in place in a loaned buffer.
    ZeroCopy,
    /// Copied in from the sender's own `Vec`.
    CopyIn,
}

impl Fill {
    pub(crate) fn parse(s: &str) -> Option<Fill> {
        match s {
            "zero-copy" => Some(Fill::ZeroCopy),
            "copy-in" => Some(Fill::CopyIn),
            _ => None,
        }
    }

    /// The property value.
    pub fn as_str(self) -> &'static str {
        match self {
            Fill::ZeroCopy => "zero-copy",
            Fill::CopyIn => "copy-in",
        }
    }
}

/// Writes the million-int message of `key` into `dst`: element 0 is the key, element `i` is `i`
/// for every other `i` — every element of the 4 MB is written.
#[inline]
pub fn fill_million(dst: &mut [std::mem::MaybeUninit<i32>], key: i32) {
    for (i, d) in dst.iter_mut().enumerate() {
        d.write(i as i32);
    }
    if let Some(first) = dst.first_mut() {
        first.write(key);
    }
}

/// As [`fill_million`], into initialised memory (the sender's own vector).
#[inline]
pub fn fill_million_init(dst: &mut [i32], key: i32) {
    for (i, d) in dst.iter_mut().enumerate() {
        *d = i as i32;
    }
    if let Some(first) = dst.first_mut() {
        *first = key;
    }
}

/// The wrapping sum of a message's elements (the receiver reads every element).
#[inline]
pub fn checksum(s: &[i32]) -> i32 {
    s.iter().fold(0i32, |a, &v| a.wrapping_add(v))
}

/// The wrapping sum of the native-endian `i32`s of `bytes` (a message received as bytes).
#[inline]
pub fn checksum_bytes(bytes: &[u8]) -> i32 {
    bytes.chunks_exact(4).fold(0i32, |a, b| {
        a.wrapping_add(i32::from_ne_bytes([b[0], b[1], b[2], b[3]]))
    })
}

/// The checksum of the message [`fill_million`] writes for `key` (`len` = [`MILLION`]).
#[inline]
pub fn expected_checksum(key: i32, len: usize) -> i32 {
    // key + (1 + 2 + ... + len-1), wrapping as the receiver's sum does.
    let n = len as u64;
    let tail = (n.saturating_sub(1) * n / 2) as u32 as i32;
    key.wrapping_add(tail)
}

/// Elements of one message of `payload`.
pub(crate) fn max_len(payload: Payload) -> usize {
    match payload {
        Payload::Int => 1,
        Payload::Million => MILLION,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        for (i, r) in [
            (0u32, 0u64),
            (9, 12_345),
            (255, (1 << 23) - 1),
            (3, 1 << 23),
        ] {
            let k = key(i, r);
            assert!(k >= 0);
            assert_eq!(split_key(k), (i, (r & ROUND_MASK) as u32));
        }
        assert_ne!(key(1, 7), key(2, 7));
        assert_ne!(key(1, 7), key(1, 8));
    }

    #[test]
    fn a_filled_message_checks_out_and_a_changed_one_does_not() {
        let mut s = vec![-1i32; MILLION];
        fill_million_init(&mut s, key(3, 77));
        assert_eq!(s[0], key(3, 77));
        assert_eq!(s[MILLION - 1], MILLION as i32 - 1);
        assert_eq!(checksum(&s), expected_checksum(key(3, 77), MILLION));
        let bytes: Vec<u8> = s.iter().flat_map(|x| x.to_ne_bytes()).collect();
        assert_eq!(
            checksum_bytes(&bytes),
            expected_checksum(key(3, 77), MILLION)
        );
        s[500_000] += 1;
        assert_ne!(checksum(&s), expected_checksum(key(3, 77), MILLION));
        let mut u = vec![std::mem::MaybeUninit::new(0i32); 4];
        fill_million(&mut u, 9);
    }
}
