//! Generates the OPRoS profiles of one run: a component profile per instance, the service port
//! type profile, and the application profile that places senders and receivers on two nodes
//! (same host, remote), or every one of them on one node (same engine: the plan routes their
//! connections `local`, to the engine's in-process ports).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::cells::{Fill, Kind, Payload, Placement, Receiver, RunSpec};
use crate::netns::{RECEIVER_HOST, SENDER_HOST};

/// Node of the senders (one engine process).
pub const SENDER_NODE: &str = "senders";
/// Node of the receivers (another engine process).
pub const RECEIVER_NODE: &str = "receivers";
/// `SCHED_FIFO` priority of the senders' periodic executor.
pub const SENDER_PRIORITY: u8 = 80;
/// Core of the senders' executor.
pub const SENDER_CORE: usize = 0;
/// `SCHED_FIFO` priority of spinning receivers (below the senders, so that a sender sharing a
/// core with a spinner preempts it at its release).
pub const SPIN_PRIORITY: u8 = 70;
/// Core of the spinning receivers.
pub const SPIN_CORE: usize = 1;

/// The generated files of one run.
#[derive(Debug, Clone)]
pub struct Generated {
    /// The application profile.
    pub app: PathBuf,
    /// Sender instance names and their log files.
    pub senders: Vec<(String, PathBuf)>,
    /// Receiver instance names and their log files.
    pub receivers: Vec<(String, PathBuf)>,
}

/// The one node of a same-engine run: senders and receivers in one engine process.
pub const SAME_ENGINE_NODE: &str = "same-engine";

/// Whether component (or executor member) `name` is one of a run's senders (`S0`, `S1`, ...;
/// the receivers are `R0`, `R1`, ...).
pub fn is_sender(name: &str) -> bool {
    name.strip_prefix('S')
        .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

/// The input queue (FIFO size, per connected output) of a receiver of `spec`.
///
/// One int: 128, so that even a receiver stopped for 50 ms (the kernel's RT throttling stops a
/// `SCHED_FIFO` thread that spins for 50 ms of every second) loses nothing at a 1 ms period.
/// A million ints (4 MB a sample; every output's segment holds receivers × (queue + 1) + 2
/// samples, all locked in memory): one spinning receiver gets a queue covering 60 ms of
/// messages, one woken receiver 2, ten receivers 1 (a segment of 88 MB per output).
pub fn queue_size(spec: &RunSpec) -> usize {
    match spec.payload {
        Payload::Int => 128,
        Payload::Million if spec.topology.receivers() > 1 => 1,
        // One receiver: 60 ms worth (a receiver reads all 4 MB of each message, so a stall
        // of the receiving thread, an RT-throttling pause of a spinner or a late wake-up of a
        // woken one, must not overflow the queue).
        Payload::Million => {
            let period = spec.period().as_micros().max(1);
            (60_000u128.div_ceil(period) as usize).max(2)
        }
    }
}

/// The core of spinning receiver `j`: every spinner on [`SPIN_CORE`], so that the senders' core
/// keeps serving everything else (the engines' control threads, the supervisor, the port
/// service threads, which spinners at `SCHED_FIFO` would starve); spinners sharing the core take
/// turns with `sched_yield`.
pub fn spin_core(_j: usize) -> usize {
    SPIN_CORE
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn data_type(payload: Payload) -> &'static str {
    match payload {
        Payload::Int => "int",
        Payload::Million => "std::vector&lt;int&gt;",
    }
}

fn service_type(payload: Payload) -> &'static str {
    match payload {
        Payload::Int => "LatencyProbe",
        Payload::Million => "LatencyProbeBig",
    }
}

fn ms(d: Duration) -> String {
    let v = d.as_secs_f64() * 1e3;
    format!("{v}")
}

fn service_profile(payload: Payload) -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<service_port_type_profile>
	<service_port_type>
		<type_name>{}</type_name>
		<method name="probe" return_type="void" call_type="nonblocking">
			<param index="1">
				<type>{}</type>
				<name>message</name>
			</param>
		</method>
	</service_port_type>
</service_port_type_profile>
"#,
        service_type(payload),
        data_type(payload)
    )
}

fn properties(props: &[(&str, String)]) -> String {
    let mut s = String::from("\t<properties>\n");
    for (k, v) in props {
        let _ = writeln!(
            s,
            "\t\t<property name=\"{}\" type=\"std::string\">{}</property>",
            esc(k),
            esc(v)
        );
    }
    s.push_str("\t</properties>\n");
    s
}

