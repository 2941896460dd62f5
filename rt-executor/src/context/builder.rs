//! The port builders of [`Context`] (see the [module docs](super) for the table of kinds and
//! options): the marker types of the kinds, [`PortBuilder`], [`PortOptions`] and the `open` of
//! each kind.

use std::marker::PhantomData;
use std::sync::Arc;

use super::{Context, EventInputEntry, ServerEntry};
use crate::port::{
    InputPolicy, InputPort, OutputPort, PortCounters, PortDecl, PortDirection, PortId, PortKind,
    PortOpenError, PortPayload, PortProvider, RequiredPort, ServiceDecl,
};

mod sealed {
    pub trait Sealed {}
}

/// The kind of port a [`PortBuilder`] opens: one marker type per kind ([`DataOutput`],
/// [`EventOutput`], [`DataInput`], [`EventInput`], [`ProvidedService`], [`RequiredService`]),
/// named in the builder's type and never constructed. Sealed.
pub trait PortKindMarker: sealed::Sealed {
    /// What names the port: its name (data and event ports) or its declaration (services).
    type Target<'a>: Copy;
}

/// The kinds with input options (data and event inputs).
pub trait InputKind: PortKindMarker {}

/// The kinds that carry a payload of their own (data and event ports, either direction).
pub trait MessageKind: PortKindMarker {}

macro_rules! marker {
    ($(#[doc = $doc:literal])+ $name:ident<T>: $($tr:ident),*) => {
        $(#[doc = $doc])+
        pub struct $name<T: ?Sized> {
            _t: PhantomData<fn(&T)>,
        }
        impl<T: ?Sized> sealed::Sealed for $name<T> {}
        impl<T: ?Sized> PortKindMarker for $name<T> {
            type Target<'a> = &'a str;
        }
        $(impl<T: ?Sized> $tr for $name<T> {})*
    };
    ($(#[doc = $doc:literal])+ $name:ident) => {
        $(#[doc = $doc])+
        pub struct $name {
            _private: (),
        }
        impl sealed::Sealed for $name {}
        impl PortKindMarker for $name {
            type Target<'a> = &'a ServiceDecl;
        }
    };
}

marker!(
    /// A data output carrying `T` ([`Context::data_output`]).
    DataOutput<T>: MessageKind
);
marker!(
    /// An event output carrying `T` ([`Context::event_output`]).
    EventOutput<T>: MessageKind
);
marker!(
    /// A data input carrying `T` ([`Context::data_input`]).
    DataInput<T>: MessageKind, InputKind
);
marker!(
    /// An event input carrying `T` ([`Context::event_input`]).
    EventInput<T>: MessageKind, InputKind
);
marker!(
    /// A provided service port ([`Context::service_provided`]).
    ProvidedService
);
marker!(
    /// A required service port ([`Context::service_required`]).
    RequiredService
);

/// Opens one port of kind `K` of a component: set options, then call `open`.
#[must_use = "a port builder opens nothing until `open`"]
pub struct PortBuilder<'a, K: PortKindMarker> {
    ctx: &'a mut Context,
    target: K::Target<'a>,
    options: PortOptions,
    _kind: PhantomData<fn() -> K>,
}

impl<'a, K: PortKindMarker> PortBuilder<'a, K> {
    fn new(ctx: &'a mut Context, target: K::Target<'a>) -> Self {
        PortBuilder {
            ctx,
            target,
            options: PortOptions::default(),
            _kind: PhantomData,
        }
    }
}

/// Declares the port options: for each, a field of [`PortOptions`] with its default, and a
/// setter of that name on the builders of every kind that implements the named marker trait.
/// Adding an option is one entry in the list below (then read it where the port opens).
macro_rules! port_options {
    ($($(#[doc = $doc:literal])+ $name:ident: $ty:ty = $default:expr, for $kinds:ident;)+) => {
        /// The options of a port opened through a [`PortBuilder`] (set with the builder's
        /// methods of the same names).
        #[derive(Debug, Clone, PartialEq, Eq)]
        #[non_exhaustive]
        pub struct PortOptions {
            $($(#[doc = $doc])+ pub $name: $ty,)+
        }

        impl Default for PortOptions {
            fn default() -> Self {
                PortOptions {
                    $($name: $default,)+
                }
            }
        }

        $(
            impl<K: $kinds> PortBuilder<'_, K> {
                $(#[doc = $doc])+
                pub fn $name(mut self, $name: $ty) -> Self {
                    self.options.$name = $name;
                    self
                }
            }
        )+
    };
}

port_options! {
    /// How an input buffers what arrives (default: a FIFO of 16 samples).
    policy: InputPolicy = InputPolicy::default(), for InputKind;
    /// For slice payloads (`[T]`, `str`): the largest number of elements one sample holds
    /// (default 1).
    max_len: usize = 1, for MessageKind;
}

impl Context {
    /// A data output carrying `T` (`T`, `[T]` or `str`).
    pub fn data_output<'a, T: ?Sized + PortPayload>(
        &'a mut self,
        name: &'a str,
    ) -> PortBuilder<'a, DataOutput<T>> {
        PortBuilder::new(self, name)
    }

    /// An event output carrying `T`.
    pub fn event_output<'a, T: ?Sized + PortPayload>(
        &'a mut self,
        name: &'a str,
    ) -> PortBuilder<'a, EventOutput<T>> {
        PortBuilder::new(self, name)
    }

    /// A data input carrying `T`, read by the component when it wants (usually in
    /// `on_execute`). For a passive component, an arrival triggers it.
    pub fn data_input<'a, T: ?Sized + PortPayload>(
        &'a mut self,
        name: &'a str,
    ) -> PortBuilder<'a, DataInput<T>> {
        PortBuilder::new(self, name)
    }

    /// An event input carrying `T`: every event is handed to `on_event` with the [`PortId`]
    /// that `open` returns.
    pub fn event_input<'a, T: ?Sized + PortPayload>(
        &'a mut self,
        name: &'a str,
    ) -> PortBuilder<'a, EventInput<T>> {
        PortBuilder::new(self, name)
    }

    /// A provided service port: every call is handed to `on_request` with the [`PortId`] that
    /// `open` returns.
    pub fn service_provided<'a>(
        &'a mut self,
        decl: &'a ServiceDecl,
    ) -> PortBuilder<'a, ProvidedService> {
        PortBuilder::new(self, decl)
    }

    /// A required service port, to call the methods of the provided port it is connected to.
    pub fn service_required<'a>(
        &'a mut self,
        decl: &'a ServiceDecl,
    ) -> PortBuilder<'a, RequiredService> {
        PortBuilder::new(self, decl)
    }
}

