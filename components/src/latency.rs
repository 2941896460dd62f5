//! The latency-test sender and receiver of the paper's Table 1 (`latency-tests` deploys them).
//!
//! * [`LatencySender`] (registered as `LatencySender`): every cycle of its periodic executor it
//!   takes a `CLOCK_MONOTONIC` timestamp and sends one message — over a data output, an event
//!   output, or as a non-blocking call of a required service port, whose answer it then
//!   awaits in `on_update` and logs: busy-polling for `call_spin_us`, then polling every
//!   20 µs while sleeping in between, bounded by `call_timeout_us`. (A realtime caller that
//!   only spun could starve the provider's thread when the kernel woke it on the caller's core;
//!   the transport's own blocking wait spins, then sleeps, for the same reason.)
//! * [`LatencyReceiver`] (registered as `LatencyReceiver`): receives on a data input (in
//!   `on_execute`: a spinning receiver when the component is aperiodic, a woken one when it is
//!   passive), an event input (`on_event`) or a provided service port (`on_request`), and takes
//!   a timestamp as soon as it holds the message.
//!
//! # Messages
//!
//! The payload is exactly what the paper sends: one `int` (`i32`) or a million of them
//! (`[i32]`). The first (and, for a million, also the last) element is the message's *key*
//! ([`key`]): the sender's index and the round, the release time of the sender's cycle divided
//! by its period. Release times are absolute `CLOCK_MONOTONIC` multiples of the period, so
//! senders of one application agree on the round. Timestamps never travel in the message: each
//! side logs `(key, time)` and the logs are joined afterwards, which is valid because
//! `CLOCK_MONOTONIC` is shared by every process of a host.
//!
//! A million ints are sent in one of two ways (property `fill`):
//! * `zero-copy`: loaned from the port and written in place; the sender writes only what it
//!   produces, the key at both ends (the other elements are left as the loaned buffer holds
//!   them, as for a producer that generates its data directly in the loan);
//! * `copy-in`: the sender keeps its million ints in its own `Vec` and the port copies them
//!   into the loan (`OutputPort::send_copy`); the timestamp is taken before the copy. Service
//!   requests are always copied in (a required port copies the request).
//!
//! # Steady state
//!
//! Logs are pre-sized in `on_initialize` (`capacity` records); a full log counts overflow and
//! drops the record, it never grows. Sending, receiving and logging allocate nothing, lock
//! nothing and print nothing. The log is written to the file named by property `log` when the
//! component stops (`on_stop`; or when it is destroyed without having stopped, after an
//! error), off the realtime path.
//!
//! # Properties
//!
//! | property | values | default |
//! |---|---|---|
//! | `kind` | `data`, `event`, `service` | `data` |
//! | `payload` | `int`, `1M` | `int` |
//! | `fill` (sender, `1M`) | `zero-copy`, `copy-in` | `zero-copy` |
//! | `index` (sender) | 0..=255, the sender's number in the key | 0 |
//! | `capacity` | records the log holds | 100000 |
//! | `log` | file written on stop | none (not written) |
//! | `spin_yield` (receiver) | `true`: `sched_yield` after an empty poll, so that several spinning receivers can share a core | `false` |
//! | `call_timeout_us` (sender, service) | how long after the cycle's release `on_update` waits for the answer | 100000 |
//! | `call_spin_us` (sender, service) | how long `on_update` busy-polls before it sleeps between polls | 20 |
//!
//! Ports: data/event senders output `out`, receivers input `in`; service senders require and
//! receivers provide `probe`, of service type `LatencyProbe` (`void probe(int)`, non-blocking)
//! or `LatencyProbeBig` (`void probe(std::vector<int>)`, non-blocking).

use std::io::Write as _;
use std::path::PathBuf;
use std::time::Duration;

use rt_executor::port::{
    Event, InputPort, MethodId, OutputPort, PendingCall, PortId, RequiredPort, ServiceDecl,
    ServiceMethod,
};
use rt_executor::registry::Registry;
use rt_executor::{
    ComponentError, ComponentResult, Context, MonoTime, ServiceRequest, port::InputPolicy,
};

