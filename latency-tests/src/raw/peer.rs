//! The two processes of a raw case (the hidden `raw-peer` subcommand): the senders
//! (publishers or clients) and the receivers (subscribers or the server), each a thread or
//! threads scheduled as the platform run's (see the [parent module](super)).

use std::collections::BTreeSet;
use std::io::{Read as _, Write as _};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use anyhow::bail;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use iceoryx2::service::port_factory::request_response::PortFactory as RrFactory;
use latency_tests::probes::{
    MILLION, ProbeLog, Tag, checksum, expected_checksum, fill_million, fill_million_init, key,
    split_key,
};
use rt_executor::MonoTime;
use rt_executor::realtime::{ThreadRtRequest, apply_to_current_thread, setup_process};
use rt_executor::spec::SchedPolicy;
use shm_ports::iox::PooledIpc;

use crate::cells::Kind;
use crate::profile::{SENDER_CORE, SENDER_PRIORITY, SPIN_CORE, SPIN_PRIORITY};

/// How long a woken caller spins before it sleeps on its response listener: the port layer's
/// default blocking wait (`shm_ports::CallWait::default()`).
const CALL_SPIN: Duration = Duration::from_micros(20);

/// Options of the hidden `raw-peer` subcommand (one process of a raw case).
#[derive(Debug, Clone, clap::Args)]
pub struct PeerArgs {
    /// `sender` or `receiver`.
    #[arg(long)]
    pub role: String,
    /// `data`, `event` or `service`.
    #[arg(long, default_value = "data")]
    pub kind: String,
    /// `int` or `1M`.
    #[arg(long)]
    pub payload: String,
    /// `spin` or `woken` (services: busy-polling or with notifiers).
    #[arg(long)]
    pub receiver: String,
    /// `zero-copy` or `copy-in`.
    #[arg(long, default_value = "zero-copy")]
    pub fill: String,
    /// Senders (publishers, clients).
    #[arg(long, default_value_t = 1)]
    pub senders: usize,
    /// Receivers (subscribers of every publisher; services: 1).
    #[arg(long, default_value_t = 1)]
    pub receivers: usize,
    /// iceoryx2 file prefix of this case.
    #[arg(long)]
    pub prefix: String,
    /// Where to write the logs (`sender-<i>.log`, `receiver-<j>.log`).
    #[arg(long)]
    pub dir: PathBuf,
    /// Sender period (µs).
    #[arg(long)]
    pub period_us: u64,
    /// Sender: first release not before this `CLOCK_MONOTONIC` time (ns).
    #[arg(long, default_value_t = 0)]
    pub start_ns: u64,
    /// Queue (subscriber buffer) size, as the platform's input of the same case.
    #[arg(long)]
    pub queue: usize,
    /// Sender: rounds to send.
    #[arg(long, default_value_t = 0)]
    pub rounds: u64,
    /// Callers: how long after the release a call's answer is waited for (µs).
    #[arg(long, default_value_t = 100_000)]
    pub call_timeout_us: u64,
}

/// The port layer's own iceoryx2 service type (pooled port and sample state, no allocation
/// per loan): the raw cases use it too, so that the comparison is like for like.
type Svc = PooledIpc;
type PubInt = Publisher<Svc, i32, ()>;
type PubBig = Publisher<Svc, [i32], ()>;
type SubInt = Subscriber<Svc, i32, ()>;
type SubBig = Subscriber<Svc, [i32], ()>;
type ClientInt = Client<Svc, i32, (), i32, ()>;
type ClientBig = Client<Svc, [i32], (), i32, ()>;
type ServerInt = Server<Svc, i32, (), i32, ()>;
type ServerBig = Server<Svc, [i32], (), i32, ()>;
type PendingInt = iceoryx2::pending_response::PendingResponse<Svc, i32, (), i32, ()>;
type PendingBig = iceoryx2::pending_response::PendingResponse<Svc, [i32], (), i32, ()>;

type E = anyhow::Error;
fn ioe<T: std::fmt::Debug>(what: &'static str) -> impl FnOnce(T) -> E {
    move |e| anyhow::anyhow!("{what}: {e:?}")
}

fn config(prefix: &str) -> anyhow::Result<iceoryx2::config::Config> {
    let mut c = iceoryx2::config::Config::default();
    c.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| anyhow::anyhow!("bad iceoryx2 prefix '{prefix}': {e:?}"))?;
    Ok(c)
}

