//! The monitoring and control services every component has, attached by the container: what a
//! client of a run's control socket may ask, how the supervisor passes it to the engine that
//! runs the component, and how the engine answers.
//!
//! ## The channel
//!
//! A client (`opros ls`, `top`, `ctl`) connects to the run's control socket
//! (`<run dir>/control.sock`), is admitted as an engine is (this user only, `SO_PEERCRED`, and
//! the run's token, read from `<run dir>/token`, 0600), says `client`, then sends one
//! [`ClientRequest`] per line as JSON and reads one [`Reply`] per line. The supervisor answers
//! [`ClientRequest::Status`] itself and passes [`ClientRequest::Engine`] to the engine of the
//! node (`req <id> <json>` on the engine's connection, `reply <id> <json>` back: see
//! `engine::protocol`). JSON lines keep the channel readable with `socat` and let the same
//! requests travel elsewhere later.
//!
//! ## Nothing on a realtime thread waits for a reader
//!
//! An engine answers on its main thread, which does nothing else while the components run. A
//! [`EngineRequest::Snapshot`] reads [`Container::report`]: counters are atomics, histograms the
//! copy each component and executor last published (every 200 ms, by the thread that owns
//! them), so a reader never holds anything a cycle needs. Lifecycle commands and property
//! changes claim the component between two callbacks, as every lifecycle request does: its
//! executor skips it while the claim waits.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

use rt_executor::report::ContainerReport;
use rt_executor::{Container, Request, State};
use serde::{Deserialize, Serialize};

use super::OpsError;
use super::runs::Run;

/// A request of a client of the control socket.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum ClientRequest {
    /// The run as its supervisor sees it ([`Status`]).
    Status,
    /// A request for the engine of `node`.
    Engine {
        /// The node.
        node: String,
        /// What to ask it.
        request: EngineRequest,
    },
}

/// A request for one engine.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum EngineRequest {
    /// Its statistics now ([`Snapshot`]).
    Snapshot,
    /// A lifecycle command for one component ([`LifecycleReply`]).
    Lifecycle {
        /// The component.
        component: String,
        /// The command.
        command: Command,
    },
    /// A component's properties, or one of them ([`PropertiesReply`]).
    Get {
        /// The component.
        component: String,
        /// One property; every property when absent.
        #[serde(default)]
        key: Option<String>,
    },
    /// Changes a property of a component (it may refuse: see
    /// `Component::on_property_changed`) ([`PropertiesReply`] of that property).
    Set {
        /// The component.
        component: String,
        /// The property.
        key: String,
        /// Its new value.
        value: String,
    },
}

/// A lifecycle command of `opros ctl`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Command {
    /// Ready/Inactive → Active (`on_start`).
    Start,
    /// Active → Inactive (`on_stop`).
    Stop,
    /// Stopped and started again (`on_stop`, `on_start`; an Inactive or Ready component is only
    /// started; from Error: `on_recover`, then `on_start`): the component begins afresh
    /// without being destroyed.
    Reset,
    /// Error → Ready (`on_recover`), then Active again (`on_start`).
    Recover,
}

/// The answer to a request: `{"ok": …}` or `{"error": "…"}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reply {
    /// Done; the request's answer.
    Ok(serde_json::Value),
    /// Not done, and why.
    Error(String),
}

impl Reply {
    /// The reply to send for `r`.
    pub fn of<T: Serialize>(r: Result<T, String>) -> Reply {
        match r.and_then(|v| serde_json::to_value(v).map_err(|e| e.to_string())) {
            Ok(v) => Reply::Ok(v),
            Err(e) => Reply::Error(e),
        }
    }

    /// One line of JSON.
    pub fn to_line(&self) -> String {
        serde_json::to_string(self)
            .unwrap_or_else(|e| format!(r#"{{"error":"cannot encode the reply: {e}"}}"#))
    }
}

/// A node of a run, as its supervisor sees it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NodeStatus {
    /// Node id.
    pub id: String,
    /// Its engine's pid, when one runs.
    pub pid: Option<u32>,
    /// `starting`, `ready`, `running`, `stopping`, `not running`.
    pub phase: String,
    /// Engines started for it (restarts included).
    pub starts: u32,
    /// Restarts after crashes.
    pub restarts: u32,
    /// The restart policy gave up on it.
    pub gave_up: bool,
}

/// The answer to [`ClientRequest::Status`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// The application.
    pub application: String,
    /// The profile it was started from.
    pub profile: String,
    /// Its namespace.
    pub namespace: String,
    /// The supervisor's pid.
    pub supervisor_pid: u32,
    /// Seconds since the supervisor started.
    pub uptime_s: f64,
    /// The nodes of this host.
    pub nodes: Vec<NodeStatus>,
    /// Nodes of the application that other hosts run, by id, with their host.
    pub remote_nodes: Vec<(String, String)>,
}

