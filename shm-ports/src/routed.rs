//! [`RoutedPorts`]: one `PortProvider` above the backends, which sends each port to the
//! in-process ports (both ends in this process), iceoryx2 (same host) or Zenoh (other hosts)
//! from the [`Route`] of its connections.
//!
//! * An output connected to inputs over several backends publishes on each: the writer loans
//!   from the first of in-process, iceoryx2, Zenoh that it uses (zero-copy to those inputs), and
//!   `send` copies the written bytes to the others before publishing the loaned sample.
//! * An input receives over one backend (below). A [`Route::Local`] connection to an input that
//!   also receives from another process is carried by iceoryx2 (or Zenoh, by the rule below):
//!   its policy then orders every source in the one place that sees them all. Such a demoted
//!   connection is logged at creation. This is decided on the routes alone, so every process
//!   puts the same connections on iceoryx2. Another engine's own `Local` connection is left to
//!   that engine; one with a single end here (a table that does not match this process) goes
//!   to iceoryx2.
//! * An input receives over one backend, so that its policy (FIFO, LIFO, LAST) orders all its
//!   sources in one place: when any of its connections is remote, every connection to it is
//!   carried by Zenoh (the local outputs then also publish on Zenoh for it). Such a promoted
//!   connection is logged at creation.
//! * A provided port with callers over several backends serves them all: requests are taken from
//!   each backend in turn and answered on the one they came from.
//! * A required port has exactly one provider, and so one backend.
//! * Ports without connections go to iceoryx2.
//! * An output with no input over iceoryx2 keeps an iceoryx2 publisher for taps
//!   ([`crate::tap`]): it publishes there only while a tap reads.
//!
//! Each backend is given only the connections it carries; the Zenoh session is opened only if
//! some connection with an end in this process is remote. Built without the `remote` feature,
//! such a connection is refused at creation ([`RoutedPortsError::RemoteDisabled`]).
//!
//! The combined ports (`MultiPublisher`, `MultiServer`) know no backend: they join `Raw*`
//! ports.

use std::collections::BTreeSet;
use std::sync::Arc;

use rt_executor::port::{
    PortCounters, PortDecl, PortDecls, PortKind, PortOpenError, PortProvider, PortReceiveError,
    PortSendError, RawClient, RawLoan, RawPublisher, RawRequest, RawServer, RawSubscriber,
    ServiceDecl, Wake,
};

use crate::common::{Payload, counters, open_err, resolve};
use crate::iox::{ShmPorts, ShmPortsBuilder, ShmPortsError};
use crate::local::{LocalPorts, LocalPortsBuilder};
use crate::table::{Connection, ConnectionTable, Endpoint, Route, TableError};
#[cfg(feature = "remote")]
use crate::zenoh::{ZenohPorts, ZenohPortsBuilder, ZenohPortsError};

/// Creating the routed ports failed.
#[derive(Debug, thiserror::Error)]
pub enum RoutedPortsError {
    /// The shared-memory backend failed.
    #[error("shared-memory ports: {0}")]
    Shm(#[from] ShmPortsError),
    /// The Zenoh backend failed.
    #[cfg(feature = "remote")]
    #[error("Zenoh ports: {0}")]
    Zenoh(#[from] ZenohPortsError),
    /// The table is inconsistent.
    #[error("connection table: {0}")]
    Table(#[from] TableError),
    /// A connection with an end in this process goes over Zenoh, and this build has no Zenoh.
    #[error(
        "this binary was built without the `remote` feature; connection {connection} needs Zenoh"
    )]
    RemoteDisabled {
        /// The connection, `from -> to`.
        connection: String,
    },
}

/// Builds a [`RoutedPorts`].
#[derive(Debug, Clone)]
pub struct RoutedPortsBuilder {
    shm: ShmPortsBuilder,
    local_ports: LocalPortsBuilder,
    #[cfg(feature = "remote")]
    zenoh: ZenohPortsBuilder,
    connections: Vec<Connection>,
    local: Option<BTreeSet<String>>,
}

impl RoutedPortsBuilder {
    /// The shared-memory backend (namespace, service thread...), without connections.
    pub fn shm(mut self, b: ShmPortsBuilder) -> Self {
        self.shm = b;
        self
    }

