//! The in-process backend: [`LocalPorts`], the ports of connections whose both ends are
//! components of this engine process, with the semantics of the iceoryx2 ports and none of their
//! costs (no shared-memory service, no event socket, no system call).
//!
//! * **Data and event ports** (`data`): an output's samples come from a pool preallocated when it
//!   opens (its loans are zero-copy, for slices as for fixed types; the pool holds as many
//!   samples as the iceoryx2 output's segment, each as large as the declared `max_len`); a send
//!   shares one sample with every input by reference count. Each input keeps, per connected
//!   output, a ring sized by its queue (FIFO, LIFO, LAST), drops counted as `dropped`, LAST
//!   replacements as `overwritten`, out of samples as `send_failures`: the counters of the
//!   iceoryx2 ports. Types are compared when the second end of a connection opens, with the
//!   key and the error of the iceoryx2 ports ([`PortOpenError::Incompatible`] naming both ends
//!   and both types).
//! * **Service ports** (`service`): a required port's call slots with preallocated request and
//!   response buffers, blocking (`wait_response`, with the `CallWait` of the iceoryx2 ports and
//!   a timeout) and non-blocking (`poll_response`, `cancel`); a rejected call fails with
//!   `PortCallError::Failed`, a provider that is gone with `NoProvider`.
//! * **Steady state**: no lock, no allocation, no system call. The one system call is the futex
//!   wake of a caller that parked (it waited longer than its spin) and the futex wait of that
//!   caller; a caller that is not parked is never woken.
//!
//! # Where `on_event` and `on_request` run
//!
//! On the sender's thread, as in the OPRoS engine. A send (or a call) calls the receiver's
//! [`Wake`], which is the engine's slot waker: when the receiving component is free it runs its
//! `on_event` (or `on_request`, or a passive component's cycle) right there, before `send`
//! returns; when it is inside another callback on another thread, that thread runs the work as
//! soon as its callback returns (see `rt_executor::slot`), and the sender returns at once. No
//! thread is woken and no port service thread is involved, which is what makes a same-engine
//! event or call cost well under a microsecond.
//!
//! **Realtime cost**: a sender's cycle includes the callbacks of the free receivers of what it
//! sends (its `on_execute` time grows by the receivers' `on_event`/`on_request` time, and their
//! deadline budget is charged to the sender's thread at the sender's priority). A component whose
//! cycle must not carry that cost keeps the receiver on another node (iceoryx2, served by that
//! engine's port service thread) or gives it a data input it reads in its own cycle.
//!
//! # Why the queues are written here
//!
//! The rings (`ring.rs`) are bounded, preallocated at open time, allocation-free and lock-free,
//! and a full ring drops its oldest entry from the producer side (what FIFO and LIFO inputs need,
//! and the single-entry ring of a LAST input). No crate of the workspace offers that
//! combination: `crossbeam`'s `ArrayQueue::force_push` comes closest but is not in the
//! dependency tree and offers no LIFO or latest-value view, so the inputs build those from the
//! rings as the iceoryx2 inputs build them from their subscriber queues. The ring protocol is
//! written down in `ring.rs` and checked by a stress test there.
//!
//! # Limits
//!
//! A port is opened once per process (a second open while it is open is refused with an error);
//! an output may be reopened after it was dropped. [`LocalPorts::stop`] ends the wakes: after it,
//! no send calls a `Wake` (ports stay usable by polling).

pub(crate) mod data;
pub(crate) mod ring;
pub(crate) mod service;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use rt_executor::port::{
    PortDecl, PortDecls, PortOpenError, PortProvider, RawClient, RawPublisher, RawServer,
    RawSubscriber, ServiceDecl, Wake,
};

use self::data::{Channel, LocalPublisher, LocalSubscriber, OutputShared, Source};
use self::service::{CallerShared, LocalClient, LocalServer, ServiceShared};
use crate::common::{
    Payload, TypeKey, counters, incompatible, max_request_bytes, max_response_bytes, open_err,
    resolve,
};
use crate::iox::client::CallWait;
use crate::table::{ConnectionTable, Endpoint, TableError, TableInput, borrowed_for, queue_len};

/// Builds a [`LocalPorts`].
#[derive(Debug, Clone, Default)]
pub struct LocalPortsBuilder {
    table: TableInput,
    call_wait: CallWait,
}

