//! [`ProbeReceiver`]: logs when it holds each message (see the [module docs](super)).

use rt_executor::port::{Event, InputPolicy, InputPort, PortId};
use rt_executor::{ComponentResult, Context, MonoTime, ServiceRequest};

use super::common::{Common, save};
use super::log::{ProbeLog, Tag};
use super::message::{
    Kind, MILLION, Payload, Probe, ProbeBig, checksum, checksum_bytes, expected_checksum, max_len,
    probe_big_service, probe_service,
};

/// Logs a held million-int message: its key (element 0), its length, and whether the sum of all
/// its elements (`sum`, read by the caller) is the one the key implies. The time is taken after
/// the whole message was read.
#[inline]
fn hold_big(log: &mut ProbeLog, first: Option<i32>, sum: i32, len: usize) {
    let t = MonoTime::now();
    match first {
        Some(f) if len == MILLION => {
            if sum != expected_checksum(f, len) {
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
pub struct ProbeReceiver {
    common: Option<Common>,
    spin_yield: bool,
    port: Option<RecvPort>,
    log: ProbeLog,
    saved: bool,
}

impl ProbeReceiver {
    /// The log so far.
    pub fn log(&self) -> &ProbeLog {
        &self.log
    }
}

impl rt_executor::Component for ProbeReceiver {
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
        self.log = ProbeLog::with_capacity(common.capacity);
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
                        let (first, sum, len) = (s.first().copied(), checksum(&s), s.len());
                        hold_big(&mut self.log, first, sum, len);
                        drop(s);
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
        // The payload is read from its bytes: the key, and every element of a million ints.
        let b = event.bytes();
        match self.common.as_ref().map(|c| c.payload) {
            Some(Payload::Int) if event.payload_type().name == "i32" => match int_at(b, 0) {
                Some(k) => self.log.record(Tag::Receive, k, t),
                None => self.log.counters.receive_errors += 1,
            },
            Some(Payload::Million) if event.payload_type().name == "[i32]" => {
                hold_big(&mut self.log, int_at(b, 0), checksum_bytes(b), b.len() / 4);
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
                    hold_big(&mut self.log, s.first().copied(), checksum(s), s.len());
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
