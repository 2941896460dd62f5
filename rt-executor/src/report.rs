//! The run report: what ran, what it obtained, and how it behaved. Serialises to JSON.
//!
//! # Definitions
//!
//! One word per thing counted, used alike in the report, the engine's summary and the docs:
//!
//! * **deadline miss** (component, `counters.deadline_misses`): a cycle in which the component's
//!   callbacks finished after its deadline, whatever the cause.
//! * **overrun** (component, `counters.overruns`; one entry each in [`ContainerReport::overruns`]):
//!   a deadline miss the deadline monitor attributed to the component itself, because the
//!   component was running past its deadline on its own CPU time. Only an overrun triggers the
//!   component's [`MigrationPolicy`](crate::MigrationPolicy).
//! * **host stall** (executor, `host_stalls`): a deadline that passed while the executor's thread
//!   did not get the CPU (see [`crate::monitor`]). Never an overrun, never blamed on a member.
//! * **late cycle** (executor, `late_cycles`): a cycle that ended after the next release,
//!   whatever the cause; the releases it swallowed are `skipped_releases`.
//! * **over budget** (component, `counters.over_budget`): a cycle whose `on_execute` +
//!   `on_update` took longer than the component's execution budget. Counted, never acted upon.
//!
//! So for each component `counters.overruns` equals the number of `overruns[]` entries naming
//! it, and never exceeds `counters.deadline_misses` plus the overruns of callbacks that were
//! still running when the report was taken.

use serde::{Deserialize, Serialize};

use crate::executor::ExecutorShared;
use crate::lifecycle::State;
use crate::monitor::{OverrunAction, OverrunEvent};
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
    /// Every deadline overrun detected while the offender was running, in order.
    pub overruns: Vec<OverrunEvent>,
    /// Executors that did not stop (a component stuck in a callback).
    pub stop_failures: Vec<String>,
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
    /// Detection → start of the new executor's first cycle, which completes the interrupted one
    /// (µs; `None` if it has not run yet).
    pub time_to_first_cycle_us: Option<f64>,
    /// The cycle the offender overran.
    pub overrun_cycle: u64,
    /// The first regular (on-grid) cycle of the moved members on the new executor.
    pub resumed_cycle: Option<u64>,
    /// Offender's deadline → start of the moved members' first regular cycle, in periods.
    pub periods_to_resume: Option<f64>,
    /// Whether the offender's executor was demoted to priority 1 for the rest of its overrunning
    /// cycle.
    pub demoted_offender: bool,
}

impl MigrationReport {
    /// Builds the report of a migration event, reading the new executor's first cycles.
    pub(crate) fn from_event(
        ev: &OverrunEvent,
        executors: &[std::sync::Arc<ExecutorShared>],
    ) -> Option<Self> {
        use std::sync::atomic::Ordering;
        let OverrunAction::Migrated {
            moved,
            to_executor,
            from_core,
            to_core,
            demoted_offender,
        } = &ev.action
        else {
            return None;
        };
        let to = executors.iter().find(|e| &e.config.name == to_executor);
        let first = to
            .map(|e| e.first_cycle_start.load(Ordering::Acquire))
            .filter(|&t| t != 0);
        let resumed = to
            .map(|e| e.second_cycle.load(Ordering::Acquire))
            .filter(|&k| k != u64::MAX);
        let periods = to.and_then(|e| {
            let start = e.second_cycle_start.load(Ordering::Acquire);
            (start != 0)
                .then(|| (start as f64 - ev.deadline_ns as f64) / e.config.period.as_nanos() as f64)
        });
        Some(MigrationReport {
            detected_at_ns: ev.detected_at_ns,
            offender: ev.offender.clone(),
            moved: moved.clone(),
            from_executor: ev.executor.clone(),
            to_executor: to_executor.clone(),
            from_core: *from_core,
            to_core: *to_core,
            detection_latency_us: ev.detection_latency_us,
            time_to_first_cycle_us: first.map(|t| t.saturating_sub(ev.detected_at_ns) as f64 / 1e3),
            overrun_cycle: ev.cycle,
            resumed_cycle: resumed,
            periods_to_resume: periods,
            demoted_offender: *demoted_offender,
        })
    }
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
    /// Late cycles: cycles that ended after the next release (whatever the cause).
    pub late_cycles: u64,
    /// Releases skipped after late cycles.
    pub skipped_releases: u64,
    /// Host stalls: cycles whose deadline passed while the executor's thread did not get the CPU
    /// (see the deadline monitor). Never a migration, never blamed on a member.
    #[serde(default)]
    pub host_stalls: u64,
    /// Their total time off the CPU as the monitor measured it (µs).
    #[serde(default)]
    pub host_stall_total_us: f64,
    /// The longest of them (µs).
    #[serde(default)]
    pub host_stall_max_us: f64,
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
    /// The component's own counters (`Context::counter`), by name.
    #[serde(default)]
    pub metrics: std::collections::BTreeMap<String, u64>,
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
                "executor {} ({}): obtained {ob}; cycles {}, late cycles {}, skipped {}, host stalls \
                 {} ({:.1} µs in all, longest {:.1} µs)",
                e.name,
                if e.periodic {
                    format!("{} ms", e.period_ms)
                } else {
                    "non-periodic".into()
                },
                e.cycles,
                e.late_cycles,
                e.skipped_releases,
                e.host_stalls,
                e.host_stall_total_us,
                e.host_stall_max_us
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
