//! The deadline monitor: detects a member past its deadline while it is still running, and
//! applies its overrun policy.
//!
//! # Detection
//!
//! One monitor thread per container, at a `SCHED_FIFO` priority one above the highest executor
//! priority (capped at 99), unpinned. It does not poll at a fixed rate: for every periodic
//! executor it computes the next instant at which a member could be late — the release of the
//! cycle in progress (or of the next one) plus the smallest deadline among the executor's
//! members — and sleeps until the earliest such instant over all executors
//! (`clock_nanosleep TIMER_ABSTIME`). At that instant, if the executor is still inside a callback
//! of member X of that cycle and `now ≥ release + deadline(X)`, X has overrun. Detection latency is
//! therefore the monitor's own wakeup latency, far below one period.
//!
//! # Policies (per component, `PeriodicSpec::on_overrun`)
//!
//! * `migrate` (default): every other member of X's executor moves to a fresh executor of the same
//!   period, priority and policy, on the same release timeline (t0 + k·period), pinned to a free
//!   core where one exists. The new executor first completes, late, the cycle X interrupted (only
//!   the callbacks each member has not yet run for it: handoff rule 5), then continues on the grid.
//!   X stays on its executor and may finish.
//!   - No free core: the new executor goes to the allowed core with the fewest executors other than
//!     X's; if X's core is the only one, it shares X's core.
//!   - Under `migrate` and `stop`, the offender's executor is demoted to priority 1 of its policy
//!     until the overrunning cycle ends (the executor then restores its own priority), so that
//!     while it overruns it cannot delay any well-behaved realtime thread on its core: the moved
//!     members, other executors, the port service thread. Every event records whether it demoted.
//!   - A reformed offender does **not** rejoin: merging it back would expose its former peers to its
//!     next overrun, and its own executor keeps its period for it. Its executor stays as it is.
//!   - An offender alone on its executor overruns with nothing to move: the event is recorded as
//!     `alone`.
//! * `stop`: X is moved to Error as soon as its callback returns.
//! * `ignore`: the overrun is counted and recorded, nothing else.
//!
//! Every detection is an [`OverrunEvent`] in the report and one log line.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::executor::{self, ExecutorConfig, ExecutorHandle, ExecutorShared, Member};

use crate::handoff::OwnerId;
use crate::realtime::{self, ThreadRtRequest};
use crate::slot::Slot;
use crate::spec::{MigrationPolicy, SchedPolicy};
use crate::stats;
use crate::time::{MonoTime, nanos};

/// What the monitor did about one overrun.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "action", rename_all = "snake_case")]
pub enum OverrunAction {
    /// The other members moved to a fresh executor.
    Migrated {
        /// The members that moved.
        moved: Vec<String>,
        /// Executor they moved to.
        to_executor: String,
        /// Core of the offender's executor.
        from_core: Option<usize>,
        /// Core of the new executor.
        to_core: Option<usize>,
        /// Whether the offender's executor was demoted to priority 1 until its cycle ended.
        demoted_offender: bool,
    },
    /// The offender alone on its executor: nothing to move.
    Alone,
    /// `stop` policy: the offender goes to Error when its callback returns.
    Stopped,
    /// `ignore` policy: counted only.
    Ignored,
}

/// One overrun detected while the offender was running.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OverrunEvent {
    /// Detection time (CLOCK_MONOTONIC ns).
    pub detected_at_ns: u64,
    /// The offender's deadline that passed (ns).
    pub deadline_ns: u64,
    /// Deadline → detection (µs).
    pub detection_latency_us: f64,
    /// The executor the offender was on.
    pub executor: String,
    /// The offender.
    pub offender: String,
    /// The cycle it overran.
    pub cycle: u64,
    /// What was done.
    #[serde(flatten)]
    pub action: OverrunAction,
}

/// Executors, events and ids shared by the container and the monitor.
pub(crate) struct Registry {
    pub(crate) executors: Mutex<Vec<ExecutorHandle>>,
    pub(crate) generation: AtomicU64,
    pub(crate) events: Mutex<Vec<OverrunEvent>>,
    pub(crate) next_owner: AtomicU32,
    pub(crate) successors: AtomicU64,
    /// The cores executors may use.
    pub(crate) cores: Mutex<Vec<usize>>,
    /// Parked threads ready to become executors (see [`executor::Standby`]).
    pub(crate) standby: Mutex<Vec<executor::Standby>>,
    /// How many standbys to keep.
    pub(crate) standby_target: AtomicU64,
    /// The thread that spawns standbys (off every realtime path).
    pub(crate) janitor: Mutex<Option<JoinHandle<()>>>,
    /// Ends the standbys and the janitor.
    pub(crate) shutdown: Arc<AtomicBool>,
    pub(crate) prefault_stack: AtomicU64,
}

