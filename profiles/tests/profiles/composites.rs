//! Composites: flattening, export ports, nesting and its cycles.

use super::*;

fn composite(
    name: &str,
    subs: &[(&str, &str)],
    exports: &[(&str, &str, &str, &str, &str)],
    conns: &[(&str, &str, &str, &str, &str)],
) -> String {
    let mut s = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<composite_component_profile>\n  <name>{name}</name>\n  <subcomponents>\n"
    );
    for (n, f) in subs {
        s.push_str(&format!(
            "    <subcomponent><name>{n}</name><reference>{f}</reference></subcomponent>\n"
        ));
    }
    s.push_str("  </subcomponents>\n  <export_ports>\n");
    for (comp, port, kind, dir, export) in exports {
        s.push_str(&format!(
            "    <export_port><component_name>{comp}</component_name><port_name>{port}</port_name><port_type>{kind}</port_type><port_dir>{dir}</port_dir><export_port_name>{export}</export_port_name></export_port>\n"
        ));
    }
    s.push_str("  </export_ports>\n  <port_connections>\n");
    for (kind, sc, sp, tc, tp) in conns {
        s.push_str(&format!(
            "    <port_connection port_type=\"{kind}\"><source component_name=\"{sc}\" port_name=\"{sp}\"/><target component_name=\"{tc}\" port_name=\"{tp}\"/></port_connection>\n"
        ));
    }
    s.push_str("  </port_connections>\n</composite_component_profile>\n");
    s
}

/// `plan`'s connections with at least one end outside composite `c`, with inner ends mapped
/// back to `(c, export port)`; connections wholly inside `c` are dropped.
type External = (
    PortKind,
    String,
    String,
    String,
    Option<InputPolicy>,
    Route,
    bool,
);

fn external_connections(plan: &Plan, c: &str) -> Vec<External> {
    let composite = plan.composites.iter().find(|x| x.name == c);
    let outer = |comp: &str, port: &str| -> Option<String> {
        let composite = composite?;
        composite
            .exports
            .iter()
            .find(|e| e.delegates_to.iter().any(|(i, p)| i == comp && p == port))
            .map(|e| format!("{c}.{}", e.export_port))
    };
    let prefix = format!("{c}.");
    plan.connections
        .iter()
        .filter(|k| {
            !(k.source.component.starts_with(&prefix) && k.target.component.starts_with(&prefix))
        })
        .map(|k| {
            let s =
                outer(&k.source.component, &k.source.port).unwrap_or_else(|| k.source.to_string());
            let t =
                outer(&k.target.component, &k.target.port).unwrap_or_else(|| k.target.to_string());
            (
                k.kind,
                s,
                t,
                k.type_name.clone(),
                k.queue,
                k.route,
                k.same_node,
            )
        })
        .collect()
}

