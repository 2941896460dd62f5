//! `opros run`: starts, watches and stops the engine processes of an application.
//!
//! [`run`] reads as its four steps: [`decide`] what runs here (load and lower the profile,
//! check the registry, pick this host's nodes), `spawn` the engines (write the plan they
//! read, open the control socket, start one process per node), `watch` them (start them all
//! once every one is ready, restart crashed ones per their policy, stop them in reverse order
//! at the end), and `report` (merge the engines' reports, print the summary, write the run
//! report, clean up).

use std::io::{BufRead, BufReader, Read};
use std::os::unix::net::{UnixListener, UnixStream};
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::time::{Duration, Instant};

use rt_executor::registry::Registry;

use super::error_chain;
use super::protocol::{self, EngineMsg, SupervisorCmd};
use super::report::{
    EngineReport, NodeReport, RemoteNode, RunReport, SecurityReport, SupervisionEvent,
    print_summary,
};
use super::rundir;
use crate::ops::control::{ClientRequest, NodeStatus, Reply, Status};

mod conversations;
mod interface;
use conversations::{Log, Pending, Warnings, forward, open_log, serve_client};
pub use interface::{RunArgs, RunError};

enum Event {
    Hello {
        node: String,
        pid: u32,
        writer: UnixStream,
    },
    Msg {
        node: String,
        pid: u32,
        msg: EngineMsg,
    },
    Exited {
        node: String,
        pid: u32,
        status: std::io::Result<ExitStatus>,
    },
    /// A request of a client of the control socket (`opros ls`, `top`, `ctl`), answered on
    /// `reply` (one line of JSON).
    Client {
        request: ClientRequest,
        reply: Sender<String>,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Spawned, not yet ready.
    Starting,
    /// Components initialised.
    Ready,
    /// Components started.
    Running,
    /// Asked to stop.
    Stopping,
    /// No process.
    Dead,
}

impl std::fmt::Display for Phase {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Phase::Starting => "starting",
            Phase::Ready => "ready",
            Phase::Running => "running",
            Phase::Stopping => "stopping",
            Phase::Dead => "not running",
        })
    }
}

struct NodeState {
    id: String,
    spec: profiles::NodeSpec,
    phase: Phase,
    pid: Option<u32>,
    writer: Option<UnixStream>,
    starts: u32,
    restarts: u32,
    pids: Vec<u32>,
    exit: Option<String>,
    gave_up: bool,
    restart_at: Option<Instant>,
    /// Whether it must be started as soon as it is ready (a restart while the run is up).
    autostart: bool,
    failure: Option<String>,
    core_offset: usize,
}

struct Supervisor {
    exe: PathBuf,
    zenoh_port: Option<u16>,
    certs: Option<PathBuf>,
    plan_path: PathBuf,
    socket: PathBuf,
    dir: PathBuf,
    namespace: String,
    /// This run's control token (engines get it in their environment).
    token: Arc<::rundir::access::Token>,
    /// Control-socket connections refused (another user, a wrong token).
    refused: Arc<AtomicUsize>,
    nodes: Vec<NodeState>,
    tx: Sender<Event>,
    rx: Receiver<Event>,
    t0: Instant,
    events: Vec<SupervisionEvent>,
    /// SIGINTs and SIGTERMs received.
    signals: Arc<AtomicUsize>,
    /// The engines' warnings (see [`forward`]).
    warnings: Warnings,
    /// The application's name.
    application: String,
    /// The profile the run was started from.
    profile: String,
    /// The nodes other hosts run (node, host).
    remote: Vec<(String, String)>,
    /// Clients' requests passed to an engine and not yet answered.
    pending: Pending,
    /// The log file of the engine being spawned (shared by its two output forwarders).
    log: Option<Log>,
}

fn describe(status: &std::io::Result<ExitStatus>) -> String {
    match status {
        Ok(s) => match (s.code(), s.signal()) {
            (Some(c), _) => format!("exited with status {c}"),
            (None, Some(sig)) => format!("killed by signal {sig}"),
            _ => "ended".into(),
        },
        Err(e) => format!("wait failed: {e}"),
    }
}

