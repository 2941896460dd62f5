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

/// Runs the check. `Ok(false)` means the profile has errors (already printed).
pub fn run(args: CheckArgs) -> anyhow::Result<bool> {
    match profiles::check_file(&args.file) {
        Ok(outcome) => {
            if args.json {
                for d in &outcome.diagnostics {
                    eprintln!("{d}");
                }
                match &outcome.plan {
                    Some(plan) => println!("{}", serde_json::to_string_pretty(plan)?),
                    None => println!("{}", serde_json::to_string_pretty(&outcome.profile)?),
                }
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
