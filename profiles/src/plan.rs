//! The deployment plan: what will run where, lowered from a checked application.

use std::fmt;
use std::path::PathBuf;
use std::time::Duration;

use rt_executor::spec::{CoreSelection, ExecutionMode, SchedPolicy};
use serde::{Deserialize, Serialize};

use crate::check::{Assembly, CompositeInstance};
use crate::diag::{Diags, plural};
use crate::model::*;
use crate::parse::fmt_duration;
use crate::types::TypeName;

/// What will run: nodes, their executors, the component instances and the connections.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The application's (or composite's) name.
    pub name: String,
    /// `Application`, or `Composite` when a composite was checked on its own.
    pub kind: ProfileKind,
    /// The profile file.
    pub source: PathBuf,
    /// Nodes (one engine process each), in order of first appearance.
    pub nodes: Vec<NodePlan>,
    /// Every atomic component instance, in order of appearance (composites flattened).
    pub components: Vec<ComponentInstance>,
    /// Every connection between component ports (composite export ports resolved).
    pub connections: Vec<ConnectionPlan>,
    /// The composite instances that were flattened, with their export port delegations.
    pub composites: Vec<CompositeInstance>,
}

/// One node: an engine process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NodePlan {
    /// Placement and supervision.
    pub spec: NodeSpec,
    /// The executors that will form, in order of their first member's appearance.
    pub executors: Vec<ExecutorPlan>,
    /// Passive components (run on the engine's port service thread), in order of appearance.
    pub passive: Vec<String>,
}

impl NodePlan {
    /// The node id.
    pub fn id(&self) -> &str {
        &self.spec.id
    }
}

/// What kind of thread an executor is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ExecutorKind {
    /// Releases its members every period (`periodic`, `periodic-shared`).
    Periodic,
    /// A periodic executor with one member (`periodic-exclusive`).
    PeriodicExclusive,
    /// A dedicated thread running one non-periodic member.
    Thread,
}

/// One executor thread.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExecutorPlan {
    /// A name unique within the node, e.g. `periodic-200ms-fifo-1`.
    pub name: String,
    /// What kind of executor.
    pub kind: ExecutorKind,
    /// Release period (periodic executors).
    pub period: Option<Duration>,
    /// Scheduling priority.
    pub priority: u8,
    /// Scheduling policy.
    pub policy: SchedPolicy,
    /// Core selection.
    pub core: CoreSelection,
    /// Member instance names, in order of appearance in the profile (the cycle calls them in
    /// this order).
    pub members: Vec<String>,
}

/// One port of a component instance.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PortDecl {
    /// The port's name.
    pub name: String,
    /// Its kind.
    pub kind: PortKind,
    /// Its direction.
    pub direction: PortDirection,
    /// Payload type of a data or event port.
    pub data_type: Option<TypeName>,
    /// Service port type name of a service port.
    pub service_type: Option<String>,
    /// The service port type profile a service port references (its methods), resolved.
    #[serde(default)]
    pub service_profile: Option<PathBuf>,
    /// Queue of an input data or event port (the port's own; a connection may override it, see
    /// [`ConnectionPlan::queue`]).
    pub queue: Option<QueueSpec>,
}

/// One atomic component instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ComponentInstance {
    /// Instance name (hierarchical inside composites: `Outer.Inner.Leaf`).
    pub name: String,
    /// The component profile's name.
    pub profile_name: String,
    /// The registered Rust component type to instantiate.
    pub implementation: String,
    /// The component profile file.
    pub profile: PathBuf,
    /// The node it runs on.
    pub node: String,
    /// The executor it runs on (`None` for passive components).
    pub executor: Option<String>,
    /// How it is executed.
    pub execution: ExecutionMode,
    /// Properties from the profile.
    pub properties: Vec<Property>,
    /// Its ports.
    pub ports: Vec<PortDecl>,
    /// The CRIS device it drives, if any (the subcomponent's override, else the profile's).
    pub cris_device: Option<String>,
}

/// One end of a connection.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct PortAddress {
    /// Component instance name.
    pub component: String,
    /// Port name.
    pub port: String,
}

impl fmt::Display for PortAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.component, self.port)
    }
}

