//! `port-peer`: a process that hosts ports of the iceoryx2 transport, driven line by line on
//! stdin (one answer line per command on stdout). The integration tests spawn it as the other
//! process of every connection; it is also handy by hand ("terminal 1 / terminal 2"):
//!
//! ```text
//! terminal 1: port-peer --ns demo --conn d:cam.img=view.img --out cam.img:u64
//!             send cam.img 5
//! terminal 2: port-peer --ns demo --conn d:cam.img=view.img --in view.img:u64:fifo16
//!             recv view.img 5 2000
//! ```
//!
//! Over Zenoh instead of iceoryx2 (between hosts, or network namespaces):
//!
//! ```text
//! host A: port-peer --ns demo --zenoh demo --listen tcp/10.77.0.1:7447 --conn d:cam.img=view.img --out cam.img:u64
//! host B: port-peer --ns demo --zenoh demo --connect tcp/10.77.0.1:7447 --wait-peers 1 --conn d:cam.img=view.img --in view.img:u64:fifo16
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
//! Commands: `send PORT N [LEN] [BASE]` (values BASE+0, BASE+1, ...), `recv PORT N TIMEOUT_MS`, `drain PORT`, `counters PORT`,
//! `until PORT VALUE TIMEOUT_MS`, `call PORT METHOD A B TIMEOUT_MS`, `stop-thread`, `quit`.

use std::collections::HashMap;
use std::io::{BufRead, Write};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use rt_executor::port::{
    CallId, InputPolicy, PayloadType, PortDecl, PortDirection, PortKind, PortProvider, RawClient,
    RawPublisher, RawServer, RawSubscriber, ServiceDecl, ServiceMethod, Wake, WakeTarget,
};
use rt_executor::{
    Component, ComponentResult, ComponentSpec, Container, ContainerConfig, Context, Event,
    ExecutionMode, ServiceRequest,
};
use shm_ports::{Connection, ShmTransport, Transport, ZenohTransport};

/// The transport this process uses.
enum Backend {
    Shm(Arc<ShmTransport>),
    Zenoh(Arc<ZenohTransport>),
}

impl Backend {
    fn provider(&self) -> Arc<dyn PortProvider> {
        match self {
            Backend::Shm(t) => t.clone(),
            Backend::Zenoh(t) => t.clone(),
        }
    }

    fn stop(&self) {
        match self {
            Backend::Shm(t) => t.stop(),
            Backend::Zenoh(t) => t.stop(),
        }
    }
}

/// Request of `Calc.add`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct AddReq {
    /// First operand.
    pub a: u64,
    /// Second operand.
    pub b: u64,
}
rt_executor::port_data!(AddReq);

struct Add;
impl ServiceMethod for Add {
    const NAME: &'static str = "add";
    type Request = AddReq;
    type Response = u64;
}
struct Slow;
impl ServiceMethod for Slow {
    const NAME: &'static str = "slow";
    type Request = u64;
    type Response = u64;
}
struct Fail;
impl ServiceMethod for Fail {
    const NAME: &'static str = "fail";
    type Request = u64;
    type Response = u64;
}

fn calc(name: &str, service_type: &str, direction: PortDirection) -> ServiceDecl {
    let mut d = ServiceDecl::new(name, service_type)
        .method::<Add>()
        .method::<Slow>()
        .method::<Fail>();
    d.direction = direction;
    d
}

struct Flag {
    count: Mutex<u64>,
    cv: Condvar,
}

impl WakeTarget for Flag {
    fn wake(&self) {
        let mut g = self.count.lock().unwrap_or_else(|p| p.into_inner());
        *g += 1;
        self.cv.notify_all();
    }
}

