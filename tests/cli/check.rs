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

/// The helloworld with both components pinned to core 0 and the given budgets (ms), the maker
/// at the printer's period and priority (30 ms, 51).
fn pinned_hello(dir: &Path, maker_budget: &str, printer_budget: &str) -> std::path::PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/examples/hello");
    std::fs::copy(src.join("MessagePrint.xml"), dir.join("MessagePrint.xml")).unwrap();
    std::fs::copy(src.join("hello.xml"), dir.join("hello.xml")).unwrap();
    for (f, extra) in [
        (
            "HelloMaker.xml",
            format!("<core>0</core><budget>{maker_budget}</budget>"),
        ),
        (
            "MessagePrinter.xml",
            format!("<core>0</core><budget>{printer_budget}</budget>"),
        ),
    ] {
        let text = std::fs::read_to_string(src.join(f)).unwrap();
        assert!(text.contains("</execution_semantics>"), "{f} changed");
        let text = text
            .replace("<period>200</period>", "<period>30</period>")
            .replace("<priority>50</priority>", "<priority>51</priority>")
            .replacen(
                "</execution_semantics>",
                &format!("{extra}</execution_semantics>"),
                1,
            );
        std::fs::write(dir.join(f), text).unwrap();
    }
    dir.join("hello.xml")
}

#[test]
fn an_unschedulable_plan_fails_check_and_run_refuses_it_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    // 20 + 15 ms every 30 ms on one core, at one priority: the response time is 35 ms.
    let app = pinned_hello(dir.path(), "20", "15");
    let app = app.to_str().unwrap();
    let out = opros().args(["check", app]).output().unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(!out.status.success(), "{stdout}");
    assert!(
        stdout.contains("core 0: realtime utilisation 116.7 %"),
        "{stdout}"
    );
    assert!(stdout.contains("NOT SCHEDULABLE"), "{stdout}");
    assert!(stderr.contains("is not schedulable"), "{stderr}");
    // The error names the profile, line and column of each member.
    assert!(
        stderr
            .lines()
            .any(|l| l.contains("HelloMaker.xml:2:1: error") && l.contains("not schedulable")),
        "{stderr}"
    );
    // run says the same and starts nothing.
    let out = opros().args(["run", app, "--for", "1s"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("is not schedulable"), "{stderr}");
    assert!(!stderr.contains("spawned"), "{stderr}");
    // --force runs it, with the verdict as a warning.
    let report = dir.path().join("r.json");
    let out = opros()
        .args(["run", app, "--for", "1s", "--force", "--report"])
        .arg(&report)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning") && stderr.contains("not schedulable"),
        "{stderr}"
    );

    // 1 ms each: schedulable, each responds within 2 ms.
    let ok = tempfile::tempdir().unwrap();
    let app = pinned_hello(ok.path(), "1", "1");
    let out = opros()
        .args(["check", app.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(
        stdout.contains("worst response 2.000 ms, deadline 30.000 ms: ok"),
        "{stdout}"
    );
    // With the execution times the forced run measured instead of the budgets.
    let out = opros()
        .args(["check", app.to_str().unwrap(), "--wcet-from"])
        .arg(&report)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("execution times measured in"), "{stdout}");
    assert!(stdout.contains("(measured)"), "{stdout}");
    // A file that is not a report is refused with its name.
    let out = opros()
        .args([
            "check",
            app.to_str().unwrap(),
            "--wcet-from",
            app.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--wcet-from"));
}
