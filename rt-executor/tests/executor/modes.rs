//! Execution modes: non-periodic and passive components, and how executors are formed.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use rt_executor::{
    Component, ComponentResult, ComponentSpec, Context, ExecutionMode, PeriodicSpec, Request,
};

use crate::common::*;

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
