//! `opros check FILE`: loads any OPRoS profile with everything it references and validates it
//! as `opros run` would ([`crate::validate`]: the same function, so the same messages).
//!
//! On success it prints the warnings and what will run (nodes, executors, members,
//! connections) and exits 0; on failure it prints every diagnostic with file, line and column
//! and exits 1.

use std::path::PathBuf;

use rt_executor::registry::Registry;

use crate::validate;

/// Options of `opros check`.
#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// A component, service, data, composite or application profile.
    pub file: PathBuf,
    /// Print the deployment plan as JSON (applications and composites).
    #[arg(long)]
    pub json: bool,
    /// A directory of components, searched for a reference that names a bare file
    /// (`<reference>OneComp.xml</reference>`) not found beside its profile: `DIR/OneComp.xml`,
    /// `DIR/OneComp/profile/OneComp.xml` (an OPRoS workspace), ... Repeatable; searched before
    /// the directories of `OPROS_COMPONENT_PATH` (separated by `:`).
    #[arg(long = "components", value_name = "DIR")]
    pub components: Vec<PathBuf>,
    /// Check for the supervisor of host NAME, as `opros run --host NAME` runs it (which nodes
    /// run here, whose cores are checked).
    #[arg(long, value_name = "NAME")]
    pub host: Option<String>,
    /// Take the components' execution times for the schedulability check from this run
    /// report (`opros run --report`: the largest `on_execute` + `on_update` seen) instead of
    /// their declared budgets.
    #[arg(long, value_name = "REPORT.json")]
    pub wcet_from: Option<PathBuf>,
}

/// The check ran but its result could not be printed.
#[derive(Debug, thiserror::Error)]
#[error("cannot serialise the plan")]
pub struct CheckError(#[source] serde_json::Error);

/// Runs the check. `Ok(false)` means the profile has errors (already printed).
pub fn run(args: CheckArgs, registry: &Registry) -> Result<bool, CheckError> {
    let options = validate::load_options(&args.components);
    let request = validate::Request {
        file: &args.file,
        options: &options,
        registry,
        host: args.host.as_deref(),
    };
    let wcet = match &args.wcet_from {
        Some(p) => match crate::schedulability::Wcet::from_report(p) {
            Ok(w) => w,
            Err(e) => {
                eprintln!("error: --wcet-from {e}");
                return Ok(false);
            }
        },
        None => crate::schedulability::Wcet::default(),
    };
    match validate::validate(request) {
        Ok(v) => {
            let analysis = crate::schedulability::of_validated(&v, &wcet);
            let outcome = v.outcome;
            if args.json {
                for d in &outcome.diagnostics {
                    eprintln!("{d}");
                }
                let json = match &outcome.plan {
                    Some(plan) => serde_json::to_string_pretty(plan),
                    None => serde_json::to_string_pretty(&outcome.profile),
                };
                println!("{}", json.map_err(CheckError)?);
            } else {
                println!("{outcome}");
                if let Some(a) = &analysis {
                    println!("{a}");
                }
            }
            let Some(a) = analysis.filter(|a| a.unschedulable()) else {
                return Ok(true);
            };
            if let Some(plan) = &outcome.plan {
                for d in a.diagnostics(plan, profiles::Severity::Error) {
                    eprintln!("{d}");
                }
            }
            Ok(false)
        }
        Err(e) => {
            eprintln!("{e}");
            Ok(false)
        }
    }
}
