//! Executors: the threads that run components.
//!
//! A **periodic executor** runs the two-phase cycle of the design brief for its members:
//!
//! ```text
//! release k at t0 + k·period (absolute, CLOCK_MONOTONIC)
//!   sleep until release k (clock_nanosleep TIMER_ABSTIME); record wakeup = now − release
//!   phase 1: for each member in order: on_execute
//!   phase 2: for each member in order: on_update   (only after every on_execute of cycle k)
//!   record cycle time; a member that ends after release + its deadline counts a deadline miss
//! ```
//!
//! Releases are computed from `t0`, never from the previous wakeup, so there is no drift. When a
//! cycle ends after the next release, the executor does not run a burst of late cycles: it
//! continues with the first release still in the future and counts the ones it skipped.
//!
//! A **non-periodic executor** is a dedicated thread that calls `on_execute` then `on_update` in a
//! loop while its one component is Active, and parks while it is not.
//!
//! Passive components have no executor: the port service thread (or [`crate::Container::trigger`])
//! runs them when something arrives.

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::component::CycleInfo;
use crate::lifecycle::{Callback, State};
use crate::realtime::{self, RtObtained, ThreadRtRequest};
use crate::slot::{ClaimError, OwnerId, Slot};
use crate::spec::SchedPolicy;
use crate::stats::{self, ExecutorHistograms, Reader, Recorder};
use crate::time::{MonoTime, nanos};

/// Stack size of executor threads.
pub const EXECUTOR_STACK_SIZE: usize = 2 * 1024 * 1024;

/// Configuration of one executor.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExecutorConfig {
    /// Name (unique in the container).
    pub name: String,
    /// Release period (zero for a non-periodic executor).
    pub period: Duration,
    /// Scheduling policy requested.
    pub policy: SchedPolicy,
    /// Priority requested.
    pub priority: u8,
    /// Core requested (`None`: not pinned).
    pub core: Option<usize>,
    /// Stack bytes to prefault.
    pub prefault_stack: usize,
}

/// A member of a periodic executor: a slot and its timing contract.
#[derive(Debug, Clone)]
pub(crate) struct Member {
    pub(crate) slot: Arc<Slot>,
    pub(crate) deadline: Duration,
    pub(crate) budget: Option<Duration>,
    moved: bool,
    exec_ns: u64,
}

impl Member {
    pub(crate) fn new(slot: Arc<Slot>, deadline: Duration, budget: Option<Duration>) -> Self {
        Member {
            slot,
            deadline,
            budget,
            moved: false,
            exec_ns: 0,
        }
    }
}

/// What an executor shares with the container, reports and the deadline monitor. Every field is
/// written by the executor thread without blocking and read by others at any time.
pub struct ExecutorShared {
    pub(crate) id: OwnerId,
    pub(crate) config: ExecutorConfig,
    pub(crate) t0: MonoTime,
    stop: AtomicBool,
    pub(crate) obtained: Mutex<Option<RtObtained>>,
    /// Cycles run.
    pub(crate) cycles: AtomicU64,
    /// Cycles whose end was after the next release.
    pub(crate) overruns: AtomicU64,
    /// Releases skipped after an overrun.
    pub(crate) skipped_releases: AtomicU64,
    /// Release time of the cycle in progress (ns), for the monitor.
    pub(crate) current_release: AtomicU64,
    /// Index of the cycle in progress.
    pub(crate) current_cycle: AtomicU64,
    /// Slot index + 1 of the member inside a callback right now (0: none).
    pub(crate) current_member: AtomicU32,
    /// When that callback started (ns).
    pub(crate) callback_start: AtomicU64,
    pub(crate) hist: Reader<ExecutorHistograms>,
    pub(crate) members: Mutex<Vec<String>>,
    pub(crate) running: AtomicBool,
}

impl ExecutorShared {
    /// The executor's name.
    pub fn name(&self) -> &str {
        &self.config.name
    }

    /// Asks the thread to finish after its current cycle.
    pub(crate) fn request_stop(&self) {
        self.stop.store(true, Ordering::Release);
    }
}

