//! Whether a component's ports can be opened over shared memory, decided before anything is
//! opened: the iceoryx2 service names and attributes the ports would create, built by the same
//! functions that create them. iceoryx2 takes ASCII only and bounds their lengths (a service
//! name of at most 255 bytes, an attribute of at most 256), so an instance named `프린터`, or
//! one of 300 characters, cannot have a port here; `opros check` and `opros run` call
//! [`check_port_names`] so that such a profile is refused before an engine starts.

use rt_executor::port::{PortDecls, PortDirection, PortOpenError};

use super::services::{service_name, specifier};
use super::wire::{caller_event, output_service, server_service};
use crate::common::TypeKey;
use crate::table::Endpoint;

/// Checks every port of `component` as the shared-memory ports would open it: the names of the
/// services it creates and the attributes that describe it. The first port that cannot be
/// expressed is the error (the message the port would fail with).
pub fn check_port_names(component: &str, decls: &PortDecls) -> Result<(), PortOpenError> {
    for p in &decls.ports {
        let me = Endpoint::new(component, &p.name);
        if p.direction == PortDirection::Output {
            service_name(&output_service(&me), &me)?;
        }
        specifier(&me, &TypeKey::of_payload(&p.payload))?;
    }
    for s in &decls.services {
        let me = Endpoint::new(component, &s.name);
        match s.direction {
            PortDirection::Provided => service_name(&server_service(&me), &me)?,
            _ => service_name(&caller_event(&me), &me)?,
        };
        let mut key = TypeKey::of_service(s);
        if s.methods.is_empty() {
            // A profile without a service port type lists no methods; the port then takes the
            // code's, unknown here: only the names are checked.
            key.layout = "-".into();
        }
        specifier(&me, &key)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use rt_executor::port::{InputPolicy, PortDecl, PortKind, PortPayload, ServiceDecl};

    use super::*;

    fn decls(port: &str) -> PortDecls {
        PortDecls {
            ports: vec![PortDecl {
                name: port.into(),
                kind: PortKind::Data,
                direction: PortDirection::Output,
                payload: <u64 as PortPayload>::payload_type(),
                policy: InputPolicy::default(),
                max_len: 1,
            }],
            services: vec![ServiceDecl {
                name: "S".into(),
                service_type: "T".into(),
                direction: PortDirection::Required,
                methods: Vec::new(),
            }],
        }
    }

    #[test]
    fn ascii_names_pass_and_others_name_the_port() {
        assert_eq!(check_port_names("Printer", &decls("DataIn")), Ok(()));
        let e = check_port_names("프린터", &decls("DataIn")).expect_err("not ASCII");
        assert!(e.to_string().contains("프린터"), "{e}");
        let long = "P".repeat(300);
        let e = check_port_names(&long, &decls("Out")).expect_err("too long");
        assert!(e.to_string().contains("Out"), "{e}");
    }
}
