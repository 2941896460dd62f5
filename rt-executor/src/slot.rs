//! The slot that owns one component: its context, statistics and lifecycle state, guarded by
//! the slot word of [`crate::handoff`] so that callbacks of one component never overlap.

use std::cell::UnsafeCell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use crate::component::{Component, ComponentError, ComponentResult, Fault};
use crate::context::Context;
use crate::lifecycle::{Callback, LifecycleError, Request, State, transition};
use crate::port::{
    Event, InputPolicy, PayloadType, PortCounterRegistry, PortCounters, PortDecl, PortDirection,
    PortKind, ServiceDecl, ServiceRequest, Wake, WakeTarget,
};
use crate::spec::ExecutionMode;
use crate::stats::{self, ComponentCounters, ComponentHistograms, Reader, Recorder};
use crate::time::MonoTime;

pub use crate::handoff::{ClaimError, OwnerId};
use crate::handoff::{ReleaseStep, SlotWord};

/// Runs a callback, catching a panic. `Err((error, panicked))` on failure.
pub(crate) fn guarded(f: impl FnOnce() -> ComponentResult) -> Result<(), (ComponentError, bool)> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => Err((e, false)),
        Err(payload) => {
            let msg = if let Some(s) = payload.downcast_ref::<&'static str>() {
                (*s).to_string()
            } else if let Some(s) = payload.downcast_ref::<String>() {
                s.clone()
            } else {
                String::from("non-string panic payload")
            };
            Err((ComponentError::Other(msg.into()), true))
        }
    }
}

/// Hands every pending event to `on_event` (when `deliver`), stopping delivery at the first
/// failure; what is not delivered is drained and counted as dropped. Allocates nothing.
fn dispatch_events(
    ctx: &mut Context,
    component: &mut dyn Component,
    mut deliver: bool,
) -> Option<(ComponentError, bool)> {
    let mut fault = None;
    for i in 0..ctx.event_inputs.len() {
        let Some(mut raw) = ctx.event_inputs[i].raw.take() else {
            continue;
        };
        let decl = std::mem::replace(&mut ctx.event_inputs[i].decl, placeholder_port());
        let id = ctx.event_inputs[i].id;
        loop {
            let sample = match raw.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(_) => {
                    PortCounters::bump(&raw.counters().malformed);
                    continue;
                }
            };
            if !deliver {
                stats::bump(&ctx.counters.events_dropped);
                raw.release(sample);
                continue;
            }
            // SAFETY: the transport guarantees `bytes` readable bytes at `ptr` until release.
            let bytes = unsafe { std::slice::from_raw_parts(sample.ptr.as_ptr(), sample.bytes) };
            let event = Event::new(id, &decl.name, &decl.payload, bytes);
            let outcome = guarded(|| component.on_event(ctx, &event));
            stats::bump(&ctx.counters.events);
            raw.release(sample);
            if let Err(f) = outcome {
                deliver = false;
                fault = Some(f);
            }
        }
        ctx.event_inputs[i].decl = decl;
        ctx.event_inputs[i].raw = Some(raw);
    }
    fault
}

