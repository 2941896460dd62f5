//! The receive buffer of the stream parsers (the Create 2's sensor stream and slcan's lines).
//!
//! Written by hand rather than taken from a crate: it must never allocate, must let the driver
//! `read` straight into its free tail (no intermediate copy), and must hand out the buffered
//! bytes as one contiguous slice for a parser to look at, which a ring buffer cannot. So it is
//! an accumulator: bytes are appended at the end and consumed from the front; the unconsumed
//! bytes move back to the start (one `copy_within`) only when the free tail is asked for.
//!
//! It counts nothing itself: what a parser drops, delivers or cannot take is the parser's to
//! count, by kind.

/// A fixed buffer of `N` bytes that a stream parser reads into and consumes from the front.
/// See the [module documentation](self).
#[derive(Clone)]
pub struct RxBuffer<const N: usize> {
    buf: [u8; N],
    start: usize,
    end: usize,
}

impl<const N: usize> std::fmt::Debug for RxBuffer<N> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RxBuffer")
            .field("capacity", &N)
            .field("len", &self.len())
            .finish()
    }
}

impl<const N: usize> Default for RxBuffer<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> RxBuffer<N> {
    /// The capacity in bytes.
    pub const CAPACITY: usize = N;

    /// An empty buffer.
    pub const fn new() -> Self {
        RxBuffer {
            buf: [0; N],
            start: 0,
            end: 0,
        }
    }

    /// Bytes buffered and not yet consumed.
    pub fn len(&self) -> usize {
        self.end - self.start
    }

    /// Whether nothing is buffered.
    pub fn is_empty(&self) -> bool {
        self.start == self.end
    }

    /// Whether the buffered bytes fill the whole capacity (no free byte even after compaction).
    pub fn is_full(&self) -> bool {
        self.len() == N
    }

    /// The buffered bytes, oldest first.
    pub fn pending(&self) -> &[u8] {
        &self.buf[self.start..self.end]
    }

    /// The free tail, to read into directly; moves the buffered bytes to the front first, so
    /// the tail is as long as it can be (`N - len()`). Follow with [`RxBuffer::commit`].
    pub fn spare_mut(&mut self) -> &mut [u8] {
        if self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        &mut self.buf[self.end..]
    }

    /// Marks `n` bytes written into the slice of [`RxBuffer::spare_mut`] as buffered; returns
    /// how many were taken (at most the free tail: a larger `n` is a caller's mistake and is
    /// clamped, never an out-of-bounds write).
    pub fn commit(&mut self, n: usize) -> usize {
        let n = n.min(N - self.end);
        self.end += n;
        n
    }

    /// Copies as much of `bytes` as fits; returns how many bytes were taken.
    pub fn push(&mut self, bytes: &[u8]) -> usize {
        let spare = self.spare_mut();
        let n = bytes.len().min(spare.len());
        spare[..n].copy_from_slice(&bytes[..n]);
        self.commit(n)
    }

    /// Consumes the first `n` buffered bytes (at most [`RxBuffer::len`]).
    pub fn consume(&mut self, n: usize) {
        self.start += n.min(self.len());
        if self.start == self.end {
            self.start = 0;
            self.end = 0;
        }
    }

    /// Consumes the first `n` buffered bytes (at most [`RxBuffer::len`]) and returns them; the
    /// slice stays valid until the buffer is changed again.
    pub fn take(&mut self, n: usize) -> &[u8] {
        let n = n.min(self.len());
        let s = self.start;
        self.start += n;
        &self.buf[s..s + n]
    }

    /// Drops everything buffered.
    pub fn clear(&mut self) {
        self.start = 0;
        self.end = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn reads_into_the_tail_and_consumes_from_the_front() {
        let mut b = RxBuffer::<8>::new();
        assert!(b.is_empty() && !b.is_full());
        let spare = b.spare_mut();
        assert_eq!(spare.len(), 8);
        spare[..3].copy_from_slice(b"abc");
        assert_eq!(b.commit(3), 3);
        assert_eq!(b.pending(), b"abc");
        assert_eq!(b.take(2), b"ab");
        assert_eq!(b.pending(), b"c");
        // Asking for the tail compacts: the whole free space is contiguous again.
        assert_eq!(b.spare_mut().len(), 7);
        assert_eq!(b.push(b"defghijk"), 7, "only what fits");
        assert!(b.is_full());
        assert_eq!(b.pending(), b"cdefghij");
        assert_eq!(b.spare_mut().len(), 0);
        assert_eq!(b.commit(5), 0, "a commit beyond the tail is clamped");
        b.consume(100);
        assert!(b.is_empty());
        assert_eq!(b.spare_mut().len(), 8);
        b.push(b"xy");
        b.clear();
        assert_eq!(b.len(), 0);
    }

    proptest! {
        #[test]
        fn holds_exactly_what_went_in_and_was_not_consumed(
            ops in proptest::collection::vec((proptest::collection::vec(any::<u8>(), 0..40), 0usize..40), 0..100),
        ) {
            let mut b = RxBuffer::<64>::new();
            let mut model: std::collections::VecDeque<u8> = Default::default();
            for (bytes, take) in ops {
                let n = b.push(&bytes);
                prop_assert_eq!(n, bytes.len().min(64 - model.len()));
                model.extend(&bytes[..n]);
                let got = b.take(take).to_vec();
                let want: Vec<u8> = model.drain(..take.min(model.len())).collect();
                prop_assert_eq!(got, want);
                let left: Vec<u8> = model.iter().copied().collect();
                prop_assert_eq!(b.pending(), left.as_slice());
            }
        }
    }
}
