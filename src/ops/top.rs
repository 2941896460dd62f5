//! `opros top`: a live view of a running application — per executor its wakeup latency,
//! overruns, host stalls, migrations and CPU use; per component its state and execution time;
//! per port its rate and drops. Rates and CPU use are differences between two snapshots
//! ([`super::control::Snapshot`]) over the engines' own clocks; the latencies are the
//! engines' histograms since the start of the run.
//!
//! The terminal view is ratatui's (over crossterm), refreshed every `--interval`; rates are
//! over the last `--window` (a 5 Hz port read over half a second would show 4 or 6). `--once`
//! prints one view (the second of two snapshots `--window` apart, so that rates exist) as text
//! or, with `--json`, as a [`TopView`].

use std::time::{Duration, Instant};

use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Cell, Paragraph, Row, Table};
use serde::{Deserialize, Serialize};

use super::OpsError;
use super::commands::survey;
use super::control::{NodeStatus, Snapshot};
use super::runs::{self, Run};

/// Options of `opros top`.
#[derive(Debug, Clone, clap::Args)]
pub struct TopArgs {
    /// The application (a name or a namespace); may be left out when only one runs.
    pub app: Option<String>,
    /// Print one view and exit (text, or JSON with `--json`).
    #[arg(long)]
    pub once: bool,
    /// With `--once`: print JSON.
    #[arg(long)]
    pub json: bool,
    /// Time between two refreshes of the live view.
    #[arg(long, default_value = "500ms", value_parser = humantime::parse_duration)]
    pub interval: Duration,
    /// Rates and CPU use are over the last WINDOW (`--once` takes two snapshots WINDOW apart).
    #[arg(long, default_value = "2s", value_parser = humantime::parse_duration)]
    pub window: Duration,
}

/// One view of `opros top`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TopView {
    /// The application.
    pub application: String,
    /// Its namespace.
    pub namespace: String,
    /// Its nodes, as the supervisor sees them.
    pub nodes: Vec<NodeStatus>,
    /// Every executor of every running engine.
    pub executors: Vec<ExecutorRow>,
    /// Every component.
    pub components: Vec<ComponentRow>,
    /// Every port of every component.
    pub ports: Vec<PortRow>,
}

/// One executor in [`TopView`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExecutorRow {
    /// Its node.
    pub node: String,
    /// Its name.
    pub name: String,
    /// Period (0: non-periodic).
    pub period_ms: f64,
    /// The core it is pinned to.
    pub core: Option<usize>,
    /// The policy and priority obtained (`Fifo 10`).
    pub policy: Option<String>,
    /// Cycles run.
    pub cycles: u64,
    /// Wakeup latency (release → running): median, 99th percentile, largest, in µs.
    pub wakeup_p50_us: f64,
    /// See `wakeup_p50_us`.
    pub wakeup_p99_us: f64,
    /// See `wakeup_p50_us`.
    pub wakeup_max_us: f64,
    /// Overruns its members made (the deadline monitor's events on this executor).
    pub overruns: u64,
    /// Cycles that ended after their deadline.
    pub late_cycles: u64,
    /// Releases delayed for every thread at once (the host stalled), not counted as overruns.
    pub host_stalls: u64,
    /// Migrations of members away from it.
    pub migrations: usize,
    /// The share of one core its thread used between the two last snapshots, in percent.
    pub cpu_percent: Option<f64>,
}

/// One component in [`TopView`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ComponentRow {
    /// Its node.
    pub node: String,
    /// Its name.
    pub name: String,
    /// Lifecycle state.
    pub state: rt_executor::State,
    /// The executor it runs on.
    pub executor: Option<String>,
    /// `on_execute` calls.
    pub executions: u64,
    /// `on_execute` time: median, 99th percentile, largest, in µs.
    pub execute_p50_us: f64,
    /// See `execute_p50_us`.
    pub execute_p99_us: f64,
    /// See `execute_p50_us`.
    pub execute_max_us: f64,
    /// Overruns it made.
    pub overruns: u64,
    /// Failed callbacks and panics.
    pub errors: u64,
}

/// One port in [`TopView`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PortRow {
    /// Its node.
    pub node: String,
    /// Its component.
    pub component: String,
    /// Its name.
    pub port: String,
    /// Samples, events or calls sent.
    pub sent: u64,
    /// Received.
    pub received: u64,
    /// Sent and received per second between the two last snapshots.
    pub rate_hz: Option<f64>,
    /// Lost (full queues, gaps in sequence numbers).
    pub dropped: u64,
    /// Overwritten before being read (LAST inputs).
    pub overwritten: u64,
    /// Sends that failed.
    pub send_failures: u64,
}

