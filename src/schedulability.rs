//! The schedulability check `opros check` prints and `opros run` enforces: for each core of
//! this host, the utilisation of its realtime executors and the fixed-priority response-time
//! analysis of each (Joseph and Pandya's recurrence, as in Audsley et al., "Applying new
//! scheduling theory to static priority pre-emptive scheduling", 1993).
//!
//! ## The model
//!
//! - An executor is a periodic task: period `T` (its members' period), worst-case execution
//!   `C` = the sum of its members' `on_execute` + `on_update` per cycle, deadline `D` = the
//!   smallest of its members' deadlines (default: the period). `C` comes from the members'
//!   declared `budget`s, or with `--wcet-from REPORT.json` from an earlier run's report
//!   (`execute.max_us + update.max_us` of each member: measured, not a bound — said beside the
//!   figures); a member with neither leaves its executor unanalysed (a warning, never a
//!   verdict).
//! - Its core is the one the engine will pin it to: `core` as written, or for `auto` the
//!   container's own rule ([`rt_executor::container::auto_core`], with the same per-node offset
//!   the supervisor gives each engine). Unpinned executors may run anywhere: not analysed.
//! - Only `SCHED_FIFO`/`SCHED_RR` executors are analysed; `SCHED_OTHER` ones run below every
//!   realtime thread and cannot delay them. Executors of equal priority count as interfering
//!   with each other (FIFO among equals runs whoever was released first: the worst case for
//!   each is that the others go first), so `R = C + Σ_{j ≠ i, prio_j ≥ prio_i} ⌈R/T_j⌉ C_j`,
//!   iterated from `R = C` until it is stable (schedulable when `R ≤ D`) or exceeds `D`.
//! - RT throttling (`/proc/sys/kernel/sched_rt_runtime_us` of `sched_rt_period_us`, 95 % by
//!   default) caps the realtime share of each core: a core whose realtime utilisation exceeds
//!   it is unschedulable whatever the priorities.
//!
//! Not in the model, and said in the output: non-periodic executors (a thread that may run at
//! any time), the port service thread (passive components' callbacks, woken inputs), other
//! processes' realtime threads, and the kernel's own latency (`opros latency` measures that).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use profiles::{Diagnostic, Plan, Severity};
use rt_executor::spec::{CoreSelection, ExecutionMode, SchedPolicy};
use serde::Serialize;

/// Where each member's execution time comes from.
#[derive(Debug, Clone, Default)]
pub struct Wcet {
    /// Measured `execute.max + update.max` by instance name (`--wcet-from`); members absent
    /// from it fall back to their budget.
    pub measured: BTreeMap<String, Duration>,
    /// The report it came from.
    pub source: Option<String>,
}

impl Wcet {
    /// The execution times of every component of a run report (`opros run --report`).
    pub fn from_report(path: &Path) -> Result<Wcet, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        let nodes = v["nodes"]
            .as_array()
            .ok_or_else(|| format!("{}: not a run report (no `nodes`)", path.display()))?;
        let mut measured = BTreeMap::new();
        for n in nodes {
            for c in n["report"]["components"].as_array().into_iter().flatten() {
                let (Some(name), Some(e), Some(u)) = (
                    c["name"].as_str(),
                    c["execute"]["max_us"].as_f64(),
                    c["update"]["max_us"].as_f64(),
                ) else {
                    continue;
                };
                measured.insert(name.to_string(), Duration::from_secs_f64((e + u) / 1e6));
            }
        }
        Ok(Wcet {
            measured,
            source: Some(path.display().to_string()),
        })
    }
}

