//! The engine: `opros run` (the supervisor) and `opros engine` (one process per node).
//!
//! # Process model
//!
//! `opros run app.xml` loads, checks and lowers the application profile into a plan, writes the
//! plan as JSON, then starts one engine process per `node_id` — the same host binary,
//! re-executed with the hidden `engine` subcommand, so that it has the same component registry.
//! An engine reads only that plan and the registry, never a profile: the plan carries the
//! components, their ports with payload types by canonical name, the service methods and the
//! connection table ([`profiles::Plan`]). Every engine builds its ports from the application's
//! whole connection table ([`connections`]), instantiates the components of its node, and
//! talks to the supervisor over a Unix socket with a line protocol ([`protocol`]):
//!
//! ```text
//! engine → supervisor   hello <node> <pid> | ready | started | failed <reason> | stopped
//! supervisor → engine   start | stop
//! ```
//!
//! The supervisor waits until every engine has initialised its components (`ready`), then starts
//! them all; the run is up. On SIGINT/SIGTERM or at the end of `--for` it stops the nodes one by
//! one in reverse order (each engine stops and destroys its components in reverse order, writes
//! its report and exits 0), merges the reports and exits 0.
//!
//! # Several hosts
//!
//! Nodes with a `host` attribute (profiles README, `nodes/node`) run on that host. `opros run
//! app.xml` on a machine runs the nodes without `host` and those whose host names this machine
//! (its host name, or a name or address that resolves to one of its non-loopback addresses);
//! `opros run app.xml --host NAME` runs exactly the nodes whose host is `NAME`. Start one
//! supervisor per host with the same profile — terminal 1 / terminal 2:
//!
//! ```text
//! base-pc (10.0.0.1)$ opros run robot.xml            # nodes with host="10.0.0.1" (and none)
//! arm-pc  (10.0.0.2)$ opros run robot.xml --host 10.0.0.2
//! ```
//!
//! Each supervisor starts, watches, restarts and stops its own nodes only and lists the others
//! as remote (`remote_nodes` in the report). Connections the plan marks `zenoh` (both ends on
//! different hosts, or `transport zenoh`) go over Zenoh, the others over shared memory, through
//! `shm_ports::RoutedPorts`. An engine with a Zenoh connection opens one peer session: no
//! scouting, endpoints from [`mesh`] (node `i` listens on `base + i`, `base` derived from the
//! application name unless `--zenoh-port BASE`; of each pair of nodes exactly one connects, and
//! Zenoh retries until the other answers, so hosts may start in any order), keys scoped by the
//! application name. Components must expect a peer on another host to come and go: calls to it
//! fail with `NoProvider` while it is away, and samples sent before its inputs are connected are
//! not delivered. The report of each node lists the engines its session saw (`zenoh.peers`).
//!
//! # Supervision
//!
//! The supervisor ([`supervisor::run`]) decides what runs here, spawns the engines, watches them
//! and reports. It waits on every engine process (`waitpid` in a thread per child), so it learns
//! of a crash at once. A crashed engine is restarted per its node's restart policy (`never`, or
//! `on-failure` with a backoff and a limit); its components go through initialise and start
//! again, and every other node keeps running untouched. An engine whose supervisor dies sees the
//! socket close and stops its components.

//!
//! # Errors
//!
//! Every step returns a typed error naming what failed ([`supervisor::RunError`],
//! [`node::EngineError`], [`DeclError`]); the command line prints them with their causes.

mod decls;
pub mod node;
pub mod protocol;
pub mod report;
mod routes;
pub mod rundir;
pub mod security;
pub mod supervisor;

pub use decls::{DeclError, port_decls};
pub use routes::{connections, host_is_here, mesh};

/// An error and its causes on one line, `outer: cause: cause` (the form `opros` prints).
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        out.push_str(": ");
        out.push_str(&s.to_string());
        source = s.source();
    }
    out
}
