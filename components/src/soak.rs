//! `SoakNode`: the component of the soak test (`scripts/soak.sh`), one per engine process, in a
//! ring: node *i* sends to node *i+1* a [`SoakSample`] every cycle on its FIFO data output, one
//! every [`EVENT_EVERY`] cycles on its event output, and calls the `SoakEcho.echo` service of
//! node *i+1* every [`CALL_EVERY`] cycles (non-blocking, its answer collected
//! [`CALL_EVERY`] cycles later).
//!
//! Every sample carries its writer's incarnation (the process id: a restarted engine is a new
//! incarnation) and a sequence number counted from 0 per incarnation, so that the reader counts
//! what it lost by the numbers it received, not by the port's counters: a gap within one
//! incarnation is a lost sample (`data_lost`), a new incarnation is a writer restart
//! (`writer_restarts`, with the first number received from it in `restart_first_seq`: samples
//! sent before this reader was connected to the new writer). While no sample arrives the reader
//! counts the cycles without new data and the age of the last value it has; a run of at least
//! [`OUTAGE_CYCLES`] cycles without data is an *outage*, kept (up to [`MAX_OUTAGES`]) with when
//! it began, how many cycles it lasted and the age of the last value when data came again. The
//! platform has no stale flag for an input whose writer died: this is what a peer can observe.
//!
//! The counters are the component's own ([`Context::counter`], in the run report) and are also
//! written, every [`FLUSH_EVERY`] and when the component is destroyed, to
//! `<stats_dir>/<instance>-<pid>.json` by a thread of the component (never the executor's), so
//! that what an incarnation saw survives its SIGKILL up to the last flush. The cycle allocates
//! nothing and takes no lock: it loads and stores atomics.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use rt_executor::port::{
    Event, InputPort, MethodId, OutputPort, PendingCall, PortId, RequiredPort, ServiceDecl,
    ServiceMethod,
};
use rt_executor::registry::PortSignature;
use rt_executor::stats::Counter;
use rt_executor::{Component, ComponentResult, Context, ServiceRequest};

/// A cycle without a new sample is counted; this many in a row make an outage.
pub const OUTAGE_CYCLES: u64 = 20;
/// Outages kept per incarnation (later ones are counted in `outages`, not described).
pub const MAX_OUTAGES: usize = 64;
/// An event every this many cycles.
pub const EVENT_EVERY: u64 = 10;
/// A `SoakEcho.echo` call every this many cycles (each call wakes the provider's port thread:
/// at every cycle, 20 nodes' calls alone kept a 2-core host's realtime budget near its limit).
pub const CALL_EVERY: u64 = 10;
/// How often the stats file is rewritten.
pub const FLUSH_EVERY: Duration = Duration::from_millis(100);

/// What the soak nodes send: writer incarnation, sequence number, send time.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SoakSample {
    /// The writer's process id.
    pub incarnation: u64,
    /// Counted from 0 by each incarnation.
    pub seq: u64,
    /// Send time (CLOCK_MONOTONIC ns).
    pub sent_ns: u64,
}
rt_executor::port_data!(SoakSample);

/// `SoakEcho.echo(unsigned long long) -> unsigned long long`: answers its argument.
pub struct Echo;

impl ServiceMethod for Echo {
    const NAME: &'static str = "echo";
    type Request = u64;
    type Response = u64;
    const BLOCKING: bool = false;
}

/// The `SoakEcho` service port type.
pub fn soak_echo(port: &str) -> ServiceDecl {
    ServiceDecl::new(port, "SoakEcho").method::<Echo>()
}

/// The ports `SoakNode` opens.
pub fn soak_ports() -> PortSignature {
    PortSignature::new()
        .data_output::<SoakSample>("DataOut")
        .data_input::<SoakSample>("DataIn")
        .event_output::<SoakSample>("EventOut")
        .event_input::<SoakSample>("EventIn")
        .service_required(soak_echo("EchoOut"))
        .service_provided(soak_echo("EchoIn"))
}

