//! Semantic checks of applications and composites, and the flattening of composites.
//!
//! An application (or a composite checked on its own) is expanded into leaf instances: atomic
//! components with hierarchical names (`Outer.Inner.Leaf`). Every connection is checked at the
//! level where it is written (ports exist, kinds, directions, types) and then rewritten to the
//! leaf ports behind the composites' export ports.

use std::collections::HashSet;
use std::path::PathBuf;
use std::rc::Rc;

use serde::{Deserialize, Serialize};

use crate::diag::{Diags, Location};
use crate::loader::{Loaded, Loader};
use crate::model::*;
use crate::parse::apply_queue;
use crate::types::TypeName;

/// One atomic component instance after flattening.
#[derive(Debug)]
pub(crate) struct Leaf {
    /// Hierarchical instance name.
    pub name: String,
    pub component: Rc<ComponentProfile>,
    /// The component profile file.
    pub path: PathBuf,
    pub node: String,
    /// The `subcomponent` element that placed it.
    pub sub_loc: Location,
    /// The subcomponent's `cris_device` override.
    pub cris_device: Option<String>,
    /// Where the override is written.
    pub cris_device_loc: Option<Location>,
}

impl Leaf {
    pub(crate) fn profile(&self) -> &ComponentProfile {
        &self.component
    }
}

/// A connection between two leaf ports.
#[derive(Debug, Clone)]
pub(crate) struct FlatConnection {
    pub loc: Location,
    pub kind: PortKind,
    pub source: (usize, String),
    pub target: (usize, String),
    /// Canonical payload type, or the service type name.
    pub type_name: String,
    pub queue: Option<QueueSpec>,
    pub route: RoutePreference,
}

/// Identity of a flattened connection: kind, source and target leaf ports.
type ConnectionKey<'a> = (PortKind, &'a (usize, String), &'a (usize, String));

/// How an export port of a composite instance maps to leaf ports.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExportBinding {
    /// The export port's name, as seen from outside the composite.
    pub export_port: String,
    /// Its kind.
    pub kind: rt_executor::port::PortKind,
    /// Its direction (that of the inner port).
    pub direction: rt_executor::port::PortDirection,
    /// The leaf `(instance, port)` pairs it delegates to.
    pub delegates_to: Vec<(String, String)>,
}

/// A composite instance, as flattened.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CompositeInstance {
    /// Hierarchical instance name.
    pub name: String,
    /// The composite profile's name.
    pub profile_name: String,
    /// The composite profile file.
    pub profile: PathBuf,
    /// Its export ports.
    pub exports: Vec<ExportBinding>,
}

/// The result of flattening.
#[derive(Debug, Default)]
pub(crate) struct Assembly {
    pub leaves: Vec<Leaf>,
    pub connections: Vec<FlatConnection>,
    pub composites: Vec<CompositeInstance>,
}

/// A port as seen from the scope where a connection is written.
#[derive(Debug, Clone)]
struct PortView {
    /// `Child.port` at this scope.
    display: String,
    kind: PortKind,
    direction: PortDirection,
    data_type: Option<TypeName>,
    service_type: Option<String>,
    service_profile: Option<PathBuf>,
    queue: Option<QueueSpec>,
    endpoints: Vec<(usize, String)>,
}

#[derive(Debug)]
enum Child {
    Leaf(usize),
    Composite {
        profile_name: String,
        exports: Vec<(String, PortView)>,
    },
    /// Could not be loaded; connections to it are not checked further.
    Broken,
}

/// The default node of subcomponents that name none (and of a composite checked on its own).
pub const DEFAULT_NODE: &str = "local";

pub(crate) struct Assembler<'a> {
    loader: &'a mut Loader,
    diags: &'a mut Diags,
    out: Assembly,
    /// Composites being expanded: (canonical path, name, path as named).
    stack: Vec<(PathBuf, String, PathBuf)>,
}

impl<'a> Assembler<'a> {
    pub(crate) fn new(loader: &'a mut Loader, diags: &'a mut Diags) -> Self {
        Assembler {
            loader,
            diags,
            out: Assembly::default(),
            stack: Vec::new(),
        }
    }

