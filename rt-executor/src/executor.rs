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
//! cycle ends after the next release (an overrun), the next cycle runs at once, late, provided its
//! period has not wholly passed; releases whose whole period has passed are skipped and counted,
//! so an overrun never causes a burst of late cycles.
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

use crate::context::CycleInfo;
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
    /// Time origin of the release timeline (ns); 0 until the container releases the executor.
    t0: AtomicU64,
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
    /// Whether a cycle is in progress (between its wakeup and the end of its last `on_update`).
    pub(crate) in_cycle: AtomicBool,
    /// The cycle the executor sleeps for, or runs.
    pub(crate) next_cycle: AtomicU64,
    /// Start of the first cycle this executor ran (ns; 0 until then).
    pub(crate) first_cycle_start: AtomicU64,
    /// Index of the second cycle it ran (`u64::MAX` until then): after a migration, the first
    /// regular release of the moved members.
    pub(crate) second_cycle: AtomicU64,
    /// Start of that second cycle (ns; 0 until then).
    pub(crate) second_cycle_start: AtomicU64,
    /// Set by the deadline monitor when it demoted this thread; the thread restores its priority
    /// at the end of the overrunning cycle.
    pub(crate) demoted: AtomicBool,
    /// False once the thread has ended.
    pub(crate) alive: AtomicBool,
}

impl ExecutorShared {
    /// The time origin of the release timeline (zero before the executor is released).
    pub(crate) fn t0(&self) -> MonoTime {
        MonoTime::from_nanos(self.t0.load(Ordering::Acquire))
    }

    /// Releases the executor: its cycle k is released at `t0 + k·period`.
    pub(crate) fn set_t0(&self, t0: MonoTime) {
        self.t0.store(t0.as_nanos().max(1), Ordering::Release);
    }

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
    /// Asks the thread to stop and joins it. A thread stuck in a callback (a component that
    /// never returns) is given `timeout`, then detached: the result says so, naming the component.
    pub(crate) fn stop_and_join(&mut self, timeout: Duration) -> Result<(), String> {
        self.shared.request_stop();
        let Some(t) = self.thread.take() else {
            return Ok(());
        };
        t.thread().unpark();
        let start = MonoTime::now();
        while !t.is_finished() {
            if start.elapsed() >= timeout {
                let inside = self.shared.current_member.load(Ordering::Acquire);
                let where_ = if self.shared.in_cycle.load(Ordering::Acquire) {
                    format!(
                        "a component is still inside a callback (slot {})",
                        inside.saturating_sub(1)
                    )
                } else {
                    format!(
                        "its thread sleeps until its next release (period {} ms)",
                        self.shared.config.period.as_secs_f64() * 1e3
                    )
                };
                let msg = format!(
                    "executor '{}' did not stop within {} ms: {where_}; its thread is left \
                     running until the process exits",
                    self.shared.config.name,
                    timeout.as_millis(),
                );
                tracing::error!("{msg}");
                return Err(msg);
            }
            crate::os::sleep_for(Duration::from_millis(1));
        }
        let _ = t.join();
        Ok(())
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
    t0: Option<MonoTime>,
    members: Vec<String>,
) -> (Arc<ExecutorShared>, Recorder<ExecutorHistograms>) {
    new_shared_with(
        id,
        config,
        t0,
        members,
        stats::channel::<ExecutorHistograms>(),
    )
}

fn new_shared_with(
    id: OwnerId,
    config: ExecutorConfig,
    t0: Option<MonoTime>,
    members: Vec<String>,
    (rec, reader): (Recorder<ExecutorHistograms>, Reader<ExecutorHistograms>),
) -> (Arc<ExecutorShared>, Recorder<ExecutorHistograms>) {
    let shared = Arc::new(ExecutorShared {
        id,
        config,
        t0: AtomicU64::new(t0.map_or(0, |t| t.as_nanos().max(1))),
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
        in_cycle: AtomicBool::new(false),
        next_cycle: AtomicU64::new(0),
        first_cycle_start: AtomicU64::new(0),
        second_cycle: AtomicU64::new(u64::MAX),
        second_cycle_start: AtomicU64::new(0),
        demoted: AtomicBool::new(false),
        alive: AtomicBool::new(true),
    });
    (shared, rec)
}

/// A periodic executor ready to run: what its thread needs.
pub(crate) struct PeriodicJob {
    pub(crate) shared: Arc<ExecutorShared>,
    members: Vec<Member>,
    rec: Recorder<ExecutorHistograms>,
    first_cycle: u64,
}

impl PeriodicJob {
    /// A job whose first release is cycle `first_cycle` of the timeline `t0 + k·period`; with
    /// `t0 = None` the thread waits, after its realtime setup, until
    /// [`ExecutorShared::set_t0`] releases it. Its members must already be owned by `id`.
    pub(crate) fn new(
        id: OwnerId,
        config: ExecutorConfig,
        members: Vec<Member>,
        t0: Option<MonoTime>,
        first_cycle: u64,
    ) -> PeriodicJob {
        Self::with_histograms(id, config, members, t0, first_cycle, stats::channel())
    }

