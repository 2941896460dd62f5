//! The in-process ports beyond the conformance suite: zero-copy fan-out and its reference
//! counts, merged sources, the life of calls (timeout, cancel, a provider that goes, a parked
//! caller), zero allocations in steady state, and `on_event`/`on_request` run on the sender's
//! thread by a real container.

use std::sync::{Arc, Mutex};
use std::thread::ThreadId;
use std::time::{Duration, Instant};

use rt_executor::port::{
    Event, InputPolicy, MethodId, OutputPort, PortCallError, PortDirection, PortKind,
    PortOpenError, PortPayload, PortProvider, PortSendError, RequiredPort, ServiceRequest, Wake,
};
use rt_executor::{
    Component, ComponentResult, ComponentSpec, Container, ContainerConfig, Context, ExecutionMode,
};
use shm_ports::{CallWait, Connection, LocalPorts};
use test_kit::port_peer::calc::{Add, AddReq};
use test_kit::port_peer::{REPLY_WAIT, WakeCounter};

use super::{calc, count_allocs, decl, in_u64, out_u64, recv_all, send_u64};

fn ports(conns: &[Connection]) -> LocalPorts {
    LocalPorts::builder()
        .connections(conns.iter().cloned())
        .create()
        .unwrap()
}

fn bytes_decl(
    name: &str,
    dir: PortDirection,
    max: usize,
    policy: InputPolicy,
) -> rt_executor::port::PortDecl {
    let mut d = decl(
        name,
        PortKind::Data,
        dir,
        <[u8] as PortPayload>::payload_type(),
        policy,
    );
    d.max_len = max;
    d
}

#[test]
fn local_fan_out_shares_one_sample_until_its_last_reader_releases_it() {
    const BIG: usize = 4 << 20;
    let conns = [
        Connection::data(("a", "big"), ("b", "big")).with_queue(InputPolicy::Fifo { size: 1 }),
        Connection::data(("a", "big"), ("c", "big")).with_queue(InputPolicy::Fifo { size: 1 }),
    ];
    let p = ports(&conns);
    let mut out = p
        .open_publisher(
            "a",
            &bytes_decl("big", PortDirection::Output, BIG, InputPolicy::default()),
        )
        .unwrap();
    let fifo1 = InputPolicy::Fifo { size: 1 };
    let mut b = p
        .open_subscriber(
            "b",
            &bytes_decl("big", PortDirection::Input, BIG, fifo1),
            None,
        )
        .unwrap();
    let mut c = p
        .open_subscriber(
            "c",
            &bytes_decl("big", PortDirection::Input, BIG, fifo1),
            None,
        )
        .unwrap();
    let send = |out: &mut Box<dyn rt_executor::port::RawPublisher>, v: u8| {
        let loan = out.loan(BIG).unwrap();
        assert!(loan.bytes >= BIG);
        assert_eq!(loan.ptr.as_ptr() as usize % 64, 0);
        // SAFETY: the loan holds BIG writable bytes.
        unsafe {
            loan.ptr.as_ptr().write(v);
            loan.ptr.as_ptr().add(BIG - 1).write(v);
        }
        let at = loan.ptr.as_ptr() as usize;
        out.send(loan, BIG).unwrap();
        at
    };
    let at = send(&mut out, 1);
    let held = b.receive().unwrap().unwrap();
    let other = c.receive().unwrap().unwrap();
    // Zero-copy and shared: both inputs read the very memory the writer wrote.
    assert_eq!(
        (held.ptr.as_ptr() as usize, other.ptr.as_ptr() as usize),
        (at, at)
    );
    assert_eq!(held.bytes, BIG);
    c.release(other);
    // While `b` holds sample 1, the writer keeps sending; the queues drop what they cannot hold,
    // and the held sample is never reused.
    for v in 2..200u8 {
        let w = send(&mut out, v);
        assert_ne!(w, at, "a held sample was loaned again");
    }
    // SAFETY: `held` is still held: BIG readable bytes.
    unsafe {
        assert_eq!(held.ptr.as_ptr().read(), 1);
        assert_eq!(held.ptr.as_ptr().add(BIG - 1).read(), 1);
    }
    b.release(held);
    let s = b.receive().unwrap().unwrap();
    // SAFETY: BIG readable bytes.
    assert_eq!(unsafe { s.ptr.as_ptr().read() }, 199);
    b.release(s);
    assert_eq!(b.counters().snapshot().dropped, 197);
    // Two loans at once at most; the third is refused and counted, never allocated.
    let l1 = out.loan(BIG).unwrap();
    let l2 = out.loan(BIG).unwrap();
    assert_eq!(out.loan(BIG).unwrap_err(), PortSendError::OutOfSamples);
    assert!(matches!(
        out.loan(BIG + 1),
        Err(PortSendError::TooLarge { .. })
    ));
    assert_eq!(out.counters().snapshot().send_failures, 2);
    out.discard(l1);
    out.discard(l2);
    assert_eq!(out.counters().snapshot().sent, 199);
}

