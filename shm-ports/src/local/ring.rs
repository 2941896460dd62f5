//! The two lock-free building blocks of the in-process ports: [`Lines`], a zeroed block of
//! 64-byte lines allocated once at open time, and [`Ring`], a bounded single-producer,
//! single-consumer queue of `u32` indices whose producer drops the oldest entry when it is full.
//!
//! # The ring protocol
//!
//! `head` and `tail` are 64-bit counters that only grow (no ABA); the entry at position `p` lives
//! in `slots[p % cap]`. Only the producer writes `tail` and the slots; both ends advance `head`,
//! always by a compare-and-swap from the value they read:
//!
//! * **push** (producer): if `tail - head < cap`, write `slots[tail % cap]`, then publish
//!   `tail + 1` (release). Otherwise the ring is full: read the oldest entry `slots[head % cap]`
//!   and CAS `head` to `head + 1`; on success that entry is dropped (returned to the caller, who
//!   owns it now), and the push is retried.
//! * **pop** (consumer): read `tail` (acquire), and if `head < tail` read `slots[head % cap]` and
//!   CAS `head` to `head + 1`; on success the entry is the consumer's, else retry.
//!
//! An entry is owned by exactly one side: whoever wins the CAS that moves `head` past it. The
//! producer writes the slot of position `t` only when `t < head + cap`, so it never writes a
//! slot whose position a consumer may still win; a consumer that read a slot the producer then
//! reused loses its CAS (the producer moved `head` first) and discards what it read. Every slot
//! is an atomic, so a read that loses is never a data race.

use std::alloc::Layout;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use crate::common::{LINE, Line64};

/// A block of `count` zeroed 64-byte lines, allocated once (`alloc_zeroed`: large blocks are
/// mapped lazily by the kernel and faulted in by `mlockall` or the first write) and freed on drop.
pub(crate) struct Lines {
    base: NonNull<Line64>,
    count: usize,
}

// SAFETY: `Lines` is a plain block of bytes; who may write which part when is decided by the
// protocols of its users (sample reference counts, call slot states), which order every write
// before the reads it publishes with release/acquire atomics.
unsafe impl Send for Lines {}
// SAFETY: as above; `Lines` itself only hands out raw pointers.
unsafe impl Sync for Lines {}

impl Lines {
    /// `count` lines (at least one), or an error saying how much could not be allocated.
    pub(crate) fn new(count: usize) -> Result<Lines, String> {
        let count = count.max(1);
        let layout = count
            .checked_mul(LINE)
            .and_then(|b| Layout::from_size_align(b, LINE).ok())
            .ok_or_else(|| format!("{count} lines of 64 bytes do not fit in memory"))?;
        // SAFETY: the layout has a non-zero size (count >= 1).
        let p = unsafe { std::alloc::alloc_zeroed(layout) };
        let base = NonNull::new(p.cast::<Line64>())
            .ok_or_else(|| format!("cannot allocate {} bytes", layout.size()))?;
        Ok(Lines { base, count })
    }

    /// The start of line `i` (`i < count`).
    #[inline]
    pub(crate) fn line(&self, i: usize) -> NonNull<u8> {
        debug_assert!(i < self.count);
        // SAFETY: `i < count`, so the offset stays inside the allocation.
        unsafe { self.base.add(i.min(self.count - 1)).cast::<u8>() }
    }
}

impl Drop for Lines {
    fn drop(&mut self) {
        let layout = Layout::from_size_align(self.count * LINE, LINE).expect("checked at creation");
        // SAFETY: allocated in `new` with this very layout; nobody holds a pointer into it any
        // more (every user keeps the block alive through an `Arc` for as long as it points in).
        unsafe { std::alloc::dealloc(self.base.as_ptr().cast::<u8>(), layout) };
    }
}

/// A counter on a cache line of its own (head and tail are written by different threads).
#[repr(align(64))]
struct Padded(AtomicU64);

/// A bounded SPSC ring of `u32` entries; a full push drops the oldest (see the module docs).
pub(crate) struct Ring {
    head: Padded,
    tail: Padded,
    slots: Box<[AtomicU32]>,
    cap: u64,
}

