//! Integration tests of the component model, the lifecycle and the executors.
//!
//! One binary (house style). Tests that measure allocation use a counting global allocator
//! whose counts are per thread, so parallel tests do not disturb each other.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::{HashMap, VecDeque};
use std::ptr::NonNull;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rt_executor::port::{
    PortCounters, PortDecl, PortOpenError, PortProvider, PortReceiveError, PortSendError,
    RawClient, RawLoan, RawPublisher, RawSample, RawServer, RawSubscriber, ServiceDecl, Wake,
};
use rt_executor::{
    Callback, Component, ComponentError, ComponentResult, ComponentSpec, Container,
    ContainerConfig, Context, Event, ExecutionMode, Fault, LifecycleError, PeriodicSpec, Request,
    State,
};

// ------------------------------------------------------------------------------------------
// Counting allocator (per thread)
// ------------------------------------------------------------------------------------------

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: delegates to the system allocator; the counter is a const-initialised thread-local
// Cell, which never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn thread_allocs() -> u64 {
    ALLOCS.with(|c| c.get())
}

// ------------------------------------------------------------------------------------------
// Helpers
// ------------------------------------------------------------------------------------------

/// Tests that run executors take this lock: on a 2-core machine, realtime threads of parallel
/// tests (some spin on purpose) would starve each other and turn every test into a timing test.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    match SERIAL.lock() {
        Ok(g) => g,
        Err(p) => p.into_inner(),
    }
}

/// A container that does not lock memory (tests run in parallel in one process).
fn container() -> Container {
    Container::new(ContainerConfig {
        lock_memory: false,
        prefault_stack: 64 * 1024,
        ..ContainerConfig::default()
    })
}

fn periodic(period_us: u64, priority: u8) -> ExecutionMode {
    // SCHED_OTHER keeps the test suite polite on a shared 2-core machine; the scheduling policy
    // does not change the cycle's logic. Executors with FIFO are exercised by the examples and
    // benchmarks.
    let mut p = PeriodicSpec::new(Duration::from_micros(period_us), priority);
    p.policy = rt_executor::SchedPolicy::Other;
    p.priority = 0;
    // These tests are about the cycle, not deadlines: a late cycle on a busy machine is counted,
    // never acted upon.
    p.on_overrun = rt_executor::MigrationPolicy::Ignore;
    let _ = priority;
    ExecutionMode::Periodic(p)
}

fn wait_until(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let start = std::time::Instant::now();
    while start.elapsed() < timeout {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    f()
}

type Trace = Arc<Mutex<Vec<(String, Callback, u64)>>>;

struct Tracer {
    name: &'static str,
    trace: Trace,
}

impl Tracer {
    fn log(&self, cb: Callback, ctx: &Context) {
        self.trace
            .lock()
            .unwrap()
            .push((self.name.to_string(), cb, ctx.cycle().index));
    }
}

impl Component for Tracer {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.log(Callback::Initialize, ctx);
        Ok(())
    }
    fn on_start(&mut self, ctx: &mut Context) -> ComponentResult {
        self.log(Callback::Start, ctx);
        Ok(())
    }
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        self.log(Callback::Execute, ctx);
        Ok(())
    }
    fn on_update(&mut self, ctx: &mut Context) -> ComponentResult {
        self.log(Callback::Update, ctx);
        Ok(())
    }
    fn on_stop(&mut self, ctx: &mut Context) -> ComponentResult {
        self.log(Callback::Stop, ctx);
        Ok(())
    }
    fn on_destroy(&mut self, ctx: &mut Context) -> ComponentResult {
        self.log(Callback::Destroy, ctx);
        Ok(())
    }
}

// ------------------------------------------------------------------------------------------
// (a) Two-phase trace
// ------------------------------------------------------------------------------------------

#[test]
fn two_phase_cycle_runs_every_execute_before_any_update_in_member_order() {
    let _serial = serial();
    let trace: Trace = Arc::default();
    let mut c = container();
    for name in ["a", "b", "c"] {
        c.add(
            ComponentSpec::new(name, periodic(2_000, 10)),
            Box::new(Tracer {
                name,
                trace: trace.clone(),
            }),
        )
        .unwrap();
    }
    assert_eq!(
        c.plan().len(),
        1,
        "equal period and priority share one executor"
    );
    c.initialize().unwrap();
    c.start().unwrap();
    assert!(wait_until(Duration::from_secs(10), || {
        trace
            .lock()
            .unwrap()
            .iter()
            .filter(|e| e.1 == Callback::Update && e.0 == "c")
            .count()
            >= 6
    }));
    c.stop().unwrap();
    c.destroy().unwrap();

    let t = trace.lock().unwrap().clone();
    // Lifecycle: initialise a, b, c; start a, b, c; ...; stop c, b, a; destroy c, b, a.
    let lc: Vec<(String, Callback)> = t
        .iter()
        .filter(|e| !matches!(e.1, Callback::Execute | Callback::Update))
        .map(|e| (e.0.clone(), e.1))
        .collect();
    let expect = |v: &[(&str, Callback)]| -> Vec<(String, Callback)> {
        v.iter().map(|(n, c)| (n.to_string(), *c)).collect()
    };
    assert_eq!(
        lc,
        expect(&[
            ("a", Callback::Initialize),
            ("b", Callback::Initialize),
            ("c", Callback::Initialize),
            ("a", Callback::Start),
            ("b", Callback::Start),
            ("c", Callback::Start),
            ("c", Callback::Stop),
            ("b", Callback::Stop),
            ("a", Callback::Stop),
            ("c", Callback::Destroy),
            ("b", Callback::Destroy),
            ("a", Callback::Destroy),
        ])
    );
    // Cycles: group by cycle index; the complete cycles (all three started) must read exactly
    // a.exec b.exec c.exec a.upd b.upd c.upd.
    let cycle_events: Vec<&(String, Callback, u64)> = t
        .iter()
        .filter(|e| matches!(e.1, Callback::Execute | Callback::Update))
        .collect();
    let mut by_cycle: Vec<(u64, Vec<(String, Callback)>)> = Vec::new();
    for e in cycle_events {
        match by_cycle.last_mut() {
            Some((k, v)) if *k == e.2 => v.push((e.0.clone(), e.1)),
            _ => by_cycle.push((e.2, vec![(e.0.clone(), e.1)])),
        }
    }
    let full = expect(&[
        ("a", Callback::Execute),
        ("b", Callback::Execute),
        ("c", Callback::Execute),
        ("a", Callback::Update),
        ("b", Callback::Update),
        ("c", Callback::Update),
    ]);
    let complete: Vec<_> = by_cycle.iter().filter(|(_, v)| v.len() == 6).collect();
    assert!(
        complete.len() >= 5,
        "at least 5 complete cycles, got {}",
        complete.len()
    );
    for (k, v) in &complete {
        assert_eq!(v, &full, "cycle {k} out of order");
    }
    // Cycle indices strictly increase: no cycle ran twice.
    for w in by_cycle.windows(2) {
        assert!(w[1].0 > w[0].0, "cycle {} repeated or reordered", w[1].0);
    }
    // Every cycle group is a prefix-consistent subset of the full sequence (start/stop edges).
    for (k, v) in &by_cycle {
        let execs = v.iter().filter(|e| e.1 == Callback::Execute).count();
        let first_update = v
            .iter()
            .position(|e| e.1 == Callback::Update)
            .unwrap_or(v.len());
        assert!(
            first_update >= execs,
            "cycle {k}: an update ran before every execute: {v:?}"
        );
    }
}

