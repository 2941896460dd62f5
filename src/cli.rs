//! The command line: parses the arguments, runs the command, and prints its error with every
//! cause (`error: outer: cause`). The commands return typed errors; this is the one place that
//! erases them (`anyhow`), for printing.

use clap::{Parser, Subcommand};
use rt_executor::registry::Registry;

use crate::{certs, check, cris_cmd, engine, new, wakeup};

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
    /// Remove what runs whose supervisor died left behind: their run directories, iceoryx2
    /// directories and shared memory (`opros run` does this too before it starts).
    Clean,
    /// Create a crate with a component skeleton, its profiles and a host binary.
    New(new::NewArgs),
    /// Make a CA and a certificate per host for TLS between hosts (`opros run --certs DIR`).
    Certs(certs::CertsArgs),
    /// Bring up robot bases through the common robot interface set (CRIS).
    #[command(subcommand)]
    Cris(cris_cmd::CrisCommand),
    /// Measure the wakeup latency of the platform's periodic executors (a cyclictest counterpart).
    Latency(wakeup::LatencyArgs),
    /// List the applications running for this user on this host: nodes, pids, components and
    /// their states, executors (period, core, policy obtained).
    Ls(crate::ops::commands::LsArgs),
    /// A live view of a running application: executors' wakeup latency, overruns, host
    /// stalls, migrations and CPU use; components' state and execution time; ports' rates
    /// and drops (`--once` prints one view).
    Top(crate::ops::top::TopArgs),
    /// Control one component of a running application: start, stop, reset, recover, get and
    /// set its properties.
    Ctl(crate::ops::commands::CtlArgs),
    /// Print the output of a running application's engines (`-f` to follow).
    Logs(crate::ops::commands::LogsArgs),
    /// The engine process of one node (started by `opros run`).
    #[command(hide = true)]
    Engine(engine::node::EngineArgs),
}

/// What to log: `RUST_LOG` (tracing's `EnvFilter` syntax, e.g. `info` or
/// `rt_executor=debug`), else `OPROS_LOG` (the same, kept for older scripts), else warnings.
fn log_filter() -> tracing_subscriber::EnvFilter {
    tracing_subscriber::EnvFilter::try_from_default_env()
        .or_else(|_| tracing_subscriber::EnvFilter::try_from_env("OPROS_LOG"))
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"))
}

/// Parses the command line and runs it with `registry`; the process exit code.
pub fn main(registry: Registry) -> std::process::ExitCode {
    use std::io::IsTerminal as _;
    use tracing_subscriber::Layer as _;
    use tracing_subscriber::layer::SubscriberExt as _;
    use tracing_subscriber::util::SubscriberInitExt as _;
    let log = tracing_subscriber::fmt::layer()
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .with_filter(log_filter());
    let subscriber = tracing_subscriber::registry().with(log);
    // Zenoh's access control says what it refuses only at `trace`: a second layer counts it,
    // whatever the log filter (see `shm_ports::AclDenialLayer`).
    #[cfg(feature = "remote")]
    let subscriber = subscriber.with(
        shm_ports::AclDenialLayer.with_filter(
            tracing_subscriber::filter::Targets::new()
                .with_target(shm_ports::security::ACL_TARGET, tracing::Level::TRACE),
        ),
    );
    subscriber.init();
    let cli = Cli::parse();
    let result: anyhow::Result<bool> = match cli.command {
        Command::Run(a) => engine::supervisor::run(a, &registry).map_err(Into::into),
        Command::Check(a) => check::run(a, &registry).map_err(Into::into),
        Command::Components => {
            for (name, t) in registry.components() {
                println!("{name:<20} {}", t.description);
            }
            Ok(true)
        }
        Command::Clean => Ok(engine::rundir::clean_command()),
        Command::New(a) => new::run(a, &registry.component_names()).map_err(Into::into),
        Command::Certs(a) => certs::run(a).map(|()| true).map_err(Into::into),
        Command::Cris(c) => cris_cmd::run(c).map(|()| true).map_err(Into::into),
        Command::Latency(a) => wakeup::run(a).map(|()| true).map_err(Into::into),
        Command::Engine(a) => engine::node::run(a, &registry).map_err(Into::into),
        Command::Ls(a) => crate::ops::commands::ls(&a).map_err(Into::into),
        Command::Top(a) => crate::ops::top::top(&a).map_err(Into::into),
        Command::Ctl(a) => crate::ops::commands::ctl(&a).map_err(Into::into),
        Command::Logs(a) => crate::ops::commands::logs(&a).map_err(Into::into),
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
