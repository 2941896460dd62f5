//! The port seam: what a component sees of its ports, and what a transport must implement.
//!
//! `rt-executor` knows nothing of shared memory or networks. It defines
//!
//! * the payload description ([`PayloadType`], [`PortData`], [`PortPayload`]) used to check at
//!   connect time that both ends of a connection agree on a type;
//! * the object-safe *raw* traits a transport implements ([`PortProvider`], [`RawPublisher`],
//!   [`RawSubscriber`], [`RawServer`], [`RawClient`]): bytes, lengths and handles, no generics;
//! * the typed handles components use ([`OutputPort`], [`InputPort`], [`RequiredPort`]), which
//!   check types once when the port is opened and then only move pointers;
//! * [`Event`] and [`ServiceRequest`], what `on_event` and `on_request` receive.
//!
//! `shm-ports` implements the raw traits over iceoryx2 (same host) and Zenoh (other hosts).
//!
//! Hot-path errors are small `Copy` enums ([`PortSendError`], [`PortReceiveError`],
//! [`PortCallError`]) combined into [`PortError`]; opening a port is a cold path and returns a
//! descriptive [`PortOpenError`].

use std::marker::PhantomData;
use std::ptr::NonNull;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use serde::{Deserialize, Serialize};

// ---------------------------------------------------------------------------------------------
// Payload types
// ---------------------------------------------------------------------------------------------

/// A payload type as the two ends of a connection compare it.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct PayloadType {
    /// Canonical name: a Rust primitive (`u64`, `f64`, ...), `str`, a slice `[f64]`, `void`, or a
    /// registered struct name. Profiles map OPRoS' C++ names onto these (`int` → `i32`,
    /// `std::vector<double>` → `[f64]`, `std::string` → `str`).
    pub name: String,
    /// Size of one element in bytes.
    pub element_size: usize,
    /// Alignment of one element in bytes.
    pub element_align: usize,
    /// A variable-length slice of elements rather than one value.
    pub slice: bool,
}

impl PayloadType {
    /// Size in bytes of a payload of `len` elements (1 for a fixed-size type).
    pub fn bytes_for(&self, len: usize) -> usize {
        if self.slice {
            self.element_size * len
        } else {
            self.element_size
        }
    }
}

impl std::fmt::Display for PayloadType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name)
    }
}

/// A fixed-size value that can cross a process boundary by copying its bytes.
///
/// # Safety
///
/// The implementing type must be `#[repr(C)]` or `#[repr(transparent)]` (or a primitive), contain
/// no pointers, references or handles (it is read by another process), and every byte pattern a
/// writer of this type can produce must be a valid value for a reader. Use [`port_data!`](crate::port_data) for your
/// own types; it asserts `Copy` and records the name.
pub unsafe trait PortData: Copy + Send + Sync + 'static {
    /// The canonical type name both ends compare (for structs: the struct's name).
    const TYPE_NAME: &'static str;
    /// The canonical name of a slice of this type (`[T]`).
    const SLICE_NAME: &'static str;
}

/// Declares a `#[repr(C)]` struct as [`PortData`] under its own name.
///
/// ```
/// #[repr(C)]
/// #[derive(Clone, Copy)]
/// pub struct Pose { pub x: f64, pub y: f64, pub theta: f64 }
/// rt_executor::port_data!(Pose);
/// ```
#[macro_export]
macro_rules! port_data {
    ($t:ty) => {
        $crate::port_data!($t, stringify!($t));
    };
    ($t:ty, $name:expr) => {
        // SAFETY: the user asserts that `$t` is `#[repr(C)]` plain data without pointers, as
        // documented on `PortData`.
        unsafe impl $crate::port::PortData for $t {
            const TYPE_NAME: &'static str = $name;
            const SLICE_NAME: &'static str = concat!("[", $name, "]");
        }
    };
}

macro_rules! primitive_port_data {
    ($($t:ty),*) => {$(
        // SAFETY: primitives are plain data; every bit pattern is valid for these types.
        unsafe impl PortData for $t {
            const TYPE_NAME: &'static str = stringify!($t);
            const SLICE_NAME: &'static str = concat!("[", stringify!($t), "]");
        }
    )*};
}
primitive_port_data!(u8, i8, u16, i16, u32, i32, u64, i64, f32, f64);

// SAFETY: `()` has no bytes at all.
unsafe impl PortData for () {
    const TYPE_NAME: &'static str = "void";
    const SLICE_NAME: &'static str = "[void]";
}

/// Anything a port can carry: a [`PortData`] value, a slice `[T]` of them, or `str`.
pub trait PortPayload: 'static {
    /// The element type (the type itself for fixed-size payloads, `u8` for `str`).
    type Element: PortData;
    /// The canonical name ([`PayloadType::name`]), for checks on the realtime path that must
    /// not build a [`PayloadType`] (its name is a `String`).
    const NAME: &'static str;
    /// Whether this is a variable-length slice ([`PayloadType::slice`]).
    const SLICE: bool;
    /// The payload description.
    fn payload_type() -> PayloadType {
        PayloadType {
            name: Self::NAME.to_string(),
            element_size: std::mem::size_of::<Self::Element>(),
            element_align: std::mem::align_of::<Self::Element>(),
            slice: Self::SLICE,
        }
    }
}

