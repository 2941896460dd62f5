//! A required service port over Zenoh: a querier on the provided port's key expression.
//!
//! A call is one Zenoh query: the request bytes are its payload, a [`CallHeader`] its
//! attachment (method, caller index, call number, type hash). Its replies arrive in a small
//! channel of the call. The answers:
//!
//! * a reply: the response, copied into the caller's buffer;
//! * an error reply from the provider: [`PortCallError::Failed`] (rejected or malformed);
//! * the query ends without a reply: [`PortCallError::NoProvider`] — no queryable matched (the
//!   provider is not running, or its link closed: a killed process' socket is closed by its
//!   kernel, so Zenoh ends the query at once);
//! * nothing within the wait's timeout, or Zenoh's own query timeout
//!   ([`super::ZenohTransportBuilder::query_timeout`]): [`PortCallError::Timeout`].
//!
//! `wait_response` sleeps on the call's channel (no spinning); `poll_response` never blocks.

use std::sync::Arc;
use std::time::{Duration, Instant};

use rt_executor::port::{
    CallId, MethodDecl, PortCallError, PortCounters, PortReceiveError, PortSendError, RawClient,
    RawLoan,
};
use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::handlers::{FifoChannel, FifoChannelHandler};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::query::{Querier, Reply};

use super::AlignedBuf;
use super::wire::{CallHeader, ZENOH_TIMEOUT};

/// Calls a required port can have outstanding at once.
pub(crate) const MAX_PENDING: usize = 4;

struct Outstanding {
    call: u64,
    replies: FifoChannelHandler<Reply>,
}

pub(crate) struct ZenohClient {
    querier: Querier<'static>,
    buf: AlignedBuf,
    max_request: usize,
    loan: Option<(u16, usize)>,
    pending: [Option<Outstanding>; MAX_PENDING],
    methods: Vec<MethodDecl>,
    caller: u16,
    next_call: u64,
    type_hash: u64,
    counters: Arc<PortCounters>,
    _token: LivelinessToken,
    _watch: Vec<Subscriber<()>>,
    _session: zenoh::Session,
}

impl ZenohClient {
    pub(crate) fn new(
        querier: Querier<'static>,
        methods: Vec<MethodDecl>,
        caller: u16,
        type_hash: u64,
        token: LivelinessToken,
        watch: Vec<Subscriber<()>>,
        session: zenoh::Session,
    ) -> Self {
        let max_request = methods
            .iter()
            .map(|m| m.request.bytes_for(m.max_len.max(1)))
            .max()
            .unwrap_or(0);
        ZenohClient {
            querier,
            buf: AlignedBuf::up_to(max_request),
            max_request,
            loan: None,
            pending: Default::default(),
            methods,
            caller,
            next_call: 1,
            type_hash,
            counters: Arc::new(PortCounters::default()),
            _token: token,
            _watch: watch,
            _session: session,
        }
    }

    fn fail(&self, e: PortSendError) -> PortSendError {
        PortCounters::bump(&self.counters.send_failures);
        e
    }

    fn slot_of(&self, call: CallId) -> Option<usize> {
        let slot = (call.0 & 0xff) as usize;
        match self.pending.get(slot) {
            Some(Some(o)) if o.call == call.0 >> 8 => Some(slot),
            _ => None,
        }
    }

    /// Turns one reply into the call's result.
    fn finish(
        &mut self,
        slot: usize,
        reply: Reply,
        out: &mut [u8],
    ) -> Result<usize, PortCallError> {
        self.pending[slot] = None;
        match reply.result() {
            Ok(sample) => {
                let p = sample.payload();
                let n = p.len();
                if n > out.len() {
                    PortCounters::bump(&self.counters.malformed);
                    return Err(PortCallError::Receive(PortReceiveError::Malformed));
                }
                let mut at = 0;
                for s in p.slices() {
                    out[at..at + s.len()].copy_from_slice(s);
                    at += s.len();
                }
                PortCounters::bump(&self.counters.received);
                Ok(n)
            }
            Err(e) if e.payload().to_bytes().as_ref() == ZENOH_TIMEOUT => {
                Err(PortCallError::Timeout)
            }
            Err(_) => Err(PortCallError::Failed),
        }
    }
}

