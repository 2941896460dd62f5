//! Three periodic components at 1 kHz sharing one executor, for 5 s.
//!
//! `cargo run --release --example two_phase` prints, per executor, the scheduling policy and
//! priority obtained, the core, the cycles run, the wakeup latency percentiles, the cycle time and
//! the deadline misses, then one line per component.

use std::time::Duration;

use rt_executor::{
    Component, ComponentResult, ComponentSpec, Container, ContainerConfig, Context, ExecutionMode,
    PeriodicSpec,
};

/// A simulated incremental encoder on a motor shaft turning at a fixed speed.
struct Encoder {
    counts: i64,
}

impl Component for Encoder {
    fn on_execute(&mut self, _ctx: &mut Context) -> ComponentResult {
        self.counts += 12;
        Ok(())
    }
}

/// A PI speed controller (its output is computed in phase 1, applied in phase 2).
struct SpeedController {
    integral: f64,
    command: f64,
    last: f64,
}

impl Component for SpeedController {
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        let t = ctx.cycle().index as f64 * 1e-3;
        let error = (t * 0.5).sin() - self.last;
        self.integral += error * 1e-3;
        self.command = 2.0 * error + 0.5 * self.integral;
        Ok(())
    }
    fn on_update(&mut self, _ctx: &mut Context) -> ComponentResult {
        self.last += self.command * 1e-3;
        Ok(())
    }
}

/// A first-order motor model.
struct Motor {
    speed: f64,
}

impl Component for Motor {
    fn on_execute(&mut self, _ctx: &mut Context) -> ComponentResult {
        self.speed += (1.0 - self.speed) * 0.01;
        Ok(())
    }
}

fn main() -> anyhow::Result<()> {
    let mut container = Container::new(ContainerConfig::default());
    let mode = ExecutionMode::Periodic(PeriodicSpec::new(Duration::from_millis(1), 80));
    container.add(
        ComponentSpec::new("encoder", mode),
        Box::new(Encoder { counts: 0 }),
    )?;
    container.add(
        ComponentSpec::new("controller", mode),
        Box::new(SpeedController {
            integral: 0.0,
            command: 0.0,
            last: 0.0,
        }),
    )?;
    container.add(
        ComponentSpec::new("motor", mode),
        Box::new(Motor { speed: 0.0 }),
    )?;
    for plan in container.plan() {
        println!(
            "executor {}: period {:?}, {} priority {}, core {:?}, members {}",
            plan.config.name,
            plan.config.period,
            plan.config.policy,
            plan.config.priority,
            plan.config.core,
            plan.members.join(", ")
        );
    }
    container.initialize()?;
    container.start()?;
    std::thread::sleep(Duration::from_secs(5));
    container.stop()?;
    let report = container.report();
    println!("host: {}", report.host.summary());
    for e in &report.executors {
        let (policy, prio, core) = match &e.obtained {
            Some(o) => (o.policy.to_string(), o.priority, o.core),
            None => ("not started".into(), 0, None),
        };
        let misses: u64 = report
            .components
            .iter()
            .filter(|c| c.executor.as_deref() == Some(&e.name))
            .map(|c| c.counters.deadline_misses)
            .sum();
        println!("executor {}", e.name);
        println!("  obtained: {policy} priority {prio}, core {core:?}");
        println!(
            "  cycles {}, late cycles {}, skipped releases {}, member deadline misses {misses}",
            e.cycles, e.late_cycles, e.skipped_releases
        );
        println!(
            "  wakeup latency µs: p50 {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1}",
            e.wakeup.p50_us, e.wakeup.p99_us, e.wakeup.p999_us, e.wakeup.max_us
        );
        println!(
            "  cycle time µs:     p50 {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1}",
            e.cycle.p50_us, e.cycle.p99_us, e.cycle.p999_us, e.cycle.max_us
        );
    }
    for c in &report.components {
        println!(
            "component {:<10} {:<8} executions {:>5}  execute p50 {:.2} µs max {:.2} µs  update p50 {:.2} µs  misses {}",
            c.name,
            c.state.to_string(),
            c.counters.executions,
            c.execute.p50_us,
            c.execute.max_us,
            c.update.p50_us,
            c.counters.deadline_misses
        );
    }
    container.destroy()?;
    Ok(())
}
