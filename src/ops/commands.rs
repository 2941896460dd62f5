//! `opros ls`, `opros ctl` and `opros logs`: what runs, one component's lifecycle and
//! properties, and each engine's output.

use std::io::{BufRead, Seek, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::OpsError;
use super::control::{
    Client, Command, EngineRequest, LifecycleReply, PropertiesReply, Snapshot, Status,
};
use super::runs::{self, Run};

/// Options of `opros ls`.
#[derive(Debug, Clone, clap::Args)]
pub struct LsArgs {
    /// Only this application (a name or a namespace).
    pub app: Option<String>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// One running application, as `opros ls` shows it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AppListing {
    /// What its supervisor says.
    pub status: Status,
    /// Each engine's components and executors (nodes without a running engine are absent).
    pub nodes: Vec<NodeListing>,
}

/// One engine of a running application.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NodeListing {
    /// The node.
    pub node: String,
    /// Its engine's pid.
    pub pid: u32,
    /// Its components.
    pub components: Vec<ComponentListing>,
    /// Its executors.
    pub executors: Vec<ExecutorListing>,
}

/// One component.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ComponentListing {
    /// Instance name.
    pub name: String,
    /// Lifecycle state.
    pub state: rt_executor::State,
    /// Execution mode.
    pub mode: String,
    /// The executor it runs on now.
    pub executor: Option<String>,
}

/// One executor: what was asked and what the kernel gave.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExecutorListing {
    /// Name.
    pub name: String,
    /// Period (0: non-periodic).
    pub period_ms: f64,
    /// The core it is pinned to.
    pub core: Option<usize>,
    /// The policy obtained (`Fifo`, `RoundRobin`, `Other`), or `None` before its thread runs.
    pub policy: Option<rt_executor::SchedPolicy>,
    /// The priority obtained.
    pub priority: Option<u8>,
    /// Cycles run.
    pub cycles: u64,
}

impl NodeListing {
    fn of(s: &Snapshot) -> NodeListing {
        NodeListing {
            node: s.node.clone(),
            pid: s.pid,
            components: s
                .container
                .components
                .iter()
                .map(|c| ComponentListing {
                    name: c.name.clone(),
                    state: c.state,
                    mode: c.mode.clone(),
                    executor: c.executor.clone(),
                })
                .collect(),
            executors: s
                .container
                .executors
                .iter()
                .map(|e| ExecutorListing {
                    name: e.name.clone(),
                    period_ms: e.period_ms,
                    core: e.obtained.as_ref().and_then(|o| o.core),
                    policy: e.obtained.as_ref().map(|o| o.policy),
                    priority: e.obtained.as_ref().map(|o| o.priority),
                    cycles: e.cycles,
                })
                .collect(),
        }
    }
}

/// The status and every running engine's snapshot of `run`.
pub fn survey(run: &Run) -> Result<(Status, Vec<Snapshot>), OpsError> {
    let mut c = Client::connect(run)?;
    let status = c.status()?;
    let mut snapshots = Vec::new();
    for n in &status.nodes {
        if n.pid.is_none() || matches!(n.phase.as_str(), "not running" | "stopping") {
            continue;
        }
        match c.snapshot(&n.id) {
            Ok(s) => snapshots.push(s),
            // A node that stops or crashes between the two questions is listed without it.
            Err(OpsError::Refused(_)) => {}
            Err(e) => return Err(e),
        }
    }
    Ok((status, snapshots))
}

/// `opros ls`.
pub fn ls(args: &LsArgs) -> Result<bool, OpsError> {
    let runs = match &args.app {
        Some(app) => vec![runs::find(app)?],
        None => runs::list(),
    };
    let mut listed = Vec::new();
    for run in &runs {
        match survey(run) {
            Ok((status, snaps)) => listed.push(AppListing {
                status,
                nodes: snaps.iter().map(NodeListing::of).collect(),
            }),
            // A run that ends while it is listed.
            Err(e) if args.app.is_none() => eprintln!("opros: {e}"),
            Err(e) => return Err(e),
        }
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&listed).unwrap_or_default()
        );
        return Ok(true);
    }
    if listed.is_empty() {
        println!("no application runs for this user on this host");
    }
    for a in &listed {
        print_listing(a);
    }
    Ok(true)
}

