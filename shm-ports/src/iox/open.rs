//! Opening the ports of [`ShmPorts`]: the services of each port kind, sized from the connection
//! table, and the `PortProvider` implementation.

use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::PortFactory;
use iceoryx2::prelude::{AllocationStrategy, BackpressureStrategy};
use rt_executor::port::{
    PortDecl, PortOpenError, PortProvider, RawClient, RawPublisher, RawServer, RawSubscriber,
    ServiceDecl, Wake,
};

use super::client::IoxClient;
use super::ports::{Shared, ShmPorts};
use super::publisher::{IoxPublisher, MAX_LOANS};
use super::server::IoxServer;
use super::services::EventSizing;
use super::subscriber::{IoxSubscriber, Source};
use super::thread::WakeRegistration;
use super::wire::{
    EVENT_ARRIVED, EventService, PubSubService, RequestHeader, ResponseHeader, RrService,
    SampleHeader, Svc,
};
use crate::common::slots::MAX_PENDING;
use crate::common::{
    LINE, Line64, Payload, TypeKey, lines_for, max_request_bytes, max_response_bytes, open_err,
    resolve,
};
use crate::table::{ConnectionTable, Endpoint, OutputSizing, borrowed_for, queue_len};

/// Lines of the largest sample of an output.
pub(crate) fn payload_lines(decl: &PortDecl) -> usize {
    lines_for(Payload::of(decl).max_bytes())
}

/// Bytes of one publisher's data segment: every sample it may need at once, each of the
/// payload lines plus iceoryx2's and our headers.
pub(crate) fn segment_bytes(s: &OutputSizing, lines: usize) -> usize {
    let samples = s.max_subscribers * (s.max_buffer + s.max_borrowed) + MAX_LOANS;
    samples * (lines * LINE + 128)
}

/// An event service and a listener on it.
type Events = (EventService, Listener<Svc>);

fn dne<E: std::fmt::Debug>(e: E) -> (bool, E) {
    let t = format!("{e:?}");
    (t.contains("DoesNotExist"), e)
}

fn exists<E: std::fmt::Debug>(e: E) -> (bool, E) {
    let t = format!("{e:?}");
    (t.contains("AlreadyExists"), e)
}

/// The request event of a provided port with `callers` (they notify, the provider listens).
fn request_events(callers: usize, nodes: usize) -> EventSizing {
    EventSizing {
        notifiers: callers + 1,
        listeners: 2,
        nodes,
    }
}

/// The response event of a required port (its provider notifies, it listens).
fn response_events(nodes: usize) -> EventSizing {
    EventSizing {
        notifiers: 2,
        listeners: 2,
        nodes,
    }
}

/// The event service of an output (its inputs listen on it).
fn output_events(s: &OutputSizing) -> EventSizing {
    EventSizing {
        notifiers: 2,
        listeners: s.max_subscribers + 1,
        nodes: s.max_nodes,
    }
}

fn open_pubsub(
    node: &Node<Svc>,
    output: &Endpoint,
    me: &Endpoint,
    me_is_source: bool,
    key: &TypeKey,
    s: OutputSizing,
) -> Result<PubSubService, PortOpenError> {
    let (sn, verifier, specifier) =
        super::services::typed(&super::wire::output_service(output), me, key)?;
    let builder = || {
        node.service_builder(&sn)
            .publish_subscribe::<[Line64]>()
            .user_header::<SampleHeader>()
            .max_publishers(1)
            .max_subscribers(s.max_subscribers)
            .max_nodes(s.max_nodes)
            .subscriber_max_buffer_size(s.max_buffer)
            .subscriber_max_borrowed_samples(s.max_borrowed)
            .history_size(0)
            .enable_safe_overflow(true)
    };
    super::services::open_or_create_typed(
        node,
        me,
        &format!("the data service of {output}"),
        || {
            node.service_builder(&sn)
                .publish_subscribe::<[Line64]>()
                .user_header::<SampleHeader>()
                .open_with_attributes(&verifier)
                .map_err(dne)
        },
        || builder().create_with_attributes(&specifier).map_err(exists),
        || {
            let f = node
                .service_builder(&sn)
                .publish_subscribe::<[Line64]>()
                .user_header::<SampleHeader>()
                .open()
                .ok()?;
            Some(super::services::incompatible(
                me,
                key,
                me_is_source,
                f.attributes(),
            ))
        },
    )
}

