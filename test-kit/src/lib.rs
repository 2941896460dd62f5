//! The OPRoS platform's test kit: what tests, benchmarks and demos need to stand in for other
//! hosts, cables and robot peers on one machine. No product crate depends on it; it is never
//! published.
//!
//! * [`alloc`]: a counting allocator (allocation-free hot paths).
//! * [`netns`]: two "hosts" on one machine (network namespaces on a veth pair).
//! * [`port_peer`]: the process at the other end of a port connection, and its driver.
//! * [`pty`]: a pseudo-terminal pair standing in for a serial cable.
//! * [`python`]: the Python robot peers.

#![deny(missing_docs)]

pub mod alloc;
pub mod netns;
pub mod port_peer;
pub mod pty;
pub mod python;

/// Whether the tests run under CI (`CI=true`), where a missing prerequisite is a failure.
pub fn ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true")
}

/// A test cannot run here (`why`: the prerequisite it lacks — root, a tool, a peer). Under
/// `CI=true` it panics, so that CI never passes a test it did not run; elsewhere it prints
/// `SKIPPED: <test>: <why>` and the caller returns.
pub fn prerequisite_missing(test: &str, why: &str) {
    assert!(
        !ci(),
        "{test}: CI=true and a prerequisite is missing: {why}"
    );
    println!("SKIPPED: {test}: {why}");
}