/// Counter names, in the order of [`Stats::counters`].
const NAMES: [&str; 20] = [
    "cycles",
    "data_received",
    "data_lost",
    "data_out_of_order",
    "writer_restarts",
    "restart_first_seq",
    "cycles_without_data",
    "max_cycles_without_data",
    "max_last_value_age_us",
    "outages",
    "events_received",
    "events_lost",
    "event_writer_restarts",
    "calls_answered",
    "calls_failed",
    "calls_wrong",
    "deadline_misses",
    "overruns",
    "over_budget",
    "late_starts",
];

/// Indices into [`NAMES`].
mod ix {
    pub const CYCLES: usize = 0;
    pub const DATA_RECEIVED: usize = 1;
    pub const DATA_LOST: usize = 2;
    pub const DATA_OUT_OF_ORDER: usize = 3;
    pub const WRITER_RESTARTS: usize = 4;
    pub const RESTART_FIRST_SEQ: usize = 5;
    pub const CYCLES_WITHOUT_DATA: usize = 6;
    pub const MAX_CYCLES_WITHOUT_DATA: usize = 7;
    pub const MAX_AGE_US: usize = 8;
    pub const OUTAGES: usize = 9;
    pub const EVENTS_RECEIVED: usize = 10;
    pub const EVENTS_LOST: usize = 11;
    pub const EVENT_WRITER_RESTARTS: usize = 12;
    pub const CALLS_ANSWERED: usize = 13;
    pub const CALLS_FAILED: usize = 14;
    pub const CALLS_WRONG: usize = 15;
    pub const DEADLINE_MISSES: usize = 16;
    pub const OVERRUNS: usize = 17;
    pub const OVER_BUDGET: usize = 18;
    pub const LATE_STARTS: usize = 19;
}

/// One outage: start (CLOCK_MONOTONIC ns of the first cycle without data), cycles it lasted,
/// age of the last value (µs) when data came again.
#[derive(Default)]
struct Outage {
    start_ns: AtomicU64,
    cycles: AtomicU64,
    age_at_resume_us: AtomicU64,
}

/// What the component and its flush thread share.
struct Stats {
    counters: Vec<Counter>,
    outages: Vec<Outage>,
    started_ns: AtomicU64,
    done: AtomicBool,
}

impl Stats {
    fn c(&self, i: usize) -> &Counter {
        &self.counters[i]
    }

    /// The stats as one JSON object (cold path: the flush thread).
    fn to_json(&self, instance: &str, pid: u32) -> String {
        let mut s = format!(
            "{{\"instance\":\"{instance}\",\"pid\":{pid},\"started_ns\":{},\"written_ns\":{}",
            self.started_ns.load(Ordering::Relaxed),
            rt_executor::time::MonoTime::now().as_nanos()
        );
        for (n, c) in NAMES.iter().zip(&self.counters) {
            s.push_str(&format!(",\"{n}\":{}", c.get()));
        }
        s.push_str(",\"outage_list\":[");
        let kept = (self.c(ix::OUTAGES).get() as usize).min(MAX_OUTAGES);
        for (i, o) in self.outages.iter().take(kept).enumerate() {
            if i > 0 {
                s.push(',');
            }
            s.push_str(&format!(
                "{{\"start_ns\":{},\"cycles\":{},\"age_at_resume_us\":{}}}",
                o.start_ns.load(Ordering::Relaxed),
                o.cycles.load(Ordering::Relaxed),
                o.age_at_resume_us.load(Ordering::Relaxed)
            ));
        }
        s.push_str("]}\n");
        s
    }
}

/// Writes the stats file every [`FLUSH_EVERY`] until `done`, then once more.
fn flush_loop(stats: Arc<Stats>, path: std::path::PathBuf, instance: String) {
    let pid = std::process::id();
    let tmp = path.with_extension("tmp");
    loop {
        let last = stats.done.load(Ordering::Acquire);
        let text = stats.to_json(&instance, pid);
        // Written whole then renamed: a reader never sees half a file, even after SIGKILL.
        if std::fs::write(&tmp, text).is_ok() {
            let _ = std::fs::rename(&tmp, &path);
        }
        if last {
            return;
        }
        std::thread::sleep(FLUSH_EVERY);
    }
}

/// Per-writer sequence tracking of one input.
#[derive(Default, Clone, Copy)]
struct Track {
    incarnation: u64,
    next_seq: u64,
}

