//! Service ports in one process: the call slots of a required port, shared with the provided
//! port it calls.
//!
//! A required port owns [`MAX_PENDING`] call slots, each with a request and a response buffer
//! preallocated when it opens, and a [`Ring`] of slot indices towards its provider. A slot's
//! state word says who may touch its buffers:
//!
//! ```text
//!  FREE --loan--> LOANED --send--> QUEUED --provider takes it--> TAKEN --respond/reject--> DONE_*
//!    ^                                |                            |                          |
//!    |                              cancel                       cancel                 caller reads
//!    |                                v                            v                          |
//!    +------- provider frees it -- CANCELLED <---------------------+                          |
//!    +----------------------------------------------------------------------------------------+
//! ```
//!
//! Only the caller moves a slot out of FREE and out of DONE; only the provider moves it out of
//! QUEUED, TAKEN and CANCELLED. Every change that hands the buffers over is a release store or a
//! compare-and-swap, read with acquire.
//!
//! Waking: a send calls the provider's [`Wake`] on the caller's thread (so `on_request` may run
//! right there, before `send_request` returns). A caller that has waited longer than its spin
//! (`CallWait`) announces that it parks (`parked = 1`), re-checks its slot, and sleeps on the
//! futex word `parked`; a provider that answered reads `parked` (after its sequentially
//! consistent store of the state) and makes the futex system call only if the caller is parked.

use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use rt_executor::MonoTime;
use rt_executor::port::{
    CallId, MethodDecl, PortCallError, PortCounters, PortReceiveError, PortSendError, RawClient,
    RawLoan, RawRequest, RawServer, Wake,
};

use super::ring::{Lines, Ring};
use crate::common::slots::{MAX_HELD_REQUESTS, MAX_PENDING, Slots, check_request, request_bytes};
use crate::common::{LINE, TypeKey, counters, lines_for, send_failed};
use crate::iox::client::CallWait;
use crate::table::Endpoint;

const FREE: u32 = 0;
const LOANED: u32 = 1;
const QUEUED: u32 = 2;
const TAKEN: u32 = 3;
const CANCELLED: u32 = 4;
const DONE_OK: u32 = 5;
const DONE_FAILED: u32 = 6;
const DONE_NO_PROVIDER: u32 = 7;

/// The provider's liveness, as its callers see it.
const ALIVE: u32 = 0;
const DRAINING: u32 = 1;
const GONE: u32 = 2;

struct CallSlot {
    state: AtomicU32,
    method: AtomicU32,
    request_bytes: AtomicU64,
    response_bytes: AtomicU64,
}

/// What a required port shares with its provider.
pub(crate) struct CallerShared {
    slots: [CallSlot; MAX_PENDING],
    ring: Ring,
    /// 1 while the caller sleeps (or is about to) on this futex word.
    parked: AtomicU32,
    lines: Lines,
    request_lines: usize,
    response_lines: usize,
}

impl CallerShared {
    pub(crate) fn new(request_max: usize, response_max: usize) -> Result<CallerShared, String> {
        let request_lines = lines_for(request_max);
        let response_lines = lines_for(response_max);
        Ok(CallerShared {
            slots: std::array::from_fn(|_| CallSlot {
                state: AtomicU32::new(FREE),
                method: AtomicU32::new(0),
                request_bytes: AtomicU64::new(0),
                response_bytes: AtomicU64::new(0),
            }),
            ring: Ring::new(MAX_PENDING),
            parked: AtomicU32::new(0),
            lines: Lines::new(MAX_PENDING * (request_lines + response_lines))?,
            request_lines,
            response_lines,
        })
    }

    #[inline]
    fn request_ptr(&self, slot: usize) -> std::ptr::NonNull<u8> {
        self.lines
            .line(slot * (self.request_lines + self.response_lines))
    }

    #[inline]
    fn response_ptr(&self, slot: usize) -> std::ptr::NonNull<u8> {
        self.lines
            .line(slot * (self.request_lines + self.response_lines) + self.request_lines)
    }

    /// Finishes slot `slot` with `done` (provider side); a cancelled slot is freed instead.
    /// Wakes the caller only if it is parked.
    #[inline]
    fn finish(&self, slot: usize, done: u32) {
        let s = &self.slots[slot].state;
        if s.compare_exchange(TAKEN, done, Ordering::SeqCst, Ordering::SeqCst)
            .is_err()
        {
            // CANCELLED: nobody waits for it any more.
            s.store(FREE, Ordering::Release);
            return;
        }
        if self.parked.load(Ordering::SeqCst) != 0 && self.parked.swap(0, Ordering::SeqCst) != 0 {
            rt_executor::os::wake_sleepers(&self.parked);
        }
    }
}