impl<T: ?Sized + PortPayload> PortBuilder<'_, DataOutput<T>> {
    /// Opens the data output.
    pub fn open(self) -> Result<OutputPort<T>, PortOpenError> {
        self.ctx
            .open_output::<T>(self.target, PortKind::Data, &self.options)
    }
}

impl<T: ?Sized + PortPayload> PortBuilder<'_, EventOutput<T>> {
    /// Opens the event output.
    pub fn open(self) -> Result<OutputPort<T>, PortOpenError> {
        self.ctx
            .open_output::<T>(self.target, PortKind::Event, &self.options)
    }
}

impl<T: ?Sized + PortPayload> PortBuilder<'_, DataInput<T>> {
    /// Opens the data input.
    pub fn open(self) -> Result<InputPort<T>, PortOpenError> {
        let ctx = self.ctx;
        let decl = ctx.resolve_decl::<T>(
            self.target,
            PortKind::Data,
            PortDirection::Input,
            &self.options,
        )?;
        let wake = ctx.wake.clone().filter(|_| ctx.passive_trigger);
        let raw = ctx
            .provider(self.target)?
            .open_subscriber(&ctx.name, &decl, wake)?;
        ctx.register_counters(&decl.name, raw.counters());
        Ok(InputPort::new(raw))
    }
}

impl<T: ?Sized + PortPayload> PortBuilder<'_, EventInput<T>> {
    /// Opens the event input; its events go to `on_event` with the returned id.
    pub fn open(self) -> Result<PortId, PortOpenError> {
        let ctx = self.ctx;
        let decl = ctx.resolve_decl::<T>(
            self.target,
            PortKind::Event,
            PortDirection::Input,
            &self.options,
        )?;
        let raw = ctx
            .provider(self.target)?
            .open_subscriber(&ctx.name, &decl, ctx.wake.clone())?;
        ctx.register_counters(&decl.name, raw.counters());
        let id = PortId(ctx.event_inputs.len() as u16);
        ctx.event_inputs.push(EventInputEntry {
            id,
            decl,
            raw: Some(raw),
        });
        Ok(id)
    }
}