#[test]
fn local_inputs_merge_their_outputs_in_send_order() {
    let conns = [
        Connection::data(("a", "out"), ("f", "in")).with_queue(InputPolicy::Fifo { size: 8 }),
        Connection::data(("b", "out"), ("f", "in")).with_queue(InputPolicy::Fifo { size: 8 }),
        Connection::data(("a", "out"), ("s", "in")).with_queue(InputPolicy::Last),
        Connection::data(("b", "out"), ("s", "in")).with_queue(InputPolicy::Last),
        Connection::data(("a", "out"), ("l", "in")).with_queue(InputPolicy::Lifo { size: 3 }),
        Connection::data(("b", "out"), ("l", "in")).with_queue(InputPolicy::Lifo { size: 3 }),
    ];
    let p = ports(&conns);
    let mut a = p.open_publisher("a", &out_u64("out")).unwrap();
    let mut b = p.open_publisher("b", &out_u64("out")).unwrap();
    let mut f = p
        .open_subscriber("f", &in_u64("in", InputPolicy::Fifo { size: 8 }), None)
        .unwrap();
    let mut s = p
        .open_subscriber("s", &in_u64("in", InputPolicy::Last), None)
        .unwrap();
    let mut l = p
        .open_subscriber("l", &in_u64("in", InputPolicy::Lifo { size: 3 }), None)
        .unwrap();
    for v in [1, 2, 3, 4, 5] {
        send_u64(a.as_mut(), v * 10);
        send_u64(b.as_mut(), v * 10 + 1);
    }
    assert_eq!(
        recv_all(f.as_mut()),
        vec![10, 11, 20, 21, 30, 31, 40, 41, 50, 51]
    );
    assert_eq!(recv_all(s.as_mut()), vec![51]);
    assert_eq!(s.counters().snapshot().overwritten, 9);
    assert_eq!(recv_all(l.as_mut()), vec![51, 50, 41]);
    assert_eq!(l.counters().snapshot().dropped, 7);
}

#[test]
fn local_type_mismatch_names_both_ends_whichever_opens_first() {
    let conns = [Connection::data(("cam", "img"), ("view", "img"))];
    let p = ports(&conns);
    let wrong = decl(
        "img",
        PortKind::Data,
        PortDirection::Input,
        <[f32] as PortPayload>::payload_type(),
        InputPolicy::default(),
    );
    let _input = p.open_subscriber("view", &wrong, None).unwrap();
    let err = match p.open_publisher("cam", &out_u64("img")) {
        Err(e) => e,
        Ok(_) => panic!("a u64 output opened towards a [f32] input"),
    };
    assert!(matches!(err, PortOpenError::Incompatible { .. }), "{err:?}");
    let text = err.to_string();
    for part in ["cam.img", "u64", "[f32]"] {
        assert!(text.contains(part), "'{text}' lacks {part}");
    }
    // A service whose methods differ is refused as well.
    let conns = [Connection::service(("cli", "calc"), ("srv", "calc"))];
    let p = ports(&conns);
    let _srv = p
        .open_server(
            "srv",
            &calc("calc", PortDirection::Provided),
            Wake(WakeCounter::new()),
        )
        .unwrap();
    let mut other = calc("calc", PortDirection::Required);
    other.methods.truncate(1);
    let err = p
        .open_client("cli", &other)
        .err()
        .expect("a client of other methods opened");
    assert!(matches!(err, PortOpenError::Incompatible { .. }), "{err:?}");
}

fn call_add(client: &mut dyn rt_executor::port::RawClient, a: u64) -> rt_executor::port::CallId {
    let loan = client.loan_request(0, 1).unwrap();
    // SAFETY: room and alignment for an AddReq.
    unsafe { loan.ptr.cast::<AddReq>().as_ptr().write(AddReq { a, b: 1 }) };
    client.send_request(loan, 1).unwrap()
}

