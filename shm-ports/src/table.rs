//! The application's connection table, and what every backend derives from it.
//!
//! Nothing here knows iceoryx2 or Zenoh: both backends read the same table. The table is the same
//! in every process of an application run, so every process derives the same sizes for a
//! connection, whichever process opens its side first.

use std::collections::{BTreeMap, BTreeSet};

use rt_executor::port::{InputPolicy, PortDecl, PortDecls, PortKind, ServiceDecl};

/// One end of a connection: a port of a component instance.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Endpoint {
    /// Component instance name.
    pub component: String,
    /// Port name.
    pub port: String,
}

impl Endpoint {
    /// `component.port`.
    pub fn new(component: &str, port: &str) -> Self {
        Endpoint {
            component: component.to_string(),
            port: port.to_string(),
        }
    }
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{}", self.component, self.port)
    }
}

/// The way a connection's samples, events and calls take: which backend carries it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[non_exhaustive]
pub enum Route {
    /// iceoryx2 shared memory: both ends on one host (the default).
    #[default]
    Shm,
    /// Zenoh: the ends may be on different hosts (needs the `remote` feature).
    Zenoh,
    /// In-process: both ends are components of one engine process ([`crate::LocalPorts`]).
    Local,
}

impl std::fmt::Display for Route {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Route::Shm => "shm",
            Route::Zenoh => "zenoh",
            Route::Local => "local",
        })
    }
}

/// One connection of the application (an OPRoS `port_connection`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Connection {
    /// Data, event or service.
    pub kind: PortKind,
    /// Data/event: the output. Service: the required port (the caller).
    pub from: Endpoint,
    /// Data/event: the input. Service: the provided port (the callee).
    pub to: Endpoint,
    /// Replaces the input's declared policy (data/event only).
    pub queue: Option<InputPolicy>,
    /// The backend that carries it (read by `RoutedPorts`; a single backend carries every
    /// connection it is given).
    pub route: Route,
}

impl Connection {
    /// A data connection `from` (output) → `to` (input).
    pub fn data(from: (&str, &str), to: (&str, &str)) -> Self {
        Connection {
            kind: PortKind::Data,
            from: Endpoint::new(from.0, from.1),
            to: Endpoint::new(to.0, to.1),
            queue: None,
            route: Route::Shm,
        }
    }

    /// An event connection `from` (output) → `to` (input).
    pub fn event(from: (&str, &str), to: (&str, &str)) -> Self {
        Connection {
            kind: PortKind::Event,
            ..Connection::data(from, to)
        }
    }

    /// A service connection from the required port `from` to the provided port `to`.
    pub fn service(from: (&str, &str), to: (&str, &str)) -> Self {
        Connection {
            kind: PortKind::Service,
            ..Connection::data(from, to)
        }
    }

    /// With a queue override for the input.
    pub fn with_queue(mut self, policy: InputPolicy) -> Self {
        self.queue = Some(policy);
        self
    }

    /// Carried by `route` (default: shared memory).
    pub fn over(mut self, route: Route) -> Self {
        self.route = route;
        self
    }
}

impl std::fmt::Display for Connection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:?} {} -> {} ({})",
            self.kind, self.from, self.to, self.route
        )
    }
}

/// What a backend's builder collects (connections and declarations), checked into a
/// [`ConnectionTable`] when it creates the backend.
#[derive(Debug, Clone, Default)]
pub(crate) struct TableInput {
    connections: Vec<Connection>,
    decls: BTreeMap<String, PortDecls>,
}

impl TableInput {
    pub(crate) fn connections(&mut self, connections: impl IntoIterator<Item = Connection>) {
        self.connections.extend(connections);
    }

    pub(crate) fn declarations(&mut self, component: &str, decls: PortDecls) {
        self.decls.insert(component.to_string(), decls);
    }

    pub(crate) fn check(self) -> Result<ConnectionTable, TableError> {
        ConnectionTable::new(self.connections, self.decls)
    }
}

