//! The Python robot peers: third-party protocol stacks (python-can, python-canopen, pycreate2)
//! at the far end of a pseudo-terminal, to cross-check the platform's own codecs and drivers.
//!
//! The peer scripts live in `test-kit/peers/` ([`peers_dir`]); the packages they import are
//! listed in `scripts/requirements.txt` (`scripts/test.sh` installs them into `.venv`). The
//! interpreter is `$OPROS_PY`, else `<workspace>/.venv/bin/python`, else `venv/bin/python` next
//! to the workspace ([`interpreter`]). A test that needs a peer asks [`require`]: without an
//! interpreter the test is skipped with a `SKIPPED:` line, except under `CI=true`, where the
//! missing prerequisite fails it.
//!
//! [`PyPeer`] runs a script that speaks line commands: commands on its standard input, answers
//! on its standard output (read on a thread, so waiting for an answer never blocks on a pipe),
//! standard error kept for the failure message.

use std::io::{self, BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The workspace root (the test kit's parent directory, as compiled).
fn workspace() -> PathBuf {
    let kit = Path::new(env!("CARGO_MANIFEST_DIR"));
    kit.parent().unwrap_or(kit).to_owned()
}

use crate::ci;

/// The directory of the peer scripts.
pub fn peers_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("peers")
}

/// The path of the peer script `name` (e.g. `cia402_peer.py`).
pub fn peer_script(name: &str) -> PathBuf {
    peers_dir().join(name)
}

/// The Python interpreter for the peers: `$OPROS_PY`, else `<workspace>/.venv/bin/python`,
/// else `venv/bin/python` next to the workspace; `None` when there is none.
pub fn interpreter() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("OPROS_PY") {
        return Some(PathBuf::from(p));
    }
    let root = workspace();
    let mut candidates = vec![root.join(".venv/bin/python")];
    if let Some(parent) = root.parent() {
        candidates.push(parent.join("venv/bin/python"));
    }
    candidates.into_iter().find(|p| p.exists())
}

/// The interpreter for a test that needs a Python peer (`what` names the test's purpose).
/// Without one, prints `SKIPPED: <what>: ...` and returns `None`; under `CI=true` it panics
/// instead, so that CI never passes a test it did not run.
pub fn require(what: &str) -> Option<PathBuf> {
    let py = interpreter();
    if py.is_none() {
        let why = format!(
            "{what}: no Python found (set OPROS_PY, or create {}/.venv with scripts/test.sh or \
             `python3 -m venv .venv && .venv/bin/pip install -r scripts/requirements.txt`)",
            workspace().display()
        );
        assert!(!ci(), "CI=true and a prerequisite is missing: {why}");
        println!("SKIPPED: {why}");
    }
    py
}

/// The version of python-canopen whose source distribution ships the EDS files the tests read.
pub const CANOPEN_SDIST: &str = "canopen-2.4.1";