// ------------------------------------------------------------------------------------------
// (b) Lifecycle table
// ------------------------------------------------------------------------------------------

#[derive(Default)]
struct Switches {
    fail: Mutex<Option<Callback>>,
    panic: AtomicBool,
    errors_seen: AtomicUsize,
}

struct Controlled(Arc<Switches>);

impl Controlled {
    fn maybe_fail(&self, cb: Callback) -> ComponentResult {
        if *self.0.fail.lock().unwrap() == Some(cb) {
            if self.0.panic.load(Ordering::Relaxed) {
                panic!("{cb} panics on purpose");
            }
            return Err(ComponentError::Failed("fails on purpose"));
        }
        Ok(())
    }
}

impl Component for Controlled {
    fn on_initialize(&mut self, _: &mut Context) -> ComponentResult {
        self.maybe_fail(Callback::Initialize)
    }
    fn on_start(&mut self, _: &mut Context) -> ComponentResult {
        self.maybe_fail(Callback::Start)
    }
    fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
        self.maybe_fail(Callback::Execute)
    }
    fn on_stop(&mut self, _: &mut Context) -> ComponentResult {
        self.maybe_fail(Callback::Stop)
    }
    fn on_error(&mut self, _: &mut Context, _: &Fault) -> ComponentResult {
        self.0.errors_seen.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }
    fn on_recover(&mut self, _: &mut Context) -> ComponentResult {
        self.maybe_fail(Callback::Recover)
    }
    fn on_destroy(&mut self, _: &mut Context) -> ComponentResult {
        self.maybe_fail(Callback::Destroy)
    }
}

/// Brings a fresh component to `state` by legal requests.
fn reach(state: State) -> (Container, Arc<Switches>) {
    let sw = Arc::new(Switches::default());
    let mut c = container();
    c.add(
        ComponentSpec::new("x", ExecutionMode::Passive),
        Box::new(Controlled(sw.clone())),
    )
    .unwrap();
    let path: &[Request] = match state {
        State::Created => &[],
        State::Ready => &[Request::Initialize],
        State::Active => &[Request::Initialize, Request::Start],
        State::Inactive => &[Request::Initialize, Request::Start, Request::Stop],
        State::Error => &[Request::Initialize, Request::Start],
        State::Destroyed => &[Request::Destroy],
    };
    for r in path {
        c.request("x", *r).unwrap();
    }
    if state == State::Error {
        *sw.fail.lock().unwrap() = Some(Callback::Stop);
        assert!(c.request("x", Request::Stop).is_err());
        *sw.fail.lock().unwrap() = None;
    }
    assert_eq!(c.state("x"), Some(state));
    (c, sw)
}

#[test]
fn lifecycle_table_every_state_and_request() {
    use Request as R;
    use State as S;
    // (from, request) -> Some(state after success) or None (illegal, nothing changes)
    let table: &[(S, R, Option<S>)] = &[
        (S::Created, R::Initialize, Some(S::Ready)),
        (S::Created, R::Start, None),
        (S::Created, R::Stop, None),
        (S::Created, R::Recover, None),
        (S::Created, R::Destroy, Some(S::Destroyed)),
        (S::Ready, R::Initialize, None),
        (S::Ready, R::Start, Some(S::Active)),
        (S::Ready, R::Stop, None),
        (S::Ready, R::Recover, None),
        (S::Ready, R::Destroy, Some(S::Destroyed)),
        (S::Active, R::Initialize, None),
        (S::Active, R::Start, None),
        (S::Active, R::Stop, Some(S::Inactive)),
        (S::Active, R::Recover, None),
        (S::Active, R::Destroy, None),
        (S::Inactive, R::Initialize, None),
        (S::Inactive, R::Start, Some(S::Active)),
        (S::Inactive, R::Stop, None),
        (S::Inactive, R::Recover, None),
        (S::Inactive, R::Destroy, Some(S::Destroyed)),
        (S::Error, R::Initialize, None),
        (S::Error, R::Start, None),
        (S::Error, R::Stop, None),
        (S::Error, R::Recover, Some(S::Ready)),
        (S::Error, R::Destroy, Some(S::Destroyed)),
        (S::Destroyed, R::Initialize, None),
        (S::Destroyed, R::Start, None),
        (S::Destroyed, R::Stop, None),
        (S::Destroyed, R::Recover, None),
        (S::Destroyed, R::Destroy, None),
    ];
    assert_eq!(table.len(), State::ALL.len() * Request::ALL.len());
    for &(from, req, to) in table {
        // Success path.
        let (c, _) = reach(from);
        match (c.request("x", req), to) {
            (Ok(s), Some(t)) => assert_eq!(s, t, "{from} --{req}-->"),
            (Err(LifecycleError::Illegal { state, request, .. }), None) => {
                assert_eq!((state, request), (from, req));
                assert_eq!(c.state("x"), Some(from), "illegal {req} changed {from}");
            }
            (r, t) => panic!("{from} --{req}--> expected {t:?}, got {r:?}"),
        }
        // Failure path (error, then panic) for every legal request.
        if to.is_some() {
            for panic in [false, true] {
                let (c, sw) = reach(from);
                *sw.fail.lock().unwrap() = Some(req.callback());
                sw.panic.store(panic, Ordering::Relaxed);
                let errors_before = sw.errors_seen.load(Ordering::Relaxed);
                let r = c.request("x", req);
                let expected = match req {
                    R::Destroy => S::Destroyed,
                    _ => S::Error,
                };
                match r {
                    Err(LifecycleError::CallbackFailed {
                        callback, state, ..
                    }) => {
                        assert_eq!(callback, req.callback());
                        assert_eq!(state, expected, "{from} --{req}--> failing");
                    }
                    other => panic!("{from} --{req}--> failing: {other:?}"),
                }
                assert_eq!(c.state("x"), Some(expected));
                // on_error runs when a callback fails, except for recover (already in Error)
                // and destroy (the component is gone).
                let on_error_expected = !matches!(req, R::Destroy | R::Recover);
                assert_eq!(
                    sw.errors_seen.load(Ordering::Relaxed) - errors_before,
                    usize::from(on_error_expected),
                    "{from} --{req}--> failing: on_error calls"
                );
            }
        }
    }
}

// ------------------------------------------------------------------------------------------
// (c) Zero allocations in steady state
// ------------------------------------------------------------------------------------------

struct Probe {
    work: u64,
    cycles_seen: u64,
    sample_at: [u64; 2],
    out: Arc<[AtomicU64; 2]>,
}

impl Component for Probe {
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        self.work = self
            .work
            .wrapping_mul(6364136223846793005)
            .wrapping_add(ctx.cycle().index);
        Ok(())
    }
    fn on_update(&mut self, _ctx: &mut Context) -> ComponentResult {
        self.cycles_seen += 1;
        for i in 0..2 {
            if self.cycles_seen == self.sample_at[i] {
                self.out[i].store(thread_allocs() + 1, Ordering::Release);
            }
        }
        Ok(())
    }
}

