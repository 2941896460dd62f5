//! The iceoryx2 backend (same host): [`ShmPorts`] (`ports.rs`; opening its ports, `open.rs`),
//! the ports (`publisher`, `subscriber`, `server`, `client`), the port service thread
//! (`thread`), the service variant (`service`, `pool`), what two processes agree on (`wire`:
//! headers, event ids, service names) and the helpers that open services (`services`:
//! attributes, open-or-create, event services).
//!
//! | port | iceoryx2 services (names relative to the namespace) |
//! |---|---|
//! | data/event output `c.p` | publish-subscribe `opros/p/c/p` (`[Line64]`, user header [`SampleHeader`]) and event `opros/p/c/p` (publish, then notify) |
//! | data/event input | a subscriber on the service of every connected output, a listener on their events when it must be woken |
//! | provided service `c.p` | request-response `opros/s/c/p` and event `opros/s/c/p` (a request arrived) |
//! | required service `c.q` | a client of the provided port's service and event `opros/c/c/q` (a response arrived) |
//! | the port service thread | event `opros/ctl/<node id>` (commands, stop) |

pub mod client;
mod names;
pub(crate) mod open;
pub mod pool;
pub(crate) mod ports;
pub(crate) mod publisher;
pub(crate) mod server;
pub mod service;
pub(crate) mod services;
pub(crate) mod subscriber;
pub mod thread;
pub(crate) mod wire;

pub use crate::common::Line64;
pub use names::check_port_names;
pub use ports::{
    ShmPorts, ShmPortsBuilder, ShmPortsError, remove_namespace, root_dir, shm_prefix, shm_usage,
};
pub use service::PooledIpc;
pub use wire::{RequestHeader, ResponseHeader, SampleHeader};
