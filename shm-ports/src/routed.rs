//! [`RoutedPorts`]: one `PortProvider` above both backends, which sends each port to iceoryx2
//! (same host) or Zenoh (other hosts) from the [`Route`] of its connections.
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
//! some connection with an end in this process is remote. Built without the `remote` feature,
//! such a connection is refused at creation ([`RoutedPortsError::RemoteDisabled`]).
//!
//! The combined ports (`BothPublisher`, `BothServer`) know neither backend: they join two `Raw*`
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
        self.shm = self.shm.declarations(component, decls);
        self
    }

    /// Splits the table and creates the backends (Zenoh only if a connection needs it).
    pub fn create(self) -> Result<RoutedPorts, RoutedPortsError> {
        // Validate the whole table once (kinds, one provider per required port...).
        ConnectionTable::new(self.connections.clone(), Default::default())?;
        let split = Split::of(self.connections, self.local.as_ref());
        for p in &split.promoted {
            tracing::warn!(
                "connection {p} is carried by Zenoh: its input also receives from another host, \
                 and an input receives over one backend"
            );
        }
        let on_shm = ends(&split.shm);
        let on_zenoh = ends(&split.zenoh);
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
        let shm = Arc::new(self.shm.connections(split.shm).create()?);
        Ok(RoutedPorts {
            shm,
            #[cfg(feature = "remote")]
            zenoh,
            on_shm,
            on_zenoh,
        })
    }
}

/// The connections each backend carries here.
struct Split {
    shm: Vec<Connection>,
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
        let mut s = Split {
            shm: Vec::new(),
            zenoh: Vec::new(),
            promoted: Vec::new(),
            given: Vec::new(),
        };
        for c in connections {
            let local = here(&c.from) || here(&c.to);
            let over = if c.kind != PortKind::Service && remote_inputs.contains(&c.to) {
                if c.route == Route::Shm && local {
                    s.promoted.push(format!("{} -> {}", c.from, c.to));
                }
                Route::Zenoh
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
                Route::Shm => s.shm.push(c),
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
    #[cfg(feature = "remote")]
    zenoh: Option<Arc<ZenohPorts>>,
    on_shm: BTreeSet<Endpoint>,
    on_zenoh: BTreeSet<Endpoint>,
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
            connections: Vec::new(),
            local: None,
        }
    }

    /// The shared-memory backend.
    pub fn shm(&self) -> &ShmPorts {
        &self.shm
    }

    /// The Zenoh backend, if some connection is remote.
    #[cfg(feature = "remote")]
    pub fn zenoh(&self) -> Option<&ZenohPorts> {
        self.zenoh.as_deref()
    }

    /// Stops both port service threads.
    pub fn stop(&self) {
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

    /// Where a port goes: (over iceoryx2, over Zenoh).
    fn route(&self, me: &Endpoint) -> (bool, bool) {
        let z = self.remote().is_some() && self.on_zenoh.contains(me);
        let s = self.on_shm.contains(me) || !z;
        (s, z)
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
        match self.route(&me) {
            (true, false) => self.shm.open_publisher(component, decl),
            (false, _) => self.remote_or_err(&me)?.open_publisher(component, decl),
            (true, true) => {
                let local = self.shm.open_publisher(component, decl)?;
                let remote = self.remote_or_err(&me)?.open_publisher(component, decl)?;
                Ok(Box::new(BothPublisher {
                    local,
                    remote,
                    payload: Payload::of(decl),
                    counters: counters(),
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
                .remote_or_err(&me)?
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
            (false, _) => self.remote_or_err(&me)?.open_server(component, decl, wake),
            (true, true) => {
                let local = self.shm.open_server(component, decl, wake.clone())?;
                let remote = self
                    .remote_or_err(&me)?
                    .open_server(component, decl, wake)?;
                Ok(Box::new(BothServer {
                    servers: [local, remote],
                    turn: 0,
                    counters: counters(),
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
        if decl.direction != rt_executor::port::PortDirection::Required {
            return Err(resolve::not_required(&me));
        }
        match self.route(&me) {
            (_, true) => self.remote_or_err(&me)?.open_client(component, decl),
            _ => self.shm.open_client(component, decl),
        }
    }
}

/// An output with local and remote inputs: sends on both.
struct BothPublisher {
    local: Box<dyn RawPublisher>,
    remote: Box<dyn RawPublisher>,
    payload: Payload,
    counters: Arc<PortCounters>,
}

impl RawPublisher for BothPublisher {
    fn loan(&mut self, len: usize) -> Result<RawLoan, PortSendError> {
        self.local.loan(len).inspect_err(|_| {
            PortCounters::bump(&self.counters.send_failures);
        })
    }

    fn send(&mut self, loan: RawLoan, len: usize) -> Result<(), PortSendError> {
        let bytes = self.payload.bytes_for(len);
        // Remote first: the local send hands the loaned memory to the readers.
        let remote = match self.remote.loan(len) {
            Ok(r) => {
                let n = bytes.min(r.bytes).min(loan.bytes);
                // SAFETY: both loans hold at least `n` bytes, are exclusively ours until sent,
                // and belong to different backends (they do not overlap).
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

/// The bit of a request handle that says it came from the remote backend.
const REMOTE: u64 = 1 << 63;

/// A provided port with local and remote callers: serves both, in turn.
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