/// The connection table is inconsistent.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TableError {
    /// A connection joins a port to itself.
    #[error("connection {index}: {endpoint} is connected to itself")]
    SelfLoop {
        /// Position in the table.
        index: usize,
        /// The port.
        endpoint: Endpoint,
    },
    /// One port appears in connections of different kinds.
    #[error("port {endpoint} is used as a {first:?} port and as a {second:?} port")]
    MixedKinds {
        /// The port.
        endpoint: Endpoint,
        /// Kind of its first connection.
        first: PortKind,
        /// Kind of a later connection.
        second: PortKind,
    },
    /// A required port is connected to more than one provided port.
    #[error(
        "required port {required} is connected to {first} and to {second}; a required port connects to exactly one provided port"
    )]
    RequiredTwice {
        /// The required port.
        required: Endpoint,
        /// First provided port.
        first: Box<Endpoint>,
        /// Second provided port.
        second: Box<Endpoint>,
    },
    /// Two connections to one input give different queue overrides.
    #[error("input {input}: its connections give different queues ({first:?} and {second:?})")]
    QueueConflict {
        /// The input.
        input: Endpoint,
        /// One override.
        first: InputPolicy,
        /// The other.
        second: InputPolicy,
    },
    /// A queue of size 0, or above the largest a port accepts ([`MAX_QUEUE_SIZE`]).
    #[error("input {input}: queue size {size} is outside 1..={max}{hint}")]
    QueueSize {
        /// The input.
        input: Endpoint,
        /// Requested size.
        size: usize,
        /// Largest size a port accepts.
        max: usize,
        /// Why.
        hint: &'static str,
    },
    /// A port's name cannot be used in a service name (empty, or containing `/`).
    #[error("port {endpoint}: component and port names must be non-empty and contain no '/'")]
    BadName {
        /// The port.
        endpoint: Endpoint,
    },
}

/// Largest queue an input may have. An unbounded FIFO (OPRoS `UFIFO`) has no place in a
/// realtime port: every queued sample is preallocated shared memory (and `mlockall` faults it in),
/// so a huge size is rejected at connect time rather than silently bounded.
pub const MAX_QUEUE_SIZE: usize = 1024;

pub(crate) const UFIFO_HINT: &str =
    "; an unbounded FIFO (UFIFO) is not realtime: give the input a bounded FIFO";

/// Checks a policy's size.
pub(crate) fn check_policy(input: &Endpoint, policy: InputPolicy) -> Result<(), TableError> {
    let size = match policy {
        InputPolicy::Fifo { size } | InputPolicy::Lifo { size } => size,
        InputPolicy::Last => 1,
    };
    if size == 0 || size > MAX_QUEUE_SIZE {
        return Err(TableError::QueueSize {
            input: input.clone(),
            size,
            max: MAX_QUEUE_SIZE,
            hint: if size > MAX_QUEUE_SIZE {
                UFIFO_HINT
            } else {
                ""
            },
        });
    }
    Ok(())
}

/// The queue of one input, per connected output.
pub(crate) fn queue_len(policy: InputPolicy) -> usize {
    match policy {
        InputPolicy::Fifo { size } | InputPolicy::Lifo { size } => size,
        InputPolicy::Last => 1,
    }
}

/// The checked table with its indexes.
#[derive(Debug, Clone, Default)]
pub struct ConnectionTable {
    connections: Vec<Connection>,
    /// Declarations known for components of other processes (and this one).
    decls: BTreeMap<String, PortDecls>,
    kinds: BTreeMap<Endpoint, PortKind>,
    /// output → inputs (data and event).
    outputs: BTreeMap<Endpoint, Vec<Endpoint>>,
    /// input → outputs (data and event).
    inputs: BTreeMap<Endpoint, Vec<Endpoint>>,
    /// input → queue override.
    overrides: BTreeMap<Endpoint, InputPolicy>,
    /// required → provided.
    required: BTreeMap<Endpoint, Endpoint>,
    /// provided → required ports (sorted: the index is the caller's id on the wire).
    provided: BTreeMap<Endpoint, Vec<Endpoint>>,
}

