//! The platform's local runs measured with iceoryx2 0.10 used directly (no component, no port
//! layer), between two processes, with the same topology, scheduling, period, queue, payload,
//! fill, full read and wait strategy as the platform run each is compared with, so that the
//! port layer's overhead is a ratio of two figures of one run.
//!
//! * publish-subscribe (data and event runs): the sending process has one publisher per
//!   sender (N), each its own service as each platform output is, all on one `SCHED_FIFO` 80
//!   thread on core 0 that sends them one after the other every period (as the senders'
//!   shared periodic executor does), timestamp → loan → write → send (→ notify, for a woken
//!   receiver); the receiving process has M receivers, each subscribed to every publisher:
//!   spinning — one `SCHED_FIFO` 70 thread per receiver on core 1 polling `receive()`
//!   (yielding after an empty poll when there are several, as the platform's spinners do);
//!   woken — one `SCHED_OTHER` unpinned thread waiting in a WaitSet on a listener per
//!   subscriber, as the engine's port service thread that runs passive receivers.
//! * request-response (service runs): the calling process has N clients on one `SCHED_FIFO`
//!   80 thread on core 0 that sends every call of the round, then waits for each answer; the
//!   providing process one server. With notifiers (the baseline): a call notifies the server's
//!   request event, the server waits in a WaitSet on a `SCHED_OTHER` thread and notifies the
//!   caller's response event after answering, and the caller spins 20 µs, then sleeps on its
//!   response listener (the platform's wait). Without (a reference): the server busy-polls on
//!   a `SCHED_FIFO` 70 thread on core 1, callers busy-poll their pending responses, nobody
//!   can sleep.
//!
//! Every process logs `(key, time)` with `latency_tests::probes::ProbeLog` (one log per sender
//! and per receiver), and the logs are analysed like the platform's.
//!
//! Written against iceoryx2's own API rather than through any benchmark crate: the point is the
//! plain iceoryx2 calls a user would make, nothing in between.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use rt_executor::MonoTime;

use crate::analysis::{self, RoundStats};
use crate::cells::{Fill, Kind, Payload, Placement, Receiver, RunSpec, local_runs_at};
use crate::profile::queue_size;
use crate::run::{LogTotals, Timing};

mod peer;

pub use peer::{PeerArgs, peer};

/// One raw case: the platform run it mirrors, and whether its ends notify (woken receivers,
/// and the service baseline) or only poll (spinning receivers, and the service reference).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawCase {
    /// The platform run it is compared with.
    pub spec: RunSpec,
    /// Whether the sender notifies an iceoryx2 event that the receiver sleeps on.
    pub notify: bool,
}

impl RawCase {
    /// Every raw case: one per same-host platform run (two processes, as the raw peers); two
    /// per service run (with notifiers, the baseline; busy-polling, a reference).
    pub fn all() -> Vec<RawCase> {
        local_runs_at(Placement::SameHost)
            .into_iter()
            .flat_map(|spec| match spec.kind {
                Kind::Service => vec![
                    RawCase { spec, notify: true },
                    RawCase {
                        spec,
                        notify: false,
                    },
                ],
                Kind::Data | Kind::Event => vec![RawCase {
                    spec,
                    notify: spec.receiver == Receiver::Woken,
                }],
            })
            .collect()
    }

    /// The platform run it is compared with (run right before it, in every repeat).
    pub fn platform_run(&self) -> RunSpec {
        self.spec
    }

    /// The raw case the cells of a platform run are compared with: that of every same-host
    /// run (for services, the one with notifiers: the platform's callers and providers sleep).
    /// A same-engine run has none: raw iceoryx2 between two processes is not its like.
    pub fn baseline_of(spec: &RunSpec) -> Option<RawCase> {
        (spec.placement == Placement::SameHost).then_some(RawCase {
            spec: *spec,
            notify: spec.receiver == Receiver::Woken,
        })
    }

    /// Whether the platform run's cells are compared with it (false: a reference row).
    pub fn is_baseline(&self) -> bool {
        RawCase::baseline_of(&self.spec) == Some(*self)
    }

