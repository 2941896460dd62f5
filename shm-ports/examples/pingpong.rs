//! Round-trip latency between two pinned `SCHED_FIFO` processes, through the port layer and
//! through raw iceoryx2 with the same wait strategy, in the same run; prints p50/p99/max and the
//! ratios.
//!
//! ```text
//! cargo run --release -p opros-shm-ports --example pingpong -- [round_trips] [case filter]
//! ```
//!
//! The parent (ping, core 0) spawns itself as the child (pong, core 1) for each case:
//! * `u64`: one `u64` each way, both sides busy-poll;
//! * `4MiB`: a 4 MiB zero-copy slice each way (first and last word written and checked);
//! * `event`: ping busy-polls, pong sleeps and is woken (port layer: its port service thread
//!   and a `Wake`; raw: a WaitSet on a listener; both notify after publishing);
//! * `call`: a service call, the provider busy-polls, the caller spins for the response.
//!
//! `PP_RAW_FIRST=1` runs raw iceoryx2 first in each pair; `PP_CLEANUP_MS` sets the pong port
//! service thread's cleanup interval (0: none); `pingpong poll N` is the system-call check
//! (`strace -f -c`, compare N = 0 with N = 100000).
//!
//! One-way latency is taken as half the round trip. Needs `CAP_SYS_NICE` (or root) for
//! `SCHED_FIFO`; without it the run goes on as `SCHED_OTHER` and says so.

use std::io::{BufRead, BufReader, Write};
use std::mem::MaybeUninit;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use rt_executor::SchedPolicy;
use rt_executor::port::{
    InputPolicy, PayloadType, PortDecl, PortDirection, PortKind, PortPayload, PortProvider,
    RawPublisher, RawSubscriber, ServiceDecl, ServiceMethod, Wake, WakeTarget,
};
use rt_executor::realtime::{ThreadRtRequest, apply_to_current_thread};
use shm_ports::{CallWait, Connection, ServiceThreadConfig, ShmTransport, remove_namespace};

const BIG: usize = 4 << 20;
const PRIO: u8 = 80;

#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[repr(align(64))]
struct Line([u8; 64]);

struct Add;
impl ServiceMethod for Add {
    const NAME: &'static str = "add";
    type Request = u64;
    type Response = u64;
}

fn rt(core: usize) -> String {
    let got = apply_to_current_thread(&ThreadRtRequest {
        policy: SchedPolicy::Fifo,
        priority: PRIO,
        core: Some(core),
        prefault_stack: 256 * 1024,
    });
    format!("{} {} core {:?}", got.policy, got.priority, got.core)
}

fn conns() -> Vec<Connection> {
    let q = InputPolicy::Fifo { size: 1 };
    vec![
        Connection::data(("ping", "out"), ("pong", "in")).with_queue(q),
        Connection::data(("pong", "out"), ("ping", "in")).with_queue(q),
        Connection::event(("ping", "ev"), ("pong", "ev")).with_queue(q),
        Connection::service(("ping", "calc"), ("pong", "calc")),
    ]
}

fn transport(ns: &str, thread: ServiceThreadConfig) -> Arc<ShmTransport> {
    Arc::new(
        ShmTransport::builder()
            .namespace(ns)
            .connections(conns())
            .service_thread(thread)
            .call_wait(CallWait::Spin)
            .create()
            .expect("transport"),
    )
}

fn decl(name: &str, kind: PortKind, dir: PortDirection, big: bool) -> PortDecl {
    let (payload, max_len): (PayloadType, usize) = if big {
        (<[u8] as PortPayload>::payload_type(), BIG)
    } else {
        (<u64 as PortPayload>::payload_type(), 1)
    };
    PortDecl {
        name: name.into(),
        kind,
        direction: dir,
        payload,
        policy: InputPolicy::Fifo { size: 1 },
        max_len,
    }
}

fn calc(dir: PortDirection) -> ServiceDecl {
    let mut d = ServiceDecl::new("calc", "Calc").method::<Add>();
    d.direction = dir;
    d
}

fn raw_config(ns: &str) -> iceoryx2::config::Config {
    let mut c = iceoryx2::config::Config::default();
    c.global.prefix = FileName::new(format!("raw_{ns}_").as_bytes()).expect("prefix");
    c
}

