//! `opros record APP [--ports C.P,...] -o FILE.mcap [--for DURATION]`: the samples of a running
//! application's outputs, read through taps ([`shm_ports::tap`]), written to an MCAP file.
//!
//! # The file
//!
//! * One channel per port, its topic `COMPONENT.PORT`, message encoding `json`, schema encoding
//!   `jsonschema` (what Foxglove decodes and plots without plugins). The schema is named
//!   `opros.sample.<payload type>` (`opros.sample.str`, `opros.sample.[f64]`) and describes the
//!   message below; channel metadata give the canonical payload type (`opros.payload_type`),
//!   its layout as the port layer compares it (`opros.layout`), the port kind (`opros.kind`:
//!   `data` or `event`) and what the sequence numbers are (`opros.sequence`).
//! * Each message is a JSON object: `seq` (the sender's sequence number of the sample: its
//!   count of sends on that port since it started, from 0), `epoch` (the sender's incarnation: a
//!   restarted engine starts a new one), `stamp_ns` (the sender's `CLOCK_MONOTONIC` at send),
//!   `value` (the sample decoded with the registered payload type, as `opros echo --json`
//!   prints it) and `bytes` (the payload exactly, in hex, so that a sample can be sent again byte for byte).
//! * The MCAP `sequence` is `seq` (truncated to 32 bits), `publish_time` is `stamp_ns`, and
//!   `log_time` is the send time on the wall clock (`stamp_ns` plus the offset between the two
//!   clocks measured when the recording starts), so that Foxglove shows real dates.
//!
//! The port layer does not know the sender's cycle number, so the recording carries its
//! sequence number instead: for a component that sends once a cycle on a port, it is the
//! cycle count since the sender started (plus a constant).
//!
//! A metadata record `opros.record` at the end holds the application, namespace, and per port
//! the samples written and the samples the tap missed (a tap is lossy: it never slows the
//! sender, and counts what it could not keep).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rt_executor::port::{PortDirection, PortKind};
use rt_executor::registry::Registry;
use shm_ports::Tap;

use super::WatchError;
use super::tap::{TapTarget, decode, open, target};

/// Options of `opros record`.
#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// The running application (its name or namespace).
    pub app: String,
    /// The output ports to record, `C.P,C.P,...` (default: every data and event output).
    #[arg(long, value_delimiter = ',', value_name = "C.P,...")]
    pub ports: Vec<String>,
    /// The MCAP file to write.
    #[arg(short = 'o', long = "output", value_name = "FILE.mcap")]
    pub output: PathBuf,
    /// Stop after this long (default: until the application stops or SIGINT/SIGTERM).
    #[arg(long = "for", value_name = "DURATION", value_parser = humantime::parse_duration)]
    pub duration: Option<Duration>,
    /// Stop after N samples in all.
    #[arg(long, value_name = "N")]
    pub count: Option<u64>,
}

/// The recorded-port metadata key of the sequence numbers' meaning.
pub const SEQUENCE_NOTE: &str = "the sender's count of sends on this port since it started \
                                 (from 0); the port layer does not know the sender's cycle";