impl TopView {
    /// The view of `now`, with rates against `before` (the previous snapshots, if any).
    pub fn of(status: &super::control::Status, before: &[Snapshot], now: &[Snapshot]) -> TopView {
        let prev = |node: &str| before.iter().find(|s| s.node == node);
        let mut executors = Vec::new();
        let mut components = Vec::new();
        let mut ports = Vec::new();
        for s in now {
            let p = prev(&s.node).filter(|p| p.pid == s.pid && p.uptime_s < s.uptime_s);
            let dt = p.map(|p| s.uptime_s - p.uptime_s);
            for e in &s.container.executors {
                let cpu = match (p, dt) {
                    (Some(p), Some(dt)) => {
                        let was = p.executor_cpu_s.get(&e.name);
                        let is = s.executor_cpu_s.get(&e.name);
                        was.zip(is).map(|(a, b)| 100.0 * (b - a).max(0.0) / dt)
                    }
                    _ => None,
                };
                executors.push(ExecutorRow {
                    node: s.node.clone(),
                    name: e.name.clone(),
                    period_ms: e.period_ms,
                    core: e.obtained.as_ref().and_then(|o| o.core),
                    policy: e
                        .obtained
                        .as_ref()
                        .map(|o| format!("{:?} {}", o.policy, o.priority)),
                    cycles: e.cycles,
                    wakeup_p50_us: e.wakeup.p50_us,
                    wakeup_p99_us: e.wakeup.p99_us,
                    wakeup_max_us: e.wakeup.max_us,
                    overruns: s
                        .container
                        .overruns
                        .iter()
                        .filter(|o| o.executor == e.name)
                        .count() as u64,
                    late_cycles: e.late_cycles,
                    host_stalls: e.host_stalls,
                    migrations: e.migrations.len(),
                    cpu_percent: cpu,
                });
            }
            for c in &s.container.components {
                components.push(ComponentRow {
                    node: s.node.clone(),
                    name: c.name.clone(),
                    state: c.state,
                    executor: c.executor.clone(),
                    executions: c.counters.executions,
                    execute_p50_us: c.execute.p50_us,
                    execute_p99_us: c.execute.p99_us,
                    execute_max_us: c.execute.max_us,
                    overruns: c.counters.overruns,
                    errors: c.counters.errors + c.counters.panics,
                });
                for port in &c.ports {
                    let k = &port.counters;
                    let rate = p.zip(dt).and_then(|(p, dt)| {
                        let was = p
                            .container
                            .components
                            .iter()
                            .find(|x| x.name == c.name)?
                            .ports
                            .iter()
                            .find(|x| x.name == port.name)?;
                        let moved = (k.sent + k.received)
                            .saturating_sub(was.counters.sent + was.counters.received);
                        Some(moved as f64 / dt)
                    });
                    ports.push(PortRow {
                        node: s.node.clone(),
                        component: c.name.clone(),
                        port: port.name.clone(),
                        sent: k.sent,
                        received: k.received,
                        rate_hz: rate,
                        dropped: k.dropped,
                        overwritten: k.overwritten,
                        send_failures: k.send_failures,
                    });
                }
            }
        }
        TopView {
            application: status.application.clone(),
            namespace: status.namespace.clone(),
            nodes: status.nodes.clone(),
            executors,
            components,
            ports,
        }
    }
}

/// The run `opros top` watches: the one named, or the only one.
fn pick(app: Option<&str>) -> Result<Run, OpsError> {
    if let Some(a) = app {
        return runs::find(a);
    }
    let mut all = runs::list();
    match all.len() {
        1 => Ok(all.remove(0)),
        0 => Err(OpsError::NotFound(
            "no application runs for this user on this host".into(),
        )),
        _ => Err(OpsError::NotFound(format!(
            "several applications run: name one ({})",
            all.iter()
                .map(|r| format!("{} ({})", r.application, r.namespace))
                .collect::<Vec<_>>()
                .join(", ")
        ))),
    }
}

/// `opros top`.
pub fn top(args: &TopArgs) -> Result<bool, OpsError> {
    let run = pick(args.app.as_deref())?;
    if args.once {
        let (_, first) = survey(&run)?;
        std::thread::sleep(args.window);
        let (status, second) = survey(&run)?;
        let view = TopView::of(&status, &first, &second);
        if args.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&view).unwrap_or_default()
            );
        } else {
            for line in text(&view) {
                println!("{line}");
            }
        }
        return Ok(true);
    }
    if args.json {
        return Err(OpsError::NotFound("--json needs --once".into()));
    }
    if !std::io::IsTerminal::is_terminal(&std::io::stdout()) {
        return Err(OpsError::NotFound(
            "standard output is not a terminal: use `opros top --once` (with --json for a \
             program)"
                .into(),
        ));
    }
    live(&run, args.interval, args.window)
}

