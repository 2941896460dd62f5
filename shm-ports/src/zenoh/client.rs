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
//!   ([`super::ZenohPortsBuilder::query_timeout`]): [`PortCallError::Timeout`].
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
use zenoh::query::{Querier, Reply};

use super::parts::{AlignedBuf, Keep, copy_payload};
use super::wire::{CallHeader, ZENOH_TIMEOUT};
use crate::common::slots::{Calls, check_request, request_bytes};
use crate::common::{counters, max_request_bytes, send_failed};

pub(crate) struct ZenohClient {
    querier: Querier<'static>,
    buf: AlignedBuf,
    max_request: usize,
    loan: Option<(u16, usize)>,
    calls: Calls<FifoChannelHandler<Reply>>,
    methods: Vec<MethodDecl>,
    caller: u16,
    type_hash: u64,
    counters: Arc<PortCounters>,
    _keep: Keep,
}

impl ZenohClient {
    pub(crate) fn new(
        querier: Querier<'static>,
        methods: Vec<MethodDecl>,
        caller: u16,
        type_hash: u64,
        keep: Keep,
    ) -> Self {
        let max_request = max_request_bytes(&methods);
        ZenohClient {
            querier,
            buf: AlignedBuf::up_to(max_request),
            max_request,
            loan: None,
            calls: Calls::default(),
            methods,
            caller,
            type_hash,
            counters: counters(),
            _keep: keep,
        }
    }

    fn fail(&self, e: PortSendError) -> PortSendError {
        send_failed(&self.counters, e)
    }

    /// Turns one reply into the call's result.
    fn finish(
        &mut self,
        slot: usize,
        reply: Reply,
        out: &mut [u8],
    ) -> Result<usize, PortCallError> {
        self.calls.remove(slot);
        match reply.result() {
            Ok(sample) => {
                let p = sample.payload();
                let n = p.len();
                if n > out.len() {
                    PortCounters::bump(&self.counters.malformed);
                    return Err(PortCallError::Receive(PortReceiveError::Malformed));
                }
                copy_payload(p, out);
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
        let (m, bytes) = match check_request(&self.methods, method, len, self.loan.is_some()) {
            Ok(v) => v,
            Err(e) => return Err(self.fail(e)),
        };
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
        let slot = match self.calls.free() {
            Ok(s) => s,
            Err(e) => return Err(self.fail(e)),
        };
        let bytes = request_bytes(&self.methods, method, len);
        if bytes > self.buf.capacity() {
            return Err(self.fail(PortSendError::TooLarge {
                requested: len,
                max: self.buf.capacity(),
            }));
        }
        let call = self.calls.next_number();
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
        let id = self.calls.insert(slot, replies);
        PortCounters::bump(&self.counters.sent);
        Ok(id)
    }

    fn discard_request(&mut self, _loan: RawLoan) {
        self.loan = None;
    }

    fn poll_response(
        &mut self,
        call: CallId,
        out: &mut [u8],
    ) -> Result<Option<usize>, PortCallError> {
        let Some(slot) = self.calls.slot_of(call) else {
            return Err(PortCallError::UnknownCall);
        };
        let r = match self.calls.get(slot) {
            Some((_, replies)) => replies.try_recv(),
            None => return Err(PortCallError::UnknownCall),
        };
        match r {
            Ok(Some(reply)) => self.finish(slot, reply, out).map(Some),
            Ok(None) => Ok(None),
            Err(_) => {
                // The query ended without a reply: nobody answers this key.
                self.calls.remove(slot);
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
        let Some(slot) = self.calls.slot_of(call) else {
            return Err(PortCallError::UnknownCall);
        };
        let deadline = Instant::now() + timeout;
        let r = match self.calls.get(slot) {
            Some((_, replies)) => replies.recv_deadline(deadline),
            None => return Err(PortCallError::UnknownCall),
        };
        self.calls.remove(slot);
        match r {
            Ok(Some(reply)) => self.finish(slot, reply, out),
            Ok(None) => Err(PortCallError::Timeout),
            Err(_) => Err(PortCallError::NoProvider),
        }
    }

    fn cancel(&mut self, call: CallId) {
        self.calls.cancel(call);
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
