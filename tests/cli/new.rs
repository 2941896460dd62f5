//! `opros new`: the generated crate checks, builds and runs.

use std::path::Path;
use std::process::Command;

#[test]
fn a_new_crate_checks_builds_and_runs() {
    let dir = tempfile::tempdir().unwrap();
    let krate = dir.path().join("demo_bot");
    let out = Command::new(env!("CARGO_BIN_EXE_opros"))
        .args(["new", "demo_bot", "--component", "LidarFilter", "--path"])
        .arg(&krate)
        .arg("--platform")
        .arg(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "Cargo.toml",
        "src/main.rs",
        "src/lidar_filter.rs",
        "profiles/LidarFilter.xml",
        "profiles/app.xml",
    ] {
        assert!(krate.join(f).is_file(), "{f} missing");
    }
    // `opros` itself cannot run it: it does not register the new type.
    let check = Command::new(env!("CARGO_BIN_EXE_opros"))
        .arg("check")
        .arg(krate.join("profiles/app.xml"))
        .output()
        .unwrap();
    assert_eq!(check.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&check.stderr).contains(
            "needs Rust component type 'LidarFilter' that this host binary does not register"
        ),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
    // Build it against this checkout, sharing this build's target directory (and so its
    // compiled dependencies).
    let target = Path::new(env!("CARGO_BIN_EXE_opros"))
        .parent()
        .and_then(Path::parent)
        .unwrap();
    let build = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .args(["build", "--quiet", "--offline"])
        .current_dir(&krate)
        .env("CARGO_TARGET_DIR", target)
        .output()
        .unwrap();
    assert!(
        build.status.success(),
        "{}",
        String::from_utf8_lossy(&build.stderr)
    );
    let bin = target.join("debug/demo_bot");
    // Its own binary checks it.
    let check = Command::new(&bin)
        .arg("check")
        .arg(krate.join("profiles/app.xml"))
        .output()
        .unwrap();
    assert!(
        check.status.success(),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
    let report = dir.path().join("r.json");
    let run = Command::new(&bin)
        .arg("run")
        .arg(krate.join("profiles/app.xml"))
        .args(["--for", "1s", "--report"])
        .arg(&report)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(r["nodes"].as_array().unwrap().len(), 2);
    // The generated crate's binary lists its component beside the platform's.
    let list = Command::new(&bin).arg("components").output().unwrap();
    assert!(String::from_utf8_lossy(&list.stdout).contains("LidarFilter"));
}

#[test]
fn new_refuses_bad_names_and_existing_directories() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_opros"))
        .args(["new", "Bad Name", "--path"])
        .arg(dir.path().join("x"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a crate name"));
    std::fs::write(dir.path().join("file"), "x").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_opros"))
        .args(["new", "ok_name", "--path"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not empty"));
}

#[test]
fn new_refuses_names_that_would_not_compile_or_replace_a_registered_type() {
    let dir = tempfile::tempdir().unwrap();
    for (args, said) in [
        (
            vec!["self"],
            "'self' cannot name a crate: it is a Rust keyword",
        ),
        (
            vec!["test"],
            "'test' cannot name a crate: it is the name of a Rust built-in library",
        ),
        (
            vec!["opros"],
            "'opros' cannot name a crate: the new crate depends on a package",
        ),
        (
            vec!["bot", "--component", "Self"],
            "'Self' cannot name a new component type: it is a Rust keyword",
        ),
        (
            vec!["bot", "--component", "Type"],
            "'Type' cannot name a new component type: its module 'type' would be a Rust keyword",
        ),
        (
            vec!["bot", "--component", "MessagePrinter"],
            "'MessagePrinter' cannot name a new component type: a component type of that name is already registered",
        ),
    ] {
        let target = dir.path().join("x");
        let out = Command::new(env!("CARGO_BIN_EXE_opros"))
            .arg("new")
            .args(&args)
            .arg("--path")
            .arg(&target)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains(said), "{args:?}: {stderr}");
        assert!(!target.exists(), "{args:?} wrote {}", target.display());
    }
}
