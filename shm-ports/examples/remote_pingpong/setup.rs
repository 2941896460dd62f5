//! What ping and pong share: the connections, the ports' declarations, the two sessions of a
//! side, the allocation counter and small send/receive helpers.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use rt_executor::port::{
    InputPolicy, PayloadType, PortDecl, PortDirection, PortKind, PortPayload, PortProvider,
    RawPublisher, RawSubscriber, ServiceDecl, ServiceMethod, Wake,
};
use shm_ports::{Connection, Route, ZenohPorts};
use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample;

// ------------------------------------------------------------------------------------------
// Allocations of the whole process (every thread), counted while measuring
// ------------------------------------------------------------------------------------------

struct Counting;
pub static ALLOCS: AtomicU64 = AtomicU64::new(0);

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

pub const MILLION: usize = 1_000_000;
pub const RAW_PORT: u16 = 7447;
pub const PORTS_PORT: u16 = 7448;

pub struct Echo;
impl ServiceMethod for Echo {
    const NAME: &'static str = "echo";
    type Request = u64;
    type Response = u64;
}

pub type R<T = ()> = anyhow::Result<T>;

/// Any failure as an error naming what failed (Zenoh's errors are boxed, the port layer's are
/// typed; both print).
pub trait Ctx<T> {
    /// The error, prefixed with `what`.
    fn ctx(self, what: &str) -> R<T>;
}

impl<T, E: std::fmt::Display> Ctx<T> for Result<T, E> {
    fn ctx(self, what: &str) -> R<T> {
        self.map_err(|e| anyhow::anyhow!("{what}: {e}"))
    }
}

/// A lock whose holder panicked is still usable for these counters.
pub fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

pub fn echo_decl(name: &str, dir: PortDirection) -> ServiceDecl {
    let mut d = ServiceDecl::new(name, "Echo").method::<Echo>();
    d.direction = dir;
    d
}

pub fn conns() -> Vec<Connection> {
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
        let c = c.over(Route::Zenoh);
        if c.kind == PortKind::Service {
            c
        } else {
            c.with_queue(q)
        }
    })
    .collect()
}

pub fn decl(name: &str, kind: PortKind, dir: PortDirection, payload: PayloadType) -> PortDecl {
    PortDecl {
        name: name.into(),
        kind,
        direction: dir,
        payload,
        policy: InputPolicy::Fifo { size: 4 },
        max_len: MILLION,
    }
}

