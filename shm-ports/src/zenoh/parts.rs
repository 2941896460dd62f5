//! What every Zenoh port is made of: its 64-byte-aligned buffer, the copy of a (fragmented)
//! payload into it, and what it keeps open for as long as it lives.

use std::ptr::NonNull;

use zenoh::bytes::ZBytes;

use crate::common::{Line64, lines_for};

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
