//! [`ZenohPorts`]: the Zenoh implementation of `rt_executor::port::PortProvider`, its builder
//! and what it reports of its peers. Opening the ports is in `open.rs`.

use std::collections::BTreeMap;
use std::sync::atomic::AtomicU64;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rt_executor::port::PortDecls;
use zenoh::Wait;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

use super::dispatch::{self, ZenohThreadStats};
use super::security::{self, HostGrant, TlsFiles};
use super::wire::{Keys, Role};
use crate::common::thread::ServiceThreadConfig;
use crate::table::{Connection, ConnectionTable, Endpoint, TableError, TableInput};

/// Creating the Zenoh ports failed.
#[derive(Debug, thiserror::Error)]
pub enum ZenohPortsError {
    /// No application name (it scopes every key expression; every host must use the same).
    #[error("the Zenoh ports need the application name (it scopes every key expression)")]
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

/// What the Zenoh ports observed of their peers.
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
    /// Seconds after these ports were created when it first appeared.
    pub first_seen_s: f64,
    /// Seconds after these ports were created of its last change.
    pub last_change_s: f64,
}

/// Builds a [`ZenohPorts`].
#[derive(Debug, Clone)]
pub struct ZenohPortsBuilder {
    application: Option<String>,
    node_name: Option<String>,
    table: TableInput,
    listen: Vec<String>,
    connect: Vec<String>,
    config: Option<zenoh::Config>,
    service_thread: ServiceThreadConfig,
    query_timeout: Duration,
    peer_wait: Duration,
    congestion: CongestionControl,
    tls: Option<TlsFiles>,
    access: Option<(String, Vec<HostGrant>)>,
    connect_timeout: Option<Duration>,
}

