//! What `opros check` and `opros run` verify before anything runs: one function, [`validate`],
//! that both commands call, so that `check` says what `run` will say.
//!
//! It loads and checks the profile with everything it references ([`profiles::check_file_with`]:
//! the schema, references, connections, ranges of numeric fields), then runs every pass of
//! [`PASSES`] over the plan, in order. A pass compares the plan with what the profiles cannot
//! know: the host binary's registry (component types, payload types, the ports an
//! implementation opens, its own check of properties and devices), the port layer (which names
//! the shared-memory ports can carry, the connection table the engines build) and this host
//! (which nodes run here, which cores exist). Every problem is a [`Diagnostic`] at the file,
//! line and column it comes from; `check` prints them and exits 1, `run` prints the same lines
//! and starts nothing.
//!
//! **Adding a validation**: write a `fn(&Subject<'_>, &mut Vec<Diagnostic>)` and add it to
//! [`PASSES`]. Both commands then run it; nothing else changes. A pass reports only what the
//! engines would otherwise fail on (or warn about) at run time, and says why.
//!
//! What no check can know before the run: whether a device answers, and what a component's
//! own `on_initialize` refuses beyond its registered check.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use profiles::{ComponentInstance, Diagnostic, LoadError, LoadOptions, Location, Plan, Severity};
use rt_executor::port::{PortDecls, PortDirection, PortKind};
use rt_executor::registry::{Instance, Registry};
use rt_executor::spec::{CoreSelection, ExecutionMode};

/// The environment variable of the component search path: directories separated by `:`.
pub const COMPONENT_PATH_VAR: &str = "OPROS_COMPONENT_PATH";

/// What to validate and against what.
#[derive(Debug, Clone, Copy)]
pub struct Request<'a> {
    /// The profile.
    pub file: &'a Path,
    /// How references are found.
    pub options: &'a LoadOptions,
    /// The host binary's registry.
    pub registry: &'a Registry,
    /// `--host NAME`: validate for the supervisor of that host (default: this machine).
    pub host: Option<&'a str>,
}

/// What a pass looks at: the request and the lowered plan, with the port declarations of every
/// instance whose payload types are all registered.
pub struct Subject<'a> {
    /// The request.
    pub request: Request<'a>,
    /// The plan.
    pub plan: &'a Plan,
    /// Port declarations by instance name (instances with unregistered types are absent).
    pub decls: BTreeMap<String, PortDecls>,
}

