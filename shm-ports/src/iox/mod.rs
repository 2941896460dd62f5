//! The iceoryx2 backend (same host): service naming, wire headers, type attributes and the
//! helpers that open services with sizes derived from the connection table.
//!
//! | port | iceoryx2 services (names relative to the namespace) |
//! |---|---|
//! | data/event output `c.p` | publish-subscribe `opros/p/c/p` (`[Line64]`, user header [`SampleHeader`]) and event `opros/p/c/p` (publish, then notify) |
//! | data/event input | a subscriber on the service of every connected output, a listener on their events when it must be woken |
//! | provided service `c.p` | request-response `opros/s/c/p` and event `opros/s/c/p` (a request arrived) |
//! | required service `c.q` | a client of the provided port's service and event `opros/c/c/q` (a response arrived) |
//! | the port service thread | event `opros/ctl/<node id>` (commands, stop) |

pub mod client;
mod names;
pub mod pool;
pub(crate) mod publisher;
pub(crate) mod server;
pub mod service;
pub(crate) mod subscriber;
pub mod thread;

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::event_id::EventId;
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::service::attribute::{AttributeSet, AttributeSpecifier, AttributeVerifier};
use iceoryx2::service::service_name::ServiceName;
use rt_executor::port::{PayloadType, PortOpenError, ServiceDecl};

use crate::table::Endpoint;
pub use names::check_port_names;
pub use service::PooledIpc;

/// The service variant of every port.
pub(crate) type Svc = PooledIpc;

/// One 64-byte line: the element of every payload, so that payloads are 64-byte aligned without
/// padding each byte (iceoryx2's `payload_alignment` on `[u8]` pads every element).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[repr(align(64))]
#[type_name("opros::Line64")]
pub struct Line64(pub [u8; 64]);

/// Bytes of one [`Line64`].
pub(crate) const LINE: usize = 64;

/// Lines needed for `bytes` (at least one: iceoryx2 does not loan empty slices of a port).
pub(crate) fn lines_for(bytes: usize) -> usize {
    bytes.div_ceil(LINE).max(1)
}

/// The user header of every data/event sample.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("opros::SampleHeader")]
pub struct SampleHeader {
    /// Identifies one incarnation of a publisher (a restarted process has a new epoch).
    pub epoch: u64,
    /// Sequence number of the sample within its epoch, from 0, without gaps at the sender.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` at send, in ns (orders samples of several outputs at one input).
    pub stamp_ns: u64,
    /// Payload bytes (the lines may hold more).
    pub bytes: u64,
    /// `CLOCK_MONOTONIC` when the publisher was created, in ns: an input that existed before
    /// then was connected for the whole epoch, so a first sample with `seq = k` means `k` lost.
    pub started_ns: u64,
    /// The first sequence number sent after the publisher last saw its set of subscribers change.
    pub join_seq: u64,
    /// When it saw that change (`CLOCK_MONOTONIC`, ns). An input created before then joined at
    /// the latest at `join_seq`, so a first sample `seq` means at least `seq - join_seq` lost
    /// (exact when it is the input that joined last; never more than were lost).
    pub join_ns: u64,
}

/// The user header of a request.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("opros::RequestHeader")]
pub struct RequestHeader {
    /// Index of the method in the service declaration.
    pub method: u16,
    /// Index of the calling required port among the provided port's callers.
    pub caller: u16,
    /// Bit 0: notify the caller's response event when answering (it may sleep on it).
    pub flags: u32,
    /// The caller's call number.
    pub call: u64,
    /// Request payload bytes.
    pub bytes: u64,
}

/// The user header of a response.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("opros::ResponseHeader")]
pub struct ResponseHeader {
    /// 0: answered; 1: the provider refused the request.
    pub status: u32,
    /// Padding.
    pub reserved: u32,
    /// The call number of the request.
    pub call: u64,
    /// Response payload bytes.
    pub bytes: u64,
}

/// `RequestHeader::flags`: the caller may sleep on its response event.
pub(crate) const FLAG_NOTIFY_CALLER: u32 = 1;

/// The provider answered.
pub(crate) const STATUS_OK: u32 = 0;
/// The provider refused the request (`on_request` failed, or the component is not Active).
pub(crate) const STATUS_FAILED: u32 = 1;

/// Event id the port service thread's control event uses for commands.
pub(crate) const EVENT_COMMAND: EventId = EventId::new(1);
/// Event id of "a sample or request arrived".
pub(crate) const EVENT_ARRIVED: EventId = EventId::new(2);
/// Event id iceoryx2 sends when a notifier's node was found dead and cleaned up.
pub(crate) const EVENT_PEER_DEAD: EventId = EventId::new(3);

/// Service name of an output's data and event services.
pub(crate) fn output_service(output: &Endpoint) -> String {
    format!("opros/p/{}/{}", output.component, output.port)
}

/// Service name of a provided port's request-response and request-event services.
pub(crate) fn server_service(provided: &Endpoint) -> String {
    format!("opros/s/{}/{}", provided.component, provided.port)
}

