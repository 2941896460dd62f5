//! `opros echo APP COMPONENT.PORT` and `opros hz APP COMPONENT.PORT`: samples of a running
//! output, read through a tap ([`shm_ports::tap`]: a lossy extra reader that never slows the
//! sender; samples it misses are counted and reported).
//!
//! `echo` decodes each sample with the payload type the output was created with, looked up in
//! the registry: `str` as text, primitives and slices of them as numbers, `void` as nothing, a
//! registered struct (whose fields the registry does not describe) as its bytes in hex.
//! `hz` measures the period from the send times carried in the samples (the sender's
//! `CLOCK_MONOTONIC` at each send), not from when the tap read them, so the tap's polling does
//! not show in the figures; only consecutive samples (no sequence gap) make an interval.

use std::time::{Duration, Instant};

use rt_executor::port::{PortDirection, PortKind};
use rt_executor::registry::Registry;
use serde::Serialize;
use shm_ports::{Tap, TapSample};

use super::WatchError;

/// Options of `opros echo`.
#[derive(Debug, clap::Args)]
pub struct EchoArgs {
    /// The running application (its name or namespace).
    pub app: String,
    /// The output port, `COMPONENT.PORT`.
    pub port: String,
    /// Stop after N samples.
    #[arg(long, value_name = "N")]
    pub count: Option<u64>,
    /// One JSON object a line.
    #[arg(long)]
    pub json: bool,
}

/// Options of `opros hz`.
#[derive(Debug, clap::Args)]
pub struct HzArgs {
    /// The running application (its name or namespace).
    pub app: String,
    /// The output port, `COMPONENT.PORT`.
    pub port: String,
    /// How long to measure (wall clock).
    #[arg(long, value_name = "DURATION", default_value = "5s", value_parser = humantime::parse_duration)]
    pub window: Duration,
    /// Stop after N samples instead (the window still bounds the wait).
    #[arg(long, value_name = "N")]
    pub count: Option<u64>,
    /// Print the figures as JSON.
    #[arg(long)]
    pub json: bool,
}

/// The output port a command taps, checked against the run's plan.
#[derive(Debug, Clone)]
pub struct TapTarget {
    /// The run's namespace.
    pub namespace: String,
    /// Component instance.
    pub component: String,
    /// Port name.
    pub port: String,
    /// Data or event.
    pub kind: PortKind,
}

/// Splits `COMPONENT.PORT` (the component may itself hold dots: the port is after the last).
pub fn split_port(spec: &str) -> Result<(&str, &str), WatchError> {
    match spec.rsplit_once('.') {
        Some((c, p)) if !c.is_empty() && !p.is_empty() => Ok((c, p)),
        _ => Err(WatchError::BadPort(spec.to_string())),
    }
}

/// Resolves `spec` in `plan`: an output data or event port.
pub fn target(
    namespace: &str,
    plan: &profiles::plan::Plan,
    spec: &str,
) -> Result<TapTarget, WatchError> {
    let (component, port) = split_port(spec)?;
    let Some(c) = plan.components.iter().find(|c| c.name == component) else {
        return Err(WatchError::NoComponent {
            app: plan.name.clone(),
            component: component.to_string(),
            known: plan
                .components
                .iter()
                .map(|c| c.name.clone())
                .collect::<Vec<_>>()
                .join(", "),
        });
    };
    let Some(p) = c.ports.iter().find(|p| p.name == port) else {
        return Err(WatchError::NoPort {
            component: component.to_string(),
            port: port.to_string(),
            known: c
                .ports
                .iter()
                .map(|p| p.name.clone())
                .collect::<Vec<_>>()
                .join(", "),
        });
    };
    match (p.kind, p.direction) {
        (PortKind::Service, _) => Err(WatchError::NotTappable {
            port: spec.to_string(),
            why: "it is a service port; service ports carry calls, not samples, and are not \
                  tappable (tap a data or event output)"
                .into(),
        }),
        (_, PortDirection::Input) => {
            let sources: Vec<String> = plan
                .connections
                .iter()
                .filter(|k| k.target.component == component && k.target.port == port)
                .map(|k| k.source.to_string())
                .collect();
            Err(WatchError::NotTappable {
                port: spec.to_string(),
                why: if sources.is_empty() {
                    "it is an input, and nothing is connected to it".into()
                } else {
                    format!(
                        "it is an input: tap the output that sends to it ({})",
                        sources.join(", ")
                    )
                },
            })
        }
        (kind, _) => Ok(TapTarget {
            namespace: namespace.to_string(),
            component: component.to_string(),
            port: port.to_string(),
            kind,
        }),
    }
}