/// A running executor thread.
pub(crate) struct ExecutorHandle {
    pub(crate) shared: Arc<ExecutorShared>,
    pub(crate) thread: Option<JoinHandle<()>>,
}

impl ExecutorHandle {
    pub(crate) fn stop_and_join(&mut self) {
        self.shared.request_stop();
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }

    pub(crate) fn unpark(&self) {
        if let Some(t) = &self.thread {
            t.thread().unpark();
        }
    }
}

fn new_shared(
    id: OwnerId,
    config: ExecutorConfig,
    t0: MonoTime,
    members: Vec<String>,
) -> (Arc<ExecutorShared>, Recorder<ExecutorHistograms>) {
    let (rec, reader) = stats::channel::<ExecutorHistograms>();
    let shared = Arc::new(ExecutorShared {
        id,
        config,
        t0,
        stop: AtomicBool::new(false),
        obtained: Mutex::new(None),
        cycles: AtomicU64::new(0),
        overruns: AtomicU64::new(0),
        skipped_releases: AtomicU64::new(0),
        current_release: AtomicU64::new(0),
        current_cycle: AtomicU64::new(0),
        current_member: AtomicU32::new(0),
        callback_start: AtomicU64::new(0),
        hist: reader,
        members: Mutex::new(members),
        running: AtomicBool::new(false),
    });
    (shared, rec)
}

/// Spawns a periodic executor whose first release is cycle `first_cycle` of the timeline
/// `t0 + k·period`. Its members must already be owned by `id`.
pub(crate) fn spawn_periodic(
    id: OwnerId,
    config: ExecutorConfig,
    members: Vec<Member>,
    t0: MonoTime,
    first_cycle: u64,
) -> std::io::Result<ExecutorHandle> {
    let names = members.iter().map(|m| m.slot.name.to_string()).collect();
    let (shared, rec) = new_shared(id, config, t0, names);
    let s = shared.clone();
    let thread = std::thread::Builder::new()
        .name(truncate_thread_name(&shared.config.name))
        .stack_size(EXECUTOR_STACK_SIZE)
        .spawn(move || periodic_main(s, members, rec, first_cycle))?;
    Ok(ExecutorHandle {
        shared,
        thread: Some(thread),
    })
}

fn truncate_thread_name(name: &str) -> String {
    // Linux thread names are at most 15 bytes.
    name.char_indices()
        .take_while(|(i, c)| i + c.len_utf8() <= 15)
        .map(|(_, c)| c)
        .collect()
}

fn setup_thread(shared: &ExecutorShared) {
    let obtained = realtime::apply_to_current_thread(&ThreadRtRequest {
        policy: shared.config.policy,
        priority: shared.config.priority,
        core: shared.config.core,
        prefault_stack: shared.config.prefault_stack,
    });
    if let Ok(mut g) = shared.obtained.lock() {
        *g = Some(obtained);
    }
    shared.running.store(true, Ordering::Release);
}

/// How the executor reaches a member that another thread holds (an event handler or a lifecycle
/// request): spin briefly, then sleep in short steps so that a lower-priority holder on the same
/// core can finish, until the member's deadline. `Err(true)`: the member moved away.
fn claim_member(
    id: OwnerId,
    slot: &Slot,
    deadline: MonoTime,
) -> Result<crate::slot::SlotGuard<'_>, bool> {
    let mut spins = 0u32;
    loop {
        match slot.try_claim_as(id) {
            Ok(g) => return Ok(g),
            Err(ClaimError::Moved) => return Err(true),
            Err(ClaimError::Control) => return Err(false),
            Err(ClaimError::Busy) => {
                if MonoTime::now() >= deadline {
                    stats::bump(&slot.counters.contention_skips);
                    return Err(false);
                }
                if spins < 200 {
                    spins += 1;
                    std::hint::spin_loop();
                } else {
                    crate::os::sleep_for(Duration::from_micros(20));
                }
            }
        }
    }
}

