//! The engine: `opros run` (the supervisor) and `opros engine` (one process per node).
//!
//! # Process model
//!
//! `opros run app.xml` loads and checks the application profile, then starts one engine process
//! per `node_id` — the same host binary, re-executed with the hidden `engine` subcommand, so that
//! it has the same component registry. Every engine builds the shared-memory transport from the
//! application's whole connection table, instantiates the components of its node, and talks to
//! the supervisor over a Unix socket with a line protocol ([`protocol`]):
//!
//! ```text
//! engine → supervisor   hello <node> <pid> | ready | started | failed <reason> | stopped
//! supervisor → engine   start | stop
//! ```
//!
//! The supervisor waits until every engine has initialised its components (`ready`), then starts
//! them all; the run is up. On SIGINT/SIGTERM or at the end of `--for` it stops the nodes one by
//! one in reverse order (each engine stops and destroys its components in reverse order, writes
//! its report and exits 0), merges the reports and exits 0.
//!
//! # Several hosts
//!
//! Nodes with a `host` attribute (profiles README, `nodes/node`) run on that host. `opros run
//! app.xml` on a machine runs the nodes without `host` and those whose host names this machine
//! (its host name, or a name or address that resolves to one of its non-loopback addresses);
//! `opros run app.xml --host NAME` runs exactly the nodes whose host is `NAME`. Start one
//! supervisor per host with the same profile — terminal 1 / terminal 2:
//!
//! ```text
//! base-pc (10.0.0.1)$ opros run robot.xml            # nodes with host="10.0.0.1" (and none)
//! arm-pc  (10.0.0.2)$ opros run robot.xml --host 10.0.0.2
//! ```
//!
//! Each supervisor starts, watches, restarts and stops its own nodes only and lists the others
//! as remote (`remote_nodes` in the report). Connections the plan marks `zenoh` (both ends on
//! different hosts, or `transport zenoh`) go over Zenoh, the others over shared memory, through
//! `shm_ports::RoutedPorts`. An engine with a Zenoh connection opens one peer session: no
//! scouting, endpoints from [`mesh`] (node `i` listens on `base + i`, `base` derived from the
//! application name unless `--zenoh-port BASE`; of each pair of nodes exactly one connects, and
//! Zenoh retries until the other answers, so hosts may start in any order), keys scoped by the
//! application name. Components must expect a peer on another host to come and go: calls to it
//! fail with `NoProvider` while it is away, and samples sent before its inputs are connected are
//! not delivered. The report of each node lists the engines its session saw (`zenoh.peers`).
//!
//! # Supervision
//!
//! The supervisor waits on every engine process (`waitpid` in a thread per child), so it learns
//! of a crash at once. A crashed engine is restarted per its node's restart policy (`never`, or
//! `on-failure` with a backoff and a limit); its components go through initialise and start
//! again, and every other node keeps running untouched. An engine whose supervisor dies sees the
//! socket close and stops its components.

pub mod node;
pub mod protocol;
pub mod report;
pub mod supervisor;

use rt_executor::port::{
    InputPolicy, PayloadType, PortDecl, PortDecls, PortDirection, ServiceDecl,
};
use rt_executor::registry::Registry;

/// The payload type of a canonical type name, from the registry.
fn payload(registry: &Registry, canonical: &str) -> Option<PayloadType> {
    registry.payload_type(canonical).cloned()
}

fn policy_of(q: Option<&profiles::QueueSpec>) -> InputPolicy {
    match q {
        None => InputPolicy::default(),
        Some(q) => q.to_policy(),
    }
}

/// The port declarations of a component instance of the plan, with payload layouts from the
/// registry. Ports whose type nobody registered are reported in the error.
pub fn port_decls(
    registry: &Registry,
    component: &profiles::ComponentInstance,
) -> Result<PortDecls, String> {
    let mut decls = PortDecls::default();
    let mut missing = Vec::new();
    for p in &component.ports {
        let direction: PortDirection = p.direction.into();
        match rt_executor::port::PortKind::from(p.kind) {
            rt_executor::port::PortKind::Service => {
                let methods = match &p.service_profile {
                    Some(path) => service_methods(registry, path).map_err(|e| {
                        format!("component '{}' port '{}': {e}", component.name, p.name)
                    })?,
                    None => Vec::new(),
                };
                decls.services.push(ServiceDecl {
                    name: p.name.clone(),
                    service_type: p.service_type.clone().unwrap_or_default(),
                    direction,
                    methods,
                });
            }
            kind => {
                let Some(t) = &p.data_type else {
                    continue;
                };
                let Some(payload) = payload(registry, &t.canonical) else {
                    missing.push(format!(
                        "component '{}' port '{}' needs Rust type '{}' (from '{}') that nobody registered",
                        component.name, p.name, t.canonical, t.original
                    ));
                    continue;
                };
                decls.ports.push(PortDecl {
                    name: p.name.clone(),
                    kind,
                    direction,
                    payload,
                    policy: if direction == PortDirection::Input {
                        policy_of(p.queue.as_ref())
                    } else {
                        InputPolicy::default()
                    },
                    // A slice port's maximum comes from the code that opens it (`PortOptions`).
                    max_len: 1,
                });
            }
        }
    }
    if missing.is_empty() {
        Ok(decls)
    } else {
        Err(missing.join("\n"))
    }
}