impl<T: PortData> PortPayload for T {
    type Element = T;
    const NAME: &'static str = T::TYPE_NAME;
    const SLICE: bool = false;
}

impl<T: PortData> PortPayload for [T] {
    type Element = T;
    const NAME: &'static str = T::SLICE_NAME;
    const SLICE: bool = true;
}

impl PortPayload for str {
    type Element = u8;
    const NAME: &'static str = "str";
    const SLICE: bool = true;
}

// ---------------------------------------------------------------------------------------------
// Declarations
// ---------------------------------------------------------------------------------------------

/// The kind of a port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum PortKind {
    /// Data port: values flow from an output to inputs, read when the receiver wants.
    Data,
    /// Event port: values flow from an output to inputs, each handed to `on_event` at once.
    Event,
    /// Service port: method calls from a required port to a provided port.
    Service,
}

/// Direction of a data or event port, usage of a service port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum PortDirection {
    /// Data/event input.
    Input,
    /// Data/event output.
    Output,
    /// Service provided (server side).
    Provided,
    /// Service required (client side).
    Required,
}

/// How an input port buffers what arrives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum InputPolicy {
    /// A queue of `size` samples read oldest first; on overflow the oldest is dropped and counted.
    Fifo {
        /// Queue capacity (≥ 1).
        size: usize,
    },
    /// A queue of `size` samples read newest first; on overflow the oldest is dropped and counted.
    Lifo {
        /// Queue capacity (≥ 1).
        size: usize,
    },
    /// A latest-value buffer: a read returns the newest sample; older unread ones are overwritten
    /// (counted as overwritten, not as lost).
    Last,
}

impl Default for InputPolicy {
    fn default() -> Self {
        InputPolicy::Fifo { size: 16 }
    }
}

/// A data or event port as declared by its component.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PortDecl {
    /// Port name, unique within its component.
    pub name: String,
    /// Data or event (service ports use [`ServiceDecl`]).
    pub kind: PortKind,
    /// Input or output.
    pub direction: PortDirection,
    /// What it carries.
    pub payload: PayloadType,
    /// Input buffering (ignored for outputs).
    pub policy: InputPolicy,
    /// For slice payloads: the largest number of elements one sample may hold.
    pub max_len: usize,
}

/// One method of a service port type.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MethodDecl {
    /// Method name.
    pub name: String,
    /// Request payload (the method's parameters as one value).
    pub request: PayloadType,
    /// Response payload (`void` for none).
    pub response: PayloadType,
    /// OPRoS `call_type`: blocking (the caller waits) or non-blocking (the caller gets a handle).
    pub blocking: bool,
    /// For slice requests: the largest number of elements.
    pub max_len: usize,
}

/// A service port as declared by its component.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ServiceDecl {
    /// Port name.
    pub name: String,
    /// Service type name (`service_port_type/type_name`).
    pub service_type: String,
    /// Provided (server) or required (client).
    pub direction: PortDirection,
    /// The methods, in declaration order; the index is the wire method id.
    pub methods: Vec<MethodDecl>,
}

/// Every port a component declares (from its profile, or in code).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PortDecls {
    /// Data and event ports.
    pub ports: Vec<PortDecl>,
    /// Service ports.
    pub services: Vec<ServiceDecl>,
}

impl PortDecls {
    /// The data/event port of that name.
    pub fn port(&self, name: &str) -> Option<&PortDecl> {
        self.ports.iter().find(|p| p.name == name)
    }

    /// The service port of that name.
    pub fn service(&self, name: &str) -> Option<&ServiceDecl> {
        self.services.iter().find(|p| p.name == name)
    }
}

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

/// Sending (or loaning for a send) failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PortSendError {
    /// Every sample of the port is loaned or in flight.
    OutOfSamples,
    /// The payload is larger than the port's configured maximum.
    TooLarge {
        /// Elements requested.
        requested: usize,
        /// Elements allowed.
        max: usize,
    },
    /// The transport refused the sample (segment gone, connection lost).
    TransportFailure,
}

/// Receiving failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PortReceiveError {
    /// The payload did not match the port's type (size or alignment).
    Malformed,
    /// The transport failed.
    TransportFailure,
}

/// A service call failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PortCallError {
    /// No response within the timeout (includes a provider that died).
    Timeout,
    /// The provider is not connected (not started, or gone).
    NoProvider,
    /// The provider failed to handle the request (its `on_request` returned an error or it
    /// is not Active).
    Failed,
    /// The request could not be sent.
    Send(PortSendError),
    /// The response could not be received.
    Receive(PortReceiveError),
    /// The call handle does not belong to this port, or its response was already taken.
    UnknownCall,
}

/// Any hot-path port error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PortError {
    /// See [`PortSendError`].
    Send(PortSendError),
    /// See [`PortReceiveError`].
    Receive(PortReceiveError),
    /// See [`PortCallError`].
    Call(PortCallError),
}

