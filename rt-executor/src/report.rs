//! The run report: what ran, what it obtained, and how it behaved. Serialises to JSON.

use serde::{Deserialize, Serialize};

use crate::lifecycle::State;
use crate::port::PortCountersSnapshot;
use crate::realtime::{HostReport, RtObtained};
use crate::spec::SchedPolicy;
use crate::stats::{ComponentCountersSnapshot, LatencySummary};

/// A whole container.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ContainerReport {
    /// Host facts the figures depend on.
    pub host: HostReport,
    /// Every executor.
    pub executors: Vec<ExecutorReport>,
    /// Every component.
    pub components: Vec<ComponentReport>,
}

/// One deadline-overrun migration (see the deadline monitor).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MigrationReport {
    /// When the overrun was detected (CLOCK_MONOTONIC ns).
    pub detected_at_ns: u64,
    /// The offending component.
    pub offender: String,
    /// The members that moved.
    pub moved: Vec<String>,
    /// Executor they left.
    pub from_executor: String,
    /// Executor they moved to.
    pub to_executor: String,
    /// Core of the old executor.
    pub from_core: Option<usize>,
    /// Core of the new executor.
    pub to_core: Option<usize>,
    /// Deadline → detection (µs).
    pub detection_latency_us: f64,
    /// Detection → first release of the moved members on the new executor (µs).
    pub time_to_first_release_us: f64,
}

/// One executor.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExecutorReport {
    /// Name.
    pub name: String,
    /// Periodic (true) or a non-periodic component's dedicated thread.
    pub periodic: bool,
    /// Period in ms (0 for non-periodic).
    pub period_ms: f64,
    /// Policy requested.
    pub requested_policy: SchedPolicy,
    /// Priority requested.
    pub requested_priority: u8,
    /// Core requested.
    pub requested_core: Option<usize>,
    /// What the thread obtained (`None` if it has not started yet).
    pub obtained: Option<RtObtained>,
    /// Cycles (iterations) run.
    pub cycles: u64,
    /// Cycles that ended after the next release.
    pub overruns: u64,
    /// Releases skipped after overruns.
    pub skipped_releases: u64,
    /// Wakeup latency (start − release).
    pub wakeup: LatencySummary,
    /// Cycle time.
    pub cycle: LatencySummary,
    /// Members, in execution order.
    pub members: Vec<String>,
    /// Migrations away from this executor.
    pub migrations: Vec<MigrationReport>,
}

/// One port of a component.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PortReport {
    /// Port name.
    pub name: String,
    /// Its counters (sent, received, dropped...).
    pub counters: PortCountersSnapshot,
}

/// One component.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ComponentReport {
    /// Instance name.
    pub name: String,
    /// Lifecycle state.
    pub state: State,
    /// Execution mode.
    pub mode: String,
    /// Executor it runs on (`None` for passive components).
    pub executor: Option<String>,
    /// `on_execute` times.
    pub execute: LatencySummary,
    /// `on_update` times.
    pub update: LatencySummary,
    /// Counters.
    pub counters: ComponentCountersSnapshot,
    /// Ports and their counters.
    pub ports: Vec<PortReport>,
    /// Last fault, if any.
    pub last_fault: Option<String>,
}

impl ContainerReport {
    /// A readable multi-line summary.
    pub fn to_text(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(s, "host: {}", self.host.summary());
        for e in &self.executors {
            let ob = match &e.obtained {
                Some(o) => format!(
                    "{} prio {} core {}",
                    o.policy,
                    o.priority,
                    o.core.map_or("-".into(), |c| c.to_string())
                ),
                None => "not started".into(),
            };
            let _ = writeln!(
                s,
                "executor {} ({}): obtained {ob}; cycles {}, overruns {}, skipped {}",
                e.name,
                if e.periodic {
                    format!("{} ms", e.period_ms)
                } else {
                    "non-periodic".into()
                },
                e.cycles,
                e.overruns,
                e.skipped_releases
            );
            if e.periodic {
                let _ = writeln!(s, "  wakeup latency: {}", e.wakeup);
            }
            let _ = writeln!(s, "  cycle time:     {}", e.cycle);
            let _ = writeln!(s, "  members: {}", e.members.join(", "));
        }
        for c in &self.components {
            let _ = writeln!(
                s,
                "component {} [{}] on {}: executions {}, misses {}, errors {}, panics {}",
                c.name,
                c.state,
                c.executor.as_deref().unwrap_or("-"),
                c.counters.executions,
                c.counters.deadline_misses,
                c.counters.errors,
                c.counters.panics
            );
        }
        s
    }
}
