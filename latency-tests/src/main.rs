//! `latency-tests`: reproduces the OPRoS paper's Table 1 through the real component stack and
//! prints it beside the paper's figures.
//!
//! ```text
//! cargo run --release -p latency-tests            # the full table, 3 repeats (≈ 20–25 minutes), into results/
//! cargo run --release -p latency-tests -- --quick # every cell, few samples (≈ 30 s)
//! ```
//!
//! For every cell it generates an application profile with the senders on one node and the
//! receivers on another (same host, remote) or all of them on one node (same engine), runs it
//! through the engine (`<this binary> run app.xml`, i.e. `opros
//! run`: one engine process per node, each this same binary re-executed as `engine`), collects
//! the components' logs and computes the elapsed time of every round. In the same run it
//! measures raw iceoryx2 between two processes and the copy benchmark row. See `README.md` for
//! the method.

mod aggregate;
mod analysis;
mod cells;
mod copy;
mod hostload;
mod netns;
mod output;
mod profile;
mod raw;
mod results;
mod run;
mod targets;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::results::{CopyRow, Results, Status};

/// Reproduces the OPRoS paper's Table 1 (data, event and service ports × 1:1, 1:M, N:1, N:M ×
/// same-engine/same-host/remote × one int / a million ints) through the component stack.
#[derive(Debug, Parser)]
#[command(name = "latency-tests", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Cmd>,
    /// Few samples per cell (every cell is still run): checks that the table is complete.
    #[arg(long)]
    quick: bool,
    /// Where to write table1.md, table1.json and table1.svg. Default: latency-tests/results
    /// for a full run; a temporary directory for --quick and --only (so that the committed
    /// results are only replaced by a full run).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Where to generate the profiles and keep the logs of each run (default: a temporary
    /// directory, removed at the end unless --keep).
    #[arg(long)]
    work: Option<PathBuf>,
    /// Keep the work directory (profiles, logs, engine reports).
    #[arg(long)]
    keep: bool,
    /// Only the runs whose name contains this (e.g. `data-1to1`, `raw`), or one of several
    /// separated by commas (`service,1toM,Nto1,NtoM`); the other cells are reported as skipped.
    #[arg(long)]
    only: Option<String>,
    /// Seconds measured per run (after the warm-up); default 2 (full) or 0.2 (--quick).
    #[arg(long)]
    measure_s: Option<f64>,
    /// Runs of every cell, interleaved (all cells, then all again): a cell's p50 is the median
    /// of its runs' p50s, with their min–max spread. Default 3 (full) or 1 (--quick).
    #[arg(long)]
    repeat: Option<u32>,
    /// Exit with status 1 when a target listed in table1.md is missed (also with --render).
    #[arg(long)]
    check: bool,
    /// No progress bar.
    #[arg(long)]
    no_progress: bool,
    /// Measure nothing: print and write (to --out, default: beside FILE) the table of an
    /// earlier run's table1.json.
    #[arg(long, value_name = "FILE")]
    render: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// One process of a raw iceoryx2 case (started by this binary).
    #[command(hide = true)]
    RawPeer(raw::PeerArgs),
}

fn main() -> ExitCode {
    // This binary is also the engine: `opros run` re-executes the current executable as
    // `<exe> engine --plan ...` for every node.
    let first = std::env::args().nth(1);
    if matches!(
        first.as_deref(),
        Some("engine" | "run" | "check" | "components")
    ) {
        return opros::cli::main(registry());
    }
    let cli = Cli::parse();
    if let Some(Cmd::RawPeer(a)) = &cli.command {
        return match raw::peer(a) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("raw-peer: {e:#}");
                ExitCode::FAILURE
            }
        };
    }
    if let Some(file) = &cli.render {
        return match render(file, cli.out.as_deref(), cli.check) {
            Ok(true) => ExitCode::SUCCESS,
            Ok(false) => ExitCode::FAILURE,
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::FAILURE
            }
        };
    }
    match bench(&cli) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The component types this binary's engines instantiate: the platform's, and the probes.
