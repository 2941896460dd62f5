#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]
#![deny(missing_docs)]

mod check;
mod diag;
mod loader;
pub mod model;
mod parse;
pub mod plan;
pub mod types;
mod xml;

use std::fmt;
use std::path::{Path, PathBuf};
use std::rc::Rc;

pub use check::{CompositeInstance, DEFAULT_NODE, ExportBinding};
pub use diag::{Diagnostic, LoadError, Location, Severity};
pub use model::{
    NodeSpec, Profile, ProfileKind, QueuePolicy, QueueSpec, RestartPolicy, RoutePreference,
};
pub use parse::{
    DEFAULT_PRIORITY, DEFAULT_QUEUE_SIZE, MAX_BACKOFF, MAX_CORE, MAX_PERIOD, MAX_QUEUE_SIZE,
    MAX_RESTARTS, MIN_PERIOD, fmt_duration,
};
pub use plan::{
    ComponentInstance, ConnectionPlan, ExecutorKind, ExecutorPlan, MethodPlan, MissingRegistration,
    NodePlan, Origin, Plan, PortAddress, PortDecl, Route,
};
pub use types::{TypeKind, TypeName};

use diag::Diags;
use loader::Loader;
pub use loader::{LoadOptions, MAX_PROFILE_BYTES};

/// A successful check: the profile, its warnings and, for applications and composites, the plan.
#[derive(Debug, Clone)]
pub struct CheckOutcome {
    /// The kind of the checked profile.
    pub kind: ProfileKind,
    /// The profile's name.
    pub name: String,
    /// The checked file.
    pub path: PathBuf,
    /// The parsed profile.
    pub profile: Profile,
    /// Warnings (of this file and of everything it references), in the order found.
    pub diagnostics: Vec<Diagnostic>,
    /// What will run (applications and composites).
    pub plan: Option<Plan>,
}

impl fmt::Display for CheckOutcome {
    /// The warnings, one per line, then the plan (or a summary of a profile that has none).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for d in &self.diagnostics {
            writeln!(f, "{d}")?;
        }
        match &self.plan {
            Some(plan) => writeln!(f, "{plan}")?,
            None => writeln!(f, "{}", ProfileSummary(&self.profile, &self.path))?,
        }
        let n = self.diagnostics.len();
        write!(
            f,
            "ok: {} checked, {n} warning{}",
            self.kind,
            diag::plural(n)
        )
    }
}

struct ProfileSummary<'a>(&'a Profile, &'a Path);

impl fmt::Display for ProfileSummary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let path = self.1.display();
        match self.0 {
            Profile::Component(c) => {
                writeln!(
                    f,
                    "component '{}' ({path}), implementation {}",
                    c.name, c.implementation
                )?;
                write!(f, "  execution: {}", fmt_mode(&c.execution.mode))?;
                for p in c.ports() {
                    write!(f, "\n  {} port {} ({})", p.kind(), p.name(), p.direction())?;
                    if let Some(t) = p.data_type() {
                        write!(f, ": {}", t.canonical)?;
                    }
                    if let model::PortRef::Service(s) = p {
                        write!(f, ": {}", s.type_name)?;
                    }
                    if let Some(q) = p.queue() {
                        write!(f, ", {q}")?;
                    }
                }
                Ok(())
            }
            Profile::ServicePortType(s) => {
                write!(f, "service port type '{}' ({path})", s.type_name)?;
                for m in &s.methods {
                    let params: Vec<String> = m
                        .params
                        .iter()
                        .map(|p| format!("{}: {}", p.name, p.type_name.canonical))
                        .collect();
                    write!(
                        f,
                        "\n  {}({}) -> {}, {}",
                        m.name,
                        params.join(", "),
                        m.return_type.canonical,
                        match m.call_type {
                            model::CallType::Blocking => "blocking",
                            model::CallType::NonBlocking => "nonblocking",
                        }
                    )?;
                }
                Ok(())
            }
            Profile::DataType(d) => {
                write!(f, "data types ({path})")?;
                for s in &d.structs {
                    let items: Vec<String> = s
                        .items
                        .iter()
                        .map(|i| format!("{}: {}", i.name, i.type_name.canonical))
                        .collect();
                    write!(f, "\n  struct {} {{ {} }}", s.name, items.join(", "))?;
                }
                Ok(())
            }
            other => write!(f, "{} '{}' ({path})", other.kind(), other.name()),
        }
    }
}

