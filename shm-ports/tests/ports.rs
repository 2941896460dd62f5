//! Integration tests of the iceoryx2 transport.
//!
//! * `conformance`: a suite generic over [`Backend`] (how to make a `PortProvider` for a
//!   namespace and a connection table), run against the iceoryx2 backend in one process with one
//!   transport per "process role".
//! * `processes`: every port kind × topology between real processes (the `port-peer` binary),
//!   FIFO/LIFO/LAST semantics with exact loss counts, type mismatches, SIGKILL and restart of a
//!   publisher, a subscriber and a provider, and two containers in two processes.
//! * `hot_path`: a counting allocator proves loan/send/receive/release allocate nothing.
//!
//! Every test uses its own namespace and removes it at the end; waits are generous and nothing
//! asserts a duration.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use rt_executor::port::{
    InputPolicy, PayloadType, PortCountersSnapshot, PortDecl, PortDirection, PortKind,
    PortOpenError, PortPayload, PortProvider, RawPublisher, RawSubscriber, ServiceDecl,
    ServiceMethod, Wake, WakeTarget,
};
use shm_ports::{Connection, ShmTransport, Transport, ZenohTransport, remove_namespace, shm_usage};

// ------------------------------------------------------------------------------------------
// Counting allocator (per thread, only while armed)
// ------------------------------------------------------------------------------------------

struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

/// Counting on every thread (for the Zenoh measurements): armed, and the count.
static EVERY_THREAD: (std::sync::atomic::AtomicBool, AtomicU64) =
    (std::sync::atomic::AtomicBool::new(false), AtomicU64::new(0));

// SAFETY: forwards to the system allocator; the counters are const-initialised thread locals
// without destructors (touching them never allocates) and plain atomics.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCS.with(|c| c.set(c.get() + 1));
        }
        if EVERY_THREAD.0.load(Ordering::Relaxed) {
            EVERY_THREAD.1.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCS.with(|c| c.set(c.get() + 1));
        }
        if EVERY_THREAD.0.load(Ordering::Relaxed) {
            EVERY_THREAD.1.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Allocations made by the current thread while running `f`.
fn count_allocs(f: impl FnOnce()) -> u64 {
    ALLOCS.with(|c| c.set(0));
    ARMED.with(|a| a.set(true));
    f();
    ARMED.with(|a| a.set(false));
    ALLOCS.with(|c| c.get())
}

/// Allocations made by every thread of the process while running `f` (other tests running at
/// the same time add theirs: the figure is an upper bound).
fn count_allocs_everywhere(f: impl FnOnce()) -> u64 {
    let before = EVERY_THREAD.1.load(Ordering::Relaxed);
    EVERY_THREAD.0.store(true, Ordering::Relaxed);
    f();
    EVERY_THREAD.0.store(false, Ordering::Relaxed);
    EVERY_THREAD.1.load(Ordering::Relaxed) - before
}

// ------------------------------------------------------------------------------------------
// Helpers
// ------------------------------------------------------------------------------------------

/// A namespace unique to this test run and test, removed when dropped.
struct Ns(String);

impl Ns {
    fn new(tag: &str) -> Ns {
        static N: AtomicU64 = AtomicU64::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let tag: String = tag
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .take(16)
            .collect();
        Ns(format!("t{}-{n}-{tag}", std::process::id()))
    }
}

impl Drop for Ns {
    fn drop(&mut self) {
        let _ = remove_namespace(&self.0);
    }
}

const REPLY_WAIT: Duration = Duration::from_secs(60);

/// A `port-peer` process.
struct Peer {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<String>,
}

impl Peer {
    fn try_spawn(ns: &Ns, args: &[String]) -> Result<Peer, String> {
        Peer::try_spawn_with(Command::new(env!("CARGO_BIN_EXE_port-peer")), ns, args)
    }

    /// Spawns `cmd` (`port-peer`, or a command that runs it, such as `ip netns exec`).
    fn try_spawn_with(mut cmd: Command, ns: &Ns, args: &[String]) -> Result<Peer, String> {
        let mut child = cmd
            .arg("--ns")
            .arg(&ns.0)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| format!("spawn: {e}"))?;
        let stdin = child.stdin.take().ok_or("no stdin")?;
        let stdout = child.stdout.take().ok_or("no stdout")?;
        let (tx, lines) = channel();
        std::thread::spawn(move || {
            for l in BufReader::new(stdout).lines() {
                let Ok(l) = l else { break };
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        let mut p = Peer {
            child,
            stdin,
            lines,
        };
        match p.next_line() {
            Some(l) if l == "ready" => Ok(p),
            Some(l) => Err(l),
            None => Err("the peer ended without a word".into()),
        }
    }

    fn spawn(ns: &Ns, args: &[String]) -> Peer {
        match Peer::try_spawn(ns, args) {
            Ok(p) => p,
            Err(e) => panic!("peer {args:?} failed to start: {e}"),
        }
    }

    fn next_line(&mut self) -> Option<String> {
        match self.lines.recv_timeout(REPLY_WAIT) {
            Ok(l) => Some(l),
            Err(RecvTimeoutError::Timeout) => panic!("peer did not answer within {REPLY_WAIT:?}"),
            Err(RecvTimeoutError::Disconnected) => None,
        }
    }

    fn cmd(&mut self, line: &str) -> String {
        writeln!(self.stdin, "{line}").expect("peer stdin");
        self.stdin.flush().expect("peer stdin");
        let r = self
            .next_line()
            .unwrap_or_else(|| panic!("peer died on '{line}'"));
        assert!(!r.starts_with("error"), "peer answered '{r}' to '{line}'");
        r
    }

    fn kill(&mut self) {
        let _ = self.child.kill(); // SIGKILL
        let _ = self.child.wait();
    }

    fn quit(mut self) {
        let _ = writeln!(self.stdin, "quit");
        let _ = self.stdin.flush();
        let _ = self.child.wait();
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.kill();
        }
    }
}

fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

fn field(reply: &str, key: &str) -> u64 {
    reply
        .split_whitespace()
        .find_map(|w| w.strip_prefix(&format!("{key}=")))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no {key}= in '{reply}'"))
}

fn values(reply: &str) -> Vec<u64> {
    reply
        .split_whitespace()
        .find_map(|w| w.strip_prefix("values="))
        .map(|v| {
            v.split(',')
                .filter(|s| !s.is_empty())
                .map(|s| s.parse().unwrap())
                .collect()
        })
        .unwrap_or_default()
}

fn seq(a: u64, b: u64) -> Vec<u64> {
    (a..b).collect()
}

// ------------------------------------------------------------------------------------------
// Conformance suite, generic over the backend
// ------------------------------------------------------------------------------------------

/// A port backend under test: makes a provider (one per simulated process) for a namespace.
trait Backend {
    type P: PortProvider + 'static;

    fn provider(ns: &str, connections: &[Connection]) -> Arc<Self::P>;

    /// Waits until `component.port` of `p` sees `n` connected ports (Zenoh learns of them over
    /// the network; iceoryx2 connects when the port opens).
    fn wait_ports(_p: &Self::P, _component: &str, _port: &str, _n: usize) {}

    /// Waits until `p` sees the port `component.port` of another process.
    fn wait_remote(_p: &Self::P, _component: &str, _port: &str) {}

    /// Waits until the input's counters satisfy `done` (Zenoh delivers after `send` returns;
    /// iceoryx2 delivers before, so there is nothing to wait for).
    fn settle(_input: &dyn RawSubscriber, _done: &dyn Fn(&PortCountersSnapshot) -> bool) {}
}

struct Iceoryx;

impl Backend for Iceoryx {
    type P = ShmTransport;

    fn provider(ns: &str, connections: &[Connection]) -> Arc<ShmTransport> {
        Arc::new(
            ShmTransport::builder()
                .namespace(ns)
                .connections(connections.iter().cloned())
                .create()
                .expect("transport"),
        )
    }
}

fn decl(
    name: &str,
    kind: PortKind,
    dir: PortDirection,
    payload: PayloadType,
    policy: InputPolicy,
) -> PortDecl {
    PortDecl {
        name: name.into(),
        kind,
        direction: dir,
        payload,
        policy,
        max_len: 1,
    }
}

fn out_u64(name: &str) -> PortDecl {
    decl(
        name,
        PortKind::Data,
        PortDirection::Output,
        <u64 as PortPayload>::payload_type(),
        InputPolicy::default(),
    )
}

fn in_u64(name: &str, policy: InputPolicy) -> PortDecl {
    decl(
        name,
        PortKind::Data,
        PortDirection::Input,
        <u64 as PortPayload>::payload_type(),
        policy,
    )
}

fn send_u64(p: &mut dyn RawPublisher, v: u64) {
    let loan = p.loan(1).expect("loan");
    // SAFETY: the loan holds at least 8 bytes, 64-byte aligned, ours alone.
    unsafe { loan.ptr.cast::<u64>().as_ptr().write(v) };
    p.send(loan, 1).expect("send");
}

fn recv_all(s: &mut dyn RawSubscriber) -> Vec<u64> {
    let mut v = Vec::new();
    while let Some(x) = s.receive().expect("receive") {
        assert_eq!(x.bytes, 8);
        assert_eq!(
            x.ptr.as_ptr() as usize % 64,
            0,
            "payloads are 64-byte aligned"
        );
        // SAFETY: 8 readable bytes, aligned.
        v.push(unsafe { x.ptr.cast::<u64>().as_ptr().read() });
        s.release(x);
    }
    v
}

struct Flag(Mutex<u64>, Condvar);
impl WakeTarget for Flag {
    fn wake(&self) {
        *self.0.lock().unwrap() += 1;
        self.1.notify_all();
    }
}
impl Flag {
    fn wait_for(&self, at_least: u64) -> u64 {
        let until = Instant::now() + REPLY_WAIT;
        let mut g = self.0.lock().unwrap();
        while *g < at_least && Instant::now() < until {
            g = self
                .1
                .wait_timeout(g, Duration::from_millis(100))
                .unwrap()
                .0;
        }
        *g
    }
}

fn conformance_fifo_lifo_last<B: Backend>() {
    let ns = Ns::new("conf-pol");
    let conns = [
        Connection::data(("a", "out"), ("f", "in")).with_queue(InputPolicy::Fifo { size: 4 }),
        Connection::data(("a", "out"), ("l", "in")).with_queue(InputPolicy::Lifo { size: 3 }),
        Connection::data(("a", "out"), ("s", "in")).with_queue(InputPolicy::Last),
    ];
    let pa = B::provider(&ns.0, &conns);
    let pb = B::provider(&ns.0, &conns);
    let mut out = pa.open_publisher("a", &out_u64("out")).unwrap();
    let mut fifo = pb
        .open_subscriber("f", &in_u64("in", InputPolicy::Fifo { size: 4 }), None)
        .unwrap();
    let mut lifo = pb
        .open_subscriber("l", &in_u64("in", InputPolicy::Lifo { size: 3 }), None)
        .unwrap();
    let mut last = pb
        .open_subscriber("s", &in_u64("in", InputPolicy::Last), None)
        .unwrap();
    B::wait_ports(&pa, "a", "out", 3);
    for v in 0..10 {
        send_u64(out.as_mut(), v);
    }
    // Everything has arrived when each input has counted what its policy drops.
    B::settle(fifo.as_ref(), &|c| c.dropped == 6);
    B::settle(lifo.as_ref(), &|c| c.dropped == 7);
    B::settle(last.as_ref(), &|c| c.overwritten == 9);
    assert_eq!(recv_all(fifo.as_mut()), vec![6, 7, 8, 9]);
    assert_eq!(fifo.counters().snapshot().dropped, 6);
    assert_eq!(recv_all(lifo.as_mut()), vec![9, 8, 7]);
    assert_eq!(lifo.counters().snapshot().dropped, 7);
    assert_eq!(recv_all(last.as_mut()), vec![9]);
    let s = last.counters().snapshot();
    assert_eq!((s.overwritten, s.dropped, s.received), (9, 0, 1));
    send_u64(out.as_mut(), 10);
    B::settle(last.as_ref(), &|c| c.received == 1 && c.overwritten == 9);
    let until = Instant::now() + REPLY_WAIT;
    let mut got = recv_all(last.as_mut());
    while got.is_empty() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(2));
        got = recv_all(last.as_mut());
    }
    assert_eq!(got, vec![10]);
    assert_eq!(out.counters().snapshot().sent, 11);
}

