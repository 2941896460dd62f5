//! The measuring side: round trips raw and through the ports, alternating blocks, and the
//! table of figures.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use rt_executor::port::{
    PortDirection, PortProvider, RawClient, RawPublisher, RawSubscriber, Wake,
};
use test_kit::port_peer::WakeCounter;
use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::pubsub::Publisher;
use zenoh::query::Querier;

use crate::setup::{
    ALLOCS, Ctx, DataPorts, MILLION, R, RawLinks, RawSub, copy_out, data_ports, echo_decl,
    event_ports, poll_raw, poll_u64, put_million, put_u64, raw_links, side,
};

pub struct Figures {
    hist: Histogram<u64>,
    allocs: f64,
}

impl Figures {
    fn new() -> R<Figures> {
        Ok(Figures {
            hist: Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).ctx("histogram")?,
            allocs: 0.0,
        })
    }

    /// `warm` rounds, then `n` measured ones, numbered from `base`.
    fn measure(&mut self, base: u64, warm: u64, n: u64, round: &mut dyn FnMut(u64) -> R) -> R {
        for i in base..base + warm {
            round(i)?;
        }
        let a0 = ALLOCS.load(Ordering::Relaxed);
        for i in base + warm..base + warm + n {
            let t = Instant::now();
            round(i)?;
            self.hist.saturating_record(t.elapsed().as_nanos() as u64);
        }
        let total = self.allocs * (self.hist.len() - n) as f64;
        let added = (ALLOCS.load(Ordering::Relaxed) - a0) as f64;
        self.allocs = (total + added) / self.hist.len() as f64;
        Ok(())
    }
}