/// One analysed executor.
#[derive(Debug, Clone, Serialize)]
pub struct ExecutorVerdict {
    /// Its node.
    pub node: String,
    /// Its name in the plan.
    pub name: String,
    /// Its members.
    pub members: Vec<String>,
    /// Period.
    pub period_us: f64,
    /// Priority.
    pub priority: u8,
    /// Worst-case execution per cycle (`None`: a member has no budget nor measurement).
    pub wcet_us: Option<f64>,
    /// `budget`, `measured` or `budget+measured`.
    pub wcet_from: String,
    /// Relative deadline.
    pub deadline_us: f64,
    /// Worst-case response time (`None`: not computable, or beyond the deadline).
    pub response_us: Option<f64>,
    /// `Some(true)`: meets its deadline; `Some(false)`: may miss it; `None`: not analysed.
    pub schedulable: Option<bool>,
    /// Why not analysed, or why unschedulable.
    pub note: Option<String>,
}

/// One core.
#[derive(Debug, Clone, Serialize)]
pub struct CoreVerdict {
    /// The core.
    pub core: usize,
    /// Realtime utilisation of the analysed executors (`Σ C/T`), when every one has a `C`.
    pub utilisation: Option<f64>,
    /// Its realtime executors, highest priority first.
    pub executors: Vec<ExecutorVerdict>,
}

/// The whole analysis.
#[derive(Debug, Clone, Serialize)]
pub struct Analysis {
    /// Cores with realtime executors.
    pub cores: Vec<CoreVerdict>,
    /// The realtime share RT throttling allows per core (`None`: throttling is off).
    pub rt_limit: Option<f64>,
    /// Executors left out of the analysis, and why.
    pub unanalysed: Vec<String>,
    /// Where measured execution times came from.
    pub wcet_source: Option<String>,
}

impl Analysis {
    /// Whether some executor may miss its deadline (or a core is over the RT share).
    pub fn unschedulable(&self) -> bool {
        self.cores
            .iter()
            .flat_map(|c| &c.executors)
            .any(|e| e.schedulable == Some(false))
    }

    /// The errors to report for `plan` (at the first member's execution settings), as
    /// `severity` (`Error` for check and run, `Warning` for `run --force`).
    pub fn diagnostics(&self, plan: &Plan, severity: Severity) -> Vec<Diagnostic> {
        let mut out = Vec::new();
        for e in self.cores.iter().flat_map(|c| &c.executors) {
            if e.schedulable != Some(false) {
                continue;
            }
            let Some(first) = e.members.first().and_then(|m| plan.component(m)) else {
                continue;
            };
            out.push(Diagnostic {
                severity,
                location: first
                    .origin
                    .at(first.origin.profile.as_ref())
                    .cloned()
                    .unwrap_or_else(|| profiles::Location::file(&plan.source)),
                element: "execution_semantics".into(),
                message: format!(
                    "executor {} of node {} ({}) is not schedulable: {} (see `opros check` for \
                     the analysis; `opros run --force` runs it anyway)",
                    e.name,
                    e.node,
                    e.members.join(", "),
                    e.note.as_deref().unwrap_or("it may miss its deadline")
                ),
            });
        }
        out
    }
}

/// The analysis of what a validated application runs on this host (`None` for a profile that
/// is not an application or composite), on the cores this process may use.
pub fn of_validated(v: &crate::validate::Validated, wcet: &Wcet) -> Option<Analysis> {
    let plan = v.outcome.plan.as_ref()?;
    let placement = v.placement.as_ref()?;
    Some(analyse(
        plan,
        &placement.local,
        wcet,
        &rt_executor::os::allowed_cores(),
        rt_limit(),
    ))
}

/// The share of each core that RT throttling leaves to realtime threads, if it is on.
pub fn rt_limit() -> Option<f64> {
    let read = |f: &str| -> Option<i64> {
        std::fs::read_to_string(format!("/proc/sys/kernel/{f}"))
            .ok()?
            .trim()
            .parse()
            .ok()
    };
    let runtime = read("sched_rt_runtime_us")?;
    let period = read("sched_rt_period_us")?;
    (runtime >= 0 && period > 0).then(|| runtime as f64 / period as f64)
}

