//! The deadline monitor: detects a member past its deadline while it is still running by its own
//! execution, tells a host stall apart, and applies its overrun policy.
//!
//! # Detection
//!
//! One monitor thread per container, at a `SCHED_FIFO` priority one above the highest executor
//! priority (capped at 99), unpinned. It does not poll at a fixed rate: for every periodic
//! executor it computes the next instant at which a member could be late — the release of the
//! cycle in progress (or of the next one) plus the member's deadline — and sleeps until the
//! earliest such instant over all executors (`clock_nanosleep TIMER_ABSTIME`). Each look reads
//! the executor's cycle state as one snapshot (cycle, release, wakeup, member inside, callback
//! start: a seqlock written by the executor thread), so a member is never judged against the
//! release of another cycle.
//!
//! # Overrun or host stall: the rule
//!
//! An overrun is the member's **own execution**. Besides the wall clock the monitor reads the
//! executor thread's CPU-time clock (`pthread_getcpuclockid`, readable from the monitor thread;
//! the executor reads its own once per cycle, at its wakeup). When a deadline `release + D` of
//! member X has passed and the cycle is not done:
//!
//! * X, inside its callback since `s`, **overruns** when its own CPU time in that callback is at
//!   least its budget `B` (the declared `budget`, else `D`), or is at least `D/2` and X had the
//!   CPU for at least 3/4 of the time since `s`. X's own CPU time is bounded from below, never
//!   guessed: what the thread used since its wakeup minus the wall time of the cycle's earlier
//!   callbacks. While neither holds the monitor looks again at the earliest instant one could
//!   (CPU time grows at most as fast as the wall clock), at most a quarter period apart.
//! * Otherwise, if the executor thread was **off the CPU** for more than a quarter of the time
//!   since the release — it slept past its release, or was preempted or descheduled during the
//!   cycle — it is a **host stall**: counted and timed for the executor (`host_stalls`,
//!   `host_stall_total_us`, `host_stall_max_us` in its report; one stall per cycle, its time the
//!   longest off-CPU time seen in that cycle), never a migration, never blamed on a member.
//! * Otherwise the cycle is late because of its own earlier members, none of which has overrun
//!   yet: nothing is recorded (the executor counts the deadline misses).
//!
//! Limits:
//! * A member that blocks inside its callback (a sleep, a lock, I/O) is off the CPU: past its
//!   deadline that is a host stall of its executor, not an overrun. So is a cycle waiting for a
//!   member another thread holds (an event handler running long).
//! * CPU time is what the kernel accounts to the thread: time stolen by a hypervisor counts only
//!   where the guest kernel accounts steal time apart; interrupt handling may be charged to the
//!   thread it interrupted.
//! * A stall is seen only while it lasts and while the monitor runs: a stall of the whole host
//!   that ends before the monitor looks, or one that ends within a member's slack, is not counted.
//! * Without a CPU-time clock (refused by the system; logged once per executor) the monitor
//!   falls back to the wall clock: the member inside its callback at its deadline overran.
//!
//! Detection latency of a spinning member is the monitor's own wakeup latency after the instant
//! the rule holds (at its deadline when it ran from the start of the cycle), far below one
//! period. Reading another thread's CPU clock is a system call; the monitor makes it only once a
//! deadline has passed, the executor once per cycle.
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

use crate::executor::{
    self, CycleSnapshot, ExecutorConfig, ExecutorHandle, ExecutorShared, Member,
};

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
    /// Parked threads ready to become executors (see [`crate::standby::Standby`]).
    pub(crate) standby: Mutex<Vec<crate::standby::Standby>>,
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
                        match crate::standby::Standby::spawn(prefault, stop.clone()) {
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
        let standbys: Vec<crate::standby::Standby> = lock(&self.standby).drain(..).collect();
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
                stalls: HashMap::new(),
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
    /// Executor id → (cycle, off-CPU ns already counted) of its latest host stall.
    stalls: HashMap<OwnerId, (u64, u64)>,
}

/// The monitor never sleeps longer than this (it notices new executors and stop requests).
const MAX_SLEEP: Duration = Duration::from_millis(20);
/// Nor shorter than this when something is imminent, so that it never spins.
const MIN_STEP: Duration = Duration::from_micros(20);

/// "Most of the time": a thread that had the CPU for at least 3/4 of an interval ran through it.
const SHARE_NUM: u64 = 3;
const SHARE_DEN: u64 = 4;

/// What one look at an executor found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    /// Nothing due before this instant.
    Until(MonoTime),
    /// The member inside its callback overran by its own execution.
    Overrun,
    /// A deadline passed while the thread did not get the CPU: off-CPU for this many ns since
    /// the release. Look again at the instant given.
    Stall(u64, MonoTime),
}