/// A node of this thread (the pooled service type's ports stay on the thread that made them).
fn node(prefix: &str) -> anyhow::Result<Node<Svc>> {
    NodeBuilder::new()
        .config(&config(prefix)?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| anyhow::anyhow!("cannot create an iceoryx2 node: {e:?}"))
}

fn name(s: &str) -> anyhow::Result<ServiceName> {
    s.try_into().map_err(ioe("service name"))
}

fn obtained(role: &str, req: &ThreadRtRequest) -> String {
    let o = apply_to_current_thread(req);
    format!(
        "{role}: {} {} core {}",
        o.policy,
        o.priority,
        o.core.map_or("none".to_string(), |c| c.to_string())
    )
}

fn fifo(priority: u8, core: usize) -> ThreadRtRequest {
    ThreadRtRequest {
        policy: SchedPolicy::Fifo,
        priority,
        core: Some(core),
        prefault_stack: 256 * 1024,
    }
}

fn other() -> ThreadRtRequest {
    ThreadRtRequest {
        policy: SchedPolicy::Other,
        priority: 0,
        core: None,
        prefault_stack: 256 * 1024,
    }
}

/// The parsed options.
#[derive(Debug, Clone)]
struct Peer {
    args: PeerArgs,
    kind: Kind,
    big: bool,
    woken: bool,
    copy_in: bool,
    memory_locked: bool,
}

impl Peer {
    fn pubsub_int(
        &self,
        node: &Node<Svc>,
        i: usize,
    ) -> anyhow::Result<PubSubFactory<Svc, i32, ()>> {
        node.service_builder(&name(&format!("latency/raw/d/{i}"))?)
            .publish_subscribe::<i32>()
            .max_publishers(1)
            .max_subscribers(self.args.receivers)
            .subscriber_max_buffer_size(self.args.queue)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .open_or_create()
            .map_err(ioe("data service"))
    }

    fn pubsub_big(
        &self,
        node: &Node<Svc>,
        i: usize,
    ) -> anyhow::Result<PubSubFactory<Svc, [i32], ()>> {
        node.service_builder(&name(&format!("latency/raw/d/{i}"))?)
            .publish_subscribe::<[i32]>()
            .max_publishers(1)
            .max_subscribers(self.args.receivers)
            .subscriber_max_buffer_size(self.args.queue)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .open_or_create()
            .map_err(ioe("data service"))
    }

    /// Event service `what` with `notifiers` and `listeners`.
    fn event(
        &self,
        node: &Node<Svc>,
        what: &str,
        notifiers: usize,
        listeners: usize,
    ) -> anyhow::Result<EventFactory<Svc>> {
        node.service_builder(&name(&format!("latency/raw/{what}"))?)
            .event()
            .max_notifiers(notifiers)
            .max_listeners(listeners)
            .open_or_create()
            .map_err(ioe("event service"))
    }

    fn rr_int(&self, node: &Node<Svc>) -> anyhow::Result<RrFactory<Svc, i32, (), i32, ()>> {
        node.service_builder(&name("latency/raw/rr")?)
            .request_response::<i32, i32>()
            .max_servers(1)
            .max_clients(self.args.senders)
            .max_active_requests_per_client(2)
            .max_loaned_requests(1)
            .max_response_buffer_size(1)
            .max_borrowed_responses_per_pending_response(1)
            .enable_safe_overflow_for_responses(true)
            .open_or_create()
            .map_err(ioe("request-response service"))
    }

    fn rr_big(&self, node: &Node<Svc>) -> anyhow::Result<RrFactory<Svc, [i32], (), i32, ()>> {
        node.service_builder(&name("latency/raw/rr")?)
            .request_response::<[i32], i32>()
            .max_servers(1)
            .max_clients(self.args.senders)
            .max_active_requests_per_client(2)
            .max_loaned_requests(1)
            .max_response_buffer_size(1)
            .max_borrowed_responses_per_pending_response(1)
            .enable_safe_overflow_for_responses(true)
            .open_or_create()
            .map_err(ioe("request-response service"))
    }

    fn log_path(&self, role: &str, i: usize) -> PathBuf {
        self.args.dir.join(format!("{role}-{i}.log"))
    }
}

