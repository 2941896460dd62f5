//! The raw seam a transport implements: object-safe traits over bytes, lengths and handles (no
//! generics), the [`PortProvider`] that opens them, the [`Wake`] a transport calls when something
//! arrives, and the [`PortCounters`] every port keeps.

use std::ptr::NonNull;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::decl::{PortDecl, ServiceDecl};
use super::error::{PortCallError, PortOpenError, PortReceiveError, PortSendError};

/// Counters kept by every port, updated by the transport, read by reports at any time.
#[derive(Debug, Default)]
pub struct PortCounters {
    /// Samples (or requests) sent.
    pub sent: AtomicU64,
    /// Samples (or requests/responses) received.
    pub received: AtomicU64,
    /// Samples lost: queue overflow at this input, or gaps in a publisher's sequence numbers.
    pub dropped: AtomicU64,
    /// Samples a `Last` input replaced before they were read (by design, not lost data).
    pub overwritten: AtomicU64,
    /// Sends refused (out of samples, too large, transport failure).
    pub send_failures: AtomicU64,
    /// Received payloads rejected as malformed.
    pub malformed: AtomicU64,
}

/// The counters of every port a component opened, by port name (shared by the component's
/// context, which adds to it when a port opens, and reports, which read it).
pub type PortCounterRegistry = Arc<std::sync::Mutex<Vec<(String, Arc<PortCounters>)>>>;

/// A copy of [`PortCounters`] at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PortCountersSnapshot {
    /// See [`PortCounters::sent`].
    pub sent: u64,
    /// See [`PortCounters::received`].
    pub received: u64,
    /// See [`PortCounters::dropped`].
    pub dropped: u64,
    /// See [`PortCounters::overwritten`].
    pub overwritten: u64,
    /// See [`PortCounters::send_failures`].
    pub send_failures: u64,
    /// See [`PortCounters::malformed`].
    pub malformed: u64,
}

impl PortCounters {
    /// Reads every counter (relaxed; counters are monotonic).
    pub fn snapshot(&self) -> PortCountersSnapshot {
        PortCountersSnapshot {
            sent: self.sent.load(Ordering::Relaxed),
            received: self.received.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
            overwritten: self.overwritten.load(Ordering::Relaxed),
            send_failures: self.send_failures.load(Ordering::Relaxed),
            malformed: self.malformed.load(Ordering::Relaxed),
        }
    }

    /// Adds one to a counter (single writer per counter; relaxed).
    #[inline]
    pub fn bump(counter: &AtomicU64) {
        counter.fetch_add(1, Ordering::Relaxed);
    }
}

/// Something the transport's port service thread calls when a sample, an event or a request has
/// arrived for a component (the engine implements it: it runs `on_event`/`on_request`, or
/// triggers a passive component, without ever running two callbacks of one component at once).
pub trait WakeTarget: Send + Sync {
    /// Something arrived. Called from the transport's port service thread.
    fn wake(&self);
}

/// A handle on a [`WakeTarget`], handed to the transport when an input is opened.
#[derive(Clone)]
pub struct Wake(pub Arc<dyn WakeTarget>);

impl Wake {
    /// Calls the target.
    #[inline]
    pub fn wake(&self) {
        self.0.wake()
    }
}

impl std::fmt::Debug for Wake {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Wake")
    }
}

/// A writable buffer loaned from a transport, to be sent or discarded.
#[derive(Debug)]
pub struct RawLoan {
    /// Start of the payload (aligned to at least the element alignment; 64 bytes on iceoryx2).
    pub ptr: NonNull<u8>,
    /// Payload bytes available.
    pub bytes: usize,
    /// Elements (1 for fixed-size payloads).
    pub len: usize,
    /// The transport's handle for this loan.
    pub handle: u64,
}

/// A received buffer, read-only, to be released.
#[derive(Debug)]
pub struct RawSample {
    /// Start of the payload.
    pub ptr: NonNull<u8>,
    /// Payload bytes.
    pub bytes: usize,
    /// The transport's handle for this sample.
    pub handle: u64,
}

/// A received service request.
#[derive(Debug)]
pub struct RawRequest {
    /// Index of the method in the service declaration.
    pub method: u16,
    /// Start of the request payload.
    pub ptr: NonNull<u8>,
    /// Request payload bytes.
    pub bytes: usize,
    /// The transport's handle for this request (needed to respond).
    pub handle: u64,
}

