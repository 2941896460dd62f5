//! [`ShmPorts`]: the iceoryx2 implementation of `rt_executor::port::PortProvider`, its builder
//! and the files of a namespace. Opening the ports is in `open.rs`.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::prelude::{FileName, Path, SemanticString, SignalHandlingMode};
use rt_executor::port::PortDecls;

use super::client::CallWait;
use super::services::EventSizing;
use super::thread::{self, Command, SendListener, ServiceThreadStats, ThreadLink};
use super::wire::{EventService, Svc};
use crate::common::thread::ServiceThreadConfig;
use crate::table::{Connection, ConnectionTable, Endpoint, TableError, TableInput};

/// Creating the shared-memory ports failed.
#[derive(Debug, thiserror::Error)]
pub enum ShmPortsError {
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

/// Builds a [`ShmPorts`].
#[derive(Debug, Clone)]
pub struct ShmPortsBuilder {
    namespace: Option<String>,
    table: TableInput,
    service_thread: ServiceThreadConfig,
    call_wait: CallWait,
    max_segment_bytes: usize,
    node_name: Option<String>,
}

impl ShmPortsBuilder {
    /// The application run's namespace. Every process of the run must use the same one; two runs
    /// (or two tests) with different namespaces never see each other's ports. Required.
    pub fn namespace(mut self, namespace: &str) -> Self {
        self.namespace = Some(namespace.to_string());
        self
    }

    /// The application's connections (the same table in every process).
    pub fn connections(mut self, connections: impl IntoIterator<Item = Connection>) -> Self {
        self.table.connections(connections);
        self
    }