struct Quiet(u64);
impl Component for Quiet {
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        self.0 ^= ctx.cycle().release.as_nanos();
        Ok(())
    }
    fn on_update(&mut self, _: &mut Context) -> ComponentResult {
        self.0 = self.0.rotate_left(1);
        Ok(())
    }
}

#[test]
fn steady_state_cycles_allocate_nothing() {
    let _serial = serial();
    const WARMUP: u64 = 500;
    const MEASURED: u64 = 10_000;
    let out: Arc<[AtomicU64; 2]> = Arc::new([AtomicU64::new(0), AtomicU64::new(0)]);
    let mut c = container();
    // Probe is the last member, so a sample covers whole cycles of all four members, including
    // statistics publishing (every 200 ms: 10 000 cycles at 100 µs span 1 s).
    for i in 0..3 {
        c.add(
            ComponentSpec::new(&format!("q{i}"), periodic(100, 10)),
            Box::new(Quiet(i)),
        )
        .unwrap();
    }
    c.add(
        ComponentSpec::new("probe", periodic(100, 10)),
        Box::new(Probe {
            work: 1,
            cycles_seen: 0,
            sample_at: [WARMUP, WARMUP + MEASURED],
            out: out.clone(),
        }),
    )
    .unwrap();
    c.initialize().unwrap();
    c.start().unwrap();
    assert!(wait_until(Duration::from_secs(60), || out[1]
        .load(Ordering::Acquire)
        != 0));
    c.stop().unwrap();
    let before = out[0].load(Ordering::Acquire);
    let after = out[1].load(Ordering::Acquire);
    assert_eq!(
        after - before,
        0,
        "allocations on the executor thread over {MEASURED} cycles of 4 members"
    );
    let r = c.report();
    assert_eq!(r.executors.len(), 1);
    assert!(r.executors[0].cycles >= WARMUP + MEASURED);
    assert_eq!(r.components.len(), 4);
}

// ------------------------------------------------------------------------------------------
// (d) A panic is contained
// ------------------------------------------------------------------------------------------

struct Counter {
    cycles: Arc<Mutex<Vec<u64>>>,
    panic_at: Option<u64>,
}

impl Component for Counter {
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        let k = ctx.cycle().index;
        self.cycles.lock().unwrap().push(k);
        if self
            .panic_at
            .is_some_and(|p| self.cycles.lock().unwrap().len() as u64 == p)
        {
            panic!("deliberate panic in on_execute");
        }
        Ok(())
    }
}

#[test]
fn a_panicking_member_goes_to_error_alone_and_the_others_keep_their_period() {
    let _serial = serial();
    let logs: Vec<Arc<Mutex<Vec<u64>>>> = (0..3).map(|_| Arc::default()).collect();
    let mut c = container();
    for (i, log) in logs.iter().enumerate() {
        c.add(
            ComponentSpec::new(&format!("m{i}"), periodic(1_000, 10)),
            Box::new(Counter {
                cycles: log.clone(),
                panic_at: (i == 1).then_some(20),
            }),
        )
        .unwrap();
    }
    c.initialize().unwrap();
    c.start().unwrap();
    assert!(wait_until(Duration::from_secs(20), || logs[0]
        .lock()
        .unwrap()
        .len()
        >= 200));
    c.stop().unwrap();
    assert_eq!(c.state("m1"), Some(State::Error));
    assert_eq!(c.state("m0"), Some(State::Inactive));
    assert_eq!(c.state("m2"), Some(State::Inactive));
    let m1 = logs[1].lock().unwrap().clone();
    assert_eq!(m1.len(), 20, "m1 ran until its panic and never again");
    for log in [&logs[0], &logs[2]] {
        let v = log.lock().unwrap().clone();
        // Consecutive cycle indices: the neighbours lost no release because of the panic.
        let gaps = v.windows(2).filter(|w| w[1] != w[0] + 1).count();
        let skipped = c.report().executors[0].skipped_releases;
        assert!(
            gaps as u64 <= skipped,
            "{gaps} gaps in the neighbour's cycles with only {skipped} releases skipped"
        );
        assert!(v.len() >= 200);
    }
    let r = c.report();
    let m1r = r.components.iter().find(|x| x.name == "m1").unwrap();
    assert_eq!(m1r.counters.panics, 1);
    assert!(
        m1r.last_fault
            .as_deref()
            .unwrap()
            .contains("deliberate panic")
    );
    // Recovery brings it back.
    assert_eq!(c.request("m1", Request::Recover).unwrap(), State::Ready);
}

// ------------------------------------------------------------------------------------------
// (e) Absolute releases: no drift
// ------------------------------------------------------------------------------------------

struct Stamp {
    releases: Vec<(u64, u64, u64)>,
    out: Arc<Mutex<Vec<(u64, u64, u64)>>>,
    n: usize,
}

impl Component for Stamp {
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        let c = ctx.cycle();
        if self.releases.len() < self.n {
            self.releases
                .push((c.index, c.release.as_nanos(), ctx.now().as_nanos()));
        }
        if self.releases.len() == self.n {
            let mut o = self.out.lock().unwrap();
            if o.is_empty() {
                o.extend_from_slice(&self.releases);
            }
        }
        Ok(())
    }
}

#[test]
fn releases_are_absolute_and_do_not_drift_over_100k_cycles() {
    let _serial = serial();
    const N: usize = 100_000;
    const PERIOD_NS: u64 = 50_000;
    let out: Arc<Mutex<Vec<(u64, u64, u64)>>> = Arc::default();
    let mut c = container();
    // SCHED_FIFO where allowed (the run goes on as SCHED_OTHER with a warning where it is not).
    let mut spec = PeriodicSpec::new(Duration::from_nanos(PERIOD_NS), 10);
    spec.policy = rt_executor::SchedPolicy::Fifo;
    spec.on_overrun = rt_executor::MigrationPolicy::Ignore;
    c.add(
        ComponentSpec::new("stamp", ExecutionMode::Periodic(spec)),
        Box::new(Stamp {
            releases: Vec::with_capacity(N),
            out: out.clone(),
            n: N,
        }),
    )
    .unwrap();
    c.initialize().unwrap();
    c.start().unwrap();
    assert!(wait_until(Duration::from_secs(120), || !out
        .lock()
        .unwrap()
        .is_empty()));
    c.stop().unwrap();
    let v = out.lock().unwrap().clone();
    assert_eq!(v.len(), N);
    let report = c.report();
    let (k0, r0, _) = v[0];
    for &(k, r, woke) in &v {
        // Every release is exactly on the grid t0 + k·period, however late earlier cycles were.
        assert_eq!(
            r - r0,
            (k - k0) * PERIOD_NS,
            "release of cycle {k} is off the grid"
        );
        assert!(woke >= r, "cycle {k} started before its release");
    }
    // Cycle indices only grow; every index missing from the record is a release the executor
    // reported as skipped.
    let gaps: u64 = v.windows(2).map(|w| w[1].0 - w[0].0 - 1).sum();
    assert!(v.windows(2).all(|w| w[1].0 > w[0].0));
    assert!(gaps <= report.executors[0].skipped_releases);
    // No drift: the wakeup latency of the last 1 000 cycles is of the same order as that of the
    // first 1 000 (a relative sleep would accumulate its overhead: 10⁵ cycles × a few µs ≫ 1 ms).
    let median = |s: &[(u64, u64, u64)]| {
        let mut l: Vec<u64> = s.iter().map(|&(_, r, w)| w - r).collect();
        l.sort_unstable();
        l[l.len() / 2]
    };
    let first = median(&v[..1000]);
    let last = median(&v[N - 1000..]);
    assert!(
        last < first + 1_000_000,
        "median wakeup latency grew from {first} ns to {last} ns"
    );
}

