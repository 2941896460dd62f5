//! The component lifecycle of the OPRoS paper, as a pure state machine.
//!
//! ```text
//!             initialize            start
//!   Created ─────────────▶ Ready ─────────▶ Active ◀──┐
//!      │                   ▲  │              │ stop   │ start
//!      │                   │  │              ▼        │
//!      │           recover │  │           Inactive ───┘
//!      │                   │  │              │
//!      │      (any failed callback) ──▶ Error │
//!      │                   │                  │
//!      └── destroy ────────┴──── destroy ─────┴──▶ Destroyed
//! ```
//!
//! * `initialize` (Created → Ready) calls `on_initialize`.
//! * `start` (Ready or Inactive → Active) calls `on_start`.
//! * `stop` (Active → Inactive) calls `on_stop`.
//! * `recover` (Error → Ready) calls `on_recover`.
//! * `destroy` (Created, Ready, Inactive or Error → Destroyed) calls `on_destroy`. An Active
//!   component must be stopped first.
//! * A callback that returns an error or panics moves the component to Error and calls `on_error`
//!   (also for `on_execute`, `on_update`, `on_event` and `on_request` of an Active component).
//!   A failing `on_recover` leaves the component in Error. A failing `on_destroy` is reported, and
//!   the component is Destroyed all the same: nothing else can be done with it.
//! * A request that is illegal in the current state returns [`LifecycleError::Illegal`] and
//!   changes nothing.

use serde::{Deserialize, Serialize};

/// A lifecycle state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum State {
    /// Constructed, not yet initialised.
    Created = 0,
    /// Initialised (`on_initialize` succeeded) or recovered; not running.
    Ready = 1,
    /// Started: receives `on_execute`/`on_update` and events.
    Active = 2,
    /// Stopped after having been active.
    Inactive = 3,
    /// A callback failed; waits for `recover` or `destroy`.
    Error = 4,
    /// `on_destroy` ran; the component is gone.
    Destroyed = 5,
}

impl State {
    /// All states, in declaration order.
    pub const ALL: [State; 6] = [
        State::Created,
        State::Ready,
        State::Active,
        State::Inactive,
        State::Error,
        State::Destroyed,
    ];

    /// Inverse of `as u8`.
    pub fn from_u8(v: u8) -> Option<State> {
        State::ALL.get(usize::from(v)).copied()
    }

    /// Lower-case name (`created`, `ready`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            State::Created => "created",
            State::Ready => "ready",
            State::Active => "active",
            State::Inactive => "inactive",
            State::Error => "error",
            State::Destroyed => "destroyed",
        }
    }
}

impl std::fmt::Display for State {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A lifecycle request made from outside the component.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Request {
    /// Created → Ready, calls `on_initialize`.
    Initialize,
    /// Ready/Inactive → Active, calls `on_start`.
    Start,
    /// Active → Inactive, calls `on_stop`.
    Stop,
    /// Error → Ready, calls `on_recover`.
    Recover,
    /// Created/Ready/Inactive/Error → Destroyed, calls `on_destroy`.
    Destroy,
}

impl Request {
    /// All requests, in declaration order.
    pub const ALL: [Request; 5] = [
        Request::Initialize,
        Request::Start,
        Request::Stop,
        Request::Recover,
        Request::Destroy,
    ];

    /// Name of the callback this request runs.
    pub fn callback(self) -> Callback {
        match self {
            Request::Initialize => Callback::Initialize,
            Request::Start => Callback::Start,
            Request::Stop => Callback::Stop,
            Request::Recover => Callback::Recover,
            Request::Destroy => Callback::Destroy,
        }
    }
}

impl std::fmt::Display for Request {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Request::Initialize => "initialize",
            Request::Start => "start",
            Request::Stop => "stop",
            Request::Recover => "recover",
            Request::Destroy => "destroy",
        })
    }
}

/// Every callback of a component, for traces, errors and statistics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Callback {
    /// `on_initialize`
    Initialize,
    /// `on_start`
    Start,
    /// `on_execute`
    Execute,
    /// `on_update`
    Update,
    /// `on_event`
    Event,
    /// `on_request`
    Request,
    /// `on_stop`
    Stop,
    /// `on_error`
    Error,
    /// `on_recover`
    Recover,
    /// `on_destroy`
    Destroy,
}

impl Callback {
    /// The method name (`on_execute`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            Callback::Initialize => "on_initialize",
            Callback::Start => "on_start",
            Callback::Execute => "on_execute",
            Callback::Update => "on_update",
            Callback::Event => "on_event",
            Callback::Request => "on_request",
            Callback::Stop => "on_stop",
            Callback::Error => "on_error",
            Callback::Recover => "on_recover",
            Callback::Destroy => "on_destroy",
        }
    }
}

impl std::fmt::Display for Callback {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Where a request leads: the state on success, and the state when its callback fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transition {
    /// The state after a successful callback.
    pub on_success: State,
    /// The state after a failed (error or panic) callback.
    pub on_failure: State,
}

/// The transition table: `None` if `request` is illegal in `from`.
pub fn transition(from: State, request: Request) -> Option<Transition> {
    use Request as R;
    use State as S;
    let t = |on_success, on_failure| {
        Some(Transition {
            on_success,
            on_failure,
        })
    };
    match (from, request) {
        (S::Created, R::Initialize) => t(S::Ready, S::Error),
        (S::Ready | S::Inactive, R::Start) => t(S::Active, S::Error),
        (S::Active, R::Stop) => t(S::Inactive, S::Error),
        (S::Error, R::Recover) => t(S::Ready, S::Error),
        (S::Created | S::Ready | S::Inactive | S::Error, R::Destroy) => {
            t(S::Destroyed, S::Destroyed)
        }
        _ => None,
    }
}

/// Why a lifecycle request did not lead where it was meant to.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LifecycleError {
    /// The request is not allowed in the current state; nothing changed.
    #[error("component '{component}': cannot {request} in state {state}")]
    Illegal {
        /// The component.
        component: String,
        /// The refused request.
        request: Request,
        /// Its state, unchanged.
        state: State,
    },
    /// The callback failed (returned an error or panicked); the component went to `state`.
    #[error("component '{component}': {callback} failed: {reason}; now {state}")]
    CallbackFailed {
        /// The component.
        component: String,
        /// The failing callback.
        callback: Callback,
        /// What it said (error message or panic payload).
        reason: String,
        /// The state it is in now.
        state: State,
    },
    /// No component of that name.
    #[error("no component named '{0}'")]
    NoSuchComponent(String),
    /// The component is held by its executor and did not become free in time.
    #[error(
        "component '{component}' stayed busy for {waited_ms} ms; request {request} not applied"
    )]
    Busy {
        /// The component.
        component: String,
        /// The request that was not applied.
        request: Request,
        /// How long the request waited.
        waited_ms: u64,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_round_trips_through_u8() {
        for s in State::ALL {
            assert_eq!(State::from_u8(s as u8), Some(s));
        }
        assert_eq!(State::from_u8(6), None);
    }

    #[test]
    fn active_cannot_be_destroyed_without_stop() {
        assert!(transition(State::Active, Request::Destroy).is_none());
    }
}