/// One validation over a plan.
pub type Pass = fn(&Subject<'_>, &mut Vec<Diagnostic>);

/// Every validation of a plan, in the order they run (see the module docs).
pub const PASSES: &[(&str, Pass)] = &[
    ("registrations", registrations),
    ("implementation ports", implementation_ports),
    ("instance checks", instance_checks),
    ("port names", port_names),
    ("connection table", connection_table),
    ("placement", placement),
    ("cores", cores),
];

/// A validated profile.
#[derive(Debug, Clone)]
pub struct Validated {
    /// What the profile check gave, with the warnings of every pass added to its diagnostics
    /// (its `Display` is what `opros check` prints).
    pub outcome: profiles::CheckOutcome,
    /// For an application or composite: which of its nodes this supervisor runs.
    pub placement: Option<Placement>,
}

/// The nodes of an application, split by host.
#[derive(Debug, Clone)]
pub struct Placement {
    /// The nodes this supervisor runs, in the plan's order.
    pub local: Vec<profiles::NodePlan>,
    /// The nodes other hosts' supervisors run: (node, host).
    pub remote: Vec<(String, String)>,
}

/// The search path: the `--components` directories, then those of `OPROS_COMPONENT_PATH`.
pub fn load_options(components: &[PathBuf]) -> LoadOptions {
    let mut component_path = components.to_vec();
    if let Some(v) = std::env::var_os(COMPONENT_PATH_VAR) {
        component_path.extend(std::env::split_paths(&v).filter(|p| !p.as_os_str().is_empty()));
    }
    LoadOptions { component_path }
}

/// Loads, checks and validates the profile of `request` (see the module docs). `Err` holds
/// every diagnostic when one is an error.
pub fn validate(request: Request<'_>) -> Result<Validated, LoadError> {
    let mut outcome = profiles::check_file_with(request.file, request.options)?;
    let Some(plan) = outcome.plan.as_ref() else {
        return Ok(Validated {
            outcome,
            placement: None,
        });
    };
    let subject = Subject {
        request,
        plan,
        decls: plan
            .components
            .iter()
            .filter_map(|c| {
                crate::engine::port_decls(request.registry, c)
                    .ok()
                    .map(|d| (c.name.clone(), d))
            })
            .collect(),
    };
    let mut found = Vec::new();
    for (_, pass) in PASSES {
        pass(&subject, &mut found);
    }
    let placement = split_nodes(plan, request.host);
    outcome.diagnostics.extend(found);
    if outcome.diagnostics.iter().any(Diagnostic::is_error) {
        return Err(LoadError {
            diagnostics: outcome.diagnostics,
        });
    }
    Ok(Validated {
        outcome,
        placement: Some(placement),
    })
}

fn diag(severity: Severity, at: Location, element: &str, message: String) -> Diagnostic {
    Diagnostic {
        severity,
        location: at,
        element: element.to_string(),
        message,
    }
}

/// The location of an instance's `what`, else its subcomponent, else the application.
fn at(plan: &Plan, c: &ComponentInstance, what: Option<&Location>) -> Location {
    c.origin
        .at(what)
        .cloned()
        .unwrap_or_else(|| Location::file(&plan.source))
}

/// Every implementation and payload type the plan names is registered.
fn registrations(s: &Subject<'_>, out: &mut Vec<Diagnostic>) {
    let registry = s.request.registry;
    for c in &s.plan.components {
        if registry.component_type(&c.implementation).is_none() {
            out.push(diag(
                Severity::Error,
                at(s.plan, c, c.origin.profile.as_ref()),
                "component_profile",
                format!(
                    "component {} needs Rust component type '{}' that this host binary does not register (registered: {})",
                    c.name,
                    c.implementation,
                    registry.component_names().join(", ")
                ),
            ));
        }
        if let Err(errors) = crate::engine::port_decls(registry, c) {
            for e in errors {
                let port = match &e {
                    crate::engine::DeclError::PayloadType { port, .. }
                    | crate::engine::DeclError::RequestStruct { port, .. }
                    | crate::engine::DeclError::Request { port, .. }
                    | crate::engine::DeclError::Response { port, .. } => port,
                };
                let (loc, element) = port_location(s.plan, c, port);
                out.push(diag(Severity::Error, loc, element, e.to_string()));
            }
        }
    }
}

/// Where port `name` of `c` is declared, and the element to name.
fn port_location(plan: &Plan, c: &ComponentInstance, name: &str) -> (Location, &'static str) {
    match c.ports.iter().find(|p| p.name == name) {
        Some(p) => (
            p.location
                .clone()
                .unwrap_or_else(|| at(plan, c, c.origin.profile.as_ref())),
            match p.kind {
                PortKind::Data => "data_port",
                PortKind::Event => "event_port",
                PortKind::Service => "service_port",
            },
        ),
        None => (at(plan, c, c.origin.profile.as_ref()), "component_profile"),
    }
}

fn kind_word(k: PortKind) -> &'static str {
    match k {
        PortKind::Data => "data",
        PortKind::Event => "event",
        PortKind::Service => "service",
    }
}

fn direction_word(d: PortDirection) -> &'static str {
    match d {
        PortDirection::Input => "input",
        PortDirection::Output => "output",
        PortDirection::Provided => "provided",
        PortDirection::Required => "required",
    }
}

