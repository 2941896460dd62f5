//! `port-peer`: a process that hosts ports of `ShmPorts` (or `ZenohPorts`), driven line by line
//! on stdin (one answer line per command on stdout). The integration tests spawn it as the other
//! process of every connection (`test_kit::port_peer` says why it is an example and how the
//! tests find it); it is also handy by hand ("terminal 1 / terminal 2"):
//!
//! ```text
//! terminal 1: cargo run -p opros-shm-ports --example port-peer -- \
//!               --ns demo --conn d:cam.img=view.img --out cam.img:u64
//!             send cam.img 5
//! terminal 2: cargo run -p opros-shm-ports --example port-peer -- \
//!               --ns demo --conn d:cam.img=view.img --in view.img:u64:fifo16
//!             recv view.img 5 2000
//! ```
//!
//! Over Zenoh instead of iceoryx2 (between hosts, or network namespaces; the `remote` feature):
//!
//! ```text
//! host A: port-peer --ns demo --zenoh demo --listen tcp/10.77.0.1:7447 \
//!           --conn d:cam.img=view.img --out cam.img:u64
//! host B: port-peer --ns demo --zenoh demo --connect tcp/10.77.0.1:7447 --wait-peers 1 \
//!           --conn d:cam.img=view.img --in view.img:u64:fifo16
//! ```
//!
//! (`--zenoh APP` names the application that scopes the keys; `--wait-peers N` waits until N
//! Zenoh sessions are connected, and `--wait-port C.P` until that port of another process is
//! visible, before opening the ports; the command `peers PORT N TIMEOUT_MS` waits until PORT
//! sees N connected ports.)
//!
//! Options: `--ns NS`, `--conn KIND:FROM=TO[@POLICY]` (KIND `d`, `e`, `s`; POLICY `fifoN`,
//! `lifoN`, `last`), ports `--out|--eout C.P:TYPE[:MAXLEN]`, `--in|--ein|--win C.P:TYPE:POLICY`
//! (`--ein`: event input, `--win`: data input that is woken), `--provide C.P[:SERVICE_TYPE]`,
//! `--require C.P[:SERVICE_TYPE]`, `--mode component-server` (a container with one passive
//! component, see below). TYPE is `u64`, `u32`, `f64`, `[u8]`, `[u64]` or `[i32]`.
//!
//! Commands: `send PORT N [LEN] [BASE]` (values BASE+0, BASE+1, ...), `recv PORT N TIMEOUT_MS`,
//! `drain PORT`, `counters PORT`, `until PORT VALUE TIMEOUT_MS`, `call PORT METHOD A B
//! TIMEOUT_MS`, `peers PORT N TIMEOUT_MS`, `stop-thread`, `quit`. `port-peer --built-with`
//! prints the features it was built with (`features=remote`) and exits. A command that fails answers
//! `error ...`; an option that cannot be honoured prints `error ...` instead of `ready` and
//! exits with status 2.

mod commands;
mod component;
mod values;

use std::collections::HashMap;
use std::io::{BufRead, Write};
use std::sync::Arc;
#[cfg(feature = "remote")]
use std::time::Duration;

use rt_executor::port::{
    InputPolicy, PortDecl, PortDirection, PortKind, PortProvider, Wake, WakeTarget,
};
use shm_ports::{Connection, ShmPorts};
use test_kit::port_peer::{WakeCounter, calc};

use commands::{Input, Output, Peer};
use values::{payload, policy};

/// Prints `error MSG` and exits with status 2.
fn fail(msg: &str) -> ! {
    println!("error {msg}");
    std::process::exit(2)
}

/// The ports this process uses.
pub enum Backend {
    /// iceoryx2 shared memory (the default).
    Shm(Arc<ShmPorts>),
    /// Zenoh (`--zenoh APP`).
    #[cfg(feature = "remote")]
    Zenoh(Arc<shm_ports::ZenohPorts>),
}

impl Backend {
    fn provider(&self) -> Arc<dyn PortProvider> {
        match self {
            Backend::Shm(t) => t.clone(),
            #[cfg(feature = "remote")]
            Backend::Zenoh(t) => t.clone(),
        }
    }

    fn stop(&self) {
        match self {
            Backend::Shm(t) => t.stop(),
            #[cfg(feature = "remote")]
            Backend::Zenoh(t) => t.stop(),
        }
    }