fn conformance_event_wakes<B: Backend>() {
    let ns = Ns::new("conf-ev");
    let conns = [Connection::event(("a", "ev"), ("b", "ev"))];
    let pa = B::provider(&ns.0, &conns);
    let pb = B::provider(&ns.0, &conns);
    let ty = <u64 as PortPayload>::payload_type();
    let mut out = pa
        .open_publisher(
            "a",
            &decl(
                "ev",
                PortKind::Event,
                PortDirection::Output,
                ty.clone(),
                InputPolicy::default(),
            ),
        )
        .unwrap();
    let flag = Arc::new(Flag(Mutex::new(0), Condvar::new()));
    let mut input = pb
        .open_subscriber(
            "b",
            &decl(
                "ev",
                PortKind::Event,
                PortDirection::Input,
                ty,
                InputPolicy::Fifo { size: 8 },
            ),
            Some(Wake(flag.clone())),
        )
        .unwrap();
    B::wait_ports(&pa, "a", "ev", 1);
    // A woken input is woken once when it is attached, and again when something arrives.
    let attached = flag.wait_for(1);
    send_u64(out.as_mut(), 42);
    assert!(
        flag.wait_for(attached + 1) > attached,
        "the port service thread woke the input"
    );
    assert_eq!(recv_all(input.as_mut()), vec![42]);
}

fn conformance_type_mismatch<B: Backend>() {
    let ns = Ns::new("conf-type");
    let conns = [Connection::data(("cam", "img"), ("view", "img"))];
    let pa = B::provider(&ns.0, &conns);
    let pb = B::provider(&ns.0, &conns);
    let _out = pa.open_publisher("cam", &out_u64("img")).unwrap();
    B::wait_remote(&pb, "cam", "img");
    let wrong = decl(
        "img",
        PortKind::Data,
        PortDirection::Input,
        <[f32] as PortPayload>::payload_type(),
        InputPolicy::default(),
    );
    let err = match pb.open_subscriber("view", &wrong, None) {
        Err(e) => e,
        Ok(_) => panic!("a u64 output connected to a [f32] input"),
    };
    assert!(matches!(err, PortOpenError::Incompatible { .. }), "{err:?}");
    let text = err.to_string();
    for part in ["cam.img", "u64", "view.img", "[f32]"] {
        assert!(text.contains(part), "'{text}' lacks {part}");
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug)]
struct AddReq {
    a: u64,
    b: u64,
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

fn calc(name: &str, dir: PortDirection) -> ServiceDecl {
    let mut d = ServiceDecl::new(name, "Calc")
        .method::<Add>()
        .method::<Slow>()
        .method::<Fail>();
    d.direction = dir;
    d
}

fn conformance_service_round_trip<B: Backend>() {
    let ns = Ns::new("conf-svc");
    let conns = [Connection::service(("cli", "calc"), ("srv", "calc"))];
    let pa = B::provider(&ns.0, &conns);
    let pb = B::provider(&ns.0, &conns);
    let flag = Arc::new(Flag(Mutex::new(0), Condvar::new()));
    let mut server = pa
        .open_server(
            "srv",
            &calc("calc", PortDirection::Provided),
            Wake(flag.clone()),
        )
        .unwrap();
    let mut client = pb
        .open_client("cli", &calc("calc", PortDirection::Required))
        .unwrap();
    let until = Instant::now() + REPLY_WAIT;
    while !client.is_connected() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(client.is_connected());
    let loan = client.loan_request(0, 1).unwrap();
    // SAFETY: at least 16 writable bytes, aligned for AddReq.
    unsafe {
        loan.ptr
            .cast::<AddReq>()
            .as_ptr()
            .write(AddReq { a: 2, b: 40 })
    };
    let call = client.send_request(loan, 1).unwrap();
    let mut out = [0u8; 8];
    assert_eq!(client.poll_response(call, &mut out).unwrap(), None);
    assert!(flag.wait_for(1) >= 1, "the request woke the provider");
    let until = Instant::now() + REPLY_WAIT;
    let req = loop {
        if let Some(r) = server.receive().unwrap() {
            break r;
        }
        assert!(Instant::now() < until, "no request arrived");
        std::thread::sleep(Duration::from_millis(1));
    };
    assert_eq!(req.method, 0);
    // SAFETY: the request holds an AddReq.
    let r = unsafe { req.ptr.cast::<AddReq>().as_ptr().read() };
    server.respond(req, &(r.a + r.b).to_ne_bytes()).unwrap();
    let n = client.wait_response(call, &mut out, REPLY_WAIT).unwrap();
    assert_eq!((n, u64::from_ne_bytes(out)), (8, 42));
    // A rejected call fails at the caller.
    let loan = client.loan_request(2, 1).unwrap();
    let call = client.send_request(loan, 1).unwrap();
    let until = Instant::now() + REPLY_WAIT;
    loop {
        if let Some(req) = server.receive().unwrap() {
            server.reject(req);
            break;
        }
        assert!(Instant::now() < until, "no request arrived");
        std::thread::yield_now();
    }
    assert_eq!(
        client.wait_response(call, &mut out, REPLY_WAIT),
        Err(rt_executor::port::PortCallError::Failed)
    );
}

/// Zenoh in one process: the first transport of a namespace listens on a free loopback port,
/// the later ones connect to it (and wait until they are connected).
struct Zenoh;

impl Backend for Zenoh {
    type P = ZenohTransport;