/// What a provided port shares with its callers.
pub(crate) struct ServerShared {
    wake: Wake,
    state: AtomicU32,
}

/// A provided port and its callers in this process, created by whichever end opens first.
pub(crate) struct ServiceShared {
    pub(crate) me: Endpoint,
    pub(crate) key: TypeKey,
    pub(crate) callers: Vec<Endpoint>,
    caller_slots: Box<[OnceLock<Arc<CallerShared>>]>,
    server: OnceLock<Arc<ServerShared>>,
}

impl ServiceShared {
    pub(crate) fn new(me: Endpoint, key: TypeKey, callers: Vec<Endpoint>) -> ServiceShared {
        ServiceShared {
            caller_slots: callers.iter().map(|_| OnceLock::new()).collect(),
            me,
            key,
            callers,
            server: OnceLock::new(),
        }
    }

    /// Attaches the provider; false if one is open already.
    pub(crate) fn attach_server(&self, wake: Wake) -> Option<Arc<ServerShared>> {
        let s = Arc::new(ServerShared {
            wake,
            state: AtomicU32::new(ALIVE),
        });
        self.server.set(s.clone()).ok().map(|()| s)
    }

    /// Attaches caller `index`; false if it is open already.
    pub(crate) fn attach_caller(&self, index: usize, c: Arc<CallerShared>) -> bool {
        self.caller_slots
            .get(index)
            .is_some_and(|s| s.set(c).is_ok())
    }

    #[inline]
    fn provider_state(&self) -> u32 {
        self.server
            .get()
            .map_or(GONE, |s| s.state.load(Ordering::Acquire))
    }
}

/// The provided port.
pub(crate) struct LocalServer {
    shared: Arc<ServiceShared>,
    me: Arc<ServerShared>,
    held: Slots<(usize, usize), MAX_HELD_REQUESTS>,
    turn: usize,
    max_response: usize,
    counters: Arc<PortCounters>,
}

impl LocalServer {
    pub(crate) fn new(
        shared: Arc<ServiceShared>,
        me: Arc<ServerShared>,
        max_response: usize,
    ) -> Self {
        LocalServer {
            shared,
            me,
            held: Slots::default(),
            turn: 0,
            max_response,
            counters: counters(),
        }
    }

    fn caller(&self, c: usize) -> Option<&Arc<CallerShared>> {
        self.shared.caller_slots.get(c).and_then(OnceLock::get)
    }

    fn answer(
        &mut self,
        request: RawRequest,
        status: u32,
        response: &[u8],
    ) -> Result<(), PortSendError> {
        let Some((c, slot)) = self.held.take(request.handle) else {
            return Err(PortSendError::TransportFailure);
        };
        let Some(caller) = self.caller(c).cloned() else {
            return Err(PortSendError::TransportFailure);
        };
        if response.len() > self.max_response || response.len() > caller.response_lines * LINE {
            caller.finish(slot, DONE_FAILED);
            PortCounters::bump(&self.counters.send_failures);
            return Err(PortSendError::TooLarge {
                requested: response.len(),
                max: self.max_response,
            });
        }
        if status == DONE_OK {
            // SAFETY: the slot is TAKEN, so its response buffer is the provider's until `finish`
            // publishes it; it holds `response_lines` lines, checked above to fit `response`.
            unsafe {
                std::ptr::copy_nonoverlapping(
                    response.as_ptr(),
                    caller.response_ptr(slot).as_ptr(),
                    response.len(),
                )
            };
            caller.slots[slot]
                .response_bytes
                .store(response.len() as u64, Ordering::Relaxed);
            PortCounters::bump(&self.counters.sent);
        }
        caller.finish(slot, status);
        Ok(())
    }
}

impl Drop for LocalServer {
    fn drop(&mut self) {
        self.me.state.store(DRAINING, Ordering::SeqCst);
        for h in 0..MAX_HELD_REQUESTS as u64 {
            if let Some((c, slot)) = self.held.take(h)
                && let Some(caller) = self.caller(c)
            {
                caller.finish(slot, DONE_NO_PROVIDER);
            }
        }
        for c in 0..self.shared.caller_slots.len() {
            let Some(caller) = self.caller(c).cloned() else {
                continue;
            };
            while let Some(slot) = caller.ring.pop() {
                let slot = slot as usize;
                let s = &caller.slots[slot].state;
                if s.compare_exchange(QUEUED, TAKEN, Ordering::AcqRel, Ordering::Acquire)
                    .is_ok()
                {
                    caller.finish(slot, DONE_NO_PROVIDER);
                } else {
                    s.store(FREE, Ordering::Release);
                }
            }
        }
        self.me.state.store(GONE, Ordering::SeqCst);
    }
}

