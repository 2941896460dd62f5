//! [`ShmTransport`]: the iceoryx2 implementation of `rt_executor::port::PortProvider`.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::prelude::PortFactory;
use iceoryx2::prelude::{
    AllocationStrategy, BackpressureStrategy, FileName, Path, SemanticString, SignalHandlingMode,
};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use iceoryx2::service::port_factory::request_response::PortFactory as RrFactory;
use rt_executor::port::{
    PortDecl, PortDecls, PortDirection, PortKind, PortOpenError, PortProvider, RawClient,
    RawPublisher, RawServer, RawSubscriber, ServiceDecl, Wake,
};

use crate::iox::client::{CallWait, IoxClient, MAX_PENDING};
use crate::iox::publisher::{IoxPublisher, MAX_LOANS};
use crate::iox::server::IoxServer;
use crate::iox::subscriber::{IoxSubscriber, Source};
use crate::iox::thread::{
    self, Command, SendListener, ServiceThreadConfig, ServiceThreadStats, ThreadLink,
};
use crate::iox::{
    self, EVENT_ARRIVED, EventSizing, LINE, Line64, OpenOutcome, RequestHeader, ResponseHeader,
    SampleHeader, Svc, TypeKey, lines_for, transport_err,
};
use crate::table::{
    Connection, ConnectionTable, Endpoint, OutputSizing, TableError, borrowed_for, check_policy,
    queue_len,
};

