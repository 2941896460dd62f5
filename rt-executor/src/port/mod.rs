//! The port seam: what a component sees of its ports, and what a transport must implement.
//!
//! `rt-executor` knows nothing of shared memory or networks. It defines
//!
//! * the payload description ([`PayloadType`], [`PortData`], [`PortPayload`]) used to check at
//!   connect time that both ends of a connection agree on a type (`payload`);
//! * the declarations of a component's ports ([`PortDecl`], [`ServiceDecl`], [`InputPolicy`],
//!   [`PortKind`], [`PortDirection`]) (`decl`);
//! * the errors: hot-path `Copy` enums ([`PortSendError`], [`PortReceiveError`],
//!   [`PortCallError`]) combined into [`PortError`], and the descriptive [`PortOpenError`] of
//!   the cold path that opens a port (`error`);
//! * the object-safe *raw* traits a transport implements ([`PortProvider`], [`RawPublisher`],
//!   [`RawSubscriber`], [`RawServer`], [`RawClient`]): bytes, lengths and handles, no generics;
//!   with [`Wake`] and [`PortCounters`] (`raw`);
//! * the typed handles components use ([`OutputPort`], [`InputPort`], their loans and samples),
//!   which check types once when the port is opened and then only move pointers, and [`Event`],
//!   what `on_event` receives (`typed`);
//! * services: [`ServiceMethod`], [`RequiredPort`] and its calls, and [`ServiceRequest`], what
//!   `on_request` receives (`service`).
//!
//! Every item is re-exported here: `rt_executor::port::X` is the one path to use. The modules
//! depend on one another in this order only (each on those before it): `payload`, `decl`,
//! `error`, `raw`, `typed`, `service`.
//!
//! `shm-ports` implements the raw traits over iceoryx2 (same host) and Zenoh (other hosts).
//! Components open ports through the builders of [`Context`](crate::Context).

mod decl;
mod error;
mod payload;
mod raw;
mod service;
mod typed;

pub use decl::{
    InputPolicy, MethodDecl, PortDecl, PortDecls, PortDirection, PortKind, ServiceDecl,
};
pub use error::{PortCallError, PortError, PortOpenError, PortReceiveError, PortSendError};
pub use payload::{PayloadType, PortData, PortPayload};
pub use raw::{
    CallId, PortCounterRegistry, PortCounters, PortCountersSnapshot, PortProvider, RawClient,
    RawLoan, RawPublisher, RawRequest, RawSample, RawServer, RawSubscriber, Wake, WakeTarget,
};
pub use service::{MethodId, PendingCall, RequiredPort, ServiceMethod, ServiceRequest};
pub use typed::{
    Event, InputPort, Loan, OutputPort, PortId, Sample, SliceLoan, ViewPayload, view_payload,
};
