//! Data and event ports in one process: the sample pool of an output, its publisher, and the
//! subscriber of an input.
//!
//! * An output owns a pool of samples preallocated when it opens (as many as its inputs can hold
//!   at once, plus its loans: the same count iceoryx2's segment is sized for). A sample carries a
//!   reference count; a loan takes a sample whose count is 0, a send gives one reference to
//!   every connected input and drops the publisher's own, and the last reader's release makes it
//!   free again. One sample is shared by every input of a 1:M output.
//! * Every connection has its own [`Ring`] of sample indices at the input, sized by the input's
//!   queue; a full ring drops its oldest sample, counted at the input as `dropped` (FIFO, LIFO)
//!   or `overwritten` (LAST). An input merges its rings by send order, as the iceoryx2 input
//!   merges its subscribers: FIFO takes the oldest head, LAST the newest (the others are counted
//!   as overwritten), LIFO drains into a stack of `size` and hands out the newest first.
//! * A send wakes the woken inputs (event inputs, inputs of passive components) after every
//!   input has the sample, by calling their [`Wake`] on the sender's thread.

use std::ptr::NonNull;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};

use rt_executor::port::{
    InputPolicy, PortCounters, PortReceiveError, PortSendError, RawLoan, RawPublisher, RawSample,
    RawSubscriber, Wake,
};

use super::ring::{Lines, Ring};
use crate::common::slots::Slots;
use crate::common::{LINE, Payload, TypeKey, counters, lines_for, send_failed};
use crate::table::{Endpoint, OutputSizing};

/// Loans an output can have out at once (as the iceoryx2 output).
pub(crate) const MAX_LOANS: usize = 2;

/// What one sample says about itself (written by the publisher before the push that
/// publishes it, read by inputs after the pop that hands it over).
struct Meta {
    refs: AtomicU32,
    bytes: AtomicU64,
    order: AtomicU64,
}

/// The samples of one output.
pub(crate) struct Pool {
    lines: Lines,
    stride: usize,
    meta: Box<[Meta]>,
}

impl Pool {
    /// `samples` samples of `max_bytes` each.
    pub(crate) fn new(samples: usize, max_bytes: usize) -> Result<Pool, String> {
        let stride = lines_for(max_bytes);
        let samples = samples.max(1);
        let total = samples
            .checked_mul(stride)
            .ok_or_else(|| format!("{samples} samples of {max_bytes} bytes overflow"))?;
        Ok(Pool {
            lines: Lines::new(total)?,
            stride,
            meta: (0..samples)
                .map(|_| Meta {
                    refs: AtomicU32::new(0),
                    bytes: AtomicU64::new(0),
                    order: AtomicU64::new(0),
                })
                .collect(),
        })
    }

    /// Bytes one sample holds.
    pub(crate) fn sample_bytes(&self) -> usize {
        self.stride * LINE
    }

    #[inline]
    fn ptr(&self, i: u32) -> NonNull<u8> {
        self.lines.line(i as usize * self.stride)
    }

    /// A free sample, searched from `cursor` (publisher only: it alone takes samples out of
    /// the free state, so a plain store claims one).
    #[inline]
    fn take_free(&self, cursor: &mut usize) -> Option<u32> {
        let n = self.meta.len();
        for k in 0..n {
            let i = (*cursor + k) % n;
            // Acquire: the last reader's release happened before, so its reads are done.
            if self.meta[i].refs.load(Ordering::Acquire) == 0 {
                self.meta[i].refs.store(1, Ordering::Relaxed);
                *cursor = (i + 1) % n;
                return Some(i as u32);
            }
        }
        None
    }

    #[inline]
    fn add_ref(&self, i: u32) {
        self.meta[i as usize].refs.fetch_add(1, Ordering::Relaxed);
    }

    /// Gives a reference back; the last one frees the sample.
    #[inline]
    pub(crate) fn release(&self, i: u32) {
        self.meta[i as usize].refs.fetch_sub(1, Ordering::Release);
    }

