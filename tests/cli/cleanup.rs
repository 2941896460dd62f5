//! Nothing left behind: a run whose supervisor was killed is cleaned by `opros clean` and by
//! the next run; a report path that cannot be written is refused before anything starts; a
//! second SIGINT kills what does not stop.
//!
//! Each test gives its runs a private `TMPDIR` and `XDG_RUNTIME_DIR`, so that its run and
//! iceoryx2 directories are its own (`/dev/shm` is shared with every run of the user on the
//! host, and any run may clean another's debris: the tests assert that the files are gone, and
//! what their own commands say).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

fn opros(tmp: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_opros"));
    c.env("TMPDIR", tmp).env("XDG_RUNTIME_DIR", tmp);
    c
}

fn hello() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/examples/hello/hello.xml")
}

/// A run in the background, its standard error read line by line.
struct Run {
    child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Run {
    fn start(tmp: &Path, args: &[&str]) -> Run {
        let mut child = opros(tmp)
            .arg("run")
            .arg(hello())
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("opros run");
        let stderr = child.stderr.take().expect("stderr");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    return;
                }
            }
        });
        Run {
            child,
            lines,
            seen: Vec::new(),
        }
    }

    /// Waits for a line containing `text` (the bound only keeps a broken run from hanging the
    /// test); returns it.
    fn wait_for(&mut self, text: &str) -> String {
        let deadline = Instant::now() + Duration::from_secs(120);
        while Instant::now() < deadline {
            match self.lines.recv_timeout(Duration::from_millis(100)) {
                Ok(l) => {
                    self.seen.push(l.clone());
                    if l.contains(text) {
                        return l;
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            }
        }
        panic!("no line with '{text}' in:\n{}", self.seen.join("\n"));
    }

    /// Every line until the end of the run.
    fn rest(&mut self) -> String {
        self.seen.extend(self.lines.iter());
        self.seen.join("\n")
    }

    /// The namespace from "opros: running 'hello' (…, namespace NS)".
    fn namespace(&mut self) -> String {
        let l = self.wait_for("namespace ");
        let ns = l.rsplit("namespace ").next().unwrap_or("");
        ns.trim_end_matches(')').to_string()
    }
}

/// The pid in "node NODE: spawned pid N".
fn pid_in(line: &str) -> i32 {
    line.rsplit("pid ")
        .next()
        .and_then(|p| p.trim().parse().ok())
        .unwrap_or_else(|| panic!("no pid in {line}"))
}

/// Whether any process runs with `--namespace ns` (an engine of that run).
fn engines_alive(ns: &str) -> bool {
    let needle = format!("--namespace\0{ns}\0");
    std::fs::read_dir("/proc")
        .expect("/proc")
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().parse::<u32>().is_ok())
        .any(|e| {
            std::fs::read(e.path().join("cmdline"))
                .is_ok_and(|c| c.windows(needle.len()).any(|w| w == needle.as_bytes()))
        })
}

