//! The results of a whole run: every cell of the table, the copy benchmark, raw iceoryx2, the
//! host, and the targets checked against the figures.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};

use crate::aggregate::{de_inf, de_inf_pair, repeated, ser_inf, ser_inf_pair};
use crate::analysis::{RoundStats, Series};
use crate::cells::{
    self, CellKey, Fill, Kind, Payload, Placement, Receiver, RunSpec, SERVICE_NA, Topology,
};
use crate::hostload::HIGH_STEAL_PCT;
use crate::raw::{RawCase, RawOutcome};
use crate::run::RunOutcome;

/// The state of a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Status {
    /// Measured in this run.
    #[serde(rename = "measured")]
    Measured,
    /// Does not exist (service 1:M and N:M).
    #[serde(rename = "NA")]
    NotApplicable,
    /// The run failed (the note says why).
    #[serde(rename = "failed")]
    Failed,
    /// Not selected (`--only`).
    #[serde(rename = "skipped")]
    Skipped,
}

impl Status {
    /// As written in the table.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Measured => "measured",
            Status::NotApplicable => "NA",
            Status::Failed => "failed",
            Status::Skipped => "skipped",
        }
    }
}

/// One cell of the table. Figures may be +∞ (written `"inf"`): a lost sample counts as +∞.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Cell {
    /// `data`, `event` or `service`.
    pub kind: Kind,
    /// `1:1`, `1:M`, `N:1` or `N:M`.
    pub topology: Topology,
    /// `same-engine` (both ends in one engine process), `same-host` (two engine processes,
    /// iceoryx2), `remote` or `remote-tls`.
    pub placement: Placement,
    /// `int` or `1M`.
    pub payload: Payload,
    /// Where a cell has several: `spin`/`woken` (data, one int), `zero-copy`/`copy-in` (a
    /// million ints), `request`/`round-trip` (services).
    pub variant: Option<String>,
    /// `measured`, `NA`, `failed` or `skipped`.
    pub status: Status,
    /// The paper's figure (ms), `null` where the paper has NA and in the same-host cells (the
    /// paper's local figures are compared with the same-engine cells).
    pub paper_ms: Option<f64>,
    /// Median (ms): the median over the repeats of each run's median. Per message: for
    /// fan-in/fan-out cells every sender→receiver pair is a sample.
    #[serde(serialize_with = "ser_inf", deserialize_with = "de_inf")]
    pub p50_ms: Option<f64>,
    /// 99th percentile (ms) of the samples of all repeats together.
    #[serde(serialize_with = "ser_inf", deserialize_with = "de_inf")]
    pub p99_ms: Option<f64>,
    /// Maximum (ms) of all repeats (+∞ if a sample was lost).
    #[serde(serialize_with = "ser_inf", deserialize_with = "de_inf")]
    pub max_ms: Option<f64>,
    /// Attempted samples of all repeats (received and lost).
    pub samples: u64,
    /// Of those, lost (never received, or the call never answered): +∞ in the percentiles.
    pub lost: u64,
    /// `[min, max]` of the repeats' medians (ms).
    #[serde(serialize_with = "ser_inf_pair", deserialize_with = "de_inf_pair")]
    pub p50_spread_ms: Option<[f64; 2]>,
    /// Fan-in/fan-out cells: median (over repeats) of the round latency, the earliest send of
    /// a round → the last receiver holds the last message (ms).
    #[serde(serialize_with = "ser_inf", deserialize_with = "de_inf")]
    pub round_p50_ms: Option<f64>,
    /// `[min, max]` of the repeats' round medians (ms).
    #[serde(serialize_with = "ser_inf_pair", deserialize_with = "de_inf_pair")]
    pub round_p50_spread_ms: Option<[f64; 2]>,
    /// The round latency's 99th percentile over all repeats (ms).
    #[serde(serialize_with = "ser_inf", deserialize_with = "de_inf")]
    pub round_p99_ms: Option<f64>,
    /// The raw iceoryx2 case this cell is compared with (`raw_iceoryx2[].case`).
    pub baseline: Option<String>,
    /// Platform ÷ raw, medians of the same repeat; the median over repeats.
    #[serde(serialize_with = "ser_inf", deserialize_with = "de_inf")]
    pub vs_baseline: Option<f64>,
    /// `[min, max]` of that ratio over the repeats.
    #[serde(serialize_with = "ser_inf_pair", deserialize_with = "de_inf_pair")]
    pub vs_baseline_spread: Option<[f64; 2]>,
    /// (paper ÷ ours) ÷ (paper's copy row ÷ our copy row), per repeat; the median.
    pub hw_normalised: Option<f64>,
    /// `[min, max]` of that ratio over the repeats.
    pub hw_normalised_spread: Option<[f64; 2]>,
    /// Paper ÷ our median.
    pub ratio: Option<f64>,
    /// More than 1 % of the samples lost: the cell misses every target.
    pub lossy: bool,
    /// Highest CPU steal (percent) during one of the cell's runs.
    pub steal_pct: Option<f64>,
    /// Whether that steal exceeded 2 %.
    pub high_steal: bool,
    /// Runs (repeats) that measured it.
    pub repeats: u32,
    /// Our 99.9th percentile (ms), all repeats.
    #[serde(serialize_with = "ser_inf", deserialize_with = "de_inf")]
    pub p999_ms: Option<f64>,
    /// Our minimum (ms), all repeats.
    #[serde(serialize_with = "ser_inf", deserialize_with = "de_inf")]
    pub min_ms: Option<f64>,
    /// How the receivers waited (the wait strategy).
    pub receiver: Option<Receiver>,
    /// How a million ints were sent.
    pub fill: Option<Fill>,
    /// Sender period (ms).
    pub period_ms: Option<f64>,
    /// Rounds discarded as warm-up (all repeats).
    pub warmup: u64,
    /// Why NA / failed / skipped, and anything unusual in the runs.
    pub note: Option<String>,
}

