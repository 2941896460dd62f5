//! Reference-counted port state whose memory comes from per-thread free lists.
//!
//! iceoryx2 keeps the state of each port, and of each loaned sample, behind the
//! `ArcThreadSafetyPolicy` of its service type. The stock `ipc::Service` uses `Rc`, so every loan
//! (`publisher.loan_uninit()`, `client.loan_uninit()`, `active_request.loan_uninit()`) calls the
//! global allocator once. [`PoolRc`] is the same single-threaded reference count, but its blocks
//! are taken from, and given back to, a free list of the current thread: after the first few
//! cycles (warm-up) a loan/send reuses a block and never reaches the global allocator.
//!
//! * Size classes: 64, 128, ..., 4096 bytes, 64-byte aligned. A larger (or more aligned) state is
//!   allocated and freed directly (this only happens for port creation, never per sample).
//! * A block freed on another thread goes to that thread's list (blocks are ordinary heap
//!   blocks; a list is only a cache). At most `MAX_FREE_PER_CLASS` (4096) blocks are cached per class
//!   and thread; a thread's cache is returned to the allocator when the thread ends.
//! * `PoolRc` is neither `Send` nor `Sync` (like `Rc`): the port wrappers of this crate move a port
//!   together with every sample it loaned, so all owners of one count always live on one thread.

use std::alloc::Layout;
use std::cell::{Cell, RefCell};
use std::fmt::Debug;
use std::marker::PhantomData;
use std::ptr::NonNull;

use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_cal::arc_sync_policy::{ArcSyncPolicy, ArcSyncPolicyCreationError, LockGuard};

/// Block sizes of the free lists.
const CLASSES: [usize; 7] = [64, 128, 256, 512, 1024, 2048, 4096];
/// Alignment of every pooled block.
const BLOCK_ALIGN: usize = 64;
/// Largest number of free blocks kept per class and thread.
pub(crate) const MAX_FREE_PER_CLASS: usize = 4096;

struct FreeBlock {
    next: *mut FreeBlock,
}

struct FreeList {
    head: *mut FreeBlock,
    len: usize,
}

struct Pools {
    lists: [FreeList; CLASSES.len()],
}

impl Pools {
    const fn new() -> Self {
        const EMPTY: FreeList = FreeList {
            head: std::ptr::null_mut(),
            len: 0,
        };
        Pools {
            lists: [EMPTY; CLASSES.len()],
        }
    }
}

impl Drop for Pools {
    fn drop(&mut self) {
        for (class, list) in self.lists.iter_mut().enumerate() {
            let mut p = list.head;
            while !p.is_null() {
                // SAFETY: every block on the list was allocated with `class_layout(class)` and is
                // unused; its first word holds the next pointer written by `release_block`.
                unsafe {
                    let next = (*p).next;
                    std::alloc::dealloc(p.cast(), class_layout(class));
                    p = next;
                }
            }
            list.head = std::ptr::null_mut();
            list.len = 0;
        }
    }
}

thread_local! {
    static POOLS: RefCell<Pools> = const { RefCell::new(Pools::new()) };
}

fn class_layout(class: usize) -> Layout {
    // CLASSES are powers of two >= BLOCK_ALIGN, so the layout is always valid.
    Layout::from_size_align(CLASSES[class], BLOCK_ALIGN).unwrap_or(Layout::new::<u8>())
}

fn class_of(layout: Layout) -> Option<usize> {
    if layout.align() > BLOCK_ALIGN {
        return None;
    }
    CLASSES.iter().position(|&c| c >= layout.size())
}

