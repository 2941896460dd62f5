//! Integration tests of the `profiles` crate: the OPRoS samples, the examples, every error with
//! its exact location, composites, plans, and a property test that no input makes it panic.

use std::path::{Path, PathBuf};
use std::time::Duration;

use profiles::model::{PortKind, QueuePolicy, QueueSpec, RestartPolicy, Transport};
use profiles::{
    CheckOutcome, Diagnostic, ExecutorKind, LoadError, MissingRegistration, Plan, ProfileKind,
    TypeKind, check_file, load_plan, parse_bytes,
};
use proptest::prelude::*;
use rt_executor::spec::{CoreSelection, ExecutionMode, SchedPolicy};

fn manifest() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn helloworld() -> PathBuf {
    manifest().join("tests/data/opros-samples/helloworld")
}

const SAMPLE_FILES: [&str; 5] = [
    "HelloMaker.xml",
    "MessagePrinter.xml",
    "MessagePrint.xml",
    "UserDataType.xml",
    "hello.xml",
];

/// A temporary directory of profile files.
struct Dir(tempfile::TempDir);

impl Dir {
    fn new() -> Self {
        Dir(tempfile::tempdir().expect("temporary directory"))
    }

    fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.0.path().join(name);
        std::fs::write(&p, text).expect("write profile");
        p
    }

    fn path(&self, name: &str) -> PathBuf {
        self.0.path().join(name)
    }
}

fn file_of(d: &Diagnostic) -> String {
    d.location.file_name().to_string()
}

/// `(file name, line, column, element)` of a diagnostic.
fn place(d: &Diagnostic) -> (String, u32, u32, String) {
    (
        file_of(d),
        d.location.line,
        d.location.column,
        d.element.clone(),
    )
}

fn errors(e: &LoadError) -> Vec<&Diagnostic> {
    e.errors().collect()
}

/// Asserts that checking `path` fails with exactly one error, at the given place, whose message
/// contains every one of `needles`.
fn assert_single_error(path: &Path, at: (&str, u32, u32, &str), needles: &[&str]) -> Diagnostic {
    let err = match check_file(path) {
        Ok(o) => panic!("expected an error, got success:\n{o}"),
        Err(e) => e,
    };
    let errs = errors(&err);
    assert_eq!(errs.len(), 1, "expected exactly one error:\n{err}");
    let d = errs[0];
    assert_eq!(
        place(d),
        (at.0.to_string(), at.1, at.2, at.3.to_string()),
        "wrong place: {d}"
    );
    for n in needles {
        assert!(d.message.contains(n), "message lacks '{n}': {d}");
    }
    d.clone()
}

// ---------------------------------------------------------------------------------------------
// The OPRoS samples

#[test]
fn samples_are_byte_identical_copies_when_the_originals_are_present() {
    let shared = Path::new("/work/shared/opros-samples/helloworld");
    if !shared.exists() {
        // A clean clone has only the copies.
        return;
    }
    for f in SAMPLE_FILES {
        let a = std::fs::read(shared.join(f)).expect("original");
        let b = std::fs::read(helloworld().join(f)).expect("copy");
        assert_eq!(a, b, "{f} differs from the OPRoS original");
    }
}

#[test]
fn every_sample_parses_and_checks() {
    let mut seen = 0;
    for entry in walk(&manifest().join("tests/data/opros-samples")) {
        let bytes = std::fs::read(&entry).expect("read sample");
        let parsed = parse_bytes(&entry, &bytes);
        assert!(
            parsed.profile.is_some(),
            "{} does not parse",
            entry.display()
        );
        assert!(
            parsed.diagnostics.iter().all(|d| !d.is_error()),
            "{}: {:?}",
            entry.display(),
            parsed.diagnostics
        );
        let outcome = check_file(&entry).unwrap_or_else(|e| panic!("{}:\n{e}", entry.display()));
        assert!(outcome.diagnostics.iter().all(|d| !d.is_error()));
        seen += 1;
    }
    assert_eq!(seen, SAMPLE_FILES.len());
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .expect("read dir")
        .map(|e| e.expect("entry").path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            out.extend(walk(&p));
        } else if p.extension().is_some_and(|e| e == "xml") {
            out.push(p);
        }
    }
    out
}

