//! Lowering: executors, nodes, hosts, routes, types.

use super::*;

#[test]
fn executors_form_by_period_priority_policy_and_core() {
    let d = fixture();
    let spec = [
        (
            "A",
            "<type>periodic</type><period>10</period><priority>10</priority>",
        ),
        (
            "B",
            "<type>periodic-shared</type><period>10</period><priority>10</priority>",
        ),
        (
            "C",
            "<type>periodic-exclusive</type><period>10</period><priority>10</priority>",
        ),
        (
            "D",
            "<type>periodic</type><period>0.5</period><priority>10</priority>",
        ),
        (
            "E",
            "<type>periodic</type><period>10</period><priority>10</priority><core>1</core>",
        ),
        ("F", "<type>aperiodic</type>"),
        ("G", "<type>passive</type>"),
        (
            "H",
            "<type>periodic</type><period>10</period><priority>10</priority><policy>SCHED_RR</policy>",
        ),
        (
            "I",
            "<type>periodic</type><period>10</period><priority>10</priority>",
        ),
    ];
    for (n, e) in spec {
        d.write(&format!("{n}.xml"), &component(n, e, &[]));
    }
    let subs: Vec<(&str, String)> = spec.iter().map(|(n, _)| (*n, format!("{n}.xml"))).collect();
    let subs: Vec<(&str, &str)> = subs.iter().map(|(n, f)| (*n, f.as_str())).collect();
    let p = d.write("app.xml", &app(&subs, &[]));
    let plan = check_file(&p)
        .unwrap_or_else(|e| panic!("{e}"))
        .plan
        .expect("plan");
    let node = &plan.nodes[0];
    let got: Vec<(&str, ExecutorKind, Vec<&str>)> = node
        .executors
        .iter()
        .map(|e| {
            (
                e.name.as_str(),
                e.kind,
                e.members.iter().map(String::as_str).collect(),
            )
        })
        .collect();
    assert_eq!(
        got,
        [
            (
                "periodic-10ms-fifo-10",
                ExecutorKind::Periodic,
                vec!["A", "B", "I"]
            ),
            ("exclusive-C", ExecutorKind::PeriodicExclusive, vec!["C"]),
            ("periodic-500us-fifo-10", ExecutorKind::Periodic, vec!["D"]),
            ("periodic-10ms-fifo-10-2", ExecutorKind::Periodic, vec!["E"]),
            ("thread-F", ExecutorKind::Thread, vec!["F"]),
            ("periodic-10ms-rr-10", ExecutorKind::Periodic, vec!["H"]),
        ]
    );
    assert_eq!(node.executors[3].core, CoreSelection::Pinned(1));
    assert_eq!(node.executors[2].period, Some(Duration::from_micros(500)));
    assert_eq!(node.executors[4].policy, SchedPolicy::Other);
    assert_eq!(node.passive, ["G"]);
    assert_eq!(plan.component("G").expect("G").executor, None);
    assert!(
        plan.to_string()
            .contains("  passive (port service thread):\n    G\n")
    );
}

#[test]
fn nodes_hosts_and_transports() {
    let d = fixture();
    let text = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>
<application_profile>
  <name>dist</name>
  <nodes>
    <node id=\"base\"/>
    <node id=\"arm\" host=\"arm-pc\" restart=\"never\"/>
    <node id=\"spare\"/>
  </nodes>
  <subcomponents>
    <subcomponent><name>Src</name><node_id>base</node_id><reference>Src.xml</reference><cris_device>sim</cris_device></subcomponent>
    <subcomponent><name>Dst</name><node_id>arm</node_id><reference>Dst.xml</reference></subcomponent>
  </subcomponents>
  <port_connections>
    <port_connection port_type=\"data\"><source component_name=\"Src\" port_name=\"out\"/><target component_name=\"Dst\" port_name=\"in\"/><queue_size>5</queue_size><policy>LIFO</policy></port_connection>
    <port_connection port_type=\"event\" transport=\"shm\"><source component_name=\"Src\" port_name=\"evt\"/><target component_name=\"Dst\" port_name=\"evt\"/></port_connection>
  </port_connections>
</application_profile>
";
    let p = d.write("dist.xml", text);
    let err = check_file(&p).expect_err("shm across hosts");
    let errs = errors(&err);
    assert_eq!(errs.len(), 1, "{err}");
    assert_eq!(
        place(errs[0]),
        ("dist.xml".into(), 15, 5, "port_connection".into())
    );
    assert!(
        errs[0]
            .message
            .contains("transport shm needs both ends on one host")
    );
    // The unused node is a warning.
    // The unused node and the unconnected required service port are warnings.
    let warns: Vec<_> = err
        .warnings()
        .map(|w| (place(w), w.message.clone()))
        .collect();
    assert_eq!(
        warns,
        [
            (
                ("dist.xml".into(), 7, 5, "node".into()),
                "node 'spare' runs no component".into()
            ),
            (
                ("dist.xml".into(), 10, 5, "subcomponent".into()),
                "required service port Src.svc is not connected; its calls will fail".into()
            ),
        ]
    );

    let p = d.write("dist2.xml", &text.replace(" transport=\"shm\"", ""));
    let o = check_file(&p).unwrap_or_else(|e| panic!("{e}"));
    let plan = o.plan.expect("plan");
    let c = &plan.connections[0];
    assert_eq!(
        (c.same_node, c.same_host, c.route),
        (false, false, Route::Zenoh)
    );
    assert_eq!(c.queue, Some(InputPolicy::Lifo { size: 5 }));
    assert_eq!(
        plan.node("arm").expect("arm").spec.host.as_deref(),
        Some("arm-pc")
    );
    assert_eq!(
        plan.node("arm").expect("arm").spec.restart,
        RestartPolicy::Never
    );
    assert_eq!(
        plan.component("Src").expect("Src").cris_device.as_deref(),
        Some("sim")
    );

    // A node_id that <nodes> does not declare.
    let p = d.write(
        "dist3.xml",
        &text.replace("<node_id>arm</node_id>", "<node_id>wrist</node_id>"),
    );
    let err = check_file(&p).expect_err("undeclared node");
    let errs = errors(&err);
    assert!(
        errs.iter().any(
            |e| place(e) == ("dist3.xml".into(), 11, 5, "subcomponent".into())
                && e.message.contains("node 'wrist' of Dst is not declared")
        ),
        "{err}"
    );
}

#[test]
fn unmapped_and_nested_types() {
    let d = fixture();
    d.write(
        "Cam.xml",
        &component(
            "Cam",
            P10,
            &[
                &data("img", "cv::Mat", "output"),
                &data("scan", "std::vector&lt;float&gt;", "output"),
            ],
        ),
    );
    let o = check_file(d.path("Cam.xml")).expect("unmapped types are warnings");
    assert_eq!(o.diagnostics.len(), 1);
    assert!(
        o.diagnostics[0]
            .message
            .contains("a Rust payload type named 'cv::Mat' must be registered")
    );
    d.write(
        "Nest.xml",
        &component(
            "Nest",
            P10,
            &[&data(
                "grid",
                "std::vector&lt;std::vector&lt;int&gt; &gt;",
                "output",
            )],
        ),
    );
    let col = "    <data_port><name>grid</name>".len() as u32 + 1;
    assert_single_error(
        &d.path("Nest.xml"),
        ("Nest.xml", 6, col, "data_type"),
        &["nested vector"],
    );
}