/// Opens the tap of `t`.
pub fn open(t: &TapTarget) -> Result<Tap, WatchError> {
    Tap::open(&t.namespace, &t.component, &t.port).map_err(WatchError::Tap)
}

/// Closes `tap`. When the run has ended meanwhile, its supervisor has removed the run's
/// iceoryx2 files, and dropping the tap would only warn about each file it can no longer remove:
/// the tap is then left to the process's exit.
pub fn close(tap: Tap, run_dir: &std::path::Path) {
    if run_dir.exists() {
        drop(tap);
    } else {
        std::mem::forget(tap);
    }
}

/// How long a tap waits for a sender that has gone before it gives up.
const GONE_GRACE: Duration = Duration::from_secs(2);
/// How long the reader sleeps when the tap's queue is empty.
const POLL: Duration = Duration::from_millis(1);

/// Reads samples from `tap` and hands each to `f` until `f` says stop, `until` passes, or the
/// sender has been gone for two seconds. `Ok(false)` when it stopped because the sender went.
pub fn pump(
    tap: &mut Tap,
    until: Option<Instant>,
    mut f: impl FnMut(TapSample) -> bool,
) -> Result<bool, WatchError> {
    let mut gone_since: Option<Instant> = None;
    loop {
        match tap.try_next().map_err(WatchError::Tap)? {
            Some(s) => {
                gone_since = None;
                if !f(s) {
                    return Ok(true);
                }
            }
            None => {
                let now = Instant::now();
                if until.is_some_and(|u| now >= u) {
                    return Ok(true);
                }
                if tap.sender_alive() {
                    gone_since = None;
                } else if now.duration_since(*gone_since.get_or_insert(now)) > GONE_GRACE {
                    return Ok(false);
                }
                std::thread::sleep(POLL);
            }
        }
    }
}

/// A decoded sample value.
pub fn decode(registry: &Registry, type_name: &str, bytes: &[u8]) -> serde_json::Value {
    use serde_json::Value;
    let elem = type_name
        .strip_prefix('[')
        .and_then(|t| t.strip_suffix(']'));
    if type_name == "str" {
        return Value::String(String::from_utf8_lossy(bytes).into_owned());
    }
    if type_name == "void" {
        return Value::Null;
    }
    let scalar = |t: &str, b: &[u8]| -> Option<Value> {
        macro_rules! num {
            ($t:ty) => {{
                let a: [u8; std::mem::size_of::<$t>()] = b.try_into().ok()?;
                serde_json::json!(<$t>::from_ne_bytes(a))
            }};
        }
        Some(match t {
            "u8" => num!(u8),
            "i8" => num!(i8),
            "u16" => num!(u16),
            "i16" => num!(i16),
            "u32" => num!(u32),
            "i32" => num!(i32),
            "u64" => num!(u64),
            "i64" => num!(i64),
            "f32" => num!(f32),
            "f64" => num!(f64),
            "bool" => Value::Bool(*b.first()? != 0),
            _ => return None,
        })
    };
    let size = |t: &str| registry.payload_type(t).map(|p| p.element_size);
    match elem {
        None => {
            if let Some(v) = scalar(type_name, bytes) {
                return v;
            }
        }
        Some(e) => {
            if let Some(n) = size(e).filter(|&n| n > 0 && bytes.len().is_multiple_of(n)) {
                let items: Option<Vec<Value>> =
                    bytes.chunks_exact(n).map(|c| scalar(e, c)).collect();
                if let Some(items) = items {
                    return Value::Array(items);
                }
            }
        }
    }
    serde_json::json!({ "type": type_name, "hex": hex(bytes) })
}

/// `b` in lowercase hex.
pub fn hex(b: &[u8]) -> String {
    use std::fmt::Write as _;
    let mut s = String::with_capacity(b.len() * 2);
    for x in b {
        let _ = write!(s, "{x:02x}");
    }
    s
}

