//! The cells of the paper's Table 1, the paper's figures, and the runs that measure them.

use serde::{Deserialize, Serialize};

/// M and N of the paper's 1:M, N:1 and N:M topologies.
pub const FAN: usize = 10;

/// Port kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// Data ports.
    Data,
    /// Event ports.
    Event,
    /// Service ports.
    Service,
}

impl Kind {
    /// Every kind, in table order.
    pub const ALL: [Kind; 3] = [Kind::Data, Kind::Event, Kind::Service];

    /// Name as in the table.
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Data => "data",
            Kind::Event => "event",
            Kind::Service => "service",
        }
    }

    fn index(self) -> usize {
        match self {
            Kind::Data => 0,
            Kind::Event => 1,
            Kind::Service => 2,
        }
    }
}

/// Who talks to whom.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
pub enum Topology {
    /// One sender, one receiver.
    #[serde(rename = "1:1")]
    OneToOne,
    /// One sender, M receivers.
    #[serde(rename = "1:M")]
    OneToMany,
    /// N senders, one receiver.
    #[serde(rename = "N:1")]
    ManyToOne,
    /// N senders, M receivers.
    #[serde(rename = "N:M")]
    ManyToMany,
}

impl Topology {
    /// Every topology, in table order.
    pub const ALL: [Topology; 4] = [
        Topology::OneToOne,
        Topology::OneToMany,
        Topology::ManyToOne,
        Topology::ManyToMany,
    ];

    /// Name as in the table.
    pub fn as_str(self) -> &'static str {
        match self {
            Topology::OneToOne => "1:1",
            Topology::OneToMany => "1:M",
            Topology::ManyToOne => "N:1",
            Topology::ManyToMany => "N:M",
        }
    }

    /// A name usable in file names.
    pub fn slug(self) -> &'static str {
        match self {
            Topology::OneToOne => "1to1",
            Topology::OneToMany => "1toM",
            Topology::ManyToOne => "Nto1",
            Topology::ManyToMany => "NtoM",
        }
    }

    /// Number of senders.
    pub fn senders(self) -> usize {
        match self {
            Topology::OneToOne | Topology::OneToMany => 1,
            Topology::ManyToOne | Topology::ManyToMany => FAN,
        }
    }

    /// Number of receivers.
    pub fn receivers(self) -> usize {
        match self {
            Topology::OneToOne | Topology::ManyToOne => 1,
            Topology::OneToMany | Topology::ManyToMany => FAN,
        }
    }

    fn index(self) -> usize {
        match self {
            Topology::OneToOne => 0,
            Topology::OneToMany => 1,
            Topology::ManyToOne => 2,
            Topology::ManyToMany => 3,
        }
    }
}

/// Where the peers run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum Placement {
    /// Both ends in one engine process (one node): the plan routes the connections `local`,
    /// the engine's in-process ports. What the paper measured as "local".
    #[serde(rename = "same-engine")]
    SameEngine,
    /// Same host, the senders and the receivers in two engine processes (two nodes), iceoryx2
    /// between them. (`local` in the results of earlier versions.)
    #[serde(rename = "same-host", alias = "local")]
    SameHost,
    /// Other hosts (Zenoh between network namespaces), plain TCP (`--insecure`).
    Remote,
    /// The same remote cells over TLS with mutual authentication and access control (`--certs`,
    /// the certificates made by `opros certs` for the two hosts): what security costs.
    #[serde(rename = "remote-tls")]
    RemoteTls,
}

impl Placement {
    /// Name as in the table.
    pub fn as_str(self) -> &'static str {
        match self {
            Placement::SameEngine => "same-engine",
            Placement::SameHost => "same-host",
            Placement::Remote => "remote",
            Placement::RemoteTls => "remote-tls",
        }
    }

    /// Between two hosts (network namespaces), over Zenoh.
    pub fn is_remote(self) -> bool {
        matches!(self, Placement::Remote | Placement::RemoteTls)
    }

    /// Whether the paper's figure of the cell is compared with this placement's: the
    /// same-engine cells (the paper's "local" ran both components in one engine process) and
    /// the remote ones. A same-host cell (two processes, through shared memory) is compared
    /// with its raw iceoryx2 baseline and with its same-engine twin, not with the paper.
    pub fn has_paper(self) -> bool {
        !matches!(self, Placement::SameHost)
    }
}