    fn provider(ns: &str, connections: &[Connection]) -> Arc<ZenohTransport> {
        static PORTS: Mutex<Vec<(String, u16)>> = Mutex::new(Vec::new());
        let conns: Vec<Connection> = connections
            .iter()
            .cloned()
            .map(|c| c.over(Transport::Zenoh))
            .collect();
        let b = ZenohTransport::builder().application(ns).connections(conns);
        let known = PORTS
            .lock()
            .unwrap()
            .iter()
            .find(|(n, _)| n == ns)
            .map(|(_, p)| *p);
        match known {
            None => {
                // Another process may take the free port before Zenoh binds it: try others.
                let mut last = None;
                for _ in 0..5 {
                    let port = free_port();
                    match b.clone().listen([format!("tcp/127.0.0.1:{port}")]).create() {
                        Ok(t) => {
                            PORTS.lock().unwrap().push((ns.to_string(), port));
                            return Arc::new(t);
                        }
                        Err(e) => last = Some(e),
                    }
                }
                panic!("no Zenoh transport could listen: {last:?}")
            }
            Some(port) => {
                let t = b
                    .connect([format!("tcp/127.0.0.1:{port}")])
                    .create()
                    .expect("zenoh transport");
                assert!(
                    t.wait_for_peers(1, REPLY_WAIT),
                    "the transports never connected"
                );
                Arc::new(t)
            }
        }
    }

    fn wait_ports(p: &ZenohTransport, component: &str, port: &str, n: usize) {
        assert!(
            p.wait_for_ports(component, port, n, REPLY_WAIT),
            "{component}.{port} never saw its {n} peers"
        );
    }

    fn wait_remote(p: &ZenohTransport, component: &str, port: &str) {
        assert!(
            p.wait_for_remote_port(component, port, REPLY_WAIT),
            "{component}.{port} never became visible"
        );
    }