/// Runs one process of a raw case (the hidden `raw-peer` subcommand).
pub fn peer(a: &PeerArgs) -> anyhow::Result<()> {
    let big = match a.payload.as_str() {
        "int" => false,
        "1M" => true,
        other => bail!("unknown payload '{other}'"),
    };
    let woken = match a.receiver.as_str() {
        "spin" => false,
        "woken" => true,
        other => bail!("unknown receiver '{other}'"),
    };
    let kind = match a.kind.as_str() {
        "data" => Kind::Data,
        "event" => Kind::Event,
        "service" => Kind::Service,
        other => bail!("unknown kind '{other}'"),
    };
    let copy_in = match a.fill.as_str() {
        "zero-copy" => false,
        "copy-in" => true,
        other => bail!("unknown fill '{other}'"),
    };
    if a.senders == 0 || a.receivers == 0 || a.senders > 255 {
        bail!("senders (1..=255) and receivers (1..) must be given");
    }
    let host = setup_process(true);
    let p = Peer {
        args: a.clone(),
        kind,
        big,
        woken,
        copy_in,
        memory_locked: host.memory_locked,
    };
    match (a.role.as_str(), kind) {
        ("sender", Kind::Service) => callers(&p),
        ("sender", _) => publishers(&p),
        ("receiver", _) => receivers(&p),
        (other, _) => bail!("unknown role '{other}'"),
    }
}

fn ready(got: &str, locked: bool) {
    println!("ready {got} | mlockall: {locked}");
    let _ = std::io::stdout().flush();
}

/// The receiving process: its worker threads (one per spinning receiver; one for every woken
/// receiver; one server), until the parent closes our stdin.
fn receivers(p: &Peer) -> anyhow::Result<()> {
    let m = p.args.receivers;
    let groups: Vec<Vec<usize>> = if p.kind == Kind::Service || p.woken {
        vec![(0..m).collect()]
    } else {
        (0..m).map(|j| vec![j]).collect()
    };
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = mpsc::channel::<Result<String, String>>();
    let mut handles = Vec::new();
    for js in groups.clone() {
        let (p, stop, tx) = (p.clone(), stop.clone(), tx.clone());
        handles.push(std::thread::spawn(move || {
            let r = if p.kind == Kind::Service {
                server_worker(&p, &stop, &tx)
            } else {
                receiver_worker(&p, &js, &stop, &tx)
            };
            if let Err(e) = &r {
                // Before it was ready (after, the parent reads it from the join below).
                let _ = tx.send(Err(format!("{e:#}")));
            }
            r
        }));
    }
    drop(tx);
    let mut got = BTreeSet::new();
    for _ in 0..groups.len() {
        match rx.recv() {
            Ok(Ok(s)) => {
                got.insert(s);
            }
            Ok(Err(e)) => bail!("a receiver thread failed: {e}"),
            Err(_) => bail!("a receiver thread ended before it was ready"),
        }
    }
    ready(
        &got.into_iter().collect::<Vec<_>>().join(", "),
        p.memory_locked,
    );
    // The parent closes our stdin to stop us.
    let mut sink = Vec::new();
    let _ = std::io::stdin().read_to_end(&mut sink);
    stop.store(true, Ordering::Release);
    for h in handles {
        match h.join() {
            Ok(r) => r?,
            Err(_) => bail!("a receiver thread panicked"),
        }
    }
    Ok(())
}

/// The subscriber of receiver `j` (index into the worker's logs) to one publisher.
enum Sub {
    Int(SubInt),
    Big(SubBig),
}

impl Sub {
    /// Takes every sample there is into `log`; whether there was one.
    fn drain(&self, log: &mut ProbeLog) -> bool {
        let mut got = false;
        match self {
            Sub::Int(sub) => {
                while let Ok(Some(s)) = sub.receive() {
                    let t = MonoTime::now();
                    let k = *s.payload();
                    drop(s);
                    log.record(Tag::Receive, k, t);
                    got = true;
                }
            }
            Sub::Big(sub) => {
                while let Ok(Some(s)) = sub.receive() {
                    let p = s.payload();
                    let (f, sum, len) = (p.first().copied().unwrap_or(0), checksum(p), p.len());
                    let t = MonoTime::now();
                    drop(s);
                    if len != MILLION || sum != expected_checksum(f, MILLION) {
                        log.counters.mismatches += 1;
                    }
                    log.record(Tag::Receive, f, t);
                    got = true;
                }
            }
        }
        got
    }
}