/// An executor as the analysis sees it.
struct Task {
    node: String,
    name: String,
    members: Vec<String>,
    period: Duration,
    priority: u8,
    wcet: Option<Duration>,
    wcet_from: String,
    deadline: Duration,
    core: usize,
}

/// Analyses the nodes `local` (those this host runs) of `plan` on `cores` (the cores this
/// host lets the engines use), with RT throttling's share `rt_limit`.
pub fn analyse(
    plan: &Plan,
    local: &[profiles::NodePlan],
    wcet: &Wcet,
    cores: &[usize],
    rt_limit: Option<f64>,
) -> Analysis {
    let mut tasks = Vec::new();
    let mut unanalysed = Vec::new();
    let mut offset = 0usize;
    for node in local {
        let mut cursor = offset;
        offset += node.executors.len();
        for ex in &node.executors {
            let spec = ex
                .members
                .first()
                .and_then(|m| plan.component(m))
                .map(|c| c.execution);
            let (core_sel, periodic) = match spec {
                Some(ExecutionMode::Periodic(p)) => (p.core, Some(p)),
                Some(ExecutionMode::NonPeriodic { core, .. }) => (core, None),
                _ => (CoreSelection::Unpinned, None),
            };
            let core = match core_sel {
                CoreSelection::Pinned(c) => Some(c),
                CoreSelection::Unpinned => None,
                CoreSelection::Auto => {
                    let c = rt_executor::container::auto_core(cores, cursor);
                    cursor += 1;
                    c
                }
            };
            let label = format!("{}/{}", node.id(), ex.name);
            let Some(p) = periodic else {
                unanalysed.push(format!(
                    "{label}: non-periodic (a thread that may run at any time)"
                ));
                continue;
            };
            if p.policy == SchedPolicy::Other {
                continue;
            }
            let Some(core) = core else {
                unanalysed.push(format!("{label}: not pinned to a core"));
                continue;
            };
            let mut total = Duration::ZERO;
            let mut known = true;
            let (mut from_budget, mut from_measure) = (false, false);
            let mut deadline = p.period;
            for m in &ex.members {
                let Some(c) = plan.component(m) else { continue };
                let ExecutionMode::Periodic(mp) = c.execution else {
                    continue;
                };
                deadline = deadline.min(mp.deadline.unwrap_or(mp.period));
                if let Some(t) = wcet.measured.get(m) {
                    total += *t;
                    from_measure = true;
                } else if let Some(b) = mp.budget {
                    total += b;
                    from_budget = true;
                } else {
                    known = false;
                }
            }
            let wcet_from = match (from_budget, from_measure) {
                (true, true) => "budget+measured",
                (false, true) => "measured",
                _ => "budget",
            };
            tasks.push(Task {
                node: node.id().to_string(),
                name: ex.name.clone(),
                members: ex.members.clone(),
                period: p.period,
                priority: p.priority,
                wcet: known.then_some(total),
                wcet_from: wcet_from.into(),
                deadline,
                core,
            });
        }
    }
    let mut by_core: BTreeMap<usize, Vec<&Task>> = BTreeMap::new();
    for t in &tasks {
        by_core.entry(t.core).or_default().push(t);
    }
    let cores = by_core
        .into_iter()
        .map(|(core, mut ts)| {
            ts.sort_by_key(|t| std::cmp::Reverse(t.priority));
            core_verdict(core, &ts, rt_limit)
        })
        .collect();
    Analysis {
        cores,
        rt_limit,
        unanalysed,
        wcet_source: wcet.source.clone(),
    }
}

