//! Two users on one machine: root and `nobody` run the same application at the same time, each
//! in its own private runtime directory, without interfering; a runtime directory that another
//! user created first is refused with the reason.
//!
//! Needs root (to run as `nobody`) and `setpriv` (util-linux); without them the test is
//! skipped, except under `CI=true`, where it fails.

use std::io::{BufRead, BufReader};
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const NOBODY: u32 = 65534;

/// A run in the background, its standard error read line by line.
struct Run {
    child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Run {
    fn start(mut cmd: Command) -> Run {
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("opros run");
        let (tx, lines) = mpsc::channel();
        let stderr = child.stderr.take().expect("stderr");
        let tx2 = tx.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if tx2.send(line).is_err() {
                    return;
                }
            }
        });
        let stdout = child.stdout.take().expect("stdout");
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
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

    /// Waits for a line containing `text` (the bound only keeps a broken run from hanging).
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

    fn namespace(&mut self) -> String {
        // The run's own line (`opros: running 'hello' (…, namespace <ns>)`), not a word about
        // another run's leftovers.
        let l = self.wait_for("opros: running ");
        let ns = l.rsplit("namespace ").next().unwrap_or("");
        ns.trim_end_matches(')').to_string()
    }

    /// SIGINT, then the exit status and every line.
    fn stop(mut self) -> (bool, String) {
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT);
        let ok = self.child.wait().map(|s| s.success()).unwrap_or(false);
        self.seen.extend(self.lines.iter());
        (ok, self.seen.join("\n"))
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A directory that `nobody` can read: the binary and the helloworld's profiles, copied.
fn readable_copy(dir: &Path) -> (PathBuf, PathBuf) {
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let bin = dir.join("opros");
    std::fs::copy(env!("CARGO_BIN_EXE_opros"), &bin).unwrap();
    std::fs::set_permissions(&bin, std::fs::Permissions::from_mode(0o755)).unwrap();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/examples/hello");
    for f in [
        "hello.xml",
        "HelloMaker.xml",
        "MessagePrint.xml",
        "MessagePrinter.xml",
    ] {
        std::fs::copy(src.join(f), dir.join(f)).unwrap();
        std::fs::set_permissions(dir.join(f), std::fs::Permissions::from_mode(0o644)).unwrap();
    }
    (bin, dir.join("hello.xml"))
}

/// `opros` as `nobody` (a clean environment with `TMPDIR=tmp`, no `XDG_RUNTIME_DIR`).
fn as_nobody(bin: &Path, tmp: &Path) -> Command {
    let mut c = Command::new("setpriv");
    c.args(["--reuid=65534", "--regid=65534", "--clear-groups", "--"])
        .arg(bin)
        .env_clear()
        .env("PATH", "/usr/bin:/bin")
        .env("HOME", tmp)
        .env("TMPDIR", tmp)
        .current_dir(tmp);
    c
}

fn mode_uid(p: &Path) -> (u32, u32) {
    let m = std::fs::symlink_metadata(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    (m.permissions().mode() & 0o777, m.uid())
}

/// The namespace's `/dev/shm` segments: (name, mode, owner).
fn segments(ns: &str) -> Vec<(String, u32, u32)> {
    let prefix = format!("opros_{ns}_");
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let m = e.metadata().ok()?;
            name.starts_with(&prefix)
                .then(|| (name, m.permissions().mode() & 0o777, m.uid()))
        })
        .collect()
}

/// Every file of a run is private to its user: the runtime directory, the run and iceoryx2
/// directories 0700, the plan 0600, every `/dev/shm` segment 0600 except iceoryx2's global
/// management segment (0666 by iceoryx2's design; see SECURITY.md).
fn assert_private(rt: &Path, ns: &str, uid: u32) {
    assert_eq!(mode_uid(rt), (0o700, uid), "{}", rt.display());
    let run = rt.join("runs").join(ns);
    assert_eq!(mode_uid(&run), (0o700, uid), "{}", run.display());
    for f in ["plan.json", "owner"] {
        assert_eq!(mode_uid(&run.join(f)), (0o600, uid), "{f}");
    }
    let iox = rt.join("iox2");
    assert_eq!(mode_uid(&iox), (0o700, uid), "{}", iox.display());
    let prefix = format!("opros_{ns}_");
    let services: Vec<_> = std::fs::read_dir(iox.join("services"))
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .collect();
    assert!(!services.is_empty(), "no iceoryx2 services of {ns}");
    let segs = segments(ns);
    assert!(!segs.is_empty(), "no shared memory for {ns}");
    for (name, mode, owner) in segs {
        assert_eq!(owner, uid, "{name}");
        let expected = if name.ends_with(".global_mgmt") {
            0o666
        } else {
            0o600
        };
        assert_eq!(mode, expected, "{name}");
    }
}

