//! The same 1:1 measurement with iceoryx2 0.10 used directly (no component, no port layer),
//! between two processes, with the same scheduling, period, payload and wait strategy as the
//! platform's 1:1 data cells, so that the port layer's overhead is a ratio of two figures of
//! one run.
//!
//! * sender process: `SCHED_FIFO` 80 on core 0, `mlockall`, releases on absolute multiples of
//!   the period (`clock_nanosleep` `TIMER_ABSTIME`), timestamp, loan, write, send (then
//!   notify, for a woken receiver) — as `ProbeSender` on its periodic executor;
//! * receiver process: spinning — `SCHED_FIFO` 70 on core 1 polling `receive()`; woken — a
//!   WaitSet on a listener, on a `SCHED_OTHER` unpinned thread, as the engine's port service
//!   thread that runs a passive receiver.
//!
//! Both log `(key, time)` with `latency_tests::probes::ProbeLog`, and the logs are analysed like
//! the platform's.

use std::io::{BufRead, BufReader, Read as _};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use iceoryx2::prelude::*;
use latency_tests::probes::{
    MILLION, ProbeLog, Tag, checksum, expected_checksum, fill_million, fill_million_init, key,
};
use rt_executor::MonoTime;
use rt_executor::realtime::{ThreadRtRequest, apply_to_current_thread, setup_process};
use rt_executor::spec::SchedPolicy;
use shm_ports::iox::PooledIpc;

use crate::analysis::{self, RoundStats};
use crate::cells::{CellKey, Fill, Kind, Payload, Placement, Receiver, RunSpec, Topology};
use crate::profile::{SENDER_CORE, SENDER_PRIORITY, SPIN_CORE, SPIN_PRIORITY, queue_size};
use crate::run::Timing;

/// One raw case: the platform run it mirrors (period, queue, scheduling, payload, fill and wait
/// strategy of its 1:1 cell) with iceoryx2 used directly.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawCase {
    /// The platform run it is compared with.
    pub spec: RunSpec,
}

impl RawCase {
    /// Every raw case.
    pub fn all() -> Vec<RawCase> {
        let one = |kind, payload, receiver, fill| RawCase {
            spec: RunSpec {
                kind,
                topology: Topology::OneToOne,
                payload,
                receiver,
                fill,
                placement: Placement::Local,
            },
        };
        vec![
            one(Kind::Data, Payload::Int, Receiver::Spin, None),
            one(Kind::Data, Payload::Int, Receiver::Woken, None),
            one(
                Kind::Data,
                Payload::Million,
                Receiver::Spin,
                Some(Fill::ZeroCopy),
            ),
            one(
                Kind::Data,
                Payload::Million,
                Receiver::Spin,
                Some(Fill::CopyIn),
            ),
            one(
                Kind::Event,
                Payload::Million,
                Receiver::Woken,
                Some(Fill::ZeroCopy),
            ),
            one(
                Kind::Event,
                Payload::Million,
                Receiver::Woken,
                Some(Fill::CopyIn),
            ),
        ]
    }

    /// The platform run it is compared with (run right before it, in every repeat).
    pub fn platform_run(&self) -> RunSpec {
        self.spec
    }

    /// The raw case a platform cell is compared with: its 1:1 local cells of data and events
    /// (an event cell of one int with the woken one-int case: an event port is a data port
    /// whose receiver is woken).
    pub fn baseline_of(key: &CellKey) -> Option<RawCase> {
        if key.topology != Topology::OneToOne || key.placement != Placement::Local {
            return None;
        }
        let (receiver, fill) = match (key.kind, key.payload, key.variant.as_deref()) {
            (Kind::Data, Payload::Int, Some("spin")) => (Receiver::Spin, None),
            (Kind::Data, Payload::Int, Some("woken")) | (Kind::Event, Payload::Int, _) => {
                (Receiver::Woken, None)
            }
            (Kind::Data, Payload::Million, Some("zero-copy")) => {
                (Receiver::Spin, Some(Fill::ZeroCopy))
            }
            (Kind::Data, Payload::Million, Some("copy-in")) => (Receiver::Spin, Some(Fill::CopyIn)),
            (Kind::Event, Payload::Million, Some("zero-copy")) => {
                (Receiver::Woken, Some(Fill::ZeroCopy))
            }
            (Kind::Event, Payload::Million, Some("copy-in")) => {
                (Receiver::Woken, Some(Fill::CopyIn))
            }
            _ => return None,
        };
        RawCase::all().into_iter().find(|c| {
            c.spec.payload == key.payload && c.spec.receiver == receiver && c.spec.fill == fill
        })
    }

