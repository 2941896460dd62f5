#![doc = include_str!("../README.md")]
#![deny(missing_docs)]

mod common;
pub mod iox;
pub mod local;
pub mod mesh;
pub mod routed;
pub mod table;
pub mod tap;
#[cfg(feature = "remote")]
pub mod zenoh;

pub use common::thread::ServiceThreadConfig;
pub use iox::check_port_names;
pub use iox::client::CallWait;
pub use iox::thread::ServiceThreadStats;
pub use iox::{
    ShmPorts, ShmPortsBuilder, ShmPortsError, remove_namespace, root_dir, shm_prefix, shm_usage,
};
pub use local::{LocalPorts, LocalPortsBuilder};
pub use mesh::{Mesh, MeshEndpoints, MeshNode};
pub use routed::{RoutedPorts, RoutedPortsBuilder, RoutedPortsError};
pub use table::{Connection, ConnectionTable, Endpoint, MAX_QUEUE_SIZE, Route, TableError};
pub use tap::{TAP_READERS, Tap, TapError, TapSample};
#[cfg(feature = "remote")]
pub use zenoh::{
    AclDenialLayer, HostGrant, PeerNode, TlsFiles, ZenohPorts, ZenohPortsBuilder, ZenohPortsError,
    ZenohStats, ZenohThreadStats, acl_denials, security,
};
