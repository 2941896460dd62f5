//! The custom host runs an application of its own components, and the platform's commands.

use std::path::Path;
use std::process::Command;

#[test]
fn the_custom_host_runs_its_own_components_across_two_nodes() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let app = Path::new(env!("CARGO_MANIFEST_DIR")).join("app/blink.xml");
    let out = Command::new(env!("CARGO_BIN_EXE_custom-host"))
        .arg("run")
        .arg(&app)
        .args(["--for", "2s", "--report"])
        .arg(&report)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    let monitor = r["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["node"] == "monitor")
        .unwrap();
    let counter = &monitor["report"]["components"][0];
    assert_eq!(counter["name"], "BlinkCounter");
    // 2 s at a 20 ms toggle: ~50 rising edges.
    let edges = counter["metrics"]["rising_edges"].as_u64().unwrap();
    assert!(edges >= 25, "{edges} rising edges");
}

#[test]
fn the_custom_host_lists_the_platform_components_and_its_own() {
    let out = Command::new(env!("CARGO_BIN_EXE_custom-host"))
        .arg("components")
        .output()
        .unwrap();
    let s = String::from_utf8_lossy(&out.stdout);
    for name in ["Blinker", "BlinkCounter", "HelloMaker", "RobotProcessor"] {
        assert!(s.contains(name), "{name} missing from\n{s}");
    }
}
