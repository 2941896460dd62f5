//! Errors, each at its exact place.

use super::*;

#[test]
fn malformed_xml_is_located() {
    let d = fixture();
    let p = d.write(
        "app.xml",
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<application_profile>\n  <name>app</nam>\n</application_profile>\n",
    );
    assert_single_error(&p, ("app.xml", 3, 12, "name"), &["malformed XML"]);
    // Malformed XML in a referenced file is reported in that file.
    d.write(
        "Broken.xml",
        "<?xml version=\"1.0\"?>\n<component_profile>\n  <name>B</name>\n  <ports>\n",
    );
    let p = d.write("app2.xml", &app(&[("B", "Broken.xml")], &[]));
    assert_single_error(&p, ("Broken.xml", 5, 1, "ports"), &["opened at 4:3"]);
}

#[test]
fn unknown_reference_is_located() {
    let d = fixture();
    let p = d.write(
        "app.xml",
        &app(&[("Src", "Src.xml"), ("Ghost", "Ghost.xml")], &[]),
    );
    // Line 6: `    <subcomponent><name>Ghost</name><node_id>n</node_id><reference>`.
    let e = assert_single_error(
        &p,
        ("app.xml", 6, 57, "reference"),
        &["cannot find", "Ghost.xml"],
    );
    assert!(
        e.to_string()
            .contains("app.xml:6:57: error: <reference> cannot find")
    );
}

#[test]
fn missing_port_is_located() {
    let d = fixture();
    let p = d.write(
        "app.xml",
        &app(SRC_DST, &[("data", "Src", "nope", "Dst", "in")]),
    );
    assert_single_error(
        &p,
        ("app.xml", 10, 7, "port_connection"),
        &[
            "component 'Src' (Src) has no data port 'nope'",
            "its data ports: out, in",
        ],
    );
    // Unknown component.
    let p = d.write(
        "app2.xml",
        &app(SRC_DST, &[("data", "Src", "out", "Nobody", "in")]),
    );
    assert_single_error(
        &p,
        ("app2.xml", 11, 7, "port_connection"),
        &[
            "application 'app' has no subcomponent 'Nobody'",
            "its subcomponents: Src, Dst",
        ],
    );
    // The port exists, but of another kind.
    let p = d.write(
        "app3.xml",
        &app(SRC_DST, &[("data", "Src", "evt", "Dst", "in")]),
    );
    assert_single_error(
        &p,
        ("app3.xml", 10, 7, "port_connection"),
        &["port_type is 'data' but Src.evt is an event port"],
    );
}

#[test]
fn direction_mismatch_is_located() {
    let d = fixture();
    let p = d.write(
        "app.xml",
        &app(SRC_DST, &[("data", "Src", "in", "Dst", "in")]),
    );
    assert_single_error(
        &p,
        ("app.xml", 10, 7, "port_connection"),
        &["direction mismatch: source Src.in is an input port"],
    );
    let p = d.write(
        "app2.xml",
        &app(SRC_DST, &[("service", "Src", "svc", "Src", "svc")]),
    );
    assert_single_error(
        &p,
        ("app2.xml", 9, 5, "port_connection"),
        &["both Src.svc and Src.svc are required"],
    );
    // provided -> required is accepted, reversed, with a warning.
    let p = d.write(
        "app3.xml",
        &app(SRC_DST, &[("service", "Dst", "svc", "Src", "svc")]),
    );
    let o = check_file(&p).expect("reversed service connection is accepted");
    assert_eq!(
        place(&o.diagnostics[0]),
        ("app3.xml".into(), 9, 5, "port_connection".into())
    );
    let plan = o.plan.expect("plan");
    assert_eq!(plan.connections[0].source.to_string(), "Src.svc");
    assert_eq!(plan.connections[0].target.to_string(), "Dst.svc");
}

#[test]
fn type_mismatch_names_both_ports_and_both_types() {
    let d = fixture();
    let p = d.write(
        "app.xml",
        &app(SRC_DST, &[("data", "Src", "out", "Dst", "text")]),
    );
    let e = assert_single_error(&p, ("app.xml", 9, 5, "port_connection"), &[]);
    assert_eq!(
        e.message,
        "type mismatch: Src.out is 'double' (f64) but Dst.text is 'std::string' (str)"
    );
}

#[test]
fn two_providers_are_an_error_at_the_second_connection() {
    let d = fixture();
    let p = d.write(
        "app.xml",
        &app(
            &[("Src", "Src.xml"), ("Dst", "Dst.xml"), ("Dst2", "Dst2.xml")],
            &[
                ("service", "Src", "svc", "Dst", "svc"),
                ("service", "Src", "svc", "Dst2", "svc"),
            ],
        ),
    );
    assert_single_error(
        &p,
        ("app.xml", 14, 5, "port_connection"),
        &["Src.svc has two providers: Dst.svc (connected at 10:5) and Dst2.svc"],
    );
}

#[test]
fn period_zero_is_located() {
    let d = fixture();
    d.write(
        "Zero.xml",
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<component_profile>\n  <name>Zero</name>\n  <execution_semantics>\n    <type>periodic</type>\n    <period>0</period>\n  </execution_semantics>\n</component_profile>\n",
    );
    let p = d.write("app.xml", &app(&[("Zero", "Zero.xml")], &[]));
    assert_single_error(
        &p,
        ("Zero.xml", 6, 5, "period"),
        &["period must be greater than 0"],
    );
}

#[test]
fn priority_out_of_range_is_located() {
    let d = fixture();
    d.write(
        "Hot.xml",
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<component_profile>\n  <name>Hot</name>\n  <execution_semantics>\n    <type>periodic</type>\n    <period>1</period>\n\t\t<priority>120</priority>\n  </execution_semantics>\n</component_profile>\n",
    );
    let p = d.write("app.xml", &app(&[("Hot", "Hot.xml")], &[]));
    assert_single_error(
        &p,
        ("Hot.xml", 7, 3, "priority"),
        &["priority 120 is out of range for SCHED_FIFO (1..=99)"],
    );
    d.write(
        "Cold.xml",
        &component(
            "Cold",
            "<type>periodic</type><period>1</period><priority>0</priority>",
            &[],
        ),
    );
    let p = d.write("app2.xml", &app(&[("Cold", "Cold.xml")], &[]));
    let col = "  <execution_semantics><type>periodic</type><period>1</period>".len() as u32 + 1;
    assert_single_error(
        &p,
        ("Cold.xml", 4, col, "priority"),
        &["priority 0 is out of range"],
    );
}