/// A file of python-canopen's source distribution (`rel`, e.g. `examples/eds/e35.eds` or
/// `test/sample.eds`: EDS files that package ships, in its sdist only — its wheel has none),
/// fetched once with pip (`pip download --no-binary :all: canopen==2.4.1`) into
/// `<venv>/opros-data/canopen-2.4.1/`. Without an interpreter, or when pip cannot fetch it,
/// prints `SKIPPED: ...` and returns `None`; under `CI=true` it panics instead.
pub fn canopen_sdist_file(what: &str, rel: &str) -> Option<PathBuf> {
    let py = require(what)?;
    let venv = py
        .parent()
        .and_then(Path::parent)
        .map_or_else(workspace, Path::to_owned);
    let data = venv.join("opros-data");
    let dir = data.join(CANOPEN_SDIST);
    let file = dir.join(rel);
    if file.is_file() {
        return Some(file);
    }
    // Unpacked next to the final place, then renamed into it: tests running at the same time
    // never see half a tree.
    let script = r#"
import os, subprocess, sys, tarfile, tempfile
data, name = sys.argv[1], sys.argv[2]
os.makedirs(data, exist_ok=True)
with tempfile.TemporaryDirectory(dir=data) as t:
    subprocess.check_call([sys.executable, "-m", "pip", "download", "-q", "--no-deps",
                           "--no-binary", ":all:", name.replace("-", "==", 1), "-d", t])
    with tarfile.open(os.path.join(t, name + ".tar.gz")) as tf:
        tf.extractall(t, filter="data")
    try:
        os.rename(os.path.join(t, name), os.path.join(data, name))
    except OSError:
        pass  # another test was first
"#;
    let out = Command::new(&py)
        .args(["-c", script])
        .arg(&data)
        .arg(CANOPEN_SDIST)
        .output();
    if file.is_file() {
        return Some(file);
    }
    let why = match out {
        Ok(o) => format!(
            "{what}: cannot fetch {CANOPEN_SDIST}'s source distribution with pip ({}): {}",
            o.status,
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => format!("{what}: cannot run {}: {e}", py.display()),
    };
    assert!(!ci(), "CI=true and a prerequisite is missing: {why}");
    println!("SKIPPED: {why}");
    None
}

/// A command running the peer script `script` with `py`.
pub fn command(py: &Path, script: &str) -> Command {
    let mut c = Command::new(py);
    c.arg(peer_script(script));
    c
}

/// A running peer script speaking line commands (see the [module documentation](self)).
/// Dropping it kills the process.
#[derive(Debug)]
pub struct PyPeer {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<String>,
    stderr: Arc<Mutex<String>>,
    name: String,
}

impl PyPeer {
    /// Starts `script` (a file of [`peers_dir`]) with `args` under the interpreter `py`.
    pub fn spawn(py: &Path, script: &str, args: &[&str]) -> io::Result<PyPeer> {
        let mut cmd = command(py, script);
        cmd.args(args);
        PyPeer::spawn_command(cmd, script)
    }

    /// Starts `cmd` as a line-command peer called `name` (in failure messages).
    pub fn spawn_command(mut cmd: Command, name: &str) -> io::Result<PyPeer> {
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                let prog = cmd.get_program().to_string_lossy().into_owned();
                io::Error::new(e.kind(), format!("cannot run {prog}: {e}"))
            })?;
        let (Some(stdin), Some(out), Some(err)) =
            (child.stdin.take(), child.stdout.take(), child.stderr.take())
        else {
            let _ = child.kill();
            return Err(io::Error::other("the peer's pipes were not set up"));
        };
        let (tx, lines) = channel();
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        let stderr = Arc::new(Mutex::new(String::new()));
        let keep = Arc::clone(&stderr);
        std::thread::spawn(move || {
            for l in BufReader::new(err).lines().map_while(Result::ok) {
                let mut s = keep.lock().unwrap_or_else(|p| p.into_inner());
                s.push_str(&l);
                s.push('\n');
            }
        });
        Ok(PyPeer {
            child,
            stdin,
            lines,
            stderr,
            name: name.to_owned(),
        })
    }

    /// What the peer wrote to its standard error so far.
    pub fn stderr(&self) -> String {
        self.stderr
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Waits up to `limit` for an output line starting with `prefix` (earlier lines are
    /// skipped) and returns the rest of it, trimmed. Panics, with the peer's standard error,
    /// when none comes: the test cannot go on.
    pub fn expect(&mut self, prefix: &str, limit: Duration) -> String {
        let end = Instant::now() + limit;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    if let Some(rest) = l.strip_prefix(prefix) {
                        return rest.trim().to_owned();
                    }
                }
                Err(e) => {
                    let why = match e {
                        RecvTimeoutError::Timeout => format!("no `{prefix}` line within {limit:?}"),
                        RecvTimeoutError::Disconnected => {
                            format!("it exited before a `{prefix}` line")
                        }
                    };
                    panic!("{}: {why}; stderr:\n{}", self.name, self.stderr());
                }
            }
        }
    }

    /// Sends one command line. Panics when the peer's standard input is closed (it died).
    pub fn send(&mut self, line: &str) {
        let sent = writeln!(self.stdin, "{line}").and_then(|()| self.stdin.flush());
        if let Err(e) = sent {
            panic!(
                "{}: cannot send `{line}`: {e}; stderr:\n{}",
                self.name,
                self.stderr()
            );
        }
    }

    /// Kills the process and waits for it.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Waits for the process to exit by itself.
    pub fn wait(&mut self) -> io::Result<ExitStatus> {
        self.child.wait()
    }
}

impl Drop for PyPeer {
    fn drop(&mut self) {
        self.kill();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_peers_are_where_the_kit_says() {
        for script in ["cia402_peer.py", "pycreate2_check.py", "slcan_echo.py"] {
            assert!(peer_script(script).is_file(), "{script}");
        }
    }

    #[test]
    fn a_peer_answers_line_commands() {
        // The interpreter itself as a line peer: `-c` with a script reading stdin.
        let Some(py) = require("line-command peer") else {
            return;
        };
        let mut cmd = Command::new(&py);
        cmd.args([
            "-u",
            "-c",
            "import sys\nfor l in sys.stdin: print('ECHO', l.strip())",
        ]);
        let mut peer = PyPeer::spawn_command(cmd, "echo").unwrap();
        peer.send("hello");
        assert_eq!(peer.expect("ECHO ", Duration::from_secs(30)), "hello");
        peer.send("again");
        assert_eq!(peer.expect("ECHO ", Duration::from_secs(30)), "again");
    }
}