/// The terminal view, refreshed every `interval` until `q`, Esc or Ctrl-C, or the end of
/// the run.
fn live(run: &Run, interval: Duration, window: Duration) -> Result<bool, OpsError> {
    use ratatui::crossterm::event::{self, Event, KeyCode, KeyModifiers};
    let mut terminal = ratatui::init();
    // The snapshots of the last window, oldest first: rates are against the oldest.
    let mut history: std::collections::VecDeque<(Instant, Vec<Snapshot>)> = Default::default();
    let mut message: Option<String> = None;
    let result = loop {
        let t0 = Instant::now();
        let view = match survey(run) {
            Ok((status, now)) => {
                while history.len() > 1 && history[1].0 + window <= t0 {
                    history.pop_front();
                }
                let before = history.front().map(|(_, s)| s.as_slice()).unwrap_or(&[]);
                let v = TopView::of(&status, before, &now);
                history.push_back((t0, now));
                Some(v)
            }
            Err(e) => {
                message = Some(format!("{e}"));
                None
            }
        };
        let Some(view) = view else {
            break Ok(false);
        };
        if let Err(e) = terminal.draw(|f| draw(f, &view, interval)) {
            break Err(OpsError::Io {
                what: "draw the view".into(),
                source: e,
            });
        }
        let mut quit = false;
        while let Some(left) = interval.checked_sub(t0.elapsed()) {
            match event::poll(left) {
                Ok(true) => {
                    if let Ok(Event::Key(k)) = event::read() {
                        let ctrl_c = k.code == KeyCode::Char('c')
                            && k.modifiers.contains(KeyModifiers::CONTROL);
                        if ctrl_c || matches!(k.code, KeyCode::Char('q') | KeyCode::Esc) {
                            quit = true;
                            break;
                        }
                    }
                }
                Ok(false) => break,
                Err(_) => break,
            }
        }
        if quit {
            break Ok(true);
        }
    };
    ratatui::restore();
    if let Some(m) = message {
        eprintln!("opros top: {m}");
    }
    result
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}"))
        .unwrap_or_else(|| "-".into())
}

fn draw(f: &mut ratatui::Frame, v: &TopView, interval: Duration) {
    let bold = Style::default().add_modifier(Modifier::BOLD);
    let [head, execs, comps, ports] = Layout::vertical([
        Constraint::Length(2),
        Constraint::Length(v.executors.len() as u16 + 3),
        Constraint::Length(v.components.len() as u16 + 3),
        Constraint::Min(3),
    ])
    .areas(f.area());
    let nodes: Vec<String> = v
        .nodes
        .iter()
        .map(|n| format!("{} {}", n.id, n.phase))
        .collect();
    f.render_widget(
        Paragraph::new(vec![
            Line::styled(
                format!(
                    "{}  ({})  every {} ms",
                    v.application,
                    v.namespace,
                    interval.as_millis()
                ),
                bold,
            ),
            Line::raw(format!("nodes: {}   q: quit", nodes.join(", "))),
        ]),
        head,
    );
    let header =
        |cols: &[&str]| Row::new(cols.iter().map(|c| Cell::from(c.to_string()))).style(bold);
    f.render_widget(executors_table(v), execs);
    let c_rows = v.components.iter().map(|c| {
        Row::new(vec![
            format!("{}/{}", c.node, c.name),
            format!("{:?}", c.state),
            c.executor.clone().unwrap_or_else(|| "-".into()),
            c.executions.to_string(),
            format!("{:.1}", c.execute_p50_us),
            format!("{:.1}", c.execute_p99_us),
            format!("{:.1}", c.execute_max_us),
            c.overruns.to_string(),
            c.errors.to_string(),
        ])
    });
    f.render_widget(
        Table::new(
            c_rows,
            [
                Constraint::Min(24),
                Constraint::Length(9),
                Constraint::Min(16),
                Constraint::Length(9),
                Constraint::Length(9),
                Constraint::Length(9),
                Constraint::Length(9),
                Constraint::Length(8),
                Constraint::Length(6),
            ],
        )
        .header(header(&[
            "component",
            "state",
            "executor",
            "runs",
            "exec p50",
            "exec p99",
            "exec max",
            "overruns",
            "errors",
        ]))
        .block(
            Block::default()
                .borders(Borders::TOP)
                .title("components (µs)"),
        ),
        comps,
    );
    let p_rows = v.ports.iter().map(|p| {
        Row::new(vec![
            format!("{}/{}.{}", p.node, p.component, p.port),
            p.sent.to_string(),
            p.received.to_string(),
            fmt_opt(p.rate_hz, 1),
            p.dropped.to_string(),
            p.overwritten.to_string(),
            p.send_failures.to_string(),
        ])
    });
    f.render_widget(
        Table::new(
            p_rows,
            [
                Constraint::Min(30),
                Constraint::Length(9),
                Constraint::Length(9),
                Constraint::Length(8),
                Constraint::Length(8),
                Constraint::Length(8),
                Constraint::Length(8),
            ],
        )
        .header(header(&[
            "port", "sent", "received", "rate/s", "dropped", "overwr", "failed",
        ]))
        .block(Block::default().borders(Borders::TOP).title("ports")),
        ports,
    );
}

