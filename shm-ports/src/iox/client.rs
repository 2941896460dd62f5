//! A required service port: an iceoryx2 client of the one provided port it is connected to.
//!
//! A call loans a request, writes the method index, the caller index and the call number into
//! the request header, sends it and notifies the provider's request event. Its response is
//! copied into the caller's buffer. `wait_response` spins for a configured while, then sleeps on
//! the port's own response event (never sleep-polls); at the timeout it removes dead peers and
//! tells a provider that died ([`PortCallError::NoProvider`]) from a slow one
//! ([`PortCallError::Timeout`]).

use std::mem::MaybeUninit;
use std::ptr::NonNull;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::LoanError;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::PortFactory;
use iceoryx2::request_mut_uninit::RequestMutUninit;
use rt_executor::MonoTime;
use rt_executor::port::{
    CallId, MethodDecl, PortCallError, PortCounters, PortReceiveError, PortSendError, RawClient,
    RawLoan,
};

use super::wire::{
    EVENT_ARRIVED, EventService, FLAG_NOTIFY_CALLER, RequestHeader, ResponseHeader, RrService,
    STATUS_OK, Svc,
};
use crate::common::slots::{Calls, check_request, request_bytes};
use crate::common::{LINE, Line64, counters, lines_for, send_failed};

type Pending = PendingResponse<Svc, [Line64], RequestHeader, [Line64], ResponseHeader>;
type Loaned = RequestMutUninit<Svc, [MaybeUninit<Line64>], RequestHeader, [Line64], ResponseHeader>;

/// How a blocking call waits for its response.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CallWait {
    /// Sleep on the response event at once (lowest CPU use).
    Block,
    /// Spin this long, then sleep on the response event.
    SpinThenBlock(Duration),
    /// Spin until the response or the timeout (lowest latency; occupies a core).
    Spin,
}

impl CallWait {
    /// Until when a call made at `start` with `timeout` spins before it sleeps: at once for
    /// `Block`, the spin (at most the timeout) for `SpinThenBlock`, the deadline for `Spin`.
    pub(crate) fn spin_until(self, start: MonoTime, timeout: Duration) -> MonoTime {
        match self {
            CallWait::Block => start,
            CallWait::SpinThenBlock(d) => start + d.min(timeout),
            CallWait::Spin => start + timeout,
        }
    }
}

impl Default for CallWait {
    fn default() -> Self {
        CallWait::SpinThenBlock(Duration::from_micros(20))
    }
}

pub(crate) struct IoxClient {
    client: Client<Svc, [Line64], RequestHeader, [Line64], ResponseHeader>,
    loan: Option<Loaned>,
    calls: Calls<Pending>,
    listener: Listener<Svc>,
    provider: Notifier<Svc>,
    methods: Vec<MethodDecl>,
    caller: u16,
    wait: CallWait,
    node: Arc<Mutex<Node<Svc>>>,
    counters: Arc<PortCounters>,
    factory: RrService,
    _events: Vec<EventService>,
}

// SAFETY: as for `IoxPublisher`: the client, its loaned request and pending responses, the
// listener and the notifier own every `PoolRc` handle of their state, all inside this struct,
// which is not `Sync`.
unsafe impl Send for IoxClient {}

impl IoxClient {
    #[allow(clippy::too_many_arguments, clippy::type_complexity)]
    pub(crate) fn new(
        client: Client<Svc, [Line64], RequestHeader, [Line64], ResponseHeader>,
        listener: Listener<Svc>,
        provider: Notifier<Svc>,
        methods: Vec<MethodDecl>,
        caller: u16,
        wait: CallWait,
        node: Arc<Mutex<Node<Svc>>>,
        factory: RrService,
        events: Vec<EventService>,
    ) -> Self {
        IoxClient {
            client,
            loan: None,
            calls: Calls::default(),
            listener,
            provider,
            methods,
            caller,
            wait,
            node,
            counters: counters(),
            factory,
            _events: events,
        }
    }

    fn fail(&self, e: PortSendError) -> PortSendError {
        send_failed(&self.counters, e)
    }

    /// Takes the response of the call in `slot` if it has arrived.
    fn take(&mut self, slot: usize, out: &mut [u8]) -> Result<Option<usize>, PortCallError> {
        let Some((call, pending)) = self.calls.get(slot) else {
            return Err(PortCallError::UnknownCall);
        };
        loop {
            let r = match pending.receive() {
                Ok(Some(r)) => r,
                Ok(None) => break,
                Err(_) => {
                    self.calls.remove(slot);
                    return Err(PortCallError::Receive(PortReceiveError::TransportFailure));
                }
            };
            let h = *r.user_header();
            if h.call != call {
                continue; // a late answer of a cancelled call that reused the slot
            }
            let lines = r.payload();
            let n = h.bytes as usize;
            let result = if h.status != STATUS_OK {
                Err(PortCallError::Failed)
            } else if n > lines.len() * LINE || n > out.len() {
                PortCounters::bump(&self.counters.malformed);
                Err(PortCallError::Receive(PortReceiveError::Malformed))
            } else {
                // SAFETY: the response holds `n` initialised bytes (checked against its lines),
                // `out` has room for them, and the two do not overlap.
                unsafe {
                    std::ptr::copy_nonoverlapping(lines.as_ptr().cast::<u8>(), out.as_mut_ptr(), n)
                };
                Ok(Some(n))
            };
            drop(r);
            self.calls.remove(slot);
            if result.is_ok() {
                PortCounters::bump(&self.counters.received);
            }
            return result;
        }
        // `is_connected` is also false while the response channel is still being set up, so
        // only believe it when the service has no provider at all (it died and was cleaned up).
        if self.factory.dynamic_config().number_of_servers() == 0 && !pending.is_connected() {
            // No provider holds the request any more, and none answered.
            self.calls.remove(slot);
            return Err(PortCallError::NoProvider);
        }
        Ok(None)
    }