/// One connection between two component ports.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConnectionPlan {
    /// Data, event or service.
    pub kind: PortKind,
    /// The output (data, event) or required (service) port.
    pub source: PortAddress,
    /// The input (data, event) or provided (service) port.
    pub target: PortAddress,
    /// Canonical payload type (data, event) or service port type name (service).
    pub type_name: String,
    /// Effective queue at the target (data, event): the connection's override or the input
    /// port's settings.
    pub queue: Option<QueueSpec>,
    /// The transport that will carry it: `Shm` on one host, `Zenoh` between hosts (or when asked).
    pub transport: Transport,
    /// Both ends run on the same node.
    pub same_node: bool,
    /// Both ends run on the same host.
    pub same_host: bool,
}

/// A registration a deployment needs but the host binary lacks.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MissingRegistration {
    /// No component type is registered under the implementation name.
    #[error(
        "component {instance} needs Rust component type '{implementation}' that nobody registered"
    )]
    Component {
        /// Instance name.
        instance: String,
        /// The implementation name.
        implementation: String,
    },
    /// No payload type is registered under a struct or unmapped type name.
    #[error(
        "component {instance} port {port} needs Rust type '{type_name}' that nobody registered"
    )]
    PayloadType {
        /// Instance name.
        instance: String,
        /// Port name.
        port: String,
        /// The type name.
        type_name: String,
    },
}

impl Plan {
    /// The node `id`.
    pub fn node(&self, id: &str) -> Option<&NodePlan> {
        self.nodes.iter().find(|n| n.id() == id)
    }

    /// The component instance `name`.
    pub fn component(&self, name: &str) -> Option<&ComponentInstance> {
        self.components.iter().find(|c| c.name == name)
    }