fn print_listing(a: &AppListing) {
    let s = &a.status;
    println!(
        "{}  namespace {}  supervisor pid {}  up {:.1} s  ({})",
        s.application, s.namespace, s.supervisor_pid, s.uptime_s, s.profile
    );
    for n in &s.nodes {
        let pid = n
            .pid
            .map(|p| format!("pid {p}"))
            .unwrap_or_else(|| "no engine".into());
        let restarts = if n.restarts > 0 {
            format!(", {} restart(s)", n.restarts)
        } else {
            String::new()
        };
        println!("  node {}  {pid}  {}{restarts}", n.id, n.phase);
        let Some(l) = a.nodes.iter().find(|l| l.node == n.id) else {
            continue;
        };
        for e in &l.executors {
            let core = e
                .core
                .map(|c| format!("core {c}"))
                .unwrap_or_else(|| "unpinned".into());
            let policy = match (e.policy, e.priority) {
                (Some(p), Some(prio)) => format!("{p:?} {prio}"),
                _ => "not started".into(),
            };
            let period = if e.period_ms > 0.0 {
                format!("period {} ms", e.period_ms)
            } else {
                "non-periodic".into()
            };
            println!(
                "    executor {}  {period}  {core}  {policy}  {} cycles",
                e.name, e.cycles
            );
        }
        for c in &l.components {
            let on = c.executor.as_deref().unwrap_or("port service thread");
            println!(
                "    component {}  {:?}  {}  on {on}",
                c.name, c.state, c.mode
            );
        }
    }
    for (node, host) in &s.remote_nodes {
        println!("  node {node}  on host {host} (its supervisor there)");
    }
}

/// Options of `opros ctl`.
#[derive(Debug, Clone, clap::Args)]
pub struct CtlArgs {
    /// The application (a name or a namespace).
    pub app: String,
    /// The component (instance name).
    pub component: String,
    /// What to do.
    #[command(subcommand)]
    pub action: CtlAction,
    /// Print JSON.
    #[arg(long, global = true)]
    pub json: bool,
}

/// What `opros ctl` does to a component.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum CtlAction {
    /// Start it (Ready/Inactive → Active).
    Start,
    /// Stop it (Active → Inactive); the others keep running.
    Stop,
    /// Stop and start it again (from Error: recover, then start).
    Reset,
    /// Recover it from Error and start it again.
    Recover,
    /// Print its properties, or one.
    Get {
        /// The property (all when absent).
        key: Option<String>,
    },
    /// Change a property: `KEY=VALUE` (the component may refuse it).
    Set {
        /// `KEY=VALUE`.
        assignment: String,
    },
}

/// `opros ctl`.
pub fn ctl(args: &CtlArgs) -> Result<bool, OpsError> {
    let run = runs::find(&args.app)?;
    let node = run
        .node_of(&args.component)
        .ok_or_else(|| {
            OpsError::NotFound(format!(
                "application '{}' has no component '{}' (it has: {})",
                run.application,
                args.component,
                run.plan
                    .components
                    .iter()
                    .map(|c| c.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })?
        .to_string();
    let mut client = Client::connect(&run)?;
    let component = args.component.clone();
    let lifecycle = |command| EngineRequest::Lifecycle {
        component: component.clone(),
        command,
    };
    let request = match &args.action {
        CtlAction::Start => lifecycle(Command::Start),
        CtlAction::Stop => lifecycle(Command::Stop),
        CtlAction::Reset => lifecycle(Command::Reset),
        CtlAction::Recover => lifecycle(Command::Recover),
        CtlAction::Get { key } => EngineRequest::Get {
            component: component.clone(),
            key: key.clone(),
        },
        CtlAction::Set { assignment } => {
            let (key, value) = assignment.split_once('=').ok_or_else(|| {
                OpsError::NotFound(format!("set: '{assignment}' is not KEY=VALUE"))
            })?;
            EngineRequest::Set {
                component: component.clone(),
                key: key.trim().to_string(),
                value: value.to_string(),
            }
        }
    };
    let properties = matches!(
        request,
        EngineRequest::Get { .. } | EngineRequest::Set { .. }
    );
    if properties {
        let r: PropertiesReply = client.engine(&node, request)?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&r).unwrap_or_default());
        } else {
            for p in &r.properties {
                let ty = if p.type_name.is_empty() {
                    String::new()
                } else {
                    format!(" ({})", p.type_name)
                };
                println!("{}.{}{ty} = {}", r.component, p.name, p.value);
            }
        }
    } else {
        let r: LifecycleReply = client.engine(&node, request)?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&r).unwrap_or_default());
        } else {
            println!("{}: {:?} → {:?}", r.component, r.from, r.state);
        }
    }
    Ok(true)
}

