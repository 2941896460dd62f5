//! The same cases between two components of one process, through `LocalPorts`:
//! * `local-u64`, `local-4MiB`, `local-call`: pong is a second thread (core 1) that busy-polls,
//!   like the separate-process cases;
//! * `local-event`: pong is woken as in an engine: the event's `Wake` runs pong's handler on
//!   ping's thread (inside `send`), which replies on its data output.
//!
//! `local-poll N` is the system-call check of the in-process path (`strace -f -c`).

use std::cell::UnsafeCell;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use hdrhistogram::Histogram;
use rt_executor::port::{
    PortDirection, PortKind, PortProvider, RawPublisher, RawServer, RawSubscriber, Wake, WakeTarget,
};
use shm_ports::{CallWait, LocalPorts};

use crate::{calc, conns, decl, port_recv, port_send, rt};

fn local_ports() -> Arc<LocalPorts> {
    Arc::new(
        LocalPorts::builder()
            .connections(conns())
            .call_wait(CallWait::Spin)
            .create()
            .expect("local ports"),
    )
}

/// What a woken pong does on the sender's thread: its ports, filled after they are opened.
struct Inline {
    busy: AtomicBool,
    ports: UnsafeCell<Option<InlinePorts>>,
}

enum InlinePorts {
    /// Echo each event on the data output.
    Echo(Box<dyn RawSubscriber>, Box<dyn RawPublisher>, bool),
    /// Answer each call with its argument + 1.
    Serve(Box<dyn RawServer>),
}

// SAFETY: `ports` is touched only inside `wake` while `busy` is held (an acquire swap from
// false), and by `fill` before any send can call `wake` from another thread (the example sends
// from one thread only); so no two threads ever access it at once.
unsafe impl Sync for Inline {}

impl Inline {
    fn new() -> Arc<Inline> {
        Arc::new(Inline {
            busy: AtomicBool::new(false),
            ports: UnsafeCell::new(None),
        })
    }

    fn fill(&self, p: InlinePorts) {
        while self.busy.swap(true, Ordering::Acquire) {
            std::hint::spin_loop();
        }
        // SAFETY: `busy` is held (see the `Sync` impl).
        unsafe { *self.ports.get() = Some(p) };
        self.busy.store(false, Ordering::Release);
    }
}

impl WakeTarget for Inline {
    fn wake(&self) {
        if self.busy.swap(true, Ordering::Acquire) {
            return;
        }
        // SAFETY: `busy` is held (see the `Sync` impl).
        match unsafe { &mut *self.ports.get() } {
            Some(InlinePorts::Echo(sub, out, big)) => {
                while let Some(v) = port_recv(sub.as_mut(), false) {
                    port_send(out.as_mut(), *big, v);
                }
            }
            Some(InlinePorts::Serve(srv)) => {
                while let Ok(Some(r)) = srv.receive() {
                    // SAFETY: the request holds a u64.
                    let v = unsafe { r.ptr.cast::<u64>().as_ptr().read() };
                    let _ = srv.respond(r, &(v + 1).to_ne_bytes());
                }
            }
            None => {}
        }
        self.busy.store(false, Ordering::Release);
    }
}