    /// The instances of node `id`, in order of appearance.
    pub fn components_on<'a>(
        &'a self,
        id: &'a str,
    ) -> impl Iterator<Item = &'a ComponentInstance> + 'a {
        self.components.iter().filter(move |c| c.node == id)
    }

    /// Connections with at least one end on node `id`.
    pub fn connections_of<'a>(
        &'a self,
        id: &'a str,
    ) -> impl Iterator<Item = &'a ConnectionPlan> + 'a {
        self.connections.iter().filter(move |c| {
            self.component(&c.source.component)
                .is_some_and(|s| s.node == id)
                || self
                    .component(&c.target.component)
                    .is_some_and(|t| t.node == id)
        })
    }

    /// Every registration this plan needs that the host binary lacks: a component type per
    /// implementation name, and a payload type per struct or unmapped port type.
    pub fn missing_registrations(
        &self,
        has_component: impl Fn(&str) -> bool,
        has_type: impl Fn(&str) -> bool,
    ) -> Vec<MissingRegistration> {
        let mut out = Vec::new();
        for c in &self.components {
            if !has_component(&c.implementation) {
                out.push(MissingRegistration::Component {
                    instance: c.name.clone(),
                    implementation: c.implementation.clone(),
                });
            }
            for p in &c.ports {
                if let Some(t) = p
                    .data_type
                    .as_ref()
                    .and_then(|t| t.registered_type_needed())
                    && !has_type(t)
                {
                    out.push(MissingRegistration::PayloadType {
                        instance: c.name.clone(),
                        port: p.name.clone(),
                        type_name: t.to_string(),
                    });
                }
            }
        }
        out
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

/// Lowers a checked assembly into a plan.
pub(crate) fn lower(
    name: &str,
    kind: ProfileKind,
    source: PathBuf,
    declared: &[NodeDecl],
    asm: Assembly,
    diags: &mut Diags,
) -> Plan {
    // Nodes in order of first appearance.
    let mut nodes: Vec<NodePlan> = Vec::new();
    for leaf in &asm.leaves {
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

    // Executors.
    let mut executor_of: Vec<Option<String>> = vec![None; asm.leaves.len()];
    for (li, leaf) in asm.leaves.iter().enumerate() {
        let Some(node) = nodes.iter_mut().find(|n| n.spec.id == leaf.node) else {
            continue;
        };
        let mode = leaf.profile().execution.mode;
        let name = match mode {
            ExecutionMode::Periodic(s) if !s.exclusive => {
                let found = node.executors.iter_mut().find(|e| {
                    e.kind == ExecutorKind::Periodic
                        && e.period == Some(s.period)
                        && e.priority == s.priority
                        && e.policy == s.policy
                        && e.core == s.core
                });
                match found {
                    Some(e) => {
                        e.members.push(leaf.name.clone());
                        e.name.clone()
                    }
                    None => {
                        let base = format!(
                            "periodic-{}-{}-{}",
                            short_duration(s.period),
                            policy_tag(s.policy),
                            s.priority
                        );
                        let name = unique_name(&node.executors, base);
                        node.executors.push(ExecutorPlan {
                            name: name.clone(),
                            kind: ExecutorKind::Periodic,
                            period: Some(s.period),
                            priority: s.priority,
                            policy: s.policy,
                            core: s.core,
                            members: vec![leaf.name.clone()],
                        });
                        name
                    }
                }
            }
            ExecutionMode::Periodic(s) => {
                let name = unique_name(&node.executors, format!("exclusive-{}", leaf.name));
                node.executors.push(ExecutorPlan {
                    name: name.clone(),
                    kind: ExecutorKind::PeriodicExclusive,
                    period: Some(s.period),
                    priority: s.priority,
                    policy: s.policy,
                    core: s.core,
                    members: vec![leaf.name.clone()],
                });
                name
            }
            ExecutionMode::NonPeriodic {
                priority,
                policy,
                core,
            } => {
                let name = unique_name(&node.executors, format!("thread-{}", leaf.name));
                node.executors.push(ExecutorPlan {
                    name: name.clone(),
                    kind: ExecutorKind::Thread,
                    period: None,
                    priority,
                    policy,
                    core,
                    members: vec![leaf.name.clone()],
                });
                name
            }
            ExecutionMode::Passive => {
                node.passive.push(leaf.name.clone());
                continue;
            }
        };
        executor_of[li] = Some(name);
    }

    // Component instances.
    let components: Vec<ComponentInstance> = asm
        .leaves
        .iter()
        .zip(executor_of)
        .map(|(leaf, executor)| {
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
                        kind: port.kind(),
                        direction: port.direction(),
                        data_type: port.data_type().cloned(),
                        service_type: match port {
                            PortRef::Service(s) => Some(s.type_name.clone()),
                            _ => None,
                        },
                        service_profile: match port {
                            PortRef::Service(s) => s.reference_path.clone(),
                            _ => None,
                        },
                        queue: port.queue(),
                    })
                    .collect(),
                cris_device: leaf.cris_device.clone().or_else(|| p.cris_device.clone()),
            }
        })
        .collect();

    // Connections.
    let mut connections = Vec::new();
    for c in &asm.connections {
        let s = &asm.leaves[c.source.0];
        let t = &asm.leaves[c.target.0];
        let same_node = s.node == t.node;
        let host_of = |id: &str| nodes.iter().find(|n| n.spec.id == id).map(|n| &n.spec);
        let same_host = match (host_of(&s.node), host_of(&t.node)) {
            (Some(a), Some(b)) => same_host(a, b),
            _ => true,
        };
        let transport = match c.transport {
            Transport::Auto if same_host => Transport::Shm,
            Transport::Auto => Transport::Zenoh,
            Transport::Shm if !same_host => {
                diags.error(
                    &c.loc,
                    "port_connection",
                    format!(
                        "transport shm needs both ends on one host, but {} runs on node '{}' and {} on node '{}' of another host",
                        s.name, s.node, t.name, t.node
                    ),
                );
                Transport::Shm
            }
            other => other,
        };
        connections.push(ConnectionPlan {
            kind: c.kind,
            source: PortAddress {
                component: s.name.clone(),
                port: c.source.1.clone(),
            },
            target: PortAddress {
                component: t.name.clone(),
                port: c.target.1.clone(),
            },
            type_name: c.type_name.clone(),
            queue: c.queue,
            transport,
            same_node,
            same_host,
        });
    }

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

fn unique_name(existing: &[ExecutorPlan], base: String) -> String {
    if !existing.iter().any(|e| e.name == base) {
        return base;
    }
    (2..)
        .map(|i| format!("{base}-{i}"))
        .find(|n| !existing.iter().any(|e| e.name == *n))
        .unwrap_or(base)
}

fn fmt_core(c: CoreSelection) -> String {
    match c {
        CoreSelection::Auto => "core auto".into(),
        CoreSelection::Pinned(n) => format!("core {n}"),
        CoreSelection::Unpinned => "unpinned".into(),
    }
}

