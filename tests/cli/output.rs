//! What a user reads: the run report names its schema version and the opros version; output to
//! a file or pipe has no ANSI colours and no Debug formatting; `RUST_LOG` sets what is logged.

use std::path::Path;
use std::process::Command;

fn hello() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("profiles/examples/hello/hello.xml")
        .display()
        .to_string()
}

/// Runs the helloworld for a moment with `log` as `RUST_LOG` (none: unset); its standard error
/// (a pipe) and its report.
fn run_hello(log: Option<&str>) -> (String, serde_json::Value) {
    let dir = tempfile::tempdir().expect("temporary directory");
    let report = dir.path().join("r.json");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_opros"));
    cmd.args(["run", &hello(), "--for", "200ms", "--report"])
        .arg(&report)
        .env_remove("RUST_LOG")
        .env_remove("OPROS_LOG");
    if let Some(l) = log {
        cmd.env("RUST_LOG", l);
    }
    let out = cmd.output().expect("opros run");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{err}");
    let r = serde_json::from_slice(&std::fs::read(&report).expect("report")).expect("JSON");
    (err, r)
}

#[test]
fn the_report_names_its_schema_and_the_opros_version() {
    let (_, r) = run_hello(None);
    assert_eq!(r["schema_version"], 2, "{r}");
    assert_eq!(r["opros_version"], env!("CARGO_PKG_VERSION"), "{r}");
}

#[test]
fn output_to_a_pipe_has_no_colours_no_debug_formatting_and_follows_rust_log() {
    let (quiet, _) = run_hello(None);
    let (info, _) = run_hello(Some("info"));
    for err in [&quiet, &info] {
        assert!(!err.contains('\u{1b}'), "ANSI escape in:\n{err}");
        for debug in ["Some(", "None)", "[\"", "(Starting)", "(Ready)"] {
            assert!(!err.contains(debug), "'{debug}' in:\n{err}");
        }
    }
    let ready = "node printer: components initialised, ready to start";
    assert!(info.contains(ready) && info.contains("INFO"), "{info}");
    assert!(!quiet.contains(ready), "{quiet}");
    // Every engine logs the same warnings about the host (if it has any): printed once.
    let warned: Vec<&str> = quiet
        .lines()
        .filter_map(|l| l.split_once(" WARN ").map(|(_, w)| w))
        .collect();
    for w in &warned {
        assert_eq!(warned.iter().filter(|x| *x == w).count(), 1, "{quiet}");
    }
    let (off, _) = run_hello(Some("off"));
    assert!(!off.contains(" WARN ") && !off.contains("INFO"), "{off}");
}