// ------------------------------------------------------------------------------------------
// Execution modes
// ------------------------------------------------------------------------------------------

struct Loop(Arc<AtomicU64>);
impl Component for Loop {
    fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
        self.0.fetch_add(1, Ordering::Relaxed);
        std::thread::sleep(Duration::from_micros(200));
        Ok(())
    }
}

#[test]
fn non_periodic_runs_only_while_active_and_passive_only_when_triggered() {
    let _serial = serial();
    let np = Arc::new(AtomicU64::new(0));
    let pa = Arc::new(AtomicU64::new(0));
    let mut c = container();
    c.add(
        ComponentSpec::new("np", ExecutionMode::non_periodic()),
        Box::new(Loop(np.clone())),
    )
    .unwrap();
    c.add(
        ComponentSpec::new("pa", ExecutionMode::Passive),
        Box::new(Loop(pa.clone())),
    )
    .unwrap();
    let plan = c.plan();
    assert_eq!(plan.len(), 1, "one dedicated thread; passive gets none");
    assert!(!plan[0].periodic);
    c.initialize().unwrap();
    c.start().unwrap();
    assert!(wait_until(Duration::from_secs(10), || np
        .load(Ordering::Relaxed)
        >= 50));
    c.request("np", Request::Stop).unwrap();
    let frozen = np.load(Ordering::Relaxed);
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(
        np.load(Ordering::Relaxed),
        frozen,
        "stopped: no more on_execute"
    );
    c.request("np", Request::Start).unwrap();
    assert!(wait_until(Duration::from_secs(10), || np
        .load(Ordering::Relaxed)
        > frozen));

    std::thread::sleep(Duration::from_millis(20));
    assert_eq!(
        pa.load(Ordering::Relaxed),
        0,
        "passive never runs on its own"
    );
    for _ in 0..5 {
        c.trigger("pa").unwrap();
    }
    assert_eq!(pa.load(Ordering::Relaxed), 5);
    c.request("pa", Request::Stop).unwrap();
    c.trigger("pa").unwrap();
    assert_eq!(
        pa.load(Ordering::Relaxed),
        5,
        "an inactive passive component is not run"
    );
    c.stop().unwrap();
}

#[test]
fn executor_formation_shares_equal_period_and_priority_and_isolates_exclusive() {
    let mut c = container();
    let mk = |period_ms: u64, prio: u8, exclusive: bool| {
        let mut p = PeriodicSpec::new(Duration::from_millis(period_ms), prio);
        p.exclusive = exclusive;
        ExecutionMode::Periodic(p)
    };
    let n = Arc::new(AtomicU64::new(0));
    for (name, mode) in [
        ("a", mk(10, 50, false)),
        ("b", mk(10, 50, false)),
        ("c", mk(10, 60, false)),
        ("d", mk(20, 50, false)),
        ("e", mk(10, 50, true)),
        ("f", mk(10, 50, false)),
    ] {
        c.add(ComponentSpec::new(name, mode), Box::new(Loop(n.clone())))
            .unwrap();
    }
    let plan = c.plan();
    let groups: Vec<Vec<String>> = plan.iter().map(|p| p.members.clone()).collect();
    assert_eq!(
        groups,
        vec![
            vec!["a".to_string(), "b".into(), "f".into()],
            vec!["c".to_string()],
            vec!["d".to_string()],
            vec!["e".to_string()],
        ]
    );
    assert!(matches!(
        c.add(
            ComponentSpec::new("a", mk(10, 50, false)),
            Box::new(Loop(n.clone()))
        ),
        Err(rt_executor::ContainerError::DuplicateName(_))
    ));
    let bad = ExecutionMode::Periodic(PeriodicSpec::new(Duration::ZERO, 50));
    assert!(matches!(
        c.add(ComponentSpec::new("z", bad), Box::new(Loop(n.clone()))),
        Err(rt_executor::ContainerError::InvalidSpec { .. })
    ));
    let bad = ExecutionMode::Periodic(PeriodicSpec::new(Duration::from_millis(1), 0));
    assert!(matches!(
        c.add(ComponentSpec::new("z", bad), Box::new(Loop(n))),
        Err(rt_executor::ContainerError::InvalidSpec { .. })
    ));
}

// ------------------------------------------------------------------------------------------
// Events: delivered at once, never concurrently with the component's cycle, none lost
// ------------------------------------------------------------------------------------------

/// An in-memory transport for this test binary: queues guarded by mutexes, each send delivered
/// synchronously and the subscriber's wake called on the sender's thread (standing in for the
/// port service thread). It exercises the engine's side of the seam; the real transports are
/// tested in `shm-ports`.
#[derive(Default)]
struct MemTransport {
    inputs: Mutex<HashMap<String, Arc<MemQueue>>>,
    routes: Mutex<HashMap<String, Vec<String>>>,
}

#[derive(Default)]
struct MemQueue {
    q: Mutex<VecDeque<Box<[u64]>>>,
    wake: Mutex<Option<Wake>>,
}

impl MemTransport {
    fn connect(&self, from: &str, to: &str) {
        self.routes
            .lock()
            .unwrap()
            .entry(from.to_string())
            .or_default()
            .push(to.to_string());
    }
}

struct MemPub {
    to: Vec<Arc<MemQueue>>,
    counters: Arc<PortCounters>,
    loans: HashMap<u64, Box<[u64]>>,
    next: u64,
}

impl RawPublisher for MemPub {
    fn loan(&mut self, len: usize) -> Result<RawLoan, PortSendError> {
        let mut buf = vec![0u64; len.max(1)].into_boxed_slice();
        let ptr = NonNull::new(buf.as_mut_ptr().cast::<u8>()).unwrap();
        self.next += 1;
        let bytes = buf.len() * 8;
        self.loans.insert(self.next, buf);
        Ok(RawLoan {
            ptr,
            bytes,
            len,
            handle: self.next,
        })
    }
    fn send(&mut self, loan: RawLoan, _len: usize) -> Result<(), PortSendError> {
        let buf = self.loans.remove(&loan.handle).unwrap();
        for q in &self.to {
            q.q.lock().unwrap().push_back(buf.clone());
            let w = q.wake.lock().unwrap().clone();
            if let Some(w) = w {
                w.wake();
            }
        }
        PortCounters::bump(&self.counters.sent);
        Ok(())
    }
    fn discard(&mut self, loan: RawLoan) {
        self.loans.remove(&loan.handle);
    }
    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}

struct MemSub {
    q: Arc<MemQueue>,
    held: HashMap<u64, Box<[u64]>>,
    next: u64,
    counters: Arc<PortCounters>,
}

