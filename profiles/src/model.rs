//! The typed model of the five OPRoS profile kinds: plain data, as read from the XML.
//!
//! Every value that a later check may complain about carries the [`Location`] it was read from.

use std::fmt;
use std::path::PathBuf;
use std::time::Duration;

use rt_executor::spec::{CoreSelection, ExecutionMode, MigrationPolicy, SchedPolicy};
use serde::{Deserialize, Serialize};

use crate::diag::Location;
use crate::types::TypeName;

/// Which of the five profile kinds a file holds (its root element).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ProfileKind {
    /// `component_profile`: an atomic component.
    Component,
    /// `composite_component_profile`: components wired together behind export ports.
    Composite,
    /// `service_port_type_profile`: the methods of a service port type.
    ServicePortType,
    /// `data_type`: struct definitions.
    DataType,
    /// `application_profile` (or OPRoS's later `package_profile`): a deployable application.
    Application,
}

impl ProfileKind {
    /// The root element name of this kind.
    pub fn root_element(self) -> &'static str {
        match self {
            ProfileKind::Component => "component_profile",
            ProfileKind::Composite => "composite_component_profile",
            ProfileKind::ServicePortType => "service_port_type_profile",
            ProfileKind::DataType => "data_type",
            ProfileKind::Application => "application_profile",
        }
    }

    /// The kind whose root element is `name`.
    pub fn from_root_element(name: &str) -> Option<ProfileKind> {
        Some(match name {
            "component_profile" => ProfileKind::Component,
            "composite_component_profile" => ProfileKind::Composite,
            "service_port_type_profile" => ProfileKind::ServicePortType,
            "data_type" | "data_type_profile" => ProfileKind::DataType,
            "application_profile" | "package_profile" => ProfileKind::Application,
            _ => return None,
        })
    }
}

impl fmt::Display for ProfileKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ProfileKind::Component => "component profile",
            ProfileKind::Composite => "composite component profile",
            ProfileKind::ServicePortType => "service port type profile",
            ProfileKind::DataType => "data type profile",
            ProfileKind::Application => "application profile",
        })
    }
}

/// A parsed profile of any kind.
// Built once per file on a cold path; boxing the large variants would only cost convenience.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Serialize)]
pub enum Profile {
    /// An atomic component.
    Component(ComponentProfile),
    /// A composite component.
    Composite(CompositeComponentProfile),
    /// A service port type.
    ServicePortType(ServicePortTypeProfile),
    /// Struct definitions.
    DataType(DataTypeProfile),
    /// An application.
    Application(ApplicationProfile),
}

impl Profile {
    /// The kind of this profile.
    pub fn kind(&self) -> ProfileKind {
        match self {
            Profile::Component(_) => ProfileKind::Component,
            Profile::Composite(_) => ProfileKind::Composite,
            Profile::ServicePortType(_) => ProfileKind::ServicePortType,
            Profile::DataType(_) => ProfileKind::DataType,
            Profile::Application(_) => ProfileKind::Application,
        }
    }

    /// The profile's name (`name`, the service `type_name`, or the first struct's name).
    pub fn name(&self) -> &str {
        match self {
            Profile::Component(p) => &p.name,
            Profile::Composite(p) => &p.name,
            Profile::ServicePortType(p) => &p.type_name,
            Profile::DataType(p) => p.structs.first().map(|s| s.name.as_str()).unwrap_or(""),
            Profile::Application(p) => &p.name,
        }
    }

    /// Where the root element is.
    pub fn location(&self) -> &Location {
        match self {
            Profile::Component(p) => &p.loc,
            Profile::Composite(p) => &p.loc,
            Profile::ServicePortType(p) => &p.loc,
            Profile::DataType(p) => &p.loc,
            Profile::Application(p) => &p.loc,
        }
    }
}

/// The kind of a port as a profile writes it (`port_type`, the `*_port` elements). The plan
/// speaks the port layer's [`rt_executor::port::PortKind`]; [`From`] maps it, once, at lowering.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum PortKind {
    /// `data_port`: typed values, queued at the input.
    Data,
    /// `event_port`: typed notifications that wake the receiver (`on_event`).
    Event,
    /// `service_port`: method calls, required by one side and provided by the other.
    Service,
}