/// The bytes of a hex string (`None` if it is not one).
pub fn unhex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok())
        .collect()
}

/// `opros echo`.
pub fn echo(args: EchoArgs, registry: &Registry) -> Result<bool, WatchError> {
    let run = super::runs::find(&args.app)?;
    let t = target(&run.namespace, &run.plan, &args.port)?;
    let mut tap = open(&t)?;
    let type_name = tap.type_name().to_string();
    let mut n = 0u64;
    let limit = args.count;
    let alive = pump(&mut tap, None, |s| {
        let value = decode(registry, &type_name, &s.bytes);
        if args.json {
            let line = serde_json::json!({
                "port": args.port,
                "type": type_name,
                "epoch": s.epoch,
                "seq": s.seq,
                "stamp_ns": s.stamp_ns,
                "value": value,
            });
            println!("{line}");
        } else {
            match &value {
                serde_json::Value::String(text) => println!("[{}] {text}", s.seq),
                v => println!("[{}] {v}", s.seq),
            }
        }
        n += 1;
        limit.is_none_or(|l| n < l)
    })?;
    if tap.missed() > 0 {
        eprintln!(
            "opros echo: {} samples of {} were sent that this tap missed (its queue overflowed)",
            tap.missed(),
            args.port
        );
    }
    close(tap, &run.dir);
    if !alive {
        return Err(WatchError::SenderGone(args.port));
    }
    Ok(true)
}

/// The figures `opros hz` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rate {
    /// Samples read.
    pub samples: u64,
    /// Samples the tap missed (sequence gaps).
    pub missed: u64,
    /// Intervals between consecutive samples measured.
    pub intervals: usize,
    /// Samples per second (intervals over the time they span).
    pub rate_hz: f64,
    /// Mean interval, ms.
    pub mean_ms: f64,
    /// Median interval, ms.
    pub p50_ms: f64,
    /// 99th percentile interval, ms.
    pub p99_ms: f64,
    /// Shortest interval, ms.
    pub min_ms: f64,
    /// Longest interval, ms.
    pub max_ms: f64,
    /// Standard deviation of the intervals, ms (the jitter).
    pub stddev_ms: f64,
}

/// The rate and jitter of samples given as (epoch, seq, send time ns), in arrival order: only
/// pairs of consecutive sequence numbers of one epoch make an interval. `None` without any.
pub fn rate(samples: &[(u64, u64, u64)], missed: u64) -> Option<Rate> {
    let mut iv: Vec<u64> = samples
        .windows(2)
        .filter(|w| w[0].0 == w[1].0 && w[1].1 == w[0].1 + 1 && w[1].2 >= w[0].2)
        .map(|w| w[1].2 - w[0].2)
        .collect();
    if iv.is_empty() {
        return None;
    }
    let n = iv.len();
    let sum: u128 = iv.iter().map(|&x| x as u128).sum();
    let mean = sum as f64 / n as f64;
    let var = iv
        .iter()
        .map(|&x| {
            let d = x as f64 - mean;
            d * d
        })
        .sum::<f64>()
        / n as f64;
    iv.sort_unstable();
    let pct = |p: f64| iv[(((n as f64) * p).ceil() as usize).clamp(1, n) - 1];
    let ms = |ns: f64| ns / 1e6;
    Some(Rate {
        samples: samples.len() as u64,
        missed,
        intervals: n,
        rate_hz: 1e9 / mean,
        mean_ms: ms(mean),
        p50_ms: ms(pct(0.5) as f64),
        p99_ms: ms(pct(0.99) as f64),
        min_ms: ms(iv[0] as f64),
        max_ms: ms(iv[n - 1] as f64),
        stddev_ms: ms(var.sqrt()),
    })
}