/// Elements of the large payload.
pub const MILLION: usize = 1_000_000;

/// Largest sender index a key can carry.
pub const MAX_SENDER_INDEX: u32 = 255;

const ROUND_BITS: u32 = 23;
const ROUND_MASK: u64 = (1 << ROUND_BITS) - 1;

/// The key of the message of sender `index` in `round`: `index << 23 | round mod 2^23`
/// (non-negative; unique within any 2^23 consecutive rounds).
#[inline]
pub fn key(index: u32, round: u64) -> i32 {
    let v = (u64::from(index.min(MAX_SENDER_INDEX)) << ROUND_BITS) | (round & ROUND_MASK);
    v as i32
}

/// The sender index and round (mod 2^23) of a key.
#[inline]
pub fn split_key(key: i32) -> (u32, u32) {
    let v = key as u32;
    (v >> ROUND_BITS, v & ROUND_MASK as u32)
}

/// `LatencyProbe.probe(int)`: a non-blocking call without result (OPRoS: a non-blocking call
/// returns no value); the caller polls the call until the provider has answered it.
pub struct Probe;

impl ServiceMethod for Probe {
    const NAME: &'static str = "probe";
    type Request = i32;
    type Response = ();
    const BLOCKING: bool = false;
}

/// `LatencyProbeBig.probe(std::vector<int>)`: as [`Probe`], with a million ints.
pub struct ProbeBig;

impl ServiceMethod for ProbeBig {
    const NAME: &'static str = "probe";
    type Request = [i32];
    type Response = ();
    const BLOCKING: bool = false;
    const MAX_LEN: usize = MILLION;
}

/// The `LatencyProbe` service port type (one int).
pub fn probe_service(port: &str) -> ServiceDecl {
    ServiceDecl::new(port, "LatencyProbe").method::<Probe>()
}

/// The `LatencyProbeBig` service port type (a million ints).
pub fn probe_big_service(port: &str) -> ServiceDecl {
    ServiceDecl::new(port, "LatencyProbeBig").method::<ProbeBig>()
}

/// Port kind under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Data ports.
    Data,
    /// Event ports.
    Event,
    /// Service ports.
    Service,
}

impl Kind {
    fn parse(s: &str) -> Option<Kind> {
        match s {
            "data" => Some(Kind::Data),
            "event" => Some(Kind::Event),
            "service" => Some(Kind::Service),
            _ => None,
        }
    }

    /// The property value.
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Data => "data",
            Kind::Event => "event",
            Kind::Service => "service",
        }
    }
}

/// Payload size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Payload {
    /// One `i32`.
    Int,
    /// [`MILLION`] `i32`s.
    Million,
}

impl Payload {
    fn parse(s: &str) -> Option<Payload> {
        match s {
            "int" => Some(Payload::Int),
            "1M" => Some(Payload::Million),
            _ => None,
        }
    }

    /// The property value.
    pub fn as_str(self) -> &'static str {
        match self {
            Payload::Int => "int",
            Payload::Million => "1M",
        }
    }
}

/// How a sender fills a million-int message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fill {
    /// Written in place in a loaned buffer.
    ZeroCopy,
    /// Copied in from the sender's own `Vec`.
    CopyIn,
}

impl Fill {
    fn parse(s: &str) -> Option<Fill> {
        match s {
            "zero-copy" => Some(Fill::ZeroCopy),
            "copy-in" => Some(Fill::CopyIn),
            _ => None,
        }
    }

    /// The property value.
    pub fn as_str(self) -> &'static str {
        match self {
            Fill::ZeroCopy => "zero-copy",
            Fill::CopyIn => "copy-in",
        }
    }
}

/// What a log record marks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tag {
    /// A sender sent the message (timestamp taken before loan/copy/send).
    Send,
    /// A receiver holds the message.
    Receive,
    /// A service caller holds the response.
    Done,
}

impl Tag {
    /// The letter of the log line.
    pub fn letter(self) -> char {
        match self {
            Tag::Send => 'S',
            Tag::Receive => 'R',
            Tag::Done => 'D',
        }
    }