/// The answer to [`EngineRequest::Snapshot`]: one engine's statistics now.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Snapshot {
    /// The node.
    pub node: String,
    /// The engine's pid.
    pub pid: u32,
    /// Seconds since the engine started (the time base of rates between two snapshots).
    pub uptime_s: f64,
    /// CPU time each executor's thread has used (seconds, its thread CPU-time clock), by
    /// executor name; absent for a thread that has ended.
    pub executor_cpu_s: BTreeMap<String, f64>,
    /// The container's report (executors, components, ports, overruns), as at exit.
    pub container: ContainerReport,
}

/// The answer to [`EngineRequest::Lifecycle`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LifecycleReply {
    /// The component.
    pub component: String,
    /// Its state before.
    pub from: State,
    /// Its state after.
    pub state: State,
}

/// The answer to [`EngineRequest::Get`] and [`EngineRequest::Set`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PropertiesReply {
    /// The component.
    pub component: String,
    /// The properties asked for (name, type, value).
    pub properties: Vec<rt_executor::properties::Property>,
}

/// How an engine answers its supervisor's requests (on the engine's main thread: see the
/// module doc).
pub struct EngineService<'a> {
    /// The node.
    pub node: &'a str,
    /// Its container.
    pub container: &'a Container,
    /// When the engine started.
    pub started: Instant,
}

impl EngineService<'_> {
    /// The reply line to the request `json`.
    pub fn answer(&self, json: &str) -> String {
        let reply = match serde_json::from_str::<EngineRequest>(json) {
            Err(e) => Reply::Error(format!("not a request: {e}")),
            Ok(EngineRequest::Snapshot) => Reply::of(Ok::<_, String>(self.snapshot())),
            Ok(EngineRequest::Lifecycle { component, command }) => {
                Reply::of(self.lifecycle(&component, command))
            }
            Ok(EngineRequest::Get { component, key }) => {
                Reply::of(self.get(&component, key.as_deref()))
            }
            Ok(EngineRequest::Set {
                component,
                key,
                value,
            }) => Reply::of(
                self.container
                    .set_property(&component, &key, &value)
                    .map_err(|e| e.to_string())
                    .and_then(|()| self.get(&component, Some(&key))),
            ),
        };
        reply.to_line()
    }

    fn snapshot(&self) -> Snapshot {
        let container = self.container.report();
        let executor_cpu_s = container
            .executors
            .iter()
            .filter_map(|e| {
                let tid = e.obtained.as_ref()?.tid;
                Some((e.name.clone(), thread_cpu_s(tid)?))
            })
            .collect();
        Snapshot {
            node: self.node.to_string(),
            pid: std::process::id(),
            uptime_s: self.started.elapsed().as_secs_f64(),
            executor_cpu_s,
            container,
        }
    }

    fn lifecycle(&self, component: &str, command: Command) -> Result<LifecycleReply, String> {
        let c = self.container;
        let from = c
            .state(component)
            .ok_or_else(|| format!("no component '{component}' on node {}", self.node))?;
        let steps: &[Request] = match (command, from) {
            (Command::Start, _) => &[Request::Start],
            (Command::Stop, _) => &[Request::Stop],
            (Command::Recover, _) => &[Request::Recover, Request::Start],
            (Command::Reset, State::Active) => &[Request::Stop, Request::Start],
            (Command::Reset, State::Error) => &[Request::Recover, Request::Start],
            (Command::Reset, _) => &[Request::Start],
        };
        for &r in steps {
            c.request(component, r).map_err(|e| e.to_string())?;
        }
        Ok(LifecycleReply {
            component: component.to_string(),
            from,
            state: c.state(component).unwrap_or(State::Destroyed),
        })
    }

    fn get(&self, component: &str, key: Option<&str>) -> Result<PropertiesReply, String> {
        let props = self.container.properties(component).ok_or_else(|| {
            if self.container.state(component).is_none() {
                format!("no component '{component}' on node {}", self.node)
            } else {
                format!("component '{component}' stayed busy: try again")
            }
        })?;
        let properties: Vec<_> = props
            .iter()
            .filter(|p| key.is_none_or(|k| p.name == k))
            .cloned()
            .collect();
        if let Some(k) = key
            && properties.is_empty()
        {
            return Err(format!("component '{component}' has no property '{k}'"));
        }
        Ok(PropertiesReply {
            component: component.to_string(),
            properties,
        })
    }
}

/// The CPU time thread `tid` of this process has used, in seconds (its CPU-time clock).
fn thread_cpu_s(tid: i32) -> Option<f64> {
    let ns = rt_executor::os::ThreadCpuClock::of_tid(tid).now_ns()?;
    Some(ns as f64 / 1e9)
}

/// How long a client waits for one answer.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(20);

/// A client's connection to a run's control socket.
pub struct Client {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
    namespace: String,
}

