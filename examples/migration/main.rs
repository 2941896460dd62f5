//! Deadline enforcement: one executor at 1 kHz with 4 members, one of which spins 20 ms every
//! 2 s. At its first overrun the deadline monitor moves the other three to a fresh executor,
//! where they keep their period; the offender stays, alone, and keeps overrunning.
//!
//! `cargo run --release --example migration [--load]` prints one line per overrun (detection
//! latency, what moved where, how soon the moved members ran again), and at the end each
//! executor's wakeup latency and host stalls, and the moved members' deadline misses after the
//! migration. `--load` runs a busy non-realtime neighbour process pinned to every core meanwhile.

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

/// `--busy`: the neighbour process `--load` starts, one per core: a non-realtime spin pinned to
/// its core until killed.
fn busy(core: usize) -> ! {
    let _ = rt_executor::os::pin_current_thread(core);
    let mut x = 0u64;
    loop {
        x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
    }
}

/// Busy neighbour processes, killed when dropped.
struct Load(Vec<std::process::Child>);

impl Load {
    fn start() -> anyhow::Result<Load> {
        let exe = std::env::current_exe()?;
        let mut children = Vec::new();
        for core in rt_executor::os::allowed_cores() {
            children.push(
                std::process::Command::new(&exe)
                    .args(["--busy", &core.to_string()])
                    .spawn()?,
            );
        }
        Ok(Load(children))
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let [flag, core] = args.as_slice()
        && flag == "--busy"
    {
        busy(core.parse()?);
    }
    let load = match args.as_slice() {
        [] => None,
        [flag] if flag == "--load" => Some(Load::start()?),
        _ => anyhow::bail!("usage: migration [--load]"),
    };
    if let Some(l) = &load {
        println!(
            "--load: {} busy non-realtime neighbour processes, one pinned to each core",
            l.0.len()
        );
    }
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
    // Misses of the moved members and host stalls, 2 periods after the first migration.
    let mut after_first: Option<(Instant, HashMap<String, u64>)> = None;
    while started.elapsed() < Duration::from_millis(12_600) {
        std::thread::sleep(Duration::from_millis(2));
        let events = c.overruns();
        for ev in &events[seen..] {
            let t = ev.detected_at_ns.saturating_sub(events[0].detected_at_ns) as f64 / 1e9;
            let what = match &ev.action {
                OverrunAction::Migrated {
                    moved,
                    to_executor,
                    to_core,
                    demoted_offender,
                    ..
                } => {
                    if after_first.is_none() {
                        std::thread::sleep(Duration::from_millis(2));
                        after_first = Some((Instant::now(), misses(&c)));
                    }
                    let m = c
                        .report()
                        .executors
                        .iter()
                        .flat_map(|e| e.migrations.clone())
                        .find(|m| m.detected_at_ns == ev.detected_at_ns);
                    format!(
                        "moved {} to '{to_executor}' (core {}), first cycle {:.1} µs later, regular \
                         releases {:.2} periods after the deadline{}",
                        moved.join(", "),
                        to_core.map_or("-".into(), |c| c.to_string()),
                        m.as_ref()
                            .and_then(|m| m.time_to_first_cycle_us)
                            .unwrap_or(f64::NAN),
                        m.as_ref()
                            .and_then(|m| m.periods_to_resume)
                            .unwrap_or(f64::NAN),
                        if *demoted_offender {
                            "; offender demoted for its cycle"
                        } else {
                            ""
                        }
                    )
                }
                OverrunAction::Alone => "alone on its executor: nothing to move".into(),
                a => format!("{a:?}"),
            };
            println!(
                "[+{t:6.3} s] overrun of '{}' (cycle {}, '{}'): detected {:.1} µs after its deadline; {what}",
                ev.offender, ev.cycle, ev.executor, ev.detection_latency_us
            );
        }
        seen = events.len();
    }
    let end = misses(&c);
    c.stop()?;
    drop(load);
    let report = c.report();
    println!();
    for e in &report.executors {
        println!(
            "executor {:<22} cycles {:>6}  wakeup p50 {:>6.1} p99 {:>6.1} max {:>7.1} µs  host stalls {} (longest {:.1} µs)  members: {}",
            e.name,
            e.cycles,
            e.wakeup.p50_us,
            e.wakeup.p99_us,
            e.wakeup.max_us,
            e.host_stalls,
            e.host_stall_max_us,
            e.members.join(", ")
        );
    }
    let migrations = report
        .overruns
        .iter()
        .filter(|e| matches!(e.action, OverrunAction::Migrated { .. }))
        .count();
    println!(
        "{} overruns, {migrations} migration(s); host stalls {} in all",
        report.overruns.len(),
        report.executors.iter().map(|e| e.host_stalls).sum::<u64>()
    );
    if let Some((at, after)) = after_first {
        let window = at.elapsed().as_secs_f64();
        let moved_stalls: u64 = report
            .executors
            .iter()
            .filter(|e| e.members.iter().any(|m| others.contains(&m.as_str())))
            .map(|e| e.host_stalls)
            .sum();
        let line: Vec<String> = others
            .iter()
            .map(|n| {
                format!(
                    "{n} {}",
                    end.get(*n).copied().unwrap_or(0) - after.get(*n).copied().unwrap_or(0)
                )
            })
            .collect();
        println!(
            "moved members' deadline misses over the {window:.1} s after the migration: {} \
             (host stalls of their executor over the whole run: {moved_stalls})",
            line.join(", ")
        );
    } else {
        println!("no migration happened");
    }
    c.destroy()?;
    Ok(())
}
