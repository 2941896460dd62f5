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