impl PortKind {
    /// `data`, `event` or `service`, as in `port_connection@port_type`.
    pub fn as_str(self) -> &'static str {
        match self {
            PortKind::Data => "data",
            PortKind::Event => "event",
            PortKind::Service => "service",
        }
    }

    /// Parses `port_type` values: `data`, `event`, `service` (and OPRoS's `method`).
    pub fn parse(s: &str) -> Option<PortKind> {
        match s.trim().to_ascii_lowercase().as_str() {
            "data" => Some(PortKind::Data),
            "event" => Some(PortKind::Event),
            "service" | "method" => Some(PortKind::Service),
            _ => None,
        }
    }

    /// The element that declares a port of this kind.
    pub fn element(self) -> &'static str {
        match self {
            PortKind::Data => "data_port",
            PortKind::Event => "event_port",
            PortKind::Service => "service_port",
        }
    }
}

impl From<PortKind> for rt_executor::port::PortKind {
    fn from(k: PortKind) -> Self {
        match k {
            PortKind::Data => rt_executor::port::PortKind::Data,
            PortKind::Event => rt_executor::port::PortKind::Event,
            PortKind::Service => rt_executor::port::PortKind::Service,
        }
    }
}

impl From<PortDirection> for rt_executor::port::PortDirection {
    fn from(d: PortDirection) -> Self {
        match d {
            PortDirection::Input => rt_executor::port::PortDirection::Input,
            PortDirection::Output => rt_executor::port::PortDirection::Output,
            PortDirection::Provided => rt_executor::port::PortDirection::Provided,
            PortDirection::Required => rt_executor::port::PortDirection::Required,
        }
    }
}

impl fmt::Display for PortKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Which way a port points, as a profile writes it (`usage`, `port_dir`). The plan speaks the
/// port layer's [`rt_executor::port::PortDirection`]; [`From`] maps it, once, at lowering.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum PortDirection {
    /// Receives data or events.
    Input,
    /// Sends data or events.
    Output,
    /// Implements the methods of a service port type.
    Provided,
    /// Calls the methods of a service port type.
    Required,
}

impl PortDirection {
    /// `input`, `output`, `provided` or `required`.
    pub fn as_str(self) -> &'static str {
        match self {
            PortDirection::Input => "input",
            PortDirection::Output => "output",
            PortDirection::Provided => "provided",
            PortDirection::Required => "required",
        }
    }

    /// Parses the four `usage` / `port_dir` values (case-insensitive).
    pub fn parse(s: &str) -> Option<PortDirection> {
        match s.trim().to_ascii_lowercase().as_str() {
            "input" | "in" => Some(PortDirection::Input),
            "output" | "out" => Some(PortDirection::Output),
            "provided" => Some(PortDirection::Provided),
            "required" => Some(PortDirection::Required),
            _ => None,
        }
    }

    /// Whether this direction is valid for a port of `kind`.
    pub fn fits(self, kind: PortKind) -> bool {
        match kind {
            PortKind::Data | PortKind::Event => {
                matches!(self, PortDirection::Input | PortDirection::Output)
            }
            PortKind::Service => matches!(self, PortDirection::Provided | PortDirection::Required),
        }
    }
}

impl fmt::Display for PortDirection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How an input port queues what arrives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum QueuePolicy {
    /// Oldest first; when full, the oldest value is dropped (counted) to make room.
    Fifo,
    /// Newest first; when full, the oldest value is dropped (counted).
    Lifo,
    /// Only the latest value is kept.
    Last,
}