    fn settle(input: &dyn RawSubscriber, done: &dyn Fn(&PortCountersSnapshot) -> bool) {
        let until = Instant::now() + REPLY_WAIT;
        while !done(&input.counters().snapshot()) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

/// A TCP port of the loopback that nobody uses right now.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

#[test]
fn conformance_zenoh_policies() {
    conformance_fifo_lifo_last::<Zenoh>();
}

#[test]
fn conformance_zenoh_events() {
    conformance_event_wakes::<Zenoh>();
}

#[test]
fn conformance_zenoh_type_mismatch() {
    conformance_type_mismatch::<Zenoh>();
}

#[test]
fn conformance_zenoh_services() {
    conformance_service_round_trip::<Zenoh>();
}

#[test]
fn conformance_iceoryx_policies() {
    conformance_fifo_lifo_last::<Iceoryx>();
}

#[test]
fn conformance_iceoryx_events() {
    conformance_event_wakes::<Iceoryx>();
}

#[test]
fn conformance_iceoryx_type_mismatch() {
    conformance_type_mismatch::<Iceoryx>();
}

#[test]
fn conformance_iceoryx_services() {
    conformance_service_round_trip::<Iceoryx>();
}

// ------------------------------------------------------------------------------------------
// Hot path: no allocation
// ------------------------------------------------------------------------------------------

#[test]
fn hot_path_allocates_nothing_u64_and_4mb() {
    let ns = Ns::new("alloc");
    let conns = [
        Connection::data(("a", "small"), ("b", "small")),
        Connection::data(("a", "big"), ("b", "big")).with_queue(InputPolicy::Fifo { size: 1 }),
    ];
    let p = Iceoryx::provider(&ns.0, &conns);
    let mut small = p.open_publisher("a", &out_u64("small")).unwrap();
    let mut small_in = p
        .open_subscriber("b", &in_u64("small", InputPolicy::Fifo { size: 4 }), None)
        .unwrap();
    const BIG: usize = 4 << 20;
    let mut big_decl = decl(
        "big",
        PortKind::Data,
        PortDirection::Output,
        <[u8] as PortPayload>::payload_type(),
        InputPolicy::default(),
    );
    big_decl.max_len = BIG;
    let mut big = p.open_publisher("a", &big_decl).unwrap();
    big_decl.direction = PortDirection::Input;
    let mut big_in = p.open_subscriber("b", &big_decl, None).unwrap();

    let mut small_cycle = |i: u64| {
        send_u64(small.as_mut(), i);
        let s = small_in.receive().unwrap().unwrap();
        // SAFETY: 8 readable bytes.
        assert_eq!(unsafe { s.ptr.cast::<u64>().as_ptr().read() }, i);
        small_in.release(s);
    };
    for i in 0..1000 {
        small_cycle(i);
    }
    let n = count_allocs(|| {
        for i in 1000..11_000 {
            small_cycle(i);
        }
    });
    assert_eq!(
        n, 0,
        "u64 loan/send/receive/release allocated {n} times in 10,000 cycles"
    );

    let mut big_cycle = |i: u64| {
        let loan = big.loan(BIG).unwrap();
        assert_eq!(loan.ptr.as_ptr() as usize % 64, 0);
        // SAFETY: the loan holds BIG writable bytes.
        unsafe {
            loan.ptr.cast::<u64>().as_ptr().write(i);
            loan.ptr
                .as_ptr()
                .add(BIG - 8)
                .cast::<u64>()
                .write_unaligned(i);
        }
        big.send(loan, BIG).unwrap();
        let s = big_in.receive().unwrap().unwrap();
        assert_eq!(s.bytes, BIG);
        // SAFETY: BIG readable bytes.
        unsafe {
            assert_eq!(s.ptr.cast::<u64>().as_ptr().read(), i);
            assert_eq!(
                s.ptr.as_ptr().add(BIG - 8).cast::<u64>().read_unaligned(),
                i
            );
        }
        big_in.release(s);
    };
    for i in 0..1000 {
        big_cycle(i);
    }
    let n = count_allocs(|| {
        for i in 1000..11_000 {
            big_cycle(i);
        }
    });
    assert_eq!(
        n, 0,
        "4 MB loan/send/receive/release allocated {n} times in 10,000 cycles"
    );
    let n = count_allocs(|| {
        for _ in 0..10_000 {
            assert!(small_in.receive().unwrap().is_none());
        }
    });
    assert_eq!(n, 0, "polling an empty input allocated");
}

/// What the Zenoh ports allocate: a receive and a release allocate nothing on the reader's
/// thread (they copy into the input's buffer); a send allocates, and Zenoh allocates on its own
/// threads for every message. The figures are printed (see the README).
#[test]
fn zenoh_receive_allocates_nothing_on_the_readers_thread_and_sends_are_counted() {
    let ns = Ns::new("zalloc");
    let conns = [
        Connection::data(("a", "small"), ("b", "small")),
        Connection::data(("a", "big"), ("b", "big")).with_queue(InputPolicy::Fifo { size: 2 }),
    ];
    let pa = Zenoh::provider(&ns.0, &conns);
    let pb = Zenoh::provider(&ns.0, &conns);
    let mut small = pa.open_publisher("a", &out_u64("small")).unwrap();
    let mut small_in = pb
        .open_subscriber("b", &in_u64("small", InputPolicy::Fifo { size: 4 }), None)
        .unwrap();
    const MILLION: usize = 1_000_000;
    let mut big_decl = decl(
        "big",
        PortKind::Data,
        PortDirection::Output,
        <[i32] as PortPayload>::payload_type(),
        InputPolicy::default(),
    );
    big_decl.max_len = MILLION;
    let mut big = pa.open_publisher("a", &big_decl).unwrap();
    big_decl.direction = PortDirection::Input;
    let mut big_in = pb.open_subscriber("b", &big_decl, None).unwrap();
    Zenoh::wait_ports(&pa, "a", "small", 1);
    Zenoh::wait_ports(&pa, "a", "big", 1);

    // One round: send (counted on this thread), wait until it arrived (not counted: polling
    // an empty input), receive and release (counted on this thread).
    struct Counts {
        send: u64,
        receive: u64,
    }
    let mut counts = Counts {
        send: 0,
        receive: 0,
    };
    let round = |out: &mut dyn RawPublisher,
                 input: &mut dyn RawSubscriber,
                 len: usize,
                 v: u64,
                 c: &mut Counts| {
        c.send += count_allocs(|| {
            let loan = out.loan(len).unwrap();
            // SAFETY: the loan holds at least 8 bytes (a u64 or 1M i32), aligned, ours.
            unsafe { loan.ptr.cast::<u64>().as_ptr().write(v) };
            out.send(loan, len).unwrap();
        });
        let until = Instant::now() + REPLY_WAIT;
        loop {
            let mut got = None;
            c.receive += count_allocs(|| {
                if let Some(s) = input.receive().unwrap() {
                    // SAFETY: at least 8 readable bytes, aligned.
                    got = Some((unsafe { s.ptr.cast::<u64>().as_ptr().read() }, s.bytes));
                    input.release(s);
                }
            });
            if let Some((x, bytes)) = got {
                assert_eq!(x, v);
                assert_eq!(bytes, if len == 1 { 8 } else { len * 4 });
                break;
            }
            assert!(Instant::now() < until, "sample {v} never arrived");
            std::thread::yield_now();
        }
    };
    for v in 0..200 {
        round(small.as_mut(), small_in.as_mut(), 1, v, &mut counts);
    }
    for v in 0..5 {
        round(big.as_mut(), big_in.as_mut(), MILLION, v, &mut counts);
    }
    // Measured, after the warm-up (the input's buffer has grown to a million i32).
    const N: u64 = 1000;
    const NB: u64 = 20;
    let mut c = Counts {
        send: 0,
        receive: 0,
    };
    let all_small = count_allocs_everywhere(|| {
        for v in 1000..1000 + N {
            round(small.as_mut(), small_in.as_mut(), 1, v, &mut c);
        }
    });
    let (small_send, small_recv) = (c.send, c.receive);
    let mut c = Counts {
        send: 0,
        receive: 0,
    };
    let all_big = count_allocs_everywhere(|| {
        for v in 1000..1000 + NB {
            round(big.as_mut(), big_in.as_mut(), MILLION, v, &mut c);
        }
    });
    let (big_send, big_recv) = (c.send, c.receive);
    println!(
        "zenoh allocations per message: u64 send {:.1} (sender's thread), receive {:.1} \
         (reader's thread), {:.1} in the whole process (sender, reader and Zenoh's threads); \
         1M i32 send {:.1}, receive {:.1}, {:.1} in the whole process",
        small_send as f64 / N as f64,
        small_recv as f64 / N as f64,
        all_small as f64 / N as f64,
        big_send as f64 / NB as f64,
        big_recv as f64 / NB as f64,
        all_big as f64 / NB as f64,
    );
    assert_eq!(small_recv, 0, "u64 receive/release allocated");
    assert_eq!(big_recv, 0, "1M i32 receive/release allocated");
    assert!(
        small_send > 0,
        "a Zenoh send allocates (the README says so)"
    );
    assert_eq!(small_in.counters().snapshot().dropped, 0);
    assert_eq!(big_in.counters().snapshot().dropped, 0);
}

#[test]
fn a_4mb_port_creates_a_small_segment() {
    let ns = Ns::new("segment");
    let conns =
        [Connection::data(("a", "big"), ("b", "big")).with_queue(InputPolicy::Fifo { size: 1 })];
    let t = ShmTransport::builder()
        .namespace(&ns.0)
        .connections(conns)
        .create()
        .unwrap();
    let mut d = decl(
        "big",
        PortKind::Data,
        PortDirection::Output,
        <[u8] as PortPayload>::payload_type(),
        InputPolicy::default(),
    );
    d.max_len = 4 << 20;
    let before = shm_usage(&ns.0).0;
    let _p = t.open_publisher("a", &d).unwrap();
    let after = shm_usage(&ns.0).0;
    let grown = after - before;
    eprintln!("a 4 MiB output with one FIFO(1) input: /dev/shm grew by {grown} bytes");
    // One subscriber × (queue 1 + 1 held) + 2 loans = 4 samples of 4 MiB; iceoryx2's defaults
    // (8 subscribers × (2 + 2) + 2 loans = 34 samples) would take 136 MiB.
    assert!(grown >= 4 * (4 << 20) as u64, "{grown}");
    assert!(grown < 5 * (4 << 20) as u64, "{grown}");
    assert_eq!(t.output_segment_bytes("a", &d) as u64 / (4 << 20), 4);
}

// ------------------------------------------------------------------------------------------
// Between processes
// ------------------------------------------------------------------------------------------

#[test]
fn data_1_to_1_fifo_loses_nothing_when_the_reader_keeps_up() {
    let ns = Ns::new("d11");
    let c = "d:a.out=b.in@fifo64";
    let mut sub = Peer::spawn(&ns, &args(&["--conn", c, "--in", "b.in:u64:fifo64"]));
    let mut pubr = Peer::spawn(&ns, &args(&["--conn", c, "--out", "a.out:u64"]));
    let mut got = Vec::new();
    for _ in 0..20 {
        pubr.cmd("send a.out 50");
        let r = sub.cmd("recv b.in 50 30000");
        assert_eq!(field(&r, "bad"), 0);
        got.extend(values(&r));
    }
    assert_eq!(got, seq(0, 1000));
    let r = sub.cmd("counters b.in");
    assert_eq!((field(&r, "received"), field(&r, "dropped")), (1000, 0));
    pubr.quit();
    sub.quit();
}

#[test]
fn data_fifo_lifo_last_between_processes() {
    let ns = Ns::new("pol");
    let conns = [
        "--conn",
        "d:a.out=f.in@fifo4",
        "--conn",
        "d:a.out=l.in@lifo3",
        "--conn",
        "d:a.out=s.in@last",
    ];
    let mut readers = Peer::spawn(
        &ns,
        &args(
            &[
                &conns[..],
                &[
                    "--in",
                    "f.in:u64:fifo4",
                    "--in",
                    "l.in:u64:lifo3",
                    "--in",
                    "s.in:u64:last",
                ],
            ]
            .concat(),
        ),
    );
    let mut w = Peer::spawn(&ns, &args(&[&conns[..], &["--out", "a.out:u64"]].concat()));
    w.cmd("send a.out 10");
    // FIFO(4): the 4 newest in order, 6 lost and counted.
    let r = readers.cmd("recv f.in 4 30000");
    assert_eq!((values(&r), field(&r, "dropped")), (vec![6, 7, 8, 9], 6));
    // LIFO(3): newest first.
    let r = readers.cmd("recv l.in 3 30000");
    assert_eq!((values(&r), field(&r, "dropped")), (vec![9, 8, 7], 7));
    // LAST: the latest value only; the rest overwritten (not lost).
    let r = readers.cmd("recv s.in 1 30000");
    assert_eq!(values(&r), vec![9]);
    assert_eq!((field(&r, "overwritten"), field(&r, "dropped")), (9, 0));
    assert_eq!(values(&readers.cmd("drain s.in")), Vec::<u64>::new());
    w.cmd("send a.out 1");
    assert_eq!(values(&readers.cmd("recv s.in 1 30000")), vec![10]);
    w.quit();
    readers.quit();
}

#[test]
fn data_1_to_m() {
    let ns = Ns::new("d1m");
    let c = [
        "--conn",
        "d:a.out=b.in",
        "--conn",
        "d:a.out=c.in",
        "--conn",
        "d:a.out=d.in",
    ];
    let mut readers: Vec<Peer> = ["b", "c", "d"]
        .iter()
        .map(|x| {
            Peer::spawn(
                &ns,
                &args(&[&c[..], &["--in", &format!("{x}.in:u64:fifo128")]].concat()),
            )
        })
        .collect();
    let mut w = Peer::spawn(&ns, &args(&[&c[..], &["--out", "a.out:u64"]].concat()));
    w.cmd("send a.out 100");
    for (r, x) in readers.iter_mut().zip(["b", "c", "d"]) {
        let reply = r.cmd(&format!("recv {x}.in 100 30000"));
        assert_eq!(values(&reply), seq(0, 100), "{x}");
        assert_eq!(field(&reply, "dropped"), 0);
    }
}

#[test]
fn data_n_to_1_merges_and_counts_losses_per_publisher() {
    let ns = Ns::new("dn1");
    let c = [
        "--conn",
        "d:a.out=z.in",
        "--conn",
        "d:b.out=z.in",
        "--conn",
        "d:c.out=z.in",
    ];
    let mut reader = Peer::spawn(&ns, &args(&[&c[..], &["--in", "z.in:u64:fifo4"]].concat()));
    let mut writers: Vec<Peer> = ["a", "b", "c"]
        .iter()
        .map(|x| {
            Peer::spawn(
                &ns,
                &args(&[&c[..], &["--out", &format!("{x}.out:u64")]].concat()),
            )
        })
        .collect();
    // Keeping up: 3 × 4 samples, nothing lost.
    for (i, (w, x)) in writers.iter_mut().zip(["a", "b", "c"]).enumerate() {
        w.cmd(&format!("send {x}.out 4 1 {}", i * 1000));
    }
    let r = reader.cmd("recv z.in 12 30000");
    let mut v = values(&r);
    v.sort();
    assert_eq!(v, [seq(0, 4), seq(1000, 1004), seq(2000, 2004)].concat());
    assert_eq!(field(&r, "dropped"), 0);
    // Not keeping up: 10 more from each; each queue keeps its 4 newest, 6 × 3 lost.
    for (i, (w, x)) in writers.iter_mut().zip(["a", "b", "c"]).enumerate() {
        w.cmd(&format!("send {x}.out 10 1 {}", i * 1000));
    }
    let r = reader.cmd("recv z.in 12 30000");
    let mut v = values(&r);
    v.sort();
    assert_eq!(v, [seq(10, 14), seq(1010, 1014), seq(2010, 2014)].concat());
    assert_eq!(field(&r, "dropped"), 18);
}

#[test]
fn data_n_to_m() {
    let ns = Ns::new("dnm");
    let c = [
        "--conn",
        "d:a.out=y.in",
        "--conn",
        "d:b.out=y.in",
        "--conn",
        "d:a.out=z.in",
        "--conn",
        "d:b.out=z.in",
    ];
    let mut ry = Peer::spawn(&ns, &args(&[&c[..], &["--in", "y.in:u64:fifo64"]].concat()));
    let mut rz = Peer::spawn(&ns, &args(&[&c[..], &["--in", "z.in:u64:fifo64"]].concat()));
    let mut wa = Peer::spawn(&ns, &args(&[&c[..], &["--out", "a.out:u64"]].concat()));
    let mut wb = Peer::spawn(&ns, &args(&[&c[..], &["--out", "b.out:u64"]].concat()));
    wa.cmd("send a.out 20 1 0");
    wb.cmd("send b.out 20 1 100");
    for (r, x) in [(&mut ry, "y"), (&mut rz, "z")] {
        let reply = r.cmd(&format!("recv {x}.in 40 30000"));
        let v = values(&reply);
        // Each publisher's samples arrive in its order.
        let from_a: Vec<u64> = v.iter().copied().filter(|&x| x < 100).collect();
        let from_b: Vec<u64> = v.iter().copied().filter(|&x| x >= 100).collect();
        assert_eq!(from_a, seq(0, 20), "{x}");
        assert_eq!(from_b, seq(100, 120), "{x}");
    }
}

#[test]
fn events_1_to_1_1_to_m_and_n_to_1_are_pushed_by_the_port_service_thread() {
    let ns = Ns::new("ev");
    let c = [
        "--conn",
        "e:a.ev=x.ev",
        "--conn",
        "e:a.ev=y.ev",
        "--conn",
        "e:b.ev=y.ev",
    ];
    let mut x = Peer::spawn(
        &ns,
        &args(&[&c[..], &["--ein", "x.ev:u64:fifo16"]].concat()),
    );
    let mut y = Peer::spawn(
        &ns,
        &args(&[&c[..], &["--ein", "y.ev:u64:fifo16"]].concat()),
    );
    let mut a = Peer::spawn(&ns, &args(&[&c[..], &["--eout", "a.ev:u64"]].concat()));
    let mut b = Peer::spawn(&ns, &args(&[&c[..], &["--eout", "b.ev:u64"]].concat()));
    a.cmd("send a.ev 5 1 0");
    b.cmd("send b.ev 3 1 100");
    // `recv` on a woken input sleeps until the port service thread calls its Wake.
    let r = x.cmd("recv x.ev 5 30000");
    assert_eq!(values(&r), seq(0, 5));
    assert!(field(&r, "wakes") >= 1, "{r}");
    let r = y.cmd("recv y.ev 8 30000");
    let mut v = values(&r);
    v.sort();
    assert_eq!(v, [seq(0, 5), seq(100, 103)].concat());
    assert!(field(&r, "wakes") >= 1, "{r}");
}

#[test]
fn woken_data_input_of_a_passive_reader() {
    let ns = Ns::new("win");
    let c = ["--conn", "d:a.out=p.in"];
    let mut p = Peer::spawn(&ns, &args(&[&c[..], &["--win", "p.in:u64:fifo8"]].concat()));
    let mut a = Peer::spawn(&ns, &args(&[&c[..], &["--out", "a.out:u64"]].concat()));
    a.cmd("send a.out 3");
    let r = p.cmd("recv p.in 3 30000");
    assert_eq!(values(&r), seq(0, 3));
    assert!(field(&r, "wakes") >= 1);
}

#[test]
fn slices_zero_copy_up_to_4mb_and_too_large_is_refused() {
    let ns = Ns::new("slice");
    let c = ["--conn", "d:a.img=b.img@fifo2", "--conn", "d:a.v=b.v@fifo8"];
    let mut r = Peer::spawn(
        &ns,
        &args(
            &[
                &c[..],
                &["--in", "b.img:[u8]:fifo2", "--in", "b.v:[u64]:fifo8"],
            ]
            .concat(),
        ),
    );
    let mut w = Peer::spawn(
        &ns,
        &args(
            &[
                &c[..],
                &["--out", "a.img:[u8]:4194304", "--out", "a.v:[u64]:1000"],
            ]
            .concat(),
        ),
    );
    for i in 0..3 {
        w.cmd(&format!("send a.img 1 4194304 {}", i * 7));
        let reply = r.cmd("recv b.img 1 30000");
        assert_eq!((values(&reply), field(&reply, "bad")), (vec![i * 7 + i], 0));
    }
    w.cmd("send a.v 4 1000 500");
    let reply = r.cmd("recv b.v 4 30000");
    assert_eq!((values(&reply), field(&reply, "bad")), (seq(500, 504), 0));
    let reply = w.cmd("send a.v 1 1001");
    assert_eq!(
        field(&reply, "failures"),
        1,
        "a slice longer than max_len is refused"
    );
    assert_eq!(field(&w.cmd("counters a.v"), "send_failures"), 1);
}

#[test]
fn type_mismatch_between_processes_names_both_ports_and_types() {
    let ns = Ns::new("mismatch");
    let c = [
        "--conn",
        "d:cam.img=view.img",
        "--conn",
        "s:view.calc=cam.calc",
    ];
    let _w = Peer::spawn(
        &ns,
        &args(
            &[
                &c[..],
                &["--out", "cam.img:u64", "--provide", "cam.calc:Calc"],
            ]
            .concat(),
        ),
    );
    let err = Peer::try_spawn(
        &ns,
        &args(&[&c[..], &["--in", "view.img:u32:fifo4"]].concat()),
    )
    .err()
    .expect("a u32 input on a u64 output must not connect");
    assert!(
        err.contains("cannot connect cam.img (u64) to view.img (u32)"),
        "{err}"
    );
    let err = Peer::try_spawn(
        &ns,
        &args(&[&c[..], &["--require", "view.calc:Navigation"]].concat()),
    )
    .err()
    .expect("service types differ");
    for part in ["view.calc", "Navigation", "cam.calc", "Calc"] {
        assert!(err.contains(part), "'{err}' lacks {part}");
    }
}

#[test]
fn services_1_to_1_and_n_to_1_blocking_calls_failures_and_timeouts() {
    let ns = Ns::new("svc");
    let c = ["--conn", "s:u.calc=srv.calc", "--conn", "s:v.calc=srv.calc"];
    let _srv = Peer::spawn(&ns, &args(&[&c[..], &["--provide", "srv.calc"]].concat()));
    let mut u = Peer::spawn(&ns, &args(&[&c[..], &["--require", "u.calc"]].concat()));
    let mut v = Peer::spawn(&ns, &args(&[&c[..], &["--require", "v.calc"]].concat()));
    for i in 0..50 {
        assert_eq!(
            field(&u.cmd(&format!("call u.calc add {i} 1 30000")), "value"),
            i + 1
        );
        assert_eq!(
            field(&v.cmd(&format!("call v.calc add {i} 100 30000")), "value"),
            i + 100
        );
    }
    assert_eq!(u.cmd("call u.calc fail 1 0 30000"), "err Failed");
    // The provider sleeps 3 s; the caller gives up after 200 ms.
    assert_eq!(u.cmd("call u.calc slow 3000 0 200"), "err Timeout");
    assert_eq!(field(&v.cmd("call v.calc add 1 1 30000"), "value"), 2);
}

#[test]
fn required_port_must_be_connected() {
    let ns = Ns::new("unconnected");
    let err = Peer::try_spawn(&ns, &args(&["--require", "u.calc"]))
        .err()
        .expect("no provider in the table");
    assert!(
        err.contains("component 'u' port 'calc'") && err.contains("exactly one"),
        "{err}"
    );
}

#[test]
fn killed_publisher_restarts_and_data_flows_again() {
    let ns = Ns::new("killpub");
    let c = ["--conn", "d:a.out=b.in@fifo64"];
    let mut sub = Peer::spawn(&ns, &args(&[&c[..], &["--in", "b.in:u64:fifo64"]].concat()));
    let mut w = Peer::spawn(&ns, &args(&[&c[..], &["--out", "a.out:u64"]].concat()));
    w.cmd("send a.out 5");
    assert_eq!(values(&sub.cmd("recv b.in 5 30000")), seq(0, 5));
    w.cmd("send a.out 3"); // still queued when the publisher dies: discarded at its cleanup
    w.kill();
    let mut w = Peer::spawn(&ns, &args(&[&c[..], &["--out", "a.out:u64"]].concat()));
    w.cmd("send a.out 5 1 100");
    let r = sub.cmd("until b.in 104 30000");
    let v = values(&r);
    // Samples the dead publisher left queued are readable until its resources are removed
    // (here: when the restarted process cleans up), then gone: a prefix of 5, 6, 7 may remain.
    let split = v
        .iter()
        .position(|&x| x >= 100)
        .expect("the new publisher's samples");
    assert!(seq(5, 8).starts_with(&v[..split]), "{v:?}");
    assert_eq!(v[split..], seq(100, 105));
    // A new incarnation restarts its sequence: nothing is counted as lost.
    assert_eq!(field(&r, "dropped"), 0);
}

#[test]
fn killed_subscriber_never_blocks_the_publisher_and_restarts() {
    let ns = Ns::new("killsub");
    let c = [
        "--conn",
        "d:a.out=b.in@fifo2",
        "--conn",
        "d:a.out=k.in@fifo2",
    ];
    let mut keep = Peer::spawn(&ns, &args(&[&c[..], &["--in", "k.in:u64:fifo2"]].concat()));
    let mut sub = Peer::spawn(&ns, &args(&[&c[..], &["--in", "b.in:u64:fifo2"]].concat()));
    let mut w = Peer::spawn(&ns, &args(&[&c[..], &["--out", "a.out:u64"]].concat()));
    w.cmd("send a.out 2");
    assert_eq!(values(&sub.cmd("recv b.in 2 30000")), seq(0, 2));
    w.cmd("send a.out 2"); // the subscriber dies with a full queue
    sub.kill();
    // The publisher goes on (its send returns for every sample), the other reader too.
    let r = w.cmd("send a.out 1000");
    assert_eq!(field(&r, "failures"), 0);
    let r = keep.cmd("drain k.in");
    assert_eq!(values(&r), seq(1002, 1004));
    let mut sub = Peer::spawn(&ns, &args(&[&c[..], &["--in", "b.in:u64:fifo2"]].concat()));
    w.cmd("send a.out 2");
    assert_eq!(values(&sub.cmd("recv b.in 2 30000")), seq(1004, 1006));
}

#[test]
fn killed_provider_gives_an_error_within_the_timeout_and_restarts() {
    let ns = Ns::new("killsrv");
    let c = ["--conn", "s:u.calc=srv.calc"];
    let mut srv = Peer::spawn(&ns, &args(&[&c[..], &["--provide", "srv.calc"]].concat()));
    let mut u = Peer::spawn(&ns, &args(&[&c[..], &["--require", "u.calc"]].concat()));
    assert_eq!(field(&u.cmd("call u.calc add 1 2 30000"), "value"), 3);
    srv.kill();
    let r = u.cmd("call u.calc add 1 2 500");
    assert!(
        r == "err NoProvider" || r == "err Timeout" || r.starts_with("err send"),
        "{r}"
    );
    let _srv = Peer::spawn(&ns, &args(&[&c[..], &["--provide", "srv.calc"]].concat()));
    let until = Instant::now() + REPLY_WAIT;
    loop {
        let r = u.cmd("call u.calc add 20 22 2000");
        if r.starts_with("ok") {
            assert_eq!(field(&r, "value"), 42);
            break;
        }
        assert!(
            Instant::now() < until,
            "the restarted provider never answered: {r}"
        );
    }
}

// ------------------------------------------------------------------------------------------
// Through the component layer: two containers in two processes
// ------------------------------------------------------------------------------------------

mod components {
    use super::*;
    use rt_executor::port::{InputPort, MethodId, OutputPort, RequiredPort};
    use rt_executor::{
        Component, ComponentResult, ComponentSpec, Container, ContainerConfig, Context,
        ExecutionMode,
    };

    struct Cli {
        kick: Option<OutputPort<u64>>,
        echo: Option<InputPort<u64>>,
        calc: Option<RequiredPort>,
        add: Option<MethodId<Add>>,
        step: u64,
        log: Arc<Mutex<(Vec<u64>, Vec<u64>)>>,
    }

    impl Component for Cli {
        fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
            self.kick = Some(ctx.event_output::<u64>("kick").open()?);
            self.echo = Some(ctx.data_input::<u64>("echo").open()?);
            let calc = ctx
                .service_required(&calc("calc", PortDirection::Required))
                .open()?;
            self.add = Some(calc.method::<Add>()?);
            self.calc = Some(calc);
            Ok(())
        }
        fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
            let (Some(kick), Some(echo), Some(calc), Some(add)) =
                (&mut self.kick, &mut self.echo, &mut self.calc, self.add)
            else {
                return Ok(());
            };
            let mut log = self.log.lock().unwrap();
            while let Some(s) = echo.receive()? {
                log.1.push(*s);
            }
            if self.step < 20 {
                kick.send(self.step)?;
                let sum = calc.call(
                    add,
                    &AddReq {
                        a: self.step,
                        b: 1000,
                    },
                    Duration::from_secs(30),
                )?;
                log.0.push(sum);
                self.step += 1;
            }
            Ok(())
        }
    }

