//! The commands of the peer (`--mode ports`), one answer line each.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use rt_executor::port::{CallId, PayloadType, RawClient, RawPublisher, RawSubscriber};
use test_kit::port_peer::WakeCounter;

use crate::Backend;
use crate::values::{read_value, write_value};

/// An output and the next value it sends.
pub struct Output {
    pub raw: Box<dyn RawPublisher>,
    pub ty: PayloadType,
    pub next: u64,
}

/// An input; a woken one has its wake-up counter and the wake-ups it consumed.
pub struct Input {
    pub raw: Box<dyn RawSubscriber>,
    pub ty: PayloadType,
    pub flag: Option<std::sync::Arc<WakeCounter>>,
    pub consumed: u64,
}

/// The ports of this process, by `component.port`.
pub struct Peer {
    pub backend: Backend,
    pub outputs: HashMap<String, Output>,
    pub inputs: HashMap<String, Input>,
    pub clients: HashMap<String, Box<dyn RawClient>>,
}

/// How a `recv`-like command reads.
struct Read {
    /// Stop after this many values.
    want: u64,
    /// Stop at the first value at least this (`until`).
    until_value: Option<u64>,
    until: Instant,
}

impl Read {
    fn done(&self, values: &[u64]) -> bool {
        values.len() as u64 >= self.want
            || self
                .until_value
                .is_some_and(|u| values.last().is_some_and(|&l| l >= u))
    }
}

impl Peer {
    /// Runs one command line; its answer.
    pub fn command(&mut self, line: &str) -> String {
        let w: Vec<&str> = line.split_whitespace().collect();
        let arg = |i: usize| -> u64 { w.get(i).and_then(|s| s.parse().ok()).unwrap_or(0) };
        let port = w.get(1).copied().unwrap_or("");
        match w.first().copied() {
            Some("send") => self.send(port, arg(2), arg(3).max(1) as usize, arg(4)),
            Some("recv") => self.read(port, arg(2), None, false, arg(3)),
            Some("drain") => self.read(port, u64::MAX, None, true, 0),
            // `until PORT VALUE TIMEOUT_MS`: receive until a sample >= VALUE arrived.
            Some("until") => self.read(port, u64::MAX, Some(arg(2)), false, arg(3)),
            Some("counters") => self.counters(port),
            Some("call") => {
                let Some(cl) = self.clients.get_mut(port) else {
                    return format!("error no required port {port}");
                };
                let method: u16 = match w.get(2).copied() {
                    Some("add") => 0,
                    Some("slow") => 1,
                    _ => 2,
                };
                call(
                    cl.as_mut(),
                    method,
                    &[arg(3), arg(4)],
                    Duration::from_millis(arg(5)),
                )
            }
            Some("peers") => self.backend.peers(port, arg(2) as usize, arg(3)),
            Some("stop-thread") => {
                self.backend.stop();
                "ok".into()
            }
            Some("quit") => "bye".into(),
            _ => format!("error unknown command '{line}'"),
        }
    }

    /// `send PORT N [LEN] [BASE]`: N samples of LEN elements, values BASE+0, BASE+1, ...
    fn send(&mut self, port: &str, n: u64, len: usize, base: u64) -> String {
        let Some(o) = self.outputs.get_mut(port) else {
            return format!("error no output {port}");
        };
        let mut failures = 0;
        for _ in 0..n {
            match o.raw.loan(len) {
                Ok(loan) => {
                    let bytes = o.ty.bytes_for(len);
                    // SAFETY: the loan has at least `bytes` writable bytes, ours alone.
                    let dst = unsafe { std::slice::from_raw_parts_mut(loan.ptr.as_ptr(), bytes) };
                    write_value(&o.ty, dst, base + o.next);
                    match o.raw.send(loan, len) {
                        Ok(()) => o.next += 1,
                        Err(_) => failures += 1,
                    }
                }
                Err(_) => failures += 1,
            }
        }
        format!("ok sent={} failures={failures}", o.next)
    }