impl QueuePolicy {
    /// `FIFO`, `LIFO` or `LAST`.
    pub fn as_str(self) -> &'static str {
        match self {
            QueuePolicy::Fifo => "FIFO",
            QueuePolicy::Lifo => "LIFO",
            QueuePolicy::Last => "LAST",
        }
    }

    /// Parses `FIFO`, `LIFO`, `LAST` (case-insensitive; `OPROS_` prefix allowed).
    pub fn parse(s: &str) -> Option<QueuePolicy> {
        let t = s.trim().to_ascii_uppercase();
        let t = t.strip_prefix("OPROS_").unwrap_or(&t);
        match t {
            "FIFO" => Some(QueuePolicy::Fifo),
            "LIFO" => Some(QueuePolicy::Lifo),
            "LAST" => Some(QueuePolicy::Last),
            _ => None,
        }
    }
}

impl fmt::Display for QueuePolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Queue settings of an input port (or of a connection overriding them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct QueueSpec {
    /// How values are queued.
    pub policy: QueuePolicy,
    /// Capacity in values (1 for `LAST`).
    pub size: u32,
}

impl QueueSpec {
    /// Default of an input data port without queue settings: `LAST`, 1 (what the OPRoS samples'
    /// code used: `DataIn(OPROS_LAST, 1)`).
    pub const DATA_DEFAULT: QueueSpec = QueueSpec {
        policy: QueuePolicy::Last,
        size: 1,
    };
    /// Default of an input event port without queue settings: `FIFO`, 16 (events are not
    /// overwritten by default).
    pub const EVENT_DEFAULT: QueueSpec = QueueSpec {
        policy: QueuePolicy::Fifo,
        size: 16,
    };

    /// The queue settings of an input policy of the port layer (`LAST` holds 1).
    pub fn from_policy(policy: rt_executor::port::InputPolicy) -> QueueSpec {
        use rt_executor::port::InputPolicy;
        let size = |n: usize| u32::try_from(n).unwrap_or(u32::MAX);
        match policy {
            InputPolicy::Fifo { size: n } => QueueSpec {
                policy: QueuePolicy::Fifo,
                size: size(n),
            },
            InputPolicy::Lifo { size: n } => QueueSpec {
                policy: QueuePolicy::Lifo,
                size: size(n),
            },
            InputPolicy::Last => QueueSpec {
                policy: QueuePolicy::Last,
                size: 1,
            },
        }
    }

    /// The input policy the port layer applies (the plan's form; mapped once, at lowering).
    pub fn to_policy(self) -> rt_executor::port::InputPolicy {
        use rt_executor::port::InputPolicy;
        let size = (self.size as usize).max(1);
        match self.policy {
            QueuePolicy::Fifo => InputPolicy::Fifo { size },
            QueuePolicy::Lifo => InputPolicy::Lifo { size },
            QueuePolicy::Last => InputPolicy::Last,
        }
    }
}

impl fmt::Display for QueueSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} {}", self.policy, self.size)
    }
}

/// The OPRoS `execution_semantics/type` value as written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ExecutionType {
    /// `periodic` (shares an executor).
    Periodic,
    /// `periodic-shared`.
    PeriodicShared,
    /// `periodic-exclusive`: an executor of its own.
    PeriodicExclusive,
    /// `aperiodic`, `non-periodic`, `nonperiodic`: a thread of its own.
    Aperiodic,
    /// `passive`: runs only when called or triggered.
    Passive,
}

impl ExecutionType {
    /// Parses the OPRoS values (case-insensitive; `_` may stand for `-`).
    pub fn parse(s: &str) -> Option<ExecutionType> {
        match s.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "periodic" => Some(ExecutionType::Periodic),
            "periodic-shared" => Some(ExecutionType::PeriodicShared),
            "periodic-exclusive" => Some(ExecutionType::PeriodicExclusive),
            "aperiodic" | "non-periodic" | "nonperiodic" => Some(ExecutionType::Aperiodic),
            "passive" => Some(ExecutionType::Passive),
            _ => None,
        }
    }

    /// Whether a period is needed.
    pub fn is_periodic(self) -> bool {
        matches!(
            self,
            ExecutionType::Periodic
                | ExecutionType::PeriodicShared
                | ExecutionType::PeriodicExclusive
        )
    }
}