    #[test]
    fn two_containers_in_two_processes_events_data_and_calls() {
        let ns = Ns::new("containers");
        let c = [
            "--conn",
            "e:cli.kick=srv.kick",
            "--conn",
            "d:srv.echo=cli.echo@fifo64",
            "--conn",
            "s:cli.calc=srv.calc",
        ];
        let mut srv = Peer::spawn(
            &ns,
            &args(&[&c[..], &["--mode", "component-server"]].concat()),
        );
        let transport = ShmTransport::builder()
            .namespace(&ns.0)
            .connections([
                Connection::event(("cli", "kick"), ("srv", "kick")),
                Connection::data(("srv", "echo"), ("cli", "echo"))
                    .with_queue(InputPolicy::Fifo { size: 64 }),
                Connection::service(("cli", "calc"), ("srv", "calc")),
            ])
            .declarations("srv", Default::default())
            .create()
            .unwrap();
        let log = Arc::new(Mutex::new((Vec::new(), Vec::new())));
        let mut container = Container::new(ContainerConfig {
            lock_memory: false,
            ..ContainerConfig::default()
        });
        container.set_port_provider(Arc::new(transport));
        let cli = Cli {
            kick: None,
            echo: None,
            calc: None,
            add: None,
            step: 0,
            log: log.clone(),
        };
        container
            .add(
                ComponentSpec::new("cli", ExecutionMode::non_periodic()),
                Box::new(cli),
            )
            .unwrap();
        container.initialize().unwrap();
        container.start().unwrap();
        let until = Instant::now() + REPLY_WAIT;
        loop {
            let done = {
                let g = log.lock().unwrap();
                g.0.len() == 20 && g.1.len() == 20
            };
            if done || Instant::now() > until {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        container.stop().unwrap();
        let g = log.lock().unwrap();
        // Every call answered by the other container's on_request.
        assert_eq!(g.0, (0..20).map(|i| i + 1000).collect::<Vec<_>>());
        // Every event reached the other container's on_event, which echoed value × 10.
        assert_eq!(g.1, (0..20).map(|i| i * 10).collect::<Vec<_>>());
        assert_eq!(field(&srv.cmd("events"), "events"), 20);
    }
}

/// Serves `Calc.add` on `server` until `stop` is set (polling: the test checks routing, not
/// wake-ups).
fn serve_add(
    mut server: Box<dyn rt_executor::port::RawServer>,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let mut served = 0;
        while !stop.load(Ordering::Relaxed) {
            match server.receive().unwrap() {
                Some(req) => {
                    // SAFETY: the request holds an AddReq.
                    let r = unsafe { req.ptr.cast::<AddReq>().as_ptr().read() };
                    server.respond(req, &(r.a + r.b).to_ne_bytes()).unwrap();
                    served += 1;
                }
                None => std::thread::sleep(Duration::from_millis(1)),
            }
        }
        served
    })
}

fn call_add(client: &mut dyn rt_executor::port::RawClient, a: u64, b: u64) -> u64 {
    let loan = client.loan_request(0, 1).unwrap();
    // SAFETY: at least 16 writable bytes, aligned for AddReq.
    unsafe { loan.ptr.cast::<AddReq>().as_ptr().write(AddReq { a, b }) };
    let call = client.send_request(loan, 1).unwrap();
    let mut out = [0u8; 8];
    let n = client.wait_response(call, &mut out, REPLY_WAIT).unwrap();
    assert_eq!(n, 8);
    u64::from_ne_bytes(out)
}

/// Two "processes" (transports) of one application: `a`, `b`, `d` on host 1, `c` on host 2.
/// `a.out` has a local input (`b.in`, shared memory) and a remote one (`c.in`, Zenoh): it
/// publishes on both. `d.in` has a local output (`a.o2`) and a remote one (`c.o`): it receives
/// both over Zenoh. `a.calc` has a local caller (`b.req`) and a remote one (`c.req`): it serves
/// both.
#[test]
fn routed_transport_sends_each_connection_to_its_backend() {
    use shm_ports::RoutedTransport;
    let ns = Ns::new("routed");
    let conns = vec![
        Connection::data(("a", "out"), ("b", "in")),
        Connection::data(("a", "out"), ("c", "in")).over(Transport::Zenoh),
        Connection::data(("a", "o2"), ("d", "in")),
        Connection::data(("c", "o"), ("d", "in")).over(Transport::Zenoh),
        Connection::service(("b", "req"), ("a", "calc")),
        Connection::service(("c", "req"), ("a", "calc")).over(Transport::Zenoh),
    ];
    let port = free_port();
    let host1 = RoutedTransport::builder()
        .shm(ShmTransport::builder().namespace(&ns.0))
        .zenoh(
            ZenohTransport::builder()
                .application(&ns.0)
                .listen([format!("tcp/127.0.0.1:{port}")]),
        )
        .connections(conns.clone())
        .local_components(["a", "b", "d"])
        .create()
        .unwrap();
    let host2 = RoutedTransport::builder()
        .shm(ShmTransport::builder().namespace(&format!("{}-2", ns.0)))
        .zenoh(
            ZenohTransport::builder()
                .application(&ns.0)
                .connect([format!("tcp/127.0.0.1:{port}")]),
        )
        .connections(conns)
        .local_components(["c"])
        .create()
        .unwrap();
    let z1 = host1.zenoh().expect("host 1 has remote connections");
    let z2 = host2.zenoh().expect("host 2 has remote connections");
    assert!(z2.wait_for_peers(1, REPLY_WAIT));

    let fifo = InputPolicy::Fifo { size: 16 };
    let mut out = host1.open_publisher("a", &out_u64("out")).unwrap();
    let mut o2 = host1.open_publisher("a", &out_u64("o2")).unwrap();
    let mut b_in = host1
        .open_subscriber("b", &in_u64("in", fifo), None)
        .unwrap();
    let mut d_in = host1
        .open_subscriber("d", &in_u64("in", fifo), None)
        .unwrap();
    let mut c_in = host2
        .open_subscriber("c", &in_u64("in", fifo), None)
        .unwrap();
    let mut c_o = host2.open_publisher("c", &out_u64("o")).unwrap();
    Zenoh::wait_ports(z1, "a", "out", 1);
    Zenoh::wait_ports(z1, "a", "o2", 1);
    Zenoh::wait_ports(z2, "c", "o", 1);
    for v in 0..10 {
        send_u64(out.as_mut(), v);
    }
    // The local input has them as soon as they are sent (shared memory), the remote one when
    // they arrive.
    assert_eq!(recv_all(b_in.as_mut()), seq(0, 10));
    let until = Instant::now() + REPLY_WAIT;
    let mut got = Vec::new();
    while got.len() < 10 && Instant::now() < until {
        got.extend(recv_all(c_in.as_mut()));
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(
        got,
        seq(0, 10),
        "the remote input got every sample, in order"
    );
    // d.in: its local output was moved to Zenoh with it, so both of its sources arrive.
    send_u64(o2.as_mut(), 100);
    send_u64(c_o.as_mut(), 200);
    let mut got = Vec::new();
    let until = Instant::now() + REPLY_WAIT;
    while got.len() < 2 && Instant::now() < until {
        got.extend(recv_all(d_in.as_mut()));
        std::thread::sleep(Duration::from_millis(1));
    }
    got.sort();
    assert_eq!(got, vec![100, 200]);
    for input in [&b_in, &c_in, &d_in] {
        assert_eq!(input.counters().snapshot().dropped, 0);
    }
    assert_eq!(out.counters().snapshot().sent, 10);

    // One provided port, a local and a remote caller.
    let flag = Arc::new(Flag(Mutex::new(0), Condvar::new()));
    let server = host1
        .open_server("a", &calc("calc", PortDirection::Provided), Wake(flag))
        .unwrap();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let served = serve_add(server, stop.clone());
    let mut local = host1
        .open_client("b", &calc("req", PortDirection::Required))
        .unwrap();
    let mut remote = host2
        .open_client("c", &calc("req", PortDirection::Required))
        .unwrap();
    let until = Instant::now() + REPLY_WAIT;
    while !remote.is_connected() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(2));
    }
    for i in 0..5 {
        assert_eq!(call_add(local.as_mut(), i, 1), i + 1);
        assert_eq!(call_add(remote.as_mut(), i, 2), i + 2);
    }
    stop.store(true, Ordering::Relaxed);
    assert_eq!(served.join().unwrap(), 10);
    host1.stop();
    host2.stop();
    let _ = remove_namespace(&format!("{}-2", ns.0));
}