impl Registry {
    pub(crate) fn new() -> Self {
        Registry {
            executors: Mutex::new(Vec::new()),
            generation: AtomicU64::new(0),
            events: Mutex::new(Vec::new()),
            next_owner: AtomicU32::new(1),
            successors: AtomicU64::new(0),
            cores: Mutex::new(crate::os::allowed_cores()),
            standby: Mutex::new(Vec::new()),
            standby_target: AtomicU64::new(0),
            janitor: Mutex::new(None),
            shutdown: Arc::new(AtomicBool::new(false)),
            prefault_stack: AtomicU64::new(0),
        }
    }

    /// Starts the janitor, which keeps `target` standby threads ready.
    pub(crate) fn start_standbys(self: &Arc<Self>, target: usize, prefault_stack: usize) {
        self.standby_target.store(target as u64, Ordering::Release);
        self.prefault_stack
            .store(prefault_stack as u64, Ordering::Release);
        let weak = Arc::downgrade(self);
        let stop = self.shutdown.clone();
        let janitor = std::thread::Builder::new()
            .name("standby-spawn".into())
            .spawn(move || {
                while !stop.load(Ordering::Acquire) {
                    let Some(reg) = weak.upgrade() else {
                        return;
                    };
                    while lock(&reg.standby).len()
                        < reg.standby_target.load(Ordering::Acquire) as usize
                        && !stop.load(Ordering::Acquire)
                    {
                        let prefault = reg.prefault_stack.load(Ordering::Acquire) as usize;
                        match executor::Standby::spawn(prefault, stop.clone()) {
                            Ok(s) => lock(&reg.standby).push(s),
                            Err(e) => {
                                tracing::error!("cannot spawn a standby executor thread: {e}");
                                break;
                            }
                        }
                    }
                    drop(reg);
                    std::thread::park_timeout(Duration::from_millis(200));
                }
            });
        match janitor {
            Ok(j) => *lock(&self.janitor) = Some(j),
            Err(e) => tracing::error!("cannot spawn the standby spawner: {e}"),
        }
    }

    /// Wakes the janitor to spawn a standby for one just taken.
    pub(crate) fn replenish(&self) {
        if let Some(j) = lock(&self.janitor).as_ref() {
            j.thread().unpark();
        }
    }

    /// Ends the janitor and every unused standby.
    pub(crate) fn shutdown_standbys(&self) {
        self.shutdown.store(true, Ordering::Release);
        if let Some(j) = lock(&self.janitor).take() {
            j.thread().unpark();
            let _ = j.join();
        }
        let standbys: Vec<executor::Standby> = lock(&self.standby).drain(..).collect();
        for s in standbys {
            s.dismiss();
        }
    }

    pub(crate) fn next_id(&self) -> OwnerId {
        self.next_owner.fetch_add(1, Ordering::Relaxed)
    }

    pub(crate) fn add_executor(&self, h: ExecutorHandle) {
        lock(&self.executors).push(h);
        self.generation.fetch_add(1, Ordering::Release);
    }

    pub(crate) fn shared_executors(&self) -> Vec<Arc<ExecutorShared>> {
        lock(&self.executors)
            .iter()
            .map(|h| h.shared.clone())
            .collect()
    }
}

pub(crate) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    match m.lock() {
        Ok(g) => g,
        Err(p) => p.into_inner(),
    }
}

/// The running monitor thread.
pub(crate) struct MonitorHandle {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl MonitorHandle {
    pub(crate) fn stop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Spawns the monitor.
pub(crate) fn spawn(
    registry: Arc<Registry>,
    slots: Vec<Arc<Slot>>,
    policy: SchedPolicy,
    priority: u8,
    prefault_stack: usize,
) -> std::io::Result<MonitorHandle> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let thread = std::thread::Builder::new()
        .name("deadline-mon".into())
        .stack_size(executor::EXECUTOR_STACK_SIZE)
        .spawn(move || {
            let _ = realtime::apply_to_current_thread(&ThreadRtRequest {
                policy,
                priority,
                core: None,
                prefault_stack: 64 * 1024,
            });
            Monitor {
                registry,
                slots,
                stop: s,
                prefault_stack,
                handled: HashMap::new(),
            }
            .run()
        })?;
    Ok(MonitorHandle {
        stop,
        thread: Some(thread),
    })
}

struct Monitor {
    registry: Arc<Registry>,
    slots: Vec<Arc<Slot>>,
    stop: Arc<AtomicBool>,
    prefault_stack: usize,
    /// Executor id → last cycle whose overrun was handled.
    handled: HashMap<OwnerId, u64>,
}

/// The monitor never sleeps longer than this (it notices new executors and stop requests).
const MAX_SLEEP: Duration = Duration::from_millis(20);
/// Nor shorter than this when something is imminent, so that it never spins.
const MIN_STEP: Duration = Duration::from_micros(20);

impl Monitor {
    fn deadline_of(&self, slot: &Slot) -> Duration {
        slot.periodic_spec()
            .map(|p| p.deadline())
            .unwrap_or(Duration::MAX)
    }