impl Cell {
    /// The key of this cell.
    pub fn key(&self) -> CellKey {
        CellKey {
            kind: self.kind,
            topology: self.topology,
            placement: self.placement,
            payload: self.payload,
            variant: self.variant.clone(),
        }
    }

    fn blank(key: &CellKey, status: Status, note: Option<String>) -> Cell {
        Cell {
            kind: key.kind,
            topology: key.topology,
            placement: key.placement,
            payload: key.payload,
            variant: key.variant.clone(),
            status,
            paper_ms: cells::paper_ms(key.kind, key.topology, key.placement, key.payload),
            p50_ms: None,
            p99_ms: None,
            max_ms: None,
            samples: 0,
            lost: 0,
            p50_spread_ms: None,
            round_p50_ms: None,
            round_p50_spread_ms: None,
            round_p99_ms: None,
            baseline: None,
            vs_baseline: None,
            vs_baseline_spread: None,
            hw_normalised: None,
            hw_normalised_spread: None,
            ratio: None,
            lossy: false,
            steal_pct: None,
            high_steal: false,
            repeats: 0,
            p999_ms: None,
            min_ms: None,
            receiver: None,
            fill: None,
            period_ms: None,
            warmup: 0,
            note,
        }
    }

    /// Fills the figures from the runs of every repeat that measured this cell: `series`
    /// gives a run's per-message and per-round series; `raw_p50` the same repeat's baseline
    /// median; `copy_p50` the same repeat's copy row.
    fn fill_from(
        &mut self,
        runs: &[RepeatRun<'_>],
        series: &dyn Fn(&RunOutcome) -> (Series, Series),
    ) {
        let mut msg = Series::default();
        let mut round = Series::default();
        let (mut p50s, mut rp50s, mut vs, mut hw) = (vec![], vec![], vec![], vec![]);
        for r in runs {
            let (m, rd) = series(r.outcome);
            let p50 = m.summary().p50_ms;
            p50s.push(p50);
            rp50s.push(rd.summary().p50_ms);
            if let Some(b) = r.raw_p50.filter(|b| *b > 0.0) {
                vs.push(p50 / b);
            }
            if let (Some(paper), Some(copy)) = (self.paper_ms, r.copy_p50.filter(|c| *c > 0.0)) {
                hw.push(paper * copy / (p50 * cells::PAPER_COPY_MS));
            }
            self.warmup += r.outcome.stats.warmup;
            msg.add(&m);
            round.add(&rd);
            self.steal_pct = match (self.steal_pct, r.outcome.steal_pct) {
                (Some(a), Some(b)) => Some(a.max(b)),
                (a, b) => a.or(b),
            };
        }
        self.repeats = runs.len() as u32;
        let s = msg.summary();
        self.samples = s.samples;
        self.lost = s.lost;
        self.lossy = s.lost as f64 > 0.01 * s.samples as f64;
        if s.samples > 0 {
            let p50 = repeated(p50s);
            self.p50_ms = p50.median;
            self.p50_spread_ms = p50.spread;
            self.p99_ms = Some(s.p99_ms);
            self.max_ms = Some(s.max_ms);
            self.p999_ms = Some(s.p999_ms);
            self.min_ms = Some(s.min_ms);
            self.ratio = self
                .paper_ms
                .zip(self.p50_ms)
                .filter(|(_, p)| *p > 0.0)
                .map(|(a, p)| a / p);
            if self.topology != Topology::OneToOne {
                let r = repeated(rp50s);
                self.round_p50_ms = r.median;
                self.round_p50_spread_ms = r.spread;
                self.round_p99_ms = Some(round.summary().p99_ms);
            }
            let v = repeated(vs);
            self.vs_baseline = v.median;
            self.vs_baseline_spread = v.spread;
            let h = repeated(hw);
            self.hw_normalised = h.median;
            self.hw_normalised_spread = h.spread;
        }
        self.high_steal = self.steal_pct.is_some_and(|p| p > HIGH_STEAL_PCT);
    }
}

/// One repeat's run of a cell, with that repeat's baseline and copy row.
struct RepeatRun<'a> {
    outcome: &'a RunOutcome,
    raw_p50: Option<f64>,
    copy_p50: Option<f64>,
}

