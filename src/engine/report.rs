//! The run report of `opros run --report FILE.json`.
//!
//! Schema (JSON object):
//!
//! | field | meaning |
//! |---|---|
//! | `schema_version` | [`SCHEMA_VERSION`]: raised when a field changes meaning or goes away |
//! | `opros_version` | the version of `opros` that wrote the report |
//! | `application` | application name |
//! | `profile` | the application profile file |
//! | `namespace` | the run's shared-memory namespace |
//! | `duration_s` | from the start of the components to the stop request |
//! | `host` | kernel, PREEMPT_RT, CPU, cores, RT throttling (as `rt_executor::realtime::HostReport`, as the first engine reported it) |
//! | `host_name` | the host this supervisor runs the nodes of (`--host`, or `null`: this machine) |
//! | `nodes[]` | one per node this supervisor ran: `node`, `starts` (1 + restarts), `restarts`, `pids`, `exit` (how the last process ended), `gave_up`, `report`, `zenoh` |
//! | `nodes[].report` | the last engine process' report (`rt_executor::report::ContainerReport`): `executors[]` with `name`, `period_ms`, requested and `obtained` policy/priority/core, `cycles`, `late_cycles`, `skipped_releases`, `host_stalls`, `host_stall_total_us`, `host_stall_max_us`, `wakeup` and `cycle` percentiles (`min_us`, `avg_us`, `p50_us`, `p90_us`, `p99_us`, `p999_us`, `max_us`, `count`), `migrations[]`; `components[]` with `name`, `state`, `mode`, `executor`, `execute` and `update` percentiles, `counters` (executions, deadline misses, errors, panics, events, requests...), `ports[]` with their counters (`sent`, `received`, `dropped`, `overwritten`, ...), `last_fault`; `overruns[]` |
//! | `nodes[].zenoh` | for a node with connections to other hosts (else `null`): `zid` (its Zenoh id), `listen` and `connect` (its endpoints), `peers[]` (the other engines of the application it saw: `node`, `alive` at its stop, `joined` and `left` counts, `first_seen_s` and `last_change_s` since its start), `incompatible_peers` (peer ports that appeared with another type) |
//! | `remote_nodes[]` | the nodes of the application that run on other hosts (started by their own supervisor): `node`, `host` |
//! | `supervision[]` | every supervision event: `at_s` (since the run started), `node`, `event` (`started`, `crashed`, `restarting`, `gave_up`, `stopped`), `detail` |

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use rt_executor::realtime::{HostReport, RtObtained};
use rt_executor::report::ContainerReport;

/// The version of the run report's schema ([`RunReport::schema_version`]): raised whenever a
/// field changes meaning or goes away (added fields keep it).
pub const SCHEMA_VERSION: u32 = 2;

/// The whole run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunReport {
    /// [`SCHEMA_VERSION`] of the program that wrote it (0: written before it existed).
    #[serde(default)]
    pub schema_version: u32,
    /// The version of `opros` that wrote it.
    #[serde(default)]
    pub opros_version: String,
    /// Application name.
    pub application: String,
    /// The application profile.
    pub profile: String,
    /// The run's shared-memory namespace.
    pub namespace: String,
    /// Seconds from start to stop.
    pub duration_s: f64,
    /// Host facts.
    pub host: HostReport,
    /// The host whose nodes this supervisor ran (`--host`), `None` for this machine.
    #[serde(default)]
    pub host_name: Option<String>,
    /// One entry per node this supervisor ran.
    pub nodes: Vec<NodeReport>,
    /// Nodes of the application on other hosts (their own supervisors run them).
    #[serde(default)]
    pub remote_nodes: Vec<RemoteNode>,
    /// Supervision events, in order.
    pub supervision: Vec<SupervisionEvent>,
    /// How the run was protected (see `SECURITY.md`).
    #[serde(default)]
    pub security: SecurityReport,
}

/// How a run was protected.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct SecurityReport {
    /// Connections between hosts were TLS with mutual authentication and access control.
    pub tls: bool,
    /// Run with `--insecure`: hosts not on loopback exchanged over plain TCP, unauthenticated.
    pub insecure: bool,
    /// Connections to the control socket refused (another user, a missing or wrong token).
    pub control_refused: u64,
}

