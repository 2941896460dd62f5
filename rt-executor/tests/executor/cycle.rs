//! The cycle: the two-phase order of callbacks, no allocation in steady state, absolute releases.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rt_executor::{
    Callback, Component, ComponentResult, ComponentSpec, Context, ExecutionMode, PeriodicSpec,
};

use crate::common::*;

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
    // The probe asks for spin-before-release, so the executor's spin path is measured too.
    let mut probe_mode = periodic(100, 10);
    if let ExecutionMode::Periodic(p) = &mut probe_mode {
        p.spin = Some(Duration::from_micros(30));
    }
    c.add(
        ComponentSpec::new("probe", probe_mode),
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
    // Meanwhile a reader takes a report every few milliseconds, as `opros top` and `opros ls`
    // do through the engine: what it reads must cost the cycle nothing.
    let t0 = std::time::Instant::now();
    let mut polls = 0u64;
    let mut cycles_seen_by_reader = 0;
    while out[1].load(Ordering::Acquire) == 0 {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the probe never finished"
        );
        let r = c.report();
        cycles_seen_by_reader = r.executors[0].cycles;
        polls += 1;
        std::thread::sleep(Duration::from_millis(2));
    }
    c.stop().unwrap();
    let before = out[0].load(Ordering::Acquire);
    let after = out[1].load(Ordering::Acquire);
    assert_eq!(
        after - before,
        0,
        "allocations on the executor thread over {MEASURED} cycles of 4 members, while a reader \
         took {polls} reports"
    );
    assert!(polls > 0 && cycles_seen_by_reader > 0);
    let r = c.report();
    assert_eq!(r.executors.len(), 1);
    assert!(r.executors[0].cycles >= WARMUP + MEASURED);
    assert_eq!(
        r.executors[0].spin_us, 30.0,
        "the longest spin of the members"
    );
    assert_eq!(r.components.len(), 4);
}

#[test]
fn spin_before_release_spins_to_the_release_bounded_and_reports_its_cost() {
    let _serial = serial();
    let trace: Trace = Arc::default();
    let mut c = container();
    let mut spun = periodic(1000, 10);
    if let ExecutionMode::Periodic(p) = &mut spun {
        p.spin = Some(Duration::from_micros(300));
    }
    // More than half the period is bounded to half of it.
    let mut greedy = periodic(2000, 10);
    if let ExecutionMode::Periodic(p) = &mut greedy {
        p.spin = Some(Duration::from_millis(5));
    }
    for (name, mode) in [("spun", spun), ("greedy", greedy)] {
        c.add(
            ComponentSpec::new(name, mode),
            Box::new(Tracer {
                name,
                trace: trace.clone(),
            }),
        )
        .unwrap();
    }
    c.initialize().unwrap();
    c.start().unwrap();
    let executes = |n: &str| {
        trace
            .lock()
            .unwrap()
            .iter()
            .filter(|x| x.0 == n && x.1 == Callback::Execute)
            .count()
    };
    assert!(wait_until(Duration::from_secs(60), || executes("spun")
        >= 500
        && executes("greedy") >= 250));
    c.stop().unwrap();
    let r = c.report();
    let e = |period_ms: f64| {
        r.executors
            .iter()
            .find(|e| e.period_ms == period_ms)
            .unwrap()
            .clone()
    };
    let (a, b) = (e(1.0), e(2.0));
    assert_eq!(a.spin_us, 300.0);
    assert_eq!(b.spin_us, 1000.0, "bounded to half the period");
    for x in [&a, &b] {
        // It spun (a cycle whose thread woke before its release spins the rest of the way:
        // among hundreds, even a busy machine wakes some early), and never more than the bound.
        assert!(x.spin_total_us > 0.0, "{x:?}");
        assert!(
            x.spin_share > 0.0 && x.spin_share <= 0.5 + 1e-9,
            "{}: share {}",
            x.name,
            x.spin_share
        );
        assert!(
            x.spin_total_us <= x.cycles as f64 * x.spin_us + 1.0,
            "{x:?}"
        );
    }
    // Spinning changes when a cycle starts, not the cycle: no release is skipped for it, and
    // every cycle index was run once, in order.
    let t = trace.lock().unwrap();
    let idx: Vec<u64> = t
        .iter()
        .filter(|x| x.0 == "spun" && x.1 == Callback::Execute)
        .map(|x| x.2)
        .collect();
    assert!(idx.windows(2).all(|w| w[1] > w[0]), "cycles in order");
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
