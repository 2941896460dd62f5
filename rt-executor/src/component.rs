//! The component model: the [`Component`] trait, its errors, and the [`Context`] it runs in.

use std::sync::Arc;
use std::time::Duration;

use crate::lifecycle::Callback;
use crate::port::{
    Event, InputPolicy, InputPort, OutputPort, PortCallError, PortCounters, PortDecl, PortDecls,
    PortDirection, PortError, PortId, PortKind, PortOpenError, PortPayload, PortProvider,
    PortReceiveError, PortSendError, RawServer, RawSubscriber, RequiredPort, ServiceDecl,
    ServiceRequest, Wake,
};
use crate::properties::Properties;
use crate::stats::ComponentCounters;
use crate::time::MonoTime;

/// What a callback returns.
pub type ComponentResult = Result<(), ComponentError>;

/// A callback's failure. Any error moves the component to Error and calls `on_error`.
///
/// `Failed` and `Port` carry no heap data, so returning them from `on_execute` allocates
/// nothing; `Other` boxes any error for cold paths (initialisation, device setup).
#[derive(Debug)]
pub enum ComponentError {
    /// A failure described by a static message.
    Failed(&'static str),
    /// A port operation failed.
    Port(PortError),
    /// The callback panicked (set by the engine, which caught the panic).
    Panicked,
    /// Any other error.
    Other(Box<dyn std::error::Error + Send + Sync>),
}

impl ComponentError {
    /// Wraps any error.
    pub fn other(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        ComponentError::Other(Box::new(e))
    }
}

impl std::fmt::Display for ComponentError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ComponentError::Failed(m) => f.write_str(m),
            ComponentError::Port(e) => write!(f, "port error: {e}"),
            ComponentError::Panicked => f.write_str("panicked"),
            ComponentError::Other(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for ComponentError {}

impl From<&'static str> for ComponentError {
    fn from(m: &'static str) -> Self {
        ComponentError::Failed(m)
    }
}
impl From<String> for ComponentError {
    fn from(m: String) -> Self {
        ComponentError::Other(m.into())
    }
}
impl From<PortError> for ComponentError {
    fn from(e: PortError) -> Self {
        ComponentError::Port(e)
    }
}
impl From<PortSendError> for ComponentError {
    fn from(e: PortSendError) -> Self {
        ComponentError::Port(e.into())
    }
}
impl From<PortReceiveError> for ComponentError {
    fn from(e: PortReceiveError) -> Self {
        ComponentError::Port(e.into())
    }
}
impl From<PortCallError> for ComponentError {
    fn from(e: PortCallError) -> Self {
        ComponentError::Port(e.into())
    }
}
impl From<PortOpenError> for ComponentError {
    fn from(e: PortOpenError) -> Self {
        ComponentError::Other(Box::new(e))
    }
}
impl From<crate::properties::PropertyError> for ComponentError {
    fn from(e: crate::properties::PropertyError) -> Self {
        ComponentError::Other(Box::new(e))
    }
}

/// What went wrong, handed to `on_error`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fault {
    /// The callback that failed.
    pub callback: Callback,
    /// Its error message, or the panic payload.
    pub reason: String,
    /// Whether it panicked (rather than returned an error).
    pub panicked: bool,
    /// When it was caught.
    pub at: MonoTime,
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.panicked {
            write!(f, "{} panicked: {}", self.callback, self.reason)
        } else {
            write!(f, "{} failed: {}", self.callback, self.reason)
        }
    }
}

