//! Services: methods as code sees them ([`ServiceMethod`]), the required port that calls them
//! ([`RequiredPort`], blocking and non-blocking calls), and the [`ServiceRequest`] that
//! `on_request` receives on a provided port.

use std::marker::PhantomData;
use std::sync::Arc;
use std::time::Duration;

use super::decl::{MethodDecl, ServiceDecl};
use super::error::{PortCallError, PortOpenError, PortReceiveError, PortSendError};
use super::payload::{PortData, PortPayload, payload_bytes};
use super::raw::{CallId, PortCounters, RawClient};
use super::typed::{PortId, ViewPayload};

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

impl ServiceDecl {
    /// Adds method `M`.
    pub fn method<M: ServiceMethod>(mut self) -> ServiceDecl {
        self.methods.push(M::decl());
        self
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

    /// Waits up to `timeout` for the response of a pending call, the way a blocking call waits
    /// (the transport's wait: spinning briefly, then sleeping until the provider's answer wakes
    /// it, not polling in fixed steps). The call is finished either way: on an error
    /// ([`PortCallError::Timeout`], [`PortCallError::NoProvider`], ...) it is forgotten, and a
    /// late response is discarded.
    pub fn wait<M: ServiceMethod>(
        &mut self,
        call: PendingCall<M>,
        timeout: Duration,
    ) -> Result<M::Response, PortCallError> {
        let mut out = std::mem::MaybeUninit::<M::Response>::uninit();
        let size = std::mem::size_of::<M::Response>();
        // SAFETY: `out` has `size` bytes, viewed as bytes to be written by the transport.
        let buf = unsafe { std::slice::from_raw_parts_mut(out.as_mut_ptr().cast::<u8>(), size) };
        buf.fill(0);
        let r = self.raw.wait_response(call.id, buf, timeout);
        if r.is_err() {
            // Transports forget a call that timed out; make sure none keeps it.
            self.raw.cancel(call.id);
        }
        match r? {
            n if n == size => {
                // SAFETY: fully written (zero-filled, then the response copied in), plain data.
                Ok(unsafe { out.assume_init() })
            }
            _ => Err(PortCallError::Receive(PortReceiveError::Malformed)),
        }
    }

    /// Forgets a pending call.
    pub fn cancel<M: ServiceMethod>(&mut self, call: PendingCall<M>) {
        self.raw.cancel(call.id);
    }
}
