//! Readers that turn an element tree into the typed model, reporting what they do not understand.

use std::path::{Path, PathBuf};
use std::time::Duration;

use rt_executor::spec::{CoreSelection, ExecutionMode, MigrationPolicy, PeriodicSpec, SchedPolicy};

use crate::diag::{Diags, Location};
use crate::model::*;
use crate::types::{self, TypeKind, TypeName};
use crate::xml::{Attr, Document, Element, shorten};

/// Elements written by the OPRoS graphical tools: accepted and ignored wherever they appear.
pub(crate) const TOOL_ELEMENTS: &[&str] = &[
    "layout",
    "id",
    "bend_points",
    "port_layouts",
    "copyright",
    "execution_environment",
    "version",
    "app_domain",
    "subcomponentview",
    "export_portview",
];

/// Default priority of a real-time component whose profile names none.
pub const DEFAULT_PRIORITY: u8 = 50;
/// Default capacity of a FIFO or LIFO queue whose profile names a policy but no size.
pub const DEFAULT_QUEUE_SIZE: u32 = 16;

/// What the readers need from the loader: other files.
pub(crate) trait Resolver {
    /// Resolves a reference relative to the directory of the file being read.
    fn resolve(&self, reference: &str) -> PathBuf;
    /// Loads the `data_type_list/reference` files of the component being read.
    fn data_type_refs(&mut self, refs: &[(String, Location)], diags: &mut Diags) -> Vec<PathBuf>;
    /// Whether `name` is a struct in scope (from the data type list, or found beside the file).
    fn is_struct(&mut self, name: &str, at: &Location, element: &str, diags: &mut Diags) -> bool;
    /// Loads a service port's `reference`; returns the path if it is a valid service profile.
    fn service_ref(
        &mut self,
        reference: &str,
        type_name: &str,
        at: &Location,
        diags: &mut Diags,
    ) -> Option<PathBuf>;
}

/// A resolver that loads nothing (parsing one file on its own).
pub(crate) struct NoFiles<'a> {
    pub dir: &'a Path,
}

impl Resolver for NoFiles<'_> {
    fn resolve(&self, reference: &str) -> PathBuf {
        resolve_reference(self.dir, reference)
    }
    fn data_type_refs(&mut self, refs: &[(String, Location)], _: &mut Diags) -> Vec<PathBuf> {
        refs.iter().map(|(r, _)| self.resolve(r)).collect()
    }
    fn is_struct(&mut self, _: &str, _: &Location, _: &str, _: &mut Diags) -> bool {
        false
    }
    fn service_ref(
        &mut self,
        reference: &str,
        _: &str,
        _: &Location,
        _: &mut Diags,
    ) -> Option<PathBuf> {
        Some(self.resolve(reference))
    }
}

/// `dir` joined with `reference`, with Windows separators (written by OPRoS's Windows tools)
/// turned into `/`.
pub(crate) fn resolve_reference(dir: &Path, reference: &str) -> PathBuf {
    let r = reference.trim().replace('\\', "/");
    let p = Path::new(&r);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        dir.join(p)
    }
}

/// A value read from an attribute or a child element.
#[derive(Debug, Clone)]
struct Value {
    text: String,
    loc: Location,
    element: String,
}

/// Tracks which children and attributes of an element were read, to report the rest.
struct Fields<'a> {
    el: &'a Element,
    used_children: Vec<bool>,
    used_attrs: Vec<bool>,
}

impl<'a> Fields<'a> {
    fn new(el: &'a Element) -> Self {
        Fields {
            el,
            used_children: vec![false; el.children.len()],
            used_attrs: vec![false; el.attrs.len()],
        }
    }

    /// The first child named `name`; further ones are reported and ignored.
    fn child(&mut self, name: &str, diags: &mut Diags) -> Option<&'a Element> {
        let mut first = None;
        for (i, c) in self.el.children.iter().enumerate() {
            if c.name == name {
                self.used_children[i] = true;
                if first.is_none() {
                    first = Some(c);
                } else {
                    diags.warn(
                        &c.loc,
                        name,
                        format!(
                            "appears more than once in <{}>; the first one is used",
                            self.el.name
                        ),
                    );
                }
            }
        }
        first
    }

    fn children(&mut self, name: &str) -> Vec<&'a Element> {
        let mut out = Vec::new();
        for (i, c) in self.el.children.iter().enumerate() {
            if c.name == name {
                self.used_children[i] = true;
                out.push(c);
            }
        }
        out
    }

    fn attr(&mut self, name: &str) -> Option<&'a Attr> {
        let i = self.el.attrs.iter().position(|a| a.name == name)?;
        self.used_attrs[i] = true;
        Some(&self.el.attrs[i])
    }

    fn ignore(&mut self, name: &str) {
        for (i, c) in self.el.children.iter().enumerate() {
            if c.name == name {
                self.used_children[i] = true;
            }
        }
        for (i, a) in self.el.attrs.iter().enumerate() {
            if a.name == name {
                self.used_attrs[i] = true;
            }
        }
    }

    /// An attribute or child element `name` (both forms are accepted everywhere).
    fn value(&mut self, name: &str, diags: &mut Diags) -> Option<Value> {
        let attr = self.attr(name).map(|a| Value {
            text: a.value.trim().to_string(),
            loc: a.loc.clone(),
            element: self.el.name.clone(),
        });
        let child = self.child(name, diags).map(|c| Value {
            text: leaf_text(c, diags),
            loc: c.loc.clone(),
            element: c.name.clone(),
        });
        match (attr, child) {
            (Some(a), Some(c)) => {
                if a.text != c.text {
                    diags.warn(
                        &c.loc,
                        name,
                        format!(
                            "'{name}' is given both as an attribute ('{}') and as an element ('{}'); the attribute is used",
                            shorten(&a.text),
                            shorten(&c.text)
                        ),
                    );
                }
                Some(a)
            }
            (a, c) => a.or(c),
        }
    }

    /// A value that must be present and non-empty.
    fn required(&mut self, name: &str, diags: &mut Diags) -> Option<Value> {
        match self.value(name, diags) {
            Some(v) if !v.text.is_empty() => Some(v),
            Some(v) => {
                diags.error(&v.loc, &v.element, "is empty");
                None
            }
            None => {
                diags.error(&self.el.loc, &self.el.name, format!("has no <{name}>"));
                None
            }
        }
    }

    /// Reports every child and attribute that was not read, and stray text.
    fn finish(self, diags: &mut Diags) {
        for (i, c) in self.el.children.iter().enumerate() {
            if self.used_children[i] || TOOL_ELEMENTS.contains(&c.name.as_str()) {
                continue;
            }
            match c.name.as_str() {
                "fsm" | "coordination" | "monitoring" => diags.warn(
                    &c.loc,
                    &c.name,
                    "is an OPRoS feature this platform does not support; ignored",
                ),
                _ => diags.warn(
                    &c.loc,
                    &c.name,
                    format!("is not a known element of <{}>; ignored", self.el.name),
                ),
            }
        }
        for (i, a) in self.el.attrs.iter().enumerate() {
            if !self.used_attrs[i] {
                diags.warn(
                    &a.loc,
                    &self.el.name,
                    format!("unknown attribute '{}'; ignored", a.name),
                );
            }
        }
        stray_text(self.el, diags);
    }
}

/// Reports character data inside an element that holds only elements.
fn stray_text(el: &Element, diags: &mut Diags) {
    for run in &el.runs {
        if run.after_comment {
            diags.warn(
                &run.loc,
                &el.name,
                format!(
                    "stray text '{}' after a comment (a comment closed with '-->{}'?); ignored",
                    shorten(&run.text),
                    shorten(&run.text)
                ),
            );
        } else {
            diags.warn(
                &run.loc,
                &el.name,
                format!("unexpected text '{}'; ignored", shorten(&run.text)),
            );
        }
    }
}

/// The trimmed text of an element that should hold only text.
fn leaf_text(el: &Element, diags: &mut Diags) -> String {
    for c in &el.children {
        diags.warn(
            &c.loc,
            &c.name,
            format!(
                "is unexpected inside <{}>, which holds text; ignored",
                el.name
            ),
        );
    }
    el.trimmed_text().to_string()
}

