//! What both backends share: the 64-byte line every payload is made of, the type description
//! two ends compare, publisher epochs, payload sizes, the errors of opening a port, the
//! connection-resolution of every `open_*` ([`resolve`]), fixed slots and outstanding calls
//! ([`slots`]), and the port service thread's scheduling ([`thread`]).
//!
//! Nothing here knows iceoryx2 or Zenoh: `iox` and `zenoh` import this module, never each other.

pub(crate) mod resolve;
pub(crate) mod slots;
pub(crate) mod thread;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use rt_executor::port::{
    MethodDecl, PayloadType, PortCounters, PortDecl, PortOpenError, PortSendError, ServiceDecl,
};

use crate::table::Endpoint;

/// One 64-byte line: the element of every payload, so that payloads are 64-byte aligned without
/// padding each byte (iceoryx2's `payload_alignment` on `[u8]` pads every element). The Zenoh
/// ports' buffers are made of them too.
#[derive(Debug, Clone, Copy)]
#[repr(C)]
#[repr(align(64))]
pub struct Line64(pub [u8; 64]);

/// Bytes of one [`Line64`].
pub(crate) const LINE: usize = 64;

/// Lines needed for `bytes` (at least one: iceoryx2 does not loan empty slices of a port).
pub(crate) fn lines_for(bytes: usize) -> usize {
    bytes.div_ceil(LINE).max(1)
}

/// A cold-path error of opening the port `at`.
pub(crate) fn open_err(at: &Endpoint, message: impl Into<String>) -> PortOpenError {
    PortOpenError::Transport {
        component: at.component.clone(),
        port: at.port.clone(),
        message: message.into(),
    }
}

/// Counts a failed send and returns its error.
#[inline]
pub(crate) fn send_failed(counters: &PortCounters, e: PortSendError) -> PortSendError {
    PortCounters::bump(&counters.send_failures);
    e
}

/// A new publisher/server incarnation id: the process id and the time, so that a restarted
/// process never reuses one.
pub(crate) fn new_epoch() -> u64 {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let pid = u64::from(std::process::id());
    let now = rt_executor::MonoTime::now().as_nanos();
    (pid << 40) ^ now ^ (COUNTER.fetch_add(1, Ordering::Relaxed) << 20)
}

/// 64-bit FNV-1a of `bytes`.
pub(crate) fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    bytes.into_iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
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
            format!("signature#{:016x}", fnv1a(sig.bytes()))
        };
        TypeKey {
            name: s.service_type.clone(),
            layout,
        }
    }
}

/// The `Incompatible` error between `me` (of type `mine`) and `peer` (of type `theirs`);
/// `me_is_source` when `me` is the output or the required port. An empty type name is a
/// service that records no type.
pub(crate) fn incompatible(
    me: &Endpoint,
    mine: &TypeKey,
    peer: String,
    theirs: &TypeKey,
    me_is_source: bool,
) -> PortOpenError {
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
    let (mine_s, theirs_s) = (show(mine), show(theirs));
    if me_is_source {
        PortOpenError::Incompatible {
            from_port: me.to_string(),
            from_type: mine_s,
            to_port: peer,
            to_type: theirs_s,
        }
    } else {
        PortOpenError::Incompatible {
            from_port: peer,
            from_type: theirs_s,
            to_port: me.to_string(),
            to_type: mine_s,
        }
    }
}

/// The shape of a data/event port's payload, as its hot path needs it (`Copy`, no name).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Payload {
    /// Bytes of one element.
    pub element_size: usize,
    /// A slice of elements (else one value).
    pub slice: bool,
    /// Most elements a sample holds (1 for a value).
    pub max_len: usize,
}

impl Payload {
    /// The payload of a declared port.
    pub(crate) fn of(decl: &PortDecl) -> Payload {
        Payload {
            element_size: decl.payload.element_size,
            slice: decl.payload.slice,
            max_len: if decl.payload.slice {
                decl.max_len.max(1)
            } else {
                1
            },
        }
    }

    /// Bytes of a sample of `len` elements.
    #[inline]
    pub(crate) fn bytes_for(&self, len: usize) -> usize {
        if self.slice {
            self.element_size * len
        } else {
            self.element_size
        }
    }

    /// Bytes of the largest sample.
    pub(crate) fn max_bytes(&self) -> usize {
        self.bytes_for(self.max_len)
    }

    /// The error of a sample of more than `max_len` elements.
    #[inline]
    pub(crate) fn too_large(&self, len: usize) -> PortSendError {
        PortSendError::TooLarge {
            requested: len,
            max: self.max_len,
        }
    }

    /// Refuses a slice of more than `max_len` elements.
    #[inline]
    pub(crate) fn check_len(&self, len: usize) -> Result<(), PortSendError> {
        if self.slice && len > self.max_len {
            Err(self.too_large(len))
        } else {
            Ok(())
        }
    }
}

/// Bytes of the largest request of any method.
pub(crate) fn max_request_bytes(methods: &[MethodDecl]) -> usize {
    methods
        .iter()
        .map(|m| m.request.bytes_for(m.max_len.max(1)))
        .max()
        .unwrap_or(0)
}

/// Bytes of the largest response of any method.
pub(crate) fn max_response_bytes(methods: &[MethodDecl]) -> usize {
    methods
        .iter()
        .map(|m| m.response.element_size)
        .max()
        .unwrap_or(0)
}

/// The counters of a port, fresh.
pub(crate) fn counters() -> Arc<PortCounters> {
    Arc::new(PortCounters::default())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_keys_describe_layouts_and_mismatches_name_both_ends() {
        let u64t = PayloadType {
            name: "u64".into(),
            element_size: 8,
            element_align: 8,
            slice: false,
        };
        let k = TypeKey::of_payload(&u64t);
        assert_eq!(k.layout, "size=8;align=8;value");
        let other = TypeKey {
            name: "u64".into(),
            layout: "size=8;align=4;value".into(),
        };
        let me = Endpoint::new("view", "img");
        let e = incompatible(&me, &k, "cam.img".into(), &other, false);
        let text = e.to_string();
        for part in ["cam.img", "view.img", "align=4", "align=8"] {
            assert!(text.contains(part), "'{text}' lacks {part}");
        }
        let p = Payload {
            element_size: 4,
            slice: true,
            max_len: 10,
        };
        assert_eq!((p.bytes_for(3), p.max_bytes()), (12, 40));
        assert!(p.check_len(10).is_ok() && p.check_len(11).is_err());
        assert_eq!(lines_for(0), 1);
        assert_eq!(lines_for(65), 2);
    }
}