impl ConnectionTable {
    /// Checks and indexes `connections`; `decls` are the declarations of the components that are
    /// known (all of the application, ideally: they size the services of remote inputs).
    pub fn new(
        connections: Vec<Connection>,
        decls: BTreeMap<String, PortDecls>,
    ) -> Result<Self, TableError> {
        let mut t = ConnectionTable {
            decls,
            ..ConnectionTable::default()
        };
        for (index, c) in connections.iter().enumerate() {
            for e in [&c.from, &c.to] {
                if e.component.is_empty()
                    || e.port.is_empty()
                    || e.component.contains('/')
                    || e.port.contains('/')
                {
                    return Err(TableError::BadName {
                        endpoint: e.clone(),
                    });
                }
            }
            if c.from == c.to {
                return Err(TableError::SelfLoop {
                    index,
                    endpoint: c.from.clone(),
                });
            }
            for e in [&c.from, &c.to] {
                match t.kinds.get(e) {
                    Some(&k) if k != c.kind => {
                        return Err(TableError::MixedKinds {
                            endpoint: e.clone(),
                            first: k,
                            second: c.kind,
                        });
                    }
                    _ => {
                        t.kinds.insert(e.clone(), c.kind);
                    }
                }
            }
            match c.kind {
                PortKind::Data | PortKind::Event => {
                    let outs = t.outputs.entry(c.from.clone()).or_default();
                    if outs.contains(&c.to) {
                        continue; // a repeated connection is the same connection
                    }
                    outs.push(c.to.clone());
                    t.inputs
                        .entry(c.to.clone())
                        .or_default()
                        .push(c.from.clone());
                    if let Some(q) = c.queue {
                        check_policy(&c.to, q)?;
                        match t.overrides.get(&c.to) {
                            Some(&prev) if prev != q => {
                                return Err(TableError::QueueConflict {
                                    input: c.to.clone(),
                                    first: prev,
                                    second: q,
                                });
                            }
                            _ => {
                                t.overrides.insert(c.to.clone(), q);
                            }
                        }
                    }
                }
                PortKind::Service => {
                    match t.required.get(&c.from) {
                        Some(p) if *p != c.to => {
                            return Err(TableError::RequiredTwice {
                                required: c.from.clone(),
                                first: Box::new(p.clone()),
                                second: Box::new(c.to.clone()),
                            });
                        }
                        Some(_) => continue,
                        None => {}
                    }
                    t.required.insert(c.from.clone(), c.to.clone());
                    let callers = t.provided.entry(c.to.clone()).or_default();
                    callers.push(c.from.clone());
                    callers.sort();
                }
            }
        }
        for outs in t.outputs.values_mut() {
            outs.sort();
        }
        for ins in t.inputs.values_mut() {
            ins.sort();
        }
        t.connections = connections;
        Ok(t)
    }

    /// Every connection, as given.
    pub fn connections(&self) -> &[Connection] {
        &self.connections
    }

    /// The inputs connected to an output.
    pub fn inputs_of(&self, output: &Endpoint) -> &[Endpoint] {
        self.outputs.get(output).map(Vec::as_slice).unwrap_or(&[])
    }

    /// The outputs connected to an input.
    pub fn outputs_of(&self, input: &Endpoint) -> &[Endpoint] {
        self.inputs.get(input).map(Vec::as_slice).unwrap_or(&[])
    }

    /// The provided port a required port is connected to.
    pub fn provider_of(&self, required: &Endpoint) -> Option<&Endpoint> {
        self.required.get(required)
    }

    /// The required ports connected to a provided port, sorted (the index is the caller id).
    pub fn callers_of(&self, provided: &Endpoint) -> &[Endpoint] {
        self.provided
            .get(provided)
            .map(Vec::as_slice)
            .unwrap_or(&[])
    }

    /// The declaration of a data/event port, if known.
    pub fn port_decl(&self, e: &Endpoint) -> Option<&PortDecl> {
        self.decls.get(&e.component)?.port(&e.port)
    }

    /// The declaration of a service port, if known.
    pub fn service_decl(&self, e: &Endpoint) -> Option<&ServiceDecl> {
        self.decls.get(&e.component)?.service(&e.port)
    }

    /// The policy an input uses: the connection's override, else `local` (the declaration the
    /// opening process has), else the known declaration, else the default.
    pub fn input_policy(&self, input: &Endpoint, local: Option<&PortDecl>) -> InputPolicy {
        if let Some(&q) = self.overrides.get(input) {
            return q;
        }
        if let Some(d) = local {
            return d.policy;
        }
        self.port_decl(input).map(|d| d.policy).unwrap_or_default()
    }

    /// Distinct components among `endpoints` (an upper bound of the processes involved).
    pub(crate) fn components<'a>(endpoints: impl Iterator<Item = &'a Endpoint>) -> usize {
        endpoints
            .map(|e| e.component.as_str())
            .collect::<BTreeSet<_>>()
            .len()
    }
}

/// Subscriber slots (and nodes) every output's service keeps for taps ([`crate::tap`]).
pub const TAP_READERS: usize = 1;