impl RawClient for ZenohClient {
    fn loan_request(&mut self, method: u16, len: usize) -> Result<RawLoan, PortSendError> {
        let Some(m) = self.methods.get(usize::from(method)) else {
            return Err(self.fail(PortSendError::TransportFailure));
        };
        if m.request.slice && len > m.max_len.max(1) {
            return Err(self.fail(PortSendError::TooLarge {
                requested: len,
                max: m.max_len,
            }));
        }
        if self.loan.is_some() {
            return Err(self.fail(PortSendError::OutOfSamples));
        }
        let bytes = m.request.bytes_for(len);
        if !self.buf.reserve(bytes, self.max_request) {
            return Err(self.fail(PortSendError::TooLarge {
                requested: len,
                max: m.max_len,
            }));
        }
        self.loan = Some((method, len));
        Ok(RawLoan {
            ptr: self.buf.ptr(),
            bytes: self.buf.capacity(),
            len,
            handle: 0,
        })
    }

    fn send_request(&mut self, _loan: RawLoan, len: usize) -> Result<CallId, PortSendError> {
        let Some((method, _)) = self.loan.take() else {
            return Err(self.fail(PortSendError::TransportFailure));
        };
        let Some(slot) = self.pending.iter().position(Option::is_none) else {
            return Err(self.fail(PortSendError::OutOfSamples));
        };
        let bytes = self
            .methods
            .get(usize::from(method))
            .map_or(0, |m| m.request.bytes_for(len));
        if bytes > self.buf.capacity() {
            return Err(self.fail(PortSendError::TooLarge {
                requested: len,
                max: self.buf.capacity(),
            }));
        }
        let call = self.next_call;
        let header = CallHeader {
            method,
            caller: self.caller,
            flags: 0,
            call,
            type_hash: self.type_hash,
        };
        let replies = match self
            .querier
            .get()
            .payload(ZBytes::from(&self.buf.bytes()[..bytes]))
            .attachment(ZBytes::from(header.encode()))
            .with(FifoChannel::new(2))
            .wait()
        {
            Ok(r) => r,
            Err(_) => return Err(self.fail(PortSendError::TransportFailure)),
        };
        self.next_call += 1;
        self.pending[slot] = Some(Outstanding { call, replies });
        PortCounters::bump(&self.counters.sent);
        Ok(CallId((call << 8) | slot as u64))
    }

    fn discard_request(&mut self, _loan: RawLoan) {
        self.loan = None;
    }

    fn poll_response(
        &mut self,
        call: CallId,
        out: &mut [u8],
    ) -> Result<Option<usize>, PortCallError> {
        let Some(slot) = self.slot_of(call) else {
            return Err(PortCallError::UnknownCall);
        };
        let r = match &self.pending[slot] {
            Some(o) => o.replies.try_recv(),
            None => return Err(PortCallError::UnknownCall),
        };
        match r {
            Ok(Some(reply)) => self.finish(slot, reply, out).map(Some),
            Ok(None) => Ok(None),
            Err(_) => {
                // The query ended without a reply: nobody answers this key.
                self.pending[slot] = None;
                Err(PortCallError::NoProvider)
            }
        }
    }

    fn wait_response(
        &mut self,
        call: CallId,
        out: &mut [u8],
        timeout: Duration,
    ) -> Result<usize, PortCallError> {
        let Some(slot) = self.slot_of(call) else {
            return Err(PortCallError::UnknownCall);
        };
        let deadline = Instant::now() + timeout;
        let r = match &self.pending[slot] {
            Some(o) => o.replies.recv_deadline(deadline),
            None => return Err(PortCallError::UnknownCall),
        };
        match r {
            Ok(Some(reply)) => self.finish(slot, reply, out),
            Ok(None) => {
                self.pending[slot] = None;
                Err(PortCallError::Timeout)
            }
            Err(_) => {
                self.pending[slot] = None;
                Err(PortCallError::NoProvider)
            }
        }
    }

    fn cancel(&mut self, call: CallId) {
        if let Some(slot) = self.slot_of(call) {
            self.pending[slot] = None;
        }
    }

    fn is_connected(&self) -> bool {
        self.querier
            .matching_status()
            .wait()
            .map(|s| s.matching())
            .unwrap_or(false)
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}
