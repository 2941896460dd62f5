//! The results of a whole run: every cell of the table, the copy benchmark, raw iceoryx2, the
//! host, and the targets checked against the figures.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};

use crate::analysis::{Summary, summarize};
use crate::cells::{
    self, CellKey, Fill, Kind, Payload, Placement, Receiver, RunSpec, SERVICE_NA, Topology,
};
use crate::raw::RawOutcome;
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

/// One cell of the table.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Cell {
    /// `data`, `event` or `service`.
    pub kind: Kind,
    /// `1:1`, `1:M`, `N:1` or `N:M`.
    pub topology: Topology,
    /// `local` or `remote`.
    pub placement: Placement,
    /// `int` or `1M`.
    pub payload: Payload,
    /// Where a cell has several: `spin`/`woken` (data, one int), `zero-copy`/`copy-in` (a
    /// million ints), `request`/`round-trip` (services).
    pub variant: Option<String>,
    /// `measured`, `NA`, `pending` (or `failed`, `skipped`).
    pub status: Status,
    /// The paper's figure (ms), `null` where the paper has NA.
    pub paper_ms: Option<f64>,
    /// Our median (ms).
    pub p50_ms: Option<f64>,
    /// Our 99th percentile (ms).
    pub p99_ms: Option<f64>,
    /// Our maximum (ms).
    pub max_ms: Option<f64>,
    /// Rounds measured (after warm-up).
    pub samples: u64,
    /// Paper ÷ our median.
    pub ratio: Option<f64>,
    /// Our 99.9th percentile (ms).
    pub p999_ms: Option<f64>,
    /// Our minimum (ms).
    pub min_ms: Option<f64>,
    /// How the receivers waited.
    pub receiver: Option<Receiver>,
    /// How a million ints were sent.
    pub fill: Option<Fill>,
    /// Sender period (ms).
    pub period_ms: Option<f64>,
    /// Rounds discarded as warm-up.
    pub warmup: u64,
    /// Rounds in which some receiver missed some message (or a caller its response).
    pub lost: u64,
    /// Why NA / pending / failed, and anything unusual in the run.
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
            ratio: None,
            p999_ms: None,
            min_ms: None,
            receiver: None,
            fill: None,
            period_ms: None,
            warmup: 0,
            lost: 0,
            note,
        }
    }

    fn fill_from(&mut self, s: &Summary) {
        self.samples = s.samples;
        if s.samples > 0 {
            self.p50_ms = Some(s.p50_ms);
            self.p99_ms = Some(s.p99_ms);
            self.max_ms = Some(s.max_ms);
            self.p999_ms = Some(s.p999_ms);
            self.min_ms = Some(s.min_ms);
            self.ratio = self
                .paper_ms
                .filter(|_| s.p50_ms > 0.0)
                .map(|p| p / s.p50_ms);
        }
    }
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
    /// Senders' executors: policy, priority, core obtained (from the engines' reports).
    pub senders_obtained: Vec<String>,
    /// Spinning receivers' threads: obtained (from the engines' reports).
    pub spinning_receivers_obtained: Vec<String>,
    /// Woken receivers (passive, `on_event`, `on_request`): the thread they run on.
    pub woken_receivers: String,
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
    /// Median (ms).
    pub p50_ms: f64,
    /// 99th percentile (ms).
    pub p99_ms: f64,
    /// Maximum (ms).
    pub max_ms: f64,
    /// Copies measured.
    pub samples: u64,
    /// Paper ÷ our median.
    pub ratio: Option<f64>,
}

/// One raw iceoryx2 row beside the platform's figure.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawRow {
    /// `int spin`, `int woken`, `1M zero-copy`, `1M copy-in` (1:1, data).
    pub case: String,
    /// `measured` or `failed`.
    pub status: Status,
    /// Median (ms).
    pub p50_ms: Option<f64>,
    /// 99th percentile (ms).
    pub p99_ms: Option<f64>,
    /// Maximum (ms).
    pub max_ms: Option<f64>,
    /// Rounds measured.
    pub samples: u64,
    /// The platform cell it is compared with.
    pub platform_cell: String,
    /// Its median (ms).
    pub platform_p50_ms: Option<f64>,
    /// Platform ÷ raw, medians.
    pub overhead_ratio: Option<f64>,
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
    /// `µs`, `×` (ratio).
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
    /// Host and scheduling.
    pub host: Host,
    /// Every cell of the paper's Table 1.
    pub cells: Vec<Cell>,
    /// Copying a million ints into another vector.
    pub copy_benchmark: CopyRow,
    /// Raw iceoryx2, 1:1.
    pub raw_iceoryx2: Vec<RawRow>,
    /// The targets.
    pub targets: Vec<TargetCheck>,
}

fn note_of(o: &RunOutcome) -> Option<String> {
    let mut notes = Vec::new();
    if let Some(e) = &o.error {
        notes.push(format!("{e} (run directory {})", o.dir.display()));
    }
    if !o.totals.is_clean() {
        notes.push(format!("log counters: {:?}", o.totals));
    }
    if o.deadline_misses > 0 {
        notes.push(format!("{} sender deadline misses", o.deadline_misses));
    }
    (!notes.is_empty()).then(|| notes.join("; "))
}

