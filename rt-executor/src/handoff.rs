//! The slot word: the lock-free protocol that hands a component between threads.
//!
//! One `AtomicU64` per component:
//!
//! ```text
//!   bits 63..32  owner   id of the executor allowed to run the cycle callbacks (0: none)
//!   bit 2        CONTROL a lifecycle request is waiting: executors back off this member
//!   bit 1        PENDING an event, a service request or a trigger waits to be processed
//!   bit 0        BUSY    some thread is inside a callback of this component
//! ```
//!
//! Rules (each step is a single compare-and-swap or fetch-op on the word):
//!
//! 1. **Claim.** A thread may touch the component only after it set BUSY by a CAS from a word
//!    with BUSY clear. An executor claims *as owner*: the CAS also requires the owner field to
//!    hold its id (and CONTROL clear); if the owner differs the member has moved, and the executor
//!    drops it. Other threads (the port service thread, the container) claim *as anyone*.
//! 2. **Release.** The holder clears BUSY by a CAS that also requires PENDING clear. If PENDING is
//!    set, the holder clears it (keeping BUSY), processes the pending work and tries again, so
//!    work announced while the component was busy always runs right after the current callback.
//! 3. **Notify.** Whoever has work sets PENDING, then tries to claim as anyone; on success it
//!    releases at once, which processes the work by rule 2. On failure the current holder will
//!    see PENDING when it releases.
//! 4. **Move.** Changing the owner is a CAS that keeps the low bits; it may happen while BUSY.
//!    The old owner finishes the callback it is in; its next claim fails (rule 1).
//! 5. Each cycle callback records, under BUSY, the cycle index it ran for; an executor runs a
//!    callback for cycle k only if the recorded index is below k, so a member is never run twice
//!    for one cycle, even when two executors both believe it due around a move.
//!
//! Consequences: at most one thread is inside a component at any time (1), no notification is
//! lost (2, 3), after a move exactly one executor runs the member (1, 4), and no cycle runs twice
//! (5). `tests/loom.rs` checks these under every interleaving loom explores
//! (`RUSTFLAGS="--cfg loom" cargo test -p opros-rt-executor --test loom --release`).

#[cfg(loom)]
use loom::sync::atomic::{AtomicU64, Ordering};
#[cfg(not(loom))]
use std::sync::atomic::{AtomicU64, Ordering};

/// Identifies an executor as the owner of slots (0: no executor).
pub type OwnerId = u32;

const BUSY: u64 = 1;
const PENDING: u64 = 1 << 1;
const CONTROL: u64 = 1 << 2;
const OWNER_SHIFT: u32 = 32;
const LOW_BITS: u64 = (1 << OWNER_SHIFT) - 1;

/// Why a claim failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClaimError {
    /// The slot is owned by another executor now.
    Moved,
    /// Another thread is inside a callback.
    Busy,
    /// A lifecycle request is waiting for the slot.
    Control,
}

/// What one release step found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReleaseStep {
    /// BUSY is cleared: the caller no longer holds the slot.
    Released,
    /// PENDING was set; it is now cleared and the caller still holds the slot: process the
    /// pending work, then call [`SlotWord::release_step`] again.
    Pending,
}

/// The slot word.
#[derive(Debug)]
pub struct SlotWord(AtomicU64);

impl Default for SlotWord {
    fn default() -> Self {
        SlotWord::new()
    }
}

impl SlotWord {
    /// A free word with no owner.
    pub fn new() -> Self {
        SlotWord(AtomicU64::new(0))
    }

    /// The current owner.
    #[inline]
    pub fn owner(&self) -> OwnerId {
        (self.0.load(Ordering::Acquire) >> OWNER_SHIFT) as OwnerId
    }

    /// Whether some thread holds BUSY.
    #[inline]
    pub fn is_busy(&self) -> bool {
        self.0.load(Ordering::Acquire) & BUSY != 0
    }

