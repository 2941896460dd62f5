//! The Zenoh backend (other hosts): [`ZenohTransport`] implements
//! `rt_executor::port::PortProvider` over one Zenoh session per process, in peer mode, with
//! explicit endpoints and no scouting.
//!
//! | port | Zenoh |
//! |---|---|
//! | data/event output `c.p` | a publisher on `opros/<app>/p/<c>/<p>`; a liveliness token with its type |
//! | data/event input | a subscriber on the key of every connected output; the policy merges them |
//! | provided service `c.p` | a queryable on `opros/<app>/s/<c>/<p>` |
//! | required service | a querier on its provider's key; one query per call |
//! | the engine | a liveliness token `opros/<app>/n/<node>` (what the run report lists as peers) |
//!
//! Keys are scoped by the application name, which every host of a run agrees on (the
//! crate README). Types are checked at connect: each port declares a liveliness token carrying its
//! type name and layout, and opening a port looks up the tokens of the ports it connects to; a
//! different type fails with [`PortOpenError::Incompatible`] naming both ports and both types.
//! A peer that appears later with another type is reported (`tracing` error, and
//! [`ZenohStats::incompatible_peers`]); every sample and request also carries a hash of its
//! type, and one of another type is refused and counted as malformed.
//!
//! Zenoh allocates for every message; the realtime hot-path rules (no allocation, no lock, no
//! system call when polling) are those of the same-host iceoryx2 ports. What this backend
//! guarantees: a receive copies into a buffer allocated at open and allocates nothing on the
//! reader's thread.

pub(crate) mod client;
pub(crate) mod dispatch;
pub mod mesh;
pub(crate) mod publisher;
pub mod routed;
pub(crate) mod server;
pub(crate) mod subscriber;
pub(crate) mod wire;

use std::collections::BTreeMap;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rt_executor::port::{
    PortDecl, PortDecls, PortDirection, PortKind, PortOpenError, PortProvider, RawClient,
    RawPublisher, RawServer, RawSubscriber, ServiceDecl, Wake,
};
use zenoh::Wait;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::qos::CongestionControl;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::sample::SampleKind;

use crate::iox::thread::ServiceThreadConfig;
use crate::iox::{Line64, TypeKey, lines_for, transport_err};
use crate::table::{Connection, ConnectionTable, Endpoint, TableError, check_policy};

pub use dispatch::ZenohThreadStats;
pub use mesh::{Mesh, MeshEndpoints, MeshNode};
pub use routed::{RoutedTransport, RoutedTransportBuilder, RoutedTransportError};
use wire::{Keys, Role};

/// What a port's buffer holds from the start; larger payloads grow it once, up to the port's
/// maximum (so that a port declared for 16 M elements does not take its maximum up front).
pub(crate) const INITIAL_BUFFER: usize = 64 * 1024;

/// A 64-byte-aligned buffer of at least the requested bytes.
pub(crate) struct AlignedBuf {
    lines: Vec<Line64>,
}

impl AlignedBuf {
    pub(crate) fn new(bytes: usize) -> AlignedBuf {
        AlignedBuf {
            lines: vec![Line64([0; 64]); lines_for(bytes)],
        }
    }

    /// A buffer for payloads of up to `max` bytes, of [`INITIAL_BUFFER`] at first.
    pub(crate) fn up_to(max: usize) -> AlignedBuf {
        AlignedBuf::new(max.min(INITIAL_BUFFER))
    }

    /// Makes room for `bytes` (at most `max`): grows to the next power of two, once per
    /// doubling; returns whether it has room.
    pub(crate) fn reserve(&mut self, bytes: usize, max: usize) -> bool {
        if bytes <= self.capacity() {
            return true;
        }
        if bytes > max.max(self.capacity()) {
            return false;
        }
        let want = bytes.next_power_of_two().min(max.max(bytes));
        *self = AlignedBuf::new(want);
        true
    }

    pub(crate) fn capacity(&self) -> usize {
        self.lines.len() * 64
    }

