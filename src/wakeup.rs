//! `opros latency`: the executors' wakeup latency, the platform's counterpart of cyclictest.
//!
//! (The module is named for what it measures: the wakeup latency of an executor's release, not
//! the port latencies of the `latency-tests` benchmark.)
//!
//! One empty periodic executor per allowed core (or per chosen core), each pinned to its core with
//! the requested policy and priority, running the platform's real cycle (absolute release,
//! wakeup, two empty phases, statistics). It reports the wakeup latency (actual start − release)
//! in the terms cyclictest uses, so that both can be run on the same machine and compared:
//! `cyclictest -m -p 80 -i 1000 -t -a -D 10s` next to `opros latency --interval 1000 --for 10s
//! --priority 80`.

use std::time::Duration;

use rt_executor::report::ContainerReport;
use rt_executor::stats::{ExecutorHistograms, LatencySummary};
use rt_executor::{
    Component, ComponentResult, ComponentSpec, Container, ContainerConfig, ContainerError, Context,
    CoreSelection, ExecutionMode, PeriodicSpec, SchedPolicy,
};
use serde::Serialize;

/// Options of `opros latency`.
#[derive(Debug, clap::Args)]
pub struct LatencyArgs {
    /// Release interval in µs (cyclictest -i).
    #[arg(long, default_value_t = 1000)]
    pub interval: u64,
    /// How long to measure (e.g. 10s, 1m); `--for` as in `opros run` (`--duration` is kept as
    /// an alias).
    #[arg(long = "for", visible_alias = "duration", default_value = "10s", value_parser = humantime::parse_duration)]
    pub duration: Duration,
    /// SCHED_FIFO priority (cyclictest -p); 0 runs SCHED_OTHER.
    #[arg(long, default_value_t = 80)]
    pub priority: u8,
    /// Scheduling policy: fifo, rr or other.
    #[arg(long, default_value = "fifo")]
    pub policy: String,
    /// Cores to measure (comma-separated); default: every allowed core.
    #[arg(long, value_delimiter = ',')]
    pub cores: Vec<usize>,
    /// Do not lock memory (mlockall is on by default, like cyclictest -m).
    #[arg(long)]
    pub no_mlock: bool,
    /// Spin-before-release in µs: sleep until release − spin, then spin on the clock to the
    /// release (at most half the interval); its CPU cost is reported.
    #[arg(long, default_value_t = 0)]
    pub spin_us: u64,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

struct Empty;

impl Component for Empty {
    fn on_execute(&mut self, _ctx: &mut Context) -> ComponentResult {
        Ok(())
    }
}

#[derive(Serialize)]
struct CoreFigures {
    core: Option<usize>,
    executor: String,
    policy: String,
    priority: u8,
    tid: i32,
    cycles: u64,
    /// CPU time spent spinning before releases, as a share of the periods run.
    spin_cpu_share: f64,
    min_us: f64,
    avg_us: f64,
    p50_us: f64,
    p99_us: f64,
    p999_us: f64,
    max_us: f64,
}

#[derive(Serialize)]
struct LatencyOutput {
    interval_us: u64,
    spin_us: u64,
    duration_s: f64,
    requested_policy: String,
    requested_priority: u8,
    kernel: String,
    preempt_rt: bool,
    /// The kernel's preemption model (none, voluntary, full, lazy, rt), if known.
    preemption: Option<String>,
    memory_locked: bool,
    /// The PM QoS CPU latency request held while measuring (µs), as cyclictest holds one.
    cpu_latency_us: Option<u32>,
    cpu: String,
    warnings: Vec<String>,
    cores: Vec<CoreFigures>,
    overall: CoreFigures,
}

/// Why the measurement could not run.
#[derive(Debug, thiserror::Error)]
pub enum WakeupError {
    /// A bad option.
    #[error("{0}")]
    Usage(String),
    /// The executors could not be set up, started or stopped.
    #[error(transparent)]
    Container(#[from] ContainerError),
    /// The JSON output could not be written.
    #[error("cannot serialise the figures")]
    Json(#[source] serde_json::Error),
}

/// Runs the measurement and prints it.
pub fn run(args: LatencyArgs) -> Result<(), WakeupError> {
    let (policy, priority) = scheduling(&args)?;
    let cores = if args.cores.is_empty() {
        rt_executor::os::allowed_cores()
    } else {
        args.cores.clone()
    };
    let (report, hists) = measure(&args, &cores, policy, priority)?;
    let out = figures(&args, policy, priority, &report, &hists);
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&out).map_err(WakeupError::Json)?
        );
    } else {
        print_table(&out, &report);
    }
    Ok(())
}

/// The policy and priority to measure under (priority 0: `SCHED_OTHER`).
fn scheduling(args: &LatencyArgs) -> Result<(SchedPolicy, u8), WakeupError> {
    if args.interval == 0 {
        return Err(WakeupError::Usage(
            "--interval must be greater than 0 µs".into(),
        ));
    }
    if args.spin_us > args.interval / 2 {
        return Err(WakeupError::Usage(format!(
            "--spin-us {} exceeds half the interval ({} µs): spinning is realtime CPU time, and \
             more would bring the core near the kernel's realtime throttling limit",
            args.spin_us,
            args.interval / 2
        )));
    }
    let policy = SchedPolicy::parse(&args.policy).ok_or_else(|| {
        WakeupError::Usage(format!(
            "unknown policy '{}' (fifo, rr, other)",
            args.policy
        ))
    })?;
    if args.priority == 0 {
        return Ok((SchedPolicy::Other, 0));
    }
    if !policy.priority_range().contains(&args.priority) {
        return Err(WakeupError::Usage(format!(
            "priority {} is outside 1..=99",
            args.priority
        )));
    }
    Ok((policy, args.priority))
}