    /// The tag of a log line's letter.
    pub fn from_letter(c: char) -> Option<Tag> {
        match c {
            'S' => Some(Tag::Send),
            'R' => Some(Tag::Receive),
            'D' => Some(Tag::Done),
            _ => None,
        }
    }
}

/// One log record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Record {
    /// What happened.
    pub tag: Tag,
    /// The message key.
    pub key: i32,
    /// When (`CLOCK_MONOTONIC` ns).
    pub t_ns: u64,
}

/// Counts kept beside the log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LogCounters {
    /// Records dropped because the log was full.
    pub overflow: u64,
    /// Sends (or calls) the port refused.
    pub send_failures: u64,
    /// Receive errors (malformed payloads, transport failures).
    pub receive_errors: u64,
    /// Messages whose two ends did not carry the same key.
    pub mismatches: u64,
    /// Calls that failed (no provider, rejected).
    pub call_failures: u64,
    /// Calls not answered within `call_timeout_us`.
    pub timeouts: u64,
}

/// A pre-sized log of `(tag, key, time)` records.
#[derive(Debug)]
pub struct LatencyLog {
    records: Vec<Record>,
    /// Its counters.
    pub counters: LogCounters,
}

impl Default for LatencyLog {
    fn default() -> Self {
        LatencyLog::with_capacity(0)
    }
}

impl LatencyLog {
    /// A log that holds `capacity` records without allocating.
    pub fn with_capacity(capacity: usize) -> Self {
        LatencyLog {
            records: Vec::with_capacity(capacity),
            counters: LogCounters::default(),
        }
    }

    /// Appends a record, or counts an overflow when full. Never allocates.
    #[inline]
    pub fn record(&mut self, tag: Tag, key: i32, t: MonoTime) {
        if self.records.len() < self.records.capacity() {
            self.records.push(Record {
                tag,
                key,
                t_ns: t.as_nanos(),
            });
        } else {
            self.counters.overflow += 1;
        }
    }

    /// The records, in order.
    pub fn records(&self) -> &[Record] {
        &self.records
    }

    /// Writes the log: `#` header lines (`meta`, then the counters), then one `<tag> <key>
    /// <t_ns>` line per record.
    pub fn write_to(&self, path: &std::path::Path, meta: &str) -> std::io::Result<()> {
        let f = std::fs::File::create(path)?;
        let mut w = std::io::BufWriter::new(f);
        let c = &self.counters;
        writeln!(w, "# opros-latency-log 1")?;
        writeln!(w, "# {meta}")?;
        writeln!(
            w,
            "# counters records={} overflow={} send_failures={} receive_errors={} mismatches={} \
             call_failures={} timeouts={}",
            self.records.len(),
            c.overflow,
            c.send_failures,
            c.receive_errors,
            c.mismatches,
            c.call_failures,
            c.timeouts
        )?;
        for r in &self.records {
            writeln!(w, "{} {} {}", r.tag.letter(), r.key, r.t_ns)?;
        }
        w.flush()
    }
}

/// Properties common to both components.
#[derive(Debug, Clone)]
struct Common {
    kind: Kind,
    payload: Payload,
    capacity: usize,
    log: Option<PathBuf>,
}

fn bad(name: &str, value: &str, expected: &str) -> ComponentError {
    ComponentError::from(format!(
        "property '{name}' = '{value}' is not valid: expected {expected}"
    ))
}

impl Common {
    fn read(ctx: &Context) -> Result<Common, ComponentError> {
        let p = ctx.properties();
        let kind_s = p.get("kind").unwrap_or("data");
        let kind =
            Kind::parse(kind_s).ok_or_else(|| bad("kind", kind_s, "data, event or service"))?;
        let payload_s = p.get("payload").unwrap_or("int");
        let payload =
            Payload::parse(payload_s).ok_or_else(|| bad("payload", payload_s, "int or 1M"))?;
        let capacity = p.parse_or::<usize>("capacity", 100_000)?;
        let log = p.get("log").filter(|s| !s.is_empty()).map(PathBuf::from);
        Ok(Common {
            kind,
            payload,
            capacity,
            log,
        })
    }