/// The executor thread's CPU time, as the monitor reads it: `(now, at the cycle's wakeup)`.
type Cpu = Option<(u64, u64)>;

/// Judges one snapshot of executor `e` at `now` (pure: the rule of the module doc).
/// `member` gives (deadline, CPU budget) of the member of slot index + 1 `snap.member`.
fn judge(
    snap: &CycleSnapshot,
    now: MonoTime,
    period: Duration,
    dmin: Duration,
    member: Option<(Duration, Duration)>,
    cpu: Cpu,
) -> Verdict {
    let now_ns = now.as_nanos();
    let release = snap.release_ns;
    let recheck = |need_ns: u64| {
        now + Duration::from_nanos(need_ns).clamp(MIN_STEP, (period / 4).max(MIN_STEP))
    };
    if release == 0 {
        // Not scheduled a cycle yet.
        return Verdict::Until(now + (period / 2).clamp(MIN_STEP, MAX_SLEEP));
    }
    if !snap.in_cycle {
        let due = MonoTime::from_nanos(release) + dmin;
        if now < due {
            return Verdict::Until(due);
        }
        if !snap.slept {
            // Between a cycle's end and the next (late) one: nothing asleep, nothing inside.
            return Verdict::Until(now + MIN_STEP);
        }
        // Asleep past a deadline of a cycle it should have woken for: it did not get the CPU.
        return Verdict::Stall(now_ns.saturating_sub(release), recheck(nanos(period) / 4));
    }
    let (deadline, budget) = member.unwrap_or((dmin, Duration::MAX));
    let due = MonoTime::from_nanos(release) + deadline;
    if now < due {
        return Verdict::Until(due);
    }
    let Some((cpu_now, cpu_wake)) = cpu else {
        // No CPU clock: wall time only, the member inside at its deadline overran.
        return if snap.member != 0 {
            Verdict::Overrun
        } else {
            Verdict::Until(now + MIN_STEP)
        };
    };
    let wake = snap.wake_ns;
    let used = cpu_now.saturating_sub(cpu_wake);
    // When to look again if nothing is decided: when the member inside could reach its
    // threshold (its CPU time grows at most as fast as the wall clock), at most a quarter period.
    let mut need = nanos(period) / 4;
    if snap.member != 0 {
        // The member's own CPU time in this callback, at least: what the thread used since its
        // wakeup minus what the earlier callbacks of the cycle can have used (at most their wall
        // time).
        let start = snap.callback_start_ns;
        let own = used.saturating_sub(start.saturating_sub(wake));
        let inside = now_ns.saturating_sub(start);
        let (b, d) = (nanos(budget), nanos(deadline));
        if own >= b || (own >= d / 2 && own * SHARE_DEN >= inside * SHARE_NUM) {
            return Verdict::Overrun;
        }
        let threshold = if own >= d / 2 { b } else { b.min(d / 2) };
        need = need.min(threshold - own);
    }
    let since_release = now_ns.saturating_sub(release);
    let late_wake = if snap.slept {
        wake.saturating_sub(release)
    } else {
        0
    };
    let off = late_wake + now_ns.saturating_sub(wake).saturating_sub(used);
    let at = recheck(need);
    if off * SHARE_DEN > since_release * (SHARE_DEN - SHARE_NUM) {
        Verdict::Stall(off, at)
    } else {
        Verdict::Until(at)
    }
}

impl Monitor {
    fn deadline_of(&self, slot: &Slot) -> Duration {
        slot.periodic_spec()
            .map(|p| p.deadline())
            .unwrap_or(Duration::MAX)
    }