/// `opros hz`.
pub fn hz(args: HzArgs) -> Result<bool, WatchError> {
    let run = super::runs::find(&args.app)?;
    let t = target(&run.namespace, &run.plan, &args.port)?;
    let mut tap = open(&t)?;
    let until = Instant::now() + args.window;
    let mut got: Vec<(u64, u64, u64)> = Vec::new();
    let limit = args.count;
    let alive = pump(&mut tap, Some(until), |s| {
        got.push((s.epoch, s.seq, s.stamp_ns));
        limit.is_none_or(|l| (got.len() as u64) < l)
    })?;
    let missed = tap.missed();
    close(tap, &run.dir);
    let Some(r) = rate(&got, missed) else {
        if !alive {
            return Err(WatchError::SenderGone(args.port));
        }
        return Err(WatchError::TooFewSamples {
            port: args.port,
            samples: got.len(),
            window: humantime::format_duration(args.window).to_string(),
        });
    };
    if args.json {
        let mut v = serde_json::to_value(&r).map_err(WatchError::Json)?;
        v["port"] = serde_json::Value::String(args.port.clone());
        println!("{v}");
    } else {
        println!(
            "{}: {:.3} Hz over {} intervals ({} samples, {} missed)\n  period mean {:.3} ms  \
             p50 {:.3} ms  p99 {:.3} ms  min {:.3} ms  max {:.3} ms  jitter (std dev) {:.3} ms",
            args.port,
            r.rate_hz,
            r.intervals,
            r.samples,
            r.missed,
            r.mean_ms,
            r.p50_ms,
            r.p99_ms,
            r.min_ms,
            r.max_ms,
            r.stddev_ms
        );
    }
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_uses_consecutive_samples_only() {
        let ms = 1_000_000;
        // 0..4 every 200 ms, then a gap (seq 5 missed), then 6, 7.
        let s = [
            (1, 0, 0),
            (1, 1, 200 * ms),
            (1, 2, 400 * ms),
            (1, 3, 610 * ms),
            (1, 4, 800 * ms),
            (1, 6, 1200 * ms),
            (1, 7, 1400 * ms),
        ];
        let r = rate(&s, 1).unwrap();
        assert_eq!(r.intervals, 5);
        assert_eq!(r.min_ms, 190.0);
        assert_eq!(r.max_ms, 210.0);
        assert_eq!(r.p50_ms, 200.0);
        assert!((r.mean_ms - 200.0).abs() < 1e-9, "{r:?}");
        assert!((r.rate_hz - 5.0).abs() < 1e-9, "{r:?}");
        assert_eq!(r.missed, 1);
        assert!(rate(&[(1, 0, 0)], 0).is_none());
        // A new epoch (a restarted sender) starts afresh.
        assert!(rate(&[(1, 0, 0), (2, 1, 5)], 0).is_none());
    }

    #[test]
    fn decodes_registered_types() {
        let r = Registry::new();
        assert_eq!(decode(&r, "str", b"Hello 1"), serde_json::json!("Hello 1"));
        assert_eq!(decode(&r, "u32", &7u32.to_ne_bytes()), serde_json::json!(7));
        let mut b = Vec::new();
        b.extend_from_slice(&1.5f64.to_ne_bytes());
        b.extend_from_slice(&(-2.0f64).to_ne_bytes());
        assert_eq!(decode(&r, "[f64]", &b), serde_json::json!([1.5, -2.0]));
        assert_eq!(decode(&r, "bool", &[1]), serde_json::json!(true));
        assert_eq!(decode(&r, "void", &[]), serde_json::Value::Null);
        assert_eq!(
            decode(&r, "Pose", &[1, 2]),
            serde_json::json!({"type": "Pose", "hex": "0102"})
        );
        // A value of the wrong size is shown as bytes, never a panic.
        assert_eq!(
            decode(&r, "u32", &[1, 2]),
            serde_json::json!({"type": "u32", "hex": "0102"})
        );
    }

    #[test]
    fn hex_round_trips() {
        assert_eq!(
            unhex(&hex(&[0, 1, 0xab, 0xff])),
            Some(vec![0, 1, 0xab, 0xff])
        );
        assert_eq!(unhex("abc"), None);
        assert_eq!(unhex("zz"), None);
    }

    #[test]
    fn port_specs() {
        assert_eq!(split_port("A.B").unwrap(), ("A", "B"));
        assert_eq!(
            split_port("Outer.Inner.Out").unwrap(),
            ("Outer.Inner", "Out")
        );
        assert!(split_port("NoDot").is_err());
        assert!(split_port(".P").is_err());
    }
}