impl Track {
    /// Accounts for one received sample: returns (lost, out of order, new incarnation).
    fn see(&mut self, s: &SoakSample) -> (u64, bool, bool) {
        if s.incarnation != self.incarnation {
            let first = self.incarnation == 0;
            self.incarnation = s.incarnation;
            self.next_seq = s.seq + 1;
            return (0, false, !first);
        }
        if s.seq < self.next_seq {
            return (0, true, false);
        }
        let lost = s.seq - self.next_seq;
        self.next_seq = s.seq + 1;
        (lost, false, false)
    }
}

/// The soak test's node (see the module).
pub struct SoakNode {
    stats: Arc<Stats>,
    flusher: Option<std::thread::JoinHandle<()>>,
    incarnation: u64,
    seq: u64,
    event_seq: u64,
    call_seq: u64,
    data_out: Option<OutputPort<SoakSample>>,
    data_in: Option<InputPort<SoakSample>>,
    event_out: Option<OutputPort<SoakSample>>,
    event_in: Option<PortId>,
    echo_out: Option<(RequiredPort, MethodId<Echo>)>,
    echo_in: Option<PortId>,
    pending: Option<(PendingCall<Echo>, u64)>,
    data_track: Track,
    event_track: Track,
    /// Whether a first sample arrived (cycles before it are not counted as without data).
    seen_data: bool,
    last_sent_ns: u64,
    run_without: u64,
}

impl Default for SoakNode {
    fn default() -> Self {
        SoakNode {
            stats: Arc::new(Stats {
                counters: Vec::new(),
                outages: Vec::new(),
                started_ns: AtomicU64::new(0),
                done: AtomicBool::new(false),
            }),
            flusher: None,
            incarnation: u64::from(std::process::id()),
            seq: 0,
            event_seq: 0,
            call_seq: 0,
            data_out: None,
            data_in: None,
            event_out: None,
            event_in: None,
            echo_out: None,
            echo_in: None,
            pending: None,
            data_track: Track::default(),
            event_track: Track::default(),
            seen_data: false,
            last_sent_ns: 0,
            run_without: 0,
        }
    }
}

impl SoakNode {
    fn sample(&self, seq: u64, now: u64) -> SoakSample {
        SoakSample {
            incarnation: self.incarnation,
            seq,
            sent_ns: now,
        }
    }

    /// Receives every pending data sample; accounts for cycles without data and outages.
    fn receive_data(&mut self, now: u64) -> ComponentResult {
        let st = Arc::clone(&self.stats);
        // The age of the value this reader had before this cycle's samples.
        let age_us = now.saturating_sub(self.last_sent_ns) / 1000;
        let mut got = 0u64;
        if let Some(d) = &mut self.data_in {
            while let Some(s) = d.receive()? {
                let s = *s;
                let (lost, ooo, restart) = self.data_track.see(&s);
                st.c(ix::DATA_LOST).add(lost);
                if ooo {
                    st.c(ix::DATA_OUT_OF_ORDER).incr();
                }
                if restart {
                    st.c(ix::WRITER_RESTARTS).incr();
                    st.c(ix::RESTART_FIRST_SEQ).add(s.seq);
                }
                self.last_sent_ns = s.sent_ns;
                got += 1;
            }
        }
        st.c(ix::DATA_RECEIVED).add(got);
        if got > 0 {
            if self.run_without >= OUTAGE_CYCLES {
                let n = st.c(ix::OUTAGES).get() as usize;
                if let Some(o) = st.outages.get(n.saturating_sub(1)) {
                    o.cycles.store(self.run_without, Ordering::Relaxed);
                    o.age_at_resume_us.store(age_us, Ordering::Relaxed);
                }
            }
            self.seen_data = true;
            self.run_without = 0;
        } else if self.seen_data {
            self.run_without += 1;
            st.c(ix::CYCLES_WITHOUT_DATA).incr();
            if self.run_without > st.c(ix::MAX_CYCLES_WITHOUT_DATA).get() {
                st.c(ix::MAX_CYCLES_WITHOUT_DATA).set(self.run_without);
            }
            if age_us > st.c(ix::MAX_AGE_US).get() {
                st.c(ix::MAX_AGE_US).set(age_us);
            }
            if self.run_without == OUTAGE_CYCLES {
                let n = st.c(ix::OUTAGES).get() as usize;
                if let Some(o) = st.outages.get(n) {
                    let start = now.saturating_sub(OUTAGE_CYCLES.saturating_sub(1) * 1_000_000);
                    o.start_ns.store(start, Ordering::Relaxed);
                    o.cycles.store(self.run_without, Ordering::Relaxed);
                }
                st.c(ix::OUTAGES).incr();
            } else if self.run_without > OUTAGE_CYCLES {
                let n = st.c(ix::OUTAGES).get() as usize;
                if let Some(o) = st.outages.get(n.saturating_sub(1)) {
                    o.cycles.store(self.run_without, Ordering::Relaxed);
                }
            }
        }
        Ok(())
    }

