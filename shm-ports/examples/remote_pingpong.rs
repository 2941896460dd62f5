//! Round-trip latency between two network namespaces (two network stacks on a veth pair),
//! through the Zenoh port layer and through raw Zenoh doing the same, in the same run; prints
//! p50/p99/max, the port layer's overhead as a ratio, and allocations per round trip.
//!
//! ```text
//! sudo cargo run --release -p opros-shm-ports --example remote_pingpong -- [--quick] [--samples N]
//! ```
//!
//! The parent creates the namespaces (`10.77.0.1/24`, `10.77.0.2/24`, deleted at the end),
//! starts itself as `pong` in the second and as `ping` in the first (`ip netns exec`), and prints
//! what `ping` measured. Two real machines instead, terminal 1 / terminal 2:
//!
//! ```text
//! terminal 1 (10.0.0.2)$ remote_pingpong pong --addr 10.0.0.2
//! terminal 2           $ remote_pingpong ping --addr 10.0.0.2
//! ```
//!
//! Cases (each raw, then through the ports, with the same wait strategy on both sides):
//! * `u64, both poll`: one `u64` each way, both sides poll and yield the core between polls
//!   (raw: `try_recv` on Zenoh's FIFO channel; ports: `receive` on the input). Busy-polling
//!   without yielding starves Zenoh's own threads on a two-core machine;
//! * `u64, both woken`: both sides sleep until woken (raw: a blocking `recv` on the channel;
//!   ports: event inputs whose `Wake` the port service thread calls; pong echoes inside its
//!   `Wake`, as the engine runs `on_event` there);
//! * `call`: a service call of one `u64`, the caller blocked in the wait (raw: a querier `get`
//!   answered from the queryable's channel by pong's thread; ports: a required port's blocking
//!   call, answered inside the provider's `Wake` on the port service thread, as the engine runs
//!   `on_request`);
//! * `1M i32, both poll`: a million `i32` each way (raw: `put` of the written vector, its
//!   fragments copied into a buffer on receipt; ports: the slice written in place in the loan,
//!   copied into the input's buffer on receipt), every element written with the round's
//!   number, the first and last checked.
//!
//! Zenoh's runtime threads run under `SCHED_OTHER`, unpinned: these are figures of the network
//! path, not of a realtime one.

use std::alloc::{GlobalAlloc, Layout, System};
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use rt_executor::port::{
    InputPolicy, PayloadType, PortDecl, PortDirection, PortKind, PortPayload, PortProvider,
    RawPublisher, RawServer, RawSubscriber, ServiceDecl, ServiceMethod, Wake, WakeTarget,
};
use shm_ports::{Connection, Transport, ZenohTransport};
use zenoh::Wait;
use zenoh::bytes::ZBytes;

// ------------------------------------------------------------------------------------------
// Allocations of the whole process (every thread), counted while measuring
// ------------------------------------------------------------------------------------------

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator; the counter is a plain atomic.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as ours.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as ours.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

// ------------------------------------------------------------------------------------------
// Setup
// ------------------------------------------------------------------------------------------

const MILLION: usize = 1_000_000;
const RAW_PORT: u16 = 7447;
const PORTS_PORT: u16 = 7448;

struct Echo;
impl ServiceMethod for Echo {
    const NAME: &'static str = "echo";
    type Request = u64;
    type Response = u64;
}

type R<T = ()> = anyhow::Result<T>;

/// Any failure as an error naming what failed (Zenoh's errors are boxed, the port layer's are
/// typed; both print).
trait Ctx<T> {
    fn ctx(self, what: &str) -> R<T>;
}

impl<T, E: std::fmt::Display> Ctx<T> for Result<T, E> {
    fn ctx(self, what: &str) -> R<T> {
        self.map_err(|e| anyhow::anyhow!("{what}: {e}"))
    }
}

/// A lock whose holder panicked is still usable for these counters.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn echo_decl(name: &str, dir: PortDirection) -> ServiceDecl {
    let mut d = ServiceDecl::new(name, "Echo").method::<Echo>();
    d.direction = dir;
    d
}

