//! Readers that turn an element tree into the typed model, reporting what they do not understand.
//!
//! One module per thing read: [`fields`] (attributes and child elements of any element, and the
//! one report of what nobody read), [`execution`] (`execution_semantics`), [`component`] (the
//! rest of a `component_profile`), [`ports`] (data, event and service ports and their queues),
//! [`types`] (`service_port_type_profile` and `data_type`), and [`application`]
//! (`application_profile` and `composite_component_profile`: subcomponents, connections, nodes,
//! export ports).

mod application;
mod component;
mod execution;
mod fields;
mod ports;
mod types;

use std::path::{Path, PathBuf};

use crate::diag::{Diags, Location};
use crate::model::{Profile, ProfileKind};
use crate::xml::Document;

pub use fields::fmt_duration;
pub(crate) use ports::apply_queue;

/// Elements written by the OPRoS graphical tools: accepted and ignored wherever they appear.
pub(crate) const TOOL_ELEMENTS: &[&str] = &[
    "layout",
    "id",
    "bend_points",
    "port_layouts",
    "copyright",
    "execution_environment",
    "version",
    "app_domain",
    "subcomponentview",
    "export_portview",
];

/// Default priority of a real-time component whose profile names none.
pub const DEFAULT_PRIORITY: u8 = 50;
/// Default capacity of a FIFO or LIFO queue whose profile names a policy but no size.
pub const DEFAULT_QUEUE_SIZE: u32 = 16;

/// The shortest period (and deadline) a profile may give: 10 µs. A thread's wakeup on Linux
/// alone takes microseconds, so a shorter period could never be kept.
pub const MIN_PERIOD: std::time::Duration = std::time::Duration::from_micros(10);
/// The longest period a profile may give: 1 h. A component that runs less often is an
/// aperiodic component waiting for an event; a release hours away only delays every stop.
pub const MAX_PERIOD: std::time::Duration = std::time::Duration::from_secs(3600);
/// The longest restart backoff of a node: 1 h (a longer one keeps a crashed node down as if it
/// were given up on).
pub const MAX_BACKOFF: std::time::Duration = std::time::Duration::from_secs(3600);
/// The most restarts a node may be given: 1000 (an engine that crashed that often will crash
/// again; `restart="on-failure"` with a limit is meant for transient faults).
pub const MAX_RESTARTS: u32 = 1000;
/// The largest input queue: 1024 samples, as the shared-memory ports accept
/// (`shm_ports::MAX_QUEUE_SIZE`): every slot is preallocated shared memory, locked in RAM.
pub const MAX_QUEUE_SIZE: u32 = 1024;
/// Why [`MAX_QUEUE_SIZE`], in the error.
pub(crate) const QUEUE_WHY: &str = "every slot of a queue is preallocated shared memory locked in RAM; a realtime input keeps a bounded queue";
/// The largest core number a profile may name: Linux's `CPU_SETSIZE` (1024 cores). Whether the
/// core exists is checked on the host that runs the node (`opros check`, `opros run`).
pub const MAX_CORE: usize = 1023;

/// What the readers need from the loader: other files.
pub(crate) trait Resolver {
    /// Resolves a reference relative to the directory of the file being read.
    fn resolve(&self, reference: &str) -> PathBuf;
    /// Loads the `data_type_list/reference` files of the component being read.
    fn data_type_refs(&mut self, refs: &[(String, Location)], diags: &mut Diags) -> Vec<PathBuf>;
    /// Whether `name` is a struct in scope (from the data type list, or found beside the file).
    fn is_struct(&mut self, name: &str, at: &Location, element: &str, diags: &mut Diags) -> bool;
    /// Loads a service port's `reference`; returns the path if it is a valid service profile.
    fn service_ref(
        &mut self,
        reference: &str,
        type_name: &str,
        at: &Location,
        diags: &mut Diags,
    ) -> Option<PathBuf>;
}