/// One node.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NodeReport {
    /// Node id.
    pub node: String,
    /// Engine processes started for it.
    pub starts: u32,
    /// Restarts after a crash.
    pub restarts: u32,
    /// Process ids, in order.
    pub pids: Vec<u32>,
    /// How the last process ended.
    pub exit: Option<String>,
    /// Whether the supervisor gave up restarting it.
    pub gave_up: bool,
    /// The last engine's report (absent if it did not stop cleanly).
    pub report: Option<ContainerReport>,
    /// Its Zenoh session, if it had connections to other hosts.
    #[serde(default)]
    pub zenoh: Option<ZenohReport>,
    /// The scheduling its transports' port service threads obtained.
    #[serde(default)]
    pub port_threads: Vec<PortThreadReport>,
}

/// What a transport's port service thread (the thread that wakes event inputs, passive
/// components and providers, and runs their callbacks) obtained of its scheduling request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PortThreadReport {
    /// `iceoryx2` (same-host connections) or `zenoh` (other hosts).
    pub transport: String,
    /// Policy, priority and core in effect (`None`: the thread never started, nothing of this
    /// node needed waking).
    pub obtained: Option<RtObtained>,
}

/// A node of the application that another host's supervisor runs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RemoteNode {
    /// Node id.
    pub node: String,
    /// Its host.
    pub host: String,
}

/// What an engine's Zenoh session saw.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ZenohReport {
    /// The session's Zenoh id.
    pub zid: String,
    /// Endpoints it listened on.
    pub listen: Vec<String>,
    /// Endpoints it connected to.
    pub connect: Vec<String>,
    /// The other engines it saw.
    pub peers: Vec<PeerReport>,
    /// Peer ports that appeared with another type than the port they connect to.
    pub incompatible_peers: u64,
    /// Messages of other hosts the access control refused (outside their grants; counted by
    /// the engine's `AclDenialLayer`, process-wide).
    #[serde(default)]
    pub acl_denied: u64,
    /// Links from peers whose certificate named no host of the application.
    #[serde(default)]
    pub acl_unmatched_peers: u64,
}

#[cfg(feature = "remote")]
impl ZenohReport {
    /// The report of a node's Zenoh ports, now.
    pub fn of(z: &shm_ports::ZenohPorts) -> ZenohReport {
        let (acl_denied, acl_unmatched_peers) = shm_ports::acl_denials();
        ZenohReport {
            acl_denied,
            acl_unmatched_peers,
            zid: z.zid(),
            listen: z.listen_endpoints().to_vec(),
            connect: z.connect_endpoints().to_vec(),
            peers: z
                .peers()
                .into_iter()
                .map(|p| PeerReport {
                    node: p.node,
                    alive: p.alive,
                    joined: p.joined,
                    left: p.left,
                    first_seen_s: p.first_seen_s,
                    last_change_s: p.last_change_s,
                })
                .collect(),
            incompatible_peers: z
                .stats()
                .incompatible_peers
                .load(std::sync::atomic::Ordering::Relaxed),
        }
    }
}

/// Another engine, as one engine's Zenoh session saw it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PeerReport {
    /// Its node id.
    pub node: String,
    /// Whether it was reachable when this engine stopped.
    pub alive: bool,
    /// How often it appeared.
    pub joined: u32,
    /// How often it went away.
    pub left: u32,
    /// When it first appeared (seconds after this engine's transport was created).
    pub first_seen_s: f64,
    /// When it last appeared or went away.
    pub last_change_s: f64,
}

/// What an engine writes when it stops: its container's report and its Zenoh session's.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EngineReport {
    /// The container (executors, components, ports).
    #[serde(flatten)]
    pub container: ContainerReport,
    /// The Zenoh session, if any.
    #[serde(default)]
    pub zenoh: Option<ZenohReport>,
    /// The port service threads.
    #[serde(default)]
    pub port_threads: Vec<PortThreadReport>,
}

/// One supervision event.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SupervisionEvent {
    /// Seconds since the run started.
    pub at_s: f64,
    /// Node id.
    pub node: String,
    /// `started`, `crashed`, `restarting`, `gave_up`, `stopped`, `failed`.
    pub event: String,
    /// Details (pid, exit status, reason).
    pub detail: String,
}

