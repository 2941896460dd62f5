//! Operating a running application: the monitoring and control services every component has
//! ([`control`]: attached by the container, served by each engine through its supervisor), the
//! applications running on this host ([`runs`]), and the commands over them — `opros ls`,
//! `top`, `ctl`, `logs` ([`commands`], [`top`]).

pub mod commands;
pub mod control;
pub mod runs;
pub mod top;

/// Why an operations command could not do what it was asked.
#[derive(Debug, thiserror::Error)]
pub enum OpsError {
    /// No running application of that name or namespace.
    #[error(
        "no running application '{app}' for this user on this host ({})",
        if running.is_empty() { "none runs".to_string() } else { format!("running: {}", running.join(", ")) }
    )]
    NoSuchRun {
        /// What was asked for.
        app: String,
        /// What runs.
        running: Vec<String>,
    },
    /// Several runs of one application.
    #[error("'{app}' runs {} times: name one by its namespace ({})", namespaces.len(), namespaces.join(", "))]
    Ambiguous {
        /// The application.
        app: String,
        /// Its runs.
        namespaces: Vec<String>,
    },
    /// A run's files cannot be read.
    #[error("run {namespace}: {reason}")]
    Run {
        /// The run.
        namespace: String,
        /// Why.
        reason: String,
    },
    /// The application has no such component or node.
    #[error("{0}")]
    NotFound(String),
    /// A file or socket operation failed.
    #[error("cannot {what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The error.
        source: std::io::Error,
    },
    /// The control channel failed.
    #[error("run {namespace}: control channel: {reason}")]
    Channel {
        /// The run.
        namespace: String,
        /// Why.
        reason: String,
    },
    /// The supervisor or the engine refused the request.
    #[error("{0}")]
    Refused(String),
}