    /// A name.
    pub fn id(&self) -> String {
        format!("raw-{}", self.spec.id())
    }

    /// `publish-subscribe int spin`, `publish-subscribe+event 1M zero-copy woken`, ...
    pub fn label(&self) -> String {
        let s = &self.spec;
        let api = match s.receiver {
            Receiver::Spin => "publish-subscribe",
            Receiver::Woken => "publish-subscribe+event",
        };
        match s.fill {
            Some(f) => format!(
                "{api} {} {} {}",
                s.payload.as_str(),
                f.as_str(),
                s.receiver.as_str()
            ),
            None => format!("{api} {} {}", s.payload.as_str(), s.receiver.as_str()),
        }
    }

    /// What the two processes do, in iceoryx2 calls.
    pub fn method(&self) -> &'static str {
        match (self.spec.receiver, self.spec.fill) {
            (Receiver::Spin, None) => {
                "publisher.loan_uninit → write_payload(key) → send; the subscriber polls receive() \
                 on a SCHED_FIFO thread"
            }
            (Receiver::Woken, None) => {
                "publisher.loan_uninit → write_payload(key) → send, then notifier.notify(); the \
                 receiver waits in a WaitSet attached to the listener, then try_wait + receive()"
            }
            (Receiver::Spin, Some(Fill::ZeroCopy)) => {
                "publisher.loan_slice_uninit(1M) → all 4 MB written in place → send; the \
                 subscriber polls receive() and sums all 1M ints"
            }
            (Receiver::Spin, Some(Fill::CopyIn)) => {
                "publisher.loan_slice_uninit(1M) → write_from_slice(own Vec) → send; the \
                 subscriber polls receive() and sums all 1M ints"
            }
            (Receiver::Woken, Some(Fill::ZeroCopy)) => {
                "as the spinning zero-copy case, then notifier.notify(); the receiver waits in a \
                 WaitSet on the listener"
            }
            (Receiver::Woken, Some(Fill::CopyIn)) => {
                "as the spinning copy-in case, then notifier.notify(); the receiver waits in a \
                 WaitSet on the listener"
            }
        }
    }
}

/// Options of the hidden `raw-peer` subcommand (one process of a raw case).
#[derive(Debug, Clone, clap::Args)]
pub struct PeerArgs {
    /// `sender` or `receiver`.
    #[arg(long)]
    pub role: String,
    /// `int` or `1M`.
    #[arg(long)]
    pub payload: String,
    /// `spin` or `woken`.
    #[arg(long)]
    pub receiver: String,
    /// `zero-copy` or `copy-in`.
    #[arg(long, default_value = "zero-copy")]
    pub fill: String,
    /// iceoryx2 file prefix of this case.
    #[arg(long)]
    pub prefix: String,
    /// Where to write the log.
    #[arg(long)]
    pub log: PathBuf,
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
}

/// What a raw case gave.
#[derive(Debug)]
pub struct RawOutcome {
    /// The case.
    pub case: RawCase,
    /// Its rounds.
    pub stats: RoundStats,
    /// What each process obtained (`sender: SCHED_FIFO 80 core 0`, ...).
    pub obtained: Vec<String>,
    /// Why it failed, if it did.
    pub error: Option<String>,
    /// Mismatched messages (1M: both ends must carry the key).
    pub mismatches: u64,
}

const SERVICE: &str = "latency/raw";

/// The port layer's own iceoryx2 service type (pooled port and sample state, no allocation
/// per loan): the raw cases use it too, so that the comparison is like for like.
type Svc = PooledIpc;

fn config(prefix: &str) -> anyhow::Result<iceoryx2::config::Config> {
    let mut c = iceoryx2::config::Config::default();
    c.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| anyhow::anyhow!("bad iceoryx2 prefix '{prefix}': {e:?}"))?;
    Ok(c)
}

fn node(prefix: &str) -> anyhow::Result<Node<Svc>> {
    NodeBuilder::new()
        .config(&config(prefix)?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| anyhow::anyhow!("cannot create an iceoryx2 node: {e:?}"))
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

type E = anyhow::Error;
fn ioe<T: std::fmt::Debug>(what: &'static str) -> impl FnOnce(T) -> E {
    move |e| anyhow::anyhow!("{what}: {e:?}")
}

/// What both roles of a raw peer share.
struct Peer<'a> {
    args: &'a PeerArgs,
    node: Node<Svc>,
    name: ServiceName,
    /// The event service a woken receiver waits on (and the sender notifies).
    events: Option<iceoryx2::service::port_factory::event::PortFactory<Svc>>,
    memory_locked: bool,
}