/// `a, b`, or `none`.
fn list_or_none(items: &[String]) -> String {
    if items.is_empty() {
        "none".into()
    } else {
        items.join(", ")
    }
}

/// Prints the run report's summary on stderr: host, nodes, engines, executors, components.
pub fn print_summary(r: &RunReport) {
    let mut by_node: BTreeMap<&str, &NodeReport> = BTreeMap::new();
    for n in &r.nodes {
        by_node.insert(&n.node, n);
    }
    let h = &r.host;
    eprintln!(
        "opros: '{}' ran {:.1} s; {} | {} cores ({} allowed) | kernel {} | PREEMPT_RT: {} | preemption: {} | RT throttling: {}",
        r.application,
        r.duration_s,
        h.cpu,
        h.online_cores,
        rt_executor::realtime::core_list(&h.allowed_cores),
        h.kernel,
        if h.preempt_rt { "yes" } else { "no" },
        h.preemption.as_deref().unwrap_or("unknown"),
        h.rt_throttling
            .map_or("off".to_string(), |s| format!("{:.0} %", s * 100.0)),
    );
    for n in &r.remote_nodes {
        eprintln!(
            "  node {} on host {}: run by that host's supervisor",
            n.node, n.host
        );
    }
    for n in &r.nodes {
        eprintln!(
            "  node {}: {} start(s), {} restart(s), last exit: {}{}",
            n.node,
            n.starts,
            n.restarts,
            n.exit.as_deref().unwrap_or("-"),
            if n.gave_up { " (gave up)" } else { "" }
        );
        if let Some(z) = &n.zenoh {
            let peers: Vec<String> = z
                .peers
                .iter()
                .map(|p| {
                    format!(
                        "{} ({}, joined {}×, left {}×)",
                        p.node,
                        if p.alive { "alive" } else { "gone" },
                        p.joined,
                        p.left
                    )
                })
                .collect();
            eprintln!(
                "    zenoh {}: listen {}, connect {}; peers: {}{}",
                z.zid,
                list_or_none(&z.listen),
                list_or_none(&z.connect),
                if peers.is_empty() {
                    "none seen".to_string()
                } else {
                    peers.join(", ")
                },
                if z.incompatible_peers > 0 {
                    format!("; {} peer ports of another type", z.incompatible_peers)
                } else {
                    String::new()
                }
            );
        }
        let Some(rep) = &n.report else {
            eprintln!("    no report (the engine did not stop cleanly)");
            continue;
        };
        eprintln!(
            "    engine: mlockall {}, CPU latency request {}",
            if rep.host.memory_locked { "yes" } else { "no" },
            rep.host
                .cpu_latency_us
                .map_or("none".to_string(), |us| format!("{us} µs"))
        );
        for t in &n.port_threads {
            let ob = match &t.obtained {
                Some(o) => {
                    let core = o
                        .core
                        .map_or("unpinned".to_string(), |c| format!("core {c}"));
                    format!("{} {} {core}", o.policy, o.priority)
                }
                None => "not started".into(),
            };
            eprintln!("    {} port service thread: {ob}", t.transport);
        }
        for e in &rep.executors {
            let ob = e
                .obtained
                .as_ref()
                .map(|o| {
                    let core = o
                        .core
                        .map_or("unpinned".to_string(), |c| format!("core {c}"));
                    format!("{} {} {core}", o.policy, o.priority)
                })
                .unwrap_or_else(|| "-".into());
            eprintln!(
                "    executor {} ({} ms, {ob}): {} cycles, wakeup p50 {:.1} p99 {:.1} max {:.1} µs, {} late cycles, {} host stalls",
                e.name,
                e.period_ms,
                e.cycles,
                e.wakeup.p50_us,
                e.wakeup.p99_us,
                e.wakeup.max_us,
                e.late_cycles,
                e.host_stalls
            );
        }
        for c in &rep.components {
            let drops: u64 = c.ports.iter().map(|p| p.counters.dropped).sum();
            eprintln!(
                "    component {} [{}]: {} executions, {} deadline misses ({} overruns), {} events, {} requests, {} dropped",
                c.name,
                c.state,
                c.counters.executions,
                c.counters.deadline_misses,
                c.counters.overruns,
                c.counters.events,
                c.counters.requests,
                drops
            );
        }
    }
}
