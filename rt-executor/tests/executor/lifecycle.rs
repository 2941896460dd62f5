//! The lifecycle: every state and request, and a panic contained to its component.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rt_executor::{
    Callback, Component, ComponentError, ComponentResult, ComponentSpec, Container, Context,
    ExecutionMode, Fault, LifecycleError, Request, State,
};

use crate::common::*;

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

#[test]
fn an_executor_asleep_until_a_distant_release_stops_at_once() {
    // A one-hour period: the executor sleeps until a release up to an hour away.
    // A stop request wakes it; before, the stop waited out the request timeout and reported the
    // executor as left running.
    let trace: Trace = Arc::default();
    let mut c = container();
    c.add(
        ComponentSpec::new("hourly", periodic(3_600_000_000, 10)),
        Box::new(Tracer {
            name: "hourly",
            trace: trace.clone(),
        }),
    )
    .unwrap();
    c.initialize().unwrap();
    c.start().unwrap();
    assert_eq!(c.state("hourly"), Some(State::Active));
    // Its first release is aligned to a multiple of the hour: the thread is asleep for it (or
    // about to be; either way the stop must not wait for the release).
    std::thread::sleep(Duration::from_millis(100));
    c.stop().unwrap();
    assert!(c.stop_failures().is_empty(), "{:?}", c.stop_failures());
    assert_eq!(c.state("hourly"), Some(State::Inactive));
    let t = trace.lock().unwrap();
    assert!(t.iter().any(|x| x.1 == Callback::Stop), "{t:?}");
    assert!(
        !t.iter().any(|x| x.1 == Callback::Execute && x.2 > 0),
        "no cycle past the first release: {t:?}"
    );
}

// ------------------------------------------------------------------------------------------
// Properties changed at runtime
// ------------------------------------------------------------------------------------------

/// Runs with a `gain` property; refuses a negative gain; remembers what it saw.
struct Tunable {
    gain_seen_by_cycle: Arc<Mutex<Vec<String>>>,
    changes: Arc<Mutex<Vec<(String, String, String)>>>,
}

impl Component for Tunable {
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        if let Some(g) = ctx.properties().get("gain") {
            let mut seen = self.gain_seen_by_cycle.lock().unwrap();
            if seen.last().map(String::as_str) != Some(g) {
                seen.push(g.to_string());
            }
        }
        Ok(())
    }
    fn on_property_changed(
        &mut self,
        ctx: &mut Context,
        name: &str,
        value: &str,
    ) -> ComponentResult {
        let old = ctx.properties().get(name).unwrap_or("").to_string();
        self.changes
            .lock()
            .unwrap()
            .push((name.to_string(), old, value.to_string()));
        if name == "gain" && value.trim().starts_with('-') {
            return Err(ComponentError::Failed("the gain must not be negative"));
        }
        Ok(())
    }
}

#[test]
fn a_property_changed_at_runtime_is_seen_by_the_component_which_may_refuse_it() {
    let seen = Arc::new(Mutex::new(Vec::new()));
    let changes = Arc::new(Mutex::new(Vec::new()));
    let mut c = Container::new(Default::default());
    let mut props = rt_executor::Properties::new();
    props.set("gain", "double", "1.5");
    c.add(
        ComponentSpec::new("tuned", periodic(1_000, 10)).with_properties(props),
        Box::new(Tunable {
            gain_seen_by_cycle: seen.clone(),
            changes: changes.clone(),
        }),
    )
    .unwrap();
    c.initialize().unwrap();
    c.start().unwrap();
    let wait_seen = |want: &str| {
        let t0 = std::time::Instant::now();
        while !seen.lock().unwrap().iter().any(|g| g == want) {
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "the cycle never saw gain {want}"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    wait_seen("1.5");
    c.set_property("tuned", "gain", "2.25").unwrap();
    wait_seen("2.25");
    // Refused by the component: the property keeps its value.
    let e = c.set_property("tuned", "gain", "-1").unwrap_err();
    assert!(e.to_string().contains("must not be negative"), "{e}");
    // Refused by its type before the component is asked.
    let e = c.set_property("tuned", "gain", "fast").unwrap_err();
    assert!(e.to_string().contains("not a valid double"), "{e}");
    assert_eq!(c.properties("tuned").unwrap().get("gain"), Some("2.25"));
    // A new property (no type: any text) is accepted by default rules and stored.
    c.set_property("tuned", "label", "left wheel").unwrap();
    assert_eq!(
        c.properties("tuned").unwrap().get("label"),
        Some("left wheel")
    );
    assert!(matches!(
        c.set_property("nobody", "gain", "1"),
        Err(rt_executor::slot::PropertyChangeError::NoSuchComponent(_))
    ));
    c.stop().unwrap();
    c.destroy().unwrap();
    let changes = changes.lock().unwrap().clone();
    assert_eq!(
        changes,
        vec![
            ("gain".into(), "1.5".into(), "2.25".into()),
            ("gain".into(), "2.25".into(), "-1".into()),
            ("label".into(), "".into(), "left wheel".into()),
        ]
    );
    assert_eq!(
        *seen.lock().unwrap(),
        vec!["1.5".to_string(), "2.25".to_string()]
    );
}
