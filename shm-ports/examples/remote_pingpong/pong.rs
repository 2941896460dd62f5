//! The echoing side: echoes what ping sends, raw and through the ports, case by case as ping
//! asks on the control key.

use std::io::Write;
use std::sync::{Arc, Condvar, Mutex};

use rt_executor::port::{
    PortDirection, PortProvider, RawPublisher, RawServer, RawSubscriber, Wake, WakeTarget,
};
use zenoh::Wait;
use zenoh::bytes::ZBytes;

use crate::setup::{
    Ctx, DataPorts, MILLION, R, RawLinks, copy_out, data_ports, echo_decl, event_ports, lock,
    poll_raw, poll_u64, put_u64, raw_links, side,
};

type EventPorts = (Box<dyn RawSubscriber>, Box<dyn RawPublisher>);

/// Echoes events and answers calls inside its `Wake`; counts what it served.
#[derive(Default)]
struct Served {
    events: Mutex<Option<EventPorts>>,
    calls: Mutex<Option<Box<dyn RawServer>>>,
    done: Mutex<u64>,
    cv: Condvar,
}

impl WakeTarget for Served {
    fn wake(&self) {
        let mut n = 0;
        // A failure here is printed and the echo not counted: ping then times out and says so.
        if let Some((i, o)) = lock(&self.events).as_mut() {
            loop {
                match i.receive() {
                    Ok(Some(x)) => {
                        // SAFETY: 8 readable bytes, aligned.
                        let v = unsafe { x.ptr.cast::<u64>().as_ptr().read() };
                        i.release(x);
                        match put_u64(o.as_mut(), v) {
                            Ok(()) => n += 1,
                            Err(e) => eprintln!("pong: event echo: {e:#}"),
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        eprintln!("pong: event input: {e}");
                        break;
                    }
                }
            }
        }
        if let Some(server) = lock(&self.calls).as_mut() {
            loop {
                match server.receive() {
                    Ok(Some(r)) => {
                        // SAFETY: an 8-byte aligned u64 request.
                        let v = unsafe { r.ptr.cast::<u64>().as_ptr().read() };
                        match server.respond(r, &v.to_ne_bytes()) {
                            Ok(()) => n += 1,
                            Err(e) => eprintln!("pong: answer: {e}"),
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        eprintln!("pong: provided port: {e}");
                        break;
                    }
                }
            }
        }
        if n > 0 {
            *lock(&self.done) += n;
            self.cv.notify_all();
        }
    }
}

impl Served {
    /// Waits until `n` more were served than when the last wait ended.
    fn wait_for(&self, n: u64) {
        let mut g = lock(&self.done);
        while *g < n {
            g = self
                .cv
                .wait(g)
                .unwrap_or_else(std::sync::PoisonError::into_inner);
        }
        *g -= n;
    }
}

/// Runs pong: opens its ports and raw links, prints `ready`, then serves each case ping asks
/// for on `raw/ctl` (acknowledged on `raw/ack`) until `quit`.
pub fn pong(addr: &str) -> R {
    let side = side("pong", addr)?;
    let raw = &side.raw;
    let p = side.ports.as_ref();
    let mut d = data_ports(p, "pong")?;
    // Events and calls are served where their `Wake` is called (the port service thread), as
    // the engine runs `on_event` and `on_request`.
    let events = Arc::new(Served::default());
    let (oev, iev) = event_ports(p, "pong", Wake(events.clone()))?;
    *lock(&events.events) = Some((iev, oev));
    let calls = Arc::new(Served::default());
    let server = p
        .open_server(
            "pong",
            &echo_decl("echo", PortDirection::Provided),
            Wake(calls.clone()),
        )
        .ctx("opening a port")?;
    *lock(&calls.calls) = Some(server);
    let links = raw_links(raw, "pong", "ping")?;
    let raw_q = raw.declare_queryable("raw/echo").wait().ctx("Zenoh")?;
    let ctl = raw.declare_subscriber("raw/ctl").wait().ctx("Zenoh")?;
    let ack = raw.declare_publisher("raw/ack").wait().ctx("Zenoh")?;
    println!("ready");
    let _ = std::io::stdout().flush();
    while let Ok(cmd) = ctl.recv() {
        let text = cmd
            .payload()
            .try_to_string()
            .unwrap_or_default()
            .to_string();
        let mut w = text.split_whitespace();
        let (case, n) = (
            w.next().unwrap_or("").to_string(),
            w.next().and_then(|x| x.parse::<u64>().ok()).unwrap_or(0),
        );
        ack.put(text.as_str()).wait().ctx("Zenoh")?;
        match case.as_str() {
            "quit" => break,
            "raw-u64" => echo_raw(&links, n, false)?,
            "ports-u64" => {
                for _ in 0..n {
                    let v = poll_u64(d.i64.as_mut())?;
                    put_u64(d.o64.as_mut(), v)?;
                }
            }
            "raw-woken" => echo_raw(&links, n, true)?,
            "ports-woken" => events.wait_for(n),
            "raw-call" => {
                for _ in 0..n {
                    let q = raw_q.recv().ctx("raw query")?;
                    let v = q
                        .payload()
                        .map(|p| p.to_bytes().to_vec())
                        .unwrap_or_default();
                    q.reply(q.key_expr().clone(), v).wait().ctx("Zenoh")?;
                }
            }
            "ports-call" => calls.wait_for(n),
            "raw-1m" => echo_raw_million(&links, n)?,
            "ports-1m" => echo_ports_million(&mut d, n)?,
            other => eprintln!("pong: unknown case {other}"),
        }
    }
    Ok(())
}

/// Echoes `n` raw `u64`: polling (`raw/ping64`), or blocked in the channel (`raw/pingev`).
fn echo_raw(links: &RawLinks, n: u64, woken: bool) -> R {
    for _ in 0..n {
        let (s, out) = if woken {
            (links.subev.recv().ctx("raw event")?, &links.pubev)
        } else {
            (poll_raw(&links.sub64), &links.pub64)
        };
        out.put(s.payload().to_bytes().as_ref())
            .wait()
            .ctx("raw echo")?;
    }
    Ok(())
}

/// Echoes `n` raw million-`i32` messages, copied out of their fragments as the ports do.
fn echo_raw_million(links: &RawLinks, n: u64) -> R {
    let mut buf = vec![0u8; MILLION * 4];
    for _ in 0..n {
        let s = poll_raw(&links.sub1m);
        let len = copy_out(s.payload(), &mut buf);
        links
            .pub1m
            .put(ZBytes::from(&buf[..len]))
            .wait()
            .ctx("Zenoh")?;
    }
    Ok(())
}

/// Echoes `n` million-`i32` samples through the ports (received, copied into a loan, sent).
fn echo_ports_million(d: &mut DataPorts, n: u64) -> R {
    for _ in 0..n {
        let x = loop {
            if let Some(x) = d.i1m.receive().ctx("receive")? {
                break x;
            }
            std::thread::yield_now();
        };
        let loan = d.o1m.loan(MILLION).ctx("loan")?;
        // SAFETY: both buffers hold MILLION i32 (4 MB), distinct.
        unsafe { std::ptr::copy_nonoverlapping(x.ptr.as_ptr(), loan.ptr.as_ptr(), x.bytes) };
        d.i1m.release(x);
        d.o1m.send(loan, MILLION).ctx("send")?;
    }
    Ok(())
}