impl RawServer for LocalServer {
    fn receive(&mut self) -> Result<Option<RawRequest>, PortReceiveError> {
        let Some(h) = self.held.free() else {
            return Ok(None);
        };
        let n = self.shared.caller_slots.len();
        for k in 0..n {
            let c = (self.turn + k) % n;
            let Some(caller) = self.caller(c).cloned() else {
                continue;
            };
            while let Some(slot) = caller.ring.pop() {
                let slot = slot as usize;
                let st = &caller.slots[slot].state;
                if st
                    .compare_exchange(QUEUED, TAKEN, Ordering::AcqRel, Ordering::Acquire)
                    .is_err()
                {
                    // Cancelled before it was taken: free it for the caller.
                    st.store(FREE, Ordering::Release);
                    continue;
                }
                let bytes = caller.slots[slot].request_bytes.load(Ordering::Relaxed) as usize;
                if bytes > caller.request_lines * LINE {
                    PortCounters::bump(&self.counters.malformed);
                    caller.finish(slot, DONE_FAILED);
                    continue;
                }
                self.turn = (c + 1) % n;
                self.held.put(h, (c, slot));
                PortCounters::bump(&self.counters.received);
                return Ok(Some(RawRequest {
                    method: caller.slots[slot].method.load(Ordering::Relaxed) as u16,
                    ptr: caller.request_ptr(slot),
                    bytes,
                    handle: h as u64,
                }));
            }
        }
        Ok(None)
    }

    fn respond(&mut self, request: RawRequest, response: &[u8]) -> Result<(), PortSendError> {
        self.answer(request, DONE_OK, response)
    }

    fn reject(&mut self, request: RawRequest) {
        let _ = self.answer(request, DONE_FAILED, &[]);
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}

/// The required port.
pub(crate) struct LocalClient {
    shared: Arc<ServiceShared>,
    me: Arc<CallerShared>,
    methods: Vec<MethodDecl>,
    loaned: Option<usize>,
    /// The call number outstanding in each slot (0: none).
    numbers: [u64; MAX_PENDING],
    next_call: u64,
    wait: CallWait,
    stopped: Arc<std::sync::atomic::AtomicBool>,
    counters: Arc<PortCounters>,
}

impl LocalClient {
    pub(crate) fn new(
        shared: Arc<ServiceShared>,
        me: Arc<CallerShared>,
        methods: Vec<MethodDecl>,
        wait: CallWait,
        stopped: Arc<std::sync::atomic::AtomicBool>,
    ) -> Self {
        LocalClient {
            shared,
            me,
            methods,
            loaned: None,
            numbers: [0; MAX_PENDING],
            next_call: 1,
            wait,
            stopped,
            counters: counters(),
        }
    }

    fn fail(&self, e: PortSendError) -> PortSendError {
        send_failed(&self.counters, e)
    }

    fn slot_of(&self, call: CallId) -> Option<usize> {
        let slot = (call.0 & 0xff) as usize;
        (slot < MAX_PENDING && self.numbers[slot] != 0 && self.numbers[slot] == call.0 >> 8)
            .then_some(slot)
    }

    /// Takes the answer of the call in `slot` if there is one.
    #[inline]
    fn take(&mut self, slot: usize, out: &mut [u8]) -> Result<Option<usize>, PortCallError> {
        let s = &self.me.slots[slot];
        let r = match s.state.load(Ordering::Acquire) {
            DONE_OK => {
                let n = s.response_bytes.load(Ordering::Relaxed) as usize;
                if n > out.len() || n > self.me.response_lines * LINE {
                    PortCounters::bump(&self.counters.malformed);
                    Err(PortCallError::Receive(PortReceiveError::Malformed))
                } else {
                    // SAFETY: DONE_OK (acquire) hands the response buffer to the caller; it holds
                    // `n` written bytes, `out` has room, and they do not overlap.
                    unsafe {
                        std::ptr::copy_nonoverlapping(
                            self.me.response_ptr(slot).as_ptr(),
                            out.as_mut_ptr(),
                            n,
                        )
                    };
                    PortCounters::bump(&self.counters.received);
                    Ok(Some(n))
                }
            }
            DONE_FAILED => Err(PortCallError::Failed),
            DONE_NO_PROVIDER => Err(PortCallError::NoProvider),
            QUEUED | TAKEN if self.shared.provider_state() == GONE => {
                // The provider is gone and nobody else will touch this slot.
                Err(PortCallError::NoProvider)
            }
            _ => return Ok(None),
        };
        s.state.store(FREE, Ordering::Release);
        self.numbers[slot] = 0;
        r
    }

