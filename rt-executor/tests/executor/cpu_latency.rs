//! The PM QoS CPU latency request a realtime container holds.

use std::time::Duration;

use rt_executor::{ComponentSpec, Container, ContainerConfig, ExecutionMode, PeriodicSpec};

use crate::common::*;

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
            // The grant is what the test is about: CI (`CI=true`) must run it where it is
            // granted (as root).
            assert!(
                std::env::var("CI").as_deref() != Ok("true"),
                "CI=true and the CPU latency request was denied (the test needs root): {:?}",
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
