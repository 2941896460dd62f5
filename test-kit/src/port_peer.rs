//! The port peer: a process that hosts ports of `shm-ports` and answers one line per command on
//! stdin (`send`, `recv`, `counters`, `call`, ...; the protocol is documented in the program,
//! `shm-ports/examples/port-peer/main.rs`). The cross-process tests of `shm-ports` spawn it as the
//! other process of every connection; this module drives it ([`PortPeer`]) and holds what the
//! program and the tests share (the `Calc` service of [`calc`], a [`WakeCounter`]).
//!
//! **Why an example.** Cargo gives a test the path of a binary (`CARGO_BIN_EXE_<name>`) only for
//! binaries of the test's own package, and builds no binary of a dependency for its dependents'
//! tests. A `[[bin]]` of `shm-ports` would be installed with the product; a binary of this crate
//! would not be built by `cargo test -p opros-shm-ports`. An `[[example]]` of `shm-ports` is
//! built by that command (cargo builds a package's examples before running its tests), with the
//! same features, never installed and never depended on; [`example`] finds it next to the test
//! binary (`target/<profile>/examples/`). Running a single test target alone
//! (`cargo test --test ports`) does not build examples, and may find one built earlier with
//! other features or older code: build it first with
//! `cargo build -p opros-shm-ports --example port-peer` (with the same features), or run the
//! package's tests. The shm-ports tests ask the program for its features
//! (`port-peer --built-with`) and fail with that advice when they differ from their own.
//! (Building it from the test instead, with `cargo build`, would compile a single-package
//! feature set in the middle of a `cargo test --workspace` run.)

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use rt_executor::port::WakeTarget;

/// How long a command may take before the peer is taken for hung (generous: a loaded CI
/// machine; nothing waits this long when things work).
pub const REPLY_WAIT: Duration = Duration::from_secs(60);

/// The path of the example `name` of the package whose test is running (built beside the test
/// binary, in `target/<profile>/examples/`), or why it is not there.
pub fn example(name: &str) -> Result<PathBuf, String> {
    let exe = std::env::current_exe().map_err(|e| format!("the test's own path: {e}"))?;
    // target/<profile>/deps/<test>-<hash>
    let profile = exe
        .parent()
        .and_then(|deps| deps.parent())
        .ok_or_else(|| format!("{} is not in a cargo target directory", exe.display()))?;
    let path = profile.join("examples").join(name);
    if path.is_file() {
        Ok(path)
    } else {
        Err(format!(
            "{} is not built: `cargo test -p <package>` builds the package's examples (or \
             `cargo build -p <package> --example {name}` with the test's features)",
            path.display()
        ))
    }
}

/// A running port peer. Killed (SIGKILL) when dropped if it still runs.
#[derive(Debug)]
pub struct PortPeer {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<String>,
}

impl PortPeer {
    /// Spawns `cmd` (the port peer, or a command that runs it, such as `ip netns exec`) with
    /// piped stdin and stdout and waits for its `ready`; otherwise returns the line it printed
    /// instead (`error ...`), or why it ended.
    pub fn spawn(mut cmd: Command) -> Result<PortPeer, String> {
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| format!("spawn: {e}"))?;
        let stdin = child.stdin.take().ok_or("no stdin")?;
        let stdout = child.stdout.take().ok_or("no stdout")?;
        let (tx, lines) = channel();
        std::thread::spawn(move || {
            for l in BufReader::new(stdout).lines() {
                let Ok(l) = l else { break };
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        let mut p = PortPeer {
            child,
            stdin,
            lines,
        };
        match p.next_line() {
            Ok(Some(l)) if l == "ready" => Ok(p),
            Ok(Some(l)) => Err(l),
            Ok(None) => Err("the peer ended without a word".into()),
            Err(e) => Err(e),
        }
    }

    /// The next line the peer prints (`None`: it ended), within [`REPLY_WAIT`].
    pub fn next_line(&mut self) -> Result<Option<String>, String> {
        match self.lines.recv_timeout(REPLY_WAIT) {
            Ok(l) => Ok(Some(l)),
            Err(RecvTimeoutError::Timeout) => {
                Err(format!("the peer did not answer within {REPLY_WAIT:?}"))
            }
            Err(RecvTimeoutError::Disconnected) => Ok(None),
        }
    }

    /// Sends one command and returns the peer's answer, whatever it is.
    pub fn try_cmd(&mut self, line: &str) -> Result<String, String> {
        writeln!(self.stdin, "{line}")
            .and_then(|()| self.stdin.flush())
            .map_err(|e| format!("the peer's stdin: {e}"))?;
        self.next_line()?
            .ok_or_else(|| format!("the peer died on '{line}'"))
    }

    /// Sends one command and returns the peer's answer.
    ///
    /// # Panics
    ///
    /// When the peer dies, does not answer within [`REPLY_WAIT`], or answers `error ...` (the
    /// test fails with what it said).
    pub fn cmd(&mut self, line: &str) -> String {
        match self.try_cmd(line) {
            Ok(r) if !r.starts_with("error") => r,
            Ok(r) => panic!("the peer answered '{r}' to '{line}'"),
            Err(e) => panic!("{e}"),
        }
    }

    /// Kills the peer (SIGKILL) and reaps it.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Asks the peer to quit and waits for it.
    pub fn quit(mut self) {
        let _ = writeln!(self.stdin, "quit");
        let _ = self.stdin.flush();
        let _ = self.child.wait();
    }
}

impl Drop for PortPeer {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.kill();
        }
    }
}

