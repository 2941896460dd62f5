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

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering, fence};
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
    /// Changed (and its sleepers woken) by a stop request, so that a thread asleep until a
    /// distant release stops at once.
    wake: AtomicU32,
    pub(crate) obtained: Mutex<Option<RtObtained>>,
    /// Cycles run.
    pub(crate) cycles: AtomicU64,
    /// Cycles whose end was after the next release.
    pub(crate) late_cycles: AtomicU64,
    /// Releases skipped after an overrun.
    pub(crate) skipped_releases: AtomicU64,
    /// Where the thread is in its cycle, for the monitor and rehoming (one consistent snapshot).
    pub(crate) state: CycleState,
    /// The thread's CPU-time clock (`(1 << 32) | clock id`; 0 until the thread has set up).
    cpu_clock: AtomicU64,
    /// Host stalls the monitor saw on this executor (see [`crate::monitor`]).
    pub(crate) host_stalls: AtomicU64,
    /// Their total time (ns).
    pub(crate) host_stall_total_ns: AtomicU64,
    /// The longest (ns).
    pub(crate) host_stall_max_ns: AtomicU64,
    pub(crate) hist: Reader<ExecutorHistograms>,
    pub(crate) members: Mutex<Vec<String>>,
    pub(crate) running: AtomicBool,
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
    /// Moves of members away from this executor in progress: it starts no cycle meanwhile.
    pub(crate) moving: AtomicU32,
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
        self.wake.fetch_add(1, Ordering::AcqRel);
        crate::os::wake_sleepers(&self.wake);
    }

    /// The executor thread's CPU-time clock (`None` before the thread has set up, or where the
    /// system refused it).
    pub(crate) fn cpu_clock(&self) -> Option<crate::os::ThreadCpuClock> {
        let w = self.cpu_clock.load(Ordering::Acquire);
        (w >> 32 == 1).then(|| crate::os::ThreadCpuClock::from_raw(w as u32 as i32))
    }

    /// Whether this executor may still be inside a callback of slot `index` (it is in a cycle,
    /// and inside that member's callback or between callbacks, or its state is unreadable now).
    fn may_hold(&self, index: usize) -> bool {
        self.alive.load(Ordering::Acquire)
            && self
                .state
                .read()
                .is_none_or(|s| s.in_cycle && (s.member == 0 || s.member == index as u32 + 1))
    }

    /// Whether this executor may still be inside a callback of a cycle up to `k`.
    fn may_hold_any(&self, k: u64) -> bool {
        self.alive.load(Ordering::Acquire)
            && self.state.read().is_none_or(|s| s.in_cycle && s.cycle <= k)
    }

    /// The cycle this executor runs now, or sleeps for (a successor taking its members over
    /// starts there). `None` if the thread was inside an update for the whole read.
    pub(crate) fn cycle_to_take_over(&self) -> Option<u64> {
        self.state.read().map(|s| s.cycle)
    }
}

/// One instant of an executor's cycle, as [`CycleState::read`] returns it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct CycleSnapshot {
    /// Between the cycle's wakeup and the end of its last `on_update`.
    pub(crate) in_cycle: bool,
    /// The cycle in progress, or the one the thread sleeps for.
    pub(crate) cycle: u64,
    /// Its release (ns; 0 before the first cycle was scheduled).
    pub(crate) release_ns: u64,
    /// Whether the thread went to sleep for that release (false: the release had already passed,
    /// the cycle runs late at once).
    pub(crate) slept: bool,
    /// When the thread woke for the cycle (ns; valid while `in_cycle`).
    pub(crate) wake_ns: u64,
    /// The thread's CPU time at that wakeup (ns), if its CPU clock is readable.
    pub(crate) wake_cpu_ns: Option<u64>,
    /// Slot index + 1 of the member inside a cycle callback (0: none).
    pub(crate) member: u32,
    /// When that callback started (ns).
    pub(crate) callback_start_ns: u64,
}