/// Creating the transport failed.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The namespace cannot name shared-memory files.
    #[error("namespace '{0}' is invalid: use 1 to 48 characters of [A-Za-z0-9_-]")]
    Namespace(String),
    /// The connection table is inconsistent.
    #[error("connection table: {0}")]
    Table(#[from] TableError),
    /// iceoryx2 refused to create the node (or its directories).
    #[error("cannot set up iceoryx2 for namespace '{namespace}': {message}")]
    Setup {
        /// The namespace.
        namespace: String,
        /// What failed.
        message: String,
    },
    /// The port service thread could not be spawned.
    #[error("cannot spawn the port service thread: {0}")]
    Spawn(#[from] std::io::Error),
}

/// Builds a [`ShmTransport`].
#[derive(Debug, Clone)]
pub struct ShmTransportBuilder {
    namespace: Option<String>,
    connections: Vec<Connection>,
    decls: BTreeMap<String, PortDecls>,
    service_thread: ServiceThreadConfig,
    call_wait: CallWait,
    max_segment_bytes: usize,
    node_name: Option<String>,
}

impl ShmTransportBuilder {
    /// The application run's namespace. Every process of the run must use the same one; two runs
    /// (or two tests) with different namespaces never see each other's ports. Required.
    pub fn namespace(mut self, namespace: &str) -> Self {
        self.namespace = Some(namespace.to_string());
        self
    }

    /// The application's connections (the same table in every process).
    pub fn connections(mut self, connections: impl IntoIterator<Item = Connection>) -> Self {
        self.connections.extend(connections);
        self
    }

    /// The declared ports of a component (ideally of every component of the application: they
    /// size the services of inputs that live in other processes).
    pub fn declarations(mut self, component: &str, decls: PortDecls) -> Self {
        self.decls.insert(component.to_string(), decls);
        self
    }

    /// Scheduling of the port service thread (default: `SCHED_OTHER`, unpinned).
    pub fn service_thread(mut self, config: ServiceThreadConfig) -> Self {
        self.service_thread = config;
        self
    }

    /// How blocking service calls wait (default: spin 20 µs, then sleep on the response event).
    pub fn call_wait(mut self, wait: CallWait) -> Self {
        self.call_wait = wait;
        self
    }

    /// Largest shared-memory segment one output may create (default 1 GiB). An output whose
    /// queues and slice length need more fails to open with an error saying how much it needs.
    pub fn max_segment_bytes(mut self, bytes: usize) -> Self {
        self.max_segment_bytes = bytes;
        self
    }

    /// The iceoryx2 node name of this process (default `opros-<pid>`).
    pub fn node_name(mut self, name: &str) -> Self {
        self.node_name = Some(name.to_string());
        self
    }

    /// Creates the node, checks the table and starts the port service thread.
    pub fn create(self) -> Result<ShmTransport, TransportError> {
        let namespace = self.namespace.unwrap_or_default();
        let config = namespace_config(&namespace)?;
        let table = ConnectionTable::new(self.connections, self.decls)?;
        let setup = |m: String| TransportError::Setup {
            namespace: namespace.clone(),
            message: m,
        };
        let node_name = self
            .node_name
            .unwrap_or_else(|| format!("opros-{}", std::process::id()));
        let node = NodeBuilder::new()
            .config(&config)
            .name(
                &node_name
                    .as_str()
                    .try_into()
                    .map_err(|e| setup(format!("node name: {e:?}")))?,
            )
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| setup(format!("node: {e:?}")))?;
        let ctl_name = format!("opros/ctl/{}", node.id().value());
        let me = Endpoint::new(&node_name, "ctl");
        let ctl_sizing = EventSizing {
            notifiers: 2,
            listeners: 1,
            nodes: 2,
        };
        let ctl_factory =
            iox::open_event(&node, &me, &ctl_name, ctl_sizing).map_err(|e| setup(e.to_string()))?;
        let ctl_notifier = ctl_factory
            .notifier_builder()
            .default_event_id(iox::EVENT_COMMAND)
            .create()
            .map_err(|e| setup(format!("control notifier: {e:?}")))?;
        let ctl_listener = ctl_factory
            .listener_builder()
            .create()
            .map_err(|e| setup(format!("control listener: {e:?}")))?;
        let (tx, rx) = std::sync::mpsc::channel();
        let link = Arc::new(ThreadLink::new(tx, ctl_notifier));
        let node = Arc::new(Mutex::new(node));
        let stats = link.stats.clone();
        // Set before the thread runs, cleared when it ends: ports opened right after `create`
        // register with the thread's queue and are attached when it starts.
        stats.running.store(true, Ordering::Release);
        let tnode = node.clone();
        let tconfig = self.service_thread.clone();
        let ctl_listener = SendListener(ctl_listener);
        let handle = std::thread::Builder::new()
            .name("opros-ports".into())
            .spawn(move || thread::run(tnode, ctl_listener, rx, tconfig, stats))?;
        Ok(ShmTransport {
            shared: Arc::new(Shared {
                namespace,
                config,
                table,
                node,
                link,
                call_wait: self.call_wait,
                max_segment_bytes: self.max_segment_bytes,
                _ctl: SendEventFactory(ctl_factory),
            }),
            thread: Mutex::new(Some(handle)),
        })
    }
}

fn namespace_config(namespace: &str) -> Result<Config, TransportError> {
    let ok = !namespace.is_empty()
        && namespace.len() <= 48
        && namespace
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if !ok {
        return Err(TransportError::Namespace(namespace.to_string()));
    }
    let setup = |m: String| TransportError::Setup {
        namespace: namespace.to_string(),
        message: m,
    };
    let mut config = Config::default();
    config.global.prefix = FileName::new(shm_prefix(namespace).as_bytes())
        .map_err(|e| setup(format!("prefix: {e:?}")))?;
    let root = root_dir(namespace);
    std::fs::create_dir_all(&root).map_err(|e| setup(format!("{}: {e}", root.display())))?;
    let root_s = format!("{}/", root.display());
    config
        .global
        .set_root_path(&Path::new(root_s.as_bytes()).map_err(|e| setup(format!("root: {e:?}")))?);
    Ok(config)
}

/// The prefix of every `/dev/shm` file of a namespace.
pub fn shm_prefix(namespace: &str) -> String {
    format!("opros_{namespace}_")
}

