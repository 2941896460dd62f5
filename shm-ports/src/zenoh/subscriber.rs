//! A data/event input over Zenoh: one Zenoh subscriber per connected output, whose callback
//! queues what arrives; the input policy picks what `receive` returns.
//!
//! * The callback (on a Zenoh thread) checks the attachment (header size, type hash, payload
//!   length), counts wire losses from the publisher's sequence numbers (a gap of `k` is `k`
//!   samples lost, per publisher and epoch), queues the sample and signals the port's wake-up.
//! * FIFO(n): each connected output has its own queue of `n`; a full queue drops its oldest
//!   (counted as `dropped`); with several outputs the one that arrived first is read first.
//! * LIFO(n): one stack of `n` for all outputs, newest first; overflow drops the oldest
//!   (`dropped`).
//! * LAST: each output's newest; a read returns the newest of all and counts what it replaced
//!   as `overwritten`; `None` until something newer arrives.
//! * `receive` copies the chosen payload into the port's 64-byte-aligned buffer and allocates
//!   nothing (the buffer holds 64 KiB from the start and grows once per doubling, up to
//!   `max_len` elements, when a larger payload first arrives); the copy is what makes the view
//!   aligned (Zenoh's buffers are not, and a large message arrives in fragments).
//!
//! The hosts share no clock, so samples are ordered by arrival here, and the first sample of a
//! publisher epoch an input sees starts its count: samples sent before the Zenoh route to this
//! input existed are not counted as lost (from then on every gap is).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use rt_executor::port::{InputPolicy, PortCounters, PortReceiveError, RawSample, RawSubscriber};
use zenoh::bytes::ZBytes;
use zenoh::pubsub::Subscriber;
use zenoh::sample::{Sample, SampleFields};

use super::dispatch::{WakeEntry, WakeRegistration};
use super::parts::{AlignedBuf, Keep, copy_payload};
use super::wire::DataHeader;

struct Entry {
    arrival: u64,
    payload: ZBytes,
}

#[derive(Default)]
struct SourceSeq {
    epoch: Option<u64>,
    next_seq: u64,
}

struct Queues {
    /// FIFO/LAST: one ring per connected output; LIFO: one ring for all.
    rings: Vec<VecDeque<Entry>>,
    seqs: Vec<SourceSeq>,
    arrivals: u64,
}

/// What the callbacks and the reader share.
pub(crate) struct Inbox {
    queues: Mutex<Queues>,
    policy: InputPolicy,
    capacity: usize,
    type_hash: u64,
    max_bytes: usize,
    counters: Arc<PortCounters>,
    /// Samples refused by the callback because of their type (another type on the same key).
    pub(crate) foreign: AtomicU64,
}