/// A robot software component.
///
/// Every callback but `on_execute` has a default that succeeds. Callbacks of one component never
/// run concurrently: the engine guarantees it, so a component needs no locks for its own state.
/// In steady state (`on_execute`, `on_update`, `on_event`, `on_request` of an Active component)
/// a component should not allocate, lock or log; the platform's own code on that path does none
/// of these.
pub trait Component: Send + 'static {
    /// Created → Ready: open ports, read properties, allocate what the cycle needs.
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        let _ = ctx;
        Ok(())
    }
    /// Ready/Inactive → Active.
    fn on_start(&mut self, ctx: &mut Context) -> ComponentResult {
        let _ = ctx;
        Ok(())
    }
    /// Phase 1 of a cycle (periodic), one iteration (non-periodic), or one trigger (passive).
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult;
    /// Phase 2 of a cycle: runs after every member's `on_execute` of the same cycle.
    fn on_update(&mut self, ctx: &mut Context) -> ComponentResult {
        let _ = ctx;
        Ok(())
    }
    /// An event arrived on one of the component's event inputs.
    fn on_event(&mut self, ctx: &mut Context, event: &Event<'_>) -> ComponentResult {
        let _ = (ctx, event);
        Ok(())
    }
    /// A call arrived on one of the component's provided service ports. Set the response with
    /// [`ServiceRequest::respond`]; a call left without response fails at the caller.
    fn on_request(
        &mut self,
        ctx: &mut Context,
        request: &mut ServiceRequest<'_>,
    ) -> ComponentResult {
        let _ = (ctx, request);
        Err(ComponentError::Failed("this component provides no service"))
    }
    /// Active → Inactive.
    fn on_stop(&mut self, ctx: &mut Context) -> ComponentResult {
        let _ = ctx;
        Ok(())
    }
    /// Entered Error because a callback failed (`fault` says which and why).
    fn on_error(&mut self, ctx: &mut Context, fault: &Fault) -> ComponentResult {
        let _ = (ctx, fault);
        Ok(())
    }
    /// Error → Ready: reconnect, re-arm.
    fn on_recover(&mut self, ctx: &mut Context) -> ComponentResult {
        let _ = ctx;
        Ok(())
    }
    /// → Destroyed: release what `on_initialize` took.
    fn on_destroy(&mut self, ctx: &mut Context) -> ComponentResult {
        let _ = ctx;
        Ok(())
    }
}

/// The release a callback belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CycleInfo {
    /// Absolute release time of this cycle (periodic), or start of this iteration/trigger.
    pub release: MonoTime,
    /// Cycle number since the executor's time origin (periodic), or iteration count.
    pub index: u64,
    /// The period (zero for non-periodic and passive components).
    pub period: Duration,
    /// Absolute deadline of this cycle (release + deadline; the release itself if none applies).
    pub deadline: MonoTime,
}

/// Options for opening a port declared in code (ignored where a profile declares the port).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PortOptions {
    /// Input buffering.
    pub policy: InputPolicy,
    /// Largest slice length for slice payloads.
    pub max_len: usize,
}

impl Default for PortOptions {
    fn default() -> Self {
        PortOptions {
            policy: InputPolicy::default(),
            max_len: 1,
        }
    }
}

pub(crate) struct EventInputEntry {
    pub(crate) id: PortId,
    pub(crate) decl: PortDecl,
    pub(crate) raw: Option<Box<dyn RawSubscriber>>,
}

pub(crate) struct ServerEntry {
    pub(crate) id: PortId,
    pub(crate) decl: ServiceDecl,
    pub(crate) raw: Option<Box<dyn RawServer>>,
    pub(crate) response: Vec<u8>,
}

/// What a component sees of the engine: its name, properties, ports, the clock, its cycle and
/// its own statistics.
pub struct Context {
    pub(crate) name: Arc<str>,
    pub(crate) properties: Properties,
    pub(crate) decls: PortDecls,
    pub(crate) strict_decls: bool,
    pub(crate) provider: Option<Arc<dyn PortProvider>>,
    pub(crate) wake: Option<Wake>,
    pub(crate) cycle: CycleInfo,
    pub(crate) counters: Arc<ComponentCounters>,
    pub(crate) event_inputs: Vec<EventInputEntry>,
    pub(crate) servers: Vec<ServerEntry>,
    pub(crate) port_counters: crate::port::PortCounterRegistry,
    pub(crate) user_counters: crate::stats::CounterRegistry,
    pub(crate) passive_trigger: bool,
}