#[test]
fn the_port_service_thread_stops_and_woken_inputs_then_refuse_to_open() {
    let ns = Ns::new("stop");
    let conns = [
        Connection::event(("a", "ev"), ("b", "ev")),
        Connection::data(("a", "out"), ("b", "in")),
    ];
    let t = ShmTransport::builder()
        .namespace(&ns.0)
        .connections(conns)
        .create()
        .unwrap();
    assert!(t.service_thread_running());
    t.stop();
    assert!(!t.service_thread_running());
    let ty = <u64 as PortPayload>::payload_type();
    let ev = decl(
        "ev",
        PortKind::Event,
        PortDirection::Input,
        ty,
        InputPolicy::default(),
    );
    let flag = Arc::new(Flag(Mutex::new(0), Condvar::new()));
    let err = match t.open_subscriber("b", &ev, Some(Wake(flag))) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("a woken input opened without its thread"),
    };
    assert!(
        err.contains("b") && err.contains("port service thread is stopped"),
        "{err}"
    );
    // Polled ports keep working.
    let mut out = t.open_publisher("a", &out_u64("out")).unwrap();
    let mut input = t
        .open_subscriber("b", &in_u64("in", InputPolicy::Fifo { size: 4 }), None)
        .unwrap();
    send_u64(out.as_mut(), 7);
    assert_eq!(recv_all(input.as_mut()), vec![7]);
}