/// The executors' table of the live view.
fn executors_table(v: &TopView) -> Table<'static> {
    let bold = Style::default().add_modifier(Modifier::BOLD);
    let header =
        |cols: &[&str]| Row::new(cols.iter().map(|c| Cell::from(c.to_string()))).style(bold);
    let e_rows = v.executors.iter().map(|e| {
        Row::new(vec![
            format!("{}/{}", e.node, e.name),
            format!("{}", e.period_ms),
            e.core.map(|c| c.to_string()).unwrap_or_else(|| "-".into()),
            e.policy.clone().unwrap_or_else(|| "-".into()),
            e.cycles.to_string(),
            format!("{:.1}", e.wakeup_p50_us),
            format!("{:.1}", e.wakeup_p99_us),
            format!("{:.1}", e.wakeup_max_us),
            e.overruns.to_string(),
            e.host_stalls.to_string(),
            e.migrations.to_string(),
            fmt_opt(e.cpu_percent, 1),
        ])
    });
    Table::new(
        e_rows,
        [
            Constraint::Min(24),
            Constraint::Length(8),
            Constraint::Length(4),
            Constraint::Length(8),
            Constraint::Length(9),
            Constraint::Length(9),
            Constraint::Length(9),
            Constraint::Length(9),
            Constraint::Length(8),
            Constraint::Length(7),
            Constraint::Length(6),
            Constraint::Length(6),
        ],
    )
    .header(header(&[
        "executor", "period", "core", "policy", "cycles", "wake p50", "wake p99", "wake max",
        "overruns", "stalls", "migr", "cpu %",
    ]))
    .block(
        Block::default()
            .borders(Borders::TOP)
            .title("executors (µs)"),
    )
}

/// The view as text lines (`--once` without `--json`).
pub fn text(v: &TopView) -> Vec<String> {
    let mut out = vec![format!("{}  ({})", v.application, v.namespace)];
    for n in &v.nodes {
        out.push(format!(
            "node {}  {}  {}",
            n.id,
            n.pid
                .map(|p| format!("pid {p}"))
                .unwrap_or_else(|| "no engine".into()),
            n.phase
        ));
    }
    out.push(format!(
        "{:<30} {:>7} {:>4} {:>8} {:>9} {:>9} {:>9} {:>9} {:>8} {:>6} {:>5} {:>6}",
        "executor",
        "period",
        "core",
        "policy",
        "cycles",
        "wake p50",
        "wake p99",
        "wake max",
        "overruns",
        "stalls",
        "migr",
        "cpu %"
    ));
    for e in &v.executors {
        out.push(format!(
            "{:<30} {:>7} {:>4} {:>8} {:>9} {:>9.1} {:>9.1} {:>9.1} {:>8} {:>6} {:>5} {:>6}",
            format!("{}/{}", e.node, e.name),
            e.period_ms,
            e.core.map(|c| c.to_string()).unwrap_or_else(|| "-".into()),
            e.policy.clone().unwrap_or_else(|| "-".into()),
            e.cycles,
            e.wakeup_p50_us,
            e.wakeup_p99_us,
            e.wakeup_max_us,
            e.overruns,
            e.host_stalls,
            e.migrations,
            fmt_opt(e.cpu_percent, 1)
        ));
    }
    out.push(format!(
        "{:<30} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8} {:>6}",
        "component", "state", "runs", "exec p50", "exec p99", "exec max", "overruns", "errors"
    ));
    for c in &v.components {
        out.push(format!(
            "{:<30} {:>9} {:>9} {:>9.1} {:>9.1} {:>9.1} {:>8} {:>6}",
            format!("{}/{}", c.node, c.name),
            format!("{:?}", c.state),
            c.executions,
            c.execute_p50_us,
            c.execute_p99_us,
            c.execute_max_us,
            c.overruns,
            c.errors
        ));
    }
    out.push(format!(
        "{:<40} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8}",
        "port", "sent", "received", "rate/s", "dropped", "overwr", "failed"
    ));
    for p in &v.ports {
        out.push(format!(
            "{:<40} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8}",
            format!("{}/{}.{}", p.node, p.component, p.port),
            p.sent,
            p.received,
            fmt_opt(p.rate_hz, 1),
            p.dropped,
            p.overwritten,
            p.send_failures
        ));
    }
    out
}