pub fn zenoh_config(listen: Option<String>, connect: Option<String>) -> R<zenoh::Config> {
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

/// Both sides of one process: a raw Zenoh session and the port layer's ports.
pub struct Side {
    pub raw: zenoh::Session,
    pub ports: Arc<ZenohPorts>,
}

pub fn side(role: &str, addr: &str) -> R<Side> {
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
    let ports = ZenohPorts::builder()
        .application("remote-pingpong")
        .node_name(role)
        .connections(conns())
        .listen(ports_l)
        .connect(ports_c)
        .create()
        .ctx("port-layer Zenoh ports")?;
    Ok(Side {
        raw,
        ports: Arc::new(ports),
    })
}

pub fn put_u64(p: &mut dyn RawPublisher, v: u64) -> R {
    let loan = p.loan(1).ctx("loan")?;
    // SAFETY: at least 8 writable bytes, aligned, ours alone.
    unsafe { loan.ptr.cast::<u64>().as_ptr().write(v) };
    p.send(loan, 1).ctx("send")
}

/// Polls `s` until a `u64` arrives (yielding the core between polls: on a small machine
/// Zenoh's own threads need it).
pub fn poll_u64(s: &mut dyn RawSubscriber) -> R<u64> {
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
pub fn copy_out(p: &ZBytes, buf: &mut [u8]) -> usize {
    let mut at = 0;
    for s in p.slices() {
        buf[at..at + s.len()].copy_from_slice(s);
        at += s.len();
    }
    at
}

/// A million `i32` of value `v`, written in place.
pub fn put_million(p: &mut dyn RawPublisher, v: i32) -> R {
    let loan = p.loan(MILLION).ctx("loan")?;
    // SAFETY: the loan holds MILLION writable, aligned i32, ours alone.
    let s = unsafe { std::slice::from_raw_parts_mut(loan.ptr.cast::<i32>().as_ptr(), MILLION) };
    s.fill(v);
    p.send(loan, MILLION).ctx("send")
}

/// The data ports of one side, `o64`/`i64` and `o1m`/`i1m` (the same names on both sides).
pub struct DataPorts {
    pub o64: Box<dyn RawPublisher>,
    pub i64: Box<dyn RawSubscriber>,
    pub o1m: Box<dyn RawPublisher>,
    pub i1m: Box<dyn RawSubscriber>,
}

/// Opens the data ports of `me`.
pub fn data_ports(p: &ZenohPorts, me: &str) -> R<DataPorts> {
    let u64t = <u64 as PortPayload>::payload_type();
    let i32s = <[i32] as PortPayload>::payload_type();
    let out = |name: &str, t: &PayloadType| {
        p.open_publisher(
            me,
            &decl(name, PortKind::Data, PortDirection::Output, t.clone()),
        )
        .ctx("opening a port")
    };
    let input = |name: &str, t: &PayloadType| {
        p.open_subscriber(
            me,
            &decl(name, PortKind::Data, PortDirection::Input, t.clone()),
            None,
        )
        .ctx("opening a port")
    };
    Ok(DataPorts {
        o64: out("o64", &u64t)?,
        i64: input("i64", &u64t)?,
        o1m: out("o1m", &i32s)?,
        i1m: input("i1m", &i32s)?,
    })
}

/// Opens the event ports of `me`: `oev`, and `iev` woken through `wake`.
pub fn event_ports(
    p: &ZenohPorts,
    me: &str,
    wake: Wake,
) -> R<(Box<dyn RawPublisher>, Box<dyn RawSubscriber>)> {
    let u64t = <u64 as PortPayload>::payload_type();
    let iev = p
        .open_subscriber(
            me,
            &decl("iev", PortKind::Event, PortDirection::Input, u64t.clone()),
            Some(wake),
        )
        .ctx("opening a port")?;
    let oev = p
        .open_publisher(
            me,
            &decl("oev", PortKind::Event, PortDirection::Output, u64t),
        )
        .ctx("opening a port")?;
    Ok((oev, iev))
}

/// A raw Zenoh subscriber with its channel.
pub type RawSub = Subscriber<FifoChannelHandler<Sample>>;

/// The raw Zenoh twins of the data and event ports: publishers on `raw/<me>...`, subscribers
/// on `raw/<other>...`.
pub struct RawLinks {
    pub pub64: Publisher<'static>,
    pub sub64: RawSub,
    pub pubev: Publisher<'static>,
    pub subev: RawSub,
    pub pub1m: Publisher<'static>,
    pub sub1m: RawSub,
}

/// Declares the raw links of `me` towards `other`.
pub fn raw_links(raw: &zenoh::Session, me: &str, other: &str) -> R<RawLinks> {
    let publ = |what: &str| {
        raw.declare_publisher(format!("raw/{me}{what}"))
            .wait()
            .ctx("Zenoh")
    };
    let sub = |what: &str| {
        raw.declare_subscriber(format!("raw/{other}{what}"))
            .wait()
            .ctx("Zenoh")
    };
    Ok(RawLinks {
        pub64: publ("64")?,
        sub64: sub("64")?,
        pubev: publ("ev")?,
        subev: sub("ev")?,
        pub1m: publ("1m")?,
        sub1m: sub("1m")?,
    })
}

/// The next sample of `s`, polling (and yielding the core between polls).
pub fn poll_raw(s: &RawSub) -> Sample {
    loop {
        if let Ok(Some(x)) = s.try_recv() {
            return x;
        }
        std::thread::yield_now();
    }
}
