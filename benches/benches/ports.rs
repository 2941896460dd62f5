//! Port layer (shm-ports over iceoryx2) beside raw iceoryx2 doing the same, in the same run and
//! the same setup: one process, two nodes (the writer's and the reader's), busy polling.
//! Raw iceoryx2 uses the port layer's own service type (`shm_ports::iox::PooledIpc`). Beside
//! them, `local`: the in-process ports (`LocalPorts`) that carry a connection between two
//! components of one engine.
//!
//! * `u64`: loan, write, send, receive, read, release one `u64`.
//! * `4MiB`: loan a 4 MiB slice, write its first and last word, send, receive, read both words,
//!   release (zero-copy: the cost must not depend on the size).
//! * `call`: a service call round trip: send a request, the provider receives it and answers,
//!   the caller receives the answer.
//!
//! The two-process latencies (pinned SCHED_FIFO ping-pong) are measured by
//! `cargo run --release -p opros-shm-ports --example pingpong`.

use std::hint::black_box;
use std::mem::MaybeUninit;
use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use iceoryx2::prelude::*;
use rt_executor::port::{
    InputPolicy, PayloadType, PortDecl, PortDirection, PortKind, PortPayload, PortProvider,
    ServiceDecl, ServiceMethod, Wake, WakeTarget,
};
use shm_ports::iox::PooledIpc;
use shm_ports::{Connection, LocalPorts, ShmPorts, remove_namespace};

const BIG: usize = 4 << 20;

#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[repr(align(64))]
struct Line(pub [u8; 64]);

fn decl(name: &str, dir: PortDirection, payload: PayloadType, max_len: usize) -> PortDecl {
    PortDecl {
        name: name.into(),
        kind: PortKind::Data,
        direction: dir,
        payload,
        policy: InputPolicy::Fifo { size: 1 },
        max_len,
    }
}

struct NoWake;
impl WakeTarget for NoWake {
    fn wake(&self) {}
}

struct Add;
impl ServiceMethod for Add {
    const NAME: &'static str = "add";
    type Request = u64;
    type Response = u64;
}

fn raw_config(tag: &str) -> iceoryx2::config::Config {
    let mut c = iceoryx2::config::Config::default();
    let prefix = format!("bench_{}_{tag}_", std::process::id());
    c.global.prefix = FileName::new(prefix.as_bytes()).expect("prefix");
    c
}

fn raw_node(c: &iceoryx2::config::Config) -> Node<PooledIpc> {
    NodeBuilder::new()
        .config(c)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<PooledIpc>()
        .expect("node")
}

/// The port layer beside raw iceoryx2: two transports (the writer's and the reader's) and two
/// raw nodes, shared by the groups.
fn ports(c: &mut Criterion) {
    let ns = format!("bench-{}", std::process::id());
    let conns = [
        Connection::data(("w", "small"), ("r", "small")).with_queue(InputPolicy::Fifo { size: 1 }),
        Connection::data(("w", "big"), ("r", "big")).with_queue(InputPolicy::Fifo { size: 1 }),
        Connection::service(("r", "calc"), ("w", "calc")),
    ];
    let make = || -> Arc<ShmPorts> {
        Arc::new(
            ShmPorts::builder()
                .namespace(&ns)
                .connections(conns.iter().cloned())
                .call_wait(shm_ports::CallWait::Spin)
                .create()
                .expect("transport"),
        )
    };
    let (tw, tr) = (make(), make());
    let local = LocalPorts::builder()
        .connections(conns.iter().cloned())
        .call_wait(shm_ports::CallWait::Spin)
        .create()
        .expect("local ports");
    let config = raw_config("ps");
    let (nw, nr) = (raw_node(&config), raw_node(&config));
    pubsub(c, [&tw, &tr], &local, &nw, &nr);
    call(c, [&tw, &tr], &local, &nw, &nr);
    drop((tw, tr));
    let _ = remove_namespace(&ns);
}

