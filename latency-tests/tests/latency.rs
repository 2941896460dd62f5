//! `latency-tests` end to end: `--quick` fills every cell of the table (not the figures), and
//! the latency components allocate nothing in steady state.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::BTreeSet;
use std::process::Command;
use std::sync::Arc;
use std::time::Duration;

use latency_tests::probes::{ProbeReceiver, ProbeSender};
use rt_executor::port::{Event, InputPolicy};
use rt_executor::{
    Component, ComponentResult, ComponentSpec, Container, ContainerConfig, Context, ExecutionMode,
    Properties, ServiceRequest,
};
use serde_json::Value;
use shm_ports::{Connection, ShmPorts, remove_namespace};

// ------------------------------------------------------------------------------------------
// The quick run
// ------------------------------------------------------------------------------------------

const KINDS: [&str; 3] = ["data", "event", "service"];
const TOPOLOGIES: [&str; 4] = ["1:1", "1:M", "N:1", "N:M"];
const PLACEMENTS: [&str; 4] = ["same-engine", "same-host", "remote", "remote-tls"];
const PAYLOADS: [&str; 2] = ["int", "1M"];

fn expected_variants(kind: &str, placement: &str, payload: &str) -> BTreeSet<Option<&'static str>> {
    let v: &[Option<&str>] = match (kind, placement, payload) {
        ("data", "same-engine" | "same-host", "int") => &[Some("spin"), Some("woken")],
        ("data", "remote" | "remote-tls", "int") => &[Some("woken")],
        ("data" | "event", "same-engine" | "same-host", "1M") => {
            &[Some("zero-copy"), Some("copy-in")]
        }
        ("data" | "event", "remote" | "remote-tls", "1M") => &[Some("copy-in")],
        ("event", _, "int") => &[None],
        ("service", _, _) => &[Some("request"), Some("round-trip")],
        _ => &[],
    };
    v.iter().copied().collect()
}

/// Whether the run could not measure the remote rows here (no network namespaces).
fn remote_off(cells: &[&Value]) -> bool {
    let off = cells.iter().any(|c| c["status"] == "skipped");
    use std::os::unix::fs::MetadataExt as _;
    let root = std::fs::metadata("/proc/self").is_ok_and(|m| m.uid() == 0);
    if off && root {
        panic!("remote cells skipped although this test runs as root: {cells:?}");
    }
    off
}