    fn waits(&self) -> &'static str {
        if self.notify { "woken" } else { "spin" }
    }

    /// A name (`--only`, the work directory).
    pub fn id(&self) -> String {
        let s = &self.spec;
        let mut id = format!(
            "raw-{}-{}-{}",
            s.kind.as_str(),
            s.topology.slug(),
            s.payload.as_str()
        );
        if let Some(f) = s.fill {
            id.push('-');
            id.push_str(f.as_str());
        }
        id.push('-');
        id.push_str(self.waits());
        id
    }

    /// `data: publish-subscribe 1:1 int spin`, `service: request-response+event N:1 1M copy-in
    /// woken`, ...: the platform run's kind, the iceoryx2 pattern, topology, payload, fill and
    /// wait (unique: a data run with woken receivers and an event run have a case each).
    pub fn label(&self) -> String {
        let s = &self.spec;
        let api = match (s.kind, self.notify) {
            (Kind::Service, true) => "request-response+event",
            (Kind::Service, false) => "request-response",
            (_, true) => "publish-subscribe+event",
            (_, false) => "publish-subscribe",
        };
        let mut l = format!(
            "{}: {api} {} {}",
            s.kind.as_str(),
            s.topology.as_str(),
            s.payload.as_str()
        );
        if let Some(f) = s.fill {
            l.push(' ');
            l.push_str(f.as_str());
        }
        l.push(' ');
        l.push_str(self.waits());
        l
    }

    /// Its figures: one (per message) for data and events, two for services (`request`,
    /// `round-trip`), in the order of the platform run's cells.
    pub fn legs(&self) -> usize {
        if self.spec.kind == Kind::Service {
            2
        } else {
            1
        }
    }

    /// The name of figure `leg` (what a cell gives as `baseline`).
    pub fn row_label(&self, leg: usize) -> String {
        match (self.spec.kind, leg) {
            (Kind::Service, 0) => format!("{} request", self.label()),
            (Kind::Service, _) => format!("{} round-trip", self.label()),
            _ => self.label(),
        }
    }

    /// What the two processes do, in iceoryx2 calls.
    pub fn method(&self) -> String {
        let s = &self.spec;
        let (n, m) = (s.topology.senders(), s.topology.receivers());
        if s.kind == Kind::Service {
            let request = match s.payload {
                Payload::Int => "loan_uninit → write_payload(key) → send",
                Payload::Million => {
                    "loan_slice_uninit(1M) → write_from_slice(own Vec) → send (the server sums all \
                     1M ints)"
                }
            };
            return if self.notify {
                format!(
                    "{n} client(s) on one SCHED_FIFO 80 thread (core 0): {request}, then \
                     notifier.notify() on the server's request event, for every call of the \
                     round; then each caller spins 20 µs on pending.receive() and sleeps on its \
                     own response listener (timed_wait) until its answer or the deadline. The \
                     server waits in a WaitSet on its request listener (SCHED_OTHER, unpinned), \
                     receives, answers (loan_uninit → write_payload(key) → send) and notifies \
                     the caller's response event"
                )
            } else {
                format!(
                    "{n} client(s) on one SCHED_FIFO 80 thread (core 0): {request} for every \
                     call of the round, then busy-poll pending.receive() until the answer or \
                     the deadline; the server busy-polls receive() on a SCHED_FIFO 70 thread \
                     on core 1 and answers (loan_uninit → write_payload(key) → send). Nothing \
                     is notified and nobody can sleep: a reference, not a baseline"
                )
            };
        }
        let send = match s.fill {
            None => "loan_uninit → write_payload(key) → send",
            Some(Fill::ZeroCopy) => "loan_slice_uninit(1M) → all 4 MB written in place → send",
            Some(Fill::CopyIn) => "loan_slice_uninit(1M) → write_from_slice(own Vec) → send",
        };
        let read = if s.payload == Payload::Million {
            ", summing all 1M ints of every sample"
        } else {
            ""
        };
        let recv = if self.notify {
            format!(
                "one SCHED_OTHER unpinned thread waits in a WaitSet on a listener per subscriber \
                 ({}) and drains a subscriber (try_wait, receive()) when its listener fires{read}",
                n * m
            )
        } else {
            format!(
                "{m} receiver thread(s), SCHED_FIFO 70 on core 1, busy-poll receive() on their \
                 {n} subscriber(s){}{read}",
                if m > 1 {
                    ", sched_yield after an empty poll"
                } else {
                    ""
                }
            )
        };
        format!(
            "{n} publisher(s), one service each with {m} subscriber(s), on one SCHED_FIFO 80 \
             thread (core 0): {send}{} for each sender in turn; {recv}",
            if self.notify {
                ", then notifier.notify()"
            } else {
                ""
            }
        )
    }
}

