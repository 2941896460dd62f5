//! `opros engine`: the engine process of one node (started by `opros run`, not by hand).
//!
//! It reads the plan the supervisor wrote and nothing else (no profile): the components of its
//! node, their ports and the connection table; payload layouts and component factories come
//! from the host binary's registry. Then: ports, container, `ready`; `start` → `started`;
//! `stop` (or SIGTERM, or the supervisor gone) → stop, destroy, report, `stopped`.

use std::collections::BTreeMap;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use rt_executor::port::PortDecls;
use rt_executor::registry::{Instance, Registry};
use rt_executor::{
    ComponentError, ComponentSpec, Container, ContainerConfig, ContainerError, Properties,
};

use super::protocol::{self, EngineMsg, SupervisorCmd};
#[cfg(feature = "remote")]
use super::report::ZenohReport;
use super::report::{EngineReport, PortThreadReport};
use super::{DeclError, error_chain};

/// Options of the hidden `opros engine` subcommand.
#[derive(Debug, Clone, clap::Args)]
pub struct EngineArgs {
    /// The lowered application plan (JSON, written by `opros run`).
    #[arg(long)]
    pub plan: PathBuf,
    /// The node this engine runs.
    #[arg(long)]
    pub node: String,
    /// The run's shared-memory namespace.
    #[arg(long)]
    pub namespace: String,
    /// The supervisor's control socket.
    #[arg(long)]
    pub socket: PathBuf,
    /// Where to write this node's report (JSON) when it stops.
    #[arg(long)]
    pub report: PathBuf,
    /// Where the automatic spread of executors over cores starts (the supervisor gives each
    /// node the number of executors of the nodes before it).
    #[arg(long, default_value_t = 0)]
    pub core_offset: usize,
    /// The base of the Zenoh ports (default: derived from the application name; every host
    /// of the application must use the same).
    #[arg(long)]
    pub zenoh_port: Option<u16>,
    /// TLS between hosts with the certificates in DIR (`ca.pem`, `<host>.pem`, `<host>.key`,
    /// as `opros certs` writes them), and access control by host.
    #[arg(long, value_name = "DIR")]
    pub certs: Option<PathBuf>,
}

