//! Readers that turn an element tree into the typed model, reporting what they do not understand.
//!
//! One module per thing read: [`fields`] (attributes and child elements of any element, and the
//! one report of what nobody read), [`execution`] (`execution_semantics`), [`component`] (the
//! rest of a `component_profile`), [`ports`] (data, event and service ports and their queues),
//! [`types`] (`service_port_type_profile` and `data_type`), and [`application`]
//! (`application_profile` and `composite_component_profile`: subcomponents, connections, nodes,
//! export ports); [`resolver`] is what they need from the files around the one being read.

mod application;
mod component;
mod execution;
mod fields;
mod limits;
mod ports;
mod resolver;
mod types;

#[cfg(test)]
use std::path::Path;

use crate::diag::Diags;
use crate::model::{Profile, ProfileKind};
use crate::xml::Document;

pub use execution::DEFAULT_PRIORITY;
pub use fields::fmt_duration;
pub use limits::{MAX_BACKOFF, MAX_CORE, MAX_PERIOD, MAX_QUEUE_SIZE, MAX_RESTARTS, MIN_PERIOD};
pub use ports::DEFAULT_QUEUE_SIZE;
pub(crate) use ports::apply_queue;
pub(crate) use resolver::{NoFiles, Resolver, resolve_reference};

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