    /// As [`PeriodicJob::new`], with histograms allocated beforehand (a standby holds a set, so
    /// that a migration does not allocate and fault in megabytes on its critical path).
    pub(crate) fn with_histograms(
        id: OwnerId,
        config: ExecutorConfig,
        members: Vec<Member>,
        t0: Option<MonoTime>,
        first_cycle: u64,
        hist: (Recorder<ExecutorHistograms>, Reader<ExecutorHistograms>),
    ) -> PeriodicJob {
        let names = members.iter().map(|m| m.slot.name.to_string()).collect();
        let (shared, rec) = new_shared_with(id, config, t0, names, hist);
        PeriodicJob {
            shared,
            members,
            rec,
            first_cycle,
        }
    }

    /// Runs the executor on the calling thread until it is stopped or has no members left.
    pub(crate) fn run(self) {
        periodic_main(self.shared, self.members, self.rec, self.first_cycle)
    }
}

/// Spawns a thread for a periodic executor.
pub(crate) fn spawn_periodic(job: PeriodicJob) -> std::io::Result<ExecutorHandle> {
    let shared = job.shared.clone();
    let thread = std::thread::Builder::new()
        .name(truncate_thread_name(&shared.config.name))
        .stack_size(EXECUTOR_STACK_SIZE)
        .spawn(move || job.run())?;
    Ok(ExecutorHandle {
        shared,
        thread: Some(thread),
    })
}

/// A parked thread with a prefaulted stack, waiting to become an executor: a migration hands it
/// its members instead of spawning a thread (whose stack, under `mlockall`, is faulted in by the
/// spawning thread: milliseconds), so that moved members run again within microseconds.
pub(crate) struct Standby {
    job: Arc<Mutex<Option<PeriodicJob>>>,
    tid: Arc<std::sync::atomic::AtomicI32>,
    thread: JoinHandle<()>,
    /// Histograms for the executor it will become.
    pub(crate) hist: Option<(Recorder<ExecutorHistograms>, Reader<ExecutorHistograms>)>,
}

impl Standby {
    /// Spawns a standby thread that prefaults `prefault_stack` bytes of its stack and parks.
    pub(crate) fn spawn(prefault_stack: usize, stop: Arc<AtomicBool>) -> std::io::Result<Standby> {
        let job: Arc<Mutex<Option<PeriodicJob>>> = Arc::default();
        let tid: Arc<std::sync::atomic::AtomicI32> = Arc::default();
        let (j, t) = (job.clone(), tid.clone());
        let thread = std::thread::Builder::new()
            .name("standby".into())
            .stack_size(EXECUTOR_STACK_SIZE)
            .spawn(move || {
                crate::os::prefault_stack(prefault_stack);
                t.store(crate::os::current_tid(), Ordering::Release);
                loop {
                    let taken = match j.lock() {
                        Ok(mut g) => g.take(),
                        Err(p) => p.into_inner().take(),
                    };
                    if let Some(job) = taken {
                        job.run();
                        return;
                    }
                    if stop.load(Ordering::Acquire) {
                        return;
                    }
                    std::thread::park_timeout(Duration::from_millis(100));
                }
            })?;
        Ok(Standby {
            job,
            tid,
            thread,
            hist: Some(stats::channel()),
        })
    }