fn fmt_mode(m: &rt_executor::spec::ExecutionMode) -> String {
    use rt_executor::spec::ExecutionMode;
    match m {
        ExecutionMode::Periodic(s) => format!(
            "{} every {}, {} priority {}",
            if s.exclusive {
                "periodic-exclusive"
            } else {
                "periodic"
            },
            fmt_duration(s.period),
            s.policy,
            s.priority
        ),
        ExecutionMode::NonPeriodic {
            priority, policy, ..
        } => {
            format!("aperiodic thread, {policy} priority {priority}")
        }
        ExecutionMode::Passive => "passive".into(),
    }
}

/// Loads and checks `path` and everything it references.
///
/// Any of the five profile kinds is accepted. For an application or a composite the result
/// holds the [`Plan`]. Fails with every diagnostic found if any of them is an error.
pub fn check_file(path: impl AsRef<Path>) -> Result<CheckOutcome, LoadError> {
    check_file_with(path, &LoadOptions::default())
}

/// [`check_file`] with a component search path (see [`LoadOptions`]).
pub fn check_file_with(
    path: impl AsRef<Path>,
    options: &LoadOptions,
) -> Result<CheckOutcome, LoadError> {
    let path = path.as_ref();
    let mut diags = Diags::default();
    let mut loader = Loader::new(options.clone());
    let loaded = loader.load(path, None, &mut diags);
    let Some(loaded) = loaded else {
        return Err(LoadError {
            diagnostics: diags.into_vec(),
        });
    };
    let plan = match &loaded.profile {
        Profile::Application(app) => {
            let asm = check::Assembler::new(&mut loader, &mut diags).application(app);
            Some(plan::lower(
                &app.name,
                ProfileKind::Application,
                loaded.path.clone(),
                &app.nodes,
                asm,
                &mut loader,
                &mut diags,
            ))
        }
        Profile::Composite(c) => {
            let asm = check::Assembler::new(&mut loader, &mut diags).composite_root(&loaded, c);
            Some(plan::lower(
                &c.name,
                ProfileKind::Composite,
                loaded.path.clone(),
                &[],
                asm,
                &mut loader,
                &mut diags,
            ))
        }
        _ => None,
    };
    if diags.has_errors() {
        return Err(LoadError {
            diagnostics: diags.into_vec(),
        });
    }
    let loaded = Rc::try_unwrap(loaded)
        .map(|l| l.profile)
        .unwrap_or_else(|rc| rc.profile.clone());
    Ok(CheckOutcome {
        kind: loaded.kind(),
        name: loaded.name().to_string(),
        path: path.to_path_buf(),
        profile: loaded,
        diagnostics: diags.into_vec(),
        plan,
    })
}

/// Loads, checks and lowers an application (or composite) profile: the plan and its warnings.
pub fn load_plan(path: impl AsRef<Path>) -> Result<(Plan, Vec<Diagnostic>), LoadError> {
    load_plan_with(path, &LoadOptions::default())
}

/// [`load_plan`] with a component search path (see [`LoadOptions`]).
pub fn load_plan_with(
    path: impl AsRef<Path>,
    options: &LoadOptions,
) -> Result<(Plan, Vec<Diagnostic>), LoadError> {
    let path = path.as_ref();
    let outcome = check_file_with(path, options)?;
    match outcome.plan {
        Some(plan) => Ok((plan, outcome.diagnostics)),
        None => {
            let mut diagnostics = outcome.diagnostics;
            diagnostics.push(Diagnostic {
                severity: Severity::Error,
                location: outcome.profile.location().clone(),
                element: outcome.kind.root_element().to_string(),
                message: format!(
                    "this is a {}; only an application or composite component profile can be deployed",
                    outcome.kind
                ),
            });
            Err(LoadError { diagnostics })
        }
    }
}

/// The result of parsing one file on its own.
#[derive(Debug, Clone)]
pub struct ParseOutcome {
    /// The profile, if the XML was well-formed and had a known root element.
    pub profile: Option<Profile>,
    /// Everything found (errors and warnings); references are not followed.
    pub diagnostics: Vec<Diagnostic>,
}

/// Parses `bytes` as the content of `path`, without reading any other file (references are
/// resolved to paths but not loaded, and struct types stay unmapped). Never panics.
pub fn parse_bytes(path: impl AsRef<Path>, bytes: &[u8]) -> ParseOutcome {
    let path = path.as_ref();
    let mut diags = Diags::default();
    let profile = xml::parse(path, bytes, &mut diags).and_then(|doc| {
        let dir = path.parent().unwrap_or(Path::new(""));
        parse::read_profile(&doc, &mut diags, &mut parse::NoFiles { dir })
    });
    ParseOutcome {
        profile,
        diagnostics: diags.into_vec(),
    }
}