impl Supervisor {
    fn record(&mut self, node: &str, event: &str, detail: String) {
        let at_s = self.t0.elapsed().as_secs_f64();
        eprintln!("opros: [{at_s:8.3} s] node {node}: {event} {detail}");
        self.events.push(SupervisionEvent {
            at_s,
            node: node.to_string(),
            event: event.to_string(),
            detail,
        });
    }

    fn node_mut(&mut self, id: &str) -> Option<&mut NodeState> {
        self.nodes.iter_mut().find(|n| n.id == id)
    }

    fn report_path(&self, node: &str) -> PathBuf {
        self.dir
            .join(format!("report-{}.json", node.replace('/', "_")))
    }

    fn spawn(&mut self, idx: usize) -> Result<(), RunError> {
        let id = self.nodes[idx].id.clone();
        let report = self.report_path(&id);
        let _ = std::fs::remove_file(&report);
        let mut child = Command::new(&self.exe)
            .arg("engine")
            .arg("--plan")
            .arg(&self.plan_path)
            .arg("--node")
            .arg(&id)
            .arg("--namespace")
            .arg(&self.namespace)
            .arg("--socket")
            .arg(&self.socket)
            .arg("--report")
            .arg(&report)
            .arg("--core-offset")
            .arg(self.nodes[idx].core_offset.to_string())
            .env(::rundir::access::TOKEN_ENV, self.token.to_hex())
            .args(
                self.zenoh_port
                    .map(|p| vec!["--zenoh-port".to_string(), p.to_string()])
                    .unwrap_or_default(),
            )
            .args(
                self.certs
                    .iter()
                    .flat_map(|c| [std::ffi::OsStr::new("--certs"), c.as_os_str()]),
            )
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| RunError::Spawn {
                node: id.clone(),
                source,
            })?;
        let pid = child.id();
        self.log = open_log(&self.dir, self.t0.elapsed().as_secs_f64(), &id, pid);
        for (stream, to_err) in [
            (
                child
                    .stdout
                    .take()
                    .map(|s| Box::new(s) as Box<dyn Read + Send>),
                false,
            ),
            (
                child
                    .stderr
                    .take()
                    .map(|s| Box::new(s) as Box<dyn Read + Send>),
                true,
            ),
        ] {
            if let Some(s) = stream {
                let prefix = format!("[{id}] ");
                let warnings = self.warnings.clone();
                let log = self.log.clone();
                std::thread::spawn(move || forward(s, &prefix, to_err, &warnings, log.as_deref()));
            }
        }
        let tx = self.tx.clone();
        let node = id.clone();
        std::thread::spawn(move || {
            let status = child.wait();
            let _ = tx.send(Event::Exited { node, pid, status });
        });
        let n = &mut self.nodes[idx];
        n.pid = Some(pid);
        n.phase = Phase::Starting;
        n.writer = None;
        n.starts += 1;
        n.pids.push(pid);
        self.record(&id, "spawned", format!("pid {pid}"));
        Ok(())
    }

    /// Answers a client's request, or passes it to the engine of its node (the answer comes
    /// back as an [`EngineMsg::Reply`]).
    fn client(&mut self, request: ClientRequest, reply: Sender<String>) {
        match request {
            ClientRequest::Status => {
                let status = Status {
                    application: self.application.clone(),
                    profile: self.profile.clone(),
                    namespace: self.namespace.clone(),
                    supervisor_pid: std::process::id(),
                    uptime_s: self.t0.elapsed().as_secs_f64(),
                    nodes: self
                        .nodes
                        .iter()
                        .map(|n| NodeStatus {
                            id: n.id.clone(),
                            pid: n.pid,
                            phase: n.phase.to_string(),
                            starts: n.starts,
                            restarts: n.restarts,
                            gave_up: n.gave_up,
                        })
                        .collect(),
                    remote_nodes: self.remote.clone(),
                };
                let _ = reply.send(Reply::of(Ok::<_, String>(status)).to_line());
            }
            ClientRequest::Engine { node, request } => {
                let Some(n) = self.nodes.iter_mut().find(|n| n.id == node) else {
                    let why = if self.remote.iter().any(|(r, _)| *r == node) {
                        format!("node {node} runs on another host: ask its supervisor there")
                    } else {
                        format!("the application has no node '{node}'")
                    };
                    let _ = reply.send(Reply::Error(why).to_line());
                    return;
                };
                let phase = n.phase.to_string();
                self.pending
                    .pass(&node, n.writer.as_mut(), &phase, &request, reply);
            }
        }
    }

    fn send(&mut self, id: &str, cmd: SupervisorCmd) {
        if let Some(n) = self.node_mut(id)
            && let Some(w) = n.writer.as_mut()
        {
            let _ = protocol::send_line(w, cmd.encode());
        }
    }

    /// Handles one event; returns the node it concerned.
    fn handle(&mut self, ev: Event, running: bool) {
        match ev {
            Event::Client { request, reply } => self.client(request, reply),
            Event::Hello { node, pid, writer } => {
                if let Some(n) = self.node_mut(&node)
                    && n.pid == Some(pid)
                {
                    n.writer = Some(writer);
                    // Told to stop before it could hear it: tell it now.
                    if n.phase == Phase::Stopping {
                        self.send(&node, SupervisorCmd::Stop);
                    }
                }
            }
            Event::Msg { node, pid, msg } => {
                let Some(n) = self.node_mut(&node) else {
                    return;
                };
                if n.pid != Some(pid) {
                    return;
                }
                match msg {
                    EngineMsg::Ready => {
                        n.phase = Phase::Ready;
                        if n.autostart {
                            n.autostart = false;
                            self.send(&node, SupervisorCmd::Start);
                        }
                    }
                    EngineMsg::Started => {
                        n.phase = Phase::Running;
                        self.record(&node, "started", format!("pid {pid}"));
                    }
                    EngineMsg::Failed(reason) => {
                        n.failure = Some(reason.clone());
                        self.record(&node, "failed", reason);
                    }
                    EngineMsg::Stopped => {
                        n.phase = Phase::Dead;
                    }
                    EngineMsg::Reply { id, body } => self.pending.answered(id, body),
                    EngineMsg::Hello { .. } => {}
                }
            }
            Event::Exited { node, pid, status } => {
                let detail = format!("pid {pid} {}", describe(&status));
                let clean = matches!(&status, Ok(s) if s.success());
                let Some(n) = self.node_mut(&node) else {
                    return;
                };
                if n.pid != Some(pid) {
                    return;
                }
                let was = n.phase;
                n.pid = None;
                n.writer = None;
                n.phase = Phase::Dead;
                n.exit = Some(describe(&status));
                self.pending
                    .fail_node(&node, "its engine exited before it answered");
                if was == Phase::Stopping || (clean && !running) {
                    self.record(&node, "stopped", detail);
                    return;
                }
                self.record(&node, "crashed", detail);
                let Some(n) = self.node_mut(&node) else {
                    return;
                };
                let may_restart = running
                    && n.spec.restart == profiles::RestartPolicy::OnFailure
                    && n.restarts < n.spec.max_restarts;
                if may_restart {
                    n.restarts += 1;
                    n.restart_at = Some(Instant::now() + n.spec.backoff);
                    let (r, max, b) = (n.restarts, n.spec.max_restarts, n.spec.backoff);
                    self.record(
                        &node,
                        "restarting",
                        format!("restart {r} of {max} in {} ms", b.as_millis()),
                    );
                } else if running {
                    n.gave_up = true;
                    let why = if n.spec.restart == profiles::RestartPolicy::Never {
                        "restart policy is never".to_string()
                    } else {
                        format!("{} restarts used", n.spec.max_restarts)
                    };
                    self.record(&node, "gave_up", why);
                }
            }
        }
    }

    fn pump(&mut self, timeout: Duration, running: bool) {
        if let Ok(ev) = self.rx.recv_timeout(timeout) {
            self.handle(ev, running);
            while let Ok(ev) = self.rx.try_recv() {
                self.handle(ev, running);
            }
        }
    }

    /// Waits until every live node has reached `phase` (or died), up to `timeout`.
    fn wait_all(&mut self, phase: Phase, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            let pending = self
                .nodes
                .iter()
                .any(|n| n.phase != phase && n.phase != Phase::Dead);
            if !pending {
                return self.nodes.iter().all(|n| n.phase == phase);
            }
            if Instant::now() >= deadline || self.signals() > 0 {
                return false;
            }
            self.pump(Duration::from_millis(20), false);
        }
    }

    /// Starts again the crashed nodes whose backoff is over (they start once ready).
    fn restart_due(&mut self) {
        let now = Instant::now();
        for i in 0..self.nodes.len() {
            if self.nodes[i].restart_at.is_some_and(|t| now >= t) {
                self.nodes[i].restart_at = None;
                self.nodes[i].autostart = true;
                if let Err(e) = self.spawn(i) {
                    let id = self.nodes[i].id.clone();
                    self.record(&id, "failed", error_chain(&e));
                }
            }
        }
    }

    fn signals(&self) -> usize {
        self.signals.load(Ordering::Acquire)
    }

    /// Whether the stop that began after `at_stop` signals must hurry: a signal came during
    /// it, or two came before it.
    fn hurried(&self, at_stop: usize) -> bool {
        let now = self.signals();
        now > at_stop || now >= 2
    }

    fn alive(&self, idx: usize) -> bool {
        self.nodes[idx].pid.is_some()
    }

    /// Stops the nodes one by one in reverse order; kills one that does not stop in 15 s. A
    /// signal during the stop (a second SIGINT after the one that began it) hurries it: every
    /// node still alive is told to stop, gets [`HURRY_GRACE`] to save its report, and is
    /// killed.
    fn stop_all(&mut self) {
        let at_stop = self.signals();
        for idx in (0..self.nodes.len()).rev() {
            if !self.alive(idx) {
                continue;
            }
            let id = self.nodes[idx].id.clone();
            self.nodes[idx].phase = Phase::Stopping;
            self.send(&id, SupervisorCmd::Stop);
            let deadline = Instant::now() + STOP_TIMEOUT;
            while self.alive(idx) && Instant::now() < deadline && !self.hurried(at_stop) {
                self.pump(Duration::from_millis(20), false);
            }
            if self.hurried(at_stop) {
                self.hurry();
                return;
            }
            if let Some(pid) = self.nodes[idx].pid {
                let why = format!("pid {pid} did not stop within {} s", STOP_TIMEOUT.as_secs());
                self.kill(&[idx], &why);
            }
        }
    }

    /// Tells every live node to stop, waits [`HURRY_GRACE`] and kills the others.
    fn hurry(&mut self) {
        let live: Vec<usize> = (0..self.nodes.len()).filter(|&i| self.alive(i)).collect();
        for &i in &live {
            let id = self.nodes[i].id.clone();
            self.nodes[i].phase = Phase::Stopping;
            self.send(&id, SupervisorCmd::Stop);
        }
        let deadline = Instant::now() + HURRY_GRACE;
        while live.iter().any(|&i| self.alive(i)) && Instant::now() < deadline {
            self.pump(Duration::from_millis(10), false);
        }
        let live: Vec<usize> = live.into_iter().filter(|&i| self.alive(i)).collect();
        self.kill(&live, "interrupted again while stopping");
    }

    /// Kills the engines of `nodes` and waits (up to 5 s) until they are reaped.
    fn kill(&mut self, nodes: &[usize], why: &str) {
        for &i in nodes {
            if let Some(pid) = self.nodes[i].pid {
                let id = self.nodes[i].id.clone();
                self.record(&id, "killed", format!("pid {pid}: {why}"));
                let _ = nix::sys::signal::kill(
                    nix::unistd::Pid::from_raw(pid as i32),
                    nix::sys::signal::Signal::SIGKILL,
                );
            }
        }
        let deadline = Instant::now() + Duration::from_secs(5);
        while nodes.iter().any(|&i| self.alive(i)) && Instant::now() < deadline {
            self.pump(Duration::from_millis(10), false);
        }
    }
}