#[test]
fn a_quick_run_fills_every_cell_of_table_1() {
    let out = tempfile::tempdir().expect("temporary directory");
    // One repeat (the median and spread over repeats are unit-tested in `aggregate`); the
    // spread of one repeat is its own median.
    let run = Command::new(env!("CARGO_BIN_EXE_latency-tests"))
        .args(["--quick", "--repeat", "1", "--no-progress", "--out"])
        .arg(out.path())
        .output()
        .expect("the latency-tests binary runs");
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        run.status.success(),
        "latency-tests --quick failed ({})\nstdout:\n{stdout}\nstderr:\n{stderr}",
        run.status
    );
    assert!(
        stdout.contains("paper/p50"),
        "no table on stdout:\n{stdout}"
    );

    let json: Value = serde_json::from_slice(
        &std::fs::read(out.path().join("table1.json")).expect("table1.json written"),
    )
    .expect("table1.json is JSON");
    assert_eq!(json["mode"], "quick");
    let cells = json["cells"].as_array().expect("a list of cells");

    let mut seen = 0;
    for kind in KINDS {
        for topology in TOPOLOGIES {
            for placement in PLACEMENTS {
                for payload in PAYLOADS {
                    let here: Vec<&Value> = cells
                        .iter()
                        .filter(|c| {
                            c["kind"] == kind
                                && c["topology"] == topology
                                && c["placement"] == placement
                                && c["payload"] == payload
                        })
                        .collect();
                    let name = format!("{kind} {topology} {placement} {payload}");
                    let na = kind == "service" && (topology == "1:M" || topology == "N:M");
                    // The TLS rows are twins of the one-int remote cells and of the million-int
                    // 1:1 ones (no NA cells of their own).
                    if placement == "remote-tls" && (na || (payload == "1M" && topology != "1:1")) {
                        assert!(here.is_empty(), "{name}: not a TLS twin");
                        continue;
                    }
                    assert!(!here.is_empty(), "cell {name} is missing");
                    seen += here.len();
                    for c in &here {
                        for field in CELL_FIELDS {
                            assert!(c.get(field).is_some(), "cell {name} lacks '{field}'");
                        }
                    }
                    if na {
                        assert_eq!(here.len(), 1, "{name}");
                        let c = here[0];
                        assert_eq!(c["status"], "NA", "{name}");
                        assert!(c["paper_ms"].is_null(), "{name}: the paper has NA");
                        assert!(c["p50_ms"].is_null(), "{name}");
                        let note = c["note"].as_str().unwrap_or("");
                        assert!(note.contains("exactly one provided port"), "{name}: {note}");
                    } else if placement.starts_with("remote") && remote_off(&here) {
                        // No network namespaces (not root): skipped, with the reason.
                        for c in &here {
                            assert_eq!(c["status"], "skipped", "{name}");
                            let note = c["note"].as_str().unwrap_or("");
                            assert!(note.contains("network namespaces"), "{name}: {note}");
                            assert!(c["p50_ms"].is_null(), "{name}: no figure");
                        }
                    } else {
                        let variants: BTreeSet<Option<&str>> =
                            here.iter().map(|c| c["variant"].as_str()).collect();
                        assert_eq!(
                            variants,
                            expected_variants(kind, placement, payload),
                            "{name}"
                        );
                        for c in &here {
                            let label = format!("{name} {:?}", c["variant"]);
                            check_measured(c, &label, topology, placement);
                        }
                    }
                }
            }
        }
    }
    assert_eq!(seen, cells.len(), "cells outside the table");
    // 36 same-engine cells, 36 same-host ones, 24 remote ones, 12 NA, 16 TLS twins.
    assert_eq!(cells.len(), 124);

    let copy = &json["copy_benchmark"];
    assert_eq!(copy["paper_ms"], 7.61);
    assert!(copy["samples"].as_u64().unwrap_or(0) > 0);
    assert_eq!(json["repeats"], 1);
    assert_eq!(copy["repeat_p50_ms"].as_array().map(Vec::len), Some(1));
    let raw = json["raw_iceoryx2"].as_array().expect("raw rows");
    // One case per same-host run (services: two figures each, with notifiers and, as a reference,
    // busy-polling): 16 data + 12 event + 4 service runs × 2 cases × 2 figures.
    assert_eq!(raw.len(), 16 + 12 + 16);
    for r in raw {
        assert_eq!(r["status"], "measured", "{r}");
        assert!(r["samples"].as_u64().unwrap_or(0) > 0, "{r}");
        let of = r["compared_with"].as_array().expect("compared_with");
        let case = r["case"].as_str().unwrap_or("");
        // Only the busy-polling service references are the baseline of no cell.
        assert_eq!(
            of.is_empty(),
            case.contains("request-response "),
            "{r}: compared with {of:?}"
        );
        let fan = !case.contains(" 1:1 ");
        assert_eq!(!r["round_p50_ms"].is_null(), fan, "{r}: round figure");
    }
    // Every cell naming a baseline names a raw case and has its ratio to it.
    let names: BTreeSet<&str> = raw.iter().filter_map(|r| r["case"].as_str()).collect();
    let with_baseline: Vec<&Value> = cells.iter().filter(|c| !c["baseline"].is_null()).collect();
    // Every same-host cell has its raw baseline, the same-engine and plain remote ones none, a
    // TLS one its plain TCP twin.
    let (local, tls): (Vec<&Value>, Vec<&Value>) = with_baseline
        .into_iter()
        .partition(|c| c["placement"] == "same-host");
    assert_eq!(local.len(), 36);
    assert_eq!(tls.len(), 16);
    for c in tls {
        assert_eq!(c["placement"], "remote-tls", "{c}");
        let b = c["baseline"].as_str().unwrap_or("");
        let twin = cells.iter().find(|t| {
            t["placement"] == "remote"
                && [&t["kind"], &t["topology"], &t["payload"]]
                    .iter()
                    .zip([&c["kind"], &c["topology"], &c["payload"]])
                    .all(|(a, b)| a == &b)
                && t["variant"] == c["variant"]
        });
        assert!(twin.is_some(), "{c}: no plain twin");
        assert!(b.contains(" remote "), "{c}");
    }
    for c in local {
        let b = c["baseline"].as_str().unwrap_or("");
        assert!(names.contains(b), "{c}");
        // A ratio wherever both medians are finite (a busy machine may censor either).
        let raw_p50 = raw
            .iter()
            .find(|r| r["case"] == b)
            .map(|r| figure(&r["p50_ms"]));
        let finite = |v: Option<f64>| v.is_some_and(f64::is_finite);
        if finite(figure(&c["p50_ms"])) && raw_p50.is_some_and(finite) {
            assert!(finite(figure(&c["vs_baseline"])), "{c}");
        }
    }
    let targets = json["targets"].as_array().expect("targets");
    assert!(!targets.is_empty());
    // A lossy cell misses its targets.
    for t in targets {
        if t["subject"].as_str().unwrap_or("").ends_with("(lossy)") {
            assert_eq!(t["met"], false, "{t}");
        }
    }
    let host = &json["host"];
    assert!(host["cores"].as_u64().unwrap_or(0) > 0);
    assert!(!host["senders_obtained"].as_array().unwrap().is_empty());
    assert!(!host["processes"].as_array().unwrap().is_empty());
    // What the engines' port service threads obtained, read from their reports: every engine
    // lists its own, and the woken receivers' line names what theirs got.
    for p in host["processes"].as_array().unwrap() {
        assert!(
            p.as_str()
                .unwrap_or("")
                .contains("port service threads iceoryx2 "),
            "{p}"
        );
    }
    assert!(
        host["woken_receivers"]
            .as_str()
            .unwrap_or("")
            .contains("obtained iceoryx2 SCHED_"),
        "{host}"
    );
    assert!(host["steal_pct"].as_f64().is_some(), "{host}");
    assert!(!json["commit"].as_str().unwrap_or("").is_empty());

    let md = std::fs::read_to_string(out.path().join("table1.md")).expect("table1.md");
    assert!(md.contains("| kind | topology |"));
    let svg = std::fs::read_to_string(out.path().join("table1.svg")).expect("table1.svg");
    assert!(svg.contains("<svg") && svg.contains("paper"));

    check_exit_code_logic(&json);
}