/// Runs one cycle callback of one member.
#[inline]
fn run_member(
    shared: &ExecutorShared,
    m: &mut Member,
    cb: Callback,
    k: u64,
    release: MonoTime,
    period: Duration,
) {
    let deadline = release + m.deadline;
    let slot = &*m.slot;
    let mut guard = match claim_member(shared.id, slot, deadline) {
        Ok(g) => g,
        Err(moved) => {
            m.moved |= moved;
            return;
        }
    };
    if slot.state() != State::Active {
        return;
    }
    let inner = guard.inner();
    match cb {
        Callback::Execute => {
            if inner.last_execute_cycle.is_some_and(|c| c >= k) {
                return;
            }
        }
        _ => {
            if inner.last_update_cycle.is_some_and(|c| c >= k)
                || inner.last_execute_cycle != Some(k)
            {
                return;
            }
        }
    }
    inner.ctx.cycle = CycleInfo {
        release,
        index: k,
        period,
        deadline,
    };
    let start = MonoTime::now();
    shared
        .callback_start
        .store(start.as_nanos(), Ordering::Relaxed);
    shared
        .current_member
        .store(slot.index as u32 + 1, Ordering::Release);
    let ok = slot.run_cycle_callback(inner, cb, Some(k));
    shared.current_member.store(0, Ordering::Release);
    let end = MonoTime::now();
    let spent = nanos(end.saturating_since(start));
    if cb == Callback::Execute {
        m.exec_ns = spent;
    }
    if cb == Callback::Update || !ok {
        if end > deadline {
            stats::bump(&slot.counters.deadline_misses);
        }
        if let Some(b) = m.budget
            && m.exec_ns + if cb == Callback::Update { spent } else { 0 } > nanos(b)
        {
            stats::bump(&slot.counters.budget_overruns);
        }
        inner.hist.maybe_publish(end, false);
    }
}

fn periodic_main(
    shared: Arc<ExecutorShared>,
    mut members: Vec<Member>,
    mut rec: Recorder<ExecutorHistograms>,
    first_cycle: u64,
) {
    setup_thread(&shared);
    let period = shared.config.period;
    let period_ns = nanos(period).max(1);
    let t0 = shared.t0;
    let mut k = first_cycle;
    loop {
        let release = MonoTime::from_nanos(t0.as_nanos() + k * period_ns);
        crate::os::sleep_until(release);
        if shared.stop.load(Ordering::Acquire) {
            break;
        }
        let start = MonoTime::now();
        rec.live()
            .wakeup
            .saturating_record(nanos(start.saturating_since(release)));
        shared.current_cycle.store(k, Ordering::Relaxed);
        shared
            .current_release
            .store(release.as_nanos(), Ordering::Release);

        for m in members.iter_mut() {
            run_member(&shared, m, Callback::Execute, k, release, period);
        }
        for m in members.iter_mut() {
            run_member(&shared, m, Callback::Update, k, release, period);
        }
        if members.iter().any(|m| m.moved) {
            members.retain(|m| !m.moved);
        }

        let end = MonoTime::now();
        rec.live()
            .cycle
            .saturating_record(nanos(end.saturating_since(start)));
        shared.cycles.fetch_add(1, Ordering::Relaxed);
        let next = release.as_nanos() + period_ns;
        let mut next_k = k + 1;
        if end.as_nanos() > next {
            shared.overruns.fetch_add(1, Ordering::Relaxed);
            // Continue with the first release still in the future.
            let now = MonoTime::now().as_nanos();
            let first_future = (now - t0.as_nanos()) / period_ns + 1;
            if first_future > next_k {
                shared
                    .skipped_releases
                    .fetch_add(first_future - next_k, Ordering::Relaxed);
                next_k = first_future;
            }
        }
        rec.maybe_publish(end, false);
        k = next_k;
    }
    rec.maybe_publish(MonoTime::now(), true);
    shared.running.store(false, Ordering::Release);
}

/// Runs the two-phase cycle of a set of members on the caller's thread, one cycle per call to
/// [`SteppedExecutor::step`], without sleeping and without realtime setup: for simulation in
/// lockstep, for tests, and to measure the executor's own overhead. Obtained from
/// [`crate::Container::stepped`].
pub struct SteppedExecutor {
    shared: Arc<ExecutorShared>,
    members: Vec<Member>,
    rec: Recorder<ExecutorHistograms>,
    k: u64,
}

