//! Deadline enforcement: detection while running, migration, policies.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rt_executor::MigrationPolicy;
use rt_executor::monitor::OverrunAction;
use rt_executor::{
    Callback, Component, ComponentResult, ComponentSpec, Container, ContainerConfig, Context,
    ExecutionMode, PeriodicSpec, State,
};

use crate::common::*;

// ------------------------------------------------------------------------------------------
// Deadline enforcement: detection while running, migration, policies
// ------------------------------------------------------------------------------------------

/// What a member did: (cycle, callback, time ns).
type Runs = Arc<Record>;

/// A member's record. The test thread polls `len` without taking the lock: an ordinary thread
/// preempted while holding it would block the realtime member that records next (a priority
/// inversion that reads as a late successor); the log is preallocated so that recording never
/// reallocates inside a cycle.
struct Record {
    log: Mutex<Vec<(u64, Callback, u64)>>,
    len: AtomicUsize,
}

impl Default for Record {
    fn default() -> Self {
        Record {
            log: Mutex::new(Vec::with_capacity(1 << 16)),
            len: AtomicUsize::new(0),
        }
    }
}

impl Record {
    fn push(&self, x: (u64, Callback, u64)) {
        let mut g = self.log.lock().unwrap();
        g.push(x);
        self.len.store(g.len(), Ordering::Release);
    }
    /// Entries so far, without the lock.
    fn len(&self) -> usize {
        self.len.load(Ordering::Acquire)
    }
    fn lock(&self) -> std::sync::LockResult<std::sync::MutexGuard<'_, Vec<(u64, Callback, u64)>>> {
        self.log.lock()
    }
}

/// A member that records its cycles and, when told, spins (burns CPU) or sleeps (leaves the CPU)
/// in `on_execute`.
struct Worker {
    runs: Runs,
    /// Spin this many ms at these execution counts (1-based).
    spins: Vec<(u64, u64)>,
    /// Sleep this many ms at these execution counts (1-based).
    sleeps: Vec<(u64, u64)>,
    /// Set when the execution of this count (1-based) begins, which then sleeps this long.
    nap: Option<(u64, Duration, Arc<AtomicBool>)>,
    /// Or spin while this flag is set (checked at execution `hold_at`).
    hold: Option<(u64, Arc<AtomicBool>)>,
    executions: u64,
}

impl Worker {
    fn new(runs: Runs) -> Self {
        Worker {
            runs,
            spins: Vec::new(),
            sleeps: Vec::new(),
            nap: None,
            hold: None,
            executions: 0,
        }
    }
}

/// Burns `d` of this thread's own CPU time (its CPU clock, not the wall clock): an overrun made
/// this way is one by the executor's definition (the member's own execution exceeds its budget)
/// however long other threads of the host keep it off the CPU meanwhile, so that a busy host
/// cannot turn it into a host stall or shorten it below the budget.
fn spin_for(d: Duration) {
    let cpu = || {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid timespec for the call to write.
        unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
        Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
    };
    let t = cpu();
    while cpu() - t < d {
        std::hint::spin_loop();
    }
}

