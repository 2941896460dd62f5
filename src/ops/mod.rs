//! The operations commands: what a user asks of a running application (`echo`, `hz`,
//! `record`), of a recording (`replay`) and of a profile (`graph`).

pub mod graph;
pub mod record;
pub mod tap;

use std::path::PathBuf;

/// A running application as the operations commands see it.
#[derive(Debug, Clone)]
pub struct RunInfo {
    /// Its shared-memory namespace.
    pub namespace: String,
    /// Its run directory.
    pub dir: PathBuf,
    /// The plan its supervisor wrote.
    pub plan: profiles::plan::Plan,
}

/// The run named `app` (its namespace).
pub fn find_run(app: &str) -> Result<RunInfo, OpsError> {
    let dir = crate::engine::rundir::run_dir(app).map_err(|e| OpsError::NoRun {
        app: app.to_string(),
        why: e.to_string(),
    })?;
    let path = dir.join("plan.json");
    let plan = crate::engine::node::read_plan(&path).map_err(|e| OpsError::NoRun {
        app: app.to_string(),
        why: e.to_string(),
    })?;
    Ok(RunInfo {
        namespace: app.to_string(),
        dir,
        plan,
    })
}

/// An operations command failed.
#[derive(Debug, thiserror::Error)]
pub enum OpsError {
    /// No such run.
    #[error("no running application '{app}': {why}")]
    NoRun {
        /// What was asked for.
        app: String,
        /// Why it was not found.
        why: String,
    },
    /// A port is not written `COMPONENT.PORT`.
    #[error("'{0}' is not a port: write COMPONENT.PORT")]
    BadPort(String),
    /// The application has no such component.
    #[error("application '{app}' has no component '{component}' (it has: {known})")]
    NoComponent {
        /// The application.
        app: String,
        /// The component asked for.
        component: String,
        /// Its components.
        known: String,
    },
    /// The component has no such port.
    #[error("component '{component}' has no port '{port}' (it has: {known})")]
    NoPort {
        /// The component.
        component: String,
        /// The port asked for.
        port: String,
        /// Its ports.
        known: String,
    },
    /// The port cannot be tapped.
    #[error("{port} cannot be tapped: {why}")]
    NotTappable {
        /// `component.port`.
        port: String,
        /// Why.
        why: String,
    },
    /// The tap failed.
    #[error(transparent)]
    Tap(shm_ports::TapError),
    /// The sender stopped while the command read it.
    #[error("the sender of {0} is gone (its engine stopped)")]
    SenderGone(String),
    /// `hz` saw too few samples to measure.
    #[error("{port}: {samples} samples in {window}, at least two consecutive ones are needed")]
    TooFewSamples {
        /// `component.port`.
        port: String,
        /// Samples seen.
        samples: usize,
        /// The window.
        window: String,
    },
    /// An MCAP file cannot be written or read.
    #[error("{path}: {message}")]
    Mcap {
        /// The file.
        path: String,
        /// What failed.
        message: String,
    },
    /// A file cannot be written.
    #[error("cannot write {path}")]
    Write {
        /// The file.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A file cannot be read.
    #[error("cannot read {path}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// JSON output failed.
    #[error("cannot write JSON")]
    Json(#[source] serde_json::Error),
}
