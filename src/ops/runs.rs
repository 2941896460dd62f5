//! The applications running on this host for this user: one per live supervisor, found by its
//! run directory (`engine::rundir`), with the plan it runs (`plan.json`).

use std::path::PathBuf;

use super::OpsError;
use crate::engine::rundir;

/// One running application.
#[derive(Debug, Clone)]
pub struct Run {
    /// Its namespace (`run<pid>x<hex>`).
    pub namespace: String,
    /// The application's name (its profile's).
    pub application: String,
    /// The supervisor's process id.
    pub supervisor_pid: u32,
    /// The run directory.
    pub dir: PathBuf,
    /// The plan the engines run.
    pub plan: profiles::Plan,
}

impl Run {
    /// The node component `component` runs on, if the plan has it.
    pub fn node_of(&self, component: &str) -> Option<&str> {
        self.plan.component(component).map(|c| c.node.as_str())
    }

    /// The control socket.
    pub fn socket(&self) -> PathBuf {
        self.dir.join("control.sock")
    }

    /// The directory of the engines' logs.
    pub fn logs(&self) -> PathBuf {
        self.dir.join(rundir::LOGS)
    }
}

/// Every application running for this user on this host, in namespace order. A run whose
/// plan cannot be read yet (a supervisor starting) is left out.
pub fn list() -> Vec<Run> {
    rundir::live_runs()
        .into_iter()
        .filter_map(|ns| read(&ns).ok())
        .collect()
}

/// The run of namespace `namespace`.
fn read(namespace: &str) -> Result<Run, OpsError> {
    let dir = rundir::run_dir(namespace).map_err(|e| OpsError::Io {
        what: "find the run directory".into(),
        source: e,
    })?;
    let owner = std::fs::read_to_string(dir.join("owner")).map_err(|e| OpsError::Io {
        what: format!("read {}", dir.join("owner").display()),
        source: e,
    })?;
    let supervisor_pid = owner
        .split_whitespace()
        .next()
        .and_then(|p| p.parse().ok())
        .unwrap_or(0);
    let plan_path = dir.join("plan.json");
    let text = std::fs::read_to_string(&plan_path).map_err(|e| OpsError::Io {
        what: format!("read {}", plan_path.display()),
        source: e,
    })?;
    let plan: profiles::Plan = serde_json::from_str(&text).map_err(|e| OpsError::Run {
        namespace: namespace.to_string(),
        reason: format!("{}: {e}", plan_path.display()),
    })?;
    Ok(Run {
        namespace: namespace.to_string(),
        application: plan.name.clone(),
        supervisor_pid,
        dir,
        plan,
    })
}

/// The running application `app` names: an application name or a namespace. Several runs of
/// one application: the namespace must be given (the error lists them).
pub fn find(app: &str) -> Result<Run, OpsError> {
    let runs = list();
    if let Some(r) = runs.iter().find(|r| r.namespace == app) {
        return Ok(r.clone());
    }
    let named: Vec<&Run> = runs.iter().filter(|r| r.application == app).collect();
    match named.as_slice() {
        [one] => Ok((*one).clone()),
        [] => Err(OpsError::NoSuchRun {
            app: app.to_string(),
            running: runs
                .iter()
                .map(|r| format!("{} ({})", r.application, r.namespace))
                .collect(),
        }),
        several => Err(OpsError::Ambiguous {
            app: app.to_string(),
            namespaces: several.iter().map(|r| r.namespace.clone()).collect(),
        }),
    }
}