impl Inbox {
    pub(crate) fn new(
        sources: usize,
        policy: InputPolicy,
        type_hash: u64,
        max_bytes: usize,
    ) -> Arc<Inbox> {
        let capacity = crate::table::queue_len(policy);
        let rings = if matches!(policy, InputPolicy::Lifo { .. }) {
            1
        } else {
            sources.max(1)
        };
        Arc::new(Inbox {
            queues: Mutex::new(Queues {
                rings: (0..rings)
                    .map(|_| VecDeque::with_capacity(capacity + 1))
                    .collect(),
                seqs: (0..sources.max(1)).map(|_| SourceSeq::default()).collect(),
                arrivals: 0,
            }),
            policy,
            capacity,
            type_hash,
            max_bytes,
            counters: Arc::new(PortCounters::default()),
            foreign: AtomicU64::new(0),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Queues> {
        self.queues.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The subscriber callback of source `source`. Returns whether a sample was queued.
    pub(crate) fn push(&self, source: usize, sample: Sample) -> bool {
        let SampleFields {
            payload,
            attachment,
            ..
        } = sample.into();
        let header = attachment
            .as_ref()
            .and_then(|a| DataHeader::decode(&a.to_bytes()));
        let Some(h) = header else {
            PortCounters::bump(&self.counters.malformed);
            return false;
        };
        if h.type_hash != self.type_hash {
            PortCounters::bump(&self.counters.malformed);
            self.foreign.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        if h.bytes as usize != payload.len() || payload.len() > self.max_bytes {
            PortCounters::bump(&self.counters.malformed);
            return false;
        }
        let mut q = self.lock();
        let si = source.min(q.seqs.len() - 1);
        let s = &mut q.seqs[si];
        if s.epoch != Some(h.epoch) {
            s.epoch = Some(h.epoch);
            s.next_seq = h.seq + 1;
        } else if h.seq >= s.next_seq {
            let lost = h.seq - s.next_seq;
            if lost > 0 {
                self.counters.dropped.fetch_add(lost, Ordering::Relaxed);
            }
            s.next_seq = h.seq + 1;
        }
        q.arrivals += 1;
        let arrival = q.arrivals;
        let ring = if q.rings.len() == 1 {
            0
        } else {
            source.min(q.rings.len() - 1)
        };
        let r = &mut q.rings[ring];
        if r.len() >= self.capacity {
            r.pop_front();
            let c = if matches!(self.policy, InputPolicy::Last) {
                &self.counters.overwritten
            } else {
                &self.counters.dropped
            };
            PortCounters::bump(c);
        }
        r.push_back(Entry { arrival, payload });
        true
    }

    /// The next entry according to the policy.
    fn take(&self) -> Option<Entry> {
        let mut q = self.lock();
        match self.policy {
            InputPolicy::Fifo { .. } => {
                let best = q
                    .rings
                    .iter()
                    .enumerate()
                    .filter_map(|(i, r)| r.front().map(|e| (e.arrival, i)))
                    .min()?;
                q.rings[best.1].pop_front()
            }
            InputPolicy::Lifo { .. } => q.rings[0].pop_back(),
            InputPolicy::Last => {
                let best = q
                    .rings
                    .iter()
                    .enumerate()
                    .filter_map(|(i, r)| r.back().map(|e| (e.arrival, i)))
                    .max()?;
                let mut out = None;
                for (i, r) in q.rings.iter_mut().enumerate() {
                    if i == best.1 {
                        out = r.pop_back();
                    }
                    let n = r.len() as u64;
                    if n > 0 {
                        self.counters.overwritten.fetch_add(n, Ordering::Relaxed);
                    }
                    r.clear();
                }
                out
            }
        }
    }
}

pub(crate) struct ZenohSubscriber {
    inbox: Arc<Inbox>,
    buf: AlignedBuf,
    held: bool,
    _subscribers: Vec<Subscriber<()>>,
    _wake: Option<WakeRegistration>,
    _keep: Keep,
}

impl ZenohSubscriber {
    pub(crate) fn new(
        inbox: Arc<Inbox>,
        subscribers: Vec<Subscriber<()>>,
        wake: Option<WakeRegistration>,
        keep: Keep,
    ) -> Self {
        ZenohSubscriber {
            buf: AlignedBuf::up_to(inbox.max_bytes),
            inbox,
            held: false,
            _subscribers: subscribers,
            _wake: wake,
            _keep: keep,
        }
    }
}

/// The callback of one connected output.
pub(crate) fn callback(
    inbox: Arc<Inbox>,
    source: usize,
    wake: Option<Arc<WakeEntry>>,
) -> impl Fn(Sample) + Send + Sync + 'static {
    move |sample| {
        if inbox.push(source, sample)
            && let Some(w) = &wake
        {
            w.signal();
        }
    }
}

impl RawSubscriber for ZenohSubscriber {
    fn receive(&mut self) -> Result<Option<RawSample>, PortReceiveError> {
        if self.held {
            // The previous sample was not released (the typed API cannot do this).
            return Err(PortReceiveError::TransportFailure);
        }
        let Some(e) = self.inbox.take() else {
            return Ok(None);
        };
        let n = e.payload.len();
        if !self.buf.reserve(n, self.inbox.max_bytes) {
            PortCounters::bump(&self.inbox.counters.malformed);
            return Err(PortReceiveError::Malformed);
        }
        copy_payload(&e.payload, self.buf.bytes_mut());
        drop(e);
        self.held = true;
        PortCounters::bump(&self.inbox.counters.received);
        Ok(Some(RawSample {
            ptr: self.buf.ptr(),
            bytes: n,
            handle: 0,
        }))
    }

    fn release(&mut self, _sample: RawSample) {
        self.held = false;
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.inbox.counters
    }
}
