//! Runs one cell's application through the real engine (`<this binary> run app.xml`, which is
//! `opros run`: the supervisor starts one engine process per node) and collects its logs.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use opros::engine::report::RunReport;

use crate::analysis::{self, Log, RoundStats};
use crate::cells::RunSpec;
use crate::profile;

/// How long a run warms up and measures.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    /// Discarded at the start of every run.
    pub warmup: Duration,
    /// Measured.
    pub measure: Duration,
}

impl Timing {
    /// The whole `--for` of a run: warm-up, measurement and a short tail (the last rounds,
    /// while the components stop, are not part of the measurement).
    pub fn run_for(&self) -> Duration {
        self.warmup + self.measure + Duration::from_millis(100)
    }
}

/// Sums of the counters the components logged.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LogTotals {
    /// Records dropped because a log was full.
    pub overflow: u64,
    /// Sends or calls refused by a port.
    pub send_failures: u64,
    /// Receive errors.
    pub receive_errors: u64,
    /// Messages whose ends (or response) carried different keys.
    pub mismatches: u64,
    /// Calls that failed.
    pub call_failures: u64,
    /// Calls without a response in time.
    pub timeouts: u64,
}

impl LogTotals {
    fn add(&mut self, l: &Log) {
        self.overflow += l.counter("overflow");
        self.send_failures += l.counter("send_failures");
        self.receive_errors += l.counter("receive_errors");
        self.mismatches += l.counter("mismatches");
        self.call_failures += l.counter("call_failures");
        self.timeouts += l.counter("timeouts");
    }

    /// Whether anything went wrong.
    pub fn is_clean(&self) -> bool {
        *self == LogTotals::default()
    }
}

/// What one run gave.
#[derive(Debug)]
pub struct RunOutcome {
    /// The run.
    pub spec: RunSpec,
    /// The rounds.
    pub stats: RoundStats,
    /// The supervisor's run report.
    pub report: Option<RunReport>,
    /// Why the run failed, if it did.
    pub error: Option<String>,
    /// Counters of the logs.
    pub totals: LogTotals,
    /// Deadline misses of the senders (from the engine's report).
    pub deadline_misses: u64,
    /// Wall time of the run.
    pub wall: Duration,
    /// The run's directory (profiles, logs, supervisor output).
    pub dir: PathBuf,
}

/// Runs `spec` with `exe` as the host binary, in `work/<id>/`.
pub fn run(exe: &Path, spec: &RunSpec, work: &Path, timing: &Timing) -> RunOutcome {
    let t0 = Instant::now();
    let dir = work.join(spec.id());
    let mut out = RunOutcome {
        spec: *spec,
        stats: RoundStats::default(),
        report: None,
        error: None,
        totals: LogTotals::default(),
        deadline_misses: 0,
        wall: Duration::ZERO,
        dir: dir.clone(),
    };
    if let Err(e) = run_inner(exe, spec, &dir, timing, &mut out) {
        out.error = Some(format!("{e:#}"));
    }
    out.wall = t0.elapsed();
    out
}

fn run_inner(
    exe: &Path,
    spec: &RunSpec,
    dir: &Path,
    timing: &Timing,
    out: &mut RunOutcome,
) -> anyhow::Result<()> {
    let _ = std::fs::remove_dir_all(dir);
    let logs = dir.join("logs");
    let period = spec.period();
    // Senders send from their node's start to its stop: the measured time plus the start of
    // the other node and the stop, with a generous margin.
    let span = timing.run_for() + Duration::from_secs(3);
    let rounds = (span.as_nanos() / period.as_nanos()) as usize * 3 / 2 + 200;
    let g = profile::generate(spec, dir, &logs, rounds)
        .with_context(|| format!("cannot write the profiles into {}", dir.display()))?;
    let report_path = dir.join("report.json");
    let log_path = dir.join("supervisor.log");
    let log = std::fs::File::create(&log_path)
        .with_context(|| format!("cannot create {}", log_path.display()))?;
    let mut child = Command::new(exe)
        .arg("run")
        .arg(&g.app)
        .arg("--for")
        .arg(format!("{}ms", timing.run_for().as_millis()))
        .arg("--report")
        .arg(&report_path)
        .stdin(Stdio::null())
        .stdout(Stdio::from(log.try_clone()?))
        .stderr(Stdio::from(log))
        .spawn()
        .with_context(|| format!("cannot start {}", exe.display()))?;
    let limit = timing.run_for() + Duration::from_secs(90);
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait()? {
            break s;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            anyhow::bail!(
                "the run did not end within {} s (see {})",
                limit.as_secs(),
                log_path.display()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    if let Ok(bytes) = std::fs::read(&report_path) {
        out.report = serde_json::from_slice(&bytes).ok();
    }
    if let Some(r) = &out.report {
        out.deadline_misses = r
            .nodes
            .iter()
            .filter_map(|n| n.report.as_ref())
            .flat_map(|c| c.components.iter())
            .map(|c| c.counters.deadline_misses)
            .sum();
    }
    if !status.success() {
        anyhow::bail!(
            "the engine run failed ({status}); see {}",
            log_path.display()
        );
    }
    let mut senders = Vec::new();
    for (_, path) in &g.senders {
        let l = analysis::read_log(path)?;
        out.totals.add(&l);
        senders.push(l);
    }
    let mut receivers = Vec::new();
    for (_, path) in &g.receivers {
        let l = analysis::read_log(path)?;
        out.totals.add(&l);
        receivers.push(l);
    }
    let warmup = (timing.warmup.as_nanos() / period.as_nanos()) as usize;
    out.stats = analysis::rounds(
        &senders,
        &receivers,
        warmup.max(5),
        spec.kind == crate::cells::Kind::Service,
    );
    Ok(())
}