    fn meta(&self, ctx: &Context, role: &str, extra: &str) -> String {
        format!(
            "component={} role={role} kind={} payload={}{extra}",
            ctx.name(),
            self.kind.as_str(),
            self.payload.as_str()
        )
    }
}

/// Elements of one message of `payload`.
fn max_len(payload: Payload) -> usize {
    match payload {
        Payload::Int => 1,
        Payload::Million => MILLION,
    }
}

enum SendPort {
    Int(OutputPort<i32>),
    Big(OutputPort<[i32]>),
    Call(RequiredPort, MethodId<Probe>),
    CallBig(RequiredPort, MethodId<ProbeBig>),
}

enum Pending {
    None,
    Int(PendingCall<Probe>),
    Big(PendingCall<ProbeBig>),
}

/// Sends one timestamped message per cycle (see the module docs).
pub struct LatencySender {
    common: Option<Common>,
    fill: Fill,
    index: u32,
    call_timeout: Duration,
    call_spin: Duration,
    port: Option<SendPort>,
    /// The sender's own million ints (copy-in and service requests).
    data: Vec<i32>,
    pending: Pending,
    pending_key: i32,
    log: LatencyLog,
    own_round: u64,
    saved: bool,
}

impl Default for LatencySender {
    fn default() -> Self {
        LatencySender {
            common: None,
            fill: Fill::ZeroCopy,
            index: 0,
            call_timeout: Duration::from_millis(100),
            call_spin: Duration::from_micros(20),
            port: None,
            data: Vec::new(),
            pending: Pending::None,
            pending_key: 0,
            log: LatencyLog::with_capacity(0),
            own_round: 0,
            saved: false,
        }
    }
}

impl LatencySender {
    /// The log so far.
    pub fn log(&self) -> &LatencyLog {
        &self.log
    }

    fn round(&mut self, ctx: &Context) -> u64 {
        let c = ctx.cycle();
        match c.release.as_nanos().checked_div(c.period.as_nanos() as u64) {
            Some(round) => round,
            None => {
                // Not periodic: number the messages.
                self.own_round += 1;
                self.own_round
            }
        }
    }
}