    /// `recv PORT N TIMEOUT_MS`, `drain PORT` (what is there now, without waiting), `until PORT
    /// VALUE TIMEOUT_MS`.
    fn read(
        &mut self,
        port: &str,
        want: u64,
        until_value: Option<u64>,
        drain: bool,
        timeout_ms: u64,
    ) -> String {
        let Some(i) = self.inputs.get_mut(port) else {
            return format!("error no input {port}");
        };
        let r = Read {
            want,
            until_value,
            until: Instant::now() + Duration::from_millis(timeout_ms),
        };
        let mut values = Vec::new();
        let mut bad = 0;
        loop {
            // A woken input reads only after a wake it has not consumed yet: what it receives
            // was announced by the port service thread.
            if let Some(f) = &i.flag {
                let now = f.wait_past(i.consumed, if drain { Instant::now() } else { r.until });
                if now <= i.consumed {
                    break;
                }
                i.consumed = now;
            }
            let failed = receive_all(i, &r, &mut values, &mut bad);
            if r.done(&values) || failed || drain || Instant::now() >= r.until {
                break;
            }
            if i.flag.is_none() {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        let c = i.raw.counters().snapshot();
        let wakes = i.flag.as_ref().map_or(0, |f| f.wakes());
        let list: Vec<String> = values.iter().map(u64::to_string).collect();
        format!(
            "ok n={} bad={bad} dropped={} overwritten={} wakes={wakes} values={}",
            values.len(),
            c.dropped,
            c.overwritten,
            list.join(",")
        )
    }

    /// `counters PORT`.
    fn counters(&self, port: &str) -> String {
        let c = if let Some(o) = self.outputs.get(port) {
            o.raw.counters().snapshot()
        } else if let Some(i) = self.inputs.get(port) {
            i.raw.counters().snapshot()
        } else {
            return format!("error no port {port}");
        };
        format!(
            "ok sent={} received={} dropped={} overwritten={} send_failures={} malformed={}",
            c.sent, c.received, c.dropped, c.overwritten, c.send_failures, c.malformed
        )
    }
}

/// Receives what is queued at `i` into `values` (until `r` is done); whether a receive failed.
fn receive_all(i: &mut Input, r: &Read, values: &mut Vec<u64>, bad: &mut u64) -> bool {
    loop {
        match i.raw.receive() {
            Ok(Some(s)) => {
                // SAFETY: `bytes` readable bytes at `ptr` until release.
                let b = unsafe { std::slice::from_raw_parts(s.ptr.as_ptr(), s.bytes) };
                match read_value(&i.ty, b) {
                    Some(v) => values.push(v),
                    None => *bad += 1,
                }
                i.raw.release(s);
            }
            Ok(None) => return false,
            Err(_) => {
                *bad += 1;
                return true;
            }
        }
        if r.done(values) {
            return false;
        }
    }
}

/// `call PORT METHOD A B TIMEOUT_MS`: `add` takes both operands, the others the first.
fn call(cl: &mut dyn RawClient, method: u16, req: &[u64; 2], timeout: Duration) -> String {
    let bytes: usize = if method == 0 { 16 } else { 8 };
    let loan = match cl.loan_request(method, 1) {
        Ok(l) => l,
        Err(e) => return format!("err send {e:?}"),
    };
    // SAFETY: the loan has at least 16 writable bytes (one 64-byte line), ours alone.
    let dst = unsafe { std::slice::from_raw_parts_mut(loan.ptr.as_ptr(), bytes) };
    dst[..8].copy_from_slice(&req[0].to_ne_bytes());
    if bytes == 16 {
        dst[8..].copy_from_slice(&req[1].to_ne_bytes());
    }
    let id: CallId = match cl.send_request(loan, 1) {
        Ok(id) => id,
        Err(e) => return format!("err send {e:?}"),
    };
    let mut out = [0u8; 8];
    match cl.wait_response(id, &mut out, timeout) {
        Ok(_) => format!("ok value={}", u64::from_ne_bytes(out)),
        Err(e) => format!("err {e:?}"),
    }
}

/// Serves `Calc` on a provided port: `add` answers the sum, `slow` sleeps its argument in ms
/// then answers it, the rest is rejected. Runs on its own thread, woken by the port's `Wake`.
pub fn serve(mut raw: Box<dyn rt_executor::port::RawServer>, flag: std::sync::Arc<WakeCounter>) {
    let mut seen = 0;
    loop {
        while let Ok(Some(req)) = raw.receive() {
            // SAFETY: the port guarantees `bytes` readable bytes at `ptr` until answered.
            let bytes = unsafe { std::slice::from_raw_parts(req.ptr.as_ptr(), req.bytes) };
            let word = |i: usize| {
                bytes
                    .get(i * 8..i * 8 + 8)
                    .map_or(0, |b| u64::from_ne_bytes(b.try_into().unwrap_or([0; 8])))
            };
            match req.method {
                0 => {
                    let r = word(0).wrapping_add(word(1));
                    let _ = raw.respond(req, &r.to_ne_bytes());
                }
                1 => {
                    let ms = word(0);
                    std::thread::sleep(Duration::from_millis(ms));
                    let _ = raw.respond(req, &ms.to_ne_bytes());
                }
                _ => raw.reject(req),
            }
        }
        seen = flag.wait_past(seen, Instant::now() + Duration::from_secs(3600));
    }
}