    fn forget(&mut self, slot: usize) {
        self.numbers[slot] = 0;
        let st = &self.me.slots[slot].state;
        loop {
            let cur = st.load(Ordering::Acquire);
            let next = match cur {
                QUEUED | TAKEN if self.shared.provider_state() == GONE => FREE,
                QUEUED | TAKEN => CANCELLED,
                DONE_OK | DONE_FAILED | DONE_NO_PROVIDER => FREE,
                _ => return,
            };
            if st
                .compare_exchange(cur, next, Ordering::AcqRel, Ordering::Acquire)
                .is_ok()
            {
                return;
            }
        }
    }

    #[inline]
    fn answered(&self, slot: usize) -> bool {
        let st = self.me.slots[slot].state.load(Ordering::SeqCst);
        st >= DONE_OK || self.shared.provider_state() == GONE
    }
}

impl RawClient for LocalClient {
    fn loan_request(&mut self, method: u16, len: usize) -> Result<RawLoan, PortSendError> {
        if let Err(e) = check_request(&self.methods, method, len, self.loaned.is_some()) {
            return Err(self.fail(e));
        }
        let Some(slot) = (0..MAX_PENDING).find(|&i| {
            self.numbers[i] == 0 && self.me.slots[i].state.load(Ordering::Acquire) == FREE
        }) else {
            return Err(self.fail(PortSendError::OutOfSamples));
        };
        let s = &self.me.slots[slot];
        s.state.store(LOANED, Ordering::Relaxed);
        s.method.store(u32::from(method), Ordering::Relaxed);
        self.loaned = Some(slot);
        Ok(RawLoan {
            ptr: self.me.request_ptr(slot),
            bytes: self.me.request_lines * LINE,
            len,
            handle: slot as u64,
        })
    }

    fn send_request(&mut self, _loan: RawLoan, len: usize) -> Result<CallId, PortSendError> {
        let Some(slot) = self.loaned.take() else {
            return Err(self.fail(PortSendError::TransportFailure));
        };
        let s = &self.me.slots[slot];
        let Some(server) = self
            .shared
            .server
            .get()
            .filter(|s| s.state.load(Ordering::Acquire) == ALIVE)
        else {
            s.state.store(FREE, Ordering::Relaxed);
            return Err(self.fail(PortSendError::TransportFailure));
        };
        let method = s.method.load(Ordering::Relaxed) as u16;
        let bytes = request_bytes(&self.methods, method, len);
        s.request_bytes.store(bytes as u64, Ordering::Relaxed);
        s.state.store(QUEUED, Ordering::Release);
        // Never full: a slot is in the ring at most once, and only until the provider pops it.
        let _ = self.me.ring.push(slot as u32);
        let call = self.next_call;
        self.next_call += 1;
        self.numbers[slot] = call;
        PortCounters::bump(&self.counters.sent);
        if !self.stopped.load(Ordering::Acquire) {
            server.wake.wake();
        }
        Ok(CallId((call << 8) | slot as u64))
    }

    fn discard_request(&mut self, _loan: RawLoan) {
        if let Some(slot) = self.loaned.take() {
            self.me.slots[slot].state.store(FREE, Ordering::Relaxed);
        }
    }

    fn poll_response(
        &mut self,
        call: CallId,
        out: &mut [u8],
    ) -> Result<Option<usize>, PortCallError> {
        let Some(slot) = self.slot_of(call) else {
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
        let Some(slot) = self.slot_of(call) else {
            return Err(PortCallError::UnknownCall);
        };
        // A provider served on this thread has answered already: no clock read.
        if let Some(n) = self.take(slot, out)? {
            return Ok(n);
        }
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
            // Announce the park, re-check, then sleep until the provider clears the word.
            self.me.parked.store(1, Ordering::SeqCst);
            if self.answered(slot) {
                self.me.parked.store(0, Ordering::Relaxed);
                continue;
            }
            rt_executor::os::sleep_until_ns_or_woken(deadline.as_nanos(), &self.me.parked, 1);
            self.me.parked.store(0, Ordering::Relaxed);
        }
        if let Some(n) = self.take(slot, out)? {
            return Ok(n);
        }
        let gone = self.shared.provider_state() != ALIVE;
        self.forget(slot);
        Err(if gone {
            PortCallError::NoProvider
        } else {
            PortCallError::Timeout
        })
    }

    fn cancel(&mut self, call: CallId) {
        if let Some(slot) = self.slot_of(call) {
            self.forget(slot);
        }
    }

    fn is_connected(&self) -> bool {
        self.shared.provider_state() == ALIVE
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}