/// Fields every cell carries in table1.json.
const CELL_FIELDS: [&str; 18] = [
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
    "lossy",
    "steal_pct",
    "high_steal",
    "receiver",
    "repeats",
];

/// A figure in table1.json: a number, or "inf" when censored by lost samples.
fn figure(v: &Value) -> Option<f64> {
    match v {
        Value::String(s) if s == "inf" => Some(f64::INFINITY),
        v => v.as_f64(),
    }
}

/// A measured cell: its figures, the censoring of lost samples and the repeats' spread.
fn check_measured(c: &Value, label: &str, topology: &str, placement: &str) {
    assert_eq!(c["status"], "measured", "{label}: {:?}", c["note"]);
    // The paper's local figures go with the same-engine cells; a same-host cell has none (nor
    // a hardware-normalised ratio to it).
    let paper = placement != "same-host";
    assert_eq!(c["paper_ms"].as_f64().is_some(), paper, "{label}");
    let samples = c["samples"].as_u64().unwrap_or(0);
    let lost = c["lost"].as_u64().expect("lost");
    assert!(
        samples > 0 && lost <= samples,
        "{label}: {samples} / {lost}"
    );
    let p50 = figure(&c["p50_ms"]).expect("p50");
    let p99 = figure(&c["p99_ms"]).expect("p99");
    let max = figure(&c["max_ms"]).expect("max");
    assert!(
        p50 > 0.0 && p99 > 0.0 && p99 <= max,
        "{label}: {p50} {p99} {max}"
    );
    // Every attempted sample counts: a loss makes the maximum +∞, and over 1 % is lossy.
    assert_eq!(
        lost > 0,
        max.is_infinite(),
        "{label}: lost {lost}, max {max}"
    );
    assert_eq!(
        c["lossy"].as_bool(),
        Some(lost * 100 > samples),
        "{label}: {lost} of {samples}"
    );
    // Fan cells have their round figure; 1:1 cells do not need one.
    if topology != "1:1" {
        let r = figure(&c["round_p50_ms"]).expect("round p50 of a fan cell");
        assert!(r > 0.0, "{label}");
    }
    // The spread of the repeats holds the median.
    assert_eq!(c["repeats"], 1, "{label}");
    let sp = c["p50_spread_ms"].as_array().expect("spread");
    let (lo, hi) = (figure(&sp[0]).unwrap(), figure(&sp[1]).unwrap());
    assert!(lo <= p50 && p50 <= hi, "{label}: {lo} {p50} {hi}");
    if p50.is_finite() {
        assert_eq!(
            figure(&c["hw_normalised"]).is_some_and(|v| v > 0.0),
            paper,
            "{label} ({placement})"
        );
    }
}