impl Peer<'_> {
    /// The publish-subscribe service of the case, carrying `[i32]` (a million ints).
    fn big_service(
        &self,
    ) -> anyhow::Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, [i32], ()>,
    > {
        self.node
            .service_builder(&self.name)
            .publish_subscribe::<[i32]>()
            .max_publishers(1)
            .max_subscribers(1)
            .subscriber_max_buffer_size(self.args.queue)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .open_or_create()
            .map_err(ioe("data service"))
    }

    /// The publish-subscribe service of the case, carrying one `i32`.
    fn int_service(
        &self,
    ) -> anyhow::Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, i32, ()>>
    {
        self.node
            .service_builder(&self.name)
            .publish_subscribe::<i32>()
            .max_publishers(1)
            .max_subscribers(1)
            .subscriber_max_buffer_size(self.args.queue)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .open_or_create()
            .map_err(ioe("data service"))
    }

    /// Tells the parent that this process is ready, with what it obtained.
    fn ready(&self, got: &str) {
        println!("ready {got} | mlockall: {}", self.memory_locked);
        use std::io::Write as _;
        let _ = std::io::stdout().flush();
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
    let host = setup_process(true);
    let node = node(&a.prefix)?;
    let name: ServiceName = SERVICE.try_into().map_err(ioe("service name"))?;
    let events = if woken {
        Some(
            node.service_builder(&name)
                .event()
                .max_notifiers(1)
                .max_listeners(1)
                .open_or_create()
                .map_err(ioe("event service"))?,
        )
    } else {
        None
    };
    let p = Peer {
        args: a,
        node,
        name,
        events,
        memory_locked: host.memory_locked,
    };
    match a.role.as_str() {
        "receiver" => receiver(&p, big, woken),
        "sender" => sender(&p, big),
        other => bail!("unknown role '{other}'"),
    }
}

/// The receiving process: spins on `receive()`, or waits in a WaitSet when woken.
fn receiver(p: &Peer<'_>, big: bool, woken: bool) -> anyhow::Result<()> {
    // The parent closes our stdin to stop us. Spawned before this thread takes its realtime
    // settings, which a new thread would inherit (a SCHED_FIFO watcher pinned beside the
    // spinning receiver would never run).
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut sink = Vec::new();
            let _ = std::io::stdin().read_to_end(&mut sink);
            stop.store(true, Ordering::Release);
        });
    }
    let req = if woken {
        ThreadRtRequest {
            policy: SchedPolicy::Other,
            priority: 0,
            core: None,
            prefault_stack: 256 * 1024,
        }
    } else {
        ThreadRtRequest {
            policy: SchedPolicy::Fifo,
            priority: SPIN_PRIORITY,
            core: Some(SPIN_CORE),
            prefault_stack: 256 * 1024,
        }
    };
    let got = obtained("receiver", &req);
    let mut log = ProbeLog::with_capacity(p.args.rounds as usize + 1000);
    let listener = match &p.events {
        Some(ev) => Some(ev.listener_builder().create().map_err(ioe("listener"))?),
        None => None,
    };
    let queue = p.args.queue;
    if big {
        let svc = p.big_service()?;
        let sub = svc
            .subscriber_builder()
            .buffer_size(queue)
            .create()
            .map_err(ioe("subscriber"))?;
        p.ready(&got);
        let mut drain = |log: &mut ProbeLog| {
            while let Ok(Some(s)) = sub.receive() {
                let p = s.payload();
                let (f, sum, len) = (p.first().copied().unwrap_or(0), checksum(p), p.len());
                let t = MonoTime::now();
                drop(s);
                if len != MILLION || sum != expected_checksum(f, MILLION) {
                    log.counters.mismatches += 1;
                }
                log.record(Tag::Receive, f, t);
            }
        };
        receive_loop(&stop, listener.as_ref(), &mut log, &mut drain)?;
    } else {
        let svc = p.int_service()?;
        let sub = svc
            .subscriber_builder()
            .buffer_size(queue)
            .create()
            .map_err(ioe("subscriber"))?;
        p.ready(&got);
        let mut drain = |log: &mut ProbeLog| {
            while let Ok(Some(s)) = sub.receive() {
                let t = MonoTime::now();
                let k = *s.payload();
                drop(s);
                log.record(Tag::Receive, k, t);
            }
        };
        receive_loop(&stop, listener.as_ref(), &mut log, &mut drain)?;
    }
    log.write_to(&p.args.log, "component=raw-receiver role=receiver")?;
    Ok(())
}

