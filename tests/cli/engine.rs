//! `opros engine` on its own: an engine process needs only the plan `opros run` writes and the
//! host binary's registry. The test plans the helloworld, deletes every profile, and plays the
//! supervisor over the control socket: both engines bring their components to Active, exchange
//! data, events and calls, survive a crash of one of them (a fresh engine from the same plan
//! takes over), and stop cleanly.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// A bound on every wait (a failure, never a measurement).
const PATIENCE: Duration = Duration::from_secs(60);

fn opros() -> Command {
    Command::new(env!("CARGO_BIN_EXE_opros"))
}

/// One engine process and its end of the control socket.
struct Engine {
    child: Child,
    control: UnixStream,
    lines: BufReader<UnixStream>,
    node: String,
}

impl Engine {
    /// The next line the engine sends.
    fn next(&mut self) -> String {
        let mut line = String::new();
        match self.lines.read_line(&mut line) {
            Ok(0) => panic!("engine {} closed the socket", self.node),
            Ok(_) => line.trim_end().to_string(),
            Err(e) => panic!("engine {}: {e}", self.node),
        }
    }

    fn expect(&mut self, want: &str) {
        let got = self.next();
        assert_eq!(got, want, "engine {}", self.node);
    }

    fn send(&mut self, cmd: &str) {
        writeln!(self.control, "{cmd}").expect("command sent");
    }
}

/// A namespace of this test's own.
fn namespace() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("engtest{}x{nanos:x}", std::process::id())
}

/// Starts the engine of `node` from `plan` and waits for its `hello`; its standard output goes
/// line by line to `out` as `(pid, line)`.
fn start_engine(
    listener: &UnixListener,
    dir: &Path,
    plan: &Path,
    ns: &str,
    node: &str,
    out: &mpsc::Sender<(u32, String)>,
) -> Engine {
    let mut child = opros()
        .arg("engine")
        .arg("--plan")
        .arg(plan)
        .args(["--node", node, "--namespace", ns, "--socket"])
        .arg(dir.join("control.sock"))
        .arg("--report")
        .arg(dir.join(format!("report-{node}.json")))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("engine started");
    let stdout = child.stdout.take().expect("stdout");
    let (tx, pid) = (out.clone(), child.id());
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { return };
            if tx.send((pid, line)).is_err() {
                return;
            }
        }
    });
    let (control, _) = listener.accept().expect("the engine connects");
    control
        .set_read_timeout(Some(PATIENCE))
        .expect("read timeout");
    let mut engine = Engine {
        lines: BufReader::new(control.try_clone().expect("clone")),
        control,
        child,
        node: node.to_string(),
    };
    let hello = engine.next();
    assert!(
        hello.starts_with(&format!("hello {} ", engine.child.id())) && hello.ends_with(node),
        "{hello}"
    );
    engine
}

/// Waits until the engine `pid` has printed a line for every one of `kinds` (data, event,
/// service).
fn wait_for_messages(rx: &mpsc::Receiver<(u32, String)>, pid: u32, kinds: &[&str]) {
    let mut missing: Vec<&str> = kinds.to_vec();
    while !missing.is_empty() {
        let (from, line) = rx
            .recv_timeout(PATIENCE)
            .unwrap_or_else(|_| panic!("engine {pid} printed no {missing:?} message"));
        if from == pid {
            missing.retain(|k| !line.contains(&format!("MessagePrinter: {k}")));
        }
    }
}

fn report(dir: &Path, node: &str) -> serde_json::Value {
    let path = dir.join(format!("report-{node}.json"));
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_slice(&bytes).expect("a JSON report")
}

fn component<'a>(r: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    r["components"]
        .as_array()
        .expect("components")
        .iter()
        .find(|c| c["name"] == name)
        .expect("the component")
}

#[test]
fn an_engine_runs_from_its_plan_after_the_profiles_are_deleted() {
    let dir = tempfile::tempdir().expect("temporary directory");
    let dir = dir.path();
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/examples/hello");
    let profiles: Vec<PathBuf> = std::fs::read_dir(&examples)
        .expect("the hello example")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "xml"))
        .collect();
    assert_eq!(profiles.len(), 4);
    for p in &profiles {
        std::fs::copy(p, dir.join(p.file_name().expect("name"))).expect("copy");
    }

    // The plan, as `opros run` writes it for its engines.
    let out = opros()
        .args(["check", "--json"])
        .arg(dir.join("hello.xml"))
        .output()
        .expect("opros check");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let plan = dir.join("plan.json");
    std::fs::write(&plan, &out.stdout).expect("plan written");
    for p in &profiles {
        std::fs::remove_file(dir.join(p.file_name().expect("name"))).expect("profile deleted");
    }
    let left: Vec<_> = std::fs::read_dir(dir)
        .expect("dir")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "xml"))
        .collect();
    assert!(left.is_empty(), "{left:?}");

    let ns = namespace();
    let listener = UnixListener::bind(dir.join("control.sock")).expect("control socket");
    let (tx, rx) = mpsc::channel();
    let mut maker = start_engine(&listener, dir, &plan, &ns, "maker", &tx);
    let mut printer = start_engine(&listener, dir, &plan, &ns, "printer", &tx);
    for e in [&mut maker, &mut printer] {
        e.expect("ready");
    }
    for e in [&mut maker, &mut printer] {
        e.send("start");
        e.expect("started");
    }
    // Active: the printer receives the maker's data, events and calls.
    wait_for_messages(&rx, printer.child.id(), &["data", "event", "service"]);

    // A crash: the printer's engine dies; a fresh one from the same plan (the profiles are
    // still gone) initialises, starts and receives again.
    printer.child.kill().expect("killed");
    let status = printer.child.wait().expect("waited");
    assert!(!status.success());
    let mut printer = start_engine(&listener, dir, &plan, &ns, "printer", &tx);
    printer.expect("ready");
    printer.send("start");
    printer.expect("started");
    wait_for_messages(&rx, printer.child.id(), &["data", "event", "service"]);

    // Stop in reverse order, as the supervisor does.
    for e in [&mut printer, &mut maker] {
        e.send("stop");
        e.expect("stopped");
        let status = e.child.wait().expect("waited");
        assert!(status.success(), "engine {} ended with {status}", e.node);
    }
    let _ = shm_ports::remove_namespace(&ns);

    let maker = report(dir, "maker");
    let printer = report(dir, "printer");
    for r in [&maker, &printer] {
        let comps = r["components"].as_array().expect("components");
        assert!(comps.iter().all(|c| c["state"] == "Destroyed"), "{comps:?}");
    }
    let made = component(&maker, "HelloMaker")["counters"]["executions"]
        .as_u64()
        .expect("executions");
    assert!(made > 0);
    let mp = component(&printer, "MessagePrinter");
    for counter in ["executions", "events", "requests"] {
        assert!(
            mp["counters"][counter].as_u64().expect(counter) > 0,
            "{counter}: {mp}"
        );
    }
}