/// The receivers `js` of a data or event case: each subscribed to every publisher.
fn receiver_worker(
    p: &Peer,
    js: &[usize],
    stop: &AtomicBool,
    tx: &mpsc::Sender<Result<String, String>>,
) -> anyhow::Result<()> {
    let got = if p.woken {
        obtained("receiver", &other())
    } else {
        obtained("receiver", &fifo(SPIN_PRIORITY, SPIN_CORE))
    };
    let node = node(&p.args.prefix)?;
    let n = p.args.senders;
    let mut int_factories = Vec::new();
    let mut big_factories = Vec::new();
    let mut ev_factories = Vec::new();
    for i in 0..n {
        if p.big {
            big_factories.push(p.pubsub_big(&node, i)?);
        } else {
            int_factories.push(p.pubsub_int(&node, i)?);
        }
        if p.woken {
            ev_factories.push(p.event(&node, &format!("e/{i}"), 1, p.args.receivers)?);
        }
    }
    // (log index, subscriber) per (receiver, publisher), and the listeners in the same order.
    let mut subs: Vec<(usize, Sub)> = Vec::new();
    let mut listeners: Vec<Listener<Svc>> = Vec::new();
    for (k, _) in js.iter().enumerate() {
        for i in 0..n {
            let sub = if p.big {
                Sub::Big(
                    big_factories[i]
                        .subscriber_builder()
                        .buffer_size(p.args.queue)
                        .create()
                        .map_err(ioe("subscriber"))?,
                )
            } else {
                Sub::Int(
                    int_factories[i]
                        .subscriber_builder()
                        .buffer_size(p.args.queue)
                        .create()
                        .map_err(ioe("subscriber"))?,
                )
            };
            subs.push((k, sub));
            if p.woken {
                listeners.push(
                    ev_factories[i]
                        .listener_builder()
                        .create()
                        .map_err(ioe("listener"))?,
                );
            }
        }
    }
    let capacity = p.args.rounds as usize * n + 1000;
    let mut logs: Vec<ProbeLog> = js
        .iter()
        .map(|_| ProbeLog::with_capacity(capacity))
        .collect();
    let _ = tx.send(Ok(got));
    if p.woken {
        let ws = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(ioe("waitset"))?;
        let mut guards = Vec::new();
        for l in &listeners {
            guards.push(ws.attach_notification(l).map_err(ioe("attach"))?);
        }
        while !stop.load(Ordering::Acquire) {
            ws.wait_and_process_once_with_timeout(
                |id| {
                    for (x, g) in guards.iter().enumerate() {
                        if id.has_event_from(g) {
                            // Drain the listener first: a sample that arrives after it brings
                            // its own notification.
                            let _ = listeners[x].try_wait(|_| {});
                            let (k, sub) = &subs[x];
                            sub.drain(&mut logs[*k]);
                        }
                    }
                    CallbackProgression::Continue
                },
                Duration::from_millis(50),
            )
            .map_err(ioe("wait"))?;
        }
    } else {
        // Spinning: poll without pause; several spinners on one core take turns.
        let share = p.args.receivers > 1;
        let mut polls = 0u32;
        loop {
            let mut any = false;
            for (k, sub) in &subs {
                any |= sub.drain(&mut logs[*k]);
            }
            if share && !any {
                std::thread::yield_now();
            }
            polls = polls.wrapping_add(1);
            if polls.is_multiple_of(1024) && stop.load(Ordering::Acquire) {
                break;
            }
        }
    }
    for (k, j) in js.iter().enumerate() {
        logs[k].write_to(
            &p.log_path("receiver", *j),
            "component=raw-receiver role=receiver",
        )?;
    }
    Ok(())
}

/// The publishers of a data or event case, one per sender.
enum Pubs {
    Int(Vec<PubInt>),
    /// With each sender's own million ints (copy-in).
    Big(Vec<PubBig>, Vec<Vec<i32>>),
}