/// `--check` exits 1 exactly when a target is missed (checked on a rendered table1.json: the
/// logic, not the timings of this machine).
fn check_exit_code_logic(json: &Value) {
    let dir = tempfile::tempdir().expect("temporary directory");
    let run = |j: &Value| {
        let file = dir.path().join("table1.json");
        std::fs::write(&file, serde_json::to_vec(j).unwrap()).unwrap();
        Command::new(env!("CARGO_BIN_EXE_latency-tests"))
            .arg("--render")
            .arg(&file)
            .arg("--check")
            .output()
            .expect("the latency-tests binary runs")
    };
    let mut all_met = json.clone();
    for t in all_met["targets"].as_array_mut().unwrap() {
        t["met"] = Value::Bool(true);
    }
    let o = run(&all_met);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut one_missed = all_met.clone();
    one_missed["targets"][0]["met"] = Value::Bool(false);
    let o = run(&one_missed);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("target missed"));
    // Without --check the same results exit 0.
    let file = dir.path().join("table1.json");
    let o = Command::new(env!("CARGO_BIN_EXE_latency-tests"))
        .arg("--render")
        .arg(&file)
        .output()
        .unwrap();
    assert!(o.status.success());
    // The measured run's own verdict: exit status 1 iff a target it lists is missed.
    let o = run(json);
    let missed = json["targets"]
        .as_array()
        .unwrap()
        .iter()
        .any(|t| t["met"] == false);
    assert_eq!(o.status.code(), Some(if missed { 1 } else { 0 }));
}

// ------------------------------------------------------------------------------------------
// Steady state allocates nothing
// ------------------------------------------------------------------------------------------

use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;

/// Allocations made inside the callbacks of component `i` (slot `i + 1`; slot 0: outside any
/// counted callback), on whatever thread runs them, while [`ARMED`] is set.
static BY_COMPONENT: [AtomicU64; 32] = [const { AtomicU64::new(0) }; 32];
/// Allocations on the stepping thread during armed cycles (every callback run there and the
/// executor's own code).
static STEPPING: AtomicU64 = AtomicU64::new(0);
static ARMED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

thread_local! {
    static CURRENT: Cell<usize> = const { Cell::new(0) };
    static STEPPING_THREAD: Cell<bool> = const { Cell::new(false) };
}

