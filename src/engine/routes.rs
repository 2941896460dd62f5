//! Where a plan's connections go: the ports' connection table, the Zenoh mesh of the engines,
//! and which hosts are this machine.

use rt_executor::port::PortKind;

/// The ports' connection table from the plan (every connection of the application, so that
/// every engine sees the same table), each on the route the plan chose for it (in-process on one
/// node, shared memory on one host, Zenoh between hosts or when the profile asks for it).
pub fn connections(plan: &profiles::Plan) -> Vec<shm_ports::Connection> {
    plan.connections
        .iter()
        .map(|c| {
            let from = (c.source.component.as_str(), c.source.port.as_str());
            let to = (c.target.component.as_str(), c.target.port.as_str());
            let conn = match c.kind {
                PortKind::Data => shm_ports::Connection::data(from, to),
                PortKind::Event => shm_ports::Connection::event(from, to),
                PortKind::Service => shm_ports::Connection::service(from, to),
            };
            let conn = match c.route {
                profiles::Route::Zenoh => conn.over(shm_ports::Route::Zenoh),
                profiles::Route::Local => conn.over(shm_ports::Route::Local),
                profiles::Route::Shm => conn,
            };
            match c.queue {
                Some(q) if c.kind != PortKind::Service => conn.with_queue(q),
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
        if c.route == profiles::Route::Zenoh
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
