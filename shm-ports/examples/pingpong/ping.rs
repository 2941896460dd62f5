//! ping: the measuring parent's side of each case, one function a case.

use std::io::{BufRead, BufReader};
use std::mem::MaybeUninit;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use rt_executor::port::{PortDirection, PortKind, PortProvider};
use shm_ports::ServiceThreadConfig;

use crate::{Line, calc, decl, lines, port_recv, port_send, ports, raw_node, raw_service};

pub fn measure(n: usize, mut once: impl FnMut(u64)) -> Histogram<u64> {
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

/// Runs `case`: starts pong for it, measures `n` round trips, stops pong.
pub fn run_case(ns: &str, case: &str, n: usize) -> Histogram<u64> {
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
        "ports-u64" | "ports-4MiB" | "ports-event" => ports_data(ns, case, n, big),
        "raw-u64" | "raw-4MiB" | "raw-event" => raw_data(ns, case, n, big),
        "ports-call" => ports_call(ns, n),
        "raw-call" => raw_call(ns, n),
        other => panic!("unknown case {other}"),
    };
    let _ = child.kill();
    let _ = child.wait();
    h
}

fn ports_data(ns: &str, case: &str, n: usize, big: bool) -> Histogram<u64> {
    let t = ports(ns, ServiceThreadConfig::default());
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

fn raw_data(ns: &str, case: &str, n: usize, big: bool) -> Histogram<u64> {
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

fn ports_call(ns: &str, n: usize) -> Histogram<u64> {
    let t = ports(ns, ServiceThreadConfig::default());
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

fn raw_call(ns: &str, n: usize) -> Histogram<u64> {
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
