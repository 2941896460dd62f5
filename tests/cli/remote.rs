//! `opros run` across hosts: the helloworld with its two nodes on two "hosts" (two network
//! namespaces joined by a veth pair), one supervisor per host, talking over Zenoh.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use test_kit::netns::NetPair;

/// The two hosts of these tests: `10.77.0.1` (a) and `10.77.0.2` (b).
fn net_pair() -> Result<NetPair, String> {
    NetPair::create("opr", "10.77.0.1", "10.77.0.2")
}

/// `ip netns exec <a or b> opros run ...`, its stderr lines on a channel; without `--certs`
/// in `args`, with `--insecure` (plain TCP between the namespaces).
fn opros_run(net: &NetPair, in_a: bool, args: &[&str]) -> (Child, mpsc::Receiver<String>) {
    let insecure = (!args.contains(&"--certs")).then_some("--insecure");
    let mut child = net
        .exec(in_a)
        .arg(env!("CARGO_BIN_EXE_opros"))
        .arg("run")
        .args(args)
        .args(insecure)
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

/// Kills a child that is still running when the test ends (a failed assertion).
struct Reap(Option<Child>);

impl Drop for Reap {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0
            && let Ok(None) = c.try_wait()
        {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Waits for a line containing `pat`; every line seen is kept in `log`.
fn wait_line(
    rx: &mpsc::Receiver<String>,
    log: &mut Vec<String>,
    pat: &str,
    timeout: Duration,
) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Ok(l) = rx.recv_timeout(Duration::from_millis(100)) {
            let hit = l.contains(pat);
            log.push(l);
            if hit {
                return true;
            }
        }
    }
    false
}

/// The helloworld with `maker` on 10.77.0.1 and `printer` on 10.77.0.2.
fn two_host_hello(dir: &Path) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/examples/hello");
    for f in ["HelloMaker.xml", "MessagePrint.xml", "MessagePrinter.xml"] {
        std::fs::copy(src.join(f), dir.join(f)).unwrap();
    }
    let app = std::fs::read_to_string(src.join("hello.xml"))
        .unwrap()
        .replace(
            "<node id=\"maker\" ",
            "<node id=\"maker\" host=\"10.77.0.1\" ",
        )
        .replace(
            "<node id=\"printer\" ",
            "<node id=\"printer\" host=\"10.77.0.2\" ",
        );
    assert!(
        app.contains("host=\"10.77.0.2\""),
        "the sample's nodes changed"
    );
    let path = dir.join("hello-two-hosts.xml");
    std::fs::write(&path, app).unwrap();
    path
}

fn read_report(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn component<'a>(r: &'a serde_json::Value, node: &str, name: &str) -> &'a serde_json::Value {
    let n = r["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["node"] == node)
        .unwrap_or_else(|| panic!("no node {node} in {r}"));
    n["report"]["components"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap()
}

fn port<'a>(c: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    &c["ports"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap()["counters"]
}