fn registry() -> rt_executor::registry::Registry {
    let mut r = opros::default_registry();
    latency_tests::probes::register(&mut r);
    r
}

fn render(
    file: &std::path::Path,
    out: Option<&std::path::Path>,
    check: bool,
) -> anyhow::Result<bool> {
    use anyhow::Context as _;
    let bytes = std::fs::read(file).with_context(|| format!("cannot read {}", file.display()))?;
    let results: Results = serde_json::from_slice(&bytes)
        .with_context(|| format!("{} is not a table1.json", file.display()))?;
    let dir = match out {
        Some(d) => d.to_path_buf(),
        None => file
            .parent()
            .map(std::path::Path::to_path_buf)
            .unwrap_or_default(),
    };
    print!("{}", output::text(&results));
    output::write_all(&results, &dir)?;
    println!("\nresults written to {}", dir.display());
    Ok(!check || check_targets(&results))
}

/// `--check`: whether every target holds; prints those that do not.
fn check_targets(results: &Results) -> bool {
    let missed: Vec<_> = results.targets.iter().filter(|t| !t.met).collect();
    for t in &missed {
        eprintln!("target missed: {} — {}", t.target, t.subject);
    }
    if !missed.is_empty() {
        eprintln!(
            "--check: {} of {} targets missed",
            missed.len(),
            results.targets.len()
        );
    }
    missed.is_empty()
}