impl RawSubscriber for MemSub {
    fn receive(&mut self) -> Result<Option<RawSample>, PortReceiveError> {
        let Some(buf) = self.q.q.lock().unwrap().pop_front() else {
            return Ok(None);
        };
        self.next += 1;
        let s = RawSample {
            ptr: NonNull::new(buf.as_ptr() as *mut u8).unwrap(),
            bytes: buf.len() * 8,
            handle: self.next,
        };
        self.held.insert(self.next, buf);
        PortCounters::bump(&self.counters.received);
        Ok(Some(s))
    }
    fn release(&mut self, sample: RawSample) {
        self.held.remove(&sample.handle);
    }
    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}

impl PortProvider for MemTransport {
    fn open_publisher(
        &self,
        component: &str,
        decl: &PortDecl,
    ) -> Result<Box<dyn RawPublisher>, PortOpenError> {
        let key = format!("{component}.{}", decl.name);
        let targets = self
            .routes
            .lock()
            .unwrap()
            .get(&key)
            .cloned()
            .unwrap_or_default();
        let mut inputs = self.inputs.lock().unwrap();
        let to = targets
            .iter()
            .map(|t| inputs.entry(t.clone()).or_default().clone())
            .collect();
        Ok(Box::new(MemPub {
            to,
            counters: Arc::default(),
            loans: HashMap::new(),
            next: 0,
        }))
    }
    fn open_subscriber(
        &self,
        component: &str,
        decl: &PortDecl,
        wake: Option<Wake>,
    ) -> Result<Box<dyn RawSubscriber>, PortOpenError> {
        let key = format!("{component}.{}", decl.name);
        let q = self.inputs.lock().unwrap().entry(key).or_default().clone();
        *q.wake.lock().unwrap() = wake;
        Ok(Box::new(MemSub {
            q,
            held: HashMap::new(),
            next: 0,
            counters: Arc::default(),
        }))
    }
    fn open_server(
        &self,
        component: &str,
        decl: &ServiceDecl,
        _wake: Wake,
    ) -> Result<Box<dyn RawServer>, PortOpenError> {
        Err(PortOpenError::Transport {
            component: component.to_string(),
            port: decl.name.clone(),
            message: "the in-memory test transport has no services".into(),
        })
    }
    fn open_client(
        &self,
        component: &str,
        decl: &ServiceDecl,
    ) -> Result<Box<dyn RawClient>, PortOpenError> {
        Err(PortOpenError::Transport {
            component: component.to_string(),
            port: decl.name.clone(),
            message: "the in-memory test transport has no services".into(),
        })
    }
}

struct Sender {
    out: Option<rt_executor::port::OutputPort<u64>>,
}
impl Component for Sender {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.out = Some(ctx.event_output::<u64>("ev")?);
        Ok(())
    }
    fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
        Ok(())
    }
}

#[derive(Default)]
struct ReceiverState {
    inside: AtomicBool,
    overlaps: AtomicU64,
    events: Mutex<Vec<u64>>,
    executes: AtomicU64,
}

struct Receiver(Arc<ReceiverState>);
impl Receiver {
    fn enter(&self) {
        if self.0.inside.swap(true, Ordering::AcqRel) {
            self.0.overlaps.fetch_add(1, Ordering::Relaxed);
        }
    }
    fn leave(&self) {
        self.0.inside.store(false, Ordering::Release);
    }
}
impl Component for Receiver {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        ctx.event_input::<u64>("ev")?;
        Ok(())
    }
    fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
        self.enter();
        self.0.executes.fetch_add(1, Ordering::Relaxed);
        std::hint::black_box((0..2_000u64).sum::<u64>());
        self.leave();
        Ok(())
    }
    fn on_event(&mut self, _: &mut Context, event: &Event<'_>) -> ComponentResult {
        self.enter();
        let v = *event.get::<u64>()?;
        assert_eq!(event.port(), "ev");
        self.0.events.lock().unwrap().push(v);
        self.leave();
        Ok(())
    }
}

#[test]
fn events_reach_on_event_at_once_never_concurrently_and_none_is_lost() {
    let _serial = serial();
    let transport = Arc::new(MemTransport::default());
    transport.connect("tx.ev", "rx.ev");
    let st = Arc::new(ReceiverState::default());
    let mut c = container();
    c.set_port_provider(transport.clone());
    c.add(
        ComponentSpec::new("tx", ExecutionMode::Passive),
        Box::new(Sender { out: None }),
    )
    .unwrap();
    c.add(
        ComponentSpec::new("rx", periodic(200, 10)),
        Box::new(Receiver(st.clone())),
    )
    .unwrap();
    c.initialize().unwrap();
    c.start().unwrap();
    // Send from another thread while the receiver's executor runs its cycles.
    const N: u64 = 20_000;
    // The sender's port is held by its component; send through a context-less output opened here.
    let mut out = {
        let mut ctx = Context::new("tx");
        let _ = &mut ctx;
        let decl = PortDecl {
            name: "ev".into(),
            kind: rt_executor::port::PortKind::Event,
            direction: rt_executor::port::PortDirection::Output,
            payload: <u64 as rt_executor::PortPayload>::payload_type(),
            policy: Default::default(),
            max_len: 1,
        };
        transport.open_publisher("tx", &decl).unwrap()
    };
    // Let the receiver's cycles begin, then interleave sends with them.
    assert!(wait_until(Duration::from_secs(10), || st
        .executes
        .load(Ordering::Relaxed)
        > 0));
    for i in 0..N {
        let loan = out.loan(1).unwrap();
        // SAFETY: the loan holds one u64.
        unsafe { loan.ptr.cast::<u64>().as_ptr().write(i) };
        out.send(loan, 1).unwrap();
        if i % 16 == 0 {
            std::thread::sleep(Duration::from_micros(20));
        }
    }
    assert!(wait_until(
        Duration::from_secs(10),
        || st.events.lock().unwrap().len() as u64 == N
    ));
    c.stop().unwrap();
    assert_eq!(
        st.overlaps.load(Ordering::Relaxed),
        0,
        "on_event overlapped on_execute"
    );
    let ev = st.events.lock().unwrap().clone();
    assert_eq!(ev, (0..N).collect::<Vec<_>>(), "events lost or reordered");
    let r = c.report();
    let rx = r.components.iter().find(|x| x.name == "rx").unwrap();
    assert_eq!(rx.counters.events, N);
    assert_eq!(rx.counters.events_dropped, 0);
}

#[test]
fn opening_a_port_with_the_wrong_type_names_both_types() {
    let transport = Arc::new(MemTransport::default());
    let mut c = container();
    c.set_port_provider(transport);
    struct Wrong;
    impl Component for Wrong {
        fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
            ctx.data_output::<f64>("out")?;
            Ok(())
        }
        fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
            Ok(())
        }
    }
    let ports = rt_executor::port::PortDecls {
        ports: vec![PortDecl {
            name: "out".into(),
            kind: rt_executor::port::PortKind::Data,
            direction: rt_executor::port::PortDirection::Output,
            payload: <i32 as rt_executor::PortPayload>::payload_type(),
            policy: Default::default(),
            max_len: 1,
        }],
        services: vec![],
    };
    c.add(
        ComponentSpec::new("w", ExecutionMode::Passive).with_ports(ports),
        Box::new(Wrong),
    )
    .unwrap();
    let err = c.initialize().unwrap_err().to_string();
    assert!(
        err.contains("'out'") && err.contains("i32") && err.contains("f64"),
        "{err}"
    );
    assert_eq!(c.state("w"), Some(State::Error));
}

