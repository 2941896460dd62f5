//! Lowering a checked assembly into a [`Plan`]: nodes, executors, instances with their ports
//! and service methods, connections with their routes.

use std::path::PathBuf;
use std::time::Duration;

use rt_executor::spec::{ExecutionMode, SchedPolicy};

use super::{
    ComponentInstance, ConnectionPlan, ExecutorKind, ExecutorPlan, MethodPlan, NodePlan, Origin,
    Plan, PortAddress, PortDecl, Route,
};
use crate::check::{Assembly, FlatConnection, Leaf};
use crate::diag::Diags;
use crate::loader::Loader;
use crate::model::{
    NodeDecl, NodeSpec, PortRef, Profile, ProfileKind, RoutePreference, ServicePort,
};
use crate::parse::fmt_duration;

/// The canonical name of "no value" in a plan (a method without parameters or result).
pub const VOID: &str = "void";

/// Lowers a checked assembly into a plan. `loader` holds the service port type profiles the
/// check loaded (each is read once; here they are only looked up).
pub(crate) fn lower(
    name: &str,
    kind: ProfileKind,
    source: PathBuf,
    declared: &[NodeDecl],
    asm: Assembly,
    loader: &mut Loader,
    diags: &mut Diags,
) -> Plan {
    let mut nodes = lower_nodes(declared, &asm.leaves, diags);
    let executor_of: Vec<Option<String>> = asm
        .leaves
        .iter()
        .map(|leaf| place(leaf, &mut nodes))
        .collect();
    let components = asm
        .leaves
        .iter()
        .zip(executor_of)
        .map(|(leaf, executor)| lower_component(leaf, executor, loader, diags))
        .collect();
    let connections = asm
        .connections
        .iter()
        .map(|c| lower_connection(c, &asm.leaves, &nodes, diags))
        .collect();
    Plan {
        name: name.to_string(),
        kind,
        source,
        nodes,
        components,
        connections,
        composites: asm.composites,
    }
}