impl rt_executor::Component for LatencySender {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        let common = Common::read(ctx)?;
        let p = ctx.properties();
        let fill_s = p.get("fill").unwrap_or("zero-copy");
        self.fill =
            Fill::parse(fill_s).ok_or_else(|| bad("fill", fill_s, "zero-copy or copy-in"))?;
        self.index = p.parse_or::<u32>("index", 0)?;
        if self.index > MAX_SENDER_INDEX {
            return Err(bad(
                "index",
                &self.index.to_string(),
                "a sender index of at most 255",
            ));
        }
        self.call_timeout = Duration::from_micros(p.parse_or::<u64>("call_timeout_us", 100_000)?);
        self.call_spin = Duration::from_micros(p.parse_or::<u64>("call_spin_us", 20)?);
        let n = max_len(common.payload);
        self.port = Some(match (common.kind, common.payload) {
            (Kind::Data, Payload::Int) => {
                SendPort::Int(ctx.data_output::<i32>("out").max_len(n).open()?)
            }
            (Kind::Data, Payload::Million) => {
                SendPort::Big(ctx.data_output::<[i32]>("out").max_len(n).open()?)
            }
            (Kind::Event, Payload::Int) => {
                SendPort::Int(ctx.event_output::<i32>("out").max_len(n).open()?)
            }
            (Kind::Event, Payload::Million) => {
                SendPort::Big(ctx.event_output::<[i32]>("out").max_len(n).open()?)
            }
            (Kind::Service, Payload::Int) => {
                let port = ctx.service_required(&probe_service("probe")).open()?;
                let m = port.method::<Probe>()?;
                SendPort::Call(port, m)
            }
            (Kind::Service, Payload::Million) => {
                let port = ctx.service_required(&probe_big_service("probe")).open()?;
                let m = port.method::<ProbeBig>()?;
                SendPort::CallBig(port, m)
            }
        });
        let needs_vec = common.payload == Payload::Million
            && (self.fill == Fill::CopyIn || common.kind == Kind::Service);
        if needs_vec {
            // The user's data, written once: every element is touched now, not in a cycle.
            self.data = (0..MILLION as i32).collect();
        }
        let records = if common.kind == Kind::Service {
            common.capacity.saturating_mul(2)
        } else {
            common.capacity
        };
        self.log = LatencyLog::with_capacity(records);
        self.common = Some(common);
        Ok(())
    }

    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        let round = self.round(ctx);
        let key = key(self.index, round);
        let fill = self.fill;
        let Some(port) = self.port.as_mut() else {
            return Err(ComponentError::Failed("latency sender not initialised"));
        };
        match port {
            SendPort::Int(out) => {
                let t = MonoTime::now();
                match out.send(key) {
                    Ok(()) => self.log.record(Tag::Send, key, t),
                    Err(_) => self.log.counters.send_failures += 1,
                }
            }
            SendPort::Big(out) => {
                let t = MonoTime::now();
                let sent = match fill {
                    Fill::ZeroCopy => match out.loan_slice_uninit(MILLION) {
                        Ok(mut loan) => {
                            let s = loan.as_uninit_mut();
                            s[0].write(key);
                            s[MILLION - 1].write(key);
                            loan.send()
                        }
                        Err(e) => Err(e),
                    },
                    Fill::CopyIn => {
                        self.data[0] = key;
                        self.data[MILLION - 1] = key;
                        out.send_copy(&self.data)
                    }
                };
                match sent {
                    Ok(()) => self.log.record(Tag::Send, key, t),
                    Err(_) => self.log.counters.send_failures += 1,
                }
            }
            SendPort::Call(port, m) => {
                if let Pending::Int(p) = std::mem::replace(&mut self.pending, Pending::None) {
                    port.cancel(p);
                }
                let t = MonoTime::now();
                match port.call_nonblocking(*m, &key) {
                    Ok(p) => {
                        self.pending = Pending::Int(p);
                        self.pending_key = key;
                        self.log.record(Tag::Send, key, t);
                    }
                    Err(_) => self.log.counters.send_failures += 1,
                }
            }
            SendPort::CallBig(port, m) => {
                if let Pending::Big(p) = std::mem::replace(&mut self.pending, Pending::None) {
                    port.cancel(p);
                }
                let t = MonoTime::now();
                self.data[0] = key;
                self.data[MILLION - 1] = key;
                match port.call_nonblocking(*m, &self.data[..]) {
                    Ok(p) => {
                        self.pending = Pending::Big(p);
                        self.pending_key = key;
                        self.log.record(Tag::Send, key, t);
                    }
                    Err(_) => self.log.counters.send_failures += 1,
                }
            }
        }
        Ok(())
    }

    fn on_update(&mut self, ctx: &mut Context) -> ComponentResult {
        // Service senders: wait for the answer of this cycle's call, so that every caller of a
        // shared executor has its answer before the cycle ends. The timeout counts from the
        // release, so that callers sharing an executor share one deadline.
        let c = ctx.cycle();
        let from = if c.period.is_zero() {
            MonoTime::now()
        } else {
            c.release
        };
        let deadline = from + self.call_timeout;
        let spin_until = MonoTime::now() + self.call_spin;
        let key = self.pending_key;
        let Some(port) = self.port.as_mut() else {
            return Ok(());
        };
        loop {
            let outcome = match (&mut *port, &self.pending) {
                (SendPort::Call(port, _), Pending::Int(p)) => port.poll(p),
                (SendPort::CallBig(port, _), Pending::Big(p)) => port.poll(p),
                _ => return Ok(()),
            };
            match outcome {
                Ok(Some(())) => {
                    let t = MonoTime::now();
                    self.log.record(Tag::Done, key, t);
                    self.pending = Pending::None;
                    return Ok(());
                }
                Ok(None) => {
                    let now = MonoTime::now();
                    if now >= deadline {
                        self.log.counters.timeouts += 1;
                        match (
                            &mut *port,
                            std::mem::replace(&mut self.pending, Pending::None),
                        ) {
                            (SendPort::Call(port, _), Pending::Int(p)) => port.cancel(p),
                            (SendPort::CallBig(port, _), Pending::Big(p)) => port.cancel(p),
                            _ => {}
                        }
                        return Ok(());
                    }
                    if now < spin_until {
                        std::hint::spin_loop();
                    } else {
                        // Give the core away: the provider's thread may be waiting for it.
                        std::thread::sleep(Duration::from_micros(20));
                    }
                }
                Err(_) => {
                    self.log.counters.call_failures += 1;
                    self.pending = Pending::None;
                    return Ok(());
                }
            }
        }
    }

    fn on_start(&mut self, _ctx: &mut Context) -> ComponentResult {
        self.saved = false;
        Ok(())
    }

    fn on_stop(&mut self, ctx: &mut Context) -> ComponentResult {
        let extra = format!(" fill={} index={}", self.fill.as_str(), self.index);
        save(&self.common, &self.log, ctx, "sender", &extra)?;
        self.saved = true;
        Ok(())
    }

    fn on_destroy(&mut self, ctx: &mut Context) -> ComponentResult {
        // Destroyed without a stop (after an error): the log is written all the same.
        if !self.saved {
            let extra = format!(" fill={} index={}", self.fill.as_str(), self.index);
            save(&self.common, &self.log, ctx, "sender", &extra)?;
            self.saved = true;
        }
        Ok(())
    }
}