impl Ring {
    /// A ring of `cap` entries (at least one).
    pub(crate) fn new(cap: usize) -> Ring {
        let cap = cap.max(1);
        Ring {
            head: Padded(AtomicU64::new(0)),
            tail: Padded(AtomicU64::new(0)),
            slots: (0..cap).map(|_| AtomicU32::new(0)).collect(),
            cap: cap as u64,
        }
    }

    #[inline]
    fn slot(&self, pos: u64) -> &AtomicU32 {
        &self.slots[(pos % self.cap) as usize]
    }

    /// Appends `v` (producer only). Returns the entry dropped to make room, if the ring was full.
    #[inline]
    pub(crate) fn push(&self, v: u32) -> Option<u32> {
        let t = self.tail.0.load(Ordering::Relaxed);
        let mut dropped = None;
        loop {
            let h = self.head.0.load(Ordering::Acquire);
            if t - h < self.cap {
                self.slot(t).store(v, Ordering::Relaxed);
                self.tail.0.store(t + 1, Ordering::Release);
                return dropped;
            }
            // Full: take the oldest entry away from the consumer (or lose to its pop).
            let old = self.slot(h).load(Ordering::Relaxed);
            if self
                .head
                .0
                .compare_exchange(h, h + 1, Ordering::AcqRel, Ordering::Acquire)
                .is_ok()
            {
                // At most one drop per push: after it, `t - head < cap`.
                dropped = Some(old);
            }
        }
    }

    /// Takes the oldest entry (consumer only).
    #[inline]
    pub(crate) fn pop(&self) -> Option<u32> {
        loop {
            let h = self.head.0.load(Ordering::Acquire);
            let t = self.tail.0.load(Ordering::Acquire);
            if h >= t {
                return None;
            }
            let v = self.slot(h).load(Ordering::Relaxed);
            if self
                .head
                .0
                .compare_exchange(h, h + 1, Ordering::AcqRel, Ordering::Acquire)
                .is_ok()
            {
                return Some(v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn ring_keeps_order_and_drops_the_oldest_when_full() {
        let r = Ring::new(3);
        assert_eq!(r.pop(), None);
        for v in 0..3 {
            assert_eq!(r.push(v), None);
        }
        assert_eq!(r.push(3), Some(0));
        assert_eq!(r.push(4), Some(1));
        assert_eq!(
            (r.pop(), r.pop(), r.pop(), r.pop()),
            (Some(2), Some(3), Some(4), None)
        );
        let one = Ring::new(1);
        assert_eq!(one.push(7), None);
        assert_eq!(one.push(8), Some(7));
        assert_eq!(one.pop(), Some(8));
    }

    /// A producer pushing 0..N into a small ring while a consumer pops: every entry is either
    /// popped or dropped, exactly once, and the consumer sees increasing entries.
    #[test]
    fn ring_stress_every_entry_is_popped_or_dropped_once() {
        const N: u32 = 200_000;
        for cap in [1usize, 2, 4] {
            let r = Arc::new(Ring::new(cap));
            let rc = r.clone();
            let consumer = std::thread::spawn(move || {
                let mut got = Vec::new();
                loop {
                    match rc.pop() {
                        Some(u32::MAX) => break,
                        Some(v) => got.push(v),
                        None => std::hint::spin_loop(),
                    }
                }
                got
            });
            let mut dropped = Vec::new();
            for v in 0..N {
                if let Some(d) = r.push(v) {
                    dropped.push(d);
                }
            }
            // The end marker must not be dropped: wait until the ring has room.
            loop {
                let h = r.head.0.load(Ordering::Acquire);
                let t = r.tail.0.load(Ordering::Relaxed);
                if t - h < r.cap {
                    break;
                }
                std::thread::yield_now();
            }
            assert_eq!(r.push(u32::MAX), None);
            let got = consumer.join().unwrap();
            assert!(got.windows(2).all(|w| w[0] < w[1]), "popped out of order");
            assert!(
                dropped.windows(2).all(|w| w[0] < w[1]),
                "dropped out of order"
            );
            let mut all: Vec<u32> = got.iter().chain(dropped.iter()).copied().collect();
            all.sort_unstable();
            assert_eq!(
                all.len(),
                N as usize,
                "cap {cap}: an entry was lost or duplicated"
            );
            assert!(all.iter().enumerate().all(|(i, v)| *v == i as u32));
        }
    }
}