    /// The declared ports of a component (ideally of every component of the application: they
    /// size the services of inputs that live in other processes).
    pub fn declarations(mut self, component: &str, decls: PortDecls) -> Self {
        self.table.declarations(component, decls);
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
    pub fn create(self) -> Result<ShmPorts, ShmPortsError> {
        let namespace = self.namespace.unwrap_or_default();
        let config = namespace_config(&namespace)?;
        let table = self.table.check()?;
        let setup = |m: String| ShmPortsError::Setup {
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
        let ctl_factory = super::services::open_event(&node, &me, &ctl_name, ctl_sizing)
            .map_err(|e| setup(e.to_string()))?;
        let ctl_notifier = ctl_factory
            .notifier_builder()
            .default_event_id(super::wire::EVENT_COMMAND)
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
        Ok(ShmPorts {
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

pub(crate) fn namespace_config(namespace: &str) -> Result<Config, ShmPortsError> {
    let ok = !namespace.is_empty()
        && namespace.len() <= 48
        && namespace
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if !ok {
        return Err(ShmPortsError::Namespace(namespace.to_string()));
    }
    let setup = |m: String| ShmPortsError::Setup {
        namespace: namespace.to_string(),
        message: m,
    };
    let mut config = Config::default();
    config.global.prefix = FileName::new(shm_prefix(namespace).as_bytes())
        .map_err(|e| setup(format!("prefix: {e:?}")))?;
    let root = root_dir().map_err(|e| setup(e.to_string()))?;
    // iceoryx2's event sockets are `<root>/<prefix><id up to 39 digits>.event`, and a Unix
    // socket's path has at most 107 bytes.
    let longest = root.as_os_str().len() + 1 + shm_prefix(namespace).len() + 39 + 6;
    if longest > 107 {
        return Err(setup(format!(
            "the runtime directory {} is too deep for iceoryx2's sockets (paths of up to {longest} \
             bytes, at most 107): set XDG_RUNTIME_DIR to a shorter directory",
            root.display()
        )));
    }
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

/// The directory of iceoryx2's service and node files (its root path) for every namespace of
/// the user, each file named with [`shm_prefix`]: `<runtime dir>/iox2`, private to the user
/// ([`rundir::iceoryx2_root`]; the layout is described in the `opros-rundir` crate). Created if
/// missing, checked for owner and mode.
pub fn root_dir() -> Result<PathBuf, rundir::RuntimeDirError> {
    rundir::iceoryx2_root()
}

/// Removes the files under `dir` whose name starts with `prefix`, and the node directories
/// (`nodes/<id>/`) this leaves empty. Returns how many files it removed.
///
/// Every namespace of the user shares this root, and iceoryx2 names a node's directory by the
/// node's id alone (no prefix), creating it empty before it writes the node's prefixed files
/// in it. So a node directory is removed only when this call removed a file of ours from it
/// and it is empty now: an empty directory we did not empty may be another namespace's node
/// being created at this moment (removing it made that node's creation fail with
/// `InternalError`). Entries that vanish while we walk (another namespace's node ending) are
/// not an error.
fn remove_prefixed(dir: &std::path::Path, prefix: &str) -> std::io::Result<usize> {
    let gone = |e: &std::io::Error| e.kind() == std::io::ErrorKind::NotFound;
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if gone(&e) => return Ok(0),
        Err(e) => return Err(e),
    };
    let in_nodes = dir.file_name().is_some_and(|n| n == "nodes");
    let mut removed = 0;
    for e in entries.flatten() {
        let path = e.path();
        let is_dir = match e.file_type() {
            Ok(t) => t.is_dir(),
            Err(e) if gone(&e) => continue,
            Err(e) => return Err(e),
        };
        if is_dir {
            let here = remove_prefixed(&path, prefix)?;
            removed += here;
            if in_nodes && here > 0 {
                match std::fs::remove_dir(&path) {
                    Ok(()) => {}
                    // not empty: a file of another namespace (not ours to remove), or gone
                    Err(e) if gone(&e) || e.raw_os_error() == Some(libc::ENOTEMPTY) => {}
                    Err(e) => return Err(e),
                }
            }
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            match std::fs::remove_file(&path) {
                Ok(()) => removed += 1,
                Err(e) if gone(&e) => {}
                Err(e) => return Err(e),
            }
        }
    }
    Ok(removed)
}

/// Removes every file of `namespace` (its `/dev/shm` segments and its directory). Only when no
/// process of the run is alive any more (the supervisor after a run, a test at its end).
pub fn remove_namespace(namespace: &str) -> std::io::Result<usize> {
    if namespace.is_empty() || namespace.contains('/') || namespace.starts_with('.') {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{namespace:?} is not a namespace"),
        ));
    }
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
    remove_prefixed(&rundir::runtime_dir()?.join(rundir::ICEORYX2), &prefix)?;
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

struct SendEventFactory(#[allow(dead_code)] EventService);

// SAFETY: iceoryx2 declares its event port factories `Send` (their state is thread-safe); the
// wrapper only keeps the control service open.
unsafe impl Send for SendEventFactory {}
// SAFETY: as above; nothing is ever called through this reference.
unsafe impl Sync for SendEventFactory {}

pub(crate) struct Shared {
    pub(crate) namespace: String,
    #[allow(dead_code)]
    config: Config,
    pub(crate) table: ConnectionTable,
    pub(crate) node: Arc<Mutex<Node<Svc>>>,
    pub(crate) link: Arc<ThreadLink>,
    pub(crate) call_wait: CallWait,
    pub(crate) max_segment_bytes: usize,
    _ctl: SendEventFactory,
}

/// Data, event and service ports over iceoryx2 shared memory, for every component of this process.
///
/// Built from the application's connection table by [`ShmPorts::builder`]; hand it to the
/// container with `Container::set_port_provider(Arc::new(ports))`. Creating it starts the
/// port service thread; [`ShmPorts::stop`] (or dropping it) stops it.
pub struct ShmPorts {
    pub(crate) shared: Arc<Shared>,
    thread: Mutex<Option<JoinHandle<()>>>,
}

impl std::fmt::Debug for ShmPorts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShmPorts")
            .field("namespace", &self.shared.namespace)
            .finish()
    }
}

impl ShmPorts {
    /// A builder: `ShmPorts::builder().namespace("run-42").connections(table).create()`.
    pub fn builder() -> ShmPortsBuilder {
        ShmPortsBuilder {
            namespace: None,
            table: TableInput::default(),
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
            self.shared
                .link
                .stats
                .stop_requested
                .store(true, Ordering::Release);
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
}

impl Drop for ShmPorts {
    fn drop(&mut self) {
        self.stop();
    }
}

impl Shared {
    pub(crate) fn with_node<R>(&self, f: impl FnOnce(&Node<Svc>) -> R) -> R {
        match self.node.lock() {
            Ok(n) => f(&n),
            Err(p) => f(&p.into_inner()),
        }
    }

    /// Whether the port service thread runs (inputs that must be woken need it).
    pub(crate) fn thread_running(&self) -> bool {
        self.link.stats.running.load(Ordering::Acquire)
    }
}
