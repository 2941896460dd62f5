//! Watching a running application's ports (`opros echo`, `hz`, `record`) against the helloworld
//! started by `opros run`, and drawing profiles (`opros graph`).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

fn opros() -> Command {
    Command::new(env!("CARGO_BIN_EXE_opros"))
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn hello() -> PathBuf {
    root().join("profiles/examples/hello/hello.xml")
}

/// `opros run` of the helloworld, stopped with SIGINT when dropped.
struct Running {
    child: Child,
    namespace: String,
}

impl Running {
    fn start() -> Running {
        let mut child = opros()
            .arg("run")
            .arg(hello())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (tx, rx) = mpsc::channel();
        let err = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines() {
                let Ok(l) = line else { return };
                if tx.send(l).is_err() {
                    return;
                }
            }
        });
        let deadline = Instant::now() + Duration::from_secs(60);
        let mut namespace = None;
        while Instant::now() < deadline {
            let Ok(l) = rx.recv_timeout(Duration::from_millis(100)) else {
                continue;
            };
            if let Some(i) = l.find("namespace ") {
                namespace = Some(
                    l[i + "namespace ".len()..]
                        .trim_end_matches(')')
                        .to_string(),
                );
            }
            if l.contains("all 2 nodes running") {
                break;
            }
        }
        let namespace = namespace.expect("opros run named its namespace");
        // Keep draining stderr so that the supervisor never blocks on it.
        std::thread::spawn(move || while rx.recv().is_ok() {});
        Running { child, namespace }
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(self.child.id() as i32),
            nix::sys::signal::Signal::SIGINT,
        );
        let _ = self.child.wait();
    }
}