/// Runs a `local-*` case for `n` round trips.
pub fn run_local(case: &str, n: usize) -> Histogram<u64> {
    let t = local_ports();
    let big = case.contains("4MiB");
    let stop = Arc::new(AtomicBool::new(false));
    let mut pong = None;
    let h = match case {
        "local-u64" | "local-4MiB" => {
            let mut o = t
                .open_publisher(
                    "ping",
                    &decl("out", PortKind::Data, PortDirection::Output, big),
                )
                .unwrap();
            let mut i = t
                .open_subscriber(
                    "ping",
                    &decl("in", PortKind::Data, PortDirection::Input, big),
                    None,
                )
                .unwrap();
            let mut pi = t
                .open_subscriber(
                    "pong",
                    &decl("in", PortKind::Data, PortDirection::Input, big),
                    None,
                )
                .unwrap();
            let mut po = t
                .open_publisher(
                    "pong",
                    &decl("out", PortKind::Data, PortDirection::Output, big),
                )
                .unwrap();
            let s = stop.clone();
            pong = Some(std::thread::spawn(move || {
                let _ = rt(1);
                while !s.load(Ordering::Relaxed) {
                    if let Some(v) = port_recv(pi.as_mut(), big) {
                        port_send(po.as_mut(), big, v);
                    }
                }
            }));
            std::thread::sleep(Duration::from_millis(100));
            crate::ping::measure(n, |v| {
                port_send(o.as_mut(), big, v);
                loop {
                    if let Some(r) = port_recv(i.as_mut(), big) {
                        assert_eq!(r, v);
                        break;
                    }
                }
            })
        }
        "local-event" => {
            let inline = Inline::new();
            let mut o = t
                .open_publisher(
                    "ping",
                    &decl("ev", PortKind::Event, PortDirection::Output, false),
                )
                .unwrap();
            let mut i = t
                .open_subscriber(
                    "ping",
                    &decl("in", PortKind::Data, PortDirection::Input, false),
                    None,
                )
                .unwrap();
            let pi = t
                .open_subscriber(
                    "pong",
                    &decl("ev", PortKind::Event, PortDirection::Input, false),
                    Some(Wake(inline.clone())),
                )
                .unwrap();
            let po = t
                .open_publisher(
                    "pong",
                    &decl("out", PortKind::Data, PortDirection::Output, false),
                )
                .unwrap();
            inline.fill(InlinePorts::Echo(pi, po, false));
            crate::ping::measure(n, |v| {
                port_send(o.as_mut(), false, v);
                loop {
                    if let Some(r) = port_recv(i.as_mut(), false) {
                        assert_eq!(r, v);
                        break;
                    }
                }
            })
        }
        "local-call" => {
            let mut c = t
                .open_client("ping", &calc(PortDirection::Required))
                .unwrap();
            let idle = Inline::new();
            let mut srv = t
                .open_server("pong", &calc(PortDirection::Provided), Wake(idle))
                .unwrap();
            let s = stop.clone();
            pong = Some(std::thread::spawn(move || {
                let _ = rt(1);
                while !s.load(Ordering::Relaxed) {
                    if let Ok(Some(r)) = srv.receive() {
                        // SAFETY: the request holds a u64.
                        let v = unsafe { r.ptr.cast::<u64>().as_ptr().read() };
                        let _ = srv.respond(r, &(v + 1).to_ne_bytes());
                    }
                }
            }));
            std::thread::sleep(Duration::from_millis(100));
            crate::ping::measure(n, |v| call(c.as_mut(), v))
        }
        other => panic!("unknown case {other}"),
    };
    stop.store(true, Ordering::Relaxed);
    if let Some(p) = pong {
        p.join().expect("pong thread");
    }
    h
}

fn call(c: &mut dyn rt_executor::port::RawClient, v: u64) {
    let loan = c.loan_request(0, 1).unwrap();
    // SAFETY: 8 writable bytes.
    unsafe { loan.ptr.cast::<u64>().as_ptr().write(v) };
    let id = c.send_request(loan, 1).unwrap();
    let mut out = [0u8; 8];
    c.wait_response(id, &mut out, Duration::from_secs(5))
        .unwrap();
    assert_eq!(u64::from_ne_bytes(out), v + 1);
}

/// `strace -f -c pingpong local-poll N`: N rounds, each an empty poll, a u64 send+receive, an
/// event whose receiver runs inline and echoes it, and a call served inline, in one process;
/// compare the counts of N = 0 and N = 100000.
pub fn local_poll(n: u64) {
    let t = local_ports();
    let echo = Inline::new();
    let serve = Inline::new();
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
    let mut ev = t
        .open_publisher(
            "ping",
            &decl("ev", PortKind::Event, PortDirection::Output, false),
        )
        .unwrap();
    let pev = t
        .open_subscriber(
            "pong",
            &decl("ev", PortKind::Event, PortDirection::Input, false),
            Some(Wake(echo.clone())),
        )
        .unwrap();
    let pout = t
        .open_publisher(
            "pong",
            &decl("out", PortKind::Data, PortDirection::Output, false),
        )
        .unwrap();
    let mut back = t
        .open_subscriber(
            "ping",
            &decl("in", PortKind::Data, PortDirection::Input, false),
            None,
        )
        .unwrap();
    echo.fill(InlinePorts::Echo(pev, pout, false));
    let mut c = t
        .open_client("ping", &calc(PortDirection::Required))
        .unwrap();
    let srv = t
        .open_server("pong", &calc(PortDirection::Provided), Wake(serve.clone()))
        .unwrap();
    serve.fill(InlinePorts::Serve(srv));
    let mut round = |k: u64| {
        assert!(port_recv(i.as_mut(), false).is_none());
        port_send(o.as_mut(), false, k);
        assert_eq!(port_recv(i.as_mut(), false), Some(k));
        port_send(ev.as_mut(), false, k);
        assert_eq!(port_recv(back.as_mut(), false), Some(k));
        call(c.as_mut(), k);
    };
    round(0);
    for k in 0..n {
        round(k);
    }
    println!("{n} rounds of poll, send+receive, inline event and inline call");
}