/// Reads a profile of any kind.
pub(crate) fn read_profile(
    doc: &Document,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> Option<Profile> {
    let root = &doc.root;
    let Some(kind) = ProfileKind::from_root_element(&root.name) else {
        diags.error(
            &root.loc,
            &root.name,
            format!(
                "not an OPRoS profile: the root element is <{}>, expected <component_profile>, <composite_component_profile>, <service_port_type_profile>, <data_type> or <application_profile>",
                root.name
            ),
        );
        return None;
    };
    Some(match kind {
        ProfileKind::Component => Profile::Component(read_component(root, diags, resolver)),
        ProfileKind::Composite => Profile::Composite(read_composite(root, diags, resolver)),
        ProfileKind::ServicePortType => {
            Profile::ServicePortType(read_service_type(root, diags, resolver))
        }
        ProfileKind::DataType => Profile::DataType(read_data_type(root, diags, resolver)),
        ProfileKind::Application => Profile::Application(read_application(root, diags, resolver)),
    })
}

fn file_stem(loc: &Location) -> String {
    loc.file
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("unnamed")
        .to_string()
}

// ---------------------------------------------------------------------------------------------
// component_profile

fn read_component(
    root: &Element,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> ComponentProfile {
    let mut f = Fields::new(root);
    let name = f
        .required("name", diags)
        .map(|v| v.text)
        .unwrap_or_else(|| file_stem(&root.loc));
    let description = f
        .value("description", diags)
        .map(|v| v.text)
        .unwrap_or_default();
    let implementation = match f.value("implementation", diags) {
        Some(v) if v.text.is_empty() => {
            diags.error(
                &v.loc,
                &v.element,
                "is empty; leave it out to use the profile's name",
            );
            name.clone()
        }
        Some(v) => v.text,
        None => name.clone(),
    };
    let cris_device = read_cris_device(&mut f, diags);

    // Data types first: port types are mapped against them.
    let mut refs = Vec::new();
    if let Some(list) = f.child("data_type_list", diags) {
        let mut lf = Fields::new(list);
        for r in lf.children("reference") {
            let t = leaf_text(r, diags);
            if t.is_empty() {
                diags.error(&r.loc, "reference", "is empty");
            } else {
                refs.push((t, r.loc.clone()));
            }
        }
        lf.finish(diags);
    }
    let data_type_refs = resolver.data_type_refs(&refs, diags);

    let execution = match f.child("execution_semantics", diags) {
        Some(es) => read_execution(es, diags),
        None => {
            diags.error(
                &root.loc,
                &root.name,
                "has no <execution_semantics>; give <type>periodic</type> (with <period>), aperiodic or passive",
            );
            placeholder_execution(&root.loc)
        }
    };

    let mut properties = Vec::new();
    if let Some(props) = f.child("properties", diags) {
        properties = read_properties(props, diags);
    }

    let mut data_ports = Vec::new();
    let mut event_ports = Vec::new();
    let mut service_ports = Vec::new();
    if let Some(ports) = f.child("ports", diags) {
        let mut pf = Fields::new(ports);
        for p in pf.children("data_port") {
            if let Some(dp) = read_flow_port(p, PortKind::Data, diags, resolver) {
                data_ports.push(DataPort {
                    loc: dp.loc,
                    name: dp.name,
                    data_type: dp.data_type,
                    usage: dp.usage,
                    queue: dp.queue,
                });
            }
        }
        for p in pf.children("event_port") {
            if let Some(ep) = read_flow_port(p, PortKind::Event, diags, resolver) {
                event_ports.push(EventPort {
                    loc: ep.loc,
                    name: ep.name,
                    data_type: ep.data_type,
                    usage: ep.usage,
                    queue: ep.queue,
                });
            }
        }
        for p in pf.children("service_port") {
            if let Some(sp) = read_service_port(p, diags, resolver) {
                service_ports.push(sp);
            }
        }
        pf.finish(diags);
    }

    let mut exported_vars = Vec::new();
    if let Some(exports) = f.child("exports", diags) {
        diags.warn(
            &exports.loc,
            "exports",
            "declares OPRoS monitoring variables (exports/var), which are not part of the component profile schema and not used by this platform; ignored",
        );
        let mut ef = Fields::new(exports);
        for v in ef.children("var") {
            let mut vf = Fields::new(v);
            let name = vf.value("name", diags).map(|v| v.text).unwrap_or_default();
            let type_name = vf.value("type", diags).map(|v| v.text).unwrap_or_default();
            vf.finish(diags);
            exported_vars.push(ExportedVar { name, type_name });
        }
        ef.finish(diags);
    }
    f.finish(diags);

    // Port names: unique within a kind (an error), and preferably across kinds (a warning).
    let mut seen: Vec<(PortKind, &str, &Location)> = Vec::new();
    let all: Vec<(PortKind, &str, &Location)> = data_ports
        .iter()
        .map(|p| (PortKind::Data, p.name.as_str(), &p.loc))
        .chain(
            event_ports
                .iter()
                .map(|p| (PortKind::Event, p.name.as_str(), &p.loc)),
        )
        .chain(
            service_ports
                .iter()
                .map(|p| (PortKind::Service, p.name.as_str(), &p.loc)),
        )
        .collect();
    for (kind, pname, loc) in all {
        if let Some((k0, _, l0)) = seen.iter().find(|(_, n, _)| *n == pname) {
            if *k0 == kind {
                diags.error(
                    loc,
                    kind.element(),
                    format!(
                        "duplicate {kind} port name '{pname}' (first declared at {}:{})",
                        l0.line, l0.column
                    ),
                );
            } else {
                diags.warn(
                    loc,
                    kind.element(),
                    format!(
                        "{kind} port '{pname}' has the same name as the {k0} port at {}:{}; connections must name the port_type",
                        l0.line, l0.column
                    ),
                );
            }
        }
        seen.push((kind, pname, loc));
    }

    ComponentProfile {
        loc: root.loc.clone(),
        name,
        description,
        implementation,
        execution,
        properties,
        data_ports,
        event_ports,
        service_ports,
        data_type_refs,
        cris_device,
        exported_vars,
    }
}

fn read_cris_device(f: &mut Fields<'_>, diags: &mut Diags) -> Option<String> {
    let v = f.value("cris_device", diags)?;
    if v.text.is_empty() {
        diags.error(
            &v.loc,
            &v.element,
            "is empty; name a device such as 'sim' or 'create2:serial:/dev/ttyUSB0@115200'",
        );
        return None;
    }
    if v.text.chars().any(char::is_whitespace) {
        diags.error(
            &v.loc,
            &v.element,
            format!("'{}' contains whitespace", shorten(&v.text)),
        );
        return None;
    }
    Some(v.text)
}

fn read_properties(props: &Element, diags: &mut Diags) -> Vec<Property> {
    let mut pf = Fields::new(props);
    let mut out: Vec<Property> = Vec::new();
    let mut locs: Vec<Location> = Vec::new();
    for p in pf.children("property") {
        let mut f = Fields::new(p);
        let Some(name) = f.required("name", diags) else {
            f.finish(diags);
            continue;
        };
        let type_name = f.value("type", diags).map(|v| v.text);
        // The value is the element's text (or a `value` attribute/child).
        let value = match f.value("value", diags) {
            Some(v) => v.text,
            None => p.trimmed_text().to_string(),
        };
        // Text is the value here, not stray text: do not let `finish` report it.
        for (i, c) in p.children.iter().enumerate() {
            if !f.used_children[i] && !TOOL_ELEMENTS.contains(&c.name.as_str()) {
                diags.warn(
                    &c.loc,
                    &c.name,
                    "is not a known element of <property>; ignored".to_string(),
                );
            }
        }
        for (i, a) in p.attrs.iter().enumerate() {
            if !f.used_attrs[i] {
                diags.warn(
                    &a.loc,
                    "property",
                    format!("unknown attribute '{}'; ignored", a.name),
                );
            }
        }
        if let Some(t) = &type_name
            && let Some(msg) = property_value_problem(t, &value)
        {
            diags.warn(
                &p.loc,
                "property",
                format!("property '{}': {msg}", name.text),
            );
        }
        if let Some(i) = out.iter().position(|q| q.name == name.text) {
            diags.error(
                &p.loc,
                "property",
                format!(
                    "duplicate property '{}' (first at {}:{})",
                    name.text, locs[i].line, locs[i].column
                ),
            );
            continue;
        }
        locs.push(p.loc.clone());
        out.push(Property {
            name: name.text,
            type_name,
            value,
        });
    }
    pf.finish(diags);
    out
}

/// Whether a property value fits its declared type (only the primitive types are checked).
fn property_value_problem(type_name: &str, value: &str) -> Option<String> {
    let canonical = types::primitive(&types::normalize(type_name))?;
    let v = value.trim();
    let ok = match canonical {
        "bool" => matches!(
            v.to_ascii_lowercase().as_str(),
            "true" | "false" | "0" | "1"
        ),
        "i8" => v.parse::<i8>().is_ok(),
        "u8" => v.parse::<u8>().is_ok(),
        "i16" => v.parse::<i16>().is_ok(),
        "u16" => v.parse::<u16>().is_ok(),
        "i32" => v.parse::<i32>().is_ok(),
        "u32" => v.parse::<u32>().is_ok(),
        "i64" => v.parse::<i64>().is_ok(),
        "u64" => v.parse::<u64>().is_ok(),
        "f32" | "f64" => v.parse::<f64>().is_ok(),
        _ => true,
    };
    (!ok).then(|| format!("value '{}' is not a valid {type_name}", shorten(v)))
}

fn placeholder_execution(loc: &Location) -> ExecutionSemantics {
    ExecutionSemantics {
        loc: loc.clone(),
        kind: ExecutionType::Passive,
        period_ms: None,
        priority: None,
        policy: None,
        instance_creation: None,
        lifecycle_type: None,
        core: None,
        deadline: None,
        budget: None,
        overrun_policy: None,
        mode: ExecutionMode::Passive,
    }
}

/// Parses a duration in milliseconds: `200`, `0.5`, `12.25`, optionally followed by `ms`.
pub(crate) fn parse_ms(s: &str) -> Result<Duration, String> {
    let t = s.trim();
    let t = t.strip_suffix("ms").map(str::trim_end).unwrap_or(t);
    if t.is_empty() {
        return Err("is empty".into());
    }
    if t.starts_with('-') {
        return Err(format!("'{t}' is negative"));
    }
    let (int, frac) = match t.split_once('.') {
        Some((i, f)) => (i, f),
        None => (t, ""),
    };
    if (int.is_empty() && frac.is_empty())
        || !int.bytes().all(|b| b.is_ascii_digit())
        || !frac.bytes().all(|b| b.is_ascii_digit())
    {
        return Err(format!("'{}' is not a number of milliseconds", shorten(t)));
    }
    if frac.len() > 6 {
        return Err(format!("'{t}' is finer than 1 ns"));
    }
    let ms: u64 = if int.is_empty() {
        0
    } else {
        int.parse()
            .map_err(|_| format!("'{}' is too large", shorten(t)))?
    };
    let mut frac_ns: u64 = 0;
    for (i, b) in frac.bytes().enumerate() {
        frac_ns += u64::from(b - b'0') * 10u64.pow(5 - u32::try_from(i).unwrap_or(5));
    }
    let ns = ms
        .checked_mul(1_000_000)
        .and_then(|n| n.checked_add(frac_ns))
        .ok_or_else(|| format!("'{}' is too large", shorten(t)))?;
    Ok(Duration::from_nanos(ns))
}

fn read_execution(es: &Element, diags: &mut Diags) -> ExecutionSemantics {
    let mut f = Fields::new(es);
    let mut exec = placeholder_execution(&es.loc);

    let kind = match f.required("type", diags) {
        Some(v) => match ExecutionType::parse(&v.text) {
            Some(k) => k,
            None => {
                diags.error(
                    &v.loc,
                    &v.element,
                    format!(
                        "unknown execution type '{}'; expected periodic, periodic-shared, periodic-exclusive, aperiodic (non-periodic) or passive",
                        shorten(&v.text)
                    ),
                );
                ExecutionType::Passive
            }
        },
        None => ExecutionType::Passive,
    };
    exec.kind = kind;

    // period
    let mut period = None;
    match f.value("period", diags) {
        Some(v) => match parse_ms(&v.text) {
            Ok(d) if d.is_zero() => diags.error(
                &v.loc,
                &v.element,
                format!(
                    "period must be greater than 0 ms (it is '{}')",
                    shorten(&v.text)
                ),
            ),
            Ok(d) => {
                exec.period_ms = Some(d.as_secs_f64() * 1000.0);
                if kind.is_periodic() {
                    period = Some(d);
                } else {
                    diags.warn(
                        &v.loc,
                        &v.element,
                        "a period only applies to periodic components; ignored",
                    );
                }
            }
            Err(e) => {
                if v.text.trim().starts_with('-') {
                    diags.error(
                        &v.loc,
                        &v.element,
                        format!("period must be greater than 0 ms: {e}"),
                    );
                } else {
                    diags.error(&v.loc, &v.element, format!("period {e}"));
                }
            }
        },
        None if kind.is_periodic() => diags.error(
            &es.loc,
            "execution_semantics",
            "a periodic component needs a <period> (in ms)",
        ),
        None => {}
    }

    // policy
    let policy = f.value("policy", diags).and_then(|v| match SchedPolicy::parse(&v.text) {
        Some(p) => Some((p, v)),
        None => {
            diags.error(
                &v.loc,
                &v.element,
                format!("unknown scheduling policy '{}'; expected SCHED_FIFO, SCHED_RR or SCHED_OTHER", shorten(&v.text)),
            );
            None
        }
    });
    exec.policy = policy.as_ref().map(|(p, _)| *p);

    // priority
    let priority_v = f.value("priority", diags);
    let mut priority_raw = None;
    if let Some(v) = &priority_v {
        match v.text.parse::<i64>() {
            Ok(p) => priority_raw = Some(p),
            Err(_) => diags.error(
                &v.loc,
                &v.element,
                format!("priority '{}' is not an integer", shorten(&v.text)),
            ),
        }
    }
    exec.priority = priority_raw;

    // The policy: as written; otherwise SCHED_FIFO for periodic components and for threads that
    // name a priority, SCHED_OTHER for threads that do not.
    let effective_policy = match (&policy, kind) {
        (Some((p, _)), _) => *p,
        (None, ExecutionType::Aperiodic) if priority_raw.is_none() => SchedPolicy::Other,
        (None, _) => SchedPolicy::Fifo,
    };
    let mut priority: u8 = match effective_policy {
        SchedPolicy::Other => 0,
        _ => DEFAULT_PRIORITY,
    };
    if kind == ExecutionType::Passive {
        if let Some(v) = &priority_v {
            diags.warn(
                &v.loc,
                &v.element,
                "a passive component has no thread; its priority is ignored",
            );
        }
        if let Some((_, v)) = &policy {
            diags.warn(
                &v.loc,
                &v.element,
                "a passive component has no thread; its policy is ignored",
            );
        }
    } else if let (Some(p), Some(v)) = (priority_raw, &priority_v) {
        let range = effective_policy.priority_range();
        if effective_policy == SchedPolicy::Other {
            if p != 0 {
                diags.warn(
                    &v.loc,
                    &v.element,
                    format!("priority {p} is ignored under SCHED_OTHER; give <policy>SCHED_FIFO</policy> for a real-time priority"),
                );
            }
        } else if p < i64::from(*range.start()) || p > i64::from(*range.end()) {
            diags.error(
                &v.loc,
                &v.element,
                format!(
                    "priority {p} is out of range for {effective_policy} ({}..={}); the profile priority is the Linux real-time priority",
                    range.start(),
                    range.end()
                ),
            );
        } else {
            priority = u8::try_from(p).unwrap_or(DEFAULT_PRIORITY);
            if p == i64::from(*range.end()) {
                diags.warn(
                    &v.loc,
                    &v.element,
                    format!("priority {p} leaves no higher priority for the deadline monitor; use at most {}", range.end() - 1),
                );
            }
        }
    }

    // instance_creation / creation_type / lifecycle_type: kept for information.
    let creation = f.child("instance_creation", diags).map(|c| {
        diags.warn(
            &c.loc,
            "instance_creation",
            "is read as <creation_type>, the element the OPRoS engine reads (it ignored <instance_creation>)",
        );
        (leaf_text(c, diags), c.loc.clone())
    });
    let creation = creation.or_else(|| {
        f.child("creation_type", diags)
            .map(|c| (leaf_text(c, diags), c.loc.clone()))
    });
    if let Some((c, loc)) = &creation
        && !c.eq_ignore_ascii_case("singleton")
        && !c.is_empty()
    {
        diags.warn(
            loc,
            "creation_type",
            format!(
                "creation type '{}': every subcomponent is one instance here (singleton)",
                shorten(c)
            ),
        );
    }
    exec.instance_creation = creation.map(|(c, _)| c);
    exec.lifecycle_type = f.value("lifecycle_type", diags).map(|v| v.text);

    // Our additions.
    let core = f.value("core", diags).and_then(|v| {
        let t = v.text.to_ascii_lowercase();
        let c = match t.as_str() {
            "auto" => Some(CoreSelection::Auto),
            "none" | "unpinned" | "any" => Some(CoreSelection::Unpinned),
            n => n.parse::<usize>().ok().map(CoreSelection::Pinned),
        };
        if c.is_none() {
            diags.error(
                &v.loc,
                &v.element,
                format!(
                    "core '{}' is not a core number, 'auto' or 'none'",
                    shorten(&v.text)
                ),
            );
        }
        if kind == ExecutionType::Passive && c.is_some() {
            diags.warn(
                &v.loc,
                &v.element,
                "a passive component has no thread; <core> is ignored",
            );
        }
        c
    });
    exec.core = core;
    let ms_field =
        |name: &str, f: &mut Fields<'_>, diags: &mut Diags| -> Option<(Duration, Value)> {
            let v = f.value(name, diags)?;
            match parse_ms(&v.text) {
                Ok(d) if d.is_zero() => {
                    diags.error(
                        &v.loc,
                        &v.element,
                        format!("{name} must be greater than 0 ms"),
                    );
                    None
                }
                Ok(d) => {
                    if !kind.is_periodic() {
                        diags.warn(
                            &v.loc,
                            &v.element,
                            format!("a {name} only applies to periodic components; ignored"),
                        );
                        return None;
                    }
                    Some((d, v))
                }
                Err(e) => {
                    diags.error(&v.loc, &v.element, format!("{name} {e}"));
                    None
                }
            }
        };
    let deadline = ms_field("deadline", &mut f, diags);
    let budget = ms_field("budget", &mut f, diags);
    if let (Some((d, v)), Some(p)) = (&deadline, period)
        && *d > p
    {
        diags.error(
            &v.loc,
            &v.element,
            format!(
                "deadline {} exceeds the period {}; a release must finish before the next one",
                fmt_duration(*d),
                fmt_duration(p)
            ),
        );
    }
    if let (Some((b, v)), Some(p)) = (&budget, period) {
        let limit = deadline.as_ref().map(|(d, _)| *d).unwrap_or(p);
        if *b > limit {
            diags.warn(
                &v.loc,
                &v.element,
                format!("budget {} exceeds the deadline {}; every cycle would count as a budget overrun", fmt_duration(*b), fmt_duration(limit)),
            );
        }
    }
    exec.deadline = deadline.as_ref().map(|(d, _)| *d);
    exec.budget = budget.as_ref().map(|(d, _)| *d);
    let overrun = f.value("overrun_policy", diags).and_then(|v| {
        let p = MigrationPolicy::parse(&v.text);
        if p.is_none() {
            diags.error(
                &v.loc,
                &v.element,
                format!(
                    "overrun_policy '{}' is not migrate, stop or ignore",
                    shorten(&v.text)
                ),
            );
        } else if !kind.is_periodic() {
            diags.warn(
                &v.loc,
                &v.element,
                "an overrun policy only applies to periodic components; ignored",
            );
            return None;
        }
        p
    });
    exec.overrun_policy = overrun;
    f.finish(diags);

    exec.mode = match kind {
        ExecutionType::Periodic
        | ExecutionType::PeriodicShared
        | ExecutionType::PeriodicExclusive => ExecutionMode::Periodic(PeriodicSpec {
            period: period.unwrap_or(Duration::from_millis(1)),
            priority,
            policy: effective_policy,
            exclusive: kind == ExecutionType::PeriodicExclusive,
            core: core.unwrap_or(CoreSelection::Auto),
            deadline: exec.deadline,
            budget: exec.budget,
            on_overrun: overrun.unwrap_or(MigrationPolicy::Migrate),
        }),
        ExecutionType::Aperiodic => ExecutionMode::NonPeriodic {
            priority,
            policy: effective_policy,
            core: core.unwrap_or(CoreSelection::Unpinned),
        },
        ExecutionType::Passive => ExecutionMode::Passive,
    };
    exec
}

/// Formats a duration the way profiles write it (ms), with finer units when needed.
pub fn fmt_duration(d: Duration) -> String {
    let ns = d.as_nanos();
    if ns.is_multiple_of(1_000_000) {
        format!("{} ms", ns / 1_000_000)
    } else if ns.is_multiple_of(1_000) {
        format!("{} us", ns / 1_000)
    } else {
        format!("{ns} ns")
    }
}

struct FlowPort {
    loc: Location,
    name: String,
    data_type: TypeName,
    usage: PortDirection,
    queue: Option<QueueSpec>,
}

/// Splits a port name into lower-case words (`UserDataOut` → user, data, out).
fn name_words(name: &str) -> Vec<String> {
    let mut words = Vec::new();
    let mut cur = String::new();
    let chars: Vec<char> = name.chars().collect();
    for (i, &c) in chars.iter().enumerate() {
        if !c.is_alphanumeric() {
            if !cur.is_empty() {
                words.push(std::mem::take(&mut cur));
            }
            continue;
        }
        let boundary = c.is_uppercase()
            && i > 0
            && (chars[i - 1].is_lowercase()
                || chars[i - 1].is_ascii_digit()
                || (chars[i - 1].is_uppercase()
                    && chars.get(i + 1).is_some_and(|n| n.is_lowercase())));
        if boundary && !cur.is_empty() {
            words.push(std::mem::take(&mut cur));
        }
        cur.extend(c.to_lowercase());
    }
    if !cur.is_empty() {
        words.push(cur);
    }
    words
}

fn read_flow_port(
    p: &Element,
    kind: PortKind,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> Option<FlowPort> {
    let mut f = Fields::new(p);
    let el = kind.element();
    let name = f.required("name", diags);
    let usage_v = f.required("usage", diags);
    let type_v = f.required("data_type", diags);
    let usage = usage_v
        .as_ref()
        .and_then(|v| match PortDirection::parse(&v.text) {
            Some(d @ (PortDirection::Input | PortDirection::Output)) => Some(d),
            _ => {
                diags.error(
                    &v.loc,
                    &v.element,
                    format!(
                        "{kind} port usage '{}' is not input or output",
                        shorten(&v.text)
                    ),
                );
                None
            }
        });

    // Queue settings: `policy` + `policy_param name="size"` (OPRoS tools) or
    // `queueing_policy` + `queue_size` (OPRoS engine).
    let policy_v = f.value("policy", diags);
    let qpolicy_v = f.value("queueing_policy", diags);
    let policy_v = match (policy_v, qpolicy_v) {
        (Some(a), Some(b)) => {
            diags.warn(
                &b.loc,
                &b.element,
                "both <policy> and <queueing_policy> are given; <policy> is used",
            );
            Some(a)
        }
        (a, b) => a.or(b),
    };
    let mut size_v: Option<Value> = None;
    for pp in f.children("policy_param") {
        let mut pf = Fields::new(pp);
        let pname = pf.value("name", diags);
        let value = pp.trimmed_text().to_string();
        pf.ignore("value");
        for (i, c) in pp.children.iter().enumerate() {
            if !pf.used_children[i] {
                diags.warn(
                    &c.loc,
                    &c.name,
                    "is not a known element of <policy_param>; ignored".to_string(),
                );
            }
        }
        match pname {
            Some(n) if n.text == "size" => {
                size_v = Some(Value {
                    text: value,
                    loc: pp.loc.clone(),
                    element: "policy_param".into(),
                })
            }
            Some(n) => diags.warn(
                &pp.loc,
                "policy_param",
                format!(
                    "unknown policy_param '{}' (only 'size' is known); ignored",
                    shorten(&n.text)
                ),
            ),
            None => diags.warn(&pp.loc, "policy_param", "has no name; ignored"),
        }
    }
    if let Some(q) = f.value("queue_size", diags) {
        if size_v.is_some() {
            diags.warn(&q.loc, &q.element, "both <policy_param name=\"size\"> and <queue_size> are given; the policy_param is used");
        } else {
            size_v = Some(q);
        }
    }
    f.finish(diags);

    let name = name?;
    let usage = usage?;
    let type_v = type_v?;

    let mut is_struct = |n: &str| resolver.is_struct(n, &type_v.loc, &type_v.element, diags);
    let data_type = match types::map_type(&type_v.text, &mut is_struct) {
        Ok(t) => t,
        Err(e) => {
            diags.error(&type_v.loc, &type_v.element, e.to_string());
            return None;
        }
    };
    if data_type.kind == TypeKind::Unmapped {
        diags.warn(
            &type_v.loc,
            &type_v.element,
            format!(
                "type '{}' is neither a C++ type this platform maps nor a struct of a data_type profile; a Rust payload type named '{}' must be registered",
                data_type.original,
                data_type.registered_type_needed().unwrap_or(&data_type.canonical)
            ),
        );
    }

    let words = name_words(&name.text);
    let has = |w: &[&str]| words.iter().any(|x| w.contains(&x.as_str()));
    if usage == PortDirection::Input && has(&["out", "output"]) && !has(&["in", "input"]) {
        diags.warn(
            &p.loc,
            el,
            format!(
                "'{}' is named like an output but declared as input",
                name.text
            ),
        );
    } else if usage == PortDirection::Output && has(&["in", "input"]) && !has(&["out", "output"]) {
        diags.warn(
            &p.loc,
            el,
            format!(
                "'{}' is named like an input but declared as output",
                name.text
            ),
        );
    }

    let queue = if usage == PortDirection::Input {
        Some(read_queue(kind, policy_v.as_ref(), size_v.as_ref(), diags))
    } else {
        for v in policy_v.iter().chain(size_v.iter()) {
            diags.warn(
                &v.loc,
                &v.element,
                "queue settings apply to input ports; ignored on an output port",
            );
        }
        None
    };

    Some(FlowPort {
        loc: p.loc.clone(),
        name: name.text,
        data_type,
        usage,
        queue,
    })
}

fn read_queue(
    kind: PortKind,
    policy_v: Option<&Value>,
    size_v: Option<&Value>,
    diags: &mut Diags,
) -> QueueSpec {
    let default = if kind == PortKind::Event {
        QueueSpec::EVENT_DEFAULT
    } else {
        QueueSpec::DATA_DEFAULT
    };
    let policy = match policy_v {
        None => None,
        Some(v) => match QueuePolicy::parse(&v.text) {
            Some(p) => Some(p),
            None if v.text.trim().eq_ignore_ascii_case("UFIFO")
                || v.text.trim().eq_ignore_ascii_case("OPROS_UFIFO") =>
            {
                diags.warn(
                    &v.loc,
                    &v.element,
                    "an unbounded FIFO (UFIFO) becomes a bounded FIFO (give its size with <policy_param name=\"size\">)",
                );
                Some(QueuePolicy::Fifo)
            }
            None => {
                diags.error(
                    &v.loc,
                    &v.element,
                    format!(
                        "queue policy '{}' is not FIFO, LIFO or LAST",
                        shorten(&v.text)
                    ),
                );
                None
            }
        },
    };
    let size = size_v.and_then(|v| match v.text.trim().parse::<u32>() {
        Ok(0) => {
            diags.error(&v.loc, &v.element, "queue size must be at least 1");
            None
        }
        Ok(n) => Some(n),
        Err(_) => {
            diags.error(
                &v.loc,
                &v.element,
                format!(
                    "queue size '{}' is not a positive integer",
                    shorten(&v.text)
                ),
            );
            None
        }
    });
    apply_queue(
        default,
        policy,
        size,
        size_v.map(|v| (&v.loc, v.element.as_str())),
        diags,
    )
}

/// Applies a policy and size (either may be absent) to `base`.
pub(crate) fn apply_queue(
    base: QueueSpec,
    policy: Option<QueuePolicy>,
    size: Option<u32>,
    size_at: Option<(&Location, &str)>,
    diags: &mut Diags,
) -> QueueSpec {
    let policy = policy.unwrap_or(base.policy);
    let size = match (policy, size) {
        (QueuePolicy::Last, Some(n)) if n > 1 => {
            if let Some((loc, el)) = size_at {
                diags.warn(
                    loc,
                    el,
                    format!("a LAST queue keeps only the latest value; size {n} is ignored"),
                );
            }
            1
        }
        (QueuePolicy::Last, _) => 1,
        (_, Some(n)) => n,
        (_, None) if base.policy == QueuePolicy::Last => DEFAULT_QUEUE_SIZE,
        (_, None) => base.size,
    };
    QueueSpec { policy, size }
}

fn read_service_port(
    p: &Element,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> Option<ServicePort> {
    let mut f = Fields::new(p);
    let name = f.required("name", diags);
    let type_v = f.required("type", diags);
    let usage_v = f.required("usage", diags);
    let reference_v = f.value("reference", diags);
    f.finish(diags);
    let usage = usage_v
        .as_ref()
        .and_then(|v| match PortDirection::parse(&v.text) {
            Some(d @ (PortDirection::Provided | PortDirection::Required)) => Some(d),
            _ => {
                diags.error(
                    &v.loc,
                    &v.element,
                    format!(
                        "service port usage '{}' is not provided or required",
                        shorten(&v.text)
                    ),
                );
                None
            }
        });
    let (name, type_v, usage) = (name?, type_v?, usage?);
    let (reference, reference_path) = match reference_v {
        Some(r) if !r.text.is_empty() => {
            let path = resolver.service_ref(&r.text, &type_v.text, &r.loc, diags);
            (Some(r.text), path)
        }
        Some(r) => {
            diags.warn(
                &r.loc,
                &r.element,
                "empty <reference>; the service type's methods are not checked",
            );
            (None, None)
        }
        None => (None, None),
    };
    Some(ServicePort {
        loc: p.loc.clone(),
        name: name.text,
        type_name: type_v.text,
        usage,
        reference,
        reference_path,
    })
}

// ---------------------------------------------------------------------------------------------
// service_port_type_profile

fn read_service_type(
    root: &Element,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> ServicePortTypeProfile {
    let mut f = Fields::new(root);
    let spts = f.children("service_port_type");
    f.finish(diags);
    let mut out = ServicePortTypeProfile {
        loc: root.loc.clone(),
        type_name: file_stem(&root.loc),
        methods: Vec::new(),
    };
    let Some(spt) = spts.first() else {
        diags.error(&root.loc, &root.name, "has no <service_port_type>");
        return out;
    };
    for extra in spts.iter().skip(1) {
        diags.warn(
            &extra.loc,
            "service_port_type",
            "only the first <service_port_type> of a profile is used",
        );
    }
    let mut sf = Fields::new(spt);
    if let Some(n) = sf.required("type_name", diags) {
        out.type_name = n.text;
    }
    let mut names: Vec<(String, Location)> = Vec::new();
    for m in sf.children("method") {
        let mut mf = Fields::new(m);
        let name = mf.required("name", diags);
        let ret = mf.value("return_type", diags);
        let call = mf.value("call_type", diags);
        let params_el = mf.children("param");
        mf.finish(diags);
        let Some(name) = name else { continue };
        if let Some((_, l0)) = names.iter().find(|(n, _)| *n == name.text) {
            diags.error(
                &m.loc,
                "method",
                format!(
                    "duplicate method '{}' (first at {}:{}); methods are called by name",
                    name.text, l0.line, l0.column
                ),
            );
            continue;
        }
        names.push((name.text.clone(), m.loc.clone()));
        let return_type = match &ret {
            Some(v) => {
                let mut is_struct = |n: &str| resolver.is_struct(n, &v.loc, &v.element, diags);
                match types::map_return_type(&v.text, &mut is_struct) {
                    Ok(t) => t,
                    Err(e) => {
                        diags.error(&v.loc, &v.element, e.to_string());
                        continue;
                    }
                }
            }
            None => {
                diags.warn(
                    &m.loc,
                    "method",
                    format!("method '{}' has no return_type; void is assumed", name.text),
                );
                void_type()
            }
        };
        let call_type = match &call {
            None => CallType::Blocking,
            Some(v) => match v.text.to_ascii_lowercase().as_str() {
                "blocking" | "" => CallType::Blocking,
                "nonblocking" | "non-blocking" | "non_blocking" => CallType::NonBlocking,
                _ => {
                    diags.error(
                        &v.loc,
                        &v.element,
                        format!(
                            "call_type '{}' is not blocking or nonblocking",
                            shorten(&v.text)
                        ),
                    );
                    CallType::Blocking
                }
            },
        };
        if call_type == CallType::NonBlocking && return_type.canonical != "()" {
            diags.warn(
                &m.loc,
                "method",
                format!(
                    "nonblocking method '{}' returns {}; a nonblocking call returns no value",
                    name.text, return_type.original
                ),
            );
        }
        let mut params: Vec<(Param, Location)> = Vec::new();
        for (pos, pe) in params_el.iter().enumerate() {
            let mut pf = Fields::new(pe);
            let index_v = pf.value("index", diags);
            let type_v = pf.required("type", diags);
            let pname = pf.value("name", diags).map(|v| v.text).unwrap_or_default();
            pf.ignore("default");
            pf.finish(diags);
            let index = match &index_v {
                Some(v) => match v.text.parse::<u32>() {
                    Ok(i) => i,
                    Err(_) => {
                        diags.error(
                            &v.loc,
                            &v.element,
                            format!("param index '{}' is not a number", shorten(&v.text)),
                        );
                        continue;
                    }
                },
                None => u32::try_from(pos + 1).unwrap_or(u32::MAX),
            };
            let Some(type_v) = type_v else { continue };
            let mut is_struct =
                |n: &str| resolver.is_struct(n, &type_v.loc, &type_v.element, diags);
            let type_name = match types::map_type(&type_v.text, &mut is_struct) {
                Ok(t) => t,
                Err(e) => {
                    diags.error(&type_v.loc, &type_v.element, e.to_string());
                    continue;
                }
            };
            if let Some((_, l0)) = params.iter().find(|(p, _)| p.index == index) {
                diags.error(
                    &pe.loc,
                    "param",
                    format!(
                        "duplicate param index {index} (first at {}:{})",
                        l0.line, l0.column
                    ),
                );
                continue;
            }
            params.push((
                Param {
                    index,
                    type_name,
                    name: pname,
                },
                pe.loc.clone(),
            ));
        }
        params.sort_by_key(|(p, _)| p.index);
        out.methods.push(Method {
            loc: m.loc.clone(),
            name: name.text,
            return_type,
            call_type,
            params: params.into_iter().map(|(p, _)| p).collect(),
        });
    }
    sf.finish(diags);
    out
}

fn void_type() -> TypeName {
    TypeName {
        original: "void".into(),
        canonical: "()".into(),
        is_slice: false,
        kind: TypeKind::Primitive,
        element: None,
    }
}

// ---------------------------------------------------------------------------------------------
// data_type

fn read_data_type(
    root: &Element,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> DataTypeProfile {
    let mut f = Fields::new(root);
    let structs_el = f.children("struct");
    f.finish(diags);
    // Names of this file's structs are in scope for its items.
    let mut local: Vec<(String, Location)> = Vec::new();
    for s in &structs_el {
        if let Some(a) = s.attrs.iter().find(|a| a.name == "name") {
            local.push((a.value.trim().to_string(), s.loc.clone()));
        }
    }
    let mut structs: Vec<StructDef> = Vec::new();
    for s in structs_el {
        let mut sf = Fields::new(s);
        let Some(name) = sf.required("name", diags) else {
            sf.finish(diags);
            continue;
        };
        if let Some(prev) = structs.iter().find(|p| p.name == name.text) {
            diags.error(
                &s.loc,
                "struct",
                format!(
                    "duplicate struct '{}' (first at {}:{})",
                    name.text, prev.loc.line, prev.loc.column
                ),
            );
            sf.finish(diags);
            continue;
        }
        let mut items: Vec<StructItem> = Vec::new();
        for it in sf.children("item") {
            let mut itf = Fields::new(it);
            let type_v = itf.required("type", diags);
            let default = itf.value("default", diags).map(|v| v.text);
            // The item's name is its text (OPRoS) or a `name` attribute.
            let iname = match itf.attr("name") {
                Some(a) => a.value.trim().to_string(),
                None => it.trimmed_text().to_string(),
            };
            for (i, c) in it.children.iter().enumerate() {
                if !itf.used_children[i] && !TOOL_ELEMENTS.contains(&c.name.as_str()) {
                    diags.warn(
                        &c.loc,
                        &c.name,
                        "is not a known element of <item>; ignored".to_string(),
                    );
                }
            }
            for (i, a) in it.attrs.iter().enumerate() {
                if !itf.used_attrs[i] {
                    diags.warn(
                        &a.loc,
                        "item",
                        format!("unknown attribute '{}'; ignored", a.name),
                    );
                }
            }
            let Some(type_v) = type_v else { continue };
            if iname.is_empty() {
                diags.error(
                    &it.loc,
                    "item",
                    "has no name (write it as the element's text)",
                );
                continue;
            }
            if let Some(prev) = items.iter().find(|p| p.name == iname) {
                diags.error(
                    &it.loc,
                    "item",
                    format!(
                        "duplicate item '{iname}' in struct '{}' (first at {}:{})",
                        name.text, prev.loc.line, prev.loc.column
                    ),
                );
                continue;
            }
            let mut is_struct = |n: &str| {
                local.iter().any(|(l, _)| l == n)
                    || resolver.is_struct(n, &type_v.loc, "item", diags)
            };
            let type_name = match types::map_type(&type_v.text, &mut is_struct) {
                Ok(t) => t,
                Err(e) => {
                    diags.error(&type_v.loc, "item", e.to_string());
                    continue;
                }
            };
            if type_name.canonical == name.text {
                diags.error(
                    &it.loc,
                    "item",
                    format!("struct '{}' cannot contain itself", name.text),
                );
                continue;
            }
            if type_name.kind == TypeKind::Unmapped {
                diags.warn(
                    &type_v.loc,
                    "item",
                    format!(
                        "item '{iname}': type '{}' is neither a mapped C++ type nor a known struct; a Rust type of that name must exist",
                        type_name.original
                    ),
                );
            }
            items.push(StructItem {
                loc: it.loc.clone(),
                name: iname,
                type_name,
                default,
            });
        }
        sf.finish(diags);
        if items.is_empty() {
            diags.warn(
                &s.loc,
                "struct",
                format!("struct '{}' has no items", name.text),
            );
        }
        structs.push(StructDef {
            loc: s.loc.clone(),
            name: name.text,
            items,
        });
    }
    if structs.is_empty() {
        diags.warn(&root.loc, &root.name, "declares no <struct>");
    }
    DataTypeProfile {
        loc: root.loc.clone(),
        structs,
    }
}

// ---------------------------------------------------------------------------------------------
// application_profile and composite_component_profile

fn read_subcomponents(
    el: &Element,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> Vec<Subcomponent> {
    let mut f = Fields::new(el);
    let mut out = Vec::new();
    for s in f.children("subcomponent") {
        let mut sf = Fields::new(s);
        let name = sf.required("name", diags);
        let node_id = sf.value("node_id", diags).and_then(|v| {
            if v.text.is_empty() {
                diags.warn(
                    &v.loc,
                    &v.element,
                    "empty <node_id>; the default node is used",
                );
                None
            } else {
                Some(v.text)
            }
        });
        let reference = sf.required("reference", diags);
        let cris_device = read_cris_device(&mut sf, diags);
        sf.ignore("type");
        sf.finish(diags);
        let (Some(name), Some(reference)) = (name, reference) else {
            continue;
        };
        out.push(Subcomponent {
            loc: s.loc.clone(),
            name: name.text,
            node_id,
            reference_path: resolver.resolve(&reference.text),
            reference: reference.text,
            reference_loc: reference.loc,
            cris_device,
        });
    }
    f.finish(diags);
    out
}

fn read_endpoint(
    parent: &Element,
    which: &str,
    f: &mut Fields<'_>,
    diags: &mut Diags,
) -> Option<Endpoint> {
    let Some(e) = f.child(which, diags) else {
        diags.error(&parent.loc, "port_connection", format!("has no <{which}>"));
        return None;
    };
    let mut ef = Fields::new(e);
    let component = ef.required("component_name", diags);
    let port = ef.required("port_name", diags);
    ef.finish(diags);
    Some(Endpoint {
        loc: e.loc.clone(),
        component_name: component?.text,
        port_name: port?.text,
    })
}

fn read_connections(el: &Element, diags: &mut Diags) -> Vec<PortConnection> {
    let mut f = Fields::new(el);
    let mut out = Vec::new();
    for c in f.children("port_connection") {
        let mut cf = Fields::new(c);
        let port_type = match cf.value("port_type", diags) {
            Some(v) => match PortKind::parse(&v.text) {
                Some(k) => Some(k),
                None => {
                    diags.error(
                        &v.loc,
                        &v.element,
                        format!(
                            "port_type '{}' is not data, event or service",
                            shorten(&v.text)
                        ),
                    );
                    None
                }
            },
            None => {
                diags.warn(
                    &c.loc,
                    "port_connection",
                    "no port_type; read as a service connection, as OPRoS did",
                );
                Some(PortKind::Service)
            }
        };
        cf.ignore("io_type");
        let source = read_endpoint(c, "source", &mut cf, diags);
        let target = read_endpoint(c, "target", &mut cf, diags);
        let queue_size = cf
            .value("queue_size", diags)
            .and_then(|v| match v.text.parse::<u32>() {
                Ok(0) => {
                    diags.error(&v.loc, &v.element, "queue_size must be at least 1");
                    None
                }
                Ok(n) => Some(n),
                Err(_) => {
                    diags.error(
                        &v.loc,
                        &v.element,
                        format!(
                            "queue_size '{}' is not a positive integer",
                            shorten(&v.text)
                        ),
                    );
                    None
                }
            });
        let policy = cf.value("policy", diags).and_then(|v| {
            let p = QueuePolicy::parse(&v.text);
            if p.is_none() {
                diags.error(
                    &v.loc,
                    &v.element,
                    format!("policy '{}' is not FIFO, LIFO or LAST", shorten(&v.text)),
                );
            }
            p
        });
        let transport = cf.value("transport", diags).and_then(|v| {
            let t = Transport::parse(&v.text);
            if t.is_none() {
                diags.error(
                    &v.loc,
                    &v.element,
                    format!("transport '{}' is not auto, shm or zenoh", shorten(&v.text)),
                );
            }
            t
        });
        cf.finish(diags);
        let (Some(port_type), Some(source), Some(target)) = (port_type, source, target) else {
            continue;
        };
        if port_type == PortKind::Service && (queue_size.is_some() || policy.is_some()) {
            diags.warn(
                &c.loc,
                "port_connection",
                "queue settings do not apply to a service connection; ignored",
            );
        }
        out.push(PortConnection {
            loc: c.loc.clone(),
            port_type,
            source,
            target,
            queue_size,
            policy,
            transport: transport.unwrap_or_default(),
        });
    }
    f.finish(diags);
    out
}

fn read_application(
    root: &Element,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> ApplicationProfile {
    let mut f = Fields::new(root);
    let name = f
        .required("name", diags)
        .map(|v| v.text)
        .unwrap_or_else(|| file_stem(&root.loc));
    let description = f
        .value("description", diags)
        .map(|v| v.text)
        .unwrap_or_default();
    f.ignore("reference");
    let mut nodes: Vec<NodeDecl> = Vec::new();
    if let Some(n) = f.child("nodes", diags) {
        let mut nf = Fields::new(n);
        for node in nf.children("node") {
            if let Some(d) = read_node(node, diags) {
                if let Some(prev) = nodes.iter().find(|p| p.spec.id == d.spec.id) {
                    diags.error(
                        &node.loc,
                        "node",
                        format!(
                            "duplicate node '{}' (first at {}:{})",
                            d.spec.id, prev.loc.line, prev.loc.column
                        ),
                    );
                    continue;
                }
                nodes.push(d);
            }
        }
        nf.finish(diags);
    }
    let subcomponents = match f.child("subcomponents", diags) {
        Some(s) => read_subcomponents(s, diags, resolver),
        None => {
            diags.error(&root.loc, &root.name, "has no <subcomponents>");
            Vec::new()
        }
    };
    let port_connections = f
        .child("port_connections", diags)
        .map(|c| read_connections(c, diags))
        .unwrap_or_default();
    f.finish(diags);
    ApplicationProfile {
        loc: root.loc.clone(),
        name,
        description,
        nodes,
        subcomponents,
        port_connections,
    }
}

fn read_node(node: &Element, diags: &mut Diags) -> Option<NodeDecl> {
    let mut f = Fields::new(node);
    let id = f.required("id", diags);
    let host = f
        .value("host", diags)
        .map(|v| v.text)
        .filter(|h| !h.is_empty());
    let restart = f.value("restart", diags).and_then(|v| {
        let r = RestartPolicy::parse(&v.text);
        if r.is_none() {
            diags.error(
                &v.loc,
                &v.element,
                format!("restart '{}' is not never or on-failure", shorten(&v.text)),
            );
        }
        r
    });
    let max_restarts = f
        .value("max_restarts", diags)
        .and_then(|v| match v.text.parse::<u32>() {
            Ok(n) => Some(n),
            Err(_) => {
                diags.error(
                    &v.loc,
                    &v.element,
                    format!("max_restarts '{}' is not a number", shorten(&v.text)),
                );
                None
            }
        });
    let backoff = f
        .value("backoff_ms", diags)
        .and_then(|v| match parse_ms(&v.text) {
            Ok(d) => Some(d),
            Err(e) => {
                diags.error(&v.loc, &v.element, format!("backoff_ms {e}"));
                None
            }
        });
    f.finish(diags);
    let id = id?;
    let mut spec = NodeSpec::new(id.text);
    spec.host = host;
    if let Some(r) = restart {
        spec.restart = r;
    }
    if let Some(m) = max_restarts {
        spec.max_restarts = m;
    }
    if let Some(b) = backoff {
        spec.backoff = b;
    }
    Some(NodeDecl {
        loc: node.loc.clone(),
        spec,
    })
}

fn read_composite(
    root: &Element,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> CompositeComponentProfile {
    let mut f = Fields::new(root);
    let name = f
        .required("name", diags)
        .map(|v| v.text)
        .unwrap_or_else(|| file_stem(&root.loc));
    let description = f
        .value("description", diags)
        .map(|v| v.text)
        .unwrap_or_default();
    if let Some(p) = f.child("properties", diags) {
        diags.warn(
            &p.loc,
            "properties",
            "properties of a composite are not passed to its subcomponents; ignored",
        );
    }
    let subcomponents = match f.child("subcomponents", diags) {
        Some(s) => read_subcomponents(s, diags, resolver),
        None => {
            diags.error(&root.loc, &root.name, "has no <subcomponents>");
            Vec::new()
        }
    };
    let mut export_ports = Vec::new();
    if let Some(e) = f.child("export_ports", diags) {
        let mut ef = Fields::new(e);
        for x in ef.children("export_port") {
            let mut xf = Fields::new(x);
            let component = xf.required("component_name", diags);
            let port = xf.required("port_name", diags);
            let port_type = xf.required("port_type", diags).and_then(|v| {
                let k = PortKind::parse(&v.text);
                if k.is_none() {
                    diags.error(
                        &v.loc,
                        &v.element,
                        format!(
                            "port_type '{}' is not data, event or service",
                            shorten(&v.text)
                        ),
                    );
                }
                k
            });
            let port_dir = xf.value("port_dir", diags).and_then(|v| {
                let d = PortDirection::parse(&v.text);
                if d.is_none() {
                    diags.error(
                        &v.loc,
                        &v.element,
                        format!(
                            "port_dir '{}' is not input, output, provided or required",
                            shorten(&v.text)
                        ),
                    );
                }
                d
            });
            let export_name = xf.value("export_port_name", diags);
            xf.finish(diags);
            let (Some(component), Some(port), Some(port_type)) = (component, port, port_type)
            else {
                continue;
            };
            if let Some(d) = port_dir
                && !d.fits(port_type)
            {
                diags.error(
                    &x.loc,
                    "export_port",
                    format!("port_dir '{d}' does not fit a {port_type} port"),
                );
                continue;
            }
            let export_port_name = export_name
                .map(|v| v.text)
                .filter(|n| !n.is_empty())
                .unwrap_or_else(|| port.text.clone());
            export_ports.push(ExportPort {
                loc: x.loc.clone(),
                component_name: component.text,
                port_name: port.text,
                port_type,
                port_dir,
                export_port_name,
            });
        }
        ef.finish(diags);
    } else {
        diags.warn(
            &root.loc,
            &root.name,
            "the composite has no <export_ports>; nothing outside can connect to it",
        );
    }
    let port_connections = f
        .child("port_connections", diags)
        .map(|c| read_connections(c, diags))
        .unwrap_or_default();
    f.finish(diags);
    CompositeComponentProfile {
        loc: root.loc.clone(),
        name,
        description,
        subcomponents,
        export_ports,
        port_connections,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::xml;

    fn read(src: &str) -> (Option<Profile>, Vec<crate::diag::Diagnostic>) {
        let mut d = Diags::default();
        let doc = xml::parse(Path::new("t.xml"), src.as_bytes(), &mut d).unwrap();
        let p = read_profile(
            &doc,
            &mut d,
            &mut NoFiles {
                dir: Path::new("."),
            },
        );
        (p, d.into_vec())
    }

    fn component(body: &str) -> (ComponentProfile, Vec<crate::diag::Diagnostic>) {
        let src = format!(
            "<?xml version=\"1.0\"?>\n<component_profile>\n<name>C</name>\n{body}\n</component_profile>\n"
        );
        let (p, d) = read(&src);
        match p {
            Some(Profile::Component(c)) => (c, d),
            other => panic!("not a component: {other:?}"),
        }
    }

    #[test]
    fn parse_ms_accepts_fractions() {
        assert_eq!(parse_ms("200"), Ok(Duration::from_millis(200)));
        assert_eq!(parse_ms(" 0.5 "), Ok(Duration::from_micros(500)));
        assert_eq!(parse_ms("1.000001"), Ok(Duration::from_nanos(1_000_001)));
        assert_eq!(parse_ms(".25"), Ok(Duration::from_micros(250)));
        assert_eq!(parse_ms("10ms"), Ok(Duration::from_millis(10)));
        assert!(parse_ms("-1").is_err());
        assert!(parse_ms("1e3").is_err());
        assert!(parse_ms("0.0000001").is_err());
        assert!(parse_ms("99999999999999999999").is_err());
        assert!(parse_ms(".").is_err());
    }

    #[test]
    fn fmt_duration_picks_units() {
        assert_eq!(fmt_duration(Duration::from_millis(200)), "200 ms");
        assert_eq!(fmt_duration(Duration::from_micros(500)), "500 us");
        assert_eq!(fmt_duration(Duration::from_nanos(7)), "7 ns");
    }

    #[test]
    fn name_words_split_camel_case() {
        assert_eq!(name_words("UserDataOut"), ["user", "data", "out"]);
        assert_eq!(name_words("data_in"), ["data", "in"]);
        assert_eq!(name_words("IMUIn2"), ["imu", "in2"]);
        assert_eq!(name_words("Input"), ["input"]);
    }

    #[test]
    fn periodic_semantics_lower_to_fifo() {
        let (c, d) = component(
            "<execution_semantics><type>periodic-exclusive</type><period>2.5</period><priority>60</priority>\
             <core>1</core><deadline>2</deadline><budget>1</budget><overrun_policy>stop</overrun_policy></execution_semantics>",
        );
        assert!(d.is_empty(), "{d:?}");
        let ExecutionMode::Periodic(s) = c.execution.mode else {
            panic!()
        };
        assert_eq!(s.period, Duration::from_micros(2500));
        assert_eq!(s.priority, 60);
        assert_eq!(s.policy, SchedPolicy::Fifo);
        assert!(s.exclusive);
        assert_eq!(s.core, CoreSelection::Pinned(1));
        assert_eq!(s.deadline, Some(Duration::from_millis(2)));
        assert_eq!(s.budget, Some(Duration::from_millis(1)));
        assert_eq!(s.on_overrun, MigrationPolicy::Stop);
        assert_eq!(c.implementation, "C");
    }

    #[test]
    fn aperiodic_without_priority_is_sched_other() {
        let (c, d) =
            component("<execution_semantics><type>non-periodic</type></execution_semantics>");
        assert!(d.is_empty(), "{d:?}");
        assert_eq!(
            c.execution.mode,
            ExecutionMode::NonPeriodic {
                priority: 0,
                policy: SchedPolicy::Other,
                core: CoreSelection::Unpinned
            }
        );
        let (c, _) = component(
            "<execution_semantics><type>aperiodic</type><priority>20</priority><core>none</core></execution_semantics>",
        );
        assert_eq!(
            c.execution.mode,
            ExecutionMode::NonPeriodic {
                priority: 20,
                policy: SchedPolicy::Fifo,
                core: CoreSelection::Unpinned
            }
        );
    }

    #[test]
    fn execution_errors_are_located() {
        let (_, d) = component(
            "<execution_semantics><type>periodic</type>\n<period>0</period><priority>100</priority></execution_semantics>",
        );
        let errs: Vec<_> = d.iter().filter(|x| x.is_error()).collect();
        assert_eq!(errs.len(), 2, "{d:?}");
        assert_eq!(
            (
                errs[0].element.as_str(),
                errs[0].location.line,
                errs[0].location.column
            ),
            ("period", 5, 1)
        );
        assert!(errs[1].message.contains("out of range"));
        let (_, d) = component(
            "<execution_semantics><type>periodic</type><period>10</period><deadline>11</deadline></execution_semantics>",
        );
        assert!(
            d.iter()
                .any(|x| x.is_error() && x.message.contains("exceeds the period")),
            "{d:?}"
        );
        let (_, d) = component("<execution_semantics><type>sometimes</type></execution_semantics>");
        assert!(
            d.iter()
                .any(|x| x.is_error() && x.message.contains("unknown execution type"))
        );
        let (_, d) = component("<execution_semantics><type>periodic</type></execution_semantics>");
        assert!(
            d.iter()
                .any(|x| x.is_error() && x.message.contains("needs a <period>"))
        );
        let (_, d) = component(
            "<execution_semantics><type>periodic</type><period>5</period><priority>99</priority></execution_semantics>",
        );
        assert!(
            d.iter()
                .any(|x| !x.is_error() && x.message.contains("deadline monitor"))
        );
        let (_, d) = component(
            "<execution_semantics><type>periodic</type><period>5</period><policy>SCHED_OTHER</policy><priority>3</priority></execution_semantics>",
        );
        assert!(d.iter().all(|x| !x.is_error()));
        assert!(
            d.iter()
                .any(|x| x.message.contains("ignored under SCHED_OTHER"))
        );
    }

    #[test]
    fn ports_queues_and_names() {
        let (c, d) = component(
            "<execution_semantics><type>passive</type></execution_semantics><ports>\
             <data_port><name>A</name><data_type>double</data_type><usage>input</usage><queueing_policy>LIFO</queueing_policy><queue_size>4</queue_size></data_port>\
             <data_port><name>B</name><data_type>int</data_type><usage>input</usage></data_port>\
             <data_port><name>C</name><data_type>int</data_type><usage>input</usage><policy>FIFO</policy></data_port>\
             <event_port><name>E</name><data_type>std::string</data_type><usage>input</usage></event_port>\
             <data_port><name>Out</name><data_type>std::vector&lt;float&gt;</data_type><usage>output</usage></data_port>\
             </ports>",
        );
        assert!(d.is_empty(), "{d:?}");
        assert_eq!(
            c.data_ports[0].queue,
            Some(QueueSpec {
                policy: QueuePolicy::Lifo,
                size: 4
            })
        );
        assert_eq!(c.data_ports[1].queue, Some(QueueSpec::DATA_DEFAULT));
        assert_eq!(
            c.data_ports[2].queue,
            Some(QueueSpec {
                policy: QueuePolicy::Fifo,
                size: DEFAULT_QUEUE_SIZE
            })
        );
        assert_eq!(c.event_ports[0].queue, Some(QueueSpec::EVENT_DEFAULT));
        assert_eq!(c.data_ports[3].data_type.canonical, "[f32]");
        assert_eq!(c.data_ports[3].queue, None);
    }

    #[test]
    fn port_problems() {
        let (c, d) = component(
            "<execution_semantics><type>passive</type></execution_semantics><ports>\
             <data_port><name>A</name><data_type>double</data_type><usage>sideways</usage></data_port>\
             <data_port><name>B</name><data_type>std::vector&lt;std::vector&lt;int&gt; &gt;</data_type><usage>output</usage></data_port>\
             <data_port><name>D</name><data_type>int</data_type><usage>output</usage></data_port>\
             <data_port><name>D</name><data_type>int</data_type><usage>output</usage></data_port>\
             <data_port><name>Q</name><data_type>int</data_type><usage>input</usage><policy>LAST</policy><policy_param name=\"size\">0</policy_param></data_port>\
             <event_port><name>D</name><data_type>int</data_type><usage>output</usage></event_port>\
             <service_port><name>S</name><type>T</type><usage>offered</usage></service_port>\
             <frobnicator/>\
             </ports>",
        );
        let errs: Vec<&str> = d
            .iter()
            .filter(|x| x.is_error())
            .map(|x| x.message.as_str())
            .collect();
        assert!(
            errs.iter()
                .any(|m| m.contains("'sideways' is not input or output")),
            "{errs:?}"
        );
        assert!(errs.iter().any(|m| m.contains("nested vector")), "{errs:?}");
        assert!(
            errs.iter()
                .any(|m| m.contains("duplicate data port name 'D'")),
            "{errs:?}"
        );
        assert!(
            errs.iter()
                .any(|m| m.contains("queue size must be at least 1")),
            "{errs:?}"
        );
        assert!(
            errs.iter()
                .any(|m| m.contains("'offered' is not provided or required")),
            "{errs:?}"
        );
        let warns: Vec<&str> = d
            .iter()
            .filter(|x| !x.is_error())
            .map(|x| x.message.as_str())
            .collect();
        assert!(
            warns
                .iter()
                .any(|m| m.contains("same name as the data port")),
            "{warns:?}"
        );
        assert!(
            warns
                .iter()
                .any(|m| m.contains("is not a known element of <ports>")),
            "{warns:?}"
        );
        // A (bad usage) and B (nested vector) are dropped; the duplicate D and Q are kept.
        assert_eq!(c.data_ports.len(), 3);
    }

    #[test]
    fn tool_elements_are_ignored_and_unknown_ones_warned() {
        let (_, d) = component(
            "<execution_semantics><type>passive</type></execution_semantics>\
             <layout>1,2</layout><id>abc</id><copyright><x/></copyright><version>1</version><gizmo/>",
        );
        assert_eq!(d.len(), 1, "{d:?}");
        assert_eq!(d[0].element, "gizmo");
    }

    #[test]
    fn properties_are_checked() {
        let (c, d) = component(
            "<execution_semantics><type>passive</type></execution_semantics><properties>\
             <property name=\"gain\" type=\"double\">0.5</property>\
             <property name=\"n\" type=\"int\">many</property>\
             <property name=\"gain\" type=\"double\">1</property>\
             </properties>",
        );
        assert_eq!(c.properties.len(), 2);
        assert_eq!(c.properties[0].value, "0.5");
        assert!(
            d.iter()
                .any(|x| !x.is_error() && x.message.contains("'many' is not a valid int"))
        );
        assert!(
            d.iter()
                .any(|x| x.is_error() && x.message.contains("duplicate property 'gain'"))
        );
    }

    #[test]
    fn service_type_profile() {
        let (p, d) = read(
            "<?xml version=\"1.0\"?><service_port_type_profile><service_port_type><type_name>Nav</type_name>\
             <method name=\"go\" return_type=\"bool\" call_type=\"blocking\">\
               <param index=\"2\"><type>double</type><name>y</name></param>\
               <param index=\"1\"><type>double</type><name>x</name></param></method>\
             <method name=\"stop\" return_type=\"int\" call_type=\"nonblocking\"/>\
             </service_port_type></service_port_type_profile>",
        );
        let Some(Profile::ServicePortType(s)) = p else {
            panic!()
        };
        assert_eq!(s.type_name, "Nav");
        assert_eq!(s.methods[0].params[0].name, "x");
        assert_eq!(s.methods[0].return_type.canonical, "bool");
        assert_eq!(s.methods[1].call_type, CallType::NonBlocking);
        assert_eq!(d.len(), 1, "{d:?}");
        assert!(d[0].message.contains("nonblocking call returns no value"));
    }

    #[test]
    fn data_type_profile() {
        let (p, d) = read(
            "<?xml version=\"1.0\"?><data_type><struct name=\"Pose\"><item type=\"double\">x</item><item type=\"double\">y</item></struct>\
             <struct name=\"Path\"><item type=\"std::vector&lt;Pose&gt;\">poses</item><item type=\"Path\">next</item></struct></data_type>",
        );
        let Some(Profile::DataType(t)) = p else {
            panic!()
        };
        assert_eq!(t.structs.len(), 2);
        assert_eq!(t.structs[1].items[0].type_name.canonical, "[Pose]");
        assert_eq!(t.structs[1].items[0].type_name.kind, TypeKind::Slice);
        assert!(
            d.iter()
                .any(|x| x.is_error() && x.message.contains("cannot contain itself"))
        );
    }

    #[test]
    fn unknown_root_is_an_error() {
        let (p, d) = read("<?xml version=\"1.0\"?><robot/>");
        assert!(p.is_none());
        assert!(d[0].message.contains("not an OPRoS profile"));
    }

    #[test]
    fn connections_and_nodes() {
        let (p, d) = read(
            "<?xml version=\"1.0\"?><application_profile><name>a</name>\
             <nodes><node id=\"n1\" host=\"robot\" restart=\"never\"/><node><id>n2</id><max_restarts>7</max_restarts><backoff_ms>50</backoff_ms></node></nodes>\
             <subcomponents><subcomponent><name>x</name><node_id>n1</node_id><reference>x.xml</reference></subcomponent></subcomponents>\
             <port_connections><port_connection port_type=\"data\" io_type=\"upnp\"><source component_name=\"x\" port_name=\"o\"/>\
             <target component_name=\"x\" port_name=\"i\"/><queue_size>3</queue_size><policy>FIFO</policy><transport>zenoh</transport></port_connection>\
             </port_connections></application_profile>",
        );
        assert!(d.is_empty(), "{d:?}");
        let Some(Profile::Application(a)) = p else {
            panic!()
        };
        assert_eq!(a.nodes[0].spec.host.as_deref(), Some("robot"));
        assert_eq!(a.nodes[0].spec.restart, RestartPolicy::Never);
        assert_eq!(a.nodes[1].spec.max_restarts, 7);
        assert_eq!(a.nodes[1].spec.backoff, Duration::from_millis(50));
        let c = &a.port_connections[0];
        assert_eq!(
            (c.queue_size, c.policy, c.transport),
            (Some(3), Some(QueuePolicy::Fifo), Transport::Zenoh)
        );
        assert_eq!(a.subcomponents[0].reference_path, Path::new("./x.xml"));
    }
}