#[test]
fn a_composite_behaves_like_an_atomic_component_from_outside() {
    let d = fixture();
    // The atomic Filter: double in, double out, a provided Calc service, an event in.
    d.write(
        "FilterAtomic.xml",
        &component(
            "Filter",
            P10,
            &[
                &data("in", "double", "input"),
                &data("out", "double", "output"),
                &event("evt", "std::string", "input"),
                &service("svc", "provided"),
            ],
        ),
    );
    // The composite Filter: Stage1 (in -> mid) and Stage2 (mid -> out, provides svc, takes evt).
    d.write(
        "Stage1.xml",
        &component(
            "Stage1",
            P10,
            &[
                &data("in", "double", "input"),
                &data("mid", "double", "output"),
            ],
        ),
    );
    d.write(
        "Stage2.xml",
        &component(
            "Stage2",
            P10,
            &[
                &data("mid", "double", "input"),
                &data("out", "double", "output"),
                &event("evt", "std::string", "input"),
                &service("svc", "provided"),
            ],
        ),
    );
    d.write(
        "FilterComposite.xml",
        &composite(
            "Filter",
            &[("Stage1", "Stage1.xml"), ("Stage2", "Stage2.xml")],
            &[
                ("Stage1", "in", "data", "input", "in"),
                ("Stage2", "out", "data", "output", "out"),
                ("Stage2", "evt", "event", "input", "evt"),
                ("Stage2", "svc", "service", "provided", "svc"),
            ],
            &[("data", "Stage1", "mid", "Stage2", "mid")],
        ),
    );
    let conns = [
        ("data", "Src", "out", "Filter", "in"),
        ("data", "Filter", "out", "Dst", "in"),
        ("event", "Src", "evt", "Filter", "evt"),
        ("service", "Src", "svc", "Filter", "svc"),
    ];
    let atomic = d.write(
        "atomic.xml",
        &app(
            &[
                ("Src", "Src.xml"),
                ("Filter", "FilterAtomic.xml"),
                ("Dst", "Dst.xml"),
            ],
            &conns,
        ),
    );
    let wrapped = d.write(
        "wrapped.xml",
        &app(
            &[
                ("Src", "Src.xml"),
                ("Filter", "FilterComposite.xml"),
                ("Dst", "Dst.xml"),
            ],
            &conns,
        ),
    );
    let a = check_file(&atomic).unwrap_or_else(|e| panic!("{e}"));
    let w = check_file(&wrapped).unwrap_or_else(|e| panic!("{e}"));
    assert!(a.diagnostics.is_empty() && w.diagnostics.is_empty());
    let (a, w) = (a.plan.expect("plan"), w.plan.expect("plan"));

    let ext_a = external_connections(&a, "Filter");
    let ext_w = external_connections(&w, "Filter");
    assert_eq!(ext_a.len(), 4);
    assert_eq!(ext_a, ext_w);

    // Inside, the composite is flattened with hierarchical names and delegated ports.
    let names: Vec<&str> = w.components.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["Src", "Filter.Stage1", "Filter.Stage2", "Dst"]);
    let raw: Vec<String> = w
        .connections
        .iter()
        .map(|c| format!("{} -> {}", c.source, c.target))
        .collect();
    assert_eq!(
        raw,
        [
            "Filter.Stage1.mid -> Filter.Stage2.mid",
            "Src.out -> Filter.Stage1.in",
            "Filter.Stage2.out -> Dst.in",
            "Src.evt -> Filter.Stage2.evt",
            "Src.svc -> Filter.Stage2.svc",
        ]
    );
    // Members of a composite run on the composite's node and share executors like any others.
    assert_eq!(w.nodes.len(), 1);
    assert_eq!(w.nodes[0].executors[0].members, names);
}

#[test]
fn composites_nest_to_any_depth() {
    let d = fixture();
    d.write(
        "Leaf.xml",
        &component("Leaf", P10, &[&data("in", "double", "input")]),
    );
    d.write(
        "Mid.xml",
        &composite(
            "Mid",
            &[("Leaf", "Leaf.xml")],
            &[("Leaf", "in", "data", "input", "midIn")],
            &[],
        ),
    );
    d.write(
        "Outer.xml",
        &composite(
            "Outer",
            &[("Mid", "Mid.xml")],
            &[("Mid", "midIn", "data", "input", "outerIn")],
            &[],
        ),
    );
    d.write(
        "Top.xml",
        &composite(
            "Top",
            &[("Outer", "Outer.xml")],
            &[("Outer", "outerIn", "data", "input", "in")],
            &[],
        ),
    );
    let p = d.write(
        "app.xml",
        &app(
            &[("Src", "Src.xml"), ("Top", "Top.xml")],
            &[("data", "Src", "out", "Top", "in")],
        ),
    );
    let plan = check_file(&p)
        .unwrap_or_else(|e| panic!("{e}"))
        .plan
        .expect("plan");
    assert_eq!(plan.components[1].name, "Top.Outer.Mid.Leaf");
    assert_eq!(
        plan.connections[0].target.to_string(),
        "Top.Outer.Mid.Leaf.in"
    );
    let composites: Vec<&str> = plan.composites.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(composites, ["Top.Outer.Mid", "Top.Outer", "Top"]);

    // A composite checked on its own has a plan too.
    let o = check_file(d.path("Outer.xml")).expect("composite checks");
    assert_eq!(o.kind, ProfileKind::Composite);
    let plan = o.plan.expect("plan");
    assert_eq!(plan.components[0].name, "Mid.Leaf");
    assert_eq!(plan.nodes[0].id(), profiles::DEFAULT_NODE);
}