    #[inline]
    fn order(&self, i: u32) -> u64 {
        self.meta[i as usize].order.load(Ordering::Relaxed)
    }
}

/// One connection at its input: the ring, the input's counters and its wake.
pub(crate) struct Channel {
    ring: Ring,
    last: bool,
    counters: Arc<PortCounters>,
    wake: Option<Wake>,
}

/// What an output shares with its inputs, created by whichever end opens first.
pub(crate) struct OutputShared {
    pub(crate) key: TypeKey,
    pub(crate) sizing: OutputSizing,
    /// The inputs of this output in this process (table order), and their channels once open.
    pub(crate) inputs: Vec<Endpoint>,
    channels: Box<[OnceLock<Arc<Channel>>]>,
    pool: OnceLock<Arc<Pool>>,
    publisher_open: AtomicBool,
}

impl OutputShared {
    pub(crate) fn new(key: TypeKey, sizing: OutputSizing, inputs: Vec<Endpoint>) -> OutputShared {
        OutputShared {
            channels: inputs.iter().map(|_| OnceLock::new()).collect(),
            key,
            sizing,
            inputs,
            pool: OnceLock::new(),
            publisher_open: AtomicBool::new(false),
        }
    }

    /// Samples the pool needs: every input's queue and held samples, and the loans.
    pub(crate) fn pool_samples(&self) -> usize {
        let s = &self.sizing;
        // The table's sizing counts a tap reader, which reads over iceoryx2, never from here.
        let inputs = s
            .max_subscribers
            .saturating_sub(crate::table::TAP_READERS)
            .max(1);
        inputs * (s.max_buffer + s.max_borrowed) + MAX_LOANS
    }

    /// Creates the pool (first publisher) or reuses it (a reopened one); refuses a second
    /// publisher while one is open.
    pub(crate) fn open_pool(&self, payload: &Payload) -> Result<Arc<Pool>, String> {
        if self.publisher_open.swap(true, Ordering::AcqRel) {
            return Err("the output is already open in this process".into());
        }
        if let Some(p) = self.pool.get() {
            return Ok(p.clone());
        }
        let pool = Arc::new(Pool::new(self.pool_samples(), payload.max_bytes())?);
        Ok(self.pool.get_or_init(|| pool).clone())
    }

    /// Attaches the channel of input `index`; false if that input is already open.
    pub(crate) fn attach(&self, index: usize, channel: Arc<Channel>) -> bool {
        self.channels
            .get(index)
            .is_some_and(|c| c.set(channel).is_ok())
    }
}

impl Channel {
    pub(crate) fn new(
        policy: InputPolicy,
        counters: Arc<PortCounters>,
        wake: Option<Wake>,
    ) -> Channel {
        Channel {
            ring: Ring::new(crate::table::queue_len(policy)),
            last: matches!(policy, InputPolicy::Last),
            counters,
            wake,
        }
    }
}

/// The sending side: loans from the pool, hands a sample to every input, wakes.
pub(crate) struct LocalPublisher {
    shared: Arc<OutputShared>,
    pool: Arc<Pool>,
    cursor: usize,
    loans: Slots<u32, MAX_LOANS>,
    payload: Payload,
    counters: Arc<PortCounters>,
    order: Arc<AtomicU64>,
    stopped: Arc<AtomicBool>,
}

impl LocalPublisher {
    pub(crate) fn new(
        shared: Arc<OutputShared>,
        pool: Arc<Pool>,
        payload: Payload,
        order: Arc<AtomicU64>,
        stopped: Arc<AtomicBool>,
    ) -> Self {
        LocalPublisher {
            shared,
            pool,
            cursor: 0,
            loans: Slots::default(),
            payload,
            counters: counters(),
            order,
            stopped,
        }
    }

    fn fail(&self, e: PortSendError) -> PortSendError {
        send_failed(&self.counters, e)
    }
}

impl Drop for LocalPublisher {
    fn drop(&mut self) {
        for h in 0..MAX_LOANS as u64 {
            if let Some(i) = self.loans.take(h) {
                self.pool.release(i);
            }
        }
        self.shared.publisher_open.store(false, Ordering::Release);
    }
}