impl LocalPortsBuilder {
    /// The connections this backend carries (both ends in this process).
    pub fn connections(
        mut self,
        connections: impl IntoIterator<Item = crate::table::Connection>,
    ) -> Self {
        self.table.connections(connections);
        self
    }

    /// The declared ports of a component (they size an output's pool when one of its inputs
    /// opens first).
    pub fn declarations(mut self, component: &str, decls: PortDecls) -> Self {
        self.table.declarations(component, decls);
        self
    }

    /// How blocking service calls wait (default: spin 20 µs, then park).
    pub fn call_wait(mut self, wait: CallWait) -> Self {
        self.call_wait = wait;
        self
    }

    /// Checks the table.
    pub fn create(self) -> Result<LocalPorts, TableError> {
        Ok(LocalPorts {
            table: self.table.check()?,
            call_wait: self.call_wait,
            outputs: Mutex::new(BTreeMap::new()),
            services: Mutex::new(BTreeMap::new()),
            order: Arc::new(AtomicU64::new(0)),
            stopped: Arc::new(AtomicBool::new(false)),
        })
    }
}

/// Data, event and service ports between components of this process (see the module docs).
pub struct LocalPorts {
    table: ConnectionTable,
    call_wait: CallWait,
    outputs: Mutex<BTreeMap<Endpoint, Arc<OutputShared>>>,
    services: Mutex<BTreeMap<Endpoint, Arc<ServiceShared>>>,
    order: Arc<AtomicU64>,
    stopped: Arc<AtomicBool>,
}

impl std::fmt::Debug for LocalPorts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocalPorts")
            .field("connections", &self.table.connections().len())
            .finish()
    }
}

impl LocalPorts {
    /// A builder: `LocalPorts::builder().connections(table).create()`.
    pub fn builder() -> LocalPortsBuilder {
        LocalPortsBuilder::default()
    }

    /// The checked connection table.
    pub fn table(&self) -> &ConnectionTable {
        &self.table
    }

    /// Ends the wakes: no send calls a `Wake` after this returns (a callback a send started
    /// before may still be running on that sender's thread). Opening an input that must be
    /// woken, or a provided port, fails from now on.
    pub fn stop(&self) {
        self.stopped.store(true, Ordering::Release);
    }

    fn running(&self) -> bool {
        !self.stopped.load(Ordering::Acquire)
    }

    /// The shared state of output `o` (created with `me_key` if it does not exist), checked
    /// against `me_key`: `me` is the end being opened.
    fn output(
        &self,
        o: &Endpoint,
        me: &Endpoint,
        me_key: &TypeKey,
        local_input: Option<&PortDecl>,
    ) -> Result<Arc<OutputShared>, PortOpenError> {
        let mut map = match self.outputs.lock() {
            Ok(g) => g,
            Err(p) => p.into_inner(),
        };
        let entry = map
            .entry(o.clone())
            .or_insert_with(|| {
                Arc::new(OutputShared::new(
                    me_key.clone(),
                    self.table.output_sizing(o, local_input),
                    self.table.inputs_of(o).to_vec(),
                ))
            })
            .clone();
        if entry.key != *me_key {
            let me_is_source = me == o;
            let peer = if me_is_source {
                format!("an input of {o}")
            } else {
                o.to_string()
            };
            return Err(incompatible(me, me_key, peer, &entry.key, me_is_source));
        }
        Ok(entry)
    }

    fn service(
        &self,
        provided: &Endpoint,
        me: &Endpoint,
        me_key: &TypeKey,
    ) -> Result<Arc<ServiceShared>, PortOpenError> {
        let mut map = match self.services.lock() {
            Ok(g) => g,
            Err(p) => p.into_inner(),
        };
        let entry = map
            .entry(provided.clone())
            .or_insert_with(|| {
                Arc::new(ServiceShared::new(
                    provided.clone(),
                    me_key.clone(),
                    self.table.callers_of(provided).to_vec(),
                ))
            })
            .clone();
        if entry.key != *me_key {
            let me_is_source = me != provided;
            let peer = if me_is_source {
                provided.to_string()
            } else {
                "its caller".to_string()
            };
            return Err(incompatible(me, me_key, peer, &entry.key, me_is_source));
        }
        Ok(entry)
    }
}