fn port(spec: &RunSpec, sender: bool) -> String {
    let p = spec.payload;
    match spec.kind {
        Kind::Data | Kind::Event => {
            let tag = if spec.kind == Kind::Data {
                "data_port"
            } else {
                "event_port"
            };
            if sender {
                format!(
                    "\t\t<{tag}>\n\t\t\t<name>out</name>\n\t\t\t<data_type>{}</data_type>\n\t\t\t<usage>output</usage>\n\t\t</{tag}>\n",
                    data_type(p)
                )
            } else {
                format!(
                    "\t\t<{tag}>\n\t\t\t<name>in</name>\n\t\t\t<data_type>{}</data_type>\n\t\t\t<usage>input</usage>\n\t\t\t<policy>FIFO</policy>\n\t\t\t<policy_param name=\"size\">{}</policy_param>\n\t\t</{tag}>\n",
                    data_type(p),
                    queue_size(spec)
                )
            }
        }
        Kind::Service => format!(
            "\t\t<service_port>\n\t\t\t<name>probe</name>\n\t\t\t<type>{}</type>\n\t\t\t<usage>{}</usage>\n\t\t\t<reference>{}.xml</reference>\n\t\t</service_port>\n",
            service_type(p),
            if sender { "required" } else { "provided" },
            service_type(p)
        ),
    }
}

/// Writes every profile of `spec` into `dir`; logs go to `logs`. `rounds` is how many messages a
/// sender sends at most during the run (log capacity is sized from it).
pub fn generate(
    spec: &RunSpec,
    dir: &Path,
    logs: &Path,
    rounds: usize,
) -> std::io::Result<Generated> {
    std::fs::create_dir_all(dir)?;
    std::fs::create_dir_all(logs)?;
    let n = spec.topology.senders();
    let m = spec.topology.receivers();
    let period = spec.period();
    if spec.kind == Kind::Service {
        std::fs::write(
            dir.join(format!("{}.xml", service_type(spec.payload))),
            service_profile(spec.payload),
        )?;
    }
    let fill = spec.fill.unwrap_or(Fill::ZeroCopy);
    let mut senders = Vec::new();
    for i in 0..n {
        let name = format!("S{i}");
        let log = logs.join(format!("{name}.log"));
        let mut props = vec![
            ("kind", spec.kind.as_str().to_string()),
            ("payload", spec.payload.as_str().to_string()),
            ("fill", fill.as_str().to_string()),
            ("index", i.to_string()),
            ("capacity", rounds.to_string()),
            ("log", log.display().to_string()),
        ];
        if spec.kind == Kind::Service {
            // The response of this cycle's call must be in before the cycle ends.
            let timeout_us = (period.as_micros() * 4 / 5).max(100);
            props.push(("call_timeout_us", timeout_us.to_string()));
        }
        let xml = format!(
            "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<component_profile>\n\t<name>{name}</name>\n\t<implementation>ProbeSender</implementation>\n\t<description>Latency test sender {i} of {id}</description>\n\t<execution_semantics>\n\t\t<type>periodic</type>\n\t\t<period>{}</period>\n\t\t<priority>{SENDER_PRIORITY}</priority>\n\t\t<policy>SCHED_FIFO</policy>\n\t\t<core>{SENDER_CORE}</core>\n\t\t<overrun_policy>ignore</overrun_policy>\n\t</execution_semantics>\n{}\t<ports>\n{}\t</ports>\n</component_profile>\n",
            ms(period),
            properties(&props),
            port(spec, true),
            id = spec.id(),
        );
        std::fs::write(dir.join(format!("{name}.xml")), xml)?;
        senders.push((name, log));
    }
    let mut receivers = Vec::new();
    for j in 0..m {
        let name = format!("R{j}");
        let log = logs.join(format!("{name}.log"));
        // Every message of every sender, with room for the start and the stop.
        let capacity = rounds * n;
        let mut props = vec![
            ("kind", spec.kind.as_str().to_string()),
            ("payload", spec.payload.as_str().to_string()),
            ("capacity", capacity.to_string()),
            ("log", log.display().to_string()),
        ];
        let semantics = match spec.receiver {
            Receiver::Spin => {
                // Spinners sharing a core take turns (sched_yield after an empty poll).
                props.push(("spin_yield", (m > 1).to_string()));
                format!(
                    "\t<execution_semantics>\n\t\t<type>aperiodic</type>\n\t\t<priority>{SPIN_PRIORITY}</priority>\n\t\t<policy>SCHED_FIFO</policy>\n\t\t<core>{}</core>\n\t</execution_semantics>\n",
                    spin_core(j)
                )
            }
            Receiver::Woken => {
                "\t<execution_semantics>\n\t\t<type>passive</type>\n\t</execution_semantics>\n"
                    .to_string()
            }
        };
        let xml = format!(
            "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<component_profile>\n\t<name>{name}</name>\n\t<implementation>ProbeReceiver</implementation>\n\t<description>Latency test receiver {j} of {id}</description>\n{semantics}{}\t<ports>\n{}\t</ports>\n</component_profile>\n",
            properties(&props),
            port(spec, false),
            id = spec.id(),
        );
        std::fs::write(dir.join(format!("{name}.xml")), xml)?;
        receivers.push((name, log));
    }

    let app_path = dir.join("app.xml");
    std::fs::write(&app_path, application(spec, &senders, &receivers))?;
    Ok(Generated {
        app: app_path,
        senders,
        receivers,
    })
}