impl RawPublisher for LocalPublisher {
    #[inline]
    fn loan(&mut self, len: usize) -> Result<RawLoan, PortSendError> {
        if let Err(e) = self.payload.check_len(len) {
            return Err(self.fail(e));
        }
        let Some(slot) = self.loans.free() else {
            return Err(self.fail(PortSendError::OutOfSamples));
        };
        let Some(i) = self.pool.take_free(&mut self.cursor) else {
            return Err(self.fail(PortSendError::OutOfSamples));
        };
        self.loans.put(slot, i);
        Ok(RawLoan {
            ptr: self.pool.ptr(i),
            bytes: self.pool.sample_bytes(),
            len,
            handle: slot as u64,
        })
    }

    #[inline]
    fn send(&mut self, loan: RawLoan, len: usize) -> Result<(), PortSendError> {
        let Some(i) = self.loans.take(loan.handle) else {
            return Err(self.fail(PortSendError::TransportFailure));
        };
        let bytes = self.payload.bytes_for(len);
        if bytes > self.pool.sample_bytes() || self.payload.check_len(len).is_err() {
            self.pool.release(i);
            return Err(self.fail(self.payload.too_large(len)));
        }
        let m = &self.pool.meta[i as usize];
        m.bytes.store(bytes as u64, Ordering::Relaxed);
        // One order for every output of the process, so that an input with several outputs
        // merges by send order (the iceoryx2 input uses the send time).
        m.order.store(
            self.order.fetch_add(1, Ordering::Relaxed),
            Ordering::Relaxed,
        );
        for c in self.shared.channels.iter() {
            let Some(ch) = c.get() else { continue };
            self.pool.add_ref(i);
            if let Some(old) = ch.ring.push(i) {
                self.pool.release(old);
                let counter = if ch.last {
                    &ch.counters.overwritten
                } else {
                    &ch.counters.dropped
                };
                PortCounters::bump(counter);
            }
        }
        self.pool.release(i);
        PortCounters::bump(&self.counters.sent);
        if !self.stopped.load(Ordering::Acquire) {
            for c in self.shared.channels.iter() {
                if let Some(w) = c.get().and_then(|ch| ch.wake.as_ref()) {
                    w.wake();
                }
            }
        }
        Ok(())
    }

    #[inline]
    fn discard(&mut self, loan: RawLoan) {
        if let Some(i) = self.loans.take(loan.handle) {
            self.pool.release(i);
        }
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}

/// One connected output at an input.
pub(crate) struct Source {
    output: Arc<OutputShared>,
    channel: Arc<Channel>,
    /// A popped head waiting for the merge (FIFO, LAST with several outputs).
    staged: Option<u32>,
}

impl Source {
    pub(crate) fn new(output: Arc<OutputShared>, channel: Arc<Channel>) -> Self {
        Source {
            output,
            channel,
            staged: None,
        }
    }

    /// The pool (set before the first push, so always there once something was popped).
    #[inline]
    fn pool(&self) -> Option<&Arc<Pool>> {
        self.output.pool.get()
    }

    fn release(&self, i: u32) {
        if let Some(p) = self.pool() {
            p.release(i);
        }
    }
}

/// The receiving side of an input.
pub(crate) struct LocalSubscriber {
    sources: Vec<Source>,
    policy: InputPolicy,
    /// LIFO: (order, source, sample), oldest first, capacity `size + 1`.
    stack: Vec<(u64, usize, u32)>,
    stack_size: usize,
    held: Option<(usize, u32)>,
    counters: Arc<PortCounters>,
}

impl LocalSubscriber {
    pub(crate) fn new(
        sources: Vec<Source>,
        policy: InputPolicy,
        counters: Arc<PortCounters>,
    ) -> Self {
        let stack_size = match policy {
            InputPolicy::Lifo { size } => size,
            _ => 0,
        };
        LocalSubscriber {
            sources,
            policy,
            stack: Vec::with_capacity(stack_size + 1),
            stack_size,
            held: None,
            counters,
        }
    }