/// How long a node may take to stop before it is killed.
const STOP_TIMEOUT: Duration = Duration::from_secs(15);

/// How long nodes may take to save their reports once a second interrupt hurries the stop.
const HURRY_GRACE: Duration = Duration::from_millis(300);

/// Accepts the engines' connections: only from this user (`SO_PEERCRED`) and with this run's
/// token (`rundir::access`); anything else is closed, said on stderr and counted in `refused`.
fn accept_loop(
    listener: UnixListener,
    tx: Sender<Event>,
    token: Arc<::rundir::access::Token>,
    refused: Arc<AtomicUsize>,
) {
    for stream in listener.incoming() {
        let Ok(stream) = stream else { continue };
        let tx = tx.clone();
        let token = token.clone();
        let refused = refused.clone();
        std::thread::spawn(move || {
            let Ok(writer) = stream.try_clone() else {
                return;
            };
            let mut reader = BufReader::new(stream);
            let Some(first) = super::security::admit(&mut reader, &token, &refused) else {
                return;
            };
            if first.trim_end() == crate::ops::control::CLIENT_HELLO {
                serve_client(reader, writer, |request, reply| {
                    tx.send(Event::Client { request, reply }).is_ok()
                });
                return;
            }
            let Some(EngineMsg::Hello { node, pid }) = EngineMsg::decode(&first) else {
                return;
            };
            let _ = tx.send(Event::Hello {
                node: node.clone(),
                pid,
                writer,
            });
            for line in reader.lines() {
                let Ok(line) = line else { return };
                if let Some(msg) = EngineMsg::decode(&line) {
                    let _ = tx.send(Event::Msg {
                        node: node.clone(),
                        pid,
                        msg,
                    });
                }
            }
        });
    }
}