impl From<PortSendError> for PortError {
    fn from(e: PortSendError) -> Self {
        PortError::Send(e)
    }
}
impl From<PortReceiveError> for PortError {
    fn from(e: PortReceiveError) -> Self {
        PortError::Receive(e)
    }
}
impl From<PortCallError> for PortError {
    fn from(e: PortCallError) -> Self {
        PortError::Call(e)
    }
}
impl From<PortSendError> for PortCallError {
    fn from(e: PortSendError) -> Self {
        PortCallError::Send(e)
    }
}
impl From<PortReceiveError> for PortCallError {
    fn from(e: PortReceiveError) -> Self {
        PortCallError::Receive(e)
    }
}

impl std::fmt::Display for PortError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PortError::Send(PortSendError::OutOfSamples) => f.write_str("no free sample to send"),
            PortError::Send(PortSendError::TooLarge { requested, max }) => {
                write!(
                    f,
                    "payload of {requested} elements exceeds the maximum {max}"
                )
            }
            PortError::Send(PortSendError::TransportFailure) => {
                f.write_str("transport failed on send")
            }
            PortError::Receive(PortReceiveError::Malformed) => {
                f.write_str("received payload does not match the port type")
            }
            PortError::Receive(PortReceiveError::TransportFailure) => {
                f.write_str("transport failed on receive")
            }
            PortError::Call(c) => write!(f, "service call failed: {c:?}"),
        }
    }
}
impl std::error::Error for PortError {}
impl std::fmt::Display for PortSendError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        PortError::Send(*self).fmt(f)
    }
}
impl std::error::Error for PortSendError {}
impl std::fmt::Display for PortReceiveError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        PortError::Receive(*self).fmt(f)
    }
}
impl std::error::Error for PortReceiveError {}
impl std::fmt::Display for PortCallError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        PortError::Call(*self).fmt(f)
    }
}
impl std::error::Error for PortCallError {}

/// Opening a port failed (a cold path: the error says which component, port and types).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PortOpenError {
    /// The component's profile declares no port of that name.
    #[error("component '{component}' declares no {kind:?} port '{port}'")]
    NotDeclared {
        /// Component instance name.
        component: String,
        /// Port name.
        port: String,
        /// The kind that was asked for.
        kind: PortKind,
    },
    /// The code opens the port with another type than the profile declares.
    #[error(
        "component '{component}' port '{port}' is declared as {declared} but opened as {requested}"
    )]
    TypeMismatch {
        /// Component instance name.
        component: String,
        /// Port name.
        port: String,
        /// The declared payload type.
        declared: String,
        /// The type the code asked for.
        requested: String,
    },
    /// The port is declared with another direction (e.g. opened as output, declared as input).
    #[error(
        "component '{component}' port '{port}' is declared as {declared:?}, opened as {requested:?}"
    )]
    WrongDirection {
        /// Component instance name.
        component: String,
        /// Port name.
        port: String,
        /// Declared direction.
        declared: PortDirection,
        /// Requested direction.
        requested: PortDirection,
    },
    /// Two connected ports disagree on their type (detected by the transport at connect time).
    #[error("cannot connect {from_port} ({from_type}) to {to_port} ({to_type}): types differ")]
    Incompatible {
        /// `component.port` of one end.
        from_port: String,
        /// Its payload type.
        from_type: String,
        /// `component.port` of the other end.
        to_port: String,
        /// Its payload type.
        to_type: String,
    },
    /// The service port has no method of that name, or its types differ.
    #[error("service port '{component}.{port}': {reason}")]
    Method {
        /// Component instance name.
        component: String,
        /// Port name.
        port: String,
        /// What is wrong.
        reason: String,
    },
    /// No transport was configured for this container.
    #[error("component '{component}' port '{port}': no port transport is configured")]
    NoTransport {
        /// Component instance name.
        component: String,
        /// Port name.
        port: String,
    },
    /// The transport failed to create the port.
    #[error("component '{component}' port '{port}': {message}")]
    Transport {
        /// Component instance name.
        component: String,
        /// Port name.
        port: String,
        /// What the transport said.
        message: String,
    },
}

// ---------------------------------------------------------------------------------------------
// Counters
// ---------------------------------------------------------------------------------------------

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

// ---------------------------------------------------------------------------------------------
// The raw seam a transport implements
// ---------------------------------------------------------------------------------------------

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

// ---------------------------------------------------------------------------------------------
// Typed handles
// ---------------------------------------------------------------------------------------------

/// A data or event output of payload `T` (`T`, `[T]` or `str`).
pub struct OutputPort<T: ?Sized + PortPayload> {
    raw: Box<dyn RawPublisher>,
    max_len: usize,
    _t: PhantomData<fn(&T)>,
}

impl<T: ?Sized + PortPayload> OutputPort<T> {
    pub(crate) fn new(raw: Box<dyn RawPublisher>, max_len: usize) -> Self {
        OutputPort {
            raw,
            max_len,
            _t: PhantomData,
        }
    }

    /// This port's counters.
    pub fn counters(&self) -> &Arc<PortCounters> {
        self.raw.counters()
    }

    /// Largest slice length this port accepts (1 for fixed-size payloads).
    pub fn max_len(&self) -> usize {
        self.max_len
    }
}