fn raw_node(ns: &str) -> Node<ipc::Service> {
    NodeBuilder::new()
        .config(&raw_config(ns))
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("node")
}

type RawPubSub =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [Line], ()>;

fn raw_service(node: &Node<ipc::Service>, name: &str) -> RawPubSub {
    node.service_builder(&name.try_into().expect("name"))
        .publish_subscribe::<[Line]>()
        .max_publishers(1)
        .max_subscribers(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .open_or_create()
        .expect("service")
}

fn lines(big: bool) -> usize {
    if big { BIG / 64 } else { 1 }
}

// --- port layer helpers ---------------------------------------------------------------------

fn port_send(p: &mut dyn RawPublisher, big: bool, v: u64) {
    let len = if big { BIG } else { 1 };
    let loan = p.loan(len).expect("loan");
    // SAFETY: the loan holds at least 8 (or BIG) writable bytes, 64-byte aligned.
    unsafe {
        loan.ptr.cast::<u64>().as_ptr().write(v);
        if big {
            loan.ptr
                .as_ptr()
                .add(BIG - 8)
                .cast::<u64>()
                .write_unaligned(v);
        }
    }
    p.send(loan, len).expect("send");
}

fn port_recv(s: &mut dyn RawSubscriber, big: bool) -> Option<u64> {
    let x = s.receive().expect("receive")?;
    // SAFETY: at least 8 (or BIG) readable bytes until release.
    let v = unsafe {
        let v = x.ptr.cast::<u64>().as_ptr().read();
        if big {
            assert_eq!(
                x.ptr.as_ptr().add(BIG - 8).cast::<u64>().read_unaligned(),
                v
            );
        }
        v
    };
    s.release(x);
    Some(v)
}

// --- pong -----------------------------------------------------------------------------------

struct Echo {
    input: Mutex<Box<dyn RawSubscriber>>,
    output: Mutex<Box<dyn RawPublisher>>,
}
impl WakeTarget for Echo {
    fn wake(&self) {
        let (Ok(mut i), Ok(mut o)) = (self.input.lock(), self.output.lock()) else {
            return;
        };
        while let Some(v) = port_recv(i.as_mut(), false) {
            port_send(o.as_mut(), false, v);
        }
    }
}

fn pong(ns: &str, case: &str) {
    let big = case.contains("4MiB");
    let ready = || {
        println!("ready");
        let _ = std::io::stdout().flush();
    };
    match case {
        "ports-u64" | "ports-4MiB" => {
            let rt = rt(1);
            let t = transport(ns, ServiceThreadConfig::default());
            let mut i = t
                .open_subscriber(
                    "pong",
                    &decl("in", PortKind::Data, PortDirection::Input, big),
                    None,
                )
                .unwrap();
            let mut o = t
                .open_publisher(
                    "pong",
                    &decl("out", PortKind::Data, PortDirection::Output, big),
                )
                .unwrap();
            eprintln!("pong: {rt}");
            ready();
            loop {
                if let Some(v) = port_recv(i.as_mut(), big) {
                    port_send(o.as_mut(), big, v);
                }
            }
        }
        "raw-u64" | "raw-4MiB" => {
            let rt = rt(1);
            let n = raw_node(ns);
            let si = raw_service(&n, "pp/in");
            let so = raw_service(&n, "pp/out");
            let sub = si.subscriber_builder().create().unwrap();
            let publ = so
                .publisher_builder()
                .initial_max_slice_len(lines(big))
                .max_loaned_samples(1)
                .create()
                .unwrap();
            eprintln!("pong: {rt}");
            ready();
            loop {
                if let Some(r) = sub.receive().unwrap() {
                    let first = r.payload()[0];
                    let last = r.payload()[lines(big) - 1];
                    drop(r);
                    let mut s = publ.loan_slice_uninit(lines(big)).unwrap();
                    s.payload_mut()[0] = MaybeUninit::new(first);
                    s.payload_mut()[lines(big) - 1] = MaybeUninit::new(last);
                    // SAFETY: the ends were written; the rest are plain bytes nobody reads.
                    unsafe { s.assume_init() }.send().unwrap();
                }
            }
        }
        "ports-event" => {
            let t = transport(
                ns,
                ServiceThreadConfig {
                    policy: SchedPolicy::Fifo,
                    priority: PRIO,
                    core: Some(1),
                    cleanup_interval: Duration::from_millis(
                        std::env::var("PP_CLEANUP_MS")
                            .ok()
                            .and_then(|v| v.parse().ok())
                            .unwrap_or(500),
                    ),
                    ..ServiceThreadConfig::default()
                },
            );
            let o = t
                .open_publisher(
                    "pong",
                    &decl("out", PortKind::Data, PortDirection::Output, false),
                )
                .unwrap();
            // The subscriber is opened first without a wake, then the Echo gets it.
            let echo = Arc::new(Echo {
                input: Mutex::new(Box::new(NullSub)),
                output: Mutex::new(o),
            });
            let i = t
                .open_subscriber(
                    "pong",
                    &decl("ev", PortKind::Event, PortDirection::Input, false),
                    Some(Wake(echo.clone())),
                )
                .unwrap();
            *echo.input.lock().unwrap() = i;
            std::thread::sleep(Duration::from_millis(50));
            if let Ok(g) = t.service_thread_stats().obtained.lock()
                && let Some(o) = g.as_ref()
            {
                eprintln!(
                    "pong: port service thread {} {} core {:?}",
                    o.policy, o.priority, o.core
                );
            }
            ready();
            std::thread::sleep(Duration::from_secs(3600));
        }
        "raw-event" => {
            let rt = rt(1);
            let n = raw_node(ns);
            let si = raw_service(&n, "pp/in");
            let so = raw_service(&n, "pp/out");
            let ev = n
                .service_builder(&"pp/in".try_into().unwrap())
                .event()
                .open_or_create()
                .unwrap();
            let listener = ev.listener_builder().create().unwrap();
            let sub = si.subscriber_builder().create().unwrap();
            let publ = so
                .publisher_builder()
                .initial_max_slice_len(1)
                .max_loaned_samples(1)
                .create()
                .unwrap();
            let ws = WaitSetBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .unwrap();
            let g = ws.attach_notification(&listener).unwrap();
            eprintln!("pong: {rt}");
            ready();
            loop {
                let _ = ws.wait_and_process_once(|id| {
                    if id.has_event_from(&g) {
                        let _ = listener.try_wait(|_| {});
                        while let Some(r) = sub.receive().unwrap() {
                            let v = r.payload()[0];
                            drop(r);
                            let mut s = publ.loan_slice_uninit(1).unwrap();
                            s.payload_mut()[0] = MaybeUninit::new(v);
                            // SAFETY: written above.
                            unsafe { s.assume_init() }.send().unwrap();
                        }
                    }
                    CallbackProgression::Continue
                });
            }
        }
        "ports-call" => {
            let rt = rt(1);
            let t = transport(ns, ServiceThreadConfig::default());
            struct Nop;
            impl WakeTarget for Nop {
                fn wake(&self) {}
            }
            let mut s = t
                .open_server("pong", &calc(PortDirection::Provided), Wake(Arc::new(Nop)))
                .unwrap();
            eprintln!("pong: {rt}");
            ready();
            loop {
                if let Some(req) = s.receive().unwrap() {
                    // SAFETY: 8 readable bytes.
                    let v = unsafe { req.ptr.cast::<u64>().as_ptr().read() };
                    s.respond(req, &(v + 1).to_ne_bytes()).unwrap();
                }
            }
        }
        "raw-call" => {
            let rt = rt(1);
            let n = raw_node(ns);
            let rr = n
                .service_builder(&"pp/calc".try_into().unwrap())
                .request_response::<u64, u64>()
                .max_servers(1)
                .max_clients(1)
                .open_or_create()
                .unwrap();
            let server = rr.server_builder().create().unwrap();
            eprintln!("pong: {rt}");
            ready();
            loop {
                if let Some(a) = server.receive().unwrap() {
                    let v = *a.payload();
                    a.send_copy(v + 1).unwrap();
                }
            }
        }
        other => panic!("unknown case {other}"),
    }
}

struct NullSub;
impl RawSubscriber for NullSub {
    fn receive(
        &mut self,
    ) -> Result<Option<rt_executor::port::RawSample>, rt_executor::port::PortReceiveError> {
        Ok(None)
    }
    fn release(&mut self, _: rt_executor::port::RawSample) {}
    fn counters(&self) -> &Arc<rt_executor::port::PortCounters> {
        static C: std::sync::OnceLock<Arc<rt_executor::port::PortCounters>> =
            std::sync::OnceLock::new();
        C.get_or_init(Arc::default)
    }
}

// --- ping -----------------------------------------------------------------------------------

fn measure(n: usize, mut once: impl FnMut(u64)) -> Histogram<u64> {
    let mut h = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).expect("histogram");
    for i in 0..(n / 10).max(100) {
        once(i as u64);
    }
    for i in 0..n {
        let t = Instant::now();
        once(i as u64 + 1_000_000);
        let _ = h.record(t.elapsed().as_nanos() as u64);
    }
    h
}