/// The sending process of a data or event case: every period, each sender in turn.
fn publishers(p: &Peer) -> anyhow::Result<()> {
    let a = &p.args;
    let got = obtained("sender", &fifo(SENDER_PRIORITY, SENDER_CORE));
    let node = node(&a.prefix)?;
    let n = a.senders;
    let mut int_factories = Vec::new();
    let mut big_factories = Vec::new();
    let mut notifiers = Vec::new();
    let mut ev_factories = Vec::new();
    for i in 0..n {
        if p.big {
            big_factories.push(p.pubsub_big(&node, i)?);
        } else {
            int_factories.push(p.pubsub_int(&node, i)?);
        }
        if p.woken {
            let ev = p.event(&node, &format!("e/{i}"), 1, a.receivers)?;
            notifiers.push(ev.notifier_builder().create().map_err(ioe("notifier"))?);
            ev_factories.push(ev);
        }
    }
    let mut pubs = if p.big {
        let mut v = Vec::new();
        let mut data = Vec::new();
        for f in &big_factories {
            v.push(
                f.publisher_builder()
                    .initial_max_slice_len(MILLION)
                    .max_loaned_samples(2)
                    .create()
                    .map_err(ioe("publisher"))?,
            );
            if p.copy_in {
                let mut d: Vec<i32> = vec![0; MILLION];
                fill_million_init(&mut d, 0);
                data.push(d);
            }
        }
        Pubs::Big(v, data)
    } else {
        let mut v = Vec::new();
        for f in &int_factories {
            v.push(
                f.publisher_builder()
                    .max_loaned_samples(2)
                    .create()
                    .map_err(ioe("publisher"))?,
            );
        }
        Pubs::Int(v)
    };
    ready(&got, p.memory_locked);
    let mut logs: Vec<ProbeLog> = (0..n)
        .map(|_| ProbeLog::with_capacity(a.rounds as usize + 16))
        .collect();
    let period = a.period_us.max(1) * 1000;
    let first = a
        .start_ns
        .div_ceil(period)
        .max(MonoTime::now().as_nanos() / period + 1);
    for r in 0..a.rounds {
        let round = first + r;
        rt_executor::os::sleep_until_ns(round * period);
        for (i, log) in logs.iter_mut().enumerate() {
            let key = key(i as u32, round);
            let t = MonoTime::now();
            let sent = match &mut pubs {
                Pubs::Int(v) => v[i]
                    .loan_uninit()
                    .map_err(ioe("loan"))
                    .and_then(|s| s.write_payload(key).send().map_err(ioe("send"))),
                Pubs::Big(v, data) if p.copy_in => {
                    data[i][0] = key;
                    v[i].loan_slice_uninit(MILLION)
                        .map_err(ioe("loan"))
                        .and_then(|s| s.write_from_slice(&data[i]).send().map_err(ioe("send")))
                }
                Pubs::Big(v, _) => v[i]
                    .loan_slice_uninit(MILLION)
                    .map_err(ioe("loan"))
                    .and_then(|mut s| {
                        fill_million(s.payload_mut(), key);
                        // SAFETY: `fill_million` wrote every one of the MILLION elements of
                        // the loan just above.
                        let s = unsafe { s.assume_init() };
                        s.send().map_err(ioe("send"))
                    }),
            };
            match sent {
                Ok(_) => log.record(Tag::Send, key, t),
                Err(_) => log.counters.send_failures += 1,
            }
            if let Some(nt) = notifiers.get(i) {
                let _ = nt.notify();
            }
        }
    }
    for (i, log) in logs.iter().enumerate() {
        log.write_to(&p.log_path("sender", i), "component=raw-sender role=sender")?;
    }
    Ok(())
}

/// The server of a service case.
enum Srv {
    Int(ServerInt),
    Big(ServerBig),
}

impl Srv {
    /// Answers every request there is (with its key), logging when it held each; the
    /// caller's response event is notified when `notifiers` has it. Whether there was one.
    fn drain(&self, log: &mut ProbeLog, notifiers: &[Notifier<Svc>]) -> bool {
        let mut got = false;
        loop {
            let (k, answered) = match self {
                Srv::Int(s) => match s.receive() {
                    Ok(Some(active)) => {
                        let t = MonoTime::now();
                        let k = *active.payload();
                        log.record(Tag::Receive, k, t);
                        let sent = active
                            .loan_uninit()
                            .map(|r| r.write_payload(k).send().is_ok());
                        (k, matches!(sent, Ok(true)))
                    }
                    _ => break,
                },
                Srv::Big(s) => match s.receive() {
                    Ok(Some(active)) => {
                        let q = active.payload();
                        let (f, sum, len) = (q.first().copied().unwrap_or(0), checksum(q), q.len());
                        let t = MonoTime::now();
                        if len != MILLION || sum != expected_checksum(f, MILLION) {
                            log.counters.mismatches += 1;
                        }
                        log.record(Tag::Receive, f, t);
                        let sent = active
                            .loan_uninit()
                            .map(|r| r.write_payload(f).send().is_ok());
                        (f, matches!(sent, Ok(true)))
                    }
                    _ => break,
                },
            };
            got = true;
            if !answered {
                log.counters.send_failures += 1;
            }
            if let Some(nt) = notifiers.get(split_key(k).0 as usize) {
                let _ = nt.notify();
            }
        }
        got
    }
}

