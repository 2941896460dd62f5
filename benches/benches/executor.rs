//! Executor overhead per member per cycle.
//!
//! A stepped executor runs the real two-phase cycle (claim of each member's slot, state check,
//! cycle bookkeeping, two clock reads and a histogram record per callback, deadline and budget
//! accounting) over N members whose callbacks are empty, on the benchmark's thread. The time of
//! one cycle divided by N is the platform's overhead per member per cycle.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rt_executor::{
    Component, ComponentResult, ComponentSpec, Container, ContainerConfig, Context, ExecutionMode,
    PeriodicSpec,
};

struct Empty;
impl Component for Empty {
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        black_box(ctx.cycle().index);
        Ok(())
    }
}

fn stepped(n: usize) -> (Container, rt_executor::executor::SteppedExecutor) {
    let mut c = Container::new(ContainerConfig {
        lock_memory: false,
        ..ContainerConfig::default()
    });
    let mode = ExecutionMode::Periodic(PeriodicSpec::new(Duration::from_millis(1), 50));
    for i in 0..n {
        c.add(ComponentSpec::new(&format!("m{i}"), mode), Box::new(Empty))
            .expect("add member");
    }
    c.initialize().expect("initialize");
    let s = c.stepped().expect("stepped executor");
    c.start_components().expect("start");
    (c, s)
}

fn overhead(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("executor_cycle");
    for n in [1usize, 4, 16, 64] {
        let (_c, mut s) = stepped(n);
        // Throughput in members: criterion prints time per member per cycle as "elements".
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("members", n), &n, |b, _| {
            b.iter(|| black_box(s.step()))
        });
    }
    g.finish();
}

criterion_group!(benches, overhead);
criterion_main!(benches);