fn mcap_err(path: &std::path::Path) -> impl Fn(mcap::McapError) -> WatchError + '_ {
    move |e| WatchError::Mcap {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// The JSON schema of the messages of a port of payload type `type_name`.
pub fn schema(type_name: &str) -> serde_json::Value {
    let scalar = |t: &str| match t {
        "u8" | "i8" | "u16" | "i16" | "u32" | "i32" | "u64" | "i64" => {
            Some(serde_json::json!({"type": "integer"}))
        }
        "f32" | "f64" => Some(serde_json::json!({"type": "number"})),
        "bool" => Some(serde_json::json!({"type": "boolean"})),
        _ => None,
    };
    let value = if type_name == "str" {
        serde_json::json!({"type": "string"})
    } else if type_name == "void" {
        serde_json::json!({"type": "null"})
    } else if let Some(s) = scalar(type_name) {
        s
    } else if let Some(e) = type_name
        .strip_prefix('[')
        .and_then(|t| t.strip_suffix(']'))
        .and_then(scalar)
    {
        serde_json::json!({"type": "array", "items": e})
    } else {
        serde_json::json!({
            "type": "object",
            "properties": {"type": {"type": "string"}, "hex": {"type": "string"}}
        })
    };
    serde_json::json!({
        "title": format!("opros.sample.{type_name}"),
        "type": "object",
        "properties": {
            "seq": {"type": "integer", "description": SEQUENCE_NOTE},
            "epoch": {"type": "integer"},
            "stamp_ns": {"type": "integer", "description": "CLOCK_MONOTONIC at send, ns"},
            "value": value,
            "bytes": {"type": "string", "description": "the payload, hex"},
        },
        "required": ["seq", "epoch", "stamp_ns", "value", "bytes"]
    })
}

/// Every data and event output of `plan`, as `C.P`.
pub fn all_outputs(plan: &profiles::plan::Plan) -> Vec<String> {
    plan.components
        .iter()
        .flat_map(|c| {
            c.ports
                .iter()
                .filter(|p| p.kind != PortKind::Service && p.direction == PortDirection::Output)
                .map(move |p| format!("{}.{}", c.name, p.name))
        })
        .collect()
}

/// Nanoseconds of `CLOCK_REALTIME` minus `CLOCK_MONOTONIC`, now.
fn clock_offset_ns() -> i128 {
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as i128)
        .unwrap_or(0);
    wall - rt_executor::MonoTime::now().as_nanos() as i128
}

struct Channel {
    spec: String,
    tap: Tap,
    id: u16,
    written: u64,
}