#[test]
fn sample_warts_are_reported_at_their_location() {
    let outcome = check_file(helloworld().join("hello.xml")).expect("hello.xml checks");
    let got: Vec<(String, u32, u32, String)> = outcome.diagnostics.iter().map(place).collect();
    let expected = [
        // No XML declaration.
        ("hello.xml", 1, 1, "?xml"),
        // `<!--port_connection ... -->>`: the second '>' is stray text.
        ("hello.xml", 31, 63, "port_connections"),
        // `instance_creation` where the OPRoS engine reads `creation_type`.
        ("HelloMaker.xml", 17, 2, "instance_creation"),
        // `UserDataOut` declared as an input.
        ("HelloMaker.xml", 31, 2, "data_port"),
        // `UserDataType` used without a data_type_list.
        ("HelloMaker.xml", 33, 3, "data_type"),
        // `<exports><var .../></exports>`.
        ("MessagePrinter.xml", 20, 1, "exports"),
        ("MessagePrinter.xml", 37, 3, "data_type"),
    ];
    let expected: Vec<(String, u32, u32, String)> = expected
        .iter()
        .map(|(f, l, c, e)| (f.to_string(), *l, *c, e.to_string()))
        .collect();
    assert_eq!(got, expected, "{outcome}");
    assert!(outcome.diagnostics.iter().all(|d| !d.is_error()));

    let text: Vec<String> = outcome.diagnostics.iter().map(|d| d.to_string()).collect();
    assert!(text[0].ends_with("hello.xml:1:1: warning: <?xml> no XML declaration (<?xml version=\"1.0\" encoding=\"UTF-8\"?>); the file is read as UTF-8"));
    assert!(text[1].ends_with("hello.xml:31:63: warning: <port_connections> stray text '>' after a comment (a comment closed with '-->>'?); ignored"));
    assert!(text[3].ends_with(
        "HelloMaker.xml:31:2: warning: <data_port> 'UserDataOut' is named like an output but declared as input"
    ));
    assert!(text[4].contains("struct 'UserDataType' is taken from UserDataType.xml"));
    assert!(text[5].contains("<exports> declares OPRoS monitoring variables"));
}

#[test]
fn helloworld_sample_yields_the_expected_plan() {
    let outcome = check_file(helloworld().join("hello.xml")).expect("hello.xml checks");
    assert_eq!(outcome.kind, ProfileKind::Application);
    assert_eq!(outcome.name, "hello");
    let plan = outcome.plan.as_ref().expect("an application has a plan");
    assert_eq!(plan.components.len(), 2);
    assert_eq!(plan.nodes.len(), 1);
    let node = &plan.nodes[0];
    assert_eq!(node.id(), "TestRobot.Com1");
    assert_eq!(node.executors.len(), 2);
    let periods: Vec<Option<Duration>> = node.executors.iter().map(|e| e.period).collect();
    assert_eq!(
        periods,
        [
            Some(Duration::from_millis(200)),
            Some(Duration::from_millis(30))
        ]
    );
    for (e, member) in node.executors.iter().zip(["HelloMaker", "MessagePrinter"]) {
        assert_eq!(e.kind, ExecutorKind::Periodic);
        assert_eq!(e.priority, 1);
        assert_eq!(e.policy, SchedPolicy::Fifo);
        assert_eq!(e.core, CoreSelection::Auto);
        assert_eq!(e.members, [member]);
    }
    assert!(node.passive.is_empty());

    assert_eq!(plan.connections.len(), 3);
    let conns: Vec<(PortKind, String, String, String)> = plan
        .connections
        .iter()
        .map(|c| {
            (
                c.kind,
                c.source.to_string(),
                c.target.to_string(),
                c.type_name.clone(),
            )
        })
        .collect();
    assert_eq!(
        conns,
        [
            (
                PortKind::Service,
                "HelloMaker.MessagePrint".into(),
                "MessagePrinter.MessagePrint".into(),
                "MessagePrint".into()
            ),
            (
                PortKind::Data,
                "HelloMaker.DataOut".into(),
                "MessagePrinter.DataIn".into(),
                "str".into()
            ),
            (
                PortKind::Event,
                "HelloMaker.EventOut".into(),
                "MessagePrinter.EventIn".into(),
                "str".into()
            ),
        ]
    );
    assert!(
        plan.connections
            .iter()
            .all(|c| c.same_node && c.transport == Transport::Shm)
    );
    assert_eq!(
        plan.connections[1].queue,
        Some(QueueSpec {
            policy: QueuePolicy::Fifo,
            size: 10
        })
    );
    assert_eq!(plan.connections[0].queue, None);

    let maker = plan.component("HelloMaker").expect("HelloMaker");
    assert_eq!(maker.implementation, "HelloMaker");
    assert_eq!(maker.executor.as_deref(), Some("periodic-200ms-fifo-1"));
    assert_eq!(maker.properties[0].name, "message");
    assert_eq!(maker.properties[0].value, "10");
    let user = maker
        .ports
        .iter()
        .find(|p| p.name == "UserDataOut")
        .expect("port");
    let t = user.data_type.as_ref().expect("type");
    assert_eq!(
        (t.canonical.as_str(), t.kind),
        ("UserDataType", TypeKind::Struct)
    );
    assert_eq!(
        maker.execution,
        ExecutionMode::periodic(Duration::from_millis(200), 1)
    );
}