/// The directory of a namespace's iceoryx2 service and node files.
pub fn root_dir(namespace: &str) -> PathBuf {
    PathBuf::from(format!("/tmp/iceoryx2/opros-{namespace}"))
}

/// Removes every file of `namespace` (its `/dev/shm` segments and its directory). Only when no
/// process of the run is alive any more (the supervisor after a run, a test at its end).
pub fn remove_namespace(namespace: &str) -> std::io::Result<usize> {
    let prefix = shm_prefix(namespace);
    let mut n = 0;
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for e in dir.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                std::fs::remove_file(e.path())?;
                n += 1;
            }
        }
    }
    let root = root_dir(namespace);
    if root.exists() {
        std::fs::remove_dir_all(root)?;
    }
    Ok(n)
}

/// Bytes of `/dev/shm` used by a namespace right now: (apparent size, allocated).
pub fn shm_usage(namespace: &str) -> (u64, u64) {
    use std::os::unix::fs::MetadataExt;
    let prefix = shm_prefix(namespace);
    let mut a = (0, 0);
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for e in dir.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix)
                && let Ok(m) = e.metadata()
            {
                a.0 += m.len();
                a.1 += m.blocks() * 512;
            }
        }
    }
    a
}

struct SendEventFactory(#[allow(dead_code)] EventFactory<Svc>);

// SAFETY: iceoryx2 declares its event port factories `Send` (their state is thread-safe); the
// wrapper only keeps the control service open.
unsafe impl Send for SendEventFactory {}
// SAFETY: as above; nothing is ever called through this reference.
unsafe impl Sync for SendEventFactory {}

struct Shared {
    namespace: String,
    #[allow(dead_code)]
    config: Config,
    table: ConnectionTable,
    node: Arc<Mutex<Node<Svc>>>,
    link: Arc<ThreadLink>,
    call_wait: CallWait,
    max_segment_bytes: usize,
    _ctl: SendEventFactory,
}

/// Data, event and service ports over iceoryx2 shared memory, for every component of this process.
///
/// Built from the application's connection table by [`ShmTransport::builder`]; hand it to the
/// container with `Container::set_port_provider(Arc::new(transport))`. Creating it starts the
/// port service thread; [`ShmTransport::stop`] (or dropping the transport) stops it.
pub struct ShmTransport {
    shared: Arc<Shared>,
    thread: Mutex<Option<JoinHandle<()>>>,
}

impl std::fmt::Debug for ShmTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShmTransport")
            .field("namespace", &self.shared.namespace)
            .finish()
    }
}

impl ShmTransport {
    /// A builder: `ShmTransport::builder().namespace("run-42").connections(table).create()`.
    pub fn builder() -> ShmTransportBuilder {
        ShmTransportBuilder {
            namespace: None,
            connections: Vec::new(),
            decls: BTreeMap::new(),
            service_thread: ServiceThreadConfig::default(),
            call_wait: CallWait::default(),
            max_segment_bytes: 1 << 30,
            node_name: None,
        }
    }

    /// The namespace of the run.
    pub fn namespace(&self) -> &str {
        &self.shared.namespace
    }

    /// The checked connection table.
    pub fn table(&self) -> &ConnectionTable {
        &self.shared.table
    }

    /// What the port service thread did so far (and the scheduling it obtained).
    pub fn service_thread_stats(&self) -> &ServiceThreadStats {
        &self.shared.link.stats
    }

    /// Whether the port service thread runs.
    pub fn service_thread_running(&self) -> bool {
        self.shared.link.stats.running.load(Ordering::Acquire)
    }

    /// Stops the port service thread and waits for it (no more `Wake` calls afterwards). Ports
    /// stay usable by polling; opening an input that must be woken fails from now on.
    pub fn stop(&self) {
        let handle = match self.thread.lock() {
            Ok(mut g) => g.take(),
            Err(p) => p.into_inner().take(),
        };
        if let Some(h) = handle {
            self.shared.link.send(Command::Stop);
            let _ = h.join();
        }
    }

