//! `opros`: the command-line tool and engine of the OPRoS platform.

mod check;
mod cris_cmd;
mod latency;

use clap::{Parser, Subcommand};

/// The OPRoS robot component platform.
#[derive(Debug, Parser)]
#[command(name = "opros", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Check a profile (component, service, data, composite or application) and everything it
    /// references; print what will run. Exit 0 if it has no errors, 1 otherwise.
    Check(check::CheckArgs),
    /// Bring up robot bases through the common robot interface set (CRIS).
    #[command(subcommand)]
    Cris(cris_cmd::CrisCommand),
    /// Measure the wakeup latency of the platform's periodic executors (a cyclictest counterpart).
    Latency(latency::LatencyArgs),
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("OPROS_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Check(a) => check::run(a),
        Command::Cris(c) => cris_cmd::run(c).map(|()| true),
        Command::Latency(a) => latency::run(a).map(|()| true),
    };
    match result {
        Ok(true) => std::process::ExitCode::SUCCESS,
        Ok(false) => std::process::ExitCode::FAILURE,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
