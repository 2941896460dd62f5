//! The port declarations of a component instance, from the plan and the registry alone.

use rt_executor::port::{
    InputPolicy, MethodDecl, PayloadType, PortDecl, PortDecls, PortDirection, PortKind, ServiceDecl,
};
use rt_executor::registry::Registry;

/// A payload type the plan names but the host binary does not register.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DeclError {
    /// A data or event port's payload type.
    #[error(
        "component '{component}' port '{port}' needs Rust type '{canonical}' (from '{original}') that nobody registered"
    )]
    PayloadType {
        /// Instance name.
        component: String,
        /// Port name.
        port: String,
        /// The canonical type name.
        canonical: String,
        /// The type as the profile wrote it.
        original: String,
    },
    /// A method of several parameters, whose request struct is not registered.
    #[error(
        "component '{component}' port '{port}': method '{method}' has several parameters: register their request struct as '{request}'"
    )]
    RequestStruct {
        /// Instance name.
        component: String,
        /// Port name.
        port: String,
        /// Method name.
        method: String,
        /// The struct's name, `<service type>.<method>`.
        request: String,
    },
    /// A method's request type.
    #[error(
        "component '{component}' port '{port}': method '{method}' takes '{request}' that nobody registered"
    )]
    Request {
        /// Instance name.
        component: String,
        /// Port name.
        port: String,
        /// Method name.
        method: String,
        /// The canonical type name.
        request: String,
    },
    /// A method's response type.
    #[error(
        "component '{component}' port '{port}': method '{method}' returns '{response}' that nobody registered"
    )]
    Response {
        /// Instance name.
        component: String,
        /// Port name.
        port: String,
        /// Method name.
        method: String,
        /// The canonical type name.
        response: String,
    },
}

/// The port declarations of a component instance of the plan, with payload layouts from the
/// registry; every payload type nobody registered is in the error.
pub fn port_decls(
    registry: &Registry,
    component: &profiles::ComponentInstance,
) -> Result<PortDecls, Vec<DeclError>> {
    let mut decls = PortDecls::default();
    let mut missing = Vec::new();
    for p in &component.ports {
        if p.kind == PortKind::Service {
            decls.services.push(ServiceDecl {
                name: p.name.clone(),
                service_type: p.service_type.clone().unwrap_or_default(),
                direction: p.direction,
                methods: p
                    .methods
                    .iter()
                    .filter_map(|m| method_decl(registry, component, p, m, &mut missing))
                    .collect(),
            });
            continue;
        }
        let Some(t) = &p.data_type else {
            continue;
        };
        let Some(payload) = registry.payload_type(&t.canonical) else {
            missing.push(DeclError::PayloadType {
                component: component.name.clone(),
                port: p.name.clone(),
                canonical: t.canonical.clone(),
                original: t.original.clone(),
            });
            continue;
        };
        decls.ports.push(PortDecl {
            name: p.name.clone(),
            kind: p.kind,
            direction: p.direction,
            payload: payload.clone(),
            policy: match p.queue {
                Some(q) if p.direction == PortDirection::Input => q,
                _ => InputPolicy::default(),
            },
            // A slice port's maximum comes from the code that opens it (`PortOptions`).
            max_len: 1,
        });
    }
    if missing.is_empty() {
        Ok(decls)
    } else {
        Err(missing)
    }
}

/// `void`: the registry's, or an empty payload if the registry has none.
fn void(registry: &Registry) -> PayloadType {
    registry
        .payload_type("void")
        .cloned()
        .unwrap_or(PayloadType {
            name: "void".into(),
            element_size: 0,
            element_align: 1,
            slice: false,
        })
}

/// One method of a service port of the plan, with payload layouts from the registry.
fn method_decl(
    registry: &Registry,
    component: &profiles::ComponentInstance,
    port: &profiles::PortDecl,
    m: &profiles::MethodPlan,
    missing: &mut Vec<DeclError>,
) -> Option<MethodDecl> {
    let (c, p, method) = (&component.name, &port.name, &m.name);
    let request = if m.request == "void" {
        Some(void(registry))
    } else {
        let found = registry.payload_type(&m.request).cloned();
        if found.is_none() {
            let several = port
                .service_type
                .as_deref()
                .is_some_and(|t| m.request == format!("{t}.{method}"));
            missing.push(if several {
                DeclError::RequestStruct {
                    component: c.clone(),
                    port: p.clone(),
                    method: method.clone(),
                    request: m.request.clone(),
                }
            } else {
                DeclError::Request {
                    component: c.clone(),
                    port: p.clone(),
                    method: method.clone(),
                    request: m.request.clone(),
                }
            });
        }
        found
    };
    let response = if m.response == "void" {
        Some(void(registry))
    } else {
        let found = registry.payload_type(&m.response).cloned();
        if found.is_none() {
            missing.push(DeclError::Response {
                component: c.clone(),
                port: p.clone(),
                method: method.clone(),
                response: m.response.clone(),
            });
        }
        found
    };
    Some(MethodDecl {
        name: m.name.clone(),
        request: request?,
        response: response?,
        blocking: m.call_type == profiles::model::CallType::Blocking,
        max_len: m.max_len,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan() -> profiles::Plan {
        let hello = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/profiles/examples/hello/hello.xml"
        );
        match profiles::load_plan(hello) {
            Ok((plan, _)) => plan,
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn declarations_come_from_the_plan_and_the_registry() {
        let plan = plan();
        let registry = crate::default_registry();
        let printer = plan.component("MessagePrinter").expect("printer");
        let decls = port_decls(&registry, printer).expect("every type is registered");
        let data_in = decls.port("DataIn").expect("DataIn");
        assert_eq!(data_in.policy, InputPolicy::Fifo { size: 10 });
        assert_eq!(data_in.payload.name, "str");
        let print = decls.service("MessagePrint").expect("MessagePrint");
        assert_eq!(print.service_type, "MessagePrint");
        assert_eq!(print.direction, PortDirection::Provided);
        assert_eq!(print.methods.len(), 1);
        let m = &print.methods[0];
        assert_eq!(
            (
                m.name.as_str(),
                m.request.name.as_str(),
                m.response.name.as_str(),
                m.blocking
            ),
            ("print", "str", "void", false)
        );
    }

    #[test]
    fn every_missing_type_is_named() {
        let mut plan = plan();
        let maker = plan
            .components
            .iter_mut()
            .find(|c| c.name == "HelloMaker")
            .expect("maker");
        for p in &mut maker.ports {
            if let Some(t) = &mut p.data_type {
                t.canonical = "Frame".into();
            }
            for m in &mut p.methods {
                m.request = "MessagePrint.print".into();
                m.response = "Ack".into();
            }
        }
        let errors = port_decls(&Registry::new(), maker).expect_err("nothing registered");
        let text: Vec<String> = errors.iter().map(|e| e.to_string()).collect();
        assert_eq!(
            text,
            [
                "component 'HelloMaker' port 'DataOut' needs Rust type 'Frame' (from 'std::string') that nobody registered",
                "component 'HelloMaker' port 'EventOut' needs Rust type 'Frame' (from 'std::string') that nobody registered",
                "component 'HelloMaker' port 'MessagePrint': method 'print' has several parameters: register their request struct as 'MessagePrint.print'",
                "component 'HelloMaker' port 'MessagePrint': method 'print' returns 'Ack' that nobody registered",
            ]
        );
    }
}
