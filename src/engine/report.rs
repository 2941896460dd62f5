//! The run report of `opros run --report FILE.json`.
//!
//! Schema (JSON object):
//!
//! | field | meaning |
//! |---|---|
//! | `application` | application name |
//! | `profile` | the application profile file |
//! | `namespace` | the run's shared-memory namespace |
//! | `duration_s` | from the start of the components to the stop request |
//! | `host` | kernel, PREEMPT_RT, CPU, cores, RT throttling (as `rt_executor::realtime::HostReport`) |
//! | `nodes[]` | one per node: `node`, `starts` (1 + restarts), `restarts`, `pids`, `exit` (how the last process ended), `gave_up`, `report` |
//! | `nodes[].report` | the last engine process' report (`rt_executor::report::ContainerReport`): `executors[]` with `name`, `period_ms`, requested and `obtained` policy/priority/core, `cycles`, `overruns`, `skipped_releases`, `wakeup` and `cycle` percentiles (`min_us`, `avg_us`, `p50_us`, `p90_us`, `p99_us`, `p999_us`, `max_us`, `count`), `migrations[]`; `components[]` with `name`, `state`, `mode`, `executor`, `execute` and `update` percentiles, `counters` (executions, deadline misses, errors, panics, events, requests...), `ports[]` with their counters (`sent`, `received`, `dropped`, `overwritten`, ...), `last_fault`; `overruns[]` |
//! | `supervision[]` | every supervision event: `at_s` (since the run started), `node`, `event` (`started`, `crashed`, `restarting`, `gave_up`, `stopped`), `detail` |

use serde::{Deserialize, Serialize};

use rt_executor::realtime::HostReport;
use rt_executor::report::ContainerReport;

/// The whole run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunReport {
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
    /// One entry per node.
    pub nodes: Vec<NodeReport>,
    /// Supervision events, in order.
    pub supervision: Vec<SupervisionEvent>,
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
