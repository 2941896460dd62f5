//! Declarations: the ports a component declares (from its profile, or in code), their kind,
//! direction and input policy.

use serde::{Deserialize, Serialize};

use super::payload::PayloadType;

/// The kind of a port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum PortKind {
    /// Data port: values flow from an output to inputs, read when the receiver wants.
    Data,
    /// Event port: values flow from an output to inputs, each handed to `on_event` at once.
    Event,
    /// Service port: method calls from a required port to a provided port.
    Service,
}

/// Direction of a data or event port, usage of a service port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum PortDirection {
    /// Data/event input.
    Input,
    /// Data/event output.
    Output,
    /// Service provided (server side).
    Provided,
    /// Service required (client side).
    Required,
}

/// How an input port buffers what arrives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum InputPolicy {
    /// A queue of `size` samples read oldest first; on overflow the oldest is dropped and counted.
    Fifo {
        /// Queue capacity (≥ 1).
        size: usize,
    },
    /// A queue of `size` samples read newest first; on overflow the oldest is dropped and counted.
    Lifo {
        /// Queue capacity (≥ 1).
        size: usize,
    },
    /// A latest-value buffer: a read returns the newest sample; older unread ones are overwritten
    /// (counted as overwritten, not as lost).
    Last,
}

impl Default for InputPolicy {
    fn default() -> Self {
        InputPolicy::Fifo { size: 16 }
    }
}

/// A data or event port as declared by its component.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PortDecl {
    /// Port name, unique within its component.
    pub name: String,
    /// Data or event (service ports use [`ServiceDecl`]).
    pub kind: PortKind,
    /// Input or output.
    pub direction: PortDirection,
    /// What it carries.
    pub payload: PayloadType,
    /// Input buffering (ignored for outputs).
    pub policy: InputPolicy,
    /// For slice payloads: the largest number of elements one sample may hold.
    pub max_len: usize,
}

/// One method of a service port type.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MethodDecl {
    /// Method name.
    pub name: String,
    /// Request payload (the method's parameters as one value).
    pub request: PayloadType,
    /// Response payload (`void` for none).
    pub response: PayloadType,
    /// OPRoS `call_type`: blocking (the caller waits) or non-blocking (the caller gets a handle).
    pub blocking: bool,
    /// For slice requests: the largest number of elements.
    pub max_len: usize,
}

/// A service port as declared by its component.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ServiceDecl {
    /// Port name.
    pub name: String,
    /// Service type name (`service_port_type/type_name`).
    pub service_type: String,
    /// Provided (server) or required (client).
    pub direction: PortDirection,
    /// The methods, in declaration order; the index is the wire method id.
    pub methods: Vec<MethodDecl>,
}

/// Every port a component declares (from its profile, or in code).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PortDecls {
    /// Data and event ports.
    pub ports: Vec<PortDecl>,
    /// Service ports.
    pub services: Vec<ServiceDecl>,
}

impl ServiceDecl {
    /// A service port declaration in code: `name` of `service_type`, direction set when opened.
    /// Add its methods with [`ServiceDecl::method`].
    pub fn new(name: &str, service_type: &str) -> ServiceDecl {
        ServiceDecl {
            name: name.to_string(),
            service_type: service_type.to_string(),
            direction: PortDirection::Provided,
            methods: Vec::new(),
        }
    }
}

impl PortDecls {
    /// The data/event port of that name.
    pub fn port(&self, name: &str) -> Option<&PortDecl> {
        self.ports.iter().find(|p| p.name == name)
    }

    /// The service port of that name.
    pub fn service(&self, name: &str) -> Option<&ServiceDecl> {
        self.services.iter().find(|p| p.name == name)
    }
}
