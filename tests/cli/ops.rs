//! Operating a running application: `opros ls`, `top`, `ctl` and `logs` against the
//! helloworld started by `opros run` (its maker and printer on two nodes).

use std::process::Output;
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::run::{hello, opros, spawn_run, wait_line};

/// Runs `opros ARGS` and returns its output.
fn ops(args: &[&str]) -> Output {
    opros().args(args).output().unwrap()
}

/// `opros ARGS --json`, which must succeed, parsed.
fn ops_json(args: &[&str]) -> Value {
    let out = opros().args(args).arg("--json").output().unwrap();
    assert!(
        out.status.success(),
        "opros {args:?} --json failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "opros {args:?} --json printed no JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// Waits (up to a minute: a guard, not a timing) until `f` holds.
fn until(what: &str, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "never happened: {what}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn find<'a>(list: &'a Value, key: &str, name: &str) -> &'a Value {
    list.as_array()
        .unwrap()
        .iter()
        .find(|x| x[key] == name)
        .unwrap_or_else(|| panic!("no {key} = {name} in {list}"))
}

/// The state of `component` in `opros ls NS --json`.
fn state_of(ns: &str, component: &str) -> String {
    let ls = ops_json(&["ls", ns]);
    ls[0]["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|n| n["components"].as_array().unwrap().iter())
        .find(|c| c["name"] == component)
        .map(|c| c["state"].as_str().unwrap().to_string())
        .unwrap_or_default()
}

/// A port's counters in `opros top NS --once --json`.
fn port(ns: &str, component: &str, port: &str) -> Value {
    let top = ops_json(&["top", ns, "--once", "--window", "100ms"]);
    top["ports"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["component"] == component && p["port"] == port)
        .cloned()
        .unwrap_or_else(|| panic!("no port {component}.{port} in {top}"))
}

fn executions(ns: &str, component: &str) -> u64 {
    let top = ops_json(&["top", ns, "--once", "--window", "100ms"]);
    find(&top["components"], "name", component)["executions"]
        .as_u64()
        .unwrap()
}

#[test]
fn ls_top_ctl_and_logs_watch_and_control_the_running_helloworld() {
    let (mut child, rx) = spawn_run(&[&hello()]);
    let line = wait_line(&rx, "namespace ", Duration::from_secs(60)).expect("the run's namespace");
    let ns = line
        .rsplit("namespace ")
        .next()
        .unwrap()
        .trim_end_matches(')')
        .to_string();
    wait_line(&rx, "all 2 nodes running", Duration::from_secs(60)).expect("nodes up");

    // ls: the application, both nodes with their pids, components and executors.
    let ls = ops_json(&["ls", &ns]);
    assert_eq!(ls.as_array().unwrap().len(), 1, "{ls}");
    assert_eq!(ls[0]["status"]["application"], "hello");
    for (node, comp) in [("maker", "HelloMaker"), ("printer", "MessagePrinter")] {
        let st = find(&ls[0]["status"]["nodes"], "id", node);
        assert_eq!(st["phase"], "running", "{st}");
        assert!(st["pid"].as_u64().unwrap() > 0);
        let n = find(&ls[0]["nodes"], "node", node);
        assert_eq!(n["pid"], st["pid"]);
        assert_eq!(find(&n["components"], "name", comp)["state"], "Active");
        let execs = n["executors"].as_array().unwrap();
        assert_eq!(execs.len(), 1, "{n}");
        assert!(execs[0]["period_ms"].as_f64().unwrap() > 0.0);
    }
    // The human form names them too.
    let text = String::from_utf8(ops(&["ls", &ns]).stdout).unwrap();
    for w in [
        "node maker",
        "node printer",
        "component HelloMaker",
        "period 200 ms",
    ] {
        assert!(text.contains(w), "'{w}' not in:\n{text}");
    }

    // top --once --json: both executors with cycles.
    until("both executors have run", || {
        let top = ops_json(&["top", &ns, "--once", "--window", "100ms"]);
        let e = top["executors"].as_array().unwrap();
        e.len() == 2 && e.iter().all(|x| x["cycles"].as_u64().unwrap() > 0)
    });
    let top = ops_json(&["top", &ns, "--once", "--window", "300ms"]);
    for p in top["ports"].as_array().unwrap() {
        assert!(p["rate_hz"].is_number(), "a rate from two snapshots: {p}");
    }
    assert!(
        top["executors"]
            .as_array()
            .unwrap()
            .iter()
            .all(|e| e["cpu_percent"].is_number() && e["policy"].is_string()),
        "{top}"
    );

    // ctl stop: the maker stops (Inactive, sends nothing more); the printer keeps running.
    let out = ops(&["ctl", &ns, "HelloMaker", "stop"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(state_of(&ns, "HelloMaker"), "Inactive");
    assert_eq!(state_of(&ns, "MessagePrinter"), "Active");
    let sent = port(&ns, "HelloMaker", "DataOut")["sent"].as_u64().unwrap();
    let printer_runs = executions(&ns, "MessagePrinter");
    // 20 printer cycles (30 ms) span 3 maker periods (200 ms): a running maker would have sent.
    until("the printer ran 20 more cycles", || {
        executions(&ns, "MessagePrinter") >= printer_runs + 20
    });
    assert_eq!(
        port(&ns, "HelloMaker", "DataOut")["sent"].as_u64().unwrap(),
        sent,
        "a stopped maker sent"
    );
    // ctl start: it resumes.
    let out = ops(&["ctl", &ns, "HelloMaker", "start"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(state_of(&ns, "HelloMaker"), "Active");
    until("the maker sends again", || {
        port(&ns, "HelloMaker", "DataOut")["sent"].as_u64().unwrap() > sent
    });

    // ctl set: the maker sees the new message (the printer prints it); get reads it back.
    let set = ops_json(&["ctl", &ns, "HelloMaker", "set", "message=Bonjour le monde"]);
    assert_eq!(set["properties"][0]["value"], "Bonjour le monde", "{set}");
    let get = ops_json(&["ctl", &ns, "HelloMaker", "get", "message"]);
    assert_eq!(get["properties"][0]["value"], "Bonjour le monde", "{get}");
    until("the printer prints the new message (opros logs)", || {
        let out = ops(&["logs", &ns, "printer"]);
        String::from_utf8_lossy(&out.stdout).contains("MessagePrinter: data    Bonjour le monde")
    });
    // A value the component refuses: the error says why, the property keeps its value.
    let long = format!("message={}", "x".repeat(300));
    let out = ops(&["ctl", &ns, "HelloMaker", "set", &long]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("does not fit"), "{err}");
    let get = ops_json(&["ctl", &ns, "HelloMaker", "get", "message"]);
    assert_eq!(get["properties"][0]["value"], "Bonjour le monde");

    // ctl reset restarts a component in place.
    let reset = ops_json(&["ctl", &ns, "MessagePrinter", "reset"]);
    assert_eq!(reset["from"], "Active");
    assert_eq!(reset["state"], "Active");

    // logs: every node's output, prefixed, with the printer's lines and each engine's header.
    let out = ops(&["logs", &ns]);
    let logs = String::from_utf8_lossy(&out.stdout);
    assert!(
        logs.contains("[printer] MessagePrinter: event   Hello World"),
        "{logs}"
    );
    assert!(logs.contains("engine pid"), "{logs}");

    // Wrong names: errors that say what exists.
    let out = ops(&["ctl", &ns, "Nobody", "stop"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("HelloMaker, MessagePrinter"), "{err}");
    let out = ops(&["ls", "no-such-app-anywhere"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no running application"));

    // A crashed engine is restarted; its log keeps the output of both engines, each
    // introduced by its pid.
    let pid_of_maker = || {
        let ls = ops_json(&["ls", &ns]);
        find(&ls[0]["status"]["nodes"], "id", "maker")["pid"].as_u64()
    };
    let old = pid_of_maker().expect("the maker's pid");
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(old as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .unwrap();
    until("the maker runs again in a new engine", || {
        let ls = ops_json(&["ls", &ns]);
        let n = find(&ls[0]["status"]["nodes"], "id", "maker");
        n["phase"] == "running" && n["pid"].as_u64().is_some_and(|p| p != old)
    });
    let new = pid_of_maker().unwrap();
    let out = ops(&["logs", &ns, "maker"]);
    let logs = String::from_utf8_lossy(&out.stdout);
    for pid in [old, new] {
        assert!(
            logs.contains(&format!("engine pid {pid} of node maker")),
            "no output of engine {pid} in:\n{logs}"
        );
    }

    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .unwrap();
    assert!(child.wait().unwrap().success());
    // The run is gone: nothing lists it.
    let out = ops(&["ls", &ns]);
    assert!(!out.status.success());
}