/// (clients, nodes) of a provided port's services.
fn service_sizing(table: &ConnectionTable, provided: &Endpoint) -> (usize, usize) {
    let callers = table.callers_of(provided);
    let nodes = ConnectionTable::components(std::iter::once(provided).chain(callers.iter())) + 1;
    (callers.len().max(1), nodes)
}

fn open_rr(
    node: &Node<Svc>,
    provided: &Endpoint,
    me: &Endpoint,
    me_is_source: bool,
    key: &TypeKey,
    table: &ConnectionTable,
) -> Result<RrService, PortOpenError> {
    let (sn, verifier, specifier) =
        super::services::typed(&super::wire::server_service(provided), me, key)?;
    let (clients, nodes) = service_sizing(table, provided);
    let builder = || {
        node.service_builder(&sn)
            .request_response::<[Line64], [Line64]>()
            .request_user_header::<RequestHeader>()
            .response_user_header::<ResponseHeader>()
            .max_servers(1)
            .max_clients(clients)
            .max_nodes(nodes)
            .max_active_requests_per_client(MAX_PENDING)
            .max_loaned_requests(1)
            .max_response_buffer_size(1)
            .max_borrowed_responses_per_pending_response(1)
            .enable_safe_overflow_for_requests(false)
            .enable_safe_overflow_for_responses(true)
            .enable_fire_and_forget_requests(true)
    };
    super::services::open_or_create_typed(
        node,
        me,
        &format!("the service of {provided}"),
        || {
            node.service_builder(&sn)
                .request_response::<[Line64], [Line64]>()
                .request_user_header::<RequestHeader>()
                .response_user_header::<ResponseHeader>()
                .open_with_attributes(&verifier)
                .map_err(dne)
        },
        || builder().create_with_attributes(&specifier).map_err(exists),
        || {
            let f = node
                .service_builder(&sn)
                .request_response::<[Line64], [Line64]>()
                .request_user_header::<RequestHeader>()
                .response_user_header::<ResponseHeader>()
                .open()
                .ok()?;
            Some(super::services::incompatible(
                me,
                key,
                me_is_source,
                f.attributes(),
            ))
        },
    )
}

/// Retries a port creation once after removing dead peers (a restarted process may find its
/// dead predecessor's port still registered).
fn with_cleanup<T, E: std::fmt::Debug>(
    node: &Node<Svc>,
    me: &Endpoint,
    what: &str,
    mut f: impl FnMut() -> Result<T, E>,
) -> Result<T, PortOpenError> {
    match f() {
        Ok(v) => Ok(v),
        Err(e) => {
            let text = format!("{e:?}");
            if text.contains("ExceedsMax") {
                node.try_cleanup_dead_nodes();
                f().map_err(|e| open_err(me, format!("cannot create {what}: {e:?}")))
            } else {
                Err(open_err(me, format!("cannot create {what}: {e:?}")))
            }
        }
    }
}

/// Opens an event service and a notifier on it that sends "arrived".
fn arrival_notifier(
    node: &Node<Svc>,
    me: &Endpoint,
    service: &str,
    sizing: EventSizing,
    what: &str,
) -> Result<(EventService, Notifier<Svc>), PortOpenError> {
    let event = super::services::open_event(node, me, service, sizing)?;
    let notifier = with_cleanup(node, me, what, || {
        event
            .notifier_builder()
            .default_event_id(EVENT_ARRIVED)
            .create()
    })?;
    Ok((event, notifier))
}

/// Opens an event service and a listener on it.
fn listener(
    node: &Node<Svc>,
    me: &Endpoint,
    service: &str,
    sizing: EventSizing,
    what: &str,
) -> Result<Events, PortOpenError> {
    let event = super::services::open_event(node, me, service, sizing)?;
    let listener = with_cleanup(node, me, what, || event.listener_builder().create())?;
    Ok((event, listener))
}

impl Shared {
    fn register(
        &self,
        me: &Endpoint,
        listener: Listener<Svc>,
        wake: Wake,
    ) -> Result<WakeRegistration, PortOpenError> {
        self.link
            .register(listener, wake)
            .ok_or_else(|| open_err(me, "the port service thread is stopped"))
    }