/// Host facts and what the threads obtained.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Host {
    /// CPU model.
    pub cpu: String,
    /// Online cores.
    pub cores: usize,
    /// Kernel.
    pub kernel: String,
    /// Whether the kernel is PREEMPT_RT.
    pub preempt_rt: bool,
    /// The kernel's preemption model, if known.
    #[serde(default)]
    pub preemption: Option<String>,
    /// RT throttling share, if on.
    pub rt_throttling: Option<f64>,
    /// Whether every engine locked its memory.
    pub memory_locked: bool,
    /// 1-minute load average before the run.
    pub load_before: Option<f64>,
    /// 1-minute load average after the run.
    pub load_after: Option<f64>,
    /// Lowest and highest 1-minute load average seen at the end of a run.
    #[serde(default)]
    pub load_range: Option<[f64; 2]>,
    /// CPU steal over the whole benchmark (percent of all CPU time, `/proc/stat`).
    #[serde(default)]
    pub steal_pct: Option<f64>,
    /// Highest steal during one run (percent).
    #[serde(default)]
    pub steal_max_run_pct: Option<f64>,
    /// Senders' executors: policy, priority, core obtained (from the engines' reports).
    pub senders_obtained: Vec<String>,
    /// Spinning receivers' threads: obtained (from the engines' reports).
    pub spinning_receivers_obtained: Vec<String>,
    /// Woken receivers (passive, `on_event`, `on_request`): the thread they run on and what it
    /// obtained (from the receivers engines' reports).
    pub woken_receivers: String,
    /// Every distinct engine process as its report states it: node, each executor's obtained
    /// policy, priority and core, `mlockall`, the CPU latency request and the preemption model.
    #[serde(default)]
    pub processes: Vec<String>,
    /// The raw iceoryx2 processes: obtained.
    pub raw_obtained: Vec<String>,
    /// The copy benchmark thread: obtained.
    pub copy_obtained: String,
    /// Anything the engines were denied.
    pub denied: Vec<String>,
    /// The PM QoS CPU latency request (µs) held for the whole benchmark, if it was granted.
    #[serde(default)]
    pub cpu_latency_us: Option<u32>,
}