    /// Smallest deadline among the members an executor owns now.
    fn min_deadline(&self, e: &ExecutorShared) -> Option<Duration> {
        self.slots
            .iter()
            .filter(|s| s.owner() == e.id)
            .map(|s| self.deadline_of(s))
            .min()
    }

    fn run(mut self) {
        let mut seen = u64::MAX;
        let mut execs: Vec<Arc<ExecutorShared>> = Vec::new();
        while !self.stop.load(Ordering::Acquire) {
            let generation = self.registry.generation.load(Ordering::Acquire);
            if generation != seen {
                execs = self
                    .registry
                    .shared_executors()
                    .into_iter()
                    .filter(|e| !e.config.period.is_zero())
                    .collect();
                seen = generation;
            }
            let now = MonoTime::now();
            let mut wake = now + MAX_SLEEP;
            for e in &execs {
                if !e.running.load(Ordering::Acquire) {
                    continue;
                }
                let Some(dmin) = self.min_deadline(e) else {
                    continue;
                };
                let period_ns = nanos(e.config.period).max(1);
                let candidate = if e.in_cycle.load(Ordering::Acquire) {
                    let k = e.current_cycle.load(Ordering::Acquire);
                    let release = MonoTime::from_nanos(e.current_release.load(Ordering::Acquire));
                    let inside = e.current_member.load(Ordering::Acquire) as usize;
                    let already = self.handled.get(&e.id) == Some(&k);
                    match self.slots.get(inside.wrapping_sub(1)) {
                        Some(x) if inside != 0 && !already => {
                            let deadline = release + self.deadline_of(x);
                            if now >= deadline {
                                self.handled.insert(e.id, k);
                                let x = x.clone();
                                self.on_overrun(e, &x, k, deadline, now);
                                now + e.config.period
                            } else {
                                deadline
                            }
                        }
                        // Handled and still stuck: look again in a period (it is demoted).
                        _ if already => now + e.config.period,
                        _ => release + dmin,
                    }
                } else {
                    let k = e.next_cycle.load(Ordering::Acquire);
                    MonoTime::from_nanos(e.t0().as_nanos() + k * period_ns) + dmin
                };
                let candidate = if candidate <= now {
                    now + MIN_STEP
                } else {
                    candidate
                };
                if candidate < wake {
                    wake = candidate;
                }
            }
            crate::os::sleep_until_ns(wake.as_nanos());
        }
    }

    fn record(&self, event: OverrunEvent) {
        match &event.action {
            OverrunAction::Migrated {
                moved, to_executor, ..
            } => tracing::warn!(
                "deadline overrun: '{}' on '{}' (cycle {}), detected {:.1} µs after its deadline; \
                 moved {} to '{}'",
                event.offender,
                event.executor,
                event.cycle,
                event.detection_latency_us,
                moved.join(", "),
                to_executor
            ),
            other => tracing::warn!(
                "deadline overrun: '{}' on '{}' (cycle {}), detected {:.1} µs after its deadline; {:?}",
                event.offender,
                event.executor,
                event.cycle,
                event.detection_latency_us,
                other
            ),
        }
        lock(&self.registry.events).push(event);
    }

    fn on_overrun(
        &mut self,
        e: &ExecutorShared,
        x: &Arc<Slot>,
        k: u64,
        deadline: MonoTime,
        now: MonoTime,
    ) {
        stats::bump(&x.counters.overruns);
        let policy = x
            .periodic_spec()
            .map_or(MigrationPolicy::Ignore, |p| p.on_overrun);
        let mut event = OverrunEvent {
            detected_at_ns: now.as_nanos(),
            deadline_ns: deadline.as_nanos(),
            detection_latency_us: now.saturating_since(deadline).as_nanos() as f64 / 1e3,
            executor: e.config.name.clone(),
            offender: x.name.to_string(),
            cycle: k,
            action: OverrunAction::Ignored,
        };
        match policy {
            MigrationPolicy::Ignore => {}
            MigrationPolicy::Stop => {
                x.overrun_stop.store(true, Ordering::Release);
                self.demote(e);
                event.action = OverrunAction::Stopped;
            }
            MigrationPolicy::Migrate => {
                event.action = self.migrate(e, x, k);
                let demoted = self.demote(e);
                if let OverrunAction::Migrated {
                    demoted_offender, ..
                } = &mut event.action
                {
                    *demoted_offender = demoted;
                }
            }
        }
        self.record(event);
    }

