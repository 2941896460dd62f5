//! The Zenoh backend (other hosts; the `remote` feature): [`ZenohPorts`] implements
//! `rt_executor::port::PortProvider` over one Zenoh session per process, in peer mode, with
//! explicit endpoints and no scouting.
//!
//! | port | Zenoh |
//! |---|---|
//! | data/event output `c.p` | a publisher on `opros/<app>/p/<c>/<p>`; a liveliness token with its type |
//! | data/event input | a subscriber on the key of every connected output; the policy merges them |
//! | provided service `c.p` | a queryable on `opros/<app>/s/<c>/<p>` |
//! | required service | a querier on its provider's key; one query per call |
//! | the engine | a liveliness token `opros/<app>/n/<node>` (what the run report lists as peers) |
//!
//! Keys are scoped by the application name, which every host of a run agrees on (the
//! crate README). Types are checked at connect: each port declares a liveliness token carrying its
//! type name and layout, and opening a port looks up the tokens of the ports it connects to; a
//! different type fails with [`PortOpenError::Incompatible`] naming both ports and both types.
//! A peer that appears later with another type is reported (`tracing` error, and
//! [`ZenohStats::incompatible_peers`]); every sample and request also carries a hash of its
//! type, and one of another type is refused and counted as malformed.
//!
//! Zenoh allocates for every message; the realtime hot-path rules (no allocation, no lock, no
//! system call when polling) are those of the same-host iceoryx2 ports. What this backend
//! guarantees: a receive copies into a buffer allocated at open and allocates nothing on the
//! reader's thread.

pub(crate) mod client;
pub(crate) mod dispatch;
pub(crate) mod open;
pub(crate) mod ports;
pub(crate) mod publisher;
pub(crate) mod server;
pub(crate) mod subscriber;
pub(crate) mod wire;

use std::ptr::NonNull;

use zenoh::bytes::ZBytes;

use crate::common::{Line64, lines_for};
pub use dispatch::ZenohThreadStats;
pub use ports::{PeerNode, ZenohPorts, ZenohPortsBuilder, ZenohPortsError, ZenohStats};

/// What a port's buffer holds from the start; larger payloads grow it once, up to the port's
/// maximum (so that a port declared for 16 M elements does not take its maximum up front).
pub(crate) const INITIAL_BUFFER: usize = 64 * 1024;

/// A 64-byte-aligned buffer of at least the requested bytes.
pub(crate) struct AlignedBuf {
    lines: Vec<Line64>,
}

impl AlignedBuf {
    pub(crate) fn new(bytes: usize) -> AlignedBuf {
        AlignedBuf {
            lines: vec![Line64([0; 64]); lines_for(bytes)],
        }
    }

    /// A buffer for payloads of up to `max` bytes, of [`INITIAL_BUFFER`] at first.
    pub(crate) fn up_to(max: usize) -> AlignedBuf {
        AlignedBuf::new(max.min(INITIAL_BUFFER))
    }

    /// Makes room for `bytes` (at most `max`): grows to the next power of two, once per
    /// doubling; returns whether it has room.
    pub(crate) fn reserve(&mut self, bytes: usize, max: usize) -> bool {
        if bytes <= self.capacity() {
            return true;
        }
        if bytes > max.max(self.capacity()) {
            return false;
        }
        let want = bytes.next_power_of_two().min(max.max(bytes));
        *self = AlignedBuf::new(want);
        true
    }

    pub(crate) fn capacity(&self) -> usize {
        self.lines.len() * 64
    }

    pub(crate) fn ptr(&mut self) -> NonNull<u8> {
        NonNull::from(self.bytes_mut()).cast::<u8>()
    }

    pub(crate) fn bytes(&self) -> &[u8] {
        // SAFETY: `Line64` is 64 plain bytes without padding; the vector holds `lines.len()`
        // initialised lines, contiguous, borrowed for the lifetime of `&self`.
        unsafe { std::slice::from_raw_parts(self.lines.as_ptr().cast::<u8>(), self.capacity()) }
    }

    pub(crate) fn bytes_mut(&mut self) -> &mut [u8] {
        let n = self.capacity();
        // SAFETY: as in `bytes`, borrowed mutably (exclusively) for the lifetime of `&mut self`;
        // every byte pattern is a valid `u8`.
        unsafe { std::slice::from_raw_parts_mut(self.lines.as_mut_ptr().cast::<u8>(), n) }
    }
}

/// Copies a payload (which may arrive in fragments) to the start of `dst`, which holds at least
/// its length; returns the length.
pub(crate) fn copy_payload(src: &ZBytes, dst: &mut [u8]) -> usize {
    let mut at = 0;
    for s in src.slices() {
        dst[at..at + s.len()].copy_from_slice(s);
        at += s.len();
    }
    at
}

/// What a port keeps open for as long as it lives: its liveliness token (its type, for the
/// peers), the watch on its peers' tokens, and the session.
pub(crate) struct Keep {
    _token: zenoh::liveliness::LivelinessToken,
    _watch: Vec<zenoh::pubsub::Subscriber<()>>,
    _session: zenoh::Session,
}

impl Keep {
    pub(crate) fn new(
        token: zenoh::liveliness::LivelinessToken,
        watch: Vec<zenoh::pubsub::Subscriber<()>>,
        session: zenoh::Session,
    ) -> Keep {
        Keep {
            _token: token,
            _watch: watch,
            _session: session,
        }
    }
}
