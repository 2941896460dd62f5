//! Deterministic Zenoh endpoints for the engines of an application: which address and port each
//! engine listens on, and which engines it connects to. Every host computes the same from the
//! application name, the nodes (with their `host`) and the node pairs that exchange over Zenoh.
//!
//! * **Port** of the node at index `i` (the order of the nodes in the application):
//!   `base + i`, where `base = 17000 + 10 × (fnv1a(application) mod 1000)` unless given. The
//!   range 17000..27010 is below Linux's ephemeral ports (32768 and up); two applications clash
//!   only if their bases fall within 10 of each other (a given base avoids that).
//! * **Listen**: a node whose host is an IP address listens on that address; a node whose host
//!   is a name listens on every address (`0.0.0.0`; a name may resolve to a loopback alias on its
//!   own machine); a node without host (this host) listens on `127.0.0.1`.
//! * **Connect**: for each pair of nodes that exchange over Zenoh, exactly one connects to the
//!   other: the one that can reach the other (a node with a host is reachable from everywhere, a
//!   node without host only from its own machine), and if both can, the one later in the
//!   application. Zenoh retries a connection until the peer answers and again whenever the link
//!   closes, so the order in which hosts start does not matter.
//! * No multicast scouting and no gossip: a session talks to exactly these peers.
//!
//! Plain arithmetic on names and addresses: available without the `remote` feature too (an
//! engine checks its plan with it before it knows whether it needs Zenoh).

use std::collections::BTreeSet;
use std::net::IpAddr;

use crate::common::fnv1a;

/// One engine (node) of the application.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MeshNode {
    /// Node id.
    pub id: String,
    /// Its host (`None`: this host; `localhost`, `127.0.0.1` and `::1` count as none).
    pub host: Option<String>,
}

impl MeshNode {
    /// A node on `host`.
    pub fn new(id: &str, host: Option<&str>) -> MeshNode {
        let host = host
            .filter(|h| !matches!(*h, "" | "localhost" | "127.0.0.1" | "::1"))
            .map(str::to_string);
        MeshNode {
            id: id.to_string(),
            host,
        }
    }
}

/// The endpoints of one engine.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct MeshEndpoints {
    /// Where it listens.
    pub listen: Vec<String>,
    /// Whom it connects to.
    pub connect: Vec<String>,
}

/// The engines of an application and the pairs that exchange over Zenoh.
#[derive(Debug, Clone)]
pub struct Mesh {
    base: u16,
    nodes: Vec<MeshNode>,
    links: BTreeSet<(usize, usize)>,
}

/// The default base port of an application.
pub fn default_base_port(application: &str) -> u16 {
    17000 + 10 * (fnv1a(application.bytes()) % 1000) as u16
}

fn addr(host: &str) -> String {
    match host.parse::<IpAddr>() {
        Ok(IpAddr::V6(a)) => format!("[{a}]"),
        _ => host.to_string(),
    }
}

impl Mesh {
    /// The nodes of `application`, in the application's order; `base` overrides the base port.
    pub fn new(application: &str, nodes: Vec<MeshNode>, base: Option<u16>) -> Mesh {
        Mesh {
            base: base.unwrap_or_else(|| default_base_port(application)),
            nodes,
            links: BTreeSet::new(),
        }
    }

    /// Records that nodes `a` and `b` exchange over Zenoh (unknown ids and `a == b` are ignored).
    pub fn link(&mut self, a: &str, b: &str) {
        let (Some(i), Some(j)) = (self.index(a), self.index(b)) else {
            return;
        };
        if i != j {
            self.links.insert((i.min(j), i.max(j)));
        }
    }

    fn index(&self, id: &str) -> Option<usize> {
        self.nodes.iter().position(|n| n.id == id)
    }

    /// The base port.
    pub fn base_port(&self) -> u16 {
        self.base
    }

    /// The port node `id` listens on.
    pub fn port_of(&self, id: &str) -> Option<u16> {
        self.index(id).map(|i| self.base.wrapping_add(i as u16))
    }

    /// Whether node `id` takes part in any Zenoh exchange.
    pub fn is_linked(&self, id: &str) -> bool {
        self.index(id)
            .is_some_and(|i| self.links.iter().any(|&(a, b)| a == i || b == i))
    }

    fn same_host(&self, i: usize, j: usize) -> bool {
        self.nodes[i].host == self.nodes[j].host
    }