fn printer_received(report: &Path) -> u64 {
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(report).expect("report")).expect("report JSON");
    let printer = r["nodes"]
        .as_array()
        .and_then(|n| n.iter().find(|n| n["node"] == "printer"))
        .unwrap_or_else(|| panic!("no printer in {r}"));
    let c = printer["report"]["components"]
        .as_array()
        .and_then(|c| c.iter().find(|c| c["name"] == "MessagePrinter"))
        .unwrap_or_else(|| panic!("no MessagePrinter in {r}"));
    let p = c["ports"]
        .as_array()
        .and_then(|p| p.iter().find(|p| p["name"] == "DataIn"))
        .unwrap_or_else(|| panic!("no DataIn in {c}"));
    assert_eq!(p["counters"]["dropped"], 0, "{p}");
    assert_eq!(p["counters"]["malformed"], 0, "{p}");
    p["counters"]["received"].as_u64().unwrap_or(0)
}

fn prerequisites() -> Result<(), String> {
    if rundir::euid() != 0 {
        return Err("not root".into());
    }
    match Command::new("setpriv").arg("--version").output() {
        Ok(o) if o.status.success() => Ok(()),
        _ => Err("setpriv (util-linux) is missing".into()),
    }
}

#[test]
fn root_and_nobody_run_the_same_application_at_once_each_in_a_private_runtime_directory() {
    if let Err(why) = prerequisites() {
        test_kit::prerequisite_missing("two users at once", &why);
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (bin, app) = readable_copy(dir.path());
    // nobody's TMPDIR: short, since iceoryx2's socket paths must fit in 107 bytes.
    let ndir = tempfile::tempdir().unwrap();
    let ntmp = ndir.path().to_owned();
    std::os::unix::fs::chown(&ntmp, Some(NOBODY), Some(NOBODY)).unwrap();
    let nreport = ntmp.join("report.json");
    let rreport = dir.path().join("root-report.json");

    // Root: its default runtime directory, /run/opros/0.
    let mut root_cmd = Command::new(&bin);
    root_cmd
        .env_remove("XDG_RUNTIME_DIR")
        .arg("run")
        .arg(&app)
        .arg("--report")
        .arg(&rreport);
    let mut root = Run::start(root_cmd);
    let root_ns = root.namespace();
    root.wait_for("all 2 nodes running");
    // nobody: no session runtime directory, so $TMPDIR/opros-65534.
    let mut nobody_cmd = as_nobody(&bin, &ntmp);
    nobody_cmd
        .arg("run")
        .arg(&app)
        .arg("--report")
        .arg(&nreport);
    let mut nobody = Run::start(nobody_cmd);
    let nobody_ns = nobody.namespace();
    nobody.wait_for("all 2 nodes running");
    assert_ne!(root_ns, nobody_ns);
    // Both exchange data at the same time.
    nobody.wait_for("MessagePrinter: data    Hello World 2");
    root.wait_for("MessagePrinter: data    Hello World 2");

    assert_private(Path::new("/run/opros/0"), &root_ns, 0);
    assert_private(&ntmp.join("opros-65534"), &nobody_ns, NOBODY);
    // The old shared iceoryx2 root is not used by either.
    for ns in [&root_ns, &nobody_ns] {
        assert!(
            !Path::new("/tmp/iceoryx2")
                .join(format!("opros-{ns}"))
                .exists()
        );
    }

    let (ok, log) = nobody.stop();
    assert!(ok, "nobody's run:\n{log}");
    let (ok, log) = root.stop();
    assert!(ok, "root's run:\n{log}");
    assert!(printer_received(&rreport) > 0);
    assert!(printer_received(&nreport) > 0);
    // Each removed its own files.
    assert!(!Path::new("/run/opros/0/runs").join(&root_ns).exists());
    assert!(!ntmp.join("opros-65534/runs").join(&nobody_ns).exists());
    assert!(
        segments(&root_ns)
            .iter()
            .all(|s| s.0.ends_with(".global_mgmt"))
    );
    assert!(
        segments(&nobody_ns)
            .iter()
            .all(|s| s.0.ends_with(".global_mgmt"))
    );
}

#[test]
fn a_runtime_directory_another_user_created_first_is_refused_with_the_reason() {
    if let Err(why) = prerequisites() {
        test_kit::prerequisite_missing("squatted runtime directory", &why);
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (bin, app) = readable_copy(dir.path());
    // Root squats nobody's /tmp/opros-65534 (here under nobody's TMPDIR), open to all.
    let ntmp = dir.path().join("squat");
    std::fs::create_dir(&ntmp).unwrap();
    std::fs::set_permissions(&ntmp, std::fs::Permissions::from_mode(0o755)).unwrap();
    let squat = ntmp.join("opros-65534");
    std::fs::create_dir(&squat).unwrap();
    std::fs::set_permissions(&squat, std::fs::Permissions::from_mode(0o777)).unwrap();
    let out = as_nobody(&bin, &ntmp)
        .arg("run")
        .arg(&app)
        .args(["--for", "1s"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains(&format!("runtime directory {}", squat.display()))
            && err.contains("is owned by uid 0, not by this user (uid 65534): refused"),
        "{err}"
    );
    // Nothing was written into the squatted directory.
    assert_eq!(std::fs::read_dir(&squat).unwrap().count(), 0);
}

/// The supervisor's control socket admits only its own user with this run's token. nobody's
/// run is asked by root, who can reach any file, so only the peer's uid stops it; then by a
/// process of nobody's own without the token. Each is closed unanswered, said on stderr and
/// counted in the run's report; the engines, which have the token, are not disturbed.
#[test]
fn the_control_socket_refuses_another_user_and_a_connection_without_the_token() {
    use std::io::{Read, Write};
    if let Err(why) = prerequisites() {
        test_kit::prerequisite_missing("control socket admission", &why);
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (bin, app) = readable_copy(dir.path());
    let ndir = tempfile::tempdir().unwrap();
    let ntmp = ndir.path().to_owned();
    std::os::unix::fs::chown(&ntmp, Some(NOBODY), Some(NOBODY)).unwrap();
    let nreport = ntmp.join("report.json");
    let mut cmd = as_nobody(&bin, &ntmp);
    cmd.arg("run").arg(&app).arg("--report").arg(&nreport);
    let mut run = Run::start(cmd);
    let ns = run.namespace();
    run.wait_for("all 2 nodes running");
    let sock = ntmp.join("opros-65534/runs").join(&ns).join("control.sock");

    // Root: past every file permission, refused for its uid, before it may say anything.
    let mut s = std::os::unix::net::UnixStream::connect(&sock)
        .unwrap_or_else(|e| panic!("root reaches {}: {e}", sock.display()));
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let _ = s.write_all(b"auth 00\nhello maker\n");
    let mut answer = Vec::new();
    let _ = s.read_to_end(&mut answer);
    assert!(answer.is_empty(), "root got an answer: {answer:?}");
    run.wait_for(
        "control socket: refused a connection from uid 0 (this process runs as uid 65534)",
    );

    // nobody's own process, with a guessed token.
    let probe = "import socket, sys\n\
                 s = socket.socket(socket.AF_UNIX)\n\
                 s.connect(sys.argv[1])\n\
                 s.sendall(b'auth 0123456789abcdef\\nhello maker\\n')\n\
                 s.settimeout(60)\n\
                 print(len(s.recv(4096)))\n";
    let out = Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups", "--"])
        .args(["/usr/bin/python3", "-c", probe])
        .arg(&sock)
        .env_clear()
        .env("PATH", "/usr/bin:/bin")
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "0", "answered");
    run.wait_for("control socket: refused a connection with a missing or wrong token");

    // The run itself went on and ended normally.
    run.wait_for("MessagePrinter: data    Hello World");
    let (ok, log) = run.stop();
    assert!(ok, "nobody's run:\n{log}");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&nreport).unwrap()).unwrap();
    assert_eq!(
        report["security"]["control_refused"], 2,
        "{}",
        report["security"]
    );
    assert!(printer_received(&nreport) > 0);
}