    /// `peers PORT N TIMEOUT_MS`: waits until PORT sees N connected ports (Zenoh only; iceoryx2
    /// ports are connected once they are open).
    fn peers(&self, port: &str, n: usize, timeout_ms: u64) -> String {
        match self {
            Backend::Shm(_) => {
                let _ = (port, n, timeout_ms);
                "ok seen=0 reached=true".into()
            }
            #[cfg(feature = "remote")]
            Backend::Zenoh(t) => {
                let (c, p) = split_port(port);
                let ok = t.wait_for_ports(&c, &p, n, Duration::from_millis(timeout_ms));
                format!("ok seen={} reached={ok}", t.peers_of(&c, &p))
            }
        }
    }
}

fn split_port(s: &str) -> (String, String) {
    match s.split_once('.') {
        Some((c, p)) => (c.to_string(), p.to_string()),
        None => fail(&format!("expected COMPONENT.PORT, got {s}")),
    }
}

/// `KIND:FROM=TO[@POLICY]`.
fn conn(spec: &str) -> Connection {
    let (kind, rest) = spec.split_once(':').unwrap_or_else(|| fail("bad --conn"));
    let (ends, pol) = match rest.split_once('@') {
        Some((e, p)) => (e, Some(policy(p))),
        None => (rest, None),
    };
    let (from, to) = ends
        .split_once('=')
        .unwrap_or_else(|| fail("bad --conn ends"));
    let (fc, fp) = split_port(from);
    let (tc, tp) = split_port(to);
    let mut c = match kind {
        "d" => Connection::data((&fc, &fp), (&tc, &tp)),
        "e" => Connection::event((&fc, &fp), (&tc, &tp)),
        "s" => Connection::service((&fc, &fp), (&tc, &tp)),
        k => fail(&format!("unknown connection kind {k}")),
    };
    c.queue = pol;
    c
}

/// The command line.
#[derive(Default)]
struct Options {
    ns: Option<String>,
    conns: Vec<Connection>,
    /// (option, spec) of every port, in order.
    ports: Vec<(String, String)>,
    mode: Option<String>,
    zenoh: Option<String>,
    listen: Vec<String>,
    connect: Vec<String>,
    wait_peers: usize,
    wait_ports: Vec<String>,
}

fn options(args: &[String]) -> Options {
    let mut o = Options::default();
    let mut i = 0;
    while i < args.len() {
        let v = args
            .get(i + 1)
            .cloned()
            .unwrap_or_else(|| fail("missing value"));
        match args[i].as_str() {
            "--ns" => o.ns = Some(v),
            "--conn" => o.conns.push(conn(&v)),
            "--mode" => o.mode = Some(v),
            "--zenoh" => o.zenoh = Some(v),
            "--listen" => o.listen.push(v),
            "--connect" => o.connect.push(v),
            "--wait-peers" => {
                o.wait_peers = v.parse().unwrap_or_else(|_| fail("bad --wait-peers"));
            }
            "--wait-port" => o.wait_ports.push(v),
            opt => o.ports.push((opt.to_string(), v)),
        }
        i += 2;
    }
    o
}

/// The backend the options ask for.
fn backend(o: &mut Options) -> Backend {
    let ns = o.ns.clone().unwrap_or_else(|| fail("--ns is required"));
    let conns = std::mem::take(&mut o.conns);
    if let Some(app) = o.zenoh.clone() {
        return zenoh_backend(o, &app, conns);
    }
    match ShmPorts::builder()
        .namespace(&ns)
        .connections(conns)
        .create()
    {
        Ok(t) => Backend::Shm(Arc::new(t)),
        Err(e) => fail(&e.to_string()),
    }
}

#[cfg(feature = "remote")]
fn zenoh_backend(o: &Options, app: &str, conns: Vec<Connection>) -> Backend {
    let t = match shm_ports::ZenohPorts::builder()
        .application(app)
        .connections(conns.into_iter().map(|c| c.over(shm_ports::Route::Zenoh)))
        .listen(o.listen.clone())
        .connect(o.connect.clone())
        .create()
    {
        Ok(t) => t,
        Err(e) => fail(&e.to_string()),
    };
    let n = o.wait_peers;
    if !t.wait_for_peers(n, Duration::from_secs(60)) {
        fail(&format!("fewer than {n} Zenoh peers after 60 s"));
    }
    for w in &o.wait_ports {
        let (c, p) = split_port(w);
        if !t.wait_for_remote_port(&c, &p, Duration::from_secs(60)) {
            fail(&format!("port {w} not visible after 60 s"));
        }
    }
    Backend::Zenoh(Arc::new(t))
}

