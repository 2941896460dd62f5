//! Opening iceoryx2 services: type attributes (and the error when they differ), open-or-create
//! with the races and dead peers of several processes, and event services.

use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::service::attribute::{AttributeSet, AttributeSpecifier, AttributeVerifier};
use iceoryx2::service::service_name::ServiceName;
use rt_executor::port::PortOpenError;

use super::wire::{EVENT_PEER_DEAD, EventService, Svc};
use crate::common::{TypeKey, open_err};
use crate::table::Endpoint;

pub(crate) fn service_name(name: &str, at: &Endpoint) -> Result<ServiceName, PortOpenError> {
    ServiceName::new(name)
        .map_err(|e| open_err(at, format!("invalid service name '{name}': {e:?}")))
}

const ATTR_TYPE: &str = "opros.type";
const ATTR_LAYOUT: &str = "opros.layout";
const ATTR_CREATOR: &str = "opros.creator";

fn attr_err(at: &Endpoint, what: &str) -> PortOpenError {
    open_err(
        at,
        format!("cannot express '{what}' as an iceoryx2 attribute (ASCII, at most 256 bytes)"),
    )
}

/// `key` and `value` as an iceoryx2 attribute pair.
fn attr<K, V>(at: &Endpoint, key: &str, value: &str) -> Result<(K, V), PortOpenError>
where
    for<'a> K: TryFrom<&'a str>,
    for<'a> V: TryFrom<&'a str>,
{
    let k = K::try_from(key).map_err(|_| attr_err(at, key))?;
    let v = V::try_from(value).map_err(|_| attr_err(at, value))?;
    Ok((k, v))
}

fn verifier(at: &Endpoint, t: &TypeKey) -> Result<AttributeVerifier, PortOpenError> {
    let (k1, v1) = attr(at, ATTR_TYPE, &t.name)?;
    let (k2, v2) = attr(at, ATTR_LAYOUT, &t.layout)?;
    AttributeVerifier::new()
        .require(&k1, &v1)
        .and_then(|v| v.require(&k2, &v2))
        .map_err(|e| open_err(at, format!("attributes: {e:?}")))
}

pub(crate) fn specifier(at: &Endpoint, t: &TypeKey) -> Result<AttributeSpecifier, PortOpenError> {
    let (k1, v1) = attr(at, ATTR_TYPE, &t.name)?;
    let (k2, v2) = attr(at, ATTR_LAYOUT, &t.layout)?;
    let (k3, v3) = attr(at, ATTR_CREATOR, &at.to_string())?;
    AttributeSpecifier::new()
        .define(&k1, &v1)
        .and_then(|s| s.define(&k2, &v2))
        .and_then(|s| s.define(&k3, &v3))
        .map_err(|e| open_err(at, format!("attributes: {e:?}")))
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
    let creator = if creator.is_empty() {
        "the existing service".to_string()
    } else {
        creator
    };
    crate::common::incompatible(me, mine, creator, &theirs, me_is_source)
}

/// The name of a typed service and the attributes to open it with (`verifier`) or create it
/// with (`specifier`).
pub(crate) fn typed(
    name: &str,
    me: &Endpoint,
    key: &TypeKey,
) -> Result<(ServiceName, AttributeVerifier, AttributeSpecifier), PortOpenError> {
    Ok((
        service_name(name, me)?,
        verifier(me, key)?,
        specifier(me, key)?,
    ))
}

/// Opens a service with `verify`, or creates it with `define`; retries the race where two
/// processes create at once, and cleans up dead nodes once if the service is full. An existing
/// service of another type is the `Incompatible` error `read_existing` makes.
pub(crate) fn open_or_create_typed<F, EO: std::fmt::Debug, EC: std::fmt::Debug>(
    node: &Node<Svc>,
    at: &Endpoint,
    what: &str,
    mut open: impl FnMut() -> Result<F, (bool, EO)>,
    mut create: impl FnMut() -> Result<F, (bool, EC)>,
    read_existing: impl Fn() -> Option<PortOpenError>,
) -> Result<F, PortOpenError> {
    let mut cleaned = false;
    for _ in 0..50 {
        match open() {
            Ok(f) => return Ok(f),
            Err((true, _)) => match create() {
                Ok(f) => return Ok(f),
                Err((true, _)) => continue, // created by someone else meanwhile: open it
                Err((false, e)) => {
                    return Err(open_err(at, format!("cannot create {what}: {e:?}")));
                }
            },
            Err((false, e)) => {
                let text = format!("{e:?}");
                if text.contains("IncompatibleAttributes")
                    && let Some(err) = read_existing()
                {
                    return Err(err);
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
                return Err(open_err(at, format!("cannot open {what}: {e:?}")));
            }
        }
    }
    Err(open_err(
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
) -> Result<EventService, PortOpenError> {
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
    Err(open_err(
        at,
        format!("cannot open event service '{name}': {last}"),
    ))
}
