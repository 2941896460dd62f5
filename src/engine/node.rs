//! `opros engine`: the engine process of one node (started by `opros run`, not by hand).

use std::collections::BTreeMap;
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use anyhow::{Context as _, anyhow, bail};
use rt_executor::registry::{Instance, Registry};
use rt_executor::{ComponentSpec, Container, ContainerConfig, Properties};

use super::protocol::{self, EngineMsg, SupervisorCmd};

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
}

/// Runs the engine of one node. Returns whether it ended cleanly.
pub fn run(args: EngineArgs, registry: &Registry) -> anyhow::Result<bool> {
    let mut sock = UnixStream::connect(&args.socket)
        .with_context(|| format!("cannot reach the supervisor at {}", args.socket.display()))?;
    protocol::send_line(
        &mut sock,
        &EngineMsg::Hello {
            node: args.node.clone(),
            pid: std::process::id(),
        }
        .encode(),
    )?;
    match engine(&args, registry, &mut sock) {
        Ok(()) => {
            let _ = protocol::send_line(&mut sock, &EngineMsg::Stopped.encode());
            Ok(true)
        }
        Err(e) => {
            let msg = format!("{e:#}");
            let _ = protocol::send_line(&mut sock, &EngineMsg::Failed(msg.clone()).encode());
            Err(anyhow!(msg))
        }
    }
}

enum Wake {
    Cmd(SupervisorCmd),
    SupervisorGone,
}

fn engine(args: &EngineArgs, registry: &Registry, sock: &mut UnixStream) -> anyhow::Result<()> {
    // SIGINT goes to the whole process group on Ctrl-C: the supervisor coordinates the stop, so
    // the engine does not act on it. SIGTERM sent to the engine itself stops it cleanly.
    let interrupted = Arc::new(AtomicBool::new(false));
    let terminated = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, interrupted)?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, terminated.clone())?;

    let text = std::fs::read_to_string(&args.plan)
        .with_context(|| format!("cannot read the plan {}", args.plan.display()))?;
    let plan: profiles::Plan = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a plan", args.plan.display()))?;
    let Some(node) = plan.node(&args.node) else {
        bail!("the plan has no node '{}'", args.node);
    };
    let mut decls = BTreeMap::new();
    let mut errors = Vec::new();
    for c in &plan.components {
        match super::port_decls(registry, c) {
            Ok(d) => {
                decls.insert(c.name.clone(), d);
            }
            Err(e) => errors.push(e),
        }
    }
    if !errors.is_empty() {
        bail!("{}", errors.join("\n"));
    }
    // The port service thread runs on_event, on_request and passive components: realtime, at
    // the highest priority of the node's realtime executors (events are handled at once, beside
    // the cycles rather than behind them), unpinned.
    let service_thread = node
        .executors
        .iter()
        .filter(|e| e.policy != rt_executor::SchedPolicy::Other)
        .map(|e| (e.policy, e.priority))
        .max_by_key(|(_, p)| *p)
        .map(|(policy, priority)| shm_ports::ServiceThreadConfig {
            policy,
            priority,
            ..Default::default()
        })
        .unwrap_or_default();
    // Same-host connections over iceoryx2, the others over Zenoh: a peer session with the
    // endpoints of this node in the application's mesh (no scouting), keys scoped by the
    // application name.
    let mesh = super::mesh(&plan, args.zenoh_port);
    let unreachable = mesh.unreachable_pairs();
    if !unreachable.is_empty() {
        bail!(
            "nodes {unreachable:?} exchange over Zenoh but neither can reach the other: give \
             them a host"
        );
    }
    let shm = shm_ports::ShmPorts::builder()
        .namespace(&args.namespace)
        .service_thread(service_thread.clone())
        .node_name(&format!("{}-{}", sanitize(&args.node), std::process::id()));
    let mut builder = shm_ports::RoutedPorts::builder()
        .shm(shm)
        .connections(super::connections(&plan))
        .local_components(plan.components_on(&args.node).map(|c| c.name.clone()));
    // Without the `remote` feature a connection of this node that needs Zenoh is refused by
    // `create` below, naming it.
    #[cfg(feature = "remote")]
    {
        let endpoints = mesh.endpoints(&args.node);
        builder = builder.zenoh(
            shm_ports::ZenohPorts::builder()
                .application(&plan.name)
                .node_name(&args.node)
                .listen(endpoints.listen)
                .connect(endpoints.connect)
                .service_thread(service_thread),
        );
    }
    for (name, d) in &decls {
        builder = builder.declarations(name, d.clone());
    }
    let transport = Arc::new(builder.create().context("cannot set up the ports")?);
    #[cfg(feature = "remote")]
    if let Some(z) = transport.zenoh() {
        tracing::info!(
            "node {}: Zenoh peer {} listening on {:?}, connecting to {:?}",
            args.node,
            z.zid(),
            z.listen_endpoints(),
            z.connect_endpoints()
        );
    }

    let mut container = Container::new(ContainerConfig {
        auto_core_offset: args.core_offset,
        ..ContainerConfig::default()
    });
    container.set_port_provider(transport.clone());
    for c in plan.components.iter().filter(|c| c.node == args.node) {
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
            .map_err(|e| anyhow!("{e}"))?;
        let mut spec = ComponentSpec::new(&c.name, c.execution).with_properties(properties);
        if let Some(d) = decls.get(&c.name) {
            spec = spec.with_ports(d.clone());
        }
        container.add(spec, component)?;
    }

    let (tx, rx) = mpsc::channel::<Wake>();
    let reader = sock.try_clone()?;
    std::thread::Builder::new()
        .name("engine-control".into())
        .spawn(move || {
            protocol::read_lines(reader, |l| {
                if let Some(c) = SupervisorCmd::decode(l) {
                    let _ = tx.send(Wake::Cmd(c));
                }
            });
            let _ = tx.send(Wake::SupervisorGone);
        })?;
    let wait = |want: SupervisorCmd| -> Option<SupervisorCmd> {
        loop {
            if terminated.load(Ordering::Acquire) {
                return Some(SupervisorCmd::Stop);
            }
            match rx.recv_timeout(Duration::from_millis(50)) {
                Ok(Wake::Cmd(c)) if c == want || c == SupervisorCmd::Stop => return Some(c),
                Ok(Wake::Cmd(_)) => {}
                Ok(Wake::SupervisorGone) | Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return None;
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
            }
        }
    };

    let init = container.initialize();
    if let Err(e) = init {
        let _ = container.destroy();
        bail!("{e}");
    }
    protocol::send_line(sock, &EngineMsg::Ready.encode())?;
    let started = match wait(SupervisorCmd::Start) {
        Some(SupervisorCmd::Start) => {
            container.start()?;
            protocol::send_line(sock, &EngineMsg::Started.encode())?;
            true
        }
        _ => false,
    };
    if started {
        // Runs until the supervisor says stop, goes away, or SIGTERM.
        let _ = wait(SupervisorCmd::Stop);
    }
    let stopped = container.stop();
    let destroyed = container.destroy();
    let report = super::report::EngineReport {
        container: container.report(),
        #[cfg(feature = "remote")]
        zenoh: transport.zenoh().map(super::report::ZenohReport::of),
        #[cfg(not(feature = "remote"))]
        zenoh: None,
    };
    let json = serde_json::to_vec_pretty(&report)?;
    std::fs::write(&args.report, json)
        .with_context(|| format!("cannot write {}", args.report.display()))?;
    drop(container);
    transport.stop();
    stopped?;
    destroyed?;
    Ok(())
}

/// A node id as an iceoryx2 node name.
fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect()
}