/// The executor's cycle state behind a sequence counter (a seqlock with one writer, the executor
/// thread): a reader retries until it read every field between two equal even counts, so it never
/// mixes the member of one cycle with the release of another. Writing costs two extra stores and
/// never waits.
pub(crate) struct CycleState {
    seq: AtomicU64,
    in_cycle: AtomicBool,
    cycle: AtomicU64,
    release_ns: AtomicU64,
    slept: AtomicBool,
    wake_ns: AtomicU64,
    /// `u64::MAX`: unknown.
    wake_cpu_ns: AtomicU64,
    member: AtomicU32,
    callback_start_ns: AtomicU64,
}

impl CycleState {
    fn new() -> Self {
        CycleState {
            seq: AtomicU64::new(0),
            in_cycle: AtomicBool::new(false),
            cycle: AtomicU64::new(0),
            release_ns: AtomicU64::new(0),
            slept: AtomicBool::new(false),
            wake_ns: AtomicU64::new(0),
            wake_cpu_ns: AtomicU64::new(u64::MAX),
            member: AtomicU32::new(0),
            callback_start_ns: AtomicU64::new(0),
        }
    }

    /// Only the executor thread writes.
    #[inline]
    fn write(&self, f: impl FnOnce(&Self)) {
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        f(self);
        self.seq.store(s.wrapping_add(2), Ordering::Release);
    }

    /// The thread sleeps for (or, late, goes straight to) cycle `k` released at `release`.
    #[inline]
    fn sleep_for(&self, k: u64, release: MonoTime, slept: bool) {
        self.write(|s| {
            s.in_cycle.store(false, Ordering::Relaxed);
            s.cycle.store(k, Ordering::Relaxed);
            s.release_ns.store(release.as_nanos(), Ordering::Relaxed);
            s.slept.store(slept, Ordering::Relaxed);
            s.member.store(0, Ordering::Relaxed);
        });
    }

    /// The thread woke for cycle `k` at `wake`, having used `cpu` ns of CPU so far.
    #[inline]
    fn begin(&self, k: u64, release: MonoTime, wake: MonoTime, cpu: Option<u64>) {
        self.write(|s| {
            s.in_cycle.store(true, Ordering::Relaxed);
            s.cycle.store(k, Ordering::Relaxed);
            s.release_ns.store(release.as_nanos(), Ordering::Relaxed);
            s.wake_ns.store(wake.as_nanos(), Ordering::Relaxed);
            s.wake_cpu_ns
                .store(cpu.unwrap_or(u64::MAX), Ordering::Relaxed);
            s.member.store(0, Ordering::Relaxed);
        });
    }

    /// The cycle is over; the next one is `next` released at `release` (unless releases are
    /// skipped: [`CycleState::sleep_for`] then says which). Not asleep yet.
    #[inline]
    fn end(&self, next: u64, release: MonoTime) {
        self.write(|s| {
            s.in_cycle.store(false, Ordering::Relaxed);
            s.cycle.store(next, Ordering::Relaxed);
            s.release_ns.store(release.as_nanos(), Ordering::Relaxed);
            s.slept.store(false, Ordering::Relaxed);
            s.member.store(0, Ordering::Relaxed);
        });
    }

    /// Member `index` enters a cycle callback at `start`.
    #[inline]
    fn enter(&self, index: usize, start: MonoTime) {
        self.write(|s| {
            s.callback_start_ns
                .store(start.as_nanos(), Ordering::Relaxed);
            s.member.store(index as u32 + 1, Ordering::Relaxed);
        });
    }

    /// The callback returned.
    #[inline]
    fn leave(&self) {
        self.write(|s| s.member.store(0, Ordering::Relaxed));
    }