/// `opros record`.
pub fn record(args: RecordArgs, registry: &Registry) -> Result<bool, WatchError> {
    let run = super::runs::find(&args.app)?;
    let specs = if args.ports.is_empty() {
        all_outputs(&run.plan)
    } else {
        args.ports.clone()
    };
    let targets: Vec<TapTarget> = specs
        .iter()
        .map(|s| target(&run.namespace, &run.plan, s))
        .collect::<Result<_, _>>()?;
    let file = std::fs::File::create(&args.output).map_err(|source| WatchError::Write {
        path: args.output.display().to_string(),
        source,
    })?;
    let err = mcap_err(&args.output);
    let mut w = mcap::Writer::new(std::io::BufWriter::new(file)).map_err(&err)?;
    let mut channels = Vec::new();
    for (t, spec) in targets.iter().zip(&specs) {
        let tap = open(t)?;
        let type_name = tap.type_name().to_string();
        let schema_id = w
            .add_schema(
                &format!("opros.sample.{type_name}"),
                "jsonschema",
                schema(&type_name).to_string().as_bytes(),
            )
            .map_err(&err)?;
        let meta: BTreeMap<String, String> = [
            ("opros.payload_type", type_name.clone()),
            ("opros.layout", tap.layout().to_string()),
            (
                "opros.kind",
                if t.kind == PortKind::Event {
                    "event"
                } else {
                    "data"
                }
                .to_string(),
            ),
            ("opros.sequence", SEQUENCE_NOTE.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let id = w
            .add_channel(schema_id, spec, "json", &meta)
            .map_err(&err)?;
        channels.push(Channel {
            spec: spec.clone(),
            tap,
            id,
            written: 0,
        });
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(sig, stop.clone());
    }
    eprintln!(
        "opros record: recording {} ports of '{}' to {}",
        channels.len(),
        run.plan.name,
        args.output.display()
    );
    let offset = clock_offset_ns();
    let until = args.duration.map(|d| Instant::now() + d);
    let mut total = 0u64;
    let mut gone_since: Option<Instant> = None;
    'run: while !stop.load(Ordering::Relaxed) {
        let mut any = false;
        for c in &mut channels {
            while let Some(s) = c.tap.try_next().map_err(WatchError::Tap)? {
                any = true;
                let type_name = c.tap.type_name();
                let msg = serde_json::json!({
                    "seq": s.seq,
                    "epoch": s.epoch,
                    "stamp_ns": s.stamp_ns,
                    "value": decode(registry, type_name, &s.bytes),
                    "bytes": super::tap::hex(&s.bytes),
                });
                let log_time = (s.stamp_ns as i128 + offset).max(0) as u64;
                w.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: c.id,
                        sequence: s.seq as u32,
                        log_time,
                        publish_time: s.stamp_ns,
                    },
                    msg.to_string().as_bytes(),
                )
                .map_err(&err)?;
                c.written += 1;
                total += 1;
                if args.count.is_some_and(|n| total >= n) {
                    break 'run;
                }
            }
        }
        if !any {
            let now = Instant::now();
            if until.is_some_and(|u| now >= u) {
                break;
            }
            if channels.iter().any(|c| c.tap.sender_alive()) {
                gone_since = None;
            } else if now.duration_since(*gone_since.get_or_insert(now)) > Duration::from_secs(2) {
                eprintln!("opros record: the application stopped");
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let mut meta = BTreeMap::new();
    meta.insert("application".to_string(), run.plan.name.clone());
    meta.insert("namespace".to_string(), run.namespace.clone());
    for c in &channels {
        meta.insert(format!("{}.samples", c.spec), c.written.to_string());
        meta.insert(format!("{}.missed", c.spec), c.tap.missed().to_string());
    }
    w.write_metadata(&mcap::records::Metadata {
        name: "opros.record".to_string(),
        metadata: meta,
    })
    .map_err(&err)?;
    w.finish().map_err(&err)?;
    for c in channels {
        eprintln!(
            "opros record: {}: {} samples, {} missed",
            c.spec,
            c.written,
            c.tap.missed()
        );
        super::tap::close(c.tap, &run.dir);
    }
    Ok(true)
}

/// One recorded sample, read back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recorded {
    /// `COMPONENT.PORT`.
    pub port: String,
    /// The sender's epoch.
    pub epoch: u64,
    /// The sender's sequence number.
    pub seq: u64,
    /// The sender's send time (`CLOCK_MONOTONIC`, ns).
    pub stamp_ns: u64,
    /// The payload.
    pub bytes: Vec<u8>,
}

/// Every sample of an `opros record` file, in file order.
pub fn read(path: &std::path::Path) -> Result<Vec<Recorded>, WatchError> {
    let data = std::fs::read(path).map_err(|source| WatchError::Read {
        path: path.display().to_string(),
        source,
    })?;
    let err = mcap_err(path);
    let bad = |what: String| WatchError::Mcap {
        path: path.display().to_string(),
        message: what,
    };
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&data).map_err(&err)? {
        let m = m.map_err(&err)?;
        let v: serde_json::Value = serde_json::from_slice(&m.data).map_err(|e| {
            bad(format!(
                "a message of {} is not JSON: {e} (not an opros recording?)",
                m.channel.topic
            ))
        })?;
        let num = |k: &str| {
            v[k].as_u64().ok_or_else(|| {
                bad(format!(
                    "a message of {} has no '{k}' (not an opros recording?)",
                    m.channel.topic
                ))
            })
        };
        let hex = v["bytes"].as_str().ok_or_else(|| {
            bad(format!(
                "a message of {} has no 'bytes' (not an opros recording?)",
                m.channel.topic
            ))
        })?;
        out.push(Recorded {
            port: m.channel.topic.clone(),
            epoch: num("epoch")?,
            seq: num("seq")?,
            stamp_ns: num("stamp_ns")?,
            bytes: super::tap::unhex(hex)
                .ok_or_else(|| bad(format!("bad 'bytes' in {}", m.channel.topic)))?,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_follow_payload_types() {
        assert_eq!(schema("str")["properties"]["value"]["type"], "string");
        assert_eq!(
            schema("[f64]")["properties"]["value"]["items"]["type"],
            "number"
        );
        assert_eq!(schema("u32")["properties"]["value"]["type"], "integer");
        assert_eq!(schema("Pose")["properties"]["value"]["type"], "object");
        assert_eq!(schema("str")["title"], "opros.sample.str");
    }
}
