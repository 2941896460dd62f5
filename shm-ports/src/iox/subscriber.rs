//! A data/event input: one iceoryx2 subscriber per connected output, merged by the input policy.
//!
//! * Every connected output has its own queue at this input (iceoryx2 subscriber buffer, safe
//!   overflow: a full queue drops its OLDEST sample). FIFO and LAST use those queues directly;
//!   with several outputs the oldest (FIFO) or newest (LAST) head, by send time, is taken.
//! * LIFO drains the queues into a local stack of `size` samples (oldest dropped when full) and
//!   hands out the newest first.
//! * Losses are counted exactly from each publisher's sequence numbers (a gap of `k` is `k`
//!   samples lost at this input); LAST counts what it skipped as `overwritten`, not as lost.
//! * One sample is handed out at a time; it must be released before the next `receive`.

use std::ptr::NonNull;
use std::sync::Arc;

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::sample::Sample;
use rt_executor::port::{InputPolicy, PortCounters, PortReceiveError, RawSample, RawSubscriber};

use super::thread::WakeRegistration;
use super::wire::{EventService, PubSubService, SampleHeader, Svc};
use crate::common::{LINE, Line64};

type Received = Sample<Svc, [Line64], SampleHeader>;

pub(crate) struct Source {
    pub(crate) subscriber: Subscriber<Svc, [Line64], SampleHeader>,
    pub(crate) _factory: PubSubService,
    epoch: u64,
    next_seq: u64,
    staged: Option<Received>,
}

impl Source {
    pub(crate) fn new(
        subscriber: Subscriber<Svc, [Line64], SampleHeader>,
        factory: PubSubService,
    ) -> Self {
        Source {
            subscriber,
            _factory: factory,
            epoch: 0,
            next_seq: 0,
            staged: None,
        }
    }
}

pub(crate) struct IoxSubscriber {
    sources: Vec<Source>,
    policy: InputPolicy,
    /// LIFO: samples drained from the queues, oldest first (capacity = size).
    stack: Vec<Received>,
    stack_size: usize,
    /// The sample the reader has in hand.
    held: Option<Received>,
    counters: Arc<PortCounters>,
    created_ns: u64,
    _wake: Vec<(WakeRegistration, EventService)>,
}

// SAFETY: as for `IoxPublisher`: every `PoolRc` handle reachable from the subscribers and their
// samples is owned by this struct (staged, stacked and held samples included; the reader only
// gets raw pointers), so moving it moves all owners together; it is not `Sync`.
unsafe impl Send for IoxSubscriber {}

enum Pull {
    Sample(Received),
    Empty,
    Failed,
}

impl IoxSubscriber {
    pub(crate) fn new(
        sources: Vec<Source>,
        policy: InputPolicy,
        wake: Vec<(WakeRegistration, EventService)>,
    ) -> Self {
        let stack_size = match policy {
            InputPolicy::Lifo { size } => size,
            _ => 0,
        };
        IoxSubscriber {
            sources,
            policy,
            stack: Vec::with_capacity(stack_size + 1),
            stack_size,
            held: None,
            counters: Arc::new(PortCounters::default()),
            created_ns: rt_executor::MonoTime::now().as_nanos(),
            _wake: wake,
        }
    }