/// The sending side of a data or event connection.
pub trait RawPublisher: Send {
    /// Loans a buffer for `len` elements (1 for fixed-size payloads).
    fn loan(&mut self, len: usize) -> Result<RawLoan, PortSendError>;
    /// Sends a loaned buffer, of which the first `len` elements were written.
    fn send(&mut self, loan: RawLoan, len: usize) -> Result<(), PortSendError>;
    /// Returns a loaned buffer without sending it.
    fn discard(&mut self, loan: RawLoan);
    /// This port's counters.
    fn counters(&self) -> &Arc<PortCounters>;
}

/// The receiving side of a data or event connection.
pub trait RawSubscriber: Send {
    /// The next sample according to the input policy, if any. Must be released with
    /// [`RawSubscriber::release`].
    fn receive(&mut self) -> Result<Option<RawSample>, PortReceiveError>;
    /// Gives a sample back to the transport.
    fn release(&mut self, sample: RawSample);
    /// This port's counters.
    fn counters(&self) -> &Arc<PortCounters>;
}

/// The provider side of a service port.
pub trait RawServer: Send {
    /// The next pending request, if any.
    fn receive(&mut self) -> Result<Option<RawRequest>, PortReceiveError>;
    /// Answers a request with `response` bytes (copied) and releases it.
    fn respond(&mut self, request: RawRequest, response: &[u8]) -> Result<(), PortSendError>;
    /// Releases a request without answering it: the caller receives [`PortCallError::Failed`].
    fn reject(&mut self, request: RawRequest);
    /// This port's counters.
    fn counters(&self) -> &Arc<PortCounters>;
}

/// An identifier of one outstanding call on a [`RawClient`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CallId(pub u64);

/// The caller side of a service port.
pub trait RawClient: Send {
    /// Loans a request buffer for method `method` with `len` elements.
    fn loan_request(&mut self, method: u16, len: usize) -> Result<RawLoan, PortSendError>;
    /// Sends a loaned request; the first `len` elements were written.
    fn send_request(&mut self, loan: RawLoan, len: usize) -> Result<CallId, PortSendError>;
    /// Returns a loaned request buffer without sending it.
    fn discard_request(&mut self, loan: RawLoan);
    /// Copies the response of `call` into `out` if it has arrived; returns its length in bytes.
    /// A taken response cannot be taken again.
    fn poll_response(
        &mut self,
        call: CallId,
        out: &mut [u8],
    ) -> Result<Option<usize>, PortCallError>;
    /// Waits for the response of `call` up to `timeout`, copying it into `out`.
    fn wait_response(
        &mut self,
        call: CallId,
        out: &mut [u8],
        timeout: Duration,
    ) -> Result<usize, PortCallError>;
    /// Forgets an outstanding call; a late response is discarded.
    fn cancel(&mut self, call: CallId);
    /// Whether a provider is connected right now.
    fn is_connected(&self) -> bool;
    /// This port's counters.
    fn counters(&self) -> &Arc<PortCounters>;
}

/// What a transport offers the engine: it creates the raw ports of a component. The transport
/// knows the application's connection table, so a port is found by `component` and `port` name.
pub trait PortProvider: Send + Sync {
    /// Opens a data or event output.
    fn open_publisher(
        &self,
        component: &str,
        decl: &PortDecl,
    ) -> Result<Box<dyn RawPublisher>, PortOpenError>;
    /// Opens a data or event input. `wake`, if given, is called on the transport's port service
    /// thread whenever something arrives (always given for event inputs and for inputs of
    /// passive components).
    fn open_subscriber(
        &self,
        component: &str,
        decl: &PortDecl,
        wake: Option<Wake>,
    ) -> Result<Box<dyn RawSubscriber>, PortOpenError>;
    /// Opens a provided service port; `wake` is called when a request arrives.
    fn open_server(
        &self,
        component: &str,
        decl: &ServiceDecl,
        wake: Wake,
    ) -> Result<Box<dyn RawServer>, PortOpenError>;
    /// Opens a required service port.
    fn open_client(
        &self,
        component: &str,
        decl: &ServiceDecl,
    ) -> Result<Box<dyn RawClient>, PortOpenError>;
}