/// The profile declares the ports the implementation opens, with their kinds, directions and
/// types (for implementations that declare their ports at registration).
fn implementation_ports(s: &Subject<'_>, out: &mut Vec<Diagnostic>) {
    for c in &s.plan.components {
        let Some(sig) = s
            .request
            .registry
            .component_type(&c.implementation)
            .and_then(|t| t.signature.as_ref())
        else {
            continue;
        };
        let Some(decls) = s.decls.get(&c.name) else {
            continue;
        };
        let imp = &c.implementation;
        let mut err = |port: &str, message: String| {
            let (loc, element) = port_location(s.plan, c, port);
            out.push(diag(Severity::Error, loc, element, message));
        };
        for sp in &sig.ports {
            let declared = c.ports.iter().find(|p| p.name == sp.name);
            let opened = format!(
                "{} {} port of {}",
                kind_word(sp.kind),
                direction_word(sp.direction),
                sp.payload.name
            );
            match declared {
                None => err(
                    &sp.name,
                    format!(
                        "implementation {imp} opens '{}' as a {opened}, which the profile does not declare",
                        sp.name
                    ),
                ),
                Some(p) if p.kind != sp.kind || p.direction != sp.direction => err(
                    &sp.name,
                    format!(
                        "'{}' is declared as a {} {} port, but implementation {imp} opens it as a {opened}",
                        p.name,
                        kind_word(p.kind),
                        direction_word(p.direction)
                    ),
                ),
                Some(p) => {
                    if let Some(d) = decls.port(&p.name)
                        && d.payload.name != sp.payload.name
                    {
                        let written = p
                            .data_type
                            .as_ref()
                            .map(|t| format!(" ('{}')", t.original))
                            .unwrap_or_default();
                        err(
                            &p.name,
                            format!(
                                "'{}' is declared as {}{written}, but implementation {imp} opens it as {}",
                                p.name, d.payload.name, sp.payload.name
                            ),
                        );
                    }
                }
            }
        }
        service_ports(c, sig, decls, &mut err);
        for p in &c.ports {
            let opened = match p.kind {
                PortKind::Service => sig.services.iter().any(|x| x.name == p.name),
                _ => sig.ports.iter().any(|x| x.name == p.name),
            };
            if !opened {
                let (loc, element) = port_location(s.plan, c, &p.name);
                out.push(diag(
                    Severity::Warning,
                    loc,
                    element,
                    format!(
                        "implementation {imp} does not open '{}': nothing crosses it",
                        p.name
                    ),
                ));
            }
        }
    }
}

/// The service ports of `c` against those its implementation opens ([`implementation_ports`]).
fn service_ports(
    c: &ComponentInstance,
    sig: &rt_executor::registry::PortSignature,
    decls: &PortDecls,
    err: &mut impl FnMut(&str, String),
) {
    let imp = &c.implementation;
    for ss in &sig.services {
        let Some(p) = c.ports.iter().find(|p| p.name == ss.name) else {
            err(
                &ss.name,
                format!(
                    "implementation {imp} opens '{}' as a {} service port of type {}, which the profile does not declare",
                    ss.name,
                    direction_word(ss.direction),
                    ss.service_type
                ),
            );
            continue;
        };
        if p.kind != PortKind::Service || p.direction != ss.direction {
            err(
                &p.name,
                format!(
                    "'{}' is declared as a {} {} port, but implementation {imp} opens it as a {} service port",
                    p.name,
                    kind_word(p.kind),
                    direction_word(p.direction),
                    direction_word(ss.direction)
                ),
            );
            continue;
        }
        let Some(d) = decls.service(&p.name) else {
            continue;
        };
        if d.service_type != ss.service_type {
            err(
                &p.name,
                format!(
                    "'{}' is declared with service type '{}', but implementation {imp} opens it as '{}'",
                    p.name, d.service_type, ss.service_type
                ),
            );
            continue;
        }
        for m in &d.methods {
            match ss.methods.iter().find(|c| c.name == m.name) {
                None => err(
                    &p.name,
                    format!(
                        "method '{}' of service port '{}' is not implemented by {imp}",
                        m.name, p.name
                    ),
                ),
                Some(code)
                    if code.request.name != m.request.name
                        || code.response.name != m.response.name =>
                {
                    err(
                        &p.name,
                        format!(
                            "method '{}' of service port '{}' is declared ({}) -> {} but implemented by {imp} as ({}) -> {}",
                            m.name,
                            p.name,
                            m.request.name,
                            m.response.name,
                            code.request.name,
                            code.response.name
                        ),
                    )
                }
                Some(_) => {}
            }
        }
    }
}