impl SteppedExecutor {
    pub(crate) fn new(id: OwnerId, config: ExecutorConfig, members: Vec<Member>) -> Self {
        let names = members.iter().map(|m| m.slot.name.to_string()).collect();
        let (shared, rec) = new_shared(id, config, MonoTime::now(), names);
        SteppedExecutor {
            shared,
            members,
            rec,
            k: 0,
        }
    }

    /// Runs one cycle (every member's `on_execute`, then every member's `on_update`) released
    /// now. Returns the cycle index.
    #[inline]
    pub fn step(&mut self) -> u64 {
        let k = self.k;
        let release = MonoTime::now();
        let period = self.shared.config.period;
        for m in self.members.iter_mut() {
            run_member(&self.shared, m, Callback::Execute, k, release, period);
        }
        for m in self.members.iter_mut() {
            run_member(&self.shared, m, Callback::Update, k, release, period);
        }
        let end = MonoTime::now();
        self.rec
            .live()
            .cycle
            .saturating_record(nanos(end.saturating_since(release)));
        self.shared.cycles.fetch_add(1, Ordering::Relaxed);
        self.k += 1;
        k
    }

    /// Number of members.
    pub fn members(&self) -> usize {
        self.members.len()
    }
}

/// Spawns the dedicated thread of a non-periodic component.
pub(crate) fn spawn_non_periodic(
    id: OwnerId,
    config: ExecutorConfig,
    slot: Arc<Slot>,
) -> std::io::Result<ExecutorHandle> {
    let (shared, rec) = new_shared(id, config, MonoTime::now(), vec![slot.name.to_string()]);
    let s = shared.clone();
    let thread = std::thread::Builder::new()
        .name(truncate_thread_name(&shared.config.name))
        .stack_size(EXECUTOR_STACK_SIZE)
        .spawn(move || non_periodic_main(s, slot, rec))?;
    Ok(ExecutorHandle {
        shared,
        thread: Some(thread),
    })
}

fn non_periodic_main(
    shared: Arc<ExecutorShared>,
    slot: Arc<Slot>,
    mut rec: Recorder<ExecutorHistograms>,
) {
    setup_thread(&shared);
    let mut iteration = 0u64;
    while !shared.stop.load(Ordering::Acquire) {
        if slot.state() != State::Active {
            std::thread::park_timeout(Duration::from_millis(20));
            continue;
        }
        match slot.try_claim_as(shared.id) {
            Ok(mut g) => {
                if slot.state() != State::Active {
                    continue;
                }
                let inner = g.inner();
                let start = MonoTime::now();
                inner.ctx.cycle = CycleInfo {
                    release: start,
                    index: iteration,
                    period: Duration::ZERO,
                    deadline: start,
                };
                shared.current_cycle.store(iteration, Ordering::Relaxed);
                shared
                    .callback_start
                    .store(start.as_nanos(), Ordering::Relaxed);
                shared
                    .current_member
                    .store(slot.index as u32 + 1, Ordering::Release);
                let _ = slot.run_cycle_callback(inner, Callback::Execute, Some(iteration))
                    && slot.run_cycle_callback(inner, Callback::Update, Some(iteration));
                shared.current_member.store(0, Ordering::Release);
                let end = MonoTime::now();
                rec.live()
                    .cycle
                    .saturating_record(nanos(end.saturating_since(start)));
                shared.cycles.fetch_add(1, Ordering::Relaxed);
                inner.hist.maybe_publish(end, false);
                rec.maybe_publish(end, false);
                iteration += 1;
            }
            Err(ClaimError::Moved) => break,
            Err(ClaimError::Busy | ClaimError::Control) => {
                crate::os::sleep_for(Duration::from_micros(100));
            }
        }
    }
    rec.maybe_publish(MonoTime::now(), true);
    shared.running.store(false, Ordering::Release);
}
