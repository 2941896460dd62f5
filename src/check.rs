//! `opros check FILE`: loads any OPRoS profile with everything it references and checks it.
//!
//! On success it prints the warnings and what will run (nodes, executors, members,
//! connections) and exits 0; on failure it prints every diagnostic with file, line and column
//! and exits 1.

use std::path::PathBuf;

/// Options of `opros check`.
#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// A component, service, data, composite or application profile.
    pub file: PathBuf,
    /// Print the deployment plan as JSON (applications and composites).
    #[arg(long)]
    pub json: bool,
}

/// The check ran but its result could not be printed.
#[derive(Debug, thiserror::Error)]
#[error("cannot serialise the plan")]
pub struct CheckError(#[source] serde_json::Error);

/// Runs the check. `Ok(false)` means the profile has errors (already printed).
pub fn run(args: CheckArgs) -> Result<bool, CheckError> {
    match profiles::check_file(&args.file) {
        Ok(outcome) => {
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
            }
            Ok(true)
        }
        Err(e) => {
            eprintln!("{e}");
            Ok(false)
        }
    }
}
