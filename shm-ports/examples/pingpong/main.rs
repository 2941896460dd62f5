//! Round-trip latency between two pinned `SCHED_FIFO` processes, through the port layer and
//! through raw iceoryx2 with the same wait strategy, in the same run; prints p50/p99/max and the
//! ratios. Raw iceoryx2 uses the port layer's own service type (`shm_ports::iox::PooledIpc`), so
//! that neither side allocates per loan.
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
//! Then the same four cases between two components of one process (`local-*`, through
//! `LocalPorts`, see `local.rs`), each with its ratio to the raw iceoryx2 case of the run.
//!
//! `PP_RAW_FIRST=1` runs raw iceoryx2 first in each pair; `PP_CLEANUP_MS` sets the pong port
//! service thread's cleanup interval (0: none); `pingpong poll N` is the system-call check
//! (`strace -f -c`, compare N = 0 with N = 100000), `pingpong local-poll N` the same for the
//! in-process ports.
//!
//! One-way latency is taken as half the round trip. Needs `CAP_SYS_NICE` (or root) for
//! `SCHED_FIFO`; without it the run goes on as `SCHED_OTHER` and says so.

use std::sync::Arc;

use iceoryx2::prelude::*;
use rt_executor::SchedPolicy;
use rt_executor::port::{
    InputPolicy, PayloadType, PortDecl, PortDirection, PortKind, PortPayload, PortProvider,
    RawPublisher, RawSubscriber, ServiceDecl, ServiceMethod,
};
use rt_executor::realtime::{ThreadRtRequest, apply_to_current_thread};
use shm_ports::iox::PooledIpc;
use shm_ports::{CallWait, Connection, ServiceThreadConfig, ShmPorts, remove_namespace};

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

fn ports(ns: &str, thread: ServiceThreadConfig) -> Arc<ShmPorts> {
    Arc::new(
        ShmPorts::builder()
            .namespace(ns)
            .connections(conns())
            .service_thread(thread)
            .call_wait(CallWait::Spin)
            .create()
            .expect("ports"),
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

fn raw_node(ns: &str) -> Node<PooledIpc> {
    NodeBuilder::new()
        .config(&raw_config(ns))
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<PooledIpc>()
        .expect("node")
}

type RawPubSub =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<PooledIpc, [Line], ()>;

fn raw_service(node: &Node<PooledIpc>, name: &str) -> RawPubSub {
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

mod local;
mod ping;
mod pong;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("pong") {
        pong::pong(&args[2], &args[3]);
        return;
    }
    if args.get(1).map(String::as_str) == Some("local-poll") {
        local::local_poll(args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0));
        return;
    }
    if args.get(1).map(String::as_str) == Some("poll") {
        // `strace -f -c pingpong poll N`: N polls of an empty input and N u64 send+receive
        // cycles in one process; compare the counts of N = 0 and N = 100000.
        let n: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
        let ns = format!("poll{}", std::process::id());
        let t = ports(&ns, ServiceThreadConfig::default());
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
            let h = ping::run_case(&ns, case, n);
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
    // Between two components of one process (no raw counterpart: the ratio is against the
    // raw iceoryx2 case of this run between two processes).
    for (case, raw) in [
        ("local-u64", "raw-u64"),
        ("local-4MiB", "raw-4MiB"),
        ("local-event", "raw-event"),
        ("local-call", "raw-call"),
    ] {
        if !case.contains(only.as_str()) && !raw.contains(only.as_str()) {
            continue;
        }
        let h = local::run_local(case, n);
        println!(
            "{case:<12} {:>10.2} {:>10.2} {:>10.2} {:>10.2}",
            us(h.value_at_quantile(0.5)),
            us(h.value_at_quantile(0.99)),
            us(h.max()),
            us(h.value_at_quantile(0.5)) / 2.0
        );
        let v = h.value_at_quantile(0.5) as f64;
        if let Some(r) = p50.get(raw) {
            println!("  ratio {case} / {raw} (p50): {:.3}", v / r);
        }
        p50.insert(case, v);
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