fn wait_until(what: &str, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(120);
    while !f() {
        assert!(Instant::now() < deadline, "timed out waiting until {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn files_of(tmp: &Path, ns: &str) -> Vec<PathBuf> {
    let mut found: Vec<PathBuf> = [tmp.join("opros/runs").join(ns)]
        .into_iter()
        .filter(|p| p.exists())
        .collect();
    let prefix = format!("opros_{ns}_");
    let iox = tmp.join("opros/iox2");
    for d in [iox.clone(), iox.join("nodes"), iox.join("services")] {
        found.extend(
            std::fs::read_dir(d)
                .into_iter()
                .flatten()
                .flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                .map(|e| e.path()),
        );
    }
    if let Ok(d) = std::fs::read_dir("/dev/shm") {
        found.extend(
            d.flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                .map(|e| e.path()),
        );
    }
    found
}

/// Starts a run, kills its supervisor with SIGKILL once every node runs, and waits until its
/// engines are gone (they stop when the supervisor's socket closes). Returns its namespace;
/// its run directory is then left behind.
fn killed_run(tmp: &Path) -> String {
    let mut run = Run::start(tmp, &[]);
    let ns = run.namespace();
    run.wait_for("all 2 nodes running");
    run.child.kill().expect("SIGKILL");
    let _ = run.child.wait();
    wait_until("the engines are gone", || !engines_alive(&ns));
    assert!(
        tmp.join("opros/runs").join(&ns).is_dir(),
        "the killed run left no run directory"
    );
    ns
}

#[test]
fn a_run_whose_supervisor_died_is_cleaned_by_opros_clean_and_by_the_next_run() {
    let tmp = tempfile::tempdir().expect("temporary directory");
    let ns = killed_run(tmp.path());
    let clean = opros(tmp.path())
        .arg("clean")
        .output()
        .expect("opros clean");
    let out = String::from_utf8_lossy(&clean.stdout);
    assert!(clean.status.success(), "{out}");
    assert!(
        out.contains(&format!("removed the files of namespace {ns}")),
        "{out}"
    );
    assert_eq!(files_of(tmp.path(), &ns), Vec::<PathBuf>::new());
    let again = opros(tmp.path())
        .arg("clean")
        .output()
        .expect("opros clean");
    assert!(String::from_utf8_lossy(&again.stdout).contains("nothing to clean"));

    let ns = killed_run(tmp.path());
    let next = opros(tmp.path())
        .arg("run")
        .arg(hello())
        .args(["--for", "100ms"])
        .output()
        .expect("opros run");
    let err = String::from_utf8_lossy(&next.stderr);
    assert!(next.status.success(), "{err}");
    assert!(
        err.contains(&format!("removed the files of namespace {ns}")),
        "{err}"
    );
    assert_eq!(files_of(tmp.path(), &ns), Vec::<PathBuf>::new());
}

#[test]
fn a_report_path_that_cannot_be_written_is_refused_before_anything_starts() {
    let tmp = tempfile::tempdir().expect("temporary directory");
    let missing = tmp.path().join("no/such/dir/report.json");
    for (path, why) in [
        (missing.as_path(), "No such file or directory"),
        (tmp.path(), "it is a directory"),
    ] {
        let out = opros(tmp.path())
            .arg("run")
            .arg(hello())
            .args(["--for", "100ms", "--report"])
            .arg(path)
            .output()
            .expect("opros run");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(
            err.contains(&format!("cannot write the report to {}", path.display()))
                && err.contains(why),
            "{err}"
        );
        assert!(!err.contains("spawned"), "an engine started:\n{err}");
        let left: Vec<_> = std::fs::read_dir(tmp.path())
            .expect("tmp")
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert!(left.is_empty(), "the refused run left {left:?}");
    }
}

#[test]
fn a_second_interrupt_kills_the_engines_that_do_not_stop() {
    let tmp = tempfile::tempdir().expect("temporary directory");
    let report = tmp.path().join("report.json");
    let report_arg = report.display().to_string();
    let mut run = Run::start(tmp.path(), &["--report", &report_arg]);
    let ns = run.namespace();
    let printer = pid_in(&run.wait_for("node printer: spawned pid"));
    run.wait_for("all 2 nodes running");
    // A stopped engine cannot obey "stop": without the second interrupt the supervisor would
    // wait out its stop timeout.
    kill(Pid::from_raw(printer), Signal::SIGSTOP).expect("SIGSTOP");
    wait_until("the engine is stopped", || {
        std::fs::read_to_string(format!("/proc/{printer}/stat")).is_ok_and(|s| {
            s.rsplit(')')
                .next()
                .is_some_and(|r| r.trim_start().starts_with('T'))
        })
    });
    let sup = Pid::from_raw(run.child.id() as i32);
    kill(sup, Signal::SIGINT).expect("SIGINT");
    // Two signals sent at once may arrive as one: the second after the first was seen.
    run.wait_for("opros: interrupted: stopping");
    kill(sup, Signal::SIGINT).expect("SIGINT");
    let status = run.child.wait().expect("wait");
    let err = run.rest();
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!(
            "node printer: killed pid {printer}: interrupted again while stopping"
        )),
        "{err}"
    );
    assert!(!err.contains("did not stop within"), "{err}");
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&report).expect("report")).expect("JSON");
    let printer_node = r["nodes"]
        .as_array()
        .expect("nodes")
        .iter()
        .find(|n| n["node"] == "printer")
        .cloned()
        .expect("printer");
    assert_eq!(printer_node["exit"], "killed by signal 9", "{printer_node}");
    assert_eq!(files_of(tmp.path(), &ns), Vec::<PathBuf>::new());
}

#[test]
fn the_init_timeout_is_honoured() {
    let tmp = tempfile::tempdir().expect("temporary directory");
    let out = opros(tmp.path())
        .arg("run")
        .arg(hello())
        .args(["--for", "10s", "--init-timeout", "0s"])
        .output()
        .expect("opros run");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    // Both nodes are killed at once, not stopped and waited for.
    for node in ["maker", "printer"] {
        assert!(
            err.lines()
                .any(|l| l.contains(&format!("node {node}: killed pid"))
                    && l.contains("not ready within the init timeout (0s)")),
            "{err}"
        );
    }
    assert!(!err.contains("did not stop within"), "{err}");
    assert!(!err.contains("all 2 nodes running"), "{err}");
}
