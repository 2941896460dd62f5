//! The two "hosts" of the remote rows: two network namespaces joined by a veth pair, each with
//! its loopback up. The senders' supervisor runs in one, the receivers' in the other, and their
//! engines talk over Zenoh (TCP over the veth pair), as two machines on one link would.

use std::process::Command;

/// Address of the senders' namespace.
pub const SENDER_HOST: &str = "10.78.0.1";
/// Address of the receivers' namespace.
pub const RECEIVER_HOST: &str = "10.78.0.2";

/// The pair of namespaces; deleted (with the veth pair) when dropped.
#[derive(Debug)]
pub struct NetPair {
    /// Namespace of the senders.
    pub senders: String,
    /// Namespace of the receivers.
    pub receivers: String,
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
    /// Creates the namespaces (needs `CAP_SYS_ADMIN` and `CAP_NET_ADMIN`: root).
    pub fn create() -> Result<NetPair, String> {
        let tag = std::process::id() % 1_000_000;
        let pair = NetPair {
            senders: format!("lt{tag}s"),
            receivers: format!("lt{tag}r"),
        };
        let (vs, vr) = (format!("lt{tag}vs"), format!("lt{tag}vr"));
        ip(&["netns", "add", &pair.senders])?;
        ip(&["netns", "add", &pair.receivers])?;
        ip(&["link", "add", &vs, "type", "veth", "peer", "name", &vr])?;
        let set = |dev: &str, ns: &str, addr: &str| -> Result<(), String> {
            ip(&["link", "set", dev, "netns", ns])?;
            ip(&["-n", ns, "addr", "add", &format!("{addr}/24"), "dev", dev])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])
        };
        if let Err(e) = set(&vs, &pair.senders, SENDER_HOST) {
            let _ = ip(&["link", "del", &vs]);
            return Err(e);
        }
        set(&vr, &pair.receivers, RECEIVER_HOST)?;
        Ok(pair)
    }

    /// `ip netns exec <ns>` of the senders or of the receivers, ready for the program and its
    /// arguments.
    pub fn exec(&self, senders: bool) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec"]).arg(if senders {
            &self.senders
        } else {
            &self.receivers
        });
        c
    }
}

impl Drop for NetPair {
    fn drop(&mut self) {
        // Deleting a namespace deletes the veth end inside it, and with it its peer.
        let _ = ip(&["netns", "del", &self.senders]);
        let _ = ip(&["netns", "del", &self.receivers]);
    }
}