/// The sending process: one message per period on absolute releases, as `ProbeSender`.
fn sender(p: &Peer<'_>, big: bool) -> anyhow::Result<()> {
    let a = p.args;
    let got = obtained(
        "sender",
        &ThreadRtRequest {
            policy: SchedPolicy::Fifo,
            priority: SENDER_PRIORITY,
            core: Some(SENDER_CORE),
            prefault_stack: 256 * 1024,
        },
    );
    println!("ready {got} | mlockall: {}", p.memory_locked);
    let notifier = match &p.events {
        Some(ev) => Some(ev.notifier_builder().create().map_err(ioe("notifier"))?),
        None => None,
    };
    let mut log = ProbeLog::with_capacity(a.rounds as usize + 16);
    let period = a.period_us.max(1) * 1000;
    let first = a
        .start_ns
        .div_ceil(period)
        .max(MonoTime::now().as_nanos() / period + 1);
    let notify = || {
        if let Some(n) = &notifier {
            let _ = n.notify();
        }
    };
    if big {
        send_big(p, first, period, &mut log, &notify)?;
    } else {
        let svc = p.int_service()?;
        let publisher = svc
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(ioe("publisher"))?;
        for k in 0..a.rounds {
            let round = first + k;
            rt_executor::os::sleep_until_ns(round * period);
            let key = key(0, round);
            let t = MonoTime::now();
            let sent = publisher
                .loan_uninit()
                .map_err(ioe("loan"))
                .and_then(|s| s.write_payload(key).send().map_err(ioe("send")));
            match sent {
                Ok(_) => log.record(Tag::Send, key, t),
                Err(_) => log.counters.send_failures += 1,
            }
            notify();
        }
    }
    log.write_to(&a.log, "component=raw-sender role=sender")?;
    Ok(())
}

/// The sender's rounds of a million ints, zero-copy or copied in.
fn send_big(
    p: &Peer<'_>,
    first: u64,
    period: u64,
    log: &mut ProbeLog,
    notify: &dyn Fn(),
) -> anyhow::Result<()> {
    let copy_in = p.args.fill == "copy-in";
    let svc = p.big_service()?;
    let publisher = svc
        .publisher_builder()
        .initial_max_slice_len(MILLION)
        .max_loaned_samples(2)
        .create()
        .map_err(ioe("publisher"))?;
    let mut data: Vec<i32> = vec![0; MILLION];
    fill_million_init(&mut data, 0);
    for k in 0..p.args.rounds {
        let round = first + k;
        rt_executor::os::sleep_until_ns(round * period);
        let key = key(0, round);
        let t = MonoTime::now();
        let sent = if copy_in {
            data[0] = key;
            publisher
                .loan_slice_uninit(MILLION)
                .map_err(ioe("loan"))
                .and_then(|s| s.write_from_slice(&data).send().map_err(ioe("send")))
        } else {
            publisher
                .loan_slice_uninit(MILLION)
                .map_err(ioe("loan"))
                .and_then(|mut s| {
                    fill_million(s.payload_mut(), key);
                    // SAFETY: `fill_million` wrote every one of the MILLION elements of the
                    // loan just above.
                    let s = unsafe { s.assume_init() };
                    s.send().map_err(ioe("send"))
                })
        };
        match sent {
            Ok(_) => log.record(Tag::Send, key, t),
            Err(_) => log.counters.send_failures += 1,
        }
        notify();
    }
    Ok(())
}

fn receive_loop(
    stop: &AtomicBool,
    listener: Option<&iceoryx2::port::listener::Listener<Svc>>,
    log: &mut ProbeLog,
    drain: &mut dyn FnMut(&mut ProbeLog),
) -> anyhow::Result<()> {
    match listener {
        None => {
            // Spinning: poll without pause.
            let mut n = 0u32;
            loop {
                drain(log);
                n = n.wrapping_add(1);
                if n.is_multiple_of(1024) && stop.load(Ordering::Acquire) {
                    return Ok(());
                }
            }
        }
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
                            // Drain the listener first: a sample that arrives after it brings
                            // its own notification.
                            let _ = l.try_wait(|_| {});
                            drain(log);
                        }
                        CallbackProgression::Continue
                    },
                    Duration::from_millis(50),
                )
                .map_err(ioe("wait"))?;
            }
            Ok(())
        }
    }
}