    /// Expands and checks an application.
    pub(crate) fn application(mut self, app: &ApplicationProfile) -> Assembly {
        let default_node = app
            .nodes
            .first()
            .map(|n| n.spec.id.clone())
            .unwrap_or_else(|| DEFAULT_NODE.to_string());
        let node_of = |s: &Subcomponent, _: &mut Diags| {
            s.node_id.clone().unwrap_or_else(|| default_node.clone())
        };
        let scope = format!("application '{}'", app.name);
        self.scope(
            &scope,
            None,
            &app.subcomponents,
            &app.port_connections,
            &node_of,
        );
        self.require_components(&app.loc, "application_profile", &scope);
        self.finish()
    }

    /// Expands and checks a composite on its own (its subcomponents become top-level instances).
    pub(crate) fn composite_root(
        mut self,
        loaded: &Rc<Loaded>,
        c: &CompositeComponentProfile,
    ) -> Assembly {
        self.stack.push((
            loaded.canonical.clone(),
            c.name.clone(),
            loaded.path.clone(),
        ));
        let node_of = |s: &Subcomponent, _: &mut Diags| {
            s.node_id
                .clone()
                .unwrap_or_else(|| DEFAULT_NODE.to_string())
        };
        let scope = format!("composite '{}'", c.name);
        let children = self.scope(
            &scope,
            None,
            &c.subcomponents,
            &c.port_connections,
            &node_of,
        );
        self.require_components(&c.loc, "composite_component_profile", &scope);
        let exports = self.exports(c, &children);
        self.out.composites.push(CompositeInstance {
            name: c.name.clone(),
            profile_name: c.name.clone(),
            profile: loaded.path.clone(),
            exports: self.bindings(&exports),
        });
        self.stack.pop();
        self.finish()
    }

    /// An error when nothing would run (unless an error already says why, such as a
    /// subcomponent that could not be loaded).
    fn require_components(&mut self, at: &Location, element: &str, scope: &str) {
        if self.out.leaves.is_empty() && !self.diags.has_errors() {
            self.diags.error(
                at,
                element,
                format!(
                    "{scope} runs no component: it has no subcomponent, or only composites without any"
                ),
            );
        }
    }

    fn bindings(&self, exports: &[(String, PortView)]) -> Vec<ExportBinding> {
        exports
            .iter()
            .map(|(name, v)| ExportBinding {
                export_port: name.clone(),
                kind: v.kind.into(),
                direction: v.direction.into(),
                delegates_to: v
                    .endpoints
                    .iter()
                    .map(|(i, p)| (self.out.leaves[*i].name.clone(), p.clone()))
                    .collect(),
            })
            .collect()
    }

    /// Instantiates the subcomponents of one scope and checks its connections.
    fn scope(
        &mut self,
        scope: &str,
        prefix: Option<&str>,
        subs: &[Subcomponent],
        conns: &[PortConnection],
        node_of: &dyn Fn(&Subcomponent, &mut Diags) -> String,
    ) -> Vec<(String, Child)> {
        let mut children: Vec<(String, Child)> = Vec::new();
        let mut locs: Vec<&Location> = Vec::new();
        for sub in subs {
            if let Some(i) = children.iter().position(|(n, _)| *n == sub.name) {
                self.diags.error(
                    &sub.loc,
                    "subcomponent",
                    format!(
                        "duplicate subcomponent name '{}' in {scope} (first at {}:{})",
                        sub.name, locs[i].line, locs[i].column
                    ),
                );
                continue;
            }
            let instance = match prefix {
                Some(p) => format!("{p}.{}", sub.name),
                None => sub.name.clone(),
            };
            let node = node_of(sub, self.diags);
            let child = self.instantiate(sub, &instance, &node);
            children.push((sub.name.clone(), child));
            locs.push(&sub.loc);
        }
        for conn in conns {
            self.connect(scope, &children, conn);
        }
        children
    }