    fn provider_count(&self) -> usize {
        self.factory.dynamic_config().number_of_servers()
    }
}

impl RawClient for IoxClient {
    fn loan_request(&mut self, method: u16, len: usize) -> Result<RawLoan, PortSendError> {
        let (m, bytes) = match check_request(&self.methods, method, len, self.loan.is_some()) {
            Ok(v) => v,
            Err(e) => return Err(self.fail(e)),
        };
        let mut r = match self.client.loan_slice_uninit(lines_for(bytes)) {
            Ok(r) => r,
            Err(LoanError::ExceedsMaxLoanSize) => {
                return Err(self.fail(PortSendError::TooLarge {
                    requested: len,
                    max: m.max_len,
                }));
            }
            Err(LoanError::OutOfMemory | LoanError::ExceedsMaxLoans) => {
                return Err(self.fail(PortSendError::OutOfSamples));
            }
            Err(_) => return Err(self.fail(PortSendError::TransportFailure)),
        };
        r.user_header_mut().method = method;
        let lines = r.payload_mut();
        let available = lines.len() * LINE;
        let Some(ptr) = NonNull::new(lines.as_mut_ptr().cast::<u8>()) else {
            return Err(self.fail(PortSendError::TransportFailure));
        };
        self.loan = Some(r);
        Ok(RawLoan {
            ptr,
            bytes: available,
            len,
            handle: 0,
        })
    }

    fn send_request(&mut self, _loan: RawLoan, len: usize) -> Result<CallId, PortSendError> {
        let Some(mut r) = self.loan.take() else {
            return Err(self.fail(PortSendError::TransportFailure));
        };
        let slot = match self.calls.free() {
            Ok(s) => s,
            Err(e) => return Err(self.fail(e)),
        };
        let method = r.user_header().method;
        let bytes = request_bytes(&self.methods, method, len);
        let call = self.calls.next_number();
        *r.user_header_mut() = RequestHeader {
            method,
            caller: self.caller,
            // A spinning caller never sleeps: spare the provider the notification.
            flags: if self.wait == CallWait::Spin {
                0
            } else {
                FLAG_NOTIFY_CALLER
            },
            call,
            bytes: bytes as u64,
        };
        // SAFETY: the caller wrote the request bytes; the rest of the lines are plain bytes.
        let r = unsafe { r.assume_init() };
        let pending = match r.send() {
            Ok(p) => p,
            Err(_) => return Err(self.fail(PortSendError::TransportFailure)),
        };
        if pending.number_of_server_connections() == 0 {
            return Err(self.fail(PortSendError::TransportFailure));
        }
        let id = self.calls.insert(slot, pending);
        PortCounters::bump(&self.counters.sent);
        let _ = self.provider.notify_with_custom_event_id(EVENT_ARRIVED);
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
        self.take(slot, out)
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
        let start = MonoTime::now();
        let deadline = start + timeout;
        let spin_until = self.wait.spin_until(start, timeout);
        loop {
            if let Some(n) = self.take(slot, out)? {
                return Ok(n);
            }
            let now = MonoTime::now();
            if now >= deadline {
                break;
            }
            if now < spin_until {
                std::hint::spin_loop();
                continue;
            }
            // Sleep until the provider notifies (or a dead peer is reported, or the timeout).
            let left = deadline.saturating_since(now);
            let _ = self.listener.timed_wait(|_| {}, left);
        }
        // Timed out: remove dead peers, then tell a dead provider from a slow one.
        let cleaned = match self.node.lock() {
            Ok(n) => n.try_cleanup_dead_nodes().cleanups,
            Err(p) => p.into_inner().try_cleanup_dead_nodes().cleanups,
        };
        let r = self.take(slot, out);
        match r {
            Ok(Some(n)) => Ok(n),
            Err(e) => Err(e),
            Ok(None) => {
                self.calls.remove(slot);
                if cleaned > 0 || self.provider_count() == 0 {
                    Err(PortCallError::NoProvider)
                } else {
                    Err(PortCallError::Timeout)
                }
            }
        }
    }

    fn cancel(&mut self, call: CallId) {
        self.calls.cancel(call);
    }

    fn is_connected(&self) -> bool {
        self.provider_count() > 0
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}