    pub(crate) fn ptr(&mut self) -> NonNull<u8> {
        NonNull::from(self.bytes_mut()).cast::<u8>()
    }

    pub(crate) fn bytes(&self) -> &[u8] {
        // SAFETY: `Line64` is 64 plain bytes without padding; the vector holds `lines.len()`
        // initialised lines, contiguous, borrowed for the lifetime of `&self`.
        unsafe { std::slice::from_raw_parts(self.lines.as_ptr().cast::<u8>(), self.capacity()) }
    }

    pub(crate) fn bytes_mut(&mut self) -> &mut [u8] {
        let n = self.capacity();
        // SAFETY: as in `bytes`, borrowed mutably (exclusively) for the lifetime of `&mut self`;
        // every byte pattern is a valid `u8`.
        unsafe { std::slice::from_raw_parts_mut(self.lines.as_mut_ptr().cast::<u8>(), n) }
    }
}

/// Creating the Zenoh transport failed.
#[derive(Debug, thiserror::Error)]
pub enum ZenohTransportError {
    /// No application name (it scopes every key expression; every host must use the same).
    #[error("the Zenoh transport needs the application name (it scopes every key expression)")]
    Application,
    /// The connection table is inconsistent.
    #[error("connection table: {0}")]
    Table(#[from] TableError),
    /// An endpoint is not a Zenoh endpoint.
    #[error("Zenoh endpoint '{endpoint}' is invalid: {message}")]
    Endpoint {
        /// The endpoint as given.
        endpoint: String,
        /// What Zenoh said.
        message: String,
    },
    /// Zenoh refused the session (a listen address that is not ours, a port in use...).
    #[error("cannot open the Zenoh session (listen {listen:?}, connect {connect:?}): {message}")]
    Session {
        /// Listen endpoints.
        listen: Vec<String>,
        /// Connect endpoints.
        connect: Vec<String>,
        /// What Zenoh said.
        message: String,
    },
    /// The port service thread could not be spawned.
    #[error("cannot spawn the Zenoh port service thread: {0}")]
    Spawn(#[from] std::io::Error),
}

/// What the transport observed of its peers.
#[derive(Debug, Default)]
pub struct ZenohStats {
    /// Peer ports that appeared with a type other than this process' port expects (each one is
    /// also logged as an error naming both ports and types).
    pub incompatible_peers: AtomicU64,
}

/// One other engine of the application, as this process saw it (from its liveliness token).
#[derive(Debug, Clone, PartialEq)]
pub struct PeerNode {
    /// Its node name.
    pub node: String,
    /// Whether it is reachable now.
    pub alive: bool,
    /// How often it appeared.
    pub joined: u32,
    /// How often it went away (stopped, crashed, or its link closed).
    pub left: u32,
    /// Seconds after this transport was created when it first appeared.
    pub first_seen_s: f64,
    /// Seconds after this transport was created of its last change.
    pub last_change_s: f64,
}

/// Builds a [`ZenohTransport`].
#[derive(Debug, Clone)]
pub struct ZenohTransportBuilder {
    application: Option<String>,
    node_name: Option<String>,
    connections: Vec<Connection>,
    decls: BTreeMap<String, PortDecls>,
    listen: Vec<String>,
    connect: Vec<String>,
    config: Option<zenoh::Config>,
    service_thread: ServiceThreadConfig,
    query_timeout: Duration,
    peer_wait: Duration,
    congestion: CongestionControl,
}

impl ZenohTransportBuilder {
    /// The application's name: the scope of every key expression. Every process of the run,
    /// on every host, must use the same. Required.
    pub fn application(mut self, name: &str) -> Self {
        self.application = Some(name.to_string());
        self
    }

    /// This process' node name (announced to the other engines; default: none).
    pub fn node_name(mut self, name: &str) -> Self {
        self.node_name = Some(name.to_string());
        self
    }

    /// The application's connections (the same table in every process).
    pub fn connections(mut self, connections: impl IntoIterator<Item = Connection>) -> Self {
        self.connections.extend(connections);
        self
    }

    /// The declared ports of a component (inputs of other processes use them for their policy).
    pub fn declarations(mut self, component: &str, decls: PortDecls) -> Self {
        self.decls.insert(component.to_string(), decls);
        self
    }

    /// Zenoh endpoints to listen on (`tcp/10.77.0.1:17001`). Default: none.
    pub fn listen(mut self, endpoints: impl IntoIterator<Item = impl Into<String>>) -> Self {
        self.listen.extend(endpoints.into_iter().map(Into::into));
        self
    }

    /// Zenoh endpoints of peers to connect to (retried in the background until they answer,
    /// and again whenever the link closes). Default: none.
    pub fn connect(mut self, endpoints: impl IntoIterator<Item = impl Into<String>>) -> Self {
        self.connect.extend(endpoints.into_iter().map(Into::into));
        self
    }

    /// A Zenoh configuration to start from (the transport then sets peer mode, the endpoints
    /// and turns scouting off).
    pub fn config(mut self, config: zenoh::Config) -> Self {
        self.config = Some(config);
        self
    }

    /// Scheduling of the port service thread (`opros-zenoh`), which calls the `Wake` of event
    /// inputs, woken data inputs and provided ports.
    pub fn service_thread(mut self, config: ServiceThreadConfig) -> Self {
        self.service_thread = config;
        self
    }

    /// Zenoh's own limit on a call (default 10 s): a wait longer than this ends with
    /// `Timeout` when it passes.
    pub fn query_timeout(mut self, timeout: Duration) -> Self {
        self.query_timeout = timeout;
        self
    }

    /// How long opening a port waits for the connected peers' type tokens (default 2 s; only
    /// the peers that are connected are asked, and they answer within a round trip).
    pub fn peer_wait(mut self, wait: Duration) -> Self {
        self.peer_wait = wait;
        self
    }

    /// What an output does when the link cannot take more (default `Drop`: the sender never
    /// waits more than Zenoh's `wait_before_drop`, and the receiver counts the gap; `Block`
    /// waits, and Zenoh closes a link that stays blocked for its `wait_before_close`).
    pub fn congestion(mut self, c: CongestionControl) -> Self {
        self.congestion = c;
        self
    }

    fn session_config(&self) -> Result<zenoh::Config, ZenohTransportError> {
        let mut c = self.config.clone().unwrap_or_default();
        let list = |eps: &[String]| -> Result<String, ZenohTransportError> {
            let mut items = Vec::new();
            for e in eps {
                let parsed: Result<zenoh::config::EndPoint, _> = e.parse();
                if let Err(err) = parsed {
                    return Err(ZenohTransportError::Endpoint {
                        endpoint: e.clone(),
                        message: err.to_string(),
                    });
                }
                if e.contains('"') || e.contains('\\') {
                    return Err(ZenohTransportError::Endpoint {
                        endpoint: e.clone(),
                        message: "quotes and backslashes are not allowed".into(),
                    });
                }
                items.push(format!("\"{e}\""));
            }
            Ok(format!("[{}]", items.join(",")))
        };
        let set = |c: &mut zenoh::Config, k: &str, v: &str| {
            c.insert_json5(k, v)
                .map_err(|e| ZenohTransportError::Session {
                    listen: self.listen.clone(),
                    connect: self.connect.clone(),
                    message: format!("configuration {k} = {v}: {e}"),
                })
        };
        set(&mut c, "mode", "\"peer\"")?;
        let listen = list(&self.listen)?;
        let connect = list(&self.connect)?;
        set(&mut c, "listen/endpoints", &listen)?;
        set(&mut c, "connect/endpoints", &connect)?;
        set(&mut c, "scouting/multicast/enabled", "false")?;
        // Gossip stays on (Zenoh's peer routing relies on it to tell duplicates apart) but never
        // connects to anything it learns of: a session talks to its configured peers only.
        set(&mut c, "scouting/gossip/autoconnect", "[]")?;
        // A large message goes out in fragments; give it up to a second of a congested link
        // before Zenoh drops it (50 ms by default), so that a slow (debug) build still moves a
        // million ints. Small messages keep Zenoh's 1 ms.
        set(
            &mut c,
            "transport/link/tx/queue/congestion_control/drop/max_wait_before_drop_fragments",
            "1000000",
        )?;
        Ok(c)
    }

    /// Opens the session, checks the table and starts the port service thread.
    pub fn create(self) -> Result<ZenohTransport, ZenohTransportError> {
        let app = self
            .application
            .clone()
            .filter(|a| !a.is_empty())
            .ok_or(ZenohTransportError::Application)?;
        let config = self.session_config()?;
        let table = ConnectionTable::new(self.connections.clone(), self.decls.clone())?;
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| ZenohTransportError::Session {
                listen: self.listen.clone(),
                connect: self.connect.clone(),
                message: e.to_string(),
            })?;
        let keys = Keys::new(&app);
        let created = Instant::now();
        let peers: Arc<Mutex<BTreeMap<String, PeerNode>>> = Arc::default();
        let mut node_token = None;
        let mut peer_watch = None;
        if let Some(me) = &self.node_name {
            let tok = session
                .liveliness()
                .declare_token(keys.node(me))
                .wait()
                .map_err(|e| ZenohTransportError::Session {
                    listen: self.listen.clone(),
                    connect: self.connect.clone(),
                    message: format!("node token: {e}"),
                })?;
            node_token = Some(tok);
            let book = peers.clone();
            let k = keys.clone();
            let me = me.clone();
            let sub = session
                .liveliness()
                .declare_subscriber(keys.nodes())
                .history(true)
                .callback(move |s| {
                    let Some(node) = k.parse_node(s.key_expr().as_str()) else {
                        return;
                    };
                    if node == me {
                        return;
                    }
                    let at = created.elapsed().as_secs_f64();
                    let mut g = book.lock().unwrap_or_else(|p| p.into_inner());
                    let e = g.entry(node.clone()).or_insert(PeerNode {
                        node,
                        alive: false,
                        joined: 0,
                        left: 0,
                        first_seen_s: at,
                        last_change_s: at,
                    });
                    match s.kind() {
                        SampleKind::Put if !e.alive => {
                            e.alive = true;
                            e.joined += 1;
                            e.last_change_s = at;
                        }
                        SampleKind::Delete if e.alive => {
                            e.alive = false;
                            e.left += 1;
                            e.last_change_s = at;
                        }
                        _ => {}
                    }
                })
                .wait()
                .map_err(|e| ZenohTransportError::Session {
                    listen: self.listen.clone(),
                    connect: self.connect.clone(),
                    message: format!("peer subscriber: {e}"),
                })?;
            peer_watch = Some(sub);
        }
        let dispatcher = dispatch::Dispatcher::new();
        let handle = dispatcher.spawn(self.service_thread.clone())?;
        Ok(ZenohTransport {
            shared: Arc::new(Shared {
                application: app,
                node_name: self.node_name,
                listen: self.listen,
                connect: self.connect,
                keys,
                table,
                session,
                dispatcher,
                query_timeout: self.query_timeout,
                peer_wait: self.peer_wait,
                congestion: self.congestion,
                stats: Arc::default(),
                peers,
                presence: Mutex::default(),
                _node_token: node_token,
                _peer_watch: peer_watch,
            }),
            thread: Mutex::new(Some(handle)),
        })
    }
}

type Presence = Arc<Mutex<std::collections::BTreeSet<Endpoint>>>;

struct Shared {
    application: String,
    node_name: Option<String>,
    listen: Vec<String>,
    connect: Vec<String>,
    keys: Keys,
    table: ConnectionTable,
    session: zenoh::Session,
    dispatcher: Arc<dispatch::Dispatcher>,
    query_timeout: Duration,
    peer_wait: Duration,
    congestion: CongestionControl,
    stats: Arc<ZenohStats>,
    peers: Arc<Mutex<BTreeMap<String, PeerNode>>>,
    /// Per opened port: the connected peer ports whose type token is alive (same type).
    presence: Mutex<BTreeMap<Endpoint, Presence>>,
    _node_token: Option<LivelinessToken>,
    _peer_watch: Option<Subscriber<()>>,
}

/// Data, event and service ports over Zenoh, for every component of this process.
///
/// Built from the application's connection table by [`ZenohTransport::builder`]. Creating it
/// opens the Zenoh session and starts the port service thread (`opros-zenoh`);
/// [`ZenohTransport::stop`] (or dropping the transport) stops the thread. The session stays
/// open while any port lives.
pub struct ZenohTransport {
    shared: Arc<Shared>,
    thread: Mutex<Option<JoinHandle<()>>>,
}

impl std::fmt::Debug for ZenohTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohTransport")
            .field("application", &self.shared.application)
            .field("zid", &self.zid())
            .finish()
    }
}