fn remove_prefix(prefix: &str) {
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().starts_with(prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// Runs one raw case: the receiver process, then the sender process, through `exe raw-peer`.
pub fn run(exe: &Path, case: &RawCase, work: &Path, timing: &Timing) -> RawOutcome {
    let mut out = RawOutcome {
        case: *case,
        stats: RoundStats::default(),
        obtained: Vec::new(),
        error: None,
        mismatches: 0,
    };
    let prefix = format!("lt{}_{}_", std::process::id(), case.id().replace('-', "_"));
    if let Err(e) = run_inner(exe, case, work, timing, &prefix, &mut out) {
        out.error = Some(format!("{e:#}"));
    }
    remove_prefix(&prefix);
    out
}

fn run_inner(
    exe: &Path,
    case: &RawCase,
    work: &Path,
    timing: &Timing,
    prefix: &str,
    out: &mut RawOutcome,
) -> anyhow::Result<()> {
    let dir = work.join(case.id());
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let period = case.platform_run().period();
    let rounds = (timing.warmup + timing.measure).as_nanos() / period.as_nanos();
    let common = |role: &str, log: &Path| {
        let mut c = Command::new(exe);
        c.arg("raw-peer")
            .arg("--role")
            .arg(role)
            .arg("--payload")
            .arg(case.spec.payload.as_str())
            .arg("--receiver")
            .arg(case.spec.receiver.as_str())
            .arg("--fill")
            .arg(case.spec.fill.unwrap_or(Fill::ZeroCopy).as_str())
            .arg("--prefix")
            .arg(prefix)
            .arg("--log")
            .arg(log)
            .arg("--period-us")
            .arg(period.as_micros().to_string())
            .arg("--rounds")
            .arg(rounds.to_string())
            .arg("--queue")
            .arg(queue_size(&case.platform_run()).to_string());
        c
    };
    let rlog = dir.join("receiver.log");
    let slog = dir.join("sender.log");
    let errs = std::fs::File::create(dir.join("stderr.log"))?;
    let mut receiver = common("receiver", &rlog)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::from(errs.try_clone()?))
        .spawn()
        .context("cannot start the raw receiver")?;
    let mut lines = BufReader::new(receiver.stdout.take().context("receiver stdout")?).lines();
    match lines.next() {
        Some(Ok(l)) if l.starts_with("ready") => out.obtained.push(l[6..].to_string()),
        other => {
            let _ = receiver.kill();
            let _ = receiver.wait();
            bail!("the raw receiver did not come up: {other:?}");
        }
    }
    let start = MonoTime::now() + Duration::from_millis(200);
    let sender = common("sender", &slog)
        .arg("--start-ns")
        .arg(start.as_nanos().to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::from(errs))
        .output();
    let sender = match sender {
        Ok(o) => o,
        Err(e) => {
            let _ = receiver.kill();
            let _ = receiver.wait();
            bail!("cannot run the raw sender: {e}");
        }
    };
    for l in String::from_utf8_lossy(&sender.stdout).lines() {
        if let Some(x) = l.strip_prefix("ready ") {
            out.obtained.push(x.to_string());
        }
    }
    std::thread::sleep(Duration::from_millis(20));
    drop(receiver.stdin.take());
    let deadline = Instant::now() + Duration::from_secs(10);
    let rstatus = loop {
        if let Some(s) = receiver.try_wait()? {
            break s;
        }
        if Instant::now() > deadline {
            let _ = receiver.kill();
            let _ = receiver.wait();
            bail!("the raw receiver did not stop");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    if !sender.status.success() || !rstatus.success() {
        bail!(
            "raw case failed (sender {}, receiver {rstatus}); see {}",
            sender.status,
            dir.join("stderr.log").display()
        );
    }
    let s = analysis::read_log(&slog)?;
    let r = analysis::read_log(&rlog)?;
    out.mismatches = r.counter("mismatches");
    let warmup = (timing.warmup.as_nanos() / period.as_nanos()) as usize;
    out.stats = analysis::rounds(&[s], &[r], warmup.max(5), false);
    Ok(())
}