/// Payload size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
pub enum Payload {
    /// One int.
    #[serde(rename = "int")]
    Int,
    /// One million ints.
    #[serde(rename = "1M")]
    Million,
}

impl Payload {
    /// Name as in the table.
    pub fn as_str(self) -> &'static str {
        match self {
            Payload::Int => "int",
            Payload::Million => "1M",
        }
    }
}

/// How a receiver waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Receiver {
    /// An aperiodic `SCHED_FIFO` component polling its input in `on_execute`.
    Spin,
    /// A passive component (or `on_event`/`on_request`), run by the engine's port service
    /// thread when the port's notification wakes it.
    Woken,
}

impl Receiver {
    /// Name as in the table.
    pub fn as_str(self) -> &'static str {
        match self {
            Receiver::Spin => "spin",
            Receiver::Woken => "woken",
        }
    }
}

/// How a million ints are sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fill {
    /// Written in place in a loaned buffer.
    ZeroCopy,
    /// Copied in from a user `Vec`.
    CopyIn,
}

impl Fill {
    /// Name as in the table.
    pub fn as_str(self) -> &'static str {
        match self {
            Fill::ZeroCopy => "zero-copy",
            Fill::CopyIn => "copy-in",
        }
    }
}

/// What a service cell measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ServiceLeg {
    /// Call → the provider holds the request (`on_request`).
    Request,
    /// Call → the caller holds the response.
    RoundTrip,
}

impl ServiceLeg {
    /// Name as in the table.
    pub fn as_str(self) -> &'static str {
        match self {
            ServiceLeg::Request => "request",
            ServiceLeg::RoundTrip => "round-trip",
        }
    }
}

/// Why the paper (and we) have no service 1:M and N:M.
pub const SERVICE_NA: &str = "a required service port is connected to exactly one provided port \
                              (OPRoS; checked by the profile loader), so one call cannot reach M \
                              providers";

/// How the same-engine rows are measured.
pub const SAME_ENGINE_METHOD: &str = "senders and receivers are components of one node (one \
                                      engine process): the plan routes their connections \
                                      `local`, to the engine's in-process ports (no iceoryx2, no \
                                      system call in steady state); a woken receiver's on_event, \
                                      on_request or passive cycle runs on the sender's thread \
                                      inside its send or call, as in the OPRoS engine; the \
                                      paper's local figures (two components in one engine) are \
                                      compared with these cells";

/// How the same-host rows are measured.
pub const SAME_HOST_METHOD: &str = "the senders' node and the receivers' node are two engine \
                                    processes on this host, connected through iceoryx2 (shared \
                                    memory; a woken receiver runs on the receivers engine's port \
                                    service thread); compared with the raw iceoryx2 baseline of \
                                    the same run, not with the paper (whose local figures were \
                                    measured inside one engine)";

/// How the remote rows are measured.
pub const REMOTE_METHOD: &str = "senders and receivers run under two supervisors in two network \
                                 namespaces joined by a veth pair (10.78.0.1, 10.78.0.2), their \
                                 engines connected over Zenoh (TCP); receivers are woken (the \
                                 engine's Zenoh port thread), a million ints are copied in (every \
                                 remote send copies the bytes into Zenoh's buffers)";

/// The paper's figure (ms) of a cell, `None` where the paper says NA and for the same-host
/// placement (see [`Placement::has_paper`]).
pub fn paper_ms(
    kind: Kind,
    topology: Topology,
    placement: Placement,
    payload: Payload,
) -> Option<f64> {
    // [payload][placement][topology][kind]; NaN = NA.
    const NA: f64 = f64::NAN;
    const T: [[[[f64; 3]; 4]; 2]; 2] = [
        [
            // one int, local
            [
                [0.023, 0.01, 0.002],
                [0.034, 0.036, NA],
                [0.015, 0.014, 0.002],
                [0.053, 0.032, NA],
            ],
            // one int, remote
            [
                [2.444, 2.985, 16.762],
                [3.345, 1.336, NA],
                [1.937, 0.692, 401.207],
                [2.799, 5.332, NA],
            ],
        ],
        [
            // one million ints, local
            [
                [13.387, 8.3, 16.999],
                [47.194, 89.849, NA],
                [70.43, 40.068, 132.144],
                [343.714, 630.744, NA],
            ],
            // one million ints, remote
            [
                [231.283, 114.938, 232.413],
                [752.07, 651.35, NA],
                [859.756, 880.369, 1163.663],
                [6955.456, 6562.688, NA],
            ],
        ],
    ];
    let p = match payload {
        Payload::Int => 0,
        Payload::Million => 1,
    };
    let l = match placement {
        Placement::SameEngine => 0,
        Placement::SameHost => return None,
        Placement::Remote | Placement::RemoteTls => 1,
    };
    let v = T[p][l][topology.index()][kind.index()];
    (!v.is_nan()).then_some(v)
}

