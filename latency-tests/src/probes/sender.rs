//! [`ProbeSender`]: one timestamped message per cycle (see the [module docs](super)).

use std::time::Duration;

use rt_executor::port::{MethodId, OutputPort, PendingCall, PortCallError, RequiredPort};
use rt_executor::{ComponentError, ComponentResult, Context, MonoTime};

use super::common::{Common, bad, save};
use super::log::{ProbeLog, Tag};
use super::message::{
    Fill, Kind, MAX_SENDER_INDEX, MILLION, Payload, Probe, ProbeBig, fill_million,
    fill_million_init, key, max_len, probe_big_service, probe_service,
};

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
pub struct ProbeSender {
    common: Option<Common>,
    fill: Fill,
    index: u32,
    call_timeout: Duration,
    port: Option<SendPort>,
    /// The sender's own million ints (copy-in and service requests).
    data: Vec<i32>,
    pending: Pending,
    pending_key: i32,
    log: ProbeLog,
    own_round: u64,
    saved: bool,
}

impl Default for ProbeSender {
    fn default() -> Self {
        ProbeSender {
            common: None,
            fill: Fill::ZeroCopy,
            index: 0,
            call_timeout: Duration::from_millis(100),
            port: None,
            data: Vec::new(),
            pending: Pending::None,
            pending_key: 0,
            log: ProbeLog::with_capacity(0),
            own_round: 0,
            saved: false,
        }
    }
}

impl ProbeSender {
    /// The log so far.
    pub fn log(&self) -> &ProbeLog {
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

impl rt_executor::Component for ProbeSender {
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
            self.data = vec![0; MILLION];
            fill_million_init(&mut self.data, 0);
        }
        let records = if common.kind == Kind::Service {
            common.capacity.saturating_mul(2)
        } else {
            common.capacity
        };
        self.log = ProbeLog::with_capacity(records);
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
                            // The producer writes the whole message in the loan.
                            fill_million(loan.as_uninit_mut(), key);
                            loan.send()
                        }
                        Err(e) => Err(e),
                    },
                    Fill::CopyIn => {
                        // The user's vector holds the message; only its key changes.
                        self.data[0] = key;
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
        // release, so that callers sharing an executor share one deadline. The port's own wait
        // spins briefly, then sleeps until the provider's answer wakes it: the round trip is
        // not quantised by polling steps, and a realtime caller does not starve a provider
        // woken on its core.
        let c = ctx.cycle();
        let from = if c.period.is_zero() {
            MonoTime::now()
        } else {
            c.release
        };
        let deadline = from + self.call_timeout;
        let key = self.pending_key;
        let Some(port) = self.port.as_mut() else {
            return Ok(());
        };
        let left = deadline.saturating_since(MonoTime::now());
        let outcome = match (
            &mut *port,
            std::mem::replace(&mut self.pending, Pending::None),
        ) {
            (SendPort::Call(port, _), Pending::Int(p)) => port.wait(p, left),
            (SendPort::CallBig(port, _), Pending::Big(p)) => port.wait(p, left),
            _ => return Ok(()),
        };
        match outcome {
            Ok(()) => {
                let t = MonoTime::now();
                self.log.record(Tag::Done, key, t);
            }
            Err(PortCallError::Timeout) => self.log.counters.timeouts += 1,
            Err(_) => self.log.counters.call_failures += 1,
        }
        Ok(())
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