/// `execution_semantics` of a component: the raw values and the validated [`ExecutionMode`].
#[derive(Debug, Clone, Serialize)]
pub struct ExecutionSemantics {
    /// Where the element is.
    pub loc: Location,
    /// `type`.
    pub kind: ExecutionType,
    /// `period` in milliseconds as written (fractions allowed).
    pub period_ms: Option<f64>,
    /// `priority` as written.
    pub priority: Option<i64>,
    /// `policy` (`SCHED_FIFO`, `SCHED_RR`, `SCHED_OTHER`).
    pub policy: Option<SchedPolicy>,
    /// `instance_creation` / `creation_type` (`singleton`), kept for information.
    pub instance_creation: Option<String>,
    /// `lifecycle_type` (`start`), kept for information.
    pub lifecycle_type: Option<String>,
    /// Our `core`: a core number, `auto` or `none`.
    pub core: Option<CoreSelection>,
    /// Where `core` is written.
    pub core_loc: Option<Location>,
    /// Our `deadline` (ms).
    pub deadline: Option<Duration>,
    /// Our `budget` (ms).
    pub budget: Option<Duration>,
    /// Our `overrun_policy`.
    pub overrun_policy: Option<MigrationPolicy>,
    /// Our `spin_us`: spin-before-release (µs), at most half the period.
    #[serde(default)]
    pub spin: Option<Duration>,
    /// The mode these values lower into (see the crate docs for the defaults).
    pub mode: ExecutionMode,
}

/// A `properties/property`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Property {
    /// `@name`.
    pub name: String,
    /// `@type` as written (e.g. `string`, `int`), if given.
    pub type_name: Option<String>,
    /// The text of the element.
    pub value: String,
}

/// A `data_port`.
#[derive(Debug, Clone, Serialize)]
pub struct DataPort {
    /// Where the element is.
    pub loc: Location,
    /// `name`.
    pub name: String,
    /// `data_type`.
    pub data_type: TypeName,
    /// `usage`: input or output.
    pub usage: PortDirection,
    /// Queue of an input port (`policy` + `policy_param name="size"`, or `queueing_policy` +
    /// `queue_size`, or the default); `None` for outputs.
    pub queue: Option<QueueSpec>,
}

/// An `event_port`.
#[derive(Debug, Clone, Serialize)]
pub struct EventPort {
    /// Where the element is.
    pub loc: Location,
    /// `name`.
    pub name: String,
    /// `data_type`.
    pub data_type: TypeName,
    /// `usage`: input or output.
    pub usage: PortDirection,
    /// Queue of an input port; `None` for outputs.
    pub queue: Option<QueueSpec>,
}

/// A `service_port`.
#[derive(Debug, Clone, Serialize)]
pub struct ServicePort {
    /// Where the element is.
    pub loc: Location,
    /// `name`.
    pub name: String,
    /// `type`: the service port type name.
    pub type_name: String,
    /// `usage`: provided or required.
    pub usage: PortDirection,
    /// `reference` as written.
    pub reference: Option<String>,
    /// The referenced service port type profile, resolved against the component's directory.
    pub reference_path: Option<PathBuf>,
}

/// Any port of a component, by reference.
#[derive(Debug, Clone, Copy)]
pub enum PortRef<'a> {
    /// A data port.
    Data(&'a DataPort),
    /// An event port.
    Event(&'a EventPort),
    /// A service port.
    Service(&'a ServicePort),
}

impl<'a> PortRef<'a> {
    /// The port's name.
    pub fn name(&self) -> &'a str {
        match self {
            PortRef::Data(p) => &p.name,
            PortRef::Event(p) => &p.name,
            PortRef::Service(p) => &p.name,
        }
    }

    /// The port's kind.
    pub fn kind(&self) -> PortKind {
        match self {
            PortRef::Data(_) => PortKind::Data,
            PortRef::Event(_) => PortKind::Event,
            PortRef::Service(_) => PortKind::Service,
        }
    }

    /// The port's direction.
    pub fn direction(&self) -> PortDirection {
        match self {
            PortRef::Data(p) => p.usage,
            PortRef::Event(p) => p.usage,
            PortRef::Service(p) => p.usage,
        }
    }

    /// The payload type of a data or event port.
    pub fn data_type(&self) -> Option<&'a TypeName> {
        match self {
            PortRef::Data(p) => Some(&p.data_type),
            PortRef::Event(p) => Some(&p.data_type),
            PortRef::Service(_) => None,
        }
    }

    /// The queue of an input data or event port.
    pub fn queue(&self) -> Option<QueueSpec> {
        match self {
            PortRef::Data(p) => p.queue,
            PortRef::Event(p) => p.queue,
            PortRef::Service(_) => None,
        }
    }

    /// Where the port is declared.
    pub fn location(&self) -> &'a Location {
        match self {
            PortRef::Data(p) => &p.loc,
            PortRef::Event(p) => &p.loc,
            PortRef::Service(p) => &p.loc,
        }
    }
}