impl ZenohTransport {
    /// A builder: `ZenohTransport::builder().application("robot").connections(table)
    /// .listen(["tcp/10.77.0.1:17000"]).create()`.
    pub fn builder() -> ZenohTransportBuilder {
        ZenohTransportBuilder {
            application: None,
            node_name: None,
            connections: Vec::new(),
            decls: BTreeMap::new(),
            listen: Vec::new(),
            connect: Vec::new(),
            config: None,
            service_thread: ServiceThreadConfig::default(),
            query_timeout: Duration::from_secs(10),
            peer_wait: Duration::from_secs(2),
            congestion: CongestionControl::Drop,
        }
    }

    /// The application name that scopes the keys.
    pub fn application(&self) -> &str {
        &self.shared.application
    }

    /// This process' node name, if given.
    pub fn node_name(&self) -> Option<&str> {
        self.shared.node_name.as_deref()
    }

    /// The Zenoh id of the session.
    pub fn zid(&self) -> String {
        self.shared.session.zid().to_string()
    }

    /// The endpoints the session listens on, as configured.
    pub fn listen_endpoints(&self) -> &[String] {
        &self.shared.listen
    }

    /// The endpoints the session connects to, as configured.
    pub fn connect_endpoints(&self) -> &[String] {
        &self.shared.connect
    }