    /// The in-process backend (how its calls wait), without connections.
    pub fn local(mut self, b: LocalPortsBuilder) -> Self {
        self.local_ports = b;
        self
    }

    /// The Zenoh backend (application, endpoints...), without connections.
    #[cfg(feature = "remote")]
    pub fn zenoh(mut self, b: ZenohPortsBuilder) -> Self {
        self.zenoh = b;
        self
    }

    /// Every connection of the application, each with its [`Route`].
    pub fn connections(mut self, connections: impl IntoIterator<Item = Connection>) -> Self {
        self.connections.extend(connections);
        self
    }

    /// The components this process hosts (default: any). Zenoh connections with no end here
    /// are left out after the routing is decided on the whole table, so that a process without
    /// a remote connection of its own opens no Zenoh session.
    pub fn local_components<S: Into<String>>(mut self, names: impl IntoIterator<Item = S>) -> Self {
        self.local = Some(names.into_iter().map(Into::into).collect());
        self
    }

    /// The declared ports of a component (given to both backends).
    pub fn declarations(mut self, component: &str, decls: PortDecls) -> Self {
        #[cfg(feature = "remote")]
        {
            self.zenoh = self.zenoh.declarations(component, decls.clone());
        }
        self.local_ports = self.local_ports.declarations(component, decls.clone());
        self.shm = self.shm.declarations(component, decls);
        self
    }

    /// Splits the table and creates the backends (Zenoh only if a connection needs it).
    pub fn create(self) -> Result<RoutedPorts, RoutedPortsError> {
        // Validate the whole table once (kinds, one provider per required port...).
        ConnectionTable::new(self.connections.clone(), Default::default())?;
        let split = Split::of(self.connections, self.local.as_ref());
        for p in &split.demoted {
            tracing::info!(
                "connection {p} is carried by iceoryx2: its input also receives from another \
                 process, and an input receives over one backend"
            );
        }
        for p in &split.promoted {
            tracing::warn!(
                "connection {p} is carried by Zenoh: its input also receives from another host, \
                 and an input receives over one backend"
            );
        }
        let on_shm = ends(&split.shm);
        let on_zenoh = ends(&split.zenoh);
        let on_local = ends(&split.local);
        #[cfg(feature = "remote")]
        let zenoh = if split.zenoh.is_empty() {
            None
        } else {
            Some(Arc::new(self.zenoh.connections(split.zenoh).create()?))
        };
        #[cfg(not(feature = "remote"))]
        if let Some(c) = split.needs_remote() {
            return Err(RoutedPortsError::RemoteDisabled {
                connection: format!("{} -> {}", c.from, c.to),
            });
        }
        let local = Arc::new(
            self.local_ports
                .connections(split.local)
                .create()
                .map_err(RoutedPortsError::Table)?,
        );
        let shm = Arc::new(self.shm.connections(split.shm).create()?);
        Ok(RoutedPorts {
            shm,
            local,
            #[cfg(feature = "remote")]
            zenoh,
            on_shm,
            on_zenoh,
            on_local,
        })
    }
}

/// The connections each backend carries here.
struct Split {
    shm: Vec<Connection>,
    /// Both ends here, carried in-process.
    local: Vec<Connection>,
    /// `from -> to` of the `Local` connections carried by iceoryx2.
    demoted: Vec<String>,
    /// With an end here, carried by Zenoh (as given, or promoted).
    zenoh: Vec<Connection>,
    /// `from -> to` of the local connections promoted to Zenoh.
    promoted: Vec<String>,
    /// Of `zenoh`, those the table itself routes over Zenoh.
    #[cfg_attr(feature = "remote", allow(dead_code))]
    given: Vec<Connection>,
}

impl Split {
    /// Routes the whole table: an input with a remote connection receives everything over Zenoh;
    /// Zenoh connections without an end in `local` are left out.
    fn of(connections: Vec<Connection>, local: Option<&BTreeSet<String>>) -> Split {
        let remote_inputs: BTreeSet<Endpoint> = connections
            .iter()
            .filter(|c| c.kind != PortKind::Service && c.route == Route::Zenoh)
            .map(|c| c.to.clone())
            .collect();
        let here = |e: &Endpoint| local.is_none_or(|l| l.contains(&e.component));
        // Inputs that receive from another process over iceoryx2: their `Local` connections
        // join them there. Decided on the routes alone, so that every process puts the same
        // connections on iceoryx2 (and sizes its services the same).
        let shm_inputs: BTreeSet<Endpoint> = connections
            .iter()
            .filter(|c| c.kind != PortKind::Service && c.route == Route::Shm)
            .map(|c| c.to.clone())
            .collect();
        let mut s = Split {
            shm: Vec::new(),
            local: Vec::new(),
            demoted: Vec::new(),
            zenoh: Vec::new(),
            promoted: Vec::new(),
            given: Vec::new(),
        };
        for c in connections {
            let local = here(&c.from) || here(&c.to);
            let both_here = here(&c.from) && here(&c.to);
            let over = if c.kind != PortKind::Service && remote_inputs.contains(&c.to) {
                if c.route != Route::Zenoh && local {
                    s.promoted.push(format!("{} -> {}", c.from, c.to));
                }
                Route::Zenoh
            } else if c.route == Route::Local
                && c.kind != PortKind::Service
                && shm_inputs.contains(&c.to)
            {
                if both_here {
                    s.demoted.push(format!("{} -> {}", c.from, c.to));
                }
                Route::Shm
            } else if c.route == Route::Local && !both_here {
                // Another engine's own connection (or, with one end here, a plan that does not
                // match this process: iceoryx2 reaches either end on this host).
                if local {
                    Route::Shm
                } else {
                    continue;
                }
            } else {
                c.route
            };
            match over {
                Route::Zenoh if local => {
                    if c.route == Route::Zenoh {
                        s.given.push(c.clone());
                    }
                    s.zenoh.push(c.over(Route::Zenoh));
                }
                Route::Zenoh => {}
                Route::Local => s.local.push(c),
                _ => s.shm.push(c.over(Route::Shm)),
            }
        }
        s
    }