/// One empty exclusive periodic executor per core, run for the duration.
fn measure(
    args: &LatencyArgs,
    cores: &[usize],
    policy: SchedPolicy,
    priority: u8,
) -> Result<(ContainerReport, Vec<(String, ExecutorHistograms)>), WakeupError> {
    let mut container = Container::new(ContainerConfig {
        lock_memory: !args.no_mlock,
        ..ContainerConfig::default()
    });
    for &core in cores {
        let mut spec = PeriodicSpec::new(Duration::from_micros(args.interval), priority);
        spec.policy = policy;
        spec.exclusive = true;
        spec.core = CoreSelection::Pinned(core);
        spec.spin = (args.spin_us > 0).then(|| Duration::from_micros(args.spin_us));
        container.add(
            ComponentSpec::new(&format!("core{core}"), ExecutionMode::Periodic(spec)),
            Box::new(Empty),
        )?;
    }
    container.initialize()?;
    if !args.json {
        eprintln!(
            "measuring wakeup latency on cores {cores:?}: interval {} µs, {policy} priority {priority}, for {}",
            args.interval,
            humantime::format_duration(args.duration)
        );
    }
    container.start()?;
    std::thread::sleep(args.duration);
    container.stop()?;
    Ok((container.report(), container.executor_histograms()))
}

/// The figures per core and overall, with what the host granted.
fn figures(
    args: &LatencyArgs,
    policy: SchedPolicy,
    priority: u8,
    report: &ContainerReport,
    hists: &[(String, ExecutorHistograms)],
) -> LatencyOutput {
    let figures = |name: &str, s: &LatencySummary| {
        let e = report.executors.iter().find(|e| e.name == name);
        let ob = e.and_then(|e| e.obtained.clone());
        CoreFigures {
            core: ob.as_ref().and_then(|o| o.core),
            executor: name.to_string(),
            policy: ob.as_ref().map_or("-".into(), |o| o.policy.to_string()),
            priority: ob.as_ref().map_or(0, |o| o.priority),
            tid: ob.as_ref().map_or(0, |o| o.tid),
            cycles: s.count,
            spin_cpu_share: e.map_or(0.0, |e| e.spin_share),
            min_us: s.min_us,
            avg_us: s.avg_us,
            p50_us: s.p50_us,
            p99_us: s.p99_us,
            p999_us: s.p999_us,
            max_us: s.max_us,
        }
    };
    let per_core: Vec<CoreFigures> = hists
        .iter()
        .map(|(name, h)| figures(name, &LatencySummary::of(&h.wakeup)))
        .collect();
    let mut all = rt_executor::stats::new_histogram();
    for (_, h) in hists {
        let _ = all.add(&h.wakeup);
    }
    let mut overall = figures("", &LatencySummary::of(&all));
    overall.executor = "all".into();
    overall.policy = per_core.first().map_or("-".into(), |c| c.policy.clone());
    overall.priority = per_core.first().map_or(0, |c| c.priority);
    LatencyOutput {
        interval_us: args.interval,
        spin_us: args.spin_us,
        duration_s: args.duration.as_secs_f64(),
        requested_policy: policy.to_string(),
        requested_priority: priority,
        kernel: report.host.kernel.clone(),
        preempt_rt: report.host.preempt_rt,
        preemption: report.host.preemption.clone(),
        memory_locked: report.host.memory_locked,
        cpu_latency_us: report.host.cpu_latency_us,
        cpu: report.host.cpu.clone(),
        warnings: report
            .host
            .warnings
            .iter()
            .cloned()
            .chain(
                report
                    .executors
                    .iter()
                    .filter_map(|e| e.obtained.as_ref())
                    .flat_map(|o| o.denied.clone()),
            )
            .fold(Vec::new(), |mut v, w| {
                if !v.contains(&w) {
                    v.push(w);
                }
                v
            }),
        cores: per_core,
        overall,
    }
}

/// The figures as a table, cyclictest's columns.
fn print_table(out: &LatencyOutput, report: &ContainerReport) {
    println!("{}", report.host.summary());
    println!(
        "{:<6} {:>7} {:>11} {:>3} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
        "core", "tid", "policy", "pri", "cycles", "min", "avg", "p50", "p99", "p99.9", "max"
    );
    let row = |c: &CoreFigures, label: String| {
        println!(
            "{:<6} {:>7} {:>11} {:>3} {:>9} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.1}",
            label,
            c.tid,
            c.policy,
            c.priority,
            c.cycles,
            c.min_us,
            c.avg_us,
            c.p50_us,
            c.p99_us,
            c.p999_us,
            c.max_us
        )
    };
    for c in &out.cores {
        row(c, c.core.map_or("-".into(), |x| format!("T{x}")));
    }
    row(&out.overall, "all".into());
    println!("(wakeup latency in µs: actual start of the cycle − its absolute release)");
    if out.spin_us > 0 {
        let share = |c: &CoreFigures| format!("{:.1} %", c.spin_cpu_share * 100.0);
        let shares: Vec<String> = out.cores.iter().map(share).collect();
        println!(
            "spin-before-release {} µs: CPU spent spinning per core {}",
            out.spin_us,
            shares.join(", ")
        );
    }
}