/// Runs `opros ARGS` until it succeeds (the engines open their ports shortly after they
/// report running), with a generous guard.
fn until_ok(args: &[&str]) -> Output {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let out = opros().args(args).output().unwrap();
        if out.status.success() || Instant::now() > deadline {
            return out;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn json_lines(out: &Output) -> Vec<serde_json::Value> {
    text(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
        .collect()
}

#[test]
fn echo_hz_and_record_watch_the_running_helloworld() {
    let run = Running::start();
    let ns = run.namespace.as_str();

    // echo: the messages the maker sends ("Hello World N", its N-th cycle, is its send N-1).
    let out = until_ok(&["echo", ns, "HelloMaker.DataOut", "--count", "3", "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let lines = json_lines(&out);
    assert_eq!(lines.len(), 3);
    for w in lines.windows(2) {
        assert_eq!(w[1]["seq"].as_u64(), w[0]["seq"].as_u64().map(|s| s + 1));
    }
    for l in &lines {
        assert_eq!(l["type"], "str");
        let seq = l["seq"].as_u64().unwrap();
        assert_eq!(l["value"], format!("Hello World {}", seq + 1), "{l}");
    }
    let out = until_ok(&["echo", ns, "HelloMaker.EventOut", "--count", "2"]);
    let human = text(&out.stdout);
    assert_eq!(human.lines().count(), 2, "{human}");
    assert!(
        human.lines().all(|l| l.contains("] Hello World ")),
        "{human}"
    );

    // hz: the 200 ms period, from the send times the samples carry. The maker's releases are
    // absolute (every 200 ms from its start), so their mean interval holds on a busy machine.
    let out = until_ok(&["hz", ns, "HelloMaker.DataOut", "--count", "11", "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let r = &json_lines(&out)[0];
    let mean = r["mean_ms"].as_f64().unwrap();
    assert!((180.0..=220.0).contains(&mean), "{r}");
    assert!((r["rate_hz"].as_f64().unwrap() - 5.0).abs() <= 0.5, "{r}");
    assert_eq!(
        r["intervals"].as_u64().unwrap() + r["missed"].as_u64().unwrap(),
        10
    );
    for k in ["p50_ms", "p99_ms", "min_ms", "max_ms", "stddev_ms"] {
        assert!(r[k].as_f64().is_some(), "{k} in {r}");
    }

    // Service ports and inputs are refused with the reason.
    let out = opros()
        .args(["echo", ns, "HelloMaker.MessagePrint"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("service ports"),
        "{}",
        text(&out.stderr)
    );
    let out = opros()
        .args(["hz", ns, "MessagePrinter.DataIn"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("tap the output that sends to it (HelloMaker.DataOut)"),
        "{}",
        text(&out.stderr)
    );

    // record: both outputs, with their sequence numbers and the exact payloads.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("hello.mcap");
    let f = file.to_str().unwrap();
    let out = until_ok(&["record", ns, "-o", f, "--count", "10"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let got = opros::ops::record::read(&file).unwrap();
    assert_eq!(got.len(), 10);
    for port in ["HelloMaker.DataOut", "HelloMaker.EventOut"] {
        let mine: Vec<_> = got.iter().filter(|r| r.port == port).collect();
        assert!(!mine.is_empty(), "{port}");
        for r in &mine {
            assert_eq!(
                String::from_utf8(r.bytes.clone()).unwrap(),
                format!("Hello World {}", r.seq + 1)
            );
        }
        for w in mine.windows(2) {
            assert_eq!(w[1].seq, w[0].seq + 1, "{port}");
            assert!(w[1].stamp_ns > w[0].stamp_ns);
        }
    }
    // The channels say what they carry (what Foxglove shows).
    let bytes = std::fs::read(&file).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let mut topics: Vec<(String, String, String)> = summary
        .channels
        .values()
        .map(|c| {
            let s = c.schema.as_ref().expect("a schema");
            (
                c.topic.clone(),
                c.message_encoding.clone(),
                s.encoding.clone(),
            )
        })
        .collect();
    topics.sort();
    assert_eq!(
        topics,
        vec![
            (
                "HelloMaker.DataOut".to_string(),
                "json".to_string(),
                "jsonschema".to_string()
            ),
            (
                "HelloMaker.EventOut".to_string(),
                "json".to_string(),
                "jsonschema".to_string()
            ),
        ]
    );
    drop(run);
}

fn xml_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            xml_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "xml") {
            out.push(p);
        }
    }
}

/// (component names, connections `C.P->C.P`) of an SVG `opros graph` wrote; it must parse.
fn read_svg(svg: &str) -> (Vec<String>, Vec<String>) {
    use quick_xml::events::Event;
    let mut r = quick_xml::Reader::from_str(svg);
    let (mut comps, mut conns) = (Vec::new(), Vec::new());
    let mut root = None;
    loop {
        match r
            .read_event()
            .unwrap_or_else(|e| panic!("invalid SVG: {e}\n{svg}"))
        {
            Event::Eof => break,
            Event::Start(e) | Event::Empty(e) => {
                let name = String::from_utf8(e.name().as_ref().to_vec()).unwrap();
                root.get_or_insert(name);
                let attr = |k: &str| {
                    e.attributes()
                        .flatten()
                        .find(|a| a.key.as_ref() == k.as_bytes())
                        .map(|a| a.unescape_value().unwrap().into_owned())
                };
                match attr("class").as_deref() {
                    Some("component") => comps.push(attr("data-name").unwrap()),
                    Some("connection") => conns.push(format!(
                        "{}->{}",
                        attr("data-source").unwrap(),
                        attr("data-target").unwrap()
                    )),
                    _ => {}
                }
            }
            _ => {}
        }
    }
    assert_eq!(root.as_deref(), Some("svg"));
    (comps, conns)
}

#[test]
fn graph_draws_every_example_profile() {
    let dir = tempfile::tempdir().unwrap();
    let mut files = Vec::new();
    xml_files(&root().join("profiles/examples"), &mut files);
    // The OPRoS samples, as the repository keeps them for the profile tests.
    xml_files(
        &root().join("profiles/tests/data/opros-samples"),
        &mut files,
    );
    files.sort();
    let mut drawn = 0;
    for (i, f) in files.iter().enumerate() {
        let svg = dir.path().join(format!("{i}.svg"));
        let out = opros()
            .arg("graph")
            .arg(f)
            .args(["--format", "svg", "-o"])
            .arg(&svg)
            .output()
            .unwrap();
        let plan = profiles::check_file(f).ok().and_then(|o| o.plan);
        let Some(plan) = plan else {
            // Not an application or composite: refused, saying so.
            assert!(!out.status.success(), "{}", f.display());
            assert!(
                text(&out.stderr).contains("draws applications and composites"),
                "{}: {}",
                f.display(),
                text(&out.stderr)
            );
            continue;
        };
        assert!(
            out.status.success(),
            "{}: {}",
            f.display(),
            text(&out.stderr)
        );
        let (comps, conns) = read_svg(&std::fs::read_to_string(&svg).unwrap());
        for c in &plan.components {
            assert!(
                comps.contains(&c.name),
                "{}: {} not drawn",
                f.display(),
                c.name
            );
        }
        for k in &plan.connections {
            let e = format!("{}->{}", k.source, k.target);
            assert!(conns.contains(&e), "{}: {e} not drawn", f.display());
        }
        assert_eq!(comps.len(), plan.components.len());
        assert_eq!(conns.len(), plan.connections.len());
        drawn += 1;
    }
    assert!(drawn >= 2, "the examples have at least two applications");

    // The helloworld in every format: both components, the three connections by kind.
    let (comps, conns) = {
        let out = opros()
            .arg("graph")
            .arg(hello())
            .args(["--format", "svg"])
            .output()
            .unwrap();
        read_svg(&text(&out.stdout))
    };
    assert_eq!(comps, vec!["HelloMaker", "MessagePrinter"]);
    assert_eq!(
        conns,
        vec![
            "HelloMaker.DataOut->MessagePrinter.DataIn",
            "HelloMaker.EventOut->MessagePrinter.EventIn",
            "HelloMaker.MessagePrint->MessagePrinter.MessagePrint",
        ]
    );
    let dot = text(&opros().arg("graph").arg(hello()).output().unwrap().stdout);
    assert!(dot.starts_with("digraph \"hello\""), "{dot}");
    assert!(dot.contains("subgraph cluster_"), "{dot}");
    assert!(
        dot.contains("\"HelloMaker\":p0:e -> \"MessagePrinter\":p0:w [color=\"#1f77b4\""),
        "{dot}"
    );
    let mermaid = text(
        &opros()
            .arg("graph")
            .arg(hello())
            .args(["--format", "mermaid"])
            .output()
            .unwrap()
            .stdout,
    );
    assert!(mermaid.starts_with("flowchart LR"), "{mermaid}");
    assert_eq!(mermaid.matches(" -->|").count(), 3, "{mermaid}");
    assert!(mermaid.contains("-->|event|"), "{mermaid}");
}
