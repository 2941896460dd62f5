//! A connection the profile routes over Zenoh (`<transport>zenoh</transport>`) with both nodes
//! on this host: with the `remote` feature it delivers; a binary built without it refuses the
//! run at startup, naming the connection.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The helloworld with its data connection routed over Zenoh, in `dir`.
fn hello_over_zenoh(dir: &Path) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/examples/hello");
    for f in ["HelloMaker.xml", "MessagePrint.xml", "MessagePrinter.xml"] {
        std::fs::copy(src.join(f), dir.join(f)).unwrap();
    }
    let data = "<target component_name=\"MessagePrinter\" port_name=\"DataIn\"/>";
    let app = std::fs::read_to_string(src.join("hello.xml")).unwrap();
    assert!(app.contains(data), "the sample's data connection changed");
    let app = app.replacen(data, &format!("{data}<transport>zenoh</transport>"), 1);
    let path = dir.join("hello-zenoh.xml");
    std::fs::write(&path, app).unwrap();
    path
}

fn opros() -> Command {
    Command::new(env!("CARGO_BIN_EXE_opros"))
}

#[cfg(feature = "remote")]
#[test]
fn a_connection_routed_over_zenoh_on_one_host_delivers() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    use std::time::Duration;

    let dir = tempfile::tempdir().unwrap();
    let app = hello_over_zenoh(dir.path());
    let mut child = opros()
        .arg("run")
        .arg(&app)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let out = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines() {
            let Ok(l) = line else { return };
            if tx.send(l).is_err() {
                return;
            }
        }
    });
    // Wait for the state (a message over the Zenoh connection), not for a time.
    let mut seen = Vec::new();
    let delivered = loop {
        match rx.recv_timeout(Duration::from_secs(60)) {
            Ok(l) if l.contains("[printer] MessagePrinter: data") => break true,
            Ok(l) => seen.push(l),
            Err(_) => break false,
        }
    };
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .unwrap();
    let status = child.wait().unwrap();
    assert!(delivered, "no data message over Zenoh; stdout: {seen:?}");
    assert!(status.success(), "{status}");
}

#[cfg(not(feature = "remote"))]
#[test]
fn without_the_remote_feature_a_zenoh_connection_fails_at_startup_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let app = hello_over_zenoh(dir.path());
    let out = opros()
        .arg("run")
        .arg(&app)
        .args(["--for", "60s"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the run succeeded: {stderr}");
    assert!(
        stderr.contains(
            "this binary was built without the `remote` feature; connection \
             HelloMaker.DataOut -> MessagePrinter.DataIn needs Zenoh"
        ),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}
