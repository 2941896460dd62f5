//! Port errors: small `Copy` enums for the hot path ([`PortSendError`], [`PortReceiveError`],
//! [`PortCallError`], combined into [`PortError`]), and the descriptive [`PortOpenError`] of the
//! cold path that opens a port.

use super::decl::{PortDirection, PortKind};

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
