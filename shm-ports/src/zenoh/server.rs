//! A provided service port over Zenoh: a queryable on the port's key expression.
//!
//! The queryable's callback (on a Zenoh thread) queues the query (at most [`MAX_QUEUED`]; more
//! are refused with an error reply and counted as dropped) and signals the port's wake-up; the
//! port service thread (`opros-zenoh`) calls the `Wake`, which runs `on_request` there unless the
//! component is busy (then the thread inside its callback runs it right after). `receive` copies
//! the request into a 64-byte-aligned buffer of the slot that holds it; `respond` replies on the
//! query and drops it, which tells the caller the call is complete.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use rt_executor::port::{PortCounters, PortReceiveError, PortSendError, RawRequest, RawServer};
use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::query::{Query, Queryable};

use super::AlignedBuf;
use super::dispatch::WakeRegistration;
use super::wire::{CallHeader, MALFORMED, REJECTED};

/// Requests a provided port holds at once (the engine answers each before taking the next).
pub(crate) const MAX_HELD: usize = 4;
/// Requests queued before `on_request` takes them.
pub(crate) const MAX_QUEUED: usize = 64;

/// What the queryable callback and the server share.
pub(crate) struct Backlog {
    queue: Mutex<VecDeque<Query>>,
    pub(crate) counters: Arc<PortCounters>,
}

impl Backlog {
    pub(crate) fn new() -> Arc<Backlog> {
        Arc::new(Backlog {
            queue: Mutex::new(VecDeque::with_capacity(MAX_QUEUED)),
            counters: Arc::new(PortCounters::default()),
        })
    }

    /// The queryable callback. Returns whether the query was queued.
    pub(crate) fn push(&self, query: Query) -> bool {
        let mut q = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        if q.len() >= MAX_QUEUED {
            drop(q);
            PortCounters::bump(&self.counters.dropped);
            let _ = query.reply_err(REJECTED).wait();
            return false;
        }
        q.push_back(query);
        true
    }

    fn pop(&self) -> Option<Query> {
        self.queue
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .pop_front()
    }
}

struct Held {
    query: Query,
}

pub(crate) struct ZenohServer {
    backlog: Arc<Backlog>,
    held: [Option<Held>; MAX_HELD],
    bufs: [AlignedBuf; MAX_HELD],
    methods: usize,
    max_request: usize,
    max_response: usize,
    type_hash: u64,
    _queryable: Queryable<()>,
    _wake: WakeRegistration,
    _token: LivelinessToken,
    _watch: Vec<Subscriber<()>>,
    _session: zenoh::Session,
}

impl ZenohServer {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        backlog: Arc<Backlog>,
        queryable: Queryable<()>,
        methods: usize,
        max_request: usize,
        max_response: usize,
        type_hash: u64,
        wake: WakeRegistration,
        token: LivelinessToken,
        watch: Vec<Subscriber<()>>,
        session: zenoh::Session,
    ) -> Self {
        ZenohServer {
            backlog,
            held: Default::default(),
            bufs: std::array::from_fn(|_| AlignedBuf::up_to(max_request)),
            methods,
            max_request,
            max_response,
            type_hash,
            _queryable: queryable,
            _wake: wake,
            _token: token,
            _watch: watch,
            _session: session,
        }
    }

    fn answer(
        &mut self,
        request: RawRequest,
        response: Result<&[u8], &[u8]>,
    ) -> Result<(), PortSendError> {
        let Some(held) = self
            .held
            .get_mut(request.handle as usize)
            .and_then(Option::take)
        else {
            return Err(PortSendError::TransportFailure);
        };
        let q = held.query;
        let r = match response {
            Ok(bytes) => {
                if bytes.len() > self.max_response {
                    let _ = q.reply_err(REJECTED).wait();
                    PortCounters::bump(&self.backlog.counters.send_failures);
                    return Err(PortSendError::TooLarge {
                        requested: bytes.len(),
                        max: self.max_response,
                    });
                }
                q.reply(q.key_expr().clone(), ZBytes::from(bytes)).wait()
            }
            Err(e) => q.reply_err(e).wait(),
        };
        // Dropping the query tells the caller that no other reply follows.
        drop(q);
        match r {
            Ok(()) => {
                PortCounters::bump(&self.backlog.counters.sent);
                Ok(())
            }
            Err(_) => {
                PortCounters::bump(&self.backlog.counters.send_failures);
                Err(PortSendError::TransportFailure)
            }
        }
    }
}

impl RawServer for ZenohServer {
    fn receive(&mut self) -> Result<Option<RawRequest>, PortReceiveError> {
        let Some(slot) = self.held.iter().position(Option::is_none) else {
            return Ok(None);
        };
        loop {
            let Some(query) = self.backlog.pop() else {
                return Ok(None);
            };
            let header = query
                .attachment()
                .and_then(|a| CallHeader::decode(&a.to_bytes()));
            let n = query.payload().map_or(0, ZBytes::len);
            let ok = header.is_some_and(|h| {
                h.type_hash == self.type_hash && usize::from(h.method) < self.methods
            }) && n <= self.max_request;
            let (Some(h), true) = (header, ok) else {
                PortCounters::bump(&self.backlog.counters.malformed);
                let _ = query.reply_err(MALFORMED).wait();
                continue;
            };
            let buf = &mut self.bufs[slot];
            // Grows once per doubling up to the largest request (at most the declared maximum).
            buf.reserve(n, self.max_request);
            if let Some(p) = query.payload() {
                let dst = buf.bytes_mut();
                let mut at = 0;
                for s in p.slices() {
                    dst[at..at + s.len()].copy_from_slice(s);
                    at += s.len();
                }
            }
            let ptr = buf.ptr();
            self.held[slot] = Some(Held { query });
            PortCounters::bump(&self.backlog.counters.received);
            return Ok(Some(RawRequest {
                method: h.method,
                ptr,
                bytes: n,
                handle: slot as u64,
            }));
        }
    }

    fn respond(&mut self, request: RawRequest, response: &[u8]) -> Result<(), PortSendError> {
        self.answer(request, Ok(response))
    }

    fn reject(&mut self, request: RawRequest) {
        let _ = self.answer(request, Err(REJECTED));
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.backlog.counters
    }
}