impl<T: PortData> OutputPort<T> {
    /// Loans a sample, writes `value` into it in place and returns it for further changes;
    /// call [`Loan::send`] to publish it.
    #[inline]
    pub fn loan(&mut self, value: T) -> Result<Loan<'_, T>, PortSendError> {
        let raw = self.raw.loan(1)?;
        debug_assert!(raw.bytes >= std::mem::size_of::<T>());
        // SAFETY: the transport loaned at least size_of::<T>() bytes aligned for T; the buffer is
        // exclusively ours until sent or discarded.
        unsafe { raw.ptr.cast::<T>().as_ptr().write(value) };
        Ok(Loan {
            port: &mut *self.raw,
            raw: Some(raw),
            _t: PhantomData,
        })
    }

    /// Copies `value` into a loaned sample and sends it.
    #[inline]
    pub fn send(&mut self, value: T) -> Result<(), PortSendError> {
        self.loan(value)?.send()
    }
}

impl<T: PortData> OutputPort<[T]> {
    /// Loans an uninitialised slice of `len` elements to be written in place (zero-copy).
    #[inline]
    pub fn loan_slice_uninit(&mut self, len: usize) -> Result<SliceLoan<'_, T>, PortSendError> {
        if len > self.max_len {
            PortCounters::bump(&self.raw.counters().send_failures);
            return Err(PortSendError::TooLarge {
                requested: len,
                max: self.max_len,
            });
        }
        let raw = self.raw.loan(len)?;
        debug_assert!(raw.bytes >= len * std::mem::size_of::<T>());
        Ok(SliceLoan {
            port: &mut *self.raw,
            raw: Some(raw),
            len,
            _t: PhantomData,
        })
    }

    /// Copies `data` into a loaned slice and sends it (copy-in convenience).
    #[inline]
    pub fn send_copy(&mut self, data: &[T]) -> Result<(), PortSendError> {
        let mut loan = self.loan_slice_uninit(data.len())?;
        loan.copy_from_slice(data);
        loan.send()
    }
}

impl OutputPort<str> {
    /// Copies `s` into a loaned buffer and sends it.
    #[inline]
    pub fn send_str(&mut self, s: &str) -> Result<(), PortSendError> {
        let len = s.len();
        if len > self.max_len {
            PortCounters::bump(&self.raw.counters().send_failures);
            return Err(PortSendError::TooLarge {
                requested: len,
                max: self.max_len,
            });
        }
        let raw = self.raw.loan(len)?;
        // SAFETY: the loan has at least `len` writable bytes, and `s` does not overlap it.
        unsafe { std::ptr::copy_nonoverlapping(s.as_ptr(), raw.ptr.as_ptr(), len) };
        self.raw.send(raw, len)
    }
}

/// A loaned, initialised sample of a fixed-size payload.
pub struct Loan<'a, T: PortData> {
    port: &'a mut dyn RawPublisher,
    raw: Option<RawLoan>,
    _t: PhantomData<T>,
}

impl<T: PortData> Loan<'_, T> {
    /// Publishes the sample.
    #[inline]
    pub fn send(mut self) -> Result<(), PortSendError> {
        match self.raw.take() {
            Some(raw) => self.port.send(raw, 1),
            None => Err(PortSendError::TransportFailure),
        }
    }
}

impl<T: PortData> std::ops::Deref for Loan<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        match &self.raw {
            // SAFETY: the loan holds an initialised T (written in `OutputPort::loan`).
            Some(raw) => unsafe { raw.ptr.cast::<T>().as_ref() },
            None => unreachable!("a loan is only empty after send"),
        }
    }
}

impl<T: PortData> std::ops::DerefMut for Loan<'_, T> {
    fn deref_mut(&mut self) -> &mut T {
        match &mut self.raw {
            // SAFETY: as in `deref`, and the loan is exclusively ours.
            Some(raw) => unsafe { raw.ptr.cast::<T>().as_mut() },
            None => unreachable!("a loan is only empty after send"),
        }
    }
}

impl<T: PortData> Drop for Loan<'_, T> {
    fn drop(&mut self) {
        if let Some(raw) = self.raw.take() {
            self.port.discard(raw);
        }
    }
}

/// A loaned slice of `len` elements, possibly uninitialised, written in place.
pub struct SliceLoan<'a, T: PortData> {
    port: &'a mut dyn RawPublisher,
    raw: Option<RawLoan>,
    len: usize,
    _t: PhantomData<T>,
}