/// Takes a block for `layout`: from the thread's free list when one is there.
fn take_block(layout: Layout) -> Option<NonNull<u8>> {
    match class_of(layout) {
        Some(class) => {
            let cached = POOLS
                .try_with(|p| {
                    let mut p = p.try_borrow_mut().ok()?;
                    let list = &mut p.lists[class];
                    let head = list.head;
                    if head.is_null() {
                        return None;
                    }
                    // SAFETY: a non-null head is a free block whose first word is the next link.
                    list.head = unsafe { (*head).next };
                    list.len -= 1;
                    NonNull::new(head.cast::<u8>())
                })
                .ok()
                .flatten();
            cached.or_else(|| {
                // SAFETY: the class layout has a non-zero size.
                NonNull::new(unsafe { std::alloc::alloc(class_layout(class)) })
            })
        }
        None if layout.size() == 0 => Some(NonNull::<u8>::dangling()),
        // SAFETY: the layout has a non-zero size (checked above).
        None => NonNull::new(unsafe { std::alloc::alloc(layout) }),
    }
}

/// Gives a block back (to the thread's free list when it has room).
///
/// # Safety
///
/// `block` must come from [`take_block`] with the same `layout` and must not be used afterwards.
unsafe fn release_block(block: NonNull<u8>, layout: Layout) {
    match class_of(layout) {
        Some(class) => {
            let kept = POOLS
                .try_with(|p| {
                    let Ok(mut p) = p.try_borrow_mut() else {
                        return false;
                    };
                    let list = &mut p.lists[class];
                    if list.len >= MAX_FREE_PER_CLASS {
                        return false;
                    }
                    let b = block.as_ptr().cast::<FreeBlock>();
                    // SAFETY: the block is at least 64 bytes, 64-aligned and unused: it can hold
                    // the link.
                    unsafe { b.write(FreeBlock { next: list.head }) };
                    list.head = b;
                    list.len += 1;
                    true
                })
                .unwrap_or(false);
            if !kept {
                // SAFETY: allocated with the class layout (caller contract).
                unsafe { std::alloc::dealloc(block.as_ptr(), class_layout(class)) };
            }
        }
        None if layout.size() == 0 => {}
        // SAFETY: allocated with exactly `layout` (caller contract).
        None => unsafe { std::alloc::dealloc(block.as_ptr(), layout) },
    }
}

/// Number of free blocks the current thread caches (all classes), for tests and reports.
pub fn cached_blocks() -> usize {
    POOLS
        .try_with(|p| p.try_borrow().map(|p| p.lists.iter().map(|l| l.len).sum()))
        .ok()
        .and_then(|r| r.ok())
        .unwrap_or(0)
}

struct RcBox<T> {
    count: Cell<usize>,
    value: T,
}

/// A single-threaded reference count whose block comes from the thread's free lists.
pub struct PoolRc<T> {
    ptr: NonNull<RcBox<T>>,
    _owns: PhantomData<RcBox<T>>,
}

impl<T> PoolRc<T> {
    fn inner(&self) -> &RcBox<T> {
        // SAFETY: `ptr` points to a live RcBox as long as this handle exists (count >= 1).
        unsafe { self.ptr.as_ref() }
    }

    /// Frees the block without dropping the value.
    ///
    /// # Safety
    ///
    /// The value must have been dropped or abandoned, and no handle may use the block afterwards.
    unsafe fn free_block(&self) {
        // SAFETY: the block was taken with this layout in `new`.
        unsafe { release_block(self.ptr.cast(), Layout::new::<RcBox<T>>()) };
    }
}

impl<T> Clone for PoolRc<T> {
    fn clone(&self) -> Self {
        let b = self.inner();
        b.count.set(b.count.get() + 1);
        PoolRc {
            ptr: self.ptr,
            _owns: PhantomData,
        }
    }
}

impl<T> Drop for PoolRc<T> {
    fn drop(&mut self) {
        let b = self.inner();
        let n = b.count.get() - 1;
        b.count.set(n);
        if n == 0 {
            // SAFETY: this was the last handle: the value is dropped once, then the block freed.
            // The value is dropped before the block goes back, so a nested `PoolRc` dropped by
            // it may use the free lists freely.
            unsafe {
                std::ptr::drop_in_place(&raw mut (*self.ptr.as_ptr()).value);
                self.free_block();
            }
        }
    }
}