    /// Hands the standby a job; it starts at once. Its policy, priority and core are applied
    /// from here before it is woken: woken as an ordinary thread, it could wait behind the very
    /// offender it replaces on the core it last ran on.
    pub(crate) fn start(self, job: PeriodicJob) -> ExecutorHandle {
        let shared = job.shared.clone();
        let tid = self.tid.load(Ordering::Acquire);
        if tid != 0 {
            if let Some(core) = shared.config.core {
                let _ = crate::os::pin_thread(tid, core);
            }
            let _ =
                crate::os::set_thread_scheduler(tid, shared.config.policy, shared.config.priority);
        }
        match self.job.lock() {
            Ok(mut g) => *g = Some(job),
            Err(p) => *p.into_inner() = Some(job),
        }
        self.thread.thread().unpark();
        ExecutorHandle {
            shared,
            thread: Some(self.thread),
        }
    }

    /// Ends an unused standby.
    pub(crate) fn dismiss(self) {
        self.thread.thread().unpark();
        let _ = self.thread.join();
    }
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
    slot.apply_overrun_stop(inner, cb);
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
    // Wait to be released: the container sets the time origin once every executor is set up.
    while shared.t0.load(Ordering::Acquire) == 0 {
        if shared.stop.load(Ordering::Acquire) {
            shared.running.store(false, Ordering::Release);
            shared.alive.store(false, Ordering::Release);
            return;
        }
        std::thread::park_timeout(Duration::from_millis(1));
    }
    let period = shared.config.period;
    let period_ns = nanos(period).max(1);
    let t0 = shared.t0();
    let mut k = first_cycle;
    let mut ran = 0u64;
    loop {
        let release = MonoTime::from_nanos(t0.as_nanos() + k * period_ns);
        shared.next_cycle.store(k, Ordering::Release);
        crate::os::sleep_until_ns(release.as_nanos());
        if shared.stop.load(Ordering::Acquire) {
            break;
        }
        let start = MonoTime::now();
        shared.in_cycle.store(true, Ordering::Release);
        match ran {
            0 => shared
                .first_cycle_start
                .store(start.as_nanos(), Ordering::Release),
            1 => {
                shared
                    .second_cycle_start
                    .store(start.as_nanos(), Ordering::Release);
                shared.second_cycle.store(k, Ordering::Release);
            }
            _ => {}
        }
        ran += 1;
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
            if let Ok(mut names) = shared.members.try_lock() {
                names.retain(|n| members.iter().any(|m| &*m.slot.name == n.as_str()));
            }
        }

        let end = MonoTime::now();
        shared.in_cycle.store(false, Ordering::Release);
        if shared.demoted.swap(false, Ordering::AcqRel) {
            // The overrunning cycle is over: back to the configured priority.
            let _ = crate::os::set_current_thread_scheduler(
                shared.config.policy,
                shared.config.priority,
            );
        }
        rec.live()
            .cycle
            .saturating_record(nanos(end.saturating_since(start)));
        shared.cycles.fetch_add(1, Ordering::Relaxed);
        let next = release.as_nanos() + period_ns;
        let mut next_k = k + 1;
        if end.as_nanos() > next {
            shared.overruns.fetch_add(1, Ordering::Relaxed);
            // The next cycle runs at once, late, if its period has not wholly passed; releases
            // whose whole period has passed are skipped and counted.
            let now = MonoTime::now().as_nanos();
            let current_window = (now - t0.as_nanos()) / period_ns;
            if current_window > next_k {
                shared
                    .skipped_releases
                    .fetch_add(current_window - next_k, Ordering::Relaxed);
                next_k = current_window;
            }
        }
        rec.maybe_publish(end, false);
        k = next_k;
        if members.is_empty() {
            // Every member moved away: this executor has nothing left to run.
            break;
        }
    }
    rec.maybe_publish(MonoTime::now(), true);
    shared.running.store(false, Ordering::Release);
    shared.alive.store(false, Ordering::Release);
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
        let (shared, rec) = new_shared(id, config, Some(MonoTime::now()), names);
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
    let (shared, rec) = new_shared(
        id,
        config,
        Some(MonoTime::now()),
        vec![slot.name.to_string()],
    );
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
    shared.alive.store(false, Ordering::Release);
}