    /// The next well-formed sample of source `i`, with its gap accounted.
    fn pull(&mut self, i: usize) -> Pull {
        loop {
            let src = &mut self.sources[i];
            let s = match src.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => return Pull::Empty,
                Err(_) => return Pull::Failed,
            };
            let h = *s.user_header();
            if h.bytes as usize > s.payload().len() * LINE {
                PortCounters::bump(&self.counters.malformed);
                continue;
            }
            let lost = if h.epoch != src.epoch {
                // A new publisher (or a restarted one). If it started after this input existed,
                // this input was connected for its whole life: samples before this one are lost.
                src.epoch = h.epoch;
                if h.started_ns >= self.created_ns {
                    h.seq
                } else if h.join_ns >= self.created_ns {
                    h.seq.saturating_sub(h.join_seq)
                } else {
                    0
                }
            } else {
                h.seq.saturating_sub(src.next_seq)
            };
            if lost > 0 {
                let c = if matches!(self.policy, InputPolicy::Last) {
                    &self.counters.overwritten
                } else {
                    &self.counters.dropped
                };
                c.fetch_add(lost, std::sync::atomic::Ordering::Relaxed);
            }
            src.next_seq = h.seq + 1;
            return Pull::Sample(s);
        }
    }

    fn stamp(s: &Received) -> u64 {
        s.user_header().stamp_ns
    }

    fn next_fifo(&mut self) -> Result<Option<Received>, PortReceiveError> {
        if self.sources.len() == 1 {
            return match self.pull(0) {
                Pull::Sample(s) => Ok(Some(s)),
                Pull::Empty => Ok(None),
                Pull::Failed => Err(PortReceiveError::TransportFailure),
            };
        }
        let mut failed = false;
        for i in 0..self.sources.len() {
            if self.sources[i].staged.is_none() {
                match self.pull(i) {
                    Pull::Sample(s) => self.sources[i].staged = Some(s),
                    Pull::Empty => {}
                    Pull::Failed => failed = true,
                }
            }
        }
        let best = self
            .sources
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.staged.as_ref().map(|x| (Self::stamp(x), i)))
            .min();
        match best {
            Some((_, i)) => Ok(self.sources[i].staged.take()),
            None if failed => Err(PortReceiveError::TransportFailure),
            None => Ok(None),
        }
    }

    fn next_last(&mut self) -> Result<Option<Received>, PortReceiveError> {
        let mut failed = false;
        for i in 0..self.sources.len() {
            loop {
                match self.pull(i) {
                    Pull::Sample(s) => {
                        if self.sources[i].staged.replace(s).is_some() {
                            PortCounters::bump(&self.counters.overwritten);
                        }
                    }
                    Pull::Empty => break,
                    Pull::Failed => {
                        failed = true;
                        break;
                    }
                }
            }
        }
        let best = self
            .sources
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.staged.as_ref().map(|x| (Self::stamp(x), i)))
            .max();
        let Some((_, winner)) = best else {
            return if failed {
                Err(PortReceiveError::TransportFailure)
            } else {
                Ok(None)
            };
        };
        for (i, s) in self.sources.iter_mut().enumerate() {
            if i != winner && s.staged.take().is_some() {
                PortCounters::bump(&self.counters.overwritten);
            }
        }
        Ok(self.sources[winner].staged.take())
    }

    fn next_lifo(&mut self) -> Result<Option<Received>, PortReceiveError> {
        let mut failed = false;
        for i in 0..self.sources.len() {
            loop {
                match self.pull(i) {
                    Pull::Sample(s) => {
                        // Keep the stack ordered by send time (usually an append).
                        let t = Self::stamp(&s);
                        let at = self
                            .stack
                            .iter()
                            .rposition(|x| Self::stamp(x) <= t)
                            .map_or(0, |p| p + 1);
                        self.stack.insert(at, s);
                        if self.stack.len() > self.stack_size {
                            self.stack.remove(0);
                            PortCounters::bump(&self.counters.dropped);
                        }
                    }
                    Pull::Empty => break,
                    Pull::Failed => {
                        failed = true;
                        break;
                    }
                }
            }
        }
        match self.stack.pop() {
            Some(s) => Ok(Some(s)),
            None if failed => Err(PortReceiveError::TransportFailure),
            None => Ok(None),
        }
    }
}

impl RawSubscriber for IoxSubscriber {
    #[inline]
    fn receive(&mut self) -> Result<Option<RawSample>, PortReceiveError> {
        if self.held.is_some() {
            // The previous sample was not released (the typed API cannot do this).
            return Err(PortReceiveError::TransportFailure);
        }
        let next = match self.policy {
            InputPolicy::Fifo { .. } => self.next_fifo()?,
            InputPolicy::Last => self.next_last()?,
            InputPolicy::Lifo { .. } => self.next_lifo()?,
        };
        let Some(s) = next else {
            return Ok(None);
        };
        let bytes = s.user_header().bytes as usize;
        let Some(ptr) = NonNull::new(s.payload().as_ptr().cast::<u8>().cast_mut()) else {
            return Err(PortReceiveError::TransportFailure);
        };
        self.held = Some(s);
        PortCounters::bump(&self.counters.received);
        Ok(Some(RawSample {
            ptr,
            bytes,
            handle: 0,
        }))
    }

    #[inline]
    fn release(&mut self, _sample: RawSample) {
        self.held = None;
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}