impl Context {
    /// A context for a component called `name`, with no ports transport (ports fail to open) and
    /// no declarations (any port name is accepted and declared by the call). Used by tests and by
    /// the container, which completes it.
    pub fn new(name: &str) -> Self {
        Context {
            name: Arc::from(name),
            properties: Properties::default(),
            decls: PortDecls::default(),
            strict_decls: false,
            provider: None,
            wake: None,
            cycle: CycleInfo::default(),
            counters: Arc::new(ComponentCounters::default()),
            event_inputs: Vec::new(),
            servers: Vec::new(),
            port_counters: Arc::default(),
            user_counters: Arc::default(),
            passive_trigger: false,
        }
    }

    /// The instance name of the component.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Its properties (from the profile, or set in code).
    pub fn properties(&self) -> &Properties {
        &self.properties
    }

    /// The clock (`CLOCK_MONOTONIC`, comparable across processes of the host).
    #[inline]
    pub fn now(&self) -> MonoTime {
        MonoTime::now()
    }

    /// The release this callback belongs to.
    #[inline]
    pub fn cycle(&self) -> CycleInfo {
        self.cycle
    }

    /// This component's own counters (cycles, misses, errors...).
    pub fn stats(&self) -> &ComponentCounters {
        &self.counters
    }

    /// The declared ports.
    pub fn port_decls(&self) -> &PortDecls {
        &self.decls
    }

