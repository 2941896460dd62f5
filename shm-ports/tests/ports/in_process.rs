//! In one process: the size of an output's segment, and the port service thread's stop.

use rt_executor::port::{InputPolicy, PortDirection, PortKind, PortPayload, PortProvider, Wake};
use shm_ports::{Connection, ShmPorts, shm_usage};
use test_kit::port_peer::WakeCounter;

use super::{Ns, decl, in_u64, out_u64, recv_all, send_u64};

#[test]
fn a_4mb_port_creates_a_small_segment() {
    let ns = Ns::new("segment");
    let conns =
        [Connection::data(("a", "big"), ("b", "big")).with_queue(InputPolicy::Fifo { size: 1 })];
    let t = ShmPorts::builder()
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
    // Two subscribers (the input and a tap's slot) × (queue 1 + 1 held) + 2 loans = 6 samples
    // of 4 MiB; iceoryx2's defaults (8 subscribers × (2 + 2) + 2 loans = 34 samples) would
    // take 136 MiB.
    assert!(grown >= 6 * (4 << 20) as u64, "{grown}");
    assert!(grown < 7 * (4 << 20) as u64, "{grown}");
    assert_eq!(t.output_segment_bytes("a", &d) as u64 / (4 << 20), 6);
}

#[test]
fn the_port_service_thread_stops_and_woken_inputs_then_refuse_to_open() {
    let ns = Ns::new("stop");
    let conns = [
        Connection::event(("a", "ev"), ("b", "ev")),
        Connection::data(("a", "out"), ("b", "in")),
    ];
    let t = ShmPorts::builder()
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
    let flag = WakeCounter::new();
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

/// Every namespace of a user shares one iceoryx2 root, where iceoryx2 names a node's
/// directory by its id alone and creates it empty before writing the node's files. Removing
/// one namespace while another creates its nodes must leave the other alone: here one thread
/// creates and drops ports (a node each time) in namespace A while another removes namespace
/// B over and over; every creation of A succeeds and A's ports still work.
#[test]
fn removing_a_namespace_leaves_the_nodes_another_namespace_is_creating_alone() {
    use std::sync::atomic::{AtomicBool, Ordering};
    let a = Ns::new("racea");
    let done = AtomicBool::new(false);
    let rounds = 300;
    std::thread::scope(|s| {
        s.spawn(|| {
            // Another namespace, removed again and again: each removal walks the shared root.
            let b = Ns::new("raceb");
            let t = ShmPorts::builder().namespace(&b.0).create().unwrap();
            drop(t);
            while !done.load(Ordering::Acquire) {
                shm_ports::remove_namespace(&b.0)
                    .unwrap_or_else(|e| panic!("removing {} beside {}: {e}", b.0, a.0));
            }
        });
        let conns = [Connection::data(("a", "out"), ("b", "in"))];
        for round in 0..rounds {
            let t = ShmPorts::builder()
                .namespace(&a.0)
                .connections(conns.clone())
                .create()
                .unwrap_or_else(|e| {
                    done.store(true, Ordering::Release);
                    panic!(
                        "round {round}: namespace {} while another was removed: {e}",
                        a.0
                    )
                });
            let mut p = t.open_publisher("a", &out_u64("out")).unwrap();
            let mut r = t
                .open_subscriber("b", &in_u64("in", InputPolicy::default()), None)
                .unwrap();
            send_u64(p.as_mut(), round);
            assert_eq!(recv_all(r.as_mut()), vec![round], "round {round}");
            drop((p, r));
            drop(t);
        }
        done.store(true, Ordering::Release);
    });
}

/// Stopping the port service thread does not depend on the namespace's files: with them
/// removed under a running engine (its runtime directory deleted), `stop` still ends the
/// thread (by the control event, or at the latest by the stop flag it polls).
#[test]
fn the_port_service_thread_stops_even_when_its_files_were_removed_under_it() {
    let ns = Ns::new("orphan");
    let t = ShmPorts::builder()
        .namespace(&ns.0)
        .connections([Connection::event(("a", "ev"), ("b", "ev"))])
        .create()
        .unwrap();
    assert!(t.service_thread_running());
    shm_ports::remove_namespace(&ns.0).unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        t.stop();
        let _ = tx.send(t.service_thread_running());
    });
    // The bound only keeps a broken stop from hanging the suite.
    let running = rx
        .recv_timeout(std::time::Duration::from_secs(120))
        .expect("stop() returned");
    assert!(!running);
}
