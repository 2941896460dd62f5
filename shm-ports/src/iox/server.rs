//! A provided service port: an iceoryx2 server. Requests arrive with the method index and the
//! caller's index in the request header; each is answered (or rejected) with one response, after
//! which the caller's response event is notified.

use std::mem::MaybeUninit;
use std::ptr::NonNull;
use std::sync::Arc;

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use rt_executor::port::{PortCounters, PortReceiveError, PortSendError, RawRequest, RawServer};

use super::thread::WakeRegistration;
use super::wire::{
    EVENT_ARRIVED, EventService, FLAG_NOTIFY_CALLER, RequestHeader, ResponseHeader, RrService,
    STATUS_FAILED, STATUS_OK, Svc,
};
use crate::common::slots::{MAX_HELD_REQUESTS, Slots};
use crate::common::{LINE, Line64, counters, lines_for};

type Active = ActiveRequest<Svc, [Line64], RequestHeader, [Line64], ResponseHeader>;

pub(crate) struct IoxServer {
    server: Server<Svc, [Line64], RequestHeader, [Line64], ResponseHeader>,
    held: Slots<Active, MAX_HELD_REQUESTS>,
    /// The response events of the callers, by caller index.
    callers: Vec<Option<Notifier<Svc>>>,
    max_response: usize,
    counters: Arc<PortCounters>,
    _factory: RrService,
    _events: Vec<EventService>,
    _wake: Option<WakeRegistration>,
}

// SAFETY: as for `IoxPublisher`: the server, its held requests (and the responses loaned from
// them) and the callers' notifiers own every `PoolRc` handle of their state, all inside this
// struct, which is not `Sync`.
unsafe impl Send for IoxServer {}

impl IoxServer {
    #[allow(clippy::type_complexity)]
    pub(crate) fn new(
        server: Server<Svc, [Line64], RequestHeader, [Line64], ResponseHeader>,
        callers: Vec<Option<Notifier<Svc>>>,
        max_response: usize,
        factory: RrService,
        events: Vec<EventService>,
        wake: Option<WakeRegistration>,
    ) -> Self {
        IoxServer {
            server,
            held: Slots::default(),
            callers,
            max_response,
            counters: counters(),
            _factory: factory,
            _events: events,
            _wake: wake,
        }
    }

    fn answer(
        &mut self,
        request: RawRequest,
        status: u32,
        response: &[u8],
    ) -> Result<(), PortSendError> {
        let Some(active) = self.held.take(request.handle) else {
            return Err(PortSendError::TransportFailure);
        };
        if response.len() > self.max_response {
            let _ = answer_with(&active, STATUS_FAILED, &[]);
            PortCounters::bump(&self.counters.send_failures);
            return Err(PortSendError::TooLarge {
                requested: response.len(),
                max: self.max_response,
            });
        }
        let caller = usize::from(active.user_header().caller);
        let notify = active.user_header().flags & FLAG_NOTIFY_CALLER != 0;
        let r = answer_with(&active, status, response);
        drop(active);
        match r {
            Ok(()) => {
                PortCounters::bump(&self.counters.sent);
                if notify && let Some(Some(n)) = self.callers.get(caller) {
                    let _ = n.notify_with_custom_event_id(EVENT_ARRIVED);
                }
                Ok(())
            }
            Err(e) => {
                PortCounters::bump(&self.counters.send_failures);
                Err(e)
            }
        }
    }
}

fn answer_with(active: &Active, status: u32, response: &[u8]) -> Result<(), PortSendError> {
    let mut r = match active.loan_slice_uninit(lines_for(response.len())) {
        Ok(r) => r,
        Err(_) => return Err(PortSendError::OutOfSamples),
    };
    let call = active.user_header().call;
    let lines: &mut [MaybeUninit<Line64>] = r.payload_mut();
    // SAFETY: the loaned lines hold at least `response.len()` bytes (lines_for rounds up), are
    // exclusively ours, and do not overlap `response`.
    unsafe {
        std::ptr::copy_nonoverlapping(
            response.as_ptr(),
            lines.as_mut_ptr().cast::<u8>(),
            response.len(),
        )
    };
    *r.user_header_mut() = ResponseHeader {
        status,
        reserved: 0,
        call,
        bytes: response.len() as u64,
    };
    // SAFETY: the bytes the caller reads (`bytes`) were written above; the rest of the lines
    // are plain bytes nobody interprets.
    let r = unsafe { r.assume_init() };
    r.send().map_err(|_| PortSendError::TransportFailure)
}

impl RawServer for IoxServer {
    fn receive(&mut self) -> Result<Option<RawRequest>, PortReceiveError> {
        let Some(slot) = self.held.free() else {
            return Ok(None);
        };
        loop {
            let active = match self.server.receive() {
                Ok(Some(a)) => a,
                Ok(None) => return Ok(None),
                Err(_) => return Err(PortReceiveError::TransportFailure),
            };
            let h = *active.user_header();
            let lines = active.payload();
            if h.bytes as usize > lines.len() * LINE {
                PortCounters::bump(&self.counters.malformed);
                let _ = answer_with(&active, STATUS_FAILED, &[]);
                continue;
            }
            let Some(ptr) = NonNull::new(lines.as_ptr().cast::<u8>().cast_mut()) else {
                return Err(PortReceiveError::TransportFailure);
            };
            self.held.put(slot, active);
            PortCounters::bump(&self.counters.received);
            return Ok(Some(RawRequest {
                method: h.method,
                ptr,
                bytes: h.bytes as usize,
                handle: slot as u64,
            }));
        }
    }

    fn respond(&mut self, request: RawRequest, response: &[u8]) -> Result<(), PortSendError> {
        self.answer(request, STATUS_OK, response)
    }

    fn reject(&mut self, request: RawRequest) {
        let _ = self.answer(request, STATUS_FAILED, &[]);
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}