    /// A consistent snapshot; `None` if the writer was mid-write for every one of a few tries (the
    /// reader looks again later).
    pub(crate) fn read(&self) -> Option<CycleSnapshot> {
        for _ in 0..64 {
            let s1 = self.seq.load(Ordering::Acquire);
            if s1 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let wake_cpu = self.wake_cpu_ns.load(Ordering::Relaxed);
            let snap = CycleSnapshot {
                in_cycle: self.in_cycle.load(Ordering::Relaxed),
                cycle: self.cycle.load(Ordering::Relaxed),
                release_ns: self.release_ns.load(Ordering::Relaxed),
                slept: self.slept.load(Ordering::Relaxed),
                wake_ns: self.wake_ns.load(Ordering::Relaxed),
                wake_cpu_ns: (wake_cpu != u64::MAX).then_some(wake_cpu),
                member: self.member.load(Ordering::Relaxed),
                callback_start_ns: self.callback_start_ns.load(Ordering::Relaxed),
            };
            fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == s1 {
                return Some(snap);
            }
        }
        None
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
                let snap = self.shared.state.read();
                let where_ = match snap {
                    Some(s) if s.in_cycle => format!(
                        "a component is still inside a callback (slot {})",
                        s.member.saturating_sub(1)
                    ),
                    None => "its thread is inside a cycle (its state was being written)".into(),
                    Some(_) => format!(
                        "its thread sleeps until its next release (period {} ms)",
                        self.shared.config.period.as_secs_f64() * 1e3
                    ),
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
        late_cycles: AtomicU64::new(0),
        skipped_releases: AtomicU64::new(0),
        state: CycleState::new(),
        cpu_clock: AtomicU64::new(0),
        host_stalls: AtomicU64::new(0),
        host_stall_total_ns: AtomicU64::new(0),
        host_stall_max_ns: AtomicU64::new(0),
        hist: reader,
        members: Mutex::new(members),
        running: AtomicBool::new(false),
        first_cycle_start: AtomicU64::new(0),
        second_cycle: AtomicU64::new(u64::MAX),
        second_cycle_start: AtomicU64::new(0),
        demoted: AtomicBool::new(false),
        alive: AtomicBool::new(true),
        moving: AtomicU32::new(0),
        wake: AtomicU32::new(0),
    });
    (shared, rec)
}

/// A periodic executor ready to run: what its thread needs.
pub(crate) struct PeriodicJob {
    pub(crate) shared: Arc<ExecutorShared>,
    members: Vec<Member>,
    rec: Recorder<ExecutorHistograms>,
    first_cycle: u64,
    /// Cycles up to this one run even late, none skipped: cycles some moved member has run (or
    /// begun) and others not yet.
    catch_up_until: u64,
    /// The executor whose members this one took over (see [`claim_member`]).
    predecessor: Option<Arc<ExecutorShared>>,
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
        let period_ns = nanos(config.period);
        let (shared, rec) = new_shared_with(id, config, t0, names, hist);
        // Before its thread first runs, the executor is due for `first_cycle`: a successor taken
        // over at once must start there, not at cycle 0 (its release is 0 until the time origin
        // is known).
        let release = t0.map_or(0, |t| t.as_nanos() + first_cycle * period_ns);
        shared
            .state
            .sleep_for(first_cycle, MonoTime::from_nanos(release), false);
        PeriodicJob {
            shared,
            members,
            rec,
            first_cycle,
            catch_up_until: first_cycle,
            predecessor: None,
        }
    }

    /// The job takes its members over from `predecessor`, which may still be inside one of their
    /// callbacks of the cycle it completes.
    pub(crate) fn after(mut self, predecessor: Arc<ExecutorShared>, catch_up_until: u64) -> Self {
        self.predecessor = Some(predecessor);
        self.catch_up_until = catch_up_until.max(self.first_cycle);
        self
    }

    /// Runs the executor on the calling thread until it is stopped or has no members left.
    pub(crate) fn run(self) {
        periodic_main(
            self.shared,
            self.members,
            self.rec,
            self.first_cycle,
            self.catch_up_until,
            self.predecessor,
        )
    }
}

/// Spawns a thread for a periodic executor.
pub(crate) fn spawn_periodic(job: PeriodicJob) -> std::io::Result<ExecutorHandle> {
    let shared = job.shared.clone();
    let thread = std::thread::Builder::new()
        .name(truncate_thread_name(&shared.config.name))
        .stack_size(EXECUTOR_STACK_SIZE)
        .spawn(move || job.run())?;
    apply_from_spawner(&thread, &shared.config);
    Ok(ExecutorHandle {
        shared,
        thread: Some(thread),
    })
}

