//! The component model: the [`Component`] trait and its errors. What a component sees of the
//! engine while a callback runs is its [`Context`].

use crate::context::Context;
use crate::lifecycle::Callback;
use crate::port::{
    Event, PortCallError, PortError, PortOpenError, PortReceiveError, PortSendError, ServiceRequest,
};
use crate::time::MonoTime;

/// What a callback returns.
pub type ComponentResult = Result<(), ComponentError>;

/// A callback's failure. Any error moves the component to Error and calls `on_error`.
///
/// `Failed` and `Port` carry no heap data, so returning them from `on_execute` allocates
/// nothing; `Other` boxes any error for cold paths (initialisation, device setup).
#[derive(Debug)]
pub enum ComponentError {
    /// A failure described by a static message.
    Failed(&'static str),
    /// A port operation failed.
    Port(PortError),
    /// The callback panicked (set by the engine, which caught the panic).
    Panicked,
    /// Any other error.
    Other(Box<dyn std::error::Error + Send + Sync>),
}

impl ComponentError {
    /// Wraps any error.
    pub fn other(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        ComponentError::Other(Box::new(e))
    }
}

impl std::fmt::Display for ComponentError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ComponentError::Failed(m) => f.write_str(m),
            ComponentError::Port(e) => write!(f, "port error: {e}"),
            ComponentError::Panicked => f.write_str("panicked"),
            ComponentError::Other(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for ComponentError {}

impl From<&'static str> for ComponentError {
    fn from(m: &'static str) -> Self {
        ComponentError::Failed(m)
    }
}
impl From<String> for ComponentError {
    fn from(m: String) -> Self {
        ComponentError::Other(m.into())
    }
}
impl From<PortError> for ComponentError {
    fn from(e: PortError) -> Self {
        ComponentError::Port(e)
    }
}
impl From<PortSendError> for ComponentError {
    fn from(e: PortSendError) -> Self {
        ComponentError::Port(e.into())
    }
}
impl From<PortReceiveError> for ComponentError {
    fn from(e: PortReceiveError) -> Self {
        ComponentError::Port(e.into())
    }
}
impl From<PortCallError> for ComponentError {
    fn from(e: PortCallError) -> Self {
        ComponentError::Port(e.into())
    }
}
impl From<PortOpenError> for ComponentError {
    fn from(e: PortOpenError) -> Self {
        ComponentError::Other(Box::new(e))
    }
}
impl From<crate::properties::PropertyError> for ComponentError {
    fn from(e: crate::properties::PropertyError) -> Self {
        ComponentError::Other(Box::new(e))
    }
}

/// What went wrong, handed to `on_error`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fault {
    /// The callback that failed.
    pub callback: Callback,
    /// Its error message, or the panic payload.
    pub reason: String,
    /// Whether it panicked (rather than returned an error).
    pub panicked: bool,
    /// When it was caught.
    pub at: MonoTime,
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.panicked {
            write!(f, "{} panicked: {}", self.callback, self.reason)
        } else {
            write!(f, "{} failed: {}", self.callback, self.reason)
        }
    }
}

/// A robot software component.
///
/// Every callback but `on_execute` has a default that succeeds. Callbacks of one component never
/// run concurrently: the engine guarantees it, so a component needs no locks for its own state.
/// In steady state (`on_execute`, `on_update`, `on_event`, `on_request` of an Active component)
/// a component should not allocate, lock or log; the platform's own code on that path does none
/// of these.
pub trait Component: Send + 'static {
    /// Created → Ready: open ports, read properties, allocate what the cycle needs.
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        let _ = ctx;
        Ok(())
    }
    /// Ready/Inactive → Active.
    fn on_start(&mut self, ctx: &mut Context) -> ComponentResult {
        let _ = ctx;
        Ok(())
    }
    /// Phase 1 of a cycle (periodic), one iteration (non-periodic), or one trigger (passive).
    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult;
    /// Phase 2 of a cycle: runs after every member's `on_execute` of the same cycle.
    fn on_update(&mut self, ctx: &mut Context) -> ComponentResult {
        let _ = ctx;
        Ok(())
    }
    /// An event arrived on one of the component's event inputs.
    fn on_event(&mut self, ctx: &mut Context, event: &Event<'_>) -> ComponentResult {
        let _ = (ctx, event);
        Ok(())
    }
    /// A call arrived on one of the component's provided service ports. Set the response with
    /// [`ServiceRequest::respond`]; a call left without response fails at the caller.
    fn on_request(
        &mut self,
        ctx: &mut Context,
        request: &mut ServiceRequest<'_>,
    ) -> ComponentResult {
        let _ = (ctx, request);
        Err(ComponentError::Failed("this component provides no service"))
    }
    /// Active → Inactive.
    fn on_stop(&mut self, ctx: &mut Context) -> ComponentResult {
        let _ = ctx;
        Ok(())
    }
    /// Entered Error because a callback failed (`fault` says which and why).
    fn on_error(&mut self, ctx: &mut Context, fault: &Fault) -> ComponentResult {
        let _ = (ctx, fault);
        Ok(())
    }
    /// Error → Ready: reconnect, re-arm.
    fn on_recover(&mut self, ctx: &mut Context) -> ComponentResult {
        let _ = ctx;
        Ok(())
    }
    /// → Destroyed: release what `on_initialize` took.
    fn on_destroy(&mut self, ctx: &mut Context) -> ComponentResult {
        let _ = ctx;
        Ok(())
    }
    /// Someone (`opros ctl APP COMPONENT set KEY=VALUE`, or [`crate::Container::set_property`])
    /// asks to change property `name` to `value` while the component runs. Called between
    /// callbacks, never during one, on the thread that asked (not a realtime thread);
    /// `ctx.properties()` still holds the old value. `Ok`: the change is accepted and stored
    /// in the context's properties; `Err`: refused, the property keeps its value and the asker
    /// gets the error's text. The default accepts every change: a component that reads its
    /// properties only in `on_initialize` sees it at its next initialisation.
    fn on_property_changed(
        &mut self,
        ctx: &mut Context,
        name: &str,
        value: &str,
    ) -> ComponentResult {
        let _ = (ctx, name, value);
        Ok(())
    }
}