/// Group `pubsub`: one `u64` and 4 MiB, loaned, sent, received, read and released.
fn pubsub(
    c: &mut Criterion,
    [tw, tr]: [&ShmPorts; 2],
    local: &LocalPorts,
    nw: &Node<PooledIpc>,
    nr: &Node<PooledIpc>,
) {
    let u64t = <u64 as PortPayload>::payload_type();
    let bytes = <[u8] as PortPayload>::payload_type();
    let mut l_small = local
        .open_publisher("w", &decl("small", PortDirection::Output, u64t.clone(), 1))
        .unwrap();
    let mut l_small_in = local
        .open_subscriber(
            "r",
            &decl("small", PortDirection::Input, u64t.clone(), 1),
            None,
        )
        .unwrap();
    let mut l_big = local
        .open_publisher("w", &decl("big", PortDirection::Output, bytes.clone(), BIG))
        .unwrap();
    let mut l_big_in = local
        .open_subscriber("r", &decl("big", PortDirection::Input, bytes, BIG), None)
        .unwrap();
    let bytes = <[u8] as PortPayload>::payload_type();
    let mut small = tw
        .open_publisher("w", &decl("small", PortDirection::Output, u64t.clone(), 1))
        .unwrap();
    let mut small_in = tr
        .open_subscriber("r", &decl("small", PortDirection::Input, u64t, 1), None)
        .unwrap();
    let mut big = tw
        .open_publisher("w", &decl("big", PortDirection::Output, bytes.clone(), BIG))
        .unwrap();
    let mut big_in = tr
        .open_subscriber("r", &decl("big", PortDirection::Input, bytes, BIG), None)
        .unwrap();

    // Raw iceoryx2, sized the same way (1 publisher, 1 subscriber, queue 1).
    let svc = |n: &Node<PooledIpc>, name: &str| {
        n.service_builder(&name.try_into().unwrap())
            .publish_subscribe::<[Line]>()
            .max_publishers(1)
            .max_subscribers(1)
            .subscriber_max_buffer_size(1)
            .subscriber_max_borrowed_samples(1)
            .open_or_create()
            .unwrap()
    };
    let small_w = svc(nw, "b/small");
    let small_r = svc(nr, "b/small");
    let raw_small = small_w
        .publisher_builder()
        .initial_max_slice_len(1)
        .max_loaned_samples(1)
        .create()
        .unwrap();
    let raw_small_in = small_r.subscriber_builder().create().unwrap();
    let big_w = svc(nw, "b/big");
    let big_r = svc(nr, "b/big");
    let raw_big = big_w
        .publisher_builder()
        .initial_max_slice_len(BIG / 64)
        .max_loaned_samples(1)
        .create()
        .unwrap();
    let raw_big_in = big_r.subscriber_builder().create().unwrap();

    let mut g = c.benchmark_group("pubsub");
    let mut i = 0u64;
    g.bench_function("u64/ports", |b| {
        b.iter(|| {
            i += 1;
            let loan = small.loan(1).unwrap();
            // SAFETY: 8 writable bytes, aligned.
            unsafe { loan.ptr.cast::<u64>().as_ptr().write(i) };
            small.send(loan, 1).unwrap();
            let s = small_in.receive().unwrap().unwrap();
            // SAFETY: 8 readable bytes.
            black_box(unsafe { s.ptr.cast::<u64>().as_ptr().read() });
            small_in.release(s);
        })
    });
    g.bench_function("u64/local", |b| {
        b.iter(|| {
            i += 1;
            let loan = l_small.loan(1).unwrap();
            // SAFETY: 8 writable bytes, aligned.
            unsafe { loan.ptr.cast::<u64>().as_ptr().write(i) };
            l_small.send(loan, 1).unwrap();
            let s = l_small_in.receive().unwrap().unwrap();
            // SAFETY: 8 readable bytes.
            black_box(unsafe { s.ptr.cast::<u64>().as_ptr().read() });
            l_small_in.release(s);
        })
    });
    g.bench_function("u64/raw-iceoryx2", |b| {
        b.iter(|| {
            i += 1;
            let mut s = raw_small.loan_slice_uninit(1).unwrap();
            s.payload_mut()[0] = MaybeUninit::new(Line([i as u8; 64]));
            // SAFETY: the one element was written.
            unsafe { s.assume_init() }.send().unwrap();
            let r = raw_small_in.receive().unwrap().unwrap();
            black_box(r.payload()[0].0[0]);
        })
    });
    g.bench_function("4MiB/ports", |b| {
        b.iter(|| {
            i += 1;
            let loan = big.loan(BIG).unwrap();
            // SAFETY: BIG writable bytes.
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
            // SAFETY: BIG readable bytes.
            unsafe {
                black_box(s.ptr.cast::<u64>().as_ptr().read());
                black_box(s.ptr.as_ptr().add(BIG - 8).cast::<u64>().read_unaligned());
            }
            big_in.release(s);
        })
    });
    g.bench_function("4MiB/local", |b| {
        b.iter(|| {
            i += 1;
            let loan = l_big.loan(BIG).unwrap();
            // SAFETY: BIG writable bytes.
            unsafe {
                loan.ptr.cast::<u64>().as_ptr().write(i);
                loan.ptr
                    .as_ptr()
                    .add(BIG - 8)
                    .cast::<u64>()
                    .write_unaligned(i);
            }
            l_big.send(loan, BIG).unwrap();
            let s = l_big_in.receive().unwrap().unwrap();
            // SAFETY: BIG readable bytes.
            unsafe {
                black_box(s.ptr.cast::<u64>().as_ptr().read());
                black_box(s.ptr.as_ptr().add(BIG - 8).cast::<u64>().read_unaligned());
            }
            l_big_in.release(s);
        })
    });
    g.bench_function("4MiB/raw-iceoryx2", |b| {
        b.iter(|| {
            i += 1;
            let mut s = raw_big.loan_slice_uninit(BIG / 64).unwrap();
            let p = s.payload_mut();
            p[0] = MaybeUninit::new(Line([i as u8; 64]));
            p[BIG / 64 - 1] = MaybeUninit::new(Line([i as u8; 64]));
            // SAFETY: the ends were written; the rest are plain bytes nobody reads.
            unsafe { s.assume_init() }.send().unwrap();
            let r = raw_big_in.receive().unwrap().unwrap();
            black_box(r.payload()[0].0[0]);
            black_box(r.payload()[BIG / 64 - 1].0[0]);
        })
    });
    g.finish();

    drop((small, small_in, big, big_in));
    drop((l_small, l_small_in, l_big, l_big_in));
}