#[test]
fn cycles_in_composite_nesting_are_listed() {
    let d = fixture();
    d.write("A.xml", &composite("A", &[("b", "B.xml")], &[], &[]));
    d.write("B.xml", &composite("B", &[("a", "A.xml")], &[], &[]));
    let p = d.write("app.xml", &app(&[("top", "A.xml")], &[]));
    let err = check_file(&p).expect_err("cycle");
    let errs = errors(&err);
    assert_eq!(errs.len(), 1, "{err}");
    // B.xml line 5: `    <subcomponent><name>a</name><reference>`.
    assert_eq!(place(errs[0]), ("B.xml".into(), 5, 33, "reference".into()));
    assert_eq!(
        errs[0].message,
        "composite nesting cycle: A (A.xml) -> B (B.xml) -> A (A.xml)"
    );

    d.write(
        "Self.xml",
        &composite("Self", &[("me", "Self.xml")], &[], &[]),
    );
    let p = d.write("app2.xml", &app(&[("s", "Self.xml")], &[]));
    assert_single_error(
        &p,
        ("Self.xml", 5, 34, "reference"),
        &["composite nesting cycle: Self (Self.xml) -> Self (Self.xml)"],
    );
}

#[test]
fn export_ports_must_resolve() {
    let d = fixture();
    d.write(
        "Leaf.xml",
        &component("Leaf", P10, &[&data("in", "double", "input")]),
    );
    // Line 8: the export_port (after the subcomponent at line 5, `</subcomponents>` and `<export_ports>`).
    d.write(
        "NoSub.xml",
        &composite(
            "NoSub",
            &[("Leaf", "Leaf.xml")],
            &[("Ghost", "in", "data", "input", "in")],
            &[],
        ),
    );
    assert_single_error(
        &d.path("NoSub.xml"),
        ("NoSub.xml", 8, 5, "export_port"),
        &["export port 'in': composite 'NoSub' has no subcomponent 'Ghost'"],
    );
    d.write(
        "NoPort.xml",
        &composite(
            "NoPort",
            &[("Leaf", "Leaf.xml")],
            &[("Leaf", "inn", "data", "input", "in")],
            &[],
        ),
    );
    assert_single_error(
        &d.path("NoPort.xml"),
        ("NoPort.xml", 8, 5, "export_port"),
        &["has no data port 'inn'"],
    );
    d.write(
        "WrongDir.xml",
        &composite(
            "WrongDir",
            &[("Leaf", "Leaf.xml")],
            &[("Leaf", "in", "data", "output", "in")],
            &[],
        ),
    );
    assert_single_error(
        &d.path("WrongDir.xml"),
        ("WrongDir.xml", 8, 5, "export_port"),
        &["export port 'in' is declared output, but Leaf.in is an input port"],
    );
    // From outside, the export keeps the inner port's direction.
    d.write(
        "Box.xml",
        &composite(
            "Box",
            &[("Leaf", "Leaf.xml")],
            &[("Leaf", "in", "data", "input", "in")],
            &[],
        ),
    );
    let p = d.write(
        "app.xml",
        &app(
            &[("Box", "Box.xml"), ("Dst", "Dst.xml")],
            &[("data", "Box", "in", "Dst", "in")],
        ),
    );
    assert_single_error(
        &p,
        ("app.xml", 10, 7, "port_connection"),
        &["direction mismatch: source Box.in is an input port"],
    );
}