impl<T: PortData> SliceLoan<'_, T> {
    fn raw(&self) -> &RawLoan {
        match &self.raw {
            Some(r) => r,
            None => unreachable!("a loan is only empty after send"),
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the slice has no elements.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Pointer to the first element, for writing in place.
    pub fn as_mut_ptr(&mut self) -> *mut T {
        self.raw().ptr.cast::<T>().as_ptr()
    }

    /// The slice as uninitialised memory.
    pub fn as_uninit_mut(&mut self) -> &mut [std::mem::MaybeUninit<T>] {
        let len = self.len;
        // SAFETY: the loan holds `len` elements of writable memory aligned for T, exclusively ours;
        // MaybeUninit<T> has the layout of T and needs no initialisation.
        unsafe { std::slice::from_raw_parts_mut(self.as_mut_ptr().cast(), len) }
    }

    /// Writes every element with `f(index)`.
    #[inline]
    pub fn fill_with(&mut self, mut f: impl FnMut(usize) -> T) {
        for (i, e) in self.as_uninit_mut().iter_mut().enumerate() {
            e.write(f(i));
        }
    }

    /// Copies `src` (which must have exactly `len` elements) into the slice.
    #[inline]
    pub fn copy_from_slice(&mut self, src: &[T]) {
        assert_eq!(
            src.len(),
            self.len,
            "copy_from_slice: length differs from the loan"
        );
        // SAFETY: the destination holds `len` writable elements and does not overlap `src`.
        unsafe { std::ptr::copy_nonoverlapping(src.as_ptr(), self.as_mut_ptr(), self.len) };
    }

    /// The slice, once every element has been written.
    ///
    /// # Safety
    ///
    /// Every element must have been initialised (by [`SliceLoan::fill_with`],
    /// [`SliceLoan::copy_from_slice`], or writes through [`SliceLoan::as_mut_ptr`]).
    pub unsafe fn assume_init_mut(&mut self) -> &mut [T] {
        let len = self.len;
        // SAFETY: the caller guarantees initialisation; memory is valid and exclusive.
        unsafe { std::slice::from_raw_parts_mut(self.as_mut_ptr(), len) }
    }

    /// Publishes the slice. Elements not written hold unspecified bytes.
    #[inline]
    pub fn send(mut self) -> Result<(), PortSendError> {
        let len = self.len;
        match self.raw.take() {
            Some(raw) => self.port.send(raw, len),
            None => Err(PortSendError::TransportFailure),
        }
    }
}

impl<T: PortData> Drop for SliceLoan<'_, T> {
    fn drop(&mut self) {
        if let Some(raw) = self.raw.take() {
            self.port.discard(raw);
        }
    }
}

/// A data input of payload `T`, read by the component when it wants (usually in `on_execute`).
pub struct InputPort<T: ?Sized + PortPayload> {
    raw: Box<dyn RawSubscriber>,
    _t: PhantomData<fn() -> Box<T>>,
}

impl<T: ?Sized + PortPayload> InputPort<T> {
    pub(crate) fn new(raw: Box<dyn RawSubscriber>) -> Self {
        InputPort {
            raw,
            _t: PhantomData,
        }
    }

    /// This port's counters.
    pub fn counters(&self) -> &Arc<PortCounters> {
        self.raw.counters()
    }

    /// The next sample according to the port's policy, as a read-only view into the transport's
    /// memory (zero-copy). Released when the view is dropped.
    #[inline]
    pub fn receive(&mut self) -> Result<Option<Sample<'_, T>>, PortReceiveError> {
        match self.raw.receive()? {
            None => Ok(None),
            Some(raw) => {
                if !payload_fits::<T>(&raw) {
                    PortCounters::bump(&self.raw.counters().malformed);
                    self.raw.release(raw);
                    return Err(PortReceiveError::Malformed);
                }
                Ok(Some(Sample {
                    port: &mut *self.raw,
                    raw: Some(raw),
                    _t: PhantomData,
                }))
            }
        }
    }
}

fn payload_fits<T: ?Sized + PortPayload>(raw: &RawSample) -> bool {
    let size = std::mem::size_of::<T::Element>();
    let align = std::mem::align_of::<T::Element>();
    let aligned = (raw.ptr.as_ptr() as usize).is_multiple_of(align);
    let size_ok = if T::SLICE {
        size == 0 || raw.bytes.is_multiple_of(size)
    } else {
        raw.bytes >= size
    };
    aligned && size_ok
}

/// A received sample: a read-only view into the transport's memory.
pub struct Sample<'a, T: ?Sized + PortPayload> {
    port: &'a mut dyn RawSubscriber,
    raw: Option<RawSample>,
    _t: PhantomData<fn() -> Box<T>>,
}

impl<T: ?Sized + PortPayload> Sample<'_, T> {
    fn raw(&self) -> &RawSample {
        match &self.raw {
            Some(r) => r,
            None => unreachable!("a sample is only empty after drop"),
        }
    }

    /// The payload bytes.
    pub fn bytes(&self) -> &[u8] {
        let r = self.raw();
        // SAFETY: the transport guarantees `bytes` readable bytes at `ptr` until release.
        unsafe { std::slice::from_raw_parts(r.ptr.as_ptr(), r.bytes) }
    }
}

impl<T: PortData> std::ops::Deref for Sample<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        // SAFETY: checked by `payload_fits` (size and alignment); `PortData` guarantees every
        // byte pattern a writer produces is valid.
        unsafe { self.raw().ptr.cast::<T>().as_ref() }
    }
}

impl<T: PortData> std::ops::Deref for Sample<'_, [T]> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        let r = self.raw();
        let n = r.bytes.checked_div(std::mem::size_of::<T>()).unwrap_or(0);
        // SAFETY: checked by `payload_fits` (alignment, whole elements); valid until release.
        unsafe { std::slice::from_raw_parts(r.ptr.cast::<T>().as_ptr(), n) }
    }
}

