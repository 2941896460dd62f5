//! [`RoutedTransport`]: one `PortProvider` that sends each port to iceoryx2 (same host) or
//! Zenoh (other hosts) from the transport of its connections.
//!
//! * An output connected to local and remote inputs publishes on both: the writer loans from
//!   iceoryx2 (zero-copy to the local inputs), and `send` copies the written bytes to the Zenoh
//!   publisher before publishing the iceoryx2 sample.
//! * An input receives over one backend, so that its policy (FIFO, LIFO, LAST) orders all its
//!   sources in one place: when any of its connections is remote, every connection to it is
//!   carried by Zenoh (the local outputs then also publish on Zenoh for it). Such a promoted
//!   connection is logged at creation.
//! * A provided port with local and remote callers serves both: requests are taken from either
//!   backend in turn and answered on the one they came from.
//! * A required port has exactly one provider, and so one backend.
//! * Ports without connections go to iceoryx2.
//!
//! Each backend is given only the connections it carries; the Zenoh session is opened only if
//! some connection is remote.

use std::collections::BTreeSet;
use std::sync::Arc;

use rt_executor::port::{
    PortCounters, PortDecl, PortDecls, PortDirection, PortKind, PortOpenError, PortProvider,
    PortReceiveError, PortSendError, RawClient, RawLoan, RawPublisher, RawRequest, RawServer,
    RawSubscriber, ServiceDecl, Wake,
};

use super::{ZenohTransport, ZenohTransportBuilder, ZenohTransportError};
use crate::iox::transport_err;
use crate::table::{Connection, Endpoint, TableError, Transport};
use crate::transport::{ShmTransport, ShmTransportBuilder, TransportError};

/// Creating the routed transport failed.
#[derive(Debug, thiserror::Error)]
pub enum RoutedTransportError {
    /// The shared-memory backend failed.
    #[error("shared-memory ports: {0}")]
    Shm(#[from] TransportError),
    /// The Zenoh backend failed.
    #[error("Zenoh ports: {0}")]
    Zenoh(#[from] ZenohTransportError),
    /// The table is inconsistent.
    #[error("connection table: {0}")]
    Table(#[from] TableError),
}

/// Builds a [`RoutedTransport`].
#[derive(Debug, Clone)]
pub struct RoutedTransportBuilder {
    shm: ShmTransportBuilder,
    zenoh: ZenohTransportBuilder,
    connections: Vec<Connection>,
    local: Option<BTreeSet<String>>,
}

impl RoutedTransportBuilder {
    /// The shared-memory backend (namespace, service thread...), without connections.
    pub fn shm(mut self, b: ShmTransportBuilder) -> Self {
        self.shm = b;
        self
    }

    /// The Zenoh backend (application, endpoints...), without connections.
    pub fn zenoh(mut self, b: ZenohTransportBuilder) -> Self {
        self.zenoh = b;
        self
    }

    /// Every connection of the application, each with its [`Transport`].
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
        self.shm = self.shm.declarations(component, decls.clone());
        self.zenoh = self.zenoh.declarations(component, decls);
        self
    }

    /// Splits the table and creates the backends (Zenoh only if a connection needs it).
    pub fn create(self) -> Result<RoutedTransport, RoutedTransportError> {
        // Validate the whole table once (kinds, one provider per required port...).
        crate::table::ConnectionTable::new(self.connections.clone(), Default::default())?;
        let remote_inputs: BTreeSet<Endpoint> = self
            .connections
            .iter()
            .filter(|c| c.kind != PortKind::Service && c.transport == Transport::Zenoh)
            .map(|c| c.to.clone())
            .collect();
        let mut shm_conns = Vec::new();
        let mut zenoh_conns = Vec::new();
        let mut promoted = Vec::new();
        for c in self.connections {
            let here = |e: &Endpoint| self.local.as_ref().is_none_or(|l| l.contains(&e.component));
            let local = here(&c.from) || here(&c.to);
            let over = if c.kind != PortKind::Service && remote_inputs.contains(&c.to) {
                if c.transport == Transport::Shm && local {
                    promoted.push(format!("{} -> {}", c.from, c.to));
                }
                Transport::Zenoh
            } else {
                c.transport
            };
            match over {
                Transport::Shm => shm_conns.push(c),
                Transport::Zenoh if local => zenoh_conns.push(c.over(Transport::Zenoh)),
                Transport::Zenoh => {}
            }
        }
        for p in &promoted {
            tracing::warn!(
                "connection {p} is carried by Zenoh: its input also receives from another host, \
                 and an input receives over one transport"
            );
        }
        let kinds = |conns: &[Connection]| {
            let mut s = BTreeSet::new();
            for c in conns {
                s.insert(c.from.clone());
                s.insert(c.to.clone());
            }
            s
        };
        let on_shm = kinds(&shm_conns);
        let on_zenoh = kinds(&zenoh_conns);
        let zenoh = if zenoh_conns.is_empty() {
            None
        } else {
            Some(Arc::new(self.zenoh.connections(zenoh_conns).create()?))
        };
        let shm = Arc::new(self.shm.connections(shm_conns).create()?);
        Ok(RoutedTransport {
            shm,
            zenoh,
            on_shm,
            on_zenoh,
        })
    }
}

/// Ports over iceoryx2 and Zenoh behind one [`PortProvider`], routed per connection.
pub struct RoutedTransport {
    shm: Arc<ShmTransport>,
    zenoh: Option<Arc<ZenohTransport>>,
    on_shm: BTreeSet<Endpoint>,
    on_zenoh: BTreeSet<Endpoint>,
}

impl std::fmt::Debug for RoutedTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RoutedTransport")
            .field("shm", &self.shm)
            .field("zenoh", &self.zenoh)
            .finish()
    }
}