/// Runs an application. Returns whether everything ran and stopped cleanly.
pub fn run(args: RunArgs, registry: &Registry) -> Result<bool, RunError> {
    let Some(decision) = decide(&args, registry)? else {
        return Ok(false);
    };
    let report_file = args.report.as_deref().map(ReportFile::open).transpose()?;
    let mut sup = match spawn(&args, &decision) {
        Ok(sup) => sup,
        Err(e) => {
            if let Some(r) = report_file {
                r.discard();
            }
            return Err(e);
        }
    };
    let watched = watch(&mut sup, &args);
    report(&args, &decision, sup, watched, report_file)
}

/// The `--report` file, opened before anything starts, so that a path that cannot be written
/// is refused then and not after the run.
struct ReportFile {
    path: PathBuf,
    file: std::fs::File,
    /// Whether this run created it (and so removes it if it writes nothing).
    created: bool,
}

impl ReportFile {
    fn open(path: &Path) -> Result<ReportFile, RunError> {
        let err = |source| RunError::File {
            what: "write the report to",
            path: path.to_path_buf(),
            source,
        };
        if path.is_dir() {
            return Err(err(std::io::Error::other("it is a directory")));
        }
        let created = !path.exists();
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(err)?;
        Ok(ReportFile {
            path: path.to_path_buf(),
            file,
            created,
        })
    }