/// Writes `log` to the file named by property `log`, if any.
fn save(
    common: &Option<Common>,
    log: &LatencyLog,
    ctx: &Context,
    role: &str,
    extra: &str,
) -> ComponentResult {
    let Some(common) = common else {
        return Ok(());
    };
    if let Some(path) = &common.log {
        let meta = common.meta(ctx, role, extra);
        log.write_to(path, &meta).map_err(|e| {
            ComponentError::from(format!(
                "cannot write the latency log {}: {e}",
                path.display()
            ))
        })?;
    }
    Ok(())
}

/// Logs a held million-int message from its first and last element and its length.
#[inline]
fn hold_big(log: &mut LatencyLog, first: Option<i32>, last: Option<i32>, len: usize, t: MonoTime) {
    match (first, last) {
        (Some(f), Some(l)) if len == MILLION => {
            if f != l {
                log.counters.mismatches += 1;
            }
            log.record(Tag::Receive, f, t);
        }
        _ => log.counters.receive_errors += 1,
    }
}

/// The native-endian `i32` at element `index` of `bytes`, if it is there.
#[inline]
fn int_at(bytes: &[u8], index: usize) -> Option<i32> {
    let start = index.checked_mul(4)?;
    let b = bytes.get(start..start.checked_add(4)?)?;
    Some(i32::from_ne_bytes([b[0], b[1], b[2], b[3]]))
}

enum RecvPort {
    Int(InputPort<i32>),
    Big(InputPort<[i32]>),
    Event(PortId),
    Service(PortId),
}

/// Receives messages and logs when it holds each (see the module docs).
#[derive(Default)]
pub struct LatencyReceiver {
    common: Option<Common>,
    spin_yield: bool,
    port: Option<RecvPort>,
    log: LatencyLog,
    saved: bool,
}

impl LatencyReceiver {
    /// The log so far.
    pub fn log(&self) -> &LatencyLog {
        &self.log
    }
}