// ------------------------------------------------------------------------------------------
// Zenoh between network namespaces: two network stacks joined by a veth pair
// ------------------------------------------------------------------------------------------

mod remote {
    use super::*;

    /// Two network namespaces (`10.77.0.1/24` and `10.77.0.2/24` on a veth pair, loopback up),
    /// with names unique to this test; deleted when dropped (also when the test fails).
    pub(crate) struct NetPair {
        pub(crate) a: String,
        pub(crate) b: String,
    }

    fn ip(args: &[&str]) -> Result<(), String> {
        let out = Command::new("ip")
            .args(args)
            .output()
            .map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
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

    impl NetPair {
        /// The pair, or why it cannot be made (not root, no iproute2...).
        pub(crate) fn create() -> Result<NetPair, String> {
            static N: AtomicU64 = AtomicU64::new(0);
            let n = N.fetch_add(1, Ordering::Relaxed);
            let tag = format!("{}{n}", std::process::id() % 100_000);
            let pair = NetPair {
                a: format!("opz{tag}a"),
                b: format!("opz{tag}b"),
            };
            let (va, vb) = (format!("opz{tag}va"), format!("opz{tag}vb"));
            ip(&["netns", "add", &pair.a])?;
            // From here on, dropping `pair` removes what was made (the veth ends go with their
            // namespaces).
            ip(&["netns", "add", &pair.b])?;
            ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])?;
            let set = |name: &str, ns: &str, addr: &str| -> Result<(), String> {
                ip(&["link", "set", name, "netns", ns])?;
                ip(&["-n", ns, "addr", "add", addr, "dev", name])?;
                ip(&["-n", ns, "link", "set", name, "up"])?;
                ip(&["-n", ns, "link", "set", "lo", "up"])
            };
            if let Err(e) = set(&va, &pair.a, "10.77.0.1/24") {
                let _ = ip(&["link", "del", &va]);
                return Err(e);
            }
            set(&vb, &pair.b, "10.77.0.2/24")?;
            Ok(pair)
        }