    /// Counters of every port opened so far, by port name.
    pub fn port_counters(&self) -> Vec<(String, Arc<PortCounters>)> {
        match self.port_counters.lock() {
            Ok(g) => g.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    /// A counter of this component's own, reported by name in the run report (creating it is a
    /// cold path: do it in `on_initialize`; incrementing it allocates nothing). Asking twice for
    /// one name gives the same counter.
    pub fn counter(&mut self, name: &str) -> crate::stats::Counter {
        let mut g = match self.user_counters.lock() {
            Ok(g) => g,
            Err(p) => p.into_inner(),
        };
        if let Some((_, c)) = g.iter().find(|(n, _)| n == name) {
            return c.clone();
        }
        let c = crate::stats::Counter::default();
        g.push((name.to_string(), c.clone()));
        c
    }

    fn register_counters(&self, port: &str, counters: &Arc<PortCounters>) {
        let mut g = match self.port_counters.lock() {
            Ok(g) => g,
            Err(p) => p.into_inner(),
        };
        g.push((port.to_string(), counters.clone()));
    }

    fn provider(&self, port: &str) -> Result<Arc<dyn PortProvider>, PortOpenError> {
        self.provider
            .clone()
            .ok_or_else(|| PortOpenError::NoTransport {
                component: self.name.to_string(),
                port: port.to_string(),
            })
    }

    fn resolve_decl<T: ?Sized + PortPayload>(
        &mut self,
        name: &str,
        kind: PortKind,
        direction: PortDirection,
        opts: PortOptions,
    ) -> Result<PortDecl, PortOpenError> {
        let requested = T::payload_type();
        match self.decls.port(name) {
            Some(d) => {
                if d.kind != kind {
                    return Err(PortOpenError::NotDeclared {
                        component: self.name.to_string(),
                        port: name.to_string(),
                        kind,
                    });
                }
                if d.direction != direction {
                    return Err(PortOpenError::WrongDirection {
                        component: self.name.to_string(),
                        port: name.to_string(),
                        declared: d.direction,
                        requested: direction,
                    });
                }
                if d.payload.name != requested.name {
                    return Err(PortOpenError::TypeMismatch {
                        component: self.name.to_string(),
                        port: name.to_string(),
                        declared: d.payload.name.clone(),
                        requested: requested.name,
                    });
                }
                let mut d = d.clone();
                // A profile names the type; the layout comes from the Rust type.
                d.payload = requested;
                if d.payload.slice && d.max_len <= 1 {
                    d.max_len = opts.max_len.max(1);
                }
                Ok(d)
            }
            None if self.strict_decls => Err(PortOpenError::NotDeclared {
                component: self.name.to_string(),
                port: name.to_string(),
                kind,
            }),
            None => {
                let d = PortDecl {
                    name: name.to_string(),
                    kind,
                    direction,
                    payload: requested,
                    policy: opts.policy,
                    max_len: opts.max_len.max(1),
                };
                self.decls.ports.push(d.clone());
                Ok(d)
            }
        }
    }

    /// Opens a data output carrying `T` (`T`, `[T]` or `str`).
    pub fn data_output<T: ?Sized + PortPayload>(
        &mut self,
        name: &str,
    ) -> Result<OutputPort<T>, PortOpenError> {
        self.data_output_with(name, PortOptions::default())
    }

    /// Opens a data output with options (slice maximum length for ports declared in code).
    pub fn data_output_with<T: ?Sized + PortPayload>(
        &mut self,
        name: &str,
        opts: PortOptions,
    ) -> Result<OutputPort<T>, PortOpenError> {
        self.output::<T>(name, PortKind::Data, opts)
    }

    /// Opens an event output carrying `T`.
    pub fn event_output<T: ?Sized + PortPayload>(
        &mut self,
        name: &str,
    ) -> Result<OutputPort<T>, PortOpenError> {
        self.output::<T>(name, PortKind::Event, PortOptions::default())
    }

    /// Opens an event output with options.
    pub fn event_output_with<T: ?Sized + PortPayload>(
        &mut self,
        name: &str,
        opts: PortOptions,
    ) -> Result<OutputPort<T>, PortOpenError> {
        self.output::<T>(name, PortKind::Event, opts)
    }

    fn output<T: ?Sized + PortPayload>(
        &mut self,
        name: &str,
        kind: PortKind,
        opts: PortOptions,
    ) -> Result<OutputPort<T>, PortOpenError> {
        let decl = self.resolve_decl::<T>(name, kind, PortDirection::Output, opts)?;
        let raw = self.provider(name)?.open_publisher(&self.name, &decl)?;
        self.register_counters(&decl.name, raw.counters());
        Ok(OutputPort::new(raw, decl.max_len))
    }

    /// Opens a data input carrying `T`. For a passive component, an arrival triggers it.
    pub fn data_input<T: ?Sized + PortPayload>(
        &mut self,
        name: &str,
    ) -> Result<InputPort<T>, PortOpenError> {
        self.data_input_with(name, PortOptions::default())
    }

    /// Opens a data input with options (policy and slice length for ports declared in code).
    pub fn data_input_with<T: ?Sized + PortPayload>(
        &mut self,
        name: &str,
        opts: PortOptions,
    ) -> Result<InputPort<T>, PortOpenError> {
        let decl = self.resolve_decl::<T>(name, PortKind::Data, PortDirection::Input, opts)?;
        let wake = self.wake.clone().filter(|_| self.passive_trigger);
        let raw = self
            .provider(name)?
            .open_subscriber(&self.name, &decl, wake)?;
        self.register_counters(&decl.name, raw.counters());
        Ok(InputPort::new(raw))
    }

    /// Opens an event input carrying `T`: every event is handed to `on_event` with this id.
    pub fn event_input<T: ?Sized + PortPayload>(
        &mut self,
        name: &str,
    ) -> Result<PortId, PortOpenError> {
        self.event_input_with::<T>(name, PortOptions::default())
    }

    /// Opens an event input with options.
    pub fn event_input_with<T: ?Sized + PortPayload>(
        &mut self,
        name: &str,
        opts: PortOptions,
    ) -> Result<PortId, PortOpenError> {
        let decl = self.resolve_decl::<T>(name, PortKind::Event, PortDirection::Input, opts)?;
        let raw = self
            .provider(name)?
            .open_subscriber(&self.name, &decl, self.wake.clone())?;
        self.register_counters(&decl.name, raw.counters());
        let id = PortId(self.event_inputs.len() as u16);
        self.event_inputs.push(EventInputEntry {
            id,
            decl,
            raw: Some(raw),
        });
        Ok(id)
    }

    fn resolve_service(
        &mut self,
        code: &ServiceDecl,
        direction: PortDirection,
    ) -> Result<ServiceDecl, PortOpenError> {
        let err = |reason: String| PortOpenError::Method {
            component: self.name.to_string(),
            port: code.name.clone(),
            reason,
        };
        match self.decls.service(&code.name) {
            Some(d) => {
                if d.direction != direction {
                    return Err(PortOpenError::WrongDirection {
                        component: self.name.to_string(),
                        port: code.name.clone(),
                        declared: d.direction,
                        requested: direction,
                    });
                }
                if d.service_type != code.service_type {
                    return Err(err(format!(
                        "declared with service type '{}', opened as '{}'",
                        d.service_type, code.service_type
                    )));
                }
                // Layouts come from the code; names and order must agree with the profile. A
                // profile that names the service type but lists no methods takes the code's.
                let mut out = d.clone();
                if out.methods.is_empty() {
                    out.methods = code.methods.clone();
                }
                for m in &mut out.methods {
                    let c = code
                        .methods
                        .iter()
                        .find(|c| c.name == m.name)
                        .ok_or_else(|| {
                            err(format!(
                                "method '{}' of the profile is not implemented in code",
                                m.name
                            ))
                        })?;
                    if c.request.name != m.request.name || c.response.name != m.response.name {
                        return Err(err(format!(
                            "method '{}' is declared ({}) -> {} but implemented ({}) -> {}",
                            m.name,
                            m.request.name,
                            m.response.name,
                            c.request.name,
                            c.response.name
                        )));
                    }
                    *m = c.clone();
                }
                Ok(out)
            }
            None if self.strict_decls => Err(PortOpenError::NotDeclared {
                component: self.name.to_string(),
                port: code.name.clone(),
                kind: PortKind::Service,
            }),
            None => {
                let mut d = code.clone();
                d.direction = direction;
                self.decls.services.push(d.clone());
                Ok(d)
            }
        }
    }

    /// Opens a provided service port: every call is handed to `on_request` with this id.
    pub fn service_provided(&mut self, decl: &ServiceDecl) -> Result<PortId, PortOpenError> {
        let decl = self.resolve_service(decl, PortDirection::Provided)?;
        let wake = self
            .wake
            .clone()
            .ok_or_else(|| PortOpenError::NoTransport {
                component: self.name.to_string(),
                port: decl.name.clone(),
            })?;
        let raw = self
            .provider(&decl.name)?
            .open_server(&self.name, &decl, wake)?;
        self.register_counters(&decl.name, raw.counters());
        let response_size = decl
            .methods
            .iter()
            .map(|m| m.response.element_size)
            .max()
            .unwrap_or(0);
        let id = PortId(self.servers.len() as u16);
        self.servers.push(ServerEntry {
            id,
            decl,
            raw: Some(raw),
            response: vec![0; response_size],
        });
        Ok(id)
    }

    /// Opens a required service port.
    pub fn service_required(&mut self, decl: &ServiceDecl) -> Result<RequiredPort, PortOpenError> {
        let decl = self.resolve_service(decl, PortDirection::Required)?;
        let raw = self.provider(&decl.name)?.open_client(&self.name, &decl)?;
        self.register_counters(&decl.name, raw.counters());
        Ok(RequiredPort::new(raw, decl, self.name.to_string()))
    }

    /// Hands every pending event to `on_event` (when `deliver`), stopping delivery at the first
    /// failure; what is not delivered is drained and counted as dropped. Allocates nothing.
    pub(crate) fn dispatch_events(
        &mut self,
        component: &mut dyn Component,
        mut deliver: bool,
    ) -> Option<(ComponentError, bool)> {
        let mut fault = None;
        for i in 0..self.event_inputs.len() {
            let Some(mut raw) = self.event_inputs[i].raw.take() else {
                continue;
            };
            let decl = std::mem::replace(&mut self.event_inputs[i].decl, PortDecl::placeholder());
            let id = self.event_inputs[i].id;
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
                    crate::stats::bump(&self.counters.events_dropped);
                    raw.release(sample);
                    continue;
                }
                // SAFETY: the transport guarantees `bytes` readable bytes at `ptr` until release.
                let bytes =
                    unsafe { std::slice::from_raw_parts(sample.ptr.as_ptr(), sample.bytes) };
                let event = Event::new(id, &decl.name, &decl.payload, bytes);
                let outcome = crate::slot::guarded(|| component.on_event(self, &event));
                crate::stats::bump(&self.counters.events);
                raw.release(sample);
                if let Err(f) = outcome {
                    deliver = false;
                    fault = Some(f);
                }
            }
            self.event_inputs[i].decl = decl;
            self.event_inputs[i].raw = Some(raw);
        }
        fault
    }