    fn migrate(&mut self, e: &ExecutorShared, x: &Arc<Slot>, k: u64) -> OverrunAction {
        let others: Vec<Arc<Slot>> = self
            .slots
            .iter()
            .filter(|s| s.owner() == e.id && !Arc::ptr_eq(s, x))
            .cloned()
            .collect();
        if others.is_empty() {
            return OverrunAction::Alone;
        }
        let to_core = choose_core(&self.registry, e);
        match move_to_successor(&self.registry, e, others, to_core, k, self.prefault_stack) {
            Ok(s) => OverrunAction::Migrated {
                moved: s.moved,
                to_executor: s.name,
                from_core: e.config.core,
                to_core,
                demoted_offender: false,
            },
            Err(err) => {
                tracing::error!("cannot spawn an executor for the migration: {err}");
                OverrunAction::Alone
            }
        }
    }

    /// Demotes an overrunning executor to the lowest priority of its policy until the end of the
    /// overrunning cycle, so that it cannot delay any well-behaved realtime thread meanwhile (the
    /// executor restores its priority itself when the cycle ends).
    fn demote(&self, e: &ExecutorShared) -> bool {
        if e.config.policy == SchedPolicy::Other || e.config.priority <= 1 {
            return false;
        }
        let Some(tid) = lock(&e.obtained).as_ref().map(|o| o.tid) else {
            return false;
        };
        let ok = crate::os::set_thread_scheduler(tid, e.config.policy, 1).is_ok();
        if ok {
            e.demoted.store(true, Ordering::Release);
        }
        ok
    }
}

/// The core for a successor of `e`: a free core first (highest-numbered, as the container
/// spreads), then the least loaded allowed core other than `e`'s, then `e`'s own. `None` if `e` is
/// not pinned.
pub(crate) fn choose_core(registry: &Registry, e: &ExecutorShared) -> Option<usize> {
    let from = e.config.core?;
    let allowed = lock(&registry.cores).clone();
    let mut load: HashMap<usize, usize> = allowed.iter().map(|&c| (c, 0)).collect();
    for other in registry.shared_executors() {
        if other.alive.load(Ordering::Acquire)
            && let Some(c) = other.config.core
        {
            *load.entry(c).or_default() += 1;
        }
    }
    allowed
        .iter()
        .rev()
        .copied()
        .filter(|&c| c != from)
        .min_by_key(|c| load.get(c).copied().unwrap_or(0))
        .or(Some(from))
}

/// A successor executor that took members over.
pub(crate) struct Successor {
    pub(crate) name: String,
    pub(crate) moved: Vec<String>,
}

/// Moves `members` from executor `e` to a fresh executor of the same period, priority and policy
/// on `core`, on the same release timeline, starting with cycle `first_cycle` (a cycle already
/// begun is completed: each member runs only the callbacks it has not run for it).
pub(crate) fn move_to_successor(
    registry: &Registry,
    e: &ExecutorShared,
    members: Vec<Arc<Slot>>,
    core: Option<usize>,
    first_cycle: u64,
    prefault_stack: usize,
) -> std::io::Result<Successor> {
    let id = registry.next_id();
    let n = registry.successors.fetch_add(1, Ordering::Relaxed) + 1;
    let base = e.config.name.split(".m").next().unwrap_or(&e.config.name);
    let config = ExecutorConfig {
        name: format!("{base}.m{n}"),
        period: e.config.period,
        policy: e.config.policy,
        priority: e.config.priority,
        core,
        prefault_stack,
    };
    let mut moved = Vec::new();
    let mut list = Vec::new();
    for s in members {
        // Handoff rule 4: the owner changes even if the member is busy elsewhere; the old
        // executor's next claim fails and drops it.
        if s.move_owner(e.id, id) {
            let (deadline, budget) = s
                .periodic_spec()
                .map_or((e.config.period, None), |p| (p.deadline(), p.budget));
            moved.push(s.name.to_string());
            list.push(Member::new(s, deadline, budget));
        }
    }
    let name = config.name.clone();
    let standby = lock(&registry.standby).pop();
    let h = match standby {
        Some(mut s) => {
            let hist = s.hist.take().unwrap_or_else(crate::stats::channel);
            let job = executor::PeriodicJob::with_histograms(
                id,
                config,
                list,
                Some(e.t0()),
                first_cycle,
                hist,
            );
            s.start(job)
        }
        None => executor::spawn_periodic(executor::PeriodicJob::new(
            id,
            config,
            list,
            Some(e.t0()),
            first_cycle,
        ))?,
    };
    registry.add_executor(h);
    registry.replenish();
    Ok(Successor { name, moved })
}