/// The providing process's server: busy-polling, or woken by the callers' notifications.
fn server_worker(
    p: &Peer,
    stop: &AtomicBool,
    tx: &mpsc::Sender<Result<String, String>>,
) -> anyhow::Result<()> {
    let got = if p.woken {
        obtained("server", &other())
    } else {
        obtained("server", &fifo(SPIN_PRIORITY, SPIN_CORE))
    };
    let node = node(&p.args.prefix)?;
    let n = p.args.senders;
    let (srv, _rr_int, _rr_big) = if p.big {
        let f = p.rr_big(&node)?;
        let s = f.server_builder().create().map_err(ioe("server"))?;
        (Srv::Big(s), None, Some(f))
    } else {
        let f = p.rr_int(&node)?;
        let s = f.server_builder().create().map_err(ioe("server"))?;
        (Srv::Int(s), Some(f), None)
    };
    let mut notifiers = Vec::new();
    let mut ev_factories = Vec::new();
    let mut request_listener = None;
    if p.woken {
        let req = p.event(&node, "rr/req", n, 1)?;
        request_listener = Some(req.listener_builder().create().map_err(ioe("listener"))?);
        ev_factories.push(req);
        for i in 0..n {
            let ev = p.event(&node, &format!("rr/resp/{i}"), 1, 1)?;
            notifiers.push(ev.notifier_builder().create().map_err(ioe("notifier"))?);
            ev_factories.push(ev);
        }
    }
    let mut log = ProbeLog::with_capacity(p.args.rounds as usize * n + 1000);
    let _ = tx.send(Ok(got));
    match &request_listener {
        Some(l) => {
            let ws = WaitSetBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<Svc>()
                .map_err(ioe("waitset"))?;
            let guard = ws.attach_notification(l).map_err(ioe("attach"))?;
            while !stop.load(Ordering::Acquire) {
                ws.wait_and_process_once_with_timeout(
                    |id| {
                        if id.has_event_from(&guard) {
                            let _ = l.try_wait(|_| {});
                            srv.drain(&mut log, &notifiers);
                        }
                        CallbackProgression::Continue
                    },
                    Duration::from_millis(50),
                )
                .map_err(ioe("wait"))?;
            }
        }
        None => {
            let mut polls = 0u32;
            loop {
                srv.drain(&mut log, &[]);
                polls = polls.wrapping_add(1);
                if polls.is_multiple_of(1024) && stop.load(Ordering::Acquire) {
                    break;
                }
            }
        }
    }
    log.write_to(
        &p.log_path("receiver", 0),
        "component=raw-server role=receiver",
    )?;
    Ok(())
}

/// An outstanding call.
enum Pending {
    Int(PendingInt),
    Big(PendingBig),
}

impl Pending {
    /// The answer's key, if it has arrived.
    fn receive(&self) -> Result<Option<i32>, ()> {
        match self {
            Pending::Int(p) => p.receive().map(|r| r.map(|r| *r.payload())).map_err(|_| ()),
            Pending::Big(p) => p.receive().map(|r| r.map(|r| *r.payload())).map_err(|_| ()),
        }
    }
}