    /// Removes the file if this run created it.
    fn discard(self) {
        if self.created {
            let _ = std::fs::remove_file(&self.path);
        }
    }

    fn write(mut self, report: &RunReport) -> Result<(), RunError> {
        use std::io::{Seek, Write};
        let json = serde_json::to_vec_pretty(report).map_err(|source| RunError::Serialize {
            what: "report",
            source,
        })?;
        let err = |source| RunError::File {
            what: "write",
            path: self.path.clone(),
            source,
        };
        self.file.set_len(0).map_err(err)?;
        self.file.rewind().map_err(err)?;
        self.file.write_all(&json).map_err(err)?;
        self.file.flush().map_err(err)
    }
}

/// What this supervisor runs: the plan, the nodes of this host, and the others'.
pub struct Decision {
    /// The application's plan (what the engines read).
    pub plan: profiles::Plan,
    /// The nodes of this host, in the plan's order.
    pub local: Vec<profiles::NodePlan>,
    /// The nodes other hosts' supervisors run.
    pub remote: Vec<RemoteNode>,
    /// How the links between hosts are protected.
    pub security: SecurityReport,
}

/// Validates the profile as `opros check` does ([`crate::validate::validate`], the same
/// function) and picks the nodes of this host. `Ok(None)`: the profile has problems (printed,
/// the same lines `opros check` prints).
pub fn decide(args: &RunArgs, registry: &Registry) -> Result<Option<Decision>, RunError> {
    let options = crate::validate::load_options(&args.components);
    let request = crate::validate::Request {
        file: &args.file,
        options: &options,
        registry,
        host: args.host.as_deref(),
    };
    let validated = match crate::validate::validate(request) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("{e}");
            return Ok(None);
        }
    };
    for w in &validated.outcome.diagnostics {
        eprintln!("{w}");
    }
    let analysis =
        crate::schedulability::of_validated(&validated, &crate::schedulability::Wcet::default());
    if let (Some(a), Some(plan)) = (&analysis, &validated.outcome.plan)
        && a.unschedulable()
    {
        let severity = if args.force {
            profiles::Severity::Warning
        } else {
            profiles::Severity::Error
        };
        for d in a.diagnostics(plan, severity) {
            eprintln!("{d}");
        }
        if !args.force {
            return Ok(None);
        }
    }
    let (Some(plan), Some(placement)) = (validated.outcome.plan, validated.placement) else {
        return Err(RunError::NotDeployable {
            file: args.file.clone(),
            kind: validated.outcome.kind.to_string(),
        });
    };
    let local_hosts: Vec<String> = placement
        .local
        .iter()
        .filter_map(|n| n.spec.host.clone())
        .filter(|h| !super::security::on_loopback(Some(h)))
        .collect();
    let security =
        super::security::decide(args.certs.as_deref(), args.insecure, &plan, &local_hosts)?;
    Ok(Some(Decision {
        plan,
        local: placement.local,
        remote: placement
            .remote
            .into_iter()
            .map(|(node, host)| RemoteNode { node, host })
            .collect(),
        security,
    }))
}