impl rt_executor::Component for LatencyReceiver {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        let common = Common::read(ctx)?;
        self.spin_yield = ctx.properties().parse_or::<bool>("spin_yield", false)?;
        let (n, fifo) = (max_len(common.payload), InputPolicy::Fifo { size: 16 });
        self.port = Some(match (common.kind, common.payload) {
            (Kind::Data, Payload::Int) => {
                RecvPort::Int(ctx.data_input::<i32>("in").policy(fifo).max_len(n).open()?)
            }
            (Kind::Data, Payload::Million) => RecvPort::Big(
                ctx.data_input::<[i32]>("in")
                    .policy(fifo)
                    .max_len(n)
                    .open()?,
            ),
            (Kind::Event, Payload::Int) => RecvPort::Event(
                ctx.event_input::<i32>("in")
                    .policy(fifo)
                    .max_len(n)
                    .open()?,
            ),
            (Kind::Event, Payload::Million) => RecvPort::Event(
                ctx.event_input::<[i32]>("in")
                    .policy(fifo)
                    .max_len(n)
                    .open()?,
            ),
            (Kind::Service, Payload::Int) => {
                RecvPort::Service(ctx.service_provided(&probe_service("probe")).open()?)
            }
            (Kind::Service, Payload::Million) => {
                RecvPort::Service(ctx.service_provided(&probe_big_service("probe")).open()?)
            }
        });
        self.log = LatencyLog::with_capacity(common.capacity);
        self.common = Some(common);
        Ok(())
    }

    fn on_execute(&mut self, _ctx: &mut Context) -> ComponentResult {
        // Drains the data input: one pass of a spinning receiver (aperiodic: the executor calls
        // this again at once), or the whole of a woken one (passive: called on arrival).
        let mut got = false;
        loop {
            match self.port.as_mut() {
                Some(RecvPort::Int(input)) => match input.receive() {
                    Ok(Some(s)) => {
                        let t = MonoTime::now();
                        let k = *s;
                        drop(s);
                        self.log.record(Tag::Receive, k, t);
                        got = true;
                    }
                    Ok(None) => break,
                    Err(_) => {
                        self.log.counters.receive_errors += 1;
                        break;
                    }
                },
                Some(RecvPort::Big(input)) => match input.receive() {
                    Ok(Some(s)) => {
                        let t = MonoTime::now();
                        let (first, last, len) = (s.first().copied(), s.last().copied(), s.len());
                        drop(s);
                        hold_big(&mut self.log, first, last, len, t);
                        got = true;
                    }
                    Ok(None) => break,
                    Err(_) => {
                        self.log.counters.receive_errors += 1;
                        break;
                    }
                },
                _ => break,
            }
        }
        if self.spin_yield && !got {
            std::thread::yield_now();
        }
        Ok(())
    }

    fn on_event(&mut self, _ctx: &mut Context, event: &Event<'_>) -> ComponentResult {
        let t = MonoTime::now();
        if !matches!(self.port, Some(RecvPort::Event(id)) if id == event.port_id()) {
            self.log.counters.receive_errors += 1;
            return Ok(());
        }
        // The payload is read from its bytes: only the key, at both ends of a million ints.
        let b = event.bytes();
        match self.common.as_ref().map(|c| c.payload) {
            Some(Payload::Int) if event.payload_type().name == "i32" => match int_at(b, 0) {
                Some(k) => self.log.record(Tag::Receive, k, t),
                None => self.log.counters.receive_errors += 1,
            },
            Some(Payload::Million) if event.payload_type().name == "[i32]" => {
                let len = b.len() / 4;
                hold_big(
                    &mut self.log,
                    int_at(b, 0),
                    int_at(b, len.wrapping_sub(1)),
                    len,
                    t,
                );
            }
            _ => self.log.counters.receive_errors += 1,
        }
        Ok(())
    }

    fn on_request(
        &mut self,
        _ctx: &mut Context,
        request: &mut ServiceRequest<'_>,
    ) -> ComponentResult {
        let t = MonoTime::now();
        if !matches!(self.port, Some(RecvPort::Service(id)) if id == request.port_id()) {
            self.log.counters.receive_errors += 1;
            return Ok(());
        }
        match self.common.as_ref().map(|c| c.payload) {
            Some(Payload::Int) => match request.decode::<Probe>() {
                Ok(Some(&k)) => {
                    self.log.record(Tag::Receive, k, t);
                    request.respond::<Probe>(&())?;
                }
                _ => self.log.counters.receive_errors += 1,
            },
            Some(Payload::Million) => match request.decode::<ProbeBig>() {
                Ok(Some(s)) => {
                    hold_big(
                        &mut self.log,
                        s.first().copied(),
                        s.last().copied(),
                        s.len(),
                        t,
                    );
                    request.respond::<ProbeBig>(&())?;
                }
                _ => self.log.counters.receive_errors += 1,
            },
            None => {}
        }
        Ok(())
    }

    fn on_start(&mut self, _ctx: &mut Context) -> ComponentResult {
        self.saved = false;
        Ok(())
    }

    fn on_stop(&mut self, ctx: &mut Context) -> ComponentResult {
        let extra = format!(" spin_yield={}", self.spin_yield);
        save(&self.common, &self.log, ctx, "receiver", &extra)?;
        self.saved = true;
        Ok(())
    }

    fn on_destroy(&mut self, ctx: &mut Context) -> ComponentResult {
        // Destroyed without a stop (after an error): the log is written all the same.
        if !self.saved {
            let extra = format!(" spin_yield={}", self.spin_yield);
            save(&self.common, &self.log, ctx, "receiver", &extra)?;
            self.saved = true;
        }
        Ok(())
    }
}