/// A variable of OPRoS's `exports/var` (monitoring); kept, not used.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExportedVar {
    /// `@name`.
    pub name: String,
    /// `@type`.
    pub type_name: String,
}

/// A `component_profile`.
#[derive(Debug, Clone, Serialize)]
pub struct ComponentProfile {
    /// Where the root element is.
    pub loc: Location,
    /// `name`.
    pub name: String,
    /// `description`.
    pub description: String,
    /// Our `implementation`: the registered Rust component type (defaults to `name`).
    pub implementation: String,
    /// `execution_semantics`.
    pub execution: ExecutionSemantics,
    /// `properties/property`.
    pub properties: Vec<Property>,
    /// `ports/data_port`.
    pub data_ports: Vec<DataPort>,
    /// `ports/event_port`.
    pub event_ports: Vec<EventPort>,
    /// `ports/service_port`.
    pub service_ports: Vec<ServicePort>,
    /// `data_type_list/reference`, resolved against the component's directory.
    pub data_type_refs: Vec<PathBuf>,
    /// Our `cris_device`: the robot device this component drives, e.g. `sim` or
    /// `create2:serial:/dev/ttyUSB0@115200`.
    pub cris_device: Option<String>,
    /// Where `cris_device` is written.
    pub cris_device_loc: Option<Location>,
    /// OPRoS `exports/var` (monitoring variables), kept for information.
    pub exported_vars: Vec<ExportedVar>,
}

impl ComponentProfile {
    /// Every port, in the order data, event, service (each in declaration order).
    pub fn ports(&self) -> impl Iterator<Item = PortRef<'_>> {
        self.data_ports
            .iter()
            .map(PortRef::Data)
            .chain(self.event_ports.iter().map(PortRef::Event))
            .chain(self.service_ports.iter().map(PortRef::Service))
    }

    /// The port of `kind` named `name`.
    pub fn port(&self, kind: PortKind, name: &str) -> Option<PortRef<'_>> {
        self.ports().find(|p| p.kind() == kind && p.name() == name)
    }
}

/// A service method's parameter (`param`).
#[derive(Debug, Clone, Serialize)]
pub struct Param {
    /// `@index`.
    pub index: u32,
    /// `type`.
    pub type_name: TypeName,
    /// `name`.
    pub name: String,
}

/// Whether a call waits for the provider.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum CallType {
    /// The caller waits for the result (the default).
    Blocking,
    /// The call is queued and returns at once; no return value.
    NonBlocking,
}

/// A `method` of a service port type.
#[derive(Debug, Clone, Serialize)]
pub struct Method {
    /// Where the element is.
    pub loc: Location,
    /// `@name`.
    pub name: String,
    /// `@return_type` (`void` becomes `()`).
    pub return_type: TypeName,
    /// `@call_type`.
    pub call_type: CallType,
    /// `param`, sorted by index.
    pub params: Vec<Param>,
}

/// A `service_port_type_profile`.
#[derive(Debug, Clone, Serialize)]
pub struct ServicePortTypeProfile {
    /// Where the root element is.
    pub loc: Location,
    /// `service_port_type/type_name`.
    pub type_name: String,
    /// `service_port_type/method`.
    pub methods: Vec<Method>,
}