/// The number after `key=` in a reply (`ok n=5 bad=0 ...`).
///
/// # Panics
///
/// When the reply has none (the test fails, showing the reply).
pub fn field(reply: &str, key: &str) -> u64 {
    reply
        .split_whitespace()
        .find_map(|w| w.strip_prefix(&format!("{key}=")))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no {key}= in '{reply}'"))
}

/// The list after `values=` in a reply (empty if there is none).
///
/// # Panics
///
/// When an element is not a number.
pub fn values(reply: &str) -> Vec<u64> {
    reply
        .split_whitespace()
        .find_map(|w| w.strip_prefix("values="))
        .map(|v| {
            v.split(',')
                .filter(|s| !s.is_empty())
                .map(|s| {
                    s.parse()
                        .unwrap_or_else(|_| panic!("'{s}' is not a value in '{reply}'"))
                })
                .collect()
        })
        .unwrap_or_default()
}

/// The service type `Calc` of the tests and the port peer: `add(a, b) -> a + b`,
/// `slow(ms) -> ms` (answers after sleeping `ms`), `fail(x)` (always rejected).
pub mod calc {
    use rt_executor::port::{PortDirection, ServiceDecl, ServiceMethod};

    /// Request of `add`.
    #[repr(C)]
    #[derive(Clone, Copy, Debug)]
    pub struct AddReq {
        /// First operand.
        pub a: u64,
        /// Second operand.
        pub b: u64,
    }
    rt_executor::port_data!(AddReq);

    /// `add`: method 0.
    #[derive(Debug)]
    pub struct Add;
    impl ServiceMethod for Add {
        const NAME: &'static str = "add";
        type Request = AddReq;
        type Response = u64;
    }

    /// `slow`: method 1.
    #[derive(Debug)]
    pub struct Slow;
    impl ServiceMethod for Slow {
        const NAME: &'static str = "slow";
        type Request = u64;
        type Response = u64;
    }

    /// `fail`: method 2.
    #[derive(Debug)]
    pub struct Fail;
    impl ServiceMethod for Fail {
        const NAME: &'static str = "fail";
        type Request = u64;
        type Response = u64;
    }

    /// The declaration of a `Calc` port `name` of type `service_type` (`Calc` unless a test
    /// wants a mismatch).
    pub fn decl(name: &str, service_type: &str, direction: PortDirection) -> ServiceDecl {
        let mut d = ServiceDecl::new(name, service_type)
            .method::<Add>()
            .method::<Slow>()
            .method::<Fail>();
        d.direction = direction;
        d
    }
}

/// A `Wake` target that counts its wake-ups and lets a thread wait for them.
#[derive(Debug, Default)]
pub struct WakeCounter {
    count: Mutex<u64>,
    cv: Condvar,
}

impl WakeTarget for WakeCounter {
    fn wake(&self) {
        *self.lock() += 1;
        self.cv.notify_all();
    }
}

impl WakeCounter {
    /// A counter at 0.
    pub fn new() -> Arc<WakeCounter> {
        Arc::default()
    }

    fn lock(&self) -> MutexGuard<'_, u64> {
        // A waiter that panicked leaves a count that is still right.
        self.count.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Wake-ups so far.
    pub fn wakes(&self) -> u64 {
        *self.lock()
    }

    /// Waits until the count exceeds `seen`, or `until`; returns the count.
    pub fn wait_past(&self, seen: u64, until: Instant) -> u64 {
        let mut g = self.lock();
        while *g <= seen {
            let now = Instant::now();
            if now >= until {
                break;
            }
            g = self
                .cv
                .wait_timeout(g, until - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
        *g
    }

    /// Waits until the count is at least `n`, or `timeout` passes; returns the count.
    pub fn wait_for(&self, n: u64, timeout: Duration) -> u64 {
        match n {
            0 => self.wakes(),
            n => self.wait_past(n - 1, Instant::now() + timeout),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replies_are_read_and_wake_ups_are_counted() {
        let r = "ok n=3 bad=0 dropped=2 values=4,5,6";
        assert_eq!((field(r, "n"), field(r, "dropped")), (3, 2));
        assert_eq!(values(r), vec![4, 5, 6]);
        assert_eq!(values("ok n=0 values="), Vec::<u64>::new());
        let w = WakeCounter::new();
        let t = {
            let w = w.clone();
            std::thread::spawn(move || {
                w.wake();
                w.wake();
            })
        };
        assert!(w.wait_for(2, REPLY_WAIT) >= 2);
        t.join().unwrap();
        assert_eq!(w.wakes(), 2);
        // Nothing more comes: the wait ends at its deadline with the count it has.
        assert_eq!(w.wait_past(2, Instant::now()), 2);
        assert!(example("no-such-example").is_err());
    }
}