/// Hands every pending service request to `on_request` (when `deliver`) and sends the
/// responses; requests not delivered are rejected (the caller gets an error) and counted.
fn dispatch_requests(
    ctx: &mut Context,
    component: &mut dyn Component,
    mut deliver: bool,
) -> Option<(ComponentError, bool)> {
    let mut fault = None;
    for i in 0..ctx.servers.len() {
        let Some(mut raw) = ctx.servers[i].raw.take() else {
            continue;
        };
        let mut response = std::mem::take(&mut ctx.servers[i].response);
        let decl = std::mem::replace(&mut ctx.servers[i].decl, placeholder_service());
        let id = ctx.servers[i].id;
        loop {
            let req = match raw.receive() {
                Ok(Some(r)) => r,
                Ok(None) => break,
                Err(_) => {
                    PortCounters::bump(&raw.counters().malformed);
                    continue;
                }
            };
            if !deliver || usize::from(req.method) >= decl.methods.len() {
                stats::bump(&ctx.counters.requests_rejected);
                raw.reject(req);
                continue;
            }
            // SAFETY: the transport guarantees `bytes` readable bytes at `ptr` until answered.
            let bytes = unsafe { std::slice::from_raw_parts(req.ptr.as_ptr(), req.bytes) };
            let mut call =
                ServiceRequest::new(id, &decl.name, &decl, req.method, bytes, &mut response);
            let outcome = guarded(|| component.on_request(ctx, &mut call));
            let answered = call.responded();
            stats::bump(&ctx.counters.requests);
            match (outcome, answered) {
                (Ok(()), Some(n)) => {
                    if raw.respond(req, &response[..n]).is_err() {
                        PortCounters::bump(&raw.counters().send_failures);
                    }
                }
                (Ok(()), None) => {
                    stats::bump(&ctx.counters.requests_rejected);
                    raw.reject(req);
                }
                (Err(f), _) => {
                    stats::bump(&ctx.counters.requests_rejected);
                    raw.reject(req);
                    deliver = false;
                    fault = Some(f);
                }
            }
        }
        ctx.servers[i].response = response;
        ctx.servers[i].decl = decl;
        ctx.servers[i].raw = Some(raw);
    }
    fault
}

/// An empty declaration, held while the real one is lent to a callback.
fn placeholder_port() -> PortDecl {
    PortDecl {
        name: String::new(),
        kind: PortKind::Event,
        direction: PortDirection::Input,
        payload: PayloadType {
            name: String::new(),
            element_size: 0,
            element_align: 1,
            slice: false,
        },
        policy: InputPolicy::Last,
        max_len: 0,
    }
}

/// An empty declaration, held while the real one is lent to a callback.
fn placeholder_service() -> ServiceDecl {
    ServiceDecl {
        name: String::new(),
        service_type: String::new(),
        direction: PortDirection::Provided,
        methods: Vec::new(),
    }
}

pub(crate) struct SlotInner {
    pub(crate) component: Box<dyn Component>,
    pub(crate) ctx: Context,
    pub(crate) hist: Recorder<ComponentHistograms>,
    pub(crate) last_execute_cycle: Option<u64>,
    pub(crate) last_update_cycle: Option<u64>,
}

/// One component and everything that belongs to it.
pub struct Slot {
    pub(crate) index: usize,
    pub(crate) name: Arc<str>,
    pub(crate) mode: ExecutionMode,
    word: SlotWord,
    state: AtomicU8,
    inner: UnsafeCell<SlotInner>,
    pub(crate) counters: Arc<ComponentCounters>,
    pub(crate) hist_reader: Reader<ComponentHistograms>,
    last_fault: Mutex<Option<Fault>>,
    /// Set by the deadline monitor under the `stop` overrun policy: fail when the callback returns.
    pub(crate) overrun_stop: AtomicBool,
    /// The cycle this member needs next: `k` from the start of its `on_execute` for cycle `k`,
    /// `k + 1` once its `on_update` for `k` has returned; `u64::MAX` until it runs a cycle after
    /// (re)starting. Written by its executor while it holds BUSY; read by a move (a successor
    /// starts at the earliest cycle a moved member needs).
    pub(crate) due_cycle: AtomicU64,
    port_counters: PortCounterRegistry,
    user_counters: crate::stats::CounterRegistry,
}

// SAFETY: `inner` is only accessed by the thread that holds BUSY (see the module docs); every other
// field is atomic or behind a Mutex. `SlotInner` itself is `Send` (Component: Send).
unsafe impl Sync for Slot {}

impl std::fmt::Debug for Slot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Slot")
            .field("name", &self.name)
            .field("state", &self.state())
            .field("owner", &self.owner())
            .finish()
    }
}

/// Exclusive access to a slot's component; releasing processes pending work.
pub(crate) struct SlotGuard<'a> {
    slot: &'a Slot,
}

impl SlotGuard<'_> {
    pub(crate) fn inner(&mut self) -> &mut SlotInner {
        // SAFETY: the guard exists only while its thread holds BUSY (rule 1), so no other
        // reference to `inner` exists; `&mut self` prevents aliasing through this guard.
        unsafe { &mut *self.slot.inner.get() }
    }
}

