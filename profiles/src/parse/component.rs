//! `component_profile`: name, implementation, device, data type list, properties, exported
//! variables and the port-name checks (the ports themselves are read in [`super::ports`], the
//! execution semantics in [`super::execution`]).

use std::path::PathBuf;

use super::execution::{placeholder_execution, read_execution};
use super::fields::{Fields, leaf_text};
use super::ports::{read_flow_port, read_service_port};
use super::resolver::{Resolver, file_stem};
use crate::diag::{Diags, Location};
use crate::model::{
    ComponentProfile, DataPort, EventPort, ExportedVar, PortKind, Property, ServicePort,
};
use crate::types;
use crate::xml::{Element, shorten};

/// Reads a `component_profile`.
pub(super) fn read_component(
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
    let data_type_refs = read_data_type_list(&mut f, diags, resolver);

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
    let properties = f
        .child("properties", diags)
        .map(|props| read_properties(props, diags))
        .unwrap_or_default();
    let ports = f
        .child("ports", diags)
        .map(|ports| read_ports(ports, diags, resolver))
        .unwrap_or_default();
    let exported_vars = f
        .child("exports", diags)
        .map(|exports| read_exports(exports, diags))
        .unwrap_or_default();
    f.finish(diags);
    check_port_names(&ports, diags);

    ComponentProfile {
        loc: root.loc.clone(),
        name,
        description,
        implementation,
        execution,
        properties,
        data_ports: ports.data,
        event_ports: ports.event,
        service_ports: ports.service,
        data_type_refs,
        cris_device_loc: cris_device.as_ref().map(|(_, l)| l.clone()),
        cris_device: cris_device.map(|(d, _)| d),
        exported_vars,
    }
}

/// Our `cris_device` (of a component, or a subcomponent's override).
pub(super) fn read_cris_device(
    f: &mut Fields<'_>,
    diags: &mut Diags,
) -> Option<(String, Location)> {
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
    Some((v.text, v.loc))
}

/// `data_type_list/reference`, loaded through the resolver (their structs come into scope).
fn read_data_type_list(
    f: &mut Fields<'_>,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> Vec<PathBuf> {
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
    resolver.data_type_refs(&refs, diags)
}

/// The ports of a component, by kind, in declaration order.
#[derive(Default)]
struct Ports {
    data: Vec<DataPort>,
    event: Vec<EventPort>,
    service: Vec<ServicePort>,
}

/// `ports`: every `data_port`, `event_port` and `service_port` that reads without error.
fn read_ports(ports: &Element, diags: &mut Diags, resolver: &mut dyn Resolver) -> Ports {
    let mut out = Ports::default();
    let mut pf = Fields::new(ports);
    for p in pf.children("data_port") {
        if let Some(dp) = read_flow_port(p, PortKind::Data, diags, resolver) {
            out.data.push(DataPort {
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
            out.event.push(EventPort {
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
            out.service.push(sp);
        }
    }
    pf.finish(diags);
    out
}

/// OPRoS `exports/var` (monitoring variables): kept for information, reported as ignored.
fn read_exports(exports: &Element, diags: &mut Diags) -> Vec<ExportedVar> {
    diags.warn(
        &exports.loc,
        "exports",
        "declares OPRoS monitoring variables (exports/var), which are not part of the component profile schema and not used by this platform; ignored",
    );
    let mut out = Vec::new();
    let mut ef = Fields::new(exports);
    for v in ef.children("var") {
        let mut vf = Fields::new(v);
        let name = vf.value("name", diags).map(|v| v.text).unwrap_or_default();
        let type_name = vf.value("type", diags).map(|v| v.text).unwrap_or_default();
        vf.finish(diags);
        out.push(ExportedVar { name, type_name });
    }
    ef.finish(diags);
    out
}

/// Port names: unique within a kind (an error), and preferably across kinds (a warning).
fn check_port_names(ports: &Ports, diags: &mut Diags) {
    let mut seen: Vec<(PortKind, &str, &Location)> = Vec::new();
    let all = ports
        .data
        .iter()
        .map(|p| (PortKind::Data, p.name.as_str(), &p.loc))
        .chain(
            ports
                .event
                .iter()
                .map(|p| (PortKind::Event, p.name.as_str(), &p.loc)),
        )
        .chain(
            ports
                .service
                .iter()
                .map(|p| (PortKind::Service, p.name.as_str(), &p.loc)),
        );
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
}

/// `properties/property@name@type`: the value is the element's text (or a `value` field).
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
        let value = match f.value("value", diags) {
            Some(v) => v.text,
            None => p.trimmed_text().to_string(),
        };
        // Text is the value here, not stray text.
        f.finish_text(diags);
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

#[cfg(test)]
mod tests {
    use super::super::component_for_test as component;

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
    fn unread_children_and_attributes_of_text_elements_are_reported_once() {
        let (c, d) = component(
            "<execution_semantics><type>passive</type></execution_semantics><properties>\
             <property name=\"gain\" type=\"double\" unit=\"m\">0.5<layout/><note/></property>\
             </properties>",
        );
        assert_eq!(c.properties[0].value, "0.5");
        let text: Vec<(&str, &str)> = d
            .iter()
            .map(|x| (x.element.as_str(), x.message.as_str()))
            .collect();
        assert_eq!(
            text,
            [
                ("property", "unknown attribute 'unit'; ignored"),
                ("note", "is not a known element of <property>; ignored"),
            ]
        );
    }
}
