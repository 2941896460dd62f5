//! pong: the echoing child, one function a case; each prints `ready` once its ports are open,
//! then echoes until it is killed.

use std::io::Write;
use std::mem::MaybeUninit;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use iceoryx2::prelude::*;
use rt_executor::SchedPolicy;
use rt_executor::port::{
    PortDirection, PortKind, PortProvider, RawPublisher, RawSubscriber, Wake, WakeTarget,
};
use shm_ports::ServiceThreadConfig;
use shm_ports::iox::PooledIpc;

use crate::{PRIO, calc, decl, lines, port_recv, port_send, ports, raw_node, raw_service, rt};

/// Runs the pong side of `case`.
pub fn pong(ns: &str, case: &str) {
    let big = case.contains("4MiB");
    match case {
        "ports-u64" | "ports-4MiB" => ports_data(ns, big),
        "raw-u64" | "raw-4MiB" => raw_data(ns, big),
        "ports-event" => ports_event(ns),
        "raw-event" => raw_event(ns),
        "ports-call" => ports_call(ns),
        "raw-call" => raw_call(ns),
        other => panic!("unknown case {other}"),
    }
}

fn ready() {
    println!("ready");
    let _ = std::io::stdout().flush();
}

struct Echo {
    input: Mutex<Box<dyn RawSubscriber>>,
    output: Mutex<Box<dyn RawPublisher>>,
}
impl WakeTarget for Echo {
    fn wake(&self) {
        let (Ok(mut i), Ok(mut o)) = (self.input.lock(), self.output.lock()) else {
            return;
        };
        while let Some(v) = port_recv(i.as_mut(), false) {
            port_send(o.as_mut(), false, v);
        }
    }
}

fn ports_data(ns: &str, big: bool) {
    let rt = rt(1);
    let t = ports(ns, ServiceThreadConfig::default());
    let mut i = t
        .open_subscriber(
            "pong",
            &decl("in", PortKind::Data, PortDirection::Input, big),
            None,
        )
        .unwrap();
    let mut o = t
        .open_publisher(
            "pong",
            &decl("out", PortKind::Data, PortDirection::Output, big),
        )
        .unwrap();
    eprintln!("pong: {rt}");
    ready();
    loop {
        if let Some(v) = port_recv(i.as_mut(), big) {
            port_send(o.as_mut(), big, v);
        }
    }
}

fn raw_data(ns: &str, big: bool) {
    let rt = rt(1);
    let n = raw_node(ns);
    let si = raw_service(&n, "pp/in");
    let so = raw_service(&n, "pp/out");
    let sub = si.subscriber_builder().create().unwrap();
    let publ = so
        .publisher_builder()
        .initial_max_slice_len(lines(big))
        .max_loaned_samples(1)
        .create()
        .unwrap();
    eprintln!("pong: {rt}");
    ready();
    loop {
        if let Some(r) = sub.receive().unwrap() {
            let first = r.payload()[0];
            let last = r.payload()[lines(big) - 1];
            drop(r);
            let mut s = publ.loan_slice_uninit(lines(big)).unwrap();
            s.payload_mut()[0] = MaybeUninit::new(first);
            s.payload_mut()[lines(big) - 1] = MaybeUninit::new(last);
            // SAFETY: the ends were written; the rest are plain bytes nobody reads.
            unsafe { s.assume_init() }.send().unwrap();
        }
    }
}

