//! The OPRoS samples (copied byte-identical): they parse, check, and report their warts at their place.

use super::*;

fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The copies match the originals' hashes and sizes recorded in `ORIGINALS.txt` (so that the
/// test runs in any clone, without the originals).
#[test]
fn samples_are_byte_identical_copies_of_the_originals() {
    let manifest = std::fs::read_to_string(helloworld().join("ORIGINALS.txt")).expect("manifest");
    let mut checked = Vec::new();
    for line in manifest.lines().filter(|l| !l.starts_with('#')) {
        let mut f = line.split_whitespace();
        let (Some(hash), Some(size), Some(name)) = (f.next(), f.next(), f.next()) else {
            panic!("bad manifest line '{line}'");
        };
        let copy = std::fs::read(helloworld().join(name)).expect("copy");
        assert_eq!(
            copy.len().to_string(),
            size,
            "{name}: size differs from the original"
        );
        assert_eq!(
            format!("{:016x}", fnv1a64(&copy)),
            hash,
            "{name} differs from the OPRoS original"
        );
        checked.push(name.to_string());
    }
    checked.sort();
    let mut expected: Vec<String> = SAMPLE_FILES.iter().map(|s| s.to_string()).collect();
    expected.sort();
    assert_eq!(checked, expected);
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
            .all(|c| c.same_node && c.route == Route::Local)
    );
    assert_eq!(
        plan.connections[1].queue,
        Some(InputPolicy::Fifo { size: 10 })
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