    /// Removes the resources of dead peers now (the port service thread also does it
    /// periodically). Returns how many dead nodes were cleaned up.
    pub fn cleanup_dead_peers(&self) -> usize {
        self.shared
            .with_node(|n| n.try_cleanup_dead_nodes().cleanups as usize)
    }

    /// The estimated bytes of the data segment the output `component.port` creates.
    pub fn output_segment_bytes(&self, component: &str, decl: &PortDecl) -> usize {
        let me = Endpoint::new(component, &decl.name);
        let s = self.shared.table.output_sizing(&me, None);
        segment_bytes(&s, payload_lines(decl))
    }
}

impl Drop for ShmTransport {
    fn drop(&mut self) {
        self.stop();
    }
}

impl Shared {
    fn with_node<R>(&self, f: impl FnOnce(&Node<Svc>) -> R) -> R {
        match self.node.lock() {
            Ok(n) => f(&n),
            Err(p) => f(&p.into_inner()),
        }
    }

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
        if self.link.stats.running.load(Ordering::Acquire) {
            Ok(())
        } else {
            Err(transport_err(
                me,
                "the port service thread is stopped: an input that must be woken cannot be opened",
            ))
        }
    }
}

fn payload_lines(decl: &PortDecl) -> usize {
    let len = if decl.payload.slice {
        decl.max_len.max(1)
    } else {
        1
    };
    lines_for(decl.payload.bytes_for(len))
}

/// Bytes of one publisher's data segment: every sample it may need at once, each of the
/// payload lines plus iceoryx2's and our headers.
fn segment_bytes(s: &OutputSizing, lines: usize) -> usize {
    let samples = s.max_subscribers * (s.max_buffer + s.max_borrowed) + MAX_LOANS;
    samples * (lines * LINE + 128)
}

type PubSub = PubSubFactory<Svc, [Line64], SampleHeader>;
type Rr = RrFactory<Svc, [Line64], RequestHeader, [Line64], ResponseHeader>;

fn dne<E: std::fmt::Debug>(e: E) -> (bool, E) {
    let t = format!("{e:?}");
    (t.contains("DoesNotExist"), e)
}

fn exists<E: std::fmt::Debug>(e: E) -> (bool, E) {
    let t = format!("{e:?}");
    (t.contains("AlreadyExists"), e)
}

fn open_pubsub(
    node: &Node<Svc>,
    output: &Endpoint,
    me: &Endpoint,
    me_is_source: bool,
    key: &TypeKey,
    s: OutputSizing,
) -> Result<PubSub, PortOpenError> {
    let name = iox::output_service(output);
    let sn = iox::service_name(&name, me)?;
    let verifier = iox::verifier(me, key)?;
    let specifier = iox::specifier(me, key)?;
    let builder = || {
        node.service_builder(&sn)
            .publish_subscribe::<[Line64]>()
            .user_header::<SampleHeader>()
            .max_publishers(1)
            .max_subscribers(s.max_subscribers)
            .max_nodes(s.max_nodes)
            .subscriber_max_buffer_size(s.max_buffer)
            .subscriber_max_borrowed_samples(s.max_borrowed)
            .history_size(0)
            .enable_safe_overflow(true)
    };
    let outcome = iox::open_or_create_typed(
        node,
        me,
        &format!("the data service of {output}"),
        || {
            node.service_builder(&sn)
                .publish_subscribe::<[Line64]>()
                .user_header::<SampleHeader>()
                .open_with_attributes(&verifier)
                .map_err(dne)
        },
        || builder().create_with_attributes(&specifier).map_err(exists),
        || {
            let f = node
                .service_builder(&sn)
                .publish_subscribe::<[Line64]>()
                .user_header::<SampleHeader>()
                .open()
                .ok()?;
            Some(iox::incompatible(me, key, me_is_source, f.attributes()))
        },
    )?;
    match outcome {
        OpenOutcome::Ok(f) => Ok(f),
        OpenOutcome::Incompatible(e) => Err(e),
    }
}