fn core_verdict(core: usize, ts: &[&Task], rt_limit: Option<f64>) -> CoreVerdict {
    let utilisation: Option<f64> = ts
        .iter()
        .map(|t| t.wcet.map(|c| c.as_secs_f64() / t.period.as_secs_f64()))
        .sum();
    let throttled = matches!((utilisation, rt_limit), (Some(u), Some(l)) if u > l);
    let executors = ts
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let others: Vec<&Task> = ts
                .iter()
                .enumerate()
                .filter(|&(j, o)| j != i && o.priority >= t.priority)
                .map(|(_, o)| *o)
                .collect();
            let (response, schedulable, note) = match t.wcet {
                None => (
                    None,
                    None,
                    Some("a member has no budget (and no measurement)".into()),
                ),
                Some(_) if others.iter().any(|o| o.wcet.is_none()) => (
                    None,
                    None,
                    Some(
                        "an executor of equal or higher priority on its core has no budget".into(),
                    ),
                ),
                Some(c) => match response_time(c, t.deadline, &others) {
                    Some(r) if throttled => (
                        Some(r),
                        Some(false),
                        Some(format!(
                            "core {core} needs {:.0} % realtime time, more than RT throttling \
                             allows ({:.0} %)",
                            100.0 * utilisation.unwrap_or(0.0),
                            100.0 * rt_limit.unwrap_or(1.0)
                        )),
                    ),
                    Some(r) => (Some(r), Some(true), None),
                    None => (
                        None,
                        Some(false),
                        Some(format!(
                            "its worst-case response exceeds its deadline of {} on core {core}",
                            fmt_us(t.deadline.as_secs_f64() * 1e6)
                        )),
                    ),
                },
            };
            ExecutorVerdict {
                node: t.node.clone(),
                name: t.name.clone(),
                members: t.members.clone(),
                period_us: t.period.as_secs_f64() * 1e6,
                priority: t.priority,
                wcet_us: t.wcet.map(|c| c.as_secs_f64() * 1e6),
                wcet_from: t.wcet_from.clone(),
                deadline_us: t.deadline.as_secs_f64() * 1e6,
                response_us: response.map(|r| r.as_secs_f64() * 1e6),
                schedulable,
                note,
            }
        })
        .collect();
    CoreVerdict {
        core,
        utilisation,
        executors,
    }
}

/// The worst-case response time of a task of execution `c` and deadline `d` under the
/// interference of `others`; `None` when it exceeds `d`.
fn response_time(c: Duration, d: Duration, others: &[&Task]) -> Option<Duration> {
    let c_ns = c.as_nanos();
    let d_ns = d.as_nanos();
    let mut r = c_ns;
    loop {
        let interference: u128 = others
            .iter()
            .map(|o| {
                let t = o.period.as_nanos().max(1);
                r.div_ceil(t) * o.wcet.map(|w| w.as_nanos()).unwrap_or(0)
            })
            .sum();
        let next = c_ns + interference;
        if next > d_ns {
            return None;
        }
        if next == r {
            return Some(Duration::from_nanos(r as u64));
        }
        r = next;
    }
}

fn fmt_us(us: f64) -> String {
    if us >= 1000.0 {
        format!("{:.3} ms", us / 1000.0)
    } else {
        format!("{us:.1} µs")
    }
}