impl Drop for SlotGuard<'_> {
    fn drop(&mut self) {
        self.slot.release();
    }
}

struct SlotWaker(Weak<Slot>);

impl WakeTarget for SlotWaker {
    fn wake(&self) {
        if let Some(slot) = self.0.upgrade() {
            slot.notify();
        }
    }
}

impl Slot {
    pub(crate) fn new(
        index: usize,
        component: Box<dyn Component>,
        mut ctx: Context,
        mode: ExecutionMode,
    ) -> Arc<Slot> {
        let (rec, reader) = stats::channel::<ComponentHistograms>();
        let counters = ctx.counters.clone();
        let name = ctx.name.clone();
        let port_counters = ctx.port_counters.clone();
        let user_counters = ctx.user_counters.clone();
        ctx.passive_trigger = matches!(mode, ExecutionMode::Passive);
        Arc::new_cyclic(|weak: &Weak<Slot>| {
            ctx.wake = Some(Wake(Arc::new(SlotWaker(weak.clone()))));
            Slot {
                index,
                name,
                mode,
                word: SlotWord::new(),
                state: AtomicU8::new(State::Created as u8),
                inner: UnsafeCell::new(SlotInner {
                    component,
                    ctx,
                    hist: rec,
                    last_execute_cycle: None,
                    last_update_cycle: None,
                }),
                counters,
                hist_reader: reader,
                last_fault: Mutex::new(None),
                overrun_stop: AtomicBool::new(false),
                due_cycle: AtomicU64::new(u64::MAX),
                port_counters,
                user_counters,
            }
        })
    }

    /// The component's instance name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Its lifecycle state.
    #[inline]
    pub fn state(&self) -> State {
        State::from_u8(self.state.load(Ordering::Acquire)).unwrap_or(State::Error)
    }

    #[inline]
    fn set_state(&self, s: State) {
        self.state.store(s as u8, Ordering::Release);
    }

    /// The executor allowed to run its cycle callbacks.
    #[inline]
    pub fn owner(&self) -> OwnerId {
        self.word.owner()
    }