impl PortBuilder<'_, ProvidedService> {
    /// Opens the provided port; its calls go to `on_request` with the returned id.
    pub fn open(self) -> Result<PortId, PortOpenError> {
        let ctx = self.ctx;
        let decl = ctx.resolve_service(self.target, PortDirection::Provided)?;
        let wake = ctx.wake.clone().ok_or_else(|| PortOpenError::NoTransport {
            component: ctx.name.to_string(),
            port: decl.name.clone(),
        })?;
        let raw = ctx
            .provider(&decl.name)?
            .open_server(&ctx.name, &decl, wake)?;
        ctx.register_counters(&decl.name, raw.counters());
        let response_size = decl
            .methods
            .iter()
            .map(|m| m.response.element_size)
            .max()
            .unwrap_or(0);
        let id = PortId(ctx.servers.len() as u16);
        ctx.servers.push(ServerEntry {
            id,
            decl,
            raw: Some(raw),
            response: vec![0; response_size],
        });
        Ok(id)
    }
}

impl PortBuilder<'_, RequiredService> {
    /// Opens the required port.
    pub fn open(self) -> Result<RequiredPort, PortOpenError> {
        let ctx = self.ctx;
        let decl = ctx.resolve_service(self.target, PortDirection::Required)?;
        let raw = ctx.provider(&decl.name)?.open_client(&ctx.name, &decl)?;
        ctx.register_counters(&decl.name, raw.counters());
        Ok(RequiredPort::new(raw, decl, ctx.name.to_string()))
    }
}

impl Context {
    fn open_output<T: ?Sized + PortPayload>(
        &mut self,
        name: &str,
        kind: PortKind,
        opts: &PortOptions,
    ) -> Result<OutputPort<T>, PortOpenError> {
        let decl = self.resolve_decl::<T>(name, kind, PortDirection::Output, opts)?;
        let raw = self.provider(name)?.open_publisher(&self.name, &decl)?;
        self.register_counters(&decl.name, raw.counters());
        Ok(OutputPort::new(raw, decl.max_len))
    }

    fn register_counters(&self, port: &str, counters: &Arc<PortCounters>) {
        let mut g = match self.port_counters.lock() {
            Ok(g) => g,
            Err(p) => p.into_inner(),
        };
        g.push((port.to_string(), counters.clone()));
    }

    fn provider(&self, port: &str) -> Result<Arc<dyn PortProvider>, PortOpenError> {
        self.provider
            .clone()
            .ok_or_else(|| PortOpenError::NoTransport {
                component: self.name.to_string(),
                port: port.to_string(),
            })
    }

    fn resolve_decl<T: ?Sized + PortPayload>(
        &mut self,
        name: &str,
        kind: PortKind,
        direction: PortDirection,
        opts: &PortOptions,
    ) -> Result<PortDecl, PortOpenError> {
        let requested = T::payload_type();
        match self.decls.port(name) {
            Some(d) => {
                if d.kind != kind {
                    return Err(PortOpenError::NotDeclared {
                        component: self.name.to_string(),
                        port: name.to_string(),
                        kind,
                    });
                }
                if d.direction != direction {
                    return Err(PortOpenError::WrongDirection {
                        component: self.name.to_string(),
                        port: name.to_string(),
                        declared: d.direction,
                        requested: direction,
                    });
                }
                if d.payload.name != requested.name {
                    return Err(PortOpenError::TypeMismatch {
                        component: self.name.to_string(),
                        port: name.to_string(),
                        declared: d.payload.name.clone(),
                        requested: requested.name,
                    });
                }
                let mut d = d.clone();
                // A profile names the type; the layout comes from the Rust type.
                d.payload = requested;
                if d.payload.slice && d.max_len <= 1 {
                    d.max_len = opts.max_len.max(1);
                }
                Ok(d)
            }
            None if self.strict_decls => Err(PortOpenError::NotDeclared {
                component: self.name.to_string(),
                port: name.to_string(),
                kind,
            }),
            None => {
                let d = PortDecl {
                    name: name.to_string(),
                    kind,
                    direction,
                    payload: requested,
                    policy: opts.policy,
                    max_len: opts.max_len.max(1),
                };
                self.decls.ports.push(d.clone());
                Ok(d)
            }
        }
    }