    /// The connection to name when Zenoh is needed here and not built in.
    #[cfg(not(feature = "remote"))]
    fn needs_remote(&self) -> Option<&Connection> {
        self.given.first().or(self.zenoh.first())
    }
}

/// Every port at either end of `conns`.
fn ends(conns: &[Connection]) -> BTreeSet<Endpoint> {
    let mut s = BTreeSet::new();
    for c in conns {
        s.insert(c.from.clone());
        s.insert(c.to.clone());
    }
    s
}

/// Ports over iceoryx2 and Zenoh behind one [`PortProvider`], routed per connection.
pub struct RoutedPorts {
    shm: Arc<ShmPorts>,
    local: Arc<LocalPorts>,
    #[cfg(feature = "remote")]
    zenoh: Option<Arc<ZenohPorts>>,
    on_shm: BTreeSet<Endpoint>,
    on_zenoh: BTreeSet<Endpoint>,
    on_local: BTreeSet<Endpoint>,
}

impl std::fmt::Debug for RoutedPorts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut d = f.debug_struct("RoutedPorts");
        d.field("shm", &self.shm);
        #[cfg(feature = "remote")]
        d.field("zenoh", &self.zenoh);
        d.finish()
    }
}

impl RoutedPorts {
    /// A builder: `RoutedPorts::builder().shm(ShmPorts::builder().namespace(ns))
    /// .zenoh(ZenohPorts::builder().application(app).listen(..)).connections(table)
    /// .create()`.
    pub fn builder() -> RoutedPortsBuilder {
        RoutedPortsBuilder {
            shm: ShmPorts::builder(),
            #[cfg(feature = "remote")]
            zenoh: ZenohPorts::builder(),
            local_ports: LocalPorts::builder(),
            connections: Vec::new(),
            local: None,
        }
    }

    /// The shared-memory backend.
    pub fn shm(&self) -> &ShmPorts {
        &self.shm
    }

    /// The in-process backend.
    pub fn local(&self) -> &LocalPorts {
        &self.local
    }

    /// The Zenoh backend, if some connection is remote.
    #[cfg(feature = "remote")]
    pub fn zenoh(&self) -> Option<&ZenohPorts> {
        self.zenoh.as_deref()
    }

    /// Stops the port service threads and the in-process wakes.
    pub fn stop(&self) {
        self.local.stop();
        self.shm.stop();
        #[cfg(feature = "remote")]
        if let Some(z) = &self.zenoh {
            z.stop();
        }
    }