fn run_case(ns: &str, case: &str, n: usize) -> Histogram<u64> {
    let exe = std::env::current_exe().expect("exe");
    let mut child = Command::new(exe)
        .args(["pong", ns, case])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn pong");
    let mut out = BufReader::new(child.stdout.take().expect("stdout"));
    let mut line = String::new();
    out.read_line(&mut line).expect("pong ready");
    assert_eq!(line.trim(), "ready", "pong: {line}");
    let big = case.contains("4MiB");
    let h = match case {
        "ports-u64" | "ports-4MiB" | "ports-event" => {
            let t = transport(ns, ServiceThreadConfig::default());
            let ev = case == "ports-event";
            let kind = if ev { PortKind::Event } else { PortKind::Data };
            let name = if ev { "ev" } else { "out" };
            let mut o = t
                .open_publisher("ping", &decl(name, kind, PortDirection::Output, big))
                .unwrap();
            let mut i = t
                .open_subscriber(
                    "ping",
                    &decl("in", PortKind::Data, PortDirection::Input, big),
                    None,
                )
                .unwrap();
            std::thread::sleep(Duration::from_millis(200));
            measure(n, |v| {
                port_send(o.as_mut(), big, v);
                loop {
                    if let Some(r) = port_recv(i.as_mut(), big) {
                        assert_eq!(r, v);
                        break;
                    }
                }
            })
        }
        "raw-u64" | "raw-4MiB" | "raw-event" => {
            let node = raw_node(ns);
            let so = raw_service(&node, "pp/in");
            let si = raw_service(&node, "pp/out");
            let publ = so
                .publisher_builder()
                .initial_max_slice_len(lines(big))
                .max_loaned_samples(1)
                .create()
                .unwrap();
            let sub = si.subscriber_builder().create().unwrap();
            let notifier = (case == "raw-event").then(|| {
                node.service_builder(&"pp/in".try_into().unwrap())
                    .event()
                    .open_or_create()
                    .unwrap()
                    .notifier_builder()
                    .create()
                    .unwrap()
            });
            std::thread::sleep(Duration::from_millis(200));
            measure(n, |v| {
                let mut s = publ.loan_slice_uninit(lines(big)).unwrap();
                let l = Line([v as u8; 64]);
                s.payload_mut()[0] = MaybeUninit::new(l);
                s.payload_mut()[lines(big) - 1] = MaybeUninit::new(l);
                // SAFETY: the ends were written; the rest are plain bytes nobody reads.
                unsafe { s.assume_init() }.send().unwrap();
                if let Some(nt) = &notifier {
                    nt.notify().unwrap();
                }
                loop {
                    if let Some(r) = sub.receive().unwrap() {
                        assert_eq!(r.payload()[0].0[0], v as u8);
                        assert_eq!(r.payload()[lines(big) - 1].0[0], v as u8);
                        break;
                    }
                }
            })
        }
        "ports-call" => {
            let t = transport(ns, ServiceThreadConfig::default());
            let mut c = t
                .open_client("ping", &calc(PortDirection::Required))
                .unwrap();
            std::thread::sleep(Duration::from_millis(200));
            measure(n, |v| {
                let loan = c.loan_request(0, 1).unwrap();
                // SAFETY: 8 writable bytes.
                unsafe { loan.ptr.cast::<u64>().as_ptr().write(v) };
                let id = c.send_request(loan, 1).unwrap();
                let mut out = [0u8; 8];
                c.wait_response(id, &mut out, Duration::from_secs(5))
                    .unwrap();
                assert_eq!(u64::from_ne_bytes(out), v + 1);
            })
        }
        "raw-call" => {
            let node = raw_node(ns);
            let rr = node
                .service_builder(&"pp/calc".try_into().unwrap())
                .request_response::<u64, u64>()
                .open_or_create()
                .unwrap();
            let client = rr.client_builder().create().unwrap();
            std::thread::sleep(Duration::from_millis(200));
            measure(n, |v| {
                let p = client.send_copy(v).unwrap();
                loop {
                    if let Some(r) = p.receive().unwrap() {
                        assert_eq!(*r.payload(), v + 1);
                        break;
                    }
                }
            })
        }
        other => panic!("unknown case {other}"),
    };
    let _ = child.kill();
    let _ = child.wait();
    h
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("pong") {
        pong(&args[2], &args[3]);
        return;
    }
    if args.get(1).map(String::as_str) == Some("poll") {
        // `strace -f -c pingpong poll N`: N polls of an empty input and N u64 send+receive
        // cycles in one process; compare the counts of N = 0 and N = 100000.
        let n: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
        let ns = format!("poll{}", std::process::id());
        let t = transport(&ns, ServiceThreadConfig::default());
        let mut o = t
            .open_publisher(
                "ping",
                &decl("out", PortKind::Data, PortDirection::Output, false),
            )
            .unwrap();
        let mut i = t
            .open_subscriber(
                "pong",
                &decl("in", PortKind::Data, PortDirection::Input, false),
                None,
            )
            .unwrap();
        port_send(o.as_mut(), false, 0);
        assert_eq!(port_recv(i.as_mut(), false), Some(0));
        for k in 0..n {
            assert!(port_recv(i.as_mut(), false).is_none());
            port_send(o.as_mut(), false, k);
            assert_eq!(port_recv(i.as_mut(), false), Some(k));
        }
        println!("polled {n} times, {n} send+receive cycles");
        drop((o, i, t));
        let _ = remove_namespace(&ns);
        return;
    }
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20_000);
    println!("ping: {}", rt(0));
    let us = |ns: u64| ns as f64 / 1000.0;
    let mut p50 = std::collections::BTreeMap::new();
    println!(
        "{:<12} {:>10} {:>10} {:>10} {:>10}   (round trip, µs; one-way p50 = RTT/2)",
        "case", "p50", "p99", "max", "1-way p50"
    );
    let only = args.get(2).cloned().unwrap_or_default();
    for pair in [
        ["ports-u64", "raw-u64"],
        ["ports-4MiB", "raw-4MiB"],
        ["ports-event", "raw-event"],
        ["ports-call", "raw-call"],
    ] {
        if !pair[0].contains(only.as_str()) {
            continue;
        }
        let order: Vec<&str> = if std::env::var("PP_RAW_FIRST").is_ok() {
            vec![pair[1], pair[0]]
        } else {
            pair.to_vec()
        };
        for case in order {
            let ns = format!("pp{}-{case}", std::process::id());
            let h = run_case(&ns, case, n);
            let _ = remove_namespace(&ns);
            println!(
                "{case:<12} {:>10.2} {:>10.2} {:>10.2} {:>10.2}",
                us(h.value_at_quantile(0.5)),
                us(h.value_at_quantile(0.99)),
                us(h.max()),
                us(h.value_at_quantile(0.5)) / 2.0
            );
            p50.insert(case, h.value_at_quantile(0.5) as f64);
        }
        let (a, b) = (p50[pair[0]], p50[pair[1]]);
        println!("  ratio {} / {} (p50): {:.2}", pair[0], pair[1], a / b);
    }
    if let (Some(a), Some(b)) = (p50.get("ports-4MiB"), p50.get("ports-u64")) {
        println!("4 MiB / u64 through the port layer (p50): {:.2}", a / b);
    }
    for f in std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
    {
        if f.file_name()
            .to_string_lossy()
            .starts_with(&format!("raw_pp{}", std::process::id()))
        {
            let _ = std::fs::remove_file(f.path());
        }
    }
}
