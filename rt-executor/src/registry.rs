//! The component registry: component types found by name, and payload types known by name.
//!
//! A crate that defines components registers them (`components::register(&mut registry)` for
//! the platform's own); a host binary builds a registry with every crate it links and hands it
//! to the engine, which instantiates each component of an application profile by its
//! `implementation` name and checks that every port type of the profile has a Rust type. A
//! user's own crate adds its components and types this way without touching the platform's
//! crates.
//!
//! A component type may also say, at registration, which ports it opens
//! ([`ComponentType::ports`], a [`PortSignature`]) and how to check an instance's properties
//! and device before anything runs ([`ComponentType::check`]). `opros check` and `opros run`
//! compare a profile with them before any engine starts, so that a profile whose port types
//! differ from the implementation, or whose `cris_device` cannot be parsed, is refused with its
//! file, line and column instead of failing in `on_initialize`. Neither is required: without
//! them the same mistakes are found when the component opens its ports.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::component::{Component, ComponentError};
use crate::port::{PayloadType, PortData, PortDirection, PortKind, PortPayload, ServiceDecl};
use crate::properties::Properties;

/// What a factory gets to build one component instance.
#[derive(Debug, Clone, Copy)]
pub struct Instance<'a> {
    /// The instance name.
    pub name: &'a str,
    /// Its properties.
    pub properties: &'a Properties,
    /// The CRIS device it drives (`sim`, `create2:serial:/dev/ttyUSB0@115200`, ...), if its
    /// profile names one.
    pub device: Option<&'a str>,
}

/// Builds a component.
pub type ComponentFactory =
    Arc<dyn Fn(&Instance<'_>) -> Result<Box<dyn Component>, ComponentError> + Send + Sync>;

/// Checks an instance's properties and device without building it (no device is opened).
pub type InstanceCheck = Arc<dyn Fn(&Instance<'_>) -> Result<(), String> + Send + Sync>;

/// One registered component type.
#[derive(Clone)]
pub struct ComponentType {
    /// What it is (for `opros` listings).
    pub description: String,
    /// Its factory.
    pub factory: ComponentFactory,
    /// The ports its implementation opens, if it declares them.
    pub signature: Option<PortSignature>,
    /// A check of an instance's properties and device, if it has one.
    pub instance_check: Option<InstanceCheck>,
}

impl ComponentType {
    /// Declares the ports the implementation opens in `on_initialize` (every one of them, with
    /// the Rust types it opens them with).
    pub fn ports(&mut self, signature: PortSignature) -> &mut Self {
        self.signature = Some(signature);
        self
    }

    /// Declares how to check an instance's properties and `cris_device` before it is built: the
    /// same parsing the factory or `on_initialize` does, without opening anything. The error
    /// is one sentence (`opros check` names the file, line and column).
    pub fn check<F>(&mut self, check: F) -> &mut Self
    where
        F: Fn(&Instance<'_>) -> Result<(), String> + Send + Sync + 'static,
    {
        self.instance_check = Some(Arc::new(check));
        self
    }
}

impl std::fmt::Debug for ComponentType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ComponentType")
            .field("description", &self.description)
            .field("signature", &self.signature)
            .field("instance_check", &self.instance_check.is_some())
            .finish()
    }
}

/// One data or event port of a [`PortSignature`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SignaturePort {
    /// Port name.
    pub name: String,
    /// Data or event.
    pub kind: PortKind,
    /// Input or output.
    pub direction: PortDirection,
    /// The Rust type it is opened with.
    pub payload: PayloadType,
}

/// The ports a component type's implementation opens, declared where it is registered:
///
/// ```
/// # use rt_executor::registry::PortSignature;
/// let printer = PortSignature::new()
///     .data_input::<str>("DataIn")
///     .event_input::<str>("EventIn");
/// assert_eq!(printer.ports.len(), 2);
/// ```
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PortSignature {
    /// Data and event ports.
    pub ports: Vec<SignaturePort>,
    /// Service ports (their methods with the Rust types of requests and responses).
    pub services: Vec<ServiceDecl>,
}

impl PortSignature {
    /// No ports.
    pub fn new() -> Self {
        PortSignature::default()
    }

    fn port<T: ?Sized + PortPayload>(
        mut self,
        name: &str,
        kind: PortKind,
        direction: PortDirection,
    ) -> Self {
        self.ports.push(SignaturePort {
            name: name.to_string(),
            kind,
            direction,
            payload: T::payload_type(),
        });
        self
    }

    /// A data output carrying `T`.
    pub fn data_output<T: ?Sized + PortPayload>(self, name: &str) -> Self {
        self.port::<T>(name, PortKind::Data, PortDirection::Output)
    }

    /// A data input carrying `T`.
    pub fn data_input<T: ?Sized + PortPayload>(self, name: &str) -> Self {
        self.port::<T>(name, PortKind::Data, PortDirection::Input)
    }

    /// An event output carrying `T`.
    pub fn event_output<T: ?Sized + PortPayload>(self, name: &str) -> Self {
        self.port::<T>(name, PortKind::Event, PortDirection::Output)
    }

    /// An event input carrying `T`.
    pub fn event_input<T: ?Sized + PortPayload>(self, name: &str) -> Self {
        self.port::<T>(name, PortKind::Event, PortDirection::Input)
    }

    /// A provided service port (the declaration the implementation opens it with).
    pub fn service_provided(mut self, decl: ServiceDecl) -> Self {
        self.services.push(ServiceDecl {
            direction: PortDirection::Provided,
            ..decl
        });
        self
    }

