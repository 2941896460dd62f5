//! Our helloworld example for the demo: its plan, printed and as JSON.

use super::*;

const HELLO_DISPLAY: &str = "\
application 'hello' (@/hello.xml)
2 components on 2 nodes, 2 executors, 3 connections

node maker (this host; restart on-failure, at most 3 times, backoff 200 ms)
  executor periodic-200ms-fifo-50: every 200 ms, SCHED_FIFO priority 50, core auto
    HelloMaker

node printer (this host; restart on-failure, at most 3 times, backoff 200 ms)
  executor periodic-30ms-fifo-51: every 30 ms, SCHED_FIFO priority 51, core auto
    MessagePrinter

connections
  data    HelloMaker.DataOut -> MessagePrinter.DataIn             [str, FIFO 10, shm, across nodes]
  event   HelloMaker.EventOut -> MessagePrinter.EventIn           [str, FIFO 16, shm, across nodes]
  service HelloMaker.MessagePrint -> MessagePrinter.MessagePrint  [MessagePrint, shm, across nodes]";

#[test]
fn example_hello_checks_without_warnings_on_two_nodes() {
    let dir = manifest().join("examples/hello");
    for f in [
        "hello.xml",
        "HelloMaker.xml",
        "MessagePrinter.xml",
        "MessagePrint.xml",
    ] {
        let o = check_file(dir.join(f)).unwrap_or_else(|e| panic!("{f}:\n{e}"));
        assert!(o.diagnostics.is_empty(), "{f}: {:?}", o.diagnostics);
    }
    let o = check_file(dir.join("hello.xml")).expect("hello checks");
    let plan = o.plan.as_ref().expect("plan");
    let shown = plan.to_string().replace(&dir.display().to_string(), "@");
    assert_eq!(shown, HELLO_DISPLAY);
    assert_eq!(
        o.to_string().replace(&dir.display().to_string(), "@"),
        format!("{HELLO_DISPLAY}\nok: application profile checked, 0 warnings")
    );
    let nodes: Vec<&str> = plan.nodes.iter().map(|n| n.id()).collect();
    assert_eq!(nodes, ["maker", "printer"]);
    assert_eq!(plan.nodes[0].spec.restart, RestartPolicy::OnFailure);
    let kinds: Vec<PortKind> = plan.connections.iter().map(|c| c.kind).collect();
    assert_eq!(kinds, [PortKind::Data, PortKind::Event, PortKind::Service]);
    assert!(plan.connections.iter().all(|c| !c.same_node && c.same_host));
    let printer = plan.component("MessagePrinter").expect("printer");
    assert_eq!(printer.node, "printer");
    assert_eq!(
        printer.execution,
        ExecutionMode::periodic(Duration::from_millis(30), 51)
    );
    assert_eq!(plan.components_on("maker").count(), 1);
    assert_eq!(plan.connections_of("printer").count(), 3);
}

#[test]
fn plans_serialise_to_json_and_back() {
    for app in [
        manifest().join("examples/hello/hello.xml"),
        manifest().join("examples/robot/robot.xml"),
        helloworld().join("hello.xml"),
    ] {
        let (plan, _) = load_plan(&app).unwrap_or_else(|e| panic!("{}:\n{e}", app.display()));
        let json = serde_json::to_string_pretty(&plan).expect("serialise");
        let back: Plan = serde_json::from_str(&json).expect("deserialise");
        assert_eq!(back, plan, "{}", app.display());
        // Queues keep the profile's form in JSON.
        assert!(json.contains("\"policy\": \"Fifo\""), "{json}");
    }
    let (plan, _) = load_plan(manifest().join("examples/hello/hello.xml")).expect("plan");
    let json = serde_json::to_string_pretty(&plan).expect("serialise");
    assert!(json.contains("\"implementation\": \"HelloMaker\""));
    assert!(json.contains("\"route\": \"Shm\""));
    assert!(
        json.contains("\"queue\": {\n            \"policy\": \"Fifo\",\n            \"size\": 10")
    );
}