    fn instantiate(&mut self, sub: &Subcomponent, instance: &str, node: &str) -> Child {
        let Some(loaded) = self.loader.load_ref(
            &sub.reference_path,
            Some(&sub.reference),
            Some((&sub.reference_loc, "reference")),
            self.diags,
        ) else {
            // The loader has reported why.
            return Child::Broken;
        };
        match &loaded.profile {
            Profile::Component(c) => {
                self.out.leaves.push(Leaf {
                    name: instance.to_string(),
                    component: Rc::new(c.clone()),
                    path: loaded.path.clone(),
                    node: node.to_string(),
                    sub_loc: sub.loc.clone(),
                    cris_device: sub.cris_device.clone(),
                    cris_device_loc: sub.cris_device_loc.clone(),
                });
                Child::Leaf(self.out.leaves.len() - 1)
            }
            Profile::Composite(c) => {
                if let Some(pos) = self
                    .stack
                    .iter()
                    .position(|(p, _, _)| *p == loaded.canonical)
                {
                    self.report_cycle(sub, pos, Some(&c.name));
                    return Child::Broken;
                }
                self.stack.push((
                    loaded.canonical.clone(),
                    c.name.clone(),
                    loaded.path.clone(),
                ));
                let composite_name = c.name.clone();
                let outer_node = node.to_string();
                let node_of = move |s: &Subcomponent, diags: &mut Diags| {
                    if let Some(n) = &s.node_id
                        && *n != outer_node
                    {
                        diags.warn(
                                &s.loc,
                                "node_id",
                                format!(
                                    "node_id '{n}' of a composite's subcomponent is ignored: the members of composite '{composite_name}' run on its node '{outer_node}'"
                                ),
                            );
                    }
                    outer_node.clone()
                };
                let scope = format!("composite '{}'", c.name);
                let children = self.scope(
                    &scope,
                    Some(instance),
                    &c.subcomponents,
                    &c.port_connections,
                    &node_of,
                );
                let exports = self.exports(c, &children);
                self.out.composites.push(CompositeInstance {
                    name: instance.to_string(),
                    profile_name: c.name.clone(),
                    profile: loaded.path.clone(),
                    exports: self.bindings(&exports),
                });
                self.stack.pop();
                Child::Composite {
                    profile_name: c.name.clone(),
                    exports,
                }
            }
            other => {
                self.diags.error(
                    &sub.reference_loc,
                    "reference",
                    format!(
                        "'{}' is a {}; a subcomponent references a component or composite component profile",
                        sub.reference,
                        other.kind()
                    ),
                );
                Child::Broken
            }
        }
    }

    fn report_cycle(&mut self, sub: &Subcomponent, pos: usize, name: Option<&str>) {
        let mut chain: Vec<String> = self.stack[pos..]
            .iter()
            .map(|(_, n, p)| format!("{n} ({})", file_name(p)))
            .collect();
        let (_, first_name, first_path) = &self.stack[pos];
        chain.push(format!(
            "{} ({})",
            name.unwrap_or(first_name),
            file_name(first_path)
        ));
        self.diags.error(
            &sub.reference_loc,
            "reference",
            format!("composite nesting cycle: {}", chain.join(" -> ")),
        );
    }

    fn exports(
        &mut self,
        c: &CompositeComponentProfile,
        children: &[(String, Child)],
    ) -> Vec<(String, PortView)> {
        let mut out: Vec<(String, PortView)> = Vec::new();
        for x in &c.export_ports {
            let Some((_, child)) = children.iter().find(|(n, _)| *n == x.component_name) else {
                self.diags.error(
                    &x.loc,
                    "export_port",
                    format!(
                        "export port '{}': composite '{}' has no subcomponent '{}'{}",
                        x.export_port_name,
                        c.name,
                        x.component_name,
                        known_names(children)
                    ),
                );
                continue;
            };
            if matches!(child, Child::Broken) {
                continue;
            }
            let view = match self.port_view(&x.component_name, child, x.port_type, &x.port_name) {
                Ok(v) => v,
                Err(msg) => {
                    self.diags.error(
                        &x.loc,
                        "export_port",
                        format!("export port '{}': {msg}", x.export_port_name),
                    );
                    continue;
                }
            };
            if let Some(d) = x.port_dir
                && d != view.direction
            {
                self.diags.error(
                    &x.loc,
                    "export_port",
                    format!(
                        "export port '{}' is declared {d}, but {} is an {} port",
                        x.export_port_name, view.display, view.direction
                    ),
                );
                continue;
            }
            match out
                .iter_mut()
                .find(|(n, v)| *n == x.export_port_name && v.kind == x.port_type)
            {
                Some((_, existing)) => {
                    if existing.direction != view.direction
                        || existing.data_type.as_ref().map(|t| &t.canonical)
                            != view.data_type.as_ref().map(|t| &t.canonical)
                        || existing.service_type != view.service_type
                    {
                        self.diags.error(
                            &x.loc,
                            "export_port",
                            format!(
                                "export port '{}' delegates to {} and {}, which differ in direction or type",
                                x.export_port_name, existing.display, view.display
                            ),
                        );
                        continue;
                    }
                    if view.direction == PortDirection::Provided {
                        self.diags.error(
                            &x.loc,
                            "export_port",
                            format!(
                                "provided service export port '{}' delegates to both {} and {}; a provided port has one implementation",
                                x.export_port_name, existing.display, view.display
                            ),
                        );
                        continue;
                    }
                    existing.endpoints.extend(view.endpoints);
                }
                None => out.push((x.export_port_name.clone(), view)),
            }
        }
        out
    }