/// Applies an executor's core and policy to its thread from the thread that spawned or woke it,
/// through the pthread handle, which exists before the thread has run. Left to itself, a thread
/// created by a migration starts as an ordinary thread on the core it inherits and waits behind
/// any realtime thread there — the demoted offender it replaces included — before it can raise
/// its own priority. Failures are left to the thread's own setup, which reports them.
fn apply_from_spawner(thread: &JoinHandle<()>, config: &ExecutorConfig) {
    use std::os::unix::thread::JoinHandleExt;
    let handle = thread.as_pthread_t();
    if let Some(core) = config.core {
        let _ = crate::os::pin_pthread(handle, core);
    }
    if config.policy != SchedPolicy::Other {
        let _ = crate::os::set_pthread_scheduler(handle, config.policy, config.priority);
    }
}

/// A parked thread with a prefaulted stack, waiting to become an executor: a migration hands it
/// its members instead of spawning a thread (whose stack, under `mlockall`, is faulted in by the
/// spawning thread: milliseconds), so that moved members run again within microseconds.
pub(crate) struct Standby {
    job: Arc<Mutex<Option<PeriodicJob>>>,
    thread: JoinHandle<()>,
    /// Histograms for the executor it will become.
    pub(crate) hist: Option<(Recorder<ExecutorHistograms>, Reader<ExecutorHistograms>)>,
}

impl Standby {
    /// Spawns a standby thread that prefaults `prefault_stack` bytes of its stack and parks.
    pub(crate) fn spawn(prefault_stack: usize, stop: Arc<AtomicBool>) -> std::io::Result<Standby> {
        let job: Arc<Mutex<Option<PeriodicJob>>> = Arc::default();
        let j = job.clone();
        let thread = std::thread::Builder::new()
            .name("standby".into())
            .stack_size(EXECUTOR_STACK_SIZE)
            .spawn(move || {
                crate::os::prefault_stack(prefault_stack);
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
            thread,
            hist: Some(stats::channel()),
        })
    }