/// Nodes in order of first appearance; an undeclared node (when some are declared) is an
/// error, a declared node without components a warning.
fn lower_nodes(declared: &[NodeDecl], leaves: &[Leaf], diags: &mut Diags) -> Vec<NodePlan> {
    let mut nodes: Vec<NodePlan> = Vec::new();
    for leaf in leaves {
        if nodes.iter().any(|n| n.spec.id == leaf.node) {
            continue;
        }
        let spec = match declared.iter().find(|d| d.spec.id == leaf.node) {
            Some(d) => d.spec.clone(),
            None => {
                if !declared.is_empty() {
                    diags.error(
                        &leaf.sub_loc,
                        "subcomponent",
                        format!(
                            "node '{}' of {} is not declared in <nodes> (declared: {})",
                            leaf.node,
                            leaf.name,
                            declared
                                .iter()
                                .map(|d| d.spec.id.as_str())
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    );
                }
                NodeSpec::new(leaf.node.clone())
            }
        };
        nodes.push(NodePlan {
            spec,
            executors: Vec::new(),
            passive: Vec::new(),
        });
    }
    for d in declared {
        if !nodes.iter().any(|n| n.spec.id == d.spec.id) {
            diags.warn(
                &d.loc,
                "node",
                format!("node '{}' runs no component", d.spec.id),
            );
        }
    }
    nodes
}

/// Puts a leaf on an executor of its node (joining one of equal period, priority, policy and
/// core, or a new one) or among the node's passive components; the executor's name.
fn place(leaf: &Leaf, nodes: &mut [NodePlan]) -> Option<String> {
    let node = nodes.iter_mut().find(|n| n.spec.id == leaf.node)?;
    let (kind, period, priority, policy, core, base) = match leaf.profile().execution.mode {
        ExecutionMode::Periodic(s) if !s.exclusive => {
            let shared = node.executors.iter_mut().find(|e| {
                e.kind == ExecutorKind::Periodic
                    && e.period == Some(s.period)
                    && e.priority == s.priority
                    && e.policy == s.policy
                    && e.core == s.core
            });
            if let Some(e) = shared {
                e.members.push(leaf.name.clone());
                return Some(e.name.clone());
            }
            let base = format!(
                "periodic-{}-{}-{}",
                short_duration(s.period),
                policy_tag(s.policy),
                s.priority
            );
            let kind = ExecutorKind::Periodic;
            (kind, Some(s.period), s.priority, s.policy, s.core, base)
        }
        ExecutionMode::Periodic(s) => {
            let base = format!("exclusive-{}", leaf.name);
            let kind = ExecutorKind::PeriodicExclusive;
            (kind, Some(s.period), s.priority, s.policy, s.core, base)
        }
        ExecutionMode::NonPeriodic {
            priority,
            policy,
            core,
        } => {
            let base = format!("thread-{}", leaf.name);
            (ExecutorKind::Thread, None, priority, policy, core, base)
        }
        ExecutionMode::Passive => {
            node.passive.push(leaf.name.clone());
            return None;
        }
    };
    let name = unique_name(&node.executors, base);
    node.executors.push(ExecutorPlan {
        name: name.clone(),
        kind,
        period,
        priority,
        policy,
        core,
        members: vec![leaf.name.clone()],
    });
    Some(name)
}

/// One instance with its ports in the port layer's terms.
fn lower_component(
    leaf: &Leaf,
    executor: Option<String>,
    loader: &mut Loader,
    diags: &mut Diags,
) -> ComponentInstance {
    let p = leaf.profile();
    ComponentInstance {
        name: leaf.name.clone(),
        profile_name: p.name.clone(),
        implementation: p.implementation.clone(),
        profile: leaf.path.clone(),
        node: leaf.node.clone(),
        executor,
        execution: p.execution.mode,
        properties: p.properties.clone(),
        ports: p
            .ports()
            .map(|port| PortDecl {
                name: port.name().to_string(),
                kind: port.kind().into(),
                direction: port.direction().into(),
                data_type: port.data_type().cloned(),
                service_type: match port {
                    PortRef::Service(s) => Some(s.type_name.clone()),
                    _ => None,
                },
                methods: match port {
                    PortRef::Service(s) => lower_methods(s, loader, diags),
                    _ => Vec::new(),
                },
                queue: port.queue().map(|q| q.to_policy()),
                location: Some(port.location().clone()),
            })
            .collect(),
        cris_device: leaf.cris_device.clone().or_else(|| p.cris_device.clone()),
        origin: Origin {
            subcomponent: Some(leaf.sub_loc.clone()),
            profile: Some(p.loc.clone()),
            core: p.execution.core_loc.clone(),
            cris_device: if leaf.cris_device.is_some() {
                leaf.cris_device_loc.clone()
            } else {
                p.cris_device_loc.clone()
            },
        },
    }
}

/// The methods of the service port type profile a service port references: each method's
/// parameters form its request (one parameter: its type; none: `void`; several: a struct the
/// implementation registers, named `<type>.<method>`), its return type the response.
fn lower_methods(port: &ServicePort, loader: &mut Loader, diags: &mut Diags) -> Vec<MethodPlan> {
    let Some(path) = &port.reference_path else {
        return Vec::new();
    };
    // Loaded (and reported) by the check; this is a lookup in the loader's cache.
    let Some(loaded) = loader.load(path, None, diags) else {
        return Vec::new();
    };
    let Profile::ServicePortType(st) = &loaded.profile else {
        return Vec::new();
    };
    st.methods
        .iter()
        .map(|m| MethodPlan {
            name: m.name.clone(),
            request: match m.params.as_slice() {
                [] => VOID.to_string(),
                [one] => one.type_name.canonical.clone(),
                _ => format!("{}.{}", st.type_name, m.name),
            },
            response: match m.return_type.canonical.as_str() {
                "()" | VOID => VOID.to_string(),
                other => other.to_string(),
            },
            call_type: m.call_type,
            max_len: 1,
        })
        .collect()
}

/// One connection with its route: `auto` is in-process on one node, shared memory between the
/// nodes of one host and Zenoh between hosts; `shm` between hosts is an error (`shm` on one node
/// stays shared memory, as asked).
fn lower_connection(
    c: &FlatConnection,
    leaves: &[Leaf],
    nodes: &[NodePlan],
    diags: &mut Diags,
) -> ConnectionPlan {
    let s = &leaves[c.source.0];
    let t = &leaves[c.target.0];
    let same_node = s.node == t.node;
    let host_of = |id: &str| nodes.iter().find(|n| n.spec.id == id).map(|n| &n.spec);
    let same_host = match (host_of(&s.node), host_of(&t.node)) {
        (Some(a), Some(b)) => same_host(a, b),
        _ => true,
    };
    let route = match c.route {
        RoutePreference::Auto if same_node => Route::Local,
        RoutePreference::Auto if same_host => Route::Shm,
        RoutePreference::Auto | RoutePreference::Zenoh => Route::Zenoh,
        RoutePreference::Shm => {
            if !same_host {
                diags.error(
                    &c.loc,
                    "port_connection",
                    format!(
                        "transport shm needs both ends on one host, but {} runs on node '{}' and {} on node '{}' of another host",
                        s.name, s.node, t.name, t.node
                    ),
                );
            }
            Route::Shm
        }
    };
    ConnectionPlan {
        kind: c.kind.into(),
        source: PortAddress {
            component: s.name.clone(),
            port: c.source.1.clone(),
        },
        target: PortAddress {
            component: t.name.clone(),
            port: c.target.1.clone(),
        },
        type_name: c.type_name.clone(),
        queue: c.queue.map(|q| q.to_policy()),
        route,
        same_node,
        same_host,
    }
}

fn same_host(a: &NodeSpec, b: &NodeSpec) -> bool {
    fn norm(h: &Option<String>) -> Option<&str> {
        match h.as_deref() {
            None | Some("localhost" | "127.0.0.1" | "::1") => None,
            Some(h) => Some(h),
        }
    }
    norm(&a.host) == norm(&b.host)
}

fn policy_tag(p: SchedPolicy) -> &'static str {
    match p {
        SchedPolicy::Fifo => "fifo",
        SchedPolicy::RoundRobin => "rr",
        SchedPolicy::Other => "other",
    }
}

fn short_duration(d: Duration) -> String {
    fmt_duration(d).replace(' ', "")
}

fn unique_name(existing: &[ExecutorPlan], base: String) -> String {
    if !existing.iter().any(|e| e.name == base) {
        return base;
    }
    (2..)
        .map(|i| format!("{base}-{i}"))
        .find(|n| !existing.iter().any(|e| e.name == *n))
        .unwrap_or(base)
}
