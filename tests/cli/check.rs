//! `opros check`.

use std::path::Path;
use std::process::Command;

fn opros() -> Command {
    Command::new(env!("CARGO_BIN_EXE_opros"))
}

fn repo(p: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(p)
        .to_string_lossy()
        .into_owned()
}

#[test]
fn check_of_the_hello_demo_prints_the_plan_and_exits_0() {
    let out = opros()
        .args(["check", &repo("profiles/examples/hello/hello.xml")])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("2 components on 2 nodes"), "{stdout}");
    assert!(
        stdout.contains("HelloMaker.DataOut -> MessagePrinter.DataIn"),
        "{stdout}"
    );
    assert!(
        stdout.contains("ok: application profile checked, 0 warnings"),
        "{stdout}"
    );
}

/// The sample's profiles load (with their warts reported); it uses a struct port type,
/// `UserDataType`, that the `opros` binary does not register, so that `opros run` with it
/// would refuse the application: `check` says so, for each port, and exits 1.
#[test]
fn check_of_the_original_opros_sample_reports_its_warts_and_its_unregistered_type() {
    let out = opros()
        .args([
            "check",
            &repo("profiles/tests/data/opros-samples/helloworld/hello.xml"),
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("hello.xml:31:63: warning"), "{stderr}");
    assert!(
        stderr.contains("HelloMaker.xml:31:2: warning: <data_port> 'UserDataOut'"),
        "{stderr}"
    );
    let errors: Vec<&str> = stderr.lines().filter(|l| l.contains(": error: ")).collect();
    assert_eq!(errors.len(), 2, "{stderr}");
    for (file, port) in [
        ("HelloMaker.xml:31:2", "'HelloMaker' port 'UserDataOut'"),
        (
            "MessagePrinter.xml:34:2",
            "'MessagePrinter' port 'UserDataIn'",
        ),
    ] {
        assert!(
            errors.iter().any(|e| e.contains(file)
                && e.contains(port)
                && e.contains("needs Rust type 'UserDataType'")),
            "{stderr}"
        );
    }
}

#[test]
fn check_of_a_broken_profile_names_file_line_column_and_exits_1() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("broken.xml");
    std::fs::write(
        &f,
        "<component_profile>\n  <name>X</name>\n  <execution_semantics>\n    <type>periodic</type>\n    <period>0</period>\n  </execution_semantics>\n</component_profile>\n",
    )
    .unwrap();
    let out = opros().arg("check").arg(&f).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("broken.xml:5:"), "{stderr}");
    assert!(stderr.contains("period"), "{stderr}");
}

#[test]
fn check_json_gives_the_plan() {
    let out = opros()
        .args([
            "check",
            "--json",
            &repo("profiles/examples/hello/hello.xml"),
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["components"].as_array().unwrap().len(), 2);
    assert_eq!(v["connections"].as_array().unwrap().len(), 3);
}