impl Sample<'_, str> {
    /// The text, if it is valid UTF-8.
    pub fn as_str(&self) -> Result<&str, PortReceiveError> {
        std::str::from_utf8(self.bytes()).map_err(|_| PortReceiveError::Malformed)
    }
}

impl<T: ?Sized + PortPayload> Drop for Sample<'_, T> {
    fn drop(&mut self) {
        if let Some(raw) = self.raw.take() {
            self.port.release(raw);
        }
    }
}

/// Interprets raw payload bytes as `T` (used for events and service requests).
pub fn view_payload<T: ?Sized + PortPayload + ViewPayload>(
    bytes: &[u8],
) -> Result<&T, PortReceiveError> {
    T::view(bytes)
}

/// Payloads that can be viewed in place from bytes.
pub trait ViewPayload: PortPayload {
    /// Views `bytes` as `Self` (checking size, alignment and, for `str`, UTF-8).
    fn view(bytes: &[u8]) -> Result<&Self, PortReceiveError>;
}

impl<T: PortData> ViewPayload for T {
    fn view(bytes: &[u8]) -> Result<&T, PortReceiveError> {
        if bytes.len() < std::mem::size_of::<T>()
            || !(bytes.as_ptr() as usize).is_multiple_of(std::mem::align_of::<T>())
        {
            return Err(PortReceiveError::Malformed);
        }
        // SAFETY: size and alignment checked; `PortData` makes every written pattern valid.
        Ok(unsafe { &*bytes.as_ptr().cast::<T>() })
    }
}

impl<T: PortData> ViewPayload for [T] {
    fn view(bytes: &[u8]) -> Result<&[T], PortReceiveError> {
        let size = std::mem::size_of::<T>();
        if size == 0 {
            return Ok(&[]);
        }
        if !bytes.len().is_multiple_of(size)
            || !(bytes.as_ptr() as usize).is_multiple_of(std::mem::align_of::<T>())
        {
            return Err(PortReceiveError::Malformed);
        }
        // SAFETY: whole elements, aligned, valid for the lifetime of `bytes`.
        Ok(unsafe { std::slice::from_raw_parts(bytes.as_ptr().cast::<T>(), bytes.len() / size) })
    }
}

impl ViewPayload for str {
    fn view(bytes: &[u8]) -> Result<&str, PortReceiveError> {
        std::str::from_utf8(bytes).map_err(|_| PortReceiveError::Malformed)
    }
}

/// Identifies one of a component's event inputs or provided service ports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PortId(pub u16);

/// One event handed to `on_event`.
pub struct Event<'a> {
    pub(crate) id: PortId,
    pub(crate) port: &'a str,
    pub(crate) payload_type: &'a PayloadType,
    pub(crate) bytes: &'a [u8],
}

impl<'a> Event<'a> {
    /// Creates an event (the engine does this; also useful in tests of a component).
    pub fn new(id: PortId, port: &'a str, payload_type: &'a PayloadType, bytes: &'a [u8]) -> Self {
        Event {
            id,
            port,
            payload_type,
            bytes,
        }
    }

    /// The event input it arrived on.
    pub fn port_id(&self) -> PortId {
        self.id
    }

    /// The name of that event input.
    pub fn port(&self) -> &str {
        self.port
    }

    /// Its payload type.
    pub fn payload_type(&self) -> &PayloadType {
        self.payload_type
    }

    /// The raw payload bytes.
    pub fn bytes(&self) -> &[u8] {
        self.bytes
    }

    /// The payload as `T`; an error if the port carries another type or the bytes are malformed.
    pub fn get<T: ?Sized + ViewPayload>(&self) -> Result<&T, PortReceiveError> {
        if T::NAME != self.payload_type.name {
            return Err(PortReceiveError::Malformed);
        }
        T::view(self.bytes)
    }
}

/// One service call handed to `on_request`.
pub struct ServiceRequest<'a> {
    pub(crate) id: PortId,
    pub(crate) port: &'a str,
    pub(crate) decl: &'a ServiceDecl,
    pub(crate) method: u16,
    pub(crate) bytes: &'a [u8],
    pub(crate) response: &'a mut [u8],
    pub(crate) response_len: Option<usize>,
}

impl<'a> ServiceRequest<'a> {
    /// Creates a request view (the engine does this; also useful in tests of a component).
    pub fn new(
        id: PortId,
        port: &'a str,
        decl: &'a ServiceDecl,
        method: u16,
        bytes: &'a [u8],
        response: &'a mut [u8],
    ) -> Self {
        ServiceRequest {
            id,
            port,
            decl,
            method,
            bytes,
            response,
            response_len: None,
        }
    }

    /// The provided port the call arrived on.
    pub fn port_id(&self) -> PortId {
        self.id
    }

    /// Its name.
    pub fn port(&self) -> &str {
        self.port
    }

    /// The name of the called method.
    pub fn method(&self) -> &str {
        self.decl
            .methods
            .get(usize::from(self.method))
            .map(|m| m.name.as_str())
            .unwrap_or("")
    }