    /// Hands the standby a job; it starts at once. Its policy, priority and core are applied
    /// from here before it is woken: woken as an ordinary thread, it could wait behind the very
    /// offender it replaces on the core it last ran on.
    pub(crate) fn start(self, job: PeriodicJob) -> ExecutorHandle {
        let shared = job.shared.clone();
        // Through the handle, not the tid: a standby taken before it first ran has no tid yet.
        apply_from_spawner(&self.thread, &shared.config);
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
    match crate::os::ThreadCpuClock::current() {
        Ok(c) => shared
            .cpu_clock
            .store((1 << 32) | u64::from(c.raw() as u32), Ordering::Release),
        Err(e) => tracing::warn!(
            "executor '{}': no CPU-time clock ({e}); the deadline monitor falls back to wall time",
            shared.config.name
        ),
    }
    shared.running.store(true, Ordering::Release);
}

/// How the executor reaches a member that another thread holds (an event handler or a lifecycle
/// request): spin briefly, then sleep in short steps so that a lower-priority holder on the same
/// core can finish, until the member's deadline; then the callback is skipped for this cycle and
/// counted (`contention_skips`).
///
/// Except when the holder is the `predecessor` this executor took the member over from, still
/// inside the cycle the successor completes: then the successor waits, past the deadline, for
/// the predecessor to leave the member's callback (or the cycle), so that no callback of the
/// interrupted cycle is lost (the predecessor's next claim of the member fails: handoff rule 4).
/// `Err(true)`: the member moved away.
fn claim_member<'s>(
    shared: &ExecutorShared,
    slot: &'s Slot,
    deadline: MonoTime,
    predecessor: Option<&ExecutorShared>,
) -> Result<crate::slot::SlotGuard<'s>, bool> {
    let mut spins = 0u32;
    loop {
        match slot.try_claim_as(shared.id) {
            Ok(g) => return Ok(g),
            Err(ClaimError::Moved) => return Err(true),
            Err(ClaimError::Control) => return Err(false),
            Err(ClaimError::Busy) => {
                if MonoTime::now() >= deadline
                    && !predecessor.is_some_and(|p| p.may_hold(slot.index))
                {
                    stats::bump(&slot.counters.contention_skips);
                    return Err(false);
                }
                if shared.stop.load(Ordering::Acquire) {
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
    predecessor: Option<&ExecutorShared>,
    m: &mut Member,
    cb: Callback,
    k: u64,
    release: MonoTime,
    period: Duration,
) {
    let deadline = release + m.deadline;
    let slot = &*m.slot;
    let mut guard = match claim_member(shared, slot, deadline, predecessor) {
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
    if cb == Callback::Execute {
        slot.due_cycle.store(k, Ordering::Release);
    }
    shared.state.enter(slot.index, start);
    let ok = slot.run_cycle_callback(inner, cb, Some(k));
    shared.state.leave();
    if cb == Callback::Update {
        slot.due_cycle.store(k + 1, Ordering::Release);
    }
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
            stats::bump(&slot.counters.over_budget);
        }
        inner.hist.maybe_publish(end, false);
    }
}

fn periodic_main(
    shared: Arc<ExecutorShared>,
    mut members: Vec<Member>,
    mut rec: Recorder<ExecutorHistograms>,
    first_cycle: u64,
    catch_up_until: u64,
    mut predecessor: Option<Arc<ExecutorShared>>,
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
    let cpu_clock = shared.cpu_clock();
    let mut k = first_cycle;
    let mut ran = 0u64;
    loop {
        let release = MonoTime::from_nanos(t0.as_nanos() + k * period_ns);
        shared
            .state
            .sleep_for(k, release, MonoTime::now() < release);
        let seen = shared.wake.load(Ordering::Acquire);
        if shared.stop.load(Ordering::Acquire) {
            break;
        }
        crate::os::sleep_until_ns_or_woken(release.as_nanos(), &shared.wake, seen);
        while shared.moving.load(Ordering::SeqCst) != 0 && !shared.stop.load(Ordering::Acquire) {
            // Members are leaving: their successor takes the cycle over (see
            // `monitor::move_to_successor`).
            crate::os::sleep_for(Duration::from_micros(20));
        }
        if shared.stop.load(Ordering::Acquire) {
            break;
        }
        let start = MonoTime::now();
        // The thread's CPU time at its wakeup, read after `start` (the monitor's bound on a
        // member's own CPU time relies on that order). One system call per cycle: the CPU-time
        // clocks are not served by the vDSO.
        let cpu = cpu_clock.and_then(|c| c.now_ns());
        shared.state.begin(k, release, start, cpu);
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

        let pred = predecessor.as_deref();
        for m in members.iter_mut() {
            run_member(&shared, pred, m, Callback::Execute, k, release, period);
        }
        for m in members.iter_mut() {
            run_member(&shared, pred, m, Callback::Update, k, release, period);
        }
        if predecessor.as_ref().is_some_and(|p| !p.may_hold_any(k)) {
            // The predecessor has left the cycles this executor took over: no wait for it again.
            predecessor = None;
        }
        if members.iter().any(|m| m.moved) {
            members.retain(|m| !m.moved);
            if let Ok(mut names) = shared.members.try_lock() {
                names.retain(|n| members.iter().any(|m| &*m.slot.name == n.as_str()));
            }
        }

        let end = MonoTime::now();
        shared
            .state
            .end(k + 1, MonoTime::from_nanos(release.as_nanos() + period_ns));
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
            shared.late_cycles.fetch_add(1, Ordering::Relaxed);
            // The next cycle runs at once, late, if its period has not wholly passed; releases
            // whose whole period has passed are skipped and counted.
            let now = MonoTime::now().as_nanos();
            let current_window = (now - t0.as_nanos()) / period_ns;
            if current_window > next_k && k >= catch_up_until {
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
            run_member(&self.shared, None, m, Callback::Execute, k, release, period);
        }
        for m in self.members.iter_mut() {
            run_member(&self.shared, None, m, Callback::Update, k, release, period);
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
                shared.state.enter(slot.index, start);
                let _ = slot.run_cycle_callback(inner, Callback::Execute, Some(iteration))
                    && slot.run_cycle_callback(inner, Callback::Update, Some(iteration));
                shared.state.leave();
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