    /// The port `port` of kind `kind` of a child at the current scope.
    fn port_view(
        &self,
        child_name: &str,
        child: &Child,
        kind: PortKind,
        port: &str,
    ) -> Result<PortView, String> {
        let display = format!("{child_name}.{port}");
        match child {
            Child::Leaf(i) => {
                let comp = self.out.leaves[*i].profile();
                if let Some(p) = comp.port(kind, port) {
                    let (service_type, service_profile) = match p {
                        PortRef::Service(s) => {
                            (Some(s.type_name.clone()), s.reference_path.clone())
                        }
                        _ => (None, None),
                    };
                    return Ok(PortView {
                        display,
                        kind,
                        direction: p.direction(),
                        data_type: p.data_type().cloned(),
                        service_type,
                        service_profile,
                        queue: p.queue(),
                        endpoints: vec![(*i, port.to_string())],
                    });
                }
                if let Some(other) = comp.ports().find(|p| p.name() == port) {
                    return Err(format!(
                        "port_type is '{kind}' but {display} is {} {} port",
                        article(other.kind().as_str()),
                        other.kind()
                    ));
                }
                let names: Vec<&str> = comp
                    .ports()
                    .filter(|p| p.kind() == kind)
                    .map(|p| p.name())
                    .collect();
                Err(format!(
                    "component '{child_name}' ({}) has no {kind} port '{port}'{}",
                    comp.name,
                    list_names(kind, &names)
                ))
            }
            Child::Composite {
                profile_name,
                exports,
            } => {
                if let Some((_, v)) = exports.iter().find(|(n, v)| n == port && v.kind == kind) {
                    let mut v = v.clone();
                    v.display = display;
                    return Ok(v);
                }
                if let Some((_, other)) = exports.iter().find(|(n, _)| n == port) {
                    return Err(format!(
                        "port_type is '{kind}' but {display} is {} {} export port",
                        article(other.kind.as_str()),
                        other.kind
                    ));
                }
                let names: Vec<&str> = exports
                    .iter()
                    .filter(|(_, v)| v.kind == kind)
                    .map(|(n, _)| n.as_str())
                    .collect();
                Err(format!(
                    "composite '{child_name}' ({profile_name}) has no {kind} export port '{port}'{}",
                    list_names(kind, &names)
                ))
            }
            Child::Broken => Err(format!("'{child_name}' could not be loaded")),
        }
    }

    fn endpoint_view(
        &mut self,
        scope: &str,
        children: &[(String, Child)],
        conn: &PortConnection,
        end: &Endpoint,
    ) -> Option<PortView> {
        let Some((_, child)) = children.iter().find(|(n, _)| *n == end.component_name) else {
            self.diags.error(
                &end.loc,
                "port_connection",
                format!(
                    "{scope} has no subcomponent '{}'{}",
                    end.component_name,
                    known_names(children)
                ),
            );
            return None;
        };
        if matches!(child, Child::Broken) {
            return None;
        }
        match self.port_view(&end.component_name, child, conn.port_type, &end.port_name) {
            Ok(v) => Some(v),
            Err(msg) => {
                self.diags.error(&end.loc, "port_connection", msg);
                None
            }
        }
    }