fn bench(cli: &Cli) -> anyhow::Result<bool> {
    let started = Instant::now();
    let exe = std::env::current_exe()?;
    let timing = timing(cli);
    let repeats = cli.repeat.unwrap_or(if cli.quick { 1 } else { 3 }).max(1);
    let partial = cli.quick || cli.only.is_some();
    let temp = std::env::temp_dir().join(format!("latency-tests-{}", std::process::id()));
    let work = cli.work.clone().unwrap_or_else(|| temp.join("work"));
    let out_dir = match &cli.out {
        Some(d) => d.clone(),
        None if partial => temp.join("results"),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("results"),
    };
    std::fs::create_dir_all(&work)?;
    // The whole benchmark (engines, raw iceoryx2, the copy row) runs under one PM QoS CPU
    // latency request, the one the engines hold themselves while they run realtime executors
    // (0 µs unless OPROS_CPU_LATENCY_US says otherwise), so that every row sees the same idle
    // states.
    let cpu_latency = rt_executor::container::default_cpu_latency()
        .and_then(|max| rt_executor::realtime::hold_cpu_latency(max).ok());
    let load_before = hostload::load_average();
    let cpu_before = hostload::cpu_times();

    let selected = |id: &str| {
        cli.only.as_deref().is_none_or(|f| {
            f.split(',')
                .any(|part| !part.is_empty() && id.contains(part))
        })
    };
    let mut runs: Vec<cells::RunSpec> = cells::all_runs()
        .into_iter()
        .filter(|r| selected(&r.id()))
        .collect();
    let (net, remote_off) = remote_hosts(&mut runs);
    let raws: Vec<raw::RawCase> = raw::RawCase::all()
        .into_iter()
        .filter(|c| selected(&c.id()))
        .collect();

    let pb = progress_bar(
        (runs.len() + raws.len() + 1) as u64 * u64::from(repeats),
        cli.no_progress,
    );
    let mut outcomes = Vec::new();
    let mut raw_outcomes = Vec::new();
    let mut copies = Vec::new();
    let mut copy_obtained = String::new();
    let copy_period = Duration::from_millis(2);
    for rep in 0..repeats {
        let w = work.join(format!("repeat-{}", rep + 1));
        let (o, r) = measure(&exe, &runs, &raws, &w, &timing, net.as_ref(), &pb);
        outcomes.push(o);
        raw_outcomes.push(r);
        pb.set_message("copy benchmark");
        let copy_samples = ((timing.measure.as_nanos() / copy_period.as_nanos()) as usize).max(20);
        let copy_warmup = (timing.warmup.as_nanos() / copy_period.as_nanos()) as usize;
        let (copy, got) = copy::run(copy_warmup.max(5), copy_samples, copy_period);
        copies.push(copy);
        copy_obtained = got;
        pb.inc(1);
    }
    pb.finish_and_clear();
    drop(net);

    let copy_p50: Vec<f64> = copies.iter().map(|c| c.summary().p50_ms).collect();
    let all_cells = results::build_cells(
        &outcomes,
        &raw_outcomes,
        &copy_p50,
        &|s: &cells::RunSpec| selected(&s.id()),
        remote_off.as_deref(),
    );
    let copy_row = copy_row(&copies);
    let raw_rows = results::raw_rows(&raw_outcomes, &all_cells);
    let targets = targets::targets(&all_cells, &copy_row, &raw_rows);
    let flat: Vec<run::RunOutcome> = outcomes.into_iter().flatten().collect();
    let mut host = results::host_of(&flat);
    host.load_before = load_before;
    host.load_after = hostload::load_average();
    let loads = aggregate::repeated(flat.iter().filter_map(|o| o.load));
    host.load_range = loads.spread;
    host.steal_pct = hostload::steal_pct(cpu_before, hostload::cpu_times());
    host.steal_max_run_pct = flat
        .iter()
        .filter_map(|o| o.steal_pct)
        .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))));
    host.raw_obtained = {
        let mut v: Vec<String> = raw_outcomes
            .iter()
            .flatten()
            .flat_map(|o| o.obtained.iter().cloned())
            .collect();
        v.sort();
        v.dedup();
        v
    };
    host.copy_obtained = copy_obtained;
    host.cpu_latency_us = cpu_latency.as_ref().map(|h| h.us());
    if host.cpu.is_empty() {
        let h = rt_executor::realtime::setup_process(false);
        host.cpu = h.cpu;
        host.cores = h.online_cores;
        host.kernel = h.kernel;
        host.preempt_rt = h.preempt_rt;
        host.preemption = h.preemption;
        host.rt_throttling = h.rt_throttling;
    }
    let results = Results {
        title: "OPRoS (2010) Table 1 reproduced through the component stack".into(),
        mode: if cli.quick { "quick" } else { "full" }.into(),
        warmup_s: timing.warmup.as_secs_f64(),
        measure_s: timing.measure.as_secs_f64(),
        finished_unix_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0),
        wall_s: started.elapsed().as_secs_f64(),
        repeats,
        commit: env!("LATENCY_TESTS_COMMIT").to_string(),
        host,
        cells: all_cells,
        copy_benchmark: copy_row,
        raw_iceoryx2: raw_rows,
        targets,
    };
    report(cli, &results, &out_dir, &work)
}

/// The copy row over the repeats: the median of their medians, the pooled percentiles.
fn copy_row(copies: &[analysis::Series]) -> CopyRow {
    let mut all = analysis::Series::default();
    for c in copies {
        all.add(c);
    }
    let s = all.summary();
    let p50s: Vec<f64> = copies.iter().map(|c| c.summary().p50_ms).collect();
    let p50 = aggregate::repeated(p50s.iter().copied());
    let m = p50.median.unwrap_or(0.0);
    CopyRow {
        paper_ms: cells::PAPER_COPY_MS,
        p50_ms: m,
        p50_spread_ms: p50.spread,
        p99_ms: s.p99_ms,
        max_ms: s.max_ms,
        samples: s.samples,
        ratio: (m > 0.0).then(|| cells::PAPER_COPY_MS / m),
        repeat_p50_ms: p50s,
    }
}

/// Warm-up and measuring time of every run.
fn timing(cli: &Cli) -> run::Timing {
    if cli.quick {
        run::Timing {
            warmup: Duration::from_millis(50),
            measure: Duration::from_secs_f64(cli.measure_s.unwrap_or(0.2)),
            min_rounds: 3,
        }
    } else {
        run::Timing {
            warmup: Duration::from_millis(500),
            measure: Duration::from_secs_f64(cli.measure_s.unwrap_or(2.0)),
            min_rounds: 20,
        }
    }
}