    /// The last fault, if any.
    pub fn last_fault(&self) -> Option<Fault> {
        match self.last_fault.lock() {
            Ok(g) => g.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    /// The component's own counters (`Context::counter`), by name.
    pub fn user_counters(&self) -> Vec<(String, u64)> {
        let g = match self.user_counters.lock() {
            Ok(g) => g,
            Err(p) => p.into_inner(),
        };
        g.iter().map(|(n, c)| (n.clone(), c.get())).collect()
    }

    /// Counters of the ports the component opened.
    pub fn port_counters(&self) -> Vec<(String, Arc<PortCounters>)> {
        match self.port_counters.lock() {
            Ok(g) => g.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    /// Moves the slot from executor `from` to executor `to` (handoff rule 4). False if `from` is
    /// not the owner.
    pub(crate) fn move_owner(&self, from: OwnerId, to: OwnerId) -> bool {
        self.word.move_owner(from, to)
    }

    /// Sets the owner regardless of the current one (used before any executor runs).
    pub(crate) fn assign_owner(&self, to: OwnerId) {
        self.word.assign_owner(to)
    }

    /// Handoff rule 1, as executor `owner`.
    #[inline]
    pub(crate) fn try_claim_as(&self, owner: OwnerId) -> Result<SlotGuard<'_>, ClaimError> {
        self.word.try_claim_as(owner)?;
        Ok(SlotGuard { slot: self })
    }

    /// Handoff rule 1, as anyone (port service thread, container).
    #[inline]
    pub(crate) fn try_claim_any(&self) -> Option<SlotGuard<'_>> {
        // `then`, not `then_some`: a guard built eagerly and dropped would release a BUSY bit
        // that another thread holds.
        self.word.try_claim_any().then(|| SlotGuard { slot: self })
    }

    /// Claims for a lifecycle request: raises CONTROL so executors back off, then waits (sleeping
    /// in 100 µs steps) for the slot to become free, up to `timeout`.
    pub(crate) fn claim_for_control(&self, timeout: Duration) -> Result<SlotGuard<'_>, Duration> {
        let start = MonoTime::now();
        self.word.raise_control();
        loop {
            if let Some(g) = self.try_claim_any() {
                self.word.clear_control();
                return Ok(g);
            }
            let waited = start.elapsed();
            if waited >= timeout {
                self.word.clear_control();
                return Err(waited);
            }
            crate::os::sleep_for(Duration::from_micros(100));
        }
    }

    /// Handoff rule 2.
    fn release(&self) {
        while self.word.release_step() == ReleaseStep::Pending {
            self.process_pending();
        }
    }

    /// Handoff rule 3: something arrived for this component.
    pub(crate) fn notify(&self) {
        self.word.announce();
        if let Some(g) = self.try_claim_any() {
            drop(g);
        }
    }

    /// Processes events, requests and (for passive components) a trigger. Called with BUSY held.
    fn process_pending(&self) {
        // SAFETY: called from `release` by the thread holding BUSY.
        let inner = unsafe { &mut *self.inner.get() };
        let active = self.state() == State::Active;
        let SlotInner { component, ctx, .. } = &mut *inner;
        if let Some((e, panicked)) = dispatch_events(ctx, component.as_mut(), active) {
            self.fail(inner, Callback::Event, e, panicked);
            return;
        }
        let SlotInner { component, ctx, .. } = &mut *inner;
        let active = self.state() == State::Active;
        if let Some((e, panicked)) = dispatch_requests(ctx, component.as_mut(), active) {
            self.fail(inner, Callback::Request, e, panicked);
            return;
        }
        if matches!(self.mode, ExecutionMode::Passive) && self.state() == State::Active {
            stats::bump(&self.counters.triggers);
            let now = MonoTime::now();
            inner.ctx.cycle.release = now;
            inner.ctx.cycle.deadline = now;
            inner.ctx.cycle.index += 1;
            let _ = self.run_cycle_callback(inner, Callback::Execute, None)
                && self.run_cycle_callback(inner, Callback::Update, None);
            inner.hist.maybe_publish(MonoTime::now(), false);
        }
    }

    /// Runs `on_execute` or `on_update` with a guard already held, records its time, and handles
    /// a failure. Returns whether it succeeded. `cycle` is the executor's cycle index, if any.
    #[inline]
    pub(crate) fn run_cycle_callback(
        &self,
        inner: &mut SlotInner,
        cb: Callback,
        cycle: Option<u64>,
    ) -> bool {
        let start = MonoTime::now();
        let SlotInner { component, ctx, .. } = &mut *inner;
        let outcome = match cb {
            Callback::Execute => guarded(|| component.on_execute(ctx)),
            _ => guarded(|| component.on_update(ctx)),
        };
        let elapsed = crate::time::nanos(MonoTime::now().saturating_since(start));
        match cb {
            Callback::Execute => {
                inner.hist.live().execute.saturating_record(elapsed);
                stats::bump(&self.counters.executions);
                inner.last_execute_cycle = cycle;
            }
            _ => {
                inner.hist.live().update.saturating_record(elapsed);
                stats::bump(&self.counters.updates);
                inner.last_update_cycle = cycle;
            }
        }
        match outcome {
            Ok(()) => true,
            Err((e, panicked)) => {
                self.fail(inner, cb, e, panicked);
                false
            }
        }
    }

    /// Under the `stop` overrun policy: if the monitor flagged this component, move it to Error
    /// now that its callback returned. Called with BUSY held.
    pub(crate) fn apply_overrun_stop(&self, inner: &mut SlotInner, cb: Callback) {
        if self.overrun_stop.swap(false, Ordering::AcqRel) && self.state() == State::Active {
            self.fail(
                inner,
                cb,
                ComponentError::Failed("deadline overrun (overrun policy: stop)"),
                false,
            );
        }
    }

    /// The periodic spec of the component, if periodic.
    pub(crate) fn periodic_spec(&self) -> Option<crate::spec::PeriodicSpec> {
        match self.mode {
            ExecutionMode::Periodic(p) => Some(p),
            _ => None,
        }
    }

    /// Moves to Error and calls `on_error`. Called with BUSY held. A fault path: it may allocate
    /// (the fault message) and logs once.
    fn fail(&self, inner: &mut SlotInner, callback: Callback, e: ComponentError, panicked: bool) {
        if panicked {
            stats::bump(&self.counters.panics);
        } else {
            stats::bump(&self.counters.errors);
        }
        let fault = Fault {
            callback,
            reason: e.to_string(),
            panicked,
            at: MonoTime::now(),
        };
        self.set_state(State::Error);
        tracing::error!(component = %self.name, "{fault}; component is now in Error");
        let SlotInner { component, ctx, .. } = &mut *inner;
        if let Err((e2, p2)) = guarded(|| component.on_error(ctx, &fault)) {
            if p2 {
                stats::bump(&self.counters.panics);
            } else {
                stats::bump(&self.counters.errors);
            }
            tracing::error!(component = %self.name, "on_error failed too: {e2}");
        }
        if let Ok(mut g) = self.last_fault.try_lock() {
            *g = Some(fault);
        }
    }

    /// Applies a lifecycle request (see [`crate::lifecycle`]), waiting up to `timeout` for the
    /// component to be free. Runs the callback on the calling thread.
    pub(crate) fn request(&self, req: Request, timeout: Duration) -> Result<State, LifecycleError> {
        let mut guard = self
            .claim_for_control(timeout)
            .map_err(|waited| LifecycleError::Busy {
                component: self.name.to_string(),
                request: req,
                waited_ms: waited.as_millis() as u64,
            })?;
        let from = self.state();
        let Some(t) = transition(from, req) else {
            return Err(LifecycleError::Illegal {
                component: self.name.to_string(),
                request: req,
                state: from,
            });
        };
        let inner = guard.inner();
        let SlotInner { component, ctx, .. } = &mut *inner;
        let outcome = guarded(|| match req {
            Request::Initialize => component.on_initialize(ctx),
            Request::Start => component.on_start(ctx),
            Request::Stop => component.on_stop(ctx),
            Request::Recover => component.on_recover(ctx),
            Request::Destroy => component.on_destroy(ctx),
        });
        match outcome {
            Ok(()) => {
                if req == Request::Start {
                    // A (re)started component runs every callback of the next cycle.
                    inner.last_execute_cycle = None;
                    inner.last_update_cycle = None;
                    self.due_cycle.store(u64::MAX, Ordering::Release);
                }
                if req == Request::Stop || req == Request::Destroy {
                    inner.hist.maybe_publish(MonoTime::now(), true);
                }
                self.set_state(t.on_success);
                Ok(t.on_success)
            }
            Err((e, panicked)) => {
                let reason = e.to_string();
                if req == Request::Destroy {
                    self.set_state(State::Destroyed);
                    if panicked {
                        stats::bump(&self.counters.panics);
                    } else {
                        stats::bump(&self.counters.errors);
                    }
                } else if from == State::Error {
                    // A failed recover stays in Error; on_error is not called again.
                    if panicked {
                        stats::bump(&self.counters.panics);
                    } else {
                        stats::bump(&self.counters.errors);
                    }
                } else {
                    self.fail(inner, req.callback(), e, panicked);
                }
                Err(LifecycleError::CallbackFailed {
                    component: self.name.to_string(),
                    callback: req.callback(),
                    reason,
                    state: self.state(),
                })
            }
        }
    }

    /// Publishes the component's histograms now (the slot must be free within `timeout`).
    pub(crate) fn publish_stats(&self, timeout: Duration) {
        if let Ok(mut g) = self.claim_for_control(timeout) {
            g.inner().hist.maybe_publish(MonoTime::now(), true);
        }
    }

    /// Asks the component to change property `name` to `value`
    /// ([`Component::on_property_changed`]); stores it when the component accepts. Waits up to
    /// `timeout` for the component to be free, like a lifecycle request.
    pub(crate) fn set_property(
        &self,
        name: &str,
        value: &str,
        timeout: Duration,
    ) -> Result<(), PropertyChangeError> {
        let mut guard =
            self.claim_for_control(timeout)
                .map_err(|waited| PropertyChangeError::Busy {
                    component: self.name.to_string(),
                    waited_ms: waited.as_millis() as u64,
                })?;
        let state = self.state();
        if state == State::Destroyed {
            return Err(PropertyChangeError::Destroyed(self.name.to_string()));
        }
        let SlotInner { component, ctx, .. } = guard.inner();
        let type_name = ctx
            .properties
            .iter()
            .find(|p| p.name == name)
            .map(|p| p.type_name.clone())
            .unwrap_or_else(|| "string".to_string());
        crate::properties::check_value(name, &type_name, value).map_err(|reason| {
            PropertyChangeError::Refused {
                component: self.name.to_string(),
                property: name.to_string(),
                reason,
            }
        })?;
        match guarded(|| component.on_property_changed(ctx, name, value)) {
            Ok(()) => {
                ctx.properties.set(name, &type_name, value);
                Ok(())
            }
            Err((e, _)) => Err(PropertyChangeError::Refused {
                component: self.name.to_string(),
                property: name.to_string(),
                reason: e.to_string(),
            }),
        }
    }

    /// Runs `f` on the component's context with exclusive access (cold path: tests, reports).
    pub(crate) fn with_context<R>(
        &self,
        timeout: Duration,
        f: impl FnOnce(&mut Context) -> R,
    ) -> Option<R> {
        let mut g = self.claim_for_control(timeout).ok()?;
        Some(f(&mut g.inner().ctx))
    }
}

/// Why a property change was not made.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PropertyChangeError {
    /// The component stayed inside a callback longer than the request timeout.
    #[error("component '{component}' was busy for {waited_ms} ms: property not changed")]
    Busy {
        /// The component.
        component: String,
        /// How long the request waited.
        waited_ms: u64,
    },
    /// The value does not fit the property's type, or the component refused it.
    #[error("component '{component}' refused {property}: {reason}")]
    Refused {
        /// The component.
        component: String,
        /// The property.
        property: String,
        /// Why.
        reason: String,
    },
    /// The component is destroyed.
    #[error("component '{0}' is destroyed")]
    Destroyed(String),
    /// No component of that name.
    #[error("no component '{0}'")]
    NoSuchComponent(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Nop;
    impl Component for Nop {
        fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
            Ok(())
        }
    }

