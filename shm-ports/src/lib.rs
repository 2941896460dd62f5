//! Data, event and service ports between components in separate processes: over iceoryx2
//! shared memory on one host ([`ShmTransport`]) and over Zenoh between hosts
//! ([`ZenohTransport`]), both implementing [`rt_executor::port::PortProvider`] from the same
//! [`table::ConnectionTable`]; [`RoutedTransport`] sends each connection to its backend.
//!
//! ```no_run
//! use std::sync::Arc;
//! use shm_ports::{Connection, ShmTransport};
//!
//! let transport = ShmTransport::builder()
//!     .namespace("run-42")
//!     .connections([
//!         Connection::data(("camera", "image"), ("detector", "image")),
//!         Connection::event(("bumper", "hit"), ("planner", "hit")),
//!         Connection::service(("planner", "base"), ("driver", "base")),
//!     ])
//!     .create()?;
//! let mut container = rt_executor::Container::default();
//! container.set_port_provider(Arc::new(transport));
//! # Ok::<(), shm_ports::TransportError>(())
//! ```
//!
//! See the crate's README for the architecture: service naming, sizing, policies, the port
//! service thread, dead peers and counters.

pub mod iox;
pub mod table;
pub mod transport;
pub mod zenoh;

pub use self::zenoh::{
    Mesh, MeshEndpoints, MeshNode, PeerNode, RoutedTransport, RoutedTransportBuilder,
    RoutedTransportError, ZenohStats, ZenohThreadStats, ZenohTransport, ZenohTransportBuilder,
    ZenohTransportError,
};
pub use iox::check_port_names;
pub use iox::client::CallWait;
pub use iox::thread::{ServiceThreadConfig, ServiceThreadStats};
pub use table::{Connection, ConnectionTable, Endpoint, MAX_QUEUE_SIZE, TableError, Transport};
pub use transport::{
    ShmTransport, ShmTransportBuilder, TransportError, remove_namespace, root_dir, shm_prefix,
    shm_usage,
};