fn service_sizing(table: &ConnectionTable, provided: &Endpoint) -> (usize, usize) {
    let callers = table.callers_of(provided);
    let nodes = ConnectionTable::components(std::iter::once(provided).chain(callers.iter())) + 1;
    (callers.len().max(1), nodes)
}

fn request_lines(decl: &ServiceDecl) -> usize {
    decl.methods
        .iter()
        .map(|m| lines_for(m.request.bytes_for(m.max_len.max(1))))
        .max()
        .unwrap_or(1)
}

fn response_bytes(decl: &ServiceDecl) -> usize {
    decl.methods
        .iter()
        .map(|m| m.response.element_size)
        .max()
        .unwrap_or(0)
}

fn open_rr(
    node: &Node<Svc>,
    provided: &Endpoint,
    me: &Endpoint,
    me_is_source: bool,
    key: &TypeKey,
    table: &ConnectionTable,
) -> Result<Rr, PortOpenError> {
    let name = iox::server_service(provided);
    let sn = iox::service_name(&name, me)?;
    let verifier = iox::verifier(me, key)?;
    let specifier = iox::specifier(me, key)?;
    let (clients, nodes) = service_sizing(table, provided);
    let builder = || {
        node.service_builder(&sn)
            .request_response::<[Line64], [Line64]>()
            .request_user_header::<RequestHeader>()
            .response_user_header::<ResponseHeader>()
            .max_servers(1)
            .max_clients(clients)
            .max_nodes(nodes)
            .max_active_requests_per_client(MAX_PENDING)
            .max_loaned_requests(1)
            .max_response_buffer_size(1)
            .max_borrowed_responses_per_pending_response(1)
            .enable_safe_overflow_for_requests(false)
            .enable_safe_overflow_for_responses(true)
            .enable_fire_and_forget_requests(true)
    };
    let outcome = iox::open_or_create_typed(
        node,
        me,
        &format!("the service of {provided}"),
        || {
            node.service_builder(&sn)
                .request_response::<[Line64], [Line64]>()
                .request_user_header::<RequestHeader>()
                .response_user_header::<ResponseHeader>()
                .open_with_attributes(&verifier)
                .map_err(dne)
        },
        || builder().create_with_attributes(&specifier).map_err(exists),
        || {
            let f = node
                .service_builder(&sn)
                .request_response::<[Line64], [Line64]>()
                .request_user_header::<RequestHeader>()
                .response_user_header::<ResponseHeader>()
                .open()
                .ok()?;
            Some(iox::incompatible(me, key, me_is_source, f.attributes()))
        },
    )?;
    match outcome {
        OpenOutcome::Ok(f) => Ok(f),
        OpenOutcome::Incompatible(e) => Err(e),
    }
}

/// Retries a port creation once after removing dead peers (a restarted process may find its
/// dead predecessor's port still registered).
fn with_cleanup<T, E: std::fmt::Debug>(
    node: &Node<Svc>,
    me: &Endpoint,
    what: &str,
    mut f: impl FnMut() -> Result<T, E>,
) -> Result<T, PortOpenError> {
    match f() {
        Ok(v) => Ok(v),
        Err(e) => {
            let text = format!("{e:?}");
            if text.contains("ExceedsMax") {
                node.try_cleanup_dead_nodes();
                f().map_err(|e| transport_err(me, format!("cannot create {what}: {e:?}")))
            } else {
                Err(transport_err(me, format!("cannot create {what}: {e:?}")))
            }
        }
    }
}