    fn resolve_service(
        &mut self,
        code: &ServiceDecl,
        direction: PortDirection,
    ) -> Result<ServiceDecl, PortOpenError> {
        let err = |reason: String| PortOpenError::Method {
            component: self.name.to_string(),
            port: code.name.clone(),
            reason,
        };
        match self.decls.service(&code.name) {
            Some(d) => {
                if d.direction != direction {
                    return Err(PortOpenError::WrongDirection {
                        component: self.name.to_string(),
                        port: code.name.clone(),
                        declared: d.direction,
                        requested: direction,
                    });
                }
                if d.service_type != code.service_type {
                    return Err(err(format!(
                        "declared with service type '{}', opened as '{}'",
                        d.service_type, code.service_type
                    )));
                }
                // Layouts come from the code; names and order must agree with the profile. A
                // profile that names the service type but lists no methods takes the code's.
                let mut out = d.clone();
                if out.methods.is_empty() {
                    out.methods = code.methods.clone();
                }
                for m in &mut out.methods {
                    let c = code
                        .methods
                        .iter()
                        .find(|c| c.name == m.name)
                        .ok_or_else(|| {
                            err(format!(
                                "method '{}' of the profile is not implemented in code",
                                m.name
                            ))
                        })?;
                    if c.request.name != m.request.name || c.response.name != m.response.name {
                        return Err(err(format!(
                            "method '{}' is declared ({}) -> {} but implemented ({}) -> {}",
                            m.name,
                            m.request.name,
                            m.response.name,
                            c.request.name,
                            c.response.name
                        )));
                    }
                    *m = c.clone();
                }
                Ok(out)
            }
            None if self.strict_decls => Err(PortOpenError::NotDeclared {
                component: self.name.to_string(),
                port: code.name.clone(),
                kind: PortKind::Service,
            }),
            None => {
                let mut d = code.clone();
                d.direction = direction;
                self.decls.services.push(d.clone());
                Ok(d)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;

    use super::*;
    use crate::port::{
        PayloadType, PortDecls, RawClient, RawPublisher, RawServer, RawSubscriber, ServiceMethod,
        Wake,
    };

    /// A provider that records what it is asked to open and opens nothing.
    #[derive(Default)]
    struct Recorder {
        ports: Mutex<Vec<(PortDecl, bool)>>,
        services: Mutex<Vec<ServiceDecl>>,
    }

    fn refuse(component: &str, port: &str) -> PortOpenError {
        PortOpenError::Transport {
            component: component.to_string(),
            port: port.to_string(),
            message: "recorded".into(),
        }
    }

    impl PortProvider for Recorder {
        fn open_publisher(
            &self,
            component: &str,
            decl: &PortDecl,
        ) -> Result<Box<dyn RawPublisher>, PortOpenError> {
            self.ports.lock().unwrap().push((decl.clone(), false));
            Err(refuse(component, &decl.name))
        }
        fn open_subscriber(
            &self,
            component: &str,
            decl: &PortDecl,
            wake: Option<Wake>,
        ) -> Result<Box<dyn RawSubscriber>, PortOpenError> {
            self.ports
                .lock()
                .unwrap()
                .push((decl.clone(), wake.is_some()));
            Err(refuse(component, &decl.name))
        }
        fn open_server(
            &self,
            component: &str,
            decl: &ServiceDecl,
            _wake: Wake,
        ) -> Result<Box<dyn RawServer>, PortOpenError> {
            self.services.lock().unwrap().push(decl.clone());
            Err(refuse(component, &decl.name))
        }
        fn open_client(
            &self,
            component: &str,
            decl: &ServiceDecl,
        ) -> Result<Box<dyn RawClient>, PortOpenError> {
            self.services.lock().unwrap().push(decl.clone());
            Err(refuse(component, &decl.name))
        }
    }

    fn context(decls: PortDecls) -> (Context, Arc<Recorder>) {
        let rec = Arc::new(Recorder::default());
        let mut ctx = Context::new("c");
        ctx.provider = Some(rec.clone());
        ctx.decls = decls;
        (ctx, rec)
    }

    fn last_port(rec: &Recorder) -> (PortDecl, bool) {
        rec.ports.lock().unwrap().last().cloned().unwrap()
    }

    #[test]
    fn options_reach_the_declaration_of_a_port_declared_in_code() {
        let (mut ctx, rec) = context(PortDecls::default());
        let e = ctx
            .data_input::<[f32]>("scan")
            .policy(InputPolicy::Last)
            .max_len(360)
            .open()
            .err();
        assert!(matches!(e, Some(PortOpenError::Transport { .. })), "{e:?}");
        let (d, woken) = last_port(&rec);
        assert_eq!(d.name, "scan");
        assert_eq!(
            (d.kind, d.direction),
            (PortKind::Data, PortDirection::Input)
        );
        assert_eq!(d.payload.name, "[f32]");
        assert_eq!((d.policy, d.max_len), (InputPolicy::Last, 360));
        assert!(
            !woken,
            "a data input of a non-passive component is not woken"
        );
        assert_eq!(ctx.port_decls().port("scan"), Some(&d));

        let _ = ctx.event_output::<u64>("tick").open();
        let (d, _) = last_port(&rec);
        assert_eq!(
            (d.kind, d.direction),
            (PortKind::Event, PortDirection::Output)
        );
        assert_eq!(
            (d.policy, d.max_len),
            (
                PortOptions::default().policy,
                PortOptions::default().max_len
            )
        );

        let _ = ctx.event_input::<str>("log").max_len(80).open();
        let (d, _) = last_port(&rec);
        assert_eq!(
            (d.kind, d.direction, d.max_len),
            (PortKind::Event, PortDirection::Input, 80)
        );
    }

    #[test]
    fn a_profile_declaration_wins_except_for_a_slice_length_it_does_not_give() {
        let declared = PortDecl {
            name: "in".into(),
            kind: PortKind::Data,
            direction: PortDirection::Input,
            payload: PayloadType {
                name: "[u8]".into(),
                element_size: 0,
                element_align: 0,
                slice: true,
            },
            policy: InputPolicy::Fifo { size: 4 },
            max_len: 1,
        };
        let (mut ctx, rec) = context(PortDecls {
            ports: vec![declared],
            services: Vec::new(),
        });
        let _ = ctx
            .data_input::<[u8]>("in")
            .policy(InputPolicy::Last)
            .max_len(64)
            .open();
        let (d, _) = last_port(&rec);
        assert_eq!(d.policy, InputPolicy::Fifo { size: 4 });
        assert_eq!(d.max_len, 64);
        // The layout comes from the Rust type.
        assert_eq!((d.payload.element_size, d.payload.element_align), (1, 1));

        let e = ctx.data_output::<[u8]>("in").open().err();
        assert!(
            matches!(e, Some(PortOpenError::WrongDirection { .. })),
            "{e:?}"
        );
        let e = ctx.data_input::<[u16]>("in").open().err();
        assert!(
            matches!(e, Some(PortOpenError::TypeMismatch { .. })),
            "{e:?}"
        );
        let e = ctx.event_input::<[u8]>("in").open().err();
        assert!(
            matches!(e, Some(PortOpenError::NotDeclared { .. })),
            "{e:?}"
        );
    }

    struct Ping;
    impl ServiceMethod for Ping {
        const NAME: &'static str = "ping";
        type Request = u32;
        type Response = u32;
    }

    #[test]
    fn service_builders_open_with_their_direction() {
        let (mut ctx, rec) = context(PortDecls::default());
        let decl = ServiceDecl::new("svc", "Pinger").method::<Ping>();
        let e = ctx.service_required(&decl).open().err();
        assert!(matches!(e, Some(PortOpenError::Transport { .. })), "{e:?}");
        let opened = rec.services.lock().unwrap().last().cloned().unwrap();
        assert_eq!(opened.direction, PortDirection::Required);
        assert_eq!(opened.methods, vec![Ping::decl()]);
        // Declared as required by the call above: the same port cannot be provided too.
        let e = ctx.service_provided(&decl).open().err();
        assert!(
            matches!(e, Some(PortOpenError::WrongDirection { .. })),
            "{e:?}"
        );
        // No wake target (the context belongs to no slot): a provided port cannot be served.
        let (mut ctx, _) = context(PortDecls::default());
        let e = ctx.service_provided(&decl).open().err();
        assert!(
            matches!(e, Some(PortOpenError::NoTransport { .. })),
            "{e:?}"
        );
    }

    #[test]
    fn without_a_transport_opening_names_the_component_and_port() {
        let mut ctx = Context::new("lonely");
        let e = ctx.data_output::<u64>("out").open().err().unwrap();
        assert_eq!(
            e.to_string(),
            "component 'lonely' port 'out': no port transport is configured"
        );
    }
}