impl Client {
    /// Connects to `run`'s control socket and is admitted with its token.
    pub fn connect(run: &Run) -> Result<Client, OpsError> {
        let io = |what: String| move |source| OpsError::Io { what, source };
        let token_path = run.dir.join(crate::engine::rundir::TOKEN_FILE);
        let token = std::fs::read_to_string(&token_path)
            .map_err(io(format!("read {}", token_path.display())))?;
        let socket = run.socket();
        let mut writer =
            UnixStream::connect(&socket).map_err(io(format!("connect to {}", socket.display())))?;
        writer
            .set_read_timeout(Some(REPLY_TIMEOUT))
            .map_err(io("set a timeout on the control socket".into()))?;
        let reader = BufReader::new(
            writer
                .try_clone()
                .map_err(io("clone the control socket".into()))?,
        );
        let hello = format!(
            "{}\n{}\n",
            crate::engine::protocol::auth_line(token.trim()),
            CLIENT_HELLO
        );
        writer
            .write_all(hello.as_bytes())
            .map_err(io(format!("write to {}", socket.display())))?;
        Ok(Client {
            reader,
            writer,
            namespace: run.namespace.clone(),
        })
    }

    /// Sends `req` and reads its answer.
    pub fn ask(&mut self, req: &ClientRequest) -> Result<serde_json::Value, OpsError> {
        let lost = |reason: String| OpsError::Channel {
            namespace: self.namespace.clone(),
            reason,
        };
        let mut line = serde_json::to_string(req).map_err(|e| lost(e.to_string()))?;
        line.push('\n');
        self.writer
            .write_all(line.as_bytes())
            .map_err(|e| lost(format!("cannot send: {e}")))?;
        let mut answer = String::new();
        match self.reader.read_line(&mut answer) {
            Ok(0) => return Err(lost("the supervisor closed the connection".into())),
            Ok(_) => {}
            Err(e) => return Err(lost(format!("no answer: {e}"))),
        }
        match serde_json::from_str::<Reply>(&answer) {
            Ok(Reply::Ok(v)) => Ok(v),
            Ok(Reply::Error(e)) => Err(OpsError::Refused(e)),
            Err(e) => Err(lost(format!("not an answer ({e}): {}", answer.trim()))),
        }
    }

    /// [`ask`](Self::ask), the answer read as `T`.
    pub fn ask_as<T: serde::de::DeserializeOwned>(
        &mut self,
        req: &ClientRequest,
    ) -> Result<T, OpsError> {
        let v = self.ask(req)?;
        serde_json::from_value(v).map_err(|e| OpsError::Channel {
            namespace: self.namespace.clone(),
            reason: format!("unexpected answer: {e}"),
        })
    }

    /// The run as its supervisor sees it.
    pub fn status(&mut self) -> Result<Status, OpsError> {
        self.ask_as(&ClientRequest::Status)
    }

    /// One engine's statistics now.
    pub fn snapshot(&mut self, node: &str) -> Result<Snapshot, OpsError> {
        self.ask_as(&ClientRequest::Engine {
            node: node.to_string(),
            request: EngineRequest::Snapshot,
        })
    }

    /// Sends `request` to the engine of `node`.
    pub fn engine<T: serde::de::DeserializeOwned>(
        &mut self,
        node: &str,
        request: EngineRequest,
    ) -> Result<T, OpsError> {
        self.ask_as(&ClientRequest::Engine {
            node: node.to_string(),
            request,
        })
    }
}

/// The line a client says after its `auth` line (an engine says `hello`).
pub const CLIENT_HELLO: &str = "client";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_and_replies_are_json_lines() {
        let r = ClientRequest::Engine {
            node: "robot".into(),
            request: EngineRequest::Set {
                component: "maker".into(),
                key: "message".into(),
                value: "hi".into(),
            },
        };
        let line = serde_json::to_string(&r).unwrap();
        assert_eq!(
            line,
            r#"{"op":"engine","node":"robot","request":{"op":"set","component":"maker","key":"message","value":"hi"}}"#
        );
        assert_eq!(serde_json::from_str::<ClientRequest>(&line).unwrap(), r);
        assert_eq!(
            serde_json::from_str::<ClientRequest>(r#"{"op":"status"}"#).unwrap(),
            ClientRequest::Status
        );
        assert_eq!(
            Reply::Error("no component 'x'".into()).to_line(),
            r#"{"error":"no component 'x'"}"#
        );
        assert!(
            !Reply::of(Ok::<_, String>(vec![1, 2]))
                .to_line()
                .contains('\n')
        );
    }

    #[test]
    fn this_thread_has_a_cpu_time() {
        let tid = nix::unistd::gettid().as_raw();
        let spin = std::time::Instant::now();
        while spin.elapsed() < Duration::from_millis(5) {
            std::hint::spin_loop();
        }
        let t = thread_cpu_s(tid).expect("the CPU clock of this thread");
        assert!(t > 0.0);
        // The clock built from the tid is the one pthread_getcpuclockid gives.
        assert_eq!(
            rt_executor::os::ThreadCpuClock::of_tid(tid),
            rt_executor::os::ThreadCpuClock::current().unwrap()
        );
        // A thread of another process (pid 1's) is not ours to read.
        assert_eq!(thread_cpu_s(1), None);
    }
}