impl ServicePortTypeProfile {
    /// The signature of every method (name, canonical return and parameter types), for
    /// comparing two profiles of the same type name.
    pub fn signature(&self) -> Vec<(String, String, CallType, Vec<String>)> {
        self.methods
            .iter()
            .map(|m| {
                (
                    m.name.clone(),
                    m.return_type.canonical.clone(),
                    m.call_type,
                    m.params
                        .iter()
                        .map(|p| p.type_name.canonical.clone())
                        .collect(),
                )
            })
            .collect()
    }
}

/// An `item` of a struct.
#[derive(Debug, Clone, Serialize)]
pub struct StructItem {
    /// Where the element is.
    pub loc: Location,
    /// The item's name (the element's text).
    pub name: String,
    /// `@type`.
    pub type_name: TypeName,
    /// `@default`, if given.
    pub default: Option<String>,
}

/// A `struct` of a data type profile.
#[derive(Debug, Clone, Serialize)]
pub struct StructDef {
    /// Where the element is.
    pub loc: Location,
    /// `@name`.
    pub name: String,
    /// `item`.
    pub items: Vec<StructItem>,
}

/// A `data_type` profile.
#[derive(Debug, Clone, Serialize)]
pub struct DataTypeProfile {
    /// Where the root element is.
    pub loc: Location,
    /// `struct`.
    pub structs: Vec<StructDef>,
}

/// A `subcomponents/subcomponent` of an application or composite.
#[derive(Debug, Clone, Serialize)]
pub struct Subcomponent {
    /// Where the element is.
    pub loc: Location,
    /// `name`: the instance name.
    pub name: String,
    /// `node_id`: the node the instance runs on.
    pub node_id: Option<String>,
    /// `reference` as written.
    pub reference: String,
    /// Where `reference` is on the page.
    pub reference_loc: Location,
    /// `reference` resolved against the referring file's directory.
    pub reference_path: PathBuf,
    /// Our `cris_device` override for this instance.
    pub cris_device: Option<String>,
    /// Where the override is written.
    pub cris_device_loc: Option<Location>,
}

/// One end of a `port_connection`.
#[derive(Debug, Clone, Serialize)]
pub struct Endpoint {
    /// Where the `source`/`target` element is.
    pub loc: Location,
    /// `@component_name`.
    pub component_name: String,
    /// `@port_name`.
    pub port_name: String,
}

impl fmt::Display for Endpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.component_name, self.port_name)
    }
}

/// Which way a connection's data should travel, as the profile asks (our `<transport>` element of
/// a `port_connection`). The plan resolves it into a [`crate::plan::Route`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub enum RoutePreference {
    /// Shared memory (iceoryx2) on one host, Zenoh between hosts (the default).
    #[default]
    Auto,
    /// Shared memory; both ends must be on one host.
    Shm,
    /// Zenoh, even on one host.
    Zenoh,
}

impl RoutePreference {
    /// `auto`, `shm` or `zenoh`.
    pub fn as_str(self) -> &'static str {
        match self {
            RoutePreference::Auto => "auto",
            RoutePreference::Shm => "shm",
            RoutePreference::Zenoh => "zenoh",
        }
    }

    /// Parses `auto`, `shm` (or `iceoryx2`), `zenoh` (case-insensitive).
    pub fn parse(s: &str) -> Option<RoutePreference> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" => Some(RoutePreference::Auto),
            "shm" | "iceoryx2" => Some(RoutePreference::Shm),
            "zenoh" => Some(RoutePreference::Zenoh),
            _ => None,
        }
    }
}

