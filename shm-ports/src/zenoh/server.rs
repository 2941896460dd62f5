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
use zenoh::query::{Query, Queryable};

use super::dispatch::WakeRegistration;
use super::parts::{AlignedBuf, Keep, copy_payload};
use super::wire::{CallHeader, MALFORMED, REJECTED};
use crate::common::slots::{MAX_HELD_REQUESTS, Slots};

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

/// What a provided port accepts.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Limits {
    /// Methods of the service.
    pub methods: usize,
    /// Bytes of the largest request.
    pub max_request: usize,
    /// Bytes of the largest response.
    pub max_response: usize,
    /// The hash of the service type every request must carry.
    pub type_hash: u64,
}

pub(crate) struct ZenohServer {
    backlog: Arc<Backlog>,
    held: Slots<Query, MAX_HELD_REQUESTS>,
    bufs: [AlignedBuf; MAX_HELD_REQUESTS],
    limits: Limits,
    _queryable: Queryable<()>,
    _wake: WakeRegistration,
    _keep: Keep,
}

impl ZenohServer {
    pub(crate) fn new(
        backlog: Arc<Backlog>,
        queryable: Queryable<()>,
        limits: Limits,
        wake: WakeRegistration,
        keep: Keep,
    ) -> Self {
        ZenohServer {
            backlog,
            held: Slots::default(),
            bufs: std::array::from_fn(|_| AlignedBuf::up_to(limits.max_request)),
            limits,
            _queryable: queryable,
            _wake: wake,
            _keep: keep,
        }
    }

    fn answer(
        &mut self,
        request: RawRequest,
        response: Result<&[u8], &[u8]>,
    ) -> Result<(), PortSendError> {
        let Some(q) = self.held.take(request.handle) else {
            return Err(PortSendError::TransportFailure);
        };
        let r = match response {
            Ok(bytes) => {
                if bytes.len() > self.limits.max_response {
                    let _ = q.reply_err(REJECTED).wait();
                    PortCounters::bump(&self.backlog.counters.send_failures);
                    return Err(PortSendError::TooLarge {
                        requested: bytes.len(),
                        max: self.limits.max_response,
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
        let Some(slot) = self.held.free() else {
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
            let l = &self.limits;
            let ok = header
                .is_some_and(|h| h.type_hash == l.type_hash && usize::from(h.method) < l.methods)
                && n <= l.max_request;
            let (Some(h), true) = (header, ok) else {
                PortCounters::bump(&self.backlog.counters.malformed);
                let _ = query.reply_err(MALFORMED).wait();
                continue;
            };
            let buf = &mut self.bufs[slot];
            // Grows once per doubling up to the largest request (at most the declared maximum).
            buf.reserve(n, self.limits.max_request);
            if let Some(p) = query.payload() {
                copy_payload(p, buf.bytes_mut());
            }
            let ptr = buf.ptr();
            self.held.put(slot, query);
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
