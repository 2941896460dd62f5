//! The [`Context`] a component runs in: its name, properties, ports, the clock, its cycle and
//! its own statistics.
//!
//! Ports are opened through one builder per port kind, each started by a method of the context
//! and ended by `open`:
//!
//! ```
//! # use rt_executor::{Context, port::{InputPolicy, InputPort, OutputPort}};
//! # fn f(ctx: &mut Context) -> Result<(), rt_executor::port::PortOpenError> {
//! let input: InputPort<u64> = ctx.data_input::<u64>("in").policy(InputPolicy::Last).open()?;
//! let scan: OutputPort<[f32]> = ctx.data_output::<[f32]>("scan").max_len(360).open()?;
//! # Ok(()) }
//! ```
//!
//! | started by | opens | options |
//! |---|---|---|
//! | [`Context::data_output`] | [`OutputPort`](crate::port::OutputPort) | `max_len` |
//! | [`Context::event_output`] | [`OutputPort`](crate::port::OutputPort) | `max_len` |
//! | [`Context::data_input`] | [`InputPort`](crate::port::InputPort) | `policy`, `max_len` |
//! | [`Context::event_input`] | a [`PortId`]; its events go to `on_event` | `policy`, `max_len` |
//! | [`Context::service_provided`] | a [`PortId`]; its calls go to `on_request` | |
//! | [`Context::service_required`] | [`RequiredPort`](crate::port::RequiredPort) | |
//!
//! Options apply to ports declared in code; where the component's profile declares the port,
//! the profile's values apply (a slice's `max_len` comes from the code when the profile gives
//! none). The options are listed once, in [`PortOptions`]: each is a field with its default and
//! a setter of the same name on the builders of the kinds it applies to (marker traits
//! [`InputKind`], [`MessageKind`]); adding one is one entry of that list.

mod builder;

use std::sync::Arc;
use std::time::Duration;

use crate::port::{
    PortCounterRegistry, PortCounters, PortDecl, PortDecls, PortId, PortProvider, RawServer,
    RawSubscriber, ServiceDecl, Wake,
};
use crate::properties::Properties;
use crate::stats::{ComponentCounters, Counter, CounterRegistry};
use crate::time::MonoTime;

pub use builder::{
    DataInput, DataOutput, EventInput, EventOutput, InputKind, MessageKind, PortBuilder,
    PortKindMarker, PortOptions, ProvidedService, RequiredService,
};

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
/// its own statistics. Ports open through its builders ([`Context::data_input`] and the others
/// of the [module docs](self)).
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
    pub(crate) port_counters: PortCounterRegistry,
    pub(crate) user_counters: CounterRegistry,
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
    pub fn counter(&mut self, name: &str) -> Counter {
        let mut g = match self.user_counters.lock() {
            Ok(g) => g,
            Err(p) => p.into_inner(),
        };
        if let Some((_, c)) = g.iter().find(|(n, _)| n == name) {
            return c.clone();
        }
        let c = Counter::default();
        g.push((name.to_string(), c.clone()));
        c
    }
}