/// The application profile of `spec`: its nodes, the instances on them, one connection per
/// sender–receiver pair.
fn application(
    spec: &RunSpec,
    senders: &[(String, PathBuf)],
    receivers: &[(String, PathBuf)],
) -> String {
    let (n, m) = (senders.len(), receivers.len());
    let mut app = String::new();
    let _ = writeln!(app, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>");
    let _ = writeln!(app, "<application_profile>");
    let _ = writeln!(app, "\t<name>latency-{}</name>", spec.id());
    let where_ = match spec.placement {
        Placement::SameEngine => format!(
            "{n} sender(s) and {m} receiver(s) on node {SAME_ENGINE_NODE} (one engine process)"
        ),
        _ => {
            format!("{n} sender(s) on node {SENDER_NODE}, {m} receiver(s) on node {RECEIVER_NODE}")
        }
    };
    let _ = writeln!(
        app,
        "\t<description>Table 1 cell {}: {where_}</description>",
        spec.id()
    );
    // Receivers first: started first, stopped last (the supervisor stops in reverse order), so
    // that every message sent reaches a running receiver.
    // Remote: each node on its own host (network namespace), its supervisor started there with
    // `--host`; their engines connect over Zenoh (the later node, the senders, connects).
    // Same engine: one node holds everything.
    let (r_node, s_node) = match spec.placement {
        Placement::SameEngine => (SAME_ENGINE_NODE, SAME_ENGINE_NODE),
        _ => (RECEIVER_NODE, SENDER_NODE),
    };
    let (rh, sh) = match spec.placement {
        Placement::SameEngine | Placement::SameHost => (String::new(), String::new()),
        Placement::Remote | Placement::RemoteTls => (
            format!(" host=\"{RECEIVER_HOST}\""),
            format!(" host=\"{SENDER_HOST}\""),
        ),
    };
    let _ = writeln!(app, "\t<nodes>");
    let _ = writeln!(app, "\t\t<node id=\"{r_node}\"{rh} restart=\"never\"/>");
    if s_node != r_node {
        let _ = writeln!(app, "\t\t<node id=\"{s_node}\"{sh} restart=\"never\"/>");
    }
    let _ = writeln!(app, "\t</nodes>");
    let _ = writeln!(app, "\t<subcomponents>");
    for (node, list) in [(r_node, receivers), (s_node, senders)] {
        for (name, _) in list.iter() {
            let _ = writeln!(
                app,
                "\t\t<subcomponent>\n\t\t\t<node_id>{node}</node_id>\n\t\t\t<name>{name}</name>\n\t\t\t<reference>{name}.xml</reference>\n\t\t</subcomponent>"
            );
        }
    }
    let _ = writeln!(app, "\t</subcomponents>");
    let _ = writeln!(app, "\t<port_connections>");
    for (s, _) in senders {
        for (r, _) in receivers {
            let (sp, rp) = match spec.kind {
                Kind::Service => ("probe", "probe"),
                _ => ("out", "in"),
            };
            let _ = writeln!(
                app,
                "\t\t<port_connection port_type=\"{}\">\n\t\t\t<source component_name=\"{s}\" port_name=\"{sp}\"/>\n\t\t\t<target component_name=\"{r}\" port_name=\"{rp}\"/>\n\t\t</port_connection>",
                spec.kind.as_str()
            );
        }
    }
    let _ = writeln!(app, "\t</port_connections>");
    let _ = writeln!(app, "</application_profile>");
    app
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cells::all_runs;

    #[test]
    fn every_generated_application_loads_and_checks() {
        let base = std::env::temp_dir().join(format!("lt-profiles-{}", std::process::id()));
        for spec in all_runs() {
            let dir = base.join(spec.id());
            let g = generate(&spec, &dir, &dir.join("logs"), 100).unwrap();
            let (plan, warnings) = match profiles::load_plan(&g.app) {
                Ok(x) => x,
                Err(e) => panic!("{}: {e}", spec.id()),
            };
            assert!(warnings.is_empty(), "{}: {warnings:?}", spec.id());
            let same_engine = spec.placement == Placement::SameEngine;
            assert_eq!(plan.nodes.len(), if same_engine { 1 } else { 2 });
            let hosts: Vec<Option<&str>> =
                plan.nodes.iter().map(|n| n.spec.host.as_deref()).collect();
            match spec.placement {
                Placement::SameEngine => assert_eq!(hosts, [None], "{}", spec.id()),
                Placement::SameHost => assert_eq!(hosts, [None, None], "{}", spec.id()),
                Placement::Remote | Placement::RemoteTls => assert_eq!(
                    hosts,
                    [Some(RECEIVER_HOST), Some(SENDER_HOST)],
                    "{}",
                    spec.id()
                ),
            }
            assert_eq!(
                plan.components.len(),
                spec.topology.senders() + spec.topology.receivers()
            );
            assert_eq!(
                plan.connections.len(),
                spec.topology.senders() * spec.topology.receivers()
            );
            let registry = crate::registry();
            let missing = plan.missing_registrations(
                |c| registry.component_type(c).is_some(),
                |t| registry.payload_type(t).is_some(),
            );
            assert!(missing.is_empty(), "{}: {missing:?}", spec.id());
        }
        std::fs::remove_dir_all(&base).unwrap();
    }
}