fn ports_event(ns: &str) {
    let t = ports(
        ns,
        ServiceThreadConfig {
            policy: SchedPolicy::Fifo,
            priority: PRIO,
            core: Some(1),
            cleanup_interval: Duration::from_millis(
                std::env::var("PP_CLEANUP_MS")
                    .ok()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or(500),
            ),
            ..ServiceThreadConfig::default()
        },
    );
    let o = t
        .open_publisher(
            "pong",
            &decl("out", PortKind::Data, PortDirection::Output, false),
        )
        .unwrap();
    // The subscriber is opened first without a wake, then the Echo gets it.
    let echo = Arc::new(Echo {
        input: Mutex::new(Box::new(NullSub)),
        output: Mutex::new(o),
    });
    let i = t
        .open_subscriber(
            "pong",
            &decl("ev", PortKind::Event, PortDirection::Input, false),
            Some(Wake(echo.clone())),
        )
        .unwrap();
    *echo.input.lock().unwrap() = i;
    std::thread::sleep(Duration::from_millis(50));
    if let Ok(g) = t.service_thread_stats().obtained.lock()
        && let Some(o) = g.as_ref()
    {
        eprintln!(
            "pong: port service thread {} {} core {:?}",
            o.policy, o.priority, o.core
        );
    }
    ready();
    std::thread::sleep(Duration::from_secs(3600));
}

fn raw_event(ns: &str) {
    let rt = rt(1);
    let n = raw_node(ns);
    let si = raw_service(&n, "pp/in");
    let so = raw_service(&n, "pp/out");
    let ev = n
        .service_builder(&"pp/in".try_into().unwrap())
        .event()
        .open_or_create()
        .unwrap();
    let listener = ev.listener_builder().create().unwrap();
    let sub = si.subscriber_builder().create().unwrap();
    let publ = so
        .publisher_builder()
        .initial_max_slice_len(1)
        .max_loaned_samples(1)
        .create()
        .unwrap();
    let ws = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<PooledIpc>()
        .unwrap();
    let g = ws.attach_notification(&listener).unwrap();
    eprintln!("pong: {rt}");
    ready();
    loop {
        let _ = ws.wait_and_process_once(|id| {
            if id.has_event_from(&g) {
                let _ = listener.try_wait(|_| {});
                while let Some(r) = sub.receive().unwrap() {
                    let v = r.payload()[0];
                    drop(r);
                    let mut s = publ.loan_slice_uninit(1).unwrap();
                    s.payload_mut()[0] = MaybeUninit::new(v);
                    // SAFETY: written above.
                    unsafe { s.assume_init() }.send().unwrap();
                }
            }
            CallbackProgression::Continue
        });
    }
}

fn ports_call(ns: &str) {
    let rt = rt(1);
    let t = ports(ns, ServiceThreadConfig::default());
    struct Nop;
    impl WakeTarget for Nop {
        fn wake(&self) {}
    }
    let mut s = t
        .open_server("pong", &calc(PortDirection::Provided), Wake(Arc::new(Nop)))
        .unwrap();
    eprintln!("pong: {rt}");
    ready();
    loop {
        if let Some(req) = s.receive().unwrap() {
            // SAFETY: 8 readable bytes.
            let v = unsafe { req.ptr.cast::<u64>().as_ptr().read() };
            s.respond(req, &(v + 1).to_ne_bytes()).unwrap();
        }
    }
}

fn raw_call(ns: &str) {
    let rt = rt(1);
    let n = raw_node(ns);
    let rr = n
        .service_builder(&"pp/calc".try_into().unwrap())
        .request_response::<u64, u64>()
        .max_servers(1)
        .max_clients(1)
        .open_or_create()
        .unwrap();
    let server = rr.server_builder().create().unwrap();
    eprintln!("pong: {rt}");
    ready();
    loop {
        if let Some(a) = server.receive().unwrap() {
            let v = *a.payload();
            a.send_copy(v + 1).unwrap();
        }
    }
}

struct NullSub;
impl RawSubscriber for NullSub {
    fn receive(
        &mut self,
    ) -> Result<Option<rt_executor::port::RawSample>, rt_executor::port::PortReceiveError> {
        Ok(None)
    }
    fn release(&mut self, _: rt_executor::port::RawSample) {}
    fn counters(&self) -> &Arc<rt_executor::port::PortCounters> {
        static C: std::sync::OnceLock<Arc<rt_executor::port::PortCounters>> =
            std::sync::OnceLock::new();
        C.get_or_init(Arc::default)
    }
}