/// The paper's copy benchmark: copying one million ints into another vector (ms).
pub const PAPER_COPY_MS: f64 = 7.61;

/// One engine run: an application profile of senders and receivers in separate processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RunSpec {
    /// Port kind.
    pub kind: Kind,
    /// Topology.
    pub topology: Topology,
    /// Payload.
    pub payload: Payload,
    /// How receivers wait.
    pub receiver: Receiver,
    /// How a million ints are sent (`None` for one int).
    pub fill: Option<Fill>,
    /// Same host or two network namespaces.
    pub placement: Placement,
}

impl RunSpec {
    /// A unique name (file names, application name).
    pub fn id(&self) -> String {
        let mut s = format!(
            "{}-{}-{}",
            self.kind.as_str(),
            self.topology.slug(),
            self.payload.as_str()
        );
        if let Some(f) = self.fill {
            s.push('-');
            s.push_str(f.as_str());
        }
        s.push('-');
        s.push_str(self.receiver.as_str());
        match self.placement {
            Placement::SameHost => {}
            Placement::SameEngine => s.push_str("-same-engine"),
            Placement::Remote => s.push_str("-remote"),
            Placement::RemoteTls => s.push_str("-remote-tls"),
        }
        s
    }

    /// The sender period (the same for both local placements). Local: 1 ms for one int; for a million ints (filled and read in full)
    /// 2 ms for 1:1, 20 ms for 1:M and N:1 (40 MB read per round), 200 ms for N:M (400 MB). Remote (TCP, where a round of a
    /// million ints moves 4 to 40 MB through the network stack): one int 1 ms (a call 5 ms with
    /// one caller and 20 ms with ten: its answer must be in within 4/5 of the cycle, and the ten
    /// calls of a round are served one after the other); a million 50 ms with one sender and
    /// 250 ms with ten. (Longer remote periods for data and events would measure the VM's
    /// wake-up of idle threads: at 5 ms the one-way p50 of a remote 1:1 data port was twice
    /// that at 1 ms.)
    pub fn period(&self) -> std::time::Duration {
        use std::time::Duration;
        let one = self.topology.senders() == 1;
        // TLS runs keep the plain TCP run's period: the two are compared cell by cell.
        match (self.placement.is_remote(), self.payload, one) {
            (false, Payload::Int, _) => Duration::from_millis(1),
            // Every receiver reads all 4 MB of every message: a round of 1:M or N:1 reads 40 MB
            // on one core, N:M 400 MB.
            (false, Payload::Million, _) => match self.topology {
                Topology::OneToOne => Duration::from_millis(2),
                Topology::OneToMany | Topology::ManyToOne => Duration::from_millis(20),
                Topology::ManyToMany => Duration::from_millis(200),
            },
            (true, Payload::Int, true) if self.kind == Kind::Service => Duration::from_millis(5),
            (true, Payload::Int, false) if self.kind == Kind::Service => Duration::from_millis(20),
            (true, Payload::Int, _) => Duration::from_millis(1),
            (true, Payload::Million, true) => Duration::from_millis(50),
            (true, Payload::Million, false) => Duration::from_millis(250),
        }
    }

