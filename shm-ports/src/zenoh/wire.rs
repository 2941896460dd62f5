//! What travels on the wire besides the payload: key expressions, the headers carried as Zenoh
//! attachments, and the type descriptions carried in liveliness tokens.
//!
//! | what | key expression (`<app>` escaped, see [`escape`]) |
//! |---|---|
//! | data/event output `c.p` | `opros/<app>/p/<c>/<p>` (put, attachment [`DataHeader`]) |
//! | provided service `c.p` | `opros/<app>/s/<c>/<p>` (queryable; query attachment [`CallHeader`]) |
//! | a port's type | liveliness token `opros/<app>/t/<role>/<c>/<p>/<type name>/<layout>` (role `o` output, `i` input, `s` provided, `r` required) |
//! | an engine (node) | liveliness token `opros/<app>/n/<node>` |
//!
//! Every host of an application derives the same keys from the application name and the
//! connection table: nothing random (unlike the per-run shared-memory namespace).

use crate::common::{TypeKey, fnv1a};
use crate::table::Endpoint;

/// Escapes one key-expression chunk: `[A-Za-z0-9_.-]` stay, every other byte becomes `%XX`.
/// Zenoh reserves `*`, `$`, `?`, `#`, `/` and chunks that start with `@`; the result never
/// contains them and is never empty (an empty text becomes `%`).
pub(crate) fn escape(text: &str) -> String {
    if text.is_empty() {
        return "%".into();
    }
    let mut out = String::with_capacity(text.len());
    for b in text.bytes() {
        if b.is_ascii_alphanumeric() || matches!(b, b'_' | b'.' | b'-') {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

/// The inverse of [`escape`] (`None` for malformed escapes).
pub(crate) fn unescape(chunk: &str) -> Option<String> {
    if chunk == "%" {
        return Some(String::new());
    }
    let bytes = chunk.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = chunk.get(i + 1..i + 3)?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

/// The role of a port in a type token.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Role {
    Output,
    Input,
    Provided,
    Required,
}

impl Role {
    fn tag(self) -> &'static str {
        match self {
            Role::Output => "o",
            Role::Input => "i",
            Role::Provided => "s",
            Role::Required => "r",
        }
    }
}

/// The key expressions of one application.
#[derive(Debug, Clone)]
pub(crate) struct Keys {
    prefix: String,
}

impl Keys {
    pub(crate) fn new(application: &str) -> Keys {
        Keys {
            prefix: format!("opros/{}", escape(application)),
        }
    }

    fn port(e: &Endpoint) -> String {
        format!("{}/{}", escape(&e.component), escape(&e.port))
    }

    /// Where an output publishes.
    pub(crate) fn data(&self, output: &Endpoint) -> String {
        format!("{}/p/{}", self.prefix, Self::port(output))
    }

    /// Where a provided port answers.
    pub(crate) fn service(&self, provided: &Endpoint) -> String {
        format!("{}/s/{}", self.prefix, Self::port(provided))
    }

    /// The type token of a port.
    pub(crate) fn token(&self, role: Role, e: &Endpoint, t: &TypeKey) -> String {
        format!(
            "{}/t/{}/{}/{}/{}",
            self.prefix,
            role.tag(),
            Self::port(e),
            escape(&t.name),
            escape(&t.layout)
        )
    }

    /// Every type token of a port (whatever its type).
    pub(crate) fn token_pattern(&self, role: Role, e: &Endpoint) -> String {
        format!("{}/t/{}/{}/**", self.prefix, role.tag(), Self::port(e))
    }

    /// Reads the type back from a token key of `e` in `role`.
    pub(crate) fn parse_token(&self, role: Role, e: &Endpoint, key: &str) -> Option<TypeKey> {
        let head = format!("{}/t/{}/{}/", self.prefix, role.tag(), Self::port(e));
        let rest = key.strip_prefix(&head)?;
        let (name, layout) = rest.split_once('/')?;
        Some(TypeKey {
            name: unescape(name)?,
            layout: unescape(layout)?,
        })
    }

    /// The liveliness token of an engine.
    pub(crate) fn node(&self, node: &str) -> String {
        format!("{}/n/{}", self.prefix, escape(node))
    }

    /// Every engine's token.
    pub(crate) fn nodes(&self) -> String {
        format!("{}/n/*", self.prefix)
    }

    /// The node name of an engine token.
    pub(crate) fn parse_node(&self, key: &str) -> Option<String> {
        unescape(key.strip_prefix(&format!("{}/n/", self.prefix))?)
    }
}

/// A 64-bit FNV-1a hash of a type description (name, a zero byte, layout), carried in every
/// header, so that a sample or a request of another type is refused even if the connect-time
/// check could not see the peer.
pub(crate) fn type_hash(t: &TypeKey) -> u64 {
    fnv1a(t.name.bytes().chain([0u8]).chain(t.layout.bytes()))
}

/// The attachment of every data/event sample (32 bytes, little-endian).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct DataHeader {
    /// One incarnation of a publisher (a restarted process has a new epoch).
    pub epoch: u64,
    /// Sequence number within the epoch, from 0, without gaps at the sender.
    pub seq: u64,
    /// Payload bytes.
    pub bytes: u64,
    /// [`type_hash`] of the output's type.
    pub type_hash: u64,
}

impl DataHeader {
    pub(crate) const SIZE: usize = 32;

    pub(crate) fn encode(&self) -> [u8; Self::SIZE] {
        let mut b = [0u8; Self::SIZE];
        b[0..8].copy_from_slice(&self.epoch.to_le_bytes());
        b[8..16].copy_from_slice(&self.seq.to_le_bytes());
        b[16..24].copy_from_slice(&self.bytes.to_le_bytes());
        b[24..32].copy_from_slice(&self.type_hash.to_le_bytes());
        b
    }

    pub(crate) fn decode(b: &[u8]) -> Option<DataHeader> {
        if b.len() != Self::SIZE {
            return None;
        }
        let w = |i: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&b[i..i + 8]);
            u64::from_le_bytes(a)
        };
        Some(DataHeader {
            epoch: w(0),
            seq: w(8),
            bytes: w(16),
            type_hash: w(24),
        })
    }
}