    /// A required service port.
    pub fn service_required(mut self, decl: ServiceDecl) -> Self {
        self.services.push(ServiceDecl {
            direction: PortDirection::Required,
            ..decl
        });
        self
    }
}

/// Component types and payload types by name.
#[derive(Clone)]
pub struct Registry {
    components: BTreeMap<String, ComponentType>,
    types: BTreeMap<String, PayloadType>,
}

impl Default for Registry {
    fn default() -> Self {
        Registry::new()
    }
}

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Registry")
            .field("components", &self.components.keys().collect::<Vec<_>>())
            .field("types", &self.types.keys().collect::<Vec<_>>())
            .finish()
    }
}

macro_rules! builtin_types {
    ($r:expr, $($t:ty),*) => {$(
        $r.port_type::<$t>();
    )*};
}

impl Registry {
    /// A registry with no components and the built-in payload types: the primitives (`bool` is
    /// carried as `u8`), `void`, `str`, and slices of primitives.
    pub fn new() -> Self {
        let mut r = Registry {
            components: BTreeMap::new(),
            types: BTreeMap::new(),
        };
        builtin_types!(r, u8, i8, u16, i16, u32, i32, u64, i64, f32, f64, ());
        r.types
            .insert("str".into(), <str as PortPayload>::payload_type());
        let mut b = <u8 as PortPayload>::payload_type();
        b.name = "bool".into();
        r.types.insert("bool".into(), b);
        let mut bs = <[u8] as PortPayload>::payload_type();
        bs.name = "[bool]".into();
        r.types.insert("[bool]".into(), bs);
        r
    }

    /// Registers a component type under `name` (the `implementation` of its profile, by default
    /// the profile's `name`). A second registration of the same name replaces the first. The
    /// result declares the type's ports and instance check, if it has them.
    ///
    /// The factory only builds the value (devices and ports are opened in `on_initialize`).
    pub fn component<F>(&mut self, name: &str, description: &str, factory: F) -> &mut ComponentType
    where
        F: Fn(&Instance<'_>) -> Result<Box<dyn Component>, ComponentError> + Send + Sync + 'static,
    {
        let t = ComponentType {
            description: description.to_string(),
            factory: Arc::new(factory),
            signature: None,
            instance_check: None,
        };
        match self.components.entry(name.to_string()) {
            std::collections::btree_map::Entry::Occupied(mut e) => {
                e.insert(t);
                e.into_mut()
            }
            std::collections::btree_map::Entry::Vacant(e) => e.insert(t),
        }
    }

    /// Registers a payload type and slices of it under `T::TYPE_NAME` and `T::SLICE_NAME`.
    pub fn port_type<T: PortData>(&mut self) -> &mut Self {
        self.types
            .insert(T::TYPE_NAME.to_string(), <T as PortPayload>::payload_type());
        self.types.insert(
            T::SLICE_NAME.to_string(),
            <[T] as PortPayload>::payload_type(),
        );
        self
    }

    /// The component type of that name.
    pub fn component_type(&self, name: &str) -> Option<&ComponentType> {
        self.components.get(name)
    }

    /// Builds an instance of component type `type_name`.
    pub fn create(
        &self,
        type_name: &str,
        instance: &Instance<'_>,
    ) -> Result<Box<dyn Component>, ComponentError> {
        let t = self.components.get(type_name).ok_or_else(|| {
            ComponentError::from(format!(
                "component '{}' needs the Rust component type '{type_name}', which nobody registered \
                 (registered: {})",
                instance.name,
                self.component_names().join(", ")
            ))
        })?;
        (t.factory)(instance)
    }

    /// The payload type of a canonical name.
    pub fn payload_type(&self, canonical: &str) -> Option<&PayloadType> {
        self.types.get(canonical)
    }

    /// Registered component type names.
    pub fn component_names(&self) -> Vec<String> {
        self.components.keys().cloned().collect()
    }

    /// Registered payload type names.
    pub fn type_names(&self) -> Vec<String> {
        self.types.keys().cloned().collect()
    }

    /// Every registered component type with its description.
    pub fn components(&self) -> impl Iterator<Item = (&str, &ComponentType)> {
        self.components.iter().map(|(k, v)| (k.as_str(), v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ComponentResult, Context};

    struct Nop;
    impl Component for Nop {
        fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
            Ok(())
        }
    }

    #[repr(C)]
    #[derive(Clone, Copy)]
    struct Pose {
        x: f64,
    }
    crate::port_data!(Pose);

    #[test]
    fn components_and_types_by_name() {
        let mut r = Registry::new();
        r.component("Nop", "does nothing", |_| Ok(Box::new(Nop)));
        r.port_type::<Pose>();
        let props = Properties::new();
        let inst = Instance {
            name: "n1",
            properties: &props,
            device: None,
        };
        assert!(r.create("Nop", &inst).is_ok());
        let e = r.create("Missing", &inst).err().unwrap().to_string();
        assert!(
            e.contains("'Missing'") && e.contains("n1") && e.contains("Nop"),
            "{e}"
        );
        assert_eq!(r.payload_type("Pose").unwrap().element_size, 8);
        assert!(r.payload_type("[Pose]").unwrap().slice);
        assert!(r.payload_type("str").is_some());
        assert!(r.payload_type("[f64]").is_some());
        assert!(r.payload_type("Unknown").is_none());
    }
}