        /// `ip netns exec NS port-peer`.
        pub(crate) fn peer(&self, in_a: bool, ns: &Ns, args: &[String]) -> Peer {
            let mut cmd = Command::new("ip");
            cmd.args(["netns", "exec", if in_a { &self.a } else { &self.b }])
                .arg(env!("CARGO_BIN_EXE_port-peer"));
            match Peer::try_spawn_with(cmd, ns, args) {
                Ok(p) => p,
                Err(e) => panic!("peer {args:?} failed to start: {e}"),
            }
        }
    }

    impl Drop for NetPair {
        fn drop(&mut self) {
            let _ = ip(&["netns", "del", &self.a]);
            let _ = ip(&["netns", "del", &self.b]);
        }
    }

    /// The pair, or `None` after printing why the test is skipped.
    pub(crate) fn net_or_skip(test: &str) -> Option<NetPair> {
        match NetPair::create() {
            Ok(p) => Some(p),
            Err(e) => {
                println!("SKIPPED: {test}: network namespaces are not available here ({e})");
                None
            }
        }
    }

    const LISTEN: &str = "tcp/10.77.0.1:7447";

    /// Options of a peer in namespace A (listens) or B (connects).
    fn zargs(ns: &Ns, in_a: bool, rest: &[&str]) -> Vec<String> {
        let mut v = vec!["--zenoh".to_string(), ns.0.clone()];
        if in_a {
            v.extend(["--listen".to_string(), LISTEN.to_string()]);
        } else {
            v.extend([
                "--connect".to_string(),
                LISTEN.to_string(),
                "--wait-peers".to_string(),
                "1".to_string(),
            ]);
        }
        v.extend(rest.iter().map(|s| s.to_string()));
        v
    }

    /// Sends `rounds` × `per_round` values from `out` and reads each round at every input:
    /// returns what each input received.
    fn rounds(
        sender: &mut Peer,
        port: &str,
        inputs: &mut [(&mut Peer, &str)],
        rounds: u64,
        per_round: u64,
    ) -> Vec<Vec<u64>> {
        let mut got = vec![Vec::new(); inputs.len()];
        for _ in 0..rounds {
            let r = sender.cmd(&format!("send {port} {per_round}"));
            assert_eq!(field(&r, "failures"), 0, "{r}");
            for (k, (p, name)) in inputs.iter_mut().enumerate() {
                let r = p.cmd(&format!("recv {name} {per_round} 30000"));
                assert_eq!(field(&r, "bad"), 0, "{r}");
                if field(&r, "n") != per_round {
                    let c = p.cmd(&format!("counters {name}"));
                    panic!(
                        "{name}: {r}; {c}; sender: {}",
                        sender.cmd(&format!("counters {port}"))
                    );
                }
                got[k].extend(values(&r));
            }
        }
        got
    }

    #[test]
    fn zenoh_netns_data_1_to_1_loses_nothing_at_steady_state() {
        let Some(net) = net_or_skip("zenoh_netns_data_1_to_1") else {
            return;
        };
        let ns = Ns::new("z11");
        let conn = ["--conn", "d:cam.img=view.img@fifo64"];
        let mut a = net.peer(
            true,
            &ns,
            &zargs(&ns, true, &[&conn[..], &["--out", "cam.img:u64"]].concat()),
        );
        let mut b = net.peer(
            false,
            &ns,
            &zargs(
                &ns,
                false,
                &[&conn[..], &["--in", "view.img:u64:fifo64"]].concat(),
            ),
        );
        let r = a.cmd("peers cam.img 1 60000");
        assert!(r.contains("reached=true"), "{r}");
        let got = rounds(&mut a, "cam.img", &mut [(&mut b, "view.img")], 20, 50);
        assert_eq!(got[0], seq(0, 1000), "every sample, in order");
        let c = b.cmd("counters view.img");
        assert_eq!(
            (field(&c, "received"), field(&c, "dropped")),
            (1000, 0),
            "{c}"
        );
        assert_eq!(field(&a.cmd("counters cam.img"), "sent"), 1000);
        a.quit();
        b.quit();
    }

    #[test]
    fn zenoh_netns_data_1_to_m_every_input_gets_every_sample() {
        let Some(net) = net_or_skip("zenoh_netns_data_1_to_m") else {
            return;
        };
        let ns = Ns::new("z1m");
        let conns = [
            "--conn",
            "d:cam.img=v1.img@fifo64",
            "--conn",
            "d:cam.img=v2.img@fifo64",
            "--conn",
            "d:cam.img=v3.img@fifo64",
        ];
        let mut a = net.peer(
            true,
            &ns,
            &zargs(&ns, true, &[&conns[..], &["--out", "cam.img:u64"]].concat()),
        );
        // Two inputs in one process of B, one in another process of B.
        let mut b1 = net.peer(
            false,
            &ns,
            &zargs(
                &ns,
                false,
                &[
                    &conns[..],
                    &["--in", "v1.img:u64:fifo64", "--in", "v2.img:u64:fifo64"],
                ]
                .concat(),
            ),
        );
        let mut b2 = net.peer(
            false,
            &ns,
            &zargs(
                &ns,
                false,
                &[&conns[..], &["--in", "v3.img:u64:fifo64"]].concat(),
            ),
        );
        let r = a.cmd("peers cam.img 3 60000");
        assert!(r.contains("reached=true"), "{r}");
        // b1 reads v1 then v2 each round: its own two inputs share its process.
        let mut got = Vec::new();
        for _ in 0..10 {
            let r = a.cmd("send cam.img 40");
            assert_eq!(field(&r, "failures"), 0, "{r}");
            for (which, name) in [(1, "v1.img"), (1, "v2.img"), (2, "v3.img")] {
                let p = if which == 1 { &mut b1 } else { &mut b2 };
                let r = p.cmd(&format!("recv {name} 40 30000"));
                assert_eq!(field(&r, "bad"), 0, "{r}");
                if field(&r, "n") != 40 {
                    let c = p.cmd(&format!("counters {name}"));
                    panic!("{name}: {r}; {c}; sender: {}", a.cmd("counters cam.img"));
                }
                got.push((name, values(&r)));
            }
        }
        for name in ["v1.img", "v2.img", "v3.img"] {
            let all: Vec<u64> = got
                .iter()
                .filter(|(n, _)| *n == name)
                .flat_map(|(_, v)| v.iter().copied())
                .collect();
            assert_eq!(all, seq(0, 400), "{name} got every sample in order");
        }
        for (which, name) in [(1, "v1.img"), (1, "v2.img"), (2, "v3.img")] {
            let p = if which == 1 { &mut b1 } else { &mut b2 };
            let c = p.cmd(&format!("counters {name}"));
            assert_eq!(field(&c, "dropped"), 0, "{name}: {c}");
        }
    }

    #[test]
    fn zenoh_netns_a_million_i32_arrive_intact() {
        let Some(net) = net_or_skip("zenoh_netns_a_million_i32") else {
            return;
        };
        let ns = Ns::new("z1m32");
        let conn = ["--conn", "d:cam.big=view.big@fifo4"];
        let mut a = net.peer(
            true,
            &ns,
            &zargs(
                &ns,
                true,
                &[&conn[..], &["--out", "cam.big:[i32]:1000000"]].concat(),
            ),
        );
        let mut b = net.peer(
            false,
            &ns,
            &zargs(
                &ns,
                false,
                &[&conn[..], &["--in", "view.big:[i32]:fifo4"]].concat(),
            ),
        );
        let r = a.cmd("peers cam.big 1 60000");
        assert!(r.contains("reached=true"), "{r}");
        for k in 0..5u64 {
            // One at a time: each of the million elements holds the sample's number.
            let r = a.cmd(&format!("send cam.big 1 1000000 {k}"));
            assert_eq!(field(&r, "failures"), 0, "{r}");
            let r = b.cmd("recv view.big 1 60000");
            assert_eq!(field(&r, "bad"), 0, "every element intact: {r}");
            assert_eq!(values(&r), vec![k + k]);
        }
        let c = b.cmd("counters view.big");
        assert_eq!((field(&c, "received"), field(&c, "dropped")), (5, 0), "{c}");
        // More than the output's maximum is refused at the sender.
        let r = a.cmd("send cam.big 1 1000001");
        assert_eq!(field(&r, "failures"), 1, "{r}");
    }

    #[test]
    fn zenoh_netns_event_wakes_the_input() {
        let Some(net) = net_or_skip("zenoh_netns_event") else {
            return;
        };
        let ns = Ns::new("zev");
        let conn = ["--conn", "e:bump.hit=plan.hit@fifo16"];
        let mut a = net.peer(
            true,
            &ns,
            &zargs(
                &ns,
                true,
                &[&conn[..], &["--eout", "bump.hit:u64"]].concat(),
            ),
        );
        let mut b = net.peer(
            false,
            &ns,
            &zargs(
                &ns,
                false,
                &[&conn[..], &["--ein", "plan.hit:u64:fifo16"]].concat(),
            ),
        );
        assert!(a.cmd("peers bump.hit 1 60000").contains("reached=true"));
        a.cmd("send bump.hit 5");
        // A woken input reads only after the port service thread woke it.
        let r = b.cmd("recv plan.hit 5 60000");
        assert_eq!(values(&r), seq(0, 5), "{r}");
        assert!(field(&r, "wakes") >= 1, "{r}");
        assert_eq!(field(&r, "dropped"), 0, "{r}");
    }

    #[test]
    fn zenoh_netns_service_calls_and_a_dead_provider_errs_within_the_timeout() {
        let Some(net) = net_or_skip("zenoh_netns_service") else {
            return;
        };
        let ns = Ns::new("zsvc");
        let conn = ["--conn", "s:u.calc=srv.calc"];
        let mut a = net.peer(
            true,
            &ns,
            &zargs(&ns, true, &[&conn[..], &["--provide", "srv.calc"]].concat()),
        );
        let mut b = net.peer(
            false,
            &ns,
            &zargs(&ns, false, &[&conn[..], &["--require", "u.calc"]].concat()),
        );
        assert!(b.cmd("peers u.calc 1 60000").contains("reached=true"));
        for i in 0..20u64 {
            let r = b.cmd(&format!("call u.calc add {i} 40 30000"));
            assert_eq!(r, format!("ok value={}", i + 40));
        }
        // A rejected call fails at the caller.
        assert_eq!(b.cmd("call u.calc fail 0 0 30000"), "err Failed");
        // The provider is killed: the next call ends with an error, not a hang (the call's
        // timeout bounds the wait; the link closes with the process, so Zenoh ends the query).
        a.kill();
        let r = b.cmd("call u.calc add 1 1 20000");
        assert!(r == "err NoProvider" || r == "err Timeout", "{r}");
        println!("a call to the killed provider: {r}");
        // And when the provider never runs at all.
        let r = b.cmd("call u.calc add 1 1 20000");
        assert!(r == "err NoProvider" || r == "err Timeout", "{r}");
    }

    #[test]
    fn zenoh_netns_type_mismatch_names_both_ports_and_types() {
        let Some(net) = net_or_skip("zenoh_netns_type_mismatch") else {
            return;
        };
        let ns = Ns::new("ztype");
        let conn = ["--conn", "d:cam.img=view.img"];
        let mut a = net.peer(
            true,
            &ns,
            &zargs(&ns, true, &[&conn[..], &["--out", "cam.img:u64"]].concat()),
        );
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", &net.b])
            .arg(env!("CARGO_BIN_EXE_port-peer"));
        let err = match Peer::try_spawn_with(
            cmd,
            &ns,
            &zargs(
                &ns,
                false,
                &[
                    &conn[..],
                    &["--wait-port", "cam.img", "--in", "view.img:u32:fifo4"],
                ]
                .concat(),
            ),
        ) {
            Err(e) => e,
            Ok(_) => panic!("a u64 output connected to a u32 input on another host"),
        };
        for part in ["cam.img", "u64", "view.img", "u32", "types differ"] {
            assert!(err.contains(part), "'{err}' lacks {part}");
        }
        // The output's process keeps running.
        assert!(a.cmd("counters cam.img").starts_with("ok"));
    }
}