    /// Collects the previous call's answer and makes the next call.
    fn call(&mut self) {
        let st = &self.stats;
        let Some((port, m)) = &mut self.echo_out else {
            return;
        };
        if let Some((p, arg)) = self.pending.take() {
            match port.poll(&p) {
                Ok(Some(v)) if v == arg => st.c(ix::CALLS_ANSWERED).incr(),
                Ok(Some(_)) => st.c(ix::CALLS_WRONG).incr(),
                Ok(None) => {
                    // Unanswered by the next call: counted as failed and forgotten.
                    st.c(ix::CALLS_FAILED).incr();
                    port.cancel(p);
                }
                Err(_) => st.c(ix::CALLS_FAILED).incr(),
            }
        }
        self.call_seq += 1;
        match port.call_nonblocking(*m, &self.call_seq) {
            Ok(p) => self.pending = Some((p, self.call_seq)),
            Err(_) => st.c(ix::CALLS_FAILED).incr(),
        }
    }
}

impl Component for SoakNode {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        let dir = ctx
            .properties()
            .get("stats_dir")
            .ok_or("property stats_dir (the directory of the stats files) is missing")?
            .to_string();
        let counters = NAMES.iter().map(|n| ctx.counter(n)).collect();
        let outages = (0..MAX_OUTAGES).map(|_| Outage::default()).collect();
        self.stats = Arc::new(Stats {
            counters,
            outages,
            started_ns: AtomicU64::new(0),
            done: AtomicBool::new(false),
        });
        self.data_out = Some(ctx.data_output::<SoakSample>("DataOut").open()?);
        self.data_in = Some(ctx.data_input::<SoakSample>("DataIn").open()?);
        self.event_out = Some(ctx.event_output::<SoakSample>("EventOut").open()?);
        self.event_in = Some(ctx.event_input::<SoakSample>("EventIn").open()?);
        let port = ctx.service_required(&soak_echo("EchoOut")).open()?;
        let m = port.method::<Echo>()?;
        self.echo_out = Some((port, m));
        self.echo_in = Some(ctx.service_provided(&soak_echo("EchoIn")).open()?);
        let path = std::path::Path::new(&dir).join(format!(
            "{}-{}.json",
            ctx.name().replace('/', "_"),
            std::process::id()
        ));
        let stats = Arc::clone(&self.stats);
        let instance = ctx.name().to_string();
        self.flusher = Some(
            std::thread::Builder::new()
                .name("soak-stats".into())
                .spawn(move || flush_loop(stats, path, instance))
                .map_err(|e| format!("cannot start the stats thread: {e}"))?,
        );
        Ok(())
    }

    fn on_start(&mut self, ctx: &mut Context) -> ComponentResult {
        self.stats
            .started_ns
            .store(ctx.now().as_nanos(), Ordering::Relaxed);
        Ok(())
    }

    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        let now = ctx.now().as_nanos();
        let st = Arc::clone(&self.stats);
        st.c(ix::CYCLES).incr();
        let cycle = ctx.cycle();
        if cycle.period > Duration::ZERO && ctx.now().saturating_since(cycle.release) > cycle.period
        {
            st.c(ix::LATE_STARTS).incr();
        }
        let own = ctx.stats();
        st.c(ix::DEADLINE_MISSES)
            .set(own.deadline_misses.load(Ordering::Relaxed));
        st.c(ix::OVERRUNS).set(own.overruns.load(Ordering::Relaxed));
        st.c(ix::OVER_BUDGET)
            .set(own.over_budget.load(Ordering::Relaxed));
        self.receive_data(now)?;
        let s = self.sample(self.seq, now);
        if let Some(d) = &mut self.data_out {
            d.send(s)?;
        }
        self.seq += 1;
        if self.seq.is_multiple_of(EVENT_EVERY) {
            let e = self.sample(self.event_seq, now);
            if let Some(o) = &mut self.event_out {
                o.send(e)?;
            }
            self.event_seq += 1;
        }
        if self.seq.is_multiple_of(CALL_EVERY) {
            self.call();
        }
        Ok(())
    }

    fn on_event(&mut self, _ctx: &mut Context, event: &Event<'_>) -> ComponentResult {
        if Some(event.port_id()) != self.event_in {
            return Ok(());
        }
        let s = *event.get::<SoakSample>()?;
        let (lost, _, restart) = self.event_track.see(&s);
        self.stats.c(ix::EVENTS_RECEIVED).incr();
        self.stats.c(ix::EVENTS_LOST).add(lost);
        if restart {
            self.stats.c(ix::EVENT_WRITER_RESTARTS).incr();
        }
        Ok(())
    }

    fn on_request(
        &mut self,
        _ctx: &mut Context,
        request: &mut ServiceRequest<'_>,
    ) -> ComponentResult {
        if let Some(v) = request.decode::<Echo>()? {
            let v = *v;
            request.respond::<Echo>(&v)?;
        }
        Ok(())
    }

    fn on_destroy(&mut self, _ctx: &mut Context) -> ComponentResult {
        self.stats.done.store(true, Ordering::Release);
        if let Some(f) = self.flusher.take() {
            let _ = f.join();
        }
        Ok(())
    }
}