/// Writes the plan, opens the control socket and starts one engine per node of this host.
/// First removes what runs whose supervisor died left behind ([`rundir::clean_stale`]).
fn spawn(args: &RunArgs, d: &Decision) -> Result<Supervisor, RunError> {
    for c in rundir::clean_stale() {
        eprintln!("opros: {c}");
    }
    let ns = rundir::new_namespace();
    let dir = rundir::create(&ns).map_err(|source| RunError::File {
        what: "create",
        path: rundir::run_dir(&ns).unwrap_or_else(|_| PathBuf::from(&ns)),
        source,
    })?;
    let plan_path = dir.join("plan.json");
    let json = serde_json::to_vec(&d.plan).map_err(|source| RunError::Serialize {
        what: "plan",
        source,
    })?;
    ::rundir::write_private(&plan_path, &json).map_err(|source| RunError::File {
        what: "write",
        path: plan_path.clone(),
        source,
    })?;
    let socket = dir.join("control.sock");
    let listener = UnixListener::bind(&socket).map_err(|source| RunError::File {
        what: "listen on",
        path: socket.clone(),
        source,
    })?;
    let (tx, rx) = mpsc::channel();
    let token = Arc::new(::rundir::access::Token::generate().map_err(RunError::Token)?);
    // For this user's operations commands (`opros ls`, `top`, `ctl`): 0600 in a 0700 directory.
    let token_path = dir.join(rundir::TOKEN_FILE);
    ::rundir::write_private(&token_path, token.to_hex().as_bytes()).map_err(|source| {
        RunError::File {
            what: "write",
            path: token_path.clone(),
            source,
        }
    })?;
    let refused = Arc::new(AtomicUsize::new(0));
    {
        let (tx, token, refused) = (tx.clone(), token.clone(), refused.clone());
        std::thread::spawn(move || accept_loop(listener, tx, token, refused));
    }
    let signals = Arc::new(AtomicUsize::new(0));
    {
        let mut incoming = signal_hook::iterator::Signals::new([
            signal_hook::consts::SIGINT,
            signal_hook::consts::SIGTERM,
        ])
        .map_err(RunError::Signals)?;
        let signals = signals.clone();
        std::thread::spawn(move || {
            for _ in incoming.forever() {
                signals.fetch_add(1, Ordering::AcqRel);
            }
        });
    }

    let mut sup = Supervisor {
        exe: std::env::current_exe().map_err(RunError::HostBinary)?,
        zenoh_port: args.zenoh_port,
        certs: args.certs.clone(),
        plan_path,
        socket,
        dir,
        namespace: ns.clone(),
        token,
        refused,
        nodes: node_states(&d.local),
        tx,
        rx,
        t0: Instant::now(),
        events: Vec::new(),
        signals,
        warnings: Warnings::default(),
        application: d.plan.name.clone(),
        profile: args.file.display().to_string(),
        remote: d
            .remote
            .iter()
            .map(|r| (r.node.clone(), r.host.clone()))
            .collect(),
        pending: Pending::default(),
        log: None,
    };
    eprintln!(
        "opros: running '{}' ({} components on {} nodes, namespace {ns})",
        d.plan.name,
        d.plan.components.len(),
        d.plan.nodes.len()
    );
    for c in &d.plan.connections {
        eprintln!("opros: route {}: {} -> {}", c.route, c.source, c.target);
    }
    for r in &d.remote {
        eprintln!(
            "opros: node {} runs on host {} (started by the supervisor there)",
            r.node, r.host
        );
    }
    for i in 0..sup.nodes.len() {
        sup.spawn(i)?;
    }
    Ok(sup)
}