impl Component for Worker {
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        self.executions += 1;
        let now = ctx.now().as_nanos();
        self.runs.push((ctx.cycle().index, Callback::Execute, now));
        if let Some(&(_, ms)) = self.spins.iter().find(|(at, _)| *at == self.executions) {
            spin_for(Duration::from_millis(ms));
        }
        if let Some(&(_, ms)) = self.sleeps.iter().find(|(at, _)| *at == self.executions) {
            std::thread::sleep(Duration::from_millis(ms));
        }
        if let Some((at, d, entered)) = &self.nap
            && *at == self.executions
        {
            entered.store(true, Ordering::Release);
            std::thread::sleep(*d);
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
        self.runs.push((ctx.cycle().index, Callback::Update, now));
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
    let missing: Vec<u64> = execs
        .iter()
        .filter(|k| updates.binary_search(k).is_err())
        .copied()
        .collect();
    assert!(
        missing.len() <= 1,
        "{name}: executed cycles never updated: {missing:?}"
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
        runs[0].len() >= 2 * 400 && runs[1].len() >= 2 * 200
    }));
    c.stop().unwrap();
    let r = c.report();
    // Only the member that burnt CPU past its deadline is an offender, once. On a busy host the
    // executors may also have been kept off the CPU past a deadline: those are host stalls,
    // counted per executor and never a migration.
    let stalls: Vec<(&str, u64, f64)> = r
        .executors
        .iter()
        .map(|e| (e.name.as_str(), e.host_stalls, e.host_stall_max_us))
        .collect();
    assert_eq!(
        r.overruns.len(),
        1,
        "overruns {:?}; host stalls {stalls:?}",
        r.overruns
    );
    let ev = &r.overruns[0];
    assert_eq!(ev.offender, "w1", "host stalls {stalls:?}");
    assert_eq!(ev.executor, original);
    let migrations: usize = r.executors.iter().map(|e| e.migrations.len()).sum();
    assert_eq!(migrations, 1, "a host stall never migrates: {stalls:?}");
    for e in &r.executors {
        assert!(e.host_stall_total_us >= e.host_stall_max_us, "{e:?}");
        assert_eq!(e.host_stalls == 0, e.host_stall_total_us == 0.0, "{e:?}");
    }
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
    // Detected once the deadline had passed, and the latency is that difference.
    assert!(ev.detected_at_ns >= ev.deadline_ns, "{ev:?}");
    assert_eq!(
        ev.detection_latency_us,
        (ev.detected_at_ns - ev.deadline_ns) as f64 / 1e3,
        "{ev:?}"
    );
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
        runs[3].len() >= 2 * 150 && runs[0].len() >= 2 * 150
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
fn a_member_off_the_cpu_past_its_deadline_is_a_host_stall_not_an_overrun() {
    let _serial = serial();
    let runs: Vec<Runs> = (0..3).map(|_| Arc::default()).collect();
    let mut c = container();
    for (i, r) in runs.iter().enumerate() {
        let mut w = Worker::new(r.clone());
        if i == 1 {
            // 20 ms asleep in on_execute at a 2 ms deadline: late, but not by its own execution.
            w.sleeps = vec![(50, 20)];
        }
        c.add(
            ComponentSpec::new(&format!("h{i}"), fifo(2, 20, MigrationPolicy::Migrate)),
            Box::new(w),
        )
        .unwrap();
    }
    c.initialize().unwrap();
    c.start().unwrap();
    let original = c.report().executors[0].name.clone();
    assert!(wait_until(Duration::from_secs(30), || runs
        .iter()
        .all(|r| r.len() >= 2 * 150)));
    c.stop().unwrap();
    let r = c.report();
    let e = r.executors.iter().find(|e| e.name == original).unwrap();
    assert!(r.overruns.is_empty(), "{:?}", r.overruns);
    assert_eq!(r.executors.len(), 1, "nothing moved");
    assert!(e.migrations.is_empty());
    assert!(e.host_stalls >= 1, "{e:?}");
    assert!(e.host_stall_max_us > 0.0 && e.host_stall_total_us >= e.host_stall_max_us);
    for comp in &r.components {
        assert_eq!(comp.executor.as_deref(), Some(original.as_str()));
        assert_eq!(comp.counters.overruns, 0, "{}", comp.name);
    }
    let h1 = r.components.iter().find(|x| x.name == "h1").unwrap();
    assert!(
        h1.counters.deadline_misses >= 1,
        "the late cycle is still a miss"
    );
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
    assert!(wait_until(Duration::from_secs(30), || runs[0].len() >= 2 * 220));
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
    let n1 = runs[1].len();
    assert!(wait_until(Duration::from_secs(30), || runs[1].len() >= n1 + 40));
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
    assert!(wait_until(Duration::from_secs(30), || runs[1].len() >= 2 * 250));
    c.stop().unwrap();
    let r = c.report();
    assert_eq!(
        r.overruns.len(),
        1,
        "{:?}; host stalls {:?}",
        r.overruns,
        r.executors
            .iter()
            .map(|e| (&e.name, e.host_stalls, e.host_stall_max_us))
            .collect::<Vec<_>>()
    );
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
        let around: Vec<i64> = v
            .iter()
            .filter(|x| x.1 == Callback::Execute)
            .map(|x| (x.2 as i64 - spin_start as i64) / 1000)
            .filter(|&us| us > -5_000 && us < 200_000)
            .collect();
        assert!(
            during >= 15,
            "moved members ran {during} cycles during the 100 ms overrun; o1's executes around \
             it (µs from its start) {around:?}; overrun detected {} µs after the spin began: \
             {:?}; migration {:?}; executors {:?}",
            (r.overruns[0].detected_at_ns as i64 - spin_start as i64) / 1000,
            r.overruns[0],
            r.executors[0].migrations,
            r.executors
                .iter()
                .map(|e| (&e.name, &e.obtained, e.host_stalls, e.host_stall_max_us))
                .collect::<Vec<_>>()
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
    let n0 = runs[0].len();
    assert!(wait_until(Duration::from_secs(30), || runs[0].len() >= n0 + 100));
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
fn a_successor_completes_the_cycle_of_a_member_its_predecessor_still_holds() {
    let _serial = serial();
    let runs: Vec<Runs> = (0..2).map(|_| Arc::default()).collect();
    let entered = Arc::new(AtomicBool::new(false));
    let mut c = container();
    for (i, r) in runs.iter().enumerate() {
        let mut w = Worker::new(r.clone());
        if i == 0 {
            // Inside on_execute of its 50th cycle, off the CPU for 5 deadlines.
            w.nap = Some((50, Duration::from_millis(10), entered.clone()));
        }
        c.add(
            ComponentSpec::new(&format!("g{i}"), fifo(2, 20, MigrationPolicy::Migrate)),
            Box::new(w),
        )
        .unwrap();
    }
    c.initialize().unwrap();
    c.start().unwrap();
    let original = c.report().executors[0].name.clone();
    assert!(wait_until(Duration::from_secs(30), || entered.load(Ordering::Acquire)));
    // The old executor is inside g0's on_execute: the successor starts on that cycle, past its
    // deadline, while its predecessor still holds g0.
    let name = c.rehome(&original, None).unwrap();
    assert!(wait_until(Duration::from_secs(30), || runs
        .iter()
        .all(|r| r.len() >= 2 * 100)));
    c.stop().unwrap();
    let r = c.report();
    assert!(r.overruns.is_empty(), "{:?}", r.overruns);
    let g0 = runs[0].lock().unwrap().clone();
    let nap_cycle = g0
        .iter()
        .filter(|x| x.1 == Callback::Execute)
        .nth(49)
        .unwrap()
        .0;
    assert!(
        g0.contains_update(nap_cycle),
        "g0's on_update of the interrupted cycle {nap_cycle} was lost"
    );
    for comp in &r.components {
        assert_eq!(comp.executor.as_deref(), Some(name.as_str()));
        assert_eq!(comp.counters.contention_skips, 0, "{}", comp.name);
    }
    let skipped = total_skipped(&c);
    for (i, rr) in runs.iter().enumerate() {
        let v = rr.lock().unwrap().clone();
        assert!(check_runs(&format!("g{i}"), &v) <= skipped);
    }
}

#[test]
fn back_to_back_rehomes_start_where_the_predecessor_is_due() {
    // A successor rehomed again before its thread first ran must hand over the cycle it was
    // given, not cycle 0 (which would let its own successor jump ahead of the interrupted cycle).
    let _serial = serial();
    let runs: Vec<Runs> = (0..3).map(|_| Arc::default()).collect();
    let mut c = container();
    for (i, r) in runs.iter().enumerate() {
        c.add(
            ComponentSpec::new(&format!("b{i}"), fifo(2, 20, MigrationPolicy::Migrate)),
            Box::new(Worker::new(r.clone())),
        )
        .unwrap();
    }
    c.initialize().unwrap();
    c.start().unwrap();
    let mut name = c.report().executors[0].name.clone();
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    for _ in 0..200 {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        std::thread::sleep(Duration::from_micros(rng % 2500));
        for _ in 0..3 {
            name = c.rehome(&name, None).unwrap();
        }
    }
    assert!(wait_until(Duration::from_secs(30), || runs
        .iter()
        .all(|r| r.len() >= 2 * 300)));
    c.stop().unwrap();
    let r = c.report();
    assert!(r.overruns.is_empty(), "{:?}", r.overruns);
    let skipped = total_skipped(&c);
    let all: Vec<Vec<(u64, Callback, u64)>> =
        runs.iter().map(|r| r.lock().unwrap().clone()).collect();
    for (i, v) in all.iter().enumerate() {
        let gaps = check_runs(&format!("b{i} ({:?})", r.components[i].counters), v);
        assert!(
            gaps <= skipped,
            "b{i}: {gaps} cycles missed, {skipped} skipped"
        );
    }
    let updated = |v: &[(u64, Callback, u64)]| -> Vec<u64> {
        v.iter()
            .filter(|x| x.1 == Callback::Update)
            .map(|x| x.0)
            .collect()
    };
    let u0 = updated(&all[0]);
    for v in &all[1..] {
        let ui = updated(v);
        let n = u0.len().min(ui.len()) - 1;
        let j = (0..n).find(|&j| u0[j] != ui[j]).unwrap_or(n);
        assert!(
            j == n,
            "members ran different cycles from index {j}: {:?} vs {:?}",
            &u0[j.saturating_sub(3)..(j + 4).min(n)],
            &ui[j.saturating_sub(3)..(j + 4).min(n)]
        );
    }
}

trait UpdateRecord {
    fn contains_update(&self, k: u64) -> bool;
}
impl UpdateRecord for Vec<(u64, Callback, u64)> {
    fn contains_update(&self, k: u64) -> bool {
        self.iter().any(|x| x.0 == k && x.1 == Callback::Update)
    }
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
    // Wait for states: the last successor has run a regular cycle, and every member has run 500.
    let last_ran = |c: &Container| {
        c.report()
            .executors
            .iter()
            .any(|e| e.name == name && e.cycles >= 2)
    };
    assert!(wait_until(Duration::from_secs(30), || last_ran(&c)));
    assert!(wait_until(Duration::from_secs(30), || runs
        .iter()
        .all(|r| r.len() >= 2 * 500)));
    c.stop().unwrap();
    let r = c.report();
    assert!(r.executors.len() >= 1001);
    // No member burns CPU: whatever the host did meanwhile, the monitor saw no overrun (and so
    // moved nothing on its own), at most host stalls.
    assert!(
        r.overruns.is_empty(),
        "overruns {:?}; host stalls {}",
        r.overruns,
        r.executors.iter().map(|e| e.host_stalls).sum::<u64>()
    );
    assert!(
        r.components
            .iter()
            .all(|x| x.executor.as_deref() == Some(name.as_str())),
        "final executor {name}; components on {:?}; overruns {:?}",
        r.components
            .iter()
            .map(|x| (x.name.as_str(), x.executor.as_deref()))
            .collect::<Vec<_>>(),
        r.overruns
    );
    let skipped = total_skipped(&c);
    for (i, rr) in runs.iter().enumerate() {
        let v = rr.lock().unwrap().clone();
        let gaps = check_runs(&format!("f{i} ({:?})", r.components[i].counters), &v);
        assert!(
            gaps <= skipped,
            "f{i}: {gaps} cycles missed, only {skipped} releases skipped"
        );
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
        let first = (0..n - 1).find(|&j| c0[j] != ci[j]);
        assert!(
            first.is_none(),
            "updated cycles differ from index {first:?}: {:?} vs {:?}; counters {:?}",
            &c0[first.unwrap_or(0).saturating_sub(3)..(first.unwrap_or(0) + 4).min(n)],
            &ci[first.unwrap_or(0).saturating_sub(3)..(first.unwrap_or(0) + 4).min(n)],
            r.components
                .iter()
                .map(|x| (x.name.as_str(), &x.counters))
                .collect::<Vec<_>>()
        );
    }
}