impl Drop for SoakNode {
    fn drop(&mut self) {
        self.stats.done.store(true, Ordering::Release);
        if let Some(f) = self.flusher.take() {
            let _ = f.join();
        }
    }
}

/// Registers `SoakNode` and its payload type.
pub fn register(r: &mut rt_executor::registry::Registry) {
    r.port_type::<SoakSample>();
    r.component(
        "SoakNode",
        "soak test ring node: FIFO data, events and SoakEcho calls to the next node, losses counted by sequence number (property stats_dir)",
        |_| Ok(Box::new(SoakNode::default())),
    )
    .ports(soak_ports());
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(incarnation: u64, seq: u64) -> SoakSample {
        SoakSample {
            incarnation,
            seq,
            sent_ns: 0,
        }
    }

    #[test]
    fn tracking_counts_gaps_within_an_incarnation_and_restarts_apart() {
        let mut t = Track::default();
        // The first sample of the first writer: neither a loss nor a restart, whatever its seq.
        assert_eq!(t.see(&s(10, 5)), (0, false, false));
        assert_eq!(t.see(&s(10, 6)), (0, false, false));
        assert_eq!(t.see(&s(10, 9)), (2, false, false));
        assert_eq!(t.see(&s(10, 8)), (0, true, false));
        // A new incarnation starts its own numbering: a restart, no loss.
        assert_eq!(t.see(&s(11, 0)), (0, false, true));
        assert_eq!(t.see(&s(11, 1)), (0, false, false));
    }

    #[test]
    fn stats_json_lists_every_counter_and_the_outages_kept() {
        let st = Stats {
            counters: NAMES.iter().map(|_| Counter::default()).collect(),
            outages: (0..MAX_OUTAGES).map(|_| Outage::default()).collect(),
            started_ns: AtomicU64::new(7),
            done: AtomicBool::new(false),
        };
        st.c(ix::DATA_LOST).add(3);
        st.c(ix::OUTAGES).add(1);
        st.outages[0].cycles.store(42, Ordering::Relaxed);
        let j = st.to_json("soak00", 99);
        for n in NAMES {
            assert!(j.contains(&format!("\"{n}\":")), "{n} missing in {j}");
        }
        assert!(j.contains("\"data_lost\":3"));
        assert!(j.contains("\"outage_list\":[{\"start_ns\":0,\"cycles\":42,"));
        assert!(j.starts_with("{\"instance\":\"soak00\",\"pid\":99,\"started_ns\":7,"));
    }
}
