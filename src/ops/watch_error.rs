//! The errors of the commands that watch ports.

/// Watching a port (`echo`, `hz`, `record`, `replay`) failed.
#[derive(Debug, thiserror::Error)]
pub enum WatchError {
    /// The run cannot be found or read.
    #[error(transparent)]
    Run(#[from] super::OpsError),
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
