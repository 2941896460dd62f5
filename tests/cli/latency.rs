//! `opros latency`.

use std::process::Command;

#[test]
fn latency_json_reports_every_core_and_the_overall_figures() {
    let out = Command::new(env!("CARGO_BIN_EXE_opros"))
        .args([
            "latency",
            "--interval",
            "1000",
            "--duration",
            "1s",
            "--priority",
            "80",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let cores = v["cores"].as_array().unwrap();
    assert_eq!(cores.len(), rt_executor::os::allowed_cores().len());
    for c in cores.iter().chain(std::iter::once(&v["overall"])) {
        for k in ["min_us", "avg_us", "p99_us", "p999_us", "max_us"] {
            assert!(c[k].as_f64().is_some(), "{k} missing in {c}");
        }
        assert!(c["min_us"].as_f64() <= c["max_us"].as_f64());
        assert!(c["cycles"].as_u64().unwrap() > 0);
    }
    // Each per-core executor ran on the core it names.
    for (c, core) in cores.iter().zip(rt_executor::os::allowed_cores()) {
        assert_eq!(c["core"].as_u64(), Some(core as u64));
    }
    assert!(v["requested_policy"].as_str().is_some());
}

#[test]
fn latency_rejects_a_zero_interval() {
    let out = Command::new(env!("CARGO_BIN_EXE_opros"))
        .args(["latency", "--interval", "0", "--duration", "1s"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--interval"));
}

/// As an ordinary user without rtprio or memlock, the run goes on as SCHED_OTHER, warns once per
/// denial naming how to grant it, and reports what it obtained.
#[test]
fn without_privileges_the_run_goes_on_and_says_what_was_denied() {
    let setpriv = std::path::Path::new("/usr/bin/setpriv");
    // The effective uid, from /proc: dropping to another user needs root.
    let is_root = std::fs::read_to_string("/proc/self/status")
        .map(|s| {
            s.lines()
                .any(|l| l.starts_with("Uid:") && l.split_whitespace().nth(2) == Some("0"))
        })
        .unwrap_or(false);
    if !is_root || !setpriv.exists() {
        test_kit::prerequisite_missing(
            "opros latency without privileges",
            "needs root and /usr/bin/setpriv to run as an unprivileged user",
        );
        return;
    }
    let out = Command::new(setpriv)
        .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(env!("CARGO_BIN_EXE_opros"))
        .args([
            "latency",
            "--interval",
            "1000",
            "--duration",
            "1s",
            "--priority",
            "80",
            "--json",
        ])
        .env("OPROS_LOG", "warn")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["overall"]["policy"], "SCHED_OTHER");
    assert_eq!(v["requested_policy"], "SCHED_FIFO");
    let warnings: Vec<&str> = v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_str().unwrap())
        .collect();
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("SCHED_FIFO priority 80 denied") && w.contains("rtprio")),
        "{warnings:?}"
    );
    // One warning per kind of denial on stderr, however many executors were refused.
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        stderr.matches("SCHED_FIFO priority 80 denied").count(),
        1,
        "{stderr}"
    );
    assert!(
        v["cores"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["cycles"].as_u64().unwrap() > 0)
    );
}

#[test]
fn latency_spins_before_release_and_reports_the_cost_or_refuses_more_than_half() {
    let out = Command::new(env!("CARGO_BIN_EXE_opros"))
        .args([
            "latency",
            "--interval",
            "1000",
            "--spin-us",
            "501",
            "--for",
            "1s",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--spin-us 501 exceeds half the interval"),
        "{err}"
    );

    let out = Command::new(env!("CARGO_BIN_EXE_opros"))
        .args([
            "latency",
            "--interval",
            "1000",
            "--spin-us",
            "200",
            "--for",
            "1s",
        ])
        .args(["--priority", "80", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["spin_us"], 200);
    for c in v["cores"].as_array().unwrap() {
        let share = c["spin_cpu_share"].as_f64().unwrap();
        assert!(share > 0.0 && share <= 0.5, "{c}");
    }
}
