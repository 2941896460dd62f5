//! The line protocol between the supervisor and its engines, over a Unix socket.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;

/// A message from an engine.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EngineMsg {
    /// First line of a connection: which node, which process.
    Hello {
        /// Node id.
        node: String,
        /// Process id.
        pid: u32,
    },
    /// Every component of the node is initialised.
    Ready,
    /// Every component is started.
    Started,
    /// Something failed (initialisation, start); the engine exits after saying so.
    Failed(String),
    /// Components stopped and destroyed, report written; the engine exits.
    Stopped,
    /// The answer to the supervisor's request `id` ([`request_line`]): a JSON document.
    Reply {
        /// The request's id.
        id: u64,
        /// The answer (one line of JSON: see `crate::ops::control`).
        body: String,
    },
}

/// A request the supervisor passes to an engine for a client of the control socket (`opros ls`,
/// `top`, `ctl`): `req <id> <json>`; the engine answers with [`EngineMsg::Reply`] of that id.
pub fn request_line(id: u64, json: &str) -> String {
    format!("req {id} {}", json.replace('\n', " "))
}

/// The id and JSON of a [`request_line`].
pub fn parse_request(line: &str) -> Option<(u64, &str)> {
    let rest = line.trim_end().strip_prefix("req ")?;
    let (id, json) = rest.split_once(' ')?;
    Some((id.parse().ok()?, json))
}

/// The line an engine sends before `hello` when its supervisor gave it a control token
/// (`OPROS_CONTROL_TOKEN`, see `rundir::access`): `auth <token>`.
pub fn auth_line(token: &str) -> String {
    format!("auth {token}")
}

/// The token of an [`auth_line`].
pub fn parse_auth(line: &str) -> Option<&str> {
    line.trim_end().strip_prefix("auth ")
}

/// A command from the supervisor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SupervisorCmd {
    /// Start every component.
    Start,
    /// Stop and destroy every component, write the report, exit.
    Stop,
}

impl EngineMsg {
    /// The wire form (one line, no newline).
    pub fn encode(&self) -> String {
        match self {
            EngineMsg::Hello { node, pid } => format!("hello {pid} {node}"),
            EngineMsg::Ready => "ready".into(),
            EngineMsg::Started => "started".into(),
            EngineMsg::Failed(r) => format!("failed {}", r.replace('\n', " | ")),
            EngineMsg::Stopped => "stopped".into(),
            EngineMsg::Reply { id, body } => format!("reply {id} {}", body.replace('\n', " ")),
        }
    }

    /// Parses one line.
    pub fn decode(line: &str) -> Option<EngineMsg> {
        let line = line.trim_end();
        let (word, rest) = line.split_once(' ').unwrap_or((line, ""));
        match word {
            "hello" => {
                let (pid, node) = rest.split_once(' ')?;
                Some(EngineMsg::Hello {
                    node: node.to_string(),
                    pid: pid.parse().ok()?,
                })
            }
            "ready" => Some(EngineMsg::Ready),
            "started" => Some(EngineMsg::Started),
            "failed" => Some(EngineMsg::Failed(rest.to_string())),
            "stopped" => Some(EngineMsg::Stopped),
            "reply" => {
                let (id, body) = rest.split_once(' ')?;
                Some(EngineMsg::Reply {
                    id: id.parse().ok()?,
                    body: body.to_string(),
                })
            }
            _ => None,
        }
    }
}

impl SupervisorCmd {
    /// The wire form.
    pub fn encode(self) -> &'static str {
        match self {
            SupervisorCmd::Start => "start",
            SupervisorCmd::Stop => "stop",
        }
    }

    /// Parses one line.
    pub fn decode(line: &str) -> Option<SupervisorCmd> {
        match line.trim() {
            "start" => Some(SupervisorCmd::Start),
            "stop" => Some(SupervisorCmd::Stop),
            _ => None,
        }
    }
}

/// Writes one line.
pub fn send_line(stream: &mut UnixStream, line: &str) -> std::io::Result<()> {
    stream.write_all(line.as_bytes())?;
    stream.write_all(b"\n")?;
    stream.flush()
}

/// Reads lines until EOF, calling `f` for each; returns at EOF or error.
pub fn read_lines(stream: UnixStream, mut f: impl FnMut(&str)) {
    let reader = BufReader::new(stream);
    for line in reader.lines() {
        match line {
            Ok(l) => f(&l),
            Err(_) => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_round_trip() {
        for m in [
            EngineMsg::Hello {
                node: "robot.arm".into(),
                pid: 42,
            },
            EngineMsg::Ready,
            EngineMsg::Started,
            EngineMsg::Failed("component 'x': on_initialize failed".into()),
            EngineMsg::Stopped,
            EngineMsg::Reply {
                id: 7,
                body: r#"{"ok":{"state":"Active"}}"#.into(),
            },
        ] {
            assert_eq!(EngineMsg::decode(&m.encode()), Some(m));
        }
        assert_eq!(EngineMsg::decode("nonsense"), None);
        for c in [SupervisorCmd::Start, SupervisorCmd::Stop] {
            assert_eq!(SupervisorCmd::decode(c.encode()), Some(c));
        }
        let line = request_line(12, "{\"op\":\"snapshot\"}");
        assert_eq!(parse_request(&line), Some((12, "{\"op\":\"snapshot\"}")));
        assert_eq!(SupervisorCmd::decode(&line), None);
    }
}
