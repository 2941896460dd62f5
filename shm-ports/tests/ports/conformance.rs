//! The conformance suite: one set of behaviours, run against every backend.

use std::sync::Arc;
use std::time::{Duration, Instant};

use rt_executor::port::{
    InputPolicy, PortCountersSnapshot, PortDirection, PortKind, PortOpenError, PortPayload,
    PortProvider, RawSubscriber, Wake,
};
use shm_ports::{Connection, LocalPorts, ShmPorts};
use test_kit::port_peer::calc::AddReq;
use test_kit::port_peer::{REPLY_WAIT, WakeCounter};

use super::{Ns, calc, decl, in_u64, out_u64, recv_all, send_u64};

/// A port backend under test: makes a provider (one per simulated process) for a namespace.
pub(crate) trait Backend {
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

pub(crate) struct Iceoryx;

impl Backend for Iceoryx {
    type P = ShmPorts;

    fn provider(ns: &str, connections: &[Connection]) -> Arc<ShmPorts> {
        Arc::new(
            ShmPorts::builder()
                .namespace(ns)
                .connections(connections.iter().cloned())
                .create()
                .expect("ports"),
        )
    }
}

/// The in-process ports: one provider per namespace (both "processes" are this one).
pub(crate) struct Local;

impl Backend for Local {
    type P = LocalPorts;

    fn provider(ns: &str, connections: &[Connection]) -> Arc<LocalPorts> {
        static PORTS: std::sync::Mutex<Vec<(String, Arc<LocalPorts>)>> =
            std::sync::Mutex::new(Vec::new());
        let mut g = PORTS.lock().unwrap();
        if let Some((_, p)) = g.iter().find(|(n, _)| n == ns) {
            return p.clone();
        }
        let p = Arc::new(
            LocalPorts::builder()
                .connections(connections.iter().cloned())
                .create()
                .expect("local ports"),
        );
        g.push((ns.to_string(), p.clone()));
        p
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
    let flag = WakeCounter::new();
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
    let attached = flag.wait_for(1, REPLY_WAIT);
    send_u64(out.as_mut(), 42);
    assert!(
        flag.wait_for(attached + 1, REPLY_WAIT) > attached,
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

fn conformance_service_round_trip<B: Backend>() {
    let ns = Ns::new("conf-svc");
    let conns = [Connection::service(("cli", "calc"), ("srv", "calc"))];
    let pa = B::provider(&ns.0, &conns);
    let pb = B::provider(&ns.0, &conns);
    let flag = WakeCounter::new();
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
    assert!(
        flag.wait_for(1, REPLY_WAIT) >= 1,
        "the request woke the provider"
    );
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

#[cfg(feature = "remote")]
pub(crate) use zenoh::{Zenoh, free_port};

#[cfg(feature = "remote")]
mod zenoh {
    use super::*;
    use shm_ports::{Route, ZenohPorts};
    use std::sync::Mutex;

    /// Zenoh in one process: the first provider of a namespace listens on a free loopback port,
    /// the later ones connect to it (and wait until they are connected).
    pub(crate) struct Zenoh;

    impl Zenoh {
        /// The provider, with outputs that wait (`Block`) or drop (`Drop`, the default) when
        /// the link is congested.
        pub(crate) fn with_congestion(
            ns: &str,
            connections: &[Connection],
            congestion: ::zenoh::qos::CongestionControl,
        ) -> Arc<ZenohPorts> {
            static PORTS: Mutex<Vec<(String, u16)>> = Mutex::new(Vec::new());
            let conns: Vec<Connection> = connections
                .iter()
                .cloned()
                .map(|c| c.over(Route::Zenoh))
                .collect();
            let b = ZenohPorts::builder()
                .application(ns)
                .connections(conns)
                .congestion(congestion);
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
                    panic!("no Zenoh ports could listen: {last:?}")
                }
                Some(port) => {
                    let t = b
                        .connect([format!("tcp/127.0.0.1:{port}")])
                        .create()
                        .expect("zenoh ports");
                    assert!(
                        t.wait_for_peers(1, REPLY_WAIT),
                        "the providers never connected"
                    );
                    Arc::new(t)
                }
            }
        }
    }

    impl Backend for Zenoh {
        type P = ZenohPorts;

        fn provider(ns: &str, connections: &[Connection]) -> Arc<ZenohPorts> {
            Zenoh::with_congestion(ns, connections, ::zenoh::qos::CongestionControl::Drop)
        }

        fn wait_ports(p: &ZenohPorts, component: &str, port: &str, n: usize) {
            assert!(
                p.wait_for_ports(component, port, n, REPLY_WAIT),
                "{component}.{port} never saw its {n} peers"
            );
        }

        fn wait_remote(p: &ZenohPorts, component: &str, port: &str) {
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
    pub(crate) fn free_port() -> u16 {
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

#[test]
fn conformance_local_policies() {
    conformance_fifo_lifo_last::<Local>();
}

#[test]
fn conformance_local_events() {
    conformance_event_wakes::<Local>();
}

#[test]
fn conformance_local_type_mismatch() {
    conformance_type_mismatch::<Local>();
}

#[test]
fn conformance_local_services() {
    conformance_service_round_trip::<Local>();
}