#[test]
fn local_calls_time_out_cancel_and_see_their_provider_go() {
    let conns = [Connection::service(("cli", "calc"), ("srv", "calc"))];
    let p = ports(&conns);
    let flag = WakeCounter::new();
    let mut srv = p
        .open_server(
            "srv",
            &calc("calc", PortDirection::Provided),
            Wake(flag.clone()),
        )
        .unwrap();
    let mut cli = p
        .open_client("cli", &calc("calc", PortDirection::Required))
        .unwrap();
    assert!(cli.is_connected());
    let mut out = [0u8; 8];
    // Nobody answers: the blocking wait ends at its timeout, and the call is gone.
    let call = call_add(cli.as_mut(), 1);
    assert_eq!(flag.wakes(), 1, "the send woke the provider once");
    assert_eq!(
        cli.wait_response(call, &mut out, Duration::from_millis(20)),
        Err(PortCallError::Timeout)
    );
    assert_eq!(
        cli.poll_response(call, &mut out),
        Err(PortCallError::UnknownCall)
    );
    // The provider finds only cancelled work.
    assert!(srv.receive().unwrap().is_none());
    // Four calls outstanding at most.
    let calls: Vec<_> = (0..4).map(|i| call_add(cli.as_mut(), i)).collect();
    assert_eq!(
        cli.loan_request(0, 1).unwrap_err(),
        PortSendError::OutOfSamples
    );
    // Cancel one that the provider holds, one still queued; answer the others.
    let held = srv.receive().unwrap().unwrap();
    cli.cancel(calls[0]);
    cli.cancel(calls[1]);
    srv.respond(held, &7u64.to_ne_bytes()).unwrap();
    let r2 = srv.receive().unwrap().unwrap();
    // SAFETY: the request holds an AddReq.
    let v = unsafe { r2.ptr.cast::<AddReq>().as_ptr().read() };
    assert_eq!(v.a, 2, "the cancelled queued call was skipped");
    srv.respond(r2, &(v.a + v.b).to_ne_bytes()).unwrap();
    assert_eq!(cli.poll_response(calls[2], &mut out).unwrap(), Some(8));
    assert_eq!(u64::from_ne_bytes(out), 3);
    // The provider goes while a call waits for it.
    drop(srv);
    assert_eq!(
        cli.wait_response(calls[3], &mut out, REPLY_WAIT),
        Err(PortCallError::NoProvider)
    );
    assert!(!cli.is_connected());
    let loan = cli.loan_request(0, 1).unwrap();
    assert_eq!(
        cli.send_request(loan, 1),
        Err(PortSendError::TransportFailure)
    );
}

#[test]
fn local_parked_caller_is_woken_by_the_provider() {
    for wait in [
        CallWait::Block,
        CallWait::SpinThenBlock(Duration::from_micros(5)),
    ] {
        let conns = [Connection::service(("cli", "calc"), ("srv", "calc"))];
        let p = LocalPorts::builder()
            .connections(conns)
            .call_wait(wait)
            .create()
            .unwrap();
        let flag = WakeCounter::new();
        let mut srv = p
            .open_server(
                "srv",
                &calc("calc", PortDirection::Provided),
                Wake(flag.clone()),
            )
            .unwrap();
        let mut cli = p
            .open_client("cli", &calc("calc", PortDirection::Required))
            .unwrap();
        let server = std::thread::spawn(move || {
            for n in 1..=50 {
                assert!(flag.wait_for(n, REPLY_WAIT) >= n, "no request {n}");
                let r = loop {
                    if let Some(r) = srv.receive().unwrap() {
                        break r;
                    }
                    std::thread::yield_now();
                };
                // SAFETY: the request holds an AddReq.
                let v = unsafe { r.ptr.cast::<AddReq>().as_ptr().read() };
                srv.respond(r, &(v.a + v.b).to_ne_bytes()).unwrap();
            }
        });
        let mut out = [0u8; 8];
        for i in 0..50 {
            let call = call_add(cli.as_mut(), i);
            assert_eq!(cli.wait_response(call, &mut out, REPLY_WAIT), Ok(8));
            assert_eq!(u64::from_ne_bytes(out), i + 1);
        }
        server.join().unwrap();
        assert_eq!(cli.counters().snapshot().received, 50);
    }
}