impl RoutedTransport {
    /// A builder: `RoutedTransport::builder().shm(ShmTransport::builder().namespace(ns))
    /// .zenoh(ZenohTransport::builder().application(app).listen(..)).connections(table)
    /// .create()`.
    pub fn builder() -> RoutedTransportBuilder {
        RoutedTransportBuilder {
            shm: ShmTransport::builder(),
            zenoh: ZenohTransport::builder(),
            connections: Vec::new(),
            local: None,
        }
    }

    /// The shared-memory backend.
    pub fn shm(&self) -> &ShmTransport {
        &self.shm
    }

    /// The Zenoh backend, if some connection is remote.
    pub fn zenoh(&self) -> Option<&ZenohTransport> {
        self.zenoh.as_deref()
    }

    /// Stops both port service threads.
    pub fn stop(&self) {
        self.shm.stop();
        if let Some(z) = &self.zenoh {
            z.stop();
        }
    }

    /// Where a port goes: (over iceoryx2, over Zenoh).
    fn route(&self, me: &Endpoint) -> (bool, bool) {
        let z = self.zenoh.is_some() && self.on_zenoh.contains(me);
        let s = self.on_shm.contains(me) || !z;
        (s, z)
    }

    fn zenoh_or_err(&self, me: &Endpoint) -> Result<&ZenohTransport, PortOpenError> {
        self.zenoh
            .as_deref()
            .ok_or_else(|| transport_err(me, "no Zenoh transport"))
    }
}

impl PortProvider for RoutedTransport {
    fn open_publisher(
        &self,
        component: &str,
        decl: &PortDecl,
    ) -> Result<Box<dyn RawPublisher>, PortOpenError> {
        let me = Endpoint::new(component, &decl.name);
        match self.route(&me) {
            (true, false) => self.shm.open_publisher(component, decl),
            (false, _) => self.zenoh_or_err(&me)?.open_publisher(component, decl),
            (true, true) => {
                let local = self.shm.open_publisher(component, decl)?;
                let remote = self.zenoh_or_err(&me)?.open_publisher(component, decl)?;
                Ok(Box::new(BothPublisher {
                    local,
                    remote,
                    element_size: decl.payload.element_size,
                    slice: decl.payload.slice,
                    counters: Arc::new(PortCounters::default()),
                }))
            }
        }
    }

    fn open_subscriber(
        &self,
        component: &str,
        decl: &PortDecl,
        wake: Option<Wake>,
    ) -> Result<Box<dyn RawSubscriber>, PortOpenError> {
        let me = Endpoint::new(component, &decl.name);
        match self.route(&me) {
            (_, true) => self
                .zenoh_or_err(&me)?
                .open_subscriber(component, decl, wake),
            _ => self.shm.open_subscriber(component, decl, wake),
        }
    }