/// The supervision state of each node, with where its executors start on the cores (after
/// those of the nodes before it).
fn node_states(local: &[profiles::NodePlan]) -> Vec<NodeState> {
    local
        .iter()
        .scan(0usize, |offset, n| {
            let o = *offset;
            *offset += n.executors.len();
            Some((o, n))
        })
        .map(|(core_offset, n)| NodeState {
            core_offset,
            id: n.spec.id.clone(),
            spec: n.spec.clone(),
            phase: Phase::Dead,
            pid: None,
            writer: None,
            starts: 0,
            restarts: 0,
            pids: Vec::new(),
            exit: None,
            gave_up: false,
            restart_at: None,
            autostart: false,
            failure: None,
        })
        .collect()
}

/// How the run went: whether every node came up, and how long it ran.
struct Watched {
    /// Every node reached Running.
    ok: bool,
    /// From the start of the components to the stop.
    duration: Duration,
}

/// Starts every node once all are ready, then watches them (restarting crashed ones) until
/// SIGINT/SIGTERM or the end of `--for`, and stops them all.
fn watch(sup: &mut Supervisor, args: &RunArgs) -> Watched {
    let mut ok = sup.wait_all(Phase::Ready, args.init_timeout);
    if !ok && sup.signals() == 0 {
        // The init timeout is over: a node still initialising will not be waited for.
        let late: Vec<usize> = (0..sup.nodes.len())
            .filter(|&i| sup.nodes[i].phase == Phase::Starting)
            .collect();
        let why = format!(
            "not ready within the init timeout ({})",
            humantime::format_duration(args.init_timeout)
        );
        sup.kill(&late, &why);
    }
    let mut started_at = Instant::now();
    if ok {
        let ids: Vec<String> = sup.nodes.iter().map(|n| n.id.clone()).collect();
        for id in &ids {
            sup.send(id, SupervisorCmd::Start);
        }
        ok = sup.wait_all(Phase::Running, Duration::from_secs(30));
        started_at = Instant::now();
    }
    if !ok && sup.signals() > 0 {
        eprintln!("opros: interrupted before every node was running");
    } else if !ok {
        for n in &sup.nodes {
            if let Some(f) = &n.failure {
                eprintln!("error: node {}: {f}", n.id);
            } else if n.phase != Phase::Running {
                eprintln!("error: node {} did not come up ({})", n.id, n.phase);
            }
        }
    } else {
        eprintln!("opros: all {} nodes running", sup.nodes.len());
        let deadline = args.for_.map(|d| started_at + d);
        while sup.signals() == 0 && deadline.is_none_or(|d| Instant::now() < d) {
            sup.pump(Duration::from_millis(20), true);
            sup.restart_due();
        }
    }
    let duration = started_at.elapsed();
    if sup.signals() > 0 {
        eprintln!("opros: interrupted: stopping (interrupt again to kill what does not stop)");
    }
    sup.stop_all();
    Watched { ok, duration }
}

