//! `opros run`: the helloworld on two nodes, stop on SIGINT, and supervision of a crashed node.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

pub(crate) fn opros() -> Command {
    Command::new(env!("CARGO_BIN_EXE_opros"))
}

pub(crate) fn hello() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("profiles/examples/hello/hello.xml")
        .to_string_lossy()
        .into_owned()
}

/// Spawns `opros run` and returns it with a channel of its stderr lines.
pub(crate) fn spawn_run(args: &[&str]) -> (Child, mpsc::Receiver<String>) {
    let mut child = opros()
        .arg("run")
        .args(args)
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
    (child, rx)
}

pub(crate) fn wait_line(
    rx: &mpsc::Receiver<String>,
    pat: &str,
    timeout: Duration,
) -> Option<String> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Ok(l) = rx.recv_timeout(Duration::from_millis(100))
            && l.contains(pat)
        {
            return Some(l);
        }
    }
    None
}

fn read_report(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn node<'a>(r: &'a serde_json::Value, id: &str) -> &'a serde_json::Value {
    r["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["node"] == id)
        .unwrap()
}

fn component<'a>(n: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    n["report"]["components"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap()
}

#[test]
fn hello_runs_on_two_nodes_and_every_port_kind_delivers() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let out = opros()
        .args(["run", &hello(), "--for", "3s", "--report"])
        .arg(&report)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    for kind in ["data   ", "event  ", "service"] {
        assert!(
            stdout.contains(&format!("[printer] MessagePrinter: {kind} Hello World")),
            "no {kind} message in\n{stdout}"
        );
    }
    let r = read_report(&report);
    assert_eq!(r["application"], "hello");
    let maker = node(&r, "maker");
    let printer = node(&r, "printer");
    for n in [maker, printer] {
        assert_eq!(n["starts"], 1);
        assert_eq!(n["restarts"], 0);
        assert_eq!(n["exit"], "exited with status 0");
        let comps = n["report"]["components"].as_array().unwrap();
        assert!(comps.iter().all(|c| c["state"] == "Destroyed"), "{comps:?}");
        let ex = &n["report"]["executors"][0];
        assert!(ex["cycles"].as_u64().unwrap() > 0);
        assert!(ex["obtained"]["policy"].is_string());
    }
    let hm = component(maker, "HelloMaker");
    let mp = component(printer, "MessagePrinter");
    let made = hm["counters"]["executions"].as_u64().unwrap();
    assert!(made >= 10, "HelloMaker ran {made} times in 3 s at 200 ms");
    // Events and service calls: every message made reached the printer (the last one may be in
    // flight at the stop).
    let events = mp["counters"]["events"].as_u64().unwrap();
    let requests = mp["counters"]["requests"].as_u64().unwrap();
    assert!(
        events + 1 >= made && events <= made,
        "{events} events of {made}"
    );
    assert!(
        requests + 1 >= made && requests <= made,
        "{requests} requests of {made}"
    );
    let data_in = mp["ports"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "DataIn")
        .unwrap();
    assert!(data_in["counters"]["received"].as_u64().unwrap() + 1 >= made);
    assert_eq!(data_in["counters"]["dropped"], 0);
}

#[test]
fn sigint_stops_every_node_in_order_and_exits_0() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let (mut child, rx) = spawn_run(&[&hello(), "--report", report.to_str().unwrap()]);
    assert!(wait_line(&rx, "all 2 nodes running", Duration::from_secs(30)).is_some());
    std::thread::sleep(Duration::from_millis(500));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .unwrap();
    let status = child.wait().unwrap();
    assert!(status.success());
    let r = read_report(&report);
    let events: Vec<(String, String)> = r["supervision"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["event"] == "stopped")
        .map(|e| {
            (
                e["node"].as_str().unwrap().to_string(),
                e["event"].to_string(),
            )
        })
        .collect();
    // Reverse order of the nodes in the profile.
    assert_eq!(
        events.iter().map(|e| e.0.as_str()).collect::<Vec<_>>(),
        vec!["printer", "maker"]
    );
}

#[test]
fn a_crashed_engine_is_restarted_and_the_other_node_keeps_its_period() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let (mut child, rx) = spawn_run(&[
        &hello(),
        "--for",
        "6s",
        "--report",
        report.to_str().unwrap(),
    ]);
    let spawned = wait_line(&rx, "node maker: spawned pid", Duration::from_secs(30)).unwrap();
    let pid: i32 = spawned.rsplit(' ').next().unwrap().parse().unwrap();
    assert!(wait_line(&rx, "all 2 nodes running", Duration::from_secs(30)).is_some());
    std::thread::sleep(Duration::from_millis(1500));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(pid),
        nix::sys::signal::Signal::SIGKILL,
    )
    .unwrap();
    assert!(
        wait_line(&rx, "node maker: crashed", Duration::from_secs(5)).is_some(),
        "the crash was not detected"
    );
    assert!(wait_line(&rx, "node maker: started", Duration::from_secs(10)).is_some());
    let status = child.wait().unwrap();
    assert!(status.success());
    let r = read_report(&report);
    let maker = node(&r, "maker");
    assert_eq!(maker["starts"], 2);
    assert_eq!(maker["restarts"], 1);
    // The restarted engine initialised and started its component again, and it ran.
    let hm = component(maker, "HelloMaker");
    assert_eq!(hm["state"], "Destroyed");
    assert!(hm["counters"]["executions"].as_u64().unwrap() > 3);
    // The printer was never restarted and kept its 30 ms period through the crash.
    let printer = node(&r, "printer");
    assert_eq!(printer["starts"], 1);
    let ex = &printer["report"]["executors"][0];
    let cycles = ex["cycles"].as_u64().unwrap();
    let expected = (r["duration_s"].as_f64().unwrap() / 0.030) as u64;
    assert!(
        cycles + ex["skipped_releases"].as_u64().unwrap() + 2 >= expected,
        "printer ran {cycles} cycles of {expected}"
    );
    // And it went on receiving from the restarted maker.
    let mp = component(printer, "MessagePrinter");
    assert!(
        mp["counters"]["events"].as_u64().unwrap() > hm["counters"]["executions"].as_u64().unwrap()
    );
    let kinds: Vec<&str> = r["supervision"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["node"] == "maker")
        .map(|e| e["event"].as_str().unwrap())
        .collect();
    assert_eq!(
        kinds,
        vec![
            "spawned",
            "started",
            "crashed",
            "restarting",
            "spawned",
            "started",
            "stopped"
        ]
    );
}