fn note_alloc() {
    if !ARMED.load(Ordering::Relaxed) {
        return;
    }
    let current = CURRENT.try_with(|c| c.get()).unwrap_or(0);
    if current > 0 {
        BY_COMPONENT[current - 1].fetch_add(1, Ordering::Relaxed);
    }
    if STEPPING_THREAD.try_with(|c| c.get()).unwrap_or(false) {
        STEPPING.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator; the counters are atomics and const-initialised
// thread locals without destructors (touching them never allocates).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        note_alloc();
        // SAFETY: same contract as ours.
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        note_alloc();
        // SAFETY: same contract as ours.
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        note_alloc();
        // SAFETY: same contract as ours.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Counts the allocations of a component's callbacks under its own number, on whatever thread
/// runs them (the stepping thread, or the port service thread for events and calls).
struct Counted<C: Component> {
    inner: C,
    slot: usize,
}

fn counted<R>(slot: usize, f: impl FnOnce() -> R) -> R {
    let was = CURRENT.with(|c| c.replace(slot + 1));
    let r = f();
    CURRENT.with(|c| c.set(was));
    r
}

impl<C: Component> Component for Counted<C> {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.inner.on_initialize(ctx)
    }
    fn on_start(&mut self, ctx: &mut Context) -> ComponentResult {
        self.inner.on_start(ctx)
    }
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        counted(self.slot, || self.inner.on_execute(ctx))
    }
    fn on_update(&mut self, ctx: &mut Context) -> ComponentResult {
        counted(self.slot, || self.inner.on_update(ctx))
    }
    fn on_event(&mut self, ctx: &mut Context, event: &Event<'_>) -> ComponentResult {
        counted(self.slot, || self.inner.on_event(ctx, event))
    }
    fn on_request(
        &mut self,
        ctx: &mut Context,
        request: &mut ServiceRequest<'_>,
    ) -> ComponentResult {
        counted(self.slot, || self.inner.on_request(ctx, request))
    }
    fn on_stop(&mut self, ctx: &mut Context) -> ComponentResult {
        self.inner.on_stop(ctx)
    }
}

fn props(list: &[(&str, &str)]) -> Properties {
    let mut p = Properties::new();
    for (k, v) in list {
        p.set(k, "std::string", v);
    }
    p
}