// ------------------------------------------------------------------------------------------
// Deadline enforcement: detection while running, migration, policies
// ------------------------------------------------------------------------------------------

use rt_executor::MigrationPolicy;
use rt_executor::monitor::OverrunAction;

/// What a member did: (cycle, callback, time ns).
type Runs = Arc<Mutex<Vec<(u64, Callback, u64)>>>;

/// A member that records its cycles and, when told, spins in `on_execute`.
struct Worker {
    runs: Runs,
    /// Spin this many ms at these execution counts (1-based).
    spins: Vec<(u64, u64)>,
    /// Or spin while this flag is set (checked at execution `hold_at`).
    hold: Option<(u64, Arc<AtomicBool>)>,
    executions: u64,
}

impl Worker {
    fn new(runs: Runs) -> Self {
        Worker {
            runs,
            spins: Vec::new(),
            hold: None,
            executions: 0,
        }
    }
}

fn spin_for(d: Duration) {
    let t = std::time::Instant::now();
    while t.elapsed() < d {
        std::hint::spin_loop();
    }
}

impl Component for Worker {
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        self.executions += 1;
        let now = ctx.now().as_nanos();
        self.runs
            .lock()
            .unwrap()
            .push((ctx.cycle().index, Callback::Execute, now));
        if let Some(&(_, ms)) = self.spins.iter().find(|(at, _)| *at == self.executions) {
            spin_for(Duration::from_millis(ms));
        }
        if let Some((at, flag)) = &self.hold
            && *at == self.executions
        {
            let t = std::time::Instant::now();
            // Bounded: never longer than 20 s, whatever the test does.
            while flag.load(Ordering::Acquire) && t.elapsed() < Duration::from_secs(20) {
                std::hint::spin_loop();
            }
        }
        Ok(())
    }
    fn on_update(&mut self, ctx: &mut Context) -> ComponentResult {
        let now = ctx.now().as_nanos();
        self.runs
            .lock()
            .unwrap()
            .push((ctx.cycle().index, Callback::Update, now));
        Ok(())
    }
}

fn fifo(period_ms: u64, priority: u8, policy: MigrationPolicy) -> ExecutionMode {
    let mut p = PeriodicSpec::new(Duration::from_millis(period_ms), priority);
    p.on_overrun = policy;
    ExecutionMode::Periodic(p)
}

/// Checks a member's record: per cycle one execute then one update, cycles strictly
/// increasing; returns the cycles whose index is missing (gaps).
fn check_runs(name: &str, runs: &[(u64, Callback, u64)]) -> u64 {
    let execs: Vec<u64> = runs
        .iter()
        .filter(|r| r.1 == Callback::Execute)
        .map(|r| r.0)
        .collect();
    let updates: Vec<u64> = runs
        .iter()
        .filter(|r| r.1 == Callback::Update)
        .map(|r| r.0)
        .collect();
    for w in execs.windows(2) {
        assert!(
            w[1] > w[0],
            "{name}: cycle {} executed twice or out of order",
            w[1]
        );
    }
    for w in updates.windows(2) {
        assert!(
            w[1] > w[0],
            "{name}: cycle {} updated twice or out of order",
            w[1]
        );
    }
    // Every executed cycle is updated (the last one may still be in flight when the copy is made).
    let missing_updates = execs
        .iter()
        .filter(|k| updates.binary_search(k).is_err())
        .count();
    assert!(
        missing_updates <= 1,
        "{name}: {missing_updates} executed cycles never updated"
    );
    execs.windows(2).map(|w| w[1] - w[0] - 1).sum()
}

fn total_skipped(c: &Container) -> u64 {
    c.report()
        .executors
        .iter()
        .map(|e| e.skipped_releases)
        .sum()
}

#[test]
fn an_overrun_migrates_the_other_members_which_keep_their_period() {
    let _serial = serial();
    let runs: Vec<Runs> = (0..4).map(|_| Arc::default()).collect();
    let mut c = container();
    for (i, r) in runs.iter().enumerate() {
        let mut w = Worker::new(r.clone());
        if i == 1 {
            w.spins = vec![(100, 60)];
        }
        c.add(
            ComponentSpec::new(&format!("w{i}"), fifo(2, 20, MigrationPolicy::Migrate)),
            Box::new(w),
        )
        .unwrap();
    }
    c.initialize().unwrap();
    c.start().unwrap();
    let original = c.report().executors[0].name.clone();
    assert!(wait_until(Duration::from_secs(30), || {
        runs[0].lock().unwrap().len() >= 2 * 400 && runs[1].lock().unwrap().len() >= 2 * 200
    }));
    c.stop().unwrap();
    let r = c.report();
    assert_eq!(r.overruns.len(), 1, "{:?}", r.overruns);
    let ev = &r.overruns[0];
    assert_eq!(ev.offender, "w1");
    assert_eq!(ev.executor, original);
    let OverrunAction::Migrated {
        moved, to_executor, ..
    } = &ev.action
    else {
        panic!("expected a migration, got {:?}", ev.action);
    };
    assert_eq!(moved, &vec!["w0".to_string(), "w2".into(), "w3".into()]);
    for comp in &r.components {
        let expected = if comp.name == "w1" {
            &original
        } else {
            to_executor
        };
        assert_eq!(comp.executor.as_ref(), Some(expected), "{}", comp.name);
        assert_eq!(comp.state, State::Inactive);
    }
    assert!(ev.detection_latency_us >= 0.0);
    let m = &r
        .executors
        .iter()
        .find(|e| e.name == original)
        .unwrap()
        .migrations;
    assert_eq!(m.len(), 1);
    assert!(m[0].time_to_first_cycle_us.is_some());
    assert!(m[0].resumed_cycle.is_some());

    // The offender's spin: from its 100th execute to the next record of it.
    let w1 = runs[1].lock().unwrap().clone();
    let execs1: Vec<&(u64, Callback, u64)> =
        w1.iter().filter(|x| x.1 == Callback::Execute).collect();
    let spin_start = execs1[99].2;
    let spin_end = w1
        .iter()
        .find(|x| x.2 > spin_start && !(x.1 == Callback::Execute && x.0 == execs1[99].0))
        .map(|x| x.2)
        .unwrap();
    assert!(spin_end - spin_start >= 60_000_000);
    let skipped = total_skipped(&c);
    for (i, rr) in runs.iter().enumerate().filter(|(i, _)| *i != 1) {
        let v = rr.lock().unwrap().clone();
        let gaps = check_runs(&format!("w{i}"), &v);
        assert!(
            gaps <= skipped,
            "w{i}: {gaps} missed cycles, {skipped} releases skipped"
        );
        // They kept running while the offender spun (60 ms at 2 ms: ~30 cycles expected; the
        // bound is loose because this is a shared machine).
        let during = v
            .iter()
            .filter(|x| x.1 == Callback::Execute && x.2 > spin_start && x.2 < spin_end)
            .count();
        assert!(
            during >= 10,
            "w{i} ran only {during} cycles during the 60 ms overrun"
        );
    }
    // The offender may finish and keeps running on its own executor.
    assert!(execs1.len() >= 200);
    check_runs("w1", &w1);
}

