//! Checks a profile and prints what `opros check` prints: `cargo run -p opros-profiles --example check -- FILE`.

use std::process::ExitCode;

fn main() -> ExitCode {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: check FILE.xml");
        return ExitCode::from(2);
    };
    match profiles::check_file(&path) {
        Ok(outcome) => {
            println!("{outcome}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}