impl ZenohPortsBuilder {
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
        self.table.connections(connections);
        self
    }

    /// The declared ports of a component (inputs of other processes use them for their policy).
    pub fn declarations(mut self, component: &str, decls: PortDecls) -> Self {
        self.table.declarations(component, decls);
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

    /// A Zenoh configuration to start from (the ports then set peer mode, the endpoints and
    /// turn scouting off).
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

    /// TLS with mutual authentication on every link (see [`super::security`]): every endpoint
    /// must then be `tls/…`; plain TCP is refused. Default: none (plain TCP).
    pub fn tls(mut self, files: TlsFiles) -> Self {
        self.tls = Some(files);
        self
    }

    /// Access control (see [`super::security`]): this host is `me` (the CN of its
    /// certificate) among `hosts`; each other host may do only what its nodes' connections
    /// need, and nothing else gets in or out. Needs [`tls`](Self::tls) (the identities are
    /// certificate names). Default: none.
    pub fn access(mut self, me: &str, hosts: Vec<HostGrant>) -> Self {
        self.access = Some((me.to_string(), hosts));
        self
    }

    /// Fail `create` when no connect endpoint answers within `timeout` (default: keep
    /// retrying in the background, the mesh's way). For tools and tests that must see a
    /// refused link.
    pub fn connect_timeout(mut self, timeout: Duration) -> Self {
        self.connect_timeout = Some(timeout);
        self
    }

    /// A session error naming this builder's endpoints.
    fn session_err(&self, message: String) -> ZenohPortsError {
        ZenohPortsError::Session {
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            message,
        }
    }

    fn session_config(&self, table: &ConnectionTable) -> Result<zenoh::Config, ZenohPortsError> {
        let mut c = self.config.clone().unwrap_or_default();
        let list = |eps: &[String]| -> Result<String, ZenohPortsError> {
            let mut items = Vec::new();
            for e in eps {
                if self.tls.is_some() && !e.starts_with("tls/") {
                    return Err(ZenohPortsError::Endpoint {
                        endpoint: e.clone(),
                        message: "TLS is configured: every endpoint must be tls/…".into(),
                    });
                }
                let parsed: Result<zenoh::config::EndPoint, _> = e.parse();
                if let Err(err) = parsed {
                    return Err(ZenohPortsError::Endpoint {
                        endpoint: e.clone(),
                        message: err.to_string(),
                    });
                }
                if e.contains('"') || e.contains('\\') {
                    return Err(ZenohPortsError::Endpoint {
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
                .map_err(|e| self.session_err(format!("configuration {k} = {v}: {e}")))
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
        if let Some(files) = &self.tls {
            set(&mut c, "transport/link/tls", &security::tls_json(files))?;
            set(&mut c, "transport/link/protocols", "[\"tls\"]")?;
        }
        if let Some((me, hosts)) = &self.access {
            if self.tls.is_none() {
                return Err(self.session_err(
                    "access control needs TLS (its identities are certificate names)".into(),
                ));
            }
            let acl = security::acl_json(&Keys::new(self.app_name()), table, me, hosts);
            set(&mut c, "access_control", &acl)?;
        }
        if let Some(t) = self.connect_timeout {
            set(&mut c, "connect/timeout_ms", &t.as_millis().to_string())?;
            set(&mut c, "connect/exit_on_failure", "true")?;
        }
        Ok(c)
    }

    fn app_name(&self) -> &str {
        self.application.as_deref().unwrap_or("")
    }

    /// Opens the session, checks the table and starts the port service thread.
    pub fn create(self) -> Result<ZenohPorts, ZenohPortsError> {
        let app = self
            .application
            .clone()
            .filter(|a| !a.is_empty())
            .ok_or(ZenohPortsError::Application)?;
        let table = self.table.clone().check()?;
        let config = self.session_config(&table)?;
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| self.session_err(e.to_string()))?;
        let keys = Keys::new(&app);
        let peers: Arc<Mutex<BTreeMap<String, PeerNode>>> = Arc::default();
        let (node_token, peer_watch) = match &self.node_name {
            Some(me) => {
                let (t, w) = self.announce(&session, &keys, me, peers.clone())?;
                (Some(t), Some(w))
            }
            None => (None, None),
        };
        let dispatcher = dispatch::Dispatcher::new();
        let handle = dispatcher.spawn(self.service_thread.clone())?;
        Ok(ZenohPorts {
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

    /// Declares this engine's liveliness token `me` and watches the other engines' tokens,
    /// keeping `book` (what [`ZenohPorts::peers`] reports).
    fn announce(
        &self,
        session: &zenoh::Session,
        keys: &Keys,
        me: &str,
        book: Arc<Mutex<BTreeMap<String, PeerNode>>>,
    ) -> Result<(LivelinessToken, Subscriber<()>), ZenohPortsError> {
        let created = Instant::now();
        let token = session
            .liveliness()
            .declare_token(keys.node(me))
            .wait()
            .map_err(|e| self.session_err(format!("node token: {e}")))?;
        let k = keys.clone();
        let me = me.to_string();
        let watch = session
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
            .map_err(|e| self.session_err(format!("peer subscriber: {e}")))?;
        Ok((token, watch))
    }
}

pub(crate) type Presence = Arc<Mutex<std::collections::BTreeSet<Endpoint>>>;

pub(crate) struct Shared {
    application: String,
    node_name: Option<String>,
    listen: Vec<String>,
    connect: Vec<String>,
    pub(crate) keys: Keys,
    pub(crate) table: ConnectionTable,
    pub(crate) session: zenoh::Session,
    pub(crate) dispatcher: Arc<dispatch::Dispatcher>,
    pub(crate) query_timeout: Duration,
    pub(crate) peer_wait: Duration,
    pub(crate) congestion: CongestionControl,
    pub(crate) stats: Arc<ZenohStats>,
    peers: Arc<Mutex<BTreeMap<String, PeerNode>>>,
    /// Per opened port: the connected peer ports whose type token is alive (same type).
    pub(crate) presence: Mutex<BTreeMap<Endpoint, Presence>>,
    _node_token: Option<LivelinessToken>,
    _peer_watch: Option<Subscriber<()>>,
}

/// Data, event and service ports over Zenoh, for every component of this process.
///
/// Built from the application's connection table by [`ZenohPorts::builder`]. Creating it
/// opens the Zenoh session and starts the port service thread (`opros-zenoh`);
/// [`ZenohPorts::stop`] (or dropping the ports) stops the thread. The session stays
/// open while any port lives.
pub struct ZenohPorts {
    pub(crate) shared: Arc<Shared>,
    thread: Mutex<Option<JoinHandle<()>>>,
}

impl std::fmt::Debug for ZenohPorts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohPorts")
            .field("application", &self.shared.application)
            .field("zid", &self.zid())
            .finish()
    }
}

impl ZenohPorts {
    /// A builder: `ZenohPorts::builder().application("robot").connections(table)
    /// .listen(["tcp/10.77.0.1:17000"]).create()`.
    pub fn builder() -> ZenohPortsBuilder {
        ZenohPortsBuilder {
            application: None,
            node_name: None,
            table: TableInput::default(),
            listen: Vec::new(),
            connect: Vec::new(),
            config: None,
            service_thread: ServiceThreadConfig::default(),
            query_timeout: Duration::from_secs(10),
            peer_wait: Duration::from_secs(2),
            congestion: CongestionControl::Drop,
            tls: None,
            access: None,
            connect_timeout: None,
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

    /// What these ports observed of their peers.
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
        wait_until(timeout, Duration::from_millis(5), || {
            self.peers_of(component, port) >= n
        })
    }

    /// Waits until a port `component.port` of another process (or this one) is visible from
    /// here (its type token), or `timeout` passes; returns whether it is.
    pub fn wait_for_remote_port(&self, component: &str, port: &str, timeout: Duration) -> bool {
        let e = Endpoint::new(component, port);
        let visible = |role: Role| {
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
        };
        wait_until(timeout, Duration::from_millis(10), || {
            [Role::Output, Role::Input, Role::Provided, Role::Required]
                .into_iter()
                .any(visible)
        })
    }

    /// Waits until the session has at least `n` connected peers or `timeout` passes; returns
    /// whether it has.
    pub fn wait_for_peers(&self, n: usize, timeout: Duration) -> bool {
        wait_until(timeout, Duration::from_millis(10), || {
            self.connected_peers().len() >= n
        })
    }
}

impl Drop for ZenohPorts {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Calls `done` every `every` until it holds or `timeout` passes; returns whether it held
/// (cold path: waiting for peers).
fn wait_until(timeout: Duration, every: Duration, mut done: impl FnMut() -> bool) -> bool {
    let until = Instant::now() + timeout;
    loop {
        if done() {
            return true;
        }
        if Instant::now() >= until {
            return false;
        }
        std::thread::sleep(every);
    }
}
