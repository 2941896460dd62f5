//! What two processes of a run agree on: the service variant, the user headers of samples,
//! requests and responses, the event ids, and the service names of each port.

use iceoryx2::port::event_id::EventId;
use iceoryx2::prelude::ZeroCopySend;

use super::service::PooledIpc;
use crate::common::Line64;
use crate::table::Endpoint;

/// The service variant of every port.
pub(crate) type Svc = PooledIpc;
/// An output's publish-subscribe service.
pub(crate) type PubSubService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, [Line64], SampleHeader>;
/// A provided port's request-response service.
pub(crate) type RrService = iceoryx2::service::port_factory::request_response::PortFactory<
    Svc,
    [Line64],
    RequestHeader,
    [Line64],
    ResponseHeader,
>;
/// An event service.
pub(crate) type EventService = iceoryx2::service::port_factory::event::PortFactory<Svc>;

// SAFETY: `Line64` is `#[repr(C)]` 64 plain bytes (no pointers, no padding, every bit pattern
// valid), the same layout in every process that names it `opros::Line64`.
unsafe impl ZeroCopySend for Line64 {
    unsafe fn type_name() -> &'static str {
        "opros::Line64"
    }
}

/// The user header of every data/event sample.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("opros::SampleHeader")]
pub struct SampleHeader {
    /// Identifies one incarnation of a publisher (a restarted process has a new epoch).
    pub epoch: u64,
    /// Sequence number of the sample within its epoch, from 0, without gaps at the sender.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` at send, in ns (orders samples of several outputs at one input).
    pub stamp_ns: u64,
    /// Payload bytes (the lines may hold more).
    pub bytes: u64,
    /// `CLOCK_MONOTONIC` when the publisher was created, in ns: an input that existed before
    /// then was connected for the whole epoch, so a first sample with `seq = k` means `k` lost.
    pub started_ns: u64,
    /// The first sequence number sent after the publisher last saw its set of subscribers change.
    pub join_seq: u64,
    /// When it saw that change (`CLOCK_MONOTONIC`, ns). An input created before then joined at
    /// the latest at `join_seq`, so a first sample `seq` means at least `seq - join_seq` lost
    /// (exact when it is the input that joined last; never more than were lost).
    pub join_ns: u64,
}

/// The user header of a request.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("opros::RequestHeader")]
pub struct RequestHeader {
    /// Index of the method in the service declaration.
    pub method: u16,
    /// Index of the calling required port among the provided port's callers.
    pub caller: u16,
    /// Bit 0: notify the caller's response event when answering (it may sleep on it).
    pub flags: u32,
    /// The caller's call number.
    pub call: u64,
    /// Request payload bytes.
    pub bytes: u64,
}

/// The user header of a response.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("opros::ResponseHeader")]
pub struct ResponseHeader {
    /// 0: answered; 1: the provider refused the request.
    pub status: u32,
    /// Padding.
    pub reserved: u32,
    /// The call number of the request.
    pub call: u64,
    /// Response payload bytes.
    pub bytes: u64,
}

/// `RequestHeader::flags`: the caller may sleep on its response event.
pub(crate) const FLAG_NOTIFY_CALLER: u32 = 1;

/// The provider answered.
pub(crate) const STATUS_OK: u32 = 0;
/// The provider refused the request (`on_request` failed, or the component is not Active).
pub(crate) const STATUS_FAILED: u32 = 1;

/// Event id the port service thread's control event uses for commands.
pub(crate) const EVENT_COMMAND: EventId = EventId::new(1);
/// Event id of "a sample or request arrived".
pub(crate) const EVENT_ARRIVED: EventId = EventId::new(2);
/// Event id iceoryx2 sends when a notifier's node was found dead and cleaned up.
pub(crate) const EVENT_PEER_DEAD: EventId = EventId::new(3);

/// Service name of an output's data and event services.
pub(crate) fn output_service(output: &Endpoint) -> String {
    format!("opros/p/{}/{}", output.component, output.port)
}

/// Service name of a provided port's request-response and request-event services.
pub(crate) fn server_service(provided: &Endpoint) -> String {
    format!("opros/s/{}/{}", provided.component, provided.port)
}

/// Service name of a required port's response event.
pub(crate) fn caller_event(required: &Endpoint) -> String {
    format!("opros/c/{}/{}", required.component, required.port)
}