/// The copy benchmark row.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CopyRow {
    /// The paper's figure (ms).
    pub paper_ms: f64,
    /// Median over the repeats of each repeat's median (ms).
    pub p50_ms: f64,
    /// `[min, max]` of the repeats' medians (ms).
    pub p50_spread_ms: Option<[f64; 2]>,
    /// 99th percentile (ms), all repeats.
    pub p99_ms: f64,
    /// Maximum (ms), all repeats.
    pub max_ms: f64,
    /// Copies measured.
    pub samples: u64,
    /// Paper ÷ our median.
    pub ratio: Option<f64>,
    /// Each repeat's median (ms), in run order: the hardware normalisation of that repeat.
    pub repeat_p50_ms: Vec<f64>,
}

/// One raw iceoryx2 case (the baseline of the platform cells that name it).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawRow {
    /// `data 1:1 int spin`, ... (the name cells give as `baseline`).
    pub case: String,
    /// `measured` or `failed`.
    pub status: Status,
    /// Median over repeats of each repeat's median (ms).
    #[serde(serialize_with = "ser_inf", deserialize_with = "de_inf")]
    pub p50_ms: Option<f64>,
    /// `[min, max]` of the repeats' medians (ms).
    #[serde(serialize_with = "ser_inf_pair", deserialize_with = "de_inf_pair")]
    pub p50_spread_ms: Option<[f64; 2]>,
    /// 99th percentile (ms), all repeats.
    #[serde(serialize_with = "ser_inf", deserialize_with = "de_inf")]
    pub p99_ms: Option<f64>,
    /// Maximum (ms), all repeats.
    #[serde(serialize_with = "ser_inf", deserialize_with = "de_inf")]
    pub max_ms: Option<f64>,
    /// Attempted samples, all repeats.
    pub samples: u64,
    /// Of those, lost (+∞).
    pub lost: u64,
    /// Fan-in/fan-out cases: the round figure (first send → last receive), median over
    /// repeats (ms).
    #[serde(default, serialize_with = "ser_inf", deserialize_with = "de_inf")]
    pub round_p50_ms: Option<f64>,
    /// Fan-in/fan-out cases: the round figure's 99th percentile, all repeats (ms).
    #[serde(default, serialize_with = "ser_inf", deserialize_with = "de_inf")]
    pub round_p99_ms: Option<f64>,
    /// The platform cells compared with it (none for a reference row).
    pub compared_with: Vec<String>,
    /// What the case does (the iceoryx2 calls on each side).
    pub method: String,
    /// Why it failed, or anything unusual.
    pub note: Option<String>,
}

/// One target of the issue checked against one figure.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TargetCheck {
    /// The target, as the issue states it.
    pub target: String,
    /// The cell or comparison it is checked on.
    pub subject: String,
    /// The measured quantity (µs or a ratio, see `unit`).
    pub value: Option<f64>,
    /// The limit.
    pub limit: f64,
    /// `µs`, `×` (ratio) or `calls` (a count).
    pub unit: String,
    /// Whether the target is met.
    pub met: bool,
}

/// Everything a run produced.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Results {
    /// What this is.
    pub title: String,
    /// `full` or `quick`.
    pub mode: String,
    /// Warm-up per run (s).
    pub warmup_s: f64,
    /// Measurement per run (s).
    pub measure_s: f64,
    /// Seconds since the Unix epoch when the run ended.
    pub finished_unix_s: u64,
    /// Wall time of the whole run (s).
    pub wall_s: f64,
    /// Repeats of every run (`--repeat`), interleaved.
    #[serde(default)]
    pub repeats: u32,
    /// The commit the binary was built from (`git describe`; `-dirty` with local changes).
    #[serde(default)]
    pub commit: String,
    /// Host and scheduling.
    pub host: Host,
    /// Every cell of the paper's Table 1.
    pub cells: Vec<Cell>,
    /// Copying a million ints into another vector.
    pub copy_benchmark: CopyRow,
    /// Raw iceoryx2 cases, the baselines.
    pub raw_iceoryx2: Vec<RawRow>,
    /// The targets.
    pub targets: Vec<TargetCheck>,
}

