//! `data_port`, `event_port` (with their queue settings) and `service_port`.

use super::fields::{Fields, Value};
use super::limits::{MAX_QUEUE_SIZE, QUEUE_WHY};
use super::resolver::Resolver;
use crate::diag::{Diags, Location};
use crate::model::{PortDirection, PortKind, QueuePolicy, QueueSpec, ServicePort};
use crate::types::{self, TypeKind, TypeName};
use crate::xml::{Element, shorten};

/// Default capacity of a FIFO or LIFO queue whose profile names a policy but no size.
pub const DEFAULT_QUEUE_SIZE: u32 = 16;

/// A data or event port as read (both have the same fields).
pub(super) struct FlowPort {
    pub loc: Location,
    pub name: String,
    pub data_type: TypeName,
    pub usage: PortDirection,
    pub queue: Option<QueueSpec>,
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

/// A `data_port` or `event_port`; `None` when a required field is missing or invalid.
pub(super) fn read_flow_port(
    p: &Element,
    kind: PortKind,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> Option<FlowPort> {
    let mut f = Fields::new(p);
    let name = f.required("name", diags);
    let usage_v = f.required("usage", diags);
    let type_v = f.required("data_type", diags);
    let usage = usage_v.as_ref().and_then(|v| {
        v.parse(
            diags,
            |t| match PortDirection::parse(t) {
                Some(d @ (PortDirection::Input | PortDirection::Output)) => Some(d),
                _ => None,
            },
            |t| format!("{kind} port usage '{t}' is not input or output"),
        )
    });
    let (policy_v, size_v) = read_queue_fields(&mut f, diags);
    f.finish(diags);

    let name = name?;
    let usage = usage?;
    let type_v = type_v?;
    let data_type = map_port_type(&type_v, diags, resolver)?;
    warn_if_misnamed(p, kind, &name.text, usage, diags);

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

/// Queue settings as written: `policy` + `policy_param name="size"` (OPRoS tools) or
/// `queueing_policy` + `queue_size` (OPRoS engine). Returns the policy and size values.
fn read_queue_fields(f: &mut Fields<'_>, diags: &mut Diags) -> (Option<Value>, Option<Value>) {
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
        pf.finish_text(diags);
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
            diags.warn(
                &q.loc,
                &q.element,
                "both <policy_param name=\"size\"> and <queue_size> are given; the policy_param is used",
            );
        } else {
            size_v = Some(q);
        }
    }
    (policy_v, size_v)
}

/// The port's `data_type`, mapped (an unmapped name is a warning, a bad one an error).
fn map_port_type(
    type_v: &Value,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> Option<TypeName> {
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
                data_type
                    .registered_type_needed()
                    .unwrap_or(&data_type.canonical)
            ),
        );
    }
    Some(data_type)
}

/// A port named like an output but declared as input (or the reverse) is a warning.
fn warn_if_misnamed(
    p: &Element,
    kind: PortKind,
    name: &str,
    usage: PortDirection,
    diags: &mut Diags,
) {
    let words = name_words(name);
    let has = |w: &[&str]| words.iter().any(|x| w.contains(&x.as_str()));
    let (named, declared) = if usage == PortDirection::Input
        && has(&["out", "output"])
        && !has(&["in", "input"])
    {
        ("an output", "input")
    } else if usage == PortDirection::Output && has(&["in", "input"]) && !has(&["out", "output"]) {
        ("an input", "output")
    } else {
        return;
    };
    diags.warn(
        &p.loc,
        kind.element(),
        format!("'{name}' is named like {named} but declared as {declared}"),
    );
}

/// The queue of an input port from its policy and size values (either may be absent).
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
    let policy = policy_v.and_then(|v| {
        let t = v.text.trim();
        if t.eq_ignore_ascii_case("UFIFO") || t.eq_ignore_ascii_case("OPROS_UFIFO") {
            diags.warn(
                &v.loc,
                &v.element,
                "an unbounded FIFO (UFIFO) becomes a bounded FIFO (give its size with <policy_param name=\"size\">)",
            );
            return Some(QueuePolicy::Fifo);
        }
        v.parse(diags, QueuePolicy::parse, |t| {
            format!("queue policy '{t}' is not FIFO, LIFO or LAST")
        })
    });
    let size = size_v.and_then(|v| v.positive("queue size", MAX_QUEUE_SIZE, QUEUE_WHY, diags));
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

/// A `service_port`; `None` when a required field is missing or invalid.
pub(super) fn read_service_port(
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
    let usage = usage_v.as_ref().and_then(|v| {
        v.parse(
            diags,
            |t| match PortDirection::parse(t) {
                Some(d @ (PortDirection::Provided | PortDirection::Required)) => Some(d),
                _ => None,
            },
            |t| format!("service port usage '{t}' is not provided or required"),
        )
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

#[cfg(test)]
mod tests {
    use super::super::component_for_test as component;
    use super::*;

    #[test]
    fn name_words_split_camel_case() {
        assert_eq!(name_words("UserDataOut"), ["user", "data", "out"]);
        assert_eq!(name_words("data_in"), ["data", "in"]);
        assert_eq!(name_words("IMUIn2"), ["imu", "in2"]);
        assert_eq!(name_words("Input"), ["input"]);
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
}