#[test]
fn overrun_policies_stop_and_ignore() {
    let _serial = serial();
    let runs: Vec<Runs> = (0..4).map(|_| Arc::default()).collect();
    let mut c = container();
    let specs = [
        ("s0", 2, MigrationPolicy::Stop, None),
        ("s1", 2, MigrationPolicy::Stop, Some((50, 30))),
        ("i0", 3, MigrationPolicy::Ignore, Some((50, 30))),
        ("i1", 3, MigrationPolicy::Ignore, None),
    ];
    for ((name, period, policy, spin), r) in specs.into_iter().zip(&runs) {
        let mut w = Worker::new(r.clone());
        if let Some(s) = spin {
            w.spins = vec![s];
        }
        c.add(
            ComponentSpec::new(name, fifo(period, 20, policy)),
            Box::new(w),
        )
        .unwrap();
    }
    c.initialize().unwrap();
    c.start().unwrap();
    assert!(wait_until(Duration::from_secs(30), || {
        runs[3].lock().unwrap().len() >= 2 * 150 && runs[0].lock().unwrap().len() >= 2 * 150
    }));
    c.stop().unwrap();
    let r = c.report();
    let actions: Vec<(String, OverrunAction)> = r
        .overruns
        .iter()
        .map(|e| (e.offender.clone(), e.action.clone()))
        .collect();
    assert!(
        actions.contains(&("s1".to_string(), OverrunAction::Stopped)),
        "{actions:?}"
    );
    assert!(
        actions.contains(&("i0".to_string(), OverrunAction::Ignored)),
        "{actions:?}"
    );
    assert_eq!(actions.len(), 2, "{actions:?}");
    let state = |n: &str| r.components.iter().find(|x| x.name == n).unwrap().state;
    assert_eq!(
        state("s1"),
        State::Error,
        "stop: the offender goes to Error"
    );
    assert_eq!(state("s0"), State::Inactive);
    assert_eq!(state("i0"), State::Inactive, "ignore: the offender stays");
    let fault = r.components.iter().find(|x| x.name == "s1").unwrap();
    assert!(
        fault
            .last_fault
            .as_deref()
            .unwrap()
            .contains("deadline overrun")
    );
    assert_eq!(fault.counters.overruns, 1);
    // Nothing moved: still two executors.
    assert_eq!(r.executors.len(), 2);
    assert!(r.executors.iter().all(|e| e.migrations.is_empty()));
}

#[test]
fn repeated_overruns_first_migrate_then_find_the_offender_alone() {
    let _serial = serial();
    let runs: Vec<Runs> = (0..3).map(|_| Arc::default()).collect();
    let mut c = container();
    for (i, r) in runs.iter().enumerate() {
        let mut w = Worker::new(r.clone());
        if i == 0 {
            w.spins = vec![(50, 20), (150, 20)];
        }
        c.add(
            ComponentSpec::new(&format!("r{i}"), fifo(2, 20, MigrationPolicy::Migrate)),
            Box::new(w),
        )
        .unwrap();
    }
    c.initialize().unwrap();
    c.start().unwrap();
    assert!(wait_until(Duration::from_secs(30), || runs[0]
        .lock()
        .unwrap()
        .len()
        >= 2 * 220));
    c.stop().unwrap();
    let r = c.report();
    let kinds: Vec<&OverrunAction> = r.overruns.iter().map(|e| &e.action).collect();
    assert_eq!(kinds.len(), 2, "{kinds:?}");
    assert!(matches!(kinds[0], OverrunAction::Migrated { moved, .. } if moved.len() == 2));
    assert_eq!(kinds[1], &OverrunAction::Alone);
    // The reformed offender kept running on its own executor between and after its overruns.
    let v = runs[0].lock().unwrap().clone();
    assert!(check_runs("r0", &v) <= total_skipped(&c));
    assert!(v.iter().filter(|x| x.1 == Callback::Execute).count() >= 220);
}

#[test]
fn two_offenders_at_once_on_two_executors() {
    let _serial = serial();
    let runs: Vec<Runs> = (0..6).map(|_| Arc::default()).collect();
    let go = Arc::new(AtomicBool::new(true));
    let mut c = container();
    for (i, r) in runs.iter().enumerate() {
        let mut w = Worker::new(r.clone());
        if i % 3 == 0 {
            w.hold = Some((60, go.clone()));
        }
        let prio = if i < 3 { 20 } else { 21 };
        c.add(
            ComponentSpec::new(&format!("t{i}"), fifo(2, prio, MigrationPolicy::Migrate)),
            Box::new(w),
        )
        .unwrap();
    }
    c.initialize().unwrap();
    c.start().unwrap();
    assert!(wait_until(Duration::from_secs(30), || c.overruns().len() >= 2));
    // Both hold their executors; release them after the others made progress.
    let n1 = runs[1].lock().unwrap().len();
    assert!(wait_until(Duration::from_secs(30), || runs[1]
        .lock()
        .unwrap()
        .len()
        >= n1 + 40));
    go.store(false, Ordering::Release);
    c.stop().unwrap();
    let r = c.report();
    // Both offenders are detected and each executor's other two members move. (Until both are
    // detected and demoted, a successor may share a core with the other, still undemoted,
    // offender and be late itself: such a secondary overrun may appear too, and is handled the
    // same way.)
    let first = |name: &str| r.overruns.iter().find(|e| e.offender == name).cloned();
    let (e0, e3) = (
        first("t0").expect("t0 detected"),
        first("t3").expect("t3 detected"),
    );
    for e in [&e0, &e3] {
        assert!(
            matches!(&e.action, OverrunAction::Migrated { moved, .. } if moved.len() == 2),
            "{e:?}"
        );
    }
    assert_ne!(e0.executor, e3.executor);
    let skipped = total_skipped(&c);
    for (i, rr) in runs.iter().enumerate().filter(|(i, _)| i % 3 != 0) {
        let v = rr.lock().unwrap().clone();
        assert!(check_runs(&format!("t{i}"), &v) <= skipped);
    }
    for comp in &r.components {
        assert_eq!(comp.state, State::Inactive, "{}", comp.name);
    }
}

#[test]
fn out_of_cores_the_successor_shares_the_core_and_the_offender_is_demoted() {
    let _serial = serial();
    let runs: Vec<Runs> = (0..3).map(|_| Arc::default()).collect();
    let mut c = Container::new(ContainerConfig {
        lock_memory: false,
        prefault_stack: 64 * 1024,
        cores: Some(vec![0]),
        ..ContainerConfig::default()
    });
    for (i, r) in runs.iter().enumerate() {
        let mut w = Worker::new(r.clone());
        if i == 0 {
            w.spins = vec![(50, 100)];
        }
        c.add(
            ComponentSpec::new(&format!("o{i}"), fifo(2, 20, MigrationPolicy::Migrate)),
            Box::new(w),
        )
        .unwrap();
    }
    c.initialize().unwrap();
    c.start().unwrap();
    assert!(wait_until(Duration::from_secs(30), || runs[1]
        .lock()
        .unwrap()
        .len()
        >= 2 * 250));
    c.stop().unwrap();
    let r = c.report();
    assert_eq!(r.overruns.len(), 1);
    let OverrunAction::Migrated {
        from_core,
        to_core,
        demoted_offender,
        ..
    } = &r.overruns[0].action
    else {
        panic!("{:?}", r.overruns[0].action);
    };
    assert_eq!((*from_core, *to_core), (Some(0), Some(0)));
    let fifo_obtained = r.executors[0]
        .obtained
        .as_ref()
        .is_some_and(|o| o.policy == rt_executor::SchedPolicy::Fifo);
    assert_eq!(
        *demoted_offender, fifo_obtained,
        "demotion happens exactly when FIFO was obtained"
    );
    if fifo_obtained {
        // With the offender demoted, the moved members preempt it on the shared core.
        let w0 = runs[0].lock().unwrap().clone();
        let spin_start = w0
            .iter()
            .filter(|x| x.1 == Callback::Execute)
            .nth(49)
            .unwrap()
            .2;
        let v = runs[1].lock().unwrap().clone();
        let during = v
            .iter()
            .filter(|x| {
                x.1 == Callback::Execute && x.2 > spin_start && x.2 < spin_start + 100_000_000
            })
            .count();
        assert!(
            during >= 15,
            "moved members ran {during} cycles during the 100 ms overrun"
        );
    }
}

