//! The deployment plan: what will run where, lowered from a checked application.
//!
//! A plan carries everything an engine process needs and nothing it would have to read again:
//! nodes and their executors, every component instance with its execution, properties and
//! ports, service methods lowered from their service port type profiles (names, request and
//! response types by canonical name, call type), payload types by canonical name, queue
//! policies, and every connection with the route it takes. Port kinds, directions and input
//! policies are the port layer's own ([`rt_executor::port`]); the profile vocabulary is mapped
//! onto them once, here. The paths it keeps (`source`, `ComponentInstance::profile`) say where
//! things came from; nothing reads them again.
//!
//! A plan serialises with serde (`opros check --json` prints it, `opros run` hands it to the
//! engine processes as JSON) and reads back equal.

mod lower;
mod show;

use std::fmt;
use std::path::PathBuf;
use std::time::Duration;

use rt_executor::port::{InputPolicy, PortDirection, PortKind};
use rt_executor::spec::{CoreSelection, ExecutionMode, SchedPolicy};
use serde::{Deserialize, Serialize};

use crate::check::CompositeInstance;
use crate::diag::Location;
use crate::model::{CallType, NodeSpec, Property};
use crate::types::TypeName;

pub(crate) use lower::lower;

/// What will run: nodes, their executors, the component instances and the connections.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The application's (or composite's) name.
    pub name: String,
    /// `Application`, or `Composite` when a composite was checked on its own.
    pub kind: crate::model::ProfileKind,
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
    /// The methods of a service port, in the order of its service port type profile (the index
    /// is the method's id on the wire); empty when the port references no profile.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub methods: Vec<MethodPlan>,
    /// Queue of an input data or event port (the port's own; a connection may override it, see
    /// [`ConnectionPlan::queue`]). Serialised as `{"policy": "Fifo", "size": 16}`.
    #[serde(with = "queue_json")]
    pub queue: Option<InputPolicy>,
    /// Where the port is declared in its component profile.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub location: Option<Location>,
}

/// One method of a service port, lowered from its service port type profile.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MethodPlan {
    /// The method's name.
    pub name: String,
    /// Canonical name of the request payload: the type of the one parameter, `void` without
    /// parameters, or `<service type>.<method>` for several (a struct the implementation
    /// registers under that name).
    pub request: String,
    /// Canonical name of the response payload (`void` for none).
    pub response: String,
    /// Whether the caller waits for the result.
    pub call_type: CallType,
    /// The largest number of elements of a slice request. Profiles have no field for it, so it
    /// is 1 and the code that opens the port sets its own (`ServiceMethod::MAX_LEN`).
    pub max_len: usize,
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
    /// The component profile file (where it came from; not read again).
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
    /// Where its settings are written (for the checks made after lowering).
    #[serde(default)]
    pub origin: Origin,
}

/// Where an instance's settings are written in the profiles, so that the checks made after
/// lowering (against the host binary's registrations, the host's cores, the port layer's
/// names) name a file, line and column like every other diagnostic.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Origin {
    /// The `subcomponent` element that placed the instance.
    pub subcomponent: Option<Location>,
    /// The component profile's root element.
    pub profile: Option<Location>,
    /// Its `core`, when one is written.
    pub core: Option<Location>,
    /// Its `cris_device` (the subcomponent's override, else the component profile's).
    pub cris_device: Option<Location>,
}

impl Origin {
    /// The most precise of `what` (if written), else the subcomponent, else the profile.
    pub fn at<'a>(&'a self, what: Option<&'a Location>) -> Option<&'a Location> {
        what.or(self.subcomponent.as_ref())
            .or(self.profile.as_ref())
    }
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

/// The way a connection's data travels, resolved from the profile's
/// [`RoutePreference`](crate::model::RoutePreference) and the placement of its ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Route {
    /// Shared memory (iceoryx2): both ends on one host.
    Shm,
    /// Zenoh: between hosts, or when the profile asks for it.
    Zenoh,
    /// In-process: both ends on one node, so in one engine process (`auto` on one node).
    Local,
}

impl Route {
    /// `shm`, `zenoh` or `local`.
    pub fn as_str(self) -> &'static str {
        match self {
            Route::Shm => "shm",
            Route::Zenoh => "zenoh",
            Route::Local => "local",
        }
    }
}

impl fmt::Display for Route {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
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
    /// port's settings. Serialised as `{"policy": "Fifo", "size": 16}`.
    #[serde(with = "queue_json")]
    pub queue: Option<InputPolicy>,
    /// The route it takes: `Shm` on one host, `Zenoh` between hosts (or when asked).
    pub route: Route,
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

/// An input policy in the words of a profile: `FIFO 16`, `LIFO 4`, `LAST 1`.
pub(crate) fn fmt_queue(policy: InputPolicy) -> String {
    crate::model::QueueSpec::from_policy(policy).to_string()
}

/// `Option<InputPolicy>` as the profile's queue settings (`{"policy": "Fifo", "size": 16}` or
/// `null`), the form plans have always been written in.
mod queue_json {
    use rt_executor::port::InputPolicy;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    use crate::model::QueueSpec;

    pub(super) fn serialize<S: Serializer>(
        q: &Option<InputPolicy>,
        s: S,
    ) -> Result<S::Ok, S::Error> {
        q.map(QueueSpec::from_policy).serialize(s)
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(
        d: D,
    ) -> Result<Option<InputPolicy>, D::Error> {
        Ok(Option::<QueueSpec>::deserialize(d)?.map(QueueSpec::to_policy))
    }
}