    /// Zenoh ids of the peers connected right now.
    pub fn connected_peers(&self) -> Vec<String> {
        self.shared
            .session
            .info()
            .peers_zid()
            .wait()
            .map(|z| z.to_string())
            .collect()
    }

    /// The other engines of the application this process has seen (needs a node name).
    pub fn peers(&self) -> Vec<PeerNode> {
        self.shared
            .peers
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .values()
            .cloned()
            .collect()
    }

    /// The checked connection table.
    pub fn table(&self) -> &ConnectionTable {
        &self.shared.table
    }

    /// What the transport observed.
    pub fn stats(&self) -> &ZenohStats {
        &self.shared.stats
    }

    /// What the port service thread did so far (and the scheduling it obtained).
    pub fn service_thread_stats(&self) -> &ZenohThreadStats {
        &self.shared.dispatcher.stats
    }

    /// Whether the port service thread runs.
    pub fn service_thread_running(&self) -> bool {
        self.shared.dispatcher.running()
    }

    /// Stops the port service thread and waits for it (no more `Wake` calls afterwards). Ports
    /// stay usable by polling; opening an input that must be woken fails from now on.
    pub fn stop(&self) {
        let handle = match self.thread.lock() {
            Ok(mut g) => g.take(),
            Err(p) => p.into_inner().take(),
        };
        if let Some(h) = handle {
            self.shared.dispatcher.stop();
            let _ = h.join();
        }
    }