/// The plan holds what an engine needs of the service port type profiles, so that no engine
/// reads XML: every method with its request and response types by canonical name and its call
/// type, in the profile's order.
#[test]
fn plans_carry_service_methods_and_port_layer_kinds() {
    let (plan, _) = load_plan(manifest().join("examples/robot/robot.xml")).expect("plan");
    let processor = plan.component("RobotProcessor").expect("RobotProcessor");
    let wheels = processor
        .ports
        .iter()
        .find(|p| p.kind == PortKind::Service && p.direction == PortDirection::Provided)
        .expect("a provided service port");
    assert_eq!(wheels.service_type.as_deref(), Some("WheelControl"));
    let methods: Vec<(&str, &str, &str, CallType)> = wheels
        .methods
        .iter()
        .map(|m| {
            (
                m.name.as_str(),
                m.request.as_str(),
                m.response.as_str(),
                m.call_type,
            )
        })
        .collect();
    assert_eq!(
        methods,
        [
            ("set_twist", "TwistCmd", "i32", CallType::Blocking),
            ("stop", "void", "void", CallType::Blocking),
            ("emergency_stop", "void", "void", CallType::NonBlocking),
            ("release", "void", "void", CallType::NonBlocking),
            ("get_odometry", "void", "OdometryMsg", CallType::Blocking),
        ]
    );
    assert!(wheels.methods.iter().all(|m| m.max_len == 1));
    // Both ends of a service connection carry the same methods.
    let cruise = plan.component("Cruise").expect("Cruise");
    let required = cruise
        .ports
        .iter()
        .find(|p| p.direction == PortDirection::Required)
        .expect("a required service port");
    assert_eq!(required.methods, wheels.methods);
    // Data and event ports carry no methods; input queues are port-layer policies.
    let (hello, _) = load_plan(manifest().join("examples/hello/hello.xml")).expect("plan");
    let printer = hello.component("MessagePrinter").expect("printer");
    let data_in = printer
        .ports
        .iter()
        .find(|p| p.name == "DataIn")
        .expect("DataIn");
    assert!(data_in.methods.is_empty());
    assert_eq!(data_in.direction, PortDirection::Input);
    assert_eq!(data_in.queue, Some(InputPolicy::Fifo { size: 10 }));
    let print = printer
        .ports
        .iter()
        .find(|p| p.name == "MessagePrint")
        .expect("MessagePrint");
    assert_eq!(
        print.methods,
        [MethodPlan {
            name: "print".into(),
            request: "str".into(),
            response: "void".into(),
            call_type: CallType::NonBlocking,
            max_len: 1,
        }]
    );
}

/// A method of several parameters takes a struct the implementation registers as
/// `<type>.<method>`.
#[test]
fn a_method_of_several_parameters_takes_a_struct_named_after_it() {
    let d = fixture();
    d.write(
        "Nav.xml",
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>
<service_port_type_profile><service_port_type><type_name>Nav</type_name>
<method name=\"go\" return_type=\"bool\" call_type=\"blocking\">
<param index=\"1\"><type>double</type><name>x</name></param>
<param index=\"2\"><type>double</type><name>y</name></param></method>
</service_port_type></service_port_type_profile>
",
    );
    d.write(
        "Pilot.xml",
        &component(
            "Pilot",
            P10,
            &["<service_port><name>nav</name><type>Nav</type><usage>required</usage><reference>Nav.xml</reference></service_port>"],
        ),
    );
    d.write(
        "Base.xml",
        &component(
            "Base",
            P10,
            &["<service_port><name>nav</name><type>Nav</type><usage>provided</usage><reference>Nav.xml</reference></service_port>"],
        ),
    );
    let p = d.write(
        "app.xml",
        &app(
            &[("Pilot", "Pilot.xml"), ("Base", "Base.xml")],
            &[("service", "Pilot", "nav", "Base", "nav")],
        ),
    );
    let (plan, _) = load_plan(&p).unwrap_or_else(|e| panic!("{e}"));
    let base = plan.component("Base").expect("Base");
    let m = &base.ports[0].methods[0];
    assert_eq!(
        (m.name.as_str(), m.request.as_str(), m.response.as_str()),
        ("go", "Nav.go", "bool")
    );
}

#[test]
fn missing_registrations_name_component_port_and_type() {
    let (plan, _) = load_plan(helloworld().join("hello.xml")).expect("plan");
    let missing = plan.missing_registrations(|c| c == "HelloMaker", |_| false);
    let text: Vec<String> = missing.iter().map(|m| m.to_string()).collect();
    assert_eq!(
        text,
        [
            "component HelloMaker port UserDataOut needs Rust type 'UserDataType' that nobody registered",
            "component MessagePrinter needs Rust component type 'MessagePrinter' that nobody registered",
            "component MessagePrinter port UserDataIn needs Rust type 'UserDataType' that nobody registered",
        ]
    );
    assert!(matches!(missing[1], MissingRegistration::Component { .. }));
    assert!(plan.missing_registrations(|_| true, |_| true).is_empty());
}