impl PortProvider for ShmTransport {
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
        let sizing = sh.table.output_sizing(&me, None);
        let lines = payload_lines(decl);
        let need = segment_bytes(&sizing, lines);
        if need > sh.max_segment_bytes {
            return Err(transport_err(
                &me,
                format!(
                    "its data segment would need {need} bytes ({} subscribers, queues of {}, {} \
                     bytes a sample), more than the maximum {}",
                    sizing.max_subscribers,
                    sizing.max_buffer,
                    lines * LINE,
                    sh.max_segment_bytes
                ),
            ));
        }
        let key = TypeKey::of_payload(&decl.payload);
        let max_len = if decl.payload.slice {
            decl.max_len.max(1)
        } else {
            1
        };
        sh.with_node(|node| {
            let data = open_pubsub(node, &me, &me, true, &key, sizing)?;
            let publisher = with_cleanup(node, &me, "the publisher", || {
                data.publisher_builder()
                    .initial_max_slice_len(lines)
                    .max_loaned_samples(MAX_LOANS)
                    .allocation_strategy(AllocationStrategy::Static)
                    .backpressure_strategy(BackpressureStrategy::DiscardData)
                    .create()
            })?;
            let event = iox::open_event(
                node,
                &me,
                &iox::output_service(&me),
                EventSizing {
                    notifiers: 2,
                    listeners: sizing.max_subscribers + 1,
                    nodes: sizing.max_nodes,
                },
            )?;
            let notifier = with_cleanup(node, &me, "the notifier", || {
                event
                    .notifier_builder()
                    .default_event_id(EVENT_ARRIVED)
                    .create()
            })?;
            Ok(Box::new(IoxPublisher::new(
                publisher,
                notifier,
                data,
                event,
                decl.payload.element_size,
                decl.payload.slice,
                max_len,
            )) as Box<dyn RawPublisher>)
        })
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
        let key = TypeKey::of_payload(&decl.payload);
        let outputs: Vec<Endpoint> = sh.table.outputs_of(&me).to_vec();
        let mut sources = Vec::with_capacity(outputs.len());
        let mut wakes = Vec::new();
        for o in &outputs {
            let sizing = sh.table.output_sizing(o, Some(decl));
            let (factory, subscriber, listener) = sh.with_node(|node| {
                let data = open_pubsub(node, o, &me, false, &key, sizing)?;
                let need = borrowed_for(policy);
                let has = data.static_config().subscriber_max_borrowed_samples();
                let max_buffer = data.static_config().subscriber_max_buffer_size();
                if has < need || max_buffer < queue_len(policy) {
                    return Err(transport_err(
                        &me,
                        format!(
                            "the service of {o} was sized for queues of {max_buffer} and {has} \
                             held samples, this input ({policy:?}) needs {} and {need}: give \
                             the transport the declarations of every component, or set the \
                             connection's queue",
                            queue_len(policy)
                        ),
                    ));
                }
                let sub = with_cleanup(node, &me, "the subscriber", || {
                    data.subscriber_builder()
                        .buffer_size(queue_len(policy))
                        .create()
                })?;
                let listener = match &wake {
                    None => None,
                    Some(_) => {
                        let ev = iox::open_event(
                            node,
                            &me,
                            &iox::output_service(o),
                            EventSizing {
                                notifiers: 2,
                                listeners: sizing.max_subscribers + 1,
                                nodes: sizing.max_nodes,
                            },
                        )?;
                        let l = with_cleanup(node, &me, "the listener", || {
                            ev.listener_builder().create()
                        })?;
                        Some((ev, l))
                    }
                };
                Ok::<_, PortOpenError>((data, sub, listener))
            })?;
            if let (Some(w), Some((ev, l))) = (&wake, listener) {
                let reg = sh
                    .link
                    .register(l, w.clone())
                    .ok_or_else(|| transport_err(&me, "the port service thread is stopped"))?;
                wakes.push((reg, ev));
            }
            sources.push(Source::new(subscriber, factory));
        }
        Ok(Box::new(IoxSubscriber::new(sources, policy, wakes)))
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
        let key = TypeKey::of_service(decl);
        let callers: Vec<Endpoint> = sh.table.callers_of(&me).to_vec();
        let (_, nodes) = service_sizing(&sh.table, &me);
        let max_response = response_bytes(decl);
        let (rr, server, ev, listener, caller_events) = sh.with_node(|node| {
            let rr = open_rr(node, &me, &me, false, &key, &sh.table)?;
            let server = with_cleanup(node, &me, "the server", || {
                rr.server_builder()
                    .initial_max_slice_len(lines_for(max_response))
                    .max_loaned_responses_per_request(1)
                    .allocation_strategy(AllocationStrategy::Static)
                    .backpressure_strategy(BackpressureStrategy::DiscardData)
                    .create()
            })?;
            let ev = iox::open_event(
                node,
                &me,
                &iox::server_service(&me),
                EventSizing {
                    notifiers: callers.len() + 1,
                    listeners: 2,
                    nodes,
                },
            )?;
            let listener =
                with_cleanup(node, &me, "the listener", || ev.listener_builder().create())?;
            let mut caller_events = Vec::with_capacity(callers.len());
            for c in &callers {
                let cev = iox::open_event(
                    node,
                    &me,
                    &iox::caller_event(c),
                    EventSizing {
                        notifiers: 2,
                        listeners: 2,
                        nodes,
                    },
                )?;
                let n = with_cleanup(node, &me, "a caller's notifier", || {
                    cev.notifier_builder()
                        .default_event_id(EVENT_ARRIVED)
                        .create()
                })?;
                caller_events.push((cev, n));
            }
            Ok::<_, PortOpenError>((rr, server, ev, listener, caller_events))
        })?;
        let reg = sh
            .link
            .register(listener, wake)
            .ok_or_else(|| transport_err(&me, "the port service thread is stopped"))?;
        let mut events = vec![ev];
        let mut notifiers = Vec::with_capacity(caller_events.len());
        for (f, n) in caller_events {
            events.push(f);
            notifiers.push(Some(n));
        }
        Ok(Box::new(IoxServer::new(
            server,
            notifiers,
            max_response,
            rr,
            events,
            Some(reg),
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
        let key = TypeKey::of_service(decl);
        let (_, nodes) = service_sizing(&sh.table, &provided);
        let (rr, client, events, listener, notifier) = sh.with_node(|node| {
            let rr = open_rr(node, &provided, &me, true, &key, &sh.table)?;
            let client = with_cleanup(node, &me, "the client", || {
                rr.client_builder()
                    .initial_max_slice_len(request_lines(decl))
                    .max_active_requests(MAX_PENDING)
                    .allocation_strategy(AllocationStrategy::Static)
                    .backpressure_strategy(BackpressureStrategy::DiscardData)
                    .create()
            })?;
            let own = iox::open_event(
                node,
                &me,
                &iox::caller_event(&me),
                EventSizing {
                    notifiers: 2,
                    listeners: 2,
                    nodes,
                },
            )?;
            let listener = with_cleanup(node, &me, "the response listener", || {
                own.listener_builder().create()
            })?;
            let req = iox::open_event(
                node,
                &me,
                &iox::server_service(&provided),
                EventSizing {
                    notifiers: sh.table.callers_of(&provided).len() + 1,
                    listeners: 2,
                    nodes,
                },
            )?;
            let notifier = with_cleanup(node, &me, "the request notifier", || {
                req.notifier_builder()
                    .default_event_id(EVENT_ARRIVED)
                    .create()
            })?;
            Ok::<_, PortOpenError>((rr, client, vec![own, req], listener, notifier))
        })?;
        Ok(Box::new(IoxClient::new(
            client,
            listener,
            notifier,
            decl.methods.clone(),
            caller,
            sh.call_wait,
            sh.node.clone(),
            rr,
            events,
        )))
    }
}
