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
}
