//! The connection-resolution every `open_*` of every backend starts with: the port as an
//! [`Endpoint`], its direction and kind checked against the table, and what the table says it
//! connects to. Each function returns what the backend needs to open the port.

use rt_executor::port::{
    InputPolicy, PortDecl, PortDirection, PortKind, PortOpenError, ServiceDecl,
};

use super::open_err;
use crate::table::{ConnectionTable, Endpoint, check_policy};

/// An input: the port, its policy and the outputs connected to it.
pub(crate) struct Input {
    pub me: Endpoint,
    pub policy: InputPolicy,
    pub outputs: Vec<Endpoint>,
}

/// A provided service port: the port and its callers (sorted: the index is the caller id).
pub(crate) struct Provided {
    pub me: Endpoint,
    pub callers: Vec<Endpoint>,
}

/// A required service port: the port, the one provided port it calls, and its caller id there.
pub(crate) struct Required {
    pub me: Endpoint,
    pub provided: Endpoint,
    pub caller: u16,
}

/// A port connected as another kind than it is declared is refused.
fn check_kind(table: &ConnectionTable, me: &Endpoint, kind: PortKind) -> Result<(), PortOpenError> {
    for c in table.connections() {
        if (c.from == *me || c.to == *me) && c.kind != kind {
            return Err(open_err(
                me,
                format!(
                    "the port is declared as a {kind:?} port but connected as a {:?} port",
                    c.kind
                ),
            ));
        }
    }
    Ok(())
}

/// An input that must be woken, or a provided port, needs the port service thread.
fn check_thread(me: &Endpoint, thread_running: bool) -> Result<(), PortOpenError> {
    if thread_running {
        Ok(())
    } else {
        Err(open_err(
            me,
            "the port service thread is stopped: an input that must be woken cannot be opened",
        ))
    }
}

/// Resolves the output `component.decl`: the port.
pub(crate) fn output(
    table: &ConnectionTable,
    component: &str,
    decl: &PortDecl,
) -> Result<Endpoint, PortOpenError> {
    let me = Endpoint::new(component, &decl.name);
    if decl.direction != PortDirection::Output {
        return Err(open_err(&me, "not an output"));
    }
    check_kind(table, &me, decl.kind)?;
    Ok(me)
}

/// Resolves the input `component.decl`; `woken` when it is opened with a `Wake`.
pub(crate) fn input(
    table: &ConnectionTable,
    component: &str,
    decl: &PortDecl,
    woken: bool,
    thread_running: bool,
) -> Result<Input, PortOpenError> {
    let me = Endpoint::new(component, &decl.name);
    if decl.direction != PortDirection::Input {
        return Err(open_err(&me, "not an input"));
    }
    check_kind(table, &me, decl.kind)?;
    let policy = table.input_policy(&me, Some(decl));
    check_policy(&me, policy).map_err(|e| open_err(&me, e.to_string()))?;
    if woken {
        check_thread(&me, thread_running)?;
    }
    Ok(Input {
        outputs: table.outputs_of(&me).to_vec(),
        policy,
        me,
    })
}

/// Resolves the provided service port `component.decl`.
pub(crate) fn provided(
    table: &ConnectionTable,
    component: &str,
    decl: &ServiceDecl,
    thread_running: bool,
) -> Result<Provided, PortOpenError> {
    let me = Endpoint::new(component, &decl.name);
    if decl.direction != PortDirection::Provided {
        return Err(open_err(&me, "not a provided service port"));
    }
    check_kind(table, &me, PortKind::Service)?;
    check_thread(&me, thread_running)?;
    Ok(Provided {
        callers: table.callers_of(&me).to_vec(),
        me,
    })
}

/// The error of a required port that is not a required port.
pub(crate) fn not_required(me: &Endpoint) -> PortOpenError {
    open_err(me, "not a required service port")
}

/// Resolves the required service port `component.decl`.
pub(crate) fn required(
    table: &ConnectionTable,
    component: &str,
    decl: &ServiceDecl,
) -> Result<Required, PortOpenError> {
    let me = Endpoint::new(component, &decl.name);
    if decl.direction != PortDirection::Required {
        return Err(not_required(&me));
    }
    check_kind(table, &me, PortKind::Service)?;
    let Some(provided) = table.provider_of(&me).cloned() else {
        return Err(open_err(
            &me,
            "the required port is not connected to a provided port (it must be connected to \
             exactly one)",
        ));
    };
    let caller = table
        .callers_of(&provided)
        .iter()
        .position(|c| *c == me)
        .unwrap_or(0) as u16;
    Ok(Required {
        me,
        provided,
        caller,
    })
}