    fn open_server(
        &self,
        component: &str,
        decl: &ServiceDecl,
        wake: Wake,
    ) -> Result<Box<dyn RawServer>, PortOpenError> {
        let me = Endpoint::new(component, &decl.name);
        match self.route(&me) {
            (true, false) => self.shm.open_server(component, decl, wake),
            (false, _) => self.zenoh_or_err(&me)?.open_server(component, decl, wake),
            (true, true) => {
                let local = self.shm.open_server(component, decl, wake.clone())?;
                let remote = self.zenoh_or_err(&me)?.open_server(component, decl, wake)?;
                Ok(Box::new(BothServer {
                    servers: [local, remote],
                    turn: 0,
                    counters: Arc::new(PortCounters::default()),
                }))
            }
        }
    }

    fn open_client(
        &self,
        component: &str,
        decl: &ServiceDecl,
    ) -> Result<Box<dyn RawClient>, PortOpenError> {
        let me = Endpoint::new(component, &decl.name);
        if decl.direction != PortDirection::Required {
            return Err(transport_err(&me, "not a required service port"));
        }
        match self.route(&me) {
            (_, true) => self.zenoh_or_err(&me)?.open_client(component, decl),
            _ => self.shm.open_client(component, decl),
        }
    }
}

/// An output with local and remote inputs.
struct BothPublisher {
    local: Box<dyn RawPublisher>,
    remote: Box<dyn RawPublisher>,
    element_size: usize,
    slice: bool,
    counters: Arc<PortCounters>,
}

impl RawPublisher for BothPublisher {
    fn loan(&mut self, len: usize) -> Result<RawLoan, PortSendError> {
        self.local.loan(len).inspect_err(|_| {
            PortCounters::bump(&self.counters.send_failures);
        })
    }

    fn send(&mut self, loan: RawLoan, len: usize) -> Result<(), PortSendError> {
        let bytes = if self.slice {
            self.element_size * len
        } else {
            self.element_size
        };
        // Remote first: the local send hands the loaned memory to the readers.
        let remote = match self.remote.loan(len) {
            Ok(r) => {
                let n = bytes.min(r.bytes).min(loan.bytes);
                // SAFETY: both loans hold at least `n` bytes, are exclusively ours until sent,
                // and belong to different transports (they do not overlap).
                unsafe { std::ptr::copy_nonoverlapping(loan.ptr.as_ptr(), r.ptr.as_ptr(), n) };
                self.remote.send(r, len)
            }
            Err(e) => Err(e),
        };
        let local = self.local.send(loan, len);
        match (&local, &remote) {
            (Ok(()), Ok(())) => PortCounters::bump(&self.counters.sent),
            (Ok(()), Err(_)) | (Err(_), Ok(())) => {
                PortCounters::bump(&self.counters.sent);
                PortCounters::bump(&self.counters.send_failures);
            }
            _ => PortCounters::bump(&self.counters.send_failures),
        }
        local.and(remote)
    }

    fn discard(&mut self, loan: RawLoan) {
        self.local.discard(loan);
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}

/// The bit of a request handle that says it came over Zenoh.
const REMOTE: u64 = 1 << 63;

/// A provided port with local and remote callers.
struct BothServer {
    servers: [Box<dyn RawServer>; 2],
    turn: usize,
    counters: Arc<PortCounters>,
}

impl RawServer for BothServer {
    fn receive(&mut self) -> Result<Option<RawRequest>, PortReceiveError> {
        let mut err = None;
        for k in 0..2 {
            let i = (self.turn + k) % 2;
            match self.servers[i].receive() {
                Ok(Some(mut r)) => {
                    self.turn = (i + 1) % 2;
                    if i == 1 {
                        r.handle |= REMOTE;
                    }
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

    fn respond(&mut self, mut request: RawRequest, response: &[u8]) -> Result<(), PortSendError> {
        let i = usize::from(request.handle & REMOTE != 0);
        request.handle &= !REMOTE;
        let r = self.servers[i].respond(request, response);
        match r {
            Ok(()) => PortCounters::bump(&self.counters.sent),
            Err(_) => PortCounters::bump(&self.counters.send_failures),
        }
        r
    }

    fn reject(&mut self, mut request: RawRequest) {
        let i = usize::from(request.handle & REMOTE != 0);
        request.handle &= !REMOTE;
        self.servers[i].reject(request);
    }

    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}
