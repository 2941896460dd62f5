//! The supervisor's conversations besides its engines' protocol: the clients of the control
//! socket (`opros ls`, `top`, `ctl`; their requests for an engine wait in [`Pending`] for the
//! engine's answer), and the engines' output (forwarded to ours and kept in the run
//! directory's `logs/` for `opros logs`).

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::sync::mpsc::{self, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::engine::protocol;
use crate::engine::rundir;
use crate::ops::control::{ClientRequest, EngineRequest, Reply};

/// An engine's log file, shared by the forwarders of its standard output and error.
pub(super) type Log = Arc<Mutex<std::fs::File>>;

/// Opens (appending, 0600, never through a link) the log of node `id` in run directory `dir`
/// and writes a line that says which engine's output follows (`at_s`: seconds into the run);
/// `None` (said) when it cannot be opened: the output is still forwarded.
pub(super) fn open_log(dir: &Path, at_s: f64, id: &str, pid: u32) -> Option<Log> {
    use std::io::Write as _;
    use std::os::unix::fs::{DirBuilderExt as _, OpenOptionsExt as _};
    let dir = dir.join(rundir::LOGS);
    let path = dir.join(format!("{}.log", id.replace('/', "_")));
    let opened = std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(&dir)
        .and_then(|()| {
            std::fs::OpenOptions::new()
                .append(true)
                .create(true)
                .mode(0o600)
                .custom_flags(nix::fcntl::OFlag::O_NOFOLLOW.bits())
                .open(&path)
        });
    match opened {
        Ok(mut f) => {
            let _ = writeln!(f, "--- [{at_s:.3} s] engine pid {pid} of node {id} ---");
            Some(Arc::new(Mutex::new(f)))
        }
        Err(e) => {
            eprintln!(
                "opros: cannot keep the log of node {id} in {}: {e}",
                path.display()
            );
            None
        }
    }
}

/// Clients' requests passed to an engine and not yet answered.
#[derive(Default)]
pub(super) struct Pending {
    /// By request id: the node asked and where its answer goes.
    requests: BTreeMap<u64, (String, Sender<String>)>,
    /// The id of the next request.
    next: u64,
}

impl Pending {
    /// Passes `request` to the engine of `node` over `writer` (`None`: no engine to ask, in
    /// `phase`); its answer goes to `reply` once [`answered`](Self::answered).
    pub(super) fn pass(
        &mut self,
        node: &str,
        writer: Option<&mut UnixStream>,
        phase: &str,
        request: &EngineRequest,
        reply: Sender<String>,
    ) {
        let Some(w) = writer else {
            let why = format!("node {node} has no engine to ask ({phase})");
            let _ = reply.send(Reply::Error(why).to_line());
            return;
        };
        let id = self.next;
        self.next += 1;
        let json = serde_json::to_string(request).unwrap_or_default();
        if protocol::send_line(w, &protocol::request_line(id, &json)).is_err() {
            let why = format!("node {node}: its engine's connection is closed");
            let _ = reply.send(Reply::Error(why).to_line());
            return;
        }
        self.requests.insert(id, (node.to_string(), reply));
    }

    /// The engine's answer to request `id`.
    pub(super) fn answered(&mut self, id: u64, body: String) {
        if let Some((_, reply)) = self.requests.remove(&id) {
            let _ = reply.send(body);
        }
    }

    /// Fails the requests still waiting for an answer of node `node` (its engine went away).
    pub(super) fn fail_node(&mut self, node: &str, why: &str) {
        let ids: Vec<u64> = self
            .requests
            .iter()
            .filter(|(_, (n, _))| n == node)
            .map(|(id, _)| *id)
            .collect();
        for id in ids {
            if let Some((_, reply)) = self.requests.remove(&id) {
                let _ = reply.send(Reply::Error(format!("node {node}: {why}")).to_line());
            }
        }
    }
}

/// Warnings the engines logged, by text, with how often each came (the first is printed).
pub(super) type Warnings = Arc<Mutex<BTreeMap<String, u32>>>;

/// Copies an engine's output to ours, each line prefixed with its node; a warning already
/// printed (the same text from another engine or a restart) is counted, not printed again.
pub(super) fn forward(
    stream: Box<dyn Read + Send>,
    prefix: &str,
    to_err: bool,
    warnings: &Warnings,
    log: Option<&Mutex<std::fs::File>>,
) {
    use std::io::Write as _;
    for line in BufReader::new(stream).lines() {
        let Ok(line) = line else { return };
        if let Some(f) = log {
            let mut f = f.lock().unwrap_or_else(|p| p.into_inner());
            let _ = writeln!(f, "{line}");
        }
        if let Some((_, text)) = line.split_once(" WARN ") {
            // A poisoned map only means another forwarder panicked: keep printing.
            let mut seen = warnings.lock().unwrap_or_else(|p| p.into_inner());
            let n = seen.entry(text.to_string()).or_insert(0);
            *n += 1;
            if *n > 1 {
                continue;
            }
        }
        if to_err {
            eprintln!("{prefix}{line}");
        } else {
            println!("{prefix}{line}");
        }
    }
}

/// Serves one client of the control socket: each line a [`ClientRequest`], answered in order
/// by the supervisor's loop (it waits at most [`CLIENT_WAIT`] per answer).
pub(super) fn serve_client(
    reader: BufReader<UnixStream>,
    mut writer: UnixStream,
    submit: impl Fn(ClientRequest, Sender<String>) -> bool,
) {
    for line in reader.lines() {
        let Ok(line) = line else { return };
        if line.trim().is_empty() {
            continue;
        }
        let answer = match serde_json::from_str::<ClientRequest>(&line) {
            Err(e) => Reply::Error(format!("not a request: {e}")).to_line(),
            Ok(request) => {
                let (reply, answer) = mpsc::channel();
                if !submit(request, reply) {
                    return;
                }
                answer.recv_timeout(CLIENT_WAIT).unwrap_or_else(|_| {
                    Reply::Error("no answer: the run is stopping or the engine is busy".into())
                        .to_line()
                })
            }
        };
        if protocol::send_line(&mut writer, &answer).is_err() {
            return;
        }
    }
}

/// How long the supervisor waits for an answer to pass to a client.
const CLIENT_WAIT: Duration = Duration::from_secs(15);