impl<T: Debug> Debug for PoolRc<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PoolRc")
            .field("count", &self.inner().count.get())
            .field("value", &self.inner().value)
            .finish()
    }
}

impl<T: Abandonable> Abandonable for PoolRc<T> {
    unsafe fn abandon_in_place(mut this: NonNull<Self>) {
        // SAFETY: the caller passes a valid, not yet dropped handle.
        let this = unsafe { this.as_mut() };
        if this.inner().count.get() == 1 {
            // SAFETY: this is the only handle: the value is abandoned (not dropped) and the block
            // freed; the caller forgets the handle afterwards.
            unsafe {
                T::abandon_in_place(NonNull::new_unchecked(&raw mut (*this.ptr.as_ptr()).value));
                this.free_block();
            }
        } else {
            // SAFETY: other handles remain; dropping this one only decrements the count. The
            // caller forgets the handle afterwards, so it is not dropped twice.
            unsafe { std::ptr::drop_in_place(this) };
        }
    }
}

/// Access to the value of a [`PoolRc`].
pub struct PoolGuard<'a, T> {
    value: &'a T,
}

impl<T> std::ops::Deref for PoolGuard<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.value
    }
}

impl<'a, T: Send + Abandonable> LockGuard<'a, T> for PoolGuard<'a, T> {}

impl<T: Send + Debug + Abandonable> ArcSyncPolicy<T> for PoolRc<T> {
    type LockGuard<'parent>
        = PoolGuard<'parent, T>
    where
        Self: 'parent,
        T: 'parent;

    fn new(value: T) -> Result<Self, ArcSyncPolicyCreationError> {
        let layout = Layout::new::<RcBox<T>>();
        let Some(block) = take_block(layout) else {
            return Err(ArcSyncPolicyCreationError::InsufficientResources);
        };
        let ptr = block.cast::<RcBox<T>>();
        // SAFETY: the block has the size and alignment of RcBox<T> (class blocks are at least as
        // large and 64-aligned; other blocks use the exact layout) and is unused.
        unsafe {
            ptr.as_ptr().write(RcBox {
                count: Cell::new(1),
                value,
            })
        };
        Ok(PoolRc {
            ptr,
            _owns: PhantomData,
        })
    }

    fn lock(&self) -> Self::LockGuard<'_> {
        PoolGuard {
            value: &self.inner().value,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Probe<'a>(&'a Cell<u32>, [u8; 40]);
    impl Drop for Probe<'_> {
        fn drop(&mut self) {
            self.0.set(self.0.get() + 1);
        }
    }
    // SAFETY: test type, only used on one thread.
    unsafe impl Send for Probe<'_> {}
    impl Abandonable for Probe<'_> {
        unsafe fn abandon_in_place(_: NonNull<Self>) {}
    }

    #[test]
    fn blocks_are_reused_and_values_dropped_once() {
        let drops = Cell::new(0);
        let before = cached_blocks();
        let a = PoolRc::new(Probe(&drops, [0; 40])).unwrap();
        let b = a.clone();
        drop(a);
        assert_eq!(drops.get(), 0);
        assert_eq!(b.lock().1.len(), 40);
        drop(b);
        assert_eq!(drops.get(), 1);
        assert_eq!(cached_blocks(), before + 1);
        let c = PoolRc::new(Probe(&drops, [1; 40])).unwrap();
        assert_eq!(cached_blocks(), before);
        drop(c);
        assert_eq!(drops.get(), 2);
    }

    #[test]
    fn classes_cover_alignment_and_size() {
        assert_eq!(class_of(Layout::from_size_align(48, 8).unwrap()), Some(0));
        assert_eq!(class_of(Layout::from_size_align(65, 8).unwrap()), Some(1));
        assert_eq!(class_of(Layout::from_size_align(5000, 8).unwrap()), None);
        assert_eq!(class_of(Layout::from_size_align(64, 128).unwrap()), None);
    }
}