/// Options of `opros logs`.
#[derive(Debug, Clone, clap::Args)]
pub struct LogsArgs {
    /// The application (a name or a namespace).
    pub app: String,
    /// Only this node's engine (all nodes when absent, each line prefixed with its node).
    pub node: Option<String>,
    /// Keep printing what the engines write, until the run ends.
    #[arg(short, long)]
    pub follow: bool,
    /// Print JSON lines (`{"node": …, "line": …}`).
    #[arg(long)]
    pub json: bool,
}

/// `opros logs`: each engine's output (standard output and error, as the supervisor captured
/// it: every engine of the node since the run began, restarts included, each introduced by a
/// `--- … engine pid N of node X ---` line).
pub fn logs(args: &LogsArgs) -> Result<bool, OpsError> {
    let run = runs::find(&args.app)?;
    let nodes: Vec<String> = match &args.node {
        Some(n) => {
            if run.plan.node(n).is_none() {
                return Err(OpsError::NotFound(format!(
                    "application '{}' has no node '{n}' (it has: {})",
                    run.application,
                    run.plan
                        .nodes
                        .iter()
                        .map(|n| n.spec.id.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
            vec![n.clone()]
        }
        None => run.plan.nodes.iter().map(|n| n.spec.id.clone()).collect(),
    };
    let prefix = args.node.is_none();
    let mut readers: Vec<LogReader> = nodes
        .iter()
        .map(|n| LogReader::new(n, run.logs().join(format!("{}.log", n.replace('/', "_")))))
        .collect();
    let out = std::io::stdout();
    let mut out = out.lock();
    loop {
        for r in &mut readers {
            for line in r.read_new() {
                let written = if args.json {
                    let j = serde_json::json!({ "node": r.node, "line": line });
                    writeln!(out, "{j}")
                } else if prefix {
                    writeln!(out, "[{}] {line}", r.node)
                } else {
                    writeln!(out, "{line}")
                };
                if written.is_err() {
                    // The reader went away (a closed pipe): nothing more to do.
                    return Ok(true);
                }
            }
        }
        let _ = out.flush();
        if !args.follow || !run.dir.exists() {
            return Ok(true);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Reads the lines added to a log file since the last read.
struct LogReader {
    node: String,
    path: PathBuf,
    offset: u64,
    partial: String,
}

impl LogReader {
    fn new(node: &str, path: PathBuf) -> LogReader {
        LogReader {
            node: node.to_string(),
            path,
            offset: 0,
            partial: String::new(),
        }
    }

    fn read_new(&mut self) -> Vec<String> {
        let Some(mut f) = open_regular(&self.path) else {
            return Vec::new();
        };
        if f.seek(std::io::SeekFrom::Start(self.offset)).is_err() {
            return Vec::new();
        }
        let mut reader = std::io::BufReader::new(f);
        let mut lines = Vec::new();
        loop {
            let mut buf = Vec::new();
            match reader.read_until(b'\n', &mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    self.offset += n as u64;
                    let text = String::from_utf8_lossy(&buf);
                    if text.ends_with('\n') {
                        let mut l = std::mem::take(&mut self.partial);
                        l.push_str(text.trim_end_matches('\n'));
                        lines.push(l);
                    } else {
                        // A line still being written: kept until its end arrives.
                        self.partial.push_str(&text);
                    }
                }
            }
        }
        lines
    }
}

/// Opens `path` for reading if it is a regular file (not through a link).
fn open_regular(path: &Path) -> Option<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt as _;
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(nix::fcntl::OFlag::O_NOFOLLOW.bits())
        .open(path)
        .ok()?;
    f.metadata().ok()?.is_file().then_some(f)
}