fn note_of(runs: &[&RunOutcome]) -> Option<String> {
    let mut notes = Vec::new();
    for (i, o) in runs.iter().enumerate() {
        let rep = if runs.len() > 1 {
            format!("repeat {}: ", i + 1)
        } else {
            String::new()
        };
        if let Some(e) = &o.error {
            notes.push(format!("{rep}{e} (run directory {})", o.dir.display()));
        }
        if !o.totals.is_clean() {
            notes.push(format!("{rep}log counters: {:?}", o.totals));
        }
        if o.deadline_misses > 0 {
            notes.push(format!("{rep}{} sender deadline misses", o.deadline_misses));
        }
    }
    (!notes.is_empty()).then(|| notes.join("; "))
}

/// The per-message (or, for `leg` 1 of a service, per-call round trip) and per-round series of
/// figure `leg` of a run's rounds, in the order of the run's cells.
pub fn leg_series(stats: &RoundStats, leg: usize) -> (Series, Series) {
    if leg == 0 {
        (stats.message.clone(), stats.round.clone())
    } else {
        (stats.call_trip.clone(), stats.round_trip.clone())
    }
}

/// The median of figure `leg` of the platform run `spec` in one repeat, if it measured.
fn twin_p50(runs: &[RunOutcome], spec: &RunSpec, leg: usize) -> Option<f64> {
    runs.iter()
        .find(|o| o.spec == *spec && o.error.is_none())
        .map(|o| leg_series(&o.stats, leg).0.summary().p50_ms)
        .filter(|p| p.is_finite())
}

/// The median of figure `leg` of a raw case's run in one repeat, if it measured.
fn raw_p50(raws: &[RawOutcome], case: &RawCase, leg: usize) -> Option<f64> {
    raws.iter()
        .find(|r| r.case == *case && r.error.is_none())
        .map(|r| leg_series(&r.stats, leg).0.summary().p50_ms)
        .filter(|p| p.is_finite())
}

/// Every cell, in table order: measured ones from `runs` (one list per repeat, with that
/// repeat's raw cases `raws` and copy row median `copy_p50`), NA ones by rule. Where
/// `remote_off` gives a reason (no network namespaces here), the remote cells are skipped
/// with it.
pub fn build_cells(
    runs: &[Vec<RunOutcome>],
    raws: &[Vec<RawOutcome>],
    copy_p50: &[f64],
    selected: &dyn Fn(&RunSpec) -> bool,
    remote_off: Option<&str>,
) -> Vec<Cell> {
    let mut out = Vec::new();
    let planned = cells::all_runs();
    for placement in [
        Placement::SameEngine,
        Placement::SameHost,
        Placement::Remote,
        Placement::RemoteTls,
    ] {
        for payload in [Payload::Int, Payload::Million] {
            for kind in Kind::ALL {
                for topology in Topology::ALL {
                    // The TLS rows are twins of some plain remote cells, not a table of their
                    // own: no NA cells of theirs.
                    if kind == Kind::Service && topology.receivers() > 1 {
                        if placement == Placement::RemoteTls {
                            continue;
                        }
                        let key = CellKey {
                            kind,
                            topology,
                            placement,
                            payload,
                            variant: None,
                        };
                        out.push(Cell::blank(
                            &key,
                            Status::NotApplicable,
                            Some(SERVICE_NA.to_string()),
                        ));
                        continue;
                    }
                    for spec in planned.iter().filter(|r| {
                        r.kind == kind
                            && r.topology == topology
                            && r.payload == payload
                            && r.placement == placement
                    }) {
                        for (i, key) in spec.cells().iter().enumerate() {
                            out.push(cell_of(
                                spec, i, key, runs, raws, copy_p50, selected, remote_off,
                            ));
                        }
                    }
                }
            }
        }
    }
    out
}

