//! Deadline enforcement: one executor at 1 kHz with 4 members, one of which spins 20 ms every
//! 2 s. At its first overrun the deadline monitor moves the other three to a fresh executor,
//! where they keep their period; the offender stays, alone, and keeps overrunning.
//!
//! `cargo run --release --example migration` prints, at each overrun, the others' deadline misses
//! before and after, the detection latency and the migration time, and at the end the moved
//! members' deadline misses over the 10 s after the migration.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use rt_executor::monitor::OverrunAction;
use rt_executor::{
    Component, ComponentResult, ComponentSpec, Container, ContainerConfig, Context, ExecutionMode,
    PeriodicSpec,
};

/// A well-behaved member: a little arithmetic each cycle.
struct Steady {
    acc: f64,
}

impl Component for Steady {
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        self.acc = (self.acc + ctx.cycle().index as f64).sqrt();
        Ok(())
    }
}

/// The offender: every 2000th cycle (2 s at 1 kHz) it spins for 20 ms.
struct Planner;

impl Component for Planner {
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        if ctx.cycle().index % 2000 == 1999 {
            let start = Instant::now();
            while start.elapsed() < Duration::from_millis(20) {
                std::hint::spin_loop();
            }
        }
        Ok(())
    }
}

fn misses(c: &Container) -> HashMap<String, u64> {
    c.report()
        .components
        .into_iter()
        .map(|x| (x.name, x.counters.deadline_misses))
        .collect()
}

fn main() -> anyhow::Result<()> {
    let mut c = Container::new(ContainerConfig::default());
    let mode = ExecutionMode::Periodic(PeriodicSpec::new(Duration::from_millis(1), 80));
    c.add(
        ComponentSpec::new("odometry", mode),
        Box::new(Steady { acc: 0.0 }),
    )?;
    c.add(ComponentSpec::new("planner", mode), Box::new(Planner))?;
    c.add(
        ComponentSpec::new("controller", mode),
        Box::new(Steady { acc: 1.0 }),
    )?;
    c.add(
        ComponentSpec::new("safety", mode),
        Box::new(Steady { acc: 2.0 }),
    )?;
    c.initialize()?;
    c.start()?;
    let started = Instant::now();
    let others = ["odometry", "controller", "safety"];
    let mut seen = 0;
    let mut before_first: Option<HashMap<String, u64>> = None;
    let mut after_handoff: Option<(Instant, HashMap<String, u64>)> = None;
    let mut last = misses(&c);
    let run_for = Duration::from_millis(12_600);
    while started.elapsed() < run_for {
        std::thread::sleep(Duration::from_millis(2));
        let events = c.overruns();
        if events.len() == seen {
            last = misses(&c);
            continue;
        }
        for ev in &events[seen..] {
            let before = last.clone();
            // Let the moved members run a few cycles on their new executor, then compare.
            std::thread::sleep(Duration::from_millis(30));
            let after = misses(&c);
            let t = started.elapsed().as_secs_f64();
            match &ev.action {
                OverrunAction::Migrated {
                    moved,
                    to_executor,
                    from_core,
                    to_core,
                    demoted_offender,
                } => {
                    let report = c.report();
                    let m = report
                        .executors
                        .iter()
                        .flat_map(|e| e.migrations.iter())
                        .find(|m| m.detected_at_ns == ev.detected_at_ns);
                    println!(
                        "[{t:6.3} s] overrun of '{}' in cycle {} on '{}' (core {:?}): detected {:.1} µs after its deadline",
                        ev.offender, ev.cycle, ev.executor, from_core, ev.detection_latency_us
                    );
                    println!(
                        "           migration: {} -> '{}' (core {:?}); offender demoted until its cycle ends: {}",
                        moved.join(", "),
                        to_executor,
                        to_core,
                        demoted_offender
                    );
                    if let Some(m) = m {
                        println!(
                            "           time to the new executor's first cycle: {:.1} µs; first regular cycle {} starts {:.2} periods after the deadline",
                            m.time_to_first_cycle_us.unwrap_or(f64::NAN),
                            m.resumed_cycle.map_or("-".into(), |k| k.to_string()),
                            m.periods_to_resume.unwrap_or(f64::NAN)
                        );
                    }
                    for n in others {
                        println!(
                            "           {n:<10} deadline misses: before {:>3}, after {:>3}",
                            before.get(n).copied().unwrap_or(0),
                            after.get(n).copied().unwrap_or(0)
                        );
                    }
                    if before_first.is_none() {
                        before_first = Some(before);
                        after_handoff = Some((Instant::now(), after));
                    }
                }
                other => {
                    println!(
                        "[{t:6.3} s] overrun of '{}' in cycle {} on '{}': detected {:.1} µs after its deadline; {}",
                        ev.offender,
                        ev.cycle,
                        ev.executor,
                        ev.detection_latency_us,
                        match other {
                            OverrunAction::Alone =>
                                "it is alone on its executor: nothing to move".to_string(),
                            a => format!("{a:?}"),
                        }
                    );
                    for n in others {
                        println!(
                            "           {n:<10} deadline misses: before {:>3}, after {:>3}",
                            before.get(n).copied().unwrap_or(0),
                            after.get(n).copied().unwrap_or(0)
                        );
                    }
                }
            }
        }
        seen = events.len();
        last = misses(&c);
    }
    let end = misses(&c);
    c.stop()?;
    let report = c.report();
    println!();
    for e in &report.executors {
        println!(
            "executor {:<22} cycles {:>6}  wakeup p50 {:>6.1} µs p99 {:>6.1} µs max {:>7.1} µs  members: {}",
            e.name,
            e.cycles,
            e.wakeup.p50_us,
            e.wakeup.p99_us,
            e.wakeup.max_us,
            e.members.join(", ")
        );
    }
    if let Some((at, after)) = after_handoff {
        let window = at.elapsed().as_secs_f64();
        println!(
            "moved members' deadline misses over the {window:.1} s after the migration (from 30 ms after it):"
        );
        for n in others {
            println!(
                "  {n:<10} {}",
                end.get(n).copied().unwrap_or(0) - after.get(n).copied().unwrap_or(0)
            );
        }
    } else {
        println!("no migration happened");
    }
    c.destroy()?;
    Ok(())
}