#[test]
fn sample_components_alone_check_with_their_references() {
    let o = check_file(helloworld().join("HelloMaker.xml")).expect("HelloMaker checks");
    assert_eq!(o.kind, ProfileKind::Component);
    assert!(o.plan.is_none());
    assert_eq!(o.diagnostics.len(), 3);
    let s = check_file(helloworld().join("MessagePrint.xml")).expect("MessagePrint checks");
    assert_eq!(s.kind, ProfileKind::ServicePortType);
    assert!(s.diagnostics.is_empty());
    let d = check_file(helloworld().join("UserDataType.xml")).expect("UserDataType checks");
    assert_eq!(d.kind, ProfileKind::DataType);
    assert_eq!(
        d.to_string(),
        format!(
            "data types ({})\n  struct UserDataType {{ name: str, level: i32 }}\nok: data type profile checked, 0 warnings",
            helloworld().join("UserDataType.xml").display()
        )
    );
    // A component alone cannot be deployed.
    let e = load_plan(helloworld().join("HelloMaker.xml")).expect_err("not deployable");
    assert!(
        errors(&e)[0]
            .message
            .contains("only an application or composite")
    );
}

// ---------------------------------------------------------------------------------------------
// Our helloworld example for the demo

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
    let (plan, warnings) = load_plan(manifest().join("examples/hello/hello.xml")).expect("plan");
    assert!(warnings.is_empty());
    let json = serde_json::to_string_pretty(&plan).expect("serialise");
    assert!(json.contains("\"implementation\": \"HelloMaker\""));
    let back: Plan = serde_json::from_str(&json).expect("deserialise");
    assert_eq!(back, plan);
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

// ---------------------------------------------------------------------------------------------
// Building blocks for the error tests

/// A component with a periodic execution and the given ports (one per line).
fn component(name: &str, exec: &str, ports: &[&str]) -> String {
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

const P10: &str = "<type>periodic</type><period>10</period><priority>10</priority>";

fn data(name: &str, ty: &str, usage: &str) -> String {
    format!(
        "<data_port><name>{name}</name><data_type>{ty}</data_type><usage>{usage}</usage></data_port>"
    )
}

fn event(name: &str, ty: &str, usage: &str) -> String {
    format!(
        "<event_port><name>{name}</name><data_type>{ty}</data_type><usage>{usage}</usage></event_port>"
    )
}

fn service(name: &str, usage: &str) -> String {
    format!(
        "<service_port><name>{name}</name><type>Calc</type><usage>{usage}</usage><reference>Calc.xml</reference></service_port>"
    )
}

const CALC: &str = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>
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
fn fixture() -> Dir {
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
fn app(subs: &[(&str, &str)], conns: &[(&str, &str, &str, &str, &str)]) -> String {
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

const SRC_DST: &[(&str, &str)] = &[("Src", "Src.xml"), ("Dst", "Dst.xml")];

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

// ---------------------------------------------------------------------------------------------
// Errors, each at its exact place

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

// ---------------------------------------------------------------------------------------------
// Composites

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
    Option<QueueSpec>,
    Transport,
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
                k.transport,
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

// ---------------------------------------------------------------------------------------------
// Lowering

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
        (c.same_node, c.same_host, c.transport),
        (false, false, Transport::Zenoh)
    );
    assert_eq!(
        c.queue,
        Some(QueueSpec {
            policy: QueuePolicy::Lifo,
            size: 5
        })
    );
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

// ---------------------------------------------------------------------------------------------
// No input makes the parser panic

fn sample_bytes() -> Vec<Vec<u8>> {
    SAMPLE_FILES
        .iter()
        .map(|f| std::fs::read(helloworld().join(f)).expect("sample"))
        .collect()
}

#[derive(Debug, Clone)]
enum Mutation {
    Flip(usize, u8),
    Insert(usize, u8),
    InsertText(usize, &'static str),
    Delete(usize, usize),
    Truncate(usize),
}

fn apply(mut bytes: Vec<u8>, muts: &[Mutation]) -> Vec<u8> {
    for m in muts {
        let n = bytes.len().max(1);
        match m {
            Mutation::Flip(i, b) => {
                if !bytes.is_empty() {
                    let i = i % n;
                    bytes[i] ^= b;
                }
            }
            Mutation::Insert(i, b) => bytes.insert(i % (bytes.len() + 1), *b),
            Mutation::InsertText(i, t) => {
                let at = i % (bytes.len() + 1);
                bytes.splice(at..at, t.bytes());
            }
            Mutation::Delete(i, len) => {
                if !bytes.is_empty() {
                    let start = i % n;
                    let end = (start + len).min(bytes.len());
                    bytes.drain(start..end);
                }
            }
            Mutation::Truncate(i) => bytes.truncate(i % n),
        }
    }
    bytes
}

const SNIPPETS: &[&str] = &[
    "<",
    ">",
    "</",
    "/>",
    "<!--",
    "-->",
    "&",
    "&amp;",
    "&#0;",
    "&#xFFFFFF;",
    "\"",
    "'",
    "<![CDATA[",
    "]]>",
    "<?xml version=\"1.0\"?>",
    "<period>",
    "</period>",
    "-1",
    "0",
    "1e99",
    "99999999999999999999",
    "0.0000001",
    "<priority>",
    "</priority>",
    "<core>",
    "auto",
    "<data_port>",
    "</data_port>",
    "<subcomponent>",
    "<reference>",
    "../",
    "/etc/passwd",
    "hello.xml",
    "HelloMaker.xml",
    "std::vector<std::vector<int>>",
    "\u{feff}",
    "\u{0}",
    "é",
    "\r\n",
];

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 1u8..=255).prop_map(|(i, b)| Mutation::Flip(i, b)),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Insert(i, b)),
        (any::<usize>(), prop::sample::select(SNIPPETS))
            .prop_map(|(i, t)| Mutation::InsertText(i, t)),
        (any::<usize>(), 1usize..64).prop_map(|(i, n)| Mutation::Delete(i, n)),
        any::<usize>().prop_map(Mutation::Truncate),
    ]
}

