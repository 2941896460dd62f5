//! The Zenoh backend (other hosts; the `remote` feature): [`ZenohPorts`] implements
//! `rt_executor::port::PortProvider` over one Zenoh session per process, in peer mode, with
//! explicit endpoints and no scouting.
//!
//! | port | Zenoh |
//! |---|---|
//! | data/event output `c.p` | a publisher on `opros/<app>/p/<c>/<p>`; a liveliness token with its type |
//! | data/event input | a subscriber on the key of every connected output; the policy merges them |
//! | provided service `c.p` | a queryable on `opros/<app>/s/<c>/<p>` |
//! | required service | a querier on its provider's key; one query per call |
//! | the engine | a liveliness token `opros/<app>/n/<node>` (what the run report lists as peers) |
//!
//! Keys are scoped by the application name, which every host of a run agrees on (the
//! crate README). Types are checked at connect: each port declares a liveliness token carrying its
//! type name and layout, and opening a port looks up the tokens of the ports it connects to; a
//! different type fails with [`rt_executor::port::PortOpenError::Incompatible`] naming both ports
//! and both types.
//! A peer that appears later with another type is reported (`tracing` error, and
//! [`ZenohStats::incompatible_peers`]); every sample and request also carries a hash of its
//! type, and one of another type is refused and counted as malformed.
//!
//! Zenoh allocates for every message; the realtime hot-path rules (no allocation, no lock, no
//! system call when polling) are those of the same-host iceoryx2 ports. What this backend
//! guarantees: a receive copies into a buffer allocated at open and allocates nothing on the
//! reader's thread.

pub(crate) mod client;
pub(crate) mod dispatch;
pub(crate) mod open;
pub(crate) mod parts;
pub(crate) mod ports;
pub(crate) mod publisher;
pub mod security;
pub(crate) mod server;
pub(crate) mod subscriber;
pub(crate) mod wire;

pub use dispatch::ZenohThreadStats;
pub use ports::{PeerNode, ZenohPorts, ZenohPortsBuilder, ZenohPortsError, ZenohStats};
pub use security::{AclDenialLayer, HostGrant, TlsFiles, acl_denials};
