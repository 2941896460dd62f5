//! The command line.

use clap::{Parser, Subcommand};
use rt_executor::registry::Registry;

use crate::{check, cris_cmd, engine, latency, new};

/// The OPRoS robot component platform.
#[derive(Debug, Parser)]
#[command(name = "opros", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run an application profile: one engine process per node, supervised.
    Run(engine::supervisor::RunArgs),
    /// Check a profile (component, service, data, composite or application) and everything it
    /// references; print what will run. Exit 0 if it has no errors, 1 otherwise.
    Check(check::CheckArgs),
    /// List the component types this host binary can instantiate.
    Components,
    /// Create a crate with a component skeleton, its profiles and a host binary.
    New(new::NewArgs),
    /// Bring up robot bases through the common robot interface set (CRIS).
    #[command(subcommand)]
    Cris(cris_cmd::CrisCommand),
    /// Measure the wakeup latency of the platform's periodic executors (a cyclictest counterpart).
    Latency(latency::LatencyArgs),
    /// The engine process of one node (started by `opros run`).
    #[command(hide = true)]
    Engine(engine::node::EngineArgs),
}

/// Parses the command line and runs it with `registry`; the process exit code.
pub fn main(registry: Registry) -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("OPROS_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(a) => engine::supervisor::run(a, &registry),
        Command::Check(a) => check::run(a),
        Command::Components => {
            for (name, t) in registry.components() {
                println!("{name:<20} {}", t.description);
            }
            Ok(true)
        }
        Command::New(a) => new::run(a),
        Command::Cris(c) => cris_cmd::run(c).map(|()| true),
        Command::Latency(a) => latency::run(a).map(|()| true),
        Command::Engine(a) => engine::node::run(a, &registry),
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
