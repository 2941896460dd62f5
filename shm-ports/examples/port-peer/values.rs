//! The payload types the peer speaks, and how it writes and checks values in them.

use rt_executor::port::{InputPolicy, PayloadType};

use crate::fail;

/// `u64`, `u32`, `f64`, `[u8]`, `[u64]` or `[i32]`.
pub fn payload(ty: &str) -> PayloadType {
    let (name, size, slice) = match ty {
        "u64" => ("u64", 8, false),
        "u32" => ("u32", 4, false),
        "f64" => ("f64", 8, false),
        "[u8]" => ("[u8]", 1, true),
        "[u64]" => ("[u64]", 8, true),
        "[i32]" => ("[i32]", 4, true),
        other => fail(&format!("unknown type {other}")),
    };
    PayloadType {
        name: name.into(),
        element_size: size,
        element_align: size,
        slice,
    }
}

/// `fifoN`, `lifoN` or `last`.
pub fn policy(s: &str) -> InputPolicy {
    if s == "last" {
        InputPolicy::Last
    } else if let Some(n) = s.strip_prefix("fifo") {
        InputPolicy::Fifo {
            size: n.parse().unwrap_or_else(|_| fail("bad fifo size")),
        }
    } else if let Some(n) = s.strip_prefix("lifo") {
        InputPolicy::Lifo {
            size: n.parse().unwrap_or_else(|_| fail("bad lifo size")),
        }
    } else {
        fail(&format!("unknown policy {s}"))
    }
}

/// Writes `v` into a sample: every element of a slice, both ends of `[u8]`.
pub fn write_value(ty: &PayloadType, dst: &mut [u8], v: u64) {
    match ty.name.as_str() {
        "u32" => dst[..4].copy_from_slice(&(v as u32).to_ne_bytes()),
        "f64" => dst[..8].copy_from_slice(&(v as f64).to_ne_bytes()),
        "[u64]" => {
            for c in dst.chunks_exact_mut(8) {
                c.copy_from_slice(&v.to_ne_bytes());
            }
        }
        "[i32]" => {
            for c in dst.chunks_exact_mut(4) {
                c.copy_from_slice(&(v as i32).to_ne_bytes());
            }
        }
        _ => {
            let n = dst.len();
            if n >= 8 {
                dst[..8].copy_from_slice(&v.to_ne_bytes());
                dst[n - 8..].copy_from_slice(&v.to_ne_bytes());
            } else {
                dst.fill(v as u8);
            }
        }
    }
}

/// Reads the value, or `None` if the payload is not consistent (checks every element of
/// `[u64]` and `[i32]`, and both ends of `[u8]`).
pub fn read_value(ty: &PayloadType, src: &[u8]) -> Option<u64> {
    let word = |b: &[u8]| u64::from_ne_bytes(b.try_into().unwrap_or([0; 8]));
    match ty.name.as_str() {
        "u32" => Some(u64::from(u32::from_ne_bytes(
            src.get(..4)?.try_into().ok()?,
        ))),
        "f64" => Some(f64::from_ne_bytes(src.get(..8)?.try_into().ok()?) as u64),
        "[u64]" => {
            let first = word(src.get(..8)?);
            src.chunks_exact(8)
                .all(|c| word(c) == first)
                .then_some(first)
        }
        "[i32]" => {
            let first = src.get(..4)?;
            (src.len().is_multiple_of(4) && src.chunks_exact(4).all(|c| c == first))
                .then(|| i32::from_ne_bytes(first.try_into().unwrap_or([0; 4])) as u64)
        }
        _ if src.len() >= 8 => {
            let first = word(&src[..8]);
            (word(&src[src.len() - 8..]) == first).then_some(first)
        }
        _ => src.first().map(|&b| u64::from(b)),
    }
}