#[test]
fn the_robot_demo_stops_at_the_wall_through_the_bumper_safety() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let app = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/examples/robot/robot.xml");
    let out = opros()
        .arg("run")
        .arg(&app)
        .args(["--for", "4s", "--report"])
        .arg(&report)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = read_report(&report);
    let base = node(&r, "base");
    let control = node(&r, "control");
    let rp = component(base, "RobotProcessor");
    let bs = component(base, "BumperSensor");
    let cruise = component(control, "Cruise");
    assert_eq!(rp["metrics"]["emergency_stops"], 1, "{rp}");
    assert_eq!(bs["metrics"]["stops"], 1);
    assert!(cruise["metrics"]["accepted"].as_u64().unwrap() > 0);
    assert!(
        cruise["metrics"]["refused"].as_u64().unwrap() > 0,
        "commands after the stop are refused"
    );
}

/// The helloworld with both components on node `maker` (one engine), in `dir`.
fn hello_on_one_node(dir: &Path) -> std::path::PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/examples/hello");
    for f in ["HelloMaker.xml", "MessagePrint.xml", "MessagePrinter.xml"] {
        std::fs::copy(src.join(f), dir.join(f)).unwrap();
    }
    let app = std::fs::read_to_string(src.join("hello.xml")).unwrap();
    let printer_node =
        "<node id=\"printer\" restart=\"on-failure\" max_restarts=\"3\" backoff_ms=\"200\"/>";
    assert!(
        app.contains(printer_node) && app.contains("<node_id>printer</node_id>"),
        "the sample's nodes changed"
    );
    let app = app
        .replacen(printer_node, "", 1)
        .replace("<node_id>printer</node_id>", "<node_id>maker</node_id>");
    let path = dir.join("hello-one-node.xml");
    std::fs::write(&path, app).unwrap();
    path
}

#[test]
fn two_components_of_one_node_connect_in_process_and_every_port_kind_delivers() {
    let dir = tempfile::tempdir().unwrap();
    let app = hello_on_one_node(dir.path());
    let report = dir.path().join("r.json");
    let out = opros()
        .arg("run")
        .arg(&app)
        .args(["--for", "3s", "--report"])
        .arg(&report)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    for (a, b) in [
        ("HelloMaker.DataOut", "MessagePrinter.DataIn"),
        ("HelloMaker.EventOut", "MessagePrinter.EventIn"),
        ("HelloMaker.MessagePrint", "MessagePrinter.MessagePrint"),
    ] {
        let line = format!("opros: route local: {a} -> {b}");
        assert!(stderr.contains(&line), "no '{line}' in\n{stderr}");
    }
    for kind in ["data   ", "event  ", "service"] {
        assert!(
            stdout.contains(&format!("[maker] MessagePrinter: {kind} Hello World")),
            "no {kind} message in\n{stdout}"
        );
    }
    let r = read_report(&report);
    let maker = node(&r, "maker");
    let hm = component(maker, "HelloMaker");
    let mp = component(maker, "MessagePrinter");
    let made = hm["counters"]["executions"].as_u64().unwrap();
    assert!(made >= 10, "HelloMaker ran {made} times in 3 s at 200 ms");
    let port = |c: &serde_json::Value, name: &str| {
        c["ports"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == name)
            .unwrap_or_else(|| panic!("no port {name} in {c}"))["counters"]
            .clone()
    };
    // The same counters as over iceoryx2: every message made was sent and received (the last
    // one may meet a receiver that is stopping).
    let within = |n: Option<u64>| n.is_some_and(|n| n <= made && n + 1 >= made);
    for (out_port, in_port) in [("DataOut", "DataIn"), ("EventOut", "EventIn")] {
        let (o, i) = (port(hm, out_port), port(mp, in_port));
        assert!(within(o["sent"].as_u64()), "{out_port} of {made}: {o}");
        assert!(within(i["received"].as_u64()), "{in_port} of {made}: {i}");
        assert_eq!(i["dropped"], 0, "{i}");
        assert_eq!(o["send_failures"], 0, "{o}");
    }
    assert!(within(mp["counters"]["events"].as_u64()), "{mp}");
    assert!(within(mp["counters"]["requests"].as_u64()), "{mp}");
    assert!(within(port(mp, "MessagePrint")["sent"].as_u64()), "{mp}");
}