    /// Rule 1, as executor `owner`.
    #[inline]
    pub fn try_claim_as(&self, owner: OwnerId) -> Result<(), ClaimError> {
        let mut w = self.0.load(Ordering::Acquire);
        loop {
            if (w >> OWNER_SHIFT) as OwnerId != owner {
                return Err(ClaimError::Moved);
            }
            if w & BUSY != 0 {
                return Err(ClaimError::Busy);
            }
            if w & CONTROL != 0 {
                return Err(ClaimError::Control);
            }
            match self
                .0
                .compare_exchange(w, w | BUSY, Ordering::AcqRel, Ordering::Acquire)
            {
                Ok(_) => return Ok(()),
                Err(cur) => w = cur,
            }
        }
    }

    /// Rule 1, as anyone.
    #[inline]
    pub fn try_claim_any(&self) -> bool {
        let mut w = self.0.load(Ordering::Acquire);
        loop {
            if w & BUSY != 0 {
                return false;
            }
            match self
                .0
                .compare_exchange(w, w | BUSY, Ordering::AcqRel, Ordering::Acquire)
            {
                Ok(_) => return true,
                Err(cur) => w = cur,
            }
        }
    }

    /// Rule 2, one step. Only the holder calls it.
    #[inline]
    pub fn release_step(&self) -> ReleaseStep {
        let mut w = self.0.load(Ordering::Acquire);
        loop {
            if w & PENDING != 0 {
                self.0.fetch_and(!PENDING, Ordering::AcqRel);
                return ReleaseStep::Pending;
            }
            match self
                .0
                .compare_exchange(w, w & !BUSY, Ordering::AcqRel, Ordering::Acquire)
            {
                Ok(_) => return ReleaseStep::Released,
                Err(cur) => w = cur,
            }
        }
    }

    /// Rule 3, first half: announces pending work. Follow with [`SlotWord::try_claim_any`] and,
    /// on success, a release.
    #[inline]
    pub fn announce(&self) {
        self.0.fetch_or(PENDING, Ordering::AcqRel);
    }

    /// Raises CONTROL (executors back off).
    pub fn raise_control(&self) {
        self.0.fetch_or(CONTROL, Ordering::AcqRel);
    }

    /// Clears CONTROL.
    pub fn clear_control(&self) {
        self.0.fetch_and(!CONTROL, Ordering::AcqRel);
    }

    /// Rule 4: moves ownership from `from` to `to`, keeping BUSY/PENDING/CONTROL. False if
    /// `from` is not the owner.
    pub fn move_owner(&self, from: OwnerId, to: OwnerId) -> bool {
        let mut w = self.0.load(Ordering::Acquire);
        loop {
            if (w >> OWNER_SHIFT) as OwnerId != from {
                return false;
            }
            let new = (u64::from(to) << OWNER_SHIFT) | (w & LOW_BITS);
            match self
                .0
                .compare_exchange(w, new, Ordering::AcqRel, Ordering::Acquire)
            {
                Ok(_) => return true,
                Err(cur) => w = cur,
            }
        }
    }

    /// Sets the owner whatever it was (before any executor runs).
    pub fn assign_owner(&self, to: OwnerId) {
        let mut w = self.0.load(Ordering::Acquire);
        loop {
            let new = (u64::from(to) << OWNER_SHIFT) | (w & LOW_BITS);
            match self
                .0
                .compare_exchange(w, new, Ordering::AcqRel, Ordering::Acquire)
            {
                Ok(_) => return,
                Err(cur) => w = cur,
            }
        }
    }
}

#[cfg(all(test, not(loom)))]
mod tests {
    use super::*;

    #[test]
    fn claim_release_and_pending() {
        let w = SlotWord::new();
        w.assign_owner(3);
        assert_eq!(w.try_claim_as(4), Err(ClaimError::Moved));
        w.try_claim_as(3).unwrap();
        assert_eq!(w.try_claim_as(3), Err(ClaimError::Busy));
        w.announce();
        assert_eq!(w.release_step(), ReleaseStep::Pending);
        assert!(w.is_busy());
        assert_eq!(w.release_step(), ReleaseStep::Released);
        assert!(!w.is_busy());
        w.raise_control();
        assert_eq!(w.try_claim_as(3), Err(ClaimError::Control));
        assert!(w.try_claim_any());
        w.clear_control();
        assert!(w.move_owner(3, 9));
        assert_eq!(w.owner(), 9);
        assert!(w.is_busy(), "a move keeps BUSY");
    }
}
