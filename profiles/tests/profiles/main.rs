//! Integration tests of the `profiles` crate, one module per topic: the OPRoS samples, our
//! examples and the plan they lower into, every error with its exact location (on a fixture of
//! small profiles), composites, lowering, and property tests that no input makes it panic.

mod composites;
mod errors;
mod examples;
mod fixture;
mod limits;
mod lowering;
mod no_panic;
mod samples;
mod search_path;

use std::path::{Path, PathBuf};
use std::time::Duration;

use fixture::*;
use profiles::model::CallType;
use profiles::model::RestartPolicy;
use profiles::{
    CheckOutcome, Diagnostic, ExecutorKind, LoadError, MissingRegistration, Plan, ProfileKind,
    TypeKind, check_file, load_plan, parse_bytes,
};
use profiles::{MethodPlan, Route};
use proptest::prelude::*;
use rt_executor::port::{InputPolicy, PortDirection, PortKind};
use rt_executor::spec::{CoreSelection, ExecutionMode, SchedPolicy};

fn manifest() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn helloworld() -> PathBuf {
    manifest().join("tests/data/opros-samples/helloworld")
}

const SAMPLE_FILES: [&str; 5] = [
    "HelloMaker.xml",
    "MessagePrinter.xml",
    "MessagePrint.xml",
    "UserDataType.xml",
    "hello.xml",
];

/// A temporary directory of profile files.
struct Dir(tempfile::TempDir);

impl Dir {
    fn new() -> Self {
        Dir(tempfile::tempdir().expect("temporary directory"))
    }

    fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.0.path().join(name);
        std::fs::write(&p, text).expect("write profile");
        p
    }

    fn path(&self, name: &str) -> PathBuf {
        self.0.path().join(name)
    }
}

fn file_of(d: &Diagnostic) -> String {
    d.location.file_name().to_string()
}

/// `(file name, line, column, element)` of a diagnostic.
fn place(d: &Diagnostic) -> (String, u32, u32, String) {
    (
        file_of(d),
        d.location.line,
        d.location.column,
        d.element.clone(),
    )
}

fn errors(e: &LoadError) -> Vec<&Diagnostic> {
    e.errors().collect()
}

/// Asserts that checking `path` fails with exactly one error, at the given place, whose message
/// contains every one of `needles`.
fn assert_single_error(path: &Path, at: (&str, u32, u32, &str), needles: &[&str]) -> Diagnostic {
    let err = match check_file(path) {
        Ok(o) => panic!("expected an error, got success:\n{o}"),
        Err(e) => e,
    };
    let errs = errors(&err);
    assert_eq!(errs.len(), 1, "expected exactly one error:\n{err}");
    let d = errs[0];
    assert_eq!(
        place(d),
        (at.0.to_string(), at.1, at.2, at.3.to_string()),
        "wrong place: {d}"
    );
    for n in needles {
        assert!(d.message.contains(n), "message lacks '{n}': {d}");
    }
    d.clone()
}