/// Why an engine process failed.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// The supervisor's socket cannot be reached.
    #[error("cannot reach the supervisor at {}", path.display())]
    Connect {
        /// The socket.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Talking to the supervisor failed.
    #[error("the supervisor's socket failed")]
    Socket(#[source] std::io::Error),
    /// A signal handler or the control thread could not be set up.
    #[error("cannot set up {what}")]
    Setup {
        /// What.
        what: &'static str,
        /// Why.
        source: std::io::Error,
    },
    /// The plan cannot be read.
    #[error("cannot read the plan {}", path.display())]
    ReadPlan {
        /// The plan file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The plan file holds no plan.
    #[error("{} is not a plan", path.display())]
    ParsePlan {
        /// The plan file.
        path: PathBuf,
        /// Why.
        source: serde_json::Error,
    },
    /// The plan has no such node.
    #[error("the plan has no node '{0}'")]
    UnknownNode(String),
    /// Payload types the plan names are not registered (one line each).
    #[error("{}", .0.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("\n"))]
    Declarations(Vec<DeclError>),
    /// Two nodes joined by Zenoh connections have no address to meet at.
    #[error("nodes {0:?} exchange over Zenoh but neither can reach the other: give them a host")]
    Unreachable(Vec<(String, String)>),
    /// The ports could not be set up.
    #[error("cannot set up the ports")]
    Ports(#[source] shm_ports::RoutedPortsError),
    /// A component could not be created.
    #[error(transparent)]
    Component(ComponentError),
    /// The container refused a component, or a lifecycle step failed.
    #[error(transparent)]
    Container(#[from] ContainerError),
    /// The report could not be written.
    #[error("cannot write {}", path.display())]
    WriteReport {
        /// The report file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The report could not be serialised.
    #[error("cannot serialise the report")]
    SerializeReport(#[source] serde_json::Error),
    /// TLS is asked for but the node has no `host` (its identity).
    #[error("node {0}: TLS between hosts needs a host on the node (its certificate's name)")]
    TlsWithoutHost(String),
}

/// Runs the engine of one node. Returns whether it ended cleanly.
pub fn run(args: EngineArgs, registry: &Registry) -> Result<bool, EngineError> {
    let mut sock = UnixStream::connect(&args.socket).map_err(|source| EngineError::Connect {
        path: args.socket.clone(),
        source,
    })?;
    if let Some(token) = std::env::var_os(::rundir::access::TOKEN_ENV) {
        let line = protocol::auth_line(&token.to_string_lossy());
        protocol::send_line(&mut sock, &line).map_err(EngineError::Socket)?;
    }
    let hello = EngineMsg::Hello {
        node: args.node.clone(),
        pid: std::process::id(),
    };
    protocol::send_line(&mut sock, &hello.encode()).map_err(EngineError::Socket)?;
    match engine(&args, registry, &mut sock) {
        Ok(()) => {
            let _ = protocol::send_line(&mut sock, &EngineMsg::Stopped.encode());
            Ok(true)
        }
        Err(e) => {
            let _ = protocol::send_line(&mut sock, &EngineMsg::Failed(error_chain(&e)).encode());
            Err(e)
        }
    }
}

/// The engine's life: plan → ports → components → initialise, start, run, stop → report.
fn engine(
    args: &EngineArgs,
    registry: &Registry,
    sock: &mut UnixStream,
) -> Result<(), EngineError> {
    // SIGINT goes to the whole process group on Ctrl-C: the supervisor coordinates the stop, so
    // the engine does not act on it. SIGTERM sent to the engine itself stops it cleanly.
    let started = std::time::Instant::now();
    let terminated = install_signal_flags()?;
    let plan = read_plan(&args.plan)?;
    let decls = declarations(registry, &plan)?;
    let ports = open_ports(args, &plan, &decls)?;
    let mut container = Container::new(ContainerConfig {
        auto_core_offset: args.core_offset,
        ..ContainerConfig::default()
    });
    container.set_port_provider(ports.clone());
    add_components(&mut container, registry, &plan, &args.node, &decls)?;
    let control = Control::start(sock, terminated)?;

    if let Err(e) = container.initialize() {
        let _ = container.destroy();
        return Err(e.into());
    }
    tracing::info!("node {}: components initialised, ready to start", args.node);
    protocol::send_line(sock, &EngineMsg::Ready.encode()).map_err(EngineError::Socket)?;
    let mut replies = sock.try_clone().map_err(|source| EngineError::Setup {
        what: "the control replies",
        source,
    })?;
    let mut answer = |container: &Container, id: u64, json: &str| {
        let service = crate::ops::control::EngineService {
            node: &args.node,
            container,
            started,
        };
        let body = service.answer(json);
        let _ = protocol::send_line(&mut replies, &EngineMsg::Reply { id, body }.encode());
    };
    let start = control.wait_for(SupervisorCmd::Start, |id, json| {
        answer(&container, id, json)
    });
    if start == Some(SupervisorCmd::Start) {
        container.start()?;
        protocol::send_line(sock, &EngineMsg::Started.encode()).map_err(EngineError::Socket)?;
        // Runs until the supervisor says stop, goes away, or SIGTERM.
        let _ = control.wait_for(SupervisorCmd::Stop, |id, json| answer(&container, id, json));
    }
    let stopped = container.stop();
    let destroyed = container.destroy();
    let report = EngineReport {
        container: container.report(),
        #[cfg(feature = "remote")]
        zenoh: ports.zenoh().map(ZenohReport::of),
        #[cfg(not(feature = "remote"))]
        zenoh: None,
        port_threads: port_threads(&ports),
    };
    write_report(&args.report, &report)?;
    drop(container);
    ports.stop();
    stopped?;
    destroyed?;
    Ok(())
}

/// What the port service threads of `ports` obtained (iceoryx2's; Zenoh's if it has one).
fn port_threads(ports: &shm_ports::RoutedPorts) -> Vec<PortThreadReport> {
    let read = |m: &std::sync::Mutex<Option<rt_executor::realtime::RtObtained>>| match m.lock() {
        Ok(g) => g.clone(),
        Err(p) => p.into_inner().clone(),
    };
    #[allow(unused_mut)] // without the remote feature only iceoryx2's
    let mut v = vec![PortThreadReport {
        transport: "iceoryx2".into(),
        obtained: read(&ports.shm().service_thread_stats().obtained),
    }];
    #[cfg(feature = "remote")]
    if let Some(z) = ports.zenoh() {
        v.push(PortThreadReport {
            transport: "zenoh".into(),
            obtained: read(&z.service_thread_stats().obtained),
        });
    }
    v
}

/// Ignores SIGINT (the supervisor coordinates a Ctrl-C) and returns the flag SIGTERM raises.
fn install_signal_flags() -> Result<Arc<AtomicBool>, EngineError> {
    let setup = |source| EngineError::Setup {
        what: "the signal handlers",
        source,
    };
    let interrupted = Arc::new(AtomicBool::new(false));
    let terminated = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, interrupted).map_err(setup)?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, terminated.clone()).map_err(setup)?;
    Ok(terminated)
}

/// The plan the supervisor wrote.
pub fn read_plan(path: &Path) -> Result<profiles::Plan, EngineError> {
    let text = std::fs::read_to_string(path).map_err(|source| EngineError::ReadPlan {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| EngineError::ParsePlan {
        path: path.to_path_buf(),
        source,
    })
}

/// The port declarations of every component of the application (the ports need all of them to
/// check both ends of each connection), by instance name.
fn declarations(
    registry: &Registry,
    plan: &profiles::Plan,
) -> Result<BTreeMap<String, PortDecls>, EngineError> {
    let mut decls = BTreeMap::new();
    let mut errors = Vec::new();
    for c in &plan.components {
        match super::port_decls(registry, c) {
            Ok(d) => {
                decls.insert(c.name.clone(), d);
            }
            Err(e) => errors.extend(e),
        }
    }
    if errors.is_empty() {
        Ok(decls)
    } else {
        Err(EngineError::Declarations(errors))
    }
}

/// The ports of this node: same-host connections over iceoryx2, the others over Zenoh.
fn open_ports(
    args: &EngineArgs,
    plan: &profiles::Plan,
    decls: &BTreeMap<String, PortDecls>,
) -> Result<Arc<shm_ports::RoutedPorts>, EngineError> {
    let node = plan
        .node(&args.node)
        .ok_or_else(|| EngineError::UnknownNode(args.node.clone()))?;
    let service_thread = service_thread(node);
    let shm = shm_ports::ShmPorts::builder()
        .namespace(&args.namespace)
        .service_thread(service_thread.clone())
        .node_name(&format!("{}-{}", sanitize(&args.node), std::process::id()));
    let mut builder = shm_ports::RoutedPorts::builder()
        .shm(shm)
        .connections(super::connections(plan))
        .local_components(plan.components_on(&args.node).map(|c| c.name.clone()));
    // Without the `remote` feature a connection of this node that needs Zenoh is refused by
    // `create` below, naming it.
    #[cfg(feature = "remote")]
    {
        builder = builder.zenoh(zenoh_ports(args, plan, service_thread)?);
    }
    for (name, d) in decls {
        builder = builder.declarations(name, d.clone());
    }
    let ports = Arc::new(builder.create().map_err(EngineError::Ports)?);
    #[cfg(feature = "remote")]
    if let Some(z) = ports.zenoh() {
        tracing::info!(
            "node {}: Zenoh peer {} listening on [{}], connecting to [{}]",
            args.node,
            z.zid(),
            z.listen_endpoints().join(", "),
            z.connect_endpoints().join(", ")
        );
    }
    Ok(ports)
}

/// The Zenoh side of the ports: a peer session with the endpoints of this node in the
/// application's mesh (no scouting), keys scoped by the application name.
#[cfg(feature = "remote")]
fn zenoh_ports(
    args: &EngineArgs,
    plan: &profiles::Plan,
    service_thread: shm_ports::ServiceThreadConfig,
) -> Result<shm_ports::ZenohPortsBuilder, EngineError> {
    let mesh = super::mesh(plan, args.zenoh_port);
    let unreachable = mesh.unreachable_pairs();
    if !unreachable.is_empty() {
        return Err(EngineError::Unreachable(unreachable));
    }
    let endpoints = mesh.endpoints(&args.node);
    let builder = shm_ports::ZenohPorts::builder()
        .application(&plan.name)
        .node_name(&args.node)
        .service_thread(service_thread);
    let Some(dir) = args.certs.as_ref().filter(|_| mesh.is_linked(&args.node)) else {
        return Ok(builder.listen(endpoints.listen).connect(endpoints.connect));
    };
    // TLS: every link is tls/…, this host's identity is its `host`, and each other host may do
    // only what its nodes' connections need.
    let host = plan
        .node(&args.node)
        .and_then(|n| n.spec.host.clone())
        .ok_or_else(|| EngineError::TlsWithoutHost(args.node.clone()))?;
    let tls = |v: Vec<String>| -> Vec<String> {
        v.into_iter()
            .map(|e| e.replacen("tcp/", "tls/", 1))
            .collect()
    };
    let mut grants: Vec<shm_ports::HostGrant> = Vec::new();
    for n in &plan.nodes {
        let Some(h) = n.spec.host.clone() else {
            continue;
        };
        let i = match grants.iter().position(|g| g.identity == h) {
            Some(i) => i,
            None => {
                grants.push(shm_ports::HostGrant {
                    identity: h,
                    nodes: Vec::new(),
                    components: Vec::new(),
                });
                grants.len() - 1
            }
        };
        grants[i].nodes.push(n.id().to_string());
        grants[i]
            .components
            .extend(plan.components_on(n.id()).map(|c| c.name.clone()));
    }
    Ok(builder
        .listen(tls(endpoints.listen))
        .connect(tls(endpoints.connect))
        .tls(shm_ports::TlsFiles {
            ca: dir.join("ca.pem"),
            cert: dir.join(format!("{host}.pem")),
            key: dir.join(format!("{host}.key")),
        })
        .access(&host, grants))
}

/// The port service thread runs on_event, on_request and passive components: realtime, at the
/// highest priority of the node's realtime executors (events are handled at once, beside the
/// cycles rather than behind them), unpinned.
fn service_thread(node: &profiles::NodePlan) -> shm_ports::ServiceThreadConfig {
    node.executors
        .iter()
        .filter(|e| e.policy != rt_executor::SchedPolicy::Other)
        .map(|e| (e.policy, e.priority))
        .max_by_key(|(_, p)| *p)
        .map(|(policy, priority)| shm_ports::ServiceThreadConfig {
            policy,
            priority,
            ..Default::default()
        })
        .unwrap_or_default()
}

/// Creates the components of `node` from the registry and adds them with their plan.
fn add_components(
    container: &mut Container,
    registry: &Registry,
    plan: &profiles::Plan,
    node: &str,
    decls: &BTreeMap<String, PortDecls>,
) -> Result<(), EngineError> {
    for c in plan.components_on(node) {
        let properties: Properties = c
            .properties
            .iter()
            .map(|p| rt_executor::properties::Property {
                name: p.name.clone(),
                type_name: p.type_name.clone().unwrap_or_default(),
                value: p.value.clone(),
            })
            .collect();
        let component = registry
            .create(
                &c.implementation,
                &Instance {
                    name: &c.name,
                    properties: &properties,
                    device: c.cris_device.as_deref(),
                },
            )
            .map_err(EngineError::Component)?;
        let mut spec = ComponentSpec::new(&c.name, c.execution).with_properties(properties);
        if let Some(d) = decls.get(&c.name) {
            spec = spec.with_ports(d.clone());
        }
        container.add(spec, component)?;
    }
    Ok(())
}

enum Wake {
    Cmd(SupervisorCmd),
    /// A client's request passed by the supervisor: its id and JSON.
    Request(u64, String),
    SupervisorGone,
}

/// The supervisor's commands, read on a thread of their own, and SIGTERM.
struct Control {
    rx: mpsc::Receiver<Wake>,
    terminated: Arc<AtomicBool>,
}

impl Control {
    fn start(sock: &UnixStream, terminated: Arc<AtomicBool>) -> Result<Control, EngineError> {
        let (tx, rx) = mpsc::channel::<Wake>();
        let setup = |source| EngineError::Setup {
            what: "the control thread",
            source,
        };
        let reader = sock.try_clone().map_err(setup)?;
        std::thread::Builder::new()
            .name("engine-control".into())
            .spawn(move || {
                protocol::read_lines(reader, |l| {
                    if let Some(c) = SupervisorCmd::decode(l) {
                        let _ = tx.send(Wake::Cmd(c));
                    } else if let Some((id, json)) = protocol::parse_request(l) {
                        let _ = tx.send(Wake::Request(id, json.to_string()));
                    }
                });
                let _ = tx.send(Wake::SupervisorGone);
            })
            .map_err(setup)?;
        Ok(Control { rx, terminated })
    }

    /// Waits for `want` or `stop` (SIGTERM counts as `stop`), answering clients' requests
    /// meanwhile with `answer` (id, JSON); `None` if the supervisor went away.
    fn wait_for(
        &self,
        want: SupervisorCmd,
        mut answer: impl FnMut(u64, &str),
    ) -> Option<SupervisorCmd> {
        loop {
            if self.terminated.load(Ordering::Acquire) {
                return Some(SupervisorCmd::Stop);
            }
            match self.rx.recv_timeout(Duration::from_millis(50)) {
                Ok(Wake::Cmd(c)) if c == want || c == SupervisorCmd::Stop => return Some(c),
                Ok(Wake::Request(id, json)) => answer(id, &json),
                Ok(Wake::Cmd(_)) | Err(mpsc::RecvTimeoutError::Timeout) => {}
                Ok(Wake::SupervisorGone) | Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return None;
                }
            }
        }
    }
}

fn write_report(path: &Path, report: &EngineReport) -> Result<(), EngineError> {
    let json = serde_json::to_vec_pretty(report).map_err(EngineError::SerializeReport)?;
    ::rundir::write_private(path, &json).map_err(|source| EngineError::WriteReport {
        path: path.to_path_buf(),
        source,
    })
}

/// A node id as an iceoryx2 node name.
fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect()
}