/// The properties of an instance as the engine hands them to its component.
pub fn properties_of(c: &ComponentInstance) -> rt_executor::Properties {
    c.properties
        .iter()
        .map(|p| rt_executor::properties::Property {
            name: p.name.clone(),
            type_name: p.type_name.clone().unwrap_or_default(),
            value: p.value.clone(),
        })
        .collect()
}

/// Each component type's own check of an instance's properties and device.
fn instance_checks(s: &Subject<'_>, out: &mut Vec<Diagnostic>) {
    for c in &s.plan.components {
        let Some(check) = s
            .request
            .registry
            .component_type(&c.implementation)
            .and_then(|t| t.instance_check.as_ref())
        else {
            continue;
        };
        let properties = properties_of(c);
        let instance = Instance {
            name: &c.name,
            properties: &properties,
            device: c.cris_device.as_deref(),
        };
        if let Err(e) = check(&instance) {
            let (loc, element) = match &c.origin.cris_device {
                Some(l) => (l.clone(), "cris_device"),
                None => (at(s.plan, c, None), "subcomponent"),
            };
            out.push(diag(
                Severity::Error,
                loc,
                element,
                format!("component {} ({}): {e}", c.name, c.implementation),
            ));
        }
    }
}

/// Instance and port names the shared-memory ports can carry (ASCII, bounded lengths).
fn port_names(s: &Subject<'_>, out: &mut Vec<Diagnostic>) {
    for c in &s.plan.components {
        let Some(decls) = s.decls.get(&c.name) else {
            continue;
        };
        if let Err(e) = shm_ports::check_port_names(&c.name, decls) {
            out.push(diag(
                Severity::Error,
                at(s.plan, c, None),
                "subcomponent",
                format!(
                    "instance '{}' cannot have its ports over shared memory: {e}; name instances and ports with ASCII letters, digits and '_', an instance and a port name together at most 246 characters",
                    c.name
                ),
            ));
        }
    }
}

/// The connection table every engine builds from the plan.
fn connection_table(s: &Subject<'_>, out: &mut Vec<Diagnostic>) {
    if let Err(e) =
        shm_ports::ConnectionTable::new(crate::engine::connections(s.plan), s.decls.clone())
    {
        out.push(diag(
            Severity::Error,
            Location::file(&s.plan.source),
            "port_connections",
            format!("the ports refuse the connections: {e}"),
        ));
    }
}

/// Whether node `n` runs under this supervisor (`host`: `--host NAME`).
pub fn is_local(n: &profiles::NodePlan, host: Option<&str>) -> bool {
    let h = n
        .spec
        .host
        .as_deref()
        .filter(|h| !matches!(*h, "localhost" | "127.0.0.1" | "::1"));
    match (host, h) {
        (Some(want), Some(h)) => want == h,
        (Some(want), None) => matches!(want, "localhost" | "127.0.0.1" | "::1"),
        (None, None) => true,
        (None, Some(h)) => crate::engine::host_is_here(h),
    }
}

fn split_nodes(plan: &Plan, host: Option<&str>) -> Placement {
    let (local, remote): (Vec<_>, Vec<_>) = plan.nodes.iter().partition(|n| is_local(n, host));
    Placement {
        local: local.into_iter().cloned().collect(),
        remote: remote
            .into_iter()
            .map(|n| {
                (
                    n.id().to_string(),
                    n.spec.host.clone().unwrap_or_else(|| "this host".into()),
                )
            })
            .collect(),
    }
}