    /// The cells this run fills.
    pub fn cells(&self) -> Vec<CellKey> {
        let base = CellKey {
            kind: self.kind,
            topology: self.topology,
            placement: self.placement,
            payload: self.payload,
            variant: None,
        };
        match self.kind {
            Kind::Service => vec![
                CellKey {
                    variant: Some(ServiceLeg::Request.as_str().to_string()),
                    ..base.clone()
                },
                CellKey {
                    variant: Some(ServiceLeg::RoundTrip.as_str().to_string()),
                    ..base
                },
            ],
            Kind::Data | Kind::Event => {
                let variant = match (self.payload, self.fill) {
                    (Payload::Million, Some(f)) => Some(f.as_str().to_string()),
                    _ if self.kind == Kind::Data => Some(self.receiver.as_str().to_string()),
                    _ => None,
                };
                vec![CellKey { variant, ..base }]
            }
        }
    }
}

/// Identifies a cell of the table.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
pub struct CellKey {
    /// Port kind.
    pub kind: Kind,
    /// Topology.
    pub topology: Topology,
    /// Placement.
    pub placement: Placement,
    /// Payload.
    pub payload: Payload,
    /// Variant where a cell has several.
    pub variant: Option<String>,
}

impl CellKey {
    /// `kind topology placement payload [variant]`.
    pub fn label(&self) -> String {
        let mut s = format!(
            "{} {} {} {}",
            self.kind.as_str(),
            self.topology.as_str(),
            self.placement.as_str(),
            self.payload.as_str()
        );
        if let Some(v) = &self.variant {
            s.push(' ');
            s.push_str(v);
        }
        s
    }
}

/// Every engine run of the local rows, in table order: the same-engine runs, then the
/// same-host ones.
pub fn local_runs() -> Vec<RunSpec> {
    let mut runs = local_runs_at(Placement::SameEngine);
    runs.extend(local_runs_at(Placement::SameHost));
    runs
}

/// Every engine run of the local rows of one placement (same-engine or same-host): the same
/// cells, variants and periods.
pub fn local_runs_at(placement: Placement) -> Vec<RunSpec> {
    let mut runs = Vec::new();
    for kind in Kind::ALL {
        for payload in [Payload::Int, Payload::Million] {
            for topology in Topology::ALL {
                if kind == Kind::Service && topology.receivers() > 1 {
                    continue;
                }
                let variants: Vec<(Receiver, Option<Fill>)> = match (kind, payload) {
                    (Kind::Data, Payload::Int) => {
                        vec![(Receiver::Spin, None), (Receiver::Woken, None)]
                    }
                    (Kind::Data, Payload::Million) => vec![
                        (Receiver::Spin, Some(Fill::ZeroCopy)),
                        (Receiver::Spin, Some(Fill::CopyIn)),
                    ],
                    (Kind::Event, Payload::Int) => vec![(Receiver::Woken, None)],
                    (Kind::Event, Payload::Million) => vec![
                        (Receiver::Woken, Some(Fill::ZeroCopy)),
                        (Receiver::Woken, Some(Fill::CopyIn)),
                    ],
                    (Kind::Service, Payload::Int) => vec![(Receiver::Woken, None)],
                    (Kind::Service, Payload::Million) => {
                        vec![(Receiver::Woken, Some(Fill::CopyIn))]
                    }
                };
                for (receiver, fill) in variants {
                    runs.push(RunSpec {
                        kind,
                        topology,
                        payload,
                        receiver,
                        fill,
                        placement,
                    });
                }
            }
        }
    }
    runs
}

/// Every engine run of the remote rows, in table order: one per cell, woken receivers, a
/// million ints copied in (see [`REMOTE_METHOD`]); then the TLS twins of the one-int cells and
/// of the million-int 1:1 cells (what encryption and authentication add to a message, and to
/// 4 MB; the fan cells of a million ints would add minutes to the run for the same answer).
pub fn remote_runs() -> Vec<RunSpec> {
    let mut runs = plain_remote_runs();
    let tls: Vec<RunSpec> = runs
        .iter()
        .filter(|r| r.payload == Payload::Int || r.topology == Topology::OneToOne)
        .map(|r| RunSpec {
            placement: Placement::RemoteTls,
            ..*r
        })
        .collect();
    runs.extend(tls);
    runs
}

fn plain_remote_runs() -> Vec<RunSpec> {
    let mut runs = Vec::new();
    for kind in Kind::ALL {
        for payload in [Payload::Int, Payload::Million] {
            for topology in Topology::ALL {
                if kind == Kind::Service && topology.receivers() > 1 {
                    continue;
                }
                runs.push(RunSpec {
                    kind,
                    topology,
                    payload,
                    receiver: Receiver::Woken,
                    fill: (payload == Payload::Million).then_some(Fill::CopyIn),
                    placement: Placement::Remote,
                });
            }
        }
    }
    runs
}