#[allow(clippy::too_many_arguments)] // the inputs of one cell; a struct would only rename them
fn cell_of(
    spec: &RunSpec,
    i: usize,
    key: &CellKey,
    runs: &[Vec<RunOutcome>],
    raws: &[Vec<RawOutcome>],
    copy_p50: &[f64],
    selected: &dyn Fn(&RunSpec) -> bool,
    remote_off: Option<&str>,
) -> Cell {
    let mut c = Cell::blank(key, Status::Skipped, None);
    c.receiver = Some(spec.receiver);
    c.fill = spec.fill;
    c.period_ms = Some(spec.period().as_secs_f64() * 1e3);
    let baseline = RawCase::baseline_of(spec);
    c.baseline = baseline.map(|b| b.row_label(i));
    // A TLS cell is compared with its plain TCP twin of the same repeat (what security costs),
    // not with raw iceoryx2.
    let twin = (spec.placement == Placement::RemoteTls).then_some(RunSpec {
        placement: Placement::Remote,
        ..*spec
    });
    if let Some(t) = &twin {
        c.baseline = t.cells().get(i).map(CellKey::label);
    }
    let outcomes: Vec<(usize, &RunOutcome)> = runs
        .iter()
        .enumerate()
        .filter_map(|(rep, v)| v.iter().find(|o| o.spec == *spec).map(|o| (rep, o)))
        .collect();
    if outcomes.is_empty() {
        if placement_off(key.placement, remote_off) {
            c.note = remote_off.map(str::to_string);
        } else if selected(spec) {
            c.status = Status::Failed;
            c.note = Some("not run".into());
        }
        return c;
    }
    let good: Vec<RepeatRun<'_>> = outcomes
        .iter()
        .filter(|(_, o)| o.error.is_none())
        .map(|&(rep, o)| RepeatRun {
            outcome: o,
            raw_p50: match &twin {
                Some(t) => runs.get(rep).and_then(|v| twin_p50(v, t, i)),
                None => baseline.and_then(|b| raws.get(rep).and_then(|r| raw_p50(r, &b, i))),
            },
            copy_p50: copy_p50.get(rep).copied(),
        })
        .collect();
    let series = |o: &RunOutcome| leg_series(&o.stats, i);
    c.fill_from(&good, &series);
    let all: Vec<&RunOutcome> = outcomes.iter().map(|(_, o)| *o).collect();
    c.note = note_of(&all);
    c.status = if !good.is_empty() && c.samples > 0 {
        Status::Measured
    } else {
        Status::Failed
    };
    if c.status == Status::Failed && c.note.is_none() {
        c.note = Some("no complete round was measured".into());
    }
    if c.lossy {
        let n = format!(
            "lossy: {} of {} samples lost (> 1 %), counted as +∞; misses its targets",
            c.lost, c.samples
        );
        c.note = Some(c.note.map_or(n.clone(), |o| format!("{n}; {o}")));
    }
    c
}

fn placement_off(p: Placement, remote_off: Option<&str>) -> bool {
    p.is_remote() && remote_off.is_some()
}