/// The methods of a service port type profile: each method's parameters form its request (one
/// parameter: its type; none: `void`; several: a struct the implementation registers, named
/// `<type>.<method>`), its return type the response.
fn service_methods(
    registry: &Registry,
    path: &std::path::Path,
) -> Result<Vec<rt_executor::port::MethodDecl>, String> {
    let outcome = profiles::check_file(path).map_err(|e| e.to_string())?;
    let profiles::Profile::ServicePortType(st) = outcome.profile else {
        return Err(format!(
            "{} is not a service port type profile",
            path.display()
        ));
    };
    let void = || {
        payload(registry, "void").unwrap_or(PayloadType {
            name: "void".into(),
            element_size: 0,
            element_align: 1,
            slice: false,
        })
    };
    let mut out = Vec::new();
    for m in &st.methods {
        let request = match m.params.as_slice() {
            [] => void(),
            [one] => payload(registry, &one.type_name.canonical).ok_or_else(|| {
                format!(
                    "method '{}' parameter '{}' has type '{}' that nobody registered",
                    m.name, one.name, one.type_name.canonical
                )
            })?,
            _ => {
                let name = format!("{}.{}", st.type_name, m.name);
                payload(registry, &name).ok_or_else(|| {
                    format!(
                        "method '{}' has {} parameters: register their request struct as '{name}'",
                        m.name,
                        m.params.len()
                    )
                })?
            }
        };
        let response = if m.return_type.canonical == "void" || m.return_type.canonical == "()" {
            void()
        } else {
            payload(registry, &m.return_type.canonical).ok_or_else(|| {
                format!(
                    "method '{}' returns '{}' that nobody registered",
                    m.name, m.return_type.canonical
                )
            })?
        };
        out.push(rt_executor::port::MethodDecl {
            name: m.name.clone(),
            request,
            response,
            blocking: m.call_type == profiles::model::CallType::Blocking,
            max_len: 1,
        });
    }
    Ok(out)
}

/// The transport's connection table from the plan (every connection of the application, so
/// that every engine sees the same table), each with the transport the plan chose for it
/// (shared memory on one host, Zenoh between hosts or when the profile asks for it).
pub fn connections(plan: &profiles::Plan) -> Vec<shm_ports::Connection> {
    plan.connections
        .iter()
        .map(|c| {
            let from = (c.source.component.as_str(), c.source.port.as_str());
            let to = (c.target.component.as_str(), c.target.port.as_str());
            let kind = rt_executor::port::PortKind::from(c.kind);
            let conn = match kind {
                rt_executor::port::PortKind::Data => shm_ports::Connection::data(from, to),
                rt_executor::port::PortKind::Event => shm_ports::Connection::event(from, to),
                rt_executor::port::PortKind::Service => shm_ports::Connection::service(from, to),
            };
            let conn = match c.transport {
                profiles::model::Transport::Zenoh => conn.over(shm_ports::Route::Zenoh),
                _ => conn,
            };
            match &c.queue {
                Some(q) if kind != rt_executor::port::PortKind::Service => {
                    conn.with_queue(q.to_policy())
                }
                _ => conn,
            }
        })
        .collect()
}

/// The Zenoh endpoints of every engine of the plan (see [`shm_ports::Mesh`]): node ports from
/// the application name (or `base_port`), one link per pair of nodes that a Zenoh connection
/// joins. Every host computes the same.
pub fn mesh(plan: &profiles::Plan, base_port: Option<u16>) -> shm_ports::Mesh {
    let nodes = plan
        .nodes
        .iter()
        .map(|n| shm_ports::MeshNode::new(n.id(), n.spec.host.as_deref()))
        .collect();
    let mut mesh = shm_ports::Mesh::new(&plan.name, nodes, base_port);
    let node_of = |component: &str| plan.component(component).map(|c| c.node.as_str());
    for c in &plan.connections {
        if c.transport == profiles::model::Transport::Zenoh
            && let (Some(a), Some(b)) = (node_of(&c.source.component), node_of(&c.target.component))
        {
            mesh.link(a, b);
        }
    }
    mesh
}

/// Whether `host` names this machine: `localhost` and the loopback addresses, this machine's
/// host name (`/proc/sys/kernel/hostname`), or a name or address that resolves to an address
/// of one of this machine's interfaces other than loopback (one it can bind a socket to;
/// every machine can bind loopback addresses, so a name that resolves to one says nothing).
pub fn host_is_here(host: &str) -> bool {
    if matches!(host, "" | "localhost" | "127.0.0.1" | "::1") {
        return true;
    }
    let own = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    if own.trim() == host {
        return true;
    }
    use std::net::ToSocketAddrs;
    match (host, 0).to_socket_addrs() {
        Ok(addrs) => addrs
            .into_iter()
            .any(|a| !a.ip().is_loopback() && std::net::TcpListener::bind((a.ip(), 0)).is_ok()),
        Err(_) => false,
    }
}