#[test]
fn the_probes_allocate_nothing_in_steady_state() {
    let ns = format!("lt-alloc-{}", std::process::id());
    let one = InputPolicy::Fifo { size: 1 };
    let transport = Arc::new(
        ShmPorts::builder()
            .namespace(&ns)
            .connections([
                Connection::data(("sd", "out"), ("rd", "in")),
                Connection::data(("sz", "out"), ("rz", "in")).with_queue(one),
                Connection::data(("sc", "out"), ("rc", "in")).with_queue(one),
                Connection::event(("se", "out"), ("re", "in")),
                Connection::event(("sf", "out"), ("rf", "in")).with_queue(one),
                Connection::service(("ss", "probe"), ("rs", "probe")),
                Connection::service(("sb", "probe"), ("rb", "probe")),
            ])
            .create()
            .expect("transport"),
    );
    let mut c = Container::new(ContainerConfig {
        lock_memory: false,
        ..ContainerConfig::default()
    });
    c.set_port_provider(transport.clone());
    let periodic = ExecutionMode::periodic(Duration::from_millis(1), 10);
    let passive = ExecutionMode::Passive;
    // (name, sender?, kind, payload, fill, mode). Data receivers poll in the stepped cycle;
    // event and service receivers are passive (the port service thread runs them).
    let parts = [
        ("sd", true, "data", "int", "zero-copy", periodic),
        ("sz", true, "data", "1M", "zero-copy", periodic),
        ("sc", true, "data", "1M", "copy-in", periodic),
        ("se", true, "event", "int", "zero-copy", periodic),
        ("sf", true, "event", "1M", "zero-copy", periodic),
        ("ss", true, "service", "int", "copy-in", periodic),
        ("sb", true, "service", "1M", "copy-in", periodic),
        ("rd", false, "data", "int", "", periodic),
        ("rz", false, "data", "1M", "", periodic),
        ("rc", false, "data", "1M", "", periodic),
        ("re", false, "event", "int", "", passive),
        ("rf", false, "event", "1M", "", passive),
        ("rs", false, "service", "int", "", passive),
        ("rb", false, "service", "1M", "", passive),
    ];
    for (slot, (name, sender, kind, payload, fill, mode)) in parts.iter().enumerate() {
        let p = props(&[
            ("kind", kind),
            ("payload", payload),
            ("fill", fill),
            ("capacity", "20000"),
            // A guard only: every call of the steady state is answered (checked below). A call
            // that times out is a lost sample, on an error path the transport handles (it looks
            // for a dead provider, which allocates), not the steady state measured here.
            ("call_timeout_us", "30000000"),
        ]);
        let component: Box<dyn Component> = if *sender {
            Box::new(Counted {
                inner: ProbeSender::default(),
                slot,
            })
        } else {
            Box::new(Counted {
                inner: ProbeReceiver::default(),
                slot,
            })
        };
        c.add(
            ComponentSpec::new(name, *mode).with_properties(p),
            component,
        )
        .expect("component added");
    }
    c.initialize().expect("initialised");
    let mut stepped = c.stepped().expect("stepped executor");
    c.start_components().expect("started");

    let step = |stepped: &mut rt_executor::executor::SteppedExecutor| {
        stepped.step();
        // Let the port service thread deliver the events.
        std::thread::sleep(Duration::from_micros(200));
    };
    for _ in 0..300 {
        step(&mut stepped);
    }
    const CYCLES: u64 = 2_000;
    STEPPING_THREAD.with(|s| s.set(true));
    ARMED.store(true, Ordering::SeqCst);
    for _ in 0..CYCLES {
        step(&mut stepped);
    }
    ARMED.store(false, Ordering::SeqCst);
    STEPPING_THREAD.with(|s| s.set(false));
    let by: Vec<(&str, u64)> = parts
        .iter()
        .enumerate()
        .map(|(i, p)| (p.0, BY_COMPONENT[i].load(Ordering::Relaxed)))
        .collect();
    let stepping = STEPPING.load(Ordering::Relaxed);
    let _ = c.stop();
    let report = c.report();
    let _ = c.destroy();
    drop(c);
    drop(stepped);
    transport.stop();
    drop(transport);
    let _ = remove_namespace(&ns);

    eprintln!("allocations in {CYCLES} cycles, by component: {by:?}; stepping thread: {stepping}");
    assert!(
        by.iter().all(|(_, n)| *n == 0),
        "allocations in {CYCLES} cycles, by component: {by:?}"
    );
    // Nothing else on the stepping thread either: the executor's cycle allocates nothing.
    assert_eq!(
        stepping, 0,
        "the stepping thread allocated {stepping} times ({by:?})"
    );

    // And the messages went through.
    let find = |comp: &str| {
        report
            .components
            .iter()
            .find(|x| x.name == comp)
            .expect("component in the report")
    };
    for r in ["rd", "rz", "rc"] {
        let received = find(r)
            .ports
            .first()
            .map(|p| p.counters.received)
            .unwrap_or(0);
        assert!(received >= CYCLES, "{r} received {received}");
    }
    for r in ["re", "rf"] {
        assert!(
            find(r).counters.events >= CYCLES,
            "{r}: {:?}",
            find(r).counters
        );
    }
    for r in ["rs", "rb"] {
        assert!(
            find(r).counters.requests >= CYCLES,
            "{r}: {:?}",
            find(r).counters
        );
    }
    // Every call was answered and its caller took the answer (the port's wait).
    for s in ["ss", "sb"] {
        let answered = find(s)
            .ports
            .first()
            .map(|p| p.counters.received)
            .unwrap_or(0);
        assert!(answered >= CYCLES, "{s} took {answered} answers");
    }
}