/// Every cell, in table order: measured ones from `runs`, NA ones by rule. Where `remote_off`
/// gives a reason (no network namespaces here), the remote cells are skipped with it.
pub fn build_cells(
    runs: &[RunOutcome],
    selected: &dyn Fn(&RunSpec) -> bool,
    remote_off: Option<&str>,
) -> Vec<Cell> {
    let mut out = Vec::new();
    let planned = cells::all_runs();
    for placement in [Placement::Local, Placement::Remote] {
        for payload in [Payload::Int, Payload::Million] {
            for kind in Kind::ALL {
                for topology in Topology::ALL {
                    if kind == Kind::Service && topology.receivers() > 1 {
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
                        let outcome = runs.iter().find(|o| o.spec == *spec);
                        for (i, key) in spec.cells().iter().enumerate() {
                            let mut c = Cell::blank(key, Status::Skipped, None);
                            c.receiver = Some(spec.receiver);
                            c.fill = spec.fill;
                            c.period_ms = Some(spec.period().as_secs_f64() * 1e3);
                            match outcome {
                                None if placement == Placement::Remote && remote_off.is_some() => {
                                    c.note = remote_off.map(str::to_string);
                                }
                                None => {
                                    if selected(spec) {
                                        c.status = Status::Failed;
                                        c.note = Some("not run".into());
                                    }
                                }
                                Some(o) => {
                                    let hist = if i == 0 {
                                        o.stats.one_way.as_ref()
                                    } else {
                                        o.stats.round_trip.as_ref()
                                    };
                                    let s = hist.map(summarize).unwrap_or_default();
                                    c.fill_from(&s);
                                    c.warmup = o.stats.warmup;
                                    c.lost = if i == 0 {
                                        o.stats.lost
                                    } else {
                                        o.stats.lost_responses
                                    };
                                    c.note = note_of(o);
                                    c.status = if o.error.is_none() && s.samples > 0 {
                                        Status::Measured
                                    } else {
                                        Status::Failed
                                    };
                                    if c.status == Status::Failed && c.note.is_none() {
                                        c.note = Some("no complete round was measured".into());
                                    }
                                }
                            }
                            out.push(c);
                        }
                    }
                }
            }
        }
    }
    out
}

/// The host and scheduling facts from the engines' reports.
pub fn host_of(runs: &[RunOutcome]) -> Host {
    let mut h = Host::default();
    let mut senders = BTreeSet::new();
    let mut spin = BTreeSet::new();
    let mut denied = BTreeSet::new();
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
                if n.node == crate::profile::SENDER_NODE {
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
    h.woken_receivers = "passive components, on_event and on_request run on the engine's port \
                         service thread, which the engine schedules at the highest realtime \
                         priority of the node's executors, not pinned; the receivers node of a \
                         woken cell holds only passive components, so it runs SCHED_OTHER (the \
                         engine's report does not list that thread)"
        .to_string();
    h
}

/// The raw rows beside their platform cells.
pub fn raw_rows(raw: &[RawOutcome], cells: &[Cell]) -> Vec<RawRow> {
    raw.iter()
        .map(|r| {
            let s = r.stats.one_way.as_ref().map(summarize).unwrap_or_default();
            let key = r.case.platform_run().cells().remove(0);
            let platform = cells.iter().find(|c| c.key() == key);
            let pp50 = platform.and_then(|c| c.p50_ms);
            let ok = r.error.is_none() && s.samples > 0;
            let mut notes = Vec::new();
            if let Some(e) = &r.error {
                notes.push(e.clone());
            }
            if r.mismatches > 0 {
                notes.push(format!("{} mismatched messages", r.mismatches));
            }
            if r.stats.lost > 0 {
                notes.push(format!("{} lost rounds", r.stats.lost));
            }
            RawRow {
                case: r.case.label(),
                status: if ok { Status::Measured } else { Status::Failed },
                p50_ms: ok.then_some(s.p50_ms),
                p99_ms: ok.then_some(s.p99_ms),
                max_ms: ok.then_some(s.max_ms),
                samples: s.samples,
                platform_cell: key.label(),
                platform_p50_ms: pp50,
                overhead_ratio: match (pp50, ok) {
                    (Some(p), true) if s.p50_ms > 0.0 => Some(p / s.p50_ms),
                    _ => None,
                },
                note: (!notes.is_empty()).then(|| notes.join("; ")),
            }
        })
        .collect()
}

fn find<'a>(cells: &'a [Cell], key: &CellKey) -> Option<&'a Cell> {
    cells
        .iter()
        .find(|c| c.key() == *key && c.status == Status::Measured)
}

fn local(kind: Kind, topology: Topology, payload: Payload, variant: Option<&str>) -> CellKey {
    CellKey {
        kind,
        topology,
        placement: Placement::Local,
        payload,
        variant: variant.map(str::to_string),
    }
}