#[test]
fn an_offender_that_never_returns_does_not_block_the_others_or_stop() {
    let _serial = serial();
    let runs: Vec<Runs> = (0..3).map(|_| Arc::default()).collect();
    let hold = Arc::new(AtomicBool::new(true));
    let mut c = Container::new(ContainerConfig {
        lock_memory: false,
        prefault_stack: 64 * 1024,
        request_timeout: Duration::from_millis(300),
        ..ContainerConfig::default()
    });
    for (i, r) in runs.iter().enumerate() {
        let mut w = Worker::new(r.clone());
        if i == 2 {
            w.hold = Some((30, hold.clone()));
        }
        c.add(
            ComponentSpec::new(&format!("n{i}"), fifo(2, 20, MigrationPolicy::Migrate)),
            Box::new(w),
        )
        .unwrap();
    }
    c.initialize().unwrap();
    c.start().unwrap();
    assert!(wait_until(Duration::from_secs(30), || !c
        .overruns()
        .is_empty()));
    let n0 = runs[0].lock().unwrap().len();
    assert!(wait_until(Duration::from_secs(30), || runs[0]
        .lock()
        .unwrap()
        .len()
        >= n0 + 100));
    // n2 is still inside on_execute: stopping it times out; the others stop; stop returns.
    let err = c.stop().unwrap_err().to_string();
    assert!(err.contains("n2") && err.contains("busy"), "{err}");
    assert_eq!(c.state("n0"), Some(State::Inactive));
    assert_eq!(c.state("n1"), Some(State::Inactive));
    assert_eq!(c.state("n2"), Some(State::Active));
    assert_eq!(c.stop_failures().len(), 1, "{:?}", c.stop_failures());
    hold.store(false, Ordering::Release);
}

#[test]
fn a_thousand_forced_migrations_never_run_a_cycle_twice_nor_miss_one() {
    let _serial = serial();
    let runs: Vec<Runs> = (0..4).map(|_| Arc::default()).collect();
    let mut c = container();
    for (i, r) in runs.iter().enumerate() {
        c.add(
            ComponentSpec::new(&format!("f{i}"), fifo(2, 20, MigrationPolicy::Migrate)),
            Box::new(Worker::new(r.clone())),
        )
        .unwrap();
    }
    c.initialize().unwrap();
    c.start().unwrap();
    let mut name = c.report().executors[0].name.clone();
    let mut rng = 0x2545_f491_4f6c_dd1du64;
    for _ in 0..1000 {
        // Move at arbitrary points of the cycle: between 0 and 3 ms apart.
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        std::thread::sleep(Duration::from_micros(rng % 3000));
        name = c.rehome(&name, None).unwrap();
    }
    std::thread::sleep(Duration::from_millis(20));
    c.stop().unwrap();
    let r = c.report();
    assert!(r.executors.len() >= 1001);
    assert!(
        r.components
            .iter()
            .all(|x| x.executor.as_deref() == Some(name.as_str()))
    );
    let skipped = total_skipped(&c);
    for (i, rr) in runs.iter().enumerate() {
        let v = rr.lock().unwrap().clone();
        let gaps = check_runs(&format!("f{i}"), &v);
        assert!(
            gaps <= skipped,
            "f{i}: {gaps} cycles missed, only {skipped} releases skipped"
        );
        assert!(v.len() >= 2 * 500);
    }
    // All members ran the same cycles: none missed one the others ran.
    let cycles = |v: &Runs| -> Vec<u64> {
        v.lock()
            .unwrap()
            .iter()
            .filter(|x| x.1 == Callback::Update)
            .map(|x| x.0)
            .collect()
    };
    let c0 = cycles(&runs[0]);
    for rr in &runs[1..] {
        let ci = cycles(rr);
        let n = c0.len().min(ci.len());
        assert_eq!(&c0[..n - 1], &ci[..n - 1]);
    }
}

// ------------------------------------------------------------------------------------------
// The CPU latency request
// ------------------------------------------------------------------------------------------

/// The kernel's aggregate PM QoS CPU latency request (µs), as `/dev/cpu_dma_latency` reads.
fn cpu_latency_now() -> Option<i32> {
    let b = std::fs::read("/dev/cpu_dma_latency").ok()?;
    Some(i32::from_ne_bytes(b.get(..4)?.try_into().ok()?))
}

#[test]
fn a_container_with_a_realtime_executor_holds_the_cpu_latency_request_while_it_lives() {
    let _g = serial();
    let before = cpu_latency_now();
    let mut fifo = PeriodicSpec::new(Duration::from_millis(1), 10);
    fifo.on_overrun = rt_executor::MigrationPolicy::Ignore;
    let mut c = Container::new(ContainerConfig {
        lock_memory: false,
        prefault_stack: 64 * 1024,
        cpu_latency: Some(Duration::ZERO),
        ..ContainerConfig::default()
    });
    c.add(
        ComponentSpec::new("q", ExecutionMode::Periodic(fifo)),
        Box::new(Quiet(0)),
    )
    .unwrap();
    c.initialize().unwrap();
    c.start().unwrap();
    let host = c.report().host;
    match host.cpu_latency_us {
        Some(us) => {
            assert_eq!(us, 0);
            // Granted: the kernel's aggregate request is now 0 µs.
            if let Some(now) = cpu_latency_now() {
                assert_eq!(now, 0);
            }
        }
        None => {
            // Denied (not root): said once, in the report's warnings.
            assert!(
                host.warnings
                    .iter()
                    .any(|w| w.contains("/dev/cpu_dma_latency")),
                "{:?}",
                host.warnings
            );
            println!(
                "SKIPPED: the CPU latency request was denied here: {:?}",
                host.warnings
            );
        }
    }
    c.stop().unwrap();
    c.destroy().unwrap();
    let held = host.cpu_latency_us.is_some();
    drop(c);
    // Dropped: withdrawn; the aggregate is what it was before (when nobody else held 0).
    if held && before.is_some_and(|b| b != 0) {
        assert_eq!(cpu_latency_now(), before);
    }

    // SCHED_OTHER executors only: no request.
    let mut c = container();
    c.add(
        ComponentSpec::new("o", periodic(1000, 0)),
        Box::new(Quiet(0)),
    )
    .unwrap();
    c.initialize().unwrap();
    c.start().unwrap();
    assert_eq!(c.report().host.cpu_latency_us, None);
    c.stop().unwrap();
}