impl fmt::Display for RoutePreference {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A `port_connection`.
#[derive(Debug, Clone, Serialize)]
pub struct PortConnection {
    /// Where the element is.
    pub loc: Location,
    /// `@port_type`.
    pub port_type: PortKind,
    /// `source`.
    pub source: Endpoint,
    /// `target`.
    pub target: Endpoint,
    /// Our `queue_size` override.
    pub queue_size: Option<u32>,
    /// Our `policy` override.
    pub policy: Option<QueuePolicy>,
    /// Our `transport`: the route the connection should take.
    pub route: RoutePreference,
}

/// An `export_ports/export_port` of a composite.
#[derive(Debug, Clone, Serialize)]
pub struct ExportPort {
    /// Where the element is.
    pub loc: Location,
    /// `component_name`: the inner subcomponent.
    pub component_name: String,
    /// `port_name`: the inner port.
    pub port_name: String,
    /// `port_type`.
    pub port_type: PortKind,
    /// `port_dir`, if given (it must match the inner port's direction).
    pub port_dir: Option<PortDirection>,
    /// `export_port_name`: the name seen from outside (defaults to `port_name`).
    pub export_port_name: String,
}

/// A `composite_component_profile`.
#[derive(Debug, Clone, Serialize)]
pub struct CompositeComponentProfile {
    /// Where the root element is.
    pub loc: Location,
    /// `name`.
    pub name: String,
    /// `description`.
    pub description: String,
    /// `subcomponents/subcomponent`.
    pub subcomponents: Vec<Subcomponent>,
    /// `export_ports/export_port`.
    pub export_ports: Vec<ExportPort>,
    /// `port_connections/port_connection` between the subcomponents.
    pub port_connections: Vec<PortConnection>,
}

/// What the supervisor does when a node's engine process dies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub enum RestartPolicy {
    /// Leave it dead (the run goes on without it and the report says so).
    Never,
    /// Restart it after a backoff, up to `max_restarts` times (the default).
    #[default]
    OnFailure,
}

impl RestartPolicy {
    /// Parses `never`, `on-failure` (or `on_failure`).
    pub fn parse(s: &str) -> Option<RestartPolicy> {
        match s.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "never" | "no" => Some(RestartPolicy::Never),
            "on-failure" => Some(RestartPolicy::OnFailure),
            _ => None,
        }
    }

    /// `never` or `on-failure`.
    pub fn as_str(self) -> &'static str {
        match self {
            RestartPolicy::Never => "never",
            RestartPolicy::OnFailure => "on-failure",
        }
    }
}

/// Our `nodes/node` of an application: placement and supervision of one engine process.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NodeSpec {
    /// `id`: the `node_id` subcomponents use.
    pub id: String,
    /// `host`: where the node runs; `None` = this host.
    pub host: Option<String>,
    /// `restart`.
    pub restart: RestartPolicy,
    /// `max_restarts` (default 3).
    pub max_restarts: u32,
    /// `backoff_ms`: wait before a restart (default 200 ms).
    pub backoff: Duration,
}

impl NodeSpec {
    /// Default `max_restarts`.
    pub const DEFAULT_MAX_RESTARTS: u32 = 3;
    /// Default `backoff_ms`.
    pub const DEFAULT_BACKOFF: Duration = Duration::from_millis(200);

    /// A node with default supervision on this host.
    pub fn new(id: impl Into<String>) -> Self {
        NodeSpec {
            id: id.into(),
            host: None,
            restart: RestartPolicy::OnFailure,
            max_restarts: Self::DEFAULT_MAX_RESTARTS,
            backoff: Self::DEFAULT_BACKOFF,
        }
    }
}

/// A declared node with its location.
#[derive(Debug, Clone, Serialize)]
pub struct NodeDecl {
    /// Where the element is.
    pub loc: Location,
    /// The node.
    pub spec: NodeSpec,
}

/// An `application_profile`.
#[derive(Debug, Clone, Serialize)]
pub struct ApplicationProfile {
    /// Where the root element is.
    pub loc: Location,
    /// `name`.
    pub name: String,
    /// `description`.
    pub description: String,
    /// Our `nodes/node`.
    pub nodes: Vec<NodeDecl>,
    /// `subcomponents/subcomponent`.
    pub subcomponents: Vec<Subcomponent>,
    /// `port_connections/port_connection`.
    pub port_connections: Vec<PortConnection>,
}