/// The attachment of every request (24 bytes, little-endian).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct CallHeader {
    /// Index of the method in the service declaration.
    pub method: u16,
    /// Index of the calling required port among the provided port's callers.
    pub caller: u16,
    /// Reserved (0).
    pub flags: u32,
    /// The caller's call number.
    pub call: u64,
    /// [`type_hash`] of the service type and signature.
    pub type_hash: u64,
}

impl CallHeader {
    pub(crate) const SIZE: usize = 24;

    pub(crate) fn encode(&self) -> [u8; Self::SIZE] {
        let mut b = [0u8; Self::SIZE];
        b[0..2].copy_from_slice(&self.method.to_le_bytes());
        b[2..4].copy_from_slice(&self.caller.to_le_bytes());
        b[4..8].copy_from_slice(&self.flags.to_le_bytes());
        b[8..16].copy_from_slice(&self.call.to_le_bytes());
        b[16..24].copy_from_slice(&self.type_hash.to_le_bytes());
        b
    }

    pub(crate) fn decode(b: &[u8]) -> Option<CallHeader> {
        if b.len() != Self::SIZE {
            return None;
        }
        let mut a2 = [0u8; 2];
        let mut a4 = [0u8; 4];
        let mut a8 = [0u8; 8];
        a2.copy_from_slice(&b[0..2]);
        let method = u16::from_le_bytes(a2);
        a2.copy_from_slice(&b[2..4]);
        let caller = u16::from_le_bytes(a2);
        a4.copy_from_slice(&b[4..8]);
        let flags = u32::from_le_bytes(a4);
        a8.copy_from_slice(&b[8..16]);
        let call = u64::from_le_bytes(a8);
        a8.copy_from_slice(&b[16..24]);
        let type_hash = u64::from_le_bytes(a8);
        Some(CallHeader {
            method,
            caller,
            flags,
            call,
            type_hash,
        })
    }
}

/// The error payload of a rejected request (`on_request` failed, component not Active).
pub(crate) const REJECTED: &[u8] = b"opros:rejected";
/// The error payload of a request whose header or type did not match.
pub(crate) const MALFORMED: &[u8] = b"opros:malformed";
/// Zenoh's own error payload when a query times out.
pub(crate) const ZENOH_TIMEOUT: &[u8] = b"Timeout";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escaping_round_trips_and_makes_valid_key_expressions() {
        for s in [
            "hello",
            "[f32]",
            "size=8;align=8;value",
            "a/b*c$d?e#f",
            "@admin",
            "Outer.Inner.Leaf",
            "",
            "żółw",
        ] {
            let e = escape(s);
            assert_eq!(unescape(&e).as_deref(), Some(s), "{s} -> {e}");
            let key = format!("opros/{e}/x");
            assert!(
                zenoh::key_expr::KeyExpr::try_from(key.clone()).is_ok(),
                "'{key}' is not a key expression"
            );
        }
    }

    #[test]
    fn tokens_carry_the_type_and_headers_round_trip() {
        let k = Keys::new("my app");
        let e = Endpoint::new("cam", "img");
        let t = TypeKey {
            name: "[f32]".into(),
            layout: "size=4;align=4;slice".into(),
        };
        let other = TypeKey {
            layout: "size=4;align=2;slice".into(),
            ..t.clone()
        };
        assert_ne!(type_hash(&t), type_hash(&other));
        let key = k.token(Role::Output, &e, &t);
        assert!(key.starts_with("opros/my%20app/t/o/cam/img/"), "{key}");
        assert_eq!(k.parse_token(Role::Output, &e, &key), Some(t.clone()));
        assert_eq!(k.parse_token(Role::Input, &e, &key), None);
        assert_eq!(k.parse_node(&k.node("arm/1")).as_deref(), Some("arm/1"));
        let h = DataHeader {
            epoch: 1,
            seq: u64::MAX,
            bytes: 4 << 20,
            type_hash: type_hash(&t),
        };
        assert_eq!(DataHeader::decode(&h.encode()), Some(h));
        let c = CallHeader {
            method: 3,
            caller: 9,
            flags: 0,
            call: 77,
            type_hash: 5,
        };
        assert_eq!(CallHeader::decode(&c.encode()), Some(c));
        assert_eq!(DataHeader::decode(&[0; 31]), None);
    }
}