    fn connect(&mut self, scope: &str, children: &[(String, Child)], conn: &PortConnection) {
        let src = self.endpoint_view(scope, children, conn, &conn.source);
        let tgt = self.endpoint_view(scope, children, conn, &conn.target);
        let (Some(mut src), Some(mut tgt)) = (src, tgt) else {
            return;
        };
        let kind = conn.port_type;

        // Directions.
        match kind {
            PortKind::Data | PortKind::Event => {
                let mut ok = true;
                if src.direction != PortDirection::Output {
                    self.diags.error(
                        &conn.source.loc,
                        "port_connection",
                        format!(
                            "direction mismatch: source {} is an {} port; a {kind} connection goes from an output to an input",
                            src.display, src.direction
                        ),
                    );
                    ok = false;
                }
                if tgt.direction != PortDirection::Input {
                    self.diags.error(
                        &conn.target.loc,
                        "port_connection",
                        format!(
                            "direction mismatch: target {} is an {} port; a {kind} connection goes from an output to an input",
                            tgt.display, tgt.direction
                        ),
                    );
                    ok = false;
                }
                if !ok {
                    return;
                }
            }
            PortKind::Service => match (src.direction, tgt.direction) {
                (PortDirection::Required, PortDirection::Provided) => {}
                (PortDirection::Provided, PortDirection::Required) => {
                    self.diags.warn(
                        &conn.loc,
                        "port_connection",
                        format!(
                            "service connection written provided -> required ({} -> {}); read as {} -> {}",
                            src.display, tgt.display, tgt.display, src.display
                        ),
                    );
                    std::mem::swap(&mut src, &mut tgt);
                }
                (a, b) => {
                    let which = if a == b {
                        format!("both {} and {} are {a}", src.display, tgt.display)
                    } else {
                        format!("{} is {a} and {} is {b}", src.display, tgt.display)
                    };
                    self.diags.error(
                        &conn.loc,
                        "port_connection",
                        format!("direction mismatch: {which}; a service connection goes from a required port to a provided port"),
                    );
                    return;
                }
            },
        }

        // Types.
        let type_name = match kind {
            PortKind::Data | PortKind::Event => {
                let (Some(st), Some(tt)) = (&src.data_type, &tgt.data_type) else {
                    return;
                };
                if st.canonical != tt.canonical {
                    self.diags.error(
                        &conn.loc,
                        "port_connection",
                        format!(
                            "type mismatch: {} is '{}' ({}) but {} is '{}' ({})",
                            src.display,
                            st.original,
                            st.canonical,
                            tgt.display,
                            tt.original,
                            tt.canonical
                        ),
                    );
                    return;
                }
                st.canonical.clone()
            }
            PortKind::Service => {
                let (Some(st), Some(tt)) = (&src.service_type, &tgt.service_type) else {
                    return;
                };
                if st != tt {
                    self.diags.error(
                        &conn.loc,
                        "port_connection",
                        format!(
                            "service type mismatch: {} requires '{st}' but {} provides '{tt}'",
                            src.display, tgt.display
                        ),
                    );
                    return;
                }
                if let (Some(a), Some(b)) = (&src.service_profile, &tgt.service_profile) {
                    self.compare_service_profiles(conn, st, a, b);
                }
                st.clone()
            }
        };

        // Queue: the connection's settings override the input port's.
        let queue = match kind {
            PortKind::Service => None,
            _ => tgt.queue.map(|q| {
                apply_queue(
                    q,
                    conn.policy,
                    conn.queue_size,
                    conn.queue_size.map(|_| (&conn.loc, "port_connection")),
                    self.diags,
                )
            }),
        };

        for s in &src.endpoints {
            for t in &tgt.endpoints {
                self.out.connections.push(FlatConnection {
                    loc: conn.loc.clone(),
                    kind,
                    source: s.clone(),
                    target: t.clone(),
                    type_name: type_name.clone(),
                    queue,
                    route: conn.route,
                });
            }
        }
    }

