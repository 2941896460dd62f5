//! What `opros run` takes ([`RunArgs`]) and how it fails ([`RunError`]).

use std::path::PathBuf;
use std::time::Duration;

/// Options of `opros run`.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// The application (or composite) profile to run.
    pub file: PathBuf,
    /// Stop after this long (`5s`, `1m`); without it, run until SIGINT/SIGTERM.
    #[arg(long = "for", value_parser = humantime::parse_duration)]
    pub for_: Option<Duration>,
    /// Write the run report (JSON) here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// How long engines may take to initialise their components.
    #[arg(long, default_value = "30s", value_parser = humantime::parse_duration)]
    pub init_timeout: Duration,
    /// Run the nodes whose `host` is NAME (default: the nodes without `host`, and those whose
    /// host names this machine: its host name, or one of its addresses). Start one supervisor
    /// per host, each with the same profile.
    #[arg(long, value_name = "NAME")]
    pub host: Option<String>,
    /// A directory of components, searched for a reference that names a bare file not found
    /// beside its profile (as `opros check --components`). Repeatable; before
    /// `OPROS_COMPONENT_PATH`.
    #[arg(long = "components", value_name = "DIR")]
    pub components: Vec<PathBuf>,
    /// Base of the Zenoh ports between hosts: node i of the application listens on BASE + i
    /// (default: 17000 + 10 × (a hash of the application name mod 1000)). Every host must
    /// use the same.
    #[arg(long, value_name = "BASE")]
    pub zenoh_port: Option<u16>,
    /// TLS with mutual authentication between hosts, and access control by host, with the
    /// certificates in DIR: `ca.pem`, and `<host>.pem`, `<host>.key` of this host's nodes (as
    /// `opros certs --out DIR HOST...` writes them; see SECURITY.md).
    #[arg(long, value_name = "DIR")]
    pub certs: Option<PathBuf>,
    /// Run an application whose hosts are not on loopback without TLS: plain TCP, no
    /// authentication, no access control. Said in the run report.
    #[arg(long)]
    pub insecure: bool,
    /// Run an application the schedulability check finds unschedulable (see `opros check`):
    /// its verdict is printed as warnings.
    #[arg(long)]
    pub force: bool,
}

/// Why `opros run` could not run an application. (Problems in the profiles are diagnostics:
/// `run` prints them and returns `Ok(false)`.)
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The profile is not an application or composite.
    #[error("{}: a {kind} cannot be run; run an application or composite component profile", file.display())]
    NotDeployable {
        /// The profile.
        file: PathBuf,
        /// Its kind.
        kind: String,
    },
    /// The links between hosts would not be protected as asked.
    #[error(transparent)]
    Security(#[from] crate::engine::security::SecurityError),
    /// The control token could not be made (`getrandom`).
    #[error("cannot make the control token")]
    Token(#[source] std::io::Error),
    /// A file or socket of the run could not be made.
    #[error("cannot {what} {}", path.display())]
    File {
        /// What was tried (`create`, `write`, `listen on`).
        what: &'static str,
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The plan or the report could not be serialised.
    #[error("cannot serialise the {what}")]
    Serialize {
        /// `plan` or `report`.
        what: &'static str,
        /// Why.
        source: serde_json::Error,
    },
    /// The signal handlers could not be installed.
    #[error("cannot install the signal handlers")]
    Signals(#[source] std::io::Error),
    /// The host binary (re-executed as the engines) cannot be found.
    #[error("cannot find the host binary")]
    HostBinary(#[source] std::io::Error),
    /// An engine process could not be started.
    #[error("cannot start the engine of node {node}")]
    Spawn {
        /// The node.
        node: String,
        /// Why.
        source: std::io::Error,
    },
}