impl PortProvider for LocalPorts {
    fn open_publisher(
        &self,
        component: &str,
        decl: &PortDecl,
    ) -> Result<Box<dyn RawPublisher>, PortOpenError> {
        let me = resolve::output(&self.table, component, decl)?;
        let key = TypeKey::of_payload(&decl.payload);
        let shared = self.output(&me, &me, &key, None)?;
        let payload = Payload::of(decl);
        let pool = shared.open_pool(&payload).map_err(|e| open_err(&me, e))?;
        if pool.sample_bytes() < payload.max_bytes() {
            return Err(open_err(
                &me,
                format!(
                    "its samples were sized for {} bytes, this output needs {}",
                    pool.sample_bytes(),
                    payload.max_bytes()
                ),
            ));
        }
        Ok(Box::new(LocalPublisher::new(
            shared,
            pool,
            payload,
            self.order.clone(),
            self.stopped.clone(),
        )))
    }

    fn open_subscriber(
        &self,
        component: &str,
        decl: &PortDecl,
        wake: Option<Wake>,
    ) -> Result<Box<dyn RawSubscriber>, PortOpenError> {
        let input = resolve::input(&self.table, component, decl, wake.is_some(), self.running())?;
        let me = &input.me;
        let key = TypeKey::of_payload(&decl.payload);
        let counters = counters();
        let mut sources = Vec::with_capacity(input.outputs.len());
        for o in &input.outputs {
            let shared = self.output(o, me, &key, Some(decl))?;
            let s = shared.sizing;
            let (need_q, need_b) = (queue_len(input.policy), borrowed_for(input.policy));
            if s.max_buffer < need_q || s.max_borrowed < need_b {
                return Err(open_err(
                    me,
                    format!(
                        "the samples of {o} were sized for queues of {} and {} held samples, \
                         this input ({:?}) needs {need_q} and {need_b}: give the ports the \
                         declarations of every component, or set the connection's queue",
                        s.max_buffer, s.max_borrowed, input.policy
                    ),
                ));
            }
            let Some(index) = shared.inputs.iter().position(|i| i == me) else {
                return Err(open_err(me, format!("{o} does not list this input")));
            };
            let channel = Arc::new(Channel::new(input.policy, counters.clone(), wake.clone()));
            if !shared.attach(index, channel.clone()) {
                return Err(open_err(me, "the input is already open in this process"));
            }
            sources.push(Source::new(shared, channel));
        }
        // As the iceoryx2 input: a woken input is woken once when it is attached, so that
        // nothing sent before is missed.
        if let Some(w) = &wake
            && self.running()
        {
            w.wake();
        }
        Ok(Box::new(LocalSubscriber::new(
            sources,
            input.policy,
            counters,
        )))
    }

    fn open_server(
        &self,
        component: &str,
        decl: &ServiceDecl,
        wake: Wake,
    ) -> Result<Box<dyn RawServer>, PortOpenError> {
        let provided = resolve::provided(&self.table, component, decl, self.running())?;
        let me = &provided.me;
        let key = TypeKey::of_service(decl);
        let shared = self.service(me, me, &key)?;
        let Some(server) = shared.attach_server(wake) else {
            return Err(open_err(
                me,
                "the provided port is already open in this process",
            ));
        };
        Ok(Box::new(LocalServer::new(
            shared,
            server,
            max_response_bytes(&decl.methods),
        )))
    }

    fn open_client(
        &self,
        component: &str,
        decl: &ServiceDecl,
    ) -> Result<Box<dyn RawClient>, PortOpenError> {
        let required = resolve::required(&self.table, component, decl)?;
        let me = &required.me;
        let key = TypeKey::of_service(decl);
        let shared = self.service(&required.provided, me, &key)?;
        let caller = Arc::new(
            CallerShared::new(
                max_request_bytes(&decl.methods),
                max_response_bytes(&decl.methods),
            )
            .map_err(|e| open_err(me, e))?,
        );
        let Some(index) = shared.callers.iter().position(|c| c == me) else {
            return Err(open_err(
                me,
                format!("{} does not list this caller", shared.me),
            ));
        };
        if !shared.attach_caller(index, caller.clone()) {
            return Err(open_err(
                me,
                "the required port is already open in this process",
            ));
        }
        Ok(Box::new(LocalClient::new(
            shared,
            caller,
            decl.methods.clone(),
            self.call_wait,
            self.stopped.clone(),
        )))
    }
}