    fn compare_service_profiles(
        &mut self,
        conn: &PortConnection,
        type_name: &str,
        a: &std::path::Path,
        b: &std::path::Path,
    ) {
        let la = self.loader.load(a, None, self.diags);
        let lb = self.loader.load(b, None, self.diags);
        let (Some(la), Some(lb)) = (la, lb) else {
            return;
        };
        if la.canonical == lb.canonical {
            return;
        }
        if let (Profile::ServicePortType(pa), Profile::ServicePortType(pb)) =
            (&la.profile, &lb.profile)
            && pa.signature() != pb.signature()
        {
            self.diags.error(
                    &conn.loc,
                    "port_connection",
                    format!(
                        "service type '{type_name}' is declared differently by {} and {} (methods or their types differ)",
                        la.path.display(),
                        lb.path.display()
                    ),
                );
        }
    }

    /// Checks across the whole flattened application.
    fn finish(mut self) -> Assembly {
        // Instance names are unique (hierarchical names could collide with a dotted name).
        for (i, leaf) in self.out.leaves.iter().enumerate() {
            if let Some(first) = self.out.leaves[..i].iter().find(|l| l.name == leaf.name) {
                self.diags.error(
                    &leaf.sub_loc,
                    "subcomponent",
                    format!(
                        "instance name '{}' is used twice (also at {}:{})",
                        leaf.name, first.sub_loc.line, first.sub_loc.column
                    ),
                );
            }
        }

        // Duplicate connections.
        let mut unique: Vec<FlatConnection> = Vec::new();
        let mut seen: HashSet<ConnectionKey<'_>> = HashSet::new();
        let all = std::mem::take(&mut self.out.connections);
        for c in &all {
            if !seen.insert((c.kind, &c.source, &c.target)) {
                self.diags.warn(
                    &c.loc,
                    "port_connection",
                    format!(
                        "duplicate connection {}.{} -> {}.{}; ignored",
                        self.out.leaves[c.source.0].name,
                        c.source.1,
                        self.out.leaves[c.target.0].name,
                        c.target.1
                    ),
                );
                continue;
            }
            unique.push(c.clone());
        }
        self.out.connections = unique;

        // Exactly one provider per required port.
        for (li, leaf) in self.out.leaves.iter().enumerate() {
            for sp in &leaf.profile().service_ports {
                if sp.usage != PortDirection::Required {
                    continue;
                }
                let providers: Vec<&FlatConnection> = self
                    .out
                    .connections
                    .iter()
                    .filter(|c| {
                        c.kind == PortKind::Service && c.source.0 == li && c.source.1 == sp.name
                    })
                    .collect();
                match providers.as_slice() {
                    [] => self.diags.warn(
                        &leaf.sub_loc,
                        "subcomponent",
                        format!(
                            "required service port {}.{} is not connected; its calls will fail",
                            leaf.name, sp.name
                        ),
                    ),
                    [_] => {}
                    [first, rest @ ..] => {
                        for other in rest {
                            self.diags.error(
                                &other.loc,
                                "port_connection",
                                format!(
                                    "required service port {}.{} has two providers: {}.{} (connected at {}:{}) and {}.{}; a required port calls exactly one provider",
                                    leaf.name,
                                    sp.name,
                                    self.out.leaves[first.target.0].name,
                                    first.target.1,
                                    first.loc.line,
                                    first.loc.column,
                                    self.out.leaves[other.target.0].name,
                                    other.target.1
                                ),
                            );
                        }
                    }
                }
            }
        }
        self.out
    }
}

fn file_name(p: &std::path::Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

fn article(word: &str) -> &'static str {
    if word.starts_with(['a', 'e', 'i', 'o', 'u']) {
        "an"
    } else {
        "a"
    }
}

fn known_names(children: &[(String, Child)]) -> String {
    if children.is_empty() {
        String::new()
    } else {
        let names: Vec<&str> = children.iter().map(|(n, _)| n.as_str()).collect();
        format!(" (its subcomponents: {})", names.join(", "))
    }
}

fn list_names(kind: PortKind, names: &[&str]) -> String {
    if names.is_empty() {
        format!(" (it has no {kind} ports)")
    } else {
        format!(" (its {kind} ports: {})", names.join(", "))
    }
}