    #[inline]
    fn order(&self, src: usize, i: u32) -> u64 {
        self.sources[src].pool().map_or(0, |p| p.order(i))
    }

    fn next_fifo(&mut self) -> Option<(usize, u32)> {
        if self.sources.len() == 1 {
            return self.sources[0].channel.ring.pop().map(|i| (0, i));
        }
        for s in &mut self.sources {
            if s.staged.is_none() {
                s.staged = s.channel.ring.pop();
            }
        }
        let best = (0..self.sources.len())
            .filter_map(|k| self.sources[k].staged.map(|i| (self.order(k, i), k)))
            .min()?;
        self.sources[best.1].staged.take().map(|i| (best.1, i))
    }

    fn next_last(&mut self) -> Option<(usize, u32)> {
        for s in &mut self.sources {
            while let Some(i) = s.channel.ring.pop() {
                if let Some(old) = s.staged.replace(i) {
                    s.release(old);
                    PortCounters::bump(&self.counters.overwritten);
                }
            }
        }
        let best = (0..self.sources.len())
            .filter_map(|k| self.sources[k].staged.map(|i| (self.order(k, i), k)))
            .max()?;
        for k in 0..self.sources.len() {
            if k != best.1
                && let Some(i) = self.sources[k].staged.take()
            {
                self.sources[k].release(i);
                PortCounters::bump(&self.counters.overwritten);
            }
        }
        self.sources[best.1].staged.take().map(|i| (best.1, i))
    }

    fn next_lifo(&mut self) -> Option<(usize, u32)> {
        for k in 0..self.sources.len() {
            while let Some(i) = self.sources[k].channel.ring.pop() {
                let o = self.order(k, i);
                let at = self
                    .stack
                    .iter()
                    .rposition(|x| x.0 <= o)
                    .map_or(0, |p| p + 1);
                self.stack.insert(at, (o, k, i));
                if self.stack.len() > self.stack_size {
                    let (_, ks, old) = self.stack.remove(0);
                    self.sources[ks].release(old);
                    PortCounters::bump(&self.counters.dropped);
                }
            }
        }
        self.stack.pop().map(|(_, k, i)| (k, i))
    }
}

impl Drop for LocalSubscriber {
    fn drop(&mut self) {
        if let Some((k, i)) = self.held.take() {
            self.sources[k].release(i);
        }
        for (_, k, i) in std::mem::take(&mut self.stack) {
            self.sources[k].release(i);
        }
        for s in &mut self.sources {
            if let Some(i) = s.staged.take() {
                s.release(i);
            }
            while let Some(i) = s.channel.ring.pop() {
                s.release(i);
            }
        }
    }
}

impl RawSubscriber for LocalSubscriber {
    #[inline]
    fn receive(&mut self) -> Result<Option<RawSample>, PortReceiveError> {
        if self.held.is_some() {
            // The previous sample was not released (the typed API cannot do this).
            return Err(PortReceiveError::TransportFailure);
        }
        let next = match self.policy {
            InputPolicy::Fifo { .. } => self.next_fifo(),
            InputPolicy::Last => self.next_last(),
            InputPolicy::Lifo { .. } => self.next_lifo(),
        };
        let Some((k, i)) = next else {
            return Ok(None);
        };
        let Some(pool) = self.sources[k].pool() else {
            return Err(PortReceiveError::TransportFailure);
        };
        let bytes = pool.meta[i as usize].bytes.load(Ordering::Relaxed) as usize;
        if bytes > pool.sample_bytes() {
            pool.release(i);
            PortCounters::bump(&self.counters.malformed);
            return Err(PortReceiveError::Malformed);
        }
        let ptr = pool.ptr(i);
        self.held = Some((k, i));
        PortCounters::bump(&self.counters.received);
        Ok(Some(RawSample {
            ptr,
            bytes,
            handle: 0,
        }))
    }

    #[inline]
    fn release(&mut self, _sample: RawSample) {
        if let Some((k, i)) = self.held.take() {
            self.sources[k].release(i);
        }
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}