/// Every run: the local rows, then the remote ones.
pub fn all_runs() -> Vec<RunSpec> {
    let mut v = local_runs();
    v.extend(remote_runs());
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_figures_are_embedded() {
        assert_eq!(
            paper_ms(
                Kind::Data,
                Topology::OneToOne,
                Placement::SameEngine,
                Payload::Int
            ),
            Some(0.023)
        );
        // The paper's local figures are the same-engine placement's.
        assert_eq!(
            paper_ms(
                Kind::Data,
                Topology::OneToOne,
                Placement::SameHost,
                Payload::Int
            ),
            None
        );
        assert_eq!(
            paper_ms(
                Kind::Service,
                Topology::ManyToOne,
                Placement::Remote,
                Payload::Int
            ),
            Some(401.207)
        );
        assert_eq!(
            paper_ms(
                Kind::Event,
                Topology::ManyToMany,
                Placement::Remote,
                Payload::Million
            ),
            Some(6562.688)
        );
        assert_eq!(
            paper_ms(
                Kind::Service,
                Topology::OneToMany,
                Placement::SameEngine,
                Payload::Million
            ),
            None
        );
        assert_eq!(
            paper_ms(
                Kind::Data,
                Topology::ManyToMany,
                Placement::SameEngine,
                Payload::Million
            ),
            Some(343.714)
        );
    }

    #[test]
    fn runs_cover_every_local_cell_once() {
        let runs = local_runs();
        let mut keys: Vec<CellKey> = runs.iter().flat_map(|r| r.cells()).collect();
        let n = keys.len();
        keys.sort();
        keys.dedup();
        assert_eq!(keys.len(), n, "a cell is measured twice");
        // Per placement, data: 4 topologies x (2 int + 2 1M); event: 4 x (1 + 2); service:
        // 2 x (2 + 2).
        assert_eq!(n, 2 * (16 + 12 + 8));
        for p in [Placement::SameEngine, Placement::SameHost] {
            let at: Vec<&CellKey> = keys.iter().filter(|k| k.placement == p).collect();
            assert_eq!(at.len(), 16 + 12 + 8, "{p:?}");
            // Every same-host cell has its same-engine twin.
            for k in at {
                let twin = CellKey {
                    placement: Placement::SameEngine,
                    ..k.clone()
                };
                assert!(keys.contains(&twin), "{}", k.label());
            }
        }
        let ids: std::collections::HashSet<String> = runs.iter().map(|r| r.id()).collect();
        assert_eq!(ids.len(), runs.len());
        assert!(
            runs.iter()
                .all(|r| r.kind != Kind::Service || r.topology.receivers() == 1)
        );
    }

    #[test]
    fn remote_runs_cover_every_remote_cell_once() {
        let runs = remote_runs();
        let mut keys: Vec<CellKey> = runs.iter().flat_map(|r| r.cells()).collect();
        let n = keys.len();
        keys.sort();
        keys.dedup();
        assert_eq!(keys.len(), n, "a cell is measured twice");
        // Plain TCP: data 4 topologies x 2 payloads; event the same; service 2 x 2 payloads x 2
        // legs. Their TLS twins: every one-int cell and the million-int 1:1 ones.
        let plain = keys
            .iter()
            .filter(|k| k.placement == Placement::Remote)
            .count();
        assert_eq!(plain, 8 + 8 + 8);
        let tls: Vec<&CellKey> = keys
            .iter()
            .filter(|k| k.placement == Placement::RemoteTls)
            .collect();
        assert_eq!(tls.len(), (4 + 1) + (4 + 1) + (2 + 1) * 2);
        assert_eq!(plain + tls.len(), n);
        for t in tls {
            let twin = CellKey {
                placement: Placement::Remote,
                ..t.clone()
            };
            assert!(keys.contains(&twin), "{} has no plain twin", t.label());
        }
        let all: std::collections::HashSet<String> = all_runs().iter().map(|r| r.id()).collect();
        assert_eq!(all.len(), local_runs().len() + runs.len());
    }
}