    /// Whether node `j` can be reached from node `i`.
    fn reachable(&self, from: usize, to: usize) -> bool {
        self.nodes[to].host.is_some() || self.same_host(from, to)
    }

    fn endpoint_of(&self, to: usize) -> String {
        let port = self.base.wrapping_add(to as u16);
        match &self.nodes[to].host {
            None => format!("tcp/127.0.0.1:{port}"),
            Some(h) => format!("tcp/{}:{port}", addr(h)),
        }
    }

    /// The endpoints of node `id` (empty when it exchanges nothing over Zenoh).
    pub fn endpoints(&self, id: &str) -> MeshEndpoints {
        let Some(me) = self.index(id) else {
            return MeshEndpoints::default();
        };
        if !self.is_linked(id) {
            return MeshEndpoints::default();
        }
        let port = self.base.wrapping_add(me as u16);
        let listen = match &self.nodes[me].host {
            None => format!("tcp/127.0.0.1:{port}"),
            Some(h) if h.parse::<IpAddr>().is_ok() => format!("tcp/{}:{port}", addr(h)),
            Some(_) => format!("tcp/0.0.0.0:{port}"),
        };
        let mut connect = Vec::new();
        for &(a, b) in &self.links {
            let other = if a == me {
                b
            } else if b == me {
                a
            } else {
                continue;
            };
            let i_reach = self.reachable(me, other);
            let they_reach = self.reachable(other, me);
            let i_connect = match (i_reach, they_reach) {
                (true, false) => true,
                (false, _) => false,
                (true, true) => me > other,
            };
            if i_connect {
                connect.push(self.endpoint_of(other));
            }
        }
        MeshEndpoints {
            listen: vec![listen],
            connect,
        }
    }

    /// Pairs of nodes that exchange over Zenoh but can reach each other in neither direction
    /// (two nodes without host on different machines cannot exist in one profile; this is for
    /// the engine's sanity check).
    pub fn unreachable_pairs(&self) -> Vec<(String, String)> {
        self.links
            .iter()
            .filter(|&&(a, b)| !self.reachable(a, b) && !self.reachable(b, a))
            .map(|&(a, b)| (self.nodes[a].id.clone(), self.nodes[b].id.clone()))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exactly_one_side_connects_and_ports_are_deterministic() {
        let nodes = vec![
            MeshNode::new("base", Some("10.77.0.1")),
            MeshNode::new("arm", Some("10.77.0.2")),
            MeshNode::new("ui", None),
            MeshNode::new("cam", Some("cam-pc")),
        ];
        let mut m = Mesh::new("robot", nodes.clone(), None);
        m.link("base", "arm");
        m.link("ui", "arm");
        m.link("cam", "base");
        let b = m.base_port();
        assert_eq!(b, default_base_port("robot"));
        assert!((17000..27000).contains(&b) && b.is_multiple_of(10));
        assert_eq!(
            m.endpoints("base"),
            MeshEndpoints {
                listen: vec![format!("tcp/10.77.0.1:{b}")],
                connect: vec![],
            }
        );
        // arm is later than base: it connects; ui cannot be reached from arm's host: ui connects.
        assert_eq!(
            m.endpoints("arm").connect,
            vec![format!("tcp/10.77.0.1:{b}")]
        );
        assert_eq!(
            m.endpoints("ui"),
            MeshEndpoints {
                listen: vec![format!("tcp/127.0.0.1:{}", b + 2)],
                connect: vec![format!("tcp/10.77.0.2:{}", b + 1)],
            }
        );
        assert_eq!(
            m.endpoints("cam"),
            MeshEndpoints {
                listen: vec![format!("tcp/0.0.0.0:{}", b + 3)],
                connect: vec![format!("tcp/10.77.0.1:{b}")],
            }
        );
        // The same on every host, whatever the order of the links.
        let mut m2 = Mesh::new("robot", nodes, None);
        m2.link("base", "cam");
        m2.link("arm", "ui");
        m2.link("arm", "base");
        for n in ["base", "arm", "ui", "cam"] {
            assert_eq!(m.endpoints(n), m2.endpoints(n));
        }
        assert!(m.unreachable_pairs().is_empty());
        let m3 = Mesh::new("robot", vec![MeshNode::new("x", None)], Some(7447));
        assert_eq!(m3.endpoints("x"), MeshEndpoints::default());
        assert_eq!(m3.port_of("x"), Some(7447));
    }
}