    /// The remote backend, as a provider.
    fn remote(&self) -> Option<&dyn PortProvider> {
        #[cfg(feature = "remote")]
        {
            self.zenoh.as_deref().map(|z| z as &dyn PortProvider)
        }
        #[cfg(not(feature = "remote"))]
        {
            None
        }
    }

    /// Where a port goes: (in-process, over iceoryx2, over Zenoh). A port of no connection
    /// goes to iceoryx2.
    fn route(&self, me: &Endpoint) -> (bool, bool, bool) {
        let z = self.remote().is_some() && self.on_zenoh.contains(me);
        let l = self.on_local.contains(me);
        let s = self.on_shm.contains(me) || !(z || l);
        (l, s, z)
    }

    /// The backends of `me`, in loan order: in-process, iceoryx2, Zenoh.
    fn backends(&self, me: &Endpoint) -> Result<Vec<&dyn PortProvider>, PortOpenError> {
        let (l, s, z) = self.route(me);
        let mut v: Vec<&dyn PortProvider> = Vec::with_capacity(3);
        if l {
            v.push(self.local.as_ref());
        }
        if s {
            v.push(self.shm.as_ref());
        }
        if z {
            v.push(self.remote_or_err(me)?);
        }
        Ok(v)
    }

    /// The one backend an input or a required port receives over: Zenoh, else in-process,
    /// else iceoryx2.
    fn receiver(&self, me: &Endpoint) -> Result<&dyn PortProvider, PortOpenError> {
        match self.route(me) {
            (_, _, true) => self.remote_or_err(me),
            (true, _, _) => Ok(self.local.as_ref()),
            _ => Ok(self.shm.as_ref()),
        }
    }

    fn remote_or_err(&self, me: &Endpoint) -> Result<&dyn PortProvider, PortOpenError> {
        self.remote().ok_or_else(|| open_err(me, "no Zenoh ports"))
    }
}

impl PortProvider for RoutedPorts {
    fn open_publisher(
        &self,
        component: &str,
        decl: &PortDecl,
    ) -> Result<Box<dyn RawPublisher>, PortOpenError> {
        let me = Endpoint::new(component, &decl.name);
        let mut ports = Vec::with_capacity(3);
        for b in self.backends(&me)? {
            ports.push(b.open_publisher(component, decl)?);
        }
        let (_, on_shm, _) = self.route(&me);
        if !on_shm {
            // No input over iceoryx2: its publisher is kept for taps (see `crate::tap`).
            let inner = if ports.len() == 1 {
                ports.remove(0)
            } else {
                let first = ports.remove(0);
                Box::new(MultiPublisher {
                    first,
                    others: ports,
                    payload: Payload::of(decl),
                    counters: counters(),
                })
            };
            let tap = self.shm.open_iox_publisher(component, decl)?;
            return Ok(Box::new(crate::tap::TappedPublisher::new(
                inner,
                tap,
                Payload::of(decl),
            )));
        }
        if ports.len() == 1 {
            return Ok(ports.remove(0));
        }
        let first = ports.remove(0);
        Ok(Box::new(MultiPublisher {
            first,
            others: ports,
            payload: Payload::of(decl),
            counters: counters(),
        }))
    }

    fn open_subscriber(
        &self,
        component: &str,
        decl: &PortDecl,
        wake: Option<Wake>,
    ) -> Result<Box<dyn RawSubscriber>, PortOpenError> {
        let me = Endpoint::new(component, &decl.name);
        self.receiver(&me)?.open_subscriber(component, decl, wake)
    }

    fn open_server(
        &self,
        component: &str,
        decl: &ServiceDecl,
        wake: Wake,
    ) -> Result<Box<dyn RawServer>, PortOpenError> {
        let me = Endpoint::new(component, &decl.name);
        let mut servers = Vec::with_capacity(3);
        for b in self.backends(&me)? {
            servers.push(b.open_server(component, decl, wake.clone())?);
        }
        if servers.len() == 1 {
            return Ok(servers.remove(0));
        }
        Ok(Box::new(MultiServer {
            servers,
            turn: 0,
            counters: counters(),
        }))
    }