    /// Hands every pending service request to `on_request` (when `deliver`) and sends the
    /// responses; requests not delivered are rejected (the caller gets an error) and counted.
    pub(crate) fn dispatch_requests(
        &mut self,
        component: &mut dyn Component,
        mut deliver: bool,
    ) -> Option<(ComponentError, bool)> {
        let mut fault = None;
        for i in 0..self.servers.len() {
            let Some(mut raw) = self.servers[i].raw.take() else {
                continue;
            };
            let mut response = std::mem::take(&mut self.servers[i].response);
            let decl = std::mem::replace(&mut self.servers[i].decl, ServiceDecl::placeholder());
            let id = self.servers[i].id;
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
                    crate::stats::bump(&self.counters.requests_rejected);
                    raw.reject(req);
                    continue;
                }
                // SAFETY: the transport guarantees `bytes` readable bytes at `ptr` until answered.
                let bytes = unsafe { std::slice::from_raw_parts(req.ptr.as_ptr(), req.bytes) };
                let mut call =
                    ServiceRequest::new(id, &decl.name, &decl, req.method, bytes, &mut response);
                let outcome = crate::slot::guarded(|| component.on_request(self, &mut call));
                let answered = call.responded();
                crate::stats::bump(&self.counters.requests);
                match (outcome, answered) {
                    (Ok(()), Some(n)) => {
                        if raw.respond(req, &response[..n]).is_err() {
                            PortCounters::bump(&raw.counters().send_failures);
                        }
                    }
                    (Ok(()), None) => {
                        crate::stats::bump(&self.counters.requests_rejected);
                        raw.reject(req);
                    }
                    (Err(f), _) => {
                        crate::stats::bump(&self.counters.requests_rejected);
                        raw.reject(req);
                        deliver = false;
                        fault = Some(f);
                    }
                }
            }
            self.servers[i].response = response;
            self.servers[i].decl = decl;
            self.servers[i].raw = Some(raw);
        }
        fault
    }
}

impl PortDecl {
    fn placeholder() -> PortDecl {
        PortDecl {
            name: String::new(),
            kind: PortKind::Event,
            direction: PortDirection::Input,
            payload: crate::port::PayloadType {
                name: String::new(),
                element_size: 0,
                element_align: 1,
                slice: false,
            },
            policy: InputPolicy::Last,
            max_len: 0,
        }
    }
}

impl ServiceDecl {
    fn placeholder() -> ServiceDecl {
        ServiceDecl {
            name: String::new(),
            service_type: String::new(),
            direction: PortDirection::Provided,
            methods: Vec::new(),
        }
    }

    /// A service port declaration in code: `name` of `service_type`, direction set when opened.
    pub fn new(name: &str, service_type: &str) -> ServiceDecl {
        ServiceDecl {
            name: name.to_string(),
            service_type: service_type.to_string(),
            direction: PortDirection::Provided,
            methods: Vec::new(),
        }
    }

    /// Adds method `M`.
    pub fn method<M: crate::port::ServiceMethod>(mut self) -> ServiceDecl {
        self.methods.push(M::decl());
        self
    }
}