/// The `u64` an echo carried, checked against the one sent.
fn echoed(bytes: &[u8], sent: u64) -> R {
    let got = u64::from_ne_bytes(
        bytes
            .try_into()
            .map_err(|_| anyhow::anyhow!("an echo of {} bytes, not 8", bytes.len()))?,
    );
    anyhow::ensure!(got == sent, "sent {sent}, the echo carried {got}");
    Ok(())
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

/// Raw and port blocks alternate (`BLOCKS` of each), so that a drift of the machine's load falls
/// on both alike; each block starts with its share of the warm-up.
const BLOCKS: u64 = 10;

/// The control link to pong: a case and its round count, acknowledged.
struct Control {
    ctl: Publisher<'static>,
    ack: RawSub,
}

impl Control {
    /// Asks pong to serve `k` rounds of `case` and waits for its acknowledgement.
    fn start(&self, case: &str, k: u64) -> R {
        let msg = format!("{case} {k}");
        self.ctl.put(msg.as_str()).wait().ctx("Zenoh")?;
        let a = self
            .ack
            .recv_timeout(Duration::from_secs(60))
            .ctx("pong's acknowledgement")?
            .ok_or_else(|| anyhow::anyhow!("pong did not acknowledge '{msg}' within 60 s"))?;
        let got = a.payload().try_to_string().ctx("pong's acknowledgement")?;
        anyhow::ensure!(got == msg, "pong acknowledged '{got}', not '{msg}'");
        Ok(())
    }

    /// `warm` + `n` rounds of `case`, raw and through the ports in alternating blocks.
    fn pair(
        &self,
        case: &str,
        (warm, n): (u64, u64),
        raw: &mut dyn FnMut(u64) -> R,
        port: &mut dyn FnMut(u64) -> R,
    ) -> R<(Figures, Figures)> {
        let mut r = Figures::new()?;
        let mut q = Figures::new()?;
        let (w, k) = (warm.div_ceil(BLOCKS), n.div_ceil(BLOCKS));
        for b in 0..BLOCKS {
            let base = b * (w + k);
            self.start(&format!("raw-{case}"), w + k)?;
            r.measure(base, w, k, raw)?;
            self.start(&format!("ports-{case}"), w + k)?;
            q.measure(base, w, k, port)?;
        }
        Ok((r, q))
    }
}

/// The ports of ping.
struct Ports {
    d: DataPorts,
    oev: Box<dyn RawPublisher>,
    iev: Box<dyn RawSubscriber>,
    flag: Arc<WakeCounter>,
    client: Box<dyn RawClient>,
}

/// One row of the table: the case, raw, through the ports.
type Row = (&'static str, Figures, Figures);

/// Runs ping: the four cases against pong at `addr`, then the table.
pub fn ping(addr: &str, quick: bool, samples: Option<u64>) -> R {
    let side = side("ping", addr)?;
    let p = side.ports.clone();
    anyhow::ensure!(
        p.wait_for_peers(1, Duration::from_secs(60)),
        "the port layer did not reach pong within 60 s"
    );
    let d = data_ports(&p, "ping")?;
    let flag = WakeCounter::new();
    let (oev, iev) = event_ports(&p, "ping", Wake(flag.clone()))?;
    let client = p
        .open_client("ping", &echo_decl("echo", PortDirection::Required))
        .ctx("opening a port")?;
    for port in ["o64", "oev", "o1m", "i64", "iev", "i1m"] {
        anyhow::ensure!(
            p.wait_for_ports("ping", port, 1, Duration::from_secs(60)),
            "ping.{port} does not see pong within 60 s"
        );
    }
    let mut ports = Ports {
        d,
        oev,
        iev,
        flag,
        client,
    };
    let raw = &side.raw;
    let links = raw_links(raw, "ping", "pong")?;
    let querier = raw.declare_querier("raw/echo").wait().ctx("Zenoh")?;
    let control = Control {
        ctl: raw.declare_publisher("raw/ctl").wait().ctx("Zenoh")?,
        ack: raw.declare_subscriber("raw/ack").wait().ctx("Zenoh")?,
    };
    // The raw routes: wait until every raw publisher matches pong's subscriber.
    let until = Instant::now() + Duration::from_secs(60);
    for pb in [&links.pub64, &links.pubev, &links.pub1m, &control.ctl] {
        while !pb.matching_status().wait().ctx("Zenoh")?.matching() {
            anyhow::ensure!(
                Instant::now() < until,
                "raw Zenoh does not reach pong within 60 s"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    let (warm, n, warm_big, n_big) = match (quick, samples) {
        (_, Some(s)) => (s / 10 + 1, s, s / 50 + 2, (s / 50).max(10)),
        (true, None) => (200, 2_000, 5, 30),
        (false, None) => (2_000, 20_000, 20, 300),
    };
    let rows = vec![
        u64_polled(&control, &links, &mut ports, (warm, n))?,
        u64_woken(&control, &links, &mut ports, (warm, n))?,
        call(&control, &querier, &mut ports, (warm, n))?,
        million(&control, &links, &mut ports, (warm_big, n_big))?,
    ];
    control.start("quit", 0)?;
    report(&ports, &rows, (warm, n, warm_big, n_big));
    Ok(())
}

/// One `u64` each way, both sides polling.
fn u64_polled(c: &Control, links: &RawLinks, p: &mut Ports, rounds: (u64, u64)) -> R<Row> {
    let (r, q) = c.pair(
        "u64",
        rounds,
        &mut |i| {
            links.pub64.put(i.to_ne_bytes()).wait().ctx("Zenoh")?;
            let s = poll_raw(&links.sub64);
            echoed(s.payload().to_bytes().as_ref(), i)
        },
        &mut |i| {
            put_u64(p.d.o64.as_mut(), i)?;
            echoed(&poll_u64(p.d.i64.as_mut())?.to_ne_bytes(), i)
        },
    )?;
    Ok(("u64, both poll", r, q))
}

/// One `u64` each way, both sides woken.
fn u64_woken(c: &Control, links: &RawLinks, p: &mut Ports, rounds: (u64, u64)) -> R<Row> {
    let mut seen = p.flag.wakes();
    let (r, q) = c.pair(
        "woken",
        rounds,
        &mut |i| {
            links.pubev.put(i.to_ne_bytes()).wait().ctx("Zenoh")?;
            let s = links.subev.recv().ctx("raw event")?;
            echoed(s.payload().to_bytes().as_ref(), i)
        },
        &mut |i| {
            put_u64(p.oev.as_mut(), i)?;
            let v = loop {
                if let Some(x) = p.iev.receive().ctx("receive")? {
                    // SAFETY: 8 readable bytes, aligned.
                    let v = unsafe { x.ptr.cast::<u64>().as_ptr().read() };
                    p.iev.release(x);
                    break v;
                }
                seen = p
                    .flag
                    .wait_past(seen, Instant::now() + Duration::from_secs(3600));
            };
            echoed(&v.to_ne_bytes(), i)
        },
    )?;
    Ok(("u64, both woken", r, q))
}

/// A call of one `u64`, the caller blocked in the wait.
fn call(c: &Control, querier: &Querier<'static>, p: &mut Ports, rounds: (u64, u64)) -> R<Row> {
    let (r, q) = c.pair(
        "call",
        rounds,
        &mut |i| {
            let r = querier.get().payload(i.to_ne_bytes()).wait().ctx("Zenoh")?;
            let reply = r.recv().ctx("raw reply")?;
            let sample = reply
                .result()
                .map_err(|e| anyhow::anyhow!("raw reply: an error reply {e:?}"))?;
            echoed(sample.payload().to_bytes().as_ref(), i)
        },
        &mut |i| {
            let loan = p.client.loan_request(0, 1).ctx("loan")?;
            // SAFETY: at least 8 writable, aligned bytes.
            unsafe { loan.ptr.cast::<u64>().as_ptr().write(i) };
            let id = p.client.send_request(loan, 1).ctx("call")?;
            let mut out = [0u8; 8];
            p.client
                .wait_response(id, &mut out, Duration::from_secs(30))
                .ctx("answer")?;
            echoed(&out, i)
        },
    )?;
    Ok(("call of one u64", r, q))
}

/// A million `i32` each way, both sides polling; the first and last element checked.
fn million(c: &Control, links: &RawLinks, p: &mut Ports, rounds: (u64, u64)) -> R<Row> {
    let mut v = vec![0i32; MILLION];
    let mut rx = vec![0u8; MILLION * 4];
    let (r, q) = c.pair(
        "1m",
        rounds,
        &mut |i| {
            v.fill(i as i32);
            // SAFETY: a Vec<i32> is MILLION × 4 initialised bytes.
            let bytes = unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<u8>(), MILLION * 4) };
            links.pub1m.put(ZBytes::from(bytes)).wait().ctx("Zenoh")?;
            let s = poll_raw(&links.sub1m);
            let len = copy_out(s.payload(), &mut rx);
            let b = &rx[..len];
            anyhow::ensure!(
                b.len() == MILLION * 4,
                "a raw echo of {} bytes, not {}",
                b.len(),
                MILLION * 4
            );
            let (first, last) = (&b[..4], &b[b.len() - 4..]);
            anyhow::ensure!(
                first == last && first == (i as i32).to_ne_bytes(),
                "the raw echo of round {i} carried {first:?} … {last:?}"
            );
            Ok(())
        },
        &mut |i| {
            put_million(p.d.o1m.as_mut(), i as i32)?;
            let x = loop {
                if let Some(x) = p.d.i1m.receive().ctx("receive")? {
                    break x;
                }
                std::thread::yield_now();
            };
            let bytes = x.bytes;
            let ends = (bytes == MILLION * 4).then(|| {
                // SAFETY: MILLION aligned i32 until release.
                let s =
                    unsafe { std::slice::from_raw_parts(x.ptr.cast::<i32>().as_ptr(), MILLION) };
                (s[0], s[MILLION - 1])
            });
            p.d.i1m.release(x);
            match ends {
                None => anyhow::bail!("an echo of {bytes} bytes, not {}", MILLION * 4),
                Some(e) if e != (i as i32, i as i32) => {
                    anyhow::bail!("the echo of round {i} carried {e:?}")
                }
                Some(_) => Ok(()),
            }
        },
    )?;
    Ok(("1M i32, both poll", r, q))
}

/// Prints the table.
fn report(p: &Ports, rows: &[Row], (warm, n, warm_big, n_big): (u64, u64, u64, u64)) {
    let dropped = [p.d.i64.counters(), p.iev.counters(), p.d.i1m.counters()]
        .iter()
        .map(|c| c.snapshot().dropped)
        .sum::<u64>();
    println!(
        "remote round trip between network namespaces over a veth pair (Zenoh 1.x over TCP, features {}); \
         {n} round trips ({n_big} for 1M i32) after {warm} ({warm_big}) of warm-up; \
         samples lost on the port layer: {dropped}",
        zenoh::FEATURES.trim()
    );
    println!(
        "{:<20} {:>10} {:>10} {:>10}   {:>10} {:>10} {:>10}   {:>7} {:>7}   {:>8} {:>8}",
        "case",
        "raw p50",
        "raw p99",
        "raw max",
        "port p50",
        "port p99",
        "port max",
        "p50 ×",
        "p99 ×",
        "raw a/rt",
        "port a/rt"
    );
    for (name, r, q) in rows {
        let (r50, r99, rmax) = (
            r.hist.value_at_quantile(0.5),
            r.hist.value_at_quantile(0.99),
            r.hist.max(),
        );
        let (p50, p99, pmax) = (
            q.hist.value_at_quantile(0.5),
            q.hist.value_at_quantile(0.99),
            q.hist.max(),
        );
        println!(
            "{:<20} {:>8.1}µs {:>8.1}µs {:>8.1}µs   {:>8.1}µs {:>8.1}µs {:>8.1}µs   {:>7.2} {:>7.2}   {:>8.1} {:>8.1}",
            name,
            us(r50),
            us(r99),
            us(rmax),
            us(p50),
            us(p99),
            us(pmax),
            p50 as f64 / r50 as f64,
            p99 as f64 / r99 as f64,
            r.allocs,
            q.allocs
        );
    }
    println!(
        "(× = port layer ÷ raw Zenoh; a/rt = allocations per round trip in the ping process, \
         every thread)"
    );
}