/// At least one node runs here.
fn placement(s: &Subject<'_>, out: &mut Vec<Diagnostic>) {
    let p = split_nodes(s.plan, s.request.host);
    if p.local.is_empty() && !s.plan.nodes.is_empty() {
        let hosts: Vec<String> = p
            .remote
            .iter()
            .map(|(n, h)| format!("{n} on {h}"))
            .collect();
        out.push(diag(
            Severity::Error,
            Location::file(&s.plan.source),
            "nodes",
            format!(
                "no node of '{}' runs on {}: {}; start `opros run` on those hosts, or choose one with --host NAME",
                s.plan.name,
                s.request
                    .host
                    .map_or("this host".to_string(), |h| format!("host {h}")),
                hosts.join(", ")
            ),
        ));
    }
}

/// The cores named by components of this host's nodes exist here (and may be used).
fn cores(s: &Subject<'_>, out: &mut Vec<Diagnostic>) {
    let allowed = rt_executor::os::allowed_cores();
    let local = split_nodes(s.plan, s.request.host).local;
    for c in &s.plan.components {
        if !local.iter().any(|n| n.id() == c.node) {
            continue;
        }
        let core = match c.execution {
            ExecutionMode::Periodic(p) => p.core,
            ExecutionMode::NonPeriodic { core, .. } => core,
            ExecutionMode::Passive => continue,
        };
        if let CoreSelection::Pinned(n) = core
            && !allowed.contains(&n)
        {
            out.push(diag(
                Severity::Error,
                at(s.plan, c, c.origin.core.as_ref()),
                "core",
                format!(
                    "core {n} of component {} is not a core this host lets it use (cores {}); its node '{}' runs here",
                    c.name,
                    fmt_cores(&allowed),
                    c.node
                ),
            ));
        }
    }
}

fn fmt_cores(cores: &[usize]) -> String {
    match (cores.first(), cores.last()) {
        (Some(a), Some(b)) if cores.len() == b - a + 1 && cores.len() > 1 => format!("{a}-{b}"),
        _ => cores
            .iter()
            .map(|c| c.to_string())
            .collect::<Vec<_>>()
            .join(", "),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_queue_limits_of_profiles_and_ports_agree() {
        assert_eq!(
            usize::try_from(profiles::MAX_QUEUE_SIZE).ok(),
            Some(shm_ports::MAX_QUEUE_SIZE)
        );
    }

    fn validate_example(rel: &str) -> Validated {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
        let registry = crate::default_registry();
        let options = LoadOptions::default();
        match validate(Request {
            file: &file,
            options: &options,
            registry: &registry,
            host: None,
        }) {
            Ok(v) => v,
            Err(e) => panic!("{e}"),
        }
    }

    /// The examples run in the CLI tests, so their profiles match the code; that they also
    /// validate without a warning shows the registered port signatures match both.
    #[test]
    fn the_examples_validate_without_a_warning() {
        for rel in [
            "profiles/examples/hello/hello.xml",
            "profiles/examples/robot/robot.xml",
        ] {
            let v = validate_example(rel);
            assert!(
                v.outcome.diagnostics.is_empty(),
                "{rel}: {:?}",
                v.outcome.diagnostics
            );
            let placement = v.placement.expect("an application");
            assert_eq!(placement.local.len(), 2, "{rel}");
            assert!(placement.remote.is_empty());
        }
    }

    #[test]
    fn core_lists_read_as_ranges() {
        assert_eq!(fmt_cores(&[0, 1]), "0-1");
        assert_eq!(fmt_cores(&[0, 2, 3]), "0, 2, 3");
        assert_eq!(fmt_cores(&[3]), "3");
    }
}