/// Group `call`: a service call round trip.
fn call(
    c: &mut Criterion,
    [tw, tr]: [&ShmPorts; 2],
    local: &LocalPorts,
    nw: &Node<PooledIpc>,
    nr: &Node<PooledIpc>,
) {
    let mut i = 0u64;
    let calc = |dir| {
        let mut d = ServiceDecl::new("calc", "Calc").method::<Add>();
        d.direction = dir;
        d
    };
    let mut server = tw
        .open_server("w", &calc(PortDirection::Provided), Wake(Arc::new(NoWake)))
        .unwrap();
    let mut client = tr.open_client("r", &calc(PortDirection::Required)).unwrap();
    let mut l_server = local
        .open_server("w", &calc(PortDirection::Provided), Wake(Arc::new(NoWake)))
        .unwrap();
    let mut l_client = local
        .open_client("r", &calc(PortDirection::Required))
        .unwrap();
    let rr_w = nw
        .service_builder(&"b/calc".try_into().unwrap())
        .request_response::<u64, u64>()
        .max_servers(1)
        .max_clients(1)
        .open_or_create()
        .unwrap();
    let rr_r = nr
        .service_builder(&"b/calc".try_into().unwrap())
        .request_response::<u64, u64>()
        .open_or_create()
        .unwrap();
    let raw_server = rr_w.server_builder().create().unwrap();
    let raw_client = rr_r.client_builder().create().unwrap();
    let mut g = c.benchmark_group("call");
    g.bench_function("round-trip/ports", |b| {
        b.iter(|| {
            i += 1;
            let loan = client.loan_request(0, 1).unwrap();
            // SAFETY: 8 writable bytes.
            unsafe { loan.ptr.cast::<u64>().as_ptr().write(i) };
            let id = client.send_request(loan, 1).unwrap();
            let req = server.receive().unwrap().unwrap();
            // SAFETY: 8 readable bytes.
            let v = unsafe { req.ptr.cast::<u64>().as_ptr().read() };
            server.respond(req, &(v + 1).to_ne_bytes()).unwrap();
            let mut out = [0u8; 8];
            loop {
                if client.poll_response(id, &mut out).unwrap().is_some() {
                    break;
                }
            }
            black_box(out);
        })
    });
    g.bench_function("round-trip/local", |b| {
        b.iter(|| {
            i += 1;
            let loan = l_client.loan_request(0, 1).unwrap();
            // SAFETY: 8 writable bytes.
            unsafe { loan.ptr.cast::<u64>().as_ptr().write(i) };
            let id = l_client.send_request(loan, 1).unwrap();
            let req = l_server.receive().unwrap().unwrap();
            // SAFETY: 8 readable bytes.
            let v = unsafe { req.ptr.cast::<u64>().as_ptr().read() };
            l_server.respond(req, &(v + 1).to_ne_bytes()).unwrap();
            let mut out = [0u8; 8];
            loop {
                if l_client.poll_response(id, &mut out).unwrap().is_some() {
                    break;
                }
            }
            black_box(out);
        })
    });
    g.bench_function("round-trip/raw-iceoryx2", |b| {
        b.iter(|| {
            i += 1;
            let pending = raw_client.send_copy(i).unwrap();
            let active = raw_server.receive().unwrap().unwrap();
            let v = *active.payload();
            active.send_copy(v + 1).unwrap();
            drop(active);
            loop {
                if let Some(r) = pending.receive().unwrap() {
                    black_box(*r.payload());
                    break;
                }
            }
        })
    });
    g.finish();
    drop((server, client, l_server, l_client));
}

criterion_group!(benches, ports);
criterion_main!(benches);
