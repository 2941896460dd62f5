//! `opros`: the platform's host binary, with the platform's own components.

fn main() -> std::process::ExitCode {
    opros::cli::main(opros::default_registry())
}
