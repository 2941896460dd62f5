//! `RoutedPorts`: each connection to its backend.

#[cfg(feature = "remote")]
mod with_zenoh {
    use std::sync::Arc;
    use std::sync::atomic::Ordering;
    use std::time::{Duration, Instant};

    use rt_executor::port::{InputPolicy, PortDirection, PortProvider, Wake};
    use shm_ports::{Connection, Route, ShmPorts, ZenohPorts, remove_namespace};
    use test_kit::port_peer::calc::AddReq;
    use test_kit::port_peer::{REPLY_WAIT, WakeCounter};

    use crate::conformance::{Backend, Zenoh, free_port};
    use crate::{Ns, calc, in_u64, out_u64, recv_all, send_u64, seq};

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

    /// Two "processes" (providers) of one application: `a`, `b`, `d` on host 1, `c` on host 2.
    /// `a.out` has a local input (`b.in`, shared memory) and a remote one (`c.in`, Zenoh): it
    /// publishes on both. `d.in` has a local output (`a.o2`) and a remote one (`c.o`): it receives
    /// both over Zenoh. `a.calc` has a local caller (`b.req`) and a remote one (`c.req`): it serves
    /// both.
    #[test]
    fn routed_ports_send_each_connection_to_its_backend() {
        use shm_ports::RoutedPorts;
        let ns = Ns::new("routed");
        let conns = vec![
            Connection::data(("a", "out"), ("b", "in")),
            Connection::data(("a", "out"), ("c", "in")).over(Route::Zenoh),
            Connection::data(("a", "o2"), ("d", "in")),
            Connection::data(("c", "o"), ("d", "in")).over(Route::Zenoh),
            Connection::service(("b", "req"), ("a", "calc")),
            Connection::service(("c", "req"), ("a", "calc")).over(Route::Zenoh),
        ];
        let port = free_port();
        let host1 = RoutedPorts::builder()
            .shm(ShmPorts::builder().namespace(&ns.0))
            .zenoh(
                ZenohPorts::builder()
                    .application(&ns.0)
                    .listen([format!("tcp/127.0.0.1:{port}")]),
            )
            .connections(conns.clone())
            .local_components(["a", "b", "d"])
            .create()
            .unwrap();
        let host2 = RoutedPorts::builder()
            .shm(ShmPorts::builder().namespace(&format!("{}-2", ns.0)))
            .zenoh(
                ZenohPorts::builder()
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
        let flag = WakeCounter::new();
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
}

/// Built without the `remote` feature: a table without Zenoh connections works as before, and a
/// connection with an end here that needs Zenoh is refused when the ports are created, naming it.
#[cfg(not(feature = "remote"))]
#[test]
fn without_the_remote_feature_a_zenoh_connection_is_refused_at_creation() {
    use rt_executor::port::{InputPolicy, PortProvider};
    use shm_ports::{Connection, Route, RoutedPorts, RoutedPortsError, ShmPorts};

    use crate::{Ns, in_u64, out_u64, recv_all, send_u64};

    let ns = Ns::new("noremote");
    let local = [Connection::data(("a", "out"), ("b", "in"))];
    let ports = RoutedPorts::builder()
        .shm(ShmPorts::builder().namespace(&ns.0))
        .connections(local.clone())
        .create()
        .expect("same-host ports need no Zenoh");
    let mut out = ports.open_publisher("a", &out_u64("out")).unwrap();
    let mut input = ports
        .open_subscriber("b", &in_u64("in", InputPolicy::Fifo { size: 4 }), None)
        .unwrap();
    send_u64(out.as_mut(), 7);
    assert_eq!(recv_all(input.as_mut()), vec![7]);
    drop((out, input, ports));

    let remote = [Connection::data(("a", "out"), ("c", "in")).over(Route::Zenoh)];
    let all = local.iter().cloned().chain(remote.iter().cloned());
    let err = RoutedPorts::builder()
        .shm(ShmPorts::builder().namespace(&ns.0))
        .connections(all.clone())
        .local_components(["a"])
        .create()
        .expect_err("a.out -> c.in needs Zenoh");
    assert!(
        matches!(&err, RoutedPortsError::RemoteDisabled { connection } if connection == "a.out -> c.in"),
        "{err:?}"
    );
    let text = err.to_string();
    assert!(
        text.contains("built without the `remote` feature") && text.contains("a.out -> c.in"),
        "{text}"
    );
    // A process with no end of the remote connection needs no Zenoh.
    RoutedPorts::builder()
        .shm(ShmPorts::builder().namespace(&ns.0))
        .connections(all)
        .local_components(["b"])
        .create()
        .expect("b has no remote connection");
}

/// Two processes of one host: `a` and `b` in one (`p1`), `x` in the other (`p2`).
/// * `a.out` has a same-process input (`b.in`, `local`) and another process's (`x.in`,
///   iceoryx2): it publishes on both, and each input receives every sample once.
/// * `b.mix` receives from `a.o2` (`local`) and from `x.o` (iceoryx2): it stays on iceoryx2, and
///   receives both.
/// * `a.calc` has a same-process caller (`b.calc`, `local`) and another process's (`x.calc`): it
///   serves both.
#[test]
fn routed_ports_carry_same_process_connections_in_process() {
    use rt_executor::port::{InputPolicy, PortDirection, PortProvider, Wake};
    use shm_ports::{Connection, Route, RoutedPorts};
    use test_kit::port_peer::WakeCounter;
    use test_kit::port_peer::calc::AddReq;

    use crate::{Ns, calc, in_u64, out_u64, recv_all, send_u64};

    let ns = Ns::new("routed-local");
    let fifo = InputPolicy::Fifo { size: 8 };
    let conns = vec![
        Connection::data(("a", "out"), ("b", "in"))
            .over(Route::Local)
            .with_queue(fifo),
        Connection::data(("a", "out"), ("x", "in")).with_queue(fifo),
        Connection::data(("a", "o2"), ("b", "mix"))
            .over(Route::Local)
            .with_queue(fifo),
        Connection::data(("x", "o"), ("b", "mix")).with_queue(fifo),
        Connection::service(("b", "calc"), ("a", "calc")).over(Route::Local),
        Connection::service(("x", "calc"), ("a", "calc")),
    ];
    let make = |here: &[&str]| {
        RoutedPorts::builder()
            .shm(shm_ports::ShmPorts::builder().namespace(&ns.0))
            .connections(conns.clone())
            .local_components(here.iter().copied())
            .create()
            .unwrap()
    };
    let (p1, p2) = (make(&["a", "b"]), make(&["x"]));
    // Only the two same-process connections that no other process shares an input with.
    let local: Vec<String> = p1
        .local()
        .table()
        .connections()
        .iter()
        .map(|c| format!("{} -> {}", c.from, c.to))
        .collect();
    assert_eq!(local, vec!["a.out -> b.in", "b.calc -> a.calc"]);
    assert!(p2.local().table().connections().is_empty());

    let mut out = p1.open_publisher("a", &out_u64("out")).unwrap();
    let mut b_in = p1.open_subscriber("b", &in_u64("in", fifo), None).unwrap();
    let mut x_in = p2.open_subscriber("x", &in_u64("in", fifo), None).unwrap();
    let mut o2 = p1.open_publisher("a", &out_u64("o2")).unwrap();
    let mut xo = p2.open_publisher("x", &out_u64("o")).unwrap();
    let mut mix = p1.open_subscriber("b", &in_u64("mix", fifo), None).unwrap();
    for v in 0..5 {
        send_u64(out.as_mut(), v);
    }
    assert_eq!(recv_all(b_in.as_mut()), vec![0, 1, 2, 3, 4]);
    assert_eq!(recv_all(x_in.as_mut()), vec![0, 1, 2, 3, 4]);
    assert_eq!(out.counters().snapshot().sent, 5);
    send_u64(o2.as_mut(), 10);
    send_u64(xo.as_mut(), 20);
    send_u64(o2.as_mut(), 11);
    assert_eq!(recv_all(mix.as_mut()), vec![10, 20, 11]);

    let mut server = p1
        .open_server(
            "a",
            &calc("calc", PortDirection::Provided),
            Wake(WakeCounter::new()),
        )
        .unwrap();
    let mut local_caller = p1
        .open_client("b", &calc("calc", PortDirection::Required))
        .unwrap();
    let mut other_caller = p2
        .open_client("x", &calc("calc", PortDirection::Required))
        .unwrap();
    let until = std::time::Instant::now() + test_kit::port_peer::REPLY_WAIT;
    while !other_caller.is_connected() && std::time::Instant::now() < until {
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    let mut calls = Vec::new();
    for (c, a) in [(&mut local_caller, 1u64), (&mut other_caller, 2u64)] {
        let loan = c.loan_request(0, 1).unwrap();
        // SAFETY: room and alignment for an AddReq.
        unsafe {
            loan.ptr
                .cast::<AddReq>()
                .as_ptr()
                .write(AddReq { a, b: 100 })
        };
        calls.push(c.send_request(loan, 1).unwrap());
    }
    let mut served = 0;
    while served < 2 {
        assert!(std::time::Instant::now() < until, "the calls never arrived");
        if let Some(r) = server.receive().unwrap() {
            // SAFETY: the request holds an AddReq.
            let v = unsafe { r.ptr.cast::<AddReq>().as_ptr().read() };
            server.respond(r, &(v.a + v.b).to_ne_bytes()).unwrap();
            served += 1;
        } else {
            std::thread::yield_now();
        }
    }
    let mut buf = [0u8; 8];
    let wait = test_kit::port_peer::REPLY_WAIT;
    assert_eq!(local_caller.wait_response(calls[0], &mut buf, wait), Ok(8));
    assert_eq!(u64::from_ne_bytes(buf), 101);
    assert_eq!(other_caller.wait_response(calls[1], &mut buf, wait), Ok(8));
    assert_eq!(u64::from_ne_bytes(buf), 102);
}