/// The remote rows' two hosts: network namespaces (root only). Without them the remote runs are
/// dropped from `runs` and the reason returned, so that their cells are reported as skipped.
fn remote_hosts(runs: &mut Vec<cells::RunSpec>) -> (Option<netns::NetPair>, Option<String>) {
    if !runs.iter().any(|r| r.placement.is_remote()) {
        return (None, None);
    }
    match netns::create() {
        Ok(n) => (Some(n), None),
        Err(e) => {
            let why = format!(
                "not measured: the remote rows need two network namespaces (`ip netns`, as \
                 root) and could not create them: {e}"
            );
            eprintln!("warning: {why}");
            runs.retain(|r| !r.placement.is_remote());
            (None, Some(why))
        }
    }
}

fn progress_bar(len: u64, hidden: bool) -> ProgressBar {
    let pb = ProgressBar::new(len);
    if hidden {
        pb.set_draw_target(ProgressDrawTarget::hidden());
    }
    pb.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40.cyan/blue} {pos}/{len} (eta {eta}) {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb.enable_steady_tick(Duration::from_millis(200));
    pb
}

/// Runs every platform run and every raw iceoryx2 case. Each raw case runs right after the
/// platform run it is compared with, so that the two see the same state of this (shared,
/// drifting) machine.
fn measure(
    exe: &std::path::Path,
    runs: &[cells::RunSpec],
    raws: &[raw::RawCase],
    work: &std::path::Path,
    timing: &run::Timing,
    net: Option<&netns::NetPair>,
    pb: &ProgressBar,
) -> (Vec<run::RunOutcome>, Vec<raw::RawOutcome>) {
    let mut outcomes = Vec::new();
    let mut raw_outcomes = Vec::new();
    let run_raw = |case: &raw::RawCase, raw_outcomes: &mut Vec<raw::RawOutcome>| {
        pb.set_message(case.id());
        let o = raw::run(exe, case, work, timing);
        if let Some(e) = &o.error {
            pb.println(format!("{} failed: {e}", case.id()));
        }
        raw_outcomes.push(o);
        pb.inc(1);
    };
    for spec in runs {
        pb.set_message(spec.id());
        let o = run::run(exe, spec, work, timing, net);
        if let Some(e) = &o.error {
            pb.println(format!("run {} failed: {e}", spec.id()));
        }
        outcomes.push(o);
        pb.inc(1);
        for case in raws.iter().filter(|c| c.platform_run() == *spec) {
            run_raw(case, &mut raw_outcomes);
        }
    }
    for case in raws.iter().filter(|c| !runs.contains(&c.platform_run())) {
        run_raw(case, &mut raw_outcomes);
    }
    (outcomes, raw_outcomes)
}

/// Prints and writes the results, keeps or removes the work directory; false if a cell failed.
fn report(
    cli: &Cli,
    results: &Results,
    out_dir: &std::path::Path,
    work: &std::path::Path,
) -> anyhow::Result<bool> {
    print!("{}", output::text(results));
    output::write_all(results, out_dir)?;
    println!("\nresults written to {}", out_dir.display());

    let failed = results
        .cells
        .iter()
        .filter(|c| c.status == Status::Failed)
        .count()
        + results
            .raw_iceoryx2
            .iter()
            .filter(|r| r.status == Status::Failed)
            .count();
    if cli.keep || failed > 0 {
        println!(
            "profiles, logs and engine reports kept in {}",
            work.display()
        );
    } else if cli.work.is_none() {
        let _ = std::fs::remove_dir_all(work);
    }
    if failed > 0 {
        eprintln!("{failed} cell(s) failed; see the notes above");
    }
    let held = !cli.check || check_targets(results);
    Ok(failed == 0 && held)
}