    fn slot() -> Arc<Slot> {
        Slot::new(
            0,
            Box::new(Nop),
            Context::new("nop"),
            ExecutionMode::Passive,
        )
    }

    #[test]
    fn claim_is_exclusive_and_owner_checked() {
        let s = slot();
        s.assign_owner(7);
        let g = s.try_claim_as(7).unwrap();
        assert_eq!(s.try_claim_as(7).err(), Some(ClaimError::Busy));
        assert!(s.try_claim_any().is_none());
        drop(g);
        assert_eq!(s.try_claim_as(8).err(), Some(ClaimError::Moved));
        assert!(s.move_owner(7, 8));
        assert!(!s.move_owner(7, 9));
        assert!(s.try_claim_as(8).is_ok());
    }

    #[test]
    fn move_keeps_busy_bit() {
        let s = slot();
        s.assign_owner(1);
        let g = s.try_claim_as(1).unwrap();
        assert!(s.move_owner(1, 2));
        assert_eq!(s.try_claim_as(2).err(), Some(ClaimError::Busy));
        drop(g);
        assert!(s.try_claim_as(2).is_ok());
    }

    #[test]
    fn notify_while_busy_is_processed_at_release() {
        let s = slot();
        s.request(Request::Initialize, Duration::from_secs(1))
            .unwrap();
        s.request(Request::Start, Duration::from_secs(1)).unwrap();
        let g = s.try_claim_any().unwrap();
        s.notify(); // busy: deferred
        assert_eq!(s.counters.triggers.load(Ordering::Relaxed), 0);
        drop(g);
        assert_eq!(s.counters.triggers.load(Ordering::Relaxed), 1);
        s.notify(); // free: runs at once
        assert_eq!(s.counters.triggers.load(Ordering::Relaxed), 2);
    }
}