/// The host and scheduling facts from the engines' reports.
pub fn host_of(runs: &[RunOutcome]) -> Host {
    let mut h = Host::default();
    let mut senders = BTreeSet::new();
    let mut spin = BTreeSet::new();
    let mut denied = BTreeSet::new();
    let mut procs = BTreeSet::new();
    let mut woken = BTreeSet::new();
    let mut locked = true;
    let mut any = false;
    for o in runs {
        for n in o.reports.iter().flat_map(|r| r.nodes.iter()) {
            let Some(c) = &n.report else { continue };
            if !any {
                h.cpu = c.host.cpu.clone();
                h.cores = c.host.online_cores;
                h.kernel = c.host.kernel.clone();
                h.preempt_rt = c.host.preempt_rt;
                h.preemption = c.host.preemption.clone();
                h.rt_throttling = c.host.rt_throttling;
                any = true;
            }
            locked &= c.host.memory_locked;
            let execs: Vec<String> = c
                .executors
                .iter()
                .map(|e| match &e.obtained {
                    Some(ob) => format!(
                        "{} {} core {}",
                        ob.policy,
                        ob.priority,
                        ob.core.map_or("none".to_string(), |c| c.to_string())
                    ),
                    None => "not started".to_string(),
                })
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect();
            let threads: Vec<String> = n.port_threads.iter().map(threads_line).collect();
            // The thread that runs woken receivers of a same-host or remote run: that of a
            // receivers node of passive components only (a node of spinners has executors,
            // and its port service thread runs none of them). Same-engine receivers run on
            // their sender's thread.
            if n.node == crate::profile::RECEIVER_NODE && c.executors.is_empty() {
                for t in n.port_threads.iter().filter(|t| t.obtained.is_some()) {
                    woken.insert(threads_line(t));
                }
            }
            procs.insert(format!(
                "{} engine: executors {} | port service threads {} | mlockall {} | CPU latency \
                 request {} | preemption {}",
                n.node,
                if execs.is_empty() {
                    "none (passive components only: they run on the port service thread)"
                        .to_string()
                } else {
                    execs.join(", ")
                },
                if threads.is_empty() {
                    "not reported".to_string()
                } else {
                    threads.join(", ")
                },
                if c.host.memory_locked { "yes" } else { "no" },
                c.host
                    .cpu_latency_us
                    .map_or("none".to_string(), |us| format!("{us} µs")),
                c.host.preemption.as_deref().unwrap_or("unknown")
            ));
            for w in &c.host.warnings {
                denied.insert(w.clone());
            }
            for e in &c.executors {
                let Some(ob) = &e.obtained else { continue };
                let line = format!(
                    "{} {} core {}",
                    ob.policy,
                    ob.priority,
                    ob.core.map_or("none".to_string(), |c| c.to_string())
                );
                for d in &ob.denied {
                    denied.insert(d.clone());
                }
                if e.members.iter().any(|m| crate::profile::is_sender(m)) {
                    senders.insert(line);
                } else {
                    spin.insert(line);
                }
            }
        }
    }
    h.memory_locked = any && locked;
    h.senders_obtained = senders.into_iter().collect();
    h.spinning_receivers_obtained = spin.into_iter().collect();
    h.denied = denied.into_iter().collect();
    h.processes = procs.into_iter().collect();
    h.woken_receivers = format!(
        "same-engine: passive components, on_event and on_request run on the sender's thread \
         (the caller's executor, inside its send or call); same-host and remote: on the \
         receivers engine's port service thread (the engine schedules it at the highest \
         realtime priority of the node's executors, not pinned; a node of passive components \
         only has none): obtained {}",
        if woken.is_empty() {
            "- (no engine reported it)".to_string()
        } else {
            woken.into_iter().collect::<Vec<_>>().join(", ")
        }
    );
    h
}

/// `iceoryx2 SCHED_OTHER 0 core none` of a port service thread that started.
fn threads_line(t: &opros::engine::report::PortThreadReport) -> String {
    match &t.obtained {
        Some(ob) => format!(
            "{} {} {} core {}",
            t.transport,
            ob.policy,
            ob.priority,
            ob.core.map_or("none".to_string(), |c| c.to_string())
        ),
        None => format!("{} not started", t.transport),
    }
}

/// The raw rows (one per figure of each case, over every repeat), with the cells compared with
/// each.
pub fn raw_rows(raws: &[Vec<RawOutcome>], cells: &[Cell]) -> Vec<RawRow> {
    let mut out = Vec::new();
    for case in RawCase::all() {
        let runs: Vec<&RawOutcome> = raws
            .iter()
            .flat_map(|v| v.iter().filter(|r| r.case == case))
            .collect();
        if runs.is_empty() {
            continue;
        }
        for leg in 0..case.legs() {
            out.push(raw_row(&case, leg, &runs, cells));
        }
    }
    out
}