    /// (deadline, CPU budget) of a member: the budget is the declared one, else the deadline.
    fn contract_of(&self, slot: &Slot) -> (Duration, Duration) {
        slot.periodic_spec()
            .map_or((Duration::MAX, Duration::MAX), |p| {
                (p.deadline(), p.budget.unwrap_or(p.deadline()))
            })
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
                let candidate = self.look_at(e, dmin, now);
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

    /// Looks at one executor: handles an overrun or a host stall; returns when to look again.
    fn look_at(&mut self, e: &ExecutorShared, dmin: Duration, now: MonoTime) -> MonoTime {
        let Some(snap) = e.state.read() else {
            return now + MIN_STEP;
        };
        let k = snap.cycle;
        let inside = (snap.member as usize)
            .checked_sub(1)
            .and_then(|i| self.slots.get(i))
            .cloned();
        if snap.in_cycle && inside.is_some() && self.handled.get(&e.id) == Some(&k) {
            // Handled and still stuck: look again in a period (it is demoted).
            return now + e.config.period;
        }
        let contract = inside.as_deref().map(|x| self.contract_of(x));
        // The CPU clock is read only once a deadline has passed (one system call, on this thread).
        let due = MonoTime::from_nanos(snap.release_ns) + contract.map_or(dmin, |(d, _)| d);
        // Without a CPU clock (or its reading at the wakeup) `judge` falls back to the wall clock.
        let mut cpu = None;
        if snap.in_cycle
            && now >= due
            && let (Some(clock), Some(at_wake)) = (e.cpu_clock(), snap.wake_cpu_ns)
        {
            match clock.now_ns() {
                Some(c) => cpu = Some((c, at_wake)),
                // The thread has just ended.
                None => return now + MIN_STEP,
            }
        }
        match judge(&snap, now, e.config.period, dmin, contract, cpu) {
            Verdict::Until(t) => t,
            Verdict::Overrun => {
                let Some(x) = inside else {
                    return now + MIN_STEP;
                };
                self.handled.insert(e.id, k);
                let deadline = MonoTime::from_nanos(snap.release_ns) + self.deadline_of(&x);
                self.on_overrun(e, &x, k, deadline, now);
                now + e.config.period
            }
            Verdict::Stall(off, t) => {
                self.note_stall(e, k, off);
                t
            }
        }
    }

    /// Counts a host stall of executor `e` in cycle `k` (`off` ns without the CPU so far); a
    /// stall seen again in the same cycle only extends its time.
    fn note_stall(&mut self, e: &ExecutorShared, k: u64, off: u64) {
        let counted = match self.stalls.get(&e.id) {
            Some(&(cycle, counted)) if cycle == k => counted,
            _ => {
                e.host_stalls.fetch_add(1, Ordering::Relaxed);
                0
            }
        };
        if off > counted {
            e.host_stall_total_ns
                .fetch_add(off - counted, Ordering::Relaxed);
            e.host_stall_max_ns.fetch_max(off, Ordering::Relaxed);
            self.stalls.insert(e.id, (k, off));
        } else if counted == 0 {
            self.stalls.insert(e.id, (k, 0));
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
                event.action = self.migrate(e, x);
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

    fn migrate(&mut self, e: &ExecutorShared, x: &Arc<Slot>) -> OverrunAction {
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
        match move_to_successor(&self.registry, e, others, to_core, self.prefault_stack) {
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
/// on `core`, on the same release timeline, without a member losing or repeating a cycle the
/// others ran:
///
/// * while the members leave, `e` starts no new cycle (it waits at its next cycle start), so it
///   runs at most the cycle it is in, for the members not yet moved;
/// * once all are moved (`e` can then start no callback of theirs: handoff rule 1), each
///   member's `due_cycle` says which cycle it needs next; the successor starts with the earliest
///   and runs every cycle up to the latest before it skips late releases, each member running
///   only the callbacks it has not run for them (rule 5);
/// * it never starts before the cycle `e` ran or slept for when the move began (a member due
///   earlier lagged on `e` already, its callbacks skipped and counted there), nor, without a
///   member that has run since it started, after it.
pub(crate) fn move_to_successor(
    registry: &Registry,
    e: &ExecutorShared,
    members: Vec<Arc<Slot>>,
    core: Option<usize>,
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
        spin: e.config.spin,
    };
    // `e` starts no new cycle while members leave it (it waits at its next cycle start), so that
    // during the move it runs at most the cycle it is in and, if it began one just before this,
    // that one: what the catch-up below completes for the members moved before it ran them.
    e.moving.fetch_add(1, Ordering::SeqCst);
    // The cycle `e` runs or sleeps for before the moves (one snapshot, retried while `e` is
    // mid-write): a member that needs an earlier one lagged on `e` already (its callbacks were
    // skipped and counted there) and joins at this cycle, as it would have on `e`.
    let before = loop {
        if let Some(k) = e.cycle_to_take_over() {
            break k;
        }
        std::hint::spin_loop();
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
    let dues = list
        .iter()
        .filter(|m| m.slot.state() == crate::lifecycle::State::Active)
        .map(|m| m.slot.due_cycle.load(Ordering::Acquire))
        .filter(|&d| d != u64::MAX);
    // Moved members need cycles in [lo, hi]: `e` ran the one it was in (or had just begun) for
    // some of them and not for the others, and started no other (it waits while `moving`).
    let (first_cycle, catch_up_until) = match (dues.clone().min(), dues.max()) {
        (Some(lo), Some(hi)) => (lo.max(before), hi.max(before)),
        _ => (before, before),
    };
    e.moving.fetch_sub(1, Ordering::SeqCst);
    let name = config.name.clone();
    // The successor waits for its predecessor to leave a member's callback it is still in.
    let predecessor = registry
        .shared_executors()
        .into_iter()
        .find(|x| x.id == e.id);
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
            s.start(match predecessor {
                Some(p) => job.after(p, catch_up_until),
                None => job,
            })
        }
        None => {
            let job = executor::PeriodicJob::new(id, config, list, Some(e.t0()), first_cycle);
            executor::spawn_periodic(match predecessor {
                Some(p) => job.after(p, catch_up_until),
                None => job,
            })?
        }
    };
    registry.add_executor(h);
    registry.replenish();
    Ok(Successor { name, moved })
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const P: Duration = Duration::from_millis(2);

    /// A snapshot of cycle 7 released at 100 ms, woken at `wake`, member 1 inside since `start`.
    fn inside(wake: u64, start: u64) -> CycleSnapshot {
        CycleSnapshot {
            in_cycle: true,
            cycle: 7,
            release_ns: 100 * MS,
            slept: true,
            wake_ns: wake,
            wake_cpu_ns: Some(50 * MS),
            member: 1,
            callback_start_ns: start,
        }
    }

    fn at(ns: u64) -> MonoTime {
        MonoTime::from_nanos(ns)
    }

    fn contract() -> Option<(Duration, Duration)> {
        Some((P, P))
    }

    #[test]
    fn a_member_that_spun_through_its_deadline_overran() {
        let snap = inside(100 * MS + 10_000, 100 * MS + 20_000);
        // At its deadline it has used all but the first 20 µs of the window.
        let cpu = Some((50 * MS + 2 * MS - 20_000, 50 * MS));
        let v = judge(&snap, at(102 * MS), P, P, contract(), cpu);
        assert_eq!(v, Verdict::Overrun);
    }

    #[test]
    fn a_member_off_the_cpu_at_its_deadline_is_a_host_stall() {
        let snap = inside(100 * MS + 10_000, 100 * MS + 20_000);
        // 96 ms after its deadline, it had the CPU for 30 µs.
        let now = 198 * MS;
        let v = judge(
            &snap,
            at(now),
            P,
            P,
            contract(),
            Some((50 * MS + 30_000, 50 * MS)),
        );
        let Verdict::Stall(off, next) = v else {
            panic!("{v:?}");
        };
        assert_eq!(off, 10_000 + (now - 100 * MS - 10_000) - 30_000);
        assert!(next > at(now) && next <= at(now) + P / 4);
    }

    #[test]
    fn asleep_past_a_deadline_is_a_host_stall_and_running_late_is_not() {
        let mut snap = inside(0, 0);
        snap.in_cycle = false;
        snap.member = 0;
        let v = judge(&snap, at(103 * MS), P, P, None, None);
        assert!(
            matches!(v, Verdict::Stall(off, _) if off == 3 * MS),
            "{v:?}"
        );
        // The release had passed when the thread got there: a late cycle, not a stall.
        snap.slept = false;
        assert_eq!(
            judge(&snap, at(103 * MS), P, P, None, None),
            Verdict::Until(at(103 * MS) + MIN_STEP)
        );
        // Before the deadline: nothing to do until then.
        assert_eq!(
            judge(&snap, at(101 * MS), P, P, None, None),
            Verdict::Until(at(102 * MS))
        );
    }

    #[test]
    fn a_member_started_late_by_the_cycle_s_earlier_members_is_neither() {
        // Earlier members ran 1.9 ms on the CPU; this one started 100 µs before the deadline.
        let snap = inside(100 * MS, 101 * MS + 900_000);
        let cpu = Some((50 * MS + 2 * MS + 10_000, 50 * MS));
        let v = judge(&snap, at(102 * MS + 10_000), P, P, contract(), cpu);
        let Verdict::Until(next) = v else {
            panic!("{v:?}");
        };
        // It could reach D/2 of its own CPU time 890 µs later at the earliest: the monitor looks
        // again a quarter period later, its cap.
        assert_eq!(next, at(102 * MS + 10_000) + P / 4);
    }

    #[test]
    fn a_declared_budget_is_the_cpu_threshold() {
        // Budget 300 µs: 400 µs of own CPU time past the deadline is an overrun although the
        // member had the CPU for only a fifth of its 2 ms inside.
        let snap = inside(100 * MS, 100 * MS);
        let cpu = Some((50 * MS + 400_000, 50 * MS));
        let budget = Some((P, Duration::from_micros(300)));
        assert_eq!(
            judge(&snap, at(102 * MS), P, P, budget, cpu),
            Verdict::Overrun
        );
        assert!(matches!(
            judge(&snap, at(102 * MS), P, P, contract(), cpu),
            Verdict::Stall(..)
        ));
    }

    #[test]
    fn without_a_cpu_clock_the_wall_clock_decides() {
        let snap = inside(100 * MS, 100 * MS);
        assert_eq!(
            judge(&snap, at(102 * MS), P, P, contract(), None),
            Verdict::Overrun
        );
    }
}