/// Every diagnostic points into the file (or at the whole file).
fn assert_sane(bytes: &[u8], diags: &[Diagnostic]) {
    let lines = bytes.iter().filter(|&&b| b == b'\n').count() as u32 + 1;
    for d in diags {
        assert!(d.location.line <= lines, "line beyond the file: {d}");
        assert!(d.location.line == 0 || d.location.column >= 1, "{d}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        let out = parse_bytes("random.xml", &bytes);
        assert_sane(&bytes, &out.diagnostics);
    }

    #[test]
    fn mutated_samples_never_panic(which in 0usize..SAMPLE_FILES.len(), muts in prop::collection::vec(mutation(), 1..8)) {
        let bytes = apply(sample_bytes()[which].clone(), &muts);
        let out = parse_bytes(helloworld().join(SAMPLE_FILES[which]), &bytes);
        assert_sane(&bytes, &out.diagnostics);
    }

    #[test]
    fn token_soup_never_panics(tokens in prop::collection::vec(prop::sample::select(SNIPPETS), 0..64)) {
        let text: String = tokens.concat();
        let out = parse_bytes("soup.xml", text.as_bytes());
        assert_sane(text.as_bytes(), &out.diagnostics);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// The whole check (references followed) on a mutated application or component file.
    #[test]
    fn mutated_applications_never_panic_the_check(which in prop::sample::select(vec![1usize, 2, 5]), muts in prop::collection::vec(mutation(), 1..6)) {
        let d = Dir::new();
        let originals = sample_bytes();
        for (f, b) in SAMPLE_FILES.iter().zip(&originals) {
            std::fs::write(d.path(f), b).expect("write");
        }
        let target = match which { 1 => "HelloMaker.xml", 2 => "MessagePrinter.xml", _ => "hello.xml" };
        let idx = SAMPLE_FILES.iter().position(|f| *f == target).expect("sample");
        let mutated = apply(originals[idx].clone(), &muts);
        std::fs::write(d.path(target), &mutated).expect("write");
        match check_file(d.path("hello.xml")) {
            Ok(o) => check_outcome_is_consistent(&o),
            Err(e) => prop_assert!(e.errors().count() >= 1),
        }
    }
}

fn check_outcome_is_consistent(o: &CheckOutcome) {
    assert!(o.diagnostics.iter().all(|d| !d.is_error()));
    if let Some(plan) = &o.plan {
        let _ = plan.to_string();
        for c in &plan.connections {
            assert!(plan.component(&c.source.component).is_some());
            assert!(plan.component(&c.target.component).is_some());
        }
    }
}