    /// The subscriber (and, for a woken input, the listener) of `input` on its output `o`.
    fn open_source(
        &self,
        input: &resolve::Input,
        o: &Endpoint,
        decl: &PortDecl,
        key: &TypeKey,
        woken: bool,
    ) -> Result<(Source, Option<Events>), PortOpenError> {
        let (me, policy) = (&input.me, input.policy);
        let sizing = self.table.output_sizing(o, Some(decl));
        self.with_node(|node| {
            let data = open_pubsub(node, o, me, false, key, sizing)?;
            let need = borrowed_for(policy);
            let has = data.static_config().subscriber_max_borrowed_samples();
            let max_buffer = data.static_config().subscriber_max_buffer_size();
            if has < need || max_buffer < queue_len(policy) {
                return Err(open_err(
                    me,
                    format!(
                        "the service of {o} was sized for queues of {max_buffer} and {has} held \
                         samples, this input ({policy:?}) needs {} and {need}: give the ports the \
                         declarations of every component, or set the connection's queue",
                        queue_len(policy)
                    ),
                ));
            }
            let sub = with_cleanup(node, me, "the subscriber", || {
                data.subscriber_builder()
                    .buffer_size(queue_len(policy))
                    .create()
            })?;
            let events = if woken {
                let service = super::wire::output_service(o);
                Some(listener(
                    node,
                    me,
                    &service,
                    output_events(&sizing),
                    "the listener",
                )?)
            } else {
                None
            };
            Ok((Source::new(sub, data), events))
        })
    }
}

impl ShmPorts {
    /// The estimated bytes of the data segment the output `component.port` creates.
    pub fn output_segment_bytes(&self, component: &str, decl: &PortDecl) -> usize {
        let me = Endpoint::new(component, &decl.name);
        let s = self.shared.table.output_sizing(&me, None);
        segment_bytes(&s, payload_lines(decl))
    }
}

impl ShmPorts {
    /// The iceoryx2 publisher of the output `component.decl` (also the tap of an output whose
    /// inputs are reached over another backend: see `crate::tap`).
    pub(crate) fn open_iox_publisher(
        &self,
        component: &str,
        decl: &PortDecl,
    ) -> Result<IoxPublisher, PortOpenError> {
        let sh = &self.shared;
        let me = resolve::output(&sh.table, component, decl)?;
        let sizing = sh.table.output_sizing(&me, None);
        let lines = payload_lines(decl);
        let need = segment_bytes(&sizing, lines);
        if need > sh.max_segment_bytes {
            return Err(open_err(
                &me,
                format!(
                    "its data segment would need {need} bytes ({} subscribers, queues of {}, {} \
                     bytes a sample), more than the maximum {}",
                    sizing.max_subscribers,
                    sizing.max_buffer,
                    lines * LINE,
                    sh.max_segment_bytes
                ),
            ));
        }
        let key = TypeKey::of_payload(&decl.payload);
        sh.with_node(|node| {
            let data = open_pubsub(node, &me, &me, true, &key, sizing)?;
            let publisher = with_cleanup(node, &me, "the publisher", || {
                data.publisher_builder()
                    .initial_max_slice_len(lines)
                    .max_loaned_samples(MAX_LOANS)
                    .allocation_strategy(AllocationStrategy::Static)
                    .backpressure_strategy(BackpressureStrategy::DiscardData)
                    .create()
            })?;
            let service = super::wire::output_service(&me);
            let (event, notifier) =
                arrival_notifier(node, &me, &service, output_events(&sizing), "the notifier")?;
            Ok(IoxPublisher::new(
                publisher,
                notifier,
                data,
                event,
                Payload::of(decl),
            ))
        })
    }
}

impl PortProvider for ShmPorts {
    fn open_publisher(
        &self,
        component: &str,
        decl: &PortDecl,
    ) -> Result<Box<dyn RawPublisher>, PortOpenError> {
        Ok(Box::new(self.open_iox_publisher(component, decl)?))
    }