#[cfg(not(feature = "remote"))]
fn zenoh_backend(_: &Options, _: &str, _: Vec<Connection>) -> Backend {
    fail("--zenoh: this port-peer was built without the `remote` feature")
}

/// Opens the port of option `opt` (`--out C.P:TYPE[:MAXLEN]`, `--in C.P:TYPE:POLICY`, ...).
fn open(peer: &mut Peer, ports: &dyn PortProvider, opt: &str, spec: &str) {
    let parts: Vec<&str> = spec.split(':').collect();
    let (comp, port) = split_port(parts[0]);
    let kind = if opt == "--eout" || opt == "--ein" {
        PortKind::Event
    } else {
        PortKind::Data
    };
    let ty = || payload(parts.get(1).copied().unwrap_or("u64"));
    match opt {
        "--out" | "--eout" => {
            let decl = PortDecl {
                name: port,
                kind,
                direction: PortDirection::Output,
                payload: ty(),
                policy: InputPolicy::default(),
                max_len: parts.get(2).and_then(|s| s.parse().ok()).unwrap_or(1),
            };
            let raw = ports
                .open_publisher(&comp, &decl)
                .unwrap_or_else(|e| fail(&e.to_string()));
            let out = Output {
                raw,
                ty: decl.payload,
                next: 0,
            };
            peer.outputs.insert(parts[0].to_string(), out);
        }
        "--in" | "--ein" | "--win" => {
            let decl = PortDecl {
                name: port,
                kind,
                direction: PortDirection::Input,
                payload: ty(),
                policy: policy(parts.get(2).copied().unwrap_or("fifo16")),
                max_len: 1 << 24,
            };
            let flag = (opt != "--in").then(WakeCounter::new);
            let wake = flag.clone().map(|f| Wake(f as Arc<dyn WakeTarget>));
            let raw = ports
                .open_subscriber(&comp, &decl, wake)
                .unwrap_or_else(|e| fail(&e.to_string()));
            let input = Input {
                raw,
                ty: decl.payload,
                flag,
                consumed: 0,
            };
            peer.inputs.insert(parts[0].to_string(), input);
        }
        "--provide" => {
            let st = parts.get(1).copied().unwrap_or("Calc");
            let flag = WakeCounter::new();
            let wake = Wake(flag.clone() as Arc<dyn WakeTarget>);
            let decl = calc::decl(&port, st, PortDirection::Provided);
            let raw = ports
                .open_server(&comp, &decl, wake)
                .unwrap_or_else(|e| fail(&e.to_string()));
            std::thread::spawn(move || commands::serve(raw, flag));
        }
        "--require" => {
            let st = parts.get(1).copied().unwrap_or("Calc");
            let decl = calc::decl(&port, st, PortDirection::Required);
            let raw = ports
                .open_client(&comp, &decl)
                .unwrap_or_else(|e| fail(&e.to_string()));
            peer.clients.insert(parts[0].to_string(), raw);
        }
        other => fail(&format!("unknown option {other}")),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args == ["--built-with"] {
        // The tests compare this with their own features (a stale example built with other
        // features would fail them in confusing ways).
        println!(
            "features={}",
            if cfg!(feature = "remote") {
                "remote"
            } else {
                ""
            }
        );
        return;
    }
    let mut o = options(&args);
    let backend = backend(&mut o);
    let ports = backend.provider();
    if o.mode.as_deref() == Some("component-server") {
        component::run(ports);
        return;
    }
    let mut peer = Peer {
        backend,
        outputs: HashMap::new(),
        inputs: HashMap::new(),
        clients: HashMap::new(),
    };
    for (opt, spec) in &o.ports {
        open(&mut peer, ports.as_ref(), opt, spec);
    }
    let mut stdout = std::io::stdout();
    println!("ready");
    let _ = stdout.flush();
    for line in std::io::stdin().lock().lines() {
        let Ok(line) = line else { break };
        if line.trim().is_empty() {
            continue;
        }
        let reply = peer.command(&line);
        println!("{reply}");
        let _ = stdout.flush();
        if reply == "bye" {
            break;
        }
    }
    // Drop the ports before the backend (orderly removal of this process' resources).
    drop(peer);
}