    /// The request payload if the call is for method `M`, else `None`.
    pub fn decode<M: ServiceMethod>(&self) -> Result<Option<&M::Request>, PortReceiveError> {
        if self.method() != M::NAME {
            return Ok(None);
        }
        M::Request::view(self.bytes).map(Some)
    }

    /// Sets the response of the call (copied into the transport's response buffer).
    pub fn respond<M: ServiceMethod>(
        &mut self,
        response: &M::Response,
    ) -> Result<(), PortSendError> {
        let size = std::mem::size_of::<M::Response>();
        if size > self.response.len() {
            return Err(PortSendError::TooLarge {
                requested: size,
                max: self.response.len(),
            });
        }
        // SAFETY: `M::Response: PortData` is plain data of `size` bytes; the destination has room.
        let src = unsafe {
            std::slice::from_raw_parts((response as *const M::Response).cast::<u8>(), size)
        };
        self.response[..size].copy_from_slice(src);
        self.response_len = Some(size);
        Ok(())
    }

    /// Whether a response was set.
    pub fn responded(&self) -> Option<usize> {
        self.response_len
    }
}

/// A method of a service type, as code sees it.
pub trait ServiceMethod: 'static {
    /// The method name (as in the service profile).
    const NAME: &'static str;
    /// The request payload (all parameters as one value: a `#[repr(C)]` struct, a primitive, a
    /// slice or `str`).
    type Request: ?Sized + ViewPayload;
    /// The response (`()` for `void`).
    type Response: PortData;
    /// OPRoS `call_type`: blocking by default.
    const BLOCKING: bool = true;
    /// For slice requests, the largest number of elements.
    const MAX_LEN: usize = 1;

    /// The declaration of this method.
    fn decl() -> MethodDecl {
        MethodDecl {
            name: Self::NAME.to_string(),
            request: Self::Request::payload_type(),
            response: <Self::Response as PortPayload>::payload_type(),
            blocking: Self::BLOCKING,
            max_len: Self::MAX_LEN,
        }
    }
}

/// A resolved method of a required port (its index, checked against the declaration).
#[derive(Debug)]
pub struct MethodId<M: ServiceMethod> {
    index: u16,
    _m: PhantomData<fn() -> M>,
}

impl<M: ServiceMethod> Clone for MethodId<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M: ServiceMethod> Copy for MethodId<M> {}

/// An outstanding non-blocking call of method `M`.
#[derive(Debug)]
#[must_use = "a pending call must be polled or cancelled"]
pub struct PendingCall<M: ServiceMethod> {
    id: CallId,
    _m: PhantomData<fn() -> M>,
}

impl<M: ServiceMethod> PendingCall<M> {
    /// The transport's call id.
    pub fn id(&self) -> CallId {
        self.id
    }
}

/// A required service port: calls methods of the one provided port it is connected to.
pub struct RequiredPort {
    raw: Box<dyn RawClient>,
    decl: ServiceDecl,
    component: String,
}

impl RequiredPort {
    pub(crate) fn new(raw: Box<dyn RawClient>, decl: ServiceDecl, component: String) -> Self {
        RequiredPort {
            raw,
            decl,
            component,
        }
    }

    /// Resolves method `M` (by name) and checks its types against the declaration. Do it once,
    /// in `on_initialize`.
    pub fn method<M: ServiceMethod>(&self) -> Result<MethodId<M>, PortOpenError> {
        let err = |reason: String| PortOpenError::Method {
            component: self.component.clone(),
            port: self.decl.name.clone(),
            reason,
        };
        let (index, m) = self
            .decl
            .methods
            .iter()
            .enumerate()
            .find(|(_, m)| m.name == M::NAME)
            .ok_or_else(|| {
                err(format!(
                    "service type '{}' has no method '{}'",
                    self.decl.service_type,
                    M::NAME
                ))
            })?;
        let want = M::decl();
        if m.request.name != want.request.name || m.response.name != want.response.name {
            return Err(err(format!(
                "method '{}' is declared ({}) -> {} but called as ({}) -> {}",
                M::NAME,
                m.request.name,
                m.response.name,
                want.request.name,
                want.response.name
            )));
        }
        Ok(MethodId {
            index: index as u16,
            _m: PhantomData,
        })
    }

    /// Whether a provider is connected right now.
    pub fn is_connected(&self) -> bool {
        self.raw.is_connected()
    }

    /// This port's counters.
    pub fn counters(&self) -> &Arc<PortCounters> {
        self.raw.counters()
    }