    fn open_subscriber(
        &self,
        component: &str,
        decl: &PortDecl,
        wake: Option<Wake>,
    ) -> Result<Box<dyn RawSubscriber>, PortOpenError> {
        let sh = &self.shared;
        let input = resolve::input(
            &sh.table,
            component,
            decl,
            wake.is_some(),
            sh.thread_running(),
        )?;
        let me = &input.me;
        let key = TypeKey::of_payload(&decl.payload);
        let mut sources = Vec::with_capacity(input.outputs.len());
        let mut wakes = Vec::new();
        for o in &input.outputs {
            let (source, events) = sh.open_source(&input, o, decl, &key, wake.is_some())?;
            if let (Some(w), Some((ev, l))) = (&wake, events) {
                wakes.push((sh.register(me, l, w.clone())?, ev));
            }
            sources.push(source);
        }
        Ok(Box::new(IoxSubscriber::new(sources, input.policy, wakes)))
    }

    fn open_server(
        &self,
        component: &str,
        decl: &ServiceDecl,
        wake: Wake,
    ) -> Result<Box<dyn RawServer>, PortOpenError> {
        let sh = &self.shared;
        let provided = resolve::provided(&sh.table, component, decl, sh.thread_running())?;
        let (me, callers) = (&provided.me, &provided.callers);
        let key = TypeKey::of_service(decl);
        let (_, nodes) = service_sizing(&sh.table, me);
        let max_response = max_response_bytes(&decl.methods);
        let (rr, server, ev, listener, caller_events) = sh.with_node(|node| {
            let rr = open_rr(node, me, me, false, &key, &sh.table)?;
            let server = with_cleanup(node, me, "the server", || {
                rr.server_builder()
                    .initial_max_slice_len(lines_for(max_response))
                    .max_loaned_responses_per_request(1)
                    .allocation_strategy(AllocationStrategy::Static)
                    .backpressure_strategy(BackpressureStrategy::DiscardData)
                    .create()
            })?;
            let requests = request_events(callers.len(), nodes);
            let (ev, l) = listener(
                node,
                me,
                &super::wire::server_service(me),
                requests,
                "the listener",
            )?;
            let mut caller_events = Vec::with_capacity(callers.len());
            for c in callers {
                caller_events.push(arrival_notifier(
                    node,
                    me,
                    &super::wire::caller_event(c),
                    response_events(nodes),
                    "a caller's notifier",
                )?);
            }
            Ok::<_, PortOpenError>((rr, server, ev, l, caller_events))
        })?;
        let reg = sh.register(me, listener, wake)?;
        let mut events = vec![ev];
        let mut notifiers = Vec::with_capacity(caller_events.len());
        for (f, n) in caller_events {
            events.push(f);
            notifiers.push(Some(n));
        }
        Ok(Box::new(IoxServer::new(
            server,
            notifiers,
            max_response,
            rr,
            events,
            Some(reg),
        )))
    }

    fn open_client(
        &self,
        component: &str,
        decl: &ServiceDecl,
    ) -> Result<Box<dyn RawClient>, PortOpenError> {
        let sh = &self.shared;
        let required = resolve::required(&sh.table, component, decl)?;
        let (me, provided) = (&required.me, &required.provided);
        let key = TypeKey::of_service(decl);
        let (_, nodes) = service_sizing(&sh.table, provided);
        let (rr, client, events, listener, notifier) = sh.with_node(|node| {
            let rr = open_rr(node, provided, me, true, &key, &sh.table)?;
            let client = with_cleanup(node, me, "the client", || {
                rr.client_builder()
                    .initial_max_slice_len(lines_for(max_request_bytes(&decl.methods)))
                    .max_active_requests(MAX_PENDING)
                    .allocation_strategy(AllocationStrategy::Static)
                    .backpressure_strategy(BackpressureStrategy::DiscardData)
                    .create()
            })?;
            let responses = response_events(nodes);
            let (own, listener) = listener(
                node,
                me,
                &super::wire::caller_event(me),
                responses,
                "the response listener",
            )?;
            let requests = request_events(sh.table.callers_of(provided).len(), nodes);
            let (req, notifier) = arrival_notifier(
                node,
                me,
                &super::wire::server_service(provided),
                requests,
                "the request notifier",
            )?;
            Ok::<_, PortOpenError>((rr, client, vec![own, req], listener, notifier))
        })?;
        Ok(Box::new(IoxClient::new(
            client,
            listener,
            notifier,
            decl.methods.clone(),
            required.caller,
            sh.call_wait,
            sh.node.clone(),
            rr,
            events,
        )))
    }
}