fn conns() -> Vec<Connection> {
    let q = InputPolicy::Fifo { size: 4 };
    [
        Connection::data(("ping", "o64"), ("pong", "i64")),
        Connection::data(("pong", "o64"), ("ping", "i64")),
        Connection::event(("ping", "oev"), ("pong", "iev")),
        Connection::event(("pong", "oev"), ("ping", "iev")),
        Connection::data(("ping", "o1m"), ("pong", "i1m")),
        Connection::data(("pong", "o1m"), ("ping", "i1m")),
        Connection::service(("ping", "echo"), ("pong", "echo")),
    ]
    .into_iter()
    .map(|c| {
        let c = c.over(Transport::Zenoh);
        if c.kind == PortKind::Service {
            c
        } else {
            c.with_queue(q)
        }
    })
    .collect()
}

fn decl(name: &str, kind: PortKind, dir: PortDirection, payload: PayloadType) -> PortDecl {
    PortDecl {
        name: name.into(),
        kind,
        direction: dir,
        payload,
        policy: InputPolicy::Fifo { size: 4 },
        max_len: MILLION,
    }
}

fn zenoh_config(listen: Option<String>, connect: Option<String>) -> R<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let list = |e: Option<String>| e.map(|e| format!("[\"{e}\"]")).unwrap_or("[]".into());
    c.insert_json5("mode", "\"peer\"")
        .ctx("Zenoh configuration")?;
    c.insert_json5("listen/endpoints", &list(listen))
        .ctx("Zenoh configuration")?;
    c.insert_json5("connect/endpoints", &list(connect))
        .ctx("Zenoh configuration")?;
    c.insert_json5("scouting/multicast/enabled", "false")
        .ctx("Zenoh configuration")?;
    c.insert_json5("scouting/gossip/autoconnect", "[]")
        .ctx("Zenoh configuration")?;
    c.insert_json5(
        "transport/link/tx/queue/congestion_control/drop/max_wait_before_drop_fragments",
        "1000000",
    )
    .ctx("Zenoh configuration")?;
    Ok(c)
}

struct Flag(Mutex<u64>, Condvar);
impl WakeTarget for Flag {
    fn wake(&self) {
        *lock(&self.0) += 1;
        self.1.notify_all();
    }
}
impl Flag {
    fn wait_past(&self, seen: u64) -> u64 {
        let mut g = lock(&self.0);
        while *g <= seen {
            g = self
                .1
                .wait(g)
                .unwrap_or_else(std::sync::PoisonError::into_inner);
        }
        *g
    }
}

/// Both transports of one side: a raw Zenoh session and the port layer's.
struct Side {
    raw: zenoh::Session,
    ports: Arc<ZenohTransport>,
}

fn side(role: &str, addr: &str) -> R<Side> {
    let (raw_l, raw_c, ports_l, ports_c) = if role == "pong" {
        (
            Some(format!("tcp/{addr}:{RAW_PORT}")),
            None,
            vec![format!("tcp/{addr}:{PORTS_PORT}")],
            vec![],
        )
    } else {
        (
            None,
            Some(format!("tcp/{addr}:{RAW_PORT}")),
            vec![],
            vec![format!("tcp/{addr}:{PORTS_PORT}")],
        )
    };
    let raw = zenoh::open(zenoh_config(raw_l, raw_c)?)
        .wait()
        .ctx("raw Zenoh session")?;
    let ports = ZenohTransport::builder()
        .application("remote-pingpong")
        .node_name(role)
        .connections(conns())
        .listen(ports_l)
        .connect(ports_c)
        .create()
        .ctx("port-layer Zenoh transport")?;
    Ok(Side {
        raw,
        ports: Arc::new(ports),
    })
}

fn put_u64(p: &mut dyn RawPublisher, v: u64) -> R {
    let loan = p.loan(1).ctx("loan")?;
    // SAFETY: at least 8 writable bytes, aligned, ours alone.
    unsafe { loan.ptr.cast::<u64>().as_ptr().write(v) };
    p.send(loan, 1).ctx("send")
}

/// Polls `s` until a `u64` arrives (yielding the core between polls: on a small machine
/// Zenoh's own threads need it).
fn poll_u64(s: &mut dyn RawSubscriber) -> R<u64> {
    loop {
        if let Some(x) = s.receive().ctx("receive")? {
            // SAFETY: 8 readable bytes, aligned.
            let v = unsafe { x.ptr.cast::<u64>().as_ptr().read() };
            s.release(x);
            return Ok(v);
        }
        std::thread::yield_now();
    }
}