/// Limits of one output's publish-subscribe service, derived from the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OutputSizing {
    /// Subscribers: one per connected input, plus the tap's ([`crate::tap`]).
    pub max_subscribers: usize,
    /// Largest queue of a connected input.
    pub max_buffer: usize,
    /// Largest number of samples one input holds at once (its staging plus one being read).
    pub max_borrowed: usize,
    /// Nodes that may open the service: one per component involved, plus one for a restarted
    /// process whose dead predecessor is not yet cleaned up, plus the tap's process.
    pub max_nodes: usize,
}

/// Samples one input holds at once from one connected output: the one in the reader's hand (a
/// staged head of a merge is the same sample), one more while LAST drains to the newest, and
/// LIFO's stack of `size` plus the one being pushed.
pub(crate) fn borrowed_for(policy: InputPolicy) -> usize {
    match policy {
        InputPolicy::Fifo { .. } => 1,
        InputPolicy::Last => 2,
        InputPolicy::Lifo { size } => size + 1,
    }
}

impl ConnectionTable {
    /// Sizes the service of `output`. `local_input` is the declaration of one of its inputs when
    /// that input is being opened here.
    pub fn output_sizing(&self, output: &Endpoint, local_input: Option<&PortDecl>) -> OutputSizing {
        let inputs = self.inputs_of(output);
        let mut max_buffer = 1;
        let mut max_borrowed = 1;
        for i in inputs {
            let local = local_input.filter(|d| d.name == i.port);
            let p = self.input_policy(i, local);
            max_buffer = max_buffer.max(queue_len(p));
            max_borrowed = max_borrowed.max(borrowed_for(p));
        }
        OutputSizing {
            max_subscribers: inputs.len() + TAP_READERS,
            max_buffer,
            max_borrowed,
            max_nodes: Self::components(std::iter::once(output).chain(inputs.iter()))
                + 1
                + TAP_READERS,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indexes_topologies_and_checks_services() {
        let t = ConnectionTable::new(
            vec![
                Connection::data(("a", "out"), ("b", "in")),
                Connection::data(("a", "out"), ("c", "in")),
                Connection::data(("d", "out"), ("b", "in")),
                Connection::service(("b", "req"), ("a", "prov")),
                Connection::service(("c", "req"), ("a", "prov")),
            ],
            BTreeMap::new(),
        )
        .unwrap();
        let a_out = Endpoint::new("a", "out");
        let b_in = Endpoint::new("b", "in");
        assert_eq!(t.inputs_of(&a_out).len(), 2);
        assert_eq!(
            t.outputs_of(&b_in),
            &[Endpoint::new("a", "out"), Endpoint::new("d", "out")]
        );
        assert_eq!(
            t.callers_of(&Endpoint::new("a", "prov")),
            &[Endpoint::new("b", "req"), Endpoint::new("c", "req")]
        );
        let err = ConnectionTable::new(
            vec![
                Connection::service(("b", "req"), ("a", "p1")),
                Connection::service(("b", "req"), ("a", "p2")),
            ],
            BTreeMap::new(),
        )
        .unwrap_err();
        assert!(
            err.to_string().contains("exactly one provided port"),
            "{err}"
        );
    }

    #[test]
    fn sizing_follows_policies_and_rejects_unbounded_queues() {
        let t = ConnectionTable::new(
            vec![
                Connection::data(("a", "out"), ("b", "in"))
                    .with_queue(InputPolicy::Lifo { size: 4 }),
                Connection::data(("a", "out"), ("c", "in")).with_queue(InputPolicy::Last),
            ],
            BTreeMap::new(),
        )
        .unwrap();
        let s = t.output_sizing(&Endpoint::new("a", "out"), None);
        assert_eq!(
            s,
            OutputSizing {
                // Two inputs and the tap; three components, a restarted one and the tap's.
                max_subscribers: 3,
                max_buffer: 4,
                max_borrowed: 5,
                max_nodes: 5
            }
        );
        let err = ConnectionTable::new(
            vec![
                Connection::data(("a", "out"), ("b", "in"))
                    .with_queue(InputPolicy::Fifo { size: 1 << 20 }),
            ],
            BTreeMap::new(),
        )
        .unwrap_err();
        assert!(err.to_string().contains("UFIFO"), "{err}");
        let err = ConnectionTable::new(
            vec![
                Connection::data(("a", "out"), ("b", "in")),
                Connection::event(("a", "out"), ("c", "in")),
            ],
            BTreeMap::new(),
        )
        .unwrap_err();
        assert!(matches!(err, TableError::MixedKinds { .. }));
    }
}