/// Service name of a required port's response event.
pub(crate) fn caller_event(required: &Endpoint) -> String {
    format!("opros/c/{}/{}", required.component, required.port)
}

pub(crate) fn service_name(name: &str, at: &Endpoint) -> Result<ServiceName, PortOpenError> {
    ServiceName::new(name)
        .map_err(|e| transport_err(at, format!("invalid service name '{name}': {e:?}")))
}

/// A cold-path transport error for `at`.
pub(crate) fn transport_err(at: &Endpoint, message: impl Into<String>) -> PortOpenError {
    PortOpenError::Transport {
        component: at.component.clone(),
        port: at.port.clone(),
        message: message.into(),
    }
}

/// A new publisher/server incarnation id: the process id and the time, so that a restarted
/// process never reuses one.
pub(crate) fn new_epoch() -> u64 {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let pid = u64::from(std::process::id());
    let now = rt_executor::MonoTime::now().as_nanos();
    (pid << 40) ^ now ^ (COUNTER.fetch_add(1, Ordering::Relaxed) << 20)
}

/// The type description two ends compare: (type name, layout).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct TypeKey {
    pub name: String,
    pub layout: String,
}

impl TypeKey {
    pub(crate) fn of_payload(p: &PayloadType) -> TypeKey {
        TypeKey {
            name: p.name.clone(),
            layout: format!(
                "size={};align={};{}",
                p.element_size,
                p.element_align,
                if p.slice { "slice" } else { "value" }
            ),
        }
    }