/// Copies a payload (perhaps in fragments) into `buf`, as the port layer does; its length.
fn copy_out(p: &ZBytes, buf: &mut [u8]) -> usize {
    let mut at = 0;
    for s in p.slices() {
        buf[at..at + s.len()].copy_from_slice(s);
        at += s.len();
    }
    at
}

/// A million `i32` of value `v`, written in place.
fn put_million(p: &mut dyn RawPublisher, v: i32) -> R {
    let loan = p.loan(MILLION).ctx("loan")?;
    // SAFETY: the loan holds MILLION writable, aligned i32, ours alone.
    let s = unsafe { std::slice::from_raw_parts_mut(loan.ptr.cast::<i32>().as_ptr(), MILLION) };
    s.fill(v);
    p.send(loan, MILLION).ctx("send")
}

// ------------------------------------------------------------------------------------------
// pong
// ------------------------------------------------------------------------------------------

type EventPorts = (Box<dyn RawSubscriber>, Box<dyn RawPublisher>);

/// Echoes events and answers calls inside its `Wake`; counts what it served.
#[derive(Default)]
struct Served {
    events: Mutex<Option<EventPorts>>,
    calls: Mutex<Option<Box<dyn RawServer>>>,
    done: Mutex<u64>,
    cv: Condvar,
}