impl std::fmt::Display for Analysis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let limit = self
            .rt_limit
            .map(|l| format!("RT throttling allows {:.0} % per core", 100.0 * l))
            .unwrap_or_else(|| "RT throttling is off".into());
        writeln!(
            f,
            "schedulability (fixed-priority response-time analysis; {limit}):"
        )?;
        if let Some(src) = &self.wcet_source {
            writeln!(
                f,
                "  execution times measured in {src} (largest seen, not a proven bound)"
            )?;
        }
        if self.cores.is_empty() {
            writeln!(f, "  no pinned realtime periodic executor on this host")?;
        }
        for c in &self.cores {
            let u = c
                .utilisation
                .map(|u| format!("{:.1} %", 100.0 * u))
                .unwrap_or_else(|| "unknown".into());
            writeln!(f, "  core {}: realtime utilisation {u}", c.core)?;
            for e in &c.executors {
                let verdict = match e.schedulable {
                    Some(true) => "ok",
                    Some(false) => "NOT SCHEDULABLE",
                    None => "not analysed",
                };
                let r = e.response_us.map(fmt_us).unwrap_or_else(|| "-".into());
                let c_ = e
                    .wcet_us
                    .map(|w| format!("{} ({})", fmt_us(w), e.wcet_from))
                    .unwrap_or_else(|| "unknown".into());
                write!(
                    f,
                    "    {}/{} prio {} period {}: C {c_}, worst response {r}, deadline {}: {verdict}",
                    e.node,
                    e.name,
                    e.priority,
                    fmt_us(e.period_us),
                    fmt_us(e.deadline_us)
                )?;
                if let Some(n) = &e.note {
                    write!(f, " ({n})")?;
                }
                writeln!(f)?;
            }
        }
        for u in &self.unanalysed {
            writeln!(f, "  not analysed: {u}")?;
        }
        write!(
            f,
            "  (not in the model: the port service thread, other processes' realtime threads, \
             the kernel's latency)"
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task(name: &str, period_ms: u64, prio: u8, c_us: Option<u64>) -> Task {
        Task {
            node: "n".into(),
            name: name.into(),
            members: vec![name.into()],
            period: Duration::from_millis(period_ms),
            priority: prio,
            wcet: c_us.map(Duration::from_micros),
            wcet_from: "budget".into(),
            deadline: Duration::from_millis(period_ms),
            core: 0,
        }
    }

    #[test]
    fn the_response_time_recurrence_gives_the_textbook_results() {
        // Three tasks (T, C) = (7, 3), (12, 3), (20, 5) ms, rate-monotonic priorities: the
        // classic example's response times are 3, 6 and 20 ms.
        let a = task("a", 7, 30, Some(3000));
        let b = task("b", 12, 20, Some(3000));
        let c = task("c", 20, 10, Some(5000));
        let v = core_verdict(0, &[&a, &b, &c], None);
        let r: Vec<Option<f64>> = v.executors.iter().map(|e| e.response_us).collect();
        assert_eq!(r, vec![Some(3000.0), Some(6000.0), Some(20000.0)]);
        assert!(v.executors.iter().all(|e| e.schedulable == Some(true)));
        // One more millisecond for the lowest: it misses.
        let c = task("c", 20, 10, Some(6000));
        let v = core_verdict(0, &[&a, &b, &c], None);
        assert_eq!(v.executors[2].schedulable, Some(false));
        assert_eq!(v.executors[2].response_us, None);
        assert_eq!(v.executors[0].schedulable, Some(true));
    }

    #[test]
    fn equal_priorities_interfere_and_throttling_caps_the_core() {
        let a = task("a", 10, 50, Some(4000));
        let b = task("b", 10, 50, Some(4000));
        let v = core_verdict(0, &[&a, &b], None);
        assert!(v.executors.iter().all(|e| e.response_us == Some(8000.0)));
        // 96 % of the core: schedulable by priorities, not under a 95 % RT share.
        let a = task("a", 10, 50, Some(4800));
        let b = task("b", 10, 40, Some(4800));
        let v = core_verdict(0, &[&a, &b], Some(0.95));
        assert_eq!(v.executors[1].schedulable, Some(false));
        assert!(
            v.executors[1]
                .note
                .as_deref()
                .unwrap()
                .contains("RT throttling")
        );
        let v = core_verdict(0, &[&a, &b], None);
        assert_eq!(v.executors[1].schedulable, Some(true));
    }

    #[test]
    fn an_unknown_execution_time_is_never_a_verdict() {
        let a = task("a", 10, 50, None);
        let b = task("b", 10, 40, Some(1000));
        let v = core_verdict(0, &[&a, &b], Some(0.95));
        assert_eq!(v.utilisation, None);
        assert!(v.executors.iter().all(|e| e.schedulable.is_none()));
    }
}
