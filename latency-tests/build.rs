//! Records the commit this binary is built from (`LATENCY_TESTS_COMMIT`), for the results'
//! header.

use std::process::Command;

fn main() {
    let out = Command::new("git")
        .args(["describe", "--always", "--dirty", "--abbrev=12"])
        .output();
    let commit = match out {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).trim().to_string(),
        _ => "unknown".to_string(),
    };
    println!("cargo:rustc-env=LATENCY_TESTS_COMMIT={commit}");
    // Rebuild when HEAD or the index moves (a commit, a checkout, a staged change).
    for p in ["HEAD", "index"] {
        if let Ok(o) = Command::new("git")
            .args(["rev-parse", "--git-path", p])
            .output()
        {
            let path = String::from_utf8_lossy(&o.stdout).trim().to_string();
            if !path.is_empty() {
                println!("cargo:rerun-if-changed={path}");
            }
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