impl WakeTarget for Served {
    fn wake(&self) {
        let mut n = 0;
        // A failure here is printed and the echo not counted: ping then times out and says so.
        if let Some((i, o)) = lock(&self.events).as_mut() {
            loop {
                match i.receive() {
                    Ok(Some(x)) => {
                        // SAFETY: 8 readable bytes, aligned.
                        let v = unsafe { x.ptr.cast::<u64>().as_ptr().read() };
                        i.release(x);
                        match put_u64(o.as_mut(), v) {
                            Ok(()) => n += 1,
                            Err(e) => eprintln!("pong: event echo: {e:#}"),
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        eprintln!("pong: event input: {e}");
                        break;
                    }
                }
            }
        }
        if let Some(server) = lock(&self.calls).as_mut() {
            loop {
                match server.receive() {
                    Ok(Some(r)) => {
                        // SAFETY: an 8-byte aligned u64 request.
                        let v = unsafe { r.ptr.cast::<u64>().as_ptr().read() };
                        match server.respond(r, &v.to_ne_bytes()) {
                            Ok(()) => n += 1,
                            Err(e) => eprintln!("pong: answer: {e}"),
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        eprintln!("pong: provided port: {e}");
                        break;
                    }
                }
            }
        }
        if n > 0 {
            *lock(&self.done) += n;
            self.cv.notify_all();
        }
    }
}

impl Served {
    /// Waits until `n` more were served than when the last wait ended.
    fn wait_for(&self, n: u64) {
        let mut g = lock(&self.done);
        while *g < n {
            g = self
                .cv
                .wait(g)
                .unwrap_or_else(std::sync::PoisonError::into_inner);
        }
        *g -= n;
    }
}

fn pong(addr: &str) -> R {
    let side = side("pong", addr)?;
    let raw = &side.raw;
    let p = side.ports.as_ref();
    let u64t = <u64 as PortPayload>::payload_type();
    let i32s = <[i32] as PortPayload>::payload_type();
    let mut o64 = p
        .open_publisher(
            "pong",
            &decl("o64", PortKind::Data, PortDirection::Output, u64t.clone()),
        )
        .ctx("opening a port")?;
    let mut i64 = p
        .open_subscriber(
            "pong",
            &decl("i64", PortKind::Data, PortDirection::Input, u64t.clone()),
            None,
        )
        .ctx("opening a port")?;
    // Events and calls are served where their `Wake` is called (the port service thread), as
    // the engine runs `on_event` and `on_request`.
    let events = Arc::new(Served::default());
    let iev = p
        .open_subscriber(
            "pong",
            &decl("iev", PortKind::Event, PortDirection::Input, u64t.clone()),
            Some(Wake(events.clone())),
        )
        .ctx("opening a port")?;
    let oev = p
        .open_publisher(
            "pong",
            &decl("oev", PortKind::Event, PortDirection::Output, u64t.clone()),
        )
        .ctx("opening a port")?;
    *lock(&events.events) = Some((iev, oev));
    let mut o1m = p
        .open_publisher(
            "pong",
            &decl("o1m", PortKind::Data, PortDirection::Output, i32s.clone()),
        )
        .ctx("opening a port")?;
    let mut i1m = p
        .open_subscriber(
            "pong",
            &decl("i1m", PortKind::Data, PortDirection::Input, i32s),
            None,
        )
        .ctx("opening a port")?;
    let calls = Arc::new(Served::default());
    let server = p
        .open_server(
            "pong",
            &echo_decl("echo", PortDirection::Provided),
            Wake(calls.clone()),
        )
        .ctx("opening a port")?;
    *lock(&calls.calls) = Some(server);
    let raw_pub64 = raw.declare_publisher("raw/pong64").wait().ctx("Zenoh")?;
    let raw_sub64 = raw.declare_subscriber("raw/ping64").wait().ctx("Zenoh")?;
    let raw_pubev = raw.declare_publisher("raw/pongev").wait().ctx("Zenoh")?;
    let raw_subev = raw.declare_subscriber("raw/pingev").wait().ctx("Zenoh")?;
    let raw_pub1m = raw.declare_publisher("raw/pong1m").wait().ctx("Zenoh")?;
    let raw_sub1m = raw.declare_subscriber("raw/ping1m").wait().ctx("Zenoh")?;
    let raw_q = raw.declare_queryable("raw/echo").wait().ctx("Zenoh")?;
    let ctl = raw.declare_subscriber("raw/ctl").wait().ctx("Zenoh")?;
    let ack = raw.declare_publisher("raw/ack").wait().ctx("Zenoh")?;
    println!("ready");
    let _ = std::io::stdout().flush();
    while let Ok(cmd) = ctl.recv() {
        let text = cmd
            .payload()
            .try_to_string()
            .unwrap_or_default()
            .to_string();
        let mut w = text.split_whitespace();
        let (case, n) = (
            w.next().unwrap_or("").to_string(),
            w.next().and_then(|x| x.parse::<u64>().ok()).unwrap_or(0),
        );
        ack.put(text.as_str()).wait().ctx("Zenoh")?;
        match case.as_str() {
            "quit" => break,
            "raw-u64" => {
                for _ in 0..n {
                    let s = loop {
                        if let Ok(Some(s)) = raw_sub64.try_recv() {
                            break s;
                        }
                        std::thread::yield_now();
                    };
                    raw_pub64
                        .put(s.payload().to_bytes().as_ref())
                        .wait()
                        .ctx("opening a port")?;
                }
            }
            "ports-u64" => {
                for _ in 0..n {
                    let v = poll_u64(i64.as_mut())?;
                    put_u64(o64.as_mut(), v)?;
                }
            }
            "raw-woken" => {
                for _ in 0..n {
                    let s = raw_subev.recv().ctx("raw event")?;
                    raw_pubev
                        .put(s.payload().to_bytes().as_ref())
                        .wait()
                        .ctx("opening a port")?;
                }
            }
            "ports-woken" => events.wait_for(n),
            "raw-call" => {
                for _ in 0..n {
                    let q = raw_q.recv().ctx("raw query")?;
                    let v = q
                        .payload()
                        .map(|p| p.to_bytes().to_vec())
                        .unwrap_or_default();
                    q.reply(q.key_expr().clone(), v).wait().ctx("Zenoh")?;
                }
            }
            "ports-call" => calls.wait_for(n),
            "raw-1m" => {
                let mut buf = vec![0u8; MILLION * 4];
                for _ in 0..n {
                    let s = loop {
                        if let Ok(Some(s)) = raw_sub1m.try_recv() {
                            break s;
                        }
                        std::thread::yield_now();
                    };
                    let len = copy_out(s.payload(), &mut buf);
                    raw_pub1m
                        .put(ZBytes::from(&buf[..len]))
                        .wait()
                        .ctx("Zenoh")?;
                }
            }
            "ports-1m" => {
                for _ in 0..n {
                    let x = loop {
                        if let Some(x) = i1m.receive().ctx("receive")? {
                            break x;
                        }
                        std::thread::yield_now();
                    };
                    let loan = o1m.loan(MILLION).ctx("loan")?;
                    // SAFETY: both buffers hold MILLION i32 (4 MB), distinct.
                    unsafe {
                        std::ptr::copy_nonoverlapping(x.ptr.as_ptr(), loan.ptr.as_ptr(), x.bytes)
                    };
                    i1m.release(x);
                    o1m.send(loan, MILLION).ctx("send")?;
                }
            }
            other => eprintln!("pong: unknown case {other}"),
        }
    }
    Ok(())
}

// ------------------------------------------------------------------------------------------
// ping
// ------------------------------------------------------------------------------------------

struct Figures {
    hist: Histogram<u64>,
    allocs: f64,
}

impl Figures {
    fn new() -> R<Figures> {
        Ok(Figures {
            hist: Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).ctx("histogram")?,
            allocs: 0.0,
        })
    }

    /// `warm` rounds, then `n` measured ones, numbered from `base`.
    fn measure(&mut self, base: u64, warm: u64, n: u64, round: &mut dyn FnMut(u64) -> R) -> R {
        for i in base..base + warm {
            round(i)?;
        }
        let a0 = ALLOCS.load(Ordering::Relaxed);
        for i in base + warm..base + warm + n {
            let t = Instant::now();
            round(i)?;
            self.hist.saturating_record(t.elapsed().as_nanos() as u64);
        }
        let total = self.allocs * (self.hist.len() - n) as f64;
        let added = (ALLOCS.load(Ordering::Relaxed) - a0) as f64;
        self.allocs = (total + added) / self.hist.len() as f64;
        Ok(())
    }
}

/// The `u64` an echo carried, checked against the one sent.
fn echoed(bytes: &[u8], sent: u64) -> R {
    let got = u64::from_ne_bytes(
        bytes
            .try_into()
            .map_err(|_| anyhow::anyhow!("an echo of {} bytes, not 8", bytes.len()))?,
    );
    anyhow::ensure!(got == sent, "sent {sent}, the echo carried {got}");
    Ok(())
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

fn ping(addr: &str, quick: bool, samples: Option<u64>) -> R {
    let side = side("ping", addr)?;
    let raw = &side.raw;
    let p = side.ports.clone();
    anyhow::ensure!(
        p.wait_for_peers(1, Duration::from_secs(60)),
        "the port layer did not reach pong within 60 s"
    );
    let u64t = <u64 as PortPayload>::payload_type();
    let i32s = <[i32] as PortPayload>::payload_type();
    let mut o64 = p
        .open_publisher(
            "ping",
            &decl("o64", PortKind::Data, PortDirection::Output, u64t.clone()),
        )
        .ctx("opening a port")?;
    let mut i64 = p
        .open_subscriber(
            "ping",
            &decl("i64", PortKind::Data, PortDirection::Input, u64t.clone()),
            None,
        )
        .ctx("opening a port")?;
    let mut oev = p
        .open_publisher(
            "ping",
            &decl("oev", PortKind::Event, PortDirection::Output, u64t.clone()),
        )
        .ctx("opening a port")?;
    let flag = Arc::new(Flag(Mutex::new(0), Condvar::new()));
    let mut iev = p
        .open_subscriber(
            "ping",
            &decl("iev", PortKind::Event, PortDirection::Input, u64t.clone()),
            Some(Wake(flag.clone())),
        )
        .ctx("opening a port")?;
    let mut seen = *lock(&flag.0);
    let mut o1m = p
        .open_publisher(
            "ping",
            &decl("o1m", PortKind::Data, PortDirection::Output, i32s.clone()),
        )
        .ctx("opening a port")?;
    let mut i1m = p
        .open_subscriber(
            "ping",
            &decl("i1m", PortKind::Data, PortDirection::Input, i32s),
            None,
        )
        .ctx("opening a port")?;
    let mut client = p
        .open_client("ping", &echo_decl("echo", PortDirection::Required))
        .ctx("opening a port")?;
    for (port, n) in [
        ("o64", 1),
        ("oev", 1),
        ("o1m", 1),
        ("i64", 1),
        ("iev", 1),
        ("i1m", 1),
    ] {
        anyhow::ensure!(
            p.wait_for_ports("ping", port, n, Duration::from_secs(60)),
            "ping.{port} does not see pong within 60 s"
        );
    }
    let raw_pub64 = raw.declare_publisher("raw/ping64").wait().ctx("Zenoh")?;
    let raw_sub64 = raw.declare_subscriber("raw/pong64").wait().ctx("Zenoh")?;
    let raw_pubev = raw.declare_publisher("raw/pingev").wait().ctx("Zenoh")?;
    let raw_subev = raw.declare_subscriber("raw/pongev").wait().ctx("Zenoh")?;
    let raw_pub1m = raw.declare_publisher("raw/ping1m").wait().ctx("Zenoh")?;
    let raw_sub1m = raw.declare_subscriber("raw/pong1m").wait().ctx("Zenoh")?;
    let raw_querier = raw.declare_querier("raw/echo").wait().ctx("Zenoh")?;
    let ctl = raw.declare_publisher("raw/ctl").wait().ctx("Zenoh")?;
    let ack = raw.declare_subscriber("raw/ack").wait().ctx("Zenoh")?;
    // The raw routes: wait until every raw publisher matches pong's subscriber.
    let until = Instant::now() + Duration::from_secs(60);
    for pb in [&raw_pub64, &raw_pubev, &raw_pub1m, &ctl] {
        while !pb.matching_status().wait().ctx("Zenoh")?.matching() {
            anyhow::ensure!(
                Instant::now() < until,
                "raw Zenoh does not reach pong within 60 s"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    let (warm, n, warm_big, n_big) = match (quick, samples) {
        (_, Some(s)) => (s / 10 + 1, s, s / 50 + 2, (s / 50).max(10)),
        (true, None) => (200, 2_000, 5, 30),
        (false, None) => (2_000, 20_000, 20, 300),
    };
    let start = |case: &str, k: u64| -> R {
        let msg = format!("{case} {k}");
        ctl.put(msg.as_str()).wait().ctx("Zenoh")?;
        let a = ack
            .recv_timeout(Duration::from_secs(60))
            .ctx("pong's acknowledgement")?
            .ok_or_else(|| anyhow::anyhow!("pong did not acknowledge '{msg}' within 60 s"))?;
        let got = a.payload().try_to_string().ctx("pong's acknowledgement")?;
        anyhow::ensure!(got == msg, "pong acknowledged '{got}', not '{msg}'");
        Ok(())
    };
    // Raw and port blocks alternate (BLOCKS of each), so that a drift of the machine's load
    // falls on both alike; each block starts with its share of the warm-up.
    const BLOCKS: u64 = 10;
    let pair = |case: &str,
                warm: u64,
                n: u64,
                raw: &mut dyn FnMut(u64) -> R,
                port: &mut dyn FnMut(u64) -> R|
     -> R<(Figures, Figures)> {
        let mut r = Figures::new()?;
        let mut q = Figures::new()?;
        let (w, k) = (warm.div_ceil(BLOCKS), n.div_ceil(BLOCKS));
        for b in 0..BLOCKS {
            let base = b * (w + k);
            start(&format!("raw-{case}"), w + k)?;
            r.measure(base, w, k, raw)?;
            start(&format!("ports-{case}"), w + k)?;
            q.measure(base, w, k, port)?;
        }
        Ok((r, q))
    };
    let mut rows: Vec<(&str, Figures, Figures)> = Vec::new();

    let (r, q) = pair(
        "u64",
        warm,
        n,
        &mut |i| {
            raw_pub64.put(i.to_ne_bytes()).wait().ctx("Zenoh")?;
            let s = loop {
                if let Ok(Some(s)) = raw_sub64.try_recv() {
                    break s;
                }
                std::thread::yield_now();
            };
            echoed(s.payload().to_bytes().as_ref(), i)
        },
        &mut |i| {
            put_u64(o64.as_mut(), i)?;
            echoed(&poll_u64(i64.as_mut())?.to_ne_bytes(), i)
        },
    )?;
    rows.push(("u64, both poll", r, q));

    let (r, q) = pair(
        "woken",
        warm,
        n,
        &mut |i| {
            raw_pubev.put(i.to_ne_bytes()).wait().ctx("Zenoh")?;
            let s = raw_subev.recv().ctx("raw event")?;
            echoed(s.payload().to_bytes().as_ref(), i)
        },
        &mut |i| {
            put_u64(oev.as_mut(), i)?;
            let v = loop {
                if let Some(x) = iev.receive().ctx("receive")? {
                    // SAFETY: 8 readable bytes, aligned.
                    let v = unsafe { x.ptr.cast::<u64>().as_ptr().read() };
                    iev.release(x);
                    break v;
                }
                seen = flag.wait_past(seen);
            };
            echoed(&v.to_ne_bytes(), i)
        },
    )?;
    rows.push(("u64, both woken", r, q));

    let (r, q) = pair(
        "call",
        warm,
        n,
        &mut |i| {
            let r = raw_querier
                .get()
                .payload(i.to_ne_bytes())
                .wait()
                .ctx("Zenoh")?;
            let reply = r.recv().ctx("raw reply")?;
            let sample = reply
                .result()
                .map_err(|e| anyhow::anyhow!("raw reply: an error reply {e:?}"))?;
            echoed(sample.payload().to_bytes().as_ref(), i)
        },
        &mut |i| {
            let loan = client.loan_request(0, 1).ctx("loan")?;
            // SAFETY: at least 8 writable, aligned bytes.
            unsafe { loan.ptr.cast::<u64>().as_ptr().write(i) };
            let id = client.send_request(loan, 1).ctx("call")?;
            let mut out = [0u8; 8];
            client
                .wait_response(id, &mut out, Duration::from_secs(30))
                .ctx("answer")?;
            echoed(&out, i)
        },
    )?;
    rows.push(("call of one u64", r, q));

    let mut v = vec![0i32; MILLION];
    let mut rx = vec![0u8; MILLION * 4];
    let (r, q) = pair(
        "1m",
        warm_big,
        n_big,
        &mut |i| {
            v.fill(i as i32);
            // SAFETY: a Vec<i32> is MILLION × 4 initialised bytes.
            let bytes = unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<u8>(), MILLION * 4) };
            raw_pub1m.put(ZBytes::from(bytes)).wait().ctx("Zenoh")?;
            let s = loop {
                if let Ok(Some(s)) = raw_sub1m.try_recv() {
                    break s;
                }
                std::thread::yield_now();
            };
            let len = copy_out(s.payload(), &mut rx);
            let b = &rx[..len];
            anyhow::ensure!(
                b.len() == MILLION * 4,
                "a raw echo of {} bytes, not {}",
                b.len(),
                MILLION * 4
            );
            let (first, last) = (&b[..4], &b[b.len() - 4..]);
            anyhow::ensure!(
                first == last && first == (i as i32).to_ne_bytes(),
                "the raw echo of round {i} carried {first:?} … {last:?}"
            );
            Ok(())
        },
        &mut |i| {
            put_million(o1m.as_mut(), i as i32)?;
            let x = loop {
                if let Some(x) = i1m.receive().ctx("receive")? {
                    break x;
                }
                std::thread::yield_now();
            };
            let bytes = x.bytes;
            let ends = (bytes == MILLION * 4).then(|| {
                // SAFETY: MILLION aligned i32 until release.
                let s =
                    unsafe { std::slice::from_raw_parts(x.ptr.cast::<i32>().as_ptr(), MILLION) };
                (s[0], s[MILLION - 1])
            });
            i1m.release(x);
            match ends {
                None => anyhow::bail!("an echo of {bytes} bytes, not {}", MILLION * 4),
                Some(e) if e != (i as i32, i as i32) => {
                    anyhow::bail!("the echo of round {i} carried {e:?}")
                }
                Some(_) => Ok(()),
            }
        },
    )?;
    rows.push(("1M i32, both poll", r, q));
    start("quit", 0)?;

    let dropped = [i64.counters(), iev.counters(), i1m.counters()]
        .iter()
        .map(|c| c.snapshot().dropped)
        .sum::<u64>();
    println!(
        "remote round trip between network namespaces over a veth pair (Zenoh 1.x over TCP, features {}); \
         {n} round trips ({n_big} for 1M i32) after {warm} ({warm_big}) of warm-up; \
         samples lost on the port layer: {dropped}",
        zenoh::FEATURES.trim()
    );
    println!(
        "{:<20} {:>10} {:>10} {:>10}   {:>10} {:>10} {:>10}   {:>7} {:>7}   {:>8} {:>8}",
        "case",
        "raw p50",
        "raw p99",
        "raw max",
        "port p50",
        "port p99",
        "port max",
        "p50 ×",
        "p99 ×",
        "raw a/rt",
        "port a/rt"
    );
    for (name, r, q) in &rows {
        let (r50, r99, rmax) = (
            r.hist.value_at_quantile(0.5),
            r.hist.value_at_quantile(0.99),
            r.hist.max(),
        );
        let (p50, p99, pmax) = (
            q.hist.value_at_quantile(0.5),
            q.hist.value_at_quantile(0.99),
            q.hist.max(),
        );
        println!(
            "{:<20} {:>8.1}µs {:>8.1}µs {:>8.1}µs   {:>8.1}µs {:>8.1}µs {:>8.1}µs   {:>7.2} {:>7.2}   {:>8.1} {:>8.1}",
            name,
            us(r50),
            us(r99),
            us(rmax),
            us(p50),
            us(p99),
            us(pmax),
            p50 as f64 / r50 as f64,
            p99 as f64 / r99 as f64,
            r.allocs,
            q.allocs
        );
    }
    println!(
        "(× = port layer ÷ raw Zenoh; a/rt = allocations per round trip in the ping process, \
         every thread)"
    );
    Ok(())
}

// ------------------------------------------------------------------------------------------
// The parent: network namespaces, then ping and pong in them
// ------------------------------------------------------------------------------------------

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

struct Namespaces(String, String);

impl Drop for Namespaces {
    fn drop(&mut self) {
        let _ = ip(&["netns", "del", &self.0]);
        let _ = ip(&["netns", "del", &self.1]);
    }
}

fn namespaces() -> Result<Namespaces, String> {
    let tag = std::process::id() % 100_000;
    let ns = Namespaces(format!("rpp{tag}a"), format!("rpp{tag}b"));
    let (va, vb) = (format!("rpp{tag}va"), format!("rpp{tag}vb"));
    ip(&["netns", "add", &ns.0])?;
    ip(&["netns", "add", &ns.1])?;
    ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])?;
    for (v, n, a) in [(&va, &ns.0, "10.77.0.1/24"), (&vb, &ns.1, "10.77.0.2/24")] {
        ip(&["link", "set", v, "netns", n])?;
        ip(&["-n", n, "addr", "add", a, "dev", v])?;
        ip(&["-n", n, "link", "set", v, "up"])?;
        ip(&["-n", n, "link", "set", "lo", "up"])?;
    }
    Ok(ns)
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("remote_pingpong: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> R<std::process::ExitCode> {
    use std::process::ExitCode;
    let args: Vec<String> = std::env::args().skip(1).collect();
    let opt = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let quick = args.iter().any(|a| a == "--quick");
    let samples = match opt("--samples") {
        None => None,
        Some(s) => Some(
            s.parse()
                .map_err(|_| anyhow::anyhow!("--samples {s}: not a number"))?,
        ),
    };
    let addr = opt("--addr").unwrap_or("10.77.0.2".into());
    match args.first().map(String::as_str) {
        Some("pong") => return pong(&addr).map(|()| ExitCode::SUCCESS),
        Some("ping") => return ping(&addr, quick, samples).map(|()| ExitCode::SUCCESS),
        _ => {}
    }
    let ns = namespaces()
        .map_err(|e| anyhow::anyhow!("cannot create network namespaces (run as root): {e}"))?;
    let exe = std::env::current_exe().ctx("the path of this program")?;
    let mut pong = Command::new("ip")
        .args(["netns", "exec", &ns.1])
        .arg(&exe)
        .args(["pong", "--addr", "10.77.0.2"])
        .stdout(Stdio::piped())
        .spawn()
        .ctx("starting pong (ip netns exec)")?;
    let mut line = String::new();
    let stdout = pong
        .stdout
        .take()
        .ok_or_else(|| anyhow::anyhow!("pong has no stdout"))?;
    BufReader::new(stdout)
        .read_line(&mut line)
        .ctx("reading pong's first line")?;
    if line.trim() != "ready" {
        let _ = pong.kill();
        let _ = pong.wait();
        anyhow::bail!("pong did not start (it printed {:?})", line.trim());
    }
    let mut ping_args = vec!["ping".to_string(), "--addr".into(), "10.77.0.2".into()];
    ping_args.extend(args.iter().cloned());
    let status = Command::new("ip")
        .args(["netns", "exec", &ns.0])
        .arg(&exe)
        .args(&ping_args)
        .status()
        .ctx("starting ping (ip netns exec)")?;
    let _ = pong.wait();
    drop(ns);
    Ok(match status.code() {
        Some(0) => ExitCode::SUCCESS,
        _ => ExitCode::FAILURE,
    })
}
