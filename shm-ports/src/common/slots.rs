//! Fixed slots without allocation: the loans of an output, the requests a provided port holds,
//! and the outstanding calls of a required port ([`Calls`], with their call ids), the same for
//! both backends. The request checks of a required port are here too.

use rt_executor::port::{CallId, MethodDecl, PortSendError};

/// Calls a required port can have outstanding at once.
pub(crate) const MAX_PENDING: usize = 4;

/// Requests a provided port holds at once (the engine answers each before taking the next).
pub(crate) const MAX_HELD_REQUESTS: usize = 4;

/// `N` slots, each empty or holding a `T`; a slot's index is the handle the port hands out.
pub(crate) struct Slots<T, const N: usize> {
    items: [Option<T>; N],
}

impl<T, const N: usize> Default for Slots<T, N> {
    fn default() -> Self {
        Slots {
            items: std::array::from_fn(|_| None),
        }
    }
}

impl<T, const N: usize> Slots<T, N> {
    /// The first empty slot.
    #[inline]
    pub(crate) fn free(&self) -> Option<usize> {
        self.items.iter().position(Option::is_none)
    }

    /// Fills slot `i` (an index from [`Slots::free`]).
    #[inline]
    pub(crate) fn put(&mut self, i: usize, item: T) {
        if let Some(s) = self.items.get_mut(i) {
            *s = Some(item);
        }
    }

    /// Empties the slot of `handle` and returns what it held.
    #[inline]
    pub(crate) fn take(&mut self, handle: u64) -> Option<T> {
        self.items.get_mut(handle as usize).and_then(Option::take)
    }

    /// What the slot of `handle` holds.
    #[inline]
    pub(crate) fn get(&self, handle: u64) -> Option<&T> {
        self.items.get(handle as usize).and_then(Option::as_ref)
    }
}

/// The outstanding calls of a required port: call numbers from 1, a [`CallId`] of
/// `call << 8 | slot`, so that a late answer to a cancelled call is told from the call that
/// reused its slot.
pub(crate) struct Calls<P> {
    slots: Slots<(u64, P), MAX_PENDING>,
    next_call: u64,
}

impl<P> Default for Calls<P> {
    fn default() -> Self {
        Calls {
            slots: Slots::default(),
            next_call: 1,
        }
    }
}

impl<P> Calls<P> {
    /// The call number the next call gets.
    #[inline]
    pub(crate) fn next_number(&self) -> u64 {
        self.next_call
    }

    /// A free slot, or `OutOfSamples` when [`MAX_PENDING`] calls are outstanding.
    #[inline]
    pub(crate) fn free(&self) -> Result<usize, PortSendError> {
        self.slots.free().ok_or(PortSendError::OutOfSamples)
    }

    /// Records the call just sent (number [`Calls::next_number`]) in `slot`.
    #[inline]
    pub(crate) fn insert(&mut self, slot: usize, pending: P) -> CallId {
        let call = self.next_call;
        self.next_call += 1;
        self.slots.put(slot, (call, pending));
        CallId((call << 8) | slot as u64)
    }

    /// The slot of an outstanding `call`.
    #[inline]
    pub(crate) fn slot_of(&self, call: CallId) -> Option<usize> {
        let slot = (call.0 & 0xff) as usize;
        match self.slots.get(slot as u64) {
            Some((n, _)) if *n == call.0 >> 8 => Some(slot),
            _ => None,
        }
    }

    /// The call number and the pending state in `slot`.
    #[inline]
    pub(crate) fn get(&self, slot: usize) -> Option<(u64, &P)> {
        self.slots.get(slot as u64).map(|(n, p)| (*n, p))
    }

    /// Forgets the call in `slot`.
    #[inline]
    pub(crate) fn remove(&mut self, slot: usize) {
        self.slots.take(slot as u64);
    }

    /// Forgets `call` if it is outstanding.
    pub(crate) fn cancel(&mut self, call: CallId) {
        if let Some(slot) = self.slot_of(call) {
            self.remove(slot);
        }
    }
}

/// Checks a request loan of `len` elements of method `method` (`loaned`: a request is loaned
/// already); the method's declaration and the request's bytes.
#[inline]
pub(crate) fn check_request(
    methods: &[MethodDecl],
    method: u16,
    len: usize,
    loaned: bool,
) -> Result<(&MethodDecl, usize), PortSendError> {
    let Some(m) = methods.get(usize::from(method)) else {
        return Err(PortSendError::TransportFailure);
    };
    if m.request.slice && len > m.max_len.max(1) {
        return Err(PortSendError::TooLarge {
            requested: len,
            max: m.max_len,
        });
    }
    if loaned {
        return Err(PortSendError::OutOfSamples);
    }
    Ok((m, m.request.bytes_for(len)))
}

/// Bytes of a request of `len` elements of `method` (0 for an unknown method).
#[inline]
pub(crate) fn request_bytes(methods: &[MethodDecl], method: u16, len: usize) -> usize {
    methods
        .get(usize::from(method))
        .map_or(0, |m| m.request.bytes_for(len))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn call_ids_find_their_slot_and_a_reused_slot_is_not_the_old_call() {
        let mut c: Calls<&str> = Calls::default();
        let slot = c.free().unwrap();
        let a = c.insert(slot, "a");
        assert_eq!(c.slot_of(a), Some(slot));
        assert_eq!(c.get(slot).map(|(n, p)| (n, *p)), Some((1, "a")));
        c.cancel(a);
        let b = c.insert(c.free().unwrap(), "b");
        assert_eq!(c.slot_of(a), None, "the cancelled call is gone");
        assert_eq!(c.slot_of(b), Some(slot));
        for _ in 1..MAX_PENDING {
            let s = c.free().unwrap();
            c.insert(s, "x");
        }
        assert_eq!(c.free(), Err(PortSendError::OutOfSamples));
    }
}