#[test]
fn local_steady_state_allocates_nothing() {
    const BIG: usize = 4 << 20;
    let conns = [
        Connection::data(("a", "small"), ("b", "small")),
        Connection::event(("a", "ev"), ("b", "ev")),
        Connection::data(("a", "big"), ("b", "big")).with_queue(InputPolicy::Fifo { size: 1 }),
        Connection::data(("a", "big"), ("c", "big")).with_queue(InputPolicy::Fifo { size: 1 }),
        Connection::service(("b", "calc"), ("a", "calc")),
    ];
    let p = ports(&conns);
    let mut small = p.open_publisher("a", &out_u64("small")).unwrap();
    let mut small_in = p
        .open_subscriber("b", &in_u64("small", InputPolicy::Fifo { size: 4 }), None)
        .unwrap();
    let ty = <u64 as PortPayload>::payload_type();
    let mut ev = p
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
    let woken = WakeCounter::new();
    let mut ev_in = p
        .open_subscriber(
            "b",
            &decl(
                "ev",
                PortKind::Event,
                PortDirection::Input,
                ty,
                InputPolicy::Fifo { size: 4 },
            ),
            Some(Wake(woken.clone())),
        )
        .unwrap();
    let fifo1 = InputPolicy::Fifo { size: 1 };
    let mut big = p
        .open_publisher(
            "a",
            &bytes_decl("big", PortDirection::Output, BIG, InputPolicy::default()),
        )
        .unwrap();
    let mut big_b = p
        .open_subscriber(
            "b",
            &bytes_decl("big", PortDirection::Input, BIG, fifo1),
            None,
        )
        .unwrap();
    let mut big_c = p
        .open_subscriber(
            "c",
            &bytes_decl("big", PortDirection::Input, BIG, fifo1),
            None,
        )
        .unwrap();
    let mut srv = p
        .open_server(
            "a",
            &calc("calc", PortDirection::Provided),
            Wake(WakeCounter::new()),
        )
        .unwrap();
    let mut cli = p
        .open_client("b", &calc("calc", PortDirection::Required))
        .unwrap();

    let mut cycle = |i: u64| {
        send_u64(small.as_mut(), i);
        let s = small_in.receive().unwrap().unwrap();
        // SAFETY: 8 readable bytes.
        assert_eq!(unsafe { s.ptr.cast::<u64>().as_ptr().read() }, i);
        small_in.release(s);
        send_u64(ev.as_mut(), i);
        let s = ev_in.receive().unwrap().unwrap();
        ev_in.release(s);
        let loan = big.loan(BIG).unwrap();
        // SAFETY: BIG writable bytes.
        unsafe { loan.ptr.cast::<u64>().as_ptr().write(i) };
        big.send(loan, BIG).unwrap();
        for input in [&mut big_b, &mut big_c] {
            let s = input.receive().unwrap().unwrap();
            // SAFETY: BIG readable bytes.
            assert_eq!(unsafe { s.ptr.cast::<u64>().as_ptr().read() }, i);
            input.release(s);
        }
        let call = call_add(cli.as_mut(), i);
        let r = srv.receive().unwrap().unwrap();
        srv.respond(r, &i.to_ne_bytes()).unwrap();
        let mut out = [0u8; 8];
        assert_eq!(cli.wait_response(call, &mut out, REPLY_WAIT), Ok(8));
    };
    for i in 0..1000 {
        cycle(i);
    }
    let n = count_allocs(|| {
        for i in 1000..11_000 {
            cycle(i);
        }
    });
    assert_eq!(
        n, 0,
        "in-process data, event, 4 MiB fan-out and call cycles allocated {n} times"
    );
    assert!(woken.wakes() >= 11_000);
}

/// What the same-engine components saw: the thread of each callback.
#[derive(Default)]
struct Seen {
    sender: Vec<ThreadId>,
    events: Vec<(ThreadId, u64)>,
    requests: Vec<ThreadId>,
    sums: Vec<u64>,
}

struct Sender {
    kick: Option<OutputPort<u64>>,
    calc: Option<RequiredPort>,
    add: Option<MethodId<Add>>,
    step: u64,
    seen: Arc<Mutex<Seen>>,
}

impl Component for Sender {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.kick = Some(ctx.event_output::<u64>("kick").open()?);
        let calc = ctx
            .service_required(&calc("calc", PortDirection::Required))
            .open()?;
        self.add = Some(calc.method::<Add>()?);
        self.calc = Some(calc);
        Ok(())
    }
    fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
        let (Some(kick), Some(calc), Some(add)) = (&mut self.kick, &mut self.calc, self.add) else {
            return Ok(());
        };
        if self.step < 20 {
            self.seen
                .lock()
                .unwrap()
                .sender
                .push(std::thread::current().id());
            kick.send(self.step)?;
            let sum = calc.call(
                add,
                &AddReq {
                    a: self.step,
                    b: 1000,
                },
                REPLY_WAIT,
            )?;
            self.seen.lock().unwrap().sums.push(sum);
            self.step += 1;
        } else {
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(())
    }
}

struct Receiver {
    seen: Arc<Mutex<Seen>>,
}

