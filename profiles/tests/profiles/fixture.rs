//! Building blocks of the error, composite and lowering tests: small profiles in a temporary directory.

use super::*;

/// A component with a periodic execution and the given ports (one per line).
pub(super) fn component(name: &str, exec: &str, ports: &[&str]) -> String {
    let mut s = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<component_profile>\n  <name>{name}</name>\n  <execution_semantics>{exec}</execution_semantics>\n  <ports>\n"
    );
    for p in ports {
        s.push_str("    ");
        s.push_str(p);
        s.push('\n');
    }
    s.push_str("  </ports>\n</component_profile>\n");
    s
}

pub(super) const P10: &str = "<type>periodic</type><period>10</period><priority>10</priority>";

pub(super) fn data(name: &str, ty: &str, usage: &str) -> String {
    format!(
        "<data_port><name>{name}</name><data_type>{ty}</data_type><usage>{usage}</usage></data_port>"
    )
}

pub(super) fn event(name: &str, ty: &str, usage: &str) -> String {
    format!(
        "<event_port><name>{name}</name><data_type>{ty}</data_type><usage>{usage}</usage></event_port>"
    )
}

pub(super) fn service(name: &str, usage: &str) -> String {
    format!(
        "<service_port><name>{name}</name><type>Calc</type><usage>{usage}</usage><reference>Calc.xml</reference></service_port>"
    )
}

pub(super) const CALC: &str = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>
<service_port_type_profile>
  <service_port_type>
    <type_name>Calc</type_name>
    <method name=\"add\" return_type=\"double\" call_type=\"blocking\">
      <param index=\"1\"><type>double</type><name>a</name></param>
      <param index=\"2\"><type>double</type><name>b</name></param>
    </method>
  </service_port_type>
</service_port_type_profile>
";

/// Src, Dst and Dst2 components and the Calc service in a fresh directory.
pub(super) fn fixture() -> Dir {
    let d = Dir::new();
    d.write("Calc.xml", CALC);
    d.write(
        "Src.xml",
        &component(
            "Src",
            P10,
            &[
                &data("out", "double", "output"),
                &data("in", "double", "input"),
                &event("evt", "std::string", "output"),
                &service("svc", "required"),
            ],
        ),
    );
    for name in ["Dst", "Dst2"] {
        d.write(
            &format!("{name}.xml"),
            &component(
                name,
                P10,
                &[
                    &data("in", "double", "input"),
                    &data("text", "std::string", "input"),
                    &event("evt", "std::string", "input"),
                    &service("svc", "provided"),
                ],
            ),
        );
    }
    d
}

/// An application of the given subcomponents (name, file) on node `n` and connections
/// (kind, source, source port, target, target port).
///
/// Layout: line 5 + i is subcomponent i; connection j starts at line 7 + subs + 4j
/// (`<port_connection` at column 5), its source on the next line and its target on the one
/// after (`<source`/`<target` at column 7).
pub(super) fn app(subs: &[(&str, &str)], conns: &[(&str, &str, &str, &str, &str)]) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<application_profile>\n  <name>app</name>\n  <subcomponents>\n",
    );
    for (name, file) in subs {
        s.push_str(&format!(
            "    <subcomponent><name>{name}</name><node_id>n</node_id><reference>{file}</reference></subcomponent>\n"
        ));
    }
    s.push_str("  </subcomponents>\n  <port_connections>\n");
    for (kind, sc, sp, tc, tp) in conns {
        s.push_str(&format!(
            "    <port_connection port_type=\"{kind}\">\n      <source component_name=\"{sc}\" port_name=\"{sp}\"/>\n      <target component_name=\"{tc}\" port_name=\"{tp}\"/>\n    </port_connection>\n"
        ));
    }
    s.push_str("  </port_connections>\n</application_profile>\n");
    s
}

pub(super) const SRC_DST: &[(&str, &str)] = &[("Src", "Src.xml"), ("Dst", "Dst.xml")];

#[test]
fn fixture_application_is_valid() {
    let d = fixture();
    let p = d.write(
        "app.xml",
        &app(
            SRC_DST,
            &[
                ("data", "Src", "out", "Dst", "in"),
                ("event", "Src", "evt", "Dst", "evt"),
                ("service", "Src", "svc", "Dst", "svc"),
            ],
        ),
    );
    let o = check_file(&p).unwrap_or_else(|e| panic!("{e}"));
    assert!(o.diagnostics.is_empty(), "{:?}", o.diagnostics);
    let plan = o.plan.expect("plan");
    // Equal period, priority and policy: one shared executor, members in order of appearance.
    assert_eq!(plan.nodes[0].executors.len(), 1);
    assert_eq!(plan.nodes[0].executors[0].members, ["Src", "Dst"]);
    assert_eq!(plan.connections.len(), 3);
}