/// The calling process of a service case: every period, each caller calls in turn, then
/// each waits for its answer until the deadline.
fn callers(p: &Peer) -> anyhow::Result<()> {
    let a = &p.args;
    let got = obtained("callers", &fifo(SENDER_PRIORITY, SENDER_CORE));
    let node = node(&a.prefix)?;
    let n = a.senders;
    let (mut int_clients, mut big_clients): (Vec<ClientInt>, Vec<ClientBig>) =
        (Vec::new(), Vec::new());
    let (_rr_int, _rr_big) = if p.big {
        let f = p.rr_big(&node)?;
        for _ in 0..n {
            big_clients.push(
                f.client_builder()
                    .initial_max_slice_len(MILLION)
                    .max_active_requests(2)
                    .create()
                    .map_err(ioe("client"))?,
            );
        }
        (None, Some(f))
    } else {
        let f = p.rr_int(&node)?;
        for _ in 0..n {
            int_clients.push(
                f.client_builder()
                    .max_active_requests(2)
                    .create()
                    .map_err(ioe("client"))?,
            );
        }
        (Some(f), None)
    };
    let mut ev_factories = Vec::new();
    let mut request_notifier = None;
    let mut listeners = Vec::new();
    if p.woken {
        let req = p.event(&node, "rr/req", n, 1)?;
        request_notifier = Some(req.notifier_builder().create().map_err(ioe("notifier"))?);
        ev_factories.push(req);
        for i in 0..n {
            let ev = p.event(&node, &format!("rr/resp/{i}"), 1, 1)?;
            listeners.push(ev.listener_builder().create().map_err(ioe("listener"))?);
            ev_factories.push(ev);
        }
    }
    // Each caller's own million ints (the request is copied in, as a required port does).
    let mut data: Vec<Vec<i32>> = Vec::new();
    if p.big {
        for _ in 0..n {
            let mut d: Vec<i32> = vec![0; MILLION];
            fill_million_init(&mut d, 0);
            data.push(d);
        }
    }
    ready(&got, p.memory_locked);
    let mut logs: Vec<ProbeLog> = (0..n)
        .map(|_| ProbeLog::with_capacity(a.rounds as usize * 2 + 16))
        .collect();
    let mut pending: Vec<Option<(i32, Pending)>> = (0..n).map(|_| None).collect();
    let period = a.period_us.max(1) * 1000;
    let timeout = a.call_timeout_us * 1000;
    let first = a
        .start_ns
        .div_ceil(period)
        .max(MonoTime::now().as_nanos() / period + 1);
    for r in 0..a.rounds {
        let round = first + r;
        let release = round * period;
        rt_executor::os::sleep_until_ns(release);
        for (i, log) in logs.iter_mut().enumerate() {
            let key = key(i as u32, round);
            let t = MonoTime::now();
            let sent = if p.big {
                data[i][0] = key;
                big_clients[i]
                    .loan_slice_uninit(MILLION)
                    .map_err(ioe("loan"))
                    .and_then(|q| q.write_from_slice(&data[i]).send().map_err(ioe("send")))
                    .map(Pending::Big)
            } else {
                int_clients[i]
                    .loan_uninit()
                    .map_err(ioe("loan"))
                    .and_then(|q| q.write_payload(key).send().map_err(ioe("send")))
                    .map(Pending::Int)
            };
            match sent {
                Ok(pr) => {
                    log.record(Tag::Send, key, t);
                    pending[i] = Some((key, pr));
                }
                Err(_) => log.counters.send_failures += 1,
            }
            if let Some(nt) = &request_notifier {
                let _ = nt.notify();
            }
        }
        let deadline = release + timeout;
        for (i, log) in logs.iter_mut().enumerate() {
            let Some((key, pr)) = pending[i].take() else {
                continue;
            };
            let spin_until = MonoTime::now().as_nanos() + CALL_SPIN.as_nanos() as u64;
            loop {
                match pr.receive() {
                    Ok(Some(k)) => {
                        let t = MonoTime::now();
                        if k != key {
                            log.counters.mismatches += 1;
                        }
                        log.record(Tag::Done, key, t);
                        break;
                    }
                    Ok(None) => {}
                    Err(()) => {
                        log.counters.call_failures += 1;
                        break;
                    }
                }
                let now = MonoTime::now().as_nanos();
                if now >= deadline {
                    log.counters.timeouts += 1;
                    break;
                }
                match listeners.get(i) {
                    Some(l) if now >= spin_until => {
                        let _ = l.timed_wait(|_| {}, Duration::from_nanos(deadline - now));
                    }
                    _ => std::hint::spin_loop(),
                }
            }
        }
    }
    for (i, log) in logs.iter().enumerate() {
        log.write_to(&p.log_path("sender", i), "component=raw-caller role=sender")?;
    }
    Ok(())
}