impl Component for Receiver {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        ctx.event_input::<u64>("kick").open()?;
        ctx.service_provided(&calc("calc", PortDirection::Provided))
            .open()?;
        Ok(())
    }
    fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
        Ok(())
    }
    fn on_event(&mut self, _: &mut Context, event: &Event<'_>) -> ComponentResult {
        let v = *event.get::<u64>()?;
        self.seen
            .lock()
            .unwrap()
            .events
            .push((std::thread::current().id(), v));
        Ok(())
    }
    fn on_request(&mut self, _: &mut Context, request: &mut ServiceRequest<'_>) -> ComponentResult {
        self.seen
            .lock()
            .unwrap()
            .requests
            .push(std::thread::current().id());
        if let Some(r) = request.decode::<Add>()? {
            let sum = r.a + r.b;
            request.respond::<Add>(&sum)?;
        }
        Ok(())
    }
}

#[test]
fn same_engine_on_event_and_on_request_run_on_the_senders_thread() {
    let ports = LocalPorts::builder()
        .connections([
            Connection::event(("tx", "kick"), ("rx", "kick")),
            Connection::service(("tx", "calc"), ("rx", "calc")),
        ])
        .create()
        .unwrap();
    let seen = Arc::new(Mutex::new(Seen::default()));
    let mut container = Container::new(ContainerConfig {
        lock_memory: false,
        ..ContainerConfig::default()
    });
    container.set_port_provider(Arc::new(ports));
    container
        .add(
            ComponentSpec::new("rx", ExecutionMode::Passive),
            Box::new(Receiver { seen: seen.clone() }),
        )
        .unwrap();
    container
        .add(
            ComponentSpec::new("tx", ExecutionMode::non_periodic()),
            Box::new(Sender {
                kick: None,
                calc: None,
                add: None,
                step: 0,
                seen: seen.clone(),
            }),
        )
        .unwrap();
    container.initialize().unwrap();
    container.start().unwrap();
    let until = Instant::now() + REPLY_WAIT;
    while seen.lock().unwrap().sums.len() < 20 && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(2));
    }
    container.stop().unwrap();
    let g = seen.lock().unwrap();
    assert_eq!(g.sums, (0..20).map(|i| i + 1000).collect::<Vec<_>>());
    assert_eq!(
        g.events.iter().map(|e| e.1).collect::<Vec<_>>(),
        (0..20).collect::<Vec<_>>()
    );
    let tx = g.sender[0];
    assert!(g.sender.iter().all(|t| *t == tx));
    assert!(
        g.events.iter().all(|e| e.0 == tx),
        "on_event ran on another thread"
    );
    assert_eq!(g.requests.len(), 20);
    assert!(
        g.requests.iter().all(|t| *t == tx),
        "on_request ran on another thread"
    );
}

/// Calls counted by `strace -f -c` (its `total` line) for `pingpong local-poll n`.
fn strace_calls(exe: &std::path::Path, n: u64) -> u64 {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("strace.txt");
    let status = std::process::Command::new("strace")
        .args(["-f", "-c", "-e", "trace=all", "-o"])
        .arg(&out)
        .arg(exe)
        .args(["local-poll", &n.to_string()])
        .stdout(std::process::Stdio::null())
        .status()
        .expect("strace");
    assert!(
        status.success(),
        "strace {} local-poll {n}: {status}",
        exe.display()
    );
    let text = std::fs::read_to_string(&out).unwrap();
    let total = text
        .lines()
        .find(|l| l.trim_end().ends_with(" total"))
        .unwrap_or_else(|| panic!("no total in\n{text}"));
    total
        .split_whitespace()
        .nth(3)
        .and_then(|f| f.parse().ok())
        .unwrap_or_else(|| panic!("cannot read the calls of '{total}'"))
}

#[test]
fn local_steady_state_makes_no_system_call() {
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    let has_strace = std::process::Command::new("strace")
        .arg("-V")
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_strace {
        assert!(!ci, "strace is missing (scripts/test.sh installs it)");
        eprintln!("skipped: strace is not installed");
        return;
    }
    let exe = test_kit::port_peer::example("pingpong").unwrap_or_else(|e| panic!("{e}"));
    let idle = strace_calls(&exe, 0);
    let busy = strace_calls(&exe, 100_000);
    // 100,000 rounds of poll, send + receive, an inline event and an inline call: one system
    // call a round would add 100,000. The difference allows for start-up noise only.
    eprintln!("system calls: {idle} for 0 rounds, {busy} for 100,000 rounds");
    assert!(
        busy < idle + 100,
        "the in-process steady state made system calls: {idle} for 0 rounds, {busy} for 100,000"
    );
}
