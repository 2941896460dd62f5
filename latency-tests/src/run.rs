//! Runs one cell's application through the real engine (`<this binary> run app.xml`, which is
//! `opros run`: the supervisor starts one engine process per node) and collects its logs.
//! A remote cell runs two supervisors, one per network namespace (`ip netns exec <ns> <this
//! binary> run app.xml --host <address>`), each starting the node placed on its host.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use opros::engine::report::RunReport;

use crate::analysis::{self, Log, RoundStats};
use crate::cells::{Placement, RunSpec};
use crate::hostload;
use crate::netns::{NetPair, RECEIVER_HOST, SENDER_HOST};
use crate::profile;

/// The share of the measuring time a same-engine run gets. Adding the 32 same-engine runs to
/// each repeat must not make the full run much longer than 20 minutes; at 0.4 of the default 2 s
/// a one-int 1:1 cell still measures 800 messages per repeat (2400 over the three repeats of a
/// full run, 24000 per-pair samples in a fan cell), and the million-int fan cells keep their
/// floor of [`Timing::min_rounds`] rounds.
pub const SAME_ENGINE_SHARE: f64 = 0.4;

/// How long a run warms up and measures.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    /// Discarded at the start of every run.
    pub warmup: Duration,
    /// Measured.
    pub measure: Duration,
    /// Fewest rounds measured per run, whatever its period (the remote million-int runs have
    /// periods of 250 ms).
    pub min_rounds: u32,
}