fn fmt_sched(policy: SchedPolicy, priority: u8) -> String {
    match policy {
        SchedPolicy::Other => "SCHED_OTHER".into(),
        p => format!("{p} priority {priority}"),
    }
}

impl fmt::Display for Plan {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let kind = match self.kind {
            ProfileKind::Composite => "composite",
            _ => "application",
        };
        let executors: usize = self.nodes.iter().map(|n| n.executors.len()).sum();
        writeln!(f, "{kind} '{}' ({})", self.name, self.source.display())?;
        writeln!(
            f,
            "{} component{} on {} node{}, {} executor{}, {} connection{}",
            self.components.len(),
            plural(self.components.len()),
            self.nodes.len(),
            plural(self.nodes.len()),
            executors,
            plural(executors),
            self.connections.len(),
            plural(self.connections.len())
        )?;
        for node in &self.nodes {
            let host = node.spec.host.as_deref().unwrap_or("this host");
            let restart = match node.spec.restart {
                RestartPolicy::Never => "restart never".to_string(),
                RestartPolicy::OnFailure => format!(
                    "restart on-failure, at most {} times, backoff {}",
                    node.spec.max_restarts,
                    fmt_duration(node.spec.backoff)
                ),
            };
            writeln!(f)?;
            writeln!(f, "node {} ({host}; {restart})", node.id())?;
            for e in &node.executors {
                let what = match (e.kind, e.period) {
                    (ExecutorKind::Periodic, Some(p)) => format!("every {}", fmt_duration(p)),
                    (ExecutorKind::PeriodicExclusive, Some(p)) => {
                        format!("every {}, exclusive", fmt_duration(p))
                    }
                    _ => "own thread, non-periodic".to_string(),
                };
                writeln!(
                    f,
                    "  executor {}: {what}, {}, {}",
                    e.name,
                    fmt_sched(e.policy, e.priority),
                    fmt_core(e.core)
                )?;
                for m in &e.members {
                    if let Some(c) = self.component(m) {
                        writeln!(f, "    {}", member_line(c))?;
                    }
                }
            }
            if !node.passive.is_empty() {
                writeln!(f, "  passive (port service thread):")?;
                for m in &node.passive {
                    if let Some(c) = self.component(m) {
                        writeln!(f, "    {}", member_line(c))?;
                    }
                }
            }
        }
        writeln!(f)?;
        if self.connections.is_empty() {
            write!(f, "no connections")?;
            return Ok(());
        }
        write!(f, "connections")?;
        let width = self
            .connections
            .iter()
            .map(|c| c.source.to_string().len() + c.target.to_string().len() + 4)
            .max()
            .unwrap_or(0);
        for c in &self.connections {
            let arrow = format!("{} -> {}", c.source, c.target);
            let mut detail = vec![c.type_name.clone()];
            if let Some(q) = c.queue {
                detail.push(q.to_string());
            }
            detail.push(c.transport.to_string());
            detail.push(
                if c.same_node {
                    "same node"
                } else if c.same_host {
                    "across nodes"
                } else {
                    "across hosts"
                }
                .to_string(),
            );
            write!(
                f,
                "\n  {:<7} {arrow:<width$}  [{}]",
                c.kind.as_str(),
                detail.join(", ")
            )?;
        }
        Ok(())
    }
}

fn member_line(c: &ComponentInstance) -> String {
    let mut s = c.name.clone();
    let mut extra: Vec<String> = Vec::new();
    if c.implementation != c.name {
        extra.push(format!("implementation {}", c.implementation));
    }
    if let ExecutionMode::Periodic(p) = c.execution {
        if let Some(d) = p.deadline {
            extra.push(format!("deadline {}", fmt_duration(d)));
        }
        if let Some(b) = p.budget {
            extra.push(format!("budget {}", fmt_duration(b)));
        }
        if p.on_overrun != rt_executor::spec::MigrationPolicy::Migrate {
            extra.push(format!("on overrun {:?}", p.on_overrun).to_lowercase());
        }
    }
    if let Some(d) = &c.cris_device {
        extra.push(format!("device {d}"));
    }
    if !extra.is_empty() {
        s.push_str(&format!(" ({})", extra.join(", ")));
    }
    s
}