impl Flag {
    fn new() -> Arc<Flag> {
        Arc::new(Flag {
            count: Mutex::new(0),
            cv: Condvar::new(),
        })
    }
    fn wakes(&self) -> u64 {
        *self.count.lock().unwrap_or_else(|p| p.into_inner())
    }
    /// Waits until the count exceeds `seen` or `until`.
    fn wait_past(&self, seen: u64, until: Instant) -> u64 {
        let mut g = self.count.lock().unwrap_or_else(|p| p.into_inner());
        while *g <= seen {
            let now = Instant::now();
            if now >= until {
                break;
            }
            g = self
                .cv
                .wait_timeout(g, until - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
        *g
    }
}

fn payload(ty: &str) -> PayloadType {
    let (name, size, slice) = match ty {
        "u64" => ("u64", 8, false),
        "u32" => ("u32", 4, false),
        "f64" => ("f64", 8, false),
        "[u8]" => ("[u8]", 1, true),
        "[u64]" => ("[u64]", 8, true),
        "[i32]" => ("[i32]", 4, true),
        other => fail(&format!("unknown type {other}")),
    };
    PayloadType {
        name: name.into(),
        element_size: size,
        element_align: size,
        slice,
    }
}

fn policy(s: &str) -> InputPolicy {
    if s == "last" {
        InputPolicy::Last
    } else if let Some(n) = s.strip_prefix("fifo") {
        InputPolicy::Fifo {
            size: n.parse().unwrap_or_else(|_| fail("bad fifo size")),
        }
    } else if let Some(n) = s.strip_prefix("lifo") {
        InputPolicy::Lifo {
            size: n.parse().unwrap_or_else(|_| fail("bad lifo size")),
        }
    } else {
        fail(&format!("unknown policy {s}"))
    }
}

fn fail(msg: &str) -> ! {
    println!("error {msg}");
    std::process::exit(2)
}

fn split_port(s: &str) -> (String, String) {
    match s.split_once('.') {
        Some((c, p)) => (c.to_string(), p.to_string()),
        None => fail(&format!("expected COMPONENT.PORT, got {s}")),
    }
}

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

struct Output {
    raw: Box<dyn RawPublisher>,
    ty: PayloadType,
    next: u64,
}

struct Input {
    raw: Box<dyn RawSubscriber>,
    ty: PayloadType,
    flag: Option<Arc<Flag>>,
    consumed: u64,
}

fn write_value(ty: &PayloadType, dst: &mut [u8], v: u64) {
    match ty.name.as_str() {
        "u32" => dst[..4].copy_from_slice(&(v as u32).to_ne_bytes()),
        "f64" => dst[..8].copy_from_slice(&(v as f64).to_ne_bytes()),
        "[u64]" => {
            for c in dst.chunks_exact_mut(8) {
                c.copy_from_slice(&v.to_ne_bytes());
            }
        }
        "[i32]" => {
            for c in dst.chunks_exact_mut(4) {
                c.copy_from_slice(&(v as i32).to_ne_bytes());
            }
        }
        _ => {
            let n = dst.len();
            if n >= 8 {
                dst[..8].copy_from_slice(&v.to_ne_bytes());
                dst[n - 8..].copy_from_slice(&v.to_ne_bytes());
            } else {
                dst.fill(v as u8);
            }
        }
    }
}

/// Reads the value, or `None` if the payload is not consistent (checks every element of
/// `[u64]` and both ends of `[u8]`).
fn read_value(ty: &PayloadType, src: &[u8]) -> Option<u64> {
    let word = |b: &[u8]| u64::from_ne_bytes(b.try_into().unwrap_or([0; 8]));
    match ty.name.as_str() {
        "u32" => Some(u64::from(u32::from_ne_bytes(
            src.get(..4)?.try_into().ok()?,
        ))),
        "f64" => Some(f64::from_ne_bytes(src.get(..8)?.try_into().ok()?) as u64),
        "[u64]" => {
            let first = word(src.get(..8)?);
            src.chunks_exact(8)
                .all(|c| word(c) == first)
                .then_some(first)
        }
        "[i32]" => {
            let first = src.get(..4)?;
            (src.len().is_multiple_of(4) && src.chunks_exact(4).all(|c| c == first))
                .then(|| i32::from_ne_bytes(first.try_into().unwrap_or([0; 4])) as u64)
        }
        _ if src.len() >= 8 => {
            let first = word(&src[..8]);
            (word(&src[src.len() - 8..]) == first).then_some(first)
        }
        _ => src.first().map(|&b| u64::from(b)),
    }
}

struct Peer {
    transport: Backend,
    outputs: HashMap<String, Output>,
    inputs: HashMap<String, Input>,
    clients: HashMap<String, Box<dyn RawClient>>,
}

fn serve(mut raw: Box<dyn RawServer>, flag: Arc<Flag>) {
    let mut seen = 0;
    loop {
        while let Ok(Some(req)) = raw.receive() {
            // SAFETY: the transport guarantees `bytes` readable bytes at `ptr` until answered.
            let bytes = unsafe { std::slice::from_raw_parts(req.ptr.as_ptr(), req.bytes) };
            let word = |i: usize| {
                bytes
                    .get(i * 8..i * 8 + 8)
                    .map_or(0, |b| u64::from_ne_bytes(b.try_into().unwrap_or([0; 8])))
            };
            match req.method {
                0 => {
                    let r = word(0).wrapping_add(word(1));
                    let _ = raw.respond(req, &r.to_ne_bytes());
                }
                1 => {
                    let ms = word(0);
                    std::thread::sleep(Duration::from_millis(ms));
                    let _ = raw.respond(req, &ms.to_ne_bytes());
                }
                _ => raw.reject(req),
            }
        }
        seen = flag.wait_past(seen, Instant::now() + Duration::from_secs(3600));
    }
}

impl Peer {
    fn command(&mut self, line: &str) -> String {
        let w: Vec<&str> = line.split_whitespace().collect();
        let arg = |i: usize| -> u64 { w.get(i).and_then(|s| s.parse().ok()).unwrap_or(0) };
        match w.first().copied() {
            Some("send") => {
                let Some(o) = self.outputs.get_mut(w[1]) else {
                    return format!("error no output {}", w[1]);
                };
                let (n, len, base) = (arg(2), arg(3).max(1) as usize, arg(4));
                let mut failures = 0;
                for _ in 0..n {
                    match o.raw.loan(len) {
                        Ok(loan) => {
                            let bytes = o.ty.bytes_for(len);
                            // SAFETY: the loan has at least `bytes` writable bytes, ours alone.
                            let dst =
                                unsafe { std::slice::from_raw_parts_mut(loan.ptr.as_ptr(), bytes) };
                            write_value(&o.ty, dst, base + o.next);
                            match o.raw.send(loan, len) {
                                Ok(()) => o.next += 1,
                                Err(_) => failures += 1,
                            }
                        }
                        Err(_) => failures += 1,
                    }
                }
                format!("ok sent={} failures={failures}", o.next)
            }
            Some("recv") | Some("drain") | Some("until") => {
                let drain = w[0] == "drain";
                // `until PORT VALUE TIMEOUT_MS`: receive until a sample >= VALUE arrived.
                let until_value = (w[0] == "until").then(|| arg(2));
                let Some(i) = self.inputs.get_mut(w[1]) else {
                    return format!("error no input {}", w[1]);
                };
                let want = if drain || until_value.is_some() {
                    u64::MAX
                } else {
                    arg(2)
                };
                let until = Instant::now() + Duration::from_millis(if drain { 0 } else { arg(3) });
                let mut values = Vec::new();
                let mut bad = 0;
                loop {
                    // A woken input reads only after a wake it has not consumed yet: what it
                    // receives was announced by the port service thread.
                    if let Some(f) = &i.flag {
                        let now =
                            f.wait_past(i.consumed, if drain { Instant::now() } else { until });
                        if now <= i.consumed {
                            break;
                        }
                        i.consumed = now;
                    }
                    let mut failed = false;
                    loop {
                        match i.raw.receive() {
                            Ok(Some(s)) => {
                                // SAFETY: `bytes` readable bytes at `ptr` until release.
                                let b =
                                    unsafe { std::slice::from_raw_parts(s.ptr.as_ptr(), s.bytes) };
                                match read_value(&i.ty, b) {
                                    Some(v) => values.push(v),
                                    None => bad += 1,
                                }
                                i.raw.release(s);
                            }
                            Ok(None) => break,
                            Err(_) => {
                                bad += 1;
                                failed = true;
                                break;
                            }
                        }
                        if values.len() as u64 >= want
                            || until_value.is_some_and(|u| values.last().is_some_and(|&l| l >= u))
                        {
                            break;
                        }
                    }
                    let done = values.len() as u64 >= want
                        || until_value.is_some_and(|u| values.last().is_some_and(|&l| l >= u));
                    if done || failed || drain || Instant::now() >= until {
                        break;
                    }
                    if i.flag.is_none() {
                        std::thread::sleep(Duration::from_millis(1));
                    }
                }
                let c = i.raw.counters().snapshot();
                let wakes = i.flag.as_ref().map_or(0, |f| f.wakes());
                let list: Vec<String> = values.iter().map(u64::to_string).collect();
                format!(
                    "ok n={} bad={bad} dropped={} overwritten={} wakes={wakes} values={}",
                    values.len(),
                    c.dropped,
                    c.overwritten,
                    list.join(",")
                )
            }
            Some("counters") => {
                let c = if let Some(o) = self.outputs.get(w[1]) {
                    o.raw.counters().snapshot()
                } else if let Some(i) = self.inputs.get(w[1]) {
                    i.raw.counters().snapshot()
                } else {
                    return format!("error no port {}", w[1]);
                };
                format!(
                    "ok sent={} received={} dropped={} overwritten={} send_failures={} malformed={}",
                    c.sent, c.received, c.dropped, c.overwritten, c.send_failures, c.malformed
                )
            }
            Some("call") => {
                let Some(cl) = self.clients.get_mut(w[1]) else {
                    return format!("error no required port {}", w[1]);
                };
                let method: u16 = match w.get(2).copied() {
                    Some("add") => 0,
                    Some("slow") => 1,
                    _ => 2,
                };
                let req = [arg(3), arg(4)];
                let bytes: usize = if method == 0 { 16 } else { 8 };
                let timeout = Duration::from_millis(arg(5));
                call(cl.as_mut(), method, &req, bytes, timeout)
            }
            Some("peers") => match &self.transport {
                Backend::Zenoh(t) => {
                    let (c, p) = split_port(w.get(1).copied().unwrap_or(""));
                    let ok =
                        t.wait_for_ports(&c, &p, arg(2) as usize, Duration::from_millis(arg(3)));
                    format!("ok seen={} reached={ok}", t.peers_of(&c, &p))
                }
                Backend::Shm(_) => "ok seen=0 reached=true".into(),
            },
            Some("stop-thread") => {
                self.transport.stop();
                "ok".into()
            }
            Some("quit") => "bye".into(),
            _ => format!("error unknown command '{line}'"),
        }
    }
}

fn call(
    cl: &mut dyn RawClient,
    method: u16,
    req: &[u64; 2],
    bytes: usize,
    timeout: Duration,
) -> String {
    let loan = match cl.loan_request(method, 1) {
        Ok(l) => l,
        Err(e) => return format!("err send {e:?}"),
    };
    // SAFETY: the loan has at least 16 writable bytes (one 64-byte line), ours alone.
    let dst = unsafe { std::slice::from_raw_parts_mut(loan.ptr.as_ptr(), bytes) };
    dst[..8].copy_from_slice(&req[0].to_ne_bytes());
    if bytes == 16 {
        dst[8..].copy_from_slice(&req[1].to_ne_bytes());
    }
    let id: CallId = match cl.send_request(loan, 1) {
        Ok(id) => id,
        Err(e) => return format!("err send {e:?}"),
    };
    let mut out = [0u8; 8];
    match cl.wait_response(id, &mut out, timeout) {
        Ok(_) => format!("ok value={}", u64::from_ne_bytes(out)),
        Err(e) => format!("err {e:?}"),
    }
}

// ------------------------------------------------------------------------------------------
// component-server mode: one passive component "srv" in a container
// ------------------------------------------------------------------------------------------

struct Srv {
    kick: Option<rt_executor::port::PortId>,
    echo: Option<rt_executor::port::OutputPort<u64>>,
    events: Arc<AtomicU64>,
}

impl Component for Srv {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.kick = Some(ctx.event_input::<u64>("kick").open()?);
        self.echo = Some(ctx.data_output::<u64>("echo").open()?);
        ctx.service_provided(&calc("calc", "Calc", PortDirection::Provided))
            .open()?;
        Ok(())
    }
    fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
        Ok(())
    }
    fn on_event(&mut self, _: &mut Context, event: &Event<'_>) -> ComponentResult {
        let v = *event.get::<u64>()?;
        self.events.fetch_add(1, Ordering::Relaxed);
        if let Some(o) = &mut self.echo {
            o.send(v * 10)?;
        }
        Ok(())
    }
    fn on_request(&mut self, _: &mut Context, r: &mut ServiceRequest<'_>) -> ComponentResult {
        if let Some(q) = r.decode::<Add>()? {
            let sum = q.a + q.b;
            r.respond::<Add>(&sum)?;
        }
        Ok(())
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut ns = None;
    let mut conns = Vec::new();
    let mut ports: Vec<(String, String)> = Vec::new();
    let mut mode = "ports".to_string();
    let mut zenoh: Option<String> = None;
    let (mut listen, mut connect, mut wait_peers) = (Vec::new(), Vec::new(), 0usize);
    let mut wait_ports: Vec<String> = Vec::new();
    let mut i = 0;
    while i < args.len() {
        let v = args
            .get(i + 1)
            .cloned()
            .unwrap_or_else(|| fail("missing value"));
        match args[i].as_str() {
            "--ns" => ns = Some(v),
            "--conn" => conns.push(conn(&v)),
            "--mode" => mode = v,
            "--zenoh" => zenoh = Some(v),
            "--listen" => listen.push(v),
            "--connect" => connect.push(v),
            "--wait-peers" => wait_peers = v.parse().unwrap_or_else(|_| fail("bad --wait-peers")),
            "--wait-port" => wait_ports.push(v),
            opt => ports.push((opt.to_string(), v)),
        }
        i += 2;
    }
    let ns = ns.unwrap_or_else(|| fail("--ns is required"));
    let backend = match &zenoh {
        None => match ShmTransport::builder()
            .namespace(&ns)
            .connections(conns)
            .create()
        {
            Ok(t) => Backend::Shm(Arc::new(t)),
            Err(e) => fail(&e.to_string()),
        },
        Some(app) => match ZenohTransport::builder()
            .application(app)
            .connections(conns.into_iter().map(|c| c.over(Transport::Zenoh)))
            .listen(listen)
            .connect(connect)
            .create()
        {
            Ok(t) => {
                if !t.wait_for_peers(wait_peers, Duration::from_secs(60)) {
                    fail(&format!("fewer than {wait_peers} Zenoh peers after 60 s"));
                }
                for w in &wait_ports {
                    let (c, p) = split_port(w);
                    if !t.wait_for_remote_port(&c, &p, Duration::from_secs(60)) {
                        fail(&format!("port {w} not visible after 60 s"));
                    }
                }
                Backend::Zenoh(Arc::new(t))
            }
            Err(e) => fail(&e.to_string()),
        },
    };
    let transport = backend.provider();
    let stdin = std::io::stdin();
    let mut stdout = std::io::stdout();
    if mode == "component-server" {
        let events = Arc::new(AtomicU64::new(0));
        let mut c = Container::new(ContainerConfig {
            lock_memory: false,
            ..ContainerConfig::default()
        });
        c.set_port_provider(transport.clone());
        let srv = Srv {
            kick: None,
            echo: None,
            events: events.clone(),
        };
        if let Err(e) = c.add(
            ComponentSpec::new("srv", ExecutionMode::Passive),
            Box::new(srv),
        ) {
            fail(&e.to_string());
        }
        if let Err(e) = c.initialize().and_then(|_| c.start()) {
            fail(&e.to_string());
        }
        println!("ready");
        let _ = stdout.flush();
        for line in stdin.lock().lines() {
            let line = line.unwrap_or_default();
            let reply = match line.trim() {
                "events" => format!("ok events={}", events.load(Ordering::Relaxed)),
                "quit" => {
                    let _ = c.destroy();
                    std::process::exit(0)
                }
                other => format!("error unknown command '{other}'"),
            };
            println!("{reply}");
            let _ = stdout.flush();
        }
        return;
    }
    let mut peer = Peer {
        transport: backend,
        outputs: HashMap::new(),
        inputs: HashMap::new(),
        clients: HashMap::new(),
    };
    for (opt, spec) in ports {
        let parts: Vec<&str> = spec.split(':').collect();
        let (comp, port) = split_port(parts[0]);
        let kind = if opt == "--eout" || opt == "--ein" {
            PortKind::Event
        } else {
            PortKind::Data
        };
        match opt.as_str() {
            "--out" | "--eout" => {
                let ty = payload(parts.get(1).copied().unwrap_or("u64"));
                let max_len = parts.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
                let decl = PortDecl {
                    name: port.clone(),
                    kind,
                    direction: PortDirection::Output,
                    payload: ty.clone(),
                    policy: InputPolicy::default(),
                    max_len,
                };
                match transport.open_publisher(&comp, &decl) {
                    Ok(raw) => {
                        peer.outputs
                            .insert(parts[0].to_string(), Output { raw, ty, next: 0 });
                    }
                    Err(e) => fail(&e.to_string()),
                }
            }
            "--in" | "--ein" | "--win" => {
                let ty = payload(parts.get(1).copied().unwrap_or("u64"));
                let pol = policy(parts.get(2).copied().unwrap_or("fifo16"));
                let decl = PortDecl {
                    name: port.clone(),
                    kind,
                    direction: PortDirection::Input,
                    payload: ty.clone(),
                    policy: pol,
                    max_len: 1 << 24,
                };
                let flag = (opt != "--in").then(Flag::new);
                let wake = flag.clone().map(|f| Wake(f as Arc<dyn WakeTarget>));
                match transport.open_subscriber(&comp, &decl, wake) {
                    Ok(raw) => {
                        peer.inputs.insert(
                            parts[0].to_string(),
                            Input {
                                raw,
                                ty,
                                flag,
                                consumed: 0,
                            },
                        );
                    }
                    Err(e) => fail(&e.to_string()),
                }
            }
            "--provide" => {
                let st = parts.get(1).copied().unwrap_or("Calc");
                let flag = Flag::new();
                let wake = Wake(flag.clone() as Arc<dyn WakeTarget>);
                match transport.open_server(&comp, &calc(&port, st, PortDirection::Provided), wake)
                {
                    Ok(raw) => {
                        std::thread::spawn(move || serve(raw, flag));
                    }
                    Err(e) => fail(&e.to_string()),
                }
            }
            "--require" => {
                let st = parts.get(1).copied().unwrap_or("Calc");
                match transport.open_client(&comp, &calc(&port, st, PortDirection::Required)) {
                    Ok(raw) => {
                        peer.clients.insert(parts[0].to_string(), raw);
                    }
                    Err(e) => fail(&e.to_string()),
                }
            }
            other => fail(&format!("unknown option {other}")),
        }
    }
    println!("ready");
    let _ = stdout.flush();
    for line in stdin.lock().lines() {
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
    // Drop the ports before the transport (orderly removal of this process' resources).
    drop(peer);
}