impl Timing {
    /// The timing of `spec`'s run: remote runs measure half as long (their periods are 5 to
    /// 250 times the local ones, and they are one sample per cell, not several variants),
    /// same-engine runs [`SAME_ENGINE_SHARE`] of the time, but at least
    /// [`Timing::min_rounds`] rounds after a warm-up of at least 5 rounds.
    pub fn of(&self, spec: &RunSpec) -> Timing {
        let period = spec.period();
        let share = match spec.placement {
            Placement::SameHost => 1.0,
            Placement::SameEngine => SAME_ENGINE_SHARE,
            Placement::Remote | Placement::RemoteTls => 0.5,
        };
        Timing {
            warmup: self.warmup.max(period * 5),
            measure: self.measure.mul_f64(share).max(period * self.min_rounds),
            min_rounds: self.min_rounds,
        }
    }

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
    /// Adds the counters of one log.
    pub fn add(&mut self, l: &Log) {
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
    /// The supervisors' run reports (one; two for a remote run, receivers' first).
    pub reports: Vec<RunReport>,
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
    /// CPU steal during the run (percent of all CPU time, from `/proc/stat`).
    pub steal_pct: Option<f64>,
    /// The 1-minute load average when the run ended.
    pub load: Option<f64>,
}

/// Runs `spec` with `exe` as the host binary, in `work/<id>/`; a remote run in the namespaces of
/// `net`.
pub fn run(
    exe: &Path,
    spec: &RunSpec,
    work: &Path,
    timing: &Timing,
    net: Option<&NetPair>,
) -> RunOutcome {
    let timing = &timing.of(spec);
    let t0 = Instant::now();
    let dir = work.join(spec.id());
    let mut out = RunOutcome {
        spec: *spec,
        stats: RoundStats::default(),
        reports: Vec::new(),
        error: None,
        totals: LogTotals::default(),
        deadline_misses: 0,
        wall: Duration::ZERO,
        dir: dir.clone(),
        steal_pct: None,
        load: None,
    };
    let cpu0 = hostload::cpu_times();
    if let Err(e) = run_inner(exe, spec, &dir, timing, net, &mut out) {
        out.error = Some(format!("{e:#}"));
    }
    out.steal_pct = hostload::steal_pct(cpu0, hostload::cpu_times());
    out.load = hostload::load_average();
    out.wall = t0.elapsed();
    out
}

fn run_inner(
    exe: &Path,
    spec: &RunSpec,
    dir: &Path,
    timing: &Timing,
    net: Option<&NetPair>,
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
    let limit = timing.run_for() + Duration::from_secs(90);
    match spec.placement {
        Placement::SameEngine | Placement::SameHost => {
            let report = dir.join("report.json");
            let log = dir.join("supervisor.log");
            let mut child = supervisor(Command::new(exe), &g.app, timing, None, &report, &log)?;
            let status = wait(&mut child, limit, &log)?;
            read_report(&report, out);
            if !status.success() {
                anyhow::bail!("the engine run failed ({status}); see {}", log.display());
            }
        }
        Placement::Remote | Placement::RemoteTls => {
            let net = net.context("a remote run needs the network namespaces")?;
            // TLS: a CA and the two hosts' certificates, made as a user would (`opros certs`).
            let certs = match spec.placement {
                Placement::RemoteTls => Some(make_certs(dir)?),
                _ => None,
            };
            let link = Link {
                certs: certs.as_deref(),
            };
            // The receivers' host first, until its node runs (the senders' engine connects
            // to it); it runs until the senders' host is done, then stops on SIGINT.
            let (r_report, r_log) = (dir.join("report-receivers.json"), dir.join("receivers.log"));
            let (s_report, s_log) = (dir.join("report-senders.json"), dir.join("senders.log"));
            let mut receivers = Reap(supervisor(
                with_exe(net.exec(false), exe),
                &g.app,
                &Timing {
                    measure: timing.measure + limit,
                    ..*timing
                },
                Some((RECEIVER_HOST, link)),
                &r_report,
                &r_log,
            )?);
            wait_for_line(
                &mut receivers.0,
                &r_log,
                "nodes running",
                Duration::from_secs(60),
            )?;
            let mut senders = Reap(supervisor(
                with_exe(net.exec(true), exe),
                &g.app,
                timing,
                Some((SENDER_HOST, link)),
                &s_report,
                &s_log,
            )?);
            let s_status = wait(&mut senders.0, limit, &s_log)?;
            let _ = nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(receivers.0.id() as i32),
                nix::sys::signal::Signal::SIGINT,
            );
            let r_status = wait(&mut receivers.0, Duration::from_secs(30), &r_log)?;
            read_report(&r_report, out);
            read_report(&s_report, out);
            if !s_status.success() {
                anyhow::bail!(
                    "the senders' engine run failed ({s_status}); see {}",
                    s_log.display()
                );
            }
            if !r_status.success() {
                anyhow::bail!(
                    "the receivers' engine run failed ({r_status}); see {}",
                    r_log.display()
                );
            }
        }
    }
    out.deadline_misses = out
        .reports
        .iter()
        .flat_map(|r| r.nodes.iter())
        .filter_map(|n| n.report.as_ref())
        .flat_map(|c| c.components.iter())
        .filter(|c| profile::is_sender(&c.name))
        .map(|c| c.counters.deadline_misses)
        .sum();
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

fn with_exe(mut c: Command, exe: &Path) -> Command {
    c.arg(exe);
    c
}

/// `<cmd> run app --for .. --report .. [--host ..]`, output into `log`.
fn supervisor(
    mut cmd: Command,
    app: &Path,
    timing: &Timing,
    host: Option<(&str, Link<'_>)>,
    report: &Path,
    log: &Path,
) -> anyhow::Result<Child> {
    let file =
        std::fs::File::create(log).with_context(|| format!("cannot create {}", log.display()))?;
    cmd.arg("run")
        .arg(app)
        .arg("--for")
        .arg(format!("{}ms", timing.run_for().as_millis()))
        .arg("--report")
        .arg(report);
    if let Some((h, link)) = host {
        cmd.arg("--host").arg(h);
        match link.certs {
            Some(dir) => cmd.arg("--certs").arg(dir),
            // The plain remote rows measure TCP between the namespaces.
            None => cmd.arg("--insecure"),
        };
    }
    cmd.stdin(Stdio::null())
        .stdout(Stdio::from(file.try_clone()?))
        .stderr(Stdio::from(file))
        .spawn()
        .with_context(|| format!("cannot start {:?}", cmd.get_program()))
}

/// How the two hosts of a remote run are linked.
#[derive(Debug, Clone, Copy)]
struct Link<'a> {
    /// `--certs DIR` (TLS with mutual authentication and access control), or plain TCP
    /// (`--insecure`).
    certs: Option<&'a Path>,
}

/// The run's CA and host certificates in `<dir>/certs`, made by the code of `opros certs
/// --out <dir>/certs <sender host> <receiver host>` (this binary is the engine, not the CLI).
fn make_certs(dir: &Path) -> anyhow::Result<PathBuf> {
    let out = dir.join("certs");
    opros::certs::run(opros::certs::CertsArgs {
        out: out.clone(),
        ca_name: "latency-tests CA".into(),
        hosts: vec![SENDER_HOST.into(), RECEIVER_HOST.into()],
    })
    .with_context(|| format!("cannot make the certificates in {}", out.display()))?;
    Ok(out)
}

/// Waits for `child` to end, at most `limit` (then kills it and fails).
fn wait(child: &mut Child, limit: Duration, log: &Path) -> anyhow::Result<ExitStatus> {
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait()? {
            return Ok(s);
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            anyhow::bail!(
                "the run did not end within {} s (see {})",
                limit.as_secs(),
                log.display()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits until `log` holds a line containing `pat`; fails if `child` ends first or after
/// `limit`.
fn wait_for_line(child: &mut Child, log: &Path, pat: &str, limit: Duration) -> anyhow::Result<()> {
    let start = Instant::now();
    loop {
        if std::fs::read_to_string(log).is_ok_and(|s| s.contains(pat)) {
            return Ok(());
        }
        if let Some(s) = child.try_wait()? {
            anyhow::bail!(
                "the receivers' supervisor ended ({s}) before its node ran; see {}",
                log.display()
            );
        }
        if start.elapsed() > limit {
            anyhow::bail!(
                "the receivers' node did not run within {} s; see {}",
                limit.as_secs(),
                log.display()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn read_report(path: &Path, out: &mut RunOutcome) {
    if let Some(r) = std::fs::read(path)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
    {
        out.reports.push(r);
    }
}

/// Kills a supervisor that is still running when a run fails.
struct Reap(Child);

impl Drop for Reap {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}
