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
    // One subscriber × (queue 1 + 1 held) + 2 loans = 4 samples of 4 MiB; iceoryx2's defaults
    // (8 subscribers × (2 + 2) + 2 loans = 34 samples) would take 136 MiB.
    assert!(grown >= 4 * (4 << 20) as u64, "{grown}");
    assert!(grown < 5 * (4 << 20) as u64, "{grown}");
    assert_eq!(t.output_segment_bytes("a", &d) as u64 / (4 << 20), 4);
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