    /// How many of the ports connected to `component.port` (opened here) are alive, with the
    /// same type, as far as this process sees (from their liveliness tokens). Once an input's
    /// token is seen by an output's process, its subscription has arrived there too (both
    /// travel on the same link, the subscription first): what is sent from then on reaches it.
    pub fn peers_of(&self, component: &str, port: &str) -> usize {
        self.shared
            .presence
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(&Endpoint::new(component, port))
            .map_or(0, |p| p.lock().unwrap_or_else(|e| e.into_inner()).len())
    }

    /// Waits until `component.port` sees `n` connected peer ports alive ([`Self::peers_of`]), or
    /// `timeout` passes; returns whether it does.
    pub fn wait_for_ports(&self, component: &str, port: &str, n: usize, timeout: Duration) -> bool {
        let until = Instant::now() + timeout;
        loop {
            if self.peers_of(component, port) >= n {
                return true;
            }
            if Instant::now() >= until {
                return false;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Waits until a port `component.port` of another process (or this one) is visible from
    /// here (its type token), or `timeout` passes; returns whether it is.
    pub fn wait_for_remote_port(&self, component: &str, port: &str, timeout: Duration) -> bool {
        let e = Endpoint::new(component, port);
        let until = Instant::now() + timeout;
        loop {
            let found = [Role::Output, Role::Input, Role::Provided, Role::Required]
                .into_iter()
                .any(|role| {
                    let Ok(replies) = self
                        .shared
                        .session
                        .liveliness()
                        .get(self.shared.keys.token_pattern(role, &e))
                        .timeout(Duration::from_millis(500))
                        .wait()
                    else {
                        return false;
                    };
                    let mut any = false;
                    while let Ok(r) = replies.recv() {
                        any |= r.result().is_ok();
                    }
                    any
                });
            if found {
                return true;
            }
            if Instant::now() >= until {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits until the session has at least `n` connected peers or `timeout` passes; returns
    /// whether it has.
    pub fn wait_for_peers(&self, n: usize, timeout: Duration) -> bool {
        let until = Instant::now() + timeout;
        loop {
            if self.connected_peers().len() >= n {
                return true;
            }
            if Instant::now() >= until {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for ZenohTransport {
    fn drop(&mut self) {
        self.stop();
    }
}

impl Shared {
    fn check_kind(&self, me: &Endpoint, kind: PortKind) -> Result<(), PortOpenError> {
        for c in self.table.connections() {
            if (c.from == *me || c.to == *me) && c.kind != kind {
                return Err(transport_err(
                    me,
                    format!(
                        "the port is declared as a {kind:?} port but connected as a {:?} port",
                        c.kind
                    ),
                ));
            }
        }
        Ok(())
    }

    fn thread_running(&self, me: &Endpoint) -> Result<(), PortOpenError> {
        if self.dispatcher.running() {
            Ok(())
        } else {
            Err(transport_err(
                me,
                "the port service thread is stopped: an input that must be woken cannot be opened",
            ))
        }
    }

    fn zerr(me: &Endpoint, what: &str, e: impl std::fmt::Display) -> PortOpenError {
        transport_err(me, format!("Zenoh refused {what}: {e}"))
    }

    /// Looks up the type tokens of `peer` (in `role`) that exist now; another type than `mine`
    /// is an error naming both ports.
    fn check_peer(
        &self,
        me: &Endpoint,
        mine: &TypeKey,
        role: Role,
        peer: &Endpoint,
        me_is_source: bool,
    ) -> Result<(), PortOpenError> {
        let replies = self
            .session
            .liveliness()
            .get(self.keys.token_pattern(role, peer))
            .timeout(self.peer_wait)
            .wait()
            .map_err(|e| Self::zerr(me, "a type look-up", e))?;
        while let Ok(reply) = replies.recv() {
            if let Ok(s) = reply.result()
                && let Some(theirs) = self.keys.parse_token(role, peer, s.key_expr().as_str())
                && theirs != *mine
            {
                return Err(wire::incompatible(me, mine, peer, &theirs, me_is_source));
            }
        }
        Ok(())
    }

    /// Checks every peer now, then watches for peers that appear later with another type.
    fn check_peers(
        &self,
        me: &Endpoint,
        mine: &TypeKey,
        role: Role,
        peers: &[Endpoint],
        me_is_source: bool,
    ) -> Result<Vec<Subscriber<()>>, PortOpenError> {
        for p in peers {
            self.check_peer(me, mine, role, p, me_is_source)?;
        }
        let present = Arc::new(Mutex::new(std::collections::BTreeSet::new()));
        self.presence
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(me.clone(), present.clone());
        let mut watch = Vec::with_capacity(peers.len());
        for p in peers {
            let keys = self.keys.clone();
            let stats = self.stats.clone();
            let present = present.clone();
            let (me2, mine2, p2) = (me.clone(), mine.clone(), p.clone());
            let sub = self
                .session
                .liveliness()
                .declare_subscriber(self.keys.token_pattern(role, p))
                .history(true)
                .callback(move |s| {
                    let Some(theirs) = keys.parse_token(role, &p2, s.key_expr().as_str()) else {
                        return;
                    };
                    let mut g = present.lock().unwrap_or_else(|p| p.into_inner());
                    if s.kind() == SampleKind::Delete {
                        g.remove(&p2);
                    } else if theirs == mine2 {
                        g.insert(p2.clone());
                    } else {
                        drop(g);
                        stats.incompatible_peers.fetch_add(1, Ordering::Relaxed);
                        let e = wire::incompatible(&me2, &mine2, &p2, &theirs, me_is_source);
                        tracing::error!("{e}; what it sends is refused and counted as malformed");
                    }
                })
                .wait()
                .map_err(|e| Self::zerr(me, "a type watch", e))?;
            watch.push(sub);
        }
        Ok(watch)
    }

    fn token(
        &self,
        me: &Endpoint,
        role: Role,
        t: &TypeKey,
    ) -> Result<LivelinessToken, PortOpenError> {
        self.session
            .liveliness()
            .declare_token(self.keys.token(role, me, t))
            .wait()
            .map_err(|e| Self::zerr(me, "the type token", e))
    }
}

fn max_len_of(decl: &PortDecl) -> usize {
    if decl.payload.slice {
        decl.max_len.max(1)
    } else {
        1
    }
}

impl PortProvider for ZenohTransport {
    fn open_publisher(
        &self,
        component: &str,
        decl: &PortDecl,
    ) -> Result<Box<dyn RawPublisher>, PortOpenError> {
        let sh = &self.shared;
        let me = Endpoint::new(component, &decl.name);
        if decl.direction != PortDirection::Output {
            return Err(transport_err(&me, "not an output"));
        }
        sh.check_kind(&me, decl.kind)?;
        let tk = TypeKey::of_payload(&decl.payload);
        let inputs: Vec<Endpoint> = sh.table.inputs_of(&me).to_vec();
        let watch = sh.check_peers(&me, &tk, Role::Input, &inputs, true)?;
        let token = sh.token(&me, Role::Output, &tk)?;
        let publisher = sh
            .session
            .declare_publisher(sh.keys.data(&me))
            .congestion_control(sh.congestion)
            .wait()
            .map_err(|e| Shared::zerr(&me, "the publisher", e))?;
        Ok(Box::new(publisher::ZenohPublisher::new(
            publisher,
            wire::type_hash(&tk),
            decl.payload.element_size,
            decl.payload.slice,
            max_len_of(decl),
            token,
            watch,
            sh.session.clone(),
        )))
    }

    fn open_subscriber(
        &self,
        component: &str,
        decl: &PortDecl,
        wake: Option<Wake>,
    ) -> Result<Box<dyn RawSubscriber>, PortOpenError> {
        let sh = &self.shared;
        let me = Endpoint::new(component, &decl.name);
        if decl.direction != PortDirection::Input {
            return Err(transport_err(&me, "not an input"));
        }
        sh.check_kind(&me, decl.kind)?;
        let policy = sh.table.input_policy(&me, Some(decl));
        check_policy(&me, policy).map_err(|e| transport_err(&me, e.to_string()))?;
        if wake.is_some() {
            sh.thread_running(&me)?;
        }
        let tk = TypeKey::of_payload(&decl.payload);
        let outputs: Vec<Endpoint> = sh.table.outputs_of(&me).to_vec();
        let watch = sh.check_peers(&me, &tk, Role::Output, &outputs, false)?;
        let max_bytes = decl.payload.bytes_for(max_len_of(decl));
        let inbox = subscriber::Inbox::new(outputs.len(), policy, wire::type_hash(&tk), max_bytes);
        let reg = wake.map(|w| sh.dispatcher.register(w));
        let mut subs = Vec::with_capacity(outputs.len());
        for (i, o) in outputs.iter().enumerate() {
            let cb =
                subscriber::callback(inbox.clone(), i, reg.as_ref().map(|r| r.entry().clone()));
            let s = sh
                .session
                .declare_subscriber(sh.keys.data(o))
                .callback(cb)
                .wait()
                .map_err(|e| Shared::zerr(&me, "the subscriber", e))?;
            subs.push(s);
        }
        let token = sh.token(&me, Role::Input, &tk)?;
        Ok(Box::new(subscriber::ZenohSubscriber::new(
            inbox,
            subs,
            reg,
            token,
            watch,
            sh.session.clone(),
        )))
    }

    fn open_server(
        &self,
        component: &str,
        decl: &ServiceDecl,
        wake: Wake,
    ) -> Result<Box<dyn RawServer>, PortOpenError> {
        let sh = &self.shared;
        let me = Endpoint::new(component, &decl.name);
        if decl.direction != PortDirection::Provided {
            return Err(transport_err(&me, "not a provided service port"));
        }
        sh.check_kind(&me, PortKind::Service)?;
        sh.thread_running(&me)?;
        let tk = TypeKey::of_service(decl);
        let callers: Vec<Endpoint> = sh.table.callers_of(&me).to_vec();
        let watch = sh.check_peers(&me, &tk, Role::Required, &callers, false)?;
        let backlog = server::Backlog::new();
        let reg = sh.dispatcher.register(wake);
        let entry = reg.entry().clone();
        let b = backlog.clone();
        let queryable = sh
            .session
            .declare_queryable(sh.keys.service(&me))
            .callback(move |q| {
                if b.push(q) {
                    entry.signal();
                }
            })
            .wait()
            .map_err(|e| Shared::zerr(&me, "the queryable", e))?;
        let token = sh.token(&me, Role::Provided, &tk)?;
        let max_request = decl
            .methods
            .iter()
            .map(|m| m.request.bytes_for(m.max_len.max(1)))
            .max()
            .unwrap_or(0);
        let max_response = decl
            .methods
            .iter()
            .map(|m| m.response.element_size)
            .max()
            .unwrap_or(0);
        Ok(Box::new(server::ZenohServer::new(
            backlog,
            queryable,
            decl.methods.len(),
            max_request,
            max_response,
            wire::type_hash(&tk),
            reg,
            token,
            watch,
            sh.session.clone(),
        )))
    }

    fn open_client(
        &self,
        component: &str,
        decl: &ServiceDecl,
    ) -> Result<Box<dyn RawClient>, PortOpenError> {
        let sh = &self.shared;
        let me = Endpoint::new(component, &decl.name);
        if decl.direction != PortDirection::Required {
            return Err(transport_err(&me, "not a required service port"));
        }
        sh.check_kind(&me, PortKind::Service)?;
        let Some(provided) = sh.table.provider_of(&me).cloned() else {
            return Err(transport_err(
                &me,
                "the required port is not connected to a provided port (it must be connected \
                 to exactly one)",
            ));
        };
        let caller = sh
            .table
            .callers_of(&provided)
            .iter()
            .position(|c| *c == me)
            .unwrap_or(0) as u16;
        let tk = TypeKey::of_service(decl);
        let watch = sh.check_peers(
            &me,
            &tk,
            Role::Provided,
            std::slice::from_ref(&provided),
            true,
        )?;
        let querier = sh
            .session
            .declare_querier(sh.keys.service(&provided))
            .target(QueryTarget::BestMatching)
            .consolidation(ConsolidationMode::None)
            .timeout(sh.query_timeout)
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(|e| Shared::zerr(&me, "the querier", e))?;
        let token = sh.token(&me, Role::Required, &tk)?;
        Ok(Box::new(client::ZenohClient::new(
            querier,
            decl.methods.clone(),
            caller,
            wire::type_hash(&tk),
            token,
            watch,
            sh.session.clone(),
        )))
    }
}