/// Registers `LatencySender` and `LatencyReceiver`.
pub fn register(r: &mut Registry) {
    r.component(
        "LatencySender",
        "Latency test (Table 1): sends one timestamped int or million ints per cycle over a data, event or service port",
        |_| Ok(Box::new(LatencySender::default())),
    );
    r.component(
        "LatencyReceiver",
        "Latency test (Table 1): logs when it holds each message of a data, event or service port",
        |_| Ok(Box::new(LatencyReceiver::default())),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        for (i, r) in [
            (0u32, 0u64),
            (9, 12_345),
            (255, (1 << 23) - 1),
            (3, 1 << 23),
        ] {
            let k = key(i, r);
            assert!(k >= 0);
            assert_eq!(split_key(k), (i, (r & ROUND_MASK) as u32));
        }
        assert_ne!(key(1, 7), key(2, 7));
        assert_ne!(key(1, 7), key(1, 8));
    }

    #[test]
    fn a_full_log_counts_overflow_and_does_not_grow() {
        let mut log = LatencyLog::with_capacity(2);
        let cap = log.records.capacity();
        for i in 0..(cap as i32 + 3) {
            log.record(Tag::Send, i, MonoTime::from_nanos(i as u64));
        }
        assert_eq!(log.records().len(), cap);
        assert_eq!(log.records.capacity(), cap);
        assert_eq!(log.counters.overflow, 3);
    }

    #[test]
    fn logs_are_written_with_header_and_records() {
        let dir = std::env::temp_dir().join(format!("opros-latency-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("x.log");
        let mut log = LatencyLog::with_capacity(4);
        log.record(Tag::Send, 7, MonoTime::from_nanos(100));
        log.record(Tag::Done, 7, MonoTime::from_nanos(250));
        log.counters.timeouts = 1;
        log.write_to(&path, "component=s role=sender").unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "# opros-latency-log 1");
        assert_eq!(lines[1], "# component=s role=sender");
        assert!(lines[2].contains("records=2") && lines[2].contains("timeouts=1"));
        assert_eq!(&lines[3..], &["S 7 100", "D 7 250"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn ints_are_read_from_bytes() {
        let mut b = Vec::new();
        for v in [7i32, -3, 1 << 30] {
            b.extend_from_slice(&v.to_ne_bytes());
        }
        assert_eq!(int_at(&b, 0), Some(7));
        assert_eq!(int_at(&b, 1), Some(-3));
        assert_eq!(int_at(&b, 2), Some(1 << 30));
        assert_eq!(int_at(&b, 3), None);
        assert_eq!(int_at(&b[..3], 0), None);
        assert_eq!(int_at(&b, usize::MAX), None);
    }

    #[test]
    fn tags_have_letters() {
        for t in [Tag::Send, Tag::Receive, Tag::Done] {
            assert_eq!(Tag::from_letter(t.letter()), Some(t));
        }
        assert_eq!(Tag::from_letter('x'), None);
    }
}