    fn open_client(
        &self,
        component: &str,
        decl: &ServiceDecl,
    ) -> Result<Box<dyn RawClient>, PortOpenError> {
        let me = Endpoint::new(component, &decl.name);
        if decl.direction != rt_executor::port::PortDirection::Required {
            return Err(resolve::not_required(&me));
        }
        self.receiver(&me)?.open_client(component, decl)
    }
}

/// An output with inputs over several backends: sends on each.
struct MultiPublisher {
    /// The backend the writer loans from.
    first: Box<dyn RawPublisher>,
    /// The others, which get a copy.
    others: Vec<Box<dyn RawPublisher>>,
    payload: Payload,
    counters: Arc<PortCounters>,
}

impl RawPublisher for MultiPublisher {
    fn loan(&mut self, len: usize) -> Result<RawLoan, PortSendError> {
        self.first.loan(len).inspect_err(|_| {
            PortCounters::bump(&self.counters.send_failures);
        })
    }

    fn send(&mut self, loan: RawLoan, len: usize) -> Result<(), PortSendError> {
        let bytes = self.payload.bytes_for(len);
        // The copies first: sending the loan hands its memory to the readers.
        let mut others: Result<(), PortSendError> = Ok(());
        let mut any = false;
        for p in &mut self.others {
            let r = match p.loan(len) {
                Ok(r) => {
                    let n = bytes.min(r.bytes).min(loan.bytes);
                    // SAFETY: both loans hold at least `n` bytes, are exclusively ours until
                    // sent, and belong to different backends (they do not overlap).
                    unsafe { std::ptr::copy_nonoverlapping(loan.ptr.as_ptr(), r.ptr.as_ptr(), n) };
                    p.send(r, len)
                }
                Err(e) => Err(e),
            };
            any |= r.is_ok();
            if r.is_err() {
                others = others.and(r);
            }
        }
        let first = self.first.send(loan, len);
        let ok = first.is_ok() || any;
        if ok {
            PortCounters::bump(&self.counters.sent);
        }
        if first.is_err() || others.is_err() {
            PortCounters::bump(&self.counters.send_failures);
        }
        first.and(others)
    }

    fn discard(&mut self, loan: RawLoan) {
        self.first.discard(loan);
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}

/// The bits of a request handle that say which backend it came from.
const BACKEND_SHIFT: u32 = 62;
const BACKEND_MASK: u64 = 0b11 << BACKEND_SHIFT;

/// A provided port with callers over several backends: serves each, in turn.
struct MultiServer {
    servers: Vec<Box<dyn RawServer>>,
    turn: usize,
    counters: Arc<PortCounters>,
}

impl MultiServer {
    fn split(mut request: RawRequest) -> (usize, RawRequest) {
        let i = ((request.handle & BACKEND_MASK) >> BACKEND_SHIFT) as usize;
        request.handle &= !BACKEND_MASK;
        (i, request)
    }
}

impl RawServer for MultiServer {
    fn receive(&mut self) -> Result<Option<RawRequest>, PortReceiveError> {
        let mut err = None;
        let n = self.servers.len();
        for k in 0..n {
            let i = (self.turn + k) % n;
            match self.servers[i].receive() {
                Ok(Some(mut r)) => {
                    self.turn = (i + 1) % n;
                    r.handle |= (i as u64) << BACKEND_SHIFT;
                    PortCounters::bump(&self.counters.received);
                    return Ok(Some(r));
                }
                Ok(None) => {}
                Err(e) => err = Some(e),
            }
        }
        match err {
            Some(e) => Err(e),
            None => Ok(None),
        }
    }

    fn respond(&mut self, request: RawRequest, response: &[u8]) -> Result<(), PortSendError> {
        let (i, request) = Self::split(request);
        let Some(s) = self.servers.get_mut(i) else {
            return Err(PortSendError::TransportFailure);
        };
        let r = s.respond(request, response);
        match r {
            Ok(()) => PortCounters::bump(&self.counters.sent),
            Err(_) => PortCounters::bump(&self.counters.send_failures),
        }
        r
    }

    fn reject(&mut self, request: RawRequest) {
        let (i, request) = Self::split(request);
        if let Some(s) = self.servers.get_mut(i) {
            s.reject(request);
        }
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}
