//! SocketCAN for real: `socketcan-selftest` in the PREEMPT_RT guest (opt-in, it boots a VM).

use std::process::Command;

use crate::repo_root;

#[test]
fn rt_guest_runs_the_cia402_base_over_socketcan_on_preempt_rt() {
    if std::env::var_os("OPROS_RT_GUEST").is_none_or(|v| v != "1") {
        println!(
            "SKIPPED: set OPROS_RT_GUEST=1 to boot the PREEMPT_RT guest with vcan \
             (scripts/rt-guest.sh: qemu, Debian's RT kernel; about 20 s once cached)"
        );
        return;
    }
    let out = Command::new(repo_root().join("scripts/rt-guest.sh"))
        .arg("--binary")
        .arg(env!("CARGO_BIN_EXE_socketcan-selftest"))
        .output()
        .expect("run scripts/rt-guest.sh");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let selftest: Vec<&str> = stdout
        .lines()
        .filter_map(|l| l.find("SELFTEST ").map(|i| &l[i..]))
        .collect();
    for l in &selftest {
        println!("{l}");
    }
    assert!(
        out.status.success(),
        "rt-guest.sh: {}\n{stdout}\n{stderr}",
        out.status
    );
    let has = |p: &str| selftest.iter().any(|l| l.starts_with(p));
    assert!(
        has("SELFTEST kernel: ok: uname -v: #1 SMP PREEMPT_RT"),
        "{stdout}"
    );
    assert!(has("SELFTEST vcan: ok"), "{stdout}");
    assert!(has("SELFTEST cia402-socketcan: ok: enabled"), "{stdout}");
    assert!(has("SELFTEST cyclictest: ok"), "{stdout}");
    assert!(has("SELFTEST done: 0 failed"), "{stdout}");
    assert!(stdout.contains("OPROS-RT-GUEST-EXIT=0"), "{stdout}");
}