#[test]
fn the_helloworld_on_two_hosts_exchanges_data_events_and_calls_over_zenoh() {
    let net = match net_pair() {
        Ok(n) => n,
        Err(e) => {
            test_kit::prerequisite_missing(
                "two-host run",
                &format!("network namespaces are not available here ({e})"),
            );
            return;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    let app = two_host_hello(dir.path());
    let app = app.to_str().unwrap();
    let (ra, rb) = (dir.path().join("a.json"), dir.path().join("b.json"));
    // Host A: finds its node by its address; runs until SIGINT.
    let (a, a_rx) = opros_run(&net, true, &[app, "--report", ra.to_str().unwrap()]);
    let mut a = Reap(Some(a));
    let mut a_log = Vec::new();
    assert!(
        wait_line(
            &a_rx,
            &mut a_log,
            "all 1 nodes running",
            Duration::from_secs(60)
        ),
        "host A did not come up:\n{}",
        a_log.join("\n")
    );
    // Host B: chooses its node by name; runs 4 s.
    let (b, b_rx) = opros_run(
        &net,
        false,
        &[
            app,
            "--host",
            "10.77.0.2",
            "--for",
            "4s",
            "--report",
            rb.to_str().unwrap(),
        ],
    );
    let mut b = Reap(Some(b));
    let b_status = b.0.as_mut().unwrap().wait().unwrap();
    let b_log: Vec<String> = b_rx.try_iter().collect();
    assert!(b_status.success(), "host B:\n{}", b_log.join("\n"));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(a.0.as_ref().unwrap().id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .unwrap();
    let a_status = a.0.as_mut().unwrap().wait().unwrap();
    a_log.extend(a_rx.try_iter());
    assert!(a_status.success(), "host A:\n{}", a_log.join("\n"));

    let ra = read_report(&ra);
    let rb = read_report(&rb);
    // Each supervisor ran its own node and names the other as remote.
    assert_eq!(ra["nodes"].as_array().unwrap().len(), 1);
    assert_eq!(ra["remote_nodes"][0]["node"], "printer");
    assert_eq!(ra["remote_nodes"][0]["host"], "10.77.0.2");
    assert_eq!(rb["host_name"], "10.77.0.2");
    assert_eq!(rb["remote_nodes"][0]["node"], "maker");
    // Their Zenoh sessions: B connected to A's endpoint, and each saw the other engine.
    let za = &ra["nodes"][0]["zenoh"];
    let zb = &rb["nodes"][0]["zenoh"];
    let a_listen = za["listen"][0].as_str().unwrap();
    assert!(a_listen.starts_with("tcp/10.77.0.1:"), "{za}");
    assert_eq!(zb["connect"][0], a_listen, "{zb}");
    assert_eq!(za["connect"].as_array().unwrap().len(), 0, "{za}");
    assert_eq!(za["peers"][0]["node"], "printer", "{za}");
    assert!(za["peers"][0]["joined"].as_u64().unwrap() >= 1);
    assert_eq!(zb["peers"][0]["node"], "maker", "{zb}");
    assert_eq!(zb["peers"][0]["alive"], true, "A outlived B: {zb}");
    assert_eq!(za["incompatible_peers"], 0);

    // Data, events and service calls crossed: every message the printer took was whole, none
    // was lost, and the maker got answers.
    let mp = component(&rb, "printer", "MessagePrinter");
    let hm = component(&ra, "maker", "HelloMaker");
    for p in ["DataIn", "EventIn", "MessagePrint"] {
        let c = port(mp, p);
        assert!(c["received"].as_u64().unwrap() > 0, "{p}: {c}");
        assert_eq!(c["dropped"], 0, "{p}: {c}");
        assert_eq!(c["malformed"], 0, "{p}: {c}");
    }
    // What arrived was handed to on_event / on_request, except what came in while the
    // component was stopping (counted as dropped events and rejected requests).
    let counters = &mp["counters"];
    let events = counters["events"].as_u64().unwrap();
    let calls = counters["requests"].as_u64().unwrap();
    assert_eq!(
        events + counters["events_dropped"].as_u64().unwrap(),
        port(mp, "EventIn")["received"].as_u64().unwrap(),
        "{mp}"
    );
    assert_eq!(mp["metrics"]["events"].as_u64().unwrap(), events, "{mp}");
    assert_eq!(mp["metrics"]["calls"].as_u64().unwrap(), calls, "{mp}");
    assert!(calls > 0, "{mp}");
    let answered = hm["metrics"]["answered"].as_u64().unwrap();
    assert!(answered > 0, "{hm}");
    assert!(answered <= calls, "{answered} answers to {calls} calls");
    assert!(port(hm, "EventOut")["sent"].as_u64().unwrap() >= events);
}

#[test]
fn a_profile_whose_nodes_are_all_elsewhere_says_where_they_run() {
    let dir = tempfile::tempdir().unwrap();
    let app = two_host_hello(dir.path());
    let out = Command::new(env!("CARGO_BIN_EXE_opros"))
        .arg("run")
        .arg(&app)
        .args(["--host", "nowhere", "--for", "1s"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    for part in [
        "no node of 'hello' runs on host nowhere",
        "maker on 10.77.0.1",
        "printer on 10.77.0.2",
    ] {
        assert!(err.contains(part), "'{err}' lacks '{part}'");
    }
}

#[test]
fn a_crashed_engine_on_one_host_is_restarted_and_the_other_host_sees_it_come_back() {
    let net = match net_pair() {
        Ok(n) => n,
        Err(e) => {
            test_kit::prerequisite_missing(
                "two-host restart",
                &format!("network namespaces are not available here ({e})"),
            );
            return;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    let app = two_host_hello(dir.path());
    let app = app.to_str().unwrap();
    let (ra, rb) = (dir.path().join("a.json"), dir.path().join("b.json"));
    let (a, a_rx) = opros_run(&net, true, &[app, "--report", ra.to_str().unwrap()]);
    let mut a = Reap(Some(a));
    let mut a_log = Vec::new();
    assert!(
        wait_line(
            &a_rx,
            &mut a_log,
            "all 1 nodes running",
            Duration::from_secs(60)
        ),
        "host A did not come up:\n{}",
        a_log.join("\n")
    );
    let pid: i32 = a_log
        .iter()
        .find(|l| l.contains("node maker: spawned pid"))
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|p| p.parse().ok())
        .expect("the maker's pid");
    let (b, b_rx) = opros_run(
        &net,
        false,
        &[
            app,
            "--host",
            "10.77.0.2",
            "--for",
            "8s",
            "--report",
            rb.to_str().unwrap(),
        ],
    );
    let mut b = Reap(Some(b));
    let mut b_log = Vec::new();
    assert!(
        wait_line(
            &b_rx,
            &mut b_log,
            "all 1 nodes running",
            Duration::from_secs(60)
        ),
        "host B did not come up:\n{}",
        b_log.join("\n")
    );
    std::thread::sleep(Duration::from_millis(1500));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(pid),
        nix::sys::signal::Signal::SIGKILL,
    )
    .unwrap();
    assert!(
        wait_line(
            &a_rx,
            &mut a_log,
            "node maker: crashed",
            Duration::from_secs(10)
        ),
        "the crash was not detected:\n{}",
        a_log.join("\n")
    );
    assert!(
        wait_line(
            &a_rx,
            &mut a_log,
            "node maker: started",
            Duration::from_secs(30)
        ),
        "the maker was not restarted:\n{}",
        a_log.join("\n")
    );
    let b_status = b.0.as_mut().unwrap().wait().unwrap();
    b_log.extend(b_rx.try_iter());
    assert!(b_status.success(), "host B:\n{}", b_log.join("\n"));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(a.0.as_ref().unwrap().id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .unwrap();
    let a_status = a.0.as_mut().unwrap().wait().unwrap();
    a_log.extend(a_rx.try_iter());
    assert!(a_status.success(), "host A:\n{}", a_log.join("\n"));

    let ra = read_report(&ra);
    let rb = read_report(&rb);
    let maker = &ra["nodes"][0];
    assert_eq!(
        (maker["starts"].as_u64(), maker["restarts"].as_u64()),
        (Some(2), Some(1))
    );
    // The printer's session saw the maker go away and come back, and ran untouched.
    let printer = &rb["nodes"][0];
    assert_eq!(printer["starts"], 1);
    let peer = &printer["zenoh"]["peers"][0];
    assert_eq!(peer["node"], "maker", "{peer}");
    assert_eq!(
        (
            peer["joined"].as_u64(),
            peer["left"].as_u64(),
            peer["alive"].as_bool()
        ),
        (Some(2), Some(1), Some(true)),
        "{peer}"
    );
    // It received from both incarnations: more events than the restarted maker sent, none
    // lost or malformed (the new incarnation starts a new sequence).
    let mp = component(&rb, "printer", "MessagePrinter");
    let hm = component(&ra, "maker", "HelloMaker");
    let events = port(mp, "EventIn")["received"].as_u64().unwrap();
    assert!(
        events > port(hm, "EventOut")["sent"].as_u64().unwrap(),
        "{mp}\n{hm}"
    );
    for p in ["DataIn", "EventIn"] {
        assert_eq!(port(mp, p)["dropped"], 0, "{p}: {mp}");
        assert_eq!(port(mp, p)["malformed"], 0, "{p}: {mp}");
    }
    assert!(hm["metrics"]["answered"].as_u64().unwrap() > 0, "{hm}");
}

/// Makes the CA and the two hosts' certificates with `opros certs`.
fn certs(dir: &Path) -> PathBuf {
    let out = dir.join("certs");
    let o = Command::new(env!("CARGO_BIN_EXE_opros"))
        .arg("certs")
        .arg("--out")
        .arg(&out)
        .args(["10.77.0.1", "10.77.0.2"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "ca.pem",
        "ca.key",
        "10.77.0.1.pem",
        "10.77.0.1.key",
        "10.77.0.2.pem",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    out
}

#[test]
fn hosts_off_loopback_need_tls_or_an_explicit_insecure() {
    let dir = tempfile::tempdir().unwrap();
    let app = two_host_hello(dir.path());
    let out = Command::new(env!("CARGO_BIN_EXE_opros"))
        .arg("run")
        .arg(&app)
        .args(["--host", "10.77.0.2", "--for", "1s"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("hosts 10.77.0.1, 10.77.0.2 are not on loopback and no TLS is configured")
            && err.contains("--insecure"),
        "{err}"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_opros"))
        .arg("run")
        .arg(&app)
        .args(["--host", "10.77.0.2", "--for", "1s", "--certs"])
        .arg(dir.path().join("nothing"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("--certs:") && err.contains("ca.pem is missing"),
        "{err}"
    );
}

#[test]
fn the_helloworld_on_two_hosts_over_tls_and_a_host_without_a_certificate_gets_nothing() {
    let net = match net_pair() {
        Ok(n) => n,
        Err(e) => {
            test_kit::prerequisite_missing(
                "two-host run over TLS",
                &format!("network namespaces are not available here ({e})"),
            );
            return;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    let app = two_host_hello(dir.path());
    let app = app.to_str().unwrap();
    let certs = certs(dir.path());
    let certs = certs.to_str().unwrap();
    let (ra, rb, rx) = (
        dir.path().join("a.json"),
        dir.path().join("b.json"),
        dir.path().join("x.json"),
    );
    let (a, a_rx) = opros_run(
        &net,
        true,
        &[app, "--certs", certs, "--report", ra.to_str().unwrap()],
    );
    let mut a = Reap(Some(a));
    let mut a_log = Vec::new();
    assert!(
        wait_line(
            &a_rx,
            &mut a_log,
            "all 1 nodes running",
            Duration::from_secs(60)
        ),
        "host A did not come up:\n{}",
        a_log.join("\n")
    );
    // An intruder on B's address without a certificate (plain TCP): its printer gets nothing.
    let (x, x_rx) = opros_run(
        &net,
        false,
        &[
            app,
            "--host",
            "10.77.0.2",
            "--for",
            "3s",
            "--report",
            rx.to_str().unwrap(),
        ],
    );
    let mut x = Reap(Some(x));
    let x_status = x.0.as_mut().unwrap().wait().unwrap();
    let x_log: Vec<String> = x_rx.try_iter().collect();
    assert!(x_status.success(), "intruder:\n{}", x_log.join("\n"));
    let rx = read_report(&rx);
    assert_eq!(rx["security"]["insecure"], true, "{}", rx["security"]);
    let mp = component(&rx, "printer", "MessagePrinter");
    for p in ["DataIn", "EventIn", "MessagePrint"] {
        assert_eq!(port(mp, p)["received"], 0, "{p}: {mp}");
    }
    // Host B with its certificate: everything flows.
    let (b, b_rx) = opros_run(
        &net,
        false,
        &[
            app,
            "--host",
            "10.77.0.2",
            "--certs",
            certs,
            "--for",
            "4s",
            "--report",
            rb.to_str().unwrap(),
        ],
    );
    let mut b = Reap(Some(b));
    let b_status = b.0.as_mut().unwrap().wait().unwrap();
    let b_log: Vec<String> = b_rx.try_iter().collect();
    assert!(b_status.success(), "host B:\n{}", b_log.join("\n"));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(a.0.as_ref().unwrap().id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .unwrap();
    let a_status = a.0.as_mut().unwrap().wait().unwrap();
    a_log.extend(a_rx.try_iter());
    assert!(a_status.success(), "host A:\n{}", a_log.join("\n"));
    let ra = read_report(&ra);
    let rb = read_report(&rb);
    for r in [&ra, &rb] {
        assert_eq!(r["security"]["tls"], true, "{}", r["security"]);
        assert_eq!(r["security"]["insecure"], false);
    }
    let za = &ra["nodes"][0]["zenoh"];
    let zb = &rb["nodes"][0]["zenoh"];
    assert!(
        za["listen"][0]
            .as_str()
            .unwrap()
            .starts_with("tls/10.77.0.1:"),
        "{za}"
    );
    assert_eq!(zb["peers"][0]["node"], "maker", "{zb}");
    // The legitimate host did nothing its grants do not allow.
    assert_eq!(za["acl_denied"], 0, "{za}");
    assert_eq!(zb["acl_denied"], 0, "{zb}");
    let mp = component(&rb, "printer", "MessagePrinter");
    let hm = component(&ra, "maker", "HelloMaker");
    for p in ["DataIn", "EventIn", "MessagePrint"] {
        let c = port(mp, p);
        assert!(c["received"].as_u64().unwrap() > 0, "{p}: {c}");
        assert_eq!(c["malformed"], 0, "{p}: {c}");
    }
    assert!(hm["metrics"]["answered"].as_u64().unwrap() > 0, "{hm}");
}

/// What an attacker on the robot's network presents as its certificate.
#[derive(Clone, Copy, PartialEq)]
enum Credential {
    /// One the application's CA signed for a host that is not in the application
    /// (`10.77.0.9`, a retired robot's, say).
    OtherHost,
    /// The maker host's own certificate with one byte of its signature changed.
    Tampered,
}

/// The attack of the two tests below: the target runs the printer (host B, TLS); the
/// attacker, on the maker's address with `credential`, runs its own copy of the application
/// whose maker connects to the printer's endpoint and publishes into its data and event
/// inputs and calls its service. Returns the target's report, the attacker's and the
/// attacker's log (`None`: no network namespaces here, said as a missing prerequisite).
fn attack(credential: Credential) -> Option<(serde_json::Value, serde_json::Value, Vec<String>)> {
    let net = match net_pair() {
        Ok(n) => n,
        Err(e) => {
            test_kit::prerequisite_missing(
                "an attacker on the robot's network",
                &format!("network namespaces are not available here ({e})"),
            );
            return None;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    let app = two_host_hello(dir.path());
    // The attacker's copy of the application: the same name, components and connections, its
    // engines in another order (the mesh numbers them by first use): a node of no consequence
    // first, so that the printer keeps its index (and so its port), then the printer, then the
    // maker, which as the later node of the pair connects to the printer.
    let sub = |node: &str, name: &str, reference: &str| {
        format!(
            "<subcomponent><node_id>{node}</node_id><name>{name}</name>\
             <reference>{reference}</reference></subcomponent>"
        )
    };
    let original = std::fs::read_to_string(&app).unwrap();
    let connections = &original[original.find("<port_connections>").unwrap()
        ..original.find("</port_connections>").unwrap() + "</port_connections>".len()];
    let attack = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<application_profile><name>hello</name>\
         <nodes><node id=\"spare\" host=\"10.77.0.8\"/><node id=\"printer\" \
         host=\"10.77.0.2\"/><node id=\"maker\" host=\"10.77.0.1\"/></nodes>\
         <subcomponents>{}{}{}</subcomponents>{connections}</application_profile>\n",
        sub("spare", "Idle", "MessagePrinter.xml"),
        sub("printer", "MessagePrinter", "MessagePrinter.xml"),
        sub("maker", "HelloMaker", "HelloMaker.xml"),
    );
    let attack_app = dir.path().join("attack.xml");
    std::fs::write(&attack_app, attack).unwrap();
    // The CA signs the two hosts and 10.77.0.9; the attacker presents 10.77.0.9's certificate
    // from the maker's address.
    let certs = dir.path().join("certs");
    let o = Command::new(env!("CARGO_BIN_EXE_opros"))
        .args(["certs", "--out"])
        .arg(&certs)
        .args(["10.77.0.1", "10.77.0.2", "10.77.0.9"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stolen = dir.path().join("attacker-certs");
    std::fs::create_dir(&stolen).unwrap();
    std::fs::copy(certs.join("ca.pem"), stolen.join("ca.pem")).unwrap();
    match credential {
        Credential::OtherHost => {
            std::fs::copy(certs.join("10.77.0.9.pem"), stolen.join("10.77.0.1.pem")).unwrap();
            std::fs::copy(certs.join("10.77.0.9.key"), stolen.join("10.77.0.1.key")).unwrap();
        }
        Credential::Tampered => {
            // One base64 character of the last line before the end: inside the signature.
            let pem = std::fs::read_to_string(certs.join("10.77.0.1.pem")).unwrap();
            let mut lines: Vec<String> = pem.lines().map(str::to_string).collect();
            let end = lines
                .iter()
                .position(|l| l.starts_with("-----END"))
                .unwrap();
            let last = &mut lines[end - 1];
            let at = last.trim_end_matches('=').len() - 4;
            let c = if last.as_bytes()[at] == b'A' {
                "B"
            } else {
                "A"
            };
            last.replace_range(at..at + 1, c);
            std::fs::write(stolen.join("10.77.0.1.pem"), lines.join("\n") + "\n").unwrap();
            std::fs::copy(certs.join("10.77.0.1.key"), stolen.join("10.77.0.1.key")).unwrap();
        }
    }
    let (rb, rx) = (dir.path().join("b.json"), dir.path().join("x.json"));
    let (app, attack_app) = (app.to_str().unwrap(), attack_app.to_str().unwrap());
    let (b, b_rx) = opros_run(
        &net,
        false,
        &[
            app,
            "--host",
            "10.77.0.2",
            "--certs",
            certs.to_str().unwrap(),
            "--report",
            rb.to_str().unwrap(),
        ],
    );
    let mut b = Reap(Some(b));
    let mut b_log = Vec::new();
    assert!(
        wait_line(
            &b_rx,
            &mut b_log,
            "all 1 nodes running",
            Duration::from_secs(60)
        ),
        "the target did not come up:\n{}",
        b_log.join("\n")
    );
    let (x, x_rx) = opros_run(
        &net,
        true,
        &[
            attack_app,
            "--host",
            "10.77.0.1",
            "--certs",
            stolen.to_str().unwrap(),
            "--for",
            "4s",
            "--report",
            rx.to_str().unwrap(),
        ],
    );
    let mut x = Reap(Some(x));
    let x_status = x.0.as_mut().unwrap().wait().unwrap();
    let x_log: Vec<String> = x_rx.try_iter().collect();
    assert!(x_status.success(), "attacker:\n{}", x_log.join("\n"));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(b.0.as_ref().unwrap().id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .unwrap();
    let b_status = b.0.as_mut().unwrap().wait().unwrap();
    b_log.extend(b_rx.try_iter());
    assert!(b_status.success(), "target:\n{}", b_log.join("\n"));

    Some((read_report(&rb), read_report(&rx), x_log))
}

/// With a certificate the CA signed for no host of the application, the link comes up but
/// the target grants that identity nothing: no sample, event or call gets in, and the target's
/// report counts the peer.
#[test]
fn a_host_with_a_valid_certificate_but_no_grant_gets_nothing_in() {
    let Some((rb, rx, x_log)) = attack(Credential::OtherHost) else {
        return;
    };
    // The attacker tried: over TLS, it sent samples and events and made calls.
    assert_eq!(rx["security"]["tls"], true, "{}", rx["security"]);
    let hm = component(&rx, "maker", "HelloMaker");
    assert!(port(hm, "DataOut")["sent"].as_u64().unwrap() > 0, "{hm}");
    assert!(port(hm, "EventOut")["sent"].as_u64().unwrap() > 0, "{hm}");
    assert_eq!(hm["metrics"]["answered"], 0, "a call was answered: {hm}");
    // Its link reached the target's access control, which matched it to no host...
    let zb = &rb["nodes"][0]["zenoh"];
    assert!(
        zb["acl_unmatched_peers"].as_u64().unwrap() >= 1,
        "the target never saw the attacker's link: {zb}\nattacker: {}\n{}",
        rx["nodes"][0]["zenoh"],
        x_log.join("\n")
    );
    // ... and let nothing in.
    let mp = component(&rb, "printer", "MessagePrinter");
    for p in ["DataIn", "EventIn", "MessagePrint"] {
        assert_eq!(port(mp, p)["received"], 0, "{p}: {mp}");
    }
    assert_eq!(mp["counters"]["requests"], 0, "{mp}");
}

/// With the maker host's certificate tampered with (one byte of its signature changed), the
/// TLS handshake fails: the attacker tries to connect to the printer's endpoint the whole
/// time, no link comes up (the target sees no peer at all, not even one to refuse by its
/// access control, where the valid certificate of another host got that far), and nothing
/// gets in.
#[test]
fn a_tampered_certificate_gets_no_link() {
    let Some((rb, rx, x_log)) = attack(Credential::Tampered) else {
        return;
    };
    let zx = &rx["nodes"][0]["zenoh"];
    assert!(
        zx["connect"][0]
            .as_str()
            .is_some_and(|e| e.starts_with("tls/10.77.0.2:")),
        "the attacker did not try the printer's endpoint: {zx}\n{}",
        x_log.join("\n")
    );
    assert_eq!(zx["peers"].as_array().map(Vec::len), Some(0), "{zx}");
    let zb = &rb["nodes"][0]["zenoh"];
    assert_eq!(zb["acl_unmatched_peers"], 0, "a link came up: {zb}");
    assert_eq!(zb["peers"].as_array().map(Vec::len), Some(0), "{zb}");
    let hm = component(&rx, "maker", "HelloMaker");
    assert_eq!(hm["metrics"]["answered"], 0, "a call was answered: {hm}");
    let mp = component(&rb, "printer", "MessagePrinter");
    for p in ["DataIn", "EventIn", "MessagePrint"] {
        assert_eq!(port(mp, p)["received"], 0, "{p}: {mp}");
    }
}
