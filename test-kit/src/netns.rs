//! Two "hosts" on one machine: two network namespaces joined by a veth pair, each with its
//! loopback up, for running a multi-host application (`<node host="..">`, Zenoh between the
//! engines) without a second machine. Used by the two-host tests of `opros` and `shm-ports`, by
//! the remote rows of the latency benchmark and by the `remote_pingpong` example. Needs
//! `CAP_SYS_ADMIN` and `CAP_NET_ADMIN` (root) and `ip` (iproute2).
//!
//! A test that cannot make the pair (not root, no iproute2) is skipped with a line
//! `SKIPPED: ...`, except under `CI=true`, where it fails: CI must run it
//! ([`NetPair::for_test`]).

use std::process::Command;
use std::sync::atomic::{AtomicU64, Ordering};

/// A pair of network namespaces `a` and `b`; deleted (with the veth pair) when dropped, also
/// when the code that made it fails.
#[derive(Debug)]
pub struct NetPair {
    /// Name of the first namespace.
    pub a: String,
    /// Name of the second namespace.
    pub b: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("cannot run `ip {}`: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`ip {}` failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

impl NetPair {
    /// Creates namespaces named from `tag` (a short prefix; the process id and a counter make
    /// the names unique), with `addr_a` and `addr_b` (`/24`) on the two ends of a veth pair.
    pub fn create(tag: &str, addr_a: &str, addr_b: &str) -> Result<NetPair, String> {
        static N: AtomicU64 = AtomicU64::new(0);
        let id = format!(
            "{tag}{}{}",
            std::process::id() % 100_000,
            N.fetch_add(1, Ordering::Relaxed)
        );
        ip(&["netns", "add", &format!("{id}a")])?;
        // From here on, Drop deletes whatever was made.
        let pair = NetPair {
            a: format!("{id}a"),
            b: format!("{id}b"),
        };
        ip(&["netns", "add", &pair.b])?;
        let (va, vb) = (format!("{id}va"), format!("{id}vb"));
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])?;
        let set = |dev: &str, ns: &str, addr: &str| -> Result<(), String> {
            ip(&["link", "set", dev, "netns", ns])?;
            ip(&["-n", ns, "addr", "add", &format!("{addr}/24"), "dev", dev])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])
        };
        if let Err(e) = set(&va, &pair.a, addr_a) {
            let _ = ip(&["link", "del", &va]);
            return Err(e);
        }
        set(&vb, &pair.b, addr_b)?;
        Ok(pair)
    }

    /// The pair for the test `test`, or `None` after printing `SKIPPED: <test>: ...` when it
    /// cannot be made here.
    ///
    /// # Panics
    ///
    /// When it cannot be made and the environment variable `CI` is `true`: a missing
    /// prerequisite fails the test in CI instead of passing as skipped.
    pub fn for_test(test: &str, tag: &str, addr_a: &str, addr_b: &str) -> Option<NetPair> {
        match NetPair::create(tag, addr_a, addr_b) {
            Ok(p) => Some(p),
            Err(e) => {
                let why = format!("network namespaces are not available here ({e})");
                if std::env::var("CI").is_ok_and(|v| v == "true") {
                    panic!("{test}: {why}; CI=true: the test must run");
                }
                println!("SKIPPED: {test}: {why}");
                None
            }
        }
    }

    /// `ip netns exec <a or b>`, ready for the program and its arguments.
    pub fn exec(&self, in_a: bool) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec"])
            .arg(if in_a { &self.a } else { &self.b });
        c
    }
}

impl Drop for NetPair {
    fn drop(&mut self) {
        // Deleting a namespace deletes the veth end inside it, and with it its peer.
        let _ = ip(&["netns", "del", &self.a]);
        let _ = ip(&["netns", "del", &self.b]);
    }
}