fn raw_row(case: &RawCase, leg: usize, runs: &[&RawOutcome], cells: &[Cell]) -> RawRow {
    let good: Vec<&&RawOutcome> = runs.iter().filter(|r| r.error.is_none()).collect();
    let mut all = Series::default();
    let mut rounds = Series::default();
    for r in &good {
        let (m, rd) = leg_series(&r.stats, leg);
        all.add(&m);
        rounds.add(&rd);
    }
    let s = all.summary();
    let p50 = repeated(
        good.iter()
            .map(|r| leg_series(&r.stats, leg).0.summary().p50_ms),
    );
    let round_p50 = repeated(
        good.iter()
            .map(|r| leg_series(&r.stats, leg).1.summary().p50_ms),
    );
    let ok = !good.is_empty() && s.samples > 0;
    let mut notes = Vec::new();
    for (i, r) in runs.iter().enumerate() {
        if let Some(e) = &r.error {
            notes.push(format!("repeat {}: {e}", i + 1));
        }
        let t = &r.totals;
        for (n, what) in [
            (t.mismatches, "mismatched messages"),
            (t.timeouts, "calls timed out"),
            (t.send_failures, "sends refused"),
            (t.call_failures, "calls failed"),
            (t.overflow, "log records dropped"),
        ] {
            if n > 0 {
                notes.push(format!("repeat {}: {n} {what}", i + 1));
            }
        }
    }
    if s.lost > 0 {
        notes.push(format!("{} lost samples (+∞)", s.lost));
    }
    if !case.is_baseline() {
        notes.push(
            "reference, not a baseline: busy-polling on both ends, nobody can sleep (the \
             platform's callers and providers do)"
                .to_string(),
        );
    }
    let label = case.row_label(leg);
    let fan = case.spec.topology != Topology::OneToOne;
    RawRow {
        case: label.clone(),
        status: if ok { Status::Measured } else { Status::Failed },
        p50_ms: ok.then_some(p50.median).flatten(),
        p50_spread_ms: ok.then_some(p50.spread).flatten(),
        p99_ms: ok.then_some(s.p99_ms),
        max_ms: ok.then_some(s.max_ms),
        samples: s.samples,
        lost: s.lost,
        round_p50_ms: (ok && fan).then_some(round_p50.median).flatten(),
        round_p99_ms: (ok && fan).then(|| rounds.summary().p99_ms),
        compared_with: cells
            .iter()
            .filter(|c| c.baseline.as_deref() == Some(label.as_str()))
            .map(|c| c.key().label())
            .collect(),
        method: case.method(),
        note: (!notes.is_empty()).then(|| notes.join("; ")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_runs_every_cell_is_listed_with_its_rule() {
        let cells = build_cells(&[], &[], &[], &|_| false, None);
        // same-engine and same-host: 36 measured-or-skipped + 4 NA each; remote: 24
        // measured-or-skipped + 4 NA; remote over TLS: the 16 twins (every one-int cell, the
        // million-int 1:1 ones).
        let count = |s: Status| cells.iter().filter(|c| c.status == s).count();
        assert_eq!(count(Status::Skipped), 36 + 36 + 24 + 16);
        assert_eq!(count(Status::NotApplicable), 12);
        // The paper's figures go with the same-engine and remote cells, the raw baselines with
        // the same-host ones.
        for c in &cells {
            assert_eq!(
                c.paper_ms.is_some(),
                c.placement.has_paper() && c.status != Status::NotApplicable,
                "{}",
                c.key().label()
            );
            assert_eq!(
                c.baseline.is_some(),
                matches!(c.placement, Placement::SameHost | Placement::RemoteTls)
                    && c.status != Status::NotApplicable,
                "{}",
                c.key().label()
            );
        }
        assert!(
            cells
                .iter()
                .filter(|c| c.status == Status::NotApplicable)
                .all(|c| c.kind == Kind::Service
                    && c.topology.receivers() > 1
                    && c.paper_ms.is_none())
        );
        assert!(cells.iter().all(|c| c.p50_ms.is_none()));
        // Selected but not run: failed, except remote cells where namespaces are unavailable.
        let off = build_cells(&[], &[], &[], &|_| true, Some("no namespaces"));
        for c in &off {
            match (c.status, c.placement) {
                (Status::NotApplicable, _) => {}
                (Status::Skipped, Placement::Remote | Placement::RemoteTls) => {
                    assert_eq!(c.note.as_deref(), Some("no namespaces"))
                }
                (Status::Failed, Placement::SameEngine | Placement::SameHost) => {}
                other => panic!("{}: {other:?}", c.key().label()),
            }
        }
        let json = serde_json::to_value(&cells[0]).unwrap();
        for f in [
            "kind",
            "topology",
            "placement",
            "payload",
            "variant",
            "status",
            "paper_ms",
            "p50_ms",
            "p99_ms",
            "max_ms",
            "samples",
            "lost",
            "p50_spread_ms",
            "round_p50_ms",
            "baseline",
            "vs_baseline",
            "hw_normalised",
        ] {
            assert!(json.get(f).is_some(), "field {f}");
        }
        assert_eq!(json["topology"], "1:1");
        assert_eq!(json["payload"], "int");
    }
}