/// Checks the targets against the figures.
pub fn targets(cells: &[Cell], copy: &CopyRow, raw: &[RawRow]) -> Vec<TargetCheck> {
    let mut t = Vec::new();
    // 1. Every cell at least 10x faster than the paper (medians).
    for c in cells
        .iter()
        .filter(|c| c.status == Status::Measured && c.paper_ms.is_some())
    {
        t.push(TargetCheck {
            target: "every cell ≥ 10× faster than the paper (paper ÷ p50)".into(),
            subject: c.key().label(),
            value: c.ratio,
            limit: 10.0,
            unit: "×".into(),
            met: c.ratio.is_some_and(|r| r >= 10.0),
        });
    }
    // 2. Local one int: p50 <= 2 µs spinning, <= 15 µs woken.
    for topology in Topology::ALL {
        for (kind, variant, limit, what) in [
            (Kind::Data, Some("spin"), 2.0, "spinning"),
            (Kind::Data, Some("woken"), 15.0, "woken"),
            (Kind::Event, None, 15.0, "woken"),
            (Kind::Service, Some("request"), 15.0, "woken"),
        ] {
            if let Some(c) = find(cells, &local(kind, topology, Payload::Int, variant)) {
                let us = c.p50_ms.map(|v| v * 1e3);
                t.push(TargetCheck {
                    target: format!("local one int: p50 ≤ {limit} µs with a {what} receiver"),
                    subject: c.key().label(),
                    value: us,
                    limit,
                    unit: "µs".into(),
                    met: us.is_some_and(|v| v <= limit),
                });
            }
        }
    }
    // 3. A million ints zero-copy <= 2x the one-int figure (same kind, topology, receiver).
    for kind in [Kind::Data, Kind::Event] {
        for topology in Topology::ALL {
            let int_variant = if kind == Kind::Data {
                Some("spin")
            } else {
                None
            };
            let a = find(
                cells,
                &local(kind, topology, Payload::Million, Some("zero-copy")),
            );
            let b = find(cells, &local(kind, topology, Payload::Int, int_variant));
            if let (Some(a), Some(b)) = (a, b) {
                let r = match (a.p50_ms, b.p50_ms) {
                    (Some(x), Some(y)) if y > 0.0 => Some(x / y),
                    _ => None,
                };
                t.push(TargetCheck {
                    target: "a million ints zero-copy ≤ 2× the one-int figure (p50 ÷ p50)".into(),
                    subject: format!("{} vs {}", a.key().label(), b.key().label()),
                    value: r,
                    limit: 2.0,
                    unit: "×".into(),
                    met: r.is_some_and(|v| v <= 2.0),
                });
            }
        }
    }
    // 4. Copy-in <= 1.3x the copy row (a round of N senders makes N copies); local cells (a
    // remote copy-in also crosses the network).
    for c in cells.iter().filter(|c| {
        c.status == Status::Measured
            && c.placement == Placement::Local
            && c.fill == Some(Fill::CopyIn)
            && c.variant.as_deref() != Some("round-trip")
    }) {
        let copies = c.topology.senders() as f64;
        let r = c.p50_ms.map(|v| v / (copy.p50_ms * copies));
        t.push(TargetCheck {
            target: "copy-in ≤ 1.3× the copy benchmark row (p50 ÷ (senders × copy p50))".into(),
            subject: c.key().label(),
            value: r,
            limit: 1.3,
            unit: "×".into(),
            met: r.is_some_and(|v| v <= 1.3),
        });
    }
    // 5. Port-layer overhead <= 1.3x raw iceoryx2.
    for r in raw {
        t.push(TargetCheck {
            target: "port-layer overhead ≤ 1.3× raw iceoryx2 (p50 ÷ p50)".into(),
            subject: format!("{} vs raw {}", r.platform_cell, r.case),
            value: r.overhead_ratio,
            limit: 1.3,
            unit: "×".into(),
            met: r.overhead_ratio.is_some_and(|v| v <= 1.3),
        });
    }
    t
}

/// The 1-minute load average.
pub fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_runs_every_cell_is_listed_with_its_rule() {
        let cells = build_cells(&[], &|_| false, None);
        // local: 36 measured-or-skipped + 4 NA; remote: 24 measured-or-skipped + 4 NA.
        let count = |s: Status| cells.iter().filter(|c| c.status == s).count();
        assert_eq!(count(Status::Skipped), 36 + 24);
        assert_eq!(count(Status::NotApplicable), 8);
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
        let off = build_cells(&[], &|_| true, Some("no namespaces"));
        for c in &off {
            match (c.status, c.placement) {
                (Status::NotApplicable, _) => {}
                (Status::Skipped, Placement::Remote) => {
                    assert_eq!(c.note.as_deref(), Some("no namespaces"))
                }
                (Status::Failed, Placement::Local) => {}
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
        ] {
            assert!(json.get(f).is_some(), "field {f}");
        }
        assert_eq!(json["topology"], "1:1");
        assert_eq!(json["payload"], "int");
    }
}