/// Merges the engines' reports into the run report, prints the summary, writes the report
/// (`--report`) and removes the run's namespace and files. Returns whether the run was clean.
fn report(
    args: &RunArgs,
    d: &Decision,
    mut sup: Supervisor,
    watched: Watched,
    report_file: Option<ReportFile>,
) -> Result<bool, RunError> {
    let nodes = sup
        .nodes
        .iter()
        .map(|n| {
            let engine: Option<EngineReport> = std::fs::read(sup.report_path(&n.id))
                .ok()
                .and_then(|b| serde_json::from_slice(&b).ok());
            let (report, zenoh, port_threads) = match engine {
                Some(e) => (Some(e.container), e.zenoh, e.port_threads),
                None => (None, None, Vec::new()),
            };
            NodeReport {
                node: n.id.clone(),
                starts: n.starts,
                restarts: n.restarts,
                pids: n.pids.clone(),
                exit: n.exit.clone(),
                gave_up: n.gave_up,
                report,
                zenoh,
                port_threads,
            }
        })
        .collect::<Vec<_>>();
    let clean = watched.ok && nodes.iter().all(|n| !n.gave_up && n.report.is_some());
    let report = RunReport {
        schema_version: super::report::SCHEMA_VERSION,
        opros_version: env!("CARGO_PKG_VERSION").to_string(),
        application: d.plan.name.clone(),
        profile: args.file.display().to_string(),
        namespace: sup.namespace.clone(),
        duration_s: watched.duration.as_secs_f64(),
        // The engines' view of the host (they warned about it already); this process reads
        // it (and warns) only when no engine reported.
        host: nodes
            .iter()
            .find_map(|n| n.report.as_ref().map(|r| r.host.clone()))
            .unwrap_or_else(|| rt_executor::realtime::setup_process(false)),
        host_name: args.host.clone(),
        nodes,
        remote_nodes: d.remote.clone(),
        supervision: std::mem::take(&mut sup.events),
        security: SecurityReport {
            control_refused: sup.refused.load(Ordering::Acquire) as u64,
            ..d.security.clone()
        },
    };
    print_summary(&report);
    let repeated: u32 = sup
        .warnings
        .lock()
        .map(|w| w.values().map(|n| n - 1).sum())
        .unwrap_or(0);
    if repeated > 0 {
        eprintln!("opros: {repeated} repeated warning(s) of the engines not printed again");
    }
    let written = match report_file {
        Some(file) => {
            let path = file.path.clone();
            file.write(&report).map(|()| {
                eprintln!("opros: report written to {}", path.display());
            })
        }
        None => Ok(()),
    };
    let _ = rundir::remove(&sup.namespace);
    written?;
    Ok(clean)
}