    pub(crate) fn of_service(s: &ServiceDecl) -> TypeKey {
        let sig = s
            .methods
            .iter()
            .map(|m| format!("{}({})->{}", m.name, m.request.name, m.response.name))
            .collect::<Vec<_>>()
            .join(",");
        let layout = if sig.len() <= 200 {
            sig
        } else {
            format!("signature#{:016x}", fnv1a(sig.as_bytes()))
        };
        TypeKey {
            name: s.service_type.clone(),
            layout,
        }
    }
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

const ATTR_TYPE: &str = "opros.type";
const ATTR_LAYOUT: &str = "opros.layout";
const ATTR_CREATOR: &str = "opros.creator";

fn attr_err(at: &Endpoint, what: &str) -> PortOpenError {
    transport_err(
        at,
        format!("cannot express '{what}' as an iceoryx2 attribute (ASCII, at most 256 bytes)"),
    )
}

pub(crate) fn verifier(at: &Endpoint, t: &TypeKey) -> Result<AttributeVerifier, PortOpenError> {
    let k1 = ATTR_TYPE.try_into().map_err(|_| attr_err(at, ATTR_TYPE))?;
    let v1 = t
        .name
        .as_str()
        .try_into()
        .map_err(|_| attr_err(at, &t.name))?;
    let k2 = ATTR_LAYOUT
        .try_into()
        .map_err(|_| attr_err(at, ATTR_LAYOUT))?;
    let v2 = t
        .layout
        .as_str()
        .try_into()
        .map_err(|_| attr_err(at, &t.layout))?;
    AttributeVerifier::new()
        .require(&k1, &v1)
        .and_then(|v| v.require(&k2, &v2))
        .map_err(|e| transport_err(at, format!("attributes: {e:?}")))
}

pub(crate) fn specifier(at: &Endpoint, t: &TypeKey) -> Result<AttributeSpecifier, PortOpenError> {
    let k1 = ATTR_TYPE.try_into().map_err(|_| attr_err(at, ATTR_TYPE))?;
    let v1 = t
        .name
        .as_str()
        .try_into()
        .map_err(|_| attr_err(at, &t.name))?;
    let k2 = ATTR_LAYOUT
        .try_into()
        .map_err(|_| attr_err(at, ATTR_LAYOUT))?;
    let v2 = t
        .layout
        .as_str()
        .try_into()
        .map_err(|_| attr_err(at, &t.layout))?;
    let k3 = ATTR_CREATOR
        .try_into()
        .map_err(|_| attr_err(at, ATTR_CREATOR))?;
    let creator = at.to_string();
    let v3 = creator
        .as_str()
        .try_into()
        .map_err(|_| attr_err(at, &creator))?;
    AttributeSpecifier::new()
        .define(&k1, &v1)
        .and_then(|s| s.define(&k2, &v2))
        .and_then(|s| s.define(&k3, &v3))
        .map_err(|e| transport_err(at, format!("attributes: {e:?}")))
}

/// Reads (creator, type) back from a service's attributes.
pub(crate) fn read_attrs(attrs: &AttributeSet) -> (String, TypeKey) {
    let get = |k: &str| -> String {
        let Ok(key) = k.try_into() else {
            return String::new();
        };
        attrs
            .key_value(&key, 0)
            .map(|v| v.to_string())
            .unwrap_or_default()
    };
    (
        get(ATTR_CREATOR),
        TypeKey {
            name: get(ATTR_TYPE),
            layout: get(ATTR_LAYOUT),
        },
    )
}

/// The `Incompatible` error: `me` (of type `mine`) against the service's creator.
pub(crate) fn incompatible(
    me: &Endpoint,
    mine: &TypeKey,
    me_is_source: bool,
    attrs: &AttributeSet,
) -> PortOpenError {
    let (creator, theirs) = read_attrs(attrs);
    // Same name: the layouts differ, so show them.
    let same_name = theirs.name == mine.name;
    let show = |t: &TypeKey| {
        if t.name.is_empty() {
            "an untyped service".to_string()
        } else if same_name {
            format!("{} [{}]", t.name, t.layout)
        } else {
            t.name.clone()
        }
    };
    let (mine_s, theirs_s) = (show(mine), show(&theirs));
    let creator = if creator.is_empty() {
        "the existing service".to_string()
    } else {
        creator
    };
    if me_is_source {
        PortOpenError::Incompatible {
            from_port: me.to_string(),
            from_type: mine_s,
            to_port: creator,
            to_type: theirs_s,
        }
    } else {
        PortOpenError::Incompatible {
            from_port: creator,
            from_type: theirs_s,
            to_port: me.to_string(),
            to_type: mine_s,
        }
    }
}

/// How an open of a typed service went.
pub(crate) enum OpenOutcome<F> {
    /// Opened or created.
    Ok(F),
    /// It exists with other attributes.
    Incompatible(PortOpenError),
}

/// Opens a service with `verify`, or creates it with `define`; retries the race where two
/// processes create at once, and cleans up dead nodes once if the service is full.
pub(crate) fn open_or_create_typed<F, EO: std::fmt::Debug, EC: std::fmt::Debug>(
    node: &Node<Svc>,
    at: &Endpoint,
    what: &str,
    mut open: impl FnMut() -> Result<F, (bool, EO)>,
    mut create: impl FnMut() -> Result<F, (bool, EC)>,
    read_existing: impl Fn() -> Option<PortOpenError>,
) -> Result<OpenOutcome<F>, PortOpenError> {
    let mut cleaned = false;
    for _ in 0..50 {
        match open() {
            Ok(f) => return Ok(OpenOutcome::Ok(f)),
            Err((true, _)) => match create() {
                Ok(f) => return Ok(OpenOutcome::Ok(f)),
                Err((true, _)) => continue, // created by someone else meanwhile: open it
                Err((false, e)) => {
                    return Err(transport_err(at, format!("cannot create {what}: {e:?}")));
                }
            },
            Err((false, e)) => {
                let text = format!("{e:?}");
                if text.contains("IncompatibleAttributes")
                    && let Some(err) = read_existing()
                {
                    return Ok(OpenOutcome::Incompatible(err));
                }
                if !cleaned && text.contains("DoesNotSupportRequestedAmountOf") {
                    cleaned = true;
                    node.try_cleanup_dead_nodes();
                    continue;
                }
                if text.contains("ServiceInCorruptedState") || text.contains("Interrupt") {
                    std::thread::sleep(Duration::from_millis(2));
                    continue;
                }
                return Err(transport_err(at, format!("cannot open {what}: {e:?}")));
            }
        }
    }
    Err(transport_err(
        at,
        format!("cannot open or create {what}: it keeps appearing and disappearing"),
    ))
}

/// Sizing of an event service.
#[derive(Debug, Clone, Copy)]
pub(crate) struct EventSizing {
    pub notifiers: usize,
    pub listeners: usize,
    pub nodes: usize,
}

/// Opens (or creates) an event service. Events carry no type; no attributes.
pub(crate) fn open_event(
    node: &Node<Svc>,
    at: &Endpoint,
    name: &str,
    sizing: EventSizing,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Svc>, PortOpenError> {
    let sn = service_name(name, at)?;
    let mut last = String::new();
    for _ in 0..50 {
        let r = match node.service_builder(&sn).event().open() {
            Ok(f) => Ok(f),
            Err(e) if format!("{e:?}").contains("DoesNotExist") => node
                .service_builder(&sn)
                .event()
                .max_notifiers(sizing.notifiers)
                .max_listeners(sizing.listeners)
                .max_nodes(sizing.nodes)
                .event_id_max_value(7)
                .notifier_dead_event(EVENT_PEER_DEAD)
                .disable_notifier_created_event()
                .disable_notifier_dropped_event()
                .create()
                .map_err(|e| format!("{e:?}")),
            Err(e) => Err(format!("{e:?}")),
        };
        match r {
            Ok(f) => return Ok(f),
            Err(e) => {
                last = e;
                if last.contains("AlreadyExists")
                    || last.contains("DoesNotExist")
                    || last.contains("ServiceInCorruptedState")
                    || last.contains("IsBeingCreated")
                    || last.contains("Interrupt")
                {
                    std::thread::sleep(Duration::from_millis(2));
                    continue;
                }
                break;
            }
        }
    }
    Err(transport_err(
        at,
        format!("cannot open event service '{name}': {last}"),
    ))
}
