//! Payload types: what a port carries, described so that both ends of a connection can compare
//! it at connect time ([`PayloadType`]), and the Rust types that may cross a process boundary
//! ([`PortData`], [`PortPayload`], [`port_data!`](crate::port_data)).

use serde::{Deserialize, Serialize};

/// A payload type as the two ends of a connection compare it.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct PayloadType {
    /// Canonical name: a Rust primitive (`u64`, `f64`, ...), `str`, a slice `[f64]`, `void`, or a
    /// registered struct name. Profiles map OPRoS' C++ names onto these (`int` → `i32`,
    /// `std::vector<double>` → `[f64]`, `std::string` → `str`).
    pub name: String,
    /// Size of one element in bytes.
    pub element_size: usize,
    /// Alignment of one element in bytes.
    pub element_align: usize,
    /// A variable-length slice of elements rather than one value.
    pub slice: bool,
}

impl PayloadType {
    /// Size in bytes of a payload of `len` elements (1 for a fixed-size type).
    pub fn bytes_for(&self, len: usize) -> usize {
        if self.slice {
            self.element_size * len
        } else {
            self.element_size
        }
    }
}

impl std::fmt::Display for PayloadType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name)
    }
}

/// A fixed-size value that can cross a process boundary by copying its bytes.
///
/// # Safety
///
/// The implementing type must be `#[repr(C)]` or `#[repr(transparent)]` (or a primitive), contain
/// no pointers, references or handles (it is read by another process), and every byte pattern a
/// writer of this type can produce must be a valid value for a reader. Use [`port_data!`](crate::port_data) for your
/// own types; it asserts `Copy` and records the name.
pub unsafe trait PortData: Copy + Send + Sync + 'static {
    /// The canonical type name both ends compare (for structs: the struct's name).
    const TYPE_NAME: &'static str;
    /// The canonical name of a slice of this type (`[T]`).
    const SLICE_NAME: &'static str;
}

/// Declares a `#[repr(C)]` struct as [`PortData`] under its own name.
///
/// ```
/// #[repr(C)]
/// #[derive(Clone, Copy)]
/// pub struct Pose { pub x: f64, pub y: f64, pub theta: f64 }
/// rt_executor::port_data!(Pose);
/// ```
#[macro_export]
macro_rules! port_data {
    ($t:ty) => {
        $crate::port_data!($t, stringify!($t));
    };
    ($t:ty, $name:expr) => {
        // SAFETY: the user asserts that `$t` is `#[repr(C)]` plain data without pointers, as
        // documented on `PortData`.
        unsafe impl $crate::port::PortData for $t {
            const TYPE_NAME: &'static str = $name;
            const SLICE_NAME: &'static str = concat!("[", $name, "]");
        }
    };
}

macro_rules! primitive_port_data {
    ($($t:ty),*) => {$(
        // SAFETY: primitives are plain data; every bit pattern is valid for these types.
        unsafe impl PortData for $t {
            const TYPE_NAME: &'static str = stringify!($t);
            const SLICE_NAME: &'static str = concat!("[", stringify!($t), "]");
        }
    )*};
}
primitive_port_data!(u8, i8, u16, i16, u32, i32, u64, i64, f32, f64);

// SAFETY: `()` has no bytes at all.
unsafe impl PortData for () {
    const TYPE_NAME: &'static str = "void";
    const SLICE_NAME: &'static str = "[void]";
}

/// Anything a port can carry: a [`PortData`] value, a slice `[T]` of them, or `str`.
pub trait PortPayload: 'static {
    /// The element type (the type itself for fixed-size payloads, `u8` for `str`).
    type Element: PortData;
    /// The canonical name ([`PayloadType::name`]), for checks on the realtime path that must
    /// not build a [`PayloadType`] (its name is a `String`).
    const NAME: &'static str;
    /// Whether this is a variable-length slice ([`PayloadType::slice`]).
    const SLICE: bool;
    /// The payload description.
    fn payload_type() -> PayloadType {
        PayloadType {
            name: Self::NAME.to_string(),
            element_size: std::mem::size_of::<Self::Element>(),
            element_align: std::mem::align_of::<Self::Element>(),
            slice: Self::SLICE,
        }
    }
}

impl<T: PortData> PortPayload for T {
    type Element = T;
    const NAME: &'static str = T::TYPE_NAME;
    const SLICE: bool = false;
}

impl<T: PortData> PortPayload for [T] {
    type Element = T;
    const NAME: &'static str = T::SLICE_NAME;
    const SLICE: bool = true;
}

impl PortPayload for str {
    type Element = u8;
    const NAME: &'static str = "str";
    const SLICE: bool = true;
}

/// The bytes of a plain-data payload (its `PortData` elements, or the bytes of a `str`).
pub(crate) fn payload_bytes<T: ?Sized + PortPayload>(value: &T) -> &[u8] {
    let size = std::mem::size_of_val(value);
    // SAFETY: `value` is plain data (`PortData` elements or str) of `size` bytes.
    unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), size) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[repr(C)]
    #[derive(Clone, Copy)]
    struct Pose {
        x: f64,
        y: f64,
    }
    crate::port_data!(Pose);

    #[test]
    fn payload_names() {
        assert_eq!(<u64 as PortPayload>::payload_type().name, "u64");
        assert_eq!(<[f64] as PortPayload>::payload_type().name, "[f64]");
        assert_eq!(<str as PortPayload>::payload_type().name, "str");
        assert_eq!(<Pose as PortPayload>::payload_type().name, "Pose");
        assert_eq!(<[Pose] as PortPayload>::payload_type().name, "[Pose]");
        assert_eq!(<() as PortPayload>::payload_type().name, "void");
        let p = <Pose as PortPayload>::payload_type();
        assert_eq!((p.element_size, p.element_align, p.slice), (16, 8, false));
    }
}
