//! `application_profile` and `composite_component_profile`: subcomponents, port connections,
//! our `nodes`, and a composite's export ports.

use super::component::read_cris_device;
use super::fields::{Fields, fmt_duration, parse_ms};
use super::limits::{MAX_BACKOFF, MAX_QUEUE_SIZE, MAX_RESTARTS, QUEUE_WHY};
use super::resolver::{Resolver, file_stem};
use crate::diag::Diags;
use crate::model::{
    ApplicationProfile, CompositeComponentProfile, Endpoint, ExportPort, NodeDecl, NodeSpec,
    PortConnection, PortDirection, PortKind, QueuePolicy, RestartPolicy, RoutePreference,
    Subcomponent,
};
use crate::xml::Element;

/// `subcomponents/subcomponent`.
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
            cris_device_loc: cris_device.as_ref().map(|(_, l)| l.clone()),
            cris_device: cris_device.map(|(d, _)| d),
        });
    }
    f.finish(diags);
    out
}

/// The `source` or `target` of a `port_connection`.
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

/// `port_connections/port_connection`.
fn read_connections(el: &Element, diags: &mut Diags) -> Vec<PortConnection> {
    let mut f = Fields::new(el);
    let out = f
        .children("port_connection")
        .into_iter()
        .filter_map(|c| read_connection(c, diags))
        .collect();
    f.finish(diags);
    out
}

/// One `port_connection@port_type` with our `queue_size`, `policy` and `transport`.
fn read_connection(c: &Element, diags: &mut Diags) -> Option<PortConnection> {
    let mut cf = Fields::new(c);
    let port_type = match cf.value("port_type", diags) {
        Some(v) => v.parse(diags, PortKind::parse, |t| {
            format!("port_type '{t}' is not data, event or service")
        }),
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
        .and_then(|v| v.positive("queue_size", MAX_QUEUE_SIZE, QUEUE_WHY, diags));
    let policy = cf.value("policy", diags).and_then(|v| {
        v.parse(diags, QueuePolicy::parse, |t| {
            format!("policy '{t}' is not FIFO, LIFO or LAST")
        })
    });
    let route = cf.value("transport", diags).and_then(|v| {
        v.parse(diags, RoutePreference::parse, |t| {
            format!("transport '{t}' is not auto, shm or zenoh")
        })
    });
    cf.finish(diags);
    let (port_type, source, target) = (port_type?, source?, target?);
    if port_type == PortKind::Service && (queue_size.is_some() || policy.is_some()) {
        diags.warn(
            &c.loc,
            "port_connection",
            "queue settings do not apply to a service connection; ignored",
        );
    }
    Some(PortConnection {
        loc: c.loc.clone(),
        port_type,
        source,
        target,
        queue_size,
        policy,
        route: route.unwrap_or_default(),
    })
}

/// Reads an `application_profile`.
pub(super) fn read_application(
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
    let nodes = f
        .child("nodes", diags)
        .map(|n| read_nodes(n, diags))
        .unwrap_or_default();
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

/// Our `nodes/node`, each id once.
fn read_nodes(n: &Element, diags: &mut Diags) -> Vec<NodeDecl> {
    let mut nodes: Vec<NodeDecl> = Vec::new();
    let mut nf = Fields::new(n);
    for node in nf.children("node") {
        let Some(d) = read_node(node, diags) else {
            continue;
        };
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
    nf.finish(diags);
    nodes
}

/// One `node`: `id`, `host`, `restart`, `max_restarts`, `backoff_ms`.
fn read_node(node: &Element, diags: &mut Diags) -> Option<NodeDecl> {
    let mut f = Fields::new(node);
    let id = f.required("id", diags);
    let host = f
        .value("host", diags)
        .map(|v| v.text)
        .filter(|h| !h.is_empty());
    let restart = f.value("restart", diags).and_then(|v| {
        v.parse(diags, RestartPolicy::parse, |t| {
            format!("restart '{t}' is not never or on-failure")
        })
    });
    let max_restarts = f.value("max_restarts", diags).and_then(|v| {
        let n = v.parse(
            diags,
            |t| t.parse::<u64>().ok(),
            |t| format!("max_restarts '{t}' is not a number"),
        )?;
        if n > u64::from(MAX_RESTARTS) {
            diags.error(
                &v.loc,
                &v.element,
                format!(
                    "max_restarts {n} is more than {MAX_RESTARTS}: an engine that crashed that often will crash again (restarts are for transient faults)"
                ),
            );
            return None;
        }
        u32::try_from(n).ok()
    });
    let backoff = f
        .value("backoff_ms", diags)
        .and_then(|v| match parse_ms(&v.text) {
            Ok(d) if d > MAX_BACKOFF => {
                diags.error(
                    &v.loc,
                    &v.element,
                    format!(
                        "backoff_ms {} is longer than {}: a crashed node would stay down as if given up on",
                        fmt_duration(d),
                        fmt_duration(MAX_BACKOFF)
                    ),
                );
                None
            }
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

/// Reads a `composite_component_profile`.
pub(super) fn read_composite(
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
    let export_ports = match f.child("export_ports", diags) {
        Some(e) => read_export_ports(e, diags),
        None => {
            diags.warn(
                &root.loc,
                &root.name,
                "the composite has no <export_ports>; nothing outside can connect to it",
            );
            Vec::new()
        }
    };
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

/// `export_ports/export_port`.
fn read_export_ports(e: &Element, diags: &mut Diags) -> Vec<ExportPort> {
    let mut out = Vec::new();
    let mut ef = Fields::new(e);
    for x in ef.children("export_port") {
        let mut xf = Fields::new(x);
        let component = xf.required("component_name", diags);
        let port = xf.required("port_name", diags);
        let port_type = xf.required("port_type", diags).and_then(|v| {
            v.parse(diags, PortKind::parse, |t| {
                format!("port_type '{t}' is not data, event or service")
            })
        });
        let port_dir = xf.value("port_dir", diags).and_then(|v| {
            v.parse(diags, PortDirection::parse, |t| {
                format!("port_dir '{t}' is not input, output, provided or required")
            })
        });
        let export_name = xf.value("export_port_name", diags);
        xf.finish(diags);
        let (Some(component), Some(port), Some(port_type)) = (component, port, port_type) else {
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
        out.push(ExportPort {
            loc: x.loc.clone(),
            component_name: component.text,
            port_name: port.text,
            port_type,
            port_dir,
            export_port_name,
        });
    }
    ef.finish(diags);
    out
}

#[cfg(test)]
mod tests {
    use std::path::Path;
    use std::time::Duration;

    use super::super::read_for_test as read;
    use crate::model::{Profile, QueuePolicy, RestartPolicy, RoutePreference};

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
            (c.queue_size, c.policy, c.route),
            (Some(3), Some(QueuePolicy::Fifo), RoutePreference::Zenoh)
        );
        assert_eq!(a.subcomponents[0].reference_path, Path::new("./x.xml"));
    }
}