/// What a raw case gave.
#[derive(Debug)]
pub struct RawOutcome {
    /// The case.
    pub case: RawCase,
    /// Its rounds.
    pub stats: RoundStats,
    /// What each process obtained (`sender: SCHED_FIFO 80 core 0`, ...).
    pub obtained: Vec<String>,
    /// Why it failed, if it did.
    pub error: Option<String>,
    /// The counters of its logs (mismatches, timeouts, send failures, ...).
    pub totals: LogTotals,
}

fn remove_prefix(prefix: &str) {
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().starts_with(prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// Runs one raw case: the receiving process, then the sending process, through `exe
/// raw-peer`.
pub fn run(exe: &Path, case: &RawCase, work: &Path, timing: &Timing) -> RawOutcome {
    let mut out = RawOutcome {
        case: *case,
        stats: RoundStats::default(),
        obtained: Vec::new(),
        error: None,
        totals: LogTotals::default(),
    };
    let prefix = format!("lt{}_{}_", std::process::id(), case.id().replace('-', "_"));
    if let Err(e) = run_inner(exe, case, work, timing, &prefix, &mut out) {
        out.error = Some(format!("{e:#}"));
    }
    remove_prefix(&prefix);
    out
}

fn run_inner(
    exe: &Path,
    case: &RawCase,
    work: &Path,
    timing: &Timing,
    prefix: &str,
    out: &mut RawOutcome,
) -> anyhow::Result<()> {
    let dir = work.join(case.id());
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let spec = case.platform_run();
    // The same warm-up and measured rounds as the platform run.
    let timing = timing.of(&spec);
    let period = spec.period();
    let rounds = (timing.warmup + timing.measure).as_nanos() / period.as_nanos() + 1;
    let services = spec.kind == Kind::Service;
    let n = spec.topology.senders();
    let m = if services {
        1
    } else {
        spec.topology.receivers()
    };
    // As the platform's callers: the answer of a round must be in within 4/5 of the period.
    let call_timeout_us = (period.as_micros() * 4 / 5).max(100);
    let common = |role: &str| {
        let mut c = Command::new(exe);
        c.arg("raw-peer")
            .arg("--role")
            .arg(role)
            .arg("--kind")
            .arg(spec.kind.as_str())
            .arg("--payload")
            .arg(spec.payload.as_str())
            .arg("--receiver")
            .arg(case.waits())
            .arg("--fill")
            .arg(spec.fill.unwrap_or(Fill::ZeroCopy).as_str())
            .arg("--senders")
            .arg(n.to_string())
            .arg("--receivers")
            .arg(m.to_string())
            .arg("--prefix")
            .arg(prefix)
            .arg("--dir")
            .arg(&dir)
            .arg("--period-us")
            .arg(period.as_micros().to_string())
            .arg("--rounds")
            .arg(rounds.to_string())
            .arg("--queue")
            .arg(queue_size(&spec).to_string())
            .arg("--call-timeout-us")
            .arg(call_timeout_us.to_string());
        c
    };
    let errs = std::fs::File::create(dir.join("stderr.log"))?;
    let mut receiver = common("receiver")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::from(errs.try_clone()?))
        .spawn()
        .context("cannot start the raw receiver")?;
    let mut lines = BufReader::new(receiver.stdout.take().context("receiver stdout")?).lines();
    match lines.next() {
        Some(Ok(l)) if l.starts_with("ready") => out.obtained.push(l[6..].to_string()),
        other => {
            let _ = receiver.kill();
            let _ = receiver.wait();
            bail!(
                "the raw receiver did not come up: {other:?}; see {}",
                dir.join("stderr.log").display()
            );
        }
    }
    let start = MonoTime::now() + Duration::from_millis(200);
    let sender = common("sender")
        .arg("--start-ns")
        .arg(start.as_nanos().to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::from(errs))
        .output();
    let sender = match sender {
        Ok(o) => o,
        Err(e) => {
            let _ = receiver.kill();
            let _ = receiver.wait();
            bail!("cannot run the raw sender: {e}");
        }
    };
    for l in String::from_utf8_lossy(&sender.stdout).lines() {
        if let Some(x) = l.strip_prefix("ready ") {
            out.obtained.push(x.to_string());
        }
    }
    // The last messages in flight reach the receivers.
    std::thread::sleep(Duration::from_millis(20));
    drop(receiver.stdin.take());
    let deadline = Instant::now() + Duration::from_secs(10);
    let rstatus = loop {
        if let Some(s) = receiver.try_wait()? {
            break s;
        }
        if Instant::now() > deadline {
            let _ = receiver.kill();
            let _ = receiver.wait();
            bail!("the raw receiver did not stop");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    if !sender.status.success() || !rstatus.success() {
        bail!(
            "raw case failed (sender {}, receiver {rstatus}); see {}",
            sender.status,
            dir.join("stderr.log").display()
        );
    }
    let mut s = Vec::new();
    for i in 0..n {
        let l = analysis::read_log(&dir.join(format!("sender-{i}.log")))?;
        out.totals.add(&l);
        s.push(l);
    }
    let mut r = Vec::new();
    for j in 0..m {
        let l = analysis::read_log(&dir.join(format!("receiver-{j}.log")))?;
        out.totals.add(&l);
        r.push(l);
    }
    let warmup = (timing.warmup.as_nanos() / period.as_nanos()) as usize;
    out.stats = analysis::rounds(&s, &r, warmup.max(5), services);
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use super::*;
    use crate::cells::{CellKey, Topology};

    #[test]
    fn every_local_cell_has_a_raw_baseline_and_services_a_reference() {
        let cases = RawCase::all();
        let ids: BTreeSet<String> = cases.iter().map(RawCase::id).collect();
        assert_eq!(ids.len(), cases.len(), "two cases with one id");
        let labels: BTreeSet<String> = cases
            .iter()
            .flat_map(|c| (0..c.legs()).map(|l| c.row_label(l)))
            .collect();
        assert_eq!(labels.len(), cases.iter().map(RawCase::legs).sum::<usize>());
        let mut keys: Vec<CellKey> = Vec::new();
        for spec in local_runs_at(Placement::SameHost) {
            let b = RawCase::baseline_of(&spec).expect("a same-host run has a baseline");
            assert!(cases.contains(&b) && b.is_baseline());
            assert_eq!(b.spec, spec);
            // A sleeping receiver needs a notifier; a spinning one gets none.
            assert_eq!(b.notify, spec.receiver == Receiver::Woken);
            assert_eq!(b.legs(), spec.cells().len());
            keys.extend(spec.cells());
        }
        assert_eq!(keys.len(), 36);
        // The service runs also have their busy-polling reference, the baseline of nothing.
        let refs: Vec<&RawCase> = cases.iter().filter(|c| !c.is_baseline()).collect();
        assert_eq!(refs.len(), 4);
        assert!(
            refs.iter()
                .all(|c| c.spec.kind == Kind::Service && !c.notify)
        );
        for t in [
            Topology::OneToMany,
            Topology::ManyToOne,
            Topology::ManyToMany,
        ] {
            assert!(
                cases
                    .iter()
                    .any(|c| c.spec.topology == t && c.spec.kind == Kind::Data)
            );
        }
        for placement in [Placement::Remote, Placement::SameEngine] {
            let other = RunSpec {
                placement,
                ..local_runs_at(Placement::SameHost)[0]
            };
            assert_eq!(RawCase::baseline_of(&other), None);
        }
    }
}