/// A resolver that loads nothing (parsing one file on its own).
pub(crate) struct NoFiles<'a> {
    pub dir: &'a Path,
}

impl Resolver for NoFiles<'_> {
    fn resolve(&self, reference: &str) -> PathBuf {
        resolve_reference(self.dir, reference)
    }
    fn data_type_refs(&mut self, refs: &[(String, Location)], _: &mut Diags) -> Vec<PathBuf> {
        refs.iter().map(|(r, _)| self.resolve(r)).collect()
    }
    fn is_struct(&mut self, _: &str, _: &Location, _: &str, _: &mut Diags) -> bool {
        false
    }
    fn service_ref(
        &mut self,
        reference: &str,
        _: &str,
        _: &Location,
        _: &mut Diags,
    ) -> Option<PathBuf> {
        Some(self.resolve(reference))
    }
}

/// `dir` joined with `reference`, with Windows separators (written by OPRoS's Windows tools)
/// turned into `/`.
pub(crate) fn resolve_reference(dir: &Path, reference: &str) -> PathBuf {
    let r = reference.trim().replace('\\', "/");
    let p = Path::new(&r);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        dir.join(p)
    }
}

/// Reads a profile of any kind.
pub(crate) fn read_profile(
    doc: &Document,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> Option<Profile> {
    let root = &doc.root;
    let Some(kind) = ProfileKind::from_root_element(&root.name) else {
        diags.error(
            &root.loc,
            &root.name,
            format!(
                "not an OPRoS profile: the root element is <{}>, expected <component_profile>, <composite_component_profile>, <service_port_type_profile>, <data_type> or <application_profile>",
                root.name
            ),
        );
        return None;
    };
    Some(match kind {
        ProfileKind::Component => {
            Profile::Component(component::read_component(root, diags, resolver))
        }
        ProfileKind::Composite => {
            Profile::Composite(application::read_composite(root, diags, resolver))
        }
        ProfileKind::ServicePortType => {
            Profile::ServicePortType(types::read_service_type(root, diags, resolver))
        }
        ProfileKind::DataType => Profile::DataType(types::read_data_type(root, diags, resolver)),
        ProfileKind::Application => {
            Profile::Application(application::read_application(root, diags, resolver))
        }
    })
}

/// The name of a profile that has none: its file's stem.
fn file_stem(loc: &Location) -> String {
    loc.file
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("unnamed")
        .to_string()
}

/// Reads a whole document with a resolver that loads nothing (the readers' unit tests).
#[cfg(test)]
fn read_for_test(src: &str) -> (Option<Profile>, Vec<crate::diag::Diagnostic>) {
    let mut d = Diags::default();
    let doc = match crate::xml::parse(Path::new("t.xml"), src.as_bytes(), &mut d) {
        Some(doc) => doc,
        None => panic!("not well-formed: {:?}", d.into_vec()),
    };
    let p = read_profile(
        &doc,
        &mut d,
        &mut NoFiles {
            dir: Path::new("."),
        },
    );
    (p, d.into_vec())
}

/// Reads a component profile of `body` (the readers' unit tests).
#[cfg(test)]
fn component_for_test(
    body: &str,
) -> (crate::model::ComponentProfile, Vec<crate::diag::Diagnostic>) {
    let src = format!(
        "<?xml version=\"1.0\"?>\n<component_profile>\n<name>C</name>\n{body}\n</component_profile>\n"
    );
    match read_for_test(&src) {
        (Some(Profile::Component(c)), d) => (c, d),
        other => panic!("not a component: {other:?}"),
    }
}

#[cfg(test)]
mod tests {
    use super::read_for_test as read;

    #[test]
    fn unknown_root_is_an_error() {
        let (p, d) = read("<?xml version=\"1.0\"?><robot/>");
        assert!(p.is_none());
        assert!(d[0].message.contains("not an OPRoS profile"));
    }
}