    fn send_request<M: ServiceMethod>(
        &mut self,
        m: MethodId<M>,
        request: &M::Request,
    ) -> Result<CallId, PortSendError> {
        let bytes = payload_bytes(request);
        let elem = std::mem::size_of::<<M::Request as PortPayload>::Element>().max(1);
        let len = if <M::Request as PortPayload>::SLICE {
            bytes.len() / elem
        } else {
            1
        };
        let loan = self.raw.loan_request(m.index, len)?;
        if loan.bytes < bytes.len() {
            self.raw.discard_request(loan);
            return Err(PortSendError::TooLarge {
                requested: len,
                max: M::MAX_LEN,
            });
        }
        // SAFETY: the loan has at least `bytes.len()` writable bytes and does not overlap `request`.
        unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), loan.ptr.as_ptr(), bytes.len()) };
        self.raw.send_request(loan, len)
    }

    /// Calls `M` and waits for its response up to `timeout` (OPRoS blocking call).
    pub fn call<M: ServiceMethod>(
        &mut self,
        m: MethodId<M>,
        request: &M::Request,
        timeout: Duration,
    ) -> Result<M::Response, PortCallError> {
        let id = self.send_request(m, request)?;
        let mut out = std::mem::MaybeUninit::<M::Response>::uninit();
        let size = std::mem::size_of::<M::Response>();
        // SAFETY: `out` has `size` bytes; we view them as bytes to be written by the transport.
        let buf = unsafe { std::slice::from_raw_parts_mut(out.as_mut_ptr().cast::<u8>(), size) };
        buf.fill(0);
        let n = self.raw.wait_response(id, buf, timeout)?;
        if n != size {
            return Err(PortCallError::Receive(PortReceiveError::Malformed));
        }
        // SAFETY: all `size` bytes were written (zero-filled, then the response copied in), and
        // `PortData` makes the written pattern a valid value.
        Ok(unsafe { out.assume_init() })
    }

    /// Sends a call of `M` without waiting (OPRoS non-blocking call); poll it with
    /// [`RequiredPort::poll`].
    pub fn call_nonblocking<M: ServiceMethod>(
        &mut self,
        m: MethodId<M>,
        request: &M::Request,
    ) -> Result<PendingCall<M>, PortSendError> {
        let id = self.send_request(m, request)?;
        Ok(PendingCall {
            id,
            _m: PhantomData,
        })
    }

    /// The response of a pending call, if it has arrived. Once `Some` is returned the call is
    /// finished.
    pub fn poll<M: ServiceMethod>(
        &mut self,
        call: &PendingCall<M>,
    ) -> Result<Option<M::Response>, PortCallError> {
        let mut out = std::mem::MaybeUninit::<M::Response>::uninit();
        let size = std::mem::size_of::<M::Response>();
        // SAFETY: `out` has `size` bytes, viewed as bytes to be written.
        let buf = unsafe { std::slice::from_raw_parts_mut(out.as_mut_ptr().cast::<u8>(), size) };
        buf.fill(0);
        match self.raw.poll_response(call.id, buf)? {
            None => Ok(None),
            Some(n) if n == size => {
                // SAFETY: fully written, plain data.
                Ok(Some(unsafe { out.assume_init() }))
            }
            Some(_) => Err(PortCallError::Receive(PortReceiveError::Malformed)),
        }
    }

    /// Forgets a pending call.
    pub fn cancel<M: ServiceMethod>(&mut self, call: PendingCall<M>) {
        self.raw.cancel(call.id);
    }
}

fn payload_bytes<T: ?Sized + PortPayload>(value: &T) -> &[u8] {
    let size = std::mem::size_of_val(value);
    // SAFETY: `value` is plain data (`PortData` elements or str) of `size` bytes.
    unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), size) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[repr(C)]
    #[derive(Clone, Copy)]
    struct Pose {
        x: f64,
        y: f64,
    }
    crate::port_data!(Pose);

    #[test]
    fn payload_names() {
        assert_eq!(<u64 as PortPayload>::payload_type().name, "u64");
        assert_eq!(<[f64] as PortPayload>::payload_type().name, "[f64]");
        assert_eq!(<str as PortPayload>::payload_type().name, "str");
        assert_eq!(<Pose as PortPayload>::payload_type().name, "Pose");
        assert_eq!(<[Pose] as PortPayload>::payload_type().name, "[Pose]");
        assert_eq!(<() as PortPayload>::payload_type().name, "void");
        let p = <Pose as PortPayload>::payload_type();
        assert_eq!((p.element_size, p.element_align, p.slice), (16, 8, false));
    }

    #[test]
    fn views_check_size_alignment_and_utf8() {
        let v: u64 = 7;
        let bytes = v.to_ne_bytes();
        // An 8-byte array on the stack may be misaligned for u64; copy into an aligned value.
        let aligned = [v];
        let b = payload_bytes(&aligned[..]);
        assert_eq!(*<u64 as ViewPayload>::view(b).unwrap(), 7);
        assert!(<u64 as ViewPayload>::view(&bytes[..4]).is_err());
        assert_eq!(<str as ViewPayload>::view(b"hello").unwrap(), "hello");
        assert!(<str as ViewPayload>::view(&[0xff, 0xfe]).is_err());
        let ints = [1i32, 2, 3];
        let b = payload_bytes(&ints[..]);
        assert_eq!(<[i32] as ViewPayload>::view(b).unwrap(), &[1, 2, 3]);
        assert!(<[i32] as ViewPayload>::view(&b[..5]).is_err());
    }

    #[test]
    fn event_get_checks_the_type_name() {
        let t = <u32 as PortPayload>::payload_type();
        let data = [5u32];
        let ev = Event::new(PortId(0), "in", &t, payload_bytes(&data[..]));
        assert_eq!(*ev.get::<u32>().unwrap(), 5);
        assert_eq!(ev.get::<i32>().unwrap_err(), PortReceiveError::Malformed);
    }
}
